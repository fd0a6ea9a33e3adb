"""`quatanim validate`: animation checks for CI, with stable codes, severities and places.

Every finding has an UPPER_SNAKE code from `REGISTRY` (its severity and what it means), a
message, and a location: a JSON pointer for glTF (``/animations/0/samplers/3/output``) or a
line for CSV, plus the channel (node, path) and the key time when it is about a key.

Severities: what breaks playback or the spec is an **error**; what some players render
wrong is a **warning**; the rest is **info**. Exit codes: 0 no errors, 1 errors (or
warnings with ``strict``), 2 a file could not be read or a usage error.

With a reference (``ValidateOptions.reference`` and ``distance_tolerance``), each file is
also compared with it on the posed model (`quatanim.compare`): the hierarchy and the
animations must match (REFERENCE_MISMATCH), and per animation the displacement of every
point a viewer sees is certified within the distance (DISTANCE_CERTIFIED, info), measured
beyond it (DISTANCE_EXCEEDED) or neither (DISTANCE_UNCERTIFIED). Both of the latter are
errors: exit code 0 then means "proved within the distance", which is what a CI gate on a
processed asset needs; the message says how far the bound and the measurement are.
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
    from quatanim.compare import Comparison, Model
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
    #: With --reference: the comparison's figures (`quatanim.compare.Comparison.as_dict`).
    distance: dict[str, Any] | None = None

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
        if self.distance is not None:
            out["distance"] = self.distance
        return out

    def location(self) -> str:
        where = (
            self.pointer
            if self.pointer is not None
            else (f"line {self.line}" if self.line is not None else "")
        )
        channel = (
            ""
            if self.node is None
            else f" {self.node}" + (f" {self.path}" if self.path is not None else "")
        )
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
    #: A file every input is compared with on the posed model (needs `distance_tolerance`).
    reference: str | None = None
    #: The largest displacement allowed: scene units, or a share of the reference's model
    #: size ("0.1%").
    distance_tolerance: str | None = None
    #: Shell points around nodes without geometry (default: 1% of the model's size).
    shell_distance: str | None = None
    #: Compare with the reference's animation of this name only (see `compare.pair`).
    animation: str | None = None

    def __post_init__(self) -> None:
        from quatanim.options import parse_length

        unknown = sorted(self.ignore - set(REGISTRY))
        if unknown:
            raise OptionError(f"--ignore: unknown code {unknown[0]}; see docs/VALIDATION.md")
        if self.reference is not None and self.distance_tolerance is None:
            raise OptionError(
                "--reference needs --distance-tolerance (how far the posed model may move)"
            )
        if self.distance_tolerance is not None:
            if self.reference is None:
                raise OptionError(
                    "--distance-tolerance needs --reference (the file to measure against)"
                )
            parse_length(self.distance_tolerance, "--distance-tolerance")
        if self.shell_distance is not None:
            if self.distance_tolerance is None:
                raise OptionError("--shell-distance needs --reference and --distance-tolerance")
            parse_length(self.shell_distance, "--shell-distance")
        if self.animation is not None and self.reference is None:
            raise OptionError("--animation needs --reference (whose animation to compare with)")


@dataclass
class Reference:
    """The file inputs are compared with: its posed `model`, and the distance in scene
    units (`tolerance`; `share_of` the model size when it was given as a percentage)."""

    model: Model
    tolerance: float
    share_of: float | None = None


def read_reference(options: ValidateOptions) -> Reference:
    """Read `options.reference` (raises `QuatanimError` when it cannot be read, or when a
    percentage tolerance meets a model without size)."""
    from quatanim import compare
    from quatanim.options import parse_length

    assert options.reference is not None and options.distance_tolerance is not None
    csv, bvh = _posing_options(options)
    model = compare.read_model(options.reference, csv, bvh, shell=options.shell_distance)
    _, relative = parse_length(options.distance_tolerance, "--distance-tolerance")
    target = compare.tolerance(options.distance_tolerance, model)
    compare.check_shell(options.reference, model.bodies)
    return Reference(model, target, model.size if relative else None)


def _posing_options(options: ValidateOptions) -> tuple[Any, Any]:
    """How to read files for posing: as every other command reads them (CSV and BVH keys
    densified where Euler angles step 180° or more, as a converted file plays)."""
    from quatanim.io.csv_read import CsvOptions
    from quatanim.options import BvhOptions

    return (
        dataclasses.replace(options.csv or CsvOptions(), densify=True),
        dataclasses.replace(options.bvh or BvhOptions(), densify=True),
    )


@dataclass
class FileReport:
    file: str
    findings: list[Finding] = field(default_factory=list)
    readable: bool = True

    def count(self, severity: str) -> int:
        return sum(1 for f in self.findings if f.severity == severity)


def validate_files(paths: list[str], options: ValidateOptions) -> list[FileReport]:
    """`validate_file` for every path, the reference (if any) read once."""
    reference = read_reference(options) if options.reference is not None else None
    return [validate_file(path, options, reference=reference) for path in paths]


def validate_file(
    path: str, options: ValidateOptions, *, reference: Reference | None = None
) -> FileReport:
    """Run every check on one file (glTF, CSV or BVH); with `options.reference`, compare it
    with the reference too (`reference`: already read by `read_reference`, else read here;
    a reference that cannot be read raises)."""
    if options.reference is not None and reference is None:
        reference = read_reference(options)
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
    if reference is not None and report.readable:
        report.findings.extend(_reference_findings(path, options, reference))
    report.findings = [f for f in report.findings if f.code not in options.ignore]
    return report


# -- against a reference ------------------------------------------------------------------
def _reference_findings(path: str, options: ValidateOptions, ref: Reference) -> list[Finding]:
    """REFERENCE_MISMATCH, then per matched animation DISTANCE_EXCEEDED,
    DISTANCE_UNCERTIFIED or DISTANCE_CERTIFIED (see the module docstring)."""
    from quatanim import compare, pipeline

    gltf = pipeline.file_kind(path) == "gltf"
    model = ref.model
    try:
        clips, doc = pipeline.read_clips(path, *_posing_options(options))
        skeleton = compare.model_skeleton(doc, clips)
    except QuatanimError as exc:
        return [
            Finding(
                "DISTANCE_UNCERTIFIED",
                f"the posed model could not be compared with the reference {model.path}: {exc}",
                path,
            )
        ]
    pairing = compare.pair(model, skeleton, clips, options.animation, rests=doc is not None)
    if pairing.hierarchy:
        more = len(pairing.hierarchy) - 1
        return [
            Finding(
                "REFERENCE_MISMATCH",
                f"the node hierarchy differs from the reference {model.path}'s: "
                f"{pairing.hierarchy[0]}" + (f" (and {more} more differences)" if more else ""),
                path,
                "/nodes" if gltf else None,
            )
        ]
    out = [
        Finding("REFERENCE_MISMATCH", f"{problem} ({model.path})", path)
        for problem in pairing.animations
    ]
    for r, clip in pairing.pairs:
        label = compare.clip_label(model.clips[r], r)
        pointer = (
            f"/animations/{clip.source_index}" if gltf and clip.source_index is not None else None
        )
        try:
            found = compare.compare_clips(
                model.skeleton, model.bodies, model.clips[r], clip, ref.tolerance, index=r
            )
        except (QuatanimError, ValueError) as exc:
            out.append(
                Finding(
                    "DISTANCE_UNCERTIFIED",
                    f"animation {label}: the posed model could not be compared: {exc}",
                    path,
                    pointer,
                )
            )
            continue
        code, message = _verdict(found, ref)
        out.append(
            Finding(
                code,
                f"animation {label}: {message}",
                path,
                pointer,
                node=found.joint if found.measured > 0 else None,
                time=found.time if found.measured > 0 else None,
                distance=found.as_dict(),
            )
        )
    return out


def _verdict(c: Comparison, ref: Reference) -> tuple[str, str]:
    """The code and message of one animation's comparison."""
    where = (
        f"vertex {c.vertex} of {c.joint}" if c.vertex is not None else f"a shell point of {c.joint}"
    )
    share = (
        f" ({100 * c.tolerance / ref.share_of:.3g}% of the reference's size {ref.share_of:.4g})"
        if ref.share_of
        else ""
    )
    tolerance = f"the tolerance {c.tolerance:.4g}{share}"
    proxy = (
        f"; the bound includes a proxy part of {c.proxy:.3g} ({c.proxies} CUBICSPLINE or "
        "non-unit rotation channel(s) compared through dense piecewise-linear proxies)"
        if c.proxies
        else ""
    )
    measured = f"{c.measured:.4g} at {where}, t={c.time:.6g} s" if c.measured > 0 else "0"
    if c.measured > c.tolerance:
        return (
            "DISTANCE_EXCEEDED",
            f"displacement measured {measured} exceeds {tolerance} "
            f"(certified bound {c.bound:.4g}){proxy}",
        )
    if not c.bound <= c.tolerance:  # NaN too: a bound that is no number proves nothing
        return (
            "DISTANCE_UNCERTIFIED",
            f"certified bound {c.bound:.4g} is above {tolerance}, measured {measured}: "
            f"not proved within the tolerance{proxy}",
        )
    return (
        "DISTANCE_CERTIFIED",
        f"displacement <= {c.bound:.4g} at every instant, measured {measured}; "
        f"within {tolerance}{proxy}",
    )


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
    from quatanim.io.gltf_rewrite import UNKNOWN_EXTENSION, unknown_required_extensions

    doc = load_gltf(path)
    nodes = doc.items("nodes")
    for i, name in unknown_required_extensions(doc):
        message = UNKNOWN_EXTENSION.format(name=name)
        report.findings.append(
            Finding("EXTENSION_UNKNOWN", message, path, f"/extensionsRequired/{i}")
        )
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
                track,
                options.rules,
                rest=node.get(track.path),
                times_ok=times_ok,
                signless=_quaternion_filtered(doc, src.output_accessor),
            ):
                report.findings.append(_key_finding(problem, path, sptr, track))
    _validate_pointer_rotations(doc, path, options, report)


