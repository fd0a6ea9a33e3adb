"""Operations on the model: each takes tracks or clips and returns new ones (no I/O)."""

from __future__ import annotations

import numpy as np

from quatanim import quat
from quatanim.model import Clip, Track


def fix_track_signs(track: Track) -> tuple[Track, int]:
    """Shortest-arc sign fixing of a rotation track: negate key i when its dot with the
    already-fixed key i-1 is negative. The first key keeps its sign (w is never forced
    positive). CUBICSPLINE keys negate their tangents with them.

    Returns the track (the same object when nothing flipped) and the number of keys negated.
    Other paths are returned unchanged.
    """
    if track.path != "rotation" or track.key_count < 2:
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


def fix_clip_signs(clip: Clip) -> Clip:
    """`fix_track_signs` on every rotation track; notes how many keys were negated."""
    tracks = []
    notes = list(clip.notes)
    for track in clip.tracks:
        fixed, flipped = fix_track_signs(track)
        if flipped:
            notes.append(
                f"{clip.label}: {track.target} rotation: fixed {flipped} sign flips"
            )
        tracks.append(fixed)
    return Clip(clip.name, tracks, clip.source_index, notes)


def normalize_clip_rotations(clip: Clip) -> Clip:
    """Rotation keys (LINEAR and STEP) scaled to unit length, as glTF players expect; notes
    the channels whose keys were more than 1e-3 off. CUBICSPLINE keys are left as they are
    (their tangents are derivatives of the unnormalized curve, which players normalize).
    Zero keys must have been refused before (`quatanim.checks.zero_quat_problem`)."""
    tracks = []
    notes = list(clip.notes)
    for track in clip.tracks:
        if track.path != "rotation" or track.interpolation == "CUBICSPLINE":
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
