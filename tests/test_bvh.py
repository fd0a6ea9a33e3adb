"""BVH in and out, checked against an independent forward kinematics.

The reference here is written from the BVH numbers alone: a small parser of its own and
scipy's `Rotation.from_euler` with the channel order as an intrinsic (uppercase) sequence,
degrees. quatanim's glTF output is evaluated twice: by quatanim (read back, posed with
`quatanim.kinematics`) and by pygltflib (an independent reader: accessors decoded here,
nodes composed with scipy). Every glTF written under tmp_path is checked by the Khronos
validator (tests/conftest.py).
"""

from __future__ import annotations

import json
import re
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from click.testing import CliRunner
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quatanim import kinematics, pipeline
from quatanim.cli import main
from quatanim.io.bvh_read import parse_bvh, read_bvh
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips, read_skeleton
from quatanim.options import BvhOptions

from .conftest import ASSET_MANIFEST, ASSETS

BVH_FILES = sorted(ASSETS / p for p in ASSET_MANIFEST if p.endswith(".bvh"))


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


# -- the independent reference ------------------------------------------------------------
@dataclass
class RefNode:
    name: str | None  # None for an End Site
    parent: int | None
    offset: np.ndarray
    channels: list[str]


@dataclass
class RefBvh:
    nodes: list[RefNode]
    frame_time: float
    values: np.ndarray  # (frames, channels)


def ref_parse(text: str) -> RefBvh:
    """A minimal BVH parser, independent of quatanim's (whitespace tokens; names are the
    rest of the ROOT/JOINT line)."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    nodes: list[RefNode] = []
    stack: list[int] = []
    pending: RefNode | None = None
    k = 0
    while True:
        toks = lines[k].split()
        k += 1
        if not toks:
            continue
        head = toks[0].upper()
        if head in ("ROOT", "JOINT"):
            pending = RefNode(" ".join(toks[1:]), stack[-1] if stack else None, np.zeros(3), [])
        elif head == "END":
            pending = RefNode(None, stack[-1], np.zeros(3), [])
        elif head == "{":
            assert pending is not None
            nodes.append(pending)
            stack.append(len(nodes) - 1)
            pending = None
        elif head == "}":
            stack.pop()
        elif head == "OFFSET":
            nodes[stack[-1]].offset = np.array([float(v) for v in toks[1:4]])
        elif head == "CHANNELS":
            nodes[stack[-1]].channels = toks[2:]
        elif head == "MOTION":
            break
    rest = [line for line in lines[k:] if line.strip()]
    frame_time = float(rest[1].split(":")[1])
    values = np.array([[float(v) for v in line.split()] for line in rest[2:]])
    return RefBvh(nodes, frame_time, values)


def ref_fk(bvh: RefBvh, *, positions: str = "replace", scale: float = 1.0) -> np.ndarray:
    """World position of every node (End Sites included) at every frame, (nodes, frames, 3),
    composed with scipy rotations from the raw channel values."""
    frames = bvh.values.shape[0]
    world_r: list[Rotation] = []
    world_p: list[np.ndarray] = []
    column = 0
    for node in bvh.nodes:
        local_t = np.tile(node.offset, (frames, 1))
        seq, angles = "", []
        for name in node.channels:
            value = bvh.values[:, column]
            column += 1
            axis = "XYZ".index(name[0].upper())
            if name.lower().endswith("position"):
                local_t[:, axis] = value + (node.offset[axis] if positions == "add" else 0.0)
            else:
                seq += name[0].upper()
                angles.append(value)
        local_r = (
            Rotation.from_euler(seq, np.stack(angles, axis=1), degrees=True)
            if seq
            else Rotation.identity(frames)
        )
        local_t = local_t * scale
        if node.parent is None:
            world_r.append(local_r)
            world_p.append(local_t)
        else:
            pr, pp = world_r[node.parent], world_p[node.parent]
            world_r.append(pr * local_r)
            world_p.append(pp + pr.apply(local_t))
    return np.stack(world_p)


def quatanim_fk_of_gltf(path: Path, times: np.ndarray) -> tuple[list[str], np.ndarray]:
    """quatanim's reading of a glTF: (node names, world positions (nodes, m, 3))."""
    doc = load_gltf(path)
    skeleton = read_skeleton(doc)
    (clip,) = read_clips(doc)
    order = sorted(range(len(skeleton.joints)), key=lambda i: skeleton.joints[i].node)
    positions = kinematics.world_positions(skeleton, clip, times)[order]
    return [skeleton.joints[i].name for i in order], positions


