"""Compiled kernels for error-bounded key placement (numba when available, else Python).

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

import math
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

# numba compiles the kernels; without it they run as (slow) Python. The first time numba
# loads a kernel, its array-math registry probes for scipy's BLAS, importing all of
# scipy.linalg (~0.2 s of every resample's start-up). These kernels use no linear algebra,
# so unless scipy is already loaded the probe runs now with scipy hidden — the answer numba
# gets when scipy is not installed — and scipy imports normally afterwards.
_hide_scipy = "scipy" not in sys.modules
if _hide_scipy:
    sys.modules["scipy"] = None  # type: ignore[assignment]
try:
    import numba.np.arraymath  # noqa: F401  (runs the BLAS probe)
    from numba import njit as _njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised only without numba
    HAVE_NUMBA = False
finally:
    if _hide_scipy:
        sys.modules.pop("scipy", None)


def _jit(func: Callable[..., Any]) -> Callable[..., Any]:
    # fastmath without nnan/ninf (the kernels compare against math.inf): contraction and
    # reassociation change results at the 1e-16 level, far below the float32 margin.
    if HAVE_NUMBA:
        return _njit(cache=True, nogil=True, fastmath={"contract", "reassoc", "arcp", "nsz"})(func)
    return func


# -- nlerp deviation table ----------------------------------------------------------------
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


NLERP_TABLE = nlerp_deviation_table()
#: Fraction of the on-curve chord's largest miss by which a fitted key moves off the curve.
FIT_SHIFT = 0.5


# -- quaternion scalars ---------------------------------------------------------------------
@_jit
def _qmul(
    ax: float, ay: float, az: float, aw: float, bx: float, by: float, bz: float, bw: float
) -> tuple[float, float, float, float]:
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


@_jit
def _exp_apply(
    vx: float, vy: float, vz: float, dt: float, q: np.ndarray
) -> tuple[float, float, float, float]:
    """exp(½ dt v) ⊗ q for a rotation-vector rate v (rad/s)."""
    return _exp4(vx, vy, vz, dt, q[0], q[1], q[2], q[3])


@_jit
def _exp4(
    vx: float, vy: float, vz: float, dt: float, qx: float, qy: float, qz: float, qw: float
) -> tuple[float, float, float, float]:
    """`_exp_apply` on scalars."""
    hx, hy, hz = 0.5 * dt * vx, 0.5 * dt * vy, 0.5 * dt * vz
    h2 = hx * hx + hy * hy + hz * hz
    if h2 < 2.5e-3:
        # Half angle below 0.05 rad (the usual case: short pieces): Taylor series of cos
        # and sinc, truncation error below 1e-16.
        c = 1.0 - h2 / 2.0 * (1.0 - h2 / 12.0 * (1.0 - h2 / 30.0 * (1.0 - h2 / 56.0)))
        s = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0 * (1.0 - h2 / 42.0 * (1.0 - h2 / 72.0)))
    else:
        half = math.sqrt(h2)
        c = math.cos(half)
        s = math.sin(half) / half
    return _qmul(s * hx, s * hy, s * hz, c, qx, qy, qz, qw)


@_jit
def _angle(
    ax: float, ay: float, az: float, aw: float, bx: float, by: float, bz: float, bw: float
) -> float:
    """Rotation angle between two unit quaternions: 2 atan2(‖vec(a* b)‖, |w(a* b)|)."""
    rx, ry, rz, rw = _qmul(-ax, -ay, -az, aw, bx, by, bz, bw)
    v = math.sqrt(rx * rx + ry * ry + rz * rz)
    w = abs(rw)
    if v < 0.05 * w:
        # Small angles (the usual case): atan series in r = v/w, error below r^11/11.
        r = v / w
        r2 = r * r
        return 2.0 * r * (1.0 - r2 * (1.0 / 3.0 - r2 * (0.2 - r2 * (1.0 / 7.0 - r2 / 9.0))))
    return 2.0 * math.atan2(v, w)


@_jit
def _rotvec_rate(qa: np.ndarray, qb: np.ndarray, dt: float) -> tuple[float, float, float, float]:
    """(Ω, angle): spatial angular velocity taking qa to qb in dt (shortest arc), and the angle."""
    return _rate4(qa[0], qa[1], qa[2], qa[3], qb[0], qb[1], qb[2], qb[3], dt)


@_jit
def _rate4(
    ax: float,
    ay: float,
    az: float,
    aw: float,
    bx: float,
    by: float,
    bz: float,
    bw: float,
    dt: float,
) -> tuple[float, float, float, float]:
    """`_rotvec_rate` on scalars (no arrays: this runs in the innermost loops)."""
    rx, ry, rz, rw = _qmul(bx, by, bz, bw, -ax, -ay, -az, aw)
    if rw < 0:
        rx, ry, rz, rw = -rx, -ry, -rz, -rw
    vn = math.sqrt(rx * rx + ry * ry + rz * rz)
    angle = 2.0 * math.atan2(vn, rw)
    scale = angle / vn / dt if vn > 1e-12 else 2.0 / dt
    return rx * scale, ry * scale, rz * scale, angle


@_jit
def source_rates(s: np.ndarray, p: np.ndarray) -> np.ndarray:
    """w[k]: spatial angular velocity (rad/s) of each source segment, shape (n-1, 3)."""
    n = s.shape[0]
    w = np.zeros((max(n - 1, 0), 3))
    for k in range(n - 1):
        wx, wy, wz, _ = _rotvec_rate(p[k], p[k + 1], s[k + 1] - s[k])
        w[k, 0], w[k, 1], w[k, 2] = wx, wy, wz
    return w


@_jit
def _seg_of(s: np.ndarray, t: float, hint: int) -> int:
    """Index k with s[k] <= t < s[k+1] (clamped to [0, n-2]), searching forward from hint."""
    n = s.shape[0]
    k = hint
    if k < 0:
        k = 0
    while k > 0 and s[k] > t:
        k -= 1
    while k < n - 2 and s[k + 1] <= t:
        k += 1
    return k


@_jit
def _ref_at(
    s: np.ndarray, p: np.ndarray, w: np.ndarray, t: float, k: int
) -> tuple[float, float, float, float]:
    if s.shape[0] == 1:
        return p[0, 0], p[0, 1], p[0, 2], p[0, 3]
    return _exp_apply(w[k, 0], w[k, 1], w[k, 2], t - s[k], p[k])


@_jit
def _stored(x: float, y: float, z: float, w: float, ref: np.ndarray, out: np.ndarray) -> None:
    """Round to float32 as glTF stores it, renormalize, and put on ref's hemisphere."""
    x32, y32, z32, w32 = np.float32(x), np.float32(y), np.float32(z), np.float32(w)
    fx, fy, fz, fw = float(x32), float(y32), float(z32), float(w32)
    nrm = math.sqrt(fx * fx + fy * fy + fz * fz + fw * fw)
    fx, fy, fz, fw = fx / nrm, fy / nrm, fz / nrm, fw / nrm
    if fx * ref[0] + fy * ref[1] + fz * ref[2] + fw * ref[3] < 0:
        fx, fy, fz, fw = -fx, -fy, -fz, -fw
    out[0], out[1], out[2], out[3] = fx, fy, fz, fw


