"""Untrusted glTF: every malformed file gives exit 1, one exact line, and no output file."""

from __future__ import annotations

import copy
import json
import random
import shutil
import struct
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from quatanim.cli import main
from quatanim.errors import QuatanimError
from quatanim.io.gltf_doc import parse_gltf
from quatanim.io.gltf_read import read_clips

from .conftest import ASSETS

HERE = Path(__file__).resolve().parent / "malformed"
CASES = json.loads((HERE / "cases.json").read_text())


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
    """Any JSON value replaced by anything: the reader loads or raises QuatanimError."""
    spec = importlib_corpus()
    doc, payload = spec.base_document()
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
    blob = spec.glb(doc, payload) if as_glb else json.dumps(doc).encode()
    try:
        parsed = parse_gltf(blob, "fuzz.gltf", base_dir=str(HERE))
        read_clips(parsed)
    except QuatanimError:
        pass


def importlib_corpus():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_corpus", HERE / "make_corpus.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
