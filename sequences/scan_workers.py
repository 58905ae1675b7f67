"""A long sequence file's reading pass shared with worker processes.

The pass (sequence_file.scan_frames: inflate each chunk, find its lit words, sum them) is
Python and numpy calls a few microseconds each, so on threads it holds the interpreter's lock
most of the time: two threads ran it in 2.7 s where one took 3.0 s (66 600 one-frame gzip
chunks). A worker process has its own interpreter. ``scan_in_processes`` starts up to
``WORKERS`` of them (``python -m dmdbench.sequences.scan_workers``, so nothing of the caller's
own script runs again in them), sends each the file's chunk index once, and hands out batches
of ranges: the workers take batches from the end of the file, this process from the start,
until none is left (work is shared however fast each side runs, and the workers' start-up
overlaps this process's own work). A batch comes back as the ChunkFacts of its ranges,
pickled. A worker that cannot start or stops early costs nothing but time: its batches are
done here. A damaged chunk in a worker is reported as it would be here (ChunkDecodeError).

``prefetch(path)`` starts one worker sooner, on a command's first line: it reads the file's
chunk index (a fifth of a second for 66 600 chunks) while this process imports the bench and
checks the options (and on a first run dithers the patterns), sends it on a thread (megabytes:
the pipe holds them until this process reads them) and reads batches from the file's end until
the pass sends its job; the reading pass of that same unchanged file takes the index, those
batches and the worker.
"""

from __future__ import annotations

import os
import pickle
import queue
import subprocess
import sys
import threading
from collections import deque
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dmdbench.sequences.frame_chunks import FrameChunks

# (measure and frame_chunks, numpy and h5py, are imported where they are used: prefetch
# starts its worker before the command has imported anything heavy)

WORKERS = max(0, min(7, (os.cpu_count() or 1) - 1))
"""Worker processes beside this one (one per further core, at most 7)."""
PROCESS_FRAMES = 16_384
"""Frames from which a reading pass is shared with worker processes (a shorter file is read
in well under a second: starting a process would cost more than it saves)."""
BATCH_RANGES = 4
"""Ranges (of STREAM_CHUNK_FRAMES frames) handed out at once."""


def _root() -> str:
    """The folder the dmdbench package was imported from (put first on the workers' path,
    so that they run this same code: a checkout, an install, a staged copy)."""
    top = sys.modules[__name__.split(".")[0]]  # imported already: this module is inside it
    return str(Path(top.__file__).resolve().parent.parent)