@_jit
def _piece_bound(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    k: int,
    ta: float,
    qa: np.ndarray,
    ox: float,
    oy: float,
    oz: float,
    t0: float,
    e0: float,
    t1: float,
    e1: float,
    d: float,
    limit: float,
    slack: float,
    stack: np.ndarray,
) -> tuple[float, float]:
    """Certified max error on one piece [t0, t1] (one source segment k, one output segment),
    by branch and bound: the Lipschitz bound (e0 + e1 + d·h)/2 is accepted when it is within
    `limit` and within `slack` of the larger endpoint error; otherwise the piece is split at
    its midpoint (the error there is evaluated exactly). Returns (bound, where), or a value
    above `limit` as soon as one is proven or the bound cannot be brought under it."""
    top = 0
    stack[0, 0], stack[0, 1], stack[0, 2], stack[0, 3] = t0, e0, t1, e1
    worst = max(e0, e1)
    where = t0 if e0 >= e1 else t1
    depth_cap = stack.shape[0] - 2
    while top >= 0:
        a, ea, b, eb = stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3]
        top -= 1
        bound = max(0.5 * (ea + eb + d * (b - a)), ea, eb)
        hi = max(ea, eb)
        if bound <= limit and (
            bound - hi <= slack or top >= depth_cap - 1 or b - a <= 1e-12 * max(1.0, abs(b))
        ):
            if bound > worst:
                worst, where = bound, 0.5 * (a + b)
            continue
        if hi > limit or top >= depth_cap - 1 or b - a <= 1e-12 * max(1.0, abs(b)):
            return max(bound, hi), 0.5 * (a + b)
        m = 0.5 * (a + b)
        rx, ry, rz, rw = _ref_at(s, p, w, m, k)
        qx, qy, qz, qw = _exp_apply(ox, oy, oz, m - ta, qa)
        em = _angle(rx, ry, rz, rw, qx, qy, qz, qw)
        top += 1
        stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = a, ea, m, em
        top += 1
        stack[top, 0], stack[top, 1], stack[top, 2], stack[top, 3] = m, em, b, eb
    return worst, where


