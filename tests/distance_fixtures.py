"""Fixtures shared by the distance-tolerance tests (one resample of Fox per session).

Test modules bind the fixture to a name of their own (``fox_distance =
distance_fixtures.fox_distance``); pytest then sets it up once per module, so the work is
memoized here on the session's base folder."""

from __future__ import annotations

import functools
import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from quatanim.cli import main

from .conftest import ASSETS

FOX = ASSETS / "Fox" / "Fox.glb"


@functools.cache
def _fox_distance(folder: Path) -> tuple[Path, str]:
    folder.mkdir(exist_ok=True)
    out = folder / "fox.glb"
    report = out.with_suffix(".json")
    args = ["resample", FOX, "-o", out, "--distance-tolerance", "0.1%", "--report", report]
    result = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return out, report.read_text()


@pytest.fixture(scope="module")
def fox_distance(tmp_path_factory) -> tuple[Path, dict]:
    """Fox resampled within 0.1% of its size (`--distance-tolerance 0.1%`), and its
    --report."""
    out, report = _fox_distance(tmp_path_factory.getbasetemp() / "fox_distance")
    return out, json.loads(report)


RIGGED_SIMPLE = ASSETS / "RiggedSimple" / "RiggedSimple.glb"


def skinned_morph_model(out: Path) -> Path:
    """RiggedSimple (a skinned cylinder on two bones) with two POSITION morph targets (a
    radial bulge and a lengthwise stretch, a few per cent of its size) whose weights
    its animation drives: 121 LINEAR keys of two slow sines with a little noise. A
    skinned mesh with animated morph weights, as characters with blend shapes have (its
    node made a root, as the validator asks of skinned meshes)."""
    import struct

    import numpy as np
    import pygltflib

    g = pygltflib.GLTF2().load(str(RIGGED_SIMPLE))
    blob = bytearray(g.binary_blob())

    def read(index: int) -> np.ndarray:
        acc = g.accessors[index]
        view = g.bufferViews[acc.bufferView]
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        stride = view.byteStride or 4 * width
        return np.array(
            [struct.unpack_from(f"<{width}f", blob, start + k * stride) for k in range(acc.count)]
        )

    def add(array: np.ndarray, kind: str, bounds: bool, vertex: bool = False) -> int:
        while len(blob) % 4:
            blob.append(0)
        data = np.ascontiguousarray(array, dtype="<f4").tobytes()
        target = 34962 if vertex else None
        g.bufferViews.append(
            pygltflib.BufferView(
                buffer=0, byteOffset=len(blob), byteLength=len(data), target=target
            )
        )
        blob.extend(data)
        acc = pygltflib.Accessor(
            bufferView=len(g.bufferViews) - 1, componentType=5126, count=len(array), type=kind
        )
        if bounds:
            acc.min = [float(x) for x in np.min(array, axis=0).reshape(-1)]
            acc.max = [float(x) for x in np.max(array, axis=0).reshape(-1)]
        g.accessors.append(acc)
        return len(g.accessors) - 1

    # The skinned mesh's node a root, as the validator asks (its parents never moved it).
    g.nodes[0].children = [c for c in g.nodes[0].children if c != 1]
    g.scenes[g.scene or 0].nodes.append(1)
    prim = g.meshes[0].primitives[0]
    pos = read(prim.attributes.POSITION)
    times = read(g.animations[0].samplers[0].input)[:, 0]
    radial = pos - pos.mean(axis=0)
    radial[:, 2] = 0.0
    lengthwise = np.zeros_like(pos)
    lengthwise[:, 2] = (pos[:, 2] - pos[:, 2].min()) * 0.3
    prim.targets = [
        {"POSITION": add(0.4 * radial, "VEC3", True, vertex=True)},
        {"POSITION": add(lengthwise, "VEC3", True, vertex=True)},
    ]
    g.meshes[0].weights = [0.0, 0.0]
    t = np.linspace(times[0], times[-1], 121)
    phase = t / times[-1]
    weights = np.stack(
        [
            0.5 + 0.5 * np.sin(2 * np.pi * 1.3 * phase),
            0.5 + 0.5 * np.sin(2 * np.pi * 0.7 * phase + 1),
        ],
        axis=1,
    )
    weights += np.random.default_rng(7).normal(0.0, 0.002, weights.shape)
    anim = g.animations[0]
    anim.name = "Bend"
    anim.samplers.append(
        pygltflib.AnimationSampler(
            input=add(t[:, None], "SCALAR", True),
            output=add(weights.reshape(-1, 1), "SCALAR", False),
            interpolation="LINEAR",
        )
    )
    anim.channels.append(
        pygltflib.AnimationChannel(
            sampler=len(anim.samplers) - 1,
            target=pygltflib.AnimationChannelTarget(node=1, path="weights"),
        )
    )
    g.buffers[0].byteLength = len(blob)
    g.set_binary_blob(bytes(blob))
    g.save_binary(str(out))
    return out
