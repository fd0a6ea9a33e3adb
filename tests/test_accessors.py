"""Accessor decoding exactly as the glTF spec says: normalized integers
(KHR_mesh_quantization), byteStride, sparse substitution, data URIs and external buffers."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf, parse_gltf
from quatanim.io.gltf_read import read_clips


def document(
    views: list[dict], accessors: list[dict], data: bytes, output: int = 1, uri: str | None = None
) -> dict:
    return {
        "asset": {"version": "2.0"},
        "nodes": [{"name": "n"}],
        "buffers": [
            {
                "byteLength": len(data),
                "uri": uri
                or "data:application/octet-stream;base64," + base64.b64encode(data).decode(),
            }
        ],
        "bufferViews": views,
        "accessors": accessors,
        "animations": [
            {
                "samplers": [{"input": 0, "output": output}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}],
            }
        ],
    }


TIMES = np.array([0.0, 1.0, 2.0], dtype=np.float32)


@pytest.mark.parametrize(("ctype", "dtype", "scale"), [(5122, "<i2", 32767.0), (5120, "i1", 127.0)])
def test_normalized_integer_rotations(ctype: int, dtype: str, scale: float):
    q = np.array([[0, 0, 0, 1], [0, 0.7071068, 0, 0.7071068], [0, -1, 0, 0]])
    raw = np.round(q * scale).astype(dtype)
    raw[2, 1] = -scale - 1  # the most negative value decodes to -1 (max(c / scale, -1))
    data = TIMES.tobytes() + raw.tobytes()
    doc = document(
        [
            {"buffer": 0, "byteLength": 12},
            {"buffer": 0, "byteOffset": 12, "byteLength": raw.nbytes},
        ],
        [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "SCALAR",
                "min": [0],
                "max": [2],
            },
            {
                "bufferView": 1,
                "componentType": ctype,
                "normalized": True,
                "count": 3,
                "type": "VEC4",
            },
        ],
        data,
    )
    track = read_clips(parse_gltf(json.dumps(doc).encode(), "q.gltf", "."))[0].tracks[0]
    expected = np.maximum(raw.astype(np.float64) / scale, -1.0)
    assert np.array_equal(track.values, expected)
    assert track.values[2, 1] == -1.0


def test_byte_stride_is_honoured():
    q = np.array([[0, 0, 0, 1], [0, 0.6, 0, 0.8], [0, 1, 0, 0]], dtype=np.float32)
    padded = np.zeros((3, 6), dtype=np.float32)  # 24-byte stride: 4 values + 2 of padding
    padded[:, :4] = q
    padded[:, 4:] = 99.0
    data = TIMES.tobytes() + padded.tobytes()
    doc = document(
        [
            {"buffer": 0, "byteLength": 12},
            {"buffer": 0, "byteOffset": 12, "byteLength": padded.nbytes, "byteStride": 24},
        ],
        [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "SCALAR",
                "min": [0],
                "max": [2],
            },
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC4"},
        ],
        data,
    )
    track = read_clips(parse_gltf(json.dumps(doc).encode(), "s.gltf", "."))[0].tracks[0]
    assert np.array_equal(track.values, q.astype(np.float64))


def test_sparse_substitution():
    base = np.tile(np.array([0, 0, 0, 1], dtype=np.float32), (3, 1))
    indices = np.array([2], dtype=np.uint16)
    values = np.array([[0, 1, 0, 0]], dtype=np.float32)
    data = TIMES.tobytes() + base.tobytes() + indices.tobytes() + b"\0\0" + values.tobytes()
    doc = document(
        [
            {"buffer": 0, "byteLength": 12},
            {"buffer": 0, "byteOffset": 12, "byteLength": 48},
            {"buffer": 0, "byteOffset": 60, "byteLength": 2},
            {"buffer": 0, "byteOffset": 64, "byteLength": 16},
        ],
        [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "SCALAR",
                "min": [0],
                "max": [2],
            },
            {
                "bufferView": 1,
                "componentType": 5126,
                "count": 3,
                "type": "VEC4",
                "sparse": {
                    "count": 1,
                    "indices": {"bufferView": 2, "componentType": 5123},
                    "values": {"bufferView": 3},
                },
            },
        ],
        data,
    )
    track = read_clips(parse_gltf(json.dumps(doc).encode(), "p.gltf", "."))[0].tracks[0]
    assert np.array_equal(track.values, [[0, 0, 0, 1], [0, 0, 0, 1], [0, 1, 0, 0]])


def test_external_buffer_and_embed_output(tmp_path: Path):
    q = np.array([[0, 0, 0, 1], [0, 0.6, 0, 0.8], [0, 1, 0, 0]], dtype=np.float32)
    data = TIMES.tobytes() + q.tobytes()
    (tmp_path / "data.bin").write_bytes(data)
    doc = document(
        [{"buffer": 0, "byteLength": 12}, {"buffer": 0, "byteOffset": 12, "byteLength": 48}],
        [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "SCALAR",
                "min": [0],
                "max": [2],
            },
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC4"},
        ],
        data,
        uri="data.bin",
    )
    src = tmp_path / "ext.gltf"
    src.write_text(json.dumps(doc))
    out = tmp_path / "out" / "embedded.gltf"
    out.parent.mkdir()
    result = CliRunner().invoke(
        main, ["convert", str(src), "-o", str(out), "--embed"], catch_exceptions=False
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in out.parent.iterdir()) == ["embedded.gltf"]
    written = json.loads(out.read_text())
    assert written["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")
    (track,) = read_clips(load_gltf(out))[0].tracks
    assert np.array_equal(track.values, q.astype(np.float64))


def test_images_in_the_binary_chunk_survive(tmp_path: Path):
    from .conftest import ASSETS

    src = ASSETS / "CesiumMilkTruck" / "CesiumMilkTruck.gltf"  # external .jpg texture
    glb = tmp_path / "truck.glb"
    assert CliRunner().invoke(main, ["convert", str(src), "-o", str(glb)]).exit_code == 0
    doc = load_gltf(glb)
    image = doc.json["images"][0]
    assert "uri" not in image and image["mimeType"] == "image/jpeg"
    assert (
        bytes(doc.buffer_view_bytes(image["bufferView"]))
        == (src.parent / "CesiumMilkTruck.jpg").read_bytes()
    )
    # And from that GLB back to a GLB: the embedded image bytes are kept as they are.
    again = tmp_path / "again.glb"
    assert CliRunner().invoke(main, ["convert", str(glb), "-o", str(again)]).exit_code == 0
    doc2 = load_gltf(again)
    assert bytes(doc2.buffer_view_bytes(doc2.json["images"][0]["bufferView"])) == bytes(
        doc.buffer_view_bytes(image["bufferView"])
    )
