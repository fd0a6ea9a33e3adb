"""Resampling to a distance on the posed model (``--distance-tolerance``).

A per-joint angle says little about what a viewer sees: 0.1° at the hips moves a hand a
metre away by 1.7 mm, 0.1° at a fingertip moves nothing. Here every channel gets the
tolerance its place in the hierarchy allows, and the result is certified on the posed
model itself (`quatanim.posed.certify`: every skinned vertex, every vertex of a mesh on an
animated node, shell points around nodes without geometry, at every instant).

How the budget is spent:

1. *Costs.* A rotation error θ at joint k moves a point of body b (k or a descendant) by
   at most θ·r_kb, with r_kb the farthest that body's points get from k's origin over the
   animation (in the world); a translation error δ by ‖A_parent‖·δ; a relative scale error
   σ by σ·r_kb. Summed along the chain, this is a worst case per body.
2. *Choices.* Each channel is resampled at a ladder of tolerances (a factor of √2 apart),
   giving its key count at each. Starting from the tightest rung, the channel whose next
   rung with fewer keys saves the most keys per unit of (slack-weighted) cost moves up,
   as long as every body's summed worst case stays within a budget S.
3. *The certificate decides.* S is the largest value (bisection) for which the posed
   model's certified displacement stays within the distance D. The summed worst case is
   only the guide: the certificate (`quatanim.posed`) bounds the displacement of the posed
   model itself, so S may be above D where errors of a chain do not add up.

Channels with a tolerance of their own (``--tolerance``, ``--translation-tolerance``,
``--scale-tolerance``) never go above it: all tolerances hold.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quatanim import kinematics, morphs, posed
from quatanim.model import Clip, Skeleton, Track
from quatanim.morphs import MorphGain
from quatanim.options import ResampleOptions

#: Rungs of the tolerance ladder, each a factor of √2 above the previous: from `LOWEST_RUNG`
#: to 2^4 times the tolerance that alone would reach D.
RUNGS = 25
#: The tightest rung, as a fraction of the tolerance that alone would reach D.
LOWEST_RUNG = 2.0**-8
#: The rung whose tolerance sizes a curved source's proxy (full / 16: see `_ladder`).
PROXY_RUNG = 8
#: Bisection steps on the budget S (a factor of 1.1 after 6 from a bracket of 2^6).
SEARCH_STEPS = 7
#: With compression: stored attempts bracketing the budget, then bisection steps.
STORED_BRACKET = 4
STORED_STEPS = 3
#: The all-keys layout's bracket (its budget is typically several times the per-channel one).
ALL_KEYS_BRACKET = 6


#: A stored attempt of the budget search: (rungs, decoded clip, channel reports, what the
#: writer needs, the decoded-key margin, the posed certificate's `Displacement`).
_Stored = tuple[list[int], Clip, list[Any], Any, float, Any]


@dataclass
class ChannelChoice:
    """The tolerance one channel ended at."""

    track: int
    joint: int
    path: str
    tolerance: float  # rad for rotations, scene units, relative for scale
    keys: int


@dataclass
class JointReport:
    """One joint in a distance-tolerance resample (`--report`, `info`)."""

    joint: str
    node: int | None
    reach: float
    radius: float
    body: str
    angle_deg: float | None = None
    translation: float | None = None
    scale: float | None = None
    weights: float | None = None
    displacement: float = 0.0

    def as_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclass
class DistanceReport:
    """What a distance-tolerance resample did to one animation."""

    animation: str | None
    tolerance: float
    size: float
    shell: float
    budget: float
    bound: float
    measured: float
    joint: str
    time: float
    vertex: int | None
    bound_kind: str = "rigorous"
    joints: list[JointReport] = field(default_factory=list)
    certifications: int = 0
    #: With compression: what the writer stores (not in `as_dict`).
    stored: Any = field(default=None, repr=False, compare=False)

    def as_dict(self) -> dict[str, object]:
        out = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "stored"
        }
        out["joints"] = [j.as_dict() for j in self.joints]
        if not math.isfinite(self.budget):
            out["budget"] = None  # no budget certified: the tightest rungs (JSON has no inf)
        return out


def subtree_members(skeleton: Skeleton) -> list[list[int]]:
    """Each joint and all its descendants (joints come parents first)."""
    count = len(skeleton.joints)
    members: list[list[int]] = [[j] for j in range(count)]
    children = skeleton.children()
    for j in range(count - 1, -1, -1):
        for c in children[j]:
            members[j].extend(members[c])
    return members


def reach_table(
    skeleton: Skeleton, clip: Clip, radius: np.ndarray, max_samples: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    """(r (J, J): r[k, b] = the farthest any point of body b gets from joint k's origin over
    the clip's key times, for b in k's subtree (0 elsewhere); ‖A_parent(k)‖ (J,), the
    largest world scale of k's parent)."""
    times = posed.key_times([clip])
    if times.size > max_samples:
        times = times[np.linspace(0, times.size - 1, max_samples).astype(int)]
    pose = kinematics.world_transforms(skeleton, clip, times)
    scale = np.linalg.norm(pose.world_matrix, ord=2, axis=(2, 3))  # (J, m)
    world_radius = np.asarray(radius)[:, None] * scale
    count = len(skeleton.joints)
    table = np.zeros((count, count))
    parent_scale = np.ones(count)
    for k, subtree in enumerate(subtree_members(skeleton)):
        sub = np.asarray(subtree)
        dist = np.linalg.norm(pose.world_position[sub] - pose.world_position[k], axis=-1)
        table[k, sub] = np.max(dist + world_radius[sub], axis=1)
        parent = skeleton.joints[k].parent
        if parent is not None:
            parent_scale[k] = float(scale[parent].max())
    return table, parent_scale


def joint_reach(table: np.ndarray) -> np.ndarray:
    """Each joint's reach: the farthest any point it moves gets from its origin (J,)."""
    return table.max(axis=1)


@dataclass
class _Item:
    """One channel the allocation chooses a rung for."""

    track: int
    joint: int
    path: str
    cost: np.ndarray  # (J,) displacement per unit tolerance at each body
    weight: float  # displacement per unit tolerance anywhere in the subtree (the reach)
    tolerances: list[float]
    outputs: list[tuple[Track, object]]
    #: With compression: the channel's bytes at each rung (what the allocation minimizes).
    stored_bytes: list[int] | None = None
    #: The joint whose chains it is charged to in the allocation (its own, or for morph
    #: weights the closest common ancestor of the bodies they move).
    anchor: int = -1

    def __post_init__(self) -> None:
        if self.anchor < 0:
            self.anchor = self.joint

    def keys(self, rung: int) -> int:
        return self.outputs[rung][0].key_count

    def price(self, rung: int) -> int:
        """What the allocation minimizes: the channel's keys, or its bytes when stored."""
        return self.stored_bytes[rung] if self.stored_bytes is not None else self.keys(rung)


def _compensated_weights(
    skeleton: Skeleton, clip: Clip, table: np.ndarray, items: list[_Item]
) -> list[float]:
    """The items' weights where kept rotation keys undo their ancestors' rounding
    (`quatanim.compensate.compensated_weights`; other paths keep theirs). `table`: the
    bodies' `reach_table`."""
    from quatanim import compensate

    origins, _ = reach_table(skeleton, clip, np.zeros(len(skeleton.joints)))
    movers = {
        item.joint
        for item in items
        if item.path == "rotation" and compensate.can_compensate(clip.tracks[item.track])
    }
    weights = compensate.compensated_weights(skeleton, table, origins, movers)
    return [
        float(weights[item.joint]) if item.path == "rotation" else item.weight for item in items
    ]


def _ladder(path: str, distance: float, reach: float, parent_scale: float, cap: float | None):
    """Tolerances (kernel units) of a channel's rungs, tightest first; at most `cap`."""
    if path == "rotation":
        full = 2 * math.asin(min(distance / (2 * reach), 1.0)) if reach > 0 else math.pi
    elif path == "translation":
        full = distance / parent_scale
    elif path == "weights":  # `reach`: how far a unit error of every weight moves a point
        full = distance / reach
    else:  # scale, relative: σ moves points by σ times their (world) distance
        full = distance / reach if reach > 0 else 1.0
    rungs = [full * LOWEST_RUNG * 2.0 ** (i / 2) for i in range(RUNGS)]
    if path == "rotation":
        rungs = [min(r, math.radians(179.0)) for r in rungs]
    if path == "scale":
        rungs = [min(r, 1.0) for r in rungs]
    if cap is not None:
        rungs = [min(r, cap) for r in rungs]
    return sorted(set(rungs))


def resample_within_distance(
    clip: Clip,
    skeleton: Skeleton,
    radius: np.ndarray,
    body_kind: Sequence[str],
    distance: float,
    options: ResampleOptions,
    resample_many: Callable[[list[tuple[Track, ResampleOptions]]], Sequence[tuple[Track, Any]]],
    *,
    size: float = 0.0,
    shell: float = 0.0,
    measure: Callable[[Clip, Clip, np.ndarray], tuple[float, int, int | None, float]] | None = None,
    store: Callable[[dict[int, ResampleOptions]], tuple[Clip, list[Any], Any]] | None = None,
    stored_bytes: Callable[..., list[int]] | None = None,
    check: Callable[[Clip, Clip], float] | None = None,
    store_all: Callable[[dict[int, ResampleOptions]], tuple[Clip, list[Any], Any]] | None = None,
    morph: Sequence[MorphGain] = (),
    clusters: posed.Clusters | None = None,
) -> tuple[Clip, list[object], DistanceReport]:
    """Resample `clip` so that the posed `skeleton` stays within `distance` of the source.

    `resample_many(jobs)` resamples (track, options) pairs (the caller passes
    `quatanim.resample`'s, which runs them on all cores) and returns (track, report) pairs.
    `measure(source, output, times)`, when given, measures actual vertices at `times` and
    returns (displacement, joint, vertex, time) for the report. `store(per_track)`, when
    given, stores the clip compressed with those per-track options and returns (the decoded
    clip, its channel reports, what the writer needs): the certificate then covers what is
    decoded (`DistanceReport.stored` keeps the last); `stored_bytes(jobs)` gives the bytes
    of track i stored within each (i, options) job, and the allocation then minimizes
    bytes instead of keys; `check(source, stored)`, when given, is a second certified bound
    the stored output must meet (`quatanim.compare`'s, what `validate --reference` uses).
    `store_all(per_track)`, when given with `stored_bytes` (which then takes
    `keep_keys=True` for the all-keys prices), stores every source key, only quantized: the
    budget is searched for it too, with the rungs priced in what it stores, and the output
    that stores fewer bytes is kept (on dense sources at tight distances, keys placed per
    channel can cost more bytes than every key quantized, as gltfpack keeps them).
    `morph` (`posed.Bodies.morph_gains`): the morph targets that weights channels drive;
    those channels then get the tolerance the distance allows them too, and the
    certificate adds what their errors move. `clusters` (`posed.Bodies.clusters`): the
    bodies' points as balls, for a tighter certificate. Returns the output clip, its channel
    reports (in track order) and the `DistanceReport`.
    """
    bound = kinematics.bind_tracks(skeleton, clip)
    joint_of = {id(t): j for (j, _), t in bound.items()}

    # The bodies as far as the clip's morph weights can move their points.
    widened = np.asarray(radius) + morphs.morph_reach(list(morph), clip, skeleton)
    table, parent_scale = reach_table(skeleton, clip, widened)
    reach = joint_reach(table)
    members = subtree_members(skeleton)
    caps = {
        "rotation": math.radians(options.tolerance_deg) if options.tolerance_deg else None,
        "translation": options.translation_tolerance,
        "scale": options.scale_tolerance,
        "weights": options.weights_tolerance,
    }
    gains = {g.driver: g for g in morph}
    world_scale = morphs.world_scale_bound(skeleton, clip) if gains else None
    plain_options = options.without_distance()
    items: list[_Item] = []
    fixed: dict[int, ResampleOptions] = {}
    jobs: list[tuple[Track, ResampleOptions]] = []
    owners: list[tuple[int, int]] = []  # (item index or -1, rung or track)
    for i, track in enumerate(clip.tracks):
        j = joint_of.get(id(track))
        plain = plain_options
        cost = np.zeros(len(skeleton.joints))
        if j is not None and track.path == "weights" and j in gains:
            # A unit error of every weight moves body b's points by Σ_k gain[b, k] (its
            # frame) times b's world scale.
            assert world_scale is not None
            cost = gains[j].gain.sum(axis=1) * world_scale
        if (
            j is None
            or track.interpolation == "STEP"
            or (track.path == "weights" and not cost.max(initial=0.0) > 0.0)
        ):
            fixed[i] = plain
            jobs.append((track, plain))
            owners.append((-1, i))
            continue
        sub = np.asarray(members[j])
        anchor = j
        if track.path == "rotation":
            cost[sub] = table[j, sub]
        elif track.path == "translation":
            cost[sub] = parent_scale[j]
        elif track.path == "scale":  # a relative error σ moves a point by σ times its distance
            cost[sub] = table[j, sub]
        else:
            anchor = _common_ancestor(skeleton, np.flatnonzero(cost > 0))
        moved = float(cost.max()) if track.path == "weights" else reach[j]
        tolerances = _ladder(track.path, distance, moved, parent_scale[j], caps[track.path])
        item = _Item(i, j, track.path, cost, float(cost.max()), tolerances, [], anchor=anchor)
        for rung, tol in enumerate(tolerances):
            jobs.append((track, _at(plain, track.path, tol)))
            owners.append((len(items), rung))
        items.append(item)
    results = resample_many(jobs)
    fixed_out: dict[int, tuple[Track, object]] = {}
    for (owner, which), result in zip(owners, results, strict=True):
        if owner < 0:
            fixed_out[which] = result
        else:
            items[owner].outputs.append(result)
    if stored_bytes is not None:
        priced = [
            (n, (item.track, _at(plain_options, item.path, tol)))
            for n, item in enumerate(items)
            for tol in item.tolerances
        ]
        prices = stored_bytes([job for _, job in priced])
        for item in items:
            item.stored_bytes = []
        for (n, _), price in zip(priced, prices, strict=True):
            stored = items[n].stored_bytes
            assert stored is not None
            stored.append(price)
    certifications = 0

    def build(budget: float) -> tuple[Clip, list[object], list[int]] | None:
        if math.isinf(budget):
            rungs: list[int] | None = [0] * len(items)
        else:
            rungs = _allocate(items, budget, skeleton)
        if rungs is None:
            return None
        chosen: dict[int, tuple[Track, object]] = dict(fixed_out)
        for item, rung in zip(items, rungs, strict=True):
            chosen[item.track] = item.outputs[rung]
        tracks = [chosen[i][0] for i in range(len(clip.tracks))]
        rows = [chosen[i][1] for i in range(len(clip.tracks))]
        return Clip(clip.name, tracks, clip.source_index, list(clip.notes)), rows, rungs

    reference, margin = certified_source(clip, items, options.method, len(skeleton.joints))

    def certify(out: Clip) -> posed.Displacement:
        nonlocal certifications
        certifications += 1
        moves = np.asarray(body_kind) != "none"
        cert = posed.certify(
            skeleton,
            reference,
            as_stored(out),
            radius,
            target=distance - margin,
            moves=moves,
            morph=list(morph),
            clusters=clusters,
        )
        if margin:
            cert = dataclasses.replace(cert, bound=cert.bound + margin)
        return cert

    # Bracket the largest budget whose output certifies, then bisect (log scale).
    best: tuple[tuple[Clip, list[object], list[int]], posed.Displacement, float] | None = None
    lo: float | None = None
    hi: float | None = None

    # Budgets a bisection step apart often give the same rungs (they are discrete): each
    # allocation is certified once (the certificate depends on the rungs alone).
    certified: dict[tuple[int, ...], posed.Displacement] = {}

    def attempt(budget: float) -> bool:
        nonlocal best
        built = build(budget)
        if built is None:
            return False
        rungs_key = tuple(built[2])
        if rungs_key not in certified:
            certified[rungs_key] = certify(built[0])
        cert = certified[rungs_key]
        if cert.bound <= distance:
            best = (built, cert, budget)
            return True
        return False

    budget = distance
    for _ in range(12):
        if attempt(budget):
            lo = budget
            if hi is not None:
                break
            budget *= 2.0
        else:
            hi = budget
            if lo is not None:
                break
            budget /= 2.0
    if lo is not None and hi is not None:
        for _ in range(SEARCH_STEPS):
            mid = math.sqrt(lo * hi)
            if attempt(mid):
                lo = mid
            else:
                hi = mid
    if best is None:
        # Even the tightest rungs do not certify (non-unit source keys, a curved source's
        # proxy): keep the tightest placement and report its bound.
        built = build(math.inf)
        assert built is not None
        best = (built, certify(built[0]), math.inf)
    (out, rows, chosen_rungs), cert, budget = best
    rungs = chosen_rungs
    stored_as: Any = None
    kind = "proxy" if margin else "rigorous"
    if store is not None:
        # Stored compressed, every channel within the tolerance its rung gives it (the codec
        # certified per channel), the posed model certified again on what players decode.
        # Rounding spends a channel's tolerance differently from placement alone, so the
        # budget is searched again on the stored output (bracketed from the float32 one).
        moves = np.asarray(body_kind) != "none"

        stored_seen: dict[tuple[Any, ...], _Stored] = {}
        deviations: dict[bytes, float] = {}

        def stored_at(
            budget: float, store_fn: Callable[[dict[int, ResampleOptions]], Any]
        ) -> _Stored | None:
            built = build(budget)
            if built is None:
                return None
            key = (id(store_fn), *built[2])  # (stored and certified once per allocation)
            if key not in stored_seen:
                stored_seen[key] = store_certified(built[2], store_fn)
            return stored_seen[key]

        def store_certified(
            rungs: list[int], store_fn: Callable[[dict[int, ResampleOptions]], Any]
        ) -> _Stored:
            nonlocal certifications
            per_track = {
                item.track: _at(plain_options, item.path, item.tolerances[rung])
                for item, rung in zip(items, rungs, strict=True)
            }
            decoded, stored_rows, stored_as = store_fn(per_track)
            extra = _decoded_margin(decoded, clip, items, len(skeleton.joints), deviations)
            certifications += 1
            got = posed.certify(
                skeleton,
                reference,
                as_stored(decoded),
                radius,
                target=distance - margin - extra,
                moves=moves,
                morph=list(morph),
                clusters=clusters,
            )
            got = dataclasses.replace(got, bound=got.bound + margin + extra)
            return rungs, decoded, stored_rows, stored_as, extra, got

        checked: dict[int, _Stored] = {}

        def confirmed(
            stored: _Stored,
        ) -> _Stored:
            """`stored` with the bound `validate --reference` certifies for it (its own
            proxies for decoded keys off unit length) where that is stricter: the output
            must pass both, and the stricter is reported. Once per output (as costly as
            the certificate: asked only of the output a search settles on)."""
            if check is None or not stored[5].bound <= distance:
                return stored
            if id(stored) not in checked:
                got = stored[5]
                bound = max(got.bound, check(clip, as_stored(stored[1])))
                checked[id(stored)] = (*stored[:5], dataclasses.replace(got, bound=bound))
            return checked[id(stored)]

        def search(
            store_fn: Callable[[dict[int, ResampleOptions]], Any], start: float, bracket: int
        ) -> tuple[_Stored, float] | None:
            """The largest budget (bracketed from `start`, then bisected) whose stored
            output certifies, on the posed certificate and then as `validate --reference`
            does (`confirmed`; when that refuses it, the next largest that passes both):
            (that output, the budget)."""
            lo: float | None = None
            hi: float | None = None
            passed: list[tuple[float, _Stored]] = []
            trial = start
            for _ in range(bracket):
                stored_try = stored_at(trial, store_fn)
                if stored_try is not None and stored_try[5].bound <= distance:
                    lo = trial
                    passed.append((trial, stored_try))
                    if hi is not None:
                        break
                    trial *= 2.0
                else:
                    hi = trial
                    if lo is not None:
                        break
                    trial *= 0.5
            if lo is not None and hi is not None:
                for _ in range(STORED_STEPS):
                    mid = math.sqrt(lo * hi)
                    stored_try = stored_at(mid, store_fn)
                    if stored_try is not None and stored_try[5].bound <= distance:
                        lo = mid
                        passed.append((mid, stored_try))
                    else:
                        hi = mid
            for at, candidate in sorted(passed, key=lambda p: -p[0]):
                final = confirmed(candidate)
                if final[5].bound <= distance:
                    return final, at
            return None

        searched = search(store, budget, STORED_BRACKET) if math.isfinite(budget) else None
        if searched is None:
            tightest = stored_at(math.inf, store)  # the tightest rungs: their bound is reported
            assert tightest is not None
            searched = (confirmed(tightest), math.inf)
        found, stored_budget = searched
        if store_all is not None and stored_bytes is not None:
            # Every key kept, only quantized: rungs priced in what that layout stores; its
            # errors are rounding alone, so the budget it allows is larger (bracketed up).
            per_channel_prices = [item.stored_bytes for item in items]
            prices = stored_bytes(
                [
                    (item.track, _at(plain_options, item.path, tol))
                    for item in items
                    for tol in item.tolerances
                ],
                keep_keys=True,
            )
            at = 0
            for item in items:
                item.stored_bytes = prices[at : at + len(item.tolerances)]
                at += len(item.tolerances)
            per_channel_weights = [item.weight for item in items]
            if options.compensates:
                # Kept keys undo their ancestors' rounding (`quatanim.compensate`): a
                # rotation's error moves the bodies below a compensating joint by as much
                # as that joint's origin only.
                weights = _compensated_weights(skeleton, clip, table, items)
                for item, weight in zip(items, weights, strict=True):
                    item.weight = weight
            start = budget if math.isfinite(budget) else distance
            kept = search(store_all, start, ALL_KEYS_BRACKET)
            if kept is not None and kept[0][3].animation.bytes < found[3].animation.bytes:
                found, stored_budget = kept
            for item, stored, weight in zip(
                items, per_channel_prices, per_channel_weights, strict=True
            ):
                item.stored_bytes = stored
                item.weight = weight
        rungs, out, rows, stored_as, extra, cert = found
        budget = stored_budget  # the one the stored output's rungs come from
        if extra:
            kind = "proxy"
    vertex = None
    measured, where_joint, where_time = cert.measured, cert.joint, cert.time
    if measure is not None:
        measured, where_joint, vertex, where_time = measure(reference, as_stored(out), cert.peaks)
    per_joint: dict[int, dict[str, float]] = {}
    for item, rung in zip(items, rungs, strict=True):
        tol = item.tolerances[rung]
        per_joint.setdefault(item.joint, {})[item.path] = tol
    joints = []
    for j, joint in enumerate(skeleton.joints):
        chosen_tol = per_joint.get(j, {})
        joints.append(
            JointReport(
                joint=joint.name,
                node=joint.node,
                reach=float(reach[j]),
                radius=float(radius[j]),
                body=body_kind[j],
                angle_deg=(
                    math.degrees(chosen_tol["rotation"]) if "rotation" in chosen_tol else None
                ),
                translation=chosen_tol.get("translation"),
                scale=chosen_tol.get("scale"),
                weights=chosen_tol.get("weights"),
                displacement=float(cert.per_joint[j]),
            )
        )
    report = DistanceReport(
        bound_kind=kind,
        animation=clip.name,
        tolerance=distance,
        size=size,
        shell=shell,
        budget=budget,
        bound=cert.bound,
        measured=measured,
        joint=skeleton.joints[where_joint].name,
        time=where_time,
        vertex=vertex,
        joints=joints,
        certifications=certifications,
    )
    report.stored = stored_as
    return out, rows, report


def _at(options: ResampleOptions, path: str, tolerance: float) -> ResampleOptions:
    """`options` with this path's tolerance set (kernel units in, option units out)."""
    if path == "rotation":
        return dataclasses.replace(options, tolerance_deg=math.degrees(tolerance))
    if path == "translation":
        return dataclasses.replace(options, translation_tolerance=tolerance)
    if path == "weights":
        return dataclasses.replace(options, weights_tolerance=tolerance)
    return dataclasses.replace(options, scale_tolerance=tolerance)


def _common_ancestor(skeleton: Skeleton, joints: np.ndarray) -> int:
    """The deepest joint whose subtree holds all of `joints` (or, across several roots, the
    root of the first)."""

    def chain(j: int) -> list[int]:
        out = [j]
        while (p := skeleton.joints[out[-1]].parent) is not None:
            out.append(p)
        return out[::-1]  # root first

    paths = [chain(int(j)) for j in joints]
    common = paths[0]
    for path in paths[1:]:
        n = 0
        while n < min(len(common), len(path)) and common[n] == path[n]:
            n += 1
        common = common[:n] if n else common[:1]
    return common[-1]


#: Bins of the budget in the allocation's dynamic program.
BUDGET_BINS = 96


def _options(group: list[_Item]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, ...]]]:
    """The choices for one joint's channels: every combination of their useful rungs (a
    rung with a lower price than the one below it), as (price, cost per unit reach, rungs)."""
    per_item = []
    for item in group:
        useful = [0]
        for rung in range(1, len(item.tolerances)):
            if item.price(rung) < item.price(useful[-1]):
                useful.append(rung)
        per_item.append(useful)
    combos: list[tuple[int, ...]] = [()]
    for useful in per_item:
        combos = [c + (r,) for c in combos for r in useful]
    keys = np.array([sum(it.price(r) for it, r in zip(group, c, strict=True)) for c in combos])
    cost = np.array(
        [sum(it.tolerances[r] * it.weight for it, r in zip(group, c, strict=True)) for c in combos]
    )
    return keys, cost, combos


