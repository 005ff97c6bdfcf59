"""Running trials against a running cell, as a user would: the executive's REST API for the job, the
simulator's own Zenoh keys (reset, truth, disturb, fault) for the layout, the faults and the verdict,
and the sorter for the proven fewest moves. Only the evaluation reads truth; the executive never does.
"""

from __future__ import annotations

import re
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path

import httpx
import numpy as np

from schemas.calibration import CalibrationStatus
from schemas.common import shelf_text
from schemas.config import ShelfConfig
from schemas.executive import TERMINAL_STATES, JobEvent, JobRecord
from schemas.keys import Keys
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from schemas.sorter import ANY, PlanReply, PlanRequest
from schemas.target import TargetToken
from sonrt.bus import RequestFailed, open_session, request
from sonrt.config import cell_keys
from sonrt.recordings import recording_path
from sonrt.transforms import from_pose, rotation_angle
from sonrt_tools.client import api_client, job_events
from sonrt_tools.evaluation.campaign import KILLABLE, TrialRecord, TrialSpec, choose_disturbance

SIM_TIMEOUT_S = 30.0
JOB_TIMEOUT_S = 600.0
API_BACK_S = 60.0  # an executive the supervisor restarts answers within seconds


class CellGone(RuntimeError):
    """The cell cannot be reached any more: the campaign stops (and says so) rather than fail every trial."""


class CellClient:
    """The executive's REST API and the simulator's and sorter's Zenoh keys of one cell."""

    def __init__(
        self,
        api: str,
        session,
        keys: Keys,
        recordings: Path | None = None,
        kill: Callable[[str], str | None] | None = None,
        token: str | None = None,
    ):
        """`kill`: SIGKILLs a service of the cell by name and says what it did (a cell this campaign started);
        `token`: the API's operator token (default: this host's, sonrt.credentials)."""
        self.http = api_client(api, 30.0, token=token)
        self.session, self.keys = session, keys
        self.recordings = recordings
        self.kill = kill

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

    def disturb(self, src: int | None, dst: int | None, action: str = "move", cls: str | None = None) -> list:
        return self._ask(
            self.keys.sim_disturb, SimDisturb(action=action, src=src, dst=dst, cls=cls), LayoutReply
        ).layout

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

    def follow(
        self,
        job_id: str,
        on_event: Callable[[JobEvent], None],
        on_help: Callable[[JobRecord], None] | None = None,
        timeout_s: float = JOB_TIMEOUT_S,
    ) -> JobRecord:
        """Read the job's event stream to its end; then the job's record. A job that needs help or was
        interrupted (its executive restarted) is handed to `on_help` (the person), then resumed; a stream
        cut by an executive's death is read on once the executive is back."""
        deadline = time.monotonic() + timeout_s
        after = -1
        while time.monotonic() < deadline:
            try:
                for event in job_events(self.http, job_id, read_timeout_s=timeout_s, after_seq=after):
                    after = event.seq
                    on_event(event)
                    if event.state == "needs_help" or time.monotonic() > deadline:
                        break
                record = self.job(job_id)
            except httpx.TransportError:
                self.wait_for_api(deadline)
                continue
            if record.state in ("needs_help", "interrupted") and on_help is not None:
                on_help(record)
                answer = self.http.post(f"/jobs/{job_id}/resume")
                if answer.status_code != 202:
                    raise RuntimeError(f"POST /jobs/{job_id}/resume answered {answer.status_code}: {answer.text}")
                continue
            if record.state in TERMINAL_STATES or record.state == "needs_help":
                break
        record = self.job(job_id)
        if record.state not in TERMINAL_STATES:
            self.http.post(f"/jobs/{job_id}/cancel")
            raise TimeoutError(f"job {job_id} still {record.state} ({record.phase}) after {timeout_s:.0f} s: cancelled")
        return record

    def wait_for_api(self, deadline: float, every_s: float = 0.2) -> None:
        """Until the executive answers again (it was restarted); CellGone at `deadline` or after 60 s."""
        give_up = min(deadline, time.monotonic() + API_BACK_S)
        while True:
            try:
                self.http.get("/health").raise_for_status()
                return
            except httpx.HTTPError as exc:
                if time.monotonic() > give_up:
                    raise CellGone(f"the executive did not come back within {API_BACK_S:.0f} s: {exc}") from exc
                time.sleep(every_s)  # polling a process that is starting: nothing to wait on but its port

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
_PERSON_RETRY_PHASES = frozenset(
    {"moving_to_pick", "grasping", "verifying_grasp", "scanning", "moving_to_place", "placing"}
)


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