class _Worker:
    """One worker process (started at once: its interpreter and imports take a few tenths
    of a second, while this process reads the file's chunk index) and what it is to read."""

    def __init__(self):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            [_root()] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]))
        self.proc = subprocess.Popen([sys.executable, "-m", "dmdbench.sequences.scan_workers"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, env=env)
        self.job: tuple | None = None  # (chunks, packing), sent with the first batch
        self.reading: tuple | None = None  # the file whose index it reads (prefetch)

    def read_index(self, path: Path) -> None:
        """Ask for ``path``'s chunk index now (the worker reads it while this process goes
        on; ``index`` takes it)."""
        self.reading = _identity(path)
        pickle.dump(("read", str(path)), self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self.proc.stdin.flush()

    def index(self) -> FrameChunks | None:
        """The FrameChunks the worker read (read_index); None when it could not (it has
        stopped then)."""
        try:
            kind, value = pickle.load(self.proc.stdout)
        except (OSError, EOFError, pickle.UnpicklingError):
            return None
        return value if kind == "chunks" else None


    def ask(self, batch: list) -> list | None:
        """The ChunkFacts of ``batch``'s ranges; None when the worker has stopped."""
        try:
            if self.job is not None:  # (written here: the pipe waits for the worker's start)
                pickle.dump(self.job, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                self.job = None
            pickle.dump(batch, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.proc.stdin.flush()
            kind, value = pickle.load(self.proc.stdout)
        except (OSError, EOFError, pickle.UnpicklingError):
            return None
        if kind == "error":
            from dmdbench.sequences.frame_chunks import ChunkDecodeError

            raise ChunkDecodeError(value)
        return value

    def ahead(self) -> list | None:
        """A prefetched worker's batches read ahead (``_read_ahead``) of the packing in its
        job, as (first range, its ranges, ChunkFacts list), the job sent first; [] for a
        worker that was not prefetched; None when it has stopped."""
        if self.reading is None:
            return []
        try:
            pickle.dump(self.job, self.proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
            self.job = None
            self.proc.stdin.flush()
            kind, value = pickle.load(self.proc.stdout)
        except (OSError, EOFError, pickle.UnpicklingError):
            return None
        return value if kind == "ahead" else None

    def end_input(self) -> None:
        """No more batches: the worker ends after the one in hand."""
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def close(self, wait: float = 5) -> None:
        """Ended: at the end of its input, or killed after ``wait`` s (0: at once, for one
        whose work nobody will read)."""
        self.end_input()
        try:
            self.proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()


def _facts(chunks: FrameChunks, packing: str, batch: list) -> list:
    from dmdbench.sequences import measure

    return [measure.facts_of(chunks.lit_words(k0, k1), packing, crops=True)
            for k0, k1 in batch]


def _identity(path: Path) -> tuple:
    """What tells a file apart from a later one at its path (rewritten, replaced)."""
    st = Path(path).stat()
    return str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns


_PREFETCHED: list[_Worker] = []
"""Workers reading a file's chunk index since ``prefetch``, not yet taken by start_workers."""


@contextmanager
def prefetch(spec):
    """Within the block, a long sequence file's reading pass starts sooner: where ``spec``
    names an HDF5 file (.h5, .hdf5) and a worker can run, one worker starts now and reads its
    chunk index, for the first start_workers(path=) of that same unchanged file in the block
    (a file shorter than PROCESS_FRAMES takes none); at the block's end a worker nobody took
    is ended. Anything else (a preset, a scene, a missing file) starts nothing; a file that
    is not a sequence file is reported by its reading, as without."""
    worker = None
    path = Path(str(spec))
    if WORKERS and path.suffix.lower() in (".h5", ".hdf5") and path.is_file():
        try:
            worker = _Worker()
            worker.read_index(path)
            _PREFETCHED.append(worker)
        except OSError:  # no worker: read as without
            worker = None
    try:
        yield
    finally:
        if worker is not None and worker in _PREFETCHED:
            _PREFETCHED.remove(worker)
            worker.close(wait=0)


def start_workers(count: int | None = None, path: Path | None = None) -> list:
    """Up to ``count`` (WORKERS when None) worker processes, started now, for
    scan_in_processes; fewer when an interpreter cannot be started (a frozen application).
    With ``path``, the first is the one ``prefetch`` started for that unchanged file (its
    index then comes from it: ``index_from``)."""
    started = []
    if path is not None:
        identity = _identity(path)
        for worker in list(_PREFETCHED):
            if worker.reading == identity:
                _PREFETCHED.remove(worker)
                started.append(worker)
                break
    for _ in range((WORKERS if count is None else count) - len(started)):
        try:
            started.append(_Worker())
        except OSError:
            break
    return started


def index_from(started: list) -> FrameChunks | None:
    """The FrameChunks a prefetched worker among ``started`` read (None: there is none, or it
    could not read it; it is then ended and left out of ``started``)."""
    for worker in started:
        if worker.reading is not None:
            chunks = worker.index()
            if chunks is None:
                started.remove(worker)
                worker.close(wait=0)
            return chunks
    return None


def stop_workers(started: list) -> None:
    """Stop workers from start_workers (each ends at the end of its input)."""
    for w in started:
        w.close()


def scan_in_processes(chunks: FrameChunks, packing: str, ranges: list, take,
                      started: list) -> None:
    """``take(i, facts)``, in this thread, with the ChunkFacts of each range i of
    ``ranges`` ((k0, k1) pairs), in no set order, each computed here or in one of the
    workers ``started`` (start_workers); they are stopped on return."""
    batches = deque((i, ranges[i:i + BATCH_RANGES]) for i in range(0, len(ranges),
                                                                   BATCH_RANGES))
    done: queue.Queue = queue.Queue()
    lock = threading.Lock()
    failures: list[BaseException] = []

    def next_batch(end: str):
        with lock:
            if not batches or failures:
                return None
            return batches.pop() if end == "back" else batches.popleft()

    def serve(worker: _Worker) -> None:
        try:
            ahead = worker.ahead()
            if ahead is None:  # stopped
                return
            for first, batch, facts in ahead:  # taken where that batch is still to be done
                with lock:
                    taken = (first, batch) in batches
                    if taken:
                        batches.remove((first, batch))
                if taken:
                    done.put((first, facts))
            while (item := next_batch("back")) is not None:
                facts = worker.ask(item[1])
                if facts is None:  # stopped: its batch goes back, this process does it
                    with lock:
                        batches.append(item)
                    return
                done.put((item[0], facts))
        except BaseException as exc:  # a damaged chunk: raised in the caller's thread
            failures.append(exc)

    def hand_over() -> None:
        while True:
            try:
                first, facts = done.get_nowait()
            except queue.Empty:
                return
            for j, f in enumerate(facts):
                take(first + j, f)

    threads: list = []
    try:
        for w in started:  # (one that read the index itself has it)
            w.job = (None if w.reading is not None else chunks, packing)
        threads = [threading.Thread(target=serve, args=(w,), daemon=True) for w in started]
        for t in threads:
            t.start()
        while True:
            while (item := next_batch("front")) is not None:
                done.put((item[0], _facts(chunks, packing, item[1])))
                hand_over()
            for t in threads:
                t.join()
            if failures:
                raise failures[0]
            if not batches:  # else a stopped worker's batch is left: done here
                break
        hand_over()
    finally:
        with lock:
            batches.clear()  # the feeding threads stop after the batch in hand
        for w in started:
            w.end_input()
        for t in threads:
            t.join(timeout=60)  # its reply read (a worker stuck past that is killed)
        stop_workers(started)


def _read_ahead(chunks: FrameChunks, path: str, until: threading.Event) -> list:
    """A prefetched worker's work while it waits for its job: the batches scan_in_processes
    hands out from the file's end (the ranges of STREAM_CHUNK_FRAMES, BATCH_RANGES a batch),
    until ``until`` is set (the job has come: the command reached the file) and at most half
    of them, read with the packing the file names, as (first range, its ranges, packing,
    ChunkFacts list); none where that is not a packing, and none from a damaged chunk on
    (the pass meets it again and reports it)."""
    import h5py
    from dmdbench.contracts.limits import PACKINGS, STREAM_CHUNK_FRAMES
    from dmdbench.sequences.frame_chunks import aligned_ranges

    try:
        with h5py.File(path, "r") as f:
            packing = f["frames"].attrs.get("packing")
    except (OSError, KeyError):
        return []
    packing = packing.decode() if isinstance(packing, bytes) else str(packing)
    if packing not in PACKINGS:  # the reading refuses the file: nothing to read ahead
        return []
    ranges = aligned_ranges(chunks.shape[0], STREAM_CHUNK_FRAMES, chunks.frames_per_chunk)
    firsts = list(range(0, len(ranges), BATCH_RANGES))
    out = []
    for first in reversed(firsts[len(firsts) - len(firsts) // 2:]):
        if until.is_set():
            break
        batch = ranges[first:first + BATCH_RANGES]
        try:
            out.append((first, batch, packing, _facts(chunks, packing, batch)))
        except (OSError, ValueError):
            break
    return out


def _send(stdout, message) -> None:
    """``message`` pickled to ``stdout`` and flushed (a pipe nobody reads any more: dropped,
    the worker's next write ends it)."""
    try:
        pickle.dump(message, stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()
    except OSError:
        pass


def _job_when_it_comes(stdin) -> tuple[threading.Event, list]:
    """(set when it has come, [the job or None at the end of the input]): the next message
    of ``stdin``, read on a thread of its own (blocked in the read, it holds no lock)."""
    came, job = threading.Event(), []

    def read() -> None:
        try:
            job.append(pickle.load(stdin))
        except (EOFError, OSError, pickle.UnpicklingError):
            job.append(None)
        came.set()

    threading.Thread(target=read, daemon=True, name="job").start()
    return came, job


def main() -> int:
    """A worker: the FrameChunks and packing (or, from prefetch, ("read", path): the index is
    read here and sent back, then (None, packing)), then batches of ranges until the input
    ends; for each, ("facts", [ChunkFacts, ...]) or ("error", message) back."""
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    try:
        message = pickle.load(stdin)
        if isinstance(message[0], str):  # ("read", path) from prefetch: the index first
            from dmdbench.sequences.frame_chunks import FrameChunks

            try:
                chunks = FrameChunks(message[1])
            except Exception as exc:  # not a sequence file: its reading there says so
                pickle.dump(("error", str(exc)), stdout, protocol=pickle.HIGHEST_PROTOCOL)
                stdout.flush()
                return 1
            # sent on a thread: the index (megabytes) fills the pipe until the command
            # reaches the file and reads it, and meanwhile this one reads ahead
            sent = threading.Thread(target=_send, args=(stdout, ("chunks", chunks)),
                                    daemon=True, name="index")
            sent.start()
            came, job = _job_when_it_comes(stdin)
            ahead = _read_ahead(chunks, message[1], came)
            came.wait()
            if job[0] is None:  # the input ended: nobody took this worker (nor its index)
                return 0
            sent.join()  # (read by then: the job comes after the index)
            _, packing = job[0]  # (None, packing): the index is this one's
            pickle.dump(("ahead", [(first, batch, facts) for first, batch, of, facts in ahead
                                   if of == packing]), stdout, protocol=pickle.HIGHEST_PROTOCOL)
            stdout.flush()
        else:
            chunks, packing = message
    except EOFError:
        return 0
    while True:
        try:
            batch = pickle.load(stdin)
        except EOFError:
            return 0
        try:
            reply = ("facts", _facts(chunks, packing, batch))
        except (OSError, ValueError) as exc:
            reply = ("error", str(exc))
        pickle.dump(reply, stdout, protocol=pickle.HIGHEST_PROTOCOL)
        stdout.flush()
        if reply[0] == "error":
            return 1


if __name__ == "__main__":
    status = main()
    sys.stdout.flush()
    # no interpreter teardown (its modules' 20-30 ms, which the reading pass waits for): a
    # worker writes no file, and its replies are flushed
    os._exit(status)
