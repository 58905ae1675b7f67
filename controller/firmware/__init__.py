"""Firmware-style controller: state machine, integer-ns schedule, ring buffers, segmentation
by DMD 2's trigger markers, S1 alignment and resync, block-wise DSP and run-file output."""

from dmdbench.controller.firmware.controller import (
    Controller,
    RunConfig,
    RunReport,
)
from dmdbench.controller.firmware.pipeline import BlockOutput
from dmdbench.controller.firmware.ring import RingBuffer, RingOverflow
from dmdbench.controller.firmware.schedule import SlotSchedule
from dmdbench.controller.firmware.states import (
    LEGAL,
    ControllerFault,
    Fault,
    FaultCause,
    IllegalTransition,
    State,
    Transition,
)
from dmdbench.controller.firmware.triples import AlignStats, TripleAssembler

__all__ = [
    "LEGAL",
    "AlignStats",
    "BlockOutput",
    "Controller",
    "ControllerFault",
    "Fault",
    "FaultCause",
    "IllegalTransition",
    "RingBuffer",
    "RingOverflow",
    "RunConfig",
    "RunReport",
    "SlotSchedule",
    "State",
    "Transition",
    "TripleAssembler",
]
