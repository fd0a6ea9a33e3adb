"""glTF compressed with EXT_meshopt_compression / KHR_meshopt_compression (issue #10, reading).

The fixtures are made at test time from the committed assets (tests/assets) by the pinned
gltfpack (npm, node_modules/.bin; its output is deterministic), plus files built here with
the `meshopt` encoder (the KHR name, codec version 1, the COLOR filter, INDICES mode), into
tests/out/meshopt/ (ignored by git, rebuilt every session). They are checked against:

- npm meshoptimizer's own MeshoptDecoder/MeshoptEncoder (tools/meshopt_codec.mjs): the
  Python `meshopt` package decodes every compressed view, and random streams each encoder
  made, to the same bytes;
- a decoder written here from the spec on top of `meshopt.decode_gltf_buffer` (accessor
  layout and normalization), for what `info` and `convert --csv` report;
- three.js's GLTFLoader + MeshoptDecoder (tools/three_play.mjs): the tracks it decodes, and
  an output of quatanim's that it plays, equal quatanim's own values and evaluation.
"""

from __future__ import annotations

import base64
import csv
import functools
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import meshopt
import numpy as np
import pytest
from click.testing import CliRunner

from quatanim import interp, quat
from quatanim.cli import main
from quatanim.errors import InputError
from quatanim.io.gltf_doc import COMPRESSION_EXTENSIONS, load_gltf
from quatanim.io.gltf_meshopt import MAX_RATIO, min_stream_size
from quatanim.io.gltf_read import read_clips

from .conftest import ASSETS, ROOT, glb_bytes, glb_parts

GLTFPACK = ROOT / "node_modules" / ".bin" / "gltfpack"
GLTFPACK_VERSION = "gltfpack 1.3"
CODEC_JS = ROOT / "tools" / "meshopt_codec.mjs"
THREE_JS = ROOT / "tools" / "three_play.mjs"
#: Where the fixtures are made (tests/out/ is ignored by git).
PACKED = ROOT / "tests" / "out" / "meshopt"

#: Each gltfpack fixture: output name -> (asset, options). The output's extension picks
#: .glb or .gltf + .bin as gltfpack does.
GLTFPACK_FIXTURES: dict[str, tuple[str, list[str]]] = {
    # -cc: the commonest compressed glTF (meshes quantized, animation resampled at 30 Hz,
    # QUATERNION rotations, EXPONENTIAL translation/scale, a fallback buffer without data).
    "fox_cc.glb": ("Fox/Fox.glb", ["-cc"]),
    "fox_c.glb": ("Fox/Fox.glb", ["-c"]),  # no filters
    "fox_cc_af0.glb": ("Fox/Fox.glb", ["-cc", "-af", "0"]),  # keys as they were
    "fox_cc_noq.glb": ("Fox/Fox.glb", ["-cc", "-noq"]),  # float meshes, no quantization
    "fox_cc.gltf": ("Fox/Fox.glb", ["-cc"]),  # .gltf + .bin; fallback buffer without uri
    "fox_cf.glb": ("Fox/Fox.glb", ["-c", "-cf"]),  # fallback data in fox_cf.fallback.bin
    "fox_cf.gltf": ("Fox/Fox.glb", ["-c", "-cf"]),
    "fox_khr.glb": ("Fox/Fox.glb", ["-cc", "-ce", "khr"]),  # KHR, attribute codec v1
    "box_cc.glb": ("BoxAnimated/BoxAnimated.glb", ["-cc"]),
    # STEP and CUBICSPLINE samplers kept (-af 0), every path
    "interp_cc.glb": ("InterpolationTest/InterpolationTest.noimage.gltf", ["-cc", "-af", "0"]),
    "morph_cc.glb": ("AnimatedMorphCube/glTF/AnimatedMorphCube.gltf", ["-cc"]),  # weights
    "truck_cc.gltf": ("CesiumMilkTruck/CesiumMilkTruck.gltf", ["-cc"]),  # external .jpg
}
#: Built here with the meshopt encoder.
BUILT_FIXTURES = ("fox_khr_renamed.glb", "khr_v1_color.gltf")
FIXTURES = list(GLTFPACK_FIXTURES) + list(BUILT_FIXTURES)


def fixture_path(name: str) -> Path:
    return PACKED / name


def baseline(name: str):
    """The validator's report on the fixture is the baseline for what a test writes."""
    return pytest.mark.gltf_baseline(fixture_path(name))


def fixture_param(name: str):
    return pytest.param(name, id=name, marks=baseline(name))


# -- making the fixtures ------------------------------------------------------------------
@pytest.fixture(scope="session", autouse=True)
def packed() -> Path:
    """Every fixture, made afresh once per session."""
    if not GLTFPACK.exists():
        pytest.fail("gltfpack is not installed: run `make install`")
    version = subprocess.run([str(GLTFPACK), "-v"], capture_output=True, text=True).stdout
    assert version.startswith(GLTFPACK_VERSION), version
    shutil.rmtree(PACKED, ignore_errors=True)
    PACKED.mkdir(parents=True)
    for name, (asset, options) in GLTFPACK_FIXTURES.items():
        subprocess.run(
            [str(GLTFPACK), "-i", str(ASSETS / asset), "-o", str(PACKED / name), *options],
            check=True,
            capture_output=True,
        )
    _write_renamed(PACKED / "fox_cc.glb", PACKED / "fox_khr_renamed.glb")
    _write_khr_v1_color(PACKED / "khr_v1_color.gltf")
    return PACKED


def _write_renamed(src: Path, dst: Path) -> None:
    """The same data under the KHR name (version 0 streams are valid KHR streams)."""
    doc, binary = glb_parts(src.read_bytes())
    text = json.dumps(doc).replace("EXT_meshopt_compression", "KHR_meshopt_compression")
    dst.write_bytes(glb_bytes(json.loads(text), binary))


