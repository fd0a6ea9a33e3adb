"""Whole jobs, one call each: what the CLI commands run (read → operate → write).

Each function takes paths and options, raises `QuatanimError` subclasses for anything a user
can fix, and returns a `JobResult` describing what it did (for the CLI's summary lines).
Heavy modules (trimesh) are imported only by the jobs that need them.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeGuard

from quatanim.errors import InputError, OptionError, OutputError, QuatanimError, UnsupportedError
from quatanim.io.atomic import same_file
from quatanim.model import Clip, Track

if TYPE_CHECKING:
    from quatanim.batch import Job
    from quatanim.compress import AnimationReport, CompressedClip
    from quatanim.io.bvh_read import BvhDocument
    from quatanim.io.csv_read import CsvOptions
    from quatanim.io.csv_write import CsvWriteOptions
    from quatanim.io.gltf_doc import GltfDocument
    from quatanim.limits import KeyBudget
    from quatanim.options import BvhOptions, BvhWriteOptions, CompressOptions, EncodeTolerances
    from quatanim.resample import ChannelReport, ResampleOptions
    from quatanim.retime import RetimeOptions


@dataclass
class JobResult:
    """What a job did: files written, counts, and notes worth telling the user."""

    outputs: list[str] = field(default_factory=list)
    animations: int = 0
    tracks: int = 0
    keys: int = 0
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    keys_in: int = 0
    seconds: float = 0.0
    reports: list[ChannelReport] = field(default_factory=list)
    #: With --distance-tolerance: one `quatanim.distance.DistanceReport` per animation.
    distance: list[Any] = field(default_factory=list)
    #: Animation bytes (`quatanim.io.gltf_bytes`) of the input and of the glTF written (None
    #: when no glTF is written); a CSV input counts as the float32 glTF of its keys.
    bytes_in: int | None = None
    bytes_out: int | None = None
    #: Per animation, how compressed data was laid out (empty without --compress).
    animations_written: list[AnimationReport] = field(default_factory=list)

    def count(self, clips: list[Clip]) -> None:
        self.animations = len(clips)
        self.tracks = sum(len(c.tracks) for c in clips)
        self.keys = sum(t.key_count for c in clips for t in c.tracks)


#: What each kind of file is called in messages about types.
INPUT_TYPES = ".csv, .bvh, .glb or .gltf"
OUTPUT_TYPES = ".glb, .gltf, .csv or .bvh"


def file_kind(path: str) -> str:
    """ "gltf" for .glb/.gltf, "csv" for .csv, "bvh" for .bvh, else the extension (or
    "(none)")."""
    ext = os.path.splitext(path)[1].lower()
    if ext in (".glb", ".gltf"):
        return "gltf"
    if ext in (".csv", ".bvh"):
        return ext[1:]
    return ext or "(none)"


def check_output(inputs: list[str], output: str, *, in_place: bool = False) -> None:
    """Refuse to overwrite an input unless asked (`in_place`)."""
    for path in inputs:
        if not in_place and same_file(path, output):
            raise OutputError(
                f"{output}: is an input file; refusing to overwrite it (use --in-place)"
            )


def written_files(output_path: str, *, embed: bool = False) -> list[str]:
    """The files writing `output_path` makes: a .gltf's .bin beside it too (unless
    embedded)."""
    if output_path.lower().endswith(".gltf") and not embed:
        return [os.path.splitext(output_path)[0] + ".bin", output_path]
    return [output_path]


def check_report_path(
    report_path: str, inputs: Sequence[str], outputs: Sequence[str], *, embed: bool = False
) -> None:
    """--report must name a file of its own: not an input (--in-place does not apply to it)
    nor a file an output writes (the report would replace it). A usage error."""

    def same(a: str, b: str) -> bool:
        return os.path.abspath(a) == os.path.abspath(b) or same_file(a, b)

    for path in inputs:
        if same(path, report_path):
            raise OptionError(
                f"{report_path}: --report names an input file; expected a file of its own"
            )
    for output in outputs:
        for written in written_files(output, embed=embed):
            if same(written, report_path):
                what = "the output" if written == output else f"the buffer {output} writes"
                raise OptionError(
                    f"{report_path}: --report names {what}; expected a file of its own"
                )


def input_files(input_path: str, doc: object, *extra: str | None, in_place: bool) -> list[str]:
    """The files a job's outputs must not replace unless asked (`in_place`): the input, the
    files a glTF input is made of (its .bin, its images) and `extra` inputs (--onto,
    --mesh)."""
    from quatanim.io.gltf_doc import GltfDocument

    if in_place:
        return []
    files = [input_path, *(e for e in extra if e)]
    if isinstance(doc, GltfDocument):
        files += doc.local_files()
    return files


def read_clips(
    path: str,
    csv_options: CsvOptions | None = None,
    bvh_options: BvhOptions | None = None,
    *,
    budget: KeyBudget | None = None,
) -> tuple[list[Clip], object]:
    """Read any supported input: (clips, the document they came from: the glTF document,
    the BVH file's `BvhDocument` (its skeleton and frame time), or None for CSV). The keys
    read are added to `budget` (the file's `quatanim.limits.KeyBudget`), when given; Euler
    densification (CSV, BVH) takes from it."""
    kind = file_kind(path)
    if kind == "bvh":
        from quatanim.io.bvh_read import read_bvh
        from quatanim.ops import fix_clip_signs

        # Euler angles give quaternions of either sign: shortest arcs between frames.
        clips, bvh = read_bvh(path, bvh_options, budget=budget)
        return [fix_clip_signs(c) for c in clips], bvh
    if kind == "csv":
        from quatanim.io.csv_read import read_csv
        from quatanim.ops import fix_clip_signs, normalize_clip_rotations

        # CSV rotations are written by people and tools with any norm and sign: unit
        # length and shortest arcs between keys, as glTF expects.
        clips = read_csv(path, csv_options, budget=budget)
        return [fix_clip_signs(normalize_clip_rotations(c), cubic=True) for c in clips], None
    if kind == "gltf":
        from quatanim.io.gltf_doc import load_gltf
        from quatanim.io.gltf_read import read_clips as read_gltf_clips

        doc = load_gltf(path)
        clips = read_gltf_clips(doc)
        if budget is not None:
            budget.add_input(sum(t.key_count for c in clips for t in c.tracks))
        return clips, doc
    raise InputError(path, None, f"unsupported input type {kind}; expected {INPUT_TYPES}")


def is_bvh_document(doc: object) -> TypeGuard[BvhDocument]:
    """Whether `doc` is what the BVH reader returns, without importing that reader when no
    BVH file was read (start-up: most runs read glTF or CSV)."""
    reader = sys.modules.get("quatanim.io.bvh_read")
    return reader is not None and isinstance(doc, reader.BvhDocument)


def reader_warnings(doc: object) -> list[str]:
    """What the reader warned about without stopping (a BVH file's Frames count, a glTF's
    required extensions quatanim does not know)."""
    from quatanim.io.gltf_doc import GltfDocument

    if is_bvh_document(doc):
        return doc.warnings
    if isinstance(doc, GltfDocument):
        from quatanim.io.gltf_rewrite import UNKNOWN_EXTENSION, unknown_required_extensions

        return [
            f"{doc.path}: /extensionsRequired/{i}: {UNKNOWN_EXTENSION.format(name=name)}"
            for i, name in unknown_required_extensions(doc)
        ]
    return []


def source_frame_time(clip: Clip, doc: object) -> tuple[float, bool]:
    """The source's frame time for a BVH output (seconds, and whether it is exact): a BVH
    file's Frame Time, else the spacing of the clip's densest keys."""
    from quatanim.io.bvh_write import key_frame_time

    if is_bvh_document(doc):
        return doc.frame_time, True
    return key_frame_time(clip), False


def _bvh_clip(
    clips: list[Clip], output_path: str, write: BvhWriteOptions | None, input_path: str
) -> list[Clip]:
    """For a BVH output: the one clip to write (a list of it); other outputs: all clips."""
    animation = write.animation if write is not None else None
    if file_kind(output_path) != "bvh":
        if animation is not None:
            raise OptionError(f"{output_path}: --animation chooses the animation of a BVH output")
        return clips
    from quatanim.io.bvh_write import choose_clip

    return [choose_clip(clips, animation, input_path)]


def convert(
    input_path: str,
    output_path: str,
    *,
    csv_options: CsvOptions | None = None,
    csv_write: CsvWriteOptions | None = None,
    bvh_options: BvhOptions | None = None,
    bvh_write: BvhWriteOptions | None = None,
    mesh_path: str | None = None,
    onto: str | None = None,
    embed: bool = False,
    in_place: bool = False,
    compression: CompressOptions | None = None,
    tolerances: EncodeTolerances | None = None,
) -> JobResult:
    """Convert keyframes between CSV and glTF (and glTF to glTF).

    - CSV → glTF: a new scene, one node per target carrying `mesh_path` (any format trimesh
      loads; default an axis triad), or with `onto` the animations are added to that model,
      matching targets to node names (an animation of the same name is replaced).
    - glTF → glTF: every animation re-encoded with rotations sign-fixed (shortest arc); all
      else kept byte for byte.
    - glTF → CSV: every channel's keys (see `quatanim.io.csv_write`).
    - BVH → glTF: a node per joint, its rotation (and translation) animated, and a skinned
      stick figure (`quatanim.io.scene.build_skeleton_scene`); → CSV: every joint's keys.
    - any → BVH: one animation (`bvh_write.animation`) on its node hierarchy, sampled at
      `bvh_write.fps` or the source's frame rate (see `quatanim.io.bvh_write`).

    With `compression` (glTF out), every key is kept and stored as it says, each value
    within `tolerances` (default: 0.1° and resample's other defaults).
    """
    compressing = compression is not None and compression.enabled
    _check_kinds(input_path, output_path, embed=embed, compress=compressing, bvh_write=bvh_write)
    in_kind, out_kind = file_kind(input_path), file_kind(output_path)
    if onto is not None and (in_kind != "csv" or out_kind != "gltf"):
        raise OptionError(f"{output_path}: --onto needs a CSV input and a glTF output")
    check_applicable([(input_path, output_path)], mesh_path=mesh_path if onto is None else None)
    check_output([input_path] + ([onto] if onto else []), output_path, in_place=in_place)
    clips, doc = read_clips(input_path, csv_options, bvh_options)
    refuse_bad_rotations(input_path, clips)
    clips = _bvh_clip(clips, output_path, bvh_write, input_path)
    result = JobResult(
        notes=[f"{input_path}: {n}" for c in clips for n in c.notes],
        warnings=reader_warnings(doc),
    )
    result.bytes_in = _input_bytes(clips, doc)
    if in_kind == "gltf":
        from quatanim.ops import fix_clip_signs

        clips = [fix_clip_signs(c) for c in clips]
        result.notes = [f"{input_path}: {n}" for c in clips for n in c.notes]

    def encode(incoming: list[Clip]) -> tuple[list[Clip], Any]:
        """The clips as stored (compressed, every key kept) and the writer for them."""
        if not compressing:
            return incoming, None
        assert compression is not None
        from quatanim.compress import compress_clip

        options = tolerances.as_resample() if tolerances is not None else None
        done = [compress_clip(c, options, compression, keep_keys=True) for c in incoming]
        result.reports = [r for c in done for r in c.reports]
        result.animations_written = [c.animation for c in done]
        return [c.clip for c in done], _writer_factory(compression, done)

    made: list[Any] = []

    def encode_and_keep(incoming: list[Clip]) -> tuple[list[Clip], Any]:
        out, factory = encode(incoming)
        made.append(factory)
        return out, factory

    keep = input_files(input_path, doc, onto, mesh_path, in_place=in_place)
    if onto is not None:
        out_doc, warnings = add_onto(clips, onto, encode_and_keep)
        result.warnings.extend(warnings)
        base = input_files(onto, out_doc, in_place=in_place)  # the model it was added to
        result.outputs = out_doc.save(output_path, embed=embed, keep=keep + base)
        result.bytes_out = _output_bytes(out_doc)
    else:
        clips, factory = encode_and_keep(clips)
        result.outputs, result.bytes_out = _write(
            clips,
            doc,
            output_path,
            csv_write=csv_write,
            bvh_write=bvh_write,
            mesh_path=mesh_path,
            embed=embed,
            warnings=result.warnings,
            factory=factory,
            keep=keep,
        )
    for made_factory in made:
        if made_factory is not None:
            made_factory.settle()
    result.count(clips)
    return result


def _writer_factory(compression: CompressOptions | None, compressed: list[CompressedClip]) -> Any:
    """What writes new animation data: a plain `BinaryWriter`, or an `EncodingWriter` for the
    compressed clips."""
    if compression is None or not compression.enabled:
        return None
    from quatanim.io.gltf_compress import EncodingWriter

    encoded = [t for c in compressed for t in c.tracks]
    extension = compression.extension if compression.compress == "meshopt" else None
    version = 1 if compression.meshopt_extension == "khr" else 0
    made: list[EncodingWriter] = []

    def factory(doc: GltfDocument) -> EncodingWriter:
        writer = EncodingWriter(doc, encoded=encoded, extension=extension, version=version)
        made.append(writer)
        return writer

    def settle() -> None:
        """Once written: the report rows of streams stored plain (tiny ones) say so."""
        done = made[-1].compressed if made else set()
        for clip in compressed:
            for row in clip.reports:
                enc = getattr(row, "encoding", None)
                if enc is not None and enc.get("compression") and _stream_of(enc) not in done:
                    enc["compression"] = None
                    enc["filter"] = None
                times = getattr(row, "time", None)
                if times is not None:
                    times["compression"] = extension if "time" in done else None

    factory.settle = settle  # type: ignore[attr-defined]
    return factory


def _stream_of(encoding: dict[str, Any]) -> str:
    """The stream (compressed view) a report row's encoding is written in."""
    filt = encoding.get("filter")
    if filt == "QUATERNION":
        return "quaternion"
    if filt == "EXPONENTIAL":
        return "exponential"
    return "float" if encoding.get("component_type") == "FLOAT" else "integer"


def _input_bytes(clips: list[Clip], doc: object) -> int:
    """Animation bytes of the input: measured for glTF; for CSV what its keys take as the
    float32 glTF `convert` writes (identical key times stored once)."""
    from quatanim.io.gltf_doc import GltfDocument

    if isinstance(doc, GltfDocument):
        from quatanim.io.gltf_bytes import animation_bytes

        return animation_bytes(doc).total
    seen: set[bytes] = set()
    total = 0
    for clip in clips:
        for track in clip.tracks:
            import numpy as np

            key = np.asarray(track.times, dtype=np.float32).tobytes()
            if key not in seen:
                seen.add(key)
                total += len(key)
            total += 4 * int(np.asarray(track.values).size)
    return total


def _output_bytes(doc: GltfDocument) -> int:
    from quatanim.io.gltf_bytes import animation_bytes

    return animation_bytes(doc).total


def write_clips(
    clips: list[Clip],
    doc: object,
    output_path: str,
    *,
    csv_write: CsvWriteOptions | None = None,
    bvh_write: BvhWriteOptions | None = None,
    mesh_path: str | None = None,
    embed: bool = False,
    frame_time: tuple[float, bool] | None = None,
    warnings: list[str] | None = None,
) -> list[str]:
    """Write clips by the output's extension: CSV; BVH (one clip on the hierarchy of `doc`:
    a BVH file's skeleton, a glTF's nodes, or one root per CSV target; at `frame_time`,
    (seconds, exact), default the source's); the glTF they came from (`doc`) with its
    animations replaced; or, for clips from CSV, a new scene (from BVH: the skeleton with a
    skinned stick figure). Returns the files written; warnings go to `warnings`."""
    return _write(
        clips,
        doc,
        output_path,
        csv_write=csv_write,
        bvh_write=bvh_write,
        mesh_path=mesh_path,
        embed=embed,
        frame_time=frame_time,
        warnings=warnings,
    )[0]


def _write(
    clips: list[Clip],
    doc: object,
    output_path: str,
    *,
    csv_write: CsvWriteOptions | None = None,
    bvh_write: BvhWriteOptions | None = None,
    mesh_path: str | None = None,
    embed: bool = False,
    frame_time: tuple[float, bool] | None = None,
    warnings: list[str] | None = None,
    factory: Any = None,
    keep: Sequence[str] = (),
) -> tuple[list[str], int | None]:
    """`write_clips`, new glTF animation data written through `factory` (a writer for the
    document; None: float32), and the animation bytes of the glTF written (None for CSV
    and BVH); a glTF's files never replace one of `keep` (`input_files`)."""
    from quatanim.io.gltf_doc import GltfDocument

    kind = file_kind(output_path)
    if kind in ("bvh", "csv") and isinstance(doc, GltfDocument) and warnings is not None:
        warnings.extend(_unwritten_pointers(doc, kind))
    if kind == "bvh":
        from quatanim.io.bvh_write import write_bvh
        from quatanim.io.gltf_read import read_skeleton
        from quatanim.options import BvhWriteOptions

        skeleton = None
        if is_bvh_document(doc):
            skeleton = doc.skeleton
        elif isinstance(doc, GltfDocument):
            skeleton = read_skeleton(doc)
        if frame_time is None and clips:
            frame_time = source_frame_time(clips[0], doc)
        seconds, exact = frame_time if frame_time is not None else (None, False)
        files, notes = write_bvh(
            clips,
            skeleton,
            output_path,
            bvh_write or BvhWriteOptions(),
            seconds,
            exact_frame_time=exact,
            source_angles=doc.angles if is_bvh_document(doc) else None,
        )
        if warnings is not None:
            warnings.extend(notes)
        return files, None
    if kind == "csv":
        from quatanim.io.csv_write import write_csv

        files = write_csv(
            clips, output_path, doc if isinstance(doc, GltfDocument) else None, csv_write
        )
        return files, None
    extra = {} if factory is None else {"writer_factory": factory}
    if is_bvh_document(doc):
        from quatanim.io.scene import build_skeleton_scene

        stem = os.path.splitext(os.path.basename(doc.path))[0]
        scene = build_skeleton_scene(clips, doc.skeleton, stem, **extra)
        return scene.save(output_path, embed=embed, keep=keep), _output_bytes(scene)
    if doc is not None:
        from quatanim.io.gltf_rewrite import replace_animations

        out = replace_animations(doc, clips, **extra)  # type: ignore[arg-type]
        return out.save(output_path, embed=embed, keep=keep), _output_bytes(out)
    from quatanim.io.mesh import axis_triad, load_mesh
    from quatanim.io.scene import build_scene

    mesh = load_mesh(mesh_path) if mesh_path else axis_triad()
    scene = build_scene(clips, mesh, **extra)
    return scene.save(output_path, embed=embed, keep=keep), _output_bytes(scene)


def _unwritten_pointers(doc: Any, kind: str) -> list[str]:
    """A warning for the KHR_animation_pointer channels of glTF `doc` that a CSV or BVH
    output (node channels only) cannot carry."""
    from quatanim.io.gltf_pointer import pointer_channel_counts

    counts = pointer_channel_counts(doc)
    if not counts:
        return []
    names = doc.items("animations")
    which = ", ".join(
        repr(names[a].get("name")) if isinstance(names[a].get("name"), str) else f"#{a}"
        for a in sorted(counts)
    )
    total = sum(counts.values())
    return [
        f"{doc.path}: {total} KHR_animation_pointer channel(s) (animation(s) {which}) are not "
        f"written: a {kind.upper()} holds node channels only; expected a glTF output to keep "
        "them"
    ]


def _retime(input_path: str, doc: object, clips: list[Clip], options: RetimeOptions) -> list[Clip]:
    """Every animation retimed, a glTF's KHR_animation_pointer channels with its node
    channels (written back into `doc`: `quatanim.io.gltf_pointer`)."""
    from quatanim.io.gltf_doc import GltfDocument
    from quatanim.retime import retime_with

    out = []
    changed = []
    for clip in clips:
        pointers = []
        if isinstance(doc, GltfDocument) and clip.source_index is not None:
            from quatanim.io.gltf_pointer import pointer_tracks

            pointers = pointer_tracks(doc, clip.source_index)
        try:
            new, retimed = retime_with(clip, options, [p.track for p in pointers])
        except QuatanimError as exc:
            raise InputError(input_path, None, str(exc)) from None
        out.append(new)
        for item, track in zip(pointers, retimed, strict=True):
            item.track = track
            changed.append(item)
    if changed:
        from quatanim.io.gltf_pointer import store_pointer_tracks

        assert isinstance(doc, GltfDocument)
        store_pointer_tracks(doc, changed)
    return out


def resample(
    input_path: str,
    output_path: str,
    options: ResampleOptions | None,
    *,
    retime: RetimeOptions | None = None,
    csv_options: CsvOptions | None = None,
    bvh_options: BvhOptions | None = None,
    bvh_write: BvhWriteOptions | None = None,
    report_path: str | None = None,
    mesh_path: str | None = None,
    embed: bool = False,
    in_place: bool = False,
    compression: CompressOptions | None = None,
    tolerances: EncodeTolerances | None = None,
) -> JobResult:
    """Retime (when `retime` is given) then resample (when `options` is given) every
    animation of a file; see `quatanim.resample` for the curves and the certified error.
    With `compression`, keys are placed and stored together (`quatanim.compress`; without
    `options`, every key is kept and stored within `tolerances`, default the defaults).
    Writes `report_path` (JSON, one row per channel) when given. A BVH output holds one
    animation (`bvh_write.animation`), at `bvh_write.fps`, else `options.fps`, else the
    input's frame rate (measured before retiming)."""
    import dataclasses
    import time

    from quatanim.limits import KeyBudget
    from quatanim.resample import SourceCurveError, resample_clip

    started = time.perf_counter()
    compressing = compression is not None and compression.enabled
    _check_kinds(input_path, output_path, embed=embed, compress=compressing, bvh_write=bvh_write)
    if report_path is not None:
        check_report_path(report_path, [input_path], [output_path], embed=embed)
    check_output([input_path], output_path, in_place=in_place)
    # One budget for everything that makes keys from this file's values (quatanim.limits).
    budget = KeyBudget(input_path)
    clips, doc = read_clips(input_path, csv_options, bvh_options, budget=budget)
    if (
        retime is not None
        or compressing
        or options is None
        or options.distance_tolerance is not None
        or file_kind(output_path) == "bvh"  # (one clip is written: the others are checked here)
    ):
        refuse_bad_rotations(input_path, clips)
    # (else resample_clip refuses them itself, on its threads, with the same error)
    clips = _bvh_clip(clips, output_path, bvh_write, input_path)
    result = JobResult(
        notes=[f"{input_path}: {n}" for c in clips for n in c.notes],
        warnings=reader_warnings(doc),
    )
    frame_time = None
    if file_kind(output_path) == "bvh":
        frame_time = source_frame_time(clips[0], doc)
        if options is not None and options.fps is not None:
            from quatanim.options import BvhWriteOptions

            write = bvh_write or BvhWriteOptions()
            if write.fps is None:
                bvh_write = dataclasses.replace(write, fps=options.fps)
    result.keys_in = sum(t.key_count for c in clips for t in c.tracks)
    result.bytes_in = _input_bytes(clips, doc)
    if retime is not None:
        clips = _retime(input_path, doc, clips, retime)
    compressed: list[CompressedClip] = []
    if compressing:
        assert compression is not None
        from quatanim.compress import compress_clip
        from quatanim.ops import fix_clip_signs

        rest = _rest_values(doc)
        context = (
            distance_context(input_path, doc, clips, options)
            if options is not None and options.distance_tolerance is not None
            else None
        )
        for clip in clips:
            try:
                if context is not None:
                    _, _, moved = context.resample(clip, compression, rest, budget)
                    result.distance.append(moved)
                    _warn_over_distance(input_path, moved, result.warnings)
                    done = moved.stored
                else:
                    done = compress_clip(
                        fix_clip_signs(clip),
                        options
                        if options is not None or tolerances is None
                        else tolerances.as_resample(),
                        compression,
                        keep_keys=options is None,
                        rest=rest,
                        budget=budget,
                    )
            except SourceCurveError as exc:
                raise UnsupportedError(input_path, _track_pointer(exc.track), str(exc)) from None
            compressed.append(done)
            result.reports.extend(done.reports)
            result.warnings.extend(f"{input_path}: {r.warning}" for r in done.reports if r.warning)
        clips = [c.clip for c in compressed]
        result.animations_written = [c.animation for c in compressed]
    elif options is not None:
        context = (
            distance_context(input_path, doc, clips, options)
            if options.distance_tolerance is not None
            else None
        )
        resampled = []
        for clip in clips:
            try:
                if context is not None:
                    new, rows, moved = context.resample(clip)
                    result.distance.append(moved)
                    _warn_over_distance(input_path, moved, result.warnings)
                else:
                    new, rows = resample_clip(clip, options, budget=budget)
            except SourceCurveError as exc:
                raise UnsupportedError(input_path, _track_pointer(exc.track), str(exc)) from None
            resampled.append(new)
            result.reports.extend(rows)
            result.warnings.extend(f"{input_path}: {r.warning}" for r in rows if r.warning)
        clips = resampled
    factory = _writer_factory(compression, compressed)
    result.outputs, result.bytes_out = _write(
        clips,
        doc,
        output_path,
        bvh_write=bvh_write,
        mesh_path=mesh_path,
        embed=embed,
        frame_time=frame_time,
        warnings=result.warnings,
        factory=factory,
        keep=input_files(input_path, doc, mesh_path, in_place=in_place),
    )
    if factory is not None:
        factory.settle()
    if report_path is not None and (options is not None or compressing):
        result.outputs.append(
            write_report(
                report_path,
                input_path,
                output_path,
                options,
                result.reports,
                result.distance,
                compression=compression,
                result=result,
            )
        )
    result.count(clips)
    result.seconds = time.perf_counter() - started
    return result


@dataclass
class DistanceContext:
    """What a --distance-tolerance resample of one file needs: its node hierarchy, the
    bodies the nodes move, the distance in scene units and the options."""

    path: str
    skeleton: Any
    bodies: Any
    distance: float
    options: ResampleOptions

    def resample(
        self,
        clip: Clip,
        compression: CompressOptions | None = None,
        rest: dict[tuple[int, str], Any] | None = None,
        budget: KeyBudget | None = None,
    ) -> tuple[Clip, list[Any], Any]:
        """`distance.resample_within_distance` of `clip`; with `compression`, stored
        compressed (`compress.compress_clip` with the per-channel tolerances it chooses)
        and certified as decoded: the report's `stored` is then the `CompressedClip`."""
        from quatanim import distance, posed
        from quatanim.resample import resample_jobs

        store = None
        store_all = None
        stored_bytes = None
        if compression is not None and compression.enabled:
            from quatanim.compress import PlanCache, channel_bytes, compress_clip
            from quatanim.ops import fix_clip_signs

            plain = self.options.without_distance()
            fixed = fix_clip_signs(clip)
            # Channels are planned at their rungs to price them, then again in each stored
            # attempt: each (track, tolerances, layout) once.
            plans: PlanCache = {}

            def store(per_track: dict[int, ResampleOptions]) -> tuple[Clip, list[Any], Any]:
                done = compress_clip(
                    fixed,
                    plain,
                    compression,
                    rest=rest,
                    budget=budget,
                    per_track=per_track,
                    cache=plans,
                )
                return done.clip, list(done.reports), done

            def stored_bytes(
                jobs: list[tuple[int, ResampleOptions]], keep_keys: bool = False
            ) -> list[int]:
                assert compression is not None
                return channel_bytes(
                    fixed, jobs, compression, budget=budget, keep_keys=keep_keys, cache=plans
                )

            hierarchy = None
            if self.options.compensates:
                from quatanim.compensate import Hierarchy

                hierarchy = Hierarchy.of(self.skeleton, fixed)

            def store_all(per_track: dict[int, ResampleOptions]) -> tuple[Clip, list[Any], Any]:
                done = compress_clip(
                    fixed,
                    plain,
                    compression,
                    keep_keys=True,
                    rest=rest,
                    budget=budget,
                    per_track=per_track,
                    collapse=True,
                    cache=plans,
                    hierarchy=hierarchy,
                )
                return done.clip, list(done.reports), done

        return distance.resample_within_distance(
            clip,
            self.skeleton,
            self.bodies.radius,
            self.bodies.kind,
            self.distance,
            self.options,
            lambda jobs: resample_jobs(jobs, clip.name),
            size=self.bodies.size,
            shell=self.bodies.shell,
            measure=lambda src, out, times: posed.measure(
                self.skeleton, self.bodies, src, out, times
            ),
            store=store,
            stored_bytes=stored_bytes,
            store_all=store_all,
            check=None if store is None else self._check,
            morph=self.bodies.morph_gains,
            clusters=self.bodies.clusters,
        )

    def _check(self, source: Clip, stored: Clip) -> float:
        """The bound `validate --reference` certifies for `stored` against `source`."""
        from quatanim import compare

        return compare.compare_clips(
            self.skeleton, self.bodies, source, stored, self.distance
        ).bound


def distance_context(
    path: str, doc: object, clips: list[Clip], options: ResampleOptions
) -> DistanceContext:
    """The hierarchy and bodies of an input for --distance-tolerance: a glTF's nodes with
    its skinned and rigid meshes (`gltf_bodies`), a BVH skeleton or a CSV file's targets
    (shell points only). A hierarchy that is not a tree is an error here (NODE_LOOP)."""
    import numpy as np

    from quatanim import compare, posed
    from quatanim.model import Joint, Skeleton
    from quatanim.options import parse_length

    if is_bvh_document(doc):
        skeleton = doc.skeleton
        bodies = posed.shell_bodies(skeleton, clips[0] if clips else None)
    elif doc is not None:
        from quatanim.io.gltf_bodies import read_bodies
        from quatanim.io.gltf_read import read_skeleton

        skeleton = read_skeleton(doc)  # type: ignore[arg-type]
        bodies = read_bodies(doc, skeleton)  # type: ignore[arg-type]
    else:  # CSV: every target its own node, at the origin unless it has a translation
        names = list(dict.fromkeys(t.target for c in clips for t in c.tracks))
        skeleton = Skeleton([Joint(name, None, np.zeros(3)) for name in names])
        bodies = posed.shell_bodies(skeleton, clips[0] if clips else None)
    value, relative = parse_length(options.distance_tolerance or "", "--distance-tolerance")
    if relative and not bodies.size > 0:
        raise InputError(
            path,
            None,
            f"--distance-tolerance {options.distance_tolerance!r} is a share of the model's "
            "size, and this file's model has no size (no mesh, joints all at one point); "
            "expected a distance in scene units",
        )
    bodies = bodies.with_shell(options.shell(bodies.size))
    compare.check_shell(path, bodies)
    return DistanceContext(path, skeleton, bodies, options.distance(bodies.size) or value, options)


def _rest_values(doc: object) -> dict[tuple[int, str], Any] | None:
    """The value of every node's rotation, translation, scale and morph weights when no
    animation plays (None for CSV input: its scene is made when written)."""
    from quatanim.io.gltf_doc import GltfDocument

    if not isinstance(doc, GltfDocument):
        return None
    import numpy as np

    out: dict[tuple[int, str], Any] = {}
    found = doc.json.get("meshes")
    meshes: list[Any] = found if isinstance(found, list) else []
    for i, node in enumerate(doc.json.get("nodes") or []):
        if not isinstance(node, dict) or "matrix" in node:
            continue
        defaults = {"rotation": [0.0, 0.0, 0.0, 1.0], "translation": [0.0] * 3, "scale": [1.0] * 3}
        for path, default in defaults.items():
            value = node.get(path, default)
            if isinstance(value, list) and all(isinstance(x, (int, float)) for x in value):
                out[(i, path)] = np.asarray(value, dtype=np.float64)
        weights = node.get("weights")
        mesh = node.get("mesh")
        if weights is None and isinstance(mesh, int) and 0 <= mesh < len(meshes):
            mesh_json = meshes[mesh] if isinstance(meshes[mesh], dict) else {}
            weights = mesh_json.get("weights")
            if weights is None:
                prims = mesh_json.get("primitives") or [{}]
                targets = prims[0].get("targets") if isinstance(prims[0], dict) else None
                weights = [0.0] * len(targets) if isinstance(targets, list) else None
        if isinstance(weights, list) and all(isinstance(x, (int, float)) for x in weights):
            out[(i, "weights")] = np.asarray(weights, dtype=np.float64)
    return out


def _warn_over_distance(input_path: str, moved: Any, warnings: list[str]) -> None:
    """Never silent: a distance resample whose certified bound stays above the tolerance
    (even the tightest placement does not certify it: non-unit keys, a curved source's
    proxy) says so."""
    if not moved.bound <= moved.tolerance:  # NaN too
        name = moved.animation if moved.animation is not None else "animation"
        warnings.append(
            f"{input_path}: {name}: the certified displacement bound {moved.bound:.4g} is "
            f"above --distance-tolerance {moved.tolerance:.4g} (measured {moved.measured:.4g}): "
            "even the tightest placement does not certify it"
        )


def refuse_bad_rotations(input_path: str, clips: list[Clip]) -> None:
    """Every command refuses rotation keys that are no rotation (zero, not finite), as
    resampling does: nothing would be written but NaN."""
    from quatanim.resample import SourceCurveError, check_rotation_keys

    for clip in clips:
        for track in clip.tracks:
            if track.path != "rotation":
                continue
            try:
                check_rotation_keys(track)
            except SourceCurveError as exc:
                raise UnsupportedError(input_path, _track_pointer(exc.track), str(exc)) from None


def _track_pointer(track: Track) -> str | None:
    """The JSON pointer of a glTF track's channel (None for CSV tracks)."""
    from quatanim.limits import track_where

    return track_where(track)


def retime(
    input_path: str,
    output_path: str,
    options: RetimeOptions,
    *,
    resample_options: ResampleOptions | None = None,
    **kwargs: Any,
) -> JobResult:
    """Retime every animation together; resample too when `resample_options` is given
    (keyword arguments as for `resample`)."""
    return resample(input_path, output_path, resample_options, retime=options, **kwargs)


def check_applicable(jobs: Sequence[tuple[str, str]], **given: Any) -> None:
    """An option given that applies to none of `jobs` ((input, output) paths, by type)
    changes nothing: an `OptionError` naming it. `given` maps an option's parameter name
    (`APPLIES`) to its value, which counts as given when it is not the option's default."""
    kinds = [(file_kind(i), file_kind(o)) for i, o in jobs]
    for name, value in given.items():
        flag, default, applies, what = APPLIES[name]
        if value == default or any(applies(i, o) for i, o in kinds):
            continue
        raise OptionError(f"{flag} applies to {what}, and no file here is one")


#: Per option that only some inputs or outputs take: its flag, its default, whether it
#: applies to a job (input type, output type) and to what (for the message).
APPLIES: dict[str, tuple[str, Any, Callable[[str, str], bool], str]] = {
    "target": ("--target", None, lambda i, o: i == "csv", "CSV inputs"),
    "mesh_path": (
        "--mesh",
        None,
        lambda i, o: i == "csv" and o == "gltf",
        "CSV inputs written as glTF (the mesh of a new scene)",
    ),
    "no_densify": ("--no-densify", False, lambda i, o: i in ("csv", "bvh"), "CSV and BVH inputs"),
    "wide": ("--wide", False, lambda i, o: o == "csv", "CSV outputs"),
    "rotation_format": ("--rotation", "quaternion", lambda i, o: o == "csv", "CSV outputs"),
    "radians": ("--radians", False, lambda i, o: i == "csv", "CSV inputs"),
    "input_fps": ("--input-fps", None, lambda i, o: i == "csv", "CSV inputs"),
    "matrix_tolerance": ("--matrix-tolerance", 1e-2, lambda i, o: i == "csv", "CSV inputs"),
    "order": (
        "--order",
        None,
        lambda i, o: i == "csv" or o in ("csv", "bvh"),
        "CSV inputs and CSV or BVH outputs",
    ),
    "bvh_scale": ("--bvh-scale", "1", lambda i, o: "bvh" in (i, o), "BVH inputs and outputs"),
    "bvh_positions": ("--bvh-positions", "replace", lambda i, o: i == "bvh", "BVH inputs"),
    "fps_convert": (
        "--fps",
        None,
        lambda i, o: i == "csv" or o == "bvh",
        "CSV inputs (a 'frame' column) and BVH outputs",
    ),
}


def _check_kinds(
    input_path: str,
    output_path: str,
    *,
    embed: bool = False,
    compress: bool = False,
    bvh_write: BvhWriteOptions | None = None,
) -> None:
    """The input's type (bad input) and the output's, with the options that only some
    outputs take (usage errors, `OptionError`), before anything is read."""
    in_kind, out_kind = file_kind(input_path), file_kind(output_path)
    if in_kind not in ("csv", "gltf", "bvh"):
        raise InputError(
            input_path, None, f"unsupported input type {in_kind}; expected {INPUT_TYPES}"
        )
    if out_kind not in ("csv", "gltf", "bvh"):
        raise OptionError(
            f"{output_path}: unsupported output type {out_kind}; expected {OUTPUT_TYPES}"
        )
    if compress and out_kind != "gltf":
        raise OptionError(f"{output_path}: --compress needs a glTF output (.glb or .gltf)")
    if bvh_write is not None and bvh_write.animation is not None and out_kind != "bvh":
        raise OptionError(f"{output_path}: --animation chooses the animation of a BVH output")
    if embed and out_kind != "gltf":
        # A .glb holds its buffer anyway (--embed changes nothing there); CSV and BVH have
        # no buffer to embed.
        raise OptionError(
            f"{output_path}: --embed needs a glTF output (.gltf; a .glb always holds its buffer)"
        )


def write_report(
    path: str,
    input_path: str,
    output_path: str,
    options: ResampleOptions | None,
    rows: list[ChannelReport],
    distance: list[Any] | None = None,
    *,
    compression: CompressOptions | None = None,
    result: JobResult | None = None,
) -> str:
    """The ``--report`` JSON: options used and one row per channel (stable key order); with
    compression also its options, the animation bytes in and out, and per animation the
    layout chosen and the bytes of each layout tried."""
    import json

    from quatanim.io.atomic import write_files_atomically

    document: dict[str, Any] = {
        "input": input_path,
        "output": output_path,
        "options": options.as_dict() if options is not None else None,
    }
    if compression is not None and compression.enabled and result is not None:
        document.update(_compression_part(compression, result))
    document["channels"] = [r.as_dict() for r in rows]
    if distance:
        document["distance"] = [d.as_dict() for d in distance]
    text = json.dumps(document, indent=2, ensure_ascii=False) + "\n"
    write_files_atomically([(path, text.encode("utf-8"))])
    return path


def add_onto(
    clips: list[Clip], base_path: str, encode: Any = None
) -> tuple[GltfDocument, list[str]]:
    """Add `clips` to the model in `base_path`, matching targets to node names; `encode`
    (the placed clips -> (clips as stored, writer factory or None)) stores them compressed.

    Returns the new document and warnings (targets with no node, animations replaced).
    """
    from quatanim.io.gltf_doc import load_gltf
    from quatanim.io.gltf_read import read_clips as read_gltf_clips
    from quatanim.io.gltf_rewrite import replace_animations

    doc = load_gltf(base_path)
    node_of_target = node_names(doc.items("nodes"))
    warnings: list[str] = []
    all_targets = {t for c in clips for t in c.targets}
    missing = sorted(t for t in all_targets if t not in node_of_target)
    if missing and len(missing) == len(all_targets):
        raise InputError(
            base_path,
            "/nodes",
            f"no node matches any target of the animation ({', '.join(missing)}); "
            "expected node names equal to the CSV targets",
        )
    if missing:
        warnings.append(
            f"{base_path}: no node named {', '.join(repr(m) for m in missing)}; "
            "those tracks were left out"
        )
    import dataclasses

    placed = []
    for clip in clips:
        tracks = [
            dataclasses.replace(t, node=node_of_target[t.target])
            for t in clip.tracks
            if t.target in node_of_target
        ]
        placed.append(Clip(clip.name, tracks, None, clip.notes))
    writer_factory = None
    if encode is not None:
        placed, writer_factory = encode(placed)
    existing = read_gltf_clips(doc)
    incoming = {c.name: c for c in placed}
    ordered: list[Clip] = []
    for clip in existing:
        # Unnamed animations go by "#<index>" in CSV, as the CSV writer names them.
        key = clip.name if clip.name else f"#{clip.source_index}"
        if key in incoming:
            warnings.append(f"{base_path}: replaced the existing animation {key!r}")
            # In its place, and named as it was ("#0" is only the CSV's name for an unnamed
            # one): what the CSV does not carry (KHR_animation_pointer channels, the
            # animation's extras) stays.
            ordered.append(
                dataclasses.replace(
                    incoming.pop(key), name=clip.name, source_index=clip.source_index
                )
            )
        else:
            ordered.append(clip)
    ordered.extend(incoming.values())
    extra = {} if writer_factory is None else {"writer_factory": writer_factory}
    return replace_animations(doc, ordered, **extra), warnings


def node_names(nodes: list[dict]) -> dict[str, int]:
    """Map target names to node indices: each node's name and ``#<index>`` for every node.

    When several nodes share a name, the name maps to the first (``#<index>`` still reaches
    the others).
    """
    names: dict[str, int] = {f"#{i}": i for i in range(len(nodes))}
    for i, node in enumerate(nodes):
        name = node.get("name")
        if isinstance(name, str) and name and name not in names:
            names[name] = i
    return names


# -- batch entry points (module level, so worker processes can run them) ----------------------
def convert_job(job: Job, **kwargs: Any) -> JobResult:
    """`convert` for one batch job."""
    return convert(job.input, job.output, **kwargs)


def resample_job(job: Job, **kwargs: Any) -> JobResult:
    """`resample` for one batch job."""
    return resample(job.input, job.output, kwargs.pop("options"), **kwargs)


def retime_job(job: Job, **kwargs: Any) -> JobResult:
    """`retime` for one batch job."""
    return retime(job.input, job.output, kwargs.pop("options"), **kwargs)


def _compression_part(compression: CompressOptions, result: JobResult) -> dict[str, Any]:
    return {
        "compression": compression.as_dict(),
        "animation_bytes": {"in": result.bytes_in, "out": result.bytes_out},
        "animations": [a.as_dict() for a in result.animations_written],
    }


def write_batch_report(
    path: str,
    options: ResampleOptions | None,
    results: list[tuple[Job, JobResult]],
    compression: CompressOptions | None = None,
) -> str:
    """One ``--report`` JSON for a batch: a ``files`` list of per-file reports."""
    import json

    from quatanim.io.atomic import write_files_atomically

    def part(result: JobResult) -> dict[str, Any]:
        if compression is None or not compression.enabled:
            return {}
        return _compression_part(compression, result)

    document = {
        "options": options.as_dict() if options is not None else None,
        "files": [
            {
                "input": job.input,
                "output": job.output,
                **part(result),
                "channels": [r.as_dict() for r in result.reports],
            }
            | ({"distance": [d.as_dict() for d in result.distance]} if result.distance else {})
            for job, result in results
        ],
    }
    text = json.dumps(document, indent=2, ensure_ascii=False) + "\n"
    write_files_atomically([(path, text.encode("utf-8"))])
    return path
