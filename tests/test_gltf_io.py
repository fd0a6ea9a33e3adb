"""glTF in and out on the real Khronos assets: nothing lost, animations kept exactly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim import interp, quat
from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips
from quatanim.io.gltf_rewrite import replace_animations

from .conftest import ASSETS, GLTF_ASSETS

ASSET_FILES = GLTF_ASSETS
ANIMATED = [p for p in ASSET_FILES if "MorphPrimitivesTest" not in p.parts]


def asset_param(path: Path):
    return pytest.param(path, id=path.stem, marks=pytest.mark.gltf_baseline(path))


def run(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def dense_times(tracks) -> np.ndarray:
    """Every key time, the midpoints, and 20 points per key interval, plus outside the range."""
    keys = np.unique(np.concatenate([t.times for t in tracks]))
    parts = [keys, [keys[0] - 0.5, keys[-1] + 0.5]]
    if keys.size > 1:
        u = np.linspace(0, 1, 21)[1:-1]
        parts.append((keys[:-1, None] + np.diff(keys)[:, None] * u).reshape(-1))
    return np.sort(np.concatenate(parts))


def sample(track, t):
    return interp.sample_track(track.times, track.values, track.interpolation, t, path=track.path)


def unit_keys(track):
    """The track with unit rotation keys: quatanim writes rotations normalized, so a source
    with non-unit keys (AnimatedTriangle's 0.707 literals, |q| - 1 = 1.5e-4) is compared
    after normalizing them."""
    if track.path != "rotation" or track.interpolation == "CUBICSPLINE":
        return track
    return track.with_keys(track.times, quat.normalize(track.values))


def assert_same_animation(a_clips, b_clips, *, rotation_deg=1e-4, rel=1e-6):
    """Two clip lists play the same (sampled densely with quatanim's spec evaluator)."""
    assert [c.name for c in a_clips] == [c.name for c in b_clips]
    for ca, cb in zip(a_clips, b_clips, strict=True):
        key = lambda tr: (tr.node, tr.path)  # noqa: E731
        ta = {key(t): t for t in ca.tracks}
        tb = {key(t): t for t in cb.tracks}
        assert ta.keys() == tb.keys(), ca.name
        for k, a in ta.items():
            b = tb[k]
            assert a.interpolation == b.interpolation, (ca.name, k)
            t = dense_times([a, b])
            va, vb = sample(unit_keys(a), t), sample(unit_keys(b), t)
            if a.path == "rotation":
                err = np.degrees(quat.angle_between(va, vb)).max()
                assert err <= rotation_deg, (ca.name, k, err)
            else:
                scale = max(1.0, float(np.abs(va).max()))
                assert np.abs(va - vb).max() <= rel * scale, (ca.name, k)


NON_ANIMATION_KEYS = (
    "asset",
    "scene",
    "scenes",
    "nodes",
    "meshes",
    "materials",
    "textures",
    "samplers",
    "cameras",
    "skins",
    "extensionsUsed",
    "extensionsRequired",
    "extensions",
    "extras",
)


def accessor_payloads(doc, indices):
    return {
        i: (
            doc.read_accessor(i).tobytes(),
            {
                k: v
                for k, v in doc.json["accessors"][i].items()
                if k not in ("bufferView", "byteOffset")
            },
        )
        for i in indices
    }


def non_animation_accessors(doc) -> list[int]:
    used = {
        s[k]
        for a in doc.json.get("animations", [])
        for s in a["samplers"]
        for k in ("input", "output")
    }
    return [i for i in range(len(doc.json.get("accessors", []))) if i not in used]


@pytest.mark.parametrize("path", [asset_param(p) for p in ASSET_FILES])
def test_pass_through_keeps_everything(tmp_path: Path, path: Path):
    """load → write (same format) → load: JSON outside animations identical, every
    non-animation accessor decodes to the same bytes, every animation samples the same."""
    doc = load_gltf(path)
    clips = read_clips(doc)
    out = tmp_path / f"out{path.suffix}"
    replace_animations(doc, clips).save(str(out))
    back = load_gltf(out)
    for key in NON_ANIMATION_KEYS:
        if key == "images" or key == "buffers":
            continue
        assert back.json.get(key) == doc.json.get(key), key
    assert [
        dict((k, v) for k, v in im.items() if k != "bufferView")
        for im in back.json.get("images", [])
    ] == [
        dict((k, v) for k, v in im.items() if k != "bufferView")
        for im in doc.json.get("images", [])
    ]
    before = accessor_payloads(doc, non_animation_accessors(doc))
    after = accessor_payloads(back, non_animation_accessors(back))
    assert list(before.values()) == list(after.values())
    # Animation JSON: the pristine pass-through keeps samplers and channels as they were.
    assert back.json.get("animations") == doc.json.get("animations")
    assert_same_animation(clips, read_clips(back), rotation_deg=0.0, rel=0.0)


def _image_bytes(doc) -> list[bytes]:
    out = []
    for image in doc.json.get("images", []):
        if "bufferView" in image:
            out.append(bytes(doc.buffer_view_bytes(image["bufferView"])))
        else:
            out.append(image["uri"].encode())
    return out


@pytest.mark.parametrize("path", [asset_param(p) for p in ANIMATED])
def test_convert_command_sign_fixes_and_keeps_the_rest(tmp_path: Path, path: Path):
    out = tmp_path / "out.glb"
    result = run("convert", path, "-o", out)
    assert result.exit_code == 0, result.output
    src, back = load_gltf(path), load_gltf(out)
    for key in ("nodes", "meshes", "materials", "skins", "scenes", "textures", "cameras"):
        assert back.json.get(key) == src.json.get(key), key
    a, b = read_clips(src), read_clips(back)
    assert_same_animation(a, b, rotation_deg=1e-4)
    for clip in b:
        for track in clip.tracks:
            if track.path == "rotation" and track.key_count > 1:
                keys = track.key_values
                assert np.all(quat.dot(keys[1:], keys[:-1]) >= 0), (clip.name, track.target)


@pytest.mark.parametrize("path", [asset_param(p) for p in ANIMATED])
def test_csv_round_trip_onto_the_model(tmp_path: Path, path: Path):
    """glTF → CSV → back onto the same model reproduces every animation (float32)."""
    csv_path = tmp_path / "keys.csv"
    result = run("convert", path, "-o", csv_path)
    assert result.exit_code == 0, result.output
    out = tmp_path / "back.glb"
    result = run("convert", csv_path, "--onto", path, "-o", out)
    assert result.exit_code == 0, result.output
    a, b = read_clips(load_gltf(path)), read_clips(load_gltf(out))
    assert_same_animation(a, b, rotation_deg=2e-4, rel=1e-6)


@pytest.mark.parametrize("wide", [False, True])
def test_csv_round_trip_keeps_step_and_cubicspline(tmp_path: Path, wide: bool):
    path = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    csv_path = tmp_path / "keys.csv"
    assert run("convert", path, "-o", csv_path, *(["--wide"] if wide else [])).exit_code == 0
    text = csv_path.read_text()
    assert "CUBICSPLINE" in text and "STEP" in text
    out = tmp_path / "back.gltf"
    result = run("convert", csv_path, "--onto", path, "-o", out)
    assert result.exit_code == 0, result.output
    a, b = read_clips(load_gltf(path)), read_clips(load_gltf(out))
    interps = sorted(t.interpolation for c in b for t in c.tracks)
    assert interps == sorted(t.interpolation for c in a for t in c.tracks)
    assert_same_animation(a, b, rotation_deg=2e-4)


def test_csv_euler_output_reads_back(tmp_path: Path):
    path = ASSETS / "Fox" / "Fox.glb"
    csv_path = tmp_path / "fox.csv"
    assert (
        run("convert", path, "-o", csv_path, "--rotation", "euler", "--order", "ZXY").exit_code == 0
    )
    assert "rx" in csv_path.read_text().splitlines()[1]
    out = tmp_path / "fox.glb"
    result = run("convert", csv_path, "--onto", path, "-o", out, "--order", "ZXY", "--no-densify")
    assert result.exit_code == 0, result.output
    assert_same_animation(
        read_clips(load_gltf(path)), read_clips(load_gltf(out)), rotation_deg=5e-3
    )


# -- the evaluator against an independent implementation -----------------------------------
def reference_sample(times, values, interpolation, t, rotation):
    """Scalar-loop glTF sampler written from the spec text (Appendix C), independently."""
    n = len(times)
    if t <= times[0]:
        return values[0][1] if interpolation == "CUBICSPLINE" else values[0]
    if t >= times[-1]:
        return values[-1][1] if interpolation == "CUBICSPLINE" else values[-1]
    k = max(i for i in range(n - 1) if times[i] <= t)
    td = times[k + 1] - times[k]
    s = (t - times[k]) / td
    if interpolation == "STEP":
        return values[k]
    if interpolation == "CUBICSPLINE":
        vk, bk = values[k][1], values[k][2]
        vk1, ak1 = values[k + 1][1], values[k + 1][0]
        v = [
            (2 * s**3 - 3 * s**2 + 1) * vk[i]
            + td * (s**3 - 2 * s**2 + s) * bk[i]
            + (-2 * s**3 + 3 * s**2) * vk1[i]
            + td * (s**3 - s**2) * ak1[i]
            for i in range(len(vk))
        ]
        if rotation:
            norm = math.sqrt(sum(x * x for x in v))
            v = [x / norm for x in v]
        return v
    a, b = values[k], values[k + 1]
    if not rotation:
        return [a[i] + s * (b[i] - a[i]) for i in range(len(a))]
    d = sum(a[i] * b[i] for i in range(4))
    sign = -1.0 if d < 0 else 1.0
    ang = math.acos(min(1.0, abs(d)))
    if ang < 1e-9:
        return a
    wa = math.sin(ang * (1 - s)) / math.sin(ang)
    wb = sign * math.sin(ang * s) / math.sin(ang)
    return [wa * a[i] + wb * b[i] for i in range(4)]


def test_evaluator_matches_independent_reference_on_interpolation_test():
    doc = load_gltf(ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf")
    clips = read_clips(doc)
    seen = set()
    for clip in clips:
        for track in clip.tracks:
            seen.add((track.path, track.interpolation))
            t = dense_times([track])
            ours = sample(track, t)
            ref = np.array(
                [
                    reference_sample(
                        track.times.tolist(),
                        track.values.tolist(),
                        track.interpolation,
                        float(x),
                        track.path == "rotation",
                    )
                    for x in t
                ]
            )
            if track.path == "rotation":
                ref /= np.linalg.norm(ref, axis=1, keepdims=True)
                assert np.degrees(quat.angle_between(ours, ref)).max() < 1e-6, clip.name
            else:
                assert np.abs(ours - ref).max() < 1e-9, clip.name
    assert {i for _, i in seen} == {"STEP", "LINEAR", "CUBICSPLINE"}


# -- info ---------------------------------------------------------------------------------
def test_info_json_on_fox():
    result = run("info", ASSETS / "Fox" / "Fox.glb", "--json")
    assert result.exit_code == 0
    info = json.loads(result.output)
    assert [a["name"] for a in info["animations"]] == ["Survey", "Walk", "Run"]
    walk = info["animations"][1]
    assert len(walk["channels"]) == 21
    rot = [c for c in walk["channels"] if c["path"] == "rotation"]
    assert all(c["keys"] == 18 for c in rot)
    assert list(rot[0]) == [
        "channel",
        "target",
        "node",
        "path",
        "interpolation",
        "keys",
        "start",
        "end",
        "key_rate",
        "max_angular_speed",
        "sign_flips",
        "max_unit_deviation",
        "steps_180",
        "encoding",
    ]
    assert rot[0]["encoding"]["component_type"] == "FLOAT"
    assert info["animation_bytes"] == 42336
    # Independent figure: the largest segment angle over its duration, recomputed here.
    doc = load_gltf(ASSETS / "Fox" / "Fox.glb")
    clip = read_clips(doc)[1]
    track = next(t for t in clip.tracks if t.path == "rotation")
    q = track.values / np.linalg.norm(track.values, axis=1, keepdims=True)
    angles = 2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), -1, 1))
    expected = np.degrees(angles / np.diff(track.times)).max()
    assert rot[0]["max_angular_speed"] == pytest.approx(expected, rel=1e-5)


