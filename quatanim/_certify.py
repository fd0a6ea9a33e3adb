"""Error-bounded key placement: the certificate and the greedy, compiled in ``_kernels.c``.

The source curve of a track is given as a piecewise geodesic ("proxy"): breakpoints
``s[k]``, unit quaternions ``p[k]`` (x, y, z, w; consecutive dots >= 0) and per segment
the constant *spatial* angular velocity ``w[k] = rotvec(p[k+1] ⊗ p[k]⁻¹) / (s[k+1] − s[k])``
(rad/s, world frame), so ``q_ref(t) = exp(½ (t − s[k]) w[k]) ⊗ p[k]`` on segment k. That is
exactly glTF's LINEAR slerp between sign-fixed keys.

An output segment [Ta, Tb] with stored keys Qa, Qb is played by slerp as
``q_out(t) = exp(½ (t − Ta) Ω) ⊗ Qa``, Ω = rotvec(Qb ⊗ Qa⁻¹) / (Tb − Ta).

Certificate. For rotations P(t), Q(t) with spatial angular velocities ω_P, ω_Q, the
relative rotation Pᵀ Q turns with angular speed ‖ω_Q − ω_P‖, so the error angle
e(t) = ∠(q_ref(t), q_out(t)) is Lipschitz with constant D = ‖w[k] − Ω‖ on every piece
[τ_i, τ_{i+1}] between consecutive breakpoints (both velocities are constant there). Hence
on that piece

    max e ≤ (e(τ_i) + e(τ_{i+1}) + D · (τ_{i+1} − τ_i)) / 2,

and the segment's certified error is the max over its pieces. The bound is rigorous for a
piecewise-slerp source and uses the *difference* of angular velocities, so it is tight
where the output follows the motion well (D small) without any sub-sampling.
A player using nlerp adds at most ``nlerp_deviation(angle(Qa, Qb))``.

Vector channels (translation, scale, weights) are piecewise linear in and out, so their
error is piecewise linear between breakpoints and its maximum is at a breakpoint: exact.
"""

from __future__ import annotations

import numpy as np

from quatanim import _kernels, limits

ROTATION, VECTOR = 0, 1
_NO_TABLE = np.zeros(181)
_EMPTY_RATES = np.empty((0, 3))


def nlerp_deviation_table(steps: int = 181) -> np.ndarray:
    """Max angle (rad) between slerp and nlerp over u in [0, 1], for segment angles
    0°, 1°, ..., 180° (index = degrees). Monotone in the angle, so looking up the next
    whole degree above a segment's angle gives an upper bound."""
    theta = np.radians(np.arange(steps, dtype=np.float64))
    half = theta / 2
    u = np.linspace(0.0, 1.0, 4001)[:, None]
    beta = np.arctan2(u * np.sin(half), (1 - u) + u * np.cos(half))
    dev = 2 * np.max(np.abs(beta - u * half), axis=0)
    return dev * (1 + 1e-6) + 1e-12  # grid-sampling margin


_nlerp_table: np.ndarray | None = None


def nlerp_table() -> np.ndarray:
    """`nlerp_deviation_table()`, computed once (only certificates for nlerp use it)."""
    global _nlerp_table
    if _nlerp_table is None:
        _nlerp_table = nlerp_deviation_table()
    return _nlerp_table


def _table(nlerp: bool) -> np.ndarray:
    return nlerp_table() if nlerp else _NO_TABLE


def _f64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def source_rates(s: np.ndarray, p: np.ndarray) -> np.ndarray:
    """w[k]: spatial angular velocity (rad/s) of each source segment, shape (n-1, 3), for
    breakpoints `s` (n,) and sign-continuous unit quaternions `p` (n, 4)."""
    w = np.empty((max(len(s) - 1, 0), 3))
    _kernels.source_rates(_f64(s), _f64(p), w)
    return w


def prepare_rotation(values: np.ndarray) -> tuple[np.ndarray, int, float] | None:
    """Unit, sign-continuous keys (n, 4) from raw keys, the number of keys negated (the rule
    of `quat.fix_signs`) and the largest |norm − 1|; None when a key is zero or not finite
    (let `quat.normalize` report it)."""
    out = np.empty(values.shape)
    flips, deviation, ok = _kernels.prepare_rotation(_f64(values), out)
    return (out, flips, deviation) if ok else None


class CurveUndefinedError(ValueError):
    """A curved source has no value at `time` (s): squad through opposite points, or a
    CUBICSPLINE rotation through zero length (glTF players cannot normalize it)."""

    def __init__(self, time: float) -> None:
        super().__init__(f"the curve is undefined at {time!r} s")
        self.time = time


class ProxyLimitError(ValueError):
    """A dense proxy would need more than its `max_points` points: `time` (s) is the start
    of the key interval where they ran out, `points` how many were placed before it."""

    def __init__(self, time: float, points: int, max_points: int) -> None:
        super().__init__(f"more than {max_points} proxy points needed from {time!r} s")
        self.time = time
        self.points = points
        self.max_points = max_points


