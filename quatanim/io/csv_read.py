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

The work is split by concern: `quatanim.io.csv_table` (text → cells),
`quatanim.io.csv_layout` (what the columns mean), `quatanim.io.csv_rotations` (a rotation
group's numbers → quaternions); this module turns rows into tracks. Rotation keys come out
as the file gives them (quaternion columns are not normalized or sign-fixed here: those are
operations, `quatanim.ops`); key times follow `quatanim.checks.time_problems`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from operator import ne

import numpy as np

from quatanim import checks, convert, limits
from quatanim.errors import InputError, OptionError
from quatanim.io.csv_layout import (
    PATH_OF_KIND,
    Group,
    Layout,
    Target,
    path_of,
    read_layout,
)
from quatanim.io.csv_rotations import (
    DEFAULT_MATRIX_TOLERANCE,
    RowError,
    angles_to_quaternions,
    matrices_to_quaternions,
    quaternions,
)
from quatanim.io.csv_table import Table, parse_number, tokenize
from quatanim.model import INTERPOLATIONS, Clip, Track


@dataclass(frozen=True)
class CsvOptions:
    """How to interpret a keyframe CSV (see the module docstring for the format).

    `order`: Euler sequence or preset (see `quatanim.convert.resolve_euler_seq`);
    `radians`: angles are radians, not degrees; `fps`: frames per second of a ``frame``
    column; `target`: node name for a file without target column or prefixes (default: the
    file name); `matrix_tolerance`: largest ‖MᵀM − I‖ still projected to a rotation;
    `densify`: add keys between Euler / axis-angle keys 180° or more apart.
    """

    order: str = "xyz"
    radians: bool = False
    fps: float | None = None
    target: str | None = None
    matrix_tolerance: float = DEFAULT_MATRIX_TOLERANCE
    densify: bool = True

    def __post_init__(self) -> None:
        try:
            convert.resolve_euler_seq(self.order)
        except ValueError as exc:
            raise OptionError(f"--order {self.order!r}: {exc}") from None
        if self.fps is not None and not self.fps > 0:
            raise OptionError(f"--input-fps {self.fps!r}: expected a frame rate > 0")
        if not self.matrix_tolerance >= 0:
            raise OptionError(f"--matrix-tolerance {self.matrix_tolerance!r}: expected >= 0")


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
    return parse_csv(_read_bytes(spath), spath, options or CsvOptions(), budget=budget)


def _read_bytes(path: str) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except OSError as exc:
        raise InputError(path, None, f"cannot read file: {exc.strerror}") from exc


def parse_csv(
    raw: bytes, path: str, options: CsvOptions, *, budget: limits.KeyBudget | None = None
) -> list[Clip]:
    """Parse CSV bytes (the body of `read_csv`); `path` names the file in messages."""
    return _Builder(tokenize(raw, path), options, budget).clips()


@dataclass
class CsvDetails:
    """What `quatanim validate` needs beyond the clips: the line of every key (keyed by
    (animation, target, path)) and the distance of every Euler key from gimbal lock
    ((target, line, degrees))."""

    key_lines: dict[tuple[str, str, str], list[int]]
    gimbal: list[tuple[str, int, float]]


def read_csv_with_details(path: str, options: CsvOptions) -> tuple[list[Clip], CsvDetails]:
    """`read_csv`, plus key lines and gimbal distances (see `CsvDetails`)."""
    builder = _Builder(tokenize(_read_bytes(path), path), options)
    clips = builder.clips()
    return clips, CsvDetails(builder.key_lines, builder.gimbal)


# -- rows → tracks ------------------------------------------------------------------------
class _Builder:
    def __init__(
        self, table: Table, options: CsvOptions, budget: limits.KeyBudget | None = None
    ) -> None:
        self.t = table
        self.path = table.path
        self.options = options
        #: Keys densification may add (quatanim.limits); the file's keys are added in clips().
        self.budget = budget if budget is not None else limits.KeyBudget(table.path)
        #: (animation, target, path) -> CSV line of each key (before densification).
        self.key_lines: dict[tuple[str, str, str], list[int]] = {}
        #: (target, line, degrees from gimbal lock) for every Euler key.
        self.gimbal: list[tuple[str, int, float]] = []
        self.seq = convert.resolve_euler_seq(options.order)
        self.layout: Layout = read_layout(
            table, has_fps=options.fps is not None, default_target=options.target
        )
        self.targets = self.layout.targets
        self.time_kind = self.layout.time_kind
        self.time_col = self.layout.time_col
        self.target_col = self.layout.target_col
        self.anim_col = self.layout.anim_col
        self.interp_col = self.layout.interp_col

    def _fail(self, line: int | None, message: str, code: str | None = None) -> InputError:
        where = line if line is not None else self.t.header_line
        return InputError(self.path, where, message, code=code)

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
                target = by_name.get(name) or Target(name, "", template.columns, template.groups)
                for group in target.groups:
                    tracks.extend(self._tracks(anim, target, group, row_ids, notes))
            if not tracks:
                continue
            clips.append(Clip(name=anim, tracks=tracks, notes=notes))
        if not clips:
            raise self._fail(None, "no keys in any channel")
        return clips

    def _interpolation(self, target: Target, group: Group, row_ids: list[int]) -> str:
        path = path_of(group.kind)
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

    def _interpolation_rows(self, target: Target, path: str, row_ids: list[int]) -> str | None:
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
        self, anim: str, target: Target, group: Group, row_ids: list[int], notes: list[str]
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
        path_name = path_of(group.kind)
        self.key_lines[(anim, target.name, path_name)] = lines
        times = self._times(rows, target.name)
        values = self._numbers(rows, group.columns, group.members, target.prefix)
        try:
            return self._decode(target, group, times, values, lines, interpolation, rows, notes)
        except RowError as exc:
            line = lines[exc.key] if exc.key is not None else None
            raise self._fail(line, exc.message, exc.code) from None

    def _decode(
        self,
        target: Target,
        group: Group,
        times: np.ndarray,
        values: np.ndarray,
        lines: list[int],
        interpolation: str,
        rows: list[int],
        notes: list[str],
    ) -> list[Track]:
        """One group's numbers (n, members) at `times` → its tracks."""
        name, prefix = target.name, target.prefix
        path_name = path_of(group.kind)
        if interpolation == "CUBICSPLINE":
            assert group.in_columns is not None and group.out_columns is not None
            a_names = [f"in_{m}" for m in group.members]
            b_names = [f"out_{m}" for m in group.members]
            a = self._numbers(rows, group.in_columns, a_names, prefix)
            b = self._numbers(rows, group.out_columns, b_names, prefix)
            for numbers, names in ((values, group.members), (a, a_names), (b, b_names)):
                self._check_float32(rows, numbers, names, prefix)
            if group.kind == "quaternion":
                quaternions(values, prefix)
            return [Track(name, path_name, times, np.stack([a, values, b], axis=1), interpolation)]
        if group.kind in PATH_OF_KIND:
            self._check_float32(rows, values, group.members, prefix)
            return [Track(name, path_name, times, values, interpolation)]
        if group.kind == "quaternion":
            return [Track(name, "rotation", times, quaternions(values, prefix), interpolation)]
        if group.kind in ("matrix3", "matrix4"):
            four = group.kind == "matrix4"
            if four:  # its translation is stored as it is
                moved = [group.members.index(m) for m in ("m03", "m13", "m23")]
                self._check_float32(
                    rows, values[:, moved], [group.members[i] for i in moved], prefix
                )
            decoded = matrices_to_quaternions(
                values,
                four=four,
                tolerance=self.options.matrix_tolerance,
                label=name,
                lines=lines,
            )
            notes.extend(decoded.notes)
            tracks = [Track(name, "rotation", times, decoded.quats, interpolation)]
            if four and not any(g.kind == "translation" for g in target.groups):
                # The 4x4's translation is the channel unless tx,ty,tz are given too.
                assert decoded.translation is not None
                tracks.append(Track(name, "translation", times, decoded.translation, interpolation))
            if decoded.scale is not None and not any(g.kind == "scale" for g in target.groups):
                # (and its scale, likewise)
                tracks.append(Track(name, "scale", times, decoded.scale, interpolation))
            return tracks
        decoded = angles_to_quaternions(
            group.kind,
            times,
            values,
            seq=self.seq,
            order=self.options.order,
            radians=self.options.radians,
            densify=self.options.densify,
            interpolation=interpolation,
            prefix=prefix,
            target=name,
            budget=self.budget,
            lines=lines,
        )
        if decoded.gimbal is not None:
            distances = decoded.gimbal.tolist()
            self.gimbal.extend(zip([name] * len(lines), lines, distances, strict=True))
        if decoded.added:
            notes.append(
                f"{name}: added {decoded.added} keys where consecutive keys were 180° or "
                "more apart (densified in angle space so the keyed spin is kept; angles "
                "that wrap at 360° rather than spin, as Unity's eulerAngles do, read as "
                "written with --no-densify)"
            )
        return [Track(name, "rotation", decoded.times, decoded.quats, interpolation)]

    def _check_float32(
        self, rows: list[int], numbers: np.ndarray, names: Sequence[str], prefix: str
    ) -> None:
        """Numbers glTF stores as they are (translation, scale, weights, CUBICSPLINE values
        and tangents) must fit float32: beyond it they were written as infinity (numpy's
        'overflow encountered in cast' warning, and a file the validator rejects)."""
        k = limits.first_beyond_float32(numbers)
        if k is None:
            return
        j = int(np.flatnonzero(~(np.abs(numbers[k]) <= limits.FLOAT32_MAX))[0])
        raise self._fail(
            self.t.lines[rows[k]],
            f"column '{prefix}{names[j]}': {float(numbers[k, j])!r} is outside the values glTF "
            f"can store (up to {limits.FLOAT32_MAX:.8g} in size, float32); expected a "
            "smaller number",
            "VALUE_NOT_FINITE",
        )

    def _weights_width(self, target: Target, group: Group, row_ids: list[int]) -> Group:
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
        return Group(
            "weights",
            group.members[:width],
            group.columns[:width],
            group.in_columns[:width] if group.in_columns else None,
            group.out_columns[:width] if group.out_columns else None,
        )

    def _times(self, rows: list[int], target: str) -> np.ndarray:
        """The key times of `rows` in seconds, checked by `checks.time_problems`."""
        out = self._bulk_numbers(self.t.column(self.time_col, rows))
        fps = self.options.fps
        if out is not None and self.time_kind == "frame":
            assert fps is not None
            # Python divides a float by an int or float as numpy does, but raises on zero.
            exact = type(fps) is float or (type(fps) is int and abs(fps) <= 2**53)
            out = out / fps if exact and fps != 0 else None
        if out is None:
            out = self._times_rows(rows)  # raises for the first cell that is no number
        problem = checks.first_error(checks.time_problems(out))
        if problem is None:
            return out
        assert problem.key is not None
        k = problem.key
        line = self.t.lines[rows[k]]
        if problem.code == "VALUE_NOT_FINITE":  # beyond float32 (cells are finite)
            message = (
                f"column '{self.time_kind}': time {float(out[k])!r} s is outside the times "
                f"glTF can store (up to {checks.FLOAT32_MAX:.8g} s, float32); expected a "
                "smaller time"
            )
        elif problem.code == "TIME_NEGATIVE":
            cell = self.t.row(rows[k])[self.time_col]
            message = f"column '{self.time_kind}': negative time {cell}; expected >= 0"
        elif problem.code == "TIME_NOT_INCREASING":
            message = (
                f"time {out[k]:g} s is not after the previous key's {out[k - 1]:g} s "
                f"(target '{target}'); expected strictly increasing times"
            )
        else:
            message = (
                f"time {float(out[k])!r} s is the same as the "
                f"previous key's {float(out[k - 1])!r} s once rounded to float32 as glTF "
                f"stores it (target '{target}'); expected keys further apart"
            )
        raise self._fail(line, message, problem.code)

    def _times_rows(self, rows: list[int]) -> np.ndarray:
        """The key times, parsed cell by cell: raises at the first cell that is no number."""
        t = self.t
        out = np.empty(len(rows))
        for k, i in enumerate(rows):
            cell = t.row(i)[self.time_col]
            value = parse_number(cell, self.path, t.lines[i], self.time_kind)
            if self.time_kind == "frame":
                assert self.options.fps is not None
                value /= self.options.fps
            out[k] = value
        return out

    def _bulk_numbers(self, cells: Sequence[str]) -> np.ndarray | None:
        """`parse_number` of every cell, or None if any of them would raise."""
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
                out[k, j] = parse_number(cells[c], self.path, t.lines[i], prefix + name)
        return out

