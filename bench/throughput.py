"""Throughput: robot time per verified move, the paper's way beside the old and the new defaults.

    .venv/bin/python bench/throughput.py [--layouts 12] [--first-seed 0] [--configs paper,before,new]

In one run and on the same seeded layouts (sorted to R,G,B,_,_,_), each configuration is a whole cell
of real processes (the harness) that sorts every layout through the REST API:

- paper:  the paper's way: via home before and after every pick and place, the whole shelf looked at
          after every move, at half speed (the old motion limits);
- before: the defaults before the throughput work: direct transfers, every row looked at after each
          move, speed factor 0.5 of Franka's joint limits, lines at 0.5 m/s, 3 m/s^2, 60 m/s^3 (at
          factor 1), stopping before every line, the fingers fully open, at 0.05 m/s (the gripper
          fix of this change, which stops a free finger being taken for a blocked one, stays in);
- new:    today's defaults;
- half-speed, share-0.8, old-lines, no-flying, full-open, all-rows, no-ahead: the new defaults with one
          lever taken back, to show what each pays (`--configs new,no-flying,all-rows`; no-ahead, each
          place planned when asked for instead of during its pick, pays in wall time: use `--paced`).

Robot time is the job's robot time in sim seconds: trajectories and fingers, views and verification
included, and each capture's frame period (a camera's capture waits for its next frame), divided by the
moves done; "captures free" is the count before captures cost time, printed beside it. Wall time is this
machine's (2 cores, no GPU: the renders dominate it); `--paced` paces the simulator to the wall clock, so
that wall over robot time says what the cell's own computing adds to a job. The simulator's truth gives the books' final slots, the arm's contacts and the
servos' worst tracking error (the only reader of truth here is this script).

The kinematic floor of a move: its own pick and place poses timed rest-to-rest at Franka's full
limits with nothing else: each straight line at the Cartesian limits (1.7 m/s, 13 m/s^2, 6500 m/s^3),
the two transfers (view -> pre-grasp, retreat -> pre-place) and the way back to the next view at the
joint limits, and the fingers' travel at 0.1 m/s; no look, no check, no margin.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from ruckig import InputParameter, Ruckig, Trajectory

from schemas.common import parse_shelf, shelf_text
from schemas.executive import JobRecord
from schemas.settings import MotionSettings
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from services.motion.grasps import TOOL_ROTATIONS, BookBox, pick_poses, place_poses, slot_center
from services.motion.ik import solve_ik
from services.motion.primitives import Planner
from services.motion.trajectory import Limits, plan_segment
from sonrt.bus import request
from sonrt.config import load_cell_config
from sonrt.robot_model import TOOL_LIMITS
from sonrt_tools.client import job, job_events
from sonrt_tools.harness import CellNotReady, started_cell

JOB_TIMEOUT_S = 900.0
FINGER_TOP_SPEED = 0.1  # m/s, the Franka hand's
OLD_MOTION = {
    "SONRT_SPEED_FACTOR": "0.5",
    "SONRT_MOTION_LIMIT_SHARE": "1.0",
    "SONRT_MOTION_LINE_SPEED": "0.5",
    "SONRT_MOTION_LINE_ACCELERATION": "3.0",
    "SONRT_MOTION_LINE_JERK": "60.0",
    "SONRT_MOTION_FINGER_CLEARANCE_M": "0.04",
    "SONRT_MOTION_FLYING_SHARE": "0",
    "SONRT_MOTION_GRIPPER_SPEED": "0.05",
    "SONRT_POST_PLACE_LOOK": "all_rows",
}
CONFIGS = {
    "paper": {**OLD_MOTION, "SONRT_TRANSFER_STRATEGY": "via_home"},
    "before": OLD_MOTION,
    "new": {},
    # the new defaults with one lever taken back (--configs new,no-flying,...): what each one pays
    "half-speed": {"SONRT_SPEED_FACTOR": "0.5"},
    "share-0.8": {"SONRT_MOTION_LIMIT_SHARE": "0.8"},
    "old-lines": {
        k: OLD_MOTION[k]
        for k in ("SONRT_MOTION_LINE_SPEED", "SONRT_MOTION_LINE_ACCELERATION", "SONRT_MOTION_LINE_JERK")
    },
    "no-flying": {"SONRT_MOTION_FLYING_SHARE": "0"},
    "full-open": {"SONRT_MOTION_FINGER_CLEARANCE_M": "0.04"},
    "all-rows": {"SONRT_POST_PLACE_LOOK": "all_rows"},
    "no-ahead": {"SONRT_PLAN_AHEAD": "false"},
}


@dataclass
class Run:
    name: str
    records: list[JobRecord] = field(default_factory=list)
    walls: list[float] = field(default_factory=list)
    sorted_ok: int = 0
    contacts: set[str] = field(default_factory=set)
    tracking: float = 0.0

    def per_move(self) -> list[float]:
        return [r.robot_motion_s / r.moves_done for r in self.records if r.moves_done]

    def per_move_captures_free(self) -> list[float]:
        """The count before captures cost robot time (a frame period each): motion and fingers only."""
        return [(r.robot_motion_s - r.capture_s) / r.moves_done for r in self.records if r.moves_done]

    def wall_over_robot(self) -> list[float]:
        return [wall / r.robot_motion_s for wall, r in zip(self.walls, self.records) if r.robot_motion_s > 0]


def run_config(name: str, env: dict[str, str], seeds: range, target) -> Run:
    run = Run(name)
    with (
        tempfile.TemporaryDirectory(prefix="sonrt-throughput-") as workdir,
        started_cell(Path(workdir), env=env) as cell,
    ):
        session = cell.session()
        try:
            with cell.api_client() as api:
                for seed in seeds:
                    layout = request(
                        session, cell.keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30
                    ).layout
                    started = time.monotonic()
                    answer = api.post("/sort", json={"target": target})
                    answer.raise_for_status()
                    job_id = answer.json()["job_id"]
                    for _ in job_events(api, job_id, read_timeout_s=JOB_TIMEOUT_S):
                        pass  # the stream ends with the job
                    record = job(api, job_id)
                    run.walls.append(time.monotonic() - started)
                    run.records.append(record)
                    truth = request(session, cell.keys.sim_truth, SimTruthRequest(), SimTruth, timeout_s=30)
                    run.sorted_ok += truth.layout == target and record.state == "succeeded"
                    run.contacts.update(truth.arm_contacts)
                    run.tracking = max(run.tracking, truth.max_tracking_error)
                    per_move = record.robot_motion_s / max(record.moves_done, 1)
                    print(
                        f"  {name:<6} seed {seed:3d} {shelf_text(layout):<13} {record.state:<9} moves {record.moves_done} "
                        f"robot {record.robot_motion_s:5.1f} s ({per_move:4.1f} s/move) wall {run.walls[-1]:5.1f} s",
                        flush=True,
                    )
        finally:
            session.close()
    return run


def _line_floor(length: float) -> float:
    params = InputParameter(1)
    params.current_position, params.target_position = [0.0], [length]
    params.max_velocity, params.max_acceleration, params.max_jerk = ([v] for v in TOOL_LIMITS)
    profile = Trajectory(1)
    Ruckig(1).calculate(params, profile)
    return profile.duration


def move_floor(planner: Planner, src: int, dst: int, book: BookBox) -> float:
    """The kinematic floor of one pick (slot `src`) and place (slot `dst`), from and back to a view pose."""
    shelf, arm = planner.cell.shelf, planner.open_arm
    view_before, view_after = (planner.view_poses[slot // shelf.slots_per_row] for slot in (src, dst))
    centroid = slot_center(shelf, src, book)
    pick = planner.pick(view_before, centroid, book, {})
    q_grasp, q_retreat = pick.steps[1].trajectory.end, pick.steps[3].trajectory.end
    place = planner.place(q_retreat, dst, book, {})
    q_placed, q_after = place.steps[0].trajectory.end, place.steps[2].trajectory.end
    picked = pick_poses(shelf, centroid, book, _rotation(arm, q_grasp))
    placed = place_poses(shelf, dst, book, _rotation(arm, q_placed))
    line_time = sum(
        _line_floor(float(np.linalg.norm(b.translation - a.translation))) for _, a, b in picked.lines() + placed.lines()
    )
    q_pre_grasp = solve_ik(arm, picked.pre_grasp, q_grasp).q
    q_pre_place = solve_ik(arm, placed.pre_place, q_placed).q
    transfers = [(view_before, q_pre_grasp), (q_retreat, q_pre_place), (q_after, view_after)]
    transfer_time = sum(plan_segment(np.asarray(a), np.asarray(b), Limits.official()).duration for a, b in transfers)
    return (
        line_time + transfer_time + 2 * (planner.opening(book) - book.thickness) / FINGER_TOP_SPEED
    )  # close on the book, open off it


def _rotation(arm, q) -> str:
    """Which of the grasp rotations the tool has at `q`."""
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.asarray(q, float))
    here = data.oMf[arm.tool_frame_id].rotation
    return min(TOOL_ROTATIONS, key=lambda name: float(np.linalg.norm(TOOL_ROTATIONS[name] - here)))


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90)) if values else float("nan")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layouts", type=int, default=12)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--configs", default="paper,before,new")
    parser.add_argument(
        "--paced", action="store_true", help="the simulator paced to the wall clock (for the wall over robot time)"
    )
    args = parser.parse_args()
    target = parse_shelf("R,G,B,_,_,_")
    seeds = range(args.first_seed, args.first_seed + args.layouts)
    names = args.configs.split(",")
    runs: dict[str, Run] = {}
    try:
        for name in names:
            print(f"{name}: {CONFIGS[name] or 'the defaults'}", flush=True)
            env = CONFIGS[name] | ({"SONRT_SIM_REALTIME": "true"} if args.paced else {})
            runs[name] = run_config(name, env, seeds, target)
    except CellNotReady as exc:
        print(f"the cell did not come up: {exc}", file=sys.stderr)
        return 1

    reference = statistics.median(runs[names[0]].per_move()) if runs[names[0]].per_move() else float("nan")
    pacing = "paced" if args.paced else "unpaced"
    print(f"\n{len(seeds)} layouts (seeds {seeds.start}..{seeds.stop - 1}), target R,G,B,_,_,_; robot time in sim s")
    print(
        "| config | robot s/move median | p90 | captures free (the old count) | moves per robot hour | vs "
        + names[0]
        + f" | wall s/job median | wall / robot ({pacing}) | sorted | arm contacts | worst tracking error |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, run in runs.items():
        per_move = run.per_move()
        median = statistics.median(per_move) if per_move else float("nan")
        free = statistics.median(run.per_move_captures_free()) if per_move else float("nan")
        ratio = statistics.median(run.wall_over_robot()) if run.wall_over_robot() else float("nan")
        print(
            f"| {name} | {median:.2f} | {_p90(per_move):.2f} | {free:.2f} | {3600 / median:.0f} | {reference / median:.2f}x | "
            f"{statistics.median(run.walls):.1f} | {ratio:.2f} | {run.sorted_ok}/{len(run.records)} | {len(run.contacts)} | "
            f"{run.tracking:.4f} rad |"
        )

    if "new" in runs and runs["new"].records:
        cell = load_cell_config()
        planner = Planner(cell, settings=MotionSettings.model_construct())
        sizes = {b.cls: BookBox.of(b) for b in cell.books}
        moves = [m for r in runs["new"].records for m in r.moves]
        floors = [move_floor(planner, m.src, m.dst, sizes[m.item]) for m in moves]
        done = [m.robot_motion_s for m in moves]
        if floors:
            floor, reached = statistics.median(floors), statistics.median(runs["new"].per_move())
            print(
                f"\nkinematic floor of a move (new plans' poses, rest-to-rest at Franka's full limits, fingers at "
                f"{FINGER_TOP_SPEED} m/s, no look): median {floor:.2f} s over {len(floors)} moves; the move itself took "
                f"median {statistics.median(done):.2f} s, the whole job {reached:.2f} s per move: {floor / reached:.0%} of the floor reached"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
