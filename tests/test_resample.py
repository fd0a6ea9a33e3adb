"""Resampling: the certified bound holds at every instant, squad is C1, STEP stays exact.

The reference evaluation in these tests is independent of quatanim's kernels: scipy's
Slerp on the keys (glTF LINEAR = shortest-arc slerp per segment), on a dense grid that
includes every source and output key time and 40 points between consecutive ones.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import event, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quatanim import interp, quat
from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips
from quatanim.model import Clip, Track
from quatanim.resample import ResampleOptions, SourceCurveError, resample_track, uniform_times

from .conftest import ASSETS


def scipy_player(times: np.ndarray, quats: np.ndarray, t: np.ndarray) -> Rotation:
    """glTF LINEAR playback with scipy: shortest-arc slerp per segment, clamped."""
    if len(times) == 1:
        return Rotation.from_quat(np.repeat(quats[:1], len(t), axis=0))
    return Slerp(times, Rotation.from_quat(quats))(np.clip(t, times[0], times[-1]))


def dense_grid(*time_arrays: np.ndarray, per: int = 40) -> np.ndarray:
    keys = np.unique(np.concatenate(time_arrays))
    u = np.linspace(0, 1, per + 2)[1:-1]
    inner = (keys[:-1, None] + np.diff(keys)[:, None] * u).reshape(-1)
    return np.unique(np.concatenate([keys, inner]))


def measured_error_deg(src: Track, out: Track) -> float:
    t = dense_grid(src.times, out.times)
    a = scipy_player(src.times, src.values, t)
    b = scipy_player(out.times, out.values, t)
    return float(np.degrees((a.inv() * b).magnitude().max()))


def nlerp_player(times: np.ndarray, quats: np.ndarray, t: np.ndarray) -> np.ndarray:
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    u = np.clip((t - times[i]) / (times[i + 1] - times[i]), 0, 1)[:, None]
    a, b = quats[i], quats[i + 1]
    b = np.where(np.sum(a * b, axis=1, keepdims=True) < 0, -b, b)
    q = (1 - u) * a + u * b
    return q / np.linalg.norm(q, axis=1, keepdims=True)


@st.composite
def rotation_tracks(draw):
    """Random keys: uneven spacing, big and tiny steps, near-180° steps, q/-q flips."""
    n = draw(st.integers(2, 40))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    gaps = rng.choice([0.001, 0.01, 0.04, 0.2, 0.7], size=n - 1) * rng.uniform(0.5, 1.5, n - 1)
    times = np.concatenate([[0.0], np.cumsum(gaps)]).astype(np.float32).astype(np.float64)
    times = np.unique(times)
    n = len(times)
    style = draw(st.sampled_from(["walk", "random", "near180", "smooth"]))
    if style == "random":
        q = rng.normal(size=(n, 4))
    else:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        if style == "near180":
            steps = rng.choice([179.0, 179.9, 90.0, 5.0], size=n) * rng.choice([-1, 1], size=n)
        elif style == "smooth":
            steps = np.full(n, rng.uniform(0.5, 20.0))
        else:
            steps = rng.normal(0, 25, size=n)
        angles = np.radians(np.cumsum(steps))
        wobble = rng.normal(0, 0.2, size=(n, 3))
        rv = axis * angles[:, None] + wobble
        q = Rotation.from_rotvec(rv).as_quat()
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    flips = rng.random(n) < 0.3
    q[flips] *= -1
    return Track("node", "rotation", times, q.astype(np.float32).astype(np.float64))


@settings(max_examples=60, deadline=None)
@given(rotation_tracks(), st.sampled_from([0.01, 0.05, 0.1, 0.5, 2.0]), st.booleans())
def test_certified_bound_holds_at_every_instant(track, tolerance, optimal):
    out, report = resample_track(
        track, ResampleOptions(tolerance_deg=tolerance, optimal=optimal), "a"
    )
    measured = measured_error_deg(track, out)
    assert report.max_error <= tolerance + 1e-9
    # The dense independent measurement never exceeds the certificate (float32 slack).
    assert measured <= report.max_error + 2e-4, (measured, report.max_error)
    assert out.times[0] == np.float32(track.times[0])
    assert out.times[-1] == np.float32(track.times[-1])
    assert np.all(np.diff(out.times.astype(np.float32)) > 0)
    assert np.all(out.times == out.times.astype(np.float32))
    steps = np.degrees(quat.angle_between(out.values[1:], out.values[:-1]))
    assert np.all(steps < 180.0)
    assert np.all(_stored_dots(out) >= 1.5e-4)  # no player can take the other arc


def test_optimal_never_keeps_more_keys_and_stays_certified():
    clip = read_clips(load_gltf(ASSETS / "CesiumMan" / "CesiumMan.glb"))[0]
    tracks = [t for t in clip.tracks if t.path == "rotation"]
    plain = [resample_track(t, ResampleOptions(), "a")[0].key_count for t in tracks]
    searched = [resample_track(t, ResampleOptions(optimal=True), "a") for t in tracks]
    counts = [out.key_count for out, _ in searched]
    assert all(c <= p for c, p in zip(counts, plain, strict=True))
    assert sum(counts) < 0.98 * sum(plain)  # it pays on a real asset (584 -> 563 measured)
    for track, (out, report) in zip(tracks, searched, strict=True):
        assert measured_error_deg(track, out) <= report.max_error + 2e-4 <= 0.1 + 2e-4


@settings(max_examples=30, deadline=None)
@given(rotation_tracks(), st.sampled_from([0.05, 0.2, 1.0]))
def test_nlerp_player_certificate(track, tolerance):
    out, report = resample_track(
        track, ResampleOptions(tolerance_deg=tolerance, player="nlerp"), "a"
    )
    t = dense_grid(track.times, out.times)
    ref = scipy_player(track.times, track.values, t)
    played = (
        Rotation.from_quat(nlerp_player(out.times, out.values, t))
        if len(out.times) > 1
        else scipy_player(out.times, out.values, t)
    )
    measured = float(np.degrees((ref.inv() * played).magnitude().max()))
    assert measured <= report.max_error + 2e-4 and report.max_error <= tolerance + 1e-9


def test_nlerp_player_caps_steps_slerp_player_does_not():
    """A constant-speed 170° turn: one slerp segment is exact, but nlerp players need short
    steps, which --player nlerp gives them."""
    times = np.linspace(0, 1, 11)
    q = Rotation.from_rotvec(np.outer(np.radians(np.linspace(0, 170, 11)), [0, 0, 1])).as_quat()
    track = Track("n", "rotation", times, q)
    slerp_out, _ = resample_track(track, ResampleOptions(tolerance_deg=0.1), "a")
    assert slerp_out.key_count == 2
    nlerp_out, report = resample_track(
        track, ResampleOptions(tolerance_deg=0.1, player="nlerp"), "a"
    )
    t = dense_grid(nlerp_out.times)
    played = Rotation.from_quat(nlerp_player(nlerp_out.times, nlerp_out.values, t))
    ref = scipy_player(times, q, t)
    assert np.degrees((ref.inv() * played).magnitude().max()) <= report.max_error + 2e-4
    assert report.max_error <= 0.1 and nlerp_out.key_count > 2


def _player_error_deg(times, q, out) -> float:
    t = dense_grid(times, out.times)
    ref = interp.sample_track(times, q, "LINEAR", t, path="rotation")
    got = interp.sample_track(out.times, out.values, "LINEAR", t, path="rotation")
    return float(np.degrees(quat.angle_between(ref, got)).max())


def _stored_dots(out) -> np.ndarray:
    v = out.values.astype(np.float32)
    return np.sum(v[1:] * v[:-1], axis=1)


def test_180_degree_steps_are_pulled_back_not_kept():
    """AnimatedCube's trap: keys 180° apart (as exported). With 0.1° to spare, each end key
    is pulled back 0.02° along the motion: as few keys as the source, every step below 180°
    by a margin float32 cannot erase, turning the way a glTF player turns the source."""
    times = np.array([0.0, 1.0, 2.0])
    q = np.array([[0, 0, 0, 1.0], [0, 1, 0, -4.37e-8], [0, 0, 0, -1.0]])
    out, report = resample_track(Track("n", "rotation", times, q), ResampleOptions(), "a")
    steps = np.degrees(quat.angle_between(out.values[1:], out.values[:-1]))
    assert out.key_count == 3
    assert steps.min() > 179.9 and steps.max() <= 179.98
    assert _stored_dots(out).min() >= 1.5e-4  # ~700x float32 rounding of a dot product
    measured = _player_error_deg(times, q, out)
    assert 0.01 < measured <= report.max_error + 2e-4 and report.max_error <= 0.1


def test_exact_180_degree_step_turns_the_stored_way():
    """BoxAnimated's trap: a dot of exactly 0 (the two arcs tie). The source is what the
    glTF formula gives for the keys as stored (at t = 0.5: 90° about +y); the output must
    turn the same way, whether pulled back (2 keys) or split (tolerance too small)."""
    times = np.array([0.0, 1.0])
    q = np.array([[0, 0, 0, 1.0], [0, 1, 0, 0.0]])
    halfway = Rotation.from_rotvec([0, math.pi / 2, 0])
    for tolerance, keys in ((0.1, 2), (0.01, 3)):
        out, report = resample_track(
            Track("n", "rotation", times, q), ResampleOptions(tolerance_deg=tolerance), "a"
        )
        assert out.key_count == keys, tolerance
        assert _stored_dots(out).min() >= 1.5e-4
        mid = scipy_player(out.times, out.values, np.array([0.5]))  # unambiguous steps
        miss = (halfway.inv() * mid).magnitude()[0]
        assert math.degrees(miss) <= tolerance
        assert _player_error_deg(times, q, out) <= report.max_error + 2e-4 <= tolerance + 2e-4


def test_fps_grid_gets_a_midpoint_in_a_180_degree_step():
    times = np.array([0.0, 1.0])
    q = np.array([[0, 0, 0, 1.0], [0, 1, 0, 0.0]])
    out, report = resample_track(Track("n", "rotation", times, q), ResampleOptions(fps=1), "a")
    np.testing.assert_array_equal(out.times, [0.0, 0.5, 1.0])
    assert _stored_dots(out).min() > 0.7
    assert _player_error_deg(times, q, out) <= report.max_error + 2e-4 <= 1e-3


def test_max_step_option_splits_long_steps():
    times = np.array([0.0, 1.0])
    q = Rotation.from_rotvec([[0, 0, 0], [0, 0, math.radians(170)]]).as_quat()
    out, _ = resample_track(
        Track("n", "rotation", times, q), ResampleOptions(max_step_deg=60.0), "a"
    )
    steps = np.degrees(quat.angle_between(out.values[1:], out.values[:-1]))
    assert out.key_count == 4 and steps.max() <= 60.0
    assert _player_error_deg(times, q, out) <= 0.1


def test_constant_track_collapses_to_one_key():
    q = np.tile(Rotation.from_euler("xyz", [10, 20, 30], degrees=True).as_quat(), (50, 1))
    q[::2] *= -1  # sign flips do not make it move
    track = Track("n", "rotation", np.linspace(0, 2, 50), q)
    out, report = resample_track(track, ResampleOptions(), "a")
    assert out.key_count == 1 and report.collapsed
    assert report.sign_flips_fixed == 25


def test_uniform_fps_grid_keeps_both_ends():
    times = uniform_times(0.1, 1.0, 30.0)
    assert times[0] == np.float32(0.1) and times[-1] == np.float32(1.0)
    assert np.allclose(np.diff(times)[:-1], 1 / 30, atol=1e-6)
    assert np.diff(times)[-1] <= 1 / 30 + 1e-6


def test_fps_resample_reports_a_true_bound():
    rng = np.random.default_rng(3)
    times = np.sort(rng.uniform(0, 2, 15))
    q = Rotation.from_rotvec(rng.normal(0, 0.8, (15, 3))).as_quat()
    track = Track("n", "rotation", times, q)
    out, report = resample_track(track, ResampleOptions(fps=24), "a")
    measured = measured_error_deg(track, out)
    assert measured <= report.max_error + 2e-4
    assert measured >= 0.5 * report.max_error  # and the bound is not wildly loose


# -- squad ----------------------------------------------------------------------------------
def squad_track(n=7, seed=5, uneven=True):
    rng = np.random.default_rng(seed)
    gaps = rng.uniform(0.2, 1.5, n - 1) if uneven else np.full(n - 1, 0.5)
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.6, (n, 3)), axis=0)).as_quat()
    return Track("n", "rotation", times, q)


def angular_velocity(sample, t: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """World angular velocity by central differences of the sampled curve."""
    a, b = Rotation.from_quat(sample(t - h)), Rotation.from_quat(sample(t + h))
    return (b * a.inv()).as_rotvec() / (2 * h)


def test_squad_resample_passes_through_keys_and_is_c1():
    track = squad_track()
    out, report = resample_track(track, ResampleOptions(method="squad", tolerance_deg=0.01), "a")
    # The output follows the squad curve within the tolerance, at the keys too.
    t = dense_grid(track.times, out.times)
    ref = Rotation.from_quat(interp.sample_squad(track.times, track.values, t))
    got = scipy_player(out.times, out.values, t)
    assert np.degrees((ref.inv() * got).magnitude().max()) <= 0.01 + 2e-4
    keys = scipy_player(out.times, out.values, track.times)
    assert np.degrees((Rotation.from_quat(track.values).inv() * keys).magnitude().max()) <= 0.011
    # C1: angular velocity continuous across the source keys for squad, not for slerp.
    inner = track.times[1:-1]

    def squad_sample(x):
        return interp.sample_squad(track.times, track.values, x)

    def slerp_sample(x):
        return interp.sample_linear_quat(track.times, track.values, x)

    eps = 1e-3
    jump_squad = np.linalg.norm(
        angular_velocity(squad_sample, inner + eps) - angular_velocity(squad_sample, inner - eps),
        axis=1,
    )
    jump_slerp = np.linalg.norm(
        angular_velocity(slerp_sample, inner + eps) - angular_velocity(slerp_sample, inner - eps),
        axis=1,
    )
    assert jump_squad.max() < 0.05
    assert jump_slerp.min() > 10 * jump_squad.max()


def test_squad_on_two_keys_is_slerp():
    times = np.array([0.0, 1.0])
    q = Rotation.from_euler("z", [[0], [100]], degrees=True).as_quat()
    t = np.linspace(0, 1, 33)
    got = Rotation.from_quat(interp.sample_squad(times, q, t))
    ref = Slerp(times, Rotation.from_quat(q))(t)
    assert np.degrees((got.inv() * ref).magnitude().max()) < 1e-9


# -- vectors, STEP, CUBICSPLINE -------------------------------------------------------------
def test_translation_error_is_exact_and_bounded():
    rng = np.random.default_rng(11)
    times = np.cumsum(rng.uniform(0.01, 0.1, 80))
    values = np.cumsum(rng.normal(0, 0.01, (80, 3)), axis=0)
    track = Track("n", "translation", times, values)
    out, report = resample_track(track, ResampleOptions(translation_tolerance=1e-3), "a")
    t = dense_grid(times, out.times)
    ref = interp.sample_linear(times, values, t)
    got = interp.sample_linear(out.times, out.values, t)
    measured = np.linalg.norm(ref - got, axis=1).max()
    assert measured <= report.max_error + 1e-7 <= 1e-3 + 1e-7
    assert out.key_count < track.key_count


def test_step_tracks_stay_step_and_exact():
    times = np.arange(8) * 0.25
    values = np.array(
        [[1, 1, 1], [1, 1, 1], [2, 2, 2], [2, 2, 2], [2, 2, 2], [3, 3, 3], [3, 3, 3], [3, 3, 3]],
        dtype=float,
    )
    track = Track("n", "scale", times, values, "STEP")
    out, report = resample_track(track, ResampleOptions(fps=60), "a")
    assert out.interpolation == "STEP" and report.max_error == 0
    t = np.linspace(-1, 3, 401)
    assert np.array_equal(
        interp.sample_step(times, values, t), interp.sample_step(out.times, out.values, t)
    )
    assert out.key_count == 4  # 0, 0.5, 1.25 (changes) and the last key


def test_cubicspline_source_is_followed_or_kept():
    doc = load_gltf(ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf")
    clip = next(c for c in read_clips(doc) if c.name == "CubicSpline Rotation")
    track = clip.tracks[0]
    # Within 0.05° LINEAR keys would outweigh the 5 cubic keys: the channel is kept exactly.
    kept, report = resample_track(track, ResampleOptions(tolerance_deg=0.05), clip.name)
    assert kept is track and report.interpolation_out == "CUBICSPLINE"
    # A uniform grid converts it; the output follows the normalized Hermite within the bound.
    out, report = resample_track(track, ResampleOptions(fps=60), clip.name)
    t = dense_grid(track.times, out.times, per=50)
    ref = interp.sample_track(track.times, track.values, "CUBICSPLINE", t, path="rotation")
    got = scipy_player(out.times, out.values, t).as_quat()
    measured = np.degrees(quat.angle_between(ref, got)).max()
    assert out.interpolation == "LINEAR" and report.bound == "proxy"
    assert measured <= report.max_error + 2e-4


# -- the command on real assets -------------------------------------------------------------
def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, id=n.split("/")[0], marks=pytest.mark.gltf_baseline(ASSETS / n))
        for n in [
            "Fox/Fox.glb",
            "CesiumMan/CesiumMan.glb",
            "AnimatedCube/AnimatedCube.gltf",
            "BoxAnimated/BoxAnimated.glb",
            "InterpolationTest/InterpolationTest.noimage.gltf",
            "MorphStressTest/glTF/MorphStressTest.gltf",
        ]
    ],
)
def test_resample_command_on_assets(tmp_path: Path, name: str):
    src = ASSETS / name
    out = tmp_path / "out.glb"
    report_path = tmp_path / "report.json"
    result = run("resample", src, "-o", out, "--tolerance", "0.1", "--report", report_path)
    assert result.exit_code == 0, result.output
    assert f"{src} -> {out}, {report_path}: keys " in result.output
    report = json.loads(report_path.read_text())
    a, b = read_clips(load_gltf(src)), read_clips(load_gltf(out))
    rows = iter(report["channels"])
    for ca, cb in zip(a, b, strict=True):
        for ta, tb in zip(ca.tracks, cb.tracks, strict=True):
            row = next(rows)
            assert (row["target"], row["path"]) == (ta.target, ta.path)
            assert row["keys_before"] == ta.key_count and row["keys_after"] == tb.key_count
            t = dense_grid(ta.times, tb.times)
            va = interp.sample_track(ta.times, ta.values, ta.interpolation, t, path=ta.path)
            vb = interp.sample_track(tb.times, tb.values, tb.interpolation, t, path=tb.path)
            if ta.path == "rotation":
                err = np.degrees(quat.angle_between(va, vb)).max()
                assert err <= 0.1 + 2e-4, (ca.name, ta.target)
            elif ta.path == "translation":
                err = np.linalg.norm(va - vb, axis=1).max()
                assert err <= 1e-4 + 1e-6
            if ta.interpolation == "STEP":
                assert tb.interpolation == "STEP"
                assert np.array_equal(va, vb)


@pytest.mark.gltf_baseline(ASSETS / "CesiumMan" / "CesiumMan.glb")
def test_resample_is_byte_identical_on_rerun(tmp_path: Path):
    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    a, b = tmp_path / "a.glb", tmp_path / "b.glb"
    assert run("resample", src, "-o", a).exit_code == 0
    assert run("resample", src, "-o", b, "--jobs", "2").exit_code == 0
    assert a.read_bytes() == b.read_bytes()


def test_resample_csv_with_squad(tmp_path: Path):
    csv = tmp_path / "keys.csv"
    csv.write_text(
        "time,qx,qy,qz,qw\n0,0,0,0,1\n0.5,0,0.7071068,0,0.7071068\n1.5,0.5,0.5,0.5,0.5\n2,0,0,0,1\n"
    )
    out = tmp_path / "out.glb"
    result = run("resample", csv, "-o", out, "--method", "squad", "--tolerance", "0.05")
    assert result.exit_code == 0, result.output
    (clip,) = read_clips(load_gltf(out))
    track = clip.tracks[0]
    assert track.key_count > 4
    keys = np.array(
        [[0, 0, 0, 1], [0, 0.7071068, 0, 0.7071068], [0.5, 0.5, 0.5, 0.5], [0, 0, 0, 1]]
    )
    at_keys = interp.sample_track(
        track.times, track.values, "LINEAR", np.array([0, 0.5, 1.5, 2]), path="rotation"
    )
    assert np.degrees(quat.angle_between(at_keys, keys)).max() <= 0.05 + 2e-4


def test_max_keys_budget(tmp_path: Path):
    src = ASSETS / "Fox" / "Fox.glb"
    out = tmp_path / "out.glb"
    rep = tmp_path / "r.json"
    assert run("resample", src, "-o", out, "--max-keys", "6", "--report", rep).exit_code == 0
    rows = json.loads(rep.read_text())["channels"]
    assert all(r["keys_after"] <= 6 for r in rows)
    assert max(r["max_error"] for r in rows if r["path"] == "rotation") > 0.1


def test_usage_errors(tmp_path: Path):
    src = ASSETS / "Fox" / "Fox.glb"
    result = run("resample", src, "-o", tmp_path / "x.glb", "--tolerance", "0.1", "--fps", "30")
    assert result.exit_code == 2
    assert "--tolerance and --fps are exclusive" in result.output
    result = run("resample", src, "-o", tmp_path / "x.glb", "--optimal", "--fps", "30")
    assert result.exit_code == 2
    assert "Error: --optimal places adaptive keys: it does not combine with --fps" in (
        result.output
    )
    assert not (tmp_path / "x.glb").exists()


@pytest.mark.parametrize(
    "given",
    [
        ["--optimal"],
        ["--max-step", "90"],
        ["--player", "nlerp"],
        ["--method", "squad"],
        ["--player", "blender", "--blender-fps", "30"],
    ],
)
def test_retime_refuses_resample_options_without_a_resample(tmp_path: Path, given):
    """A plain retime keeps every key: an option about placing keys would change nothing,
    so it is a usage error naming it (they were silently ignored)."""
    out = tmp_path / "x.glb"
    result = run("retime", ASSETS / "Fox" / "Fox.glb", "-o", out, "--speed", "2", *given)
    assert result.exit_code == 2
    assert (
        f"Error: {given[0]} applies when keys are placed: give --tolerance, --fps, "
        "--max-keys or --distance-tolerance (a resample)" in result.output
    )
    assert not out.exists()


def test_retime_value_tolerances_without_a_resample_need_compress(tmp_path: Path):
    src, out, rep = ASSETS / "Fox" / "Fox.glb", tmp_path / "x.glb", tmp_path / "r.json"
    plain = run("retime", src, "-o", out, "--speed", "2", "--translation-tolerance", "0.5")
    assert plain.exit_code == 2 and "apply when keys are placed" in plain.output
    assert not out.exists()
    stored = ["retime", src, "-o", out, "--speed", "2", "--compress", "meshopt", "--report", rep]
    loose = run(*stored, "--translation-tolerance", "0.5")
    assert loose.exit_code == 0, loose.output
    loose_bytes = out.stat().st_size
    rows = json.loads(rep.read_text())["channels"]
    moved = [r for r in rows if r["path"] == "translation"]
    assert moved and all(r["max_error"] <= 0.5 for r in moved)
    assert max(r["max_error"] for r in moved) > 1e-4  # the default would keep it below
    assert run(*stored).exit_code == 0
    assert out.stat().st_size > loose_bytes


@pytest.mark.gltf_baseline(ASSETS / "CesiumMan" / "CesiumMan.glb")
def test_optimal_with_max_keys_and_in_the_report(tmp_path: Path):
    src = ASSETS / "CesiumMan" / "CesiumMan.glb"
    rep = tmp_path / "r.json"
    args = ("resample", src, "-o", tmp_path / "o.glb", "--max-keys", "12", "--report", rep)
    assert run(*args, "--optimal").exit_code == 0
    report = json.loads(rep.read_text())
    assert report["options"]["optimal"] is True
    assert all(r["keys_after"] <= 12 for r in report["channels"])


# -- retime ---------------------------------------------------------------------------------
def test_retime_speed_and_trim(tmp_path: Path):
    src = ASSETS / "Fox" / "Fox.glb"
    out = tmp_path / "fast.glb"
    assert run("retime", src, "-o", out, "--speed", "2").exit_code == 0
    a, b = read_clips(load_gltf(src)), read_clips(load_gltf(out))
    for ca, cb in zip(a, b, strict=True):
        for ta, tb in zip(ca.tracks, cb.tracks, strict=True):
            assert np.allclose(tb.times, ta.times / 2, atol=1e-6)
    trimmed = tmp_path / "trim.glb"
    assert run("retime", src, "-o", trimmed, "--start", "0.5", "--end", "1.5").exit_code == 0
    survey_a, survey_b = a[0], read_clips(load_gltf(trimmed))[0]
    for ta, tb in zip(survey_a.tracks, survey_b.tracks, strict=True):
        assert tb.times[0] == 0 and tb.times[-1] == pytest.approx(1.0)
        t = np.linspace(0.5, 1.5, 101)
        va = interp.sample_track(ta.times, ta.values, ta.interpolation, t, path=ta.path)
        vb = interp.sample_track(tb.times, tb.values, tb.interpolation, t - 0.5, path=tb.path)
        if ta.path == "rotation":
            assert np.degrees(quat.angle_between(va, vb)).max() < 1e-3
        else:
            assert np.abs(va - vb).max() < 1e-5


def _played_cubic_rotation(times: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The spec's CUBICSPLINE rotation written out: Hermite of (in, value, out) keys (n, 3,
    4), tangents per second, then normalized."""
    return _played_cubic_held(times, values, t, rotation=True)


