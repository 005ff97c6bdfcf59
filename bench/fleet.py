"""Fleet scaling: 1, 2, 4 and 8 cells sorting at once on one router with the shared sorter, motion and
recorder, the sims paced to the wall clock as real arms are (SONRT_SIM_REALTIME=true).

    .venv/bin/python bench/fleet.py [--cells 1,2,4,8] [--jobs 3] [--first-seed 0] [--motion-pool 1]

Each fleet size is a fresh fleet of real processes (`sonrt up --fleet`, through the harness). Every cell
sorts the same `--jobs` seeded layouts (seeds first_seed, first_seed + 1, ...) to R,G,B,_,_,_, one after
the other, all cells at once (the same work per cell at every fleet size), through the fleet API (`POST /cells/{cell}/sort`) and the cells' own event
streams. Printed per fleet size:

- per-cell throughput: moves per wall minute of each cell (with the sims in real time, wall time is
  robot time), its ratio to one cell's, and the job wall times;
- the Zenoh query round trip through the router, p50/p99: a probe in this process queries, every 100 ms,
  a queryable of a second session of this process (client to router to client), while the fleet runs;
- the shared services' queues (their own figures: how long a request waited for its cell's worker);
- CPU over the run, as cores: the router (the launcher's process), each shared service, the cells'
  own services per cell, and the machine's total against its core count;
- CPU per cell, as issue #29 counts it: the cell's own processes plus its share (1/cells) of the
  shared ones and of the router, per service, with the simulator and without it (a cell with a real
  arm); and this benchmark's own CPU (its clients and probe), apart.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import psutil

from schemas.common import shelf_text
from schemas.fleet import FleetCell, ServiceStats, StatsQuery
from schemas.keys import pool_stats
from schemas.sim import LayoutReply, SimReset
from sonrt.bus import RequestFailed, open_session, request
from sonrt_tools.client import api_client, job, job_events
from sonrt_tools.harness import StartedFleet, launcher_children, started_fleet
from sonrt_tools.runner import SHARED_SERVICES

TARGET = ["R", "G", "B", None, None, None]
JOB_TIMEOUT_S = 900.0
PROBE_PERIOD_S = 0.1
PROBE_KEY = "bench/fleet/probe"


@dataclass
class CellRun:
    cell: str
    moves: int = 0
    wall_s: float = 0.0  # from its first job's start to its last job's end
    job_wall_s: list[float] = field(default_factory=list)
    robot_s: float = 0.0
    failures: list[str] = field(default_factory=list)

    @property
    def moves_per_min(self) -> float:
        return 60 * self.moves / self.wall_s if self.wall_s else 0.0


def cpu_seconds(pid: int) -> float:
    try:
        times = psutil.Process(pid).cpu_times()
    except psutil.NoSuchProcess:
        return 0.0
    return times.user + times.system


def machine_cpu_seconds() -> float:
    """CPU seconds all cores have been busy (not idle nor waiting for I/O), since boot."""
    times = psutil.cpu_times()
    return sum(times) - times.idle - times.iowait - times.guest - times.guest_nice  # guest time is in user


def children(launcher: int) -> dict[int, str]:
    """The launcher's children: pid -> what it runs (`motion#0`, or `executive@cell3` for a cell's own)."""
    named = {}
    for child in launcher_children(launcher):
        if child.service in SHARED_SERVICES or child.service == "fleet":
            named[child.pid] = f"{child.service}#{child.env.get('SONRT_FLEET_POOL_INDEX', '0')}"
        else:
            named[child.pid] = f"{child.service}@{child.env.get('SONRT_CELL', '')}"
    return named


class Probe:
    """Query round trips through the router: this process's two client sessions, one asking, one answering."""

    def __init__(self, endpoint: str):
        self.asker = open_session(connect=[endpoint])
        self.answerer = open_session(connect=[endpoint])
        self.queryable = self.answerer.declare_queryable(PROBE_KEY, lambda query: query.reply(PROBE_KEY, b"pong"))
        self.round_trips: list[float] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.wait(PROBE_PERIOD_S):
            started = time.perf_counter()
            replies = list(self.asker.get(PROBE_KEY, timeout=2.0))
            if replies and replies[0].ok is not None:
                self.round_trips.append(time.perf_counter() - started)

    def close(self) -> list[float]:
        self.stop.set()
        self.thread.join()
        self.queryable.undeclare()
        self.asker.close()
        self.answerer.close()
        return self.round_trips


