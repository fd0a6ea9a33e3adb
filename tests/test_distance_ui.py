"""The distance tolerance where users see it (issue #11): `validate --reference
--distance-tolerance`, `info`'s model size and reaches, `plot --compare --displacement`.

The figures are checked against independent evaluations (the resample's own --report, a
known rigid shift of the whole model, vertices posed here by hand)."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim import compare, quat
from quatanim.cli import main
from quatanim.errors import OptionError
from quatanim.io.gltf_doc import load_gltf
from quatanim.model import Clip
from quatanim.validate import ValidateOptions

from . import distance_fixtures
from .conftest import ASSETS, GLTF_ASSETS, SAMPLES

FOX = ASSETS / "Fox" / "Fox.glb"
#: Fox resampled within 0.1% of its size, and its --report (one per session).
fox_distance = distance_fixtures.fox_distance
CUBIC = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
BRAINSTEM = ASSETS / "BrainStem" / "BrainStem.threejs-reexport.glb"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def fox_coarse(tmp_path_factory) -> Path:
    """Fox resampled at 1° per channel: far beyond 0.1% of its size at the paws."""
    out = tmp_path_factory.mktemp("fox") / "coarse.glb"
    assert run("resample", FOX, "-o", out, "--tolerance", "1").exit_code == 0
    return out


def findings(result) -> list[dict]:
    return [f for file in json.loads(result.output)["files"] for f in file["findings"]]


def validate_json(*args):
    return run("validate", *args, "--format", "json")


# -- validate --reference ----------------------------------------------------------------
def test_certified_output_matches_the_resample_report(fox_distance):
    out, report = fox_distance
    result = validate_json(out, FOX, "--reference", FOX, "--distance-tolerance", "0.1%")
    assert result.exit_code == 0, result.output
    doc = json.loads(result.output)
    mine, itself = doc["files"]
    assert [f["code"] for f in mine["findings"]] == ["DISTANCE_CERTIFIED"] * 3
    assert mine["infos"] == 3 and mine["errors"] == 0
    for finding, row in zip(mine["findings"], report["distance"], strict=True):
        d = finding["distance"]
        assert list(d) == [
            "animation",
            "tolerance",
            "bound",
            "bound_kind",
            "proxy",
            "measured",
            "joint",
            "vertex",
            "time",
        ]
        # The same certificate as the resample's, on the file as written.
        assert d["animation"] == row["animation"]
        assert d["tolerance"] == pytest.approx(row["tolerance"], rel=1e-12)
        assert d["bound"] == pytest.approx(row["bound"], rel=1e-9)
        assert d["measured"] == pytest.approx(row["measured"], rel=1e-9)
        assert (d["joint"], d["vertex"]) == (row["joint"], row["vertex"])
        assert d["measured"] <= d["bound"] <= d["tolerance"]
        assert d["bound_kind"] == "rigorous" and d["proxy"] == 0.0
        assert finding["node"] == d["joint"] and finding["time"] == d["time"]
    walk = mine["findings"][1]
    d = walk["distance"]
    assert walk["pointer"] == "/animations/1"
    assert walk["message"] == (
        f"animation 'Walk': displacement <= {d['bound']:.4g} at every instant, measured "
        f"{d['measured']:.4g} at vertex {d['vertex']} of {d['joint']}, t={d['time']:.6g} s; "
        f"within the tolerance {d['tolerance']:.4g} (0.1% of the reference's size 175.6)"
    )
    # The reference against itself: nothing moves.
    assert [f["code"] for f in itself["findings"]] == ["DISTANCE_CERTIFIED"] * 3
    assert all(f["distance"]["bound"] == 0.0 for f in itself["findings"])
    assert itself["findings"][0]["message"] == (
        "animation 'Survey': displacement <= 0 at every instant, measured 0; within the "
        "tolerance 0.1756 (0.1% of the reference's size 175.6)"
    )


def test_exceeded_is_an_error_with_its_place(fox_coarse):
    result = validate_json(fox_coarse, "--reference", FOX, "--distance-tolerance", "0.5")
    assert result.exit_code == 1
    found = findings(result)
    assert [f["code"] for f in found] == ["DISTANCE_EXCEEDED"] * 3
    for f in found:
        d = f["distance"]
        assert f["severity"] == "error"
        assert d["tolerance"] == 0.5 and d["measured"] > 0.5 and d["bound"] >= d["measured"]
        assert f["message"] == (
            f"animation {d['animation']!r}: displacement measured {d['measured']:.4g} at "
            f"vertex {d['vertex']} of {d['joint']}, t={d['time']:.6g} s exceeds the "
            f"tolerance 0.5 (certified bound {d['bound']:.4g})"
        )
    text = run("validate", fox_coarse, "--reference", FOX, "--distance-tolerance", "0.5")
    assert text.exit_code == 1
    assert re.search(
        r"^  error   DISTANCE_EXCEEDED: animation 'Walk': displacement measured [0-9.]+ at "
        r"vertex \d+ of \w+, t=[0-9.]+ s exceeds the tolerance 0.5 \(certified bound [0-9.]+\) "
        r"\(/animations/1 \w+ t=[0-9.]+s\)$",
        text.output,
        re.M,
    ), text.output


def test_uncertified_between_the_measured_vertices_and_the_bound(fox_coarse):
    """A tolerance above every measured vertex but below the balls the certificate
    samples: not proved, an error (exit 1), told apart from an excess by its code."""
    ref = compare.read_model(str(FOX))
    other = compare.read_model(str(fox_coarse))
    walk = compare.compare_clips(ref.skeleton, ref.bodies, ref.clips[1], other.clips[1], 1e9)
    assert walk.measured < walk.ball <= walk.bound
    tol = 0.5 * (walk.measured + walk.ball)
    result = validate_json(
        fox_coarse,
        "--reference",
        FOX,
        "--distance-tolerance",
        repr(tol),
        "--ignore",
        "DISTANCE_EXCEEDED",
    )
    assert result.exit_code == 1
    (found,) = [f for f in findings(result) if f["distance"]["animation"] == "Walk"]
    d = found["distance"]
    assert found["code"] == "DISTANCE_UNCERTIFIED" and found["severity"] == "error"
    assert d["measured"] <= tol < d["bound"]
    assert found["message"] == (
        f"animation 'Walk': certified bound {d['bound']:.4g} is above the tolerance "
        f"{tol:.4g}, measured {d['measured']:.4g} at vertex {d['vertex']} of {d['joint']}, "
        f"t={d['time']:.6g} s: not proved within the tolerance"
    )


def _fox_copy(tmp_path: Path, name: str, change) -> Path:
    doc = load_gltf(FOX)
    change(doc.json)
    path = tmp_path / name
    doc.save(str(path))
    return path


def test_a_moved_rest_pose_is_measured(tmp_path: Path):
    """The root node (not animated) rests 1 unit higher: every point moves by exactly 1."""

    def lift(js):
        js["nodes"][0]["translation"] = [0.0, 1.0, 0.0]

    lifted = _fox_copy(tmp_path, "lifted.glb", lift)
    result = validate_json(lifted, "--reference", FOX, "--distance-tolerance", "0.25")
    assert result.exit_code == 1
    for f in findings(result):
        assert f["code"] == "DISTANCE_EXCEEDED"
        assert f["distance"]["measured"] == pytest.approx(1.0, rel=1e-9)
        assert f["distance"]["bound"] == pytest.approx(1.0, rel=3e-6)
    # Within a tolerance of 1.01 it is certified.
    assert validate_json(lifted, "--reference", FOX, "--distance-tolerance", "1.01").exit_code == 0


def test_reference_mismatch(tmp_path: Path, fox_distance):
    def rename(js):
        js["nodes"][5]["name"] = "renamed"

    renamed = _fox_copy(tmp_path, "renamed.glb", rename)
    result = validate_json(renamed, "--reference", FOX, "--distance-tolerance", "0.1%")
    assert result.exit_code == 1
    (found,) = findings(result)
    assert found["code"] == "REFERENCE_MISMATCH" and found["pointer"] == "/nodes"
    name = load_gltf(FOX).json["nodes"][5]["name"]
    assert found["message"] == (
        f"the node hierarchy differs from the reference {FOX}'s: node 5 is named 'renamed' "
        f"here and {name!r} in the reference"
    )
    other = validate_json(
        fox_distance[0],
        "--reference",
        ASSETS / "CesiumMan" / "CesiumMan.glb",
        "--distance-tolerance",
        "0.1%",
    )
    (found,) = findings(other)
    assert found["code"] == "REFERENCE_MISMATCH"
    assert found["message"].endswith(": 26 nodes here and 22 in the reference")

    def drop_survey(js):
        del js["animations"][0]

    fewer = _fox_copy(tmp_path, "fewer.glb", drop_survey)
    result = validate_json(fewer, "--reference", FOX, "--distance-tolerance", "0.1%")
    assert result.exit_code == 1
    found = findings(result)
    assert [f["code"] for f in found] == ["REFERENCE_MISMATCH"] + ["DISTANCE_CERTIFIED"] * 2
    assert found[0]["message"] == f"animation 'Survey' of the reference is not here ({FOX})"
    # By name: Walk is the input's animation 0 and the reference's 1.
    assert [f["distance"]["animation"] for f in found[1:]] == ["Walk", "Run"]
    assert [f["pointer"] for f in found[1:]] == ["/animations/0", "/animations/1"]
    # The reverse: an animation the reference does not have.
    reverse = validate_json(FOX, "--reference", fewer, "--distance-tolerance", "0.1%")
    assert findings(reverse)[0]["message"] == (
        f"animation 'Survey' is not in the reference ({fewer})"
    )


def test_curved_tracks_are_compared_through_proxies(tmp_path: Path):
    """InterpolationTest's CUBICSPLINE channels, resampled onto a 30 fps LINEAR grid: the
    bound includes the proxies' part, and says so."""
    out = tmp_path / "it.glb"
    assert run("resample", CUBIC, "-o", out, "--fps", "30").exit_code == 0
    result = validate_json(out, "--reference", CUBIC, "--distance-tolerance", "0.05")
    by_name = {f["distance"]["animation"]: f for f in findings(result)}
    cubic = by_name["CubicSpline Rotation"]
    d = cubic["distance"]
    assert d["bound_kind"] == "proxy" and 0 < d["proxy"] < 0.01 * 0.05
    assert d["measured"] <= d["bound"] <= 0.05
    assert cubic["code"] == "DISTANCE_CERTIFIED"
    assert cubic["message"].endswith(
        f"; the bound includes a proxy part of {d['proxy']:.3g} (1 CUBICSPLINE or non-unit "
        "rotation channel(s) compared through dense piecewise-linear proxies)"
    )
    assert by_name["Linear Rotation"]["distance"]["bound_kind"] == "rigorous"
    # Untouched curved channels (the same in both files) add no proxy part at the root.
    itself = validate_json(CUBIC, "--reference", CUBIC, "--distance-tolerance", "0.05")
    assert itself.exit_code == 0
    assert all(f["distance"]["bound"] == 0.0 for f in findings(itself))


