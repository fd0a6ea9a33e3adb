"""Evaluation of keyed animation tracks with glTF 2.0 sampler semantics.

A track is ``times`` (n,) strictly increasing seconds and values, one per key.  Rotation values
are float64 ``(n, 4)`` quaternions in x, y, z, w order (see :mod:`quatanim.quat`).  Outside
``[times[0], times[-1]]`` every sampler clamps to the nearest end value (glTF: "the output
MUST be clamped"); nothing extrapolates.

* ``LINEAR``: component-wise lerp, or for rotations the per-segment shortest-arc slerp of the
  glTF specification, Appendix C.
* ``STEP``: the value of the last key at or before ``t``.
* ``CUBICSPLINE``: the glTF cubic Hermite spline (normalized for rotations).
* squad (not storable in glTF, used for smooth resampling of sources): Shoemake's spherical
  quadrangle interpolation with intermediates adapted to uneven key spacing (C1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from quatanim import quat

__all__ = [
    "angular_speed",
    "sample_cubic",
    "sample_linear",
    "sample_linear_quat",
    "sample_squad",
    "sample_step",
    "sample_track",
    "segment_index",
    "squad_control_points",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def _times(times: ArrayLike, *, min_keys: int = 1) -> FloatArray:
    tk = np.asarray(times, dtype=np.float64)
    if tk.ndim != 1 or tk.size < min_keys:
        raise ValueError(
            f"Expected `times` to have shape (n,) with n >= {min_keys}, got {tk.shape}."
        )
    if tk.size > 1 and not np.all(np.diff(tk) > 0):
        raise ValueError("`times` must be strictly increasing (and finite).")
    if not np.all(np.isfinite(tk)):
        raise ValueError("`times` must be finite.")
    return tk


def _values(values: ArrayLike, n: int, name: str = "values") -> FloatArray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    if v.shape[0] != n:
        raise ValueError(f"Expected `{name}` to have {n} keys along axis 0, got {v.shape}.")
    return v


def segment_index(times: ArrayLike, t: ArrayLike) -> tuple[IntArray, FloatArray]:
    """Key interval and local parameter of sample times.

    With ``tc = clip(t, times[0], times[-1])`` (glTF clamps outside the key range), ``i`` is
    the interval with ``times[i] <= tc <= times[i + 1]`` (the last interval for
    ``tc = times[-1]``) and::

        u = (tc - times[i]) / (times[i + 1] - times[i])   in [0, 1]

    Parameters
    ----------
    times : array_like, shape (n,)
        Strictly increasing key times, ``n >= 2`` (a single key is handled by the callers).
    t : array_like, shape (m,)
        Sample times (any shape; the outputs have the same shape).

    Returns
    -------
    i : ndarray of intp, shape (m,)
        In ``[0, n - 2]``.
    u : ndarray of float64, shape (m,)
        In ``[0, 1]``; exactly 0 at ``times[i]`` and exactly 1 at ``times[-1]``.
    """
    tk = _times(times, min_keys=2)
    tt = np.asarray(t, dtype=np.float64)
    tc = np.clip(tt, tk[0], tk[-1])
    i = np.searchsorted(tk, tc, side="right") - 1
    np.clip(i, 0, tk.size - 2, out=i)
    t0 = tk[i]
    u = (tc - t0) / (tk[i + 1] - t0)
    np.clip(u, 0.0, 1.0, out=u)
    return i.astype(np.intp, copy=False), u


def _constant(value: FloatArray, shape: tuple[int, ...]) -> FloatArray:
    return np.broadcast_to(value, shape + value.shape).copy()


def sample_linear_quat(times: ArrayLike, quats: ArrayLike, t: ArrayLike) -> FloatArray:
    """glTF LINEAR rotation sampling: per-segment shortest-arc slerp.

    Each segment decides its own sign from the raw keys, exactly as glTF players do
    (spec Appendix C: ``s = sign(q_k . q_{k+1})``); no global sign fix is applied, so a track
    with sign flips plays back the same as in a viewer.  See :func:`quatanim.quat.slerp`.

    Parameters
    ----------
    times : array_like, shape (n,)
    quats : array_like, shape (n, 4)
        Unit quaternions, x, y, z, w.
    t : array_like, shape (m,)

    Returns
    -------
    ndarray, shape (m, 4)
        At key times the keys themselves (or the negated key, if that segment flipped it).
    """
    tk = _times(times)
    q = quat.as_quat_array(quats, name="quats")
    if q.shape != (tk.size, 4):
        raise ValueError(f"Expected `quats` to have shape ({tk.size}, 4), got {q.shape}.")
    tt = np.asarray(t, dtype=np.float64)
    if tk.size == 1:
        return _constant(q[0], tt.shape)
    i, u = segment_index(tk, tt)
    return quat.slerp(q[i], q[i + 1], u, shortest=True)


def sample_linear(times: ArrayLike, values: ArrayLike, t: ArrayLike) -> FloatArray:
    """glTF LINEAR sampling for non-rotation values: ``(1 - u) v_i + u v_{i+1}``.

    The two-term form is exact at both keys.

    Parameters
    ----------
    times : array_like, shape (n,)
    values : array_like, shape (n, k)
        (``(n,)`` is treated as ``(n, 1)``.)
    t : array_like, shape (m,)

    Returns
    -------
    ndarray, shape (m, k)
    """
    tk = _times(times)
    v = _values(values, tk.size)
    tt = np.asarray(t, dtype=np.float64)
    if tk.size == 1:
        return _constant(v[0], tt.shape)
    i, u = segment_index(tk, tt)
    u = u[..., None]
    return (1.0 - u) * v[i] + u * v[i + 1]


def sample_step(times: ArrayLike, values: ArrayLike, t: ArrayLike) -> FloatArray:
    """glTF STEP sampling: the value of the last key with ``times[i] <= t`` (clamped).

    Parameters
    ----------
    times : array_like, shape (n,)
    values : array_like, shape (n, k)
    t : array_like, shape (m,)

    Returns
    -------
    ndarray, shape (m, k)
        Before ``times[0]`` the first value.
    """
    tk = _times(times)
    v = _values(values, tk.size)
    tt = np.asarray(t, dtype=np.float64)
    i = np.searchsorted(tk, tt, side="right") - 1
    np.clip(i, 0, tk.size - 1, out=i)
    return v[i]


def sample_cubic(
    times: ArrayLike, values: ArrayLike, t: ArrayLike, *, normalize_quat: bool = False
) -> FloatArray:
    """glTF CUBICSPLINE sampling (cubic Hermite with tangents in units per second).

    Key ``k`` stores ``[a_k, v_k, b_k]`` (in-tangent, value, out-tangent).  On the interval
    ``[t_k, t_{k+1}]`` with ``t_d = t_{k+1} - t_k`` and ``s = (t - t_k)/t_d``::

        v(t) = (2s^3 - 3s^2 + 1) v_k + t_d (s^3 - 2s^2 + s) b_k
             + (-2s^3 + 3s^2) v_{k+1} + t_d (s^3 - s^2) a_{k+1}

    For rotations (`normalize_quat`) the result is normalized, as the spec requires.

    Parameters
    ----------
    times : array_like, shape (n,)
    values : array_like, shape (n, 3, k)
        ``values[:, 0]`` in-tangents, ``values[:, 1]`` values, ``values[:, 2]`` out-tangents.
        The flat glTF layout ``(3 n, k)`` is accepted too.
    t : array_like, shape (m,)
    normalize_quat : bool
        Normalize the result (``k`` must be 4).

    Returns
    -------
    ndarray, shape (m, k)
    """
    tk = _times(times)
    n = tk.size
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 2 and v.shape[0] == 3 * n:
        v = v.reshape(n, 3, v.shape[1])
    if v.ndim != 3 or v.shape[:2] != (n, 3):
        raise ValueError(f"Expected `values` to have shape ({n}, 3, k), got {v.shape}.")
    tt = np.asarray(t, dtype=np.float64)
    if n == 1:
        out = _constant(v[0, 1], tt.shape)
    else:
        i, s = segment_index(tk, tt)
        td = (tk[i + 1] - tk[i])[..., None]
        s = s[..., None]
        s2 = s * s
        s3 = s2 * s
        out = (
            (2.0 * s3 - 3.0 * s2 + 1.0) * v[i, 1]
            + td * (s3 - 2.0 * s2 + s) * v[i, 2]
            + (-2.0 * s3 + 3.0 * s2) * v[i + 1, 1]
            + td * (s3 - s2) * v[i + 1, 0]
        )
    return quat.normalize(out) if normalize_quat else out


def squad_control_points(times: ArrayLike, quats: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Shoemake squad intermediate points for unevenly spaced keys.

    The keys are first sign-fixed (:func:`quatanim.quat.fix_signs`).  With ``R_i`` the fixed
    keys and ``dt_i = t_{i+1} - t_i``, for segment ``i`` (from ``R_i`` to ``R_{i+1}``)::

        A_i = R_i exp( [-log(R_i^-1 R_{i+1}) + log(R_{i-1}^-1 R_i) (dt_i/dt_{i-1})] / 4 )
        B_i = R_{i+1} exp( -[log(R_{i+1}^-1 R_{i+2}) (dt_i/dt_{i+1}) - log(R_i^-1 R_{i+1})] / 4 )

    with ``A_0 = R_0`` and ``B_{n-2} = R_{n-1}`` at the ends.  These are numpy-quaternion's
    ``squad`` formulas (its ``A[i]``, ``B[i]``); scaling the neighbour's logarithm by the
    interval ratio makes the angular velocity continuous across keys for uneven spacing.
    (``R^-1`` is the conjugate, the keys being unit.)

    Parameters
    ----------
    times : array_like, shape (n,)
        ``n >= 2``.
    quats : array_like, shape (n, 4)
        Unit quaternions.

    Returns
    -------
    a, b : ndarray, shape (n - 1, 4)
        The control points of each segment: segment ``i`` is the squad of
        ``(R_i, A_i, B_i, R_{i+1})``.
    """
    tk = _times(times, min_keys=2)
    q = _fixed_keys(tk, quats)
    return _squad_points(tk, q)


