"""The controller's firmware-style console (controller.console) on the instruments of a hardware
spec, served on a new pty or on a serial port until told to stop: ``dmdbench console``."""

from __future__ import annotations

import sys
import threading


def serve_console(hardware: str = "emulated://", port: str | None = None, *,
                  stop: threading.Event | None = None, out=None) -> int:
    """Open ``hardware``, put a ControllerConsole on ``port`` (a pyserial URL) or, when None,
    on a new pseudo-terminal, print ``console <where>`` to ``out`` (stdout) and answer until
    ``stop`` is set. Returns the exit status, 0."""
    from dmdbench.controller.console import ConsoleEndpoint, ControllerConsole
    from dmdbench.controller.console import serve as serve_port
    from dmdbench.controller.firmware import Controller
    from dmdbench.hardware import open_hardware

    out = out if out is not None else sys.stdout
    stop = stop if stop is not None else threading.Event()
    with open_hardware(hardware) as hw:
        console = ControllerConsole(Controller(hw))
        if port:
            import serial

            with serial.serial_for_url(port, timeout=0.1) as link:
                print(f"console {port}", file=out, flush=True)
                serve_port(link, console, stop)
            return 0
        from dmdbench.bench.serve.links import PtyLink

        link = PtyLink(ConsoleEndpoint(console))
        link.start()
        print(f"console {link.path}", file=out, flush=True)  # open it with pyserial, screen...
        stop.wait()
        link.stop()
    return 0
