"""The cell configuration: one file read by sim_arm, motion, perception and the sorter.

Shelf geometry, book set, camera and named robot poses live here so that the simulator,
the planner and perception can never disagree about where a slot is.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.arm import CameraIntrinsics
from schemas.common import Pose, Vec3
from schemas.target import TargetRules, TargetToken

JointVector = tuple[float, float, float, float, float, float, float]
# The arm a cell has: its joint limits (sonrt/robot_model.py's ROBOT_LIMITS); both share the Panda's kinematics.
Robot = Literal["panda", "fr3"]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class ShelfConfig(Strict):
    """A shelf of `rows` x `slots_per_row` slots, facing the robot (its opening looks along -x).

    Slot k is on row k // slots_per_row (row 0 on top) and column k % slots_per_row, columns
    numbered left to right as seen from the robot (+y to -y).
    """

    front_x: float = Field(description="x of the shelf's open front face in the robot base frame [m]")
    center_y: float = Field(0.0, description="y of the middle column [m]")
    slot_pitch: float = Field(0.15, gt=0, description="center-to-center distance of slots in a row [m]")
    rows: int = Field(2, ge=1)
    slots_per_row: int = Field(3, ge=1)
    row_board_z: list[float] = Field(description="height of the board each row's books stand on, top row first [m]")
    inner_depth: float = Field(gt=0, description="front-to-back inner depth [m]")
    inner_height: float = Field(gt=0, description="clear height between a board and the one above [m]")
    board_thickness: float = Field(0.02, gt=0)
    wall_thickness: float = Field(0.02, gt=0)
    slot_depth: float = Field(gt=0, description="depth of a standing book's center behind the front face [m]")
    wall_clearance: float = Field(
        0.0, ge=0, description="extra inner width at each side wall, beyond the outer slots' half pitch [m]"
    )

    @model_validator(mode="after")
    def _rows_match(self) -> ShelfConfig:
        if len(self.row_board_z) != self.rows:
            raise ValueError(f"row_board_z has {len(self.row_board_z)} entries for {self.rows} rows")
        return self

    @property
    def num_slots(self) -> int:
        return self.rows * self.slots_per_row

    @property
    def width(self) -> float:
        """Inner width: one pitch per slot, and the clearance at each wall (room for the hand at an outer slot)."""
        return self.slot_pitch * self.slots_per_row + 2 * self.wall_clearance

    def slot_row_col(self, slot: int) -> tuple[int, int]:
        if not 0 <= slot < self.num_slots:
            raise ValueError(f"slot {slot} outside 0..{self.num_slots - 1}")
        return divmod(slot, self.slots_per_row)

    def boxes(self) -> list[tuple[str, Vec3, Vec3]]:
        """The shelf's solid parts as axis-aligned boxes (name, center, half sizes) in the robot base frame:
        a board under each row ("board0" under the top row), a roof, side walls, a back, and a plinth
        under the lowest board down to the floor. The simulator builds these; a planner avoids them."""
        bt, wt, depth = self.board_thickness, self.wall_thickness, self.inner_depth
        x_mid = self.front_x + depth / 2
        half_width = self.width / 2
        roof_z = self.row_board_z[0] + self.inner_height
        top = roof_z + bt
        boxes: list[tuple[str, Vec3, Vec3]] = [
            (f"board{row}", (x_mid, self.center_y, z - bt / 2), (depth / 2, half_width, bt / 2))
            for row, z in enumerate(self.row_board_z)
        ]
        boxes.append(("roof", (x_mid, self.center_y, roof_z + bt / 2), (depth / 2, half_width + wt, bt / 2)))
        for side, sign in (("left", 1.0), ("right", -1.0)):
            y = self.center_y + sign * (half_width + wt / 2)
            boxes.append((f"wall_{side}", (x_mid, y, top / 2), (depth / 2, wt / 2, top / 2)))
        back_x = self.front_x + depth + wt / 2
        boxes.append(("back", (back_x, self.center_y, top / 2), (wt / 2, half_width + wt, top / 2)))
        lowest = min(self.row_board_z) - bt
        if lowest > 0:
            boxes.append(("plinth", (x_mid, self.center_y, lowest / 2), (depth / 2, half_width + wt, lowest / 2)))
        return boxes

    def slot_floor(self, slot: int) -> Vec3:
        """The point on the board where the middle of a book standing in `slot` rests."""
        row, col = self.slot_row_col(slot)
        y = self.center_y + ((self.slots_per_row - 1) / 2 - col) * self.slot_pitch
        return (self.front_x + self.slot_depth, y, self.row_board_z[row])

    def book_center(self, slot: int, height: float) -> Vec3:
        """Where the center of a book `height` tall is when it stands in `slot`."""
        x, y, z = self.slot_floor(slot)
        return (x, y, z + height / 2)


class BookClassConfig(Strict):
    rgba: tuple[float, float, float, float] = Field(description="rendered color of books of this class")


class BookConfig(Strict):
    """One physical book; `size` is thickness (along the row) x depth x height [m]."""

    id: str
    cls: str = Field(description="item class, e.g. 'R'")
    size: Vec3 = (0.035, 0.13, 0.20)
    mass: float = Field(0.35, gt=0)


class CameraConfig(Strict):
    """A pinhole RGB-D camera; the extrinsic is the optical frame (x right, y down, z forward)
    expressed in the hand frame `mount_frame`."""

    width: int = Field(640, gt=0)
    height: int = Field(480, gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    mount_frame: str = "panda_hand"
    mount: Pose = Field(description="the optical frame in the mount frame: its center [m] and roll-pitch-yaw [rad]")
    depth_min: float = Field(0.1, gt=0)
    depth_max: float = Field(3.0, gt=0)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        """The pinhole as frames carry it: the simulator's camera renders at these; a real camera's
        frames and `camera/info` carry the device's own."""
        return CameraIntrinsics(width=self.width, height=self.height, fx=self.fx, fy=self.fy, cx=self.cx, cy=self.cy)

    @model_validator(mode="before")
    @classmethod
    def _no_flat_mount(cls, data):
        # the shape before calibration format 2: say what to write instead of two unknown keys and one missing
        if isinstance(data, dict) and ("mount_xyz" in data or "mount_rpy" in data):
            raise ValueError(
                "camera.mount_xyz and camera.mount_rpy are now camera.mount: {xyz: [...], rpy: [...]} (docs/calibration.md)"
            )
        return data


