"""The controller's explicit state machine: states, fault causes, the legal transitions.

    IDLE → CONFIGURED → ARMED → RUNNING → DRAINING → IDLE
    any state → FAULT (with its cause);  FAULT → IDLE (reset);  CONFIGURED/ARMED/RUNNING → IDLE
    (abort);  CONFIGURED → CONFIGURED (configure again)

Every transition is logged with an integer-ns timestamp from the injected clock, so a test (or a
post-mortem) sees exactly what happened and when; an illegal transition raises and changes
nothing.
"""

from __future__ import annotations

import enum
import logging
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("dmdbench.firmware")


class State(enum.Enum):
    IDLE = "IDLE"
    CONFIGURED = "CONFIGURED"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    DRAINING = "DRAINING"
    FAULT = "FAULT"


class FaultCause(enum.Enum):
    """Why the controller went to FAULT (the value is what ``SYST:ERR?`` and run files show)."""

    DEVICE_ERROR = "device error"
    DEVICE_TIMEOUT = "device timeout"
    PATTERN_CRC = "pattern CRC mismatch"
    READBACK_MISMATCH = "read-back mismatch"
    RING_OVERFLOW = "ring buffer overflow"
    CLOCK_MISMATCH = "pattern clock mismatch"
    WRITER_ERROR = "run file error"
    HOST_ERROR = "host error"
    INTERRUPTED = "interrupted"


LEGAL: dict[State, frozenset[State]] = {
    State.IDLE: frozenset({State.CONFIGURED, State.FAULT}),
    State.CONFIGURED: frozenset({State.CONFIGURED, State.ARMED, State.IDLE, State.FAULT}),
    State.ARMED: frozenset({State.RUNNING, State.IDLE, State.FAULT}),
    State.RUNNING: frozenset({State.DRAINING, State.IDLE, State.FAULT}),
    State.DRAINING: frozenset({State.IDLE, State.FAULT}),
    State.FAULT: frozenset({State.IDLE}),
}


class IllegalTransition(RuntimeError):
    """A transition the table does not allow, or a command the current state does not allow
    (``wanted`` None): names the states."""

    def __init__(self, current: State, wanted: State | None, why: str = ""):
        self.current, self.wanted = current, wanted
        if wanted is None:  # a command refused in this state
            super().__init__(f"{why}, not {current.value}")
        else:
            super().__init__(f"cannot go from {current.value} to {wanted.value}"
                             + (f" ({why})" if why else ""))


@dataclass(frozen=True)
class Fault:
    cause: FaultCause
    detail: str
    t_ns: int

    def __str__(self) -> str:
        return f"{self.cause.value}: {self.detail}"


class ControllerFault(RuntimeError):
    """Raised by a controller command that put the controller in FAULT."""

    def __init__(self, fault: Fault):
        self.fault = fault
        super().__init__(f"FAULT {fault}")


@dataclass(frozen=True)
class Transition:
    t_ns: int
    source: State
    target: State
    reason: str


class StateMachine:
    """Current state, the fault (in FAULT), and the transition log."""

    def __init__(self, clock: Callable[[], int]):
        self._clock = clock
        self.state = State.IDLE
        self.fault: Fault | None = None
        self.log: list[Transition] = []

    def go(self, target: State, reason: str = "") -> None:
        """Move to ``target``; raises IllegalTransition (and stays put) if not allowed."""
        if target not in LEGAL[self.state]:
            raise IllegalTransition(self.state, target, reason)
        t_ns = int(self._clock())
        self.log.append(Transition(t_ns, self.state, target, reason))
        log.debug("%d ns: %s -> %s %s", t_ns, self.state.value, target.value, reason)
        if target is not State.FAULT:
            self.fault = None
        self.state = target

    def fail(self, cause: FaultCause, detail: str) -> Fault:
        """Go to FAULT with its cause (from any state but FAULT, where the first fault stays)."""
        if self.state is State.FAULT:
            return self.fault
        fault = Fault(cause, detail, int(self._clock()))
        self.go(State.FAULT, str(fault))
        self.fault = fault
        return fault

    def require(self, *states: State, command: str) -> None:
        """Raise IllegalTransition unless the current state is one of ``states``."""
        if self.state not in states:
            wanted = " or ".join(s.value for s in states)
            hint = "; reset first" if self.state is State.FAULT else ""
            raise IllegalTransition(self.state, None, f"{command} needs state {wanted}{hint}")
