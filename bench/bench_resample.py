"""Resampling benchmark: quatanim vs gltf-transform and gltfpack, measured the same way.

Run: ``.venv/bin/python bench/bench_resample.py [--quick]`` (``make bench`` runs it).

For every animated asset in tests/assets and two generated capture clips (100 nodes x 20,000
keys at 1 kHz: "large_capture", smooth motion with 0.02° sensor noise, about 6% of its keys
survive at 0.1°; "noisy_capture", the same motion with 0.05° noise, about 30% survive), in
one run:

- quatanim ``resample --tolerance 0.1``;
- ``gltf-transform resample`` at its default (1e-4) and at 1e-3, plus a sweep of
  ``--tolerance`` (1e-4 ... 1e-2) to find, per file, its setting with the fewest rotation
  keys whose measured error stays within 0.1°;
- ``gltfpack`` at its default and with ``-af 0``.

On the capture clips, the speed comparisons are also repeated `--repeat` times, alternating
tool and peer, and their medians printed: ``resample --tolerance 0.1`` against
``gltf-transform resample``, ``convert`` (glTF to glTF) against ``gltf-transform copy`` and
``retime --fps 30`` against ``gltf-transform resample``.

Every output is compared with its input by one evaluator (quatanim's glTF sampler) on a
dense grid: all key times of both, midpoints, and 16 points per input key interval. Rotation
channels are matched by node name (or index); a channel a tool dropped is compared with the
node's rest rotation. Wall time is the whole command (start-up included).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from quatanim import interp, quat  # noqa: E402
from quatanim.io.gltf_doc import load_gltf  # noqa: E402
from quatanim.io.gltf_read import read_clips  # noqa: E402
from quatanim.model import Track  # noqa: E402

ASSETS = ROOT / "tests" / "assets"
BIN = ROOT / "node_modules" / ".bin"
QUATANIM = [str(ROOT / ".venv" / "bin" / "quatanim")]
TOLERANCE_DEG = 0.1
#: Sensor noise (degrees per Euler angle) of the noisy capture clip: about 30% of its keys
#: survive at 0.1°.
NOISY_DEG = 0.05
SWEEP = [1e-4, 1.5e-4, 2e-4, 3e-4, 5e-4, 7e-4, 1e-3, 2e-3, 5e-3, 1e-2]


def asset_files() -> list[Path]:
    files = []
    for path in sorted(ASSETS.rglob("*")):
        if path.suffix not in (".gltf", ".glb") or path.name == "InterpolationTest.gltf":
            continue
        if any(c.tracks for c in read_clips(load_gltf(path)) if c.tracks):
            files.append(path)
    return files


def make_large_clip(
    path: Path,
    nodes: int = 100,
    keys: int = 20000,
    rate: float = 1000.0,
    seed: int = 7,
    noise_deg: float = 0.02,
) -> None:
    """Capture-like motion (`bench_bytes.make_capture`: three sines per Euler axis per joint
    plus normal sensor noise, `noise_deg` per angle). At 0.02° about 6% of the keys survive a
    0.1° resample (the smooth clip); at `NOISY_DEG` about 30% (the noisy clip, as dense
    captures are)."""
    from bench_bytes import make_capture

    make_capture(path, nodes, keys, rate, seed=seed, noise_deg=noise_deg)


def rotation_channels(path: Path) -> dict[tuple[str, str], Track]:
    doc = load_gltf(path)
    nodes = doc.items("nodes")
    out = {}
    for clip in read_clips(doc):
        for track in clip.tracks:
            if track.path != "rotation":
                continue
            name = nodes[track.node].get("name") or f"#{track.node}"
            out[(clip.name or f"#{clip.source_index}", name)] = track
    return out


def rest_rotations(path: Path) -> dict[str, np.ndarray]:
    nodes = load_gltf(path).items("nodes")
    return {
        n.get("name") or f"#{i}": np.array(n.get("rotation", [0, 0, 0, 1.0]))
        for i, n in enumerate(nodes)
    }


def measure(src: Path, out: Path) -> tuple[int, float]:
    """(rotation keys in the output, max angle in degrees between input and output)."""
    a, b = rotation_channels(src), rotation_channels(out)
    rest = rest_rotations(out)
    keys = sum(t.key_count for t in b.values())
    worst = 0.0
    for key, ta in a.items():
        tb = b.get(key)
        u = np.linspace(0, 1, 17)[:-1]
        grid = [ta.times, (ta.times[:-1, None] + np.diff(ta.times)[:, None] * u).reshape(-1)]
        if tb is not None:
            grid.append(tb.times)
        t = np.unique(np.concatenate(grid))
        va = interp.sample_track(ta.times, ta.values, ta.interpolation, t, path="rotation")
        if tb is None:
            vb = np.broadcast_to(rest.get(key[1], np.array([0, 0, 0, 1.0])), va.shape)
        else:
            vb = interp.sample_track(tb.times, tb.values, tb.interpolation, t, path="rotation")
        worst = max(worst, float(np.degrees(quat.angle_between(va, vb)).max()))
    return keys, worst


CAPTURES = ("large_capture.glb", "noisy_capture.glb")


def run(cmd: list[str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    elapsed = time.perf_counter() - start
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-1500:]}")
    return elapsed


def tools(src: Path, out_dir: Path) -> dict[str, tuple[list[str], Path]]:
    def out(tag: str) -> Path:
        return out_dir / f"{src.stem}.{tag}.glb"

    gt, gp = str(BIN / "gltf-transform"), str(BIN / "gltfpack")
    return {
        "quatanim --tolerance 0.1": (
            QUATANIM + ["-q", "resample", str(src), "-o", str(out("qa")), "--tolerance", "0.1"],
            out("qa"),
        ),
        "quatanim --tolerance 0.1 --optimal": (
            QUATANIM
            + ["-q", "resample", str(src), "-o", str(out("qo")), "--tolerance", "0.1", "--optimal"],
            out("qo"),
        ),
        "gltf-transform resample": ([gt, "resample", str(src), str(out("gt"))], out("gt")),
        "gltf-transform resample 1e-3": (
            [gt, "resample", str(src), str(out("gt3")), "--tolerance", "1e-3"],
            out("gt3"),
        ),
        "gltfpack": ([gp, "-i", str(src), "-o", str(out("gp"))], out("gp")),
        "gltfpack -af 0": ([gp, "-i", str(src), "-o", str(out("gp0")), "-af", "0"], out("gp0")),
    }


def speed_pairs(src: Path, out_dir: Path) -> list[tuple[str, list[str], list[str]]]:
    """(label, quatanim command, peer command) for the same-run speed comparisons."""
    gt = str(BIN / "gltf-transform")

    def out(tag: str) -> str:
        return str(out_dir / f"{src.stem}.{tag}.glb")

    return [
        (
            "resample --tolerance 0.1 | gltf-transform resample",
            QUATANIM + ["-q", "resample", str(src), "-o", out("rq"), "--tolerance", "0.1"],
            [gt, "resample", str(src), out("rg")],
        ),
        (
            "convert | gltf-transform copy",
            QUATANIM + ["-q", "convert", str(src), "-o", out("cq")],
            [gt, "copy", str(src), out("cg")],
        ),
        (
            "retime --fps 30 | gltf-transform resample",
            QUATANIM + ["-q", "retime", str(src), "-o", out("tq"), "--fps", "30"],
            [gt, "resample", str(src), out("tg")],
        ),
    ]


def speed_table(files: list[Path], out_dir: Path, repeat: int) -> list[dict]:
    """Median wall times of quatanim and its peer, alternating runs, for the capture clips."""
    rows = []
    print(f"\n## Capture clips: median wall time of {repeat} runs each, alternating")
    print("| file | quatanim | peer | quatanim s | peer s | ratio |")
    print("|---|---|---|---:|---:|---:|")
    for src in files:
        if src.name not in CAPTURES:
            continue
        for label, mine, peer in speed_pairs(src, out_dir):
            a, b = [], []
            for _ in range(repeat):
                a.append(run(mine))
                b.append(run(peer))
            qa, pe = float(np.median(a)), float(np.median(b))
            ours, theirs = (x.strip() for x in label.split("|"))
            rows.append(
                {"file": src.name, "command": ours, "peer": theirs, "wall_s": qa, "peer_s": pe}
            )
            print(f"| {src.name} | {ours} | {theirs} | {qa:.2f} | {pe:.2f} | {qa / pe:.2f} |")
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip the capture clips")
    parser.add_argument(
        "--repeat", type=int, default=5, help="runs of each capture-clip speed comparison"
    )
    parser.add_argument("--json", type=Path, help="also write the rows as JSON here")
    args = parser.parse_args()
    out_dir = Path(tempfile.mkdtemp(prefix="quatanim-bench-"))
    files = asset_files()
    if not args.quick:
        large = out_dir / "large_capture.glb"
        make_large_clip(large)
        noisy = out_dir / "noisy_capture.glb"
        make_large_clip(noisy, noise_deg=NOISY_DEG)
        files += [large, noisy]
    print(f"# bench_resample: {' '.join(sys.argv)}  (outputs in {out_dir})")
    node = subprocess.run(["node", "--version"], capture_output=True, text=True).stdout.strip()
    print(f"# node {node}, numpy {np.__version__}, tolerance {TOLERANCE_DEG}°")
    # One run first, so that every timed run finds the files in the OS cache.
    run(tools(files[0], out_dir)["quatanim --tolerance 0.1"][0])
    rows = []
    print("\n| file | tool | rot keys in | rot keys out | max err ° | wall s |")
    print("|---|---|---:|---:|---:|---:|")
    totals: dict[str, int] = {}
    for src in files:
        keys_in = sum(t.key_count for t in rotation_channels(src).values())
        for tool, (cmd, out) in tools(src, out_dir).items():
            wall = run(cmd)
            keys, err = measure(src, out)
            rows.append(
                {
                    "file": src.name,
                    "tool": tool,
                    "keys_in": keys_in,
                    "keys": keys,
                    "max_err_deg": err,
                    "wall_s": wall,
                }
            )
            print(f"| {src.name} | {tool} | {keys_in} | {keys} | {err:.4g} | {wall:.2f} |")
        best = None
        for tol in SWEEP:
            out = out_dir / f"{src.stem}.gt-{tol:g}.glb"
            wall = run(
                [
                    str(BIN / "gltf-transform"),
                    "resample",
                    str(src),
                    str(out),
                    "--tolerance",
                    f"{tol:g}",
                ]
            )
            keys, err = measure(src, out)
            if err <= TOLERANCE_DEG + 1e-9 and (best is None or keys < best[1]):
                best = (tol, keys, err, wall)
        if best is None:
            best = (float("nan"), keys_in, float("nan"), float("nan"))
        rows.append(
            {
                "file": src.name,
                "tool": f"gltf-transform best within {TOLERANCE_DEG}°",
                "keys_in": keys_in,
                "keys": best[1],
                "max_err_deg": best[2],
                "wall_s": best[3],
                "tolerance": best[0],
            }
        )
        print(
            f"| {src.name} | gltf-transform best ≤{TOLERANCE_DEG}° (tol {best[0]:g}) | "
            f"{keys_in} | {best[1]} | {best[2]:.4g} | {best[3]:.2f} |"
        )
        if keys_in >= 100:
            mine = [r for r in rows if r["file"] == src.name and r["tool"].startswith("quatanim")]
            tags = [("quatanim", mine[0]["keys"]), ("optimal", mine[1]["keys"])]
            tags += [("gt-best", best[1])]
            for tag, keys in tags:
                totals[tag] = totals.get(tag, 0) + keys
                if src.name not in CAPTURES:
                    totals["assets " + tag] = totals.get("assets " + tag, 0) + keys
    print("\n## Key economy (files with >= 100 rotation keys)")
    for scope in ("", "assets "):
        if not totals.get(scope + "gt-best"):
            continue
        ref = totals[scope + "gt-best"]
        for tag, label in (("quatanim", "quatanim"), ("optimal", "quatanim --optimal")):
            keys = totals[scope + tag]
            print(
                f"{scope or 'all files '}{label}: {keys} keys vs gltf-transform best-within-"
                f"{TOLERANCE_DEG}° {ref}: {100 * (1 - keys / ref):.1f}% fewer"
            )
    per_file_ok = all(
        next(r for r in rows if r["file"] == f and r["tool"].startswith("quatanim"))["keys"]
        <= next(r for r in rows if r["file"] == f and r["tool"].startswith("gltf-transform best"))[
            "keys"
        ]
        for f in {r["file"] for r in rows}
    )
    print(f"no more keys than gltf-transform's best on every file: {per_file_ok}")
    for name in CAPTURES:
        clip_rows = [r for r in rows if r["file"] == name]
        if clip_rows:
            qa = next(r for r in clip_rows if r["tool"].startswith("quatanim"))
            gt = next(r for r in clip_rows if r["tool"] == "gltf-transform resample")
            print(
                f"{name} wall time (one run): quatanim {qa['wall_s']:.2f} s vs gltf-transform "
                f"{gt['wall_s']:.2f} s (ratio {qa['wall_s'] / gt['wall_s']:.2f})"
            )
    speed = speed_table(files, out_dir, args.repeat) if not args.quick else []
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "speed": speed}, indent=1) + "\n")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
