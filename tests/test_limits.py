"""Work bounded by the input (issue #9 section 2): every count that comes from data values
(densified spins, --fps grids, proxies, retimed times) either fits `quatanim.limits` or is
a one-line error naming the file, the place and the limit; nothing huge is ever allocated."""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from itertools import count
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quatanim import limits, pipeline, quat
from quatanim.cli import main
from quatanim.errors import InputError
from quatanim.io.csv_read import read_csv
from quatanim.io.csv_rotations import densify_angles
from quatanim.io.gltf_doc import load_gltf
from quatanim.io.gltf_read import read_clips
from quatanim.model import Clip, Track
from quatanim.resample import ResampleOptions, build_proxy, resample_clip

from .conftest import ROOT

INTERVAL = "4,096 keys per key interval (a spin of 1,024 turns)"
PER_FILE = (
    "1,048,576 generated keys per file (16 per input key for inputs of more than 65,536 keys)"
)
NO_DENSIFY = "use `convert --no-densify` to join the keys by the shortest arc instead"
LOWER_FPS = "use a lower --fps, or --tolerance to place keys only where the motion needs them"


def run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def write(tmp_path: Path, name: str, text: str) -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def assert_one_line_error(result, expected: str, tmp_path: Path, *inputs: str) -> None:
    """Exit 1, exactly one line ``Error: expected``, no traceback, nothing written."""
    assert result.exit_code == 1
    assert result.output == f"Error: {expected}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(inputs)


def test_the_limits_are_the_documented_values():
    assert limits.MAX_INTERVAL_KEYS == 4096
    assert limits.MAX_GENERATED_KEYS == 1_048_576
    assert limits.GENERATED_PER_INPUT_KEY == 16
    assert float(np.finfo(np.float32).max) == limits.FLOAT32_MAX
    readme = (ROOT / "README.md").read_text()
    for text in ("4,096", "1,048,576", "16 per input key", "3.4e38"):
        assert text in readme


# -- the cases of the issue, one by one ---------------------------------------------------
EULER = "time,rx,ry,rz\n0,0,0,0\n1,{},0,0\n"


@pytest.mark.parametrize(
    ("angle", "shown", "keys"),
    [
        ("1e9", "1e+09°", "11,111,112"),
        ("1e11", "1e+11°", "1,111,111,112"),
        ("1.7e308", "1.7e+308°", "1.89e+306"),
    ],
    ids=["1e9", "1e11", "float-max"],
)
def test_huge_euler_spin_is_one_line_error(tmp_path: Path, angle: str, shown: str, keys: str):
    src = write(tmp_path, "spin.csv", EULER.format(angle))
    result = run("convert", src, "-o", str(tmp_path / "out.glb"))
    expected = (
        f"{src}:3: column 'rx': the step of {shown} from line 2, densified into pieces of at "
        f"most 90°, would make {keys} keys; the limit is {INTERVAL}; {NO_DENSIFY}"
    )
    assert_one_line_error(result, expected, tmp_path, "spin.csv")


def test_huge_euler_spin_converts_with_no_densify(tmp_path: Path):
    src = write(tmp_path, "spin.csv", EULER.format("1.7e308"))
    out = tmp_path / "out.glb"
    result = run("convert", src, "-o", str(out), "--no-densify")
    assert result.exit_code == 0, result.output
    assert [t.key_count for c in read_clips(load_gltf(out)) for t in c.tracks] == [2]


def test_radians_overflowing_to_infinity_is_one_line_error(tmp_path: Path):
    src = write(tmp_path, "spin.csv", "time,rx,ry,rz\n0,-1.7e308,0,0\n1,1.7e308,0,0\n")
    result = run("convert", src, "-o", str(tmp_path / "out.glb"), "--radians")
    expected = (
        f"{src}:3: column 'rx': the step of more than 1.79769e+308 rad from line 2, densified "
        f"into pieces of at most 90°, would make infinitely many keys; the limit is {INTERVAL}; "
        f"{NO_DENSIFY}"
    )
    assert_one_line_error(result, expected, tmp_path, "spin.csv")


