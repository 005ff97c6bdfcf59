"""Running trials against a running cell, as a user would: the executive's REST API for the job, the
simulator's own Zenoh keys (reset, truth, disturb, fault) for the layout, the faults and the verdict,
and the sorter for the proven fewest moves. Only the evaluation reads truth; the executive never does.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator, Sequence

import httpx
import numpy as np

from schemas.calibration import CalibrationStatus
from schemas.executive import TERMINAL_STATES, JobEvent, JobRecord, TargetToken
from schemas.keys import Keys
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from schemas.sorter import PlanReply, PlanRequest
from sonrt.client import job_events
from sonrt.recordings import recording_path
from sonrt.bus import RequestFailed, open_session, request
from sonrt.config import cell_keys
from sonrt.transforms import from_pose, pose, rotation_angle
from schemas.common import shelf_text
from sonrt.evaluation.campaign import TrialRecord, TrialSpec, choose_disturbance

SIM_TIMEOUT_S = 30.0
JOB_TIMEOUT_S = 600.0


class CellGone(RuntimeError):
    """The cell cannot be reached any more: the campaign stops (and says so) rather than fail every trial."""


class CellClient:
    """The executive's REST API and the simulator's and sorter's Zenoh keys of one cell."""

    def __init__(self, api: str, session, keys: Keys, recordings: Path | None = None):
        self.http = httpx.Client(base_url=api, timeout=30.0)
        self.session, self.keys = session, keys
        self.recordings = recordings

    def close(self) -> None:
        self.http.close()

    # the simulator (evaluation only)
    def _ask(self, key: str, message, reply_model):
        return request(self.session, key, message, reply_model, timeout_s=SIM_TIMEOUT_S)

    def reset(self, seed: int) -> list:
        return self._ask(self.keys.sim_reset, SimReset(seed=seed), LayoutReply).layout

    def truth(self) -> list:
        return self.full_truth().layout

    def full_truth(self) -> SimTruth:
        return self._ask(self.keys.sim_truth, SimTruthRequest(), SimTruth)

    def disturb(self, src: int, dst: int) -> list:
        return self._ask(self.keys.sim_disturb, SimDisturb(src=src, dst=dst), LayoutReply).layout

    def fault(self, **fields) -> FaultReply:
        return self._ask(self.keys.sim_fault, SimFault(**fields), FaultReply)

    def plan(self, layout: Sequence, target: Sequence[TargetToken], strategy: str = "optimal") -> PlanReply:
        message = PlanRequest(current=list(layout), target=list(target), strategy=strategy)
        return self._ask(self.keys.sorter_plan, message, PlanReply)

    # the executive, as a user
    def start_job(self, target: Sequence[TargetToken]) -> str:
        answer = self.http.post("/sort", json={"target": list(target)})
        if answer.status_code != 202:
            raise RuntimeError(f"POST /sort answered {answer.status_code}: {answer.text}")
        return answer.json()["job_id"]

    def follow(self, job_id: str, on_event: Callable[[JobEvent], None], timeout_s: float = JOB_TIMEOUT_S) -> JobRecord:
        """Read the job's event stream to its end (it ends with the job); then the job's record."""
        deadline = time.monotonic() + timeout_s
        for event in job_events(self.http, job_id, read_timeout_s=timeout_s):
            on_event(event)
            if time.monotonic() > deadline:
                break
        record = self.job(job_id)
        if record.state not in TERMINAL_STATES:
            self.http.post(f"/jobs/{job_id}/cancel")
            raise TimeoutError(f"job {job_id} still {record.state} ({record.phase}) after {timeout_s:.0f} s: cancelled")
        return record

    def forget_calibration(self) -> None:
        """Back to cell.yaml's camera mount, as after a remount nobody calibrated."""
        answer = self.http.delete("/calibration")
        if answer.status_code != 200:
            raise RuntimeError(f"DELETE /calibration answered {answer.status_code}: {answer.text}")

    def calibration(self) -> CalibrationStatus:
        answer = self.http.get("/calibration")
        answer.raise_for_status()
        return CalibrationStatus.model_validate(answer.json())

    def job(self, job_id: str) -> JobRecord:
        answer = self.http.get(f"/jobs/{job_id}")
        answer.raise_for_status()
        return JobRecord.model_validate(answer.json())

    def recording_of(self, job_id: str) -> str | None:
        return str(recording_path(job_id, self.recordings)) if self.recordings is not None else None


