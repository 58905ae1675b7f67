"""Red team, class "messages that point to the wrong fix" (issue 28): where an exception of a
lower layer is re-worded, the words name the cause the user can act on.

- a file another process holds open for writing is "in use by another process (pid)", not
  "truncated or damaged", for sequence files and run files;
- a photon budget a bench config cannot be scaled to blames the budget, not the PMT gain the
  scaling derived from it;
- a --hardware socket:// URL of any host and port, with any ?options, gives a sensible
  "hardware spec" line or works (an IPv6 literal in brackets), never pyserial's unformatted
  "'debug|info|warning|error'".
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from dmdbench.controller.run_file import RunFileError, RunWriter, read_run
from dmdbench.sequences.sequence_file import SequenceFileError, read_sequence
from hypothesis import given, settings
from hypothesis import strategies as st

from dmdbench.hardware import open_port, parse_hardware_spec
from tests.paths import REPO_ROOT

ROOT = REPO_ROOT


def _hold_open(path: Path):
    """A process that holds ``path`` open for writing (HDF5's file lock), until killed."""
    code = textwrap.dedent(f"""
        import sys, time, h5py
        f = h5py.File({str(path)!r}, "a")
        print("open", flush=True)
        time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            env={k: v for k, v in os.environ.items()
                                 if k != "HDF5_USE_FILE_LOCKING"})
    assert proc.stdout.readline().strip() == "open"
    return proc


def _run_file(path):
    with RunWriter(path, config_toml="[run]\n", patterns_binary=np.zeros((3, 2, 8)),
                   patterns_scale=np.array([1.0, 256.0, 256.0])) as w:
        w.append(intensities=[1.0, 2.0, 3.0])
    return path


def _sequence_file(path):
    import h5py

    with h5py.File(path, "w") as f:
        f.attrs["format"] = "dmdbench.sequence"
    return path


@pytest.mark.parametrize("kind", ["run", "sequence"])
def test_a_file_held_open_by_another_writer_is_in_use_not_damaged(tmp_path, kind):
    path = (_run_file if kind == "run" else _sequence_file)(tmp_path / f"{kind}.h5")
    holder = _hold_open(path)
    try:
        with pytest.raises((RunFileError, SequenceFileError)) as caught:
            (read_run if kind == "run" else read_sequence)(path)
    finally:
        holder.kill()
        holder.wait()
    text = str(caught.value)
    assert "in use by another process" in text and f"pid {holder.pid}" in text, text
    assert "damaged" not in text and "\n" not in text


@pytest.mark.parametrize("photons", [1e-6, 1e-300, 1e-12, 1e30])
def test_a_budget_the_config_cannot_be_scaled_to_blames_the_budget(photons):
    from dmdbench.bench.config import load_config

    from dmdbench.workflows.tradeoff import config_for

    inner = np.full((4, 3), 1000.0)
    try:
        config_for(load_config("paper"), photons, inner, "alp_binary_topdown")
    except ValueError as exc:
        text = str(exc)
        assert text.startswith("photon budget") and "--photons" in text, text
        assert "\n" not in text
    # else: a budget the config can take (nothing to blame)


_HOSTS = st.one_of(st.sampled_from(["127.0.0.1", "localhost", "[::1]", "::1", "[::ffff:1.2.3.4]",
                                    "", "[", "]", "a b", "[::1", "host.example"]),
                   st.text(alphabet="abc:[]%.1-_", max_size=12))
_PORTS = st.one_of(st.integers(-5, 70_000).map(str), st.sampled_from(["", "x", "5000x", "0"]))
_QUERIES = st.one_of(st.just(""), st.sampled_from(["?logging=debug", "?logging=loud",
                                                   "?foo=1", "?logging", "?timeout=2"]),
                     st.text(alphabet="?=&abcdlogin", max_size=12).map(lambda q: "?" + q))


@settings(max_examples=300, deadline=None)
@given(scheme=st.sampled_from(["socket", "rfc2217"]), host=_HOSTS, port=_PORTS, query=_QUERIES,
       single=st.booleans())
def test_any_socket_url_is_parsed_or_refused_in_one_sensible_line(scheme, host, port, query,
                                                                   single):
    url = f"{scheme}://{host}:{port}{query}"
    spec = url if single else f"projector={url},pattern_dmd=/dev/null,detector=/dev/null"
    try:
        urls = parse_hardware_spec(spec)
    except ValueError as exc:
        text = str(exc)
        assert text.startswith("hardware spec") and "\n" not in text
        assert "'debug|info|warning|error'" not in text
        return
    for value in urls.values():  # what is accepted, pyserial can parse
        if value.startswith(("socket://", "rfc2217://")):
            from urllib.parse import urlsplit

            split = urlsplit(value)
            assert split.hostname and 1 <= split.port <= 65535


def test_an_ipv6_literal_works_end_to_end():
    try:
        server = socket.socket(socket.AF_INET6)
        server.bind(("::1", 0))
    except OSError:
        pytest.skip("no IPv6 loopback here")
    server.listen(3)
    port = server.getsockname()[1]
    with server:
        urls = parse_hardware_spec(f"socket://[::1]:{port}")
        assert urls["projector"] == f"socket://[::1]:{port}"
        link = open_port(urls["projector"])
        peer, _ = server.accept()
        with link, peer:
            link.write(b"*IDN?\n")
            assert peer.recv(16) == b"*IDN?\n"


def test_the_cli_says_what_is_wrong_with_a_hardware_url(tmp_path):
    done = subprocess.run([sys.executable, "-m", "dmdbench.cli", "run", "--sequence",
                           "static-disk", "--hardware", "socket://::1:5000", "-o",
                           str(tmp_path / "r.h5")], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert "brackets" in done.stderr and "debug|info" not in done.stderr
    assert not list(tmp_path.iterdir())
