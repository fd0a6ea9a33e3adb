"""Two files' animations on one posed model: how far apart a viewer sees them.

`quatanim validate OUT --reference SRC --distance-tolerance D`, `quatanim plot --compare
--displacement` and `quatanim info` (the model's size and each node's reach) share this:

- `read_model`: a file's node hierarchy (`Skeleton`) and the bodies its nodes move
  (`quatanim.posed.Bodies`: skinned vertices, meshes on nodes, shell points around nodes
  without geometry), for glTF, BVH and CSV inputs.
- `match_hierarchy` / `match_animations`: which node and which animation of a file is
  which of the reference's (glTF nodes by index, BVH joints and CSV targets by name;
  animations by name, else by index).
- `compare_clips`: the displacement of the posed model between a reference animation and
  another, certified (`quatanim.posed.certify`) and measured on actual vertices
  (`quatanim.posed.measure` at the certificate's peaks).
- `displacement_curve`: the measured displacement over a time grid (for plots).

**What is rigorous.** `posed.certify` bounds the displacement at every instant for tracks
that play as piecewise slerp / piecewise linear curves (LINEAR with unit keys, STEP).
Other tracks (CUBICSPLINE; LINEAR rotations whose keys are off unit length, which players
do not slerp at a constant rate) are replaced by dense piecewise-linear proxies
(`quatanim.resample.build_proxy`), the certificate runs on the proxies, and each proxy's
deviation from its track is added, per body, as ``error × (how far that error moves the
body's points)`` summed along the chain from the root (the reaches of
`quatanim.distance.reach_table`, measured at sampled times, with a 25% margin). That part
is estimated, not proved (the proxy's deviation is measured at piece midpoints, the reaches
at samples): results say how large it is (`Comparison.proxy`).

The geometry is the reference's: a file compared with a reference is posed with the
reference's meshes and skins (its own rest transforms do count: a node it does not animate
rests where its own file puts it).

No file is written here. Lengths in scene units, times in seconds.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quatanim import distance, kinematics, morphs, posed, quat
from quatanim.errors import InputError, QuatanimError
from quatanim.io.bvh_write import bvh_joint_name, identity_transform
from quatanim.model import Clip, Joint, Skeleton, Track
from quatanim.options import DEFAULT_SHELL_PERCENT, parse_length

#: Share of the distance tolerance the proxies' deviations may take along a chain.
PROXY_SHARE = 0.005
#: `quatanim.resample.PROXY_SHARE`: a proxy's deviation is about this share of the
#: tolerance it is built for.
_BUILD_SHARE = 0.05
#: Safety factor on the estimated proxy part (reaches are measured at sampled times).
PROXY_MARGIN = 1.25
#: Rotation keys off unit length by more than this play at a varying rate (proxied).
UNIT_DEVIATION = 1e-6
#: Samples of each clip used for reaches (`distance.reach_table`).
REACH_SAMPLES = 2000
#: Times evaluated at once by `displacement_curve` (memory: vertices x this x 24 bytes).
CURVE_CHUNK = 64


@dataclass
class Model:
    """A file's animations and the posed model they drive.

    `bodies` has its shell points set (`shell`); `size_from` says what the size is the
    diagonal of: ``"meshes"`` (every vertex in the rest pose) or ``"joints"`` (the joints'
    positions, for files without geometry)."""

    path: str
    clips: list[Clip]
    skeleton: Skeleton
    bodies: posed.Bodies
    size_from: str
    doc: Any = None

    @property
    def size(self) -> float:
        return float(self.bodies.size)

    @property
    def shell(self) -> float:
        return float(self.bodies.shell)


def model_bodies(doc: Any, clips: list[Clip]) -> tuple[Skeleton, posed.Bodies]:
    """The hierarchy and bodies (no shell distance set yet) of a file read by
    `quatanim.pipeline.read_clips`: a glTF's nodes with its meshes and skins, a BVH
    skeleton, or one root per CSV target (shell points only, for the last two)."""
    from quatanim.io.bvh_read import BvhDocument
    from quatanim.io.gltf_doc import GltfDocument

    if isinstance(doc, BvhDocument):
        return doc.skeleton, posed.shell_bodies(doc.skeleton, clips[0] if clips else None)
    if isinstance(doc, GltfDocument):
        from quatanim.io.gltf_bodies import read_bodies
        from quatanim.io.gltf_read import read_skeleton

        skeleton = read_skeleton(doc)
        return skeleton, read_bodies(doc, skeleton)
    names = list(dict.fromkeys(t.target for c in clips for t in c.tracks))
    skeleton = Skeleton([Joint(name, None, np.zeros(3)) for name in names])
    return skeleton, posed.shell_bodies(skeleton, clips[0] if clips else None)


def shell_distance(text: str | None, size: float) -> float:
    """``--shell-distance`` in scene units (default `DEFAULT_SHELL_PERCENT` % of `size`)."""
    if text is None:
        return DEFAULT_SHELL_PERCENT / 100.0 * size
    value, relative = parse_length(text, "--shell-distance")
    return value * size if relative else value


def check_shell(path: str, bodies: posed.Bodies) -> None:
    """Nodes without geometry are measured at their shell points: at distance 0 (a default
    share of a model without size) they would measure nothing of a rotation, and every
    displacement would pass; refused (`InputError`) with what to give instead."""
    if not bodies.shell > 0 and "shell" in bodies.kind:
        raise InputError(
            path,
            None,
            "--distance-tolerance measures nodes without geometry at shell points a share of "
            "the model's size away, and this model has no size (no mesh, joints all at one "
            "point); expected --shell-distance in scene units",
        )


def make_model(path: str, clips: list[Clip], doc: Any, *, shell: str | None = None) -> Model:
    """The `Model` of clips and document read from `path` (see `model_bodies`); rotation
    keys that are no rotation (zero, not finite) are refused, naming the channel, as every
    command refuses them (`pipeline.refuse_bad_rotations`): nothing could be posed."""
    from quatanim import pipeline

    pipeline.refuse_bad_rotations(path, clips)
    skeleton, bodies = model_bodies(doc, clips)
    size_from = "meshes" if bodies.rigid or bodies.skinned else "joints"
    bodies = bodies.with_shell(shell_distance(shell, bodies.size))
    return Model(path, clips, skeleton, bodies, size_from, doc)


def read_model(
    path: str, csv_options: Any = None, bvh_options: Any = None, *, shell: str | None = None
) -> Model:
    """Read `path` (any input type, as every command reads it) and its `Model`."""
    from quatanim import pipeline

    clips, doc = pipeline.read_clips(path, csv_options, bvh_options)
    return make_model(path, clips, doc, shell=shell)


def tolerance(text: str, model: Model) -> float:
    """``--distance-tolerance`` in scene units: a length, or a share of `model`'s size."""
    value, relative = parse_length(text, "--distance-tolerance")
    if not relative:
        return value
    if not model.size > 0:
        raise InputError(
            model.path,
            None,
            f"--distance-tolerance {text!r} is a share of the model's size, and this file's "
            "model has no size (no mesh, joints all at one point); expected a distance in "
            "scene units",
        )
    return value * model.size


