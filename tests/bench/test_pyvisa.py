"""A real client: pyvisa + pyvisa-py drive every virtual instrument, as a lab's code would, over
``TCPIP::127.0.0.1::PORT::SOCKET`` and over a pty as an ``ASRL`` resource (issue 10).

The standard session (IEEE 488.2 common commands, SCPI error queue) on each instrument with no
stray reply, then a whole acquisition through pyvisa alone: upload a sequence and patterns with
``write_binary_values``, configure, arm, run, fetch the samples with ``query_binary_values`` and
check them against ``FETC:CRC?`` and against the emulated drivers, bit for bit.
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from dmdbench.bench.serve import serve
from dmdbench.contracts.ports import pattern_bytes

from dmdbench.hardware import open_hardware
from tests.port_contract import FRAME_NS, PATTERN_NS, acquire, joined, moving_box

# not_under_mutants: pyvisa against served instruments (no mutated arithmetic)
pytestmark = pytest.mark.not_under_mutants

pyvisa = pytest.importorskip("pyvisa")
pytest.importorskip("pyvisa_py")

KINDS = ("projector", "pattern_dmd", "detector")


@pytest.fixture(scope="module", params=["tcp", "pty"])
def instruments(request):
    """{kind: pyvisa resource} on freshly served virtual instruments."""
    with serve(request.param, backend="numpy") as bench:
        rm = pyvisa.ResourceManager("@py")
        opened = {}
        try:
            for kind, link in bench.links.items():
                name = (f"TCPIP::127.0.0.1::{link.port}::SOCKET" if request.param == "tcp"
                        else f"ASRL{link.path}::INSTR")
                opened[kind] = rm.open_resource(name, read_termination="\n",
                                                write_termination="\n", timeout=20_000)
            yield opened
        finally:
            for inst in opened.values():
                inst.close()
            rm.close()


def _no_stray_reply(inst) -> None:
    """Nothing is waiting to be read: the next query's answer is its own."""
    assert inst.query("*OPC?") == "1"


@pytest.mark.parametrize("kind", KINDS)
def test_the_standard_session_on_every_instrument(instruments, kind):
    inst = instruments[kind]
    assert inst.query("*IDN?").startswith(f"dmdbench,{kind}-emulator,")
    inst.write("*CLS")
    inst.write("*RST")
    assert inst.query("*OPC?") == "1"
    assert inst.query("SYSTem:ERRor?") == '0,"No error"'
    inst.write("NOT:A:COMMand 3")
    assert inst.query("SYST:ERR?").startswith('-113,"Undefined header')
    assert inst.query("SYST:ERR:NEXT?") == '0,"No error"'
    assert int(inst.query("*ESR?")) == 32  # the command error
    assert int(inst.query("*ESR?")) == 0 and int(inst.query("*STB?")) == 0
    assert inst.query("*CLS;*OPC?") == "1"
    inst.write(":stat?")  # a query sent with write: its answer is read with read
    assert inst.read() in ("idle", "loaded")
    assert inst.query("*TST?") == "0"
    _no_stray_reply(inst)


def test_a_whole_acquisition_through_pyvisa_alone(instruments):
    projector, dmd, detector = (instruments[k] for k in KINDS)
    sequence, patterns = moving_box(), _patterns()
    for inst in (projector, dmd, detector):
        inst.write("*CLS;ABOR;*RST")
    projector.write("SEQuence:CLEar")
    for k, frame in enumerate(sequence.frames):
        projector.write_binary_values(f"SEQ:FRAME {k},0,0,768,1024,alp_binary_topdown,",
                                      np.ascontiguousarray(frame).ravel(), datatype="B")
    assert int(projector.query("SEQ:COUNT?")) == len(sequence.frames)
    assert int(projector.query("SEQ:CRC?"), 16) == zlib.crc32(
        np.ascontiguousarray(sequence.frames).tobytes())
    projector.write(f"CONFigure:TIMing {FRAME_NS},0,0")
    data = np.frombuffer(pattern_bytes(patterns), np.uint8)
    dmd.write_binary_values("PAT:LOAD ", data, datatype="B")
    assert int(dmd.query("PAT:CRC?"), 16) == zlib.crc32(data.tobytes())
    dmd.write(f"CONF:TIM {PATTERN_NS},300")
    detector.write("CONF:SAMP 0;GAIN 1.0")
    detector.write("ARM")
    assert detector.query("*OPC?") == "1"
    projector.write("INIT")
    dmd.write("INITiate")
    assert projector.query("*OPC?") == dmd.query("*OPC?") == "1"

    arrays, start = [], 0
    while True:
        a = detector.query_binary_values(f"FETC? 40,{start}", datatype="d",
                                         is_big_endian=False, container=np.array)
        n, first, last = int(a[0]), int(a[1]), a[2] == 1.0
        assert first == start and a.size == 3 + 4 * n
        assert int(detector.query(f"FETC:CRC? 40,{start}"), 16) == zlib.crc32(
            a.astype("<f8").tobytes())
        arrays.append(a[3:].reshape(4, n))
        start += n
        if last:
            break
        assert len(arrays) < 1000
    values, markers, t_ns, _ = np.concatenate(arrays, axis=1)
    for inst in (projector, dmd, detector):
        assert inst.query("SYST:ERR?") == '0,"No error"'
        _no_stray_reply(inst)

    with open_hardware("emulated://?backend=numpy") as hardware:  # the drivers' run
        blocks = acquire(hardware, sequence, patterns, phase_ns=300)
    assert values.tobytes() == joined(blocks, "values").astype("<f8").tobytes()
    assert np.array_equal(markers.astype(np.uint8), joined(blocks, "markers"))
    assert np.array_equal(t_ns.astype(np.int64), joined(blocks, "t_ns"))


def _patterns():
    from dmdbench.contracts.patterns import moment_patterns

    return moment_patterns().binary
