"""docker-compose.yml for real: the image built as a user builds it (scripts/docker-build.sh, no registry
needed), the stack started as a user starts it (scripts/docker-up.sh) on a Docker engine, a sort over the
published REST port, and faults across containers: a container killed mid-job, the arm cut off from the
network mid-motion, the router restarted; 0 jobs lost in every one.

Where no Docker engine is (a laptop), these are skipped with the reason; under CI=true a missing engine
fails them instead. The simulator is paced in real time here, as a real arm is, so that a fault lands
mid-motion. Figures (build time, recovery times) are printed at the end of the run."""

from __future__ import annotations

import os
import threading
import time

import httpx
import numpy as np
import pytest

from schemas import endpoints
from schemas.arm import ArmState
from schemas.executive import JobEvent, JobRecord
from sonrt.bus import ServiceNode, alive_services, open_session
from sonrt_tools.client import api_client, job_events, recording
from sonrt_tools.commands.view import summarize
from sonrt_tools.harness import free_port
from sonrt_tools.runner import available_services, filled_roles
from tests.cell import HARD_CASE, TARGET, Cell
from tests.docker_stack import FIGURES, Stack, built_image, engine_problem

pytestmark = pytest.mark.docker

CELL = "cell1"  # the compose file's default
RECOVERY_S = 30.0  # the router restarted: every service back within this
# The bus lease of this stack: 1 s, so that the arm's watchdog acts within a carry's trajectory (about 2 s
# at real-time pace); at the default 3 s the trajectory in flight at the cut has mostly ended by then.
LEASE_MS = 1000
CUT_S = 5.0  # the arm's network cut: well over the lease, so both ends drop the link
JOB_S = 300.0
jobs_run: list[str] = []  # every job of this module: none may be lost by a fault, a restart or down/up
# The layout of the tests whose fault lands in a carry: one carry (B from 5 to 2); the job around it is the
# same (scan, plan, pick, carry, place, verify, and all of it again after the recovery), a third as long
# at real-time pace as the paper's three-move hard case.
ONE_CARRY = ["R", "G", None, None, None, "B"]


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    problem = engine_problem()
    if problem is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true and the Docker tests cannot run: {problem}")
        pytest.skip(f"the compose stack needs a Docker engine: {problem}")
    built_image()
    secure_dir = tmp_path_factory.mktemp("secure") / "cell"  # docker-up.sh makes the credentials there
    stack = Stack(
        f"sonrttest{os.getpid()}",
        free_port(),
        free_port(),
        secure_dir,
        env={"SONRT_SIM_REALTIME": "1", "SONRT_ZENOH_LEASE_MS": str(LEASE_MS)},
    )
    try:
        FIGURES["stack up"] = f"every container healthy {stack.up():.0f} s after `scripts/docker-up.sh --no-build`"
        yield stack
    finally:
        stack.down(volumes=True)


class DockerCell(Cell):
    """REST on the published API port, the sim's keys through the published router port (the host is
    one more client of the cell's router)."""

    def __init__(self, stack: Stack):
        self.stack = stack
        self.client = api_client(stack.api)  # this host's token, which scripts/docker-up.sh gave the executive
        session = open_session(connect=[stack.endpoint], config_file=stack.operator_config)  # the cell's operator
        super().__init__(self.client, ServiceNode("dockertest", session=session, cell=CELL))

    def close(self) -> None:
        self.node.close()
        self.client.close()

    def wait_healthy(self, timeout_s: float) -> float:
        """Seconds until /health answers with every service alive (the executive's own view)."""
        started = time.monotonic()
        while time.monotonic() - started < timeout_s:
            try:
                if self.api.get("/health", timeout=2.0).json()["ok"]:
                    return time.monotonic() - started
            except (httpx.HTTPError, ValueError):
                pass  # the executive is starting, or the router is back but its clients not yet
            time.sleep(0.5)  # poll: the API has no push for health
        raise AssertionError(f"the cell was not healthy within {timeout_s:g} s")

    def job(self, job_id: str) -> JobRecord:
        return JobRecord.model_validate(self.api.get(f"/jobs/{job_id}").json())

    def follow_until_gone(self, job_id: str, on_event) -> None:
        """Follow the job's events until the stream breaks (its executive killed)."""
        try:
            for event in job_events(self.api, job_id, read_timeout_s=JOB_S):
                on_event(event)
        except httpx.HTTPError:
            return
        raise AssertionError("the event stream ended without the executive going away")