def _write_khr_v1_color(path: Path) -> None:
    """A KHR_meshopt_compression file with what gltfpack does not make: codec v1 for every
    attribute stream, a COLOR-filtered vertex colour, INDICES-mode line indices, OCTAHEDRAL
    normals, and an animation of QUATERNION rotations, EXPONENTIAL translations and
    compressed times."""
    ext = "KHR_meshopt_compression"
    rng = np.random.default_rng(10)
    positions = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], dtype=np.float32)
    normals = np.tile(np.array([0, 0, 1, 0], dtype=np.float32), (4, 1))
    colors = np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 1], [1, 1, 1, 0.5]], np.float32)
    triangles = np.array([0, 1, 2, 2, 1, 3], dtype=np.uint32)
    lines = np.array([0, 1, 1, 3, 3, 2, 2, 0], dtype=np.uint32)
    n = 40
    times = (np.arange(n, dtype=np.float32) / 24).astype(np.float32)
    angles = np.cumsum(rng.uniform(0.0, 0.2, n))
    axis = np.array([0.3, 0.8, 0.52])
    axis /= np.linalg.norm(axis)
    rotations = np.concatenate(
        [np.sin(angles / 2)[:, None] * axis, np.cos(angles / 2)[:, None]], axis=1
    ).astype(np.float32)
    translations = np.stack([np.sin(angles), angles / 3, np.cos(angles)], axis=1)
    streams: list[tuple[bytes, int, int, str, str, int]] = []  # bytes, count, stride, ...

    def stream(rows: np.ndarray, mode: str, filt: str = "NONE") -> int:
        rows = np.ascontiguousarray(rows)
        count = len(rows)
        stride = rows.nbytes // count
        if mode == "ATTRIBUTES":
            data = meshopt.encode_gltf_buffer(rows, mode, version=1)
        else:
            data = meshopt.encode_gltf_buffer(rows.reshape(-1), mode)
            count, stride = rows.size, 4
        streams.append((data, count, stride, mode, filt, count * stride))
        return len(streams) - 1

    v_pos = stream(positions, "ATTRIBUTES")
    v_nrm = stream(meshopt.encode_filter_oct(normals, 4, 8), "ATTRIBUTES", "OCTAHEDRAL")
    v_col = stream(meshopt.encode_filter_color(colors, 4, 8), "ATTRIBUTES", "COLOR")
    v_tri = stream(triangles.reshape(-1, 3), "TRIANGLES")
    v_lin = stream(lines, "INDICES")
    v_time = stream(times.reshape(-1, 1), "ATTRIBUTES")
    v_rot = stream(meshopt.encode_filter_quat(rotations, 8, 12), "ATTRIBUTES", "QUATERNION")
    v_tra = stream(meshopt.encode_filter_exp(translations, 15), "ATTRIBUTES", "EXPONENTIAL")
    payload = bytearray()
    views = []
    fallback_at = 0
    for data, count, stride, mode, filt, size in streams:
        payload.extend(b"\0" * (-len(payload) % 4))
        spec = {
            "buffer": 0,
            "byteOffset": len(payload),
            "byteLength": len(data),
            "byteStride": stride,
            "mode": mode,
            "count": count,
        }
        if filt != "NONE":
            spec["filter"] = filt
        view: dict[str, Any] = {
            "buffer": 1,
            "byteOffset": fallback_at,
            "byteLength": size,
            "extensions": {ext: spec},
        }
        payload.extend(data)
        fallback_at += size + (-size % 4)
        views.append(view)
    for i in (v_pos, v_nrm, v_col):
        views[i]["byteStride"] = streams[i][2]
        views[i]["target"] = 34962
    for i in (v_tri, v_lin):
        views[i]["target"] = 34963
    doc = {
        "asset": {"version": "2.0", "generator": "quatanim tests (meshopt encoder)"},
        "extensionsUsed": ["KHR_mesh_quantization", ext],
        "extensionsRequired": ["KHR_mesh_quantization", ext],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "quad", "mesh": 0}],
        "meshes": [
            {
                "primitives": [
                    {"attributes": {"POSITION": 0, "NORMAL": 1, "COLOR_0": 2}, "indices": 3},
                    {"attributes": {"POSITION": 0}, "indices": 4, "mode": 1},
                ]
            }
        ],
        "buffers": [
            {
                "uri": "data:application/octet-stream;base64,"
                + base64.b64encode(bytes(payload)).decode(),
                "byteLength": len(payload),
            },
            {"byteLength": fallback_at, "extensions": {ext: {"fallback": True}}},
        ],
        "bufferViews": views,
        "accessors": [
            {
                "bufferView": v_pos,
                "componentType": 5126,
                "count": 4,
                "type": "VEC3",
                "min": [0, 0, 0],
                "max": [1, 1, 0],
            },
            {
                "bufferView": v_nrm,
                "componentType": 5120,
                "normalized": True,
                "count": 4,
                "type": "VEC3",
            },
            {
                "bufferView": v_col,
                "componentType": 5121,
                "normalized": True,
                "count": 4,
                "type": "VEC4",
            },
            {"bufferView": v_tri, "componentType": 5125, "count": 6, "type": "SCALAR"},
            {"bufferView": v_lin, "componentType": 5125, "count": 8, "type": "SCALAR"},
            {
                "bufferView": v_time,
                "componentType": 5126,
                "count": n,
                "type": "SCALAR",
                "min": [float(times[0])],
                "max": [float(times[-1])],
            },
            {
                "bufferView": v_rot,
                "componentType": 5122,
                "normalized": True,
                "count": n,
                "type": "VEC4",
            },
            {"bufferView": v_tra, "componentType": 5126, "count": n, "type": "VEC3"},
        ],
        "animations": [
            {
                "name": "wobble",
                "samplers": [{"input": 5, "output": 6}, {"input": 5, "output": 7}],
                "channels": [
                    {"sampler": 0, "target": {"node": 0, "path": "rotation"}},
                    {"sampler": 1, "target": {"node": 0, "path": "translation"}},
                ],
            }
        ],
    }
    path.write_text(json.dumps(doc, indent=1))


# -- helpers ------------------------------------------------------------------------------
def run(*args: Any):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def compressed_views(doc) -> list[tuple[int, str, dict]]:
    out = []
    for i, view in enumerate(doc.json.get("bufferViews", [])):
        for name in COMPRESSION_EXTENSIONS:
            if name in view.get("extensions", {}):
                out.append((i, name, view["extensions"][name]))
    return out


def compressed_source(doc, spec: dict) -> bytes:
    start = spec.get("byteOffset", 0)
    return doc.buffers[spec["buffer"]][start : start + spec["byteLength"]]


