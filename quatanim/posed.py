"""The error people see: how far the posed model moves between two animations.

Two clips (a source and its resampled output) pose the same `Skeleton`. Every joint j
carries a *body*: the points it moves, as a ball of radius ``radius[j]`` in its own frame
(skinned vertices after the inverse bind matrix, the vertices of a mesh on the node, or
shell points around a node that carries no geometry; see `quatanim.io.gltf_bodies`). A
point u of joint j is at ``x(t) = P_j(t) + A_j(t) u`` in the world, with P_j the joint's
world position and A_j its world linear map (rotation times scale of the whole chain). A
skinned vertex is a convex combination of such points, so its displacement is at most
the largest of its joints'.

The displacement of body j at time t is bounded by

    d_j(t) = |ΔP_j(t)| + σ_max(ΔA_j(t)) · radius[j]          (Δ = output − source)

or, tighter, where the body's points are held by balls (`Clusters`: centre c, radius ρ,
each within radius[j] of the origin), by the largest |ΔP_j + ΔA_j c| + σ_max(ΔA_j) ρ;
and `certify` bounds max_t d_j(t) over the whole animation, rigorously, for sources and
outputs that play as piecewise slerp / piecewise linear tracks (LINEAR and STEP; curved
sources are certified through their dense proxies by the caller):

1. *Pieces.* Between consecutive key times of any track of either clip (the union), every
   local rotation turns at a constant spatial angular velocity (slerp) and every local
   translation and scale moves at a constant rate, so each piece's velocities follow
   exactly from the piece's end values.
2. *Values at the piece ends* come from exact forward kinematics of both clips.
3. *A rate bound.* With L_j = R_j S_j the local linear map and τ_j the local translation,
   A_j = A_p L_j and P_j = P_p + A_p τ_j (p the parent), so on a piece

       ‖ΔȦ_j‖ ≤ ‖ΔȦ_p‖‖L'_j‖ + ‖Ȧ_p‖‖ΔL_j‖ + ‖ΔA_p‖‖L̇'_j‖ + ‖A_p‖‖ΔL̇_j‖
       |ΔṖ_j| ≤ |ΔṖ_p| + ‖ΔȦ_p‖|τ'_j| + ‖Ȧ_p‖|Δτ_j| + ‖ΔA_p‖|τ̇'_j| + ‖A_p‖|Δτ̇_j|

   with the local terms bounded from the piece's rotation error e_j (its sup from the end
   values and the Lipschitz constant |w'_j − w_j|, the difference of the two angular
   velocities, exactly as the per-channel certificate in `quatanim._certify`):
   ‖ΔL_j‖ ≤ 2 sin(e_j/2)‖S'_j‖ + ‖ΔS_j‖, ‖ΔL̇_j‖ ≤ (|Δw_j| + 2 sin(e_j/2)|w_j|)‖S'_j‖ +
   |w_j|‖ΔS_j‖ + 2 sin(e_j/2)‖Ṡ'_j‖ + ‖ΔṠ_j‖, ‖L̇_j‖ ≤ |w_j|‖S_j‖ + ‖Ṡ_j‖. These are
   *differences*: where the output follows the motion, the rate is small. Each joint also
   gets the second bound sup ‖f'‖ ≤ ‖f(b) − f(a)‖/h + (h/2) sup ‖f''‖ for f = ΔA_j and
   ΔP_j (smooth on a piece), with ‖Ä_j‖ ≤ ‖Ä_p‖‖L_j‖ + 2‖Ȧ_p‖‖L̇_j‖ + ‖A_p‖‖L̈_j‖,
   ‖L̈_j‖ ≤ |w_j|²‖S_j‖ + 2|w_j|‖Ṡ_j‖ and |P̈_j| ≤ |P̈_p| + ‖Ä_p‖|τ_j| + 2‖Ȧ_p‖|τ̇_j| for
   each clip; the smaller is kept. It sees a world difference that stays small while the
   local ones do not (a child whose keys undo its parent's error, `quatanim.compensate`).
4. *Per piece*, d_j is Lipschitz with constant r_j = |ΔṖ_j| + ‖ΔȦ_j‖ radius[j], hence

       max d_j ≤ (d_j(a) + d_j(b) + r_j (b − a)) / 2

   and pieces whose bound is above the target are bisected (branch and bound) until it
   holds or a measured value exceeds it.

No I/O here. Times in seconds, lengths in scene units, angles in radians.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from quatanim import kinematics, morphs, quat
from quatanim.model import Clip, Skeleton, Track
from quatanim.morphs import MorphGain, MorphTargets

#: Relative margin on every computed bound: float64 rounding of the forward kinematics, and
#: slerp between stored keys a little off unit length (float32: |q| − 1 ~ 1e-7), whose speed
#: is constant only to that order.
RELATIVE_MARGIN = 1e-6
#: Bisection levels of the branch and bound (a piece is split into at most 2**levels).
MAX_LEVELS = 14
#: Sample times kept as `Displacement.peaks`.
PEAKS = 64
#: Joints × pieces from which `certify` runs its groups on threads. Below it, Python's share
#: of the work makes threads slower (Fox's animations, about 6,000, by a third); above it
#: they pay (a 31-joint capture, about 230,000: half the time).
THREADED_WORK = 50_000
#: A piece in which any local rotation turns more than this (rad) is split first, so the
#: angular velocity read from its end values is that of the shorter arc players take.
MAX_PIECE_TURN = math.pi / 2


@dataclass
class SkinnedVertices:
    """One skinned primitive: bind-space positions (n, 3), for each of its k influences the
    skeleton joint index (n, k) and weight (n, k), and each skeleton joint's inverse bind
    matrix (J, 4, 4) (identity for joints this skin does not use)."""

    positions: np.ndarray
    joints: np.ndarray
    weights: np.ndarray
    inverse_bind: np.ndarray
    #: Its POSITION morph targets, when it has any.
    morph: MorphTargets | None = None


def shell_points(shell: float) -> np.ndarray:
    """A shell body's seven points in its joint's frame (7, 3): the origin, then ±`shell`
    along x, y and z."""
    return np.concatenate([np.zeros((1, 3)), np.eye(3), -np.eye(3)]) * float(shell)


#: Balls per body in `Clusters.of_points` (a k-d split in halves: a power of two).
CLUSTERS = 8


@dataclass
class Clusters:
    """Each body's points as a few balls in its joint's frame, tighter than one ball about
    the joint's origin: the displacement of a ball with centre c and radius ρ is at most
    ``|ΔP + ΔA·c| + σ_max(ΔA)·ρ``, exact for its centre, so where the points lie on one side
    of the origin (a limb, a mesh off its node) or on several (a shell's seven points) the
    bound follows them. Rows are grouped by joint, in increasing joint order.

    Attributes
    ----------
    joint : ndarray, shape (C,)
        The joint (skeleton index) of each ball.
    centre : ndarray, shape (C, 3)
    radius : ndarray, shape (C,)
    """

    joint: np.ndarray
    centre: np.ndarray
    radius: np.ndarray

    @staticmethod
    def empty() -> Clusters:
        return Clusters(np.zeros(0, np.intp), np.zeros((0, 3)), np.zeros(0))

    @staticmethod
    def of_points(
        joint: int, points: np.ndarray, extra: np.ndarray | None = None, leaves: int = CLUSTERS
    ) -> Clusters:
        """Balls holding `points` (n, 3) of one joint, each point widened by `extra` (n,)
        (how far morph targets can move it): halves split at the median of the longest
        side of their bounding box until `leaves` (deterministic), each ball centred on
        its box."""
        pad = np.zeros(points.shape[0]) if extra is None else np.asarray(extra, float)
        parts = [np.arange(points.shape[0])]
        while len(parts) < leaves:
            split = []
            for part in parts:
                if part.size < 2:
                    split.append(part)
                    continue
                p = points[part]
                axis = int(np.argmax(p.max(axis=0) - p.min(axis=0)))
                order = part[np.argsort(p[:, axis], kind="stable")]
                half = order.size // 2
                split.extend([order[:half], order[half:]])
            if len(split) == len(parts):
                break
            parts = split
        centres, radii = [], []
        for part in parts:
            if not part.size:
                continue
            p = points[part]
            c = 0.5 * (p.max(axis=0) + p.min(axis=0))
            centres.append(c)
            radii.append(float(np.max(np.linalg.norm(p - c, axis=1) + pad[part])))
        count = len(centres)
        return Clusters(
            np.full(count, joint, np.intp), np.reshape(centres, (count, 3)), np.asarray(radii)
        )

    @staticmethod
    def join(parts: list[Clusters]) -> Clusters:
        if not parts:
            return Clusters.empty()
        joint = np.concatenate([p.joint for p in parts])
        order = np.argsort(joint, kind="stable")
        centre = np.concatenate([p.centre for p in parts])
        radius = np.concatenate([p.radius for p in parts])
        return Clusters(joint[order], centre[order], radius[order])

    def without(self, joints: np.ndarray) -> Clusters:
        """These balls but those of `joints` (J-long bool mask)."""
        keep = ~np.asarray(joints, bool)[self.joint]
        return Clusters(self.joint[keep], self.centre[keep], self.radius[keep])

    def widened(self, extra: np.ndarray) -> Clusters:
        """Every ball of joint j wider by extra[j]."""
        return Clusters(self.joint, self.centre, self.radius + np.asarray(extra)[self.joint])

    def subset(self, index: np.ndarray) -> Clusters:
        """The balls of the joints `index` (increasing), renumbered as their positions."""
        where = np.full(int(max(self.joint.max(initial=-1), index.max(initial=-1))) + 1, -1)
        where[index] = np.arange(index.size)
        mine = where[self.joint] >= 0
        return Clusters(where[self.joint[mine]], self.centre[mine], self.radius[mine])

    def reach(self, count: int) -> np.ndarray:
        """Per joint (count,): the farthest any of its balls gets from its origin (0: none)."""
        out = np.zeros(count)
        np.maximum.at(out, self.joint, np.linalg.norm(self.centre, axis=1) + self.radius)
        return out

    def packed(self, count: int) -> tuple[np.ndarray, np.ndarray]:
        """(offsets (count + 1,), rows (C, 4)) as `quatanim._certify.piece_bounds` takes them."""
        offsets = np.searchsorted(self.joint, np.arange(count + 1)).astype(np.float64)
        return offsets, np.concatenate([self.centre, self.radius[:, None]], axis=1)

    def displacement(
        self, dp: np.ndarray, da: np.ndarray, sigma: np.ndarray, radius: np.ndarray
    ) -> np.ndarray:
        """Per joint and time (J, m): ``|ΔP| + σ·radius`` for joints without balls, else
        the largest ``|ΔP + ΔA·c| + σ·ρ`` over theirs (dp (J, m, 3), da (J, m, 3, 3), sigma
        (J, m) = σ_max(ΔA))."""
        out = np.linalg.norm(dp, axis=-1) + sigma * np.asarray(radius)[:, None]
        if self.joint.size:
            j = self.joint
            moved = dp[j] + np.einsum("cmik,ck->cmi", da[j], self.centre)
            d = np.linalg.norm(moved, axis=-1) + sigma[j] * self.radius[:, None]
            has = np.zeros(out.shape[0], bool)
            has[j] = True
            balls = np.zeros_like(out)
            np.maximum.at(balls, j, d)
            out = np.where(has[:, None], balls, out)
        return out


@dataclass
class Bodies:
    """The bodies of every joint of a skeleton.

    Attributes
    ----------
    radius : ndarray, shape (J,)
        Radius (scene units, the joint's own frame) of the ball holding the joint's points.
    kind : list of str
        Per joint: "skin", "mesh", "shell" or "none" (the node of a skinned mesh: its own
        transform does not move the skinned vertices).
    rigid : dict
        Joint index -> its mesh's vertices (m, 3) in its frame.
    skinned : list of SkinnedVertices
    rigid_morph : dict
        Joint index -> the morph targets of its mesh's vertices (as in `rigid`).
    morph_gains : list of MorphGain
        Per node whose weights drive morph targets: how far a unit of each weight moves
        each body's points (`quatanim.morphs`).
    clusters : Clusters
        The bodies' points as balls (each within the joint's `radius`), which the
        certificate uses where a joint has them.
    size : float
        The model's size: the diagonal of the meshes' bounding box in the rest pose, or of
        the joints' positions there when there is no mesh.
    shell : float
        The shell distance used.
    """

    radius: np.ndarray
    kind: list[str]
    rigid: dict[int, np.ndarray] = field(default_factory=dict)
    skinned: list[SkinnedVertices] = field(default_factory=list)
    size: float = 0.0
    shell: float = 0.0
    rigid_morph: dict[int, MorphTargets] = field(default_factory=dict)
    morph_gains: list[MorphGain] = field(default_factory=list)
    clusters: Clusters = field(default_factory=Clusters.empty)

    def with_shell(self, shell: float) -> Bodies:
        """The same bodies with shell points at `shell` (scene units) around every joint
        that carries no geometry (each of the seven points its own ball of radius 0)."""
        shells = np.asarray(self.kind) == "shell"
        radius = np.where(shells, float(shell), self.radius)
        points = shell_points(shell)
        balls = [
            Clusters(np.full(7, j, np.intp), points, np.zeros(7)) for j in np.flatnonzero(shells)
        ]
        clusters = Clusters.join([self.clusters.without(shells), *balls])
        return dataclasses.replace(
            self, radius=radius, kind=list(self.kind), shell=float(shell), clusters=clusters
        )

    @property
    def moves(self) -> np.ndarray:
        """Per joint: whether it has a body (the node of a skinned mesh has none)."""
        return np.asarray(self.kind) != "none"


def skin_positions(skin: SkinnedVertices, position: np.ndarray, linear: np.ndarray) -> np.ndarray:
    """`skin_positions_over_time` at one time: joint world positions (J, 3) and linear maps
    (J, 3, 3) → vertex positions (n, 3)."""
    return skin_positions_over_time(skin, position[:, None], linear[:, None])[0]


#: Vertices × times skinned at once by `skin_positions_over_time` (its blended matrices,
#: 96 bytes each, stay in cache).
SKIN_BLOCK = 1 << 12


def skin_positions_over_time(
    skin: SkinnedVertices,
    position: np.ndarray,
    linear: np.ndarray,
    points: np.ndarray | None = None,
    *,
    vectors: bool = False,
) -> np.ndarray:
    """Linear blend skinning at m times: joint world positions (J, m, 3) and linear maps
    (J, m, 3, 3) → vertex positions (m, n, 3). `points` are the bind-space positions, (n, 3)
    or per time (m, n, 3) (morphed vertices; default the skin's own); with `vectors` they
    are displacements (homogeneous coordinate 0: the joints' positions do not apply).

    Each vertex v (homogeneous, bind space) goes to ``Σ_k w_k (W_k · IBM_k) v`` (the xyz of
    the product, as three.js computes it), with W_k = [linear | position] of its k-th
    joint and the weights normalized when they do not sum to one, as players do. The
    joints' matrices are blended first (one matrix product of the weights with them, for
    a block of vertices at every time, small enough to stay in cache), then applied."""
    n, m = skin.positions.shape[0], position.shape[1]
    if n == 0 or m == 0:
        return np.zeros((m, n, 3))
    base = skin.positions if points is None else np.asarray(points, dtype=np.float64)
    used, column, weights = _skin_weights(skin)
    world = np.concatenate([linear[used], position[used][..., None]], axis=-1)  # (U, m, 3, 4)
    # Per joint, W · IBM with its 4 columns first, over every time: (U, 4 m 3).
    per_joint = (world @ skin.inverse_bind[used][:, None]).transpose(0, 3, 1, 2)
    per_joint = np.ascontiguousarray(per_joint).reshape(used.size, 4 * m * 3)
    out = np.empty((m, n, 3))
    step = max(1, SKIN_BLOCK // max(m, 1))
    for i in range(0, n, step):
        # The block's weights on every joint used (dense only per block: bounded memory).
        count = min(step, n - i)
        dense = np.zeros((count, used.size))
        rows = np.repeat(np.arange(count), column.shape[1])
        np.add.at(dense, (rows, column[i : i + count].reshape(-1)), weights[i : i + count].ravel())
        blended = (dense @ per_joint).reshape(-1, 4, m, 3)
        # (count, m or 1, 3): each vertex's point at every time.
        v = base[i : i + step, None] if base.ndim == 2 else base[:, i : i + step].transpose(1, 0, 2)
        # The homogeneous coordinate is 1 for points, 0 for displacements.
        block = np.zeros_like(blended[:, 3]) if vectors else blended[:, 3].copy()
        for c in range(3):
            block += blended[:, c] * v[:, :, c, None]
        out[:, i : i + step] = block.transpose(1, 0, 2)
    return out


def skin_displacements(
    skin: SkinnedVertices,
    position_a: np.ndarray,
    linear_a: np.ndarray,
    position_b: np.ndarray,
    linear_b: np.ndarray,
    points_a: np.ndarray | None = None,
    points_b: np.ndarray | None = None,
) -> np.ndarray:
    """How far each vertex of `skin` is between two poses at m times (m, n): skinning is
    linear in the joints' matrices, so this skins their differences (one pass, and no
    cancellation between two nearly equal positions). With morphed bind-space points
    (m, n, 3) for each pose, B·p_b − A·p_a = (B − A)·p_a + B·(p_b − p_a)."""
    moved = skin_positions_over_time(skin, position_b - position_a, linear_b - linear_a, points_a)
    if points_b is not None:
        base = skin.positions if points_a is None else points_a
        moved += skin_positions_over_time(skin, position_b, linear_b, points_b - base, vectors=True)
    return np.sqrt(np.einsum("mni,mni->mn", moved, moved))


def morphed_points(
    base: np.ndarray,
    morph: MorphTargets | None,
    tracks: dict[tuple[int, str], Track],
    times: np.ndarray,
) -> np.ndarray | None:
    """Bind-space (or mesh-frame) points (m, n, 3) of vertices `base` (n, 3) with their
    morph targets at `times` as `tracks` (`kinematics.bind_tracks`) weigh them; None
    without targets (the points do not move)."""
    if morph is None:
        return None
    weights = morphs.weights_at(tracks, morph.driver, morph.default, times)
    return morph.positions(base, weights)


def rigid_displacements(
    verts: np.ndarray,
    morph: MorphTargets | None,
    joint: int,
    poses: tuple[kinematics.Pose, kinematics.Pose],
    tracks: tuple[dict[tuple[int, str], Track], dict[tuple[int, str], Track]],
    times: np.ndarray,
) -> np.ndarray:
    """How far each vertex (n, 3) of a mesh on `joint` is between two poses at m times (m, n):
    its node's world transform applied to the vertex as each clip's morph weights place it
    (`poses`, `tracks`: the two clips' `kinematics.Pose` and bound tracks at `times`)."""
    moved = []
    for pose, bound in zip(poses, tracks, strict=True):
        points = morphed_points(verts, morph, bound, times)
        if points is None:
            points = np.broadcast_to(verts, (times.size, *verts.shape))
        linear = pose.world_matrix[joint]  # (m, 3, 3)
        moved.append(
            pose.world_position[joint][:, None] + np.einsum("kij,knj->kni", linear, points)
        )
    return np.linalg.norm(moved[1] - moved[0], axis=-1)


def morph_widened(
    radius: np.ndarray,
    clusters: Clusters,
    morph: list[MorphGain] | None,
    source: Clip,
    skeleton: Skeleton,
) -> tuple[np.ndarray, Clusters]:
    """The bodies' radius and balls widened by what `source`'s morph weights can move their
    points (`morphs.morph_reach`): what the certificate's balls hold."""
    if not morph:
        return radius, clusters
    wider = morphs.morph_reach(morph, source, skeleton)
    return radius + wider, clusters.widened(wider)


def _skin_weights(skin: SkinnedVertices) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joints `skin` refers to (U,), each influence's column among them (n, k) and its
    weight (n, k), normalized where a vertex's weights sum to more than zero."""
    used, column = np.unique(skin.joints, return_inverse=True)
    total = skin.weights.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        weights = np.where(total > 0, skin.weights / total, skin.weights)
    return used, column.reshape(skin.joints.shape), weights


def shell_bodies(skeleton: Skeleton, clip: Clip | None = None) -> Bodies:
    """Bodies for a skeleton without geometry (BVH, CSV targets): shell points around every
    joint (set their distance with `Bodies.with_shell`); the size is that of the joints'
    positions at the first key of `clip` (the rest pose without one)."""
    count = len(skeleton.joints)
    times = posed_first_time(clip)
    where = kinematics.world_transforms(skeleton, clip, times).world_position[:, 0]
    size = float(np.linalg.norm(where.max(axis=0) - where.min(axis=0))) if count else 0.0
    return Bodies(np.zeros(count), ["shell"] * count, size=size)


def posed_first_time(clip: Clip | None) -> np.ndarray:
    """The clip's first key time (as a (1,) array; 0 without a clip or keys)."""
    if clip is None or not clip.tracks:
        return np.zeros(1)
    return np.array([min(float(t.times[0]) for t in clip.tracks)])


def measure(
    skeleton: Skeleton, bodies: Bodies, source: Clip, output: Clip, times: np.ndarray
) -> tuple[float, int, int | None, float]:
    """The largest displacement of actual points at `times` (skinned vertices by linear
    blend skinning, mesh vertices, the seven shell points of shell bodies): (distance, joint,
    vertex (None for shell points), time)."""
    times = np.asarray(times, dtype=np.float64)
    if not times.size:
        return (0.0, 0, None, 0.0)
    worst: tuple[float, int, int | None, float] = (0.0, 0, None, float(times[0]))
    src = kinematics.world_transforms(skeleton, source, times)
    out = kinematics.world_transforms(skeleton, output, times)
    src_tracks = kinematics.bind_tracks(skeleton, source)
    out_tracks = kinematics.bind_tracks(skeleton, output)
    points = shell_points(bodies.shell)
    for skin in bodies.skinned:
        d = skin_displacements(
            skin,
            src.world_position,
            src.world_matrix,
            out.world_position,
            out.world_matrix,
            morphed_points(skin.positions, skin.morph, src_tracks, times),
            morphed_points(skin.positions, skin.morph, out_tracks, times),
        )  # (m, n)
        m, v = (int(x) for x in np.unravel_index(int(np.argmax(d)), d.shape))
        if d[m, v] > worst[0]:
            w = int(np.argmax(skin.weights[v]))
            worst = (float(d[m, v]), int(skin.joints[v, w]), v, float(times[m]))
    for j, verts in bodies.rigid.items():
        d = rigid_displacements(
            verts, bodies.rigid_morph.get(j), j, (src, out), (src_tracks, out_tracks), times
        )  # (m, n)
        m, v = (int(x) for x in np.unravel_index(int(np.argmax(d)), d.shape))
        if d[m, v] > worst[0]:
            worst = (float(d[m, v]), j, v, float(times[m]))
    for m, t in enumerate(times):
        shells = [j for j, k in enumerate(bodies.kind) if k == "shell"]
        if shells:
            js = np.asarray(shells)
            a = src.world_position[js, m][:, None] + np.einsum(
                "jik,pk->jpi", src.world_matrix[js, m], points
            )
            b = out.world_position[js, m][:, None] + np.einsum(
                "jik,pk->jpi", out.world_matrix[js, m], points
            )
            d = np.linalg.norm(a - b, axis=-1).max(axis=1)
            k = int(np.argmax(d))
            if d[k] > worst[0]:
                worst = (float(d[k]), int(js[k]), None, float(t))
    return worst


@dataclass
class Displacement:
    """What `certify` found.

    Attributes
    ----------
    bound : float
        Certified upper bound on the displacement of any body point at any time.
    measured : float
        The largest displacement bound evaluated at a sample time (``d_j(t)``: the ball of
        each body, exact forward kinematics); the true maximum over the actual points lies
        between the vertices' measured value and `bound`.
    joint, time : int, float
        The joint (index into the skeleton) and time of `measured`.
    per_joint : ndarray, shape (J,)
        The certified bound per joint body.
    samples : int
        Sample times evaluated.
    peaks : ndarray
        The sample times with the largest displacements (at most `PEAKS`, largest first):
        where to measure actual vertices.
    """

    bound: float
    measured: float
    joint: int
    time: float
    per_joint: np.ndarray
    samples: int
    peaks: np.ndarray


def key_times(clips: list[Clip]) -> np.ndarray:
    """Every key time of every track of `clips`, sorted and unique."""
    parts = [t.times for clip in clips for t in clip.tracks]
    if not parts:
        return np.zeros(1)
    return np.unique(np.concatenate(parts))


def sigma_max(m: np.ndarray) -> np.ndarray:
    """Largest singular value (operator norm) of each 3×3 matrix of `m` (..., 3, 3), from
    the largest eigenvalue λ of mᵀm by the closed form for symmetric 3×3 matrices: with
    q = tr/3, p = √(‖mᵀm − qI‖²_F / 6) and φ = acos(det((mᵀm − qI)/p) / 2) / 3,
    λ = q + 2p cos φ, capped by the trace (it bounds λ for a PSD matrix: a safe cap on
    rounding) and rounded up (σ = √λ · (1 + 1e-7): never below the true value by more than
    float64 rounding). Compiled (`quatanim._certify.sigma_max`): the certificate's ‖ΔA‖,
    the proxies' ‖ΔA_parent‖ and the plots' ball bound (no SVD)."""
    from quatanim import _certify

    return _certify.sigma_max(m)


def singular_range(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(largest, smallest) singular value of each 3×3 matrix of `m` (..., 3, 3), without an
    SVD: σ₁ by `sigma_max`, σ₃ as |det m| / σ₁(adj m) (the adjugate's singular values are
    |det m| / σᵢ; its rows are cross products of m's columns), both rounded outwards, so
    their ratio bounds the condition number (a singular matrix gets σ₃ = 0)."""
    m = np.asarray(m, dtype=np.float64)
    largest = sigma_max(m)
    c0, c1, c2 = m[..., :, 0], m[..., :, 1], m[..., :, 2]
    adj = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=-2)
    # Rounding: the triple product and the cross products are off by at most a few ulps
    # of σ₁³ and σ₁² (every column is at most σ₁ long): |det| rounded down, σ₁(adj) up.
    det = np.maximum(
        np.abs(np.einsum("...i,...i->...", c0, adj[..., 0, :])) - 1e-14 * largest**3, 0
    )
    inverse_norm = sigma_max(adj) + 1e-14 * largest**2
    with np.errstate(divide="ignore", invalid="ignore"):
        smallest = np.where(inverse_norm > 0, det / inverse_norm, 0.0)
    return largest, smallest


@dataclass
class _Sampled:
    """Local and world values of every joint at m times (one clip)."""

    rotation: np.ndarray  # (J, m, 4) unit, local
    translation: np.ndarray  # (J, m, 3)
    scale: np.ndarray  # (J, m, 3)
    position: np.ndarray  # (J, m, 3) world
    linear: np.ndarray  # (J, m, 3, 3) world


def _sample(skeleton: Skeleton, clip: Clip, times: np.ndarray) -> _Sampled:
    pose = kinematics.world_transforms(skeleton, clip, times)
    return _Sampled(
        pose.local_rotation,
        pose.local_translation,
        pose.local_scale,
        pose.world_position,
        pose.world_matrix,
    )


def _slice(s: _Sampled, which: slice) -> _Sampled:
    """The samples `which` (along the time axis) of `s`."""
    return _Sampled(
        s.rotation[:, which],
        s.translation[:, which],
        s.scale[:, which],
        s.position[:, which],
        s.linear[:, which],
    )


def _has_steps(clips: list[Clip]) -> bool:
    return any(t.interpolation == "STEP" for c in clips for t in c.tracks)


class _Evaluator:
    """Both clips sampled at a set of times: right limits at every time and, when a STEP
    track can jump there, left limits too."""

    def __init__(
        self,
        skeleton: Skeleton,
        source: Clip,
        output: Clip,
        radius: np.ndarray,
        clusters: Clusters | None = None,
    ):
        self.skeleton = skeleton
        self.source = source
        self.output = output
        self.clusters = clusters if clusters is not None else Clusters.empty()
        # The rate bound takes the farthest any ball gets from the origin.
        count = len(skeleton.joints)
        self.radius = np.maximum(np.asarray(radius, dtype=np.float64), self.clusters.reach(count))
        self.packed = self.clusters.packed(count) if self.clusters.joint.size else None
        self.steps = _has_steps([source, output])
        self.parent_index = skeleton.parent_indices()

    def ends(self, a: np.ndarray, b: np.ndarray) -> tuple[_Sampled, ...]:
        """(source at a, output at a, source at b⁻, output at b⁻) for pieces [a, b]."""
        sa, oa = _sample(self.skeleton, self.source, a), _sample(self.skeleton, self.output, a)
        left = np.nextafter(b, -np.inf) if self.steps else b
        sb = _sample(self.skeleton, self.source, left)
        ob = _sample(self.skeleton, self.output, left)
        return sa, oa, sb, ob

    def consecutive(self, times: np.ndarray) -> tuple[_Sampled, ...]:
        """The ends of the pieces between consecutive `times`, sampling each time once
        (right limits at every time but the last, left limits at every time but the
        first): (source at a, output at a, source at b⁻, output at b⁻)."""
        src = _sample(self.skeleton, self.source, times)
        out = _sample(self.skeleton, self.output, times)
        if self.steps:
            left = np.nextafter(times, -np.inf)
            src_left = _sample(self.skeleton, self.source, left)
            out_left = _sample(self.skeleton, self.output, left)
        else:
            src_left, out_left = src, out
        head, tail = slice(0, -1), slice(1, None)
        return (
            _slice(src, head),
            _slice(out, head),
            _slice(src_left, tail),
            _slice(out_left, tail),
        )

    def displacement(self, s: _Sampled, o: _Sampled) -> np.ndarray:
        """d_j at each sample, shape (J, m)."""
        dm = o.linear - s.linear
        d = self.clusters.displacement(o.position - s.position, dm, sigma_max(dm), self.radius)
        return d * (1.0 + RELATIVE_MARGIN)

    def piece_bounds(
        self, a: np.ndarray, b: np.ndarray, ends: tuple[_Sampled, ...] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(bound per joint and piece (J, k), d at the piece starts (J, k)) for pieces
        [a, b] (k pieces, each inside one piece of the key time union): step 4's
        (d(a) + d(b) + r h) / 2 with step 3's rate r, compiled
        (`quatanim._certify.piece_bounds`)."""
        from quatanim import _certify

        sa, oa, sb, ob = ends if ends is not None else self.ends(a, b)
        fields = [
            (x.rotation, x.translation, x.scale, x.position, x.linear) for x in (sa, oa, sb, ob)
        ]
        return _certify.piece_bounds(
            self.parent_index, self.radius, b - a, RELATIVE_MARGIN, fields, self.packed
        )


def certify(
    skeleton: Skeleton,
    source: Clip,
    output: Clip,
    radius: np.ndarray,
    *,
    target: float,
    levels: int = MAX_LEVELS,
    moves: np.ndarray | None = None,
    morph: list[MorphGain] | None = None,
    clusters: Clusters | None = None,
) -> Displacement:
    """Bound the displacement of every body point between `source` and `output` posing
    `skeleton` at every instant (see the module docstring).

    Pieces whose bound exceeds `target` are bisected up to `levels` times; the returned
    bound is the largest piece bound that remains (so it may be above `target`: the caller
    decides). `radius` (J,) is each joint's body radius (0: its origin only); `moves` (J,
    bool) says which joints have a body at all (default all; the node of a skinned mesh
    moves none of its vertices). `morph` (`Bodies.morph_gains`) adds what the weights'
    errors move (`quatanim.morphs.morph_offset`) to each body's bound, and widens each
    body by what the source's weights can move its points (`morphs.morph_reach`).
    `clusters` (`Bodies.clusters`): the bodies' points as balls, used instead of the ball
    about the origin where a joint has them.

    A joint's pose depends only on its ancestors, so each chain from a root to a leaf is
    certified on its own, its pieces cut at the key times of its own tracks only (a joint
    on several chains gets the largest of their bounds).
    """
    count = len(skeleton.joints)
    has_body = np.ones(count, bool) if moves is None else np.asarray(moves, bool)
    relevant = _relevant(skeleton, has_body)
    radius = np.asarray(radius, dtype=np.float64)
    offset = np.zeros(count)
    peaks: list[np.ndarray] = []
    radius, balls = morph_widened(
        radius, clusters if clusters is not None else Clusters.empty(), morph, source, skeleton
    )
    if morph:
        found, at = morphs.morph_offset(skeleton, morph, source, output, target)
        offset = np.where(has_body, found, 0.0)
        peaks.append(at)
    per_joint = np.zeros(count)
    best: Displacement | None = None
    samples = 0
    bound_tracks = kinematics.bind_tracks(skeleton, source)
    out_tracks = kinematics.bind_tracks(skeleton, output)
    groups = _groups(skeleton, relevant, bound_tracks, out_tracks)

    def run(chain: list[int]) -> tuple[np.ndarray, Displacement]:
        members = set(chain)
        sub = _subset(skeleton, np.isin(np.arange(count), chain))
        src = _only(source, [t for (j, _), t in bound_tracks.items() if j in members])
        out = _only(output, [t for (j, _), t in out_tracks.items() if j in members])
        index = np.sort(chain)
        # The weights' share is a constant per body: the chain's pieces need the rest (no
        # refinement helps where that share alone is above the target).
        share = float(offset[index].max())
        chain_target = target - share if share < target else target
        part = _certify_tree(
            sub,
            src,
            out,
            radius[index],
            target=chain_target,
            levels=levels,
            clusters=balls.subset(index),
        )
        return index, part

    from quatanim.resample import job_mapper

    # The groups are independent (the compiled piece bounds release the GIL): on all cores
    # where they are big enough to pay for the threads, merged in group order (the result
    # does not depend on the threads).
    big = _cost(groups, bound_tracks, out_tracks) >= THREADED_WORK
    for index, part in job_mapper(None if big else 1, len(groups))(run, groups):
        per_joint[index] = np.maximum(per_joint[index], part.per_joint)
        samples += part.samples
        peaks.append(part.peaks)
        if best is None or part.measured > best.measured:
            best = dataclasses.replace(part, joint=int(index[part.joint]))
    per_joint += offset
    times = np.unique(np.concatenate(peaks))[-PEAKS:] if peaks else np.zeros(0)
    if best is None:
        return Displacement(float(per_joint.max(initial=0.0)), 0.0, 0, 0.0, per_joint, 0, times)
    return Displacement(
        float(per_joint.max()), best.measured, best.joint, best.time, per_joint, samples, times
    )


def _groups(
    skeleton: Skeleton,
    relevant: np.ndarray,
    source: dict[tuple[int, str], Track],
    output: dict[tuple[int, str], Track],
) -> list[list[int]]:
    """The joint sets certified separately: every root-to-leaf chain, or every root's whole
    tree, whichever costs less (joints × pieces, the pieces cut at the group's key times)."""

    def cost(groups: list[list[int]]) -> int:
        return _cost(groups, source, output)

    chains = _chains(skeleton, relevant)
    trees: dict[int, list[int]] = {}
    for chain in chains:
        trees.setdefault(chain[0], []).extend(chain)
    whole = [sorted(set(tree)) for tree in trees.values()]
    return chains if cost(chains) < cost(whole) else whole


def _cost(
    groups: list[list[int]],
    source: dict[tuple[int, str], Track],
    output: dict[tuple[int, str], Track],
) -> int:
    """What certifying `groups` costs: joints × pieces (cut at each group's key times)."""
    total = 0
    for group in groups:
        members = set(group)
        times = [t.times for (j, _), t in (*source.items(), *output.items()) if j in members]
        total += len(group) * (np.unique(np.concatenate(times)).size if times else 1)
    return total


def _chains(skeleton: Skeleton, relevant: np.ndarray) -> list[list[int]]:
    """Every path from a root to a leaf of the relevant joints (joint indices)."""
    children: list[list[int]] = [[] for _ in skeleton.joints]
    for j, joint in enumerate(skeleton.joints):
        if relevant[j] and joint.parent is not None:
            children[joint.parent].append(j)
    out = []
    for j, joint in enumerate(skeleton.joints):
        if relevant[j] and not children[j]:
            path = [j]
            parent = joint.parent
            while parent is not None:
                path.append(parent)
                parent = skeleton.joints[parent].parent
            out.append(path[::-1])
    return out


def _only(clip: Clip, tracks: list[Track]) -> Clip:
    return Clip(clip.name, tracks, clip.source_index)


def _certify_tree(
    skeleton: Skeleton,
    source: Clip,
    output: Clip,
    radius: np.ndarray,
    *,
    target: float,
    levels: int,
    clusters: Clusters | None = None,
) -> Displacement:
    """`certify` of one chain (every joint of `skeleton` has a body)."""
    full_count = len(skeleton.joints)
    relevant = np.ones(full_count, bool)
    evaluator = _Evaluator(skeleton, source, output, radius, clusters)
    times = key_times([source, output])
    if times.size < 2:
        times = np.array([times[0], times[0]])
    times = _split_turns(evaluator, times)
    a, b = times[:-1], times[1:]
    count = len(skeleton.joints)
    per_joint = np.zeros(count)
    measured, where_joint, where_time = 0.0, 0, float(times[0])
    samples = 0
    peak_times: list[np.ndarray] = []
    peak_values: list[np.ndarray] = []
    for level in range(levels + 1):
        if level == 0:
            bounds, starts = _first_level(evaluator, times)
        else:
            bounds, starts = _chunked(evaluator, a, b)
        samples += 2 * a.size
        top = np.max(starts, axis=0) if starts.size else np.zeros(0)
        keep = np.argsort(-top, kind="stable")[:PEAKS]
        peak_times.append(a[keep])
        peak_values.append(top[keep])
        worst = np.unravel_index(int(np.argmax(starts)), starts.shape) if starts.size else None
        if worst is not None and starts[worst] > measured:
            measured = float(starts[worst])
            where_joint, where_time = int(worst[0]), float(a[worst[1]])
        over = np.max(bounds, axis=0) > target
        done = ~over if level < levels else np.ones_like(over)
        if np.any(done):
            per_joint = np.maximum(per_joint, np.max(bounds[:, done], axis=1))
        if not np.any(~done):
            break
        if float(np.max(starts)) > target:
            # A measured value is already above the target: no refinement can certify it.
            per_joint = np.maximum(per_joint, np.max(bounds[:, ~done], axis=1))
            break
        a, b = a[~done], b[~done]
        mid = 0.5 * (a + b)
        a, b = np.concatenate([a, mid]), np.concatenate([mid, b])
    if evaluator.steps:
        # From the last key time on every track holds its last value: with STEP tracks that
        # differs from the left limit the last piece ended with.
        end = times[-1:]
        last = evaluator.displacement(
            _sample(skeleton, source, end), _sample(skeleton, output, end)
        )[:, 0]
        per_joint = np.maximum(per_joint, last)
        if float(last.max()) > measured:
            measured, where_joint = float(last.max()), int(np.argmax(last))
            where_time = float(end[0])
    bound = float(per_joint.max()) if per_joint.size else 0.0
    pt, pv = np.concatenate(peak_times), np.concatenate(peak_values)
    order = np.argsort(-pv, kind="stable")
    peaks = np.unique(pt[order][:PEAKS])
    full = np.zeros(full_count)
    full[relevant] = per_joint
    where_full = int(np.flatnonzero(relevant)[where_joint]) if relevant.any() else 0
    return Displacement(bound, measured, where_full, where_time, full, samples, peaks)


#: Pieces evaluated at once (memory: about 1 KB per joint and piece).
CHUNK = 4096


def _first_level(evaluator: _Evaluator, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the pieces between consecutive `times`, in chunks of `CHUNK` pieces, each
    time sampled once."""
    parts = []
    for i in range(0, times.size - 1, CHUNK):
        chunk = times[i : i + CHUNK + 1]
        parts.append(evaluator.piece_bounds(chunk[:-1], chunk[1:], evaluator.consecutive(chunk)))
    return np.concatenate([p[0] for p in parts], axis=1), np.concatenate(
        [p[1] for p in parts], axis=1
    )


def _chunked(evaluator: _Evaluator, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`_Evaluator.piece_bounds` over pieces in chunks of `CHUNK` (bounded memory)."""
    parts = [
        evaluator.piece_bounds(a[i : i + CHUNK], b[i : i + CHUNK]) for i in range(0, a.size, CHUNK)
    ]
    return np.concatenate([p[0] for p in parts], axis=1), np.concatenate(
        [p[1] for p in parts], axis=1
    )


def _relevant(skeleton: Skeleton, has_body: np.ndarray) -> np.ndarray:
    """Joints that move a point: those with a body, and every ancestor of one (the others,
    such as the nodes of skinned meshes, move nothing a viewer sees)."""
    keep = has_body.copy()
    for j in range(len(skeleton.joints) - 1, -1, -1):
        parent = skeleton.joints[j].parent
        if keep[j] and parent is not None:
            keep[parent] = True
    return keep


def _subset(skeleton: Skeleton, keep: np.ndarray) -> Skeleton:
    """The joints of `skeleton` where `keep` (ancestors of kept joints must be kept)."""
    import dataclasses as _dc

    index = np.cumsum(keep) - 1
    joints = []
    for j, joint in enumerate(skeleton.joints):
        if keep[j]:
            parent = None if joint.parent is None else int(index[joint.parent])
            joints.append(_dc.replace(joint, parent=parent))
    return Skeleton(joints)


def _largest_key_turn(clip: Clip) -> float:
    """The largest turn (rad) between consecutive keys of any rotation track of `clip` that
    slerps between its keys (a piece inside a key interval turns at most that much)."""
    largest = 0.0
    for track in clip.tracks:
        if track.path == "rotation" and track.key_count > 1:
            if track.interpolation != "LINEAR":
                return math.inf  # (STEP holds, CUBICSPLINE curves: not judged by keys)
            values = track.values
            largest = max(largest, float(quat.angle_between(values[:-1], values[1:]).max()))
    return largest


def _split_turns(evaluator: _Evaluator, times: np.ndarray) -> np.ndarray:
    """`times` with midpoints added in pieces where a local rotation of either clip turns
    more than `MAX_PIECE_TURN`, so end values determine each piece's arc. (None can where
    no key interval of either clip turns that much: `times` holds every key time.)"""
    if max(_largest_key_turn(evaluator.source), _largest_key_turn(evaluator.output)) <= (
        MAX_PIECE_TURN
    ):
        return times
    for _ in range(8):
        turns = []
        for i in range(0, times.size - 1, CHUNK):
            chunk = times[i : i + CHUNK + 1]
            src = kinematics.local_transforms(evaluator.skeleton, evaluator.source, chunk)[1]
            out = kinematics.local_transforms(evaluator.skeleton, evaluator.output, chunk)[1]
            turns.append(
                np.maximum(
                    quat.angle_between(src[:, :-1], src[:, 1:]),
                    quat.angle_between(out[:, :-1], out[:, 1:]),
                ).max(axis=0)
            )
        long = np.flatnonzero(np.concatenate(turns) > MAX_PIECE_TURN)
        if not long.size:
            break
        times = np.union1d(times, 0.5 * (times[long] + times[long + 1]))
    return times
