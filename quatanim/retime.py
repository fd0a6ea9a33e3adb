"""Retiming: scale, shift and trim a clip's time line, every channel together.

Source time t maps to ``offset + (t - origin) * factor`` where ``factor = 1 / speed`` (or
``duration / clip duration``) and ``origin`` is the trim start when trimming, else 0 (so
plain scaling keeps time 0 at 0). Trimming to [start, end] inserts exact boundary keys
evaluated on the source curve: LINEAR and STEP values, and for CUBICSPLINE the value and
derivative of the Hermite at the cut, so the kept part plays exactly as before. A
CUBICSPLINE rotation plays the normalized Hermite and stores unit values, which no single
cut key can match exactly: its cut keys hold the played rotation and derivative, and the
pieces next to a cut are halved until they play within `ops.CUBIC_UNIT_TOLERANCE_RAD`
(1e-6 rad).
Tangents (units per second) are divided by ``factor``.

Retimed times (and CUBICSPLINE tangents) must stay within float32, as glTF stores them
(`quatanim.limits.FLOAT32_MAX`), and distinct once rounded to it: anything else is an error
before a key is written.
"""

from __future__ import annotations

import numpy as np

from quatanim import checks, interp, limits, ops
from quatanim.errors import QuatanimError
from quatanim.model import Clip, Track
from quatanim.options import RetimeOptions  # noqa: F401  (declared with the others)


def trim_track(track: Track, start: float, end: float) -> Track:
    """Keys inside (start, end) plus exact boundary keys at start and end."""
    times = track.times
    inside = (times > start) & (times < end)
    cut = np.array([start, end]) if end > start else np.array([start])
    boundary = interp.sample_track(times, track.values, track.interpolation, cut, path=track.path)
    if track.interpolation == "CUBICSPLINE" and cut.size == 1:
        # One instant: CUBICSPLINE needs two keys (glTF), so the value there, held.
        return track.with_keys(cut, boundary, interpolation="LINEAR")
    if track.interpolation == "CUBICSPLINE" and track.path == "rotation":
        return _trim_cubic_rotation(track, cut, inside)
    if track.interpolation == "CUBICSPLINE":
        # Raw Hermite value and derivative at the cut: the kept piece is the same cubic.
        raw = interp.sample_track(times, track.values, "CUBICSPLINE", cut, path="translation")
        slope = interp.cubic_derivative(times, track.values, cut)
        edge = np.stack([slope, raw, slope], axis=1)
        edge[0, 0] = 0.0  # the first in-tangent and the last out-tangent are unused: zero
        edge[-1, 2] = 0.0
        values = np.concatenate([edge[:1], _held_ends(track, cut, inside), edge[1:]])
    else:
        values = np.concatenate([boundary[:1], track.values[inside], boundary[1:]])
    new_times = np.concatenate([cut[:1], times[inside], cut[1:]])
    return track.with_keys(new_times, values)