# -- the model's figures (info) ---------------------------------------------------------
def reaches(model: Model, max_samples: int = REACH_SAMPLES) -> np.ndarray:
    """Each joint's reach (J,): the farthest any point it moves gets from its origin, over
    every animation (the rest pose when there is none), at up to `max_samples` key times
    per animation (`distance.reach_table`)."""
    clips = [c for c in model.clips if c.tracks] or [Clip(None, [])]
    out = np.zeros(len(model.skeleton.joints))
    for clip in clips:
        # The points as far as the clip's morph weights move them.
        morphed = morphs.morph_reach(model.bodies.morph_gains, clip, model.skeleton)
        table, _ = distance.reach_table(
            model.skeleton, clip, model.bodies.radius + morphed, max_samples=max_samples
        )
        out = np.maximum(out, distance.joint_reach(table))
    return out


# -- matching ---------------------------------------------------------------------------
def match_hierarchy(
    reference: Skeleton,
    other: Skeleton,
    animated: tuple[set[int], set[int]] = (set(), set()),
) -> tuple[list[int], list[str]]:
    """The index in `other` of every joint of `reference` (-1: none) and the differences
    found (empty when the hierarchies match).

    glTF against glTF: nodes are matched by index; the same number of nodes, each with the
    same name and the same parent. Otherwise (a BVH or CSV on either side) by name, as a
    file converted from the other one names them:
    - a name matches its BVH form too (`bvh_joint_name`: 'Bip01 L Thigh', 'Bip01_L_Thigh');
    - a BVH End Site (named after its joint, '<joint>_end') matches the one leaf child of
      the matched parent at the same offset (a glTF leaf node written as an End Site);
    - nodes of either file left unmatched are allowed when they are leaves, or not animated
      (`animated`: the joints the reference's and the other file's clips animate) with an
      identity transform (a glTF's mesh nodes and wrapper roots, the stick figure of a glTF
      written from a BVH, several roots' common parent); every other one is a difference;
    - a joint's parent is its nearest matched ancestor, past such identity nodes.
    Unmatched nodes keep their rest transforms when the reference is posed with the other
    file's motion, so whatever they would change shows in the displacement measured."""
    ref, oth = reference.joints, other.joints
    by_node = all(j.node is not None for j in ref) and all(j.node is not None for j in oth)
    if by_node:
        return _match_by_node(ref, oth)
    problems: list[str] = []
    index: dict[str, int] = {}
    for i, j in enumerate(oth):
        index.setdefault(j.name, i)
    for i, j in enumerate(oth):
        index.setdefault(bvh_joint_name(j.name), i)
    mapping: list[int] = []
    taken: set[int] = set()
    for joint in ref:
        i = index.get(joint.name, index.get(bvh_joint_name(joint.name), -1))
        if i in taken:
            i = -1
        mapping.append(i)
        if i >= 0:
            taken.add(i)
    _pair_end_sites(ref, oth, mapping, taken)
    ref_kids, oth_kids = reference.children(), other.children()
    passive = (
        {k for k, j in enumerate(ref) if identity_transform(j)} - animated[0],
        {i for i, j in enumerate(oth) if identity_transform(j)} - animated[1],
    )
    for k, joint in enumerate(ref):
        if mapping[k] < 0 and (ref_kids[k] or k in animated[0]) and k not in passive[0]:
            problems.append(f"node {joint.name!r} of the reference is not here")
    for i, joint in enumerate(oth):
        if i not in taken and (oth_kids[i] or i in animated[1]) and i not in passive[1]:
            problems.append(f"node {joint.name!r} is not in the reference")
    if problems:
        return mapping, problems
    skip_ref = passive[0] - {k for k, i in enumerate(mapping) if i >= 0}
    skip_oth = passive[1] - taken
    for k, joint in enumerate(ref):
        i = mapping[k]
        if i < 0:
            continue
        p_mine = _matched_ancestor(oth, oth[i].parent, skip_oth)
        p_ref = _matched_ancestor(ref, joint.parent, skip_ref)
        problems += _parent_problem(ref, oth, mapping, k, p_mine, p_ref)
    return mapping, problems


