"""The C extension behind the certificate: its entry points agree with the numpy layer, check
their arguments instead of reading out of bounds, and give the same result on any thread."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quatanim import _certify, _kernels, quat
from quatanim.model import Clip, Track
from quatanim.resample import ResampleOptions, resample_clip

from .strategies import PROPERTY


@st.composite
def raw_tracks(draw):
    """Keys of any length with sign flips, exact 180° steps (dot 0) and repeats."""
    n = draw(st.integers(1, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q = rng.normal(size=(n, 4)) * rng.uniform(0.2, 3.0, size=(n, 1))
    for i in range(1, n):
        kind = rng.integers(0, 4)
        if kind == 0:
            q[i] = -q[i - 1]  # a flip
        elif kind == 1:  # a 180° rotation step, dot exactly 0 even after normalizing
            axes = rng.permutation(4)[:2]
            q[i - 1] = np.eye(4)[axes[0]] * rng.uniform(0.5, 2.0) * rng.choice([-1, 1])
            q[i] = np.eye(4)[axes[1]] * rng.uniform(0.5, 2.0)
    return q


@PROPERTY
@given(raw_tracks())
def test_prepare_rotation_matches_normalize_and_fix_signs(q):
    prepared = _certify.prepare_rotation(q)
    assert prepared is not None
    out, flips, deviation = prepared
    expected, expected_flips = quat.fix_signs(quat.normalize(q))
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-15)
    assert flips == expected_flips
    assert deviation == pytest.approx(np.abs(quat.norm(q) - 1).max(), rel=1e-14, abs=1e-15)


@pytest.mark.parametrize("bad", [0.0, math.nan, math.inf])
def test_prepare_rotation_refuses_zero_and_non_finite_keys(bad):
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, bad]])
    assert _certify.prepare_rotation(q) is None
    with pytest.raises(ValueError):
        quat.normalize(q)  # the message resample reports


def _ramp(n: int = 12) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    s = np.linspace(0.0, 1.0, n).astype(np.float32).astype(np.float64)  # as glTF stores it
    p = Rotation.from_rotvec(np.outer(np.linspace(0, 2.0, n) ** 2, [0.3, 0.4, 0.866])).as_quat()
    p, _ = quat.fix_signs(p)
    return s, p, _certify.source_rates(s, p)


def test_source_rates_are_the_segment_rotation_vectors():
    s, p, w = _ramp()
    expected = (Rotation.from_quat(p[1:]) * Rotation.from_quat(p[:-1]).inv()).as_rotvec()
    np.testing.assert_allclose(w, expected / np.diff(s)[:, None], atol=1e-12)


def test_non_contiguous_and_float32_inputs_give_the_same_placement():
    s, p, w = _ramp()
    base = _certify.greedy_rotation(s, p, w, 1e-3, False, 3.0, 14, True)
    wide = np.zeros((len(p), 8))
    wide[:, ::2] = p  # a strided view
    other = _certify.greedy_rotation(
        s.astype(np.float32), wide[:, ::2], w, 1e-3, False, 3.0, 14, True
    )
    np.testing.assert_array_equal(base[0], other[0])
    np.testing.assert_array_equal(base[1], other[1])


def test_bad_sizes_raise_instead_of_reading_out_of_bounds():
    s, p, w = _ramp()
    table = np.zeros(181)
    with pytest.raises(ValueError, match="inconsistent sizes"):
        _kernels.greedy(0, s, p[:-1], w, 4, 1e-3, False, 3.0, 14, True, 0, table)
    with pytest.raises(ValueError, match="inconsistent sizes"):
        _kernels.greedy(0, s, p, w[:-1], 4, 1e-3, False, 3.0, 14, True, 0, table)
    with pytest.raises(ValueError, match="bad kind or width"):
        _kernels.greedy(0, s, p, w, 3, 1e-3, False, 3.0, 14, True, 0, table)
    with pytest.raises(ValueError, match="nlerp_table"):
        _kernels.greedy(0, s, p, w, 4, 1e-3, True, 3.0, 14, True, 0, np.zeros(10))
    with pytest.raises(ValueError, match="inconsistent sizes"):
        _kernels.source_rates(s, p, np.empty((len(s), 3)))
    with pytest.raises(ValueError, match="inconsistent sizes"):
        _kernels.certify_output(0, s, p, w, 4, s[:3], p[:2], False, 0.0, 0, table)
    with pytest.raises(ValueError, match="float64"):
        _kernels.source_rates(s, p, bytearray(7))
    with pytest.raises(ValueError, match="inconsistent sizes"):
        _kernels.prepare_rotation(p, np.empty((3, 4)))


def test_results_do_not_depend_on_threads():
    rng = np.random.default_rng(3)
    times = np.arange(400) / 60.0
    tracks = [
        Track(
            f"j{i}",
            "rotation",
            times,
            Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (400, 3)), axis=0)).as_quat(),
        )
        for i in range(6)
    ]
    clip = Clip("c", tracks)
    one, rows_one = resample_clip(clip, ResampleOptions(tolerance_deg=0.05), threads=1)
    two, rows_two = resample_clip(clip, ResampleOptions(tolerance_deg=0.05), threads=2)
    for a, b in zip(one.tracks, two.tracks, strict=True):
        np.testing.assert_array_equal(a.times, b.times)
        np.testing.assert_array_equal(a.values, b.values)
    assert [r.as_dict() for r in rows_one] == [r.as_dict() for r in rows_two]


def _certified_and_measured(
    s: np.ndarray, p: np.ndarray, times: np.ndarray, out: np.ndarray, slack: float, samples: int
) -> tuple[float, float]:
    """The certified bound (rad) of the slerp output (times, out) against the slerp source
    (s, p), with the report's `slack`, and the error scipy measures at `samples` times."""
    bound, _ = _certify.certify_output_rotation(
        s, p, _certify.source_rates(s, p), times, out, False, slack
    )
    t = np.linspace(s[0], times[-1], samples)
    ref = Slerp(s, Rotation.from_quat(p))(t)
    got = Slerp(times, Rotation.from_quat(out))(t)
    return bound, float((ref.inv() * got).magnitude().max())


