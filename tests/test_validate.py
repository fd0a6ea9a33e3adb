"""`quatanim validate`: every code triggered by a crafted input (and absent on clean input),
the three output formats parsed back, exit codes, and the documented registry."""

from __future__ import annotations

import copy
import json
import re
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim.cli import main
from quatanim.validate import REGISTRY

from .conftest import ASSETS, GLTF_ASSETS, ROOT

HERE = Path(__file__).resolve().parent


def run(*args):
    return CliRunner().invoke(main, ["validate", *[str(a) for a in args]], catch_exceptions=False)


def corpus():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "make_corpus", HERE / "malformed" / "make_corpus.py"
    )
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_gltf(tmp_path: Path, change=None, *, times=None, quats=None, name="a.gltf") -> Path:
    """The corpus' small valid glTF (3 rotation keys), optionally modified."""
    c = corpus()
    doc, data = c.base_document()
    if times is not None or quats is not None:
        t = np.asarray(times if times is not None else [0.0, 0.5, 1.0], dtype=np.float32)
        q = np.asarray(
            quats
            if quats is not None
            else [[0, 0, 0, 1], [0, 0.7071068, 0, 0.7071068], [0, 1, 0, 0]],
            dtype=np.float32,
        )
        data = t.tobytes() + q.tobytes()
        doc["buffers"][0]["byteLength"] = len(data)
        doc["bufferViews"][0]["byteLength"] = 4 * len(t)
        doc["bufferViews"][1].update(byteOffset=4 * len(t), byteLength=16 * len(q))
        doc["accessors"][0].update(count=len(t), min=[float(t.min())], max=[float(t.max())])
        doc["accessors"][1]["count"] = len(q)
    if change:
        change(doc)
    path = tmp_path / name
    path.write_bytes(c.embedded(doc, data))
    return path


def codes(result) -> list[str]:
    return [f["code"] for f in json.loads(result.output)["files"][0]["findings"]]


def test_clean_file_passes(tmp_path: Path):
    path = write_gltf(tmp_path)
    result = run(path)
    assert result.exit_code == 0
    assert result.output == f"{path}: ok\n1 files: 0 errors, 0 warnings, 0 infos\n"


GLTF_CASES = {
    "QUAT_NON_UNIT": dict(quats=[[0, 0, 0, 1], [0, 0.8, 0, 0.7], [0, 1, 0, 0]]),
    "QUAT_ZERO": dict(quats=[[0, 0, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0]]),
    "SIGN_FLIP": dict(quats=[[0, 0, 0, 1], [0, -0.7071068, 0, -0.7071068], [0, 1, 0, 0]]),
    "STEP_180": dict(times=[0, 1], quats=[[0, 0, 0, 1], [0, 1, 0, 0]]),
    "TIME_NEGATIVE": dict(times=[-0.5, 0.5, 1.0]),
    "TIME_NOT_INCREASING": dict(times=[0.0, 0.5, 0.5]),
    "VALUE_NOT_FINITE": dict(quats=[[0, 0, 0, 1], [np.nan, 0, 0, 1], [0, 1, 0, 0]]),
    "CONSTANT_TRACK": dict(quats=[[0, 0.6, 0, 0.8]] * 3),
    "NO_EFFECT_TRACK": dict(quats=[[0, 0, 0, 1]] * 3),
    "INPUT_WITHOUT_BOUNDS": dict(change=lambda d: d["accessors"][0].pop("min")),
    "OUTPUT_COUNT_MISMATCH": dict(change=lambda d: d["accessors"][1].update(count=2)),
    "OUTPUT_TYPE_INVALID": dict(change=lambda d: d["accessors"][1].update(type="VEC3", count=4)),
    "TARGET_NODE_MISSING": dict(
        change=lambda d: d["animations"][0]["channels"][0]["target"].update(node=9)
    ),
    "SAMPLER_MISSING": dict(change=lambda d: d["animations"][0]["channels"][0].update(sampler=4)),
    "DUPLICATE_TARGET": dict(
        change=lambda d: d["animations"][0]["channels"].append(
            copy.deepcopy(d["animations"][0]["channels"][0])
        )
    ),
    "ACCESSOR_INVALID": dict(change=lambda d: d["animations"][0]["samplers"][0].update(output=7)),
    "TARGET_NODE_MATRIX": dict(
        change=lambda d: d["nodes"][0].update(
            matrix=[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]
        )
    ),
    "ACCESSOR_STRIDED": dict(change=lambda d: d["bufferViews"][1].update(byteStride=16)),
    "TARGET_PATH_INVALID": dict(
        change=lambda d: d["animations"][0]["channels"][0]["target"].update(path="color")
    ),
    # 4 weights per key (the 3 keys' 12 floats) on a node without a mesh, or with a mesh of 3
    # morph targets.
    "WEIGHTS_WITHOUT_MORPHS": dict(change=lambda d: _as_weights(d, targets=0)),
    "WEIGHTS_COUNT_MISMATCH": dict(change=lambda d: _as_weights(d, targets=3)),
}