LOST_FRAMES = 2
MOMENTS = 5  # the fault strikes at one of a job's first moments: a one-move job has five
ADDED_CLASSES = ("R", "grey")  # the strangers the simulator has: one more R, one of a color no class has
BURST_FRAMES, BURST_DEPTH_NOISE = 2, 0.05
# Where a fault at "any moment" may strike: the arm approaching, grasping, carrying, inserting, looking.
# Not while the job looks at the shelf after a place: after its last look, nothing the cell could do would see it.
_MOMENT_PHASES = frozenset({"moving_to_pick", "grasping", "verifying_grasp", "moving_to_place", "placing"})
_HEADING_TO = re.compile(r"(?:carrying|placing) \S+ (?:in|to) slot (\d+)")


class _AtAMoment:
    """A fault at a seeded random moment of the job: the n-th event in one of `_MOMENT_PHASES` (or the first
    one after it where the fault can be applied: a person waits while the robot's hand is in the way)."""

    def __init__(self, cell: CellClient, kind: str, seed: int):
        self.cell, self.kind = cell, kind
        self.rng = np.random.default_rng(seed)
        self.at = int(self.rng.integers(1, MOMENTS + 1))
        self.seen = 0
        self.detail: str | None = None
        self.applied_at: float | None = None  # monotonic time the fault struck
        self.waited = 0

    def on_event(self, event: JobEvent) -> None:
        if self.applied_at is not None or self.detail is not None or event.to_phase not in _MOMENT_PHASES:
            return
        self.seen += 1
        if self.seen < self.at:
            return
        moment = f"during {event.to_phase} ({event.reason})"
        try:
            what = self._strike(event)
        except RequestFailed as exc:
            if exc.kind == "blocked":
                self.waited += 1
                return
            self.detail = f"not applied {moment}: {exc}"
            return
        if what is None:
            return  # nothing to act on now: the next moment
        self.applied_at = time.monotonic()
        waited = f" (after waiting {self.waited} step(s) for the robot's hand)" if self.waited else ""
        self.detail = f"{what} {moment}{waited}"

    def _strike(self, event: JobEvent) -> str | None:
        if self.kind == "frames":
            self.cell.fault(lose_frames=LOST_FRAMES)
            return f"the next {LOST_FRAMES} camera frames lost"
        if self.kind == "noise":
            self.cell.fault(noise_burst_frames=BURST_FRAMES, noise_burst_depth=BURST_DEPTH_NOISE)
            return f"a burst of depth noise ({BURST_DEPTH_NOISE * 100:.0f} cm at 1 m) on the next {BURST_FRAMES} frames"
        if self.kind == "kill":
            if self.cell.kill is None:
                self.detail = "not applied: the campaign did not start the cell (no process to kill)"
                return None
            return self.cell.kill(str(self.rng.choice(KILLABLE)))
        truth = self.cell.full_truth()
        if self.kind == "add":
            empties = [k for k, token in enumerate(truth.layout) if token is None]
            if not empties:
                return None
            dst, cls = int(self.rng.choice(empties)), str(self.rng.choice(ADDED_CLASSES))
            self.cell.disturb(None, dst, "add", cls)
            return f"a person put a {cls} book the cell does not own into slot {dst}"
        standing = [b.slot for b in truth.books if b.slot is not None]
        if not standing:
            return None
        src = int(self.rng.choice(standing))
        layout = truth.layout
        if self.kind == "take":
            self.cell.disturb(src, None, "take")
            return f"a person took {layout[src]} from slot {src}"
        if self.kind == "knock":
            self.cell.disturb(src, None, "knock")
            return f"a person knocked {layout[src]} over in slot {src}"
        empties = [k for k, token in enumerate(layout) if token is None]
        heading = _HEADING_TO.search(event.reason) if event.to_phase in ("moving_to_place", "placing") else None
        if heading and int(heading.group(1)) in empties and self.rng.random() < 0.5:
            dst = int(heading.group(1))  # into the slot the arm is carrying a book to
        elif empties:
            dst = int(self.rng.choice(empties))
        else:
            return None
        if dst == src:
            return None
        self.cell.disturb(src, dst)
        return f"a person moved {layout[src]} {src}->{dst}" + (
            " (the slot the arm was heading for)" if heading and dst == int(heading.group(1)) else ""
        )

    def finish(self) -> str:
        if self.detail is None:
            self.detail = f"not applied: the job had {self.seen} moment(s), the fault was due at the {self.at}th"
        return self.detail


