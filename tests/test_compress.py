"""Compressed animation data (issue #10): what a player decodes stays within the certified
bound, the files are valid glTF that three.js plays as quatanim evaluates them, the layout
chosen is the smallest tried, and everything the command does not change passes through.

Decoders other than quatanim's model: the QUATERNION filter as the spec's pseudo-code writes
it (written here, rounding halves away from zero, the squares summed in its order), the
meshopt package and npm meshoptimizer (tools/meshopt_codec.mjs), and three.js
(tools/three_play.mjs); errors are measured densely with scipy's Slerp.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quatanim import _certify, interp, quat
from quatanim._certify import Codec
from quatanim.compress import compress_clip
from quatanim.errors import OptionError
from quatanim.io.gltf_bytes import accessor_encoding, animation_bytes
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips, read_skeleton
from quatanim.model import Clip, Track
from quatanim.ops import fix_clip_signs
from quatanim.options import CompressOptions, ResampleOptions

from .conftest import ASSETS
from .strategies import PROPERTY
from .test_meshopt import (
    _THREE_PROPERTY,
    _mesh_accessors,
    _play_times,
    assert_passes_through,
    run,
    run_js_codec,
    run_three,
    sampler_outputs,
)

FOX = ASSETS / "Fox" / "Fox.glb"
CESIUM_MAN = ASSETS / "CesiumMan" / "CesiumMan.glb"
BRAINSTEM = ASSETS / "BrainStem" / "BrainStem.threejs-reexport.glb"
INTERPOLATION = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
MORPH = ASSETS / "AnimatedMorphCube" / "glTF" / "AnimatedMorphCube.gltf"
CUBE = ASSETS / "AnimatedCube" / "AnimatedCube.gltf"
RAD = math.radians
MODES = [
    ["--compress", "quantize"],
    ["--compress", "meshopt"],
    ["--compress", "meshopt", "--meshopt-extension", "khr"],
]
MODE_IDS = ["quantize", "meshopt-ext", "meshopt-khr"]


# -- decoders written from the spec ------------------------------------------------------------
def spec_quat_decode(codes: np.ndarray) -> np.ndarray:
    """The QUATERNION filter as the spec's pseudo-code decodes it (float32, x / one * range,
    1 - x*x - y*y - z*z in that order, round halves away from zero): int16 (n, 4)."""
    c = np.asarray(codes, dtype=np.int64)
    f32 = np.float32
    one = (c[:, 3] | 3).astype(f32)
    rng = f32(1.0) / np.sqrt(f32(2.0), dtype=f32)
    x, y, z = (c[:, j].astype(f32) / one * rng for j in range(3))
    ww = f32(1.0) - x * x - y * y - z * z
    w = np.sqrt(np.maximum(f32(0.0), ww), dtype=f32)

    def rnd(v: np.ndarray) -> np.ndarray:
        p = (v * f32(32767.0)).astype(np.float64)
        return (np.sign(p) * np.floor(np.abs(p) + 0.5)).astype(np.int64)

    out = np.zeros((len(c), 4), dtype=np.int64)
    qc = c[:, 3] & 3
    rows = np.arange(len(c))
    for j, v in enumerate((x, y, z)):
        out[rows, (qc + 1 + j) & 3] = rnd(v)
    out[rows, qc] = rnd(w)
    return out


def player_keys(codec: Codec, codes: np.ndarray) -> np.ndarray:
    """What a player holds for stored rotation codes, decoded without quatanim: floats."""
    if codec.value == _certify.QUAT:
        return spec_quat_decode(codes) / 32767.0
    if codec.value == _certify.SNORM16:
        return np.maximum(codes / 32767.0, -1.0)
    if codec.value == _certify.SNORM8:
        return np.maximum(codes / 127.0, -1.0)
    return np.asarray(codes, dtype=np.float64)


def gltf_slerp(times: np.ndarray, keys: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The glTF formula on raw (not normalized) keys, as three.js's slerpFlat does, then
    normalized."""
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t - times[i]) / (times[i + 1] - times[i]), 0, 1)
    a, b = keys[i], keys[i + 1]
    dot = np.sum(a * b, axis=1)
    sign = np.where(dot < 0, -1.0, 1.0)
    cos = np.abs(dot)
    sin2 = 1 - cos * cos
    safe = sin2 > np.finfo(float).eps
    ang = np.arctan2(np.sqrt(np.where(safe, sin2, 1)), cos)
    s0 = np.where(safe, np.sin((1 - u) * ang) / np.sqrt(np.where(safe, sin2, 1)), 1 - u)
    s1 = np.where(safe, np.sin(u * ang) / np.sqrt(np.where(safe, sin2, 1)), u) * sign
    out = s0[:, None] * a + s1[:, None] * b
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def dense_error(src_t, src_q, out_t, out_keys, samples: int = 4000) -> float:
    """Max angle (rad) between the source slerp and both players' curves over the keys:
    scipy's Slerp of the normalized keys and the glTF formula on the raw ones."""
    t = np.unique(np.concatenate([np.linspace(src_t[0], src_t[-1], samples), src_t, out_t]))
    src = Slerp(src_t, Rotation.from_quat(src_q))(t)
    worst = 0.0
    if len(out_t) == 1:
        const = Rotation.from_quat(np.repeat(out_keys[:1], len(t), axis=0))
        return float((src.inv() * const).magnitude().max())
    played = Slerp(out_t, Rotation.from_quat(out_keys))(np.clip(t, out_t[0], out_t[-1]))
    worst = float((src.inv() * played).magnitude().max())
    raw = Rotation.from_quat(gltf_slerp(out_t, out_keys, np.clip(t, out_t[0], out_t[-1])))
    return max(worst, float((src.inv() * raw).magnitude().max()))


@st.composite
def rotation_tracks(draw):
    """Sign-continuous unit keys at float32 times: smooth turns, noise and sharp corners."""
    n = draw(st.integers(2, 40))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    dt = rng.uniform(0.01, 0.2, size=n - 1)
    times = np.concatenate([[0.0], np.cumsum(dt)]).astype(np.float32).astype(np.float64)
    speed = rng.uniform(0.1, 6.0)
    steps = rng.normal(size=(n, 3)) * speed * np.concatenate([[0], dt])[:, None]
    rotvec = np.cumsum(steps, axis=0) + rng.normal(size=3)
    q = Rotation.from_rotvec(rotvec).as_quat()
    q, _ = quat.fix_signs(q)
    return times, q