def pygltflib_fk(path: Path, times: np.ndarray) -> dict[str, np.ndarray]:
    """World positions by node name, from pygltflib's reading of the file, at `times` that
    are key times of every channel (BVH frames are): keys looked up, no interpolation."""
    gltf = pygltflib.GLTF2().load(str(path))
    blob = gltf.binary_blob()

    def accessor(index: int) -> np.ndarray:
        acc = gltf.accessors[index]
        view = gltf.bufferViews[acc.bufferView]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        data = np.frombuffer(blob, dtype=np.float32, count=acc.count * width, offset=start)
        return data.reshape(acc.count, width).astype(np.float64)

    n = len(gltf.nodes)
    local_t = [np.tile(node.translation or [0.0, 0.0, 0.0], (len(times), 1)) for node in gltf.nodes]
    local_r = [
        np.tile(node.rotation or [0.0, 0.0, 0.0, 1.0], (len(times), 1)) for node in gltf.nodes
    ]
    wanted = times.astype(np.float32)
    for channel in gltf.animations[0].channels:
        sampler = gltf.animations[0].samplers[channel.sampler]
        keys = accessor(sampler.input)[:, 0].astype(np.float32)
        at = np.searchsorted(keys, wanted)
        assert np.array_equal(keys[at], wanted), "frame times must be key times"
        values = accessor(sampler.output)[at]
        target = local_t if channel.target.path == "translation" else local_r
        target[channel.target.node] = values
    parent = [None] * n
    for i, node in enumerate(gltf.nodes):
        for c in node.children or []:
            parent[c] = i
    world: dict[int, tuple[Rotation, np.ndarray]] = {}

    def pose(i: int) -> tuple[Rotation, np.ndarray]:
        if i not in world:
            r = Rotation.from_quat(local_r[i])
            if parent[i] is None:
                world[i] = (r, local_t[i])
            else:
                pr, pp = pose(parent[i])
                world[i] = (pr * r, pp + pr.apply(local_t[i]))
        return world[i]

    return {gltf.nodes[i].name: pose(i)[1] for i in range(n) if gltf.nodes[i].mesh is None}


def tolerance(reference: np.ndarray) -> float:
    """float32 precision at the figure's size (positions stored as float32)."""
    return 2e-6 * max(1.0, float(np.abs(reference).max()))


MODES = {"rigify_6ch.bvh": ("replace", "add")}


# -- (a) BVH -> glTF: world positions of every joint at every frame -------------------------
@pytest.mark.parametrize("path", BVH_FILES, ids=[p.name for p in BVH_FILES])
def test_gltf_of_every_real_file_matches_independent_fk(tmp_path: Path, path: Path):
    ref = ref_parse(path.read_text())
    for mode in MODES.get(path.name, ("replace",)):
        out = tmp_path / f"{path.stem}-{mode}.glb"
        result = run("convert", path, "-o", out, "--bvh-positions", mode, "--bvh-scale", "cm")
        assert result.exit_code == 0, result.output
        expected = ref_fk(ref, positions=mode, scale=0.01)
        times = np.arange(ref.values.shape[0]) * ref.frame_time
        names, got = quatanim_fk_of_gltf(out, times)
        # The glTF's first nodes are the BVH's nodes in file order (End Sites included).
        got = got[: len(ref.nodes)]
        for node, name in zip(ref.nodes, names, strict=False):
            if node.name is not None:
                assert name == node.name
        np.testing.assert_allclose(got, expected, atol=tolerance(expected), rtol=0)
        independent = pygltflib_fk(out, times)
        ours = np.stack([independent[n] for n in names[: len(ref.nodes)]])
        np.testing.assert_allclose(ours, expected, atol=tolerance(expected), rtol=0)


def test_bvh_channel_order_is_scipy_intrinsic():
    """'Zrotation Xrotation Yrotation' = intrinsic ZXY = scipy from_euler('ZXY')."""
    text = (
        "HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"
        "End Site\n{\nOFFSET 0 1 0\n}\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n30 40 50\n"
    )
    (clip,), _ = parse_bvh(text.encode(), "a.bvh", BvhOptions())
    q = clip.tracks[0].values[0]
    expected = Rotation.from_euler("ZXY", [30, 40, 50], degrees=True).as_quat()
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-12
    rz, rx, ry = (
        Rotation.from_euler(a, v, degrees=True) for a, v in zip("zxy", (30, 40, 50), strict=True)
    )
    assert np.allclose((rz * rx * ry).as_matrix(), Rotation.from_quat(q).as_matrix())


