"""Quaternion algebra on numpy arrays.

Conventions used throughout quatanim
------------------------------------
* A quaternion is a float64 array of shape ``(..., 4)`` in **x, y, z, w** order (scalar last),
  the order used by glTF and by ``scipy.spatial.transform.Rotation``.  Written as a pair,
  ``q = (v, w)`` with vector part ``v = (x, y, z)`` and scalar part ``w``, i.e.
  ``q = w + x i + y j + z k``.
* The product is Hamilton's (``i^2 = j^2 = k^2 = ijk = -1``, ``ij = k``, ``ji = -k``).
* Rotations are active and right-handed: the unit quaternion
  ``q = (sin(theta/2) n, cos(theta/2))`` turns a vector by ``theta`` radians about the unit axis
  ``n`` (counter-clockwise when ``n`` points at the viewer), ``r' = q (r, 0) q^-1``.
  ``q`` and ``-q`` are the same rotation.
* Every function broadcasts over the leading dimensions.  Angles are in radians.

Implementation notes
--------------------
The hot functions (``multiply``, ``rotate_vector``, ``angle_between``, ``slerp``, and the
conversions in ``quatanim.convert``) run through :func:`_rowwise`, which processes the input
in blocks of a few thousand elements and hands the kernel each component as a contiguous row.
Numpy is fastest on long contiguous rows, and blocks that fit in the L2 cache avoid allocating
(and page-faulting) dozens of full-size temporaries; the loop is over blocks, never over
elements.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "IDENTITY",
    "angle_between",
    "as_quat_array",
    "conjugate",
    "divide",
    "dot",
    "exp",
    "fix_signs",
    "hemisphere_signs",
    "inverse",
    "log",
    "multiply",
    "negate",
    "nlerp",
    "norm",
    "normalize",
    "power",
    "rotate_vector",
    "rotate_vector_sandwich",
    "slerp",
]

FloatArray = NDArray[np.float64]

IDENTITY: FloatArray = np.array([0.0, 0.0, 0.0, 1.0])
"""The identity rotation ``(0, 0, 0, 1)`` (x, y, z, w).  Read-only."""
IDENTITY.flags.writeable = False

#: Norm below which a quaternion counts as zero (cannot be normalized or inverted).
ZERO_NORM = 1e-12

# Elements per block in _rowwise.  About 1 MB of float64 temporaries per kernel at this size,
# which stays in L2; not a power of two, so that rows of one (k, B) buffer do not alias
# the same cache sets (4 KiB aliasing measurably slows the ufunc loops); and twice
# _BLAS_ROWS, so the matrix kernels split each block into two equal BLAS calls.
_BLOCK = 5600
# Longest run of a small matrix product handed to BLAS in one call (see _small_matmul).
_BLAS_ROWS = 2800


# --------------------------------------------------------------------------------------------
# internal helpers (also used by quatanim.convert and quatanim.interp)
# --------------------------------------------------------------------------------------------


def _as_float_array(a: ArrayLike, last: int, name: str) -> FloatArray:
    """``np.asarray(a, float64)`` checking that the last dimension has length `last`."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != last:
        raise ValueError(f"Expected `{name}` to have shape (..., {last}), got {arr.shape}.")
    return arr


def _flat_rows(a: FloatArray, lead: tuple[int, ...], k: int) -> FloatArray:
    """View `a` (leading shape broadcastable to `lead`, trailing ``k``) as ``(n, k)`` or ``(1, k)``.

    A single element is returned as ``(1, k)`` so that :func:`_rowwise` broadcasts it without
    materialising ``n`` copies; anything else that needs broadcasting is expanded.
    """
    if a.shape[:-1] == lead:
        return a.reshape(-1, k)
    if a.size == k:
        return a.reshape(1, k)
    return np.broadcast_to(a, lead + (k,)).reshape(-1, k)


