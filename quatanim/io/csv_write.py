"""`Clip`s → keyframe CSV, in the format `quatanim.io.csv_read` reads back.

Long format (default): ``time,animation,target,interpolation`` then the channel columns; one
row per animation, target, interpolation and key time, each channel's cells filled where it
has a key. Wide format (``wide=True``): one row per animation and key time, every channel
column prefixed with its target (``Hips.qx``), interpolations other than LINEAR declared in
``# interpolation:`` comment lines. CUBICSPLINE channels add ``in_``/``out_`` tangent
columns. Numbers are written as the shortest decimal that reads back to the same float32
(glTF data) or float64 (other sources).
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from itertools import repeat
from typing import Any

import numpy as np

from quatanim import convert
from quatanim.io.atomic import write_files_atomically
from quatanim.model import Clip, Track

QUAT = ("qx", "qy", "qz", "qw")
COLUMNS_OF_PATH = {"translation": ("tx", "ty", "tz"), "scale": ("sx", "sy", "sz")}


@dataclass(frozen=True)
class CsvWriteOptions:
    """`rotation` "quaternion" (default) or "euler" (degrees, sequence `order`); `wide`."""

    wide: bool = False
    rotation: str = "quaternion"
    order: str = "xyz"


def clip_label(clip: Clip) -> str:
    """The animation column: the clip's name, or ``#<index>`` for an unnamed animation."""
    return clip.label


def _fmt32(v: float) -> str:
    s = str(np.float32(v))
    return s[:-2] if s.endswith(".0") else s


def _fmt64(v: float) -> str:
    s = repr(float(v))
    return s[:-2] if s.endswith(".0") else s


def _channel_columns(track: Track, euler_seq: str | None) -> tuple[str, ...]:
    if track.path == "rotation":
        if euler_seq is not None and track.interpolation != "CUBICSPLINE":
            return ("rx", "ry", "rz") if len(set(euler_seq.lower())) == 3 else ("e1", "e2", "e3")
        return QUAT
    if track.path == "weights":
        return tuple(f"w{i}" for i in range(track.width))
    return COLUMNS_OF_PATH[track.path]


def _channel_values(track: Track, euler_seq: str | None) -> tuple[np.ndarray, Any]:
    """Key values as written (n, k) and tangents (in, out) or None."""
    if track.interpolation == "CUBICSPLINE":
        return track.values[:, 1, :], (track.values[:, 0, :], track.values[:, 2, :])
    if track.path == "rotation" and euler_seq is not None:
        angles = np.degrees(continuous_euler(track.values, euler_seq))
        if len(set(euler_seq.lower())) == 3:
            # rx,ry,rz are the angles about x, y, z whatever the sequence order.
            order = [euler_seq.lower().index(a) for a in "xyz"]
            angles = angles[:, order]
        return angles, None
    return track.values, None


