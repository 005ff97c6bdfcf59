"""The sort procedure with closed-loop verification and recovery, written against an abstract `Cell`.

No Zenoh here: `zenoh_cell.ZenohCell` is the real cell, tests use a fake one. The procedure:

1. scan both rows (view pose, capture), plan with the sorter;
2. per move: pick (one motion: approach, close, lift, retreat), verify the grasp (the hand closed on
   an object, and after the lift the gripper is still as wide as a book of that class; a failed grasp
   is retried from a fresh look at the slot, a bounded number of times), place, look at the whole
   shelf again. No look while a book is in the hand: it fills the wrist camera's view. A carry the
   arm's collision reflex stops (the slot was taken since the last scan) goes to another free slot;
3. a perceived shelf that differs from the expected one (a book dropped in transit into another slot,
   a person moved one) is re-planned from what was perceived, a bounded number of times; a book that
   is no longer on the shelf fails the job and says so;
4. the job succeeds only when the last scan equals the target.

Every full scan carries perception's mount check. When it raises a drift alarm (the books all shifted
alike against the shelf, or no row readable) the policy decides: `recalibrate` (default) moves the arm
through the calibration board's views, puts the new calibration in force and scans the shelf again;
`fail` ends the job with the measured shift as its reason. A calibration job (`CalibrationJob`) runs
the same calibration procedure on its own.

Cancellation is checked before and after every step (the cell's `stop()` aborts a motion in flight
where the robot allows it); a dependency that disappears pauses the job until it is back, or fails it
after a bounded time; on resuming a pick or a place the hand is asked what it holds first.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Iterable, Protocol, Sequence, TypeVar

from schemas.calibration import BoardObservation, CalibrationSolveReply, CameraCalibration, PlannedView
from schemas.common import Pose, Token, Vec3, shelf_text
from schemas.config import BookConfig, ShelfConfig
from schemas.executive import JobKind, JobRecord, MoveRecord, TargetToken
from schemas.perception import MountCheck
from schemas.settings import Policy
from schemas.sorter import Move, apply_move, matches_target
from services.executive.machine import TRANSITIONS_OF_KIND, EventListener, JobMachine

T = TypeVar("T")


# What the cell reports ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ShelfScan:
    """The shelf as perception reports it after a capture."""

    slots: tuple[Token, ...]
    centroids: dict[int, Vec3] = field(default_factory=dict)  # slot -> perceived book center, base frame [m]
    sizes: dict[int, Vec3] = field(default_factory=dict)  # slot -> that book's thickness, depth, height [m]
    problems: tuple[str, ...] = ()  # anomalies that do not fit "one known book per slot or empty"
    off_shelf: tuple[str, ...] = ()  # classes of books seen outside every slot
    mount_check: MountCheck | None = None  # the books seen against the shelf geometry


@dataclass(frozen=True)
class GraspResult:
    width: float  # gripper width after the lift and retreat [m]
    holding: bool  # the gripper reported an object held when it closed
    motion_s: float  # arm motion time of the whole pick [s]
    stopped: str | None = None  # why the pick was stopped part-way (the arm's reflex), if it was: judged by width


@dataclass(frozen=True)
class Plan:
    feasible: bool
    moves: tuple[Move, ...] = ()
    reason: str | None = None


class DependencyLost(Exception):
    """A service the cell needs is gone (its liveliness token disappeared)."""

    def __init__(self, services: Iterable[str], detail: str = ""):
        self.services = frozenset(services)
        super().__init__(f"{', '.join(sorted(self.services))} lost{': ' + detail if detail else ''}")


class StepFailed(Exception):
    """A cell primitive could not be done (unreachable pose, collision, arm error); `kind` as the service said."""

    def __init__(self, message: str, kind: str = "error"):
        super().__init__(message)
        self.kind = kind


@dataclass(frozen=True)
class Obstacle:
    """A book standing on the shelf that a motion must keep clear of."""

    center: Vec3
    size: Vec3


class BooksOnTheShelf:
    """Where the job believes the books stand, for the collision checks of every motion: each row as its
    last scan saw it, less the book the hand took, plus a book the hand set down (until a scan shows it)."""

    def __init__(self, slots_per_row: int):
        self.slots_per_row = slots_per_row
        self._books: dict[int, Obstacle] = {}

    def seen(self, scan: ShelfScan, rows: Sequence[int]) -> None:
        """What a capture of `rows` showed replaces what was believed there."""
        for slot in [k for k in self._books if k // self.slots_per_row in rows]:
            del self._books[slot]
        for slot, center in scan.centroids.items():
            if slot // self.slots_per_row in rows:
                self._books[slot] = Obstacle(center, scan.sizes[slot])

    def picked(self, slot: int) -> Obstacle | None:
        return self._books.pop(slot, None)

    def placed(self, slot: int, book: Obstacle) -> None:
        self._books[slot] = book

    def obstacles(self, leave_out: int | None = None) -> list[Obstacle]:
        return [book for slot, book in sorted(self._books.items()) if slot != leave_out]


class Cell(Protocol):
    """The robot cell as the executive sees it: motion, perception, the gripper and the sorter. Every
    motion is given the books it must keep clear of."""

    def view(self, row: int, obstacles: Sequence[Obstacle]) -> float:
        """Move the arm to the view pose of `row`; returns the motion time [s]."""

    def scan(self, rows: Sequence[int]) -> ShelfScan:
        """Capture from the current pose, update those rows, return the whole perceived shelf."""

    def plan(self, current: Sequence[Token], target: Sequence[TargetToken]) -> Plan: ...

    def pick(
        self, slot: int, book: Obstacle, item: str, obstacles: Sequence[Obstacle], on_grasp: Callable[[], None]
    ) -> GraspResult:
        """One motion: open, pre-grasp, approach, close on the book (at `book.center`), lift, retreat.
        Calls `on_grasp` when the fingers start closing (as the hand reports it), from any thread."""

    def place(
        self, slot: int, item: str, size: Vec3, obstacles: Sequence[Obstacle], on_release: Callable[[], None]
    ) -> float:
        """One motion: carry the held book (of `size`) to the pre-place, insert, lower, release, retreat.
        Calls `on_release` when the fingers start opening; returns the motion time [s]."""

    def release(self) -> float:
        """Open the gripper where the arm is (after a failed grasp); returns the motion time [s]."""

    def gripper_width(self) -> float:
        """The gripper's current width [m], as the hand reports it."""

    def stop(self) -> None:
        """Abort any motion in flight safely, and make a `wait_for_services` in progress look at `interrupted` again."""

    def missing_services(self) -> set[str]:
        """The dependencies whose liveliness tokens are absent now."""

    def wait_for_services(self, names: set[str], timeout_s: float, interrupted: Callable[[], bool]) -> set[str]:
        """Block until those services are back, the timeout passes or `interrupted()` (checked at the start
        and after every `stop()`); returns those still missing."""

    # calibration
    def calibration_views(self, count: int) -> list[PlannedView]:
        """Collision-free arm configurations from which the camera sees the calibration board."""

    def move_to(self, q: Sequence[float], obstacles: Sequence[Obstacle]) -> float:
        """A collision-checked motion to joint configuration `q`; returns the motion time [s]."""

    def home(self, obstacles: Sequence[Obstacle]) -> float:
        """Move the arm to its home pose; returns the motion time [s]."""

    def observe_board(self) -> BoardObservation:
        """Capture where the arm is and find the calibration board."""

    def solve_calibration(self, observations: Sequence[BoardObservation]) -> CalibrationSolveReply:
        """The hand-eye calibration from the observations."""