def _rowwise(
    kernel: Callable[..., None],
    inputs: list[FloatArray],
    k_out: int,
    *,
    raw: bool = False,
    block: int | None = None,
) -> FloatArray:
    """Apply a row kernel to 2-D inputs in cache-sized blocks.

    Parameters
    ----------
    kernel : callable
        ``kernel(dest, *rows)`` writes the ``(b, k_out)`` C-contiguous block `dest` of the
        output.  Each ``rows[i]`` is a C-contiguous ``(k_i, b)`` array: component ``j`` of the
        block is the contiguous row ``rows[i][j]``.  Kernels must not modify `rows`.
    inputs : list of ndarray
        Each ``(n, k_i)`` or ``(1, k_i)`` (broadcast against the others).
    k_out : int
        Number of output components.
    raw : bool
        Pass the ``(b, k_i)`` input slices themselves instead of transposed rows (for kernels
        that start with a matrix product, which reads either layout at the same speed).
    block : int, optional
        Elements per block (default ``_BLOCK``).

    Returns
    -------
    ndarray, shape (n, k_out)
    """
    sizes = [a.shape[0] for a in inputs]
    n = 0 if 0 in sizes else max(sizes)  # (1, k) inputs broadcast, also against 0 rows
    out = np.empty((n, k_out))
    if n == 0:
        return out
    blk = min(n, block or _BLOCK)
    if raw:
        for start in range(0, n, blk):
            stop = min(start + blk, n)
            kernel(out[start:stop], *(a if a.shape[0] == 1 else a[start:stop] for a in inputs))
        return out
    bufs: list[tuple[FloatArray | None, FloatArray]] = []
    for a in inputs:
        buf = np.empty((a.shape[1], blk))
        if a.shape[0] == 1:
            np.copyto(buf, a.T)  # broadcast once; the kernel then always sees (k, b) rows
            bufs.append((None, buf))
        else:
            bufs.append((a, buf))
    for start in range(0, n, blk):
        stop = min(start + blk, n)
        b = stop - start
        rows = []
        for src, buf in bufs:
            view = buf[:, :b]
            if src is not None:
                np.copyto(view, src[start:stop].T)
            rows.append(view)
        kernel(out[start:stop], *rows)
    return out


