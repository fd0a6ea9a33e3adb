"""Benchmark of the quatanim math core against scipy and numpy-quaternion.

Run from the repository root::

    .venv/bin/python bench/bench_core.py [--n 1000000] [--repeat 5]

Times seven operations on N elements (default 1,000,000), best of `repeat` runs with
``time.perf_counter``, and prints a markdown table.  Inputs are built once, outside the timed
region, for every library (quatanim takes raw float64 arrays; scipy gets prebuilt
``Rotation`` objects; numpy-quaternion gets prebuilt quaternion arrays), so each column times
only the operation itself.  A second table times scipy from raw xyzw arrays (including
``Rotation.from_quat``, which validates and normalizes, as the quatanim functions that
normalize do).

Notes on the comparisons:

* product: ``p * q`` for all three.
* vector rotation: scipy ``Rotation.apply``; numpy-quaternion has no element-wise rotation
  (``rotate_vectors`` is an outer product), so its column is the sandwich ``q v q*``.
* Euler: quatanim and scipy use extrinsic ``"xyz"``; numpy-quaternion only has ``zyz``
  (``from_euler_angles`` / ``as_euler_angles``), timed as such and marked.
* matrix -> quat: scipy with ``assume_valid=True`` (the quatanim function also assumes a
  rotation; validation is ``nearest_rotation``'s job); numpy-quaternion with
  ``nonorthogonal=False``.
* slerp: one million independent pairs (key ``i`` to key ``i + 1`` at a random fraction).
  scipy needs a ``Slerp`` object over the 1,000,001 keys (construction, which computes the
  relative rotations, is part of the work and included); numpy-quaternion
  ``np.slerp_vectorized`` (the ufunc behind ``slerp_evaluate``).
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from quatanim import convert, quat  # noqa: E402

try:
    import scipy
    from scipy.spatial.transform import Rotation, Slerp
except ImportError:  # pragma: no cover - scipy is a test dependency
    scipy = None

try:
    import quaternion as npq
except ImportError:  # pragma: no cover
    npq = None


def best_ms(fn: Callable[[], Any], repeat: int) -> float:
    """Best wall time of `repeat` calls, in milliseconds (one untimed warm-up call)."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def fmt(ms: float | None) -> str:
    return "n/a" if ms is None else f"{ms:.1f}"