class MountKeeper(Protocol):
    """The camera calibration in force, and how a new one is put in force (stored and announced)."""

    cell_id: str

    def mount(self) -> Pose:
        """The camera mount in force (the calibration's, else cell.yaml's)."""

    def apply(self, calibration: CameraCalibration, reason: str) -> None:
        """Store the calibration and announce it, so every service uses it from now on."""


# Pure checks ---------------------------------------------------------------------------------------


def book_thicknesses(books: Sequence[BookConfig]) -> dict[str, tuple[float, ...]]:
    """Class -> the thicknesses of the books of that class (the width the gripper closes to)."""
    out: dict[str, set[float]] = {}
    for book in books:
        out.setdefault(book.cls, set()).add(book.size[0])
    return {cls: tuple(sorted(widths)) for cls, widths in out.items()}


def width_problem(width: float, thicknesses: Sequence[float], tolerance: float) -> str | None:
    """Why a gripper width does not show a book of one of these thicknesses between the fingers."""
    mm = width * 1000
    expected = "/".join(f"{t * 1000:.0f}" for t in thicknesses)
    if width < min(thicknesses) - tolerance:
        return f"the fingers closed to {mm:.1f} mm: no book between them (expected {expected} mm)"
    if width > max(thicknesses) + tolerance:
        return f"the gripper stayed open at {mm:.1f} mm (expected {expected} mm)"
    if all(abs(width - t) > tolerance for t in thicknesses):
        return f"width {mm:.1f} mm matches no book of this class ({expected} mm)"
    return None


