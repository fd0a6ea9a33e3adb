"""The `quatanim` command: thin click wrappers over `quatanim.pipeline`.

Each command parses its options, calls one library function, prints a summary on stderr
(data, if any, goes to stdout) and maps library errors to messages and exit codes:

====  =====================================================================
0     success
1     bad input, or the output could not be written (``Error: FILE:PLACE: what``)
2     usage error (unknown option, missing argument, conflicting options)
====  =====================================================================

Tracebacks are shown only with ``--debug``. Heavy modules are imported inside commands.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from quatanim import __version__

F = TypeVar("F", bound=Callable[..., Any])

CONTEXT_SETTINGS = {"help_option_names": ["-h", "--help"], "max_content_width": 100}


class _State:
    debug = False
    verbosity = 1  # 0 quiet, 1 normal, 2 verbose


def _log(message: str, level: int = 1) -> None:
    if _State.verbosity >= level:
        click.echo(message, err=True)


def handle_errors(func: F) -> F:
    """Turn library errors into ``Error: ...`` lines and exit codes (traceback with --debug)."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        from quatanim.errors import QuatanimError

        try:
            return func(*args, **kwargs)
        except QuatanimError as exc:
            if _State.debug:
                raise
            click.echo(f"Error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            click.echo("Error: interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]


@click.group(context_settings=CONTEXT_SETTINGS)
@click.version_option(__version__, "-V", "--version", prog_name="quatanim")
@click.option("--debug", is_flag=True, help="Show full tracebacks on errors.")
@click.option("-q", "--quiet", is_flag=True, help="Print only errors.")
@click.option("-v", "--verbose", is_flag=True, help="Print more detail on stderr.")
def main(debug: bool, quiet: bool, verbose: bool) -> None:
    """Keyframe animation with quaternions: CSV or glTF in, sign-fixed, resampled glTF out.

    Exit codes: 0 success, 1 bad input or unwritable output, 2 usage error.
    Run `quatanim COMMAND --help` for each command.
    """
    _State.debug = debug
    _State.verbosity = 0 if quiet else 2 if verbose else 1


@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    "output_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output file: .glb, .gltf (+ .bin next to it) or .csv.",
)
@click.option(
    "--order",
    default=None,
    help="Euler sequence of rx,ry,rz / e1,e2,e3 columns (CSV in) or of --rotation "
    "euler (CSV out): lowercase letters = extrinsic (fixed axes), uppercase = "
    "intrinsic, e.g. xyz, ZXY; or a preset: hpr, blender, maya, unity, three. "
    "[default: xyz]",
)
@click.option("--radians", is_flag=True, help="CSV angles are radians (default: degrees).")
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    help="Frames per second, required when the CSV has a 'frame' column.",
)
@click.option(
    "--target",
    help="Node name for a CSV without target column or prefixes (default: the file name).",
)
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="Mesh shown on every animated node (any format trimesh loads; default: an axis triad).",
)
@click.option(
    "--onto",
    type=click.Path(dir_okay=False),
    help="Add the CSV's animations to this existing glTF/GLB, matching targets to "
    "node names (same-name animations are replaced), instead of a new scene.",
)
@click.option(
    "--matrix-tolerance",
    type=click.FloatRange(min=0),
    default=1e-2,
    show_default=True,
    help="Largest ‖MᵀM − I‖ of a CSV matrix still projected to the nearest "
    "rotation; beyond it the row is an error.",
)
@click.option(
    "--no-densify",
    is_flag=True,
    help="Do not add keys between Euler/axis-angle keys 180° or more apart.",
)
@click.option(
    "--wide", is_flag=True, help="CSV out: one row per time, columns prefixed by target (Hips.qx)."
)
@click.option(
    "--rotation",
    "rotation_format",
    type=click.Choice(["quaternion", "euler"]),
    default="quaternion",
    show_default=True,
    help="CSV out: write rotations as quaternions or Euler degrees (--order).",
)
@click.option("--embed", is_flag=True, help="With .gltf output: embed the buffer as a data URI.")
@click.option("--in-place", is_flag=True, help="Allow the output to overwrite an input file.")
@handle_errors
def convert(
    input_path: str,
    output_path: str,
    order: str | None,
    radians: bool,
    fps: float | None,
    target: str | None,
    mesh_path: str | None,
    onto: str | None,
    matrix_tolerance: float,
    no_densify: bool,
    wide: bool,
    rotation_format: str,
    embed: bool,
    in_place: bool,
) -> None:
    """Convert keyframes between CSV and glTF.

    CSV in: Euler angles, matrices, quaternions or axis-angle rotations (plus translation,
    scale, weights) become unit quaternions with shortest-arc sign fixing; Euler keys 180°
    or more apart are densified so keyed spins survive. glTF in: every animation is kept,
    rotations sign-fixed, everything else unchanged. CSV out: every channel's keys, in the
    format this command reads back.

    \b
    Examples:
      quatanim convert walk.csv -o walk.glb --order zxy
      quatanim convert arm.csv -o arm.gltf
      quatanim convert walk.csv -o walk.glb --mesh robot.obj
      quatanim convert Fox.glb -o Fox.csv
      quatanim convert Fox.csv --onto Fox.glb -o Fox2.glb
      quatanim convert BrainStem.gltf -o BrainStem.glb
    """
    from quatanim import pipeline
    from quatanim.io.csv_read import CsvOptions
    from quatanim.io.csv_write import CsvWriteOptions

    read_options = CsvOptions(
        order=order or "xyz",
        radians=radians,
        fps=fps,
        target=target,
        matrix_tolerance=matrix_tolerance,
        densify=not no_densify,
    )
    write_options = CsvWriteOptions(wide=wide, rotation=rotation_format, order=order or "xyz")
    result = pipeline.convert(
        input_path,
        output_path,
        csv_options=read_options,
        csv_write=write_options,
        mesh_path=mesh_path,
        onto=onto,
        embed=embed,
        in_place=in_place,
    )
    for note in result.notes:
        _log(f"note: {note}")
    for warning in result.warnings:
        _log(f"warning: {warning}")
    _log(
        f"{input_path} -> {', '.join(result.outputs)}: {result.animations} animation"
        f"{'' if result.animations == 1 else 's'}, {result.tracks} tracks, {result.keys} keys"
    )


