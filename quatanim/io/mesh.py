"""Meshes for the nodes of a new scene: any file trimesh loads, or a built-in axis triad.

trimesh is imported here only, and only when a mesh file is loaded (it costs ~0.5 s to
import).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim.errors import InputError


@dataclass(frozen=True)
class MeshData:
    """Triangle mesh arrays ready for glTF.

    positions (n, 3) float32, normals (n, 3) float32 unit, colors (n, 4) uint8 RGBA,
    indices (m * 3,) uint32, name.
    """

    positions: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    indices: np.ndarray
    name: str

    @property
    def radius(self) -> float:
        """Largest distance of a vertex from the origin (the node's pivot)."""
        return float(np.max(np.linalg.norm(self.positions, axis=1))) if len(self.positions) else 1.0


def axis_triad(length: float = 1.0) -> MeshData:
    """An axis triad showing orientation: red +X, green +Y, blue +Z arrows (a square shaft
    and a pyramid tip each), grey origin cube; flat shaded. Built here (no trimesh: a CSV
    converted to glTF does not pay its import)."""
    parts: list[tuple[np.ndarray, list[list[int]], tuple[int, int, int]]] = []
    cube = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    box_faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    parts.append((cube * 0.04 * length, box_faces, (200, 200, 200)))
    shaft_w, tip_w, tip_at = 0.015 * length, 0.05 * length, 0.8 * length
    for axis, color in ((0, (230, 40, 40)), (1, (40, 200, 40)), (2, (40, 80, 230))):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        shaft = np.zeros((8, 3))
        for k, (a, b, c) in enumerate(cube):
            shaft[k, axis] = 0.0 if a < 0 else tip_at
            shaft[k, u], shaft[k, v] = b * shaft_w, c * shaft_w
        parts.append((shaft, box_faces, color))
        tip = np.zeros((5, 3))
        for k, (b, c) in enumerate(((-1, -1), (1, -1), (1, 1), (-1, 1))):
            tip[k, axis] = tip_at
            tip[k, u], tip[k, v] = b * tip_w, c * tip_w
        tip[4, axis] = length
        parts.append((tip, [[0, 3, 2, 1], [0, 1, 4], [1, 2, 4], [2, 3, 4], [3, 0, 4]], color))
    positions: list[np.ndarray] = []
    normals: list[np.ndarray] = []
    colors: list[tuple[int, ...]] = []
    for points, faces, color in parts:
        center = points.mean(axis=0)
        for face in faces:
            for i in range(1, len(face) - 1):  # a fan of triangles
                tri = points[[face[0], face[i], face[i + 1]]]
                normal = np.cross(tri[1] - tri[0], tri[2] - tri[0])
                if np.dot(normal, tri.mean(axis=0) - center) < 0:  # wound inwards: flip
                    tri, normal = tri[[0, 2, 1]], -normal
                positions.extend(tri)
                normals.extend([normal / np.linalg.norm(normal)] * 3)
                colors.extend([(*color, 255)] * 3)
    return MeshData(
        positions=np.ascontiguousarray(positions, dtype=np.float32),
        normals=np.ascontiguousarray(normals, dtype=np.float32),
        colors=np.ascontiguousarray(colors, dtype=np.uint8),
        indices=np.arange(len(positions), dtype=np.uint32),
        name="axes",
    )


def load_mesh(path: str) -> MeshData:
    """Load any mesh file trimesh understands (scenes are flattened into one mesh)."""
    import trimesh

    if not os.path.isfile(path):
        raise InputError(path, None, "mesh file not found")
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types; all mean "could not load".
        raise InputError(path, None, f"cannot load mesh: {exc}") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise InputError(path, None, "mesh has no triangles; expected a triangle mesh")
    return _from_trimesh(loaded, os.path.splitext(os.path.basename(path))[0])


def _from_trimesh(mesh: object, name: str) -> MeshData:
    import trimesh

    assert isinstance(mesh, trimesh.Trimesh)
    visual: Any = mesh.visual  # ColorVisuals or TextureVisuals
    # Per-face colors become per-vertex by splitting vertices: glTF colors are per vertex.
    if visual.kind == "face":
        face_colors = np.asarray(visual.face_colors, dtype=np.uint8)
        positions = mesh.vertices[mesh.faces].reshape(-1, 3)
        normals = np.repeat(mesh.face_normals, 3, axis=0)
        colors = np.repeat(face_colors, 3, axis=0)
        indices = np.arange(len(positions), dtype=np.uint32)
    else:
        positions = np.asarray(mesh.vertices)
        normals = np.asarray(mesh.vertex_normals)
        if visual.kind == "vertex":
            colors = np.asarray(visual.vertex_colors, dtype=np.uint8)
        elif visual.kind == "texture":
            colors = np.asarray(visual.to_color().vertex_colors, dtype=np.uint8)
        else:
            colors = np.full((len(positions), 4), 200, dtype=np.uint8)
            colors[:, 3] = 255
        indices = np.asarray(mesh.faces, dtype=np.uint32).reshape(-1)
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(lengths > 1e-12, normals / np.maximum(lengths, 1e-12), [[0.0, 0.0, 1.0]])
    return MeshData(
        positions=np.ascontiguousarray(positions, dtype=np.float32),
        normals=np.ascontiguousarray(normals, dtype=np.float32),
        colors=np.ascontiguousarray(colors[:, :4], dtype=np.uint8),
        indices=np.ascontiguousarray(indices, dtype=np.uint32),
        name=name,
    )