def spec_decode(doc, index: int) -> np.ndarray:
    """Accessor `index` decoded from the spec with meshopt.decode_gltf_buffer directly
    (not through quatanim's reader): float64, shape (count, width)."""
    acc = doc.json["accessors"][index]
    view = doc.json["bufferViews"][acc["bufferView"]]
    specs = [view.get("extensions", {}).get(n) for n in COMPRESSION_EXTENSIONS]
    spec = next((s for s in specs if s), None)
    if spec is not None:
        decoded = meshopt.decode_gltf_buffer(
            compressed_source(doc, spec),
            spec["count"],
            spec["byteStride"],
            spec["mode"],
            spec.get("filter"),
        )
        data = decoded.astype(decoded.dtype.newbyteorder("<")).tobytes()
    else:
        start = view.get("byteOffset", 0)
        data = doc.buffers[view["buffer"]][start : start + view["byteLength"]]
    dtype = np.dtype(
        {5120: "<i1", 5121: "<u1", 5122: "<i2", 5123: "<u2", 5125: "<u4", 5126: "<f4"}[
            acc["componentType"]
        ]
    )
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    stride = view.get("byteStride", dtype.itemsize * width)
    offset = acc.get("byteOffset", 0)
    rows = np.array(
        [np.frombuffer(data, dtype, width, offset + k * stride) for k in range(acc["count"])]
    )
    values = rows.astype(np.float64)
    if acc.get("normalized"):
        bits = dtype.itemsize * 8
        if dtype.kind == "i":
            values = np.maximum(values / (2 ** (bits - 1) - 1), -1.0)
        else:
            values = values / (2**bits - 1)
    return values


def sampler_outputs(doc) -> dict[tuple[int, int], tuple[np.ndarray, np.ndarray, str, str, int]]:
    """(animation, channel) -> (times, flat outputs, interpolation, path, node), spec-decoded."""
    out = {}
    for ai, anim in enumerate(doc.json.get("animations", [])):
        for ci, ch in enumerate(anim["channels"]):
            s = anim["samplers"][ch["sampler"]]
            out[(ai, ci)] = (
                spec_decode(doc, s["input"])[:, 0],
                spec_decode(doc, s["output"]),
                s.get("interpolation", "LINEAR"),
                ch["target"]["path"],
                ch["target"]["node"],
            )
    return out


# -- the fixtures are what they claim -----------------------------------------------------
def test_fixtures_use_what_they_are_for():
    kinds: dict[str, set] = {"filter": set(), "mode": set(), "ext": set(), "version": set()}
    for name in FIXTURES:
        doc = load_gltf(fixture_path(name))
        views = compressed_views(doc)
        assert views, name
        for _, ext, spec in views:
            kinds["ext"].add(ext)
            kinds["mode"].add(spec["mode"])
            kinds["filter"].add(spec.get("filter", "NONE"))
            if spec["mode"] == "ATTRIBUTES":
                kinds["version"].add(compressed_source(doc, spec)[0])
        empty = [i for i, b in enumerate(doc.buffers) if b is None]
        with_uri = ("fox_cf.glb", "fox_cf.gltf")
        assert (not empty) if name in with_uri else empty, name
    assert kinds["ext"] == set(COMPRESSION_EXTENSIONS)
    assert kinds["mode"] == {"ATTRIBUTES", "TRIANGLES", "INDICES"}
    assert kinds["filter"] == {"NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR"}
    assert kinds["version"] == {0xA0, 0xA1}


# -- (a) the Python codec against the JavaScript one --------------------------------------
def run_js_codec(requests: list[dict]) -> list[dict]:
    proc = subprocess.run(
        ["node", str(CODEC_JS)],
        input=json.dumps(requests),
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=True,
    )
    return json.loads(proc.stdout)


def b64(data: bytes | np.ndarray) -> str:
    return base64.b64encode(bytes(data)).decode()


def py_decode(source: bytes, count: int, stride: int, mode: str, filt: str | None):
    """The Python decoder's bytes, or None when it refuses the stream."""
    try:
        out = meshopt.decode_gltf_buffer(source, count, stride, mode, filt)
    except ValueError:
        return None
    return out.astype(out.dtype.newbyteorder("<")).tobytes()


#: Filters whose output the spec fixes only to 1 unit in the last place ("decoding may
#: produce results within 1/32767 of specified value"; EXPONENTIAL must be exact). The
#: native (SSE) and WebAssembly (SIMD) builds of the same decoder do round differently there.
ULP_FILTERS = ("OCTAHEDRAL", "QUATERNION", "COLOR")


def same_decode(ours: bytes, theirs: bytes, filt: str | None, stride: int) -> int:
    """Components that differ (by 1 unit, where the spec allows it); fails otherwise."""
    if ours == theirs:
        return 0
    assert filt in ULP_FILTERS and len(ours) == len(theirs), (filt, stride)
    if filt == "COLOR":
        dtype = np.uint8 if stride == 4 else np.uint16
    else:
        dtype = np.int8 if stride == 4 else np.int16
    diff = np.abs(np.frombuffer(ours, dtype).astype(int) - np.frombuffer(theirs, dtype).astype(int))
    assert diff.max() <= 1, (filt, stride, int(diff.max()))
    return int(np.count_nonzero(diff))


def test_python_decoder_matches_js_on_every_fixture_view():
    """Every compressed view of every fixture: the same bytes from both decoders (and from
    quatanim's reader); filtered views within the 1 unit the spec allows (in practice 15
    components of one OCTAHEDRAL normal view of 11912 differ; every unfiltered, QUATERNION
    and EXPONENTIAL view is bit for bit identical)."""
    requests, expected = [], []
    for name in FIXTURES:
        doc = load_gltf(fixture_path(name))
        for index, _, spec in compressed_views(doc):
            source = compressed_source(doc, spec)
            args = (spec["count"], spec["byteStride"], spec["mode"], spec.get("filter"))
            requests.append(
                {
                    "op": "decode",
                    "source": b64(source),
                    "count": args[0],
                    "stride": args[1],
                    "mode": args[2],
                    "filter": args[3],
                }
            )
            ours = py_decode(source, *args)
            assert ours is not None, (name, index)
            assert bytes(doc.buffer_view_bytes(index)) == ours, (name, index)
            expected.append((name, index, ours, args))
    assert len(expected) >= 100
    exact = 0
    for (name, index, ours, args), got in zip(expected, run_js_codec(requests), strict=True):
        assert "ok" in got, (name, index, got)
        theirs = base64.b64decode(got["ok"])
        if args[3] not in ULP_FILTERS:
            assert theirs == ours, (name, index)
        differ = same_decode(ours, theirs, args[3], args[1])
        assert differ <= len(ours) // 100, (name, index, differ)
        exact += differ == 0
    assert exact >= len(expected) - 2


