"""glTF animations → `Clip`s, with every sampler checked against the spec.

Channels quatanim does not model (KHR_animation_pointer's ``pointer`` path, channels without
a node) are not turned into tracks; the writer keeps them exactly as they were.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np

from quatanim.errors import InputError
from quatanim.io.gltf_doc import FLOAT, GltfDocument
from quatanim.model import INTERPOLATIONS, PATH_WIDTH, PATHS, Clip, Track, TrackSource

#: Component types allowed for sampler outputs per path (glTF 2.0 + KHR_mesh_quantization).
OUTPUT_COMPONENT_TYPES = {
    "rotation": (5126, 5120, 5122),
    "translation": (5126, 5120, 5121, 5122, 5123),
    "scale": (5126, 5120, 5121, 5122, 5123),
    "weights": (5126, 5120, 5121, 5122, 5123),
}
_OUTPUT_TYPE = {"rotation": "VEC4", "translation": "VEC3", "scale": "VEC3", "weights": "SCALAR"}


def target_label(nodes: list[dict[str, Any]], index: int) -> str:
    """The name a track of node `index` goes by: its name when unique, else ``#<index>``."""
    name = nodes[index].get("name") if 0 <= index < len(nodes) else None
    if (
        isinstance(name, str)
        and name
        and not name.startswith("#")
        and sum(1 for n in nodes if n.get("name") == name) == 1
    ):
        return name
    return f"#{index}"


class _TargetLabels:
    """`target_label` for every track of one document, counting the node names only once.

    (Counting them per track costs nodes x tracks, which dominates on large rigs.)
    """

    def __init__(self, nodes: list[dict[str, Any]]) -> None:
        self._nodes = nodes
        self._counts: Counter[str] | None = None

    def __call__(self, index: int) -> str:
        nodes = self._nodes
        name = nodes[index].get("name") if 0 <= index < len(nodes) else None
        if isinstance(name, str) and name and not name.startswith("#"):
            if self._counts is None:
                names = (n.get("name") for n in nodes)
                self._counts = Counter(n for n in names if isinstance(n, str))
            if self._counts[name] == 1:
                return name
        return f"#{index}"


def read_clips(doc: GltfDocument, *, check_times: bool = True) -> list[Clip]:
    """Every animation of `doc` as a `Clip` (in document order), tracks in channel order.

    Raises `InputError` with a JSON pointer for dangling indices, wrong accessor types or
    counts, NaN/inf, and (with `check_times`) sampler inputs that are negative or not
    strictly increasing.
    """
    nodes = doc.items("nodes")
    labels = _TargetLabels(nodes)
    # Input accessors whose key times passed the checks (None: no checks).
    checked_inputs: set[int] | None = set() if check_times else None
    clips = []
    for ai, anim in enumerate(doc.items("animations")):
        aptr = f"/animations/{ai}"
        if not isinstance(anim, dict):
            raise InputError(doc.path, aptr, "expected an object")
        samplers = anim.get("samplers", [])
        channels = anim.get("channels", [])
        if not isinstance(samplers, list) or not isinstance(channels, list):
            raise InputError(doc.path, aptr, "expected arrays 'channels' and 'samplers'")
        tracks = []
        for ci, channel in enumerate(channels):
            cptr = f"{aptr}/channels/{ci}"
            if not isinstance(channel, dict) or not isinstance(channel.get("target"), dict):
                raise InputError(doc.path, cptr, "expected an object with a 'target'")
            target = channel["target"]
            path = target.get("path")
            node = target.get("node")
            if path not in PATHS or node is None:
                continue  # e.g. KHR_animation_pointer: kept untouched by the writer
            doc.get("nodes", node, f"{cptr}/target/node")
            si: Any = channel.get("sampler")
            sampler = _get_sampler(doc, samplers, si, f"{cptr}/sampler")  # validates si
            tracks.append(_read_track(doc, ai, ci, si, sampler, path, node, labels, checked_inputs))
        name = anim.get("name")
        clips.append(
            Clip(name=name if isinstance(name, str) else None, tracks=tracks, source_index=ai)
        )
    return clips