@pytest.fixture(scope="module")
def cell(stack):
    cell = DockerCell(stack)
    try:
        yield cell
    finally:
        cell.close()


def in_thread(work) -> None:
    threading.Thread(target=work, daemon=True).start()


def arm_holds_still(node: ServiceNode, window_s: float, timeout_s: float) -> float:
    """Seconds until the arm's published state shows it still for `window_s` of sim time."""
    states: list[ArmState] = []
    still = threading.Event()

    def on_state(state: ArmState) -> None:
        if still.is_set():
            return
        states.append(state)
        if state.sim_time - states[0].sim_time >= window_s:
            recent = [s for s in states if s.sim_time >= state.sim_time - window_s]
            q, dq = np.array([s.q for s in recent]), np.array([s.dq for s in recent])
            if np.abs(dq).max() < 1e-3 and np.ptp(q, axis=0).max() < 1e-3:
                still.set()

    started = time.monotonic()
    node.subscribe(endpoints.arm_state, on_state)
    assert still.wait(timeout_s), f"the arm did not hold still within {timeout_s:g} s"
    return time.monotonic() - started


def all_services_back(stack: Stack, keys) -> bool:
    """Every service's token on the router, seen by a session opened now (not one that may still hold
    what it learnt before a restart)."""
    try:
        session = open_session(connect=[stack.endpoint], timeout_s=2.0, config_file=stack.operator_config)
    except ConnectionError:
        return False
    try:
        return alive_services(session, keys, timeout_s=2.0) >= filled_roles(available_services())
    finally:
        session.close()


def assert_sorted(cell: DockerCell, job: JobRecord) -> None:
    """The job succeeded and the simulator's truth (not what the cell believes) is the target."""
    assert job.state == "succeeded", job.error
    assert cell.truth() == TARGET


def test_the_stack_sorts_a_seeded_layout_over_the_published_port_and_serves_its_recording(stack, cell, tmp_path):
    session = cell.node.session
    assert alive_services(session, cell.keys, timeout_s=5.0) >= filled_roles(available_services())
    assert cell.api.get("/health").json()["ok"] is True
    with pytest.raises(ConnectionError):  # no credentials: the published router port lets nobody in
        open_session(connect=[stack.endpoint], timeout_s=2.0)
    refused = httpx.post(f"{stack.api}/sort", json={})  # no token: the published API port moves nothing
    assert refused.status_code == 401 and refused.headers["www-authenticate"].startswith("Bearer")
    layout = cell.reset(seed=3)
    job = cell.sort()
    jobs_run.append(job.job_id)
    assert_sorted(cell, job)
    assert job.initial_shelf == layout and job.moves_done >= 1

    answer = recording(cell.api, job.job_id)  # waits while the recorder still writes it, as a client would
    assert answer.status_code == 200, answer.text
    path = tmp_path / f"{job.job_id}.rrd"
    path.write_bytes(answer.content)
    summary = "\n".join(summarize(path))  # read by rerun's own reader
    assert "/world/camera/image/rgb" in summary and "/log/job" in summary
    FIGURES["sort in containers"] = (
        f"{job.moves_done} moves, {job.robot_motion_s:.1f} s robot motion, {job.finished_at - job.started_at:.1f} s wall; "
        f"recording {len(answer.content) / 1e6:.1f} MB"
    )


def test_motion_killed_mid_job_pauses_it_and_it_resumes_when_motion_is_started_again(stack, cell):
    # three moves, not one: motion plans a whole move at its start, so a kill as the first move begins is
    # noticed when the next move asks for motion
    cell.reset(layout=HARD_CASE)
    times: dict[str, float] = {}

    def on_event(event: JobEvent) -> None:
        if event.kind == "move" and event.move.index == 0 and "killed" not in times:
            times["killed"] = time.monotonic()
            stack.compose("kill", "motion")
        if event.to_phase == "paused" and "paused" not in times:
            times["paused"], times["paused_reason"] = time.monotonic(), event.reason
            in_thread(lambda: (times.setdefault("started", time.monotonic()), stack.compose("start", "motion")))
        if event.from_phase == "paused" and "resumed" not in times:
            times["resumed"] = time.monotonic()

    try:
        job = cell.sort(on_event=on_event)
    finally:
        if "killed" in times and "started" not in times:
            stack.compose("start", "motion")  # the tests after this one need it back
    jobs_run.append(job.job_id)
    assert "paused_reason" in times, f"the job never paused: {job.state}: {job.error}"
    assert "motion lost" in times["paused_reason"]
    assert_sorted(cell, job)
    FIGURES["motion killed"] = (
        f"paused {times['paused'] - times['killed']:.1f} s after `compose kill motion`, "
        f"resumed {times['resumed'] - times['started']:.1f} s after `compose start motion`; succeeded"
    )


