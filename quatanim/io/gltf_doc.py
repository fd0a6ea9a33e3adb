"""A glTF 2.0 document as its raw JSON plus buffer bytes: safe loading and faithful saving.

quatanim keeps the JSON as parsed (a dict in file order) instead of mapping it to typed
objects, so everything it does not change (extensions, extras, unknown properties, key
order) is written back exactly. Binary data is bounds-checked against the real bytes before
any array is created: a small hostile file cannot make it allocate much, read outside the
asset's folder, or reach the network.

Buffer views compressed with EXT_meshopt_compression or KHR_meshopt_compression are decoded
on first use (`quatanim.io.gltf_meshopt`) and read exactly like plain views; a buffer that is
only their fallback may have no data at all (``buffers[i] is None``). Written back, every
compressed view keeps its compressed bytes and its extension object. The attribute
accessors of KHR_draco_mesh_compression primitives, which have no bufferView, read as their
Draco attributes decode (`quatanim.io.gltf_draco`).
"""

from __future__ import annotations

import base64
import binascii
import json
import os
import stat
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import quote, unquote

import numpy as np

from quatanim.errors import InputError, OutputError
from quatanim.io.atomic import same_file, write_files_atomically
from quatanim.io.gltf_meshopt import (
    COMPRESSION_EXTENSIONS,
    MAX_RATIO,
    decode_view,
    fallback_buffers,
    fallback_name,
    view_compression,
)

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

COMPONENT_DTYPES: dict[int, np.dtype[Any]] = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
TYPE_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
FLOAT = 5126