def test_huge_heading_is_one_line_error(tmp_path: Path):
    src = write(tmp_path, "hpr.csv", "time,heading,pitch,roll\n0,0,0,0\n1,4e9,0,0\n")
    result = run("convert", src, "-o", str(tmp_path / "out.glb"))
    expected = (
        f"{src}:3: column 'heading': the step of 4e+09° from line 2, densified into pieces of "
        f"at most 90°, would make 44,444,445 keys; the limit is {INTERVAL}; {NO_DENSIFY}"
    )
    assert_one_line_error(result, expected, tmp_path, "hpr.csv")


@pytest.mark.parametrize(
    ("header", "first", "second", "column"),
    [
        ("Hips.e1,Hips.e2,Hips.e3", "0,0,1", "0,-2e6,0", "Hips.e2"),
        ("ax,ay,az,angle", "0,0,1,0", "0,0,1,1e7", "angle"),
    ],
    ids=["e1e2e3-wide", "axis-angle"],
)
def test_every_angle_group_names_its_column(
    tmp_path: Path, header: str, first: str, second: str, column: str
):
    src = write(tmp_path, "k.csv", f"time,{header}\n0,{first}\n1,{second}\n")
    result = run("convert", src, "-o", str(tmp_path / "out.glb"), "--order", "zxz")
    assert result.exit_code == 1
    assert result.output.startswith(f"Error: {src}:3: column '{column}': the step of ")
    assert result.output.count("\n") == 1
    assert f"the limit is {INTERVAL}" in result.output


def test_resample_fps_over_1e30_seconds_is_one_line_error(tmp_path: Path):
    src = write(tmp_path, "far.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1e30,0,0,0.7071,0.7071\n")
    result = run("resample", src, "-o", str(tmp_path / "out.glb"), "--fps", "30")
    expected = (
        f"{src}: far rotation: --fps 30 from 0 s to 1e+30 s would add 3e+31 keys; the limit is "
        f"{PER_FILE}; {LOWER_FPS}"
    )
    assert_one_line_error(result, expected, tmp_path, "far.csv")


def test_resample_fps_names_the_gltf_channel(tmp_path: Path):
    src = write(tmp_path, "far.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1e30,0,0,0.7071,0.7071\n")
    glb = tmp_path / "far.glb"
    assert run("convert", src, "-o", str(glb)).exit_code == 0
    result = run("resample", str(glb), "-o", str(tmp_path / "out.glb"), "--fps", "30")
    expected = (
        f"{glb}: /animations/0/channels/0: far rotation: --fps 30 from 0 s to 1e+30 s would "
        f"add 3e+31 keys; the limit is {PER_FILE}; {LOWER_FPS}"
    )
    assert_one_line_error(result, expected, tmp_path, "far.csv", "far.glb")


def test_retime_tiny_speed_then_fps_is_one_line_error(tmp_path: Path):
    src = write(tmp_path, "q.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.7071,0.7071\n")
    result = run("retime", src, "-o", str(tmp_path / "out.glb"), "--speed", "1e-30", "--fps", "60")
    expected = (
        f"{src}: q rotation: --fps 60 from 0 s to 1e+30 s would add 6e+31 keys; the limit is "
        f"{PER_FILE}; {LOWER_FPS}"
    )
    assert_one_line_error(result, expected, tmp_path, "q.csv")


def test_non_finite_fps_is_a_usage_error(tmp_path: Path):
    """An infinite frame rate is refused with the options, as NaN is."""
    src = write(tmp_path, "q.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.7071,0.7071\n")
    result = run("resample", src, "-o", str(tmp_path / "out.glb"), "--fps", "inf")
    assert result.exit_code == 2
    assert "Error: --fps inf: expected a finite number (> 0)" in result.output
    assert not (tmp_path / "out.glb").exists()


