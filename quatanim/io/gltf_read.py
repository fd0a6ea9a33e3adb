"""glTF animations → `Clip`s, with every sampler checked against the spec.

This is the only code that turns glTF animation accessors into keys. One walk over the
document serves two callers:

- `read_clips` (every command): raises `InputError` (with its `quatanim.checks` code) on
  the first problem that makes an animation unreadable;
- `read_clips_collecting` (`quatanim validate`): records every problem, with its JSON
  pointer, channel and key time, and leaves out the channels it cannot read.

The rules themselves live in `quatanim.checks`. Channels quatanim does not model
(KHR_animation_pointer's ``pointer`` path, channels without a node) are not turned into
tracks; the writer keeps them exactly as they were.
"""

from __future__ import annotations

import contextlib
import math
from collections import Counter
from typing import Any, NoReturn

from quatanim import checks
from quatanim.checks import Located, Problem
from quatanim.errors import InputError
from quatanim.io.gltf_doc import GltfDocument
from quatanim.model import PATHS, Clip, Joint, Skeleton, Track, TrackSource


def target_label(nodes: list[dict[str, Any]], index: int) -> str:
    """The name a track of node `index` goes by: its name when unique, else ``#<index>``."""
    return _TargetLabels(nodes)(index)


class _TargetLabels:
    """`target_label` for every track of one document, counting the node names only once.

    (Counting them per track costs nodes x tracks, which dominates on large rigs.)
    """

    def __init__(self, nodes: list[dict[str, Any]]) -> None:
        self._nodes = nodes
        self._counts: Counter[str] | None = None

    def __call__(self, index: int) -> str:
        nodes = self._nodes
        node = nodes[index] if 0 <= index < len(nodes) else None
        name = node.get("name") if isinstance(node, dict) else None
        if isinstance(name, str) and name and not name.startswith("#"):
            if self._counts is None:
                names = (n.get("name") for n in nodes if isinstance(n, dict))
                self._counts = Counter(n for n in names if isinstance(n, str))
            if self._counts[name] == 1:
                return name
        return f"#{index}"


def read_clips(doc: GltfDocument, *, check_times: bool = True) -> list[Clip]:
    """Every animation of `doc` as a `Clip` (in document order), tracks in channel order.

    Raises `InputError` with a JSON pointer (and a `quatanim.checks` code) for dangling
    indices, wrong accessor types or counts, NaN/inf, unknown interpolations and (with
    `check_times`) sampler inputs that are negative or not strictly increasing.
    """
    return _Walk(doc, None, check_times).clips()


def read_clips_collecting(doc: GltfDocument) -> tuple[list[Clip], list[Located]]:
    """`read_clips` that records every problem instead of stopping at the first.

    Returns the clips (without the channels that could not be read) and the problems, each
    with its JSON pointer, channel (node label, path) and key time. Problems that do not
    stop reading are recorded too: sampler inputs without min/max, two channels of one
    animation on the same node and path, and every key time rule.
    """
    found: list[Located] = []
    clips = _Walk(doc, found, True).clips()
    return clips, found


def read_hierarchy(doc: GltfDocument) -> list[int | None]:
    """The parent of every node (None for roots), after checking that the nodes form a
    forest; raises `InputError` (NODE_LOOP, NODE_PARENT_MULTIPLE, NODE_CHILD_MISSING) for
    the first place that breaks it. Every world-space computation goes through here."""
    nodes = doc.items("nodes")
    problem = checks.first_error(checks.node_problems(nodes))
    if problem is not None:
        raise InputError(doc.path, problem.pointer, problem.message, code=problem.code)
    parents: list[int | None] = [None] * len(nodes)
    for i, node in enumerate(nodes):
        for child in node.get("children", []) if isinstance(node, dict) else []:
            parents[child] = i
    return parents


class _SkipChannel(Exception):
    """Collecting: the channel cannot be read; go on with the next one."""


