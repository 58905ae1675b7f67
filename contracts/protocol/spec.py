"""The dmdbench instrument protocol, written down as data (docs/protocol.md is the prose).

SCPI-99 and IEEE 488.2 as a lab's pyvisa code expects (docs/decisions/0007-standard-scpi.md):
commands are silent, queries answer (one line, or one definite-length block with nothing after
it), and errors go on the error queue (``SYST:ERR?``) and set the event status register. A
host synchronises with ``*OPC?`` and reads ``SYST:ERR?`` after each configuring step.

``idempotent`` marks the queries a host may repeat after a timeout or a CRC error: asking twice
changes nothing on the device. Commands (no ``?``) are never repeated.

Headers are matched in short or long form, case-insensitively (``canonical``): ``SYSTem:ERRor?``,
``:syst:err:next?`` and ``SYST:ERR?`` are one query.
"""

from __future__ import annotations

from dataclasses import dataclass

from dmdbench.contracts.limits import MAX_BLOCK_BYTES as MAX_BLOCK_BYTES  # the protocol's limits
from dmdbench.contracts.limits import MAX_FETCH_SAMPLES as MAX_FETCH_SAMPLES
from dmdbench.contracts.limits import MAX_LINE_BYTES as MAX_LINE_BYTES

PROTOCOL_VERSION = 2
KINDS = ("projector", "pattern_dmd", "detector")
ALL = KINDS

ERROR_QUEUE_LENGTH = 16

ERRORS = {
    0: "No error",
    -102: "Syntax error",
    -104: "Data type error",
    -103: "Invalid separator",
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
    -410: "Query INTERRUPTED",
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
    _S("*IDN?", ALL, "", "dmdbench,<kind>-emulator,<serial>,<firmware> protocol=2", True,
       "identify: manufacturer, model (starts with the instrument kind), serial, firmware"),
    _S("*ESE", ALL, "<mask 0-255>", "", False, "event status enable register"),
    _S("*ESE?", ALL, "", "<mask>", True, "read back the event status enable register"),
    _S("*ESR?", ALL, "", "<register>", False, "read and clear the event status register"),
    _S("*OPC", ALL, "", "", False, "set the operation-complete bit of *ESR when done"),
    _S("*OPC?", ALL, "", "1", True, "1 once every command before it has completed"),
    _S("*SRE", ALL, "<mask 0-255>", "", False, "service request enable register"),
    _S("*SRE?", ALL, "", "<mask>", True, "read back the service request enable register"),
    _S("*STB?", ALL, "", "<status byte>", True,
       "status byte: bit 2 error queue not empty, bit 5 ESB, bit 6 MSS"),
    _S("*TST?", ALL, "", "0", True, "self-test: 0 passed"),
    _S("*WAI", ALL, "", "", False, "wait until every command before it has completed"),
    _S("*RST", ALL, "", "", False,
       "stop and return to the power-on state: nothing loaded, default timing/config"),
    _S("*CLS", ALL, "", "", False, "clear the error queue and the event status register"),
    _S("SYST:ERR?", ALL, "", '<code>,"<message>"', False,
       'pop the oldest error; 0,"No error" when the queue is empty (SYST:ERR:NEXT? too)'),
    _S("STAT?", ALL, "", "idle|loaded|armed|running|done|error: <why>", True, "device state"),
    _S("PROT:VERS?", ALL, "", "2", True, "protocol version"),
    _S("SEQ:CLEAR", ("projector",), "", "", False, "forget every frame"),
    _S("SEQ:FRAME", ("projector",),
       "<k>,<r0>,<c0>,<rows>,<cols>,<packing>,<block>", "", False,
       "frame k is dark except the box [r0, r0+rows) x [c0, c0+cols), whose stored bytes are "
       "the block; the sequence grows to k+1 frames"),
    _S("SEQ:COUNT?", ("projector",), "", "<frames>", True, "number of frames loaded"),
    _S("SEQ:CRC?", ("projector",), "", "<crc32 of all frames, 8 hex>", True,
       "CRC-32 of the (F, 768, W) frame bytes as stored"),
    _S("CONF:TIM", ("projector",), "<frame_period_ns>,<phase_ns>,<loop 0|1>", "", False,
       "frame clock: frame k starts at phase_ns + k*frame_period_ns after INIT"),
    _S("CONF:TIM?", ("projector",), "", "<frame_period_ns>,<phase_ns>,<loop 0|1>", True,
       "read back the frame clock"),
    _S("PAT:LOAD", ("pattern_dmd",), "<block>", "", False,
       "replace the pattern set: P x 768 x 128 bytes, ALP_DATA_BINARY_TOPDOWN"),
    _S("PAT:COUNT?", ("pattern_dmd",), "", "<P>", True, "number of patterns loaded"),
    _S("PAT:CRC?", ("pattern_dmd",), "", "<crc32 of the packed patterns, 8 hex>", True,
       "CRC-32 of the pattern bytes as received"),
    _S("CONF:TIM", ("pattern_dmd",), "<pattern_period_ns>,<phase_ns>", "", False,
       "pattern clock: tick n starts at phase_ns + n*pattern_period_ns"),
    _S("PAT:PROG", ("pattern_dmd",), "<plane>,<units>[,<plane>,<units>...]", "", False,
       "display program: step j shows plane j for units ticks, repeating; one trigger out per "
       "step. PAT:LOAD resets it to each plane once for one tick (slot n shows n mod P)"),
    _S("PAT:PROG?", ("pattern_dmd",), "", "<plane>,<units>[,<plane>,<units>...]", True,
       "read back the display program"),
    _S("CONF:TIM?", ("pattern_dmd",), "", "<pattern_period_ns>,<phase_ns>", True,
       "read back the pattern clock"),
    _S("INIT", ("projector", "pattern_dmd"), "", "", False, "start playing"),
    _S("ABOR", ALL, "", "", False, "stop (the detector disarms)"),
    _S("CONF:GAIN", ("detector",), "<gain>", "", False, "amplifier gain (float > 0)"),
    _S("CONF:GAIN?", ("detector",), "", "<gain>", True, "read back the gain"),
    _S("CONF:SAMP", ("detector",), "<sample_period_ns>", "", False,
       "0: one integrated sample per pattern slot; > 0: samples of that period"),
    _S("CONF:SAMP?", ("detector",), "", "<sample_period_ns>", True, "read back the sampling"),
    _S("CONF:GATE", ("detector",), "<gate_delay_ns>", "", False,
       "gated integration (per-slot mode): each slot integrates the detector output from "
       "gate_delay_ns after its trigger to its end; 0: the whole slot (the *RST default)"),
    _S("CONF:GATE?", ("detector",), "", "<gate_delay_ns>", True, "read back the gate delay"),
    _S("ARM", ("detector",), "", "", False,
       "start a run: samples accumulate once both DMDs play"),
    _S("FETC?", ("detector",), "<max>[,<start>[,<channel>]]", "<block of samples>", True,
       "samples [start, start+n), n <= max; with <start> it is idempotent, and acknowledges "
       "(may free) every sample before start; the block is float64 little-endian "
       "(contracts/protocol/samples.py); <channel> 0 (the default) the on-state detector's "
       "values, 1 the off-state detector's (CONF:CHAN? 2), the other columns the same"),
    _S("FETC:CRC?", ("detector",), "<max>,<start>[,<channel>]",
       "<crc32 of that FETC? payload, 8 hex>", True,
       "CRC-32 of the payload FETC? <max>,<start>[,<channel>] answers"),
    _S("CONF:CHAN?", ("detector",), "", "<channels 1|2>", True,
       "the detector's channels: 1, or 2 with a second detector on DMD 2's off-state path"),
)