def _fixed_keys(tk: FloatArray, quats: ArrayLike) -> FloatArray:
    q = quat.as_quat_array(quats, name="quats")
    if q.shape != (tk.size, 4):
        raise ValueError(f"Expected `quats` to have shape ({tk.size}, 4), got {q.shape}.")
    fixed, _ = quat.fix_signs(quat.normalize(q))
    return fixed


def _squad_points(tk: FloatArray, q: FloatArray) -> tuple[FloatArray, FloatArray]:
    dt = np.diff(tk)
    # l_i = log(R_i^-1 R_{i+1}) for each segment i (vector part only: unit keys)
    rel = quat.log(quat.multiply(quat.conjugate(q[:-1]), q[1:]))
    a = q[:-1].copy()
    b = q[1:].copy()
    if tk.size > 2:
        # interior: A_i for i = 1..n-2, B_i for i = 0..n-3
        ta = (-rel[1:] + rel[:-1] * (dt[1:] / dt[:-1])[:, None]) * 0.25
        a[1:] = quat.multiply(q[1:-1], quat.exp(ta))
        tb = -(rel[1:] * (dt[:-1] / dt[1:])[:, None] - rel[:-1]) * 0.25
        b[:-1] = quat.multiply(q[1:-1], quat.exp(tb))
    return a, b