def _parent_problem(
    ref: list[Joint],
    oth: list[Joint],
    mapping: list[int],
    k: int,
    p_mine: int | None,
    p_ref: int | None,
) -> list[str]:
    """[the difference] when reference joint k's parent `p_ref` (None: a root) is not the
    match of its counterpart's parent `p_mine`, else []."""
    if p_mine == (None if p_ref is None else mapping[p_ref]):
        return []
    mine = None if p_mine is None else oth[p_mine].name
    theirs = None if p_ref is None else ref[p_ref].name
    return [
        f"node {ref[k].name!r} is a child of {_label(mine)} here and of {_label(theirs)} in "
        "the reference"
    ]


def _match_by_node(ref: list[Joint], oth: list[Joint]) -> tuple[list[int], list[str]]:
    if len(ref) != len(oth):
        return [], [f"{len(oth)} nodes here and {len(ref)} in the reference"]
    index = {j.node: i for i, j in enumerate(oth)}
    mapping = [index.get(j.node, -1) for j in ref]
    problems = [
        f"node {joint.node} is named {oth[i].name!r} here and {joint.name!r} in the reference"
        for joint, i in zip(ref, mapping, strict=True)
        if oth[i].name != joint.name
    ]
    if problems:
        return mapping, problems
    for k, joint in enumerate(ref):
        problems += _parent_problem(ref, oth, mapping, k, oth[mapping[k]].parent, joint.parent)
    return mapping, problems


def _pair_end_sites(
    ref: list[Joint], oth: list[Joint], mapping: list[int], taken: set[int]
) -> None:
    """Pair unmatched leaves where one side is a BVH End Site: the only unmatched leaf
    child of the matched parent at the same offset (within what 9 digits keep)."""
    for k, joint in enumerate(ref):
        if mapping[k] >= 0 or joint.parent is None or mapping[joint.parent] < 0:
            continue
        parent = mapping[joint.parent]
        found = [
            i
            for i, j in enumerate(oth)
            if j.parent == parent
            and i not in taken
            and (j.end_site or joint.end_site)
            and not any(c.parent == i for c in oth)
            and np.allclose(j.translation, joint.translation, rtol=1e-7, atol=1e-9)
        ]
        if len(found) == 1:
            mapping[k] = found[0]
            taken.add(found[0])


def _matched_ancestor(joints: list[Joint], parent: int | None, skip: set[int]) -> int | None:
    """`parent`, or past the nodes `skip` (unmatched, identity, not animated) the nearest
    ancestor that is not one of them."""
    while parent is not None and parent in skip:
        parent = joints[parent].parent
    return parent


def _label(name: str | None) -> str:
    return "no node (a root)" if name is None else repr(name)


