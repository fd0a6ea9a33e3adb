"""The repository carries every asset its tests and benchmarks use (tests/assets/INDEX.md).

A missing or changed asset is a failure here, and the suites that run over "all assets"
take their lists from the index, so none of them can shrink to an empty parametrization.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from . import test_gltf_io, test_validate
from .conftest import ASSET_MANIFEST, ASSETS, GLTF_ASSETS, ROOT, asset_sha256

#: What the index lists today: 16 models and the BVH folder, 66 files, 17 of them glTF/GLB.
MODELS = 17
FILES = 66
GLTF_FILES = 17


def test_index_lists_every_model_with_a_license():
    models = sorted({p.split("/")[0] for p in ASSET_MANIFEST})
    assert len(models) == MODELS
    assert len(ASSET_MANIFEST) == FILES
    assert len(GLTF_ASSETS) == GLTF_FILES
    index = (ASSETS / "INDEX.md").read_text()
    for model in models:
        assert f"{model}/LICENSE.md" in ASSET_MANIFEST, model
        assert re.search(rf"^\| {model} \| .+ \| .+ \|$", index, re.M), (
            f"{model}: no summary row (license, trap) in INDEX.md"
        )


@pytest.mark.parametrize("rel", sorted(ASSET_MANIFEST))
def test_asset_is_present_and_unchanged(rel: str):
    path = ASSETS / rel
    assert path.is_file(), f"{path}: listed in tests/assets/INDEX.md but missing"
    size, sha = ASSET_MANIFEST[rel]
    assert path.stat().st_size == size, rel
    assert asset_sha256(path).startswith(sha), rel


def test_no_unlisted_files():
    on_disk = {p.relative_to(ASSETS).as_posix() for p in ASSETS.rglob("*") if p.is_file()}
    assert on_disk - {"INDEX.md"} == set(ASSET_MANIFEST)


def test_suites_over_all_assets_run_over_every_asset():
    assert len(test_gltf_io.ASSET_FILES) == GLTF_FILES
    assert len(test_gltf_io.ANIMATED) == GLTF_FILES - 1  # MorphPrimitivesTest has none
    marks = [m for m in test_validate.test_every_asset_validates_without_crashing.pytestmark]
    (params,) = [m.args[1] for m in marks if m.name == "parametrize"]
    assert len(params) == GLTF_FILES


def test_nothing_reads_outside_the_repository():
    """No test, benchmark, sample or Makefile names the sibling folder a clone lacks."""
    offenders = []
    files = [ROOT / "Makefile", ROOT / ".ci" / "run"]
    for folder in ("tests", "bench", "samples", "tools"):
        files += [
            p
            for p in (ROOT / folder).rglob("*")
            if p.is_file()
            and p.suffix in (".py", ".cjs", ".js", ".sh", "")
            and "assets" not in p.parts
        ]
    pattern = re.compile(r"\.\./shared|parent\s*/\s*\"shared\"|ROOT\.parent\b")
    for path in files:
        text = path.read_text(errors="replace")
        if pattern.search(text) and path != Path(__file__):
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, offenders