@pytest.mark.parametrize("cut", [(0.5, 1.3), (0.5, None), (None, 1.3), (0.61, 0.77)])
def test_retime_trims_cubic_rotations_as_they_play(tmp_path: Path, cut):
    """InterpolationTest's CUBICSPLINE rotation plays the normalized Hermite: a cut key
    holding the raw Hermite value is written unit, which bent the kept piece by 0.49°. The
    cut keys hold the played rotation and its derivative, and the pieces next to a cut are
    split until they play within 1e-6 rad (checked here with the spec's formula)."""
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    out = tmp_path / "trim.glb"
    start, end = cut
    args = [*(["--start", str(start)] if start is not None else [])]
    args += [*(["--end", str(end)] if end is not None else [])]
    assert run("retime", src, "-o", out, *args).exit_code == 0
    by_name = {c.name: c for c in read_clips(load_gltf(out))}
    checked = 0
    for clip in read_clips(load_gltf(src)):
        for ta in clip.tracks:
            if ta.path != "rotation" or ta.interpolation != "CUBICSPLINE":
                continue
            (tb,) = [t for t in by_name[clip.name].tracks if t.node == ta.node]
            lo = ta.times[0] if start is None else start
            hi = ta.times[-1] if end is None else end
            t = lo + (np.arange(2000) + 0.5) / 2000 * (hi - lo)
            origin = 0.0 if start is None else start
            played = _played_cubic_rotation(tb.times, tb.values, t - origin)
            source = _played_cubic_rotation(ta.times, ta.values, t)
            dots = np.abs(np.sum(played * source, axis=1))
            assert 2 * np.arccos(np.minimum(dots, 1.0)).max() < 2e-6
            checked += 1
    assert checked


