"""Calibration on the whole cell as real processes (`sonrt up`), driven as a user drives it: `sonrt
calibrate` and the REST API. Only this test reads simulation truth and injects the mount fault.

The cell starts with a corrupt calibration file in place: every service refuses it and runs on
cell.yaml's mount; the first test checks that before any calibration replaces the file.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from schemas.common import Pose
from schemas.executive import JobEvent
from schemas.sim import FaultReply, SimFault, SimTruth, SimTruthRequest
from sonrt.transforms import from_pose, rotation_angle
from sonrt_tools.client import recording
from tests.cell import HARD_CASE, TARGET, Cell, cell_over_rest

pytestmark = pytest.mark.e2e

CELL = "e2ecalib"
BUMP = {"camera_mount_offset_xyz": (0.02, 0.0, 0.0), "camera_mount_offset_rpy": (0.0, 0.035, 0.035)}  # 2 cm, 2 deg x 2
NO_FAULT = {"camera_mount_offset_xyz": (0.0, 0.0, 0.0), "camera_mount_offset_rpy": (0.0, 0.0, 0.0)}


class CalibratingCell(Cell):
    def __init__(self, api, node, env):
        super().__init__(api, node)
        self.env = env

    def fault(self, **fields) -> FaultReply:
        return self.sim(self.keys.sim_fault, SimFault(**fields), FaultReply)

    def full_truth(self) -> SimTruth:
        return self.sim(self.keys.sim_truth, SimTruthRequest(), SimTruth)

    def mount_error(self, mount: dict) -> tuple[float, float]:
        """A mount (as JSON) against the real one (truth): millimetres and degrees apart."""
        real, estimate = from_pose(self.full_truth().camera_mount), from_pose(Pose.model_validate(mount))
        return np.linalg.norm(estimate.translation - real.translation) * 1e3, np.degrees(
            rotation_angle(estimate.rotation, real.rotation)
        )


@pytest.fixture(scope="module")
def cell(tmp_path_factory):
    folder = tmp_path_factory.mktemp("calibration")
    path = folder / "calibration.json"
    path.write_text('{"format": "sonrt.camera_calibration", "version": 1, "cell": "' + CELL + '", "mount_xyz": [NaN')
    env = {"SONRT_CALIBRATION": str(path), "SONRT_RECORDINGS_DIR": str(folder / "recordings")}
    with cell_over_rest(
        tmp_path_factory, CELL, [], 20, make=lambda api, node, _e, env: CalibratingCell(api, node, env), env=env
    ) as c:
        yield c


def test_a_corrupt_calibration_file_is_refused_and_the_cell_sorts_on_cell_yaml(cell):
    status = cell.api.get("/calibration").json()
    assert status["source"] == "cell_config" and "not a camera calibration" in status["problem"]
    cell.reset(layout=HARD_CASE)
    job = cell.sort()
    assert job.state == "succeeded", job.error
    assert job.drift_alarms == [] and job.recalibrations == 0 and cell.truth() == TARGET


def test_sonrt_calibrate_measures_a_bumped_mount_and_puts_it_in_force(cell):
    cell.fault(**BUMP)
    url = str(cell.api.base_url).rstrip("/")
    done = subprocess.run(
        [sys.executable, "-m", "sonrt_tools.cli", "calibrate", "--views", "15", "--json", "--url", url],
        capture_output=True,
        text=True,
        timeout=300,
        env=cell.env,  # as on the cell's host: its token is found there
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "view 15/15" in done.stdout and "solvers:" in done.stdout  # progress, then what every solver gave
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["applied"] and result["views_used"] >= 14 and result["mount_frame"] == "panda_hand"
    assert set(result) >= {"mount", "method", "reprojection_px", "consistency_mm", "consistency_deg"}
    mm, deg = cell.mount_error(result["mount"])
    assert mm < 1.0 and deg < 0.1, (mm, deg)
    status = cell.api.get("/calibration").json()
    assert status["source"] == "calibration" and status["mount"] == result["mount"] and status["problem"] is None
    # the recorder kept the job with its board detections and each view's axes
    answer = recording(cell.api, result["job_id"])  # waits while the recorder still writes it
    assert answer.status_code == 200 and len(answer.content) > 0


def test_a_mount_bumped_between_two_moves_is_noticed_recalibrated_and_the_sort_ends_right(cell):
    assert cell.api.delete("/calibration").status_code == 200
    cell.fault(**NO_FAULT)
    cell.reset(layout=HARD_CASE)
    bumped: list[int] = []

    def bump_after_the_first_move(event: JobEvent) -> None:
        if event.kind == "move" and event.move.index == 0:
            cell.fault(**BUMP)  # someone knocks the camera while the arm goes on to the next book
            bumped.append(event.seq)

    events: list[JobEvent] = []
    job = cell.sort(on_event=lambda e: (events.append(e), bump_after_the_first_move(e)))
    assert bumped and job.state == "succeeded", job.error
    assert job.recalibrations == 1 and len(job.drift_alarms) == 1 and job.drift_alarms[0].drift
    drift = next(e for e in events if e.kind == "calibration_drift")
    assert drift.seq > bumped[0] and drift.mount_check.shift_norm_mm > 8.0
    assert job.final_shelf == TARGET and cell.truth() == TARGET
    status = cell.api.get("/calibration").json()
    mm, deg = cell.mount_error(status["mount"])
    assert status["calibration"]["job_id"] == job.job_id and mm < 1.0 and deg < 0.1
    cell.fault(**NO_FAULT)
