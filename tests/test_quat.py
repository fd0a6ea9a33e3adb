"""Properties of quatanim.quat, with scipy and numpy-quaternion as independent oracles."""

from __future__ import annotations

import numpy as np
import pytest
import quaternion as npq
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from quatanim import quat
from tests.strategies import (
    PROPERTY,
    any_quats,
    assert_same_rotation,
    assert_unit,
    random_unit_quats,
    rotation_distance,
    seeds,
    to_wxyz,
    unit_quats,
    vectors,
)

# --------------------------------------------------------------------------------------------
# shapes and validation
# --------------------------------------------------------------------------------------------


def test_as_quat_array_validates_last_dimension() -> None:
    assert quat.as_quat_array([0, 0, 0, 1]).dtype == np.float64
    with pytest.raises(ValueError, match=r"Expected `q` to have shape \(\.\.\., 4\), got \(3,\)"):
        quat.as_quat_array([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match=r"got \(2, 5\)"):
        quat.multiply(np.zeros((2, 5)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"got \(\)"):
        quat.norm(1.0)


def test_identity_is_read_only() -> None:
    with pytest.raises(ValueError):
        quat.IDENTITY[0] = 1.0


def test_broadcasting_over_leading_dimensions() -> None:
    rng = np.random.default_rng(0)
    p = random_unit_quats(rng, 6).reshape(2, 3, 4)
    q = random_unit_quats(rng, 3)
    out = quat.multiply(p, q)  # (2, 3, 4) with (3, 4)
    assert out.shape == (2, 3, 4)
    for i in range(2):
        for j in range(3):
            np.testing.assert_allclose(out[i, j], quat.multiply(p[i, j], q[j]), atol=1e-15)
    one = quat.multiply(q[0], p)  # (4,) with (2, 3, 4)
    assert one.shape == (2, 3, 4)
    np.testing.assert_allclose(one[1, 2], quat.multiply(q[0], p[1, 2]), atol=1e-15)
    v = rng.normal(size=(5, 1, 3))
    assert quat.rotate_vector(q, v).shape == (5, 3, 3)
    assert quat.slerp(q[0], q[1], np.linspace(0, 1, 7)).shape == (7, 4)
    assert quat.multiply(np.zeros((0, 4)), np.zeros((0, 4))).shape == (0, 4)
    assert quat.multiply(np.zeros((0, 4)), quat.IDENTITY).shape == (0, 4)  # broadcast to 0
    assert quat.slerp(q[0], q[1], np.zeros((2, 0))).shape == (2, 0, 4)
    assert quat.dot(p, q).shape == (2, 3)
    assert quat.norm(p).shape == (2, 3)


def test_large_input_crosses_block_boundaries() -> None:
    # more elements than one internal block, with an uneven tail
    rng = np.random.default_rng(1)
    n = 3 * quat._BLOCK + 17
    p, q = random_unit_quats(rng, n), random_unit_quats(rng, n)
    ref = (Rotation.from_quat(p) * Rotation.from_quat(q)).as_quat()
    assert_same_rotation(quat.multiply(p, q), ref, atol=1e-14)
    v = rng.normal(size=(n, 3))
    np.testing.assert_allclose(quat.rotate_vector(q, v), Rotation.from_quat(q).apply(v), atol=1e-13)


# --------------------------------------------------------------------------------------------
# algebra
# --------------------------------------------------------------------------------------------


def test_product_matches_scipy_and_numpy_quaternion() -> None:
    rng = np.random.default_rng(2)
    p = rng.normal(size=(500, 4))
    q = rng.normal(size=(500, 4))
    ours = quat.multiply(p, q)
    ref = npq.as_float_array(npq.as_quat_array(to_wxyz(p)) * npq.as_quat_array(to_wxyz(q)))
    np.testing.assert_allclose(ours, ref[:, [1, 2, 3, 0]], atol=1e-14)
    pu, qu = quat.normalize(p), quat.normalize(q)
    assert_same_rotation(
        quat.multiply(pu, qu), (Rotation.from_quat(pu) * Rotation.from_quat(qu)).as_quat()
    )


@PROPERTY
@given(unit_quats, unit_quats)
def test_product_preserves_unit_norm(p: np.ndarray, q: np.ndarray) -> None:
    assert_unit(quat.multiply(p, q), atol=1e-14)


@PROPERTY
@given(any_quats, any_quats, any_quats)
def test_product_is_associative(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> None:
    left = quat.multiply(quat.multiply(p, q), r)
    right = quat.multiply(p, quat.multiply(q, r))
    np.testing.assert_allclose(left, right, atol=1e-13)


@PROPERTY
@given(any_quats)
def test_inverse_gives_identity(q: np.ndarray) -> None:
    np.testing.assert_allclose(quat.multiply(q, quat.inverse(q)), quat.IDENTITY, atol=1e-13)
    np.testing.assert_allclose(quat.multiply(quat.inverse(q), q), quat.IDENTITY, atol=1e-13)


@PROPERTY
@given(any_quats, any_quats)
def test_divide_is_right_division(p: np.ndarray, q: np.ndarray) -> None:
    np.testing.assert_allclose(quat.multiply(quat.divide(p, q), q), p, atol=1e-12)


@PROPERTY
@given(unit_quats)
def test_conjugate_is_inverse_for_unit(q: np.ndarray) -> None:
    np.testing.assert_allclose(quat.conjugate(q), quat.inverse(q), atol=1e-15)


def test_normalize_zero_norm_raises_with_indices() -> None:
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0, 0], [1, 0, 0, 0], [0, 1e-13, 0, 0]])
    with pytest.raises(ValueError, match=r"Found zero norm quaternions \(indices \[1, 3\]\)\."):
        quat.normalize(q)
    with pytest.raises(ValueError, match=r"indices \[\(0, 1\)\]"):
        quat.normalize(q[:2].reshape(1, 2, 4))
    with pytest.raises(ValueError, match="non-finite"):
        quat.normalize([np.nan, 0, 0, 1])
    with pytest.raises(ValueError, match="zero norm"):
        quat.inverse([0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(quat.normalize([0, 3.0, 0, 4.0]), [0, 0.6, 0, 0.8], atol=1e-16)


# --------------------------------------------------------------------------------------------
# exp / log / power
# --------------------------------------------------------------------------------------------


@PROPERTY
@given(any_quats)
def test_exp_log_round_trip(q: np.ndarray) -> None:
    np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-13)


def test_exp_log_against_numpy_quaternion() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(300, 4))
    ref_log = npq.as_float_array(np.log(npq.as_quat_array(to_wxyz(q))))[:, [1, 2, 3, 0]]
    np.testing.assert_allclose(quat.log(q), ref_log, atol=1e-13)
    v = rng.normal(size=(300, 4))
    ref_exp = npq.as_float_array(np.exp(npq.as_quat_array(to_wxyz(v))))[:, [1, 2, 3, 0]]
    np.testing.assert_allclose(quat.exp(v), ref_exp, rtol=1e-13, atol=1e-13)


