"""The `quatanim` command: thin click wrappers over `quatanim.pipeline`.

Each command parses its options, calls library functions once per input file, prints one
summary line per file on stderr (data, if any, goes to stdout) and maps library errors to
messages and exit codes:

====  =====================================================================
0     success
1     bad input, or an output could not be written (``Error: FILE:PLACE: what``);
      ``validate``: errors found (or warnings with ``--strict``)
2     usage error (unknown option, missing argument, conflicting options);
      ``validate``: a file could not be read
====  =====================================================================

Tracebacks are shown only with ``--debug``. Heavy modules are imported inside commands so
``quatanim --version`` and ``quatanim validate`` start fast.
"""

from __future__ import annotations

import functools
import os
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


def _set_debug(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        _State.debug = True


def _set_quiet(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        _State.verbosity = 0


def _set_verbose(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    if value:
        _State.verbosity = 2


def common_options(func: F) -> F:
    """--debug, -q/--quiet, -v/--verbose, accepted before or after the command name."""
    func = click.option(
        "--debug",
        is_flag=True,
        expose_value=False,
        callback=_set_debug,
        help="Show full tracebacks on errors.",
    )(func)
    func = click.option(
        "-q",
        "--quiet",
        is_flag=True,
        expose_value=False,
        callback=_set_quiet,
        help="Print only errors.",
    )(func)
    func = click.option(
        "-v",
        "--verbose",
        is_flag=True,
        expose_value=False,
        callback=_set_verbose,
        help="Print notes and more detail.",
    )(func)
    return func


def _reset_state(ctx: click.Context, param: click.Parameter, value: bool) -> None:
    # Eager, so it runs first: every invocation starts from the defaults (matters when the
    # CLI runs several times in one process, as in tests).
    _State.debug = False
    _State.verbosity = 1


def _group_options(func: F) -> F:
    func = common_options(func)
    return click.option(
        "--reset-state",
        is_flag=True,
        hidden=True,
        expose_value=False,
        is_eager=True,
        callback=_reset_state,
    )(func)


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
@_group_options
def main() -> None:
    """Keyframe animation with quaternions: CSV or glTF in, sign-fixed, resampled glTF out.

    Exit codes: 0 success, 1 bad input or unwritable output (validate: problems found),
    2 usage error (validate: a file could not be read).
    Run `quatanim COMMAND --help` for each command. Shell completion (click's):
    eval "$(_QUATANIM_COMPLETE=bash_source quatanim)" (zsh_source, fish_source likewise).
    """


def entry() -> None:
    """The console script (and ``python -m quatanim``): `main`, then the process ends
    without tearing the interpreter down. Every output is written and closed (atomically)
    by then, so teardown would only free memory and modules: 30-40 ms after a large file,
    paid by every call of a Makefile that runs quatanim thousands of times. Exit codes and
    output are those of `main`; an exception `main` does not handle (``--debug``) ends the
    process as Python does. Tests call `main` itself (click's runner), which returns."""
    try:
        main()
        code = 0
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:  # (sys.exit("message"): Python prints it and exits with 1)
            print(exc.code, file=sys.stderr)
            code = 1
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: Python's own exit status for it
            code = code or 120
    os._exit(code)


class _FloatRange(click.FloatRange):
    """click's FloatRange, refusing NaN: it compares false with every bound, so click let
    ``--unit-tolerance nan`` through (validate then checked nothing)."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if number != number:
            self.fail(f"{value!r} is not a number.", param, ctx)
        return number


# -- shared option groups -------------------------------------------------------------------
def _outputs(func: F) -> F:
    """-o (one input), --out-dir (many), --jobs, --embed, --in-place."""
    options = [
        click.option(
            "-o",
            "--output",
            "output_path",
            type=click.Path(dir_okay=False),
            help="Output file (one input): .glb, .gltf (+ .bin next to it), .csv or .bvh.",
        ),
        click.option(
            "--out-dir",
            type=click.Path(file_okay=False),
            help="Output folder for many inputs, mirroring their names.",
        ),
        click.option(
            "--ext",
            "out_ext",
            type=click.Choice([".glb", ".gltf", ".csv", ".bvh"]),
            help="With --out-dir: output type (default: the input's; CSV and BVH -> .glb).",
        ),
        click.option(
            "-j",
            "--jobs",
            type=click.IntRange(min=1),
            default=1,
            show_default=True,
            help="Files processed in parallel (each file is independent).",
        ),
        click.option(
            "--embed",
            is_flag=True,
            help="With .gltf output: one self-contained file, the buffer (and images) embedded "
            "as a data URI. A .glb always holds its buffer, so there it changes nothing; a "
            ".csv or .bvh output refuses it.",
        ),
        click.option("--in-place", is_flag=True, help="Allow an output to overwrite its input."),
    ]
    for option in reversed(options):
        func = option(func)
    return func


def _csv_input_options(func: F) -> F:
    """Options that say how to read a CSV input."""
    func = click.option(
        "--order",
        default=None,
        help="Euler sequence: lowercase letters = extrinsic (fixed axes), "
        "uppercase = intrinsic, e.g. xyz, ZXY; or a preset: hpr, blender, "
        "maya, unity, three. For CSV Euler angles read (default: xyz) and for the "
        "rotation channels of a BVH written (default: each BVH joint's own order, else ZXY).",
    )(func)
    func = click.option(
        "--radians", is_flag=True, help="CSV angles are radians (default: degrees)."
    )(func)
    func = click.option(
        "--input-fps",
        type=_FloatRange(min=0, min_open=True),
        help="Frames per second of a CSV 'frame' column.",
    )(func)
    func = click.option(
        "--matrix-tolerance",
        type=_FloatRange(min=0),
        default=1e-2,
        show_default=True,
        help="Largest ‖MᵀM − I‖ of a CSV matrix still projected to the nearest "
        "rotation; beyond it the row is an error.",
    )(func)
    return func


def _bvh_input_options(func: F) -> F:
    """Options that say how BVH numbers map to the scene (reading and writing BVH)."""
    func = click.option(
        "--bvh-scale",
        default="1",
        show_default=True,
        metavar="FACTOR|cm|mm|in",
        help="Size of one BVH unit in scene units: BVH lengths are multiplied by it on "
        "reading and divided by it on writing (cm = 0.01: a file in centimetres becomes "
        "metres). Default: keep the file's units.",
    )(func)
    func = click.option(
        "--bvh-positions",
        type=click.Choice(["replace", "add"]),
        default="replace",
        show_default=True,
        help="BVH position channels: 'replace' = they are the joint's translation, OFFSET "
        "only its rest pose (Blender); 'add' = translation is OFFSET + channels (three.js).",
    )(func)
    return func


def _bvh_options(bvh_scale: str, bvh_positions: str, *, densify: bool = True) -> Any:
    from quatanim.errors import OptionError
    from quatanim.options import BvhOptions, parse_bvh_scale

    try:
        return BvhOptions(
            scale=parse_bvh_scale(bvh_scale), positions=bvh_positions, densify=densify
        )
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None


def _animation_option(func: F) -> F:
    return click.option(
        "--animation",
        help="BVH out: the animation to write (a BVH file holds one; default: the only one).",
    )(func)


def _bvh_write_options(
    planned: list[Any], order: str | None, fps: float | None, animation: str | None, bvh: Any
) -> Any:
    """The BVH output options; a usage error for an --order BVH cannot write."""
    from quatanim.options import BvhWriteOptions

    if order is not None and any(job.output.lower().endswith(".bvh") for job in planned):
        from quatanim.errors import QuatanimError
        from quatanim.io.bvh_write import intrinsic_sequence

        try:
            intrinsic_sequence(order)
        except (QuatanimError, ValueError) as exc:
            raise click.UsageError(str(exc)) from None
    return BvhWriteOptions(order=order, fps=fps, animation=animation, bvh=bvh)


def _csv_options(
    order: str | None, radians: bool, fps: float | None, matrix_tolerance: float, **extra: Any
) -> Any:
    from quatanim.errors import OptionError
    from quatanim.io.csv_read import CsvOptions

    try:
        return CsvOptions(
            order=order or "xyz",
            radians=radians,
            fps=fps,
            matrix_tolerance=matrix_tolerance,
            **extra,
        )
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None


def _click_type(spec: Any) -> Any:
    if spec.choices is not None:
        return click.Choice(list(spec.choices))
    if spec.minimum is None and spec.maximum is None:
        return spec.kind
    bounds = dict(min=spec.minimum, max=spec.maximum, min_open=spec.minimum_open)
    return click.IntRange(**bounds) if spec.kind is int else click.FloatRange(**bounds)


def _options_from(cls: Any, into: str, build: Callable[[dict[str, Any]], Any]) -> Callable[[F], F]:
    """Click options for every field of the options dataclass `cls` (flags, help, types and
    ranges from its declaration, `quatanim.options`), collected into one object: the
    command receives ``build(values)`` as the keyword `into`; an `OptionError` it raises
    becomes a usage error (exit code 2)."""
    from quatanim.options import specs

    fields = specs(cls)

    def decorate(func: F) -> F:
        @functools.wraps(func)
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            from quatanim.errors import OptionError

            values = {name: kwargs.pop(name) for name, _, _ in fields}
            try:
                kwargs[into] = build(values)
            except OptionError as exc:
                raise click.UsageError(str(exc)) from None
            return func(*args, **kwargs)

        for name, default, spec in reversed(fields):
            if spec.kind is bool:
                option = click.option(spec.flag, name, is_flag=True, help=spec.help)
            else:
                help_text = spec.help
                if spec.default_text:
                    help_text += f" [default: {spec.default_text}]"
                option = click.option(
                    spec.flag,
                    name,
                    type=_click_type(spec),
                    default=default,
                    show_default=default is not None,
                    help=help_text,
                )
            wrapper = option(wrapper)
        return wrapper  # type: ignore[return-value]

    return decorate


def _report_option(func: F) -> F:
    return click.option(
        "--report",
        "report_path",
        type=click.Path(dir_okay=False),
        help="Write a JSON report: per channel keys before/after, max error and "
        "where, sign flips fixed, constant tracks collapsed.",
    )(func)


def _resample_options(func: F) -> F:
    """Options that choose the source curve and where the output keys go (all of
    `ResampleOptions`), given to the command as ``options``."""
    from quatanim.options import ResampleOptions

    return _report_option(
        _options_from(ResampleOptions, "options", lambda v: ResampleOptions(**v))(func)
    )


def _optional_resample_options(func: F) -> F:
    """`_resample_options` for commands that resample only when asked (a placement option
    given): ``resample_options`` is (the options or None, the value tolerances given
    without a placement: `ResampleOptions.if_requested`)."""
    from quatanim.options import ResampleOptions

    return _report_option(
        _options_from(
            ResampleOptions, "resample_options", lambda v: ResampleOptions.if_requested(**v)
        )(func)
    )


def _retime_options(func: F) -> F:
    from quatanim.options import RetimeOptions

    return _options_from(RetimeOptions, "timing", lambda v: RetimeOptions(**v))(func)


def _compress_options(func: F) -> F:
    """--compress, --meshopt-extension and the --*-bits options (`CompressOptions`), given to
    the command as ``compression``."""
    from quatanim.options import CompressOptions

    return _options_from(CompressOptions, "compression", lambda v: CompressOptions(**v))(func)


def _encode_tolerances(func: F) -> F:
    """The tolerances `convert --compress` stores values within (`EncodeTolerances`), given
    to the command as ``tolerances``."""
    from quatanim.options import EncodeTolerances

    return _options_from(EncodeTolerances, "tolerances", lambda v: EncodeTolerances(**v))(func)


def _check_compress(compression: Any, options: Any) -> None:
    """`options.check_player_compression`, as a usage error."""
    from quatanim.errors import OptionError
    from quatanim.options import check_player_compression

    try:
        check_player_compression(options, compression)
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None


def _bytes_text(result: Any) -> str | None:
    """``animation bytes IN -> OUT`` of a job (None when no glTF was written)."""
    if result.bytes_out is None:
        return None
    shown_in = "-" if result.bytes_in is None else f"{result.bytes_in:,}"
    text = f"animation bytes {shown_in} -> {result.bytes_out:,}"
    layouts = sorted({a.layout for a in result.animations_written})
    if layouts:
        text += f" ({', '.join(layouts)})"
    return text


# -- batch plumbing -------------------------------------------------------------------------
def _plan(
    inputs: tuple[str, ...], output: str | None, out_dir: str | None, out_ext: str | None
) -> list[Any]:
    from quatanim.batch import expand_inputs, plan_outputs
    from quatanim.errors import OutputError

    try:
        return plan_outputs(
            expand_inputs(inputs, exclude=out_dir),
            output=output,
            out_dir=out_dir,
            extension=out_ext,
        )
    except OutputError as exc:
        raise click.UsageError(str(exc)) from None


def _check_applicable(planned: list[Any], **given: Any) -> None:
    """`pipeline.check_applicable` for the planned jobs, as a usage error."""
    from quatanim.errors import OptionError
    from quatanim.pipeline import check_applicable

    try:
        check_applicable([(job.input, job.output) for job in planned], **given)
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None


def _check_input_options(
    planned: list[Any],
    mesh_path: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    order: str | None,
    bvh_scale: str,
    bvh_positions: str,
) -> None:
    """`_check_applicable` for the reading options resample and retime share."""
    _check_applicable(
        planned,
        mesh_path=mesh_path,
        radians=radians,
        input_fps=input_fps,
        matrix_tolerance=matrix_tolerance,
        order=order,
        bvh_scale=bvh_scale,
        bvh_positions=bvh_positions,
    )


def _check_report(report_path: str | None, planned: list[Any], embed: bool) -> None:
    """--report names a file of its own (not an input, not what an output writes): a usage
    error before any job runs (a batch writes its report after them all)."""
    if report_path is None:
        return
    from quatanim.errors import OptionError
    from quatanim.pipeline import check_report_path

    try:
        check_report_path(
            report_path, [j.input for j in planned], [j.output for j in planned], embed=embed
        )
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None


def _run_batch(
    jobs: list[Any],
    func: Callable[..., Any],
    workers: int,
    on_result: Callable[[Any, Any], None],
    verb: str,
) -> None:
    """Run `func(job)` for every job, report each, then exit 1 if any failed."""
    from quatanim.batch import run_jobs, summary_line

    progress = len(jobs) > 1 and _State.verbosity > 0 and sys.stderr.isatty()
    outcomes = run_jobs(func, jobs, workers=workers, progress=progress, debug=_State.debug)
    for outcome in outcomes:
        if outcome.ok:
            on_result(outcome.job, outcome.value)
        else:
            click.echo(f"Error: {outcome.error}", err=True)
    if len(jobs) > 1:
        _log(summary_line(outcomes, verb))
    failed = [o for o in outcomes if not o.ok]
    if failed:
        sys.exit(max(o.exit_code for o in failed))


def _print_notes(result: Any) -> None:
    for note in result.notes:
        _log(f"note: {note}")
    for warning in result.warnings:
        _log(f"warning: {warning}")


def _resample_summary(input_path: str, result: Any) -> None:
    rows = result.reports
    rot = [r for r in rows if r.path == "rotation"]
    parts = [f"{input_path} -> {', '.join(result.outputs)}: keys {result.keys_in} -> {result.keys}"]
    sizes = _bytes_text(result)
    if sizes:
        parts.append(sizes)
    if rot:
        # Joints whose keys undo their ancestors' rounding turn locally by more than the
        # posed model moves (quatanim.compensate): said, so the angle is read as local.
        compensated = any((getattr(r, "budget", None) or {}).get("compensation") for r in rot)
        parts.append(
            f"rotation keys {sum(r.keys_before for r in rot)} -> "
            f"{sum(r.keys_after for r in rot)}, max error "
            f"{max(r.max_error for r in rot):.4g}°"
            + (" (local: joints compensate their ancestors' rounding)" if compensated else "")
        )
    for path, unit in (("translation", ""), ("scale", " (relative)"), ("weights", "")):
        errs = [r.max_error for r in rows if r.path == path]
        if errs:
            parts.append(f"{path} {max(errs):.3g}{unit}")
    if result.distance:
        worst = max(result.distance, key=lambda d: d.bound)
        measured = max(d.measured for d in result.distance)
        share = (
            f" = {100 * worst.tolerance / worst.size:.3g}% of size {worst.size:.4g}"
            if worst.size > 0
            else ""
        )
        parts.append(
            f"displacement <= {worst.bound:.4g} (measured {measured:.4g}, tolerance "
            f"{worst.tolerance:.4g}{share})"
        )
    parts.append(f"{result.seconds:.2f} s")
    _log(", ".join(parts))


# -- convert --------------------------------------------------------------------------------
@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True)
@_outputs
@_csv_input_options
@click.option(
    "--fps",
    type=_FloatRange(min=0, min_open=True),
    help="Frame rate: of a CSV 'frame' column read (unless --input-fps gives it) and of a "
    "BVH written (default: the source's frame rate or key spacing).",
)
@_animation_option
@_bvh_input_options
@click.option(
    "--target",
    help="Node name for a CSV without target column or prefixes (default: the file name).",
)
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="Mesh shown on every animated node of a new scene (any format trimesh "
    "loads; default: an axis triad).",
)
@click.option(
    "--onto",
    type=click.Path(dir_okay=False),
    help="Add the CSV's animations to this existing glTF/GLB, matching targets to "
    "node names (same-name animations are replaced), instead of a new scene.",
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
    help="CSV out: rotations as quaternions or Euler degrees (in --order).",
)
@_compress_options
@_encode_tolerances
@common_options
@handle_errors
def convert(
    inputs: tuple[str, ...],
    output_path: str | None,
    out_dir: str | None,
    out_ext: str | None,
    jobs: int,
    embed: bool,
    in_place: bool,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    fps: float | None,
    animation: str | None,
    bvh_scale: str,
    bvh_positions: str,
    target: str | None,
    mesh_path: str | None,
    onto: str | None,
    no_densify: bool,
    wide: bool,
    rotation_format: str,
    compression: Any,
    tolerances: Any,
) -> None:
    """Convert keyframes between CSV and glTF.

    CSV in: Euler angles, matrices, quaternions or axis-angle rotations (plus translation,
    scale, weights) become unit quaternions with shortest-arc sign fixing; Euler keys 180°
    or more apart are densified so keyed spins survive. glTF in: every animation is kept,
    rotations sign-fixed, everything else unchanged. BVH in: a node per joint (rotation and
    position channels animated, End Sites as leaves) and a skinned stick figure; BVH is
    Y-up like glTF, rotations intrinsic in channel order, degrees. CSV out: every channel's
    keys, in the format this command reads back. BVH out: one animation's node hierarchy,
    Euler angles continuous in --order, sampled at --fps. --compress quantize|meshopt (glTF
    out) keeps every key and stores each value within --tolerance (default 0.1°) and the
    other tolerances.

    \b
    Examples:
      quatanim convert walk.csv -o walk.glb --order zxy
      quatanim convert arm.csv -o arm.gltf
      quatanim convert walk.csv -o walk.glb --mesh robot.obj
      quatanim convert Fox.glb -o Fox.csv
      quatanim convert Fox.csv --onto Fox.glb -o Fox2.glb
      quatanim convert BrainStem.gltf -o BrainStem.glb
      quatanim convert walk.bvh -o walk.glb --bvh-scale cm
      quatanim convert Fox.glb -o walk.bvh --animation Walk --fps 30
      quatanim convert anims/ --out-dir build/ --jobs 2
    """
    from quatanim import pipeline
    from quatanim.io.csv_write import CsvWriteOptions

    if not compression.enabled and not tolerances.is_default():
        raise click.UsageError(
            "--tolerance and the other tolerances of convert need --compress (without it "
            "every value is kept as float32)"
        )
    read = _csv_options(
        order,
        radians,
        input_fps if input_fps is not None else fps,
        matrix_tolerance,
        target=target,
        densify=not no_densify,
    )
    write = CsvWriteOptions(wide=wide, rotation=rotation_format, order=order or "xyz")
    bvh = _bvh_options(bvh_scale, bvh_positions, densify=not no_densify)
    planned = _plan(inputs, output_path, out_dir, out_ext)
    _check_applicable(
        planned,
        target=target,
        mesh_path=mesh_path if onto is None else None,
        no_densify=no_densify,
        wide=wide,
        rotation_format=rotation_format,
        radians=radians,
        input_fps=input_fps,
        matrix_tolerance=matrix_tolerance,
        order=order,
        bvh_scale=bvh_scale,
        bvh_positions=bvh_positions,
        fps_convert=fps,
    )
    if mesh_path is not None and onto is not None:
        raise click.UsageError("--mesh is for a new scene; with --onto the model's meshes stay")
    func = functools.partial(
        pipeline.convert_job,
        csv_options=read,
        csv_write=write,
        bvh_options=bvh,
        bvh_write=_bvh_write_options(planned, order, fps, animation, bvh),
        mesh_path=mesh_path,
        onto=onto,
        embed=embed,
        in_place=in_place,
        compression=compression if compression.enabled else None,
        tolerances=tolerances,
    )

    def report(job: Any, result: Any) -> None:
        _print_notes(result)
        sizes = _bytes_text(result)
        _log(
            f"{job.input} -> {', '.join(result.outputs)}: {result.animations} animation"
            f"{'' if result.animations == 1 else 's'}, {result.tracks} tracks, "
            f"{result.keys} keys" + (f", {sizes}" if sizes else "")
        )

    _run_batch(planned, func, jobs, report, "converted")


# -- info -----------------------------------------------------------------------------------
@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="Print a JSON document (stable schema, see quatanim.info) instead of tables.",
)
@_csv_input_options
@_bvh_input_options
@common_options
@handle_errors
def info(
    input_path: str,
    as_json: bool,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    bvh_scale: str,
    bvh_positions: str,
) -> None:
    """Show animations, channels, key counts, durations, speeds and problems.

    Per channel: target node, path, interpolation, keys, time range, mean key rate, maximum
    angular speed (deg/s), sign flips between consecutive keys, largest deviation from unit
    length, steps of 180° between keys (ambiguous for any player), and how the keys are
    stored (component type, meshopt filter and bits, key times shared or own); per file and
    animation, the bytes of animation data as stored. Then the posed model: its size (what
    --distance-tolerance percentages are of) and per node what it moves (skinned vertices,
    a mesh, shell points) and its reach (the farthest point it moves from its origin, over
    every animation: a rotation error of θ rad there moves a point by up to θ·reach);
    nodes whose weights drive morph targets, with how far a unit of one weight moves a point.

    \b
    Examples:
      quatanim info Fox.glb
      quatanim info Fox.glb --json
    """
    from quatanim import info as info_module
    from quatanim import pipeline

    clips, doc = pipeline.read_clips(
        input_path,
        _csv_options(order, radians, input_fps, matrix_tolerance, densify=False),
        _bvh_options(bvh_scale, bvh_positions, densify=False),
    )
    for warning in pipeline.reader_warnings(doc):
        _log(f"warning: {warning}")
    document = info_module.describe(input_path, clips, _info_model(input_path, clips, doc), doc=doc)
    text = info_module.to_json(document) if as_json else info_module.to_text(document)
    click.echo(text, nl=False)


def _info_model(path: str, clips: list[Any], doc: Any) -> Any:
    """`info`'s model figures, or None (with a warning) when the file's meshes, skins or
    hierarchy cannot be read: the animations are shown all the same."""
    from quatanim import compare
    from quatanim import info as info_module
    from quatanim.errors import InputError, QuatanimError

    try:
        return info_module.model_figures(compare.make_model(path, clips, doc))
    except (QuatanimError, ValueError, TypeError, KeyError, IndexError, AttributeError) as exc:
        if _State.debug:
            raise
        if isinstance(exc, InputError) and exc.path == path:
            place = f"{path}: {exc.where}" if exc.where not in (None, "") else path
            _log(f"warning: {place}: no model figures (size, reaches): {exc.message}")
            return None
        what = str(exc) if isinstance(exc, QuatanimError) else f"{type(exc).__name__}: {exc}"
        _log(f"warning: {path}: no model figures (size, reaches): {what}")
        return None


# -- resample / retime ----------------------------------------------------------------------
@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True)
@_outputs
@_resample_options
@_csv_input_options
@_bvh_input_options
@_animation_option
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="CSV input: mesh for the new scene's nodes (default: an axis triad).",
)
@_compress_options
@common_options
@handle_errors
def resample(
    inputs: tuple[str, ...],
    output_path: str | None,
    out_dir: str | None,
    out_ext: str | None,
    jobs: int,
    embed: bool,
    in_place: bool,
    options: Any,
    report_path: str | None,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    bvh_scale: str,
    bvh_positions: str,
    animation: str | None,
    mesh_path: str | None,
    compression: Any,
) -> None:
    """Resample every channel: fewest keys within a certified error, or a uniform rate.

    The source is the input as a glTF player shows it (--method slerp) or a C1 squad curve
    through its keys (--method squad). With --tolerance (default 0.1°) keys go at arbitrary
    times, dense where angular velocity changes fast, so that the output as a player
    interpolates it stays within the tolerance of the source at every instant. STEP
    channels stay STEP. Prints one summary line per file (keys in -> out, animation bytes in
    -> out, max certified error, time). With --compress quantize|meshopt, keys, values and
    times are stored together so that what a player decodes stays within the tolerances.
    A .bvh output is sampled at --fps (default: the input's frame rate).

    \b
    Examples:
      quatanim resample in.glb -o out.glb --tolerance 0.1
      quatanim resample in.glb -o out.glb --method squad --fps 60
      quatanim resample keys.csv -o out.glb --method squad --tolerance 0.05
      quatanim resample in.glb -o out.glb --tolerance 0.1 --report report.json
      quatanim resample anims/*.glb --out-dir build/ --tolerance 0.1 --jobs 2
    """
    from quatanim import pipeline

    _check_compress(compression, options)
    planned = _plan(inputs, output_path, out_dir, out_ext)
    _check_input_options(
        planned, mesh_path, radians, input_fps, matrix_tolerance, order, bvh_scale, bvh_positions
    )
    _check_report(report_path, planned, embed)
    bvh = _bvh_options(bvh_scale, bvh_positions)
    func = functools.partial(
        pipeline.resample_job,
        options=options,
        csv_options=_csv_options(order, radians, input_fps, matrix_tolerance),
        bvh_options=bvh,
        bvh_write=_bvh_write_options(planned, order, None, animation, bvh),
        report_path=report_path if len(planned) == 1 else None,
        mesh_path=mesh_path,
        embed=embed,
        in_place=in_place,
        compression=compression if compression.enabled else None,
    )
    results: list[Any] = []

    def report(job: Any, result: Any) -> None:
        _print_notes_verbose(result)
        _resample_summary(job.input, result)
        results.append((job, result))

    try:
        _run_batch(planned, func, jobs, report, "resampled")
    finally:
        if report_path is not None and len(planned) > 1 and results:
            pipeline.write_batch_report(report_path, options, results, compression)


def _print_notes_verbose(result: Any) -> None:
    for note in result.notes:
        _log(f"note: {note}", 2)
    for warning in result.warnings:
        _log(f"warning: {warning}")


@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True)
@_outputs
@_retime_options
@_optional_resample_options
@_csv_input_options
@_bvh_input_options
@_animation_option
@click.option(
    "--mesh",
    "mesh_path",
    type=click.Path(dir_okay=False),
    help="CSV input: mesh for the new scene's nodes (default: an axis triad).",
)
@_compress_options
@common_options
@handle_errors
def retime(
    inputs: tuple[str, ...],
    output_path: str | None,
    out_dir: str | None,
    out_ext: str | None,
    jobs: int,
    embed: bool,
    in_place: bool,
    timing: Any,
    resample_options: Any,
    report_path: str | None,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    bvh_scale: str,
    bvh_positions: str,
    animation: str | None,
    mesh_path: str | None,
    compression: Any,
) -> None:
    """Retime animations: scale (--speed or --duration), shift (--offset), trim
    (--start/--end, inserting exact boundary keys evaluated on the source curve).

    Every channel of an animation is retimed together (KHR_animation_pointer channels
    included); times stay >= 0. With --fps, --tolerance, --max-keys or
    --distance-tolerance the result is also resampled (as `quatanim resample`); without,
    every key is kept, and --compress stores them within the value tolerances. A .bvh
    output keeps the input's frame rate unless --fps is given.

    \b
    Examples:
      quatanim retime in.glb -o out.glb --speed 1.25
      quatanim retime in.glb -o out.glb --duration 2.4
      quatanim retime in.glb -o out.glb --start 0.5 --end 1.5 --fps 30
      quatanim retime captures/ --out-dir fast/ --ext .bvh --speed 1.25
    """
    from quatanim import pipeline

    options, tolerances = resample_options
    if options is None and not compression.enabled and not tolerances.is_default():
        raise click.UsageError(
            "--translation-tolerance, --scale-tolerance and --weights-tolerance apply when "
            "keys are placed (--tolerance, --fps, --max-keys or --distance-tolerance) or "
            "stored (--compress)"
        )
    if report_path is not None and options is None and not compression.enabled:
        raise click.UsageError(
            "--report needs --fps, --tolerance or --max-keys (a resample), or --compress"
        )
    _check_compress(compression, options)
    planned = _plan(inputs, output_path, out_dir, out_ext)
    _check_input_options(
        planned, mesh_path, radians, input_fps, matrix_tolerance, order, bvh_scale, bvh_positions
    )
    _check_report(report_path, planned, embed)
    bvh = _bvh_options(bvh_scale, bvh_positions)
    func = functools.partial(
        pipeline.retime_job,
        options=timing,
        resample_options=options,
        csv_options=_csv_options(order, radians, input_fps, matrix_tolerance),
        bvh_options=bvh,
        bvh_write=_bvh_write_options(planned, order, None, animation, bvh),
        report_path=report_path if len(planned) == 1 else None,
        mesh_path=mesh_path,
        embed=embed,
        in_place=in_place,
        compression=compression if compression.enabled else None,
        tolerances=None if tolerances.is_default() else tolerances,
    )

    def report(job: Any, result: Any) -> None:
        _print_notes_verbose(result)
        if options is not None:
            _resample_summary(job.input, result)
        else:
            sizes = _bytes_text(result)
            _log(
                f"{job.input} -> {', '.join(result.outputs)}: {result.animations} animation"
                f"{'' if result.animations == 1 else 's'} retimed, {result.keys} keys, "
                + (f"{sizes}, " if sizes else "")
                + f"{result.seconds:.2f} s"
            )

    _run_batch(planned, func, jobs, report, "retimed")


# -- plot -----------------------------------------------------------------------------------
@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("input_path", metavar="INPUT", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    "output_path",
    required=True,
    type=click.Path(dir_okay=False),
    help="Image file, .png or .svg (several animations: NAME-<animation>.png).",
)
@click.option(
    "--compare",
    type=click.Path(dir_okay=False),
    help="A second file (e.g. the resampled output): its keys and the angle "
    "between the two curves are drawn too.",
)
@click.option("--channel", help="Only the rotation channel of this node.")
@click.option("--animation", help="Only the animation with this name.")
@click.option(
    "--displacement",
    is_flag=True,
    help="With --compare: a panel per animation of how far the posed model moves between "
    "the two files over time (measured on every skinned and mesh vertex and shell point; "
    "and the per-joint ball bound the certificate samples). Both files must have the same "
    "node hierarchy; the model is INPUT's.",
)
@click.option(
    "--distance-tolerance",
    metavar="LENGTH|PERCENT",
    help="With --displacement: draw this tolerance (scene units or a percentage of INPUT's "
    "model size, '0.1%').",
)
@click.option(
    "--shell-distance",
    metavar="LENGTH|PERCENT",
    help="With --displacement: how far around a node without geometry its shell points are "
    "[default: 1% of the model's size].",
)
@_csv_input_options
@_bvh_input_options
@common_options
@handle_errors
def plot(
    input_path: str,
    output_path: str,
    compare: str | None,
    channel: str | None,
    animation: str | None,
    displacement: bool,
    distance_tolerance: str | None,
    shell_distance: str | None,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    bvh_scale: str,
    bvh_positions: str,
) -> None:
    """Draw rotation channels: angular speed over time, key times, and with --compare the
    angular error between two files; with --displacement too, how far the posed model
    moves between them. Needs the `plot` extra (matplotlib).

    \b
    Examples:
      quatanim plot walk.glb -o walk.png
      quatanim plot walk.glb --compare build/walk.glb -o walk.png
      quatanim plot Fox.glb --animation Walk --channel b_Head_05 -o head.svg
      quatanim plot Fox.glb --compare out.glb --displacement --distance-tolerance 0.1% -o f.png
    """
    from quatanim import pipeline
    from quatanim.errors import OptionError, QuatanimError
    from quatanim.plot import check_image_path, plot_clips

    try:
        check_image_path(output_path)
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None
    if displacement and compare is None:
        raise click.UsageError("--displacement needs --compare (the file to measure against)")
    lengths = (("--distance-tolerance", distance_tolerance), ("--shell-distance", shell_distance))
    for flag, value in lengths:
        if value is not None and not displacement:
            raise click.UsageError(f"{flag} needs --displacement")
    options = _csv_options(order, radians, input_fps, matrix_tolerance)
    bvh = _bvh_options(bvh_scale, bvh_positions)
    clips, doc = pipeline.read_clips(input_path, options, bvh)
    every = clips
    if animation is not None:
        clips = [c for c in clips if c.name == animation]
        if not clips:
            raise QuatanimError(f"{input_path}: no animation named {animation!r}")
    other, other_doc = pipeline.read_clips(compare, options, bvh) if compare else (None, None)
    moved: dict[str, Any] = {}
    if displacement:
        assert compare is not None and other is not None
        moved = _plot_displacement(
            input_path, every, doc, compare, other, other_doc, distance_tolerance, shell_distance
        )
    written = plot_clips(
        clips,
        output_path,
        compare=other,
        channel=channel,
        title=os.path.basename(input_path),
        compare_label=os.path.basename(compare) if compare else "compare",
        source=input_path,
        compare_source=compare,
        **moved,
    )
    _log(f"{input_path} -> {', '.join(written)}")


def _plot_displacement(
    input_path: str,
    clips: list[Any],
    doc: Any,
    compare_path: str,
    other: list[Any],
    other_doc: Any,
    distance_tolerance: str | None,
    shell_distance: str | None,
) -> dict[str, Any]:
    """`plot_clips`'s displacement arguments: the input's posed model, the compare file's
    animations matched with its own (the hierarchies must match)."""
    from quatanim import compare
    from quatanim.errors import OptionError, QuatanimError

    try:
        model = compare.make_model(input_path, clips, doc, shell=shell_distance)
        compare.check_shell(input_path, model.bodies)
        target = compare.tolerance(distance_tolerance, model) if distance_tolerance else None
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None
    pairing = compare.pair(
        model, compare.model_skeleton(other_doc, other), other, rests=other_doc is not None
    )
    if pairing.hierarchy:
        raise QuatanimError(
            f"{compare_path}: --displacement poses both files on {input_path}'s model, and "
            f"their node hierarchies differ: {pairing.hierarchy[0]}"
        )
    paired = {id(model.clips[r]): clip for r, clip in pairing.pairs}

    def curve(clip: Any, times: Any) -> Any:
        counterpart = paired.get(id(clip))
        if counterpart is None:
            return None
        return compare.displacement_curve(model.skeleton, model.bodies, clip, counterpart, times)

    return {
        "displacement": curve,
        "points": compare.point_count(model.bodies),
        "tolerance": target,
    }


# -- validate -------------------------------------------------------------------------------
@main.command(context_settings=CONTEXT_SETTINGS)
@click.argument("inputs", metavar="INPUT...", nargs=-1, required=True)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["text", "json", "junit"]),
    default="text",
    show_default=True,
    help="Report format on stdout.",
)
@click.option("--strict", is_flag=True, help="Warnings count as failures (exit 1).")
@click.option("--ignore", default="", metavar="CODE,...", help="Codes to leave out.")
@click.option(
    "--unit-tolerance",
    type=_FloatRange(min=0, min_open=True),
    default=0.00769,
    show_default=True,
    help="Largest | |q| - 1 | of a rotation key (default: the Khronos validator's "
    "threshold; e.g. 1e-6 is stricter).",
)
@click.option(
    "--max-angular-speed",
    type=_FloatRange(min=0, min_open=True),
    help="Warn where rotation speed exceeds this, deg/s.",
)
@click.option(
    "--loop",
    is_flag=True,
    help="The animations loop: warn where the last key differs from the first.",
)
@click.option(
    "--loop-tolerance",
    type=_FloatRange(min=0),
    default=0.1,
    show_default=True,
    help="With --loop: largest rotation seam, degrees.",
)
@click.option(
    "--gimbal-tolerance",
    type=_FloatRange(min=0),
    default=1.0,
    show_default=True,
    help="CSV Euler keys within this many degrees of gimbal lock get a warning.",
)
@click.option(
    "--reference",
    type=click.Path(dir_okay=False),
    help="Compare every input with this file (e.g. the source of a processed asset) on the "
    "posed model, with --distance-tolerance: the hierarchy and animations must match, and "
    "every point a viewer sees must stay within the distance at every instant (certified, "
    "and measured on the actual vertices).",
)
@click.option(
    "--distance-tolerance",
    metavar="LENGTH|PERCENT",
    help="With --reference: the largest displacement of any point of the posed model "
    "(skinned or mesh vertex, shell point around a node without geometry), in scene units "
    "or as a percentage of the reference's model size ('0.1%').",
)
@click.option(
    "--shell-distance",
    metavar="LENGTH|PERCENT",
    help="With --reference: how far around a node without geometry its shell points are "
    "(scene units or a percentage of the model's size) [default: 1%].",
)
@click.option(
    "--animation",
    metavar="NAME",
    help="With --reference: compare with the reference's animation NAME only, matched with "
    "the input's animation of that name, else with its only one (a BVH holds one: "
    "'convert Fox.glb -o walk.bvh --animation Walk').",
)
@_csv_input_options
@_bvh_input_options
@common_options
def validate(
    inputs: tuple[str, ...],
    fmt: str,
    strict: bool,
    ignore: str,
    unit_tolerance: float,
    max_angular_speed: float | None,
    loop: bool,
    loop_tolerance: float,
    gimbal_tolerance: float,
    reference: str | None,
    distance_tolerance: str | None,
    shell_distance: str | None,
    animation: str | None,
    order: str | None,
    radians: bool,
    input_fps: float | None,
    matrix_tolerance: float,
    bvh_scale: str,
    bvh_positions: str,
) -> None:
    """Check animation files for CI: exit 0 clean, 1 problems found, 2 could not run.

    Inputs are files, folders (searched for .glb, .gltf, .csv, .bvh) or glob patterns. Every
    finding has a stable code, a severity (error, warning, info) and a place (JSON pointer
    or CSV line, node and path, key time); the codes are listed in docs/VALIDATION.md.

    \b
    Examples:
      quatanim validate assets/**/*.glb
      quatanim validate assets/ --format json > report.json
      quatanim validate assets/ --format junit > junit.xml
      quatanim validate keys.csv --order zxy --max-angular-speed 720
      quatanim validate build/Fox.glb --reference Fox.glb --distance-tolerance 0.1%
    """
    from quatanim import validate as v
    from quatanim.batch import expand_inputs
    from quatanim.checks import KeyRules
    from quatanim.errors import OptionError, QuatanimError
    from quatanim.validate_report import exit_code, render

    codes = {c.strip() for c in ignore.split(",") if c.strip()}
    try:
        options = v.ValidateOptions(
            rules=KeyRules(
                unit_tolerance=unit_tolerance,
                max_angular_speed_deg=max_angular_speed,
                loop=loop,
                loop_tolerance_deg=loop_tolerance,
            ),
            gimbal_tolerance_deg=gimbal_tolerance,
            csv=_csv_options(order, radians, input_fps, matrix_tolerance, densify=False),
            bvh=_bvh_options(bvh_scale, bvh_positions, densify=False),
            ignore=frozenset(codes),
            reference=reference,
            distance_tolerance=distance_tolerance,
            shell_distance=shell_distance,
            animation=animation,
        )
    except OptionError as exc:
        raise click.UsageError(str(exc)) from None
    try:
        files = [path for path, _ in expand_inputs(inputs)]
        # The reference is read once; one that cannot be read stops the run (exit 2).
        ref = v.read_reference(options) if reference is not None else None
    except QuatanimError as exc:
        if _State.debug:
            raise
        click.echo(f"Error: {exc}", err=True)
        sys.exit(2)
    reports = [v.validate_file(path, options, reference=ref) for path in files]
    click.echo(render(reports, fmt, strict=strict), nl=False)
    sys.exit(exit_code(reports, strict=strict))


if __name__ == "__main__":  # pragma: no cover
    main()
