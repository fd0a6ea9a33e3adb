"""CSV keyframes → `Clip`s.

Format: one header row, comma-separated, ``#`` comment lines and blank lines allowed.

- time: ``time`` (seconds) or ``frame`` (then ``fps`` is required).
- where keys go: an optional ``animation`` column (several clips in one file); a ``target``
  column (long format: many nodes, rows per key) or a ``Name.`` prefix on every channel
  column (wide format: ``Hips.rx``), or neither (one target, named after the file).
- rotation, one group per target:

  =======================  ===============================================================
  ``rx,ry,rz``             Euler angles about x, y, z; the sequence comes from ``order``
  ``e1,e2,e3``             Euler angles in the order of the sequence's letters (any of 24)
  ``heading,pitch,roll``   the lecture's E(h,p,r) = Rz(h)·Rx(p)·Ry(r) (intrinsic ZXY)
  ``qx,qy,qz,qw``          quaternion (normalized on reading)
  ``m00..m22``             3×3 rotation matrix, row r column c (column vectors: v' = M v)
  ``m00..m33``             4×4 affine matrix; m03, m13, m23 become the translation channel
  ``ax,ay,az,angle``       axis and angle
  =======================  ===============================================================

- ``tx,ty,tz`` translation, ``sx,sy,sz`` scale, ``w0,w1,...`` morph target weights.
- interpolation: an ``interpolation`` column (LINEAR, STEP or CUBICSPLINE, the same on every
  key of a channel), or, for wide files, comment lines
  ``# interpolation: Hips.rotation=STEP, Tail.scale=CUBICSPLINE``.
  CUBICSPLINE channels carry their tangents in ``in_<col>`` / ``out_<col>`` columns
  (``in_qx``.. ``out_qw``), in units per second, as glTF stores them.

A row either fills every cell of a group (a key for that channel) or leaves all of them empty
(no key there), so channels can be keyed at different times. Angles are degrees unless
``radians``.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import chain, repeat
from operator import itemgetter, ne
from typing import TypeVar

import numpy as np

from quatanim import convert, limits, quat
from quatanim.errors import InputError
from quatanim.model import Clip, Track, float32_collision

_T = TypeVar("_T")

# Rotation groups: kind -> member columns, in the order they are read.
ROTATION_GROUPS: dict[str, tuple[str, ...]] = {
    "euler": ("rx", "ry", "rz"),
    "euler-seq": ("e1", "e2", "e3"),
    "hpr": ("heading", "pitch", "roll"),
    "quaternion": ("qx", "qy", "qz", "qw"),
    "matrix3": tuple(f"m{r}{c}" for r in range(3) for c in range(3)),
    "matrix4": tuple(f"m{r}{c}" for r in range(4) for c in range(4)),
    "axis-angle": ("ax", "ay", "az", "angle"),
}
OTHER_GROUPS: dict[str, tuple[str, ...]] = {
    "translation": ("tx", "ty", "tz"),
    "scale": ("sx", "sy", "sz"),
}
#: Groups whose raw values are the glTF values, so CUBICSPLINE tangents can be given.
CUBIC_GROUPS = ("quaternion", "translation", "scale", "weights")
META_COLUMNS = ("time", "frame", "target", "animation", "interpolation")
INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")

#: Default largest ‖MᵀM − I‖_F accepted before a matrix is called "not a rotation".
DEFAULT_MATRIX_TOLERANCE = 1e-2
#: Consecutive angle keys whose angle-space path (sum of |Δangle|) is at least this long ...
DENSIFY_THRESHOLD_DEG = 180.0
#: ... are split into pieces no longer than this, so slerp between them keeps the direction.
DENSIFY_PIECE_DEG = 90.0

_CHANNEL_COLUMNS = {c for g in (*ROTATION_GROUPS.values(), *OTHER_GROUPS.values()) for c in g}
_WEIGHT_RE = re.compile(r"w(0|[1-9][0-9]*)")
_PATH_OF_KIND = {"translation": "translation", "scale": "scale", "weights": "weights"}
EXPECTED_COLUMNS = (
    "time/frame, animation, target, interpolation, rx,ry,rz | e1,e2,e3 | heading,pitch,roll | "
    "qx,qy,qz,qw | m00..m22 | m00..m33 | ax,ay,az,angle, tx,ty,tz, sx,sy,sz, w0.., "
    "in_/out_ tangents (optionally prefixed 'Name.')"
)


@dataclass(frozen=True)
class CsvOptions:
    """How to interpret a keyframe CSV (see the module docstring for the format)."""

    order: str = "xyz"
    radians: bool = False
    fps: float | None = None
    target: str | None = None
    matrix_tolerance: float = DEFAULT_MATRIX_TOLERANCE
    densify: bool = True


@dataclass
class _Table:
    """The data rows, stored flat: cell ``c`` of row ``i`` is ``cells[i * width + c]``."""

    path: str
    header: list[str]
    cells: list[str]
    lines: list[int]  # physical 1-based line number of each row
    header_line: int
    directives: dict[str, tuple[str, int]]  # "Target.path" -> (interpolation, line)
    #: False when no data cell contains '_' (so the numbers need no '_' check).
    underscores: bool = True

    @property
    def width(self) -> int:
        return len(self.header)

    @property
    def nrows(self) -> int:
        return len(self.lines)

    def row(self, i: int) -> list[str]:
        w = len(self.header)
        return self.cells[i * w : (i + 1) * w]

    def column(self, c: int, ids: Sequence[int]) -> Sequence[str]:
        """Cell `c` of rows `ids` (increasing), in order."""
        return _take(self.cells, ids, len(self.header), c)

    def take_lines(self, ids: Sequence[int]) -> list[int]:
        return list(_take(self.lines, ids, 1, 0))


def _take(seq: Sequence[_T], ids: Sequence[int], stride: int, offset: int) -> Sequence[_T]:
    """``[seq[i * stride + offset] for i in ids]`` for increasing `ids`, at C speed."""
    n = len(ids)
    if n == 0:
        return []
    first, last = ids[0], ids[-1]
    if last - first == n - 1:  # contiguous (ids strictly increase)
        return seq[first * stride + offset : last * stride + offset + 1 : stride]
    flat = (np.asarray(ids, dtype=np.int64) * stride + offset).tolist()
    return itemgetter(*flat)(seq)


@dataclass
class _Group:
    """One channel group of one target: its kind and the header index of each member."""

    kind: str
    members: tuple[str, ...]
    columns: list[int]
    in_columns: list[int] | None = None
    out_columns: list[int] | None = None


@dataclass
class _Target:
    name: str
    prefix: str  # "Hips." in wide files, "" otherwise
    columns: dict[str, int] = field(default_factory=dict)
    groups: list[_Group] = field(default_factory=list)


def read_csv(
    path: str | os.PathLike[str],
    options: CsvOptions | None = None,
    *,
    budget: limits.KeyBudget | None = None,
) -> list[Clip]:
    """Read keyframes from a CSV file: one `Clip` per animation (one, named after the file,
    when there is no ``animation`` column).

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
    return parse_csv(raw, spath, options or CsvOptions(), budget=budget)