def _as_weights(doc: dict, targets: int) -> None:
    doc["animations"][0]["channels"][0]["target"]["path"] = "weights"
    doc["accessors"][1].update(type="SCALAR", count=12)
    if targets:
        doc["meshes"] = [{"primitives": [{"attributes": {}, "targets": [{}] * targets}]}]
        doc["nodes"][0]["mesh"] = 0


@pytest.mark.gltf_invalid_ok
@pytest.mark.parametrize("code", sorted(GLTF_CASES))
def test_each_gltf_code(tmp_path: Path, code: str):
    path = write_gltf(tmp_path, **GLTF_CASES[code])
    result = run(path, "--format", "json")
    found = codes(result)
    assert code in found, found
    severity = REGISTRY[code].severity
    assert result.exit_code == (1 if severity == "error" else 0)
    finding = next(
        f for f in json.loads(result.output)["files"][0]["findings"] if f["code"] == code
    )
    assert finding["pointer"].startswith("/animations/0")
    assert finding["severity"] == severity
    # The same check stays quiet on the clean file.
    clean = run(write_gltf(tmp_path, name="clean.gltf"), "--format", "json")
    assert code not in codes(clean)


def test_angular_speed_and_loop(tmp_path: Path):
    path = write_gltf(tmp_path)  # 90° in 0.5 s = 180 deg/s
    assert "ANGULAR_SPEED" in codes(run(path, "--format", "json", "--max-angular-speed", "100"))
    assert "ANGULAR_SPEED" not in codes(run(path, "--format", "json", "--max-angular-speed", "200"))
    assert "LOOP_SEAM" in codes(run(path, "--format", "json", "--loop"))
    assert "LOOP_SEAM" not in codes(run(path, "--format", "json"))
    strict = run(path, "--loop", "--strict")
    assert strict.exit_code == 1 and "warning LOOP_SEAM" in strict.output


def test_unit_tolerance_option(tmp_path: Path):
    q = [[0, 0, 0, 1], [0, 0.7072, 0, 0.7071068], [0, 1, 0, 0]]  # | |q| - 1 | = 6.6e-5
    path = write_gltf(tmp_path, quats=q)
    assert "QUAT_NON_UNIT" not in codes(run(path, "--format", "json"))
    assert "QUAT_NON_UNIT" in codes(run(path, "--format", "json", "--unit-tolerance", "1e-6"))


CSV_CASES = {
    "TIME_NOT_INCREASING": "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0,1\n0.5,0,0,0,1\n",
    "TIME_NEGATIVE": "time,qx,qy,qz,qw\n-1,0,0,0,1\n",
    "TIME_DUPLICATE_FLOAT32": "time,qx,qy,qz,qw\n1,0,0,0,1\n1.00000001,0,0,0,1\n",
    "VALUE_NOT_FINITE": "time,rx,ry,rz\n0,nan,0,0\n",
    "QUAT_ZERO": "time,qx,qy,qz,qw\n0,0,0,0,0\n",
    "GIMBAL_PROXIMITY": "time,rx,ry,rz\n0,10,0,0\n1,89.5,20,30\n",
    "SIGN_FLIP": "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.1,-0.99\n",
    "CONSTANT_TRACK": "time,tx,ty,tz\n0,1,2,3\n1,1,2,3\n",
    "NO_EFFECT_TRACK": "time,sx,sy,sz\n0,1,1,1\n1,1,1,1\n",
}


