"""The reader's shortcuts give exactly what the plain paths give: GLB chunks read straight
from the file, shared sampler inputs checked once, track values decoded without a copy,
node names counted once."""

from __future__ import annotations

import base64
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from quatanim.errors import InputError
from quatanim.io.gltf_doc import CHUNK_BIN, CHUNK_JSON, load_gltf, parse_gltf
from quatanim.io.gltf_read import read_clips, target_label

from .conftest import ASSETS


def _glb(chunks: list[tuple[int, bytes]], *, pad: bool = True, total: int | None = None) -> bytes:
    body = b""
    for ctype, data in chunks:
        body += struct.pack("<II", len(data), ctype) + data
        body += (b" " if ctype == CHUNK_JSON else b"\0") * (-len(data) % 4 if pad else 0)
    length = 12 + len(body) if total is None else total
    return struct.pack("<4sII", b"glTF", 2, length) + body


def _glb_variants() -> dict[str, bytes]:
    box = (ASSETS / "BoxAnimated" / "BoxAnimated.glb").read_bytes()
    json_len = struct.unpack_from("<I", box, 12)[0]
    json_chunk = box[20 : 20 + json_len]
    bin_len = struct.unpack_from("<I", box, 20 + json_len)[0]
    bin_chunk = box[28 + json_len : 28 + json_len + bin_len]
    return {
        "as is": box,
        "unknown chunk after BIN": _glb(
            [(CHUNK_JSON, json_chunk), (CHUNK_BIN, bin_chunk), (7, b"x")]
        ),
        "unknown chunk before BIN": _glb(
            [(CHUNK_JSON, json_chunk), (7, b"xyz"), (CHUNK_BIN, bin_chunk)]
        ),
        "unpadded last chunk": _glb(
            [(CHUNK_JSON, json_chunk), (CHUNK_BIN, bin_chunk + b"\0")], pad=False
        ),
        "no BIN chunk": _glb([(CHUNK_JSON, json_chunk)]),
        "two BIN chunks": _glb(
            [(CHUNK_JSON, json_chunk), (CHUNK_BIN, bin_chunk), (CHUNK_BIN, b"")]
        ),
        "BIN first": _glb([(CHUNK_BIN, bin_chunk), (CHUNK_JSON, json_chunk)]),
        "truncated": box[:-5],
        "header too long": box[:8] + struct.pack("<I", len(box) + 4) + box[12:],
        "header too short": box[:8] + struct.pack("<I", len(box) - 4) + box[12:],
        "chunk runs past the end": box[: 20 + json_len]
        + struct.pack("<I", bin_len + 8)
        + box[24 + json_len :],
        "truncated chunk header": _glb([(CHUNK_JSON, json_chunk)]) + b"\0" * 4,
        "header only": struct.pack("<4sII", b"glTF", 2, 12),
        "version 1": box[:4] + struct.pack("<I", 1) + box[8:],
        "bad JSON": _glb([(CHUNK_JSON, b"{nope"), (CHUNK_BIN, bin_chunk)]),
    }


def _outcome(load) -> object:
    try:
        doc = load()
    except InputError as exc:
        return str(exc)
    return json.dumps(doc.json), [bytes(b) for b in doc.buffers], doc.is_glb, doc.base_dir


@pytest.mark.gltf_invalid_ok
@pytest.mark.parametrize("name", list(_glb_variants()))
def test_glb_file_loads_exactly_like_its_bytes(tmp_path: Path, name: str):
    blob = _glb_variants()[name]
    path = tmp_path / "v.glb"
    path.write_bytes(blob)
    fix = _outcome(lambda: parse_gltf(blob, str(path)))
    assert _outcome(lambda: load_gltf(path)) == fix
    for b in [] if isinstance(fix, str) else load_gltf(path).buffers:
        assert type(b) is bytes


def _doc(times: list[float], n_channels: int, names: list[str | None] | None = None) -> dict:
    t = np.array(times, dtype=np.float32)
    q = np.tile(np.array([0, 0, 0, 1], dtype=np.float32), (len(times), 1))
    data = t.tobytes() + q.tobytes()
    names = names or [f"n{i}" for i in range(n_channels)]
    return {
        "asset": {"version": "2.0"},
        "nodes": [{} if name is None else {"name": name} for name in names],
        "buffers": [
            {
                "byteLength": len(data),
                "uri": "data:application/octet-stream;base64," + base64.b64encode(data).decode(),
            }
        ],
        "bufferViews": [
            {"buffer": 0, "byteLength": t.nbytes},
            {"buffer": 0, "byteOffset": t.nbytes, "byteLength": q.nbytes},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(times), "type": "SCALAR"},
            {"bufferView": 1, "componentType": 5126, "count": len(times), "type": "VEC4"},
        ],
        "animations": [
            {
                "samplers": [{"input": 0, "output": 1} for _ in range(n_channels)],
                "channels": [
                    {"sampler": i, "target": {"node": i % len(names), "path": "rotation"}}
                    for i in range(n_channels)
                ],
            }
        ],
    }


def _parse(doc: dict):
    return parse_gltf(json.dumps(doc).encode(), "t.gltf", ".")


def test_shared_input_is_rejected_at_its_first_sampler():
    with pytest.raises(InputError) as err:
        read_clips(_parse(_doc([0.0, 2.0, 1.0], 3)))
    assert str(err.value) == (
        "t.gltf: /animations/0/samplers/0/input: key 2 time 1 is not after key 1 time 2; "
        "expected strictly increasing times"
    )
    (clip,) = read_clips(_parse(_doc([0.0, 2.0, 1.0], 3)), check_times=False)
    assert [t.key_count for t in clip.tracks] == [3, 3, 3]


@pytest.mark.parametrize("cached_first", [False, True])
def test_track_values_are_the_tracks_own(cached_first: bool):
    doc = _parse(_doc([0.0, 1.0, 2.0], 2))
    if cached_first:
        doc.read_accessor(1)
    a, b = read_clips(doc)[0].tracks
    assert np.shares_memory(a.times, b.times) and not a.times.flags.writeable
    for track in (a, b):
        assert track.values.dtype == np.float64 and track.values.shape == (3, 4)
        assert track.values.flags.writeable and track.values.flags.c_contiguous
    a.values[0, 0] = 5.0
    assert b.values[0, 0] == 0.0
    assert np.array_equal(doc.read_accessor(1), np.tile([0.0, 0, 0, 1], (3, 1)))
    assert not doc.read_accessor(1).flags.writeable


def test_target_labels_match_target_label():
    names = ["a", "b", "a", None, "#3", "", "c"]
    doc = _doc([0.0, 1.0], 2 * len(names), names)
    (clip,) = read_clips(_parse(doc))
    nodes = doc["nodes"]
    assert [t.target for t in clip.tracks] == [
        target_label(nodes, i % len(names)) for i in range(14)
    ]
    assert [t.target for t in clip.tracks[:7]] == ["#0", "b", "#2", "#3", "#4", "#5", "c"]
