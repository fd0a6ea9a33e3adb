"""Bytes benchmark (issue #10): animation bytes of quatanim's ``--compress`` modes against
gltfpack's and gltf-transform's best settings within the tolerance, measured the same way.

Run: ``.venv/bin/python bench/bench_bytes.py [--json FILE]`` (``make bench`` runs it).

Files: Fox, CesiumMan, BrainStem (tests/assets) and two generated capture clips at 120 fps
(31 joints x 1200 frames, smooth; 30 joints x 961 frames with 0.02° sensor noise).

Tools, every one on the same files in one run:

- quatanim ``resample --tolerance 0.1`` with ``--compress none``, ``quantize``, ``meshopt``
  (EXT) and ``meshopt --meshopt-extension khr``;
- gltfpack swept over ``-af 0/30/60`` x ``-ar 10..16``, with and without ``-cc`` (``-kn``
  always, so that nodes without a mesh keep their tracks); its best setting within the
  tolerance, with ``-cc`` and without;
- gltf-transform ``resample --tolerance T`` (a sweep) then ``quantize`` or ``meshopt``: its
  best within the tolerance for each.

Measured alike for every output: **animation bytes** = the buffer views only animation
samplers use, as stored (`quatanim.io.gltf_bytes.animation_bytes`; compressed length for
meshopt views), and the **max error** by one evaluator that reads every file (the source
too) with three.js's GLTFLoader and MeshoptDecoder (tools/three_tracks.mjs, not quatanim's
reader) and samples every rotation channel of the source at 2,000 times over its key range
by the glTF spec's sampler semantics, written here (slerp on the shortest arc, steps,
normalized Hermite): the angle between source and output. A channel a tool left out is
compared with its node's own rotation.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from quatanim import convert, quat  # noqa: E402
from quatanim.io.gltf_bytes import animation_bytes  # noqa: E402
from quatanim.io.gltf_doc import GltfDocument, load_gltf  # noqa: E402
from quatanim.io.gltf_write import encode_clips  # noqa: E402
from quatanim.model import Clip, Track  # noqa: E402

ASSETS = ROOT / "tests" / "assets"
BIN = ROOT / "node_modules" / ".bin"
QUATANIM = str(ROOT / ".venv" / "bin" / "quatanim")
TOLERANCE_DEG = 0.1
SAMPLES = 2000
GT_SWEEP = [1e-4, 2e-4, 5e-4, 1e-3, 2e-3, 5e-3]
QUATANIM_MODES = {
    "none": [],
    "quantize": ["--compress", "quantize"],
    "meshopt": ["--compress", "meshopt"],
    "meshopt khr": ["--compress", "meshopt", "--meshopt-extension", "khr"],
}


def make_capture(
    path: Path, joints: int, frames: int, fps: float, seed: int, noise_deg: float
) -> None:
    """Capture-like motion (as bench_resample's large clip): per joint and axis three
    sines of 0.1-2 Hz and 2-40°, plus Gaussian sensor noise; one shared time accessor."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / fps
    tracks = []
    for j in range(joints):
        angles = np.zeros((frames, 3))
        for axis in range(3):
            for _ in range(3):
                freq = rng.uniform(0.1, 2.0)
                amp = math.radians(rng.uniform(2.0, 40.0))
                angles[:, axis] += amp * np.sin(2 * math.pi * freq * t + rng.uniform(0, 6.3))
        if noise_deg:
            angles += math.radians(noise_deg) * rng.standard_normal((frames, 3))
        q, _ = quat.fix_signs(convert.quat_from_euler(angles, "ZXY"))
        tracks.append(Track(f"joint{j:03d}", "rotation", t, q, node=j))
    doc = GltfDocument(
        json={
            "asset": {"version": "2.0", "generator": "quatanim bench"},
            "scene": 0,
            "scenes": [{"nodes": list(range(joints))}],
            "nodes": [{"name": f"joint{j:03d}"} for j in range(joints)],
        },
        buffers=[],
    )
    doc.json["animations"] = encode_clips(doc, [Clip("capture", tracks)], {})
    doc.save(str(path))


# -- the evaluator ------------------------------------------------------------------------------
def read_three(files: list[Path]) -> dict[str, dict]:
    """Every file's tracks as three.js decodes them (tools/three_tracks.mjs)."""
    out: dict[str, dict] = {}
    for start in range(0, len(files), 40):
        chunk = [str(f) for f in files[start : start + 40]]
        proc = subprocess.run(
            ["node", str(ROOT / "tools" / "three_tracks.mjs"), *chunk],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr.strip()[-1500:])
        for line in proc.stdout.splitlines():
            doc = json.loads(line)
            out[doc["file"]] = doc
    return out


def _unit(q: np.ndarray) -> np.ndarray:
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def sample_rotation(track: dict, t: np.ndarray) -> np.ndarray:
    """The glTF spec's sampler on a rotation track at times `t` (clamped to its range)."""
    times = np.asarray(track["times"], dtype=np.float64)
    vals = np.asarray(track["values"], dtype=np.float64)
    n = len(times)
    interp = track["interpolation"]
    if interp == "CUBICSPLINE":
        data = vals.reshape(n, 3, 4)
        keys = data[:, 1]
    else:
        keys = vals.reshape(n, 4)
    if n == 1:
        return np.broadcast_to(_unit(keys[0]), (len(t), 4)).copy()
    tc = np.clip(t, times[0], times[-1])
    i = np.clip(np.searchsorted(times, tc, side="right") - 1, 0, n - 2)
    span = times[i + 1] - times[i]
    u = (tc - times[i]) / span
    if interp == "STEP":
        out = np.where((tc >= times[-1])[:, None], keys[-1], keys[i])
        return _unit(out)
    if interp == "CUBICSPLINE":
        u2, u3 = u * u, u * u * u
        h00, h10 = 2 * u3 - 3 * u2 + 1, (u3 - 2 * u2 + u) * span
        h01, h11 = -2 * u3 + 3 * u2, (u3 - u2) * span
        out = (
            h00[:, None] * data[i, 1]
            + h10[:, None] * data[i, 2]
            + h01[:, None] * data[i + 1, 1]
            + h11[:, None] * data[i + 1, 0]
        )
        return _unit(out)
    a, b = keys[i], keys[i + 1]
    dot = np.sum(a * b, axis=1)
    sign = np.where(dot < 0, -1.0, 1.0)
    theta = np.arccos(np.clip(np.abs(dot), -1, 1))
    st = np.sin(theta)
    small = st < 1e-9
    w0 = np.where(small, 1 - u, np.sin((1 - u) * theta) / np.where(small, 1, st))
    w1 = np.where(small, u, np.sin(u * theta) / np.where(small, 1, st)) * sign
    return _unit(w0[:, None] * a + w1[:, None] * b)


def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) between unit quaternions, as 4 atan2(|a-b|, |a+b|) (sign-free)."""
    d = np.minimum(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))
    s = np.maximum(np.linalg.norm(a - b, axis=1), np.linalg.norm(a + b, axis=1))
    return np.degrees(4 * np.arctan2(d, s))


def rotation_channels(doc: dict) -> dict[tuple[str, str], dict]:
    out = {}
    for clip in doc["clips"]:
        for track in clip["tracks"]:
            if track["property"] == "quaternion":
                name = track["nodeName"] if track["nodeName"] is not None else f"#{track['node']}"
                out[(clip["name"], name)] = track
    return out


def max_error(src: dict, out: dict) -> float:
    a, b = rotation_channels(src), rotation_channels(out)
    rest = {
        (r["name"] if r["name"] is not None else f"#{i}"): np.asarray(r["quaternion"])
        for i, r in out.get("rest", {}).items()
    }
    worst = 0.0
    for key, ta in a.items():
        times = np.asarray(ta["times"])
        t = np.linspace(times[0], times[-1], SAMPLES)
        va = sample_rotation(ta, t)
        tb = b.get(key)
        if tb is None:
            if key[1] not in rest:
                return math.inf  # the channel's node is gone
            vb = np.broadcast_to(_unit(rest[key[1]]), va.shape)
        else:
            vb = sample_rotation(tb, t)
        worst = max(worst, float(angle(va, vb).max()))
    return worst


# -- runs --------------------------------------------------------------------------------------
def run(cmd: list[str]) -> float:
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()[-800:]}")
    return time.perf_counter() - start


def runs_for(src: Path, out_dir: Path) -> list[dict]:
    """Every command of the run for one source: tool family, setting, command, output."""
    stem = src.stem
    rows = []
    for mode, flags in QUATANIM_MODES.items():
        out = out_dir / f"{stem}.qa-{mode.replace(' ', '-')}.glb"
        cmd = [QUATANIM, "-q", "resample", str(src), "-o", str(out), "--tolerance", "0.1", *flags]
        rows.append(
            {"family": f"quatanim {mode}", "setting": " ".join(flags), "cmd": [cmd], "out": out}
        )
    gp = str(BIN / "gltfpack")
    for cc in (True, False):
        for af in (0, 30, 60):
            for ar in range(10, 17):
                tag = f"af{af}-ar{ar}{'-cc' if cc else ''}"
                out = out_dir / f"{stem}.gp-{tag}.glb"
                args = ["-af", str(af), "-ar", str(ar), "-kn"] + (["-cc"] if cc else [])
                rows.append(
                    {
                        "family": "gltfpack -cc" if cc else "gltfpack",
                        "setting": " ".join(args),
                        "cmd": [[gp, "-i", str(src), "-o", str(out), *args]],
                        "out": out,
                    }
                )
    gt = str(BIN / "gltf-transform")
    for tol in GT_SWEEP:
        mid = out_dir / f"{stem}.gt-r{tol:g}.glb"
        for step in ("quantize", "meshopt"):
            out = out_dir / f"{stem}.gt-r{tol:g}-{step}.glb"
            rows.append(
                {
                    "family": f"gltf-transform resample+{step}",
                    "setting": f"--tolerance {tol:g}",
                    "cmd": [
                        [gt, "resample", str(src), str(mid), "--tolerance", f"{tol:g}"],
                        [gt, step, str(mid), str(out)],
                    ],
                    "out": out,
                }
            )
    return rows


def execute(row: dict) -> dict:
    wall = 0.0
    try:
        for cmd in row["cmd"]:
            wall += run(cmd)
        row["wall"] = wall
        row["bytes"] = animation_bytes(load_gltf(row["out"])).total
        row["hash"] = hashlib.sha256(Path(row["out"]).read_bytes()).hexdigest()
    except (RuntimeError, OSError) as exc:
        row["failed"] = str(exc)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="also write every row as JSON here")
    args = parser.parse_args()
    out_dir = Path(tempfile.mkdtemp(prefix="quatanim-bytes-"))
    smooth = out_dir / "capture_smooth_31j_120fps.glb"
    noisy = out_dir / "capture_noisy_30j_120fps.glb"
    make_capture(smooth, 31, 1200, 120.0, seed=11, noise_deg=0.0)
    make_capture(noisy, 30, 961, 120.0, seed=12, noise_deg=0.02)
    files = [
        ASSETS / "Fox" / "Fox.glb",
        ASSETS / "CesiumMan" / "CesiumMan.glb",
        ASSETS / "BrainStem" / "BrainStem.threejs-reexport.glb",
        smooth,
        noisy,
    ]
    node = subprocess.run(["node", "--version"], capture_output=True, text=True).stdout.strip()
    print(f"# bench_bytes: {' '.join(sys.argv)}  (outputs in {out_dir})")
    print(f"# node {node}, tolerance {TOLERANCE_DEG}°, {SAMPLES} samples per channel")
    started = time.perf_counter()
    all_rows: list[dict] = []
    for src in files:
        rows = runs_for(src, out_dir)
        with ThreadPoolExecutor(max_workers=2) as pool:
            rows = list(pool.map(execute, rows))
        done = [r for r in rows if "bytes" in r]
        unique: dict[str, Path] = {}
        for r in done:
            unique.setdefault(r["hash"], r["out"])
        decoded = read_three([src, *unique.values()])
        source = decoded[str(src)]
        errors = {h: max_error(source, decoded[str(p)]) for h, p in unique.items()}
        for r in done:
            r["max_err"] = errors[r["hash"]]
            if "error" in decoded[str(unique[r["hash"]])]:
                r["max_err"] = math.inf
        for r in rows:
            r["file"] = src.name
            r["source_bytes"] = animation_bytes(load_gltf(src)).total
        all_rows.extend(rows)
    report(all_rows, files)
    print(f"\nwall time {time.perf_counter() - started:.0f} s")
    if args.json:
        keep = [
            {k: (str(v) if isinstance(v, Path) else v) for k, v in r.items() if k != "cmd"}
            for r in all_rows
        ]
        args.json.write_text(json.dumps(keep, indent=1) + "\n")


def best(rows: list[dict], family: str) -> dict | None:
    fit = [
        r
        for r in rows
        if r["family"] == family and r.get("max_err", math.inf) <= TOLERANCE_DEG + 1e-9
    ]
    return min(fit, key=lambda r: (r["bytes"], r["max_err"])) if fit else None


def report(rows: list[dict], files: list[Path]) -> None:
    families = [
        "quatanim none",
        "quatanim quantize",
        "quatanim meshopt",
        "quatanim meshopt khr",
        "gltfpack -cc",
        "gltfpack",
        "gltf-transform resample+quantize",
        "gltf-transform resample+meshopt",
    ]
    table: dict[str, dict[str, dict | None]] = {}
    for src in files:
        mine = [r for r in rows if r["file"] == src.name]
        table[src.name] = {f: best(mine, f) for f in families}
    print(
        "\n## Animation bytes (max error °) per file; peers: their best setting within "
        f"{TOLERANCE_DEG}°"
    )
    head = ["file", "source"] + families
    print("| " + " | ".join(head) + " |")
    print("|---|" + "---:|" * (len(head) - 1))
    for src in files:
        cells = [src.name, f"{next(r['source_bytes'] for r in rows if r['file'] == src.name):,}"]
        for f in families:
            r = table[src.name][f]
            if r is None:
                cells.append("none within")
            elif f.startswith("quatanim"):
                cells.append(f"{r['bytes']:,} ({r['max_err']:.3f})")
            else:
                cells.append(f"{r['bytes']:,} ({r['max_err']:.3f}) `{r['setting']}`")
        print("| " + " | ".join(cells) + " |")

    def total(f: str) -> int | None:
        vals = [table[s.name][f] for s in files]
        return None if any(v is None for v in vals) else sum(v["bytes"] for v in vals)  # type: ignore[index]

    print("\n## Targets (totals over the files, same run)")
    checks = [
        ("quatanim meshopt", "gltfpack -cc", 0.9),
        ("quatanim meshopt khr", "gltfpack -cc", None),
        ("quatanim quantize", "gltfpack", 0.85),
        ("quatanim meshopt", "gltf-transform resample+meshopt", None),
        ("quatanim quantize", "gltf-transform resample+quantize", None),
    ]
    for mine, peer, target in checks:
        a, b = total(mine), total(peer)
        if a is None or b is None:
            print(f"- {mine} vs {peer}: not comparable (a setting within the tolerance missing)")
            continue
        larger = [
            s.name for s in files if table[s.name][mine]["bytes"] > table[s.name][peer]["bytes"]
        ]  # type: ignore[index]
        goal = f" (target <= {target})" if target else ""
        print(
            f"- {mine} {a:,} / {peer} best {b:,} = {a / b:.3f}{goal}; files larger than the "
            f"peer's best on them: {', '.join(larger) or 'none'}"
        )
    worst = max(
        (
            table[s.name][f]["max_err"]
            for s in files
            for f in families[:4]
            if table[s.name][f] is not None
        ),
        default=math.nan,
    )
    print(
        f"- largest measured error of any quatanim output: {worst:.4f}° "
        f"(tolerance {TOLERANCE_DEG}°)"
    )
    print("\n## Commands (SRC, OUT: each file; every setting of a sweep run the same way)")
    print(
        "- quatanim: `quatanim resample SRC -o OUT --tolerance 0.1 [--compress quantize | "
        "--compress meshopt [--meshopt-extension khr]]`"
    )
    print("- gltfpack: `gltfpack -i SRC -o OUT -af {0,30,60} -ar {10..16} -kn [-cc]`")
    print(
        f"- gltf-transform: `gltf-transform resample SRC MID --tolerance "
        f"{{{','.join(f'{t:g}' for t in GT_SWEEP)}}}` then `gltf-transform quantize|meshopt "
        "MID OUT`"
    )


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
