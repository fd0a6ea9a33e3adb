"""The worked examples of D. Marini's lecture "Rotazioni e quaternioni" (seed text).

Every expected value here is either printed in the lecture or computed in the test from the
lecture's own formulas (written out independently of quatanim).  Quaternions in the lecture are
written ``(s, v)`` (scalar first); quatanim stores ``(x, y, z, w)``, hence the helper ``sv``.
"""

from __future__ import annotations

import numpy as np
import pytest

from quatanim import convert, quat
from tests.strategies import assert_same_rotation, rx, ry, rz


def sv(s: float, v: tuple[float, float, float]) -> np.ndarray:
    """The lecture's ``(s, v)`` as quatanim's x, y, z, w array."""
    return np.array([v[0], v[1], v[2], s], dtype=np.float64)


def lecture_product(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The lecture's ``q q' = (s s' - v.v', v x v' + s v' + s' v)``, written out."""
    s, v = p[3], p[:3]
    s2, v2 = q[3], q[:3]
    return sv(s * s2 - v @ v2, tuple(np.cross(v, v2) + s * v2 + s2 * v))


# --------------------------------------------------------------------------------------------
# quaternion algebra
# --------------------------------------------------------------------------------------------

# The lecture's non-commutativity example.  Its two lines read
#   q1 q2 = (2 - 0, <0,1,0> + 2<1,0,0> + <0,0,1>) = (2, <2,1,1>)
#   q1 q2 = (2 - 0, 2<1,0,0> + <0,1,0> + <0,0,-1>) = (2, <2,1,-1>)
# (the second is q2 q1; the slide repeats the label).  Matching the terms v x v', s v', s' v
# gives q1 = (1, <1,0,0>) = 1 + i and q2 = (2, <0,1,0>) = 2 + j:
# v x v' = i x j = k = <0,0,1>, s v' = <0,1,0>, s' v = 2<1,0,0>, s s' = 2, v.v' = 0.
Q1 = sv(1.0, (1.0, 0.0, 0.0))
Q2 = sv(2.0, (0.0, 1.0, 0.0))


def test_non_commutativity_lecture_numbers() -> None:
    q1q2 = quat.multiply(Q1, Q2)
    q2q1 = quat.multiply(Q2, Q1)
    np.testing.assert_array_equal(q1q2, sv(2.0, (2.0, 1.0, 1.0)))
    np.testing.assert_array_equal(q2q1, sv(2.0, (2.0, 1.0, -1.0)))
    assert not np.array_equal(q1q2, q2q1)
    # and both agree with the lecture's product formula
    np.testing.assert_array_equal(q1q2, lecture_product(Q1, Q2))
    np.testing.assert_array_equal(q2q1, lecture_product(Q2, Q1))


def test_basis_rules_i2_j2_k2_ijk() -> None:
    i, j, k = sv(0, (1, 0, 0)), sv(0, (0, 1, 0)), sv(0, (0, 0, 1))
    minus_one = sv(-1.0, (0, 0, 0))
    for e in (i, j, k):
        np.testing.assert_array_equal(quat.multiply(e, e), minus_one)
    np.testing.assert_array_equal(quat.multiply(quat.multiply(i, j), k), minus_one)
    np.testing.assert_array_equal(quat.multiply(i, j), k)  # ij = k
    np.testing.assert_array_equal(quat.multiply(j, i), -k)  # ji = -k


def test_product_matches_lecture_formula_random() -> None:
    rng = np.random.default_rng(11)
    p = rng.normal(size=(200, 4))
    q = rng.normal(size=(200, 4))
    ours = quat.multiply(p, q)
    ref = np.array([lecture_product(a, b) for a, b in zip(p, q, strict=True)])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-14)


def test_sum_is_componentwise_and_product_distributes() -> None:
    # q + q' = (s + s', v + v'): plain array addition; the product must distribute over it
    total = Q1 + Q2
    np.testing.assert_array_equal(total, sv(3.0, (1.0, 1.0, 0.0)))
    p = sv(0.5, (-1.0, 2.0, 0.25))
    np.testing.assert_allclose(
        quat.multiply(p, total), quat.multiply(p, Q1) + quat.multiply(p, Q2), atol=1e-15
    )


def test_identity_and_negation() -> None:
    a = sv(0.3, (1.0, -2.0, 0.5))
    one = sv(1.0, (0, 0, 0))
    np.testing.assert_array_equal(quat.multiply(a, one), a)  # (a, v)(1, 0) = (a, v)
    np.testing.assert_array_equal(quat.multiply(one, a), a)  # (1, 0)(a, v) = (a, v)
    np.testing.assert_array_equal(quat.IDENTITY, one)
    np.testing.assert_array_equal(quat.negate(a), sv(-0.3, (-1.0, 2.0, -0.5)))


def test_conjugate_and_norm() -> None:
    # q = (s, v), q* = (s, -v), q q* = (s s + v.v, 0) = |q|^2
    np.testing.assert_array_equal(quat.conjugate(Q1), sv(1.0, (-1.0, 0.0, 0.0)))
    np.testing.assert_array_equal(quat.multiply(Q1, quat.conjugate(Q1)), sv(2.0, (0, 0, 0)))
    np.testing.assert_array_equal(quat.multiply(Q2, quat.conjugate(Q2)), sv(5.0, (0, 0, 0)))
    assert quat.norm(Q1) == pytest.approx(np.sqrt(2.0), abs=1e-15)
    assert quat.norm(Q2) == pytest.approx(np.sqrt(5.0), abs=1e-15)


def test_inverse_lecture_formula() -> None:
    # q^-1 = (a/(a^2 + |v|^2), -v/(a^2 + |v|^2)); q q^-1 = q^-1 q = 1
    np.testing.assert_allclose(quat.inverse(Q1), sv(0.5, (-0.5, 0.0, 0.0)), atol=1e-16)
    np.testing.assert_allclose(quat.inverse(Q2), sv(0.4, (0.0, -0.2, 0.0)), atol=1e-16)
    for q in (Q1, Q2, sv(-0.7, (0.1, 3.0, -2.0))):
        np.testing.assert_allclose(quat.multiply(q, quat.inverse(q)), quat.IDENTITY, atol=1e-15)
        np.testing.assert_allclose(quat.multiply(quat.inverse(q), q), quat.IDENTITY, atol=1e-15)


def test_quotient_lecture_formula() -> None:
    # q1/q2 = q1 q2^-1 = (1 + i)(2 - j)/5 = (2 + 2i - j - ij)/5 = (2 + 2i - j - k)/5
    expected = sv(0.4, (0.4, -0.2, -0.2))
    np.testing.assert_allclose(quat.divide(Q1, Q2), expected, atol=1e-16)
    # right division: (q1/q2) q2 = q1
    np.testing.assert_allclose(quat.multiply(quat.divide(Q1, Q2), Q2), Q1, atol=1e-15)


def test_unit_quaternion_is_cos_sin_form() -> None:
    # If |q| = 1 then q = (cos t, sin t n) with n unit: here t = theta/2 for rotations.
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        theta = rng.uniform(0, 2 * np.pi)
        q = convert.quat_from_axis_angle(n, theta)
        np.testing.assert_allclose(
            q, sv(np.cos(theta / 2), tuple(np.sin(theta / 2) * n)), atol=1e-15
        )
        assert quat.norm(q) == pytest.approx(1.0, abs=1e-15)


# --------------------------------------------------------------------------------------------
# rotations
# --------------------------------------------------------------------------------------------


def rodrigues(n: np.ndarray, theta: float, r: np.ndarray) -> np.ndarray:
    """The lecture's Rodrigues formula: cos(t) r + (1 - cos t) n (n.r) + sin(t) n x r."""
    return np.cos(theta) * r + (1 - np.cos(theta)) * n * (n @ r) + np.sin(theta) * np.cross(n, r)


def lecture_rq(q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The lecture's explicit R_q(p) = (0, (s^2 - v.v) r + 2 v (v.r) + 2 s (v x r))."""
    s, v = q[3], q[:3]
    return (s * s - v @ v) * r + 2 * v * (v @ r) + 2 * s * np.cross(v, r)


def test_rodrigues_agrees_with_sandwich_and_expanded_formula() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        theta = rng.uniform(-np.pi, np.pi)
        r = rng.normal(size=3) * 3
        # q = (cos theta/2, sin theta/2 n), built by hand
        q = sv(np.cos(theta / 2), tuple(np.sin(theta / 2) * n))
        expected = rodrigues(n, theta, r)
        # q (0, r) q^-1, literally with the lecture's product
        p = lecture_product(lecture_product(q, sv(0.0, tuple(r))), quat.inverse(q))
        assert abs(p[3]) < 1e-14
        np.testing.assert_allclose(p[:3], expected, atol=1e-13)
        np.testing.assert_allclose(lecture_rq(q, r), expected, atol=1e-13)
        np.testing.assert_allclose(quat.rotate_vector(q, r), expected, atol=1e-13)
        np.testing.assert_allclose(quat.rotate_vector_sandwich(q, r), expected, atol=1e-13)
        np.testing.assert_allclose(convert.matrix_from_quat(q) @ r, expected, atol=1e-13)


def test_rq_with_theta_not_halved_doubles_the_angle() -> None:
    # The lecture: with q = (cos t, sin t n) the operator rotates by 2t ("up to the factor 2").
    n = np.array([1.0, 2.0, 2.0]) / 3.0
    r = np.array([0.3, -1.0, 2.0])
    t = 0.4
    q = sv(np.cos(t), tuple(np.sin(t) * n))
    np.testing.assert_allclose(quat.rotate_vector(q, r), rodrigues(n, 2 * t, r), atol=1e-14)


def test_twist_example_180_degrees() -> None:
    # R(pi, 0, 0) -> (cos(pi/2), sin(pi/2)(1, 0, 0)) = (0, (1, 0, 0))
    qx = convert.quat_from_axis_angle([1.0, 0.0, 0.0], np.pi)
    np.testing.assert_allclose(qx, sv(0.0, (1.0, 0.0, 0.0)), atol=1e-16)
    # R(0, pi, pi) -> (0, (0, 1, 0)) (0, (0, 0, 1)) = (0, (1, 0, 0)): the same final rotation
    prod = quat.multiply(sv(0.0, (0, 1, 0)), sv(0.0, (0, 0, 1)))
    np.testing.assert_array_equal(prod, sv(0.0, (1.0, 0.0, 0.0)))
    qy = convert.quat_from_axis_angle([0.0, 1.0, 0.0], np.pi)
    qz = convert.quat_from_axis_angle([0.0, 0.0, 1.0], np.pi)
    assert_same_rotation(quat.multiply(qy, qz), qx, atol=1e-15)
    # ... but the intermediate poses differ ("the object twists" in the second sequence)
    for t in (0.25, 0.5, 0.75):
        path1 = convert.quat_from_axis_angle([1.0, 0.0, 0.0], np.pi * t)
        path2 = quat.multiply(
            convert.quat_from_axis_angle([0.0, 1.0, 0.0], np.pi * t),
            convert.quat_from_axis_angle([0.0, 0.0, 1.0], np.pi * t),
        )
        assert quat.angle_between(path1, path2) > 0.1


# --------------------------------------------------------------------------------------------
# gimbal lock: E(h, p, r) = Rz(h) Rx(p) Ry(r)
# --------------------------------------------------------------------------------------------


def lecture_e_half_pi(h: float, r: float) -> np.ndarray:
    """The lecture's printed E(h, pi/2, r)."""
    ch, sh, cr, sr = np.cos(h), np.sin(h), np.cos(r), np.sin(r)
    return np.array(
        [
            [cr * ch - sr * sh, 0.0, cr * sh + sr * ch],
            [sr * ch + cr * sh, 0.0, sr * sh - cr * ch],
            [0.0, 1.0, 0.0],
        ]
    )


def test_hpr_is_rz_rx_ry() -> None:
    rng = np.random.default_rng(5)
    for h, p, r in rng.uniform(-np.pi, np.pi, size=(50, 3)):
        expected = rz(h) @ rx(p) @ ry(r)
        np.testing.assert_allclose(
            convert.matrix_from_quat(convert.quat_from_hpr(h, p, r)), expected, atol=1e-14
        )
        np.testing.assert_allclose(
            convert.matrix_from_euler([h, p, r], "ZXY"), expected, atol=1e-14
        )


def test_gimbal_lock_matrix_printed_in_lecture() -> None:
    rng = np.random.default_rng(8)
    for h, r in rng.uniform(-np.pi, np.pi, size=(30, 2)):
        np.testing.assert_allclose(
            rz(h) @ rx(np.pi / 2) @ ry(r), lecture_e_half_pi(h, r), atol=1e-15
        )
        np.testing.assert_allclose(
            convert.matrix_from_quat(convert.quat_from_hpr(h, np.pi / 2, r)),
            lecture_e_half_pi(h, r),
            atol=1e-14,
        )


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2])
def test_gimbal_lock_loses_a_degree_of_freedom(pitch: float) -> None:
    # At p = pi/2 only h + r matters; at p = -pi/2 only h - r.
    rng = np.random.default_rng(9)
    combo = 0.7
    hs = rng.uniform(-np.pi, np.pi, size=8)
    rs = (combo - hs) if pitch > 0 else (hs - combo)
    qs = convert.quat_from_hpr(hs, pitch, rs)
    for q in qs[1:]:
        assert_same_rotation(q, qs[0], atol=1e-14)
    # a different combination is a different rotation
    assert (
        quat.angle_between(
            convert.quat_from_hpr(0.0, pitch, combo + 0.1), convert.quat_from_hpr(0.0, pitch, combo)
        )
        > 0.05
    )
    # euler_from_quat flags the lock and still reproduces the rotation, third angle 0
    res = convert.euler_from_quat(qs, "ZXY")
    assert res.gimbal_lock.all()
    np.testing.assert_array_equal(res.angles[:, 2], 0.0)
    np.testing.assert_allclose(res.angles[:, 1], pitch, atol=1e-7)
    assert_same_rotation(convert.quat_from_euler(res.angles, "ZXY"), qs, atol=1e-12)
    # away from the lock there is no flag
    assert not convert.euler_from_quat(convert.quat_from_hpr(0.3, 1.2, -0.4), "ZXY").gimbal_lock


