"""issue 26: a long file's reading pass shared with worker processes
(sequences.scan_workers) measures what one process measures, whatever happens to the workers.

What it expects: read_sequence with the pass forced into worker processes (a short file,
batches of one range) gives the bbox, truth, second moments, field light, lit words and crop
keys of the same pass in one process, value for value, with 0, 1 and 2 workers; a worker
killed at its start leaves its batches to this process, and where none can be started the
pass is the one-process one (the same values); a damaged chunk
a worker decodes is the same SequenceFileError naming /frames; no worker process outlives the
read. The expectation is the one-process pass (sequences.frame_chunks, tested against the
drawn frames in test_sequence_layout.py).
"""

from __future__ import annotations

import time

import h5py
import numpy as np
import pytest
from dmdbench.sequences import scan_workers
from dmdbench.sequences.renderer import render
from dmdbench.sequences.scene import parse_scene
from dmdbench.sequences.sequence_file import SequenceFileError, read_sequence

from tests.plain_files import write_plain

SCENE = """
[sequence]
frames = 1000
frame_period_us = 45
encoding = "binary"

[[objects]]
shape = "disk"
radius_px = 9

[objects.trajectory]
kind = "circle"
center_px = [128.5, 128.5]
radius_px = 50
period_us = 20000
"""


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """A 1000-frame file as plain h5py writes it: one gzip chunk a frame (8 ranges)."""
    seq = render(parse_scene(SCENE, "circle.toml"))
    return write_plain(tmp_path_factory.mktemp("scan") / "plain.h5", seq.frames, seq.packing,
                       seq.frame_period_ns, chunks=(1, *seq.frames.shape[1:]),
                       compression="gzip", fletcher32=True)


@pytest.fixture(scope="module")
def one_process(plain):
    return read_sequence(plain)


def _in_workers(monkeypatch, workers: int) -> dict:
    """The pass forced into ``workers`` worker processes, this process slowed down (0.2 s a
    batch) so that the workers, which take a few tenths of a second to start, get batches;
    counts of the batches each side did."""
    monkeypatch.setattr(scan_workers, "PROCESS_FRAMES", 1)
    monkeypatch.setattr(scan_workers, "WORKERS", workers)
    monkeypatch.setattr(scan_workers, "BATCH_RANGES", 1)
    counts = {"here": 0, "workers": 0}
    here, ask = scan_workers._facts, scan_workers._Worker.ask

    def slow_here(*args):
        counts["here"] += 1
        time.sleep(0.2)
        return here(*args)

    def counted(self, batch):
        facts = ask(self, batch)
        counts["workers"] += facts is not None
        return facts

    monkeypatch.setattr(scan_workers, "_facts", slow_here)
    monkeypatch.setattr(scan_workers._Worker, "ask", counted)
    return counts