def test_tight_report_bounds_terminate_and_bound_the_error():
    """Branch and bound with no slack at all on a fast, jerky track: it must stop (a budget
    per piece) and still bound the error measured densely, to within a hair."""
    rng = np.random.default_rng(11)
    s = (np.arange(40) / 30.0).astype(np.float32).astype(np.float64)
    p, _ = quat.fix_signs(Rotation.from_rotvec(rng.normal(0, 1.2, (40, 3))).as_quat())
    times = s[::4].copy()
    out = quat.normalize(p[::4].astype(np.float32).astype(np.float64))
    for slack in (0.0, 1e-9, math.radians(1e-4)):
        bound, measured = _certified_and_measured(s, p, times, out, slack, 20001)
        assert measured <= bound + 1e-9
        assert bound <= measured + max(slack, 1e-6) + 1e-3 * measured


@PROPERTY
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from([0.5, 1.0, 2.0]),
    st.integers(1, 3),
    st.sampled_from([0.0, 1e-6, 1e-3, 0.05]),
)
def test_convex_bound_holds_on_fast_pieces(seed: int, step: float, stride: int, slack: float):
    """The convex bound max(e0, e1, (e0 + e1) / 2 + 0.375 |w x Omega| L^2) that ends branch
    and bound early (and, where the error changes along a piece, is its larger end itself)
    never falls below the error measured densely by scipy. Sources turn fast (steps of
    `step` rad) and the output keys sit up to 0.3 rad off them, so that the error often
    peaks inside a piece, above both its ends; the report's slack from none to 3 deg."""
    rng = np.random.default_rng(seed)
    n = 16
    s = np.cumsum(rng.uniform(0.05, 0.5, n)).astype(np.float32).astype(np.float64)
    steps = Rotation.from_rotvec(rng.normal(0, step / math.sqrt(3), (n, 3)))
    rotations = [steps[0]]
    for i in range(1, n):
        rotations.append(rotations[-1] * steps[i])
    p, _ = quat.fix_signs(Rotation.concatenate(rotations).as_quat())
    times = s[::stride].copy()
    if times[-1] != s[-1]:
        times = np.append(times, s[-1])
    keys = Slerp(s, Rotation.from_quat(p))(times) * Rotation.from_rotvec(
        rng.normal(0, 0.3 / math.sqrt(3), (len(times), 3))
    )
    out, _ = quat.fix_signs(quat.normalize(keys.as_quat().astype(np.float32).astype(np.float64)))
    bound, measured = _certified_and_measured(s, p, times, out, slack, 40001)
    assert measured <= bound + 1e-9
    # Tight too, where branch and bound can finish: with some slack (with none, the budget
    # of evaluations per piece ends it), and away from errors near 180° (the convex bound
    # needs the error below 3 rad along the piece).
    if slack > 0 and measured < 2.5:
        assert bound <= measured + slack + 1e-6 + 1e-3 * measured


def _curved_tracks():
    rng = np.random.default_rng(5)
    times = np.cumsum(rng.uniform(0.01, 0.3, 25))
    q, _ = quat.fix_signs(Rotation.from_rotvec(rng.normal(0, 1.0, (25, 3))).as_quat())
    tangents = rng.normal(0, 2.0, (25, 2, 4))
    cubic = np.stack([tangents[:, 0], q, tangents[:, 1]], axis=1)
    moves = np.cumsum(rng.normal(0, 1.0, (25, 3)), axis=0)
    return [
        (Track("n", "rotation", times, cubic, interpolation="CUBICSPLINE"), "slerp"),
        (Track("n", "rotation", times, q), "squad"),
        (Track("n", "translation", times, moves), "squad"),
    ]


