"""Compressed animation data: key placement, value quantization, time layout and the codec,
chosen together so that what a player *decodes* stays within the tolerances.

``--compress quantize`` stores rotations as normalized shorts (or bytes, where the
tolerance allows), weights as normalized integers and translation / scale as float32 (core
glTF allows nothing else there), in plain buffer views; ``--compress meshopt`` stores
rotations with meshopt's QUATERNION filter at K bits, translation and scale with its
EXPONENTIAL filter (a power-of-two step per component), weights as normalized integers and
times as float32, each kind in one buffer view compressed by meshopt's attribute codec
(EXT_meshopt_compression codec version 0, or KHR_meshopt_compression version 1).

The certificate covers the decoded data: the greedy (`quatanim._certify`) places keys whose
values are stored with the channel's codec, so every bound is on the decoded keys
(normalized, plus the deviation of slerp between non-unit decoded keys and, for QUATERNION
keys on a rounding tie, the spread between decoders) at the stored float32 times. Times are
float32: with meshopt, each key time may move back by up to `TIME_SNAP` of its segment to
the float32 value with the fewest significant bits (such times compress to about 1.5 bytes
a key instead of 2.5; the stored time is the one certified).

Per animation, three layouts are tried and the one that stores fewest bytes is kept:

- ``per-channel``: every channel's own keys at arbitrary times (its precision the cheapest of
  a few that certify);
- ``shared-frames``: channels keyed at one set of source frames with one time accessor,
  whole frames dropped where every channel still certifies without them (ACL's keyframe
  stripping); channels that store fewer bytes on their own keep their own keys;
- ``all-keys``: every source key, only quantized (constant channels collapse to one key).

``--fps`` keeps its uniform grid (one time accessor per animation) and ``--max-keys`` its
placement: their values are stored at a fixed precision (`FIXED_ROTATION_BITS` ...) and the
certified error includes it. ``convert`` and a plain ``retime`` keep every key.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from quatanim import _certify, limits
from quatanim._certify import Codec
from quatanim.model import Clip, Track
from quatanim.options import CompressOptions, ResampleOptions
from quatanim.resample import (
    BISECT_STEPS,
    FLOAT32_MARGIN_RAD,
    MAX_STEP_LIMIT_DEG,
    UNITS,
    VECTOR_MODE,
    ChannelReport,
    Proxy,
    build_proxy,
    job_mapper,
    proxy_is_exact,
    resample_track,
    steps_over,
)

if TYPE_CHECKING:
    from quatanim.compensate import Hierarchy

FLOAT, SHORT, BYTE, USHORT, UBYTE = 5126, 5122, 5120, 5123, 5121
COMPONENT_NAMES = {
    FLOAT: "FLOAT",
    SHORT: "SHORT",
    BYTE: "BYTE",
    USHORT: "UNSIGNED_SHORT",
    UBYTE: "UNSIGNED_BYTE",
}
COMPONENT_DTYPES = {
    FLOAT: np.float32,
    SHORT: np.int16,
    BYTE: np.int8,
    USHORT: np.uint16,
    UBYTE: np.uint8,
}
#: Share of a segment by which a meshopt key time may move back to a float32 value with
#: fewer significant bits (measured on capture clips: times 36.7 KB -> 23.2 KB for 0.3%
#: more keys at 1%, 22.4 KB for 1.7% more at 3%).
TIME_SNAP = 0.02
#: Rotation precisions tried per channel: the coarsest QUATERNION precision whose rounding
#: stays within this share of the tolerance, and the next ones.
ROTATION_BITS_TRIED = 3
ROTATION_QUANT_SHARE = 0.9
#: Precision of --fps and --max-keys output (placement fixed, so no search): meshopt
#: QUATERNION bits (gltfpack's default), EXPONENTIAL mantissa bits, weights bits.
FIXED_ROTATION_BITS = 12
FIXED_VECTOR_BITS = 16
FIXED_WEIGHTS_BITS = 16
#: The layouts keyed at source frames (all-keys, shared-frames) are tried when they would
#: keep at most this many times the per-channel layout's keys: a key of dense data stores
#: about a third of what a sparse key (its value and its own time) does (measured: 2.2-3.8
#: against 5.4-7 bytes; Fox's Walk, 24 fps, wins with 3.2 times the keys), so far beyond it
#: they cannot store fewer bytes (a long capture: 16 times).
DENSE_KEYS_TRIED = 5.0
#: ... and shared frames are tried anyway when the dense keys (frames x channels) are at
#: most this many (stripping then takes well under a second).
SHARED_FRAMES_WORK = 200_000
#: How far above the largest evaluated error a certificate of fixed keys may stay (rad):
#: tight bounds where keys are placed by rule (every key, --fps), as resample reports them.
CERTIFY_SLACK = math.radians(1e-4)
#: Fixed cost of a stream in a compressed view (header byte and the codec's tail), subtracted
#: when a channel's stream is measured on its own.
STREAM_OVERHEAD = 33


def rotation_rounding_bound(bits: int) -> float:
    """A bound (rad) on the rotation between a unit quaternion and its QUATERNION-filter code
    at `bits`, as `_certify` encodes it (the closest of 27 codes): two steps of the code plus
    the int16 output's own rounding. Measured on 20,000 random rotations: at most 1.95
    steps up to 14 bits (0.143°, 0.074°, 0.039° at 10, 11, 12 bits). Only chooses which
    precisions to try: the certificate uses each key as decoded."""
    step = (1 / math.sqrt(2)) / ((1 << (bits - 1)) - 1)
    return 2.0 * step + 2.0 * math.sqrt(4) * 0.5 / 32767


@dataclass(frozen=True)
class Encoding:
    """How one channel's keys are stored: the accessor's component type and normalization,
    the meshopt filter (None: an uncompressed view), the precision (QUATERNION bits,
    EXPONENTIAL mantissa bits, or 8 / 16 for normalized integers; None for float32), the
    EXPONENTIAL exponent of each component, and the kernels' codec for it."""

    path: str
    component: int
    normalized: bool
    filter: str | None
    bits: int | None
    codec: Codec
    exponents: tuple[int, ...] | None = None

    @property
    def stream(self) -> str:
        """The compressed view the writer puts these values in."""
        if self.filter == "QUATERNION":
            return "quaternion"
        if self.filter == "EXPONENTIAL":
            return "exponential"
        if self.component == FLOAT:
            return "float"
        return "integer"

    def as_dict(self, extension: str | None) -> dict[str, Any]:
        return {
            "component_type": COMPONENT_NAMES[self.component],
            "normalized": self.normalized,
            "filter": self.filter if extension else None,
            "bits": self.bits,
            "exponents": list(self.exponents) if self.exponents is not None else None,
            "compression": extension,
        }


def float_encoding(path: str, meshopt: bool) -> Encoding:
    return Encoding(path, FLOAT, False, "NONE" if meshopt else None, None, Codec())


def quat_encoding(bits: int) -> Encoding:
    return Encoding("rotation", SHORT, True, "QUATERNION", bits, Codec(_certify.QUAT, bits))


