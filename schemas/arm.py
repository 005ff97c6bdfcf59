"""The robot's interface: what a real Panda driver would also offer (state, trajectories, gripper, camera).

sim_arm serves these; motion, perception and the executive use them. Simulation-only messages
(reset, truth, disturb, fault) are in `schemas.sim`.
"""

from __future__ import annotations

from typing import ClassVar, Literal

from pydantic import Field, model_validator

from schemas.common import Message

Joints = list[float]

# Settled (docs/arm-contract.md): a driver answers `execute` once every joint is within SETTLED_RAD of the
# trajectory's last sample and slower than SETTLED_SPEED, and waits for that SETTLE_MAX_S at most.
SETTLED_RAD = 0.002
SETTLED_SPEED = 0.05  # rad/s
SETTLE_MAX_S = 0.5


def _seven(name: str, values: list[float]) -> None:
    if len(values) != 7:
        raise ValueError(f"{name} needs 7 joint values, got {len(values)}")


class ArmState(Message):
    """Published on `arm_state` at >= 50 Hz of sim time."""

    q: Joints
    dq: Joints
    gripper_width: float = Field(description="distance between the finger pads [m]")
    sim_time: float
    host_offset: float = Field(
        0.0,
        description="the host clock minus sim_time when this state was read [s]: a real arm's controller "
        "clock is its own; a simulator's clock is the cell's (0). A frame's stamp is matched to "
        "sim_time + host_offset",
    )

    @model_validator(mode="after")
    def _check(self) -> ArmState:
        _seven("q", self.q)
        _seven("dq", self.dq)
        return self


class TrajectorySample(Message):
    t: float = Field(ge=0, description="time from the trajectory start [s]")
    q: Joints
    dq: Joints | None = None

    @model_validator(mode="after")
    def _check(self) -> TrajectorySample:
        _seven("q", self.q)
        if self.dq is not None:
            _seven("dq", self.dq)
        return self


class JointTrajectory(Message):
    """Time-stamped joint samples; the arm interpolates between them."""

    samples: list[TrajectorySample] = Field(min_length=1)
    grasped_book_allowed: bool = Field(
        True, description="contacts of the hand with the book it holds are not reported as collisions"
    )

    @model_validator(mode="after")
    def _monotonic(self) -> JointTrajectory:
        times = [s.t for s in self.samples]
        if any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError("sample times must increase strictly")
        return self


class Contact(Message):
    robot_part: str
    other: str = Field(description="shelf part or book id")
    sim_time: float


class ExecuteReply(Message):
    ok: bool
    duration_s: float = Field(description="executed duration in sim time [s]")
    max_tracking_error: float = Field(description="largest |q_commanded - q_measured| over the run [rad]")
    final_q: Joints
    contacts: list[Contact] = Field(default_factory=list, description="arm contacts with the shelf or other books")
    stopped: bool = Field(
        False,
        description="the collision reflex or a stop request (`arm_stop`) stopped the arm mid-trajectory; it holds where it stopped (final_q)",
    )
    error: str | None = None


class GripperMove(Message):
    width: float = Field(ge=0, le=0.08)
    speed: float = Field(0.1, gt=0, le=0.2)


class GripperGrasp(Message):
    """As the Franka hand's grasp action: close at `speed` until `force`; success if width is within epsilon."""

    width: float = Field(ge=0, le=0.08, description="expected object width [m]")
    speed: float = Field(0.05, gt=0, le=0.2)
    force: float = Field(40.0, gt=0, le=70.0)
    epsilon_inner: float = Field(0.01, ge=0)
    epsilon_outer: float = Field(0.01, ge=0)


class GripperReply(Message):
    width: float
    holding: bool = Field(description="an object is between the fingers, held with force")
    sim_time: float
    duration_s: float = Field(0.0, ge=0, description="how long the fingers took [s of robot time]")


class ArmModelQuery(Message):
    """Ask the arm for the model of its robot (served on `arm_model`)."""


class ArmModel(Message):
    """The robot's URDF: as a real robot gave it at connect (libfranka's getRobotModel), or the one a
    simulator simulates. Motion and the recorder check it against the cell config's robot."""

    MAX_CHARS: ClassVar[int] = 1_000_000

    urdf: str = Field(min_length=1, max_length=MAX_CHARS)
    source: Literal["robot", "simulator"]


class CaptureRequest(Message):
    depth: bool = True


class CameraIntrinsics(Message):
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float


class CameraInfoQuery(Message):
    """Ask the camera what it is (served on `camera_info`)."""


class CameraInfo(Message):
    """The camera as its device reports it: the colour stream's intrinsics (depth is aligned to colour) and
    the depth scale, so that no intrinsics need be copied into the cell's config."""

    intrinsics: CameraIntrinsics
    depth_scale: float = Field(
        gt=0,
        description="metres per unit of the device's raw depth (RealSense z16: 0.001; the simulator renders "
        "metres: 1.0); frames carry depth in metres, this scale already applied",
    )
    device: str = Field(max_length=200, description="what the camera is, for a person (model, or 'simulator')")
    serial: str | None = Field(None, max_length=100, description="the device's serial number, where it has one")


class CameraFrame(Message):
    """One RGB-D capture. rgb: height x width x 3 uint8 bytes; depth: height x width float32 meters
    (0 where invalid), aligned to the color image. The camera pose is never sent: it follows from `q`."""

    wire_format: ClassVar[str] = "msgpack"

    intrinsics: CameraIntrinsics
    rgb: bytes
    depth: bytes | None = None
    q: Joints = Field(
        description="the joint positions the camera knew when it took the frame: exact from a simulator, the "
        "latest arm state a real camera's driver had heard (perception matches the arm's states to `stamp` instead)"
    )
    sim_time: float
    stamp: float | None = Field(
        None,
        description="when it was exposed, in the host clock [s] (librealsense's global time; a simulator: its "
        "sim_time): perception interpolates the arm's states at this time; None: the camera cannot say",
    )
    frame_id: int = 0
    frame_period_s: float = Field(
        gt=0,
        le=1,
        description="the stream's frame period [s]: a capture waits for the next frame, and that wait is robot time",
    )
    exposure_s: float = Field(
        gt=0,
        le=1,
        description="how long the frame was exposed [s]: perception predicts its motion blur from it",
    )

    @model_validator(mode="after")
    def _sizes(self) -> CameraFrame:
        n = self.intrinsics.width * self.intrinsics.height
        if len(self.rgb) != 3 * n:
            raise ValueError(f"rgb has {len(self.rgb)} bytes, expected {3 * n}")
        if self.depth is not None and len(self.depth) != 4 * n:
            raise ValueError(f"depth has {len(self.depth)} bytes, expected {4 * n}")
        _seven("q", self.q)
        return self
