"""Collision checking of arm configurations and paths against the shelf and the books (coal via pinocchio).

The scene is the arm's own collision geometry (self pairs already filtered by the SRDF) plus boxes:
the shelf's boards, walls and back from the cell config, the floor, the books at their perceived
positions, and, while carrying, the held book attached to the tool frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from schemas.config import CellConfig, ShelfConfig
from services.motion.grasps import FINGER_INSERTION, BookBox, book_in_tool
from sonrt import charuco
from sonrt.robot_model import ArmModel

# Clearance the arm keeps from the scene [m]; the held book keeps less where it is set down, 3 mm above
# its board, and as much as the arm on the way there (a graze there is a collision the reflex stops).
ARM_MARGIN = 0.005
HELD_BOOK_MARGIN = 0.001
HELD_BOOK_CARRY_MARGIN = 0.005
# No two checked configurations of a path are further apart than this at the hand [m].
CHECK_SPACING = 0.01
FLOOR = "floor"
CALIBRATION_BOARD = "calibration_board"
# The base stands on the floor: these links touch it by design.
FLOOR_CONTACT_LINKS = ("panda_link0", "panda_link1")
# The held book lies between these; touching them is holding it.
HOLDING_LINKS = ("panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_link7")
HELD_BOOK = "held_book"


@dataclass(frozen=True)
class Box:
    """A box obstacle in the robot base frame; axis-aligned unless `rotation` (its axes' directions) is given."""

    name: str
    center: tuple[float, float, float]
    half_size: tuple[float, float, float]
    rotation: np.ndarray | None = None

    @property
    def placement(self) -> pin.SE3:
        return pin.SE3(
            np.eye(3) if self.rotation is None else np.asarray(self.rotation, float), np.array(self.center, float)
        )


def shelf_boxes(shelf: ShelfConfig) -> list[Box]:
    """The shelf's solid parts, as the simulator builds them (`ShelfConfig.boxes`)."""
    return [Box(name, center, half) for name, center, half in shelf.boxes()]


def fixture_boxes(cell: CellConfig) -> list[Box]:
    """Everything fixed in the cell: the shelf and, if the cell has one, the calibration board's plate."""
    boxes = shelf_boxes(cell.shelf)
    board = cell.calibration_board
    if board is not None:
        plate = charuco.plate_center(board)
        boxes.append(Box(CALIBRATION_BOARD, tuple(plate.translation), charuco.plate_half_size(board), plate.rotation))
    return boxes


def book_boxes(books: dict[str, tuple[np.ndarray, BookBox]]) -> list[Box]:
    """Standing books by name: (perceived center, size)."""
    return [
        Box(name, tuple(map(float, center)), (book.depth / 2, book.thickness / 2, book.height / 2))
        for name, (center, book) in books.items()
    ]


def floor_box() -> Box:
    return Box(FLOOR, (0.0, 0.0, -0.05), (3.0, 3.0, 0.05))


@dataclass(frozen=True)
class PathCheck:
    ok: bool
    checked: int  # configurations checked
    max_spacing: float  # largest hand distance between consecutive checked configurations [m]
    collision_at: float | None = None  # fraction of the path where the first collision is
    pairs: tuple[tuple[str, str], ...] = ()


class CollisionScene:
    """The arm (at the finger width of `arm`) among `obstacles`, holding `held_book` if given."""

    def __init__(
        self,
        arm: ArmModel,
        obstacles: list[Box],
        held_book: BookBox | None = None,
        held_margin: float = HELD_BOOK_MARGIN,
    ):
        self.arm = arm
        # the held book's far end, in the tool frame: it sweeps further than the hand when the hand turns
        self._book_end = None if held_book is None else np.array([0.0, 0.0, held_book.depth - FINGER_INSERTION])
        self.geometry = pin.GeometryModel(arm.collision)
        model = arm.model
        robot_ids = list(range(self.geometry.ngeoms))
        robot_link = {i: model.frames[self.geometry.geometryObjects[i].parentFrame].name for i in robot_ids}
        margins: dict[tuple[int, int], float] = {}

        obstacle_ids = []
        for box in [floor_box(), *obstacles]:
            shape = coal.Box(*(2 * np.array(box.half_size, dtype=float)))
            obstacle_ids.append(
                self.geometry.addGeometryObject(pin.GeometryObject(box.name, 0, 0, box.placement, shape))
            )
        for o in obstacle_ids:
            is_floor = self.geometry.geometryObjects[o].name == FLOOR
            for r in robot_ids:
                if is_floor and robot_link[r] in FLOOR_CONTACT_LINKS:
                    continue
                margins[(r, o)] = ARM_MARGIN

        if held_book is not None:
            tool = model.frames[arm.tool_frame_id]
            shape = coal.Box(*held_book.size_in_tool)
            held = self.geometry.addGeometryObject(
                pin.GeometryObject(
                    HELD_BOOK, tool.parentJoint, arm.tool_frame_id, tool.placement * book_in_tool(held_book), shape
                )
            )
            for o in obstacle_ids:
                margins[(held, o)] = held_margin
            for r in robot_ids:
                if robot_link[r] not in HOLDING_LINKS:
                    margins[(r, held)] = ARM_MARGIN

        for a, b in margins:
            self.geometry.addCollisionPair(pin.CollisionPair(a, b))
        self.data = model.createData()
        self.geometry_data = pin.GeometryData(self.geometry)
        for k, pair in enumerate(self.geometry.collisionPairs):
            self.geometry_data.collisionRequests[k].security_margin = margins.get((pair.first, pair.second), 0.0)

    @property
    def num_pairs(self) -> int:
        return len(self.geometry.collisionPairs)

    def in_collision(self, q: np.ndarray) -> bool:
        return pin.computeCollisions(self.arm.model, self.data, self.geometry, self.geometry_data, q, True)

    def colliding_pairs(self, q: np.ndarray) -> list[tuple[str, str]]:
        pin.computeCollisions(self.arm.model, self.data, self.geometry, self.geometry_data, q, False)
        names = [g.name for g in self.geometry.geometryObjects]
        return [
            (names[pair.first], names[pair.second])
            for pair, result in zip(self.geometry.collisionPairs, self.geometry_data.collisionResults)
            if result.isCollision()
        ]

    def hand_points(self, q: np.ndarray) -> np.ndarray:
        """Hand flange, fingertip center and the held book's far end: the points whose travel sets the check spacing."""
        pin.framesForwardKinematics(self.arm.model, self.data, q)
        tool = self.data.oMf[self.arm.tool_frame_id]
        points = [self.data.oMf[self.arm.hand_frame_id].translation, tool.translation]
        if self._book_end is not None:
            points.append(tool.act(self._book_end))
        return np.array(points)

    def check_path(self, qs: np.ndarray) -> PathCheck:
        """Check configurations along `qs` (joint-interpolated between rows) no more than CHECK_SPACING apart
        at the hand, first collision reported."""
        configurations = _dense(np.asarray(qs, dtype=float), self.hand_points)
        points = np.array([self.hand_points(q) for q in configurations])
        spacing = float(np.max(np.linalg.norm(np.diff(points, axis=0), axis=2))) if len(points) > 1 else 0.0
        for i, q in enumerate(configurations):
            if self.in_collision(q):
                return PathCheck(
                    False, i + 1, spacing, i / max(1, len(configurations) - 1), tuple(self.colliding_pairs(q))
                )
        return PathCheck(True, len(configurations), spacing)


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.linalg.norm(a - b, axis=1)))


