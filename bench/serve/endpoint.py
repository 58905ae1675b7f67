"""The protocol server of one instrument: bytes in, reply bytes out (no I/O, no threads).

``Endpoint(device)`` wraps an emulated device (bench/instruments/emulated.py) in the shared
SCPI server (contracts.protocol.server: message assembly, silent commands, answered queries,
the error queue and the IEEE 488.2 status model) with the instrument's command handlers
(bench/serve/handlers.py); it is the reference implementation of docs/protocol.md. Commands
run on the device under the bench's lock. A device's HardwareError is queued as -221, a
ValueError or TypeError -222; a device that raises DeviceTimeout (an injected stall) gets its
whole message abandoned: no reply at all.
"""

from __future__ import annotations

import functools
import threading

from dmdbench.bench.serve.handlers import COMMON, HANDLERS
from dmdbench.contracts.ports import HardwareError
from dmdbench.contracts.protocol.client import DeviceTimeout
from dmdbench.contracts.protocol.server import Server


class Endpoint(Server):
    """One instrument's side of a link. ``lock`` is shared by the instruments of one world."""

    def __init__(self, device, lock=None):
        self.device = device
        handlers = {name: functools.partial(handler, self)
                    for name, handler in {**COMMON, **HANDLERS[device.kind]}.items()}
        super().__init__(handlers, kind=device.kind,
                         lock=lock if lock is not None else threading.RLock(),
                         refusals=((HardwareError, -221), ((ValueError, TypeError), -222)),
                         silent=(DeviceTimeout,))