def snorm_rotation_encoding(bits: int, meshopt: bool) -> Encoding:
    value = _certify.SNORM16 if bits == 16 else _certify.SNORM8
    component = SHORT if bits == 16 else BYTE
    return Encoding("rotation", component, True, "NONE" if meshopt else None, bits, Codec(value))


def exp_encoding(path: str, exponents: tuple[int, ...], bits: int | None) -> Encoding:
    steps = tuple(2.0**e for e in exponents)
    codec = Codec(_certify.EXP, steps=steps)
    return Encoding(path, FLOAT, False, "EXPONENTIAL", bits, codec, exponents)


def weights_encoding(bits: int, signed: bool, meshopt: bool) -> Encoding:
    if signed:
        value = _certify.SNORM16 if bits == 16 else _certify.SNORM8
        component = SHORT if bits == 16 else BYTE
    else:
        value = _certify.UNORM16 if bits == 16 else _certify.UNORM8
        component = USHORT if bits == 16 else UBYTE
    return Encoding("weights", component, True, "NONE" if meshopt else None, bits, Codec(value))


# -- what a stored key decodes to ----------------------------------------------------------
def decode(encoding: Encoding, codes: np.ndarray) -> np.ndarray:
    """The values a player decodes from stored codes (rotations as decoded: not unit)."""
    if encoding.codec.plain:
        return np.asarray(codes, dtype=np.float64)
    kind = _certify.ROTATION if encoding.path == "rotation" else _certify.VECTOR
    values, _, _ = _certify.decode_keys(kind, codes, encoding.codec)
    return values


def stored_array(encoding: Encoding, codes: np.ndarray) -> np.ndarray:
    """The bytes of the keys as the buffer view holds them, one row per key: float32 values,
    normalized integers, QUATERNION filter input (int16 x 4) or EXPONENTIAL filter input
    (uint32: exponent in the top 8 bits, 24-bit mantissa)."""
    if encoding.filter == "EXPONENTIAL":
        assert encoding.exponents is not None
        m = np.rint(codes).astype(np.int64)
        e = np.asarray(encoding.exponents, dtype=np.int64)[None, :]
        return (((e & 0xFF) << 24) | (m & 0xFFFFFF)).astype(np.uint32)
    if encoding.filter == "QUATERNION":
        return np.rint(codes).astype(np.int16)
    dtype = COMPONENT_DTYPES[encoding.component]
    if encoding.component == FLOAT:
        return np.asarray(codes, dtype=np.float32)
    return np.rint(codes).astype(dtype)


# -- one channel's stored keys --------------------------------------------------------------
@dataclass
class Plan:
    """One way to store a channel: key times (float32-exact), stored codes ((n, k); for a
    kept CUBICSPLINE channel (3n, k) as glTF orders them), the encoding, the certified error
    (kernel units: rad for rotations) and where it peaks, the largest rounding of a key by
    storage, the interpolation, and the bytes it is estimated to store on its own."""

    times: np.ndarray
    codes: np.ndarray
    encoding: Encoding
    error: float
    where: float
    rounding: float
    interpolation: str
    time_snap: float = 0.0
    cost: int = 0
    layout: str = "per-channel"
    #: Kept keys that undo their ancestors' rounding (`quatanim.compensate`): the largest
    #: angle (rad) between a stored key's target and the source key; 0 otherwise.
    compensation: float = 0.0

    @property
    def keys(self) -> int:
        return int(self.times.shape[0])


@dataclass
class Channel:
    """A track being compressed: its source, report row, tolerance and the greedy's budget
    (kernel units), proxy (None for STEP and kept CUBICSPLINE tracks), the player the
    certificate assumes and the step limit, the precisions tried, and the plans found
    (`plain`: float32; `best`: the cheapest per-channel plan that certifies)."""

    track: Track
    report: ChannelReport
    tol: float
    budget: float
    proxy: Proxy | None
    plain: Plan
    options: list[Encoding]
    nlerp: bool = False
    max_step: float = math.inf
    optimal: bool = False
    best: Plan | None = None
    all_keys: Plan | None = None
    dropped: bool = False

    @property
    def rotation(self) -> bool:
        return self.track.path == "rotation"

    @property
    def kind(self) -> int:
        return _certify.ROTATION if self.rotation else _certify.VECTOR

    @property
    def mode(self) -> int:
        return VECTOR_MODE.get(self.track.path, 0)


@dataclass
class CompressedChannelReport(ChannelReport):
    """A ``--report`` row with how the channel is stored: `encoding` (component type,
    normalized, meshopt filter and bits, exponents, extension), `time` (accessor shared with
    other channels, how key times were snapped), `budget` (the tolerance and how the
    certified error splits into key placement and value rounding, in the channel's units)
    and the estimated `bytes` of its own keys."""

    encoding: dict[str, Any] | None = None
    time: dict[str, Any] | None = None
    budget: dict[str, Any] | None = None
    bytes: int | None = None
    layout: str | None = None

    def as_dict(self) -> dict[str, object]:
        out = super().as_dict()
        out.update(
            {
                "layout": self.layout,
                "encoding": self.encoding,
                "time": self.time,
                "budget": self.budget,
                "bytes": self.bytes,
            }
        )
        return out


@dataclass
class EncodedTrack:
    """What the writer stores for one track: the output track (decoded values, as the model
    holds them), its key times, stored codes and encoding."""

    track: Track
    times: np.ndarray
    codes: np.ndarray
    encoding: Encoding


@dataclass
class AnimationReport:
    """Per animation: the layout chosen and the bytes each layout tried would store (the
    chosen one's is the estimate for this animation alone; see `animation_bytes` in
    quatanim.io.gltf_bytes for what the file stores)."""

    animation: str | None
    layout: str
    bytes: int
    tried: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {
            "animation": self.animation,
            "layout": self.layout,
            "bytes": self.bytes,
            "tried": dict(self.tried),
        }


@dataclass
class CompressedClip:
    clip: Clip
    reports: list[ChannelReport]
    tracks: list[EncodedTrack]
    animation: AnimationReport


