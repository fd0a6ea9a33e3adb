"""Conversions between quaternions and other rotation representations.

Quaternions are float64 ``(..., 4)`` arrays in x, y, z, w order (see :mod:`quatanim.quat`).
Rotation matrices are ``(..., 3, 3)`` and act on column vectors, ``r' = M r`` (active,
right-handed; the same convention as scipy's ``Rotation.as_matrix``).  Angles are radians
unless ``degrees=True``.  Every function broadcasts over the leading dimensions.

Elementary rotations (column vectors)::

    Rx(a) = [[1, 0, 0], [0, cos a, -sin a], [0, sin a, cos a]]
    Ry(a) = [[cos a, 0, sin a], [0, 1, 0], [-sin a, 0, cos a]]
    Rz(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]

Euler sequences follow scipy's rule exactly: a 3-letter string over x, y, z with no two
consecutive letters equal; all lowercase is *extrinsic* (rotations about the fixed axes, the
first letter applied first), all uppercase is *intrinsic* (rotations about the moving axes).
Extrinsic ``"abc"`` with angles ``(a1, a2, a3)`` is ``R = Rc(a3) Rb(a2) Ra(a1)``; intrinsic
``"ABC"`` is ``R = RA(a1) RB(a2) RC(a3)``.  Both give 24 conventions: 6 Tait-Bryan orders
(xyz, xzy, yxz, yzx, zxy, zyx) and 6 proper-Euler orders (xyx, xzx, yxy, yzy, zxz, zyz), each
extrinsic or intrinsic.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quatanim.quat import (
    _BLOCK,
    ZERO_NORM,
    FloatArray,
    _as_float_array,
    _flat_rows,
    _rowwise,
    _sinc,
    _small_matmul,
    _store,
    as_quat_array,
    normalize,
)

__all__ = [
    "EULER_PRESETS",
    "EulerPreset",
    "EulerResult",
    "MatrixError",
    "NearestRotation",
    "axis_angle_from_quat",
    "euler_from_matrix",
    "euler_from_quat",
    "matrix_from_euler",
    "matrix_from_quat",
    "nearest_rotation",
    "quat_from_axis_angle",
    "quat_from_euler",
    "quat_from_hpr",
    "quat_from_matrix",
    "quat_from_rotvec",
    "resolve_euler_seq",
    "rotvec_from_quat",
]

_TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------------------------
# axis-angle and rotation vectors
# --------------------------------------------------------------------------------------------


def quat_from_axis_angle(axis: ArrayLike, angle: ArrayLike, *, degrees: bool = False) -> FloatArray:
    """Quaternion of the rotation by `angle` about `axis`.

    ``q = (sin(angle/2) n, cos(angle/2))`` with ``n = axis/|axis|`` (the lecture's
    ``q = (cos(theta/2), sin(theta/2) n)`` written scalar-last).

    Parameters
    ----------
    axis : array_like, shape (..., 3)
        Rotation axis, any nonzero length (normalized here).  A zero axis is allowed only with
        a zero angle, giving the identity.
    angle : array_like, shape (...)
        Right-handed rotation angle, radians (degrees if `degrees`).
    degrees : bool

    Returns
    -------
    ndarray, shape (broadcast(...), 4)

    Raises
    ------
    ValueError
        Zero (or non-finite) axis with a nonzero angle.
    """
    ax = _as_float_array(axis, 3, "axis")
    ang = np.asarray(angle, dtype=np.float64)
    if degrees:
        ang = np.deg2rad(ang)
    lead = np.broadcast_shapes(ax.shape[:-1], ang.shape)
    ax = np.broadcast_to(ax, lead + (3,))
    ang = np.broadcast_to(ang, lead)
    n = np.sqrt(np.einsum("...i,...i->...", ax, ax))
    zero = ~(n > 0) | ~np.isfinite(n)
    if np.any(zero & (ang != 0)):
        bad = np.argwhere(zero & (ang != 0))[:10].tolist()
        raise ValueError(f"Zero rotation axis with a nonzero angle (indices {bad}).")
    half = 0.5 * ang
    s = np.divide(np.sin(half), n, out=np.zeros_like(n), where=~zero)
    out = np.empty(lead + (4,))
    out[..., :3] = ax * s[..., None]
    out[..., 3] = np.cos(half)
    return out


def axis_angle_from_quat(q: ArrayLike, *, degrees: bool = False) -> tuple[FloatArray, FloatArray]:
    """Axis and angle of rotations.

    With ``q`` normalized and put on the ``w >= 0`` hemisphere (``q ~ -q``)::

        angle = 2 atan2(|v|, w)  in [0, pi],   axis = v/|v|

    so the angle is canonical (``<= pi``).  The identity returns axis ``[1, 0, 0]`` and
    angle 0.  At exactly pi (``w = 0``) both ``axis`` and ``-axis`` are valid; ``v/|v|`` is
    returned.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Nonzero quaternions.
    degrees : bool
        Return the angle in degrees.

    Returns
    -------
    axis : ndarray, shape (..., 3)
        Unit axes.
    angle : ndarray, shape (...)
    """
    q = normalize(q)
    q = np.where((q[..., 3] < 0)[..., None], -q, q)
    v = q[..., :3]
    vn = np.sqrt(np.einsum("...i,...i->...", v, v))
    angle = 2.0 * np.arctan2(vn, q[..., 3])
    axis = np.empty(v.shape)
    np.divide(v, vn[..., None], out=axis, where=(vn > 0)[..., None])
    axis[vn == 0] = (1.0, 0.0, 0.0)
    if degrees:
        angle = np.rad2deg(angle)
    return axis, angle


def quat_from_rotvec(rotvec: ArrayLike, *, degrees: bool = False) -> FloatArray:
    """Quaternion from a rotation vector (axis times angle).

    ``theta = |r|``, ``q = (sin(theta/2) r/theta, cos(theta/2))``, evaluated as
    ``(r sinc(theta/2)/2, cos(theta/2))`` with ``sinc(x) = sin(x)/x``, exact for ``r = 0``.

    Parameters
    ----------
    rotvec : array_like, shape (..., 3)
        Rotation vectors, radians (degrees if `degrees`); any length.
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 4)
    """
    r = _as_float_array(rotvec, 3, "rotvec")
    if degrees:
        r = np.deg2rad(r)
    half = 0.5 * np.sqrt(np.einsum("...i,...i->...", r, r))
    out = np.empty(r.shape[:-1] + (4,))
    out[..., :3] = r * (0.5 * _sinc(half))[..., None]
    out[..., 3] = np.cos(half)
    return out


def rotvec_from_quat(q: ArrayLike, *, degrees: bool = False) -> FloatArray:
    """Rotation vector ``angle * axis`` with ``|rotvec| <= pi``.

    With ``q`` put on the ``w >= 0`` hemisphere: ``rotvec = v 2 atan2(|v|, w)/|v|``, whose
    limit for ``v -> 0`` is ``2 v/w`` (used when ``v = 0`` exactly; atan2 keeps full relative
    precision for tiny ``|v|``).  Any norm of `q` is accepted (the ratio is scale-free).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Nonzero quaternions.
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 3)
    """
    q = as_quat_array(q)
    q = np.where((q[..., 3] < 0)[..., None], -q, q)
    v = q[..., :3]
    w = q[..., 3]
    vn = np.sqrt(np.einsum("...i,...i->...", v, v))
    angle = 2.0 * np.arctan2(vn, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = np.where(vn > 0, angle / np.where(vn > 0, vn, 1.0), 2.0 / w)
    out = v * factor[..., None]
    return np.rad2deg(out) if degrees else out


# --------------------------------------------------------------------------------------------
# matrices
# --------------------------------------------------------------------------------------------


# Matrix entries as linear combinations of P = [1, xx, yy, zz, wx, wy, wz, xy, xz, yz]
# (products of the normalized components):
# M00 = 1 - 2(yy + zz), M01 = 2(xy - wz), M02 = 2(xz + wy), M10 = 2(xy + wz),
# M11 = 1 - 2(xx + zz), M12 = 2(yz - wx), M20 = 2(xz - wy), M21 = 2(yz + wx),
# M22 = 1 - 2(xx + yy).
# One (b, 10) @ (10, 9) product assembles all nine entries and writes them in the final
# (b, 9) layout (BLAS transposes for free; the ufunc alternative is 12 more passes plus a
# transposing copy).  Every coefficient is 0, +-1 or +-2: the same sums as written out, up to
# the order of the additions.
_MAT_COEF = np.zeros((10, 9))
_MAT_COEF[0, [0, 4, 8]] = 1.0
_MAT_COEF[[2, 3], 0] = -2.0
_MAT_COEF[[1, 3], 4] = -2.0
_MAT_COEF[[1, 2], 8] = -2.0
_MAT_COEF[[7, 6], 1] = (2.0, -2.0)
_MAT_COEF[[8, 5], 2] = (2.0, 2.0)
_MAT_COEF[[7, 6], 3] = (2.0, 2.0)
_MAT_COEF[[9, 4], 5] = (2.0, -2.0)
_MAT_COEF[[8, 5], 6] = (2.0, -2.0)
_MAT_COEF[[9, 4], 7] = (2.0, 2.0)

# |q|^2 within this of 1: dividing the products by |q|^2 would change them by less than their
# own rounding, so it is skipped (most input is unit already; the division is 9 more passes).
_UNIT_TOL = 1e-15


def _matrix_kernel(n: int, bad: list[bool]) -> Callable[..., None]:
    # Scratch rows allocated once per call (not per block, not shared between calls/threads).
    blk = min(n, _BLOCK)
    p_buf = np.empty((10, blk))
    p_buf[0] = 1.0
    n2_buf = np.empty(blk)

    def kernel(dest: FloatArray, q: FloatArray) -> None:
        b = q.shape[1]
        x, y, z, w = q
        p, n2 = p_buf[:, :b], n2_buf[:b]
        np.multiply(q[:3], q[:3], out=p[1:4])  # xx yy zz
        np.multiply(q[:3], w, out=p[4:7])  # wx wy wz
        np.multiply(q[1:3], x, out=p[7:9])  # xy xz
        np.multiply(z, y, out=p[9])  # yz
        np.add(p[1], p[2], out=n2)
        n2 += p[3]
        n2 += w * w
        dev = np.abs(n2 - 1.0).max()
        if not dev <= _UNIT_TOL:  # (also true for NaN)
            # normalize: the products of q/|q| are the products of q divided by |q|^2
            if not np.all(n2 >= ZERO_NORM**2) or not np.all(np.isfinite(n2)):
                bad[0] = True
            with np.errstate(divide="ignore", invalid="ignore"):
                p[1:] *= 1.0 / n2
        _small_matmul(p.T, _MAT_COEF, dest, long_axis=0)

    return kernel


def matrix_from_quat(q: ArrayLike) -> FloatArray:
    """Rotation matrix of quaternions (normalized first).

    For the unit quaternion ``(x, y, z, w)`` (the lecture's ``s = w``)::

        M = [[1 - 2(y^2 + z^2),  2(xy - wz),        2(xz + wy)      ],
             [2(xy + wz),        1 - 2(x^2 + z^2),  2(yz - wx)      ],
             [2(xz - wy),        2(yz + wx),        1 - 2(x^2 + y^2)]]

    Non-unit input is normalized first (the products are divided by ``|q|^2``; skipped where
    ``|q|^2`` is within 1e-15 of 1, below rounding).  ``M r`` equals ``q (r, 0) q^-1``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Nonzero quaternions, x, y, z, w.

    Returns
    -------
    ndarray, shape (..., 3, 3), C-contiguous

    Raises
    ------
    ValueError
        For zero-norm or non-finite quaternions, as :func:`quatanim.quat.normalize`.
    """
    q = as_quat_array(q)
    lead = q.shape[:-1]
    rows = _flat_rows(q, lead, 4)
    bad = [False]
    out = _rowwise(_matrix_kernel(rows.shape[0], bad), [rows], 9)
    if bad[0]:
        normalize(q)  # raises with the offending indices
    return out.reshape(lead + (3, 3))


# Rows of U = [4x^2, 4y^2, 4z^2, 4w^2, 4xy, 4xz, 4yz, 4wx, 4wy, 4wz] as linear functions of the
# flattened matrix m = [M00, M01, M02, M10, M11, M12, M20, M21, M22] (the diagonal rows also
# need +1, added separately): U = _U_COEF @ m + [1, 1, 1, 1, 0, ...].
_U_COEF = np.array(
    [
        [1, 0, 0, 0, -1, 0, 0, 0, -1],  # 4x^2 - 1 = M00 - M11 - M22
        [-1, 0, 0, 0, 1, 0, 0, 0, -1],  # 4y^2 - 1
        [-1, 0, 0, 0, -1, 0, 0, 0, 1],  # 4z^2 - 1
        [1, 0, 0, 0, 1, 0, 0, 0, 1],  # 4w^2 - 1 = trace
        [0, 1, 0, 1, 0, 0, 0, 0, 0],  # 4xy = M01 + M10
        [0, 0, 1, 0, 0, 0, 1, 0, 0],  # 4xz = M02 + M20
        [0, 0, 0, 0, 0, 1, 0, 1, 0],  # 4yz = M12 + M21
        [0, 0, 0, 0, 0, -1, 0, 1, 0],  # 4wx = M21 - M12
        [0, 0, 1, 0, 0, 0, -1, 0, 0],  # 4wy = M02 - M20
        [0, -1, 0, 1, 0, 0, 0, 0, 0],  # 4wz = M10 - M01
    ],
    dtype=np.float64,
)
# _U_ROW[k, c]: the row of U holding component c (x, y, z, w) of row k of 4 q q^T.
_U_ROW = np.array([[0, 4, 5, 7], [4, 1, 6, 8], [5, 6, 2, 9], [7, 8, 9, 3]], dtype=np.intp)
_gather_cache: dict[int, tuple[NDArray[np.intp], NDArray[np.intp]]] = {}


def _gather_table(b: int) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """For a ``(10, b)`` U: ``(4, 4)`` row offsets ``[c, k] = _U_ROW[k, c] b`` and ``arange(b)``.

    Element ``n``, branch ``k``, component ``c`` sits at flat index ``table[c, k] + n``.
    """
    entry = _gather_cache.get(b)
    if entry is None:
        entry = (np.ascontiguousarray(_U_ROW.T) * b, np.arange(b, dtype=np.intp))
        if len(_gather_cache) < 8:  # the full block size and a few tails; stays bounded
            for arr in entry:
                arr.flags.writeable = False
            _gather_cache[b] = entry
    return entry


def _from_matrix_kernel(dest: FloatArray, m: FloatArray) -> None:
    b = m.shape[0]
    u = np.empty((10, b))
    _small_matmul(_U_COEF, m.T, u, long_axis=1)  # (10, b) rows; m is the raw (b, 9) block
    u[:4] += 1.0
    d0, d1, d2, d3 = u[:4]
    # Shepperd/Markley: take the row of 4 q q^T with the largest diagonal 4 q_k^2, so
    # |q_k| >= 1/2 and nothing cancels (exact at 180 degree turns about any axis).
    # Ties prefer w, then x, then y.  k = 3 if w else (0 if x else (1 if y else 2)), built
    # with uint8 arithmetic (np.where with scalar branches is several times slower).
    big12 = np.maximum(d1, d2)
    big = np.maximum(d0, big12)
    use_w = d3 >= big
    k = 2 - (d1 >= d2).view(np.uint8)
    k *= d0 < big12
    k |= use_w.view(np.uint8) * np.uint8(3)
    # gather the chosen row, component c from U row _U_ROW[k, c]: one flat take
    offsets, ar = _gather_table(b)
    idx = np.take(offsets, k, axis=1)
    idx += ar
    r = np.take(u.ravel(), idx)  # (4, b) rows x, y, z, w: 4 q_k q
    # |4 q_k q| = 4 |q_k| = 2 sqrt(d_k) for a rotation (d_k = 4 q_k^2, the largest diagonal)
    np.maximum(big, d3, out=big)
    np.sqrt(big, out=big)
    np.divide(0.5, big, out=big)
    r *= big
    _store(dest, r)


def quat_from_matrix(m: ArrayLike) -> FloatArray:
    """Quaternion of rotation matrices (Shepperd / Markley method).

    For a rotation ``M = R(q)`` the symmetric matrix ``4 q q^T`` is linear in ``M``::

        4 x^2 = 1 + M00 - M11 - M22      4 xy = M10 + M01      4 wx = M21 - M12
        4 y^2 = 1 - M00 + M11 - M22      4 xz = M02 + M20      4 wy = M02 - M20
        4 z^2 = 1 - M00 - M11 + M22      4 yz = M21 + M12      4 wz = M10 - M01
        4 w^2 = 1 + M00 + M11 + M22

    Row ``k`` of ``4 q q^T`` is ``4 q_k q``; the row with the largest diagonal ``d_k = 4 q_k^2``
    is used and divided by its norm, which for a rotation is ``4 |q_k| = 2 sqrt(d_k)``.  The
    lecture's formula (``s = sqrt(trace + 1)/2``, ``x = (M21 - M12)/(4s)``, ...) is the ``w``
    row; it breaks down near 180 degree turns where ``s -> 0``, which this branch choice avoids
    (exact for 180 degree turns about any axis, skewed ones included).
    The sign of the result is the one making the chosen component positive.

    The matrix is assumed to be a proper rotation (use :func:`nearest_rotation` first for raw
    or drifted input).  The result is then unit to rounding; a matrix that is off by ``e`` from
    orthogonal gives a quaternion whose norm is off by about ``e`` (and which is not the
    nearest rotation).

    Parameters
    ----------
    m : array_like, shape (..., 3, 3)

    Returns
    -------
    ndarray, shape (..., 4), x, y, z, w (unit for a rotation matrix)
    """
    m = np.asarray(m, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f"Expected `m` to have shape (..., 3, 3), got {m.shape}.")
    lead = m.shape[:-2]
    m9 = m.reshape(lead + (9,))
    out = _rowwise(_from_matrix_kernel, [_flat_rows(m9, lead, 9)], 4, raw=True)
    return out.reshape(lead + (4,))


class MatrixError(ValueError):
    """A matrix is not a rotation (reflection, singular or non-finite).

    Attributes
    ----------
    index : tuple of int
        Index (in the leading dimensions) of the first offending matrix; ``()`` for a single
        matrix.
    determinant : float
        Its determinant (NaN for non-finite entries).
    """

    def __init__(self, message: str, index: tuple[int, ...], determinant: float) -> None:
        super().__init__(message)
        self.index = index
        self.determinant = determinant


class NearestRotation(NamedTuple):
    """Result of :func:`nearest_rotation` (arrays over the leading dimensions)."""

    matrix: FloatArray
    """``(..., 3, 3)`` the nearest rotation matrix in the Frobenius norm."""
    residual: FloatArray
    """``(...)`` ``||M^T M - I||_F`` of the input, before projection (0 for a rotation)."""
    correction_angle: FloatArray
    """``(...)`` largest angle (radians) between a column of the input and the same column
    of the projected matrix: how far the projection moved the basis vectors."""


def nearest_rotation(m: ArrayLike) -> NearestRotation:
    """Project matrices onto the nearest rotation (orthogonal Procrustes / polar factor).

    With the SVD ``M = U S V^T``::

        R = U diag(1, 1, det(U V^T)) V^T

    minimizes ``||M - R||_F`` over rotations.  ``det(U V^T) = sign(det M) = +1`` for accepted
    input, so ``R = U V^T`` here; the factor is kept for clarity.  Also reports the
    orthogonality residual ``||M^T M - I||_F`` and the correction angle (per column
    ``atan2(|m_c x r_c|, m_c . r_c)``, maximum over the three columns).

    Checks, per matrix, in this order (the first failing matrix raises):

    * non-finite entries, or ``|det M| < 1e-9 (||M||_F^2/3)^(3/2)`` (scale-aware) ->
      ``"matrix is singular (determinant X)"``;
    * ``det M < 0`` -> ``"determinant is X: not a rotation (reflection)"``.

    Parameters
    ----------
    m : array_like, shape (..., 3, 3)
        Any float dtype (computed in float64).

    Returns
    -------
    NearestRotation
        ``(matrix (..., 3, 3), residual (...), correction_angle (...))``.

    Raises
    ------
    MatrixError
        With ``.index`` the tuple index of the first bad matrix.
    """
    m = np.asarray(m, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise ValueError(f"Expected `m` to have shape (..., 3, 3), got {m.shape}.")
    lead = m.shape[:-2]
    finite = np.isfinite(m).all(axis=(-2, -1))
    safe = np.where(finite[..., None, None], m, 0.0)
    det = np.linalg.det(safe)
    scale = (np.einsum("...ij,...ij->...", safe, safe) / 3.0) ** 1.5
    singular = ~finite | ~(np.abs(det) >= 1e-9 * scale) | (scale == 0)
    reflection = ~singular & (det < 0)
    bad = singular | reflection
    if np.any(bad):
        flat = int(np.flatnonzero(bad.ravel())[0])
        index = tuple(int(i) for i in np.unravel_index(flat, lead)) if lead else ()
        d = float(det.ravel()[flat]) if finite.ravel()[flat] else float("nan")
        if singular.ravel()[flat]:
            raise MatrixError(f"matrix is singular (determinant {d:.6g})", index, d)
        raise MatrixError(f"determinant is {d:.6g}: not a rotation (reflection)", index, d)
    u, _, vt = np.linalg.svd(m)
    d_uv = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    u[..., :, 2] *= d_uv[..., None]
    r = u @ vt
    gram = np.swapaxes(m, -1, -2) @ m
    gram -= np.eye(3)
    residual = np.sqrt(np.einsum("...ij,...ij->...", gram, gram))
    cross = np.cross(m, r, axis=-2)
    sin_part = np.sqrt(np.einsum("...ij,...ij->...j", cross, cross))
    cos_part = np.einsum("...ij,...ij->...j", m, r)
    angle = np.arctan2(sin_part, cos_part).max(axis=-1)
    return NearestRotation(r, residual, angle)


# --------------------------------------------------------------------------------------------
# Euler angles
# --------------------------------------------------------------------------------------------


class EulerResult(NamedTuple):
    """Result of :func:`euler_from_quat`."""

    angles: FloatArray
    """``(..., 3)`` angles in the order of the sequence letters."""
    gimbal_lock: NDArray[np.bool_]
    """``(...)`` True where the middle angle is within the tolerance of the singularity."""


class EulerPreset(NamedTuple):
    """A named Euler convention of a tool."""

    seq: str
    """scipy-style sequence (lowercase extrinsic, uppercase intrinsic)."""
    description: str
    """One line citing the tool's documented convention."""
    source: str
    """Where the convention is documented."""


EULER_PRESETS: dict[str, EulerPreset] = {
    "hpr": EulerPreset(
        "ZXY",
        "heading, pitch, roll: E(h, p, r) = Rz(h) Rx(p) Ry(r) (column vectors), angles (h, p, r)",
        "D. Marini, 'Rotazioni e quaternioni' lecture notes (gimbal lock section)",
    ),
    "blender": EulerPreset(
        "xyz",
        "Blender default rotation mode 'XYZ Euler': X first, then Y, then Z about the fixed "
        "axes, R = Rz Ry Rx",
        "Blender Python API, mathutils.Euler / Object.rotation_mode (docs.blender.org)",
    ),
    "maya": EulerPreset(
        "xyz",
        "Maya rotateOrder 'xyz' (default): rotate about X, then Y, then Z; the transform doc "
        "writes R = RX * RY * RZ for row vectors, i.e. Rz Ry Rx for column vectors",
        "Autodesk Maya node reference, transform node, rotateOrder attribute",
    ),
    "unity": EulerPreset(
        "zxy",
        "Unity Transform.eulerAngles: rotations about Z, then X, then Y (fixed axes), "
        "R = Ry Rx Rz; Unity is left-handed, this preset fixes only the order",
        "Unity Scripting API, Transform.eulerAngles (docs.unity3d.com)",
    ),
    "three": EulerPreset(
        "XYZ",
        "three.js Euler order 'XYZ' (default): Matrix4.makeRotationFromEuler gives "
        "R = Rx Ry Rz (intrinsic X, Y', Z'')",
        "three.js documentation, Euler.order and Matrix4.makeRotationFromEuler (threejs.org)",
    ),
}


def _parse_seq(seq: str) -> tuple[tuple[int, int, int], bool]:
    """Axes (0, 1, 2 for x, y, z) in letter order and whether the sequence is intrinsic."""
    valid = isinstance(seq, str) and len(seq) == 3 and (seq.islower() or seq.isupper())
    if valid:
        letters = seq.lower()
        valid = set(letters) <= {"x", "y", "z"} and letters[0] != letters[1] != letters[2]
    if not valid:
        raise ValueError(
            f"Expected `seq` to be 3 letters from x, y, z with no two consecutive letters equal, "
            f"all lowercase (extrinsic) or all uppercase (intrinsic), got {seq!r}."
        )
    a, b, c = ("xyz".index(ch) for ch in seq.lower())
    return (a, b, c), seq.isupper()


def resolve_euler_seq(order: str) -> str:
    """Turn a preset name (case-insensitive) or a raw sequence into a sequence string.

    Parameters
    ----------
    order : str
        A key of :data:`EULER_PRESETS` (``hpr``, ``blender``, ``maya``, ``unity``,
        ``three``) or a sequence such as ``"xyz"`` (extrinsic) / ``"ZXY"`` (intrinsic).

    Returns
    -------
    str
        The sequence, e.g. ``resolve_euler_seq("blender") == "xyz"``.

    Raises
    ------
    ValueError
        Listing the valid choices.
    """
    preset = EULER_PRESETS.get(order.lower()) if isinstance(order, str) else None
    if preset is not None:
        return preset.seq
    try:
        _parse_seq(order)
    except ValueError:
        names = ", ".join(sorted(EULER_PRESETS))
        raise ValueError(
            f"unknown Euler order {order!r}: expected a preset ({names}) or 3 letters from "
            "x, y, z with no two consecutive equal, lowercase = extrinsic (e.g. 'xyz'), "
            "uppercase = intrinsic (e.g. 'ZXY')"
        ) from None
    return order


def _cyclic(a: int, b: int) -> float:
    """+1 if (a, b, third) is an even permutation of (0, 1, 2), else -1."""
    return 1.0 if (b - a) % 3 == 1 else -1.0


def _from_euler_kernel(
    order: tuple[int, int, int], axes: tuple[int, int, int]
) -> Callable[..., None]:
    i1, i2, i3 = order
    a1, a2, k = axes
    c_ax = 3 - a1 - a2
    eps12 = _cyclic(a1, a2)
    km, kn = (k + 1) % 3, (k + 2) % 3

    def kernel(dest: FloatArray, ang: FloatArray) -> None:
        half = ang * 0.5
        c = np.cos(half)
        s = np.sin(half)
        c1, c2, c3 = c[i1], c[i2], c[i3]
        s1, s2, s3 = s[i1], s[i2], s[i3]
        # q12 = (c1 + s1 e_a1)(c2 + s2 e_a2) = c1c2 + s1c2 e_a1 + c1s2 e_a2 + s1s2 e_a1 e_a2,
        # with e_a1 e_a2 = eps12 e_c (i j = k, j i = -k)
        w = c1 * c2
        v = [np.empty(0)] * 3
        v[a1] = s1 * c2
        v[a2] = c1 * s2
        v[c_ax] = s1 * s2
        if eps12 < 0:
            np.negative(v[c_ax], out=v[c_ax])
        # q = q12 (c3 + s3 e_k): w' = w c3 - v_k s3, v_k' = v_k c3 + w s3,
        # and for (k, m, n) cyclic: v_m' = c3 v_m + s3 v_n, v_n' = c3 v_n - s3 v_m
        out = np.empty((4, ang.shape[1]))
        np.multiply(w, c3, out=out[3])
        out[3] -= v[k] * s3
        np.multiply(v[k], c3, out=out[k])
        out[k] += w * s3
        np.multiply(v[km], c3, out=out[km])
        out[km] += v[kn] * s3
        np.multiply(v[kn], c3, out=out[kn])
        out[kn] -= v[km] * s3
        _store(dest, out)

    return kernel


def quat_from_euler(angles: ArrayLike, seq: str, *, degrees: bool = False) -> FloatArray:
    """Quaternion from Euler angles (24 conventions, scipy's rule for `seq`).

    With the elementary quaternions ``q_a(t) = (sin(t/2) e_a, cos(t/2))``::

        intrinsic "ABC":  q = q_A(a1) q_B(a2) q_C(a3)
        extrinsic "abc":  q = q_c(a3) q_b(a2) q_a(a1)

    so that ``matrix_from_quat(q)`` is ``RA RB RC`` or ``Rc Rb Ra`` respectively.  Computed in
    closed form from the half-angle sines and cosines (the product of three one-axis
    quaternions), about 20 multiplies per rotation.

    Parameters
    ----------
    angles : array_like, shape (..., 3)
        Angles in the order the letters appear in `seq`; radians (degrees if `degrees`).
    seq : str
        E.g. ``"xyz"`` (extrinsic), ``"ZXY"`` (intrinsic; the lecture's ``E(h, p, r)``).
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 4), unit, x, y, z, w
    """
    (a, b, c), intrinsic = _parse_seq(seq)
    ang = _as_float_array(angles, 3, "angles")
    if degrees:
        ang = np.deg2rad(ang)
    # left-to-right factors of the product: (angle index, axis)
    if intrinsic:
        kernel = _from_euler_kernel((0, 1, 2), (a, b, c))
    else:
        kernel = _from_euler_kernel((2, 1, 0), (c, b, a))
    lead = ang.shape[:-1]
    out = _rowwise(kernel, [_flat_rows(ang, lead, 3)], 4)
    return out.reshape(lead + (4,))


def _to_euler_kernel(
    axes: tuple[int, int, int], intrinsic: bool, tol: float
) -> Callable[..., None]:
    # Bernardes & Viollet (2022), "Quaternion to Euler angles conversion: a direct, general
    # and computationally efficient method", PLoS ONE 17(11): e0276302, for the extrinsic
    # sequence (i, j, k); an intrinsic sequence is the reversed extrinsic one.
    i, j, k = axes[::-1] if intrinsic else axes
    proper = i == k
    if proper:
        k = 3 - i - j
    eps = (i - j) * (j - k) * (k - i) / 2.0  # +1 for an even permutation of (x, y, z)

    def kernel(dest: FloatArray, q: FloatArray) -> None:
        w = q[3]
        if proper:
            a, b, c, d = w, q[i], q[j], q[k] * eps
        else:
            # rotate the frame by pi/2 about j so the Tait-Bryan case becomes proper
            # (the common factor 1/sqrt(2) is irrelevant to the atan2 ratios)
            a = w - q[j]
            b = q[i] + q[k] * eps
            c = q[j] + w
            d = q[k] * eps - q[i]
        ab = a * a
        ab += b * b
        cd = c * c
        cd += d * d
        out = np.empty((4, q.shape[1]))
        t1, t2, t3, lock = out
        np.arctan2(np.sqrt(cd), np.sqrt(ab), out=t2)
        t2 *= 2.0  # middle angle in [0, pi] (before the Tait-Bryan shift)
        half_sum = np.arctan2(b, a)
        half_diff = np.arctan2(d, c)
        np.subtract(half_sum, half_diff, out=t1)
        np.add(half_sum, half_diff, out=t3)
        lock0 = t2 <= tol
        lock_pi = t2 >= np.pi - tol
        locked = lock0 | lock_pi
        if np.any(locked):
            # only half_sum (middle ~ 0) or half_diff (middle ~ pi) is defined: put the whole
            # rotation in the first angle (in letter order) and 0 in the third
            first = np.where(lock0, 2.0 * half_sum, (2.0 if intrinsic else -2.0) * half_diff)
            if intrinsic:
                # output order is reversed below: t3 becomes the first angle, t1 the third
                t3[locked] = first[locked]
                t1[locked] = 0.0
            else:
                t1[locked] = first[locked]
                t3[locked] = 0.0
        if not proper:
            t3 *= eps
            t2 -= np.pi / 2
        for t in (t1, t3):
            # wrap into [-pi, pi] (inputs are in [-2 pi, 2 pi])
            t -= _TWO_PI * (t > np.pi)
            t += _TWO_PI * (t < -np.pi)
        np.copyto(lock, locked)
        _store(dest, out[[2, 1, 0, 3]] if intrinsic else out)

    return kernel


def euler_from_quat(
    q: ArrayLike, seq: str, *, degrees: bool = False, gimbal_tolerance: float = 1e-6
) -> EulerResult:
    """Euler angles of quaternions (24 conventions), with gimbal-lock detection.

    Direct method of Bernardes & Viollet (2022).  For the extrinsic sequence ``(i, j, k)``
    (an intrinsic one is handled as the reversed extrinsic sequence with reversed angles),
    ``e = +1`` if ``(i, j, k)`` is an even permutation of (x, y, z) else -1:

    * proper Euler (``i == k``; ``k`` is replaced by the third axis): ``a = w, b = q_i,
      c = q_j, d = e q_k``;
    * Tait-Bryan: ``a = w - q_j, b = q_i + e q_k, c = q_j + w, d = e q_k - q_i``;

    then::

        theta2 = 2 atan2(sqrt(c^2 + d^2), sqrt(a^2 + b^2))          in [0, pi]
        theta1 = atan2(b, a) - atan2(d, c),  theta3 = atan2(b, a) + atan2(d, c)

    and for Tait-Bryan ``theta3 *= e``, ``theta2 -= pi/2``.  No acos, so accurate near the
    singularity.  Ranges match scipy: first and third angle in [-pi, pi], second in
    [-pi/2, pi/2] (Tait-Bryan) or [0, pi] (proper).

    Gimbal lock: where ``theta2`` (before the shift) is within `gimbal_tolerance` of 0 or pi
    (the middle angle is within the tolerance of +-pi/2 for Tait-Bryan, of 0 or pi for proper
    sequences) only the sum or the difference of the outer angles is defined.  There the third
    angle is set to 0 and the first one carries the whole rotation, and ``gimbal_lock`` is
    True.  No warning is emitted and nothing raises.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Nonzero quaternions (any norm; the method is scale-free).
    seq : str
        Sequence, scipy's rule (lowercase extrinsic, uppercase intrinsic).
    degrees : bool
        Return degrees.
    gimbal_tolerance : float
        Radians.

    Returns
    -------
    EulerResult
        ``angles (..., 3)`` in letter order and ``gimbal_lock (...)`` bool.
    """
    axes, intrinsic = _parse_seq(seq)
    q = as_quat_array(q)
    lead = q.shape[:-1]
    kernel = _to_euler_kernel(axes, intrinsic, float(gimbal_tolerance))
    out = _rowwise(kernel, [_flat_rows(q, lead, 4)], 4).reshape(lead + (4,))
    angles = out[..., :3]
    if degrees:
        angles = np.rad2deg(angles)
    return EulerResult(np.ascontiguousarray(angles), out[..., 3] != 0)


def quat_from_hpr(h: ArrayLike, p: ArrayLike, r: ArrayLike, *, degrees: bool = False) -> FloatArray:
    """Quaternion of the lecture's ``E(h, p, r) = Rz(h) Rx(p) Ry(r)`` (heading, pitch, roll).

    Same as ``quat_from_euler(stack(h, p, r), "ZXY")``.

    Parameters
    ----------
    h, p, r : array_like, shape (...)
        Broadcast together; radians (degrees if `degrees`).
    degrees : bool

    Returns
    -------
    ndarray, shape (..., 4)
    """
    h_, p_, r_ = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (h, p, r)))
    return quat_from_euler(np.stack([h_, p_, r_], axis=-1), "ZXY", degrees=degrees)


def matrix_from_euler(angles: ArrayLike, seq: str, *, degrees: bool = False) -> FloatArray:
    """Rotation matrix from Euler angles: ``matrix_from_quat(quat_from_euler(...))``.

    Intrinsic ``"ABC"`` gives ``RA(a1) RB(a2) RC(a3)``, extrinsic ``"abc"`` gives
    ``Rc(a3) Rb(a2) Ra(a1)`` (column vectors).

    Returns
    -------
    ndarray, shape (..., 3, 3)
    """
    return matrix_from_quat(quat_from_euler(angles, seq, degrees=degrees))


def euler_from_matrix(
    m: ArrayLike, seq: str, *, degrees: bool = False, gimbal_tolerance: float = 1e-6
) -> EulerResult:
    """Euler angles of rotation matrices: ``euler_from_quat(quat_from_matrix(m), ...)``.

    `m` must be a proper rotation (see :func:`nearest_rotation`).

    Returns
    -------
    EulerResult
    """
    return euler_from_quat(
        quat_from_matrix(m), seq, degrees=degrees, gimbal_tolerance=gimbal_tolerance
    )