def sample_squad(times: ArrayLike, quats: ArrayLike, t: ArrayLike) -> FloatArray:
    """Squad (spherical quadrangle) rotation interpolation, C1 across keys.

    On segment ``i`` with local parameter ``u`` (see :func:`segment_index`)::

        squad(u) = slerp(slerp(R_i, R_{i+1}, u), slerp(A_i, B_i, u), 2u(1 - u))

    with the control points of :func:`squad_control_points`.  The keys are sign-fixed first
    and the three slerps use the stored signs (``shortest=False``): re-picking the short arc
    independently inside a segment could jump.  Passes through every key (as a rotation: the
    returned quaternion may be the negated key), clamps outside the key range, reduces to
    slerp for two keys, and its angular velocity is continuous across keys.

    Parameters
    ----------
    times : array_like, shape (n,)
    quats : array_like, shape (n, 4)
    t : array_like, shape (m,)

    Returns
    -------
    ndarray, shape (m, 4)
    """
    tk = _times(times)
    q = _fixed_keys(tk, quats)
    tt = np.asarray(t, dtype=np.float64)
    if tk.size == 1:
        return _constant(q[0], tt.shape)
    a, b = _squad_points(tk, q)
    i, u = segment_index(tk, tt)
    p = quat.slerp(q[i], q[i + 1], u, shortest=False)
    c = quat.slerp(a[i], b[i], u, shortest=False)
    return quat.slerp(p, c, 2.0 * u * (1.0 - u), shortest=False)