def _small_matmul(a: FloatArray, b: FloatArray, out: FloatArray, *, long_axis: int) -> None:
    """``np.matmul(a, b, out=out)`` split along the long axis into short BLAS calls.

    The products here are tiny in one dimension (``M N K`` about ``90 b``).  OpenBLAS runs a
    product single-threaded when ``M N K <= 262144``; above that it wakes its worker threads
    for every call, which gains nothing at this size and can stall badly (measured: one
    ``(10, 9) @ (9, 6000)`` product per block made quat_from_matrix 14x slower on a 2-core
    machine).  Chunks of ``_BLAS_ROWS`` (2800 * 90 = 252000) stay below the threshold.

    `long_axis` is 0 when the long dimension is the rows of `a` (and `out`), 1 when it is the
    columns of `b` (and `out`).
    """
    n = out.shape[long_axis]
    step = -(-n // -(-n // _BLAS_ROWS)) if n else 1  # equal chunks of at most _BLAS_ROWS
    for j in range(0, n, step):
        sl = slice(j, j + step)
        if long_axis == 0:
            np.matmul(a[sl], b, out=out[sl])
        else:
            np.matmul(a, b[:, sl], out=out[:, sl])


def _store(dest: FloatArray, rows: FloatArray) -> None:
    """Write a ``(k, b)`` row-layout result into the ``(b, k)`` output block."""
    np.copyto(dest, rows.T)


def _axis_and_norm(v: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(``v / |v|``, ``|v|``) for each 3-vector along the last axis (the axis 0 for a zero
    vector), also where ``|v|^2`` underflows into the denormals (components below 1e-154:
    their squares, and quotients of denormals, keep too few bits) or overflows: those rows
    are scaled by their largest component first."""
    with np.errstate(over="ignore"):
        s = np.einsum("...i,...i->...", v, v)
    norm = np.sqrt(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        axis = np.where((norm > 0)[..., None], v / np.where(norm > 0, norm, 1.0)[..., None], 0.0)
    risky = (s < 1e-280) | np.isinf(s)
    if np.any(risky):
        norm, axis = np.array(norm), np.array(axis)
        rows = v[risky]
        big = np.max(np.abs(rows), axis=-1)
        ok = (big > 0) & np.isfinite(big)
        scaled = np.where(ok[:, None], rows / np.where(ok, big, 1.0)[:, None], 0.0)
        length = np.sqrt(np.einsum("ij,ij->i", scaled, scaled))
        norm[risky] = np.where(ok, big * length, norm[risky])
        axis[risky] = np.where(ok[:, None], scaled / np.where(ok, length, 1.0)[:, None], 0.0)
    return axis, norm


def _sinc(x: FloatArray) -> FloatArray:
    """``sin(x)/x`` with the limit 1 at ``x = 0`` (unnormalized sinc, no factor pi).

    Direct evaluation is accurate for every nonzero float: ``sin`` of a tiny argument is
    correctly rounded, so the quotient keeps full relative precision; only ``x == 0`` exactly
    needs the limit.
    """
    s = np.sin(x)
    return np.divide(s, x, out=np.ones_like(x), where=x != 0)


def _bad_index_message(bad: NDArray[np.bool_], what: str) -> str:
    idx = np.argwhere(bad)
    if bad.ndim == 1:
        items = [str(int(i[0])) for i in idx[:10]]
    else:
        items = [str(tuple(int(j) for j in i)) for i in idx[:10]]
    more = ", ..." if len(idx) > 10 else ""
    return f"Found {what} quaternions (indices [{', '.join(items)}{more}])."


def _check_norm(n: FloatArray) -> None:
    """Raise ValueError for zero (< ZERO_NORM) or non-finite norms."""
    finite = np.isfinite(n)
    if not finite.all():
        raise ValueError(_bad_index_message(~finite, "non-finite"))
    small = n < ZERO_NORM
    if small.any():
        raise ValueError(_bad_index_message(small, "zero norm"))


# --------------------------------------------------------------------------------------------
# basic algebra
# --------------------------------------------------------------------------------------------


def as_quat_array(q: ArrayLike, *, name: str = "q") -> FloatArray:
    """Convert to a float64 quaternion array, validating the shape.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Quaternions, x, y, z, w order.
    name : str
        Argument name used in the error message.

    Returns
    -------
    ndarray, shape (..., 4), float64
        `q` itself when it already is a float64 array (no copy).

    Raises
    ------
    ValueError
        ``"Expected `q` to have shape (..., 4), got (...)."`` when the last dimension is not 4.
    """
    return _as_float_array(q, 4, name)


def _mul_kernel(dest: FloatArray, p: FloatArray, q: FloatArray) -> None:
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    out = np.empty_like(p)
    x, y, z, w = out
    # x = pw qx + px qw + py qz - pz qy, and cyclically; w = pw qw - pv.qv
    np.multiply(pw, qx, out=x)
    x += px * qw
    x += py * qz
    x -= pz * qy
    np.multiply(pw, qy, out=y)
    y -= px * qz
    y += py * qw
    y += pz * qx
    np.multiply(pw, qz, out=z)
    z += px * qy
    z -= py * qx
    z += pz * qw
    np.multiply(pw, qw, out=w)
    w -= px * qx
    w -= py * qy
    w -= pz * qz
    _store(dest, out)


def multiply(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Hamilton product ``p * q``.

    With ``p = (u, a)`` and ``q = (v, b)`` (vector part, scalar part)::

        p q = (a v + b u + u x v,  a b - u . v)

    i.e. in components (x, y, z, w order)::

        x = pw qx + px qw + py qz - pz qy
        y = pw qy - px qz + py qw + pz qx
        z = pw qz + px qy - py qx + pz qw
        w = pw qw - px qx - py qy - pz qz

    As rotations, ``p * q`` applies ``q`` first, then ``p``.  Not commutative.

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        Quaternions (any norm), x, y, z, w; leading dimensions broadcast.

    Returns
    -------
    ndarray, shape (broadcast(...), 4)
    """
    p = as_quat_array(p, name="p")
    q = as_quat_array(q, name="q")
    lead = np.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    out = _rowwise(_mul_kernel, [_flat_rows(p, lead, 4), _flat_rows(q, lead, 4)], 4)
    return out.reshape(lead + (4,))


def conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate ``q* = (-v, w)``.  For a unit quaternion this is the inverse rotation.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = as_quat_array(q)
    out = q.copy()
    out[..., :3] *= -1.0
    return out


def negate(q: ArrayLike) -> FloatArray:
    """Negation ``-q = (-v, -w)``: the same rotation as ``q``, the other hemisphere of S^3.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    return -as_quat_array(q)


def dot(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """4-D dot product ``p . q = px qx + py qy + pz qz + pw qw``.

    For unit quaternions ``p . q = cos(phi)`` where ``phi`` is the angle between them on S^3,
    which is half the rotation angle of ``p^-1 q`` (up to the ``q ~ -q`` ambiguity).

    Parameters
    ----------
    p, q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (broadcast(...),)
    """
    p = as_quat_array(p, name="p")
    q = as_quat_array(q, name="q")
    return np.einsum("...i,...i->...", p, q)


def norm(q: ArrayLike) -> FloatArray:
    """Euclidean norm ``|q| = sqrt(x^2 + y^2 + z^2 + w^2)``.

    Finite quaternions whose squared norm overflows (components beyond about 1e154) are
    scaled by their largest component first, so their norm is finite too.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (...)
    """
    q = as_quat_array(q)
    with np.errstate(over="ignore"):
        out = np.sqrt(np.einsum("...i,...i->...", q, q))
    if np.isinf(out).any():  # one cheap pass; the rescue below is for huge components only
        out = np.array(out)
        big = np.isinf(out) & np.isfinite(q).all(axis=-1)
        rows = q[big] / np.max(np.abs(q[big]), axis=-1)[:, None]
        out[big] = np.max(np.abs(q[big]), axis=-1) * np.sqrt(np.einsum("ij,ij->i", rows, rows))
    return out


def normalize(q: ArrayLike) -> FloatArray:
    """Unit quaternion ``q / |q|``.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)

    Raises
    ------
    ValueError
        ``"Found zero norm quaternions (indices [...])."`` if any ``|q| < 1e-12``, or
        ``"Found non-finite quaternions (indices [...])."`` if any component is NaN/inf.
        The indices are positions in the leading dimensions.
    """
    q = as_quat_array(q)
    n = norm(q)
    _check_norm(n)
    return q / n[..., None]


def inverse(q: ArrayLike) -> FloatArray:
    """Multiplicative inverse ``q^-1 = q* / |q|^2`` (any nonzero norm).

    ``q q^-1 = q^-1 q = (0, 0, 0, 1)``.  For unit quaternions it equals the conjugate.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)

    Raises
    ------
    ValueError
        For zero-norm or non-finite quaternions (see :func:`normalize`).
    """
    q = as_quat_array(q)
    n2 = np.einsum("...i,...i->...", q, q)
    _check_norm(np.sqrt(n2))
    out = q / n2[..., None]
    out[..., :3] *= -1.0
    return out


def divide(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Right quotient ``p / q = p * q^-1`` (the lecture's ``q1/q2 = q1 q2^-1``).

    Because the product does not commute, ``p q^-1`` and ``q^-1 p`` differ; this is the
    right-division form, so ``divide(p, q) * q == p``.  For rotations, ``divide(p, q)`` is the
    rotation taking ``q`` to ``p`` in the fixed (world) frame.

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        ``q`` must be nonzero.

    Returns
    -------
    ndarray, shape (broadcast(...), 4)
    """
    return multiply(p, inverse(q))


