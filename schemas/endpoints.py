"""The cell's bus interface, declared once: every endpoint's key, kind, models, timeout, error kinds, the role that
serves (or publishes) it and the roles that ask it (or subscribe). Keys are named by role, `sonrt/<cell>/<role>/<name>`:
a real arm driver fills `arm`, a real camera driver `camera`, and in simulation sim_arm fills arm, camera and `sim`
(which process fills a role is the launcher's business). Everything else derives from this table: `schemas.keys.Keys`,
the router's access rights (`schemas.access`), the typed `serve`/`ask`/`publisher`/`subscribe` of
`sonrt.bus.ServiceNode`, and docs/endpoints.md (`sonrt endpoints`, checked by tests/schemas/test_endpoints.py).
"""

from __future__ import annotations

from schemas.arm import (
    ArmModel,
    ArmModelQuery,
    ArmState,
    CameraFrame,
    CameraInfo,
    CameraInfoQuery,
    CaptureRequest,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    GripperReply,
    JointTrajectory,
)
from schemas.calibration import (
    BoardObservation,
    BoardRequest,
    CalibrationChanged,
    CalibrationQuery,
    CalibrationSolveReply,
    CalibrationSolveRequest,
    CalibrationViewsReply,
    CalibrationViewsRequest,
)
from schemas.common import StopReply, StopRequest
from schemas.executive import JobAccepted, JobEvent, JobList, JobRecord, SortRequest
from schemas.fleet import (
    CellStatus,
    JobRef,
    JobsQuery,
    RecordingChunk,
    RecordingRequest,
    ServiceStats,
    StatsQuery,
    StatusQuery,
)
from schemas.interface import (
    FLEET_SCOPE,
    POOL_SCOPE,
    Query,
    Role,
    Token,
    Topic,
    markdown_table,
)
from schemas.motion import MotionExecuteReply, MotionPlanReply, MotionRequest
from schemas.perception import (
    Detections,
    RowFrameReply,
    RowFrameRequest,
    ScanRequest,
    SegmentationMasks,
    ShelfQuery,
    ShelfState,
)
from schemas.sim import FaultReply, LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from schemas.sorter import PlanReply, PlanRequest

A, C, P, S, M, E, R = Role.ARM, Role.CAMERA, Role.PERCEPTION, Role.SORTER, Role.MOTION, Role.EXECUTIVE, Role.RECORDER

