"""The CSV reader's and writer's fast paths give exactly what their row-by-row paths give:
the same tables, the same values bit for bit, the same errors (line, message, code), the
same text byte for byte."""

from __future__ import annotations

import random

import numpy as np
import pytest

from quatanim.errors import InputError
from quatanim.io import csv_read, csv_table, csv_write
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips
from quatanim.model import Clip, Track

from .conftest import ASSETS, SAMPLES

BASE = (
    "# interpolation: B.rotation=STEP\n"
    "time,animation,target,interpolation,qx,qy,qz,qw,tx,ty,tz\n"
    "0,run,A,LINEAR,0,0,0,1,1,2,3\n"
    "0.5,run,A,LINEAR,0,0.7071068,0,0.7071068,,,\n"
    "1,run,A,,0,1,0,0,1,2,4\n"
    "0,run,B,STEP,0,0,0,1,,,\n"
    "0.25,run,B,STEP,0.5,0.5,0.5,0.5,,,\n"
    "0,walk,A,LINEAR,0,0,0,1,0,0,0\n"
    "0.125,walk,A,LINEAR,0,0,1,0,0,0,1\n"
)
CELLS = [
    "abc", "nan", "inf", "-inf", "1_0", "", " ", "1e999", "0x10", "\u0663", " 1.5 ", "+1",
    ".5", "-0", "\u00a01", '"2"', '"1,5"', "1 5", "\t3", "-1", "#", "e", "1" * 30, '"a\nb"',
]  # fmt: skip
EXTRA_LINES = [
    "",
    " ",
    ",,,",
    " , ,\t",
    "# note",
    "  # indented",
    "#interpolation: A.x=BAD",
    "\u3000",
]


def _variants(seed: int, count: int) -> list[str]:
    rng = random.Random(seed)
    out = [BASE, BASE.replace("\n", "\r\n"), "\ufeff" + BASE, BASE.rstrip("\n"), ""]
    for _ in range(count):
        lines = BASE.rstrip("\n").split("\n")
        for _ in range(rng.randint(1, 3)):
            j = rng.randrange(2, len(lines))
            cells = lines[j].split(",")
            kind = rng.randrange(6)
            if kind <= 2:
                cells[rng.randrange(len(cells))] = rng.choice(CELLS)
            elif kind == 3:
                del cells[rng.randrange(len(cells))]
            elif kind == 4:
                lines.insert(rng.randrange(len(lines) + 1), rng.choice(EXTRA_LINES))
            else:
                lines[j], lines[j - 1] = lines[j - 1], lines[j]
            if kind != 4:
                lines[j] = ",".join(cells)
        out.append(rng.choice(["\n", "\n", "\r\n"]).join(lines) + rng.choice(["\n", "", "\r"]))
    return out


def _error(exc: InputError) -> tuple[object, ...]:
    return (type(exc), str(exc), exc.where, exc.code)


def _table(text: str, tokenize) -> object:
    try:
        t = tokenize(text, "v.csv")
    except InputError as exc:
        return _error(exc)
    if t is None:
        return None
    return (t.header, t.cells, t.lines, t.header_line, t.directives)


def _clips(raw: bytes, options: csv_read.CsvOptions) -> object:
    try:
        builder = csv_read._Builder(csv_table.tokenize(raw, "v.csv"), options)
        clips = builder.clips()
    except InputError as exc:
        return _error(exc)
    tracks = [
        (c.name, tuple(c.notes), t.target, t.path, t.interpolation)
        + (t.times.tobytes(), t.values.shape, t.values.tobytes())
        for c in clips
        for t in c.tracks
    ]
    return tracks, builder.key_lines, builder.gimbal


def test_whitespace_is_what_strip_removes():
    assert "".join(c for c in map(chr, range(0x110000)) if c.isspace()) == csv_table.WHITESPACE


@pytest.mark.parametrize("seed", range(4))
def test_plain_tokenizer_matches_the_csv_module(seed: int):
    for text in _variants(seed, 60):
        plain = _table(text, csv_table.tokenize_plain)
        if plain is not None:
            assert plain == _table(text, csv_table.tokenize_csv), repr(text)


def test_plain_tokenizer_leaves_quotes_and_lone_cr_to_the_csv_module():
    assert csv_table.tokenize_plain('time,qx\n"0",1\n', "v.csv") is None
    assert csv_table.tokenize_plain("time,qx\r0,1\n", "v.csv") is None
    long_cell = "time,qx,qy,qz,qw\n0,0,0,0," + "1" * 200_000 + "\n"
    assert csv_table.tokenize_plain(long_cell, "v.csv") is None


@pytest.mark.parametrize(
    "text",
    [
        'time,qx,qy,qz,qw\n# a,"b\n0,0,0,0,1\n1,0,0,0,1\n# "\n2,0,0,0,1\n',
        '# exported by tool,"v2 (beta\ntime,qx,qy,qz,qw\n0,0,0,0,1\n1,0,"0",0,1\n'
        '  # end of take "walk"\r\n2,0,0,0,1\n',
        '# a "note"\n# interpolation: t.rotation=STEP\ntime,t.qx,t.qy,t.qz,t.qw\n0,0,0,0,1\n',
    ],
)
def test_a_quote_in_a_comment_opens_no_cell(text: str):
    """Comment lines are no records: a quote in one opened a cell that swallowed the rows
    after it (keys lost in silence, or 'no keyframe rows'). Every row is read, with its
    line number, as the same file without the comments reads."""
    import re

    bare = re.sub(r"(?m)^[ \t]*#.*$", "", text)
    table = csv_table.tokenize(text.encode(), "c.csv")
    assert table.lines == _table_of(bare).lines
    assert table.cells == _table_of(bare).cells
    if "interpolation:" in text:
        assert table.directives == {"t.rotation": ("STEP", 2)}


