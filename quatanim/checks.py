"""The rules about keys and animation structure, each written once, with its code.

Every rule here has an UPPER_SNAKE code from `REGISTRY` (its severity and meaning, listed
in docs/VALIDATION.md). The same functions serve three callers:

- readers (CSV, glTF) raise `InputError` on the first problem that makes a file unreadable;
- `quatanim validate` collects every problem of every channel;
- `quatanim info` reports the same measurements (`RotationMeasures`).

A `Problem` says which key it is about (an index, and whether it is the key's time or its
value); callers turn that into a place (a CSV line, a JSON pointer). Nothing here reads
files: checks take arrays and parsed glTF JSON.

Conventions: key times in seconds (float64, as read); rotation keys ``(x, y, z, w)``, any
norm; angles in degrees where a name says ``_deg``, radians otherwise; speeds in rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim import quat
from quatanim.model import PATH_WIDTH, Track

ERROR, WARNING, INFO = "error", "warning", "info"

#: The Khronos glTF-Validator's unit-length threshold for animation quaternions
#: ("slightly greater than the maximum error from signed 8-bit quantization").
KHRONOS_UNIT_THRESHOLD = 0.00769
#: Consecutive rotation keys at least this far apart (degrees) count as a 180° step: the
#: direction a player slerps is then decided by float noise (|dot| <= 8.7e-5).
STEP_180_DEG = 179.99
#: The largest time (s) and value glTF can store: float32's largest finite number.
FLOAT32_MAX = 3.4028234663852886e38
#: Quaternions shorter than this are the zero quaternion (no rotation at all).
ZERO_QUAT_NORM = 1e-12
#: Samples per key interval where a curve's angular speed is measured (CUBICSPLINE).
SPEED_SAMPLES_PER_INTERVAL = 64
#: Keys this close in angle (degrees) count as equal for CONSTANT_TRACK / NO_EFFECT_TRACK.
CONSTANT_ANGLE_DEG = 1e-6


@dataclass(frozen=True)
class IssueType:
    code: str
    severity: str
    description: str


REGISTRY: dict[str, IssueType] = {
    t.code: t
    for t in [
        IssueType("FILE_UNREADABLE", ERROR, "The file could not be read or parsed (exit code 2)."),
        IssueType(
            "ANIMATION_INVALID",
            ERROR,
            "An animation, channel or sampler is not a well-formed object.",
        ),
        IssueType(
            "INTERPOLATION_INVALID",
            ERROR,
            "A sampler's interpolation is not LINEAR, STEP or CUBICSPLINE.",
        ),
        IssueType(
            "ACCESSOR_INVALID",
            ERROR,
            "An animation accessor cannot be decoded (range, type, dangling index).",
        ),
        IssueType("VALUE_NOT_FINITE", ERROR, "A key time or value is NaN or infinite."),
        IssueType("TIME_NEGATIVE", ERROR, "A key time is negative."),
        IssueType(
            "TIME_NOT_INCREASING", ERROR, "Key times are not strictly increasing (or repeat)."
        ),
        IssueType(
            "TIME_DUPLICATE_FLOAT32",
            ERROR,
            "Two key times become equal once rounded to float32, as glTF stores them.",
        ),
        IssueType("INPUT_WITHOUT_BOUNDS", ERROR, "A sampler input accessor has no min/max."),
        IssueType(
            "INPUT_BOUNDS_MISMATCH",
            ERROR,
            "A sampler input accessor's min or max is not its earliest or latest key time "
            "(compared as float32, the stored values), as the Khronos validator requires.",
        ),
        IssueType(
            "ANIMATION_EMPTY",
            ERROR,
            "An animation has no channels or no samplers (glTF requires at least one of each).",
        ),
        IssueType(
            "OUTPUT_COUNT_MISMATCH",
            ERROR,
            "A sampler output has the wrong number of values for its keys "
            "(CUBICSPLINE needs three per key).",
        ),
        IssueType(
            "OUTPUT_TYPE_INVALID",
            ERROR,
            "A sampler input or output accessor has the wrong type for its use.",
        ),
        IssueType("TARGET_NODE_MISSING", ERROR, "A channel targets a node that does not exist."),
        IssueType("SAMPLER_MISSING", ERROR, "A channel names a sampler that does not exist."),
        IssueType(
            "EXTENSION_UNKNOWN",
            WARNING,
            "A required extension quatanim does not know: data it changes are read as plain glTF.",
        ),
        IssueType(
            "TARGET_PATH_INVALID",
            ERROR,
            "A channel's target path is none of translation, rotation, scale, weights and "
            "pointer (KHR_animation_pointer).",
        ),
        IssueType(
            "TARGET_NODE_MATRIX",
            ERROR,
            "An animated node has a matrix: glTF animates translation, rotation and scale, "
            "so the node must use those instead.",
        ),
        IssueType(
            "WEIGHTS_WITHOUT_MORPHS",
            ERROR,
            "A weights channel targets a node without a mesh, or whose mesh has no morph targets.",
        ),
        IssueType(
            "WEIGHTS_COUNT_MISMATCH",
            ERROR,
            "A weights channel has another number of weights per key than the node's mesh "
            "has morph targets.",
        ),
        IssueType(
            "ACCESSOR_STRIDED",
            ERROR,
            "A sampler accessor's buffer view has a byteStride (glTF requires tightly packed "
            "animation data).",
        ),
        IssueType(
            "DUPLICATE_TARGET",
            ERROR,
            "Two channels of one animation target the same node and path.",
        ),
        IssueType(
            "NODE_LOOP",
            ERROR,
            "The node hierarchy has a cycle (a node among its own descendants): no world "
            "transform can be computed.",
        ),
        IssueType(
            "NODE_PARENT_MULTIPLE",
            ERROR,
            "A node is the child of more than one node (glTF nodes form strict trees).",
        ),
        IssueType("NODE_CHILD_MISSING", ERROR, "A node lists a child that does not exist."),
        IssueType(
            "QUAT_NON_UNIT", ERROR, "A rotation key is not unit length (beyond the threshold)."
        ),
        IssueType("QUAT_ZERO", ERROR, "A rotation key is the zero quaternion."),
        IssueType(
            "REFERENCE_MISMATCH",
            ERROR,
            "With --reference: the node hierarchy (node count, names, parents) or the "
            "animations (matched by name, else by index) differ from the reference's, so "
            "the file cannot be compared with it there.",
        ),
        IssueType(
            "DISTANCE_EXCEEDED",
            ERROR,
            "With --reference: a point of the posed model (a skinned or mesh vertex, a shell "
            "point) was measured farther than --distance-tolerance from where the reference "
            "puts it.",
        ),
        IssueType(
            "DISTANCE_UNCERTIFIED",
            ERROR,
            "With --reference: no point was measured beyond --distance-tolerance, but the "
            "certified bound is above it (or the model could not be posed): the file is not "
            "proved within the tolerance.",
        ),
        IssueType(
            "SIGN_FLIP",
            WARNING,
            "Consecutive rotation keys are on opposite hemispheres (dot < 0): nlerp "
            "players that do not pick the short arc turn the long way.",
        ),
        IssueType(
            "SIGN_FLIP_FILTERED",
            INFO,
            "Consecutive rotation keys stored with meshopt's QUATERNION filter decode on "
            "opposite hemispheres (dot < 0): the filter keeps no sign (each key's largest "
            "component decodes positive), so a compressed track flips where its largest "
            "component changes; players that slerp the shorter arc, as the spec's LINEAR "
            "interpolation does, play it as intended.",
        ),
        IssueType(
            "STEP_180",
            WARNING,
            "Consecutive rotation keys are 180° apart: which way a player turns is "
            "decided by float noise.",
        ),
        IssueType(
            "GIMBAL_PROXIMITY", WARNING, "Euler keys (CSV) near gimbal lock for the given order."
        ),
        IssueType("ANGULAR_SPEED", WARNING, "Angular speed above --max-angular-speed."),
        IssueType("LOOP_SEAM", WARNING, "With --loop: the last key differs from the first."),
        IssueType(
            "BVH_FRAME_COUNT",
            WARNING,
            "A BVH file's Frames: line disagrees with the frame rows that follow; every whole "
            "row present is read.",
        ),
        IssueType("CONSTANT_TRACK", INFO, "All keys of a channel are equal."),
        IssueType(
            "NO_EFFECT_TRACK",
            INFO,
            "A constant channel equal to the node's rest pose: it changes nothing.",
        ),
        IssueType(
            "DISTANCE_CERTIFIED",
            INFO,
            "With --reference: the posed model is certified within --distance-tolerance of "
            "the reference at every instant (bound and measured displacement in the message).",
        ),
    ]
}


@dataclass(frozen=True)
class Problem:
    """One broken rule.

    Attributes
    ----------
    code : str
        A `REGISTRY` code.
    message : str
        What is wrong and what was expected (no place: callers add it).
    key : int or None
        The key it is about (index into the track's keys), if one.
    part : str or None
        ``"input"`` when it is about key times, ``"output"`` for key values (the sampler
        accessor it lives in); None for a whole channel.
    pointer : str or None
        For glTF structure problems: the JSON pointer of the offending value.
    """

    code: str
    message: str
    key: int | None = None
    part: str | None = None
    pointer: str | None = None

    @property
    def severity(self) -> str:
        return REGISTRY[self.code].severity


def first_error(problems: Iterable[Problem]) -> Problem | None:
    """The first error-severity problem, or None."""
    return next((p for p in problems if p.severity == ERROR), None)


# -- key times ----------------------------------------------------------------------------
def float32_collision(times: np.ndarray) -> int | None:
    """Index k of the first key whose time, rounded to float32 as glTF stores times, is not
    after key k - 1's; None when the float32 times are strictly increasing."""
    with np.errstate(over="ignore"):
        bad = np.flatnonzero(np.diff(np.asarray(times).astype(np.float32)) <= 0)
    return int(bad[0]) + 1 if bad.size else None


def time_problems(times: np.ndarray) -> list[Problem]:
    """The rules for key times: finite and within float32's range (glTF stores float32), the
    first >= 0, strictly increasing, and still strictly increasing once rounded to float32.

    Stops at the first time that is not finite or beyond float32 (VALUE_NOT_FINITE). At most
    one problem per rule (the first key that breaks it); the float32 rule is checked only
    when the times increase.
    """
    times = np.asarray(times, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        k = int(bad[0])
        return [Problem("VALUE_NOT_FINITE", f"key {k} time is {times[k]}", k, "input")]
    beyond = np.flatnonzero(np.abs(times) > FLOAT32_MAX)
    if beyond.size:
        k = int(beyond[0])
        return [
            Problem(
                "VALUE_NOT_FINITE",
                f"key {k} time {float(times[k])!r} s is outside the times glTF can store "
                f"(up to {FLOAT32_MAX:.8g} s, float32)",
                k,
                "input",
            )
        ]
    out = []
    if times.size and times[0] < 0:
        out.append(
            Problem(
                "TIME_NEGATIVE",
                f"first key time {times[0]:g} is negative; expected >= 0",
                0,
                "input",
            )
        )
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        k = int(back[0]) + 1
        out.append(
            Problem(
                "TIME_NOT_INCREASING",
                f"key {k} time {times[k]:g} is not after key {k - 1} time "
                f"{times[k - 1]:g}; expected strictly increasing times",
                k,
                "input",
            )
        )
        return out
    collision = float32_collision(times)
    if collision is not None:
        k = collision
        out.append(
            Problem(
                "TIME_DUPLICATE_FLOAT32",
                f"key {k} time {float(times[k])!r} s equals the previous key's "
                f"{float(times[k - 1])!r} s in float32",
                k,
                "input",
            )
        )
    return out


def _rows_finite_min_norm2(rows: np.ndarray) -> tuple[bool, float]:
    """Whether every value of `rows` (n, w) is finite (False also where a row's sum
    overflows: then look closer) and the smallest squared row norm (a row holding a NaN may
    be left out or give NaN: it is no zero key either way), in one pass: the fast path of
    the key checks, which every command runs on every key."""
    if rows.dtype == np.float64 and rows.flags.c_contiguous and rows.shape[1] > 0:
        from quatanim import _kernels

        return _kernels.rows_finite_min_norm2(rows, rows.shape[1])
    with np.errstate(all="ignore"):
        norm2 = np.einsum("ij,ij->i", rows, rows)
        return bool(np.isfinite(rows.sum())), float(norm2.min()) if norm2.size else math.inf


def value_finiteness_problem(values: np.ndarray) -> Problem | None:
    """VALUE_NOT_FINITE for the first key (row of `values`, shape (n, ...)) holding a NaN or
    infinity."""
    flat = np.asarray(values).reshape(len(values), -1)
    if _rows_finite_min_norm2(flat)[0]:
        return None
    bad = np.flatnonzero(~np.all(np.isfinite(flat), axis=1))
    if not bad.size:
        return None
    k = int(bad[0])
    return Problem("VALUE_NOT_FINITE", f"key {k} value is {flat[k].tolist()}", k, "output")


# -- rotation keys ------------------------------------------------------------------------
def sign_flips(keys: np.ndarray) -> np.ndarray:
    """Indices i where consecutive rotation keys i and i + 1 have a negative dot (opposite
    hemispheres: the stored signs disagree with the shortest arc), shape (m,)."""
    keys = np.asarray(keys)
    if len(keys) < 2:
        return np.zeros(0, dtype=np.intp)
    return np.flatnonzero(np.einsum("ij,ij->i", keys[1:], keys[:-1]) < 0)


@dataclass(frozen=True)
class RotationMeasures:
    """What `info` shows and `validate` checks about a rotation track's keys.

    Attributes
    ----------
    max_unit_deviation : float
        Largest | |q| - 1 | over the keys.
    worst_unit_key : int
        The key where it occurs.
    flips : ndarray of int
        `sign_flips` of the keys.
    steps_180 : ndarray of int
        Indices i where keys i and i + 1 are `STEP_180_DEG` or more apart.
    max_angular_speed : float
        Largest angular speed of the curve a glTF player shows, rad/s (0 for STEP or one
        key): per segment for LINEAR (slerp turns at a constant rate), measured on
        `SPEED_SAMPLES_PER_INTERVAL` samples per interval for CUBICSPLINE.
    fastest_segment : int
        The key interval where it occurs (its first key).
    """

    max_unit_deviation: float
    worst_unit_key: int
    flips: np.ndarray
    steps_180: np.ndarray
    max_angular_speed: float
    fastest_segment: int


#: A squared key norm above which a key is surely no zero key (the fast path of the checks).
_CLEARLY_NONZERO2 = (2 * ZERO_QUAT_NORM) ** 2


def zero_quat_problem(keys: np.ndarray) -> Problem | None:
    """QUAT_ZERO for the first key shorter than `ZERO_QUAT_NORM`."""
    keys = np.asarray(keys)
    if keys.size and _rows_finite_min_norm2(keys.reshape(-1, 4))[1] > _CLEARLY_NONZERO2:
        return None  # (no square roots; only squares near the limit need them)
    zero = np.flatnonzero(quat.norm(keys) < ZERO_QUAT_NORM)
    if not zero.size:
        return None
    k = int(zero[0])
    return Problem("QUAT_ZERO", f"key {k} is the zero quaternion", k, "output")


def rotation_key_problem(keys: np.ndarray) -> Problem | None:
    """`value_finiteness_problem`, else `zero_quat_problem`, of rotation keys (n, 4), with
    one pass over keys that are all finite and far from zero (the usual case)."""
    keys = np.asarray(keys)
    if keys.size:
        finite, min_norm2 = _rows_finite_min_norm2(keys.reshape(-1, 4))
        if finite and min_norm2 > _CLEARLY_NONZERO2:
            return None
    return value_finiteness_problem(keys) or zero_quat_problem(keys)


def measure_rotation(track: Track) -> RotationMeasures:
    """`RotationMeasures` of a rotation track whose keys are finite and nonzero."""
    keys = track.key_values
    off = np.abs(quat.norm(keys) - 1.0)
    worst = int(np.argmax(off))
    if track.key_count > 1:
        steps = np.degrees(quat.angle_between(keys[1:], keys[:-1]))
        half = np.flatnonzero(steps >= STEP_180_DEG)
    else:
        half = np.zeros(0, dtype=np.intp)
    speed, segment = max_angular_speed(track)
    return RotationMeasures(float(off[worst]), worst, sign_flips(keys), half, speed, segment)


def angular_speeds(track: Track) -> tuple[np.ndarray, np.ndarray]:
    """The angular speed (rad/s) of a rotation track's curve as a glTF player shows it.

    Returns ``(segments, speeds)``: for LINEAR one speed per key interval (slerp turns at a
    constant rate: angle / Δt); for CUBICSPLINE `SPEED_SAMPLES_PER_INTERVAL` per interval,
    measured between samples of the spec's normalized Hermite, each with the interval it lies
    in; STEP (and one key) turns at no finite rate between its jumps: empty arrays.
    Intervals of zero or negative length (broken input), and CUBICSPLINE samples next to
    where the curve passes through zero length, count as infinitely fast.
    """
    n = track.key_count
    if track.interpolation == "STEP" or n < 2:
        return np.zeros(0, dtype=np.intp), np.zeros(0)
    from quatanim import interp

    dt = np.diff(track.times)
    if not np.all(dt > 0):
        return np.arange(n - 1), np.where(dt > 0, 0.0, np.inf)
    if track.interpolation == "LINEAR":
        return np.arange(n - 1), interp.angular_speed(track.times, track.key_values)
    # Samples per interval, the last one shared with the next interval's first.
    m = SPEED_SAMPLES_PER_INTERVAL
    u = np.arange(m) / m
    t = np.append((track.times[:-1, None] + dt[:, None] * u).reshape(-1), track.times[-1])
    t = np.unique(t)  # float rounding may merge samples of a very short interval
    # The Hermite before normalizing: where it passes through zero length (keys of opposite
    # signs with zero tangents, as a CSV may hold them before sign fixing) no player can
    # normalize it, and the rotation turns at no finite rate there.
    raw = interp.sample_track(track.times, track.values, "CUBICSPLINE", t, path="translation")
    length = quat.norm(raw)
    defined = np.isfinite(length) & (length >= ZERO_QUAT_NORM)
    unit = np.where(defined[:, None], raw, [0.0, 0.0, 0.0, 1.0])
    q = unit / np.where(defined, length, 1.0)[:, None]
    speeds = interp.angular_speed(t, q)
    speeds[~(defined[:-1] & defined[1:])] = np.inf
    segments = np.searchsorted(track.times, t[:-1], side="right") - 1
    return np.minimum(segments, n - 2), speeds


def max_angular_speed(track: Track) -> tuple[float, int]:
    """Largest `angular_speeds` value (rad/s) and the key interval it lies in (0, 0 when the
    track never turns continuously)."""
    segments, speeds = angular_speeds(track)
    if not speeds.size:
        return 0.0, 0
    i = int(np.argmax(speeds))
    return float(speeds[i]), int(segments[i])


def rotation_problems(
    track: Track,
    *,
    unit_tolerance: float = KHRONOS_UNIT_THRESHOLD,
    max_angular_speed_deg: float | None = None,
    times_ok: bool = True,
    signless: bool = False,
) -> list[Problem]:
    """QUAT_ZERO (then nothing else), QUAT_NON_UNIT, SIGN_FLIP, STEP_180 and, with
    `max_angular_speed_deg` (deg/s) and increasing times (`times_ok`), ANGULAR_SPEED.
    `signless`: the keys are stored in a form that keeps no sign (meshopt's QUATERNION
    filter), so their flips are SIGN_FLIP_FILTERED instead, for LINEAR keys (slerp takes
    the shorter arc whatever the signs); a CUBICSPLINE track plays the signs it has (its
    Hermite is of the stored components), so its flips stay SIGN_FLIP. A STEP track holds
    each key and blends none: neither its signs nor 180° between keys change what plays."""
    signless = signless and track.interpolation == "LINEAR"
    blends = track.interpolation != "STEP"
    zero = zero_quat_problem(track.key_values)
    if zero is not None:
        return [zero]
    m = measure_rotation(track)
    out = []
    if m.max_unit_deviation > unit_tolerance:
        count = int(np.count_nonzero(np.abs(quat.norm(track.key_values) - 1.0) > unit_tolerance))
        out.append(
            Problem(
                "QUAT_NON_UNIT",
                f"{count} keys off unit length, worst key {m.worst_unit_key}: | |q| - 1 | = "
                f"{m.max_unit_deviation:.3g} > {unit_tolerance:g}",
                m.worst_unit_key,
                "output",
            )
        )
    if m.flips.size and blends:
        i = int(m.flips[0])
        out.append(
            Problem(
                "SIGN_FLIP_FILTERED" if signless else "SIGN_FLIP",
                f"{m.flips.size} consecutive key pairs with dot < 0, "
                f"first between keys {i} and {i + 1}"
                + (" (stored with the QUATERNION filter, which keeps no sign)" if signless else ""),
                i + 1,
                "output",
            )
        )
    if m.steps_180.size and blends:
        i = int(m.steps_180[0])
        out.append(
            Problem(
                "STEP_180",
                f"{m.steps_180.size} steps of 180° between keys, first between "
                f"keys {i} and {i + 1}",
                i + 1,
                "output",
            )
        )
    if max_angular_speed_deg is not None and times_ok:
        speed = math.degrees(m.max_angular_speed)
        if speed > max_angular_speed_deg:
            i = m.fastest_segment
            out.append(
                Problem(
                    "ANGULAR_SPEED",
                    f"{speed:.4g} deg/s between keys {i} and {i + 1} "
                    f"(limit {max_angular_speed_deg:g})",
                    i + 1,
                    "output",
                )
            )
    return out


# -- whole channels -----------------------------------------------------------------------
def default_rest(path: str, width: int) -> np.ndarray:
    """The value of a node property that no channel and no node field sets (glTF)."""
    if path == "rotation":
        return np.array([0.0, 0.0, 0.0, 1.0])
    if path == "scale":
        return np.ones(3)
    return np.zeros(width)


def loop_seam_problem(track: Track, tolerance_deg: float) -> Problem | None:
    """LOOP_SEAM when the last key differs from the first (rotations: by more than
    `tolerance_deg`; other paths: beyond 1e-6 absolute and relative)."""
    keys = track.key_values
    n = track.key_count
    if n < 2:
        return None
    if track.path == "rotation":
        seam = float(np.degrees(quat.angle_between(keys[0], keys[-1])))
        if seam > tolerance_deg:
            return Problem("LOOP_SEAM", f"last key is {seam:.4g}° from the first", n - 1, "output")
        return None
    if not np.allclose(keys[0], keys[-1], atol=1e-6, rtol=1e-6):
        return Problem(
            "LOOP_SEAM",
            f"last key {keys[-1].tolist()} differs from the first {keys[0].tolist()}",
            n - 1,
            "output",
        )
    return None


def constancy_problem(track: Track, rest: Any = None) -> Problem | None:
    """NO_EFFECT_TRACK for a constant channel equal to the node's `rest` value (None: the
    glTF default), CONSTANT_TRACK for any other constant channel of 2 keys or more."""
    keys = track.key_values
    n = track.key_count
    if n < 2:
        return None
    default = default_rest(track.path, keys.shape[1])
    rest_value = np.asarray(rest if rest is not None else default, dtype=float)
    if track.path == "rotation":
        unit = quat.normalize(keys)
        constant = bool(np.all(np.degrees(quat.angle_between(unit, unit[0])) < CONSTANT_ANGLE_DEG))
        effect = (
            constant
            and rest_value.shape == (4,)
            and float(np.degrees(quat.angle_between(unit[0], rest_value))) < CONSTANT_ANGLE_DEG
        )
    else:
        constant = bool(np.all(keys == keys[0]))
        effect = (
            constant
            and rest_value.shape == keys[0].shape
            and bool(np.allclose(keys[0], rest_value, atol=1e-9))
        )
    if effect:
        return Problem("NO_EFFECT_TRACK", f"all {n} keys equal the node's rest {track.path}")
    if constant:
        return Problem("CONSTANT_TRACK", f"all {n} keys are equal")
    return None


@dataclass(frozen=True)
class KeyRules:
    """The thresholds of the key checks (`quatanim validate`'s options)."""

    unit_tolerance: float = KHRONOS_UNIT_THRESHOLD
    max_angular_speed_deg: float | None = None  # deg/s
    loop: bool = False
    loop_tolerance_deg: float = 0.1


def value_problems(
    track: Track,
    rules: KeyRules = KeyRules(),
    *,
    rest: Any = None,
    times_ok: bool = True,
    signless: bool = False,
) -> list[Problem]:
    """The rules on one channel's key values: finite, rotation keys (`rotation_problems`,
    `signless` as there), loop seam (with `rules.loop`) and constancy (`constancy_problem`
    against `rest`). A non-finite value or a zero quaternion stops the checks. `times_ok`
    says the key times broke no rule (angular speed is not measured otherwise)."""
    values = value_finiteness_problem(track.key_values)
    if values is not None:
        return [values]
    out = []
    if track.path == "rotation":
        out = rotation_problems(
            track,
            unit_tolerance=rules.unit_tolerance,
            max_angular_speed_deg=rules.max_angular_speed_deg,
            times_ok=times_ok,
            signless=signless,
        )
        if any(p.code == "QUAT_ZERO" for p in out):
            return out
    if rules.loop:
        seam = loop_seam_problem(track, rules.loop_tolerance_deg)
        if seam is not None:
            out.append(seam)
    constant = constancy_problem(track, rest)
    if constant is not None:
        out.append(constant)
    return out


def track_problems(
    track: Track, rules: KeyRules = KeyRules(), *, rest: Any = None
) -> list[Problem]:
    """Every key rule on one channel: `time_problems`, then `value_problems` (unless a time
    is not finite)."""
    out = time_problems(track.times)
    if any(p.code == "VALUE_NOT_FINITE" for p in out):
        return out
    return out + value_problems(track, rules, rest=rest, times_ok=not out)


@dataclass(frozen=True)
class Located:
    """A `Problem` with its place: a JSON pointer (glTF) or a line (CSV), the channel
    (node name, path) and the key time when it is about a key."""

    problem: Problem
    pointer: str | None = None
    line: int | None = None
    node: str | None = None
    path: str | None = None
    time: float | None = None


# -- glTF structure -----------------------------------------------------------------------
#: The accessor type of a sampler output, per target path.
OUTPUT_TYPE = {"rotation": "VEC4", "translation": "VEC3", "scale": "VEC3", "weights": "SCALAR"}
#: Component types allowed for sampler outputs per path (glTF 2.0 + KHR_mesh_quantization).
OUTPUT_COMPONENT_TYPES = {
    "rotation": (5126, 5120, 5121, 5122, 5123),  # integers normalized (spec 3.11)
    "translation": (5126, 5120, 5121, 5122, 5123),
    "scale": (5126, 5120, 5121, 5122, 5123),
    "weights": (5126, 5120, 5121, 5122, 5123),
}
FLOAT = 5126


def input_type_problem(accessor: dict[str, Any], index: Any) -> Problem | None:
    """OUTPUT_TYPE_INVALID unless a sampler input is SCALAR float (key times)."""
    if accessor.get("type") == "SCALAR" and accessor.get("componentType") == FLOAT:
        return None
    return Problem(
        "OUTPUT_TYPE_INVALID",
        f"accessor {index} is {accessor.get('type')}/{accessor.get('componentType')}; "
        "expected SCALAR float (5126) times",
        part="input",
    )


def input_bounds_problem(accessor: dict[str, Any], index: Any, times: np.ndarray) -> Problem | None:
    """INPUT_BOUNDS_MISMATCH when a sampler input's declared min or max (one number each,
    where given) is not the least or greatest of its finite key times, both as float32."""
    finite = np.asarray(times, dtype=np.float64)
    finite = finite[np.isfinite(finite)]
    if not finite.size:
        return None
    for bound, actual in (("min", finite.min()), ("max", finite.max())):
        declared = accessor.get(bound)
        if not (
            isinstance(declared, list)
            and len(declared) == 1
            and isinstance(declared[0], (int, float))
            and not isinstance(declared[0], bool)
        ):
            continue
        if np.float32(declared[0]) != np.float32(actual):
            return Problem(
                "INPUT_BOUNDS_MISMATCH",
                f"accessor {index} declares {bound} {declared[0]!r}; its keys' {bound} is "
                f"{float(np.float32(actual))!r}",
                part="input",
            )
    return None


def output_type_problem(path: str, accessor: dict[str, Any], index: Any) -> Problem | None:
    """OUTPUT_TYPE_INVALID unless a sampler output has the type and component type its
    target path allows (rotations: float or normalized integers)."""
    ctype = accessor.get("componentType")
    if (
        accessor.get("type") == OUTPUT_TYPE[path]
        and ctype in OUTPUT_COMPONENT_TYPES[path]
        and (ctype == FLOAT or accessor.get("normalized", False) or path != "rotation")
    ):
        return None
    return Problem(
        "OUTPUT_TYPE_INVALID",
        f"accessor {index} is {accessor.get('type')}/{ctype}; expected "
        f"{OUTPUT_TYPE[path]} float or normalized integer for {path}",
        part="output",
    )


def target_path_problem(path: Any) -> Problem | None:
    """TARGET_PATH_INVALID unless `path` is a glTF channel path (or KHR_animation_pointer's
    "pointer")."""
    if path in ("translation", "rotation", "scale", "weights", "pointer"):
        return None
    return Problem(
        "TARGET_PATH_INVALID",
        f"target path {path!r}; expected translation, rotation, scale, weights or pointer",
    )


def target_node_problem(node: dict[str, Any], index: Any) -> Problem | None:
    """TARGET_NODE_MATRIX when an animated node defines a matrix."""
    if "matrix" not in node:
        return None
    return Problem(
        "TARGET_NODE_MATRIX",
        f"node {index} has a matrix; an animated node must use translation, rotation and scale",
    )


def morph_count(doc_nodes: list[Any], meshes: list[Any], node: Any) -> int | None:
    """How many morph targets the mesh of node `node` has (its first primitive's; the spec
    requires every primitive to have as many), or None when it has no mesh or targets."""
    item = doc_nodes[node] if isinstance(node, int) and 0 <= node < len(doc_nodes) else None
    mesh = item.get("mesh") if isinstance(item, dict) else None
    if not isinstance(mesh, int) or isinstance(mesh, bool) or not 0 <= mesh < len(meshes):
        return None
    primitives = meshes[mesh].get("primitives") if isinstance(meshes[mesh], dict) else None
    if not isinstance(primitives, list) or not primitives or not isinstance(primitives[0], dict):
        return None
    targets = primitives[0].get("targets")
    return len(targets) if isinstance(targets, list) and targets else None


def morph_weights_problem(width: int, morphs: int | None, node: Any) -> Problem | None:
    """WEIGHTS_WITHOUT_MORPHS or WEIGHTS_COUNT_MISMATCH for a weights channel of `width`
    weights per key on node `node`, whose mesh has `morphs` morph targets."""
    if morphs is None:
        return Problem(
            "WEIGHTS_WITHOUT_MORPHS",
            f"node {node} has no mesh with morph targets for its weights to drive",
        )
    if width != morphs:
        return Problem(
            "WEIGHTS_COUNT_MISMATCH",
            f"{width} weights per key; node {node}'s mesh has {morphs} morph targets",
            part="output",
        )
    return None


def stride_problem(views: list[Any], accessor: dict[str, Any], index: Any) -> Problem | None:
    """ACCESSOR_STRIDED when a sampler accessor's buffer view defines byteStride."""
    view = accessor.get("bufferView")
    if not isinstance(view, int) or isinstance(view, bool) or not 0 <= view < len(views):
        return None
    if not isinstance(views[view], dict) or "byteStride" not in views[view]:
        return None
    return Problem(
        "ACCESSOR_STRIDED",
        f"accessor {index} is in buffer view {view}, which has a byteStride; animation "
        "accessors must be tightly packed",
    )


def output_width(
    path: str, interpolation: str, keys: int, count: int
) -> tuple[int, Problem | None]:
    """Components per key of a sampler output of `count` elements for `keys` key times, or
    OUTPUT_COUNT_MISMATCH (CUBICSPLINE holds in-tangent, value, out-tangent per key;
    weights hold one element per morph target per value)."""
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    if path == "weights":
        if count % (keys * per_key):
            return 0, Problem(
                "OUTPUT_COUNT_MISMATCH",
                f"{count} weights are not a multiple of {keys * per_key} "
                f"({keys} keys{' x 3 for CUBICSPLINE' if per_key == 3 else ''})",
                part="output",
            )
        return count // (keys * per_key), None
    if count != keys * per_key:
        return 0, Problem(
            "OUTPUT_COUNT_MISMATCH",
            f"{count} values for {keys} keys; expected {keys * per_key}"
            f"{' (in-tangent, value, out-tangent per key)' if per_key == 3 else ''}",
            part="output",
        )
    return PATH_WIDTH[path], None


def interpolation_problem(interpolation: Any) -> Problem | None:
    if interpolation in ("LINEAR", "STEP", "CUBICSPLINE"):
        return None
    return Problem(
        "INTERPOLATION_INVALID",
        f"unknown interpolation {interpolation!r}; expected LINEAR, STEP or CUBICSPLINE",
    )


def node_problems(nodes: Sequence[Any]) -> list[Problem]:
    """The node hierarchy must be a forest: every child index exists (NODE_CHILD_MISSING),
    no node is listed as a child twice (NODE_PARENT_MULTIPLE), and no node is its own
    descendant (NODE_LOOP, once per edge that closes a cycle). Pointers name the offending
    ``children`` entry. Linear in the number of nodes and children."""
    out: list[Problem] = []
    count = len(nodes)
    listed: dict[int, int] = {}  # child -> the node that listed it first
    edges: list[list[tuple[int, int]]] = [[] for _ in range(count)]  # (child, position)
    for i, node in enumerate(nodes):
        children = node.get("children", []) if isinstance(node, dict) else []
        if not isinstance(children, list):
            continue
        for j, child in enumerate(children):
            ptr = f"/nodes/{i}/children/{j}"
            if not isinstance(child, int) or isinstance(child, bool) or not 0 <= child < count:
                out.append(
                    Problem(
                        "NODE_CHILD_MISSING",
                        f"child {child!r} does not exist ({count} nodes)",
                        pointer=ptr,
                    )
                )
                continue
            if child in listed:
                first = listed[child]
                out.append(
                    Problem(
                        "NODE_PARENT_MULTIPLE",
                        f"node {child} is listed twice among node {i}'s children"
                        if first == i
                        else f"node {child} is already a child of node {first}",
                        pointer=ptr,
                    )
                )
            else:
                listed[child] = i
            edges[i].append((child, j))
    # Cycles: an iterative depth-first walk over the child edges; an edge to a node on the
    # current path closes a cycle.
    state = [0] * count  # 0 unvisited, 1 on the current path, 2 done
    for root in range(count):
        if state[root]:
            continue
        path: list[int] = [root]
        position: list[int] = [0]
        state[root] = 1
        while path:
            node = path[-1]
            if position[-1] == len(edges[node]):
                state[node] = 2
                path.pop()
                position.pop()
                continue
            child, j = edges[node][position[-1]]
            position[-1] += 1
            if state[child] == 0:
                state[child] = 1
                path.append(child)
                position.append(0)
            elif state[child] == 1:
                loop = path[path.index(child) :] + [child]
                out.append(
                    Problem(
                        "NODE_LOOP",
                        f"node {child} is its own child"
                        if child == node
                        else f"nodes {' -> '.join(map(str, loop))} form a cycle; expected a tree",
                        pointer=f"/nodes/{node}/children/{j}",
                    )
                )
    return out
