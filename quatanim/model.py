"""The one in-memory model every reader produces and every writer consumes.

A `Clip` (one glTF animation) holds `Track`s; a track is one animated property of one node:
key times, key values, how to interpolate between them, and what it targets.

Conventions (see README "Conventions"):

- times: float64 seconds, shape (n,), strictly increasing, >= 0.
- rotation values: unit quaternions, x, y, z, w order (glTF), shape (n, 4).
- translation / scale values: shape (n, 3); weights: shape (n, k), one per morph target.
- CUBICSPLINE values: shape (n, 3, k), per key [in-tangent, value, out-tangent] (glTF order),
  tangents in units per second.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

PATHS = ("rotation", "translation", "scale", "weights")


INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
#: Components per key for each path (weights: one per morph target, so not fixed).
PATH_WIDTH = {"rotation": 4, "translation": 3, "scale": 3}


@dataclass(frozen=True)
class TrackSource:
    """Where a track came from in a glTF document, so writers can keep untouched data as is."""

    animation: int
    channel: int
    sampler: int
    input_accessor: int
    output_accessor: int


@dataclass(frozen=True, eq=False)
class Track:
    """One animated property of one node.

    Attributes
    ----------
    target : str
        The node's name (CSV target or glTF node name; ``node<i>`` for unnamed glTF nodes).
    path : str
        One of "rotation", "translation", "scale", "weights".
    times : ndarray, shape (n,)
        Key times in seconds, float64, strictly increasing.
    values : ndarray, shape (n, k) or (n, 3, k) for CUBICSPLINE
        Key values; rotations are (x, y, z, w) quaternions.
    interpolation : str
        "LINEAR", "STEP" or "CUBICSPLINE" (glTF sampler semantics).
    node : int or None
        Node index in the glTF document the track belongs to, when known.
    source : TrackSource or None
        Where the track was read from in a glTF file (kept through operations, so the writer
        can put a changed track back into the channel it came from).
    pristine : bool
        True while times and values are exactly those of `source`: the writer then keeps the
        original accessors byte for byte. Operations that change keys clear it.
    """

    target: str
    path: str
    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"
    node: int | None = None
    source: TrackSource | None = None
    pristine: bool = False

    @property
    def key_count(self) -> int:
        return int(self.times.shape[0])

    @property
    def width(self) -> int:
        """Components per key value (4 for rotation, 3 for translation/scale, k for weights)."""
        return int(self.values.shape[-1])

    @property
    def key_values(self) -> np.ndarray:
        """The values at the keys, shape (n, k): for CUBICSPLINE the middle of each triplet."""
        if self.interpolation == "CUBICSPLINE":
            return self.values[:, 1, :]
        return self.values

    def with_keys(self, times: np.ndarray, values: np.ndarray, **changes: object) -> Track:
        """A copy with new keys (and any other field changes), no longer `pristine`."""
        return dataclasses.replace(
            self,
            times=times,
            values=values,
            pristine=False,
            **changes,  # type: ignore[arg-type]
        )


@dataclass
class Clip:
    """One animation: a named set of tracks played together.

    `notes` collects what readers and operations did that a user should hear about
    (keys added by Euler densification, matrices projected to rotations, sign flips fixed).
    """

    name: str | None
    tracks: list[Track]
    source_index: int | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def label(self) -> str:
        """How messages (and CSV files) name the animation: its name, or ``#<index>`` for an
        unnamed one, its index in the file (as `info` shows it)."""
        if self.name:
            return self.name
        return f"#{self.source_index if self.source_index is not None else 0}"

    @property
    def duration(self) -> float:
        if not self.tracks:
            return 0.0
        return float(max(t.times[-1] for t in self.tracks) - min(t.times[0] for t in self.tracks))

    @property
    def targets(self) -> list[str]:
        """Target names in first-appearance order."""
        seen: dict[str, None] = {}
        for track in self.tracks:
            seen.setdefault(track.target, None)
        return list(seen)


@dataclass(frozen=True)
class Joint:
    """One node of a `Skeleton`: a name, its parent and its rest transform.

    Attributes
    ----------
    name : str
        Unique within the skeleton; tracks bind to it by this name (or by `node`).
    parent : int or None
        Index of the parent joint in `Skeleton.joints` (always an earlier one), None for a root.
    translation, rotation, scale : ndarray
        The rest transform relative to the parent: (3,), (4,) x y z w quaternion, (3,). A
        BVH joint rests at its OFFSET with no rotation.
    channels : tuple of str or None
        BVH only: the joint's channel names in file order (``Xposition`` .. ``Zrotation``;
        empty for End Sites and ``CHANNELS 0``); None for nodes that are not from BVH.
    end_site : bool
        BVH only: an End Site, a leaf that marks where the parent's bone ends.
    node : int or None
        The glTF node index, when the skeleton was read from a glTF document.
    """

    name: str
    parent: int | None
    translation: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))
    channels: tuple[str, ...] | None = None
    end_site: bool = False
    node: int | None = None


@dataclass
class Skeleton:
    """A node hierarchy (a forest): joints in an order where every parent comes before its
    children, as BVH files and `quatanim.io.gltf_read.read_skeleton` give them.

    `quatanim.kinematics` poses it with a `Clip` (world transforms of every joint at any
    time); the BVH reader produces one, and writers of BVH and of skinned glTF scenes
    consume it.
    """

    joints: list[Joint]

    def __post_init__(self) -> None:
        for i, joint in enumerate(self.joints):
            if joint.parent is not None and not 0 <= joint.parent < i:
                raise ValueError(
                    f"joint {i} ({joint.name!r}): parent {joint.parent} does not come before it"
                )

    def __len__(self) -> int:
        return len(self.joints)

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    def children(self) -> list[list[int]]:
        """The children of every joint, in joint order."""
        out: list[list[int]] = [[] for _ in self.joints]
        for i, joint in enumerate(self.joints):
            if joint.parent is not None:
                out[joint.parent].append(i)
        return out

    def parent_indices(self) -> np.ndarray:
        """Each joint's parent index, -1 for a root, as float64 (J,): what the compiled
        kernels take (`quatanim._certify.world_pose`, `piece_bounds`)."""
        return np.array([-1 if j.parent is None else j.parent for j in self.joints], float)

    def roots(self) -> list[int]:
        return [i for i, j in enumerate(self.joints) if j.parent is None]
