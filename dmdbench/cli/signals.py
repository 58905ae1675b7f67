"""What ``serve`` and ``console`` share: run until SIGINT or SIGTERM, then exit with status 0."""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def until_signalled() -> Iterator[threading.Event]:
    """An Event that SIGINT and SIGTERM set while the block runs (the previous handlers come
    back after it). Off the main thread, where Python takes no signal handlers, the Event is
    only set by whoever holds it."""
    stop = threading.Event()
    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
