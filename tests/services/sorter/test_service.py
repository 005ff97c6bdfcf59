"""The sorter as a user runs it: a real process behind `sonrt up sorter`, queried over Zenoh."""

from __future__ import annotations

import pytest

from schemas.keys import Keys
from schemas.sorter import PlanReply, PlanRequest
from sonrt.bus import RequestFailed, request
from tests.conftest import running_cell

pytestmark = pytest.mark.e2e


@pytest.fixture(scope="module")
def sorter_session():
    with running_cell(["sorter"], "sortertest") as session:
        yield session


KEY = Keys("sortertest").sorter_plan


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
