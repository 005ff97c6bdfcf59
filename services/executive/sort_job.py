"""The sort procedure with closed-loop verification and recovery, written against an abstract `Cell`.

No Zenoh here: `zenoh_cell.ZenohCell` is the real cell, tests use a fake one. The procedure:

1. scan every row (its view pose, a capture), plan with the sorter;
2. per move: pick (one motion: approach, close, lift, retreat), verify the grasp (the hand closed on
   an object, and after the lift the gripper is still as wide as a book of that class; a failed grasp
   is retried from a fresh look at the slot, a bounded number of times), place, look at the rows the
   move changed (the destination's, then the source's; every row after a plan's last move, or always
   with the `all_rows` policy: a look at a row nothing touched repeats what the last capture proved).
   Anything amiss in a partial look (a book missing, a mismatch) is looked at across every row first.
   No look while a book is in the hand: it fills the wrist camera's view. A carry the
   arm's collision reflex stops (the slot was taken since the last scan) goes to another free slot;
3. a perceived shelf that differs from the expected one (a book dropped in transit into another slot,
   a person moved one) is re-planned from what was perceived, a bounded number of times; a book that
   is no longer on the shelf fails the job and says so;
4. the job succeeds only when the last scan equals the target.

Every full scan carries perception's mount check. When it raises a drift alarm (the books all shifted
alike against the shelf, or no row readable) the policy decides: `recalibrate` (default) moves the arm
through the calibration board's views, puts the new calibration in force and scans the shelf again;
`fail` ends the job with the measured shift as its reason (calibration_job.py).

Cancellation and lost dependencies are the `Job` base's (job.py). The rooms: this module (the procedure:
scan, plan, execute, verify, re-plan; a person's help), `sort_target.py` (what the books on the shelf
allow of the target, what only a person can fix), `sort_moves.py` (a move: the verified pick, the
re-routed place), `sort_scan.py` (looking at the shelf, the mount's drift).
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence

from schemas.common import shelf_text
from schemas.config import BookConfig, ShelfConfig
from schemas.executive import UNKNOWN_OBJECT, JobKind
from schemas.settings import Policy
from schemas.sorter import matches_target
from schemas.target import TargetToken
from services.executive.cell import Cell, MountKeeper, Plan, ShelfScan
from services.executive.job import JobFailed
from services.executive.machine import EventListener
from services.executive.sort_moves import MovingJob
from services.executive.sort_target import NeedsHelp, reachable_target


class SortJob(MovingJob):
    """One sort job: drives `JobMachine` through the procedure above and keeps the job record."""

    kind: JobKind = "sort"

    def __init__(
        self,
        job_id: str,
        target: Sequence[TargetToken],
        cell: Cell,
        books: Sequence[BookConfig],
        shelf: ShelfConfig,
        policy: Policy = Policy(),
        listener: EventListener | None = None,
        on_scan: Callable[[ShelfScan], None] | None = None,
        clock: Callable[[], float] = time.time,
        keeper: MountKeeper | None = None,
    ):
        super().__init__(job_id, cell, books, shelf, policy, listener, on_scan, clock, keeper)
        self.record.target = list(target)
        self._resumed = threading.Event()  # a person's resume of a job in needs_help
        self._replans_before = 0  # re-plans before the last time a person fixed the shelf

    def resume(self) -> None:
        """A person fixed what the job needed help with: it goes on from a fresh scan."""
        self._resumed.set()
        with self._wake:
            self._wake.notify_all()

    def _procedure(self) -> str:
        scan = self._finish_interrupted_move() if self.machine.phase == "interrupted" else None
        reason = "job started: scanning the shelf"
        while True:
            try:
                if scan is None:
                    scan = self._scan("scanning", reason)
                if self.record.initial_shelf is None:
                    self.record.initial_shelf = list(scan.slots)
                self._inventory = self._inventory or Counter(s for s in scan.slots if s is not None)
                self._sort_from(scan)
                return f"the shelf shows the target {shelf_text(self.record.target)}"
            except NeedsHelp as needed:
                self._await_help(str(needed))
                self._replans_before = self.record.replans  # a fixed shelf gets its own re-plans
                # what the person left is the shelf from now on (a book taken away for good, one added)
                self._inventory = None
                scan, reason = None, "scanning the shelf a person fixed"

    def _sort_from(self, scan: ShelfScan) -> None:
        mismatch = None
        while True:
            current = scan
            target, notes = reachable_target(self.record.target, current.slots)
            reason = f"perceived {shelf_text(current.slots)}, target {shelf_text(target)}"
            if notes:
                reason += f" (as far as the shelf allows: {'; '.join(notes)})"
            if mismatch is not None:
                n = f"{self.record.replans - self._replans_before}/{self.policy.max_replans}"
                reason = f"re-planning ({n}) from the perceived shelf: {mismatch}; {reason}"
            plan = self._step("planning", reason, lambda: self.cell.plan(current.slots, target))
            if plan.feasible and any(m.item == UNKNOWN_OBJECT for m in plan.moves):
                plan = Plan(False, (), "only by moving the object of no known color")
            if not plan.feasible and notes:  # what a person must do first is what stands in the way
                raise NeedsHelp("; ".join(notes))
            if not plan.feasible:
                raise JobFailed(
                    f"the sorter finds no way from {shelf_text(current.slots)} to {shelf_text(target)}: "
                    f"{plan.reason or 'infeasible'}"
                )
            self.record.moves_planned = self.machine.moves_planned = self.record.moves_done + len(plan.moves)
            scan, mismatch = self._execute(plan.moves, scan)
            if mismatch is None:
                self.machine.go("final_verification", f"comparing {shelf_text(scan.slots)} with the target")
                if matches_target(scan.slots, self.record.target):
                    return
                if matches_target(scan.slots, target) and notes:
                    _, notes = reachable_target(self.record.target, scan.slots)  # where the books stand now
                    raise NeedsHelp("; ".join(notes))
                mismatch = f"the shelf shows {shelf_text(scan.slots)}, not the target {shelf_text(target)}"
            if self.record.replans - self._replans_before >= self.policy.max_replans:
                raise JobFailed(f"gave up after {self.record.replans} re-plans: {mismatch}")
            self.record.replans += 1

    def _await_help(self, reason: str) -> None:
        """Wait in needs_help until a person resumes the job (then it is in scanning), or cancels it, or
        the policy's help timeout passes (then it fails)."""
        self._resumed.clear()
        self.record.help_needed = reason
        timeout = self.policy.help_timeout_s
        self.machine.go(
            "needs_help", f"{reason}; waiting up to {timeout:g} s for POST /jobs/{self.record.job_id}/resume"
        )
        deadline = time.monotonic() + timeout
        with self._wake:
            while not self._resumed.is_set() and not self.cancel_requested and time.monotonic() < deadline:
                self._wake.wait(deadline - time.monotonic())
        self._checkpoint()
        if not self._resumed.is_set():
            raise JobFailed(f"nobody resumed the job within {timeout:g} s: {reason}")
        self.record.help_needed = None
        self.record.helped += 1
        self.machine.go("scanning", "resumed by a person: scanning the shelf")
