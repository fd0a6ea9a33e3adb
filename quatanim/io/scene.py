"""A new glTF scene for clips read from CSV: one node per target, a visible mesh on each."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from quatanim import __version__
from quatanim.io.gltf_doc import GltfDocument
from quatanim.io.gltf_write import BinaryWriter, encode_clips
from quatanim.io.mesh import MeshData
from quatanim.model import Clip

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
    doc.json["meshes"] = [_mesh_json(writer, mesh)]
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