# --------------------------------------------------------------------------------------------
# entering and leaving quaternion space
# --------------------------------------------------------------------------------------------


def lecture_matrix(q: np.ndarray) -> np.ndarray:
    """The lecture's 4x4 M(q) for q = (s, (x, y, z))."""
    x, y, z, s = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * x * y - 2 * s * z, 2 * s * y + 2 * x * z, 0],
            [2 * x * y + 2 * s * z, 1 - 2 * (x * x + z * z), -2 * s * x + 2 * y * z, 0],
            [-2 * s * y + 2 * x * z, 2 * s * x + 2 * y * z, 1 - 2 * (x * x + y * y), 0],
            [0, 0, 0, 1],
        ]
    )


def test_lecture_quaternion_to_matrix_formula() -> None:
    rng = np.random.default_rng(12)
    q = rng.normal(size=(100, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    ours = convert.matrix_from_quat(q)
    for qi, mi in zip(q, ours, strict=True):
        m4 = lecture_matrix(qi)
        np.testing.assert_allclose(mi, m4[:3, :3], atol=1e-15)
        # trace of the 4x4 is 4 - 4(x^2 + y^2 + z^2) = 4 s^2
        assert np.trace(m4) == pytest.approx(4 * qi[3] ** 2, abs=1e-14)


def test_lecture_matrix_to_quaternion_formula_generic_case() -> None:
    # s = 1/2 sqrt(M00 + M11 + M22 + M33), x = (M21 - M12)/(4s), y = (M02 - M20)/(4s),
    # z = (M10 - M01)/(4s): fine away from 180 degrees, and quat_from_matrix agrees there.
    rng = np.random.default_rng(13)
    q = rng.normal(size=(100, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q = q[np.abs(q[:, 3]) > 0.3]
    for qi in q:
        m = lecture_matrix(qi)
        s = 0.5 * np.sqrt(np.trace(m))
        lec = np.array(
            [
                (m[2, 1] - m[1, 2]) / (4 * s),
                (m[0, 2] - m[2, 0]) / (4 * s),
                (m[1, 0] - m[0, 1]) / (4 * s),
                s,
            ]
        )
        assert_same_rotation(lec, qi, atol=1e-14)
        assert_same_rotation(convert.quat_from_matrix(m[:3, :3]), qi, atol=1e-14)


# --------------------------------------------------------------------------------------------
# slerp
# --------------------------------------------------------------------------------------------


def test_lecture_slerp_formula_and_shorter_arc() -> None:
    # slerp(q1, q2, u) = q1 sin((1-u) W)/sin W + q2 sin(W u)/sin W, cos W = q1 . q2
    rng = np.random.default_rng(14)
    for _ in range(50):
        q1, q2 = rng.normal(size=(2, 4))
        q1 /= np.linalg.norm(q1)
        q2 /= np.linalg.norm(q2)
        # choose the shorter arc: compare (p - q).(p - q) with (p + q).(p + q)
        q2_short = -q2 if (q1 - q2) @ (q1 - q2) > (q1 + q2) @ (q1 + q2) else q2
        w = np.arccos(np.clip(q1 @ q2_short, -1, 1))
        for u in (0.1, 0.5, 0.9):
            lec = q1 * np.sin((1 - u) * w) / np.sin(w) + q2_short * np.sin(w * u) / np.sin(w)
            np.testing.assert_allclose(quat.slerp(q1, q2, u), lec, atol=1e-12)
            # without the shorter-arc rule the long way is taken (different rotation)
            if q2_short is not q2:
                assert quat.angle_between(quat.slerp(q1, q2, u, shortest=False), lec) > 1e-6