def test_nan_fps_is_a_usage_error(tmp_path: Path):
    """NaN is no frame rate: the option object refuses it before any file is read."""
    src = write(tmp_path, "q.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.7071,0.7071\n")
    result = run("resample", src, "-o", str(tmp_path / "out.glb"), "--fps", "nan")
    assert result.exit_code == 2
    assert "Error: --fps nan: expected > 0" in result.output
    assert not (tmp_path / "out.glb").exists()


# -- retime and key times within float32 -------------------------------------------------
@pytest.mark.parametrize(
    ("option", "key", "lands"),
    [
        (("--speed", "1e-39"), "1.0", "1e+39"),
        (("--offset", "1e39"), "0.0", "1e+39"),
        (("--speed", "5e-324"), "0.0", "nan"),
        (("--duration", "1e300"), "1.0", "1e+300"),
    ],
    ids=["speed", "offset", "speed-overflow", "duration"],
)
def test_retime_beyond_float32_is_one_line_error(tmp_path: Path, option, key: str, lands: str):
    src = write(tmp_path, "q.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.7071,0.7071\n")
    result = run("retime", src, "-o", str(tmp_path / "out.glb"), *option)
    expected = (
        f"{src}: animation 'q': q rotation: the key at {key} s would land at {lands} s, outside "
        "the times glTF can store (up to 3.4028235e+38 s, float32); expected a higher --speed, "
        "a shorter --duration or a smaller --offset"
    )
    assert_one_line_error(result, expected, tmp_path, "q.csv")


def test_retime_tangents_beyond_float32_is_one_line_error(tmp_path: Path):
    src = write(
        tmp_path,
        "c.csv",
        "time,tx,ty,tz,in_tx,in_ty,in_tz,out_tx,out_ty,out_tz,interpolation\n"
        "0,0,0,0,0,0,0,1e30,0,0,CUBICSPLINE\n1,1,0,0,1,0,0,0,0,0,CUBICSPLINE\n",
    )
    result = run("retime", src, "-o", str(tmp_path / "out.glb"), "--speed", "1e10")
    expected = (
        f"{src}: animation 'c': c translation: the CUBICSPLINE tangents of the key at 0.0 s "
        "would be 1e+40 per second, outside the values glTF can store (up to 3.4028235e+38, "
        "float32); expected a lower --speed or a longer --duration"
    )
    assert_one_line_error(result, expected, tmp_path, "c.csv")


def test_csv_time_beyond_float32_is_one_line_error(tmp_path: Path):
    src = write(tmp_path, "t.csv", "time,qx,qy,qz,qw\n0,0,0,0,1\n1e39,0,0,0,1\n")
    result = run("convert", src, "-o", str(tmp_path / "out.glb"))
    expected = (
        f"{src}:3: column 'time': time 1e+39 s is outside the times glTF can store (up to "
        "3.4028235e+38 s, float32); expected a smaller time"
    )
    assert_one_line_error(result, expected, tmp_path, "t.csv")


def test_huge_quaternion_and_axis_components_are_normalized(tmp_path: Path):
    """Components whose squares overflow float64 are rotations like any other."""
    src = write(tmp_path, "q.csv", "time,qx,qy,qz,qw\n0,1e200,0,0,1e200\n1,0,0,1e300,1e300\n")
    out = tmp_path / "q.glb"
    assert run("convert", src, "-o", str(out)).exit_code == 0
    (track,) = read_clips(load_gltf(out))[0].tracks
    s = math.sqrt(0.5)
    np.testing.assert_allclose(track.values, [[s, 0, 0, s], [0, 0, s, s]], atol=1e-7)
    src = write(tmp_path, "a.csv", "time,ax,ay,az,angle\n0,1e200,0,0,90\n")
    (track,) = read_csv(src)[0].tracks
    np.testing.assert_allclose(track.values, [[s, 0, 0, s]], atol=1e-12)