# --------------------------------------------------------------------------------------------
# exp / log / power
# --------------------------------------------------------------------------------------------


def exp(q: ArrayLike) -> FloatArray:
    """Quaternion exponential.

    For ``q = (v, w)`` with ``theta = |v|``::

        exp(q) = e^w (sin(theta) v/theta,  cos(theta))

    evaluated as ``e^w (sinc(theta) v, cos(theta))`` with ``sinc(x) = sin(x)/x``, which has
    no division by ~0 for small ``theta``.  ``exp((theta/2) n, 0)`` is the rotation by
    ``theta`` about the unit axis ``n``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Any quaternion (the scalar part need not be 0).

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = as_quat_array(q)
    v = q[..., :3]
    theta = _axis_and_norm(v)[1]
    ew = np.exp(q[..., 3])
    out = np.empty(q.shape)
    out[..., :3] = v * (ew * _sinc(theta))[..., None]
    out[..., 3] = ew * np.cos(theta)
    return out


def log(q: ArrayLike) -> FloatArray:
    """Quaternion logarithm (principal branch).

    For ``q = (v, w)`` with ``|q| > 0``::

        log(q) = (phi v/|v|,  ln|q|),   phi = atan2(|v|, w)  in [0, pi]

    ``v/|v|`` times ``phi`` (atan2 keeps full relative precision for tiny ``|v|``; the norm
    is taken without underflow);
    when ``v = 0`` the vector part is 0, except for a negative real ``q``, where the axis is
    arbitrary and the x axis is used: ``log(-r) = (pi, 0, 0, ln r)``.  For a unit quaternion
    ``(sin(theta/2) n, cos(theta/2))`` this returns ``((theta/2) n, 0)``.  A zero quaternion
    gives a scalar part of ``-inf``.

    Parameters
    ----------
    q : array_like, shape (..., 4)

    Returns
    -------
    ndarray, shape (..., 4)
    """
    q = as_quat_array(q)
    v = q[..., :3]
    w = q[..., 3]
    axis, vn = _axis_and_norm(v)
    phi = np.arctan2(vn, w)
    out = np.empty(q.shape)
    # The axis times phi (phi / |v| would overflow for |v| in the denormals, phi near pi).
    out[..., :3] = axis * phi[..., None]
    neg_real = (vn == 0) & (w < 0)
    if np.any(neg_real):
        out[..., 0] = np.where(neg_real, np.pi, out[..., 0])
    with np.errstate(divide="ignore"):
        out[..., 3] = np.log(np.sqrt(vn * vn + w * w))
    return out


def power(q: ArrayLike, t: ArrayLike) -> FloatArray:
    """Quaternion power ``q^t = exp(t log q)``.

    For a unit quaternion ``q = (sin(theta/2) n, cos(theta/2))`` with ``theta`` in [0, 2 pi]::

        q^t = (sin(t theta/2) n, cos(t theta/2))

    the rotation by ``t theta`` about ``n`` (so ``power(q, 0.5)`` squared is ``q``, not
    ``-q``).  ``q`` and ``-q`` are the same rotation but give different powers for
    non-integer ``t``.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    t : array_like, shape (...)
        Real exponent, broadcast against the leading dimensions of `q`.

    Returns
    -------
    ndarray, shape (broadcast(...), 4)
    """
    lq = log(q)
    t = np.asarray(t, dtype=np.float64)
    return exp(lq * t[..., None])


# --------------------------------------------------------------------------------------------
# rotating vectors, distances
# --------------------------------------------------------------------------------------------


def _rotate_kernel(dest: FloatArray, q: FloatArray, v: FloatArray) -> None:
    ux, uy, uz, w = q
    vx, vy, vz = v
    # t = 2 (u x v)
    tx = uy * vz
    tx -= uz * vy
    tx *= 2.0
    ty = uz * vx
    ty -= ux * vz
    ty *= 2.0
    tz = ux * vy
    tz -= uy * vx
    tz *= 2.0
    out = np.empty_like(v)
    ox, oy, oz = out
    # r = v + w t + u x t
    np.multiply(w, tx, out=ox)
    ox += vx
    ox += uy * tz
    ox -= uz * ty
    np.multiply(w, ty, out=oy)
    oy += vy
    oy += uz * tx
    oy -= ux * tz
    np.multiply(w, tz, out=oz)
    oz += vz
    oz += ux * ty
    oz -= uy * tx
    _store(dest, out)


def rotate_vector(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Rotate vectors by unit quaternions (expanded sandwich formula).

    For a unit ``q = (u, w)``, ``q (v, 0) q^-1 = (v', 0)`` with::

        v' = v + 2 w (u x v) + 2 u x (u x v)

    evaluated as ``t = 2 (u x v)``, ``v' = v + w t + u x t`` (18 multiplies).  This equals
    ``(w^2 - u.u) v + 2 u (u.v) + 2 w (u x v)`` from the lecture.  `q` is assumed unit; it is
    not normalized (use :func:`rotate_vector_sandwich` for arbitrary nonzero `q`).

    Parameters
    ----------
    q : array_like, shape (..., 4)
        Unit quaternions, x, y, z, w.
    v : array_like, shape (..., 3)
        Vectors; leading dimensions broadcast against those of `q`.

    Returns
    -------
    ndarray, shape (broadcast(...), 3)
    """
    q = as_quat_array(q)
    v = _as_float_array(v, 3, "v")
    lead = np.broadcast_shapes(q.shape[:-1], v.shape[:-1])
    out = _rowwise(_rotate_kernel, [_flat_rows(q, lead, 4), _flat_rows(v, lead, 3)], 3)
    return out.reshape(lead + (3,))


