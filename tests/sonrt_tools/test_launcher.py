"""`sonrt up` and `sonrt run` as a user runs them: real processes on a real Zenoh router."""

from __future__ import annotations

import os
import re
import signal
import time

import pytest

from schemas.keys import Keys
from schemas.sorter import PlanReply, PlanRequest
from sonrt.bus import RequestFailed, open_session, request, wait_for_services
from sonrt.config import DEFAULT_CELL_CONFIG
from sonrt_tools.runner import SHUTDOWN_GRACE_S
from tests.cell import cell_config_with
from tests.conftest import free_tcp_endpoint

pytestmark = pytest.mark.e2e


def test_up_starts_the_sorter_serves_plans_and_stops_on_sigint(launched):
    endpoint = free_tcp_endpoint()
    cell = launched(["up", "sorter", "--listen", endpoint], env={"SONRT_CELL": "launchtest"})
    cell.expect(r"^sonrt: router on tcp/127\.0\.0\.1:\d+ \(OPEN: no credentials")  # the first line says the bus is open
    cell.expect(r"^sorter\s+up \(pid \d+")
    cell.expect(r"all services up")

    session = open_session(connect=[endpoint])
    try:
        keys = Keys("launchtest")
        req = PlanRequest(current=["G", "B", None, "R", None, None], target=["R", "G", "B", None, None, None])
        reply = request(session, keys.sorter_plan, req, PlanReply)
        assert reply.feasible and reply.num_moves == reply.lower_bound == 3
        for bad in (b"{", b'{"current": ["R"], "target": ["R", "G"]}', b'{"current": 5}'):
            replies = list(session.get(keys.sorter_plan, payload=bad, timeout=5))
            assert len(replies) == 1 and replies[0].err is not None
        assert request(session, keys.sorter_plan, req, PlanReply).num_moves == 3
    finally:
        session.close()

    started = time.monotonic()
    cell.process.send_signal(signal.SIGINT)
    assert cell.process.wait(timeout=10) == 0
    assert time.monotonic() - started < 10
    cell.expect(r"sonrt: stopped", timeout_s=1)


def test_health_says_which_services_are_alive(launched):
    import subprocess
    import sys

    endpoint = free_tcp_endpoint()
    cell = launched(["up", "sorter", "--listen", endpoint], env={"SONRT_CELL": "healthtest"})
    cell.expect(r"all services up")
    env = dict(os.environ, SONRT_ZENOH_CONNECT=endpoint, SONRT_CELL="healthtest")
    health = [sys.executable, "-m", "sonrt_tools.cli", "health"]
    alive = subprocess.run(health + ["sorter"], capture_output=True, text=True, env=env, timeout=60)
    assert alive.returncode == 0 and "sorter      alive" in alive.stdout
    missing = subprocess.run(health + ["sorter", "motion"], capture_output=True, text=True, env=env, timeout=60)
    assert missing.returncode == 1 and "motion      MISSING" in missing.stdout


def _plans(endpoint: str, cell: str) -> int:
    session = open_session(connect=[endpoint])
    try:
        req = PlanRequest(current=["G", "B", None, "R", None, None], target=["R", "G", "B", None, None, None])
        return request(session, Keys(cell).sorter_plan, req, PlanReply).num_moves
    finally:
        session.close()


def test_up_restarts_a_child_killed_twice_and_it_serves_again(launched):
    endpoint = free_tcp_endpoint()
    env = {"SONRT_CELL": "restarttest", "SONRT_UP_RESTART_BACKOFF_S": "0.2"}
    cell = launched(["up", "sorter", "--listen", endpoint], env=env)
    pid = int(cell.expect(r"^sorter\s+up \(pid (\d+)").group(1))
    cell.expect(r"all services up")
    for restart in (1, 2):
        os.kill(pid, signal.SIGKILL)
        cell.expect(r"^sorter\s+DIED: killed by signal 9", timeout_s=10)
        cell.expect(
            rf"^sorter\s+restarting sorter in {0.2 * 2 ** (restart - 1):.1f} s \(restart {restart} of at most 5 within 60 s\)"
        )
        again = cell.expect(rf"^sorter\s+up again \(pid (\d+), restart {restart}", timeout_s=60)
        assert int(again.group(1)) != pid
        pid = int(again.group(1))
        assert _plans(endpoint, "restarttest") == 3
    assert cell.process.poll() is None  # the cell runs on
    cell.process.send_signal(signal.SIGINT)
    assert cell.process.wait(timeout=10) == 0


