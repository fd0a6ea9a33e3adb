"""quatanim.convert against scipy.spatial.transform.Rotation and independent formulas."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from quatanim import convert, quat
from tests.strategies import (
    ELEMENTARY,
    EULER_SEQS,
    PROPERTY,
    any_quats,
    assert_same_rotation,
    assert_unit,
    random_unit_quats,
    rotation_distance,
    rx,
    ry,
    rz,
    unit_quats,
)


def wrapped_diff(a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """|a - b| modulo 2 pi."""
    return np.abs(np.angle(np.exp(1j * (np.asarray(a) - np.asarray(b)))))


def scipy_euler(rot: Rotation, seq: str) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's gimbal-lock warning
        return rot.as_euler(seq)


def singular_middle(seq: str) -> tuple[float, float]:
    """The two singular values of the middle angle."""
    proper = seq[0].lower() == seq[2].lower()
    return (0.0, np.pi) if proper else (-np.pi / 2, np.pi / 2)


# --------------------------------------------------------------------------------------------
# Euler angles: all 24 conventions
# --------------------------------------------------------------------------------------------


def test_there_are_24_sequences() -> None:
    assert len(EULER_SEQS) == 24 and len(set(EULER_SEQS)) == 24


@pytest.mark.parametrize("seq", EULER_SEQS)
def test_quat_from_euler_matches_scipy(seq: str) -> None:
    rng = np.random.default_rng(EULER_SEQS.index(seq))
    angles = rng.uniform(-2 * np.pi, 2 * np.pi, size=(500, 3))
    ours = convert.quat_from_euler(angles, seq)
    assert_same_rotation(ours, Rotation.from_euler(seq, angles).as_quat(), atol=1e-14)
    assert_unit(ours, atol=1e-14)
    # and the matrix is the product of elementary rotations in the documented order
    a = angles[0]
    mats = [ELEMENTARY[ax](ang) for ax, ang in zip(seq.lower(), a, strict=True)]
    expected = mats[0] @ mats[1] @ mats[2] if seq.isupper() else mats[2] @ mats[1] @ mats[0]
    np.testing.assert_allclose(convert.matrix_from_euler(a, seq), expected, atol=1e-14)


@pytest.mark.parametrize("seq", EULER_SEQS)
def test_euler_from_quat_matches_scipy(seq: str) -> None:
    rng = np.random.default_rng(100 + EULER_SEQS.index(seq))
    q = random_unit_quats(rng, 500)
    res = convert.euler_from_quat(q, seq)
    ref = scipy_euler(Rotation.from_quat(q), seq)
    assert not res.gimbal_lock.any()
    assert np.max(wrapped_diff(res.angles, ref)) < 1e-12
    # ranges like scipy
    lo, hi = singular_middle(seq)
    assert np.all(res.angles[:, 1] >= lo - 1e-15) and np.all(res.angles[:, 1] <= hi + 1e-15)
    assert np.all(np.abs(res.angles[:, [0, 2]]) <= np.pi + 1e-15)
    assert_same_rotation(convert.quat_from_euler(res.angles, seq), q, atol=1e-13)


@pytest.mark.parametrize("seq", EULER_SEQS)
@pytest.mark.parametrize("delta", [1e-3, 1e-5, 1e-7, 1e-9])
def test_near_gimbal_lock_reproduces_rotation(seq: str, delta: float) -> None:
    rng = np.random.default_rng(17)
    n = 50
    angles = rng.uniform(-np.pi, np.pi, size=(n, 3))
    for sing in singular_middle(seq):
        # step from the singular value into the valid range of the middle angle
        angles[:, 1] = sing + delta if sing in (0.0, -np.pi / 2) else sing - delta
        q = convert.quat_from_euler(angles, seq)
        # without a lock tolerance: accurate rotation even 1e-9 from the singularity
        free = convert.euler_from_quat(q, seq, gimbal_tolerance=0.0)
        assert not free.gimbal_lock.any()
        assert_same_rotation(convert.quat_from_euler(free.angles, seq), q, atol=1e-13)
        assert_same_rotation(Rotation.from_euler(seq, free.angles).as_quat(), q, atol=1e-13)
        # with the default tolerance (1e-6 rad) the flag follows the distance
        res = convert.euler_from_quat(q, seq)
        assert bool(res.gimbal_lock.all()) == (delta < 1e-6)
        assert bool(res.gimbal_lock.any()) == (delta < 1e-6)
        back = convert.quat_from_euler(res.angles, seq)
        # locked: third angle 0, the rotation is off by at most about the distance
        tol = 2 * delta + 1e-13 if delta < 1e-6 else 1e-13
        assert_same_rotation(back, q, atol=tol)
        if delta < 1e-6:
            np.testing.assert_array_equal(res.angles[:, 2], 0.0)


@pytest.mark.parametrize("seq", EULER_SEQS)
def test_exact_gimbal_lock(seq: str) -> None:
    rng = np.random.default_rng(23)
    for sing in singular_middle(seq):
        angles = rng.uniform(-np.pi, np.pi, size=(40, 3))
        angles[:, 1] = sing
        q = convert.quat_from_euler(angles, seq)
        res = convert.euler_from_quat(q, seq)
        assert res.gimbal_lock.all()
        np.testing.assert_array_equal(res.angles[:, 2], 0.0)
        assert_same_rotation(convert.quat_from_euler(res.angles, seq), q, atol=1e-12)
        # scipy makes the same choice (third angle 0): the first angle agrees too
        ref = scipy_euler(Rotation.from_quat(q), seq)
        assert np.max(wrapped_diff(res.angles[:, 0], ref[:, 0])) < 1e-9
        assert np.max(wrapped_diff(res.angles[:, 1], sing)) < 1e-7


def test_euler_degrees_and_radians() -> None:
    rng = np.random.default_rng(29)
    deg = rng.uniform(-180, 180, size=(100, 3))
    deg[:, 1] *= 0.5  # inside the Tait-Bryan range, so the angles themselves come back
    q_deg = convert.quat_from_euler(deg, "zyx", degrees=True)
    np.testing.assert_allclose(q_deg, convert.quat_from_euler(np.deg2rad(deg), "zyx"), atol=1e-15)
    assert_same_rotation(q_deg, Rotation.from_euler("zyx", deg, degrees=True).as_quat())
    back = convert.euler_from_quat(q_deg, "zyx", degrees=True)
    np.testing.assert_allclose(
        back.angles, np.rad2deg(convert.euler_from_quat(q_deg, "zyx").angles), atol=1e-12
    )
    assert np.max(wrapped_diff(np.deg2rad(back.angles), np.deg2rad(deg))) < 1e-12
    # 90 degrees about z, spelled three ways
    np.testing.assert_allclose(
        convert.quat_from_euler([0, 0, 90], "xyz", degrees=True),
        [0, 0, np.sqrt(0.5), np.sqrt(0.5)],
        atol=1e-16,
    )
    np.testing.assert_allclose(
        convert.quat_from_hpr(90, 0, 0, degrees=True),
        [0, 0, np.sqrt(0.5), np.sqrt(0.5)],
        atol=1e-16,
    )


@pytest.mark.parametrize("bad", ["xYz", "xxy", "xy", "xyzx", "abc", "XYY", ""])
def test_invalid_sequences_raise(bad: str) -> None:
    with pytest.raises(ValueError, match="Expected `seq`"):
        convert.quat_from_euler([0.0, 0.0, 0.0], bad)
    with pytest.raises(ValueError, match="Expected `seq`"):
        convert.euler_from_quat([0.0, 0.0, 0.0, 1.0], bad)


def test_euler_shapes() -> None:
    q = convert.quat_from_euler(np.zeros((2, 5, 3)), "XYZ")
    assert q.shape == (2, 5, 4)
    res = convert.euler_from_quat(q, "XYZ")
    assert res.angles.shape == (2, 5, 3) and res.gimbal_lock.shape == (2, 5)
    assert res.gimbal_lock.dtype == np.bool_
    single = convert.euler_from_quat([0.0, 0.0, 0.0, 1.0], "xyz")
    assert single.angles.shape == (3,) and single.gimbal_lock.shape == ()


# --------------------------------------------------------------------------------------------
# presets: each checked against the tool's documented matrix product (column vectors)
# --------------------------------------------------------------------------------------------


A, B, C = 0.3, -1.1, 2.2  # first, second, third angle as the tool lists them (x, y, z ...)


def preset_matrix(name: str, angles: tuple[float, float, float]) -> np.ndarray:
    seq = convert.resolve_euler_seq(name)
    return convert.matrix_from_euler(np.array(angles), seq)


def test_preset_blender_xyz() -> None:
    # Blender 'XYZ' Euler: X applied first, then Y, then Z (fixed axes): R = Rz Ry Rx
    np.testing.assert_allclose(
        preset_matrix("blender", (A, B, C)), rz(C) @ ry(B) @ rx(A), atol=1e-14
    )


def test_preset_maya_rotate_order_xyz() -> None:
    # Maya transform doc: R = RX * RY * RZ with row vectors, i.e. Rz Ry Rx for column vectors
    row_vector_product = rx(A).T @ ry(B).T @ rz(C).T  # p' = p M
    np.testing.assert_allclose(preset_matrix("maya", (A, B, C)), row_vector_product.T, atol=1e-14)
    np.testing.assert_allclose(preset_matrix("maya", (A, B, C)), rz(C) @ ry(B) @ rx(A), atol=1e-14)


def test_preset_three_xyz() -> None:
    # three.js Matrix4.makeRotationFromEuler, order 'XYZ': R = Rx Ry Rz
    np.testing.assert_allclose(preset_matrix("three", (A, B, C)), rx(A) @ ry(B) @ rz(C), atol=1e-14)


def test_preset_unity_zxy() -> None:
    # Unity: rotate about Z, then X, then Y (fixed axes): R = Ry Rx Rz; angles listed z, x, y
    np.testing.assert_allclose(preset_matrix("unity", (C, A, B)), ry(B) @ rx(A) @ rz(C), atol=1e-14)


def test_preset_hpr_lecture() -> None:
    # E(h, p, r) = Rz(h) Rx(p) Ry(r)
    h, p, r = 0.4, 0.9, -0.6
    np.testing.assert_allclose(preset_matrix("hpr", (h, p, r)), rz(h) @ rx(p) @ ry(r), atol=1e-14)
    assert_same_rotation(
        convert.quat_from_hpr(h, p, r),
        convert.quat_from_euler([h, p, r], convert.resolve_euler_seq("HPR")),
    )


def test_presets_table() -> None:
    for name, preset in convert.EULER_PRESETS.items():
        assert convert.resolve_euler_seq(name.upper()) == preset.seq
        assert preset.description and preset.source
        convert.quat_from_euler([0.1, 0.2, 0.3], preset.seq)  # valid sequence
    assert {"hpr", "blender", "maya", "unity", "three"} <= set(convert.EULER_PRESETS)
    assert convert.resolve_euler_seq("zyx") == "zyx"
    assert convert.resolve_euler_seq("ZYZ") == "ZYZ"
    with pytest.raises(ValueError, match="blender") as info:
        convert.resolve_euler_seq("xYz")
    assert "three" in str(info.value) and "unity" in str(info.value)
    with pytest.raises(ValueError):
        convert.resolve_euler_seq("houdini")


# --------------------------------------------------------------------------------------------
# matrices
# --------------------------------------------------------------------------------------------


def test_matrices_vs_scipy_both_ways() -> None:
    rng = np.random.default_rng(31)
    q = random_unit_quats(rng, 2 * quat._BLOCK + 123)  # several blocks and a tail
    rot = Rotation.from_quat(q)
    m = convert.matrix_from_quat(q)
    np.testing.assert_allclose(m, rot.as_matrix(), atol=1e-15)
    assert m.flags.c_contiguous
    back = convert.quat_from_matrix(rot.as_matrix())
    assert_same_rotation(back, q, atol=1e-15)
    assert_unit(back, atol=1e-15)
    # non-unit input is normalized first (including a single slightly off-unit element)
    np.testing.assert_allclose(convert.matrix_from_quat(q * 3.5), m, atol=1e-15)
    drift = q.copy()
    drift[7] *= 1 + 1e-7
    np.testing.assert_allclose(convert.matrix_from_quat(drift), m, atol=1e-15)
    with pytest.raises(ValueError, match=r"zero norm quaternions \(indices \[5\]\)"):
        convert.matrix_from_quat(np.concatenate([q[:5], np.zeros((1, 4))]))
    with pytest.raises(ValueError, match="non-finite"):
        convert.matrix_from_quat([np.nan, 0.0, 0.0, 1.0])


@PROPERTY
@given(unit_quats)
def test_matrix_round_trip(q: np.ndarray) -> None:
    m = convert.matrix_from_quat(q)
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-14)
    assert np.linalg.det(m) == pytest.approx(1.0, abs=1e-14)
    assert_same_rotation(convert.quat_from_matrix(m), q, atol=1e-14)


@PROPERTY
@given(any_quats)
def test_matrix_of_non_unit_quaternion_is_normalized_first(q: np.ndarray) -> None:
    np.testing.assert_allclose(
        convert.matrix_from_quat(q), Rotation.from_quat(q).as_matrix(), atol=1e-14
    )


def half_turn(axis: np.ndarray) -> np.ndarray:
    """180 degrees about the unit axis n: R = 2 n n^T - I (independent formula)."""
    return 2.0 * np.outer(axis, axis) - np.eye(3)


SKEWED = [
    [1, 0, 0],
    [0, 1, 0],
    [0, 0, 1],
    [1, 2, 3],
    [1, 1, 1e-9],
    [1, -1, 0],
    [-1, 2, -3],
    [1e-9, -1, 1],
    [3, -1e-12, 0.5],
]


@pytest.mark.parametrize("axis", SKEWED)
def test_quat_from_matrix_exact_at_half_turns(axis: list[float]) -> None:
    n = np.array(axis, dtype=np.float64)
    n /= np.linalg.norm(n)
    q = convert.quat_from_matrix(half_turn(n))
    assert_same_rotation(q, np.append(n, 0.0), atol=1e-15)
    assert abs(q[3]) < 1e-15
    assert_same_rotation(q, Rotation.from_rotvec(np.pi * n).as_quat(), atol=1e-14)


def naive_trace_formula(m: np.ndarray) -> np.ndarray:
    """The lecture's w-only inverse: s = sqrt(trace + 1)/2, x = (M21 - M12)/(4s), ..."""
    with np.errstate(divide="ignore", invalid="ignore"):
        s = 0.5 * np.sqrt(np.trace(m) + 1.0)
        return np.array(
            [
                (m[2, 1] - m[1, 2]) / (4 * s),
                (m[0, 2] - m[2, 0]) / (4 * s),
                (m[1, 0] - m[0, 1]) / (4 * s),
                s,
            ]
        )