def rotate_vector_sandwich(q: ArrayLike, v: ArrayLike) -> FloatArray:
    """Rotate vectors with the literal sandwich product ``q (v, 0) q^-1``.

    Works for any nonzero `q` (the norm cancels between ``q`` and ``q^-1``).  Slower than
    :func:`rotate_vector`; it exists as the textbook definition and a cross-check.

    Parameters
    ----------
    q : array_like, shape (..., 4)
    v : array_like, shape (..., 3)

    Returns
    -------
    ndarray, shape (broadcast(...), 3)
        Vector part of the product (its scalar part is 0 up to rounding).
    """
    q = as_quat_array(q)
    v = _as_float_array(v, 3, "v")
    pv = np.zeros(v.shape[:-1] + (4,))
    pv[..., :3] = v
    return multiply(multiply(q, pv), inverse(q))[..., :3]


def _sum4(r: FloatArray) -> FloatArray:
    """Sum of the four rows of a ``(4, b)`` block."""
    out = r[0] + r[1]
    out += r[2]
    out += r[3]
    return out


def _angle_kernel(dest: FloatArray, p: FloatArray, q: FloatArray) -> None:
    np2 = _sum4(p * p)
    nq2 = _sum4(q * q)
    bad = ~((np2 >= ZERO_NORM**2) & (nq2 >= ZERO_NORM**2) & np.isfinite(np2 + nq2))
    with np.errstate(divide="ignore", invalid="ignore"):  # bad rows raise in the caller
        # normalize both; put q on p's hemisphere (s = -1 for a negative dot, +1 otherwise)
        rp = 1.0 / np.sqrt(np2)
        rq = 1.0 / np.sqrt(nq2)
        rq *= np.where(_sum4(p * q) < 0, -1.0, 1.0)
        ph = p * rp
        qh = q * rq
        diff = ph - qh
        diff *= diff
        ph += qh
        ph *= ph
        out = np.arctan2(np.sqrt(_sum4(diff)), np.sqrt(_sum4(ph)))
    out *= 4.0
    dest[:, 0] = out
    dest[:, 1] = bad


