"""What every job shares: its record and state machine, cancellation (checked before and after every
step; the cell's `stop()` aborts a motion in flight where the robot allows it), and a dependency that
disappears pausing the job until it is back (or failing it after a bounded time; on resuming a pick or
a place the hand is asked what it holds first). The sort is `sort_job.py` (a person's help, the shelf's
books per class: the sort's own), the calibration `calibration_job.py`. No Zenoh here: the cell is
given (`cell.Cell`)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import TypeVar

from schemas.config import BookConfig
from schemas.executive import TERMINAL_STATES, JobKind, JobRecord
from schemas.settings import Policy
from services.executive.cell import Cell, DependencyLost, MountKeeper, Obstacle, StepFailed
from services.executive.checks import book_thicknesses, width_problem
from services.executive.machine import TRANSITIONS_OF_KIND, EventListener, JobMachine

T = TypeVar("T")


class Cancelled(Exception):
    pass


class JobFailed(Exception):
    pass


class Job:
    """What every job shares: the record and the state machine, cancellation, pausing for a lost
    dependency. Subclasses say their `kind` and write `_procedure`."""

    kind: JobKind

    def __init__(
        self,
        job_id: str,
        cell: Cell,
        books: Sequence[BookConfig],
        policy: Policy = Policy(),
        listener: EventListener | None = None,
        clock: Callable[[], float] = time.time,
        keeper: MountKeeper | None = None,
    ):
        self.cell = cell
        self.policy = policy
        self.keeper = keeper
        self.all_thicknesses = tuple(sorted({t for ts in book_thicknesses(books).values() for t in ts}))
        self._listener = listener
        self._clock = clock
        self._cancel = threading.Event()
        self._cancel_reason = "cancelled by request"
        self.continuing = False
        self._wake = threading.Condition()  # notified on a cancel (and a sort's resume)
        self.record = JobRecord(job_id=job_id, kind=self.kind, state="queued", phase="queued", created_at=clock())
        self.machine = JobMachine(job_id, self._on_event, clock, TRANSITIONS_OF_KIND[self.kind])

    def continue_run(self, earlier: JobRecord, events: int) -> None:
        """Make this job a new run of `earlier`, which an executive's stop interrupted (`events` of its
        events are stored): its record and counters go on, its next event is number `events`."""
        self.continuing = True  # until its first event: the phase is still the earlier run's end
        self.record = earlier.model_copy(deep=True)
        self.record.resumed_runs += 1
        self.record.error = None
        self.record.finished_at = None
        self.machine = JobMachine(
            self.record.job_id, self._on_event, self._clock, TRANSITIONS_OF_KIND[self.kind], (earlier.phase, events)
        )

    # control from other threads
    def cancel(self, reason: str = "cancelled by request") -> None:
        self._cancel_reason = reason
        self._cancel.set()
        with self._wake:
            self._wake.notify_all()
        self.cell.stop()

    @property
    def cancel_requested(self) -> bool:
        return self._cancel.is_set()

    def _on_event(self, event) -> None:
        self.continuing = False
        self.record.phase = event.to_phase
        self.record.state = event.state
        if event.state in TERMINAL_STATES:
            self.record.finished_at = event.time
        if self._listener is not None:
            self._listener(event)

    def run(self) -> JobRecord:
        self.record.started_at = self._clock()
        try:
            if self.cancel_requested:
                raise Cancelled("cancelled before it started")
            self.machine.go("succeeded", self._procedure())
        except Cancelled as exc:
            self._finish("cancelled", str(exc))
        except JobFailed as exc:
            self._finish("failed", str(exc))
        except Exception as exc:  # a bug or an unexpected reply must still end the job, never hang it
            self._finish("failed", f"internal error: {type(exc).__name__}: {exc}")
        return self.record

    def _procedure(self) -> str:
        """The job's work; returns the reason it succeeded, raises JobFailed or Cancelled otherwise."""
        raise NotImplementedError

    def _obstacles(self, *leave_out: int) -> list[Obstacle]:
        """The books the job's motions keep clear of (a calibration job has seen none)."""
        return []

    def _finish(self, state: str, reason: str) -> None:
        try:
            if width_problem(self.cell.gripper_width(), self.all_thicknesses, self.policy.width_tolerance_m) is None:
                reason += " (the gripper still holds a book)"
        except (DependencyLost, StepFailed):
            reason += " (the gripper could not be asked what it holds)"
        self.record.error = reason
        self.machine.go(state, reason)

    # steps: cancellation and dependency loss are handled here, once
    def _step(self, phase: str, reason: str, action: Callable[[], T]) -> T:
        self.machine.go(phase, reason)
        return self._attempt(phase, action)

    def _motion(
        self, phase: str, reason: str, action: Callable[[], float], on_resume: Callable[[], float | None] | None = None
    ) -> None:
        """A step whose result is its motion time; an empty reason stays in the current phase."""
        if reason:
            self.machine.go(phase, reason)
        self.record.robot_motion_s += self._attempt(phase, action, on_resume)

    def _captured(self, capture_s: float) -> None:
        """A capture done: counted, and its frame periods in the job's robot time."""
        self.record.scans += 1
        self.record.capture_s += capture_s
        self.record.robot_motion_s += capture_s

    def _attempt(self, phase: str, action: Callable[[], T], on_resume: Callable[[], T | None] | None = None) -> T:
        """Run `action`; on a lost dependency pause, then resume: `on_resume` may say the step is
        already done (its result), else the action runs again."""
        resumed = False
        while True:
            self._checkpoint()
            try:
                missing = self.cell.missing_services()
                if missing:
                    raise DependencyLost(missing)
                result = on_resume() if resumed and on_resume is not None else None
                if result is None:
                    result = action()
            except DependencyLost as lost:
                if self.cancel_requested:
                    raise Cancelled(f"cancelled during {phase}") from lost
                self._pause(phase, lost)
                resumed = True
                continue
            except StepFailed as exc:
                self._checkpoint()  # an aborted motion after a cancel is the cancel, not a failure
                raise JobFailed(f"{phase}: {exc}") from exc
            self._checkpoint()
            return result

    def _checkpoint(self) -> None:
        if self.cancel_requested:
            raise Cancelled(f"{self._cancel_reason} during {self.machine.phase}")

    def _pause(self, phase: str, lost: DependencyLost) -> None:
        self.cell.stop()
        names = set(lost.services)
        timeout = self.policy.dependency_timeout_s
        self.machine.go("paused", f"{lost}; the arm is stopped, waiting up to {timeout:g} s")
        missing = self.cell.wait_for_services(names, timeout, lambda: self.cancel_requested)
        self._checkpoint()
        if missing:
            raise JobFailed(
                f"{', '.join(sorted(missing))} did not come back within {timeout:g} s (lost during {phase})"
            )
        self.machine.go(phase, f"{', '.join(sorted(names))} back; resuming {phase}")
