"""CSV keyframe files, step 3: a rotation group's numbers → quaternion keys.

One function per representation, each over all keys of one channel at once:

- `quaternions`: ``qx,qy,qz,qw`` as written (zero is an error; normalizing is an
  operation, `quatanim.ops.normalize_clip_rotations`);
- `angles_to_quaternions`: Euler angles (``rx,ry,rz`` in any order, ``e1,e2,e3``),
  the lecture's heading-pitch-roll, and axis-angle, densified in angle space first where
  consecutive keys are 180° or more apart (so the keyed spin survives slerp);
- `matrices_to_quaternions`: 3×3 rotations or 4×4 affine transforms, projected to the
  nearest rotation within a tolerance.

Errors are `RowError`s naming the key (the caller knows its line). Nothing here reads files.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quatanim import convert, limits, quat
from quatanim.checks import float32_collision
from quatanim.io.csv_layout import ROTATION_GROUPS

#: Default largest ‖MᵀM − I‖_F accepted before a matrix is called "not a rotation".
DEFAULT_MATRIX_TOLERANCE = 1e-2
#: Consecutive angle keys whose angle-space path (sum of |Δangle|) is at least this long ...
DENSIFY_THRESHOLD_DEG = 180.0
#: ... are split into pieces no longer than this, so slerp between them keeps the direction.
DENSIFY_PIECE_DEG = 90.0


class RowError(ValueError):
    """A rotation group's numbers are not a rotation at key `key` (None: not one key's
    fault, e.g. the Euler order); `code` is its `quatanim.checks` code, if any."""

    def __init__(self, key: int | None, message: str, code: str | None = None) -> None:
        super().__init__(message)
        self.key = key
        self.message = message
        self.code = code


@dataclass
class Decoded:
    """A rotation channel decoded: key times (densified ones included), quaternions
    (x, y, z, w; shape (n, 4)), and what a user should hear about (`notes`); for 4×4
    matrices also the translation (n, 3); for Euler keys the distance (degrees) of every
    written key from gimbal lock (`gimbal`, one per input key)."""

    times: np.ndarray
    quats: np.ndarray
    translation: np.ndarray | None = None
    scale: np.ndarray | None = None
    gimbal: np.ndarray | None = None
    added: int = 0
    notes: tuple[str, ...] = ()


def quaternions(values: np.ndarray, prefix: str = "") -> np.ndarray:
    """``qx,qy,qz,qw`` keys (n, 4) as written, refusing the zero quaternion."""
    bad = np.flatnonzero(quat.norm(values) < 1e-12)
    if bad.size:
        raise RowError(
            int(bad[0]),
            f"{prefix}qx,qy,qz,qw is the zero quaternion; expected a rotation (nonzero)",
            "QUAT_ZERO",
        )
    return values


def angles_to_quaternions(
    kind: str,
    times: np.ndarray,
    values: np.ndarray,
    *,
    seq: str,
    order: str,
    radians: bool,
    densify: bool,
    interpolation: str,
    prefix: str = "",
    target: str = "",
    budget: limits.KeyBudget | None = None,
    lines: Sequence[int] | None = None,
) -> Decoded:
    """Euler (``kind`` "euler": rx,ry,rz; "euler-seq": e1,e2,e3), heading-pitch-roll
    ("hpr": Rz(h)·Rx(p)·Ry(r), intrinsic ZXY) or axis-angle ("axis-angle": ax,ay,az,angle)
    keys, shape (n, 3) or (n, 4), degrees unless `radians` → quaternions.

    `seq` is the resolved Euler sequence of `order` (as the user wrote it, for messages).
    With `densify` and LINEAR keys, intervals whose angle-space path is
    `DENSIFY_THRESHOLD_DEG` or longer get keys every `DENSIFY_PIECE_DEG` (see
    `densify_angles`), within `quatanim.limits` (per key interval, and the file's key
    `budget`, which this takes from; `lines` are the CSV lines of the keys, for messages).
    """
    if kind == "axis-angle":
        axes = values[:, :3]
        axis_norm = row_norms(axes)
        angles = values[:, 3] if radians else np.radians(values[:, 3])
        bad = np.flatnonzero((axis_norm < 1e-12) & (angles != 0))
        if bad.size:
            raise RowError(
                int(bad[0]),
                f"{prefix}ax,ay,az is the zero vector with a nonzero angle; expected an axis",
            )
        safe = np.where(axis_norm[:, None] < 1e-12, [[1.0, 0.0, 0.0]], axes)
        # Rotation vectors: linear interpolation between them keeps a fixed axis.
        params = safe / row_norms(safe)[:, None] * angles[:, None]
        seq = ""
    elif kind == "hpr":
        params = values if radians else np.radians(values)
        seq = "ZXY"
    else:
        params = values if radians else np.radians(values)
        if kind == "euler":
            if len(set(seq.lower())) != 3:
                raise RowError(
                    None,
                    f"--order {order!r} repeats an axis; rx,ry,rz need three different axes "
                    "(use e1,e2,e3 columns for proper Euler sequences)",
                )
            # rx,ry,rz are angles about x, y, z: reorder them into the sequence's order.
            params = params[:, ["xyz".index(a) for a in seq.lower()]]
    gimbal = gimbal_distance_deg(seq, params) if kind != "axis-angle" else None
    added = 0
    if densify and interpolation == "LINEAR" and len(times) > 1:
        times, params, added = _densify(
            kind, seq, prefix, target, radians, times, params, budget, lines
        )
    if kind == "axis-angle":
        quats = convert.quat_from_rotvec(params)
    else:
        quats = convert.quat_from_euler(params, seq)
    return Decoded(times, quats, gimbal=gimbal, added=added)


def _densify(
    kind: str,
    seq: str,
    prefix: str,
    target: str,
    radians: bool,
    times: np.ndarray,
    params: np.ndarray,
    budget: limits.KeyBudget | None,
    lines: Sequence[int] | None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """`densify_angles`, within `quatanim.limits` (per key interval, and the file's key
    budget, which this takes from) and with key times float32 can still tell apart."""
    pieces = densify_pieces(params)
    added = float(np.sum(pieces - 1.0))
    if not added:
        return times, params, 0

    def where(i: int) -> str:
        """Where key interval i starts: its CSV line, else its key."""
        return f"line {lines[i]}" if lines is not None else f"key {i}"

    def column(i: int) -> str:
        """The column whose step dominates key interval i."""
        if kind == "axis-angle":
            return f"column '{prefix}angle'"
        members = ROTATION_GROUPS[kind]
        if kind == "euler":  # params are in the sequence's order
            members = tuple(f"r{a}" for a in seq.lower())
        with np.errstate(over="ignore"):
            j = int(np.argmax(np.abs(params[i + 1] - params[i])))
        return f"column '{prefix}{members[j]}'"

    instead = "use `convert --no-densify` to join the keys by the shortest arc instead"
    over = np.flatnonzero(~(pieces <= limits.MAX_INTERVAL_KEYS))
    if over.size:
        i = int(over[0])
        with np.errstate(over="ignore"):
            step = float(np.abs(params[i + 1] - params[i]).sum())
        if not math.isfinite(step):
            shown = f"more than {sys.float_info.max:.6g}"
        else:
            shown = f"{step if radians else math.degrees(step):.6g}"
        shown += " rad" if radians else "°"
        turns = limits.MAX_INTERVAL_KEYS * DENSIFY_PIECE_DEG / 360
        error = limits.exceeded(
            "",
            None,
            f"{column(i)}: the step of {shown} from {where(i)}, densified into pieces of at "
            f"most {DENSIFY_PIECE_DEG:g}°, would make {limits.format_count(pieces[i])} keys",
            f"{limits.interval_limit_text()} (a spin of {turns:,.0f} turns)",
            instead,
        )
        raise RowError(i + 1, error.message)
    if budget is None:
        budget = limits.KeyBudget("")
    line: int | None = None
    what = f"densifying target '{target}'"
    if budget.used + added > budget.limit:
        # Name the key interval where the file's budget runs out.
        i = int(np.argmax(budget.used + np.cumsum(pieces - 1.0) > budget.limit))
        line = lines[i + 1] if lines is not None else None
        what = f"{column(i)}: {what} (up to the step from {where(i)})"
    budget.take(added, where=line, what=what, instead=instead)
    new_t, new_p, n_added = densify_angles(times, params, pieces)
    k = float32_collision(new_t)
    if k is not None:
        ends = np.cumsum(pieces)  # index in new_t of each interval's end key
        i = int(np.searchsorted(ends, k))
        raise RowError(
            i + 1,
            f"{column(i)}: densifying the step from {where(i)} into "
            f"{int(pieces[i]):,} pieces puts keys {(times[i + 1] - times[i]) / pieces[i]:.3g} "
            f"s apart, closer than float32 (as glTF stores times) can tell apart near "
            f"{float(new_t[k]):.6g} s; {instead}",
        )
    return new_t, new_p, n_added


def row_norms(a: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row, also for components so large that their squares
    overflow (1e200): those rows are scaled by their largest component first."""
    with np.errstate(over="ignore"):
        norms = np.linalg.norm(a, axis=1)
    big = ~np.isfinite(norms) & np.isfinite(a).all(axis=1)
    if big.any():
        scale = np.max(np.abs(a[big]), axis=1)
        norms[big] = scale * np.linalg.norm(a[big] / scale[:, None], axis=1)
    return norms


