"""Option objects that state and enforce their own rules.

An options dataclass (`ResampleOptions`, `RetimeOptions`, used by `quatanim.resample` and
`quatanim.retime`) declares each field with `option`: its command-line flag, help text,
type and range. That one declaration serves the library (`check_fields`, called from
``__post_init__``, raises `OptionError` for a value out of range) and the command line
(`quatanim.cli` builds its click options from `specs`). Rules between fields (options that
exclude each other) live in the dataclass's own ``__post_init__``. This module imports no
numpy: the command line reads these declarations at start-up.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from quatanim.errors import OptionError


@dataclass(frozen=True)
class OptionSpec:
    """How one field is set on the command line and what values it takes.

    `kind` is the value type (float, int, str or bool: a flag); `choices` the allowed
    strings; `minimum` / `maximum` the range (`minimum_open`: the minimum itself is
    excluded); `default_text` what ``--help`` shows as the default when the field's default
    (None) stands for something else.
    """

    flag: str
    help: str
    kind: type
    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    minimum_open: bool = False
    maximum: float | None = None
    default_text: str | None = None

    def range_text(self) -> str:
        op = ">" if self.minimum_open else ">="
        lo = "" if self.minimum is None else f"{op} {self.minimum:g}"
        hi = "" if self.maximum is None else f"<= {self.maximum:g}"
        return " and ".join(p for p in (lo, hi) if p)

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` (None: nothing)."""
        if value is None or self.kind is bool:
            return None
        if self.kind is str and self.choices is None:
            return None if isinstance(value, str) else f"expected text, got {type(value).__name__}"
        if self.choices is not None:
            if value not in self.choices:
                return f"expected one of {', '.join(self.choices)}"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected a number, got {type(value).__name__}"
        if value != value:  # NaN: within no range, and an option without one needs a number
            return f"expected {self.range_text() or 'a number'}"
        if math.isinf(value):  # no option means anything by an infinite value
            limits = self.range_text()
            return "expected a finite number" + (f" ({limits})" if limits else "")
        if self.kind is int and value != int(value):
            return "expected a whole number"
        low_ok = (
            self.minimum is None
            or value > self.minimum
            or (value == self.minimum and not self.minimum_open)
        )
        high_ok = self.maximum is None or value <= self.maximum
        if not (low_ok and high_ok):
            return f"expected {self.range_text()}"
        return None


def option(
    flag: str,
    help: str,
    default: Any,
    *,
    kind: type,
    choices: tuple[str, ...] | None = None,
    minimum: float | None = None,
    minimum_open: bool = False,
    maximum: float | None = None,
    default_text: str | None = None,
) -> Any:
    """A dataclass field with its `OptionSpec`."""
    spec = OptionSpec(flag, help, kind, choices, minimum, minimum_open, maximum, default_text)
    return field(default=default, metadata={"option": spec})


def specs(cls: Any) -> list[tuple[str, Any, OptionSpec]]:
    """(field name, default, spec) of every option field of dataclass `cls`, in order."""
    return [
        (f.name, f.default, f.metadata["option"])
        for f in dataclasses.fields(cls)
        if "option" in f.metadata
    ]


def check_fields(obj: Any) -> None:
    """Raise `OptionError` for the first option field of `obj` out of its range."""
    for name, _, spec in specs(type(obj)):
        value = getattr(obj, name)
        problem = spec.problem(value)
        if problem is not None:
            raise OptionError(f"{spec.flag} {value!r}: {problem}")


def parse_length(text: str, flag: str) -> tuple[float, bool]:
    """A length option: ``"0.002"`` (scene units) or ``"0.1%"`` (of the model's size) as
    (value, relative); relative values are fractions (0.1% → 0.001)."""
    raw = text.strip()
    relative = raw.endswith("%")
    number = raw[:-1].strip() if relative else raw
    try:
        value = float(number)
    except ValueError:
        raise OptionError(
            f"{flag} {text!r}: expected a length (scene units) or a percentage like '0.1%'"
        ) from None
    if not (math.isfinite(value) and value > 0):
        raise OptionError(f"{flag} {text!r}: expected > 0")
    return (value / 100.0 if relative else value), relative


def as_dict(obj: Any) -> dict[str, Any]:
    """The option fields of `obj` by name (stable order: the declaration's)."""
    return {name: getattr(obj, name) for name, _, _ in specs(type(obj))}