@pytest.mark.parametrize("case", range(3), ids=["cubic-rotation", "squad", "hermite-vector"])
def test_dense_proxy_lies_on_the_curve_and_its_chords_stay_within_its_error(case):
    from quatanim.resample import build_proxy, source_sampler

    track, method = _curved_tracks()[case]
    tol = math.radians(0.1) if track.path == "rotation" else 1e-4
    proxy = build_proxy(track, method, tol)
    sample = source_sampler(track, method)  # the numpy evaluators, independent of the C
    t = np.sort(np.random.default_rng(1).uniform(track.times[0], track.times[-1], 50000))
    if track.path == "rotation":
        on_curve = quat.angle_between(sample(proxy.times), proxy.values)
        chords = interp_linear_rotation(proxy.times, proxy.values, t)
        miss = quat.angle_between(chords, sample(t))
    else:
        on_curve = np.linalg.norm(sample(proxy.times) - proxy.values, axis=1)
        chords = np.stack([np.interp(t, proxy.times, proxy.values[:, c]) for c in range(3)], axis=1)
        miss = np.linalg.norm(chords - sample(t), axis=1)
    assert on_curve.max() <= 1e-9
    assert np.all(np.diff(proxy.times) > 0)
    np.testing.assert_array_equal(proxy.times, proxy.times.astype(np.float32))
    assert 0 < proxy.error <= 0.05 * tol  # PROXY_SHARE of the tolerance
    assert miss.max() <= proxy.error


def interp_linear_rotation(times: np.ndarray, quats: np.ndarray, t: np.ndarray) -> np.ndarray:
    return Slerp(times, Rotation.from_quat(quats))(t).as_quat()


_PAST_THE_END = """
import numpy as np
from scipy.spatial.transform import Rotation
from quatanim import _certify, quat
rng = np.random.default_rng(3)
s = np.linspace(0.0, 1.0, 12)
p, _ = quat.fix_signs(Rotation.from_rotvec(rng.normal(0, 0.4, (12, 3))).as_quat())
w = _certify.source_rates(s, p)
for slack in (0.0, 1e-6):
    for times in (np.array([0.0, 0.5, 1.25]), np.array([0.0, 0.95, 1.5, 2.0])):
        out = np.vstack([p[0], p[6], p[-1], p[-1]])[: len(times)]
        out = quat.normalize(out.astype(np.float32).astype(np.float64))
        bound, where = _certify.certify_output_rotation(s, p, w, times, out, False, slack)
        print(bound, where)
"""


def test_output_segments_past_the_source_end_terminate():
    """An output key later than the source's last key (a player's frame rounding, a
    retime's grid) meets a source that holds its end value: every certificate loop steps
    past the last source key once, instead of meeting it again for ever."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", _PAST_THE_END], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    bounds = [float(line.split()[0]) for line in done.stdout.split("\n") if line]
    assert len(bounds) == 4 and all(math.isfinite(b) for b in bounds)


@PROPERTY
@given(st.integers(0, 2**32 - 1), st.integers(2, 30))
def test_compiled_slerp_samples_as_interp_does(seed: int, n: int):
    """`_certify.sample_slerp` (what the posed certificate samples with) against
    `interp.sample_linear_quat`, the glTF sampler: keys off unit length, sign flips and
    opposite keys, times before, between, at and after the keys, NaN; equal to rounding,
    and the keys themselves exactly at key times."""
    from quatanim import interp

    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 1.0, n))
    keys = rng.normal(size=(n, 4))
    if seed % 2:
        keys = quat.normalize(keys)
    if n > 2 and seed % 3 == 0:
        keys[2] = -keys[1]  # opposite: the same rotation, a dot below zero
    at = np.concatenate([rng.uniform(times[0] - 1, times[-1] + 1, 64), times, [np.nan]])
    want = interp.sample_linear_quat(times, keys, at)
    got = _certify.sample_slerp(times, keys, at)
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got[:-1], want[:-1], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got[64:-1], want[64:-1])  # at the keys: the keys


@PROPERTY
@given(st.integers(0, 2**32 - 1), st.integers(2, 30), st.sampled_from([1, 3, 4]))
def test_compiled_lerp_samples_as_interp_does(seed: int, n: int, width: int):
    """`_certify.sample_lerp` (translations and scales in the posed certificate) against
    `interp.sample_linear`, the glTF sampler: times before, between, at and after the keys,
    NaN; the same values, the keys themselves at key times."""
    from quatanim import interp

    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.01, 1.0, n))
    values = rng.normal(scale=10.0, size=(n, width))
    at = np.concatenate([rng.uniform(times[0] - 1, times[-1] + 1, 64), times, [np.nan]])
    want = interp.sample_linear(times, values, at)
    got = _certify.sample_lerp(times, values, at)
    assert got.shape == want.shape
    assert np.array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_array_equal(got[:-1], want[:-1])
    for bad in ([0.0, 1.0, 1.0], [0.0, np.nan, 2.0], [0.0, 2.0, 1.0]):
        with pytest.raises(ValueError, match="strictly increasing"):
            _certify.sample_lerp(np.array(bad), np.ones((3, width)), np.array([0.5]))


def test_compiled_slerp_rejects_what_interp_rejects():
    keys = quat.normalize(np.ones((3, 4)))
    for times in ([0.0, 1.0, 1.0], [0.0, np.nan, 2.0], [0.0, 2.0, 1.0]):
        with pytest.raises(ValueError, match="strictly increasing"):
            _certify.sample_slerp(np.array(times), keys, np.array([0.5]))
