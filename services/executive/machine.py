"""The job state machine: one explicit transition table, and an event for every transition.

The sort procedure (`job.py`) says where it goes next; this module only checks that the step is
allowed by the table, records it, and hands the event to a listener (the runner publishes and
stores it). A step the table does not allow is a bug in the procedure and raises at once.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, get_args

from schemas.executive import TERMINAL_STATES, JobEvent, JobState, MoveRecord, Phase

PHASES: tuple[str, ...] = get_args(Phase)
ACTIVE_PHASES = frozenset(PHASES) - TERMINAL_STATES - {"queued"}
# Every active phase may end the job or pause it for a lost dependency.
_EXITS = frozenset({"failed", "cancelled", "paused"})

_FORWARD: dict[str, frozenset[str]] = {
    "queued": frozenset({"scanning"}),
    # scanning -> scanning: a look at one slot that turns into a scan of the whole shelf
    "scanning": frozenset({"scanning", "planning", "moving_to_pick", "final_verification"}),
    "planning": frozenset({"moving_to_pick", "final_verification"}),
    "moving_to_pick": frozenset({"grasping"}),
    "grasping": frozenset({"verifying_grasp"}),
    # a failed grasp looks at the slot again (scanning), or the slot turned out empty and the shelf is re-planned
    "verifying_grasp": frozenset({"moving_to_place", "scanning"}),
    # a carry the collision reflex stopped goes to another slot (moving_to_place), or, the book lost, the
    # shelf is scanned (scanning)
    "moving_to_place": frozenset({"placing", "moving_to_place", "scanning"}),
    "placing": frozenset({"verifying_place"}),
    "verifying_place": frozenset({"moving_to_pick", "planning", "final_verification"}),
    "final_verification": frozenset({"succeeded", "planning"}),
    "paused": ACTIVE_PHASES - {"paused"},  # resume where the job was
}

TRANSITIONS: dict[str, frozenset[str]] = {
    phase: (_FORWARD.get(phase, frozenset()) | (_EXITS - {phase} if phase in ACTIVE_PHASES else frozenset()))
    for phase in PHASES
}
TRANSITIONS["queued"] = TRANSITIONS["queued"] | {"failed", "cancelled"}


def state_of(phase: str) -> JobState:
    """The coarse state a user sees for a phase."""
    if phase in TERMINAL_STATES or phase == "queued":
        return phase  # type: ignore[return-value]
    return "running"


class IllegalTransition(RuntimeError):
    pass


EventListener = Callable[[JobEvent], None]


class JobMachine:
    """The phase of one job plus its event log. Thread-safe: the API reads it while the job runs."""

    def __init__(self, job_id: str, listener: EventListener | None = None, clock: Callable[[], float] = time.time):
        self.job_id = job_id
        self._listener = listener
        self._clock = clock
        self._lock = threading.Lock()
        self._phase: str = "queued"
        self.events: list[JobEvent] = []
        self.moves_done = 0
        self.moves_planned = 0

    @property
    def phase(self) -> str:
        return self._phase

    @property
    def state(self) -> JobState:
        return state_of(self._phase)

    @property
    def finished(self) -> bool:
        return self._phase in TERMINAL_STATES

    def can_go(self, to: str) -> bool:
        return to in TRANSITIONS[self._phase]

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
            if to not in TRANSITIONS[self._phase]:
                raise IllegalTransition(f"job {self.job_id}: {self._phase} -> {to} is not a transition ({reason})")
            event = self._event("transition", self._phase, to, reason)
            self._phase = to
            self.events.append(event)
        self._notify(event)
        return event

    def record_move(self, move: MoveRecord) -> JobEvent:
        with self._lock:
            self.moves_done = move.index + 1
            event = self._event("move", self._phase, self._phase, f"moved {move.item} from slot {move.src} to {move.dst}", move)
            self.events.append(event)
        self._notify(event)
        return event

    def _event(self, kind: str, src: str, dst: str, reason: str, move: MoveRecord | None = None) -> JobEvent:
        return JobEvent(
            job_id=self.job_id,
            seq=len(self.events),
            kind=kind,  # type: ignore[arg-type]
            from_phase=src,  # type: ignore[arg-type]
            to_phase=dst,  # type: ignore[arg-type]
            state=state_of(dst),
            reason=reason,
            time=self._clock(),
            moves_done=self.moves_done,
            moves_planned=self.moves_planned,
            move=move,
        )

    def _notify(self, event: JobEvent) -> None:
        if self._listener is not None:
            self._listener(event)
