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


if __name__ == "__main__":  # pragma: no cover
    main()