@dataclass
class GltfDocument:
    """A loaded glTF: `json` is the parsed document, `buffers[i]` the bytes of buffer i
    (None for a compression fallback buffer that has no data).

    `path` is the file it came from (for messages) and `base_dir` the folder relative URIs
    resolve against.
    """

    json: dict[str, Any]
    buffers: list[bytes | None]
    path: str = "<memory>"
    base_dir: str = "."
    is_glb: bool = False
    _cache: dict[int, np.ndarray] = field(default_factory=dict, repr=False)
    #: Decoded bytes of compressed buffer views, by view index.
    _views: dict[int, bytes] = field(default_factory=dict, repr=False)
    #: Accessors whose data is in a Draco primitive (`gltf_draco.draco_sources`), once read.
    _draco_sources: dict[int, Any] | None = field(default=None, repr=False)
    #: Decoded Draco geometry, by the index of the view holding it.
    _draco: dict[int, Any] = field(default_factory=dict, repr=False)

    def clear_caches(self) -> None:
        """Forget decoded accessors and views (after accessor or view indices changed)."""
        self._cache.clear()
        self._views.clear()
        self._draco_sources = None
        self._draco.clear()

    def share_caches(self, other: GltfDocument) -> None:
        """Reuse `other`'s decoded views: for a copy whose views are still `other`'s."""
        self._views = dict(other._views)

    # -- access helpers -------------------------------------------------------------------
    def items(self, key: str) -> list[dict[str, Any]]:
        value = self.json.get(key, [])
        if not isinstance(value, list):
            raise InputError(self.path, f"/{key}", f"expected an array, got {type(value).__name__}")
        return value

    def get(self, key: str, index: Any, pointer: str) -> dict[str, Any]:
        """``json[key][index]`` with a clear error for a dangling or mistyped index."""
        items = self.items(key)
        if not isinstance(index, int) or isinstance(index, bool):
            raise InputError(self.path, pointer, f"expected an index into {key}, got {index!r}")
        if not 0 <= index < len(items):
            raise InputError(
                self.path, pointer, f"index {index} is out of range ({key} has {len(items)})"
            )
        item = items[index]
        if not isinstance(item, dict):
            raise InputError(self.path, f"/{key}/{index}", "expected an object")
        return item

    # -- accessor decoding ----------------------------------------------------------------
    def read_accessor(self, index: int, pointer: str = "") -> np.ndarray:
        """Decode accessor `index` to float64, shape (count, width) (SCALAR: (count, 1)).

        Handles byteOffset, byteStride, sparse substitution and the normalized integer types
        exactly as the glTF spec decodes them (``f = max(c / (2^(b-1) - 1), -1)`` for signed,
        ``c / (2^b - 1)`` for unsigned). Every range is checked before any array is made.
        """
        if index in self._cache:
            return self._cache[index]
        values = self.decode_accessor(index, pointer)
        values.setflags(write=False)
        self._cache[index] = values
        return values

    def owned_accessor(self, index: int, pointer: str = "") -> np.ndarray:
        """`read_accessor`'s values as a writable array of the caller's own.

        A copy of the cached array if there is one, else decoded afresh and not cached.
        """
        if index in self._cache:
            return np.array(self._cache[index])
        return self.decode_accessor(index, pointer)

    def decode_accessor(self, index: int, pointer: str = "") -> np.ndarray:
        """`read_accessor` without the cache: a fresh, writable array the caller owns.

        Same checks and errors, in the same order; for a reader that would copy the cached
        array anyway (track values), this saves the copy and keeps the cache small.
        """
        ptr = f"/accessors/{index}"
        acc = self.get("accessors", index, pointer or ptr)
        ctype = acc.get("componentType")
        if ctype not in COMPONENT_DTYPES:
            raise InputError(self.path, f"{ptr}/componentType", f"unknown component type {ctype!r}")
        dtype = COMPONENT_DTYPES[ctype]
        atype = acc.get("type")
        if atype not in TYPE_WIDTH:
            raise InputError(self.path, f"{ptr}/type", f"unknown accessor type {atype!r}")
        width = TYPE_WIDTH[atype]
        count = acc.get("count")
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise InputError(self.path, f"{ptr}/count", f"expected a count >= 1, got {count!r}")
        normalized = bool(acc.get("normalized", False))
        if "bufferView" in acc:
            raw = self._read_view_elements(
                acc["bufferView"], acc.get("byteOffset", 0), count, width, dtype, ptr
            )
        else:
            raw = self._draco_elements(index, count, width, dtype)
        sparse = acc.get("sparse")
        if sparse is None and dtype.kind == "f" and np.isfinite(raw).all():
            # The common case in one pass over the float32 data: every float32 is exactly a
            # float64, finite stays finite, so the float64 array needs no second check.
            return raw.astype(np.float64)
        values = _decode(raw, dtype, normalized)
        if sparse is not None:
            values = self._apply_sparse(values, sparse, count, width, dtype, normalized, ptr)
        if dtype.kind == "f" and not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(values), axis=1))[0])
            raise InputError(
                self.path,
                ptr,
                f"element {bad} is NaN or infinite; expected finite",
                code="VALUE_NOT_FINITE",
            )
        return values

    def _draco_elements(
        self, index: int, count: int, width: int, dtype: np.dtype[Any]
    ) -> np.ndarray:
        """An accessor without a bufferView: its Draco attribute where a KHR_draco_mesh_
        compression primitive holds it (`quatanim.io.gltf_draco`), else zeros (the spec's
        reading, before any sparse substitution)."""
        from quatanim.io import gltf_draco

        if self._draco_sources is None:
            self._draco_sources = gltf_draco.draco_sources(self.json)
        source = self._draco_sources.get(index)
        if source is None:
            return np.zeros((count, width), dtype=dtype)
        if source.view not in self._draco:
            vptr = f"/bufferViews/{source.view}"
            self.get("bufferViews", source.view, f"{source.extension}/bufferView")
            data = self.buffer_view_bytes(source.view)
            self._draco[source.view] = gltf_draco.decode_draco(bytes(data), self.path, vptr)
        geometry = self._draco[source.view]
        return gltf_draco.draco_elements(geometry, source, count, width, dtype, self.path)

    def _read_view_elements(
        self,
        view_index: Any,
        byte_offset: Any,
        count: int,
        width: int,
        dtype: np.dtype[Any],
        ptr: str,
    ) -> np.ndarray:
        view = self.get("bufferViews", view_index, f"{ptr}/bufferView")
        vptr = f"/bufferViews/{view_index}"
        data = self.buffer_view_bytes(view_index)
        if not isinstance(byte_offset, int) or byte_offset < 0:
            raise InputError(self.path, f"{ptr}/byteOffset", f"invalid byteOffset {byte_offset!r}")
        elem_size = dtype.itemsize * width
        # Matrices of 1- and 2-byte components pad each column to 4 bytes (spec 3.6.2.4);
        # animation data never uses them, so refuse rather than decode wrongly.
        stride = view.get("byteStride", elem_size)
        if not isinstance(stride, int) or isinstance(stride, bool) or stride < elem_size:
            raise InputError(
                self.path,
                f"{vptr}/byteStride",
                f"byteStride {stride!r} is smaller than the element size {elem_size}"
                if isinstance(stride, int) and not isinstance(stride, bool)
                else f"expected an integer byteStride, got {stride!r}",
            )
        needed = byte_offset + stride * (count - 1) + elem_size
        if needed > len(data):
            raise InputError(
                self.path,
                ptr,
                f"{count} elements at byteOffset {byte_offset} need {needed} bytes, "
                f"buffer view {view_index} has {len(data)}",
            )
        if stride == elem_size:
            flat = np.frombuffer(data, dtype=dtype, count=count * width, offset=byte_offset)
            return flat.reshape(count, width)
        rows = np.lib.stride_tricks.as_strided(
            np.frombuffer(data, dtype=np.uint8, count=needed - byte_offset, offset=byte_offset),
            shape=(count, elem_size),
            strides=(stride, 1),
        )
        return np.ascontiguousarray(rows).view(dtype).reshape(count, width)

    def _apply_sparse(
        self,
        values: np.ndarray,
        sparse: Any,
        count: int,
        width: int,
        dtype: np.dtype[Any],
        normalized: bool,
        ptr: str,
    ) -> np.ndarray:
        sptr = f"{ptr}/sparse"
        if not isinstance(sparse, dict):
            raise InputError(self.path, sptr, "expected an object")
        n = sparse.get("count")
        if not isinstance(n, int) or not 1 <= n <= count:
            raise InputError(self.path, f"{sptr}/count", f"expected 1..{count}, got {n!r}")
        idx_def = sparse.get("indices")
        val_def = sparse.get("values")
        for key, part in (("indices", idx_def), ("values", val_def)):
            if not isinstance(part, dict):
                raise InputError(self.path, f"{sptr}/{key}", f"expected an object, got {part!r}")
        assert isinstance(idx_def, dict) and isinstance(val_def, dict)
        ictype = idx_def.get("componentType")
        if ictype not in (5121, 5123, 5125):
            raise InputError(
                self.path,
                f"{sptr}/indices/componentType",
                f"expected 5121, 5123 or 5125, got {ictype!r}",
            )
        indices = self._read_view_elements(
            idx_def.get("bufferView"),
            idx_def.get("byteOffset", 0),
            n,
            1,
            COMPONENT_DTYPES[ictype],
            f"{sptr}/indices",
        )[:, 0].astype(np.int64)
        if np.any(indices >= count) or np.any(np.diff(indices) <= 0):
            raise InputError(
                self.path,
                f"{sptr}/indices",
                f"expected strictly increasing indices below {count}",
            )
        subst = self._read_view_elements(
            val_def.get("bufferView"),
            val_def.get("byteOffset", 0),
            n,
            width,
            dtype,
            f"{sptr}/values",
        )
        out = np.array(values, dtype=np.float64)
        out[indices] = _decode(subst, dtype, normalized)
        return out

    def buffer_view_bytes(self, view_index: int) -> memoryview:
        """The bytes of one buffer view, after checking it lies inside its buffer.

        A compressed view (EXT_/KHR_meshopt_compression) gives its decoded bytes, decoded
        on first use and kept.
        """
        vptr = f"/bufferViews/{view_index}"
        view = self.get("bufferViews", view_index, vptr)
        buf_index = view.get("buffer")
        buf = self.get("buffers", buf_index, f"{vptr}/buffer")  # checks it is a valid index
        data = self.buffers[buf_index]  # type: ignore[index]  # validated just above
        offset = view.get("byteOffset", 0)
        length = view.get("byteLength")
        if not isinstance(offset, int) or offset < 0:
            raise InputError(self.path, f"{vptr}/byteOffset", f"invalid byteOffset {offset!r}")
        if not isinstance(length, int) or length < 1:
            raise InputError(self.path, f"{vptr}/byteLength", f"invalid byteLength {length!r}")
        size = len(data) if data is not None else buf.get("byteLength")
        if not isinstance(size, int) or offset + length > size:
            raise InputError(
                self.path,
                vptr,
                f"bytes {offset}..{offset + length} are outside buffer {buf_index} ({size} bytes)",
            )
        compression = view_compression(self, view_index, view)
        if compression is not None:
            return memoryview(self._decoded_view(view_index, view, *compression))
        if data is None:
            name = fallback_name(self.json, buf_index)  # type: ignore[arg-type]
            raise InputError(
                self.path,
                f"{vptr}/buffer",
                f"buffer {buf_index} has no data: it is a fallback buffer of {name}, for "
                f"compressed views only, and this buffer view has no {name} to decode",
            )
        return memoryview(data)[offset : offset + length]

    def _decoded_view(self, index: int, view: dict[str, Any], ext: str, spec: Any) -> bytes:
        if index not in self._views:
            # Every view decoded so far counts against one budget, so views that share
            # compressed bytes cannot multiply what a small file decodes to.
            total = sum(len(b) for b in self.buffers if b is not None)
            budget = MAX_RATIO * total - sum(len(v) for v in self._views.values())
            self._views[index] = decode_view(self, index, view, ext, spec, budget)
        return self._views[index]

    # -- saving ---------------------------------------------------------------------------
    def to_bytes(self, path: str, *, embed: bool = False) -> list[tuple[str, bytes]]:
        """Encode for `path`: ``.glb`` → one file; ``.gltf`` → JSON + ``.bin`` (or embedded).

        All buffers are merged into one (each starting 16-byte aligned, so every accessor
        keeps its alignment). Images given by relative URI are embedded in the binary chunk
        for ``.glb`` (and with `embed`), and copied next to a ``.gltf`` written elsewhere,
        so the output never points at files that are not there.
        """
        ext = os.path.splitext(path)[1].lower()
        if ext not in (".glb", ".gltf"):
            raise OutputError(
                f"{path}: unknown output type {ext or '(none)'}; expected .glb or .gltf"
            )
        doc = json.loads(json.dumps(self.json))  # deep copy; keeps key order
        buffers_data = list(self.buffers)
        files: list[tuple[str, bytes]] = []
        out_dir = os.path.dirname(os.path.abspath(path))
        images = doc.get("images")
        # Images quatanim cannot follow (not objects; nowhere to put their bytes) keep their
        # JSON as it was.
        embeddable = isinstance(doc.get("buffers", []), list) and isinstance(
            doc.get("bufferViews", []), list
        )
        for i, image in enumerate(images if isinstance(images, list) else []):
            uri = image.get("uri") if isinstance(image, dict) else None
            if not isinstance(uri, str) or uri.startswith("data:"):
                continue
            if (ext == ".glb" or embed) and not embeddable:
                continue
            try:
                data = read_local_file(uri, self.path, self.base_dir, f"/images/{i}/uri")
            except InputError:
                continue  # missing or unsafe in the input already: keep the URI as it was
            if ext == ".glb" or embed:
                mime = image.get("mimeType") or _mime_of(uri)
                buffers_data.append(data)
                doc.setdefault("buffers", []).append({"byteLength": len(data)})
                doc.setdefault("bufferViews", []).append(
                    {"buffer": len(buffers_data) - 1, "byteLength": len(data)}
                )
                del image["uri"]
                image["mimeType"] = mime
                image["bufferView"] = len(doc["bufferViews"]) - 1
            elif os.path.realpath(out_dir) != os.path.realpath(self.base_dir):
                files.append((os.path.join(out_dir, unquote(uri)), data))
        merged = _merge_buffers(doc, buffers_data)
        buffers = doc.get("buffers")
        if ext == ".glb":
            if merged:
                buffers[0] = _without(buffers[0], "uri") | {"byteLength": len(merged)}
            body = _encode_json(doc)
            return [(path, _glb(body, merged))]
        if merged:
            if embed:
                uri = "data:application/octet-stream;base64," + base64.b64encode(merged).decode()
            else:
                bin_path = os.path.splitext(path)[0] + ".bin"
                # A URI: '%', '#', spaces and the like in the file name are escaped.
                uri = quote(os.path.basename(bin_path))
                files.append((bin_path, merged))
            buffers[0] = {"uri": uri, **_without(buffers[0], "uri")} | {"byteLength": len(merged)}
        files.append((path, _encode_json(doc, indent=True)))
        return files

    def local_files(self) -> list[str]:
        """The files this document is made of: its own file and every buffer and image it
        reads from a relative URI (those it can resolve)."""
        out = [self.path] if os.path.exists(self.path) else []
        for key in ("buffers", "images"):
            items = self.json.get(key)
            for i, item in enumerate(items if isinstance(items, list) else []):
                uri = item.get("uri") if isinstance(item, dict) else None
                if isinstance(uri, str) and not uri.startswith("data:"):
                    try:
                        out.append(resolve_local_uri(uri, self.path, self.base_dir, f"/{key}/{i}"))
                    except InputError:
                        continue  # unreadable in the input already: nothing to overwrite
        return out

    def save(self, path: str, *, embed: bool = False, keep: Sequence[str] = ()) -> list[str]:
        """Write atomically; returns the paths written. Nothing is written when one of the
        files would replace one of `keep` (an input's files: its .bin, its images)."""
        files = self.to_bytes(path, embed=embed)
        for written, _ in files:
            for kept in keep:
                if same_file(kept, written):
                    raise OutputError(
                        f"{written}: writing {os.path.basename(path)} would overwrite "
                        f"{kept}, a file an input is made of; refusing (use --in-place to "
                        "allow it, or another output name)"
                    )
        write_files_atomically(files)
        return [p for p, _ in files]