def parse_csv(
    raw: bytes, path: str, options: CsvOptions, *, budget: limits.KeyBudget | None = None
) -> list[Clip]:
    """Parse CSV bytes (the body of `read_csv`); `path` names the file in messages."""
    table = _tokenize(raw, path)
    return _Builder(table, options, budget).clips()


@dataclass
class CsvDetails:
    """What `quatanim validate` needs beyond the clips: the line of every key and the
    distance of every Euler key from gimbal lock."""

    key_lines: dict[tuple[str, str, str], list[int]]
    gimbal: list[tuple[str, int, float]]
    raw_quats: dict[tuple[str, str], np.ndarray]


def read_csv_with_details(path: str, options: CsvOptions) -> tuple[list[Clip], CsvDetails]:
    """`read_csv`, plus key lines and gimbal distances (see `CsvDetails`)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as exc:
        raise InputError(path, None, f"cannot read file: {exc.strerror}") from exc
    builder = _Builder(_tokenize(raw, path), options)
    clips = builder.clips()
    return clips, CsvDetails(builder.key_lines, builder.gimbal, builder.raw_quats)


# -- tokenizing ---------------------------------------------------------------------------
_DIRECTIVE_RE = re.compile(r"#\s*interpolation\s*:(.*)$", re.IGNORECASE)


def _tokenize(raw: bytes, path: str) -> _Table:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise InputError(
            path, line, f"not valid UTF-8 (byte {exc.start}); expected a UTF-8 text file"
        ) from None
    if "\x00" in text:
        line = text[: text.index("\x00")].count("\n") + 1
        raise InputError(path, line, "contains a NUL byte; expected a UTF-8 text file")
    table = _tokenize_plain(text, path)
    return table if table is not None else _tokenize_csv(text, path)


#: The characters `str.strip` removes (those whose ``str.isspace()``), as one string.
_WHITESPACE = (
    "\t\n\x0b\x0c\r\x1c\x1d\x1e\x1f \x85\xa0\u1680\u2000\u2001\u2002\u2003\u2004\u2005"
    "\u2006\u2007\u2008\u2009\u200a\u2028\u2029\u202f\u205f\u3000"
)
#: A line starting with one of these may be blank, a comment or a row with an empty first
#: cell: it is looked at cell by cell. Any other line is a row.
_SPECIAL_FIRST = "#," + _WHITESPACE
_ASCII_WHITESPACE = [c for c in _WHITESPACE if c.isascii() and c != "\n"]
_ANY_WHITESPACE_RE = re.compile(r"\s")


def _tokenize_plain(text: str, path: str) -> _Table | None:
    """`_tokenize_csv` for text without quotes (then a record is a line and a cell is what
    lies between commas), at C speed; None when the text needs the csv module."""
    if '"' in text:
        return None
    if "\r" in text:
        if text.count("\r") != text.count("\r\n"):
            return None
        text = text.replace("\r\n", "\n")  # one line break for the csv module too
    lines = text.split("\n")
    if max(map(len, lines)) >= csv.field_size_limit():
        return None  # the csv module raises on a field this long
    special = _SPECIAL_FIRST
    skip: list[int] = []  # blank and comment lines (0-based)
    directives: dict[str, tuple[str, int]] = {}
    for i in [i for i, s in enumerate(lines) if not s or s[0] in special]:
        cells = lines[i].split(",")
        if all(not c.strip() for c in cells):
            skip.append(i)
            continue
        if cells[0].lstrip().startswith("#"):
            match = _DIRECTIVE_RE.match(lines[i].strip())
            if match:
                _parse_directive(match.group(1), path, i + 1, directives)
            skip.append(i)
    # Rows: the lines that are not skipped, in runs between skipped lines.
    skip.append(len(lines))
    runs: list[tuple[int, int]] = []
    start = 0
    for s in skip:
        if s > start:
            runs.append((start, s))
        start = s + 1
    if not runs:
        raise InputError(path, None, "empty file; expected a header row such as 'time,qx,qy,qz,qw'")
    first_run = runs[0]
    header_at = first_run[0]
    header = [c.strip() for c in lines[header_at].split(",")]
    runs[0] = (first_run[0] + 1, first_run[1])
    runs = [r for r in runs if r[1] > r[0]]
    if not runs:
        raise InputError(path, header_at + 1, "no keyframe rows after the header")
    if len(runs) == 1:
        rows = lines[runs[0][0] : runs[0][1]]
        line_nos = list(range(runs[0][0] + 1, runs[0][1] + 1))
    else:
        rows = []
        line_nos = []
        for a, b in runs:
            rows += lines[a:b]
            line_nos += range(a + 1, b + 1)
    del lines
    commas = len(header) - 1
    counts = list(map(str.count, rows, repeat(",")))
    if counts.count(commas) != len(counts):
        k = next(k for k, n in enumerate(counts) if n != commas)
        raise InputError(
            path,
            line_nos[k],
            f"row has {counts[k] + 1} cells, expected {len(header)} like the header",
        )
    del counts
    body = ",".join(rows)
    del rows
    if body.isascii():
        strip = any(c in body for c in _ASCII_WHITESPACE)
    else:
        strip = _ANY_WHITESPACE_RE.search(body) is not None
    underscores = "_" in body
    cells = body.split(",")
    del body
    if strip:
        cells = list(map(str.strip, cells))
    return _Table(path, header, cells, line_nos, header_at + 1, directives, underscores)


def _tokenize_csv(text: str, path: str) -> _Table:
    header: list[str] | None = None
    header_line = 0
    rows: list[list[str]] = []
    lines: list[int] = []
    directives: dict[str, tuple[str, int]] = {}
    reader = csv.reader(io.StringIO(text, newline=""))
    for cells in reader:
        line_no = reader.line_num  # last physical line of this record
        if not cells:
            continue
        first = cells[0].lstrip()
        if not first and all(not c.strip() for c in cells):
            continue
        if first.startswith("#"):
            match = _DIRECTIVE_RE.match(",".join(cells).strip())
            if match:
                _parse_directive(match.group(1), path, line_no, directives)
            continue
        if header is None:
            header = [c.strip() for c in cells]
            header_line = line_no
            continue
        rows.append(list(map(str.strip, cells)))
        lines.append(line_no)
    if header is None:
        raise InputError(path, None, "empty file; expected a header row such as 'time,qx,qy,qz,qw'")
    if not rows:
        raise InputError(path, header_line, "no keyframe rows after the header")
    for cells, line in zip(rows, lines, strict=True):
        if len(cells) != len(header):
            raise InputError(
                path, line, f"row has {len(cells)} cells, expected {len(header)} like the header"
            )
    flat = list(chain.from_iterable(rows))
    return _Table(path, header, flat, lines, header_line, directives)


def _parse_directive(body: str, path: str, line: int, out: dict[str, tuple[str, int]]) -> None:
    for item in body.split(","):
        item = item.strip()
        if not item:
            continue
        key, sep, value = item.partition("=")
        value = value.strip().upper()
        if not sep or value not in INTERPOLATIONS or "." not in key:
            raise InputError(
                path,
                line,
                f"interpolation comment item {item!r}; "
                "expected Target.path=LINEAR|STEP|CUBICSPLINE",
            )
        out[key.strip()] = (value, line)


def _parse_number(cell: str, path: str, line: int, column: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise InputError(
            path, line, f"column '{column}': expected a number, got {cell!r}"
        ) from None
    if "_" in cell or not math.isfinite(value):
        code = None if "_" in cell else "VALUE_NOT_FINITE"
        raise InputError(
            path, line, f"column '{column}': expected a finite number, got {cell!r}", code=code
        )
    return value


# -- building -----------------------------------------------------------------------------
class _Builder:
    def __init__(
        self, table: _Table, options: CsvOptions, budget: limits.KeyBudget | None = None
    ) -> None:
        self.t = table
        self.path = table.path
        self.options = options
        #: Keys densification may add (quatanim.limits); the file's keys are added in clips().
        self.budget = budget if budget is not None else limits.KeyBudget(table.path)
        #: (animation, target, path) -> CSV line of each key (before densification).
        self.key_lines: dict[tuple[str, str, str], list[int]] = {}
        #: (animation, target) -> quaternion keys as written in the file (before sign fixing).
        self.raw_quats: dict[tuple[str, str], np.ndarray] = {}
        #: (target, line, degrees from gimbal lock) for every Euler key.
        self.gimbal: list[tuple[str, int, float]] = []
        try:
            self.seq = convert.resolve_euler_seq(options.order)
        except ValueError as exc:
            raise InputError(self.path, None, f"--order {options.order!r}: {exc}") from None
        self._layout()

    def _fail(self, line: int | None, message: str, code: str | None = None) -> InputError:
        where = line if line is not None else self.t.header_line
        return InputError(self.path, where, message, code=code)

    def _layout(self) -> None:
        header = self.t.header
        seen: dict[str, int] = {}
        for i, name in enumerate(header):
            if not name:
                raise self._fail(None, f"column {i + 1} has an empty name")
            if name in seen:
                raise self._fail(None, f"column '{name}' appears twice")
            seen[name] = i
        if "time" in seen and "frame" in seen:
            raise self._fail(None, "both 'time' and 'frame' columns; expected only one")
        if "time" in seen:
            self.time_kind = "time"
        elif "frame" in seen:
            self.time_kind = "frame"
            if self.options.fps is None:
                raise self._fail(
                    None, "column 'frame' needs a frame rate (--fps / --input-fps) to give seconds"
                )
        else:
            raise self._fail(None, "no 'time' or 'frame' column; expected one of them")
        self.time_col = seen[self.time_kind]
        self.target_col = seen.get("target")
        self.anim_col = seen.get("animation")
        self.interp_col = seen.get("interpolation")
        default = self.options.target or os.path.splitext(os.path.basename(self.path))[0] or "node"
        targets: dict[str, _Target] = {}
        for i, name in enumerate(header):
            if name in META_COLUMNS:
                continue
            prefix, _, base = name.rpartition(".")
            plain = base.removeprefix("in_").removeprefix("out_")
            if plain not in _CHANNEL_COLUMNS and not _WEIGHT_RE.fullmatch(plain):
                raise self._fail(None, f"unknown column '{name}'; expected {EXPECTED_COLUMNS}")
            if prefix and self.target_col is not None:
                raise self._fail(
                    None,
                    f"column '{name}' has a target prefix but the file also "
                    "has a 'target' column; expected one or the other",
                )
            key = prefix or default
            entry = targets.setdefault(key, _Target(key, f"{prefix}." if prefix else ""))
            entry.columns[base] = i
        if not targets:
            raise self._fail(
                None, "no channel columns; expected rotation, tx,ty,tz, sx,sy,sz or w0.."
            )
        for target in targets.values():
            target.groups = self._groups_of(target)
        self.targets = list(targets.values())

    def _groups_of(self, target: _Target) -> list[_Group]:
        cols = target.columns
        label = f"target '{target.name}': "
        groups: list[_Group] = []
        rotation_kind: str | None = None
        plain = {c for c in cols if not c.startswith(("in_", "out_"))}
        m3 = set(ROTATION_GROUPS["matrix3"])
        for kind, members in ROTATION_GROUPS.items():
            present = plain.intersection(members)
            if not present:
                continue
            if (
                kind == "matrix3"
                and present - m3 == set()
                and plain & (set(ROTATION_GROUPS["matrix4"]) - m3)
            ):
                continue  # it is a 4x4; handled below
            if kind == "matrix4" and not present - m3:
                continue  # only m00..m22: a 3x3
            self._check_complete(label, members, plain)
            if rotation_kind is not None:
                raise self._fail(
                    None,
                    f"{label}two rotation representations ({rotation_kind} "
                    f"and {kind}); expected one",
                )
            rotation_kind = kind
            groups.append(_Group(kind, members, [cols[m] for m in members]))
        for kind, members in OTHER_GROUPS.items():
            if plain.intersection(members):
                self._check_complete(label, members, plain)
                groups.append(_Group(kind, members, [cols[m] for m in members]))
        weights = sorted((c for c in plain if _WEIGHT_RE.fullmatch(c)), key=lambda c: int(c[1:]))
        if weights:
            expected = tuple(f"w{i}" for i in range(len(weights)))
            if tuple(weights) != expected:
                missing = sorted(set(expected) - set(weights), key=lambda c: int(c[1:]))
                raise self._fail(
                    None,
                    f"{label}weight columns must be w0..w{len(weights) - 1}: "
                    f"missing '{missing[0] if missing else weights[-1]}'",
                )
            groups.append(_Group("weights", expected, [cols[m] for m in expected]))
        claimed = {m for g in groups for m in g.members}
        for group in groups:
            tangent_cols = [f"{side}_{m}" for side in ("in", "out") for m in group.members]
            given = [c for c in tangent_cols if c in cols]
            if not given:
                continue
            if group.kind not in CUBIC_GROUPS:
                raise self._fail(
                    None,
                    f"{label}tangent column '{target.prefix}{given[0]}': "
                    "CUBICSPLINE tangents need quaternion, translation, scale or "
                    "weight columns",
                )
            self._check_complete(label, tuple(tangent_cols), set(cols))
            group.in_columns = [cols[f"in_{m}"] for m in group.members]
            group.out_columns = [cols[f"out_{m}"] for m in group.members]
            claimed.update(tangent_cols)
        for c in cols:
            if c not in claimed and c.removeprefix("in_").removeprefix("out_") not in claimed:
                raise self._fail(
                    None,
                    f"{label}tangent column '{target.prefix}{c}' has no matching value columns",
                )
        return groups

    def _check_complete(self, label: str, members: tuple[str, ...], present: set[str]) -> None:
        missing = [m for m in members if m not in present]
        if missing:
            shown = ",".join(members) if len(members) <= 9 else f"{members[0]}..{members[-1]}"
            raise self._fail(
                None,
                f"{label}columns {shown} incomplete: missing {', '.join(repr(m) for m in missing)}",
            )

    # -- rows → tracks ----------------------------------------------------------------------
    def clips(self) -> list[Clip]:
        t = self.t
        n = t.nrows
        everything = range(n)
        stem = os.path.splitext(os.path.basename(self.path))[0]
        anims = t.column(self.anim_col, everything) if self.anim_col is not None else None
        names = t.column(self.target_col, everything) if self.target_col is not None else None
        # The first empty name, in row order (the animation before the target on a row).
        bad_anim = anims.index("") if anims is not None and "" in anims else n
        bad_name = names.index("") if names is not None and "" in names else n
        if bad_anim < n and bad_anim <= bad_name:
            raise self._fail(t.lines[bad_anim], "column 'animation': empty; expected a name")
        if bad_name < n:
            raise self._fail(t.lines[bad_name], "column 'target': empty; expected a node name")
        # Rows grouped by (animation, target), in order of first appearance, run by run.
        change = np.zeros(n, dtype=bool)
        change[0] = True
        for col in (anims, names):
            if col is not None and n > 1:
                change[1:] |= np.fromiter(map(ne, col[1:], col[:-1]), dtype=bool, count=n - 1)
        starts = np.flatnonzero(change).tolist()
        order: dict[str, None] = {}
        keys: dict[tuple[str, str], list[int]] = {}  # (animation, target) -> row indices
        for start, end in zip(starts, [*starts[1:], n], strict=True):
            anim = anims[start] if anims is not None else stem
            order.setdefault(anim, None)
            if names is not None:
                keys.setdefault((anim, names[start]), []).extend(range(start, end))
            else:
                for target in self.targets:
                    keys.setdefault((anim, target.name), []).extend(range(start, end))
        template = self.targets[0]
        by_name = {tg.name: tg for tg in self.targets}
        # The file's keys (at most: a row may leave a group empty) size its key budget.
        self.budget.add_input(
            sum(len(ids) * len(by_name.get(k[1], template).groups) for k, ids in keys.items())
        )
        clips = []
        for anim in order:
            notes: list[str] = []
            tracks: list[Track] = []
            for (a, name), row_ids in keys.items():
                if a != anim:
                    continue
                target = by_name.get(name) or _Target(name, "", template.columns, template.groups)
                for group in target.groups:
                    tracks.extend(self._tracks(anim, target, group, row_ids, notes))
            if not tracks:
                continue
            clips.append(Clip(name=anim, tracks=tracks, notes=notes))
        if not clips:
            raise self._fail(None, "no keys in any channel")
        return clips

    def _interpolation(self, target: _Target, group: _Group, row_ids: list[int]) -> str:
        path = "rotation" if group.kind in ROTATION_GROUPS else _PATH_OF_KIND[group.kind]
        found: str | None = None
        if self.interp_col is not None:
            given = {v.upper() or "LINEAR" for v in set(self.t.column(self.interp_col, row_ids))}
            if len(given) == 1 and not given.isdisjoint(INTERPOLATIONS):
                found = given.pop()
            else:
                found = self._interpolation_rows(target, path, row_ids)
        directive = self.t.directives.get(f"{target.name}.{path}")
        if directive is not None:
            if found is not None and found != directive[0]:
                raise self._fail(
                    directive[1],
                    f"{target.name}.{path}: comment says "
                    f"{directive[0]} but the interpolation column says {found}",
                )
            found = directive[0]
        found = found or "LINEAR"
        if found == "CUBICSPLINE" and group.in_columns is None:
            raise self._fail(
                None,
                f"target '{target.name}' {path} is CUBICSPLINE; expected "
                f"tangent columns in_{group.members[0]}.. and out_{group.members[0]}..",
            )
        return found

    def _interpolation_rows(self, target: _Target, path: str, row_ids: list[int]) -> str | None:
        """The interpolation column of a channel, row by row: raises at the first bad row."""
        assert self.interp_col is not None
        found: str | None = None
        for i in row_ids:
            cell = self.t.row(i)[self.interp_col]
            value = cell.upper() or "LINEAR"
            if value not in INTERPOLATIONS:
                raise self._fail(
                    self.t.lines[i],
                    f"column 'interpolation': expected LINEAR, STEP or CUBICSPLINE, got {cell!r}",
                )
            if found is not None and value != found:
                raise self._fail(
                    self.t.lines[i],
                    f"target '{target.name}' {path}: "
                    f"interpolation changes from {found} to {value}; expected "
                    "one interpolation per channel",
                )
            found = value
        return found

    def _filled(self, columns: list[int], row_ids: list[int]) -> np.ndarray | None:
        """(rows, columns) bool: which cells are non-empty; None when all of them are."""
        cells = [self.t.column(c, row_ids) for c in columns]
        if not any("" in col for col in cells):
            return None
        n = len(row_ids)
        return np.stack([np.fromiter(map(bool, col), dtype=bool, count=n) for col in cells], 1)

    def _tracks(
        self, anim: str, target: _Target, group: _Group, row_ids: list[int], notes: list[str]
    ) -> list[Track]:
        t = self.t
        if group.kind == "weights":
            group = self._weights_width(target, group, row_ids)
        filled = self._filled(group.columns, row_ids)
        if filled is None:
            rows = row_ids
        else:
            some = filled.any(axis=1)
            partial = np.flatnonzero(some & ~filled.all(axis=1))
            if partial.size:
                k = int(partial[0])
                name = target.prefix + group.members[int(np.argmin(filled[k]))]
                shown = (
                    ",".join(group.members)
                    if len(group.members) <= 9
                    else (f"{group.members[0]}..{group.members[-1]}")
                )
                raise self._fail(
                    t.lines[row_ids[k]],
                    f"column {name!r} is empty while others of "
                    f"{target.prefix}{shown} are set; expected all or none",
                )
            rows = np.asarray(row_ids, dtype=np.int64)[some].tolist()
        if not rows:
            return []
        interpolation = self._interpolation(target, group, rows)
        lines = t.take_lines(rows)
        path_name = "rotation" if group.kind in ROTATION_GROUPS else _PATH_OF_KIND[group.kind]
        self.key_lines[(anim, target.name, path_name)] = lines
        times = self._times(rows, target.name)
        values = self._numbers(rows, group.columns, group.members, target.prefix)
        label = target.name
        if interpolation == "CUBICSPLINE":
            assert group.in_columns is not None and group.out_columns is not None
            a = self._numbers(
                rows, group.in_columns, [f"in_{m}" for m in group.members], target.prefix
            )
            b = self._numbers(
                rows, group.out_columns, [f"out_{m}" for m in group.members], target.prefix
            )
            cubic = np.stack([a, values, b], axis=1)
            if group.kind == "quaternion":
                self._check_nonzero(values, lines, target.prefix)
            return [Track(target.name, path_name, times, cubic, interpolation)]
        if group.kind in _PATH_OF_KIND:
            return [Track(target.name, _PATH_OF_KIND[group.kind], times, values, interpolation)]
        if group.kind == "matrix4":
            quats, trans = self._matrices(values, lines, four=True, label=label, notes=notes)
            tracks = [self._rotation(target.name, times, quats, interpolation, label, notes)]
            if not any(g.kind == "translation" for g in target.groups):
                # The 4x4's translation is the channel unless tx,ty,tz are given too.
                tracks.append(Track(target.name, "translation", times, trans, interpolation))
            return tracks
        if group.kind == "matrix3":
            quats, _ = self._matrices(values, lines, four=False, label=label, notes=notes)
            return [self._rotation(target.name, times, quats, interpolation, label, notes)]
        if group.kind == "quaternion":
            norms = self._check_nonzero(values, lines, target.prefix)
            self.raw_quats[(anim, target.name)] = values
            worst = float(np.max(np.abs(norms - 1.0)))
            if worst > 1e-3:
                notes.append(f"{label}: normalized quaternions (largest | |q| - 1 | = {worst:.3g})")
            return [
                self._rotation(
                    target.name, times, values / norms[:, None], interpolation, label, notes
                )
            ]
        return [self._angles(target, group.kind, times, values, lines, interpolation, notes)]

    def _weights_width(self, target: _Target, group: _Group, row_ids: list[int]) -> _Group:
        """Weights columns are shared by targets with different morph target counts: a
        target's keys fill w0..w(k-1) and leave the rest empty, with one k per channel."""
        filled = self._filled(group.columns, row_ids)
        m = len(group.columns)
        if filled is None:
            width = m if row_ids else 0
        else:
            # k per row: one past the last filled cell (0 for an empty row).
            counts = np.where(filled.any(axis=1), m - np.argmax(filled[:, ::-1], axis=1), 0)
            keyed = np.flatnonzero(counts)
            width = int(counts[keyed[0]]) if keyed.size else 0
            other = keyed[counts[keyed] != width]
            if other.size:
                k = int(other[0])
                raise self._fail(
                    self.t.lines[row_ids[k]],
                    f"target '{target.name}' has {int(counts[k])} weights here "
                    f"but {width} before; expected the same count on every key",
                )
        if not width or width == len(group.members):
            return group
        return _Group(
            "weights",
            group.members[:width],
            group.columns[:width],
            group.in_columns[:width] if group.in_columns else None,
            group.out_columns[:width] if group.out_columns else None,
        )

    def _times(self, rows: list[int], target: str) -> np.ndarray:
        out = self._bulk_numbers(self.t.column(self.time_col, rows))
        fps = self.options.fps
        if out is not None and self.time_kind == "frame":
            assert fps is not None
            # Python divides a float by an int or float as numpy does, but raises on zero.
            exact = type(fps) is float or (type(fps) is int and abs(fps) <= 2**53)
            out = out / fps if exact and fps != 0 else None
        if out is None or out.size and (out[0] < 0 or np.any(out[1:] <= out[:-1])):
            out = self._times_rows(rows, target)  # raises for the first bad key
        k = limits.first_beyond_float32(out)
        if k is not None:
            raise self._fail(
                self.t.lines[rows[k]],
                f"column '{self.time_kind}': time {float(out[k])!r} s is outside the times "
                f"glTF can store (up to {limits.FLOAT32_MAX:.8g} s, float32); expected a "
                "smaller time",
                "VALUE_NOT_FINITE",
            )
        k = float32_collision(out)
        if k is not None:
            raise self._fail(
                self.t.lines[rows[k]],
                f"time {float(out[k])!r} s is the same as the "
                f"previous key's {float(out[k - 1])!r} s once rounded to float32 as glTF stores it "
                f"(target '{target}'); expected keys further apart",
                "TIME_DUPLICATE_FLOAT32",
            )
        return out

    def _times_rows(self, rows: list[int], target: str) -> np.ndarray:
        """The key times, parsed and checked cell by cell."""
        t = self.t
        out = np.empty(len(rows))
        for k, i in enumerate(rows):
            cell = t.row(i)[self.time_col]
            value = _parse_number(cell, self.path, t.lines[i], self.time_kind)
            if self.time_kind == "frame":
                assert self.options.fps is not None
                value /= self.options.fps
            if value < 0:
                raise self._fail(
                    t.lines[i],
                    f"column '{self.time_kind}': negative time {cell}; expected >= 0",
                    "TIME_NEGATIVE",
                )
            if k and value <= out[k - 1]:
                raise self._fail(
                    t.lines[i],
                    f"time {value:g} s is not after the previous key's "
                    f"{out[k - 1]:g} s (target '{target}'); expected strictly "
                    "increasing times",
                    "TIME_NOT_INCREASING",
                )
            out[k] = value
        return out

    def _bulk_numbers(self, cells: Sequence[str]) -> np.ndarray | None:
        """`_parse_number` of every cell, or None if any of them would raise."""
        try:
            values = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
        except (ValueError, OverflowError):
            return None
        if self.t.underscores and "_" in "".join(cells):
            return None
        if not np.isfinite(values).all():
            return None
        return values

    def _numbers(
        self, rows: list[int], columns: list[int], names: list[str] | tuple[str, ...], prefix: str
    ) -> np.ndarray:
        out = np.empty((len(rows), len(columns)))
        for j, c in enumerate(columns):
            values = self._bulk_numbers(self.t.column(c, rows))
            if values is None:
                return self._numbers_rows(rows, columns, names, prefix)  # raises
            out[:, j] = values
        return out

    def _numbers_rows(
        self, rows: list[int], columns: list[int], names: list[str] | tuple[str, ...], prefix: str
    ) -> np.ndarray:
        """`_numbers` cell by cell, row by row: raises for the first bad cell."""
        t = self.t
        out = np.empty((len(rows), len(columns)))
        for k, i in enumerate(rows):
            cells = t.row(i)
            for j, (c, name) in enumerate(zip(columns, names, strict=True)):
                out[k, j] = _parse_number(cells[c], self.path, t.lines[i], prefix + name)
        return out

    def _check_nonzero(self, values: np.ndarray, lines: list[int], prefix: str) -> np.ndarray:
        norms = _row_norms(values)
        bad = np.flatnonzero(norms < 1e-12)
        if bad.size:
            raise self._fail(
                lines[int(bad[0])],
                f"{prefix}qx,qy,qz,qw is the zero quaternion; expected a rotation (nonzero)",
                "QUAT_ZERO",
            )
        return norms

    @staticmethod
    def _rotation(
        target: str,
        times: np.ndarray,
        quats: np.ndarray,
        interpolation: str,
        label: str,
        notes: list[str],
    ) -> Track:
        fixed, flipped = quat.fix_signs(quats)
        if flipped:
            notes.append(f"{label}: fixed {flipped} sign flips (shortest arc between keys)")
        return Track(target, "rotation", times, fixed, interpolation)

    def _angles(
        self,
        target: _Target,
        kind: str,
        times: np.ndarray,
        values: np.ndarray,
        lines: list[int],
        interpolation: str,
        notes: list[str],
    ) -> Track:
        """Euler, heading-pitch-roll and axis-angle keys → quaternions (densified first)."""
        radians = self.options.radians
        if kind == "axis-angle":
            axes = values[:, :3]
            axis_norm = _row_norms(axes)
            angles = values[:, 3] if radians else np.radians(values[:, 3])
            bad = np.flatnonzero((axis_norm < 1e-12) & (angles != 0))
            if bad.size:
                raise self._fail(
                    lines[int(bad[0])],
                    f"{target.prefix}ax,ay,az is the zero vector "
                    "with a nonzero angle; expected an axis",
                )
            safe = np.where(axis_norm[:, None] < 1e-12, [[1.0, 0.0, 0.0]], axes)
            # Rotation vectors: linear interpolation between them keeps a fixed axis.
            params = safe / _row_norms(safe)[:, None] * angles[:, None]
            seq = ""
        elif kind == "hpr":
            params = values if radians else np.radians(values)
            seq = "ZXY"
        else:
            params = values if radians else np.radians(values)
            seq = self.seq
            if kind == "euler":
                if len(set(seq.lower())) != 3:
                    raise self._fail(
                        None,
                        f"--order {self.options.order!r} repeats an axis; "
                        "rx,ry,rz need three different axes (use e1,e2,e3 columns "
                        "for proper Euler sequences)",
                    )
                # rx,ry,rz are angles about x, y, z: reorder them into the sequence's order.
                params = params[:, ["xyz".index(a) for a in seq.lower()]]
        if kind != "axis-angle":
            self._record_gimbal(target.name, seq, params, lines)
        added = 0
        if self.options.densify and interpolation == "LINEAR" and len(times) > 1:
            times, params, added = self._densify(target, kind, seq, times, params, lines)
        quats = (
            convert.quat_from_rotvec(params)
            if kind == "axis-angle"
            else (convert.quat_from_euler(params, seq))
        )
        if added:
            notes.append(
                f"{target.name}: added {added} keys where consecutive keys were 180° or "
                "more apart (densified in angle space so the keyed spin is kept)"
            )
        return self._rotation(target.name, times, quats, interpolation, target.name, notes)

    def _densify(
        self,
        target: _Target,
        kind: str,
        seq: str,
        times: np.ndarray,
        params: np.ndarray,
        lines: list[int],
    ) -> tuple[np.ndarray, np.ndarray, int]:
        """`densify_angles`, within `quatanim.limits` (per key interval, and the file's key
        budget, which this takes from) and with key times float32 can still tell apart."""
        pieces = densify_pieces(params)
        added = float(np.sum(pieces - 1.0))
        if not added:
            return times, params, 0

        def column(i: int) -> str:
            """The column whose step dominates key interval i."""
            if kind == "axis-angle":
                return f"column '{target.prefix}angle'"
            members = ROTATION_GROUPS[kind]
            if kind == "euler":  # params are in the sequence's order
                members = tuple(f"r{a}" for a in seq.lower())
            with np.errstate(over="ignore"):
                j = int(np.argmax(np.abs(params[i + 1] - params[i])))
            return f"column '{target.prefix}{members[j]}'"

        instead = "use `convert --no-densify` to join the keys by the shortest arc instead"
        over = np.flatnonzero(~(pieces <= limits.MAX_INTERVAL_KEYS))
        if over.size:
            i = int(over[0])
            with np.errstate(over="ignore"):
                step = float(np.abs(params[i + 1] - params[i]).sum())
            radians = self.options.radians
            if not math.isfinite(step):
                shown = f"more than {sys.float_info.max:.6g}"
            else:
                shown = f"{step if radians else math.degrees(step):.6g}"
            shown += " rad" if radians else "°"
            turns = limits.MAX_INTERVAL_KEYS * DENSIFY_PIECE_DEG / 360
            limits.check_count(
                float(pieces[i]),
                limits.MAX_INTERVAL_KEYS,
                path=self.path,
                where=lines[i + 1],
                what=f"{column(i)}: the step of {shown} from line {lines[i]}, densified "
                f"into pieces of at most {DENSIFY_PIECE_DEG:g}°,",
                limit_text=f"{limits.interval_limit_text()} (a spin of {turns:,.0f} turns)",
                instead=instead,
            )
        budget = self.budget
        where: int | None = None
        what = f"densifying target '{target.name}'"
        if budget.used + added > budget.limit:
            # Name the key interval where the file's budget runs out.
            i = int(np.argmax(budget.used + np.cumsum(pieces - 1.0) > budget.limit))
            where = lines[i + 1]
            what = f"{column(i)}: {what} (up to the step from line {lines[i]})"
        budget.take(added, where=where, what=what, instead=instead)
        new_t, new_p, n_added = densify_angles(times, params, pieces)
        k = float32_collision(new_t)
        if k is not None:
            ends = np.cumsum(pieces)  # index in new_t of each interval's end key
            i = int(np.searchsorted(ends, k))
            raise self._fail(
                lines[i + 1],
                f"{column(i)}: densifying the step from line {lines[i]} into "
                f"{int(pieces[i]):,} pieces puts keys {(times[i + 1] - times[i]) / pieces[i]:.3g} "
                f"s apart, closer than float32 (as glTF stores times) can tell apart near "
                f"{float(new_t[k]):.6g} s; {instead}",
            )
        return new_t, new_p, n_added

    def _record_gimbal(self, target: str, seq: str, params: np.ndarray, lines: list[int]) -> None:
        """Distance (degrees) of each key's middle angle from the sequence's gimbal lock:
        ±90° for Tait-Bryan sequences (xyz...), 0° and 180° for proper ones (zxz...)."""
        middle = np.degrees(np.abs(np.asarray(params)[:, 1])) % 360.0
        middle = np.minimum(middle, 360.0 - middle)  # fold into [0, 180]
        if seq[0].lower() == seq[2].lower():
            distance = np.minimum(middle, 180.0 - middle)
        else:
            distance = np.abs(90.0 - middle)
        self.gimbal.extend(zip([target] * len(lines), lines, distance.tolist(), strict=True))

    def _matrices(
        self, flat: np.ndarray, lines: list[int], *, four: bool, label: str, notes: list[str]
    ) -> tuple[np.ndarray, np.ndarray]:
        n = flat.shape[0]
        if four:
            m4 = flat.reshape(n, 4, 4)
            bottom = m4[:, 3, :]
            bad = np.flatnonzero(np.max(np.abs(bottom - [0.0, 0.0, 0.0, 1.0]), axis=1) > 1e-6)
            if bad.size:
                row = ",".join(f"{v:g}" for v in bottom[bad[0]])
                raise self._fail(
                    lines[int(bad[0])], f"m30..m33 is {row}; expected 0,0,0,1 (an affine transform)"
                )
            m3, trans = m4[:, :3, :3], m4[:, :3, 3].copy()
        else:
            m3, trans = flat.reshape(n, 3, 3), np.zeros((n, 3))
        try:
            nearest = convert.nearest_rotation(m3)
        except convert.MatrixError as exc:
            bad_line = lines[int(exc.index[0])] if exc.index else lines[0]
            raise self._fail(bad_line, f"{exc}; expected a rotation matrix") from None
        residual = np.asarray(nearest.residual).reshape(-1)
        worst = int(np.argmax(residual))
        tol = self.options.matrix_tolerance
        if residual[worst] > tol:
            raise self._fail(
                lines[worst],
                f"matrix is not orthonormal (‖MᵀM − I‖ = "
                f"{residual[worst]:.3g} > {tol:g}); expected a rotation matrix "
                "(raise --matrix-tolerance to project it)",
            )
        if residual[worst] > 1e-9:
            angle = float(np.degrees(np.max(nearest.correction_angle)))
            notes.append(
                f"{label}: projected matrices to the nearest rotation (largest residual "
                f"{residual[worst]:.3g} at line {lines[worst]}, largest correction "
                f"{angle:.3g}°)"
            )
        return convert.quat_from_matrix(nearest.matrix), trans


