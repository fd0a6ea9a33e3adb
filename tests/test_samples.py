"""The sample pipeline (`make -C samples -j2`) runs, is complete, and is a no-op on rerun."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pytest

from .conftest import ROOT, SAMPLES


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
def test_samples_makefile_parallel_and_idempotent(tmp_path: Path):
    work = tmp_path / "samples"
    shutil.copytree(SAMPLES, work, ignore=shutil.ignore_patterns("out"))
    quatanim = ROOT / ".venv" / "bin" / "quatanim"
    cmd = ["make", "-C", str(work), "-j2", f"QUATANIM={quatanim}"]
    first = subprocess.run(cmd, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    out = work / "out"
    for name in ("walk", "arm", "spin"):
        assert (out / f"{name}.glb").is_file() and (out / f"{name}.small.glb").is_file()
        report = json.loads((out / f"{name}.report.json").read_text())
        assert all(r["max_error"] <= 0.1 for r in report["channels"] if r["path"] == "rotation")
    assert (out / "arm.gltf").is_file() and (out / "arm.bin").is_file()
    assert (out / "walk.png").read_bytes()[:4] == b"\x89PNG"
    validation = json.loads((out / "validation.json").read_text())
    assert validation["summary"]["errors"] == 0 and validation["summary"]["files"] == 3
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    second = subprocess.run(cmd, capture_output=True, text=True)
    assert second.returncode == 0
    assert "quatanim" not in second.stdout.replace(str(quatanim), "")  # nothing rebuilt
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    # Rebuilt from scratch: byte-identical outputs.
    shutil.rmtree(out)
    assert subprocess.run(cmd, capture_output=True, text=True).returncode == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