def test_executive_killed_mid_job_leaves_it_interrupted_with_the_shelf_and_a_resume_finishes_it(stack, cell):
    cell.reset(layout=ONE_CARRY)
    job_id = cell.start()
    jobs_run.append(job_id)
    killed = threading.Event()

    def on_event(event: JobEvent) -> None:
        if event.to_phase == "moving_to_place" and not killed.is_set():  # a book in the hand
            killed.set()
            stack.compose("kill", "executive")

    cell.follow_until_gone(job_id, on_event)
    assert killed.is_set()
    still_s = arm_holds_still(cell.node, window_s=1.0, timeout_s=60.0)
    stack.compose("start", "executive")
    back_s = cell.wait_healthy(120.0)

    record = cell.job(job_id)
    assert record.state == "interrupted", record
    assert record.final_shelf is not None  # the shelf as last seen
    in_hand = record.move_in_progress
    assert in_hand is not None and (in_hand.item, in_hand.src, in_hand.dst) == ("B", 5, 2)  # ONE_CARRY's move
    assert cell.api.post(f"/jobs/{job_id}/resume").status_code == 202
    job = cell.follow(job_id)
    assert_sorted(cell, job)
    assert job.resumed_runs == 1
    FIGURES["executive killed"] = (
        f"the arm held still {still_s:.1f} s after the kill (motion finished the carry); executive healthy "
        f"{back_s:.1f} s after `compose start`; job interrupted, resumed by POST /jobs/{{id}}/resume, succeeded"
    )


def test_the_arm_cut_off_from_the_network_mid_motion_is_held_by_its_watchdog_and_the_job_resumes(stack, cell):
    cell.reset(layout=ONE_CARRY)
    sim_arm = stack.container("sim_arm")
    times: dict[str, float] = {}
    carrying, moving = threading.Event(), threading.Event()

    def on_state(state: ArmState) -> None:
        if carrying.is_set() and max(abs(v) for v in state.dq) > 0.05:
            moving.set()  # the carry's trajectory is running on the arm

    cell.node.subscribe(endpoints.arm_state, on_state)

    def cut() -> None:
        assert moving.wait(30.0), "the arm did not start the carry"
        stack.docker("network", "disconnect", stack.network, sim_arm)
        times["cut"] = time.monotonic()
        time.sleep(CUT_S)  # the fault's length, not a wait for a condition
        stack.docker("network", "connect", stack.network, sim_arm)
        times["reconnected"] = time.monotonic()

    def on_event(event: JobEvent) -> None:
        if event.to_phase == "moving_to_place" and not carrying.is_set():
            carrying.set()
            in_thread(cut)
        if event.to_phase == "paused" and "paused" not in times:
            times["paused"], times["paused_reason"] = time.monotonic(), event.reason
        if event.from_phase == "paused" and "resumed" not in times:
            times["resumed"] = time.monotonic()

    job = cell.sort(on_event=on_event)
    jobs_run.append(job.job_id)
    assert "paused_reason" in times, f"the job never paused: {job.state}: {job.error}"
    assert "arm" in times["paused_reason"].split(" lost")[0].split(", ")  # the arm role among those lost
    assert times["paused"] - times["cut"] < CUT_S  # noticed while the link was still down
    assert "watchdog: motion is gone: stopping the trajectory in flight" in stack.logs("sim_arm")
    assert_sorted(cell, job)
    FIGURES["arm cut off"] = (
        f"{CUT_S:g} s `docker network disconnect` mid-carry, lease {LEASE_MS} ms: the watchdog stopped the trajectory, the job paused "
        f"{times['paused'] - times['cut']:.1f} s after the cut and resumed {times['resumed'] - times['reconnected']:.1f} s "
        f"after the link was back; succeeded"
    )


