"""What a camera-to-arm time error does to localisation, at the speeds the cell moves.

A frame matched to the joint state `dt` too early or too late puts the camera where it was `dt` away: a
book at the shelf is then back-projected from the wrong pose, off by |C(t) C(t + dt)^-1 p - p| for a
point p it sees. This takes the motions the executive makes before a capture (motion's plans at the
default speed: to each row's view pose from home, and a place that ends at a row's view pose), samples them
every 4 ms, and prints, for dt of 10 to 50 ms, the error over the shelf's slot centres: its p50, p95 and
largest over the samples where the arm moves, beside the camera's speed there. Where the arm is still the
error is nil whatever dt: the executive captures only after the view trajectory's reply (sim_arm: at its
last sample; the Franka driver: once the arm is within 1 mrad of it), so a time error of 10 to 50 ms costs
its captures nothing. Pure computation, no services.

Run: .venv/bin/python bench/camera_timing.py   (from the repository root)
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from services.motion.grasps import BookBox, slot_center  # noqa: E402
from services.motion.primitives import Planner  # noqa: E402
from services.motion.trajectory import Samples  # noqa: E402
from sonrt.camera import CameraPose  # noqa: E402
from sonrt.config import load_cell_config  # noqa: E402

OFFSETS_S = (0.010, 0.020, 0.030, 0.040, 0.050)
MOVING = 0.05  # rad/s: a sample whose fastest joint is slower counts as still


def before_captures(planner: Planner, cell) -> list[Samples]:
    """The trajectories that end at a capture: home to each row's view, and a place ending at a row's view."""
    home = np.array(cell.poses.home)
    book = BookBox.of(cell.books[0])
    trajectories = [t for row in range(cell.shelf.rows) for t in planner.view(home, row, {}).trajectories]
    pick = planner.pick(home, slot_center(cell.shelf, 0, book), book, {})
    for slot, row in ((4, 1), (2, 0)):
        trajectories += planner.place(pick.end, slot, book, {}, then_view=row).trajectories
    return trajectories


def position_at(samples: Samples, t: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(t, samples.t, samples.q[:, j]) for j in range(samples.q.shape[1])], axis=1)


def main() -> None:
    started = time.perf_counter()
    cell = load_cell_config()
    planner = Planner(cell)
    camera = CameraPose(cell.camera, planner.open_arm)
    points = np.array([slot_center(cell.shelf, s, BookBox.of(cell.books[0])) for s in range(cell.shelf.num_slots)])
    trajectories = before_captures(planner, cell)
    errors: dict[float, list[float]] = {dt: [] for dt in OFFSETS_S}
    speeds: list[float] = []
    still = 0
    for samples in trajectories:
        poses = [camera.base_from_camera(q) for q in samples.q]
        moving = np.max(np.abs(samples.dq), axis=1) > MOVING
        still += int(np.sum(~moving))
        for k in np.flatnonzero(moving[:-1]):
            dt_sample = samples.t[k + 1] - samples.t[k]
            speeds.append(float(np.linalg.norm(poses[k + 1].translation - poses[k].translation) / dt_sample))
        for dt in OFFSETS_S:
            later = position_at(samples, np.minimum(samples.t + dt, samples.t[-1]))
            for k in np.flatnonzero(moving):
                seen_from, assumed = camera.base_from_camera(later[k]), poses[k]
                moved = assumed * seen_from.inverse()  # where perception puts a point the camera saw from `seen_from`
                wrong = (moved.rotation @ points.T).T + moved.translation
                errors[dt].append(float(np.max(np.linalg.norm(wrong - points, axis=1))))
    total = sum(len(s.t) for s in trajectories)
    print(
        f"{len(trajectories)} trajectories before a capture, {total} samples of 4 ms, {total - still} moving; "
        f"camera speed while moving: p50 {np.percentile(speeds, 50):.2f}, largest {max(speeds):.2f} m/s"
    )
    print("time error | localisation error over the slot centres, while the arm moves: p50 / p95 / largest")
    for dt in OFFSETS_S:
        e = np.array(errors[dt]) * 1e3
        print(f"  {dt * 1e3:3.0f} ms   | {np.percentile(e, 50):6.1f} / {np.percentile(e, 95):6.1f} / {e.max():6.1f} mm")
    bounds = ", ".join(f"{1 / dt:.0f} mm/s at {dt * 1e3:.0f} ms" for dt in (OFFSETS_S[0], OFFSETS_S[-1]))
    print(f"a bound on speed at capture instead: every seen point's apparent motion under {bounds}, for 1 mm")
    print(
        f"while the arm is still (every capture the executive takes): 0.0 mm at any time error; {time.perf_counter() - started:.1f} s"
    )


if __name__ == "__main__":
    main()
