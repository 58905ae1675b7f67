"""The links of the virtual instruments: a pty or a TCP port per instrument, one thread each.

``PtyLink``: ``m, s = os.openpty(); tty.setraw(s)`` at once (else the line discipline turns CR
into LF), the server owns the master and keeps the slave open, so a host may open and close
``os.ttyname(s)`` as often as it likes (the serial drivers open it with pyserial's
``exclusive=True``, so a second host of theirs is refused). ``TcpLink``: 127.0.0.1 only; one
host at a time: while the first is connected, a second connection is answered with one line,
``REFUSED_LINE``, and closed.

Each link thread waits in select() on its fd and a wake-up pipe; ``stop()`` wakes and joins it.
A reply the host does not read within ``SEND_TIMEOUT_S`` is dropped; a partial command followed
by ``DISCARD_AFTER_S`` of silence is discarded (the Endpoint logs it on the error queue).
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
import tty

POLL_S = 0.25
SEND_TIMEOUT_S = 2.0
DISCARD_AFTER_S = 2.0
_READ_BYTES = 1 << 16
REFUSED_LINE = "instrument in use: {kind} on 127.0.0.1:{port} serves one client at a time; " \
               "close the other connection first"


class _Link:
    """The thread, the wake-up pipe and the receive loop shared by both kinds of link."""

    def __init__(self, endpoint):
        self.endpoint = endpoint
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f"serve-{endpoint.kind}")
        self._last_rx = time.monotonic()

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop the thread and close the link; a second call does nothing."""
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        self._close()
        os.close(self._wake_r)
        os.close(self._wake_w)

    def _receive(self, data: bytes) -> bytes:
        self._last_rx = time.monotonic()
        return self.endpoint.feed(data)

    def _idle(self) -> None:
        if self.endpoint.pending() and time.monotonic() - self._last_rx > DISCARD_AFTER_S:
            self.endpoint.discard_partial()

    def _run(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError


class PtyLink(_Link):
    """One instrument on a pseudo-terminal; hosts open ``path``."""

    def __init__(self, endpoint):
        super().__init__(endpoint)
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    @property
    def url(self) -> str:
        return f"serial://{self.path}"

    @property
    def spec_url(self) -> str:
        """What to write after ``kind=`` in a ``--hardware`` spec."""
        return self.path

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self._wake_r], [], [], POLL_S)
            if self.master not in ready:
                self._idle()
                continue
            try:
                data = os.read(self.master, _READ_BYTES)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:  # EIO while no host holds the slave: keep waiting
                time.sleep(POLL_S)
                continue
            reply = self._receive(data) if data else b""
            if reply:
                self._send(reply)

    def _send(self, data: bytes) -> None:
        view, deadline = memoryview(data), time.monotonic() + SEND_TIMEOUT_S
        while view and not self._stop.is_set():
            try:
                view = view[os.write(self.master, view):]
            except (BlockingIOError, InterruptedError):
                if time.monotonic() > deadline:
                    return  # the host stopped reading: drop the reply
                select.select([], [self.master], [], 0.05)
            except OSError:
                return

    def _close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


class TcpLink(_Link):
    """One instrument on 127.0.0.1:``port`` (0: any free port; ``port`` tells which)."""

    def __init__(self, endpoint, port: int = 0, host: str = "127.0.0.1"):
        super().__init__(endpoint)
        self.host = host
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.server.bind((host, port))
            self.server.listen(1)
        except OSError:
            self.server.close()
            self._close_pipe()
            raise
        self.port = self.server.getsockname()[1]
        self.conn: socket.socket | None = None

    def _close_pipe(self) -> None:
        os.close(self._wake_r)
        os.close(self._wake_w)

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    @property
    def spec_url(self) -> str:
        return self.url

    def _run(self) -> None:
        while not self._stop.is_set():
            fds = [self.server, self._wake_r] + ([self.conn] if self.conn else [])
            ready, _, _ = select.select(fds, [], [], POLL_S)
            if self.server in ready:
                self._accept()
            if self.conn is not None and self.conn in ready:
                self._serve_conn()
            if not ready:
                self._idle()

    def _accept(self) -> None:
        conn, _ = self.server.accept()
        if self._still_connected():
            try:
                conn.settimeout(SEND_TIMEOUT_S)
                conn.sendall(REFUSED_LINE.format(kind=self.endpoint.kind, port=self.port)
                             .encode() + b"\n")
            except OSError:
                pass
            conn.close()
            return
        conn.settimeout(SEND_TIMEOUT_S)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.conn = conn
        self.endpoint.reset_stream()

    def _still_connected(self) -> bool:
        """Whether the current host is still there: what it sent is served first, so a host
        that closed just before the next one connected is seen gone."""
        while self.conn is not None:
            ready, _, _ = select.select([self.conn], [], [], 0.05)
            if not ready:
                return True
            self._serve_conn()
        return False

    def _serve_conn(self) -> None:
        try:
            data = self.conn.recv(_READ_BYTES)
        except OSError:
            data = b""
        if not data:
            self._drop_conn()
            return
        reply = self._receive(data)
        if reply:
            try:
                self.conn.sendall(reply)
            except OSError:
                self._drop_conn()

    def _drop_conn(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None

    def _close(self) -> None:
        self._drop_conn()
        self.server.close()
