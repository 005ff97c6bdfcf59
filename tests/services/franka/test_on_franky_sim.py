"""The Franka driver as a user runs it (`sonrt run franka`) against franky-sim, over Zenoh: a trajectory, a
stop mid-way, the FR3's limits refused by the driver, the hand, the robot's model, the arm contract's suite,
motion driving it, and the robot killed mid-trajectory. One franky-sim for the module."""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest
from franky_sim.urdf import FR3_URDF

from schemas import endpoints
from schemas.arm import (
    ArmModelQuery,
    ArmState,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    JointTrajectory,
    TrajectorySample,
)
from schemas.common import StopRequest
from schemas.keys import Keys
from schemas.motion import MotionRequest
from sonrt.bus import RequestFailed
from sonrt.bus.liveliness import wait_for_services
from sonrt.config import load_cell_config
from sonrt.robot_description import model_mismatch
from sonrt.robot_model import FR3_Q_MIN
from tests.cell import cell_config_with
from tests.services.franka.sim_cell import SimCell, franka_on_franky_sim

pytestmark = pytest.mark.e2e

WAIT_S = 60.0


class Driver:
    def __init__(self, up: SimCell):
        self.up, self.node = up, up.node
        self.states: list[ArmState] = []
        self.received: list[float] = []  # this host's clock when each state arrived
        self.changed = threading.Condition()
        self.node.subscribe(endpoints.arm_state, self._on_state)

    def _on_state(self, state: ArmState) -> None:
        with self.changed:
            self.states.append(state)
            self.received.append(time.time())
            del self.states[:-5000], self.received[:-5000]
            self.changed.notify_all()

    def wait(self, condition, what: str, timeout_s: float = WAIT_S) -> None:
        with self.changed:
            assert self.changed.wait_for(condition, timeout_s), what

    def q(self) -> np.ndarray:
        with self.changed:
            seen = len(self.states)
        self.wait(lambda: len(self.states) > seen, "a fresh arm state")
        return np.array(self.states[-1].q)

    def execute(self, trajectory: JointTrajectory) -> ExecuteReply:
        return self.node.ask(endpoints.arm_execute, trajectory, timeout_s=2 * trajectory.samples[-1].t + 30)

    def in_background(self, trajectory: JointTrajectory, joint: int) -> Future:
        """Run `trajectory` on a thread, once `joint` (the one it moves) has begun to move."""
        start = self.q()[joint]
        pool = ThreadPoolExecutor(max_workers=1)
        future = pool.submit(self.execute, trajectory)
        pool.shutdown(wait=False)
        self.wait(lambda: abs(self.states[-1].q[joint] - start) > 0.005, "the arm moving")
        return future


@pytest.fixture(scope="module")
def driver(tmp_path_factory):
    with franka_on_franky_sim(log=tmp_path_factory.mktemp("franka") / "driver.log") as up:
        driver = Driver(up)
        driver.q()  # the state streams
        yield driver


def to(q: np.ndarray, joint: int, by: float, t: float) -> JointTrajectory:
    goal = q.copy()
    goal[joint] += by
    return JointTrajectory(samples=[TrajectorySample(t=t, q=goal.tolist())])


def test_a_trajectory_runs_on_the_simulated_fr3_and_the_state_follows_it(driver):
    start = driver.q()
    reply = driver.execute(to(start, 6, 0.1, 1.0))
    assert reply.ok and not reply.stopped and reply.error is None, reply.error
    assert reply.duration_s >= 1.0
    assert abs(reply.final_q[6] - (start[6] + 0.1)) < 0.02  # franky-sim's servo settles slowly
    driver.wait(lambda: abs(driver.states[-1].q[6] - (start[6] + 0.1)) < 0.005, "the arm at its goal")
    back = driver.execute(to(driver.q(), 6, start[6] - driver.q()[6], 1.0))
    assert back.ok, back.error