_LONG_FORMS = (
    "SYSTem", "ERRor", "STATus", "PROTocol", "VERSion", "SEQuence", "CLEar", "FRAMe", "COUNt",
    "CONFigure", "TIMing", "PATTern", "PROGram", "INITiate", "ABORt", "SAMPle", "FETCh",
    "MEDian", "CENTroids", "FORMat", "LOAD", "GAIN", "GATE", "ARM", "CRC", "TIME", "CHANnel",
)
"""Every header keyword, SCPI style: the upper-case part is the short form."""
_ALIASES = {"CLEAR": "CLE", "FRAME": "FRAM", "COUNT": "COUN", "PAT": "PATT", "SAMPLING": "SAMP",
            "CENTROID": "CENT", "FETCH": "FETC", "PROGRAM": "PROG"}


def _keyword_table() -> dict[str, str]:
    table = {}
    for word in _LONG_FORMS:
        short = "".join(ch for ch in word if ch.isupper())
        table[word.upper()] = table[short] = short
    for spelling, short in _ALIASES.items():
        table[spelling] = table.get(short, short)
    return table


_KEYWORDS = _keyword_table()


def canonical(name: str) -> str:
    """The one spelling of a header: ``SYSTem:ERRor:NEXT?`` and ``:syst:err?`` give
    ``SYST:ERR?``. Each keyword in short or long form (or the spelling spec.COMMANDS uses),
    case-insensitive; a leading colon and SYST:ERR's optional ``:NEXT`` are dropped."""
    query = name.endswith("?")
    nodes = name.rstrip("?").lstrip(":").upper().split(":")
    nodes = [_KEYWORDS.get(node, node) for node in nodes]
    if nodes[-1:] == ["NEXT"] and nodes[:-1] == ["SYST", "ERR"]:
        nodes = nodes[:-1]
    return ":".join(nodes) + ("?" if query else "")


_INDEX = {(kind, canonical(c.name)): c for c in COMMANDS for kind in c.kinds}


def command_spec(kind: str, name: str) -> CommandSpec | None:
    """The spec of command ``name`` (``"CONF:TIM?"``, any spelling) on ``kind``, or None."""
    return _INDEX.get((kind, canonical(name)))


def commands_of(kind: str) -> tuple[CommandSpec, ...]:
    """Every command instrument ``kind`` understands."""
    return tuple(c for c in COMMANDS if kind in c.kinds)


def error_text(code: int) -> str:
    """The standard SCPI text of an error code ("Execution error" when unknown)."""
    return ERRORS.get(code, ERRORS[-200])
