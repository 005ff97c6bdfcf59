"""The conformance suites of the cell's device roles, one package each: tests/contract/arm (the arm
contract, docs/arm-contract.md) and tests/contract/camera (the camera's, docs/camera-contract.md).

Each is run against a running driver, named by its cell and router (`--arm-cell`, `--arm-connect`;
`--camera-cell`, `--camera-connect`), or, where none is named, against the sim_arm the arm's tests share
(tests/cell.py, reset first): one sim_arm for both suites and sim_arm's own service tests.
Either way a suite starts once its own role's liveliness token is on the bus (`sonrt/<cell>/arm/alive`,
`.../camera/alive`), not the process's: a real arm and a real camera are separate processes.

The options are declared here, not in the suites' own conftests: pytest reads the command line once,
with the conftests it loads at startup (those of the paths named and of their parents), so an option
declared in tests/contract/arm/conftest.py would be unknown to `pytest tests/contract --arm-cell X`.
Name the contract folder (or one below it) to give an option: `pytest tests --arm-cell X` does not load
this file before the command line is read.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import pytest

from schemas.interface import Role
from sonrt.bus import Liveliness, ServiceNode, open_session

ROLE_UP_S = 60.0  # how long a named driver's role token may take to appear


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("contract", "the device conformance suites (tests/contract)")
    for role, what in ((Role.ARM, "an arm driver"), (Role.CAMERA, "a camera driver")):
        group.addoption(
            f"--{role}-cell",
            default=None,
            help=f"the cell id of {what} already running, to check it (default: start sim_arm here)",
        )
        group.addoption(
            f"--{role}-connect",
            default=None,
            help=f"the Zenoh router {what} is on, e.g. tcp/10.0.0.5:7447 (default: the bus settings' router)",
        )


def pytest_configure(config: pytest.Config) -> None:
    for role in (Role.ARM, Role.CAMERA):
        if config.getoption(f"--{role}-connect") is not None and config.getoption(f"--{role}-cell") is None:
            raise pytest.UsageError(f"--{role}-connect names a router; name the driver's cell too (--{role}-cell)")


def role_node(request: pytest.FixtureRequest, role: Role) -> Iterator[ServiceNode]:
    """A node on the cell that fills `role`, once that role's liveliness token is on the bus: the named
    driver's (`--<role>-cell`, `--<role>-connect`), or the shared sim_arm's."""
    cell, endpoint = request.config.getoption(f"--{role}-cell"), request.config.getoption(f"--{role}-connect")
    if cell is None:
        shared = request.getfixturevalue("arm_cell")  # tests/cell.py: the sim_arm the arm's tests share
        shared.reset_cell()
        cell, endpoint = shared.started.cell, shared.started.endpoint
    with contextlib.ExitStack() as stack:
        node = ServiceNode(
            f"contract_{role}", session=open_session(connect=[endpoint] if endpoint else None), cell=cell
        )
        stack.callback(node.close)
        await_role(node, role)
        yield node


def await_role(node: ServiceNode, role: Role, timeout_s: float = ROLE_UP_S) -> None:
    """Block until `role`'s liveliness token is on the bus in `node`'s cell; fail saying so if it is not."""
    token = node.keys.alive(role)
    present = Liveliness(node.session, (token,))
    try:
        missing = present.wait({token}, timeout_s)
    finally:
        present.close()
    assert not missing, f"no {role} in cell {node.keys.cell!r}: {token} did not appear within {timeout_s:g} s"


@pytest.fixture(scope="package")
def arm_node(request: pytest.FixtureRequest) -> Iterator[ServiceNode]:
    yield from role_node(request, Role.ARM)


@pytest.fixture(scope="package")
def camera_node(request: pytest.FixtureRequest) -> Iterator[ServiceNode]:
    yield from role_node(request, Role.CAMERA)