def test_trace_only_formula_fails_where_shepperd_is_exact() -> None:
    # exactly 180 degrees about x: trace + 1 = 0, the formula is 0/0
    x_turn = np.diag([1.0, -1.0, -1.0])
    assert not np.all(np.isfinite(naive_trace_formula(x_turn)))
    assert_same_rotation(convert.quat_from_matrix(x_turn), [1.0, 0.0, 0.0, 0.0], atol=0)
    # 180 degrees about a skewed axis: trace + 1 is rounding noise, the result is garbage
    n = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    naive = naive_trace_formula(half_turn(n))
    assert not np.all(np.isfinite(naive)) or rotation_distance(naive, np.append(n, 0.0)) > 0.5
    assert_same_rotation(convert.quat_from_matrix(half_turn(n)), np.append(n, 0.0), atol=1e-15)
    # 1e-7 rad short of 180 degrees: the trace cancels and the naive result is far off
    angle = np.pi - 1e-7
    q_true = np.append(np.sin(angle / 2) * n, np.cos(angle / 2))
    m = convert.matrix_from_quat(q_true)
    naive_err = float(
        np.min([np.linalg.norm(naive_trace_formula(m) - s * q_true) for s in (1, -1)])
    )
    assert naive_err > 1e-6
    ours = convert.quat_from_matrix(m)
    assert float(np.min([np.linalg.norm(ours - s * q_true) for s in (1, -1)])) < 1e-12


