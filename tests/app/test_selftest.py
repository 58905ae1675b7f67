"""``dmdbench selftest``: a pass/fail table of identity, timing, patterns and a known scene."""

import json

import pytest

from dmdbench.cli import main
from dmdbench.workflows.selftest import Check, format_table, run_selftest
from tests.fakes import FakePatternDMD, FakeProjector, world_hardware

# not_under_mutants: `dmdbench selftest` through the CLI and served instruments
pytestmark = pytest.mark.not_under_mutants

NAMES = ["identify projector", "identify pattern_dmd", "identify detector", "timing read-back",
         "pattern round trip", "static scene run", "static scene centroid"]


def test_every_check_passes_on_a_healthy_fake_bench():
    checks = run_selftest(world_hardware("opencl"))
    assert [c.name for c in checks] == NAMES
    assert all(c.passed for c in checks), format_table(checks)
    table = format_table(checks)
    assert table.count("PASS") == len(NAMES) and table.endswith("all checks passed")


def test_a_bad_pattern_upload_and_a_drifting_clock_fail_their_rows():
    hw = world_hardware("opencl")
    hw.pattern_dmd = FakePatternDMD(crc_error=True)
    hw.projector = FakeProjector(timing_error=5)
    checks = {c.name: c for c in run_selftest(hw)}
    assert not checks["pattern round trip"].passed
    assert "upload answered" in checks["pattern round trip"].detail
    timing = checks["timing read-back"]
    assert not timing.passed and "projector" in timing.detail
    assert not checks["static scene run"].passed  # the controller refuses to configure
    assert "FAIL" in format_table(list(checks.values()))


def test_a_device_of_the_wrong_kind_fails_identification():
    hw = world_hardware("opencl")
    hw.projector.kind = "detector"
    check = run_selftest(hw)[0]
    assert check == Check("identify projector", False, check.detail)
    assert "expected a projector" in check.detail


def test_cli_selftest_on_the_emulated_bench(capsys):
    assert main(["selftest", "--hardware", "emulated://", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["passed"] and [c["name"] for c in report["checks"]] == NAMES


def test_cli_selftest_exits_1_when_a_check_fails(capsys):
    spec = "projector=emulated://,pattern_dmd=emulated://,detector=/dev/no-such-tty"
    assert main(["selftest", "--hardware", spec]) == 1
    out = capsys.readouterr().out
    assert "open hardware" in out and "FAIL" in out and "no-such-tty" in out


def test_selftest_over_ptys_to_the_virtual_instruments():
    from dmdbench.bench.serve import serve
    with serve("pty", backend="numpy") as bench:
        checks = run_selftest(bench.hardware_spec)
    assert all(c.passed for c in checks), format_table(checks)
    assert checks[0].detail.startswith("*IDN? dmdbench,projector-emulator,")


def test_every_value_the_timing_check_prints_is_named_with_its_unit():
    checks = {c.name: c for c in run_selftest(world_hardware("opencl"))}
    detail = checks["timing read-back"].detail
    assert detail == ("projector frame period 45000 ns, phase 0 ns, loop off; pattern_dmd "
                      "pattern period 45000 ns, phase 1000 ns; detector sample period 0 ns")
    assert "(" not in detail  # no bare tuples
    centroid = checks["static scene centroid"].detail
    assert "mean centroid x " in centroid and " px, y " in centroid
    assert "valid centroids" in centroid
    assert checks["identify detector"].detail.startswith("*IDN? ")


def test_a_timing_mismatch_names_the_values_it_compares():
    hw = world_hardware("opencl")
    hw.projector = FakeProjector(timing_error=5)
    detail = {c.name: c for c in run_selftest(hw)}["timing read-back"].detail
    assert detail.startswith("projector: set frame period 45000 ns, phase 0 ns, loop off, read "
                             "frame period ")
