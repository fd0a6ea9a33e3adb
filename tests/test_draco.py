"""glTF whose meshes are compressed with KHR_draco_mesh_compression (reading their vertices).

A Draco primitive's attribute accessors have no bufferView, so read as plain accessors they
are zeros: a skinned character then had no size, and `--distance-tolerance` measured a mesh
of points at its joints. The fixtures are made at test time from the committed assets by the
pinned gltf-transform (npm, node_modules/.bin), into tests/out/draco/ (ignored by git):

- edgebreaker (gltf-transform's default: vertices reordered) and sequential (order kept)
  compression of CesiumMan, a skinned character;
- AnimatedMorphCube (morph targets: plain accessors in the decoded vertex order);
- the edgebreaker file decoded again by gltf-transform (Google's decoder in WebAssembly)
  into plain accessors: the independent reference for what quatanim decodes.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial import cKDTree

from quatanim.cli import main
from quatanim.errors import InputError
from quatanim.io.gltf_bodies import read_bodies
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_draco import EXTENSION
from quatanim.io.gltf_read import read_skeleton

from .conftest import ASSETS, ROOT, glb_bytes, glb_parts

GLTF_TRANSFORM = ROOT / "node_modules" / ".bin" / "gltf-transform"
MADE = ROOT / "tests" / "out" / "draco"
CESIUM = ASSETS / "CesiumMan" / "CesiumMan.glb"
CUBE = ASSETS / "AnimatedMorphCube" / "glTF" / "AnimatedMorphCube.gltf"


def _gltf_transform(*args: str) -> None:
    subprocess.run([str(GLTF_TRANSFORM), *args], check=True, capture_output=True)


@pytest.fixture(scope="module")
def made() -> Path:
    """The Draco fixtures, made afresh once per module."""
    if not GLTF_TRANSFORM.exists():
        pytest.fail("gltf-transform is not installed: run `make install`")
    shutil.rmtree(MADE, ignore_errors=True)
    MADE.mkdir(parents=True)
    _gltf_transform("draco", str(CESIUM), str(MADE / "cesium.glb"))
    _gltf_transform("draco", str(CESIUM), str(MADE / "cesium_seq.glb"), "--method", "sequential")
    _gltf_transform("copy", str(MADE / "cesium.glb"), str(MADE / "cesium_decoded.glb"))
    _gltf_transform("draco", str(CUBE), str(MADE / "cube.glb"))
    # KHR_mesh_quantization first: integer positions and normals, which the decoder gives
    # back as float32 holding the integers.
    _gltf_transform("quantize", str(CESIUM), str(MADE / "quantized_plain.glb"))
    _gltf_transform("draco", str(MADE / "quantized_plain.glb"), str(MADE / "quantized.glb"))
    _gltf_transform("copy", str(MADE / "quantized.glb"), str(MADE / "quantized_decoded.glb"))
    return MADE


def _attributes(path: Path) -> dict[tuple[int, int, str], np.ndarray]:
    """Every primitive attribute (and morph target attribute) of a file, decoded, by
    (mesh, primitive, name)."""
    doc = load_gltf(path)
    out = {}
    for m, mesh in enumerate(doc.items("meshes")):
        for p, prim in enumerate(mesh["primitives"]):
            for name, acc in prim["attributes"].items():
                out[m, p, name] = doc.read_accessor(acc)
            for k, target in enumerate(prim.get("targets", [])):
                for name, acc in target.items():
                    out[m, p, f"target {k} {name}"] = doc.read_accessor(acc)
    return out


@pytest.mark.parametrize("name", ["cesium", "quantized"])
def test_draco_attributes_read_as_googles_decoder_gives_them(made: Path, name: str) -> None:
    """Every attribute of the edgebreaker files (float, and KHR_mesh_quantization integers)
    equals what gltf-transform's decoder wrote as plain accessors: positions, normals and
    texture coordinates to the float32, joints and weights exactly."""
    source = load_gltf(made / f"{name}.glb")
    prim = source.json["meshes"][0]["primitives"][0]
    assert EXTENSION in prim["extensions"]
    assert all("bufferView" not in source.json["accessors"][a] for a in prim["attributes"].values())
    ours, theirs = _attributes(made / f"{name}.glb"), _attributes(made / f"{name}_decoded.glb")
    assert ours.keys() == theirs.keys()
    for key, values in ours.items():
        np.testing.assert_array_equal(values, theirs[key], err_msg=str(key))
    assert np.ptp(ours[0, 0, "POSITION"], axis=0).min() > 0.1  # not the zeros of old


def test_sequential_draco_keeps_the_vertices_within_its_quantization(made: Path) -> None:
    """Sequential compression keeps the vertex order: each decoded position is within half a
    step of gltf-transform's 14-bit grid over the mesh's extent of the uncompressed one, and
    joints and weights are the original ones."""
    original, draco = _attributes(CESIUM), _attributes(made / "cesium_seq.glb")
    pos, dec = original[0, 0, "POSITION"], draco[0, 0, "POSITION"]
    assert pos.shape == dec.shape
    step = np.ptp(pos, axis=0).max() / (2**14 - 1)
    assert np.abs(pos - dec).max() <= 0.5 * step * (1 + 1e-3)
    np.testing.assert_array_equal(draco[0, 0, "JOINTS_0"], original[0, 0, "JOINTS_0"])
    np.testing.assert_allclose(draco[0, 0, "WEIGHTS_0"], original[0, 0, "WEIGHTS_0"], atol=1e-3)


@pytest.mark.parametrize("name", ["cesium.glb", "cesium_seq.glb"])
def test_the_bodies_of_a_draco_character_are_its_meshes(made: Path, name: str) -> None:
    """The posed model read from a Draco file has the uncompressed file's size, the same
    skin joints moving vertices with radii equal to the quantization, and every vertex near
    one of the original's and back (edgebreaker splits some vertices along seams)."""
    plain = read_bodies(load_gltf(CESIUM), read_skeleton(load_gltf(CESIUM)))
    doc = load_gltf(made / name)
    bodies = read_bodies(doc, read_skeleton(doc))
    assert bodies.size == pytest.approx(plain.size, rel=1e-3)
    assert bodies.kind == plain.kind
    np.testing.assert_allclose(bodies.radius, plain.radius, atol=1e-3 * plain.size)
    ours = np.concatenate([s.positions for s in bodies.skinned])
    theirs = np.concatenate([s.positions for s in plain.skinned])
    step = np.ptp(theirs, axis=0).max() / (2**14 - 1)
    for a, b in ((ours, theirs), (theirs, ours)):
        assert cKDTree(b).query(a)[0].max() <= 0.5 * step * np.sqrt(3) * (1 + 1e-3)


