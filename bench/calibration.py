"""Calibration benchmark: accuracy against truth over seeded camera mount errors, robot time and compute time.

    .venv/bin/python bench/calibration.py [--errors 12] [--views 18]

Each trial injects a seeded random mount error (up to 2 cm along each axis and 3 degrees about each)
into the simulator, with its depth noise, color noise and lighting variation on, and runs the whole
procedure as the cell does: motion plans the views (aimed with cell.yaml's mount, as a cell told
nothing would), the arm moves there with collision-checked motions, each frame is captured and the
board detected, and every hand-eye solver runs, the best refined jointly. The result is compared with
the simulator's real mount. `--principal-offset` and `--focal-scale` give the camera intrinsics that
differ from the configured ones (the sim's camera otherwise renders exactly what they say), to see
what an intrinsics error costs. Printed per trial and summarised: position and rotation error of the chosen
result and of each solver alone, the spread of the board positions the views predict (the consistency
the cell can see without truth), robot time, and compute time split into view planning, motion planning,
detection and solving (rendering and physics are the simulator's and counted apart).
"""

from __future__ import annotations

import argparse

import numpy as np

from lab.calibration import calibrate, mount_error
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.motion.primitives import Planner
from services.sim_arm.simulator import Simulator
from sonrt.config import load_cell_config

MAX_OFFSET_M = 0.02
MAX_ROTATION_DEG = 3.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--errors", type=int, default=12, help="seeded mount errors (the first is none)")
    parser.add_argument("--views", type=int, default=18)
    parser.add_argument(
        "--principal-offset",
        type=float,
        nargs=2,
        default=(0.0, 0.0),
        metavar=("DU", "DV"),
        help="the camera's real principal point off the configured one [px]: intrinsics nobody calibrated",
    )
    parser.add_argument(
        "--focal-scale", type=float, default=1.0, help="the camera's real focal length over the configured one"
    )
    args = parser.parse_args()
    cell = load_cell_config()
    settings = SimSettings(noise_seed=11)  # the realistic camera: noise, holes, varying light
    sim = Simulator(cell, settings)
    planner = Planner(cell)
    rows, per_method = [], {}
    print(
        f"{args.errors} mount errors, {args.views} views each; sim depth noise, color noise {settings.rgb_noise:g} levels, "
        f"lighting +-{settings.lighting_variation:.0%}; intrinsics error: principal point {tuple(args.principal_offset)} px, "
        f"focal x{args.focal_scale:g}"
    )
    print(
        f"{'#':>2} {'offset mm':>20} {'rotation deg':>20} | {'err mm':>6} {'err deg':>7} | {'spread mm':>9} {'deg':>6} | {'px':>5} | {'robot s':>7} {'compute s':>9}  method"
    )
    try:
        for trial in range(args.errors):
            rng = np.random.default_rng(1000 + trial)
            offset = rng.uniform(-MAX_OFFSET_M, MAX_OFFSET_M, 3) if trial else np.zeros(3)
            rotation = np.radians(rng.uniform(-MAX_ROTATION_DEG, MAX_ROTATION_DEG, 3)) if trial else np.zeros(3)
            sim.reset(seed=trial)
            sim.inject_fault(
                SimFault(
                    camera_mount_offset_xyz=tuple(offset),
                    camera_mount_offset_rpy=tuple(rotation),
                    camera_principal_offset_px=tuple(args.principal_offset),
                    camera_focal_scale=args.focal_scale,
                )
            )
            run = calibrate(sim, planner, args.views)
            reply, robot, timers = run.reply, run.robot_s, run.compute_s
            mm, deg = run.error(sim)
            for m in reply.methods:
                per_method.setdefault(m.name, []).append(mount_error(m.mount, sim) if m.mount else (np.nan, np.nan))
            compute = sum(timers.values())
            rows.append(
                (mm, deg, reply.consistency_mm, reply.consistency_deg, reply.reprojection_px, robot, compute, timers)
            )
            print(
                f"{trial:2d} {str(np.round(offset * 1e3, 1)):>20} {str(np.round(np.degrees(rotation), 2)):>20} | {mm:6.3f} {deg:7.4f} | "
                f"{reply.consistency_mm:9.3f} {reply.consistency_deg:6.3f} | {reply.reprojection_px:5.3f} | {robot:7.1f} {compute:9.2f}  "
                f"{reply.method} ({reply.views_used}/{reply.views_total} views)",
                flush=True,
            )
    finally:
        sim.close()
    a = np.array([r[:7] for r in rows])
    print()
    print(
        f"chosen result: position error median {np.median(a[:, 0]):.3f} mm, worst {a[:, 0].max():.3f} mm (target <= 1 median, <= 2 worst)"
    )
    print(
        f"               rotation error median {np.median(a[:, 1]):.4f} deg, worst {a[:, 1].max():.4f} deg (target <= 0.1 median, <= 0.2 worst)"
    )
    print(
        f"consistency (no truth needed): board spread median {np.median(a[:, 2]):.3f} mm / {np.median(a[:, 3]):.4f} deg; reprojection median {np.median(a[:, 4]):.3f} px"
    )
    print(f"robot time per calibration: median {np.median(a[:, 5]):.1f} s, max {a[:, 5].max():.1f} s (target <= 60 s)")
    timers = {k: np.median([r[7][k] for r in rows]) for k in rows[0][7]}
    print(
        f"compute per calibration: median {np.median(a[:, 6]):.2f} s = view planning {timers['views']:.2f} + motion planning "
        f"{timers['motion']:.2f} + detection {timers['detect']:.2f} + solving {timers['solve']:.2f} (medians)"
    )
    print("each solver alone (median / worst position error mm, rotation error deg):")
    for name, values in per_method.items():
        v = np.array(values)
        failed = int(np.isnan(v[:, 0]).sum())
        ok = v[~np.isnan(v[:, 0])]
        text = (
            f"{np.median(ok[:, 0]):.3f} / {ok[:, 0].max():.3f} mm, {np.median(ok[:, 1]):.4f} / {ok[:, 1].max():.4f} deg"
            if len(ok)
            else "-"
        )
        print(f"  {name:<11} {text}" + (f"  (failed {failed} times)" if failed else ""))


if __name__ == "__main__":
    main()
