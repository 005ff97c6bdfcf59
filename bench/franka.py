"""The Franka driver against franky-sim, on a sort job as motion plans it for an FR3: the paper's hard case
(three moves) on the packaged shelf with `robot: fr3`, each move's pick and place planned by motion's
Planner (the executive's requests: the default speed factor, the other books as obstacles, the place ending
at the row's view pose), and every trajectory of it run through the driver into franky-sim in order.

It prints the trajectories completed of the total; the tracking error (each 1 kHz cycle's largest joint
|command - measured|, per motion from the driver's log: the largest p50 and p99 over the motions); the
controller time each took as a ratio to its samples' duration; the loop's missed cycles and lowest
control_command_success_rate; the time the driver held each last sample while the arm settled; the largest gap between arm_state messages in the controller's clock; and
the CPU of the driver and of franky-sim over the run. The gripper steps are left out: franky-sim holds
no book, and they move no joint.

Run: .venv/bin/python bench/franka.py   (from the repository root; starts and stops its own franky-sim)
"""

from __future__ import annotations

import re
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import psutil  # noqa: E402

from schemas import endpoints  # noqa: E402
from schemas.arm import SETTLE_MAX_S, SETTLED_RAD, SETTLED_SPEED, ArmState, JointTrajectory  # noqa: E402
from services.motion.grasps import BookBox, slot_center  # noqa: E402
from services.motion.primitives import Planner  # noqa: E402
from services.motion.trajectory import Limits, Samples, joint_motion  # noqa: E402
from services.sorter.geometry import default_slot_positions, distance_matrix  # noqa: E402
from services.sorter.planner import optimal_moves  # noqa: E402
from sonrt.config import load_cell_config  # noqa: E402
from sonrt.robot_model import FR3_LIMITS  # noqa: E402
from tests.services.franka.sim_cell import franka_on_franky_sim  # noqa: E402

LAYOUT = ["G", "B", None, "R", None, None]  # the paper's hard case
STATS = re.compile(
    r"motion: (\d+) cycles, (\d+) missed, lowest control_command_success_rate ([\d.]+), "
    r"tracking error p50 ([\d.]+) p99 ([\d.]+) rad"
)


def job_trajectories() -> tuple[list[Samples], list[tuple[int, int]]]:
    """Every trajectory of the hard case's moves, as motion plans them for an FR3 cell, from home."""
    cell = load_cell_config().model_copy(update={"robot": "fr3"})
    planner = Planner(cell)
    target = list(cell.default_target)
    moves = optimal_moves(LAYOUT, target, distance_matrix(default_slot_positions(cell)))
    layout, q = list(LAYOUT), np.array(cell.poses.home)
    trajectories: list[Samples] = []
    for source, destination in moves:
        book = BookBox.of(cell.books[0])
        others = {
            f"book{s}": (slot_center(cell.shelf, s, book), book) for s, c in enumerate(layout) if c and s != source
        }
        pick = planner.pick(q, slot_center(cell.shelf, source, book), book, others)
        row = destination // cell.shelf.slots_per_row
        place = planner.place(pick.end, destination, book, others, then_view=row)
        trajectories += [*pick.trajectories, *place.trajectories]
        layout[destination], layout[source], q = layout[source], None, place.end
    return trajectories, moves


def cpu_seconds(process: psutil.Process) -> float:
    times = process.cpu_times()
    return times.user + times.system


def main() -> None:
    trajectories, moves = job_trajectories()
    planned = sum(t.duration for t in trajectories)
    print(f"the job: moves {moves}, {len(trajectories)} trajectories, {planned:.2f} s planned for the FR3")
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "driver.log"
        with franka_on_franky_sim(cell="bench", log=log) as up:
            states: list[ArmState] = []
            arrived = threading.Condition()

            def on_state(state: ArmState) -> None:
                with arrived:
                    states.append(state)
                    arrived.notify_all()

            up.node.subscribe(endpoints.arm_state, on_state)
            with arrived:
                assert arrived.wait_for(lambda: len(states) > 10, 30), "no arm state"

            def execute(trajectory: JointTrajectory):
                return up.node.ask(endpoints.arm_execute, trajectory, timeout_s=2 * trajectory.samples[-1].t + 30)

            # to the job's start (home), slowly, from wherever franky-sim starts
            to_start = joint_motion(
                [np.array(states[-1].q), trajectories[0].start], Limits.official(0.3, joints=FR3_LIMITS)
            )
            assert execute(to_start.to_message()).ok
            with arrived:
                first = len(states)
            driver, server = psutil.Process(up.driver.pid), psutil.Process(up.sim.process.pid)
            cpu = (cpu_seconds(driver), cpu_seconds(server))
            wall = time.perf_counter()
            completed, ratios, errors, taken = 0, [], [], 0.0
            for trajectory in trajectories:
                reply = execute(trajectory.to_message())
                if not reply.ok:
                    errors.append(reply.error)
                    break
                completed += 1
                ratios.append(reply.duration_s / trajectory.duration)
                taken += reply.duration_s
            wall = time.perf_counter() - wall
            cpu = (cpu_seconds(driver) - cpu[0], cpu_seconds(server) - cpu[1])
            times = np.array([s.sim_time for s in states[first:]])
        stats = [tuple(float(x) for x in m.groups()) for m in STATS.finditer(log.read_text())][1:]  # the job's
    print(
        f"trajectories completed: {completed} of {len(trajectories)}"
        + (f" (first error: {errors[0]})" if errors else "")
    )
    if stats:
        print(
            f"tracking error per 1 kHz cycle: largest p50 {max(s[3] for s in stats) * 1e3:.2f} mrad, "
            f"largest p99 {max(s[4] for s in stats) * 1e3:.2f} mrad over {len(stats)} motions"
        )
        print(
            f"loop: {sum(int(s[0]) for s in stats)} cycles, {sum(int(s[1]) for s in stats)} missed; "
            f"lowest control_command_success_rate {min(s[2] for s in stats):.3f}"
        )
    if ratios:
        done = sum(t.duration for t in trajectories[:completed])
        print(
            f"duration / plan: overall {taken / done:.4f}, largest {max(ratios):.4f} "
            f"(controller {taken:.2f} s for {done:.2f} s of samples, wall {wall:.1f} s); beyond the samples: "
            f"{taken - done:.2f} s of the driver holding each last sample until the arm has settled "
            f"(within {SETTLED_RAD * 1e3:g} mrad, slower than {SETTLED_SPEED:g} rad/s; at most {SETTLE_MAX_S:g} s each)"
        )
    gaps = np.diff(times)
    if len(gaps):
        print(
            f"arm_state: {len(times)} messages, largest gap {gaps.max() * 1e3:.0f} ms of controller time, "
            f"{int(np.sum(gaps > 0.02))} gaps over 20 ms"
        )
    print(
        f"CPU over the job: driver {cpu[0]:.1f} s ({cpu[0] / wall:.2f} cores), franky-sim {cpu[1]:.1f} s ({cpu[1] / wall:.2f} cores)"
    )


if __name__ == "__main__":
    main()