#: Default rotation tolerance (degrees) when neither fps nor tolerance is given.
DEFAULT_TOLERANCE_DEG = 0.1
#: Default translation tolerance (scene units; 0.1 mm for metres).
DEFAULT_TRANSLATION_TOLERANCE = 1e-4
#: Default scale tolerance (relative, per component).
DEFAULT_SCALE_TOLERANCE = 1e-4
#: Default morph-weight tolerance (absolute).
DEFAULT_WEIGHTS_TOLERANCE = 1e-4
#: Largest rotation (degrees) between consecutive output keys. A step of exactly 180° is
#: ambiguous (the two arcs are equally short); at 179.98° the quaternion dot is
#: cos(89.99°) ≈ 1.7e-4, about 700 times what float32 storage and a float32 dot product can
#: move it, so every player takes the same arc. Sources with exact 180° steps get keys
#: pulled back 0.02° along the motion when the tolerance allows (see `_certify`).
MAX_STEP_LIMIT_DEG = 179.98
#: Blender's default scene frame rate (--blender-fps).
DEFAULT_BLENDER_FPS = 24.0
#: Default --shell-distance: this percentage of the model's size.
DEFAULT_SHELL_PERCENT = 1.0


@dataclass(frozen=True)
class ResampleOptions:
    """How to resample (see the module docstring); each field's flag, help and range are
    declared once here and enforced on construction (`OptionError`).

    `tolerance_deg` and `fps` are exclusive; with neither, tolerance 0.1°. `player` is the
    interpolation the certificate assumes for rotations: "slerp" (the spec) or "nlerp"
    (then each step is short enough that nlerp's own deviation fits in the tolerance).
    No step exceeds `max_step_deg` (at most `MAX_STEP_LIMIT_DEG`: a 180° step is ambiguous).
    `max_keys` places at most that many keys per channel with the smallest tolerance that
    allows it. `optimal` searches harder for fewer rotation keys (see `_certify`'s
    lookahead; never more keys than without it, about 20 times the work).
    """

    method: str = option(
        "--method",
        "Source curve: 'slerp' = the input as a glTF player shows it; "
        "'squad' = Shoemake's C1 spherical curve through the keys.",
        "slerp",
        kind=str,
        choices=("slerp", "squad"),
    )
    tolerance_deg: float | None = option(
        "--tolerance",
        "Adaptive keys: certified max rotation error in degrees at every instant.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
        default_text="0.1 unless --fps",
    )
    fps: float | None = option(
        "--fps",
        "Uniform keys at this rate from the first to the last key.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
    )
    translation_tolerance: float | None = option(
        "--translation-tolerance",
        "Max translation error, scene units.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
        default_text=f"{DEFAULT_TRANSLATION_TOLERANCE:g} unless --distance-tolerance",
    )
    scale_tolerance: float | None = option(
        "--scale-tolerance",
        "Max scale error, relative per component.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
        default_text=f"{DEFAULT_SCALE_TOLERANCE:g} unless --distance-tolerance",
    )
    weights_tolerance: float | None = option(
        "--weights-tolerance",
        "Max morph weight error.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
        default_text=f"{DEFAULT_WEIGHTS_TOLERANCE:g} unless --distance-tolerance",
    )
    max_keys: int | None = option(
        "--max-keys",
        "At most this many keys per channel, placed for the smallest error.",
        None,
        kind=int,
        minimum=1,
    )
    player: str = option(
        "--player",
        "Rotation interpolation the certificate assumes: slerp (the glTF spec); nlerp "
        "(normalized lerp, as engines that interpolate components do: steps are kept short "
        "enough that nlerp also stays within the tolerance); blender (Blender's glTF "
        "importer: nlerp between key times stored as float32 frames at --blender-fps).",
        "slerp",
        kind=str,
        choices=("slerp", "nlerp", "blender"),
    )
    blender_fps: float | None = option(
        "--blender-fps",
        "With --player blender: the frame rate of the Blender scene the file is imported "
        "into (Blender stores key times as float32 frames at it).",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
        default_text=f"{DEFAULT_BLENDER_FPS:g}",
    )
    max_step_deg: float = option(
        "--max-step",
        "Largest rotation between consecutive output keys, degrees (below 180°, where the "
        "two arcs tie and players may turn either way).",
        MAX_STEP_LIMIT_DEG,
        kind=float,
        minimum=1.0,
        maximum=MAX_STEP_LIMIT_DEG,
    )
    optimal: bool = option(
        "--optimal",
        "Search harder for fewer rotation keys (with --tolerance or --max-keys): each key "
        "tries 9 fits and keeps the one the next segment reaches furthest from; about 20x "
        "slower, typically 2-4% fewer keys, never more.",
        False,
        kind=bool,
    )
    distance_tolerance: str | None = option(
        "--distance-tolerance",
        "Certified max distance between where the source and the output put any point of "
        "the posed model (skinned vertices, meshes on animated nodes, shell points around "
        "nodes without geometry), at every instant: scene units, or a percentage of the "
        "model's size ('0.1%'). With --tolerance and the other tolerances, all hold.",
        None,
        kind=str,
    )
    shell_distance: str | None = option(
        "--shell-distance",
        "With --distance-tolerance: how far around a node without geometry its shell points "
        "are (scene units, or a percentage of the model's size).",
        None,
        kind=str,
        default_text=f"{DEFAULT_SHELL_PERCENT:g}% of the model's size",
    )

    independent_rounding: bool = option(
        "--independent-rounding",
        "With --distance-tolerance and --compress: round each joint's keys on their own. "
        "By default, where every key is kept and only rounded, a joint's keys also undo "
        "what its ancestors' rounding turned (the posed model moves less for the same "
        "bytes, while each joint's local rotation moves more: use this when its channels "
        "are played on another hierarchy or blended with other clips). Off with "
        "--tolerance.",
        False,
        kind=bool,
    )

    #: The fields that say where keys go: a resample is asked for when one of them is set.
    PLACEMENT: ClassVar[tuple[str, ...]] = (
        "tolerance_deg",
        "fps",
        "max_keys",
        "distance_tolerance",
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if self.tolerance_deg is not None and self.fps is not None:
            raise OptionError("--tolerance and --fps are exclusive: adaptive or uniform keys")
        if self.max_keys is not None and self.fps is not None:
            raise OptionError("--max-keys and --fps are exclusive")
        if self.optimal and self.fps is not None:
            raise OptionError("--optimal places adaptive keys: it does not combine with --fps")
        if self.distance_tolerance is not None:
            parse_length(self.distance_tolerance, "--distance-tolerance")
            if self.fps is not None or self.max_keys is not None:
                raise OptionError(
                    "--distance-tolerance places adaptive keys: it does not combine with "
                    "--fps or --max-keys"
                )
        if self.blender_fps is not None and self.player != "blender":
            raise OptionError("--blender-fps needs --player blender")
        if self.shell_distance is not None:
            if self.distance_tolerance is None:
                raise OptionError("--shell-distance needs --distance-tolerance")
            parse_length(self.shell_distance, "--shell-distance")
        if self.independent_rounding and self.distance_tolerance is None:
            raise OptionError("--independent-rounding needs --distance-tolerance")

    @classmethod
    def if_requested(cls, **values: Any) -> tuple[ResampleOptions | None, EncodeTolerances]:
        """The options and no tolerances when one of `PLACEMENT` is set; else (no resample
        asked for, as in a plain retime) None and the value tolerances given (what
        ``--compress`` stores every key within). Any other option given without a
        placement is an `OptionError`: it would change nothing."""
        if any(values.get(name) is not None for name in cls.PLACEMENT):
            return cls(**values), EncodeTolerances()
        tolerance_names = {f.name for f in dataclasses.fields(EncodeTolerances)}
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        for item in dataclasses.fields(cls):
            name = item.name
            if name in tolerance_names or values.get(name, defaults[name]) == defaults[name]:
                continue
            flag = item.metadata["option"].flag
            raise OptionError(
                f"{flag} applies when keys are placed: give --tolerance, --fps, --max-keys "
                "or --distance-tolerance (a resample)"
            )
        given = {name: values[name] for name in tolerance_names if name in values}
        return None, EncodeTolerances(**given)

    def as_dict(self) -> dict[str, Any]:
        """The options by field name, for reports (stable order); per-channel tolerances
        left at their defaults are given as the values used."""
        out = as_dict(self)
        if self.distance_tolerance is None:
            out["translation_tolerance"] = self.tolerance_for("translation")
            out["scale_tolerance"] = self.tolerance_for("scale")
            out["weights_tolerance"] = self.tolerance_for("weights")
        return out

    def without_distance(self) -> ResampleOptions:
        """These options with the --distance-tolerance ones cleared: what each channel is
        resampled or stored with at the tolerances the distance gives it."""
        return dataclasses.replace(
            self, distance_tolerance=None, shell_distance=None, independent_rounding=False
        )

    @property
    def compensates(self) -> bool:
        """Whether kept rounded keys undo their ancestors' rounding (`quatanim.compensate`):
        with --distance-tolerance, unless --independent-rounding or a rotation tolerance
        (which each joint's own keys must then hold) is given."""
        return (
            self.distance_tolerance is not None
            and not self.independent_rounding
            and self.tolerance_deg is None
        )

    @property
    def nlerp(self) -> bool:
        """Whether the player interpolates components then normalizes (nlerp, blender)."""
        return self.player in ("nlerp", "blender")

    @property
    def scene_fps(self) -> float:
        """The Blender scene's frame rate (--blender-fps, default 24)."""
        return self.blender_fps if self.blender_fps is not None else DEFAULT_BLENDER_FPS

    def distance(self, size: float) -> float | None:
        """`distance_tolerance` in scene units for a model of `size` (None when not set)."""
        if self.distance_tolerance is None:
            return None
        value, relative = parse_length(self.distance_tolerance, "--distance-tolerance")
        return value * size if relative else value

    def shell(self, size: float) -> float:
        """`shell_distance` in scene units for a model of `size`."""
        if self.shell_distance is None:
            return DEFAULT_SHELL_PERCENT / 100.0 * size
        value, relative = parse_length(self.shell_distance, "--shell-distance")
        return value * size if relative else value

    def asks_tolerance(self, path: str) -> bool:
        """Whether the output must hold `tolerance_for(path)`: keys placed by the tolerance,
        or that tolerance given. `--fps` and `--max-keys` place keys by rule (the grid, the
        count); a default tolerance does not apply to them."""
        given = {
            "rotation": self.tolerance_deg,
            "translation": self.translation_tolerance,
            "scale": self.scale_tolerance,
        }.get(path, self.weights_tolerance)
        return (self.fps is None and self.max_keys is None) or given is not None

    def tolerance_for(self, path: str) -> float:
        """Tolerance in kernel units: radians for rotations, else the path's own unit."""
        if path == "rotation":
            deg = self.tolerance_deg if self.tolerance_deg is not None else DEFAULT_TOLERANCE_DEG
            return math.radians(deg)
        if path == "translation":
            given = self.translation_tolerance
            return given if given is not None else DEFAULT_TRANSLATION_TOLERANCE
        if path == "scale":
            given = self.scale_tolerance
            return given if given is not None else DEFAULT_SCALE_TOLERANCE
        given = self.weights_tolerance
        return given if given is not None else DEFAULT_WEIGHTS_TOLERANCE


#: The glTF extension names of --meshopt-extension.
MESHOPT_EXTENSIONS = {"ext": "EXT_meshopt_compression", "khr": "KHR_meshopt_compression"}


@dataclass(frozen=True)
class CompressOptions:
    """How animation data is stored (``--compress``); enforced on construction
    (`OptionError`). See `quatanim.compress` for what each mode does and what the
    certificate then covers.

    `compress`: "none" (float32, as always), "quantize" (core glTF: rotations and weights as
    normalized integers, translation and scale float32; times shared where that saves
    bytes) or "meshopt" (EXT_/KHR_meshopt_compression: QUATERNION and EXPONENTIAL filters
    and the attribute codec). `meshopt_extension` ("ext" by default, or "khr") only with
    meshopt. The `*_bits` fields force a precision instead of the cheapest within the
    tolerance: rotation QUATERNION filter bits (4-16) with meshopt, or 8 / 16 (normalized
    bytes or shorts) with quantize; translation and scale EXPONENTIAL mantissa bits (meshopt
    only: core glTF stores them as float32); weights 8 or 16.
    """

    compress: str = option(
        "--compress",
        "How animation data is stored: none = float32; quantize = normalized integers, "
        "core glTF; meshopt = EXT/KHR_meshopt_compression (filters and codec). Keys, "
        "values and times are chosen together so that what a player decodes stays within "
        "the tolerances.",
        "none",
        kind=str,
        choices=("none", "quantize", "meshopt"),
    )
    meshopt_extension: str | None = option(
        "--meshopt-extension",
        "With --compress meshopt: ext = EXT_meshopt_compression (read by more loaders "
        "today), khr = KHR_meshopt_compression (its codec version 1 stores less).",
        None,
        kind=str,
        choices=("ext", "khr"),
        default_text="ext",
    )
    rotation_bits: int | None = option(
        "--rotation-bits",
        "Store rotations at this precision: QUATERNION filter bits (4-16) with meshopt; 8 or "
        "16 (normalized bytes or shorts) with quantize. A channel it cannot hold within "
        "--tolerance stays float32, with a warning.",
        None,
        kind=int,
        minimum=4,
        maximum=16,
        default_text="the cheapest within --tolerance",
    )
    translation_bits: int | None = option(
        "--translation-bits",
        "With meshopt: store translations at this precision, EXPONENTIAL filter mantissa "
        "bits (a channel it cannot hold within --translation-tolerance stays float32, with "
        "a warning).",
        None,
        kind=int,
        minimum=1,
        maximum=24,
        default_text="the cheapest within --translation-tolerance",
    )
    scale_bits: int | None = option(
        "--scale-bits",
        "With meshopt: store scales at this precision, EXPONENTIAL filter mantissa bits (a "
        "channel it cannot hold within --scale-tolerance stays float32, with a warning).",
        None,
        kind=int,
        minimum=1,
        maximum=24,
        default_text="the cheapest within --scale-tolerance",
    )
    weights_bits: int | None = option(
        "--weights-bits",
        "Store morph weights at this precision: 8 or 16 (normalized integers); a channel it "
        "cannot hold within --weights-tolerance stays float32, with a warning.",
        None,
        kind=int,
        minimum=8,
        maximum=16,
        default_text="the cheapest within --weights-tolerance",
    )

    #: The fields that force a precision.
    BITS: ClassVar[tuple[str, ...]] = (
        "rotation_bits",
        "translation_bits",
        "scale_bits",
        "weights_bits",
    )

    def __post_init__(self) -> None:
        check_fields(self)
        flags = {name: spec.flag for name, _, spec in specs(type(self))}
        forced = [name for name in self.BITS if getattr(self, name) is not None]
        if self.compress == "none" and forced:
            raise OptionError(f"{flags[forced[0]]} needs --compress quantize or --compress meshopt")
        if self.meshopt_extension is not None and self.compress != "meshopt":
            raise OptionError("--meshopt-extension needs --compress meshopt")
        if self.compress == "quantize":
            if self.rotation_bits not in (None, 8, 16):
                raise OptionError(
                    "--rotation-bits with --compress quantize: expected 8 or 16 (normalized "
                    "bytes or shorts; other precisions need --compress meshopt)"
                )
            for name in ("translation_bits", "scale_bits"):
                if getattr(self, name) is not None:
                    raise OptionError(
                        f"{flags[name]} needs --compress meshopt (core glTF stores "
                        "translation and scale as float32 only)"
                    )
        if self.weights_bits not in (None, 8, 16):
            raise OptionError("--weights-bits: expected 8 or 16")

    @property
    def enabled(self) -> bool:
        return self.compress != "none"

    @property
    def extension(self) -> str:
        """The glTF extension name meshopt data is written with."""
        return MESHOPT_EXTENSIONS[self.meshopt_extension or "ext"]

    def as_dict(self) -> dict[str, Any]:
        """The options by field name, for reports (stable order)."""
        return as_dict(self)


def _same_field(cls: Any, name: str) -> Any:
    """A field declared exactly as `cls`'s field `name` (flag, help, range, default): for
    option objects that take some options of another, declared once there."""
    source = {f.name: f for f in dataclasses.fields(cls)}[name]
    return field(default=source.default, metadata=source.metadata)


@dataclass(frozen=True)
class EncodeTolerances:
    """The tolerances `convert --compress` stores values within (it keeps every key): the
    same options as `ResampleOptions`'s, declared there."""

    tolerance_deg: float | None = _same_field(ResampleOptions, "tolerance_deg")
    translation_tolerance: float | None = _same_field(ResampleOptions, "translation_tolerance")
    scale_tolerance: float | None = _same_field(ResampleOptions, "scale_tolerance")
    weights_tolerance: float | None = _same_field(ResampleOptions, "weights_tolerance")

    def __post_init__(self) -> None:
        check_fields(self)

    def as_resample(self) -> ResampleOptions:
        """These tolerances as resample options (the rest at their defaults)."""
        return ResampleOptions(
            tolerance_deg=self.tolerance_deg,
            translation_tolerance=self.translation_tolerance,
            scale_tolerance=self.scale_tolerance,
            weights_tolerance=self.weights_tolerance,
        )

    def is_default(self) -> bool:
        return self == EncodeTolerances()


@dataclass(frozen=True)
class RetimeOptions:
    """How to retime; `speed` and `duration` are exclusive, `start`/`end` trim (source
    seconds, `end` not before `start`). Enforced on construction (`OptionError`)."""

    speed: float | None = option(
        "--speed",
        "Play this many times faster (2 = half the duration).",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
    )
    duration: float | None = option(
        "--duration",
        "Scale each animation to last this many seconds.",
        None,
        kind=float,
        minimum=0.0,
        minimum_open=True,
    )
    offset: float = option(
        "--offset", "Shift all times by this many seconds (after scaling).", 0.0, kind=float
    )
    start: float | None = option(
        "--start",
        "Trim: keep from this source time (s), with an exact key there; the trimmed "
        "animation starts at --offset.",
        None,
        kind=float,
        minimum=0.0,
    )
    end: float | None = option(
        "--end",
        "Trim: keep up to this source time (s), with an exact key there.",
        None,
        kind=float,
        minimum=0.0,
    )

    def __post_init__(self) -> None:
        check_fields(self)
        if self.speed is not None and self.duration is not None:
            raise OptionError("--speed and --duration are exclusive")
        if self.start is not None and self.end is not None and self.end < self.start:
            raise OptionError("--end must not be before --start")


#: ``--bvh-scale`` presets: the size of one BVH unit in scene units (glTF: metres).
BVH_SCALE_PRESETS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
#: How a BVH joint's position channels combine with its OFFSET (``--bvh-positions``).
BVH_POSITION_MODES = ("replace", "add")


def parse_bvh_scale(text: str | float) -> float:
    """A ``--bvh-scale`` value: a preset name (``cm`` = 0.01 ...) or a number > 0."""
    if isinstance(text, str):
        preset = BVH_SCALE_PRESETS.get(text.strip().lower())
        if preset is not None:
            return preset
        try:
            value = float(text)
        except ValueError:
            value = math.nan
    else:
        value = float(text)
    if not (math.isfinite(value) and value > 0):
        names = ", ".join(BVH_SCALE_PRESETS)
        raise OptionError(
            f"--bvh-scale {text!r}: expected a number > 0 (scene units per BVH unit) "
            f"or one of {names}"
        )
    return value


@dataclass(frozen=True)
class BvhOptions:
    """How BVH numbers map to the scene, for reading and writing alike.

    `scale`: the size of one BVH unit in scene units (reading multiplies OFFSETs and
    position channels by it, writing divides; 0.01 reads a file in centimetres as metres).
    `positions`: "replace" (a joint with position channels is translated by exactly those
    values; its OFFSET is only the rest pose: Blender's importer and exporter) or "add"
    (translation = OFFSET + position channels: three.js's BVHLoader and the classic
    Biovision description of the root). `densify`: add keys where consecutive frames are
    180° or more apart in Euler space (see `quatanim.io.bvh_read`).
    """

    scale: float = 1.0
    positions: str = "replace"
    densify: bool = True

    def __post_init__(self) -> None:
        parse_bvh_scale(self.scale)
        if self.positions not in BVH_POSITION_MODES:
            raise OptionError(
                f"--bvh-positions {self.positions!r}: expected one of "
                f"{', '.join(BVH_POSITION_MODES)}"
            )


@dataclass(frozen=True)
class BvhWriteOptions:
    """`order`: Euler sequence or preset for the rotation channels (None: each BVH joint's
    own, else ZXY); `fps`: frames per second (None: the source's); `animation`: which
    animation to write when there are several; `bvh`: scale and position convention (see
    `quatanim.io.bvh_write`)."""

    order: str | None = None
    fps: float | None = None
    animation: str | None = None
    bvh: BvhOptions = field(default_factory=BvhOptions)


def check_player_compression(resample: ResampleOptions | None, compression: Any) -> None:
    """The player and the storage must agree (`OptionError` otherwise): --player blender
    certifies float32 keys as Blender plays them, so it takes no --compress; under meshopt a
    player that lerps components (nlerp) gets normalized 8- or 16-bit rotations, which keep
    their sign (the QUATERNION filter does not), so --rotation-bits is 8 or 16 there."""
    if resample is None or not compression.enabled:
        return
    if resample.player == "blender":
        raise OptionError(
            "--player blender certifies float32 keys as Blender's importer plays them; it "
            "does not combine with --compress (use --player nlerp for compressed output)"
        )
    bits = compression.rotation_bits
    if resample.nlerp and compression.compress == "meshopt" and bits not in (None, 8, 16):
        raise OptionError(
            f"--rotation-bits {bits} with --player nlerp: meshopt rotations are then stored "
            "as 8- or 16-bit normalized components, which keep their sign (the QUATERNION "
            "filter, which takes other widths, does not); expected 8 or 16"
        )
