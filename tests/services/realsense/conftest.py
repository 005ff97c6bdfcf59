"""The RealSense driver without hardware, through librealsense itself: one recording per session of the
simulated wrist camera (lab/realsense_recording.py: a software_device wrapped by rs.recorder, in a child
process so that the recorder has finished writing when it exits), and one driver (`sonrt run realsense`)
playing a copy of it back (SONRT_REALSENSE_PLAYBACK) on a router of its own, in a cell whose arm state a
stand-in arm publishes (a frame carries the arm's joints; nothing here moves them)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from schemas import endpoints
from schemas.arm import ArmState
from schemas.interface import Role
from sonrt.bus import ServiceNode, open_session
from tests.conftest import free_tcp_endpoint
from tests.contract.conftest import await_role

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 30  # one second of stream at 30 fps
CELL = "rscell"
ARM_PERIOD_S = 0.02  # the stand-in arm's state rate (50 Hz, the arm contract's)
Q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]


@dataclass(frozen=True)
class Recording:
    path: Path
    sim_times: list[float]  # of the frames rendered, in the order pushed [s]


@pytest.fixture(scope="session")
def recording(tmp_path_factory) -> Recording:
    path = tmp_path_factory.mktemp("realsense") / "simulated.db3"  # librealsense insists on .db3
    done = subprocess.run(
        [sys.executable, "-m", "lab.realsense_recording", str(path), str(FRAMES)],
        cwd=ROOT,
        env=dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl")),
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return Recording(path, json.loads(done.stdout.splitlines()[-1]))


class StandInArm:
    """Publishes one still joint state on arm/state until stopped (what the camera stamps frames with)."""

    def __init__(self, node: ServiceNode):
        self._node = node
        self._publisher = node.publisher(endpoints.arm_state)
        self._stop = threading.Event()
        self._sim_time = 0.0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(ARM_PERIOD_S):  # the state's rate, not a wait for anything
            self._sim_time += ARM_PERIOD_S
            self._publisher.put(ArmState(q=Q, dq=[0.0] * 7, gripper_width=0.08, sim_time=self._sim_time))

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self._node.close()


@dataclass
class PlayingDriver:
    endpoint: str
    playback: Path  # the file the driver plays: moved away, it is an unplugged camera
    process: subprocess.Popen


# Package scope: the driver plays its recording in a loop, so it stops with this package's last test
# rather than running beside the rest of the suite.
@pytest.fixture(scope="package")
def playing_driver(recording, tmp_path_factory) -> Iterator[PlayingDriver]:
    playback = tmp_path_factory.mktemp("playback") / "camera.db3"
    log = playback.with_name("driver.log")
    shutil.copy(recording.path, playback)
    endpoint = free_tcp_endpoint()
    router = open_session("router", listen=[endpoint])
    arm = StandInArm(ServiceNode("stand_in_arm", session=open_session(connect=[endpoint]), cell=CELL))
    env = dict(os.environ, SONRT_ZENOH_CONNECT=endpoint, SONRT_CELL=CELL, SONRT_REALSENSE_PLAYBACK=str(playback))
    process = subprocess.Popen(
        [sys.executable, "-m", "sonrt_tools.cli", "run", "realsense"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=log.open("w"),
    )
    try:
        yield PlayingDriver(endpoint, playback, process)
    finally:
        process.terminate()
        try:
            code = process.wait(timeout=15)
            assert code == 0, f"the driver did not stop cleanly on SIGTERM ({code}): {log.read_text()[-3000:]}"
        finally:
            if process.poll() is None:
                process.kill()
            arm.stop()
            router.close()


@pytest.fixture(scope="package")
def camera_node(playing_driver) -> Iterator[ServiceNode]:
    """A node on the driver's cell, once the camera's liveliness token is on the bus (the contract
    suite's fixture, for the played-back driver)."""
    node = ServiceNode("realsense_tests", session=open_session(connect=[playing_driver.endpoint]), cell=CELL)
    try:
        await_role(node, Role.CAMERA)
        yield node
    finally:
        node.close()