def _played_cubic_held(times, values, t, rotation: bool) -> np.ndarray:
    """The spec's CUBICSPLINE sampler written out, holding its end values outside its keys
    (whatever its outer tangents): Hermite of (in, value, out) keys, normalized for a
    rotation."""
    t = np.clip(t, times[0], times[-1])
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    td = (times[i + 1] - times[i])[:, None]
    u = ((t - times[i]) / td[:, 0])[:, None]
    h = (
        (2 * u**3 - 3 * u**2 + 1) * values[i, 1]
        + td * (u**3 - 2 * u**2 + u) * values[i, 2]
        + (-2 * u**3 + 3 * u**2) * values[i + 1, 1]
        + td * (u**3 - u**2) * values[i + 1, 0]
    )
    return h / np.linalg.norm(h, axis=1, keepdims=True) if rotation else h


@pytest.mark.parametrize("cut", [(0.2, 2.3), (0.2, None), (None, 2.3), (2.1, 2.4), (0.1, 0.4)])
def test_retime_past_a_cubic_channels_keys_holds_its_end_values(tmp_path: Path, cut):
    """A trim beyond one CUBICSPLINE channel's first or last key (the clip runs longer):
    the channel holds its end value there, although its outer tangents (unused by players
    at the ends) are not zero. The cut key copied the end tangent and the end key kept its
    outer one, so the output moved by 0.36 units where the source held still (stop 22)."""
    from .conftest import glb_with_arrays

    rng = np.random.default_rng(5)
    keys = np.array([0.5, 1.0, 2.0], dtype=np.float32)
    move = rng.normal(size=(3, 3, 3)).astype(np.float32)  # in, value, out: all nonzero
    turn = np.stack(
        [rng.normal(scale=0.5, size=(3, 4)), Rotation.random(3, random_state=7).as_quat()],
        axis=1,
    )[:, [0, 1, 0]].astype(np.float32)
    turn[:, 1] *= np.sign(turn[:, 1, 3:])  # keys on one hemisphere
    span = np.array([0.0, 2.5], dtype=np.float32)
    spin = Rotation.from_euler("z", [[0.0], [1.0]]).as_quat().astype(np.float32)
    arrays = [keys, move.reshape(-1, 3), turn.reshape(-1, 4), span, spin]
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0, 1, 2]}],
        "nodes": [{"name": "mover"}, {"name": "turner"}, {"name": "spinner"}],
        "animations": [
            {
                "name": "a",
                "samplers": [
                    {"input": 0, "output": 1, "interpolation": "CUBICSPLINE"},
                    {"input": 0, "output": 2, "interpolation": "CUBICSPLINE"},
                    {"input": 3, "output": 4},
                ],
                "channels": [
                    {"sampler": 0, "target": {"node": 0, "path": "translation"}},
                    {"sampler": 1, "target": {"node": 1, "path": "rotation"}},
                    {"sampler": 2, "target": {"node": 2, "path": "rotation"}},
                ],
            }
        ],
    }
    src, out = tmp_path / "held.glb", tmp_path / "out.glb"
    src.write_bytes(glb_with_arrays(doc, arrays))
    start, end = cut
    args = [*(["--start", str(start)] if start is not None else [])]
    args += [*(["--end", str(end)] if end is not None else [])]
    result = run("retime", src, "-o", out, *args)
    assert result.exit_code == 0, result.output
    (clip,) = read_clips(load_gltf(out))
    lo, hi = start or 0.0, end or 2.5
    t = np.linspace(lo, hi, 4001)
    checked = 0
    for node, values, rotation in ((0, move, False), (1, turn, True)):
        (track,) = [tr for tr in clip.tracks if tr.node == node]
        source = _played_cubic_held(keys.astype(np.float64), values.astype(np.float64), t, rotation)
        if track.interpolation == "CUBICSPLINE":
            played = _played_cubic_held(track.times, track.values, t - lo, rotation)
        else:  # a one-instant cut is held as a LINEAR key
            played = interp.sample_track(
                track.times, track.values, "LINEAR", t - lo, path=track.path
            )
        if rotation:
            dots = np.abs(np.sum(played * source, axis=1))
            assert 2 * np.arccos(np.minimum(dots, 1.0)).max() < 1e-5
        else:
            assert np.abs(played - source).max() < 1e-5
        checked += 1
    assert checked == 2


