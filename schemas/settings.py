"""Every process setting of the cell, read from the environment once, validated, with one default each.

One pydantic-settings class per service, and two that every service reads (the bus, the cell's files).
A variable is the class's prefix and the field's name in capitals: `SimSettings.rgb_noise` is
`SONRT_SIM_RGB_NOISE`. The settings table in docs/settings.md is generated from these classes (`sonrt settings`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from schemas.motion import DEFAULT_SPEED_FACTOR

# Where the router is unless a setting or an option says otherwise: where every session connects and where
# `sonrt up`, `sonrt demo` and `sonrt router` listen. Loopback: an open bus must not be reachable from other hosts.
ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_API_PORT = 8080
SONRT_HOME = Path.home() / ".sonrt"

TransferStrategy = Literal["direct", "via_home"]
PostPlaceLook = Literal["changed_rows", "all_rows"]
DriftPolicy = Literal["recalibrate", "fail"]
InterruptedJobPolicy = Literal["interrupt", "resume"]


def default(settings: type[BaseModel], field: str):
    """A setting's default, for pure code that takes the setting as a parameter (one default, here)."""
    return settings.model_fields[field].get_default(call_default_factory=True)


def _settings(prefix: str) -> SettingsConfigDict:
    return SettingsConfigDict(env_prefix=prefix, frozen=True, extra="forbid", populate_by_name=True)


class BusSettings(BaseSettings):
    """How a process reaches the bus (every service, the CLI and the tools)."""

    model_config = _settings("SONRT_")

    cell: str = Field(
        "cell1", min_length=1, pattern=r"^[A-Za-z0-9_-]+$", description="the cell id: keys are sonrt/<cell>/..."
    )
    zenoh_connect: Annotated[list[str], NoDecode] = Field(
        [ROUTER_ENDPOINT], min_length=1, description="the router's endpoints, comma-separated"
    )
    zenoh_config: Path | None = Field(
        None,
        description="a Zenoh JSON5 config file the session starts from (endpoints, scouting and lease are set on top)",
    )
    zenoh_lease_ms: int = Field(
        3000,
        ge=500,
        le=60000,
        description="a link silent this long is dropped by both ends (Zenoh's default: 10 s); a cut-off service is seen gone within it [ms]",
    )

    @field_validator("zenoh_connect", mode="before")
    @classmethod
    def _comma_separated(cls, value):
        return [e.strip() for e in value.split(",") if e.strip()] if isinstance(value, str) else value