# -- plausible inputs still work ----------------------------------------------------------
def test_a_hundred_turns_between_two_keys_still_densifies(tmp_path: Path):
    src = write(tmp_path, "spin.csv", "time,rx,ry,rz\n0,0,0,0\n4,36000,0,0\n")
    out = tmp_path / "spin.glb"
    result = run("convert", src, "-o", str(out))
    assert result.exit_code == 0, result.output
    assert "added 399 keys" in result.output
    (track,) = read_clips(load_gltf(out))[0].tracks
    assert track.key_count == 401
    steps = np.degrees(quat.angle_between(track.values[1:], track.values[:-1]))
    np.testing.assert_allclose(steps, 90.0, atol=1e-3)  # 400 pieces of 90°: 100 turns kept


def test_densify_up_to_the_file_limit_and_not_beyond(tmp_path: Path):
    """256 steps of 1,022 turns: 1,046,528 added keys fit; one step more does not, and the
    message names the line where the file's budget runs out."""
    rows = "".join(f"{i},{(i % 2) * 368000},0,0\n" for i in range(258))
    src = write(tmp_path, "many.csv", "time,rx,ry,rz\n" + rows)
    result = run("convert", src, "-o", str(tmp_path / "out.glb"))
    expected = (
        f"{src}:259: column 'rx': densifying target 'many' (up to the step from line 258) "
        f"would add 1,050,616 keys; the limit is {PER_FILE}; {NO_DENSIFY}"
    )
    assert_one_line_error(result, expected, tmp_path, "many.csv")
    # One step less fits: see "densify-at-limit" in test_worst_cases_stay_under_1_gb.


def test_densified_keys_float32_cannot_tell_apart_are_one_line_error(tmp_path: Path):
    src = write(tmp_path, "far.csv", "time,rx,ry,rz\n1e30,0,0,0\n1.00001e30,368000,0,0\n")
    result = run("convert", src, "-o", str(tmp_path / "out.glb"))
    expected = (
        f"{src}:3: column 'rx': densifying the step from line 2 into 4,089 pieces puts keys "
        "2.45e+21 s apart, closer than float32 (as glTF stores times) can tell apart near "
        f"1e+30 s; {NO_DENSIFY}"
    )
    assert_one_line_error(result, expected, tmp_path, "far.csv")


def test_densify_angles_refuses_counts_beyond_the_limit():
    with pytest.raises(ValueError, match="more than 4,096 keys per key interval"):
        densify_angles(np.array([0.0, 1.0]), np.array([[0.0, 0, 0], [1e300, 0, 0]]))


def test_densify_angles_is_unchanged_for_small_spins():
    """The vectorized densification gives the keys the per-interval loop gave, bit for bit."""
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.01, 1.0, 40))
    params = np.cumsum(rng.normal(0, 3.0, (40, 3)), axis=0)
    new_t, new_p, added = densify_angles(times, params)
    steps = np.abs(np.diff(params, axis=0)).sum(axis=1)
    pieces = np.where(steps >= math.pi, np.ceil(steps / (math.pi / 2)).astype(int), 1)
    out_t, out_p = [times[:1]], [params[:1]]
    for i, m in enumerate(pieces):
        u = np.arange(1, m + 1, dtype=np.float64) / m
        seg_t = times[i] + u * (times[i + 1] - times[i])
        seg_p = params[i] + u[:, None] * (params[i + 1] - params[i])
        seg_t[-1], seg_p[-1] = times[i + 1], params[i + 1]
        out_t.append(seg_t)
        out_p.append(seg_p)
    np.testing.assert_array_equal(new_t, np.concatenate(out_t))
    np.testing.assert_array_equal(new_p, np.concatenate(out_p))
    assert added == new_t.size - times.size > 0


