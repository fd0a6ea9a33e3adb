"""Operations on the model: each takes tracks or clips and returns new ones (no I/O)."""

from __future__ import annotations

import numpy as np

from quatanim import interp, quat
from quatanim.model import Clip, Track


def fix_track_signs(track: Track, *, cubic: bool = False) -> tuple[Track, int]:
    """Shortest-arc sign fixing of a rotation track: negate key i when its dot with the
    already-fixed key i-1 is negative. The first key keeps its sign (w is never forced
    positive).

    A CUBICSPLINE track is left as it is unless `cubic`: its players evaluate the Hermite
    of the stored components, so negating a key (even with its tangents) changes the curve
    between it and its neighbours; a glTF's keys play with the signs they have. With
    `cubic` (keys written with any sign, as in a CSV), CUBICSPLINE keys are negated with
    their tangents.

    Returns the track (the same object when nothing flipped) and the number of keys negated.
    Other paths are returned unchanged.
    """
    if track.path != "rotation" or track.key_count < 2:
        return track, 0
    if track.interpolation == "CUBICSPLINE" and not cubic:
        return track, 0
    signs = quat.hemisphere_signs(track.key_values)  # +1 kept, -1 negated, per key
    flipped = int(np.count_nonzero(signs < 0))
    if not flipped:
        return track, 0
    if track.interpolation == "CUBICSPLINE":
        values = track.values * signs[:, None, None]  # tangents flip with their values
    else:
        values = track.values * signs[:, None]
    return track.with_keys(track.times, values), flipped


def fix_clip_signs(clip: Clip, *, cubic: bool = False) -> Clip:
    """`fix_track_signs` on every rotation track; notes how many keys were negated."""
    tracks = []
    notes = list(clip.notes)
    for track in clip.tracks:
        fixed, flipped = fix_track_signs(track, cubic=cubic)
        if flipped:
            notes.append(f"{clip.label}: {track.target} rotation: fixed {flipped} sign flips")
        tracks.append(fixed)
    return Clip(clip.name, tracks, clip.source_index, notes)


def normalize_clip_rotations(clip: Clip) -> Clip:
    """Rotation keys scaled to unit length, as glTF stores them; notes the channels whose
    keys were more than 1e-3 off. LINEAR and STEP keys are divided by their length. A
    CUBICSPLINE rotation plays its Hermite normalized, which unit values alone would bend:
    it gets `unit_cubic_rotation`'s keys. Zero keys must have been refused before
    (`quatanim.checks.zero_quat_problem`)."""
    tracks = []
    notes = list(clip.notes)
    for track in clip.tracks:
        if track.path == "rotation" and track.interpolation == "CUBICSPLINE":
            unit, added, worst = unit_cubic_rotation(track)
            if added:
                notes.append(
                    f"{track.target}: CUBICSPLINE rotation keys made unit length, "
                    f"{added} keys added so that it plays as before (within {worst:.2g} rad)"
                )
            tracks.append(unit)
            continue
        if track.path != "rotation":
            tracks.append(track)
            continue
        norms = quat.norm(track.values)
        if np.all(norms == 1.0):
            tracks.append(track)
            continue
        worst = float(np.max(np.abs(norms - 1.0)))
        if worst > 1e-3:
            notes.append(
                f"{track.target}: normalized quaternions (largest | |q| - 1 | = {worst:.3g})"
            )
        tracks.append(track.with_keys(track.times, track.values / norms[:, None]))
    return Clip(clip.name, tracks, clip.source_index, notes)


# -- CUBICSPLINE rotations with unit keys ---------------------------------------------------
#: How far (rad) a CUBICSPLINE rotation rebuilt with unit keys (`unit_cubic_rotation`, a
#: retime cut) may play from the curve it replaces: about what float32 storage moves it.
CUBIC_UNIT_TOLERANCE_RAD = 1e-6
#: Keys a rebuild may add per piece it starts with (each halves a piece: its error falls
#: about 16 times; a tight spin such as InterpolationTest's takes about 16 a piece, smooth
#: motion a few).
CUBIC_KEYS_PER_PIECE = 24
#: Key values this close to unit length are only divided by it (the curve moves by about as
#: much, in rad).
CUBIC_UNIT_NORM = 1e-7