def test_a_proxied_comparison_within_the_tolerance_passes_however_close():
    """Keys off unit length are compared through proxies, whose part adds to the posed
    certificate's bound: the certificate refines until the sum fits, so a file that can be
    certified within the tolerance is, at every tolerance from just above what the sampled
    displacement and the proxies' part allow (refining only to the tolerance itself left
    such files failing by the proxies' share, as decoded meshopt keys are)."""
    ref = compare.read_model(str(ASSETS / "CesiumMan" / "CesiumMan.glb"))
    clip = ref.clips[0]
    rng = np.random.default_rng(5)
    tracks = []
    for track in clip.tracks:
        if track.path == "rotation":
            moved = quat.normalize(track.values + rng.normal(0.0, 2e-4, track.values.shape))
            # Lengths off unit by up to 1e-4, varying from key to key: compared by proxies.
            lengths = 1.0 + 1e-4 * rng.uniform(-1.0, 1.0, (len(moved), 1))
            track = track.with_keys(track.times, moved * lengths)
        tracks.append(track)
    other = Clip(clip.name, tracks, clip.source_index)
    loose = compare.compare_clips(ref.skeleton, ref.bodies, clip, other, 1.0)
    assert loose.proxy > 0 and loose.bound_kind == "proxy"
    prox = compare.proxied(ref.skeleton, ref.bodies, clip, other, loose.ball)
    moves = ref.bodies.moves
    # No bound can be below the sampled displacement plus the proxies' part.
    floor = float(np.max((loose.ball * (1 + prox.relative) + prox.margin)[moves]))
    for step in range(1, 13):
        target = floor * (1.0 + 5e-4 * step)
        got = compare.compare_clips(ref.skeleton, ref.bodies, clip, other, target)
        assert got.measured <= got.bound <= target, step


