"""Build the corpus of malformed glTF files in this folder (deterministic).

Run: .venv/bin/python tests/malformed/make_corpus.py. Each case is a file plus the exact
error line quatanim must print for it (after ``Error: ``), listed in ``cases.json``:
``{"file": ..., "error": ..., "what": ...}``. ``{f}`` in an error stands for the file path.
`readable` lists the files here that are unusual but valid (meshopt-compressed animation
data), which every command must read.

The compressed cases (``meshopt_*``) hold the rotation keys as gltfpack writes them: the
QUATERNION filter at 12 bits over meshoptimizer's attribute codec (encoded with the `meshopt`
package, which is deterministic), in a buffer view whose own buffer is a fallback buffer
with no data.
"""

from __future__ import annotations

import base64
import copy
import json
import struct
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE.parents[1]) not in sys.path:  # (run as a script: the tests package)
    sys.path.insert(0, str(HERE.parents[1]))
from tests.glb_files import glb_bytes  # noqa: E402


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


EXT = "EXT_meshopt_compression"
KHR = "KHR_meshopt_compression"


def compressed_document(ext: str = EXT, version: int = 0) -> tuple[dict, bytes]:
    """`base_document` with its rotation keys compressed (view 1, accessor 1 normalized
    shorts): times, then the compressed stream, in buffer 0; buffer 1 is the fallback."""
    import meshopt

    doc, data = base_document()
    times = data[:12]
    quats = np.frombuffer(data[12:], dtype=np.float32).reshape(3, 4)
    stream = meshopt.encode_gltf_buffer(
        meshopt.encode_filter_quat(quats, 8, 12), "ATTRIBUTES", version=version
    )
    payload = times + stream
    doc["extensionsUsed"] = [ext]
    doc["extensionsRequired"] = [ext]
    doc["buffers"] = [
        {"byteLength": len(payload)},
        {"byteLength": 24, "extensions": {ext: {"fallback": True}}},
    ]
    doc["bufferViews"][1] = {
        "buffer": 1,
        "byteOffset": 0,
        "byteLength": 24,
        "extensions": {
            ext: {
                "buffer": 0,
                "byteOffset": 12,
                "byteLength": len(stream),
                "byteStride": 8,
                "mode": "ATTRIBUTES",
                "filter": "QUATERNION",
                "count": 3,
            }
        },
    }
    doc["accessors"][1].update(componentType=5122, normalized=True)
    return doc, payload


def readable() -> list[tuple[str, bytes, str]]:
    """Valid files every command reads: (name, bytes, what)."""
    out = []
    for ext, version, name in ((EXT, 0, "meshopt_animation"), (KHR, 1, "meshopt_animation_khr")):
        doc, payload = compressed_document(ext, version)
        what = f"rotation keys compressed with {ext} (attribute codec v{version}, QUATERNION)"
        out.append((name + ".gltf", embedded(doc, payload), what))
    return out


def embedded(doc: dict, data: bytes) -> bytes:
    doc = copy.deepcopy(doc)
    doc["buffers"][0]["uri"] = (
        "data:application/octet-stream;base64," + base64.b64encode(data).decode()
    )
    return json.dumps(doc, indent=1).encode()