def _allocate(items: list[_Item], budget: float, skeleton: Skeleton) -> list[int] | None:
    """A rung per item minimizing the total price (keys, or bytes) such that, along every
    chain from a root, the channels' worst cases (tolerance × the joint's reach) add up to
    at most `budget`: a dynamic program over the hierarchy, the budget used by the ancestors
    as its state (rounded up to `BUDGET_BINS` bins, so the result is within the budget).
    None when even the tightest rungs exceed it."""
    count = len(skeleton.joints)
    by_joint: dict[int, list[int]] = {}
    for n, item in enumerate(items):
        by_joint.setdefault(item.anchor, []).append(n)
    step = budget / BUDGET_BINS
    bins = BUDGET_BINS + 1
    children = skeleton.children()
    # best[j][u]: lowest price in j's subtree when its ancestors used u bins; choice[j][u].
    best = np.zeros((count, bins))
    choice: list[np.ndarray | None] = [None] * count
    combos_of: list[list[tuple[int, ...]]] = [[] for _ in range(count)]
    for j in range(count - 1, -1, -1):
        below = np.zeros(bins)
        for c in children[j]:
            below = below + best[c]
        group = [items[n] for n in by_joint.get(j, [])]
        if not group:
            best[j] = below
            continue
        keys, cost, combos = _options(group)
        combos_of[j] = combos
        need = np.ceil(cost / step - 1e-9).astype(np.int64)  # bins each choice uses
        total = np.full((len(combos), bins), np.inf)
        for o in range(len(combos)):
            shift = int(need[o])
            if shift < bins:
                total[o, : bins - shift] = keys[o] + below[shift:]
        pick = np.argmin(total, axis=0)
        best[j] = total[pick, np.arange(bins)]
        choice[j] = pick
    roots = [j for j, joint in enumerate(skeleton.joints) if joint.parent is None]
    if any(not np.isfinite(best[r][0]) for r in roots):
        return None
    rungs = [0] * len(items)
    stack = [(r, 0) for r in roots]
    while stack:
        j, used = stack.pop()
        pick = choice[j]
        if pick is not None:
            chosen = combos_of[j][int(pick[used])]
            spent = 0.0
            for n, rung in zip(by_joint[j], chosen, strict=True):
                rungs[n] = rung
                spent += items[n].tolerances[rung] * items[n].weight
            used = used + int(np.ceil(spent / step - 1e-9))
        for c in children[j]:
            stack.append((c, used))
    return rungs


