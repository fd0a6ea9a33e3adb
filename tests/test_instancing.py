"""Meshes drawn many times by EXT_mesh_gpu_instancing, in the posed model.

An animated node whose mesh is instanced moves every instance: a point of instance i is
``T_i + R_i (S_i * v)`` in the node's frame. The distance tolerance must bound those points,
not only the mesh at the node's origin (which, read without the extension, sat well inside
the instances and let a rotation error move the far ones by several times D).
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
from quatanim.io.gltf_bodies import read_bodies
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips, read_skeleton

from .conftest import glb_with_arrays

CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float32)
TRANSLATIONS = np.array([[0, 0, 0], [12, 0, 0], [0, 3, -20]], dtype=np.float32)
ROTATIONS = Rotation.from_euler("xyz", [[0, 0, 0], [0, 40, 0], [10, 0, 70]], degrees=True)
SCALES = np.array([[1, 1, 1], [2, 2, 2], [1, 3, 1]], dtype=np.float32)


def _instance_points() -> np.ndarray:
    """Every instance's vertices in the node's frame, computed here with scipy."""
    return np.concatenate(
        [t + r.apply(s * CUBE) for t, r, s in zip(TRANSLATIONS, ROTATIONS, SCALES, strict=True)]
    )


def _source_rotations() -> tuple[np.ndarray, np.ndarray]:
    """A turn about y and a wobble about x, 30 keys a second for 3 s, speeding up."""
    times = np.arange(91, dtype=np.float32) / 30
    angles = np.stack([0.2 * np.sin(3 * times), 1.5 * times**2, np.zeros_like(times)], axis=1)
    return times, Rotation.from_euler("xyz", angles).as_quat().astype(np.float32)


def write_instanced(
    path: Path, *, extension: dict | None = None, rotation_length: float = 1.0
) -> None:
    """A GLB: one node, animated in rotation, drawing a cube at three instances (their
    rotations stored at `rotation_length`)."""
    times, quats = _source_rotations()
    arrays = [
        CUBE,
        np.array([0, 1, 2, 1, 3, 2], dtype=np.uint16),
        TRANSLATIONS,
        (rotation_length * ROTATIONS.as_quat()).astype(np.float32),
        SCALES,
        times,
        quats,
    ]
    attributes = {"TRANSLATION": 2, "ROTATION": 3, "SCALE": 4}
    doc = {
        "asset": {"version": "2.0"},
        "extensionsUsed": ["EXT_mesh_gpu_instancing"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [
            {
                "name": "spinner",
                "mesh": 0,
                "extensions": {"EXT_mesh_gpu_instancing": extension or {"attributes": attributes}},
            }
        ],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "animations": [
            {
                "name": "spin",
                "samplers": [{"input": 5, "output": 6}],
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}],
            }
        ],
    }
    path.write_bytes(glb_with_arrays(doc, arrays))


def test_the_body_of_an_instanced_mesh_is_every_instance(tmp_path: Path) -> None:
    path = tmp_path / "instanced.glb"
    write_instanced(path)
    doc = load_gltf(path)
    bodies = read_bodies(doc, read_skeleton(doc))
    expected = _instance_points()
    (points,) = bodies.rigid.values()
    np.testing.assert_allclose(points, expected, atol=1e-5)
    assert bodies.radius.max() == pytest.approx(np.linalg.norm(expected, axis=1).max(), rel=1e-6)
    diagonal = np.linalg.norm(np.ptp(expected, axis=0))
    assert bodies.size == pytest.approx(diagonal, rel=1e-6)


def test_a_distance_tolerance_holds_at_the_far_instances(tmp_path: Path) -> None:
    """resample --distance-tolerance 0.1%: evaluated densely here (scipy's Slerp of both
    files' keys, applied to every instance's vertices), no vertex moves by more than D."""
    src, out = tmp_path / "instanced.glb", tmp_path / "out.glb"
    write_instanced(src)
    args = ["resample", str(src), "-o", str(out), "--distance-tolerance", "0.1%"]
    result = CliRunner().invoke(main, [*args, "--report", str(tmp_path / "r.json")])
    assert result.exit_code == 0, result.output
    report = json.loads((tmp_path / "r.json").read_text())["distance"][0]
    points = _instance_points()
    tolerance = 1e-3 * np.linalg.norm(np.ptp(points, axis=0))
    assert report["tolerance"] == pytest.approx(tolerance, rel=1e-6)
    times, quats = _source_rotations()
    (clip,) = read_clips(load_gltf(out))
    (track,) = clip.tracks
    assert 2 < track.key_count < times.size  # keys were dropped, so the bound decided
    dense = np.linspace(times[0], times[-1], 20_000)
    source = Slerp(times, Rotation.from_quat(quats))(dense)
    output = Slerp(track.times, Rotation.from_quat(track.values))(dense)
    moved = max(
        float(np.linalg.norm(source[i].apply(points) - output[i].apply(points), axis=1).max())
        for i in range(dense.size)
    )
    assert moved <= tolerance * (1 + 1e-6)
    assert moved <= report["bound"] * (1 + 1e-6)
    assert moved > 0.5 * tolerance  # the far instances used the budget


@pytest.mark.gltf_invalid_ok
def test_instances_of_unequal_counts_are_an_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.glb"
    write_instanced(path, extension={"attributes": {"TRANSLATION": 2, "ROTATION": 5}})
    doc = load_gltf(path)
    with pytest.raises(InputError) as err:
        read_bodies(doc, read_skeleton(doc))
    assert err.value.where == "/nodes/0/extensions/EXT_mesh_gpu_instancing/attributes"
    assert "one count" in err.value.message


@pytest.mark.gltf_invalid_ok
def test_an_instance_rotation_off_unit_length_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.glb"
    write_instanced(path, rotation_length=0.9)
    doc = load_gltf(path)
    with pytest.raises(InputError) as err:
        read_bodies(doc, read_skeleton(doc))
    assert err.value.where == "/nodes/0/extensions/EXT_mesh_gpu_instancing/attributes/ROTATION"
    assert err.value.message == "instance 0: expected a unit quaternion"
    write_instanced(path, rotation_length=1.0005)  # float noise: read normalized
    doc = load_gltf(path)
    (points,) = read_bodies(doc, read_skeleton(doc)).rigid.values()
    np.testing.assert_allclose(points, _instance_points(), atol=1e-5)
