"""Perception benchmark: processing time per 640x480 frame and localization error against sim truth.

    .venv/bin/python bench/perception.py [--layouts 50]

Frames are real renders (the arm at the configured view poses); the time measured is segmentation +
geometry + slot assignment of a captured frame, never the render. Errors are detected minus true book
centers in the base frame, for the pipeline's point-cloud estimate and, for comparison, the paper's
(pixel centroid at the median depth, moved half a book depth into the shelf).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from lab.scanning import View, localization_errors, move_to
from schemas.arm import CaptureRequest
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.perception.pipeline import SHELF_INWARD, Perception, centroid_point, frame_arrays
from services.perception.segmentation import load_color_dictionary, segment
from services.perception.slots import ShelfTracker
from services.sim_arm.simulator import Simulator
from sonrt.config import load_cell_config

REPEATS = 3  # timed runs per frame


def paper_errors(perception: Perception, frame, result, truth, row: int) -> list[np.ndarray]:
    """The paper's estimate for the books of the scanned row, minus their true centers."""
    _, depth = frame_arrays(frame)
    cell = perception.cell
    errors = []
    for blob in result.segmentation.blobs:
        book = next((b for b in truth.books if b.color == blob.cls), None)
        if book is None or book.slot is None or cell.shelf.slot_row_col(book.slot)[0] != row:
            continue
        point = centroid_point(
            blob, depth, frame.intrinsics, result.base_from_camera, cell.camera.depth_min, cell.camera.depth_max
        )
        if point is not None:
            errors.append(point + SHELF_INWARD * cell.book_size(blob.cls)[1] / 2 - np.array(book.position))
    return errors


def run(settings: SimSettings, layouts: int, fault: SimFault | None = None, timed: bool = False) -> dict:
    cell = load_cell_config()
    colors = load_color_dictionary()
    perception = Perception(cell, colors)
    sim = Simulator(cell, settings)
    if fault is not None:
        sim.inject_fault(fault)
    total, cpu, seg_only, errors, paper, correct = [], [], [], [], [], 0
    try:
        for seed in range(layouts):
            layout = sim.reset(seed=seed)
            truth = sim.truth()
            tracker = ShelfTracker(cell)
            views = []
            for row, pose in enumerate(cell.poses.views):
                move_to(sim, pose)
                frame = sim.capture(CaptureRequest())
                for _ in range(REPEATS if timed else 1):
                    start, start_cpu = time.perf_counter(), time.thread_time()
                    result, scan = perception.process(frame, [row])
                    total.append(time.perf_counter() - start)
                    cpu.append(time.thread_time() - start_cpu)
                if timed:
                    rgb, _ = frame_arrays(frame)
                    start = time.perf_counter()
                    segment(rgb, colors)
                    seg_only.append(time.perf_counter() - start)
                tracker.update(scan, frame.frame_id)
                views.append(View(row=row, q=frame.q, detections=result.detections))
                paper.extend(paper_errors(perception, frame, result, truth, row))
            correct += tracker.state().slots == layout and tracker.state().ok
            errors.extend(e for _, _, e in localization_errors(perception, views, truth))
    finally:
        sim.close()
    return {
        "total": np.array(total),
        "cpu": np.array(cpu),
        "segment": np.array(seg_only),
        "errors": np.linalg.norm(errors, axis=1),
        "paper": np.linalg.norm(paper, axis=1),
        "correct": correct,
        "layouts": layouts,
    }


def ms(values: np.ndarray) -> str:
    return f"p50 {np.median(values) * 1e3:6.2f} ms   p99 {np.percentile(values, 99) * 1e3:6.2f} ms"


def mm(values: np.ndarray) -> str:
    return (
        f"median {np.median(values) * 1e3:5.2f} mm   p95 {np.percentile(values, 95) * 1e3:5.2f} mm   "
        f"max {np.max(values) * 1e3:5.2f} mm   (n={len(values)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=50, help="seeded random layouts per condition")
    args = parser.parse_args()
    n = args.layouts

    nominal = run(SimSettings.ideal(), n, timed=True)
    print(f"processing per 640x480 frame ({len(nominal['total'])} runs on {2 * n} rendered frames, no render)")
    print(f"  segmentation + geometry + slots  {ms(nominal['total'])}")
    print(f"  the same, this thread's CPU time {ms(nominal['cpu'])}   (the machine is shared: wall time is noisy)")
    print(f"  segmentation alone               {ms(nominal['segment'])}")
    print("localization error of book centers vs sim truth, base frame")
    print(f"  nominal hand-eye                 {mm(nominal['errors'])}   scans right: {nominal['correct']}/{n}")
    print(f"  paper's centroid+median depth    {mm(nominal['paper'])}")
    noisy = run(
        SimSettings.ideal(depth_noise=0.002, depth_hole_fraction=0.05, lighting_variation=0.2, noise_seed=11), n
    )
    print("  depth noise 2 mm@1 m, 5% holes, lighting +-20%")
    print(f"                                   {mm(noisy['errors'])}   scans right: {noisy['correct']}/{n}")
    for label, fault in (
        ("mount offset 10 mm along hand x", SimFault(camera_mount_offset_xyz=(0.01, 0.0, 0.0))),
        ("mount offset 1.15 deg roll", SimFault(camera_mount_offset_rpy=(0.02, 0.0, 0.0))),
    ):
        faulty = run(SimSettings.ideal(), min(n, 20), fault=fault)
        print(f"  {label:33s}{mm(faulty['errors'])}   scans right: {faulty['correct']}/{faulty['layouts']}")


if __name__ == "__main__":
    main()
