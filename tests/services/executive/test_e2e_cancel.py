"""Cancelling a job mid-pick on the whole cell, with the simulator paced at real time as a real arm is.

Unpaced, the simulator runs a pick's last second in a few hundredths of a second of wall time, faster than
any cancel can travel (the job's event over SSE, a REST call, the stop over Zenoh): whether the stop came
before the retreat would be a race. At real time the stop arrives with most of the pick still to run.
"""

from __future__ import annotations

import json
import threading

import numpy as np
import pinocchio as pin
import pytest

from schemas import endpoints
from schemas.arm import ArmState
from schemas.executive import JobEvent
from services.motion.grasps import FRONT_CLEARANCE
from sonrt.robot_model import load_arm_model
from tests.cell import HARD_CASE, SHELF, Cell, cell_over_rest

pytestmark = pytest.mark.e2e

CELL = "e2ecancel"


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    env = {"SONRT_SIM_REALTIME": "true"}
    with cell_over_rest(
        tmp_path_factory, CELL, [], 20, make=lambda api, node, _endpoint, _env: Cell(api, node), env=env
    ) as c:
        yield c


def test_cancel_mid_pick_stops_the_arm_where_it_is_and_cancels_the_job(cell):
    cell.reset(layout=HARD_CASE)
    job_id = cell.start()

    def cancel_at_first_grasp(event: JobEvent) -> None:
        if event.to_phase == "grasping" and event.kind == "transition":
            assert cell.api.post(f"/jobs/{job_id}/cancel").status_code == 202

    job = cell.follow(job_id, cancel_at_first_grasp)
    assert job.state == "cancelled"
    states: list[ArmState] = []
    got = threading.Event()

    def on_state(state: ArmState) -> None:
        states.append(state)
        if len(states) >= 10:
            got.set()

    cell.node.subscribe(endpoints.arm_state, on_state)
    assert got.wait(30)
    assert max(abs(v) for s in states[-5:] for v in s.dq) < 1e-2
    history = cell.api.get(f"/jobs/{job_id}/events")
    phases = [json.loads(line[6:])["to_phase"] for line in history.text.splitlines() if line.startswith("data: ")]
    assert phases[-1] == "cancelled" and "placing" not in phases
    # The pick was stopped where it was: the hand never made its retreat out of the shelf.
    arm = load_arm_model()
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.array(states[-1].q))
    tool_x = data.oMf[arm.tool_frame_id].translation[0]
    assert tool_x > SHELF.front_x - FRONT_CLEARANCE + 0.01, f"the hand is {tool_x:.3f} m out, clear of the shelf"