def test_nearest_rotation_on_drifted_float32() -> None:
    rng = np.random.default_rng(37)
    rot = Rotation.from_quat(random_unit_quats(rng, 200))
    m32 = rot.as_matrix().astype(np.float32) + rng.normal(scale=1e-4, size=(200, 3, 3)).astype(
        np.float32
    )
    res = convert.nearest_rotation(m32)
    r = res.matrix
    np.testing.assert_allclose(
        np.swapaxes(r, -1, -2) @ r, np.broadcast_to(np.eye(3), r.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    # scipy's from_matrix orthogonalizes non-orthogonal input with the same SVD projection
    ref = Rotation.from_matrix(m32.astype(np.float64)).as_matrix()
    np.testing.assert_allclose(r, ref, atol=1e-12)
    assert_same_rotation(
        convert.quat_from_matrix(r),
        Rotation.from_matrix(m32.astype(np.float64)).as_quat(),
        atol=1e-12,
    )
    assert_unit(convert.quat_from_matrix(r), atol=1e-14)
    # residual ||M^T M - I||_F and correction angle are reported sensibly
    m64 = m32.astype(np.float64)
    gram = np.swapaxes(m64, -1, -2) @ m64 - np.eye(3)
    np.testing.assert_allclose(res.residual, np.linalg.norm(gram, axis=(-2, -1)), rtol=1e-10)
    assert np.all(res.residual > 1e-5) and np.all(res.residual < 1e-2)
    assert np.all(res.correction_angle > 1e-6) and np.all(res.correction_angle < 1e-2)
    # the projection is at least as close as the original rotation (nearest in Frobenius)
    assert np.all(
        np.linalg.norm(m64 - r, axis=(-2, -1))
        <= np.linalg.norm(m64 - rot.as_matrix(), axis=(-2, -1)) + 1e-15
    )
    # an exact rotation is left alone
    exact = convert.nearest_rotation(rot.as_matrix())
    np.testing.assert_allclose(exact.matrix, rot.as_matrix(), atol=1e-14)
    assert np.all(exact.residual < 1e-13) and np.all(exact.correction_angle < 1e-13)


def test_nearest_rotation_single_and_scaled() -> None:
    res = convert.nearest_rotation(2.0 * rz(0.3))  # uniform scale: projects to the rotation
    np.testing.assert_allclose(res.matrix, rz(0.3), atol=1e-15)
    assert res.residual.shape == () and res.residual == pytest.approx(np.sqrt(3) * 3, rel=1e-12)
    assert res.correction_angle == pytest.approx(0.0, abs=1e-15)


def test_nearest_rotation_rejects_reflections_and_singular() -> None:
    good = np.broadcast_to(np.eye(3), (5, 3, 3)).copy()
    refl = good.copy()
    refl[2] = np.diag([1.0, 1.0, -1.0])
    with pytest.raises(
        convert.MatrixError,
        match=r"determinant is -1: not a rotation "
        r"\(reflection\)",
    ) as info:
        convert.nearest_rotation(refl)
    assert info.value.index == (2,)
    assert isinstance(info.value, ValueError)
    sing = good.reshape(1, 5, 3, 3).copy()
    sing[0, 3] = [[1, 0, 0], [0, 1, 0], [1, 1, 0]]  # rank 2
    with pytest.raises(convert.MatrixError, match="matrix is singular") as info:
        convert.nearest_rotation(sing)
    assert info.value.index == (0, 3)
    with pytest.raises(convert.MatrixError, match="singular") as info:
        convert.nearest_rotation(np.zeros((3, 3)))
    assert info.value.index == ()
    nan = good.copy()
    nan[4, 1, 1] = np.nan
    with pytest.raises(convert.MatrixError, match="singular") as info:
        convert.nearest_rotation(nan)
    assert info.value.index == (4,)
    # tiny but well-conditioned matrices are fine (the threshold scales with the matrix)
    convert.nearest_rotation(1e-6 * rz(0.2))
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        convert.nearest_rotation(np.zeros((3, 4)))


# --------------------------------------------------------------------------------------------
# axis-angle and rotation vectors
# --------------------------------------------------------------------------------------------


def test_rotvec_vs_scipy_and_round_trip() -> None:
    rng = np.random.default_rng(41)
    rv = rng.normal(size=(1000, 3)) * 2
    rv[:5] = np.array(
        [[0, 0, 0], [1e-12, 0, 0], [0, -1e-300, 0], [np.pi, 0, 0], [0, 0, -3 * np.pi]]
    )
    q = convert.quat_from_rotvec(rv)
    assert_same_rotation(q, Rotation.from_rotvec(rv).as_quat(), atol=1e-14)
    back = convert.rotvec_from_quat(q)
    ref = Rotation.from_quat(q).as_rotvec()
    assert np.all(np.linalg.norm(back, axis=1) <= np.pi + 1e-14)
    # same rotations; equal vectors except exactly at pi where +-axis are both valid
    assert_same_rotation(convert.quat_from_rotvec(back), q, atol=1e-14)
    away = np.abs(np.linalg.norm(ref, axis=1) - np.pi) > 1e-6
    np.testing.assert_allclose(back[away], ref[away], atol=1e-13)
    np.testing.assert_allclose(convert.rotvec_from_quat(-q), back, atol=1e-15)
    np.testing.assert_allclose(convert.rotvec_from_quat(q[1]), [1e-12, 0, 0], rtol=1e-15)
    deg = convert.rotvec_from_quat(q, degrees=True)
    np.testing.assert_allclose(deg, np.rad2deg(back), atol=1e-12)
    assert_same_rotation(convert.quat_from_rotvec(deg, degrees=True), q, atol=1e-14)


def test_axis_angle_vs_scipy_and_round_trip() -> None:
    rng = np.random.default_rng(43)
    axis = rng.normal(size=(500, 3)) * rng.uniform(0.01, 10, size=(500, 1))  # any length
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=500)
    q = convert.quat_from_axis_angle(axis, angle)
    unit_axis = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    assert_same_rotation(q, Rotation.from_rotvec(unit_axis * angle[:, None]).as_quat(), atol=1e-14)
    ax2, ang2 = convert.axis_angle_from_quat(q)
    assert np.all((ang2 >= 0) & (ang2 <= np.pi))
    np.testing.assert_allclose(np.linalg.norm(ax2, axis=1), 1.0, atol=1e-15)
    assert_same_rotation(convert.quat_from_axis_angle(ax2, ang2), q, atol=1e-14)
    np.testing.assert_allclose(ang2, Rotation.from_quat(q).magnitude(), atol=1e-12)
    # identity: axis [1, 0, 0], angle 0; degrees
    ax0, ang0 = convert.axis_angle_from_quat(quat.IDENTITY)
    np.testing.assert_array_equal(ax0, [1.0, 0.0, 0.0])
    assert ang0 == 0.0
    _, deg = convert.axis_angle_from_quat(
        convert.quat_from_axis_angle([0, 0, 2], 90, degrees=True), degrees=True
    )
    assert deg == pytest.approx(90.0, abs=1e-12)


def test_axis_angle_zero_axis() -> None:
    np.testing.assert_array_equal(convert.quat_from_axis_angle([0, 0, 0], 0.0), quat.IDENTITY)
    with pytest.raises(ValueError, match="Zero rotation axis"):
        convert.quat_from_axis_angle([[1, 0, 0], [0, 0, 0]], [0.5, 0.1])
    out = convert.quat_from_axis_angle([[1, 0, 0], [0, 0, 0]], [0.5, 0.0])
    np.testing.assert_array_equal(out[1], quat.IDENTITY)
