"""Morph targets on the posed model: where weights put vertices, and what an error in the
weights adds to the displacement that `quatanim.posed` certifies.

A primitive with morph targets places vertex v at ``b_v + Σ_k w_k(t) δ_kv`` before skinning
(or before its node's transform), with ``w(t)`` the weights of the node that carries the
mesh (its animated track, else ``node.weights``, else ``mesh.weights``, else zeros). Between
a source and an output, with M(t) the output's skinning matrix of v (or its node's world
linear map):

    |x_out − x_src| ≤ |M_out u_src − M_src u_src| + ‖M_out‖ · |Σ_k Δw_k(t) δ_kv|

The first term is the skeleton's, on the point u_src (the joint's balls must hold it:
`morph_reach` widens them by what the source's weights reach); the
second is bounded per body j by ``S_j · f_j · max_t max_v |Σ_k Δw_k(t) δ_kv|`` over j's
vertices (f_j = ‖IBM_j‖ for skinned vertices, 1 on a rigid mesh) with S_j a bound on j's
world scale over the output (`world_scale_bound`). Between the two tracks' key times
(LINEAR and STEP) Δw is linear in t, so that vector's length is convex there and peaks at
a piece end: exact, not sampled. Where evaluating every vertex would take too long
(`VERTEX_WORK`), j's vertices are grouped by the target that moves each most and the
bound ``S_j · max_t max_g Σ_k |Δw_k(t)| g_gk`` is used instead, g_gk the largest
f_j·|δ_kv| of group g (targets that move different vertices do not add up). CUBICSPLINE
weights are replaced by dense linear proxies whose deviation is added.

No I/O here. Times in seconds, lengths in scene units, weights unitless.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from quatanim import kinematics
from quatanim.model import Clip, Skeleton, Track

#: A CUBICSPLINE weights track is certified through a linear proxy within this share of the
#: tolerance it is measured against (its deviation is added to the bound).
PROXY_SHARE = 0.01
#: Relative margin on the weights' share (float64 rounding; as `posed`'s).
RELATIVE_MARGIN = 1e-6
#: Cubic Hermite tangent basis h10, h11 are at most 4/27 in absolute value on [0, 1].
HERMITE_TANGENT = 4.0 / 27.0


@dataclass
class MorphTargets:
    """The POSITION morph targets of one primitive (or of one node's rigid mesh).

    Attributes
    ----------
    driver : int
        Skeleton joint index of the node whose weights drive them (the node with the mesh).
    deltas : ndarray, shape (K, n, 3)
        Each target's displacement of each vertex, in the mesh's frame (zeros for a target
        without POSITION).
    default : ndarray, shape (K,)
        The weights when no animation drives them (node, then mesh, else zeros).
    """

    driver: int
    deltas: np.ndarray
    default: np.ndarray

    def positions(self, base: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """Morphed positions (m, n, 3) of base positions `base` (n, 3) at weights (m, K)."""
        return base[None] + np.einsum("mk,kni->mni", weights, self.deltas)


@dataclass
class MorphGain:
    """What one node's weights move, per body: ``gain[j, k]`` bounds how far one unit of
    target k's weight moves any point of body j, in j's own frame (J, K). `deltas` (K, n, 3)
    are every vertex the node's weights move, and `members` says which of them each body
    holds: (joint, vertex indices, factor), the factor ‖IBM_j‖ for skinned vertices (1 on
    a rigid mesh), so the weights' share can also be evaluated vertex by vertex."""

    driver: int
    gain: np.ndarray
    default: np.ndarray
    deltas: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 3)))
    members: list[tuple[int, np.ndarray, float]] = field(default_factory=list)
    #: Per body, its vertices grouped by the target that moves each most: (joint, gains
    #: (G, K)), each row the largest factor·|δ_kv| of a group (a bound between the two).
    groups: list[tuple[int, np.ndarray]] = field(default_factory=list)


def weights_at(
    skeleton_tracks: dict[tuple[int, str], Track],
    driver: int,
    default: np.ndarray,
    times: np.ndarray,
) -> np.ndarray:
    """The weights (m, K) that drive `driver`'s mesh at `times`: its track (glTF sampler
    semantics, clamped) or its default weights."""
    track = skeleton_tracks.get((driver, "weights"))
    if track is None:
        return np.broadcast_to(default, (times.size, default.size)).copy()
    values = kinematics.sample(track, np.asarray(times, dtype=np.float64))
    return _fit(np.asarray(values, dtype=np.float64).reshape(times.size, -1), default.size)