def test_info_reports_180_degree_steps_and_flips():
    result = run("info", ASSETS / "AnimatedCube" / "AnimatedCube.gltf", "--json")
    ch = json.loads(result.output)["animations"][0]["channels"][0]
    assert ch["steps_180"] == 2 and ch["sign_flips"] == 2
    text = run("info", ASSETS / "AnimatedCube" / "AnimatedCube.gltf").output
    assert "step(s) of 180°" in text


# -- an independent reader: pygltflib ---------------------------------------------------------
def pygltflib_accessor(gltf, blob: bytes, index: int) -> np.ndarray:
    """Decode a (tightly packed, non-sparse) accessor from pygltflib's objects by hand."""
    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {5126: "<f4", 5123: "<u2", 5125: "<u4", 5121: "u1", 5122: "<i2"}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    return np.frombuffer(blob, dtype=dtype, count=acc.count * width, offset=start).reshape(
        acc.count, width
    )


@pytest.mark.parametrize("kind", ["glb", "gltf"])
def test_outputs_read_back_with_pygltflib(tmp_path: Path, kind: str):
    import pygltflib

    from .conftest import SAMPLES

    out = tmp_path / f"walk.{kind}"
    assert run("convert", SAMPLES / "walk.csv", "-o", out, "--order", "zxy").exit_code == 0
    gltf = pygltflib.GLTF2.load(str(out))
    blob = gltf.binary_blob() if kind == "glb" else (tmp_path / "walk.bin").read_bytes()
    ours = load_gltf(out)
    assert len(gltf.animations) == 1 and len(gltf.nodes) == 6
    for sampler in gltf.animations[0].samplers:
        for index in (sampler.input, sampler.output):
            theirs = pygltflib_accessor(gltf, blob, index)
            assert np.array_equal(theirs.astype(np.float64), ours.read_accessor(index))
        times = pygltflib_accessor(gltf, blob, sampler.input)[:, 0]
        acc = gltf.accessors[sampler.input]
        assert acc.min == [float(times.min())] and acc.max == [float(times.max())]
        assert np.all(np.diff(times) > 0)


