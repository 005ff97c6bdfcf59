"""End-to-end benchmark: the whole cell as real processes, sorting seeded random layouts.

    .venv/bin/python bench/e2e.py [--seeds 5] [--first-seed 0] [--target R,G,B,_,_,_]

Starts `sonrt up` (router and every service) on free ports with a throw-away job database, then per
seed: resets the simulator to that seed's layout, POSTs /sort, follows the job to its end and checks
the simulator's truth against the target (only this script and the tests read truth; the executive
never does). Prints per job and per move: wall time, robot motion time (sim s), captures, re-plans.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from schemas.executive import JobRecord
from schemas.keys import Keys
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from schemas.common import parse_shelf, shelf_text
from sonrt.client import job, job_events
from sonrt.bus import open_session, request

READY_TIMEOUT_S = 300.0
JOB_TIMEOUT_S = 900.0


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class Launched:
    """`sonrt up` as a child process; its status lines are read on a thread."""

    def __init__(self, env: dict[str, str], endpoint: str):
        self.process = subprocess.Popen(
            [sys.executable, "-m", "sonrt.cli", "up", "--listen", endpoint],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.ready = threading.Event()
        self.lines: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.append(line.rstrip())
            if re.search(r"all services up", line):
                self.ready.set()

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(30)
        except subprocess.TimeoutExpired:
            self.process.kill()


def run_job(api: httpx.Client, target) -> tuple[JobRecord, float]:
    started = time.monotonic()
    answer = api.post("/sort", json={"target": target})
    answer.raise_for_status()
    job_id = answer.json()["job_id"]
    for _ in job_events(api, job_id, read_timeout_s=JOB_TIMEOUT_S):
        pass  # the stream ends when the job does
    return job(api, job_id), time.monotonic() - started


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--target", default="R,G,B,_,_,_")
    args = parser.parse_args()
    target = parse_shelf(args.target)

    cell = f"bench{os.getpid()}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    workdir = tempfile.TemporaryDirectory(prefix="sonrt-e2e-")  # the job database of this run only
    env = dict(
        os.environ,
        SONRT_CELL=cell,
        SONRT_API_PORT=str(port),
        SONRT_EXECUTIVE_DB=str(Path(workdir.name) / "jobs.sqlite3"),
        MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"),
    )
    launched = Launched(env, endpoint)
    try:
        if not launched.ready.wait(READY_TIMEOUT_S):
            print("the cell did not come up:\n" + "\n".join(launched.lines), file=sys.stderr)
            return 1
        keys = Keys(cell)
        session = open_session(connect=[endpoint])
        rows, moves = [], []
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as api:
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                layout = request(session, keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30).layout
                job, wall = run_job(api, target)
                truth = request(session, keys.sim_truth, SimTruthRequest(), SimTruth, timeout_s=30).layout
                agrees = (truth == target) == (job.state == "succeeded")
                rows.append((seed, layout, job, wall, truth, agrees))
                moves.extend(job.moves)
                print(
                    f"seed {seed:3d}  {shelf_text(layout):<13} -> {job.state:<9} moves {job.moves_done} "
                    f"wall {wall:6.1f} s  robot {job.robot_motion_s:6.1f} s  captures {job.scans:2d}  "
                    f"replans {job.replans}  grasp retries {job.grasp_retries}  truth {shelf_text(truth)}"
                    f"{'' if agrees else '  DISAGREES WITH TRUTH'}" + (f"  ({job.error})" if job.error else ""),
                    flush=True,
                )
        session.close()
    finally:
        launched.stop()
        workdir.cleanup()

    succeeded = [r for r in rows if r[2].state == "succeeded"]
    print(f"\njobs: {len(rows)}, succeeded {len(succeeded)}, job state agrees with sim truth in {sum(r[5] for r in rows)}")
    if rows:
        print(f"per job:  wall median {statistics.median(r[3] for r in rows):.1f} s, "
              f"robot motion median {statistics.median(r[2].robot_motion_s for r in rows):.1f} s, "
              f"captures mean {statistics.mean(r[2].scans for r in rows):.1f}, "
              f"replans total {sum(r[2].replans for r in rows)}")
    if moves:
        print(f"per move: wall median {statistics.median(m.wall_s for m in moves):.1f} s, "
              f"robot motion median {statistics.median(m.robot_motion_s for m in moves):.1f} s over {len(moves)} moves")
    return 0 if rows and all(r[5] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
