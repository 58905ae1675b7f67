"""How much disk a run file asks for, as the README states it, and what reading a running
file does to its writer.

The reservation rule (README, "Storage faults"): a new file first probes for its pattern planes
uncompressed, twice its config and 512 KiB (256 KiB of headers, 256 KiB to close the file);
each block then reserves twice what it adds (its rows and a fresh chunk of 4096 rows of every
stream it grows) plus 320 KiB (64 KiB for HDF5's index and heap, 256 KiB to close). The
sizes here are computed from the streams' row shapes and dtypes, not by the writer's own
helpers. That the rule covers the real growth is checked by tests/controller/test_core_edges.py.

What it expects: the space a run file reserves, from the rule the README states (twice a
block's data, the close reserve), and that reading a running file does not signal its writer
"""

from __future__ import annotations

import subprocess
import sys

import dmdbench.controller.run_file as run_file
import numpy as np
import pytest
from dmdbench.controller.run_file import RunWriter, read_run

KIB = 1 << 10
CLOSE = 256 * KIB
#            rows' shape, bytes per value (controller/run_file.py's STREAMS, as the file stores)
LAYOUT = {"schedule": ((3,), 8), "intensities": ((), 8), "saturated": ((), 1),
          "centroid": ((2,), 8), "valid": ((), 1), "truth": ((2,), 8), "truth_valid": ((), 1),
          "axes_px": ((2,), 8)}


def _writer(path, config="[run]\n", planes=(3, 2, 8)):
    return RunWriter(path, config_toml=config, patterns_binary=np.zeros(planes, np.uint8),
                     patterns_scale=np.ones(planes[0]))


def test_the_layout_here_is_the_files():
    for name, (row, size) in LAYOUT.items():
        shape, dtype = run_file.STREAMS[name]
        assert (tuple(shape), np.dtype(dtype).itemsize) == (row, size), name


@pytest.mark.parametrize("passes", [1, 5, 300])
def test_a_block_reserves_twice_its_rows_and_fresh_chunks_and_64_kib(tmp_path, monkeypatch,
                                                                       passes):
    asked = []
    monkeypatch.setattr(run_file, "reserve_space", lambda fd, start, end: asked.append(end - start))
    slots = 3 * passes
    block = {"schedule": np.zeros((slots, 3), np.int64), "intensities": np.zeros(slots),
             "saturated": np.zeros(slots, bool), "centroid": np.zeros((passes, 2)),
             "valid": np.ones(passes, bool), "truth": np.zeros((passes, 2)),
             "axes_px": np.zeros((passes, 2))}
    rows = {name: len(v) for name, v in block.items()} | {"truth_valid": passes}
    per_row = {name: int(np.prod(row, dtype=int)) * size for name, (row, size) in LAYOUT.items()}
    adds = sum(rows[name] * per_row[name] for name in rows)
    chunks = sum(4096 * per_row[name] for name in rows)
    w = _writer(tmp_path / "run.h5")
    assert len(asked) == 2 and asked[1] == CLOSE  # the probe, then room to close the file
    w.append(**block)
    w.close()
    assert asked[2:] == [2 * (adds + chunks) + 64 * KIB + CLOSE]


@pytest.mark.parametrize("planes, config", [((3, 2, 8), "[run]\n"),
                                            ((8, 768, 1024), "[run]\n# é\n" * 1000)])
def test_a_new_file_probes_for_its_planes_twice_its_config_and_512_kib(tmp_path, monkeypatch,
                                                                        planes, config):
    probed, probe = [], run_file._probe_space
    monkeypatch.setattr(run_file, "_probe_space",
                        lambda path, size: (probed.append(size), probe(path, size)))
    _writer(tmp_path / "run.h5", config, planes).close("aborted")
    assert probed == [int(np.prod(planes)) + 2 * len(config.encode()) + 256 * KIB + CLOSE]


_DEFAULT_SIGNALS = """
import signal, time
for sig in signal.valid_signals():
    try:
        signal.signal(sig, signal.SIG_DFL)
    except (OSError, ValueError):
        pass
"""


def test_reading_a_running_file_leaves_its_writer_alone(tmp_path, left_running):
    # whether the writer lives is asked of the system (signal 0), never told to it; the writer
    # takes every signal's default action, even where this test runs with some ignored (under
    # nohup, SIGHUP is, and a child inherits that)
    writer = subprocess.Popen([sys.executable, "-c", _DEFAULT_SIGNALS + "time.sleep(60)"])
    try:
        left_running(tmp_path / "run.h5", writer_pid=writer.pid)
        assert read_run(tmp_path / "run.h5").status == "running"
        with pytest.raises(subprocess.TimeoutExpired):
            writer.wait(timeout=0.5)
    finally:
        writer.kill()
        writer.wait()
