"""Command handlers of the virtual instruments, one per command (those without parameters
made by ``_query`` and ``_command``).

A handler takes the Endpoint and the parsed Command and returns None (a command: silent), a
str (one reply) or a framing.Block (one binary reply). It raises CommandError for bad
parameters; the device's own ValueError / HardwareError go on the error queue in the Endpoint.
The tables at the end list every command (the IEEE 488.2 common commands and SYST:ERR? are
built into contracts.protocol.server); they must match contracts/protocol/spec.py.

Numbers take the SCPI numeric forms (``45000``, ``+45000``, ``45e3``, ``4.5E+4``, ``45000.0``);
an integer parameter must have an integral value. Flags are ``0``/``1``/``OFF``/``ON``.
"""

from __future__ import annotations

import re
import zlib
from decimal import Decimal, InvalidOperation

import numpy as np
from dmdbench.contracts.limits import MAX_PROGRAM_STEPS
from dmdbench.contracts.ports import SampleBlock
from dmdbench.contracts.protocol.framing import Block, ProtocolError
from dmdbench.contracts.protocol.samples import pack_samples
from dmdbench.contracts.protocol.spec import MAX_FETCH_SAMPLES, PROTOCOL_VERSION

_NUMBER = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)(\s*[eE]\s*[+-]?\d{1,3})?\Z")
_MAX_INT = 2**63


class CommandError(ProtocolError):
    """Parameters that do not fit the command."""


def params(cmd, count: int, *, block: bool = False, optional: int = 0) -> tuple[str, ...]:
    """The command's parameters: ``count`` (+ up to ``optional``), and a block iff ``block``."""
    n = len(cmd.args)
    if n < count:
        raise CommandError(-109, f"{cmd.name} needs {count} parameters, got {n}")
    if n > count + optional:
        raise CommandError(-108, f"{cmd.name} takes {count + optional} parameters, got {n}")
    if block and cmd.block is None:
        raise CommandError(-109, f"{cmd.name} needs a #<n><len><data> block")
    if not block and cmd.block is not None:
        raise CommandError(-108, f"{cmd.name} takes no block")
    return cmd.args


def _decimal(text: str, name: str) -> Decimal:
    if len(text) > 64 or not _NUMBER.match(text):
        raise CommandError(-104, f"{name} must be a number, got {text[:24]!r}")
    try:
        return Decimal(text.replace(" ", ""))
    except InvalidOperation:  # pragma: no cover - the pattern admits only valid numbers
        raise CommandError(-104, f"{name} must be a number, got {text[:24]!r}") from None


def as_int(text: str, name: str) -> int:
    """An integer parameter in any SCPI numeric form with an integral value (``45e3``)."""
    value = _decimal(text, name)
    if value != value.to_integral_value() or abs(value) >= _MAX_INT:
        raise CommandError(-104, f"{name} must be an integer, got {text[:24]!r}")
    return int(value)


def as_float(text: str, name: str) -> float:
    _decimal(text, name)
    return float(text.replace(" ", ""))


def as_flag(text: str, name: str) -> bool:
    flag = text.upper()
    if flag not in ("0", "1", "ON", "OFF"):
        raise CommandError(-104, f"{name} must be 0, 1, ON or OFF, got {text[:24]!r}")
    return flag in ("1", "ON")


def _query(answer):
    """The handler of a query without parameters: ``answer(ep)`` as its reply line."""
    def handler(ep, cmd):
        params(cmd, 0)
        return str(answer(ep))
    return handler


def _command(action):
    """The handler of a command without parameters: ``action(ep)`` (silent)."""
    def handler(ep, cmd):
        params(cmd, 0)
        action(ep)
    return handler


# -- every instrument ------------------------------------------------------------------------

idn = _query(lambda ep: ep.device.identify())
rst = _command(lambda ep: ep.device.reset())
stat = _query(lambda ep: ep.device.status())
prot_vers = _query(lambda ep: PROTOCOL_VERSION)
init = _command(lambda ep: ep.device.start())
abor = _command(lambda ep: ep.device.stop())


# -- projector --------------------------------------------------------------------------------

seq_clear = _command(lambda ep: ep.device.clear_frames())
seq_count = _query(lambda ep: ep.device.frame_count())
seq_crc = _query(lambda ep: f"{ep.device.frames_crc():08X}")


def seq_frame(ep, cmd):
    k, r0, c0, rows, cols, packing = params(cmd, 6, block=True)
    names = ("k", "r0", "c0", "rows", "cols")
    ints = [as_int(v, n) for v, n in zip((k, r0, c0, rows, cols), names, strict=True)]
    ep.device.put_frame(*ints, packing, cmd.block)


def projector_tim(ep, cmd):
    period, phase, loop = params(cmd, 3)
    ep.device.set_timing(as_int(period, "frame_period_ns"), as_int(phase, "phase_ns"),
                         as_flag(loop, "loop"))


def _projector_timing(ep) -> str:
    period, phase, loop = ep.device.timing()
    return f"{period},{phase},{int(loop)}"


projector_tim_q = _query(_projector_timing)


