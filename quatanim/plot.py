"""`quatanim plot`: look at rotation channels instead of reading numbers.

One figure per animation, a grid of rotation channels. Each panel shows the angular speed
(deg/s) of the source curve over time, the key times (ticks along the bottom; those of the
`--compare` file along the top), and with ``--compare`` the angle (degrees) between the two
files' curves on a second axis. matplotlib (the ``plot`` extra) is imported here only.

With a `displacement` function (``--compare --displacement``), a panel across the top
shows, over the whole animation, how far the posed model moves between the two files: the
largest displacement of an actual point (every skinned and mesh vertex and shell point,
measured at each sample time) and the largest per-joint ball bound ``d_j(t)`` the
certificate samples (`quatanim.compare.displacement_curve`), with the tolerance when given.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

import numpy as np

from quatanim import interp, limits, quat
from quatanim.errors import OptionError, QuatanimError
from quatanim.model import Clip, Track

#: Curve samples per second of animation, and at most (see `quatanim.limits`).
SAMPLES_PER_SECOND = limits.PLOT_SAMPLES_PER_SECOND
MAX_SAMPLES = limits.PLOT_MAX_SAMPLES
#: The displacement panel evaluates at most about this many points x times (so a model of
#: many vertices is sampled more coarsely; never fewer than `limits.PLOT_MIN_SAMPLES`).
DISPLACEMENT_WORK = 2_000_000

#: (clip, times) -> (measured (m,), ball bound (m,)), or None for a clip with no counterpart.
DisplacementFunction = Callable[[Clip, np.ndarray], "tuple[np.ndarray, np.ndarray] | None"]


def _matplotlib() -> Any:
    try:
        import matplotlib
    except ImportError:
        raise QuatanimError(
            "plotting needs matplotlib, which is not installed: pip install 'quatanim[plot]'"
        ) from None
    matplotlib.use("Agg")
    matplotlib.rcParams["svg.hashsalt"] = "quatanim"  # deterministic SVG ids
    import matplotlib.pyplot as plt

    return plt


def _curve(track: Track, t: np.ndarray) -> np.ndarray:
    return interp.sample_track(track.times, track.values, track.interpolation, t, path="rotation")


def _speed(track: Track, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (deg/s) of the curve between consecutive samples at times `t`
    (strictly increasing), at the midpoints."""
    return 0.5 * (t[1:] + t[:-1]), np.degrees(interp.angular_speed(t, _curve(track, t)))


def output_paths(output: str, clips: list[Clip]) -> list[str]:
    """`output` for one animation; ``stem-<name>.ext`` per animation for several."""
    if len(clips) == 1:
        return [output]
    stem, ext = os.path.splitext(output)
    names = []
    for i, clip in enumerate(clips):
        label = clip.name or f"animation{clip.source_index if clip.source_index is not None else i}"
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in label)
        names.append(f"{stem}-{safe}{ext}")
    return names


def check_image_path(output: str) -> None:
    """The image types `plot_clips` writes: .png or .svg (else a usage error)."""
    ext = os.path.splitext(output)[1].lower()
    if ext not in (".png", ".svg"):
        raise OptionError(f"{output}: unknown image type {ext or '(none)'}; expected .png or .svg")