class CalibrationBoardConfig(Strict):
    """A ChArUco board fixed in the cell, for hand-eye calibration of the wrist camera.

    The board frame is OpenCV's: origin at the chessboard's first outer corner, x along the squares'
    columns, y along their rows, z into the board (so the printed face looks along -z). `xyz` and
    `rpy` place the board's center (on its face) in the robot base frame. They are where calibration
    views are aimed; the hand-eye estimate itself does not use them.
    """

    dictionary: str = Field(pattern=r"^DICT_[4-7]X[4-7]_(50|100|250|1000)$", description="OpenCV ArUco dictionary name")
    squares: tuple[int, int] = Field(description="squares along the board's x and y")
    square_length: float = Field(gt=0, description="side of a chessboard square [m]")
    marker_length: float = Field(gt=0, description="side of an ArUco marker inside a white square [m]")
    margin: float = Field(0.01, ge=0, description="white border around the chessboard [m]")
    thickness: float = Field(0.003, gt=0, description="of the plate the board is printed on [m]")
    xyz: Vec3 = Field(description="the board's center, on its face, in the robot base frame [m]")
    rpy: Vec3 = Field(description="the board frame's orientation in the base frame, roll-pitch-yaw [rad]")

    @model_validator(mode="after")
    def _fits(self) -> CalibrationBoardConfig:
        if min(self.squares) < 3:
            raise ValueError(f"a ChArUco board needs at least 3 x 3 squares, got {self.squares}")
        if self.marker_length >= self.square_length:
            raise ValueError("marker_length must be smaller than square_length")
        return self

    @property
    def size(self) -> tuple[float, float]:
        """The chessboard's extent along its x and y [m] (without the margin)."""
        return self.squares[0] * self.square_length, self.squares[1] * self.square_length


