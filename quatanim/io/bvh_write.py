"""One `Clip` on a `Skeleton` → BVH text (the format `quatanim.io.bvh_read` reads).

- Joints: the animated nodes, their ancestors and their descendants; ancestors at the top
  that are not animated and have an identity transform (a glTF scene's wrapper nodes) are
  left out. A leaf without tracks is an End Site; every other node is a JOINT (ROOT at the
  top) whose OFFSET is its rest translation.
- Channels: a skeleton read from BVH keeps each joint's own channels (order included)
  unless an Euler order is given; otherwise every joint gets three rotation channels in
  that order (default ZXY, as most capture files: intrinsic, ``Zrotation Xrotation
  Yrotation``), plus ``Xposition Yposition Zposition`` where its translation is animated.
  An extrinsic order (lowercase, ``zxy``) is written as the equal intrinsic one (``YXZ``).
- Frames: at t = 0 and every frame time after it, up to the last key (BVH time starts at
  0: an animation whose keys start later holds its first pose until then, as glTF players
  do; the last frame may fall after the last key: players hold the last pose). The frame
  time is 1 / fps when given, else the source's frame rate (a BVH source's Frame Time; for
  glTF and CSV the spacing of its densest keys). A frame within a thousandth of a frame of
  a key takes that key's value exactly. Angles are continuous from frame to frame
  (`quatanim.io.csv_write.continuous_euler`), degrees with 6 decimals; lengths have 9
  significant digits, divided by `BvhOptions.scale`.
- BVH has no scale and no morph weights: a scale other than 1 (beyond 1e-5) is an error,
  weight tracks are left out with a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from quatanim import convert, interp
from quatanim.errors import OutputError, QuatanimError
from quatanim.io.atomic import write_files_atomically
from quatanim.io.csv_write import continuous_euler
from quatanim.kinematics import bind_tracks
from quatanim.model import Clip, Joint, Skeleton, Track
from quatanim.options import BvhWriteOptions

#: The Euler order written when none is given and the source has none of its own.
DEFAULT_ORDER = "ZXY"
#: At most this many numbers in the MOTION section (frames x channels): a bound on the work
#: and memory a file's key times can ask for (a glTF whose keys span a year, say).
MAX_VALUES = 50_000_000
#: Largest | s - 1 | of a scale still written (BVH has no scale channels).
SCALE_TOLERANCE = 1e-5
#: A frame this close to a key (in frames) takes the key's value exactly.
SNAP_FRAMES = 1e-3


def intrinsic_sequence(order: str) -> str:
    """The BVH channel order (intrinsic, uppercase) of an Euler order or preset:
    ``ZXY`` stays, extrinsic ``zxy`` (R = Ry·Rx·Rz) becomes ``YXZ``. Proper Euler orders
    (``zxz``) have no BVH form: `QuatanimError`."""
    seq = convert.resolve_euler_seq(order)
    if len(set(seq.lower())) != 3:
        raise QuatanimError(
            f"--order {order!r}: BVH rotation channels name three different axes; expected a "
            "Tait-Bryan order such as ZXY"
        )
    return seq if seq.isupper() else seq[::-1].upper()


def choose_clip(clips: list[Clip], animation: str | None, path: str) -> Clip:
    """The one clip a BVH file holds: the one named `animation`, or the only one."""
    if animation is not None:
        for clip in clips:
            if clip.name == animation:
                return clip
        names = ", ".join(repr(c.name) for c in clips if c.name) or "none named"
        raise QuatanimError(f"{path}: no animation named {animation!r} (animations: {names})")
    if len(clips) == 1:
        return clips[0]
    if not clips:
        raise QuatanimError(f"{path}: no animation to write as BVH")
    names = ", ".join(repr(c.name) if c.name else f"#{i}" for i, c in enumerate(clips))
    raise QuatanimError(
        f"{path}: {len(clips)} animations ({names}); a BVH file holds one: choose it with "
        "--animation NAME"
    )


def key_frame_time(clip: Clip) -> float:
    """The spacing of the clip's densest keys, in seconds: for a track whose keys are
    uniform (float32 noise allowed) its span / (keys - 1), else its median key interval;
    the smallest over the uniform tracks, or over all when none is uniform (1/30 s for a
    clip of single keys). Uniform tracks come first: a track densified where it spins (a
    BVH's fast joints read into glTF) has extra keys between the frames, not a faster
    frame rate."""
    best, uniform_best = math.inf, math.inf
    for track in clip.tracks:
        n = track.key_count
        if n < 2:
            continue
        times = np.asarray(track.times, dtype=np.float64)
        span = float(times[-1] - times[0])
        step = span / (n - 1)
        grid = times[0] + step * np.arange(n)
        noise = 4 * np.spacing(np.float32(max(abs(times[0]), abs(times[-1]), 1.0)))
        uniform = bool(np.all(np.abs(times - grid) <= 1e-3 * step + float(noise)))
        if not uniform:
            step = float(np.median(np.diff(times)))
        if step > 0:
            best = min(best, step)
            if uniform:
                uniform_best = min(uniform_best, step)
    if math.isfinite(uniform_best):
        return uniform_best
    return best if math.isfinite(best) else 1.0 / 30.0


def frame_time_text(seconds: float, exact: bool) -> str:
    """How the Frame Time line writes `seconds`: its shortest repr when it came from a BVH
    file (`exact`), else 6 significant digits (a key spacing measured on float32 times)."""
    if exact:
        return repr(float(seconds))
    return f"{seconds:.6g}"


def flat_skeleton(clip: Clip) -> Skeleton:
    """Clips without a hierarchy (CSV): one root joint per target at the origin."""
    return Skeleton([Joint(name, None, np.zeros(3)) for name in clip.targets])


@dataclass
class _Out:
    """One exported joint."""

    index: int  # in the source skeleton
    name: str
    parent: int | None  # index into the exported list
    end_site: bool
    channels: tuple[str, ...] = ()
    seq: str = ""  # the padded rotation sequence (3 letters) when it has rotation channels
    children: list[int] = field(default_factory=list)


def bvh_text(
    clip: Clip,
    skeleton: Skeleton,
    options: BvhWriteOptions,
    frame_time: float,
    *,
    exact_frame_time: bool = False,
    source_angles: dict[str, np.ndarray] | None = None,
) -> tuple[str, list[str]]:
    """The BVH text of `clip` posing `skeleton` (see the module docstring) and warnings.
    `source_angles`: the source BVH's rotation angles per joint (`BvhDocument.angles`),
    whose Euler solutions are taken where its frames are the ones written."""
    warnings: list[str] = []
    seq_given = intrinsic_sequence(options.order) if options.order is not None else None
    weights = [t for t in clip.tracks if t.path == "weights"]
    if weights:
        warnings.append(
            f"BVH holds no morph weights: {len(weights)} weight channel"
            f"{'' if len(weights) == 1 else 's'} left out"
        )
    bound = {k: t for k, t in bind_tracks(skeleton, clip).items() if k[1] != "weights"}
    if not bound:
        raise QuatanimError(
            f"animation {clip.label!r}: no track animates a node; nothing to write as BVH"
        )
    if options.fps is not None:
        frame_time = 1.0 / options.fps
        text = f"{frame_time:.9g}"
    else:
        text = frame_time_text(frame_time, exact_frame_time)
    frame_time = float(text)
    joints = skeleton.joints
    outs = _select(skeleton, {i for i, _ in bound}, bound, options)
    start = min(0.0, min(float(t.times[0]) for t in bound.values()))
    end = max(float(t.times[-1]) for t in bound.values())
    frames = max(1, math.ceil((end - start) / frame_time - SNAP_FRAMES) + 1)
    width = sum(len(o.channels) for o in outs)
    if frames * max(width, 1) > MAX_VALUES:
        raise QuatanimError(
            f"animation {clip.label!r}: {frames} frames ({end - start:g} s at "
            f"{1 / frame_time:g} fps) x {width} channels is more than {MAX_VALUES} numbers; "
            "expected a shorter animation or a lower --fps"
        )
    times = start + frame_time * np.arange(frames)
    scale = options.bvh.scale
    add = options.bvh.positions == "add"
    columns: list[tuple[np.ndarray, str]] = []  # (values, "angle" | "length")
    for out in outs:
        joint = joints[out.index]
        _check_scale(joint, bound.get((out.index, "scale")), clip)
        if out.end_site or not out.channels:
            continue
        track = bound.get((out.index, "translation"))
        translation = (
            _sample(track, times, frame_time)
            if track is not None
            else np.broadcast_to(joint.translation, (frames, 3))
        )
        track = bound.get((out.index, "rotation"))
        rotation = (
            _sample(track, times, frame_time)
            if track is not None
            else np.broadcast_to(joint.rotation, (frames, 4))
        )
        angles = None
        for name in out.channels:
            axis = "XYZ".index(name[0])
            if name.endswith("position"):
                value = translation[:, axis] - (joint.translation[axis] if add else 0.0)
                columns.append((value / scale, "length"))
            else:
                if angles is None:
                    like = _like(source_angles, joint.name, frames, out, seq_given)
                    angles = np.degrees(_euler(np.asarray(rotation), out, like))
                columns.append((angles[:, out.seq.index(name[0])], "angle"))
    lines = ["HIERARCHY"]
    for k, out in enumerate(outs):
        if out.parent is None:
            _write_joint(lines, outs, k, 0, skeleton, scale)
    lines += ["MOTION", f"Frames: {frames}", f"Frame Time: {text}"]
    body = _rows(columns, frames)
    return "\n".join(lines) + "\n" + body, warnings


def _select(
    skeleton: Skeleton,
    animated: set[int],
    bound: dict[tuple[int, str], Track],
    options: BvhWriteOptions,
) -> list[_Out]:
    """The exported joints in skeleton order (parents first), with their channels."""
    joints = skeleton.joints
    children = skeleton.children()
    if all(j.channels is not None for j in joints):
        # A BVH skeleton is written whole, joint for joint.
        return _outs(skeleton, set(range(len(joints))), set(), bound, options)
    keep = set(animated)
    for i in animated:
        p = joints[i].parent
        while p is not None and p not in keep:
            keep.add(p)
            p = joints[p].parent
    stack = list(animated)
    while stack:
        for c in children[stack.pop()]:
            if c not in keep:
                keep.add(c)
                stack.append(c)

    def kept_parent(i: int) -> int | None:
        p = joints[i].parent
        return p if p is not None and p in keep else None

    # Leave out wrapper roots: not animated, identity transform.
    changed = True
    while changed:
        changed = False
        for i in sorted(keep):
            if kept_parent(i) is None and i not in animated and identity_transform(joints[i]):
                kept_children = [c for c in children[i] if c in keep]
                if kept_children:
                    keep.discard(i)
                    changed = True
    return _outs(skeleton, keep, animated, bound, options)


def _outs(
    skeleton: Skeleton,
    keep: set[int],
    animated: set[int],
    bound: dict[tuple[int, str], Track],
    options: BvhWriteOptions,
) -> list[_Out]:
    joints = skeleton.joints
    children = skeleton.children()

    def kept_parent(i: int) -> int | None:
        p = joints[i].parent
        return p if p is not None and p in keep else None

    seq_given = intrinsic_sequence(options.order) if options.order is not None else None
    used: set[str] = set()
    outs: list[_Out] = []
    position: dict[int, int] = {}
    for i in range(len(joints)):
        if i not in keep:
            continue
        joint = joints[i]
        parent = kept_parent(i)
        kept_children = [c for c in children[i] if c in keep]
        has_tracks = any((i, p) in bound for p in ("translation", "rotation", "scale"))
        if joint.channels is not None:
            end_site = joint.end_site
        else:
            end_site = parent is not None and not kept_children and not has_tracks
        name = _bvh_name(joint, i, used)
        out = _Out(i, name, None if parent is None else position[parent], end_site)
        if not end_site:
            out.channels, out.seq = _channels(joint, (i, "translation") in bound, seq_given)
        position[i] = len(outs)
        if out.parent is not None:
            outs[out.parent].children.append(len(outs))
        outs.append(out)
    return outs


def _euler(quats: np.ndarray, out: _Out, like: np.ndarray | None = None) -> np.ndarray:
    """Euler angles (radians, `out.seq` order) continuous over the frames; with `like`
    (the source BVH's own angles at these frames, radians), per frame the solution (and
    2π copy) nearest them, so a BVH written back keeps its channel values. A joint with
    fewer than three rotation channels writes only the first ones of its padded sequence:
    per frame, the solution whose other angles are nearest 0 (exactly 0 for a rotation the
    channels can hold), then each written angle unwrapped."""
    written = sum(1 for c in out.channels if c.endswith("rotation"))
    if written == 3 and like is None:
        return continuous_euler(quats, out.seq)
    angles = convert.euler_from_quat(quats, out.seq).angles
    alt = angles + np.array([np.pi, 0.0, np.pi])
    alt[:, 1] = np.pi - angles[:, 1]
    if like is not None:
        two_pi = 2 * np.pi
        cand = np.stack([angles, alt], axis=1)  # (n, 2, 3)
        cand = cand + two_pi * np.round((like[:, None, :] - cand) / two_pi)
        cost = np.abs(cand - like[:, None, :])[:, :, :written].sum(axis=2)
        if written < 3:  # (the axes not written must be 0)
            cost += 1e3 * np.abs(np.sin(cand[:, :, written:] / 2)).sum(axis=2)
        return cand[np.arange(len(cand)), np.argmin(cost, axis=1)]
    wrapped = lambda a: np.abs((a + np.pi) % (2 * np.pi) - np.pi)  # noqa: E731
    pick = wrapped(alt[:, written:]).sum(axis=1) < wrapped(angles[:, written:]).sum(axis=1)
    chosen = np.where(pick[:, None], alt, angles)
    return np.unwrap(chosen, axis=0)


def _like(
    source_angles: dict[str, np.ndarray] | None,
    name: str,
    frames: int,
    out: _Out,
    seq_given: str | None,
) -> np.ndarray | None:
    """The source BVH's angles (radians) of joint `name` when they are at the frames being
    written (the same count, the file's own Frame Time and channels), else None."""
    if source_angles is None or seq_given is not None or name not in source_angles:
        return None
    angles = source_angles[name]
    return np.radians(angles) if angles.shape == (frames, 3) else None


def identity_transform(joint: Joint) -> bool:
    """Whether a node's rest transform is the identity (to rounding; a scale within
    `SCALE_TOLERANCE`): a wrapper node that moves nothing."""
    return (
        bool(np.all(np.abs(joint.translation) <= 1e-12))
        and bool(np.all(np.abs(joint.scale - 1.0) <= SCALE_TOLERANCE))
        and abs(abs(float(joint.rotation[3])) - 1.0) <= 1e-12
    )


def _channels(joint: Joint, translated: bool, seq_given: str | None) -> tuple[tuple[str, ...], str]:
    """A joint's channels and its padded rotation sequence."""
    if joint.channels is not None and seq_given is None:
        rotations = [c[0] for c in joint.channels if c.endswith("rotation")]
        seq = "".join(rotations) + "".join(a for a in "XYZ" if a not in rotations)
        return joint.channels, seq
    seq = seq_given or DEFAULT_ORDER
    positions: tuple[str, ...] = ("Xposition", "Yposition", "Zposition") if translated else ()
    if joint.channels and any(c.endswith("position") for c in joint.channels):
        positions = tuple(c for c in joint.channels if c.endswith("position"))
    return (*positions, *(f"{a}rotation" for a in seq)), seq


def bvh_joint_name(name: str) -> str:
    """`name` as a BVH joint name: whitespace runs become one underscore (readers such as
    three.js's take the name's first word only)."""
    return "_".join(name.split())


def _bvh_name(joint: Joint, index: int, used: set[str]) -> str:
    name = bvh_joint_name(joint.name)
    if not name or name.startswith("#"):
        name = f"node{joint.node if joint.node is not None else index}"
    base, k = name, 1
    while name in used:
        name = f"{base}.{k}"
        k += 1
    used.add(name)
    return name


def _check_scale(joint: Joint, track: Track | None, clip: Clip) -> None:
    values = [np.asarray(joint.scale, float).reshape(1, 3)]
    if track is not None:
        values.append(np.asarray(track.key_values, float))
    worst = max(float(np.max(np.abs(v - 1.0))) for v in values)
    if worst > SCALE_TOLERANCE:
        raise QuatanimError(
            f"animation {clip.label!r}: node {joint.name!r} is scaled (| s - 1 | up to "
            f"{worst:.3g}); BVH has no scale channels, expected scale 1"
        )


def _sample(track: Track, times: np.ndarray, frame_time: float) -> np.ndarray:
    """The track at `times`, taking a key's exact time where a frame is within
    `SNAP_FRAMES` frames of it."""
    keys = np.asarray(track.times, dtype=np.float64)
    at = np.clip(np.searchsorted(keys, times), 1, max(len(keys) - 1, 1))
    if len(keys) > 1:
        lower, upper = keys[at - 1], keys[at]
        nearest = np.where(np.abs(times - lower) <= np.abs(upper - times), lower, upper)
    else:
        nearest = np.full_like(times, keys[0])
    snapped = np.where(np.abs(nearest - times) <= SNAP_FRAMES * frame_time, nearest, times)
    values = interp.sample_track(
        track.times, track.values, track.interpolation, snapped, path=track.path
    )
    if track.path == "rotation":
        values = values / np.linalg.norm(values, axis=-1, keepdims=True)
    return values


def _length(v: float) -> str:
    text = f"{v:.9g}"
    return "0" if text in ("-0", "0") else text


def _write_joint(
    lines: list[str], outs: list[_Out], k: int, depth: int, skeleton: Skeleton, scale: float
) -> None:
    out = outs[k]
    pad = "\t" * depth
    offset = " ".join(_length(v) for v in skeleton.joints[out.index].translation / scale)
    if out.end_site:
        lines += [f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {offset}", f"{pad}}}"]
        return
    lines.append(f"{pad}{'JOINT' if out.parent is not None else 'ROOT'} {out.name}")
    lines.append(f"{pad}{{")
    lines.append(f"{pad}\tOFFSET {offset}")
    lines.append(f"{pad}\tCHANNELS {len(out.channels)} {' '.join(out.channels)}".rstrip())
    for child in out.children:
        _write_joint(lines, outs, child, depth + 1, skeleton, scale)
    lines.append(f"{pad}}}")


def _rows(columns: list[tuple[np.ndarray, str]], frames: int) -> str:
    """The MOTION rows: angles with 6 decimals, lengths with 9 significant digits (no
    "-0"), formatted a block of rows at a time (one format call per row, no object per
    number kept)."""
    if not columns:
        return "\n" * frames
    table = np.empty((frames, len(columns)))
    specs = []
    for j, (values, kind) in enumerate(columns):
        values = np.asarray(values, dtype=np.float64)
        # + 0.0 turns -0.0 into 0.0 (after rounding for angles: no "-0.000000").
        table[:, j] = (np.round(values, 6) if kind == "angle" else values) + 0.0
        specs.append("{:.6f}" if kind == "angle" else "{:.9g}")
    row = " ".join(specs).format
    parts = []
    for first in range(0, frames, 4096):
        block = table[first : first + 4096].tolist()
        parts.append("\n".join(row(*values) for values in block))
    return "\n".join(parts) + "\n"


def write_bvh(
    clips: list[Clip],
    skeleton: Skeleton | None,
    path: str,
    options: BvhWriteOptions,
    frame_time: float | None,
    *,
    exact_frame_time: bool = False,
    source_angles: dict[str, np.ndarray] | None = None,
) -> tuple[list[str], list[str]]:
    """Write the chosen clip (`choose_clip`) as BVH at `path` atomically. `skeleton` None:
    a flat one (`flat_skeleton`); `frame_time` None: the clip's key spacing;
    `source_angles`: see `bvh_text`. Returns the files written and warnings."""
    clip = choose_clip(clips, options.animation, path)
    if skeleton is None:
        skeleton = flat_skeleton(clip)
    if frame_time is None:
        frame_time = key_frame_time(clip)
        exact_frame_time = False
    try:
        text, warnings = bvh_text(
            clip,
            skeleton,
            options,
            frame_time,
            exact_frame_time=exact_frame_time,
            source_angles=source_angles if exact_frame_time else None,
        )
    except QuatanimError as exc:
        raise OutputError(f"{path}: {exc}") from None
    write_files_atomically([(path, text.encode("utf-8"))])
    return [path], [f"{path}: {w}" for w in warnings]