@pytest.mark.parametrize(
    "asset, args",
    [
        ("AnimatedMorphCube/glTF/AnimatedMorphCube.gltf", ["--start", "0.1", "--offset", "0.5"]),
        ("AnimatedMorphCube/glTF/AnimatedMorphCube.gltf", ["--start", "0.7", "--speed", "0.5"]),
        ("CesiumMilkTruck/CesiumMilkTruck.gltf", ["--end", "0.20833333"]),
        ("InterpolationTest/InterpolationTest.noimage.gltf", ["--start", "0.8333333"]),  # STEP
    ],
)
def test_retime_at_a_key_typed_in_decimals_cuts_at_that_key(tmp_path: Path, asset, args):
    """A --start or --end typed as a decimal (0.1) misses the float32 key the file stores
    (0.10000000894) by a step or a few: the cut is that key, so no second key lands
    nanoseconds from it. Before, such trims failed ("keys ... would both land at 0.5 s") or
    left keys 3e-7 s apart, and a STEP channel showed its old value at the cut instant."""
    src = ASSETS / asset
    out = tmp_path / "cut.glb"
    result = run("retime", src, "-o", out, *args)
    assert result.exit_code == 0, result.output
    source_keys = np.unique(
        np.concatenate([t.times for c in read_clips(load_gltf(src)) for t in c.tracks])
    )
    frame = float(np.diff(source_keys).min())
    for clip in read_clips(load_gltf(out)):
        for track in clip.tracks:
            if track.key_count > 1:
                assert np.diff(track.times).min() > 0.25 * frame, (clip.name, track.target)
    if "--start" in args:  # the first output key holds the source key's own value
        start = float(args[args.index("--start") + 1])
        offset = float(args[args.index("--offset") + 1]) if "--offset" in args else 0.0
        by_name = {c.name: c for c in read_clips(load_gltf(out))}
        for clip in read_clips(load_gltf(src)):
            for ta in clip.tracks:
                k = int(np.argmin(np.abs(ta.times - start)))
                if abs(ta.times[k] - start) > 1e-6 or ta.interpolation == "CUBICSPLINE":
                    continue
                (tb,) = [
                    t for t in by_name[clip.name].tracks if t.node == ta.node and t.path == ta.path
                ]
                assert tb.times[0] == pytest.approx(offset, abs=1e-9)
                np.testing.assert_allclose(tb.values[0], ta.values[k], atol=1e-7)


