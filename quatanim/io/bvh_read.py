"""BVH (Biovision Hierarchy) motion capture → a `Skeleton` and one `Clip`.

What is read::

    HIERARCHY
    ROOT name { OFFSET x y z  CHANNELS n <names>
                (JOINT name { ... } | End Site { OFFSET x y z })* }
    (more ROOTs)
    MOTION
    Frames: N
    Frame Time: seconds
    one row of numbers per frame, one number per channel, in the order the CHANNELS lines
    appear

- Channels: any count and order of ``Xposition Yposition Zposition Xrotation Yrotation
  Zrotation`` per joint (keywords and channel names in any letter case). A joint's rotation
  channels, in the order listed, are an intrinsic Euler sequence in degrees:
  ``Zrotation Xrotation Yrotation`` is R = Rz·Rx·Ry, quatanim's ``ZXY`` (scipy's
  ``Rotation.from_euler("ZXY", ...)``). One or two rotation channels are that sequence with
  the missing axes at 0°.
- Positions (`BvhOptions.positions`): "replace" (default, as Blender reads and writes BVH)
  translates a joint with position channels by exactly those values, the OFFSET being its
  rest translation (components without a channel keep the OFFSET's); "add" translates it by
  OFFSET + channels (three.js's BVHLoader). Joints without position channels sit at their
  OFFSET. Lengths are multiplied by `BvhOptions.scale`.
- Frames are at 0, Frame Time, 2·Frame Time, ... seconds. Every whole row present is read;
  a ``Frames:`` count that disagrees is a warning (``BVH_FRAME_COUNT``), never an
  allocation: memory follows the input's size.
- Euler angles jump by 360° where an exporter wraps them into [-180°, 180°]: consecutive
  frames are first taken to the nearest equivalent angle (each axis steps less than 180°,
  as Blender's importer and every quaternion reader play them), then intervals whose
  Euler-space path is still 180° or longer are densified as CSV Euler keys are
  (`quatanim.io.csv_rotations.angles_to_quaternions`). Sign fixing is an operation
  (`quatanim.ops.fix_clip_signs`, applied by `quatanim.pipeline`).
- Whitespace: spaces and tabs anywhere, LF, CRLF or CR line ends, a UTF-8 BOM, blank lines.

Errors are `InputError` naming the file and line. The frame rows are parsed at C speed
(`numpy.fromstring`); only a file with a bad number is read again row by row, to name the
exact line and value.
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass, field

import numpy as np

from quatanim import checks, limits
from quatanim.errors import InputError
from quatanim.io.csv_rotations import RowError, angles_to_quaternions
from quatanim.model import Clip, Joint, Skeleton, Track
from quatanim.options import BvhOptions

#: Channel names by their lowercase spelling.
CHANNELS = {
    name.lower(): name
    for name in (
        "Xposition",
        "Yposition",
        "Zposition",
        "Xrotation",
        "Yrotation",
        "Zrotation",
    )
}
CHANNEL_LIST = "Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation"
_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_FRAMES = re.compile(r"frames\s*:\s*(.*)", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s+time\s*:\s*(.*)", re.IGNORECASE)


@dataclass
class BvhDocument:
    """What a BVH file holds beyond its clip: the skeleton (lengths already scaled), the
    frame time, and where things are in the file (for `quatanim validate`)."""

    path: str
    skeleton: Skeleton
    frame_time: float
    frames: int
    frames_declared: int
    frames_line: int
    frame_time_line: int
    #: The file line of every frame row.
    frame_lines: np.ndarray
    options: BvhOptions = field(default_factory=BvhOptions)
    #: Problems that do not stop reading (BVH_FRAME_COUNT), each with its line.
    problems: list[tuple[checks.Problem, int]] = field(default_factory=list)
    #: Per joint name, its rotation channels' angles at every frame, (frames, 3) degrees in
    #: the joint's channel order padded with the missing axes (zeros), unwrapped: how the
    #: file writes its rotations (a BVH written back takes the same Euler solutions).
    angles: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def warnings(self) -> list[str]:
        """The problems as ``FILE:LINE: message`` lines."""
        return [f"{self.path}:{line}: {p.message}" for p, line in self.problems]


@dataclass
class _Node:
    kind: str  # "ROOT", "JOINT" or "End Site"
    name: str
    parent: int | None
    line: int
    offset: np.ndarray | None = None
    channels: tuple[str, ...] | None = None
    column: int = 0  # first MOTION column of its channels
    closed: bool = False

    @property
    def label(self) -> str:
        return f"{self.kind} {self.name!r}" if self.kind != "End Site" else self.name


def read_bvh(
    path: str | os.PathLike[str],
    options: BvhOptions | None = None,
    *,
    budget: limits.KeyBudget | None = None,
) -> tuple[list[Clip], BvhDocument]:
    """Read a BVH file: one `Clip` (named after the file) and its `BvhDocument`.

    Raises `InputError` naming the file and line for anything malformed, or for keys
    densification would add beyond `quatanim.limits` (counted in `budget`, the file's key
    budget, when given: the reader adds the file's keys to it).
    """
    spath = os.fspath(path)
    try:
        with open(spath, "rb") as f:
            raw = f.read()
    except OSError as exc:
        raise InputError(spath, None, f"cannot read file: {exc.strerror}") from exc
    return parse_bvh(raw, spath, options or BvhOptions(), budget=budget)


def parse_bvh(
    raw: bytes, path: str, options: BvhOptions, *, budget: limits.KeyBudget | None = None
) -> tuple[list[Clip], BvhDocument]:
    """Parse BVH bytes (the body of `read_bvh`); `path` names the file in messages."""
    return _Parser(raw, path, options, budget).parse()


class _Parser:
    def __init__(
        self, raw: bytes, path: str, options: BvhOptions, budget: limits.KeyBudget | None = None
    ) -> None:
        self.path = path
        self.options = options
        self.budget = budget if budget is not None else limits.KeyBudget(path)
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            line = raw[: exc.start].count(b"\n") + 1
            raise InputError(
                path, line, f"not valid UTF-8 (byte {exc.start}); expected a UTF-8 text file"
            ) from None
        self.lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
        self.nodes: list[_Node] = []
        self.columns = 0

    def fail(self, index: int | None, message: str, code: str | None = None) -> InputError:
        """An error at line `index` (0-based; None: the file as a whole)."""
        return InputError(self.path, None if index is None else index + 1, message, code=code)

    # -- HIERARCHY ----------------------------------------------------------------------
    def parse(self) -> tuple[list[Clip], BvhDocument]:
        lines = self.lines
        first = next((i for i, line in enumerate(lines) if line.strip()), None)
        if first is None:
            raise self.fail(None, "empty file; expected a BVH file starting with HIERARCHY")
        if lines[first].split()[0].upper() != "HIERARCHY":
            raise self.fail(first, f"expected HIERARCHY, got {lines[first].strip()!r}")
        motion = self._hierarchy(first + 1)
        return self._motion(motion)

    def _hierarchy(self, start: int) -> int:
        """Read the joints from line `start` on; returns the index of the MOTION line."""
        stack: list[int] = []
        pending: int | None = None  # a node whose '{' has not come yet
        lines = self.lines
        for i in range(start, len(lines)):
            toks = lines[i].split()
            if not toks:
                continue
            key = toks[0].upper()
            if pending is not None and key != "{":
                node = self.nodes[pending]
                raise self.fail(i, f"expected '{{' after {node.label} (line {node.line + 1})")
            if key == "MOTION":
                if stack:
                    node = self.nodes[stack[-1]]
                    raise self.fail(
                        i,
                        f"{node.label} (line {node.line + 1}) is not closed; expected '}}' "
                        "before MOTION",
                    )
                if not self.nodes:
                    raise self.fail(i, "no ROOT in the hierarchy; expected 'ROOT name'")
                return i
            if key in ("ROOT", "JOINT"):
                pending = self._joint(i, key, toks, stack)
                if toks[-1] == "{" and len(toks) > 2:
                    stack.append(pending)
                    pending = None
            elif key == "END":
                if len(toks) < 2 or toks[1].upper() != "SITE":
                    raise self._unexpected(i, toks[0])
                if not stack:
                    raise self.fail(i, "End Site outside any joint; expected it inside a JOINT")
                parent = self.nodes[stack[-1]]
                if parent.kind == "End Site":
                    raise self.fail(i, "End Site inside an End Site; expected '}'")
                self.nodes.append(_Node("End Site", f"End Site of {parent.label}", stack[-1], i))
                pending = len(self.nodes) - 1
                if toks[-1] == "{":
                    stack.append(pending)
                    pending = None
            elif key == "{":
                if pending is None:
                    raise self.fail(i, "unexpected '{'; expected it after ROOT, JOINT or End Site")
                if len(toks) > 1:
                    raise self._unexpected(i, toks[1])
                stack.append(pending)
                pending = None
            elif key == "}":
                for tok in toks:
                    if tok != "}":
                        raise self._unexpected(i, tok)
                    if not stack:
                        raise self.fail(i, "unexpected '}': no joint is open")
                    self._close(i, stack.pop())
            elif key == "OFFSET":
                self._offset(i, toks, stack)
            elif key == "CHANNELS":
                self._channels(i, toks, stack)
            else:
                raise self._unexpected(i, toks[0])
        last = len(lines) - 1
        if pending is not None or stack:
            node = self.nodes[pending if pending is not None else stack[-1]]
            raise self.fail(
                last, f"{node.label} (line {node.line + 1}) is not closed; expected '}}'"
            )
        raise self.fail(last, "no MOTION section; expected 'MOTION' after the hierarchy")

    def _unexpected(self, i: int, tok: str) -> InputError:
        return self.fail(
            i,
            f"unexpected {tok!r}; expected ROOT, JOINT, End Site, OFFSET, CHANNELS, '{{', "
            "'}' or MOTION",
        )

    def _joint(self, i: int, key: str, toks: list[str], stack: list[int]) -> int:
        words = toks[1:-1] if toks[-1] == "{" else toks[1:]
        name = " ".join(words)
        if not name:
            raise self.fail(i, f"{key} without a name; expected '{key} name'")
        if key == "ROOT" and stack:
            raise self.fail(
                i, f"ROOT inside {self.nodes[stack[-1]].label}; expected JOINT, End Site or '}}'"
            )
        if key == "JOINT" and not stack:
            raise self.fail(i, f"JOINT {name!r} outside any ROOT; expected ROOT")
        if stack and self.nodes[stack[-1]].kind == "End Site":
            raise self.fail(i, f"JOINT {name!r} inside an End Site; expected '}}'")
        for node in self.nodes:
            if node.kind != "End Site" and node.name == name:
                raise self.fail(
                    i,
                    f"joint name {name!r} is used twice (lines {node.line + 1} and {i + 1}); "
                    "expected unique names",
                )
        self.nodes.append(_Node(key, name, stack[-1] if stack else None, i))
        return len(self.nodes) - 1

    def _current(self, i: int, what: str, stack: list[int]) -> _Node:
        if not stack:
            raise self.fail(i, f"{what} outside any joint; expected it inside ROOT or JOINT")
        return self.nodes[stack[-1]]

    def _offset(self, i: int, toks: list[str], stack: list[int]) -> None:
        node = self._current(i, "OFFSET", stack)
        if node.offset is not None:
            raise self.fail(i, f"second OFFSET in {node.label}; expected one")
        values = toks[1:]
        if len(values) != 3:
            raise self.fail(
                i, f"OFFSET of {node.label} has {len(values)} numbers; expected 3 (x y z)"
            )
        out = np.empty(3)
        for k, tok in enumerate(values):
            value = _number(tok)
            if value is None or not math.isfinite(value):
                raise self.fail(
                    i, f"OFFSET of {node.label}: expected 3 finite numbers, got {tok!r}"
                )
            out[k] = value
        scale = self.options.scale
        if not np.all(np.abs(out) <= limits.FLOAT32_MAX / scale):
            worst = float(out[np.argmax(np.abs(out))])
            raise self.fail(
                i, f"OFFSET of {node.label}: {_beyond_float32(worst, scale)}", "VALUE_NOT_FINITE"
            )
        node.offset = out

    def _channels(self, i: int, toks: list[str], stack: list[int]) -> None:
        node = self._current(i, "CHANNELS", stack)
        if node.kind == "End Site":
            raise self.fail(i, f"CHANNELS in {node.label}; an End Site has none")
        if node.channels is not None:
            raise self.fail(i, f"second CHANNELS line in {node.label}; expected one")
        if len(toks) < 2 or not re.fullmatch(r"\d+", toks[1]):
            got = toks[1] if len(toks) > 1 else "nothing"
            raise self.fail(i, f"CHANNELS of {node.label}: expected a channel count, got {got!r}")
        count = int(toks[1])
        names = toks[2:]
        if len(names) != count:
            raise self.fail(
                i,
                f"CHANNELS {count} of {node.label} is followed by {len(names)} channel "
                f"name{'' if len(names) == 1 else 's'}; expected {count}",
            )
        channels = []
        for name in names:
            canonical = CHANNELS.get(name.lower())
            if canonical is None:
                raise self.fail(
                    i, f"unknown channel {name!r} in {node.label}; expected {CHANNEL_LIST}"
                )
            if canonical in channels:
                raise self.fail(
                    i, f"channel {canonical} appears twice in {node.label}; expected it once"
                )
            channels.append(canonical)
        node.channels = tuple(channels)
        node.column = self.columns
        self.columns += count

    def _close(self, i: int, index: int) -> None:
        node = self.nodes[index]
        if node.offset is None:
            raise self.fail(i, f"{node.label} (line {node.line + 1}) has no OFFSET; expected one")
        if node.kind != "End Site" and node.channels is None:
            raise self.fail(
                i,
                f"{node.label} (line {node.line + 1}) has no CHANNELS line; expected "
                "'CHANNELS n name...'",
            )
        node.closed = True

    # -- MOTION -------------------------------------------------------------------------
    def _header_value(self, after: int, pattern: re.Pattern[str], what: str) -> tuple[str, int]:
        lines = self.lines
        i = next((k for k in range(after + 1, len(lines)) if lines[k].strip()), None)
        if i is None:
            raise self.fail(after, f"expected '{what}' after line {after + 1}, got the end")
        match = pattern.fullmatch(lines[i].strip())
        if match is None:
            raise self.fail(i, f"expected '{what}', got {lines[i].strip()!r}")
        return match.group(1).strip(), i

    def _motion(self, motion: int) -> tuple[list[Clip], BvhDocument]:
        count_text, frames_line = self._header_value(motion, _FRAMES, "Frames: N")
        if not re.fullmatch(r"\d+", count_text):
            raise self.fail(
                frames_line, f"Frames: expected a whole number of frames, got {count_text!r}"
            )
        declared = int(count_text)
        time_text, time_line = self._header_value(frames_line, _FRAME_TIME, "Frame Time: t")
        frame_time = _number(time_text)
        if frame_time is None:
            raise self.fail(
                time_line, f"Frame Time: expected a number of seconds, got {time_text!r}"
            )
        if not (math.isfinite(frame_time) and frame_time > 0):
            raise self.fail(
                time_line, f"Frame Time is {time_text}; expected the seconds per frame, > 0"
            )
        width = self.columns
        if width == 0:
            raise self.fail(motion, "the hierarchy has no channels; expected at least one")
        values, lines = self._rows(time_line + 1, width)
        n = values.shape[0]
        problems: list[tuple[checks.Problem, int]] = []
        if n != declared:
            message = (
                f"Frames: {declared} but {n} frame row{'' if n == 1 else 's'} follow; "
                f"read the {n} row{'' if n == 1 else 's'} present"
            )
            problems.append((checks.Problem("BVH_FRAME_COUNT", message), frames_line + 1))
        times = np.arange(n, dtype=np.float64) * frame_time
        problem = checks.first_error(checks.time_problems(times))
        if problem is not None:
            k = problem.key if problem.key is not None else 0
            message = (
                f"Frame Time {time_text} s: frames {k - 1} and {k} fall at the same time once "
                "rounded to float32 as glTF stores times; expected a longer frame time"
                if problem.code == "TIME_DUPLICATE_FLOAT32"
                else f"Frame Time {time_text} s: {problem.message}"
            )
            raise self.fail(time_line, message, problem.code)
        skeleton = self._skeleton()
        self.budget.add_input(n * len(skeleton.joints))
        self.angles: dict[str, np.ndarray] = {}
        clip = self._clip(skeleton, times, values, lines)
        doc = BvhDocument(
            path=self.path,
            skeleton=skeleton,
            frame_time=frame_time,
            frames=n,
            frames_declared=declared,
            frames_line=frames_line + 1,
            frame_time_line=time_line + 1,
            frame_lines=lines,
            options=self.options,
            problems=problems,
            angles=self.angles,
        )
        return [clip], doc

    def _rows(self, start: int, width: int) -> tuple[np.ndarray, np.ndarray]:
        """The frame rows from line `start` on: values (n, width) and each row's line."""
        body = self.lines[start:]
        counts = np.fromiter(map(len, map(str.split, body)), dtype=np.int64, count=len(body))
        rows = np.flatnonzero(counts)
        if not rows.size:
            raise self.fail(
                start - 1,
                f"no frame rows after 'Frame Time'; expected one row of {width} numbers per frame",
            )
        wrong = np.flatnonzero(counts[rows] != width)
        if wrong.size:
            k = int(wrong[0])
            r = int(rows[k])
            raise self.fail(
                start + r,
                f"frame {k + 1} has {counts[r]} values; expected {width} (one per channel)",
            )
        n = rows.size
        values: np.ndarray | None
        try:
            values = np.fromstring("\n".join(body), dtype=np.float64, sep=" ")
        except ValueError:
            values = None
        if values is None or values.size != n * width:
            self._bad_number(start, body, rows)  # raises
            raise AssertionError("unreachable")  # pragma: no cover
        values = values.reshape(n, width)
        finite = np.isfinite(values)
        if not finite.all():
            k, j = (int(v) for v in np.argwhere(~finite)[0])
            tok = body[int(rows[k])].split()[j]
            raise self.fail(
                start + int(rows[k]),
                f"frame {k + 1} value {j + 1} ({self._column_name(j)}): expected a finite "
                f"number, got {tok!r}",
            )
        return values, start + rows + 1

    def _bad_number(self, start: int, body: list[str], rows: np.ndarray) -> None:
        """Raise for the first value of the frame rows that is not a number (row by row)."""
        for k, r in enumerate(rows.tolist()):
            for j, tok in enumerate(body[r].split()):
                if _number(tok) is None:
                    raise self.fail(
                        start + r,
                        f"frame {k + 1} value {j + 1} ({self._column_name(j)}): expected a "
                        f"number, got {tok!r}",
                    )
        raise self.fail(start, "frame rows could not be read as numbers")  # pragma: no cover

    def _column_name(self, j: int) -> str:
        for node in self.nodes:
            if node.channels and node.column <= j < node.column + len(node.channels):
                return f"{node.name} {node.channels[j - node.column]}"
        return "?"  # pragma: no cover

    # -- model --------------------------------------------------------------------------
    def _skeleton(self) -> Skeleton:
        scale = self.options.scale
        used = {n.name for n in self.nodes if n.kind != "End Site"}
        joints = []
        for node in self.nodes:
            assert node.offset is not None
            name = node.name
            if node.kind == "End Site":
                assert node.parent is not None
                name = _unique(f"{self.nodes[node.parent].name}_end", used)
                used.add(name)
            joints.append(
                Joint(
                    name=name,
                    parent=node.parent,
                    translation=node.offset * scale,
                    channels=node.channels or (),
                    end_site=node.kind == "End Site",
                )
            )
        return Skeleton(joints)

    def _clip(
        self, skeleton: Skeleton, times: np.ndarray, values: np.ndarray, lines: np.ndarray
    ) -> Clip:
        tracks: list[Track] = []
        notes: list[str] = []
        add = self.options.positions == "add"
        for node, joint in zip(self.nodes, skeleton.joints, strict=True):
            if not node.channels:
                continue
            assert node.offset is not None
            cols = {name: node.column + k for k, name in enumerate(node.channels)}
            positions = [(a, cols[f"{a}position"]) for a in "XYZ" if f"{a}position" in cols]
            if positions:
                base = np.broadcast_to(node.offset, (times.shape[0], 3))
                t = base.copy() if not add else base + 0.0
                for axis, col in positions:
                    k = "XYZ".index(axis)
                    t[:, k] = values[:, col] + (node.offset[k] if add else 0.0)
                scale = self.options.scale
                beyond = np.flatnonzero(~(np.abs(t) <= limits.FLOAT32_MAX / scale).all(axis=1))
                if beyond.size:
                    k = int(beyond[0])
                    worst = float(t[k][np.argmax(np.abs(t[k]))])
                    raise self.fail(
                        int(lines[k]) - 1,
                        f"frame {k + 1} ({joint.name} position): {_beyond_float32(worst, scale)}",
                        "VALUE_NOT_FINITE",
                    )
                tracks.append(Track(joint.name, "translation", times, t * scale))
            rotations = [name[0] for name in node.channels if name.endswith("rotation")]
            if rotations:
                seq = "".join(rotations) + "".join(a for a in "XYZ" if a not in rotations)
                angles = np.zeros((times.shape[0], 3))
                for k, axis in enumerate(rotations):
                    angles[:, k] = values[:, cols[f"{axis}rotation"]]
                # Wrapped angles (179 -> -179) are the same rotation a small step away.
                angles = np.unwrap(angles, period=360.0, axis=0)
                self.angles[joint.name] = angles
                try:
                    decoded = angles_to_quaternions(
                        "euler-seq",
                        times,
                        angles,
                        seq=seq,
                        order=seq,
                        radians=False,
                        densify=self.options.densify,
                        interpolation="LINEAR",
                        target=joint.name,
                        budget=self.budget,
                        lines=[int(x) for x in lines],
                    )
                except RowError as exc:
                    line = int(lines[exc.key]) - 1 if exc.key is not None else None
                    raise self.fail(line, exc.message, exc.code) from None
                if decoded.added:
                    notes.append(
                        f"{joint.name}: added {decoded.added} keys where consecutive frames "
                        "were 180° or more apart in Euler space (densified so the spin is kept)"
                    )
                tracks.append(Track(joint.name, "rotation", decoded.times, decoded.quats))
        stem = os.path.splitext(os.path.basename(self.path))[0]
        return Clip(name=stem, tracks=tracks, notes=notes)


def _beyond_float32(value: float, scale: float) -> str:
    """What is wrong with a length whose scene value (`value` × `scale`) glTF cannot store."""
    times = f" x --bvh-scale {scale:g}" if scale != 1.0 else ""
    return (
        f"{value:g}{times} is outside the lengths glTF can store (up to "
        f"{limits.FLOAT32_MAX:.8g} in size, float32); expected a smaller length"
        + (" or --bvh-scale" if times else "")
    )


def _number(tok: str) -> float | None:
    """A decimal number as BVH files write them (nan/inf included, to be refused as not
    finite), or None."""
    if _NUMBER.fullmatch(tok):
        return float(tok)
    if tok.lower().lstrip("+-") in ("nan", "inf", "infinity"):
        return float(tok)
    return None


def _unique(name: str, used: set[str]) -> str:
    if name not in used:
        return name
    k = 1
    while f"{name}.{k}" in used:
        k += 1
    return f"{name}.{k}"
