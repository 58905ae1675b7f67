"""The SCPI error queue of docs/protocol.md, one per instrument and one in the console.

Every ``ERR`` reply is also pushed here; ``SYST:ERR?`` pops the oldest entry, ``0,"No error"``
when the queue is empty; ``*CLS`` empties it. It holds ``ERROR_QUEUE_LENGTH`` entries: when it
is full the newest becomes ``-350,"Queue overflow"`` and further errors are dropped, so the
oldest (usually the cause) survive.
"""

from __future__ import annotations

from collections import deque

from dmdbench.contracts.protocol.framing import error_detail
from dmdbench.contracts.protocol.spec import ERROR_QUEUE_LENGTH, error_text


class ErrorQueue:
    """``push(code, message)``, ``pop()`` → the ``SYST:ERR?`` reply, ``clear()``."""

    def __init__(self, length: int = ERROR_QUEUE_LENGTH):
        self.length = length
        self._entries: deque[tuple[int, str]] = deque()

    def push(self, code: int, message: str) -> None:
        if len(self._entries) >= self.length:
            self._entries[-1] = (-350, error_text(-350))
            return
        self._entries.append((code, error_detail(code, message)))

    def pop(self) -> str:
        """The oldest error as ``<code>,"<text>"``, or ``0,"No error"``."""
        code, text = self._entries.popleft() if self._entries else (0, error_text(0))
        return f'{code},"{text}"'

    def clear(self) -> None:
        self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)
