"""Hand-eye calibration of an eye-in-hand camera: AX = XB, without knowing where the board is.

Per view i the arm's forward kinematics give the mount frame in the base (A_i = base_from_mount) and
the board's corners give the board in the camera (B_i = camera_from_board). The unknowns are the
camera in the mount frame (X = mount_from_camera) and the board in the base (Y), constant over views:
Y = A_i X B_i. Every solver OpenCV offers is run; each is judged by how well the board poses it
predicts from the views agree (their spread), outlier views are dropped, and the best one starts a
joint refinement of X and Y on the reprojection error of every corner in every view.

Pure: arrays and SE3 in, a result out.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
import pinocchio as pin
from scipy.optimize import least_squares

from sonrt.transforms import rotation_angle

# cv2.calibrateHandEye (AX = XB) and cv2.calibrateRobotWorldHandEye (AX = ZB, X and Z together).
HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
MIN_VIEWS = 6
# A view is an outlier when the board it predicts is this many robust deviations (MAD) from the
# median, and further than the floor (below the floor every view agrees to within detection noise).
OUTLIER_MADS = 4.0
OUTLIER_FLOOR_MM = 1.5
OUTLIER_FLOOR_DEG = 0.15
ROBUST_SCALE_PX = 1.0  # residuals beyond this count linearly in the refinement (Huber)


class CalibrationError(ValueError):
    """The views cannot give a calibration (too few, or every solver failed)."""


@dataclass(frozen=True)
class View:
    base_from_mount: pin.SE3  # forward kinematics at the frame's joint state
    camera_from_board: pin.SE3  # from the view's own corners (PnP)
    object_points: np.ndarray  # (N, 3) board-frame corners seen
    image_points: np.ndarray  # (N, 2) where they were seen [px]


@dataclass(frozen=True)
class Spread:
    """How far the board poses predicted by the views lie from their mean: RMS and worst."""

    rms_mm: float
    max_mm: float
    rms_deg: float
    max_deg: float
    per_view_mm: tuple[float, ...] = ()
    per_view_deg: tuple[float, ...] = ()

    def score(self) -> float:
        """One number to rank solvers: millimetres and tenths of a degree weigh the same."""
        return self.rms_mm + 10.0 * self.rms_deg


@dataclass(frozen=True)
class MethodResult:
    name: str
    mount_from_camera: pin.SE3 | None
    spread: Spread | None
    error: str | None = None


@dataclass(frozen=True)
class HandEyeResult:
    mount_from_camera: pin.SE3
    base_from_board: pin.SE3
    method: str  # the solver the refinement started from, "+refined" when it ran
    views_used: tuple[int, ...]
    views_rejected: tuple[int, ...]
    reprojection_px: float  # RMS over every corner of the used views, with X and Y as estimated
    spread: Spread  # of the used views' board predictions, with the final X
    methods: list[MethodResult] = field(default_factory=list)  # each solver on the used views


def board_predictions(views: list[View], mount_from_camera: pin.SE3) -> list[pin.SE3]:
    return [v.base_from_mount * mount_from_camera * v.camera_from_board for v in views]


def mean_pose(poses: list[pin.SE3]) -> pin.SE3:
    """Translation mean, and the rotation nearest the mean of the rotation matrices (chordal mean)."""
    u, _, vt = np.linalg.svd(sum(p.rotation for p in poses))
    rotation = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    return pin.SE3(rotation, np.mean([p.translation for p in poses], axis=0))


def spread(poses: list[pin.SE3], point: np.ndarray) -> Spread:
    """Spread of `point` (in the board frame, its center say) and of the rotations, over `poses`."""
    mean = mean_pose(poses)
    center = mean.act(point)
    mm = np.array([np.linalg.norm(p.act(point) - center) for p in poses]) * 1e3
    deg = np.degrees([rotation_angle(mean.rotation, p.rotation) for p in poses])
    return Spread(
        float(np.sqrt(np.mean(mm**2))),
        float(mm.max()),
        float(np.sqrt(np.mean(deg**2))),
        float(deg.max()),
        tuple(mm.tolist()),
        tuple(deg.tolist()),
    )


def _hand_eye(views: list[View], name: str) -> pin.SE3:
    if name in HAND_EYE_METHODS:
        rotation, translation = cv2.calibrateHandEye(
            [v.base_from_mount.rotation for v in views],
            [v.base_from_mount.translation for v in views],
            [v.camera_from_board.rotation for v in views],
            [v.camera_from_board.translation for v in views],
            method=HAND_EYE_METHODS[name],
        )
        return pin.SE3(rotation, translation.ravel())
    inverse = [v.base_from_mount.inverse() for v in views]
    _, _, rotation, translation = cv2.calibrateRobotWorldHandEye(
        [v.camera_from_board.rotation for v in views],
        [v.camera_from_board.translation.reshape(3, 1) for v in views],
        [m.rotation for m in inverse],
        [m.translation.reshape(3, 1) for m in inverse],
        method=ROBOT_WORLD_METHODS[name],
    )
    return pin.SE3(rotation, translation.ravel()).inverse()  # it gives the mount in the camera


def run_methods(views: list[View], board_point: np.ndarray) -> list[MethodResult]:
    results = []
    for name in [*HAND_EYE_METHODS, *ROBOT_WORLD_METHODS]:
        try:
            x = _hand_eye(views, name)
            if not (np.all(np.isfinite(x.translation)) and np.all(np.isfinite(x.rotation))):
                raise CalibrationError("the solver returned non-finite values")
            results.append(MethodResult(name, x, spread(board_predictions(views, x), board_point)))
        except (cv2.error, CalibrationError, np.linalg.LinAlgError) as exc:
            results.append(MethodResult(name, None, None, f"{type(exc).__name__}: {exc}".splitlines()[0]))
    return results


def _best(results: list[MethodResult]) -> MethodResult:
    solved = [r for r in results if r.mount_from_camera is not None]
    if not solved:
        raise CalibrationError("every hand-eye solver failed: " + "; ".join(f"{r.name}: {r.error}" for r in results))
    return min(solved, key=lambda r: r.spread.score())


def _outliers(s: Spread) -> list[int]:
    """Indices of views whose board prediction is far from the others'."""
    out = set()
    for values, floor in ((np.array(s.per_view_mm), OUTLIER_FLOOR_MM), (np.array(s.per_view_deg), OUTLIER_FLOOR_DEG)):
        median = float(np.median(values))
        mad = float(np.median(np.abs(values - median))) * 1.4826
        limit = max(median + OUTLIER_MADS * mad, floor)
        out |= {i for i, value in enumerate(values) if value > limit}
    return sorted(out)


