"""Untrusted glTF: every malformed file gives exit 1, one exact line, and no output file."""

from __future__ import annotations

import contextlib
import copy
import json
import random
import shutil
import struct
from pathlib import Path
from unittest import mock

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from quatanim.cli import main
from quatanim.errors import QuatanimError
from quatanim.io.gltf_doc import COMPRESSION_EXTENSIONS, load_gltf, parse_gltf
from quatanim.io.gltf_meshopt import MAX_RATIO
from quatanim.io.gltf_read import read_clips

from .conftest import ASSETS
from .glb_files import glb_bytes

HERE = Path(__file__).resolve().parent / "malformed"
CASES = json.loads((HERE / "cases.json").read_text())


def importlib_corpus():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_corpus", HERE / "make_corpus.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.gltf_invalid_ok
@pytest.mark.parametrize("case", CASES, ids=[c["file"] for c in CASES])
@pytest.mark.parametrize("command", ["convert", "info"])
def test_malformed_file_exact_error(tmp_path: Path, case: dict, command: str):
    src = tmp_path / case["file"]
    shutil.copy(HERE / case["file"], src)
    out = tmp_path / "out.glb"
    args = [command, str(src)] + (["-o", str(out)] if command == "convert" else [])
    result = CliRunner().invoke(main, args, catch_exceptions=False)
    assert result.exit_code == 1, result.output
    assert result.output == "Error: " + case["error"].format(f=src) + "\n", case["what"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [case["file"]]


def test_corpus_is_current(tmp_path: Path):
    """The committed corpus is what make_corpus.py builds (so the cases above are real)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_corpus", HERE / "make_corpus.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    for name, data, error, _ in module.cases():
        assert (HERE / name).read_bytes() == data, name
        assert any(c["file"] == name and c["error"] == error for c in CASES)
    for name, data, _ in module.readable():
        assert (HERE / name).read_bytes() == data, name
    listed = {c["file"] for c in CASES} | {name for name, _, _ in module.readable()}
    assert {p.name for p in HERE.iterdir() if p.suffix in (".gltf", ".glb")} == listed


@pytest.mark.parametrize("name", [n for n, _, _ in importlib_corpus().readable()])
def test_readable_corpus_files_read(tmp_path: Path, name: str):
    """Unusual but valid (meshopt-compressed keys): every reading command succeeds."""
    src = tmp_path / name
    shutil.copy(HERE / name, src)
    for args in (
        ["info", src],
        ["validate", src],
        ["convert", src, "-o", tmp_path / "out.glb"],
        ["convert", src, "-o", tmp_path / "out.csv"],
        ["resample", src, "-o", tmp_path / "resampled.gltf", "--tolerance", "0.1"],
    ):
        result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
        assert result.exit_code == 0, (args[0], result.output)


def _seed_bytes() -> bytes:
    return (ASSETS / "BoxAnimated" / "BoxAnimated.glb").read_bytes()


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_glb_loads_or_raises_own_error(data):
    """Random byte flips, truncations and chunk-length lies never escape as other errors."""
    blob = bytearray(_seed_bytes())
    kind = data.draw(st.sampled_from(["flip", "truncate", "length", "json"]))
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 8))):
            i = data.draw(st.integers(0, len(blob) - 1))
            blob[i] = data.draw(st.integers(0, 255))
    elif kind == "truncate":
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    elif kind == "length":
        offset = data.draw(st.sampled_from([8, 12]))
        struct.pack_into("<I", blob, offset, data.draw(st.integers(0, 2**32 - 1)))
    else:
        # Mutate the JSON chunk text: swap digits so indices and counts go wrong.
        json_len = struct.unpack_from("<I", blob, 12)[0]
        rng = random.Random(data.draw(st.integers(0, 2**32)))
        for _ in range(5):
            i = rng.randrange(20, 20 + json_len)
            if chr(blob[i]).isdigit():
                blob[i] = ord(rng.choice("0123456789"))
    try:
        doc = parse_gltf(bytes(blob), "fuzz.glb", base_dir=str(HERE))
        for clip in read_clips(doc):
            for track in clip.tracks:
                assert track.values.shape[0] == track.times.shape[0]
    except QuatanimError:
        pass


@contextlib.contextmanager
def bounded_decoder():
    """meshopt's decoder, refusing (as a test failure) any call that could allocate more
    than MAX_RATIO times the compressed bytes it is given."""
    import meshopt

    real = meshopt.decode_gltf_buffer

    def checked(source, count, size, mode, filter=None):
        assert count * size <= MAX_RATIO * len(source), (count, size, len(source))
        return real(source, count, size, mode, filter)

    with mock.patch.object(meshopt, "decode_gltf_buffer", checked):
        yield


def _read_everything(blob: bytes, name: str) -> None:
    """Parse, read every animation, and decode every compressed view."""
    doc = parse_gltf(blob, name, base_dir=str(HERE))
    for clip in read_clips(doc):
        for track in clip.tracks:
            assert track.values.shape[0] == track.times.shape[0]
    views = doc.json.get("bufferViews")
    for i, view in enumerate(views if isinstance(views, list) else []):
        exts = view.get("extensions") if isinstance(view, dict) else None
        if isinstance(exts, dict) and any(n in exts for n in COMPRESSION_EXTENSIONS):
            doc.buffer_view_bytes(i)


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_compressed_data_loads_or_raises_own_error(data):
    """Random byte changes in a compressed stream (EXT v0 or KHR v1), or a cut, give a
    clean decode or a QuatanimError: never another exception, never a large allocation."""
    corpus = importlib_corpus()
    ext, version = data.draw(st.sampled_from([(corpus.EXT, 0), (corpus.KHR, 1)]))
    doc, payload = corpus.compressed_document(ext, version)
    blob = bytearray(payload)
    start = 12  # the compressed stream follows the 12 bytes of key times
    kind = data.draw(st.sampled_from(["flip", "flip", "truncate"]))
    if kind == "flip":
        for _ in range(data.draw(st.integers(1, 6))):
            i = data.draw(st.integers(start, len(blob) - 1))
            blob[i] = data.draw(st.integers(0, 255))
    else:
        cut = data.draw(st.integers(start + 1, len(blob) - 1))
        blob = blob[:cut]
        doc["buffers"][0]["byteLength"] = cut
        doc["bufferViews"][1]["extensions"][ext]["byteLength"] = cut - start
    as_glb = data.draw(st.booleans())
    encoded = glb_bytes(doc, bytes(blob)) if as_glb else corpus.embedded(doc, bytes(blob))
    with bounded_decoder(), contextlib.suppress(QuatanimError):
        _read_everything(encoded, "fuzz.glb" if as_glb else "fuzz.gltf")


def _json_paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _json_paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _json_paths(v, (*prefix, i))


WEIRD_VALUES = [
    None,
    -1,
    0,
    3,
    2**40,
    1.5,
    -0.0,
    float("inf"),
    "x",
    "",
    [],
    [0],
    {},
    {"a": 1},
    True,
    "data:,",
    "../x.bin",
    "a.bin",
]


@settings(max_examples=400, deadline=None)
@given(st.data())
def test_mutated_json_loads_or_raises_own_error(data):
    """Any JSON value replaced by anything: the reader loads or raises QuatanimError (also
    in a document with a meshopt-compressed view and a fallback buffer without data, where
    no count, stride or length may make the decoder allocate much)."""
    spec = importlib_corpus()
    base = data.draw(st.sampled_from(["plain", "EXT", "KHR"]))
    if base == "plain":
        doc, payload = spec.base_document()
    else:
        ext = spec.EXT if base == "EXT" else spec.KHR
        doc, payload = spec.compressed_document(ext, 0 if base == "EXT" else 1)
    as_glb = data.draw(st.booleans())
    if not as_glb:
        doc = json.loads(spec.embedded(doc, payload))
    paths = list(_json_paths(doc))
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths[1:]))
        target = doc
        try:
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = copy.deepcopy(data.draw(st.sampled_from(WEIRD_VALUES)))
        except (KeyError, IndexError, TypeError):
            continue
    blob = glb_bytes(doc, payload) if as_glb else json.dumps(doc).encode()
    with bounded_decoder(), contextlib.suppress(QuatanimError):
        _read_everything(blob, "fuzz.gltf")


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_json_rewrites_or_raises_own_error(data):
    """Garbage anywhere in a real document (meshes, images, views, extensions) that the
    reader does not need: rewriting the animations (as resample and convert do) either
    works, keeping what it cannot follow as it was, or raises QuatanimError."""
    from quatanim.io.gltf_doc import GltfDocument
    from quatanim.io.gltf_rewrite import replace_animations
    from quatanim.ops import fix_clip_signs

    base = load_gltf(ASSETS / "CesiumMilkTruck" / "CesiumMilkTruck.gltf")
    doc = copy.deepcopy(base.json)
    paths = list(_json_paths(doc))
    for _ in range(data.draw(st.integers(1, 2))):
        path = data.draw(st.sampled_from(paths[1:]))
        target = doc
        try:
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = copy.deepcopy(data.draw(st.sampled_from(WEIRD_VALUES)))
        except (KeyError, IndexError, TypeError):
            continue
    mutated = GltfDocument(doc, base.buffers, path=base.path, base_dir=base.base_dir)
    try:
        clips = read_clips(mutated)
        out = replace_animations(mutated, [fix_clip_signs(c) for c in clips])
        for name in ("out.glb", "out.gltf"):
            out.to_bytes(str(Path(base.base_dir) / name))
    except QuatanimError:
        return
