"""Every constant the layers share, defined once (DESIGN.md, "Conventions")."""

from __future__ import annotations

DMD_ROWS, DMD_COLS = 768, 1024
"""DMD 2 (DLP Discovery V7000 / DLP7000): 768 rows × 1024 columns of mirrors."""
PACKINGS = {"alp_binary_topdown": DMD_COLS // 8, "uint8": DMD_COLS}
"""The packings a sequence's frames may have, each with its stored bytes per row:
ALP_DATA_BINARY_TOPDOWN (rows top first, bit 7 = leftmost pixel, ``np.packbits(axis=-1)``) or
one uint8 grey level per mirror. The one definition of the set: its keys, in this order, are
what a sequence's packing is checked against; bench.compute.COMPUTE_PACKINGS adds float frames."""

DLP7000_MIN_PLANE_NS = 44_000
"""The DLP7000's binary pattern minimum (its global reset takes ~43–44 µs): no pattern or
bit-plane may be shown for less."""
MAX_BITS = 8
"""Deepest bit-plane encoding (8-bit grey)."""

DEFAULT_FRAME_PERIOD_NS = 45_000
DEFAULT_PATTERN_PERIOD_NS = 45_000
DEFAULT_MEDIAN = 5
"""Centroids in the median filter of the controller when it is told a length (the console's
CONF:MED, ``Controller.configure``)."""
DEFAULT_MEDIAN_SPAN_US = 400.0
"""The commands' default filter, as a span of time (README, "The filter"): the odd number of
centroids nearest to 400 µs, 3 at 45-µs patterns (135 µs each), 1 (none) at 166 µs (498 µs).
Chosen by benchmarks/filter_span.py: on noise-free benches any filter costs the 45-µs run
(fig5 1.23 px raw, 1.26 px over 3 centroids, 1.76 over 5), on noisy ones 3 centroids take most
of what longer spans give (paper Φ × 60: 3.88 → 3.20 px; 5: 3.18)."""


MAX_MEDIAN = 10**4
"""Longest median filter (centroids): the streaming median holds its window for each row it
emits (controller.dsp.StreamingMedian, in slices of MEDIAN_WINDOW_VALUES), so the cap bounds
its work per centroid; 10^4 centroids are 1.35 s at 45-µs patterns, far beyond any tracking
filter (the paper's is 3 to 5)."""
MEDIAN_WINDOW_VALUES = 1 << 21
"""Most window values the streaming median sorts at once (32 MiB of (x, y) float64)."""


def check_median(text, centroids: int | None = None) -> int:
    """A median filter length (the CLI's ``--median``, the console's ``CONF:MED``, the
    controller's ``median``): a whole number in [1, MAX_MEDIAN], 1 turning the filter off, and
    at most ``centroids`` (the run's, when known); ValueError with the one message otherwise,
    checked before anything is allocated."""
    # text or a number (a CLI or console argument) parsed, so not check_int
    if isinstance(text, bool) or (isinstance(text, float) and not text.is_integer()):
        raise ValueError(f"must be a whole number >= 1, got {text!r}")
    try:
        value = int(text)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise ValueError(f"must be >= 1 (1 turns the filter off), got {value}")
    if value > MAX_MEDIAN:
        raise LimitError(f"{value:,} centroids, more than the limit of {MAX_MEDIAN:,} for a "
                         "median filter; give a shorter one (1 turns it off)")
    if centroids is not None and value > max(int(centroids), 1):
        raise LimitError(f"{value:,} centroids, more than the run's {int(centroids):,}: the "
                         f"filter would be longer than the run; give at most {int(centroids):,}"
                         " (1 turns it off)")
    return value

MAX_PROGRAM_STEPS = 256
"""Most steps in DMD 2's display program (an 8-bit bit-plane encoding needs 17)."""
MAX_PROGRAM_UNITS = 1 << 16
"""Longest step of a display program, in ticks of the pattern clock."""
MAX_PERIOD_NS = 10**12
MAX_PHASE_NS = 10**15

MAX_SEQUENCE_BYTES = 4 << 30
"""Largest sequence (frames × stored bytes) an instrument may hold (SEQ:FRAME uploads);
scenes and sequence files are bounded by frames (MAX_SCENE_FRAMES): they stream."""
MAX_SCENE_FRAMES = 4_000_000
"""Most frames a scene may have (3 min at 45 µs): they are rendered chunk by chunk, never held
whole; the bound is on what a run keeps per frame (truth, bbox: 56 bytes each)."""
STREAM_CHUNK_FRAMES = 128
"""Frames rendered or decoded at a time when a sequence streams (sequences.frames)."""

# -- resource bounds: every size a user or a file controls, decided before the work ----------
MAX_RUN_SAMPLES = 1 << 23
"""Most detector samples one run may yield (slots, or samples in sampled mode; a dark
background run too): the emulated detector computes a run whole (~60 B a sample) and the host
keeps every centroid. 8 388 608 slots are 6.3 min at 45 µs."""
MAX_TRAJECTORY_STEPS = 1 << 22
"""Most steps of a scene's random walk over the sequence (duration / step_us)."""
MAX_INPUT_BYTES = 256 << 20
"""Largest auxiliary input file read whole (a sprite image of a scene)."""
MAX_JITTER_SLOT_FRACTION = 0.1
"""Largest trigger jitter (rms) a bench config may give, as a fraction of the light time of
the run's shortest slot (slot − transition): beyond it slot edges cross and slots vanish."""


class LimitError(ValueError):
    """A size beyond its bound (one line: the field, what it implies, the limit, the fix)."""


def check_size(field: str, count: int, limit: int, what: str, fix: str) -> int:
    """``count`` when it is at most ``limit``; LimitError otherwise, naming ``field``, the
    ``count`` of ``what`` it implies, the limit and the ``fix``."""
    if count > limit:
        raise LimitError(f"{field}: {count:,} {what}, more than the limit of {limit:,}; {fix}")
    return count


def run_samples(duration_ns: int, period_ns: int) -> int:
    """Samples (or slots) of ``period_ns`` in a run of ``duration_ns`` (whole ones, rounded up;
    Python ints, so no overflow whatever the inputs)."""
    return -(-max(int(duration_ns), 0) // max(int(period_ns), 1))


MAX_LINE_BYTES = 4096
"""Longest protocol command or reply line (without a block), terminator included."""
MAX_BLOCK_BYTES = 8 << 20
"""Largest definite-length block payload (8 MiB: a (P ≤ 85) pattern set, a full uint8 frame)."""
MAX_FETCH_SAMPLES = 65536
"""Most detector samples one fetch returns, on every implementation of the port."""

MAX_TOML_BYTES = 16 << 20
"""Largest scene spec or bench config file read (16 MiB: far beyond any hand-written TOML)."""
MAX_TOML_DEPTH = 32
"""Deepest nesting of arrays and tables in a TOML file read (a scene needs 6)."""

MAX_SWEEP_POINTS = 10**6
"""Most points one sweep spec may have (the product of its lists' lengths, checked from the
lengths before the product is built): the client holds every point's task and row, ~4.2 KB a
point as Python objects (docs/sweep.md), so ~4 GB at the bound; and 10^6 points of ~15 ms each
are already 4 CPU-hours."""
MAX_JOURNAL_LINE_BYTES = 1 << 20
"""Longest line of a sweep's journal (points.jsonl) read back (a row is ~500 bytes)."""
SCHEDULER_CONNECT_S = 30.0
"""Default deadline (s) for reaching a Dask scheduler given by address and hearing it answer:
the whole connect, handshake included, whatever the listener does."""
MAX_SCHEDULER_CONNECT_S = 3600.0
"""Longest connect deadline a user may ask for (--connect-timeout-s)."""
