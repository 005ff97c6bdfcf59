"""Where a move's robot time goes, step by step: one book carried around the shelf by motion's own plans
(pick, then place going on to the next view, as a job's moves run), on the simulator in-process.

    .venv/bin/python bench/move_steps.py [--moves 12]

For each step of the pick and the place: the robot time it took in the simulator (trajectories with the
driver's settle after the last sample, fingers with their servo) beside the planned trajectory time, the
mean over the moves. No camera, no bus: what the arm and the hand cost, not the look.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.arm import SETTLED_RAD, SETTLED_SPEED  # noqa: E402
from schemas.settings import MotionSettings, SimSettings  # noqa: E402
from services.motion.executor import execute_plan, plan_reply  # noqa: E402
from services.motion.grasps import BookBox, slot_center  # noqa: E402
from services.motion.primitives import Planner  # noqa: E402
from services.sim_arm.simulator import Simulator  # noqa: E402
from sonrt.config import load_cell_config  # noqa: E402

TOUR = [0, 1, 4, 2, 5, 3]  # slots the book visits in turn: within a row and across rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--moves", type=int, default=12)
    args = parser.parse_args()
    cell = load_cell_config()
    planner = Planner(cell, settings=MotionSettings())
    book_config = cell.books[0]
    book = BookBox.of(book_config)
    per_row = cell.shelf.slots_per_row
    took: dict[str, list[float]] = collections.defaultdict(list)
    planned: dict[str, list[float]] = collections.defaultdict(list)
    sim = Simulator(cell, SimSettings.ideal())
    try:
        layout: list[str | None] = [None] * cell.shelf.num_slots
        layout[TOUR[0]] = book_config.cls
        sim.reset(layout=layout)
        here = np.array(sim.arm_state().q)
        execute_plan(sim, plan_reply("view", planner.view(here, TOUR[0] // per_row, {})))
        for k in range(args.moves):
            src, dst = TOUR[k % len(TOUR)], TOUR[(k + 1) % len(TOUR)]
            centroid = slot_center(cell.shelf, src, book)
            pick = execute_plan(sim, plan_reply("pick", planner.pick(np.array(sim.arm_state().q), centroid, book, {})))
            place_plan = planner.place(np.array(sim.arm_state().q), dst, book, {}, then_view=dst // per_row)
            place = execute_plan(sim, plan_reply("place", place_plan))
            for primitive, reply in (("pick", pick), ("place", place)):
                for step, outcome in zip(reply.plan.steps, reply.steps):
                    took[f"{primitive}: {step.label}"].append(outcome.duration_s)
                    planned[f"{primitive}: {step.label}"].append(step.duration_s)
        truth = sim.truth()
    finally:
        sim.close()
    print(
        f"{args.moves} moves of one {book_config.cls} book around slots {TOUR}, settled = within "
        f"{SETTLED_RAD * 1e3:g} mrad and slower than {SETTLED_SPEED:g} rad/s; robot time in sim s, mean per move"
    )
    print("| step | took | planned trajectory | beyond the plan |")
    print("|---|---|---|---|")
    total = fingers = 0.0
    for label, times in took.items():
        mean, plan_mean = statistics.mean(times), statistics.mean(planned[label])
        total += mean
        fingers += mean if plan_mean == 0 else 0.0
        print(f"| {label} | {mean:.3f} | {plan_mean:.3f} | {mean - plan_mean:.3f} |")
    print(
        f"a move: {total:.3f} s, of which the fingers {fingers:.3f} s ({fingers / total:.0%}) and the arm "
        f"{total - fingers:.3f} s; the book ended in slot {next(b.slot for b in truth.books if b.color == book_config.cls)}, "
        f"arm contacts {len(truth.arm_contacts)}, worst tracking error {truth.max_tracking_error:.4f} rad"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