@pytest.mark.parametrize("code", sorted(CSV_CASES))
def test_each_csv_code(tmp_path: Path, code: str):
    path = tmp_path / "keys.csv"
    path.write_text(CSV_CASES[code])
    result = run(
        path, "--format", "json", "--order", "zxy" if code == "GIMBAL_PROXIMITY" else "xyz"
    )
    found = json.loads(result.output)["files"][0]["findings"]
    match = [f for f in found if f["code"] == code]
    assert match, found
    assert isinstance(match[0]["line"], int) and match[0]["line"] >= 2


def test_csv_sign_flip_reported_before_fixing(tmp_path: Path):
    """The reader sign-fixes quaternions; validate must still see the flip in the file."""
    path = tmp_path / "keys.csv"
    path.write_text(CSV_CASES["SIGN_FLIP"])
    finding = next(
        f
        for f in json.loads(run(path, "--format", "json").output)["files"][0]["findings"]
        if f["code"] == "SIGN_FLIP"
    )
    assert finding["line"] == 3 and finding["time"] == 1.0


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_csv_cubicspline_through_zero_length_is_measured_not_a_crash(tmp_path: Path):
    """Checked as written (before sign fixing), CUBICSPLINE keys q and -q with zero
    tangents pass through zero length halfway: the angular speed there is infinite (it was
    a ValueError traceback, 'Found zero norm quaternions'). What sign fixing writes is a
    constant rotation, so only --max-angular-speed speaks of it."""
    path = tmp_path / "keys.csv"
    path.write_text(
        "time,interpolation,qx,qy,qz,qw,in_qx,in_qy,in_qz,in_qw,out_qx,out_qy,out_qz,out_qw\n"
        "0,CUBICSPLINE,0,0,0,1,0,0,0,0,0,0,0,0\n1,CUBICSPLINE,0,0,0,-1,0,0,0,0,0,0,0,0\n"
    )
    result = run(path, "--max-angular-speed", "720", "--format", "json")
    assert result.exit_code == 0, result.output
    found = {f["code"]: f for f in json.loads(result.output)["files"][0]["findings"]}
    assert found["ANGULAR_SPEED"]["message"].startswith("inf deg/s between keys 0 and 1")
    assert run(path).exit_code == 0


@pytest.mark.gltf_invalid_ok
def test_unreadable_file_exit_2(tmp_path: Path):
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"nope")
    good = write_gltf(tmp_path)
    result = run(good, bad)
    assert result.exit_code == 2
    assert f"{bad}: 1 errors, 0 warnings, 0 infos" in result.output
    assert "FILE_UNREADABLE" in result.output


def test_json_format_is_deterministic_and_complete(tmp_path: Path):
    for name in ("Fox/Fox.glb", "AnimatedCube/AnimatedCube.gltf"):
        dest = tmp_path / Path(name).name
        shutil.copy(ASSETS / name, dest)
        if dest.suffix == ".gltf":
            for extra in (ASSETS / name).parent.iterdir():
                shutil.copy(extra, tmp_path / extra.name)
    first = run(tmp_path, "--format", "json")
    second = run(tmp_path, "--format", "json")
    assert first.output == second.output
    doc = json.loads(first.output)
    assert list(doc) == ["validator", "summary", "files"]
    assert list(doc["summary"]) == ["files", "errors", "warnings", "infos", "unreadable"]
    assert [Path(f["file"]).name for f in doc["files"]] == ["AnimatedCube.gltf", "Fox.glb"]
    cube = doc["files"][0]
    assert {f["code"] for f in cube["findings"]} >= {"SIGN_FLIP", "STEP_180"}
    for f in cube["findings"]:
        assert list(f)[:3] == ["code", "severity", "message"]
    assert first.exit_code == 0  # warnings only