def test_exp_log_small_and_special_values() -> None:
    # tiny vector parts: no 0/0, full relative precision
    for eps in (1e-8, 1e-12, 1e-20, 0.0):
        v = np.array([eps, -2 * eps, 0.5 * eps, 0.0])
        e = quat.exp(v)
        np.testing.assert_allclose(e[:3], v[:3], rtol=1e-15, atol=0)
        assert e[3] == pytest.approx(np.cos(np.linalg.norm(v[:3])), abs=1e-16)
        unit = quat.normalize([eps, 0.0, 0.0, 1.0])
        np.testing.assert_allclose(quat.log(unit)[0], eps, rtol=1e-14, atol=0)
    # a negative real quaternion: log(-1) = (pi, 0, 0, 0) by the documented axis choice
    np.testing.assert_allclose(quat.log([0, 0, 0, -1.0]), [np.pi, 0, 0, 0], atol=1e-16)
    np.testing.assert_allclose(quat.exp(quat.log([0, 0, 0, -2.0])), [0, 0, 0, -2.0], atol=1e-15)


@PROPERTY
@given(unit_quats)
def test_power_half_squared_is_q(q: np.ndarray) -> None:
    h = quat.power(q, 0.5)
    np.testing.assert_allclose(quat.multiply(h, h), q, atol=1e-13)


@PROPERTY
@given(unit_quats, st.floats(min_value=-3.0, max_value=3.0))
def test_power_scales_the_rotation_angle(q: np.ndarray, t: float) -> None:
    # q^t is the rotation by t*theta about the same axis (theta = 2 atan2(|v|, w) in
    # [0, 2 pi]); for v = 0 the axis is undefined, which the log test covers separately
    vn = np.linalg.norm(q[:3])
    assume(vn > 1e-6)
    theta = 2 * np.arctan2(vn, q[3])
    ref = Rotation.from_rotvec(q[:3] / vn * theta * t)
    assert_same_rotation(quat.power(q, t), ref.as_quat(), atol=1e-10)
    np.testing.assert_allclose(quat.power(q, 1.0), q, atol=1e-14)
    np.testing.assert_allclose(quat.power(q, 0.0), quat.IDENTITY, atol=1e-15)


# --------------------------------------------------------------------------------------------
# rotating vectors and angles
# --------------------------------------------------------------------------------------------


