"""Sizes, waits and rows read back, bounded and checked (issue 28), for ``dmdbench sweep``:
the sweep-size bound checked from the lists' lengths before the product is built; the
``--scheduler`` address parsed before anything connects, and the connect under one deadline
whatever listens there; every journal row read back decoded strictly and checked field by
field. Generated members of each class (hypothesis), with positive controls (a real
scheduler reached, a good row kept) so that no test passes by refusing everything."""

from __future__ import annotations

import json
import math
import socket
import tempfile
import threading
import time
import tracemalloc
from pathlib import Path

import pytest
from dmdbench.contracts.limits import MAX_JOURNAL_LINE_BYTES, MAX_SWEEP_POINTS
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dmdbench.cli import main as cli_main
from dmdbench.scheduler import reach_scheduler, scheduler_address
from dmdbench.workflows.sweep import (
    JOURNAL,
    PARAMETERS,
    SPEC_KEYS,
    Cluster,
    Journal,
    SweepSpec,
    SweepSpecError,
    check_row,
    compute_point,
    journal_row,
    load_spec,
    noise_seed,
    open_client,
    point_key,
    reproducible,
    run_sweep,
    tasks_for,
)
from tests.sweep_helpers import configs_of, write_spec

# -- the sweep-size bound -----------------------------------------------------------------------

VALUES = {  # key -> the i-th distinct valid value of its list (none is checked on disk here)
    "sequences": lambda i: f"s{i}.h5",
    "configs": lambda i: f"c{i}.toml",
    "plane_times_us": lambda i: 44 + i,
    "photons": lambda i: 1.0 + i,
    "seeds": lambda i: i,
    "median": lambda i: 1 + i,
}


def _spec_text(lengths: dict[str, int]) -> str:
    lines = [f"{key} = {json.dumps([VALUES[key](i) for i in range(n)])}"
             for key, n in lengths.items()]
    return "[sweep]\n" + "\n".join(lines) + "\n"


@settings(max_examples=40, deadline=None)
@given(keys=st.permutations(sorted(VALUES)), a=st.integers(20, 400), b=st.integers(20, 400),
       delta=st.integers(-3, 3))