@pytest.mark.gltf_invalid_ok  # (one file has a zero rotation key, on purpose)
def test_junit_format_is_well_formed(tmp_path: Path):
    """Failures are what fails the exit code: errors, and warnings with --strict (CI
    reports were red on warnings while the job passed); other findings go to system-out."""
    cube = ASSETS / "AnimatedCube" / "AnimatedCube.gltf"
    result = run(cube, write_gltf(tmp_path), "--format", "junit")
    assert result.exit_code == 0
    root = ET.fromstring(result.output)
    cases = root.findall(".//testcase")
    assert len(cases) == 2
    assert root.get("failures") == "0" and root.get("errors") == "0"
    assert cases[0].findall("failure") == []
    assert "SIGN_FLIP" in cases[0].find("system-out").text
    strict = run(cube, write_gltf(tmp_path), "--format", "junit", "--strict")
    assert strict.exit_code == 1
    root = ET.fromstring(strict.output)
    cases = root.findall(".//testcase")
    assert {f.get("type") for f in cases[0].findall("failure")} == {"SIGN_FLIP", "STEP_180"}
    assert cases[1].findall("failure") == [] and root.get("failures") == "1"
    broken = write_gltf(tmp_path, quats=[[0, 0, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0]], name="z.gltf")
    root = ET.fromstring(run(broken, tmp_path / "missing.glb", "--format", "junit").output)
    assert root.get("failures") == "1" and root.get("errors") == "1"


def test_junit_holds_names_xml_cannot(tmp_path: Path):
    """A control character in a node name (XML 1.0 cannot hold it, even escaped) is written
    as \\xNN, so the report still parses."""
    src = tmp_path / "ctl.csv"
    src.write_text("time,target,qx,qy,qz,qw\n0,A\x01B,0,0,0,1\n1,A\x01B,0,0,0,-1\n")
    result = run(src, "--format", "junit", "--strict")
    root = ET.fromstring(result.output)
    (failure,) = root.findall(".//failure")
    assert "A\\x01B" in failure.get("message")


def test_ignore_and_unknown_codes(tmp_path: Path):
    cube = ASSETS / "AnimatedCube" / "AnimatedCube.gltf"
    result = run(cube, "--format", "json", "--ignore", "SIGN_FLIP,STEP_180", "--strict")
    assert codes(result) == [] and result.exit_code == 0
    bad = run(cube, "--ignore", "NOT_A_CODE")
    assert bad.exit_code == 2 and "unknown code NOT_A_CODE" in bad.output


@pytest.mark.parametrize("path", GLTF_ASSETS, ids=lambda p: p.name)
def test_every_asset_validates_without_crashing(path: Path):
    result = run(path, "--format", "json")
    assert result.exit_code in (0, 1)
    json.loads(result.output)


def test_registry_is_documented():
    """docs/VALIDATION.md lists exactly the registry's codes, with their severities."""
    text = (ROOT / "docs" / "VALIDATION.md").read_text()
    rows = dict(re.findall(r"^\| `([A-Z0-9_]+)` \| (error|warning|info) \|", text, re.M))
    assert rows == {code: t.severity for code, t in REGISTRY.items()}


@pytest.mark.gltf_baseline(ASSETS / "Fox" / "Fox.glb")
def test_flips_of_quaternion_filtered_keys_are_the_filters(tmp_path: Path):
    """meshopt's QUATERNION filter keeps no sign: Fox compressed (by quatanim, as gltfpack
    would) decodes to keys that flip where their largest component changes. Those flips are
    SIGN_FLIP_FILTERED (info), so `--strict` passes on such output; the same keys stored as
    float32 are still SIGN_FLIP (warning)."""
    from quatanim import quat
    from quatanim.io.gltf_doc import load_gltf
    from quatanim.io.gltf_read import read_clips

    packed = tmp_path / "packed.glb"
    done = CliRunner().invoke(
        main,
        [
            "resample",
            str(ASSETS / "Fox" / "Fox.glb"),
            "-o",
            str(packed),
            "--tolerance",
            "0.1",
            "--compress",
            "meshopt",
        ],
        catch_exceptions=False,
    )
    assert done.exit_code == 0, done.output
    flipped = [
        t
        for clip in read_clips(load_gltf(packed))
        for t in clip.tracks
        if t.path == "rotation" and np.any(quat.dot(t.values[1:], t.values[:-1]) < 0)
    ]
    assert flipped  # the decoded keys do flip
    result = run(packed, "--format", "json", "--strict")
    assert result.exit_code == 0, result.output
    codes = [f["code"] for file in json.loads(result.output)["files"] for f in file["findings"]]
    assert "SIGN_FLIP" not in codes
    assert codes.count("SIGN_FLIP_FILTERED") == len(flipped)
    # The same decoded keys as float32 (in a CSV) are a warning again.
    track = flipped[0]
    csv = tmp_path / "keys.csv"
    keys = zip(track.times, track.values, strict=True)
    rows = [",".join(repr(float(v)) for v in (t, *q)) for t, q in keys]
    csv.write_text("time,qx,qy,qz,qw\n" + "\n".join(rows) + "\n")
    plain = run(csv, "--format", "json")
    assert "SIGN_FLIP" in [
        f["code"] for file in json.loads(plain.output)["files"] for f in file["findings"]
    ]