def test_wraps_are_not_spins_and_real_spins_are_densified():
    (clip,), _ = read_bvh(ASSETS / "bvh" / "threejs_pirouette.bvh")
    hip = next(t for t in clip.tracks if t.target == "hip" and t.path == "rotation")
    # 16 frames + 4 keys between frame 1 (rest) and 2 (a 394° Euler step); none at the
    # 179.85° -> -179.746° wrap between frames 14 and 15.
    assert hip.key_count == 20
    steps = np.degrees(
        2 * np.arccos(np.clip(np.abs(np.sum(hip.values[1:] * hip.values[:-1], 1)), 0, 1))
    )
    assert steps.max() < 180


# -- (b) round trips ------------------------------------------------------------------------
ORDERS = {"mixamo_freebvh.bvh": "ZYX", "mocapbank.bvh": "ZXY", "rigify_6ch.bvh": "XYZ"}


@pytest.mark.parametrize("name", sorted(ORDERS))
def test_bvh_gltf_bvh_reproduces_positions_and_channels(tmp_path: Path, name: str):
    src = ASSETS / "bvh" / name
    glb, back = tmp_path / "a.glb", tmp_path / "b.bvh"
    assert run("convert", src, "-o", glb).exit_code == 0
    result = run("convert", glb, "-o", back, "--order", ORDERS[name])
    assert result.exit_code == 0, result.output
    a, b = ref_parse(src.read_text()), ref_parse(back.read_text())
    assert b.frame_time == a.frame_time and b.values.shape[0] == a.values.shape[0]
    pa, pb = ref_fk(a), ref_fk(b)
    np.testing.assert_allclose(pb, pa, atol=5 * tolerance(pa), rtol=0)
    assert [n.name for n in b.nodes] == [n.name for n in a.nodes]
    # Channel values compare where the joint's own order is the one written (rigify_6ch
    # has a few YXZ joints among its XYZ ones: positions still match there, above).
    same = []
    column = 0
    for na, nb in zip(a.nodes, b.nodes, strict=True):
        rotations = "".join(c[0] for c in na.channels if c.endswith("rotation"))
        if rotations in ("", ORDERS[name]):
            assert nb.channels == na.channels
            same += range(column, column + len(na.channels))
        column += len(na.channels)
    assert len(same) > 0.7 * a.values.shape[1]
    diff = (b.values[:, same] - a.values[:, same] + 180.0) % 360.0 - 180.0
    assert np.abs(diff).max() < 2e-3  # degrees (float32 quaternions, 6-decimal text)


def test_bvh_to_bvh_keeps_each_joints_channels(tmp_path: Path):
    src = ASSETS / "bvh" / "synthetic_multiroot.bvh"
    out = tmp_path / "b.bvh"
    assert run("convert", src, "-o", out).exit_code == 0
    a, b = ref_parse(src.read_text()), ref_parse(out.read_text())
    assert [n.channels for n in b.nodes] == [n.channels for n in a.nodes]
    assert sum(n.parent is None for n in b.nodes) == 2
    pa, pb = ref_fk(a), ref_fk(b)
    np.testing.assert_allclose(pb, pa, atol=5 * tolerance(pa), rtol=0)


@pytest.mark.parametrize(
    ("asset", "animation"),
    [("Fox/Fox.glb", "Walk"), ("Fox/Fox.glb", "Run"), ("CesiumMan/CesiumMan.glb", None)],
)
def test_gltf_to_bvh_matches_the_gltfs_world_positions(tmp_path: Path, asset: str, animation):
    src = ASSETS / asset
    out = tmp_path / "o.bvh"
    args = ["convert", src, "-o", out] + (["--animation", animation] if animation else [])
    result = run(*args)
    assert result.exit_code == 0, result.output
    bvh = ref_parse(out.read_text())
    doc = load_gltf(src)
    skeleton = read_skeleton(doc)
    clip = next(c for c in read_clips(doc) if animation is None or c.name == animation)
    times = bvh.frame_time * np.arange(bvh.values.shape[0])  # BVH time starts at 0
    world = kinematics.world_positions(skeleton, clip, times)
    by_name = {j.name: world[i] for i, j in enumerate(skeleton.joints)}
    got = ref_fk(bvh)
    compared = 0
    for node, positions in zip(bvh.nodes, got, strict=True):
        if node.name is not None:
            np.testing.assert_allclose(positions, by_name[node.name], atol=tolerance(positions) * 5)
            compared += 1
    assert compared >= 19


