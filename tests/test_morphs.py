"""Morph targets on the posed model (quatanim.morphs): the weights' share of the certified
displacement, checked against dense evaluation written here (numpy only: np.interp for
LINEAR, the Hermite formula for CUBICSPLINE, searchsorted for STEP), and the glTF reader's
morph targets and default weights."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from quatanim import compare, kinematics, morphs, posed
from quatanim.cli import main
from quatanim.model import Clip, Joint, Skeleton, Track

from . import distance_fixtures
from .conftest import ASSETS

MORPH_CUBE = ASSETS / "AnimatedMorphCube" / "glTF" / "AnimatedMorphCube.gltf"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def _dense(track: Track, t: np.ndarray) -> np.ndarray:
    """glTF sampler semantics by hand (clamped outside the keys): (m, K)."""
    times = track.times
    t = np.clip(t, times[0], times[-1])
    k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, max(len(times) - 2, 0))
    if track.interpolation == "STEP" or len(times) == 1:
        at = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        values = track.values[:, 1] if track.interpolation == "CUBICSPLINE" else track.values
        return values[at]
    h = times[k + 1] - times[k]
    s = ((t - times[k]) / h)[:, None]
    if track.interpolation == "LINEAR":
        return (1 - s) * track.values[k] + s * track.values[k + 1]
    v = track.values  # (n, 3, K): in-tangent, value, out-tangent
    p0, m0, p1, m1 = v[k, 1], v[k, 2] * h[:, None], v[k + 1, 1], v[k + 1, 0] * h[:, None]
    return (
        (2 * s**3 - 3 * s**2 + 1) * p0
        + (s**3 - 2 * s**2 + s) * m0
        + (-2 * s**3 + 3 * s**2) * p1
        + (s**3 - s**2) * m1
    )


def _grid(*tracks: Track | None) -> np.ndarray:
    """Dense times over the tracks, with every key time and the instant before it (where
    a STEP track still holds its previous value)."""
    keys = np.concatenate([t.times for t in tracks if t is not None])
    dense = np.linspace(keys.min() - 0.1, keys.max() + 0.1, 4001)
    return np.unique(np.concatenate([dense, keys, np.nextafter(keys, -np.inf)]))


def _track(times, values, interpolation="LINEAR"):
    return Track("n", "weights", np.asarray(times, float), np.asarray(values, float), interpolation)


@st.composite
def weight_tracks(draw, width: int, interpolation: str):
    count = draw(st.integers(2, 9))
    steps = draw(st.lists(st.floats(0.01, 1.0), min_size=count - 1, max_size=count - 1))
    start = draw(st.floats(-1.0, 1.0))
    times = start + np.concatenate([[0.0], np.cumsum(steps)])
    values = np.array(
        draw(
            st.lists(
                st.lists(st.floats(-2.0, 2.0), min_size=width, max_size=width),
                min_size=count,
                max_size=count,
            )
        )
    )
    if interpolation == "CUBICSPLINE":
        tangents = np.array(
            draw(
                st.lists(
                    st.lists(st.floats(-3.0, 3.0), min_size=2 * width, max_size=2 * width),
                    min_size=count,
                    max_size=count,
                )
            )
        ).reshape(count, 2, width)
        values = np.stack([tangents[:, 0], values, tangents[:, 1]], axis=1)
    return _track(times, values, interpolation)


@settings(max_examples=60, deadline=None)
@given(
    data=st.data(),
    kinds=st.tuples(
        st.sampled_from(["LINEAR", "STEP", "CUBICSPLINE"]),
        st.sampled_from(["LINEAR", "STEP"]),
    ),
    gain=st.lists(st.floats(0.0, 5.0), min_size=3, max_size=3),
)
def test_weights_difference_peaks_at_the_piece_ends_it_returns(data, kinds, gain):
    """max_t Σ_k |Δw_k(t)| g_k over dense times is at most the largest value at the piece
    ends `weights_difference` returns (its proxy margin included), and at least what those ends
    give without the margin: the ends are exact values of the two curves."""
    source = data.draw(weight_tracks(3, kinds[0]))
    output = data.draw(weight_tracks(3, kinds[1]))
    g = np.asarray(gain)
    times, difference, margin = morphs.weights_difference(source, output, np.zeros(3), 1e-4)
    bound = float(((np.abs(difference) + margin) @ g).max())
    t = _grid(source, output)
    dense = float((np.abs(_dense(output, t) - _dense(source, t)) @ g).max())
    assert dense <= bound + 1e-9 * (1 + bound)
    if kinds[0] != "CUBICSPLINE":
        exact = np.abs(_dense(output, times) - _dense(source, times)) @ g
        assert exact.max() <= bound + 1e-12
        # The ends are values of the curves (left limits included): the dense times,
        # which hold every key and the instant before it, reach the bound.
        assert dense >= bound * (1 - 1e-9) - 1e-9


def test_weights_difference_against_the_default_weights():
    """A node whose output drops its weights track shows its default weights."""
    source = _track([0.0, 1.0], [[0.0, 0.2], [1.0, 0.2]])
    _, difference, margin = morphs.weights_difference(source, None, np.array([0.5, 0.2]), 1e-4)
    assert margin == 0.0 and np.abs(difference).max(axis=0) == pytest.approx([0.5, 0.0])


def _chain(scales: list[Track | None]) -> tuple[Skeleton, Clip]:
    joints = [
        Joint(f"j{i}", i - 1 if i else None, np.array([0.0, 1.0, 0.0]), scale=np.array(s))
        for i, s in enumerate([[1.0, 1.0, 1.0], [2.0, 1.0, 1.0], [1.0, 1.0, 1.0]])
    ]
    tracks = []
    for i, track in enumerate(scales):
        if track is not None:
            tracks.append(Track(f"j{i}", "scale", track.times, track.values, track.interpolation))
    return Skeleton(joints), Clip("c", tracks)


def test_world_scale_bound_holds_between_keys_of_linear_and_cubic_scales():
    """‖A_j(t)‖ (sampled densely, as forward kinematics poses the chain) never exceeds the
    bound, with a cubic scale that overshoots its keys between them."""
    rng = np.random.default_rng(3)
    linear = _track([0.0, 0.5, 1.0], [[1.0, 1.5, 1.0], [0.5, 2.5, 1.0], [1.0, 1.0, 3.0]])
    values = np.stack(
        [rng.normal(0, 4, (3, 3)), np.abs(rng.normal(1, 0.3, (3, 3))), rng.normal(0, 4, (3, 3))],
        axis=1,
    )
    cubic = _track([0.0, 0.4, 1.0], values, "CUBICSPLINE")
    skeleton, clip = _chain([linear, None, cubic])
    bound = morphs.world_scale_bound(skeleton, clip)
    t = np.linspace(-0.1, 1.1, 2001)
    pose = kinematics.world_transforms(skeleton, clip, t)
    norms = np.linalg.norm(pose.world_matrix, ord=2, axis=(2, 3)).max(axis=1)
    assert np.all(norms <= bound * (1 + 1e-12))
    # The cubic goes beyond its keys between them (a bound from the keys alone would not
    # hold), and the bound holds it; the linear part's bound is its largest key component.
    overshoot = float(np.abs(_dense(cubic, t)).max())
    assert overshoot > np.abs(values[:, 1]).max()
    assert bound[2] >= overshoot * bound[1]
    assert bound[0] == pytest.approx(3.0) and bound[1] == pytest.approx(6.0)


def _rigid_cube(
    tmp_path: Path, weights: np.ndarray, scale: float
) -> tuple[Skeleton, posed.Bodies, Clip]:
    """A one-node model: a mesh of 8 vertices with two morph targets, the node scaled."""
    verts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    deltas = np.stack([0.3 * verts, np.tile([0.0, 0.0, 0.7], (8, 1))])
    skeleton = Skeleton([Joint("cube", None, np.zeros(3), scale=np.full(3, scale), node=0)])
    morph = morphs.MorphTargets(0, deltas, np.zeros(2))
    (gain,) = morphs.gains_of(1, {0: (verts, morph)}, [])
    radius = np.linalg.norm(verts, axis=1)  # as the mesh stores them: weights at zero
    bodies = posed.Bodies(radius, ["mesh"], {0: verts}, [], 4.0, 0.0, {0: morph}, [gain])
    times = np.linspace(0.0, 2.0, weights.shape[0])
    clip = Clip("c", [Track("cube", "weights", times, weights, "LINEAR", 0)])
    return skeleton, bodies, clip


@pytest.mark.parametrize("scale", [1.0, 3.0])
@pytest.mark.parametrize("by_vertex", [True, False])
def test_certificate_adds_the_weights_share_and_it_bounds_the_vertices(
    tmp_path, monkeypatch, scale, by_vertex
):
    """The certified bound of a weights-only change is at least every vertex's dense
    displacement (measured here by hand: node scale times Σ_k Δw_k δ_k): evaluated vertex
    by vertex it is that displacement (up to the relative margin); per target (where that
    would take too long) within a factor of the targets' count of it."""
    if not by_vertex:
        monkeypatch.setattr(morphs, "VERTEX_WORK", 0)
    rng = np.random.default_rng(11)
    weights = np.clip(np.cumsum(rng.normal(0, 0.2, (9, 2)), axis=0), -1.5, 1.5)
    skeleton, bodies, source = _rigid_cube(tmp_path, weights, scale)
    changed = weights + rng.normal(0, 0.01, weights.shape)
    output = Clip("c", [source.tracks[0].with_keys(source.tracks[0].times, changed)])
    cert = posed.certify(
        skeleton, source, output, bodies.radius, target=1.0, morph=bodies.morph_gains
    )
    t = _grid(source.tracks[0])
    (morph,) = bodies.rigid_morph.values()
    dw = _dense(output.tracks[0], t) - _dense(source.tracks[0], t)
    moved = scale * np.linalg.norm(np.einsum("mk,kni->mni", dw, morph.deltas), axis=2).max()
    assert moved <= cert.bound
    assert cert.bound <= (moved * (1 + 1e-5) if by_vertex else 2.0 * moved * 1.01)
    # posed.measure sees the same vertices at the certificate's peak times.
    measured = posed.measure(skeleton, bodies, source, output, cert.peaks)[0]
    assert measured <= moved * (1 + 1e-12)
    assert measured >= 0.9 * moved


