"""Put clips back into the glTF they came from, changing nothing else.

`replace_animations` rebuilds only the animations it is given: a track still `pristine`
keeps its original sampler and accessors; a changed track gets new accessors in its original
channel (the channel's extras and extensions kept); channels quatanim does not model
(KHR_animation_pointer, ...) stay as they were. Then `compact` removes the animation
accessors and buffer views nothing references any more and packs the buffers, leaving the
bytes of every other buffer view identical.

New data is written uncompressed. A buffer view compressed with EXT_/KHR_meshopt_compression
keeps its extension object and its compressed bytes, and its fallback buffer stays as it
was; when no view uses the extension any more, it leaves extensionsUsed/extensionsRequired.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from quatanim.errors import InputError
from quatanim.io.gltf_doc import COMPONENT_DTYPES, COMPRESSION_EXTENSIONS, TYPE_WIDTH, GltfDocument
from quatanim.io.gltf_write import BinaryWriter, encode_clips, encode_sampler, float32_times
from quatanim.model import PATHS, Clip, Track

#: Extensions known not to hold accessor or buffer-view indices outside the places
#: `_reference_sites` visits; with any other extension in use, compaction keeps indices
#: stable (unused animation accessors stay, which is valid glTF).
COMPACTION_SAFE_EXTENSIONS = frozenset(
    {
        "KHR_animation_pointer",
        "KHR_draco_mesh_compression",
        "KHR_lights_punctual",
        "KHR_materials_anisotropy",
        "KHR_materials_clearcoat",
        "KHR_materials_diffuse_transmission",
        "KHR_materials_dispersion",
        "KHR_materials_emissive_strength",
        "KHR_materials_ior",
        "KHR_materials_iridescence",
        "KHR_materials_pbrSpecularGlossiness",
        "KHR_materials_sheen",
        "KHR_materials_specular",
        "KHR_materials_transmission",
        "KHR_materials_unlit",
        "KHR_materials_variants",
        "KHR_materials_volume",
        "KHR_mesh_quantization",
        "KHR_node_visibility",
        "KHR_texture_basisu",
        "KHR_texture_transform",
        "KHR_xmp_json_ld",
        "EXT_mesh_gpu_instancing",
        "EXT_texture_webp",
        "EXT_texture_avif",
        "EXT_lights_image_based",
        # Hold buffer indices and byte ranges only, which `_pack_buffers` rewrites.
        "EXT_meshopt_compression",
        "KHR_meshopt_compression",
    }
)


#: What is said of a required extension quatanim does not know (reader warning, validate).
UNKNOWN_EXTENSION = (
    "{name} is required, and quatanim does not know it: data it changes are read and "
    "written as plain glTF (kept listed as required)"
)


def unknown_required_extensions(doc: GltfDocument) -> list[tuple[int, str]]:
    """(index, name) of each extension in extensionsRequired that quatanim does not know
    (not in `COMPACTION_SAFE_EXTENSIONS`): it may change what data mean, and quatanim
    reads and writes them as plain glTF."""
    required = doc.json.get("extensionsRequired")
    if not isinstance(required, list):
        return []
    return [
        (i, name)
        for i, name in enumerate(required)
        if isinstance(name, str) and name not in COMPACTION_SAFE_EXTENSIONS
    ]


def copy_json(value: Any) -> Any:
    """A deep copy of parsed JSON (dicts, lists, str, numbers, bools, None): a JSON round
    trip, several times faster than copy.deepcopy on big documents. Floats survive exactly
    (repr round-trips) and key order is kept."""
    return json.loads(json.dumps(value, allow_nan=True))


def replace_animations(
    doc: GltfDocument,
    clips: Sequence[Clip],
    writer_factory: Callable[[GltfDocument], BinaryWriter] = BinaryWriter,
) -> GltfDocument:
    """A new document where each clip replaces the animation it was read from.

    Clips with ``source_index`` None are appended as new animations; animations of `doc`
    with no clip are removed. The input document is not modified. New data goes through
    ``writer_factory(document)`` (an `EncodingWriter` stores compressed tracks).
    """
    out = GltfDocument(
        copy_json(doc.json),
        list(doc.buffers),
        path=doc.path,
        base_dir=doc.base_dir,
        is_glb=doc.is_glb,
    )
    out.share_caches(doc)  # same buffer views until `compact`
    old_animations = doc.items("animations")
    first_new_accessor = len(out.json.get("accessors", []))
    first_new_view = len(out.json.get("bufferViews", []))
    writer = writer_factory(out)
    new_animations: list[dict[str, Any]] = []
    for clip in clips:
        if clip.source_index is None:
            nodes = {t.target: t.node for t in clip.tracks if t.node is not None}
            new_animations.extend(encode_clips(out, [clip], nodes, writer))
        else:
            new_animations.append(_rebuild(out, old_animations[clip.source_index], clip, writer))
    writer.finish()
    if new_animations:
        out.json["animations"] = new_animations
    else:
        out.json.pop("animations", None)
    compact(
        out,
        old_accessors=_sampler_accessors(old_animations),
        first_new_accessor=first_new_accessor,
        first_new_view=first_new_view,
    )
    drop_unused_compression(out.json)
    return out


def drop_unused_compression(doc: dict[str, Any]) -> None:
    """Take EXT_/KHR_meshopt_compression out of extensionsUsed and extensionsRequired when
    no buffer view or buffer uses it any more."""
    for name in COMPRESSION_EXTENSIONS:
        if any(
            name in _extensions(item)
            for key in ("bufferViews", "buffers")
            if isinstance(doc.get(key), list)
            for item in doc[key]
        ):
            continue
        for key in ("extensionsUsed", "extensionsRequired"):
            listed = doc.get(key)
            if isinstance(listed, list) and name in listed:
                listed.remove(name)
                if not listed:
                    del doc[key]


def _extensions(item: Any) -> dict[str, Any]:
    exts = item.get("extensions") if isinstance(item, dict) else None
    return exts if isinstance(exts, dict) else {}


def _rebuild(out: GltfDocument, old: dict[str, Any], clip: Clip, writer: BinaryWriter) -> dict:
    """One animation: original channel order, unmodeled channels kept, new tracks appended."""
    old_samplers = old.get("samplers", [])
    by_channel: dict[int, Track] = {}
    extra_tracks: list[Track] = []
    for track in clip.tracks:
        if track.source is not None and track.source.animation == clip.source_index:
            by_channel[track.source.channel] = track
        else:
            extra_tracks.append(track)
    modeled = _modeled_channels(old)
    samplers: list[dict[str, Any]] = []
    kept_sampler: dict[int, int] = {}  # old sampler index -> new, for shared pristine samplers
    channels: list[dict[str, Any]] = []
    for ci, channel in enumerate(old.get("channels", [])):
        if ci in modeled and ci not in by_channel:
            continue  # the operation dropped this track
        found = by_channel.get(ci)
        new_channel = copy_json(channel)
        if found is None or found.pristine:
            si = channel["sampler"]
            if si not in kept_sampler:
                samplers.append(copy_json(old_samplers[si]))
                kept_sampler[si] = len(samplers) - 1
            new_channel["sampler"] = kept_sampler[si]
        else:
            sampler = copy_json(old_samplers[channel["sampler"]])
            sampler.update(
                encode_sampler(
                    writer,
                    found,
                    f"{clip.name}: {found.target}",
                    input_accessor=_same_times(out, found),
                    output_accessor=_same_values(out, found, old_samplers[channel["sampler"]]),
                )
            )
            samplers.append(sampler)
            new_channel["sampler"] = len(samplers) - 1
            new_channel["target"]["path"] = found.path
        channels.append(new_channel)
    for track in extra_tracks:
        (encoded,) = encode_clips(out, [Clip(clip.name, [track])], {}, writer)
        samplers.append(encoded["samplers"][0])
        channels.append({"sampler": len(samplers) - 1, "target": encoded["channels"][0]["target"]})
    animation = copy_json({k: v for k, v in old.items() if k not in ("channels", "samplers")})
    if clip.name is not None:
        animation["name"] = clip.name
    result = {}
    # Keep the original key order (channels/samplers where they were).
    for key in old:
        if key == "channels":
            result["channels"] = channels
        elif key == "samplers":
            result["samplers"] = samplers
        elif key in animation:
            result[key] = animation[key]
    for key, value in animation.items():
        result.setdefault(key, value)
    result.setdefault("channels", channels)
    result.setdefault("samplers", samplers)
    return result


def _same_times(doc: GltfDocument, track: Track) -> int | None:
    """The track's original input accessor when its key times are still exactly those."""
    if track.source is None or _count(doc, track.source.input_accessor) != track.key_count:
        return None  # (a new count: nothing to decode)
    old = doc.read_accessor(track.source.input_accessor)[:, 0].astype(np.float32)
    new = float32_times(track, track.target)
    return track.source.input_accessor if np.array_equal(old, new) else None


