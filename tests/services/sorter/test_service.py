"""The sorter as a user runs it, queried over Zenoh: a real process of the whole cell the end-to-end tests
share (tests/cell.py), and a pool of two sorters serving a fleet of two cells."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from schemas.fleet import FleetCell, FleetConfig, ServiceStats, StatsQuery
from schemas.keys import Keys, pool_stats
from schemas.sorter import PlanReply, PlanRequest
from sonrt.bus import RequestFailed, encode, request, wait_for_services
from sonrt.fleet import write_fleet
from tests.cell import WHOLE

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def sorter_session(whole_cell):
    session = whole_cell.started.session()
    try:
        yield session
    finally:
        session.close()


KEY = Keys(WHOLE).sorter_plan


def test_paper_hard_case_in_three_moves(sorter_session):
    req = PlanRequest(current=["G", "B", None, "R", None, None], target=["R", "G", "B", None, None, None])
    reply = request(sorter_session, KEY, req, PlanReply)
    assert reply.feasible and reply.num_moves == reply.lower_bound == 3
    assert [(m.item, m.src, m.dst) for m in reply.moves] == [("B", 1, 2), ("G", 0, 1), ("R", 3, 0)]
    paper = request(sorter_session, KEY, req.model_copy(update={"strategy": "paper"}), PlanReply)
    assert paper.num_moves == 5 and paper.lower_bound == 3


def test_infeasible_is_an_answer_not_an_error(sorter_session):
    req = PlanRequest(current=["R", "R", "G", "B", "G", "B"], target=["R", "G", "B", "R", "G", "B"])  # full shelf
    reply = request(sorter_session, KEY, req, PlanReply)
    assert not reply.feasible and reply.moves == [] and reply.reason


@pytest.mark.parametrize(
    "payload, words",
    [
        (b"not json", "not valid"),
        (b'{"current": ["R", null], "target": ["R"]}', "current has 2 slots, target 1"),
        (b'{"current": ["*", null], "target": ["R", null]}', "allowed in target only"),
        (b'{"current": ["R"], "target": ["R"], "strategy": "fastest"}', "strategy"),
    ],
)
def test_malformed_requests_get_error_replies_and_it_keeps_serving(sorter_session, payload, words):
    replies = list(sorter_session.get(KEY, payload=payload, timeout=5))
    assert len(replies) == 1 and replies[0].err is not None
    assert words in replies[0].err.payload.to_bytes().decode()
    still = PlanRequest(current=["G", None], target=[None, "G"], slot_positions=[(0, 0, 0), (1, 0, 0)])
    reply = request(sorter_session, KEY, still, PlanReply)
    assert reply.num_moves == 1 and reply.travel_m == pytest.approx(1.0)


def test_wrong_shelf_size_without_positions_is_invalid(sorter_session):
    with pytest.raises(RequestFailed) as info:
        request(sorter_session, KEY, PlanRequest(current=["R", None], target=[None, "R"]), PlanReply)
    assert info.value.kind == "invalid_request" and "slot_positions" in info.value.message


THREE_ROWS = Path(__file__).resolve().parents[2] / "data" / "three_rows.yaml"
SIX = PlanRequest(current=["G", "B", None, "R", None, None], target=["R", "G", "B", None, None, None])
NINE = PlanRequest(
    current=["G", "B", None, "R", None, None, None, None, None],
    target=["R", "G", "B", None, None, None, None, None, None],
)


def answers(session, key: str, message) -> list:
    """Every reply to one query (ok or error), to see how many servers answered."""
    payload, encoding = encode(message)
    return list(session.get(key, payload=payload, encoding=encoding, timeout=5.0))


@pytest.fixture(scope="module")
def sorter_pool(tmp_path_factory):
    """A fleet of two cells, `sixslots` (the packaged shelf) and `nineslots` (three rows), served by a pool of
    two sorters: `sonrt up sorter` is member 0 (the first cell), a second `sonrt run sorter` member 1."""
    from sonrt_tools.harness import started_cell

    folder = tmp_path_factory.mktemp("pool")
    fleet = write_fleet(
        FleetConfig(cells=[FleetCell(id="sixslots"), FleetCell(id="nineslots", cell_config=THREE_ROWS)]),
        folder / "fleet.yaml",
    )
    env = {"SONRT_FLEET_CONFIG": str(fleet), "SONRT_FLEET_POOL_SIZE": "2", "SONRT_FLEET_POOL_INDEX": "0"}
    with started_cell(folder, ["sorter"], cell="sixslots", env=env) as cell:
        member = subprocess.Popen(
            [sys.executable, "-m", "sonrt_tools.cli", "run", "sorter"],
            env={**cell.env, "SONRT_ZENOH_CONNECT": cell.endpoint, "SONRT_FLEET_POOL_INDEX": "1"},
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        session = cell.session()
        try:
            assert not wait_for_services(session, Keys("nineslots"), {"sorter"}, timeout_s=60), (
                "pool member 1 did not come up"
            )
            yield session
        finally:
            session.close()
            member.send_signal(signal.SIGTERM)
            member.wait(15)


def test_a_shared_sorter_pool_answers_each_cell_once_with_its_own_shelf(sorter_pool):
    six, nine = Keys("sixslots").sorter_plan, Keys("nineslots").sorter_plan
    (reply,) = answers(sorter_pool, six, SIX)  # one server per cell, not one per pool member
    assert PlanReply.model_validate_json(reply.ok.payload.to_bytes()).num_moves == 3
    (reply,) = answers(sorter_pool, nine, NINE)
    assert PlanReply.model_validate_json(reply.ok.payload.to_bytes()).num_moves == 3
    with pytest.raises(RequestFailed) as wrong:  # the nine-slot shelf is not sixslots' shelf
        request(sorter_pool, six, NINE, PlanReply)
    assert wrong.value.kind == "invalid_request" and "9 slots" in wrong.value.message
    with pytest.raises(RequestFailed) as unknown:
        request(sorter_pool, Keys("nocell").sorter_plan, SIX, PlanReply)
    assert unknown.value.kind == "unknown_cell" and "sixslots, nineslots" in unknown.value.message


def test_each_pool_member_reports_its_share_and_its_queue(sorter_pool):
    first = request(sorter_pool, pool_stats("sorter", 0), StatsQuery(), ServiceStats)
    second = request(sorter_pool, pool_stats("sorter", 1), StatsQuery(), ServiceStats)
    assert (first.cells, second.cells) == (["sixslots"], ["nineslots"])
    assert first.pool_size == second.pool_size == 2
    assert first.queues["sorter/plan"].requests >= 2 and second.queues["sorter/plan"].requests >= 1