def _key_finding(problem: checks.Problem, path: str, sptr: str, track: Track) -> Finding:
    """A value rule's finding on a glTF channel's track, at its sampler (`sptr`): the
    channel named by its target and path, the key by its time."""
    return Finding(
        problem.code,
        problem.message,
        path,
        f"{sptr}/{problem.part or 'output'}",
        node=track.target,
        path=track.path,
        time=_key_time(track, problem.key),
    )


def _validate_pointer_rotations(
    doc: Any, path: str, options: ValidateOptions, report: FileReport
) -> None:
    """The rotation key rules on KHR_animation_pointer channels that animate a node's
    rotation (``/nodes/N/rotation``), as on node channels; a sampler they cannot read is
    a finding with the reader's code."""
    from quatanim.io.gltf_pointer import pointer_tracks

    animations = doc.items("animations")
    for a in range(len(animations)):
        try:
            pointed = pointer_tracks(doc, a)
        except InputError as exc:
            where = exc.where if isinstance(exc.where, str) else f"/animations/{a}"
            report.findings.append(
                Finding(exc.code or "ACCESSOR_INVALID", exc.message, path, where)
            )
            continue
        for item in pointed:
            track = item.track
            if track.path != "rotation":
                continue
            sptr = f"/animations/{a}/samplers/{item.sampler}"
            output = animations[a]["samplers"][item.sampler].get("output")
            for problem in checks.value_problems(
                track, options.rules, signless=_quaternion_filtered(doc, output)
            ):
                report.findings.append(_key_finding(problem, path, sptr, track))


def _quaternion_filtered(doc: Any, accessor: int) -> bool:
    """Whether accessor `accessor` is stored in a buffer view with meshopt's QUATERNION
    filter (whose decoded keys carry no sign of their own)."""
    from quatanim.io.gltf_bytes import accessor_compression

    found = accessor_compression(doc, accessor)
    return found is not None and found[1].get("filter") == "QUATERNION"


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