def test_resample_and_retime_write_bvh(tmp_path: Path):
    src = ASSETS / "bvh" / "mocapbank.bvh"
    fast = tmp_path / "fast.bvh"
    result = run("retime", src, "-o", fast, "--speed", "2")
    assert result.exit_code == 0, result.output
    a, b = ref_parse(src.read_text()), ref_parse(fast.read_text())
    assert b.frame_time == a.frame_time  # the input's frame rate is kept
    # 120 frames at twice the speed: 59.5 frame times, so 61 frames, the last one holding
    # the last pose.
    assert b.values.shape[0] == 61
    np.testing.assert_allclose(ref_fk(b)[:, :60], ref_fk(a)[:, ::2], atol=1e-3)
    np.testing.assert_allclose(ref_fk(b)[:, 60], ref_fk(a)[:, -1], atol=1e-3)
    resampled = tmp_path / "r.bvh"
    result = run("resample", src, "-o", resampled, "--fps", "15")
    assert result.exit_code == 0, result.output
    c = ref_parse(resampled.read_text())
    assert c.frame_time == pytest.approx(1 / 15) and c.values.shape[0] == 61
    # --fps spreads its grid over the exact span (keys 1/15 s apart only up to rounding):
    # the same motion, within a small fraction of the figure's size (180 units).
    np.testing.assert_allclose(ref_fk(c)[:, :60], ref_fk(a)[:, ::2], atol=0.05)


def test_batch_ext_bvh(tmp_path: Path):
    out = tmp_path / "out"
    result = run(
        "convert",
        ASSETS / "Fox" / "Fox.glb",
        "--out-dir",
        out,
        "--ext",
        ".bvh",
        "--animation",
        "Survey",
    )
    assert result.exit_code == 0, result.output
    assert (out / "Fox.bvh").is_file()


def test_several_animations_need_a_choice(tmp_path: Path):
    out = tmp_path / "o.bvh"
    result = run("convert", ASSETS / "Fox" / "Fox.glb", "-o", out)
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {ASSETS / 'Fox' / 'Fox.glb'}: 3 animations ('Survey', 'Walk', 'Run'); a BVH "
        "file holds one: choose it with --animation NAME\n"
    )
    assert not out.exists()


def test_scale_preset_and_csv_out(tmp_path: Path):
    src = ASSETS / "bvh" / "cmu_01_01.bvh"
    csv = tmp_path / "o.csv"
    assert run("convert", src, "-o", csv, "--bvh-scale", "in").exit_code == 0
    text = csv.read_text()
    first = [line for line in text.splitlines() if ",Hips,LINEAR" in line][0]
    assert first.startswith("0,cmu_01_01,Hips,LINEAR")
    assert f"{9.3722 * 0.0254!r}" in first  # Xposition in metres


# -- (c) bad input: one-line errors, exit 1, nothing written --------------------------------
GOOD = (
    "HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition "
    "Zrotation Xrotation Yrotation\n\tJOINT Head\n\t{\n\t\tOFFSET 0 10 0\n\t\tCHANNELS 3 "
    "Zrotation Xrotation Yrotation\n\t\tEnd Site\n\t\t{\n\t\t\tOFFSET 0 5 0\n\t\t}\n\t}\n}\n"
    "MOTION\nFrames: 2\nFrame Time: 0.0333333\n0 1 2 3 4 5 6 7 8\n0 1 2 3 4 5 6 7 8\n"
)