# -- pattern DMD ------------------------------------------------------------------------------

pat_count = _query(lambda ep: ep.device.pattern_count())
pat_crc = _query(lambda ep: f"{ep.device.patterns_crc():08X}")
pattern_tim_q = _query(lambda ep: ",".join(map(str, ep.device.timing())))


def pat_load(ep, cmd):
    params(cmd, 0, block=True)
    ep.device.load_packed(cmd.block)


def pattern_tim(ep, cmd):
    period, phase = params(cmd, 2)
    ep.device.set_timing(as_int(period, "pattern_period_ns"), as_int(phase, "phase_ns"))


def pat_prog(ep, cmd):
    values = [as_int(v, "program") for v in params(cmd, 2, optional=2 * MAX_PROGRAM_STEPS - 2)]
    if len(values) % 2:
        raise CommandError(-109, "the program is pairs <plane>,<units>: one value is missing")
    ep.device.set_program(tuple(zip(values[::2], values[1::2], strict=True)))


pat_prog_q = _query(lambda ep: ",".join(f"{q},{u}" for q, u in ep.device.program()))


# -- detector ---------------------------------------------------------------------------------

conf_gain_q = _query(lambda ep: repr(float(ep.device.configuration()["gain"])))
conf_samp_q = _query(lambda ep: ep.device.configuration()["sample_period_ns"])
conf_gate_q = _query(lambda ep: ep.device.gate_delay_ns())
conf_chan_q = _query(lambda ep: int(ep.device.channels()))
arm = _command(lambda ep: ep.device.arm())


def conf_gate(ep, cmd):
    (delay,) = params(cmd, 1)
    ep.device.set_gate(as_int(delay, "gate_delay_ns"))


def conf_gain(ep, cmd):
    (gain,) = params(cmd, 1)
    config = ep.device.configuration()
    ep.device.configure(gain=as_float(gain, "gain"), sample_period_ns=config["sample_period_ns"])


def conf_samp(ep, cmd):
    (period,) = params(cmd, 1)
    config = ep.device.configuration()
    ep.device.configure(gain=config["gain"],
                        sample_period_ns=as_int(period, "sample_period_ns"))


def _fetch_payload(ep, cmd) -> bytes:
    args = params(cmd, 1, optional=2)
    n = as_int(args[0], "max")
    if not 1 <= n <= MAX_FETCH_SAMPLES:
        raise CommandError(-222, f"max must be in [1, {MAX_FETCH_SAMPLES}], got {n}")
    channel = _channel(ep, args[2]) if len(args) == 3 else 0
    if len(args) >= 2:
        start = as_int(args[1], "start")
        block = ep.device.fetch_at(start, n)
    else:
        run = ep.device.world.run
        start = run.cursor if run is not None else 0
        block = ep.device.fetch(n)
    if channel == 1:  # the off-state detector's values; markers, times, saturation shared
        block = SampleBlock(np.asarray(block.values_off, dtype=np.float64), block.markers,
                            block.t_ns, block.saturated, block.last)
    return pack_samples(block, start)


def _channel(ep, text: str) -> int:
    """A fetch's channel: 0, or 1 on a detector of two channels."""
    channel = as_int(text, "channel")
    if channel not in (0, 1):
        raise CommandError(-222, f"channel must be 0 or 1, got {channel}")
    if channel == 1 and ep.device.channels() < 2:
        raise CommandError(-221, "channel 1 (the off-state detector): this detector has one "
                                 "channel (CONF:CHAN? 1)")
    return channel


def fetc(ep, cmd):
    return Block(_fetch_payload(ep, cmd))


def fetc_crc(ep, cmd):
    params(cmd, 2, optional=1)  # with its start: asking for the CRC must not move the cursor
    return f"{zlib.crc32(_fetch_payload(ep, cmd)):08X}"




COMMON = {"*IDN?": idn, "*RST": rst, "STAT?": stat, "PROT:VERS?": prot_vers, "ABOR": abor}
HANDLERS = {
    "projector": {"SEQ:CLEAR": seq_clear, "SEQ:FRAME": seq_frame, "SEQ:COUNT?": seq_count,
                  "SEQ:CRC?": seq_crc, "CONF:TIM": projector_tim, "CONF:TIM?": projector_tim_q,
                  "INIT": init},
    "pattern_dmd": {"PAT:LOAD": pat_load, "PAT:COUNT?": pat_count, "PAT:CRC?": pat_crc,
                    "CONF:TIM": pattern_tim, "CONF:TIM?": pattern_tim_q, "PAT:PROG": pat_prog,
                    "PAT:PROG?": pat_prog_q, "INIT": init},
    "detector": {"CONF:GAIN": conf_gain, "CONF:GAIN?": conf_gain_q, "CONF:SAMP": conf_samp,
                 "CONF:SAMP?": conf_samp_q, "CONF:GATE": conf_gate,
                 "CONF:GATE?": conf_gate_q, "ARM": arm, "FETC?": fetc, "FETC:CRC?": fetc_crc,
                 "CONF:CHAN?": conf_chan_q},
}