def _same_values(doc: GltfDocument, track: Track, sampler: dict[str, Any]) -> int | None:
    """The track's original output accessor when its values and interpolation are still
    exactly those (a retime moves times only: quantized keys stay as they were stored)."""
    if track.source is None or sampler.get("interpolation", "LINEAR") != track.interpolation:
        return None
    new = np.asarray(track.values, dtype=np.float64).reshape(-1, track.width)
    if track.path == "weights":
        new = new.reshape(-1, 1)
    if _count(doc, track.source.output_accessor) != new.shape[0]:
        return None  # (a new count: nothing to decode)
    old = doc.read_accessor(track.source.output_accessor)
    return track.source.output_accessor if np.array_equal(old, new) else None


def _count(doc: GltfDocument, index: int) -> Any:
    """Accessor `index`'s count as its JSON gives it (None when it cannot be read)."""
    accessors = doc.json.get("accessors")
    if not isinstance(accessors, list) or not 0 <= index < len(accessors):
        return None
    accessor = accessors[index]
    return accessor.get("count") if isinstance(accessor, dict) else None


def _modeled_channels(animation: dict[str, Any]) -> set[int]:
    return {
        i
        for i, ch in enumerate(animation.get("channels", []))
        if ch.get("target", {}).get("path") in PATHS
        and ch.get("target", {}).get("node") is not None
    }