def _keys(times: bytearray, values: bytearray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Key times (m,) and values (m, width) from the kernels' float64 byte buffers."""
    return (
        np.frombuffer(times, dtype=np.float64),
        np.frombuffer(values, dtype=np.float64).reshape(-1, width),
    )


def dense_proxy(
    times: np.ndarray,
    *,
    cubic: np.ndarray | None = None,
    rotation: bool = False,
    squad: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    miss: float,
    max_pieces: int = limits.MAX_INTERVAL_KEYS,
    max_points: int | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Points on a curved source, dense enough that each chord between consecutive points
    misses the curve at its midpoint by at most `miss` (rad for rotations, else units).

    The curve is either glTF CUBICSPLINE data `cubic` (n, 3, k) on key `times` (n,)
    (normalized when `rotation`), or Shoemake's squad through sign-fixed unit keys with
    control points ``squad = (keys (n, 4), a (n-1, 4), b (n-1, 4))``. Each key interval
    starts with 4 uniform pieces and grows (at least doubling) until its chords are within
    `miss`, up to `max_pieces`. Point times are float32; rotations come out unit and
    sign-continuous. Returns (times (m,), values (m, k), largest midpoint miss kept).
    At most `max_points` points in all (default: no limit beyond `max_pieces` per interval);
    nothing beyond them is allocated.

    Raises
    ------
    CurveUndefinedError
        Where squad passes through opposite points or a CUBICSPLINE rotation through zero.
    ProxyLimitError
        When more than `max_points` points would be needed.
    """
    empty = np.empty(0)
    if squad is not None:
        keys, a, b = (_f64(x) for x in squad)
        width, kind, data = 4, 1, empty
    else:
        assert cubic is not None
        width, kind, data = cubic.shape[-1], 0, _f64(cubic)
        keys = a = b = empty
    n = len(times)
    cap = max(n - 1, 1) * max_pieces + 1
    points = cap if max_points is None else max(min(max_points, cap), 1)
    result = _kernels.dense_proxy(
        kind, rotation, _f64(times), width, data, keys, a, b, miss, max_pieces, points
    )
    if isinstance(result, float):
        raise CurveUndefinedError(result)
    if len(result) == 2:
        time, placed = result
        raise ProxyLimitError(float(time), int(placed), points)
    grid, values, worst, _ = result
    return (*_keys(grid, values, width), worst)


def _greedy(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    tol: float,
    nlerp: bool,
    max_step: float,
    bisect_steps: int,
    fit: bool,
    mode: int,
    lookahead: bool = False,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    width = p.shape[1]
    times, values, worst, where = _kernels.greedy(
        kind,
        _f64(s),
        _f64(p),
        _f64(w),
        width,
        tol,
        nlerp,
        max_step,
        bisect_steps,
        fit,
        mode,
        _table(nlerp),
        lookahead,
    )
    return (*_keys(times, values, width), worst, where)


def greedy_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    tol: float,
    nlerp: bool,
    max_step: float,
    bisect_steps: int,
    fit: bool,
    lookahead: bool = False,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Fewest-keys greedy placement of a rotation channel's output keys in continuous time.

    From each placed key the next one goes as far as the certificate allows (error ≤ `tol`
    rad, step ≤ `max_step` rad): on dense sources by root finding in continuous time from
    the previous segment's length; otherwise a search over source breakpoints galloping up
    or down from that length, a binary search in the bracket, then `bisect_steps` steps in
    continuous time inside the next source interval. Key values are float32 as stored,
    shifted off the curve when `fit` (towards the side the source bulges to, so that
    consecutive chords use the error band on both sides), and pulled back along the
    source's motion when they would end further than `max_step` from the previous key.
    A constant channel collapses to one key; when not even the next breakpoint certifies
    (a tolerance below what float32 can store) the key goes on the source there.

    With `lookahead` (and `fit`), each key tries 9 fits (0 to 1.5 times the chord's miss)
    and keeps the one from which the following plain step reaches furthest: about 20 times
    the work, typically a few percent fewer keys.
    Returns (times (m,), values (m, 4), max certified error (rad), where it peaks (s)).
    """
    return _greedy(ROTATION, s, p, w, tol, nlerp, max_step, bisect_steps, fit, 0, lookahead)


def greedy_vector(
    s: np.ndarray, v: np.ndarray, tol: float, mode: int, bisect_steps: int
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Greedy key placement for a linear vector channel (n, k): as `greedy_rotation`, with
    the exact piecewise-linear error in `mode` (0 Euclidean, 1 max relative per component,
    2 max absolute per component)."""
    return _greedy(VECTOR, s, v, _EMPTY_RATES, tol, False, np.inf, bisect_steps, False, mode)


def certify_output_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    times: np.ndarray,
    quats: np.ndarray,
    nlerp: bool,
    slack: float,
) -> tuple[float, float]:
    """Certified max error (rad) of a whole output track (keys `times` (m,), `quats` (m, 4)
    as stored) against the source, and where it peaks; a single key is a constant. `slack`
    (rad): how far above the largest evaluated error a piece's bound may stay."""
    return _kernels.certify_output(
        ROTATION,
        _f64(s),
        _f64(p),
        _f64(w),
        4,
        _f64(times),
        _f64(quats),
        nlerp,
        slack,
        0,
        _table(nlerp),
    )


def certify_output_vector(
    s: np.ndarray, v: np.ndarray, times: np.ndarray, vals: np.ndarray, mode: int
) -> tuple[float, float]:
    """Exact max error of a whole linear output vector track against the source."""
    return _kernels.certify_output(
        VECTOR,
        _f64(s),
        _f64(v),
        _EMPTY_RATES,
        v.shape[1],
        _f64(times),
        _f64(vals),
        False,
        0.0,
        mode,
        _NO_TABLE,
    )
