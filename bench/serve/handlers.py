"""Command handlers of the virtual instruments, one per command (those without parameters
made by ``_query`` and ``_command``).

A handler takes the Endpoint and the parsed Command and returns None (reply ``OK``), a str
(one reply line) or a framing.Block (one binary reply). It raises CommandError for bad
parameters; the device's own ValueError / HardwareError become ERR replies in the Endpoint.
The tables at the end list every command; they must match contracts/protocol/spec.py.
"""

from __future__ import annotations

import re

from contracts.limits import MAX_PROGRAM_STEPS
from contracts.protocol.framing import Block, ProtocolError
from contracts.protocol.samples import pack_samples
from contracts.protocol.spec import MAX_FETCH_SAMPLES, PROTOCOL_VERSION

_INT = re.compile(r"[+-]?\d{1,19}\Z")
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d{1,3})?\Z")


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
        raise CommandError(-109, f"{cmd.name} needs a #<n><len><data><crc> block")
    if not block and cmd.block is not None:
        raise CommandError(-108, f"{cmd.name} takes no block")
    return cmd.args


def as_int(text: str, name: str) -> int:
    if not _INT.match(text):
        raise CommandError(-104, f"{name} must be an integer, got {text[:24]!r}")
    return int(text)


def as_float(text: str, name: str) -> float:
    if not _FLOAT.match(text):
        raise CommandError(-104, f"{name} must be a decimal number, got {text[:24]!r}")
    return float(text)


def as_flag(text: str, name: str) -> bool:
    if text not in ("0", "1"):
        raise CommandError(-104, f"{name} must be 0 or 1, got {text[:24]!r}")
    return text == "1"


def _query(answer):
    """The handler of a query without parameters: ``answer(ep)`` as its reply line."""
    def handler(ep, cmd):
        params(cmd, 0)
        return str(answer(ep))
    return handler


def _command(action):
    """The handler of a command without parameters: ``action(ep)``, then ``OK``."""
    def handler(ep, cmd):
        params(cmd, 0)
        action(ep)
    return handler


# -- every instrument ------------------------------------------------------------------------

idn = _query(lambda ep: ep.device.identify())
rst = _command(lambda ep: ep.device.reset())
cls = _command(lambda ep: ep.errors.clear())
syst_err = _query(lambda ep: ep.errors.pop())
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
arm = _command(lambda ep: ep.device.arm())


def conf_gain(ep, cmd):
    (gain,) = params(cmd, 1)
    config = ep.device.configuration()
    ep.device.configure(gain=as_float(gain, "gain"), sample_period_ns=config["sample_period_ns"])


def conf_samp(ep, cmd):
    (period,) = params(cmd, 1)
    config = ep.device.configuration()
    ep.device.configure(gain=config["gain"],
                        sample_period_ns=as_int(period, "sample_period_ns"))


def fetc(ep, cmd):
    args = params(cmd, 1, optional=1)
    n = as_int(args[0], "max")
    if not 1 <= n <= MAX_FETCH_SAMPLES:
        raise CommandError(-222, f"max must be in [1, {MAX_FETCH_SAMPLES}], got {n}")
    if len(args) == 2:
        start = as_int(args[1], "start")
        block = ep.device.fetch_at(start, n)
    else:
        run = ep.device.world.run
        start = run.cursor if run is not None else 0
        block = ep.device.fetch(n)
    return Block(pack_samples(block, start))


COMMON = {"*IDN?": idn, "*RST": rst, "*CLS": cls, "SYST:ERR?": syst_err, "STAT?": stat,
          "PROT:VERS?": prot_vers, "ABOR": abor}
HANDLERS = {
    "projector": {"SEQ:CLEAR": seq_clear, "SEQ:FRAME": seq_frame, "SEQ:COUNT?": seq_count,
                  "SEQ:CRC?": seq_crc, "CONF:TIM": projector_tim, "CONF:TIM?": projector_tim_q,
                  "INIT": init},
    "pattern_dmd": {"PAT:LOAD": pat_load, "PAT:COUNT?": pat_count, "PAT:CRC?": pat_crc,
                    "CONF:TIM": pattern_tim, "CONF:TIM?": pattern_tim_q, "PAT:PROG": pat_prog,
                    "PAT:PROG?": pat_prog_q, "INIT": init},
    "detector": {"CONF:GAIN": conf_gain, "CONF:GAIN?": conf_gain_q, "CONF:SAMP": conf_samp,
                 "CONF:SAMP?": conf_samp_q, "ARM": arm, "FETC?": fetc},
}
