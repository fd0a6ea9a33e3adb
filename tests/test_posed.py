"""The posed-model certificate (quatanim.posed) and --distance-tolerance (quatanim.distance),
checked against an independent evaluator written here: scipy's Rotation and Slerp for the
tracks, 4x4 matrices composed along the hierarchy, linear blend skinning by hand."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quatanim import kinematics, posed
from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips, read_skeleton
from quatanim.model import Clip, Joint, Skeleton, Track

from .conftest import ASSETS


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# -- an independent evaluator ---------------------------------------------------------------
def _sample(track: Track, t: np.ndarray) -> np.ndarray:
    """glTF sampler semantics, written with scipy and numpy only (LINEAR, STEP)."""
    times, values = track.times, track.values
    t = np.clip(t, times[0], times[-1])
    if track.interpolation == "STEP" or len(times) == 1:
        return values[np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)]
    if track.path == "rotation":
        keys = values / np.linalg.norm(values, axis=1)[:, None]
        # glTF slerps each segment along the shorter arc.
        out = np.empty((t.size, 4))
        seg = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
        for k in np.unique(seg):
            a, b = keys[k], keys[k + 1]
            if np.dot(a, b) < 0:
                b = -b
            mask = seg == k
            s = Slerp(times[k : k + 2], Rotation.from_quat([a, b]))
            out[mask] = s(t[mask]).as_quat()
        return out
    return np.stack([np.interp(t, times, values[:, c]) for c in range(values.shape[1])], axis=1)


def _world(skeleton: Skeleton, clip: Clip, t: np.ndarray) -> np.ndarray:
    """World 4x4 of every joint at times t: (J, m, 4, 4)."""
    by = {}
    for track in clip.tracks:
        by[(track.node if track.node is not None else track.target, track.path)] = track
    m = t.size
    out = np.empty((len(skeleton.joints), m, 4, 4))
    for j, joint in enumerate(skeleton.joints):
        key = joint.node if joint.node is not None else joint.name
        parts = {}
        for path, rest in (
            ("translation", joint.translation),
            ("rotation", joint.rotation),
            ("scale", joint.scale),
        ):
            track = by.get((key, path))
            parts[path] = _sample(track, t) if track is not None else np.tile(rest, (m, 1))
        local = np.zeros((m, 4, 4))
        local[:, :3, :3] = (
            Rotation.from_quat(parts["rotation"]).as_matrix() * parts["scale"][:, None, :]
        )
        local[:, :3, 3] = parts["translation"]
        local[:, 3, 3] = 1.0
        out[j] = local if joint.parent is None else out[joint.parent] @ local
    return out


def _ball_displacement(
    skeleton: Skeleton, source: Clip, output: Clip, radius: np.ndarray, t: np.ndarray, n: int = 64
) -> float:
    """The largest displacement of points on each joint's ball (random directions and the
    six axis points), evaluated independently at times t."""
    a, b = _world(skeleton, source, t), _world(skeleton, output, t)
    rng = np.random.default_rng(0)
    dirs = rng.normal(size=(n, 3))
    dirs = np.concatenate([dirs / np.linalg.norm(dirs, axis=1)[:, None], np.eye(3), -np.eye(3)])
    worst = 0.0
    for j in range(len(skeleton.joints)):
        u = np.concatenate([np.zeros((1, 3)), dirs * radius[j]])
        homo = np.concatenate([u, np.ones((u.shape[0], 1))], axis=1)
        pa = np.einsum("mij,pj->mpi", a[j], homo)[..., :3]
        pb = np.einsum("mij,pj->mpi", b[j], homo)[..., :3]
        worst = max(worst, float(np.linalg.norm(pa - pb, axis=-1).max()))
    return worst


def _dense(clips: list[Clip], per: int = 40) -> np.ndarray:
    keys = np.unique(np.concatenate([t.times for c in clips for t in c.tracks]))
    u = np.arange(per) / per
    return np.append((keys[:-1, None] + np.diff(keys)[:, None] * u).ravel(), keys[-1])


# -- the certificate on random hierarchies ------------------------------------------------
@st.composite
def rigs(draw):
    count = draw(st.integers(1, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    joints = []
    for j in range(count):
        parent = None if j == 0 or draw(st.booleans()) and j > 1 else int(rng.integers(0, j))
        scale = np.ones(3) if draw(st.booleans()) else rng.uniform(0.7, 1.3, 3)
        joints.append(
            Joint(
                f"j{j}",
                parent,
                rng.normal(size=3),
                Rotation.random(random_state=rng).as_quat(),
                scale,
                node=j,
            )
        )
    skeleton = Skeleton(joints)
    times = np.cumsum(rng.uniform(0.05, 0.4, draw(st.integers(2, 9))))
    src, out = [], []
    for j in range(count):
        for path in ("rotation", "translation", "scale"):
            if not draw(st.booleans()):
                continue
            interp = draw(st.sampled_from(["LINEAR", "LINEAR", "STEP"]))
            n = times.size
            if path == "rotation":
                steps = rng.normal(scale=draw(st.sampled_from([0.05, 0.5, 1.5])), size=(n, 3))
                vals = (Rotation.from_rotvec(np.cumsum(steps, axis=0))).as_quat()
                noisy = vals + rng.normal(scale=0.01, size=vals.shape)
                noisy /= np.linalg.norm(noisy, axis=1)[:, None]
            elif path == "translation":
                vals = np.cumsum(rng.normal(scale=0.3, size=(n, 3)), axis=0)
                noisy = vals + rng.normal(scale=0.02, size=vals.shape)
            else:
                vals = rng.uniform(0.8, 1.2, (n, 3))
                noisy = vals + rng.normal(scale=0.01, size=vals.shape)
            src.append(Track(f"j{j}", path, times, vals, interp, node=j))
            # The output: fewer keys, values off the source (as a resample or a peer makes).
            keep = np.sort(np.unique(np.concatenate([[0, n - 1], rng.integers(0, n, n // 2)])))
            out.append(Track(f"j{j}", path, times[keep], noisy[keep], interp, node=j))
    radius = rng.uniform(0.0, 1.0, count) * draw(st.sampled_from([0.0, 1.0]))
    return skeleton, Clip("a", src), Clip("a", out), radius


@settings(max_examples=80, deadline=None)
@given(rigs())
def test_certificate_bounds_the_independent_displacement(rig):
    skeleton, source, output, radius = rig
    if not source.tracks and not output.tracks:
        return
    cert = posed.certify(skeleton, source, output, radius, target=0.0)
    truth = _ball_displacement(skeleton, source, output, radius, _dense([source, output]))
    assert truth <= cert.bound * (1 + 1e-6) + 1e-12
    # And the branch and bound gets within 2% of it when asked for a target just above.
    tight = posed.certify(skeleton, source, output, radius, target=truth * 1.02 + 1e-9)
    assert truth <= tight.bound * (1 + 1e-6) + 1e-12
    if tight.bound > truth * 1.02 + 1e-9:
        assert tight.measured > truth * 1.02 + 1e-9 or tight.samples > 0


@settings(max_examples=60, deadline=None)
@given(rigs())
def test_forward_kinematics_matches_the_independent_evaluator(rig):
    """`kinematics.world_transforms` (compiled) against scipy's matrices composed as 4×4
    transforms, on random hierarchies with scales, LINEAR and STEP tracks."""
    skeleton, source, _, _ = rig
    t = _dense([source], per=7) if source.tracks else np.array([0.0, 0.5])
    pose = kinematics.world_transforms(skeleton, source, t)
    expected = _world(skeleton, source, t)
    np.testing.assert_allclose(pose.world_matrix, expected[..., :3, :3], rtol=0, atol=1e-11)
    np.testing.assert_allclose(pose.world_position, expected[..., :3, 3], rtol=0, atol=1e-11)


def test_forward_kinematics_refuses_a_zero_rotation():
    skeleton = Skeleton([Joint("a", None, np.zeros(3), node=0)])
    zero = Track("a", "rotation", np.array([0.0, 1.0]), np.zeros((2, 4)), "STEP", node=0)
    with np.errstate(invalid="ignore"), pytest.raises(ValueError, match="zero|finite"):
        kinematics.world_transforms(skeleton, Clip("z", [zero]), np.array([0.5]))


def test_identical_clips_have_no_displacement():
    skeleton = Skeleton([Joint("a", None, np.zeros(3), node=0), Joint("b", 0, np.ones(3), node=1)])
    q = Rotation.from_rotvec([[0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]]).as_quat()
    clip = Clip("a", [Track("b", "rotation", np.array([0.0, 1.0, 2.0]), q, node=1)])
    cert = posed.certify(skeleton, clip, clip, np.array([0.5, 0.5]), target=1e-9)
    assert cert.bound <= 1e-9


# -- --distance-tolerance on real files ------------------------------------------------------
def _skin(skeleton: Skeleton, doc, world: np.ndarray, most: int = 400) -> list[np.ndarray]:
    """Skinned vertex positions (per skinned primitive, (m, n, 3)) by hand: Σ w W IBM v, for
    at most `most` vertices of each primitive (a fixed sample, the same for every call)."""
    node_to_joint = {j.node: i for i, j in enumerate(skeleton.joints)}
    out = []
    for node in doc.json["nodes"]:
        if "skin" not in node:
            continue
        skin = doc.json["skins"][node["skin"]]
        ibm = doc.read_accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
        joints = [node_to_joint[n] for n in skin["joints"]]
        for prim in doc.json["meshes"][node["mesh"]]["primitives"]:
            pick = np.random.default_rng(1).permutation(
                doc.json["accessors"][prim["attributes"]["POSITION"]]["count"]
            )[:most]
            pos = doc.read_accessor(prim["attributes"]["POSITION"])[pick]
            js = doc.read_accessor(prim["attributes"]["JOINTS_0"]).astype(int)[pick]
            ws = doc.read_accessor(prim["attributes"]["WEIGHTS_0"])[pick]
            ws = ws / ws.sum(axis=1)[:, None]
            homo = np.concatenate([pos, np.ones((pos.shape[0], 1))], axis=1)
            mats = np.stack([world[joints[k]] @ ibm[k] for k in range(len(joints))], axis=1)
            acc = np.zeros((world.shape[1], pos.shape[0], 4))
            for c in range(4):
                m = mats[:, js[:, c]]  # (m, n, 4, 4)
                acc += ws[None, :, c, None] * np.einsum("mnij,nj->mni", m, homo)
            out.append(acc[..., :3])
    return out


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.gltf_baseline(ASSETS / n))
        for n in ("Fox/Fox.glb", "CesiumMan/CesiumMan.glb")
    ],
)
def test_distance_tolerance_holds_on_the_skinned_mesh(tmp_path: Path, name: str):
    src = ASSETS / name
    out = tmp_path / "out.glb"
    report_path = tmp_path / "report.json"
    result = run(
        "resample", src, "-o", out, "--distance-tolerance", "0.1%", "--report", report_path
    )
    assert result.exit_code == 0, result.output
    report = json.loads(report_path.read_text())
    doc_in, doc_out = load_gltf(src), load_gltf(out)
    skeleton = read_skeleton(doc_in)
    by_name = {c.name: c for c in read_clips(doc_out)}
    for entry, clip in zip(report["distance"], read_clips(doc_in), strict=True):
        output = by_name[clip.name]
        tolerance = entry["tolerance"]
        assert tolerance == pytest.approx(0.001 * entry["size"])
        assert entry["bound"] <= tolerance
        t = np.union1d(_dense([clip, output], per=6), [entry["time"]])
        a = _skin(skeleton, doc_in, _world(skeleton, clip, t))
        b = _skin(skeleton, doc_in, _world(skeleton, output, t))
        worst = max(float(np.linalg.norm(x - y, axis=-1).max()) for x, y in zip(a, b, strict=True))
        assert worst <= entry["bound"] * (1 + 1e-5), (clip.name, worst, entry["bound"])
        # The reported measurement is of actual vertices, and close to what is there.
        assert entry["measured"] <= entry["bound"] * (1 + 1e-5)
        assert entry["measured"] >= 0.5 * worst
        joints = {j["joint"]: j for j in entry["joints"]}
        assert all(j["reach"] >= 0 for j in joints.values())


@pytest.mark.gltf_baseline(ASSETS / "CesiumMan" / "CesiumMan.glb")
def test_distance_beats_a_uniform_angle_at_the_same_displacement(tmp_path: Path):
    """At the same certified displacement, fewer rotation keys than one angle for every joint
    (the angle found here by bisection, certified by the same certificate)."""
    from quatanim import distance
    from quatanim.io.gltf_bodies import read_bodies
    from quatanim.options import ResampleOptions
    from quatanim.resample import resample_clip

    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    out = tmp_path / "out.glb"
    assert run("resample", src, "-o", out, "--distance-tolerance", "0.1%").exit_code == 0
    doc = load_gltf(src)
    skeleton = read_skeleton(doc)
    bodies = read_bodies(doc, skeleton)
    bodies = bodies.with_shell(0.01 * bodies.size)
    clip = read_clips(doc)[0]
    keys = sum(t.key_count for t in read_clips(load_gltf(out))[0].tracks if t.path == "rotation")
    limit = 0.001 * bodies.size
    lo, hi = 1e-3, 1.0
    for _ in range(12):
        mid = math.sqrt(lo * hi)
        uniform, _ = resample_clip(clip, ResampleOptions(tolerance_deg=mid))
        cert = posed.certify(
            skeleton,
            clip,
            distance.as_stored(uniform),
            bodies.radius,
            target=limit,
            moves=bodies.moves,
        )
        lo, hi = (mid, hi) if cert.bound <= limit else (lo, mid)
    uniform, _ = resample_clip(clip, ResampleOptions(tolerance_deg=lo))
    uniform_keys = sum(t.key_count for t in uniform.tracks if t.path == "rotation")
    assert keys < uniform_keys


def test_distance_on_bvh_holds_at_the_shell_points(tmp_path: Path):
    src = ASSETS / "bvh" / "cmu_01_01.bvh"
    out = tmp_path / "out.glb"
    report_path = tmp_path / "r.json"
    result = run(
        "resample", src, "-o", out, "--distance-tolerance", "0.5%", "--report", report_path
    )
    assert result.exit_code == 0, result.output
    entry = json.loads(report_path.read_text())["distance"][0]
    from quatanim.io.bvh_read import read_bvh

    clips, bvh = read_bvh(src)
    skeleton = bvh.skeleton
    output = read_clips(load_gltf(out))[0]
    # The glTF's tracks are named after the joints: bind them by name.
    output = Clip(
        output.name,
        [Track(t.target, t.path, t.times, t.values, t.interpolation) for t in output.tracks],
    )
    source = Clip(
        clips[0].name,
        [Track(t.target, t.path, t.times, t.values, t.interpolation) for t in clips[0].tracks],
    )
    radius = np.full(len(skeleton.joints), entry["shell"])
    worst = _ball_displacement(
        skeleton, source, output, radius, _dense([source, output], per=8), n=0
    )
    assert worst <= entry["bound"] * (1 + 1e-5)
    assert entry["bound"] <= entry["tolerance"]


# -- options and errors ---------------------------------------------------------------------
@pytest.mark.parametrize(
    "args, message",
    [
        (
            ["--distance-tolerance", "0.1%", "--fps", "30"],
            "--distance-tolerance places adaptive keys",
        ),
        (["--distance-tolerance", "x"], "--distance-tolerance 'x': expected a length"),
        (["--distance-tolerance", "-1"], "--distance-tolerance '-1': expected > 0"),
        (["--shell-distance", "0.1"], "--shell-distance needs --distance-tolerance"),
    ],
)
def test_distance_options_are_usage_errors(tmp_path: Path, args, message: str):
    result = run("resample", ASSETS / "Fox" / "Fox.glb", "-o", tmp_path / "o.glb", *args)
    assert result.exit_code == 2
    assert message in result.output
    assert not (tmp_path / "o.glb").exists()


def test_a_share_of_no_size_is_an_error(tmp_path: Path):
    src = tmp_path / "k.csv"
    src.write_text("time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0.7071068,0,0.7071068\n")
    result = run("resample", src, "-o", tmp_path / "o.glb", "--distance-tolerance", "0.1%")
    assert result.exit_code == 1
    assert "has no size" in result.output and result.output.count("\n") == 1
    ok = run(
        "resample",
        src,
        "-o",
        tmp_path / "o.glb",
        "--distance-tolerance",
        "0.001",
        "--shell-distance",
        "1",
    )
    assert ok.exit_code == 0, ok.output


@pytest.mark.gltf_invalid_ok
def test_a_node_loop_stops_a_distance_resample(tmp_path: Path):
    from .test_checks import _loop_gltf

    path = _loop_gltf(tmp_path)
    result = run("resample", path, "-o", tmp_path / "o.glb", "--distance-tolerance", "0.01")
    assert result.exit_code == 1
    assert "/nodes/" in result.output and result.output.count("\n") == 1


@pytest.mark.gltf_baseline(ASSETS / "RiggedSimple" / "RiggedSimple.glb")
def test_distance_output_is_deterministic(tmp_path: Path):
    src = ASSETS / "RiggedSimple" / "RiggedSimple.glb"
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    for out in (a, b):
        assert run("resample", src, "-o", out, "--distance-tolerance", "0.1%").exit_code == 0
    assert a.read_bytes() == b.read_bytes()


def test_linear_blend_skinning_against_the_formula_vertex_by_vertex():
    """`skin_positions_over_time` against Σ_k w_k (W_k · IBM_k) v written out per vertex and
    time (weights normalized, as players do): weights that do not sum to one, a joint in
    two influence columns, a vertex with no weight, affine inverse binds; and
    `skin_displacements` against the distance between two such posings."""
    rng = np.random.default_rng(11)
    joints, n, m = 9, 37, 23
    influence = rng.integers(0, joints, (n, 4))
    influence[0, 1] = influence[0, 0]  # the same joint twice
    weights = rng.uniform(0.0, 1.0, (n, 4))
    weights[:, 3] = 0.0
    weights[1] = 0.0  # no weight: stays at the origin
    inverse_bind = np.tile(np.eye(4), (joints, 1, 1))
    inverse_bind[:, :3, :] = rng.normal(size=(joints, 3, 4))
    skin = posed.SkinnedVertices(rng.normal(size=(n, 3)), influence, weights, inverse_bind)

    def pose() -> tuple[np.ndarray, np.ndarray]:
        return rng.normal(size=(joints, m, 3)), rng.normal(size=(joints, m, 3, 3))

    def by_hand(position: np.ndarray, linear: np.ndarray) -> np.ndarray:
        out = np.zeros((m, n, 3))
        for t in range(m):
            for v in range(n):
                total = weights[v].sum()
                for k in range(4):
                    j = influence[v, k]
                    world = np.eye(4)
                    world[:3, :3], world[:3, 3] = linear[j, t], position[j, t]
                    placed = (world @ inverse_bind[j] @ np.append(skin.positions[v], 1.0))[:3]
                    out[t, v] += weights[v, k] / (total if total > 0 else 1.0) * placed
        return out

    a, b = pose(), pose()
    expected_a, expected_b = by_hand(*a), by_hand(*b)
    got = posed.skin_positions_over_time(skin, *a)
    np.testing.assert_allclose(got, expected_a, rtol=1e-12, atol=1e-12)
    assert np.all(got[:, 1] == 0.0)
    np.testing.assert_allclose(
        posed.skin_positions(skin, a[0][:, 5], a[1][:, 5]), expected_a[5], rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(
        posed.skin_displacements(skin, *a, *b),
        np.linalg.norm(expected_b - expected_a, axis=-1),
        rtol=1e-10,
        atol=1e-12,
    )
    assert posed.skin_positions_over_time(skin, a[0][:, :0], a[1][:, :0]).shape == (0, n, 3)


@given(st.integers(0, 2**32 - 1))
@settings(deadline=None)
def test_sigma_max_bounds_the_operator_norm_tightly(seed: int):
    """`posed.sigma_max`, the operator norm of the certificate, the proxies' parts and the
    plots' ball bound, against numpy's SVD: never below it, at most 2e-7 above, for
    rotations times scales, small differences of them, rank-deficient and zero matrices."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(64, random_state=rng).as_matrix()
    scaled = rot * rng.uniform(0.01, 10.0, (64, 1, 3))
    nearby = Rotation.random(64, random_state=rng).as_matrix()
    cases = [
        scaled,
        scaled - scaled[::-1] * (1 + 1e-6),
        rot
        - (
            Rotation.from_matrix(rot) * Rotation.from_rotvec(rng.normal(0, 1e-4, (64, 3)))
        ).as_matrix(),
        np.einsum("ni,nj->nij", rng.normal(size=(64, 3)), rng.normal(size=(64, 3))),  # rank 1
        np.zeros((4, 3, 3)),
        nearby,
    ]
    for m in cases:
        exact = np.linalg.svd(m, compute_uv=False)[..., 0]
        got = posed.sigma_max(m)
        assert np.all(got >= exact * (1 - 1e-12))
        assert np.all(got <= exact * (1 + 2e-7) + 1e-300)


