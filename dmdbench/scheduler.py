"""Reaching a Dask scheduler by address (``dmdbench sweep --scheduler``): the address checked
before anything connects, and the whole connect under one deadline.

distributed's own ``Client(address, timeout=...)`` bounds the TCP connect but not the reply to
its handshake (``distributed.comm.core.connect`` awaits ``comm.read()`` without a timeout), so a
listener that accepts and never answers holds it forever; a port where nothing listens is
retried until the timeout. Here:

- ``scheduler_address`` takes ``tcp://HOST:PORT`` (or ``HOST:PORT``) only: HOST an IPv4
  address, a host name or ``[IPv6]``, PORT 1–65535 in ASCII digits; other schemes (``tls://``
  needs certificates this command does not take, ``ucx://`` a library, ``inproc://`` the same
  process) are refused naming the fix.
- ``reach_scheduler`` resolves the host, connects (a refused connection fails at once), and
  asks the scheduler its identity, everything within ``timeout_s``; only then does the caller
  build its Client.
"""

from __future__ import annotations

import asyncio
import ipaddress
import re
import socket
import threading
import time

SCHEMES = ("tcp",)
"""The transports ``--scheduler`` takes: the ones this command can speak with no settings."""
_LABEL = re.compile(r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?", re.ASCII)
_PORT = re.compile(r"[0-9]{1,5}", re.ASCII)


def scheduler_address(text: str) -> str:
    """``text`` as ``tcp://HOST:PORT``, checked without connecting; ValueError naming
    ``--scheduler``, what is wrong and the fix."""
    given = str(text).strip()
    scheme, sep, rest = given.partition("://")
    if not sep:
        scheme, rest = "tcp", given
    if scheme.lower() not in SCHEMES:
        raise ValueError(f"--scheduler {given!r}: the {scheme}:// transport is not one this "
                         "command speaks (tls needs certificates, ucx a library, inproc the "
                         "same process); give tcp://HOST:PORT")
    host, port = _host_port(given, rest)
    return f"tcp://{host}:{port}"


def _host_port(given: str, rest: str) -> tuple[str, int]:
    def bad(why: str) -> ValueError:
        return ValueError(f"--scheduler {given!r}: {why}; give tcp://HOST:PORT, e.g. "
                          "tcp://127.0.0.1:8786")

    if rest.startswith("["):
        inner, closed, tail = rest[1:].partition("]")
        if not closed or not tail.startswith(":"):
            raise bad("an IPv6 address is written [ADDRESS]:PORT")
        try:
            host = f"[{ipaddress.IPv6Address(inner)}]"
        except ValueError:
            raise bad(f"{inner!r} is not an IPv6 address") from None
        port_text = tail[1:]
    else:
        host, colon, port_text = rest.rpartition(":")
        if not colon:
            raise bad("no port")
        host = _host(host, bad)
    if not _PORT.fullmatch(port_text) or not 1 <= int(port_text) <= 65535:
        raise bad(f"the port {port_text!r} is not a whole number from 1 to 65535")
    return host, int(port_text)


def _host(host: str, bad) -> str:
    """An IPv4 address or a host name (RFC 1123 labels, at most 253 characters)."""
    if not host:
        raise bad("no host")
    if re.fullmatch(r"[0-9.]+", host):
        try:
            return str(ipaddress.IPv4Address(host))
        except ValueError:
            raise bad(f"{host!r} is not an IPv4 address") from None
    name = host[:-1] if host.endswith(".") else host
    if len(name) > 253 or not all(_LABEL.fullmatch(label) for label in name.split(".")):
        why = "IPv6 addresses go in brackets, " if ":" in host else ""
        raise bad(f"{host!r} is not an IP address or host name ({why}letters, digits, '-' "
                  "and '.')")
    return host


def reach_scheduler(address: str, timeout_s: float) -> None:
    """Return once the Dask scheduler at ``address`` (``scheduler_address``'s form) has
    answered, all within ``timeout_s``; else TimeoutError (something accepts there but does not
    answer, or nothing answers the connect), ConnectionRefusedError (nothing listens: at once)
    or OSError (an unknown host; something that is not a scheduler), each one line naming
    ``--scheduler`` and the fix."""
    deadline = time.monotonic() + timeout_s
    host, port = _split(address)
    ip = _connect(_resolve(address, host, port, timeout_s), address, deadline)
    target = f"tcp://[{ip}]:{port}" if ":" in ip else f"tcp://{ip}:{port}"
    outcome = _in_thread(lambda: asyncio.run(asyncio.wait_for(
        _identity(target), max(deadline - time.monotonic(), 0.001))), deadline)
    if outcome is None or isinstance(outcome, TimeoutError):
        raise TimeoutError(f"--scheduler {address}: no Dask scheduler answered within "
                           f"{timeout_s:g} s (something accepts connections there but does "
                           "not reply); check the address, or wait longer with "
                           "--connect-timeout-s")
    if isinstance(outcome, BaseException):
        why = ("it closed the connection" if isinstance(outcome, ConnectionError | EOFError)
               or type(outcome).__name__ == "CommClosedError"
               else f"{type(outcome).__name__}: {str(outcome)[:80]}")
        raise OSError(f"--scheduler {address}: what answered is not a Dask scheduler ({why}); "
                      "check the address")


def _split(address: str) -> tuple[str, int]:
    host, _, port = address.removeprefix("tcp://").rpartition(":")
    return host.strip("[]"), int(port)


def _in_thread(work, deadline: float):
    """``work()``'s result (or the exception it raised) from a thread of its own, or None if
    it has not returned by ``deadline`` (the thread is a daemon: it never holds the process).
    A thread of its own: asyncio.run works even where the caller runs an event loop."""
    box: list = []

    def run() -> None:
        try:
            box.append(work())
        except BaseException as exc:  # handed to the caller, which raises its own
            box.append(exc)

    thread = threading.Thread(target=run, name="dmdbench-reach-scheduler", daemon=True)
    thread.start()
    thread.join(max(deadline - time.monotonic(), 0) + 0.5)  # the work has its own deadline
    return box[0] if box else None


def _resolve(address: str, host: str, port: int, timeout_s: float) -> list:
    """getaddrinfo of the host, bounded by the deadline (a resolver can stall for minutes)."""
    deadline = time.monotonic() + timeout_s
    found = _in_thread(lambda: socket.getaddrinfo(host, port, type=socket.SOCK_STREAM),
                       deadline)
    if found is None:
        raise TimeoutError(f"--scheduler {address}: the host {host} did not resolve within "
                           f"{timeout_s:g} s; check the name or give its IP address")
    if isinstance(found, BaseException):
        why = (found.strerror if isinstance(found, OSError) else None) or found
        raise OSError(f"--scheduler {address}: unknown host {host} ({why}); check the address")
    return found


def _connect(infos: list, address: str, deadline: float) -> str:
    """The IP of the first address of ``infos`` that accepts a TCP connection (closed at once),
    before the deadline; a refused connection is final (nothing listens there)."""
    last: OSError | None = None
    for family, kind, proto, _, sockaddr in infos:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        with socket.socket(family, kind, proto) as sock:
            sock.settimeout(left)
            try:
                sock.connect(sockaddr)
                return sockaddr[0]
            except OSError as exc:
                last = exc
    if isinstance(last, ConnectionRefusedError):
        raise ConnectionRefusedError(f"--scheduler {address}: connection refused (nothing "
                                     "listens there); start the scheduler (dask scheduler) or "
                                     "fix the address")
    if last is None or isinstance(last, TimeoutError):
        raise TimeoutError(f"--scheduler {address}: no answer to the connect within the "
                           "deadline; check the address, or wait longer with "
                           "--connect-timeout-s")
    raise OSError(f"--scheduler {address}: cannot connect ({last.strerror or last}); check "
                  "the address")


async def _identity(address: str) -> dict:
    """The scheduler's answer to ``identity`` over distributed's own comm (the handshake
    included): the proof that a scheduler, not just a listener, is there."""
    from distributed.comm import connect

    comm = await connect(address)
    try:
        await comm.write({"op": "identity", "reply": True})
        reply = await comm.read()
    finally:
        await comm.close()
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise OSError(f"it answered as {reply.get('type') if isinstance(reply, dict) else reply!r}"
                      ", not as a Scheduler")
    return reply
