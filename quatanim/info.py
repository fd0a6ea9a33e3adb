"""`quatanim info`: what is in an animation file, at a glance (text) or for machines (JSON).

JSON schema (stable key order; numbers in seconds, degrees, degrees per second)::

    {
      "file": str, "format": "glb" | "gltf" | "csv",
      "animations": [
        {"index": int, "name": str | null, "duration": float, "start": float, "end": float,
         "channels": [
           {"channel": int | null,          # glTF channel index (null for CSV)
            "target": str,                 # node name, or "#<index>" for unnamed/duplicate
            "node": int | null,            # glTF node index
            "path": "rotation" | "translation" | "scale" | "weights",
            "interpolation": "LINEAR" | "STEP" | "CUBICSPLINE",
            "keys": int, "start": float, "end": float,
            "key_rate": float | null,      # keys per second ((keys - 1) / time span)
            "max_angular_speed": float | null,   # deg/s, rotations only
            "sign_flips": int | null,      # consecutive keys with dot < 0, rotations only
            "max_unit_deviation": float | null,  # max | |q| - 1 |, rotations only
            "steps_180": int | null}       # consecutive keys 180° or more apart (ambiguous)
         ]}
      ]
    }
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from quatanim import quat
from quatanim.model import Clip, Track

#: Consecutive keys at least this far apart (degrees) count as a 180° step: the direction a
#: player slerps is then decided by float noise (|dot| <= 8.7e-5).
STEP_180_DEG = 179.99


def channel_stats(track: Track) -> dict[str, Any]:
    """The per-channel figures of the JSON schema above (without channel/target/node)."""
    n = track.key_count
    span = float(track.times[-1] - track.times[0]) if n else 0.0
    stats: dict[str, Any] = {
        "path": track.path,
        "interpolation": track.interpolation,
        "keys": n,
        "start": float(track.times[0]),
        "end": float(track.times[-1]),
        "key_rate": (n - 1) / span if span > 0 else None,
        "max_angular_speed": None,
        "sign_flips": None,
        "max_unit_deviation": None,
        "steps_180": None,
    }
    if track.path == "rotation":
        keys = track.key_values
        stats["max_unit_deviation"] = float(np.max(np.abs(quat.norm(keys) - 1.0)))
        if n > 1:
            dots = quat.dot(keys[1:], keys[:-1]) / (quat.norm(keys[1:]) * quat.norm(keys[:-1]))
            stats["sign_flips"] = int(np.count_nonzero(dots < 0))
            steps = np.degrees(quat.angle_between(keys[1:], keys[:-1]))
            stats["steps_180"] = int(np.count_nonzero(steps >= STEP_180_DEG))
            stats["max_angular_speed"] = float(np.degrees(max_angular_speed(track)))
        else:
            stats["sign_flips"] = stats["steps_180"] = 0
            stats["max_angular_speed"] = 0.0
    return stats


def max_angular_speed(track: Track) -> float:
    """Largest angular speed (rad/s) of a rotation track as a glTF player plays it.

    LINEAR: slerp turns each segment at constant speed angle/Δt. STEP: 0 (it jumps).
    CUBICSPLINE: measured on a dense grid (64 samples per segment) of the spec's curve.
    """
    if track.interpolation == "STEP":
        return 0.0
    keys = track.key_values
    if track.interpolation == "LINEAR":
        angles = quat.angle_between(keys[:-1], keys[1:])
        return float(np.max(angles / np.diff(track.times)))
    from quatanim import interp

    u = np.linspace(0.0, 1.0, 65)
    t = (track.times[:-1, None] + np.diff(track.times)[:, None] * u).reshape(-1)
    q = interp.sample_track(track.times, track.values, track.interpolation, t, path="rotation")
    speeds = quat.angle_between(q[:-1], q[1:]) / np.maximum(np.diff(t), 1e-12)
    return float(np.max(np.where(np.diff(t) > 0, speeds, 0.0)))


def describe(path: str, clips: list[Clip]) -> dict[str, Any]:
    """The `info` document for `clips` read from `path` (see the module docstring)."""
    ext = os.path.splitext(path)[1].lower().lstrip(".")
    animations = []
    for index, clip in enumerate(clips):
        starts = [float(t.times[0]) for t in clip.tracks]
        ends = [float(t.times[-1]) for t in clip.tracks]
        channels = []
        for track in clip.tracks:
            entry: dict[str, Any] = {
                "channel": track.source.channel if track.source else None,
                "target": track.target,
                "node": track.node,
            }
            entry.update(channel_stats(track))
            channels.append(entry)
        animations.append(
            {
                "index": clip.source_index if clip.source_index is not None else index,
                "name": clip.name,
                "duration": (max(ends) - min(starts)) if channels else 0.0,
                "start": min(starts) if channels else 0.0,
                "end": max(ends) if channels else 0.0,
                "channels": channels,
            }
        )
    return {"file": path, "format": ext, "animations": animations}


def to_json(info: dict[str, Any]) -> str:
    return json.dumps(info, indent=2, ensure_ascii=False) + "\n"


def _num(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


_NUMERIC_COLUMNS = {3, 5, 6, 7, 8, 9}


def _table_line(cells: list[str], widths: list[int]) -> str:
    return "  ".join(
        c.rjust(w) if i in _NUMERIC_COLUMNS else c.ljust(w)
        for i, (c, w) in enumerate(zip(cells, widths, strict=True))
    ).rstrip()


def to_text(info: dict[str, Any]) -> str:
    """An aligned table per animation, for people."""
    out = [
        f"{info['file']}: {len(info['animations'])} animation"
        f"{'' if len(info['animations']) == 1 else 's'}"
    ]
    headers = [
        "target",
        "path",
        "interp",
        "keys",
        "time range s",
        "keys/s",
        "max deg/s",
        "flips",
        "max |q|-1",
        "180° steps",
    ]
    for anim in info["animations"]:
        name = anim["name"] if anim["name"] is not None else f"#{anim['index']}"
        out.append("")
        out.append(
            f"animation {anim['index']} {name!r}: {anim['duration']:.4g} s "
            f"({anim['start']:.4g}-{anim['end']:.4g}), {len(anim['channels'])} channels"
        )
        rows = []
        for ch in anim["channels"]:
            target = (
                ch["target"]
                if ch["node"] is None or ch["target"] == f"#{ch['node']}"
                else (f"{ch['target']} (#{ch['node']})")
            )
            rows.append(
                [
                    target,
                    ch["path"],
                    ch["interpolation"],
                    str(ch["keys"]),
                    f"{ch['start']:.4g}-{ch['end']:.4g}",
                    _num(ch["key_rate"], ".4g"),
                    _num(ch["max_angular_speed"], ".4g"),
                    _num(ch["sign_flips"], "d"),
                    _num(ch["max_unit_deviation"], ".2g"),
                    _num(ch["steps_180"], "d"),
                ]
            )
        widths = [
            max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
            for i, h in enumerate(headers)
        ]
        out.append(_table_line(headers, widths))
        out.append(_table_line(["-" * w for w in widths], widths))
        out.extend(_table_line(r, widths) for r in rows)
        problems = [ch for ch in anim["channels"] if ch["steps_180"]]
        for ch in problems:
            out.append(
                f"  warning: {ch['target']} rotation has {ch['steps_180']} step(s) of 180° "
                "between keys: players may turn either way"
            )
    return "\n".join(out) + "\n"