BAD = [
    ("empty", "", "{f}: empty file; expected a BVH file starting with HIERARCHY"),
    ("not bvh", "time,qx\n", "{f}:1: expected HIERARCHY, got 'time,qx'"),
    (
        "missing brace",
        GOOD.replace("\t\t}\n\t}\n}\n", "\t\t}\n\t}\n"),
        "{f}:15: ROOT 'Hips' (line 2) is not closed; expected '}' before MOTION",
    ),
    (
        "extra brace",
        GOOD.replace("}\nMOTION", "}\n}\nMOTION"),
        "{f}:16: unexpected '}': no joint is open",
    ),
    (
        "channel count",
        GOOD.replace("CHANNELS 3", "CHANNELS 2"),
        "{f}:9: CHANNELS 2 of JOINT 'Head' is followed by 3 channel names; expected 2",
    ),
    (
        "unknown channel",
        GOOD.replace(
            "Zrotation Xrotation Yrotation\n\t\tEnd", "Zrotation Xrotation Wrotation\n\t\tEnd"
        ),
        "{f}:9: unknown channel 'Wrotation' in JOINT 'Head'; expected Xposition, Yposition, "
        "Zposition, Xrotation, Yrotation or Zrotation",
    ),
    (
        "short row",
        GOOD[: -len("0 1 2 3 4 5 6 7 8\n")] + "0 1 2 3 4 5 6 7\n",
        "{f}:20: frame 2 has 8 values; expected 9 (one per channel)",
    ),
    (
        "long row",
        GOOD.replace("8\n0 1", "8 9\n0 1"),
        "{f}:19: frame 1 has 10 values; expected 9 (one per channel)",
    ),
    (
        "not a number",
        GOOD[: -len("7 8\n")] + "7 abc\n",
        "{f}:20: frame 2 value 9 (Head Yrotation): expected a number, got 'abc'",
    ),
    (
        "nan value",
        GOOD.replace("8\n0 1 2 3", "8\n0 1 2 nan"),
        "{f}:20: frame 2 value 4 (Hips Zrotation): expected a finite number, got 'nan'",
    ),
    (
        "nan offset",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 nan 0"),
        "{f}:8: OFFSET of JOINT 'Head': expected 3 finite numbers, got 'nan'",
    ),
    (
        "offset beyond float32",
        GOOD.replace("OFFSET 0 10 0", "OFFSET 0 -1e39 0"),
        "{f}:8: OFFSET of JOINT 'Head': -1e+39 is outside the lengths glTF can store (up to "
        "3.4028235e+38 in size, float32); expected a smaller length",
    ),
    (
        "position beyond float32",
        GOOD.replace("8\n0 1 2", "8\n0 4e38 2"),
        "{f}:20: frame 2 (Hips position): 4e+38 is outside the lengths glTF can store (up to "
        "3.4028235e+38 in size, float32); expected a smaller length",
    ),
    (
        "zero frame time",
        GOOD.replace("Frame Time: 0.0333333", "Frame Time: 0"),
        "{f}:18: Frame Time is 0; expected the seconds per frame, > 0",
    ),
    (
        "negative frame time",
        GOOD.replace("Frame Time: 0.0333333", "Frame Time: -0.01"),
        "{f}:18: Frame Time is -0.01; expected the seconds per frame, > 0",
    ),
    (
        "frames not a number",
        GOOD.replace("Frames: 2", "Frames: two"),
        "{f}:17: Frames: expected a whole number of frames, got 'two'",
    ),
    (
        "no motion",
        GOOD.split("MOTION")[0],
        "{f}:16: no MOTION section; expected 'MOTION' after the hierarchy",
    ),
    (
        "no rows",
        GOOD.split("0 1 2")[0],
        "{f}:18: no frame rows after 'Frame Time'; expected one row of 9 numbers per frame",
    ),
    (
        "duplicate name",
        GOOD.replace("JOINT Head", "JOINT Hips"),
        "{f}:6: joint name 'Hips' is used twice (lines 2 and 6); expected unique names",
    ),
    (
        "joint outside root",
        "HIERARCHY\nJOINT A\n{\n}\nMOTION\n",
        "{f}:2: JOINT 'A' outside any ROOT; expected ROOT",
    ),
    (
        "tiny frame time",
        GOOD.replace("Frame Time: 0.0333333", "Frame Time: 1e-300"),
        "{f}:18: Frame Time 1e-300 s: frames 0 and 1 fall at the same time once rounded to "
        "float32 as glTF stores times; expected a longer frame time",
    ),
]


@pytest.mark.filterwarnings("error::RuntimeWarning")  # lengths beyond float32 warned on writing
@pytest.mark.parametrize(("case", "text", "expected"), BAD, ids=[c[0] for c in BAD])
def test_bad_bvh_input(tmp_path: Path, case: str, text: str, expected: str):
    src = tmp_path / "bad.bvh"
    src.write_text(text)
    out = tmp_path / "out.glb"
    result = run("convert", src, "-o", out)
    assert result.exit_code == 1, result.output
    assert result.output == "Error: " + expected.replace("{f}", str(src)) + "\n"
    assert "Traceback" not in result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.bvh"]


def test_good_bvh_reads(tmp_path: Path):
    src = tmp_path / "good.bvh"
    src.write_text(GOOD)
    assert run("convert", src, "-o", tmp_path / "g.glb").exit_code == 0


