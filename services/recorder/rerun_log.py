"""Our messages as rerun archetypes: one function per message kind, no bus, no state.

Every function takes the recording stream to write to and sets the `sim_time` timeline itself
before it logs (rerun keeps the current time per thread, and the recorder logs from several).
Entity paths are the constants below; the blueprint and the tests use the same names.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import cv2
import numpy as np
import pinocchio as pin
import rerun as rr

from schemas.arm import ArmState, CameraFrame, JointTrajectory
from schemas.calibration import BoardObservation
from schemas.config import CellConfig
from schemas.executive import JobEvent
from schemas.perception import Detections, SegmentationMasks, ShelfState
from services.recorder.robot_meshes import RobotMeshes
from sonrt import charuco
from sonrt.robot_model import ARM_JOINTS
from sonrt.transforms import from_pose

TIMELINE = "sim_time"

WORLD = "world"
ROBOT = "world/robot"
CAMERA = "world/camera"
IMAGE = "world/camera/image"  # the pinhole; the images and 2D overlays are its children
RGB = "world/camera/image/rgb"
DEPTH = "world/camera/image/depth"
DETECTIONS_2D = "world/camera/image/detections"
SEGMENTATION = "world/camera/image/segmentation"
SEGMENT_BOXES = "world/camera/image/segments"
BOARD_CORNERS = "world/camera/image/board_corners"
CALIBRATION = "world/calibration"  # the board as each view saw it, and each view's camera axes
CALIBRATION_BOARD = "world/calibration/board"
CALIBRATION_VIEWS = "world/calibration/views"
DETECTIONS_3D = "world/detections"
SHELF_STRUCTURE = "world/shelf/structure"
SHELF_SLOTS = "world/shelf/slots"
SHELF_PERCEIVED = "world/shelf/perceived"
PLANNED_PATH = "world/trajectory/planned"
EXECUTED_PATH = "world/trajectory/executed"
JOB_LOG = "log/job"
JOINT_PLOT = "plots/joint_positions"
GRIPPER_PLOT = "plots/gripper_width"
MOVES_PLOT = "plots/moves"

UNKNOWN_CLASS_RGB = (128, 128, 128)
MIN_SEGMENT_AREA_PX = 50  # smaller connected pieces of a class mask get no box


def at(rec: rr.RecordingStream, sim_time: float) -> None:
    rec.set_time(TIMELINE, duration=sim_time)


def class_rgb(cell: CellConfig, cls: str | None) -> tuple[int, int, int]:
    config = cell.classes.get(cls) if cls is not None else None
    if config is None:
        return UNKNOWN_CLASS_RGB
    return tuple(int(round(255 * c)) for c in config.rgba[:3])  # type: ignore[return-value]


def _quaternion(pose: pin.SE3) -> np.ndarray:
    return pin.Quaternion(pose.rotation).coeffs()  # x, y, z, w


def _transform(pose: pin.SE3) -> rr.Transform3D:
    return rr.Transform3D(translation=pose.translation, mat3x3=pose.rotation)


# --- once per recording -----------------------------------------------------------------------------


def log_scene(rec: rr.RecordingStream, cell: CellConfig, robot: RobotMeshes) -> None:
    """The static parts: axes, the robot's link geometry (posed later by `log_arm_state`), the shelf."""
    rec.log(WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for link in robot.links:
        path = f"{ROBOT}/{link.name}"
        if link.mesh is not None:
            rec.log(path, rr.Asset3D(path=link.mesh, albedo_factor=[0.85, 0.85, 0.88, 1.0]), static=True)
        else:
            box = rr.Boxes3D(half_sizes=[link.half_size], colors=[(60, 60, 60)], fill_mode="solid")
            rec.log(path, box, static=True)
    parts = cell.shelf.boxes()
    rec.log(
        SHELF_STRUCTURE,
        rr.Boxes3D(
            centers=[center for _, center, _ in parts],
            half_sizes=[half for _, _, half in parts],
            labels=[name for name, _, _ in parts],
            colors=[(150, 110, 70, 90)],
            fill_mode="solid",
            show_labels=False,
        ),
        static=True,
    )
    board = cell.calibration_board
    if board is not None:
        plate = charuco.plate_center(board)
        rec.log(
            CALIBRATION,
            rr.Boxes3D(
                centers=[plate.translation],
                half_sizes=[charuco.plate_half_size(board)],
                quaternions=[rr.Quaternion(xyzw=_quaternion(plate))],
                colors=[(235, 235, 235)],
                fill_mode="solid",
                labels=["calibration board"],
            ),
            static=True,
        )
    shelf = cell.shelf
    height = shelf.inner_height
    centers = [np.add(shelf.slot_floor(k), (0.0, 0.0, height / 2)) for k in range(shelf.num_slots)]
    rec.log(
        SHELF_SLOTS,
        rr.Boxes3D(
            centers=centers,
            half_sizes=[(shelf.slot_depth, shelf.slot_pitch / 2, height / 2)],
            labels=[f"slot {k}" for k in range(shelf.num_slots)],
            colors=[(200, 200, 200)],
        ),
        static=True,
    )
    rec.log(JOINT_PLOT, rr.SeriesLines(names=[name.removeprefix("panda_") for name in ARM_JOINTS]), static=True)
    rec.log(GRIPPER_PLOT, rr.SeriesLines(names=["gripper width [m]"]), static=True)
    rec.log(MOVES_PLOT, rr.SeriesLines(names=["moves done", "moves planned"]), static=True)


# --- per message --------------------------------------------------------------------------------------


def log_arm_states(rec: rr.RecordingStream, states: Sequence[ArmState]) -> None:
    """Joint positions and gripper width of a batch of 100 Hz states, sent as columns (one row per state):
    a tenth of the cost of logging them one by one."""
    if not states:
        return
    times = [rr.TimeColumn(TIMELINE, duration=[s.sim_time for s in states])]
    rec.send_columns(JOINT_PLOT, indexes=times, columns=rr.Scalars.columns(scalars=np.array([s.q for s in states])))
    widths = np.array([[s.gripper_width] for s in states])
    rec.send_columns(GRIPPER_PLOT, indexes=times, columns=rr.Scalars.columns(scalars=widths))


def log_robot_poses(
    rec: rr.RecordingStream, sim_times: Sequence[float], poses: Sequence[Sequence[tuple[str, pin.SE3]]]
) -> None:
    """The robot's geometry placed at several instants: `poses[i]` is `RobotMeshes.link_poses` at `sim_times[i]`."""
    if not poses:
        return
    times = [rr.TimeColumn(TIMELINE, duration=list(sim_times))]
    for i, (name, _) in enumerate(poses[0]):
        placements = [instant[i][1] for instant in poses]
        columns = rr.Transform3D.columns(  # quaternions: rerun converts 3x3 matrices one by one, in Python
            translation=np.array([p.translation for p in placements]),
            quaternion=np.array([_quaternion(p) for p in placements]),
        )
        rec.send_columns(f"{ROBOT}/{name}", indexes=times, columns=columns)


def log_camera_frame(rec: rr.RecordingStream, frame: CameraFrame, base_from_camera: pin.SE3) -> None:
    """The camera's pose and pinhole, its color image and, if captured, its depth in meters."""
    k = frame.intrinsics
    at(rec, frame.sim_time)
    rec.log(CAMERA, _transform(base_from_camera))
    rec.log(
        IMAGE,
        rr.Pinhole(
            focal_length=[k.fx, k.fy],
            principal_point=[k.cx, k.cy],
            width=k.width,
            height=k.height,
            camera_xyz=rr.ViewCoordinates.RDF,  # the optical frame: x right, y down, z forward
            image_plane_distance=0.15,
        ),
    )
    rgb = np.frombuffer(frame.rgb, np.uint8).reshape(k.height, k.width, 3)
    rec.log(RGB, rr.Image(rgb, color_model="RGB"))
    if frame.depth is not None:
        depth = np.frombuffer(frame.depth, np.float32).reshape(k.height, k.width)
        rec.log(DEPTH, rr.DepthImage(depth, meter=1.0, colormap="turbo"))


def log_detections(rec: rr.RecordingStream, detections: Detections, cell: CellConfig) -> None:
    """Each detection as a point on the image (radius from its blob area) and in the base frame."""
    found = detections.detections
    labels = [f"{d.cls} {d.confidence:.2f}" for d in found]
    colors = [class_rgb(cell, d.cls) for d in found]
    at(rec, detections.sim_time)
    rec.log(
        DETECTIONS_2D,
        rr.Points2D(
            [d.pixel for d in found],
            radii=[max(3.0, 0.25 * np.sqrt(d.area)) for d in found],
            labels=labels,
            colors=colors,
            show_labels=True,
        ),
    )
    rec.log(
        DETECTIONS_3D,
        rr.Points3D([d.position_base for d in found], radii=0.012, labels=labels, colors=colors, show_labels=True),
    )


def log_masks(rec: rr.RecordingStream, masks: SegmentationMasks, cell: CellConfig) -> None:
    """The label image as a segmentation layer over the camera image, and a labelled 2D box around
    each connected segment of a class."""
    labels = np.frombuffer(masks.labels, np.uint8).reshape(masks.height, masks.width)
    context = [(0, "none", (0, 0, 0, 0))] + [
        (i, cls, (*class_rgb(cell, cls), 255)) for i, cls in enumerate(masks.classes, start=1)
    ]
    mins, sizes, names = [], [], []
    for i, cls in enumerate(masks.classes, start=1):
        count, _, stats, _ = cv2.connectedComponentsWithStats((labels == i).astype(np.uint8), connectivity=8)
        for x, y, w, h, area in stats[1:count]:  # row 0 is the background
            if area >= MIN_SEGMENT_AREA_PX:
                mins.append((x, y))
                sizes.append((w, h))
                names.append(cls)
    at(rec, masks.sim_time)
    rec.log(SEGMENTATION, rr.SegmentationImage(labels, opacity=0.4), rr.AnnotationContext(context))
    rec.log(
        SEGMENT_BOXES,
        rr.Boxes2D(mins=mins, sizes=sizes, labels=names, colors=[class_rgb(cell, c) for c in names], show_labels=False),
    )


def log_board_observation(rec: rr.RecordingStream, observation: BoardObservation, base_from_camera: pin.SE3) -> None:
    """A calibration view: the board's corners on the image (labelled by id), the camera's axes where
    the view was taken, and the board where that view puts it (with the camera mount in force)."""
    at(rec, observation.sim_time)
    rec.log(
        BOARD_CORNERS,
        rr.Points2D(
            observation.corners_px, radii=2.5, colors=[(255, 0, 255)], labels=[str(i) for i in observation.corner_ids]
        ),
    )
    view = f"{CALIBRATION_VIEWS}/{observation.frame_id}"
    rec.log(view, _transform(base_from_camera), rr.TransformAxes3D(0.05), static=True)
    if observation.camera_from_board is not None:
        board = base_from_camera * from_pose(observation.camera_from_board)
        rec.log(CALIBRATION_BOARD, _transform(board), rr.TransformAxes3D(0.08))
    level = rr.TextLogLevel.INFO if observation.camera_from_board is not None else rr.TextLogLevel.WARN
    text = f"board view (frame {observation.frame_id}): {len(observation.corner_ids)} corners"
    text += (
        f", {observation.reprojection_px:.2f} px"
        if observation.camera_from_board is not None
        else f": {observation.problem}"
    )
    rec.log(JOB_LOG, rr.TextLog(text, level=level))


def log_shelf_state(rec: rr.RecordingStream, shelf: ShelfState, cell: CellConfig, sim_time: float) -> None:
    """The perceived shelf: a book-sized box in each slot perception saw occupied, in its class color."""
    config = cell.shelf
    occupied = [(k, token) for k, token in enumerate(shelf.slots) if token is not None and k < config.num_slots]
    centers, half_sizes = [], []
    for k, token in occupied:
        thickness, depth, height = cell.book_size(token)
        centers.append(np.add(config.slot_floor(k), (0.0, 0.0, height / 2)))
        half_sizes.append((depth / 2, thickness / 2, height / 2))
    at(rec, sim_time)
    rec.log(
        SHELF_PERCEIVED,
        rr.Boxes3D(
            centers=centers,
            half_sizes=half_sizes,
            labels=[token for _, token in occupied],
            colors=[class_rgb(cell, token) for _, token in occupied],
            fill_mode="solid",
        ),
    )
    rows = ", ".join(str(r) for r in shelf.rows_scanned) or "none"
    text = "perceived shelf: " + " ".join(t or "_" for t in shelf.slots) + f" (rows scanned: {rows})"
    problems = [f"{a.kind} at slot {a.slot}: {a.detail}" for a in shelf.anomalies]
    level = rr.TextLogLevel.INFO if shelf.ok else rr.TextLogLevel.WARN
    rec.log(JOB_LOG, rr.TextLog("; ".join([text, *problems]), level=level))


def log_planned_trajectory(
    rec: rr.RecordingStream, trajectory: JointTrajectory, hand_path: Iterable[Sequence[float]], sim_time: float
) -> None:
    """The hand's planned path (tool positions of the samples) as one line strip, at the time it was sent."""
    at(rec, sim_time)
    rec.log(PLANNED_PATH, rr.LineStrips3D([np.asarray(list(hand_path), float)], colors=[(40, 120, 255)], radii=0.003))
    rec.log(
        JOB_LOG,
        rr.TextLog(
            f"trajectory sent: {len(trajectory.samples)} samples, {trajectory.samples[-1].t:.2f} s",
            level=rr.TextLogLevel.DEBUG,
        ),
    )


def log_executed_path(rec: rr.RecordingStream, hand_path: Sequence[Sequence[float]], sim_time: float) -> None:
    """Where the hand has actually been since the last trajectory was sent."""
    at(rec, sim_time)
    rec.log(EXECUTED_PATH, rr.LineStrips3D([np.asarray(hand_path, float)], colors=[(255, 140, 0)], radii=0.004))


def describe_event(event: JobEvent) -> str:
    if event.kind == "move" and event.move is not None:
        m = event.move
        return (
            f"move {m.index + 1}/{event.moves_planned}: {m.item} slot {m.src} -> {m.dst}"
            f" ({m.grasp_attempts} grasp attempt(s), {m.robot_motion_s:.1f} s of motion)"
        )
    return f"{event.from_phase} -> {event.to_phase} [{event.state}]: {event.reason}"


def log_job_event(rec: rr.RecordingStream, event: JobEvent, sim_time: float) -> None:
    """A state machine transition or a finished move, as a text log line, and the move counts as plots."""
    if event.to_phase == "failed":
        level = rr.TextLogLevel.ERROR
    elif event.to_phase in ("paused", "cancelled") or event.kind == "calibration_drift":
        level = rr.TextLogLevel.WARN
    else:
        level = rr.TextLogLevel.INFO
    at(rec, sim_time)
    rec.log(JOB_LOG, rr.TextLog(describe_event(event), level=level))
    rec.log(MOVES_PLOT, rr.Scalars([event.moves_done, event.moves_planned]))


def log_arm_model_refused(rec: rr.RecordingStream, problem: str, sim_time: float) -> None:
    """Why the arm is not drawn: the model it serves is not the cell config's robot."""
    at(rec, sim_time)
    rec.log(JOB_LOG, rr.TextLog(f"the arm is not drawn: {problem}", level=rr.TextLogLevel.ERROR))