def _fit(values: np.ndarray, count: int) -> np.ndarray:
    """Weights with exactly `count` columns (a track with more or fewer is cut or padded:
    players read as many as the mesh has targets)."""
    if values.shape[1] == count:
        return values
    out = np.zeros((values.shape[0], count))
    k = min(count, values.shape[1])
    out[:, :k] = values[:, :k]
    return out


def world_scale_bound(skeleton: Skeleton, clip: Clip) -> np.ndarray:
    """A bound (J,) on each joint's world scale ‖A_j(t)‖ at every instant that `clip`
    plays: the product, down the chain, of each joint's largest absolute scale component
    (its track's keys for LINEAR and STEP, plus the tangents' share of a cubic segment for
    CUBICSPLINE; its rest scale without a track). Rotations do not change the norm."""
    tracks = kinematics.bind_tracks(skeleton, clip)
    out = np.ones(len(skeleton.joints))
    for j, joint in enumerate(skeleton.joints):
        track = tracks.get((j, "scale"))
        local = (
            float(largest_components(track).max())
            if track is not None
            else float(np.abs(joint.scale).max())
        )
        out[j] = local * (out[joint.parent] if joint.parent is not None else 1.0)
    return out


def largest_components(track: Track) -> np.ndarray:
    """A bound (width,) on each component's absolute value at every instant the track
    plays: the largest at its keys (LINEAR, STEP), plus for CUBICSPLINE the tangents' share
    of a segment (h00 p0 + h01 p1 is a convex combination; |h10|, |h11| ≤ 4/27)."""
    values = np.asarray(track.values, dtype=np.float64)
    if track.interpolation != "CUBICSPLINE":
        return np.abs(values).max(axis=0)
    points = np.abs(values[:, 1]).max(axis=0)  # (in-tangent, value, out-tangent) per key
    if track.key_count < 2:
        return points
    h = np.diff(track.times)[:, None]
    tangents = (np.abs(values[:-1, 2]) + np.abs(values[1:, 0])) * h * HERMITE_TANGENT
    return points + tangents.max(axis=0)


def morph_reach(gains: list[MorphGain], source: Clip, skeleton: Skeleton) -> np.ndarray:
    """How far (J,) the weights `source` plays can move each body's points from where the
    mesh stores them, in the body's frame: the largest f_j · Σ_k W_k |δ_kv| over its
    vertices, W_k the largest |w_k| the animation reaches (its track, or the default
    weights): the certificate widens each body's balls by it. A clip that leaves the
    weights at zero widens nothing."""
    reach = np.zeros(len(skeleton.joints))
    tracks = kinematics.bind_tracks(skeleton, source)
    for g in gains:
        track = tracks.get((g.driver, "weights"))
        largest = largest_components(track) if track is not None else np.abs(g.default)
        largest = _fit(largest[None], g.default.size)[0]
        if not np.any(largest):
            continue
        if g.members and g.deltas.size:
            moved = largest[: g.deltas.shape[0]] @ np.linalg.norm(g.deltas, axis=2)  # (n,)
            for joint, vertices, factor in g.members:
                if vertices.size:
                    reach[joint] = max(reach[joint], float(moved[vertices].max()) * factor)
        else:
            reach = np.maximum(reach, g.gain @ largest)
    return reach


