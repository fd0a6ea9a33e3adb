"""Rounding compensated down the hierarchy (``--distance-tolerance`` with every key kept).

A joint's rotation error e turns everything below it: a point r away moves by up to
2·r·sin(e/2), so a rounded hip moves the hand at the end of the arm. When every source key
is kept and only rounded (the all-keys layout of `quatanim.compress`), a child's keys can
undo what its ancestors' rounding did to its frame. Joint c then stores, at each of its key
times t,

    L'_c(t) = W_out(p)(t)⁻¹ · W_src(p)(t) · L_c(t)

where p is c's parent node and W(p) the rotation part of p's world transform (composed root
first from the local rotations: the output's as players decode them, or the source's), so
that c's world rotation is the source's up to c's own rounding. An ancestor k's error e then
moves c's origin o_c, by up to 2·|o_c − o_k|·sin(e/2), and not the whole limb below it: at 12 bits
for every joint, the posed model's largest displacement falls to 0.29–0.39 of plain
rounding on Fox, CesiumMan, BrainStem and a 31-joint capture, for about the same bytes.

World rotations here compose rotations alone: exact where the scales along the chain are
uniform, a close guess elsewhere. Either way the posed certificate (`quatanim.posed`)
certifies what players decode, so compensation only steers what is stored.

No I/O; numpy and the math core only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from quatanim import kinematics, quat
from quatanim.model import Clip, Skeleton, Track

#: A rotation track whose keys all lie within this angle (rad) of its first one holds a
#: constant (a channel stored as one key, or left out): it cannot follow its ancestors'
#: rounding, so it compensates nothing.
STILL_RAD = 1e-6


def can_compensate(track: Track) -> bool:
    """Whether a rotation track's every-key output can absorb its ancestors' rounding: it
    plays as piecewise slerp (LINEAR) through keys that move."""
    if track.path != "rotation" or track.interpolation != "LINEAR" or track.key_count < 2:
        return False
    values = quat.normalize(track.values)
    return bool(quat.angle_between(values, values[:1]).max() > STILL_RAD)


@dataclass(frozen=True)
class Hierarchy:
    """Which rotation track drives which joint of a skeleton, for compensation.

    `parents[j]`: j's parent joint (None for a root); `rest` (J, 4) x y z w: each joint's
    rotation without animation; `joint_of`: track index -> joint, for the clip's rotation
    tracks bound to a joint (`kinematics.bind_tracks`)."""

    parents: tuple[int | None, ...]
    rest: np.ndarray
    joint_of: Mapping[int, int]

    @classmethod
    def of(cls, skeleton: Skeleton, clip: Clip) -> Hierarchy:
        bound = kinematics.bind_tracks(skeleton, clip)
        index = {id(t): i for i, t in enumerate(clip.tracks)}
        joint_of = {index[id(t)]: j for (j, path), t in bound.items() if path == "rotation"}
        rest = np.array([quat.normalize(j.rotation) for j in skeleton.joints]).reshape(-1, 4)
        return cls(tuple(j.parent for j in skeleton.joints), rest, joint_of)

    def order(self) -> list[int]:
        """The rotation track indices, every joint's after its ancestors' (joints come
        parents first)."""
        return sorted(self.joint_of, key=lambda i: self.joint_of[i])

    def follows(self, track: int) -> bool:
        """Whether track `track`'s joint has an ancestor driven by a rotation track (else
        nothing above it rounds, and it stores its own keys)."""
        driven = set(self.joint_of.values())
        j = self.parents[self.joint_of[track]]
        while j is not None:
            if j in driven:
                return True
            j = self.parents[j]
        return False

    def compensated(
        self,
        track: int,
        times: np.ndarray,
        source: Mapping[int, Track],
        output: Mapping[int, Track | None],
    ) -> np.ndarray:
        """Values (m, 4) x y z w, unit, sign-continuous, that track `track` stores at `times`
        so that its joint's world rotation is the source's (see the module docstring).
        `source[j]` / `output[j]`: the rotation track of joint j in the source and as
        decoded (output None or absent: left out, the joint at rest)."""
        joint = self.joint_of[track]
        parent = self.parents[joint]
        own = kinematics.sample(source[joint], times)
        if parent is None:
            return own
        w_src = self._world(parent, times, source)
        w_out = self._world(parent, times, output)
        values = quat.multiply(quat.conjugate(w_out), quat.multiply(w_src, own))
        return quat.fix_signs(quat.normalize(values))[0]

    def _world(
        self, joint: int, times: np.ndarray, tracks: Mapping[int, Track | None]
    ) -> np.ndarray:
        """The rotation part of `joint`'s world transform at `times` (m, 4)."""
        chain = []
        j: int | None = joint
        while j is not None:
            chain.append(j)
            j = self.parents[j]
        world = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), (times.shape[0], 4))
        for j in reversed(chain):
            track = tracks.get(j)
            local = (
                kinematics.sample(track, times)
                if track is not None
                else np.broadcast_to(self.rest[j], (times.shape[0], 4))
            )
            world = quat.multiply(world, local)
        return world


def compensated_weights(
    skeleton: Skeleton, reach: np.ndarray, origins: np.ndarray, compensators: set[int]
) -> np.ndarray:
    """Each joint's rotation weight (J,) when the joints in `compensators` undo their
    ancestors' rounding: the farthest its error moves a point (per unit angle), counting a
    body below a compensating joint c by how far c's origin gets from the joint's
    (`origins[k, c]`), and every other body of its subtree by `reach[k, b]` (the
    `quatanim.distance.reach_table` of the bodies and of their origins)."""
    count = len(skeleton.joints)
    children = skeleton.children()
    weights = np.zeros(count)
    for k in range(count):
        best = reach[k, k]
        stack = list(children[k])
        while stack:
            b = stack.pop()
            if b in compensators:  # (everything below b moves as b's origin does)
                best = max(best, origins[k, b])
                continue
            best = max(best, reach[k, b])
            stack.extend(children[b])
        weights[k] = best
    return weights