def clip_label(clip: Clip, index: int) -> str:
    """How messages name an animation: ``'Walk'``, or ``#2`` when it has no name."""
    return repr(clip.name) if clip.name is not None else f"#{index}"


def match_animations(
    reference: list[Clip], other: list[Clip]
) -> tuple[list[tuple[int, int]], list[str]]:
    """Pairs (reference index, other index) of the same animation, by name, else by
    index (an animation without a name, or whose name neither file shares); and the
    animations of either file left without a counterpart, as messages."""
    ref_names = {c.name for c in reference if c.name is not None}
    pairs: list[tuple[int, int]] = []
    used: set[int] = set()
    for r, clip in enumerate(reference):
        if clip.name is None:
            continue
        o = next((i for i, c in enumerate(other) if c.name == clip.name and i not in used), None)
        if o is not None:
            pairs.append((r, o))
            used.add(o)
    paired = {r for r, _ in pairs}
    for r in range(min(len(reference), len(other))):
        # By index: an animation the names did not pair, with one whose name is not the
        # reference's for another animation.
        if r in paired or r in used or (other[r].name is not None and other[r].name in ref_names):
            continue
        pairs.append((r, r))
        used.add(r)
    pairs.sort()
    paired = {r for r, _ in pairs}
    problems = [
        f"animation {clip_label(c, r)} of the reference is not here"
        for r, c in enumerate(reference)
        if r not in paired
    ]
    problems += [
        f"animation {clip_label(c, o)} is not in the reference"
        for o, c in enumerate(other)
        if o not in used
    ]
    return pairs, problems


def with_rest_of(
    clip: Clip, reference: Skeleton, other: Skeleton, mapping: list[int], *, rests: bool = True
) -> Clip:
    """`clip` (animating `other`) for posing `reference`: its tracks, each bound to the
    reference joint `mapping` pairs with its node (tracks of other nodes left out), plus a
    one-key track for every node property it does not animate whose rest value in `other`
    differs from the reference's (so the posed model rests where its own file puts it;
    not when `rests` is False: a CSV on either side says nothing of rests)."""
    bound = kinematics.bind_tracks(other, clip)
    joint_of = {i: k for k, i in enumerate(mapping)}
    tracks = [
        dataclasses.replace(track, target=reference.joints[k].name, node=reference.joints[k].node)
        for (i, _), track in bound.items()
        if (k := joint_of.get(i)) is not None
    ]
    extra: list[Track] = []
    start = float(min((t.times[0] for t in clip.tracks), default=0.0))
    for k, joint in enumerate(reference.joints if rests else []):
        if mapping[k] < 0:
            continue
        mine = other.joints[mapping[k]]
        # A BVH End Site gives a position only: the reference's rotation and scale stay.
        for path in ("translation",) if mine.end_site else ("translation", "rotation", "scale"):
            if (mapping[k], path) in bound:
                continue
            a = np.asarray(getattr(mine, path), dtype=np.float64)
            b = np.asarray(getattr(joint, path), dtype=np.float64)
            # q and -q are the same rotation.
            same = np.array_equal(a, b) or (path == "rotation" and np.array_equal(a, -b))
            if not same:
                extra.append(
                    Track(joint.name, path, np.array([start]), a[None, :].copy(), node=joint.node)
                )
    return Clip(clip.name, tracks + extra, clip.source_index, list(clip.notes))


# -- proxies of tracks the certificate cannot take as they are -----------------------------
def needs_proxy(track: Track) -> bool:
    """Whether a track plays other than as piecewise slerp / linear between its keys."""
    if track.path not in ("rotation", "translation", "scale") or track.key_count < 2:
        return False
    if track.interpolation == "CUBICSPLINE":
        return True
    if track.interpolation == "LINEAR" and track.path == "rotation":
        return float(np.max(np.abs(quat.norm(track.key_values) - 1.0))) > UNIT_DEVIATION
    return False


def _same(a: Track | None, b: Track | None) -> bool:
    return (
        a is not None
        and b is not None
        and a.interpolation == b.interpolation
        and np.array_equal(a.times, b.times)
        and np.array_equal(a.values, b.values)
    )


@dataclass
class _Chains:
    """What the proxies' margins are made of, per joint j (all (J,) unless said), from
    both clips sampled at up to `REACH_SAMPLES` of their key times: the reaches
    ``table[j, b]`` (J, J) of `distance.reach_table` (the larger of the two clips'), the
    largest norm, smallest singular value and condition number of j's parent's world
    linear map, the largest ‖ΔA_parent‖ between the clips, and the condition number of j's
    own world linear map."""

    table: np.ndarray
    parent_norm: np.ndarray
    parent_min: np.ndarray
    parent_cond: np.ndarray
    parent_delta: np.ndarray
    own_cond: np.ndarray


