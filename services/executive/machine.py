"""The job state machine: one explicit transition table per kind of job, and an event for every transition.

A sort succeeds only through its final verification; a calibration job only from calibrating. The
procedure (`job.py`) says where it goes next; this module only checks that the step is
allowed by the table, records it, and hands the event to a listener (the runner publishes and
stores it). A step the table does not allow is a bug in the procedure and raises at once.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import get_args

from schemas.calibration import CameraCalibration
from schemas.executive import TERMINAL_STATES, EventKind, JobEvent, JobState, MoveRecord, Phase
from schemas.perception import MountCheck

PHASES: tuple[str, ...] = get_args(Phase)
ACTIVE_PHASES = frozenset(PHASES) - TERMINAL_STATES - {"queued"}
# Every active phase may end the job or pause it for a lost dependency.
_EXITS = frozenset({"failed", "cancelled", "paused"})
# A sort may stop for a person from any active phase (a book off the shelf, a lying book); a person's
# resume, or a resumed interrupted run, starts again from a scan of the shelf.
_WAITS = frozenset({"needs_help"})
_FROM_A_SCAN = frozenset({"scanning", "failed", "cancelled"})

_SORT: dict[str, frozenset[str]] = {
    "queued": frozenset({"scanning"}),
    # scanning -> scanning: a look at one slot that turns into a scan of the whole shelf;
    # -> calibrating: the scan's mount check raised a drift alarm
    "scanning": frozenset({"scanning", "planning", "moving_to_pick", "final_verification", "calibrating"}),
    "planning": frozenset({"moving_to_pick", "final_verification"}),
    "moving_to_pick": frozenset({"grasping"}),
    "grasping": frozenset({"verifying_grasp"}),
    # a failed grasp looks at the slot again (scanning), or the slot turned out empty and the shelf is re-planned
    "verifying_grasp": frozenset({"moving_to_place", "scanning"}),
    # a carry the collision reflex stopped goes to another slot (moving_to_place), or, the book lost, the
    # shelf is scanned (scanning)
    "moving_to_place": frozenset({"placing", "moving_to_place", "scanning"}),
    "placing": frozenset({"verifying_place"}),
    # verifying_place -> verifying_place: a look at the rows a move changed that turns into one at the rest
    "verifying_place": frozenset(
        {"verifying_place", "moving_to_pick", "planning", "final_verification", "calibrating"}
    ),
    "final_verification": frozenset({"succeeded", "planning"}),
    # a recalibration goes back to a fresh scan of the shelf
    "calibrating": frozenset({"scanning", "verifying_place"}),
}
_CALIBRATE: dict[str, frozenset[str]] = {
    "queued": frozenset({"calibrating"}),
    "calibrating": frozenset({"succeeded"}),
}


def _table(forward: dict[str, frozenset[str]], waits: frozenset[str] = frozenset()) -> dict[str, frozenset[str]]:
    """The forward steps, and from every active phase of the job's the exits (end, or pause and resume)
    and the `waits` for a person (resumed from a scan)."""
    used = set(forward) | {p for steps in forward.values() for p in steps} | {"paused"} | waits
    active = ACTIVE_PHASES & used
    table = {phase: frozenset() for phase in PHASES}
    for phase in active:
        table[phase] = forward.get(phase, frozenset()) | ((_EXITS | waits) - {phase})
    table["paused"] = frozenset(active - {"paused"} - waits) | {"failed", "cancelled"}  # resume where the job was
    for wait in waits:
        table[wait] = _FROM_A_SCAN
    table["queued"] = forward["queued"] | {"failed", "cancelled"}
    if waits:
        # a new run of a job the executive's stop interrupted: it asks the hand what it holds first
        table["interrupted"] = _FROM_A_SCAN | {"verifying_grasp"}
    return table


TRANSITIONS: dict[str, frozenset[str]] = _table(_SORT, _WAITS)
CALIBRATION_TRANSITIONS: dict[str, frozenset[str]] = _table(_CALIBRATE)
TRANSITIONS_OF_KIND = {"sort": TRANSITIONS, "calibrate": CALIBRATION_TRANSITIONS}


def state_of(phase: str) -> JobState:
    """The coarse state a user sees for a phase."""
    if phase in TERMINAL_STATES or phase in ("queued", "needs_help"):
        return phase  # type: ignore[return-value]
    return "running"


class IllegalTransition(RuntimeError):
    pass


EventListener = Callable[[JobEvent], None]


class JobMachine:
    """The phase of one job plus its event log. Thread-safe: the API reads it while the job runs."""

    def __init__(
        self,
        job_id: str,
        listener: EventListener | None = None,
        clock: Callable[[], float] = time.time,
        transitions: dict[str, frozenset[str]] = TRANSITIONS,
        resumed_from: tuple[str, int] | None = None,
    ):
        """`resumed_from`: (phase, number of events) of an earlier run of this job that this one continues."""
        self.job_id = job_id
        self.transitions = transitions
        self._listener = listener
        self._clock = clock
        self._lock = threading.Lock()
        self._phase: str = "queued" if resumed_from is None else resumed_from[0]
        self._first_seq = 0 if resumed_from is None else resumed_from[1]
        self.events: list[JobEvent] = []
        self.moves_done = 0
        self.moves_planned = 0

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def first_seq(self) -> int:
        """The seq of this run's first event (an earlier run's events are in the store)."""
        return self._first_seq

    def events_after(self, seq: int) -> list[JobEvent]:
        """This run's events with a seq above `seq`."""
        with self._lock:
            return self.events[max(0, seq + 1 - self._first_seq) :]

    @property
    def state(self) -> JobState:
        return state_of(self._phase)

    @property
    def finished(self) -> bool:
        return self._phase in TERMINAL_STATES

    def go(self, to: str, reason: str) -> JobEvent:
        event = self._transition(to, reason)
        assert event is not None
        return event

    def go_if(self, expected: str, to: str, reason: str) -> JobEvent | None:
        """`go` only if the machine is in `expected` now (atomically): for progress reported from another thread."""
        return self._transition(to, reason, expected)

    def _transition(self, to: str, reason: str, expected: str | None = None) -> JobEvent | None:
        with self._lock:
            if expected is not None and self._phase != expected:
                return None
            if to not in self.transitions[self._phase]:
                raise IllegalTransition(f"job {self.job_id}: {self._phase} -> {to} is not a transition ({reason})")
            event = self._event("transition", self._phase, to, reason)
            self._phase = to
            self.events.append(event)
        self._notify(event)
        return event

    def record_move(self, move: MoveRecord) -> JobEvent:
        with self._lock:
            self.moves_done = move.index + 1
        return self.note(f"moved {move.item} from slot {move.src} to {move.dst}", "move", move=move)

    def note(self, reason: str, kind: EventKind = "progress", **payload) -> JobEvent:
        """An event within the current phase: a move done, a calibration view, a drift alarm, a calibration.
        `payload`: the event's `move`, `mount_check` or `calibration`."""
        with self._lock:
            event = self._event(kind, self._phase, self._phase, reason, **payload)
            self.events.append(event)
        self._notify(event)
        return event

    def _event(
        self,
        kind: str,
        src: str,
        dst: str,
        reason: str,
        move: MoveRecord | None = None,
        mount_check: MountCheck | None = None,
        calibration: CameraCalibration | None = None,
    ) -> JobEvent:
        return JobEvent(
            job_id=self.job_id,
            seq=self._first_seq + len(self.events),
            kind=kind,  # type: ignore[arg-type]
            from_phase=src,  # type: ignore[arg-type]
            to_phase=dst,  # type: ignore[arg-type]
            state=state_of(dst),
            reason=reason,
            time=self._clock(),
            moves_done=self.moves_done,
            moves_planned=self.moves_planned,
            move=move,
            mount_check=mount_check,
            calibration=calibration,
        )

    def _notify(self, event: JobEvent) -> None:
        if self._listener is not None:
            self._listener(event)
