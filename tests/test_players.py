"""Players that do not slerp: --player nlerp and --player blender, and the minimum spacing
of keys every player gets.

Blender's glTF importer is emulated here from what it does (see README "Players"): each
stored key time becomes a frame at the scene rate, kept as float32; keys closer than 0.01
frame merge; each quaternion component is an F-curve interpolated linearly between frames,
and the pose uses the normalized quaternion. The reference is the glTF spec's slerp of the
source, evaluated with scipy."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation, Slerp

from quatanim.cli import main
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips
from quatanim.model import Track
from quatanim.resample import MIN_KEY_GAP_S, blender_times

from .conftest import ASSETS


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def spec_slerp(track: Track, t: np.ndarray) -> np.ndarray:
    """glTF LINEAR rotation sampling (shortest-arc slerp between normalized keys), written
    from the spec's formula (checked against scipy's Slerp below)."""
    keys = track.values / np.linalg.norm(track.values, axis=1)[:, None]
    if track.key_count == 1:
        return np.tile(keys[0], (t.size, 1))
    t = np.clip(t, track.times[0], track.times[-1])
    k = np.clip(np.searchsorted(track.times, t, side="right") - 1, 0, track.key_count - 2)
    u = ((t - track.times[k]) / (track.times[k + 1] - track.times[k]))[:, None]
    a, b = keys[k], keys[k + 1]
    d = np.sum(a * b, axis=1)
    b = np.where((d < 0)[:, None], -b, b)
    d = np.abs(d)[:, None]
    theta = np.arccos(np.clip(d, -1, 1))
    s = np.sin(theta)
    small = s < 1e-9
    wa = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, s))
    wb = np.where(small, u, np.sin(u * theta) / np.where(small, 1, s))
    return wa * a + wb * b


def test_spec_slerp_matches_scipy():
    rng = np.random.default_rng(0)
    keys = Rotation.random(6, random_state=1).as_quat()
    times = np.cumsum(rng.uniform(0.1, 0.5, 6))
    track = Track("n", "rotation", times, keys)
    t = np.linspace(times[0], times[-1], 400)
    ref = np.concatenate(
        [
            Slerp(
                times[k : k + 2],
                Rotation.from_quat(
                    [keys[k], keys[k + 1] * np.sign(np.dot(keys[k], keys[k + 1]) or 1.0)]
                ),
            )(t[(t >= times[k]) & ((t < times[k + 1]) | (k == 4))]).as_quat()
            for k in range(5)
        ]
    )
    assert np.degrees(angle(spec_slerp(track, t), ref)).max() < 1e-9


def blender_play(track: Track, t: np.ndarray, fps: float = 24.0) -> tuple[np.ndarray, int]:
    """(rotations Blender shows at times t, keys merged)."""
    frames = (track.times.astype(np.float32).astype(np.float64) * fps).astype(np.float32)
    frames = frames.astype(np.float64)
    values = track.values.copy()
    keep = np.ones(frames.size, bool)
    merged = 0
    for i in range(1, frames.size):  # a key within 0.01 frame replaces the previous one
        last = np.flatnonzero(keep[:i])[-1]
        if frames[i] - frames[last] < 0.01:
            keep[last] = False
            merged += 1
    frames, values = frames[keep], values[keep]
    f = t * fps
    comps = [np.interp(f, frames, values[:, c]) for c in range(4)]
    q = np.stack(comps, axis=1)
    return q / np.linalg.norm(q, axis=1)[:, None], merged


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) between quaternions, 4 atan2(|a - b|, |a + b|) after putting b
    on a's hemisphere (no acos precision floor near 0)."""
    a = a / np.linalg.norm(a, axis=1)[:, None]
    b = b / np.linalg.norm(b, axis=1)[:, None]
    b = np.where((np.sum(a * b, axis=1) < 0)[:, None], -b, b)
    return 4 * np.arctan2(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))


def dense(track: Track, out: Track, fps: float = 24.0) -> np.ndarray:
    keys = np.union1d(track.times, out.times)
    u = np.arange(16) / 16
    t = np.append((keys[:-1, None] + np.diff(keys)[:, None] * u).ravel(), keys[-1])
    # Fractional frames of the scene as well (Blender evaluates on any subframe).
    frames = np.arange(math.floor(keys[0] * fps), math.ceil(keys[-1] * fps) + 1) + 0.37
    return np.unique(np.concatenate([t, frames / fps]))


