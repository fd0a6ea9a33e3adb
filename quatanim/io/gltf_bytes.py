"""What a glTF document stores for its animations: bytes and encoding.

**Animation bytes** are the bytes of the buffer views that only animation samplers use, as
stored: a view compressed with EXT_/KHR_meshopt_compression counts its compressed length,
any other view its ``byteLength`` (sparse accessors count their index and value views). A
view that anything else also uses (a mesh, an image, a skin) does not count. This one
function measures every file quatanim reports on (``info``, the summary lines, ``--report``
and the benchmarks, for every tool's output alike).

Per animation, a view used by one animation counts for it; a view shared by several (as
compressed files keep all key times in one view) is split between them in proportion to the
bytes their accessors take in it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from quatanim.io.gltf_doc import COMPONENT_DTYPES, TYPE_WIDTH, GltfDocument
from quatanim.io.gltf_meshopt import COMPRESSION_EXTENSIONS

COMPONENT_NAMES = {
    5120: "BYTE",
    5121: "UNSIGNED_BYTE",
    5122: "SHORT",
    5123: "UNSIGNED_SHORT",
    5125: "UNSIGNED_INT",
    5126: "FLOAT",
}


@dataclass
class AnimationBytes:
    """`total` animation bytes of a document, `per_animation` (in document order, summing to
    the total) and the stored bytes of each counted view."""

    total: int = 0
    per_animation: list[int] = field(default_factory=list)
    views: dict[int, int] = field(default_factory=dict)


def _ext(item: Any) -> dict[str, Any]:
    exts = item.get("extensions") if isinstance(item, dict) else None
    return exts if isinstance(exts, dict) else {}


def view_compression(view: Any) -> tuple[str, dict[str, Any]] | None:
    """(extension name, extension object) of a compressed buffer view, else None."""
    exts = _ext(view)
    for name in COMPRESSION_EXTENSIONS:
        if isinstance(exts.get(name), dict):
            return name, exts[name]
    return None


def stored_length(view: Any) -> int:
    """The bytes a buffer view stores: the compressed length for compressed views."""
    found = view_compression(view)
    length = found[1].get("byteLength") if found else view.get("byteLength")
    return length if isinstance(length, int) and not isinstance(length, bool) else 0


def _list(js: dict[str, Any], key: str) -> list[Any]:
    value = js.get(key)
    return value if isinstance(value, list) else []


def _accessor_views(acc: dict[str, Any]) -> list[int]:
    out = []
    if isinstance(acc.get("bufferView"), int):
        out.append(acc["bufferView"])
    sparse = acc.get("sparse")
    if isinstance(sparse, dict):
        for part in ("indices", "values"):
            v = sparse.get(part)
            if isinstance(v, dict) and isinstance(v.get("bufferView"), int):
                out.append(v["bufferView"])
    return out


def _accessor_bytes(acc: dict[str, Any]) -> int:
    dtype = COMPONENT_DTYPES.get(acc.get("componentType"))  # type: ignore[arg-type]
    width = TYPE_WIDTH.get(acc.get("type"))  # type: ignore[arg-type]
    count = acc.get("count")
    if dtype is None or width is None or not isinstance(count, int):
        return 0
    return dtype.itemsize * width * count


def animation_bytes(doc: GltfDocument | dict[str, Any]) -> AnimationBytes:
    """Animation bytes of a document (see the module docstring); robust to odd JSON (what it
    cannot read does not count)."""
    js = doc.json if isinstance(doc, GltfDocument) else doc
    accessors = _list(js, "accessors")
    views = _list(js, "bufferViews")
    animations = _list(js, "animations")
    # Accessors used by animation samplers, and by which animation(s).
    users: dict[int, set[int]] = {}
    sampler_ids: set[int] = set()
    for ai, anim in enumerate(animations):
        samplers = anim.get("samplers") if isinstance(anim, dict) else None
        for sampler in samplers if isinstance(samplers, list) else []:
            if not isinstance(sampler, dict):
                continue
            sampler_ids.add(id(sampler))
            for key in ("input", "output"):
                i = sampler.get(key)
                if isinstance(i, int) and 0 <= i < len(accessors):
                    users.setdefault(i, set()).add(ai)
    # Every reference to a view, from animation accessors or anything else.
    from quatanim.io.gltf_rewrite import _reference_sites

    acc_sites, view_sites = _reference_sites(js)
    other_accessors = {obj[key] for obj, key in acc_sites if id(obj) not in sampler_ids}
    owners: dict[int, int] = {}  # id of an object holding a bufferView -> its accessor
    for i, acc in enumerate(accessors):
        if not isinstance(acc, dict):
            continue
        owners[id(acc)] = i
        sparse = acc.get("sparse")
        if isinstance(sparse, dict):
            for part in ("indices", "values"):
                if isinstance(sparse.get(part), dict):
                    owners[id(sparse[part])] = i
    by_view: dict[int, list[tuple[int, int]]] = {}  # view -> (accessor, bytes)
    foreign: set[int] = set()
    for obj, key in view_sites:
        v = obj.get(key)
        if not isinstance(v, int):
            continue
        owner = owners.get(id(obj))
        if owner is None or owner not in users or owner in other_accessors:
            foreign.add(v)
    for i in users:
        acc = accessors[i]
        if not isinstance(acc, dict):
            continue
        for v in _accessor_views(acc):
            by_view.setdefault(v, []).append((i, _accessor_bytes(acc)))
    result = AnimationBytes(per_animation=[0] * len(animations))
    shares = [0.0] * len(animations)
    for v, members in sorted(by_view.items()):
        if v in foreign or not 0 <= v < len(views) or not isinstance(views[v], dict):
            continue
        size = stored_length(views[v])
        result.views[v] = size
        result.total += size
        weights: dict[int, float] = {}
        for acc_index, nbytes in members:
            for ai in users[acc_index]:
                weights[ai] = weights.get(ai, 0.0) + max(nbytes, 1) / len(users[acc_index])
        whole = sum(weights.values())
        for ai, w in weights.items():
            shares[ai] += size * w / whole
    # Whole bytes per animation that add up to the total (largest remainders first).
    floors = [int(np.floor(s + 1e-9)) for s in shares]
    rest = result.total - sum(floors)
    order = sorted(range(len(shares)), key=lambda a: floors[a] - shares[a])
    for a in order[: max(rest, 0)]:
        floors[a] += 1
    result.per_animation = floors
    return result


def accessor_compression(doc: GltfDocument, index: int) -> tuple[str, dict[str, Any]] | None:
    """(extension name, extension object) of the compressed buffer view accessor `index`
    is stored in, else None (also for an accessor without a view)."""
    acc = doc.get("accessors", index, f"/accessors/{index}")
    vi = acc.get("bufferView")
    if not isinstance(vi, int):
        return None
    return view_compression(doc.get("bufferViews", vi, f"/accessors/{index}/bufferView"))


def accessor_encoding(doc: GltfDocument, index: int) -> dict[str, Any]:
    """How accessor `index` is stored: component type, normalized, the buffer view's meshopt
    extension and filter, and the precision (bits): normalized integers their size;
    QUATERNION the filter's K of each element (one number, or [lowest, highest]);
    EXPONENTIAL the mantissa bits its values use and their exponents; float32 None."""
    acc = doc.get("accessors", index, f"/accessors/{index}")
    component = acc.get("componentType")
    out: dict[str, Any] = {
        "component_type": COMPONENT_NAMES.get(component, component),  # type: ignore[arg-type]
        "normalized": bool(acc.get("normalized", False)),
        "compression": None,
        "filter": None,
        "bits": None,
    }
    dtype = COMPONENT_DTYPES.get(component)  # type: ignore[arg-type]
    if dtype is not None and dtype.kind in "iu":
        out["bits"] = dtype.itemsize * 8
    found = accessor_compression(doc, index)
    if found is None:
        return out
    name, spec = found
    out["compression"] = name
    filt = spec.get("filter", "NONE")
    out["filter"] = filt
    if filt not in ("QUATERNION", "EXPONENTIAL"):
        return out
    from quatanim.io.gltf_meshopt import decode_view

    vi = acc["bufferView"]  # (a compressed view: accessor_compression found it)
    view = doc.get("bufferViews", vi, f"/accessors/{index}/bufferView")
    total = sum(len(b) for b in doc.buffers if b is not None)
    raw = decode_view(doc, vi, view, name, spec, 1024 * max(total, 1), apply_filter=False)
    width = TYPE_WIDTH.get(acc.get("type"), 1)  # type: ignore[arg-type]
    offset = acc.get("byteOffset", 0)
    count = acc.get("count", 0)
    if filt == "QUATERNION":
        rows = np.frombuffer(raw, dtype="<i2", count=4 * count, offset=offset).reshape(-1, 4)
        ks = sorted({int(s | 3).bit_length() + 1 for s in np.unique(rows[:, 3])})
        out["bits"] = ks[0] if len(ks) == 1 else [ks[0], ks[-1]]
    else:
        words = np.frombuffer(raw, dtype="<u4", count=width * count, offset=offset)
        m = (words.astype(np.int64) << 40) >> 40
        e = (words.astype(np.int64) << 32) >> 56
        top = int(np.abs(m).max()) if m.size else 0
        out["bits"] = top.bit_length() + 1
        exps = sorted({int(x) for x in np.unique(e)})
        out["exponents"] = exps
    return out
