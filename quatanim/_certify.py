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
where the output follows the motion well (D small) without any sub-sampling. Where it is
too loose, branch and bound splits the piece; on a piece both curves are geodesics, so the
error is also at most max(e(τ_i), e(τ_{i+1}), (e(τ_i) + e(τ_{i+1}))/2 + 0.375 ‖w[k] × Ω‖ L²)
(``piece_convex``), a bound that shrinks with the square of a sub-piece's length L, is the
larger end value itself where the error changes along the piece, and ends the splitting early.
A player using nlerp adds at most ``nlerp_deviation(angle(Qa, Qb))``.

Vector channels (translation, scale, weights) are piecewise linear in and out, so their
error is piecewise linear between breakpoints and its maximum is at a breakpoint: exact.

Search cost. On a dense noisy source (every source key a breakpoint, about 30% of them
kept) the greedy tries about 8 trial segments per output key, each a few pieces long:
~3 galloping and bisecting over source keys, ~5 continuous-time steps by regula falsi
(Illinois rule) on the error across the last one or two source intervals, until the key
is within 2^-9 of an interval of where the error meets the tolerance. Trials only steer
the search; the key finally kept is certified in full.
- Float32 keys played by slerp: where every rotation of a trial is within 0.1 rad (less
  under a 0.1° tolerance) of the source at the segment's start, the trial is measured in
  rotation vectors relative to it, products by the Baker-Campbell-Hausdorff series to
  third order (``linear_trial``): no trigonometry, the certificate's values to within 4e-4
  of the tolerance. The key the search ends on is then certified exactly, and searched for
  again with exact trials where it does not certify (1 key in 190 on the bench's noisy
  capture: the search ends close to the tolerance).
- Otherwise trials run in "decide mode" (``certify_decide``): a piece whose Lipschitz bound
  is too loose is not refined when the convex bound shows that branch and bound would
  accept it, and is refined only if the trial's value is later needed (the same decisions
  and values as full refinement).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim import _kernels, limits

ROTATION, VECTOR = 0, 1
_NO_TABLE = np.zeros(181)
_EMPTY_RATES = np.empty((0, 3))

#: Value codecs of the kernels (how a key is stored, hence what a player decodes).
FLOAT32, SNORM16, SNORM8, QUAT, EXP, UNORM16, UNORM8 = range(7)


@dataclass(frozen=True)
class Codec:
    """How output keys are stored, so that the greedy and the certificate work on what a
    player decodes.

    `value`: FLOAT32 (keys are float32 values, rotations normalized: the default), SNORM16 /
    SNORM8 / UNORM16 / UNORM8 (normalized integers: c / 32767, c / 127, c / 65535, c / 255),
    QUAT (meshopt's QUATERNION filter at `bits`, 4..16, decoded to 4 x snorm16) or EXP
    (meshopt's EXPONENTIAL filter: integer mantissas times `steps`, one power of two per
    component). Keys of an integer codec are held as their codes (the integers as stored:
    QUATERNION filter input for QUAT, mantissas for EXP). `time_step`: keys at multiples of
    this power of two (seconds), except the source's first and last times; 0 for any float32
    time. `time_snap`: each key time moves back by at most this share of its segment to the
    dyadic with the fewest significant bits (float32 times that compress well). Rotation
    keys that do not decode to unit length are certified with the deviation of slerp between
    them as decoded (see ``nonunit_margin`` in _kernels.c).
    """

    value: int = FLOAT32
    bits: int = 0
    steps: tuple[float, ...] | None = None
    time_step: float = 0.0
    time_snap: float = 0.0

    def arg(self) -> tuple[int, int, np.ndarray | None, float, float] | None:
        if self == _PLAIN:
            return None
        steps = None if self.steps is None else np.array(self.steps, dtype=np.float64)
        return (self.value, self.bits, steps, self.time_step, self.time_snap)

    @property
    def plain(self) -> bool:
        """Float32 keys at any float32 time (the kernels' behaviour without a codec)."""
        return self == _PLAIN


_PLAIN = Codec()


def _codec_table(nlerp: bool, codec: Codec | None) -> np.ndarray:
    """The nlerp table: needed by nlerp certificates and by every integer codec (players may
    lerp close keys: see nonunit_margin)."""
    return nlerp_table() if nlerp or (codec is not None and not codec.plain) else _NO_TABLE


