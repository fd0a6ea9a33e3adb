"""Shared hypothesis strategies and assertion helpers for the math-core tests.

Quaternions are x, y, z, w (scalar last) like quatanim and scipy; numpy-quaternion is w, x, y, z
and is converted with :func:`to_wxyz` / :func:`from_wxyz`.
"""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike

# Applied to every property test.  The number of examples comes from the session profile
# (tests/conftest.py: 60 by default, 150 derandomized under CI); only the per-example deadline
# is lifted here, since the first call of a numpy path can be slow.
PROPERTY = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])

_component = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)


def _norm_ok(v: tuple[float, ...]) -> bool:
    return bool(np.linalg.norm(v) > 0.1)


#: Nonzero quaternions of any norm between ~0.1 and 2 (x, y, z, w).
any_quats = (
    st.tuples(_component, _component, _component, _component)
    .filter(_norm_ok)
    .map(lambda v: np.array(v, dtype=np.float64))
)

#: Unit quaternions (x, y, z, w), both hemispheres.
unit_quats = any_quats.map(lambda q: q / np.linalg.norm(q))

#: Vectors in R^3 with components in [-10, 10].
vectors = st.tuples(
    *(st.floats(min_value=-10.0, max_value=10.0, allow_nan=False) for _ in range(3))
).map(lambda v: np.array(v, dtype=np.float64))

#: Small seeds for numpy generators inside property tests.
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def random_unit_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` uniformly distributed unit quaternions (normalized Gaussian 4-vectors)."""
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def to_wxyz(q: ArrayLike) -> np.ndarray:
    """x, y, z, w -> w, x, y, z (numpy-quaternion's order)."""
    return np.asarray(q)[..., [3, 0, 1, 2]]


def from_wxyz(q: ArrayLike) -> np.ndarray:
    """w, x, y, z -> x, y, z, w."""
    return np.asarray(q)[..., [1, 2, 3, 0]]


def rotation_distance(p: ArrayLike, q: ArrayLike) -> np.ndarray:
    """Per-element ``min(|p - q|, |p + q|)`` after normalizing (0 iff same rotation)."""
    a = np.asarray(p, dtype=np.float64)
    b = np.asarray(q, dtype=np.float64)
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.minimum(np.linalg.norm(a - b, axis=-1), np.linalg.norm(a + b, axis=-1))


def assert_same_rotation(p: ArrayLike, q: ArrayLike, atol: float = 1e-12) -> None:
    """Assert that quaternions `p` and `q` are the same rotations (``q`` or ``-q``)."""
    d = rotation_distance(p, q)
    worst = float(np.max(d)) if d.size else 0.0
    assert worst <= atol, f"rotations differ: max min(|p-q|, |p+q|) = {worst:.3g} > {atol:.3g}"


def assert_unit(q: ArrayLike, atol: float = 1e-12) -> None:
    """Assert unit norm along the last axis."""
    err = np.abs(np.linalg.norm(np.asarray(q), axis=-1) - 1.0)
    assert float(np.max(err)) <= atol, f"not unit: max | |q| - 1 | = {float(np.max(err)):.3g}"


def rx(a: float) -> np.ndarray:
    """Elementary rotation about x (column vectors), written out independently."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(a: float) -> np.ndarray:
    """Elementary rotation about y (column vectors)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(a: float) -> np.ndarray:
    """Elementary rotation about z (column vectors)."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


ELEMENTARY = {"x": rx, "y": ry, "z": rz}

#: All 24 Euler sequences in scipy notation (12 extrinsic lowercase, 12 intrinsic uppercase).
EULER_SEQS = [
    s
    for a in "xyz"
    for b in "xyz"
    for c in "xyz"
    if a != b and b != c
    for s in (a + b + c, (a + b + c).upper())
]