def test_sweep_sizes_near_the_bound(keys, a, b, delta):
    """Three lists whose product is within a few steps of MAX_SWEEP_POINTS on either side:
    beyond it refused naming every long list, its length and the bound; within it accepted,
    its size known without the product built."""
    c = max(1, MAX_SWEEP_POINTS // (a * b) + delta)
    lengths = dict(zip(keys, (a, b, c, 1, 1, 1), strict=True))  # no default of 2 times
    size = a * b * c
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "spec.toml"
        path.write_text(_spec_text(lengths))
        if size <= MAX_SWEEP_POINTS:
            assert load_spec(path).size == size
            return
        with pytest.raises(SweepSpecError) as err:
            load_spec(path)
    assert err.value.field == "sweep"
    message = str(err.value)
    assert f"{size:,} points" in message and f"{MAX_SWEEP_POINTS:,}" in message
    assert all(f"{key} {n:,}" in message for key, n in lengths.items() if n > 1)
    assert "\n" not in message


def test_the_issues_4_kb_spec_of_27_million_points_is_refused_before_allocation(tmp_path):
    path = tmp_path / "spec.toml"
    path.write_text(_spec_text({"seeds": 300, "median": 300, "photons": 300,
                                "plane_times_us": 1}))
    assert path.stat().st_size < 8192
    tracemalloc.start()
    try:
        with pytest.raises(SweepSpecError, match="27,000,000 points"):
            load_spec(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # the issue: 3.8 GB, then a MemoryError traceback; here the TOML reader's own buffer
    # (it asks for MAX_TOML_BYTES + 1 at once) and the parsed lists
    assert peak < 64 << 20


def test_a_spec_built_in_code_is_bounded_before_its_points_are(tmp_path):
    huge = SweepSpec(str(tmp_path / "s.toml"), "", seeds=tuple(range(1000)),
                     median=tuple(range(1, 1001)), plane_times_us=(45.0, 90.0))
    assert huge.size == 2_000_000
    tracemalloc.start()
    try:
        with pytest.raises(SweepSpecError, match="seeds 1,000 × median 1,000"):
            huge.points()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 1 << 20
    assert SPEC_KEYS == ("sequences", "plane_times_us", "configs", "photons", "encodings",
                         "seeds", "median")


def test_the_cli_says_the_size_in_one_line(tmp_path, capsys):
    path = tmp_path / "spec.toml"
    path.write_text(_spec_text({"seeds": 1001, "plane_times_us": 1000}))
    assert cli_main(["sweep", str(path), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "1,001,000 points" in err and "sweep:" in err
    assert not (tmp_path / "out").exists()


# -- the scheduler's address --------------------------------------------------------------------

GOOD_HOSTS = ("127.0.0.1", "localhost", "[::1]", "scheduler-1.example.org", "10.0.0.7",
              "[fe80::1]")
BAD_HOSTS = ("", "a_b", "-a", "a-", "a..b", "256.1.1.1", "1.2.3", "01.2.3.4", "::1", "[::g]",
             "x" * 64, ".".join(["a" * 60] * 5), "ä.example", "host name", "[127.0.0.1]")
BAD_PORTS = st.one_of(st.integers(65536, 10**12).map(str), st.just("0"), st.just("-1"),
                      st.just(""), st.just("٨٠"), st.just("80a"), st.just(" 80"),
                      st.just("80/path"), st.just("000000080"))


def _assert_refused(text: str) -> None:
    with pytest.raises(ValueError) as err:
        scheduler_address(text)
    message = str(err.value)
    assert message.startswith("--scheduler ") and "tcp://HOST:PORT" in message
    assert "\n" not in message


@settings(max_examples=80, deadline=None)
@given(scheme=st.sampled_from(["tls", "ucx", "inproc", "ws", "wss", "http", "udp", "TLS",
                               "tcp+tls", "tcp6", "unix"]),
       host=st.sampled_from(GOOD_HOSTS), port=st.integers(1, 65535))
def test_other_schemes_are_refused_before_any_connect(scheme, host, port):
    _assert_refused(f"{scheme}://{host}:{port}")


@settings(max_examples=80, deadline=None)
@given(host=st.sampled_from(BAD_HOSTS), port=st.integers(1, 65535),
       scheme=st.sampled_from(["tcp://", ""]))
def test_bad_hosts_are_refused(host, port, scheme):
    _assert_refused(f"{scheme}{host}:{port}")


@settings(max_examples=80, deadline=None)
@given(host=st.sampled_from(GOOD_HOSTS), port=BAD_PORTS, scheme=st.sampled_from(["tcp://", ""]))
def test_ports_outside_1_to_65535_are_refused(host, port, scheme):
    _assert_refused(f"{scheme}{host}:{port}")


@settings(max_examples=80, deadline=None)
@given(host=st.sampled_from(GOOD_HOSTS), port=st.integers(1, 65535),
       scheme=st.sampled_from(["tcp://", "TCP://", ""]), blank=st.sampled_from(["", " "]))
def test_good_addresses_are_taken_in_one_spelling(host, port, scheme, blank):
    address = scheduler_address(f"{blank}{scheme}{host}:{port}{blank}")
    assert address == f"tcp://{host}:{port}"
    assert scheduler_address(address) == address


@settings(max_examples=200, deadline=None)
@given(text=st.text(max_size=40))
def test_any_text_is_an_address_or_one_line_naming_the_option(text):
    try:
        address = scheduler_address(text)
    except ValueError as exc:
        assert str(exc).startswith("--scheduler ") and "\n" not in str(exc)
    else:
        assert address.startswith("tcp://") and scheduler_address(address) == address


# -- the connect's deadline ---------------------------------------------------------------------

DEADLINE_S = 1.5
SLACK_S = 3.0  # thread start-up and the final handshake on a loaded machine


class Listener:
    """A loopback listener that accepts and then does ``behaviour`` with every connection:
    silent (never answers), close (at once), garbage (random bytes, then silent), trickle (a
    byte every 0.2 s, for ever)."""

    def __init__(self, behaviour: str):
        self.behaviour = behaviour
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.accepted: list[socket.socket] = []
        self.stop = threading.Event()
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.accepted.append(conn)
            threading.Thread(target=self._act, args=(conn,), daemon=True).start()

    def _act(self, conn: socket.socket) -> None:
        try:
            if self.behaviour == "close":
                conn.close()
            elif self.behaviour == "garbage":
                conn.sendall(bytes(range(256)) * 4)
            elif self.behaviour == "trickle":
                while not self.stop.wait(0.2):
                    conn.sendall(b"\x01")
        except OSError:
            pass

    def close(self) -> None:
        self.stop.set()
        self.sock.close()
        for conn in self.accepted:
            conn.close()


@pytest.fixture(params=["silent", "close", "garbage", "trickle"])
def listener(request):
    server = Listener(request.param)
    yield server
    server.close()


def test_a_listener_that_is_not_a_scheduler_is_refused_within_the_deadline(listener):
    for connect in (lambda: reach_scheduler(listener.address, DEADLINE_S),
                    lambda: open_client(scheduler=listener.address,
                                        connect_timeout_s=DEADLINE_S)):
        t0 = time.monotonic()
        with pytest.raises(OSError) as err:  # TimeoutError and ConnectionError are OSErrors
            connect()
        took = time.monotonic() - t0
        assert took < DEADLINE_S + SLACK_S, took
        assert str(err.value).startswith(f"--scheduler {listener.address}: ")
        assert "\n" not in str(err.value)
    assert listener.accepted  # it was reached: the refusal is about what answered


def test_the_cli_gives_up_on_a_silent_listener_in_one_line(tmp_path, capsys):
    server = Listener("silent")
    try:
        t0 = time.monotonic()
        code = cli_main(["sweep", str(write_spec(tmp_path)), "-o", str(tmp_path / "out"),
                         "--scheduler", server.address, "--connect-timeout-s",
                         str(DEADLINE_S)])
        took = time.monotonic() - t0
    finally:
        server.close()
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "no Dask scheduler answered within 1.5 s" in err
    assert took < DEADLINE_S + SLACK_S + 3  # + loading the spec, hashing the scene
    assert not (tmp_path / "out").exists()


def test_a_port_where_nothing_listens_is_refused_at_once():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
    t0 = time.monotonic()
    with pytest.raises(ConnectionRefusedError, match="nothing listens there"):
        reach_scheduler(address, 30.0)
    assert time.monotonic() - t0 < 2.0  # the issue: tcp://...:99999 waited the 30 s


def test_a_real_scheduler_is_reached_well_within_the_deadline():
    """The positive control: the deadline refuses listeners, not schedulers."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                      dashboard_address=None) as cluster:
        t0 = time.monotonic()
        reach_scheduler(cluster.scheduler_address, DEADLINE_S)
        assert time.monotonic() - t0 < DEADLINE_S
        client = open_client(scheduler=cluster.scheduler_address, connect_timeout_s=10)
        try:
            assert client.scheduler_info()["address"] == cluster.scheduler_address
        finally:
            client.close()


@pytest.mark.parametrize("seconds", [0, -1, float("nan"), float("inf"), 3601, True, "2"])
def test_a_connect_deadline_out_of_range_is_refused(seconds):
    with pytest.raises(ValueError, match="--connect-timeout-s"):
        open_client(scheduler="tcp://127.0.0.1:1", connect_timeout_s=seconds)


# -- journal rows read back ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def good_row(tmp_path_factory):
    """A row as a worker makes it (one point of the tiny spec, computed here)."""
    from dmdbench.sequences import raster

    spec = load_spec(write_spec(tmp_path_factory.mktemp("row")))
    was = raster.use_device(False)
    try:
        row = compute_point(tasks_for(spec, configs_of(spec), "numpy")[0])
    finally:
        raster.use_device(was)
    assert row["error"] is None
    return json.loads(json.dumps(reproducible(row) | {"wall_s": 0.1, "cpu_s": 0.1,
                                                       "worker": "local"}))


ALLOWED = {  # an oracle written apart from sweep._ROW_RULES: what each field may hold
    "sequence": lambda v: type(v) is str, "config": lambda v: type(v) is str,
    "encoding": lambda v: type(v) is str, "worker": lambda v: type(v) is str,
    "plane_time_us": lambda v: type(v) in (int, float) and math.isfinite(v) and v > 0,
    "photons": lambda v: v is None or type(v) in (int, float) and math.isfinite(v) and v > 0,
    "seed": lambda v: type(v) is int and v >= 0,
    "median": lambda v: v is None or type(v) is int and v >= 1,
    "centroids": lambda v: type(v) is int and v >= 0,
    "valid_centroids": lambda v: type(v) is int and v >= 0,
    "point_seed": lambda v: type(v) is int and v >= 0,
    **{name: (lambda v: v is None or type(v) in (int, float) and math.isfinite(v))
       for name in ("pattern_time_us", "frame_rate_hz", "max_error_px", "wall_s", "cpu_s")},
    **{name: (lambda v: type(v) is dict and all(
        c in v and (v[c] is None or type(v[c]) in (int, float)) for c in "xyr"))
       for name in ("rmse_px", "rmse_raw_px")},
    "error": lambda v: v is None or type(v) is str,
    "key": lambda v: type(v) is str and len(v) == 64 and set(v) <= set("0123456789abcdef"),
}
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats(allow_nan=False,
                                                                        allow_infinity=False)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.sampled_from("xyrq"), inner,
                                                                max_size=4),
    max_leaves=6)


def _line(row) -> bytes:
    return (json.dumps(row) + "\n").encode()


def test_a_good_row_is_kept(good_row):
    assert check_row(good_row) is None
    assert journal_row(_line(good_row)) == (good_row, None)
    assert set(ALLOWED) <= set(good_row)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(sorted(ALLOWED)), value=JSON_VALUES)
def test_a_field_of_the_wrong_kind_is_named(good_row, field, value):
    assume(not ALLOWED[field](value))
    row, why = journal_row(_line({**good_row, field: value}))
    assert row is None and why.startswith(f"{field}: must be "), why


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(sorted(ALLOWED)))
def test_a_missing_field_is_named(good_row, field):
    row, why = journal_row(_line({k: v for k, v in good_row.items() if k != field}))
    assert row is None and why == f"{field}: missing"


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(PARAMETERS), bump=st.integers(1, 1000))
def test_a_parameter_edited_without_its_key_is_caught(good_row, field, bump):
    value = good_row[field]
    edited = (f"{value}x" if isinstance(value, str) else bump if value is None
              else value + bump)
    row, why = journal_row(_line({**good_row, field: edited}))
    assert row is None and why.startswith("key: "), why


@settings(max_examples=80, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_bytes_that_are_not_utf8_are_named_with_their_column(good_row, data):
    line = _line(good_row)
    at = data.draw(st.integers(0, len(line) - 2))
    byte = data.draw(st.integers(0x80, 0xFF))
    row, why = journal_row(line[:at] + bytes([byte]) + line[at:])
    assert row is None and why == f"not UTF-8 text (byte {byte:#04x} at column {at + 1})"


@pytest.mark.parametrize("corrupt, why", [
    (lambda line: line.replace(b'"cpu_s": 0.1', b'"cpu_s": NaN'), "not a number a row holds"),
    (lambda line: line.replace(b'"cpu_s": 0.1', b'"cpu_s": -Infinity'), "not a number"),
    (lambda line: b"[" * 100_000 + b"]" * 100_000 + b"\n", "nested too deeply"),
    (lambda line: b"\n", "not a JSON row"),
    (lambda line: b"[1, 2]\n", "not a JSON object but list"),
    (lambda line: line[: len(line) // 2] + b"\n", "not a JSON row"),
    (lambda line: line.replace(b'"seed": 0', b'"seed": 1' + b"0" * 5000), "not a JSON row"),
])
def test_lines_that_are_not_rows_say_why(good_row, corrupt, why):
    row, said = journal_row(corrupt(_line(good_row)))
    assert row is None and why in said


def _rows_with_seeds(good_row, seeds) -> list[dict]:
    out = []
    for s in seeds:
        params = {**{p: good_row[p] for p in PARAMETERS}, "seed": s}
        out.append({**good_row, **params, "key": point_key(params),
                    "point_seed": noise_seed(params)})
    return out


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_a_journal_of_good_and_bad_lines_keeps_exactly_the_good(good_row, data):
    n = data.draw(st.integers(1, 12))
    good = _rows_with_seeds(good_row, range(n))
    bad = [b"\xff\n", b"{}\n", b"[[[]]]\n", _line({**good_row, "rmse_px": 1.5}),
           b"x" * (MAX_JOURNAL_LINE_BYTES + 10) + b"\n"]
    lines = [_line(r) for r in good]
    for b in data.draw(st.lists(st.sampled_from(bad), max_size=6)):
        lines.insert(data.draw(st.integers(0, len(lines))), b)
    torn = data.draw(st.booleans())
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / JOURNAL
        path.write_bytes(b"".join(lines) + (b'{"half a row' if torn else b""))
        rows, problems = Journal(path).rows()
        said_torn = Journal(path).drop_torn_line()
        after = path.read_bytes()
    assert rows == {r["key"]: r for r in good}
    expected = [i + 1 for i, line in enumerate(lines) if line not in map(_line, good)]
    assert [int(p.split(" line ")[1].split(":")[0]) for p in problems] == expected
    assert all(p.startswith(f"{path} line ") for p in problems)
    assert (said_torn is not None) == torn and after == b"".join(lines)


def test_resume_recomputes_the_points_of_bad_rows_and_says_where(tmp_path, sweep_client):
    """The issue's rows: one missing a field ("error: 'sequence'"), one whose rmse_px is a
    number (an AttributeError traceback), and one not UTF-8: each named with its file, line
    and field, its point computed again, the results those of a clean sweep."""
    spec = load_spec(write_spec(tmp_path, "[sweep]\nsequences = [\"disk.toml\"]\n"
                                          "plane_times_us = [45, 90]\nseeds = [0, 1]\n"))
    out, said = tmp_path / "out", []
    def sweep(**how):
        return run_sweep(spec, out, configs=configs_of(spec), backend="numpy",
                         cluster=Cluster(client=sweep_client), progress=said.append, **how)

    clean = sweep()
    lines = (out / JOURNAL).read_bytes().splitlines(keepends=True)
    rows = [json.loads(line) for line in lines]
    missing = {k: v for k, v in rows[0].items() if k != "sequence"}
    lines[0] = _line(missing)
    lines[1] = _line({**rows[1], "rmse_px": 1.5})
    lines[2] = lines[2].replace(b'"disk.toml"', b'"disk\xff.toml"')
    (out / JOURNAL).write_bytes(b"".join(lines))
    said.clear()
    resumed = sweep(resume=True)
    assert resumed["computed"] == 3
    path = out / JOURNAL
    assert any(line.startswith(f"{path} line 1: sequence: missing") for line in said)
    assert any(line.startswith(f"{path} line 2: rmse_px: must be") for line in said)
    assert any(line.startswith(f"{path} line 3: not UTF-8 text (byte 0xff") for line in said)
    assert [reproducible(r) for r in resumed["points"]] == [reproducible(r)
                                                            for r in clean["points"]]