@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print a JSON document (stable schema, see quatanim.info) instead of tables.",
)
@click.option("--order", default="xyz", show_default=True, help="Euler sequence (CSV input).")
@click.option("--radians", is_flag=True, help="CSV angles are radians.")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), help="CSV frame rate.")
@handle_errors
def info(input_path: str, as_json: bool, order: str, radians: bool, fps: float | None) -> None:
    """Show animations, channels, key counts, durations, speeds and problems.

    Per channel: target node, path, interpolation, keys, time range, mean key rate, maximum
    angular speed (deg/s), sign flips between consecutive keys, largest deviation from unit
    length, and steps of 180° between keys (ambiguous for any player).

    \b
    Examples:
      quatanim info Fox.glb
      quatanim info Fox.glb --json
    """
    from quatanim import info as info_module
    from quatanim import pipeline
    from quatanim.io.csv_read import CsvOptions

    clips, _ = pipeline.read_clips(
        input_path, CsvOptions(order=order, radians=radians, fps=fps, densify=False)
    )
    document = info_module.describe(input_path, clips)
    text = info_module.to_json(document) if as_json else info_module.to_text(document)
    click.echo(text, nl=False)


def _csv_input_options(func: F) -> F:
    """Options that say how to read a CSV input."""
    func = click.option(
        "--order",
        default="xyz",
        show_default=True,
        help="CSV input: Euler sequence (xyz, ZXY, ... or a preset: hpr, "
        "blender, maya, unity, three).",
    )(func)
    func = click.option("--radians", is_flag=True, help="CSV input: angles are radians.")(func)
    func = click.option(
        "--input-fps",
        type=click.FloatRange(min=0, min_open=True),
        help="CSV input: frames per second of a 'frame' column.",
    )(func)
    return func


