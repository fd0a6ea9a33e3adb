"""Many files in one command: input expansion, output naming, parallel jobs, progress.

Each file is an independent job (own input, own output, deterministic), so a batch can run
in parallel here (``--jobs``) or be split across machines by the build system or CI runner
that calls quatanim (``make -j``, a CI matrix) with identical results.
"""

from __future__ import annotations

import contextlib
import glob
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from quatanim.errors import InputError, OutputError, QuatanimError

ANIMATION_EXTENSIONS = (".glb", ".gltf", ".csv", ".bvh")


@dataclass(frozen=True)
class Job:
    """One input and where its output goes ('' for commands without output files)."""

    input: str
    output: str = ""
    #: Create the output's folder first (outputs mirrored under --out-dir); a single
    #: -o output must go to an existing folder.
    make_dirs: bool = False


@dataclass
class Outcome:
    job: Job
    ok: bool
    value: Any = None
    error: str | None = None
    exit_code: int = 0
    #: Folders the job created for its output (innermost first).
    made: tuple[str, ...] = ()


def expand_inputs(
    args: Sequence[str],
    extensions: Sequence[str] = ANIMATION_EXTENSIONS,
    *,
    exclude: str | None = None,
) -> list[tuple[str, str]]:
    """Paths, directories (searched recursively) and glob patterns → (file, base) pairs.

    `base` is the folder the file's output name is taken relative to: the directory given,
    the fixed prefix of a glob, or the file's own folder. Order: as given, each expansion
    sorted, duplicates dropped (the same file however spelled). Files inside the folder
    `exclude` (the batch's --out-dir: its outputs are no inputs) are left out of folders and
    patterns. A folder with no such file, and a pattern that matches none, is an error.
    """
    out: dict[str, str] = {}
    seen: set[str] = set()
    skip = os.path.realpath(exclude) if exclude is not None else None

    def inside_skip(path: str) -> bool:
        return skip is not None and (
            os.path.realpath(path) == skip or os.path.realpath(path).startswith(skip + os.sep)
        )

    def add(path: str, base: str) -> None:
        real = os.path.realpath(path)
        if real not in seen:
            seen.add(real)
            out[path] = base

    kinds = (
        ", ".join(extensions[:-1]) + f" or {extensions[-1]}"
        if len(extensions) > 1
        else extensions[0]
    )
    for arg in args:
        if any(ch in arg for ch in "*?["):
            matches = sorted(glob.glob(arg, recursive=True))
            base = _glob_base(arg)
            files = [
                m
                for m in matches
                if os.path.isfile(m)
                and os.path.splitext(m)[1].lower() in extensions
                and not inside_skip(m)
            ]
            if not files:
                raise InputError(arg, None, "no file matches this pattern")
            for m in files:
                add(m, base)
        elif os.path.isdir(arg):
            found = []
            for root, dirs, names in os.walk(arg):
                dirs[:] = sorted(d for d in dirs if not inside_skip(os.path.join(root, d)))
                for name in sorted(names):
                    if os.path.splitext(name)[1].lower() in extensions:
                        found.append(os.path.join(root, name))
            if not found:
                raise InputError(arg, None, f"no {kinds} file in this folder")
            for f in found:
                add(f, arg)
        else:
            add(arg, os.path.dirname(arg))
    return list(out.items())


def _glob_base(pattern: str) -> str:
    parts = []
    for part in pattern.split(os.sep):
        if any(ch in part for ch in "*?["):
            break
        parts.append(part)
    return os.sep.join(parts) if parts else "."