@_jit
def certify_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    qa: np.ndarray,
    tb: float,
    qb: np.ndarray,
    ka: int,
    limit: float,
    nlerp: bool,
    max_step: float,
    slack: float,
) -> tuple[float, float]:
    """Certified max error (rad) of the output segment (ta, qa)–(tb, qb) against the source,
    and where the bound peaks. Stops early (returning a value > limit) once the error is
    proven above `limit`; a step longer than `max_step` returns +inf. `slack` (rad) is how
    far above the largest evaluated error a piece's bound may stay (smaller = tighter
    reported bound, more evaluations)."""
    dt = tb - ta
    ox, oy, oz, seg_angle = _rotvec_rate(qa, qb, dt)
    if seg_angle > max_step:
        return math.inf, ta
    extra = 0.0
    if nlerp:
        deg = min(int(math.ceil(math.degrees(seg_angle))), 180)
        extra = NLERP_TABLE[deg]
    inner = limit - extra
    stack = np.empty((0, 4))  # allocated when a piece needs branch and bound
    n = s.shape[0]
    k = _seg_of(s, ta, ka)
    rx, ry, rz, rw = _ref_at(s, p, w, ta, k)
    e_prev = _angle(rx, ry, rz, rw, qa[0], qa[1], qa[2], qa[3])
    worst = e_prev
    worst_t = ta
    tau_prev = ta
    while tau_prev < tb:
        # The next breakpoint: the end of source segment k, or tb.
        if k + 1 < n and s[k + 1] < tb:
            tau = s[k + 1]
            rx, ry, rz, rw = p[k + 1, 0], p[k + 1, 1], p[k + 1, 2], p[k + 1, 3]
        else:
            tau = tb
            rx, ry, rz, rw = _ref_at(s, p, w, tb, k)
        qx, qy, qz, qw = _exp_apply(ox, oy, oz, tau - ta, qa)
        e = _angle(rx, ry, rz, rw, qx, qy, qz, qw)
        if n > 1:
            dx, dy, dz = w[k, 0] - ox, w[k, 1] - oy, w[k, 2] - oz
        else:
            dx, dy, dz = -ox, -oy, -oz
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        hi = max(e_prev, e)
        bound = max(0.5 * (e_prev + e + d * (tau - tau_prev)), hi)
        if bound <= inner and bound - hi <= slack:
            where = 0.5 * (tau_prev + tau)  # the Lipschitz bound suffices (the usual case)
        else:
            if stack.shape[0] == 0:
                stack = np.empty((50, 4))
            bound, where = _piece_bound(
                s, p, w, k, ta, qa, ox, oy, oz, tau_prev, e_prev, tau, e, d, inner, slack, stack
            )
        if bound > worst:
            worst, worst_t = bound, where
            if worst > inner:
                return worst + extra, worst_t
        e_prev = e
        tau_prev = tau
        if tau < tb and k < n - 2:
            k += 1
    return worst + extra, worst_t