def test_up_stops_the_cell_when_a_child_keeps_dying_and_says_why(launched):
    env = {"SONRT_UP_MAX_RESTARTS": "1", "SONRT_UP_RESTART_BACKOFF_S": "0"}
    cell = launched(["up", "sorter", "--listen", free_tcp_endpoint()], env=env)
    pid = int(cell.expect(r"^sorter\s+up \(pid (\d+)").group(1))
    cell.expect(r"all services up")
    os.kill(pid, signal.SIGKILL)
    pid = int(cell.expect(r"^sorter\s+up again \(pid (\d+), restart 1", timeout_s=60).group(1))
    os.kill(pid, signal.SIGKILL)
    cell.expect(r"^sorter\s+DIED: killed by signal 9", timeout_s=10)
    cell.expect(r"^sorter\s+sorter died 2 times within 60 s: stopping the cell")
    assert cell.process.wait(timeout=10) == 1


def test_up_starts_the_drivers_the_cell_config_names_in_place_of_sim_arm(launched, tmp_path):
    config = cell_config_with(tmp_path, robot="fr3", drivers={"arm": "franka", "camera": "realsense"})
    cell = launched(
        ["up", "--listen", free_tcp_endpoint()], env={"SONRT_CELL": "drivers", "SONRT_CELL_CONFIG": str(config)}
    )
    cell.expect(r"cell drivers, starting franka, realsense, perception, sorter, motion, executive, recorder$")
    cell.process.send_signal(signal.SIGINT)
    cell.process.wait(timeout=30)