class _Walk:
    """One pass over the animations; `found` is None to raise, else where problems go."""

    def __init__(self, doc: GltfDocument, found: list[Located] | None, check_times: bool):
        self.doc = doc
        self.found = found
        self.check_times = check_times
        self.nodes = doc.items("nodes")
        self.labels = _TargetLabels(self.nodes)
        #: Key time problems per input accessor (each input is checked once).
        self.time_checks: dict[int, list[Problem]] = {}

    def fail(
        self, problem: Problem, pointer: str | None, channel: tuple[str, str] | None = None
    ) -> NoReturn:
        """A problem that stops reading: raised (reading), or recorded and the channel left
        out (collecting)."""
        if self.found is None:
            raise InputError(self.doc.path, pointer, problem.message, code=problem.code)
        self.note(problem, pointer, channel)
        raise _SkipChannel

    def note(
        self,
        problem: Problem,
        pointer: str | None,
        channel: tuple[str, str] | None = None,
        times: Any = None,
    ) -> None:
        """A problem that does not stop reading: recorded when collecting, else ignored."""
        if self.found is None:
            return
        node, path = channel if channel else (None, None)
        time = None
        if problem.key is not None and times is not None and problem.part == "input":
            value = float(times[problem.key])
            time = value if math.isfinite(value) else None
        self.found.append(Located(problem, pointer, None, node, path, time))

    def failed(
        self, exc: InputError, code: str, pointer: str, channel: tuple[str, str] | None
    ) -> NoReturn:
        """An `InputError` raised by the document (a dangling index, an accessor that cannot
        be decoded) as the problem `code` (unless it has a code of its own). Reading raises
        it as it is; collecting records it at `pointer` (the reference that led there),
        naming the place inside the accessor in the message."""
        if exc.code is None:
            exc.code = code
        if self.found is None:
            raise exc
        where = str(exc.where) if exc.where else ""
        message = exc.message if where in ("", pointer) else f"{where}: {exc.message}"
        self.fail(Problem(exc.code, message), pointer, channel)

    def clips(self) -> list[Clip]:
        doc = self.doc
        clips = []
        for ai, anim in enumerate(doc.items("animations")):
            aptr = f"/animations/{ai}"
            if not isinstance(anim, dict):
                self._structure(aptr, "expected an object")
                continue
            samplers = anim.get("samplers", [])
            channels = anim.get("channels", [])
            if not isinstance(samplers, list) or not isinstance(channels, list):
                self._structure(aptr, "expected arrays 'channels' and 'samplers'")
                continue
            for part, entries in (("channels", channels), ("samplers", samplers)):
                if not entries:
                    self.note(
                        Problem("ANIMATION_EMPTY", f"no {part}; expected at least one"),
                        f"{aptr}/{part}",
                    )
            tracks = []
            seen: dict[tuple[int, str], int] = {}
            for ci, channel in enumerate(channels):
                try:
                    track = self._channel(ai, ci, channel, samplers, seen)
                except _SkipChannel:
                    continue
                if track is not None:
                    tracks.append(track)
            name = anim.get("name")
            clips.append(
                Clip(name=name if isinstance(name, str) else None, tracks=tracks, source_index=ai)
            )
        return clips

    def _structure(self, pointer: str, message: str) -> None:
        with contextlib.suppress(_SkipChannel):
            self.fail(Problem("ANIMATION_INVALID", message), pointer)

    def _channel(
        self,
        ai: int,
        ci: int,
        channel: Any,
        samplers: list[Any],
        seen: dict[tuple[int, str], int],
    ) -> Track | None:
        doc = self.doc
        cptr = f"/animations/{ai}/channels/{ci}"
        if not isinstance(channel, dict) or not isinstance(channel.get("target"), dict):
            self.fail(Problem("ANIMATION_INVALID", "expected an object with a 'target'"), cptr)
        target = channel["target"]
        path = target.get("path")
        node = target.get("node")
        if path not in PATHS or node is None:
            # e.g. KHR_animation_pointer: kept untouched by the writer, which needs its sampler
            self._sampler(channel, cptr, samplers, None)
            bad = checks.target_path_problem(path)
            if bad is not None:
                self.note(bad, f"{cptr}/target/path")
            return None
        try:
            node_item = doc.get("nodes", node, f"{cptr}/target/node")
        except InputError as exc:
            self.failed(exc, "TARGET_NODE_MISSING", f"{cptr}/target/node", (f"#{node}", path))
        label = self.labels(node)
        where = (label, path)
        matrix = checks.target_node_problem(node_item, node)
        if matrix is not None:
            self.note(matrix, f"{cptr}/target/node", where)
        if (node, path) in seen:
            self.note(
                Problem("DUPLICATE_TARGET", f"also targeted by channel {seen[(node, path)]}"),
                cptr,
                where,
            )
        seen[(node, path)] = ci
        si, sampler = self._sampler(channel, cptr, samplers, where)
        return self._track(ai, ci, si, sampler, path, node, where)

    def _sampler(
        self,
        channel: dict[str, Any],
        cptr: str,
        samplers: list[Any],
        where: tuple[str, str] | None,
    ) -> tuple[int, dict[str, Any]]:
        """The channel's sampler index and object (fails with its pointer otherwise)."""
        si: Any = channel.get("sampler")
        sptr = f"{cptr}/sampler"
        if not isinstance(si, int) or isinstance(si, bool) or not 0 <= si < len(samplers):
            self.fail(
                Problem(
                    "SAMPLER_MISSING",
                    f"sampler {si!r} does not exist (the animation has {len(samplers)})",
                ),
                sptr,
                where,
            )
        sampler = samplers[si]
        if not isinstance(sampler, dict):
            self.fail(
                Problem("ANIMATION_INVALID", "expected a sampler object"),
                sptr,
                where,
            )
        return si, sampler

    def _track(
        self,
        ai: int,
        ci: int,
        si: int,
        sampler: dict[str, Any],
        path: str,
        node: int,
        where: tuple[str, str],
    ) -> Track:
        doc = self.doc
        sptr = f"/animations/{ai}/samplers/{si}"
        interpolation = sampler.get("interpolation", "LINEAR")
        bad = checks.interpolation_problem(interpolation)
        if bad is not None:
            self.fail(bad, f"{sptr}/interpolation", where)
        in_index: Any = sampler.get("input")
        out_index: Any = sampler.get("output")
        try:
            in_acc = doc.get("accessors", in_index, f"{sptr}/input")
        except InputError as exc:
            self.failed(exc, "ACCESSOR_INVALID", f"{sptr}/input", where)
        try:
            out_acc = doc.get("accessors", out_index, f"{sptr}/output")
        except InputError as exc:
            self.failed(exc, "ACCESSOR_INVALID", f"{sptr}/output", where)
        if "min" not in in_acc or "max" not in in_acc:
            self.note(
                Problem("INPUT_WITHOUT_BOUNDS", f"input accessor {in_index} has no min/max"),
                f"{sptr}/input",
                where,
            )
        for problem in (
            checks.input_type_problem(in_acc, in_index),
            checks.output_type_problem(path, out_acc, out_index),
        ):
            if problem is not None:
                self.fail(problem, f"{sptr}/{problem.part}", where)
        views = doc.items("bufferViews")
        for part, acc, index in (("input", in_acc, in_index), ("output", out_acc, out_index)):
            strided = checks.stride_problem(views, acc, index)
            if strided is not None:
                self.note(strided, f"{sptr}/{part}", where)
        try:
            times = doc.read_accessor(in_index, f"{sptr}/input")[:, 0]
        except InputError as exc:
            self.failed(exc, "ACCESSOR_INVALID", f"{sptr}/input", where)
        self._check_times(in_index, times, f"{sptr}/input", where)
        bounds = checks.input_bounds_problem(in_acc, in_index, times)
        if bounds is not None:
            self.note(bounds, f"{sptr}/input", where)
        try:
            flat = doc.owned_accessor(out_index, f"{sptr}/output")  # the track keeps it
        except InputError as exc:
            self.failed(exc, "ACCESSOR_INVALID", f"{sptr}/output", where)
        n = times.shape[0]
        width, mismatch = checks.output_width(path, interpolation, n, flat.shape[0])
        if mismatch is not None:
            self.fail(mismatch, f"{sptr}/output", where)
        if path == "weights":
            morphs = checks.morph_count(doc.items("nodes"), doc.items("meshes"), node)
            weights = checks.morph_weights_problem(width, morphs, node)
            if weights is not None:
                cptr = f"/animations/{ai}/channels/{ci}"
                place = f"{sptr}/output" if weights.part else f"{cptr}/target/node"
                self.note(weights, place, where)
        shape = (n, 3, width) if interpolation == "CUBICSPLINE" else (n, width)
        values = flat.reshape(shape)
        source = TrackSource(
            animation=ai, channel=ci, sampler=si, input_accessor=in_index, output_accessor=out_index
        )
        return Track(
            target=where[0],
            path=path,
            times=times,
            values=values,
            interpolation=interpolation,
            node=node,
            source=source,
            pristine=True,
        )

    def _check_times(self, index: int, times: Any, pointer: str, where: tuple[str, str]) -> None:
        if not self.check_times:
            return
        problems = self.time_checks.get(index)
        if problems is None:
            # Shared inputs are checked once (same array, same result).
            problems = self.time_checks[index] = checks.time_problems(times)
        for problem in problems:
            # Reading stops at the first; collecting records every channel's (its values
            # are still checked).
            if self.found is None:
                raise InputError(self.doc.path, pointer, problem.message, code=problem.code)
            self.note(problem, pointer, where, times)