def _sampler_accessors(animations: list[dict[str, Any]]) -> set[int]:
    out = set()
    for anim in animations:
        for sampler in anim.get("samplers", []):
            for key in ("input", "output"):
                if isinstance(sampler.get(key), int):
                    out.add(sampler[key])
    return out


# -- compaction ---------------------------------------------------------------------------
def _index(value: Any, count: int) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value < count


def _objects(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(v, dict) for v in value)


def references_well_formed(doc: dict[str, Any]) -> bool:
    """True when every place `_reference_sites` visits has the shape the spec gives it
    (arrays of objects, indices in range), so compaction can renumber accessors and buffer
    views safely. Documents that break it still read (quatanim reads only what it needs)
    and are written with every index left as it was."""
    for key in ("meshes", "skins", "animations", "nodes", "accessors", "images", "bufferViews"):
        if key in doc and not _objects(doc[key]):
            return False
    if not isinstance(doc.get("extensionsUsed", []), list):
        return False
    accessors = len(doc.get("accessors", []))
    views = len(doc.get("bufferViews", []))
    for mesh in doc.get("meshes", []):
        prims = mesh.get("primitives", [])
        if not _objects(prims):
            return False
        for prim in prims:
            attrs = prim.get("attributes", {})
            targets = prim.get("targets", [])
            if not isinstance(attrs, dict) or not _objects(targets):
                return False
            for table in (attrs, *targets):
                if not all(_index(v, accessors) for v in table.values()):
                    return False
            if "indices" in prim and not _index(prim["indices"], accessors):
                return False
            exts = prim.get("extensions", {})
            if not isinstance(exts, dict):
                return False
            draco = exts.get("KHR_draco_mesh_compression")
            if (
                isinstance(draco, dict)
                and "bufferView" in draco
                and not _index(draco["bufferView"], views)
            ):
                return False
    for skin in doc.get("skins", []):
        if "inverseBindMatrices" in skin and not _index(skin["inverseBindMatrices"], accessors):
            return False
    for anim in doc.get("animations", []):
        samplers = anim.get("samplers", [])
        if not _objects(samplers):
            return False
        for sampler in samplers:
            if any(k in sampler and not _index(sampler[k], accessors) for k in ("input", "output")):
                return False
    for node in doc.get("nodes", []):
        exts = node.get("extensions", {})
        if not isinstance(exts, dict):
            return False
        inst = exts.get("EXT_mesh_gpu_instancing")
        if isinstance(inst, dict):
            attrs = inst.get("attributes", {})
            if not isinstance(attrs, dict) or not all(_index(v, accessors) for v in attrs.values()):
                return False
    for accessor in doc.get("accessors", []):
        if "bufferView" in accessor and not _index(accessor["bufferView"], views):
            return False
        sparse = accessor.get("sparse")
        if sparse is not None:
            if not isinstance(sparse, dict):
                return False
            for part in ("indices", "values"):
                piece = sparse.get(part)
                if piece is not None and not (
                    isinstance(piece, dict) and _index(piece.get("bufferView"), views)
                ):
                    return False
    for image in doc.get("images", []):
        if "bufferView" in image and not _index(image["bufferView"], views):
            return False
    buffers = doc.get("buffers", [])
    if not _objects(buffers):
        return False
    for view in doc.get("bufferViews", []):
        if not _index(view.get("buffer"), len(buffers)):
            return False
        for key in ("byteOffset", "byteLength"):
            if key in view and not (isinstance(view[key], int) and not isinstance(view[key], bool)):
                return False
    return True