def angle_between(p: ArrayLike, q: ArrayLike) -> FloatArray:
    """Rotation angle (radians, in [0, pi]) of the relative rotation between `p` and `q`.

    ``q`` and ``-q`` are the same rotation.  After normalizing both, with
    ``s = sign(p . q)`` (``s = +1`` when the dot is 0)::

        angle = 4 atan2(|p - s q|, |p + s q|)

    For unit quaternions at 4-D angle ``phi``, ``|p - q| = 2 sin(phi/2)`` and
    ``|p + q| = 2 cos(phi/2)``, and the rotation angle of ``p^-1 q`` is ``2 phi``.  Unlike
    ``2 acos(|p . q|)`` this keeps full precision for tiny angles (acos loses half the digits
    near 1) and near pi.

    Parameters
    ----------
    p, q : array_like, shape (..., 4)
        Nonzero quaternions (any norm); leading dimensions broadcast.

    Returns
    -------
    ndarray, shape (broadcast(...),)

    Raises
    ------
    ValueError
        For zero-norm or non-finite quaternions, as :func:`normalize`.
    """
    p = as_quat_array(p, name="p")
    q = as_quat_array(q, name="q")
    lead = np.broadcast_shapes(p.shape[:-1], q.shape[:-1])
    out = _rowwise(_angle_kernel, [_flat_rows(p, lead, 4), _flat_rows(q, lead, 4)], 2)
    if np.any(out[:, 1]):
        normalize(p)  # raise with the offending indices
        normalize(q)
    return np.ascontiguousarray(out[:, 0]).reshape(lead)


# --------------------------------------------------------------------------------------------
# sign fixing
# --------------------------------------------------------------------------------------------


