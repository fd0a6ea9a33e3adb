"""slerp/nlerp (quatanim.quat) and the track samplers (quatanim.interp)."""

from __future__ import annotations

import numpy as np
import pytest
import quaternion as npq
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from quatanim import convert, interp, quat
from tests.strategies import (
    PROPERTY,
    assert_same_rotation,
    assert_unit,
    from_wxyz,
    random_unit_quats,
    seeds,
    to_wxyz,
    unit_quats,
)

# --------------------------------------------------------------------------------------------
# slerp / nlerp
# --------------------------------------------------------------------------------------------


def test_slerp_matches_scipy() -> None:
    rng = np.random.default_rng(0)
    q0 = random_unit_quats(rng, 300)
    q1 = random_unit_quats(rng, 300)  # half of the pairs have a negative dot
    t = rng.uniform(0, 1, size=300)
    ours = quat.slerp(q0, q1, t)
    for i in range(0, 300, 7):
        ref = Slerp([0.0, 1.0], Rotation.from_quat([q0[i], q1[i]]))([t[i]]).as_quat()[0]
        assert_same_rotation(ours[i], ref, atol=1e-13)
    assert_unit(ours, atol=1e-15)


@PROPERTY
@given(unit_quats, unit_quats)
def test_slerp_endpoints_are_exact(q0: np.ndarray, q1: np.ndarray) -> None:
    out = quat.slerp(q0, q1, [0.0, 1.0])
    assert out[0].tobytes() == q0.tobytes()
    s = -1.0 if q0 @ q1 < 0 else 1.0  # the shortest-arc sign
    assert out[1].tobytes() == (s * q1).tobytes()
    long = quat.slerp(q0, q1, [0.0, 1.0], shortest=False)
    assert long[0].tobytes() == q0.tobytes() and long[1].tobytes() == q1.tobytes()


@PROPERTY
@given(unit_quats, unit_quats, st.floats(min_value=0.0, max_value=1.0))
def test_slerp_constant_angular_speed(q0: np.ndarray, q1: np.ndarray, t: float) -> None:
    total = quat.angle_between(q0, q1)
    got = quat.angle_between(q0, quat.slerp(q0, q1, t))
    assert got == pytest.approx(t * total, abs=1e-12)
    # and the remaining angle to q1 is the rest
    assert quat.angle_between(quat.slerp(q0, q1, t), q1) == pytest.approx(
        (1 - t) * total, abs=1e-12
    )