def test_retime_to_one_instant_holds_every_value(tmp_path: Path):
    """--start T --end T keeps one key per channel, the value the source has at T. A
    CUBICSPLINE channel becomes a LINEAR one (glTF's CUBICSPLINE needs two keys: the
    validator rejected a one-key spline)."""
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    out = tmp_path / "instant.glb"
    assert run("retime", src, "-o", out, "--start", "1", "--end", "1").exit_code == 0
    before, after = read_clips(load_gltf(src)), read_clips(load_gltf(out))
    assert any(t.interpolation == "CUBICSPLINE" for c in before for t in c.tracks)
    for ca, cb in zip(before, after, strict=True):
        for ta, tb in zip(ca.tracks, cb.tracks, strict=True):
            assert tb.key_count == 1 and tb.interpolation != "CUBICSPLINE"
            va = interp.sample_track(
                ta.times, ta.values, ta.interpolation, np.array([1.0]), path=ta.path
            )
            if ta.path == "rotation":
                assert np.degrees(quat.angle_between(va, tb.values)).max() < 1e-4
            else:
                np.testing.assert_allclose(tb.values, va, atol=1e-6)


def test_retime_duration_scales_cubic_tangents(tmp_path: Path):
    src = ASSETS / "InterpolationTest" / "InterpolationTest.noimage.gltf"
    out = tmp_path / "slow.gltf"
    assert run("retime", src, "-o", out, "--duration", "3.4").exit_code == 0
    for ca, cb in zip(read_clips(load_gltf(src)), read_clips(load_gltf(out)), strict=True):
        for ta, tb in zip(ca.tracks, cb.tracks, strict=True):
            factor = (
                (tb.times[-1] - tb.times[0]) / (ta.times[-1] - ta.times[0])
                if len(ca.tracks) == 1
                else None
            )
            t = np.linspace(ta.times[0], ta.times[-1], 50)
            t = 0.5 * (t[1:] + t[:-1])  # off the keys: a STEP is ill-posed exactly at one
            scale = 3.4 / (max(x.times[-1] for x in ca.tracks) - min(x.times[0] for x in ca.tracks))
            va = interp.sample_track(ta.times, ta.values, ta.interpolation, t, path=ta.path)
            vb = interp.sample_track(tb.times, tb.values, tb.interpolation, t * scale, path=tb.path)
            assert factor is None or factor == pytest.approx(scale, rel=1e-5)
            if ta.path == "rotation":
                assert np.degrees(quat.angle_between(va, vb)).max() < 1e-3
            else:
                assert np.abs(va - vb).max() < 1e-4


def test_retime_refuses_negative_times(tmp_path: Path):
    src = ASSETS / "Fox" / "Fox.glb"
    result = run("retime", src, "-o", tmp_path / "x.glb", "--offset", "-1")
    assert result.exit_code == 1
    assert "expected times >= 0 (use --offset)" in result.output
    assert not (tmp_path / "x.glb").exists()


def test_math_is_consistent_with_certificate_constant():
    # A tiny sanity check of the nlerp deviation table against a direct computation.
    from quatanim._certify import nlerp_table

    NLERP_TABLE = nlerp_table()

    theta = math.radians(90)
    u = np.linspace(0, 1, 20001)
    half = theta / 2
    beta = np.arctan2(u * math.sin(half), (1 - u) + u * math.cos(half))
    assert NLERP_TABLE[90] >= 2 * np.abs(beta - u * half).max()
    assert math.degrees(NLERP_TABLE[90]) == pytest.approx(0.919, abs=0.01)  # features.md §7


def test_non_unit_source_keys_are_in_the_bound():
    """Keys off unit length (exporters' 0.707 literals): the certificate also covers the
    difference between slerp on the stored keys and on the normalized ones."""
    from .test_gltf_io import reference_sample

    rng = np.random.default_rng(8)
    times = np.linspace(0, 2, 9)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.5, (9, 3)), axis=0)).as_quat()
    q *= rng.uniform(0.9995, 1.0005, (9, 1))  # |q| - 1 up to 5e-4
    track = Track("n", "rotation", times, q)
    out, report = resample_track(track, ResampleOptions(tolerance_deg=0.05), "a")
    t = dense_grid(times, out.times, per=30)
    ref = np.array(
        [reference_sample(times.tolist(), q.tolist(), "LINEAR", float(x), True) for x in t]
    )
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    got = scipy_player(out.times, out.values, t).as_quat()
    measured = np.degrees(quat.angle_between(ref, got)).max()
    assert measured <= report.max_error + 2e-4 and report.max_error <= 0.05
    assert report.bound == "proxy"


