"""Forward kinematics: a `Skeleton` posed by a `Clip`, as a glTF player poses its nodes.

Each joint's local transform at time t is T(translation) · R(rotation) · S(scale), every
property taken from the clip's track for that joint when there is one (evaluated with the
glTF sampler semantics of `quatanim.interp.sample_track`, clamped outside the key range),
else from the joint's rest value. World transforms compose parent before child. Tracks bind
to joints by glTF node index when both know it, else by name.

No I/O here; numpy and the math core only. World-space measurements (joint positions over
time, world-space errors between two clips) are built on `world_transforms`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quatanim import convert, interp
from quatanim.model import Clip, Skeleton, Track


def bind_tracks(skeleton: Skeleton, clip: Clip) -> dict[tuple[int, str], Track]:
    """The clip's tracks by (joint index, path); tracks of no joint are left out."""
    by_node = {j.node: i for i, j in enumerate(skeleton.joints) if j.node is not None}
    by_name = {j.name: i for i, j in enumerate(skeleton.joints)}
    out: dict[tuple[int, str], Track] = {}
    for track in clip.tracks:
        index = by_node.get(track.node) if track.node is not None else None
        if index is None:
            index = by_name.get(track.target)
        if index is not None:
            out.setdefault((index, track.path), track)
    return out


@dataclass
class Pose:
    """Local and world transforms of every joint at `times` (m samples).

    ``local_translation`` (J, m, 3), ``local_rotation`` (J, m, 4) unit x y z w,
    ``local_scale`` (J, m, 3); ``world_position`` (J, m, 3) and ``world_matrix`` (J, m, 3, 3)
    (rotation times scale of the whole chain)."""

    times: np.ndarray
    local_translation: np.ndarray
    local_rotation: np.ndarray
    local_scale: np.ndarray
    world_position: np.ndarray
    world_matrix: np.ndarray


def sample(track: Track, times: np.ndarray) -> np.ndarray:
    """A track's value at `times` (glTF sampler semantics; rotations unit length). LINEAR
    tracks, what the posed certificate samples most, by the compiled
    `quatanim._certify.sample_slerp` and `sample_lerp` (interp's formulas, without their
    per-call overhead)."""
    if track.interpolation == "LINEAR" and track.key_count > 1:
        from quatanim import _certify

        if track.path != "rotation":
            return _certify.sample_lerp(track.times, track.values, times)
        values = _certify.sample_slerp(track.times, track.values, times)
        return values / np.linalg.norm(values, axis=-1, keepdims=True)
    values = interp.sample_track(
        track.times, track.values, track.interpolation, times, path=track.path
    )
    if track.path == "rotation":
        values = values / np.linalg.norm(values, axis=-1, keepdims=True)
    return values


def local_transforms(
    skeleton: Skeleton, clip: Clip | None, times: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(translation (J, m, 3), rotation (J, m, 4), scale (J, m, 3)) of every joint."""
    times = np.asarray(times, dtype=np.float64)
    m = times.shape[0]
    bound = bind_tracks(skeleton, clip) if clip is not None else {}
    count = len(skeleton.joints)
    trans = np.empty((count, m, 3))
    rot = np.empty((count, m, 4))
    scale = np.empty((count, m, 3))
    for i, joint in enumerate(skeleton.joints):
        for path, out, rest in (
            ("translation", trans, joint.translation),
            ("rotation", rot, joint.rotation),
            ("scale", scale, joint.scale),
        ):
            track = bound.get((i, path))
            out[i] = sample(track, times) if track is not None else np.asarray(rest, float)
    return trans, rot, scale


def world_transforms(skeleton: Skeleton, clip: Clip | None, times: np.ndarray) -> Pose:
    """The `Pose` of `skeleton` driven by `clip` (None: the rest pose) at `times`."""
    from quatanim import _certify

    trans, rot, scale = local_transforms(skeleton, clip, times)
    # A_i = A_parent · R_i · diag(s_i), P_i = P_parent + A_parent · t_i (compiled).
    world = _certify.world_pose(skeleton.parent_indices(), trans, rot, scale)
    if world is None:
        convert.matrix_from_quat(rot.reshape(-1, 4))  # raises, naming the bad rotation
        raise ValueError("a rotation is zero or not finite")
    position, matrix = world
    return Pose(np.asarray(times, float), trans, rot, scale, position, matrix)


def world_positions(skeleton: Skeleton, clip: Clip | None, times: np.ndarray) -> np.ndarray:
    """World position of every joint at `times`, shape (J, m, 3)."""
    return world_transforms(skeleton, clip, times).world_position
