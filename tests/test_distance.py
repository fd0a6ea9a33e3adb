"""A real client checks the distance tolerance: three.js's SkinnedMesh (GLTFLoader,
AnimationMixer, CPU skinning by `tools/three_skin.mjs`) poses Fox and its
`--distance-tolerance 0.1%` output, and

(a) its skinned vertex positions are quatanim's linear blend skinning
    (`quatanim.posed.skin_positions`) to float32 precision, on three's own bone matrices
    at every time, and on quatanim's forward kinematics (`quatanim.kinematics`) at the
    source's key times, where no interpolation is involved: the model quatanim certifies
    is the model a viewer shows. Between keys, three's poses differ from slerp by its
    interpolation: `Quaternion.slerpFlat` normalizes a lerp for steps under 3.62°
    (dot >= 0.9995), at most θ³/249 rad for a step of θ rad, 1.0e-6 rad, per joint;
    that is bounded here too.
(b) the largest displacement between the two files' vertices as three.js computes them,
    over dense times, is within the certified bound of the resample's --report, and within
    the tolerance; and it reaches the report's measured value (the measurement is real).
"""

from __future__ import annotations

import base64
import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim import compare, kinematics, posed
from quatanim.cli import main

from . import distance_fixtures
from .conftest import ROOT

FOX = distance_fixtures.FOX
fox_distance = distance_fixtures.fox_distance
SCRIPT = ROOT / "tools" / "three_skin.mjs"
#: Dense times: this many per second over each animation, plus every key of both files and
#: the midpoint of every output key interval (where a resampled curve strays most).
RATE = 60