@_jit
def _next_time(ta: float, tb: float) -> float:
    """tb rounded to float32 (glTF stores times as float32), strictly after ta."""
    t = float(np.float32(tb))
    if t <= ta:
        t = float(np.nextafter(np.float32(ta), np.float32(np.inf)))
    return t


@_jit
def _candidate(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    tb: float,
    fit: bool,
    hint: int,
    qa: np.ndarray,
    out: np.ndarray,
) -> None:
    """The stored key value proposed at tb for a segment starting at ta.

    On the curve (``fit`` False), or shifted towards the side the source bulges to between
    ta and tb by half the chord's midpoint miss: consecutive chords then use the error band
    on both sides of the curve (for steady curvature the chord error halves, so segments
    can be about √2 longer). The certificate still checks the actual stored keys.
    """
    kb = _seg_of(s, tb, hint)
    x, y, z, ww = _ref_at(s, p, w, tb, kb)
    if fit:
        ka = _seg_of(s, ta, hint)
        ax, ay, az, aw = _ref_at(s, p, w, ta, ka)
        ox, oy, oz, _ = _rate4(ax, ay, az, aw, x, y, z, ww, tb - ta)
        # Where the on-curve chord misses the source most: a source key (corner) inside,
        # or the midpoint when there is none.
        best = -1.0
        bx = by = bz = 0.0
        k = ka
        tm = 0.5 * (ta + tb)
        if kb - ka > 8:
            k = s.shape[0]  # long spans of dense keys: the midpoint shows the bulge well
        n = s.shape[0]
        while True:
            if k + 1 < n - 1 and s[k + 1] < tb:
                tau = s[k + 1]
                rx, ry, rz, rw = p[k + 1, 0], p[k + 1, 1], p[k + 1, 2], p[k + 1, 3]
            else:
                tau = tm
                rx, ry, rz, rw = _ref_at(s, p, w, tm, _seg_of(s, tm, ka))
                if best >= 0:
                    break
            cx, cy, cz, cw = _exp4(ox, oy, oz, tau - ta, ax, ay, az, aw)
            vx, vy, vz, ang = _rate4(cx, cy, cz, cw, rx, ry, rz, rw, 1.0)
            if ang > best:
                best = ang
                bx, by, bz = vx, vy, vz
            if tau == tm:
                break
            k += 1
        x, y, z, ww = _exp4(bx, by, bz, FIT_SHIFT, x, y, z, ww)
    _stored(x, y, z, ww, qa, out)


@_jit
def _certify_constant(s: np.ndarray, p: np.ndarray, q: np.ndarray) -> tuple[float, float]:
    """Largest angle between the piecewise-slerp source and the constant q: on each source
    segment the error is Lipschitz with the segment's angular speed."""
    n = s.shape[0]
    worst = 0.0
    where = s[0]
    e_prev = _angle(p[0, 0], p[0, 1], p[0, 2], p[0, 3], q[0], q[1], q[2], q[3])
    for k in range(n - 1):
        e = _angle(p[k + 1, 0], p[k + 1, 1], p[k + 1, 2], p[k + 1, 3], q[0], q[1], q[2], q[3])
        seg = _angle(
            p[k, 0], p[k, 1], p[k, 2], p[k, 3], p[k + 1, 0], p[k + 1, 1], p[k + 1, 2], p[k + 1, 3]
        )
        bound = 0.5 * (e_prev + e + seg)
        bound = max(bound, e)
        if bound > worst:
            worst = bound
            where = 0.5 * (s[k] + s[k + 1])
        e_prev = e
    return worst, where


