"""Red team, class "sizes bounded" (issue 28), the median's part: every way a median length
reaches the controller (the CLI's --median, the console's CONF:MED and ARM, Controller.configure
directly, a span of time) is bounded by contracts.limits before anything is allocated, and a
run thread's failure reaches the console's error queue, not a thread traceback.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import tracemalloc

import numpy as np
import pytest
from dmdbench.contracts.limits import MAX_MEDIAN, MEDIAN_WINDOW_VALUES, LimitError, check_median
from dmdbench.controller.console import ControllerConsole
from dmdbench.controller.dsp import StreamingMedian, median_filter
from dmdbench.controller.firmware import Controller
from dmdbench.controller.settings import RunSettings
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fakes import FakeClock, FakeSequence, TinyPatterns, stream_hardware, triple_values
from tests.paths import REPO_ROOT

ROOT = REPO_ROOT


@settings(max_examples=200, deadline=None)
@given(value=st.one_of(st.integers(-10**30, 10**30), st.floats(allow_nan=True),
                       st.text(max_size=30), st.booleans(), st.none(),
                       st.integers(1, 10**6).map(str)),
       centroids=st.one_of(st.none(), st.integers(0, 10**7)))
def test_check_median_returns_a_length_within_both_bounds_or_one_valueerror(value, centroids):
    try:
        got = check_median(value, centroids)
    except ValueError as exc:
        assert "\n" not in str(exc)
        return
    assert isinstance(got, int) and 1 <= got <= MAX_MEDIAN
    assert centroids is None or got <= max(centroids, 1)


def _controller(values=None):
    clock = FakeClock(tick_ns=3)
    return Controller(stream_hardware(triple_values(20) if values is None else values, 45_000),
                      clock=clock, sleep_ns=clock.sleep_ns, block_samples=9,
                      timeout_ns=10_000_000)


def _passes(sequence, period_ns=45_000, pass_units=3):
    return len(sequence) * int(sequence.frame_period_ns) // (period_ns * pass_units)


@pytest.mark.parametrize("median", [10**18, MAX_MEDIAN + 1, "passes + 1", "passes * 2"])
def test_configure_refuses_a_median_beyond_its_bounds_before_the_upload(median):
    sequence = FakeSequence()
    passes = _passes(sequence)
    median = {"passes + 1": passes + 1, "passes * 2": passes * 2}.get(median, median)
    controller = _controller()
    with pytest.raises(LimitError, match="median") as caught:
        controller.configure(sequence, TinyPatterns(), 45_000, RunSettings(median=median))
    assert "\n" not in str(caught.value) and controller.state.value == "IDLE"


def test_a_median_from_a_span_longer_than_the_run_is_cut_to_the_run():
    sequence = FakeSequence()
    config = _controller().configure(sequence, TinyPatterns(), 45_000,
                                     RunSettings(median_us=10**9))  # 1000 s
    passes = _passes(sequence)
    assert config.median == (passes if passes % 2 else passes - 1)


def _console(run_in_thread=True):
    sequences = {"tiny": FakeSequence()}
    return ControllerConsole(_controller(), patterns=TinyPatterns(),
                             load_sequence=sequences.__getitem__, run_in_thread=run_in_thread)


def _errors(console) -> list[str]:
    out = []
    while (line := console.handle_line(b"SYST:ERR?").decode().strip()) != '0,"No error"':
        out.append(line)
    return out


@pytest.mark.parametrize("value", ["1000000000000000000", str(MAX_MEDIAN + 1), "1e30", "-5",
                                   "0", "nan", "999999999999999999999999999999"])
def test_console_conf_med_out_of_bounds_goes_on_the_error_queue(value):
    console = _console()
    for line in (b"CONF:SEQ tiny", f"CONF:MED {value}".encode(), b"ARM", b"INIT"):
        console.handle_line(line)
    assert console.join(10)
    errors = _errors(console)
    assert errors and errors[0].startswith(("-222", "-104")), errors
    assert console.handle_line(b"STAT?").decode().strip() in ("IDLE", "CONFIGURED", "ARMED")


def test_console_median_longer_than_the_run_is_refused_at_arm():
    console = _console()
    passes = _passes(FakeSequence())
    for line in (b"CONF:SEQ tiny", f"CONF:MED {passes + 2}".encode(), b"ARM"):
        console.handle_line(line)
    errors = _errors(console)
    assert len(errors) == 1 and errors[0].startswith("-222") and "run's" in errors[0]


def test_whatever_a_run_thread_raises_goes_on_the_queue_not_a_traceback(monkeypatch):
    console = _console()
    for line in (b"CONF:SEQ tiny", b"ARM"):
        console.handle_line(line)
    printed = []
    monkeypatch.setattr(threading, "excepthook", lambda args: printed.append(args))

    def explode(**kw):
        raise MemoryError("Unable to allocate 7.45 EiB")

    monkeypatch.setattr(console.controller, "run", explode)
    console.handle_line(b"INIT")
    assert console.join(10) and printed == []
    (error,) = _errors(console)
    assert error.startswith("-240") and "MemoryError" in error


@settings(max_examples=15, deadline=None)
@given(size=st.integers(1, 301), rows=st.integers(1, 700), seed=st.integers(0, 2**16))
def test_the_streaming_median_in_slices_equals_scipys(size, rows, seed):
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    xy = rng.normal(size=(rows, 2))
    valid = np.ones(rows, bool)
    want = ndimage.median_filter(xy, size=(size, 1), mode="nearest")
    np.testing.assert_array_equal(median_filter(xy, valid, size), want)


def test_the_longest_median_holds_no_more_than_its_slices():
    rows = 3_000
    xy = np.random.default_rng(1).normal(size=(rows, 2))
    stream = StreamingMedian(MAX_MEDIAN)
    tracemalloc.start()
    try:
        out = [stream.push(xy[k:k + 1_500], np.ones(1_500, bool)) for k in (0, 1_500)]
        out.append(stream.flush())
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert sum(len(o) for o in out) == rows
    # without slices (and with views that kept each sorted slice) 3000 x 10^4 x 2 float64
    # = 480 MB; 20 000 rows were 3.2 GB
    assert peak < 4 * MEDIAN_WINDOW_VALUES * 16


@pytest.mark.parametrize("value", ["1000001", str(10**18)])
def test_the_cli_refuses_a_long_median_in_one_line(value, tmp_path):
    done = subprocess.run([sys.executable, "-m", "dmdbench.cli", "run", "--sequence",
                           "static-disk", "--median", value, "-o", str(tmp_path / "r.h5")],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert "--median" in done.stderr and f"{MAX_MEDIAN:,}" in done.stderr
    assert not (tmp_path / "r.h5").exists()