CUBIC_SCALE_CSV = (
    "time,target,interpolation,sx,sy,sz,in_sx,in_sy,in_sz,out_sx,out_sy,out_sz,tx,ty,tz\n"
    + "".join(
        f"{t},A,CUBICSPLINE,{{{k}}},1,1,0,0,0,0,0,0,,,\n" for k, t in enumerate((0, 0.5, 1.5, 2))
    )
    + "0,B,LINEAR,,,,,,,,,,0,1,0\n1,B,LINEAR,,,,,,,,,,1,1,0\n2.5,B,LINEAR,,,,,,,,,,2.5,1,0\n"
)


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(
    "sx", [(0, 0, 0, 0), (1, 0.5, 0, 0.5)], ids=["constant-zero", "through-zero"]
)
def test_cubicspline_scale_of_zero_is_certified_without_nan(tmp_path: Path, sx):
    """A CUBICSPLINE scale at 0 (constant, zero tangents; or passing through 0) makes a
    chain singular: its condition number is infinite, and the proxies' estimated part was
    0 · ∞ = NaN (RuntimeWarning 'invalid value'), a bound that compared false with the
    tolerance and so passed for certified ('displacement <= nan'). A part that vanishes
    (an exact proxy, a body that does not move) is 0."""
    src = tmp_path / "scale.csv"
    src.write_text(CUBIC_SCALE_CSV.format(*sx))
    itself = validate_json(src, "--reference", src, "--distance-tolerance", "1%")
    assert itself.exit_code == 0, itself.output
    (found,) = [f for f in findings(itself) if f["code"].startswith("DISTANCE")]
    assert found["code"] == "DISTANCE_CERTIFIED" and found["distance"]["bound"] == 0.0
    out = tmp_path / "out.glb"
    result = run("resample", src, "-o", out, "--distance-tolerance", "1%")
    assert result.exit_code == 0 and "nan" not in result.output, result.output
    checked = validate_json(out, "--reference", src, "--distance-tolerance", "1%")
    assert checked.exit_code == 0, checked.output
    (found,) = [f for f in findings(checked) if f["code"].startswith("DISTANCE")]
    assert found["code"] == "DISTANCE_CERTIFIED"
    assert 0 <= found["distance"]["bound"] <= 0.01


def test_a_nan_bound_is_not_certified():
    """Belt and braces: a bound that is no number proves nothing."""
    from quatanim.validate import Reference, _verdict

    comparison = compare.Comparison(
        animation="a",
        index=0,
        tolerance=1.0,
        bound=float("nan"),
        measured=0.0,
        joint="j",
        vertex=None,
        time=0.0,
        ball=0.0,
    )
    reference = Reference(compare.read_model(str(FOX)), 1.0, None)
    assert _verdict(comparison, reference)[0] == "DISTANCE_UNCERTIFIED"