def test_unknown_channels_and_extensions_are_kept(tmp_path: Path):
    """KHR_animation_pointer channels, Draco primitives, extras and unknown extensions survive
    pass-through and resampling, with their indices remapped if data moves."""
    src_path = ASSETS / "BoxAnimated" / "BoxAnimated.glb"
    doc = load_gltf(src_path)
    js = doc.json
    anim = js["animations"][0]
    # A pointer channel reusing the translation sampler's input/output accessors.
    anim["samplers"].append(
        {"input": anim["samplers"][0]["input"], "output": anim["samplers"][0]["output"]}
    )
    anim["channels"].append(
        {
            "sampler": len(anim["samplers"]) - 1,
            "target": {
                "path": "pointer",
                "extensions": {"KHR_animation_pointer": {"pointer": "/nodes/0/translation"}},
            },
        }
    )
    anim["extras"] = {"take": 3}
    js.setdefault("extensionsUsed", []).append("KHR_animation_pointer")
    js["meshes"][0]["primitives"][0].setdefault("extensions", {})["KHR_draco_mesh_compression"] = {
        "bufferView": 0,
        "attributes": {"POSITION": 0},
    }
    js["extensionsUsed"].append("KHR_draco_mesh_compression")
    js["extras"] = {"pipeline": "test"}
    src = tmp_path / "in" / "box.glb"
    src.parent.mkdir()
    doc.save(str(src))
    for command in (["convert"], ["resample", "--tolerance", "0.5"]):
        out = tmp_path / f"{command[0]}.glb"
        result = run(*command[:1], src, "-o", out, *command[1:])
        assert result.exit_code == 0, result.output
        back = load_gltf(out)
        channels = back.json["animations"][0]["channels"]
        pointer = [c for c in channels if c["target"]["path"] == "pointer"]
        assert pointer and pointer[0]["target"]["extensions"] == {
            "KHR_animation_pointer": {"pointer": "/nodes/0/translation"}
        }
        sampler = back.json["animations"][0]["samplers"][pointer[0]["sampler"]]
        original = load_gltf(src)
        orig_sampler = original.json["animations"][0]["samplers"][-1]
        assert np.array_equal(
            back.read_accessor(sampler["output"]), original.read_accessor(orig_sampler["output"])
        )
        assert back.json["animations"][0]["extras"] == {"take": 3}
        assert back.json["extras"] == {"pipeline": "test"}
        draco = back.json["meshes"][0]["primitives"][0]["extensions"]["KHR_draco_mesh_compression"]
        assert bytes(back.buffer_view_bytes(draco["bufferView"])) == bytes(
            original.buffer_view_bytes(0)
        )