def _decode(raw: np.ndarray, dtype: np.dtype[Any], normalized: bool) -> np.ndarray:
    if dtype.kind == "f":
        with np.errstate(invalid="ignore"):  # signalling NaNs: reported by the caller
            return raw.astype(np.float64)
    if not normalized:
        return raw.astype(np.float64)
    bits = dtype.itemsize * 8
    if dtype.kind == "i":
        return np.maximum(raw.astype(np.float64) / (2 ** (bits - 1) - 1), -1.0)
    return raw.astype(np.float64) / (2**bits - 1)


def _mime_of(uri: str) -> str:
    ext = os.path.splitext(uri)[1].lower()
    return {
        ".png": "image/png",
        ".jpg": "image/jpeg",
        ".jpeg": "image/jpeg",
        ".webp": "image/webp",
        ".ktx2": "image/ktx2",
        ".avif": "image/avif",
    }.get(ext, "application/octet-stream")


def _without(d: dict[str, Any], key: str) -> dict[str, Any]:
    return {k: v for k, v in d.items() if k != key}


def _merge_buffers(doc: dict[str, Any], buffers: list[bytes | None]) -> bytes:
    """Concatenate every buffer with data into buffer 0 and repoint the buffer views (and
    the compressed ranges of EXT_/KHR_meshopt_compression views) at it.

    Fallback buffers without data stay buffers of their own, after buffer 0, with their
    JSON as it was; the views that use them keep their offsets in them.
    """
    if not buffers:
        doc.pop("buffers", None)
        return b""
    starts: dict[int, int] = {}
    parts: list[bytes] = []
    length = 0
    for i, data in enumerate(buffers):
        if data is not None:
            if length % 16:
                parts.append(b"\0" * (-length % 16))
                length += len(parts[-1])
            starts[i] = length
            parts.append(data)
            length += len(data)
    if length % 4:
        parts.append(b"\0" * (-length % 4))
    empty = [i for i, data in enumerate(buffers) if data is None]
    first = 1 if starts else 0
    index = {i: 0 for i in starts} | {b: first + k for k, b in enumerate(empty)}

    def repoint(holder: dict[str, Any], default: int | None) -> None:
        b = holder.get("buffer", default)
        if not isinstance(b, int):
            return
        if b in starts:
            if starts[b]:
                holder["byteOffset"] = holder.get("byteOffset", 0) + starts[b]
            holder["buffer"] = 0
        elif b in index:
            holder["buffer"] = index[b]

    for view in doc.get("bufferViews", []):
        if not isinstance(view, dict):
            continue
        repoint(view, 0)
        exts = view.get("extensions")
        for name in COMPRESSION_EXTENSIONS:
            if isinstance(exts, dict) and isinstance(exts.get(name), dict):
                repoint(exts[name], None)
    old = doc["buffers"]
    merged = [_not_fallback(old[min(starts)])] if starts else []
    doc["buffers"] = merged + [old[b] for b in empty]
    # (one buffer already 4-byte aligned, the usual case, is returned without a copy)
    return parts[0] if len(parts) == 1 else b"".join(parts)


