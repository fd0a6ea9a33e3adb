"""`quatanim validate`: animation checks for CI, with stable codes, severities and places.

Every finding has an UPPER_SNAKE code from `REGISTRY` (its severity and what it means), a
message, and a location: a JSON pointer for glTF (``/animations/0/samplers/3/output``) or a
line for CSV, plus the channel (node, path) and the key time when it is about a key.

Severities: what breaks playback or the spec is an **error**; what some players render
wrong is a **warning**; the rest is **info**. Exit codes: 0 no errors, 1 errors (or
warnings with ``strict``), 2 a file could not be read or a usage error.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quatanim import quat
from quatanim.errors import InputError, QuatanimError
from quatanim.model import PATH_WIDTH, PATHS, float32_collision

ERROR, WARNING, INFO = "error", "warning", "info"

#: The Khronos glTF-Validator's unit-length threshold for animation quaternions
#: ("slightly greater than the maximum error from signed 8-bit quantization").
KHRONOS_UNIT_THRESHOLD = 0.00769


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
            "OUTPUT_COUNT_MISMATCH",
            ERROR,
            "A sampler output has the wrong number of values for its keys "
            "(CUBICSPLINE needs three per key).",
        ),
        IssueType(
            "OUTPUT_TYPE_INVALID",
            ERROR,
            "A sampler output accessor has the wrong type for its path.",
        ),
        IssueType("TARGET_NODE_MISSING", ERROR, "A channel targets a node that does not exist."),
        IssueType("SAMPLER_MISSING", ERROR, "A channel names a sampler that does not exist."),
        IssueType(
            "DUPLICATE_TARGET",
            ERROR,
            "Two channels of one animation target the same node and path.",
        ),
        IssueType(
            "QUAT_NON_UNIT", ERROR, "A rotation key is not unit length (beyond the threshold)."
        ),
        IssueType("QUAT_ZERO", ERROR, "A rotation key is the zero quaternion."),
        IssueType(
            "SIGN_FLIP",
            WARNING,
            "Consecutive rotation keys are on opposite hemispheres (dot < 0): nlerp "
            "players that do not pick the short arc turn the long way.",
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
        IssueType("CONSTANT_TRACK", INFO, "All keys of a channel are equal."),
        IssueType(
            "NO_EFFECT_TRACK",
            INFO,
            "A constant channel equal to the node's rest pose: it changes nothing.",
        ),
    ]
}


@dataclass
class Finding:
    code: str
    message: str
    file: str
    pointer: str | None = None
    line: int | None = None
    node: str | None = None
    path: str | None = None
    time: float | None = None

    @property
    def severity(self) -> str:
        return REGISTRY[self.code].severity

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "code": self.code,
            "severity": self.severity,
            "message": self.message,
        }
        if self.pointer is not None:
            out["pointer"] = self.pointer
        if self.line is not None:
            out["line"] = self.line
        if self.node is not None:
            out["node"] = self.node
        if self.path is not None:
            out["path"] = self.path
        if self.time is not None:
            out["time"] = self.time
        return out

    def location(self) -> str:
        where = (
            self.pointer
            if self.pointer is not None
            else (f"line {self.line}" if self.line is not None else "")
        )
        channel = f" {self.node} {self.path}" if self.node is not None else ""
        when = f" t={self.time:g}s" if self.time is not None else ""
        return f"{where}{channel}{when}".strip()


@dataclass(frozen=True)
class ValidateOptions:
    unit_tolerance: float = KHRONOS_UNIT_THRESHOLD
    max_angular_speed: float | None = None  # deg/s
    loop: bool = False
    loop_tolerance_deg: float = 0.1
    gimbal_tolerance_deg: float = 1.0
    order: str = "xyz"
    radians: bool = False
    fps: float | None = None
    ignore: frozenset[str] = frozenset()


@dataclass
class FileReport:
    file: str
    findings: list[Finding] = field(default_factory=list)
    readable: bool = True

    def count(self, severity: str) -> int:
        return sum(1 for f in self.findings if f.severity == severity)


def validate_file(path: str, options: ValidateOptions) -> FileReport:
    """Run every check on one file (glTF or CSV)."""
    report = FileReport(path)
    ext = os.path.splitext(path)[1].lower()
    try:
        if ext in (".glb", ".gltf"):
            _validate_gltf(path, options, report)
        elif ext == ".csv":
            _validate_csv(path, options, report)
        else:
            raise InputError(
                path, None, f"unsupported file type {ext or '(none)'}; expected .glb, .gltf or .csv"
            )
    except QuatanimError as exc:
        report.readable = False
        report.findings.append(Finding("FILE_UNREADABLE", str(exc), path))
    report.findings = [f for f in report.findings if f.code not in options.ignore]
    return report


# -- glTF ---------------------------------------------------------------------------------
def _validate_gltf(path: str, options: ValidateOptions, report: FileReport) -> None:
    from quatanim.io.gltf_doc import load_gltf

    doc = load_gltf(path)
    nodes = doc.items("nodes")
    add = report.findings.append
    for ai, anim in enumerate(doc.items("animations")):
        aptr = f"/animations/{ai}"
        if not isinstance(anim, dict):
            add(Finding("ACCESSOR_INVALID", "animation is not an object", path, aptr))
            continue
        samplers = anim.get("samplers", [])
        seen: dict[tuple[Any, str], int] = {}
        for ci, channel in enumerate(anim.get("channels", [])):
            cptr = f"{aptr}/channels/{ci}"
            target = channel.get("target", {}) if isinstance(channel, dict) else {}
            node, tpath = target.get("node"), target.get("path")
            if tpath not in PATHS or node is None:
                continue
            if not isinstance(node, int) or not 0 <= node < len(nodes):
                add(
                    Finding(
                        "TARGET_NODE_MISSING",
                        f"node {node!r} does not exist ({len(nodes)} nodes)",
                        path,
                        f"{cptr}/target/node",
                        path=tpath,
                    )
                )
                continue
            name = nodes[node].get("name") or f"#{node}"
            if (node, tpath) in seen:
                add(
                    Finding(
                        "DUPLICATE_TARGET",
                        f"also targeted by channel {seen[(node, tpath)]}",
                        path,
                        cptr,
                        node=name,
                        path=tpath,
                    )
                )
            seen[(node, tpath)] = ci
            si = channel.get("sampler")
            if not isinstance(si, int) or not 0 <= si < len(samplers):
                add(
                    Finding(
                        "SAMPLER_MISSING",
                        f"sampler {si!r} does not exist",
                        path,
                        f"{cptr}/sampler",
                        node=name,
                        path=tpath,
                    )
                )
                continue
            _check_sampler(
                doc, path, ai, si, samplers[si], name, tpath, nodes[node], options, report
            )


def _check_sampler(
    doc: Any,
    path: str,
    ai: int,
    si: int,
    sampler: dict[str, Any],
    name: str,
    tpath: str,
    node: dict[str, Any],
    options: ValidateOptions,
    report: FileReport,
) -> None:
    add = report.findings.append
    sptr = f"/animations/{ai}/samplers/{si}"
    where: dict[str, Any] = {"node": name, "path": tpath}
    interpolation = sampler.get("interpolation", "LINEAR")
    try:
        in_acc = doc.get("accessors", sampler.get("input"), f"{sptr}/input")
        out_acc = doc.get("accessors", sampler.get("output"), f"{sptr}/output")
    except InputError as exc:
        add(Finding("ACCESSOR_INVALID", exc.message, path, str(exc.where), **where))
        return
    if "min" not in in_acc or "max" not in in_acc:
        add(
            Finding(
                "INPUT_WITHOUT_BOUNDS",
                f"input accessor {sampler['input']} has no min/max",
                path,
                f"{sptr}/input",
                **where,
            )
        )
    want = {"rotation": "VEC4", "translation": "VEC3", "scale": "VEC3", "weights": "SCALAR"}
    if out_acc.get("type") != want[tpath]:
        add(
            Finding(
                "OUTPUT_TYPE_INVALID",
                f"output accessor is {out_acc.get('type')}; expected {want[tpath]} for {tpath}",
                path,
                f"{sptr}/output",
                **where,
            )
        )
        return
    try:
        times = _raw_floats(doc, sampler["input"], f"{sptr}/input")[:, 0]
        values = _raw_floats(doc, sampler["output"], f"{sptr}/output")
    except InputError as exc:
        add(Finding("ACCESSOR_INVALID", exc.message, path, str(exc.where), **where))
        return
    per_key = 3 if interpolation == "CUBICSPLINE" else 1
    n = len(times)
    if tpath == "weights":
        ok = values.shape[0] % (n * per_key) == 0
        width = values.shape[0] // (n * per_key) if ok else 0
    else:
        ok = values.shape[0] == n * per_key
        width = PATH_WIDTH[tpath]
    if not ok:
        add(
            Finding(
                "OUTPUT_COUNT_MISMATCH",
                f"{values.shape[0]} output values for {n} keys; "
                f"expected {n * per_key}{' per weight' if tpath == 'weights' else ''}",
                path,
                f"{sptr}/output",
                **where,
            )
        )
        return
    keys = values.reshape(n, per_key, width)[:, 1 if per_key == 3 else 0, :]
    check_keys(
        times,
        keys,
        tpath,
        interpolation,
        options,
        report,
        lambda part: f"{sptr}/{part}",
        None,
        name,
        rest=node.get(tpath),
        float64_times=None,
    )


def _raw_floats(doc: Any, index: int, pointer: str) -> np.ndarray:
    """Decode an accessor without the reader's NaN rejection (validate reports NaN itself)."""
    try:
        return doc.read_accessor(index, pointer)
    except InputError as exc:
        if "NaN or infinite" not in exc.message:
            raise
    acc = doc.json["accessors"][index]
    from quatanim.io.gltf_doc import COMPONENT_DTYPES, TYPE_WIDTH

    dtype = COMPONENT_DTYPES[acc["componentType"]]
    width = TYPE_WIDTH[acc["type"]]
    data = doc.buffer_view_bytes(acc["bufferView"])
    flat = np.frombuffer(
        data, dtype=dtype, count=acc["count"] * width, offset=acc.get("byteOffset", 0)
    )
    return flat.reshape(acc["count"], width).astype(np.float64)


