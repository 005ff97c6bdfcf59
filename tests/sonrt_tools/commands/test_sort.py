"""`sonrt sort` against a real uvicorn server running the API over a scripted cell."""

from __future__ import annotations

import argparse
import io

import pytest

from schemas.executive import JobEvent
from services.executive.api import create_app
from services.executive.runner import JobRunner
from services.executive.store import JobStore
from sonrt.api_server import ApiServer
from sonrt.config import load_cell_config
from sonrt.credentials import ApiTokens
from sonrt_tools.commands.sort import add_sort_command, progress_bar
from tests.services.executive.fake_cell import FakeCell

HARD_CASE = ["G", "B", None, "R", None, None]


@pytest.fixture
def api(tmp_path, monkeypatch):
    """The API with its operator token made as the executive makes it, in a token home the command reads
    (as on one machine, with nothing configured)."""
    monkeypatch.setenv("SONRT_API_TOKEN_HOME", str(tmp_path / "api-token"))
    for variable in ("SONRT_API_TOKEN", "SONRT_API_TOKEN_FILE"):
        monkeypatch.delenv(variable, raising=False)
    cell = FakeCell(list(HARD_CASE))
    store = JobStore(tmp_path / "jobs.sqlite3")
    runner = JobRunner(cell, load_cell_config(), store, ("sorter",))
    server = ApiServer(create_app(runner, ApiTokens.for_server()), port=0).start()
    yield server, cell
    server.stop()
    runner.close()
    store.close()


def sort(*argv: str) -> tuple[int, str, str]:
    parser = argparse.ArgumentParser(prog="sonrt")
    add_sort_command(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["sort", *argv])
    out, err = io.StringIO(), io.StringIO()
    return args.func(args, out, err), out.getvalue(), err.getvalue()


def test_progress_bar():
    event = JobEvent(
        job_id="j",
        seq=3,
        kind="transition",
        from_phase="placing",
        to_phase="verifying_place",
        state="running",
        reason="",
        time=0.0,
        moves_done=1,
        moves_planned=4,
    )
    assert progress_bar(event, width=8) == "[##......] 1/4 moves  verifying_place"


def test_sort_follows_the_job_and_prints_the_result(api):
    server, cell = api
    code, out, err = sort("--target", "R,G,B,_,_,_", "--url", server.url)
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("job ") and lines[0].endswith(" queued")
    moves = [line for line in lines if line.startswith("move ")]
    assert moves[0].startswith("move 1/3: B slot 1 -> 2 (")
    assert len(moves) == 3
    assert "SUCCEEDED" in out and "final shelf    R,G,B,_,_,_" in out and "initial shelf  G,B,_,R,_,_" in out
    assert cell.shelf == ["R", "G", "B", None, None, None]


def test_sort_reports_a_refused_target(api):
    server, _ = api
    code, out, err = sort("--target", "R,G,Y,_,_,_", "--url", server.url)
    assert code == 2 and "422" in err and "'Y' is not a known class" in err and out == ""


def test_sort_without_an_executive_says_so():
    code, _, err = sort("--url", "http://127.0.0.1:9", "--timeout", "2")
    assert code == 1 and "cannot talk to the executive" in err


def test_sort_with_a_wrong_token_is_refused_with_the_reason(api, monkeypatch):
    server, cell = api
    monkeypatch.setenv("SONRT_API_TOKEN", "a-token-of-another-cell")
    code, out, err = sort("--url", server.url)
    assert code == 2 and "401" in err and "not one of the cell's" in err and out == ""
    assert cell.shelf == HARD_CASE
