"""Simulation-only messages (reset, truth, disturb, fault) and the simulator's settings.

Only tests, evaluation and the CLI use these; no robot service may, since a real cell has no truth.
"""

from __future__ import annotations

import os
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.common import Message, Pose, Token, Vec3

SlipWhen = Literal["transfer", "lift"]


class SimReset(Message):
    """Exactly one of `layout` (one token per slot) or `seed` (a reproducible random layout)."""

    layout: list[Token] | None = None
    seed: int | None = Field(None, ge=0)

    @model_validator(mode="after")
    def _one_of(self) -> "SimReset":
        if (self.layout is None) == (self.seed is None):
            raise ValueError("give exactly one of 'layout' or 'seed'")
        return self


class LayoutReply(Message):
    layout: list[Token]


class BookTruth(Message):
    id: str
    color: str = Field(description="the book's class")
    position: Vec3 = Field(description="center of the book in the robot base frame [m]")
    slot: int | None = Field(description="the slot the book stands upright in, or None")
    upright: bool


class SimTruthRequest(Message):
    pass


class SimTruth(Message):
    layout: list[Token]
    books: list[BookTruth]
    sim_time: float
    camera_mount: Pose = Field(
        description="the real optical frame in the mount frame, injected faults included, in cell.yaml's camera.mount_* convention"
    )
    calibration_board: Pose | None = Field(None, description="the board frame (OpenCV's, at its first corner) in the base frame")


class SimDisturb(Message):
    src: int = Field(ge=0)
    dst: int = Field(ge=0)


class SimFault(Message):
    """Faults for tests and evaluation; unset fields leave that fault as it is."""

    slip_next_grasp: bool | None = Field(None, description="the next grasp slips and the book drops")
    slip_when: SlipWhen | None = Field(
        None,
        description='"transfer": the book drops once it is out of its slot (the paper\'s failure); '
        '"lift": an incomplete grasp, the book slides out of the fingers as it is lifted and falls back into its slot',
    )
    camera_mount_offset_xyz: Vec3 | None = Field(None, description="real mount minus nominal, in the mount frame [m]")
    camera_mount_offset_rpy: Vec3 | None = Field(None, description="rotation of the real mount from the nominal [rad]")
    camera_principal_offset_px: tuple[float, float] | None = Field(
        None, description="the real principal point minus the configured (cx, cy) [px]: intrinsics nobody calibrated"
    )
    camera_focal_scale: float | None = Field(None, gt=0.9, lt=1.1, description="the real focal length over the configured one")
    depth_noise: float | None = Field(None, ge=0, description="extra depth noise std at 1 m [m]")


class FaultReply(Message):
    slip_next_grasp: bool
    slip_when: SlipWhen
    camera_mount_offset_xyz: Vec3
    camera_mount_offset_rpy: Vec3
    camera_principal_offset_px: tuple[float, float]
    camera_focal_scale: float
    depth_noise: float


class SimSettings(BaseModel):
    """How the simulator behaves; defaults suit tests, `from_env` reads SONRT_SIM_* for a service."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    timestep: float = Field(0.002, gt=0, le=0.004, description="physics step [s]; the stiff servos need <= 4 ms")
    realtime: bool = Field(False, description="pace physics to the wall clock (demo)")
    depth_noise: float = Field(0.0, ge=0, description="depth noise std at 1 m, growing with depth squared [m]")
    depth_hole_fraction: float = Field(0.0, ge=0, le=0.5, description="share of depth pixels lost in holes")
    rgb_noise: float = Field(0.0, ge=0, le=50, description="color noise std per channel [8-bit levels]")
    lighting_variation: float = Field(0.0, ge=0, le=1, description="relative random change of light per reset")
    noise_seed: int = 0

    @classmethod
    def from_env(cls) -> "SimSettings":
        env = os.environ
        return cls(
            realtime=env.get("SONRT_SIM_REALTIME", "0") == "1",
            # A D415 (55 mm baseline, 0.08 px subpixel) at 605 px focal: z^2 * 0.08 / (605 * 0.055) = 2.4 mm at 1 m.
            depth_noise=float(env.get("SONRT_SIM_DEPTH_NOISE", "0.0024")),
            depth_hole_fraction=float(env.get("SONRT_SIM_DEPTH_HOLES", "0.01")),
            # A D415's color stream in room light: about 2 levels of noise per channel.
            rgb_noise=float(env.get("SONRT_SIM_RGB_NOISE", "2.0")),
            lighting_variation=float(env.get("SONRT_SIM_LIGHTING", "0.2")),
        )