def test_slerp_shortest_path_and_long_path() -> None:
    q0 = quat.IDENTITY
    q1 = -convert.quat_from_axis_angle([0, 0, 1], np.deg2rad(60))  # dot < 0, 60 degrees
    mid = quat.slerp(q0, q1, 0.5)
    assert_same_rotation(mid, convert.quat_from_axis_angle([0, 0, 1], np.deg2rad(30)), atol=1e-15)
    # shortest=False follows the given signs: the 4-D arc to -q1, i.e. the 300 degree way
    long_mid = quat.slerp(q0, q1, 0.5, shortest=False)
    assert_same_rotation(
        long_mid, convert.quat_from_axis_angle([0, 0, 1], np.deg2rad(-150)), atol=1e-15
    )
    # dot == 0 exactly does not flip (180 degree step): the path is the given arc
    q90 = np.array([0.0, 0.0, 1.0, 0.0])
    np.testing.assert_allclose(
        quat.slerp(q0, q90, 0.5), [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-16
    )
    np.testing.assert_allclose(
        quat.slerp(q0, -q90, 0.5), [0, 0, -np.sqrt(0.5), np.sqrt(0.5)], atol=1e-16
    )


@pytest.mark.parametrize("angle", [1e-10, 1e-14, 1e-300, 0.0])
def test_slerp_tiny_angles_are_stable(angle: float) -> None:
    rng = np.random.default_rng(1)
    q0 = random_unit_quats(rng, 50)
    axis = rng.normal(size=(50, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q1 = quat.multiply(q0, convert.quat_from_axis_angle(axis, angle))
    t = np.linspace(0, 1, 11)
    out = quat.slerp(q0[:, None], q1[:, None], t)
    assert np.all(np.isfinite(out))
    assert_unit(out, atol=1e-15)
    # it coincides with normalized lerp to rounding (the chord and arc are the same here)
    np.testing.assert_allclose(out, quat.nlerp(q0[:, None], q1[:, None], t), atol=1e-15)
    if angle >= 1e-10:
        got = quat.angle_between(q0[:, None], out)
        np.testing.assert_allclose(
            got, t * quat.angle_between(q0, q1)[:, None], rtol=1e-4, atol=1e-20
        )


def test_slerp_near_180_degrees() -> None:
    q0 = quat.IDENTITY
    q1 = convert.quat_from_axis_angle([1, 2, 3], np.pi - 1e-9)
    for t in (0.25, 0.5, 0.75):
        expected = convert.quat_from_axis_angle([1, 2, 3], t * (np.pi - 1e-9))
        np.testing.assert_allclose(quat.slerp(q0, q1, t), expected, atol=1e-15)


@PROPERTY
@given(unit_quats, unit_quats, unit_quats, st.floats(min_value=0.0, max_value=1.0))
def test_slerp_left_invariance(p: np.ndarray, q0: np.ndarray, q1: np.ndarray, t: float) -> None:
    pq0, pq1 = quat.multiply(p, q0), quat.multiply(p, q1)
    # on the given arc the identity holds for every input with a unique arc (not antipodal)
    if q0 @ q1 > -1 + 1e-9:
        np.testing.assert_allclose(
            quat.slerp(pq0, pq1, t, shortest=False),
            quat.multiply(p, quat.slerp(q0, q1, t, shortest=False)),
            atol=1e-12,
        )
    # the shortest-arc choice is ill-posed at a 180 degree step (dot ~ 0, rounding decides)
    assume(abs(q0 @ q1) > 1e-9)
    left = quat.slerp(pq0, pq1, t)
    right = quat.multiply(p, quat.slerp(q0, q1, t))
    assert_same_rotation(left, right, atol=1e-12)


@PROPERTY
@given(unit_quats, unit_quats, st.floats(min_value=0.0, max_value=1.0))
def test_nlerp_is_on_the_same_arc(q0: np.ndarray, q1: np.ndarray, t: float) -> None:
    n = quat.nlerp(q0, q1, t)
    assert_unit(n, atol=1e-15)
    # a point of the slerp great circle: some slerp parameter reproduces it
    total = quat.angle_between(q0, q1)
    if total > 1e-6:
        s = quat.angle_between(q0, n) / total
        assert_same_rotation(quat.slerp(q0, q1, s), n, atol=1e-9)
    np.testing.assert_allclose(quat.nlerp(q0, q1, 0.0), q0, atol=1e-15)
    assert_same_rotation(quat.nlerp(q0, q1, 0.5), quat.slerp(q0, q1, 0.5), atol=1e-14)


def test_nlerp_is_not_constant_speed() -> None:
    q1 = convert.quat_from_axis_angle([0, 1, 0], np.deg2rad(120))
    a = quat.angle_between(quat.IDENTITY, quat.nlerp(quat.IDENTITY, q1, 0.25))
    assert abs(np.rad2deg(a) - 30.0) > 1.0  # slerp gives exactly 30 degrees
    with pytest.raises(ValueError, match="zero norm"):
        quat.nlerp(quat.IDENTITY, -quat.IDENTITY, 0.5, shortest=False)


# --------------------------------------------------------------------------------------------
# segment lookup and simple samplers
# --------------------------------------------------------------------------------------------

TIMES = np.array([0.0, 0.5, 1.25, 2.0, 4.0])


def test_segment_index_and_clamping() -> None:
    t = np.array([-1.0, 0.0, 0.25, 0.5, 1.0, 2.0, 3.9, 4.0, 9.0])
    i, u = interp.segment_index(TIMES, t)
    np.testing.assert_array_equal(i, [0, 0, 0, 1, 1, 3, 3, 3, 3])
    np.testing.assert_allclose(u, [0, 0, 0.5, 0, 2 / 3, 0, 0.95, 1, 1], atol=1e-15)
    assert i.dtype == np.intp
    with pytest.raises(ValueError, match="strictly increasing"):
        interp.segment_index([0.0, 1.0, 1.0], [0.5])
    with pytest.raises(ValueError, match="n >= 2"):
        interp.segment_index([0.0], [0.5])


def test_sample_step_and_linear() -> None:
    values = np.arange(15, dtype=float).reshape(5, 3) ** 2
    t = np.array([-1.0, 0.0, 0.49, 0.5, 1.0, 4.0, 5.0])
    np.testing.assert_array_equal(
        interp.sample_step(TIMES, values, t), values[[0, 0, 0, 1, 1, 4, 4]]
    )
    lin = interp.sample_linear(TIMES, values, t)
    np.testing.assert_array_equal(lin[[0, 1]], values[[0, 0]])
    np.testing.assert_array_equal(lin[3], values[1])  # exact at keys
    np.testing.assert_array_equal(lin[[5, 6]], values[[4, 4]])
    np.testing.assert_allclose(lin[2], values[0] + 0.98 * (values[1] - values[0]), atol=1e-13)
    np.testing.assert_allclose(
        lin[4], values[1] + (0.5 / 0.75) * (values[2] - values[1]), atol=1e-12
    )
    # one key: constant
    np.testing.assert_array_equal(
        interp.sample_linear([1.0], [[1.0, 2.0]], [0.0, 5.0]), [[1.0, 2.0], [1.0, 2.0]]
    )


def test_sample_linear_quat_per_segment_shortest_arc() -> None:
    rng = np.random.default_rng(2)
    keys = Rotation.from_rotvec(np.cumsum(rng.normal(scale=0.8, size=(5, 3)), axis=0)).as_quat()
    keys[[1, 3]] *= -1  # raw sign flips, as found in assets
    t = np.linspace(-0.5, 4.5, 101)
    ours = interp.sample_linear_quat(TIMES, keys, t)
    # scipy's Slerp is the shortest path per segment (relative rotation vector)
    ref = Slerp(TIMES, Rotation.from_quat(keys))(np.clip(t, TIMES[0], TIMES[-1])).as_quat()
    assert_same_rotation(ours, ref, atol=1e-13)
    # each segment decides from the raw keys: inside segment i, the arc from keys[i]
    for i in range(4):
        tm = 0.5 * (TIMES[i] + TIMES[i + 1])
        got = interp.sample_linear_quat(TIMES, keys, [tm])[0]
        np.testing.assert_allclose(got, quat.slerp(keys[i], keys[i + 1], 0.5), atol=1e-15)
    # clamped outside, keys reproduced exactly at their times (up to the segment's sign)
    np.testing.assert_array_equal(interp.sample_linear_quat(TIMES, keys, [-3.0])[0], keys[0])
    at_keys = interp.sample_linear_quat(TIMES, keys, TIMES)
    assert_same_rotation(at_keys, keys, atol=0.0)
    assert_same_rotation(interp.sample_linear_quat(TIMES, keys, [7.0]), keys[-1:], atol=0.0)


# --------------------------------------------------------------------------------------------
# CUBICSPLINE
# --------------------------------------------------------------------------------------------


def hermite_reference(times: np.ndarray, values: np.ndarray, t: float) -> np.ndarray:
    """glTF CUBICSPLINE for one sample, written out from the spec (values (n, 3, k))."""
    t = float(np.clip(t, times[0], times[-1]))
    k = max(0, min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2))
    td = times[k + 1] - times[k]
    s = (t - times[k]) / td
    vk, bk = values[k, 1], values[k, 2]
    vk1, ak1 = values[k + 1, 1], values[k + 1, 0]
    return (
        (2 * s**3 - 3 * s**2 + 1) * vk
        + td * (s**3 - 2 * s**2 + s) * bk
        + (-2 * s**3 + 3 * s**2) * vk1
        + td * (s**3 - s**2) * ak1
    )


def test_sample_cubic_matches_independent_hermite() -> None:
    rng = np.random.default_rng(3)
    values = rng.normal(size=(5, 3, 3))
    t = np.linspace(-0.3, 4.3, 77)
    ours = interp.sample_cubic(TIMES, values, t)
    ref = np.array([hermite_reference(TIMES, values, ti) for ti in t])
    np.testing.assert_allclose(ours, ref, atol=1e-13)
    # flat glTF layout (3n, k) is the same
    np.testing.assert_allclose(interp.sample_cubic(TIMES, values.reshape(15, 3), t), ours, atol=0)
    # values at the keys, and the tangent scaling by t_d: the derivative at a key is b_k
    np.testing.assert_allclose(interp.sample_cubic(TIMES, values, TIMES), values[:, 1], atol=1e-14)
    h = 1e-6
    d = (interp.sample_cubic(TIMES, values, [0.5 + h]) - values[1, 1]) / h
    np.testing.assert_allclose(d[0], values[1, 2], rtol=1e-4, atol=1e-4)


def test_sample_cubic_rotation_is_normalized() -> None:
    rng = np.random.default_rng(4)
    keys = random_unit_quats(rng, 5)
    keys, _ = quat.fix_signs(keys)
    values = np.zeros((5, 3, 4))
    values[:, 1] = keys
    values[:, [0, 2]] = rng.normal(scale=0.3, size=(5, 2, 4))
    t = np.linspace(0, 4, 41)
    ours = interp.sample_cubic(TIMES, values, t, normalize_quat=True)
    assert_unit(ours, atol=1e-15)
    raw = np.array([hermite_reference(TIMES, values, ti) for ti in t])
    np.testing.assert_allclose(ours, raw / np.linalg.norm(raw, axis=1, keepdims=True), atol=1e-13)


# --------------------------------------------------------------------------------------------
# squad
# --------------------------------------------------------------------------------------------


def smooth_keys(rng: np.random.Generator, n: int, scale: float = 0.6) -> np.ndarray:
    return convert.quat_from_rotvec(np.cumsum(rng.normal(scale=scale, size=(n, 3)), axis=0))


def npq_squad(times: np.ndarray, keys: np.ndarray, t: np.ndarray) -> np.ndarray:
    """numpy-quaternion's squad, converted x,y,z,w <-> w,x,y,z."""
    r_in = npq.as_quat_array(to_wxyz(keys))
    return from_wxyz(npq.as_float_array(npq.squad(r_in, times, t)))


@pytest.mark.parametrize("spacing", ["even", "uneven"])
def test_squad_matches_numpy_quaternion(spacing: str) -> None:
    rng = np.random.default_rng(5 if spacing == "even" else 6)
    n = 9
    if spacing == "even":
        times = np.arange(n) * 0.5
    else:
        times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.1, 2.0, n - 1))])
    keys, _ = quat.fix_signs(smooth_keys(rng, n))
    # numpy-quaternion uses a phantom segment at and after the last key: sample before it
    t = np.linspace(times[0], times[-1], 400, endpoint=False)
    ours = interp.sample_squad(times, keys, t)
    np.testing.assert_allclose(ours, npq_squad(times, keys, t), atol=1e-13)
    a, b = interp.squad_control_points(times, keys)
    assert a.shape == b.shape == (n - 1, 4)
    np.testing.assert_allclose(a[0], keys[0], atol=1e-15)  # A_0 = R_0 (keys renormalized)
    np.testing.assert_allclose(b[-1], keys[-1], atol=1e-15)  # B_{n-2} = R_{n-1}