def test_bvh_and_csv_against_a_reference(tmp_path: Path):
    bvh = ASSETS / "bvh" / "rigify_6ch.bvh"
    out = tmp_path / "rigify.bvh"
    assert run("resample", bvh, "-o", out, "--distance-tolerance", "0.5%").exit_code == 0
    result = validate_json(out, "--reference", bvh, "--distance-tolerance", "0.5%")
    assert result.exit_code == 0, result.output
    assert {f["code"] for f in findings(result) if f["code"].startswith("DIST")} == {
        "DISTANCE_CERTIFIED"
    }
    csv = SAMPLES / "walk.csv"
    copy = tmp_path / "walk.csv"
    shutil.copy(csv, copy)
    result = validate_json(
        copy,
        "--reference",
        csv,
        "--distance-tolerance",
        "0.01",
        "--order",
        "zxy",
        "--shell-distance",
        "0.1",
    )
    assert result.exit_code == 0, result.output
    assert {f["code"] for f in findings(result) if f["code"].startswith("DIST")} == {
        "DISTANCE_CERTIFIED"
    }


def test_reference_usage_errors(tmp_path: Path):
    cases = {
        ("--reference", FOX): "--reference needs --distance-tolerance (how far the posed "
        "model may move)",
        ("--distance-tolerance", "0.1%"): "--distance-tolerance needs --reference (the file "
        "to measure against)",
        ("--reference", FOX, "--distance-tolerance", "1", "--shell-distance", "x"): (
            "--shell-distance 'x': expected a length (scene units) or a percentage like '0.1%'"
        ),
        ("--reference", FOX, "--distance-tolerance", "-1"): "--distance-tolerance '-1': "
        "expected > 0",
        ("--shell-distance", "1"): "--shell-distance needs --reference and --distance-tolerance",
    }
    for args, message in cases.items():
        result = run("validate", FOX, *args)
        assert result.exit_code == 2, args
        assert f"Error: {message}\n" in result.output, result.output
    missing = tmp_path / "missing.glb"
    result = run("validate", FOX, "--reference", missing, "--distance-tolerance", "1")
    assert result.exit_code == 2
    assert result.output.startswith(f"Error: {missing}")
    # The library enforces the same rules.
    with pytest.raises(OptionError, match="--reference needs --distance-tolerance"):
        ValidateOptions(reference=str(FOX))


def test_relative_tolerance_needs_a_model_size(tmp_path: Path):
    flat = tmp_path / "flat.csv"
    flat.write_text("time,target,qx,qy,qz,qw\n0,a,0,0,0,1\n1,a,0,0.7071068,0,0.7071068\n")
    result = run("validate", flat, "--reference", flat, "--distance-tolerance", "1%")
    assert result.exit_code == 2
    assert result.output == (
        f"Error: {flat}: --distance-tolerance '1%' is a share of the model's size, and this "
        "file's model has no size (no mesh, joints all at one point); expected a distance in "
        "scene units\n"
    )


def test_reference_report_is_deterministic(fox_coarse):
    args = (fox_coarse, "--reference", FOX, "--distance-tolerance", "0.1%")
    assert validate_json(*args).output == validate_json(*args).output


