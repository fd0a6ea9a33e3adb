"""CSV keyframe files, step 2: what the header's columns mean.

The header names the time column (``time`` or ``frame``), optional ``animation``,
``target`` and ``interpolation`` columns, and channel columns, either plain (one target) or
prefixed by a node name (``Hips.rx``, the wide format). Channel columns come in groups: one
rotation representation per target (Euler, heading-pitch-roll, quaternion, 3×3 or 4×4
matrix, axis-angle), translation, scale, morph weights ``w0..``, and CUBICSPLINE tangents
``in_<col>``/``out_<col>`` for groups whose values are glTF values. `read_layout` checks
that every group is complete and unambiguous and raises `InputError` at the header line.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field

from quatanim.errors import InputError
from quatanim.io.csv_table import Table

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

_CHANNEL_COLUMNS = {c for g in (*ROTATION_GROUPS.values(), *OTHER_GROUPS.values()) for c in g}
_WEIGHT_RE = re.compile(r"w(0|[1-9][0-9]*)")
EXPECTED_COLUMNS = (
    "time/frame, animation, target, interpolation, rx,ry,rz | e1,e2,e3 | heading,pitch,roll | "
    "qx,qy,qz,qw | m00..m22 | m00..m33 | ax,ay,az,angle, tx,ty,tz, sx,sy,sz, w0.., "
    "in_/out_ tangents (optionally prefixed 'Name.')"
)


#: The glTF path a non-rotation group animates.
PATH_OF_KIND = {"translation": "translation", "scale": "scale", "weights": "weights"}


def path_of(kind: str) -> str:
    """The glTF path a group of `kind` animates."""
    return "rotation" if kind in ROTATION_GROUPS else PATH_OF_KIND[kind]



@dataclass
class Group:
    """One channel group of one target: its kind and the header index of each member."""

    kind: str
    members: tuple[str, ...]
    columns: list[int]
    in_columns: list[int] | None = None
    out_columns: list[int] | None = None


@dataclass
class Target:
    name: str
    prefix: str  # "Hips." in wide files, "" otherwise
    columns: dict[str, int] = field(default_factory=dict)
    groups: list[Group] = field(default_factory=list)



@dataclass
class Layout:
    """What the header says: the time column and its kind (``time`` seconds or ``frame``
    numbers), the optional animation / target / interpolation columns (header indices or
    None) and the channel groups of every target, in header order."""

    time_kind: str
    time_col: int
    target_col: int | None
    anim_col: int | None
    interp_col: int | None
    targets: list[Target]


def _canonical(name: str) -> str:
    """A column name as the layout knows it: the meta and channel names in any case
    ('Time', 'QX', 'Hips.QX'; a target prefix keeps its case)."""
    if name.lower() in META_COLUMNS:
        return name.lower()
    prefix, dot, base = name.rpartition(".")
    lower = base.lower()
    plain = lower.removeprefix("in_").removeprefix("out_")
    if plain in _CHANNEL_COLUMNS or _WEIGHT_RE.fullmatch(plain):
        return prefix + dot + lower
    return name


def read_layout(table: Table, *, has_fps: bool, default_target: str | None) -> Layout:
    """The `Layout` of `table`'s header; `has_fps` says a frame rate was given (a ``frame``
    column needs one), `default_target` names the node of a file without target column or
    prefixes (default: the file name)."""
    return _LayoutReader(table, has_fps, default_target).layout


class _LayoutReader:
    def __init__(self, table: Table, has_fps: bool, default_target: str | None) -> None:
        self.t = table
        self.path = table.path
        self.has_fps = has_fps
        self.default_target = default_target
        self._layout()

    def _fail(self, line: int | None, message: str) -> InputError:
        return InputError(self.path, line if line is not None else self.t.header_line, message)

    def _layout(self) -> None:
        header = self.t.header = [_canonical(name) for name in self.t.header]
        if len(header) == 1:
            for sep, what in ((";", "semicolons"), ("\t", "tabs")):
                if sep in header[0]:
                    raise self._fail(
                        None, f"the header is separated by {what}; expected commas"
                    )
        seen: dict[str, int] = {}
        for i, name in enumerate(header):
            if not name:
                hint = " (an index column? write the file without it)" if i == 0 else ""
                raise self._fail(None, f"column {i + 1} has an empty name{hint}")
            if name in seen:
                raise self._fail(None, f"column '{name}' appears twice")
            seen[name] = i
        if "time" in seen and "frame" in seen:
            raise self._fail(None, "both 'time' and 'frame' columns; expected only one")
        if "time" in seen:
            self.time_kind = "time"
        elif "frame" in seen:
            self.time_kind = "frame"
            if not self.has_fps:
                raise self._fail(
                    None, "column 'frame' needs a frame rate (--fps / --input-fps) to give seconds"
                )
        else:
            raise self._fail(None, "no 'time' or 'frame' column; expected one of them")
        self.time_col = seen[self.time_kind]
        self.target_col = seen.get("target")
        self.anim_col = seen.get("animation")
        self.interp_col = seen.get("interpolation")
        stem = os.path.splitext(os.path.basename(self.path))[0]
        default = self.default_target or stem or "node"
        targets: dict[str, Target] = {}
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
            entry = targets.setdefault(key, Target(key, f"{prefix}." if prefix else ""))
            entry.columns[base] = i
        if not targets:
            raise self._fail(
                None, "no channel columns; expected rotation, tx,ty,tz, sx,sy,sz or w0.."
            )
        for target in targets.values():
            target.groups = self._groups_of(target)
        self.layout = Layout(
            self.time_kind,
            self.time_col,
            self.target_col,
            self.anim_col,
            self.interp_col,
            list(targets.values()),
        )

    def _groups_of(self, target: Target) -> list[Group]:
        cols = target.columns
        # (with a 'target' column the columns are every target's: no target to name)
        label = f"target '{target.name}': " if self.target_col is None else ""
        groups: list[Group] = []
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
                    f"{label or 'the columns give '}two rotation representations "
                    f"({rotation_kind} and {kind}); expected one",
                )
            rotation_kind = kind
            groups.append(Group(kind, members, [cols[m] for m in members]))
        for kind, members in OTHER_GROUPS.items():
            if plain.intersection(members):
                self._check_complete(label, members, plain)
                groups.append(Group(kind, members, [cols[m] for m in members]))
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
            groups.append(Group("weights", expected, [cols[m] for m in expected]))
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
