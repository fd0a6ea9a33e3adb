"""Building and splitting GLB files in tests (no pytest here: the malformed corpus
generator, `tests/malformed/make_corpus.py`, a script of its own, uses them too)."""

from __future__ import annotations

import json
import struct


def glb_parts(data: bytes) -> tuple[dict, bytes]:
    """A GLB's JSON (parsed) and its BIN chunk."""
    json_len = struct.unpack_from("<I", data, 12)[0]
    bin_start = 20 + json_len + 8
    bin_len = struct.unpack_from("<I", data, 20 + json_len)[0]
    return json.loads(data[20 : 20 + json_len]), data[bin_start : bin_start + bin_len]


def glb_bytes(doc: dict, binary: bytes) -> bytes:
    """A GLB of `doc` and `binary` (each chunk padded to 4 bytes)."""
    body = json.dumps(doc).encode()
    body += b" " * (-len(body) % 4)
    binary += b"\0" * (-len(binary) % 4)
    chunks = struct.pack("<II", len(body), 0x4E4F534A) + body
    chunks += struct.pack("<II", len(binary), 0x004E4942) + binary
    return struct.pack("<4sII", b"glTF", 2, 12 + len(chunks)) + chunks


def glb_with_arrays(doc: dict, arrays: list) -> bytes:
    """A GLB of `doc` whose accessor i is `arrays[i]` (numpy; float32 or uint16; 1-D as
    SCALAR, (n, k) as VECk), each in a buffer view of its own, with its min and max."""
    import numpy as np

    blob, views, accessors = b"", [], []
    for i, a in enumerate(arrays):
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": a.nbytes})
        blob += a.tobytes() + b"\0" * (-a.nbytes % 4)
        flat = a.reshape(a.shape[0], -1)
        accessors.append(
            {
                "bufferView": i,
                "componentType": 5123 if a.dtype == np.uint16 else 5126,
                "count": int(a.shape[0]),
                "type": "SCALAR" if a.ndim == 1 else f"VEC{a.shape[1]}",
                "min": flat.min(axis=0).tolist(),
                "max": flat.max(axis=0).tolist(),
            }
        )
    whole = {**doc, "accessors": accessors, "bufferViews": views}
    whole["buffers"] = [{"byteLength": len(blob)}]
    return glb_bytes(whole, blob)