def grasp_problem(result: GraspResult, thicknesses: Sequence[float], tolerance: float) -> str | None:
    """A grasp holds when the gripper closed on an object and, after the lift, is still as wide as the book."""
    if result.stopped is not None:  # whether the fingers had closed on the book, only the width tells
        problem = width_problem(result.width, thicknesses, tolerance)
        return None if problem is None else f"the pick was stopped ({result.stopped}) and {problem}"
    if not result.holding:
        return "the gripper closed on nothing it could hold"
    problem = width_problem(result.width, thicknesses, tolerance)
    return None if problem is None else f"after the lift {problem}"


def lost_books(inventory: Counter, scan: ShelfScan) -> list[str]:
    """Classes (with repeats) of books seen at the start that are in no slot now."""
    return sorted((inventory - Counter(s for s in scan.slots if s is not None)).elements())


def scan_difference(scan: ShelfScan, expected: Sequence[Token]) -> str | None:
    diffs = [
        f"slot {k} shows {s or 'nothing'}, expected {e or 'empty'}"
        for k, (s, e) in enumerate(zip(scan.slots, expected))
        if s != e
    ]
    return "; ".join(diffs) or None


# The procedure -------------------------------------------------------------------------------------


class Cancelled(Exception):
    pass


class JobFailed(Exception):
    pass