# -- info: the model's size and each joint's reach ------------------------------------------
def test_info_model_json_on_fox():
    result = run("info", FOX, "--json")
    assert result.exit_code == 0
    model = json.loads(result.output)["model"]
    assert list(json.loads(result.output)) == [
        "file",
        "format",
        "animation_bytes",
        "animations",
        "model",
    ]
    assert list(model) == ["size", "size_from", "shell", "joints", "morphs"]
    assert model["size_from"] == "meshes" and model["morphs"] == []
    # Independent: Fox rests in its bind pose, so the skinned vertices are the POSITION
    # accessor's, whose min/max the file states.
    doc = load_gltf(FOX)
    acc = doc.json["accessors"][doc.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    assert model["size"] == pytest.approx(
        float(np.linalg.norm(np.subtract(acc["max"], acc["min"]))), rel=1e-6
    )
    assert model["shell"] == pytest.approx(0.01 * model["size"], rel=1e-12)
    joints = model["joints"]
    assert len(joints) == len(doc.json["nodes"])
    assert list(joints[0]) == ["index", "node", "name", "parent", "body", "radius", "reach"]
    assert [j["index"] for j in joints] == list(range(len(joints)))
    by_name = {j["name"]: j for j in joints}
    assert by_name["fox"]["body"] == "none"  # the skinned mesh's node moves nothing
    assert by_name["root"]["body"] == "shell" and by_name["root"]["parent"] is None
    head = by_name["b_Head_05"]
    assert head["body"] == "skin" and joints[head["parent"]]["name"] == "b_Neck_04"
    # A leaf's reach is its body's radius: the farthest vertex it weighs, IBM · v.
    skin = doc.json["skins"][0]
    k = [doc.json["nodes"][n].get("name") for n in skin["joints"]].index("b_Head_05")
    prim = doc.json["meshes"][0]["primitives"][0]["attributes"]
    pos = doc.read_accessor(prim["POSITION"])
    js, ws = doc.read_accessor(prim["JOINTS_0"]), doc.read_accessor(prim["WEIGHTS_0"])
    ibm = doc.read_accessor(skin["inverseBindMatrices"]).reshape(-1, 4, 4)[k].T
    weighed = pos[np.any((js == k) & (ws > 0), axis=1)]
    u = weighed @ ibm[:3, :3].T + ibm[:3, 3]
    assert head["radius"] == pytest.approx(float(np.linalg.norm(u, axis=1).max()), rel=1e-9)
    assert head["reach"] == pytest.approx(head["radius"], rel=1e-9)
    assert all(j["reach"] >= j["radius"] - 1e-9 for j in joints)


def test_info_model_text_on_fox():
    text = run("info", FOX).output
    lines = text.splitlines()
    start = lines.index(
        "model: size 175.6 (the diagonal of the meshes' bounding box in the rest pose), "
        "shell points at 1.756 (1% of the size)"
    )
    assert re.fullmatch(r"node  joint +body   radius  reach", lines[start + 1])
    assert re.fullmatch(r"  #0  root +shell   1\.756  124\.7", lines[start + 3])
    assert re.fullmatch(r"  #2    _rootJoint +shell .*", lines[start + 4])
    assert re.fullmatch(r"  #8 {16}b_Head_05 +skin +31\.27 +31\.27", lines[start + 10])


def test_info_shows_what_morph_weights_move():
    """AnimatedMorphCube's node (scaled by 100) drives two targets: a unit of one weight
    moves a vertex by the node's scale times the longest displacement of a target."""
    path = ASSETS / "AnimatedMorphCube" / "glTF" / "AnimatedMorphCube.gltf"
    model = json.loads(run("info", path, "--json").output)["model"]
    (morph,) = model["morphs"]
    doc = load_gltf(path)
    prim = doc.json["meshes"][0]["primitives"][0]
    longest = max(
        float(np.linalg.norm(doc.read_accessor(t["POSITION"]), axis=1).max())
        for t in prim["targets"]
    )
    scale = max(doc.json["nodes"][0].get("scale", [1, 1, 1]))
    assert (morph["node"], morph["targets"]) == (0, len(prim["targets"]))
    assert morph["moves"] == pytest.approx(scale * longest, rel=1e-9)
    text = run("info", path).output.splitlines()
    moves = f"{scale * longest:.4g}"
    line = f"morph targets: #0 drives 2 (a unit of one weight moves a point up to {moves})"
    assert line in text


def test_info_model_without_geometry():
    bvh = run("info", ASSETS / "bvh" / "rigify_6ch.bvh", "--json")
    model = json.loads(bvh.output)["model"]
    assert model["size_from"] == "joints"
    assert {j["body"] for j in model["joints"]} == {"shell"}
    assert all(j["radius"] == model["shell"] and j["node"] is None for j in model["joints"])
    csv = json.loads(run("info", SAMPLES / "arm.csv", "--json").output)["model"]
    assert csv["size_from"] == "joints" and all(j["parent"] is None for j in csv["joints"])


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=lambda p: p.name)
def test_info_model_on_every_asset(path: Path):
    result = run("info", path, "--json")
    assert result.exit_code == 0
    assert "no model figures" not in result.output
    model = json.loads(result.output[result.output.index("{") :])["model"]
    assert model["size"] > 0
    assert all(j["reach"] >= 0 and np.isfinite(j["reach"]) for j in model["joints"])