def _dense(qs: np.ndarray, hand_points) -> list[np.ndarray]:
    """A subsequence of `qs`, with joint-interpolated configurations added where two rows are far apart,
    such that consecutive ones are at most CHECK_SPACING apart at the hand points."""
    chosen = [qs[0]]
    chosen_index, last = 0, hand_points(qs[0])
    for i in range(1, len(qs)):
        point = hand_points(qs[i])
        if _gap(point, last) <= CHECK_SPACING and i < len(qs) - 1:
            continue
        if _gap(point, last) > CHECK_SPACING and chosen_index != i - 1:
            chosen.append(qs[i - 1])
            last = hand_points(qs[i - 1])
        _fill(chosen, chosen[-1], last, qs[i], point, hand_points)
        chosen_index, last = i, point
    return chosen


def _fill(chosen: list[np.ndarray], a, point_a, b, point_b, hand_points, depth: int = 0) -> None:
    """Append configurations between `a` (already chosen) and `b`, `b` included, bisecting in joint space."""
    if _gap(point_a, point_b) <= CHECK_SPACING or depth > 20:
        chosen.append(b)
        return
    middle = (a + b) / 2
    point_m = hand_points(middle)
    _fill(chosen, a, point_a, middle, point_m, hand_points, depth + 1)
    _fill(chosen, middle, point_m, b, point_b, hand_points, depth + 1)
