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


def render(reports: list[FileReport], fmt: str) -> str:
    if fmt == "json":
        return json.dumps(as_document(reports), indent=2, ensure_ascii=False) + "\n"
    if fmt == "junit":
        return _junit(reports)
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


def _junit(reports: list[FileReport]) -> str:
    """One test case per file; a failure element per error or warning finding."""
    failures = sum(1 for r in reports if r.count(ERROR) or r.count(WARNING))
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<testsuites name="quatanim validate" tests="{len(reports)}" failures="{failures}">',
        f'  <testsuite name="quatanim validate" tests="{len(reports)}" failures="{failures}">',
    ]
    for r in reports:
        out.append(f'    <testcase classname="quatanim.validate" name={quoteattr(r.file)}>')
        for f in r.findings:
            if f.severity == INFO:
                continue
            where = f.location()
            text = f"{f.code}: {f.message}" + (f" ({where})" if where else "")
            tag = "error" if f.code == "FILE_UNREADABLE" else "failure"
            out.append(
                f"      <{tag} type={quoteattr(f.code)} message={quoteattr(text)}>"
                f"{escape(f.severity)}</{tag}>"
            )
        infos = [f for f in r.findings if f.severity == INFO]
        if infos:
            body = "\n".join(f"{f.code}: {f.message} ({f.location()})" for f in infos)
            out.append(f"      <system-out>{escape(body)}</system-out>")
        out.append("    </testcase>")
    out += ["  </testsuite>", "</testsuites>"]
    return "\n".join(out) + "\n"