def ratio(other: float | None, ours: float) -> str:
    return "n/a" if other is None else f"{other / ours:.2f}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="elements per operation")
    parser.add_argument("--repeat", type=int, default=5, help="timed repeats (best is kept)")
    args = parser.parse_args(argv)
    n, repeat = args.n, args.repeat

    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__ if scipy else 'missing'}, "
        f"numpy-quaternion {npq.__version__ if npq else 'missing'}, "
        f"OPENBLAS_CORETYPE={os.environ.get('OPENBLAS_CORETYPE', '(unset)')}"
    )
    print(f"N = {n:,} elements, best of {repeat}\n")

    rng = np.random.default_rng(20240601)

    def unit(k: int) -> np.ndarray:
        q = rng.normal(size=(k, 4))
        return q / np.linalg.norm(q, axis=1, keepdims=True)

    p = unit(n)
    q = unit(n)
    keys = unit(n + 1)
    keys[1:] *= np.where(np.einsum("ij,ij->i", keys[1:], keys[:-1]) < 0, -1.0, 1.0)[:, None]
    v = rng.normal(size=(n, 3))
    eul = rng.uniform(-np.pi, np.pi, size=(n, 3))
    eul[:, 1] *= 0.5
    tt = rng.uniform(size=n)
    mats = convert.matrix_from_quat(q)

    # rows: op, quatanim fn, scipy op-only fn, scipy from-raw fn, npq fn, npq note
    rows: list[tuple[str, Callable[[], Any], Any, Any, Any, str]] = []

    sp: dict[str, Any] = {}
    if scipy is not None:
        rp, rq = Rotation.from_quat(p), Rotation.from_quat(q)
        rkeys = Rotation.from_quat(keys)
        ktimes = np.arange(n + 1, dtype=float)
        tq = np.arange(n) + tt
        sp = {
            "product": (
                lambda: rp * rq,
                lambda: (Rotation.from_quat(p) * Rotation.from_quat(q)).as_quat(),
            ),
            "vector rotation": (lambda: rq.apply(v), lambda: Rotation.from_quat(q).apply(v)),
            "euler -> quat": (
                lambda: Rotation.from_euler("xyz", eul),
                lambda: Rotation.from_euler("xyz", eul).as_quat(),
            ),
            "quat -> euler": (
                lambda: rq.as_euler("xyz"),
                lambda: Rotation.from_quat(q).as_euler("xyz"),
            ),
            "matrix -> quat": (
                lambda: Rotation.from_matrix(mats, assume_valid=True),
                lambda: Rotation.from_matrix(mats).as_quat(),
            ),
            "quat -> matrix": (lambda: rq.as_matrix(), lambda: Rotation.from_quat(q).as_matrix()),
            "slerp": (
                lambda: Slerp(ktimes, rkeys)(tq),
                lambda: Slerp(ktimes, Rotation.from_quat(keys))(tq).as_quat(),
            ),
        }

    nq: dict[str, tuple[Callable[[], Any], str]] = {}
    if npq is not None:
        P = npq.as_quat_array(p[:, [3, 0, 1, 2]])
        Q = npq.as_quat_array(q[:, [3, 0, 1, 2]])
        K0 = npq.as_quat_array(keys[:-1, [3, 0, 1, 2]])
        K1 = npq.as_quat_array(keys[1:, [3, 0, 1, 2]])
        V = npq.from_vector_part(v)
        np_slerp: Any = np.__dict__["slerp_vectorized"]  # registered by numpy-quaternion
        zyz = rng.uniform(0, np.pi, size=(n, 3))
        nq = {
            "product": (lambda: P * Q, ""),
            "vector rotation": (lambda: npq.as_vector_part(Q * V * Q.conjugate()), " (sandwich)"),
            "euler -> quat": (lambda: npq.from_euler_angles(zyz), " (zyz)"),
            "quat -> euler": (lambda: npq.as_euler_angles(Q), " (zyz)"),
            "matrix -> quat": (lambda: npq.from_rotation_matrix(mats, nonorthogonal=False), ""),
            "quat -> matrix": (lambda: npq.as_rotation_matrix(Q), ""),
            "slerp": (lambda: np_slerp(K0, K1, tt), ""),
        }

    ours: dict[str, Callable[[], Any]] = {
        "product": lambda: quat.multiply(p, q),
        "vector rotation": lambda: quat.rotate_vector(q, v),
        "euler -> quat": lambda: convert.quat_from_euler(eul, "xyz"),
        "quat -> euler": lambda: convert.euler_from_quat(q, "xyz"),
        "matrix -> quat": lambda: convert.quat_from_matrix(mats),
        "quat -> matrix": lambda: convert.matrix_from_quat(q),
        "slerp": lambda: quat.slerp(keys[:-1], keys[1:], tt),
    }
    for op, fn in ours.items():
        s_op, s_raw = sp.get(op, (None, None))
        n_fn, note = nq.get(op, (None, ""))
        rows.append((op, fn, s_op, s_raw, n_fn, note))

    results = []
    for op, fn, s_op, s_raw, n_fn, note in rows:
        t_ours = best_ms(fn, repeat)
        t_sp = best_ms(s_op, repeat) if s_op else None
        t_raw = best_ms(s_raw, repeat) if s_raw else None
        t_nq = best_ms(n_fn, repeat) if n_fn else None
        results.append((op, t_ours, t_sp, t_raw, t_nq, note))

    print(
        "| op | quatanim ms | scipy ms | numpy-quaternion ms | scipy/quatanim ratio "
        "| npq/quatanim ratio |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for op, t_ours, t_sp, _, t_nq, note in results:
        print(
            f"| {op} | {fmt(t_ours)} | {fmt(t_sp)} | {fmt(t_nq)}{note} | "
            f"{ratio(t_sp, t_ours)} | {ratio(t_nq, t_ours)}{note} |"
        )
    print()
    print(
        "scipy from raw xyzw arrays (Rotation.from_quat / from_matrix with validation included):\n"
    )
    print("| op | quatanim ms | scipy (from arrays) ms | scipy/quatanim ratio |")
    print("|---|---:|---:|---:|")
    for op, t_ours, _, t_raw, _, _ in results:
        print(f"| {op} | {fmt(t_ours)} | {fmt(t_raw)} | {ratio(t_raw, t_ours)} |")
    slower = [op for op, t_ours, t_sp, *_ in results if t_sp is not None and t_sp < t_ours]
    print()
    print("quatanim slower than scipy on: " + (", ".join(slower) if slower else "none"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