# -- clusters: a body's points as balls ----------------------------------------------------
@given(st.integers(0, 2**32 - 1), st.integers(1, 300), st.sampled_from([1, 2, 8, 32]))
@settings(deadline=None, max_examples=50)
def test_clusters_hold_every_point_and_bound_its_displacement(seed: int, n: int, leaves: int):
    """`Clusters.of_points`: every point (widened by its extra) lies in one of its joint's
    balls; `Clusters.displacement` is at least the largest |ΔP + ΔA·u| over the points,
    and at most the ball about the origin reaching as far as the balls do."""
    rng = np.random.default_rng(seed)
    points = rng.normal(0, 1, (n, 3)) * rng.uniform(0.01, 3, 3) + rng.normal(0, 2, 3)
    extra = rng.uniform(0, 0.1, n) * (seed % 2)
    balls = posed.Clusters.of_points(1, points, extra, leaves)
    assert balls.joint.size <= leaves and np.all(balls.joint == 1)
    gap = np.linalg.norm(points[:, None] - balls.centre[None], axis=2) + extra[:, None]
    assert np.all((gap - balls.radius[None]).min(axis=1) <= 1e-12)
    dp = rng.normal(0, 1, (2, 5, 3))
    da = rng.normal(0, 1, (2, 5, 3, 3))
    sigma = posed.sigma_max(da)
    got = balls.displacement(dp, da, sigma, np.array([7.0, 0.0]))
    exact = np.linalg.norm(dp[1][:, None] + np.einsum("mik,nk->mni", da[1], points), axis=2)
    assert np.all(got[1] >= exact.max(axis=1) * (1 - 1e-12))
    reach = balls.reach(2)[1]
    assert np.all(got[1] <= np.linalg.norm(dp[1], axis=1) + sigma[1] * reach + 1e-12)
    # A joint without balls keeps its ball about the origin.
    assert np.allclose(got[0], np.linalg.norm(dp[0], axis=1) + 7.0 * sigma[0])