@PROPERTY
@given(seeds, st.integers(min_value=2, max_value=8))
def test_squad_passes_through_every_key(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.05, 3.0, n - 1))])
    keys = smooth_keys(rng, n, scale=1.0) * np.where(rng.random(n) < 0.5, -1, 1)[:, None]
    out = interp.sample_squad(times, keys, times)
    assert_same_rotation(out, keys, atol=1e-14)
    # clamped outside the key range
    assert_same_rotation(
        interp.sample_squad(times, keys, [times[0] - 1, times[-1] + 1]), keys[[0, -1]], atol=1e-14
    )


def angular_velocity(f, t: float, h: float, side: int) -> np.ndarray:
    """World-frame angular velocity by a one-sided difference: rotvec(q(b) q(a)^-1)/(b - a)."""
    a, b = (t - h, t) if side < 0 else (t, t + h)
    qa, qb = f(a), f(b)
    return convert.rotvec_from_quat(quat.multiply(qb, quat.conjugate(qa))) / (b - a)


@pytest.mark.parametrize("seed", [7, 8])
def test_squad_angular_velocity_is_continuous_at_keys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 7
    times = np.concatenate([[0.0], np.cumsum(rng.uniform(0.3, 2.0, n - 1))])  # uneven
    keys = smooth_keys(rng, n)

    def squad(t: float) -> np.ndarray:
        return interp.sample_squad(times, keys, [t])[0]

    def linear(t: float) -> np.ndarray:
        return interp.sample_linear_quat(times, keys, [t])[0]

    h = 1e-6
    for k in range(1, n - 1):
        left = angular_velocity(squad, times[k], h, -1)
        right = angular_velocity(squad, times[k], h, +1)
        assert np.linalg.norm(left - right) < 1e-4 * max(1.0, float(np.linalg.norm(left)))
        # piecewise slerp jumps there
        jump = np.linalg.norm(
            angular_velocity(linear, times[k], h, -1) - angular_velocity(linear, times[k], h, +1)
        )
        assert jump > 1e-2