# -- byte accounting -------------------------------------------------------------------------
class Streams:
    """The bytes an animation's (or a file's) keys store: with meshopt, each stream (times,
    QUATERNION, EXPONENTIAL, float, integer) is one compressed view; quantized data is one
    plain view per accessor."""

    def __init__(self, meshopt: bool, version: int) -> None:
        self.meshopt = meshopt
        self.version = version
        self.parts: dict[str, list[np.ndarray]] = {}
        self.times: dict[bytes, int] = {}
        self.raw = 0

    def add_times(self, times: np.ndarray) -> None:
        data = np.asarray(times, dtype=np.float32)
        key = data.tobytes()
        if key in self.times:
            return
        self.times[key] = 1
        self._add("time", data.reshape(-1, 1))

    def add_values(self, encoding: Encoding, codes: np.ndarray) -> None:
        self._add(encoding.stream, stored_array(encoding, codes))

    def _add(self, stream: str, array: np.ndarray) -> None:
        if not self.meshopt:
            self.raw += -(-array.nbytes // 4) * 4
            return
        self.parts.setdefault(stream, []).append(array)

    def size(self) -> int:
        if not self.meshopt:
            return self.raw
        # Compressed sizes, as the file-level streams these add to are (a stream the codec
        # would not shrink is stored plain by the writer: tiny files only).
        return sum(
            len(encode_stream(stream, arrays, self.version))
            for stream, arrays in self.parts.items()
        )


def decoded_stream(stream: str, arrays: list[np.ndarray]) -> list[np.ndarray]:
    """The arrays a stream's filter decodes to (what a plain view stores instead):
    QUATERNION codes to 4 x int16 normalized, EXPONENTIAL words to float32."""
    if stream == "quaternion":
        out = []
        for a in arrays:
            codes = np.asarray(a, dtype=np.float64)
            values, _, _ = _certify.decode_keys(_certify.ROTATION, codes, Codec(_certify.QUAT, 16))
            shorts = np.rint(values * 32767).astype(np.int16)
            # A plain view can keep a sign, which the filter cannot (its keys decode with
            # their largest component positive): each key on its predecessor's hemisphere,
            # the same rotations, and no flip for players that interpolate components.
            dots = np.einsum("ij,ij->i", shorts[1:].astype(np.int64), shorts[:-1].astype(np.int64))
            signs = np.cumprod(np.concatenate([[1], np.where(dots < 0, -1, 1)]))
            out.append((shorts * signs[:, None].astype(np.int16)).astype(np.int16))
        return out
    if stream == "exponential":
        out = []
        for a in arrays:
            w = a.astype(np.int64)
            m = (w << 40) >> 40
            e = (w << 32) >> 56
            out.append((m * np.exp2(e)).astype(np.float32))
        return out
    return arrays


def stream_layout(stream: str, arrays: list[np.ndarray]) -> tuple[bytes, int, list[int]]:
    """The decoded bytes of a compressed view holding `arrays` one after the other, its
    element size (byteStride) and each array's byte offset in it. QUATERNION: 8-byte
    elements; EXPONENTIAL: 4 bytes per component; times: 4; float values: 4 per component
    (all arrays of one width... else 4); integers: packed bytes in 4-byte elements, each array
    aligned to its component size."""
    if stream in ("quaternion", "exponential", "float", "time"):
        widths = {a.shape[1] * a.dtype.itemsize for a in arrays}
        stride = widths.pop() if len(widths) == 1 else 4
        offsets, out, pos = [], [], 0
        for a in arrays:
            offsets.append(pos)
            b = np.ascontiguousarray(a).tobytes()
            out.append(b)
            pos += len(b)
        return b"".join(out), stride, offsets
    out_b = bytearray()
    offsets = []
    for a in arrays:
        align = a.dtype.itemsize
        out_b.extend(b"\0" * (-len(out_b) % align))
        offsets.append(len(out_b))
        out_b.extend(np.ascontiguousarray(a).tobytes())
    out_b.extend(b"\0" * (-len(out_b) % 4))
    return bytes(out_b), 4, offsets


def encode_stream(stream: str, arrays: list[np.ndarray], version: int) -> bytes:
    """meshopt's attribute codec over a stream (see `stream_layout`): level 2, the codec
    version of the extension (EXT: 0, KHR: 1)."""
    import meshopt

    data, stride, _ = stream_layout(stream, arrays)
    rows = np.frombuffer(data, dtype=np.uint8).reshape(-1, stride)
    return meshopt.encode_vertex_buffer_level(rows, 2, version)


def _alone_cost(
    meshopt: bool, version: int, encoding: Encoding, times: np.ndarray | None, codes: np.ndarray
) -> int:
    """Bytes a channel's keys (and its own times, unless None) store on their own."""
    streams = Streams(meshopt, version)
    if times is not None:
        streams.add_times(times)
    streams.add_values(encoding, codes)
    size = streams.size()
    if meshopt:
        size -= STREAM_OVERHEAD * (2 if times is not None else 1)
    return max(size, 1)


# -- precisions tried ------------------------------------------------------------------------
def _rotation_options(comp: CompressOptions, tol: float, nlerp: bool = False) -> list[Encoding]:
    """The rotation encodings to try. Under meshopt the QUATERNION filter, except for a
    player that lerps components (`nlerp`): the filter keeps no sign (a decoded key may
    land on the other hemisphere, and a lerp between it and its neighbour turns the long
    way), so such a player gets normalized 8- or 16-bit components, which keep the sign."""
    meshopt = comp.compress == "meshopt"
    if meshopt and not nlerp:
        if comp.rotation_bits is not None:
            return [quat_encoding(comp.rotation_bits)]
        fits = [k for k in range(4, 17) if rotation_rounding_bound(k) <= ROTATION_QUANT_SHARE * tol]
        return [quat_encoding(k) for k in fits[:ROTATION_BITS_TRIED]]
    if comp.rotation_bits is not None:
        # (8 or 16 here: `options.check_player_compression`; fixed layouts ask for 16)
        bits = comp.rotation_bits if comp.rotation_bits in (8, 16) else 16
        return [snorm_rotation_encoding(bits, meshopt)]
    options = []
    if math.radians(1.2) <= tol:
        options.append(snorm_rotation_encoding(8, meshopt))
    if rotation_rounding_bound(16) <= ROTATION_QUANT_SHARE * tol:
        options.append(snorm_rotation_encoding(16, meshopt))
    return options


def _exponent(x: float) -> int:
    """The exponent e of the largest power of two 2^e <= x (x > 0)."""
    return math.frexp(x)[1] - 1


def _vector_options(comp: CompressOptions, track: Track, tol: float) -> list[Encoding]:
    meshopt = comp.compress == "meshopt"
    path = track.path
    values = np.asarray(track.key_values, dtype=np.float64)
    if path == "weights":
        lo, hi = float(values.min()), float(values.max())
        if lo >= 0 and hi <= 1:
            signed = False
        elif lo >= -1 and hi <= 1:
            signed = True
        else:
            return []
        bits_list = [comp.weights_bits] if comp.weights_bits else [8, 16]
        out = []
        for bits in bits_list:
            step = 1 / (2 ** (bits - 1) - 1 if signed else 2**bits - 1)
            if comp.weights_bits or 0.5 * step <= 0.5 * tol:
                out.append(weights_encoding(bits, signed, meshopt))
        return out[:1] if not comp.weights_bits else out
    if not meshopt:
        return []
    forced = comp.translation_bits if path == "translation" else comp.scale_bits
    width = values.shape[1]
    largest = np.max(np.abs(values), axis=0)
    if forced is not None:
        top = float(largest.max())
        e = _exponent(top) + 1 - (forced - 1) if top > 0 else -20
        exps = [tuple([max(min(e, 100), -100)] * width)]
    else:
        exps = []
        for share in (0.5, 0.25):
            if path == "translation":  # Euclidean: sqrt(k) half-steps at most
                step = 2 * share * tol / math.sqrt(width)
                per = [step] * width
            else:  # relative per component: half a step over the smallest magnitude
                smallest = np.maximum(np.min(np.abs(values), axis=0), 1e-6)
                per = [2 * share * tol * float(m) for m in smallest]
            exps.append(tuple(max(min(_exponent(s), 100), -100) for s in per))
    out = []
    for exp in exps:
        if all(float(largest[c]) / 2.0 ** exp[c] < 2**23 - 1 for c in range(width)):
            bits = int(
                max(
                    _exponent(float(largest[c]) / 2.0 ** exp[c]) + 2 if largest[c] > 0 else 1
                    for c in range(width)
                )
            )
            out.append(exp_encoding(path, exp, min(bits, 24)))
    return list(dict.fromkeys(out))


def _fixed_options(comp: CompressOptions, track: Track, nlerp: bool = False) -> list[Encoding]:
    """The precision --fps and --max-keys output is stored at (no search)."""
    fixed = CompressOptions(
        compress=comp.compress,
        meshopt_extension=comp.meshopt_extension,
        rotation_bits=comp.rotation_bits
        or (FIXED_ROTATION_BITS if comp.compress == "meshopt" and not nlerp else 16),
        translation_bits=comp.translation_bits
        or (FIXED_VECTOR_BITS if comp.compress == "meshopt" else None),
        scale_bits=comp.scale_bits or (FIXED_VECTOR_BITS if comp.compress == "meshopt" else None),
        weights_bits=comp.weights_bits or FIXED_WEIGHTS_BITS,
    )
    if track.path == "rotation":
        return _rotation_options(fixed, math.inf, nlerp)
    return _vector_options(fixed, track, math.inf)


# -- planning one channel ----------------------------------------------------------------------
def _step_plan(track: Track, encoding: Encoding, meshopt: bool, version: int) -> Plan | None:
    """A STEP channel's keys (where the value changes) stored with `encoding`: its error is
    the largest error of a decoded key (exact, as steps hold the key value)."""
    values = track.values
    change = np.concatenate([[True], np.any(values[1:] != values[:-1], axis=1)])
    change[-1] = True
    times = track.times[change].astype(np.float32).astype(np.float64)
    keys = values[change]
    kind = _certify.ROTATION if track.path == "rotation" else _certify.VECTOR
    if track.path == "rotation":
        from quatanim import quat

        unit = quat.normalize(keys)
        codes = (
            _certify.encode_keys(kind, unit, encoding.codec)
            if not encoding.codec.plain
            else unit.astype(np.float32).astype(np.float64)
        )
        decoded = decode(encoding, codes)
        err = float(quat.angle_between(quat.normalize(decoded), unit).max()) + FLOAT32_MARGIN_RAD
    else:
        codes = (
            _certify.encode_keys(kind, keys, encoding.codec)
            if not encoding.codec.plain
            else keys.astype(np.float32).astype(np.float64)
        )
        decoded = decode(encoding, codes)
        diff = np.abs(decoded - keys)
        if VECTOR_MODE[track.path] == 0:
            err = float(np.linalg.norm(decoded - keys, axis=1).max())
        elif VECTOR_MODE[track.path] == 1:
            err = float((diff / np.maximum(np.abs(keys), 1e-6)).max())
        else:
            err = float(diff.max())
    plan = Plan(times, codes, encoding, err, float(times[0]), err, "STEP")
    plan.cost = _alone_cost(meshopt, version, encoding, times, codes)
    return plan


def _plain_plan(track: Track, report: ChannelReport, meshopt: bool, version: int) -> Plan:
    """The channel as float32 (`resample_track`'s result, or the track as it is)."""
    enc = float_encoding(track.path, meshopt)
    values = track.values
    if track.path == "rotation" and track.interpolation != "CUBICSPLINE":
        from quatanim import quat

        values = quat.normalize(values)
    flat = np.asarray(values, dtype=np.float32).astype(np.float64)
    if track.interpolation == "CUBICSPLINE":
        flat = flat.reshape(-1, track.width)
    times = track.times.astype(np.float32).astype(np.float64)
    err = math.radians(report.max_error) if track.path == "rotation" else report.max_error
    plan = Plan(times, flat, enc, err, report.max_error_time, 0.0, track.interpolation)
    plan.cost = _alone_cost(meshopt, version, enc, times, flat)
    return plan


def _greedy_plan(
    ch: Channel, encoding: Encoding, snap: float, meshopt: bool, version: int
) -> Plan | None:
    proxy = ch.proxy
    assert proxy is not None
    codec = Codec(encoding.codec.value, encoding.codec.bits, encoding.codec.steps, 0.0, snap)
    times, codes, err, where, rounding = _certify.greedy_stored(
        ch.kind,
        proxy.times,
        proxy.values,
        proxy.rates,
        ch.budget,
        codec,
        nlerp=ch.nlerp,
        max_step=ch.max_step,
        mode=ch.mode,
        bisect_steps=BISECT_STEPS,
        lookahead=ch.optimal,
    )
    if not err <= ch.budget:
        return None
    plan = Plan(times, codes, encoding, err + _margin(ch), where, rounding, "LINEAR", snap)
    plan.cost = _alone_cost(meshopt, version, encoding, times, codes)
    return plan


def _keyed(ch: Channel) -> bool:
    """Whether the channel's source curve runs through its own keys (LINEAR, slerp): its
    proxy has the track's key times (not a dense proxy of a curve)."""
    px = ch.proxy
    return (
        px is not None
        and ch.track.interpolation == "LINEAR"
        and px.times.shape[0] == ch.track.key_count
    )


def _all_keys_plan(ch: Channel, meshopt: bool, version: int, collapse: bool) -> Plan | None:
    """Every source key, stored with the cheapest option that certifies."""
    proxy = ch.proxy
    if proxy is None or not _keyed(ch):
        return None
    if collapse and ch.best is not None and ch.best.keys == 1 and ch.best.error <= ch.tol:
        return ch.best
    times = proxy.times
    best = None
    for encoding in ch.options:
        codes = _certify.encode_keys(ch.kind, proxy.values, encoding.codec)
        err, where = _certify_codes(ch, times, codes, encoding.codec)
        if not err <= ch.budget or not _steps_within(ch, codes, encoding):
            continue
        plan = Plan(
            times,
            codes,
            encoding,
            err + _margin(ch),
            where,
            _rounding(ch, codes, encoding),
            "LINEAR",
            0.0,
            layout="all-keys",
        )
        plan.cost = _alone_cost(meshopt, version, encoding, times, codes)
        if best is None or plan.cost < best.cost:
            best = plan
    return best


def _steps_within(ch: Channel, codes: np.ndarray, encoding: Encoding) -> bool:
    """Whether consecutive stored rotation keys turn at most the channel's --max-step, as
    a player decodes them (the greedy layouts hold it by construction; keys stored as the
    source has them may not: an exact 180° segment)."""
    return not ch.rotation or steps_over(decode(encoding, codes), ch.max_step).size == 0


def _certify_codes(
    ch: Channel, times: np.ndarray, codes: np.ndarray, codec: Codec
) -> tuple[float, float]:
    proxy = ch.proxy
    assert proxy is not None
    if ch.rotation:
        assert proxy.rates is not None
        return _certify.certify_output_rotation(
            proxy.times, proxy.values, proxy.rates, times, codes, ch.nlerp, CERTIFY_SLACK, codec
        )
    return _certify.certify_output_vector(proxy.times, proxy.values, times, codes, ch.mode, codec)


def _rounding(ch: Channel, codes: np.ndarray, encoding: Encoding) -> float:
    """The largest move of a stored key from the source key it stores (all-keys layouts)."""
    assert ch.proxy is not None
    decoded = decode(encoding, codes)
    ref = ch.proxy.values
    if ch.rotation:
        from quatanim import quat

        return float(quat.angle_between(quat.normalize(decoded), ref).max())
    diff = decoded - ref
    if ch.mode == 0:
        return float(np.linalg.norm(diff, axis=1).max())
    if ch.mode == 1:
        return float((np.abs(diff) / np.maximum(np.abs(ref), 1e-6)).max())
    return float(np.abs(diff).max())


def _margin(ch: Channel) -> float:
    """What the certificate adds beyond the greedy's bound: the proxy's own deviation and,
    for rotations, the float32 margin (as `resample_track` reports)."""
    assert ch.proxy is not None
    return ch.proxy.error + (FLOAT32_MARGIN_RAD if ch.rotation else 0.0)


# -- a whole clip -------------------------------------------------------------------------------
def compress_clip(
    clip: Clip,
    options: ResampleOptions | None,
    comp: CompressOptions,
    *,
    keep_keys: bool = False,
    rest: dict[tuple[int, str], np.ndarray] | None = None,
    threads: int | None = None,
    budget: limits.KeyBudget | None = None,
    per_track: dict[int, ResampleOptions] | None = None,
    collapse: bool = False,
    cache: PlanCache | None = None,
    hierarchy: Hierarchy | None = None,
) -> CompressedClip:
    """Place and store every track of `clip` (see the module docstring).

    `options` says where keys go (a tolerance, --fps or --max-keys) and the tolerances;
    `keep_keys` keeps every key (convert, a plain retime: `options` then only gives the
    tolerances the values are stored within). `rest`: the value each (node, path) has
    without animation; a channel that stays within its tolerance of it is left out, as
    gltfpack does (players then show the node's own value: three.js's mixer restores it when
    a clip stops, and blends towards it), except the last channel of an animation.
    `per_track`: options for track i instead of `options` (its tolerances, as
    --distance-tolerance chooses them). `collapse` (with `keep_keys`): a channel that one
    key holds within its tolerance is stored as that key (and left out when it is the
    node's rest value), as the other layouts do; every other channel keeps every key.
    `cache`: channels planned before are not planned again (see `_prepare`).
    `hierarchy` (with `keep_keys`): the joints the rotation tracks drive; each rotation
    channel that keeps every key then stores them so as to undo its ancestors' rounding
    (`_compensate`).
    Raises `InputError` (via `limits`) as `resample_clip` does.
    """
    assert comp.enabled
    if options is None:
        options = ResampleOptions()
    meshopt = comp.compress == "meshopt"
    version = 1 if comp.meshopt_extension == "khr" else 0
    if budget is None:
        keys = sum(t.key_count for t in clip.tracks)
        budget = limits.KeyBudget(f"animation {clip.label!r}", keys)
    from quatanim.resample import _reserve_grids

    reserved = 0 if keep_keys else _reserve_grids(clip, options, budget)
    fixed = options.fps is not None or options.max_keys is not None
    nlerp = options.nlerp
    max_step = math.radians(min(options.max_step_deg, MAX_STEP_LIMIT_DEG))

    def prepare(i: int, share: int, track: Track | None = None) -> Channel:
        own = per_track.get(i, options) if per_track else options
        return _prepare(
            clip.tracks[i] if track is None else track,
            own,
            comp,
            clip.name,
            share,
            keep_keys,
            fixed,
            meshopt,
            version,
            nlerp,
            max_step,
            collapse,
            cache=cache if track is None else None,
        )

    channels = limits.run_in_shares(
        budget,
        [t.key_count for t in clip.tracks],
        prepare,
        lambda ch: ch.report.generated,
        job_mapper(threads, len(clip.tracks)),
    )
    made = sum(max(c.plain.keys - c.track.key_count, 0) for c in channels)
    budget.settle(reserved, made)
    if rest is not None and (collapse or not keep_keys):
        _drop_rest(channels, rest)

    def size(plans: list[Plan]) -> int:
        live = [p if not c.dropped else None for p, c in zip(plans, channels, strict=True)]
        return _layout_bytes(live, meshopt, version)

    tried: dict[str, int] = {}
    if keep_keys or fixed:
        layout = "all-keys" if keep_keys else ("fps" if options.fps is not None else "key budget")
        chosen = [c.best or c.plain for c in channels]
        if hierarchy is not None and keep_keys:
            _compensate(clip, channels, chosen, hierarchy, lambda i, t: prepare(i, 0, t))
        tried[layout] = size(chosen)
    else:
        per_channel = [c.best or c.plain for c in channels]
        tried["per-channel"] = size(per_channel)
        candidates = {"per-channel": per_channel}
        # Layouts keyed at source frames store at least a byte or so a key where sparse
        # keys store at most about three (values and their own times): they are tried
        # unless they would need more than DENSE_KEYS_TRIED times the per-channel keys.
        sparse = sum(p.keys for p, c in zip(per_channel, channels, strict=True) if not c.dropped)
        dense = sum(
            (1 if p.keys == 1 else c.track.key_count) if _keyed(c) else p.keys
            for p, c in zip(per_channel, channels, strict=True)
            if not c.dropped
        )
        near = dense <= DENSE_KEYS_TRIED * max(sparse, 1)
        if near:
            for c in channels:
                c.all_keys = _all_keys_plan(c, meshopt, version, collapse=True)
            all_keys = [c.all_keys or c.best or c.plain for c in channels]
            tried["all-keys"] = size(all_keys)
            candidates["all-keys"] = all_keys
        # Shared frames also move channels out of the group, so they can win far from the
        # dense count; stripping costs frames x channels certifications: tried when cheap.
        if near or dense <= SHARED_FRAMES_WORK:
            shared = _shared_frames(channels, comp, meshopt, version)
            if shared is not None:
                tried["shared-frames"] = size(shared)
                candidates["shared-frames"] = shared
        layout = min(tried, key=lambda name: (tried[name], list(tried).index(name)))
        chosen = candidates[layout]
    return _finish(clip, channels, chosen, layout, tried, comp, meshopt)


def _compensate(
    clip: Clip,
    channels: list[Channel],
    chosen: list[Plan],
    hierarchy: Hierarchy,
    replan: Callable[[int, Track], Channel],
) -> None:
    """Re-store, parents first, each rotation channel that keeps every key so that its
    joint's world rotation is the source's up to its own rounding (`quatanim.compensate`):
    its target is computed from what its ancestors decode to (their chosen plans; a
    channel left out plays its node's rest value). `replan(i, track)` plans track i's
    channel anew for a track of target values; its cheapest quantized plan replaces the
    one in `channels` and `chosen`."""
    from quatanim import compensate, quat

    source = {j: clip.tracks[i] for i, j in hierarchy.joint_of.items()}
    output: dict[int, Track | None] = {}
    for i in hierarchy.order():
        c, plan = channels[i], chosen[i]
        if (
            not c.dropped
            and plan is not c.plain
            and plan.layout == "all-keys"
            and plan.keys == c.track.key_count
            and hierarchy.follows(i)
            and compensate.can_compensate(c.track)
        ):
            target = hierarchy.compensated(i, c.track.times, source, output)
            own = quat.normalize(c.track.values)
            turned = float(quat.angle_between(target, own).max())
            if turned > 0.0:
                new = replan(i, c.track.with_keys(c.track.times, target))
                best = new.best
                if best is not None and best is not new.plain and best.keys == plan.keys:
                    best = replace(best, compensation=turned)
                    channels[i], chosen[i] = new, best
        c, plan = channels[i], chosen[i]
        output[hierarchy.joint_of[i]] = None if c.dropped else _decoded_track(c, plan)


def _decoded_track(c: Channel, plan: Plan) -> Track:
    """What players decode from channel `c` stored with `plan`."""
    values = decode(plan.encoding, plan.codes)
    if plan.interpolation == "CUBICSPLINE":
        values = values.reshape(-1, 3, c.track.width)
    return c.track.with_keys(plan.times, values, interpolation=plan.interpolation)


def channel_bytes(
    clip: Clip,
    jobs: list[tuple[int, ResampleOptions]],
    comp: CompressOptions,
    *,
    budget: limits.KeyBudget | None = None,
    threads: int | None = None,
    keep_keys: bool = False,
    cache: PlanCache | None = None,
) -> list[int]:
    """Bytes (stored on its own, per-channel layout) of track i of `clip` placed and stored
    within the tolerances of each (i, options) job: what --distance-tolerance weighs a
    channel's tolerances by under --compress. `keep_keys`: every source key kept, only
    quantized, or one key where that holds (the price of the channel in what
    `compress_clip(keep_keys=True, collapse=True)` stores). `cache`: see `_prepare`."""
    assert comp.enabled
    meshopt = comp.compress == "meshopt"
    version = 1 if comp.meshopt_extension == "khr" else 0
    if budget is None:
        keys = sum(t.key_count for t in clip.tracks)
        budget = limits.KeyBudget(f"animation {clip.label!r}", keys)

    def one(n: int, share: int) -> int:
        i, options = jobs[n]
        max_step = math.radians(min(options.max_step_deg, MAX_STEP_LIMIT_DEG))
        ch = _prepare(
            clip.tracks[i],
            options,
            comp,
            clip.name,
            share,
            keep_keys,
            False,
            meshopt,
            version,
            options.nlerp,
            max_step,
            keep_keys,
            cache=cache,
        )
        assert ch.best is not None
        return int(ch.best.cost)

    # The jobs are alternatives for their channels (run one after another, nothing kept):
    # each has its channel's share of the clip, and what is left when it needs more.
    return limits.run_in_shares(
        budget,
        [clip.tracks[i].key_count for i, _ in jobs],
        one,
        lambda _: 0,
        job_mapper(threads, len(jobs)),
        total=sum(t.key_count for t in clip.tracks),
    )


def _drop_rest(channels: list[Channel], rest: dict[tuple[int, str], np.ndarray]) -> None:
    """Mark the channels that stay within their tolerance of their node's rest value (see
    `compress_clip`), keeping at least one channel."""
    for c in channels:
        if sum(not x.dropped for x in channels) <= 1:
            return
        value = rest.get((c.track.node, c.track.path)) if c.track.node is not None else None
        if value is None or c.proxy is None or c.best is None or c.best.keys != 1:
            continue
        if value.shape != (c.track.width,):
            continue
        px = c.proxy
        if c.rotation:
            from quatanim import quat

            unit = quat.normalize(np.asarray(value, dtype=np.float64))[None, :]
            assert px.rates is not None
            err, _ = _certify.certify_output_rotation(
                px.times, px.values, px.rates, px.times[:1], unit, False, CERTIFY_SLACK
            )
        else:
            err, _ = _certify.certify_output_vector(
                px.times,
                px.values,
                px.times[:1],
                np.asarray(value, dtype=np.float64)[None, :],
                c.mode,
            )
        if err + _margin(c) <= c.tol:
            c.dropped = True


#: Work already done (`_prepare`'s `cache`): an argument tuple -> a pristine Channel, and
#: a channel's every-key plans per encoding -> (that plan, its one-key plan or None).
PlanCache = dict[tuple[Any, ...], Any]


def _prepare(*args: Any, cache: PlanCache | None = None) -> Channel:
    """`_plan_channel`, with `best` the cheapest plan that certifies (float32 when no stored
    plan does, or when it stores no more). With `cache`, a channel planned before with the
    same arguments (the same track object) is not planned again: --distance-tolerance plans
    each channel at each of its rungs to price it, then again in every stored attempt. The
    key share (args[4]) is left out of the key: only channels whose work generated no keys
    are kept, and their plan does not depend on it."""
    key = None
    if cache is not None:
        track, *before = args[:4]
        key = (id(track), *before, *args[5:])
        hit = cache.get(key)
        if hit is not None:
            return _fresh(hit)
    ch = _plan_channel(*args, cache=cache)
    plain = ch.plain
    if ch.best is None and ch.options and ch.report.warning is None:
        forced = _forced_bits(args[2], ch.track.path)
        if forced is not None:
            # The precision asked for cannot hold the tolerance: the tolerance wins, and
            # the user is told (the channel is stored as float32).
            ch.report.warning = (
                f"{ch.track.target} {ch.track.path}: {forced} cannot store it within the "
                f"tolerance {_tolerance_text(ch)}; stored as float32 (a larger tolerance "
                "lets it be stored at that precision)"
            )
    if ch.best is None or (plain.error <= ch.tol and plain.cost < ch.best.cost):
        ch.best = plain
    if key is not None and cache is not None and ch.report.generated == 0:
        cache[key] = _fresh(ch)  # (it holds the track: its id is not reused meanwhile)
    return ch


def _proxy(
    track: Track, method: str, tol: float, max_points: int, cache: PlanCache | None
) -> Proxy:
    """`build_proxy`, built once per track where it does not depend on the tolerance (the
    source's own keys): a channel priced at every rung of --distance-tolerance keeps one
    proxy, not one per rung (a long capture's channels: a third of the run's memory)."""
    if cache is None or not proxy_is_exact(track, method):
        return build_proxy(track, method, tol, max_points=max_points)
    return _once_per_track(
        cache,
        ("proxy", method),
        track,
        lambda: build_proxy(track, method, tol, max_points=max_points),
    )


def _plain(
    track: Track, report: ChannelReport, meshopt: bool, version: int, cache: PlanCache | None
) -> Plan:
    """`_plain_plan`, made once per track and figures with `cache` (plans are not changed
    once made)."""
    if cache is None:
        return _plain_plan(track, report, meshopt, version)
    figures = ("plain", meshopt, version, report.max_error, report.max_error_time)
    return _once_per_track(
        cache, figures, track, lambda: _plain_plan(track, report, meshopt, version)
    )


def _once_per_track(
    cache: PlanCache, what: tuple[Any, ...], track: Track, make: Callable[[], Any]
) -> Any:
    """`make()`, once per (`what`, `track`) in `cache`: the entry keeps the track, so its id
    is not reused while cached."""
    key = (*what, id(track))
    hit = cache.get(key)
    if hit is not None and hit[0] is track:
        return hit[1]
    made = make()
    cache[key] = (track, made)
    return made


def _forced_bits(comp: CompressOptions, path: str) -> str | None:
    """The precision option the user gave for a path (``--rotation-bits 8``), None if none."""
    name = path if path in ("rotation", "translation", "scale") else "weights"
    bits = getattr(comp, f"{name}_bits")
    return None if bits is None else f"--{name}-bits {bits}"


def _tolerance_text(ch: Channel) -> str:
    """A channel's tolerance in its units, for messages."""
    return f"{math.degrees(ch.tol):g}°" if ch.rotation else f"{ch.tol:g}"


def _fresh(ch: Channel) -> Channel:
    """A copy of a planned channel that its users may change (their layouts mark channels
    dropped, add all-keys plans and fill the report); plans are not changed once made."""
    import dataclasses

    return dataclasses.replace(ch, report=dataclasses.replace(ch.report))


def _plan_channel(
    track: Track,
    options: ResampleOptions,
    comp: CompressOptions,
    animation: str | None,
    share: int,
    keep_keys: bool,
    fixed: bool,
    meshopt: bool,
    version: int,
    nlerp: bool,
    max_step: float,
    collapse: bool = False,
    *,
    cache: PlanCache | None = None,
) -> Channel:
    """The float32 baseline of one track (`resample_track`, or the track itself when keys
    are kept), then the cheapest stored plan per-channel (with `keep_keys` and `collapse`,
    also a single key where one holds the channel). With `cache`, every-key plans already
    made for the same keys, encoding and certificate are reused (a channel's rungs share
    most of their encodings)."""
    if keep_keys:
        report = ChannelReport(
            animation,
            track.target,
            track.path,
            track.interpolation,
            track.interpolation,
            track.key_count,
            track.key_count,
            0.0,
            UNITS[track.path],
            float(track.times[0]),
        )
        baseline = track
    else:
        baseline, report = resample_track(track, options, animation, share=share)
    tol = options.tolerance_for(track.path)
    # Kept keys: the same float32 plan at every rung (placed keys differ per rung).
    plain = _plain(baseline, report, meshopt, version, cache if keep_keys else None)
    if track.path == "rotation":
        opts = _fixed_options(comp, track, nlerp) if fixed else _rotation_options(comp, tol, nlerp)
    else:
        opts = _fixed_options(comp, track) if fixed else _vector_options(comp, track, tol)
    rotation = track.path == "rotation"
    ch = Channel(
        track,
        report,
        tol,
        0.0,
        None,
        plain,
        opts,
        nlerp and rotation,
        max_step if rotation else math.inf,
        options.optimal and rotation,
    )
    if baseline.interpolation == "CUBICSPLINE":
        return ch  # kept as it is (resample_track found it cheaper): float32
    if baseline.interpolation == "STEP":
        for encoding in opts:
            plan = _step_plan(baseline, encoding, meshopt, version)
            if (
                plan is not None
                and plan.error <= tol
                and (ch.best is None or plan.cost < ch.best.cost)
            ):
                ch.best = plan
        return ch
    proxy = _proxy(track, options.method, tol, track.key_count + share, cache)
    report.generated = max(report.generated, proxy.times.size - track.key_count)
    ch.proxy = proxy
    ch.budget = tol - proxy.error - (FLOAT32_MARGIN_RAD if ch.rotation else 0.0)
    if keep_keys or fixed:
        # Placement fixed (every key, the --fps grid, --max-keys): stored and certified.
        src = baseline if not keep_keys else track
        times = src.times.astype(np.float32).astype(np.float64)
        values = src.values
        if ch.rotation:
            from quatanim import quat

            values, _ = quat.fix_signs(quat.normalize(values))
        # Every key kept: the plans depend on the track's keys, the proxy certified against,
        # the player and the step limit besides the encoding (the entry holds the track, so
        # its id is not reused meanwhile).
        memo = cache if keep_keys else None
        same: tuple[Any, ...] = (id(track), hash(proxy.values.tobytes()), proxy.times.size)
        same += (proxy.error,)
        same += (ch.nlerp, ch.max_step, meshopt, version, collapse)
        for encoding in opts:
            made = memo.get(("keys", *same, encoding)) if memo is not None else None
            if made is None:
                plans = _every_key_plans(
                    ch, times, values, encoding, meshopt, version, collapse and keep_keys
                )
                made = (*plans, track)
                if memo is not None:
                    memo[("keys", *same, encoding)] = made
            plan, one, _ = made
            if keep_keys and not plan.error <= tol:
                continue
            if ch.best is None or plan.cost < ch.best.cost:
                ch.best = plan
            if keep_keys and one is not None and one.error <= tol and one.cost < ch.best.cost:
                ch.best = one
        return ch
    if ch.budget <= 0:
        return ch  # below the source's own uncertainty: float32 (resample_track warned)
    snap = TIME_SNAP if meshopt else 0.0
    for encoding in opts:
        plan = _greedy_plan(ch, encoding, snap, meshopt, version)
        if plan is not None and (ch.best is None or plan.cost < ch.best.cost):
            ch.best = plan
    return ch


def _every_key_plans(
    ch: Channel,
    times: np.ndarray,
    values: np.ndarray,
    encoding: Encoding,
    meshopt: bool,
    version: int,
    collapse: bool,
) -> tuple[Plan, Plan | None]:
    """Every key of a channel stored with `encoding`, certified (its error includes the
    channel's margin), and with `collapse` also its first key held over the whole channel
    (None for a single key)."""
    codes = _certify.encode_keys(ch.kind, values, encoding.codec)
    err, where = _certify_codes(ch, times, codes, encoding.codec)
    plan = Plan(times, codes, encoding, err + _margin(ch), where, 0.0, "LINEAR", layout="all-keys")
    plan.rounding = _rounding_at(ch, times, codes, encoding)
    plan.cost = _alone_cost(meshopt, version, encoding, times, codes)
    if not collapse or times.size <= 1:
        return plan, None
    one = _certify.encode_keys(ch.kind, values[:1], encoding.codec)
    err, where = _certify_codes(ch, times[:1], one, encoding.codec)
    single = Plan(times[:1], one, encoding, err + _margin(ch), where, 0.0, "LINEAR")
    single.rounding = _rounding_at(ch, times[:1], one, encoding)
    single.cost = _alone_cost(meshopt, version, encoding, times[:1], one)
    return plan, single


def _rounding_at(ch: Channel, times: np.ndarray, codes: np.ndarray, encoding: Encoding) -> float:
    """The largest move of a stored key from the source curve at its time."""
    assert ch.proxy is not None
    from quatanim import interp, quat

    proxy = ch.proxy
    decoded = decode(encoding, codes)
    if ch.rotation:
        ref = interp.sample_linear_quat(proxy.times, proxy.values, times)
        return float(quat.angle_between(quat.normalize(decoded), ref).max())
    ref = interp.sample_linear(proxy.times, proxy.values, times)
    diff = decoded - ref
    if ch.mode == 0:
        return float(np.linalg.norm(diff, axis=1).max())
    if ch.mode == 1:
        return float((np.abs(diff) / np.maximum(np.abs(ref), 1e-6)).max())
    return float(np.abs(diff).max())


def _layout_bytes(plans: list[Plan | None], meshopt: bool, version: int) -> int:
    """Bytes the plans store together (None: a dropped channel)."""
    streams = Streams(meshopt, version)
    for plan in plans:
        if plan is None:
            continue
        streams.add_times(plan.times)
        streams.add_values(plan.encoding, plan.codes)
    return streams.size()


def _shared_frames(
    channels: list[Channel], comp: CompressOptions, meshopt: bool, version: int
) -> list[Plan] | None:
    """The shared-frames layout: the largest group of channels spanning the same time range
    keyed at one set of frames (see `_certify.strip_frames`), channels that store fewer bytes
    on their own moved out of the group (and the group's frames found again), for each
    rotation precision tried; None when no group of two channels exists."""
    spans: dict[tuple[float, float], list[int]] = {}
    for i, c in enumerate(channels):
        px = c.proxy
        if px is None or not _keyed(c) or c.best is None or c.best.keys < 2:
            continue
        spans.setdefault((float(px.times[0]), float(px.times[-1])), []).append(i)
    if not spans:
        return None
    group = max(spans.values(), key=len)
    if len(group) < 2:
        return None
    rot_opts: list[Encoding | None] = list(
        next((c.options for i, c in enumerate(channels) if i in group and c.rotation), [])
    )
    best: list[Plan] | None = None
    best_size = math.inf
    for rot_enc in rot_opts or [None]:  # (vector channels only: their own encodings)
        members = list(group)
        plans: dict[int, Plan] = {}
        for _ in range(3):
            frames = np.unique(np.concatenate([channels[i].proxy.times for i in members]))  # type: ignore[union-attr]
            strands = []
            encs = []
            for i in members:
                c = channels[i]
                assert c.proxy is not None and c.best is not None
                enc = rot_enc if c.rotation and rot_enc is not None else c.best.encoding
                encs.append(enc)
                strands.append(
                    _certify.Strand(
                        c.proxy.times,
                        c.proxy.values,
                        c.proxy.rates if c.rotation else None,
                        c.budget,
                        Codec(enc.codec.value, enc.codec.bits, enc.codec.steps),
                        mode=c.mode,
                        nlerp=c.nlerp,
                        max_step=c.max_step,
                    )
                )
            kept, codes, worst, where = _certify.strip_frames(frames, strands)
            if not all(w <= channels[i].budget for w, i in zip(worst, members, strict=True)):
                plans = {}
                break
            times = frames[kept]
            share_time = _alone_cost(
                meshopt, version, float_encoding("time", meshopt), None, times.reshape(-1, 1)
            ) / len(members)
            plans = {}
            movers = []
            for k, i in enumerate(members):
                c = channels[i]
                enc = encs[k]
                cd = codes[k][kept]
                plan = Plan(
                    times,
                    cd,
                    enc,
                    worst[k] + _margin(c),
                    where[k],
                    _rounding(_at(c, times), cd, enc),
                    "LINEAR",
                    layout="shared-frames",
                )
                plan.cost = _alone_cost(meshopt, version, enc, None, cd)
                plans[i] = plan
                assert c.best is not None
                if c.best.cost < plan.cost + share_time:
                    movers.append(i)
            if not movers or len(members) - len(movers) < 2:
                break
            members = [i for i in members if i not in movers]
        if not plans:
            continue
        chosen = [plans.get(i) or c.best or c.plain for i, c in enumerate(channels)]
        size = _layout_bytes(
            [p if not c.dropped else None for p, c in zip(chosen, channels, strict=True)],
            meshopt,
            version,
        )
        if size < best_size:
            best, best_size = chosen, size
    return best


def _at(ch: Channel, times: np.ndarray) -> Channel:
    """`ch` with its proxy values sampled at `times` (for `_rounding` of frame keys)."""
    from quatanim import interp

    assert ch.proxy is not None
    px = ch.proxy
    if ch.rotation:
        vals = interp.sample_linear_quat(px.times, px.values, times)
    else:
        vals = interp.sample_linear(px.times, px.values, times)
    return Channel(ch.track, ch.report, ch.tol, ch.budget, Proxy(times, vals), ch.plain, ch.options)


def _finish(
    clip: Clip,
    channels: list[Channel],
    chosen: list[Plan],
    layout: str,
    tried: dict[str, int],
    comp: CompressOptions,
    meshopt: bool,
) -> CompressedClip:
    extension = comp.extension if meshopt else None
    uses: dict[bytes, int] = {}
    for c, plan in zip(channels, chosen, strict=True):
        if not c.dropped:
            key = plan.times.astype(np.float32).tobytes()
            uses[key] = uses.get(key, 0) + 1
    tracks: list[Track] = []
    encoded: list[EncodedTrack] = []
    reports: list[ChannelReport] = []
    for c, plan in zip(channels, chosen, strict=True):
        if c.dropped:
            reports.append(_dropped_report(c))
            continue
        out = _decoded_track(c, plan)
        tracks.append(out)
        encoded.append(EncodedTrack(out, plan.times, plan.codes, plan.encoding))
        reports.append(_report(c, plan, uses, extension))
    new = Clip(clip.name, tracks, clip.source_index, list(clip.notes))
    anim = AnimationReport(clip.name, layout, tried[layout], tried)
    return CompressedClip(new, reports, encoded, anim)


def _stored_report(base: ChannelReport, **stored: Any) -> CompressedChannelReport:
    """`base`'s row with how the channel is stored (the fields of CompressedChannelReport,
    and any of base's that storing changes)."""
    row = {f.name: getattr(base, f.name) for f in fields(ChannelReport)}
    return CompressedChannelReport(**{**row, **stored})


def _dropped_report(c: Channel) -> CompressedChannelReport:
    return _stored_report(c.report, keys_after=0, collapsed=True, layout="dropped", bytes=0)


def _report(
    c: Channel, plan: Plan, uses: dict[bytes, int], extension: str | None
) -> CompressedChannelReport:
    base = c.report
    rotation = c.rotation
    unit = (lambda x: math.degrees(x)) if rotation else (lambda x: x)
    kept_plain = plan is c.plain
    # A compensated channel is certified against its target; from the source it is off by
    # up to that plus the largest turn of a target key (at the keys; between them, slerp
    # arcs a few degrees long add a negligible second-order term).
    error = base.max_error if kept_plain else unit(plan.error)
    budget = {
        "tolerance": unit(c.tol),
        "max_error": error,
        "value_rounding": unit(plan.rounding),
        "key_placement": max(error - unit(plan.rounding), 0.0),
        "time_snap": plan.time_snap,
        "compensation": unit(plan.compensation),
    }
    error += unit(plan.compensation)
    shared = uses.get(plan.times.astype(np.float32).tobytes(), 1) > 1
    return _stored_report(
        base,
        interpolation_out=plan.interpolation,
        keys_after=plan.keys,
        max_error=error,
        max_error_time=float(plan.where) if not kept_plain else base.max_error_time,
        collapsed=plan.keys == 1 and base.keys_before > 1,
        encoding=plan.encoding.as_dict(extension),
        time={"shared": shared, "keys": plan.keys, "snap": plan.time_snap},
        budget=budget,
        bytes=plan.cost,
        layout=plan.layout if not kept_plain else "per-channel",
    )