def _reference_sites(doc: dict[str, Any]) -> tuple[list[tuple[dict, str]], list[tuple[dict, str]]]:
    """Every (object, key) holding an accessor index, and every one holding a buffer-view index."""
    acc: list[tuple[dict, str]] = []
    views: list[tuple[dict, str]] = []
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []):
            attrs = prim.get("attributes", {})
            acc.extend((attrs, k) for k in attrs)
            if "indices" in prim:
                acc.append((prim, "indices"))
            for target in prim.get("targets", []):
                acc.extend((target, k) for k in target)
            draco = prim.get("extensions", {}).get("KHR_draco_mesh_compression")
            if isinstance(draco, dict) and "bufferView" in draco:
                views.append((draco, "bufferView"))
    for skin in doc.get("skins", []):
        if "inverseBindMatrices" in skin:
            acc.append((skin, "inverseBindMatrices"))
    for anim in doc.get("animations", []):
        for sampler in anim.get("samplers", []):
            acc.extend((sampler, k) for k in ("input", "output") if k in sampler)
    for node in doc.get("nodes", []):
        inst = node.get("extensions", {}).get("EXT_mesh_gpu_instancing")
        if isinstance(inst, dict):
            attrs = inst.get("attributes", {})
            acc.extend((attrs, k) for k in attrs)
    for accessor in doc.get("accessors", []):
        if "bufferView" in accessor:
            views.append((accessor, "bufferView"))
        sparse = accessor.get("sparse")
        if isinstance(sparse, dict):
            for part in ("indices", "values"):
                if isinstance(sparse.get(part), dict) and "bufferView" in sparse[part]:
                    views.append((sparse[part], "bufferView"))
    for image in doc.get("images", []):
        if "bufferView" in image:
            views.append((image, "bufferView"))
    return acc, views