def test_up_refuses_a_cell_config_that_mixes_sim_arm_with_a_driver(tmp_path):
    import subprocess
    import sys

    config = tmp_path / "cell.yaml"
    config.write_text(DEFAULT_CELL_CONFIG.read_text().replace("camera: sim_arm", "camera: realsense"))
    up = subprocess.run(
        [sys.executable, "-m", "sonrt_tools.cli", "up", "--listen", free_tcp_endpoint()],
        env=dict(os.environ, SONRT_CELL_CONFIG=str(config)),
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert up.returncode == 2 and up.stdout == "", up.stdout  # nothing started
    assert up.stderr.startswith("sonrt up: the cell config: ")
    assert "sim_arm is the arm and the camera of one simulated world" in up.stderr, up.stderr


def test_up_refuses_an_unknown_service(launched):
    cell = launched(["up", "no_such_service", "--listen", free_tcp_endpoint()])
    assert cell.process.wait(timeout=30) == 2


@pytest.mark.parametrize("listen", ["tcp/0.0.0.0:7447", "tcp/[::]:7447", "tcp/192.168.1.20:7447"])
def test_up_refuses_an_open_bus_other_hosts_can_reach(launched, listen):
    cell = launched(["up", "sorter", "--listen", listen])
    assert cell.process.wait(timeout=30) == 2
    cell.expect(r"refusing an open bus on .* use --secure")


def test_run_serves_against_an_external_router_and_exits_on_sigterm(router_endpoint, launched):
    service = launched(["run", "sorter"], env={"SONRT_ZENOH_CONNECT": router_endpoint, "SONRT_CELL": "runtest"})
    observer = open_session(connect=[router_endpoint])
    try:
        keys = Keys("runtest")
        assert wait_for_services(observer, keys, {"sorter"}, timeout_s=60) == set()
        with pytest.raises(RequestFailed) as info:
            request(observer, keys.sorter_plan, None, PlanReply)
        assert info.value.kind == "invalid_request"
        service.process.send_signal(signal.SIGTERM)
        assert service.process.wait(timeout=10) == 0
    finally:
        observer.close()


def _wait_exit(pid: int, timeout_s: float) -> bool:
    """Wait for a process that is not our child to exit (a pidfd becomes readable when it does)."""
    import select

    try:
        fd = os.pidfd_open(pid)
    except ProcessLookupError:
        return True
    try:
        return bool(select.select([fd], [], [], timeout_s)[0])
    finally:
        os.close(fd)


def test_services_do_not_outlive_a_killed_launcher(launched):
    cell = launched(["up", "sorter", "--listen", free_tcp_endpoint()])
    pid = int(cell.expect(r"^sorter\s+up \(pid (\d+)").group(1))
    cell.expect(r"all services up")
    cell.process.kill()
    cell.process.wait()
    # SIGTERM from the kernel; a session close that waits on the dead router is cut at the grace time. (This
    # failed now and then: the signal handler deadlocked on the stop Event's lock, and later, 4 runs of 105 under
    # load, the signal landed on a thread other than the main one and its handler never ran; sonrt_tools/signals.py.)
    exited = _wait_exit(pid, timeout_s=SHUTDOWN_GRACE_S + 10)
    if not exited:
        os.kill(pid, signal.SIGKILL)  # it must not outlive the test either
    assert exited, "the sorter outlived its launcher"


def signal_burst(pid: int, count: int = 300) -> None:
    """SIGTERM `count` times as fast as it goes: a second signal while the first's handler runs (a stop
    Event's lock held) is what deadlocked a service."""
    for _ in range(count):
        try:
            os.kill(pid, signal.SIGTERM)
        except ProcessLookupError:
            return


def test_a_burst_of_sigterm_stops_a_service_and_the_launcher(router_endpoint, launched):
    service = launched(["run", "sorter"], env={"SONRT_ZENOH_CONNECT": router_endpoint, "SONRT_CELL": "bursttest"})
    observer = open_session(connect=[router_endpoint])
    try:
        assert wait_for_services(observer, Keys("bursttest"), {"sorter"}, timeout_s=60) == set()
    finally:
        observer.close()
    signal_burst(service.process.pid)
    # ended (the late signals of the burst may land after Python gave SIGTERM its default action at exit)
    assert service.process.wait(timeout=SHUTDOWN_GRACE_S + 10) in (0, -signal.SIGTERM)

    cell = launched(["up", "sorter", "--listen", free_tcp_endpoint()])
    pid = int(cell.expect(r"^sorter\s+up \(pid (\d+)").group(1))
    cell.expect(r"all services up")
    signal_burst(cell.process.pid)
    assert cell.process.wait(timeout=SHUTDOWN_GRACE_S + 10) in (0, -signal.SIGTERM)
    assert _wait_exit(pid, timeout_s=SHUTDOWN_GRACE_S + 10)


def test_up_stops_cleanly_when_nobody_reads_its_output(tmp_path):
    """`sonrt up | head`: the reader gone, a SIGTERM still stops the cell and the launcher (its status lines
    then fail with EPIPE, which once skipped the router's close and left the launcher hung at exit)."""
    import subprocess

    from tests.conftest import SONRT

    cell = subprocess.Popen(
        [*SONRT, "up", "sorter", "--listen", free_tcp_endpoint()],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, SONRT_CELL="pipetest"),
    )
    try:
        pids, lines = [], []
        for line in cell.stdout:
            lines.append(line.rstrip())
            if found := re.match(r"^sorter\s+up \(pid (\d+)", line):
                pids.append(int(found.group(1)))
            if "all services up" in line:
                break
        cell.stdout.close()  # the reader goes away, as `head` does
        cell.send_signal(signal.SIGTERM)
        cell.wait(timeout=SHUTDOWN_GRACE_S + 10)  # TimeoutExpired if it hangs, as it did
        assert pids, f"no sorter came up; the launcher said: {lines}"
        assert _wait_exit(pids[0], timeout_s=SHUTDOWN_GRACE_S + 10)
    finally:
        if cell.poll() is None:
            cell.kill()
            cell.wait()