def test_the_weights_an_animation_plays_widen_the_bodies_the_rotations_act_on():
    """A rotation error acts on morphed points: the certificate widens the body by what
    the source's weights reach (up to 1.5 here: Σ_k 1.5 |δ_kv| at the farthest vertex),
    so the bound holds the morphed points; weights that stay at zero widen nothing."""
    weights = np.array([[0.0, 0.0], [1.5, 1.5], [0.0, 1.5]])
    skeleton, bodies, clip = _rigid_cube(Path("."), weights, 1.0)
    (morph,) = bodies.rigid_morph.values()
    reach = morphs.morph_reach(bodies.morph_gains, clip, skeleton)
    assert reach[0] == pytest.approx(1.5 * (0.3 * math.sqrt(3)) + 1.5 * 0.7)
    still = Clip("c", [clip.tracks[0].with_keys(clip.tracks[0].times, np.zeros((3, 2)))])
    assert morphs.morph_reach(bodies.morph_gains, still, skeleton)[0] == 0.0
    turn = Track(
        "cube", "rotation", np.array([0.0, 2.0]), np.array([[0, 0, 0, 1.0]] * 2), "LINEAR", 0
    )
    tilted = turn.with_keys(turn.times, np.array([[0, 0, math.sin(0.005), math.cos(0.005)]] * 2))
    source = Clip("c", [clip.tracks[0], turn])
    output = Clip("c", [clip.tracks[0], tilted])
    cert = posed.certify(
        skeleton, source, output, bodies.radius, target=1.0, morph=bodies.morph_gains
    )
    t = np.linspace(0.0, 2.0, 2001)
    points = morph.positions(bodies.rigid[0], _dense(clip.tracks[0], t))  # (m, n, 3)
    far = float(np.linalg.norm(points, axis=2).max())
    assert far > bodies.radius[0]  # the stored vertices' radius alone would not hold them
    assert cert.bound >= 2 * math.sin(0.005) * far
    # Without the weights moving, the same rotation error is certified on the stored
    # vertices alone.
    plain = posed.certify(
        skeleton,
        Clip("c", [still.tracks[0], turn]),
        Clip("c", [still.tracks[0], tilted]),
        bodies.radius,
        target=1.0,
        morph=bodies.morph_gains,
    )
    assert plain.bound <= 2 * math.sin(0.005) * bodies.radius[0] * (1 + 1e-5)


