"""Virtual instruments: the emulated projector, pattern DMD and detector on serial links.

    with serve("pty") as bench:                  # or serve("tcp", 5000): ports 5000-5002
        hw = open_hardware(bench.hardware_spec)  # the serial drivers, over real ptys

The three instruments share one EmulatedWorld (the same classes as ``emulated://``), each
wrapped in a protocol Endpoint (the reference implementation of docs/protocol.md) on its own
link. From the command line (``dmdbench serve``, dmdbench/cli/serve.py, which calls
``serve_forever``)::

    $ dmdbench serve --pty
    projector serial:///dev/pts/5
    pattern_dmd serial:///dev/pts/6
    detector serial:///dev/pts/7
    --hardware projector=/dev/pts/5,pattern_dmd=/dev/pts/6,detector=/dev/pts/7

and it runs until SIGINT or SIGTERM (exit status 0). ``--config paper --seed 3`` makes the
instruments answer with that bench config's physics (bench.config), the same numbers as
``emulated://?config=paper&seed=3`` and as the direct ``EmulatedBench(config=...)`` path.
"""

from __future__ import annotations

import sys
import threading
from typing import TYPE_CHECKING

from dmdbench.bench.serve.endpoint import Endpoint
from dmdbench.bench.serve.links import PtyLink, TcpLink

if TYPE_CHECKING:  # the emulated devices bring the whole bench: imported when serving, not
    from dmdbench.bench.instruments.world import EmulatedWorld  # for ``dmdbench --help``

__all__ = ["Endpoint", "VirtualBench", "serve", "serve_forever"]


class VirtualBench:
    """Three virtual instruments over ``kind`` links ("pty" or "tcp"). For "tcp", ``port`` is
    the projector's port (pattern DMD port + 1, detector port + 2); None or 0 picks free
    ports. ``world`` defaults to EmulatedWorld(backend=backend, seed=seed, config=config), the
    bench config (bench.config: preset name, TOML path or BenchConfig; None: ideal) being the
    physics the instruments answer with."""

    def __init__(self, kind: str = "pty", port: int | None = None, *,
                 world: EmulatedWorld | None = None, backend: str = "opencl", seed: int = 0,
                 config=None):
        if kind not in ("pty", "tcp"):
            raise ValueError(f"kind must be 'pty' or 'tcp', got {kind!r}")
        if world is not None and config is not None:
            raise ValueError("VirtualBench: give a world or a config, not both")
        from dmdbench.bench.instruments.world import EmulatedWorld

        self.kind, self.port = kind, port
        self.world = world if world is not None else EmulatedWorld(backend=backend, seed=seed,
                                                                   config=config)
        self.lock = threading.RLock()
        self.world.lock = self.lock  # released while a run is computed (one request never
        self.links: dict = {}         # holds the other instruments)

    def start(self) -> VirtualBench:
        from dmdbench.bench.instruments.emulated import emulated_devices

        try:
            for i, device in enumerate(emulated_devices(self.world)):
                endpoint = Endpoint(device, self.lock)
                if self.kind == "pty":
                    link = PtyLink(endpoint)
                else:
                    link = TcpLink(endpoint, self.port + i if self.port else 0)
                self.links[device.kind] = link
        except BaseException:
            self.stop()
            raise
        for link in self.links.values():
            link.start()
        return self

    def stop(self) -> None:
        for link in self.links.values():
            link.stop()
        self.links = {}

    @property
    def urls(self) -> dict[str, str]:
        """{kind: URL} as printed (serial:///dev/pts/N or socket://127.0.0.1:PORT)."""
        return {kind: link.url for kind, link in self.links.items()}

    @property
    def hardware_spec(self) -> str:
        """The value for ``--hardware`` / ``open_hardware``."""
        return ",".join(f"{kind}={link.spec_url}" for kind, link in self.links.items())

    def lines(self) -> list[str]:
        """What ``serve_forever`` prints: one line per instrument, then ``--hardware ...``."""
        return [f"{kind} {url}" for kind, url in self.urls.items()] + [
            f"--hardware {self.hardware_spec}"]

    def __enter__(self) -> VirtualBench:
        return self if self.links else self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def serve(kind: str = "pty", port: int | None = None, **options) -> VirtualBench:
    """Start the virtual instruments (see VirtualBench) and return them, running."""
    return VirtualBench(kind, port, **options).start()


def serve_forever(kind: str = "pty", port: int | None = None, *, stop_event=None, out=None,
                  **options) -> int:
    """Serve, print the lines to ``out`` (stdout), flush, and run until ``stop_event``."""
    out = out if out is not None else sys.stdout
    stop_event = stop_event if stop_event is not None else threading.Event()
    bench = serve(kind, port, **options)
    try:
        print("\n".join(bench.lines()), file=out, flush=True)
        while not stop_event.wait(0.5):
            pass
    finally:
        bench.stop()
    return 0