@_jit
def certify_output_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    times: np.ndarray,
    quats: np.ndarray,
    nlerp: bool,
    slack: float,
) -> tuple[float, float]:
    """Certified max error (rad) of a whole output track (keys `times`, `quats`, already as
    stored) against the source: the max over its segments. A single key is a constant."""
    if times.shape[0] == 1:
        return _certify_constant(s, p, quats[0])
    worst = 0.0
    where = times[0]
    ka = 0
    for i in range(times.shape[0] - 1):
        ka = _seg_of(s, times[i], ka)
        e, t = certify_rotation(
            s,
            p,
            w,
            times[i],
            quats[i],
            times[i + 1],
            quats[i + 1],
            ka,
            math.inf,
            nlerp,
            math.inf,
            slack,
        )
        if e > worst:
            worst, where = e, t
    return worst, where


# -- vector channels ----------------------------------------------------------------------
@_jit
def _vec_ref(s: np.ndarray, v: np.ndarray, t: float, k: int, out: np.ndarray) -> None:
    if s.shape[0] == 1:
        out[:] = v[0]
        return
    u = (t - s[k]) / (s[k + 1] - s[k])
    if u < 0.0:
        u = 0.0
    elif u > 1.0:
        u = 1.0
    for c in range(v.shape[1]):
        out[c] = v[k, c] + u * (v[k + 1, c] - v[k, c])


@_jit
def _vec_err(a: np.ndarray, b: np.ndarray, mode: int) -> float:
    """0: Euclidean distance; 1: max relative per component; 2: max absolute per component."""
    if mode == 0:
        acc = 0.0
        for c in range(a.shape[0]):
            acc += (a[c] - b[c]) ** 2
        return math.sqrt(acc)
    worst = 0.0
    for c in range(a.shape[0]):
        d = abs(a[c] - b[c])
        if mode == 1:
            d /= max(abs(a[c]), 1e-6)
        worst = max(worst, d)
    return worst


@_jit
def certify_vector(
    s: np.ndarray,
    v: np.ndarray,
    ta: float,
    va: np.ndarray,
    tb: float,
    vb: np.ndarray,
    ka: int,
    mode: int,
    limit: float,
) -> tuple[float, float]:
    """Exact max error of the linear output segment against the piecewise-linear source:
    both are linear between breakpoints, so the error peaks at a breakpoint."""
    n = s.shape[0]
    ref = np.empty(v.shape[1])
    out = np.empty(v.shape[1])
    k = _seg_of(s, ta, ka)
    worst = 0.0
    where = ta
    tau = ta
    while True:
        _vec_ref(s, v, tau, k, ref)
        u = (tau - ta) / (tb - ta)
        for c in range(v.shape[1]):
            out[c] = va[c] + u * (vb[c] - va[c])
        e = _vec_err(ref, out, mode)
        if e > worst:
            worst, where = e, tau
            if worst > limit:
                return worst, where
        if tau >= tb:
            break
        nxt = s[k + 1] if k + 1 < n else tb
        tau = tb if nxt >= tb else nxt
        if tau < tb and k < n - 2:
            k += 1
    return worst, where


@_jit
def _stored_vec(src: np.ndarray, out: np.ndarray) -> None:
    for c in range(src.shape[0]):
        out[c] = float(np.float32(src[c]))


@_jit
def certify_output_vector(
    s: np.ndarray, v: np.ndarray, times: np.ndarray, vals: np.ndarray, mode: int
) -> tuple[float, float]:
    """Exact max error of a whole linear output vector track against the source."""
    if times.shape[0] == 1:
        worst = 0.0
        where = s[0]
        for k in range(s.shape[0]):
            e = _vec_err(v[k], vals[0], mode)
            if e > worst:
                worst, where = e, s[k]
        return worst, where
    worst = 0.0
    where = times[0]
    ka = 0
    for i in range(times.shape[0] - 1):
        ka = _seg_of(s, times[i], ka)
        e, t = certify_vector(
            s, v, times[i], vals[i], times[i + 1], vals[i + 1], ka, mode, math.inf
        )
        if e > worst:
            worst, where = e, t
    return worst, where


