"""Clips → glTF animation JSON and binary data.

`encode_clips` appends animations to a `GltfDocument`: key times and values as float32
accessors (inputs with float32-exact ``min``/``max``), LINEAR/STEP/CUBICSPLINE samplers, one
channel per track. Identical time arrays share one input accessor. New binary data goes into
one new buffer, which `GltfDocument.to_bytes` merges with the others on save.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from quatanim import checks, quat
from quatanim.errors import QuatanimError
from quatanim.io.gltf_doc import FLOAT, GltfDocument
from quatanim.model import Clip, Track

_TYPE_OF_WIDTH = {1: "SCALAR", 3: "VEC3", 4: "VEC4"}


class BinaryWriter:
    """Accumulates new accessors in one new buffer of a document (one buffer view each)."""

    def __init__(self, doc: GltfDocument) -> None:
        self.doc = doc
        self.buffer_index = len(doc.items("buffers"))
        self.data = bytearray()
        self._views: list[dict[str, Any]] = []
        self._dedup: dict[tuple[bytes, str, bool], int] = {}

    def add_view(self, payload: bytes, *, target: int | None = None) -> int:
        """Append bytes as a new buffer view (4-byte aligned); returns its index."""
        self.data.extend(b"\0" * (-len(self.data) % 4))
        view: dict[str, Any] = {
            "buffer": self.buffer_index,
            "byteOffset": len(self.data),
            "byteLength": len(payload),
        }
        if target is not None:
            view["target"] = target
        self.data.extend(payload)
        views = self.doc.json.setdefault("bufferViews", [])
        views.append(view)
        self._views.append(view)
        return len(views) - 1

    def add_accessor(
        self,
        array: np.ndarray,
        accessor_type: str,
        *,
        component_type: int = FLOAT,
        with_bounds: bool = False,
        target: int | None = None,
        dedup: bool = False,
    ) -> int:
        """Store `array` (already in its final dtype, C order) as an accessor; returns its index.

        ``with_bounds`` writes ``min``/``max`` computed on the stored values (float32-exact,
        as the spec requires for animation inputs). ``dedup`` reuses an identical earlier
        accessor from this writer (shared key times).
        """
        payload = np.ascontiguousarray(array).tobytes()
        key = (payload, accessor_type, with_bounds)  # (a tuple: no copy of the payload)
        if dedup and key in self._dedup:
            return self._dedup[key]
        width = 1 if array.ndim == 1 else int(array.shape[-1])
        count = int(array.shape[0])
        accessor: dict[str, Any] = {
            "bufferView": self.add_view(payload, target=target),
            "componentType": component_type,
            "count": count,
            "type": accessor_type,
        }
        if with_bounds:
            flat = array.reshape(count, width)
            accessor["min"] = [_json_number(v) for v in flat.min(axis=0)]
            accessor["max"] = [_json_number(v) for v in flat.max(axis=0)]
        accessors = self.doc.json.setdefault("accessors", [])
        accessors.append(accessor)
        index = len(accessors) - 1
        if dedup:
            self._dedup[key] = index
        return index

    def finish(self) -> None:
        """Register the new buffer with the document (if anything was written)."""
        if not self.data:
            return
        self.data.extend(b"\0" * (-len(self.data) % 4))
        self.doc.json.setdefault("buffers", []).append({"byteLength": len(self.data)})
        self.doc.buffers.append(bytes(self.data))


def _json_number(v: Any) -> float | int:
    """A float32 value as the shortest JSON number that reads back to the same float32."""
    f = float(np.float32(v))
    if f.is_integer() and abs(f) < 2**53:
        return int(f)
    # str() of a numpy float32 is the shortest decimal that reads back to the same float32.
    return float(str(np.float32(v)))


def float32_times(track: Track, where: str) -> np.ndarray:
    """Key times as float32, checked by `checks.time_problems` (within float32's range, >= 0,
    strictly increasing once rounded to float32; readers and retime check that first,
    naming the place)."""
    problem = checks.first_error(checks.time_problems(track.times))
    if problem is not None:
        k = problem.key if problem.key is not None else 0
        if problem.code == "VALUE_NOT_FINITE":
            message = (
                f"key time {float(track.times[k])!r} s is outside the times glTF can "
                f"store (up to {checks.FLOAT32_MAX:.8g} s, float32)"
            )
        elif problem.code == "TIME_NEGATIVE":
            message = f"first key time {float(track.times[0])!r} s is negative"
        elif problem.code == "TIME_DUPLICATE_FLOAT32":
            message = (
                f"key times {float(track.times[k - 1])!r} s and {float(track.times[k])!r} s "
                "are equal once rounded to float32 as glTF stores them; expected keys "
                "further apart"
            )
        else:
            message = problem.message
        raise QuatanimError(f"{where}: {message}")
    return track.times.astype(np.float32)


def track_output_array(track: Track) -> tuple[np.ndarray, str]:
    """The sampler output data for `track` as float32 and its accessor type."""
    values = np.asarray(track.values, dtype=np.float64)
    if track.path == "rotation":
        # Store unit quaternions: normalize in float64, then round (error ~6e-8 in norm);
        # CUBICSPLINE: the values only (tangents are derivatives, zero ones included).
        if track.interpolation == "CUBICSPLINE":
            values = values.copy()
            values[:, 1, :] /= quat.norm(values[:, 1, :])[:, None]
        else:
            values = values / quat.norm(values)[..., None]
    if track.path == "weights":
        return values.astype(np.float32).reshape(-1), "SCALAR"
    width = values.shape[-1]
    return values.astype(np.float32).reshape(-1, width), _TYPE_OF_WIDTH[width]


def encode_sampler(
    writer: BinaryWriter,
    track: Track,
    where: str,
    *,
    input_accessor: int | None = None,
    output_accessor: int | None = None,
) -> dict[str, Any]:
    """The sampler for `track`, its data written through `writer`. `input_accessor` and
    `output_accessor` reuse existing accessors for the key times and values (the caller
    checked they hold exactly them). A writer with its own encoding of the track
    (`quatanim.io.gltf_compress.EncodingWriter`) writes it as encoded."""
    sampler_for = getattr(writer, "sampler_for", None)
    if sampler_for is not None:
        encoded = sampler_for(track)
        if encoded is not None:
            return encoded
    if input_accessor is None:
        times = float32_times(track, where)
        input_accessor = writer.add_accessor(times, "SCALAR", with_bounds=True, dedup=True)
    if output_accessor is None:
        # (identical values share one accessor, as identical times do: two samplers of one
        # output stay one)
        output, out_type = track_output_array(track)
        output_accessor = writer.add_accessor(output, out_type, dedup=True)
    return {
        "input": input_accessor,
        "interpolation": track.interpolation,
        "output": output_accessor,
    }


def encode_clips(
    doc: GltfDocument,
    clips: Sequence[Clip],
    node_of_target: dict[str, int],
    writer: BinaryWriter | None = None,
) -> list[dict[str, Any]]:
    """Encode `clips` as glTF animation objects, writing their data through `writer`.

    `node_of_target` maps each track's target name to a node index (tracks whose `node` is
    set use that index). Returns the animation objects; the caller places them in the
    document (appending, or replacing the ones they came from).
    """
    own_writer = writer is None
    writer = writer or BinaryWriter(doc)
    animations = []
    for clip in clips:
        samplers: list[dict[str, Any]] = []
        channels: list[dict[str, Any]] = []
        for track in clip.tracks:
            where = f"animation {clip.label!r}: {track.target} {track.path}"
            node = track.node if track.node is not None else node_of_target[track.target]
            samplers.append(encode_sampler(writer, track, where))
            channels.append(
                {"sampler": len(samplers) - 1, "target": {"node": node, "path": track.path}}
            )
        animation: dict[str, Any] = {}
        if clip.name and not clip.name.startswith("#"):
            animation["name"] = clip.name
        animation["channels"] = channels
        animation["samplers"] = samplers
        animations.append(animation)
    if own_writer:
        writer.finish()
    return animations
