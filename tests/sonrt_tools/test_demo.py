"""The README's main command, `sonrt demo`, as a user runs it: the whole cell sorts a random layout."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest

from tests.conftest import free_tcp_endpoint

pytestmark = pytest.mark.e2e


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def test_demo_sorts_a_seeded_random_layout_and_prints_the_result(tmp_path):
    env = dict(
        os.environ,
        SONRT_CELL="demotest",
        SONRT_API_PORT=str(_free_port()),
        SONRT_EXECUTIVE_DB=str(tmp_path / "jobs.sqlite3"),
        SONRT_RECORDINGS_DIR=str(tmp_path / "recordings"),
        HOME=str(tmp_path),  # the demo keeps its log (and any default file) in ~/.sonrt: not the user's here
    )
    result = subprocess.run(
        [sys.executable, "-m", "sonrt_tools.cli", "demo", "--seed", "11", "--listen", free_tcp_endpoint()],
        capture_output=True,
        text=True,
        timeout=400,
        env=env,
    )
    out = result.stdout
    assert result.returncode == 0, out + result.stderr[-3000:]
    assert "sonrt demo: seed 11" in out and "books placed at random:" in out
    assert ": SUCCEEDED" in out and "final shelf    R,G,B,_,_,_" in out
    assert "sonrt demo: the cell is stopped" in out
    # quiet: the moves and the result, not the launcher's status lines nor the services' INFO lines
    assert "move 1/" in out and " up (pid " not in out and " INFO " not in out and "sonrt: stopped" not in out
    assert out.count("logs are in") == 1
    assert list((tmp_path / "recordings").glob("*/*.rrd")), "the recorder wrote no recording of the job"
    log = (tmp_path / ".sonrt" / "demo" / "cell.log").read_text()
    assert (
        " INFO " in log
        and "sonrt.executive" in log
        and f"logs are in {tmp_path / '.sonrt' / 'demo' / 'cell.log'}" in out
    )