# -- greedy placement (rotations and vectors) ----------------------------------------------
ROTATION, VECTOR = 0, 1


@_jit
def _propose(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    tb: float,
    fit: bool,
    hint: int,
    qa: np.ndarray,
    out: np.ndarray,
) -> None:
    """The stored value proposed for an output key at tb (segment starting at ta, qa)."""
    if kind == ROTATION:
        _candidate(s, p, w, ta, tb, fit, hint, qa, out)
    else:
        _vec_ref(s, p, tb, _seg_of(s, tb, hint), out)
        _stored_vec(out, out)


@_jit
def _check(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    qa: np.ndarray,
    tb: float,
    qb: np.ndarray,
    ka: int,
    limit: float,
    nlerp: bool,
    max_step: float,
    mode: int,
) -> tuple[float, float]:
    """Certified error of one output segment: `certify_rotation` or `certify_vector`."""
    if kind == ROTATION:
        return certify_rotation(s, p, w, ta, qa, tb, qb, ka, limit, nlerp, max_step, math.inf)
    return certify_vector(s, p, ta, qa, tb, qb, ka, mode, limit)


@_jit
def _constant_error(
    kind: int, s: np.ndarray, p: np.ndarray, q: np.ndarray, mode: int
) -> tuple[float, float]:
    """Error of keeping the single value q over the whole source."""
    if kind == ROTATION:
        return _certify_constant(s, p, q)
    worst = 0.0
    where = s[0]
    for k in range(s.shape[0]):
        e = _vec_err(p[k], q, mode)
        if e > worst:
            worst, where = e, s[k]
    return worst, where


@_jit
def _continuous_search(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    qa: np.ndarray,
    guess: float,
    end: float,
    tol: float,
    nlerp: bool,
    max_step: float,
    fit: bool,
    mode: int,
    ka: int,
    qb: np.ndarray,
    qt: np.ndarray,
) -> tuple[bool, float, float, float]:
    """Dense sources: find the segment end in continuous time directly, from the previous
    segment's length `guess`, with the error's power-law growth (e ~ L^k) as the model.
    At most 4 certifications; returns (found, t, error, where) with the value in `qt`."""
    lo_l, lo_e = 0.0, 0.0
    hi_l, hi_e = math.inf, math.inf
    length = guess
    found = False
    good_t = ta
    good_e = 0.0
    good_where = ta
    for _ in range(4):
        tb = _next_time(ta, min(ta + length, end))
        length = tb - ta
        _propose(kind, s, p, w, ta, tb, fit, ka, qa, qb)
        e, where = _check(kind, s, p, w, ta, qa, tb, qb, ka, tol, nlerp, max_step, mode)
        if e <= tol:
            found = True
            good_t, good_e, good_where = tb, e, where
            qt[:] = qb
            lo_l, lo_e = length, e
            if tb >= end:
                break
        else:
            hi_l, hi_e = length, e
        if hi_l < math.inf and lo_l > 0.0 and hi_l - lo_l <= 0.05 * lo_l:
            break
        # Next length: where the power law through the known points reaches 0.98 tol.
        target = 0.98 * tol
        if lo_l > 0.0 and hi_l < math.inf and hi_e < math.inf and lo_e > 0.0 and hi_e > lo_e:
            k = min(max(math.log(hi_e / lo_e) / math.log(hi_l / lo_l), 1.0), 4.0)
            nxt = lo_l * (target / lo_e) ** (1.0 / k)
            nxt = min(max(nxt, lo_l + 0.1 * (hi_l - lo_l)), lo_l + 0.9 * (hi_l - lo_l))
        elif lo_l > 0.0:  # only passes so far: grow
            ratio = (target / lo_e) ** 0.5 if lo_e > 0.0 else 1.5
            nxt = lo_l * min(max(ratio, 1.05), 1.5)
            if hi_l < math.inf:
                nxt = min(nxt, 0.5 * (lo_l + hi_l))
        else:  # only failures so far: shrink
            ratio = (target / hi_e) ** 0.5 if hi_e < math.inf else 0.5
            nxt = hi_l * min(max(ratio, 0.5), 0.95)
        length = nxt
    return found, good_t, good_e, good_where


