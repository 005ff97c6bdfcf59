"""The arm contract's conformance suite: against a running driver (`--arm-cell`, `--arm-connect`), or
against the sim_arm the arm's tests share (tests/cell.py, reset first) when none is named."""

from __future__ import annotations

import contextlib

import pytest

from sonrt.bus import ServiceNode, open_session


def pytest_addoption(parser):
    parser.addoption(
        "--arm-cell", default=None, help="the cell id of a running arm driver to check (default: start sim_arm)"
    )
    parser.addoption("--arm-connect", default=None, help="the Zenoh router it is on, e.g. tcp/10.0.0.5:7447")


@pytest.fixture(scope="package")
def arm_node(request):
    cell, endpoint = request.config.getoption("--arm-cell"), request.config.getoption("--arm-connect")
    with contextlib.ExitStack() as stack:
        if cell is None:
            shared = request.getfixturevalue("arm_cell")
            shared.reset_cell()
            cell, endpoint = shared.started.cell, shared.started.endpoint
        node = ServiceNode("contract", session=open_session(connect=[endpoint] if endpoint else None), cell=cell)
        stack.callback(node.close)
        yield node