def three_poses(
    path, clip: str | None, times: np.ndarray
) -> tuple[dict, np.ndarray, np.ndarray]:
    """three.js's skinned mesh, world positions of its vertices (len(times), n, 3) and world
    matrices of its bones (len(times), bones, 4, 4) at `times`, playing animation `clip`
    (None: the file's one animation, named or not)."""
    node = shutil.which("node")
    if node is None or not (ROOT / "node_modules" / "three").is_dir():
        pytest.fail("three.js is not installed: run `make install`")
    request = json.dumps(
        {"times": [float(t) for t in times], **({"clips": [clip]} if clip is not None else {})}
    )
    proc = subprocess.run(
        [node, str(SCRIPT), str(path)],
        input=request,
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    doc = json.loads(proc.stdout)
    (mesh,) = doc["meshes"]
    (played,) = doc["clips"]
    assert clip is None or played["name"] == clip
    positions = [
        np.frombuffer(base64.b64decode(p["positions"]), "<f8").reshape(-1, 3)
        for p in played["poses"]
    ]
    bones = [
        np.frombuffer(base64.b64decode(p["bones"]), "<f8").reshape(-1, 4, 4).transpose(0, 2, 1)
        for p in played["poses"]
    ]
    return mesh, np.stack(positions), np.stack(bones)


def quatanim_positions(model: compare.Model, clip, times: np.ndarray) -> np.ndarray:
    """quatanim's posed vertices: forward kinematics, then linear blend skinning."""
    pose = kinematics.world_transforms(model.skeleton, clip, times)
    (skin,) = model.bodies.skinned
    return np.stack(
        [
            posed.skin_positions(skin, pose.world_position[:, m], pose.world_matrix[:, m])
            for m in range(times.size)
        ]
    )


def skinned_on(model: compare.Model, mesh: dict, bones: np.ndarray) -> np.ndarray:
    """quatanim's linear blend skinning on three.js's bone world matrices (m, bones, 4, 4)."""
    (skin,) = model.bodies.skinned
    joint_of = {j.node: i for i, j in enumerate(model.skeleton.joints)}
    count = len(model.skeleton.joints)
    out = []
    for frame in bones:
        position = np.zeros((count, 3))
        linear = np.tile(np.eye(3), (count, 1, 1))
        for node, matrix in zip(mesh["bones"], frame, strict=True):
            position[joint_of[node]] = matrix[:3, 3]
            linear[joint_of[node]] = matrix[:3, :3]
        out.append(posed.skin_positions(skin, position, linear))
    return np.stack(out)


#: three's nlerp for steps under 2·acos(0.9995) = 3.62°: at most θ³/249 rad from slerp.
NLERP_RAD = math.radians(3.624) ** 3 / 249.0


def dense_times(source, output, extra: float) -> np.ndarray:
    start = min(float(t.times[0]) for t in source.tracks)
    end = max(float(t.times[-1]) for t in source.tracks)
    keys = posed.key_times([output])
    mids = 0.5 * (keys[1:] + keys[:-1])
    keys = np.concatenate([keys, posed.key_times([source])])
    grid = np.linspace(start, end, int(np.ceil((end - start) * RATE)) + 1)
    return np.unique(np.concatenate([grid, keys, mids, [extra]]))


def test_three_skins_as_quatanim_and_stays_within_the_certified_bound(fox_distance):
    out, report = fox_distance
    source = compare.read_model(str(FOX))
    output = compare.read_model(str(out))
    assert [c.name for c in output.clips] == [r["animation"] for r in report["distance"]]
    reach = compare.reaches(source)
    # Every joint's rotation off slerp by NLERP_RAD moves a point by at most that times
    # its reach: summed over the joints, a bound on three's poses off quatanim's.
    nlerp = NLERP_RAD * float(reach.sum())
    for row, src_clip, out_clip in zip(report["distance"], source.clips, output.clips, strict=True):
        times = dense_times(src_clip, out_clip, row["time"])
        mesh, three_src, bones_src = three_poses(FOX, row["animation"], times)
        assert (mesh["node"], mesh["primitive"], mesh["vertices"]) == (1, 0, 1728)
        _, three_out, bones_out = three_poses(out, row["animation"], times)
        extent = float(np.abs(three_src).max())
        float32 = 4 * float(np.finfo(np.float32).eps) * extent
        # (a) The skinning: three's vertices are quatanim's LBS of three's bones, both
        # files, every time; and at the source's keys, quatanim's own poses.
        for three, bones in ((three_src, bones_src), (three_out, bones_out)):
            lbs = float(np.abs(three - skinned_on(source, mesh, bones)).max())
            assert lbs <= float32, (row["animation"], lbs)
        keys = posed.key_times([src_clip])
        at_keys = np.isin(times, keys)
        assert at_keys.sum() == keys.size
        ours = quatanim_positions(source, src_clip, times)
        exact = float(np.abs(three_src[at_keys] - ours[at_keys]).max())
        assert exact <= float32, (row["animation"], exact)
        for three, clip in ((three_src, src_clip), (three_out, out_clip)):
            between = float(np.abs(three - quatanim_positions(source, clip, times)).max())
            assert between <= nlerp + float32, (row["animation"], between, nlerp)
        # (b) What three.js shows moves no more than certified, and no more than D.
        moved = np.linalg.norm(three_out - three_src, axis=-1)
        worst = float(moved.max())
        assert worst <= row["bound"] <= row["tolerance"], row["animation"]
        # The report's measured vertex, at its time, is what three.js shows there.
        at = int(np.flatnonzero(times == row["time"])[0])
        assert moved[at, row["vertex"]] == pytest.approx(row["measured"], abs=nlerp + float32)
        assert worst >= row["measured"] - nlerp - float32


def test_distance_report_is_strict_json_when_no_budget_certifies():
    """Where even the tightest rungs do not certify the budget is infinite: the report says
    null (strict JSON parsers reject Infinity)."""
    from quatanim.distance import DistanceReport

    report = DistanceReport("a", 0.1, 100.0, 1.0, math.inf, 0.2, 0.15, "hips", 0.5, None)
    text = json.dumps(report.as_dict(), allow_nan=False)
    assert json.loads(text)["budget"] is None
    finite = DistanceReport("a", 0.1, 100.0, 1.0, 0.25, 0.09, 0.08, "hips", 0.5, None)
    assert finite.as_dict()["budget"] == 0.25


@pytest.mark.parametrize("compress", [None, "meshopt"])
def test_three_shows_morphed_skin_within_the_certified_bound(tmp_path, compress):
    """A skinned mesh whose animation also drives morph weights: the weights get the
    tolerance the distance allows them, and what three.js shows (morph targets, then
    skinning) moves no more than the certified bound, which the weights' error fills."""
    model = distance_fixtures.skinned_morph_model(tmp_path / "morph.glb")
    out, report_path = tmp_path / "out.glb", tmp_path / "out.json"
    args = [model, "-o", out, "--distance-tolerance", "0.1%", "--report", report_path]
    args += ["--compress", compress] if compress else []
    result = CliRunner().invoke(main, ["resample", *map(str, args)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    report = json.loads(report_path.read_text())
    (row,) = report["distance"]
    (weights,) = [c for c in report["channels"] if c["path"] == "weights"]
    assert weights["keys_after"] < weights["keys_before"] // 2  # placed by the distance
    (driver,) = [j for j in row["joints"] if j["weights"] is not None]
    assert driver["node"] == 1  # the node whose weights drive the mesh
    source = compare.read_model(str(model))
    output = compare.read_model(str(out))
    times = dense_times(source.clips[0], output.clips[0], row["time"])
    mesh, three_src, _ = three_poses(model, "Bend", times)
    assert (mesh["node"], mesh["vertices"]) == (1, 96)
    _, three_out, _ = three_poses(out, "Bend", times)
    moved = np.linalg.norm(three_out - three_src, axis=-1)
    float32 = 4 * float(np.finfo(np.float32).eps) * float(np.abs(three_src).max())
    assert float(moved.max()) <= row["bound"] + float32
    assert row["bound"] <= row["tolerance"]
    # The measurement is real, and most of the budget is spent (on the weights: the
    # rotations keep their three keys).
    at = int(np.flatnonzero(times == row["time"])[0])
    assert moved[at, row["vertex"]] == pytest.approx(row["measured"], abs=float32)
    assert float(moved.max()) >= 0.5 * row["tolerance"]