def hemisphere_signs(q: ArrayLike, *, reference: ArrayLike | None = None) -> FloatArray:
    """Per-key factors (+1 or -1) that make a quaternion track sign-continuous.

    The sequential rule (see :func:`fix_signs`) is::

        c_0 = -1 if reference is given and q_0 . reference < 0, else +1
        c_i = -1 if (c_{i-1} q_{i-1}) . q_i < 0, else +1          (i >= 1)

    Vectorized with the parity trick: because ``(-a) . b = -(a . b)``, the fixed dot is
    ``c_{i-1} d_i`` with the raw dot ``d_i = q_{i-1} . q_i``, hence ``c_i = c_{i-1} sign(d_i)``
    and ``c`` is a cumulative product of the signs of the raw dots.  A dot that is exactly 0
    (or NaN) never flips, so there ``c_i = +1`` regardless of ``c_{i-1}``: the product restarts
    at every such key, which is handled by dividing by the running product at the last restart.
    O(n), no Python loop.

    Parameters
    ----------
    q : array_like, shape (n, 4)
        A track of quaternions (any norm), keys along axis 0.
    reference : array_like, shape (4,), optional
        If given, the first key is put on the reference's hemisphere.

    Returns
    -------
    ndarray, shape (n,)
        ``+1.0`` or ``-1.0``; ``q * c[:, None]`` is the fixed track.
    """
    q = as_quat_array(q)
    if q.ndim != 2:
        raise ValueError(f"Expected `q` to have shape (n, 4), got {q.shape}.")
    n = q.shape[0]
    if n == 0:
        return np.ones(0)
    d = np.einsum("ij,ij->i", q[1:], q[:-1])
    # step factor: -1 where the raw dot is negative, +1 otherwise (0 and NaN included)
    step = np.where(d < 0, -1.0, 1.0)
    first = 1.0
    if reference is not None:
        ref = as_quat_array(reference, name="reference")
        if ref.shape != (4,):
            raise ValueError(f"Expected `reference` to have shape (4,), got {ref.shape}.")
        first = -1.0 if float(np.dot(q[0], ref)) < 0 else 1.0
    signs = np.empty(n)
    signs[0] = first
    signs[1:] = step
    c = np.cumprod(signs, dtype=np.float64)
    restart = np.flatnonzero(~(d < 0) & ~(d > 0)) + 1  # keys whose raw dot is 0 or NaN
    if restart.size:
        # c_i must equal prod(step[r+1..i]) with c_r = +1 at the last restart r <= i:
        # divide by the running product at r (all values are +-1, so divide == multiply).
        last = np.zeros(n, dtype=np.intp)
        last[restart] = restart
        np.maximum.accumulate(last, out=last)
        has = last > 0
        c[has] *= c[last[has]]
    return c


def fix_signs(q: ArrayLike, *, reference: ArrayLike | None = None) -> tuple[FloatArray, int]:
    """Make a quaternion track sign-continuous (hemisphere fix).

    Along axis 0, negate ``q_i`` when ``q_i . fixed(q_{i-1}) < 0`` so that every consecutive
    dot of the result is ``>= 0`` and linear/slerp interpolation between keys takes the short
    way.  The first key is kept as is unless `reference` is given, in which case ``q_0`` is
    negated if ``q_0 . reference < 0``.  It never forces ``w >= 0`` (that would reintroduce
    flips).  A consecutive dot of exactly 0 (a 180 degree step, sign arbitrary) does not flip.
    No rotation changes: ``q`` and ``-q`` are the same rotation.  Vectorized (see
    :func:`hemisphere_signs`).

    For CUBICSPLINE tracks negate the tangents with their values: use
    ``hemisphere_signs(values)`` and multiply ``(a_k, v_k, b_k)`` by the same factor.

    Parameters
    ----------
    q : array_like, shape (n, 4)
        Only 2-D tracks are accepted (one track, keys along axis 0).
    reference : array_like, shape (4,), optional

    Returns
    -------
    fixed : ndarray, shape (n, 4)
        A new array.
    n_flipped : int
        Number of keys negated.
    """
    q = as_quat_array(q)
    c = hemisphere_signs(q, reference=reference)
    return q * c[:, None], int(np.count_nonzero(c < 0))


# --------------------------------------------------------------------------------------------
# interpolation between two quaternions
# --------------------------------------------------------------------------------------------


def _slerp_kernel(shortest: bool) -> Callable[..., None]:
    def kernel(dest: FloatArray, q0: FloatArray, q1: FloatArray, t: FloatArray) -> None:
        t = t[0]
        d = q0[0] * q1[0]
        d += q0[1] * q1[1]
        d += q0[2] * q1[2]
        d += q0[3] * q1[3]
        if shortest:
            # dot < 0: use -q1 (the same rotation, shorter arc); dot == 0 does not flip
            q1 = q1 * np.where(d < 0, -1.0, 1.0)
        diff = q0 - q1
        summ = q0 + q1
        diff *= diff
        summ *= summ
        a = diff[0] + diff[1]
        a += diff[2]
        a += diff[3]
        b = summ[0] + summ[1]
        b += summ[2]
        b += summ[3]
        # half angle phi = 2 atan2(|q0 - q1|, |q0 + q1|) (atan2 of squared norms' roots)
        phi = np.arctan2(np.sqrt(a), np.sqrt(b))
        phi *= 2.0
        inv_s = 1.0 / _sinc(phi)
        u = 1.0 - t
        # w0 = sin(u phi)/sin(phi) = u sinc(u phi)/sinc(phi), w1 likewise with t
        w0 = _sinc(u * phi)
        w0 *= inv_s
        w0 *= u
        w1 = _sinc(t * phi)
        w1 *= inv_s
        w1 *= t
        out = q0 * w0
        out += q1 * w1
        # renormalize away rounding; skip at the endpoints, which are returned exactly
        n2 = out * out
        nn = n2[0] + n2[1]
        nn += n2[2]
        nn += n2[3]
        scale = 1.0 / np.sqrt(nn)
        out *= scale
        ends = np.flatnonzero((t == 0.0) | (t == 1.0))
        if ends.size:
            te = t[ends]
            out[:, ends] = np.where(te == 0.0, q0[:, ends], q1[:, ends])
        _store(dest, out)

    return kernel