def read_skeleton(doc: GltfDocument) -> Skeleton:
    """Every node of `doc` as a `Skeleton` (parents before children, depth first from the
    roots in node order), each joint named as its tracks are (`target_label`) with its
    rest translation, rotation and scale (a ``matrix`` is decomposed; one with shear is an
    error). The hierarchy is checked by `read_hierarchy`."""
    nodes = doc.items("nodes")
    parents = read_hierarchy(doc)
    labels = _TargetLabels(nodes)
    order: list[int] = []
    children: list[list[int]] = [[] for _ in nodes]
    for i, node in enumerate(nodes):
        for child in node.get("children", []) if isinstance(node, dict) else []:
            children[i].append(child)
    for root in (i for i, p in enumerate(parents) if p is None):
        stack = [root]
        while stack:
            i = stack.pop()
            order.append(i)
            stack.extend(reversed(children[i]))
    position = {node: k for k, node in enumerate(order)}
    joints = []
    for i in order:
        node = nodes[i] if isinstance(nodes[i], dict) else {}
        t, r, s = _rest_trs(doc, node, i)
        parent = parents[i]
        joints.append(
            Joint(
                name=labels(i),
                parent=None if parent is None else position[parent],
                translation=t,
                rotation=r,
                scale=s,
                node=i,
            )
        )
    return Skeleton(joints)