@_jit
def _breakpoint_search(
    kind: int,
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    ta: float,
    qa: np.ndarray,
    ka: int,
    span: int,
    tol: float,
    nlerp: bool,
    max_step: float,
    bisect_steps: int,
    fit: bool,
    mode: int,
    qb: np.ndarray,
    qt: np.ndarray,
) -> tuple[float, float, float, int]:
    """The next key for sparse sources: search the source breakpoints from the previous
    segment's length `span`, galloping up or down, binary search in the bracket, then a
    few steps in continuous time inside the next source interval. When nothing certifies,
    the next breakpoint on the source. Returns (t, error, where, span) with the value in
    `qt`."""
    n = s.shape[0]
    j0 = ka + 1  # the first breakpoint strictly after ta
    while j0 < n - 1 and s[j0] <= ta:
        j0 += 1
    good_t = -1.0
    good_e = 0.0
    good_where = ta
    j_ok = -1
    j_fail = n
    e_fail = math.inf
    j = min(j0 + span - 1, n - 1)
    step = 1
    while True:
        tb = _next_time(ta, s[j])
        _propose(kind, s, p, w, ta, tb, fit, j - 1, qa, qb)
        e, where = _check(kind, s, p, w, ta, qa, tb, qb, ka, tol, nlerp, max_step, mode)
        if e <= tol:
            j_ok = j
            good_t, good_e, good_where = tb, e, where
            qt[:] = qb
            if j == n - 1 or j_fail < n:
                break
            j = min(j + step, n - 1)
        else:
            j_fail = j
            e_fail = e
            if j_ok >= 0 or j == j0:
                break
            j = max(j - step, j0)
        step *= 2
    if j_ok >= 0 and j_fail < n:
        lo, hi = j_ok, j_fail
        while hi - lo > 1:
            mid = (lo + hi) // 2
            tb = _next_time(ta, s[mid])
            _propose(kind, s, p, w, ta, tb, fit, mid - 1, qa, qb)
            e, where = _check(kind, s, p, w, ta, qa, tb, qb, ka, tol, nlerp, max_step, mode)
            if e <= tol:
                lo = mid
                good_t, good_e, good_where = tb, e, where
                qt[:] = qb
            else:
                hi = mid
                e_fail = e
        j_ok = lo
    if j_ok < n - 1:
        # Continuous time up to the next breakpoint; it gains at most one source
        # interval, so fewer steps when the segment already spans many.
        steps = bisect_steps if j_ok - j0 < 4 else min(bisect_steps, 2)
        lo_t = good_t if j_ok >= 0 else ta
        hi_t = s[j_ok + 1] if j_ok >= 0 else s[j0]
        e_lo, e_hi = good_e, e_fail
        for it in range(steps):
            frac = 0.5
            if it == 0 and j_ok >= 0 and e_hi > e_lo > 0.0 and e_hi < math.inf:
                # First guess from the error's growth with segment length between the
                # bracket's ends (a power law e ~ L^k), aiming just under the tolerance.
                l_lo, l_hi = lo_t - ta, hi_t - ta
                k = math.log(e_hi / e_lo) / math.log(l_hi / l_lo)
                k = min(max(k, 1.0), 4.0)
                guess = l_lo * (0.98 * tol / e_lo) ** (1.0 / k)
                frac = min(max((guess - l_lo) / (l_hi - l_lo), 0.1), 0.9)
            mid_t = _next_time(ta, lo_t + frac * (hi_t - lo_t))
            if mid_t >= hi_t or mid_t <= lo_t:
                break
            _propose(kind, s, p, w, ta, mid_t, fit, ka, qa, qb)
            e, where = _check(kind, s, p, w, ta, qa, mid_t, qb, ka, tol, nlerp, max_step, mode)
            if e <= tol:
                lo_t = mid_t
                good_t, good_e, good_where = mid_t, e, where
                qt[:] = qb
                e_lo = e
            else:
                hi_t = mid_t
                e_hi = e
        if good_t <= ta:
            # Nothing certified: the next breakpoint, on the source (see docstring).
            good_t = _next_time(ta, s[j0])
            _propose(kind, s, p, w, ta, good_t, False, j0 - 1, qa, qt)
            good_e, good_where = _check(
                kind, s, p, w, ta, qa, good_t, qt, ka, math.inf, nlerp, math.inf, mode
            )
    return good_t, good_e, good_where, max(1, j_ok - j0 + 1) if j_ok >= 0 else 1