@pytest.mark.gltf_invalid_ok
def test_info_model_unreadable_is_a_warning(tmp_path: Path):
    def break_positions(js):
        js["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = 999

    broken = _fox_copy(tmp_path, "broken.glb", break_positions)
    result = run("info", broken, "--json")
    assert result.exit_code == 0
    assert (
        f"warning: {broken}: /meshes/0/primitives/0/attributes/POSITION: no model figures "
        "(size, reaches): " in result.output
    )
    assert json.loads(result.output[result.output.index("{") :])["model"] is None


@pytest.mark.gltf_invalid_ok
def test_info_model_of_a_zero_rotation_key_says_which(tmp_path: Path):
    """A rotation key of zero length poses nothing: the warning names its channel and key
    (it said 'ValueError: Found non-finite quaternions', after a numpy RuntimeWarning)."""
    doc = load_gltf(FOX)
    sampler = doc.json["animations"][0]["samplers"][0]
    values = np.array(doc.read_accessor(sampler["output"]))
    assert values.shape[1] == 4
    from quatanim.io.gltf_write import BinaryWriter

    values[2] = 0.0
    writer = BinaryWriter(doc)
    sampler["output"] = writer.add_accessor(values.astype(np.float32), "VEC4")
    writer.finish()
    broken = tmp_path / "zero.glb"
    doc.save(str(broken))
    result = run("info", broken)
    assert result.exit_code == 0
    (line,) = [x for x in result.output.splitlines() if "no model figures" in x]
    assert line.startswith(f"warning: {broken}: /animations/0/channels/")
    assert "key 2 at" in line and "zero length" in line
    assert "RuntimeWarning" not in result.output and "ValueError" not in result.output


# -- plot --compare --displacement ---------------------------------------------------------
def test_displacement_curve_is_posed_measure(fox_coarse):
    """The plot's vectorized evaluation equals `posed.measure` (a loop over times and
    vertices) at every time, and the ball bound is above it."""
    from quatanim import posed

    ref = compare.read_model(str(FOX))
    other = compare.read_model(str(fox_coarse))
    times = np.linspace(0.0, ref.clips[1].duration, 37)
    measured, ball = compare.displacement_curve(
        ref.skeleton, ref.bodies, ref.clips[1], other.clips[1], times
    )
    expected = [
        posed.measure(ref.skeleton, ref.bodies, ref.clips[1], other.clips[1], np.array([t]))[0]
        for t in times
    ]
    np.testing.assert_allclose(measured, expected, rtol=1e-12, atol=1e-12)
    assert np.all(ball >= measured - 1e-9) and measured.max() > 0.5
    assert compare.point_count(ref.bodies) == 1728 + 7 * 3  # Fox: one skin, 3 shell nodes


def test_plot_displacement_svg_is_deterministic(tmp_path: Path, fox_coarse):
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    for out in (a, b):
        result = run(
            "plot",
            FOX,
            "--compare",
            fox_coarse,
            "--displacement",
            "--distance-tolerance",
            "0.1%",
            "--animation",
            "Walk",
            "--channel",
            "b_Head_05",
            "-o",
            out,
        )
        assert result.exit_code == 0, result.output
    text = a.read_text()
    assert a.read_bytes() == b.read_bytes()
    assert "posed model: displacement vs coarse.glb" in text
    assert "tolerance 0.1756" in text
    assert "measured: largest displacement of the model" in text and "ball bound per joint" in text
    png = tmp_path / "fox.png"
    result = run(
        "plot", FOX, "--compare", fox_coarse, "--displacement", "--channel", "b_Hip_01", "-o", png
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "fox-Run.png",
        "fox-Survey.png",
        "fox-Walk.png",
    ]


def test_plot_displacement_usage(tmp_path: Path):
    out = tmp_path / "x.png"
    result = run("plot", FOX, "--displacement", "-o", out)
    assert result.exit_code == 2
    assert "Error: --displacement needs --compare (the file to measure against)" in result.output
    for flag in ("--distance-tolerance", "--shell-distance"):
        result = run("plot", FOX, "--compare", FOX, flag, "1", "-o", out)
        assert result.exit_code == 2 and f"Error: {flag} needs --displacement" in result.output
    result = run(
        "plot", FOX, "--compare", FOX, "--displacement", "--distance-tolerance", "abc", "-o", out
    )
    assert result.exit_code == 2
    assert "--distance-tolerance 'abc': expected a length" in result.output
    man = ASSETS / "CesiumMan" / "CesiumMan.glb"
    result = run("plot", FOX, "--compare", man, "--displacement", "-o", out)
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {man}: --displacement poses both files on {FOX}'s model, and their node "
        "hierarchies differ: 22 nodes here and 26 in the reference\n"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.gltf_baseline(ASSETS / "CesiumMan" / "CesiumMan.glb")
def test_each_allocation_is_certified_once(tmp_path: Path, monkeypatch):
    """The budget searches meet the same rungs at neighbouring budgets (they are discrete):
    each allocation is certified on the posed model once, and the report counts the
    certifications made."""
    from quatanim import distance, posed

    allocations: list[tuple[int, ...]] = []
    allocate = distance._allocate

    def recording(*args, **kwargs):
        rungs = allocate(*args, **kwargs)
        if rungs is not None:
            allocations.append(tuple(rungs))
        return rungs

    calls = []
    certify = posed.certify

    def counting(*args, **kwargs):
        calls.append(1)
        return certify(*args, **kwargs)

    monkeypatch.setattr(distance, "_allocate", recording)
    monkeypatch.setattr(posed, "certify", counting)
    out, report = tmp_path / "out.glb", tmp_path / "report.json"
    source = ASSETS / "CesiumMan" / "CesiumMan.glb"
    # (at 0.05% of the size the searches of this file meet some rungs twice)
    args = ["resample", source, "-o", out, "--distance-tolerance", "0.05%", "--report", report]
    done = run(*args)
    assert done.exit_code == 0, done.output
    assert len(allocations) > len(set(allocations))  # the search met some rungs twice
    assert len(calls) == len(set(allocations))
    (animation,) = json.loads(report.read_text())["distance"]
    assert animation["certifications"] == len(calls)


@pytest.mark.parametrize(
    "timing", [["--speed", "1.25"], ["--offset", "0.25"], ["--duration", "3"]], ids=str
)
def test_retime_within_a_distance_certifies_step_channels(tmp_path: Path, timing: list):
    """Retimed key times are what glTF stores (float32) before the distance certificate
    compares the output with the retimed source: a STEP channel's jump no longer sits 40 ns
    apart in the two (the bound was the whole step, 4 units, at exit 0)."""
    out, report = tmp_path / "out.glb", tmp_path / "report.json"
    args = ["retime", CUBIC, "-o", out, *timing, "--distance-tolerance", "0.05%"]
    done = run(*args, "--report", report)
    assert done.exit_code == 0, done.output
    rows = json.loads(report.read_text())["distance"]
    assert any(r["animation"].startswith("Step") for r in rows)
    assert all(r["bound"] <= r["tolerance"] for r in rows), [
        (r["animation"], r["bound"]) for r in rows
    ]


def test_a_distance_the_tightest_placement_cannot_certify_is_said(tmp_path: Path):
    """Below what a curved source's proxy can certify (1e-7 on InterpolationTest's splines),
    each animation whose bound stays above D gets a warning with its bound, the same as the
    report's; the others none."""
    out, report = tmp_path / "out.glb", tmp_path / "r.json"
    done = run("resample", CUBIC, "-o", out, "--distance-tolerance", "1e-7", "--report", report)
    assert done.exit_code == 0, done.output
    rows = json.loads(report.read_text())["distance"]
    over = [r for r in rows if r["bound"] > r["tolerance"]]
    assert over and len(over) < len(rows)
    said = [line for line in done.output.splitlines() if "certified displacement bound" in line]
    assert len(said) == len(over)
    for r in over:
        assert any(
            f"{r['animation']}: the certified displacement bound {r['bound']:.4g}" in line
            for line in said
        )


def test_validate_against_the_bvh_a_gltf_was_made_from(tmp_path: Path):
    """`resample walk.bvh -o out.glb --distance-tolerance D` then `validate out.glb
    --reference walk.bvh --distance-tolerance D`: the glTF has one node more than the BVH has
    joints (the stick figure's), which is no mismatch; a joint missing still is."""
    src = ASSETS / "bvh" / "mocapbank.bvh"
    out = tmp_path / "out.glb"
    assert run("resample", src, "-o", out, "--distance-tolerance", "0.002").exit_code == 0
    args = ["validate", out, "--reference", src, "--distance-tolerance", "0.002"]
    checked = run(*args, "--format", "json")
    assert checked.exit_code == 0, checked.output
    assert "DISTANCE_CERTIFIED" in {f["code"] for f in findings(checked)}
    doc = load_gltf(out)
    joint = next(
        n for n in doc.json["nodes"] if n.get("name") not in (None, "") and "mesh" not in n
    )
    joint["name"] = "renamed"
    broken = tmp_path / "broken.gltf"
    doc.save(str(broken))
    bad = run(
        "validate", broken, "--reference", src, "--distance-tolerance", "0.002", "--format", "json"
    )
    assert bad.exit_code == 1
    assert "REFERENCE_MISMATCH" in {f["code"] for f in findings(bad)}


@pytest.mark.parametrize("ext", [".glb", ".bvh"])
def test_validate_against_a_multi_root_bvh_with_spaced_names(tmp_path: Path, ext: str):
    """A BVH with two ROOTs and joint names with spaces ('Bip01 L Thigh'): its glTF puts
    both roots under one identity node, its BVH writes 'Bip01_L_Thigh'; neither is a
    mismatch, and the measured displacement is the real one (a joint left at rest would
    move the feet by tens of units)."""
    src = ASSETS / "bvh" / "synthetic_multiroot.bvh"
    out = tmp_path / f"out{ext}"
    assert run("resample", src, "-o", out, "--distance-tolerance", "0.1%").exit_code == 0
    checked = validate_json(out, "--reference", src, "--distance-tolerance", "0.1%")
    assert checked.exit_code == 0, checked.output
    (certified,) = [f for f in findings(checked) if f["code"].startswith("DIST")]
    assert certified["code"] == "DISTANCE_CERTIFIED"
    copy = tmp_path / f"copy{ext}"
    assert run("convert", src, "-o", copy).exit_code == 0
    # (float32 storage in glTF moves points by about 1e-6 of the model size)
    exact = validate_json(copy, "--reference", src, "--distance-tolerance", "0.0002%")
    assert exact.exit_code == 0, exact.output


def test_a_multi_root_wrapper_that_moves_the_model_is_a_mismatch(tmp_path: Path):
    src = ASSETS / "bvh" / "synthetic_multiroot.bvh"
    out = tmp_path / "out.glb"
    assert run("convert", src, "-o", out).exit_code == 0
    doc = load_gltf(out)
    wrapper = next(n for n in doc.json["nodes"] if n.get("name") == "synthetic_multiroot")
    wrapper["translation"] = [0.0, 5.0, 0.0]
    moved = tmp_path / "moved.gltf"
    doc.save(str(moved))
    bad = validate_json(moved, "--reference", src, "--distance-tolerance", "1e-6")
    assert bad.exit_code == 1
    assert "REFERENCE_MISMATCH" in {f["code"] for f in findings(bad)}


def test_validate_a_bvh_written_from_a_gltf_against_it(tmp_path: Path):
    """`convert Fox.glb -o walk.bvh --animation Walk`, then `validate walk.bvh --reference
    Fox.glb --animation Walk`: the BVH lacks the glTF's wrapper roots and mesh node, and
    writes its two toe leaves as End Sites; all match, and the End Sites keep the
    reference's rest rotation (a BVH End Site has none)."""
    out = tmp_path / "walk.bvh"
    assert run("convert", FOX, "-o", out, "--animation", "Walk").exit_code == 0
    args = [out, "--reference", FOX, "--distance-tolerance", "0.001%"]
    checked = validate_json(*args, "--animation", "Walk")
    assert checked.exit_code == 0, checked.output
    assert "DISTANCE_CERTIFIED" in {f["code"] for f in findings(checked)}
    # Without --animation the BVH's one animation is paired by index (with 'Survey').
    unpaired = validate_json(*args)
    assert unpaired.exit_code == 1
    codes = [f["code"] for f in findings(unpaired)]
    assert codes.count("REFERENCE_MISMATCH") == 2 and "DISTANCE_EXCEEDED" in codes
    unknown = validate_json(*args, "--animation", "Nope")
    assert unknown.exit_code == 1
    (said,) = [f for f in findings(unknown) if f["code"] == "REFERENCE_MISMATCH"]
    assert "the reference has no animation 'Nope'" in said["message"]
    usage = run("validate", out, "--animation", "Walk")
    assert usage.exit_code == 2
    assert "--animation needs --reference" in usage.output


def _joint(name: str, parent: int | None, offset=(0.0, 0.0, 0.0), **kw):
    from quatanim.model import Joint

    return Joint(name, parent, np.array(offset, dtype=float), **kw)


def test_match_by_name_pairs_end_sites_and_refuses_a_missing_inner_joint():
    from quatanim.model import Skeleton

    gltf = Skeleton(
        [
            _joint("root", None),  # identity wrapper: may be missing
            _joint("hips", 0, (0, 1, 0)),
            _joint("toe", 1, (0, -1, 0.5)),  # a leaf: pairs with the End Site
        ]
    )
    bvh = Skeleton(
        [_joint("hips", None, (0, 1, 0)), _joint("hips_end", 0, (0, -1, 0.5), end_site=True)]
    )
    mapping, problems = compare.match_hierarchy(gltf, bvh)
    assert problems == [] and mapping == [-1, 0, 1]
    moved = Skeleton(
        [_joint("hips", None, (0, 1, 0)), _joint("hips_end", 0, (0, -2, 0.5), end_site=True)]
    )
    assert compare.match_hierarchy(gltf, moved)[1] == []  # the toe is then a lone leaf
    inner = Skeleton(
        [
            _joint("hips", None, (0, 1, 0)),
            _joint("spine", 0, (0, 1, 0)),
            _joint("head", 1, (0, 1, 0)),
        ]
    )
    no_spine = Skeleton([_joint("hips", None, (0, 1, 0)), _joint("head", 0, (0, 1, 0))])
    assert compare.match_hierarchy(inner, no_spine)[1] == [
        "node 'spine' of the reference is not here"
    ]
    assert compare.match_hierarchy(no_spine, inner)[1] == ["node 'spine' is not in the reference"]


def test_a_csv_against_the_gltf_made_from_it(tmp_path: Path):
    """`convert walk.csv -o walk.glb` places its targets side by side (a CSV gives no rest
    pose): `validate walk.csv --reference walk.glb` (and the reverse) compares the motion,
    not those placements (it measured 12.5 at 0.1% of 13.6)."""
    csv = SAMPLES / "walk.csv"
    glb = tmp_path / "walk.glb"
    assert run("convert", csv, "-o", glb, "--order", "zxy").exit_code == 0
    forward = validate_json(
        csv, "--reference", glb, "--order", "zxy", "--distance-tolerance", "0.1%"
    )
    assert forward.exit_code == 0, forward.output
    assert "DISTANCE_CERTIFIED" in {f["code"] for f in findings(forward)}
    args = ["--order", "zxy", "--distance-tolerance", "0.001", "--shell-distance", "0.01"]
    back = validate_json(glb, "--reference", csv, *args)
    assert back.exit_code == 0, back.output
    assert "DISTANCE_CERTIFIED" in {f["code"] for f in findings(back)}
    # A model without size has no default shell distance: without one a CSV reference
    # would measure no rotation at all, and anything would pass.
    bent = tmp_path / "bent.glb"
    assert run("resample", csv, "-o", bent, "--order", "zxy", "--tolerance", "45").exit_code == 0
    plain = run(
        "validate", bent, "--reference", csv, "--order", "zxy", "--distance-tolerance", "0.001"
    )
    assert plain.exit_code == 2
    assert "expected --shell-distance in scene units" in plain.output
    measured = validate_json(bent, "--reference", csv, *args)
    assert measured.exit_code == 1
    assert "DISTANCE_EXCEEDED" in {f["code"] for f in findings(measured)}


@pytest.mark.gltf_baseline(ASSETS / "CesiumMan" / "CesiumMan.glb")
def test_validates_bound_is_asked_of_the_settled_output_and_a_refusal_falls_back(
    tmp_path: Path, monkeypatch
):
    """With --compress, the bound `validate --reference` certifies is asked only of the
    output a budget search settles on (it costs as much as the certificate); where it
    refuses that one, the search falls back to the next largest budget that passed, and
    what is written passes both."""
    from quatanim import pipeline

    check = pipeline.DistanceContext._check
    calls: list[float] = []

    def refusing_first(self, source, stored):
        bound = check(self, source, stored)
        calls.append(bound)
        return 2 * self.distance if len(calls) == 2 else bound

    source = ASSETS / "CesiumMan" / "CesiumMan.glb"
    outputs = {}
    for name in ("plain", "refused"):
        if name == "refused":
            monkeypatch.setattr(pipeline.DistanceContext, "_check", refusing_first)
        out, report = tmp_path / f"{name}.glb", tmp_path / f"{name}.json"
        args = ["resample", source, "-o", out, "--distance-tolerance", "0.1%"]
        done = run(*args, "--compress", "meshopt", "--report", report)
        assert done.exit_code == 0, done.output
        outputs[name] = json.loads(report.read_text())
    # Two searches (per channel, then every key), one check each, plus a retry for the
    # every-key search, whose first is refused.
    assert len(calls) == 3
    plain, refused = outputs["plain"], outputs["refused"]
    for report in (plain, refused):
        (row,) = report["distance"]
        assert row["bound"] <= row["tolerance"]
    # The fallback is a tighter budget, which stores more bytes.
    assert refused["distance"][0]["budget"] < plain["distance"][0]["budget"]
    assert refused["animation_bytes"]["out"] > plain["animation_bytes"]["out"]
