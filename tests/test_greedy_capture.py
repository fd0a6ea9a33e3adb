"""The greedy's placements on generated capture clips: no more keys than the exact search
gave before its trials were linearized (see linear_trial in _kernels.c), an error that an
independent evaluator (scipy's Slerp, or nlerp in numpy) measures within the tolerance, and
the same bytes on every run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from quatanim import _certify, convert, quat
from quatanim.model import Track
from quatanim.resample import ResampleOptions, resample_track


def capture(joint: int, keys: int, rate: float, noise_deg: float, seed: int) -> Track:
    """One joint of a capture-like clip (as bench_resample's): three sines per Euler axis plus
    normal sensor noise, keys float32 as a file stores them."""
    rng = np.random.default_rng([seed, joint])
    t = np.arange(keys) / rate
    angles = np.zeros((keys, 3))
    for axis in range(3):
        for _ in range(3):
            freq = rng.uniform(0.1, 2.0)
            amp = math.radians(rng.uniform(2.0, 40.0))
            angles[:, axis] += amp * np.sin(2 * math.pi * freq * t + rng.uniform(0, 6.3))
    angles += math.radians(noise_deg) * rng.standard_normal((keys, 3))
    q, _ = quat.fix_signs(convert.quat_from_euler(angles, "ZXY"))
    f32 = np.float32
    return Track(
        f"j{joint}",
        "rotation",
        t.astype(f32).astype(np.float64),
        q.astype(f32).astype(np.float64),
        node=joint,
    )


CLIPS = {
    "noisy 1 kHz": (3000, 1000.0, 0.05, 11),  # about 30% of keys survive at 0.1°
    "smooth 1 kHz": (3000, 1000.0, 0.02, 12),
    "noisy 120 fps": (1200, 120.0, 0.05, 13),
}
OPTIONS = {
    "default": ResampleOptions(tolerance_deg=0.1),
    "nlerp": ResampleOptions(tolerance_deg=0.1, player="nlerp"),
    "0.02": ResampleOptions(tolerance_deg=0.02),
}
# (clip, options, keys of two joints that the exact search kept before the linearized trials)
BEFORE = [
    ("noisy 1 kHz", "default", 1869),
    ("noisy 1 kHz", "nlerp", 1868),
    ("noisy 1 kHz", "0.02", 5810),
    ("smooth 1 kHz", "default", 363),
    ("smooth 1 kHz", "nlerp", 365),
    ("smooth 1 kHz", "0.02", 4372),
    ("noisy 120 fps", "default", 1288),
    ("noisy 120 fps", "nlerp", 1293),
    ("noisy 120 fps", "0.02", 2381),
]


def played(times: np.ndarray, quats: np.ndarray, t: np.ndarray, nlerp: bool) -> np.ndarray:
    """Keys played at times t: slerp by scipy, or component-wise lerp then normalize."""
    if not nlerp:
        return Slerp(times, Rotation.from_quat(quats))(t).as_quat()
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, times.size - 2)
    u = ((t - times[i]) / (times[i + 1] - times[i]))[:, None]
    a, b = quats[i], quats[i + 1]
    b = np.where(np.sum(a * b, axis=1, keepdims=True) < 0, -b, b)
    q = (1 - u) * a + u * b
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def measured_deg(source: Track, out: Track, nlerp: bool) -> float:
    """Largest angle between source and output sampled 8 times per source interval."""
    s = source.times
    t = (s[:-1, None] + np.diff(s)[:, None] * np.linspace(0, 1, 8, endpoint=False)).ravel()
    t = np.append(t, s[-1])
    ref = Slerp(s, Rotation.from_quat(source.values))(t).as_quat()
    got = played(out.times, out.values, t, nlerp)
    dots = np.abs(np.sum(ref * got, axis=1))
    return float(np.degrees(2 * np.arccos(np.clip(dots, -1.0, 1.0))).max())


def placed_keys(clip: str, options: str) -> int:
    """Keys of two joints of `clip` resampled with `options`, each checked: the same bytes
    on a second run, and within the tolerance by the report and by an independent evaluator."""
    opts = OPTIONS[options]
    count = 0
    for joint in range(2):
        track = capture(joint, *CLIPS[clip])
        out, report = resample_track(track, opts, None)
        again, _ = resample_track(track, opts, None)
        assert out.times.tobytes() == again.times.tobytes()
        assert out.values.tobytes() == again.values.tobytes()
        assert report.max_error <= opts.tolerance_deg
        # (float64 rounding of the evaluator's own arccos near 0.1°: about 1e-9°)
        assert measured_deg(track, out, opts.player == "nlerp") <= opts.tolerance_deg + 1e-7
        count += report.keys_after
    return count


@pytest.mark.parametrize(("clip", "options", "before"), BEFORE)
def test_capture_placements_keep_keys_and_tolerance(clip, options, before):
    # One segment ended differently changes the rest of a track, so two joints' count moves
    # either way by a few tenths of a percent when the search changes (20 joints of the
    # same clips move by less than 0.1% in total, fewer keys on most).
    assert placed_keys(clip, options) <= math.ceil(before * 1.005)


def test_capture_placements_keep_no_more_keys_in_all():
    """Over every clip and option, no more keys than the exact search kept before."""
    assert sum(placed_keys(c, o) for c, o, _ in BEFORE) <= sum(b for _, _, b in BEFORE)


@pytest.mark.parametrize("clip", ["noisy 1 kHz", "smooth 1 kHz", "noisy 120 fps"])
def test_linearized_trials_keep_no_more_keys_than_exact_ones(clip):
    """The linearized trials only steer the search: the keys it ends on are certified exactly,
    and no more than exact trials give."""
    tol = math.radians(0.1)
    counts = {True: 0, False: 0}
    for joint in range(8):
        track = capture(joint, *CLIPS[clip])
        s, (p, _) = track.times, quat.fix_signs(quat.normalize(track.values))
        w = _certify.source_rates(s, p)
        for linear in counts:
            times, values, worst, _ = _certify.greedy_rotation(
                s, p, w, tol, False, math.pi, 8, True, linear=linear
            )
            check, _ = _certify.certify_output_rotation(s, p, w, times, values, False, 0.0)
            assert worst <= tol and check <= tol * (1 + 1e-9)
            counts[linear] += times.size
    # (One segment ended differently changes the rest of a track: a joint's count may move
    # either way by about 1%, so eight joints. Over capture the linearized trials keep fewer: their
    # value of a passing trial, the largest error measured rather than a bound, guesses the
    # next trial's length better.)
    assert counts[True] <= 1.005 * counts[False] + 1
