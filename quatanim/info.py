"""`quatanim info`: what is in an animation file, at a glance (text) or for machines (JSON).

JSON schema (stable key order; numbers in seconds, degrees, degrees per second, bytes)::

    {
      "file": str, "format": "glb" | "gltf" | "csv" | "bvh",
      "animation_bytes": int | null,       # buffer views only animation samplers use, as
                                           # stored (quatanim.io.gltf_bytes); null unless glTF
      "animations": [
        {"index": int, "name": str | null, "duration": float, "start": float, "end": float,
         "bytes": int | null,              # this animation's share of animation_bytes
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
            "steps_180": int | null,       # consecutive keys 180° or more apart (ambiguous)
            "encoding": {                  # how the keys are stored (null unless glTF)
              "component_type": "FLOAT" | "SHORT" | "BYTE" | "UNSIGNED_SHORT" | ...,
              "normalized": bool,
              "compression": "EXT_meshopt_compression" | "KHR_meshopt_compression" | null,
              "filter": "NONE" | "QUATERNION" | "EXPONENTIAL" | ... | null,
              "bits": int | [int, int] | null,  # normalized: 8/16; QUATERNION: K (lowest,
                                                # highest if they differ); EXPONENTIAL:
                                                # mantissa bits used; float32: null
              "exponents": [int] (EXPONENTIAL only),
              "time_compression": str | null,   # the key times' view's extension
              "time_shared": bool}              # key times shared with another channel
           } | null}
         ],
         "pointer_channels": [             # KHR_animation_pointer channels (glTF; in the
           {"channel": int, "pointer": str,  # duration above): kept as they are, moved by
            "interpolation": str, "keys": int,  # retime
            "start": float, "end": float}
         ]}
      ],
      "model": {                           # the posed model (null if it cannot be read)
        "size": float,                     # scene units: the diagonal of the bounding box
        "size_from": "meshes" | "joints",  # ... of every vertex in the rest pose, or of the
                                           # joints (no geometry; BVH/CSV: first frame)
        "shell": float,                    # shell points' distance (1% of the size)
        "joints": [
          {"index": int,                   # position in this list (parents come first)
           "node": int | null,             # glTF node index
           "name": str,                    # as channels name it
           "parent": int | null,           # index of the parent joint
           "body": "skin" | "mesh" | "shell" | "none",   # what the node moves ("none":
                                           # the node of a skinned mesh moves nothing)
           "radius": float,                # ball around the node holding its points (as
                                           # stored: morph targets at weight 0)
           "reach": float}                 # farthest any point it moves gets from its
        ],                                 # origin, over every animation
        "morphs": [                        # nodes whose weights drive POSITION targets
          {"joint": int, "node": int | null,
           "targets": int,                 # how many
           "moves": float}                 # farthest a unit of one weight moves a point
        ]
      }
    }

A joint's reach is what a rotation error there costs: θ rad moves some point by up to
θ·reach (measured at up to `REACH_SAMPLES` key times per animation, the rest pose when
there is none; see `quatanim.compare.reaches`).
"""

from __future__ import annotations

import json
import os
from typing import Any

import numpy as np

from quatanim import checks
from quatanim.model import Clip, Track

#: Re-exported for callers of this module (the rule lives in quatanim.checks).
STEP_180_DEG = checks.STEP_180_DEG
#: Key times per animation at which reaches are measured (info stays fast on big files).
REACH_SAMPLES = 256


def channel_stats(track: Track) -> dict[str, Any]:
    """The per-channel figures of the JSON schema above (without channel/target/node):
    `quatanim.checks.measure_rotation` for rotations, the same measurements `validate`
    checks."""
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
    keys = track.key_values
    if (
        track.path == "rotation"
        and bool(np.isfinite(keys).all())
        and checks.zero_quat_problem(keys) is None
    ):
        m = checks.measure_rotation(track)
        stats["max_unit_deviation"] = m.max_unit_deviation
        stats["sign_flips"] = int(m.flips.size)
        stats["steps_180"] = int(m.steps_180.size)
        stats["max_angular_speed"] = float(np.degrees(m.max_angular_speed))
    return stats


def max_angular_speed(track: Track) -> float:
    """Largest angular speed (rad/s) of a rotation track as a glTF player plays it (see
    `quatanim.checks.angular_speeds`)."""
    return checks.max_angular_speed(track)[0]


def model_figures(model: Any, max_samples: int = REACH_SAMPLES) -> dict[str, Any]:
    """The ``model`` part of the document for a `quatanim.compare.Model`."""
    from quatanim import compare

    reach = compare.reaches(model, max_samples)
    bodies = model.bodies
    joints = [
        {
            "index": i,
            "node": joint.node,
            "name": joint.name,
            "parent": joint.parent,
            "body": bodies.kind[i],
            "radius": float(bodies.radius[i]),
            "reach": float(reach[i]),
        }
        for i, joint in enumerate(model.skeleton.joints)
    ]
    return {
        "size": model.size,
        "size_from": model.size_from,
        "shell": model.shell,
        "joints": joints,
        "morphs": _morph_figures(model),
    }