def test_a_wild_cubicspline_gets_a_bounded_proxy(tmp_path: Path):
    """Tangents of 1e6/s spin the curve wildly: its proxy stops at 4,096 pieces per key
    interval (its error then says how far from the curve it is), and resampling gives a
    bounded, honest result (a warning, no blow-up)."""
    src = write(
        tmp_path,
        "c.csv",
        "time,qx,qy,qz,qw,in_qx,in_qy,in_qz,in_qw,out_qx,out_qy,out_qz,out_qw,interpolation\n"
        "0,0,0,0,1,0,0,0,0,0,0,1e6,0,CUBICSPLINE\n1,0,0,0,1,0,0,-1e6,0,0,0,0,0,CUBICSPLINE\n"
        "2,0,0,0,1,0,0,-1e6,0,0,0,0,0,CUBICSPLINE\n",
    )
    (track,) = read_csv(src)[0].tracks
    proxy = build_proxy(track, "slerp", math.radians(0.1))
    assert 2 * 4 < proxy.times.size <= 2 * limits.MAX_INTERVAL_KEYS + 1
    out = tmp_path / "c.glb"
    result = run("resample", src, "-o", str(out), "--fps", "30")
    assert result.exit_code == 0, result.output
    (resampled,) = read_clips(load_gltf(out))[0].tracks
    assert 61 <= resampled.key_count < 200  # the grid, and midpoints in steps over 179.98°


def test_a_proxy_beyond_its_share_is_an_input_error():
    rng = np.random.default_rng(5)
    times = np.arange(40, dtype=np.float64)
    keys = rng.normal(size=(40, 4))
    keys /= np.linalg.norm(keys, axis=1)[:, None]
    clip = Clip("walk", [Track("Hips", "rotation", times, keys)])
    budget = limits.KeyBudget("walk.glb", 40)
    budget.used = budget.limit - 100  # the file has used nearly all it may generate
    with pytest.raises(InputError) as exc:
        resample_clip(clip, ResampleOptions(method="squad"), budget=budget)
    assert str(exc.value) == (
        "walk.glb: Hips rotation: the dense proxy of its squad curve would need more than 140 "
        "points (from the key interval at 0 s on); the limit is 140 for this channel: its 40 "
        "keys and 100 more, what is left of the 1,048,576 keys this file may generate; use a "
        "larger --tolerance (a proxy within it needs fewer points), or --method slerp"
    )