def cases() -> list[tuple[str, bytes, str, str]]:
    doc, data = base_document()
    good_glb = glb_bytes(doc, data)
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
        "pointer_dangling_sampler",
        lambda d: d["animations"][0]["channels"].append(
            {
                "sampler": 7,
                "target": {
                    "path": "pointer",
                    "extensions": {
                        "KHR_animation_pointer": {"pointer": "/nodes/0/rotation"}
                    },
                },
            }
        ),
        "{f}: /animations/0/channels/1/sampler: sampler 7 does not exist (the animation has 1)",
        "a KHR_animation_pointer channel names a missing sampler",
    )
    mutated(
        "stride_not_integer",
        lambda d: d["bufferViews"][1].update(byteStride=16.0),
        "{f}: /bufferViews/1/byteStride: expected an integer byteStride, got 16.0",
        "byteStride written as a float",
    )
    mutated(
        "sparse_indices_not_object",
        lambda d: d["accessors"][1].update(
            sparse={"count": 1, "indices": 5, "values": {"bufferView": 1}}
        ),
        "{f}: /accessors/1/sparse/indices: expected an object, got 5",
        "sparse indices given as a number",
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
    out.extend(compressed_cases())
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


def compressed_cases() -> list[tuple[str, bytes, str, str]]:
    """Broken EXT_meshopt_compression views (and buffers without data), each one line."""
    doc, payload = compressed_document()
    spec = doc["bufferViews"][1]["extensions"][EXT]
    stream_len = spec["byteLength"]
    eptr = "/bufferViews/1/extensions/EXT_meshopt_compression"
    out: list[tuple[str, bytes, str, str]] = []

    def mutated(name: str, change, error: str, what: str, data: bytes = payload) -> None:
        d = copy.deepcopy(doc)
        change(d, d["bufferViews"][1]["extensions"][EXT])
        out.append(("meshopt_" + name + ".gltf", embedded(d, data), error, what))

    mutated(
        "truncated",
        lambda d, e: (d["buffers"][0].update(byteLength=12 + 30), e.update(byteLength=30)),
        f"{{f}}: {eptr}: byteLength 30 is too short for 3 elements of 8 bytes (ATTRIBUTES "
        "needs at least 41); the compressed data is truncated",
        "compressed stream cut short",
        payload[: 12 + 30],
    )
    mutated(
        "truncated_tail",
        lambda d, e: (
            d["buffers"][0].update(byteLength=len(payload) - 4),
            e.update(byteLength=stream_len - 4),
        ),
        f"{{f}}: {eptr}: cannot decode the compressed data: the data does not end where "
        "the elements do (wrong count or byteStride, or bytes left over)",
        "compressed stream missing its last bytes",
        payload[:-4],
    )
    mutated(
        "bad_header",
        lambda d, e: None,
        f"{{f}}: {eptr}: bad header byte 0x00 for ATTRIBUTES; expected 0xa0",
        "compressed stream with a wrong header byte",
        payload[:12] + b"\0" + payload[13:],
    )
    mutated(
        "v1_in_ext",
        lambda d, e: None,
        f"{{f}}: {eptr}: bad header byte 0xa1 for ATTRIBUTES (version 1 of the attribute "
        "codec is only allowed with KHR_meshopt_compression); expected 0xa0",
        "attribute codec version 1 under the EXT name",
        payload[:12] + b"\xa1" + payload[13:],
    )
    mutated(
        "wrong_count",
        lambda d, e: e.update(count=4),
        f"{{f}}: {eptr}: count 4 x byteStride 8 = 32 bytes, but the buffer view's byteLength is 24",
        "compressed count that does not fill the buffer view",
    )
    mutated(
        "count_mismatch",
        lambda d, e: (
            e.update(count=100),
            d["bufferViews"][1].update(byteLength=800),
            d["buffers"][1].update(byteLength=800),
        ),
        f"{{f}}: {eptr}: cannot decode the compressed data: the data ends before all "
        "elements are decoded (truncated, or count too large)",
        "a count larger than the stream holds",
    )
    mutated(
        "huge_count",
        lambda d, e: (
            e.update(count=2_000_000_000),
            d["bufferViews"][1].update(byteLength=16_000_000_000),
            d["buffers"][1].update(byteLength=16_000_000_000),
        ),
        f"{{f}}: {eptr}: byteLength {stream_len} is too short for 2000000000 elements of 8 "
        "bytes (ATTRIBUTES needs at least 250000033); the compressed data is truncated",
        "a compressed view claiming 16 GB (refused before anything is allocated)",
    )
    mutated(
        "wrong_stride",
        lambda d, e: (e.update(byteStride=12, count=2),),
        f"{{f}}: {eptr}/byteStride: byteStride 12 for the QUATERNION filter; expected 8",
        "QUATERNION filter with a 12-byte stride",
    )
    mutated(
        "odd_stride",
        lambda d, e: (e.update(byteStride=6, count=4, filter="NONE"),),
        f"{{f}}: {eptr}/byteStride: byteStride 6 for ATTRIBUTES; expected a multiple of 4 "
        "from 4 to 256",
        "attribute stride not a multiple of 4",
    )
    mutated(
        "unknown_filter",
        lambda d, e: e.update(filter="WAVELET"),
        f"{{f}}: {eptr}/filter: unknown filter 'WAVELET' for EXT_meshopt_compression; "
        "expected NONE, OCTAHEDRAL, QUATERNION or EXPONENTIAL",
        "unknown compression filter",
    )
    mutated(
        "color_in_ext",
        lambda d, e: e.update(filter="COLOR"),
        f"{{f}}: {eptr}/filter: unknown filter 'COLOR' for EXT_meshopt_compression (COLOR is "
        "KHR_meshopt_compression's); expected NONE, OCTAHEDRAL, QUATERNION or EXPONENTIAL",
        "the KHR-only COLOR filter under the EXT name",
    )
    mutated(
        "unknown_mode",
        lambda d, e: e.update(mode="QUADS"),
        f"{{f}}: {eptr}/mode: unknown mode 'QUADS'; expected ATTRIBUTES, TRIANGLES or INDICES",
        "unknown compression mode",
    )
    mutated(
        "filter_on_indices",
        lambda d, e: e.update(mode="INDICES"),
        f"{{f}}: {eptr}/filter: mode INDICES takes no filter, got 'QUATERNION'",
        "a filter on index data",
    )
    mutated(
        "outside_buffer",
        lambda d, e: e.update(byteLength=5000),
        f"{{f}}: {eptr}: compressed bytes 12..5012 are outside buffer 0 ({len(payload)} bytes)",
        "compressed range past the end of its buffer",
    )
    mutated(
        "from_fallback",
        lambda d, e: e.update(buffer=1),
        f"{{f}}: {eptr}/buffer: buffer 1 is a fallback buffer with no data; expected the "
        "buffer that holds the compressed bytes",
        "compressed data read from the data-less fallback buffer",
    )
    mutated(
        "fallback_used",
        lambda d, e: d["bufferViews"][0].update(buffer=1),
        "{f}: /bufferViews/0/buffer: buffer 1 has no data: it is a fallback buffer of "
        "EXT_meshopt_compression, for compressed views only, and this buffer view has no "
        "EXT_meshopt_compression to decode",
        "an uncompressed view reading the fallback buffer directly",
    )
    plain, data = base_document()
    plain = copy.deepcopy(plain)
    plain["buffers"].append({"byteLength": 4})
    plain["bufferViews"][0]["buffer"] = 1
    out.append(
        (
            "no_uri.gltf",
            embedded(plain, data),
            "{f}: /buffers/1: buffer has no uri and only buffer 0 can be a GLB's BIN chunk; "
            "expected a uri (file or data:) (a buffer without data is allowed only as the "
            "fallback of EXT_meshopt_compression or KHR_meshopt_compression views)",
            "a plain buffer without a uri",
        )
    )
    return out


def main() -> None:
    listing = []
    for name, data, error, what in cases():
        (HERE / name).write_bytes(data)
        listing.append({"file": name, "error": error, "what": what})
    for name, data, _ in readable():
        (HERE / name).write_bytes(data)
    (HERE / "cases.json").write_text(json.dumps(listing, indent=1) + "\n")


if __name__ == "__main__":
    main()