def _morph_figures(model: Any) -> list[dict[str, Any]]:
    """Per node whose weights drive POSITION morph targets: its joint, how many targets,
    and the farthest one unit of a single weight moves a point (scene units, at the
    largest world scale any animation gives the bodies)."""
    from quatanim import morphs
    from quatanim.model import Clip

    skeleton = model.skeleton
    clips = model.clips or [Clip(None, [])]
    scale = np.max([morphs.world_scale_bound(skeleton, c) for c in clips], axis=0)
    out = []
    for g in model.bodies.morph_gains:
        joint = skeleton.joints[g.driver]
        moves = float((g.gain * scale[:, None]).max()) if g.gain.size else 0.0
        out.append(
            {"joint": g.driver, "node": joint.node, "targets": int(g.gain.shape[1]), "moves": moves}
        )
    return out


def _pointer_channels(doc: Any, clip: Clip) -> list[dict[str, Any]]:
    """The KHR_animation_pointer channels of a glTF animation (`quatanim.io.gltf_pointer`):
    channel index, pointer, interpolation, keys, time range; none when unreadable (the
    commands that leave them alone keep them as they are; retime says what is wrong)."""
    if doc is None or clip.source_index is None:
        return []
    from quatanim.errors import InputError
    from quatanim.io.gltf_pointer import pointer_tracks

    try:
        found = pointer_tracks(doc, clip.source_index)
    except InputError:
        return []
    rows = [
        {
            "channel": ci,
            "pointer": item.track.target,
            "interpolation": item.track.interpolation,
            "keys": item.track.key_count,
            "start": float(item.track.times[0]),
            "end": float(item.track.times[-1]),
        }
        for item in found
        for ci in item.channels
    ]
    return sorted(rows, key=lambda row: row["channel"])


def describe(
    path: str,
    clips: list[Clip],
    model: dict[str, Any] | None | bool = False,
    doc: Any = None,
) -> dict[str, Any]:
    """The `info` document for `clips` read from `path` (see the module docstring), with
    `model` (`model_figures`, or None when it could not be read) unless it is False; `doc`
    is the glTF document the clips were read from (bytes and encodings), else None."""
    from quatanim.io.gltf_doc import GltfDocument

    ext = os.path.splitext(path)[1].lower().lstrip(".")
    if not isinstance(doc, GltfDocument):
        doc = None
    sizes = None
    inputs: dict[int, int] = {}
    if doc is not None:
        from quatanim.io.gltf_bytes import animation_bytes

        sizes = animation_bytes(doc)
        for anim in doc.items("animations"):
            for sampler in anim.get("samplers", []) if isinstance(anim, dict) else []:
                i = sampler.get("input") if isinstance(sampler, dict) else None
                if isinstance(i, int):
                    inputs[i] = inputs.get(i, 0) + 1
    animations = []
    for index, clip in enumerate(clips):
        pointers = _pointer_channels(doc, clip)
        starts = [float(t.times[0]) for t in clip.tracks] + [p["start"] for p in pointers]
        ends = [float(t.times[-1]) for t in clip.tracks] + [p["end"] for p in pointers]
        channels = []
        for track in clip.tracks:
            entry: dict[str, Any] = {
                "channel": track.source.channel if track.source else None,
                "target": track.target,
                "node": track.node,
            }
            entry.update(channel_stats(track))
            entry["encoding"] = _encoding(doc, track, inputs) if doc is not None else None
            channels.append(entry)
        animations.append(
            {
                "index": clip.source_index if clip.source_index is not None else index,
                "name": clip.name,
                "duration": (max(ends) - min(starts)) if starts else 0.0,
                "start": min(starts) if starts else 0.0,
                "end": max(ends) if starts else 0.0,
                "bytes": _share(sizes, clip, index),
                "channels": channels,
                "pointer_channels": pointers,
            }
        )
    out: dict[str, Any] = {
        "file": path,
        "format": ext,
        "animation_bytes": sizes.total if sizes is not None else None,
        "animations": animations,
    }
    if model is not False:
        out["model"] = model
    return out


def _share(sizes: Any, clip: Clip, index: int) -> int | None:
    if sizes is None:
        return None
    i = clip.source_index if clip.source_index is not None else index
    return sizes.per_animation[i] if 0 <= i < len(sizes.per_animation) else None