@pytest.mark.parametrize("ending", ["\r\n", "\r"])
def test_line_endings(tmp_path: Path, ending: str):
    src = tmp_path / "e.bvh"
    src.write_bytes(GOOD.replace("\n", ending).encode())
    (a,), _ = read_bvh(src)
    (b,), _ = parse_bvh(GOOD.encode(), "g.bvh", BvhOptions())
    assert all(np.array_equal(x.values, y.values) for x, y in zip(a.tracks, b.tracks, strict=True))


def test_frames_claim_does_not_allocate(tmp_path: Path):
    src = tmp_path / "huge.bvh"
    src.write_text(GOOD.replace("Frames: 2", "Frames: 1000000000"))
    tracemalloc.start()
    try:
        clips, doc = pipeline.read_clips(str(src))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 2_000_000
    assert doc.frames == 2 and clips[0].tracks[0].key_count == 2


# -- (d) Frames mismatch: a warning naming both counts, and a validate code -------------------
def test_frames_mismatch_warns_in_convert_and_validate(tmp_path: Path):
    src = ASSETS / "bvh" / "threejs_pirouette.bvh"
    result = run("convert", src, "-o", tmp_path / "p.glb")
    assert result.exit_code == 0
    message = "Frames: 592 but 16 frame rows follow; read the 16 rows present"
    assert f"warning: {src}:123: {message}\n" in result.output
    report = run("validate", src, "--format", "json")
    findings = json.loads(report.output)["files"][0]["findings"]
    (found,) = [f for f in findings if f["code"] == "BVH_FRAME_COUNT"]
    assert found == {
        "code": "BVH_FRAME_COUNT",
        "severity": "warning",
        "message": message,
        "line": 123,
    }
    assert report.exit_code == 0
    assert run("validate", src, "--strict").exit_code == 1


def test_validate_bad_bvh_is_unreadable(tmp_path: Path):
    src = tmp_path / "bad.bvh"
    src.write_text(GOOD.replace("CHANNELS 3", "CHANNELS 2"))
    result = run("validate", src, "--format", "json")
    assert result.exit_code == 2
    (finding,) = json.loads(result.output)["files"][0]["findings"]
    assert finding["code"] == "FILE_UNREADABLE"


# -- (e) every command runs on a BVH --------------------------------------------------------
def test_every_command_reads_bvh(tmp_path: Path):
    src = ASSETS / "bvh" / "mixamo_freebvh.bvh"
    info = run("info", src, "--json")
    assert info.exit_code == 0, info.output
    document = json.loads(info.output)
    assert document["format"] == "bvh"
    assert len(document["animations"][0]["channels"]) == 56
    assert run("info", src).exit_code == 0
    assert run("validate", src).exit_code == 0
    assert run("convert", src, "-o", tmp_path / "c.gltf").exit_code == 0
    result = run("resample", src, "-o", tmp_path / "r.glb", "--tolerance", "0.5")
    assert result.exit_code == 0, result.output
    assert run("retime", src, "-o", tmp_path / "t.glb", "--speed", "1.5").exit_code == 0
    plot = run("plot", src, "-o", tmp_path / "p.png", "--channel", "mixamorig:Hips")
    assert plot.exit_code == 0, plot.output
    assert (tmp_path / "p.png").stat().st_size > 1000


def test_help_texts_mention_bvh():
    for command in ("convert", "resample", "retime", "info", "validate", "plot"):
        text = run(command, "--help").output
        assert "--bvh-scale" in text and "--bvh-positions" in text, command
    assert "--animation" in run("convert", "--help").output


def test_byte_identical_rerun(tmp_path: Path):
    src = ASSETS / "bvh" / "synthetic_multiroot.bvh"
    for ext in (".glb", ".bvh"):
        a, b = tmp_path / f"a{ext}", tmp_path / f"b{ext}"
        assert run("convert", src, "-o", a).exit_code == 0
        assert run("convert", src, "-o", b).exit_code == 0
        assert a.read_bytes() == b.read_bytes()