def _table_of(text: str):
    return csv_table.tokenize(text.encode(), "c.csv")


@pytest.mark.parametrize("seed", range(4))
def test_bulk_numbers_match_cell_by_cell(monkeypatch: pytest.MonkeyPatch, seed: int):
    options = [csv_read.CsvOptions(), csv_read.CsvOptions(fps=24.0)]
    texts = _variants(seed, 60)
    texts += [t.replace("time,", "frame,", 1) for t in texts[:20]]
    fast = [_clips(t.encode(), o) for t in texts for o in options]
    monkeypatch.setattr(csv_read._Builder, "_bulk_numbers", lambda self, cells: None)
    monkeypatch.setattr(
        csv_read._Builder, "_interpolation_rows", csv_read._Builder._interpolation_rows
    )
    slow = [_clips(t.encode(), o) for t in texts for o in options]
    assert fast == slow


def test_samples_read_the_same_cell_by_cell(monkeypatch: pytest.MonkeyPatch):
    options = csv_read.CsvOptions(order="zxy", fps=24.0)
    raws = [p.read_bytes() for p in sorted(SAMPLES.glob("*.csv"))]
    fast = [_clips(raw, options) for raw in raws]
    monkeypatch.setattr(csv_read._Builder, "_bulk_numbers", lambda self, cells: None)
    assert fast == [_clips(raw, options) for raw in raws]


def _synthetic_clips(seed: int) -> list[list[Clip]]:
    rng = np.random.default_rng(seed)
    out = []
    for case in range(40):
        tracks = []
        for target in ("A", "B,c", 'q"t') if case % 3 == 0 else ("A", "B"):
            for path, width in (("rotation", 4), ("translation", 3), ("weights", 2)):
                interp = str(rng.choice(["LINEAR", "STEP", "CUBICSPLINE"]))
                n = int(rng.integers(0, 6))
                times = np.unique(rng.integers(0, 12, n) / 4.0)
                if case % 7 == 1:
                    times = np.array([-0.0, 0.5])
                if case % 7 == 2:
                    times = np.array([0.0, 0.5, 0.5])
                shape = (len(times), 3, width) if interp == "CUBICSPLINE" else (len(times), width)
                values = rng.standard_normal(shape) * rng.choice([1.0, 1e-6, 1e20])
                tracks.append(Track(target, path, times, values, interp))
        out.append([Clip("run" if case % 2 else None, tracks)])
    return out


def test_writer_fast_paths_match_row_by_row(monkeypatch: pytest.MonkeyPatch):
    sources = _synthetic_clips(0)
    for path in ("BoxAnimated/BoxAnimated.glb", "InterpolationTest/InterpolationTest.gltf"):
        sources.append(read_clips(load_gltf(str(ASSETS / path))))
    options = [
        csv_write.CsvWriteOptions(),
        csv_write.CsvWriteOptions(wide=True),
        csv_write.CsvWriteOptions(rotation="euler", order="zxy"),
    ]

    def texts() -> list[str]:
        return [
            csv_write.clips_to_csv(clips, o, float32=f32)
            for clips in sources
            for o in options
            for f32 in (True, False)
        ]

    fast = texts()
    monkeypatch.setattr(csv_write, "_long_text", lambda *args: None)
    monkeypatch.setattr(csv_write, "_wide_text", lambda *args: None)
    assert fast == texts()


def test_array_formats_match_the_scalar_ones():
    rng = np.random.default_rng(1)
    bits = rng.integers(0, 2**32, 20_000, dtype=np.uint64).astype(np.uint32)
    special = [0.0, -0.0, 1.0, -1.0, 0.1, 1e-5, 1e7, 1e16, 123456789.0, np.inf, -np.inf, np.nan]
    with np.errstate(invalid="ignore"):
        values = np.concatenate([bits.view(np.float32).astype(np.float64), special])
    values = np.concatenate([values, rng.standard_normal(5000) * 10.0 ** rng.integers(-9, 9, 5000)])
    with np.errstate(over="ignore"):
        assert csv_write._fmt32_array(values) == [csv_write._fmt32(v) for v in values]
    assert csv_write._fmt64_array(values) == [csv_write._fmt64(v) for v in values]


def test_text_cells_are_quoted_like_csv_writer():
    for value in ["a", "with,comma", 'q"', "new\nline", "cr\r", "", " x "]:
        clips = [Clip(value, [Track(value, "scale", np.array([0.0, 1.0]), np.ones((2, 3)))])]
        text = csv_write.clips_to_csv(clips, csv_write.CsvWriteOptions(), float32=False)
        lines = text.split("\n", 2)
        label = csv_write._csv_cell(csv_write.clip_label(clips[0]))
        name = csv_write._csv_cell(value)
        assert lines[2].startswith(f"0,{label},{name},LINEAR,1,1,1\n"), repr(text)
