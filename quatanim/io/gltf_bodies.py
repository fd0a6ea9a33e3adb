"""What each node of a glTF moves: the bodies of `quatanim.posed`, read from meshes and skins.

For every joint of a `Skeleton` read from a document (`gltf_read.read_skeleton`):

- a **skin joint** moves the vertices it weighs (weight > 0): in the joint's frame a vertex
  is ``u = IBM_j · v`` (its inverse bind matrix applied to the bind-space position);
- a **node with a mesh and no skin** moves the mesh's vertices, ``u = v`` in its own frame
  (with EXT_mesh_gpu_instancing, every instance's: ``u = T_i + R_i (S_i * v)``);
- any other node moves shell points at `shell` along its three axes (the origin and six
  points ``±shell`` on x, y, z), so a skeleton without geometry (a BVH, a camera rig) is
  still measured where a viewer would see it.

A body is kept as the radius of the smallest origin-centred ball holding its points (the
certificate works on that ball) plus the points themselves (for measuring actual vertices).
Bodies hold the vertices as the mesh stores them (morph targets at weight 0); the targets
are kept (`quatanim.morphs`) so that the certificate widens each body by what the weights
an animation plays can add (`morphs.morph_reach`), and certifies and measures the
weights' own errors.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from quatanim.checks import KHRONOS_UNIT_THRESHOLD
from quatanim.errors import InputError
from quatanim.io.gltf_doc import GltfDocument
from quatanim.model import Skeleton
from quatanim.morphs import MorphTargets, gains_of
from quatanim.posed import Bodies, Clusters, SkinnedVertices, skin_positions


def _vertices(doc: GltfDocument, prim: dict[str, Any], where: str) -> np.ndarray:
    """A primitive's positions (n, 3) (none without POSITION)."""
    attrs = prim.get("attributes")
    if not isinstance(attrs, dict) or "POSITION" not in attrs:
        return np.zeros((0, 3))
    pos = doc.read_accessor(attrs["POSITION"], f"{where}/attributes/POSITION")
    if pos.shape[1] != 3:
        raise InputError(doc.path, f"{where}/attributes/POSITION", "expected VEC3 positions")
    return pos


def _morph_deltas(
    doc: GltfDocument, prim: dict[str, Any], where: str, count: int
) -> np.ndarray | None:
    """The primitive's POSITION morph targets (K, n, 3) (zeros for a target without
    POSITION), None without targets."""
    targets = prim.get("targets", [])
    if not isinstance(targets, list) or not targets:
        return None
    out = np.zeros((len(targets), count, 3))
    for k, target in enumerate(targets):
        if isinstance(target, dict) and "POSITION" in target:
            d = doc.read_accessor(target["POSITION"], f"{where}/targets/{k}/POSITION")
            if d.shape != (count, 3):
                raise InputError(
                    doc.path,
                    f"{where}/targets/{k}/POSITION",
                    f"expected {count} VEC3 displacements (one per vertex)",
                )
            out[k] = d
    return out