def _project(camera_from_points: np.ndarray, k: np.ndarray) -> np.ndarray:
    return (camera_from_points[:, :2] / camera_from_points[:, 2:3]) * [k[0, 0], k[1, 1]] + [k[0, 2], k[1, 2]]


def _residuals(views: list[View], k: np.ndarray, x: pin.SE3, y: pin.SE3) -> np.ndarray:
    out = []
    for v in views:
        camera_from_board = (v.base_from_mount * x).inverse() * y
        points = v.object_points @ camera_from_board.rotation.T + camera_from_board.translation
        out.append((_project(points, k) - v.image_points).ravel())
    return np.concatenate(out)


def refine(views: list[View], k: np.ndarray, x0: pin.SE3, y0: pin.SE3) -> tuple[pin.SE3, pin.SE3]:
    """X and Y that minimise the reprojection error of every corner of every view together."""

    def unpack(p: np.ndarray) -> tuple[pin.SE3, pin.SE3]:
        return x0 * pin.exp6(p[:6]), y0 * pin.exp6(p[6:])

    fit = least_squares(
        lambda p: _residuals(views, k, *unpack(p)), np.zeros(12), loss="huber", f_scale=ROBUST_SCALE_PX, x_scale=1e-3
    )
    return unpack(fit.x)


def rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(residuals.reshape(-1, 2) ** 2) * 2))


def solve_hand_eye(
    views: list[View], k: np.ndarray, board_point: np.ndarray, refine_jointly: bool = True
) -> HandEyeResult:
    """The camera in the mount frame from `views`; `board_point` (the board's center, in its frame)
    is where the spread of the predicted board poses is measured."""
    if len(views) < MIN_VIEWS:
        raise CalibrationError(f"{len(views)} views with the board in sight; at least {MIN_VIEWS} are needed")
    used = list(range(len(views)))
    while True:  # drop the views the best solver cannot reconcile, then solve again on the rest
        chosen = [views[i] for i in used]
        results = run_methods(chosen, board_point)
        best = _best(results)
        bad = _outliers(best.spread)
        if not bad or len(used) - len(bad) < MIN_VIEWS:
            break
        used = [i for j, i in enumerate(used) if j not in bad]
    x, method = best.mount_from_camera, best.name
    y = mean_pose(board_predictions(chosen, x))
    if refine_jointly:
        x, y = refine(chosen, k, x, y)
        method += "+refined"
    return HandEyeResult(
        mount_from_camera=x,
        base_from_board=y,
        method=method,
        views_used=tuple(used),
        views_rejected=tuple(i for i in range(len(views)) if i not in used),
        reprojection_px=rms(_residuals(chosen, k, x, y)),
        spread=spread(board_predictions(chosen, x), board_point),
        methods=results,
    )