@_jit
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
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Fewest-keys greedy placement of output keys in continuous time.

    From each placed key the next one goes as far as the certificate allows: a search over
    source breakpoints starting from the previous segment's length (motion is locally
    similar) and galloping up or down, a binary search in the bracket, then bisection in
    continuous time inside the next source interval. A constant channel collapses to one
    key. When not even the next breakpoint certifies (a tolerance below what float32 can
    store), the key goes on the source at that breakpoint, so there are never more output
    keys than source keys (plus the splits of steps longer than `max_step`).
    Returns (times, values, max certified error, where it peaks).
    """
    n, width = s.shape[0], p.shape[1]
    times = np.empty(2 * n + 2)
    vals = np.empty((2 * n + 2, width))
    qa = np.empty(width)
    qb = np.empty(width)
    qt = np.empty(width)
    _propose(kind, s, p, w, s[0], s[0], False, 0, p[0], qa)
    ta = s[0]
    times[0] = ta
    vals[0] = qa
    if n == 1:
        return times[:1].copy(), vals[:1].copy(), 0.0, ta
    e0, t0 = _constant_error(kind, s, p, qa, mode)
    if e0 <= tol:
        return times[:1].copy(), vals[:1].copy(), e0, t0
    m = 1
    worst = 0.0
    worst_t = ta
    end = s[n - 1]
    ka = 0
    span = 1
    prev_len = 0.0
    while ta < end:
        ka = _seg_of(s, ta, ka)
        found = False
        if span >= 8 and prev_len > 0.0:
            found, good_t, good_e, good_where = _continuous_search(
                kind, s, p, w, ta, qa, prev_len, end, tol, nlerp, max_step, fit, mode, ka, qb, qt
            )
            if found:
                span = max(1, _seg_of(s, good_t, ka) - ka)
        if not found:
            good_t, good_e, good_where, span = _breakpoint_search(
                kind,
                s,
                p,
                w,
                ta,
                qa,
                ka,
                span,
                tol,
                nlerp,
                max_step,
                bisect_steps,
                fit,
                mode,
                qb,
                qt,
            )
        prev_len = good_t - ta
        times[m] = good_t
        vals[m] = qt
        m += 1
        if m >= times.shape[0]:
            times = np.concatenate((times, np.empty(times.shape[0])))
            vals = np.concatenate((vals, np.empty((vals.shape[0], width))))
        if good_e > worst:
            worst, worst_t = good_e, good_where
        ta = good_t
        qa[:] = qt
    return times[:m].copy(), vals[:m].copy(), worst, worst_t


@_jit
def greedy_rotation(
    s: np.ndarray,
    p: np.ndarray,
    w: np.ndarray,
    tol: float,
    nlerp: bool,
    max_step: float,
    bisect_steps: int,
    fit: bool,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Greedy key placement for a rotation channel (see `_greedy`); values are quaternions,
    key values shifted off the curve when `fit` (see `_candidate`)."""
    return _greedy(ROTATION, s, p, w, tol, nlerp, max_step, bisect_steps, fit, 0)


@_jit
def greedy_vector(
    s: np.ndarray, v: np.ndarray, tol: float, mode: int, bisect_steps: int
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Greedy key placement for a linear vector channel (see `_greedy`, `_vec_err` modes)."""
    return _greedy(VECTOR, s, v, np.empty((0, 3)), tol, False, math.inf, bisect_steps, False, mode)