def test_scene_has_a_skinned_stick_figure(tmp_path: Path):
    out = tmp_path / "s.glb"
    assert run("convert", ASSETS / "bvh" / "synthetic_multiroot.bvh", "-o", out).exit_code == 0
    doc = load_gltf(out)
    (skin,) = doc.json["skins"]
    nodes = doc.json["nodes"]
    assert [nodes[i]["name"] for i in doc.json["scenes"][0]["nodes"]] == [
        "synthetic_multiroot",
        "synthetic_multiroot bones",
    ]
    assert len(skin["joints"]) == 14  # 10 joints and 4 End Sites
    attributes = doc.json["meshes"][0]["primitives"][0]["attributes"]
    assert set(attributes) == {"POSITION", "NORMAL", "JOINTS_0", "WEIGHTS_0"}


# -- (f) property: quatanim's BVH writer and reader agree on world positions ---------------
ROTATIONS = ["Xrotation", "Yrotation", "Zrotation"]
POSITIONS = ["Xposition", "Yposition", "Zposition"]


@st.composite
def bvh_texts(draw):
    joints = draw(st.integers(1, 5))
    parents = [None] + [draw(st.integers(0, i - 1)) for i in range(1, joints)]
    frames = draw(st.integers(1, 5))
    lines = ["HIERARCHY"]
    children = {i: [k for k in range(joints) if parents[k] == i] for i in range(joints)}
    width = 0
    channel_lists = []
    for _ in range(joints):
        rot = draw(st.permutations(ROTATIONS))[: draw(st.integers(0, 3))]
        pos = draw(st.permutations(POSITIONS))[: draw(st.sampled_from([0, 0, 3, 1]))]
        channels = draw(st.permutations(pos + rot)) if draw(st.booleans()) else pos + rot
        channel_lists.append(channels)
        width += len(channels)
    assume(width > 0)  # a hierarchy without any channel has no MOTION to read
    coord = st.floats(-50, 50, allow_nan=False).map(lambda v: round(v, 3))

    def emit(i: int, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if parents[i] is None else 'JOINT'} J{i}")
        lines.append(pad + "{")
        lines.append(f"{pad}  OFFSET {draw(coord)} {draw(coord)} {draw(coord)}")
        lines.append(
            f"{pad}  CHANNELS {len(channel_lists[i])} {' '.join(channel_lists[i])}".rstrip()
        )
        for c in children[i]:
            emit(c, depth + 1)
        if not children[i]:
            lines.extend(
                [f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET 0 {draw(coord)} 1", pad + "  }"]
            )
        lines.append(pad + "}")

    emit(0, 0)
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.04"]
    angle = st.floats(-179, 179, allow_nan=False).map(lambda v: round(v, 3))
    for _ in range(frames):
        lines.append(" ".join(str(draw(coord) if False else draw(angle)) for _ in range(width)))
    return "\n".join(lines) + "\n"


@settings(max_examples=40, deadline=None)
@given(
    text=bvh_texts(),
    order=st.sampled_from([None, "ZXY", "xyz", "YZX"]),
    mode=st.sampled_from(["replace", "add"]),
)
def test_written_bvh_reads_back_with_the_same_world_positions(text: str, order, mode):
    from quatanim.io.bvh_write import BvhWriteOptions, bvh_text

    options = BvhOptions(positions=mode)
    clips, doc = parse_bvh(text.encode(), "h.bvh", options)
    written, _ = bvh_text(
        clips[0],
        doc.skeleton,
        BvhWriteOptions(order=order, bvh=options),
        doc.frame_time,
        exact_frame_time=True,
    )
    a, b = ref_parse(text), ref_parse(written)
    pa, pb = ref_fk(a, positions=mode), ref_fk(b, positions=mode)
    np.testing.assert_allclose(pb, pa, atol=1e-4 * max(1.0, float(np.abs(pa).max())), rtol=0)


def test_rigify_modes_differ_as_documented():
    src = ASSETS / "bvh" / "rigify_6ch.bvh"
    (clip,), doc = read_bvh(src, BvhOptions(positions="replace"))
    ref = ref_parse(src.read_text())
    replace, add = ref_fk(ref, positions="replace"), ref_fk(ref, positions="add")
    # replace: the pelvis at the floor; add: every non-root offset doubled (a taller figure)
    assert replace[0, 0, 1] < 0.0 < add[0, 0, 1]
    assert re.fullmatch(r"pelvis", doc.skeleton.joints[0].name)


