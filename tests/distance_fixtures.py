"""Fixtures shared by the distance-tolerance tests (one resample of Fox per session)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from quatanim.cli import main

from .conftest import ASSETS

FOX = ASSETS / "Fox" / "Fox.glb"


@pytest.fixture(scope="session")
def fox_distance(tmp_path_factory) -> tuple[Path, dict]:
    """Fox resampled within 0.1% of its size (`--distance-tolerance 0.1%`), and its
    --report."""
    out = tmp_path_factory.mktemp("fox_distance") / "fox.glb"
    report = out.with_suffix(".json")
    args = ["resample", FOX, "-o", out, "--distance-tolerance", "0.1%", "--report", report]
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out, json.loads(report.read_text())
