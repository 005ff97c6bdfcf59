"""Drift detector benchmark: how the scans' mount check separates a good camera mount from a moved one.

    .venv/bin/python bench/drift.py [--layouts 40] [--jitter-mm 4]

Real renders of seeded random layouts (with the sim's depth noise, color noise and lighting), both
rows scanned as the executive scans them, perception's mount check on the result. The books stand
where a person or the robot would set them: each one displaced from its slot's center by up to
`--jitter-mm` along the row and into the shelf. Per camera mount error (none, then translations and
rotations of the sizes the calibration issue names) it prints the median book shift the check
measures, its spread, and how often it raises the alarm at the threshold in use, so the threshold's
false-alarm rate (error none) and detection rate can be read off one run.
"""

from __future__ import annotations

import argparse

import numpy as np

from lab.scanning import scan_shelf
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.perception.drift import SHIFT_THRESHOLD_M
from services.perception.pipeline import Perception
from services.perception.segmentation import load_color_dictionary
from services.sim_arm.simulator import Simulator
from sonrt.config import load_cell_config

ERRORS = {  # name: (xyz offset [m], rpy offset [rad]) of the real mount from the nominal one
    "none": ((0, 0, 0), (0, 0, 0)),
    "5 mm along x": ((0.005, 0, 0), (0, 0, 0)),
    "1 cm along x": ((0.01, 0, 0), (0, 0, 0)),
    "1 cm along y": ((0, 0.01, 0), (0, 0, 0)),
    "1 cm along z": ((0, 0, 0.01), (0, 0, 0)),
    "1 deg pitch": ((0, 0, 0), (0, 0.0175, 0)),
    "2 cm along x": ((0.02, 0, 0), (0, 0, 0)),
    "1 cm up, 2 deg pitch": ((0, 0, 0.01), (0, 0.035, 0)),
    "2 cm, 2 deg pitch and yaw": ((0.02, 0, 0), (0, 0.035, 0.035)),
    "2 deg roll": ((0, 0, 0), (0.035, 0, 0)),
}


def jitter_books(sim: Simulator, rng: np.random.Generator, jitter_m: float) -> None:
    """Displace each book in play from its slot's center, as a hand sets books down (sim-only access)."""
    truth = sim.truth()
    for book in truth.books:
        if book.slot is None:
            continue
        x, y, z = book.position
        sim._set_book_pose(
            book.id, (x + rng.uniform(-jitter_m, jitter_m), y + rng.uniform(-jitter_m, jitter_m), z + 5e-4)
        )
    sim.idle(0.3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--layouts", type=int, default=40)
    parser.add_argument("--jitter-mm", type=float, default=4.0)
    args = parser.parse_args()
    cell = load_cell_config()
    perception = Perception(cell, load_color_dictionary())
    settings = SimSettings(noise_seed=7)  # the realistic camera: noise, holes, varying light
    sim = Simulator(cell, settings)
    print(
        f"threshold {SHIFT_THRESHOLD_M * 1e3:.0f} mm; {args.layouts} layouts per error, books within {args.jitter_mm:g} mm of slot centers"
    )
    print(
        f"{'mount error':28s} {'shift p50':>9s} {'p5':>6s} {'p95':>6s} {'max':>6s}  {'alarms':>8s} {'shifted':>8s} {'unreadable':>10s}"
    )
    try:
        for name, (xyz, rpy) in ERRORS.items():
            rng = np.random.default_rng(1)
            sim.inject_fault(SimFault(camera_mount_offset_xyz=xyz, camera_mount_offset_rpy=rpy))
            shifts, alarms, shifted, unreadable = [], 0, 0, 0
            for seed in range(args.layouts):
                sim.reset(seed=seed)
                jitter_books(sim, rng, args.jitter_mm / 1e3)
                state, _ = scan_shelf(sim, perception)
                check = state.mount_check
                shifts.append(check.shift_norm_mm)
                alarms += check.drift
                shifted += check.shifted
                unreadable += check.unreadable
            s = np.array(shifts)
            print(
                f"{name:28s} {np.median(s):7.1f}mm {np.percentile(s, 5):5.1f} {np.percentile(s, 95):6.1f} {s.max():6.1f}"
                f"  {alarms:3d}/{args.layouts:<4d} {shifted:8d} {unreadable:10d}"
            )
    finally:
        sim.close()


if __name__ == "__main__":
    main()