def test_each_state_is_placed_in_the_host_clock_a_little_before_it_arrived(driver):
    """sim_time + host_offset: the controller's time of the reading in this host's clock, which perception
    matches camera frames to; the state reaches a subscriber after that, over the bus."""
    driver.q()
    with driver.changed:
        seen = len(driver.states)
    driver.wait(lambda: len(driver.states) >= seen + 100, "100 more states")
    with driver.changed:
        pairs = list(zip(driver.states[seen:], driver.received[seen:]))
    lateness = np.array([arrived - (s.sim_time + s.host_offset) for s, arrived in pairs])
    assert np.all(lateness > -0.002) and np.median(lateness) < 0.05, (lateness.min(), np.median(lateness))


def test_a_stop_mid_trajectory_holds_the_arm_part_way(driver):
    start = driver.q()
    running = driver.in_background(to(start, 0, 0.3, 4.0), joint=0)
    assert driver.node.ask(endpoints.arm_stop, StopRequest(reason="franky-sim test")).stopping
    reply = running.result(WAIT_S)
    assert not reply.ok and reply.stopped and "franky-sim test" in reply.error
    held = np.array(reply.final_q)
    assert 0.005 < held[0] - start[0] < 0.29  # part-way, not at either end
    later = driver.q()
    assert abs(later[0] - held[0]) < 0.02  # it holds there (the sim servo's own settling aside)
    assert driver.execute(JointTrajectory(samples=[TrajectorySample(t=2.0, q=start.tolist())])).ok


@pytest.mark.parametrize(
    "make, words",
    [
        # within the Panda's limits (joint 6 >= -0.0175), not the FR3's (>= 0.5445)
        (lambda q: [TrajectorySample(t=3.0, q=np.where(np.arange(7) == 5, FR3_Q_MIN[5] - 0.1, q).tolist())], "FR3"),
        (
            lambda q: [TrajectorySample(t=1.0, q=q.tolist(), dq=np.where(np.arange(7) == 0, 2.7, 0.0).tolist())],
            "exceeds",
        ),
    ],
    ids=["below-the-fr3s-joint-6", "over-the-fr3s-velocity"],
)
def test_a_sample_beyond_the_fr3s_limits_is_refused_by_the_driver(driver, make, words):
    before = driver.q()
    reply = driver.execute(JointTrajectory(samples=make(before)))
    assert not reply.ok and not reply.stopped and words in reply.error, reply.error
    assert np.max(np.abs(driver.q() - before)) < 2e-3


def test_the_hand_moves_and_grasps_through_franka_gripper(driver):
    half = driver.node.ask(endpoints.gripper_move, GripperMove(width=0.05))
    assert abs(half.width - 0.05) < 0.003 and not half.holding  # franky-sim stops ~1.6 mm short
    # franky-sim closes a grasp to its width and grasps there (no object needed), ~1.6 mm off: a grasp
    # whose epsilons leave that out fails (libfranka's CommandException), one that takes it in holds
    missed = GripperGrasp(width=0.03, force=20.0, epsilon_inner=0.0005, epsilon_outer=0.0005)
    assert not driver.node.ask(endpoints.gripper_grasp, missed).holding
    held = driver.node.ask(endpoints.gripper_grasp, GripperGrasp(width=0.03, force=20.0, epsilon_inner=0.005))
    assert held.holding and abs(held.width - 0.03) < 0.005
    opened = driver.node.ask(endpoints.gripper_move, GripperMove(width=0.08))
    assert opened.duration_s > 0 and abs(opened.width - 0.08) < 0.003
    driver.wait(lambda: abs(driver.states[-1].gripper_width - opened.width) < 1e-3, "the width in the arm state")


def test_the_driver_serves_the_model_the_robot_gave_at_connect(driver):
    served = driver.node.ask(endpoints.arm_model, ArmModelQuery())
    assert served.source == "robot" and served.urdf == FR3_URDF  # franky-sim's, through libfranka's getRobotModel
    assert model_mismatch(served.urdf, "fr3") is None
    assert "joint 4" in str(model_mismatch(served.urdf, "panda"))