def test_a_channel_beyond_its_share_gets_what_the_others_left():
    """A wavy channel's squad proxy needs far more points than its share (in proportion to
    its keys) while the smooth channels beside it need few: it runs again with what they
    left, the result is the one an unlimited budget gives (on any threads), and the file's
    limit still holds (one point less and it is an error)."""
    rng = np.random.default_rng(5)
    times = np.arange(40.0)
    wavy = rng.normal(size=(40, 4))
    wavy /= np.linalg.norm(wavy, axis=1)[:, None]
    tracks = [Track("wavy", "rotation", times, wavy)]
    for j in range(6):
        angle = np.radians(5.0) * np.sin(times / 5.0 + j)
        smooth = np.stack([np.sin(angle / 2), 0 * times, 0 * times, np.cos(angle / 2)], axis=1)
        tracks.append(Track(f"smooth{j}", "rotation", times, smooth))
    clip = Clip("a", tracks)
    options = ResampleOptions(method="squad")
    tol = options.tolerance_for("rotation")
    need = [
        build_proxy(t, "squad", tol, max_points=10**7).times.size - t.key_count for t in tracks
    ]
    left = sum(need)
    assert need[0] > 5 * (left * 40 // 280)  # far beyond its share

    def run(left: int, threads: int) -> Clip:
        budget = limits.KeyBudget("a.glb", 280)
        budget.used = budget.limit - left
        return resample_clip(clip, options, threads=threads, budget=budget)[0]

    free, _ = resample_clip(clip, options)
    for threads in (1, 3):
        out = run(left, threads)
        for a, b in zip(out.tracks, free.tracks, strict=True):
            np.testing.assert_array_equal(a.times, b.times)
            np.testing.assert_array_equal(a.values, b.values)
    with pytest.raises(InputError, match="wavy rotation: the dense proxy of its squad curve"):
        run(left - 1, 1)


def test_shares_do_not_depend_on_threads():
    rng = np.random.default_rng(6)
    tracks = []
    for j in range(6):
        keys = rng.normal(size=(30, 4))
        keys /= np.linalg.norm(keys, axis=1)[:, None]
        tracks.append(Track(f"n{j}", "rotation", np.arange(30.0), keys))
    clip = Clip("a", tracks)
    results = []
    for threads in (1, 3):
        budget = limits.KeyBudget("a.glb", 180)
        budget.used = budget.limit - 2000
        with pytest.raises(InputError) as exc:
            resample_clip(clip, ResampleOptions(method="squad"), threads=threads, budget=budget)
        results.append(str(exc.value))
    assert results[0] == results[1]


def test_large_capture_keeps_working():
    """A 70,000-key track (70 s at 1 kHz) upsampled 17 times: more keys than a small file
    may generate, within what this one may (16 per input key)."""
    t = np.arange(70_000) / 1000.0
    angle = np.radians(40.0) * np.sin(t)
    keys = np.stack([np.sin(angle / 2), 0 * t, 0 * t, np.cos(angle / 2)], axis=1)
    clip = Clip("capture", [Track("Hips", "rotation", t, keys)])
    budget = limits.KeyBudget("capture.glb", 70_000)
    out, _ = resample_clip(clip, ResampleOptions(fps=17_000.0), budget=budget)
    made = out.tracks[0].key_count - 70_000
    assert budget.used == made > limits.MAX_GENERATED_KEYS
    assert budget.limit == 1_120_000


# -- peak memory of the worst cases, in a subprocess ---------------------------------------
PEAK_SCRIPT = textwrap.dedent(
    """
    import resource, subprocess, sys
    proc = subprocess.run([sys.executable, "-m", "quatanim", *sys.argv[1:]],
                          capture_output=True, text=True, timeout=300)
    sys.stderr.write(proc.stderr)
    print(proc.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
    """
)


def peak_rss(*args: str) -> tuple[int, int, str]:
    """Run ``quatanim ARGS`` in a child of a fresh process: (exit code, peak RSS in bytes,
    stderr). The extra process level keeps other children of the test run out of the
    measurement (RUSAGE_CHILDREN is the largest child so far)."""
    proc = subprocess.run(
        [sys.executable, "-c", PEAK_SCRIPT, *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
    )
    code, kib = proc.stdout.split()
    return int(code), int(kib) * 1024, proc.stderr


GB = 1 << 30
WORST = {
    "euler-1e9": ("spin.csv", EULER.format("1e9"), ["convert", "{src}", "-o", "{out}.glb"]),
    "euler-1e11": ("spin.csv", EULER.format("1e11"), ["convert", "{src}", "-o", "{out}.glb"]),
    "euler-max": ("spin.csv", EULER.format("1.7e308"), ["convert", "{src}", "-o", "{out}.glb"]),
    "hpr-4e9": (
        "hpr.csv",
        "time,heading,pitch,roll\n0,0,0,0\n1,4e9,0,0\n",
        ["convert", "{src}", "-o", "{out}.glb"],
    ),
    "fps-1e30": (
        "far.csv",
        "time,qx,qy,qz,qw\n0,0,0,0,1\n1e30,0,0,0.7071,0.7071\n",
        ["resample", "{src}", "-o", "{out}.glb", "--fps", "30"],
    ),
    "retime-1e-30": (
        "q.csv",
        "time,qx,qy,qz,qw\n0,0,0,0,1\n1,0,0,0.7071,0.7071\n",
        ["retime", "{src}", "-o", "{out}.glb", "--speed", "1e-30", "--fps", "60"],
    ),
    # Bounded results at the limit: the largest outputs a tiny file can ask for.
    "fps-at-limit": (
        "long.csv",
        "time,qx,qy,qz,qw\n0,0,0,0,1\n34952,0,0,0.7071,0.7071\n",
        ["resample", "{src}", "-o", "{out}.glb", "--fps", "30", "--method", "squad"],
    ),
    "densify-at-limit": (
        "many.csv",
        "time,rx,ry,rz\n" + "".join(f"{i},{(i % 2) * 368000},0,0\n" for i in range(257)),
        ["convert", "{src}", "-o", "{out}.glb"],
    ),
}


@pytest.mark.parametrize("case", list(WORST))
def test_worst_cases_stay_under_1_gb(tmp_path: Path, case: str):
    name, text, args = WORST[case]
    src = write(tmp_path, name, text)
    out = tmp_path / "out"
    code, peak, stderr = peak_rss(*(a.format(src=src, out=out) for a in args))
    assert peak < GB, f"{case}: peak RSS {peak / 2**20:.0f} MiB"
    if case.endswith("at-limit"):
        assert code == 0, stderr
    else:
        assert code == 1
        assert stderr.startswith(f"Error: {src}") and stderr.count("\n") == 1
        assert not (tmp_path / "out.glb").exists()


# -- fuzz: output size against input size --------------------------------------------------
#: Keys a channel of a CSV of n rows can have after convert: 4,096 per key interval, and
#: never more than its rows plus what one file may generate (quatanim.limits).
def convert_bound(rows: int) -> int:
    return min(limits.MAX_INTERVAL_KEYS * (rows - 1) + 1, rows + limits.MAX_GENERATED_KEYS)


GROUPS = {
    "euler": "rx,ry,rz",
    "hpr": "heading,pitch,roll",
    "axis-angle": "ax,ay,az,angle",
    "quaternion": "qx,qy,qz,qw",
}

#: Log-uniform magnitudes from 1e-300 to 1e300 (and zero), either sign.
magnitudes = st.one_of(
    st.just(0.0),
    st.builds(
        lambda e, s: s * 10.0**e,
        st.floats(min_value=-300, max_value=300),
        st.sampled_from([1.0, -1.0]),
    ),
    st.floats(min_value=-720, max_value=720),
)
#: Gaps between key times: log-uniform from 1e-3 s to 1e3 s (real clips), or from 1e-9 s
#: to 1e40 s (huge ranges, float32 collisions and overflow).
gaps = st.one_of(
    st.builds(lambda e: 10.0**e, st.floats(min_value=-3, max_value=3)),
    st.builds(lambda e: 10.0**e, st.floats(min_value=-9, max_value=40)),
)


@st.composite
def tiny_csvs(draw):
    kind = draw(st.sampled_from(list(GROUPS)))
    rows = draw(st.integers(min_value=2, max_value=5))
    width = len(GROUPS[kind].split(","))
    times = np.cumsum([0.0] + [draw(gaps) for _ in range(rows - 1)])
    lines = [f"time,{GROUPS[kind]}"]
    for t in times:
        values = [draw(magnitudes) for _ in range(width)]
        lines.append(",".join([repr(float(t))] + [repr(v) for v in values]))
    return kind, rows, "\n".join(lines) + "\n"


_examples = count()


@settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(
    csv=tiny_csvs(),
    fps=st.one_of(st.none(), st.builds(lambda e: 10.0**e, st.floats(min_value=-3, max_value=4))),
)
def test_tiny_inputs_give_a_clean_error_or_a_bounded_output(tmp_path: Path, csv, fps):
    kind, rows, text = csv
    n = next(_examples)
    src = tmp_path / f"fuzz{n}.csv"
    src.write_text(text)
    out = tmp_path / f"fuzz{n}.glb"
    try:
        if fps is None:
            result = pipeline.convert(str(src), str(out))
            bound = convert_bound(rows)
        else:
            result = pipeline.resample(str(src), str(out), ResampleOptions(fps=fps))
            bound = rows + limits.MAX_GENERATED_KEYS
    except InputError as exc:
        message = str(exc)
        assert message.startswith(f"{src}") and "\n" not in message
        assert not out.exists()
        return
    assert 1 <= result.keys <= bound, (kind, text, fps, result.keys)
    assert out.exists()