def test_squad_two_keys_is_slerp() -> None:
    rng = np.random.default_rng(9)
    keys = random_unit_quats(rng, 2)
    keys, _ = quat.fix_signs(keys)
    t = np.linspace(1.0, 3.0, 33)
    np.testing.assert_allclose(
        interp.sample_squad([1.0, 3.0], keys, t),
        quat.slerp(keys[0], keys[1], (t - 1.0) / 2.0),
        atol=1e-15,
    )
    # one key: constant
    np.testing.assert_array_equal(interp.sample_squad([0.0], keys[:1], [5.0]), keys[:1])


# --------------------------------------------------------------------------------------------
# dispatcher and angular speed
# --------------------------------------------------------------------------------------------


def test_sample_track_dispatch() -> None:
    rng = np.random.default_rng(10)
    keys = random_unit_quats(rng, 5)
    t = np.linspace(-1, 5, 25)
    np.testing.assert_array_equal(
        interp.sample_track(TIMES, keys, "LINEAR", t, path="rotation"),
        interp.sample_linear_quat(TIMES, keys, t),
    )
    np.testing.assert_array_equal(
        interp.sample_track(TIMES, keys, "LINEAR", t, path="translation"),
        interp.sample_linear(TIMES, keys, t),
    )
    np.testing.assert_array_equal(
        interp.sample_track(TIMES, keys, "STEP", t, path="rotation"),
        interp.sample_step(TIMES, keys, t),
    )
    cubic = np.stack([np.zeros_like(keys), keys, np.zeros_like(keys)], axis=1)
    rot = interp.sample_track(TIMES, cubic, "CUBICSPLINE", t, path="rotation")
    assert_unit(rot, atol=1e-15)
    scale = interp.sample_track(TIMES, cubic.reshape(15, 4), "CUBICSPLINE", t, path="scale")
    np.testing.assert_allclose(scale, interp.sample_cubic(TIMES, cubic, t), atol=0)
    one = interp.sample_track([2.0], keys[:1], "LINEAR", t, path="rotation")
    assert one.shape == (25, 4) and np.all(one == keys[0])
    with pytest.raises(ValueError, match="unknown interpolation"):
        interp.sample_track(TIMES, keys, "SQUAD", t, path="rotation")


def test_angular_speed() -> None:
    axis = np.array([0.0, 0.6, 0.8])
    angles = np.array([0.0, 0.3, 1.0, 1.1, 3.0])  # radians about the same axis
    keys = convert.quat_from_axis_angle(axis, angles)
    keys[2] *= -1  # the sign does not matter
    speed = interp.angular_speed(TIMES, keys)
    np.testing.assert_allclose(speed, np.diff(angles) / np.diff(TIMES), atol=1e-14)
    rots = Rotation.from_quat(keys)
    ref = (rots[:-1].inv() * rots[1:]).magnitude() / np.diff(TIMES)
    np.testing.assert_allclose(speed, ref, atol=1e-12)