class Job:
    """What every job shares: the record and the state machine, cancellation, pausing for a lost
    dependency, and the calibration procedure. Subclasses write `_procedure`."""

    kind: JobKind = "sort"

    def __init__(
        self,
        job_id: str,
        cell: Cell,
        books: Sequence[BookConfig],
        policy: Policy = Policy(),
        listener: EventListener | None = None,
        clock: Callable[[], float] = time.time,
        keeper: MountKeeper | None = None,
        target: Sequence[TargetToken] = (),
    ):
        self.cell = cell
        self.policy = policy
        self.keeper = keeper
        self.thicknesses = book_thicknesses(books)
        self.all_thicknesses = tuple(sorted({t for ts in self.thicknesses.values() for t in ts}))
        self._listener = listener
        self._clock = clock
        self._cancel = threading.Event()
        self._cancel_reason = "cancelled by request"
        self.record = JobRecord(job_id=job_id, kind=self.kind, state="queued", phase="queued", target=list(target), created_at=clock())
        self.machine = JobMachine(job_id, self._on_event, clock, TRANSITIONS_OF_KIND[self.kind])

    # control from other threads
    def cancel(self, reason: str = "cancelled by request") -> None:
        self._cancel_reason = reason
        self._cancel.set()
        self.cell.stop()

    @property
    def cancel_requested(self) -> bool:
        return self._cancel.is_set()

    def _on_event(self, event) -> None:
        self.record.phase = event.to_phase
        self.record.state = event.state
        if event.state in ("succeeded", "failed", "cancelled"):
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

    def _obstacles(self, leave_out: int | None = None) -> list[Obstacle]:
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

    # calibration
    def _calibrate(self, views: int, dry_run: bool, reason: str) -> CameraCalibration:
        """Look at the board from `views` planned views, solve the hand-eye calibration and, unless
        `dry_run` or the views disagree too much, put it in force. The hand must be empty."""
        if self.keeper is None:
            raise JobFailed("this executive cannot store a calibration")
        phase = "calibrating"
        self.machine.go(phase, reason)
        if width_problem(self._attempt(phase, self.cell.gripper_width), self.all_thicknesses, self.policy.width_tolerance_m) is None:
            raise JobFailed("the gripper holds a book: the calibration views need an empty hand")
        planned = self._attempt(phase, lambda: self.cell.calibration_views(views))
        observations: list[BoardObservation] = []
        for i, view in enumerate(planned, 1):
            try:
                self.record.robot_motion_s += self._attempt(phase, lambda: self.cell.move_to(view.q, self._obstacles()))
            except JobFailed as failed:  # one view out of reach leaves the others
                self.machine.note(f"view {i}/{len(planned)} ({view.label}) skipped: {failed}")
                continue
            seen = self._attempt(phase, self.cell.observe_board)
            self.record.scans += 1
            observations.append(seen)
            what = f"{len(seen.corner_ids)} corners, {seen.reprojection_px:.2f} px" if seen.camera_from_board else seen.problem
            self.machine.note(f"view {i}/{len(planned)} ({view.label}): {what}")
        usable = sum(o.camera_from_board is not None for o in observations)
        if usable < self.policy.min_board_views:
            raise JobFailed(
                f"the board's pose was found in {usable} of {len(planned)} views (at least {self.policy.min_board_views} "
                "needed); the calibration in force is kept"
            )
        solved = self._attempt(phase, lambda: self.cell.solve_calibration(observations))
        calibration = CameraCalibration(
            cell=self.keeper.cell_id,
            created_at=self._clock(),
            mount_frame=solved.mount_frame,
            mount_xyz=solved.mount_xyz,
            mount_rpy=solved.mount_rpy,
            method=solved.method,
            views_used=solved.views_used,
            views_total=solved.views_total,
            reprojection_px=solved.reprojection_px,
            consistency_mm=solved.consistency_mm,
            consistency_deg=solved.consistency_deg,
            job_id=self.record.job_id,
            previous_mount=self.keeper.mount(),
            methods=solved.methods,
        )
        self.record.calibration = calibration
        figures = (
            f"{solved.method} on {solved.views_used} of {solved.views_total} views: mount xyz "
            f"{[round(v, 4) for v in solved.mount_xyz]} m, rpy {[round(v, 4) for v in solved.mount_rpy]} rad; "
            f"board positions agree to {solved.consistency_mm:.2f} mm / {solved.consistency_deg:.3f} deg RMS, "
            f"reprojection {solved.reprojection_px:.2f} px"
        )
        too_loose = solved.consistency_mm > self.policy.max_board_spread_mm or solved.consistency_deg > self.policy.max_board_spread_deg
        self.record.calibration_applied = not (too_loose or dry_run)
        if too_loose:
            self.machine.note(f"calibration not applied: {figures}", "calibration", calibration=calibration)
            raise JobFailed(
                f"the calibration's views disagree ({solved.consistency_mm:.2f} mm / {solved.consistency_deg:.3f} deg RMS, at "
                f"most {self.policy.max_board_spread_mm:g} mm / {self.policy.max_board_spread_deg:g} deg): not applied"
            )
        if not dry_run:
            self.keeper.apply(calibration, f"job {self.record.job_id}: {reason}")
        self.machine.note(f"calibration {'measured (dry run, not applied)' if dry_run else 'in force'}: {figures}", "calibration", calibration=calibration)
        return calibration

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
            raise JobFailed(f"{', '.join(sorted(missing))} did not come back within {timeout:g} s (lost during {phase})")
        self.machine.go(phase, f"{', '.join(sorted(names))} back; resuming {phase}")


class CalibrationJob(Job):
    """Calibrate the camera mount against the board, then bring the arm home."""

    kind: JobKind = "calibrate"

    def __init__(self, job_id: str, cell: Cell, books: Sequence[BookConfig], views: int, dry_run: bool = False, **options):
        super().__init__(job_id, cell, books, **options)
        self.views, self.dry_run = views, dry_run

    def _procedure(self) -> str:
        calibration = self._calibrate(self.views, self.dry_run, f"calibrating the camera mount from {self.views} board views")
        self._motion("calibrating", "", lambda: self.cell.home(self._obstacles()))
        verb = "measured (dry run)" if self.dry_run else "in force"
        return f"calibration {verb}: {calibration.method}, {calibration.consistency_mm:.2f} mm / {calibration.consistency_deg:.3f} deg RMS"