_SLERP_SHORT = _slerp_kernel(True)
_SLERP_LONG = _slerp_kernel(False)


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike, *, shortest: bool = True) -> FloatArray:
    """Spherical linear interpolation between unit quaternions.

    With ``phi`` the angle between ``q0`` and ``q1`` on S^3 (half the rotation angle)::

        slerp(q0, q1, t) = sin((1 - t) phi)/sin(phi) q0 + sin(t phi)/sin(phi) q1

    the great-circle arc traversed at constant angular speed: the rotation angle from ``q0``
    to the result is exactly ``t`` times the angle from ``q0`` to ``q1``.

    * ``shortest=True`` (glTF spec, Appendix C): if ``q0 . q1 < 0``, ``-q1`` is used (same
      rotation, shorter arc); ``q0 . q1 == 0`` does not flip.
    * ``phi = 2 atan2(|q0 - q1|, |q0 + q1|)``, accurate at every angle (no acos).
    * The weights are computed as ``(1 - t) sinc((1 - t) phi)/sinc(phi)`` and
      ``t sinc(t phi)/sinc(phi)`` with ``sinc(x) = sin(x)/x``: no division by ~0 for tiny
      angles (it tends to linear interpolation), no series cut-over needed.
    * The result is renormalized, except at ``t == 0`` and ``t == 1`` where ``q0`` and
      (the possibly negated) ``q1`` are returned exactly.
    * ``t`` outside [0, 1] extrapolates along the same great circle.
    * With ``shortest=False``, antipodal inputs (``q1 = -q0``) have no unique great circle:
      strictly between the ends the result is undefined (NaN, or ``±q0`` by rounding).

    Parameters
    ----------
    q0, q1 : array_like, shape (..., 4)
        Unit quaternions, x, y, z, w.
    t : array_like, shape (...)
        Interpolation parameter; all three broadcast over the leading dimensions.
    shortest : bool
        Pick the shorter arc (default), or interpolate the given signs as they are.

    Returns
    -------
    ndarray, shape (broadcast(...), 4)
    """
    q0 = as_quat_array(q0, name="q0")
    q1 = as_quat_array(q1, name="q1")
    t = np.asarray(t, dtype=np.float64)[..., None]
    lead = np.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], t.shape[:-1])
    ins = [_flat_rows(q0, lead, 4), _flat_rows(q1, lead, 4), _flat_rows(t, lead, 1)]
    out = _rowwise(_SLERP_SHORT if shortest else _SLERP_LONG, ins, 4)
    return out.reshape(lead + (4,))


def nlerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike, *, shortest: bool = True) -> FloatArray:
    """Normalized linear interpolation ``normalize((1 - t) q0 + t q1)``.

    Follows the same great circle as :func:`slerp` but not at constant speed (exact at the
    endpoints and the midpoint).  ``shortest=True`` negates ``q1`` when ``q0 . q1 < 0``.

    Parameters
    ----------
    q0, q1 : array_like, shape (..., 4)
        Unit quaternions.
    t : array_like, shape (...)
    shortest : bool

    Returns
    -------
    ndarray, shape (broadcast(...), 4)

    Raises
    ------
    ValueError
        If the interpolated quaternion is zero (``q1 = -q0`` with ``shortest=False`` at
        ``t = 0.5``).
    """
    q0 = as_quat_array(q0, name="q0")
    q1 = as_quat_array(q1, name="q1")
    t = np.asarray(t, dtype=np.float64)[..., None]
    if shortest:
        d = np.einsum("...i,...i->...", q0, q1)
        q1 = np.where((d < 0)[..., None], -q1, q1)
    return normalize((1.0 - t) * q0 + t * q1)