def _not_fallback(buffer: dict[str, Any]) -> dict[str, Any]:
    """A buffer's JSON without compression fallback tags (the merged buffer holds data that
    compressed views read, so it cannot be a fallback)."""
    exts = buffer.get("extensions")
    if not isinstance(exts, dict) or not any(n in exts for n in COMPRESSION_EXTENSIONS):
        return buffer
    rest = {k: v for k, v in exts.items() if k not in COMPRESSION_EXTENSIONS}
    out = _without(buffer, "extensions")
    return out | {"extensions": rest} if rest else out


def _encode_json(doc: dict[str, Any], indent: bool = False) -> bytes:
    if indent:
        return (json.dumps(doc, indent=2, ensure_ascii=False) + "\n").encode("utf-8")
    return json.dumps(doc, separators=(",", ":"), ensure_ascii=False).encode("utf-8")


def _glb(json_bytes: bytes, binary: bytes) -> bytes:
    json_pad = b" " * (-len(json_bytes) % 4)
    json_length = len(json_bytes) + len(json_pad)
    parts = [b"", struct.pack("<II", json_length, CHUNK_JSON), json_bytes, json_pad]
    length = 12 + 8 + json_length
    if binary:
        bin_pad = b"\0" * (-len(binary) % 4)
        bin_length = len(binary) + len(bin_pad)
        parts += [struct.pack("<II", bin_length, CHUNK_BIN), binary, bin_pad]
        length += 8 + bin_length
    parts[0] = struct.pack("<4sII", GLB_MAGIC, 2, length)
    return b"".join(parts)  # (one copy of the binary chunk, which may be large)


