"""Scanning the simulated cell and scoring the result against its truth.

Shared by the render tests and `bench/perception.py`. Sim-only: it drives `Simulator` directly and
reads its truth, so no service imports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.arm import CaptureRequest
from schemas.config import CellConfig
from schemas.perception import Detection, ShelfState
from schemas.sim import BookTruth, SimTruth
from services.motion.primitives import Planner
from services.motion.trajectory import Limits, joint_motion
from services.perception.pipeline import Perception
from services.perception.slots import ShelfTracker
from services.sim_arm.simulator import Simulator

MATCH_RADIUS = 0.1  # m: a detection this close to a book of its class is that book's


@dataclass(frozen=True)
class View:
    row: int
    q: list[float]  # the joint state the frame was captured at
    detections: list[Detection]


def move_to(sim: Simulator, q, speed_factor: float = 1.0) -> None:
    """A time-optimal joint motion from where the arm is to `q`."""
    motion = joint_motion([np.array(sim.arm_state().q), np.array(q)], Limits.official(speed_factor))
    reply = sim.execute(motion.to_message())
    if not reply.ok:
        raise RuntimeError(f"move to {q} failed: {reply.error}")


def view_poses(cell: CellConfig) -> list[np.ndarray]:
    """One view pose per row: the cell config's, or motion's derived ones."""
    return Planner(cell).view_poses


def scan_shelf(sim: Simulator, perception: Perception) -> tuple[ShelfState, list[View]]:
    """Every row, as the executive scans them: to each row's view pose, capture, update that row."""
    cell = perception.cell
    tracker = ShelfTracker(cell)
    views = []
    for row, pose in enumerate(view_poses(cell)):
        move_to(sim, pose)
        frame = sim.capture(CaptureRequest())
        result, scan = perception.process(frame, rows=[row])
        tracker.update(scan, frame.frame_id)
        views.append(View(row=row, q=frame.q, detections=result.detections))
    return tracker.state(), views


def localization_errors(
    perception: Perception, views: list[View], truth: SimTruth
) -> list[tuple[BookTruth, View, np.ndarray]]:
    """For each book standing in a scanned row: (its truth, the view, detected minus true center [m])."""
    shelf = perception.cell.shelf
    errors = []
    for view in views:
        for book in truth.books:
            if book.slot is None or shelf.slot_row_col(book.slot)[0] != view.row:
                continue
            near = [
                d
                for d in view.detections
                if d.cls == book.color and np.linalg.norm(np.subtract(d.position_base, book.position)) < MATCH_RADIUS
            ]
            if len(near) != 1:
                raise AssertionError(f"{book.id} in slot {book.slot}: {len(near)} detections near it")
            errors.append((book, view, np.subtract(near[0].position_base, book.position)))
    return errors