def certified_source(
    clip: Clip, items: list[_Item], method: str, bodies: int
) -> tuple[Clip, float]:
    """The source as the certificate sees it, and the margin that costs.

    Tracks that play as piecewise slerp / piecewise linear with unit keys are the source
    itself. Curved ones (CUBICSPLINE, or every track with ``method="squad"``) and rotations
    with keys off unit length are replaced by dense piecewise-linear proxies
    (`quatanim.resample.build_proxy`, within a small share of the channel's tightest
    tolerance); each proxy's deviation e, spread over the bodies it moves (e × cost), adds
    to the bound: the margin is the largest such sum over the bodies."""
    from quatanim.resample import build_proxy

    by_track = {item.track: item for item in items}
    tracks = []
    spread = np.zeros(bodies)
    for i, track in enumerate(clip.tracks):
        item = by_track.get(i)
        if item is None or track.interpolation == "STEP":
            tracks.append(track)
            continue
        # A proxy within 5% of a sixteenth of what alone would use D (`_ladder`): a margin
        # of a few per cent of D along a chain, at a fraction of the points of a finer one.
        rung = min(PROXY_RUNG, len(item.tolerances) - 1)
        proxy = build_proxy(track, method, item.tolerances[rung])
        if proxy.exact and proxy.error == 0.0:
            tracks.append(track)
            continue
        tracks.append(
            Track(track.target, track.path, proxy.times, proxy.values, "LINEAR", track.node)
        )
        spread += proxy.error * item.cost
    return Clip(clip.name, tracks, clip.source_index), float(spread.max()) if bodies else 0.0


