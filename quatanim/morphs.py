"""Morph targets on the posed model: where weights put vertices, and what an error in the
weights adds to the displacement that `quatanim.posed` certifies.

A primitive with morph targets places vertex v at ``b_v + Σ_k w_k(t) δ_kv`` before skinning
(or before its node's transform), with ``w(t)`` the weights of the node that carries the
mesh (its animated track, else ``node.weights``, else ``mesh.weights``, else zeros). Between
a source and an output, with M(t) the output's skinning matrix of v (or its node's world
linear map):

    |x_out − x_src| ≤ |M_out u_src − M_src u_src| + ‖M_out‖ · Σ_k |Δw_k(t)| |δ_kv|

The first term is the skeleton's, on the point u_src (the joint's ball must hold it: the
bodies' radius adds Σ_k |δ_kv| for weights within [−1, 1], `radius_extra` the rest); the
second is bounded per body j by ``S_j · max_t Σ_k |Δw_k(t)| g_jk``, with g_jk the largest
|δ_kv| of j's points in j's frame (times ‖IBM_j‖ for skinned vertices) and S_j a bound on
j's world scale over the output (`world_scale_bound`). Σ_k |Δw_k| g_k is convex on each
piece between the two tracks' key times (LINEAR and STEP: each |Δw_k| is the absolute value
of a linear function there), so its largest value is at a piece end: exact, not sampled.
CUBICSPLINE weights are replaced by dense linear proxies whose deviation is added.

No I/O here. Times in seconds, lengths in scene units, weights unitless.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quatanim import kinematics
from quatanim.model import Clip, Skeleton, Track

#: A CUBICSPLINE weights track is certified through a linear proxy within this share of the
#: tolerance it is measured against (its deviation is added to the bound).
PROXY_SHARE = 0.01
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

    def offsets(self, weights: np.ndarray) -> np.ndarray:
        """Σ_k w_k δ_k (m, n, 3) at weights (m, K): the morph displacement alone."""
        return np.einsum("mk,kni->mni", weights, self.deltas)


@dataclass
class MorphGain:
    """What one node's weights move, per body: ``gain[j, k]`` bounds how far one unit of
    target k's weight moves any point of body j, in j's own frame (J, K)."""

    driver: int
    gain: np.ndarray
    default: np.ndarray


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
        local = _largest_scale(track) if track is not None else float(np.abs(joint.scale).max())
        out[j] = local * (out[joint.parent] if joint.parent is not None else 1.0)
    return out


def _largest_scale(track: Track) -> float:
    values = np.asarray(track.values, dtype=np.float64)
    if track.interpolation != "CUBICSPLINE":
        return float(np.abs(values).max())
    # values (n, 3, 3): in-tangent, value, out-tangent. On a segment of length h the curve
    # is h00 p0 + h01 p1 (a convex combination) + h h10 m0 + h h11 m1.
    points = np.abs(values[:, 1]).max()
    if track.key_count < 2:
        return float(points)
    h = np.diff(track.times)[:, None]
    tangents = (np.abs(values[:-1, 2]) + np.abs(values[1:, 0])) * h * HERMITE_TANGENT
    return float(points + tangents.max())


def radius_extra(gains: list[MorphGain], source: Clip, skeleton: Skeleton) -> np.ndarray:
    """What each body's radius (J,) must add where the source's weights go beyond [−1, 1]
    (the bodies' radius holds every target at up to unit weight)."""
    extra = np.zeros(len(skeleton.joints))
    tracks = kinematics.bind_tracks(skeleton, source)
    for g in gains:
        track = tracks.get((g.driver, "weights"))
        values = track.key_values if track is not None else g.default[None]
        largest = np.abs(
            _fit(np.asarray(values, float).reshape(values.shape[0], -1), g.default.size)
        ).max(axis=0)
        if track is not None and track.interpolation == "CUBICSPLINE" and track.key_count > 1:
            cubic = np.asarray(track.values, float)
            h = np.diff(track.times)[:, None]
            over = ((np.abs(cubic[:-1, 2]) + np.abs(cubic[1:, 0])) * h).max(axis=0)
            largest = largest + HERMITE_TANGENT * _fit(over[None], g.default.size)[0]
        extra += g.gain @ np.maximum(largest - 1.0, 0.0)
    return extra


def weights_error(
    source: Track | None, output: Track | None, default: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """(times (m,), |w_out − w_src| (m, K)) at every end of the pieces between the two
    tracks' key times (right values at every time, left limits too where a STEP track can
    jump), plus each CUBICSPLINE track's proxy deviation (a linear proxy within
    `tolerance`): on each piece every component is linear, so its absolute value (and any
    positive combination of them) peaks at an end."""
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

    return times, np.abs(at(output) - at(source)) + margin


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
        times, error = weights_error(src, out, g.default, per_weight)  # (m,), (m, K)
        moved = (error @ g.gain.T) * scale  # (m, J)
        total += moved.max(axis=0)
        peaks.append(times[np.argsort(-moved.max(axis=1), kind="stable")[:PEAK_TIMES]])
    return total, np.unique(np.concatenate(peaks)) if peaks else np.zeros(0)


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
    bind matrices (J, 4, 4)) per skinned primitive."""
    by_driver: dict[int, MorphGain] = {}

    def gain_for(m: MorphTargets) -> np.ndarray:
        found = by_driver.get(m.driver)
        if found is None or found.gain.shape[1] < m.default.size:
            gain = np.zeros((count, m.default.size))
            if found is not None:
                gain[:, : found.gain.shape[1]] = found.gain
            found = MorphGain(m.driver, gain, m.default)
            by_driver[m.driver] = found
        return found.gain

    for j, (_, m) in rigid.items():
        gain = gain_for(m)
        size = np.linalg.norm(m.deltas, axis=2)  # (K, n)
        if size.shape[1]:
            gain[j, : size.shape[0]] = np.maximum(gain[j, : size.shape[0]], size.max(axis=1))
    for m, joints, weights, ibm in skinned:
        gain = gain_for(m)
        size = np.linalg.norm(m.deltas, axis=2)  # (K, n)
        for col in range(joints.shape[1]):
            used = weights[:, col] > 0
            for j in np.unique(joints[used, col]):
                norm = float(np.linalg.norm(ibm[j, :3, :3], ord=2))
                mine = used & (joints[:, col] == j)
                gain[j, : size.shape[0]] = np.maximum(
                    gain[j, : size.shape[0]], size[:, mine].max(axis=1) * norm
                )
    return [by_driver[d] for d in sorted(by_driver)]