def _row_norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row, also for components so large that their squares
    overflow (1e200): those rows are scaled by their largest component first."""
    with np.errstate(over="ignore"):
        norms = np.linalg.norm(a, axis=1)
    big = ~np.isfinite(norms)
    if big.any():
        scale = np.max(np.abs(a[big]), axis=1)
        norms[big] = scale * np.linalg.norm(a[big] / scale[:, None], axis=1)
    return norms


def densify_pieces(params: np.ndarray) -> np.ndarray:
    """Pieces each key interval is split into by `densify_angles`, as float64: 1 where the
    angle-space path (sum of |Δangle|) is under DENSIFY_THRESHOLD_DEG, else
    ceil(path / DENSIFY_PIECE_DEG). Computed in float, so huge angles give huge (or
    infinite) counts rather than wrapped integers: check them before densifying."""
    with np.errstate(over="ignore", invalid="ignore"):
        steps = np.abs(np.diff(params, axis=0)).sum(axis=1)
        return np.where(
            steps >= math.radians(DENSIFY_THRESHOLD_DEG),
            np.ceil(steps / math.radians(DENSIFY_PIECE_DEG)),
            1.0,
        )


def densify_angles(
    times: np.ndarray, params: np.ndarray, pieces: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, int]:
    """Subdivide key intervals whose angle-space path is 180° or longer.

    Parameters
    ----------
    times : ndarray, shape (n,)
        Key times, seconds.
    params : ndarray, shape (n, 3)
        Euler angles or rotation vectors, radians.
    pieces : ndarray, shape (n - 1,), optional
        `densify_pieces(params)`, when the caller has it (and has checked it).

    Returns
    -------
    times, params, added
        The densified keys (original keys kept bit-exact) and how many were added.

    Raises
    ------
    ValueError
        When an interval would take more than `quatanim.limits.MAX_INTERVAL_KEYS` pieces
        (the CSV reader reports that as an `InputError` with its line before calling this).

    Notes
    -----
    The linear path between two keys in angle space turns at most sum |Δangle|, so pieces
    of at most DENSIFY_PIECE_DEG (90°) each turn less than 180°: slerp between consecutive
    keys then follows the direction the author keyed (0 → 270 → 540 stays one way round).
    """
    if pieces is None:
        pieces = densify_pieces(params)
    if not np.all(pieces <= limits.MAX_INTERVAL_KEYS):
        raise ValueError(
            f"a key interval would be densified into more than {limits.interval_limit_text()}"
        )
    counts = pieces.astype(np.int64)
    if np.all(counts == 1):
        return times, params, 0
    # Key j = 1..m of interval i (m pieces) sits at u = j / m along it; its last key is the
    # interval's end key, copied exactly.
    ends = np.cumsum(counts)
    interval = np.repeat(np.arange(counts.size), counts)
    j = np.arange(1, int(ends[-1]) + 1) - np.repeat(ends - counts, counts)
    u = j / counts[interval].astype(np.float64)
    seg_t = times[interval] + u * (times[interval + 1] - times[interval])
    seg_p = params[interval] + u[:, None] * (params[interval + 1] - params[interval])
    seg_t[ends - 1], seg_p[ends - 1] = times[1:], params[1:]
    new_t = np.concatenate([times[:1], seg_t])
    return new_t, np.concatenate([params[:1], seg_p]), int(new_t.shape[0] - times.shape[0])