def sample_track(
    times: ArrayLike,
    values: ArrayLike,
    interpolation: str,
    t: ArrayLike,
    *,
    path: str,
) -> FloatArray:
    """Evaluate a glTF animation sampler.

    Parameters
    ----------
    times : array_like, shape (n,)
    values : array_like
        ``(n, k)`` for LINEAR and STEP; ``(n, 3, k)`` (or the flat ``(3 n, k)``) for
        CUBICSPLINE.
    interpolation : {"LINEAR", "STEP", "CUBICSPLINE"}
    t : array_like, shape (m,)
    path : str
        The channel's target path.  ``"rotation"`` uses the quaternion rules (slerp for
        LINEAR, normalized Hermite for CUBICSPLINE); any other path (translation, scale,
        weights) interpolates component-wise.

    Returns
    -------
    ndarray, shape (m, k), float64
        A single key gives a constant track.
    """
    rotation = path == "rotation"
    if interpolation == "LINEAR":
        if rotation:
            return sample_linear_quat(times, values, t)
        return sample_linear(times, values, t)
    if interpolation == "STEP":
        return sample_step(times, values, t)
    if interpolation == "CUBICSPLINE":
        return sample_cubic(times, values, t, normalize_quat=rotation)
    raise ValueError(
        f"unknown interpolation {interpolation!r}: expected LINEAR, STEP or CUBICSPLINE"
    )


def angular_speed(times: ArrayLike, quats: ArrayLike) -> FloatArray:
    """Angular speed (rad/s) of each LINEAR (slerp) segment.

    Slerp turns at a constant rate, ``angle_between(q_i, q_{i+1}) / (t_{i+1} - t_i)``, where the
    angle (in [0, pi]) is that of the shortest arc, which LINEAR playback takes.

    Parameters
    ----------
    times : array_like, shape (n,)
    quats : array_like, shape (n, 4)

    Returns
    -------
    ndarray, shape (n - 1,)
    """
    tk = _times(times)
    q = quat.as_quat_array(quats, name="quats")
    if q.shape != (tk.size, 4):
        raise ValueError(f"Expected `quats` to have shape ({tk.size}, 4), got {q.shape}.")
    return quat.angle_between(q[:-1], q[1:]) / np.diff(tk)


def cubic_derivative(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """d/dt of the glTF CUBICSPLINE Hermite (before any normalization), shape (m, k); a
    single key is a constant (derivative 0), and so is the curve before its first key and
    after its last (players hold the end values there, whatever the outer tangents)."""
    if len(times) < 2:
        return np.zeros((len(t), values.shape[-1]))
    t = np.asarray(t, dtype=np.float64)
    held = (t < times[0]) | (t > times[-1])
    i, u = segment_index(times, t)
    td = (times[i + 1] - times[i])[:, None]
    u = u[:, None]
    vk, bk = values[i, 1], values[i, 2]
    vk1, ak1 = values[i + 1, 1], values[i + 1, 0]
    d = (
        (6 * u**2 - 6 * u) * vk
        + td * (3 * u**2 - 4 * u + 1) * bk
        + (-6 * u**2 + 6 * u) * vk1
        + td * (3 * u**2 - 2 * u) * ak1
    )
    return np.where(held[:, None], 0.0, d / td)
