"""Hand-eye calibration of the wrist camera: the view set, board observations, the solve, the stored
calibration and its announcement, and the executive's REST bodies for it.

The camera mount is the optical frame (x right, y down, z forward) in the hand frame `mount_frame`, a
`Pose` (xyz and roll-pitch-yaw) everywhere, as `camera.mount` in `cell.yaml`.
"""

from __future__ import annotations

from typing import Final, Literal

from pydantic import Field, StrictBool, model_validator

from schemas.common import Finite, FiniteVec3, Message, Pose

Joints = list[Finite]
CALIBRATION_FORMAT: Final = "sonrt.camera_calibration"
# 2: the mount is a Pose (`mount`); version 1 had it flat (`mount_xyz`, `mount_rpy`) and still loads
CALIBRATION_VERSION: Final = 2
MAX_VIEWS = 54  # the view planner's grid: 9 tilts x 3 rolls x 2 distances
DEFAULT_VIEWS = 18


def _seven(q: list[float]) -> None:
    if len(q) != 7:
        raise ValueError(f"needs 7 joint values, got {len(q)}")


# motion: the view set ----------------------------------------------------------------------------


class CalibrationViewsRequest(Message):
    """Ask motion for collision-free arm configurations from which the camera sees the board."""

    count: int = Field(DEFAULT_VIEWS, ge=8, le=MAX_VIEWS)


class PlannedView(Message):
    label: str = Field(description="the view's tilts, roll and distance, for a person")
    q: Joints
    camera: Pose = Field(description="where the camera will be at q, with the mount motion knows now (base frame)")

    @model_validator(mode="after")
    def _q(self) -> PlannedView:
        _seven(self.q)
        return self


class CalibrationViewsReply(Message):
    views: list[PlannedView]
    rotation_span_deg: FiniteVec3 = Field(
        description="range of the cameras' orientations about each axis of their mean orientation"
    )
    mount: Pose = Field(description="the camera mount the views were aimed with")


# perception: observations and the solve -----------------------------------------------------------


class BoardRequest(Message):
    """Capture a frame where the arm is and find the calibration board in it."""


class BoardObservation(Message):
    """The board as one frame shows it (also published for the recorder); `camera_from_board` is
    None when the corners found do not fix its pose, and `problem` says why."""

    frame_id: int
    sim_time: float
    q: Joints = Field(description="joint positions the frame was captured at")
    corner_ids: list[int] = Field(default_factory=list)
    corners_px: list[tuple[Finite, Finite]] = Field(
        default_factory=list, description="subpixel corner positions (u, v)"
    )
    markers: int = Field(0, ge=0, description="ArUco markers found")
    camera_from_board: Pose | None = None
    reprojection_px: float | None = Field(None, ge=0)
    problem: str | None = None
    capture_s: float = Field(0.0, ge=0, description="the robot time its capture took: the camera's frame period")

    @model_validator(mode="after")
    def _matched(self) -> BoardObservation:
        _seven(self.q)
        if len(self.corner_ids) != len(self.corners_px):
            raise ValueError(f"{len(self.corner_ids)} corner ids for {len(self.corners_px)} corners")
        return self


class CalibrationSolveRequest(Message):
    observations: list[BoardObservation] = Field(min_length=1, max_length=200)
    refine: bool = Field(True, description="refine the best solver's result on every corner's reprojection error")


class MethodReport(Message):
    """What one hand-eye solver gave on the views used."""

    name: str
    mount: Pose | None = None
    consistency_mm: float | None = Field(None, description="RMS spread of the board centers the views predict [mm]")
    consistency_deg: float | None = Field(None, description="RMS spread of the board orientations they predict [deg]")
    error: str | None = None


class CalibrationSolveReply(Message):
    mount_frame: str
    mount: Pose
    method: str = Field(description='the solver chosen by consistency, "+refined" when the joint refinement ran')
    views_used: int
    views_total: int = Field(description="observations in the request")
    views_rejected: list[int] = Field(default_factory=list, description="indices of outlier observations left out")
    views_without_board: int = Field(0, description="observations in which the board's pose was not found")
    reprojection_px: float
    consistency_mm: float
    consistency_deg: float
    consistency_max_mm: float
    consistency_max_deg: float
    board_in_base: Pose = Field(description="where the views put the board frame (it was not given)")
    methods: list[MethodReport]


# the calibration in force ------------------------------------------------------------------------


class CameraCalibration(Message):
    """A stored calibration (`$SONRT_CALIBRATION`, default `~/.sonrt/calibration-<cell>.json`) and what
    the executive announces on `Keys.calibration_changes`."""

    format: Literal["sonrt.camera_calibration"] = CALIBRATION_FORMAT
    version: Literal[2] = CALIBRATION_VERSION
    cell: str
    created_at: float = Field(description="unix time")
    mount_frame: str
    mount: Pose
    method: str
    views_used: int = Field(ge=0)
    views_total: int = Field(ge=0)
    reprojection_px: float = Field(ge=0)
    consistency_mm: float = Field(ge=0)
    consistency_deg: float = Field(ge=0)
    job_id: str | None = Field(None, description="the job that measured it")
    previous_mount: Pose | None = Field(None, description="the mount in force before this calibration")
    methods: list[MethodReport] = Field(default_factory=list)

    @model_validator(mode="before")
    @classmethod
    def _upgrade(cls, data):
        """A version 1 file (written before the mount became a Pose) as version 2; nothing else changed."""
        if isinstance(data, dict) and data.get("version") == 1:
            data = dict(data, version=2)
            data["mount"] = {part: data.pop(f"mount_{part}") for part in ("xyz", "rpy") if f"mount_{part}" in data}
        return data


class CalibrationQuery(Message):
    """Ask the executive for the camera mount in force (answered with a CalibrationChanged)."""


class CalibrationChanged(Message):
    """A new mount is in force: `calibration`, or cell.yaml's when it is None (the calibration was removed)."""

    calibration: CameraCalibration | None
    reason: str


# the executive's REST API ------------------------------------------------------------------------


class CalibrateRequest(Message):
    """Body of `POST /calibrate`."""

    views: int = Field(DEFAULT_VIEWS, ge=8, le=MAX_VIEWS, description="how many board views to take")
    dry_run: StrictBool = Field(False, description="measure and report, but keep the calibration in force as it is")


class CalibrationStatus(Message):
    """`GET /calibration`: the mount in force and where it comes from."""

    source: Literal["calibration", "cell_config"]
    mount_frame: str
    mount: Pose
    calibration: CameraCalibration | None = None
    path: str = Field(description="the calibration file")
    problem: str | None = Field(None, description="why a calibration file there is not in force")
