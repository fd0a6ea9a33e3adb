"""`quatanim convert` CSV → glTF through click's CliRunner: exact messages and exit codes."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from quatanim import __version__
from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf

from .conftest import ASSETS, SAMPLES


def run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def write(tmp_path: Path, name: str, text: str | bytes) -> str:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


def test_version():
    result = run("--version")
    assert result.exit_code == 0
    assert result.output == f"quatanim, version {__version__}\n"


def test_convert_help_lists_every_option():
    result = run("convert", "--help")
    assert result.exit_code == 0
    for option in (
        "--output",
        "--order",
        "--radians",
        "--fps",
        "--target",
        "--mesh",
        "--onto",
        "--matrix-tolerance",
        "--no-densify",
        "--embed",
        "--in-place",
    ):
        assert option in result.output


# -- bad input: exact one-line errors, exit 1, nothing written ------------------------------
BAD_INPUTS = [
    ("empty", b"", "{f}: empty file; expected a header row such as 'time,qx,qy,qz,qw'"),
    (
        "comments only",
        b"# nothing\n\n",
        "{f}: empty file; expected a header row such as 'time,qx,qy,qz,qw'",
    ),
    ("header only", b"time,qx,qy,qz,qw\n", "{f}:1: no keyframe rows after the header"),
    (
        "unknown column",
        b"time,qx,qy,qz,qw,foo\n0,0,0,0,1,2\n",
        "{f}:1: unknown column 'foo'; expected time/frame, animation, target, interpolation, "
        "rx,ry,rz | e1,e2,e3 | heading,pitch,roll | qx,qy,qz,qw | m00..m22 | m00..m33 | "
        "ax,ay,az,angle, tx,ty,tz, sx,sy,sz, w0.., in_/out_ tangents (optionally prefixed "
        "'Name.')",
    ),
    (
        "ragged row",
        b"time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,1\n",
        "{f}:3: row has 4 cells, expected 5 like the header",
    ),
    (
        "text in number",
        b"time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,abc,0,1\n",
        "{f}:3: column 'qy': expected a number, got 'abc'",
    ),
    (
        "nan",
        b"time,qx,qy,qz,qw\n0,0,0,0,nan\n",
        "{f}:2: column 'qw': expected a finite number, got 'nan'",
    ),
    (
        "inf",
        b"time,rx,ry,rz\n0,inf,0,0\n",
        "{f}:2: column 'rx': expected a finite number, got 'inf'",
    ),
    (
        "tangent beyond float32",
        b"time,interpolation,qx,qy,qz,qw,in_qx,in_qy,in_qz,in_qw,out_qx,out_qy,out_qz,out_qw\n"
        b"0,CUBICSPLINE,0,0,0,1,0,0,0,0,1e300,0,0,0\n1,CUBICSPLINE,0,0,1,0,0,0,0,0,0,0,0,0\n",
        "{f}:2: column 'out_qx': 1e+300 is outside the values glTF can store (up to "
        "3.4028235e+38 in size, float32); expected a smaller number",
    ),
    (
        "translation beyond float32",
        b"time,tx,ty,tz\n0,0,0,0\n1,0,-4e38,0\n",
        "{f}:3: column 'ty': -4e+38 is outside the values glTF can store (up to "
        "3.4028235e+38 in size, float32); expected a smaller number",
    ),
    (
        "matrix translation beyond float32",
        b"time,m00,m01,m02,m03,m10,m11,m12,m13,m20,m21,m22,m23,m30,m31,m32,m33\n"
        b"0,1,0,0,0,0,1,0,1e39,0,0,1,0,0,0,0,1\n",
        "{f}:2: column 'm13': 1e+39 is outside the values glTF can store (up to "
        "3.4028235e+38 in size, float32); expected a smaller number",
    ),
    (
        "time not increasing",
        b"time,qx,qy,qz,qw\n0,0,0,0,1\n0.5,0,0,0,1\n0.5,0,0,0,1\n",
        "{f}:4: time 0.5 s is not after the previous key's 0.5 s (target '{stem}'); "
        "expected strictly increasing times",
    ),
    (
        "negative time",
        b"time,qx,qy,qz,qw\n-1,0,0,0,1\n",
        "{f}:2: column 'time': negative time -1; expected >= 0",
    ),
    (
        "zero quaternion",
        b"time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0,0\n",
        "{f}:3: qx,qy,qz,qw is the zero quaternion; expected a rotation (nonzero)",
    ),
    (
        "reflection",
        b"time,m00,m01,m02,m10,m11,m12,m20,m21,m22\n0,1,0,0,0,1,0,0,0,-1\n",
        "{f}:2: determinant is -1: not a rotation (reflection); expected a rotation matrix",
    ),
    (
        "singular",
        b"time,m00,m01,m02,m10,m11,m12,m20,m21,m22\n0,1,0,0,0,1,0,0,0,0\n",
        "{f}:2: matrix is singular (determinant 0); expected a rotation matrix",
    ),
    (
        "not utf-8",
        b"time,qx,qy,qz,qw\n0,0,0,0,1\n# caf\xe9\n",
        "{f}:3: not valid UTF-8 (byte 32); expected a UTF-8 text file",
    ),
    (
        "frame without fps",
        b"frame,qx,qy,qz,qw\n0,0,0,0,1\n",
        "{f}:1: column 'frame' needs a frame rate (--fps / --input-fps) to give seconds",
    ),
    (
        "incomplete group",
        b"time,qx,qy,qz\n0,0,0,0\n",
        "{f}:1: target '{stem}': columns qx,qy,qz,qw incomplete: missing 'qw'",
    ),
    (
        "two representations",
        b"time,qx,qy,qz,qw,rx,ry,rz\n0,0,0,0,1,0,0,0\n",
        "{f}:1: target '{stem}': two rotation representations (euler and quaternion); expected one",
    ),
    (
        "two representations in the long format",
        b"time,target,qx,qy,qz,qw,rx,ry,rz\n0,a,0,0,0,1,,,\n",
        "{f}:1: the columns give two rotation representations (euler and quaternion); expected "
        "one",
    ),
    (
        "float32 collapse",
        b"time,qx,qy,qz,qw\n1,0,0,0,1\n1.00000001,0,0,0,1\n",
        "{f}:3: time 1.00000001 s is the same as the previous key's 1.0 s once rounded to "
        "float32 as glTF stores it (target '{stem}'); expected keys further apart",
    ),
    (
        "partial group",
        b"time,Hips.qx,Hips.qy,Hips.qz,Hips.qw\n0,0,0,0,1\n1,0,,0,1\n",
        "{f}:3: column 'Hips.qy' is empty while others of Hips.qx,qy,qz,qw are set; expected "
        "all or none",
    ),
    (
        "no time column",
        b"qx,qy,qz,qw\n0,0,0,1\n",
        "{f}:1: no 'time' or 'frame' column; expected one of them",
    ),
    (
        "not orthonormal",
        b"time,m00,m01,m02,m10,m11,m12,m20,m21,m22\n0,2,0,0,0,1,0,0,0,1\n",
        "{f}:2: matrix is not orthonormal (‖MᵀM − I‖ = 3 > 0.01); expected a rotation matrix "
        "(raise --matrix-tolerance to project it)",
    ),
]


@pytest.mark.filterwarnings("error::RuntimeWarning")  # numbers beyond float32 warned on writing
@pytest.mark.parametrize(("case", "data", "expected"), BAD_INPUTS, ids=[c[0] for c in BAD_INPUTS])
def test_bad_csv_input(tmp_path: Path, case: str, data: bytes, expected: str):
    src = write(tmp_path, "keys.csv", data)
    out = tmp_path / "out.glb"
    result = run("convert", src, "-o", str(out))
    assert result.exit_code == 1
    assert result.output == "Error: " + expected.format(f=src, stem="keys") + "\n"
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keys.csv"]  # no temp files left


def test_missing_file(tmp_path: Path):
    result = run("convert", str(tmp_path / "nope.csv"), "-o", str(tmp_path / "o.glb"))
    assert result.exit_code == 1
    assert (
        result.output == f"Error: {tmp_path / 'nope.csv'}: cannot read file: "
        "No such file or directory\n"
    )


def test_debug_shows_traceback(tmp_path: Path):
    src = write(tmp_path, "keys.csv", "time,qx\n0,1\n")
    with pytest.raises(Exception, match="incomplete"):
        CliRunner().invoke(
            main, ["--debug", "convert", src, "-o", str(tmp_path / "o.glb")], catch_exceptions=False
        )


def test_usage_error_exit_2(tmp_path: Path):
    result = run("convert", "x.csv")
    assert result.exit_code == 2
    assert result.output.endswith("Error: no output: give -o FILE (one input) or --out-dir DIR\n")


def test_refuses_to_overwrite_input(tmp_path: Path):
    src = write(tmp_path, "keys.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n")
    result = run("convert", src, "-o", src)
    assert result.exit_code == 1
    assert (
        result.output == f"Error: {src}: is an input file; refusing to overwrite it "
        "(use --in-place)\n"
    )
    assert (tmp_path / "keys.csv").read_text() == "time,qx,qy,qz,qw\n0,0,0,0,1\n"


@pytest.mark.gltf_baseline(ASSETS / "SimpleMorph" / "glTF" / "SimpleMorph.gltf")
def test_refuses_to_overwrite_the_files_an_input_is_made_of(tmp_path: Path):
    """A .gltf output writes its .bin beside it: named so that the .bin is the input's own
    buffer (or an --onto model's), nothing is written and every input file stays as it was
    (--in-place allows it)."""
    import shutil

    for name in ("SimpleMorph.gltf", "simpleMorphAnimation.bin", "simpleMorphGeometry.bin"):
        shutil.copy(ASSETS / "SimpleMorph" / "glTF" / name, tmp_path / name)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    src, out = tmp_path / "SimpleMorph.gltf", tmp_path / "simpleMorphAnimation.gltf"
    result = run("resample", str(src), "-o", str(out))
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {out.with_suffix('.bin')}: writing {out.name} would overwrite "
        f"{tmp_path / 'simpleMorphAnimation.bin'}, a file an input is made of; refusing (use "
        "--in-place to allow it, or another output name)\n"
    )
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before
    # The same for the model --onto adds an animation to.
    truck = tmp_path / "truck"
    truck.mkdir()
    for name in ("CesiumMilkTruck.gltf", "CesiumMilkTruck_data.bin", "CesiumMilkTruck.jpg"):
        shutil.copy(ASSETS / "CesiumMilkTruck" / name, truck / name)
    keys = write(
        tmp_path, "keys.csv", "time,target,qx,qy,qz,qw\n0,Wheels,0,0,0,1\n1,Wheels,0,0,1,0\n"
    )
    data = (truck / "CesiumMilkTruck_data.bin").read_bytes()
    onto = run(
        "convert",
        keys,
        "--onto",
        str(truck / "CesiumMilkTruck.gltf"),
        "-o",
        str(truck / "CesiumMilkTruck_data.gltf"),
    )
    assert onto.exit_code == 1 and "a file an input is made of" in onto.output
    assert (truck / "CesiumMilkTruck_data.bin").read_bytes() == data
    assert not (truck / "CesiumMilkTruck_data.gltf").exists()


def test_embed_is_a_documented_no_op_for_glb_and_refused_for_csv_and_bvh(tmp_path: Path):
    """A .glb always holds its buffer: --embed writes the same bytes (and --help says so);
    CSV and BVH outputs have no buffer, so there it is a usage error (exit 2), nothing
    written."""
    src = str(SAMPLES / "walk.csv")
    plain, embedded = tmp_path / "plain.glb", tmp_path / "embedded.glb"
    assert run("convert", src, "-o", str(plain)).exit_code == 0
    result = run("convert", src, "-o", str(embedded), "--embed")
    assert result.exit_code == 0, result.output
    assert embedded.read_bytes() == plain.read_bytes()
    for command in ("convert", "resample", "retime"):
        shown = " ".join(run(command, "--help").output.split())
        assert "A .glb always holds its buffer, so there it changes nothing" in shown, command
    for name in ("keys.csv", "keys.bvh"):
        out = tmp_path / name
        result = run("convert", str(plain), "-o", str(out), "--embed")
        assert result.exit_code == 2
        assert result.output == (
            f"Error: {out}: --embed needs a glTF output (.gltf; a .glb always holds its buffer)\n"
        )
        assert not out.exists()


# -- usage errors: about the command line itself, exit 2 (README: exit codes) ---------------
FOX = ASSETS / "Fox" / "Fox.glb"
BVH = ASSETS / "bvh" / "cmu_01_01.bvh"

USAGE_ERRORS = [
    (
        "animation-not-bvh",
        ["convert", FOX, "-o", "{out}.csv", "--animation", "Walk"],
        "{out}.csv: --animation chooses the animation of a BVH output",
    ),
    (
        "compress-not-gltf",
        ["resample", FOX, "-o", "{out}.bvh", "--compress", "quantize", "--animation", "Walk"],
        "{out}.bvh: --compress needs a glTF output (.glb or .gltf)",
    ),
    (
        "onto-not-csv",
        ["convert", FOX, "-o", "{out}.glb", "--onto", FOX],
        "{out}.glb: --onto needs a CSV input and a glTF output",
    ),
    (
        "mesh-for-bvh",
        ["convert", BVH, "-o", "{out}.glb", "--mesh", "{out}.obj"],
        "--mesh applies to CSV inputs written as glTF (the mesh of a new scene), and no file "
        "here is one",
    ),
    (
        "mesh-for-gltf-resample",
        ["resample", FOX, "-o", "{out}.glb", "--mesh", "{out}.obj"],
        "--mesh applies to CSV inputs written as glTF (the mesh of a new scene), and no file "
        "here is one",
    ),
    (
        "mesh-with-onto",
        ["convert", SAMPLES / "arm.csv", "-o", "{out}.glb", "--onto", FOX, "--mesh", "{out}.obj"],
        "--mesh is for a new scene; with --onto the model's meshes stay",
    ),
    (
        "target-for-gltf",
        ["convert", FOX, "-o", "{out}.glb", "--target", "Hips"],
        "--target applies to CSV inputs, and no file here is one",
    ),
    (
        "wide-for-gltf-output",
        ["convert", FOX, "-o", "{out}.glb", "--wide"],
        "--wide applies to CSV outputs, and no file here is one",
    ),
    (
        "euler-rotation-for-gltf-output",
        ["convert", BVH, "-o", "{out}.glb", "--rotation", "euler"],
        "--rotation applies to CSV outputs, and no file here is one",
    ),
    (
        "no-densify-for-gltf",
        ["convert", FOX, "-o", "{out}.csv", "--no-densify"],
        "--no-densify applies to CSV and BVH inputs, and no file here is one",
    ),
    (
        "fps-for-gltf-to-gltf",
        ["convert", FOX, "-o", "{out}.glb", "--fps", "30"],
        "--fps applies to CSV inputs (a 'frame' column) and BVH outputs, and no file here is one",
    ),
    (
        "order-for-gltf-to-gltf",
        ["retime", FOX, "-o", "{out}.glb", "--speed", "2", "--order", "zxy"],
        "--order applies to CSV inputs and CSV or BVH outputs, and no file here is one",
    ),
    (
        "bvh-scale-for-gltf",
        ["resample", FOX, "-o", "{out}.glb", "--bvh-scale", "cm"],
        "--bvh-scale applies to BVH inputs and outputs, and no file here is one",
    ),
    (
        "output-type",
        ["convert", FOX, "-o", "{out}.txt"],
        "{out}.txt: unsupported output type .txt; expected .glb, .gltf, .csv or .bvh",
    ),
    (
        "report-is-output",
        ["resample", FOX, "-o", "{out}.glb", "--report", "{out}.glb"],
        "{out}.glb: --report names the output; expected a file of its own",
    ),
    (
        "report-is-bin",
        ["resample", FOX, "-o", "{out}.gltf", "--report", "{out}.bin"],
        "{out}.bin: --report names the buffer {out}.gltf writes; expected a file of its own",
    ),
    (
        "report-is-input",
        ["resample", FOX, "-o", "{out}.glb", "--report", FOX, "--in-place"],
        f"{FOX}: --report names an input file; expected a file of its own",
    ),
    (
        "report-is-a-batch-output",
        [
            "retime",
            FOX,
            SAMPLES / "arm.csv",
            "--out-dir",
            "{out}",
            "--report",
            "{out}/arm.glb",
            "--fps",
            "10",
        ],
        "{out}/arm.glb: --report names the output; expected a file of its own",
    ),
    (
        "infinite-speed",
        ["retime", FOX, "-o", "{out}.glb", "--speed", "inf"],
        "--speed inf: expected a finite number (> 0)",
    ),
    (
        "infinite-offset",
        ["retime", FOX, "-o", "{out}.glb", "--offset", "-inf"],
        "--offset -inf: expected a finite number",
    ),
    (
        "nan-unit-tolerance",
        ["validate", FOX, "--unit-tolerance", "nan"],
        "Invalid value for '--unit-tolerance': 'nan' is not a number.",
    ),
    (
        "nan-loop-tolerance",
        ["validate", FOX, "--loop", "--loop-tolerance", "nan"],
        "Invalid value for '--loop-tolerance': 'nan' is not a number.",
    ),
    (
        "nan-max-angular-speed",
        ["validate", FOX, "--max-angular-speed", "nan"],
        "Invalid value for '--max-angular-speed': 'nan' is not a number.",
    ),
    (
        "nan-fps",
        ["convert", FOX, "-o", "{out}.bvh", "--animation", "Walk", "--fps", "nan"],
        "Invalid value for '--fps': 'nan' is not a number.",
    ),
    (
        "nan-offset",
        ["retime", FOX, "-o", "{out}.glb", "--offset", "nan"],
        "--offset nan: expected a number",
    ),
]


@pytest.mark.parametrize(
    ("case", "args", "expected"), USAGE_ERRORS, ids=[c[0] for c in USAGE_ERRORS]
)
def test_usage_errors_exit_2_with_one_line(tmp_path: Path, case: str, args: list, expected: str):
    """Every error about the command line itself (an option's value, options that do not
    go together, an output type) exits 2, as the README documents: they exited 1 (as bad
    input does) or, for NaN tolerances and a --report naming the output, not at all (the
    report replaced the output; validate checked nothing). The message is one line, and
    nothing is written."""
    out = tmp_path / "out"
    given = [str(a).format(out=out) for a in args]
    result = run(*given)
    assert result.exit_code == 2, result.output
    assert result.output.splitlines()[-1] == "Error: " + expected.format(out=out)
    assert list(tmp_path.iterdir()) == []


def test_bad_input_still_exits_1(tmp_path: Path):
    """What depends on the file (here: a trim beyond this animation's end) stays exit 1."""
    result = run("retime", str(FOX), "-o", str(tmp_path / "x.glb"), "--start", "100")
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {FOX}: animation 'Survey': --start 100 s is ")
    assert result.output.count("\n") == 1


# -- happy paths ----------------------------------------------------------------------------
def decode_track(doc, animation: int, channel: int) -> tuple[np.ndarray, np.ndarray, str]:
    anim = doc.json["animations"][animation]
    ch = anim["channels"][channel]
    sampler = anim["samplers"][ch["sampler"]]
    times = doc.read_accessor(sampler["input"])[:, 0]
    values = doc.read_accessor(sampler["output"])
    node = doc.json["nodes"][ch["target"]["node"]]["name"]
    return times, values, f"{node}.{ch['target']['path']}"


def test_euler_sample_to_glb(tmp_path: Path):
    out = tmp_path / "walk.glb"
    result = run("convert", str(SAMPLES / "walk.csv"), "-o", str(out), "--order", "zxy")
    assert result.exit_code == 0, result.output
    assert "Head: added" in result.output  # the 0/270/540 turn was densified
    doc = load_gltf(out)
    names = [n["name"] for n in doc.json["nodes"]]
    assert names == ["Hips", "LeftLeg", "RightLeg", "LeftArm", "RightArm", "Head"]
    channels = {
        decode_track(doc, 0, i)[2]: decode_track(doc, 0, i)
        for i in range(len(doc.json["animations"][0]["channels"]))
    }
    # Independent check of one key against scipy: LeftArm at frame 0 is (rx, ry, rz) =
    # (-0, 5, 60) degrees, extrinsic zxy: angles applied about z, then x, then y.
    _, values, _ = channels["LeftArm.rotation"]
    expected = Rotation.from_euler("zxy", [60, -0.0, 5], degrees=True).as_quat()
    assert min(np.abs(values[0] - expected).max(), np.abs(values[0] + expected).max()) < 1e-6
    # The Head turn keeps going one way: consecutive keys never more than 90° apart and the
    # accumulated angle is 540°.
    times, head, _ = channels["Head.rotation"]
    steps = 2 * np.arccos(np.clip(np.abs(np.sum(head[1:] * head[:-1], axis=1)), 0, 1))
    assert np.degrees(steps).max() <= 90 + 1e-3
    assert np.degrees(steps).sum() == pytest.approx(540, abs=1e-3)
    assert set(channels) >= {"Hips.translation"}


def test_matrix_sample_to_gltf_and_bin(tmp_path: Path):
    out = tmp_path / "arm.gltf"
    result = run("convert", str(SAMPLES / "arm.csv"), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert (tmp_path / "arm.bin").is_file()
    doc = load_gltf(out)
    times, values, name = decode_track(doc, 0, 0)
    assert name == "UpperArm.rotation"
    # Key 4 is 180° about (1,2,3): compare as rotations with scipy.
    axis = np.array([1, 2, 3]) / math.sqrt(14)
    expected = Rotation.from_rotvec(axis * math.pi).as_quat()
    assert min(np.abs(values[4] - expected).max(), np.abs(values[4] + expected).max()) < 2e-6


def test_quaternion_frames_with_fps(tmp_path: Path):
    out = tmp_path / "spin.glb"
    result = run("convert", str(SAMPLES / "spin.csv"), "-o", str(out), "--fps", "24")
    assert result.exit_code == 0, result.output
    doc = load_gltf(out)
    times, values, _ = decode_track(doc, 0, 0)
    assert times[-1] == pytest.approx(2.0)
    assert np.all(np.sum(values[1:] * values[:-1], axis=1) >= 0)  # sign-fixed
    acc = doc.json["accessors"][doc.json["animations"][0]["samplers"][0]["input"]]
    assert acc["min"] == [0] and acc["max"] == [2]


def test_byte_identical_rerun(tmp_path: Path):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    for out in (a, b):
        assert run("convert", str(SAMPLES / "walk.csv"), "-o", str(out)).exit_code == 0
    assert a.read_bytes() == b.read_bytes()


def test_mesh_option(tmp_path: Path):
    import trimesh

    mesh_path = tmp_path / "box.obj"
    trimesh.creation.box().export(mesh_path)
    out = tmp_path / "walk.glb"
    result = run("convert", str(SAMPLES / "walk.csv"), "-o", str(out), "--mesh", str(mesh_path))
    assert result.exit_code == 0, result.output
    doc = load_gltf(out)
    positions = doc.read_accessor(doc.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"])
    assert positions.shape[0] == 8  # the box's corners, shared by its 12 triangles
    assert np.allclose(np.abs(positions).max(axis=0), 0.5)


def test_onto_existing_model(tmp_path: Path):
    base = tmp_path / "base.glb"
    assert run("convert", str(SAMPLES / "walk.csv"), "-o", str(base)).exit_code == 0
    csv = write(
        tmp_path,
        "wave.csv",
        "time,LeftArm.qx,LeftArm.qy,LeftArm.qz,LeftArm.qw,"
        "Tail.qx,Tail.qy,Tail.qz,Tail.qw\n0,0,0,0,1,0,0,0,1\n1,0,0,1,0,0,0,1,0\n",
    )
    out = tmp_path / "both.glb"
    result = run("convert", csv, "-o", str(out), "--onto", str(base))
    assert result.exit_code == 0, result.output
    assert f"warning: {base}: no node named 'Tail'; those tracks were left out" in result.output
    doc = load_gltf(out)
    assert [a.get("name") for a in doc.json["animations"]] == ["walk", "wave"]
    base_doc = load_gltf(base)
    assert doc.json["nodes"] == base_doc.json["nodes"]
    assert doc.json["meshes"] == base_doc.json["meshes"]


def test_morph_weights_from_csv_get_a_mesh_with_morph_targets(tmp_path: Path):
    """A new scene's node animated by morph weights carries a mesh with as many morph
    targets (glTF requires them: the validator rejected weights on the plain triad), each
    moving the triad along one axis; other targets keep the plain mesh."""
    src = write(
        tmp_path,
        "w.csv",
        "time,target,w0,w1,w2,qx,qy,qz,qw\n"
        "0,face,0,1,0,,,,\n1,face,1,0,0.5,,,,\n0,arm,,,,0,0,0,1\n1,arm,,,,0,0,1,0\n",
    )
    out = tmp_path / "w.glb"
    result = run("convert", src, "-o", str(out))
    assert result.exit_code == 0, result.output
    doc = load_gltf(out)
    nodes = {n["name"]: n for n in doc.json["nodes"]}
    face, arm = doc.json["meshes"][nodes["face"]["mesh"]], doc.json["meshes"][nodes["arm"]["mesh"]]
    assert len(face["primitives"][0]["targets"]) == 3
    assert "targets" not in arm["primitives"][0]
    shifts = [doc.read_accessor(t["POSITION"]) for t in face["primitives"][0]["targets"]]
    for k, shift in enumerate(shifts):
        assert np.all(shift[:, k % 3] > 0) and np.all(np.delete(shift, k % 3, axis=1) == 0)


def test_cubic_rotation_keys_off_unit_length_play_as_written(tmp_path: Path):
    """CUBICSPLINE quaternion keys of length 2 and 0.5 in a CSV: players normalize the
    Hermite, so dividing the values alone (as glTF wants them unit) bent the curve by 24°.
    The keys become unit with the played derivative, plus keys where a piece still plays
    off; checked with the spec's formula written out, against the CSV's own keys."""
    rows = [
        # time, value (x y z w), in-tangent, out-tangent
        (0.0, [0, 0, 0, 2.0], [0, 0, 0, 0], [0, 2.0, 0, 0]),
        (1.0, [0, 0.35, 0, 0.35], [0, 0.5, 0, -0.5], [0, 0.5, 0, -0.5]),
        (2.0, [0, 1.0, 0, 0.0], [0, 0, 0, -1.0], [0, 0, 0, 0]),
    ]
    header = "time,interpolation,qx,qy,qz,qw," + ",".join(
        f"{side}_q{c}" for side in ("in", "out") for c in "xyzw"
    )
    lines = [header] + [
        f"{t},CUBICSPLINE," + ",".join(str(x) for x in [*v, *a, *b]) for t, v, a, b in rows
    ]
    src = tmp_path / "cubic.csv"
    src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "cubic.glb"
    result = run("convert", str(src), "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "made unit length" in result.output

    def played(times, keys, s):
        i = np.clip(np.searchsorted(times, s, side="right") - 1, 0, len(times) - 2)
        td = (times[i + 1] - times[i])[:, None]
        u = ((s - times[i]) / td[:, 0])[:, None]
        h = (
            (2 * u**3 - 3 * u**2 + 1) * keys[i, 1]
            + td * (u**3 - 2 * u**2 + u) * keys[i, 2]
            + (-2 * u**3 + 3 * u**2) * keys[i + 1, 1]
            + td * (u**3 - u**2) * keys[i + 1, 0]
        )
        return h / np.linalg.norm(h, axis=1, keepdims=True)

    written = np.array([[a, v, b] for _, v, a, b in rows], dtype=float)
    from quatanim.io.gltf_read import read_clips

    (track,) = read_clips(load_gltf(out))[0].tracks
    assert np.allclose(np.linalg.norm(track.values[:, 1], axis=1), 1.0, atol=1e-6)
    s = (np.arange(4000) + 0.5) / 2000
    want = played(np.array([0.0, 1.0, 2.0]), written, s)
    got = played(track.times, track.values, s)
    angle = 2 * np.arccos(np.minimum(np.abs(np.sum(want * got, axis=1)), 1.0))
    assert angle.max() < 3e-6


def test_csv_as_spreadsheets_write_it(tmp_path: Path):
    """Column names in any case ('Time', 'QX', 'Hips.QX') and a comma ending every line read
    as the plain file does; a semicolon- or tab-separated file and a pandas index column
    say what they are."""
    from quatanim.io.csv_read import read_csv

    plain = tmp_path / "plain.csv"
    plain.write_text("time,target,qx,qy,qz,qw\n0,a,0,0,0,1\n1,a,0,0,0.6,0.8\n")
    variants = {
        "upper.csv": "Time,Target,QX,QY,QZ,QW\n0,a,0,0,0,1\n1,a,0,0,0.6,0.8\n",
        "trailing.csv": "time,target,qx,qy,qz,qw,\n0,a,0,0,0,1,\n1,a,0,0,0.6,0.8,\n",
    }
    (want,) = read_csv(plain)
    for name, text in variants.items():
        path = tmp_path / name
        path.write_text(text)
        (got,) = read_csv(path)
        assert [(t.target, t.path) for t in got.tracks] == [(t.target, t.path) for t in want.tracks]
        for a, b in zip(got.tracks, want.tracks, strict=True):
            assert np.array_equal(a.times, b.times) and np.array_equal(a.values, b.values), name
    wide = tmp_path / "wide.csv"
    wide.write_text("TIME,Hips.QX,Hips.QY,Hips.QZ,Hips.QW\n0,0,0,0,1\n1,0,0,0.6,0.8\n")
    ((track,),) = [c.tracks for c in read_csv(wide)]
    assert track.target == "Hips" and track.path == "rotation"
    for name, text, expected in [
        (
            "semi.csv",
            "time;qx;qy;qz;qw\n0;0;0;0;1\n",
            "the header is separated by semicolons; expected commas",
        ),
        (
            "tab.csv",
            "time\tqx\tqy\tqz\tqw\n0\t0\t0\t0\t1\n",
            "the header is separated by tabs; expected commas",
        ),
        (
            "pandas.csv",
            ",time,qx,qy,qz,qw\n0,0,0,0,0,1\n",
            "column 1 has an empty name (an index column? write the file without it)",
        ),
    ]:
        path = tmp_path / name
        path.write_text(text)
        result = run("convert", str(path), "-o", str(tmp_path / "x.glb"))
        assert result.exit_code == 1
        assert result.output == f"Error: {path}:1: {expected}\n"
    assert not (tmp_path / "x.glb").exists()


def test_a_scaled_4x4_matrix_becomes_rotation_translation_and_scale(tmp_path: Path):
    """A 4x4 column with scale (R diag(s), as glTF's T·R·S composes a node) was refused as
    not orthonormal, or with --matrix-tolerance raised lost its scale. It now gives the
    three channels; composed again (scipy) they are the matrices written."""
    from quatanim.io.gltf_read import read_clips

    header = "time," + ",".join(f"m{r}{c}" for r in range(4) for c in range(4))
    mats = []
    lines = [header]
    for i, t in enumerate([0.0, 0.5, 1.0]):
        m = np.eye(4)
        rot = Rotation.from_euler("xyz", [10 * i, 20 * i, 30 * i], degrees=True).as_matrix()
        m[:3, :3] = rot @ np.diag([1 + i, 2.0, 0.5])
        m[:3, 3] = [i, 2 * i, 3]
        mats.append(m)
        lines.append(",".join([str(t)] + [repr(float(x)) for x in m.ravel()]))
    src = tmp_path / "m4.csv"
    src.write_text("\n".join(lines) + "\n")
    out = tmp_path / "m4.glb"
    assert run("convert", str(src), "-o", str(out)).exit_code == 0
    tracks = {t.path: t for t in read_clips(load_gltf(out))[0].tracks}
    assert set(tracks) == {"rotation", "translation", "scale"}
    for k, m in enumerate(mats):
        composed = np.eye(4)
        rot = Rotation.from_quat(tracks["rotation"].values[k]).as_matrix()
        composed[:3, :3] = rot @ np.diag(tracks["scale"].values[k])
        composed[:3, 3] = tracks["translation"].values[k]
        np.testing.assert_allclose(composed, m, atol=1e-6)


def test_the_console_entry_ends_with_mains_exit_codes_and_whole_output(tmp_path: Path):
    """`python -m quatanim` (the console script's `entry`) ends the process without
    teardown: exit codes 0, 1 and 2 as `main` gives them, the error lines, and a large
    stdout through a pipe byte for byte as `main` prints it in-process."""
    import subprocess
    import sys

    def child(*args: object) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "quatanim", *map(str, args)],
            capture_output=True,
            text=True,
            timeout=120,
        )

    version = child("--version")
    assert (version.returncode, version.stdout) == (0, f"quatanim, version {__version__}\n")
    missing = child("resample", tmp_path / "none.glb", "-o", tmp_path / "out.glb")
    assert missing.returncode == 1
    assert missing.stderr == (
        f"Error: {tmp_path / 'none.glb'}: cannot read file: No such file or directory\n"
    )
    assert child("resample", "--no-such-option").returncode == 2
    brainstem = ASSETS / "BrainStem" / "BrainStem.threejs-reexport.glb"
    big = child("info", brainstem, "--json")
    assert big.returncode == 0 and len(big.stdout) > 50_000  # (many of stdout's buffers)
    assert big.stdout == run("info", str(brainstem), "--json").output
    out = tmp_path / "fox.glb"
    written = child("resample", ASSETS / "Fox" / "Fox.glb", "-o", out)
    assert written.returncode == 0 and load_gltf(out).json["animations"]