def test_after_the_router_restarts_every_service_is_back_within_30_s_and_the_cell_sorts(stack, cell):
    started = time.monotonic()
    stack.compose("restart", "router")
    restarted_s = time.monotonic() - started
    while not all_services_back(stack, cell.keys) and time.monotonic() - started < RECOVERY_S + 30.0:
        time.sleep(0.5)  # poll: a fresh session's view of the router is the condition
    cell.wait_healthy(30.0)
    back_s = time.monotonic() - started
    assert back_s < RECOVERY_S
    cell.reset(layout=ONE_CARRY)
    job = cell.sort()
    jobs_run.append(job.job_id)
    assert job.state == "succeeded", job.error
    FIGURES["router restarted"] = (
        f"`compose restart router` took {restarted_s:.1f} s; every service alive on it and /health ok "
        f"{back_s:.1f} s after the restart began; then a sort succeeded"
    )


def test_down_then_up_keeps_every_job(stack, cell):
    assert len(jobs_run) == 5
    before = {job_id: cell.job(job_id).state for job_id in jobs_run}
    stack.down()  # the volumes stay
    up_s = stack.up()
    after = {job["job_id"]: job["state"] for job in cell.api.get("/jobs").json()["jobs"]}
    assert {job_id: after.get(job_id) for job_id in jobs_run} == before
    assert set(before.values()) == {"succeeded"}
    FIGURES["down and up"] = f"healthy again {up_s:.0f} s after up; {len(before)} of {len(before)} jobs kept"


def test_the_hardware_override_runs_the_two_drivers_in_place_of_sim_arm_on_the_real_cells_config(tmp_path):
    """docker-compose.hardware.yml as compose reads it (its own check of the files; no engine needed)."""
    import subprocess

    import yaml

    from tests.cell import cell_config_with
    from tests.docker_stack import compose_command

    compose = compose_command()
    assert compose is not None, "no compose tool: scripts/setup.sh installs Debian's docker-compose"
    files = ["-f", "docker-compose.yml", "-f", "docker-compose.hardware.yml"]
    config = cell_config_with(tmp_path, robot="fr3", drivers={"arm": "franka", "camera": "realsense"})
    env = dict(os.environ, SONRT_CELL_CONFIG_FILE=str(config), SONRT_FRANKA_HOST="172.16.0.9")
    read = subprocess.run([*compose, *files, "config"], capture_output=True, text=True, env=env, timeout=60)
    assert read.returncode == 0, read.stderr
    services = yaml.safe_load(read.stdout)["services"]
    assert services["sim_arm"]["profiles"] == ["sim"]  # left out of `up`
    franka, realsense = services["franka"], services["realsense"]
    assert franka["network_mode"] == "host" and franka["environment"]["SONRT_FRANKA_HOST"] == "172.16.0.9"
    assert franka["environment"]["SONRT_FRANKA_REALTIME"] == "enforce"
    assert franka["ulimits"]["rtprio"] == 99 and "SYS_NICE" in franka["cap_add"]
    assert any(v.startswith("/dev/bus/usb:") for v in realsense["volumes"]) and realsense["device_cgroup_rules"]
    for name in ("franka", "realsense", "sorter", "perception", "motion", "recorder", "executive"):
        assert services[name]["environment"]["SONRT_CELL_CONFIG"] == "/config/cell.yaml", name
        assert f"{config}:/config/cell.yaml:ro" in services[name]["volumes"], name
    env.pop("SONRT_CELL_CONFIG_FILE")
    unnamed = subprocess.run([*compose, *files, "config"], capture_output=True, text=True, env=env, timeout=60)
    assert unnamed.returncode != 0 and "the real cell's cell.yaml" in unnamed.stderr


def test_the_image_carries_both_hardware_drivers(stack):
    """What docker-compose.hardware.yml runs: pylibfranka (libfranka 0.21), franky-control (which reads the
    robot's model, in a process of its own) and pyrealsense2, whose librealsense needs libusb in the image."""
    import subprocess

    probe = (
        "import subprocess, sys, pylibfranka, pyrealsense2; "
        "subprocess.run([sys.executable, '-c', 'import franky'], check=True); "
        "print(pyrealsense2.context().query_devices().size())"
    )
    ran = subprocess.run(
        ["docker", "run", "--rm", "--entrypoint", "python", "sonrt:0.1.0", "-c", probe],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ran.returncode == 0 and ran.stdout.strip() == "0", ran.stderr  # imported; no camera in a container here