def sphere_tangent(value: np.ndarray, tangent: np.ndarray) -> np.ndarray:
    """The derivative of the normalized curve where the raw one is at `value` (4,) moving
    at `tangent` (4,): (H' - (u . H') u) / |H| with u = H / |H|."""
    length = float(np.linalg.norm(value))
    unit = value / length
    return (tangent - float(np.dot(unit, tangent)) * unit) / length


def played_rotation_keys(track: Track, t: np.ndarray) -> np.ndarray:
    """CUBICSPLINE rotation keys (m, 3, 4) holding what `track` (CUBICSPLINE rotation)
    plays at times t (m,): the normalized rotation, and its derivative (per second) as
    both tangents."""
    if t.size == 0:
        return np.zeros((0, 3, 4))
    raw = interp.sample_track(track.times, track.values, "CUBICSPLINE", t, path="translation")
    slope = interp.cubic_derivative(track.times, track.values, t)
    unit = raw / np.linalg.norm(raw, axis=1, keepdims=True)
    tangent = np.array([sphere_tangent(h, d) for h, d in zip(raw, slope, strict=True)])
    return np.stack([tangent, unit, tangent], axis=1)


def refine_unit_cubic(
    source: Track, times: np.ndarray, keys: np.ndarray, pieces: set[int]
) -> tuple[np.ndarray, np.ndarray, float]:
    """Halve the worst of `pieces` (indices of the pieces starting at times[i]) of the
    CUBICSPLINE rotation (times, keys), with `played_rotation_keys` of `source`, until
    each plays within `CUBIC_UNIT_TOLERANCE_RAD` of `source` (measured at 32 points a
    piece) or `CUBIC_KEYS_PER_PIECE` keys a piece were added; returns the keys and the
    largest error measured on them (rad)."""
    u = (np.arange(32) + 0.5) / 32
    worst = 0.0
    for _ in range(CUBIC_KEYS_PER_PIECE * len(pieces) + 1):
        worst, split = 0.0, -1
        for i in sorted(pieces):
            t = times[i] + u * (times[i + 1] - times[i])
            played = interp.sample_track(times, keys, "CUBICSPLINE", t, path="rotation")
            wanted = interp.sample_track(
                source.times, source.values, "CUBICSPLINE", t, path="rotation"
            )
            e = float(np.max(quat.angle_between(played, wanted)))
            if e > worst:
                worst, split = e, i
        if worst <= CUBIC_UNIT_TOLERANCE_RAD:
            break
        mid = np.array([0.5 * (times[split] + times[split + 1])])
        times = np.insert(times, split + 1, mid)
        keys = np.insert(keys, split + 1, played_rotation_keys(source, mid), axis=0)
        # Both halves are checked again; the pieces after them move up by one.
        pieces = {i + 1 if i > split else i for i in pieces} | {split + 1}
    return times, keys, worst


def unit_cubic_rotation(track: Track) -> tuple[Track, int, float]:
    """A CUBICSPLINE rotation with unit key values that plays as `track` does (the
    normalized Hermite), within `CUBIC_UNIT_TOLERANCE_RAD` where `CUBIC_KEYS_PER_PIECE`
    allow: each key holds its rotation and the played derivative on either side; pieces
    that still play off are halved. Values within `CUBIC_UNIT_NORM` of unit length are
    divided by it. Returns the track (`track` itself when unchanged), the keys added and
    the largest error measured (rad)."""
    values = track.values
    norms = np.linalg.norm(values[:, 1, :], axis=1)
    if np.all(norms == 1.0):
        return track, 0, 0.0
    keys = values.copy()
    if track.key_count == 1 or np.all(np.abs(norms - 1.0) <= CUBIC_UNIT_NORM):
        keys[:, 1] /= norms[:, None]
        return track.with_keys(track.times, keys), 0, 0.0
    for k in range(track.key_count):
        keys[k, 0] = sphere_tangent(values[k, 1], values[k, 0])
        keys[k, 2] = sphere_tangent(values[k, 1], values[k, 2])
        keys[k, 1] = values[k, 1] / norms[k]
    pieces = set(range(track.key_count - 1))
    times, keys, worst = refine_unit_cubic(track, track.times, keys, pieces)
    return track.with_keys(times, keys), int(times.size - track.key_count), worst
