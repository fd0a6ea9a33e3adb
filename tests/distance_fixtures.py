"""Fixtures shared by the distance-tolerance tests (one resample of Fox per session).

Test modules bind the fixture to a name of their own (``fox_distance =
distance_fixtures.fox_distance``); pytest then sets it up once per module, so the work is
memoized here on the session's base folder."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from quatanim.cli import main

from .conftest import ASSETS

FOX = ASSETS / "Fox" / "Fox.glb"


@functools.cache
def _fox_distance(folder: Path) -> tuple[Path, str]:
    folder.mkdir(exist_ok=True)
    out = folder / "fox.glb"
    report = out.with_suffix(".json")
    args = ["resample", FOX, "-o", out, "--distance-tolerance", "0.1%", "--report", report]
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out, report.read_text()


@pytest.fixture(scope="module")
def fox_distance(tmp_path_factory) -> tuple[Path, dict]:
    """Fox resampled within 0.1% of its size (`--distance-tolerance 0.1%`), and its
    --report."""
    out, report = _fox_distance(tmp_path_factory.getbasetemp() / "fox_distance")
    return out, json.loads(report)
