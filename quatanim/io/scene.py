"""New glTF scenes: for clips read from CSV (one node per target, a visible mesh on each) and
for a skeleton with its clips (BVH: a node per joint and a skinned stick figure)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from quatanim import __version__
from quatanim.io.gltf_doc import GltfDocument
from quatanim.io.gltf_write import BinaryWriter, encode_clips
from quatanim.io.mesh import MeshData
from quatanim.model import Clip, Skeleton

ARRAY_BUFFER = 34962
ELEMENT_ARRAY_BUFFER = 34963
UNSIGNED_BYTE = 5121
UNSIGNED_INT = 5125


def build_scene(
    clips: Sequence[Clip],
    mesh: MeshData,
    writer_factory: Callable[[GltfDocument], BinaryWriter] = BinaryWriter,
) -> GltfDocument:
    """A document with one node per target (named after it, carrying `mesh`) and `clips`.

    Targets are laid out side by side along +X so they do not overlap; a target's own
    translation track, if any, overrides that rest position while it plays. New data goes
    through ``writer_factory(document)`` (an `EncodingWriter` stores compressed tracks).
    """
    targets: dict[str, None] = {}
    for clip in clips:
        for name in clip.targets:
            targets.setdefault(name, None)
    spacing = 2.5 * mesh.radius
    doc = GltfDocument(
        json={
            "asset": {"version": "2.0", "generator": f"quatanim {__version__}"},
            "scene": 0,
            "scenes": [{"nodes": list(range(len(targets)))}],
            "nodes": [
                {"name": name, "mesh": 0} | ({"translation": [i * spacing, 0.0, 0.0]} if i else {})
                for i, name in enumerate(targets)
            ],
        },
        buffers=[],
    )
    writer = writer_factory(doc)
    base = _mesh_json(writer, mesh)
    # A target animated by morph weights needs a mesh with that many morph targets (glTF):
    # target k moves the mesh along axis k % 3 by half its radius, so the weights show.
    morphs: dict[str, int] = {}
    for clip in clips:
        for track in clip.tracks:
            if track.path == "weights":
                morphs[track.target] = max(morphs.get(track.target, 0), track.width)
    meshes: list[dict[str, Any]] = []
    mesh_of_count: dict[int, int] = {}
    for i, name in enumerate(targets):
        count = morphs.get(name, 0)
        if count not in mesh_of_count:
            meshes.append(base if not count else _morph_mesh_json(writer, mesh, base, count))
            mesh_of_count[count] = len(meshes) - 1
        doc.json["nodes"][i]["mesh"] = mesh_of_count[count]
    doc.json["meshes"] = meshes
    doc.json["materials"] = [
        {
            "name": "vertex color",
            "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 0.8},
        }
    ]
    node_of_target = {name: i for i, name in enumerate(targets)}
    animations = encode_clips(doc, clips, node_of_target, writer)
    writer.finish()
    if animations:
        doc.json["animations"] = animations
    return doc


def _mesh_json(writer: BinaryWriter, mesh: MeshData) -> dict[str, Any]:
    position = writer.add_accessor(mesh.positions, "VEC3", with_bounds=True, target=ARRAY_BUFFER)
    normal = writer.add_accessor(mesh.normals, "VEC3", target=ARRAY_BUFFER)
    color = writer.add_accessor(
        mesh.colors, "VEC4", component_type=UNSIGNED_BYTE, target=ARRAY_BUFFER
    )
    writer.doc.json["accessors"][color]["normalized"] = True
    indices = writer.add_accessor(
        mesh.indices, "SCALAR", component_type=UNSIGNED_INT, target=ELEMENT_ARRAY_BUFFER
    )
    return {
        "name": mesh.name,
        "primitives": [
            {
                "attributes": {"POSITION": position, "NORMAL": normal, "COLOR_0": color},
                "indices": indices,
                "material": 0,
            }
        ],
    }


def _morph_mesh_json(writer: BinaryWriter, mesh: MeshData, base: dict, count: int) -> dict:
    """`base` (the mesh's JSON) with `count` morph targets: target k displaces every vertex
    by half the mesh's radius along axis k % 3."""
    n = mesh.positions.shape[0]
    targets = []
    for k in range(count):
        shift = np.zeros((n, 3), dtype=np.float32)
        shift[:, k % 3] = 0.5 * mesh.radius
        accessor = writer.add_accessor(shift, "VEC3", with_bounds=True, target=ARRAY_BUFFER)
        targets.append({"POSITION": accessor})
    primitive = dict(base["primitives"][0]) | {"targets": targets}
    return {"name": f"{mesh.name} ({count} morph targets)", "primitives": [primitive]}


# -- skeletons (BVH) ------------------------------------------------------------------------
UNSIGNED_SHORT = 5123
#: The stick figure's colour (linear RGB) and how wide a bone is at its widest, per length.
BONE_COLOR = [0.55, 0.62, 0.72, 1.0]
BONE_WIDTH = 0.12


def build_skeleton_scene(
    clips: Sequence[Clip],
    skeleton: Skeleton,
    name: str,
    writer_factory: Callable[[GltfDocument], BinaryWriter] = BinaryWriter,
) -> GltfDocument:
    """A document with one node per joint of `skeleton` (named after it, at its rest
    translation, children as in the hierarchy), `clips` animating them, and a skinned stick
    figure so that any viewer shows the motion.

    The stick figure has one octahedral bone per parent → child segment (End Sites
    included), its base and waist skinned with weight 1 to the parent joint and its tip to
    the child, so the tip sits on the child joint whatever the pose. Inverse bind matrices
    come from the rest pose. Several roots get a common parent node named `name` (a skin's
    joints need one); one root is the scene's root itself.
    """
    from quatanim.kinematics import world_transforms

    joints = skeleton.joints
    children = skeleton.children()
    roots = skeleton.roots()
    nodes: list[dict[str, Any]] = []
    for joint, kids in zip(joints, children, strict=True):
        node: dict[str, Any] = {"name": joint.name}
        if kids:
            node["children"] = kids
        if np.any(joint.translation != 0):
            node["translation"] = [_json_float(v) for v in joint.translation]
        if np.any(joint.rotation[:3] != 0):
            node["rotation"] = [_json_float(v) for v in joint.rotation]
        if np.any(joint.scale != 1):
            node["scale"] = [_json_float(v) for v in joint.scale]
        nodes.append(node)
    count = len(joints)
    scene_roots = roots
    if len(roots) > 1:
        nodes.append({"name": name, "children": roots})
        scene_roots = [count]
    mesh_node = len(nodes)
    nodes.append({"name": f"{name} bones", "mesh": 0, "skin": 0})
    doc = GltfDocument(
        json={
            "asset": {"version": "2.0", "generator": f"quatanim {__version__}"},
            "scene": 0,
            "scenes": [{"nodes": [*scene_roots, mesh_node]}],
            "nodes": nodes,
        },
        buffers=[],
    )
    writer = writer_factory(doc)
    rest = world_transforms(skeleton, None, np.zeros(1))
    positions = rest.world_position[:, 0, :]
    matrices = rest.world_matrix[:, 0]
    mesh = _stick_figure(skeleton, positions)
    doc.json["meshes"] = [_skinned_mesh_json(writer, mesh, count)]
    doc.json["materials"] = [
        {
            "name": "bones",
            "pbrMetallicRoughness": {
                "baseColorFactor": BONE_COLOR,
                "metallicFactor": 0.0,
                "roughnessFactor": 0.7,
            },
        }
    ]
    world = np.zeros((count, 4, 4))
    world[:, :3, :3] = matrices
    world[:, :3, 3] = positions
    world[:, 3, 3] = 1.0
    inverse = np.linalg.inv(world)
    # glTF matrices are column-major: the transpose of each, row by row.
    ibm = np.ascontiguousarray(np.transpose(inverse, (0, 2, 1)), dtype=np.float32)
    skin: dict[str, Any] = {
        "name": name,
        "joints": list(range(count)),
        "inverseBindMatrices": writer.add_accessor(ibm.reshape(count, 16), "MAT4"),
    }
    if len(roots) == 1:
        skin["skeleton"] = roots[0]
    doc.json["skins"] = [skin]
    node_of_target = {joint.name: i for i, joint in enumerate(joints)}
    animations = encode_clips(doc, clips, node_of_target, writer)
    writer.finish()
    if animations:
        doc.json["animations"] = animations
    return doc


@dataclass
class _StickFigure:
    positions: np.ndarray  # (n, 3) float32
    normals: np.ndarray  # (n, 3) float32
    joints: np.ndarray  # (n, 4) joint indices
    weights: np.ndarray  # (n, 4) float32
    indices: np.ndarray  # (m,) uint32


def _stick_figure(skeleton: Skeleton, world: np.ndarray) -> _StickFigure:
    """One octahedron per segment parent → child: base at the parent, a square waist at a
    fifth of the length, tip at the child; flat-shaded (3 vertices per face)."""
    extent = float(np.ptp(world, axis=0).max()) if len(world) > 1 else 0.0
    triangles: list[np.ndarray] = []
    owners: list[np.ndarray] = []
    for child, joint in enumerate(skeleton.joints):
        parent = joint.parent
        if parent is None:
            continue
        a, b = world[parent], world[child]
        axis = b - a
        length = float(np.linalg.norm(axis))
        if length <= 1e-9 * max(extent, 1e-30):
            continue  # zero-length segment (e.g. CMU's hip joints at their parent)
        d = axis / length
        helper = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u = np.cross(d, helper)
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        width = BONE_WIDTH * length
        waist = a + 0.2 * axis
        ring = [waist + width * (c * u + s * v) for c, s in ((1, 0), (0, 1), (-1, 0), (0, -1))]
        for k in range(4):
            r0, r1 = ring[k], ring[(k + 1) % 4]
            triangles.append(np.array([a, r1, r0]))
            owners.append(np.array([parent, parent, parent]))
            triangles.append(np.array([r0, r1, b]))
            owners.append(np.array([parent, parent, child]))
    if not triangles:
        # Nothing but coincident joints: one tiny triangle keeps the mesh valid.
        triangles = [np.array([world[0], world[0] + [1e-3, 0, 0], world[0] + [0, 1e-3, 0]])]
        owners = [np.zeros(3, dtype=np.int64)]
    tri = np.stack(triangles)  # (t, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    lengths = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(lengths > 0, normal / np.where(lengths > 0, lengths, 1), [[0, 0, 1.0]])
    n = tri.shape[0] * 3
    joints = np.zeros((n, 4), dtype=np.int64)
    joints[:, 0] = np.concatenate(owners)
    weights = np.zeros((n, 4), dtype=np.float32)
    weights[:, 0] = 1.0
    return _StickFigure(
        positions=np.ascontiguousarray(tri.reshape(n, 3), dtype=np.float32),
        normals=np.ascontiguousarray(np.repeat(normal, 3, axis=0), dtype=np.float32),
        joints=joints,
        weights=weights,
        indices=np.arange(n, dtype=np.uint32),
    )


def _skinned_mesh_json(writer: BinaryWriter, mesh: _StickFigure, joint_count: int) -> dict:
    position = writer.add_accessor(mesh.positions, "VEC3", with_bounds=True, target=ARRAY_BUFFER)
    normal = writer.add_accessor(mesh.normals, "VEC3", target=ARRAY_BUFFER)
    if joint_count <= 256:
        joints = writer.add_accessor(
            mesh.joints.astype(np.uint8), "VEC4", component_type=UNSIGNED_BYTE, target=ARRAY_BUFFER
        )
    else:
        joints = writer.add_accessor(
            mesh.joints.astype(np.uint16),
            "VEC4",
            component_type=UNSIGNED_SHORT,
            target=ARRAY_BUFFER,
        )
    weights = writer.add_accessor(mesh.weights, "VEC4", target=ARRAY_BUFFER)
    indices = writer.add_accessor(
        mesh.indices, "SCALAR", component_type=UNSIGNED_INT, target=ELEMENT_ARRAY_BUFFER
    )
    return {
        "name": "bones",
        "primitives": [
            {
                "attributes": {
                    "POSITION": position,
                    "NORMAL": normal,
                    "JOINTS_0": joints,
                    "WEIGHTS_0": weights,
                },
                "indices": indices,
                "material": 0,
            }
        ],
    }


def _json_float(v: float) -> float | int:
    f = float(v)
    return int(f) if f.is_integer() and abs(f) < 2**53 else f