@pytest.mark.gltf_invalid_ok
@pytest.mark.parametrize(
    "command",
    [
        ["convert"],
        ["retime", "--speed", "2", "--start", "0.25"],
        ["resample", "--tolerance", "0.1"],
    ],
    ids=lambda c: c[0],
)
@pytest.mark.parametrize("ext", [".glb", ".bvh", ".csv"])
def test_every_command_refuses_a_zero_rotation_key(tmp_path: Path, command: list, ext: str):
    """A zero quaternion is no rotation: every command that writes keys refuses it with the
    channel's place and the key, and writes nothing (convert and retime used to write NaN)."""
    src = write_gltf(tmp_path, quats=[[0, 0, 0, 1], [0, 0, 0, 0], [0, 1, 0, 0]])
    out = tmp_path / f"out{ext}"
    result = CliRunner().invoke(
        main, [command[0], str(src), "-o", str(out), *command[1:]], catch_exceptions=False
    )
    assert result.exit_code == 1, result.output
    assert "/animations/0/channels/0" in result.output
    assert "key 1 at 0.5 s has zero length or is not finite" in result.output
    assert not out.exists()


def test_a_tiny_compressed_stream_stored_plain_keeps_its_keys_on_one_hemisphere(tmp_path: Path):
    """A meshopt stream smaller as it decodes is stored as a plain view of normalized shorts,
    which can keep a sign: the keys stay sign-continuous there (the filter's own signs made
    spin.csv flip at 1.97 s), so `validate --strict` passes; the rotations are the same."""
    from quatanim import quat
    from quatanim.io.gltf_doc import load_gltf
    from quatanim.io.gltf_read import read_clips

    out = tmp_path / "spin.glb"
    args = ["resample", str(ROOT / "samples" / "spin.csv"), "--input-fps", "24", "-o", str(out)]
    done = CliRunner().invoke(main, [*args, "--compress", "meshopt"], catch_exceptions=False)
    assert done.exit_code == 0, done.output
    doc = load_gltf(out)
    assert any(
        "EXT_meshopt_compression" not in view.get("extensions", {})
        for view in doc.json["bufferViews"]
    )
    for clip in read_clips(doc):
        for track in clip.tracks:
            if track.path == "rotation":
                assert np.all(quat.dot(track.values[1:], track.values[:-1]) >= 0)
    assert run(out, "--strict").exit_code == 0


@pytest.mark.gltf_invalid_ok  # (the Khronos validator cannot load an unknown required one)
def test_an_unknown_required_extension_is_a_warning(tmp_path: Path):
    """A loader must not pretend to understand a required extension: quatanim goes on
    (the data may be plain), says so in validate and in every command that reads it."""
    path = write_gltf(tmp_path, change=lambda d: d.update(extensionsRequired=["ACME_sauce"]))
    result = run(path, "--format", "json")
    (finding,) = json.loads(result.output)["files"][0]["findings"]
    assert finding["code"] == "EXTENSION_UNKNOWN" and finding["severity"] == "warning"
    assert finding["pointer"] == "/extensionsRequired/0" and "ACME_sauce" in finding["message"]
    assert result.exit_code == 0
    converted = CliRunner().invoke(main, ["convert", str(path), "-o", str(tmp_path / "o.glb")])
    assert converted.exit_code == 0
    assert f"warning: {path}: /extensionsRequired/0: ACME_sauce is required" in converted.output
    known = write_gltf(
        tmp_path,
        change=lambda d: d.update(extensionsRequired=["KHR_mesh_quantization"]),
        name="k.gltf",
    )
    assert "EXTENSION_UNKNOWN" not in codes(run(known, "--format", "json"))