CODECS = [
    Codec(_certify.QUAT, 4),
    Codec(_certify.QUAT, 8),
    Codec(_certify.QUAT, 11),
    Codec(_certify.QUAT, 16),
    Codec(_certify.SNORM16),
    Codec(_certify.SNORM8),
    Codec(_certify.QUAT, 12, time_snap=0.02),
    Codec(_certify.SNORM16, time_step=2.0**-7),
]


@settings(PROPERTY, max_examples=25)
@given(rotation_tracks(), st.sampled_from(range(len(CODECS))), st.sampled_from([0.05, 0.5, 3.0]))
def test_certificate_holds_on_what_players_decode(track, which, tol_deg):
    """Keys placed with each codec: the curves players make of the decoded keys (decoded
    from the spec, not by quatanim) never leave the certified bound."""
    times, q = track
    codec = CODECS[which]
    rates = _certify.source_rates(times, q)
    tol = RAD(tol_deg)
    out_t, codes, err, _, rounding = _certify.greedy_stored(
        _certify.ROTATION, times, q, rates, tol, codec, max_step=RAD(179.98), bisect_steps=8
    )
    keys = player_keys(codec, codes)
    measured = dense_error(times, q, out_t, keys)
    assert measured <= err + 1e-9, (measured, err)
    assert out_t[0] == times[0] and (len(out_t) == 1 or out_t[-1] == times[-1])
    assert np.all(np.diff(out_t) > 0) and np.array_equal(out_t, out_t.astype(np.float32))
    if codec.time_step:
        inner = out_t[1:-1] / codec.time_step
        on_lattice = np.isclose(inner, np.round(inner), rtol=0, atol=1e-9)
        at_source = np.isin(out_t[1:-1], times)
        assert np.all(on_lattice | at_source)
    # The certificate of the stored output (every segment again) is a bound as well.
    cert, _ = _certify.certify_output_rotation(
        times, q, rates, out_t, codes, False, RAD(1e-4), codec
    )
    assert measured <= cert + 1e-9
    assert rounding >= 0


@settings(PROPERTY, max_examples=20)
@given(
    st.integers(2, 30),
    st.integers(0, 2**32 - 1),
    st.sampled_from(["exp", "unorm16", "unorm8", "snorm16"]),
)
def test_vector_codecs_certify_exactly(n, seed, kind):
    """Translation (EXPONENTIAL) and weights (normalized integers): the decoded piecewise
    linear curve is within the certified error at every sample."""
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 0.3, size=n)).astype(np.float32).astype(np.float64)
    width = 3 if kind == "exp" else 2
    lo = -1 if kind == "snorm16" else 0
    values = np.cumsum(rng.normal(size=(n, width)) * 0.05, axis=0)
    values = np.clip(values - values.min() + lo, lo, 1.0) if kind != "exp" else values * 40
    codec = {
        "exp": Codec(_certify.EXP, steps=(2.0**-9,) * 3),
        "unorm16": Codec(_certify.UNORM16),
        "unorm8": Codec(_certify.UNORM8),
        "snorm16": Codec(_certify.SNORM16),
    }[kind]
    tol = 3e-3
    out_t, codes, err, _, _ = _certify.greedy_stored(
        _certify.VECTOR, times, values, None, tol, codec, mode=0, bisect_steps=8
    )
    if kind == "exp":
        decoded = codes * 2.0**-9  # the filter's decode: m * 2^e, exact
    else:
        scale = {"unorm16": 65535.0, "unorm8": 255.0, "snorm16": 32767.0}[kind]
        decoded = np.maximum(codes / scale, -1.0)
    t = np.linspace(times[0], times[-1], 3000)
    src = np.stack([np.interp(t, times, values[:, c]) for c in range(width)], axis=1)
    if len(out_t) == 1:
        out = np.repeat(decoded[:1], len(t), axis=0)
    else:
        out = np.stack([np.interp(t, out_t, decoded[:, c]) for c in range(width)], axis=1)
    assert float(np.linalg.norm(src - out, axis=1).max()) <= err + 1e-12