def compact(
    doc: GltfDocument, *, old_accessors: set[int], first_new_accessor: int, first_new_view: int
) -> None:
    """Remove the old animation accessors nothing references now, and the buffer views only
    they used, then pack the buffers. New accessors and views (appended from
    `first_new_*` on) move into the freed slots first, so every other accessor and view
    keeps its index (it shifts only when fewer animation accessors remain than before).
    Other data keeps its bytes and its alignment modulo 16. Skipped when an extension in use
    might hold indices quatanim cannot see."""
    if not references_well_formed(doc.json):
        return  # indices it cannot follow stay as they are (new data is only appended)
    used = set(doc.json.get("extensionsUsed", []))
    if used - COMPACTION_SAFE_EXTENSIONS:
        return
    if any(
        set(_extensions(v)) - set(COMPRESSION_EXTENSIONS) for v in doc.json.get("bufferViews", [])
    ):
        return  # a view extension that may point into buffers in ways not known here
    accessors = doc.json.get("accessors", [])
    acc_sites, _ = _reference_sites(doc.json)
    referenced = {obj[key] for obj, key in acc_sites}
    dead = {i for i in old_accessors if i not in referenced and i < first_new_accessor}
    if not dead:
        return
    candidate_views = set()
    for i in dead:
        candidate_views.add(accessors[i].get("bufferView"))
        sparse = accessors[i].get("sparse") or {}
        for part in ("indices", "values"):
            candidate_views.add((sparse.get(part) or {}).get("bufferView"))
    new_list, remap = _reuse_slots(accessors, dead, first_new_accessor)
    for obj, key in acc_sites:
        obj[key] = remap[obj[key]]
    if new_list:
        doc.json["accessors"] = new_list
    else:
        doc.json.pop("accessors", None)
    _, view_sites = _reference_sites(doc.json)
    views = doc.json.get("bufferViews", [])
    still_used = {obj[key] for obj, key in view_sites}
    dead_views = {
        v
        for v in candidate_views
        if isinstance(v, int) and v not in still_used and v < first_new_view
    }
    shrunk = False
    for v in sorted(candidate_views & still_used):
        if isinstance(v, int) and v < first_new_view:
            shrunk |= _shrink_view(doc, v, [obj for obj, key in view_sites if obj[key] == v])
    if shrunk and not dead_views:
        _pack_buffers(doc)
    if dead_views:
        new_views, vremap = _reuse_slots(views, dead_views, first_new_view)
        for obj, key in view_sites:
            obj[key] = vremap[obj[key]]
        if new_views:
            doc.json["bufferViews"] = new_views
        else:
            doc.json.pop("bufferViews", None)
        _pack_buffers(doc)
    doc.clear_caches()


def _shrink_view(doc: GltfDocument, index: int, users: list[Any]) -> bool:
    """A view that dead animation accessors shared with live ones (all animation accessors
    in one view, as gltf-transform writes them) keeps only the live accessors' bytes: they
    move into a buffer of their own (each at its old offset modulo 16), the accessors' byte
    offsets follow, and `_pack_buffers` then drops the old range. Only a plain view is
    shrunk: no stride, no extension, used by plain accessors (no sparse, no matrix)."""
    view = doc.json["bufferViews"][index]
    if not isinstance(view, dict) or "byteStride" in view or view.get("extensions"):
        return False
    spans = []
    for acc in users:
        kind = acc.get("type") if isinstance(acc, dict) else None
        ctype = acc.get("componentType") if isinstance(acc, dict) else None
        if kind not in TYPE_WIDTH or str(kind).startswith("MAT") or ctype not in COMPONENT_DTYPES:
            return False
        if "sparse" in acc or not _is_count(acc.get("count")):
            return False
        start = acc.get("byteOffset", 0)
        if not _is_count(start):
            return False
        size = acc["count"] * TYPE_WIDTH[kind] * COMPONENT_DTYPES[ctype].itemsize
        spans.append((start, start + size, acc))
    try:
        data = doc.buffer_view_bytes(index)
    except InputError:
        return False
    live = sum(end - start for start, end, _ in spans)
    if len(data) - live < 16 or any(end > len(data) for _, end, _ in spans):
        return False  # (overlapping accessors count twice: then nothing is gained either)
    out = bytearray()
    placed: dict[tuple[int, int], int] = {}
    for start, end, acc in sorted(spans, key=lambda span: span[:2]):
        if (start, end) not in placed:
            out.extend(b"\0" * ((start - len(out)) % 16))
            placed[(start, end)] = len(out)
            out.extend(data[start:end])
        if "byteOffset" in acc or placed[(start, end)]:
            acc["byteOffset"] = placed[(start, end)]
    doc.buffers.append(bytes(out))
    doc.json.setdefault("buffers", []).append({"byteLength": len(out)})
    view["buffer"] = len(doc.buffers) - 1
    view["byteOffset"] = 0
    view["byteLength"] = len(out)
    return True


def _reuse_slots(items: list[Any], dead: set[int], first_new: int) -> tuple[list[Any], dict]:
    """Drop `dead` items; the items from `first_new` on fill the lowest dead slots first.

    Returns the new list and the map old index -> new index (dead indices absent).
    """
    holes = sorted(dead)
    fresh = list(range(first_new, len(items)))
    fill = dict(zip(holes, fresh, strict=False))  # hole -> fresh item moved into it
    moved = set(fill.values())
    out: list[Any] = []
    remap: dict[int, int] = {}
    for i in range(first_new):
        if i in fill:
            remap[fill[i]] = len(out)
            out.append(items[fill[i]])
        elif i not in dead:
            remap[i] = len(out)
            out.append(items[i])
    for i in fresh:
        if i not in moved:
            remap[i] = len(out)
            out.append(items[i])
    return out, remap