def test_reader_keeps_the_morph_targets_and_default_weights():
    model = compare.read_model(str(MORPH_CUBE))
    (gain,) = model.bodies.morph_gains
    (morph,) = model.bodies.rigid_morph.values()
    doc = json.loads(MORPH_CUBE.read_text())
    assert morph.deltas.shape == (len(doc["meshes"][0]["primitives"][0]["targets"]), 24, 3)
    assert morph.default.tolist() == [float(w) for w in doc["meshes"][0].get("weights", [0, 0])]
    assert gain.gain.shape == (1, 2) and np.all(gain.gain > 0)


def test_a_weights_only_file_gets_a_bound_and_stays_within_it(tmp_path):
    """AnimatedMorphCube animates nothing but weights: the certified bound is what they
    move (not zero), and `validate --reference` accepts the output at the same distance
    and refuses a looser one."""
    out = tmp_path / "out.glb"
    result = run(
        "resample",
        MORPH_CUBE,
        "-o",
        out,
        "--distance-tolerance",
        "0.01%",
        "--report",
        tmp_path / "r.json",
    )
    assert result.exit_code == 0, result.output
    (row,) = json.loads((tmp_path / "r.json").read_text())["distance"]
    assert 0 < row["measured"] <= row["bound"] <= row["tolerance"]
    assert (
        run("validate", out, "--reference", MORPH_CUBE, "--distance-tolerance", "0.01%").exit_code
        == 0
    )
    loose = tmp_path / "loose.glb"
    assert run("resample", MORPH_CUBE, "-o", loose, "--weights-tolerance", "0.05").exit_code == 0
    refused = run("validate", loose, "--reference", MORPH_CUBE, "--distance-tolerance", "0.01%")
    assert refused.exit_code != 0 and "DISTANCE_EXCEEDED" in refused.output


