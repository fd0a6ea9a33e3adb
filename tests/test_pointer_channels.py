"""KHR_animation_pointer channels: kept as they are by the commands that leave time alone,
retimed with their animation by `retime` (keys kept).

The files are BoxAnimated with three pointer channels added: its material's base color
(VEC4, LINEAR, sharing the input accessor of a node channel), its roughness (SCALAR, STEP,
longer than the node channels) and its metalness (SCALAR, CUBICSPLINE). The output's
pointer channels are played by an evaluator of their own (numpy's interp, a step lookup, the
spec's cubic Hermite written out) and compared with the source's at the mapped times.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_write import BinaryWriter

from .conftest import ASSETS

BOX = ASSETS / "BoxAnimated" / "BoxAnimated.glb"
EXT = "KHR_animation_pointer"
COLOR = "/materials/0/pbrMetallicRoughness/baseColorFactor"
ROUGH = "/materials/0/pbrMetallicRoughness/roughnessFactor"
METAL = "/materials/0/pbrMetallicRoughness/metallicFactor"


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _pointer_channel(sampler: int, pointer: str) -> dict:
    return {
        "sampler": sampler,
        "target": {"path": "pointer", "extensions": {EXT: {"pointer": pointer}}},
    }


@pytest.fixture
def pointed(tmp_path: Path) -> Path:
    doc = load_gltf(BOX)
    anim = doc.json["animations"][0]
    shared_input = anim["samplers"][0]["input"]
    shared_times = doc.read_accessor(shared_input)[:, 0]
    writer = BinaryWriter(doc)
    n = shared_times.size
    colors = np.stack(
        [np.linspace(0, 1, n), np.linspace(1, 0, n), np.full(n, 0.5), np.ones(n)], axis=1
    )
    rough_t = np.array([0.0, 1.0, 2.5, 4.0], dtype=np.float32)
    rough_v = np.array([0.2, 0.9, 0.4, 0.6], dtype=np.float32)
    metal_t = np.array([0.5, 1.5, 3.0], dtype=np.float32)
    # (in-tangent, value, out-tangent) per key, per second
    metal_v = np.array([[0.0, 0.1, 0.8], [0.3, 0.7, -0.2], [-0.5, 0.2, 0.0]], dtype=np.float32)
    samplers = anim["samplers"]
    samplers.append(
        {"input": shared_input, "output": writer.add_accessor(colors.astype(np.float32), "VEC4")}
    )
    samplers.append(
        {
            "input": writer.add_accessor(rough_t, "SCALAR", with_bounds=True),
            "output": writer.add_accessor(rough_v, "SCALAR"),
            "interpolation": "STEP",
        }
    )
    samplers.append(
        {
            "input": writer.add_accessor(metal_t, "SCALAR", with_bounds=True),
            "output": writer.add_accessor(metal_v.reshape(-1), "SCALAR"),
            "interpolation": "CUBICSPLINE",
        }
    )
    writer.finish()
    k = len(samplers)
    anim["channels"] += [
        _pointer_channel(k - 3, COLOR),
        _pointer_channel(k - 2, ROUGH),
        _pointer_channel(k - 1, METAL),
    ]
    doc.json.setdefault("extensionsUsed", []).append(EXT)
    path = tmp_path / "pointed.glb"
    doc.save(str(path))
    return path


def _hermite(t: np.ndarray, v: np.ndarray, s: np.ndarray) -> np.ndarray:
    """glTF CUBICSPLINE of scalar keys v (n, 3): in-tangent, value, out-tangent per second;
    NaN outside the keys."""
    i = np.clip(np.searchsorted(t, s, side="right") - 1, 0, t.size - 2)
    td = t[i + 1] - t[i]
    u = (s - t[i]) / td
    out = (
        (2 * u**3 - 3 * u**2 + 1) * v[i, 1]
        + td * (u**3 - 2 * u**2 + u) * v[i, 2]
        + (-2 * u**3 + 3 * u**2) * v[i + 1, 1]
        + td * (u**3 - u**2) * v[i + 1, 0]
    )
    return np.where((s >= t[0]) & (s <= t[-1]), out, np.nan)


def _played(path: Path, pointer: str):
    """The pointer channel's curve, evaluated without quatanim's interpolation."""
    doc = load_gltf(path)
    (anim,) = doc.json["animations"]
    (channel,) = [
        c
        for c in anim["channels"]
        if c["target"].get("extensions", {}).get(EXT, {}).get("pointer") == pointer
    ]
    sampler = anim["samplers"][channel["sampler"]]
    t = doc.read_accessor(sampler["input"])[:, 0]
    v = doc.read_accessor(sampler["output"])
    kind = sampler.get("interpolation", "LINEAR")
    if kind == "CUBICSPLINE":
        v = v.reshape(t.size, 3, -1)
        return t, v, lambda s: _hermite(t, v[:, :, 0], s)
    if kind == "STEP":
        return t, v, lambda s: v[np.clip(np.searchsorted(t, s, side="right") - 1, 0, None), 0]
    return t, v, lambda s: np.stack([np.interp(s, t, v[:, c]) for c in range(v.shape[1])], axis=1)


def test_pointer_channels_are_kept_by_convert_and_resample(tmp_path: Path, pointed: Path):
    for args in (["convert"], ["resample", "--tolerance", "0.1"]):
        out = tmp_path / f"{args[0]}.glb"
        assert run(args[0], pointed, "-o", out, *args[1:]).exit_code == 0
        for pointer in (COLOR, ROUGH, METAL):
            t0, v0, _ = _played(pointed, pointer)
            t1, v1, _ = _played(out, pointer)
            assert np.array_equal(t0, t1) and np.array_equal(v0, v1)


@pytest.mark.parametrize(
    "options, mapping",
    [
        (["--speed", "2"], lambda s: s / 2),
        (["--offset", "1.5"], lambda s: s + 1.5),
        (["--duration", "8"], lambda s: s * 2),  # the animation spans 0-4 s (roughness)
    ],
    ids=["speed", "offset", "duration"],
)
def test_retime_moves_pointer_channels_with_the_rest(
    tmp_path: Path, pointed: Path, options: list, mapping
):
    out = tmp_path / "out.glb"
    result = run("retime", pointed, "-o", out, *options)
    assert result.exit_code == 0, result.output
    s = (np.arange(400) + 0.5) / 100
    for pointer in (COLOR, ROUGH, METAL):
        _, _, source = _played(pointed, pointer)
        t, v, output = _played(out, pointer)
        np.testing.assert_allclose(output(mapping(s)), source(s), atol=2e-6, equal_nan=True)


def test_retime_trims_pointer_channels_with_exact_boundary_keys(tmp_path: Path, pointed: Path):
    out = tmp_path / "trim.glb"
    result = run("retime", pointed, "-o", out, "--start", "0.7", "--end", "2.2")
    assert result.exit_code == 0, result.output
    s = 0.7 + (np.arange(300) + 0.5) * 1.5 / 300  # (not on a STEP key: float32 moves it)
    for pointer in (COLOR, ROUGH, METAL):
        _, _, source = _played(pointed, pointer)
        t, _, output = _played(out, pointer)
        assert t[0] == pytest.approx(0.0) and t[-1] == pytest.approx(1.5, abs=1e-6)
        np.testing.assert_allclose(output(s - 0.7), source(s), atol=2e-6)


@pytest.mark.gltf_invalid_ok
def test_a_pointer_sampler_that_cannot_be_read_is_an_error_when_retimed(
    tmp_path: Path, pointed: Path
):
    doc = load_gltf(pointed)
    sampler = doc.json["animations"][0]["samplers"][-2]
    rough_input = doc.json["accessors"][sampler["input"]]
    rough_input["count"] = 5  # beyond its buffer view
    bad = tmp_path / "bad.glb"
    doc.save(str(bad))
    result = run("retime", bad, "-o", tmp_path / "x.glb", "--speed", "2")
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {bad}: /accessors/")
    assert not (tmp_path / "x.glb").exists()


def test_onto_keeps_the_pointer_channels_a_csv_cannot_carry(tmp_path: Path, pointed: Path):
    """`convert model.glb -o anim.csv`, edit, `convert anim.csv --onto model.glb`: the
    animation replaced keeps its KHR_animation_pointer channels (they were dropped)."""
    csv = tmp_path / "anim.csv"
    assert run("convert", pointed, "-o", csv).exit_code == 0
    out = tmp_path / "onto.glb"
    result = run("convert", csv, "--onto", pointed, "-o", out)
    assert result.exit_code == 0, result.output
    assert "replaced the existing animation" in result.output
    for pointer in (COLOR, ROUGH, METAL):
        t0, v0, _ = _played(pointed, pointer)
        t1, v1, _ = _played(out, pointer)
        assert np.array_equal(t0, t1) and np.array_equal(v0, v1)
    (anim,) = load_gltf(out).json["animations"]
    assert sum("node" in c["target"] for c in anim["channels"]) == 2  # the CSV's two tracks


def test_info_lists_pointer_channels(pointed: Path):
    import json

    result = run("info", pointed, "--json")
    assert result.exit_code == 0
    (anim,) = json.loads(result.output)["animations"]
    rows = anim["pointer_channels"]
    assert [r["pointer"] for r in rows] == [COLOR, ROUGH, METAL]
    assert [r["interpolation"] for r in rows] == ["LINEAR", "STEP", "CUBICSPLINE"]
    assert [r["keys"] for r in rows][1:] == [4, 3]
    assert anim["end"] == pytest.approx(4.0)  # the roughness channel is the longest
    text = run("info", pointed).output
    assert "2 channels and 3 KHR_animation_pointer" in text
    assert any(line.split()[:3] == [ROUGH, "pointer", "STEP"] for line in text.splitlines())


@pytest.mark.parametrize("command", [["convert"], ["retime", "--speed", "2"]])
def test_a_csv_output_says_it_leaves_pointer_channels_out(
    tmp_path: Path, pointed: Path, command: list[str]
):
    """A CSV holds node channels only: the pointer channels it cannot carry are named in a
    warning (they were dropped without a word), and the node channels are written."""
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(main, [command[0], str(pointed), "-o", str(out), *command[1:]])
    assert result.exit_code == 0, result.output
    doc = load_gltf(pointed)
    count = sum(
        1
        for anim in doc.json["animations"]
        for ch in anim["channels"]
        if "node" not in ch["target"]
    )
    assert count == 3
    names = ", ".join(
        repr(a["name"]) if isinstance(a.get("name"), str) else f"#{n}"
        for n, a in enumerate(doc.json["animations"])
        if any("node" not in ch["target"] for ch in a["channels"])
    )
    assert (
        f"warning: {pointed}: {count} KHR_animation_pointer channel(s) (animation(s) {names}) "
        "are not written: a CSV holds node channels only; expected a glTF output to keep them"
    ) in result.output
    assert out.read_text().count("\n") > 1