@pytest.mark.parametrize("name", ["a%20b", "shot#12", "take 50%", "tête"])
def test_gltf_output_names_the_bin_by_uri(tmp_path: Path, name: str):
    """The .bin next to a .gltf is named after it; its URI escapes what a URI cannot hold
    as it is ('%', '#', spaces, non-ASCII), so every loader finds the file (the raw name
    'a%20b.bin' was read as 'a b.bin')."""
    out = tmp_path / f"{name}.gltf"
    result = run("convert", str(ASSETS / "BoxAnimated" / "BoxAnimated.glb"), "-o", str(out))
    assert result.exit_code == 0, result.output
    (buffer,) = json.loads(out.read_text())["buffers"]
    from urllib.parse import unquote

    assert unquote(buffer["uri"]) == f"{name}.bin"
    assert all(c.isascii() and c not in " #" for c in buffer["uri"])
    assert (tmp_path / f"{name}.bin").stat().st_size == buffer["byteLength"]
    assert read_clips(load_gltf(out))[0].tracks  # quatanim reads its own output back


@pytest.mark.gltf_baseline(ASSETS / "SimpleSkin" / "SimpleSkin.gltf")  # its own joint warnings
@pytest.mark.parametrize("suffix", [".gltf", ".glb"])
def test_resampled_simpleskin_keeps_no_dead_bytes(tmp_path: Path, suffix: str):
    """SimpleSkin keeps its animation's times and rotations in one shared buffer view of
    their own (in a fourth data-URI buffer): resampled, both accessors are replaced, so
    that view and its bytes leave the output; every byte of the output buffer belongs to a
    buffer view that something references (up to 15 bytes of alignment between views),
    and every other accessor decodes to the same bytes."""
    src = ASSETS / "SimpleSkin" / "SimpleSkin.gltf"
    out = tmp_path / f"out{suffix}"
    result = run("resample", src, "-o", out, "--tolerance", "0.1")
    assert result.exit_code == 0, result.output
    before, after = load_gltf(src), load_gltf(out)
    views = after.json["bufferViews"]
    referenced = {a["bufferView"] for a in after.json["accessors"]}
    assert referenced == set(range(len(views)))
    (data,) = after.buffers
    covered = sorted(
        (v.get("byteOffset", 0), v.get("byteOffset", 0) + v["byteLength"]) for v in views
    )
    end = 0
    for start, stop in covered:
        assert 0 <= start - end < 16, (start, end)
        end = max(end, stop)
    assert len(data) - end < 4
    assert len(data) < sum(len(b) for b in before.buffers)  # the old animation data is gone
    kept = non_animation_accessors(before)
    assert kept == non_animation_accessors(after) == [0, 1, 2, 3, 4]
    assert accessor_payloads(before, kept) == accessor_payloads(after, kept)
    for key in ("nodes", "meshes", "skins", "scenes"):
        assert after.json[key] == before.json[key], key