# -- loading ------------------------------------------------------------------------------
def load_gltf(path: str | os.PathLike[str]) -> GltfDocument:
    """Load a .glb or .gltf (external buffers next to it, or data: URIs), safely."""
    spath = os.fspath(path)
    try:
        with open(spath, "rb") as f:
            chunks = _read_glb_chunks(f)
            if chunks is None:
                f.seek(0)
                data = f.read()
    except OSError as exc:
        raise InputError(spath, None, f"cannot read file: {exc.strerror}") from exc
    if chunks is None:
        return parse_gltf(data, spath)
    base = os.path.dirname(os.path.abspath(spath))
    return _document(_parse_json(chunks[0], spath), chunks[1], spath, base, is_glb=True)


def _read_glb_chunks(f: Any) -> tuple[bytes, bytes | None] | None:
    """(JSON chunk, BIN chunk) of a well-formed GLB file, each read straight from the file.

    This spares a large file's binary chunk the copy that slicing it out of the whole file
    would cost. Anything unusual (not a regular file, not a GLB, any fault `_parse_glb`
    would report, a short read) gives None, after which the caller reads and parses the
    whole file as usual, so every message stays that of `parse_gltf`. Leaves the file
    position anywhere.
    """
    st = os.fstat(f.fileno())
    if not stat.S_ISREG(st.st_mode) or st.st_size < 20:
        return None
    head = f.read(20)
    if len(head) != 20 or head[:4] != GLB_MAGIC:
        return None
    _, version, length, json_len, json_type = struct.unpack("<4sIIII", head)
    if version != 2 or length != st.st_size or json_type != CHUNK_JSON or json_len > length - 20:
        return None
    json_chunk = f.read(json_len)
    if len(json_chunk) != json_len:
        return None
    bin_chunk: bytes | None = None
    end = 20 + json_len
    offset = end + (-json_len % 4 if end < length else 0)
    while offset < length:  # the same walk as _parse_glb's
        if offset + 8 > length:
            return None
        f.seek(offset)
        header = f.read(8)
        if len(header) != 8:
            return None
        chunk_len, chunk_type = struct.unpack("<II", header)
        start = offset + 8
        if chunk_len > length - start:
            return None
        if chunk_type == CHUNK_BIN:
            if bin_chunk is not None:
                return None
            bin_chunk = f.read(chunk_len)
            if len(bin_chunk) != chunk_len:
                return None
        offset = start + chunk_len + (-chunk_len % 4 if start + chunk_len < length else 0)
    return json_chunk, bin_chunk