def _resample_options(func: F) -> F:
    """Options that choose the source curve and where the output keys go."""
    options = [
        click.option(
            "--method",
            type=click.Choice(["slerp", "squad"]),
            default="slerp",
            show_default=True,
            help="Source curve: 'slerp' = the input as a glTF player shows it; "
            "'squad' = Shoemake's C1 spherical curve through the keys.",
        ),
        click.option(
            "--tolerance",
            "tolerance_deg",
            type=click.FloatRange(min=0, min_open=True),
            help="Adaptive keys: certified max rotation error in degrees at every "
            "instant [default: 0.1 unless --fps].",
        ),
        click.option(
            "--fps",
            type=click.FloatRange(min=0, min_open=True),
            help="Uniform keys at this rate from the first to the last key.",
        ),
        click.option(
            "--max-keys",
            type=click.IntRange(min=1),
            help="At most this many keys per channel, placed for the smallest error.",
        ),
        click.option(
            "--translation-tolerance",
            type=click.FloatRange(min=0, min_open=True),
            default=1e-4,
            show_default=True,
            help="Max translation error, scene units.",
        ),
        click.option(
            "--scale-tolerance",
            type=click.FloatRange(min=0, min_open=True),
            default=1e-4,
            show_default=True,
            help="Max scale error, relative per component.",
        ),
        click.option(
            "--weights-tolerance",
            type=click.FloatRange(min=0, min_open=True),
            default=1e-4,
            show_default=True,
            help="Max morph weight error.",
        ),
        click.option(
            "--player",
            type=click.Choice(["slerp", "nlerp"]),
            default="slerp",
            show_default=True,
            help="Rotation interpolation to certify against. With slerp (the spec) "
            "each step is also capped so an nlerp player deviates from it by at "
            "most the tolerance.",
        ),
        click.option(
            "--max-step",
            "max_step_deg",
            type=click.FloatRange(min=1, max=179),
            default=179.0,
            show_default=True,
            help="Largest rotation between consecutive output keys, degrees.",
        ),
        click.option(
            "--report",
            "report_path",
            type=click.Path(dir_okay=False),
            help="Write a JSON report: per channel keys before/after, max error and "
            "where, sign flips fixed, constant tracks collapsed.",
        ),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _build_resample_options(
    method: str,
    tolerance_deg: float | None,
    fps: float | None,
    max_keys: int | None,
    translation_tolerance: float,
    scale_tolerance: float,
    weights_tolerance: float,
    player: str,
    max_step_deg: float,
) -> Any:
    from quatanim.resample import ResampleOptions

    if tolerance_deg is not None and fps is not None:
        raise click.UsageError("--tolerance and --fps are exclusive: adaptive or uniform keys")
    if max_keys is not None and fps is not None:
        raise click.UsageError("--max-keys and --fps are exclusive")
    return ResampleOptions(
        method=method,
        tolerance_deg=tolerance_deg,
        fps=fps,
        translation_tolerance=translation_tolerance,
        scale_tolerance=scale_tolerance,
        weights_tolerance=weights_tolerance,
        max_keys=max_keys,
        player=player,
        max_step_deg=max_step_deg,
    )


def _summary(input_path: str, result: Any) -> None:
    rows = result.reports
    rot = [r for r in rows if r.path == "rotation"]
    parts = [f"{input_path} -> {', '.join(result.outputs)}: keys {result.keys_in} -> {result.keys}"]
    if rot:
        parts.append(
            f"rotation keys {sum(r.keys_before for r in rot)} -> "
            f"{sum(r.keys_after for r in rot)}, max error "
            f"{max(r.max_error for r in rot):.4g}°"
        )
    for path, unit in (("translation", ""), ("scale", " (relative)"), ("weights", "")):
        errs = [r.max_error for r in rows if r.path == path]
        if errs:
            parts.append(f"{path} {max(errs):.3g}{unit}")
    parts.append(f"{result.seconds:.2f} s")
    _log(", ".join(parts))


@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    "output_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output file: .glb, .gltf (+ .bin) or .csv.",
)
@_resample_options
@_csv_input_options
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="CSV input: mesh for the new scene's nodes (default: an axis triad).",
)
@click.option("--embed", is_flag=True, help="With .gltf output: embed the buffer as a data URI.")
@click.option("--in-place", is_flag=True, help="Allow the output to overwrite the input.")
@handle_errors
def resample(
    input_path: str,
    output_path: str,
    method: str,
    tolerance_deg: float | None,
    fps: float | None,
    max_keys: int | None,
    translation_tolerance: float,
    scale_tolerance: float,
    weights_tolerance: float,
    player: str,
    max_step_deg: float,
    report_path: str | None,
    order: str,
    radians: bool,
    input_fps: float | None,
    mesh_path: str | None,
    embed: bool,
    in_place: bool,
) -> None:
    """Resample every channel: fewest keys within a certified error, or a uniform rate.

    The source is the input as a glTF player shows it (--method slerp) or a C1 squad curve
    through its keys (--method squad). With --tolerance (default 0.1°) keys go at arbitrary
    times, dense where angular velocity changes fast, so that the output as a player
    interpolates it stays within the tolerance of the source at every instant. STEP
    channels stay STEP. Prints one summary line (keys in -> out, max certified error).

    \b
    Examples:
      quatanim resample in.glb -o out.glb --tolerance 0.1
      quatanim resample in.glb -o out.glb --method squad --fps 60
      quatanim resample keys.csv -o out.glb --method squad --tolerance 0.05
      quatanim resample in.glb -o out.glb --tolerance 0.1 --report report.json
    """
    from quatanim import pipeline
    from quatanim.io.csv_read import CsvOptions

    options = _build_resample_options(
        method,
        tolerance_deg,
        fps,
        max_keys,
        translation_tolerance,
        scale_tolerance,
        weights_tolerance,
        player,
        max_step_deg,
    )
    result = pipeline.resample(
        input_path,
        output_path,
        options,
        csv_options=CsvOptions(order=order, radians=radians, fps=input_fps),
        report_path=report_path,
        mesh_path=mesh_path,
        embed=embed,
        in_place=in_place,
    )
    for note in result.notes:
        _log(f"note: {note}", 2)
    _summary(input_path, result)