def test_retime_keeps_stored_values_as_they_were(tmp_path: Path):
    """Retiming moves times only: quantized rotation keys (normalized shorts) keep their
    accessors as stored (they were rewritten as float32, doubling their bytes)."""
    small = tmp_path / "small.glb"
    assert (
        run(
            "convert", str(ASSETS / "Fox" / "Fox.glb"), "-o", str(small), "--compress", "quantize"
        ).exit_code
        == 0
    )
    fast = tmp_path / "fast.glb"
    result = run("retime", str(small), "-o", str(fast), "--speed", "2")
    assert result.exit_code == 0, result.output
    a, b = load_gltf(small), load_gltf(fast)
    for anim_a, anim_b in zip(a.json["animations"], b.json["animations"], strict=True):
        for sa, sb in zip(anim_a["samplers"], anim_b["samplers"], strict=True):
            acc_a, acc_b = a.json["accessors"][sa["output"]], b.json["accessors"][sb["output"]]
            assert acc_a["componentType"] == acc_b["componentType"]
            assert np.array_equal(a.read_accessor(sa["output"]), b.read_accessor(sb["output"]))
            assert np.allclose(b.read_accessor(sb["input"]), a.read_accessor(sa["input"]) / 2)
    from quatanim.io.gltf_bytes import animation_bytes

    assert animation_bytes(b).total <= animation_bytes(a).total


