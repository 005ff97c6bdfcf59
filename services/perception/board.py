"""Finding the ChArUco calibration board in a color image, and where it is in the camera frame.

Pure: a function of the image, the board config and the intrinsics. ArUco markers are found first,
the chessboard corners between them interpolated and refined to subpixel accuracy, and the board's
pose solved from the matched corners (planar PnP, then Levenberg-Marquardt on the reprojection).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import pinocchio as pin

from schemas.arm import CameraIntrinsics
from schemas.config import CalibrationBoardConfig
from sonrt.charuco import charuco_board

# Fewer corners than this, or corners all on one line of the board, give no trustworthy pose.
MIN_CORNERS = 8
# The corner refinement window: half a side [px]. Squares are 40-70 px at the calibration distances,
# so the window stays inside one square's corner neighbourhood.
SUBPIX_WINDOW = 5
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-3)


@dataclass(frozen=True)
class BoardDetection:
    ids: np.ndarray  # (N,) ChArUco corner ids
    corners: np.ndarray  # (N, 2) their subpixel positions [px]
    markers: int  # ArUco markers found
    camera_from_board: pin.SE3 | None  # None when the corners do not fix a pose
    reprojection_px: float | None  # RMS reprojection error of the pose [px]
    problem: str | None = None  # why there is no pose

    @property
    def usable(self) -> bool:
        return self.camera_from_board is not None


def camera_matrix(k: CameraIntrinsics) -> np.ndarray:
    return np.array([[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]])


def object_points(config: CalibrationBoardConfig, ids: np.ndarray) -> np.ndarray:
    """The board-frame positions (N, 3) of ChArUco corners by id."""
    return np.asarray(charuco_board(config).getChessboardCorners(), float)[np.asarray(ids, int)]


def _spans_a_plane(config: CalibrationBoardConfig, ids: np.ndarray) -> bool:
    """Corners on two rows and two columns at least: not all on one line."""
    columns = config.squares[0] - 1  # inner corners per row
    rows, cols = np.divmod(np.asarray(ids, int), columns)
    return len(set(rows.tolist())) >= 2 and len(set(cols.tolist())) >= 2


def detect_board(rgb: np.ndarray, config: CalibrationBoardConfig, intrinsics: CameraIntrinsics) -> BoardDetection:
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    detector = cv2.aruco.CharucoDetector(charuco_board(config))
    corners, ids, _marker_corners, marker_ids = detector.detectBoard(gray)
    markers = 0 if marker_ids is None else len(marker_ids)
    if ids is None or len(ids) == 0:
        empty = np.zeros((0,), int), np.zeros((0, 2))
        return BoardDetection(*empty, markers, None, None, f"no ChArUco corner found ({markers} markers)")
    corners = cv2.cornerSubPix(
        gray, corners.astype(np.float32), (SUBPIX_WINDOW, SUBPIX_WINDOW), (-1, -1), SUBPIX_CRITERIA
    )
    ids, corners = ids.ravel().astype(int), corners.reshape(-1, 2).astype(float)
    if len(ids) < MIN_CORNERS or not _spans_a_plane(config, ids):
        return BoardDetection(
            ids,
            corners,
            markers,
            None,
            None,
            f"{len(ids)} corners do not fix the board's pose (at least {MIN_CORNERS}, not on one line)",
        )
    pose, error = solve_board_pose(config, ids, corners, intrinsics)
    return BoardDetection(ids, corners, markers, pose, error)


def solve_board_pose(
    config: CalibrationBoardConfig, ids: np.ndarray, corners: np.ndarray, intrinsics: CameraIntrinsics
) -> tuple[pin.SE3, float]:
    """The board in the camera frame from matched corners, and the RMS reprojection error [px]."""
    objects = object_points(config, ids)
    k = camera_matrix(intrinsics)
    ok, rvec, tvec = cv2.solvePnP(objects, corners, k, None, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(objects, corners, k, None, flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(objects, corners, k, None, rvec, tvec)
    projected, _ = cv2.projectPoints(objects, rvec, tvec, k, None)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - corners) ** 2, axis=1))))
    return pin.SE3(cv2.Rodrigues(rvec)[0], tvec.ravel()), error
