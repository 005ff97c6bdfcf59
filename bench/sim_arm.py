"""sim_arm benchmark: real-time factor of the physics (without rendering, and with one RGB-D capture per
second of sim time) on a pick-and-place workload, and capture latency.

Run: .venv/bin/python bench/sim_arm.py   (from the repository root)
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from schemas.arm import CaptureRequest  # noqa: E402
from services.sim_arm.simulator import Simulator  # noqa: E402
from tests.services.sim_arm.scripted import ScriptedArm  # noqa: E402

LAYOUT = ["R", None, "B", "G", None, None]
MOVES = [(0, 1), (3, 4), (1, 0), (4, 3)]


class TimedSimulator(Simulator):
    """Counts the wall and CPU time spent inside the robot interface, so IK planning in the script is
    not charged. CPU time (all threads of the process) tells what a busy shared machine hides."""

    wall = 0.0
    cpu = 0.0

    def _timed(self, method, *args):
        start, start_cpu = time.perf_counter(), time.process_time()
        try:
            return method(*args)
        finally:
            self.wall += time.perf_counter() - start
            self.cpu += time.process_time() - start_cpu

    def execute(self, traj):
        return self._timed(super().execute, traj)

    def gripper_move(self, req):
        return self._timed(super().gripper_move, req)

    def gripper_grasp(self, req):
        return self._timed(super().gripper_grasp, req)


def real_time_factor(capture_every_s: float | None) -> tuple[float, float, int, float]:
    sim = TimedSimulator()
    captures = []
    if capture_every_s is not None:
        sim.add_step_listener(lambda: captures.append(sim.capture(CaptureRequest(depth=True))), capture_every_s)
    sim.reset(layout=LAYOUT)
    arm = ScriptedArm(sim)
    size = sim.cell.books[0].size
    sim.wall, sim.cpu, t0 = 0.0, 0.0, sim.sim_time
    for src, dst in MOVES:
        arm.pick(src, size)
        arm.place(dst, size)
    assert sim.truth().layout == LAYOUT, sim.truth().layout
    simulated = sim.sim_time - t0
    sim.close()
    return simulated / sim.wall, simulated / sim.cpu, len(captures), simulated


def capture_latency(n: int = 20) -> dict[str, list[float]]:
    sim = Simulator()
    sim.reset(layout=LAYOUT)
    ScriptedArm(sim).joint_move(np.array(sim.cell.poses.views[0]))
    sim.capture(CaptureRequest())  # the first one creates the GL context
    out: dict[str, list[float]] = {"rgb+depth": [], "rgb": []}
    for _ in range(n):
        for name, depth in (("rgb+depth", True), ("rgb", False)):
            start = time.perf_counter()
            sim.capture(CaptureRequest(depth=depth))
            out[name].append(time.perf_counter() - start)
    sim.close()
    return out


def main() -> None:
    print(
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (wall-clock figures suffer from a busy machine)"
    )
    rtf, rtf_cpu, _, simulated = real_time_factor(None)
    print(
        f"real-time factor, no rendering:       wall {rtf:6.1f}x  CPU {rtf_cpu:6.1f}x"
        f"  ({simulated:.1f} s sim: 4 pick-and-place cycles)"
    )
    rtf, rtf_cpu, n, simulated = real_time_factor(1.0)
    print(
        f"real-time factor, 1 capture / sim s:  wall {rtf:6.1f}x  CPU {rtf_cpu:6.1f}x"
        f"  ({n} RGB-D captures in {simulated:.1f} s sim)"
    )
    for name, samples in capture_latency().items():
        ms = sorted(1000 * s for s in samples)
        print(f"capture latency {name:9s} median {statistics.median(ms):6.1f} ms  max {ms[-1]:6.1f} ms  (n={len(ms)})")


if __name__ == "__main__":
    main()