def _decoded_margin(
    decoded: Clip,
    source: Clip,
    items: list[_Item],
    bodies: int,
    seen: dict[bytes, float] | None = None,
) -> float:
    """What decoded rotation keys off unit length add to the displacement: slerp between
    them strays from slerp between the normalized keys (the certificate's) by at most the
    channel's `quatanim.resample.non_unit_deviation`, spread over the bodies it moves.
    `seen` keeps each channel's deviation by its keys (the budget search stores most
    channels the same way many times)."""
    import hashlib

    from quatanim.resample import non_unit_deviation

    def deviation(track: Track) -> float:
        if seen is None:
            return non_unit_deviation(track.times, track.values)
        digest = hashlib.blake2b(track.times.tobytes(), digest_size=16)
        digest.update(np.ascontiguousarray(track.values).tobytes())
        key = digest.digest()
        if key not in seen:
            seen[key] = non_unit_deviation(track.times, track.values)
        return seen[key]

    spread = np.zeros(bodies)
    by_key = {(t.node if t.node is not None else t.target, t.path): t for t in decoded.tracks}
    for item in items:
        src = source.tracks[item.track]
        track = by_key.get((src.node if src.node is not None else src.target, src.path))
        if track is None:
            continue  # left out: players show the node's own value, certified as such
        if item.path == "rotation" and track.interpolation == "LINEAR" and track.key_count > 1:
            spread += deviation(track) * item.cost
    return float(spread.max()) if bodies else 0.0


def as_stored(clip: Clip) -> Clip:
    """The clip as glTF stores it: float32 times and values (what players interpolate)."""
    tracks = [
        t.with_keys(
            t.times.astype(np.float32).astype(np.float64),
            t.values.astype(np.float32).astype(np.float64),
        )
        for t in clip.tracks
    ]
    return Clip(clip.name, tracks, clip.source_index, list(clip.notes))
