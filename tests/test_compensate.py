"""Rounding compensated down the hierarchy (`quatanim.compensate`).

The identity is checked against scipy's rotation composition: a child storing
W_out(p)⁻¹ · W_src(p) · L_c keeps its source world rotation whatever its ancestors'
errors, through static nodes between them and ancestors left out. On CesiumMan, the
compensated `--distance-tolerance --compress meshopt` output stores fewer bytes than
`--independent-rounding`, and what three.js shows of it stays within the certified bound.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quatanim import compare, compensate, kinematics
from quatanim.cli import main
from quatanim.model import Clip, Joint, Skeleton, Track
from quatanim.options import ResampleOptions

from .conftest import ASSETS, assert_valid_gltf, problem_codes
from .strategies import PROPERTY
from .test_distance import NLERP_RAD, dense_times, three_poses

CESIUM_MAN = ASSETS / "CesiumMan" / "CesiumMan.glb"


def _random_rotations(rng: np.random.Generator, n: int) -> np.ndarray:
    return Rotation.random(n, random_state=rng).as_quat()  # x y z w


def _turned(q: np.ndarray, rng: np.random.Generator, angle: float) -> np.ndarray:
    """`q` each turned by `angle` rad about a random axis (a decoded key's error)."""
    axes = rng.normal(size=(q.shape[0], 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return (Rotation.from_quat(q) * Rotation.from_rotvec(axes * angle)).as_quat()


def _chain() -> Skeleton:
    """root (animated) -> mid (static, rotated at rest) -> child (animated) -> tip."""
    rest = Rotation.from_euler("xyz", [30, -50, 80], degrees=True).as_quat()
    return Skeleton(
        [
            Joint("root", None, np.zeros(3)),
            Joint("mid", 0, np.array([0.0, 1.0, 0.0]), rotation=rest),
            Joint("child", 1, np.array([0.0, 1.0, 0.0])),
            Joint("tip", 2, np.array([0.0, 0.5, 0.0])),
        ]
    )


@pytest.mark.parametrize("root_left_out", [False, True])
def test_a_compensated_child_keeps_its_source_world_rotation(root_left_out: bool):
    rng = np.random.default_rng(7)
    skeleton = _chain()
    times = np.linspace(0.0, 1.0, 9)
    root_src = _random_rotations(rng, times.size)
    child_src = _random_rotations(rng, times.size)
    clip = Clip(
        "a",
        [
            Track("root", "rotation", times, root_src, "LINEAR"),
            Track("child", "rotation", times, child_src, "LINEAR"),
        ],
    )
    hierarchy = compensate.Hierarchy.of(skeleton, clip)
    assert hierarchy.joint_of == {0: 0, 1: 2}
    assert hierarchy.order() == [0, 1]
    source = {0: clip.tracks[0], 2: clip.tracks[1]}
    root_out = None if root_left_out else _turned(root_src, rng, math.radians(0.7))
    output = {0: None if root_out is None else clip.tracks[0].with_keys(times, root_out)}
    stored = hierarchy.compensated(1, times, source, output)
    mid = Rotation.from_quat(skeleton.joints[1].rotation)
    played_root = (
        Rotation.identity(times.size) if root_out is None else Rotation.from_quat(root_out)
    )
    played = played_root * mid * Rotation.from_quat(stored)
    wanted = Rotation.from_quat(root_src) * mid * Rotation.from_quat(child_src)
    assert (played.inv() * wanted).magnitude().max() < 1e-9
    # Stored keys are unit and sign-continuous (what slerp between them needs).
    assert np.allclose(np.linalg.norm(stored, axis=1), 1.0)
    assert (np.einsum("ij,ij->i", stored[1:], stored[:-1]) >= 0).all()


def test_a_root_or_an_exact_parent_stores_its_own_keys():
    rng = np.random.default_rng(3)
    skeleton = _chain()
    times = np.linspace(0.0, 1.0, 5)
    root, child = _random_rotations(rng, 5), _random_rotations(rng, 5)
    clip = Clip(
        "a",
        [
            Track("root", "rotation", times, root, "LINEAR"),
            Track("child", "rotation", times, child, "LINEAR"),
        ],
    )
    hierarchy = compensate.Hierarchy.of(skeleton, clip)
    assert not hierarchy.follows(0) and hierarchy.follows(1)
    source = {0: clip.tracks[0], 2: clip.tracks[1]}
    assert np.allclose(
        np.abs(np.einsum("ij,ij->i", hierarchy.compensated(0, times, source, {}), root)), 1
    )
    exact = hierarchy.compensated(1, times, source, {0: clip.tracks[0]})
    assert np.allclose(np.abs(np.einsum("ij,ij->i", exact, child)), 1.0)


def test_which_tracks_can_compensate():
    times = np.array([0.0, 1.0, 2.0])
    still = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    moving = Rotation.from_euler("z", [[0], [10], [20]], degrees=True).as_quat()
    assert compensate.can_compensate(Track("a", "rotation", times, moving, "LINEAR"))
    assert not compensate.can_compensate(Track("a", "rotation", times, still, "LINEAR"))
    assert not compensate.can_compensate(Track("a", "rotation", times, moving, "STEP"))
    assert not compensate.can_compensate(Track("a", "rotation", times[:1], moving[:1], "LINEAR"))
    assert not compensate.can_compensate(Track("a", "translation", times, moving[:, :3], "LINEAR"))


def test_compensated_weights_count_bodies_below_a_compensating_joint_by_its_origin():
    # 0 -> 1 (compensates) -> 2 ; 0 -> 3 (does not) -> 4
    skeleton = Skeleton(
        [
            Joint("0", None, np.zeros(3)),
            Joint("1", 0, np.zeros(3)),
            Joint("2", 1, np.zeros(3)),
            Joint("3", 0, np.zeros(3)),
            Joint("4", 3, np.zeros(3)),
        ]
    )
    reach = np.zeros((5, 5))
    reach[0] = [0.2, 0.9, 1.8, 0.7, 1.1]
    reach[1, [1, 2]] = [0.4, 0.95]
    reach[3, [3, 4]] = [0.3, 0.5]
    reach[2, 2], reach[4, 4] = 0.1, 0.2
    origins = np.zeros((5, 5))
    origins[0, 1], origins[0, 2], origins[1, 2] = 0.25, 1.3, 0.6
    weights = compensate.compensated_weights(skeleton, reach, origins, {1, 2})
    # Joint 0: its own body 0.2, joint 1's origin 0.25 (covers 2 below it), branch 3 -> 4
    # uncompensated: 1.1.  Joint 1: body 0.4, joint 2's origin 0.6.
    assert weights.tolist() == pytest.approx([1.1, 0.6, 0.1, 0.5, 0.2])
    everything = compensate.compensated_weights(skeleton, reach, origins, {1, 2, 3, 4})
    assert everything.tolist() == pytest.approx([0.25, 0.6, 0.1, 0.3, 0.2])
    assert compensate.compensated_weights(skeleton, reach, origins, set()).tolist() == (
        pytest.approx(reach.max(axis=1).tolist())
    )


def test_compensation_is_on_only_where_the_posed_model_is_what_is_bounded():
    assert ResampleOptions(distance_tolerance="0.1%").compensates
    assert not ResampleOptions(distance_tolerance="0.1%", independent_rounding=True).compensates
    # Each joint's own keys must then hold the angle: no compensation.
    assert not ResampleOptions(distance_tolerance="0.1%", tolerance_deg=1.0).compensates
    assert not ResampleOptions(tolerance_deg=1.0).compensates
    assert not ResampleOptions(distance_tolerance="0.1%").without_distance().compensates


def test_independent_rounding_needs_a_distance(tmp_path):
    out = tmp_path / "out.glb"
    args = ["resample", str(CESIUM_MAN), "-o", str(out), "--independent-rounding"]
    result = CliRunner().invoke(main, args + ["--tolerance", "1"])
    assert result.exit_code == 2
    assert "--independent-rounding needs --distance-tolerance" in result.output
    assert not out.exists()


def _resample(folder, *extra: str) -> tuple[object, dict]:
    out, report = folder / "out.glb", folder / "out.json"
    args = ["resample", CESIUM_MAN, "-o", out, "--distance-tolerance", "0.1%"]
    args += ["--compress", "meshopt", "--report", report, *extra]
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    # The summary's angle is each joint's local one: said so where joints compensate.
    said = "° (local: joints compensate their ancestors' rounding), translation"
    assert (said in result.output) == (not extra), result.output
    return out, json.loads(report.read_text())


@pytest.fixture(scope="module")
def cesium_outputs(tmp_path_factory):
    """CesiumMan within 0.1% compressed with meshopt: compensated, and independent."""
    both = {}
    for name, extra in (("compensated", ()), ("independent", ("--independent-rounding",))):
        folder = tmp_path_factory.mktemp(name)
        both[name] = _resample(folder, *extra)
    return both


def test_compensation_stores_fewer_bytes_within_the_same_distance(cesium_outputs, gltf_validator):
    (out, comp), (other, indep) = cesium_outputs["compensated"], cesium_outputs["independent"]
    # Both pass the Khronos validator (with no issue the source has not).
    baseline = problem_codes(gltf_validator.report(CESIUM_MAN))
    for path in (out, other):
        assert_valid_gltf(gltf_validator, path, baseline)
    for report in (comp, indep):
        (row,) = report["distance"]
        assert row["bound"] <= row["tolerance"]
        assert report["animations"][0]["layout"] == "all-keys"
    assert comp["animation_bytes"]["out"] < 0.95 * indep["animation_bytes"]["out"]
    kept = [c for c in comp["channels"] if c["path"] == "rotation" and c["keys_after"] > 1]
    turned = {c["target"]: c["budget"]["compensation"] for c in kept}
    # The root of the chain has nothing above it to undo; the joints below it do.
    assert turned["Skeleton_torso_joint_1"] == 0.0
    assert sum(t > 0 for t in turned.values()) >= len(turned) - 1
    for c in kept:
        assert c["max_error"] == pytest.approx(
            c["budget"]["max_error"] + c["budget"]["compensation"]
        )
    assert all(
        c["budget"]["compensation"] == 0.0 for c in indep["channels"] if c["budget"] is not None
    )


def test_three_shows_the_compensated_output_within_the_certified_bound(cesium_outputs):
    """The real client: three.js's skinned mesh (meshopt decoder, its own slerp and
    skinning), source and compensated output, at dense times."""
    out, report = cesium_outputs["compensated"]
    (row,) = report["distance"]
    source = compare.read_model(str(CESIUM_MAN))
    output = compare.read_model(str(out))
    times = dense_times(source.clips[0], output.clips[0], row["time"])
    _, three_src, _ = three_poses(CESIUM_MAN, row["animation"], times)
    _, three_out, _ = three_poses(out, row["animation"], times)
    moved = float(np.linalg.norm(three_out - three_src, axis=-1).max())
    float32 = 4 * float(np.finfo(np.float32).eps) * float(np.abs(three_src).max())
    # three's nlerp for short steps strays from slerp by NLERP_RAD per joint (both files).
    nlerp = 2 * NLERP_RAD * float(compare.reaches(source).sum())
    assert moved <= row["bound"] + nlerp + float32
    # The budget is spent: the compensated output moves the model by most of D.
    assert moved >= 0.5 * row["tolerance"]


def _cubic_parent_clip() -> tuple[Skeleton, Clip]:
    """A CUBICSPLINE root (stored as it is) above a LINEAR child with every key moving."""
    skeleton = Skeleton([Joint("root", None, np.zeros(3)), Joint("child", 0, np.ones(3))])
    times = np.linspace(0.0, 1.0, 31)
    root = Rotation.from_euler("xyz", np.c_[times, 2 * times, -times] * 40, degrees=True)
    child = Rotation.from_euler("zyx", np.c_[3 * times, times, times] * 30, degrees=True)
    cubic = np.zeros((times.size, 3, 4))
    cubic[:, 1] = root.as_quat()
    tracks = [
        Track("root", "rotation", times, cubic, "CUBICSPLINE"),
        Track("child", "rotation", times, child.as_quat(), "LINEAR"),
    ]
    return skeleton, Clip("a", tracks)


def test_a_child_compensates_what_a_cubic_parent_decodes_to():
    from quatanim.compress import compress_clip
    from quatanim.ops import fix_clip_signs
    from quatanim.options import CompressOptions

    skeleton, clip = _cubic_parent_clip()
    clip = fix_clip_signs(clip)
    hierarchy = compensate.Hierarchy.of(skeleton, clip)
    done = compress_clip(
        clip,
        ResampleOptions(tolerance_deg=0.05),
        CompressOptions(compress="meshopt"),
        keep_keys=True,
        collapse=True,
        hierarchy=hierarchy,
    )
    root, child = done.reports
    assert root.encoding["filter"] == "NONE"  # (float32: a kept CUBICSPLINE)
    # The parent decodes to its float32 keys, so the child turns by float32 rounding only.
    assert 0.0 <= child.budget["compensation"] < 1e-4
    assert child.encoding["filter"] == "QUATERNION"
    (root_out, child_out) = done.clip.tracks
    assert root_out.interpolation == "CUBICSPLINE" and root_out.values.shape == (31, 3, 4)


@PROPERTY
@given(
    depth=st.integers(min_value=1, max_value=5),
    animated=st.lists(st.booleans(), min_size=5, max_size=5),
    seed=st.integers(min_value=0, max_value=2**31 - 1),
    left_out=st.booleans(),
)
def test_every_compensated_joint_keeps_its_source_world_rotation(depth, animated, seed, left_out):
    """A chain of `depth` joints above a leaf, each animated or static (rest rotations at
    random), their decoded keys off by up to 2° (or left out, at rest): compensating every
    animated joint in turn, parents first, gives each its source world rotation (scipy)."""
    rng = np.random.default_rng(seed)
    count = depth + 1
    rests = _random_rotations(rng, count)
    joints = [
        Joint(str(j), j - 1 if j else None, np.array([0.0, 1.0, 0.0]), rotation=rests[j])
        for j in range(count)
    ]
    skeleton = Skeleton(joints)
    driven = [j for j in range(count) if j == depth or animated[j]]  # the leaf is animated
    times = np.linspace(0.0, 1.0, 4)
    source_keys = {j: _random_rotations(rng, times.size) for j in driven}
    clip = Clip("a", [Track(str(j), "rotation", times, source_keys[j], "LINEAR") for j in driven])
    hierarchy = compensate.Hierarchy.of(skeleton, clip)
    source = {j: clip.tracks[i] for i, j in hierarchy.joint_of.items()}
    output: dict[int, Track | None] = {}
    for i in hierarchy.order():
        j = hierarchy.joint_of[i]
        stored = hierarchy.compensated(i, times, source, output)
        if left_out and j == driven[0] and len(driven) > 1:
            output[j] = None  # (players show its rest rotation)
        else:
            decoded = _turned(stored, rng, math.radians(2.0) * rng.random())
            output[j] = clip.tracks[i].with_keys(times, decoded)

    def world(tracks, j):
        rotation = Rotation.identity(times.size)
        for k in range(j + 1):  # (the chain: joint k's parent is k - 1)
            track = tracks.get(k)
            local = track.values if track is not None else np.tile(rests[k], (times.size, 1))
            rotation = rotation * Rotation.from_quat(local)
        return rotation

    leaf = depth
    own = world(output, leaf - 1) * Rotation.from_quat(
        hierarchy.compensated(hierarchy.order()[-1], times, source, output)
    )
    wanted = world(source, leaf)
    assert (own.inv() * wanted).magnitude().max() < 1e-9


def test_the_certificate_sees_that_a_compensated_world_rotation_follows_the_source():
    """A parent whose decoded keys are off by up to 10° and a child whose keys undo it
    (plus 0.05° of its own): the world rotation of the child follows the source, and the
    certificate's rate bound (second order from the piece ends, beside the recursion over
    local differences) sees part of it. Without bisection the bound is within 15 times
    the displacement densely measured (the recursion alone: 30 times, 0.56 against 0.018),
    and never below it."""
    from quatanim import posed

    rng = np.random.default_rng(11)
    skeleton = Skeleton(
        [
            Joint("root", None, np.zeros(3)),
            Joint("child", 0, np.array([0.0, 0.1, 0.0])),
            Joint("tip", 1, np.array([0.0, 1.0, 0.0])),
        ]
    )
    times = np.linspace(0.0, 1.0, 121)
    steps = rng.normal(scale=0.03, size=(times.size, 3))
    root = Rotation.from_rotvec(np.cumsum(steps, axis=0)).as_quat()
    child = Rotation.from_rotvec(np.cumsum(steps[::-1], axis=0)).as_quat()
    source = Clip(
        "a",
        [
            Track("root", "rotation", times, root, "LINEAR", node=0),
            Track("child", "rotation", times, child, "LINEAR", node=1),
        ],
    )
    hierarchy = compensate.Hierarchy.of(skeleton, source)
    root_out = _turned(root, rng, math.radians(10.0))
    output_root = source.tracks[0].with_keys(times, root_out)
    target = hierarchy.compensated(
        1, times, {0: source.tracks[0], 1: source.tracks[1]}, {0: output_root}
    )
    output = Clip("a", [output_root, source.tracks[1].with_keys(times, _turned(target, rng, 1e-3))])
    radius = np.array([0.0, 0.0, 0.2])
    dense = np.linspace(0.0, 1.0, 12001)
    a = kinematics.world_transforms(skeleton, source, dense)
    b = kinematics.world_transforms(skeleton, output, dense)
    truth = float(
        (
            np.linalg.norm(b.world_position - a.world_position, axis=-1)
            + 0.2 * np.linalg.norm(b.world_matrix - a.world_matrix, ord=2, axis=(2, 3))
        )[2].max()
    )
    cert = posed.certify(skeleton, source, output, radius, target=0.0, levels=0)
    assert truth <= cert.bound * (1 + 1e-9)
    assert cert.bound <= 15 * truth


@PROPERTY
@given(
    seed=st.integers(min_value=0, max_value=2**31 - 1),
    count=st.integers(min_value=2, max_value=4),
    error_deg=st.sampled_from([0.5, 5.0, 20.0]),
    scaled=st.booleans(),
    moving=st.booleans(),
)
def test_the_certificate_bounds_compensated_chains(seed, count, error_deg, scaled, moving):
    """Soundness of the posed certificate (with its second-order rate bound) on chains whose
    output rotations are off by up to `error_deg` and undone by their children, with
    scales (non-uniform where `scaled`) and moving translations: the displacement densely
    measured never exceeds the bound, with or without bisection."""
    from quatanim import posed

    rng = np.random.default_rng(seed)
    joints = [
        Joint(
            str(j),
            j - 1 if j else None,
            rng.normal(size=3),
            Rotation.random(random_state=rng).as_quat(),
            rng.uniform(0.6, 1.4, 3) if scaled else np.ones(3),
            node=j,
        )
        for j in range(count)
    ]
    skeleton = Skeleton(joints)
    times = np.cumsum(rng.uniform(0.01, 0.2, int(rng.integers(3, 12))))
    src = [
        Track(
            str(j),
            "rotation",
            times,
            Rotation.from_rotvec(
                np.cumsum(rng.normal(scale=0.3, size=(times.size, 3)), axis=0)
            ).as_quat(),
            "LINEAR",
            node=j,
        )
        for j in range(count)
    ]
    if moving:
        path = np.cumsum(rng.normal(scale=0.2, size=(times.size, 3)), axis=0)
        src.append(Track("1", "translation", times, path, "LINEAR", node=1))
    source = Clip("a", src)
    hierarchy = compensate.Hierarchy.of(skeleton, source)
    by_joint = {hierarchy.joint_of[i]: source.tracks[i] for i in hierarchy.joint_of}
    output: dict[int, Track | None] = {}
    for i in hierarchy.order():
        j = hierarchy.joint_of[i]
        stored = hierarchy.compensated(i, times, by_joint, output)
        off = math.radians(error_deg if j < count - 1 else 0.05) * rng.random()
        output[j] = source.tracks[i].with_keys(times, _turned(stored, rng, off))
    tracks = [t for t in output.values() if t is not None] + source.tracks[count:]
    out = Clip("a", tracks)
    radius = rng.uniform(0.0, 1.0, count)
    dense = np.linspace(times[0], times[-1], 4001)
    a = kinematics.world_transforms(skeleton, source, dense)
    b = kinematics.world_transforms(skeleton, out, dense)
    moved = np.linalg.norm(b.world_position - a.world_position, axis=-1) + radius[
        :, None
    ] * np.linalg.norm(b.world_matrix - a.world_matrix, ord=2, axis=(2, 3))
    truth = float(moved.max())
    for levels in (0, posed.MAX_LEVELS):
        cert = posed.certify(skeleton, source, out, radius, target=0.0, levels=levels)
        assert truth <= cert.bound * (1 + 1e-6) + 1e-12, (levels, truth, cert.bound)
