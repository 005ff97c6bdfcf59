"""Fixtures shared by the whole suite: a free loopback endpoint and a real embedded Zenoh router."""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session", autouse=True)
def no_calibration_from_the_user(tmp_path_factory):
    """Every service a test starts reads and writes its camera calibration in a throw-away folder: a
    calibration in the user's ~/.sonrt (or one a test wrote) must never change what another test sees."""
    before = os.environ.get("SONRT_CALIBRATION")
    os.environ["SONRT_CALIBRATION"] = str(tmp_path_factory.mktemp("calibration") / "calibration.json")
    yield
    if before is None:
        os.environ.pop("SONRT_CALIBRATION", None)
    else:
        os.environ["SONRT_CALIBRATION"] = before


def free_tcp_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


@pytest.fixture
def router_endpoint():
    """A real router session (as `sonrt up` runs it) on a free port; yields its endpoint."""
    from sonrt.bus import open_session

    endpoint = free_tcp_endpoint()
    router = open_session("router", listen=[endpoint])
    try:
        yield endpoint
    finally:
        router.close()


SONRT = [sys.executable, "-m", "sonrt_tools.cli"]


class Launched:
    """A `sonrt` process whose stdout lines are read on a thread, so waits have deadlines."""

    def __init__(self, args: list[str], env: dict | None = None):
        self.process = subprocess.Popen(
            SONRT + args,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=dict(os.environ, **(env or {})),
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line.rstrip())

    def expect(self, pattern: str, timeout_s: float = 60.0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        seen = []
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            seen.append(line)
            match = re.search(pattern, line)
            if match:
                return match
        raise AssertionError(f"no line matching {pattern!r} within {timeout_s} s; saw {seen}")

    def stop(self) -> None:
        """As a user's Ctrl-C: the launcher stops its services itself; SIGKILL only if it does not in time."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()


@pytest.fixture
def launched():
    started: list[Launched] = []

    def start(args, env=None):
        started.append(Launched(args, env))
        return started[-1]

    yield start
    for item in started:
        item.stop()


@contextlib.contextmanager
def running_cell(services: list[str], cell: str, ready_timeout_s: float = 180.0, env: dict | None = None):
    """`sonrt up SERVICES` through the one harness (`sonrt_tools.harness.started_cell`: free ports, throw-away
    files, ready on liveliness), and a client session on its router, which it yields."""
    from sonrt_tools.harness import started_cell

    with (
        tempfile.TemporaryDirectory(prefix="sonrt-cell-") as workdir,
        started_cell(Path(workdir), services, cell=cell, env=env, ready_timeout_s=ready_timeout_s) as started,
    ):
        session = started.session()
        try:
            yield session
        finally:
            session.close()


@pytest.fixture(scope="session")
def whole_cell():
    """The whole cell the end-to-end tests share (tests/cell.py: every service, default settings), as the
    last test left it: a test resets it (`whole_cell.reset_cell()`) before it drives it."""
    from tests.cell import SHARED

    yield SHARED["whole_cell"].get()
    SHARED["whole_cell"].close()


@pytest.fixture(scope="session")
def arm_cell():
    """The sim_arm the arm's tests share (tests/cell.py), as the last test left it."""
    from tests.cell import SHARED

    yield SHARED["arm_cell"].get()
    SHARED["arm_cell"].close()


# each shared cell, and the fixtures that need it (the contracts' `arm_node` and `camera_node` ask for it only when
# no driver is named)
SHARED_CELLS = {"whole_cell": ("whole_cell",), "arm_cell": ("arm_cell", "arm_node", "camera_node")}
_LAST_USER: dict[str, str] = {}  # shared cell -> the node id of the last test of its modules


def _module(item) -> str:
    return item.nodeid.split("::")[0]


def _users(items: list, cell: str) -> set[str]:
    """The modules with a test that needs the shared cell `cell`."""
    return {_module(item) for item in items if set(SHARED_CELLS[cell]) & set(item.fixturenames)}


def _together(items: list, cell: str) -> list:
    """The modules that use the shared cell `cell`, run one after another where the first of them was
    (each in its own order), so that the cell is started once and stopped once they are done."""
    users = _users(items, cell)
    if not users:
        return items
    first = next(k for k, item in enumerate(items) if _module(item) in users)
    rest = [item for item in items if _module(item) not in users]
    return rest[:first] + [item for item in items if _module(item) in users] + rest[first:]


def pytest_collection_modifyitems(session, config, items):
    """The tests of each shared cell one module after another; the Docker tests last, so that their image
    builds in the background meanwhile."""
    for cell in SHARED_CELLS:
        items[:] = _together(items, cell)
    docker = [item for item in items if item.get_closest_marker("docker")]
    if docker:
        items[:] = [item for item in items if not item.get_closest_marker("docker")] + docker


def pytest_collection_finish(session):
    for cell in SHARED_CELLS:  # the final selection, after any -k or -m
        users = _users(session.items, cell)
        for item in session.items:
            if _module(item) in users:
                _LAST_USER[cell] = item.nodeid  # the last test of the last module that uses it
    if any(item.get_closest_marker("docker") for item in session.items):
        from tests.docker_stack import start_image_build

        start_image_build()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item, nextitem):
    """A shared cell stops once the last test that needs it (and its module's fixtures) is done, not at
    the end of the session: idle, it would take CPU from every test after it."""
    yield
    for cell, last in _LAST_USER.items():
        if item.nodeid == last:
            from tests.cell import SHARED

            SHARED[cell].close()


def pytest_terminal_summary(terminalreporter):
    from tests.figures import FIGURES

    if FIGURES:
        terminalreporter.section("figures measured by this run")
        for name, figure in FIGURES.items():
            terminalreporter.write_line(f"{name}: {figure}")
