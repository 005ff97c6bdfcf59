"""Where the hand goes to pick a book from the shelf and to place it: pure geometry, no planning.

Books stand with their thickness along y (the row), depth along x and height along z, and are
grasped from the front: the tool's approach axis (z) along +x, the fingers closing along y.
Every pose follows from the perceived book centroid (pick) or the target slot (place) and the
shelf config; nothing comes from the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from schemas.config import BookConfig, ShelfConfig

# How far the fingertips reach past the book's front face when grasping [m]: deep enough for the
# pads to hold, shallow enough that the hand's body stays outside the shelf.
FINGER_INSERTION = 0.02
# How far a book is raised off its board before it slides out, and carried in before it goes down [m].
LIFT = 0.015
# Height of the book's bottom above the board when it is released [m]: it drops this far.
RELEASE_GAP = 0.003
# Free space between the shelf's front face and whatever the hand holds or is, before and after [m].
FRONT_CLEARANCE = 0.04

# The two tool orientations that grasp a standing book from the front (columns: tool x, y, z in
# the base frame). They differ by a half turn about the approach axis, which leaves the grasp the
# same for a box; whichever the arm reaches more comfortably is used.
TOOL_ROTATIONS = {
    "fingers_up": np.column_stack([(0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)]),
    "fingers_down": np.column_stack([(0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0)]),
}


@dataclass(frozen=True)
class BookBox:
    thickness: float  # along the row (y) [m]
    depth: float  # along x [m]
    height: float  # along z [m]

    @classmethod
    def of(cls, book: BookConfig) -> BookBox:
        thickness, depth, height = book.size
        return cls(thickness=thickness, depth=depth, height=height)

    @property
    def size_in_tool(self) -> np.ndarray:
        """The box's extent along the tool's x, y, z axes while it is held (either rotation)."""
        return np.array([self.height, self.thickness, self.depth])


def book_in_tool(book: BookBox) -> pin.SE3:
    """Pose of the held book's center in the tool frame: straight ahead of the fingertips."""
    return pin.SE3(np.eye(3), np.array([0.0, 0.0, book.depth / 2 - FINGER_INSERTION]))


def tool_pose_for_book(center: np.ndarray, book: BookBox, rotation: str) -> pin.SE3:
    """The tool pose that holds a standing book whose center is at `center`."""
    rot = TOOL_ROTATIONS[rotation]
    return pin.SE3(rot, np.asarray(center, dtype=float)) * book_in_tool(book).inverse()


def _shifted(pose: pin.SE3, *, x: float | None = None, dz: float = 0.0) -> pin.SE3:
    translation = pose.translation.copy()
    if x is not None:
        translation[0] = x
    translation[2] += dz
    return pin.SE3(pose.rotation.copy(), translation)


@dataclass(frozen=True)
class PickPoses:
    pre_grasp: pin.SE3  # fingertips in front of the shelf, level with the grasp
    grasp: pin.SE3  # reached by a straight approach along +x
    lift: pin.SE3  # straight up by LIFT
    retreat: pin.SE3  # straight back until the held book is clear of the shelf

    def lines(self) -> list[tuple[str, pin.SE3, pin.SE3]]:
        return [
            ("approach", self.pre_grasp, self.grasp),
            ("lift", self.grasp, self.lift),
            ("retreat", self.lift, self.retreat),
        ]


@dataclass(frozen=True)
class PlacePoses:
    pre_place: pin.SE3  # held book in front of the shelf, LIFT above its final height
    inserted: pin.SE3  # reached by a straight insertion along +x
    place: pin.SE3  # straight down; the gripper releases here
    retreat: pin.SE3  # straight back, open fingers clear of the shelf

    def lines(self) -> list[tuple[str, pin.SE3, pin.SE3]]:
        return [
            ("insert", self.pre_place, self.inserted),
            ("lower", self.inserted, self.place),
            ("retreat", self.place, self.retreat),
        ]


def _clear_of_shelf_x(shelf: ShelfConfig, book: BookBox) -> float:
    """Tool x at which a held book's back face is FRONT_CLEARANCE in front of the shelf."""
    return shelf.front_x - FRONT_CLEARANCE - (book.depth - FINGER_INSERTION)


def _fingers_clear_x(shelf: ShelfConfig) -> float:
    """Tool x at which the fingertips are FRONT_CLEARANCE in front of the shelf."""
    return shelf.front_x - FRONT_CLEARANCE


def pick_poses(shelf: ShelfConfig, centroid: np.ndarray, book: BookBox, rotation: str) -> PickPoses:
    """Poses to pick the book whose perceived center is `centroid`."""
    grasp = tool_pose_for_book(np.asarray(centroid, dtype=float), book, rotation)
    lift = _shifted(grasp, dz=LIFT)
    return PickPoses(
        pre_grasp=_shifted(grasp, x=_fingers_clear_x(shelf)),
        grasp=grasp,
        lift=lift,
        retreat=_shifted(lift, x=_clear_of_shelf_x(shelf, book)),
    )


def slot_center(shelf: ShelfConfig, slot: int, book: BookBox) -> np.ndarray:
    """Where the center of `book` is when it stands in `slot` (as an array)."""
    return np.array(shelf.book_center(slot, book.height))


def place_poses(shelf: ShelfConfig, slot: int, book: BookBox, rotation: str) -> PlacePoses:
    """Poses to put the held `book` into `slot`, standing on the board."""
    place = tool_pose_for_book(slot_center(shelf, slot, book) + np.array([0.0, 0.0, RELEASE_GAP]), book, rotation)
    inserted = _shifted(place, dz=LIFT)
    return PlacePoses(
        pre_place=_shifted(inserted, x=_clear_of_shelf_x(shelf, book)),
        inserted=inserted,
        place=place,
        retreat=_shifted(place, x=_fingers_clear_x(shelf)),
    )


def way_out(shelf: ShelfConfig, tool: pin.SE3, held: BookBox | None = None) -> pin.SE3 | None:
    """Where to back the hand out to, straight along -x, when it starts inside the shelf's opening
    (after a failed grasp, say); None when it is out already."""
    clear_x = _fingers_clear_x(shelf) if held is None else _clear_of_shelf_x(shelf, held)
    x, y, z = tool.translation
    in_front_of_opening = (
        abs(y - shelf.center_y) < shelf.width / 2
        and min(shelf.row_board_z) < z < shelf.row_board_z[0] + shelf.inner_height
    )
    if x <= clear_x + 1e-3 or not in_front_of_opening:
        return None
    return _shifted(tool, x=clear_x)