def test_a_given_weights_tolerance_holds_with_a_distance(tmp_path):
    model = distance_fixtures.skinned_morph_model(tmp_path / "m.glb")
    report = tmp_path / "r.json"
    args = ["--distance-tolerance", "0.5%", "--weights-tolerance", "0.001", "--report", report]
    assert run("resample", model, "-o", tmp_path / "o.glb", *args).exit_code == 0
    (weights,) = [c for c in json.loads(report.read_text())["channels"] if c["path"] == "weights"]
    assert weights["max_error"] <= 0.001


def test_the_plotted_bound_holds_the_morphed_vertices(tmp_path):
    """`compare.displacement_curve` (what `plot --compare --displacement` draws): its bound
    per time includes the weights' share, so it stays above the morphed vertices' measured
    displacement at every sample, where the skeleton alone hardly moves them."""
    model = distance_fixtures.skinned_morph_model(tmp_path / "m.glb")
    out = tmp_path / "o.glb"
    assert run("resample", model, "-o", out, "--distance-tolerance", "0.5%").exit_code == 0
    source, output = compare.read_model(str(model)), compare.read_model(str(out))
    times = np.linspace(0.0, 2.2, 500)
    measured, bound = compare.displacement_curve(
        source.skeleton, source.bodies, source.clips[0], output.clips[0], times
    )
    assert measured.max() > 0.3 * 0.005 * source.bodies.size
    assert np.all(bound >= measured * (1 - 1e-9))
    assert np.all(bound <= 0.005 * source.bodies.size * (1 + 1e-9))


def test_targets_on_different_vertices_do_not_add_up(monkeypatch):
    """Without the vertex-by-vertex evaluation (a face with many blend shapes), vertices
    grouped by their main target keep two targets that move different vertices (the eyes,
    the mouth) from adding up: the bound is the larger of the two, not their sum."""
    monkeypatch.setattr(morphs, "VERTEX_WORK", 0)
    verts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    deltas = np.zeros((2, 8, 3))
    deltas[0, :4] = [0.5, 0.0, 0.0]  # the first target moves the first four vertices
    deltas[1, 4:] = [0.0, 0.4, 0.0]  # the second the other four
    skeleton = Skeleton([Joint("m", None, np.zeros(3), node=0)])
    morph = morphs.MorphTargets(0, deltas, np.zeros(2))
    (gain,) = morphs.gains_of(1, {0: (verts, morph)}, [])
    radius = np.linalg.norm(verts, axis=1) + np.linalg.norm(deltas, axis=2).sum(axis=0)
    bodies = posed.Bodies(radius, ["mesh"], {0: verts}, [], 4.0, 0.0, {0: morph}, [gain])
    times = np.array([0.0, 1.0])
    source = Clip(
        "c", [Track("m", "weights", times, np.array([[0.0, 0.0], [1.0, 1.0]]), "LINEAR", 0)]
    )
    output = Clip("c", [source.tracks[0].with_keys(times, np.array([[0.1, 0.1], [1.0, 1.0]]))])
    cert = posed.certify(skeleton, source, output, bodies.radius, target=1.0, morph=[gain])
    exact = max(0.1 * 0.5, 0.1 * 0.4)
    assert exact <= cert.bound <= exact * (1 + 1e-5)  # the sum would be 0.09


@pytest.mark.gltf_invalid_ok  # (the input is broken on purpose)
def test_a_morph_target_of_the_wrong_shape_is_a_one_line_error(tmp_path):
    """A POSITION target that is not one VEC3 per vertex: exit code 1, the file and the
    target's JSON pointer named, nothing written."""
    import shutil

    folder = tmp_path / "cube"
    shutil.copytree(MORPH_CUBE.parent, folder)
    path = folder / MORPH_CUBE.name
    doc = json.loads(path.read_text())
    prim = doc["meshes"][0]["primitives"][0]
    prim["targets"][1]["POSITION"] = prim["attributes"]["TANGENT"]  # VEC4
    path.write_text(json.dumps(doc))
    out = tmp_path / "out.glb"
    result = run("resample", path, "-o", out, "--distance-tolerance", "0.1%")
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [
        f"Error: {path}: /meshes/0/primitives/0/targets/1/POSITION: expected 24 VEC3 "
        "displacements (one per vertex)"
    ]
    assert not out.exists()