# franky-sim's hand closes a grasp to the width it was asked for, with or without an object between the
# fingers (test_the_hand_moves_and_grasps_through_franka_gripper holds "a book" of nothing), so the
# contract's grasp on nothing cannot pass against it; a hand closes past the width and fails the grasp.
FRANKY_SIM_CANNOT = (
    "tests/contract/arm/test_arm_contract.py::test_the_gripper_moves_to_a_width_and_a_grasp_on_nothing_holds_nothing"
)


def test_the_arm_contract_suite_passes_against_the_driver(driver):
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "tests/contract/arm", "-p", "no:cacheprovider", "-q"]
        + ["--arm-cell", driver.up.cell, "--arm-connect", driver.up.endpoint, "--deselect", FRANKY_SIM_CANNOT],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-3000:]
    assert re.search(r"\b1[0-9] passed, 1 deselected", done.stdout), done.stdout[-500:]


@contextlib.contextmanager
def motion_for(driver: Driver, config: Path) -> Iterator[None]:
    """`sonrt run motion` on the driver's cell, with `config` as its cell config."""
    env = dict(
        os.environ,
        SONRT_CELL=driver.up.cell,
        SONRT_CELL_CONFIG=str(config),
        SONRT_ZENOH_CONNECT=driver.up.endpoint,
        SONRT_CALIBRATION=str(config.parent / "calibration.json"),
    )
    motion = subprocess.Popen([sys.executable, "-m", "sonrt_tools.cli", "run", "motion"], env=env)
    try:
        missing = wait_for_services(driver.node.session, Keys(driver.up.cell), {"motion"}, WAIT_S)
        assert not missing, f"motion did not come up (exit {motion.poll()})"
        yield
    finally:
        motion.terminate()
        motion.wait(timeout=30)
    # motion gone: the driver's watchdog has nothing to stop (no trajectory runs)


def test_motion_moves_the_fr3_its_config_names_and_refuses_it_for_a_panda_config(driver, tmp_path):
    for robot in ("fr3", "panda"):
        tmp_path.joinpath(robot).mkdir()
    fr3, panda = (cell_config_with(tmp_path.joinpath(robot), robot=robot) for robot in ("fr3", "panda"))
    # franky-sim starts the arm upright, inside the cell's (imagined) shelf: first to the cell's home directly
    home = load_cell_config(fr3).poses.home
    assert driver.execute(JointTrajectory(samples=[TrajectorySample(t=4.0, q=home)])).ok
    view = MotionRequest(primitive="view", row=0)
    with motion_for(driver, panda), pytest.raises(RequestFailed, match="arm_error.*not the config's robot.*joint 4"):
        driver.node.ask(endpoints.motion_execute, view, timeout_s=WAIT_S)
    with motion_for(driver, fr3):
        for primitive in (view, MotionRequest(primitive="home")):
            done = driver.node.ask(endpoints.motion_execute, primitive, timeout_s=120)
            assert done.steps and all(step.ok for step in done.steps), [step.error for step in done.steps]


def test_the_robot_gone_mid_trajectory_is_an_error_reply_then_the_driver_reconnects(driver):
    start = driver.q()
    running = driver.in_background(to(start, 0, 0.2, 5.0), joint=0)
    driver.up.sim.kill()
    with pytest.raises(RequestFailed, match="unavailable.*gone"):
        running.result(WAIT_S)
    with pytest.raises(RequestFailed, match="unavailable.*not connected"):  # while it is gone
        driver.execute(to(start, 6, 0.05, 1.0))
    driver.up.sim.start()  # a fresh robot, at its home pose
    with driver.changed:
        seen = len(driver.states)
    driver.wait(lambda: len(driver.states) > seen + 10, "states from the new connection")
    assert driver.execute(to(driver.q(), 6, 0.05, 1.0)).ok
