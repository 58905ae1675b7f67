"""What the sweep's reliability tests share: a tiny scene and spec, an in-process Dask cluster
of one worker thread (starts in about a second; points run in this process, on the numpy
backend), a guard that turns a hang into a failure."""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path

from dmdbench.bench.config import load_config

from tests.scenes import static_disk

SCENE = static_disk(40, 10, (120.5, 131.5))
"""40 frames of a static disk: at 45 µs enough centroids for the default median of 5."""
TINY = """[sweep]
sequences = ["disk.toml"]
plane_times_us = [45]
seeds = [0, 1]
"""
"""Two points."""


def write_spec(folder: Path, body: str = TINY, name: str = "spec.toml") -> Path:
    (folder / "disk.toml").write_text(SCENE)
    path = folder / name
    path.write_text(body)
    return path


def configs_of(spec) -> dict:
    return {name: load_config(spec.resolve(name)) for name in spec.configs}


@contextlib.contextmanager
def threads_client():
    """A distributed Client on an in-process LocalCluster (one worker, one thread, TCP on
    127.0.0.1), with the scene rendered on the host as ``--backend numpy`` does."""
    from distributed import Client, LocalCluster
    from dmdbench.sequences import raster

    was = raster.use_device(False)
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                           host="127.0.0.1", dashboard_address=None)
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()
        raster.use_device(was)


@contextlib.contextmanager
def no_hang(seconds: int = 30):
    """Fail (TimeoutError) instead of hanging when the block blocks for ``seconds`` (a FIFO
    opened, a socket read): SIGALRM interrupts the blocking call in the main thread."""
    def expired(signum, frame):
        raise TimeoutError(f"blocked for more than {seconds} s")

    old = signal.signal(signal.SIGALRM, expired)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