def test_samplers_sharing_an_output_keep_sharing_it(tmp_path: Path):
    """Two samplers of one output accessor (with a sign flip to fix): the fixed values are
    written once (they were written twice)."""
    doc = load_gltf(ASSETS / "BoxAnimated" / "BoxAnimated.glb")
    anim = doc.json["animations"][0]
    (rotation,) = [c for c in anim["channels"] if c["target"]["path"] == "rotation"]
    sampler = anim["samplers"][rotation["sampler"]]
    half = np.radians([0.0, 30.0, 60.0, 90.0]) / 2
    values = np.stack([0 * half, np.sin(half), 0 * half, np.cos(half)], axis=1)
    values[1::2] *= -1  # sign flips (the same rotations)
    from quatanim.io.gltf_write import BinaryWriter

    writer = BinaryWriter(doc)
    times = np.array([0.0, 0.5, 1.0, 1.5], dtype=np.float32)
    sampler["input"] = writer.add_accessor(times, "SCALAR", with_bounds=True)
    sampler["output"] = writer.add_accessor(values.astype(np.float32), "VEC4")
    writer.finish()
    doc.json["nodes"].append({"name": "twin"})
    doc.json["scenes"][0]["nodes"].append(len(doc.json["nodes"]) - 1)
    anim["samplers"].append(dict(sampler))
    anim["channels"].append(
        {
            "sampler": len(anim["samplers"]) - 1,
            "target": {"node": len(doc.json["nodes"]) - 1, "path": "rotation"},
        }
    )
    src = tmp_path / "twins.glb"
    doc.save(str(src))
    out = tmp_path / "out.glb"
    result = run("convert", str(src), "-o", str(out))
    assert result.exit_code == 0 and "sign flips" in result.output
    (written,) = load_gltf(out).json["animations"]
    outputs = {
        written["samplers"][c["sampler"]]["output"]
        for c in written["channels"]
        if c["target"]["path"] == "rotation"
    }
    assert len(outputs) == 1