def person_fixes(truth: SimTruth, target: Sequence[TargetToken], shelf: ShelfConfig) -> list[SimDisturb]:
    """What a person does for a job that needs help: every book in no slot (dropped, taken away, knocked
    over) back upright: a lying one in the slot it lies in, another in an empty slot the target wants
    its class in (else any empty slot). Pure: from truth."""
    taken = {k for k, token in enumerate(truth.layout) if token is not None}
    fixes = []
    stray = [b for b in truth.books if b.slot is None and not b.held]
    for book in sorted(stray, key=lambda b: b.upright):  # lying ones first: their own slot
        if not book.upright:
            floors = [shelf.slot_floor(k) for k in range(shelf.num_slots)]
            near = min(
                range(shelf.num_slots),
                key=lambda k: abs(floors[k][1] - book.position[1]) + abs(floors[k][2] - book.position[2]),
            )
            if near not in taken:
                fixes.append(SimDisturb(action="return", dst=near, cls=book.color))
                taken.add(near)
                continue
        free = [k for k in range(shelf.num_slots) if k not in taken]
        wanted = [k for k in free if target[k] == book.color] or free
        if wanted:
            fixes.append(SimDisturb(action="return", dst=wanted[0], cls=book.color))
            taken.add(wanted[0])
    # books the target has no place for (a person brought them): taken away, from slots that want another
    wanted_count = Counter(t for t in target if t is not None and t != ANY)
    present = Counter(token for token in truth.layout if token is not None)
    for cls, surplus in (present - wanted_count).items():
        extra = [k for k, token in enumerate(truth.layout) if token == cls and target[k] not in (cls, ANY)]
        fixes += [SimDisturb(action="take", src=k) for k in extra[:surplus]]
    return fixes


class _Helper:
    """The simulated person (or operator) a job asks for: after a seeded delay, puts the shelf right
    (`person_fixes`) and lets the trial resume the job."""

    def __init__(
        self,
        cell: CellClient,
        target: Sequence[TargetToken],
        shelf: ShelfConfig,
        seed: int,
        delay_s: tuple[float, float],
    ):
        self.cell, self.target, self.shelf = cell, target, shelf
        self.rng = np.random.default_rng(seed + 17)
        self.delay_s = delay_s
        self.reasons: list[str] = []

    def __call__(self, record: JobRecord) -> None:
        self.reasons.append(record.help_needed or f"{record.state}: {record.error}")
        if len(self.reasons) > MAX_HELPS:
            raise RuntimeError(f"the job asked for a person {len(self.reasons)} times: {self.reasons[-1]}")
        time.sleep(float(self.rng.uniform(*self.delay_s)))  # the person's walk to the shelf (the modelled delay)
        if record.state == "interrupted":
            return  # the operator only resumes: nothing on the shelf needs a hand
        for fix in person_fixes(self.cell.full_truth(), self.target, self.shelf):
            self.cell.disturb(fix.src, fix.dst, fix.action, fix.cls)


MAX_HELPS = 3
PERSON_DELAY_S = (0.5, 2.0)


