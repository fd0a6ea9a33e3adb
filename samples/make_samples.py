"""Regenerate the sample CSVs in this folder (deterministic; run from anywhere).

walk.csv      wide Euler CSV (rx,ry,rz in degrees, order zxy), five nodes, a walk-like cycle,
              plus a Hips translation and a full 360° turn keyed as 0, 270, 540 on Head.
arm.csv       long 3x3 matrix CSV (m00..m22), two nodes, a 180° key about a skewed axis,
              matrices printed with 6 decimals (so slightly off orthonormal).
spin.csv      quaternion CSV (qx,qy,qz,qw) with frame numbers (use --fps 24) and sign flips.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def rot_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: R = cos θ I + (1 - cos θ) n nᵀ + sin θ [n]×."""
    n = axis / np.linalg.norm(axis)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return (
        math.cos(angle) * np.eye(3) + (1 - math.cos(angle)) * np.outer(n, n) + math.sin(angle) * k
    )


def walk() -> str:
    fps, frames = 24, 25
    nodes = ["Hips", "LeftLeg", "RightLeg", "LeftArm", "RightArm", "Head"]
    header = ["time"] + [f"{n}.{c}" for n in nodes for c in ("rx", "ry", "rz")]
    header += ["Hips.tx", "Hips.ty", "Hips.tz"]
    lines = ["# walk cycle: Euler degrees, use --order zxy", ",".join(header)]
    for f in range(frames):
        t = f / fps
        phase = 2 * math.pi * f / (frames - 1)
        row = [f"{t:.6f}"]
        angles = {
            "Hips": (3 * math.sin(2 * phase), 8 * math.sin(phase), 2 * math.cos(phase)),
            "LeftLeg": (30 * math.sin(phase), 0.0, 3 * math.cos(phase)),
            "RightLeg": (-30 * math.sin(phase), 0.0, -3 * math.cos(phase)),
            "LeftArm": (-25 * math.sin(phase), 5.0, 60.0),
            "RightArm": (25 * math.sin(phase), -5.0, -60.0),
        }
        for n in nodes[:-1]:
            row += [f"{a:.4f}" for a in angles[n]]
        if f in (0, 12, 24):  # Head: a full turn keyed sparsely as 0, 270, 540 degrees
            row += ["0", f"{540 * f / 24:.1f}", "0"]
        else:
            row += ["", "", ""]
        row += [f"{0.5 * t:.4f}", f"{0.02 * math.sin(2 * phase):.4f}", "0"]
        lines.append(",".join(row))
    return "\n".join(lines) + "\n"


def arm() -> str:
    header = ["time", "target"] + [f"m{r}{c}" for r in range(3) for c in range(3)]
    lines = ["# rotation matrices, row r column c (v' = M v)", ",".join(header)]
    axis = np.array([1.0, 2.0, 3.0])
    for target, scale in (("UpperArm", 1.0), ("Forearm", 0.5)):
        for i, angle_deg in enumerate((0, 45, 90, 135, 180)):
            m = rot_matrix(axis, math.radians(angle_deg * scale))
            cells = [f"{v:.6f}" for v in m.reshape(-1)]
            lines.append(",".join([f"{0.25 * i:.2f}", target, *cells]))
    return "\n".join(lines) + "\n"


def spin() -> str:
    lines = [
        "# quaternion keys by frame (use --fps 24); signs flip between some keys",
        "frame,qx,qy,qz,qw",
    ]
    for f in range(0, 49, 6):
        angle = math.radians(45 * f / 6)
        q = np.array([0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)])
        if (f // 6) % 3 == 2:
            q = -q
        lines.append(f"{f}," + ",".join(f"{v:.7f}" for v in q))
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    (HERE / "walk.csv").write_text(walk())
    (HERE / "arm.csv").write_text(arm())
    (HERE / "spin.csv").write_text(spin())
