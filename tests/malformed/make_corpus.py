"""Build the corpus of malformed glTF files in this folder (deterministic).

Run: python tests/malformed/make_corpus.py. Each case is a file plus the exact error line
quatanim must print for it (after ``Error: ``), listed in ``cases.json``:
``{"file": ..., "error": ..., "what": ...}``. ``{f}`` in an error stands for the file path.
"""

from __future__ import annotations

import base64
import copy
import json
import struct
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def base_document() -> tuple[dict, bytes]:
    """A valid glTF: one node, one rotation channel of 3 keys, data in one buffer."""
    times = np.array([0.0, 0.5, 1.0], dtype=np.float32)
    quats = np.array([[0, 0, 0, 1], [0, 0.7071068, 0, 0.7071068], [0, 1, 0, 0]], dtype=np.float32)
    data = times.tobytes() + quats.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"name": "spinner"}],
        "buffers": [{"byteLength": len(data)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 12},
            {"buffer": 0, "byteOffset": 12, "byteLength": 48},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 3,
                "type": "SCALAR",
                "min": [0],
                "max": [1],
            },
            {"bufferView": 1, "componentType": 5126, "count": 3, "type": "VEC4"},
        ],
        "animations": [
            {
                "name": "spin",
                "samplers": [{"input": 0, "output": 1, "interpolation": "LINEAR"}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}],
            }
        ],
    }
    return doc, data