def parse_gltf(data: bytes, path: str, base_dir: str | None = None) -> GltfDocument:
    """Parse glTF bytes; `path` names the file in messages, `base_dir` resolves URIs."""
    base = base_dir if base_dir is not None else os.path.dirname(os.path.abspath(path))
    if data[:4] == GLB_MAGIC:
        doc_json, bin_chunk = _parse_glb(data, path)
        is_glb = True
    else:
        if path.lower().endswith(".glb"):
            raise InputError(path, "byte 0", f"wrong magic {data[:4]!r}; expected b'glTF' (GLB)")
        doc_json = _parse_json(data, path)
        bin_chunk = None
        is_glb = False
    return _document(doc_json, bin_chunk, path, base, is_glb=is_glb)


def _document(
    doc_json: Any, bin_chunk: bytes | None, path: str, base: str, *, is_glb: bool
) -> GltfDocument:
    if not isinstance(doc_json, dict):
        raise InputError(path, "/", "expected a JSON object at the top level")
    asset = doc_json.get("asset")
    if not isinstance(asset, dict) or not str(asset.get("version", "")).startswith("2."):
        raise InputError(path, "/asset/version", "expected a glTF 2.x asset")
    buffers = _load_buffers(doc_json, bin_chunk, path, base)
    return GltfDocument(doc_json, buffers, path=path, base_dir=base, is_glb=is_glb)


