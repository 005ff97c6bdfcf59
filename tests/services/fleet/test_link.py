"""The fleet link turns a cell's error reply into the status the cell's own REST API answers with, from the
one table (schemas/errors.py); a kind the table lacks (a newer cell) is 502 and logged, never a silent 503."""

from __future__ import annotations

import logging

import pytest

from schemas.executive import JobAccepted, SortRequest
from schemas.interface import SERVICE_ROLES
from services.fleet.link import CellRefused, FleetLink
from services.fleet.state import FleetState
from sonrt.bus import RequestFailed


class Node:
    """Every request answered with an error reply of `kind`."""

    def __init__(self, kind: str):
        self.kind = kind

    def ask(self, endpoint, message, timeout_s=None, cell=None):
        raise RequestFailed(self.kind, "refused")


def link_answering(kind: str) -> FleetLink:
    link = FleetLink.__new__(FleetLink)  # no bus: only what _ask needs
    link.node, link.state = Node(kind), FleetState(["a"])
    for role in SERVICE_ROLES:  # every liveliness token of cell a present: not lost
        link.state.token("a", role, True)
    return link


@pytest.mark.parametrize(
    ("kind", "status"),
    [
        ("invalid_target", 422),
        ("invalid_request", 422),
        ("busy", 409),
        ("already_finished", 409),
        ("not_found", 404),
        ("unavailable", 503),
        ("timeout", 503),
        ("internal", 503),
    ],
)
def test_a_cells_refusal_keeps_its_status(kind, status):
    with pytest.raises(CellRefused) as refused:
        link_answering(kind).sort("a", SortRequest())
    assert refused.value.status == status and str(refused.value) == "cell a: refused"


def test_a_kind_the_table_lacks_is_502_with_its_name_in_the_log(caplog):
    with caplog.at_level(logging.WARNING), pytest.raises(CellRefused) as refused:
        link_answering("from_a_newer_cell").sort("a", SortRequest())
    assert refused.value.status == 502
    assert "'from_a_newer_cell'" in caplog.text


def test_an_answer_is_passed_on():
    link = link_answering("busy")
    link.node.ask = lambda endpoint, message, timeout_s=None, cell=None: JobAccepted(job_id="j", state="queued")
    assert link.sort("a", SortRequest()).job_id == "j"
