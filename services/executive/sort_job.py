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

Cancellation and lost dependencies are the `Job` base's (job.py).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence

from schemas.common import Token, shelf_text
from schemas.config import BookConfig, ShelfConfig
from schemas.executive import UNKNOWN_OBJECT, JobKind, MoveRecord, TargetToken
from schemas.perception import MountCheck
from schemas.settings import Policy
from schemas.sorter import ANY, Move, apply_move, matches_target
from services.executive.calibration_job import Calibrating
from services.executive.cell import Cell, GraspResult, MountKeeper, Obstacle, Plan, ShelfScan, StepFailed
from services.executive.checks import BooksOnTheShelf, grasp_problem, lost_books, scan_difference, width_problem
from services.executive.job import Job, JobFailed, NeedsHelp, Rescanned
from services.executive.machine import EventListener


class SortJob(Calibrating, Job):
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
        super().__init__(job_id, cell, books, policy, listener, clock, keeper, target)
        self.shelf = shelf
        self.slots_per_row = shelf.slots_per_row
        self.rows = range(shelf.rows)
        self.books = BooksOnTheShelf(shelf.slots_per_row)
        self._on_scan = on_scan
        self._last_row: int | None = None
        self._stale_rows: set[int] = set()  # rows not looked at since the last place
        self._inventory: Counter | None = None  # the books of the first scan: one missing is looked for in every row
        self._replans_before = 0  # re-plans before the last time a person fixed the shelf
        self._size_of = {b.cls: b.size for b in books}
        self._largest = max((b.size for b in books), key=lambda size: size[1] * size[2])

    def _obstacles(self, leave_out: int | None = None) -> list[Obstacle]:
        return self.books.obstacles(leave_out)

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
            target, notes = self._reachable_target(current.slots)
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
                    _, notes = self._reachable_target(scan.slots)  # where the books stand now
                    raise NeedsHelp("; ".join(notes))
                mismatch = f"the shelf shows {shelf_text(scan.slots)}, not the target {shelf_text(target)}"
            if self.record.replans - self._replans_before >= self.policy.max_replans:
                raise JobFailed(f"gave up after {self.record.replans} re-plans: {mismatch}")
            self.record.replans += 1

    def _reachable_target(self, slots: Sequence[Token]) -> tuple[list[TargetToken], list[str]]:
        """The target as far as the books on the shelf allow it, and what a person must do for the rest:
        a target slot whose class has too few books stays empty (where the person puts the missing book),
        an extra book the target has no slot for is left where it stands (for the person to take away)."""
        target = list(self.record.target)
        notes = []
        for k in [k for k, token in enumerate(slots) if token == UNKNOWN_OBJECT]:  # left where it stands
            wanted_there, target[k] = target[k], UNKNOWN_OBJECT
            if wanted_there is None:
                notes.append(f"slot {k} holds an object of no known color (left in place): take it away and resume")
            elif wanted_there != ANY:
                notes.append(
                    f"slot {k} holds an object of no known color where the target wants {wanted_there}: take it away and resume"
                )
        present = Counter(s for s in slots if s is not None and s != UNKNOWN_OBJECT)
        wanted = Counter(t for t in target if t is not None and t != ANY)
        for cls, count in (wanted - present).items():
            open_slots = [k for k, t in enumerate(target) if t == cls and slots[k] != cls][-count:]
            for k in open_slots:
                target[k] = None
            where = ", ".join(map(str, open_slots))
            notes.append(
                f"{count} {cls} book{'s' if count > 1 else ''} not on the shelf: put {'them' if count > 1 else 'it'} in slot {where} (or anywhere on the shelf) and resume"
            )
        surplus = present - wanted
        room = sum(1 for t in target if t == ANY)
        if sum(surplus.values()) > room:
            for cls, count in surplus.items():
                # the extra book stays, or goes, where the target leaves a slot empty: a person takes it from there
                standing = [k for k, s in enumerate(slots) if s == cls and target[k] in (None, ANY)]
                empty = [k for k, t in enumerate(target) if t is None and slots[k] is None]
                chosen = list(dict.fromkeys(standing + empty + [k for k, t in enumerate(target) if t is None]))[:count]
                for k in chosen:
                    target[k] = ANY
                if standing:
                    where = f"in slot {', '.join(map(str, standing[:count]))}"
                else:
                    where = f"(set down in slot {', '.join(map(str, chosen))}, where the target wants nothing)"
                notes.append(f"the target has no place for the {cls} book {where}: take it away and resume")
        return target, notes

    def _execute(self, moves: Sequence[Move], scan: ShelfScan) -> tuple[ShelfScan, str | None]:
        """Do the moves, verifying each; returns the last scan and what differed from the expectation.
        A move counts as done when the scan after it shows the book in its destination."""
        expected = scan.slots
        for index, move in enumerate(moves):
            started, motion_before = self._clock(), self.record.robot_motion_s
            scan, mismatch, attempts = self._do_move(move, scan, last=index == len(moves) - 1)
            if mismatch is not None:
                return self._seen_whole(scan), mismatch
            if scan.slots[move.dst] == move.item:
                self._record_move(move, attempts, self.record.robot_motion_s - motion_before, self._clock() - started)
            expected = apply_move(expected, move)
            mismatch = scan_difference(scan, expected)
            if mismatch is not None:
                return self._seen_whole(scan), f"after moving {move.item} {move.src}->{move.dst}: {mismatch}"
        return scan, None

    def _seen_whole(self, scan: ShelfScan) -> ShelfScan:
        """`scan`, or a look at the rows it did not see since the last place: a re-plan needs all of them."""
        if not self._stale_rows:
            return scan
        return self._scan(
            "verifying_place", "a re-plan: looking at the rest of the shelf first", sorted(self._stale_rows)
        )

    def _record_move(self, move: Move, attempts: int, motion_s: float, wall_s: float) -> None:
        done = MoveRecord(
            index=self.record.moves_done,
            item=move.item,
            src=move.src,
            dst=move.dst,
            grasp_attempts=attempts,
            robot_motion_s=motion_s,
            wall_s=wall_s,
        )
        self.record.moves.append(done)
        self.record.moves_done += 1
        self.machine.record_move(done)

    def _do_move(self, move: Move, scan: ShelfScan, last: bool) -> tuple[ShelfScan, str | None, int]:
        """A verified pick, a place (re-routed when the carry is stopped), and a look at the shelf after
        (every row after the `last` move of a plan)."""
        n = f"move {self.record.moves_done + 1}/{self.record.moves_planned}"
        thicknesses = self.thicknesses.get(move.item, self.all_thicknesses)
        self.record.move_in_progress = move  # an executive restarted while the hand holds the book finishes it
        picked = self._verified_pick(move, scan, n, thicknesses)
        if isinstance(picked, Rescanned):
            self.record.move_in_progress = None
            return picked.scan, picked.mismatch, picked.attempts
        book, attempts = picked
        placed = self._rerouted_place(move, book, scan.slots, n, thicknesses)
        self.record.move_in_progress = None
        if isinstance(placed, Rescanned):
            return placed.scan, placed.mismatch, attempts
        self.books.placed(
            placed, Obstacle(self.shelf.book_center(placed, book.size[2]), book.size)
        )  # until a scan shows it
        changed = [placed // self.slots_per_row, move.src // self.slots_per_row]  # the arm is at the destination
        whole = last or self.policy.post_place_look == "all_rows"
        rows = list(dict.fromkeys([*changed, *self.rows] if whole else changed))
        where = "the shelf" if whole else f"row{'s' if len(rows) > 1 else ''} {', '.join(map(str, rows))}"
        return (
            self._scan("verifying_place", f"looking at {where} after placing {move.item} in slot {placed}", rows),
            None,
            attempts,
        )

    def _verified_pick(
        self, move: Move, scan: ShelfScan, n: str, thicknesses: Sequence[float]
    ) -> tuple[Obstacle, int] | Rescanned:
        """Pick until the gripper width after the lift shows the book held (the book and the attempts it
        took), retrying a failed grasp from a fresh look at the slot, a bounded number of times; or the
        shelf scanned again when the slot no longer shows the book."""
        book = Obstacle(scan.centroids[move.src], scan.sizes[move.src])
        attempts = 0
        while True:
            attempts += 1
            self.machine.go("moving_to_pick", f"{n}: to {move.item} in slot {move.src}")
            closing = self._on_stage("moving_to_pick", "grasping", f"{n}: closing the gripper on {move.item}")
            grasp = self._attempt(
                "moving_to_pick",
                lambda: self.cell.pick(move.src, book, move.item, self._obstacles(leave_out=move.src), closing),
                on_resume=lambda: self._grasp_in_hand(thicknesses),
            )
            closing()  # when the hand's report of the closing was not seen during the motion
            self.record.robot_motion_s += grasp.motion_s
            self.machine.go(
                "verifying_grasp", f"gripper at {grasp.width * 1000:.1f} mm after the lift, holding={grasp.holding}"
            )
            problem = grasp_problem(grasp, thicknesses, self.policy.width_tolerance_m)
            if problem is None:
                self.books.picked(move.src)  # in the hand now: not an obstacle where it stood
                return book, attempts
            self._motion("verifying_grasp", "", self.cell.release)
            if attempts >= self.policy.max_grasp_attempts:
                raise JobFailed(f"could not grasp {move.item} in slot {move.src} in {attempts} attempts: {problem}")
            self.record.grasp_retries += 1
            look = self._look_at(move.src, f"grasp {attempts} failed ({problem}); looking at slot {move.src} again")
            if look.slots[move.src] != move.item or move.src not in look.centroids:
                full = self._scan("scanning", f"slot {move.src} no longer shows {move.item}; scanning the shelf")
                return Rescanned(
                    full, f"slot {move.src} showed {look.slots[move.src] or 'nothing'} after a failed grasp", attempts
                )
            book = Obstacle(look.centroids[move.src], look.sizes[move.src])

    def _rerouted_place(
        self, move: Move, book: Obstacle, before: Sequence[Token], n: str, thicknesses: Sequence[float]
    ) -> int | Rescanned:
        """Carry the held book to its slot and set it down; the slot it ended in. A carry the collision reflex
        stops (the slot was taken since the last scan) goes to another slot believed free, a bounded number
        of times; a place stopped after the release, or a book lost when stopped, is for the camera to see."""
        believed = list(before)
        believed[move.src] = None  # the book is in the hand
        blocked: list[int] = []
        dst = move.dst
        self.machine.go("moving_to_place", f"{n}: carrying {move.item} to slot {dst}")
        while True:
            opening = self._on_stage("moving_to_place", "placing", f"{n}: releasing {move.item} in slot {dst}")
            try:
                # The look after the place starts at the destination's row: the place goes on to its view pose.
                then_view = dst // self.slots_per_row
                self._motion(
                    "moving_to_place",
                    "",
                    lambda: self.cell.place(
                        dst, move.item, book.size, self._obstacles(leave_out=dst), opening, then_view
                    ),
                    on_resume=lambda: self._place_left(thicknesses),
                )
                opening()  # when the hand's report of the opening was not seen during the motion
                self._stale_rows = set(self.rows)
                return dst
            except JobFailed as failed:
                step = failed.__cause__
                if not isinstance(step, StepFailed) or step.kind not in ("arm_error", "arm_stopped"):
                    raise
                if self.machine.phase == "placing":
                    # The hand let go and then the arm was stopped (something in the way of the retreat):
                    # where the books are is for the camera to say, and the re-plan.
                    self._stale_rows = set(self.rows)
                    scan = self._scan(
                        "verifying_place", f"the place in slot {dst} was stopped ({step}); looking at the shelf"
                    )
                    return Rescanned(scan, f"the place of {move.item} in slot {dst} was stopped: {step}")
                if step.kind != "arm_stopped":
                    raise
            # The reflex stopped the carry or the insertion: something is in slot `dst` (a book a person put
            # there since the last scan, say). The camera cannot tell what while the hand holds a book (the
            # book fills its view), so the book goes to another slot believed free; the scan after the place
            # then shows the shelf and the job re-plans from it.
            lost = width_problem(self.cell.gripper_width(), thicknesses, self.policy.width_tolerance_m)
            if lost is not None:
                scan = self._scan(
                    "scanning", f"the carry to slot {dst} was stopped ({step}) and {lost}; looking at the shelf"
                )
                return Rescanned(scan, f"{move.item} was lost when the carry to slot {dst} was stopped: {step}")
            blocked.append(dst)
            if len(blocked) >= self.policy.max_place_attempts:
                raise JobFailed(
                    f"could not place {move.item}: stopped at slots {', '.join(map(str, blocked))}; last: {step}"
                )
            self.record.place_retries += 1
            stopped_at, dst = dst, self._another_destination(move, believed, blocked)
            self.machine.go(
                "moving_to_place",
                f"{n}: the carry to slot {stopped_at} was stopped ({step}); backing out and placing {move.item} in slot {dst}",
            )

    def _another_destination(self, move: Move, believed: Sequence[Token], blocked: Sequence[int]) -> int:
        """A slot for the held book other than the `blocked` ones: of those the last scan showed free (and
        the book's own), the one from which the sorter needs the fewest moves."""
        candidates = [k for k, token in enumerate(believed) if token is None and k not in blocked]
        if not candidates:
            raise JobFailed(
                f"slot(s) {', '.join(map(str, blocked))} are blocked and no other slot is free for {move.item}"
            )

        def moves_left(slot: int) -> int:
            after = list(believed)
            after[slot] = move.item
            plan = self._attempt("moving_to_place", lambda: self.cell.plan(after, self.record.target))
            return len(plan.moves) if plan.feasible else len(believed) * len(believed)

        return min(candidates, key=lambda k: (moves_left(k), k != move.src))

    def _on_stage(self, during: str, stage: str, reason: str) -> Callable[[], None]:
        """A callback that moves the machine to `stage` once, if it is still in `during`."""
        return lambda: self.machine.go_if(during, stage, reason)

    def _grasp_in_hand(self, thicknesses: Sequence[float]) -> GraspResult | None:
        """After a pause during a pick: the grasp, if the hand already holds the book; None to pick again."""
        width = self.cell.gripper_width()
        if width_problem(width, thicknesses, self.policy.width_tolerance_m) is None:
            return GraspResult(width=width, holding=True, motion_s=0.0)
        return None

    def _place_left(self, thicknesses: Sequence[float]) -> float | None:
        """After a pause during a place: done (the verification scan will tell where the book is) once
        the hand is no longer holding it; None to place again."""
        if width_problem(self.cell.gripper_width(), thicknesses, self.policy.width_tolerance_m) is None:
            return None
        return 0.0

    def _check_usable(self, scan: ShelfScan) -> None:
        """What the robot cannot fix: a lying book (no primitive of a parallel hand reaching in from the
        front can stand one up: it lies on its broad face, 35 mm high, and a level grasp would need a
        finger under it), or a shelf perception cannot resolve: the job waits for a person."""
        if scan.lying:
            where = "; ".join(f"a {cls} book lies on its side in slot {k}" for k, cls in sorted(scan.lying.items()))
            raise NeedsHelp(f"{where}: this hand cannot stand it up; set it upright and resume")
        if scan.problems:
            raise NeedsHelp("the shelf cannot be read: " + "; ".join(scan.problems) + "; clear it up and resume")

    def _finish_interrupted_move(self) -> ShelfScan | None:
        """A new run of an interrupted job: if the hand still holds a book (the executive stopped between
        a pick and its place), the place goes on into the move's slot, among the books last seen, and the
        shelf is looked at; None when the hand is empty (the run starts from a scan)."""
        run = f"run {self.record.resumed_runs + 1} of the job (the executive had stopped)"
        self.machine.go("verifying_grasp", f"{run}: does the hand still hold a book?")
        thicknesses = self.all_thicknesses
        width = self._attempt("verifying_grasp", self.cell.gripper_width)
        if width_problem(width, thicknesses, self.policy.width_tolerance_m) is not None:
            return None  # the hand is empty: the scan says where everything is
        move = self.record.move_in_progress
        if move is None:
            raise JobFailed(
                "the gripper holds a book and the interrupted run recorded no move in progress: take it out of the hand"
            )
        believed = list(self.record.final_shelf or [None] * self.shelf.num_slots)
        believed[move.src] = None
        for k, token in enumerate(believed):
            if token is not None:
                size = self._size_of.get(token, self._largest)
                self.books.placed(k, Obstacle(self.shelf.book_center(k, size[2]), size))
        size = self._size_of.get(move.item, self._largest)
        book = Obstacle(self.shelf.book_center(move.src, size[2]), size)
        n = f"{run}: the interrupted move of {move.item} {move.src}->{move.dst}"
        placed = self._rerouted_place(move, book, believed, n, self.thicknesses.get(move.item, thicknesses))
        self.record.move_in_progress = None
        if isinstance(placed, Rescanned):
            return placed.scan
        return self._scan("verifying_place", f"{n}: set down in slot {placed}; looking at the shelf")

    # scanning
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
        self._check_usable(scan)
        return scan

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
        self.record.scans += 1
        self.record.final_shelf = list(scan.slots)
        if self._on_scan is not None:
            self._on_scan(scan)
        return scan
