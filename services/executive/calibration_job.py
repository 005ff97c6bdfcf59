"""Calibrating the camera mount against the board, on its own (a calibration job) or when a sort's scan
raises a drift alarm: the arm looks at the board from motion's views, perception solves the hand-eye
calibration, and, unless a dry run or the views disagree too much, the keeper puts it in force."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from schemas.calibration import BoardObservation, CameraCalibration
from schemas.config import BookConfig
from schemas.executive import JobKind, JobRecord
from schemas.settings import Policy
from services.executive.cell import Cell, MountKeeper, Obstacle
from services.executive.checks import width_problem
from services.executive.job import Job, JobFailed
from services.executive.machine import JobMachine


class Calibrating:
    """The calibration procedure, for a job (a mixin of `Job`: what it uses of the job is declared here)."""

    cell: Cell
    policy: Policy
    keeper: MountKeeper | None
    machine: JobMachine
    record: JobRecord
    all_thicknesses: tuple[float, ...]
    _clock: Callable[[], float]
    _attempt: Callable[..., Any]  # Job._attempt(phase, action): the action, with pauses and cancellation
    _obstacles: Callable[..., list[Obstacle]]  # Job._obstacles(): what the motions keep clear of

    def _calibrate(self, views: int, dry_run: bool, reason: str) -> CameraCalibration:
        """Look at the board from `views` planned views, solve the hand-eye calibration and, unless
        `dry_run` or the views disagree too much, put it in force. The hand must be empty."""
        if self.keeper is None:
            raise JobFailed("this executive cannot store a calibration")
        phase = "calibrating"
        self.machine.go(phase, reason)
        if (
            width_problem(
                self._attempt(phase, self.cell.gripper_width), self.all_thicknesses, self.policy.width_tolerance_m
            )
            is None
        ):
            raise JobFailed("the gripper holds a book: the calibration views need an empty hand")
        observations = self._board_views(phase, views)
        solved = self._attempt(phase, lambda: self.cell.solve_calibration(observations))
        calibration = CameraCalibration(
            cell=self.keeper.cell_id,
            created_at=self._clock(),
            mount_frame=solved.mount_frame,
            mount=solved.mount,
            method=solved.method,
            views_used=solved.views_used,
            views_total=solved.views_total,
            reprojection_px=solved.reprojection_px,
            consistency_mm=solved.consistency_mm,
            consistency_deg=solved.consistency_deg,
            job_id=self.record.job_id,
            previous_mount=self.keeper.mount(),
            methods=solved.methods,
        )
        self.record.calibration = calibration
        figures = (
            f"{solved.method} on {solved.views_used} of {solved.views_total} views: mount xyz "
            f"{[round(v, 4) for v in solved.mount.xyz]} m, rpy {[round(v, 4) for v in solved.mount.rpy]} rad; "
            f"board positions agree to {solved.consistency_mm:.2f} mm / {solved.consistency_deg:.3f} deg RMS, "
            f"reprojection {solved.reprojection_px:.2f} px"
        )
        too_loose = (
            solved.consistency_mm > self.policy.max_board_spread_mm
            or solved.consistency_deg > self.policy.max_board_spread_deg
        )
        self.record.calibration_applied = not (too_loose or dry_run)
        if too_loose:
            self.machine.note(f"calibration not applied: {figures}", "calibration", calibration=calibration)
            raise JobFailed(
                f"the calibration's views disagree ({solved.consistency_mm:.2f} mm / {solved.consistency_deg:.3f} deg RMS, at "
                f"most {self.policy.max_board_spread_mm:g} mm / {self.policy.max_board_spread_deg:g} deg): not applied"
            )
        if not dry_run:
            self.keeper.apply(calibration, f"job {self.record.job_id}: {reason}")
        self.machine.note(
            f"calibration {'measured (dry run, not applied)' if dry_run else 'in force'}: {figures}",
            "calibration",
            calibration=calibration,
        )
        return calibration

    def _board_views(self, phase: str, views: int) -> list[BoardObservation]:
        """Look at the board from `views` planned views (one out of reach is skipped); fails the job when
        too few of them found the board's pose."""
        planned = self._attempt(phase, lambda: self.cell.calibration_views(views))
        observations: list[BoardObservation] = []
        for i, view in enumerate(planned, 1):
            try:
                self.record.robot_motion_s += self._attempt(phase, lambda: self.cell.move_to(view.q, self._obstacles()))
            except JobFailed as failed:  # one view out of reach leaves the others
                self.machine.note(f"view {i}/{len(planned)} ({view.label}) skipped: {failed}")
                continue
            seen = self._attempt(phase, self.cell.observe_board)
            self._captured(seen.capture_s)
            observations.append(seen)
            what = (
                f"{len(seen.corner_ids)} corners, {seen.reprojection_px:.2f} px"
                if seen.camera_from_board
                else seen.problem
            )
            self.machine.note(f"view {i}/{len(planned)} ({view.label}): {what}")
        usable = sum(o.camera_from_board is not None for o in observations)
        if usable < self.policy.min_board_views:
            raise JobFailed(
                f"the board's pose was found in {usable} of {len(planned)} views (at least {self.policy.min_board_views} "
                "needed); the calibration in force is kept"
            )
        return observations


class CalibrationJob(Calibrating, Job):
    """Calibrate the camera mount against the board, then bring the arm home."""

    kind: JobKind = "calibrate"

    def __init__(
        self, job_id: str, cell: Cell, books: Sequence[BookConfig], views: int, dry_run: bool = False, **options
    ):
        super().__init__(job_id, cell, books, **options)
        self.views, self.dry_run = views, dry_run

    def _procedure(self) -> str:
        calibration = self._calibrate(
            self.views, self.dry_run, f"calibrating the camera mount from {self.views} board views"
        )
        self._motion("calibrating", "", lambda: self.cell.home(self._obstacles()))
        verb = "measured (dry run)" if self.dry_run else "in force"
        return f"calibration {verb}: {calibration.method}, {calibration.consistency_mm:.2f} mm / {calibration.consistency_deg:.3f} deg RMS"