def _rest_trs(doc: GltfDocument, node: dict[str, Any], index: int) -> tuple[Any, Any, Any]:
    import numpy as np

    from quatanim import convert

    where = f"/nodes/{index}"
    if "matrix" in node:
        m = node["matrix"]
        if not (isinstance(m, list) and len(m) == 16 and all(_finite_number(v) for v in m)):
            raise InputError(doc.path, f"{where}/matrix", "expected 16 finite numbers")
        mat = np.asarray(m, dtype=np.float64).reshape(4, 4).T  # column-major
        linear = mat[:3, :3]
        scale = np.linalg.norm(linear, axis=0)
        det = np.linalg.det(linear)
        if np.any(scale < 1e-12) or not abs(det) > 1e-12 * float(np.prod(scale)):
            raise InputError(
                doc.path, f"{where}/matrix", "is singular; expected a rotation and scale"
            )
        if det < 0:  # a mirror: T·R·S with a negative x scale, as glTF's TRS allows
            scale[0] = -scale[0]
        rot = linear / scale
        if np.max(np.abs(rot.T @ rot - np.eye(3))) > 1e-5:
            raise InputError(
                doc.path, f"{where}/matrix", "has shear; expected translation, rotation and scale"
            )
        return mat[:3, 3].copy(), convert.quat_from_matrix(rot), scale
    out = []
    for key, default in (
        ("translation", [0.0, 0.0, 0.0]),
        ("rotation", [0.0, 0.0, 0.0, 1.0]),
        ("scale", [1.0, 1.0, 1.0]),
    ):
        value = node.get(key, default)
        if not (
            isinstance(value, list)
            and len(value) == len(default)
            and all(_finite_number(v) for v in value)
        ):
            raise InputError(doc.path, f"{where}/{key}", f"expected {len(default)} finite numbers")
        out.append(np.asarray(value, dtype=np.float64))
    t, r, s = out
    norm = float(np.linalg.norm(r))
    if norm < 1e-12:
        raise InputError(doc.path, f"{where}/rotation", "is the zero quaternion")
    return t, r / norm, s


def _finite_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
