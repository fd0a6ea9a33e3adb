"""Rendering `quatanim validate` results: text for people, JSON and JUnit XML for machines.

JSON schema (deterministic: no timestamps, files in input order, findings in check order)::

    {"validator": "quatanim <version>",
     "summary": {"files": int, "errors": int, "warnings": int, "infos": int,
                 "unreadable": int},
     "files": [{"file": str, "readable": bool,
                "errors": int, "warnings": int, "infos": int,
                "findings": [{"code": str, "severity": "error" | "warning" | "info",
                              "message": str, "pointer"?: str, "line"?: int,
                              "node"?: str, "path"?: str, "time"?: float,
                              "distance"?: {"animation": str | null, "tolerance": float,
                                            "bound": float,
                                            "bound_kind": "rigorous" | "proxy",
                                            "proxy": float, "measured": float,
                                            "joint": str, "vertex": int | null,
                                            "time": float}}]}]}

(`distance`: on DISTANCE_* findings with --reference; see docs/VALIDATION.md.)
"""

from __future__ import annotations

import json
import re
from typing import Any
from xml.sax.saxutils import escape, quoteattr

from quatanim import __version__
from quatanim.validate import ERROR, INFO, WARNING, FileReport


def exit_code(reports: list[FileReport], *, strict: bool) -> int:
    """2 if a file could not be read, 1 if errors (or warnings when strict), else 0."""
    if any(not r.readable for r in reports):
        return 2
    if any(r.count(ERROR) for r in reports):
        return 1
    if strict and any(r.count(WARNING) for r in reports):
        return 1
    return 0


def as_document(reports: list[FileReport]) -> dict[str, Any]:
    return {
        "validator": f"quatanim {__version__}",
        "summary": {
            "files": len(reports),
            "errors": sum(r.count(ERROR) for r in reports),
            "warnings": sum(r.count(WARNING) for r in reports),
            "infos": sum(r.count(INFO) for r in reports),
            "unreadable": sum(1 for r in reports if not r.readable),
        },
        "files": [
            {
                "file": r.file,
                "readable": r.readable,
                "errors": r.count(ERROR),
                "warnings": r.count(WARNING),
                "infos": r.count(INFO),
                "findings": [f.as_dict() for f in r.findings],
            }
            for r in reports
        ],
    }


def render(reports: list[FileReport], fmt: str, *, strict: bool = False) -> str:
    """The report in `fmt` (text, json, junit); `strict`: warnings fail, as in `exit_code`."""
    if fmt == "json":
        return json.dumps(as_document(reports), indent=2, ensure_ascii=False) + "\n"
    if fmt == "junit":
        return _junit(reports, strict=strict)
    return _text(reports)


def _text(reports: list[FileReport]) -> str:
    lines = []
    for r in reports:
        status = (
            "ok"
            if not r.findings
            else (f"{r.count(ERROR)} errors, {r.count(WARNING)} warnings, {r.count(INFO)} infos")
        )
        lines.append(f"{r.file}: {status}")
        for f in r.findings:
            where = f.location()
            lines.append(
                f"  {f.severity:<7} {f.code}: {f.message}" + (f" ({where})" if where else "")
            )
    doc = as_document(reports)["summary"]
    lines.append(
        f"{doc['files']} files: {doc['errors']} errors, {doc['warnings']} warnings, "
        f"{doc['infos']} infos" + (f", {doc['unreadable']} unreadable" if doc["unreadable"] else "")
    )
    return "\n".join(lines) + "\n"


def _junit(reports: list[FileReport], *, strict: bool = False) -> str:
    """One test case per file: an <error> per unreadable file, a <failure> per error finding
    (and per warning when `strict`, as `exit_code` counts them); the other findings go to
    the case's <system-out>. A CI report is red exactly when the exit code is not 0."""
    failing = {ERROR, WARNING} if strict else {ERROR}

    def tag(f: Any) -> str | None:
        if f.code == "FILE_UNREADABLE":
            return "error"
        return "failure" if f.severity in failing else None

    failures = sum(1 for r in reports if any(tag(f) == "failure" for f in r.findings))
    errors = sum(1 for r in reports if any(tag(f) == "error" for f in r.findings))
    counts = f'tests="{len(reports)}" failures="{failures}" errors="{errors}"'
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<testsuites name="quatanim validate" {counts}>',
        f'  <testsuite name="quatanim validate" {counts}>',
    ]
    for r in reports:
        out.append(f'    <testcase classname="quatanim.validate" name={_attr(r.file)}>')
        rest = []
        for f in r.findings:
            where = f.location()
            text = f"{f.code}: {f.message}" + (f" ({where})" if where else "")
            kind = tag(f)
            if kind is None:
                rest.append(f"{f.severity} {text}")
                continue
            out.append(
                f"      <{kind} type={_attr(f.code)} message={_attr(text)}>"
                f"{_text_node(f.severity)}</{kind}>"
            )
        if rest:
            out.append(f"      <system-out>{_text_node(chr(10).join(rest))}</system-out>")
        out.append("    </testcase>")
    out += ["  </testsuite>", "</testsuites>"]
    return "\n".join(out) + "\n"


#: Characters XML 1.0 cannot hold even escaped (controls other than tab, newline, return).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


def _xml_safe(text: str) -> str:
    """`text` with the characters XML cannot hold written as \\xNN."""
    return _NOT_XML.sub(lambda m: f"\\x{ord(m.group()):02x}", text)


def _attr(text: str) -> str:
    return quoteattr(_xml_safe(text))


def _text_node(text: str) -> str:
    return escape(_xml_safe(text))