class PosesConfig(Strict):
    """Named arm configurations (7 joint angles, rad)."""

    home: JointVector
    views: list[JointVector] | None = Field(
        None, description="one view pose per shelf row, top row first; default: motion derives them from the shelf (IK)"
    )


class DriversConfig(Strict):
    """Which processes fill the cell's device roles: sim_arm (the arm, the camera and the simulated world they
    share), or a hardware driver for each (docs/hardware.md)."""

    arm: Literal["sim_arm", "franka"] = "sim_arm"
    camera: Literal["sim_arm", "realsense"] = "sim_arm"

    @model_validator(mode="after")
    def _one_world(self) -> DriversConfig:
        if (self.arm == "sim_arm") != (self.camera == "sim_arm"):
            raise ValueError(
                f"drivers: arm {self.arm}, camera {self.camera}: sim_arm is the arm and the camera of one simulated "
                "world, so it is both or neither (arm: franka with camera: realsense)"
            )
        return self

    @property
    def processes(self) -> tuple[str, ...]:
        """The processes `sonrt up` starts for the device roles."""
        return ("sim_arm",) if self.arm == "sim_arm" else (self.arm, self.camera)


class CellConfig(Strict):
    robot: Robot = Field(
        "panda",
        description="the cell's arm, Franka's Panda or FR3: the joint limits its motions are planned to and "
        "its driver refuses samples beyond (a shared motion serves cells of either)",
    )
    drivers: DriversConfig = Field(
        default_factory=DriversConfig, description="what `sonrt up` starts for the arm and the camera"
    )
    shelf: ShelfConfig
    classes: dict[str, BookClassConfig]
    books: list[BookConfig]
    camera: CameraConfig
    poses: PosesConfig
    default_target: list[TargetToken]
    calibration_board: CalibrationBoardConfig | None = Field(
        None, description="a cell without one cannot calibrate its camera"
    )

    @property
    def target_rules(self) -> TargetRules:
        """What a sort target of this cell is (schemas/target.py)."""
        return TargetRules.of(self.shelf.num_slots, self.classes)

    def book_size(self, cls: str | None = None) -> Vec3:
        """Thickness, depth and height of a book of class `cls`: the largest of that class (the cautious
        one, for collisions), or of all the cell's books when the class has none or is not given."""
        sizes = [b.size for b in self.books if b.cls == cls] or [b.size for b in self.books]
        return max(sizes, key=lambda size: size[1] * size[2])

    def book_center(self, slot: int, cls: str | None = None) -> Vec3:
        """Where the center of a book of class `cls` is when it stands in `slot`."""
        return self.shelf.book_center(slot, self.book_size(cls)[2])

    @model_validator(mode="after")
    def _consistent(self) -> CellConfig:
        for book in self.books:
            if book.cls not in self.classes:
                raise ValueError(f"book {book.id} has class {book.cls!r}, not one of {sorted(self.classes)}")
        ids = [b.id for b in self.books]
        if len(set(ids)) != len(ids):
            raise ValueError("book ids must be unique")
        problem = self.target_rules.cell_problem() or self.target_rules.problem(self.default_target, "default_target")
        if problem:
            raise ValueError(problem)
        if self.drivers.arm == "franka" and self.robot != "fr3":
            raise ValueError(
                f"drivers.arm franka drives an FR3 (libfranka 0.21), and robot is {self.robot}: "
                "a Panda needs libfranka below 0.10 (docs/hardware.md)"
            )
        if self.poses.views is not None and len(self.poses.views) != self.shelf.rows:
            raise ValueError(f"poses.views has {len(self.poses.views)} view poses for {self.shelf.rows} rows")
        return self
