"""Distance benchmark (issue #11): keys and bytes at the same displacement of the posed model.

Run: ``.venv/bin/python bench/bench_distance.py [--quick]`` (``make bench`` runs it).

For Fox, CesiumMan, BrainStem (tests/assets) and two generated 120 fps captures on the CMU
skeleton of tests/assets/bvh (one smooth, one with sensor noise; a skinned stick figure),
at distance tolerances of 0.1% and 0.01% of the model's size:

- quatanim ``--distance-tolerance``;
- quatanim ``--tolerance`` at the largest angle whose *measured* displacement is within
  the distance mode's measured displacement (bisection);
- gltf-transform ``resample`` and gltfpack (``-kn -ac -noq``, ``-af 0/30/60`` × ``-ar
  12/14/16``) at their best settings (fewest rotation keys) within that displacement;
- compressed: quatanim ``--distance-tolerance --compress meshopt`` against gltfpack ``-kn
  -cc`` (``-af 0/30/60`` × ``-ar 10..16``) at its smallest animation bytes (as stored:
  compressed views at their compressed length) within the same measured displacement; and
  the same with ``--meshopt-extension khr`` against gltfpack ``-cz`` (KHR_meshopt_compression,
  the codec's version 1, on both sides).

One evaluator measures every output, independent of the certificate: the source model
posed by the output's tracks (matched to the source's nodes by name) on a dense grid (every
key time of both and 8 points per interval). The measured displacement is over what
``--distance-tolerance`` bounds: (a fixed sample of) every skinned vertex by linear blend
skinning, the vertices of meshes on nodes, and shell points around the nodes without
geometry. ACL-style figures come from shell points around every joint, as ACL places
them: the max and 99th percentile displacement over every joint and sample, and the
compression ratio against 10 float32 per joint per frame (the raw size ACL uses).
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from bench_bytes import run  # noqa: E402  (one way of timing a command for every bench)

from quatanim import kinematics, posed  # noqa: E402
from quatanim.io.gltf_bodies import read_bodies  # noqa: E402
from quatanim.io.gltf_doc import load_gltf  # noqa: E402
from quatanim.io.gltf_read import read_clips, read_skeleton  # noqa: E402
from quatanim.model import Clip, Track  # noqa: E402

ASSETS = ROOT / "tests" / "assets"
BIN = ROOT / "node_modules" / ".bin"
QUATANIM = [str(ROOT / ".venv" / "bin" / "quatanim"), "-q"]
SHARES = (0.001, 0.0001)  # of the model size
VERTICES = 600  # skinned vertices sampled per primitive by the evaluator


def make_capture(path: Path, *, noise_deg: float, seconds: float = 8.0, seed: int = 3) -> None:
    """A 120 fps capture on the CMU skeleton: smooth sines per joint and axis (plus sensor
    noise), root translation, written as a glTF with a skinned stick figure."""
    from quatanim import convert, quat
    from quatanim.io.bvh_read import read_bvh
    from quatanim.io.scene import build_skeleton_scene

    _, bvh = read_bvh(ASSETS / "bvh" / "cmu_01_01.bvh")
    skeleton = bvh.skeleton
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * 120)) / 120.0
    tracks = []
    for joint in skeleton.joints:
        if joint.end_site:
            continue
        angles = np.zeros((t.size, 3))
        for axis in range(3):
            for _ in range(2):
                freq, amp = rng.uniform(0.2, 1.5), math.radians(rng.uniform(2.0, 25.0))
                angles[:, axis] += amp * np.sin(2 * math.pi * freq * t + rng.uniform(0, 6.3))
        angles += math.radians(noise_deg) * rng.standard_normal(angles.shape)
        q, _ = quat.fix_signs(convert.quat_from_euler(angles, "ZXY"))
        tracks.append(Track(joint.name, "rotation", t, q))
    root = skeleton.joints[0]
    walk = np.stack([0.6 * t, 0.02 * np.sin(4 * t), np.zeros_like(t)], axis=1)
    tracks.append(Track(root.name, "translation", t, root.translation + walk))
    clip = Clip("capture", tracks)
    build_skeleton_scene([clip], skeleton, "capture").save(str(path))


class Evaluator:
    """The source model (nodes, skins, shells) posed by any output's tracks."""

    def __init__(self, path: Path) -> None:
        doc = load_gltf(path)
        self.skeleton = read_skeleton(doc)
        bodies = read_bodies(doc, self.skeleton)
        self.size = bodies.size
        self.shell = 0.01 * self.size
        # What --distance-tolerance bounds: skinned vertices, meshes on nodes, and shell
        # points around the nodes without geometry (ACL's figures take every joint's).
        self.shell_joints = np.flatnonzero(np.asarray(bodies.kind) == "shell")
        self.rigid = bodies.rigid
        rng = np.random.default_rng(0)
        self.skins = []
        for skin in bodies.skinned:
            pick = rng.permutation(skin.positions.shape[0])[:VERTICES]
            self.skins.append(
                posed.SkinnedVertices(
                    skin.positions[pick], skin.joints[pick], skin.weights[pick], skin.inverse_bind
                )
            )
        self.source = read_clips(doc)
        self.names = {j.name: j for j in self.skeleton.joints}

    def bind(self, path: Path) -> list[Clip]:
        """An output's clips, their tracks re-bound to the source's nodes by node name."""
        doc = load_gltf(path)
        nodes = doc.items("nodes")
        out = []
        for clip in read_clips(doc):
            tracks = []
            for t in clip.tracks:
                name = nodes[t.node].get("name") if t.node is not None else t.target
                joint = self.names.get(name)
                if joint is not None:
                    tracks.append(
                        Track(joint.name, t.path, t.times, t.values, t.interpolation, joint.node)
                    )
            out.append(Clip(clip.name, tracks, clip.source_index))
        return out

    def displacement(self, path: Path) -> tuple[float, float, float]:
        """(max displacement of what --distance-tolerance bounds: skinned vertices, mesh
        vertices and the shell points of nodes without geometry; ACL's max and 99th
        percentile at shell points around every joint) of an output against the source."""
        outputs = {c.name: c for c in self.bind(path)}
        worst = shell_max = 0.0
        shell_all = []
        points = np.concatenate([np.eye(3), -np.eye(3)]) * self.shell
        for src in self.source:
            out = outputs.get(src.name, Clip(src.name, []))
            keys = posed.key_times([src, out])
            u = np.arange(8) / 8
            t = np.append((keys[:-1, None] + np.diff(keys)[:, None] * u).ravel(), keys[-1])
            if t.size > 6000:
                t = t[np.linspace(0, t.size - 1, 6000).astype(int)]
            for chunk in np.array_split(t, max(1, t.size // 500)):
                a = kinematics.world_transforms(self.skeleton, src, chunk)
                b = kinematics.world_transforms(self.skeleton, out, chunk)
                for skin in self.skins:
                    moved = posed.skin_displacements(
                        skin, a.world_position, a.world_matrix, b.world_position, b.world_matrix
                    )
                    worst = max(worst, float(moved.max()))
                sa = a.world_position[:, :, None] + np.einsum(
                    "jmik,pk->jmpi", a.world_matrix, points
                )
                sb = b.world_position[:, :, None] + np.einsum(
                    "jmik,pk->jmpi", b.world_matrix, points
                )
                d = np.linalg.norm(sa - sb, axis=-1).max(axis=2)  # (J, m)
                shell_all.append(d.ravel())
                shell_max = max(shell_max, float(d.max()))
                if self.shell_joints.size:
                    worst = max(worst, float(d[self.shell_joints].max()))
                for j, verts in self.rigid.items():
                    pa = a.world_position[j][:, None] + np.einsum(
                        "mik,nk->mni", a.world_matrix[j], verts
                    )
                    pb = b.world_position[j][:, None] + np.einsum(
                        "mik,nk->mni", b.world_matrix[j], verts
                    )
                    worst = max(worst, float(np.linalg.norm(pa - pb, axis=-1).max()))
        p99 = float(np.percentile(np.concatenate(shell_all), 99)) if shell_all else 0.0
        return worst, shell_max, p99


def rotation_keys(path: Path) -> int:
    return sum(
        t.key_count for c in read_clips(load_gltf(path)) for t in c.tracks if t.path == "rotation"
    )


def animation_bytes(path: Path) -> int:
    """Bytes of the animation samplers' accessors as stored (compressed views at their
    compressed length): `quatanim.io.gltf_bytes.animation_bytes`."""
    from quatanim.io.gltf_bytes import animation_bytes as stored

    return stored(load_gltf(path)).total


def row(
    ev: Evaluator, src: Path, share: float, raw: int, tool: str, out: Path, seconds: float
) -> tuple[int, int, float]:
    """Print one table row for an output; returns (rotation keys, bytes, measured max)."""
    keys, size = rotation_keys(out), animation_bytes(out)
    worst, shell, p99 = ev.displacement(out)
    print(
        f"| {src.stem} | {100 * share:g} | {tool} | {keys} | {size} | "
        f"{100 * worst / ev.size:.4f} | {100 * shell / ev.size:.4f} / "
        f"{100 * p99 / ev.size:.4f} | {raw / max(size, 1):.1f} | {seconds:.2f} |"
    )
    sys.stdout.flush()
    return keys, size, worst


def raw_bytes(path: Path) -> int:
    """ACL's raw size: 10 float32 (rotation, translation, scale) per joint per frame."""
    doc = load_gltf(path)
    clips = read_clips(doc)
    joints = len(read_skeleton(doc).joints)
    frames = sum(max(t.key_count for t in c.tracks) for c in clips if c.tracks)
    return 40 * joints * frames


#: The meshopt extensions compared: (name, gltfpack's flag for it).
EXTENSIONS = (("EXT", "-cc"), ("KHR", "-cz"))
#: gltfpack's displacement per (file, -af, -ar): its -cc and -cz outputs decode to the same
#: keys (the codec is lossless), so each setting is measured once.
_PACKED: dict[tuple[str, int, int], float] = {}


def compressed_row(
    ev: Evaluator,
    src: Path,
    share: float,
    raw: int,
    pct: str,
    out_dir: Path,
    ext: str,
    flag: str,
) -> tuple[int, int | None]:
    """quatanim --distance-tolerance --compress meshopt with extension `ext`, and gltfpack's
    smallest `flag` output (-kn, -af 0/30/60 x -ar 10..16) within its measured displacement:
    (quatanim's animation bytes, gltfpack's or None)."""
    gp = str(BIN / "gltfpack")
    out = out_dir / f"{src.stem}.d{share:g}.meshopt-{ext}.glb"
    cmd = QUATANIM + ["resample", str(src), "-o", str(out), "--distance-tolerance", pct]
    cmd += ["--compress", "meshopt", "--meshopt-extension", ext.lower()]
    wall = run(cmd)
    tool = f"quatanim --distance-tolerance --compress meshopt --meshopt-extension {ext.lower()}"
    _, c_bytes, c_worst = row(ev, src, share, raw, tool, out, wall)
    packed = []
    for af in (0, 30, 60):
        for ar in range(10, 17):
            cand = out_dir / f"{src.stem}.gp{flag}{af}.{ar}.glb"
            run([gp, "-i", str(src), "-o", str(cand), "-kn", flag, "-af", str(af), "-ar", str(ar)])
            key = (str(src), af, ar)
            if key not in _PACKED:
                _PACKED[key] = ev.displacement(cand)[0]
            if _PACKED[key] <= c_worst:
                packed.append((animation_bytes(cand), f"gltfpack {flag} -af {af} -ar {ar}"))
    if packed:
        b, best = min(packed)
        print(f"| {src.stem} | {100 * share:g} | {best} (best within) | | {b} | | | | |")
        return c_bytes, b
    print(f"| {src.stem} | {100 * share:g} | gltfpack {flag}: no setting within | | | | | | |")
    return c_bytes, None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="Fox and CesiumMan only")
    args = parser.parse_args()
    out_dir = Path(tempfile.mkdtemp(prefix="quatanim-bench-distance-"))
    files = [ASSETS / "Fox" / "Fox.glb", ASSETS / "CesiumMan" / "CesiumMan.glb"]
    if not args.quick:
        files.append(ASSETS / "BrainStem" / "BrainStem.threejs-reexport.glb")
        for name, noise in (("capture_smooth", 0.0), ("capture_noisy", 0.05)):
            path = out_dir / f"{name}.glb"
            make_capture(path, noise_deg=noise)
            files.append(path)
    print(f"# bench_distance: {' '.join(sys.argv)}  (outputs in {out_dir})")
    print(
        "\n| file | D (% size) | tool | rot keys | anim bytes | measured max (% size) | "
        "shell max / p99 (% size) | ratio vs raw | s |"
    )
    print("|---|---:|---|---:|---:|---:|---:|---:|---:|")
    summary = []
    squeezed: dict[str, list[tuple[str, float, int, int | None]]] = {}
    gt, gp = str(BIN / "gltf-transform"), str(BIN / "gltfpack")
    for src in files:
        ev = Evaluator(src)
        raw = raw_bytes(src)
        for share in SHARES:
            pct = f"{100 * share:g}%"

            out = out_dir / f"{src.stem}.d{share:g}.glb"
            wall = run(
                QUATANIM + ["resample", str(src), "-o", str(out), "--distance-tolerance", pct]
            )
            d_keys, d_bytes, d_worst = row(
                ev, src, share, raw, "quatanim --distance-tolerance", out, wall
            )
            # quatanim --tolerance: the largest angle within the same measured displacement.
            lo, hi, best = 1e-4, 5.0, None
            for _ in range(10):
                mid = math.sqrt(lo * hi)
                cand = out_dir / f"{src.stem}.t{share:g}.glb"
                run(QUATANIM + ["resample", str(src), "-o", str(cand), "--tolerance", f"{mid:.6g}"])
                if ev.displacement(cand)[0] <= d_worst:
                    lo, best = mid, (mid, rotation_keys(cand), animation_bytes(cand))
                else:
                    hi = mid
            if best is not None:
                u_keys = best[1]
                print(
                    f"| {src.stem} | {100 * share:g} | quatanim --tolerance {best[0]:.4g} | "
                    f"{best[1]} | {best[2]} | (same) | | | |"
                )
            else:
                u_keys = 0
            peers = []
            for tol in (1e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3):
                cand = out_dir / f"{src.stem}.gt{tol:g}.glb"
                run([gt, "resample", str(src), str(cand), "--tolerance", f"{tol:g}"])
                if ev.displacement(cand)[0] <= d_worst:
                    peers.append(
                        (
                            rotation_keys(cand),
                            animation_bytes(cand),
                            f"gltf-transform resample {tol:g}",
                        )
                    )
            for af in (0, 30, 60):
                for ar in (12, 14, 16):
                    cand = out_dir / f"{src.stem}.gp{af}.{ar}.glb"
                    cmd = [
                        gp,
                        "-i",
                        str(src),
                        "-o",
                        str(cand),
                        "-kn",
                        "-ac",
                        "-noq",
                        "-af",
                        str(af),
                    ]
                    run(cmd + ["-ar", str(ar)])
                    if ev.displacement(cand)[0] <= d_worst:
                        peers.append(
                            (
                                rotation_keys(cand),
                                animation_bytes(cand),
                                f"gltfpack -af {af} -ar {ar}",
                            )
                        )
            for name in ("gltf-transform", "gltfpack"):
                mine = [p for p in peers if p[2].startswith(name)]
                if mine:
                    k, b, tool = min(mine)
                    print(
                        f"| {src.stem} | {100 * share:g} | {tool} (best within) | {k} | {b} "
                        "| | | | |"
                    )
                else:
                    print(
                        f"| {src.stem} | {100 * share:g} | {name}: no setting within | | | | | | |"
                    )
            summary.append((src.stem, share, d_keys, u_keys, d_bytes))
            # Compressed: quatanim --distance-tolerance --compress meshopt against gltfpack's
            # smallest output within the same measured displacement, for each meshopt
            # extension: EXT (codec version 0; gltfpack -cc) and KHR (version 1; -cz).
            for ext, flag in EXTENSIONS:
                got = compressed_row(ev, src, share, raw, pct, out_dir, ext, flag)
                squeezed.setdefault(ext, []).append((src.stem, share, *got))
    print("\n| file | D | distance keys / uniform-angle keys |")
    print("|---|---:|---:|")
    for stem, share, d, u, _ in summary:
        print(f"| {stem} | {100 * share:g}% | {d / u if u else float('nan'):.3f} |")
    total_d = sum(s[2] for s in summary)
    total_u = sum(s[3] for s in summary if s[3])
    print(
        f"\ntotal rotation keys: distance {total_d}, uniform angle {total_u} "
        f"({total_d / max(total_u, 1):.3f}x)"
    )
    for ext, flag in EXTENSIONS:
        print(
            f"\n| file | D | {ext}_meshopt_compression bytes: quatanim --distance-tolerance"
            f" / gltfpack {flag} best |"
        )
        print("|---|---:|---:|")
        for stem, share, mine, theirs in squeezed.get(ext, []):
            ratio = f"{mine / theirs:.3f}" if theirs else "gltfpack: none within"
            print(f"| {stem} | {100 * share:g}% | {ratio} |")
        paired = [(m, t) for _, _, m, t in squeezed.get(ext, []) if t]
        if paired:
            mine_total, theirs_total = sum(m for m, _ in paired), sum(t for _, t in paired)
            print(
                f"\ntotal {ext} meshopt bytes: quatanim {mine_total}, gltfpack {flag} "
                f"{theirs_total} ({mine_total / theirs_total:.3f}x)"
            )


if __name__ == "__main__":
    main()
