"""Calibration messages to and from the pure board detector and hand-eye solver (no Zenoh here)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from schemas.arm import CameraFrame
from schemas.calibration import BoardObservation, CalibrationSolveReply, CalibrationSolveRequest, MethodReport
from schemas.config import CalibrationBoardConfig
from services.perception.board import camera_matrix, detect_board, object_points
from services.perception.handeye import CalibrationError, MethodResult, View, solve_hand_eye
from services.perception.pipeline import frame_arrays
from sonrt.camera import CameraPose
from sonrt.transforms import as_pose, from_pose


def observe_board(
    frame: CameraFrame, board: CalibrationBoardConfig, q: Sequence[float] | None = None
) -> BoardObservation:
    """The board in `frame`, seen from the joint state `q` (default: the frame's own)."""
    rgb, _ = frame_arrays(frame)
    found = detect_board(rgb, board, frame.intrinsics)
    return BoardObservation(
        frame_id=frame.frame_id,
        sim_time=frame.sim_time,
        q=list(frame.q if q is None else q),
        corner_ids=found.ids.tolist(),
        corners_px=[(float(u), float(v)) for u, v in found.corners],
        markers=found.markers,
        camera_from_board=as_pose(found.camera_from_board) if found.usable else None,
        reprojection_px=found.reprojection_px,
        problem=found.problem,
    )


def _report(result: MethodResult) -> MethodReport:
    if result.mount_from_camera is None:
        return MethodReport(name=result.name, error=result.error)
    return MethodReport(
        name=result.name,
        mount=as_pose(result.mount_from_camera),
        consistency_mm=result.spread.rms_mm,
        consistency_deg=result.spread.rms_deg,
    )


def solve_calibration(
    request: CalibrationSolveRequest,
    camera_pose: CameraPose,
    mount_frame: str,
    board: CalibrationBoardConfig,
    intrinsics,
) -> CalibrationSolveReply:
    """The mount from the observations that saw the board; CalibrationError when they cannot give one."""
    seen = [o for o in request.observations if o.camera_from_board is not None]
    views = [
        View(
            base_from_mount=camera_pose.base_from_mount(o.q),
            camera_from_board=from_pose(o.camera_from_board),
            object_points=object_points(board, np.array(o.corner_ids)),
            image_points=np.array(o.corners_px, float),
        )
        for o in seen
    ]
    width, height = board.size
    if not views:
        raise CalibrationError(f"the board's pose was found in none of the {len(request.observations)} views")
    result = solve_hand_eye(views, camera_matrix(intrinsics), np.array([width / 2, height / 2, 0.0]), request.refine)
    index = [i for i, o in enumerate(request.observations) if o.camera_from_board is not None]
    return CalibrationSolveReply(
        mount_frame=mount_frame,
        mount=as_pose(result.mount_from_camera),
        method=result.method,
        views_used=len(result.views_used),
        views_total=len(request.observations),
        views_rejected=[index[i] for i in result.views_rejected],
        views_without_board=len(request.observations) - len(seen),
        reprojection_px=result.reprojection_px,
        consistency_mm=result.spread.rms_mm,
        consistency_deg=result.spread.rms_deg,
        consistency_max_mm=result.spread.max_mm,
        consistency_max_deg=result.spread.max_deg,
        board_in_base=as_pose(result.base_from_board),
        methods=[_report(m) for m in result.methods],
    )