def _parse_json(data: bytes, path: str) -> Any:
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path, f"byte {exc.start}", "JSON is not valid UTF-8") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(
            path, f"line {exc.lineno} column {exc.colno}", f"invalid JSON: {exc.msg}"
        ) from None
    except RecursionError:
        raise InputError(path, "/", "invalid JSON: nested too deeply") from None


def _parse_glb(data: bytes, path: str) -> tuple[Any, bytes | None]:
    if len(data) < 12:
        raise InputError(path, "byte 0", f"truncated GLB: {len(data)} bytes, header needs 12")
    _, version, length = struct.unpack_from("<4sII", data, 0)
    if version != 2:
        raise InputError(path, "byte 4", f"GLB version {version}; expected 2")
    if length != len(data):
        raise InputError(path, "byte 8", f"GLB header says {length} bytes, file has {len(data)}")
    offset = 12
    json_chunk: bytes | None = None
    bin_chunk: bytes | None = None
    while offset < length:
        if offset + 8 > length:
            raise InputError(path, f"byte {offset}", "truncated chunk header")
        chunk_len, chunk_type = struct.unpack_from("<II", data, offset)
        start = offset + 8
        if chunk_len > length - start:
            raise InputError(
                path,
                f"byte {offset}",
                f"chunk length {chunk_len} runs past the end of the file ({length - start} left)",
            )
        chunk = data[start : start + chunk_len]
        if offset == 12:
            if chunk_type != CHUNK_JSON:
                raise InputError(path, f"byte {offset + 4}", "first chunk is not JSON")
            json_chunk = chunk
        elif chunk_type == CHUNK_BIN:
            if bin_chunk is not None:
                raise InputError(path, f"byte {offset + 4}", "more than one BIN chunk")
            bin_chunk = chunk
        offset = start + chunk_len + (-chunk_len % 4 if start + chunk_len < length else 0)
    if json_chunk is None:
        raise InputError(path, "byte 12", "GLB has no JSON chunk")
    return _parse_json(json_chunk, path), bin_chunk