@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    "output_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output file: .glb, .gltf (+ .bin) or .csv.",
)
@click.option(
    "--speed",
    type=click.FloatRange(min=0, min_open=True),
    help="Play this many times faster (2 = half the duration).",
)
@click.option(
    "--duration",
    type=click.FloatRange(min=0, min_open=True),
    help="Scale each animation to last this many seconds.",
)
@click.option(
    "--offset",
    type=float,
    default=0.0,
    show_default=True,
    help="Shift all times by this many seconds (after scaling).",
)
@click.option(
    "--start",
    type=click.FloatRange(min=0),
    help="Trim: keep from this source time (s), with an exact key there.",
)
@click.option(
    "--end",
    type=click.FloatRange(min=0),
    help="Trim: keep up to this source time (s), with an exact key there.",
)
@_resample_options
@_csv_input_options
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="CSV input: mesh for the new scene's nodes (default: an axis triad).",
)
@click.option("--embed", is_flag=True, help="With .gltf output: embed the buffer as a data URI.")
@click.option("--in-place", is_flag=True, help="Allow the output to overwrite the input.")
@handle_errors
def retime(
    input_path: str,
    output_path: str,
    speed: float | None,
    duration: float | None,
    offset: float,
    start: float | None,
    end: float | None,
    method: str,
    tolerance_deg: float | None,
    fps: float | None,
    max_keys: int | None,
    translation_tolerance: float,
    scale_tolerance: float,
    weights_tolerance: float,
    player: str,
    max_step_deg: float,
    report_path: str | None,
    order: str,
    radians: bool,
    input_fps: float | None,
    mesh_path: str | None,
    embed: bool,
    in_place: bool,
) -> None:
    """Retime animations: scale (--speed or --duration), shift (--offset), trim
    (--start/--end, inserting exact boundary keys). Every channel of an animation is retimed
    together; times stay >= 0. With --fps, --tolerance or --max-keys the result is also
    resampled (as `quatanim resample`).

    \b
    Examples:
      quatanim retime in.glb -o out.glb --speed 1.25
      quatanim retime in.glb -o out.glb --duration 2.4
      quatanim retime in.glb -o out.glb --start 0.5 --end 1.5 --fps 30
    """
    from quatanim import pipeline
    from quatanim.io.csv_read import CsvOptions
    from quatanim.retime import RetimeOptions

    if speed is not None and duration is not None:
        raise click.UsageError("--speed and --duration are exclusive")
    if start is not None and end is not None and end < start:
        raise click.UsageError("--end must not be before --start")
    timing = RetimeOptions(speed=speed, duration=duration, offset=offset, start=start, end=end)
    wants_resample = tolerance_deg is not None or fps is not None or max_keys is not None
    options = (
        _build_resample_options(
            method,
            tolerance_deg,
            fps,
            max_keys,
            translation_tolerance,
            scale_tolerance,
            weights_tolerance,
            player,
            max_step_deg,
        )
        if wants_resample
        else None
    )
    if report_path is not None and options is None:
        raise click.UsageError("--report needs --fps, --tolerance or --max-keys (a resample)")
    result = pipeline.retime(
        input_path,
        output_path,
        timing,
        resample_options=options,
        csv_options=CsvOptions(order=order, radians=radians, fps=input_fps),
        report_path=report_path,
        mesh_path=mesh_path,
        embed=embed,
        in_place=in_place,
    )
    for note in result.notes:
        _log(f"note: {note}", 2)
    if options is not None:
        _summary(input_path, result)
    else:
        _log(
            f"{input_path} -> {', '.join(result.outputs)}: {result.animations} animation"
            f"{'' if result.animations == 1 else 's'} retimed, {result.keys} keys, "
            f"{result.seconds:.2f} s"
        )


if __name__ == "__main__":  # pragma: no cover
    main()