def _same(a, b) -> None:
    for name in ("bbox", "truth_centroid_grid", "truth_second_moments", "field_light"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert len(a.frames) == len(b.frames)
    for i in range(-(-len(a.frames) // a.frames.chunk)):
        wa, wb = a.frames.lit_words(i), b.frames.lit_words(i)
        assert wa.n == wb.n
        np.testing.assert_array_equal(wa.position, wb.position)
        np.testing.assert_array_equal(wa.word, wb.word)
        ka, kb = a.frames.crop_keys[i], b.frames.crop_keys[i]  # the resolution check's keys
        np.testing.assert_array_equal(ka.index, kb.index)
        assert ka.keys == kb.keys and (ka.index >= 0).any()


def _spied(monkeypatch) -> list:
    """The processes of the workers started from now on."""
    started = []
    real = scan_workers._Worker.__init__

    def spy(self, *args):
        real(self, *args)
        started.append(self.proc)

    monkeypatch.setattr(scan_workers._Worker, "__init__", spy)
    return started


def _index_taken(monkeypatch) -> list:
    """What each index_from of the reading pass gave (a FrameChunks, or None)."""
    taken = []
    real = scan_workers.index_from

    def spy(started):
        taken.append(real(started))
        return taken[-1]

    monkeypatch.setattr(scan_workers, "index_from", spy)
    return taken


@pytest.mark.parametrize("workers", [1, 2])
def test_workers_measure_what_one_process_measures(plain, one_process, monkeypatch, workers):
    counts = _in_workers(monkeypatch, workers)
    started = _spied(monkeypatch)
    _same(read_sequence(plain), one_process)
    assert len(started) == workers
    assert counts["workers"] >= 1 and counts["here"] >= 1
    assert counts["workers"] + counts["here"] == 8  # each of the 8 ranges once
    assert all(p.poll() is not None for p in started)  # none outlives the read


def test_a_machine_of_one_core_reads_in_one_process(plain, one_process, monkeypatch):
    counts = _in_workers(monkeypatch, 0)  # WORKERS is 0 on one core
    _same(read_sequence(plain), one_process)
    assert counts == {"here": 0, "workers": 0}  # the threads' pass, no batches


def test_a_worker_killed_at_its_start_leaves_its_batches_here(plain, one_process,
                                                             monkeypatch):
    counts = _in_workers(monkeypatch, 1)
    real = scan_workers._Worker.__init__

    def killed(self, *args):
        real(self, *args)
        self.proc.kill()
        self.proc.wait()

    monkeypatch.setattr(scan_workers._Worker, "__init__", killed)
    _same(read_sequence(plain), one_process)
    assert counts == {"here": 8, "workers": 0}


def test_no_worker_that_can_start_is_the_one_process_pass(plain, one_process, monkeypatch):
    counts = _in_workers(monkeypatch, 2)

    def no_interpreter(*args, **kwargs):
        raise FileNotFoundError("no python here")

    monkeypatch.setattr(scan_workers.subprocess, "Popen", no_interpreter)
    _same(read_sequence(plain), one_process)
    assert counts == {"here": 0, "workers": 0}  # the threads' pass, no batches


def test_a_damaged_chunk_in_a_worker_is_named(plain, tmp_path, monkeypatch):
    damaged = tmp_path / "damaged.h5"
    damaged.write_bytes(plain.read_bytes())
    with h5py.File(damaged) as f:
        info = f["frames"].id.get_chunk_info(990)  # the last range: a worker's first batch
    with open(damaged, "r+b") as fh:
        fh.seek(info.byte_offset + info.size // 2)
        byte = fh.read(1)
        fh.seek(info.byte_offset + info.size // 2)
        fh.write(bytes([byte[0] ^ 0x55]))
    counts = _in_workers(monkeypatch, 1)
    with pytest.raises(SequenceFileError, match="/frames: cannot be decoded.*Fletcher-32"):
        read_sequence(damaged)
    assert counts["workers"] == 0 and counts["here"] < 8  # the worker found it, not here


def test_a_prefetched_index_is_the_one_read_here(plain, one_process, monkeypatch):
    """prefetch: the worker started at once reads the chunk index, the reading pass of the
    same file takes it (equal to the index read here) and that worker, and measures what one
    process measures; no worker outlives the block."""
    from dmdbench.sequences.frame_chunks import FrameChunks

    counts = _in_workers(monkeypatch, 1)
    started, taken = _spied(monkeypatch), _index_taken(monkeypatch)
    with scan_workers.prefetch(str(plain)):
        assert len(started) == 1
        _same(read_sequence(plain), one_process)
    assert len(started) == 1 and counts["workers"] >= 1  # the prefetched one, no other
    # its batches read ahead (four ranges each) are not this pass's (one each): each range once
    assert counts["workers"] + counts["here"] == 8
    here = FrameChunks(plain)
    assert len(taken) == 1 and taken[0] is not None
    for name in ("offset", "address", "size", "mask"):
        np.testing.assert_array_equal(getattr(taken[0].index, name), getattr(here.index, name))
    assert all(p.poll() is not None for p in started)


def test_a_prefetch_of_a_file_rewritten_since_is_not_taken(plain, one_process, tmp_path,
                                                           monkeypatch):
    """A file replaced between prefetch and its reading (another inode, size or time) is read
    here, with a worker of its own; the prefetched one is ended at the block's end."""
    counts = _in_workers(monkeypatch, 1)
    copy = tmp_path / "copy.h5"
    copy.write_bytes(plain.read_bytes())
    started, taken = _spied(monkeypatch), _index_taken(monkeypatch)
    with scan_workers.prefetch(copy):
        copy.unlink()
        copy.write_bytes(plain.read_bytes())  # the same bytes, a new file
        _same(read_sequence(copy), one_process)
        assert len(started) == 2 and started[0].poll() is None  # still waiting for its taker
    assert taken == [None] and counts["workers"] >= 1
    assert all(p.poll() is not None for p in started)


def test_a_prefetch_nobody_takes_is_ended_at_once(plain, monkeypatch):
    """A block left early (a bad option, an error before the reading) ends its worker at
    once, not after the usual wait for a worker's last reply."""
    monkeypatch.setattr(scan_workers, "WORKERS", 1)
    started = _spied(monkeypatch)
    t0 = time.monotonic()
    with pytest.raises(RuntimeError, match="before the reading"):
        with scan_workers.prefetch(plain):
            raise RuntimeError("an error before the reading")
    assert len(started) == 1 and started[0].poll() is not None
    assert time.monotonic() - t0 < 3


def test_a_prefetch_starts_nothing_for_what_is_not_an_hdf5_file(tmp_path, monkeypatch):
    """A preset, a scene, a missing file, another suffix, a machine of one core: no worker."""
    monkeypatch.setattr(scan_workers, "WORKERS", 1)
    started = _spied(monkeypatch)
    text = tmp_path / "frames.txt"
    text.write_text("not a sequence")
    for spec in ("fig5", "scene.toml", tmp_path / "missing.h5", text, tmp_path):
        with scan_workers.prefetch(spec):
            pass
    monkeypatch.setattr(scan_workers, "WORKERS", 0)
    with scan_workers.prefetch(text.with_suffix(".h5")):
        pass
    assert started == []


def test_a_prefetched_file_that_is_no_sequence_file_is_reported_as_without(tmp_path,
                                                                          monkeypatch):
    """An HDF5 file without /frames: its worker cannot read an index (and says so), and the
    reading reports the file's own error; no worker is left."""
    monkeypatch.setattr(scan_workers, "PROCESS_FRAMES", 1)
    monkeypatch.setattr(scan_workers, "WORKERS", 1)
    bad = tmp_path / "no_frames.h5"
    with h5py.File(bad, "w") as f:
        f["other"] = np.zeros(3)
    started = _spied(monkeypatch)
    with scan_workers.prefetch(bad):
        worker = scan_workers._PREFETCHED[0]
        assert worker.index() is None  # what the pass would be given: read it here
        with pytest.raises(SequenceFileError, match="frames"):
            read_sequence(bad)
    assert len(started) == 1 and all(p.poll() is not None for p in started)


def test_a_prefetched_worker_that_dies_leaves_the_index_to_this_process(plain, one_process,
                                                                         monkeypatch):
    """The prefetched worker killed before it sends the index: the reading reads the index
    here and measures what one process measures."""
    _in_workers(monkeypatch, 1)
    started, taken = _spied(monkeypatch), _index_taken(monkeypatch)
    with scan_workers.prefetch(plain):
        started[0].kill()
        started[0].wait()
        _same(read_sequence(plain), one_process)
    assert taken == [None]
    assert all(p.poll() is not None for p in started)


@pytest.mark.parametrize("argv, spec", [
    (["run", "--sequence", "a.h5", "--pattern-time-us", "45"], "a.h5"),
    (["--debug", "compare", "--sequence=b.h5"], "b.h5"),
    (["run", "--sequence", "a.h5", "--sequence", "c.h5"], "c.h5"),
    (["run", "--pattern-time-us", "45"], None),
    (["run", "--sequence"], None),
])
def test_the_command_line_prefetches_the_sequence_it_names(monkeypatch, argv, spec):
    """dmdbench's main starts the prefetch of the --sequence its arguments name (the last
    one, as argparse takes it), before building its parser."""
    import contextlib

    from dmdbench import cli

    seen = []
    monkeypatch.setattr(scan_workers, "prefetch",
                        lambda given: seen.append(given) or contextlib.nullcontext())
    cli._prefetched(argv)
    assert seen == ([] if spec is None else [spec])


def test_a_prefetched_worker_reads_ahead_from_the_end(plain, one_process, monkeypatch):
    """While the command has not reached the file (here: 1.5 s after the prefetch), the
    prefetched worker reads the batches from the file's end (up to half): the pass takes
    them, does the others here and measures what one process measures, each range once."""
    monkeypatch.setattr(scan_workers, "PROCESS_FRAMES", 1)
    monkeypatch.setattr(scan_workers, "WORKERS", 1)
    here, real_ahead = scan_workers._facts, scan_workers._Worker.ahead
    done_here, read_ahead = [], []

    def slow_here(chunks, packing, batch):  # (so that the worker's reply comes first)
        done_here.append(batch)
        time.sleep(0.2)
        return here(chunks, packing, batch)

    def spy(self):
        got = real_ahead(self)
        read_ahead.append(got)
        return got

    monkeypatch.setattr(scan_workers, "_facts", slow_here)
    monkeypatch.setattr(scan_workers._Worker, "ahead", spy)
    with scan_workers.prefetch(plain):
        time.sleep(1.5)  # the command reaches the file late (a first run's dithering)
        _same(read_sequence(plain), one_process)
    (ahead,) = read_ahead
    assert [(first, batch) for first, batch, _ in ahead] == [
        (4, [(512, 640), (640, 768), (768, 896), (896, 1000)])]
    assert done_here == [[(0, 128), (128, 256), (256, 384), (384, 512)]]


def test_the_read_ahead_stops_when_the_job_comes(plain):
    """_read_ahead reads batches from the end until its job has come (checked before each
    batch), at most half of them: none when the job is there already, every one of the
    later half when it never comes; their facts are the pass's."""
    import threading

    from dmdbench.sequences.frame_chunks import FrameChunks

    chunks = FrameChunks(plain)
    came = threading.Event()
    came.set()
    assert scan_workers._read_ahead(chunks, str(plain), came) == []
    never = threading.Event()
    got = scan_workers._read_ahead(chunks, str(plain), never)
    assert [(first, batch) for first, batch, _, _ in got] == [
        (4, [(512, 640), (640, 768), (768, 896), (896, 1000)])]
    want = scan_workers._facts(chunks, "alp_binary_topdown", got[0][1])
    for a, b in zip(got[0][3], want, strict=True):
        np.testing.assert_array_equal(a.bbox, b.bbox)
        np.testing.assert_array_equal(a.sums, b.sums)

    class Later(threading.Event):  # the job comes while the first batch is read
        def __init__(self):
            super().__init__()
            self.asked = 0

        def is_set(self):
            self.asked += 1
            return self.asked > 1

    monkey = scan_workers.BATCH_RANGES
    try:
        scan_workers.BATCH_RANGES = 1  # eight batches, the later four read ahead at most
        later = Later()
        got = scan_workers._read_ahead(chunks, str(plain), later)
        assert [first for first, *_ in got] == [7] and later.asked == 2
        assert len(scan_workers._read_ahead(chunks, str(plain), threading.Event())) == 4
    finally:
        scan_workers.BATCH_RANGES = monkey
    chunks.close()


@pytest.fixture(scope="module")
def long_plain(tmp_path_factory):
    """(path, sequence): 6 000 one-frame gzip chunks, an index longer than a pipe holds."""
    seq = render(parse_scene(SCENE.replace("frames = 1000", "frames = 6000"), "c.toml"))
    path = write_plain(tmp_path_factory.mktemp("long") / "long.h5", seq.frames, seq.packing,
                       seq.frame_period_ns, chunks=(1, *seq.frames.shape[1:]),
                       compression="gzip")
    return path, seq


def test_a_long_index_does_not_hold_the_read_ahead(long_plain, monkeypatch):
    """A prefetched worker sends the chunk index (here 6 000 chunks: more than a pipe holds)
    on a thread of its own, so it reads ahead while the command has not yet read the index:
    by the time the command reaches the file, every batch of the later half is read."""
    path, seq = long_plain
    monkeypatch.setattr(scan_workers, "PROCESS_FRAMES", 1)
    monkeypatch.setattr(scan_workers, "WORKERS", 1)
    real_ahead, read_ahead = scan_workers._Worker.ahead, []
    monkeypatch.setattr(scan_workers._Worker, "ahead",
                        lambda self: read_ahead.append(real_ahead(self)) or read_ahead[-1])
    with scan_workers.prefetch(path):
        time.sleep(2.0)  # the command's imports (and a first run's dithering)
        got = read_sequence(path)
    np.testing.assert_array_equal(got.bbox, seq.bbox)
    (ahead,) = read_ahead
    # 47 ranges of 128 frames, 12 batches of four: the later 6 read ahead, the last first
    assert [first for first, _, _ in ahead] == [44, 40, 36, 32, 28, 24]


def test_a_worker_whose_index_nobody_reads_ends_with_its_input(long_plain):
    """A prefetched worker whose command ends before reading the index (its input closed,
    the index still in the pipe) ends at once, not when it is killed."""
    path, _ = long_plain
    worker = scan_workers._Worker()
    worker.read_index(path)
    time.sleep(1.5)  # started, the index read and waiting in the pipe, reading ahead
    worker.end_input()
    assert worker.proc.wait(timeout=5) == 0
    worker.close(wait=0)