class SortJob(Job):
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
        self._inventory: Counter | None = None  # the books of the first scan; none may leave the shelf

    def _obstacles(self, leave_out: int | None = None) -> list[Obstacle]:
        return self.books.obstacles(leave_out)

    def _procedure(self) -> str:
        scan = self._full_scan("scanning", "job started: scanning the shelf")
        self.record.initial_shelf = list(scan.slots)
        self._inventory = Counter(s for s in scan.slots if s is not None)
        self._sort_from(scan)
        return f"the shelf shows the target {shelf_text(self.record.target)}"

    def _sort_from(self, scan: ShelfScan) -> None:
        reason = f"perceived {shelf_text(scan.slots)}, target {shelf_text(self.record.target)}"
        while True:
            current = scan
            plan = self._step("planning", reason, lambda: self.cell.plan(current.slots, self.record.target))
            if not plan.feasible:
                raise JobFailed(
                    f"the sorter finds no way from {shelf_text(current.slots)} to {shelf_text(self.record.target)}: "
                    f"{plan.reason or 'infeasible'}"
                )
            self.record.moves_planned = self.machine.moves_planned = self.record.moves_done + len(plan.moves)
            scan, mismatch = self._execute(plan.moves, scan)
            if mismatch is None:
                self.machine.go("final_verification", f"comparing {shelf_text(scan.slots)} with the target")
                if matches_target(scan.slots, self.record.target):
                    return
                mismatch = f"the shelf shows {shelf_text(scan.slots)}, not the target {shelf_text(self.record.target)}"
            if self.record.replans >= self.policy.max_replans:
                raise JobFailed(f"gave up after {self.record.replans} re-plans: {mismatch}")
            self.record.replans += 1
            reason = f"re-planning ({self.record.replans}/{self.policy.max_replans}) from the perceived shelf: {mismatch}"

    def _execute(self, moves: Sequence[Move], scan: ShelfScan) -> tuple[ShelfScan, str | None]:
        """Do the moves, verifying each; returns the last scan and what differed from the expectation.
        A move counts as done when the scan after it shows the book in its destination."""
        expected = scan.slots
        for move in moves:
            started, motion_before = self._clock(), self.record.robot_motion_s
            scan, mismatch, attempts = self._do_move(move, scan)
            if mismatch is not None:
                return scan, mismatch
            if scan.slots[move.dst] == move.item:
                self._record_move(move, attempts, self.record.robot_motion_s - motion_before, self._clock() - started)
            expected = apply_move(expected, move)
            mismatch = scan_difference(scan, expected)
            if mismatch is not None:
                return scan, f"after moving {move.item} {move.src}->{move.dst}: {mismatch}"
        return scan, None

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

    def _do_move(self, move: Move, scan: ShelfScan) -> tuple[ShelfScan, str | None, int]:
        """Pick (retrying failed grasps from a fresh look), place, and scan the shelf again."""
        n = f"move {self.record.moves_done + 1}/{self.record.moves_planned}"
        thicknesses = self.thicknesses.get(move.item, self.all_thicknesses)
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
            self.machine.go("verifying_grasp", f"gripper at {grasp.width * 1000:.1f} mm after the lift, holding={grasp.holding}")
            problem = grasp_problem(grasp, thicknesses, self.policy.width_tolerance_m)
            if problem is None:
                break
            self._motion("verifying_grasp", "", self.cell.release)
            if attempts >= self.policy.max_grasp_attempts:
                raise JobFailed(f"could not grasp {move.item} in slot {move.src} in {attempts} attempts: {problem}")
            self.record.grasp_retries += 1
            look = self._look_at(move.src, f"grasp {attempts} failed ({problem}); looking at slot {move.src} again")
            if look.slots[move.src] != move.item or move.src not in look.centroids:
                full = self._full_scan("scanning", f"slot {move.src} no longer shows {move.item}; scanning the shelf")
                return full, f"slot {move.src} showed {look.slots[move.src] or 'nothing'} after a failed grasp", attempts
            book = Obstacle(look.centroids[move.src], look.sizes[move.src])
        self.books.picked(move.src)  # in the hand now: not an obstacle where it stood
        believed = list(scan.slots)
        believed[move.src] = None  # the book is in the hand
        blocked: list[int] = []
        dst = move.dst
        self.machine.go("moving_to_place", f"{n}: carrying {move.item} to slot {dst}")
        while True:
            opening = self._on_stage("moving_to_place", "placing", f"{n}: releasing {move.item} in slot {dst}")
            try:
                self._motion(
                    "moving_to_place",
                    "",
                    lambda: self.cell.place(dst, move.item, book.size, self._obstacles(leave_out=dst), opening),
                    on_resume=lambda: self._place_left(thicknesses),
                )
                break
            except JobFailed as failed:
                step = failed.__cause__
                if not isinstance(step, StepFailed) or step.kind not in ("arm_error", "arm_stopped"):
                    raise
                if self.machine.phase == "placing":
                    # The hand let go and then the arm was stopped (something in the way of the retreat):
                    # where the books are is for the camera to say, and the re-plan.
                    scan = self._full_scan("verifying_place", f"the place in slot {dst} was stopped ({step}); looking at the shelf")
                    return scan, f"the place of {move.item} in slot {dst} was stopped: {step}", attempts
                if step.kind != "arm_stopped":
                    raise
            # The reflex stopped the carry or the insertion: something is in slot `dst` (a book a person put
            # there since the last scan, say). The camera cannot tell what while the hand holds a book (the
            # book fills its view), so the book goes to another slot believed free; the scan after the place
            # then shows the shelf and the job re-plans from it.
            lost = width_problem(self.cell.gripper_width(), thicknesses, self.policy.width_tolerance_m)
            if lost is not None:
                scan = self._full_scan("scanning", f"the carry to slot {dst} was stopped ({step}) and {lost}; looking at the shelf")
                return scan, f"{move.item} was lost when the carry to slot {dst} was stopped: {step}", attempts
            blocked.append(dst)
            if len(blocked) >= self.policy.max_place_attempts:
                raise JobFailed(f"could not place {move.item}: stopped at slots {', '.join(map(str, blocked))}; last: {step}")
            self.record.place_retries += 1
            stopped_at, dst = dst, self._another_destination(move, believed, blocked)
            self.machine.go(
                "moving_to_place",
                f"{n}: the carry to slot {stopped_at} was stopped ({step}); backing out and placing {move.item} in slot {dst}",
            )
        opening()
        self.books.placed(dst, Obstacle(self.shelf.book_center(dst, book.size[2]), book.size))  # until a scan shows it
        return self._full_scan("verifying_place", f"looking at the shelf after placing {move.item} in slot {dst}"), None, attempts

    def _another_destination(self, move: Move, believed: Sequence[Token], blocked: Sequence[int]) -> int:
        """A slot for the held book other than the `blocked` ones: of those the last scan showed free (and
        the book's own), the one from which the sorter needs the fewest moves."""
        candidates = [k for k, token in enumerate(believed) if token is None and k not in blocked]
        if not candidates:
            raise JobFailed(f"slot(s) {', '.join(map(str, blocked))} are blocked and no other slot is free for {move.item}")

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

    def _check_usable(self, scan: ShelfScan, inventory: Counter | None) -> None:
        """Fail on what cannot be re-planned: a book off the shelf, or a scan perception could not resolve."""
        if scan.off_shelf:
            raise JobFailed(f"book(s) {', '.join(scan.off_shelf)} left the shelf: seen outside every slot")
        if inventory is not None:
            lost = lost_books(inventory, scan)
            if lost:
                raise JobFailed(f"book(s) {', '.join(lost)} left the shelf: in no slot of {shelf_text(scan.slots)}")
        if scan.problems:
            raise JobFailed("the shelf cannot be read: " + "; ".join(scan.problems))

    # scanning
    def _full_scan(self, phase: str, reason: str) -> ShelfScan:
        """Look at every row, starting with the one the arm is already viewing; on a drift alarm,
        recalibrate (or fail, by policy) and look again."""
        self.machine.go(phase, reason)
        scan = self._scan_rows(phase)
        while self._drifted(scan.mount_check):
            self._on_drift(scan.mount_check)
            self.machine.go(phase, "recalibrated: scanning the shelf again")
            scan = self._scan_rows(phase)
        self._check_usable(scan, self._inventory)
        return scan

    def _scan_rows(self, phase: str) -> ShelfScan:
        rows = sorted(self.rows, key=lambda r: r != self._last_row)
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
            raise JobFailed(f"the camera mount still seems off after {self.record.recalibrations} recalibration(s): {check.detail}; {shift}")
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
        self.books.seen(scan, [row])
        self.record.scans += 1
        self.record.final_shelf = list(scan.slots)
        if self._on_scan is not None:
            self._on_scan(scan)
        return scan