def _capture(tmp_path: Path) -> Path:
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
    import bench_bytes

    path = tmp_path / "capture.glb"
    bench_bytes.make_capture(path, joints=12, frames=1200, fps=120.0, seed=2, noise_deg=0.03)
    return path


def _pairs(path: Path, players: dict[str, Path]) -> None:
    source = read_clips(load_gltf(path))
    for player, out in players.items():
        result = run("resample", path, "-o", out, "--tolerance", "0.1", "--player", player)
        assert result.exit_code == 0, result.output
        by = {(t.node, t.path): t for c in read_clips(load_gltf(out)) for t in c.tracks}
        for clip in source:
            for track in clip.tracks:
                o = by[(track.node, track.path)]
                gaps = np.diff(o.times)
                # Closer keys only where the source's own keys are closer.
                assert np.all(gaps >= min(MIN_KEY_GAP_S, np.diff(track.times).min()) - 1e-9)


def blender_worst(src: Path, out: Path, *, merges: bool = False) -> float:
    """The largest angle (degrees) between the spec's slerp of every rotation channel of
    `src` and `out` as Blender plays it (`blender_play`, at `dense` times); asserts that
    Blender merges no key unless `merges`."""
    source = {(t.node, c.name): t for c in read_clips(load_gltf(src)) for t in c.tracks}
    worst = 0.0
    for clip in read_clips(load_gltf(out)):
        for track in clip.tracks:
            if track.path != "rotation":
                continue
            ref = source[(track.node, clip.name)]
            t = dense(ref, track)
            shown, merged = blender_play(track, t)
            assert merges or merged == 0
            worst = max(worst, float(np.degrees(angle(shown, spec_slerp(ref, t))).max()))
    return worst


@pytest.mark.parametrize("name", ["Fox/Fox.glb", "capture"])
def test_blender_plays_the_blender_output_within_the_tolerance(tmp_path: Path, name: str):
    src = _capture(tmp_path) if name == "capture" else ASSETS / name
    out = tmp_path / "blender.glb"
    result = run("resample", src, "-o", out, "--tolerance", "0.1", "--player", "blender")
    assert result.exit_code == 0, result.output
    assert blender_worst(src, out) <= 0.1 + 1e-6


