"""The arm contract's conformance suite: against a running driver (`--arm-cell`, `--arm-connect`), or
against sim_arm started here (`sonrt up sim_arm` on a free port) when none is named."""

from __future__ import annotations

import pytest

from sonrt.bus import ServiceNode, open_session
from tests.conftest import Launched, free_tcp_endpoint

CELL = "contract"


def pytest_addoption(parser):
    parser.addoption("--arm-cell", default=None, help="the cell id of a running arm driver to check (default: start sim_arm)")
    parser.addoption("--arm-connect", default=None, help="the Zenoh router it is on, e.g. tcp/10.0.0.5:7447")


@pytest.fixture(scope="session")
def arm_node(request):
    cell, endpoint = request.config.getoption("--arm-cell"), request.config.getoption("--arm-connect")
    launched = None
    if cell is None:
        cell, endpoint = CELL, free_tcp_endpoint()
        launched = Launched(["up", "sim_arm", "--listen", endpoint], env={"SONRT_CELL": cell})
        launched.expect(r"all services up", timeout_s=120)
    node = ServiceNode("contract", session=open_session(connect=[endpoint] if endpoint else None), cell=cell)
    try:
        yield node
    finally:
        node.close()
        if launched is not None:
            launched.stop()