def _held_ends(track: Track, cut: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """The CUBICSPLINE keys kept inside a cut (k, 3, width), with the outer tangent of the
    source's first (last) key zeroed where the cut lies before (after) it: the source holds
    its end value there, which a Hermite to the cut's key (its derivative 0) plays only with
    that tangent, unused at the source's end, at zero."""
    kept = np.array(track.values[inside])
    if kept.shape[0]:
        if cut[0] < track.times[0]:
            kept[0, 0] = 0.0
        if cut[-1] > track.times[-1]:
            kept[-1, 2] = 0.0
    return kept


def _trim_cubic_rotation(track: Track, cut: np.ndarray, inside: np.ndarray) -> Track:
    """A CUBICSPLINE rotation plays the normalized Hermite, and glTF stores its key values
    unit, so no key at a cut reproduces the piece exactly (the raw value there is off unit
    length). The cut keys hold the played rotation and its derivative, the kept keys next
    to a cut face it with the played derivative, and the pieces next to a cut are halved
    until they play as the source does (`ops.refine_unit_cubic`)."""
    times = track.times
    new_times = np.concatenate([cut[:1], times[inside], cut[1:]])
    keys = np.concatenate(
        [ops.played_rotation_keys(track, cut[:1]), _held_ends(track, cut, inside)]
        + [ops.played_rotation_keys(track, cut[1:])]
    )
    keys[0, 0] = 0.0  # the first in-tangent and the last out-tangent are unused: zero
    keys[-1, 2] = 0.0
    if new_times.size > 2:
        # (a tangent's part along its key changes only the raw length: so that the halving
        # converges as a Hermite of the played curve does)
        keys[1, 0] = ops.sphere_tangent(keys[1, 1], keys[1, 0])
        keys[-2, 2] = ops.sphere_tangent(keys[-2, 1], keys[-2, 2])
    near = {0, new_times.size - 2}  # the pieces that start at a key next to a cut
    new_times, keys, _ = ops.refine_unit_cubic(track, new_times, keys, near)
    return track.with_keys(new_times, keys)


def _check_times(clip: Clip, track: Track, times: np.ndarray) -> None:
    """The retimed key times of `track` by `checks.time_problems`, each problem said in
    terms of the options that caused it."""
    problem = checks.first_error(checks.time_problems(times))
    if problem is None:
        return
    k = problem.key if problem.key is not None else 0
    where = f"animation {clip.label!r}: {track.target} {track.path}"
    if problem.code == "VALUE_NOT_FINITE":
        message = (
            f"{where}: the key at {float(track.times[k])!r} s would land at "
            f"{float(times[k]):.6g} s, outside the times glTF can store (up to "
            f"{checks.FLOAT32_MAX:.8g} s, float32); expected a higher --speed, a shorter "
            "--duration or a smaller --offset"
        )
    elif problem.code == "TIME_NEGATIVE":
        message = f"{where} would start at {times[0]:g} s; expected times >= 0 (use --offset)"
    else:  # TIME_DUPLICATE_FLOAT32 (scaling by a positive factor keeps the order)
        message = (
            f"{where}: keys at {float(track.times[k - 1])!r} s and {float(track.times[k])!r} s "
            f"would both land at {float(np.float32(times[k]))!r} s once rounded to float32 "
            "as glTF stores times; expected a longer --duration, a lower --speed or a "
            "smaller --offset"
        )
    raise QuatanimError(message)


#: A --start or --end within `TYPED_TIME_S` seconds (or this many float32 steps, where those
#: are larger) of a key is that key's time: a time typed in decimals (0.1, 0.7) misses the
#: float32 key a file stores for it by one or a few steps (an exporter's frame times
#: accumulate rounding), and a cut there would leave a second key nanoseconds from it.
TYPED_TIME_S = 1e-6
TYPED_TIME_STEPS = 4


def _typed_time(t: float, tracks: list[Track]) -> float:
    """`t`, or the time of the nearest key of `tracks` within `TYPED_TIME_S` (or
    `TYPED_TIME_STEPS` float32 steps) of it."""
    radius = max(TYPED_TIME_S, TYPED_TIME_STEPS * float(np.spacing(np.float32(abs(t)))))
    best, gap = t, radius
    for track in tracks:
        k = int(np.argmin(np.abs(track.times - t)))
        d = abs(float(track.times[k]) - t)
        if d <= gap:
            best, gap = float(track.times[k]), d
    return best


def _check_trim(clip: Clip, options: RetimeOptions, first: float, last: float) -> None:
    """A trim must keep part of the animation's keys [first, last]; the message names the
    options the user gave (an option not given stands for the animation's own start or
    end). A single instant (--start equal to --end, or keys all at one time) may be kept."""
    start, end = options.start, options.end
    name = clip.label
    lasts = last > first
    keys = f"its keys run from {first:g} to {last:g} s" if lasts else f"its keys are at {last:g} s"
    if start is not None and end is None:
        if start > last or (start == last and lasts):
            raise QuatanimError(
                f"animation {name!r}: --start {start:g} s is "
                f"{'at or after' if lasts else 'after'} the animation's end ({keys}); expected "
                f"a --start {'before' if lasts else 'at or before'} {last:g} s"
            )
    elif end is not None and start is None:
        if end < first or (end == first and lasts):
            raise QuatanimError(
                f"animation {name!r}: --end {end:g} s is "
                f"{'at or before' if lasts else 'before'} the animation's start ({keys}); "
                f"expected an --end {'after' if lasts else 'at or after'} {first:g} s"
            )
    elif start is not None and end is not None:
        if end < start:  # RetimeOptions refuses it; the library may be given anything
            raise QuatanimError(f"--end {end:g} s is before --start {start:g} s")
        if (start >= last or end <= first) and last > first:
            raise QuatanimError(
                f"animation {name!r}: trim range {start:g}-{end:g} s is outside its keys "
                f"({first:g}-{last:g} s)"
            )


def retime_clip(clip: Clip, options: RetimeOptions) -> Clip:
    """Retime every track of `clip` together (see the module docstring)."""
    return retime_with(clip, options, [])[0]


def retime_with(
    clip: Clip, options: RetimeOptions, others: list[Track]
) -> tuple[Clip, list[Track]]:
    """`retime_clip`, with `others` (tracks of the same animation that the clip does not
    model: KHR_animation_pointer channels) in the animation's time span and retimed the
    same way; returns the clip and the retimed `others`."""
    every = [*clip.tracks, *others]
    if not every:
        return clip, []
    first = min(float(t.times[0]) for t in every)
    last = max(float(t.times[-1]) for t in every)
    _check_trim(clip, options, first, last)
    start = first if options.start is None else _typed_time(options.start, every)
    end = last if options.end is None else _typed_time(options.end, every)
    trimming = options.start is not None or options.end is not None
    tracks = [trim_track(t, start, end) for t in every] if trimming else every
    span = end - start if trimming else last - first
    if options.duration is not None:
        if span <= 0:
            given = " ".join(
                f"{flag} {value:g} s"
                for flag, value in (("--start", options.start), ("--end", options.end))
                if value is not None
            )
            kept = f"{given} keeps" if trimming else "its keys are all at"
            raise QuatanimError(
                f"animation {clip.label!r}: {kept} a single instant ({start:g} s), which "
                f"--duration {options.duration:g} s cannot scale; expected a part of the "
                "animation that lasts"
            )
        factor = options.duration / span
    elif options.speed is not None:
        factor = 1.0 / options.speed
    else:
        factor = 1.0
    origin = start if options.start is not None else 0.0
    out = []
    for track in tracks:
        with np.errstate(over="ignore", invalid="ignore"):  # checked below
            times = options.offset + (track.times - origin) * factor
        _check_times(clip, track, times)
        # As glTF stores them (float32): what the output is written with is what the rest of
        # the pipeline (resampling, the distance certificate) compares against, so a STEP
        # key does not jump 40 ns apart in the source and the output.
        times = times.astype(np.float32).astype(np.float64)
        values = track.values
        if track.interpolation == "CUBICSPLINE" and factor != 1.0:
            values = values.copy()
            with np.errstate(over="ignore", invalid="ignore"):  # checked below
                values[:, 0] /= factor
                values[:, 2] /= factor
            k = limits.first_beyond_float32(values)
            if k is not None:
                raise QuatanimError(
                    f"animation {clip.label!r}: {track.target} {track.path}: the CUBICSPLINE "
                    f"tangents of the key at {float(track.times[k])!r} s would be "
                    f"{float(np.max(np.abs(values[k, ::2]))):.6g} per second, outside the values "
                    f"glTF can store (up to {limits.FLOAT32_MAX:.8g}, float32); expected a "
                    "lower --speed or a longer --duration"
                )
        out.append(track.with_keys(times, values))
    count = len(clip.tracks)
    return Clip(clip.name, out[:count], clip.source_index, list(clip.notes)), out[count:]