def test_tolerance_below_the_source_uncertainty_is_reported():
    rng = np.random.default_rng(8)
    times = np.linspace(0, 2, 9)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.5, (9, 3)), axis=0)).as_quat()
    q *= rng.uniform(0.99, 1.01, (9, 1))  # so non-unit that slerp's result is ambiguous
    track = Track("n", "rotation", times, q)
    out, report = resample_track(track, ResampleOptions(tolerance_deg=0.01), "a")
    assert out.key_count <= track.key_count
    assert report.max_error > 0.01 and "below the source's own uncertainty" in report.warning


def test_retime_trim_outside_the_animation_is_an_error(tmp_path: Path):
    src = ASSETS / "Fox" / "Fox.glb"
    result = run("retime", src, "-o", tmp_path / "x.glb", "--start", "10", "--end", "20")
    assert result.exit_code == 1
    assert f"Error: {src}: animation 'Survey': trim range 10-20 s is outside its keys (0-3.41" in (
        result.output
    )
    assert not (tmp_path / "x.glb").exists()


@pytest.mark.parametrize(
    ("given", "expected"),
    [
        (
            ["--start", "10"],
            "--start 10 s is at or after the animation's end (its keys run from 0 to 5.5 s); "
            "expected a --start before 5.5 s",
        ),
        (
            ["--start", "5.5", "--fps", "10"],
            "--start 5.5 s is at or after the animation's end (its keys run from 0 to 5.5 s); "
            "expected a --start before 5.5 s",
        ),
        (
            ["--end", "0"],
            "--end 0 s is at or before the animation's start (its keys run from 0 to 5.5 s); "
            "expected an --end after 0 s",
        ),
        (
            ["--start", "1", "--end", "1", "--duration", "2"],
            "--start 1 s --end 1 s keeps a single instant (1 s), which --duration 2 s cannot "
            "scale; expected a part of the animation that lasts",
        ),
    ],
    ids=["start-after-end", "start-at-end", "end-at-start", "duration-of-an-instant"],
)
def test_retime_trim_errors_name_the_options_given(tmp_path: Path, given, expected):
    """A trim that keeps nothing is said in terms of what was given: --start alone is
    compared with the animation's end (it said "--end 5.5 is before --start 10", an --end
    nobody gave), and an unnamed animation is '#0', as `info` shows it (not None)."""
    src = ASSETS / "SimpleSkin" / "SimpleSkin.gltf"
    out = tmp_path / "x.glb"
    result = run("retime", src, "-o", out, *given)
    assert result.exit_code == 1
    assert result.output == f"Error: {src}: animation '#0': {expected}\n"
    assert not out.exists()


def test_retime_start_after_a_single_key(tmp_path: Path):
    src = tmp_path / "one.csv"
    src.write_text("time,qx,qy,qz,qw\n0.25,0,0,0,1\n")
    result = run("retime", src, "-o", tmp_path / "x.glb", "--start", "0.5")
    assert result.exit_code == 1
    assert result.output == (
        f"Error: {src}: animation 'one': --start 0.5 s is after the animation's end (its keys "
        "are at 0.25 s); expected a --start at or before 0.25 s\n"
    )
    assert run("retime", src, "-o", tmp_path / "x.glb", "--start", "0.25").exit_code == 0


def test_retime_refuses_keys_that_float32_would_merge(tmp_path: Path):
    src = ASSETS / "BoxAnimated" / "BoxAnimated.glb"
    out = tmp_path / "x.glb"
    result = run("retime", src, "-o", out, "--duration", "1e-9", "--offset", "1000")
    assert result.exit_code == 1
    line = result.output.strip()
    assert line.startswith(f"Error: {src}: animation ") and "\n" not in line
    assert "once rounded to float32 as glTF stores times; expected a longer --duration" in line
    assert "np.float64" not in line
    assert not out.exists()


@pytest.mark.parametrize("seed", [1, 2])
def test_dense_capture_like_track(seed: int):
    """1 kHz keys with sensor noise (the continuous-time search for long segments): the
    certificate still holds under the independent evaluation, and keys drop a lot."""
    rng = np.random.default_rng(seed)
    t = np.arange(3000) / 1000.0
    angles = np.stack(
        [
            0.6 * np.sin(2 * np.pi * f * t + ph)
            for f, ph in zip(rng.uniform(0.2, 2, 3), rng.uniform(0, 6, 3), strict=True)
        ],
        axis=1,
    )
    angles += np.radians(0.02) * rng.standard_normal(angles.shape)
    q = Rotation.from_euler("ZXY", angles).as_quat().astype(np.float32).astype(np.float64)
    track = Track("n", "rotation", t.astype(np.float32).astype(np.float64), q)
    out, report = resample_track(track, ResampleOptions(tolerance_deg=0.1), "a")
    measured = measured_error_deg(track, out)
    assert measured <= report.max_error + 2e-4 and report.max_error <= 0.1
    assert out.key_count < track.key_count / 8


@settings(max_examples=40, deadline=None)
@given(rotation_tracks(), st.sampled_from([0.02, 0.1, 0.5]))
def test_squad_source_bound_holds_densely(track, tolerance):
    """Curved sources go through a dense proxy whose own error is in the bound: measured
    against the squad curve itself (numpy evaluator), the output stays within it."""
    out, report = resample_track(
        track, ResampleOptions(method="squad", tolerance_deg=tolerance), "a"
    )
    t = dense_grid(track.times, out.times, per=60)
    ref = Rotation.from_quat(interp.sample_squad(track.times, track.values, t))
    measured = float(
        np.degrees((ref.inv() * scipy_player(out.times, out.values, t)).magnitude().max())
    )
    assert report.bound == "proxy"
    assert measured <= report.max_error + 2e-4, (measured, report.max_error)
    assert report.max_error <= tolerance + 1e-9 or report.warning


@settings(max_examples=40, deadline=None)
@given(rotation_tracks(), st.integers(0, 2**32 - 1), st.sampled_from([0.1, 0.5, 2.0]))
def test_cubicspline_source_bound_holds_densely(track, seed, tolerance):
    rng = np.random.default_rng(seed)
    keys = quat.fix_signs(quat.normalize(track.values))[0]
    # Tangents near the finite-difference slope (an exporter's smooth curve), perturbed.
    slope = np.gradient(keys, track.times, axis=0) if track.key_count > 1 else keys * 0
    tangents = slope[:, None, :] * rng.uniform(0.5, 1.5, (track.key_count, 2, 1))
    tangents += rng.normal(0, 0.05, tangents.shape)
    cubic = np.stack([tangents[:, 0], keys, tangents[:, 1]], axis=1)
    source = Track("n", "rotation", track.times, cubic, interpolation="CUBICSPLINE")
    out, report = resample_track(source, ResampleOptions(tolerance_deg=tolerance), "a")
    event(f"kept as CUBICSPLINE: {report.interpolation_out == 'CUBICSPLINE'}")
    if report.interpolation_out == "CUBICSPLINE":
        assert out is source  # kept: LINEAR would need as many values
        return
    t = dense_grid(track.times, out.times, per=60)
    ref = interp.sample_track(track.times, cubic, "CUBICSPLINE", t, path="rotation")
    got = scipy_player(out.times, out.values, t).as_quat()
    measured = float(np.degrees(quat.angle_between(ref, got).max()))
    assert measured <= report.max_error + 2e-4, (measured, report.max_error)
    assert report.max_error <= tolerance + 1e-9 or report.warning