# -- the checks on keys -------------------------------------------------------------------
def check_keys(
    times: np.ndarray,
    keys: np.ndarray,
    tpath: str,
    interpolation: str,
    options: ValidateOptions,
    report: FileReport,
    pointer: Any,
    lines: list[int] | None,
    name: str,
    *,
    rest: Any,
    float64_times: np.ndarray | None,
) -> None:
    """Checks on one channel's key times and key values (shape (n, k))."""
    add = report.findings.append
    file = report.file

    def loc(part: str, i: int | None) -> dict[str, Any]:
        out: dict[str, Any] = {"node": name, "path": tpath}
        if lines is not None:
            out["line"] = lines[i] if i is not None else lines[0]
        else:
            out["pointer"] = pointer(part)
        if i is not None and math.isfinite(times[i]):
            out["time"] = float(times[i])
        return out

    bad_t = np.flatnonzero(~np.isfinite(times))
    if bad_t.size:
        add(
            Finding(
                "VALUE_NOT_FINITE",
                f"key {bad_t[0]} time is {times[bad_t[0]]}",
                file,
                **loc("input", int(bad_t[0])),
            )
        )
        return
    bad_v = np.flatnonzero(~np.all(np.isfinite(keys), axis=1))
    if bad_v.size:
        add(
            Finding(
                "VALUE_NOT_FINITE",
                f"key {bad_v[0]} value is {keys[bad_v[0]].tolist()}",
                file,
                **loc("output", int(bad_v[0])),
            )
        )
        return
    if times[0] < 0:
        add(
            Finding(
                "TIME_NEGATIVE",
                f"first key time {times[0]:g} s is negative",
                file,
                **loc("input", 0),
            )
        )
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        i = int(back[0]) + 1
        add(
            Finding(
                "TIME_NOT_INCREASING",
                f"key {i} time {times[i]:g} s is not after key {i - 1} time {times[i - 1]:g} s",
                file,
                **loc("input", i),
            )
        )
    elif float64_times is not None:
        k = float32_collision(float64_times)
        if k is not None:
            add(
                Finding(
                    "TIME_DUPLICATE_FLOAT32",
                    f"key {k} time {float(float64_times[k])!r} s equals "
                    f"the previous key's {float(float64_times[k - 1])!r} s in float32",
                    file,
                    **loc("input", k),
                )
            )
    n = len(times)
    if tpath == "rotation":
        norms = quat.norm(keys)
        zero = np.flatnonzero(norms < 1e-12)
        if zero.size:
            add(
                Finding(
                    "QUAT_ZERO",
                    f"key {zero[0]} is the zero quaternion",
                    file,
                    **loc("output", int(zero[0])),
                )
            )
            return
        off = np.abs(norms - 1.0)
        worst = int(np.argmax(off))
        if off[worst] > options.unit_tolerance:
            add(
                Finding(
                    "QUAT_NON_UNIT",
                    f"{int(np.count_nonzero(off > options.unit_tolerance))} "
                    f"keys off unit length, worst key {worst}: | |q| - 1 | = "
                    f"{off[worst]:.3g} > {options.unit_tolerance:g}",
                    file,
                    **loc("output", worst),
                )
            )
        unit = keys / norms[:, None]
        if n > 1:
            dots = quat.dot(unit[1:], unit[:-1])
            flips = np.flatnonzero(dots < 0)
            if flips.size:
                add(
                    Finding(
                        "SIGN_FLIP",
                        f"{flips.size} consecutive key pairs with dot < 0, "
                        f"first between keys {flips[0]} and {flips[0] + 1}",
                        file,
                        **loc("output", int(flips[0]) + 1),
                    )
                )
            steps = np.degrees(quat.angle_between(unit[1:], unit[:-1]))
            half = np.flatnonzero(steps >= 179.99)
            if half.size:
                add(
                    Finding(
                        "STEP_180",
                        f"{half.size} steps of 180° between keys, first between "
                        f"keys {half[0]} and {half[0] + 1}",
                        file,
                        **loc("output", int(half[0]) + 1),
                    )
                )
            if options.max_angular_speed is not None and interpolation != "STEP":
                dt = np.diff(times)
                with np.errstate(divide="ignore", invalid="ignore"):
                    speed = np.where(dt > 0, steps / dt, np.inf)
                fast = np.flatnonzero(speed > options.max_angular_speed)
                if fast.size:
                    i = int(fast[np.argmax(speed[fast])])
                    add(
                        Finding(
                            "ANGULAR_SPEED",
                            f"{speed[i]:.4g} deg/s between keys {i} and "
                            f"{i + 1} (limit {options.max_angular_speed:g})",
                            file,
                            **loc("output", i + 1),
                        )
                    )
            if options.loop:
                seam = float(np.degrees(quat.angle_between(unit[0], unit[-1])))
                if seam > options.loop_tolerance_deg:
                    add(
                        Finding(
                            "LOOP_SEAM",
                            f"last key is {seam:.4g}° from the first",
                            file,
                            **loc("output", n - 1),
                        )
                    )
        constant = n > 1 and bool(np.all(np.degrees(quat.angle_between(unit, unit[0])) < 1e-6))
        rest_value = np.asarray(rest if rest is not None else [0, 0, 0, 1.0], dtype=float)
        effect = constant and float(np.degrees(quat.angle_between(unit[0], rest_value))) < 1e-6
    else:
        if options.loop and n > 1 and not np.allclose(keys[0], keys[-1], atol=1e-6, rtol=1e-6):
            add(
                Finding(
                    "LOOP_SEAM",
                    f"last key {keys[-1].tolist()} differs from the first {keys[0].tolist()}",
                    file,
                    **loc("output", n - 1),
                )
            )
        constant = n > 1 and bool(np.all(keys == keys[0]))
        default = [1.0, 1.0, 1.0] if tpath == "scale" else [0.0] * keys.shape[1]
        rest_value = np.asarray(rest if rest is not None else default, dtype=float)
        effect = (
            constant
            and rest_value.shape == keys[0].shape
            and bool(np.allclose(keys[0], rest_value, atol=1e-9))
        )
    if effect:
        add(
            Finding(
                "NO_EFFECT_TRACK",
                f"all {n} keys equal the node's rest {tpath}",
                file,
                **loc("output", None),
            )
        )
    elif constant:
        add(Finding("CONSTANT_TRACK", f"all {n} keys are equal", file, **loc("output", None)))