@pytest.mark.parametrize(
    "component, scale, dtype", [(5121, 255, np.uint8), (5123, 65535, np.uint16)]
)
def test_unsigned_normalized_rotations_are_valid(tmp_path: Path, component, scale, dtype):
    """glTF 2.0 (3.11) allows rotations as unsigned byte or short normalized, as the
    Khronos validator does (run on the file after the test): no OUTPUT_TYPE_INVALID (it
    said "expected ... normalized integer" of a normalized unsigned byte)."""
    c = corpus()
    doc, data = c.base_document()
    t = np.array([0.0, 0.5, 1.0], dtype=np.float32)
    q = np.array([[0, 0, 0, 1], [0, 0, 0.38268343, 0.9238795], [0, 0, 0.70710677, 0.70710677]])
    codes_ = np.round(q * scale).astype(dtype)
    data = t.tobytes() + codes_.tobytes()
    data += b"\0" * (-len(data) % 4)
    doc["buffers"][0]["byteLength"] = len(data)
    doc["bufferViews"][1].update(byteOffset=12, byteLength=codes_.nbytes)
    doc["accessors"][1].update(componentType=component, normalized=True)
    path = tmp_path / "u.gltf"
    path.write_bytes(c.embedded(doc, data))
    result = run(path, "--strict")
    assert result.exit_code == 0, result.output
    assert result.output == f"{path}: ok\n1 files: 0 errors, 0 warnings, 0 infos\n"


@pytest.mark.parametrize(
    "quats, code",
    [
        ([[0, 0, 0, 1], [0, -0.7071068, 0, -0.7071068], [0, 1, 0, 0]], "SIGN_FLIP"),
        ([[0, 0, 0, 1], [0, 0, 0, 1], [0, 1, 0, 0]], "STEP_180"),
    ],
)
def test_a_step_rotation_is_not_warned_of_signs_or_half_turns(tmp_path: Path, quats, code):
    """STEP holds each key and blends none: a sign flip or a 180° step between its keys
    changes nothing a player shows, so --strict passes; the same keys LINEAR still warn."""
    step = write_gltf(
        tmp_path,
        lambda d: d["animations"][0]["samplers"][0].update(interpolation="STEP"),
        quats=quats,
        name="step.gltf",
    )
    assert run(step, "--strict").exit_code == 0
    linear = write_gltf(tmp_path, quats=quats, name="linear.gltf")
    result = run(linear, "--format", "json")
    assert code in codes(result)


