"""Resampling: new keys for every channel, uniform (``fps``) or error-bounded (``tolerance``).

The *source curve* is what a glTF player shows for the input (``method="slerp"``: spec
slerp for LINEAR, steps for STEP, normalized Hermite for CUBICSPLINE) or Shoemake's squad
through the keys (``method="squad"``, C1; translation and scale get a matching C1 Hermite
with tangents from uneven three-point differences; weights stay linear).

Output keys are LINEAR (STEP channels stay STEP, keeping only the keys where the value
changes). With a tolerance, keys go at arbitrary float32 times so that the output *as a
player interpolates it* stays within the tolerance of the source at every instant: see
`quatanim._certify` for the certificate (rigorous for piecewise-slerp / piecewise-linear
sources; for CUBICSPLINE and squad sources the source is first replaced by a dense
piecewise-geodesic proxy whose own deviation, estimated at the middle and quarters of its
pieces and near the keys at 2^-k of the pieces next to them, is added).

The keys a file's values ask for (``--fps`` grids, proxy points, keys added in steps over
180°) are bounded by `quatanim.limits`: `resample_clip` takes them from the file's
`limits.KeyBudget` and raises `InputError` beyond it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim import checks, interp, limits, quat
from quatanim.limits import ChannelLimit
from quatanim.model import Clip, Track
from quatanim.options import (  # noqa: F401  (the options are declared with the others)
    DEFAULT_SCALE_TOLERANCE,
    DEFAULT_TOLERANCE_DEG,
    DEFAULT_TRANSLATION_TOLERANCE,
    DEFAULT_WEIGHTS_TOLERANCE,
    MAX_STEP_LIMIT_DEG,
    ResampleOptions,
)

#: Share of the tolerance given to a dense proxy of a curved source (cubic, squad).
PROXY_SHARE = 0.05
#: Margin for float32 storage effects not modelled exactly (renormalization), radians.
FLOAT32_MARGIN_RAD = math.radians(1e-5)
#: How far above the largest evaluated error a reported --fps bound may stay, radians.
REPORT_SLACK_RAD = math.radians(1e-4)
#: Bisection steps when extending an output segment in continuous time: 1/256 of a source
#: interval. 14 steps gave the same key counts (within 0.3%) at up to twice the time where
#: nearly every source key is needed.
BISECT_STEPS = 8

VECTOR_MODE = {"translation": 0, "scale": 1, "weights": 2}
UNITS = {"rotation": "deg", "translation": "units", "scale": "relative", "weights": "weight"}


class SourceCurveError(ValueError):
    """The source curve of a track cannot be evaluated somewhere: a rotation key of zero
    length, squad's two inner slerps meeting at opposite quaternions (keys flipping back and
    forth by 180°: no arc between them), or a CUBICSPLINE rotation through zero length
    (players cannot normalize it).

    Attributes: `track` (the track) and `time` (s, the first such time found).
    """

    def __init__(self, track: Track, time: float, message: str) -> None:
        super().__init__(f"{track.target} {track.path}: {message}")
        self.track = track
        self.time = time

    @classmethod
    def undefined_curve(cls, track: Track, method: str, time: float) -> SourceCurveError:
        if method == "squad":
            return cls(
                track,
                time,
                f"the squad curve is undefined at {time:.9g} s (its inner arcs meet at "
                "opposite points there, as keys flipping 180° back and forth can make "
                "them); expected keys that do not flip back and forth, or use --method slerp",
            )
        return cls(
            track,
            time,
            f"the CUBICSPLINE curve passes through zero length at {time:.9g} s, where players "
            "cannot normalize it; expected tangents that keep it away from zero",
        )


def check_rotation_keys(track: Track) -> None:
    """Refuse rotation keys that are no rotation (`checks`: not finite, or zero):
    `SourceCurveError`."""
    keys = track.key_values
    problem = checks.rotation_key_problem(keys)
    if problem is not None:
        assert problem.key is not None
        i = problem.key
        raise SourceCurveError(
            track,
            float(track.times[i]),
            f"key {i} at {float(track.times[i]):.9g} s has zero length or is not finite; "
            "expected a rotation quaternion",
        )


def _check_curve(track: Track, method: str, times: np.ndarray, values: np.ndarray) -> None:
    """Refuse non-finite samples of the source curve (see `SourceCurveError`)."""
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if bad.size:
        raise SourceCurveError.undefined_curve(track, method, float(times[bad[0]]))


@dataclass
class ChannelReport:
    """What resampling did to one channel (one row of ``--report``)."""

    animation: str | None
    target: str
    path: str
    interpolation_in: str
    interpolation_out: str
    keys_before: int
    keys_after: int
    max_error: float
    unit: str
    max_error_time: float
    sign_flips_fixed: int = 0
    collapsed: bool = False
    bound: str = "rigorous"
    warning: str | None = None
    #: Keys beyond the channel's own its work made (proxy points, --fps step midpoints):
    #: what it used of its share (`limits.run_in_shares`); not part of the report.
    generated: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "animation": self.animation,
            "target": self.target,
            "path": self.path,
            "interpolation_in": self.interpolation_in,
            "interpolation_out": self.interpolation_out,
            "keys_before": self.keys_before,
            "keys_after": self.keys_after,
            "max_error": self.max_error,
            "unit": self.unit,
            "max_error_time": self.max_error_time,
            "sign_flips_fixed": self.sign_flips_fixed,
            "collapsed": self.collapsed,
            "bound": self.bound,
            "warning": self.warning,
        }


@dataclass
class Proxy:
    """A source curve as a piecewise geodesic (rotation) or piecewise line (vectors)."""

    times: np.ndarray  # (n,) float32-exact float64
    values: np.ndarray  # (n, k); rotations sign-continuous unit quaternions
    rates: np.ndarray | None = None  # rotations: (n-1, 3) spatial angular velocity
    error: float = 0.0  # deviation of the proxy from the true source (kernel units)
    flips: int = 0
    exact: bool = True


# -- source curves ------------------------------------------------------------------------
def source_sampler(track: Track, method: str):
    """A function t -> values (m, k) evaluating the source curve of `track`."""
    if method == "squad" and track.interpolation != "STEP" and track.key_count > 1:
        if track.path == "rotation":
            keys = quat.normalize(track.key_values)
            return lambda t: interp.sample_squad(track.times, keys, t)
        if track.path in ("translation", "scale"):
            cubic = hermite_values(track.times, track.key_values)
            return lambda t: interp.sample_cubic(track.times, cubic, t)
    return lambda t: interp.sample_track(
        track.times, track.values, track.interpolation, t, path=track.path
    )


def hermite_values(times: np.ndarray, values: np.ndarray) -> np.ndarray:
    """CUBICSPLINE (n, 3, k) data of the C1 cubic through `values` at uneven `times`.

    Tangents: the uneven-spacing three-point derivative
    m_k = (Δ_{k-1} d_k + Δ_k d_{k-1}) / (Δ_{k-1} + Δ_k), d_k = (v_{k+1} - v_k)/Δ_k,
    one-sided at the ends (units per second, as glTF stores tangents).
    """
    dt = np.diff(times)[:, None]
    slopes = np.diff(values, axis=0) / dt
    tangents = np.empty_like(values)
    tangents[0], tangents[-1] = slopes[0], slopes[-1]
    if len(values) > 2:
        tangents[1:-1] = (dt[:-1] * slopes[1:] + dt[1:] * slopes[:-1]) / (dt[:-1] + dt[1:])
    return np.stack([tangents, values, tangents], axis=1)


def _f32(t: np.ndarray) -> np.ndarray:
    return np.asarray(t, dtype=np.float32).astype(np.float64)


def proxy_is_exact(track: Track, method: str) -> bool:
    """Whether `build_proxy` takes the source's own keys as the curve (LINEAR slerp, LINEAR
    weights, one key): such a proxy does not depend on the tolerance, so one serves every
    tolerance a track is placed at."""
    return (
        track.interpolation == "LINEAR"
        and method == "slerp"
        or (track.path == "weights" and track.interpolation == "LINEAR")
        or track.key_count == 1
    )


def build_proxy(
    track: Track, method: str, tolerance: float, *, max_points: int | None = None
) -> Proxy:
    """The piecewise-geodesic (rotation) or piecewise-linear (vector) source curve; a dense
    proxy (curved sources) has at most `max_points` points (default: the limit of a file of
    this one track, `quatanim.limits.KeyBudget`), else `ChannelLimit`."""
    from quatanim import _certify

    if track.path == "rotation":
        check_rotation_keys(track)
    times = _f32(track.times)
    if proxy_is_exact(track, method):
        values = track.key_values
        flips = 0
        error = 0.0
        if track.path == "rotation":
            prepared = _certify.prepare_rotation(values)
            assert prepared is not None, "keys checked by check_rotation_keys"
            values, flips, norm_deviation = prepared
            if norm_deviation > 1e-6:
                error = non_unit_deviation(track.times, track.key_values)
        proxy = Proxy(
            times,
            np.ascontiguousarray(values, dtype=np.float64),
            flips=flips,
            error=error,
            exact=error == 0.0,
        )
    else:
        if max_points is None:
            max_points = track.key_count + limits.KeyBudget("", track.key_count).limit
        proxy = _dense_proxy(track, method, times, tolerance * PROXY_SHARE, max_points)
    if track.path == "rotation":
        proxy.rates = _certify.source_rates(proxy.times, proxy.values)
    return proxy


def non_unit_deviation(times: np.ndarray, keys: np.ndarray) -> float:
    """How far (rad) slerp between the keys as stored strays from slerp between the keys
    normalized, for keys that are not unit length (exporters write 0.707 literals).

    The glTF formula applied to non-unit keys weighs them by their lengths; quatanim
    certifies against normalized keys, so this deviation is added to the bound. Measured at
    15 points per key interval with a 25% margin; 0 for unit keys (within 1e-6).
    """
    norms = quat.norm(keys)
    if len(keys) < 2 or float(np.max(np.abs(norms - 1.0))) <= 1e-6:
        return 0.0  # float32 storage noise: covered by FLOAT32_MARGIN_RAD
    u = np.linspace(0.0, 1.0, 17)[1:-1]
    t = (times[:-1, None] + np.diff(times)[:, None] * u).reshape(-1)
    raw = interp.sample_linear_quat(times, keys, t)
    unit = interp.sample_linear_quat(times, keys / norms[:, None], t)
    return 1.25 * float(quat.angle_between(raw, unit).max())


def _dense_proxy(
    track: Track, method: str, times: np.ndarray, eps: float, max_points: int
) -> Proxy:
    """The curved source (CUBICSPLINE, or squad) sampled per key interval, dense enough that
    each piece's chord is within `eps`/2 of the curve at its middle and quarters, and the
    pieces next to the keys also at 2^-k of their length from the key, k = 3..10 (see
    `_certify.dense_proxy`); the proxy's error is taken as twice the largest miss."""
    from quatanim import _certify

    rotation = track.path == "rotation"
    miss = 0.5 * eps
    squad = method == "squad" and rotation
    try:
        if squad:
            keys, _ = quat.fix_signs(quat.normalize(track.key_values))
            a, b = interp.squad_control_points(track.times, keys)
            grid, values, worst = _certify.dense_proxy(
                track.times, squad=(keys, a, b), miss=miss, max_points=max_points
            )
        else:
            if method == "squad" and track.path in ("translation", "scale"):
                cubic = hermite_values(track.times, track.key_values)
            else:  # CUBICSPLINE as the spec evaluates it
                cubic = track.values
            grid, values, worst = _certify.dense_proxy(
                track.times, cubic=cubic, rotation=rotation, miss=miss, max_points=max_points
            )
    except _certify.CurveUndefinedError as exc:
        raise SourceCurveError.undefined_curve(track, method, exc.time) from None
    except _certify.ProxyLimitError as exc:
        curve = "squad" if squad or method == "squad" else track.interpolation
        raise ChannelLimit(
            track,
            f"the dense proxy of its {curve} curve would need more than {max_points:,} points "
            f"(from the key interval at {exc.time:.9g} s on)",
            "use a larger --tolerance (a proxy within it needs fewer points)"
            + (", or --method slerp" if method == "squad" else ""),
        ) from None
    return Proxy(grid, values, error=float(2 * worst), exact=False)