def _one_animation_view(src: Path, out: Path) -> None:
    """`src` with every animation accessor moved into one shared buffer view (as
    gltf-transform writes them), 16-byte aligned."""
    doc = load_gltf(src)
    users = sorted(
        {s[k] for a in doc.json["animations"] for s in a["samplers"] for k in ("input", "output")}
    )
    blob = bytearray()
    for i in users:
        acc = doc.json["accessors"][i]
        payload = np.ascontiguousarray(doc.read_accessor(i), dtype=np.float32).tobytes()
        blob.extend(b"\0" * (-len(blob) % 16))
        acc["byteOffset"] = len(blob)
        blob.extend(payload)
        acc["componentType"] = 5126
        acc.pop("normalized", None)
    doc.buffers.append(bytes(blob))
    doc.json["buffers"].append({"byteLength": len(blob)})
    doc.json["bufferViews"].append({"buffer": len(doc.buffers) - 1, "byteLength": len(blob)})
    for i in users:
        doc.json["accessors"][i]["bufferView"] = len(doc.json["bufferViews"]) - 1
    doc.save(str(out))


@pytest.mark.gltf_baseline(ASSETS / "CesiumMilkTruck" / "CesiumMilkTruck.gltf")
def test_a_shared_animation_view_keeps_only_live_bytes(tmp_path: Path):
    """All animation accessors in one buffer view: convert rewrites the sign-fixed rotations
    and keeps the times, so the view is still used; it keeps only the live accessors'
    bytes (the old rotations stayed, nearly doubling the animation data)."""
    src = tmp_path / "shared.glb"
    _one_animation_view(ASSETS / "CesiumMilkTruck" / "CesiumMilkTruck.gltf", src)
    out = tmp_path / "out.glb"
    result = run("convert", str(src), "-o", str(out))
    assert result.exit_code == 0 and "sign flips" in result.output
    after = load_gltf(out)
    for v, view in enumerate(after.json["bufferViews"]):
        spans = sorted(
            (
                a.get("byteOffset", 0),
                a.get("byteOffset", 0)
                + 4 * a["count"] * {"SCALAR": 1, "VEC3": 3, "VEC4": 4}.get(a["type"], 0),
            )
            for a in after.json["accessors"]
            if a.get("bufferView") == v
            and a["componentType"] == 5126
            and a["type"] in ("SCALAR", "VEC4")
        )
        if not spans or any(
            a.get("bufferView") == v and a["type"] not in ("SCALAR", "VEC4")
            for a in after.json["accessors"]
        ):
            continue
        used = 0
        end = 0
        for start, stop in spans:
            used += max(0, stop - max(start, end))
            end = max(end, stop)
        assert view["byteLength"] - used < 16 * len(spans), v
    before = load_gltf(src)
    for key in ("nodes", "meshes", "materials"):
        assert after.json[key] == before.json[key]
    a, b = read_clips(before), read_clips(after)
    assert_same_animation(a, b, rotation_deg=2e-4)


@pytest.mark.parametrize("gap", [b"\0\0", b"XY"])
def test_packing_keeps_offsets_and_zeroes_the_gaps_between_ranges(gap: bytes):
    """A buffer's ranges keep their offsets modulo 16 and nothing but zeros lies between
    them, whether the buffer is rebuilt or (its ranges already in place, zeros between
    them: one just written) kept as it is; a range that must move does, and its view
    follows."""
    from quatanim.io.gltf_doc import GltfDocument
    from quatanim.io.gltf_rewrite import _pack_buffers

    data = b"A" * 10 + gap + b"B" * 8
    doc = GltfDocument(
        {
            "buffers": [{"byteLength": len(data)}, {"byteLength": 40}],
            "bufferViews": [
                {"buffer": 0, "byteLength": 10},
                {"buffer": 0, "byteOffset": 12, "byteLength": 8},
                {"buffer": 1, "byteOffset": 36, "byteLength": 4},
            ],
        },
        [data, b"\1" * 36 + b"CCCC"],
    )
    _pack_buffers(doc)
    assert doc.buffers[0] == b"A" * 10 + b"\0\0" + b"B" * 8
    assert [v.get("byteOffset", 0) for v in doc.json["bufferViews"]] == [0, 12, 4]
    assert doc.buffers[1] == b"\0" * 4 + b"CCCC"  # (36 mod 16 kept: offset 4)
    assert [b["byteLength"] for b in doc.json["buffers"]] == [20, 8]