@pytest.mark.gltf_baseline(ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf")
def test_a_filtered_cubic_rotation_flip_is_a_warning(tmp_path: Path):
    """gltf-transform's meshopt QUATERNION filter drops the signs of a CUBICSPLINE
    rotation's values (not of its tangents): the Hermite of the stored components turns
    the long way in every player, so it is SIGN_FLIP, not the info SIGN_FLIP_FILTERED that
    LINEAR keys get (slerp takes the short arc whatever the signs)."""
    import subprocess

    from quatanim.io.gltf_doc import load_gltf

    gltf_transform = ROOT / "node_modules" / ".bin" / "gltf-transform"
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    path = tmp_path / "filtered.glb"
    subprocess.run(
        [str(gltf_transform), "meshopt", str(src), str(path)], check=True, capture_output=True
    )
    result = run(path, "--format", "json")
    findings = json.loads(result.output)["files"][0]["findings"]
    animations = load_gltf(path).json["animations"]
    cubic = {
        f"/animations/{a}/samplers/{i}/output"
        for a, anim in enumerate(animations)
        for i, sampler in enumerate(anim["samplers"])
        if sampler.get("interpolation") == "CUBICSPLINE"
    }
    flips = [(f["code"], f["pointer"] in cubic) for f in findings if "SIGN_FLIP" in f["code"]]
    assert ("SIGN_FLIP", True) in flips
    assert ("SIGN_FLIP_FILTERED", True) not in flips


def _as_pointer(doc: dict) -> None:
    """The corpus file's rotation channel as a KHR_animation_pointer channel to the same
    node's rotation."""
    channel = doc["animations"][0]["channels"][0]
    node = channel["target"]["node"]
    channel["target"] = {
        "path": "pointer",
        "extensions": {"KHR_animation_pointer": {"pointer": f"/nodes/{node}/rotation"}},
    }
    doc["extensionsUsed"] = ["KHR_animation_pointer"]


@pytest.mark.parametrize(
    "quats, code",
    [
        ([[0, 0, 0, 1], [0, 0.8, 0, 0.7], [0, 1, 0, 0]], "QUAT_NON_UNIT"),
        ([[0, 0, 0, 1], [0, -0.7071068, 0, -0.7071068], [0, 1, 0, 0]], "SIGN_FLIP"),
    ],
)
def test_a_rotation_animated_through_a_pointer_is_checked(tmp_path: Path, quats, code):
    """KHR_animation_pointer to /nodes/N/rotation: the rotation key rules hold as on a node
    channel (a non-unit key or a sign flip there passed unseen), at the sampler's output."""
    path = write_gltf(tmp_path, _as_pointer, quats=quats)
    result = run(path, "--format", "json")
    findings = json.loads(result.output)["files"][0]["findings"]
    found = [f for f in findings if f["code"] == code]
    assert found and found[0]["pointer"] == "/animations/0/samplers/0/output"
    assert found[0]["node"].endswith("/rotation")
    clean = write_gltf(tmp_path, _as_pointer, name="clean.gltf")
    assert run(clean, "--strict").exit_code == 0


@pytest.mark.gltf_invalid_ok
def test_an_unreadable_pointer_sampler_is_one_finding(tmp_path: Path):
    """A KHR_animation_pointer channel whose sampler output does not exist: one error at
    that sampler's output, not silence."""

    def broken(doc: dict) -> None:
        _as_pointer(doc)
        doc["animations"][0]["samplers"][0]["output"] = 9

    path = write_gltf(tmp_path, broken)
    result = run(path, "--format", "json")
    assert result.exit_code == 1
    findings = json.loads(result.output)["files"][0]["findings"]
    errors = [f for f in findings if f["severity"] == "error"]
    assert len(errors) == 1, findings
    assert errors[0]["pointer"] == "/animations/0/samplers/0/output"


@pytest.mark.gltf_invalid_ok
@pytest.mark.parametrize(
    ("bound", "value", "khronos"),
    [("max", 1.5, "ACCESSOR_MAX_MISMATCH"), ("min", -0.25, "ACCESSOR_MIN_MISMATCH")],
)
def test_input_bounds_that_are_not_the_key_times(tmp_path, gltf_validator, bound, value, khronos):
    def change(doc):
        doc["accessors"][0][bound] = [value]

    path = write_gltf(tmp_path, change)
    result = run(path, "--format", "json")
    assert result.exit_code == 1
    (finding,) = json.loads(result.output)["files"][0]["findings"]
    assert finding["code"] == "INPUT_BOUNDS_MISMATCH"
    assert finding["severity"] == "error"
    assert finding["pointer"] == "/animations/0/samplers/0/input"
    assert f"declares {bound} {value!r}" in finding["message"]
    # The Khronos validator rejects the same file for the same reason.
    assert khronos in {m["code"] for m in gltf_validator.report(path)["messages"]}


def test_input_bounds_are_compared_as_the_float32_they_store(tmp_path):
    # 1/3 s stored as float32; the bound written with fewer digits rounds to the same float.
    t = [0.0, 1 / 3]

    def change(doc):
        doc["accessors"][0]["max"] = [0.33333334]

    path = write_gltf(tmp_path, change, times=t, quats=[[0, 0, 0, 1], [0, 0.5, 0, 0.8660254]])
    assert run(path).exit_code == 0


@pytest.mark.gltf_invalid_ok
def test_an_animation_without_channels_or_samplers(tmp_path, gltf_validator):
    def change(doc):
        doc["animations"].append({"name": "empty", "channels": [], "samplers": []})

    path = write_gltf(tmp_path, change)
    result = run(path, "--format", "json")
    assert result.exit_code == 1
    found = [(f["code"], f["pointer"]) for f in json.loads(result.output)["files"][0]["findings"]]
    assert found == [
        ("ANIMATION_EMPTY", "/animations/1/channels"),
        ("ANIMATION_EMPTY", "/animations/1/samplers"),
    ]
    khronos = [
        (m["code"], m["pointer"])
        for m in gltf_validator.report(path)["messages"]
        if m["severity"] == 0
    ]
    assert khronos == [
        ("EMPTY_ENTITY", "/animations/1/channels"),
        ("EMPTY_ENTITY", "/animations/1/samplers"),
    ]
    # Reading is not stopped by it: the other animation resamples.
    out = tmp_path / "out.glb"
    resampled = CliRunner().invoke(
        main, ["resample", str(path), "-o", str(out), "--tolerance", "1"]
    )
    assert resampled.exit_code == 0, resampled.output
