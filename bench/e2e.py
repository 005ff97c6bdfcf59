"""End-to-end benchmark: the whole cell as real processes, sorting seeded random layouts.

    .venv/bin/python bench/e2e.py [--seeds 5] [--first-seed 0] [--target R,G,B,_,_,_]

Starts the whole cell through the harness (free ports, a throw-away job database), then per
seed: resets the simulator to that seed's layout, POSTs /sort, follows the job to its end and checks
the simulator's truth against the target (only this script and the tests read truth; the executive
never does). Prints per job and per move: wall time, robot motion time (sim s), captures, re-plans.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

from schemas.common import parse_shelf, shelf_text
from schemas.executive import JobRecord
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import request
from sonrt_tools.client import job, job_events
from sonrt_tools.harness import CellNotReady, started_cell

JOB_TIMEOUT_S = 900.0


def run_job(api: httpx.Client, target) -> tuple[JobRecord, float]:
    started = time.monotonic()
    answer = api.post("/sort", json={"target": target})
    answer.raise_for_status()
    job_id = answer.json()["job_id"]
    for _ in job_events(api, job_id, read_timeout_s=JOB_TIMEOUT_S):
        pass  # the stream ends when the job does
    return job(api, job_id), time.monotonic() - started


def run_seed(session, keys, api: httpx.Client, seed: int, target) -> tuple:
    """One seeded layout sorted: (seed, layout, the job's record, wall s, truth, the job agrees with truth)."""
    layout = request(session, keys.sim_reset, SimReset(seed=seed), LayoutReply, timeout_s=30).layout
    record, wall = run_job(api, target)
    truth = request(session, keys.sim_truth, SimTruthRequest(), SimTruth, timeout_s=30).layout
    agrees = (truth == target) == (record.state == "succeeded")
    print(
        f"seed {seed:3d}  {shelf_text(layout):<13} -> {record.state:<9} moves {record.moves_done} "
        f"wall {wall:6.1f} s  robot {record.robot_motion_s:6.1f} s  captures {record.scans:2d}  "
        f"replans {record.replans}  grasp retries {record.grasp_retries}  truth {shelf_text(truth)}"
        f"{'' if agrees else '  DISAGREES WITH TRUTH'}" + (f"  ({record.error})" if record.error else ""),
        flush=True,
    )
    return seed, layout, record, wall, truth, agrees


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--target", default="R,G,B,_,_,_")
    args = parser.parse_args()
    target = parse_shelf(args.target)

    rows, moves = [], []
    try:
        with tempfile.TemporaryDirectory(prefix="sonrt-e2e-") as workdir, started_cell(Path(workdir)) as cell:
            session = cell.session()
            try:
                with cell.api_client() as api:
                    for seed in range(args.first_seed, args.first_seed + args.seeds):
                        rows.append(run_seed(session, cell.keys, api, seed, target))
                        moves.extend(rows[-1][2].moves)
            finally:
                session.close()
    except CellNotReady as exc:
        print(f"the cell did not come up: {exc}", file=sys.stderr)
        return 1

    succeeded = [r for r in rows if r[2].state == "succeeded"]
    print(
        f"\njobs: {len(rows)}, succeeded {len(succeeded)}, job state agrees with sim truth in {sum(r[5] for r in rows)}"
    )
    if rows:
        print(
            f"per job:  wall median {statistics.median(r[3] for r in rows):.1f} s, "
            f"robot motion median {statistics.median(r[2].robot_motion_s for r in rows):.1f} s, "
            f"captures mean {statistics.mean(r[2].scans for r in rows):.1f}, "
            f"replans total {sum(r[2].replans for r in rows)}"
        )
    if moves:
        print(
            f"per move: wall median {statistics.median(m.wall_s for m in moves):.1f} s, "
            f"robot motion median {statistics.median(m.robot_motion_s for m in moves):.1f} s over {len(moves)} moves"
        )
    return 0 if rows and all(r[5] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