def sort_cell(
    fleet: StartedFleet, session, cell: str, seeds: list[int], run: CellRun, start: threading.Barrier
) -> None:
    start.wait()
    began = time.monotonic()
    with (
        fleet.api_client(timeout_s=60) as api,
        api_client(fleet.cell_api(cell), timeout_s=60, token=fleet.token) as own,
    ):
        for seed in seeds:
            layout = request(session, f"sonrt/{cell}/sim/reset", SimReset(seed=seed), LayoutReply, timeout_s=30).layout
            answer = api.post(f"/cells/{cell}/sort", json={"target": TARGET})
            if answer.status_code != 202:
                run.failures.append(f"seed {seed}: {answer.status_code} {answer.text}")
                continue
            job_id = answer.json()["job_id"]
            for _ in job_events(own, job_id, read_timeout_s=JOB_TIMEOUT_S):
                pass
            record = job(own, job_id)
            if record.state != "succeeded":
                run.failures.append(f"seed {seed} ({shelf_text(layout)}): {record.state}: {record.error}")
            run.moves += record.moves_done
            run.robot_s += record.robot_motion_s
            run.job_wall_s.append((record.finished_at or 0) - (record.started_at or 0))
    run.wall_s = time.monotonic() - began


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def run_fleet(count: int, jobs: int, first_seed: int, motion_pool: int) -> dict:
    cells = [FleetCell(id=f"cell{k}") for k in range(1, count + 1)]
    env = {"SONRT_SIM_REALTIME": "true", "SONRT_LOG_LEVEL": "WARNING"}
    with tempfile.TemporaryDirectory(prefix="sonrt-fleet-") as workdir:
        t0 = time.monotonic()
        with started_fleet(Path(workdir), cells, motion_pool=motion_pool, env=env, ready_timeout_s=600) as fleet:
            up_s = time.monotonic() - t0
            session = fleet.session()
            probe = Probe(fleet.endpoint)
            processes = children(fleet.process.pid)
            runs = {c.id: CellRun(c.id) for c in cells}
            start = threading.Barrier(count + 1)
            threads = [
                threading.Thread(
                    target=sort_cell,
                    args=(fleet, session, c.id, [first_seed + j for j in range(jobs)], runs[c.id], start),
                )
                for c in cells
            ]
            for thread in threads:
                thread.start()
            start.wait()
            cpu_before = {pid: cpu_seconds(pid) for pid in [fleet.process.pid, *processes, os.getpid()]}
            machine_before, wall_before = machine_cpu_seconds(), time.monotonic()
            for thread in threads:
                thread.join()
            wall = time.monotonic() - wall_before
            cpu = {pid: (cpu_seconds(pid) - before) / wall for pid, before in cpu_before.items()}
            machine = (machine_cpu_seconds() - machine_before) / wall
            stats = []
            for service in SHARED_SERVICES:
                for index in range(motion_pool if service == "motion" else 1):
                    try:
                        stats.append(request(session, pool_stats(service, index), StatsQuery(), ServiceStats, 5.0))
                    except RequestFailed as exc:
                        print(f"  no figures from {service} #{index}: {exc}", file=sys.stderr)
            round_trips = probe.close()
            session.close()
    per_cell_cpu: dict[str, float] = {}
    own_cpu: dict[str, float] = {}  # each own service, summed over the cells
    shared_cpu: dict[str, float] = {}
    for pid, name in processes.items():
        if "@" in name:
            service, cell = name.split("@")
            per_cell_cpu[cell] = per_cell_cpu.get(cell, 0.0) + cpu.get(pid, 0.0)
            own_cpu[service] = own_cpu.get(service, 0.0) + cpu.get(pid, 0.0)
        else:
            shared_cpu[name] = cpu.get(pid, 0.0)
    return {
        "cells": count,
        "up_s": up_s,
        "runs": list(runs.values()),
        "round_trips": round_trips,
        "stats": stats,
        "router": cpu[fleet.process.pid],
        "shared": shared_cpu,
        "per_cell": per_cell_cpu,
        "own": {k: v / count for k, v in own_cpu.items()},
        "machine": machine,
        "bench": cpu[os.getpid()],
        "wall": wall,
    }