def weights_difference(
    source: Track | None, output: Track | None, default: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """(times (m,), w_out − w_src (m, K), margin) at every end of the pieces between the two
    tracks' key times (right values at every time, left limits too where a STEP track can
    jump): the signed difference there of the two curves, each CUBICSPLINE one replaced by
    a linear proxy within `tolerance`, and the proxies' deviation per weight (`margin`,
    what the curves may add to each component). On each piece every component is linear,
    so its absolute value, and any positive combination of them, peaks at an end."""
    from quatanim.resample import build_proxy

    count = default.size
    margin = 0.0
    linear: list[Track | None] = []
    for track in (source, output):
        if track is not None and track.interpolation == "CUBICSPLINE" and track.key_count > 1:
            proxy = build_proxy(track, "slerp", tolerance)
            margin += proxy.error
            track = Track(track.target, "weights", proxy.times, proxy.values, "LINEAR", track.node)
        linear.append(track)
    parts = [t.times for t in linear if t is not None]
    times = np.unique(np.concatenate(parts)) if parts else np.zeros(1)
    if any(t is not None and t.interpolation == "STEP" for t in linear):
        times = np.unique(np.concatenate([times, np.nextafter(times, -np.inf)]))

    def at(track: Track | None) -> np.ndarray:
        if track is None:
            return np.broadcast_to(default, (times.size, count))
        values = kinematics.sample(track, times)
        return _fit(np.asarray(values, float).reshape(times.size, -1), count)

    return times, at(output) - at(source), margin


#: Times kept per driver where its weights' share of the displacement is largest.
PEAK_TIMES = 16


def morph_offset(
    skeleton: Skeleton, gains: list[MorphGain], source: Clip, output: Clip, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """(a bound (J,) on what the weights' errors add to each body's displacement at any
    instant, the times where that share is largest): the bound is (see the module
    docstring) ``S_j · max_t Σ_k |Δw_k(t)| gain[j, k]``, with S_j the output's
    `world_scale_bound`. `tolerance` (scene units) sizes the proxies of CUBICSPLINE
    weights."""
    count = len(skeleton.joints)
    total = np.zeros(count)
    peaks: list[np.ndarray] = []
    if not gains:
        return total, np.zeros(0)
    src_tracks = kinematics.bind_tracks(skeleton, source)
    out_tracks = kinematics.bind_tracks(skeleton, output)
    scale = world_scale_bound(skeleton, output)
    for g in gains:
        src = src_tracks.get((g.driver, "weights"))
        out = out_tracks.get((g.driver, "weights"))
        if src is None and out is None:
            continue
        largest = float((g.gain.sum(axis=1) * scale).max())
        if largest <= 0.0:
            continue
        per_weight = max(PROXY_SHARE * tolerance / largest, 1e-9)
        times, difference, margin = weights_difference(src, out, g.default, per_weight)
        error = np.abs(difference) + margin
        moved = (error @ g.gain.T) * scale  # (m, J)
        exact = _vertex_by_vertex(g, difference, margin, scale)
        if exact is not None:
            held = np.zeros(count, bool)  # (bodies without vertices here keep 0 anyway)
            held[[joint for joint, _, _ in g.members]] = True
            moved = np.where(held, np.minimum(moved, exact), moved)  # the tighter bound
        else:
            # Vertices grouped by their main target: targets that move different vertices
            # (a blend shape of the eyes, one of the mouth) no longer add up.
            for joint, rows in g.groups:
                grouped = (error @ rows.T).max(axis=1) * scale[joint]
                moved[:, joint] = np.minimum(moved[:, joint], grouped)
        # Both are exact where one weight moves a vertex (up to rounding, which the same
        # relative margin as the posed bounds covers).
        total += moved.max(axis=0) * (1.0 + RELATIVE_MARGIN)
        peaks.append(times[np.argsort(-moved.max(axis=1), kind="stable")[:PEAK_TIMES]])
    return total, np.unique(np.concatenate(peaks)) if peaks else np.zeros(0)


#: Most multiply-adds spent evaluating one driver's weights' share vertex by vertex (times
#: × targets × vertices × 3); beyond it the per-target bound alone is used.
VERTEX_WORK = 30_000_000


def _vertex_by_vertex(
    g: MorphGain, difference: np.ndarray, margin: float, scale: np.ndarray
) -> np.ndarray | None:
    """The weights' share per time and body (m, J) evaluated vertex by vertex: body j gets
    S_j · factor · (max over its vertices of |Σ_k Δw_k δ_kv| + margin · Σ_k |δ_kv|), exact
    at the piece ends (the vector is linear in t on each piece, its length convex); None
    when that would take more than `VERTEX_WORK`."""
    m, count = difference.shape[0], scale.size
    k, n = g.deltas.shape[0], g.deltas.shape[1]
    if not g.members or m * k * n * 3 > VERTEX_WORK:
        return None
    lengths = np.zeros((m, n))
    step = max(1, 2_000_000 // max(3 * n, 1))
    for i in range(0, m, step):
        offsets = np.einsum("mk,kni->mni", difference[i : i + step, :k], g.deltas)
        lengths[i : i + step] = np.sqrt(np.einsum("mni,mni->mn", offsets, offsets))
    if margin:
        lengths += margin * np.linalg.norm(g.deltas, axis=2).sum(axis=0)
    out = np.full((m, count), 0.0)
    for joint, vertices, factor in g.members:
        if vertices.size:
            out[:, joint] = np.maximum(out[:, joint], lengths[:, vertices].max(axis=1) * factor)
    return out * scale


def morph_share(
    skeleton: Skeleton, gains: list[MorphGain], source: Clip, output: Clip, times: np.ndarray
) -> np.ndarray:
    """``S_j · Σ_k |Δw_k(t)| gain[j, k]`` at `times` (J, m): the weights' share of each
    body's bound at those instants (what `morph_offset` bounds over all of them)."""
    out = np.zeros((len(skeleton.joints), np.asarray(times).size))
    if not gains:
        return out
    src_tracks = kinematics.bind_tracks(skeleton, source)
    out_tracks = kinematics.bind_tracks(skeleton, output)
    scale = world_scale_bound(skeleton, output)
    for g in gains:
        if (g.driver, "weights") not in src_tracks and (g.driver, "weights") not in out_tracks:
            continue
        a = weights_at(src_tracks, g.driver, g.default, times)
        b = weights_at(out_tracks, g.driver, g.default, times)
        out += scale[:, None] * (g.gain @ np.abs(b - a).T)
    return out


def gains_of(
    count: int,
    rigid: dict[int, tuple[np.ndarray, MorphTargets]],
    skinned: list[tuple[MorphTargets, np.ndarray, np.ndarray, np.ndarray]],
) -> list[MorphGain]:
    """The `MorphGain` of every driver: `rigid` maps a joint to (its mesh's vertices, their
    morph targets); `skinned` holds (morph targets, joints (n, k), weights (n, k), inverse
    bind matrices (J, 4, 4)) per skinned primitive. One driver's primitives share its
    target count (`quatanim.io.gltf_bodies` pads them)."""
    parts: dict[int, list[tuple[MorphTargets, list[tuple[int, np.ndarray, float]]]]] = {}
    for j, (_, m) in rigid.items():
        parts.setdefault(m.driver, []).append((m, [(j, np.arange(m.deltas.shape[1]), 1.0)]))
    for m, joints, weights, ibm in skinned:
        members = []
        for j in np.unique(joints[weights > 0]):
            weighed = np.flatnonzero(np.any((joints == j) & (weights > 0), axis=1))
            members.append((int(j), weighed, float(np.linalg.norm(ibm[j, :3, :3], ord=2))))
        parts.setdefault(m.driver, []).append((m, members))
    out = []
    for driver in sorted(parts):
        targets = max(m.deltas.shape[0] for m, _ in parts[driver])
        deltas, members, at = [], [], 0
        for m, held in parts[driver]:
            padded = np.zeros((targets, m.deltas.shape[1], 3))
            padded[: m.deltas.shape[0]] = m.deltas
            deltas.append(padded)
            members.extend((j, at + v, f) for j, v, f in held)
            at += m.deltas.shape[1]
        every = np.concatenate(deltas, axis=1)
        size = np.linalg.norm(every, axis=2)  # (K, n)
        gain = np.zeros((count, targets))
        groups = []
        main = np.argmax(size, axis=0) if targets else np.zeros(size.shape[1], np.intp)
        for j, vertices, factor in members:
            if not vertices.size:
                continue
            gain[j] = np.maximum(gain[j], size[:, vertices].max(axis=1) * factor)
            rows = np.zeros((targets, targets))
            np.maximum.at(rows, main[vertices], size[:, vertices].T * factor)
            groups.append((j, rows[np.any(rows > 0, axis=1)]))
        default = np.zeros(targets)
        first = parts[driver][0][0].default
        default[: first.size] = first[:targets]
        out.append(MorphGain(driver, gain, default, every, members, groups))
    return out
