"""Buffer views compressed with EXT_meshopt_compression or KHR_meshopt_compression.

A compressed view names, in its extension object, a byte range of another buffer holding
meshoptimizer's bitstream, plus ``count``, ``byteStride``, ``mode`` and ``filter``; decoded,
it is the ``count x byteStride`` bytes the view stands for, which accessors then read as
through any view. The view's own ``buffer`` is then often a *fallback buffer* with no data.

The bitstream is decoded by meshoptimizer's own codec (the `meshopt` package), imported
here only, and only when a document actually has such a view. Every property is checked
against the spec before the decoder runs, and so is the size: a stream cannot be shorter
than the smallest one that holds ``count`` elements of ``byteStride`` bytes
(`min_stream_size`), so a view never decodes to more than `MAX_RATIO` times the compressed
bytes it really has (1024 for attribute data in version 1, 64 in version 0, 12 for
triangles, 4 for indices), and the decoded views of one document never add up to more than
`MAX_RATIO` times the bytes of its buffers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from quatanim.errors import InputError, UnsupportedError

if TYPE_CHECKING:
    from quatanim.io.gltf_doc import GltfDocument

EXT = "EXT_meshopt_compression"
KHR = "KHR_meshopt_compression"
#: Extensions that compress buffer views, in the order a view is checked for them.
COMPRESSION_EXTENSIONS = (EXT, KHR)

MODES = ("ATTRIBUTES", "TRIANGLES", "INDICES")
FILTERS = {
    EXT: ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"),
    KHR: ("NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL", "COLOR"),
}
#: The largest decoded size per compressed byte the format allows (attributes, version 1).
MAX_RATIO = 1024

# meshoptimizer's attribute codec: elements go in blocks of up to 256, in groups of 16.
_BLOCK_BYTES = 8192
_BLOCK_MAX = 256
_GROUP = 16
_TAIL_MIN = {0: 32, 1: 24}

_DECODER_STATUS = {
    "-1": "the header or version is not one the decoder knows",
    "-2": "the data ends before all elements are decoded (truncated, or count too large)",
    "-3": "the data does not end where the elements do (wrong count or byteStride, or "
    "bytes left over)",
}


def view_compression(doc: GltfDocument, index: int, view: dict[str, Any]) -> tuple[str, Any] | None:
    """(extension name, extension object) when buffer view `index` is compressed, else None."""
    exts = view.get("extensions")
    if not isinstance(exts, dict):
        return None
    found = [name for name in COMPRESSION_EXTENSIONS if name in exts]
    if not found:
        return None
    if len(found) > 1:
        raise InputError(
            doc.path,
            f"/bufferViews/{index}/extensions",
            f"buffer view uses both {EXT} and {KHR}; expected one of them",
        )
    return found[0], exts[found[0]]


def fallback_buffers(doc_json: dict[str, Any]) -> set[int]:
    """Buffers that are compression fallbacks: tagged ``fallback: true``, or referenced only
    as the ``buffer`` of compressed views (never by a view without the extension, never as
    the source of compressed data). Such a buffer may have no data at all."""
    buffers = doc_json.get("buffers")
    views = doc_json.get("bufferViews")
    out: set[int] = set()
    if isinstance(buffers, list):
        for i, buf in enumerate(buffers):
            exts = buf.get("extensions") if isinstance(buf, dict) else None
            if isinstance(exts, dict) and any(
                isinstance(exts.get(name), dict) and exts[name].get("fallback") is True
                for name in COMPRESSION_EXTENSIONS
            ):
                out.add(i)
    if not isinstance(views, list):
        return out
    as_fallback: set[Any] = set()
    as_other: set[Any] = set()
    for view in views:
        if not isinstance(view, dict):
            continue
        exts = view.get("extensions")
        specs = [
            exts[name]
            for name in COMPRESSION_EXTENSIONS
            if isinstance(exts, dict) and isinstance(exts.get(name), dict)
        ]
        buf = view.get("buffer")
        (as_fallback if specs else as_other).add(buf if isinstance(buf, int) else None)
        as_other.update(s.get("buffer") for s in specs if isinstance(s.get("buffer"), int))
    return out | {b for b in as_fallback - as_other if isinstance(b, int)}


def fallback_name(doc_json: dict[str, Any], buffer_index: int) -> str:
    """The compression extension buffer `buffer_index` is a fallback of (for messages)."""
    buffers = doc_json.get("buffers") or []
    buf = buffers[buffer_index] if 0 <= buffer_index < len(buffers) else {}
    exts = buf.get("extensions") if isinstance(buf, dict) else None
    for name in COMPRESSION_EXTENSIONS:
        if isinstance(exts, dict) and name in exts:
            return name
    for view in doc_json.get("bufferViews") or []:
        vexts = view.get("extensions") if isinstance(view, dict) else None
        if isinstance(view, dict) and view.get("buffer") == buffer_index:
            for name in COMPRESSION_EXTENSIONS:
                if isinstance(vexts, dict) and name in vexts:
                    return name
    return EXT


def min_stream_size(mode: str, version: int, count: int, stride: int) -> int:
    """The fewest bytes a valid stream of `count` elements of `stride` bytes can have.

    As meshoptimizer's decoders require (they refuse anything shorter): ATTRIBUTES is a
    header byte, per block of elements either 2 header bits per 16 elements for each byte
    of an element (version 0) or a control byte per 4 bytes of an element (version 1),
    and a tail of at least 32 (version 0) or 24 bytes (version 1); TRIANGLES is a header
    byte, a code byte per triangle and a 16-byte table; INDICES a header byte, a byte per
    index and a 4-byte tail.
    """
    if mode == "TRIANGLES":
        return 1 + count // 3 + 16
    if mode == "INDICES":
        return 1 + count + 4
    block = min((_BLOCK_BYTES // stride) & ~(_GROUP - 1), _BLOCK_MAX)
    full, rest = divmod(count, block)
    if version == 0:

        def header(n: int) -> int:
            return ((n + _GROUP - 1) // _GROUP + 3) // 4

        body = stride * (full * header(block) + (header(rest) if rest else 0))
        tail = stride
    else:
        body = (stride // 4) * (full + (1 if rest else 0))
        tail = stride + stride // 4
    return 1 + body + max(tail, _TAIL_MIN[version])


def decode_view(
    doc: GltfDocument,
    index: int,
    view: dict[str, Any],
    ext: str,
    spec: Any,
    budget: int,
    *,
    apply_filter: bool = True,
) -> bytes:
    """The bytes compressed view `index` stands for (``count x byteStride``), after checking
    the extension object and the stream against the spec; at most `budget` bytes. Without
    `apply_filter`, the filter's input (as the encoder stored it) instead of its output.

    Raises InputError (pointer ``/bufferViews/N/extensions/<ext>``) for anything wrong.
    """
    path = doc.path
    eptr = f"/bufferViews/{index}/extensions/{ext}"
    if not isinstance(spec, dict):
        raise InputError(path, eptr, "expected an object")
    buf_index: Any = spec.get("buffer")
    doc.get("buffers", buf_index, f"{eptr}/buffer")  # a valid index
    data = doc.buffers[buf_index]
    if data is None:
        raise InputError(
            path,
            f"{eptr}/buffer",
            f"buffer {buf_index} is a fallback buffer with no data; expected the buffer "
            "that holds the compressed bytes",
        )
    offset: Any = spec.get("byteOffset", 0)
    length: Any = spec.get("byteLength")
    if not _is_int(offset) or offset < 0:
        raise InputError(path, f"{eptr}/byteOffset", f"invalid byteOffset {offset!r}")
    if not _is_int(length) or length < 1:
        raise InputError(path, f"{eptr}/byteLength", f"invalid byteLength {length!r}")
    if offset + length > len(data):
        raise InputError(
            path,
            eptr,
            f"compressed bytes {offset}..{offset + length} are outside buffer {buf_index} "
            f"({len(data)} bytes)",
        )
    mode = spec.get("mode")
    if mode not in MODES:
        raise InputError(
            path,
            f"{eptr}/mode",
            f"unknown mode {mode!r}; expected ATTRIBUTES, TRIANGLES or INDICES",
        )
    filt = spec.get("filter", "NONE")
    if filt not in FILTERS[ext]:
        names = FILTERS[ext]
        known = ", ".join(names[:-1]) + " or " + names[-1]
        also = " (COLOR is KHR_meshopt_compression's)" if filt == "COLOR" else ""
        raise InputError(
            path, f"{eptr}/filter", f"unknown filter {filt!r} for {ext}{also}; expected {known}"
        )
    if mode != "ATTRIBUTES" and filt != "NONE":
        raise InputError(path, f"{eptr}/filter", f"mode {mode} takes no filter, got {filt!r}")
    count: Any = spec.get("count")
    if not _is_int(count) or count < 1:
        raise InputError(path, f"{eptr}/count", f"expected a count >= 1, got {count!r}")
    if mode == "TRIANGLES" and count % 3:
        raise InputError(
            path, f"{eptr}/count", f"TRIANGLES needs a count divisible by 3, got {count}"
        )
    stride: Any = spec.get("byteStride")
    _check_stride(path, f"{eptr}/byteStride", stride, mode, filt)
    parent_stride = view.get("byteStride")
    if ext == EXT and parent_stride is not None and parent_stride != stride:
        raise InputError(
            path,
            f"{eptr}/byteStride",
            f"byteStride {stride} differs from the buffer view's byteStride {parent_stride!r}",
        )
    view_length = view.get("byteLength")
    if view_length != count * stride:
        raise InputError(
            path,
            eptr,
            f"count {count} x byteStride {stride} = {count * stride} bytes, but the buffer "
            f"view's byteLength is {view_length!r}",
        )
    source = memoryview(data)[offset : offset + length]
    version = _check_header(path, eptr, source[0], mode, ext)
    need = min_stream_size(mode, version, count, stride)
    if length < need:
        raise InputError(
            path,
            eptr,
            f"byteLength {length} is too short for {count} elements of {stride} bytes "
            f"({mode} needs at least {need}); the compressed data is truncated",
        )
    if count * stride > budget:
        raise InputError(
            path,
            eptr,
            f"{count * stride} decoded bytes would take this file's decoded views past "
            f"{MAX_RATIO} times the size of its buffers; refused",
        )
    try:
        import meshopt
    except ImportError:
        raise UnsupportedError(
            path,
            eptr,
            f"reading {ext} needs the Python package meshopt (Python 3.11 or newer); "
            "install it with: pip install meshopt",
        ) from None
    try:
        decoded = meshopt.decode_gltf_buffer(
            source, count, stride, mode, None if filt == "NONE" or not apply_filter else filt
        )
    except ValueError as exc:
        status = str(exc).rsplit(":", 1)[-1].strip()
        why = _DECODER_STATUS.get(status, str(exc))
        raise InputError(path, eptr, f"cannot decode the compressed data: {why}") from None
    if decoded.dtype.byteorder == ">":  # index modes give native integers; glTF is little-endian
        decoded = decoded.byteswap()
    return decoded.tobytes()


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _check_stride(path: str, ptr: str, stride: Any, mode: str, filt: str) -> None:
    if mode == "ATTRIBUTES":
        ok = _is_int(stride) and 4 <= stride <= 256 and stride % 4 == 0
        want = "a multiple of 4 from 4 to 256"
    else:
        ok = _is_int(stride) and stride in (2, 4)
        want = "2 or 4"
    if not ok:
        raise InputError(path, ptr, f"byteStride {stride!r} for {mode}; expected {want}")
    if filt == "QUATERNION" and stride != 8:
        raise InputError(path, ptr, f"byteStride {stride} for the QUATERNION filter; expected 8")
    if filt in ("OCTAHEDRAL", "COLOR") and stride not in (4, 8):
        raise InputError(path, ptr, f"byteStride {stride} for the {filt} filter; expected 4 or 8")


def _check_header(path: str, ptr: str, header: int, mode: str, ext: str) -> int:
    """The stream's format version, after checking its header byte against the mode."""
    if mode == "ATTRIBUTES":
        allowed = {0xA0: 0, 0xA1: 1} if ext == KHR else {0xA0: 0}
    else:
        allowed = {0xE1: 1} if mode == "TRIANGLES" else {0xD1: 1}
    if header in allowed:
        return allowed[header]
    expected = " or ".join(f"0x{h:02x}" for h in allowed)
    note = ""
    if ext == EXT and mode == "ATTRIBUTES" and header == 0xA1:
        note = f" (version 1 of the attribute codec is only allowed with {KHR})"
    raise InputError(
        path, ptr, f"bad header byte 0x{header:02x} for {mode}{note}; expected {expected}"
    )
