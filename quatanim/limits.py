"""Limits on the work an input can ask for: every count that comes from data values.

Some counts are not the number of keys in the file but come from the values in it: keys
added to densify a spin (from an angle), a ``--fps`` grid (from a time range), the points of
a curved source's proxy (from how much the curve bends), the extra keys ``--fps`` adds in
steps over 180°. Left alone, a few hundred bytes of CSV (an angle of 1e9°, a key at 1e30 s)
would ask for billions of keys. Here is the one rule all of them follow:

- one key interval is split into at most `MAX_INTERVAL_KEYS` pieces (densified spins, proxy
  pieces);
- one file makes at most `KeyBudget.limit` keys beyond the ones it has: the larger of
  `MAX_GENERATED_KEYS` and `GENERATED_PER_INPUT_KEY` per input key. So work and memory are
  bounded by the size of the input: a constant for small files, proportional for large ones.

Every count is computed in float (or Python int) from the data first, then checked here, and
only then is anything allocated. An excess is an `InputError` naming the file, the line and
column (CSV) or the channel (glTF: its JSON pointer), what would have been made, the limit,
and what to do instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from quatanim import checks
from quatanim.errors import InputError

if TYPE_CHECKING:
    import numpy as np

    from quatanim.model import Track

T = TypeVar("T")

#: Keys one key interval may be split into: a densified Euler / heading-pitch-roll /
#: axis-angle step (pieces of at most 90°, so 4,096 keep a spin of 1,024 turns between two
#: keys: a few hundred turns is plausible, 10^9 degrees is not), and the pieces a curved
#: source's dense proxy (CUBICSPLINE, squad) puts in one key interval.
MAX_INTERVAL_KEYS = 4096
#: Keys one file may generate, whatever its size: 2**20 = 1,048,576 (a --fps 1000 grid over
#: 17 minutes, or 60 fps over 4.8 hours, from two keys). A generated key costs about 180
#: bytes at peak when written as glTF and about 700 as CSV (float64 times and values, the
#: copies written, temporaries), so a small input stays under about 200 MB (glTF) or 750 MB
#: (CSV) whatever its values (measured: README "Limits").
MAX_GENERATED_KEYS = 2**20
#: ... or this many per key of the input, for inputs of more than 65,536 keys: a large
#: capture may be upsampled 16 times, or given a proxy of 16 points per key (real ones need
#: 4-8), with work proportional to its size.
GENERATED_PER_INPUT_KEY = 16
#: The largest time (s) and value glTF can store (float32's largest finite number; a time or
#: value beyond it would be written as infinity, not even valid JSON): the rule is in checks.
FLOAT32_MAX = checks.FLOAT32_MAX
#: `quatanim plot` samples each curve this many times per second of the animation, at least
#: PLOT_MIN_SAMPLES and at most PLOT_MAX_SAMPLES times (a plot is a picture: more samples than
#: pixels show nothing more, so long clips are sampled more coarsely rather than refused).
PLOT_SAMPLES_PER_SECOND = 600
PLOT_MIN_SAMPLES = 200
PLOT_MAX_SAMPLES = 20000

#: What to do instead when a --fps grid is too large (shared by resample and retime).
FPS_INSTEAD = "use a lower --fps, or --tolerance to place keys only where the motion needs them"


def format_count(count: float) -> str:
    """A count for a message: ``11,111,112``, or ``3e+31`` when it is astronomically large."""
    if math.isnan(count):
        return "an undefined number of"
    if not math.isfinite(count):
        return "infinitely many"
    if count < 1e15:
        return f"{math.ceil(count):,}"
    return f"{count:.3g}"


def check_count(
    count: float,
    limit: int,
    *,
    path: str,
    where: str | int | None,
    what: str,
    limit_text: str,
    instead: str,
) -> int:
    """`count` (keys, a float or int computed from the data) as an int, or an `InputError`
    when it is not finite or above `limit`: ``PATH:WHERE: WHAT would make N keys; the limit
    is LIMIT_TEXT; INSTEAD``."""
    if not count <= limit:  # also catches NaN
        raise exceeded(
            path, where, f"{what} would make {format_count(count)} keys", limit_text, instead
        )
    return math.ceil(count)


def exceeded(
    path: str, where: str | int | None, what: str, limit_text: str, instead: str
) -> InputError:
    """The error for a limit hit (every limit message has this form):
    ``PATH:WHERE: WHAT (would make N keys); the limit is LIMIT_TEXT; INSTEAD``."""
    return InputError(path, where, f"{what}; the limit is {limit_text}; {instead}")


def interval_limit_text() -> str:
    return f"{MAX_INTERVAL_KEYS:,} keys per key interval"


class KeyBudget:
    """The keys one input file may make quatanim generate (beyond the keys it has), shared by
    everything that generates keys from it: CSV densification, --fps grids, proxies.

    `input_keys` grows as the input is read (`add_input`); `used` as keys are generated
    (`take` checks first, `charge` records what was made within a share).
    """

    def __init__(self, path: str, input_keys: int = 0) -> None:
        self.path = str(path)
        self.input_keys = int(input_keys)
        self.used = 0

    def add_input(self, keys: int) -> None:
        """Count `keys` more keys of the input (the allowance grows with them)."""
        self.input_keys += int(keys)

    @property
    def limit(self) -> int:
        return max(MAX_GENERATED_KEYS, GENERATED_PER_INPUT_KEY * self.input_keys)

    @property
    def remaining(self) -> int:
        return max(self.limit - self.used, 0)

    def limit_text(self) -> str:
        if self.limit == MAX_GENERATED_KEYS:
            big = MAX_GENERATED_KEYS // GENERATED_PER_INPUT_KEY
            return (
                f"{MAX_GENERATED_KEYS:,} generated keys per file ({GENERATED_PER_INPUT_KEY} "
                f"per input key for inputs of more than {big:,} keys)"
            )
        return (
            f"{self.limit:,} generated keys for this file ({GENERATED_PER_INPUT_KEY} per input key)"
        )

    def take(self, count: float, *, where: str | int | None, what: str, instead: str) -> int:
        """Generate `count` keys (float or int, computed before allocating anything): their
        number as an int, or an `InputError` when they do not fit in what is left."""
        if not self.used + count <= self.limit:
            before = f" ({self.used:,} already generated)" if self.used else ""
            raise exceeded(
                self.path,
                where,
                f"{what} would add {format_count(count)} keys{before}",
                self.limit_text(),
                instead,
            )
        n = math.ceil(count)
        self.used += n
        return n

    def share(self, keys: int, total: int) -> int:
        """A channel's share of what is left, for work whose size is found while it is done
        (a proxy's points): in proportion to its `keys` out of the `total` keys sharing it,
        so the shares sum to at most `remaining` whatever order (or threads) they run in."""
        return self.remaining * keys // max(total, 1)

    def share_text(self, keys: int, share: int) -> str:
        """The limit of a channel with `keys` keys and `share` (see `share`), for messages."""
        return (
            f"{keys + share:,} for this channel: its {keys:,} keys and {share:,} more, what is "
            f"left of the {self.limit:,} keys this file may generate"
        )

    def settle(self, reserved: int, made: int) -> None:
        """Replace keys `reserved` by `take` with the `made` keys (beyond the input's)
        actually generated, within the reservation and the shares."""
        self.used += max(int(made), 0) - int(reserved)


class ChannelLimit(ValueError):
    """Work found while resampling a channel (a curved source's proxy points, keys added in
    --fps steps over `max_step`) would go beyond its share (`KeyBudget.share`);
    `run_in_shares` gives it more if the file has it, else reports an `InputError` naming
    the file and the channel.

    Attributes: `track`, `what` (what would be made) and `instead` (what to do).
    """

    def __init__(self, track: Track, what: str, instead: str) -> None:
        super().__init__(f"{track.target} {track.path}: {what}")
        self.track = track
        self.what = str(self)
        self.instead = instead


def run_in_shares(
    budget: KeyBudget,
    keys: Sequence[int],
    run: Callable[[int, int], T],
    made: Callable[[T], int],
    map_jobs: Callable[..., Iterable[Any]],
    *,
    total: int | None = None,
) -> list[T]:
    """Run job i (a channel with `keys[i]` keys) as `run(i, share)`, each within its share
    of what `budget` has left (`KeyBudget.share`: the shares sum to at most what is left, so
    jobs may run in any order, on any threads: `map_jobs` is `map` or a pool's). A job that
    raises `ChannelLimit` runs again, after all others, one at a time in job order, with
    everything the others left (`made(result)`: the keys a finished job used beyond its
    own): a channel that needs more than its share (a squad proxy of a wavy channel) gets
    what the file's budget still holds, the total stays within it, and the result does not
    depend on threads. Beyond it, the `InputError` of `exceeded`. `total`: the keys the
    shares are of (default: the jobs'; more when jobs are alternatives of the same
    channels)."""
    if total is None:
        total = sum(keys)
    shares = [budget.share(k, total) for k in keys]

    def first(i: int) -> T | ChannelLimit:
        try:
            return run(i, shares[i])
        except ChannelLimit as exc:
            return exc

    done = list(map_jobs(first, range(len(keys))))
    failed = [i for i, r in enumerate(done) if isinstance(r, ChannelLimit)]
    if not failed:
        return done
    left = budget.remaining - sum(made(r) for r in done if not isinstance(r, ChannelLimit))
    for i in failed:
        share = max(left, shares[i])
        try:
            result = run(i, share)
        except ChannelLimit as exc:
            raise exceeded(
                budget.path,
                track_where(exc.track),
                exc.what,
                budget.share_text(keys[i], share),
                exc.instead,
            ) from None
        done[i] = result
        left -= made(result)
    return done


def track_where(track: Track) -> str | None:
    """Where a track is in its file, for messages: the JSON pointer of a glTF track's
    channel, None for CSV tracks (their messages name the target and path)."""
    src = track.source
    return None if src is None else f"/animations/{src.animation}/channels/{src.channel}"


def first_beyond_float32(values: np.ndarray) -> int | None:
    """Index of the first element (along axis 0) that is not finite or beyond float32's
    range (`FLOAT32_MAX`), as glTF would store it; None when all fit."""
    import numpy as np

    a = np.asarray(values, dtype=np.float64)
    bad = ~(np.abs(a) <= FLOAT32_MAX)
    idx = np.flatnonzero(bad.reshape(a.shape[0], -1).any(axis=1) if a.ndim > 1 else bad)
    return int(idx[0]) if idx.size else None


def plot_samples(span: float) -> int:
    """Samples of a plot over `span` seconds (see PLOT_SAMPLES_PER_SECOND)."""
    wanted = span * PLOT_SAMPLES_PER_SECOND
    if not wanted <= PLOT_MAX_SAMPLES:  # also NaN and inf
        return PLOT_MAX_SAMPLES
    return int(max(PLOT_MIN_SAMPLES, wanted))