def embedded(doc: dict, data: bytes) -> bytes:
    doc = copy.deepcopy(doc)
    doc["buffers"][0]["uri"] = (
        "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    )
    return json.dumps(doc, indent=1).encode()


def glb(doc: dict, data: bytes) -> bytes:
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    data += b"\0" * (-len(data) % 4)
    chunks = struct.pack("<II", len(body), 0x4E4F534A) + body
    chunks += struct.pack("<II", len(data), 0x004E4942) + data
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def cases() -> list[tuple[str, bytes, str, str]]:
    doc, data = base_document()
    good_glb = glb(doc, data)
    out: list[tuple[str, bytes, str, str]] = []

    def mutated(name: str, change, error: str, what: str) -> None:
        d = copy.deepcopy(doc)
        change(d)
        out.append((name + ".gltf", embedded(d, data), error, what))

    out.append(
        (
            "truncated.glb",
            good_glb[: len(good_glb) // 2],
            f"{{f}}: byte 8: GLB header says {len(good_glb)} bytes, file has {len(good_glb) // 2}",
            "truncated GLB",
        )
    )
    out.append(
        (
            "tiny.glb",
            good_glb[:7],
            "{f}: byte 0: truncated GLB: 7 bytes, header needs 12",
            "shorter than the GLB header",
        )
    )
    out.append(
        (
            "wrong_magic.glb",
            b"glTX" + good_glb[4:],
            "{f}: byte 0: wrong magic b'glTX'; expected b'glTF' (GLB)",
            "wrong magic",
        )
    )
    lying = bytearray(good_glb)
    struct.pack_into("<I", lying, 12, 10_000_000)
    out.append(
        (
            "lying_chunk.glb",
            bytes(lying),
            f"{{f}}: byte 12: chunk length 10000000 runs past the end of the file "
            f"({len(good_glb) - 20} left)",
            "JSON chunk length larger than the file",
        )
    )
    v1 = bytearray(good_glb)
    struct.pack_into("<I", v1, 4, 1)
    out.append(
        ("version1.glb", bytes(v1), "{f}: byte 4: GLB version 1; expected 2", "GLB version 1")
    )
    out.append(
        (
            "invalid_json.gltf",
            b'{"asset": {"version": "2.0"},',
            "{f}: line 1 column 30: invalid JSON: Expecting property name enclosed in double "
            "quotes",
            "invalid JSON",
        )
    )
    out.append(
        (
            "not_object.gltf",
            b"[1, 2]",
            "{f}: /: expected a JSON object at the top level",
            "JSON array at the top",
        )
    )
    mutated(
        "dangling_accessor",
        lambda d: d["animations"][0]["samplers"][0].update(output=7),
        "{f}: /animations/0/samplers/0/output: index 7 is out of range (accessors has 2)",
        "sampler output names a missing accessor",
    )
    mutated(
        "dangling_node",
        lambda d: d["animations"][0]["channels"][0]["target"].update(node=3),
        "{f}: /animations/0/channels/0/target/node: index 3 is out of range (nodes has 1)",
        "channel targets a missing node",
    )
    mutated(
        "dangling_sampler",
        lambda d: d["animations"][0]["channels"][0].update(sampler=2),
        "{f}: /animations/0/channels/0/sampler: sampler 2 does not exist (the animation has 1)",
        "channel names a missing sampler",
    )
    mutated(
        "wrong_output_type",
        lambda d: d["accessors"][1].update(type="VEC3", count=4),
        "{f}: /animations/0/samplers/0/output: accessor 1 is VEC3/5126; expected VEC4 float "
        "or normalized integer for rotation",
        "rotation output is VEC3",
    )
    mutated(
        "wrong_input_type",
        lambda d: d["accessors"][0].update(componentType=5123),
        "{f}: /animations/0/samplers/0/input: accessor 0 is SCALAR/5123; expected SCALAR "
        "float (5126) times",
        "input accessor of unsigned shorts",
    )
    mutated(
        "wrong_count",
        lambda d: d["accessors"][1].update(count=2),
        "{f}: /animations/0/samplers/0/output: 2 values for 3 keys; expected 3",
        "output count differs from input count",
    )
    mutated(
        "cubic_count",
        lambda d: d["animations"][0]["samplers"][0].update(interpolation="CUBICSPLINE"),
        "{f}: /animations/0/samplers/0/output: 3 values for 3 keys; expected 9 (in-tangent, "
        "value, out-tangent per key)",
        "CUBICSPLINE needs 3 values per key",
    )
    mutated(
        "huge_count",
        lambda d: d["accessors"][1].update(count=2_000_000_000),
        "{f}: /accessors/1: 2000000000 elements at byteOffset 0 need 32000000000 bytes, "
        "buffer view 1 has 48",
        "a count that would allocate 32 GB",
    )
    mutated(
        "view_outside_buffer",
        lambda d: d["bufferViews"][1].update(byteLength=4800),
        "{f}: /bufferViews/1: bytes 12..4812 are outside buffer 0 (60 bytes)",
        "buffer view past the end of its buffer",
    )
    mutated(
        "long_buffer",
        lambda d: d["buffers"][0].update(byteLength=6000),
        "{f}: /buffers/0/byteLength: byteLength 6000 but the data has only 60 bytes",
        "buffer claims more bytes than it has",
    )
    bad_times = np.array([0.0, 1.0, 0.5], dtype=np.float32).tobytes() + data[12:]
    d = copy.deepcopy(doc)
    out.append(
        (
            "times_decreasing.gltf",
            embedded(d, bad_times),
            "{f}: /animations/0/samplers/0/input: key 2 time 0.5 is not after key 1 time 1; "
            "expected strictly increasing times",
            "sampler times go backwards",
        )
    )
    nan_values = (
        data[:12]
        + np.array([[0, 0, 0, 1], [np.nan, 0, 0, 1], [0, 1, 0, 0]], dtype=np.float32).tobytes()
    )
    out.append(
        (
            "nan_values.gltf",
            embedded(doc, nan_values),
            "{f}: /accessors/1: element 1 is NaN or infinite; expected finite",
            "NaN in a quaternion",
        )
    )
    for name, uri, what in (
        ("absolute_uri", "/etc/passwd", "absolute path"),
        ("escape_uri", "../../secret.bin", "parent-folder escape"),
        ("http_uri", "http://example.com/a.bin", "network URL"),
        ("file_uri", "file:///etc/passwd", "file: URL"),
    ):
        d = copy.deepcopy(doc)
        d["buffers"][0]["uri"] = uri
        if name == "escape_uri":
            error = f"{{f}}: /buffers/0/uri: URI {uri!r} points outside the asset's folder; refused"
        else:
            error = (
                f"{{f}}: /buffers/0/uri: URI {uri!r} is not a relative path inside the "
                "asset's folder; quatanim reads no URLs and no absolute paths"
            )
        out.append((name + ".gltf", json.dumps(d).encode(), error, what))
    d = copy.deepcopy(doc)
    d["buffers"][0]["uri"] = "data:application/octet-stream,AAAA"
    out.append(
        (
            "data_uri_not_base64.gltf",
            json.dumps(d).encode(),
            "{f}: /buffers/0/uri: data URI is not base64; expected data:...;base64,...",
            "data URI without base64",
        )
    )
    d = copy.deepcopy(doc)
    d["extensionsUsed"] = ["EXT_meshopt_compression"]
    d["bufferViews"][1]["extensions"] = {
        "EXT_meshopt_compression": {
            "buffer": 0,
            "byteOffset": 12,
            "byteLength": 48,
            "byteStride": 16,
            "count": 3,
            "mode": "ATTRIBUTES",
        }
    }
    out.append(
        (
            "meshopt_animation.gltf",
            embedded(d, data),
            "{f}: /bufferViews/1: buffer view is compressed with EXT_meshopt_compression, "
            "which quatanim cannot decode; decompress it first (e.g. gltf-transform copy)",
            "animation data compressed with EXT_meshopt_compression",
        )
    )
    mutated(
        "bad_interpolation",
        lambda d: d["animations"][0]["samplers"][0].update(interpolation="BEZIER"),
        "{f}: /animations/0/samplers/0/interpolation: unknown interpolation 'BEZIER'; "
        "expected LINEAR, STEP or CUBICSPLINE",
        "unknown interpolation",
    )
    mutated(
        "not_gltf2",
        lambda d: d["asset"].update(version="1.0"),
        "{f}: /asset/version: expected a glTF 2.x asset",
        "glTF 1.0 asset",
    )
    return out


def main() -> None:
    listing = []
    for name, data, error, what in cases():
        (HERE / name).write_bytes(data)
        listing.append({"file": name, "error": error, "what": what})
    (HERE / "cases.json").write_text(json.dumps(listing, indent=1) + "\n")


if __name__ == "__main__":
    main()