def test_shell_points_are_certified_as_the_seven_points():
    """A shell body's balls are its origin and six points, of radius 0: the displacement at
    a time is exactly the largest of theirs (not the ball's |ΔP| + σ·shell)."""
    bodies = posed.Bodies(np.zeros(2), ["shell", "mesh"]).with_shell(0.5)
    assert bodies.clusters.joint.tolist() == [0] * 7
    rng = np.random.default_rng(4)
    dp, da = rng.normal(0, 1, (2, 3, 3)), rng.normal(0, 1, (2, 3, 3, 3))
    got = bodies.clusters.displacement(dp, da, posed.sigma_max(da), bodies.radius)
    points = (
        np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]])
        * 0.5
    )
    exact = np.linalg.norm(dp[0][:, None] + np.einsum("mik,pk->mpi", da[0], points), axis=2)
    assert np.allclose(got[0], exact.max(axis=1), rtol=1e-14)
    assert np.all(got[0] < np.linalg.norm(dp[0], axis=1) + 0.5 * posed.sigma_max(da[0]))


def test_the_compiled_piece_starts_are_the_clusters_displacement():
    """The kernel's displacement at each piece start, with clusters for some joints, is
    `Clusters.displacement` (times the relative margin), and without them the ball's."""
    from quatanim import _certify

    rng = np.random.default_rng(9)
    count, k = 3, 6
    rot = Rotation.random(count * k, random_state=rng).as_quat().reshape(count, k, 4)

    def end():
        return (
            rot,
            rng.normal(0, 1, (count, k, 3)),
            rng.uniform(0.5, 2, (count, k, 3)),
            rng.normal(0, 1, (count, k, 3)),
            rng.normal(0, 1, (count, k, 3, 3)),
        )

    ends = [end() for _ in range(4)]
    balls = posed.Clusters.join(
        [
            posed.Clusters.of_points(0, rng.normal(0, 1, (40, 3)), None, 4),
            posed.Clusters.of_points(2, rng.normal(3, 1, (40, 3)), None, 8),
        ]
    )
    radius = np.maximum(np.array([1.0, 2.0, 1.0]), balls.reach(count))
    parents = np.array([-1.0, 0.0, 1.0])
    h = rng.uniform(0.01, 0.1, k)
    _, start = _certify.piece_bounds(parents, radius, h, 1e-6, ends, balls.packed(count))
    dm = ends[1][4] - ends[0][4]
    expected = balls.displacement(ends[1][3] - ends[0][3], dm, posed.sigma_max(dm), radius)
    assert np.allclose(start, expected * (1 + 1e-6), rtol=1e-12)
    _, plain = _certify.piece_bounds(parents, radius, h, 1e-6, ends)
    ball = np.linalg.norm(ends[1][3] - ends[0][3], axis=-1) + posed.sigma_max(dm) * radius[:, None]
    assert np.allclose(plain, ball * (1 + 1e-6), rtol=1e-12)
    assert np.all(start[[0, 2]] <= plain[[0, 2]] * (1 + 1e-12))


