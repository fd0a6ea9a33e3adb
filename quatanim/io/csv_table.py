"""CSV keyframe files, step 1: text → a table of cells (no meaning attached yet).

Handles what real files hold: a UTF-8 BOM, CRLF line ends, ``#`` comment lines (among them
the wide format's ``# interpolation: Target.path=STEP`` directives), blank lines, quoted
cells. Every row must have as many cells as the header; each keeps its physical line
number for messages. Files without quotes are split at C speed (`tokenize_plain`); the
rest go through the csv module (`tokenize_csv`), with identical results.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import chain, repeat
from operator import itemgetter
from typing import TypeVar

import numpy as np

from quatanim.errors import InputError
from quatanim.model import INTERPOLATIONS

_T = TypeVar("_T")


@dataclass
class Table:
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
        return take(self.cells, ids, len(self.header), c)

    def take_lines(self, ids: Sequence[int]) -> list[int]:
        return list(take(self.lines, ids, 1, 0))


def take(seq: Sequence[_T], ids: Sequence[int], stride: int, offset: int) -> Sequence[_T]:
    """``[seq[i * stride + offset] for i in ids]`` for increasing `ids`, at C speed."""
    n = len(ids)
    if n == 0:
        return []
    first, last = ids[0], ids[-1]
    if last - first == n - 1:  # contiguous (ids strictly increase)
        return seq[first * stride + offset : last * stride + offset + 1 : stride]
    flat = (np.asarray(ids, dtype=np.int64) * stride + offset).tolist()
    return itemgetter(*flat)(seq)


_DIRECTIVE_RE = re.compile(r"#\s*interpolation\s*:(.*)$", re.IGNORECASE)


def tokenize(raw: bytes, path: str) -> Table:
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
    directives: dict[str, tuple[str, int]] = {}
    if '"' in text:
        # Comment lines are no records: a quote in one must not open a cell that runs over
        # the rows after it (and a file whose only quotes are in comments stays plain).
        text = _blank_comments(text, path, directives)
    table = tokenize_plain(text, path)
    if table is None:
        table = tokenize_csv(text, path)
    table.directives.update(directives)
    return _without_trailing_empty_columns(table)


def _without_trailing_empty_columns(table: Table) -> Table:
    """`table` without the unnamed columns at its end whose cells are all empty (every line
    ending with a comma, as some spreadsheets write them)."""
    width = table.width
    keep = width
    while keep > 1 and not table.header[keep - 1]:
        keep -= 1
    if keep == width:
        return table
    if any(table.cells[i * width + c] for i in range(table.nrows) for c in range(keep, width)):
        return table  # (a column with values but no name: the layout says so)
    cells = [cell for i, cell in enumerate(table.cells) if i % width < keep]
    return dataclasses.replace(table, header=table.header[:keep], cells=cells)


def _blank_comments(text: str, path: str, directives: dict[str, tuple[str, int]]) -> str:
    """`text` with every line whose first non-blank character is '#' emptied (line numbers
    kept), the directives among them parsed into `directives`."""
    lines = text.split("\n")
    for i, line in enumerate(lines):
        if line.lstrip().startswith("#"):
            match = _DIRECTIVE_RE.match(line.strip())
            if match:
                _parse_directive(match.group(1), path, i + 1, directives)
            lines[i] = "\r" if line.endswith("\r") else ""
    return "\n".join(lines)


#: The characters `str.strip` removes (those whose ``str.isspace()``), as one string.
WHITESPACE = (
    "\t\n\x0b\x0c\r\x1c\x1d\x1e\x1f \x85\xa0\u1680\u2000\u2001\u2002\u2003\u2004\u2005"
    "\u2006\u2007\u2008\u2009\u200a\u2028\u2029\u202f\u205f\u3000"
)
#: A line starting with one of these may be blank, a comment or a row with an empty first
#: cell: it is looked at cell by cell. Any other line is a row.
_SPECIAL_FIRST = "#," + WHITESPACE
_ASCII_WHITESPACE = [c for c in WHITESPACE if c.isascii() and c != "\n"]
_ANY_WHITESPACE_RE = re.compile(r"\s")


def tokenize_plain(text: str, path: str) -> Table | None:
    """`tokenize_csv` for text without quotes (then a record is a line and a cell is what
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
    return Table(path, header, cells, line_nos, header_at + 1, directives, underscores)


def tokenize_csv(text: str, path: str) -> Table:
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
    return Table(path, header, flat, lines, header_line, directives)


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


def parse_number(cell: str, path: str, line: int, column: str) -> float:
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