# A person waiting for the robot's hand to leave a slot tries again at the job's next step, but only
# at steps the job's camera will still look after (not from the final verification on).
_PERSON_RETRY_PHASES = frozenset({"moving_to_pick", "grasping", "verifying_grasp", "scanning", "moving_to_place", "placing"})


class _Person:
    """The disturbance, between two moves: after the first move the job reports done with another
    still planned, a person moves one book (not the one the robot just placed) to an empty slot.

    Only then: the move event comes after the job's scan of the shelf, and after the last move that
    scan is also its final verification, so a book moved then is moved after the job's last look.
    A person cannot put a book where the robot's hand is (the sim refuses): they wait and try again."""

    def __init__(self, cell: CellClient, seed: int):
        self.cell, self.seed = cell, seed
        self.detail: str | None = None
        self.applied = False
        self.waited = 0  # tries the robot was in the way of
        self._chosen: tuple[int, int, list] | None = None  # (src, dst, the truth it was chosen from)

    def on_event(self, event: JobEvent) -> None:
        if self.detail is not None:
            return
        if self._chosen is None:
            if event.kind != "move" or event.move is None:
                return
            if event.moves_done >= event.moves_planned:
                return  # the last move of the plan: no gap before another move
            layout = self.cell.truth()
            choice = choose_disturbance(layout, self.seed, keep=[event.move.dst])
            if choice is None:
                self.detail = f"not applied: no book to move after move {event.moves_done} (truth {shelf_text(layout)})"
                return
            self._chosen = (*choice, layout)
        elif event.to_phase not in _PERSON_RETRY_PHASES:
            return
        src, dst, layout = self._chosen
        try:
            after = self.cell.disturb(src, dst)
        except RequestFailed as exc:
            if exc.kind == "blocked":  # the robot's hand is in the way
                self.waited += 1
                return
            self.detail = f"not applied: the sim refused to move slot {src} -> {dst}: {exc}"
            return
        self.applied = True
        waited = f" (after waiting {self.waited} step(s) for the robot's hand to leave)" if self.waited else ""
        self.detail = (
            f"after move {event.moves_done} a person moved {layout[src]} {src}->{dst}{waited}: "
            f"{shelf_text(layout)} -> {shelf_text(after)}"
        )

    def finish(self) -> None:
        if self.detail is None and self._chosen is not None:
            src, dst, _ = self._chosen
            self.detail = f"not applied: the robot's hand was in the way of {src}->{dst} at every later step"