def test_squad_through_opposite_points_is_a_clear_error(tmp_path: Path):
    """Keys flipping 180° back and forth at uneven spacing: at the middle of one interval
    squad's inner slerps meet at opposite quaternions, where it is undefined. A one-line
    error naming the file and the time, no output."""
    times = [0.3, 0.3001, 0.6001, 0.9001, 0.9002, 0.9102, 0.9103, 1.2103, 1.5103, 1.5104]
    rows = ["time,target,qx,qy,qz,qw"] + [
        f"{float(np.float32(t))!r},arm,{'0,1,0,0' if i % 2 == 0 else '0,0,0,1'}"
        for i, t in enumerate(times)
    ]
    src = tmp_path / "flip.csv"
    src.write_text("\n".join(rows) + "\n")
    out = tmp_path / "out.glb"
    result = run("resample", src, "-o", out, "--method", "squad", "--tolerance", "0.01")
    assert result.exit_code == 1
    assert result.output.startswith(
        f"Error: {src}: arm rotation: the squad curve is undefined at 0.9052"
    )
    assert "or use --method slerp\n" in result.output and result.output.count("\n") == 1
    assert not out.exists()
    assert run("resample", src, "-o", out, "--method", "slerp").exit_code == 0


def test_squad_through_exact_180_degree_turns_is_smooth():
    """AnimatedCube's keys (360° about y in two exact 180° steps): squad is well defined
    (the stored signs give each step its axis) and passes through the keys."""
    times = np.array([0.0, 1.0, 2.0])
    q = np.array([[0, 0, 0, 1.0], [0, 1, 0, -4.37113883e-08], [0, -8.74227766e-08, 0, -1.0]])
    out, report = resample_track(
        Track("n", "rotation", times, q), ResampleOptions(method="squad"), "a"
    )
    assert report.max_error <= 0.1 and report.warning is None
    t = dense_grid(times, out.times)
    ref = Rotation.from_quat(interp.sample_squad(times, q, t))
    assert (
        np.degrees((ref.inv() * scipy_player(out.times, out.values, t)).magnitude().max())
        <= 0.1 + 2e-4
    )


@pytest.mark.parametrize("nlerp", [False, True])
def test_kernels_survive_non_finite_sources(nlerp):
    """A NaN reaching the kernels (a bug upstream) must not crash the process."""
    from quatanim import _certify

    s = np.array([0.0, 1.0, 2.0])
    p = np.array([[0, 0, 0, 1.0], [np.nan] * 4, [0, 0, 0, 1.0]])
    w = _certify.source_rates(s, p)
    times, values, _, _ = _certify.greedy_rotation(s, p, w, 1e-3, nlerp, 3.0, 8, True)
    assert values.shape == (len(times), 4) and times[0] == 0.0
    two = np.array([[0, 0, 0, 1.0], [0, 0, 0.5, 0.8660254037844386]])
    bound, _ = _certify.certify_output_rotation(s, p, w, s[[0, 2]], two, nlerp, 1e-6)
    assert not bound <= 1e-3  # nothing is certified on a NaN


@settings(max_examples=60, deadline=None)
@given(
    rotation_tracks(),
    st.sampled_from(["slerp", "squad"]),
    st.sampled_from(["slerp", "nlerp"]),
    st.sampled_from([179.98, 90.0, 5.0]),
    st.sampled_from(
        [{"tolerance_deg": 1e-4}, {"tolerance_deg": 5.0}, {"fps": 7.0}, {"max_keys": 3}]
    ),
    st.booleans(),
)
def test_any_option_mix_gives_finite_unambiguous_keys(track, method, player, step, mode, opt):
    options = ResampleOptions(
        method=method,
        player=player,
        max_step_deg=step,
        optimal=opt and "fps" not in mode,
        **mode,
    )
    try:
        out, report = resample_track(track, options, "a")
    except ValueError as exc:  # squad through opposite points: refused, naming the time
        assert method == "squad" and "squad curve is undefined" in str(exc)
        return
    assert np.all(np.isfinite(out.values)) and np.isfinite(report.max_error)
    if out.key_count > 1:
        assert np.all(_stored_dots(out) >= 1.5e-4)
        assert np.all(np.diff(out.times) > 0)


def test_trimming_a_single_key_cubic_track_keeps_its_value():
    from quatanim.retime import RetimeOptions, retime_clip

    one = np.array([[[0.0, 0, 0], [1.0, 2.0, 3.0], [0.0, 0, 0]]])
    moving = Track("b", "translation", np.array([0.0, 2.0]), np.array([[0.0, 0, 0], [2.0, 0, 0]]))
    clip = Clip("c", [Track("a", "translation", np.array([0.5]), one, "CUBICSPLINE"), moving])
    out = retime_clip(clip, RetimeOptions(start=0.25, end=1.0))
    kept = out.tracks[0]
    np.testing.assert_allclose(kept.times, [0.0, 0.25, 0.75])  # cuts at 0.25 and 1.0, key 0.5
    np.testing.assert_array_equal(kept.values[:, 1], np.tile([1.0, 2.0, 3.0], (3, 1)))
    np.testing.assert_array_equal(kept.values[:, [0, 2]], 0.0)
    np.testing.assert_allclose(out.tracks[1].values, [[0.25, 0, 0], [1.0, 0, 0]])


@pytest.mark.gltf_invalid_ok
def test_zero_rotation_key_is_a_clear_error(tmp_path: Path):
    """A glTF whose rotation output holds a zero quaternion: one line naming the file, the
    channel and the key, no traceback, no output."""
    import base64

    times = np.array([0, 1], np.float32)
    quats = np.array([[0, 0, 0, 1], [0, 0, 0, 0]], np.float32)
    blob = times.tobytes() + quats.tobytes()
    doc = {
        "asset": {"version": "2.0"},
        "nodes": [{"name": "arm"}],
        "scenes": [{"nodes": [0]}],
        "buffers": [
            {
                "byteLength": len(blob),
                "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode(),
            }
        ],
        "bufferViews": [
            {"buffer": 0, "byteLength": 8},
            {"buffer": 0, "byteOffset": 8, "byteLength": 32},
        ],
        "accessors": [
            {
                "bufferView": 0,
                "componentType": 5126,
                "count": 2,
                "type": "SCALAR",
                "min": [0],
                "max": [1],
            },
            {"bufferView": 1, "componentType": 5126, "count": 2, "type": "VEC4"},
        ],
        "animations": [
            {
                "channels": [{"sampler": 0, "target": {"node": 0, "path": "rotation"}}],
                "samplers": [{"input": 0, "output": 1}],
            }
        ],
    }
    src = tmp_path / "zero.gltf"
    src.write_text(json.dumps(doc))
    out = tmp_path / "out.glb"
    for method in ("slerp", "squad"):
        result = run("resample", src, "-o", out, "--method", method)
        assert result.exit_code == 1
        assert result.output == (
            f"Error: {src}: /animations/0/channels/0: arm rotation: key 1 at 1 s has zero "
            "length or is not finite; expected a rotation quaternion\n"
        )
        assert not out.exists()


def test_cubicspline_rotation_through_zero_length_is_refused():
    q0 = np.array([0, 0, 0, 1.0])
    key0, key1 = np.stack([-2 * q0, q0, -2 * q0]), np.stack([-2 * q0, -q0, -2 * q0])
    track = Track("arm", "rotation", np.array([0.0, 1.0]), np.stack([key0, key1]), "CUBICSPLINE")
    for options in (ResampleOptions(), ResampleOptions(fps=10)):
        with pytest.raises(SourceCurveError, match="passes through zero length at 0.5 s"):
            resample_track(track, options, "a")