# -- CSV ----------------------------------------------------------------------------------
def _validate_csv(path: str, options: ValidateOptions, report: FileReport) -> None:
    """CSV: a problem the reader stops at becomes a finding with its line; then the key
    checks on every channel, and gimbal proximity of Euler keys for the given order."""
    from quatanim.io.csv_read import CsvOptions, read_csv_with_details

    csv_options = CsvOptions(
        order=options.order, radians=options.radians, fps=options.fps, densify=False
    )
    try:
        clips, details = read_csv_with_details(path, csv_options)
    except InputError as exc:
        if exc.code is None:
            raise
        line = exc.where if isinstance(exc.where, int) else None
        report.findings.append(Finding(exc.code, exc.message, path, line=line))
        return
    for clip in clips:
        for track in clip.tracks:
            lines = details.key_lines.get((clip.name or "", track.target, track.path))
            keys = track.key_values
            raw = details.raw_quats.get((clip.name or "", track.target))
            if track.path == "rotation" and raw is not None and len(raw) == len(keys):
                keys = raw  # the keys as written: the reader sign-fixes and normalizes them
            check_keys(
                track.times,
                keys,
                track.path,
                track.interpolation,
                options,
                report,
                None,
                lines or [0] * track.key_count,
                track.target,
                rest=None,
                float64_times=track.times,
            )
    near = [
        (target, line, d) for target, line, d in details.gimbal if d <= options.gimbal_tolerance_deg
    ]
    for target, line, distance in near:
        report.findings.append(
            Finding(
                "GIMBAL_PROXIMITY",
                f"middle Euler angle is {distance:.3g}° from gimbal lock for "
                f"order {options.order} (limit {options.gimbal_tolerance_deg:g}°)",
                path,
                line=line,
                node=target,
                path="rotation",
            )
        )