# -- placement ----------------------------------------------------------------------------
def uniform_times(start: float, end: float, fps: float) -> np.ndarray:
    """A grid start, start + 1/fps, ... with the last key exactly at `end` (float32)."""
    n = max(int(math.ceil((end - start) * fps - 1e-9)), 0)
    grid = start + np.arange(n + 1) / fps
    grid[-1] = end
    out = _f32(grid)
    keep = np.concatenate([[True], np.diff(out) > 0])
    return out[keep]


def resample_track(
    track: Track, options: ResampleOptions, animation: str | None, *, share: int | None = None
) -> tuple[Track, ChannelReport]:
    """Resample one track; returns the new track and its report row.

    `share`: how many keys beyond its own the track may make in work whose size is found
    while it is done (a curved source's proxy points, keys added in --fps steps over
    `max_step`); default: the limit of a file of this one track (`quatanim.limits`).
    Beyond it, `ChannelLimit`. The --fps grid itself is checked by `resample_clip`.
    """
    if share is None:
        share = limits.KeyBudget("", track.key_count).limit

    report = ChannelReport(
        animation,
        track.target,
        track.path,
        track.interpolation,
        "LINEAR",
        track.key_count,
        track.key_count,
        0.0,
        UNITS[track.path],
        float(track.times[0]),
    )
    if track.interpolation == "STEP":
        return _resample_step(track, report)
    tol = options.tolerance_for(track.path)
    proxy = build_proxy(track, options.method, tol, max_points=track.key_count + share)
    report.generated = max(proxy.times.size - track.key_count, 0)
    report.sign_flips_fixed = proxy.flips
    report.bound = "rigorous" if proxy.exact else "proxy"
    rotation = track.path == "rotation"
    nlerp = options.nlerp
    max_step = math.radians(min(options.max_step_deg, MAX_STEP_LIMIT_DEG))
    budget = tol - proxy.error - (FLOAT32_MARGIN_RAD if rotation else 0.0)
    if budget <= 0 and options.fps is None and options.max_keys is None:
        shown = math.degrees(proxy.error) if rotation else proxy.error
        cause, kept = (
            ("non-unit keys", "keys kept at the source keys")
            if proxy.exact or track.interpolation == "LINEAR" and options.method == "slerp"
            else ("a curved source's proxy", "a key at every point of the proxy")
        )
        report.warning = (
            f"{track.target} {track.path}: the tolerance is below the source's own "
            f"uncertainty ({shown:.3g} {UNITS[track.path]}: {cause}); {kept}"
        )
    if options.fps is not None:
        times, values, added = _uniform_keys(track, options, proxy, rotation, max_step, share)
        report.generated = max(report.generated, added)
        err, where = _certify_output(proxy, times, values, track.path, nlerp)
    elif options.max_keys is not None:
        times, values, err, where = _best_under_key_budget(
            proxy, track.path, options.max_keys, nlerp, max_step, options.optimal
        )
    else:
        times, values, err, where = _placed(proxy, track.path, max(budget, 0.0), options, max_step)
    err += proxy.error + (FLOAT32_MARGIN_RAD if rotation else 0.0)
    if (
        track.interpolation == "CUBICSPLINE"
        and options.fps is None
        and options.max_keys is None
        and options.method == "slerp"
        and times.shape[0] >= 3 * track.key_count
    ):
        # LINEAR keys would take at least as many values as the cubic's (3 per key):
        # nothing to gain, so the channel is kept exactly as it is.
        report.interpolation_out = "CUBICSPLINE"
        report.bound = "rigorous"
        return track, report
    report.keys_after = int(times.shape[0])
    report.collapsed = times.shape[0] == 1 and track.key_count > 1
    report.max_error = float(math.degrees(err)) if rotation else float(err)
    # (--fps and --max-keys ask for a grid or a count, not for a tolerance)
    asked = options.asks_tolerance(track.path)
    if report.warning is None and asked and err > tol * (1 + 1e-9) + 1e-15:
        # Never silent: the placement could not reach the tolerance (said, not hidden).
        shown = report.max_error
        wanted = math.degrees(tol) if rotation else tol
        why = (
            "Blender plays keys at its own frame times and blends components"
            if options.player == "blender"
            else "no placement within it was found"
        )
        report.warning = (
            f"{track.target} {track.path}: max error {shown:.4g} {UNITS[track.path]} is above "
            f"the tolerance {wanted:.4g} ({why})"
        )
    report.max_error_time = float(where)
    out = track.with_keys(times, values, interpolation="LINEAR")
    return out, report