def test_a_squad_bulge_off_the_piece_middles_is_in_the_bound():
    """A squad curve that swings sharply just after a very short key interval (found by
    hypothesis): its dense proxy misses it at a piece's middle (0.003°) but not at a quarter
    (0.09°, 0.115° at the worst). The proxy's error, so the reported bound, takes the
    quarters too: the output measured against the curve stays within what is reported."""
    times = np.array(
        [
            0.00000000,
            0.68833584,
            0.80575341,
            0.84820253,
            0.86970645,
            0.92238736,
            0.92379415,
            0.95992219,
            0.98235315,
            0.99109954,
            1.86679041,
            2.09797430,
            2.27554488,
            3.06218457,
            3.07012415,
            3.26673412,
            3.28028798,
            3.33036947,
            3.33127975,
            3.77697110,
            3.81222796,
            4.05007315,
            4.09610081,
            4.11743450,
            4.30899715,
            4.98195171,
            5.02086830,
        ]
    )
    values = np.array(
        [
            [4.96794701e-01, 8.45915318e-01, -1.88000068e-01, 4.77314182e-02],
            [-8.18175599e-02, 1.80224583e-01, 1.65339619e-01, -9.66171741e-01],
            [-1.65924236e-01, -6.09807372e-01, 2.52617061e-01, -7.32658684e-01],
            [-4.52958047e-01, -4.94804472e-01, 1.53223976e-01, -7.25616932e-01],
            [-3.77902269e-01, -6.25840485e-01, 1.40287727e-01, 6.67707205e-01],
            [4.98745441e-01, 7.84845233e-01, -3.66937876e-01, -2.50511821e-02],
            [8.16845745e-02, 3.62367667e-02, -1.39554426e-01, 9.86173987e-01],
            [5.18927276e-01, 8.13767731e-01, -2.61105031e-01, -1.79078765e-02],
            [1.60190091e-03, 2.94317771e-03, -9.74871567e-04, 9.99993920e-01],
            [3.66740674e-01, 6.54434383e-01, -2.09221289e-01, -6.27250612e-01],
            [-3.21834594e-01, -6.15974844e-01, 1.85898975e-01, -6.94578350e-01],
            [3.70247632e-01, 5.83944261e-01, -1.72336057e-01, -7.01588273e-01],
            [-6.93128034e-02, -1.33329391e-01, 4.53788824e-02, -9.87603068e-01],
            [4.71357584e-01, 8.27155113e-01, -2.44231835e-01, -1.84356228e-01],
            [-5.06659336e-02, -8.52859989e-02, 2.81531271e-02, -9.94669139e-01],
            [3.16967964e-01, 5.62375069e-01, -1.72511697e-01, -7.43979394e-01],
            [-3.87985349e-01, -6.69562995e-01, 2.18888924e-01, -5.94340324e-01],
            [3.24035957e-02, 6.59711435e-02, -1.83414668e-02, -9.97126579e-01],
            [4.26888764e-01, 8.62328410e-01, -2.44144976e-01, -1.20618917e-01],
            [4.01516289e-01, 6.06658220e-01, -1.63557053e-01, -6.66332901e-01],
            [4.43689883e-01, 6.25958204e-01, -2.27138042e-01, 5.99769890e-01],
            [1.05093919e-01, -2.83919442e-02, 6.60432205e-02, 9.91860628e-01],
            [3.56421947e-01, 8.91475558e-01, -2.79606819e-01, 7.39937462e-03],
            [5.50357811e-02, 1.20980628e-01, -3.32130045e-02, -9.90571380e-01],
            [4.52779442e-01, 8.49652767e-01, -2.34034061e-01, -1.35310590e-01],
            [-3.54715258e-01, -5.80405951e-01, 1.53771326e-01, -7.16701090e-01],
            [8.05804059e-02, 1.38281837e-01, -4.49116826e-02, 9.86087143e-01],
        ]
    )
    track = Track("node", "rotation", times, values)
    out, report = resample_track(track, ResampleOptions(method="squad", tolerance_deg=0.02), "a")
    t = dense_grid(track.times, out.times, per=60)
    ref = Rotation.from_quat(interp.sample_squad(track.times, track.values, t))
    measured = float(
        np.degrees((ref.inv() * scipy_player(out.times, out.values, t)).magnitude().max())
    )
    assert measured > 0.1  # the bulge is there
    assert measured <= report.max_error + 2e-4, (measured, report.max_error)


def test_a_squad_swing_in_the_last_thousandth_of_an_interval_is_in_the_bound():
    """A squad curve (found by hypothesis) that swings in the last 0.03% of a 0.47 s key
    interval, before one of 0.5 ms: the quarters of even 168 pieces missed it, and the
    reported bound was 0.49999° where the output was 0.547° off the curve. The pieces next
    to a key are also measured at 2^-k of their length from it, so the proxy's error covers
    its miss there, and the output stays within what is reported."""
    from quatanim.resample import build_proxy

    data = np.load(Path(__file__).parent / "regressions" / "squad_end_swing.npz")
    track = Track("node", "rotation", data["times"], data["values"])
    proxy = build_proxy(track, "squad", math.radians(0.5))
    k = 29  # the interval that swings at its end
    u = 1.0 - np.geomspace(1e-6, 1.0, 4001)
    tt = track.times[k] + u * (track.times[k + 1] - track.times[k])
    curve = Rotation.from_quat(interp.sample_squad(track.times, track.values, tt))
    chords = Rotation.from_quat(interp.sample_linear_quat(proxy.times, proxy.values, tt))
    miss = float((curve.inv() * chords).magnitude().max())
    assert miss > math.radians(0.2)  # the swing is there
    assert miss <= proxy.error
    out, report = resample_track(track, ResampleOptions(method="squad", tolerance_deg=0.5), "a")
    t = dense_grid(track.times, out.times, per=60)
    ref = Rotation.from_quat(interp.sample_squad(track.times, track.values, t))
    measured = float(
        np.degrees((ref.inv() * scipy_player(out.times, out.values, t)).magnitude().max())
    )
    assert measured <= report.max_error + 2e-4, (measured, report.max_error)


def test_max_keys_alone_warns_of_no_tolerance(tmp_path: Path):
    """--max-keys asks for the fewest-error placement with that many keys: its error is
    reported (summary, --report), not warned about as above a tolerance nobody gave."""
    out, rep = tmp_path / "o.glb", tmp_path / "r.json"
    result = run(
        "resample", ASSETS / "Fox" / "Fox.glb", "-o", out, "--max-keys", "3", "--report", rep
    )
    assert result.exit_code == 0
    assert "above the tolerance" not in result.output
    rows = json.loads(rep.read_text())["channels"]
    assert max(r["max_error"] for r in rows if r["path"] == "rotation") > 1.0
    assert all(r["warning"] is None for r in rows)


def test_the_thread_map_keeps_job_order_and_raises_the_first_error_in_it():
    """`job_mapper`'s threads: results in job order, every job run, and where jobs fail the
    error of the first failing job (in job order) raised, as a pool's map does."""
    import threading

    from quatanim.resample import job_mapper

    run = job_mapper(2, 10)
    assert run(lambda i: i * i, range(10)) == [i * i for i in range(10)]
    seen: list[int] = []
    lock = threading.Lock()

    def job(i: int) -> int:
        with lock:
            seen.append(i)
        if i in (3, 7):
            raise ValueError(f"job {i}")
        return i

    with pytest.raises(ValueError, match="job 3"):
        run(job, range(10))
    assert sorted(seen) == list(range(10))
    assert job_mapper(1, 10) is map and job_mapper(4, 1) is map


@pytest.mark.parametrize("command", ["resample", "retime"])
def test_fps_alone_warns_of_no_tolerance(tmp_path: Path, command: str):
    """--fps asks for a grid: its error is reported, not warned about as above a default
    tolerance that --fps does not apply (every Fox channel said "above the tolerance 0.1");
    a tolerance given with it is still held or warned about."""
    out, rep = tmp_path / "o.glb", tmp_path / "r.json"
    fox = ASSETS / "Fox" / "Fox.glb"
    result = run(command, fox, "-o", out, "--fps", "10", "--report", rep)
    assert result.exit_code == 0, result.output
    assert "above the tolerance" not in result.output
    rows = json.loads(rep.read_text())["channels"]
    assert max(r["max_error"] for r in rows if r["path"] == "rotation") > 1.0
    assert all(r["warning"] is None for r in rows)
    given = run(command, fox, "-o", out, "--fps", "10", "--translation-tolerance", "0.01")
    assert given.exit_code == 0, given.output
    assert "translation: max error" in given.output and "above the tolerance 0.01" in given.output
