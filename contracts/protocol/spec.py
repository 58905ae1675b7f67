"""The dmdbench instrument protocol, written down as data (docs/protocol.md is the prose).

Every line the host sends is one command and gets exactly one reply: a query (``...?``) answers
its value (one line, or one binary block), a command answers ``OK``; either may answer
``ERR <code>,"<message>"`` instead, and the error also goes on the SCPI error queue
(``SYST:ERR?``). Answering every command makes a dead link a timeout, never a silent loss.

``idempotent`` marks the queries a host may repeat after a timeout or a CRC error: asking twice
changes nothing on the device. Commands (no ``?``) are never repeated.
"""

from __future__ import annotations

from dataclasses import dataclass

from contracts.limits import MAX_BLOCK_BYTES as MAX_BLOCK_BYTES  # the protocol's limits
from contracts.limits import MAX_FETCH_SAMPLES as MAX_FETCH_SAMPLES
from contracts.limits import MAX_LINE_BYTES as MAX_LINE_BYTES

PROTOCOL_VERSION = 1
KINDS = ("projector", "pattern_dmd", "detector")
ALL = KINDS

ERROR_QUEUE_LENGTH = 16

ERRORS = {
    0: "No error",
    -102: "Syntax error",
    -104: "Data type error",
    -108: "Parameter not allowed",
    -109: "Missing parameter",
    -113: "Undefined header",
    -160: "Block data error",
    -161: "Invalid block data",
    -200: "Execution error",
    -221: "Settings conflict",
    -222: "Data out of range",
    -223: "Too much data",
    -240: "Hardware error",
    -350: "Queue overflow",
    -363: "Input buffer overrun",
}
"""SCPI-99 error codes the instruments use, with their standard texts."""


@dataclass(frozen=True)
class CommandSpec:
    """One command: ``name`` as sent (``CONF:TIM?``), the instruments that know it, its
    parameters and reply in the notation of docs/protocol.md, and whether repeating is safe."""

    name: str
    kinds: tuple[str, ...]
    params: str
    reply: str
    idempotent: bool
    summary: str

    @property
    def query(self) -> bool:
        return self.name.endswith("?")


_S = CommandSpec
COMMANDS: tuple[CommandSpec, ...] = (
    _S("*IDN?", ALL, "", "dmdbench,<kind>-emulator,<serial>,<firmware>;protocol=1", True,
       "identify: manufacturer, model (starts with the instrument kind), serial, firmware"),
    _S("*RST", ALL, "", "OK", False,
       "stop and return to the power-on state: nothing loaded, default timing/config"),
    _S("*CLS", ALL, "", "OK", False, "clear the error queue"),
    _S("SYST:ERR?", ALL, "", '<code>,"<message>"', False,
       'pop the oldest error; 0,"No error" when the queue is empty'),
    _S("STAT?", ALL, "", "idle|loaded|armed|running|done|error: <why>", True, "device state"),
    _S("PROT:VERS?", ALL, "", "1", True, "protocol version"),
    _S("SEQ:CLEAR", ("projector",), "", "OK", False, "forget every frame"),
    _S("SEQ:FRAME", ("projector",),
       "<k>,<r0>,<c0>,<rows>,<cols>,<packing>,<block>", "OK", False,
       "frame k is dark except the box [r0, r0+rows) x [c0, c0+cols), whose stored bytes are "
       "the block; the sequence grows to k+1 frames"),
    _S("SEQ:COUNT?", ("projector",), "", "<frames>", True, "number of frames loaded"),
    _S("SEQ:CRC?", ("projector",), "", "<crc32 of all frames, 8 hex>", True,
       "CRC-32 of the (F, 768, W) frame bytes as stored"),
    _S("CONF:TIM", ("projector",), "<frame_period_ns>,<phase_ns>,<loop 0|1>", "OK", False,
       "frame clock: frame k starts at phase_ns + k*frame_period_ns after INIT"),
    _S("CONF:TIM?", ("projector",), "", "<frame_period_ns>,<phase_ns>,<loop 0|1>", True,
       "read back the frame clock"),
    _S("PAT:LOAD", ("pattern_dmd",), "<block>", "OK", False,
       "replace the pattern set: P x 768 x 128 bytes, ALP_DATA_BINARY_TOPDOWN"),
    _S("PAT:COUNT?", ("pattern_dmd",), "", "<P>", True, "number of patterns loaded"),
    _S("PAT:CRC?", ("pattern_dmd",), "", "<crc32 of the packed patterns, 8 hex>", True,
       "CRC-32 of the pattern bytes as received"),
    _S("CONF:TIM", ("pattern_dmd",), "<pattern_period_ns>,<phase_ns>", "OK", False,
       "pattern clock: tick n starts at phase_ns + n*pattern_period_ns"),
    _S("PAT:PROG", ("pattern_dmd",), "<plane>,<units>[,<plane>,<units>...]", "OK", False,
       "display program: step j shows plane j for units ticks, repeating; one trigger out per "
       "step. PAT:LOAD resets it to each plane once for one tick (slot n shows n mod P)"),
    _S("PAT:PROG?", ("pattern_dmd",), "", "<plane>,<units>[,<plane>,<units>...]", True,
       "read back the display program"),
    _S("CONF:TIM?", ("pattern_dmd",), "", "<pattern_period_ns>,<phase_ns>", True,
       "read back the pattern clock"),
    _S("INIT", ("projector", "pattern_dmd"), "", "OK", False, "start playing"),
    _S("ABOR", ALL, "", "OK", False, "stop (the detector disarms)"),
    _S("CONF:GAIN", ("detector",), "<gain>", "OK", False, "amplifier gain (float > 0)"),
    _S("CONF:GAIN?", ("detector",), "", "<gain>", True, "read back the gain"),
    _S("CONF:SAMP", ("detector",), "<sample_period_ns>", "OK", False,
       "0: one integrated sample per pattern slot; > 0: samples of that period"),
    _S("CONF:SAMP?", ("detector",), "", "<sample_period_ns>", True, "read back the sampling"),
    _S("ARM", ("detector",), "", "OK", False,
       "start a run: samples accumulate once both DMDs play"),
    _S("FETC?", ("detector",), "<max>[,<start>]", "<block of samples>", True,
       "samples [start, start+n), n <= max; with <start> it is idempotent, and acknowledges "
       "(may free) every sample before start"),
)

_INDEX = {(kind, c.name): c for c in COMMANDS for kind in c.kinds}


def command_spec(kind: str, name: str) -> CommandSpec | None:
    """The spec of command ``name`` (``"CONF:TIM?"``) on instrument ``kind``, or None."""
    return _INDEX.get((kind, name))


def commands_of(kind: str) -> tuple[CommandSpec, ...]:
    """Every command instrument ``kind`` understands."""
    return tuple(c for c in COMMANDS if kind in c.kinds)


def error_text(code: int) -> str:
    """The standard SCPI text of an error code ("Execution error" when unknown)."""
    return ERRORS.get(code, ERRORS[-200])
