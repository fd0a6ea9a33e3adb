"""Static nodes given as a `matrix`, mirrors included, in the skeleton and the posed model.

glTF allows a node's matrix to be any decomposable T·R·S, and a scale may be negative: a
mirrored rig (a left arm made from a right one) has a matrix of negative determinant. It was
refused with "mirrors" by every command that reads the skeleton (`--distance-tolerance`,
`validate --reference`) while plain resampling accepted the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation, Slerp

from quatanim.cli import main
from quatanim.errors import InputError
from quatanim.io.gltf_doc import GltfDocument, load_gltf
from quatanim.io.gltf_read import read_clips, read_skeleton

from .conftest import glb_with_arrays

LINEAR = Rotation.from_euler("xyz", [20, -35, 60], degrees=True).as_matrix() @ np.diag(
    [2.0, -0.5, 1.5]
)  # det < 0: a mirror
OFFSET = np.array([1.0, 2.0, 3.0])
CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32)


def _matrix(linear: np.ndarray, offset: np.ndarray) -> list[float]:
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = linear, offset
    return m.T.reshape(-1).tolist()  # column-major, as glTF stores it


def _skeleton_of(matrix: list[float]):
    doc = GltfDocument(
        {
            "asset": {"version": "2.0"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"name": "mirror", "matrix": matrix, "children": [1]}, {"name": "child"}],
        },
        [],
    )
    return read_skeleton(doc)


def test_a_mirroring_matrix_reads_as_trs_with_a_negative_scale() -> None:
    joint = _skeleton_of(_matrix(LINEAR, OFFSET)).joints[0]
    composed = Rotation.from_quat(joint.rotation).as_matrix() @ np.diag(joint.scale)
    np.testing.assert_allclose(composed, LINEAR, atol=1e-12)
    np.testing.assert_allclose(joint.translation, OFFSET)
    assert np.prod(joint.scale) < 0


def test_a_singular_matrix_is_still_refused() -> None:
    flat = LINEAR @ np.diag([1.0, 1.0, 0.0])
    with pytest.raises(InputError) as err:
        _skeleton_of(_matrix(flat, OFFSET))
    assert err.value.where == "/nodes/0/matrix"
    assert err.value.message == "is singular; expected a rotation and scale"


def _write_mirrored(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A GLB: a static mirroring matrix node above a cube turning about y, 30 keys a second
    for 3 s, speeding up. Returns the source's times and rotations."""
    times = np.arange(91, dtype=np.float32) / 30
    quats = Rotation.from_euler("y", (0.4 * times**2)[:, None]).as_quat().astype(np.float32)
    arrays = [CUBE, np.array([0, 1, 2, 1, 3, 2], dtype=np.uint16), times, quats]
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [
            {"name": "mirror", "matrix": _matrix(LINEAR, OFFSET), "children": [1]},
            {"name": "cube", "mesh": 0, "translation": [4.0, 0.0, 0.0]},
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "animations": [
            {
                "name": "turn",
                "samplers": [{"input": 2, "output": 3}],
                "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}],
            }
        ],
    }
    path.write_bytes(glb_with_arrays(doc, arrays))
    return times, quats


def test_a_distance_tolerance_holds_under_a_mirroring_matrix(tmp_path: Path) -> None:
    """resample --distance-tolerance 0.1% under a mirror: no cube vertex, placed here through
    the matrix by scipy's Slerp of both files' keys, moves by more than D; `validate
    --reference` accepts the output."""
    src, out = tmp_path / "mirror.glb", tmp_path / "out.glb"
    times, quats = _write_mirrored(src)
    runner = CliRunner()
    args = ["resample", str(src), "-o", str(out), "--distance-tolerance", "0.1%"]
    result = runner.invoke(main, [*args, "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())["distance"][0]
    (clip,) = read_clips(load_gltf(out))
    (track,) = clip.tracks
    assert 2 < track.key_count < times.size
    dense = np.linspace(times[0], times[-1], 20_000)
    source = Slerp(times, Rotation.from_quat(quats))(dense)
    output = Slerp(track.times, Rotation.from_quat(track.values))(dense)
    points = CUBE + np.array([4.0, 0.0, 0.0])  # in the mirror's frame, at the cube's rest
    moved = max(
        float(
            np.linalg.norm((source[i].apply(CUBE) - output[i].apply(CUBE)) @ LINEAR.T, axis=1).max()
        )
        for i in range(dense.size)
    )
    size = np.linalg.norm(np.ptp(points @ LINEAR.T, axis=0))
    assert report["tolerance"] == pytest.approx(1e-3 * size, rel=1e-6)
    assert moved <= report["bound"] * (1 + 1e-6) <= report["tolerance"] * (1 + 1e-6)
    assert moved > 0.5 * report["tolerance"]
    check = runner.invoke(
        main, ["validate", str(out), "--reference", str(src), "--distance-tolerance", "0.1%"]
    )
    assert check.exit_code == 0, check.output
