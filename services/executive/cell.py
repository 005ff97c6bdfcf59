"""The robot cell as the executive's jobs see it: what it reports, how it fails, and the protocols it
and the calibration store implement (`zenoh_cell.ZenohCell` over Zenoh, `calibration_keeper` on disk;
tests use fakes). No Zenoh here."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from schemas.calibration import BoardObservation, CalibrationSolveReply, CameraCalibration, PlannedView
from schemas.common import Pose, Token, Vec3
from schemas.perception import MountCheck, RowFrameReply
from schemas.sorter import Move
from schemas.target import TargetToken


@dataclass(frozen=True)
class ShelfScan:
    """The shelf as perception reports it after a capture."""

    slots: tuple[Token, ...]
    centroids: dict[int, Vec3] = field(default_factory=dict)  # slot -> perceived book center, base frame [m]
    sizes: dict[int, Vec3] = field(default_factory=dict)  # slot -> that book's thickness, depth, height [m]
    problems: tuple[str, ...] = ()  # anomalies that do not fit "one known book per slot or empty"
    off_shelf: tuple[str, ...] = ()  # classes of books seen outside every slot
    lying: dict[int, str] = field(default_factory=dict)  # slot -> class of a book lying (knocked over) there
    mount_check: MountCheck | None = None  # the books seen against the shelf geometry
    capture_s: float = 0.0  # the robot time of the capture: its frames' periods [s]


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


@dataclass(frozen=True)
class PlaceAhead:
    """The place a pick goes on to if it holds the book: motion plans it while the pick runs."""

    slot: int
    size: Vec3
    obstacles: tuple[Obstacle, ...]  # as they will be: the picked book in the hand, not on the shelf
    then_view: int | None


class Cell(Protocol):
    """The robot cell as the executive sees it: motion, perception, the gripper and the sorter. Every
    motion is given the books it must keep clear of."""

    def view(self, row: int, obstacles: Sequence[Obstacle]) -> float:
        """Move the arm to the view pose of `row`; returns the motion time [s]."""

    def scan(self, rows: Sequence[int]) -> ShelfScan:
        """Capture from the current pose, update those rows, return the whole perceived shelf."""

    def plan(self, current: Sequence[Token], target: Sequence[TargetToken]) -> Plan: ...

    def pick(
        self,
        slot: int,
        book: Obstacle,
        item: str,
        obstacles: Sequence[Obstacle],
        on_grasp: Callable[[], None],
        then: PlaceAhead | None = None,
    ) -> GraspResult:
        """One motion: open, pre-grasp, approach, close on the book (at `book.center`), lift, retreat.
        Calls `on_grasp` when the fingers start closing (as the hand reports it), from any thread. `then`:
        the place expected next, planned while this runs (a `place` that asks for another is planned anew)."""

    def place(
        self,
        slot: int,
        item: str,
        size: Vec3,
        obstacles: Sequence[Obstacle],
        on_release: Callable[[], None],
        then_view: int | None = None,
    ) -> float:
        """One motion: carry the held book (of `size`) to the pre-place, insert, lower, release, retreat
        (and on to the view pose of row `then_view`, without stopping after the retreat).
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

    # the operator console
    def row_frame(self, row: int) -> RowFrameReply:
        """The latest frame perception captured of `row`, its detections drawn on it; raises DependencyLost
        or sonrt.bus.RequestFailed when perception cannot be asked."""


class MountKeeper(Protocol):
    """The camera calibration in force, and how a new one is put in force (stored and announced)."""

    cell_id: str

    def mount(self) -> Pose:
        """The camera mount in force (the calibration's, else cell.yaml's)."""

    def apply(self, calibration: CameraCalibration, reason: str) -> None:
        """Store the calibration and announce it, so every service uses it from now on."""
