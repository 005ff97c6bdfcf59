"""The Franka driver against franky-sim: its 1 kHz loop's missed cycles and lowest
control_command_success_rate over planned motions (the driver logs them per motion), the largest gap
between arm_state messages in the controller's clock, and how far the commanded trajectory is from the
samples' timing (the controller time each motion took beside its samples' duration).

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

from schemas import endpoints  # noqa: E402
from schemas.arm import ArmState, JointTrajectory  # noqa: E402
from services.motion.trajectory import Limits, joint_motion  # noqa: E402
from tests.services.franka.sim_cell import franka_on_franky_sim  # noqa: E402

MOTIONS = [(0, 0.4), (3, -0.4), (5, 0.4), (6, 0.6)]  # (joint, rad), there and back at half speed
SPEED = 0.5
STATS = re.compile(r"motion: (\d+) cycles, (\d+) missed, lowest control_command_success_rate ([\d.]+)")


def main() -> None:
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
            planned, taken, wall = 0.0, 0.0, time.perf_counter()
            for joint, amount in MOTIONS:
                q = np.array(states[-1].q)
                away = q.copy()
                away[joint] += amount
                trajectory: JointTrajectory = joint_motion([q, away, q], Limits.official(SPEED)).to_message()
                reply = up.node.ask(endpoints.arm_execute, trajectory, timeout_s=2 * trajectory.samples[-1].t + 30)
                assert reply.ok, reply.error
                planned += trajectory.samples[-1].t
                taken += reply.duration_s
            wall = time.perf_counter() - wall
            times = np.array([s.sim_time for s in states])
        stats = [tuple(float(x) for x in m.groups()) for m in STATS.finditer(log.read_text())]
    cycles = sum(int(s[0]) for s in stats)
    print(f"motions: {len(stats)}, {cycles} control cycles, {sum(int(s[1]) for s in stats)} missed")
    print(f"lowest control_command_success_rate: {min(s[2] for s in stats):.3f}")
    print(f"controller time of the motions {taken:.3f} s for {planned:.3f} s of samples (wall {wall:.1f} s)")
    gaps = np.diff(times)
    print(
        f"arm_state: {len(times)} messages, largest gap {gaps.max() * 1e3:.0f} ms of controller time, "
        f"{int(np.sum(gaps > 0.02))} gaps over 20 ms"
    )


if __name__ == "__main__":
    main()
