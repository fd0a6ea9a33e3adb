"""Writing compressed animation data (`quatanim.compress`'s encoded tracks) into a document.

`EncodingWriter` is a `BinaryWriter` that stores the tracks it was given as their encoding
says; every other accessor goes through it as always (float32, one plain view each).

- quantize: each accessor in a plain buffer view of its own, as stored (normalized shorts or
  bytes for rotations and weights, float32 elsewhere); identical key times share one
  accessor.
- meshopt: one compressed buffer view per stream (key times, QUATERNION-filtered rotations,
  EXPONENTIAL-filtered translation and scale, normalized-integer weights, float32 values)
  for the whole document, each with the extension object (mode ATTRIBUTES, the filter, the
  element size as byteStride, the codec version of the extension: EXT 0, KHR 1); the views'
  own bytes live in a fallback buffer without data (tagged ``fallback: true``, after the
  buffer holding the compressed bytes, as gltfpack writes), so the extension is both used
  and required.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quatanim.compress import (
    FLOAT,
    EncodedTrack,
    decoded_stream,
    encode_stream,
    stored_array,
    stream_layout,
)
from quatanim.io.gltf_doc import GltfDocument
from quatanim.io.gltf_write import BinaryWriter, _json_number
from quatanim.model import Track

_TYPE_OF_WIDTH = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}
#: Stream order in the document (and the meshopt filter each stream's view carries).
STREAM_FILTERS = {
    "time": None,
    "quaternion": "QUATERNION",
    "exponential": "EXPONENTIAL",
    "float": None,
    "integer": None,
}


class EncodingWriter(BinaryWriter):
    """Writes `encoded` tracks (by track identity) as `quatanim.compress` encoded them;
    `extension` is None for quantized data (plain views), else the meshopt extension name
    (`version`: its attribute codec version)."""

    def __init__(
        self,
        doc: GltfDocument,
        encoded: list[EncodedTrack],
        extension: str | None,
        version: int = 0,
    ) -> None:
        super().__init__(doc)
        self.encoded = {id(e.track): e for e in encoded}
        self.extension = extension
        self.version = version
        self._streams: dict[str, list[np.ndarray]] = {}
        self._accessors: dict[str, list[dict[str, Any]]] = {}
        self._times: dict[bytes, int] = {}
        #: After `finish`: the streams written compressed (the others, tiny ones, are plain
        #: views of their decoded data).
        self.compressed: set[str] = set()

    def sampler_for(self, track: Track) -> dict[str, Any] | None:
        """The sampler (input, interpolation, output) of an encoded track; None for others."""
        enc = self.encoded.get(id(track))
        if enc is None:
            return None
        return {
            "input": self._time_accessor(enc.times),
            "interpolation": track.interpolation,
            "output": self._value_accessor(enc, track),
        }

    def _time_accessor(self, times: np.ndarray) -> int:
        data = np.asarray(times, dtype=np.float32)
        key = data.tobytes()
        if key in self._times:
            return self._times[key]
        if self.extension is None:
            index = self.add_accessor(data, "SCALAR", with_bounds=True)
        else:
            index = self._stream_accessor("time", data.reshape(-1, 1), FLOAT, False, "SCALAR")
            acc = self.doc.json["accessors"][index]
            acc["min"] = [_json_number(data.min())]
            acc["max"] = [_json_number(data.max())]
        self._times[key] = index
        return index

    def _value_accessor(self, enc: EncodedTrack, track: Track) -> int:
        encoding = enc.encoding
        array = stored_array(encoding, enc.codes)
        width = array.shape[1]
        if track.path == "weights":
            array = array.reshape(-1, 1)
            width = 1
        accessor_type = _TYPE_OF_WIDTH[width]
        if self.extension is None:
            index = self.add_accessor(array, accessor_type, component_type=encoding.component)
            if encoding.normalized:
                self.doc.json["accessors"][index]["normalized"] = True
            return index
        return self._stream_accessor(
            encoding.stream, array, encoding.component, encoding.normalized, accessor_type
        )

    def _stream_accessor(
        self, stream: str, array: np.ndarray, component: int, normalized: bool, kind: str
    ) -> int:
        """An accessor into stream `stream`'s view (its index and byteOffset are set when
        the streams are written, in `finish`)."""
        accessor: dict[str, Any] = {"bufferView": -1, "componentType": component}
        if normalized:
            accessor["normalized"] = True
        accessor["count"] = int(array.shape[0])
        accessor["type"] = kind
        self._streams.setdefault(stream, []).append(np.ascontiguousarray(array))
        self._accessors.setdefault(stream, []).append(accessor)
        accessors = self.doc.json.setdefault("accessors", [])
        accessors.append(accessor)
        return len(accessors) - 1

    def finish(self) -> None:
        """Compress the streams into views, then register the buffers: the new data, and
        (meshopt) the fallback buffer the views stand in."""
        if self.extension is None or not self._streams:
            super().finish()
            return
        views = self.doc.json.setdefault("bufferViews", [])
        fallback_length = 0
        written = []
        for stream in STREAM_FILTERS:
            arrays = self._streams.get(stream)
            if not arrays:
                continue
            data, stride, offsets = stream_layout(stream, arrays)
            packed = encode_stream(stream, arrays, self.version)
            plain, _, plain_offsets = stream_layout(stream, decoded_stream(stream, arrays))
            if len(plain) <= len(packed):
                # Smaller as it decodes (a tiny stream): a plain view of the decoded data.
                view_index = self.add_view(plain)
                for accessor, offset in zip(self._accessors[stream], plain_offsets, strict=True):
                    accessor["bufferView"] = view_index
                    if offset:
                        accessor["byteOffset"] = offset
                continue
            self.compressed.add(stream)
            self.data.extend(b"\0" * (-len(self.data) % 4))
            spec: dict[str, Any] = {
                "buffer": self.buffer_index,
                "byteOffset": len(self.data),
                "byteLength": len(packed),
                "byteStride": stride,
                "mode": "ATTRIBUTES",
            }
            filt = STREAM_FILTERS[stream]
            if filt is not None:
                spec["filter"] = filt
            spec["count"] = len(data) // stride
            self.data.extend(packed)
            fallback_length += -fallback_length % 16
            view = {
                "buffer": -1,
                "byteOffset": fallback_length,
                "byteLength": len(data),
                "extensions": {self.extension: spec},
            }
            fallback_length += len(data)
            views.append(view)
            written.append(view)
            for accessor, offset in zip(self._accessors[stream], offsets, strict=True):
                accessor["bufferView"] = len(views) - 1
                if offset:
                    accessor["byteOffset"] = offset
        super().finish()
        if not written:
            return
        fallback = len(self.doc.json["buffers"])
        self.doc.json["buffers"].append(
            {"byteLength": fallback_length, "extensions": {self.extension: {"fallback": True}}}
        )
        self.doc.buffers.append(None)
        for view in written:
            view["buffer"] = fallback
        for key in ("extensionsUsed", "extensionsRequired"):
            listed = self.doc.json.setdefault(key, [])
            if self.extension not in listed:
                listed.append(self.extension)