@PROPERTY
@given(unit_quats, vectors)
def test_q_and_minus_q_rotate_identically(q: np.ndarray, v: np.ndarray) -> None:
    np.testing.assert_allclose(quat.rotate_vector(q, v), quat.rotate_vector(-q, v), atol=1e-13)


@PROPERTY
@given(unit_quats, vectors)
def test_rotate_vector_matches_sandwich(q: np.ndarray, v: np.ndarray) -> None:
    np.testing.assert_allclose(
        quat.rotate_vector(q, v), quat.rotate_vector_sandwich(q, v), atol=1e-12
    )
    # length is preserved
    assert np.linalg.norm(quat.rotate_vector(q, v)) == pytest.approx(np.linalg.norm(v), abs=1e-12)


@PROPERTY
@given(any_quats, vectors)
def test_sandwich_ignores_the_norm(q: np.ndarray, v: np.ndarray) -> None:
    np.testing.assert_allclose(
        quat.rotate_vector_sandwich(q, v), Rotation.from_quat(q).apply(v), atol=1e-12
    )


def test_rotate_vector_matches_scipy() -> None:
    rng = np.random.default_rng(4)
    q = random_unit_quats(rng, 1000)
    v = rng.normal(size=(1000, 3))
    np.testing.assert_allclose(quat.rotate_vector(q, v), Rotation.from_quat(q).apply(v), atol=1e-13)


@PROPERTY
@given(unit_quats, unit_quats)
def test_angle_between_matches_scipy(p: np.ndarray, q: np.ndarray) -> None:
    ref = (Rotation.from_quat(p).inv() * Rotation.from_quat(q)).magnitude()
    assert quat.angle_between(p, q) == pytest.approx(ref, abs=1e-9)
    assert 0.0 <= quat.angle_between(p, q) <= np.pi
    assert quat.angle_between(p, -q) == pytest.approx(quat.angle_between(p, q), abs=1e-15)


@pytest.mark.parametrize("angle", [1e-9, 1e-12, 3e-15])
def test_angle_between_tiny_angles_where_acos_fails(angle: float) -> None:
    rng = np.random.default_rng(5)
    for q in random_unit_quats(rng, 20):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        step = np.append(np.sin(angle / 2) * axis, np.cos(angle / 2))
        q2 = quat.multiply(q, step)
        got = quat.angle_between(q, q2)
        assert got == pytest.approx(angle, rel=1e-6 if angle >= 1e-12 else 0.2)
        # the textbook 2 acos(|p.q|) cannot resolve it (the dot rounds to 1 or near it)
        naive = 2 * np.arccos(min(1.0, abs(float(q @ q2))))
        assert abs(naive - angle) > 0.5 * angle
    assert quat.angle_between(quat.IDENTITY, quat.IDENTITY) == 0.0


def test_angle_between_validates_and_broadcasts() -> None:
    with pytest.raises(ValueError, match=r"zero norm quaternions \(indices \[1\]\)"):
        quat.angle_between(np.eye(4)[:2], [[0, 0, 0, 1.0], [0, 0, 0, 0]])
    with pytest.raises(ValueError, match="non-finite"):
        quat.angle_between([np.inf, 0, 0, 1.0], quat.IDENTITY)
    rng = np.random.default_rng(8)
    p = random_unit_quats(rng, 12).reshape(3, 4, 4)
    got = quat.angle_between(p, p[0])  # (3, 4, 4) against (4, 4)
    assert got.shape == (3, 4)
    np.testing.assert_allclose(got[0], 0.0, atol=1e-7)
    assert quat.angle_between(2.0 * quat.IDENTITY, [0.0, 0.0, 0.0, -0.5]) == 0.0


def test_angle_between_near_pi_and_at_pi() -> None:
    x180 = np.array([1.0, 0.0, 0.0, 0.0])
    assert quat.angle_between(quat.IDENTITY, x180) == pytest.approx(np.pi, abs=1e-15)
    near = np.array([np.cos(1e-9), 0.0, 0.0, np.sin(1e-9)])  # pi - 2e-9 about x
    assert quat.angle_between(quat.IDENTITY, near) == pytest.approx(np.pi - 2e-9, abs=1e-15)


# --------------------------------------------------------------------------------------------
# fix_signs
# --------------------------------------------------------------------------------------------