def _chains(skeleton: Skeleton, radius: np.ndarray, source: Clip, output: Clip) -> _Chains:
    table = np.maximum(
        distance.reach_table(skeleton, source, radius, max_samples=REACH_SAMPLES)[0],
        distance.reach_table(skeleton, output, radius, max_samples=REACH_SAMPLES)[0],
    )
    times = posed.key_times([source, output])
    if times.size > REACH_SAMPLES:
        times = times[np.linspace(0, times.size - 1, REACH_SAMPLES).astype(int)]
    a = kinematics.world_transforms(skeleton, source, times).world_matrix
    b = kinematics.world_transforms(skeleton, output, times).world_matrix
    top, bottom = posed.singular_range(np.concatenate([a, b], axis=1))  # (J, 2m) each
    norm = top.max(axis=1)
    smallest = bottom.min(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cond = np.where(bottom > 0, top / bottom, np.inf).max(axis=1)
    delta = posed.sigma_max(b - a).max(axis=1)
    count = len(skeleton.joints)
    parent_norm, parent_min = np.ones(count), np.ones(count)
    parent_cond, parent_delta = np.ones(count), np.zeros(count)
    for j, joint in enumerate(skeleton.joints):
        if joint.parent is not None:
            p = joint.parent
            parent_norm[j], parent_min[j] = norm[p], smallest[p]
            parent_cond[j], parent_delta[j] = cond[p], delta[p]
    return _Chains(table, parent_norm, parent_min, parent_cond, parent_delta, cond)


@dataclass
class Proxied:
    """Both clips with dense piecewise-linear proxies in place of the tracks that need
    them (`needs_proxy`), and what the proxies may hide, per joint body (J,): `margin` is
    known before certifying; `relative` is a share of each body's certified bound (a
    track identical in both clips gets one proxy for both, whose deviation then enters
    only through the scale and shear of the chain: see `proxied`)."""

    source: Clip
    output: Clip
    margin: np.ndarray
    relative: np.ndarray
    channels: int = 0


def proxied(
    skeleton: Skeleton, bodies: posed.Bodies, source: Clip, output: Clip, target: float
) -> Proxied:
    """`source` and `output` with proxies built so that their deviations together move no
    body by more than about `PROXY_SHARE` of `target` (see the module docstring).

    A proxy of deviation e (rad for rotations, else units) of a track of joint j moves a
    point of body b by at most e·cond(A_parent)·r[j, b] (rotation), ‖A_parent‖·e
    (translation) or e/s_min·cond(A_parent)·r[j, b] (scale, s_min its smallest
    component), r the reach, summed along the chain. When both clips hold the same track,
    the same proxy replaces it in both, and what it changes in the *difference* of the two
    is only ‖ΔA_parent‖·e·r[j, b]/σ_min(A_parent) (‖ΔA_parent‖·e for translations) plus,
    where j's chain is not conformal (a non-uniform scale), (cond − 1) times the chord of
    e (or e/s_min for scales) times the body's own displacement."""
    from quatanim.resample import build_proxy

    count = len(skeleton.joints)
    margin, relative = np.zeros(count), np.zeros(count)
    src = kinematics.bind_tracks(skeleton, source)
    out = kinematics.bind_tracks(skeleton, output)
    keys = sorted(
        {k for k, t in src.items() if needs_proxy(t)}
        | {k for k, t in out.items() if needs_proxy(t)}
    )
    if not keys:
        return Proxied(source, output, margin, relative)
    # The points as each clip's morph weights can place them.
    widened = bodies.radius + np.maximum(
        morphs.morph_reach(bodies.morph_gains, source, skeleton),
        morphs.morph_reach(bodies.morph_gains, output, skeleton),
    )
    chains = _chains(skeleton, widened, source, output)
    members = distance.subtree_members(skeleton)
    own = np.zeros(count, int)
    for j, _ in keys:
        own[j] += 1
    depth = np.zeros(count, int)
    for k, joint in enumerate(skeleton.joints):
        depth[k] = own[k] + (depth[joint.parent] if joint.parent is not None else 0)
    share = PROXY_SHARE * target / max(int(depth.max()), 1)
    replace: dict[int, Track] = {}
    for j, path in keys:
        sub = np.asarray(members[j])
        reach = chains.table[j, sub]
        s_track, o_track = src.get((j, path)), out.get((j, path))
        shared = _same(s_track, o_track)
        if path == "rotation":
            per_unit = chains.parent_cond[j] * reach
        elif path == "translation":
            per_unit = np.full(sub.size, chains.parent_norm[j])
        else:
            values = [t.key_values for t in (s_track, o_track) if t is not None]
            smallest = max(float(min(np.min(np.abs(v)) for v in values)), 1e-12)
            per_unit = chains.parent_cond[j] * reach / smallest
        worst = float(per_unit.max()) if per_unit.size else 0.0
        tol = share / (_BUILD_SHARE * worst) if worst > 0 else 1.0
        if path == "rotation":
            tol = min(tol, 1.0)
        for track in (s_track, o_track):
            if track is None or not needs_proxy(track) or id(track) in replace:
                continue
            proxy = _proxy(build_proxy, track, tol)
            new = track.with_keys(
                np.asarray(proxy.times, dtype=np.float64),
                np.asarray(proxy.values, dtype=np.float64),
                interpolation="LINEAR",
            )
            error = float(proxy.error)
            if shared:
                assert o_track is not None
                replace[id(track)] = replace[id(o_track)] = new
                # Only the difference of the chains above sees the shared deviation.
                if path == "translation":
                    margin[sub] += _estimate(PROXY_MARGIN, chains.parent_delta[j], error)
                else:
                    scale = 1.0 if path == "rotation" else 1.0 / smallest
                    amount = 2 * math.sin(min(error, math.pi) / 2) if path == "rotation" else error
                    margin[sub] += _estimate(
                        PROXY_MARGIN,
                        chains.parent_delta[j],
                        amount,
                        scale,
                        reach,
                        1.0 / max(chains.parent_min[j], 1e-300),
                    )
                    relative[sub] += _estimate(
                        PROXY_MARGIN, chains.own_cond[j] - 1.0, amount, scale
                    )
                break
            replace[id(track)] = new
            margin[sub] += _estimate(PROXY_MARGIN, error, per_unit)
    channels = len({id(t) for t in replace.values()})

    def swap(clip: Clip) -> Clip:
        tracks = [replace.get(id(t), t) for t in clip.tracks]
        return Clip(clip.name, tracks, clip.source_index, list(clip.notes))

    return Proxied(swap(source), swap(output), margin, relative, channels)


def _estimate(*factors: Any) -> np.ndarray:
    """The product of the non-negative factors of a proxy's estimated part, 0 wherever a
    factor is 0: the part then vanishes (parent chains identical in both clips, a proxy
    that is exact, a conformal chain, a body that does not move) even where another factor
    is unbounded (a chain scaled to zero has an infinite condition number; a proxy may have
    an infinite deviation). 0 · ∞ would be NaN, which compares false with every tolerance,
    so a NaN bound passed for certified (a constant CUBICSPLINE scale of 0, say)."""
    arrays = np.broadcast_arrays(*(np.asarray(f, dtype=np.float64) for f in factors))
    vanishes = np.zeros(arrays[0].shape, dtype=bool)
    for a in arrays:
        vanishes |= a == 0
    out = np.ones(arrays[0].shape)
    # Finite factors whose product is beyond float64 give an unbounded estimate: inf.
    with np.errstate(over="ignore"):
        for a in arrays:
            np.multiply(out, a, out=out, where=~vanishes)
    out[vanishes] = 0.0
    return out


def _proxy(build: Any, track: Track, tol: float) -> Any:
    """`build_proxy` at `tol`, coarser (16 times, up to 3 times) when its points would
    exceed the limits."""
    for attempt in range(4):
        try:
            return build(track, "slerp", tol * 16.0**attempt)
        except QuatanimError:
            if attempt == 3:
                raise
    raise AssertionError("unreachable")


# -- comparing two animations ---------------------------------------------------------------
@dataclass
class Comparison:
    """The displacement of the posed model between a reference animation and another.

    `bound` is certified at every instant (with `proxy` of it estimated: the proxies'
    part, 0 when no track needed one); `measured` is the largest displacement of an actual
    point found (skinned and mesh vertices, shell points) at the certificate's peak times,
    at `vertex` (None: a shell point) of `joint`'s body, at `time`. `ball` is the
    certificate's own largest sample (the bound on each body's ball, ≥ `measured`)."""

    animation: str | None
    index: int
    tolerance: float
    bound: float
    measured: float
    joint: str
    vertex: int | None
    time: float
    ball: float
    proxy: float = 0.0
    proxies: int = 0
    per_joint: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def bound_kind(self) -> str:
        return "proxy" if self.proxies else "rigorous"

    def as_dict(self) -> dict[str, Any]:
        """For JSON reports (stable key order)."""
        return {
            "animation": self.animation,
            "tolerance": self.tolerance,
            "bound": self.bound,
            "bound_kind": self.bound_kind,
            "proxy": self.proxy,
            "measured": self.measured,
            "joint": self.joint,
            "vertex": self.vertex,
            "time": self.time,
        }


def certify_target(target: float, prox: Proxied, moves: np.ndarray) -> float:
    """The target the posed certificate refines to, so that its bound plus what the proxies
    may hide (``bound · (1 + relative) + margin``, per body) stays within `target`: refining
    only to `target` itself would leave a file whose displacement is well within it failing
    by the proxies' share. (Never below half of `target`: a body whose margins need more
    fails however far the others are refined.)"""
    if not np.any(moves):
        return target
    margin, relative = prox.margin[moves], prox.relative[moves]
    # An unbounded part leaves nothing of `target` for the certificate (the floor below).
    bounded = np.isfinite(margin) & np.isfinite(relative)
    inner = np.full(margin.shape, -np.inf)
    np.divide(target - margin, 1.0 + relative, out=inner, where=bounded)
    return float(max(np.min(inner), 0.5 * target))


def compare_clips(
    skeleton: Skeleton,
    bodies: posed.Bodies,
    reference: Clip,
    other: Clip,
    target: float,
    *,
    index: int = 0,
) -> Comparison:
    """Certify and measure the displacement between `reference` and `other` posing
    `skeleton` (see the module docstring); the certificate refines until its bound is
    within `target` or a sample is above it."""
    moves = bodies.moves
    prox = proxied(skeleton, bodies, reference, other, target)
    cert = posed.certify(
        skeleton,
        prox.source,
        prox.output,
        bodies.radius,
        target=certify_target(target, prox, moves),
        moves=moves,
        morph=bodies.morph_gains,
        clusters=bodies.clusters,
    )
    margin = np.where(moves, prox.margin + _estimate(prox.relative, cert.per_joint), 0.0)
    total = np.where(moves, cert.per_joint + margin, 0.0)
    bound = float(total.max()) if total.size else 0.0
    peaks = cert.peaks if cert.peaks.size else posed.key_times([reference, other])[:1]
    measured, joint, vertex, time = posed.measure(skeleton, bodies, reference, other, peaks)
    if measured == 0.0:
        joint, time = cert.joint, cert.time
    return Comparison(
        animation=reference.name,
        index=index,
        tolerance=target,
        bound=bound,
        measured=measured,
        joint=skeleton.joints[joint].name if skeleton.joints else "",
        vertex=vertex,
        time=time,
        ball=cert.measured,
        proxy=float(np.max(margin)) if margin.size else 0.0,
        proxies=prox.channels,
        per_joint=total,
    )


@dataclass
class Pairing:
    """Another file's animations matched with a reference model's, ready to compare:
    `pairs` of (reference clip index, the other clip posing the reference's skeleton)."""

    pairs: list[tuple[int, Clip]] = field(default_factory=list)
    hierarchy: list[str] = field(default_factory=list)
    animations: list[str] = field(default_factory=list)


def pair(
    reference: Model,
    skeleton: Skeleton,
    clips: list[Clip],
    animation: str | None = None,
    *,
    rests: bool = True,
) -> Pairing:
    """Match another file (its `skeleton` and `clips`) with `reference`: hierarchy
    differences (then nothing is paired) and animations without a counterpart. With
    `animation`, only the reference's animation of that name is compared: with the other
    file's of the same name, else with its only one (a BVH holds one animation). `rests`:
    whether the other file gives its nodes' rest transforms (a CSV gives none; nor does a
    CSV reference): else each node rests where the reference puts it."""
    animated = (
        _animated(reference.skeleton, reference.clips),
        _animated(skeleton, clips),
    )
    mapping, problems = match_hierarchy(reference.skeleton, skeleton, animated)
    if problems:
        return Pairing(hierarchy=problems)
    if animation is None:
        pairs, missing = match_animations(reference.clips, clips)
    else:
        pairs, missing = _match_one_animation(reference.clips, clips, animation)
    rests = rests and reference.doc is not None
    posed_clips = [
        (r, with_rest_of(clips[o], reference.skeleton, skeleton, mapping, rests=rests))
        for r, o in pairs
    ]
    return Pairing(posed_clips, [], missing)


def _animated(skeleton: Skeleton, clips: list[Clip]) -> set[int]:
    return {i for clip in clips for i, _ in kinematics.bind_tracks(skeleton, clip)}


def _match_one_animation(
    reference: list[Clip], other: list[Clip], name: str
) -> tuple[list[tuple[int, int]], list[str]]:
    r = next((i for i, c in enumerate(reference) if c.name == name), None)
    if r is None:
        return [], [f"the reference has no animation {name!r}"]
    o = next((i for i, c in enumerate(other) if c.name == name), None)
    if o is None and len(other) == 1:
        o = 0
    if o is None:
        return [], [f"animation {name!r} of the reference is not here"]
    return [(r, o)], []


def model_skeleton(doc: Any, clips: list[Clip]) -> Skeleton:
    """The node hierarchy only (no bodies) of a file read by `pipeline.read_clips`."""
    from quatanim.io.bvh_read import BvhDocument
    from quatanim.io.gltf_doc import GltfDocument

    if isinstance(doc, BvhDocument):
        return doc.skeleton
    if isinstance(doc, GltfDocument):
        from quatanim.io.gltf_read import read_skeleton

        return read_skeleton(doc)
    names = list(dict.fromkeys(t.target for c in clips for t in c.tracks))
    return Skeleton([Joint(name, None, np.zeros(3)) for name in names])


# -- over time (plots) ------------------------------------------------------------------------
def displacement_curve(
    skeleton: Skeleton,
    bodies: posed.Bodies,
    reference: Clip,
    other: Clip,
    times: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """At each of `times`: (the largest displacement of an actual point: skinned and mesh
    vertices by linear blend skinning, shell points, as `posed.measure` evaluates them; the
    largest per-body bound that the certificate samples, ``|ΔP_j| + σ_max(ΔA_j)·radius_j``
    or by the body's balls (`posed.Clusters.displacement`), plus the morph weights' share
    (`morphs.morph_share`), ≥ the former), both (m,)."""
    times = np.asarray(times, dtype=np.float64)
    m = times.size
    measured = np.zeros(m)
    ball = np.zeros(m)
    moves = bodies.moves
    shells = np.flatnonzero(np.asarray(bodies.kind) == "shell")
    shell_points = posed.shell_points(bodies.shell)
    ref_tracks = kinematics.bind_tracks(skeleton, reference)
    other_tracks = kinematics.bind_tracks(skeleton, other)
    # The balls as the certificate widens them for the reference's morph weights.
    radius, balls = posed.morph_widened(
        bodies.radius, bodies.clusters, bodies.morph_gains, reference, skeleton
    )
    for start in range(0, m, CURVE_CHUNK):
        t = times[start : start + CURVE_CHUNK]
        a = kinematics.world_transforms(skeleton, reference, t)
        b = kinematics.world_transforms(skeleton, other, t)
        dm = b.world_matrix - a.world_matrix
        d = balls.displacement(
            b.world_position - a.world_position, dm, posed.sigma_max(dm), radius
        )  # (J, k)
        d = d + morphs.morph_share(skeleton, bodies.morph_gains, reference, other, t)
        d = np.where(moves[:, None], d, 0.0)
        ball[start : start + t.size] = d.max(axis=0) if d.size else 0.0
        worst = np.zeros(t.size)
        for skin in bodies.skinned:
            moved = posed.skin_displacements(
                skin,
                a.world_position,
                a.world_matrix,
                b.world_position,
                b.world_matrix,
                posed.morphed_points(skin.positions, skin.morph, ref_tracks, t),
                posed.morphed_points(skin.positions, skin.morph, other_tracks, t),
            )
            worst = np.maximum(worst, moved.max(axis=1))
        for j, verts in bodies.rigid.items():
            moved = posed.rigid_displacements(
                verts, bodies.rigid_morph.get(j), j, (a, b), (ref_tracks, other_tracks), t
            )
            worst = np.maximum(worst, moved.max(axis=1))
        if shells.size:
            pa = a.world_position[shells][:, :, None] + np.einsum(
                "jkil,pl->jkpi", a.world_matrix[shells], shell_points
            )
            pb = b.world_position[shells][:, :, None] + np.einsum(
                "jkil,pl->jkpi", b.world_matrix[shells], shell_points
            )
            worst = np.maximum(worst, np.linalg.norm(pa - pb, axis=-1).max(axis=(0, 2)))
        measured[start : start + t.size] = worst
    return measured, ball


def point_count(bodies: posed.Bodies) -> int:
    """How many points `displacement_curve` measures: skinned and mesh vertices, and the
    seven shell points (origin and ±shell on each axis) of each shell body."""
    return (
        sum(skin.positions.shape[0] for skin in bodies.skinned)
        + sum(v.shape[0] for v in bodies.rigid.values())
        + 7 * int(np.count_nonzero(np.asarray(bodies.kind) == "shell"))
    )


__all__ = [
    "Comparison",
    "Model",
    "Pairing",
    "compare_clips",
    "displacement_curve",
    "make_model",
    "match_animations",
    "match_hierarchy",
    "pair",
    "proxied",
    "read_model",
    "reaches",
    "tolerance",
    "with_rest_of",
]