def _load_buffers(
    doc: dict[str, Any], bin_chunk: bytes | None, path: str, base: str
) -> list[bytes | None]:
    raw_buffers = doc.get("buffers", [])
    if not isinstance(raw_buffers, list):
        raise InputError(path, "/buffers", "expected an array")
    out: list[bytes | None] = []
    fallbacks: set[int] | None = None
    for i, buf in enumerate(raw_buffers):
        ptr = f"/buffers/{i}"
        if not isinstance(buf, dict):
            raise InputError(path, ptr, "expected an object")
        length = buf.get("byteLength")
        if not isinstance(length, int) or isinstance(length, bool) or length < 1:
            raise InputError(path, f"{ptr}/byteLength", f"expected a length >= 1, got {length!r}")
        uri = buf.get("uri")
        if uri is None:
            if i == 0 and bin_chunk is not None:
                data = bin_chunk
            else:
                if fallbacks is None:
                    fallbacks = fallback_buffers(doc)
                if i in fallbacks:
                    out.append(None)  # a compression fallback: no data, none needed
                    continue
                raise InputError(path, ptr, _no_uri_message(i, bin_chunk is not None))
        else:
            data = _read_uri(uri, path, base, f"{ptr}/uri")
        if len(data) < length:
            raise InputError(
                path,
                f"{ptr}/byteLength",
                f"byteLength {length} but the data has only {len(data)} bytes",
            )
        out.append(bytes(data[:length]))
    return out


def _no_uri_message(index: int, glb_bin: bool) -> str:
    if index == 0 and not glb_bin:
        what, want = "there is no GLB BIN chunk", "a uri (file or data:) or a GLB BIN chunk"
    else:
        what, want = "only buffer 0 can be a GLB's BIN chunk", "a uri (file or data:)"
    return (
        f"buffer has no uri and {what}; expected {want} (a buffer without data is allowed "
        "only as the fallback of EXT_meshopt_compression or KHR_meshopt_compression views)"
    )


def _read_uri(uri: Any, path: str, base: str, ptr: str) -> bytes:
    if not isinstance(uri, str):
        raise InputError(path, ptr, f"expected a string, got {uri!r}")
    if uri.startswith("data:"):
        header, sep, payload = uri.partition(",")
        if not sep or not header.endswith(";base64"):
            raise InputError(path, ptr, "data URI is not base64; expected data:...;base64,...")
        try:
            return base64.b64decode(payload, validate=True)
        except (binascii.Error, ValueError):
            raise InputError(path, ptr, "data URI holds invalid base64") from None
    return read_local_file(uri, path, base, ptr)


def resolve_local_uri(uri: str, path: str, base: str, ptr: str) -> str:
    """The file a relative URI names, refusing anything outside the asset's own folder.

    Absolute paths, ``..`` escapes, symlinks leading out, and any scheme (http:, file:, ...)
    are refused: a glTF is untrusted input, and nothing is ever fetched from a network.
    """
    if ":" in uri.split("/")[0] or uri.startswith(("/", "\\")) or "\\" in uri:
        raise InputError(
            path,
            ptr,
            f"URI {uri!r} is not a relative path inside the asset's folder; "
            "quatanim reads no URLs and no absolute paths",
        )
    rel = unquote(uri)
    root = os.path.realpath(base)
    target = os.path.realpath(os.path.join(root, rel))
    if os.path.commonpath([root, target]) != root:
        raise InputError(path, ptr, f"URI {uri!r} points outside the asset's folder; refused")
    return target


def read_local_file(uri: str, path: str, base: str, ptr: str) -> bytes:
    target = resolve_local_uri(uri, path, base, ptr)
    try:
        with open(target, "rb") as f:
            return f.read()
    except OSError as exc:
        raise InputError(path, ptr, f"cannot read {uri!r}: {exc.strerror}") from None