def continuous_euler(quats: np.ndarray, seq: str) -> np.ndarray:
    """Euler angles (radians, seq order) for a track, kept continuous from key to key.

    Each rotation has two Euler solutions, (a, b, c) and (a + π, π − b, c + π) for
    Tait-Bryan sequences ((a + π, −b, c + π) for proper ones), each up to 2π per angle.
    Per key, the one nearest the previous key's angles is chosen (the first key takes the
    principal solution), so linear interpolation of the written angles follows the motion
    instead of jumping at ±180°.

    Vectorized: the choice at key i depends only on the choice at key i − 1, so the
    choices are a composition of maps {0, 1} → {0, 1}, evaluated by a prefix scan
    (log2(n) numpy passes); the 2π shifts are then a cumulative sum.
    """
    angles = convert.euler_from_quat(quats, seq).angles
    n = angles.shape[0]
    if n == 0:
        return angles.copy()
    proper = seq[0].lower() == seq[2].lower()
    alt = angles + np.array([np.pi, 0.0, np.pi])
    alt[:, 1] = -angles[:, 1] if proper else np.pi - angles[:, 1]
    cand = np.stack([angles, alt], axis=1)  # (n, 2, 3)
    two_pi = 2 * np.pi

    def step(cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        # |Δ| per angle after the best 2π shift of `cur` towards `prev`
        shifted = cur + two_pi * np.round((prev - cur) / two_pi)
        return np.abs(shifted - prev).sum(axis=-1)

    # nxt[i, p]: the solution key i takes when key i - 1 took solution p (ties: the first).
    prev = cand[:-1]  # (n-1, 2, 3)
    cost0 = step(cand[1:, None, 0, :], prev)  # (n-1, 2): candidate 0 against prev 0/1
    cost1 = step(cand[1:, None, 1, :], prev)
    nxt = np.concatenate(
        [np.zeros((1, 2), dtype=np.intp), (cost1 < cost0).astype(np.intp)], axis=0
    )
    nxt[0] = 0  # the first key: the principal solution, whatever "came before"
    # Prefix composition: state[i] = nxt[i](nxt[i-1](... nxt[0](0))).
    maps = nxt.copy()
    shift = 1
    while shift < n:
        composed = np.take_along_axis(maps[shift:], maps[:-shift], axis=1)
        maps[shift:] = composed
        shift *= 2
    state = maps[:, 0]
    chosen = cand[np.arange(n), state]  # (n, 3)
    # 2π shifts: each key moved to the copy nearest the previous (shifted) key.
    k = np.zeros((n, 3))
    if n > 1:
        k[1:] = np.round((chosen[:-1] - chosen[1:]) / two_pi)
    return chosen + two_pi * np.cumsum(k, axis=0)


def clips_to_csv(clips: list[Clip], options: CsvWriteOptions, *, float32: bool) -> str:
    """The CSV text for `clips` (see the module docstring)."""
    fmt = _fmt32 if float32 else _fmt64
    euler_seq = convert.resolve_euler_seq(options.order) if options.rotation == "euler" else None
    # Column set: union over tracks, in a fixed order.
    has: dict[str, None] = {}
    for clip in clips:
        for track in clip.tracks:
            for col in _channel_columns(track, euler_seq):
                has.setdefault(col, None)
    canonical = ["rx", "ry", "rz", "e1", "e2", "e3", *QUAT, "tx", "ty", "tz", "sx", "sy", "sz"]
    weights = sorted((c for c in has if c.startswith("w")), key=lambda c: int(c[1:]))
    value_cols = [c for c in canonical if c in has] + weights
    cubic_cols = {
        c
        for clip in clips
        for t in clip.tracks
        if t.interpolation == "CUBICSPLINE"
        for c in _channel_columns(t, euler_seq)
    }
    tangent_cols = [f"in_{c}" for c in value_cols if c in cubic_cols] + [
        f"out_{c}" for c in value_cols if c in cubic_cols
    ]
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    out.write(
        "# quatanim keyframes: times in seconds; "
        + (
            "rotations as quaternions x,y,z,w\n"
            if euler_seq is None
            else f"rotations as Euler degrees, order {options.order} (read back with "
            f"--order {options.order} --no-densify)\n"
        )
    )
    if options.wide:
        _write_wide(writer, out, clips, value_cols, tangent_cols, euler_seq, fmt)
    else:
        _write_long(writer, out, clips, value_cols, tangent_cols, euler_seq, fmt)
    return out.getvalue()


def _write_long(
    writer: Any,
    out: io.StringIO,
    clips: list[Clip],
    value_cols: list[str],
    tangent_cols: list[str],
    euler_seq: str | None,
    fmt: Any,
) -> None:
    header = ["time", "animation", "target", "interpolation", *value_cols, *tangent_cols]
    index = {c: i for i, c in enumerate(header)}
    writer.writerow(header)
    for clip in clips:
        text = _long_text(clip, header, index, euler_seq, fmt)
        if text is not None:
            out.write(text)
            continue
        rows: dict[tuple[str, str, float], list[str]] = {}
        targets = clip.targets
        for track in clip.tracks:
            cols = _channel_columns(track, euler_seq)
            values, tangents = _channel_values(track, euler_seq)
            for k, t in enumerate(track.times):
                key = (track.target, track.interpolation, float(t))
                row = rows.get(key)
                if row is None:
                    row = [""] * len(header)
                    row[0], row[1], row[2], row[3] = (
                        fmt(t),
                        clip_label(clip),
                        track.target,
                        track.interpolation,
                    )
                    rows[key] = row
                for j, c in enumerate(cols):
                    row[index[c]] = fmt(values[k, j])
                    if tangents is not None:
                        row[index[f"in_{c}"]] = fmt(tangents[0][k, j])
                        row[index[f"out_{c}"]] = fmt(tangents[1][k, j])
        order = {name: i for i, name in enumerate(targets)}
        for key in sorted(rows, key=lambda k: (order[k[0]], k[2], k[1])):
            writer.writerow(rows[key])


def _write_wide(
    writer: Any,
    out: io.StringIO,
    clips: list[Clip],
    value_cols: list[str],
    tangent_cols: list[str],
    euler_seq: str | None,
    fmt: Any,
) -> None:
    targets: dict[str, None] = {}
    for clip in clips:
        for name in clip.targets:
            targets.setdefault(name, None)
    per_target: dict[str, list[str]] = {name: [] for name in targets}
    special: dict[str, str] = {}
    for clip in clips:
        for track in clip.tracks:
            cols = _channel_columns(track, euler_seq)
            extra = (
                [f"{side}_{c}" for side in ("in", "out") for c in cols]
                if (track.interpolation == "CUBICSPLINE")
                else []
            )
            for c in (*cols, *extra):
                if c not in per_target[track.target]:
                    per_target[track.target].append(c)
            if track.interpolation != "LINEAR":
                special[f"{track.target}.{track.path}"] = track.interpolation
    order = {c: i for i, c in enumerate([*value_cols, *tangent_cols])}
    header: list[str] = ["time", "animation"]
    for name, names in per_target.items():
        header += [f"{name}.{c}" for c in sorted(names, key=order.__getitem__)]
    if special:
        out.write("# interpolation: " + ", ".join(f"{k}={v}" for k, v in special.items()) + "\n")
    index = {c: i for i, c in enumerate(header)}
    writer.writerow(header)
    for clip in clips:
        text = _wide_text(clip, header, index, euler_seq, fmt)
        if text is not None:
            out.write(text)
            continue
        rows: dict[float, list[str]] = {}
        for track in clip.tracks:
            cols = _channel_columns(track, euler_seq)
            values, tangents = _channel_values(track, euler_seq)
            for k, t in enumerate(track.times):
                row = rows.get(float(t))
                if row is None:
                    row = [""] * len(header)
                    row[0], row[1] = fmt(t), clip_label(clip)
                    rows[float(t)] = row
                for j, c in enumerate(cols):
                    row[index[f"{track.target}.{c}"]] = fmt(values[k, j])
                    if tangents is not None:
                        row[index[f"{track.target}.in_{c}"]] = fmt(tangents[0][k, j])
                        row[index[f"{track.target}.out_{c}"]] = fmt(tangents[1][k, j])
        for t in sorted(rows):
            writer.writerow(rows[t])


# -- fast paths -----------------------------------------------------------------------------
# The writers above build one row per key with `fmt` on every value. The functions below
# give the same text column by column: each value formatted exactly as `fmt` does, each
# text cell exactly as `csv.writer` writes it. They decline (None) whatever they do not
# reproduce exactly; the row-by-row code then writes it.


def _fmt32_array(values: np.ndarray) -> list[str]:
    """`_fmt32` of every value of a 1-D array."""
    return list(map(str.removesuffix, map(str, values.astype(np.float32)), repeat(".0")))


def _fmt64_array(values: np.ndarray) -> list[str]:
    """`_fmt64` of every value of a 1-D array."""
    return list(map(str.removesuffix, map(repr, values.astype(np.float64).tolist()), repeat(".0")))


_ARRAY_FORMATS: dict[Any, Any] = {_fmt32: _fmt32_array, _fmt64: _fmt64_array}
_FLOATS = (np.dtype(np.float32), np.dtype(np.float64))


def _csv_cell(value: object) -> str:
    """`value` as `csv.writer` writes it in a row (quoted if it must be)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([value, "x"])
    text = buf.getvalue()
    assert text.endswith(",x\n")
    return text[:-3]


def _plain_tracks(tracks: list[Track]) -> bool:
    """True when every track has float keys at strictly increasing times, no -0.0 time
    (equal to 0.0 but written differently) and one value per time."""
    for track in tracks:
        times, values = track.times, track.values
        if not isinstance(times, np.ndarray) or not isinstance(values, np.ndarray):
            return False
        if times.ndim != 1 or times.dtype not in _FLOATS or values.dtype not in _FLOATS:
            return False
        if values.ndim != (3 if track.interpolation == "CUBICSPLINE" else 2):
            return False
        if values.shape[0] != times.shape[0]:
            return False
        if np.isnan(times).any() or np.any(np.signbit(times) & (times == 0)):
            return False
        if times.shape[0] > 1 and not np.all(times[1:] > times[:-1]):
            return False
    return True


def _key_times(tracks: list[Track]) -> np.ndarray:
    """The distinct key times of `tracks`, increasing (float64)."""
    first = tracks[0].times
    if all(np.array_equal(tr.times, first) for tr in tracks[1:]):
        return first.astype(np.float64)
    return np.unique(np.concatenate([tr.times.astype(np.float64) for tr in tracks]))


def _fill(
    cells: np.ndarray,
    times: np.ndarray,
    track: Track,
    columns: list[int],
    tangent_columns: list[tuple[int, int]] | None,
    euler_seq: str | None,
    vfmt: Any,
) -> None:
    """Put the track's formatted values into rows `times` of `cells`, like the row code."""
    values, tangents = _channel_values(track, euler_seq)
    if values.shape[0] != track.times.shape[0]:
        raise _Decline
    same = times.shape == track.times.shape and np.array_equal(times, track.times)
    rows: Any = slice(None) if same else np.searchsorted(times, track.times)
    for j, col in enumerate(columns):
        cells[rows, col] = vfmt(values[:, j])
        if tangents is not None:
            assert tangent_columns is not None
            cells[rows, tangent_columns[j][0]] = vfmt(tangents[0][:, j])
            cells[rows, tangent_columns[j][1]] = vfmt(tangents[1][:, j])


class _Decline(Exception):
    """A fast path cannot write this exactly."""


def _lines(cells: np.ndarray) -> str:
    if not cells.shape[0]:
        return ""
    return "\n".join(map(",".join, cells.tolist())) + "\n"


def _time_texts(tracks: list[Track], vfmt: Any) -> tuple[np.ndarray, np.ndarray]:
    """All distinct key times of a clip and their formatted text (each formatted once)."""
    times = np.unique(np.concatenate([tr.times.astype(np.float64) for tr in tracks]))
    return times, np.array(vfmt(times), dtype=object)


def _long_text(
    clip: Clip, header: list[str], index: dict[str, int], euler_seq: str | None, fmt: Any
) -> str | None:
    """The rows `_write_long` writes for `clip`, or None (see above)."""
    vfmt = _ARRAY_FORMATS.get(fmt)
    if vfmt is None or not clip.tracks or not _plain_tracks(clip.tracks):
        return None
    all_times, time_text = _time_texts(clip.tracks, vfmt)
    label = _csv_cell(clip_label(clip))
    groups: dict[tuple[str, str], list[Track]] = {}
    for track in clip.tracks:
        groups.setdefault((track.target, track.interpolation), []).append(track)
    blocks: dict[str, list[tuple[np.ndarray, str, np.ndarray]]] = {}
    try:
        for (target, interpolation), tracks in groups.items():
            times = _key_times(tracks)
            cells = np.full((times.shape[0], len(header)), "", dtype=object)
            cells[:, 0] = time_text[np.searchsorted(all_times, times)]
            cells[:, 1] = label
            cells[:, 2] = _csv_cell(target)
            cells[:, 3] = _csv_cell(interpolation)
            for track in tracks:
                cols = _channel_columns(track, euler_seq)
                tangent_cols = (
                    [(index[f"in_{c}"], index[f"out_{c}"]) for c in cols]
                    if track.interpolation == "CUBICSPLINE"
                    else None
                )
                _fill(cells, times, track, [index[c] for c in cols], tangent_cols, euler_seq, vfmt)
            blocks.setdefault(target, []).append((times, interpolation, cells))
    except _Decline:
        return None
    order = {name: i for i, name in enumerate(clip.targets)}
    parts = []
    for target in sorted(blocks, key=order.__getitem__):
        found = blocks[target]
        if len(found) == 1:
            parts.append(_lines(found[0][2]))
            continue
        # Rows of one target in (time, interpolation) order.
        rank = {name: r for r, name in enumerate(sorted({f[1] for f in found}))}
        times = np.concatenate([f[0] for f in found])
        ranks = np.concatenate([np.full(f[0].shape[0], rank[f[1]]) for f in found])
        cells = np.concatenate([f[2] for f in found])
        parts.append(_lines(cells[np.lexsort((ranks, times))]))
    return "".join(parts)


def _wide_text(
    clip: Clip, header: list[str], index: dict[str, int], euler_seq: str | None, fmt: Any
) -> str | None:
    """The rows `_write_wide` writes for `clip`, or None (see above)."""
    vfmt = _ARRAY_FORMATS.get(fmt)
    if vfmt is None or not clip.tracks or not _plain_tracks(clip.tracks):
        return None
    times, time_text = _time_texts(clip.tracks, vfmt)
    cells = np.full((times.shape[0], len(header)), "", dtype=object)
    cells[:, 0] = time_text
    cells[:, 1] = _csv_cell(clip_label(clip))
    try:
        for track in clip.tracks:
            cols = _channel_columns(track, euler_seq)
            name = track.target
            tangent_cols = (
                [(index[f"{name}.in_{c}"], index[f"{name}.out_{c}"]) for c in cols]
                if track.interpolation == "CUBICSPLINE"
                else None
            )
            columns = [index[f"{name}.{c}"] for c in cols]
            _fill(cells, times, track, columns, tangent_cols, euler_seq, vfmt)
    except _Decline:
        return None
    return _lines(cells)


def write_csv(
    clips: list[Clip], path: str, doc: object, options: CsvWriteOptions | None
) -> list[str]:
    """Write `clips` to `path` atomically; `doc` is the glTF they came from (or None)."""
    text = clips_to_csv(clips, options or CsvWriteOptions(), float32=doc is not None)
    write_files_atomically([(path, text.encode("utf-8"))])
    return [path]