def encode_keys(kind: int, values: np.ndarray, codec: Codec) -> np.ndarray:
    """Codes (n, k) of keys `values` (n, k) (unit rotations, or vectors) stored with `codec`,
    as the greedy stores a proposed key."""
    values = _f64(values)
    width = values.shape[1]
    out = _kernels.encode_keys(kind, width, values, codec.arg())
    return np.frombuffer(out, dtype=np.float64).reshape(-1, width).copy()


def decode_keys(
    kind: int, codes: np.ndarray, codec: Codec
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a player decodes from stored `codes` (n, k): the values (rotations as decoded,
    not normalized), for rotations their lengths (1 for vectors), and how far apart (4-D
    chord, relative) decoders may place each key (QUATERNION filter keys with a product on
    a rounding tie; 0 otherwise)."""
    codes = _f64(codes)
    width = codes.shape[1]
    vals, lens, spreads = _kernels.decode_keys(kind, width, codes, codec.arg())
    return (
        np.frombuffer(vals, dtype=np.float64).reshape(-1, width).copy(),
        np.frombuffer(lens, dtype=np.float64).copy(),
        np.frombuffer(spreads, dtype=np.float64).copy(),
    )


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


def sample_slerp(s: np.ndarray, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`quatanim.interp.sample_linear_quat(s, p, t)` compiled, for n >= 2 keys: glTF LINEAR
    rotation samples (x, y, z, w), shape ``t.shape + (4,)``, by the same formula (the
    kernels' slerp: equal to rounding), the keys themselves at key times. Raises
    ValueError, as it does, for times not strictly increasing and finite."""
    tt = np.asarray(t, dtype=np.float64)
    out = np.empty(tt.shape + (4,))
    if not _kernels.sample_linear(True, _f64(s), _f64(p), _f64(tt).reshape(-1), out):
        raise ValueError("`times` must be strictly increasing (and finite).")
    return out


def sample_lerp(s: np.ndarray, v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """`quatanim.interp.sample_linear(s, v, t)` compiled, for n >= 2 keys: glTF LINEAR
    samples ``(1 - u) v_i + u v_{i+1}`` of vectors v (n, k), shape ``t.shape + (k,)``, the
    same values (same formula and segment search). Raises ValueError, as it does, for times
    not strictly increasing and finite."""
    tt = np.asarray(t, dtype=np.float64)
    values = _f64(v).reshape(len(s), -1)
    out = np.empty(tt.shape + (values.shape[1],))
    if not _kernels.sample_linear(False, _f64(s), values, _f64(tt).reshape(-1), out):
        raise ValueError("`times` must be strictly increasing (and finite).")
    return out


def world_pose(
    parents: np.ndarray, translation: np.ndarray, rotation: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Forward kinematics compiled (`quatanim.kinematics.world_transforms`'s): world
    positions (J, m, 3) and linear maps R·S (J, m, 3, 3) from local translations (J, m, 3),
    rotations (J, m, 4) x y z w and scales (J, m, 3); `parents` (J,) -1 for a root, every
    parent before its children. Each local rotation is `convert.matrix_from_quat`'s. None
    when a rotation is zero or not finite (let `convert.matrix_from_quat` report it)."""
    count, m = translation.shape[:2]
    position = np.empty((count, m, 3))
    matrix = np.empty((count, m, 3, 3))
    ok = _kernels.world_pose(
        _f64(parents), _f64(translation), _f64(rotation), _f64(scale), position, matrix
    )
    return (position, matrix) if ok else None


def piece_bounds(
    parents: np.ndarray,
    radius: np.ndarray,
    h: np.ndarray,
    margin: float,
    ends: Sequence[Sequence[np.ndarray]],
    clusters: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """`quatanim.posed`'s piece bounds compiled: (bound (J, k), displacement at the piece
    starts (J, k)) for k pieces of lengths `h`. `ends`: the source at the pieces' starts,
    the output there, the source at their ends and the output there, each as (local
    rotation (J, k, 4), translation (J, k, 3), scale (J, k, 3), world position (J, k, 3),
    world linear map (J, k, 3, 3)); `parents` (J,) -1 for a root; `radius` (J,) the bodies';
    every bound times 1 + `margin`. `clusters`, (offsets (J + 1,), rows (C, 4)): joint j's
    points as balls (centre, radius) in its frame, rows offsets[j] .. offsets[j + 1] (none:
    its ball about the origin), each within `radius` of the origin."""
    count, k = len(parents), h.shape[0]
    bound = np.empty((count, k))
    start = np.empty((count, k))
    arrays = [_f64(a) for end in ends for a in end]
    extra = () if clusters is None else (_f64(clusters[0]), _f64(clusters[1]))
    _kernels.piece_bounds(
        _f64(parents), _f64(radius), _f64(h), float(margin), arrays, bound, start, *extra
    )
    return bound, start


def sigma_max(m: np.ndarray) -> np.ndarray:
    """`quatanim.posed.sigma_max` compiled: the largest singular value of each 3×3 matrix of
    `m` (..., 3, 3), shape ``m.shape[:-2]``."""
    out = np.empty(m.shape[:-2])
    _kernels.sigma_max(_f64(m), out)
    return out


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
    misses the curve at its middle and quarters (and the chords next to the keys also at 2^-k
    of their length from the key, k = 3..10) by at most `miss` (rad for rotations, else
    units).

    The curve is either glTF CUBICSPLINE data `cubic` (n, 3, k) on key `times` (n,)
    (normalized when `rotation`), or Shoemake's squad through sign-fixed unit keys with
    control points ``squad = (keys (n, 4), a (n-1, 4), b (n-1, 4))``. Each key interval
    starts with 4 uniform pieces and grows (at least doubling) until its chords are within
    `miss`, up to `max_pieces`. Point times are float32; rotations come out unit and
    sign-continuous. Returns (times (m,), values (m, k), largest miss kept).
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
    grid, values, worst = result[:3]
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
    codec: Codec | None = None,
    linear: bool = True,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    width = p.shape[1]
    args: list[Any] = [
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
        _codec_table(nlerp, codec),
        lookahead,
    ]
    args.append(codec.arg() if codec is not None and not codec.plain else None)
    args.append(linear)
    times, values, worst, where, _ = _kernels.greedy(*args)
    return (*_keys(times, values, width), worst, where)


def greedy_stored(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray | None,
    tol: float,
    codec: Codec,
    *,
    nlerp: bool = False,
    max_step: float = np.inf,
    mode: int = 0,
    bisect_steps: int,
    fit: bool = True,
    lookahead: bool = False,
) -> tuple[np.ndarray, np.ndarray, float, float, float]:
    """`greedy_rotation` (kind ROTATION, rates `w`) or `greedy_vector` (kind VECTOR) with keys
    stored by `codec`: (times, codes, max certified error, where it peaks, the largest move
    of a kept key's value by storage (its rounding), in the channel's units)."""
    width = p.shape[1]
    rotation = kind == ROTATION
    times, values, worst, where, rounding = _kernels.greedy(
        kind,
        _f64(s),
        _f64(p),
        _f64(w) if rotation and w is not None else _EMPTY_RATES,
        width,
        tol,
        nlerp,
        max_step,
        bisect_steps,
        fit and rotation,
        mode,
        _codec_table(nlerp, codec),
        lookahead and rotation,
        codec.arg(),
    )
    return (*_keys(times, values, width), worst, where, rounding)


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
    codec: Codec | None = None,
    linear: bool = True,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Fewest-keys greedy placement of a rotation channel's output keys in continuous time.

    From each placed key the next one goes as far as the certificate allows (error ≤ `tol`
    rad, step ≤ `max_step` rad): on dense sources by root finding in continuous time from
    the previous segment's length; otherwise a search over source breakpoints galloping up
    or down from that length, a binary search in the bracket down to two intervals, then
    regula falsi in continuous time there (at most `bisect_steps` + 2 steps; it gets closer
    than `bisect_steps` steps of bisection). Key values are float32 as stored,
    shifted off the curve when `fit` (towards the side the source bulges to, so that
    consecutive chords use the error band on both sides), and pulled back along the
    source's motion when they would end further than `max_step` from the previous key.
    A constant channel collapses to one key; when not even the next breakpoint certifies
    (a tolerance below what float32 can store) the key goes on the source there.

    With `lookahead` (and `fit`), each key tries 9 fits (0 to 1.5 times the chord's miss)
    and keeps the one from which the following plain step reaches furthest: about 20 times
    the work, typically a few percent fewer keys.
    With a `codec`, keys are stored (and certified) as it stores them, at its time lattice.
    With `linear` (float32 keys played by slerp, no codec or lookahead), the search's trials
    on short segments (every rotation within 0.1 rad of the source at the segment's start)
    are measured in rotation vectors by the Baker-Campbell-Hausdorff series to third order,
    without trigonometry: they only steer the search, whose final key is certified exactly
    (and searched for again with exact trials when it does not certify). Dense capture then
    takes about 0.4 times as long, with about as many keys (1% fewer on the bench's noisy
    capture; 0.002% more over 2,650 varied generated tracks).
    Returns (times (m,), values (m, 4) (the codec's codes with one), max certified error
    (rad), where it peaks (s)).
    """
    return _greedy(
        ROTATION, s, p, w, tol, nlerp, max_step, bisect_steps, fit, 0, lookahead, codec, linear
    )


def greedy_vector(
    s: np.ndarray,
    v: np.ndarray,
    tol: float,
    mode: int,
    bisect_steps: int,
    codec: Codec | None = None,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Greedy key placement for a linear vector channel (n, k): as `greedy_rotation`, with
    the exact piecewise-linear error in `mode` (0 Euclidean, 1 max relative per component,
    2 max absolute per component)."""
    return _greedy(
        VECTOR, s, v, _EMPTY_RATES, tol, False, np.inf, bisect_steps, False, mode, False, codec
    )


def certify_output_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    times: np.ndarray,
    quats: np.ndarray,
    nlerp: bool,
    slack: float,
    codec: Codec | None = None,
) -> tuple[float, float]:
    """Certified max error (rad) of a whole output track (keys `times` (m,), `quats` (m, 4)
    as stored: unit float32 values, or the codes of `codec`) against the source, and where
    it peaks; a single key is a constant. `slack` (rad): how far above the largest
    evaluated error a piece's bound may stay."""
    args: list[Any] = [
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
        _codec_table(nlerp, codec),
    ]
    if codec is not None and not codec.plain:
        args.append(codec.arg())
    return _kernels.certify_output(*args)


def certify_output_vector(
    s: np.ndarray,
    v: np.ndarray,
    times: np.ndarray,
    vals: np.ndarray,
    mode: int,
    codec: Codec | None = None,
) -> tuple[float, float]:
    """Exact max error of a whole linear output vector track against the source (keys
    `vals` as stored: float32 values, or the codes of `codec`)."""
    args: list[Any] = [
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
        _codec_table(False, codec),
    ]
    if codec is not None and not codec.plain:
        args.append(codec.arg())
    return _kernels.certify_output(*args)


@dataclass
class Strand:
    """One channel of a shared-frames placement (`strip_frames`): its source (a piecewise
    geodesic with `rates`, or piecewise linear with `rates` None), tolerance (rad or
    units), vector `mode`, player and step limit, and codec."""

    s: np.ndarray
    p: np.ndarray
    rates: np.ndarray | None
    tol: float
    codec: Codec
    mode: int = 0
    nlerp: bool = False
    max_step: float = np.inf


def strip_frames(
    frames: np.ndarray, strands: list[Strand]
) -> tuple[np.ndarray, list[np.ndarray], list[float], list[float]]:
    """Keys for several channels at one set of frames (one time accessor for them all):
    from the first frame, each next kept frame is the furthest from which every channel's
    segment certifies within its tolerance (whole frames dropped together, as ACL's
    keyframe stripping). Each channel's key at a frame is its source value there, stored
    with its codec. Every channel must span exactly frames[0]..frames[-1].

    Returns (kept mask (nf,), every channel's codes at all frames (nf, k), each channel's
    certified max error over the kept frames, and where it peaks)."""
    channels = []
    for x in strands:
        rotation = x.rates is not None
        channels.append(
            (
                ROTATION if rotation else VECTOR,
                _f64(x.s),
                _f64(x.p),
                _EMPTY_RATES if x.rates is None else _f64(x.rates),
                x.p.shape[1],
                x.tol,
                x.nlerp,
                x.mode,
                x.max_step,
                nlerp_table(),
                x.codec.arg(),
            )
        )
    kept, codes, worst, where = _kernels.strip(_f64(frames), channels)
    mask = np.frombuffer(kept, dtype=np.uint8).astype(bool)
    arrays = [
        np.frombuffer(c, dtype=np.float64).reshape(len(frames), x.p.shape[1]).copy()
        for c, x in zip(codes, strands, strict=True)
    ]
    return mask, arrays, list(worst), list(where)