@pytest.mark.gltf_baseline(MADE / "cesium.glb")
@pytest.mark.parametrize("compress", [[], ["--compress", "meshopt"]], ids=["float", "meshopt"])
def test_resample_a_draco_character_within_a_distance(
    made: Path, tmp_path: Path, compress: list[str]
) -> None:
    """`resample --distance-tolerance` on a Draco character (with and without meshopt
    animation data beside the Draco mesh): certified on its meshes, the compressed geometry
    written back byte for byte, and the output within the distance of the uncompressed
    original by `validate --reference`."""
    out = tmp_path / "out.glb"
    runner = CliRunner()
    args = ["resample", str(made / "cesium.glb"), "-o", str(out), "--distance-tolerance", "0.1%"]
    result = runner.invoke(main, [*args, *compress, "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())["distance"][0]
    plain = read_bodies(load_gltf(CESIUM), read_skeleton(load_gltf(CESIUM)))
    assert report["size"] == pytest.approx(plain.size, rel=1e-3)
    assert 0.5 * report["tolerance"] < report["measured"] <= report["bound"]
    assert report["bound"] <= report["tolerance"]
    source_json, source_bin = glb_parts((made / "cesium.glb").read_bytes())
    out_json, out_bin = glb_parts(out.read_bytes())
    assert EXTENSION in out_json["extensionsRequired"]

    def draco_bytes(doc: dict, binary: bytes) -> bytes:
        view = doc["bufferViews"][
            doc["meshes"][0]["primitives"][0]["extensions"][EXTENSION]["bufferView"]
        ]
        start = view.get("byteOffset", 0)
        return binary[start : start + view["byteLength"]]

    assert draco_bytes(out_json, out_bin) == draco_bytes(source_json, source_bin)
    check = runner.invoke(
        main, ["validate", str(out), "--reference", str(CESIUM), "--distance-tolerance", "0.1%"]
    )
    assert check.exit_code == 0, check.output
    assert "DISTANCE_CERTIFIED" in check.output


def test_info_gives_a_draco_model_its_size_and_morph_targets(made: Path) -> None:
    """`info --json` on the Draco morph cube: the size and the morph gain of the plain file
    (targets are plain accessors in the decoded order)."""
    runner = CliRunner()
    ours = json.loads(runner.invoke(main, ["info", "--json", str(made / "cube.glb")]).output)
    plain = json.loads(runner.invoke(main, ["info", "--json", str(CUBE)]).output)
    assert ours["model"]["size"] == pytest.approx(plain["model"]["size"], rel=1e-3)
    assert len(ours["model"]["morphs"]) == len(plain["model"]["morphs"]) == 1
    for key in ("targets", "moves"):
        assert ours["model"]["morphs"][0][key] == pytest.approx(
            plain["model"]["morphs"][0][key], rel=1e-3
        )


def _broken(made: Path, tmp_path: Path, change) -> Path:
    doc, binary = glb_parts((made / "cesium.glb").read_bytes())
    binary = change(doc, bytearray(binary))
    path = tmp_path / "broken.glb"
    path.write_bytes(glb_bytes(doc, bytes(binary)))
    return path


@pytest.mark.gltf_invalid_ok
def test_corrupt_draco_data_is_a_one_line_error(made: Path, tmp_path: Path) -> None:
    """Draco bytes the decoder refuses: exit 1, one line naming the buffer view."""

    def scramble(doc: dict, binary: bytearray) -> bytearray:
        view = doc["bufferViews"][
            doc["meshes"][0]["primitives"][0]["extensions"][EXTENSION]["bufferView"]
        ]
        start = view.get("byteOffset", 0)
        binary[start : start + view["byteLength"]] = bytes(view["byteLength"])
        return binary

    path = _broken(made, tmp_path, scramble)
    args = ["resample", str(path), "-o", str(tmp_path / "o.glb"), "--distance-tolerance", "0.1%"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output
    assert lines[0].startswith(f"Error: {path}: /bufferViews/")
    assert "expected Draco-compressed geometry" in lines[0]
    assert not (tmp_path / "o.glb").exists()


@pytest.mark.gltf_invalid_ok
def test_an_accessor_count_the_draco_data_does_not_have_is_named(
    made: Path, tmp_path: Path
) -> None:
    """An accessor that claims more vertices than its Draco attribute decodes to: the error
    names the attribute's entry in the extension and both counts."""

    def grow(doc: dict, binary: bytearray) -> bytearray:
        prim = doc["meshes"][0]["primitives"][0]
        doc["accessors"][prim["attributes"]["POSITION"]]["count"] += 1
        return binary

    doc = load_gltf(_broken(made, tmp_path, grow))
    prim = doc.json["meshes"][0]["primitives"][0]
    with pytest.raises(InputError) as err:
        doc.read_accessor(prim["attributes"]["POSITION"])
    assert err.value.where == f"/meshes/0/primitives/0/extensions/{EXTENSION}/attributes/POSITION"
    count = doc.json["accessors"][prim["attributes"]["POSITION"]]["count"]
    assert f"expected {count} x 3 values" in err.value.message
    assert f"decodes to {count - 1} x 3" in err.value.message