def plot_clips(
    clips: list[Clip],
    output: str,
    *,
    compare: list[Clip] | None = None,
    channel: str | None = None,
    title: str = "",
    compare_label: str = "compare",
    displacement: DisplacementFunction | None = None,
    points: int = 1,
    tolerance: float | None = None,
    source: str | None = None,
    compare_source: str | None = None,
) -> list[str]:
    """Draw one figure per clip (see the module docstring); returns the files written.

    `displacement` (with `points`, the number of points it measures, and the distance
    `tolerance` to draw, if any) adds the posed model's displacement panel. Errors name
    the files as `source` and `compare_source` (default: `title`, `compare_label`)."""
    where = source if source is not None else title
    other_where = compare_source if compare_source is not None else compare_label
    check_image_path(output)
    ext = os.path.splitext(output)[1].lower()
    plt = _matplotlib()
    from quatanim.io.atomic import write_files_atomically

    by_name = {(c.name, c.source_index): c for c in compare or []}

    def selected(clip: Clip) -> list[Track]:
        return [
            t
            for t in clip.tracks
            if t.path == "rotation" and (channel is None or t.target == channel)
        ]

    if not any(selected(c) for c in clips):
        named = f" named {channel!r}" if channel else ""
        if len(clips) == 1:
            raise QuatanimError(
                f"{where}: animation {clips[0].label!r} has no rotation channel{named}"
            )
        raise QuatanimError(f"{where}: no animation has a rotation channel{named}")
    clips = [c for c in clips if selected(c)]  # animations without rotations are skipped

    def counterpart(clip: Clip) -> dict[tuple[str, str], Track]:
        other = by_name.get((clip.name, clip.source_index)) or next(
            (c for c in compare or [] if c.name == clip.name), None
        )
        return {(t.target, t.path): t for t in other.tracks} if other else {}

    if compare is not None and not any(
        (t.target, t.path) in counterpart(c) for c in clips for t in selected(c)
    ):
        raise QuatanimError(
            f"{where}: {other_where} has no rotation channel of the same animation and node "
            "name as this file's; expected the file it was made from or made into"
        )
    written = []
    for clip, path in zip(clips, output_paths(output, clips), strict=True):
        tracks = selected(clip)
        other_tracks = counterpart(clip)
        cols = min(4, len(tracks))
        rows = math.ceil(len(tracks) / cols)
        moved = displacement(clip, _clip_grid(clip, points)) if displacement else None
        if moved is None:
            fig, axes = plt.subplots(
                rows, cols, figsize=(4.2 * cols, 2.8 * rows), squeeze=False, sharex=True
            )
        else:
            fig = plt.figure(figsize=(4.2 * max(cols, 2), 2.8 * rows + 3.2))
            grid_spec = fig.add_gridspec(rows + 1, cols, height_ratios=[1.3] + [1.0] * rows)
            top = fig.add_subplot(grid_spec[0, :])
            axes = np.empty((rows, cols), dtype=object)
            for r in range(rows):
                for c in range(cols):
                    axes[r, c] = fig.add_subplot(grid_spec[r + 1, c], sharex=top)
            _displacement_panel(
                top, _clip_grid(clip, points), moved, tolerance, compare_label, points
            )
        start = min(float(t.times[0]) for t in tracks)
        end = max(float(t.times[-1]) for t in tracks)
        n = limits.plot_samples(end - start)
        grid = np.linspace(start, end, n) if end > start else np.array([start, start + 1e-3])
        grid = np.unique(grid)  # a long time line at float precision may repeat samples
        for ax, track in zip(axes.flat, tracks, strict=False):
            mid, speed = _speed(track, grid)
            ax.plot(mid, speed, color="tab:blue", lw=1.0, label="angular speed (deg/s)")
            ax.set_title(track.target, fontsize=9)
            ax.grid(True, alpha=0.3)
            ax.set_ylabel("deg/s", fontsize=8)
            ax.tick_params(labelsize=7)
            ymax = max(float(speed.max()) if speed.size else 1.0, 1.0) * 1.1
            ax.set_ylim(0, ymax)
            ax.plot(
                track.times,
                np.full(track.key_count, 0.02 * ymax),
                "|",
                color="black",
                ms=6,
                label=f"keys ({track.key_count})",
            )
            cmp = other_tracks.get((track.target, track.path))
            if cmp is not None:
                ax.plot(
                    cmp.times,
                    np.full(cmp.key_count, 0.97 * ymax),
                    "|",
                    color="tab:red",
                    ms=6,
                    label=f"{compare_label} keys ({cmp.key_count})",
                )
                err_ax = ax.twinx()
                err = np.degrees(quat.angle_between(_curve(track, grid), _curve(cmp, grid)))
                err_ax.plot(grid, err, color="tab:orange", lw=0.9, label="error (deg)")
                err_ax.set_ylim(0, max(float(err.max()), 1e-6) * 1.2)
                err_ax.set_ylabel("error deg", fontsize=8, color="tab:orange")
                err_ax.tick_params(labelsize=7, colors="tab:orange")
        for ax in axes.flat[len(tracks) :]:
            ax.set_visible(False)
        for ax in axes[-1]:
            ax.set_xlabel("time (s)", fontsize=8)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        if other_tracks:
            from matplotlib.lines import Line2D

            handles.append(Line2D([], [], color="tab:orange"))
            labels.append("angle between the two (deg, right axis)")
        fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, frameon=False)
        name = clip.name or f"animation {clip.source_index}"
        fig.suptitle(f"{title} — {name}" if title else name, fontsize=11)
        fig.tight_layout(rect=(0, 0.06 if moved is None else 0.04, 1, 0.95))
        import io

        buf = io.BytesIO()
        metadata = {"Software": None} if ext == ".png" else {"Date": None, "Creator": None}
        fig.savefig(buf, format=ext[1:], dpi=110, metadata=metadata)
        plt.close(fig)
        write_files_atomically([(path, buf.getvalue())])
        written.append(path)
    return written


def _clip_grid(clip: Clip, points: int) -> np.ndarray:
    """Sample times over the whole clip for the displacement panel: `limits.plot_samples`,
    fewer when `points` points are measured at each (`DISPLACEMENT_WORK`)."""
    start = min(float(t.times[0]) for t in clip.tracks)
    end = max(float(t.times[-1]) for t in clip.tracks)
    n = min(
        limits.plot_samples(end - start),
        max(limits.PLOT_MIN_SAMPLES, DISPLACEMENT_WORK // max(points, 1)),
    )
    if not end > start:
        return np.array([start])
    return np.unique(np.linspace(start, end, n))


def _displacement_panel(
    ax: Any,
    grid: np.ndarray,
    moved: tuple[np.ndarray, np.ndarray],
    tolerance: float | None,
    label: str,
    points: int,
) -> None:
    """The posed model's displacement over time: measured points, ball bound, tolerance."""
    measured, ball = moved
    ax.plot(
        grid,
        measured,
        color="tab:green",
        lw=1.1,
        label=f"measured: largest displacement of the model's {points} points "
        f"(vertices, shell points) at {grid.size} times",
    )
    ax.plot(
        grid,
        ball,
        color="tab:purple",
        lw=0.8,
        ls="--",
        label="ball bound per joint, by balls around its points (what the certificate samples)",
    )
    top = max(float(ball.max()) if ball.size else 0.0, 1e-12)
    if tolerance is not None:
        ax.axhline(tolerance, color="tab:red", lw=1.0, label=f"tolerance {tolerance:.4g}")
        top = max(top, tolerance)
    ax.set_ylim(0, top * 1.15)
    ax.set_title(f"posed model: displacement vs {label}", fontsize=9)
    ax.set_ylabel("distance (scene units)", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=7)
    ax.legend(loc="upper right", fontsize=7, frameon=False)