def run_trial(
    cell: CellClient, spec: TrialSpec, target: Sequence[TargetToken], slip_when: str = "lift", forget_calibration: bool = False
) -> TrialRecord:
    """One trial: seeded layout, the fault, the job to its end, and truth; never raises for a job's failure.
    Raises CellGone when the cell stops answering. `forget_calibration`: start from cell.yaml's mount."""
    record = TrialRecord(spec=spec, target=list(target))
    started = time.monotonic()
    try:
        if forget_calibration:
            cell.forget_calibration()
        record.initial_truth = cell.reset(spec.layout_seed)
        record.lower_bound = cell.plan(record.initial_truth, target).lower_bound
        paper = cell.plan(record.initial_truth, target, strategy="paper")
        record.paper_greedy_moves = paper.num_moves if paper.feasible else None
        person = _Person(cell, spec.fault_seed) if spec.fault == "disturb" else None
        if spec.fault == "slip":
            record.fault_applied = cell.fault(slip_next_grasp=True, slip_when=slip_when).slip_next_grasp
        started = time.monotonic()
        record.job_id = cell.start_job(target)
        record.recording = cell.recording_of(record.job_id)

        timeline: list[str] = []

        def on_event(event: JobEvent) -> None:
            timeline.append(f"{event.to_phase}: {event.reason}")
            if record.first_plan_moves is None and event.from_phase == "planning":
                record.first_plan_moves = event.moves_planned
            if person is not None:
                person.on_event(event)

        job = cell.follow(record.job_id, on_event)
        # the job's own span, accepted to ended
        record.wall_s = job.finished_at - job.created_at if job.finished_at else time.monotonic() - started
        _take_job(record, job)
        if person is not None:
            person.finish()
            record.fault_applied = person.applied
            record.fault_detail = person.detail or "not applied: no move was followed by another"
        if spec.fault == "slip":
            # a slip armed but never consumed (a job with no grasp) must not leak into the next trial
            left_armed = cell.fault().slip_next_grasp
            if left_armed:
                cell.fault(slip_next_grasp=False)
            record.fault_applied = not left_armed
            what = "slips as it is lifted" if slip_when == "lift" else "drops the book in transfer"
            record.fault_detail = f"the first grasp {what}" + (" (never used: no grasp)" if left_armed else "")
        truth = cell.full_truth()
        _take_truth(record, truth)
        record.calibration_error_mm, record.calibration_error_deg = mount_error(cell.calibration(), truth)
        if record.outcome != "success":
            record.timeline = timeline  # the job's own account, to explain the failure
    except (RequestFailed, httpx.TransportError) as exc:
        record.wall_s = record.wall_s or time.monotonic() - started
        record.error = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, httpx.TransportError) or getattr(exc, "kind", "") == "timeout":
            raise CellGone(record.error) from exc
    except (RuntimeError, TimeoutError, httpx.HTTPStatusError) as exc:
        record.wall_s = record.wall_s or time.monotonic() - started
        record.error = f"{type(exc).__name__}: {exc}"
        try:
            record.final_truth = cell.truth()
        except RequestFailed:
            pass
    return record


def mount_error(status: CalibrationStatus, truth: SimTruth) -> tuple[float, float]:
    """The mount in force against the real one: position [mm] and rotation [deg] apart."""
    in_force, real = pose(status.mount_xyz, status.mount_rpy), from_pose(truth.camera_mount)
    return (
        float(np.linalg.norm(in_force.translation - real.translation) * 1e3),
        float(np.degrees(rotation_angle(in_force.rotation, real.rotation))),
    )


def _take_truth(record: TrialRecord, truth: SimTruth) -> None:
    record.final_truth = truth.layout
    record.arm_contacts, record.max_tracking_error = truth.arm_contacts, truth.max_tracking_error
    record.books_off_slots = [
        f"{b.color} at ({b.position[0]:.2f}, {b.position[1]:.2f}, {b.position[2]:.2f}) m, {'upright' if b.upright else 'fallen over'}"
        for b in truth.books
        if b.slot is None
    ]


def _take_job(record: TrialRecord, job: JobRecord) -> None:
    record.job_state, record.job_error = job.state, job.error
    record.moves_planned, record.moves_done = job.moves_planned, job.moves_done
    record.replans, record.grasp_retries, record.scans = job.replans, job.grasp_retries, job.scans
    record.place_retries = job.place_retries
    record.recalibrations, record.drift_alarms = job.recalibrations, len(job.drift_alarms)
    record.max_mount_shift_mm = job.max_mount_shift_mm
    record.robot_motion_s = job.robot_motion_s
    record.move_motion_s = [m.robot_motion_s for m in job.moves]


@contextmanager
def connected(api: str, endpoint: str | None, cell_name: str | None, recordings: Path | None) -> Iterator[CellClient]:
    """A client of a running cell: its REST API and a Zenoh session on its router."""
    session = open_session(connect=[endpoint] if endpoint else None)
    client = CellClient(api, session, cell_keys(cell_name), recordings)
    try:
        yield client
    finally:
        client.close()
        session.close()