def _pack_buffers(doc: GltfDocument) -> None:
    """Rebuild each buffer from the byte ranges that remain, in their original byte order.

    The ranges are the views' own, and the compressed ranges of EXT_/KHR_meshopt_compression
    views (in the buffer their extension names). A range's new offset keeps its old offset
    modulo 16, so every accessor stays aligned. A fallback buffer without data keeps its
    JSON and the views their offsets in it. A buffer nothing uses any more is dropped.
    """
    views = doc.json.get("bufferViews", [])
    buffers = doc.json.get("buffers", [])
    ranges: list[tuple[int, int, int, dict[str, Any]]] = []
    referenced: set[int] = set()
    for view in views:
        b = view.get("buffer", 0) if isinstance(view, dict) else None
        holders = [(b, view)]
        for spec in _compressed_ranges(view):
            holders.append((spec.get("buffer"), spec))
        for buf, holder in holders:
            if not isinstance(buf, int) or not 0 <= buf < len(doc.buffers):
                return  # a view that was never read and is not sound: leave all as it is
            referenced.add(buf)
            if doc.buffers[buf] is None and holder is view:
                continue  # a fallback buffer without data: offsets in it stay
            start, length = holder.get("byteOffset", 0), holder.get("byteLength")
            if not (_has_data(doc, buf) and _is_count(start) and _is_count(length)):
                return  # a range that was never read and is not sound: leave all as it is
            ranges.append((buf, start, length, holder))
    # Each buffer's parts (padding and ranges) and length, laid out before any byte is
    # copied: a buffer whose ranges keep their places, with zeros between them (one just
    # written), would be rebuilt byte for byte, so it is kept as it is.
    parts: list[list[bytes | memoryview] | None] = [
        None if data is None else [] for data in doc.buffers
    ]
    lengths = [0] * len(doc.buffers)
    moved = [False] * len(doc.buffers)
    for b, start, length, holder in sorted(ranges, key=lambda r: (r[0], r[1])):
        source, out = doc.buffers[b], parts[b]
        assert source is not None and out is not None  # ranges are only in buffers with data
        pad = (start - lengths[b]) % 16
        if pad:
            out.append(b"\0" * pad)
        offset = lengths[b] + pad
        moved[b] = moved[b] or offset != start or source[lengths[b] : start] != bytes(pad)
        if offset or "byteOffset" in holder:
            holder["byteOffset"] = offset
        out.append(memoryview(source)[start : start + length])
        lengths[b] = offset + length
    new_data: list[bytes | None] = []
    for b, out in enumerate(parts):
        source = doc.buffers[b]
        if out is None or source is None:
            new_data.append(None)
        elif not moved[b] and lengths[b] == len(source):
            new_data.append(source)
        else:
            new_data.append(b"".join(out))
    keep = [i for i, data in enumerate(new_data) if data or (data is None and i in referenced)]
    remap = {old: new for new, old in enumerate(keep)}
    for view in views:
        view["buffer"] = remap[view.get("buffer", 0)]
        for spec in _compressed_ranges(view):
            spec["buffer"] = remap[spec["buffer"]]
    doc.buffers = []
    new_buffers = []
    for i in keep:
        data = new_data[i]
        doc.buffers.append(data)
        new_buffers.append(
            dict(buffers[i]) if data is None else dict(buffers[i], byteLength=len(data))
        )
    if new_buffers:
        doc.json["buffers"] = new_buffers
    else:
        doc.json.pop("buffers", None)


def _has_data(doc: GltfDocument, index: Any) -> bool:
    return (
        isinstance(index, int) and 0 <= index < len(doc.buffers) and doc.buffers[index] is not None
    )


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value >= 0


def _compressed_ranges(view: Any) -> list[dict[str, Any]]:
    """The EXT_/KHR_meshopt_compression objects of a view (each names a compressed range)."""
    exts = _extensions(view)
    return [exts[n] for n in COMPRESSION_EXTENSIONS if isinstance(exts.get(n), dict)]
