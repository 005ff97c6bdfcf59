"""A scripted in-memory cell for the executive's pure-logic tests.

It keeps a shelf of tokens as the world, answers scans from it, and lets a test script what goes
wrong: grasps that fail, books dropped in transit, a person moving a book, services disappearing,
a cancel that arrives during a motion.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from schemas.calibration import BoardObservation, CalibrationSolveReply, CameraCalibration, MethodReport, PlannedView
from schemas.common import Pose
from schemas.perception import MountCheck, RowFrameReply
from schemas.sorter import ANY, Move
from services.executive.cell import DependencyLost, GraspResult, Plan, ShelfScan, StepFailed

NOMINAL_MOUNT = Pose(xyz=(0.05, 0.0, 0.04), rpy=(0.0, 0.0, 1.5708))
GOOD_CHECK = MountCheck(
    books=3,
    shift_mm=(0.5, -1.0, 0.8),
    shift_norm_mm=1.4,
    agreeing=3,
    shifted=False,
    unreadable=False,
    detail="median book offset 1.4 mm",
)
SHIFTED_CHECK = MountCheck(
    books=3,
    shift_mm=(1.0, 19.0, -6.0),
    shift_norm_mm=20.0,
    agreeing=3,
    shifted=True,
    unreadable=False,
    detail="3 of 3 books are shifted alike by 20.0 mm (threshold 8 mm)",
)
UNREADABLE_CHECK = MountCheck(
    books=1,
    shift_mm=(0.0, 45.0, 0.0),
    shift_norm_mm=45.0,
    agreeing=1,
    unreadable_rows=[0, 1],
    shifted=False,
    unreadable=True,
    detail="no row of the shelf could be read",
)

THICKNESS = 0.035
BOOK_SIZE = (THICKNESS, 0.13, 0.2)
CAPTURE_S = 0.05  # a capture's robot time: its frame period
OPEN_WIDTH = 0.08
SLOTS_PER_ROW = 3


def greedy_plan(current: Sequence[str | None], target: Sequence[str | None]) -> Plan:
    """A small planner for the fake (the real sorter is a separate service): put a misplaced book
    straight into an empty slot that wants it, else park one in a slot that may stay empty."""
    shelf, moves = list(current), []

    def misplaced(j: int) -> bool:
        return shelf[j] is not None and target[j] not in (ANY, shelf[j])

    for _ in range(4 * len(shelf)):
        if all(misplaced(j) is False for j in range(len(shelf))) and all(
            shelf[k] == t for k, t in enumerate(target) if t is not None and t != ANY
        ):
            return Plan(True, tuple(moves))
        direct = [
            (j, k)
            for k, t in enumerate(target)
            if shelf[k] is None
            for j in range(len(shelf))
            if misplaced(j) and shelf[j] == t
        ]
        parking = [k for k, s in enumerate(shelf) if s is None and target[k] in (None, ANY)]
        if direct:
            src, dst = direct[0]
        elif parking and any(misplaced(j) for j in range(len(shelf))):
            src, dst = next(j for j in range(len(shelf)) if misplaced(j)), parking[0]
        else:
            return Plan(False, (), "no book can move towards the target")
        moves.append(Move(item=shelf[src], src=src, dst=dst))
        shelf[dst], shelf[src] = shelf[src], None
    return Plan(False, (), "the fake planner did not converge")


def slot_center(slot: int) -> tuple[float, float, float]:
    row, col = divmod(slot, SLOTS_PER_ROW)
    return (0.525, 0.15 - 0.15 * col, 0.52 - 0.3 * row)


@dataclass
class FakeCell:
    shelf: list[str | None]
    failing_grasps: dict[int, int] = field(default_factory=dict)  # slot -> grasps there that close on nothing
    slip_after_lift: dict[int, int] = field(default_factory=dict)  # slot -> grasps whose book slips during the lift
    drops: dict[int, int | None] = field(
        default_factory=dict
    )  # place number -> slot the book falls into (None: off the shelf)
    lose_after_grasp: str | None = None  # this service disappears once the book is in the hand
    on_place: Callable[[FakeCell, int], None] | None = None  # called after the n-th place (0-based)
    # place number -> "before" the release (the collision reflex stops the carry), "refused" (the arm refuses
    # the trajectory, the book still held) or "after" the release (the retreat is blocked)
    stopped_places: dict[int, str] = field(default_factory=dict)
    on_call: Callable[[FakeCell, str], None] | None = None  # called at the start of every primitive
    missing: set[str] = field(default_factory=set)
    comes_back: bool = True
    plan_reply: Plan | None = None  # a fixed sorter answer instead of the greedy planner
    anomalies: tuple[str, ...] = ()
    lying: dict[int, str] = field(default_factory=dict)  # slot -> class of a book knocked over there
    calls: list[str] = field(default_factory=list)
    obstacles_seen: list[tuple[str, list]] = field(
        default_factory=list
    )  # (motion, centers of the books it was told of)
    plans: list[tuple[tuple, tuple]] = field(default_factory=list)
    places_ahead: list[tuple | None] = field(default_factory=list)  # each pick's `then`: (slot, size, centers, view)
    places_asked: list[tuple] = field(default_factory=list)  # each place, the same way
    stops: int = 0
    held: str | None = None
    width: float = OPEN_WIDTH
    off_shelf: list[str] = field(default_factory=list)
    places: int = 0
    # the camera mount: scans report `drift_check` while `mount_off`; a calibration in force puts it right
    mount_off: bool = False
    drift_check: MountCheck = field(default_factory=lambda: SHIFTED_CHECK)
    on_scan: Callable[[FakeCell, int], None] | None = None  # called before the n-th scan (0-based) answers
    scans: int = 0
    place_views: list[int | None] = field(default_factory=list)  # the row each place was to end at the view of
    perceived: list[str | None] | None = None  # what the camera last saw in each slot, row by row
    board_views_seen: int | None = None  # how many calibration views show the board (None: all)
    board_spread_mm: float = 0.06
    views_out_of_reach: set[int] = field(default_factory=set)  # 0-based calibration views motion cannot reach
    frames: dict[int, RowFrameReply] = field(default_factory=dict)  # row -> perception's latest frame of it

    def _enter(self, name: str) -> None:
        self.calls.append(name)
        if self.on_call is not None:
            self.on_call(self, name)

    # Cell
    def view(self, row: int, obstacles) -> float:
        self._enter(f"view {row}")
        self.obstacles_seen.append((f"view {row}", [o.center for o in obstacles]))
        return 1.0

    def scan(self, rows: Sequence[int]) -> ShelfScan:
        self._enter(f"scan {list(rows)}")
        if self.on_scan is not None:
            self.on_scan(self, self.scans)
        self.scans += 1
        # Like perception: the rows captured now are updated, the others are as they were last seen.
        if self.perceived is None:
            self.perceived = [None] * len(self.shelf)
        for row in rows:
            span = slice(row * SLOTS_PER_ROW, (row + 1) * SLOTS_PER_ROW)
            self.perceived[span] = self.shelf[span]
        return ShelfScan(
            slots=tuple(self.perceived),
            centroids={k: slot_center(k) for k, s in enumerate(self.perceived) if s is not None},
            sizes={k: BOOK_SIZE for k, s in enumerate(self.perceived) if s is not None},
            problems=self.anomalies,
            off_shelf=tuple(self.off_shelf),
            lying=dict(self.lying),
            mount_check=self.drift_check if self.mount_off else GOOD_CHECK,
            capture_s=CAPTURE_S,
        )

    def plan(self, current, target) -> Plan:
        self._enter("plan")
        self.plans.append((tuple(current), tuple(target)))
        return self.plan_reply or greedy_plan(current, target)

    def pick(self, slot: int, book, item: str, obstacles, on_grasp, then=None) -> GraspResult:
        self._enter(f"pick {slot}")
        self.obstacles_seen.append((f"pick {slot}", [o.center for o in obstacles]))
        ahead = None if then is None else (then.slot, then.size, [o.center for o in then.obstacles], then.then_view)
        self.places_ahead.append(ahead)
        on_grasp()
        if book.center != slot_center(slot) or self.shelf[slot] is None:
            self.width = 0.0
            return GraspResult(width=0.0, holding=False, motion_s=3.5)
        if self.failing_grasps.get(slot, 0) > 0:
            self.failing_grasps[slot] -= 1
            self.width = 0.0
            return GraspResult(width=0.0, holding=False, motion_s=3.5)
        if self.slip_after_lift.get(slot, 0) > 0:  # held when closed, slid back onto its board in the lift
            self.slip_after_lift[slot] -= 1
            self.width = 0.0
            return GraspResult(width=0.0, holding=True, motion_s=3.5)
        self.held, self.shelf[slot] = self.shelf[slot], None
        self.width = THICKNESS
        if self.lose_after_grasp is not None:
            service, self.lose_after_grasp = self.lose_after_grasp, None
            self.lose(service)
        return GraspResult(width=THICKNESS, holding=True, motion_s=3.5)

    def place(self, slot: int, item: str, size, obstacles, on_release, then_view: int | None = None) -> float:
        self._enter(f"place {slot}")
        self.place_views.append(then_view)
        self.obstacles_seen.append((f"place {slot}", [o.center for o in obstacles]))
        self.places_asked.append((slot, size, [o.center for o in obstacles], then_view))
        if self.held is None:
            raise StepFailed("placing with an empty hand")
        if self.stopped_places.get(self.places) == "refused":
            self.places += 1
            raise StepFailed("motion: arm_error: insert: the arm refused the trajectory", kind="arm_error")
        if self.stopped_places.get(self.places) == "before" or self.shelf[slot] is not None:
            # the held book meets a book in the way (or whatever): the reflex stops the arm, the book still held
            self.places += 1
            raise StepFailed(
                "motion: arm_stopped: stopped by the collision reflex: the held book was pushed", kind="arm_stopped"
            )
        if self.places in self.drops:  # the book slips out on the way
            fell_into = self.drops[self.places]
            if fell_into is None:
                self.off_shelf.append(self.held)
            else:
                self.shelf[fell_into] = self.held
            self.held, self.width = None, 0.0
        else:
            self.shelf[slot], self.held = self.held, None
        on_release()
        self.width = OPEN_WIDTH
        if self.on_place is not None:
            self.on_place(self, self.places)
        self.places += 1
        if self.stopped_places.get(self.places - 1) == "after":  # let go, then the retreat was blocked
            raise StepFailed("retreat: trajectory starts 0.076 rad from the arm's position", kind="arm_error")
        return 3.5

    def gripper_width(self) -> float:
        self._enter("gripper_width")
        return self.width

    def release(self) -> float:
        self._enter("release")
        self.width = OPEN_WIDTH
        return 0.5

    def stop(self) -> None:
        self.stops += 1

    def missing_services(self) -> set[str]:
        return set(self.missing)

    def wait_for_services(self, names: set[str], timeout_s: float, interrupted) -> set[str]:
        self.calls.append(f"wait {sorted(names)}")
        if interrupted():
            return names & self.missing
        if self.comes_back:
            self.missing -= names
        return names & self.missing

    # calibration
    def calibration_views(self, count: int) -> list[PlannedView]:
        self._enter(f"calibration_views {count}")
        camera = Pose(xyz=(0.35, 0.4, 0.45), rpy=(3.14, 0.0, 0.0))
        return [PlannedView(label=f"view {i}", q=[0.1 * i] * 7, camera=camera) for i in range(count)]

    def move_to(self, q, obstacles) -> float:
        self._enter("move_to")
        if round(q[0] * 10) in self.views_out_of_reach:
            raise StepFailed("motion: collision: joints: no collision-free motion found", kind="collision")
        return 1.0

    def home(self, obstacles) -> float:
        self._enter("home")
        return 2.0

    def observe_board(self) -> BoardObservation:
        self._enter("observe_board")
        seen = len([c for c in self.calls if c == "observe_board"])
        visible = self.board_views_seen is None or seen <= self.board_views_seen
        return BoardObservation(
            frame_id=seen,
            sim_time=float(seen),
            q=[0.0] * 7,
            corner_ids=list(range(24)) if visible else [],
            corners_px=[(100.0 + i, 200.0) for i in range(24)] if visible else [],
            markers=17 if visible else 0,
            camera_from_board=Pose(xyz=(0.0, 0.0, 0.4), rpy=(0.0, 0.0, 0.0)) if visible else None,
            reprojection_px=0.05 if visible else None,
            problem=None if visible else "no ChArUco corner found (0 markers)",
            capture_s=CAPTURE_S,
        )

    def solve_calibration(self, observations) -> CalibrationSolveReply:
        self._enter("solve_calibration")
        used = sum(o.camera_from_board is not None for o in observations)
        return CalibrationSolveReply(
            mount_frame="panda_hand",
            mount=Pose(xyz=(0.07, 0.0, 0.04), rpy=(0.0, 0.0, 1.5708)),
            method="park+refined",
            views_used=used,
            views_total=len(observations),
            reprojection_px=0.05,
            consistency_mm=self.board_spread_mm,
            consistency_deg=0.04,
            consistency_max_mm=self.board_spread_mm * 2,
            consistency_max_deg=0.08,
            board_in_base=Pose(xyz=(0.23, 0.49, 0.003), rpy=(3.14, 0.0, 0.0)),
            methods=[
                MethodReport(
                    name="park",
                    mount=Pose(xyz=(0.07, 0.0, 0.04), rpy=(0.0, 0.0, 1.5708)),
                    consistency_mm=0.1,
                    consistency_deg=0.04,
                )
            ],
        )

    def row_frame(self, row: int) -> RowFrameReply:
        if "perception" in self.missing:
            raise DependencyLost({"perception"}, "before the request for a row's frame")
        return self.frames.get(row, RowFrameReply(row=row, seen=False))

    # helpers for tests
    def lose(self, service: str) -> None:
        self.missing.add(service)
        raise DependencyLost({service}, "no reply")

    def motions(self) -> list[str]:
        return [c for c in self.calls if c.split()[0] in ("pick", "place")]


@dataclass
class FakeKeeper:
    """The calibration store: what was applied, and (through `cell`) a camera mount that is right again."""

    cell: FakeCell | None = None
    cell_id: str = "cell1"
    applied: list[tuple[CameraCalibration, str]] = field(default_factory=list)

    def mount(self) -> Pose:
        return self.applied[-1][0].mount if self.applied else NOMINAL_MOUNT

    def apply(self, calibration: CameraCalibration, reason: str) -> None:
        self.applied.append((calibration, reason))
        if self.cell is not None:
            self.cell.mount_off = False