@given(st.integers(0, 2**32 - 1))
@settings(deadline=None)
def test_singular_range_brackets_the_svd(seed: int):
    """`posed.singular_range` (the proxies' norms and condition numbers) against numpy's
    SVD: σ₁ never below, σ₃ never above, each within 2e-7 (relative to σ₁ for σ₃), for
    rotations times scales (uniform and not), their differences and rank-1 matrices."""
    rng = np.random.default_rng(seed)
    rot = Rotation.random(64, random_state=rng).as_matrix()
    cases = [
        rot * rng.uniform(0.01, 10.0, (64, 1, 3)),
        rot * rng.uniform(0.1, 10.0, (64, 1, 1)),
        rot,
        rot - Rotation.random(64, random_state=rng).as_matrix(),
        np.einsum("ni,nj->nij", rng.normal(size=(64, 3)), rng.normal(size=(64, 3))),
        np.zeros((2, 3, 3)),
    ]
    for m in cases:
        exact = np.linalg.svd(m, compute_uv=False)
        top, bottom = posed.singular_range(m)
        assert np.all(top >= exact[:, 0] * (1 - 1e-12))
        assert np.all(top <= exact[:, 0] * (1 + 2e-7) + 1e-300)
        assert np.all(bottom <= exact[:, -1] * (1 + 1e-12) + 1e-300)
        assert np.all(bottom >= exact[:, -1] - 2e-7 * exact[:, 0])


@settings(max_examples=20, deadline=None)
@given(rigs())
def test_certificate_on_threads_is_the_serial_one(rig):
    """Chain groups certified on threads (big files) give exactly the serial result."""
    skeleton, source, output, radius = rig
    if not source.tracks and not output.tracks:
        return
    serial = posed.certify(skeleton, source, output, radius, target=0.01)
    old = posed.THREADED_WORK
    posed.THREADED_WORK = 0
    try:
        threaded = posed.certify(skeleton, source, output, radius, target=0.01)
    finally:
        posed.THREADED_WORK = old
    assert threaded.bound == serial.bound and threaded.measured == serial.measured
    assert np.array_equal(threaded.per_joint, serial.per_joint)
    assert np.array_equal(threaded.peaks, serial.peaks)
    assert (threaded.joint, threaded.time, threaded.samples) == (
        serial.joint,
        serial.time,
        serial.samples,
    )