def random_cases(rng: np.random.Generator) -> list[dict]:
    """Random data for every mode and filter: (raw rows or floats, how to encode)."""
    cases = []
    for stride in (4, 8, 12, 16, 20, 64, 256):
        for count in (1, 15, 16, 17, 255, 256, 257, 1000):
            kind = rng.integers(0, 3)
            if kind == 0:
                rows = rng.integers(0, 256, (count, stride), dtype=np.uint8)
            elif kind == 1:  # smooth data, as vertices and keys are
                base = np.cumsum(rng.normal(0, 1, (count, stride // 4)), axis=0)
                rows = base.astype(np.float32).view(np.uint8).reshape(count, stride)
            else:  # few distinct bytes
                rows = rng.integers(0, 3, (count, stride), dtype=np.uint8)
            for version in (0, 1):
                cases.append({"rows": rows, "mode": "ATTRIBUTES", "version": version})
    for count in (3, 30, 3000):
        tris = rng.integers(0, max(3, count // 2), count).astype(np.uint32)
        cases.append({"rows": tris, "mode": "TRIANGLES", "stride": 4})
        cases.append({"rows": tris.astype(np.uint16), "mode": "TRIANGLES", "stride": 2})
        cases.append({"rows": tris, "mode": "INDICES", "stride": 4})
        cases.append({"rows": tris.astype(np.uint16), "mode": "INDICES", "stride": 2})
    for count in (1, 17, 500):
        q = rng.normal(0, 1, (count, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        v = rng.normal(0, 1, (count, 4))
        v[:, :3] /= np.linalg.norm(v[:, :3], axis=1, keepdims=True)
        c = rng.uniform(0, 1, (count, 4))
        e = rng.normal(0, 100, (count, 3))
        for bits in (4, 12, 16):
            cases.append({"floats": q, "filter": "QUATERNION", "stride": 8, "bits": bits})
        for stride, bits in ((4, 8), (8, 12), (8, 16)):
            cases.append({"floats": v, "filter": "OCTAHEDRAL", "stride": stride, "bits": bits})
            cases.append({"floats": c, "filter": "COLOR", "stride": stride, "bits": bits})
        for bits, mode in ((8, "Separate"), (15, "SharedVector"), (23, "SharedComponent")):
            cases.append(
                {"floats": e, "filter": "EXPONENTIAL", "stride": 12, "bits": bits, "expMode": mode}
            )
    return cases


def _py_filter(case: dict) -> np.ndarray:
    f, values, stride, bits = case["filter"], case["floats"], case["stride"], case["bits"]
    if f == "QUATERNION":
        return meshopt.encode_filter_quat(values, stride, bits)
    if f == "OCTAHEDRAL":
        return meshopt.encode_filter_oct(values, stride, bits)
    if f == "COLOR":
        return meshopt.encode_filter_color(values, stride, bits)
    return meshopt.encode_filter_exp(values, bits, case["expMode"])


def test_random_streams_decode_the_same_in_python_and_js():
    """Random data, encoded by each encoder (Python and JS, which also agree), decoded by
    each decoder: the same bytes; damaged streams: both refuse or both give the same bytes."""
    rng = np.random.default_rng(2026)
    cases = random_cases(rng)
    # 1. Filters (JS encodes from the same floats) and streams, encoded by the JS encoder.
    requests = []
    for case in cases:
        if "filter" in case:
            requests.append(
                {
                    "op": "filter",
                    "filter": case["filter"],
                    "values": case["floats"].reshape(-1).tolist(),
                    "count": len(case["floats"]),
                    "stride": case["stride"],
                    "bits": case["bits"],
                    "expMode": case.get("expMode"),
                }
            )
        else:
            rows = case["rows"]
            stride = case.get("stride", rows.nbytes // len(rows))
            requests.append(
                {
                    "op": "encode",
                    "data": b64(rows.tobytes()),
                    "count": rows.size * rows.itemsize // stride,
                    "stride": stride,
                    "mode": case["mode"],
                    "version": case.get("version", 0),
                }
            )
    js = run_js_codec(requests)
    streams = []  # (source, count, stride, mode, filter)
    for case, got in zip(cases, js, strict=True):
        assert "ok" in got, got
        js_bytes = base64.b64decode(got["ok"])
        if "filter" in case:
            rows = _py_filter(case)
            assert rows.tobytes() == js_bytes, (case["filter"], case["stride"], case["bits"])
            count, stride = rows.shape
            for version in (0, 1):
                streams.append(
                    (
                        meshopt.encode_gltf_buffer(rows, "ATTRIBUTES", version),
                        count,
                        stride,
                        "ATTRIBUTES",
                        case["filter"],
                    )
                )
        else:
            rows, mode = case["rows"], case["mode"]
            if mode == "ATTRIBUTES":
                ours = meshopt.encode_gltf_buffer(rows, mode, case["version"])
                count, stride = rows.shape
            else:
                ours = meshopt.encode_gltf_buffer(rows, mode)
                count, stride = rows.size, case["stride"]
            assert ours == js_bytes, (mode, rows.shape, case.get("version"))
            streams.append((ours, count, stride, mode, None))
    # 2. Damaged copies: a few bytes changed, cut short, or a count off by some. (Decoded
    # without their filter: a filter's output for inputs outside its spec is unspecified.)
    damaged = []
    for source, count, stride, mode, _ in streams[::3]:
        filt = None
        data = bytearray(source)
        for _ in range(int(rng.integers(1, 4))):
            data[int(rng.integers(0, len(data)))] = int(rng.integers(0, 256))
        damaged.append((bytes(data), count, stride, mode, filt))
        damaged.append((source[: int(rng.integers(1, len(source)))], count, stride, mode, filt))
        other = count + int(rng.integers(1, 40)) * (3 if mode == "TRIANGLES" else 1)
        damaged.append((source, other, stride, mode, filt))
    requests = [
        {"op": "decode", "source": b64(s), "count": c, "stride": st, "mode": m, "filter": f}
        for s, c, st, m, f in streams + damaged
    ]
    refused = differ = 0
    for (s, c, st, m, f), got in zip(streams + damaged, run_js_codec(requests), strict=True):
        ours = py_decode(s, c, st, m, f)
        if ours is None:
            refused += 1
            assert "error" in got, (m, f, c, st)
        else:
            assert "ok" in got, (m, f, c, st, got)
            differ += same_decode(ours, base64.b64decode(got["ok"]), f, st)
    assert len(streams) > 190 and refused > len(damaged) // 3
    assert differ <= 50  # 12 in this run: filter outputs 1 unit apart, which the spec allows


# -- (b) every command reads them ---------------------------------------------------------
@pytest.mark.parametrize("name", [fixture_param(n) for n in FIXTURES])
def test_read_values_are_the_spec_decode(name: str):
    """quatanim's tracks are exactly the spec decode of the sampler accessors."""
    doc = load_gltf(fixture_path(name))
    expected = sampler_outputs(doc)
    tracks = {(t.source.animation, t.source.channel): t for c in read_clips(doc) for t in c.tracks}
    assert tracks.keys() == expected.keys()
    for key, track in tracks.items():
        times, flat, interpolation, path, node = expected[key]
        assert (track.path, track.node, track.interpolation) == (path, node, interpolation)
        assert np.array_equal(track.times, times), key
        assert np.array_equal(track.values.reshape(flat.shape), flat), key


@pytest.mark.parametrize("name", [fixture_param(n) for n in FIXTURES])
def test_info_json_reports_the_decoded_keys(name: str):
    result = run("info", fixture_path(name), "--json")
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    expected = sampler_outputs(load_gltf(fixture_path(name)))
    seen = 0
    for anim in report["animations"]:
        for ch in anim["channels"]:
            times, flat, interpolation, path, node = expected[(anim["index"], ch["channel"])]
            assert (ch["keys"], ch["path"], ch["node"]) == (len(times), path, node)
            assert (ch["start"], ch["end"]) == (times[0], times[-1])
            if path == "rotation" and interpolation != "CUBICSPLINE":
                dots = np.sum(flat[:-1] * flat[1:], axis=1)
                assert ch["sign_flips"] == int(np.sum(dots < 0))
                dev = np.abs(np.linalg.norm(flat, axis=1) - 1).max()
                assert ch["max_unit_deviation"] == pytest.approx(dev, rel=1e-9, abs=1e-15)
            seen += 1
    assert seen == len(expected)


@pytest.mark.parametrize("name", [fixture_param(n) for n in FIXTURES])
def test_convert_csv_values_are_the_decoded_keys(tmp_path: Path, name: str):
    out = tmp_path / "keys.csv"
    result = run("convert", fixture_path(name), "-o", out)
    assert result.exit_code == 0, result.output
    doc = load_gltf(fixture_path(name))
    expected = sampler_outputs(doc)
    columns = {
        "rotation": ["qx", "qy", "qz", "qw"],
        "translation": ["tx", "ty", "tz"],
        "scale": ["sx", "sy", "sz"],
    }
    rows = list(
        csv.DictReader(line for line in out.read_text().splitlines() if not line.startswith("#"))
    )
    labels = {
        (t.source.animation, t.source.channel): (c.name or f"#{c.source_index}", t.target)
        for c in read_clips(doc)
        for t in c.tracks
    }
    checked = 0
    for key, (times, flat, interpolation, path, _node) in expected.items():
        if interpolation == "CUBICSPLINE":
            continue
        animation, target = labels[key]
        if path == "weights":
            flat = flat.reshape(len(times), -1)
        cols = columns[path] if path != "weights" else [f"w{i}" for i in range(flat.shape[1])]
        mine = [
            r
            for r in rows
            if (r["animation"], r["target"]) == (animation, target) and r[cols[0]] != ""
        ]
        got_t = np.array([float(r["time"]) for r in mine])
        got_v = np.array([[float(r[c]) for c in cols] for r in mine])
        assert np.array_equal(got_t.astype(np.float32), times.astype(np.float32)), (key, path)
        want = flat
        if path == "rotation":  # written sign-fixed (shortest arcs), values as read
            want = want * np.sign(np.sum(got_v * want, axis=1))[:, None]
        tol = 2e-7 * max(1.0, float(np.abs(want).max()))
        assert np.allclose(got_v, want, rtol=0, atol=tol), (key, path)
        checked += 1
    assert checked


@pytest.mark.parametrize(
    "name",
    [
        fixture_param(n)
        for n in (
            "fox_cc.glb",
            "fox_cc.gltf",
            "fox_cf.gltf",
            "fox_khr.glb",
            "interp_cc.glb",
            "morph_cc.glb",
            "truck_cc.gltf",
            "khr_v1_color.gltf",
        )
    ],
)
@pytest.mark.parametrize(
    "command", ["validate", "convert-glb", "convert-gltf", "resample", "retime"]
)
def test_every_command_reads(tmp_path: Path, name: str, command: str):
    src = fixture_path(name)
    if command == "validate":
        result = run("validate", src)
        assert result.exit_code == 0, result.output
        assert " 0 errors" in result.output, result.output
        return
    out = tmp_path / ("out.gltf" if command == "convert-gltf" else "out.glb")
    args = {
        "convert-glb": ["convert", src, "-o", out],
        "convert-gltf": ["convert", src, "-o", out],
        "resample": ["resample", src, "-o", out, "--tolerance", "0.2"],
        "retime": ["retime", src, "-o", out, "--speed", "1.5"],
    }[command]
    result = run(*args)
    assert result.exit_code == 0, result.output
    back = load_gltf(out)
    assert len(read_clips(back)) == len(read_clips(load_gltf(src)))
    for index, _, _ in compressed_views(back):
        back.buffer_view_bytes(index)  # every compressed view still decodes


@pytest.mark.parametrize("name", [fixture_param(n) for n in ("box_cc.glb", "khr_v1_color.gltf")])
def test_plot_reads(tmp_path: Path, name: str):
    out = tmp_path / "speed.svg"
    result = run("plot", fixture_path(name), "-o", out)
    assert result.exit_code == 0, result.output
    assert list(tmp_path.glob("speed*.svg"))


# -- (d) what a rewrite does not change passes through ------------------------------------
def _stripped(spec: dict) -> dict:
    return {k: v for k, v in spec.items() if k not in ("buffer", "byteOffset")}


def _view_of(doc, accessor: int) -> tuple[dict, dict | None]:
    view = doc.json["bufferViews"][doc.json["accessors"][accessor]["bufferView"]]
    specs = [view.get("extensions", {}).get(n) for n in COMPRESSION_EXTENSIONS]
    return view, next((s for s in specs if s), None)


def _mesh_accessors(doc) -> list[tuple[str, int]]:
    out = []
    for mi, mesh in enumerate(doc.json.get("meshes", [])):
        for pi, prim in enumerate(mesh["primitives"]):
            for key, acc in prim["attributes"].items():
                out.append((f"{mi}/{pi}/{key}", acc))
            if "indices" in prim:
                out.append((f"{mi}/{pi}/indices", prim["indices"]))
            for ti, target in enumerate(prim.get("targets", [])):
                out.extend((f"{mi}/{pi}/t{ti}/{k}", a) for k, a in target.items())
    for si, skin in enumerate(doc.json.get("skins", [])):
        if "inverseBindMatrices" in skin:
            out.append((f"skin{si}", skin["inverseBindMatrices"]))
    return out


def assert_passes_through(src_doc, out_doc, accessor_pairs) -> int:
    """For each (input accessor, output accessor): same accessor JSON (but its view), same
    view JSON (but buffer and byteOffset), and for a compressed view the same extension
    JSON (but buffer and byteOffset), byte-identical compressed bytes, the same values."""
    compressed = 0
    for a, b in accessor_pairs:
        ja, jb = src_doc.json["accessors"][a], out_doc.json["accessors"][b]
        assert {k: v for k, v in ja.items() if k != "bufferView"} == {
            k: v for k, v in jb.items() if k != "bufferView"
        }
        va, sa = _view_of(src_doc, a)
        vb, sb = _view_of(out_doc, b)
        assert _stripped({k: v for k, v in va.items() if k != "extensions"}) == _stripped(
            {k: v for k, v in vb.items() if k != "extensions"}
        )
        assert (sa is None) == (sb is None)
        if sa is not None:
            assert sb is not None
            assert _stripped(sa) == _stripped(sb)
            assert compressed_source(src_doc, sa) == compressed_source(out_doc, sb)
            fa = src_doc.json["buffers"][va["buffer"]]
            fb = out_doc.json["buffers"][vb["buffer"]]
            assert (src_doc.buffers[va["buffer"]] is None) == (
                out_doc.buffers[vb["buffer"]] is None
            )
            if src_doc.buffers[va["buffer"]] is None:
                assert fa == fb  # the fallback buffer as it was: no uri, its extension
                assert va.get("byteOffset", 0) == vb.get("byteOffset", 0)
            compressed += 1
        assert np.array_equal(src_doc.read_accessor(a), out_doc.read_accessor(b))
    return compressed


@pytest.mark.parametrize(
    "name",
    [
        fixture_param(n)
        for n in (
            "fox_cc.glb",
            "fox_cc.gltf",
            "fox_cf.glb",
            "fox_khr.glb",
            "interp_cc.glb",
            "khr_v1_color.gltf",
        )
    ],
)
@pytest.mark.parametrize("command", ["resample", "convert"])
def test_untouched_compressed_views_pass_through(tmp_path: Path, name: str, command: str):
    src = fixture_path(name)
    out = tmp_path / f"out{src.suffix}"
    args = (
        ["resample", src, "-o", out, "--tolerance", "0.3"]
        if command == "resample"
        else ["convert", src, "-o", out]
    )
    result = run(*args)
    assert result.exit_code == 0, result.output
    a, b = load_gltf(src), load_gltf(out)
    # Meshes and skins: every accessor as it was (indices compared by where they are used).
    mesh_pairs = [
        (x, y) for (_, x), (_, y) in zip(_mesh_accessors(a), _mesh_accessors(b), strict=True)
    ]
    assert [k for k, _ in _mesh_accessors(a)] == [k for k, _ in _mesh_accessors(b)]
    compressed = assert_passes_through(a, b, mesh_pairs)
    assert compressed >= 3
    # Animation accessors the command kept as they were (still the compressed originals):
    # channels keep their order, so channel k of the output is channel k of the input.
    kept = []
    for anim_a, anim_b in zip(a.json["animations"], b.json["animations"], strict=True):
        assert len(anim_a["channels"]) == len(anim_b["channels"])
        for ch_a, ch_b in zip(anim_a["channels"], anim_b["channels"], strict=True):
            sa = anim_a["samplers"][ch_a["sampler"]]
            sb = anim_b["samplers"][ch_b["sampler"]]
            for key in ("input", "output"):
                if _view_of(b, sb[key])[1] is not None:
                    kept.append((sa[key], sb[key]))
    assert_passes_through(a, b, kept)
    if command == "convert":
        assert kept, "convert keeps the channels that have no sign flips"
    # The JSON outside animations, accessors, views and buffers is unchanged.
    skip = {"animations", "accessors", "bufferViews", "buffers", "images"}
    assert {k: v for k, v in a.json.items() if k not in skip} == {
        k: v for k, v in b.json.items() if k not in skip
    }
    # Fallback buffers without data stay so, after buffer 0.
    empty = [i for i, d in enumerate(b.buffers) if d is None]
    assert empty == ([] if name.startswith("fox_cf") else [len(b.buffers) - 1])
    assert all(b.json["buffers"][i].get("uri") is None for i in empty)
    # three.js loads the output and finds every animation and channel.
    assert three_track_counts(out) == three_track_counts(src)


def test_fallback_buffer_first(tmp_path: Path):
    """A data-less fallback as buffer 0 of a .gltf: it reads, and written as GLB the data
    becomes buffer 0 (the BIN chunk) and the fallback buffer 1, views repointed."""
    doc = json.loads((ROOT / "tests" / "malformed" / "meshopt_animation.gltf").read_text())
    doc["buffers"].reverse()
    for view in doc["bufferViews"]:
        view["buffer"] = 1 - view["buffer"]
        for spec in view.get("extensions", {}).values():
            spec["buffer"] = 1 - spec["buffer"]
    src = tmp_path / "first.gltf"
    src.write_text(json.dumps(doc))
    before = read_clips(load_gltf(src))
    out = tmp_path / "out.glb"
    assert run("convert", src, "-o", out).exit_code == 0
    back = load_gltf(out)
    assert back.buffers[0] is not None and back.buffers[1] is None
    assert back.json["buffers"][1] == doc["buffers"][0]
    after = read_clips(back)
    assert np.array_equal(after[0].tracks[0].values, before[0].tracks[0].values)


def test_views_no_longer_used_are_dropped_and_the_extension_with_them(tmp_path: Path):
    """When only animation data was compressed and all of it is rewritten, no compressed
    view, fallback buffer or extension name is left."""
    src = ROOT / "tests" / "malformed" / "meshopt_animation.gltf"
    for ext in (".glb", ".gltf"):
        out = tmp_path / f"out{ext}"
        result = run("resample", src, "-o", out, "--fps", "10")
        assert result.exit_code == 0, result.output
        doc = load_gltf(out)
        assert not compressed_views(doc)
        assert all(b is not None for b in doc.buffers) and len(doc.buffers) == 1
        assert "extensionsUsed" not in doc.json and "extensionsRequired" not in doc.json


def test_sign_fix_keeps_compressed_times_and_untouched_channels(tmp_path: Path):
    """convert of the corpus file: the one channel has no sign flip, so the whole
    compressed view, its extension and the fallback buffer are written back unchanged."""
    src = ROOT / "tests" / "malformed" / "meshopt_animation.gltf"
    out = tmp_path / "out.glb"
    assert run("convert", src, "-o", out).exit_code == 0
    a, b = load_gltf(src), load_gltf(out)
    assert b.json["extensionsRequired"] == ["EXT_meshopt_compression"]
    assert assert_passes_through(a, b, [(0, 0), (1, 1)]) == 1
    assert b.json["buffers"][1] == a.json["buffers"][1]


# -- (c) three.js ---------------------------------------------------------------------------
def run_three(path: Path, times: list[float] | None = None) -> dict:
    args = ["node", str(THREE_JS), str(path)] + (["--play", "-"] if times is not None else [])
    proc = subprocess.run(
        args, input=json.dumps(times or []), capture_output=True, text=True, cwd=ROOT
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@functools.cache
def three_track_counts(path: Path) -> list[int]:
    """How many KeyframeTracks three.js makes for each animation of a file."""
    return [len(c["tracks"]) for c in run_three(path)["clips"]]


_THREE_PROPERTY = {
    "rotation": "quaternion",
    "translation": "position",
    "scale": "scale",
    "weights": "morphTargetInfluences",
}


@pytest.mark.parametrize(
    "name",
    [
        fixture_param(n)
        for n in (
            "fox_cc.glb",
            "fox_khr.glb",
            "fox_cc.gltf",
            "fox_cf.gltf",
            "box_cc.glb",
            "interp_cc.glb",
            "morph_cc.glb",
            "truck_cc.gltf",
            "khr_v1_color.gltf",
        )
    ],
)
def test_three_decodes_the_same_tracks(name: str):
    """three.js's KeyframeTracks (times, values, interpolation) are quatanim's, to float32."""
    three = run_three(fixture_path(name))
    clips = read_clips(load_gltf(fixture_path(name)))
    assert [c["name"] for c in three["clips"]] == [
        c.name or "animation_" + str(i) for i, c in enumerate(clips)
    ]
    for clip, tc in zip(clips, three["clips"], strict=True):
        by_key: dict[tuple[int, str], list[dict]] = {}
        for t in tc["tracks"]:
            by_key.setdefault((t["node"], t["property"]), []).append(t)
        for track in clip.tracks:
            matches = by_key[(track.node, _THREE_PROPERTY[track.path])]
            for t in matches:  # one per morphed primitive for weights
                assert t["interpolation"] == track.interpolation
                assert np.array_equal(np.float32(t["times"]), track.times.astype(np.float32))
                ours = track.values.reshape(-1).astype(np.float32)
                assert np.allclose(np.float32(t["values"]), ours, rtol=2e-7, atol=1e-7), (
                    name,
                    track.target,
                    track.path,
                )


def _play_times(tracks, duration: float) -> list[float]:
    keys = np.unique(np.concatenate([t.times for t in tracks]))
    mid = (keys[:-1] + keys[1:]) / 2 if keys.size > 1 else keys
    third = keys[:-1] + np.diff(keys) / 3 if keys.size > 1 else keys
    times = np.unique(np.concatenate([keys, mid, third, [0.0, duration]]))
    times = times[(times >= 0) & (times <= duration)]
    if times.size > 600:  # enough to see every kind of segment; keeps the test quick
        times = times[np.linspace(0, times.size - 1, 600).round().astype(int)]
    return [float(t) for t in times]


@pytest.mark.parametrize(
    "name,command",
    [
        pytest.param("fox_cc.glb", None, id="fox_cc-as-is", marks=baseline("fox_cc.glb")),
        pytest.param("fox_cc.glb", "resample", id="fox_cc-resampled", marks=baseline("fox_cc.glb")),
        pytest.param(
            "interp_cc.glb", "retime", id="interp_cc-retimed", marks=baseline("interp_cc.glb")
        ),
        pytest.param(
            "khr_v1_color.gltf",
            "resample",
            id="khr_v1-resampled",
            marks=baseline("khr_v1_color.gltf"),
        ),
    ],
)
def test_three_plays_like_quatanim(tmp_path: Path, name: str, command: str | None):
    """three.js's AnimationMixer plays the file (an input as it is, or quatanim's output)
    as quatanim evaluates it: rotations within 2e-6 rad, other values to float32."""
    src = fixture_path(name)
    played = src
    if command is not None:
        played = tmp_path / "out.glb"
        args = {"resample": ["--tolerance", "0.25"], "retime": ["--speed", "0.8"]}[command]
        result = run(command, src, "-o", played, *args)
        assert result.exit_code == 0, result.output
    clips = read_clips(load_gltf(played))
    all_tracks = [t for c in clips for t in c.tracks]
    duration = max(float(t.times[-1]) for t in all_tracks)
    times = _play_times(all_tracks, duration)
    three = run_three(played, times)
    for clip, tc in zip(clips, three["clips"], strict=True):
        tt = np.minimum([f["time"] for f in tc["play"]], tc["duration"])
        played_values: dict[tuple[int, str], list] = {}
        for frame in tc["play"]:
            for n in frame["nodes"]:
                played_values.setdefault((n["node"], n["property"]), []).append(n["value"])
        for track in clip.tracks:
            ours = interp.sample_track(
                track.times, track.values, track.interpolation, tt, path=track.path
            )
            theirs = np.array(played_values[(track.node, _THREE_PROPERTY[track.path])])
            if track.path == "rotation":
                err = quat.angle_between(quat.normalize(ours), theirs)
                worst = int(np.argmax(err))
                assert err[worst] <= 2e-6, (name, track.target, tt[worst], err[worst])
            else:
                scale = max(1.0, float(np.abs(ours).max()))
                diff = np.abs(theirs[:, : ours.shape[1]] - ours).max(axis=1)
                worst = int(np.argmax(diff))
                assert diff[worst] <= 1e-6 * scale, (name, track.target, track.path, tt[worst])
    assert len(times) > 20


# -- size bounds and start-up --------------------------------------------------------------
@pytest.mark.parametrize("name", FIXTURES)
def test_fixture_streams_respect_the_size_bound(name: str):
    """Real streams are never below the smallest valid stream (so the check refuses none),
    and decode to at most MAX_RATIO times their size."""
    doc = load_gltf(fixture_path(name))
    for _, _, spec in compressed_views(doc):
        source = compressed_source(doc, spec)
        version = source[0] & 0x0F if spec["mode"] == "ATTRIBUTES" else 1
        need = min_stream_size(spec["mode"], version, spec["count"], spec["byteStride"])
        assert need <= len(source)
        assert spec["count"] * spec["byteStride"] <= MAX_RATIO * len(source)


def test_smallest_streams_are_exactly_the_bound():
    """meshopt's own encoding of all-zero data is the smallest stream: the bound is tight."""
    for stride in (4, 8, 16, 32, 64, 128, 256):
        for count in (1, 16, 255, 256, 257, 4096, 65536):
            rows = np.zeros((count, stride), dtype=np.uint8)
            for version in (0, 1):
                data = meshopt.encode_gltf_buffer(rows, "ATTRIBUTES", version)
                assert len(data) >= min_stream_size("ATTRIBUTES", version, count, stride)
                if version == 1:  # v1 stores an all-zero byte as no data at all
                    assert len(data) == min_stream_size("ATTRIBUTES", 1, count, stride)
                if count == 65536 and stride == 32:  # the largest ratio, asymptotically
                    ratio = count * stride / min_stream_size("ATTRIBUTES", version, count, stride)
                    assert ratio <= MAX_RATIO
                    assert ratio > (MAX_RATIO if version else 64) * 0.8
    for count in (3, 300):
        tris = np.zeros(count, dtype=np.uint32)
        assert len(meshopt.encode_gltf_buffer(tris, "TRIANGLES")) >= min_stream_size(
            "TRIANGLES", 1, count, 4
        )
        seq = np.zeros(count, dtype=np.uint32)
        assert len(meshopt.encode_gltf_buffer(seq, "INDICES")) == min_stream_size(
            "INDICES", 1, count, 4
        )


def test_views_sharing_compressed_bytes_cannot_multiply_the_decoded_size(tmp_path: Path):
    """Many views over the same small stream: together they decode to at most MAX_RATIO
    times the file's buffers, then the next one is refused (one line, naming it)."""
    ext = "KHR_meshopt_compression"
    count, stride = 4096, 32
    zeros = meshopt.encode_gltf_buffer(np.zeros((count, stride), np.uint8), "ATTRIBUTES", 1)
    copies = MAX_RATIO * len(zeros) // (count * stride) + 2
    spec = {
        "buffer": 0,
        "byteLength": len(zeros),
        "byteStride": stride,
        "mode": "ATTRIBUTES",
        "count": count,
    }
    doc = {
        "asset": {"version": "2.0"},
        "extensionsUsed": [ext],
        "extensionsRequired": [ext],
        "buffers": [
            {"byteLength": len(zeros), "uri": "data:application/octet-stream;base64," + b64(zeros)},
            {"byteLength": count * stride, "extensions": {ext: {"fallback": True}}},
        ],
        "bufferViews": [{"buffer": 1, "byteLength": count * stride, "extensions": {ext: spec}}]
        * copies,
    }
    path = tmp_path / "shared.gltf"
    path.write_text(json.dumps(doc))
    loaded = load_gltf(path)
    decoded = 0
    with pytest.raises(InputError) as info:
        for i in range(copies):
            decoded += len(loaded.buffer_view_bytes(i))
    assert 0 < decoded <= MAX_RATIO * len(zeros)
    assert str(info.value) == (
        f"{path}: /bufferViews/{decoded // (count * stride)}/extensions/{ext}: "
        f"{count * stride} decoded bytes would take this file's decoded views past "
        f"{MAX_RATIO} times the size of its buffers; refused"
    )


def test_meshopt_is_imported_only_for_compressed_files():
    code = (
        "import sys\n"
        "from quatanim.cli import main\n"
        "for args in (['--version'], ['validate', sys.argv[1]], ['info', sys.argv[1]]):\n"
        "    try:\n"
        "        main.main(args, standalone_mode=False)\n"
        "    except SystemExit:\n"
        "        pass\n"
        "assert 'meshopt' not in sys.modules, 'imported for a plain file'\n"
        "main.main(['info', sys.argv[2]], standalone_mode=False)\n"
        "assert 'meshopt' in sys.modules\n"
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            code,
            str(ASSETS / "Fox" / "Fox.glb"),
            str(fixture_path("fox_cc.glb")),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
