"""KHR_animation_pointer channels, for the operations that change every channel's timing.

quatanim models node channels (`quatanim.model.Track` with a node and a TRS/weights path);
a channel that animates another property through KHR_animation_pointer (a material's
color, a light's intensity, a camera's field of view) is kept byte for byte by every
command that leaves time alone. `retime` moves every channel of an animation together, so
it reads these channels too (`pointer_tracks`), retimes them with the others and writes
them back into their samplers (`store_pointer_tracks`), keys kept.

A pointer track's `target` is its JSON pointer and its path ``"pointer"`` (values
interpolated component-wise), or ``"rotation"`` for a node's rotation (``/nodes/i/rotation``:
slerp, as the extension says for quaternions).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim import checks
from quatanim.errors import InputError
from quatanim.io.gltf_doc import GltfDocument
from quatanim.io.gltf_write import BinaryWriter, float32_times
from quatanim.model import Track

EXTENSION = "KHR_animation_pointer"
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
_QUATERNION = re.compile(r"^/nodes/\d+/rotation$")


@dataclass
class PointerTrack:
    """One sampler of pointer channels: the channels using it, the sampler's index and the
    track its keys make."""

    animation: int
    sampler: int
    channels: list[int]
    track: Track


def pointer_tracks(doc: GltfDocument, animation: int) -> list[PointerTrack]:
    """The samplers of animation `animation` that KHR_animation_pointer channels use, each
    once, decoded (raises `InputError` naming the place for a sampler that cannot be read:
    an operation that rewrites it must read it). A node channel sharing one gets a sampler
    of its own when its track changes, so rewriting the shared one serves the pointers."""
    anim = doc.items("animations")[animation]
    aptr = f"/animations/{animation}"
    channels = anim.get("channels", [])
    samplers = anim.get("samplers", [])
    users = _pointer_users(anim)
    out = []
    for si, cis in sorted(users.items()):
        channel = channels[cis[0]]
        pointer = channel["target"]["extensions"][EXTENSION].get("pointer")
        sptr = f"{aptr}/samplers/{si}"
        out.append(
            PointerTrack(animation, si, cis, _decode(doc, samplers[si], sptr, str(pointer)))
        )
    return out


def _pointer_users(anim: Any) -> dict[int, list[int]]:
    """Sampler index -> the KHR_animation_pointer channels (indices) of animation object
    `anim` that use it (channels without a valid sampler are left out)."""
    channels = anim.get("channels", []) if isinstance(anim, dict) else []
    samplers = anim.get("samplers", []) if isinstance(anim, dict) else []
    users: dict[int, list[int]] = {}
    for ci, channel in enumerate(channels if isinstance(channels, list) else []):
        target = channel.get("target") if isinstance(channel, dict) else None
        if not isinstance(target, dict) or target.get("node") is not None:
            continue
        ext = target.get("extensions", {})
        if not isinstance(ext, dict) or not isinstance(ext.get(EXTENSION), dict):
            continue
        si = channel.get("sampler")
        if isinstance(si, int) and not isinstance(si, bool) and 0 <= si < len(samplers):
            users.setdefault(si, []).append(ci)
    return users


def pointer_channel_counts(doc: GltfDocument) -> dict[int, int]:
    """Animation index -> how many KHR_animation_pointer channels it has (animations with
    none are left out)."""
    counts = {}
    for a, anim in enumerate(doc.items("animations")):
        n = sum(len(c) for c in _pointer_users(anim).values())
        if n:
            counts[a] = n
    return counts


def _decode(doc: GltfDocument, sampler: Any, sptr: str, pointer: str) -> Track:
    if not isinstance(sampler, dict):
        raise InputError(doc.path, sptr, "expected a sampler object")
    interpolation = sampler.get("interpolation", "LINEAR")
    if interpolation not in INTERPOLATIONS:
        raise InputError(
            doc.path, f"{sptr}/interpolation", f"expected one of {', '.join(INTERPOLATIONS)}"
        )
    inputs: Any = sampler.get("input")
    outputs: Any = sampler.get("output")
    times = doc.read_accessor(inputs, f"{sptr}/input")
    if times.shape[1] != 1:
        raise InputError(doc.path, f"{sptr}/input", "expected a SCALAR accessor of key times")
    times = times[:, 0].astype(np.float64)
    problem = checks.first_error(checks.time_problems(times))
    if problem is not None:
        raise InputError(doc.path, f"{sptr}/input", problem.message)
    values = np.array(doc.read_accessor(outputs, f"{sptr}/output"))
    n = times.size
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if values.shape[0] != n * per_key:
        raise InputError(
            doc.path,
            f"{sptr}/output",
            f"expected {n * per_key} values for {n} {interpolation} keys, got {values.shape[0]}",
        )
    if per_key == 3:
        values = values.reshape(n, 3, values.shape[1])
    path = "rotation" if _QUATERNION.match(pointer) and values.shape[-1] == 4 else "pointer"
    return Track(pointer, path, times, values, interpolation)


def store_pointer_tracks(doc: GltfDocument, changed: list[PointerTrack]) -> None:
    """Write each changed track's keys as new float32 accessors of its sampler (in place;
    the old accessors go when the document is compacted). The output accessor keeps its
    type (SCALAR, VEC2, ...)."""
    if not changed:
        return
    writer = BinaryWriter(doc)
    for item in changed:
        sampler = doc.items("animations")[item.animation]["samplers"][item.sampler]
        old_type = doc.get("accessors", sampler["output"], "")["type"]
        track = item.track
        where = f"/animations/{item.animation}/samplers/{item.sampler}"
        times = float32_times(track, where)
        values = np.asarray(track.values, dtype=np.float64).reshape(-1, track.width)
        if track.path == "rotation" and track.interpolation != "CUBICSPLINE":
            values = values / np.linalg.norm(values, axis=1, keepdims=True)
        sampler["input"] = writer.add_accessor(times, "SCALAR", with_bounds=True)
        sampler["output"] = writer.add_accessor(values.astype(np.float32), old_type)
        sampler["interpolation"] = track.interpolation
    writer.finish()