class CellSettings(BaseSettings):
    """The cell's files, the same for every service of a cell."""

    model_config = _settings("SONRT_")

    cell_config: Path | None = Field(
        None, description="the cell config (shelf, books, camera, poses); default: the packaged cell.yaml"
    )
    calibration: Path | None = Field(
        None, description="the camera calibration file; default: ~/.sonrt/calibration-<cell>.json"
    )
    recordings_dir: Path = Field(
        Path("recordings"), description="where the recorder writes <cell>/<job_id>.rrd (it serves them over the bus)"
    )
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = Field("INFO", description="service log level")

    @field_validator("cell_config", "calibration", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        return None if value == "" else value  # compose passes an unset variable as ""

    @field_validator("log_level", mode="before")
    @classmethod
    def _upper(cls, value):
        return value.upper() if isinstance(value, str) else value


def _arm_state_rate() -> Any:
    """An arm driver's state rate (the simulator's and the Franka driver's)."""
    return Field(
        100.0,
        ge=50,
        le=1000,
        description="arm state messages per second of the arm's clock; the contract promises 50, and twice that keeps "
        "its 20 ms gap through a dropped sample; each subscriber pays for each message",
    )


def _camera_exposure() -> Any:
    """A camera's exposure where the frame does not say (the simulator's, and a RealSense without metadata)."""
    return Field(
        0.010,
        gt=0,
        le=0.2,
        description="how long a frame is exposed [s]: perception predicts the motion blur of a frame taken on the move from it",
    )


def _exposure_within(exposure_s: float, frame_period_s: float) -> None:
    if exposure_s > frame_period_s:
        raise ValueError(f"an exposure of {exposure_s:g} s does not fit a frame period of {frame_period_s:g} s")


class SimSettings(BaseSettings):
    """How the simulator behaves; the defaults are a RealSense D415-like camera in room light."""

    model_config = _settings("SONRT_SIM_")

    timestep: float = Field(0.002, gt=0, le=0.004, description="physics step [s]; the stiff servos need <= 4 ms")
    realtime: bool = Field(False, description="pace physics to the wall clock (for watching)")
    state_rate_hz: float = _arm_state_rate()
    # A D415 (55 mm baseline, 0.08 px subpixel) at 605 px focal: z^2 * 0.08 / (605 * 0.055) = 2.4 mm at 1 m.
    depth_noise: float = Field(0.0024, ge=0, description="depth noise std at 1 m, growing with depth squared [m]")
    depth_hole_fraction: float = Field(0.01, ge=0, le=0.5, description="share of depth pixels lost in holes")
    lighting_variation: float = Field(0.2, ge=0, le=1, description="relative random change of the lights per reset")
    rgb_noise: float = Field(2.0, ge=0, le=50, description="color noise std per channel [8-bit levels]")
    noise_seed: int = Field(0, ge=0, description="seeds the camera's noise")
    camera_frame_period_s: float = Field(
        1 / 30,
        gt=0,
        le=0.2,
        description="a capture waits this long for its frame, the arm holding (a 30 fps stream): robot time",
    )
    camera_exposure_s: float = _camera_exposure()

    @model_validator(mode="after")
    def _exposed_within_the_period(self) -> SimSettings:
        _exposure_within(self.camera_exposure_s, self.camera_frame_period_s)
        return self

    @classmethod
    def ideal(cls, **changes) -> SimSettings:
        """A camera without noise, holes or varying light: images exactly as the geometry says (tests)."""
        return cls(
            **({"depth_noise": 0.0, "depth_hole_fraction": 0.0, "lighting_variation": 0.0, "rgb_noise": 0.0} | changes)
        )


class PerceptionSettings(BaseSettings):
    model_config = _settings("SONRT_PERCEPTION_")

    colors: Path | None = Field(None, description="the color dictionary; default: services/perception/colors.yaml")
    slot_tolerance_m: float = Field(0.04, gt=0, description="a book this close to a slot's center is in the slot [m]")
    drift_threshold_mm: float = Field(
        8.0,
        gt=0,
        description="median book shift that shows a moved camera mount (clean shelves: <= 4.1 mm, bench/drift.py)",
    )
    max_blur_px: float = Field(
        1.0,
        gt=0,
        le=20,
        description="a frame whose predicted motion blur (the camera's speed over depth, times focal length and "
        "exposure) is more than this is not used: the next one is taken [px]",
    )


class MotionSettings(BaseSettings):
    model_config = _settings("SONRT_MOTION_")

    detour_candidates: int = Field(
        40, ge=0, description="random intermediate configurations tried when a transfer collides"
    )
    detour_spread_rad: float = Field(0.6, gt=0, description="how far they stray from the midpoint [rad]")
    ik_candidates: int = Field(
        6, ge=1, description="IK solutions of a grasp or place pose tried, most comfortable first"
    )
    limit_share: float = Field(
        0.95,
        gt=0,
        le=1,
        description="share of Franka's joint and Cartesian velocity, acceleration and jerk limits motions are planned to",
    )
    # Franka's Cartesian limits (sonrt.robot_model.TOOL_LIMITS), before the share
    line_speed: float = Field(
        1.7, gt=0, le=1.7, description="the hand's top speed on straight lines in and out of the shelf [m/s]"
    )
    line_acceleration: float = Field(13.0, gt=0, le=13.0, description="its acceleration there [m/s^2]")
    line_jerk: float = Field(6500.0, gt=0, le=6500.0, description="its jerk there [m/s^3]")
    finger_clearance_m: float = Field(
        0.012,
        gt=0,
        le=0.04,
        description="free space on each side of a book when the hand opens to grasp or release it [m]; 0.04: the full stroke",
    )
    flying_share: float = Field(
        0.7,
        ge=0,
        lt=1,
        description="transfers fly into the approach and insertion lines at this share of the speed the line could reach (0: stop first)",
    )
    gripper_speed: float = Field(
        0.1, gt=0, le=0.2, description="finger speed of opening and grasping [m/s] (the Franka hand's top speed: 0.1)"
    )


class FrankaSettings(BaseSettings):
    """The Franka driver (`sonrt run franka`, docs/hardware.md)."""

    model_config = _settings("SONRT_FRANKA_")

    host: str = Field(
        "172.16.0.2",
        min_length=1,
        description="the robot's FCI address (Desk's default on the direct link); franky-sim: 127.0.0.1",
    )
    realtime: Literal["enforce", "ignore"] = Field(
        "enforce",
        description="libfranka's realtime check: enforce on a PREEMPT_RT host; ignore for tests and simulators",
    )
    lag_limit_rad: float = Field(
        0.02,
        gt=0,
        le=0.5,
        description="the collision reflex: a joint lagging its command by more stops the arm (the contract's 0.02; franky-sim's servo lags more) [rad]",
    )
    state_rate_hz: float = _arm_state_rate()


class Policy(BaseModel):
    """How the executive runs a job: retries, tolerances, timeouts, what a drift alarm does, how fast."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    max_grasp_attempts: int = Field(3, ge=1, description="grasps of one book before the job fails")
    max_place_attempts: int = Field(3, ge=1, description="carries of one book the collision reflex may stop")
    max_replans: int = Field(3, ge=0, description="re-plans from a perceived shelf that differs from the expected one")
    width_tolerance_m: float = Field(
        0.006, gt=0, description="gripper width off a book's thickness that still holds it [m]"
    )
    dependency_timeout_s: float = Field(30.0, gt=0, description="how long a job waits, paused, for a lost service [s]")
    on_drift: DriftPolicy = Field(
        "recalibrate", description="a drift alarm: recalibrate against the board and go on, or fail the job"
    )
    max_recalibrations: int = Field(
        2, ge=0, description="recalibrations per job (a mount that keeps drifting needs a person)"
    )
    calibration_views: int = Field(18, ge=8, le=54, description="board views of a recalibration")
    min_board_views: int = Field(8, ge=6, description="views that must show the board's pose for a calibration")
    # Measured spreads of good calibrations: 0.04-0.07 mm and 0.03-0.05 degrees (bench/calibration.py).
    max_board_spread_mm: float = Field(
        1.0, gt=0, description="a calibration whose board positions spread more (RMS) is not applied [mm]"
    )
    max_board_spread_deg: float = Field(0.15, gt=0, description="the same for the board orientations [deg]")
    post_place_look: PostPlaceLook = Field(
        "changed_rows",
        description="after a place: the rows the move changed (every row after a plan's last move), or all_rows",
    )
    transfer_strategy: TransferStrategy = Field(
        "direct", description="direct to the next pre-pose, or via home as the paper"
    )
    plan_ahead: bool = Field(
        True, description="motion plans each place while its pick runs (false: when the place is asked for)"
    )
    help_timeout_s: float = Field(
        1800.0, gt=0, description="how long a job waits in needs_help for a person's resume before it fails [s]"
    )
    # A robot that starts moving by itself when a process comes back surprises whoever stands at the
    # shelf meanwhile (restarting after a stop is a deliberate act in ISO 10218): interrupt by default.
    on_restart: InterruptedJobPolicy = Field(
        "interrupt",
        description="a job a stopped executive left active: marked interrupted (resume by request), or resumed at once",
    )
    speed_factor: float = Field(
        DEFAULT_SPEED_FACTOR,
        gt=0,
        le=1,
        description="time scaling of every motion (1: at the limits motion plans to, 0.5: half as fast)",
    )


class ExecutiveSettings(BaseSettings, Policy):
    """The executive's REST API and job store, and its policy (the `Policy` fields)."""

    model_config = _settings("SONRT_")

    api_host: str = Field("127.0.0.1", description="the REST API's address (0.0.0.0 in a container)")
    api_port: int = Field(DEFAULT_API_PORT, ge=0, le=65535, description="the REST API's port")
    executive_db: Path | None = Field(None, description="the SQLite job history; default: ~/.sonrt/executive.sqlite3")

    @property
    def job_db(self) -> Path:
        return self.executive_db or SONRT_HOME / "executive.sqlite3"

    @property
    def policy(self) -> Policy:
        return Policy(**self.model_dump(include=set(Policy.model_fields)))


class RecorderSettings(BaseSettings):
    model_config = _settings("SONRT_RECORDER_")

    rerun_connect: str | None = Field(
        None,
        validation_alias="SONRT_RERUN_CONNECT",
        description="a rerun viewer to stream to as well, e.g. rerun+http://host:9876/proxy",
    )
    pose_period_s: float = Field(0.05, gt=0, description="sim time between robot poses in 3D [s]")
    linger_s: float = Field(2.0, ge=0, description="wall time a recording stays open after its job's end [s]")


class ClientSettings(BaseSettings):
    """Where the command-line clients find the executive."""

    model_config = _settings("SONRT_")

    api_url: str | None = Field(None, description="the executive's REST API; default: this host at SONRT_API_PORT")
    api_port: int = Field(DEFAULT_API_PORT, ge=0, le=65535, description="the REST API's port")

    @property
    def url(self) -> str:
        return self.api_url or f"http://127.0.0.1:{self.api_port}"


class ApiTokenSettings(BaseSettings):
    """The REST API's bearer tokens (sonrt.credentials), read by the executive and by every client."""

    model_config = _settings("SONRT_")

    api_token: SecretStr | None = Field(
        None,
        min_length=16,
        description="the operator token (everything); default: made on the executive's first start in api_token_home",
    )
    api_token_file: Path | None = Field(
        None, description="a file holding the operator token, instead of SONRT_API_TOKEN"
    )
    api_viewer_token: SecretStr | None = Field(
        None, min_length=16, description="the viewer token (GETs, events, recordings); default: no viewer"
    )
    api_viewer_token_file: Path | None = Field(
        None, description="a file holding the viewer token, instead of SONRT_API_VIEWER_TOKEN"
    )
    api_token_home: Path = Field(
        SONRT_HOME / "api-token",
        description="where the executive makes the operator token when none is set (mode 0600), and clients on this host read it",
    )


class LauncherSettings(BaseSettings):
    """How `sonrt up` supervises its services."""

    model_config = _settings("SONRT_UP_")

    max_restarts: int = Field(
        5, ge=0, description="restarts of one service within restart_window_s; one more death stops the cell"
    )
    restart_window_s: float = Field(60.0, gt=0, description="the window those restarts are counted in [s]")
    restart_backoff_s: float = Field(
        0.5, ge=0, description="wait before a restart, doubled for each recent one (at most 8 s) [s]"
    )


class FleetSettings(BaseSettings):
    """Which cells a shared service serves (the sorter, motion, the recorder) and where the fleet API listens."""

    model_config = _settings("SONRT_FLEET_")

    config: Path | None = Field(
        None, description="the fleet file (YAML: cells, each with its cell config); default: this process's one cell"
    )
    pool_size: int = Field(
        1,
        ge=1,
        le=64,
        description="instances of this shared service: each serves every pool_size-th cell of the fleet file",
    )
    pool_index: int = Field(0, ge=0, le=63, description="which of them this one is (0-based)")
    api_host: str = Field("127.0.0.1", description="the fleet API's address")
    api_port: int = Field(8070, ge=0, le=65535, description="the fleet API's port")
    home: Path = Field(
        SONRT_HOME / "fleet",
        description="`sonrt up --cells`: each cell's job history and calibration under <home>/<cell>/",
    )

    @field_validator("config", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        return None if value == "" else value

    @field_validator("pool_index")
    @classmethod
    def _in_pool(cls, value, info):
        size = info.data.get("pool_size", 1)
        if value >= size:
            raise ValueError(f"pool_index {value} is not below pool_size {size}")
        return value


RealsenseFilter = Literal["spatial", "temporal", "hole_filling"]


class RealsenseSettings(BaseSettings):
    """The RealSense driver (services/realsense): which device, its streams, librealsense's depth filters."""

    model_config = _settings("SONRT_REALSENSE_")

    serial: str | None = Field(
        None, pattern=r"^[A-Za-z0-9_-]{1,64}$", description="the camera's serial number; default: the one connected"
    )
    playback: Path | None = Field(
        None, description="play a librealsense recording (.db3) instead of a device (tests, replays)"
    )
    width: int = Field(640, ge=320, le=1920, description="colour and depth width [px]")
    height: int = Field(480, ge=180, le=1080, description="colour and depth height [px]")
    fps: Literal[6, 15, 30, 60, 90] = Field(30, description="frames per second of both streams")
    exposure_s: float = _camera_exposure()
    filters: Annotated[list[RealsenseFilter], NoDecode] = Field(
        [],
        description="librealsense's depth filters, comma-separated, of spatial, temporal, hole_filling (none by default); run in that order, the first two on disparity",
    )

    @field_validator("serial", "playback", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        return None if value == "" else value

    @field_validator("filters", mode="before")
    @classmethod
    def _comma_separated(cls, value):
        return [f.strip() for f in value.split(",") if f.strip()] if isinstance(value, str) else value

    @model_validator(mode="after")
    def _exposed_within_the_period(self) -> RealsenseSettings:
        _exposure_within(self.exposure_s, 1.0 / self.fps)
        return self

    @model_validator(mode="after")
    def _one_source(self) -> RealsenseSettings:
        if self.serial is not None and self.playback is not None:
            raise ValueError("name a device (serial) or a recording (playback), not both")
        return self


class DeploySettings(BaseSettings):
    """What docker-compose.yml reads from the host's environment (compose substitutes them; no Python
    service reads them), listed here so that they are documented and not reported as misspelt."""

    model_config = _settings("SONRT_")

    base_image: str = Field(
        "python:3.11-slim-bookworm",
        description="compose builds: the image's base (scripts/docker-build.sh builds sonrt-base:bookworm where no registry is)",
    )
    router_port: int = Field(7447, ge=0, le=65535, description="compose: the host port the router is published on")
    fleet_file: Path | None = Field(
        None,
        description="docker-compose.fleet.yml: the fleet file on the host, mounted into the shared services and the fleet API",
    )
    fleet_project: str = Field(
        "sonrt",
        description="docker-compose.cell.yml: the compose project of the fleet's main stack (its network and bus credentials)",
    )
    cell_config_in_image: str | None = Field(
        None,
        description="docker-compose.cell.yml: the cell's config, a path inside the image (default: the packaged cell.yaml)",
    )


SETTINGS: tuple[type[BaseSettings], ...] = (
    BusSettings,
    CellSettings,
    SimSettings,
    PerceptionSettings,
    MotionSettings,
    FrankaSettings,
    ExecutiveSettings,
    RecorderSettings,
    ClientSettings,
    ApiTokenSettings,
    LauncherSettings,
    FleetSettings,
    RealsenseSettings,
    DeploySettings,
)


def variables() -> dict[str, tuple[type[BaseSettings], str]]:
    """Every variable a settings class reads: name -> (class, field)."""
    return {
        (
            info.validation_alias
            if isinstance(info.validation_alias, str)
            else f"{cls.model_config['env_prefix']}{name}"
        ).upper(): (cls, name)
        for cls in SETTINGS
        for name, info in cls.model_fields.items()
    }


def unknown_variables(environ: dict[str, str] | None = None) -> list[str]:
    """SONRT_* variables in the environment that no settings class reads (a misspelt setting)."""
    import os

    known = variables()
    return sorted(
        k for k in (environ if environ is not None else os.environ) if k.startswith("SONRT_") and k not in known
    )


def settings_table() -> str:
    """The settings table (docs/settings.md): every variable, its default and what it does."""
    lines = ["| variable | default | what it sets |", "|---|---|---|"]
    for name, (cls, field) in variables().items():
        info = cls.model_fields[field]
        default = info.get_default(call_default_factory=True)
        if isinstance(default, list):
            default = ",".join(map(str, default))
        shown = "-" if default is None else f"`{str(default).replace(str(Path.home()), '~')}`"
        lines.append(f"| `{name}` | {shown} | {info.description or ''} |")
    return "\n".join(lines)