def plan_outputs(
    inputs: list[tuple[str, str]],
    *,
    output: str | None,
    out_dir: str | None,
    extension: str | None = None,
) -> list[Job]:
    """Where each input's output goes: `output` for a single input, or `out_dir` mirroring
    the input names relative to their base (with `extension` replacing theirs if given)."""
    if output is not None and out_dir is not None:
        raise OutputError("-o/--output and --out-dir are exclusive")
    if extension is not None and out_dir is None:
        raise OutputError("--ext names the output type of --out-dir; with -o the name says it")
    if output is not None:
        if len(inputs) != 1:
            raise OutputError(
                f"-o/--output names one file but there are {len(inputs)} inputs; use --out-dir"
            )
        return [Job(inputs[0][0], output)]
    if out_dir is None:
        raise OutputError("no output: give -o FILE (one input) or --out-dir DIR")
    jobs = []
    seen: dict[str, str] = {}
    inputs_at = {os.path.realpath(path): path for path, _ in inputs}
    for path, base in inputs:
        rel = os.path.relpath(path, base) if base else os.path.basename(path)
        if rel.startswith(".."):
            rel = os.path.basename(path)
        stem, ext = os.path.splitext(rel)
        # CSV and BVH inputs become .glb unless `extension` says otherwise.
        new_ext = extension or (".glb" if ext.lower() in (".csv", ".bvh") else ext)
        target = os.path.join(out_dir, stem + new_ext)
        if target in seen:
            raise OutputError(f"{target}: both {seen[target]} and {path} would be written here")
        other = inputs_at.get(os.path.realpath(target))
        if other is not None and other != path:
            raise OutputError(
                f"{target}: the output of {path} would overwrite {other}, another input of "
                "this run; expected an --out-dir apart from the inputs"
            )
        seen[target] = path
        jobs.append(Job(path, target, make_dirs=True))
    return jobs


def _run_one(func: Callable[[Job], Any], job: Job) -> Outcome:
    made: list[str] = []  # folders this job creates (`_remove_empty` after a failure)
    try:
        if job.output and job.make_dirs:
            folder = os.path.dirname(os.path.abspath(job.output))
            while not os.path.isdir(folder):
                made.append(folder)
                folder = os.path.dirname(folder)
            os.makedirs(os.path.dirname(os.path.abspath(job.output)), exist_ok=True)
        return Outcome(job, True, func(job))
    except QuatanimError as exc:
        return Outcome(job, False, error=str(exc), exit_code=exc.exit_code, made=tuple(made))


def _remove_empty(outcomes: list[Outcome]) -> list[Outcome]:
    """After every job ran: the folders failed jobs created that stayed empty are removed
    (a batch leaves no empty output folder behind; one another job wrote into stays)."""
    for outcome in outcomes:
        if not outcome.ok:
            for folder in outcome.made:
                with contextlib.suppress(OSError):
                    os.rmdir(folder)
    return outcomes


def run_jobs(
    func: Callable[[Job], Any],
    jobs: list[Job],
    *,
    workers: int = 1,
    progress: bool = False,
    debug: bool = False,
) -> list[Outcome]:
    """Run `func` on every job, `workers` processes at once; results in job order.

    One failing file does not stop the others. `func` must be picklable (a module-level
    function or functools.partial of one) when workers > 1.
    """
    if debug or workers <= 1 or len(jobs) <= 1:
        results = []
        for i, job in enumerate(jobs):
            if debug:
                results.append(Outcome(job, True, func(job)))
            else:
                results.append(_run_one(func, job))
            _progress(progress, i + 1, len(jobs), job.input)
        _progress_done(progress)
        return _remove_empty(results)
    from concurrent.futures import ProcessPoolExecutor

    results_by_index: dict[int, Outcome] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_run_one, func, job): i for i, job in enumerate(jobs)}
        from concurrent.futures import as_completed

        for done, future in enumerate(as_completed(futures), 1):
            i = futures[future]
            results_by_index[i] = future.result()
            _progress(progress, done, len(jobs), jobs[i].input)
    _progress_done(progress)
    return _remove_empty([results_by_index[i] for i in range(len(jobs))])


def _progress(enabled: bool, done: int, total: int, name: str) -> None:
    if not enabled:
        return
    width = 30
    filled = width * done // total
    short = name if len(name) <= 40 else "..." + name[-37:]
    sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} {short:<40}")
    sys.stderr.flush()


def _progress_done(enabled: bool) -> None:
    if enabled:
        sys.stderr.write("\r" + " " * 80 + "\r")
        sys.stderr.flush()


def summary_line(outcomes: Iterable[Outcome], verb: str) -> str:
    outcomes = list(outcomes)
    failed = sum(1 for o in outcomes if not o.ok)
    return (
        f"{len(outcomes)} file{'' if len(outcomes) == 1 else 's'} {verb}: "
        f"{len(outcomes) - failed} ok, {failed} failed"
    )