def run_trial(
    cell: CellClient,
    spec: TrialSpec,
    target: Sequence[TargetToken],
    slip_when: str = "lift",
    forget_calibration: bool = False,
    shelf: ShelfConfig | None = None,
    person_delay_s: tuple[float, float] = PERSON_DELAY_S,
) -> TrialRecord:
    """One trial: seeded layout, the fault, the job to its end (a person helping where it asks), and
    truth; never raises for a job's failure. Raises CellGone when the cell stops answering.
    `forget_calibration`: start from cell.yaml's mount."""
    from sonrt.config import load_cell_config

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
        moment = (
            _AtAMoment(cell, spec.fault, spec.fault_seed)
            if spec.fault in ("anytime", "take", "knock", "kill", "frames", "noise", "add")
            else None
        )
        slip = {"slip": slip_when, "drop": "transfer"}.get(spec.fault)
        if slip is not None:
            record.fault_applied = cell.fault(slip_next_grasp=True, slip_when=slip).slip_next_grasp
        helper = _Helper(cell, target, shelf or load_cell_config().shelf, spec.fault_seed, person_delay_s)
        started = time.monotonic()
        record.job_id = cell.start_job(target)
        record.recording = cell.recording_of(record.job_id)

        timeline: list[str] = []
        struck: list[float] = []

        def on_event(event: JobEvent) -> None:
            timeline.append(f"{event.to_phase}: {event.reason}")
            if record.first_plan_moves is None and event.from_phase == "planning":
                record.first_plan_moves = event.moves_planned
            if person is not None and not person.applied:
                person.on_event(event)
                if person.applied:
                    struck.append(time.monotonic())
            if moment is not None:
                moment.on_event(event)
            if slip is not None and not struck and event.to_phase == "moving_to_place":
                struck.append(time.monotonic())  # the first carry: where the armed slip strikes

        job = cell.follow(record.job_id, on_event, on_help=helper)
        ended = time.monotonic()
        # the job's own span, accepted to ended
        record.wall_s = job.finished_at - job.created_at if job.finished_at else ended - started
        _take_job(record, job)
        record.helped, record.help_reasons = len(helper.reasons), helper.reasons
        if person is not None:
            person.finish()
            record.fault_applied = person.applied
            record.fault_detail = person.detail or "not applied: no move was followed by another"
        if spec.fault in ("frames", "noise"):
            left = cell.fault()  # frames a job never asked for must not leak into the next trial
            if left.lose_frames or left.noise_burst_frames:
                cell.fault(lose_frames=0, noise_burst_frames=0)
        if moment is not None:
            record.fault_detail = moment.finish()
            record.fault_applied = moment.applied_at is not None
            if moment.applied_at is not None:
                struck.append(moment.applied_at)
        if slip is not None:
            # a slip armed but never consumed (a job with no grasp) must not leak into the next trial
            left_armed = cell.fault().slip_next_grasp
            if left_armed:
                cell.fault(slip_next_grasp=False)
            record.fault_applied = not left_armed
            what = "slips as it is lifted" if slip == "lift" else "drops the book in transfer"
            record.fault_detail = f"the first grasp {what}" + (" (never used: no grasp)" if left_armed else "")
        if record.fault_applied and struck:
            record.recovery_s = ended - struck[0]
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
        with suppress(RequestFailed):
            record.final_truth = cell.truth()
    return record


def mount_error(status: CalibrationStatus, truth: SimTruth) -> tuple[float, float]:
    """The mount in force against the real one: position [mm] and rotation [deg] apart."""
    in_force, real = from_pose(status.mount), from_pose(truth.camera_mount)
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
def connected(
    api: str,
    endpoint: str | None,
    cell_name: str | None,
    recordings: Path | None,
    kill: Callable[[str], str | None] | None = None,
    token: str | None = None,
) -> Iterator[CellClient]:
    """A client of a running cell: its REST API and a Zenoh session on its router."""
    session = open_session(connect=[endpoint] if endpoint else None)
    client = CellClient(api, session, cell_keys(cell_name), recordings, kill, token)
    try:
        yield client
    finally:
        client.close()
        session.close()