def _instances(
    doc: GltfDocument, node: dict[str, Any], node_index: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """A node's EXT_mesh_gpu_instancing transforms: translations (I, 3), unit rotations
    (I, 4, x, y, z, w) and scales (I, 3), each instance drawing the mesh at
    ``T_i + R_i (S_i * v)`` in the node's frame; None for a node without instances."""
    exts = node.get("extensions")
    ext = exts.get("EXT_mesh_gpu_instancing") if isinstance(exts, dict) else None
    if not isinstance(ext, dict):
        return None
    where = f"/nodes/{node_index}/extensions/EXT_mesh_gpu_instancing/attributes"
    attrs = ext.get("attributes")
    if not isinstance(attrs, dict):
        raise InputError(doc.path, where, "expected an object")
    read = {
        name: doc.read_accessor(attrs[name], f"{where}/{name}")
        for name in ("TRANSLATION", "ROTATION", "SCALE")
        if name in attrs
    }
    counts = {a.shape[0] for a in read.values()}
    if not read or len(counts) != 1:
        raise InputError(doc.path, where, "expected TRANSLATION, ROTATION or SCALE of one count")
    count = counts.pop()
    for name, width in (("TRANSLATION", 3), ("ROTATION", 4), ("SCALE", 3)):
        if name in read and read[name].shape[1] != width:
            raise InputError(doc.path, f"{where}/{name}", f"expected VEC{width} values")
    rotation = read.get("ROTATION", np.tile([0.0, 0.0, 0.0, 1.0], (count, 1)))
    lengths = np.linalg.norm(rotation, axis=1)
    # Players compose what is stored: within the Khronos validator's unit-length threshold
    # (as `validate` judges rotation keys) that is a rotation, read normalized.
    unit = np.abs(lengths - 1.0) <= KHRONOS_UNIT_THRESHOLD
    if not np.all(unit):
        bad = int(np.flatnonzero(~unit)[0])
        raise InputError(
            doc.path, f"{where}/ROTATION", f"instance {bad}: expected a unit quaternion"
        )
    return (
        read.get("TRANSLATION", np.zeros((count, 3))),
        rotation / lengths[:, None],
        read.get("SCALE", np.ones((count, 3))),
    )


def _instanced(
    pos: np.ndarray, deltas: np.ndarray, instances: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The points (I·n, 3) and morph displacements (K, I·n, 3) of every instance of a mesh
    with positions `pos` (n, 3) and targets `deltas` (K, n, 3), in the node's frame."""
    from quatanim.quat import rotate_vector

    translation, rotation, scale = instances
    count, n = translation.shape[0], pos.shape[0]
    q = np.broadcast_to(rotation[:, None, :], (count, n, 4))
    points = translation[:, None, :] + rotate_vector(q, scale[:, None, :] * pos[None])
    moved = [rotate_vector(q, scale[:, None, :] * d[None]).reshape(count * n, 3) for d in deltas]
    out = np.stack(moved) if moved else np.zeros((0, count * n, 3))
    return points.reshape(count * n, 3), out


def _default_weights(node: dict[str, Any], mesh: dict[str, Any], count: int) -> np.ndarray:
    """The weights a mesh shows when no animation drives them: the node's, else the
    mesh's, else zeros (`count` of them)."""
    out = np.zeros(count)
    given = node.get("weights", mesh.get("weights"))
    if isinstance(given, list):
        values = [float(w) for w in given[:count] if isinstance(w, (int, float))]
        out[: len(values)] = values
    return out


def _morph_of(deltas: np.ndarray | None, driver: int, default: np.ndarray) -> MorphTargets | None:
    """Targets driven by joint `driver` (padded to its mesh's target count), None where
    they move nothing."""
    if deltas is None or not np.any(deltas):
        return None
    padded = np.zeros((default.size, deltas.shape[1], 3))
    padded[: deltas.shape[0]] = deltas
    return MorphTargets(driver, padded, default)


def read_bodies(doc: GltfDocument, skeleton: Skeleton, *, shell: float | None = None) -> Bodies:
    """The `Bodies` of `skeleton` (read from `doc`) from the document's meshes and skins;
    nodes without geometry get shell points at `shell` (None: see `Bodies.with_shell`)."""
    from quatanim import kinematics

    count = len(skeleton.joints)
    joint_of_node = {j.node: i for i, j in enumerate(skeleton.joints) if j.node is not None}
    radius = np.zeros(count)
    kind = ["shell"] * count
    rigid: dict[int, np.ndarray] = {}
    rigid_morph: dict[int, MorphTargets] = {}
    skinned: list[SkinnedVertices] = []
    skin_morphs: list[tuple[MorphTargets, np.ndarray, np.ndarray, np.ndarray]] = []
    # Per joint, its points in its frame.
    points_of: dict[int, list[np.ndarray]] = {}
    nodes = doc.items("nodes")
    meshes = doc.items("meshes")
    skins = doc.items("skins")
    for node_index, node in enumerate(nodes):
        if not isinstance(node, dict) or "mesh" not in node or node_index not in joint_of_node:
            continue
        me = node["mesh"]
        mesh = doc.get("meshes", me, f"/nodes/{node_index}/mesh")
        prims = mesh.get("primitives", [])
        owner = joint_of_node[node_index]
        targets = max(
            (len(p["targets"]) for p in prims if isinstance(p.get("targets"), list)), default=0
        )
        default = _default_weights(node, mesh, targets)

        skin_index = node.get("skin")
        if skin_index is not None:
            skin = doc.get("skins", skin_index, f"/nodes/{node_index}/skin")
            kind[owner] = "none"
            skin_joints = [joint_of_node[n] for n in skin.get("joints", []) if n in joint_of_node]
            ibm = np.tile(np.eye(4), (count, 1, 1))
            if "inverseBindMatrices" in skin:
                mats = (
                    doc.read_accessor(
                        skin["inverseBindMatrices"], f"/skins/{skin_index}/inverseBindMatrices"
                    )
                    .reshape(-1, 4, 4)
                    .transpose(0, 2, 1)
                )  # column-major
                for k, j in enumerate(skin_joints[: len(mats)]):
                    ibm[j] = mats[k]
            for p, prim in enumerate(prims):
                where = f"/meshes/{me}/primitives/{p}"
                pos = _vertices(doc, prim, where)
                deltas = _morph_deltas(doc, prim, where, pos.shape[0])
                sets = []
                for k in range(4):
                    jk, wk = f"JOINTS_{k}", f"WEIGHTS_{k}"
                    attrs = prim.get("attributes", {})
                    if jk not in attrs or wk not in attrs:
                        break
                    js = doc.read_accessor(attrs[jk], f"{where}/attributes/{jk}").astype(np.intp)
                    ws = doc.read_accessor(attrs[wk], f"{where}/attributes/{wk}")
                    sets.append((js, ws))
                if not sets or pos.shape[0] == 0:
                    continue
                local_joints = np.concatenate([s[0] for s in sets], axis=1)
                weights = np.concatenate([s[1] for s in sets], axis=1)
                if np.any(local_joints >= len(skin_joints)) or np.any(local_joints < 0):
                    raise InputError(
                        doc.path,
                        f"{where}/attributes",
                        "a JOINTS index is beyond the skin's joints",
                    )
                table = np.asarray(skin_joints, dtype=np.intp)
                joints = table[local_joints]
                morph = _morph_of(deltas, owner, default)
                skinned.append(SkinnedVertices(pos, joints, weights, ibm, morph))
                if morph is not None:
                    skin_morphs.append((morph, joints, weights, ibm))
                homo = np.concatenate([pos, np.ones((pos.shape[0], 1))], axis=1)
                for col in range(joints.shape[1]):
                    used = weights[:, col] > 0
                    if not np.any(used):
                        continue
                    js = joints[used, col]
                    u = np.einsum("nij,nj->ni", ibm[js], homo[used])[:, :3]
                    np.maximum.at(radius, js, np.linalg.norm(u, axis=1))
                    for j in np.unique(js):
                        kind[int(j)] = "skin"
                        points_of.setdefault(int(j), []).append(u[js == j])
        else:
            points = []
            moved = []
            instances = _instances(doc, node, node_index)
            for p, prim in enumerate(prims):
                where = f"/meshes/{me}/primitives/{p}"
                pos = _vertices(doc, prim, where)
                if pos.shape[0]:
                    deltas = _morph_deltas(doc, prim, where, pos.shape[0])
                    padded = np.zeros((targets, pos.shape[0], 3))
                    if deltas is not None:
                        padded[: deltas.shape[0]] = deltas
                    if instances is not None:
                        pos, padded = _instanced(pos, padded, instances)
                    radius[owner] = max(radius[owner], float(np.linalg.norm(pos, axis=1).max()))
                    points.append(pos)
                    points_of.setdefault(owner, []).append(pos)
                    moved.append(padded)
            if points:
                rigid[owner] = np.concatenate(points)
                kind[owner] = "mesh"
                morph = _morph_of(np.concatenate(moved, axis=1), owner, default)
                if morph is not None:
                    rigid_morph[owner] = morph
    del meshes, skins
    rest = kinematics.world_transforms(skeleton, None, np.zeros(1))
    size = _rest_size(rest, rigid, skinned)
    gains = gains_of(count, {j: (rigid[j], m) for j, m in rigid_morph.items()}, skin_morphs)
    clusters = Clusters.join(
        [
            Clusters.of_points(j, np.concatenate(parts))
            for j, parts in sorted(points_of.items())
            if kind[j] != "none"
        ]
    )
    bodies = Bodies(radius, kind, rigid, skinned, size, 0.0, rigid_morph, gains, clusters)
    return bodies.with_shell(shell) if shell is not None else bodies


def _rest_size(rest: Any, rigid: dict[int, np.ndarray], skinned: list[SkinnedVertices]) -> float:
    """The diagonal of the bounding box of every vertex in the rest pose (skinned vertices
    by linear blend skinning), or of the joints when there is no vertex."""
    points = []
    for j, verts in rigid.items():
        points.append(rest.world_position[j, 0] + verts @ rest.world_matrix[j, 0].T)
    for skin in skinned:
        points.append(skin_positions(skin, rest.world_position[:, 0], rest.world_matrix[:, 0]))
    allp = np.concatenate(points) if points else rest.world_position[:, 0]
    if allp.shape[0] == 0:
        return 0.0
    return float(np.linalg.norm(allp.max(axis=0) - allp.min(axis=0)))