def _get_sampler(doc: GltfDocument, samplers: list[Any], index: Any, ptr: str) -> dict[str, Any]:
    if not isinstance(index, int) or isinstance(index, bool) or not 0 <= index < len(samplers):
        raise InputError(
            doc.path, ptr, f"sampler {index!r} does not exist (the animation has {len(samplers)})"
        )
    sampler = samplers[index]
    if not isinstance(sampler, dict):
        raise InputError(doc.path, ptr, "expected a sampler object")
    return sampler


def _read_track(
    doc: GltfDocument,
    ai: int,
    ci: int,
    si: int,
    sampler: dict[str, Any],
    path: str,
    node: int,
    labels: _TargetLabels,
    checked_inputs: set[int] | None,
) -> Track:
    """One channel's track; `checked_inputs` is None to skip the key time checks."""
    sptr = f"/animations/{ai}/samplers/{si}"
    interpolation = sampler.get("interpolation", "LINEAR")
    if interpolation not in INTERPOLATIONS:
        raise InputError(
            doc.path,
            f"{sptr}/interpolation",
            f"unknown interpolation {interpolation!r}; expected LINEAR, STEP or CUBICSPLINE",
        )
    in_index: Any = sampler.get("input")
    out_index: Any = sampler.get("output")
    in_acc = doc.get("accessors", in_index, f"{sptr}/input")
    out_acc = doc.get("accessors", out_index, f"{sptr}/output")
    if in_acc.get("type") != "SCALAR" or in_acc.get("componentType") != FLOAT:
        raise InputError(
            doc.path,
            f"{sptr}/input",
            f"accessor {in_index} is {in_acc.get('type')}/"
            f"{in_acc.get('componentType')}; expected SCALAR float (5126) times",
        )
    want_type = _OUTPUT_TYPE[path]
    if (
        out_acc.get("type") != want_type
        or (out_acc.get("componentType") not in OUTPUT_COMPONENT_TYPES[path])
        or (
            out_acc.get("componentType") != FLOAT
            and not out_acc.get("normalized", False)
            and path == "rotation"
        )
    ):
        raise InputError(
            doc.path,
            f"{sptr}/output",
            f"accessor {out_index} is {out_acc.get('type')}/"
            f"{out_acc.get('componentType')}; expected {want_type} float or "
            f"normalized integer for {path}",
        )
    times = doc.read_accessor(in_index, f"{sptr}/input")[:, 0]
    n = times.shape[0]
    if checked_inputs is not None and in_index not in checked_inputs:
        if times[0] < 0:
            raise InputError(
                doc.path, f"{sptr}/input", f"first key time {times[0]:g} is negative; expected >= 0"
            )
        bad = np.flatnonzero(np.diff(times) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(
                doc.path,
                f"{sptr}/input",
                f"key {i} time {times[i]:g} is not after key {i - 1} time "
                f"{times[i - 1]:g}; expected strictly increasing times",
            )
        checked_inputs.add(in_index)  # shared inputs are checked once (same array, same result)
    flat = doc.owned_accessor(out_index, f"{sptr}/output")  # the track keeps it: no copy
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    count = flat.shape[0]
    if path == "weights":
        if count % (n * per_key):
            raise InputError(
                doc.path,
                f"{sptr}/output",
                f"{count} weights are not a multiple of {n * per_key} "
                f"({n} keys{' x 3 for CUBICSPLINE' if per_key == 3 else ''})",
            )
        width = count // (n * per_key)
        values = flat.reshape(n, per_key, width)
    else:
        if count != n * per_key:
            raise InputError(
                doc.path,
                f"{sptr}/output",
                f"{count} values for {n} keys; expected {n * per_key}"
                f"{' (in-tangent, value, out-tangent per key)' if per_key == 3 else ''}",
            )
        values = flat.reshape(n, per_key, PATH_WIDTH[path])
    values = values[:, 0, :] if per_key == 1 else values
    source = TrackSource(
        animation=ai, channel=ci, sampler=si, input_accessor=in_index, output_accessor=out_index
    )
    return Track(
        target=labels(node),
        path=path,
        times=times,
        values=values,
        interpolation=interpolation,
        node=node,
        source=source,
        pristine=True,
    )