def gimbal_distance_deg(seq: str, params: np.ndarray) -> np.ndarray:
    """Distance (degrees) of each key's middle angle (radians, shape (n, 3) in the order of
    `seq`) from the sequence's gimbal lock: ±90° for Tait-Bryan sequences (xyz...), 0° and
    180° for proper ones (zxz...)."""
    middle = np.degrees(np.abs(np.asarray(params)[:, 1])) % 360.0
    middle = np.minimum(middle, 360.0 - middle)  # fold into [0, 180]
    if seq[0].lower() == seq[2].lower():
        return np.minimum(middle, 180.0 - middle)
    return np.abs(90.0 - middle)


def matrices_to_quaternions(
    flat: np.ndarray,
    *,
    four: bool,
    tolerance: float,
    label: str,
    lines: Sequence[int] | None = None,
) -> Decoded:
    """Row-major 3×3 (``four`` False: shape (n, 9)) or 4×4 affine (n, 16) matrices →
    quaternions of their nearest rotations, and for 4×4 the translation column and the
    scale: a 4×4 is T·R·S as glTF composes a node, so its 3×3 part's column lengths are the
    scale (`Decoded.scale`, None when all are 1 within 1e-9) and the columns divided by them
    the rotation.

    A matrix (its rotation part, for 4×4) whose ‖MᵀM − I‖ exceeds `tolerance`, with a
    determinant <= 0, or a 4×4 whose bottom row is not 0,0,0,1, is an error; a projection
    beyond 1e-9 is noted (`label` names the channel there, `lines` the CSV line of each
    key)."""
    n = flat.shape[0]
    if four:
        m4 = flat.reshape(n, 4, 4)
        bottom = m4[:, 3, :]
        bad = np.flatnonzero(np.max(np.abs(bottom - [0.0, 0.0, 0.0, 1.0]), axis=1) > 1e-6)
        if bad.size:
            row = ",".join(f"{v:g}" for v in bottom[bad[0]])
            raise RowError(
                int(bad[0]), f"m30..m33 is {row}; expected 0,0,0,1 (an affine transform)"
            )
        m3, trans = m4[:, :3, :3], m4[:, :3, 3].copy()
        lengths = np.linalg.norm(m3, axis=1)  # (n, 3): of each column
        if np.any(lengths == 0.0) or not np.all(np.isfinite(lengths)):
            first = int(np.flatnonzero(~(np.all(lengths > 0, axis=1)))[0])
            raise RowError(first, "a column of the 3x3 part is zero; expected a scale above 0")
        scale = lengths if np.max(np.abs(lengths - 1.0)) > 1e-9 else None
        if scale is not None:
            m3 = m3 / lengths[:, None, :]
    else:
        m3, trans, scale = flat.reshape(n, 3, 3), np.zeros((n, 3)), None
    try:
        nearest = convert.nearest_rotation(m3)
    except convert.MatrixError as exc:
        key = int(exc.index[0]) if exc.index else 0
        raise RowError(key, f"{exc}; expected a rotation matrix") from None
    residual = np.asarray(nearest.residual).reshape(-1)
    worst = int(np.argmax(residual))
    if residual[worst] > tolerance:
        raise RowError(
            worst,
            f"matrix is not orthonormal (‖MᵀM − I‖ = {residual[worst]:.3g} > {tolerance:g}); "
            "expected a rotation matrix (raise --matrix-tolerance to project it)",
        )
    notes: tuple[str, ...] = ()
    if residual[worst] > 1e-9:
        angle = float(np.degrees(np.max(nearest.correction_angle)))
        where = f"line {lines[worst]}" if lines is not None else f"key {worst}"
        notes = (
            f"{label}: projected matrices to the nearest rotation (largest residual "
            f"{residual[worst]:.3g} at {where}, largest correction {angle:.3g}°)",
        )
    quats = convert.quat_from_matrix(nearest.matrix)
    return Decoded(np.empty(0), quats, translation=trans, scale=scale, notes=notes)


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