def _encoding(doc: Any, track: Track, inputs: dict[int, int]) -> dict[str, Any] | None:
    """How a glTF track's output and input accessors are stored (see the schema)."""
    if track.source is None:
        return None
    from quatanim.io.gltf_bytes import accessor_encoding, view_compression

    out = accessor_encoding(doc, track.source.output_accessor)
    acc = doc.items("accessors")[track.source.input_accessor]
    view = acc.get("bufferView")
    found = view_compression(doc.items("bufferViews")[view]) if isinstance(view, int) else None
    out["time_compression"] = found[0] if found else None
    out["time_shared"] = inputs.get(track.source.input_accessor, 0) > 1
    return out


def encoding_text(enc: dict[str, Any] | None) -> str:
    """A short label for a channel's encoding: ``SHORT/n QUATERNION 12b EXT``."""
    if enc is None:
        return "-"
    parts = [
        {"UNSIGNED_BYTE": "UBYTE", "UNSIGNED_SHORT": "USHORT"}.get(
            enc["component_type"], enc["component_type"]
        )
        + ("/n" if enc["normalized"] else "")
    ]
    if enc.get("filter") not in (None, "NONE"):
        parts.append(enc["filter"])
    bits = enc.get("bits")
    if bits is not None and enc.get("filter") in ("QUATERNION", "EXPONENTIAL"):
        parts.append(f"{bits}b" if isinstance(bits, int) else f"{bits[0]}-{bits[1]}b")
    if enc.get("compression"):
        parts.append(enc["compression"].split("_", 1)[0])
    return " ".join(parts)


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


def _time_text(enc: dict[str, Any] | None) -> str:
    if enc is None:
        return "-"
    label = "shared" if enc.get("time_shared") else "own"
    if enc.get("time_compression"):
        label += " " + enc["time_compression"].split("_", 1)[0]
    return label


def to_text(info: dict[str, Any]) -> str:
    """An aligned table per animation, for people."""
    sizes = info.get("animation_bytes")
    out = [
        f"{info['file']}: {len(info['animations'])} animation"
        f"{'' if len(info['animations']) == 1 else 's'}"
        + (f", {sizes:,} bytes of animation data" if sizes is not None else "")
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
        "stored as",
        "times",
    ]
    for anim in info["animations"]:
        name = anim["name"] if anim["name"] is not None else f"#{anim['index']}"
        out.append("")
        stored = f", {anim['bytes']:,} bytes" if anim.get("bytes") is not None else ""
        out.append(
            f"animation {anim['index']} {name!r}: {anim['duration']:.4g} s "
            f"({anim['start']:.4g}-{anim['end']:.4g}), {len(anim['channels'])} channels"
            + (
                f" and {len(anim['pointer_channels'])} KHR_animation_pointer"
                if anim["pointer_channels"]
                else ""
            )
            + stored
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
                    encoding_text(ch.get("encoding")),
                    _time_text(ch.get("encoding")),
                ]
            )
        for ptr in anim["pointer_channels"]:
            span = ptr["end"] - ptr["start"]
            rate = (ptr["keys"] - 1) / span if span > 0 else None
            rows.append(
                [ptr["pointer"], "pointer", ptr["interpolation"], str(ptr["keys"])]
                + [f"{ptr['start']:.4g}-{ptr['end']:.4g}", _num(rate, ".4g")]
                + ["-"] * (len(headers) - 6)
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
    if info.get("model"):
        out.extend(_model_text(info["model"]))
    return "\n".join(out) + "\n"


_SIZE_FROM = {
    "meshes": "the diagonal of the meshes' bounding box in the rest pose",
    "joints": "the diagonal of the joints' bounding box (no geometry)",
}


def _model_text(model: dict[str, Any]) -> list[str]:
    """The model's size and a table of joints (indented by depth), bodies and reaches."""
    size = model["size"]
    share = f" ({100 * model['shell'] / size:.3g}% of the size)" if size > 0 else ""
    out = [
        "",
        f"model: size {size:.4g} ({_SIZE_FROM[model['size_from']]}), shell points at "
        f"{model['shell']:.4g}{share}",
    ]
    depth: list[int] = []
    rows = []
    for j in model["joints"]:
        depth.append(0 if j["parent"] is None else depth[j["parent"]] + 1)
        rows.append(
            [
                "-" if j["node"] is None else f"#{j['node']}",
                "  " * depth[-1] + j["name"],
                j["body"],
                f"{j['radius']:.4g}",
                f"{j['reach']:.4g}",
            ]
        )
    headers = ["node", "joint", "body", "radius", "reach"]
    widths = [
        max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)
    ]

    def line(cells: list[str]) -> str:
        return "  ".join(
            c.rjust(w) if i in (0, 3, 4) else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    out.append(line(headers))
    out.append(line(["-" * w for w in widths]))
    out.extend(line(r) for r in rows)
    for m in model.get("morphs", []):
        node = "-" if m["node"] is None else f"#{m['node']}"
        out.append(
            f"morph targets: {node} drives {m['targets']} (a unit of one weight moves a point "
            f"up to {m['moves']:.4g})"
        )
    return out
