"""`quatanim validate`: animation checks for CI, with stable codes, severities and places.

Every finding has an UPPER_SNAKE code from `REGISTRY` (its severity and what it means), a
message, and a location: a JSON pointer for glTF (``/animations/0/samplers/3/output``) or a
line for CSV, plus the channel (node, path) and the key time when it is about a key.

Severities: what breaks playback or the spec is an **error**; what some players render
wrong is a **warning**; the rest is **info**. Exit codes: 0 no errors, 1 errors (or
warnings with ``strict``), 2 a file could not be read or a usage error.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from quatanim import checks
from quatanim.checks import ERROR, INFO, WARNING, KeyRules, Located
from quatanim.errors import InputError, OptionError, QuatanimError
from quatanim.model import Track

if TYPE_CHECKING:
    from quatanim.io.csv_read import CsvOptions
    from quatanim.options import BvhOptions

__all__ = ["ERROR", "INFO", "WARNING", "REGISTRY", "Finding", "FileReport", "ValidateOptions"]

#: Codes, severities and meanings (the registry lives with the rules, in quatanim.checks).
REGISTRY = checks.REGISTRY
IssueType = checks.IssueType
KHRONOS_UNIT_THRESHOLD = checks.KHRONOS_UNIT_THRESHOLD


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
    """What `validate_file` checks: the key rules' thresholds, gimbal proximity for CSV
    Euler keys, how CSV inputs are read (`csv`: order, units, frame rate, matrix
    tolerance) and BVH inputs (`bvh`: scale, positions), and codes to leave out."""

    rules: KeyRules = KeyRules()
    gimbal_tolerance_deg: float = 1.0
    csv: CsvOptions | None = None
    bvh: BvhOptions | None = None
    ignore: frozenset[str] = frozenset()

    def __post_init__(self) -> None:
        unknown = sorted(self.ignore - set(REGISTRY))
        if unknown:
            raise OptionError(f"--ignore: unknown code {unknown[0]}; see docs/VALIDATION.md")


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
        elif ext == ".bvh":
            _validate_bvh(path, options, report)
        else:
            raise InputError(
                path,
                None,
                f"unsupported file type {ext or '(none)'}; expected .glb, .gltf, .csv or .bvh",
            )
    except QuatanimError as exc:
        report.readable = False
        report.findings.append(Finding("FILE_UNREADABLE", str(exc), path))
    report.findings = [f for f in report.findings if f.code not in options.ignore]
    return report


def _finding(file: str, located: Located) -> Finding:
    p = located.problem
    return Finding(
        p.code,
        p.message,
        file,
        located.pointer,
        located.line,
        located.node,
        located.path,
        located.time,
    )


def _key_time(track: Track, key: int | None) -> float | None:
    if key is None:
        return None
    value = float(track.times[key])
    return value if value == value and abs(value) != float("inf") else None


# -- glTF ---------------------------------------------------------------------------------
def _validate_gltf(path: str, options: ValidateOptions, report: FileReport) -> None:
    """Every problem the reader records (structure, accessors, key times), the node
    hierarchy, then the key value rules on every channel it could read."""
    from quatanim.io.gltf_doc import load_gltf
    from quatanim.io.gltf_read import read_clips_collecting

    doc = load_gltf(path)
    nodes = doc.items("nodes")
    for problem in checks.node_problems(nodes):
        report.findings.append(_finding(path, Located(problem, problem.pointer)))
    clips, found = read_clips_collecting(doc)
    report.findings.extend(_finding(path, located) for located in found)
    bad_times = {
        (located.pointer, located.node, located.path)
        for located in found
        if located.problem.part == "input"
    }
    for clip in clips:
        for track in clip.tracks:
            src = track.source
            assert src is not None and track.node is not None
            sptr = f"/animations/{src.animation}/samplers/{src.sampler}"
            times_ok = (f"{sptr}/input", track.target, track.path) not in bad_times
            node = nodes[track.node]
            for problem in checks.value_problems(
                track, options.rules, rest=node.get(track.path), times_ok=times_ok
            ):
                report.findings.append(
                    Finding(
                        problem.code,
                        problem.message,
                        path,
                        f"{sptr}/{problem.part or 'output'}",
                        node=track.target,
                        path=track.path,
                        time=_key_time(track, problem.key),
                    )
                )


# -- CSV ----------------------------------------------------------------------------------
def _validate_csv(path: str, options: ValidateOptions, report: FileReport) -> None:
    """CSV: a problem the reader stops at becomes a finding with its line; then the key
    rules on every channel (rotation keys as written, before sign fixing), and gimbal
    proximity of Euler keys for the CSV options' order."""
    from quatanim.io.csv_read import CsvOptions, read_csv_with_details

    # Keys as written: densified keys would have no line of their own.
    csv_options = dataclasses.replace(options.csv or CsvOptions(), densify=False)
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
            for problem in checks.track_problems(track, options.rules):
                key = problem.key
                line = lines[key if key is not None else 0] if lines else None
                report.findings.append(
                    Finding(
                        problem.code,
                        problem.message,
                        path,
                        line=line,
                        node=track.target,
                        path=track.path,
                        time=_key_time(track, key),
                    )
                )
    for target, line, distance in details.gimbal:
        if distance <= options.gimbal_tolerance_deg:
            report.findings.append(
                Finding(
                    "GIMBAL_PROXIMITY",
                    f"middle Euler angle is {distance:.3g}° from gimbal lock for "
                    f"order {csv_options.order} (limit {options.gimbal_tolerance_deg:g}°)",
                    path,
                    line=line,
                    node=target,
                    path="rotation",
                )
            )


# -- BVH ----------------------------------------------------------------------------------
def _validate_bvh(path: str, options: ValidateOptions, report: FileReport) -> None:
    """BVH: what the reader warns about (BVH_FRAME_COUNT), a problem it stops at with its
    code (key times from the Frame Time), then the key rules on every channel as read
    (frames as written: no densification; quaternions sign-fixed, since the file holds
    Euler angles, not quaternion signs). Findings about a key name its frame's line."""
    from quatanim.io.bvh_read import read_bvh
    from quatanim.ops import fix_clip_signs
    from quatanim.options import BvhOptions

    bvh_options = dataclasses.replace(options.bvh or BvhOptions(), densify=False)
    try:
        clips, doc = read_bvh(path, bvh_options)
    except InputError as exc:
        if exc.code is None:
            raise
        line = exc.where if isinstance(exc.where, int) else None
        report.findings.append(Finding(exc.code, exc.message, path, line=line))
        return
    for problem, line in doc.problems:
        report.findings.append(Finding(problem.code, problem.message, path, line=line))
    lines = doc.frame_lines.tolist()
    for clip in clips:
        for track in fix_clip_signs(clip).tracks:
            for problem in checks.track_problems(track, options.rules):
                key = problem.key
                report.findings.append(
                    Finding(
                        problem.code,
                        problem.message,
                        path,
                        line=lines[key if key is not None else 0],
                        node=track.target,
                        path=track.path,
                        time=_key_time(track, key),
                    )
                )