def test_quaternion_filter_decode_matches_meshoptimizer_and_the_spec():
    """quatanim's model of the QUATERNION filter decodes every code as the meshopt package
    and npm meshoptimizer do; where a product sits on a rounding tie (so decoders may
    differ by one unit), the key's spread says so."""
    import meshopt

    rng = np.random.default_rng(5)
    requests = []
    cases = []
    for bits in (4, 7, 10, 12, 16):
        sf = (1 << (bits - 1)) - 1
        # Valid codes, as the encoder makes them: the left-out component is the largest.
        q = rng.normal(size=(3000, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        codes = _certify.encode_keys(_certify.ROTATION, q, Codec(_certify.QUAT, bits))
        raw = codes.astype(np.int16)
        stream = meshopt.encode_vertex_buffer_level(raw, 2, 0)
        ours, _, spread = _certify.decode_keys(_certify.ROTATION, codes, Codec(_certify.QUAT, bits))
        ours_i = np.rint(ours * 32767).astype(np.int64)
        py = meshopt.decode_gltf_buffer(stream, len(raw), 8, "ATTRIBUTES", "QUATERNION")
        py = py.view(np.int16).reshape(-1, 4).astype(np.int64)
        spec = spec_quat_decode(codes)
        cases.append((ours_i, py, spec, spread))
        requests.append(
            {
                "op": "decode",
                "source": __import__("base64").b64encode(stream).decode(),
                "count": len(raw),
                "stride": 8,
                "mode": "ATTRIBUTES",
                "filter": "QUATERNION",
            }
        )
        assert np.all(np.abs(codes[:, :3]) <= sf)
    results = run_js_codec(requests)
    flagged = 0
    for (ours_i, py, spec, spread), res in zip(cases, results, strict=True):
        js = np.frombuffer(__import__("base64").b64decode(res["ok"]), dtype=np.int16)
        js = js.reshape(-1, 4).astype(np.int64)
        for theirs in (py, js, spec):
            diff = np.abs(theirs - ours_i).max(axis=1)
            assert diff.max() <= 1
            assert np.all(spread[diff > 0] > 0), "a decoder differs where no tie is flagged"
        flagged += int(np.count_nonzero(spread))
        assert np.array_equal(py, js)
    assert flagged > 0


def test_rotation_rounding_bound_holds():
    """The precision search's bound on a key's rounding (compress.rotation_rounding_bound)
    holds for the encoder on many random rotations at every precision."""
    from quatanim.compress import rotation_rounding_bound

    rng = np.random.default_rng(3)
    q = rng.normal(size=(20000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    for bits in range(4, 17):
        codec = Codec(_certify.QUAT, bits)
        decoded, lengths, _ = _certify.decode_keys(
            _certify.ROTATION, _certify.encode_keys(_certify.ROTATION, q, codec), codec
        )
        err = quat.angle_between(decoded / lengths[:, None], q).max()
        assert err <= rotation_rounding_bound(bits), bits


# -- files: valid, played by three.js as quatanim evaluates them -----------------------------
@pytest.mark.parametrize("mode", MODES, ids=MODE_IDS)
@pytest.mark.parametrize(
    "src",
    [
        pytest.param(FOX, id="Fox"),
        pytest.param(CESIUM_MAN, id="CesiumMan", marks=pytest.mark.gltf_baseline(CESIUM_MAN)),
        pytest.param(INTERPOLATION, id="InterpolationTest"),
        pytest.param(MORPH, id="AnimatedMorphCube"),
        pytest.param(CUBE, id="AnimatedCube"),
    ],
)
def test_every_mode_plays_in_three_like_quatanim(tmp_path: Path, src: Path, mode: list[str]):
    """Resampled and compressed: valid glTF (the validator runs after the test), three.js
    decodes the tracks quatanim reads back (to float32) and plays them as quatanim
    evaluates them, and the measured error stays within the reported bound."""
    out = tmp_path / "out.glb"
    report = tmp_path / "report.json"
    result = run("resample", src, "-o", out, "--tolerance", "0.5", "--report", report, *mode)
    assert result.exit_code == 0, result.output
    doc = load_gltf(out)
    used = doc.json.get("extensionsUsed", [])
    ext = {"quantize": None, "meshopt-ext": "EXT_meshopt_compression"}.get(
        "quantize" if "quantize" in mode else ("meshopt-khr" if "khr" in mode else "meshopt-ext"),
        "KHR_meshopt_compression",
    )
    compressed_views = [v for v in doc.json["bufferViews"] if ext in v.get("extensions", {})]
    if ext is None or not compressed_views:  # tiny streams are stored as they decode
        assert not any("meshopt" in e for e in used)
    else:
        assert ext in used and ext in doc.json["extensionsRequired"]
    clips = read_clips(doc)
    tracks = [t for c in clips for t in c.tracks]
    duration = max(float(t.times[-1]) for t in tracks)
    three = run_three(out, _play_times(tracks, duration))
    for clip, tc in zip(clips, three["clips"], strict=True):
        by_key = {(t["node"], t["property"]): t for t in tc["tracks"]}
        tt = np.minimum([f["time"] for f in tc["play"]], tc["duration"])
        played: dict[tuple[int, str], list] = {}
        for frame in tc["play"]:
            for n in frame["nodes"]:
                played.setdefault((n["node"], n["property"]), []).append(n["value"])
        for track in clip.tracks:
            key = (track.node, _THREE_PROPERTY[track.path])
            decoded = by_key[key]
            assert np.array_equal(np.float32(decoded["times"]), track.times.astype(np.float32))
            assert np.allclose(
                np.float32(decoded["values"]), track.values.reshape(-1), rtol=0, atol=1e-7
            )
            ours = interp.sample_track(
                track.times, track.values, track.interpolation, tt, path=track.path
            )
            theirs = np.array(played[key])
            if track.path == "rotation":
                err = quat.angle_between(quat.normalize(ours), quat.normalize(theirs))
                assert err.max() <= 2e-4, (track.target, err.max())  # raw keys vs normalized
            else:
                diff = np.abs(theirs[:, : ours.shape[1]] - ours).max()
                assert diff <= 1e-6 * max(1.0, float(np.abs(ours).max()))
    rows = json.loads(report.read_text())
    assert rows["compression"]["compress"] == mode[1]
    assert rows["animation_bytes"]["out"] == animation_bytes(doc).total
    for row in rows["channels"]:
        assert row["max_error"] <= {"deg": 0.5}.get(row["unit"], 1e-4) + 1e-12
        if row["layout"] != "dropped":
            assert row["encoding"]["compression"] in (ext if compressed_views else None, None)
            assert set(row["budget"]) >= {"tolerance", "value_rounding", "key_placement"}


@pytest.mark.parametrize("mode", MODES[:2], ids=MODE_IDS[:2])
def test_measured_error_within_the_certificate_on_a_real_asset(tmp_path: Path, mode):
    """The rotation error of the decoded output (three.js's values, sampled by scipy) is
    within each channel's reported max error."""
    out = tmp_path / "fox.glb"
    report = tmp_path / "r.json"
    assert run("resample", FOX, "-o", out, "--tolerance", "0.1", "--report", report, *mode)
    rows = {
        (r["animation"], r["target"], r["path"]): r
        for r in json.loads(report.read_text())["channels"]
    }
    src = {(c.name, t.target, t.path): t for c in read_clips(load_gltf(FOX)) for t in c.tracks}
    nodes = load_gltf(out).items("nodes")
    three = run_three(out)
    seen = 0
    for clip in three["clips"]:
        for t in clip["tracks"]:
            if t["property"] != "quaternion":
                continue
            key = (clip["name"], nodes[t["node"]]["name"], "rotation")
            s = src[key]
            keys = np.asarray(t["values"]).reshape(-1, 4)
            measured = dense_error(s.times, quat.normalize(s.values), np.asarray(t["times"]), keys)
            assert math.degrees(measured) <= rows[key]["max_error"] + 1e-7
            seen += 1
    assert seen >= 50


def test_reader_decodes_compressed_output_as_three(tmp_path: Path):
    """A compressed file read back by quatanim gives the values three.js decodes."""
    out = tmp_path / "brain.glb"
    assert run("resample", BRAINSTEM, "-o", out, "--tolerance", "0.2", "--compress", "meshopt")
    clips = read_clips(load_gltf(out))
    three = run_three(out)
    for clip, tc in zip(clips, three["clips"], strict=True):
        by_key = {(t["node"], t["property"]): t for t in tc["tracks"]}
        for track in clip.tracks:
            t = by_key[(track.node, _THREE_PROPERTY[track.path])]
            assert np.array_equal(np.float32(t["times"]), track.times.astype(np.float32))
            assert np.allclose(np.float32(t["values"]), track.values.reshape(-1), atol=1e-7)


gltf_baseline_brainstem = pytest.mark.gltf_baseline(BRAINSTEM)
test_reader_decodes_compressed_output_as_three = gltf_baseline_brainstem(
    test_reader_decodes_compressed_output_as_three
)


# -- layouts -------------------------------------------------------------------------------------
def _clip(tracks: list[Track]) -> Clip:
    return Clip("a", tracks)


def _rot_track(name: str, node: int, times: np.ndarray, rotvec: np.ndarray) -> Track:
    q, _ = quat.fix_signs(Rotation.from_rotvec(rotvec).as_quat())
    return Track(name, "rotation", times.astype(np.float32).astype(np.float64), q, node=node)


def layout_cases() -> dict[str, Clip]:
    rng = np.random.default_rng(9)
    t = np.arange(240) / 30.0
    # Dense noisy keys no key of which can go: every key kept wins.
    noisy = [
        _rot_track(f"n{j}", j, t, np.cumsum(rng.normal(size=(240, 3)) * 0.05, axis=0))
        for j in range(6)
    ]
    # Smooth channels densely keyed (120 fps), each needing few keys, in different places:
    # per-channel keys win.
    smooth = []
    t120 = np.arange(600) / 120.0
    for j in range(6):
        f = 0.1 + 0.17 * j
        wave = np.stack([0.6 * np.sin(2 * np.pi * f * t120 + j), 0.2 * t120, 0 * t120], 1)
        smooth.append(_rot_track(f"s{j}", j, t120, wave))
    # Many channels moving together in piecewise-linear bursts at shared frames: one shared
    # set of frames wins (the per-channel keys' times would be stored once per channel).
    shared = []
    knots = np.sort(rng.choice(np.arange(1, 239), size=40, replace=False))
    base = np.zeros((240, 3))
    pts = rng.normal(size=(42, 3)) * 0.6
    for k in range(3):
        base[:, k] = np.interp(np.arange(240), np.concatenate([[0], knots, [239]]), pts[:, k])
    for j in range(20):
        shared.append(_rot_track(f"h{j}", j, t, base * (1 + 0.05 * j)))
    return {"all-keys": _clip(noisy), "per-channel": _clip(smooth), "shared-frames": _clip(shared)}


@pytest.mark.parametrize("expected", ["all-keys", "per-channel", "shared-frames"])
@pytest.mark.parametrize("compress", ["quantize", "meshopt"])
def test_the_chosen_layout_is_the_smallest_tried(
    expected: str, compress: str, monkeypatch: pytest.MonkeyPatch
):
    clip = layout_cases()[expected]
    done = compress_clip(clip, ResampleOptions(tolerance_deg=0.1), CompressOptions(compress))
    tried = done.animation.tried
    assert done.animation.layout == min(tried, key=tried.get)
    assert done.animation.bytes == tried[done.animation.layout]
    assert done.animation.layout == expected, tried
    assert "per-channel" in tried
    for row in done.reports:
        assert row.max_error <= 0.1 + 1e-12
    # Layouts keyed at frames are skipped when they would need far more keys than the
    # per-channel keys: tried anyway, they store more.
    import quatanim.compress as module

    monkeypatch.setattr(module, "DENSE_KEYS_TRIED", math.inf)
    every = compress_clip(clip, ResampleOptions(tolerance_deg=0.1), CompressOptions(compress))
    assert set(every.animation.tried) >= {"per-channel", "all-keys"}
    assert every.animation.layout == expected, every.animation.tried


def test_fps_keeps_its_grid_with_one_time_accessor(tmp_path: Path):
    out = tmp_path / "fps.glb"
    assert run("resample", FOX, "-o", out, "--fps", "10", "--compress", "meshopt")
    doc = load_gltf(out)
    for anim in doc.json["animations"]:
        inputs = {s["input"] for s in anim["samplers"]}
        assert len(inputs) <= 2  # the grid (and one key of constant channels)


# -- determinism, pass-through, options, info ----------------------------------------------------
@pytest.mark.parametrize("mode", MODES, ids=MODE_IDS)
def test_same_bytes_twice_and_everything_else_passes_through(tmp_path: Path, mode):
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    for out in (a, b):
        result = run("resample", CESIUM_MAN, "-o", out, "--tolerance", "0.1", *mode)
        assert result.exit_code == 0, result.output
    assert a.read_bytes() == b.read_bytes()
    src, dst = load_gltf(CESIUM_MAN), load_gltf(a)
    pairs = [
        (x, y) for (_, x), (_, y) in zip(_mesh_accessors(src), _mesh_accessors(dst), strict=True)
    ]
    assert_passes_through(src, dst, pairs)
    # The JSON outside animation data is unchanged (accessor indices aside: fewer animation
    # accessors move later ones down, and their data is compared above).
    skip = {
        "animations",
        "accessors",
        "bufferViews",
        "buffers",
        "images",
        "extensionsUsed",
        "extensionsRequired",
        "skins",
    }
    assert {k: v for k, v in src.json.items() if k not in skip} == {
        k: v for k, v in dst.json.items() if k not in skip
    }
    assert [
        {k: v for k, v in s.items() if k != "inverseBindMatrices"} for s in src.json["skins"]
    ] == [{k: v for k, v in s.items() if k != "inverseBindMatrices"} for s in dst.json["skins"]]
    assert (
        "animation bytes 40,128 -> "
        in run("resample", CESIUM_MAN, "-o", tmp_path / "c.glb", *mode).output
    )


test_same_bytes_twice_and_everything_else_passes_through = pytest.mark.gltf_baseline(CESIUM_MAN)(
    test_same_bytes_twice_and_everything_else_passes_through
)


@pytest.mark.parametrize(
    "args,message",
    [
        (["--rotation-bits", "12"], "--rotation-bits needs --compress"),
        (["--meshopt-extension", "khr"], "--meshopt-extension needs --compress meshopt"),
        (["--compress", "quantize", "--rotation-bits", "12"], "expected 8 or 16"),
        (["--compress", "quantize", "--translation-bits", "12"], "needs --compress meshopt"),
        (["--compress", "meshopt", "--weights-bits", "12"], "expected 8 or 16"),
        (["--compress", "meshopt", "--rotation-bits", "3"], "--rotation-bits"),
        (["--compress", "zip"], "--compress"),
    ],
)
def test_contradictory_options_are_usage_errors(tmp_path: Path, args, message):
    result = run("resample", FOX, "-o", tmp_path / "x.glb", *args)
    assert result.exit_code == 2
    assert message in result.output
    with pytest.raises(OptionError):
        CompressOptions(
            **{
                "--rotation-bits": {"rotation_bits": 12},
                "--meshopt-extension": {"meshopt_extension": "khr"},
            }.get(args[0], {"compress": "meshopt", "rotation_bits": 3})
        )


@pytest.mark.gltf_baseline(CESIUM_MAN)
@pytest.mark.parametrize("mode", MODES[:2], ids=MODE_IDS[:2])
def test_distance_tolerance_holds_on_what_players_decode(tmp_path: Path, mode):
    """--distance-tolerance with --compress: the skinned mesh posed by the decoded keys (the
    reader decodes as three.js does: `test_reader_decodes_compressed_output_as_three`)
    stays within D at dense times, by an evaluator independent of the certificate (skinning
    by hand); `validate --reference` accepts it; and it stores fewer bytes than float32
    keys placed within the same distance."""
    from .test_posed import _dense, _skin, _world

    out, plain = tmp_path / "out.glb", tmp_path / "plain.glb"
    report_path = tmp_path / "report.json"
    args = ["--distance-tolerance", "0.1%"]
    result = run("resample", CESIUM_MAN, "-o", out, *args, *mode, "--report", report_path)
    assert result.exit_code == 0, result.output
    assert run("resample", CESIUM_MAN, "-o", plain, *args).exit_code == 0
    report = json.loads(report_path.read_text())
    (entry,) = report["distance"]
    assert entry["bound"] <= entry["tolerance"] == pytest.approx(0.001 * entry["size"])
    doc_in = load_gltf(CESIUM_MAN)
    skeleton = read_skeleton(doc_in)
    (source,) = read_clips(doc_in)
    (decoded,) = read_clips(load_gltf(out))
    t = np.union1d(_dense([source, decoded], per=6), [entry["time"]])
    a = _skin(skeleton, doc_in, _world(skeleton, source, t))
    b = _skin(skeleton, doc_in, _world(skeleton, decoded, t))
    worst = max(float(np.linalg.norm(x - y, axis=-1).max()) for x, y in zip(a, b, strict=True))
    assert worst <= entry["bound"] * (1 + 1e-5)
    assert entry["measured"] >= 0.5 * worst  # the report measures the decoded keys
    stored = animation_bytes(load_gltf(out)).total
    assert stored == report["animation_bytes"]["out"]
    assert (
        stored < 0.6 * animation_bytes(load_gltf(plain)).total
    )  # (float32 outputs share equal arrays)
    check = run("validate", out, "--reference", CESIUM_MAN, "--distance-tolerance", "0.1%", "-q")
    assert check.exit_code == 0, check.output


@pytest.mark.gltf_baseline(FOX)
def test_distance_tolerance_with_compression_tries_every_key_quantized(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    """At a tight distance on dense keys (Fox at 0.01%), keys placed per channel store more
    bytes than every source key quantized (gltfpack's way): the all-keys layout gets its own
    budget search and wins there, within the same distance on what players decode, and
    never stores more than the per-channel search alone."""
    from quatanim import distance

    args = ["--distance-tolerance", "0.01%", "--compress", "meshopt"]
    both, alone = tmp_path / "both.glb", tmp_path / "alone.glb"
    report_path = tmp_path / "report.json"
    result = run("resample", FOX, "-o", both, *args, "--report", report_path)
    assert result.exit_code == 0, result.output
    with monkeypatch.context() as patch:
        patch.setattr(distance, "ALL_KEYS_BRACKET", 0)  # the per-channel search only
        assert run("resample", FOX, "-o", alone, *args).exit_code == 0
    stored = animation_bytes(load_gltf(both)).total
    assert stored < animation_bytes(load_gltf(alone)).total
    report = json.loads(report_path.read_text())
    assert report["animation_bytes"]["out"] == stored
    assert all(e["bound"] <= e["tolerance"] for e in report["distance"])
    check = run("validate", both, "--reference", FOX, "--distance-tolerance", "0.01%", "-q")
    assert check.exit_code == 0, check.output


def test_every_key_kept_collapses_what_one_key_holds():
    """The all-keys layout of --distance-tolerance (`keep_keys` with `collapse`) keeps every
    key of a channel that moves, but stores a channel that one key holds within its
    tolerance (BrainStem's translations and scales move by float noise) as that key, and
    leaves it out when that is the node's rest value, as the other layouts do; its price
    (`channel_bytes`) is what it stores. Without `collapse` (convert) every key stays."""
    from quatanim.compress import channel_bytes

    rng = np.random.default_rng(4)
    t = np.arange(300) / 30.0
    moving = _rot_track("m", 0, t, np.cumsum(rng.normal(size=(300, 3)) * 0.05, axis=0))
    held = np.array([0.1, 0.2, 0.3]) + rng.uniform(-2e-7, 2e-7, (300, 3))  # noise: constant
    at_rest = Track("r", "translation", moving.times, held, node=1)
    elsewhere = Track("e", "translation", moving.times, held + [1.0, 0.0, 0.0], node=2)
    clip = Clip("a", [moving, at_rest, elsewhere])
    options = ResampleOptions(tolerance_deg=0.1, translation_tolerance=1e-5)
    rest = {(1, "translation"): np.array([0.1, 0.2, 0.3])}
    comp = CompressOptions("meshopt")
    done = compress_clip(clip, options, comp, keep_keys=True, collapse=True, rest=rest)
    keys = {e.track.target: e.track.key_count for e in done.tracks}
    assert keys == {"m": 300, "e": 1}  # "r" left out: its node rests there
    for row in done.reports:
        assert row.max_error <= (0.1 if row.path == "rotation" else 1e-5) * (1 + 1e-9)
    kept = compress_clip(clip, options, comp, keep_keys=True, rest=rest)
    assert {e.track.target: e.track.key_count for e in kept.tracks} == {
        "m": 300,
        "r": 300,
        "e": 300,
    }
    prices = channel_bytes(clip, [(i, options) for i in range(3)], comp, keep_keys=True)
    assert prices[1] == prices[2] < prices[0] / 20  # one key against 300


def test_distance_allocation_prices_channels_by_their_bytes():
    """With compression the allocation minimizes bytes: a channel's price at a rung is what
    `channel_bytes` stores it in, and a looser tolerance never costs more bytes there than
    the tightest (so the allocation can always trade slack for bytes)."""
    from quatanim.compress import STREAM_OVERHEAD, channel_bytes

    (clip,) = read_clips(load_gltf(CESIUM_MAN))
    clip = fix_clip_signs(clip)
    rotation = next(i for i, t in enumerate(clip.tracks) if t.path == "rotation")
    comp = CompressOptions(compress="meshopt")
    jobs = [(rotation, ResampleOptions(tolerance_deg=tol)) for tol in (0.005, 0.05, 0.5)]
    sizes = channel_bytes(clip, jobs, comp, threads=1)
    assert sizes == channel_bytes(clip, jobs, comp, threads=2)  # deterministic
    assert sizes[0] >= sizes[1] >= sizes[2] > 0
    alone = [
        compress_clip(
            Clip(clip.name, [clip.tracks[rotation]]), options, comp, threads=1
        ).animation.tried["per-channel"]
        for _, options in jobs
    ]
    # On its own the clip is that one channel plus the fixed cost of its two streams (times,
    # values), which a channel shares with the others in a file.
    assert all(0 <= a - s <= 2 * STREAM_OVERHEAD + 16 for s, a in zip(sizes, alone, strict=True))


def test_convert_tolerances_need_compress(tmp_path: Path):
    result = run("convert", FOX, "-o", tmp_path / "x.glb", "--tolerance", "0.2")
    assert result.exit_code == 2 and "need --compress" in result.output
    result = run("convert", FOX, "-o", tmp_path / "x.csv", "--compress", "quantize")
    assert result.exit_code == 2 and "needs a glTF output" in result.output


@pytest.mark.parametrize("mode", MODES[:2], ids=MODE_IDS[:2])
def test_convert_and_retime_keep_every_key(tmp_path: Path, mode):
    for command, extra in (("convert", []), ("retime", ["--speed", "2"])):
        out = tmp_path / f"{command}.glb"
        result = run(command, FOX, "-o", out, *mode, *extra)
        assert result.exit_code == 0, result.output
        assert "animation bytes 42,336 -> " in result.output
        keys_in = [t.key_count for c in read_clips(load_gltf(FOX)) for t in c.tracks]
        keys_out = [t.key_count for c in read_clips(load_gltf(out)) for t in c.tracks]
        assert keys_in == keys_out


def test_info_shows_bytes_and_encoding(tmp_path: Path):
    out = tmp_path / "fox.glb"
    assert run("resample", FOX, "-o", out, "--compress", "meshopt", "--rotation-bits", "12")
    doc = json.loads(run("info", out, "--json").output)
    assert doc["animation_bytes"] == animation_bytes(load_gltf(out)).total
    assert sum(a["bytes"] for a in doc["animations"]) == doc["animation_bytes"]
    rot = [
        c["encoding"] for a in doc["animations"] for c in a["channels"] if c["path"] == "rotation"
    ]
    assert all(e["filter"] == "QUATERNION" and e["bits"] == 12 for e in rot)
    assert all(e["compression"] == "EXT_meshopt_compression" for e in rot)
    tr = [
        c["encoding"]
        for a in doc["animations"]
        for c in a["channels"]
        if c["path"] == "translation"
    ]
    assert all(e["filter"] in ("EXPONENTIAL", "NONE") for e in tr)
    text = run("info", out).output
    assert "bytes of animation data" in text and "QUATERNION 12b EXT" in text
    plain = json.loads(run("info", FOX, "--json").output)
    assert plain["animation_bytes"] == 42336
    assert plain["animations"][0]["channels"][0]["encoding"]["component_type"] == "FLOAT"


def test_animation_bytes_count_only_animation_views():
    """Fox: 42,336 bytes (the issue's figure): its mesh and skin views do not count."""
    doc = load_gltf(FOX)
    sizes = animation_bytes(doc)
    assert sizes.total == 42336 and sum(sizes.per_animation) == 42336
    for v in sizes.views:
        users = [a for a in doc.json["accessors"] if a.get("bufferView") == v]
        assert users


def test_rest_valued_constant_channels_are_left_out(tmp_path: Path):
    """A channel that stays at its node's own value is dropped (as gltfpack does); the
    report says so, and the node's value keeps it within the tolerance."""
    out = tmp_path / "cm.glb"
    report = tmp_path / "r.json"
    assert run("resample", CESIUM_MAN, "-o", out, "--compress", "quantize", "--report", report)
    rows = json.loads(report.read_text())["channels"]
    dropped = [r for r in rows if r["layout"] == "dropped"]
    assert dropped and all(r["keys_after"] == 0 for r in dropped)
    assert len(read_clips(load_gltf(out))[0].tracks) == len(rows) - len(dropped)


test_rest_valued_constant_channels_are_left_out = pytest.mark.gltf_baseline(CESIUM_MAN)(
    test_rest_valued_constant_channels_are_left_out
)


def test_encoding_of_gltfpack_output_is_read():
    """accessor_encoding on a gltfpack -cc file (rotations QUATERNION at 11 bits)."""
    doc = load_gltf(ASSETS / "Fox" / "Fox.glb")
    enc = accessor_encoding(doc, doc.json["animations"][0]["samplers"][0]["output"])
    assert enc["component_type"] == "FLOAT" and enc["compression"] is None


def test_proxy_sources_compress(tmp_path: Path):
    """CUBICSPLINE and squad sources (dense proxies) compress within the tolerance."""
    clips = [fix_clip_signs(c) for c in read_clips(load_gltf(INTERPOLATION))]
    for clip in clips:
        for method in ("slerp", "squad"):
            done = compress_clip(
                clip, ResampleOptions(tolerance_deg=0.2, method=method), CompressOptions("meshopt")
            )
            for row in done.reports:
                limit = 0.2 if row.path == "rotation" else 1e-4
                assert row.max_error <= limit + 1e-12, row
                if row.interpolation_in == "CUBICSPLINE" and row.interpolation_out == "LINEAR":
                    assert row.bound == "proxy"


def test_a_plan_cache_stores_exactly_what_planning_afresh_stores():
    """--distance-tolerance plans each channel at every rung to price it, then again in each
    stored attempt, through one cache (`compress._prepare`): what is stored, reported and
    priced is the same as without it, a reused channel is a copy (what the layouts change
    on it, dropped channels and report rows, does not leak into the next attempt), and the
    second attempt plans nothing new."""
    from quatanim.compress import channel_bytes

    (clip,) = read_clips(load_gltf(CESIUM_MAN))
    clip = fix_clip_signs(clip)
    comp = CompressOptions("meshopt")
    options = ResampleOptions(tolerance_deg=0.05, translation_tolerance=1e-4)
    rest = {(t.node, t.path): t.values[0] for t in clip.tracks if t.path != "rotation"}
    cache: dict = {}
    for keep in (False, True):
        afresh = compress_clip(clip, options, comp, keep_keys=keep, collapse=keep, rest=rest)
        first = compress_clip(
            clip, options, comp, keep_keys=keep, collapse=keep, rest=rest, cache=cache
        )
        size = len(cache)
        again = compress_clip(
            clip, options, comp, keep_keys=keep, collapse=keep, rest=rest, cache=cache
        )
        assert len(cache) == size > 0
        for done in (first, again):
            assert done.animation.bytes == afresh.animation.bytes
            assert [r.as_dict() for r in done.reports] == [r.as_dict() for r in afresh.reports]
            for a, b in zip(done.tracks, afresh.tracks, strict=True):
                assert a.track.key_count == b.track.key_count
                np.testing.assert_array_equal(a.track.times, b.track.times)
                np.testing.assert_array_equal(a.track.values, b.track.values)
        jobs = [(i, options) for i in range(len(clip.tracks))]
        assert channel_bytes(clip, jobs, comp, keep_keys=keep, cache=cache) == channel_bytes(
            clip, jobs, comp, keep_keys=keep
        )


def test_a_plan_cache_keeps_one_proxy_per_track_where_it_does_not_depend_on_the_tolerance():
    """Through one cache, a LINEAR slerp channel planned at several tolerances (the rungs
    of --distance-tolerance) shares one proxy, the source's own keys, equal to the proxy
    built afresh; a squad channel's dense proxy depends on the tolerance and is built per
    tolerance. Where keys are kept, the float32 plan is shared too."""
    from quatanim.compress import _prepare
    from quatanim.resample import build_proxy

    (clip,) = read_clips(load_gltf(CESIUM_MAN))
    clip = fix_clip_signs(clip)
    track = next(t for t in clip.tracks if t.path == "rotation" and t.key_count > 10)
    comp = CompressOptions("meshopt")
    for method, shared in (("slerp", True), ("squad", False)):
        cache: dict = {}
        proxies = []
        for tol in (0.01, 0.05, 0.2):
            options = ResampleOptions(tolerance_deg=tol, method=method)
            args = (track, options, comp, None, 10**6, False, False, True, 0, False, math.pi)
            ch = _prepare(*args, cache=cache)
            assert ch.proxy is not None
            proxies.append(ch.proxy)
            alone = build_proxy(track, method, math.radians(tol))
            np.testing.assert_array_equal(ch.proxy.times, alone.times)
            np.testing.assert_array_equal(ch.proxy.values, alone.values)
        assert (proxies[0] is proxies[1] is proxies[2]) == shared
        assert shared or len({id(p) for p in proxies}) == 3
    # Keys kept (the every-key layouts): one float32 plan at every tolerance.
    cache = {}
    plains = []
    for tol in (0.01, 0.05, 0.2):
        options = ResampleOptions(tolerance_deg=tol)
        args = (track, options, comp, None, 0, True, False, True, 0, False, math.pi)
        plains.append(_prepare(*args, cache=cache).plain)
    assert plains[0] is plains[1] is plains[2]
    np.testing.assert_array_equal(plains[0].times, track.times.astype(np.float32))


@pytest.mark.parametrize("mode", MODES, ids=MODE_IDS)
@pytest.mark.parametrize("max_step", [None, 90.0])
@pytest.mark.parametrize(
    "src", [CUBE, ASSETS / "BoxAnimated" / "BoxAnimated.glb"], ids=["cube", "box"]
)
def test_compressed_keys_keep_the_max_step(tmp_path: Path, src: Path, mode, max_step):
    """Both files turn exactly 180° between two keys. Storing every source key (the
    all-keys layout, the cheapest here) would keep that step, which players may turn
    either way: every layout keeps consecutive decoded keys within --max-step (default
    179.98°), measured here on the decoded file with a plain 2·acos|dot|."""
    from click.testing import CliRunner

    from quatanim.cli import main

    out = tmp_path / "out.glb"
    args = ["resample", str(src), "-o", str(out), "--tolerance", "0.1", *mode]
    if max_step is not None:
        args += ["--max-step", str(max_step)]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    limit = 179.98 if max_step is None else max_step
    for clip in read_clips(load_gltf(out)):
        for track in clip.tracks:
            if track.path != "rotation" or track.key_count < 2:
                continue
            q = track.values / np.linalg.norm(track.values, axis=1, keepdims=True)
            dots = np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=1)), 0.0, 1.0)
            steps = np.degrees(2 * np.arccos(dots))
            assert steps.max() <= limit + 1e-6, (track.target, steps.max())


@pytest.mark.parametrize("src", [CUBE, FOX, ASSETS / "CesiumMilkTruck" / "CesiumMilkTruck.gltf"])
def test_meshopt_for_an_nlerp_player_keeps_signs(tmp_path: Path, src: Path):
    """--compress meshopt --player nlerp: a player that lerps the stored components, with no
    hemisphere check, plays the decoded keys within the tolerance of the source's slerp.
    The QUATERNION filter keeps no sign, and turned such players 180° the long way; these
    rotations are stored as normalized components instead (spec-decoded here)."""
    out = tmp_path / "out.glb"
    result = run(
        "resample",
        src,
        "-o",
        out,
        "--tolerance",
        "0.1",
        "--compress",
        "meshopt",
        "--player",
        "nlerp",
    )
    assert result.exit_code == 0, result.output
    source = {(c.source_index, t.node): t for c in read_clips(load_gltf(src)) for t in c.tracks}
    worst = 0.0
    doc = load_gltf(out)
    for (ai, _), (times, values, kind, path, node) in sampler_outputs(doc).items():
        if path != "rotation" or len(times) < 2:
            continue
        assert kind == "LINEAR"
        assert np.all(np.sum(values[1:] * values[:-1], axis=1) > 0)  # one hemisphere
        ref = source[(ai, node)]
        grid = np.union1d(ref.times, times)
        u = (np.arange(8) + 0.5) / 8
        t = np.clip((grid[:-1, None] + np.diff(grid)[:, None] * u).ravel(), times[0], times[-1])
        lerped = np.stack([np.interp(t, times, values[:, c]) for c in range(4)], axis=1)
        lerped /= np.linalg.norm(lerped, axis=1, keepdims=True)
        want = interp.sample_track(ref.times, ref.values, ref.interpolation, t, path="rotation")
        dots = np.abs(np.sum(lerped * want, axis=1))
        worst = max(worst, float(np.degrees(2 * np.arccos(np.minimum(dots, 1.0))).max()))
    assert worst <= 0.1 + 1e-6


def _cubic_with_a_sign_flip(folder: Path) -> Path:
    """InterpolationTest with the values (not the tangents) of keys 2-4 of its CUBICSPLINE
    rotation negated, as gltf-transform's meshopt QUATERNION filter stores them: players
    evaluate the Hermite of the stored components, so between keys 1 and 2 the cube spins
    the long way round."""
    doc = json.loads(INTERPOLATION.read_text())
    blob = bytearray((INTERPOLATION.parent / doc["buffers"][0]["uri"]).read_bytes())
    (anim,) = [a for a in doc["animations"] if a["name"] == "CubicSpline Rotation"]
    acc = doc["accessors"][anim["samplers"][0]["output"]]
    view = doc["bufferViews"][acc["bufferView"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    keys = np.frombuffer(blob, np.float32, acc["count"] * 4, start).reshape(-1, 3, 4).copy()
    keys[2:, 1] *= -1
    blob[start : start + keys.nbytes] = keys.tobytes()
    doc["buffers"][0]["uri"] = "flip.bin"
    (folder / "flip.bin").write_bytes(bytes(blob))
    path = folder / "flip.gltf"
    path.write_text(json.dumps(doc))
    return path


def _played_rotation(path: Path, animation: str, t: np.ndarray) -> np.ndarray:
    """Where a player puts the animation's one rotation channel at times `t` (x, y, z, w),
    written here from the spec: CUBICSPLINE as the Hermite of the stored components,
    normalized; LINEAR as scipy's Slerp."""
    (clip,) = [c for c in read_clips(load_gltf(path)) if c.name == animation]
    (track,) = [tr for tr in clip.tracks if tr.path == "rotation"]
    times = np.asarray(track.times, dtype=np.float64)
    t = np.clip(t, times[0], times[-1])
    if track.interpolation == "LINEAR":
        return Slerp(times, Rotation.from_quat(track.values))(t).as_quat()
    assert track.interpolation == "CUBICSPLINE"
    v = np.asarray(track.values, dtype=np.float64)  # (n, 3, 4): in-tangent, value, out
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    h = times[k + 1] - times[k]
    s = ((t - times[k]) / h)[:, None]
    p = (
        (2 * s**3 - 3 * s**2 + 1) * v[k, 1]
        + (s**3 - 2 * s**2 + s) * h[:, None] * v[k, 2]
        + (-2 * s**3 + 3 * s**2) * v[k + 1, 1]
        + (s**3 - s**2) * h[:, None] * v[k + 1, 0]
    )
    return p / np.linalg.norm(p, axis=1, keepdims=True)


@pytest.mark.gltf_baseline(INTERPOLATION)
@pytest.mark.parametrize(
    "args",
    [
        ["--compress", "quantize"],
        ["--compress", "meshopt"],
        ["--distance-tolerance", "0.1%", "--compress", "meshopt"],
        ["--tolerance", "0.1"],
        ["convert"],
    ],
    ids=["quantize", "meshopt", "distance-meshopt", "float", "convert"],
)
def test_a_cubic_rotation_with_a_sign_flip_plays_as_it_did(tmp_path: Path, args: list[str]):
    """A CUBICSPLINE rotation plays the signs its keys have: every output follows the long
    spin of the input within the tolerance (stop 22: the compressed outputs negated keys 2-4
    with their tangents, a different curve 2.8 units off, reported as exact)."""
    from click.testing import CliRunner

    from quatanim.cli import main

    src = _cubic_with_a_sign_flip(tmp_path)
    out = tmp_path / "out.glb"
    command = ["convert", str(src)] if args == ["convert"] else ["resample", str(src), *args]
    result = CliRunner().invoke(main, [*command, "-o", str(out)])
    assert result.exit_code == 0, result.output
    t = np.linspace(0.0, 1.708, 20_001)
    a = _played_rotation(src, "CubicSpline Rotation", t)
    b = _played_rotation(out, "CubicSpline Rotation", t)
    angle = 2 * np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", a, b)), 0.0, 1.0))
    spin = 2 * np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", a[1:], a[:-1])), 0.0, 1.0))
    assert np.degrees(spin).max() / (t[1] - t[0]) > 3000  # the input does spin (deg/s)
    assert np.degrees(angle).max() <= 0.1 * (1 + 1e-3)


def test_sign_fixing_leaves_a_cubic_rotation_as_it_plays():
    """`fix_track_signs` negates no CUBICSPLINE key (that would change the curve players
    evaluate) unless asked, for keys written with any sign (CSV): then with its tangents."""
    from quatanim.ops import fix_track_signs

    times = np.array([0.0, 1.0, 2.0])
    values = np.zeros((3, 3, 4))
    values[:, 1] = [[0, 0, 0, 1], [0, 0, 0.1, -0.995], [0, 0, 0.2, -0.98]]
    values[:, 0] = values[:, 2] = [[0, 0, 0.1, 0], [0, 0, 0.1, 0], [0, 0, 0.1, 0]]
    track = Track("n", "rotation", times, values, interpolation="CUBICSPLINE")
    same, flipped = fix_track_signs(track)
    assert same is track and flipped == 0
    fixed, flipped = fix_track_signs(track, cubic=True)
    assert flipped == 2
    np.testing.assert_array_equal(fixed.values[1:], -values[1:])
    np.testing.assert_array_equal(fixed.values[0], values[0])


@pytest.mark.gltf_baseline(CESIUM_MAN)
def test_a_forced_precision_that_cannot_hold_the_tolerance_says_so(tmp_path: Path):
    """--rotation-bits 4 under --tolerance 0.1: the tolerance wins (float32), and each such
    channel says so (it was silent); at a tolerance 4 bits can hold, they are stored."""
    from click.testing import CliRunner

    from quatanim.cli import main

    out, report = tmp_path / "out.glb", tmp_path / "r.json"
    base = ["resample", str(CESIUM_MAN), "-o", str(out), "--compress", "meshopt"]
    result = CliRunner().invoke(main, [*base, "--rotation-bits", "4", "--report", str(report)])
    assert result.exit_code == 0, result.output
    rows = [r for r in json.loads(report.read_text())["channels"] if r["path"] == "rotation"]
    floats = [r for r in rows if (r["encoding"] or {}).get("component_type") == "FLOAT"]
    assert floats
    for row in floats:
        assert (
            f"warning: {CESIUM_MAN}: {row['target']} rotation: --rotation-bits 4 cannot store "
            "it within the tolerance 0.1°; stored as float32"
        ) in result.output
    result = CliRunner().invoke(
        main, [*base, "--rotation-bits", "4", "--tolerance", "20", "--report", str(report)]
    )
    assert result.exit_code == 0, result.output
    assert "--rotation-bits 4 cannot" not in result.output
    rows = [r for r in json.loads(report.read_text())["channels"] if r["path"] == "rotation"]
    assert any((r["encoding"] or {}).get("bits") == 4 for r in rows)
