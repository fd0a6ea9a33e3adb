"""The greedy's placements on generated capture clips, pinned: key counts, certified errors
and the bytes of every key time and value, as the kernels gave them before their search was
made faster (decide-mode certification, convex acceptance of pieces: see _kernels.c). Any
change to the placement, however small, shows here."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from quatanim import convert, quat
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
# (clip, options, keys of two joints, largest reported error in degrees, sha256 of the keys)
PINNED = [
    ("noisy 1 kHz", "default", 1869, 0.09999999568112708, "1477d53f20753b2b"),
    ("noisy 1 kHz", "nlerp", 1868, 0.09999999972325908, "099eb43bdd33976a"),
    ("noisy 1 kHz", "0.02", 5810, 0.019999999580261517, "3a01e4d5fe3485f5"),
    ("smooth 1 kHz", "default", 363, 0.09999929084522359, "5bb3fc04c326d89c"),
    ("smooth 1 kHz", "nlerp", 365, 0.09999987869731047, "7330bd203939c8bf"),
    ("smooth 1 kHz", "0.02", 4372, 0.019999999593188388, "b3d9557b3e55a394"),
    ("noisy 120 fps", "default", 1288, 0.09999999621666351, "e583d47fbd228f73"),
    ("noisy 120 fps", "nlerp", 1293, 0.09999999805098234, "dcedf3605c5a09cd"),
    ("noisy 120 fps", "0.02", 2381, 0.019999999036938488, "b458e0e964e8c5ac"),
]


@pytest.mark.parametrize(("clip", "options", "keys", "error", "digest"), PINNED)
def test_capture_placements_are_pinned(clip, options, keys, error, digest):
    count, seed_args = 0, CLIPS[clip]
    worst = 0.0
    h = hashlib.sha256()
    for joint in range(2):
        out, report = resample_track(capture(joint, *seed_args), OPTIONS[options], None)
        h.update(out.times.tobytes())
        h.update(out.values.tobytes())
        count += report.keys_after
        worst = max(worst, report.max_error)
    assert (count, worst, h.hexdigest()[:16]) == (keys, error, digest)
