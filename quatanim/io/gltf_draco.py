"""KHR_draco_mesh_compression: the vertex attributes a Draco-compressed primitive decodes to.

A Draco primitive's attribute accessors carry no bufferView: their data is the attribute with
the unique id that the primitive's extension names (``attributes: {"POSITION": 2, ...}``),
decoded from the extension's bufferView, in the decoder's vertex order (which the primitive's
other data, morph targets included, follows). quatanim reads them so that what it measures on
a compressed mesh (the model's size, the bodies `--distance-tolerance` bounds, `measure`) is
the mesh a viewer shows, not a mesh of zeros. Written back, the compressed bytes and the
extension are kept as they are.

Decoded by DracoPy (Google's decoder), imported only when a document has a Draco accessor.
Integer attributes come back as the integers the accessor's componentType holds, so that
``normalized`` applies as for any accessor; float attributes as float32, dequantized.
"""

from __future__ import annotations

from typing import Any, TypeGuard

import numpy as np

from quatanim.errors import InputError

EXTENSION = "KHR_draco_mesh_compression"


class DracoSource:
    """Where one accessor's data is: Draco attribute `unique_id` of the compressed data in
    buffer view `view`, as the primitive's extension at JSON pointer `extension` names it
    for attribute `name`."""

    __slots__ = ("extension", "name", "unique_id", "view")

    def __init__(self, view: int, unique_id: int, extension: str, name: str) -> None:
        self.view = view
        self.unique_id = unique_id
        self.extension = extension
        self.name = name

    @property
    def pointer(self) -> str:
        """The JSON pointer of the attribute's entry in the extension."""
        return f"{self.extension}/attributes/{self.name}"


def draco_sources(gltf: dict[str, Any]) -> dict[int, DracoSource]:
    """Accessor index -> its `DracoSource`, for every attribute accessor of a primitive that
    uses KHR_draco_mesh_compression (malformed entries are left out: they read as the
    accessor says, zeros without a bufferView)."""
    out: dict[int, DracoSource] = {}
    meshes = gltf.get("meshes")
    for m, mesh in enumerate(meshes if isinstance(meshes, list) else []):
        prims = mesh.get("primitives") if isinstance(mesh, dict) else None
        for p, prim in enumerate(prims if isinstance(prims, list) else []):
            if not isinstance(prim, dict):
                continue
            exts = prim.get("extensions")
            ext = exts.get(EXTENSION) if isinstance(exts, dict) else None
            attrs = prim.get("attributes")
            if not (isinstance(ext, dict) and isinstance(attrs, dict)):
                continue
            view, ids = ext.get("bufferView"), ext.get("attributes")
            if not (_is_index(view) and isinstance(ids, dict)):
                continue
            for name, unique_id in ids.items():
                accessor = attrs.get(name)
                if _is_index(accessor) and _is_index(unique_id):
                    where = f"/meshes/{m}/primitives/{p}/extensions/{EXTENSION}"
                    out.setdefault(accessor, DracoSource(view, unique_id, where, name))
    return out


def decode_draco(data: bytes, path: str, pointer: str) -> Any:
    """The Draco geometry in `data` (the bytes of buffer view `pointer`), decoded."""
    import DracoPy

    try:
        return DracoPy.decode(data)
    except Exception as exc:  # the decoder raises its own types, or RuntimeError
        raise InputError(path, pointer, f"expected Draco-compressed geometry ({exc})") from None


def draco_elements(
    geometry: Any, source: DracoSource, count: int, width: int, dtype: np.dtype[Any], path: str
) -> np.ndarray:
    """Attribute `source.unique_id` of decoded `geometry` as the accessor's raw elements
    (count, width) of `dtype`: what its bufferView would hold uncompressed."""
    attribute = geometry.get_attribute_by_unique_id(source.unique_id)
    if attribute is None:
        raise InputError(
            path, source.pointer, f"the Draco data has no attribute {source.unique_id}"
        )
    data = np.asarray(attribute["data"])
    if data.ndim == 1:
        data = data.reshape(-1, 1)
    if data.shape != (count, width):
        raise InputError(
            path,
            source.pointer,
            f"expected {count} x {width} values (the accessor's count and type), "
            f"the Draco attribute decodes to {data.shape[0]} x {data.shape[1]}",
        )
    if dtype.kind == "f":
        return data.astype(dtype)
    # An integer attribute (a KHR_mesh_quantization position, say) may come back from the
    # decoder as float32 holding its integers: exact, so taken as those integers.
    if data.dtype.kind == "f" and not np.array_equal(data, np.round(data)):
        raise InputError(
            path, source.pointer, f"expected integer data for the accessor's {dtype.name} type"
        )
    info = np.iinfo(dtype)
    if data.size and (data.min() < info.min or data.max() > info.max):
        raise InputError(
            path, source.pointer, f"expected values in {info.min}..{info.max} ({dtype.name})"
        )
    return data.astype(dtype)


def _is_index(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0