def sequential_fix(q: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """The rule written as the obvious loop (test oracle)."""
    out = q.copy()
    if reference is not None and out[0] @ reference < 0:
        out[0] = -out[0]
    for i in range(1, len(out)):
        if out[i] @ out[i - 1] < 0:
            out[i] = -out[i]
    return out


def random_flipped_track(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth track and the same track with random sign flips."""
    steps = rng.normal(scale=0.3, size=(n, 3))
    smooth = Rotation.from_rotvec(np.cumsum(steps, axis=0)).as_quat()
    flips = np.where(rng.random(n) < 0.4, -1.0, 1.0)
    return smooth, smooth * flips[:, None]


@PROPERTY
@given(seeds, st.integers(min_value=1, max_value=60))
def test_fix_signs_properties(seed: int, n: int) -> None:
    rng = np.random.default_rng(seed)
    _, raw = random_flipped_track(rng, n)
    fixed, count = quat.fix_signs(raw)
    # every consecutive dot is >= 0
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) >= 0)
    # no rotation changed: each key is kept or negated exactly
    assert np.all(np.all(fixed == raw, axis=1) | np.all(fixed == -raw, axis=1))
    # the count is the number of negated keys
    assert count == int(np.sum(np.any(fixed != raw, axis=1)))
    # the first key is kept; the result equals the sequential rule
    np.testing.assert_array_equal(fixed[0], raw[0])
    np.testing.assert_array_equal(fixed, sequential_fix(raw))
    # idempotent
    again, count2 = quat.fix_signs(fixed)
    np.testing.assert_array_equal(again, fixed)
    assert count2 == 0


def test_fix_signs_never_forces_w_positive() -> None:
    q = np.array([[0.1, 0.0, 0.0, -0.995], [0.2, 0.0, 0.0, -0.98], [-0.25, 0.0, 0.0, 0.968]])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    fixed, count = quat.fix_signs(q)
    assert fixed[0, 3] < 0 and fixed[1, 3] < 0 and fixed[2, 3] < 0
    assert count == 1
    np.testing.assert_array_equal(fixed[0], q[0])


def test_fix_signs_reference_and_zero_dot() -> None:
    rng = np.random.default_rng(6)
    _, raw = random_flipped_track(rng, 30)
    ref = -raw[0]
    fixed, count = quat.fix_signs(raw, reference=ref)
    np.testing.assert_array_equal(fixed, sequential_fix(raw, ref))
    assert fixed[0] @ ref > 0
    # a consecutive dot of exactly 0 (a 180 degree step) never flips
    x = np.array([1.0, 0.0, 0.0, 0.0])
    w = np.array([0.0, 0.0, 0.0, 1.0])
    track = np.array([w, -w, x, -x, -w, w])  # dots: -1, 0, -1, 0, -1
    fixed, count = quat.fix_signs(track)
    np.testing.assert_array_equal(fixed, sequential_fix(track))
    np.testing.assert_array_equal(fixed, [w, w, x, x, -w, -w])
    assert count == 3
    # hemisphere_signs gives the factors (for tangents of CUBICSPLINE tracks)
    signs = quat.hemisphere_signs(track)
    np.testing.assert_array_equal(track * signs[:, None], fixed)


def test_fix_signs_edge_shapes() -> None:
    fixed, count = quat.fix_signs(np.zeros((0, 4)))
    assert fixed.shape == (0, 4) and count == 0
    fixed, count = quat.fix_signs([[0.0, 0.0, 0.0, -1.0]])
    np.testing.assert_array_equal(fixed, [[0.0, 0.0, 0.0, -1.0]])
    with pytest.raises(ValueError, match=r"\(n, 4\)"):
        quat.fix_signs(np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match="reference"):
        quat.fix_signs(np.zeros((2, 4)), reference=np.zeros((2, 4)))


def test_fix_signs_long_track_is_vectorized_and_exact() -> None:
    rng = np.random.default_rng(7)
    _, raw = random_flipped_track(rng, 200_000)
    fixed, _ = quat.fix_signs(raw)
    np.testing.assert_array_equal(fixed[:2000], sequential_fix(raw[:2000]))
    assert np.all(np.einsum("ij,ij->i", fixed[1:], fixed[:-1]) >= 0)
    assert float(np.max(rotation_distance(fixed, raw))) == 0.0


@pytest.mark.parametrize("tiny", [5.6e-161, 1e-170, 1e-300, 3e-320])
def test_power_and_log_of_a_tiny_vector_part(tiny: float) -> None:
    """|v|^2 in the denormals (found by hypothesis: (0, 0, 5.6e-161, -1) came back 0.04° off)."""
    for w in (1.0, -1.0):
        q = np.array([0.0, 0.0, tiny, w])
        q = q / np.linalg.norm(q)
        np.testing.assert_allclose(quat.power(q, 1.0), q, atol=1e-14)
        np.testing.assert_allclose(quat.exp(quat.log(q)), q, atol=1e-14)
        assert_same_rotation(quat.power(q, 2.0), quat.multiply(q, q), atol=1e-12)
