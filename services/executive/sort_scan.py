"""The sort's view of the shelf: the rows it looks at and in what order, the books it keeps clear of
(`BooksOnTheShelf`), and the checks on every scan: the camera mount's drift (look again, then
recalibrate or fail by policy), a book missing from a partial look (looked for in every row), a shelf
that cannot be read (looked at again), and what only a person can fix (`sort_target.check_usable`)."""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence

from schemas.config import BookConfig, ShelfConfig
from schemas.perception import MountCheck
from schemas.settings import Policy
from services.executive.calibration_job import Calibrating
from services.executive.cell import Cell, MountKeeper, Obstacle, ShelfScan
from services.executive.checks import BooksOnTheShelf, book_thicknesses, lost_books
from services.executive.job import Job, JobFailed
from services.executive.machine import EventListener
from services.executive.sort_target import check_usable


class ShelfJob(Calibrating, Job):
    """A job on the shelf: its rows and books, and scanning them with the checks above."""

    def __init__(
        self,
        job_id: str,
        cell: Cell,
        books: Sequence[BookConfig],
        shelf: ShelfConfig,
        policy: Policy = Policy(),
        listener: EventListener | None = None,
        on_scan: Callable[[ShelfScan], None] | None = None,
        clock: Callable[[], float] = time.time,
        keeper: MountKeeper | None = None,
    ):
        super().__init__(job_id, cell, books, policy, listener, clock, keeper)
        self.shelf = shelf
        self.slots_per_row = shelf.slots_per_row
        self.rows = range(shelf.rows)
        self.books = BooksOnTheShelf(shelf.slots_per_row)
        self.thicknesses = book_thicknesses(books)  # per class: the width a grasp of that class closes to
        self._size_of = {b.cls: b.size for b in books}
        self._largest = max((b.size for b in books), key=lambda size: size[1] * size[2])
        self._on_scan = on_scan
        self._last_row: int | None = None
        self._stale_rows: set[int] = set()  # rows not looked at since the last place
        self._inventory: Counter | None = None  # the books of the first scan: one missing is looked for in every row

    def _obstacles(self, *leave_out: int) -> list[Obstacle]:
        return self.books.obstacles(*leave_out)

    def _scan(self, phase: str, reason: str, rows: Sequence[int] | None = None) -> ShelfScan:
        """Look at `rows` in that order (default: every row, starting with the one the arm is already
        viewing); on a drift alarm, recalibrate (or fail, by policy) and look at every row again. A book
        missing from the rows looked at is looked for in the others before it counts as lost."""
        self.machine.go(phase, reason)
        scan = self._scan_rows(phase, rows)
        if self._drifted(scan.mount_check):  # one noisy frame (a reflection) is not a moved mount: look again
            self.machine.go(
                phase, f"the books seem shifted ({scan.mount_check.detail}): looking again before recalibrating"
            )
            scan = self._scan_rows(phase)
        while self._drifted(scan.mount_check):
            self._on_drift(scan.mount_check)
            self.machine.go(phase, "recalibrated: scanning the shelf again")
            scan = self._scan_rows(phase)
        if self._stale_rows and (
            scan.off_shelf or scan.problems or (self._inventory and lost_books(self._inventory, scan))
        ):
            self.machine.go(phase, "something is amiss in the rows looked at: looking at the rest of the shelf")
            scan = self._scan_rows(phase, sorted(self._stale_rows))
        if scan.problems and not scan.lying:  # a look again first: a noisy frame, a reflection
            self.machine.go(phase, "the shelf cannot be read (" + "; ".join(scan.problems) + "): looking again")
            scan = self._scan_rows(phase)
        check_usable(scan)
        return scan

    def _seen_whole(self, scan: ShelfScan) -> ShelfScan:
        """`scan`, or a look at the rows it did not see since the last place: a re-plan needs all of them."""
        if not self._stale_rows:
            return scan
        return self._scan(
            "verifying_place", "a re-plan: looking at the rest of the shelf first", sorted(self._stale_rows)
        )

    def _scan_rows(self, phase: str, rows: Sequence[int] | None = None) -> ShelfScan:
        rows = sorted(self.rows, key=lambda r: r != self._last_row) if rows is None else rows
        scan = None
        for row in rows:
            scan = self._capture(phase, row)
        assert scan is not None
        if scan.mount_check is not None:
            self.record.max_mount_shift_mm = max(self.record.max_mount_shift_mm, scan.mount_check.shift_norm_mm)
        return scan

    def _drifted(self, check: MountCheck | None) -> bool:
        """The books agree on a shift; or no row is readable, unless a calibration in this job already
        found the mount (then something else is wrong with the shelf, and the usual checks say what)."""
        if check is None:
            return False
        return check.shifted or (check.unreadable and self.record.recalibrations == 0)

    def _on_drift(self, check: MountCheck) -> None:
        self.record.drift_alarms.append(check)
        self.machine.note(f"calibration_drift: {check.detail}", "calibration_drift", mount_check=check)
        shift = f"median book shift {check.shift_norm_mm:.1f} mm {[round(v, 1) for v in check.shift_mm]}"
        if self.policy.on_drift == "fail":
            raise JobFailed(f"the camera mount seems to have moved ({check.detail}; {shift}); the drift policy is fail")
        if self.record.recalibrations >= self.policy.max_recalibrations:
            raise JobFailed(
                f"the camera mount still seems off after {self.record.recalibrations} recalibration(s): {check.detail}; {shift}"
            )
        self.record.recalibrations += 1
        n = f"{self.record.recalibrations}/{self.policy.max_recalibrations}"
        self._calibrate(self.policy.calibration_views, False, f"calibration_drift: {check.detail}; recalibrating ({n})")
        self._last_row = None  # the arm is at the board now

    def _look_at(self, slot: int, reason: str) -> ShelfScan:
        self.machine.go("scanning", reason)
        return self._capture("scanning", slot // self.slots_per_row)

    def _capture(self, phase: str, row: int) -> ShelfScan:
        self.record.robot_motion_s += self._attempt(phase, lambda: self.cell.view(row, self._obstacles()))
        self._last_row = row
        scan = self._attempt(phase, lambda: self.cell.scan([row]))
        self._stale_rows.discard(row)
        self.books.seen(scan, [row])
        self._captured(scan.capture_s)
        self.record.final_shelf = list(scan.slots)
        if self._on_scan is not None:
            self._on_scan(scan)
        return scan