def test_a_bvh_through_gltf_keeps_its_frame_rate(tmp_path: Path):
    """BVH → glTF → BVH writes the source's Frame Time: the glTF's tracks of fast joints
    carry extra keys between frames (the spins densified), which are not a faster frame
    rate (cmu_01_01 came back at 192 fps, one frame lost); every frame's joint positions
    are the source's."""
    src = ASSETS / "bvh" / "cmu_01_01.bvh"
    glb, back = tmp_path / "c.glb", tmp_path / "c.bvh"
    assert run("convert", src, "-o", glb).exit_code == 0
    clip = read_clips(load_gltf(glb))[0]
    assert len({t.key_count for t in clip.tracks}) > 1  # some tracks were densified
    assert run("convert", glb, "-o", back).exit_code == 0
    (clip_a,), doc_a = read_bvh(src)
    (clip_b,), doc_b = read_bvh(back)
    assert doc_b.frame_time == pytest.approx(doc_a.frame_time, rel=1e-6)
    frames = np.unique(np.concatenate([t.times for t in clip_a.tracks]))
    frames = frames[np.isclose(frames / doc_a.frame_time, np.rint(frames / doc_a.frame_time))]
    assert frames.size == 6
    a = kinematics.world_positions(doc_a.skeleton, clip_a, frames)
    b = kinematics.world_positions(doc_b.skeleton, clip_b, frames)
    np.testing.assert_allclose(b, a, atol=1e-3)


def test_bvh_errors_name_an_unnamed_animation_by_its_index(tmp_path: Path):
    """An unnamed glTF animation is '#0' in messages, as `info` shows it (it said 'animation
    None')."""
    src = ASSETS / "SimpleSkin" / "SimpleSkin.gltf"
    out = tmp_path / "x.bvh"
    result = run("convert", src, "-o", out, "--fps", "1e7")
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {out}: animation '#0': 55000001 frames (5.5 s at 1e+07 fps) x 6 channels is "
        "more than 50000000 numbers; expected a shorter animation or a lower --fps\n"
    )
    assert not out.exists()


def test_bvh_time_starts_at_zero(tmp_path: Path):
    """CesiumMan's keys start at 1/24 s: its BVH holds the first pose for that frame (BVH
    time starts at 0, and glTF players hold a first key before it), so the BVH plays as
    the glTF does and `validate --reference` accepts it; it was shifted 1/24 s earlier
    (rotations 11° off). `retime --offset` to a BVH keeps its offset the same way."""
    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    out = tmp_path / "cm.bvh"
    assert run("convert", src, "-o", out).exit_code == 0
    first = min(float(t.times[0]) for c in read_clips(load_gltf(src)) for t in c.tracks)
    assert first == pytest.approx(1 / 24, abs=1e-6)
    clips, doc = read_bvh(out)
    assert doc.frame_time == pytest.approx(1 / 24, abs=1e-6)
    assert doc.frames == 1 + round(
        max(float(t.times[-1]) for c in read_clips(load_gltf(src)) for t in c.tracks) * 24
    )
    checked = run(
        "validate", out, "--reference", src, "--distance-tolerance", "0.01%", "--format", "json"
    )
    assert checked.exit_code == 0, checked.output
    later = tmp_path / "later.bvh"
    bvh = ASSETS / "bvh" / "fairmotion_sinusoidal.bvh"
    assert run("retime", bvh, "-o", later, "--offset", "1").exit_code == 0
    (a,), _ = read_bvh(bvh)
    (b,), _ = read_bvh(later)
    assert b.duration == pytest.approx(a.duration + 1.0, abs=1e-6)


@pytest.mark.parametrize("name", sorted(p.name for p in (ASSETS / "bvh").glob("*.bvh")))
def test_bvh_to_bvh_keeps_channel_values(tmp_path: Path, name: str):
    """`convert a.bvh -o b.bvh` writes each joint's channels as the file has them: the same
    numbers (an Euler triple has two solutions, and continuity alone picked the other one
    where a capture jumps, as cmu_01_01 does after its T-pose), up to 360° copies where the
    file wraps (read unwrapped)."""
    src = ASSETS / "bvh" / name
    out = tmp_path / "out.bvh"
    assert run("convert", src, "-o", out).exit_code == 0

    def frames(path: Path) -> np.ndarray:
        lines = path.read_text(errors="replace").splitlines()
        at = next(i for i, s in enumerate(lines) if s.strip().lower().startswith("frame time"))
        return np.array([[float(x) for x in s.split()] for s in lines[at + 1 :] if s.strip()])

    a, b = frames(src), frames(out)
    n = min(len(a), len(b))  # (a Frames count that disagrees with the rows: the rows read)
    diff = np.abs(a[:n] - b[:n]) % 360.0
    assert np.minimum(diff, 360.0 - diff).max() < 1e-5