def test_blender_merging_keys_is_certified_as_it_plays(tmp_path: Path):
    """A 170° turn in one millisecond of a 1 kHz source: within 0.1° slerp would need keys
    a quarter of a millisecond apart, which Blender merges (0.01 frame is 0.42 ms at 24
    fps). The error reported (and warned about) is at least what Blender shows."""
    import json

    src = tmp_path / "turn.csv"
    times = 0.0123457 + np.arange(200) / 1000.0
    degrees = np.arange(200) * 0.5 + np.where(np.arange(200) < 100, 0.0, 170.0)
    half = np.radians(degrees) / 2
    rows = [
        f"{t:.7f},j,0,{math.sin(h)!r},0,{math.cos(h)!r}" for t, h in zip(times, half, strict=True)
    ]
    src.write_text("time,target,qx,qy,qz,qw\n" + "\n".join(rows) + "\n")
    out, report = tmp_path / "turn.glb", tmp_path / "turn.json"
    result = CliRunner().invoke(
        main,
        ["resample", str(src), "-o", str(out), "--tolerance", "0.1", "--player", "blender"]
        + ["--report", str(report)],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    (row,) = json.loads(report.read_text())["channels"]
    (track,) = read_clips(load_gltf(out))[0].tracks
    q = np.stack([np.zeros_like(half), np.sin(half), np.zeros_like(half), np.cos(half)], axis=1)
    ref = Track("j", "rotation", times, q)
    t = dense(ref, track)
    shown, _ = blender_play(track, t)
    seen = float(np.degrees(angle(shown, spec_slerp(ref, t))).max())
    assert seen > 0.1  # not reachable in Blender
    assert row["max_error"] >= seen - 1e-6
    assert f"max error {row['max_error']:.4g} deg is above the tolerance 0.1" in result.output


def test_blender_output_tightened_by_what_its_frames_cost(tmp_path: Path):
    """At 0.0003° on Fox, Blender's float32 frame times cost about as much as the
    tolerance on some channels: the placement is tightened by that cost, so every channel
    plays within it (it was tightened by 0.4% a round and six rounds fell short)."""
    out = tmp_path / "out.glb"
    args = ["resample", ASSETS / "Fox" / "Fox.glb", "-o", out, "--tolerance", "0.0003"]
    result = run(*args, "--player", "blender")
    assert result.exit_code == 0 and "above the tolerance" not in result.output
    assert blender_worst(ASSETS / "Fox" / "Fox.glb", out) <= 0.0003 + 1e-7


def test_blender_does_not_play_a_slerp_output_within_the_tolerance(tmp_path: Path):
    """Why the player exists: a slerp-certified output, played the Blender way, is off by
    much more than the tolerance (the issue measured 0.84° on Fox)."""
    src = ASSETS / "Fox" / "Fox.glb"
    out = tmp_path / "slerp.glb"
    assert run("resample", src, "-o", out, "--tolerance", "0.1").exit_code == 0
    assert blender_worst(src, out, merges=True) > 0.3


def test_blender_times_are_float32_frames():
    t = np.array([0.0, 1 / 3, 2.5, 61.123])
    played = blender_times(t, 24.0)
    frames = (t.astype(np.float32).astype(np.float64) * 24.0).astype(np.float32)
    np.testing.assert_array_equal(played, frames.astype(np.float64) / 24.0)
    assert np.max(np.abs(played - t)) < 1e-5
    assert not np.array_equal(played, t.astype(np.float32).astype(np.float64))


def test_every_player_keeps_keys_apart(tmp_path: Path):
    src = _capture(tmp_path)
    _pairs(src, {p: tmp_path / f"{p}.glb" for p in ("slerp", "nlerp", "blender")})


@pytest.mark.parametrize(
    "args, message",
    [
        (["--blender-fps", "30"], "--blender-fps needs --player blender"),
        (["--player", "blender", "--compress", "meshopt"], "--player blender certifies"),
        (["--player", "blender", "--blender-fps", "0"], "--blender-fps"),
    ],
)
def test_player_options_are_usage_errors(tmp_path: Path, args, message: str):
    result = run("resample", ASSETS / "Fox" / "Fox.glb", "-o", tmp_path / "o.glb", *args)
    assert result.exit_code == 2
    assert message in result.output


def test_blender_fps_changes_what_is_certified(tmp_path: Path):
    """A 120 fps capture in a 120 fps scene and in a 24 fps scene: both certified, and the
    keys Blender plays at its own rate stay within the tolerance."""
    src = _capture(tmp_path)
    out = tmp_path / "b120.glb"
    result = run(
        "resample",
        src,
        "-o",
        out,
        "--tolerance",
        "0.1",
        "--player",
        "blender",
        "--blender-fps",
        "120",
    )
    assert result.exit_code == 0, result.output
    source = {t.node: t for t in read_clips(load_gltf(src))[0].tracks}
    for track in read_clips(load_gltf(out))[0].tracks:
        ref = source[track.node]
        t = dense(ref, track, fps=120.0)
        shown, merged = blender_play(track, t, fps=120.0)
        assert merged == 0
        assert float(np.degrees(angle(shown, spec_slerp(ref, t))).max()) <= 0.1 + 1e-6


def test_a_tolerance_the_placement_cannot_reach_is_said(tmp_path: Path):
    """Where no placement meets the tolerance as the player plays it (Blender at 0.0001° on
    Fox: its frame times and component blends cost more), each such channel gets a warning
    with its certified error, which the report also gives; nothing above the tolerance goes
    unsaid. The spec's slerp at the same tolerance needs none."""
    import json

    fox, report = ASSETS / "Fox" / "Fox.glb", tmp_path / "report.json"
    out = tmp_path / "out.glb"
    args = ["resample", str(fox), "-o", str(out), "--tolerance", "0.0001"]
    done = CliRunner().invoke(
        main, [*args, "--player", "blender", "--report", str(report)], catch_exceptions=False
    )
    assert done.exit_code == 0, done.output
    over = [c for c in json.loads(report.read_text())["channels"] if c["max_error"] > 0.0001]
    assert over
    warned = [line for line in done.output.splitlines() if "above the tolerance 0.0001" in line]
    assert len(warned) == len(over)
    for row in over:
        assert any(f"{row['target']} {row['path']}: max error" in line for line in warned)
    plain = CliRunner().invoke(main, args, catch_exceptions=False)
    assert plain.exit_code == 0 and "above the tolerance" not in plain.output