def steps_over(values: np.ndarray, max_step: float) -> np.ndarray:
    """Indices i where rotation keys `values` (m, 4) x y z w, as a player normalizes them,
    turn from key i to key i+1 by more than `max_step` (rad; float64 rounding of an angle
    certified at exactly the limit allowed)."""
    if values.shape[0] < 2 or not math.isfinite(max_step):
        return np.zeros(0, dtype=np.intp)
    unit = quat.normalize(values)
    return np.nonzero(quat.angle_between(unit[1:], unit[:-1]) > max_step + 1e-12)[0]


def _uniform_keys(
    track: Track,
    options: ResampleOptions,
    proxy: Proxy,
    rotation: bool,
    max_step: float,
    share: int,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The --fps grid sampled on the source, with a midpoint added in every rotation step
    that would exceed `max_step` (a grid too coarse for a fast turn, or an exact 180° key
    step falling on the grid): at most `share` of them (else `ChannelLimit`); returns the
    times, values and how many midpoints were added."""
    assert options.fps is not None
    sample = source_sampler(track, options.method)
    times = uniform_times(proxy.times[0], proxy.times[-1], options.fps)
    values = _stored_values(sample(times), rotation)
    _check_curve(track, options.method, times, values)
    grid = times.size
    most = grid + share
    for _ in range(60):
        if not rotation or len(times) < 2:
            break
        long = steps_over(values, max_step)
        mids = _f32(0.5 * (times[long] + times[long + 1]))
        mids = mids[(mids > times[long]) & (mids < times[long + 1])]
        if mids.size == 0:
            break
        if times.size + mids.size > most:
            raise ChannelLimit(
                track,
                f"the --fps {options.fps:g} grid's steps over "
                f"{math.degrees(max_step):.6g}° would need more than {most:,} keys",
                "use --tolerance to place keys where the motion needs them",
            )
        times = np.union1d(times, mids)
        values = _stored_values(sample(times), rotation)
    return times, values, times.size - grid


def _stored_values(values: np.ndarray, rotation: bool) -> np.ndarray:
    """Values as glTF stores them (float32), rotations unit and sign-continuous."""
    if rotation:
        values, _ = quat.fix_signs(quat.normalize(values))
    return np.asarray(values, dtype=np.float32).astype(np.float64)


def _placed(
    proxy: Proxy, path: str, tol: float, options: ResampleOptions, max_step: float
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The greedy placement within `tol`, with keys kept `MIN_KEY_GAP_S` apart at the end
    (`_spaced`) and, for ``--player blender``, without the keys Blender would merge into the
    next one (`_blender_kept`) and certified at the key times Blender plays
    (`blender_times`): where those cost more than `tol`, the greedy is run again tighter by
    what they cost (a quarter more), so that its error plus theirs fits."""
    nlerp = options.nlerp
    target = tol
    best: tuple[np.ndarray, np.ndarray, float, float] | None = None
    for _ in range(6):
        times, values, err, where = _greedy(proxy, path, target, nlerp, max_step, options.optimal)
        times, values, err, where = _spaced(
            proxy, path, target, nlerp, max_step, times, values, err, where
        )
        if options.player != "blender":
            return times, values, err, where
        kept = _blender_kept(blender_times(times, options.scene_fps), options.scene_fps)
        times, values = times[kept], values[kept]  # the keys Blender drops go
        played, at = _blender_error(proxy, path, times, values, options.scene_fps)
        if best is None or played < best[2]:
            best = (times, values, played, at)
        if played <= tol or target <= 0:
            break
        # Blender's frame times cost `played - err` here; a tighter placement costs about
        # as much again (keys on the same fast segments). (Where Blender merges keys, a
        # tighter one may cost more: the least played error is kept.)
        target = max(0.0, min(0.999 * target, tol - 1.25 * max(played - err, 0.0)))
    assert best is not None
    return best


#: Keys are kept at least this far apart (s) where the greedy would end on a very short
#: segment: Blender's importer merges keys closer than 0.01 frame (0.42 ms at its default
#: 24 fps), and such a key rarely buys anything (it is dropped when the certificate allows,
#: else moved back). The source's own keys may be closer; they are kept where needed.
MIN_KEY_GAP_S = 5e-4


def _spaced(
    proxy: Proxy,
    path: str,
    tol: float,
    nlerp: bool,
    max_step: float,
    times: np.ndarray,
    values: np.ndarray,
    err: float,
    where: float,
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Keys `times` with the last two at least `MIN_KEY_GAP_S` apart where the certificate
    and `max_step` (rotations) allow: the second to last dropped; else moved back by 1, 2,
    4 or 8 gaps (keeping its value, or taking the source curve's there); else the keys after
    the third to last placed again up to a gap before the end (possibly one key more).
    Only the changed end of the track is certified again."""
    if times.size < 3 or times[-1] - times[-2] >= MIN_KEY_GAP_S:
        return times, values, err, where
    head = max(times.size - 4, 0)  # keys before it are unchanged, and so are their segments

    def fits(t2: np.ndarray, v2: np.ndarray, start: int) -> tuple[float, float] | None:
        if path == "rotation" and steps_over(v2[start:], max_step).size:
            return None
        e, w = _certify_output(proxy, t2[start:], v2[start:], path, nlerp)
        return (max(e, err), w if e > err else where) if e <= tol else None

    keep = np.ones(times.size, bool)
    keep[-2] = False
    done = fits(times[keep], values[keep], head)
    if done is not None:
        return times[keep], values[keep], *done
    for back in (1.0, 2.0, 4.0, 8.0):
        moved = _f32_at_most(times[-1] - back * MIN_KEY_GAP_S)
        if moved <= times[-3]:
            break
        on_curve = _stored_values(
            _proxy_value(proxy, path, np.array([moved])), path == "rotation"
        )[0]
        for value in (values[-2], on_curve):
            t2, v2 = times.copy(), values.copy()
            t2[-2] = moved
            v2[-2] = value
            if path == "rotation" and np.dot(v2[-2], v2[-3]) < 0:
                v2[-2] = -v2[-2]
            done = fits(t2, v2, head)
            if done is not None:
                return t2, v2, *done
    # The source needs a key near its end: place the keys after the third to last again,
    # up to one gap before the end (this may take a key more than the pair it replaces).
    cut = _f32_at_most(times[-1] - MIN_KEY_GAP_S)
    if cut > times[-3]:
        sub = _sub_proxy(proxy, path, float(times[-3]), cut)
        st, sv, _, _ = _greedy(sub, path, tol, nlerp, max_step)
        for first in (values[-3], sv[0]):
            sv = sv.copy()
            sv[0] = first
            t2 = np.concatenate([times[:-3], st, times[-1:]])
            v2 = np.concatenate([values[:-3], sv, values[-1:]])
            if path == "rotation":
                v2, _ = quat.fix_signs(v2)
            if t2.size > 1 and np.all(np.diff(t2) > 0):
                done = fits(t2, v2, head)
                if done is not None:
                    return t2, v2, *done
    return times, values, err, where


def _f32_at_most(x: float) -> float:
    """The largest float32 value not above `x`."""
    f = np.float32(x)
    if float(f) > x:
        f = np.nextafter(f, np.float32(-np.inf))
    return float(f)


def _sub_proxy(proxy: Proxy, path: str, start: float, end: float) -> Proxy:
    """The part of `proxy` between `start` and `end` (its values there on the proxy)."""
    from quatanim import _certify

    inside = (proxy.times > start) & (proxy.times < end)
    times = np.concatenate([[start], proxy.times[inside], [end]])
    values = _proxy_value(proxy, path, times)
    if path == "rotation":
        values, _ = quat.fix_signs(quat.normalize(values))
    sub = Proxy(times, np.ascontiguousarray(values), error=proxy.error, exact=proxy.exact)
    if path == "rotation":
        sub.rates = _certify.source_rates(sub.times, sub.values)
    return sub


def _proxy_value(proxy: Proxy, path: str, t: np.ndarray) -> np.ndarray:
    """The proxy (piecewise slerp or linear) at times `t`."""
    if path == "rotation":
        return interp.sample_linear_quat(proxy.times, proxy.values, t)
    return interp.sample_linear(proxy.times, proxy.values, t)


def blender_times(times: np.ndarray, fps: float) -> np.ndarray:
    """The key times Blender's glTF importer plays: it turns each stored (float32) time
    into a frame at the scene rate and stores that as float32: f32(f32(t)·fps) / fps."""
    frames = (np.asarray(times, dtype=np.float32).astype(np.float64) * fps).astype(np.float32)
    return frames.astype(np.float64) / fps


#: Blender's importer keeps one of two keys closer than this many frames: the later one.
BLENDER_MERGE_FRAMES = 0.01


def _blender_error(
    proxy: Proxy, path: str, times: np.ndarray, values: np.ndarray, fps: float
) -> tuple[float, float]:
    """The certified error of keys as Blender plays them: by nlerp at `blender_times`,
    where of two keys closer than `BLENDER_MERGE_FRAMES` the later one replaces the other
    (plus, where those times move the first or last key inward, the source's motion over
    the gap, which Blender holds at the end values)."""
    played = blender_times(times, fps)
    kept = _blender_kept(played, fps)
    played, values = played[kept], values[kept]
    shift = max(abs(played[0] - times[0]), abs(played[-1] - times[-1]))
    # The source holds its end values: keys moved past its ends are certified there.
    played = np.clip(played, proxy.times[0], proxy.times[-1])
    err, where = _certify_output(proxy, played, values, path, True)
    if shift > 0 and proxy.times.size > 1:
        # How fast the source moves where the gaps are (its first and last segments a gap
        # reaches into).
        ends = np.searchsorted(proxy.times, [times[0] + shift, times[-1] - shift])
        first = slice(0, max(int(ends[0]), 1))
        last = slice(min(int(ends[1]), proxy.times.size - 1) - 1, proxy.times.size - 1)
        dt = np.diff(proxy.times)
        if path == "rotation" and proxy.rates is not None:
            rates = np.linalg.norm(proxy.rates, axis=1)
        else:
            rates = np.abs(np.diff(proxy.values, axis=0)).max(axis=1) / dt
        err += float(max(rates[first].max(), rates[last].max())) * shift
    return err, where


def _blender_kept(played: np.ndarray, fps: float) -> np.ndarray:
    """Which keys Blender keeps: a key within `BLENDER_MERGE_FRAMES` of the one before it
    replaces that one (which is then dropped; the key before is always the last kept)."""
    return np.append(np.diff(played * fps) >= BLENDER_MERGE_FRAMES, True)


def _greedy(
    proxy: Proxy, path: str, tol: float, nlerp: bool, max_step: float, optimal: bool = False
) -> tuple[np.ndarray, np.ndarray, float, float]:
    from quatanim import _certify

    if path == "rotation":
        assert proxy.rates is not None
        args = (proxy.times, proxy.values, proxy.rates, tol, nlerp, max_step, BISECT_STEPS, True)
        plain = _certify.greedy_rotation(*args)
        if not optimal:
            return plain
        # The lookahead is a heuristic: keep whichever placement has fewer keys.
        searched = _certify.greedy_rotation(*args, lookahead=True)
        return min(plain, searched, key=lambda r: (r[0].shape[0], r[2]))
    return _certify.greedy_vector(proxy.times, proxy.values, tol, VECTOR_MODE[path], BISECT_STEPS)


def _certify_output(
    proxy: Proxy, times: np.ndarray, values: np.ndarray, path: str, nlerp: bool
) -> tuple[float, float]:
    from quatanim import _certify

    if path == "rotation":
        assert proxy.rates is not None
        stored = quat.normalize(values)
        return _certify.certify_output_rotation(
            proxy.times,
            proxy.values,
            proxy.rates,
            times,
            np.ascontiguousarray(stored),
            nlerp,
            REPORT_SLACK_RAD,
        )
    return _certify.certify_output_vector(
        proxy.times, proxy.values, times, np.ascontiguousarray(values), VECTOR_MODE[path]
    )


def _best_under_key_budget(
    proxy: Proxy, path: str, max_keys: int, nlerp: bool, max_step: float, optimal: bool
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """Smallest tolerance whose greedy placement needs at most `max_keys` keys (bisection)."""
    loosest = math.inf if path != "rotation" else math.pi
    best = _greedy(proxy, path, loosest, nlerp, max_step, optimal)
    if best[0].shape[0] > max_keys:
        return best  # even the loosest placement needs more (e.g. the step cap)
    lo, hi = 0.0, max(best[2], 1e-12)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        trial = _greedy(proxy, path, mid, nlerp, max_step, optimal)
        if trial[0].shape[0] <= max_keys:
            best, hi = trial, mid
        else:
            lo = mid
        if hi - lo <= 1e-4 * hi:
            break
    return best


def _resample_step(track: Track, report: ChannelReport) -> tuple[Track, ChannelReport]:
    """STEP stays STEP: drop keys that repeat the previous value (the last key stays, it
    sets the channel's end time). The result plays identically: error 0."""
    values = track.values
    change = np.concatenate([[True], np.any(values[1:] != values[:-1], axis=1)])
    change[-1] = True
    report.interpolation_out = "STEP"
    report.keys_after = int(np.count_nonzero(change))
    if report.keys_after == track.key_count:
        return track, report
    return track.with_keys(track.times[change], values[change]), report


def resample_jobs(
    jobs: list[tuple[Track, ResampleOptions]],
    animation: str | None,
    *,
    threads: int | None = None,
) -> list[tuple[Track, ChannelReport]]:
    """`resample_track` for each (track, options) pair, on `threads` threads (default: one
    per CPU; the kernels release the GIL); results in the order of `jobs`."""
    run = job_mapper(threads, len(jobs))
    return list(run(lambda j: resample_track(j[0], j[1], animation), jobs))


def resample_clip(
    clip: Clip,
    options: ResampleOptions,
    *,
    threads: int | None = None,
    budget: limits.KeyBudget | None = None,
) -> tuple[Clip, list[ChannelReport]]:
    """Resample every track of `clip`; tracks run on `threads` threads (default: one per
    CPU; the compiled kernels release the GIL). The result does not depend on it.

    Keys made beyond the input's come from `budget`, the file's `limits.KeyBudget`
    (default: one for this clip alone): --fps grids are counted before anything is
    allocated, and each channel may use its share of what is left for work whose size is
    only found while it is done (proxy points, keys added in steps over `max_step`).
    Raises `InputError` (naming `budget.path` and the channel) beyond it.
    """
    if budget is None:
        keys = sum(t.key_count for t in clip.tracks)
        budget = limits.KeyBudget(f"animation {clip.label!r}", keys)
    reserved = _reserve_grids(clip, options, budget)
    done = limits.run_in_shares(
        budget,
        [t.key_count for t in clip.tracks],
        lambda i, share: resample_track(clip.tracks[i], options, clip.name, share=share),
        lambda result: result[1].generated,
        job_mapper(threads, len(clip.tracks)),
    )
    tracks = [t for t, _ in done]
    reports = [r for _, r in done]
    made = sum(
        max(new.key_count - old.key_count, 0) for new, old in zip(tracks, clip.tracks, strict=True)
    )
    budget.settle(reserved, made)
    return Clip(clip.name, tracks, clip.source_index, list(clip.notes)), reports


def job_mapper(threads: int | None, jobs: int) -> Callable[..., Iterable[Any]]:
    """`map`, or a thread pool's (`threads`, default one per CPU, at most 8) for more than
    one job: the compiled kernels release the GIL."""
    workers = threads if threads is not None else min(os.cpu_count() or 1, 8)
    if workers <= 1 or jobs <= 1:
        return map

    def pooled(fn: Callable[[Any], Any], items: Iterable[Any]) -> list[Any]:
        # Threads that take the next job until none is left; results in job order, and the
        # first job's error (in job order) raised once every job has run, as a pool's map
        # does (threading, not concurrent.futures: 10 ms less start-up, which logging costs).
        import threading

        jobs = list(items)
        results: list[Any] = [None] * len(jobs)
        errors: list[BaseException | None] = [None] * len(jobs)
        taken = iter(range(len(jobs)))
        lock = threading.Lock()

        def work() -> None:
            while True:
                with lock:
                    i = next(taken, None)
                if i is None:
                    return
                try:
                    results[i] = fn(jobs[i])
                except BaseException as exc:  # (re-raised below, in job order)
                    errors[i] = exc

        threads = [threading.Thread(target=work) for _ in range(min(workers, len(jobs)))]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        for error in errors:
            if error is not None:
                raise error
        return results

    return pooled


def _reserve_grids(clip: Clip, options: ResampleOptions, budget: limits.KeyBudget) -> int:
    """Take the keys the --fps grids of `clip` add (beyond each track's own) from `budget`,
    counted in float before any grid is made; returns how many were taken."""
    fps = options.fps
    if fps is None:
        return 0
    taken = 0
    for track in clip.tracks:
        if track.interpolation == "STEP" or track.key_count < 2:
            continue  # STEP channels keep their keys; one key is constant
        start, end = (float(np.float32(t)) for t in (track.times[0], track.times[-1]))
        with np.errstate(over="ignore", invalid="ignore"):
            keys = (end - start) * fps + 1.0
        extra = keys - track.key_count
        if extra > 0 or not math.isfinite(extra):
            taken += budget.take(
                extra,
                where=limits.track_where(track),
                what=f"{track.target} {track.path}: --fps {fps:g} from {start:.6g} s to "
                f"{end:.6g} s",
                instead=limits.FPS_INSTEAD,
            )
    return taken