# arm: what any arm driver offers (docs/arm-contract.md)
arm_state = Topic(
    "arm_state",
    "state",
    A,
    # perception matches each frame to the states around its stamp; a real camera's driver: docs/hardware.md
    (M, E, R, C, P),
    ArmState,
    "joint state and gripper width, >= 50 Hz",
)
arm_execute = Query(
    "arm_execute",
    "execute",
    A,
    (M,),  # only motion moves the arm
    JointTrajectory,
    ExecuteReply,
    120.0,  # motion asks with 2x the trajectory's duration plus a margin
    "follow time-stamped joint samples; the reply says how it went (stopped, contacts, tracking error)",
    ("busy", "blocked", "unavailable"),  # unavailable: a driver whose robot is not connected
)
arm_stop = Query(
    "arm_stop",
    "stop",
    A,
    (M,),
    StopRequest,
    StopReply,
    2.0,
    "stop the trajectory in flight where the arm is (as libfranka's stop); answered at once",
)
arm_model = Query(
    "arm_model",
    "model",
    A,
    (M, R),  # each checks it against the cell config's robot, and refuses another
    ArmModelQuery,
    ArmModel,
    5.0,
    "the robot's URDF: a real arm's as its robot gave it at connect, a simulator's the one it simulates",
    ("unavailable",),  # a driver whose robot is not connected
)
gripper_move = Query(
    "gripper_move",
    "gripper/move",
    A,
    (M, E),  # the executive opens the hand itself after a failed place
    GripperMove,
    GripperReply,
    20.0,
    "move the fingers to a width",
    ("blocked", "unavailable"),
)
gripper_grasp = Query(
    "gripper_grasp",
    "gripper/grasp",
    A,
    (M,),
    GripperGrasp,
    GripperReply,
    20.0,
    "close on an object with a force, as the Franka hand's grasp",
    ("blocked", "unavailable"),
)
# camera: what any RGB-D camera driver offers (docs/camera-contract.md)
camera_capture = Query(
    "camera_capture",
    "capture",
    C,
    (P,),
    CaptureRequest,
    CameraFrame,
    5.0,
    "one RGB-D frame, depth aligned to colour in metres",
    ("unavailable",),  # a real camera unplugged, or no arm state yet to stamp the frame with
)
camera_frames = Topic(
    "camera_frames", "frames", C, (R,), CameraFrame, "every captured frame, as a driver streams it", lossless=True
)
camera_info = Query(
    "camera_info",
    "info",
    C,
    (P, M),  # motion: the calibration views are planned for the camera's own intrinsics
    CameraInfoQuery,
    CameraInfo,
    5.0,
    "the device's intrinsics and depth scale, from the device rather than the cell's config",
    ("unavailable",),
)
# sim: the simulator's own interface (tests, evaluation, the operator; no robot service)
sim_reset = Query("sim_reset", "reset", Role.SIM, (), SimReset, LayoutReply, 30.0, "a new layout of books")
sim_truth = Query("sim_truth", "truth", Role.SIM, (), SimTruthRequest, SimTruth, 10.0, "where every book really is")
sim_disturb = Query(
    "sim_disturb",
    "disturb",
    Role.SIM,
    (),
    SimDisturb,
    LayoutReply,
    10.0,
    "a person moves, returns, knocks over or adds a book",
    ("blocked",),
)
sim_fault = Query("sim_fault", "fault", Role.SIM, (), SimFault, FaultReply, 10.0, "inject a fault (slip, drop, noise)")
# perception
perception_detections = Topic(
    "perception_detections", "detections", P, (R,), Detections, "the books found in each frame", lossless=True
)
perception_masks = Topic(
    "perception_masks", "masks", P, (R,), SegmentationMasks, "segmentation masks per frame", lossless=True
)
perception_board_observations = Topic(
    "perception_board_observations",
    "board_observations",
    P,
    (R,),
    BoardObservation,
    "every calibration board observation",
    lossless=True,
)
perception_scan = Query(
    "perception_scan",
    "scan",
    P,
    (E,),
    ScanRequest,
    ShelfState,
    20.0,  # a capture renders a frame (tens of ms) plus the pipeline
    "capture the rows asked and read the shelf: slots, poses, anomalies",
    ("bad_frame", "unavailable"),
)
perception_shelf = Query(
    "perception_shelf",
    "shelf",
    P,
    (R,),
    ShelfQuery,
    ShelfState,
    2.0,
    "the shelf as last read, without a capture",
    ("unavailable",),
)
perception_board = Query(
    "perception_board",
    "board",
    P,
    (E,),
    BoardRequest,
    BoardObservation,
    10.0,  # a capture and the board's detection
    "capture a frame and find the calibration board in it",
    ("bad_frame", "unavailable"),
)
perception_calibration_solve = Query(
    "perception_calibration_solve",
    "calibration/solve",
    P,
    (E,),
    CalibrationSolveRequest,
    CalibrationSolveReply,
    60.0,  # every hand-eye solver and the joint refinement
    "hand-eye calibration from board observations",
    ("calibration_failed",),
)
perception_frame = Query(
    "perception_frame",
    "frame",
    P,
    (E,),  # the operator console's camera images
    RowFrameRequest,
    RowFrameReply,
    5.0,
    "the latest frame of one shelf row with its detections drawn on it",
    ("unavailable",),
)
# sorter
sorter_plan = Query(
    "sorter_plan", "plan", S, (E,), PlanRequest, PlanReply, 10.0, "the fewest moves from a shelf to a target"
)
# motion
_MOTION_ERRORS = ("unreachable", "collision", "arm_stopped", "arm_unreachable", "arm_error", "blocked", "unavailable")
motion_plan = Query(
    "motion_plan",
    "plan",
    M,
    (),
    MotionRequest,
    MotionPlanReply,
    60.0,
    "plan a primitive (IK, collision checks, trajectories) without running it",
    ("unreachable", "collision", "unavailable"),
)
motion_execute = Query(
    "motion_execute",
    "execute",
    M,
    (E,),  # only the executive asks motion to move
    MotionRequest,
    MotionExecuteReply,
    120.0,  # a primitive runs in sim time, paced by the wall clock in a demo
    "plan a primitive and run it on the arm, step by step (a pick may name the place after it, planned while it runs)",
    _MOTION_ERRORS,
)
motion_stop = Query(
    "motion_stop",
    "stop",
    M,
    (E,),
    StopRequest,
    StopReply,
    2.0,
    "stop the primitive in flight: no further step starts and the arm's trajectory is stopped",
)
motion_calibration_views = Query(
    "motion_calibration_views",
    "calibration_views",
    M,
    (E,),
    CalibrationViewsRequest,
    CalibrationViewsReply,
    60.0,  # IK and collision checks for up to 54 candidate views
    "reachable, collision-free views of the calibration board",
    ("unreachable", "arm_error", "unavailable"),  # arm_error: the arm's model is not the config's robot
)
motion_trajectories = Topic(
    "motion_trajectories",
    "trajectories",
    M,
    (R,),
    JointTrajectory,
    "every trajectory motion sends to the arm",
    lossless=True,
)
# executive
executive_events = Topic(
    "executive_events", "events", E, (R, Role.FLEET_API), JobEvent, "every job's transitions and moves"
)
calibration_changes = Topic(
    "calibration_changes",
    "calibration",
    E,
    (P, M),
    CalibrationChanged,
    "a new camera mount in force",
    lossless=True,
)
calibration_in_force = Query(
    "calibration_in_force",
    "calibration_in_force",
    E,
    (P, M, R),
    CalibrationQuery,
    CalibrationChanged,
    3.0,
    "the camera mount in force now, for a service that starts after the announcement",
)
executive_status = Query(
    "executive_status",
    "status",
    E,
    (Role.FLEET_API,),
    StatusQuery,
    CellStatus,
    1.0,
    "the cell's status as its executive sees it",
)
executive_sort = Query(
    "executive_sort",
    "sort",
    E,
    (Role.FLEET_API,),
    SortRequest,
    JobAccepted,
    15.0,  # a sort request checks the target with the sorter first
    "start a sort job, as POST /sort of the cell's REST API",
    ("invalid_target", "busy", "unavailable"),
)
executive_jobs = Query(
    "executive_jobs", "jobs", E, (Role.FLEET_API,), JobsQuery, JobList, 3.0, "the cell's jobs, newest first"
)
executive_cancel = Query(
    "executive_cancel",
    "cancel",
    E,
    (Role.FLEET_API,),
    JobRef,
    JobRecord,
    15.0,
    "cancel a job of the cell",
    ("not_found", "already_finished"),
)
# recorder
recorder_recording = Query(
    "recorder_recording",
    "recording",
    R,
    (E,),  # GET /jobs/{id}/recording
    RecordingRequest,
    RecordingChunk,
    10.0,
    "a job's recording, in chunks: no folder shared across hosts",
    ("not_found", "in_progress"),
)
# the fleet's own keys
service_stats = Query(
    "service_stats",
    "stats",
    S,  # each shared role serves its own: the key's {role} is filled by the server
    (),
    StatsQuery,
    ServiceStats,
    2.0,
    "a shared service's load figures, per pool member",
    scope=POOL_SCOPE,
)
alive = Token("alive", "sonrt/{cell}/{role}/alive", "declared by each role's process while it runs")
fleet_api_alive = Token("fleet_api_alive", f"sonrt/{FLEET_SCOPE}/api/alive", "the fleet API's liveliness token")

del A, C, P, S, M, E, R

QUERIES: dict[str, Query] = {q.name: q for q in list(globals().values()) if isinstance(q, Query)}
TOPICS: dict[str, Topic] = {t.name: t for t in list(globals().values()) if isinstance(t, Topic)}
TOKENS: dict[str, Token] = {t.name: t for t in (alive, fleet_api_alive)}
ENDPOINTS: dict[str, Query | Topic | Token] = {**QUERIES, **TOPICS, **TOKENS}


def endpoints_table() -> str:
    """docs/endpoints.md's table (`sonrt endpoints`): every endpoint, as this module declares it."""
    return markdown_table(QUERIES.values(), TOPICS.values(), TOKENS.values())
