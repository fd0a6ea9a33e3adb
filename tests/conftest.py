"""Shared fixtures. Every glTF/GLB a test writes under its `tmp_path` is checked by the
Khronos glTF-Validator (npm `gltf-validator`, installed by `make install`) after the test:
0 errors and 0 warnings, unless the test declares otherwise with a marker:

- ``@pytest.mark.gltf_invalid_ok``: the test writes deliberately broken files (malformed corpus).
- ``@pytest.mark.gltf_baseline(path)``: compare with the validator's report on an input asset
  instead (no new error/warning codes), for real assets that already carry issues.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

from .glb_files import glb_bytes, glb_parts, glb_with_arrays

__all__ = ["glb_bytes", "glb_parts", "glb_with_arrays"]

ROOT = Path(__file__).resolve().parent.parent
VALIDATOR_JS = ROOT / "tools" / "gltf_validate.cjs"
#: The Khronos sample assets the tests and benchmarks use, kept in the repository.
ASSETS = ROOT / "tests" / "assets"
SAMPLES = ROOT / "samples"


def _asset_manifest() -> dict[str, tuple[int, str]]:
    """Every file tests/assets/INDEX.md lists: relative path -> (bytes, sha256 prefix)."""
    rows = re.findall(
        r"^\| `([^`]+)` \| (\d+) \| ([0-9a-f]{16}) \|$", (ASSETS / "INDEX.md").read_text(), re.M
    )
    return {path: (int(size), sha) for path, size, sha in rows}


#: The asset index: the list every "all assets" suite runs over (never a glob, so a missing
#: file fails its test instead of silently shrinking the suite).
ASSET_MANIFEST = _asset_manifest()
#: Every glTF/GLB file of the index, sorted.
GLTF_ASSETS = sorted(ASSETS / p for p in ASSET_MANIFEST if p.endswith((".gltf", ".glb")))


def asset_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


settings.register_profile(
    "default", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "ci",
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("ci" if os.environ.get("CI") else "default")


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "gltf_invalid_ok: files written may fail validation")
    config.addinivalue_line("markers", "gltf_baseline(path): allow the input asset's own issues")


class Validator:
    """A long-lived `node tools/gltf_validate.cjs --serve` process (one per test session)."""

    def __init__(self) -> None:
        self._proc: subprocess.Popen[str] | None = None

    @property
    def proc(self) -> subprocess.Popen[str]:
        if self._proc is None:
            self._proc = self._start()
        return self._proc

    @staticmethod
    def _start() -> subprocess.Popen[str]:
        node = shutil.which("node")
        if node is None or not (ROOT / "node_modules" / "gltf-validator").is_dir():
            pytest.fail("the Khronos glTF-Validator is not installed: run `make install`")
        return subprocess.Popen(
            [node, str(VALIDATOR_JS), "--serve"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=ROOT,
        )

    def report(self, path: str | os.PathLike[str]) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(os.fspath(Path(path).resolve()) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError("glTF validator process died")
        out = json.loads(line)
        if "fatal" in out:
            raise RuntimeError(f"validator failed on {path}: {out['fatal']}")
        return out

    def close(self) -> None:
        if self._proc is not None and self._proc.stdin:
            self._proc.stdin.close()
            self._proc.wait(timeout=10)


@pytest.fixture(scope="session")
def gltf_validator():
    validator = Validator()
    yield validator
    validator.close()


def problem_codes(report: dict) -> Counter:
    """Error and warning codes (severity 0 and 1) of a validator report, with counts."""
    return Counter(m["code"] for m in report["messages"] if m["severity"] <= 1)


def assert_valid_gltf(validator: Validator, path: Path, baseline: Counter | None = None) -> None:
    report = validator.report(path)
    codes = problem_codes(report)
    if baseline is None:
        assert not codes, f"{path}: Khronos validator found {dict(codes)}: {report['messages'][:5]}"
    else:
        new = {c: n for c, n in codes.items() if n > baseline.get(c, 0)}
        assert not new, f"{path}: new validator issues vs input: {new}"


@pytest.fixture(autouse=True)
def _validate_written_gltf(request: pytest.FixtureRequest, gltf_validator: Validator):
    """After each test that used tmp_path, validate every glTF/GLB it left there."""
    # Fetch tmp_path now: at teardown it is gone (its directory stays on disk).
    uses_tmp = "tmp_path" in request.fixturenames
    tmp_path: Path | None = request.getfixturevalue("tmp_path") if uses_tmp else None
    yield
    if tmp_path is None or request.node.get_closest_marker("gltf_invalid_ok"):
        return
    files = sorted(p for p in tmp_path.rglob("*") if p.suffix.lower() in (".gltf", ".glb"))
    if not files:
        return
    validator = gltf_validator
    marker = request.node.get_closest_marker("gltf_baseline")
    baseline = problem_codes(validator.report(marker.args[0])) if marker else None
    for path in files:
        assert_valid_gltf(validator, path, baseline)
