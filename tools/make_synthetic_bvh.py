"""Writes tests/assets/bvh/synthetic_multiroot.bvh: a synthetic BVH (no exporter wrote it)
holding the traps no real file at hand had together. Deterministic; run from the repo root:

    .venv/bin/python tools/make_synthetic_bvh.py

- two ROOTs (a figure and a prop), the prop's positions listed Z, Y, X;
- 3ds Max Biped-style joint names with spaces ("Bip01 L Thigh");
- a 6-channel non-root joint, a 1-channel hinge (Zrotation), a 2-channel joint, a joint
  with only Yposition, and a joint with CHANNELS 0;
- per-joint rotation orders ZXY, YZX, XZY, ZYX;
- an "End Site" line with a name after it, lowercase keywords, tabs and blank lines;
- angles wrapped into [-180, 180] (a spin of the prop), and one multi-axis step of more
  than 180 degrees in Euler space between two frames (densified when read).
"""

from __future__ import annotations

import numpy as np

FRAMES = 40
HEADER = """HIERARCHY
ROOT Bip01
{
\tOFFSET 0.0 0.0 0.0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
\tJOINT Bip01 Spine
\t{
\t\tOFFSET 0.0 10.0 0.5
\t\tCHANNELS 3 Yrotation Zrotation Xrotation
\t\tJOINT Bip01 Head
\t\t{
\t\t\tOFFSET 0.0 12.0 0.0
\t\t\tCHANNELS 3 Xrotation Zrotation Yrotation
\t\t\tEnd Site HeadTop
\t\t\t{
\t\t\t\tOFFSET 0.0 6.0 1.0
\t\t\t}
\t\t}
\t}
\tjoint Bip01 L Thigh
\t{
\t\tOFFSET 4.0 -2.0 0.0
\t\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\t\tJOINT Bip01 L Calf
\t\t{
\t\t\tOFFSET 0.0 -18.0 0.0
\t\t\tCHANNELS 1 Zrotation
\t\t\tJOINT Bip01 L Foot
\t\t\t{
\t\t\t\tOFFSET 0.0 -17.0 0.0
\t\t\t\tCHANNELS 2 Xrotation Yrotation
\t\t\t\tEnd Site
\t\t\t\t{
\t\t\t\t\tOFFSET 0.0 -2.0 6.0
\t\t\t\t}
\t\t\t}
\t\t}
\t}
\tJOINT Bip01 R Thigh
\t{
\t\tOFFSET -4.0 -2.0 0.0
\t\tCHANNELS 4 Yposition Zrotation Xrotation Yrotation
\t\tJOINT Bip01 R Calf
\t\t{
\t\t\tOFFSET 0.0 -18.0 0.0
\t\t\tCHANNELS 0
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0.0 -17.0 0.0
\t\t\t}
\t\t}
\t}
}

root Prop
{
\tOFFSET 30.0 0.0 0.0
\tCHANNELS 6 Zposition Yposition Xposition Xrotation Yrotation Zrotation
\tJOINT Prop Tip
\t{
\t\tOFFSET 0.0 0.0 8.0
\t\tCHANNELS 3 Zrotation Yrotation Xrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0.0 0.0 3.0
\t\t}
\t}
}
MOTION
Frames: {frames}
Frame Time: 0.0333333
"""


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def main() -> None:
    rng = np.random.default_rng(12)
    t = np.arange(FRAMES) / 30.0
    s = np.sin(2 * np.pi * t)
    c = np.cos(2 * np.pi * t)
    cols = [
        # Bip01: X Y Z position, Z X Y rotation
        3 * s,
        35 + 0.5 * c,
        20 * t,
        10 * s,
        5 * c,
        wrap(100 + 300 * t),
        # Spine: Y Z X
        15 * s,
        5 * c,
        8 * s,
        # Head: X Z Y
        20 * c,
        4 * s,
        30 * s,
        # L Thigh: X Y Z position, Z Y X rotation
        4 + 0.2 * s,
        -2 + 0.1 * c,
        0.3 * s,
        25 * s,
        3 * c,
        -30 * s,
        # L Calf: Z
        40 + 30 * s,
        # L Foot: X Y
        10 * c,
        5 * s,
        # R Thigh: Y position, Z X Y rotation
        -2 + 0.2 * c,
        -25 * s,
        10 * c,
        4 * s,
        # Prop: Z Y X position, X Y Z rotation (a spin, wrapped)
        5 * t,
        2 + s,
        30 + c,
        wrap(-400 * t),
        20 * s,
        wrap(60 + 500 * t),
        # Prop Tip: Z Y X
        45 * s,
        10 * c,
        5 * s,
    ]
    values = np.stack(cols, axis=1) + rng.normal(scale=1e-3, size=(FRAMES, len(cols)))
    # One step of more than 180 degrees in Euler space (Spine, frames 20 -> 21): densified.
    values[21:, 6:9] += [120.0, 50.0, 40.0]
    rows = [
        "\t".join(f"{v:.4f}" for v in row) if k % 7 == 0 else " ".join(f"{v:.4f}" for v in row)
        for k, row in enumerate(values)
    ]  # noqa: E501
    text = HEADER.replace("{frames}", str(FRAMES)) + "\n".join(rows) + "\n\n"
    with open("tests/assets/bvh/synthetic_multiroot.bvh", "w", newline="\n") as f:
        f.write(text)


if __name__ == "__main__":
    main()
