"""Types of the C extension built from _kernels.c (see quatanim._certify for the math).

Arrays are C-contiguous float64 numpy arrays (or any buffer of that layout)."""

from collections.abc import Sequence
from typing import Any

Buffer = Any
#: None, or (value codec, bits, steps buffer or None, time lattice, time snap share).
Codec = Any

def sample_linear(rotation: bool, s: Buffer, v: Buffer, t: Buffer, out: Buffer) -> bool: ...
def world_pose(
    parents: Buffer,
    translation: Buffer,
    rotation: Buffer,
    scale: Buffer,
    position: Buffer,
    matrix: Buffer,
) -> bool: ...
def sigma_max(m: Buffer, out: Buffer) -> None: ...
def piece_bounds(
    parents: Buffer,
    radius: Buffer,
    h: Buffer,
    margin: float,
    ends: Sequence[Buffer],
    bound: Buffer,
    start: Buffer,
    offsets: Buffer = ...,
    clusters: Buffer = ...,
) -> None: ...
def source_rates(s: Buffer, p: Buffer, w_out: Buffer) -> None: ...
def prepare_rotation(values: Buffer, out: Buffer) -> tuple[int, float, bool]: ...
def rows_finite_min_norm2(values: Buffer, width: int) -> tuple[bool, float]: ...
def greedy(
    kind: int,
    s: Buffer,
    p: Buffer,
    w: Buffer,
    width: int,
    tol: float,
    nlerp: bool,
    max_step: float,
    bisect_steps: int,
    fit: bool,
    mode: int,
    nlerp_table: Buffer,
    lookahead: bool = ...,
    codec: Codec | None = ...,
    linear: bool = ...,
) -> tuple[bytearray, bytearray, float, float, float]: ...
def certify_output(
    kind: int,
    s: Buffer,
    p: Buffer,
    w: Buffer,
    width: int,
    times: Buffer,
    values: Buffer,
    nlerp: bool,
    slack: float,
    mode: int,
    nlerp_table: Buffer,
    codec: Codec = ...,
) -> tuple[float, float]: ...
def encode_keys(kind: int, width: int, values: Buffer, codec: Codec) -> bytearray: ...
def decode_keys(
    kind: int, width: int, codes: Buffer, codec: Codec
) -> tuple[bytearray, bytearray, bytearray]: ...
def strip(
    frames: Buffer, channels: list[tuple[Any, ...]]
) -> tuple[bytearray, list[bytearray], list[float], list[float]]: ...
def dense_proxy(
    kind: int,
    rotation: bool,
    times: Buffer,
    width: int,
    cubic: Buffer,
    q: Buffer,
    a: Buffer,
    b: Buffer,
    miss: float,
    max_pieces: int,
    max_points: int,
) -> tuple[bytearray, bytearray, float, float, float] | tuple[float, int] | float: ...