def cell_budget(result: dict) -> dict[str, float]:
    """One cell's CPU in cores by service: its own services' mean over the cells, plus 1/cells of each shared
    one (the motion pool summed) and of the router."""
    count = result["cells"]
    budget = dict(result["own"])
    for name, cores in result["shared"].items():
        service = name.split("#")[0]
        budget[service] = budget.get(service, 0.0) + cores / count
    budget["router"] = result["router"] / count
    return budget


def report(results: list[dict]) -> None:
    base = statistics.mean(r.moves_per_min for r in results[0]["runs"]) if results else 0.0
    print(
        f"\n{'cells':>5} {'up s':>5} {'moves/min per cell':>24} {'vs 1 cell':>10} {'job wall s p50':>14} {'RTT ms p50/p99':>15} "
        f"{'router':>7} {'shared':>7} {'per cell':>8} {'machine':>8}"
    )
    for r in results:
        rates = [run.moves_per_min for run in r["runs"]]
        walls = [w for run in r["runs"] for w in run.job_wall_s]
        rtt = [1e3 * t for t in r["round_trips"]]
        per_cell = statistics.mean(r["per_cell"].values()) if r["per_cell"] else 0.0
        print(
            f"{r['cells']:>5} {r['up_s']:>5.0f} {statistics.mean(rates):>8.2f} (min {min(rates):5.2f}, max {max(rates):5.2f}) "
            f"{min(rates) / base if base else 0:>9.2f}x {statistics.median(walls):>14.1f} {percentile(rtt, 50):>6.2f}/{percentile(rtt, 99):<8.2f} "
            f"{r['router']:>6.2f}c {sum(r['shared'].values()):>6.2f}c {per_cell:>7.2f}c {r['machine']:>7.2f}c"
        )
    print("\nshared services: CPU (cores) over the run; queue wait per request key, p50/p99/max ms (requests)")
    for r in results:
        for s in r["stats"]:
            queues = "; ".join(
                f"{k} {q.wait_p50_ms:.2f}/{q.wait_p99_ms:.2f}/{q.wait_max_ms:.2f} ({q.requests})"
                for k, q in sorted(s.queues.items())
            )
            name = f"{s.service}#{s.pool_index}"
            print(f"  {r['cells']} cells: {name:<10} {r['shared'].get(name, 0.0):.2f}c  {queues}")
    print("\nCPU per cell (cores): its own services plus its share of the shared ones and of the router")
    for r in results:
        budget = cell_budget(r)
        total = sum(budget.values())
        print(
            f"  {r['cells']} cells: {total:.3f}c with the simulator, {total - budget.get('sim_arm', 0.0):.3f}c without; "
            + ", ".join(f"{name} {cores:.3f}" for name, cores in sorted(budget.items(), key=lambda kv: -kv[1]))
            + f"; this benchmark {r['bench']:.3f}c apart"
        )
    print("\na cell's own services, CPU per cell (cores):")
    for r in results:
        print(f"  {r['cells']} cells: " + ", ".join(f"{name} {cores:.2f}c" for name, cores in sorted(r["own"].items())))
    print(f"\nthis machine: {os.cpu_count()} cores; CPU in cores (1.00c = one core busy the whole run)")
    for r in results:
        for run in r["runs"]:
            if run.failures:
                print(f"  {r['cells']} cells, {run.cell}: {'; '.join(run.failures)}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cells", default="1,2,4,8", help="fleet sizes, comma-separated")
    parser.add_argument("--jobs", type=int, default=3, help="sorts per cell, one after the other")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--motion-pool", type=int, default=1)
    args = parser.parse_args()
    results = []
    for count in [int(c) for c in args.cells.split(",")]:
        print(f"fleet of {count} cell(s): starting", flush=True)
        results.append(run_fleet(count, args.jobs, args.first_seed, args.motion_pool))
        r = results[-1]
        print(f"  {count} cell(s): {sum(run.moves for run in r['runs'])} moves in {r['wall']:.0f} s", flush=True)
    report(results)
    return 0 if not any(run.failures for r in results for run in r["runs"]) else 1


if __name__ == "__main__":
    sys.exit(main())
