"""Sorter benchmark, in-process part: plan latency (N=6, N=100 with 3 classes) and the optimal planner
against the paper's algorithm on the paper's case (and on five books with one empty slot).

Run: .venv/bin/python bench/sorter.py   (from the repository root)
"""

from __future__ import annotations

import itertools
import os
import random
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from schemas.sorter import PlanReply, PlanRequest  # noqa: E402
from services.sorter.geometry import default_slot_positions  # noqa: E402
from services.sorter.planner import plan  # noqa: E402

PAPER_TARGET = ["R", "G", "B", None, None, None]


def percentiles(samples_s: list[float]) -> tuple[float, float]:
    """(p50, p99) in milliseconds."""
    ordered = sorted(samples_s)
    pick = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))]  # noqa: E731
    return pick(0.50) * 1e3, pick(0.99) * 1e3


def time_plans(requests: list[PlanRequest], positions, rounds: int) -> tuple[list[float], list[float]]:
    """(wall, CPU) time of each plan() call (request already parsed; the reply model built), every round.

    CPU time (this thread's) leaves out the time the process waited for a core: on a loaded machine
    the wall p99 is mostly that wait."""
    wall, cpu = [], []
    for _ in range(rounds):
        for req in requests:
            start, start_cpu = time.perf_counter(), time.thread_time()
            plan(req, positions)
            cpu.append(time.thread_time() - start_cpu)
            wall.append(time.perf_counter() - start)
    return wall, cpu


def latency_line(label: str, requests, positions, rounds: int, target: str, digits: int) -> str:
    wall, cpu = time_plans(requests, positions, rounds)
    (w50, w99), (c50, c99) = percentiles(wall), percentiles(cpu)
    ms = lambda x: f"{x:.{digits}f} ms"  # noqa: E731
    return (
        f"plan latency {label}: wall p50 {ms(w50)}  p99 {ms(w99)}  max {ms(max(wall) * 1e3)}"
        f"  | CPU p50 {ms(c50)}  p99 {ms(c99)}  ({target})"
    )


def paper_case_starts() -> list[list]:
    return [list(s) for s in sorted(set(itertools.permutations(["R", "G", "B", None, None, None])), key=str)]


def six_slot_requests() -> list[PlanRequest]:
    return [PlanRequest(current=s, target=PAPER_TARGET) for s in paper_case_starts()]


def hundred_slot_requests(count: int = 30, seed: int = 0) -> tuple[list[PlanRequest], list]:
    """N = 100, 3 classes, 60..95 items shuffled; target: the classes in blocks, then the empty slots.
    Slots on a 10 x 10 grid, 15 cm along a row, 30 cm between rows."""
    rng = random.Random(seed)
    positions = [(0.5, 0.15 * (k % 10), 0.30 * (k // 10)) for k in range(100)]
    requests = []
    for _ in range(count):
        items = [rng.choice("RGB") for _ in range(rng.randint(60, 95))]
        target = sorted(items) + [None] * (100 - len(items))
        current = target[:]
        rng.shuffle(current)
        requests.append(PlanRequest(current=current, target=target, slot_positions=positions))
    return requests, positions


def compare_strategies(starts: list[list], target: list) -> dict[str, dict[str, float]]:
    out = {}
    for strategy in ("optimal", "paper"):
        replies = [plan(PlanRequest(current=s, target=target, strategy=strategy)) for s in starts]
        out[strategy] = {
            "moves": statistics.mean(r.num_moves for r in replies),
            "travel": statistics.mean(r.travel_m for r in replies),
            "extra": sum(r.num_moves > r.lower_bound for r in replies),
            "worst": max(r.num_moves - r.lower_bound for r in replies),
            "failed": sum(not r.feasible for r in replies),
        }
    return out


def in_process_report() -> list[str]:
    lines = [f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores"]
    positions6 = default_slot_positions()
    six = six_slot_requests()
    time_plans(six, positions6, 2)  # warm up
    lines.append(latency_line("N=6 (the 120 paper-case starts x 25)", six, positions6, 25, "target p99 < 1 ms", 3))

    hundred, positions100 = hundred_slot_requests()
    moves = statistics.mean(plan(r, positions100).num_moves for r in hundred)
    label = f"N=100, 3 classes ({len(hundred)} shelves x 3, mean {moves:.1f} moves)"
    lines.append(latency_line(label, hundred, positions100, 3, "target < 100 ms", 1))

    cmp = compare_strategies(paper_case_starts(), PAPER_TARGET)
    for strategy, row in cmp.items():
        lines.append(
            f"paper case, 120 starts, {strategy:>7}: mean moves {row['moves']:.3f}  mean travel {row['travel']:.3f} m  "
            f"starts with extra moves {row['extra']}  worst extra {row['worst']}  failed {row['failed']}"
        )

    five = [list(s) for s in sorted(set(itertools.permutations(["R", "G", "B", "Y", "K", None])), key=str)]
    cmp = compare_strategies(five, ["R", "G", "B", "Y", "K", None])
    lines.append(
        "one empty slot (5 books R,G,B,Y,K, target R,G,B,Y,K,_; 720 starts): mean moves optimal "
        f"{cmp['optimal']['moves']:.3f} vs paper {cmp['paper']['moves']:.3f}, paper worse on {cmp['paper']['extra']}, "
        f"worst extra {cmp['paper']['worst']}"
    )
    return lines


ECHO = """
import sys
from sonrt.bus import decode, encode, open_session
from schemas.sorter import PlanRequest
from services.sorter.geometry import default_slot_positions
from services.sorter.planner import plan
from sonrt.config import load_cell_config

endpoint, key, work = sys.argv[1:4]
positions = default_slot_positions(load_cell_config())


def on_query(query):
    payload = query.payload.to_bytes()
    if work == "echo":
        query.reply(query.key_expr, payload)
        return
    data, encoding = encode(plan(decode(payload, str(query.encoding), PlanRequest), positions))
    query.reply(query.key_expr, data, encoding=encoding)


session = open_session(connect=[endpoint])
queryable = session.declare_queryable(key, on_query)
print("ready", flush=True)
try:
    sys.stdin.read()  # until the bench closes it
finally:
    queryable.undeclare()
    session.close()
"""


def zenoh_round_trip_report(queries: int = 2000) -> list[str]:
    """Query round trip through the sorter as a real process behind `sonrt up sorter` on loopback, and through a
    bare zenoh queryable in a process of its own on the same router, which returns the request's bytes
    unchanged: the same payload, the queries interleaved one for one, so both see the same machine."""
    import re
    import socket
    import subprocess

    from schemas.keys import Keys
    from sonrt.bus import encode, open_session, request

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        endpoint = f"tcp/127.0.0.1:{sock.getsockname()[1]}"
    cell = subprocess.Popen(
        [sys.executable, "-m", "sonrt_tools.cli", "up", "sorter", "--listen", endpoint],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        env=dict(os.environ, SONRT_CELL="bench"),
    )
    bares: list[subprocess.Popen] = []
    try:
        for line in cell.stdout:  # blocks until the launcher reports the service up (or exits)
            if re.search(r"all services up|FAILED", line):
                break
        # the bare echo, and the sorter's own work (decode, plan, encode) in a bare queryable's callback
        for work in ("echo", "plan"):
            bare = subprocess.Popen(
                [sys.executable, "-c", ECHO, endpoint, f"bench/{work}", work],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
            )
            bares.append(bare)
            assert bare.stdout is not None and bare.stdout.readline().strip() == "ready"
        session = open_session(connect=[endpoint])
        try:
            key = Keys("bench").sorter_plan
            req = PlanRequest(current=["G", "B", None, "R", None, None], target=PAPER_TARGET)
            payload, encoding = encode(req)

            def echoed() -> None:
                replies = list(session.get("bench/echo", payload=payload, encoding=encoding, timeout=5.0))
                assert replies and replies[0].ok is not None and replies[0].ok.payload.to_bytes() == payload

            asks = {
                "sorter": lambda: request(session, key, req, PlanReply),
                "echo": echoed,
                "plan": lambda: request(session, "bench/plan", req, PlanReply),
            }
            times: dict[str, list[float]] = {name: [] for name in asks}
            for round_ in range(queries + 100):  # the first 100 warm up
                for name, ask in asks.items():
                    start = time.perf_counter()
                    ask()
                    if round_ >= 100:
                        times[name].append(time.perf_counter() - start)
        finally:
            session.close()
    finally:
        for bare in bares:
            bare.communicate(timeout=10)  # closes its stdin: it closes its session and exits
        cell.terminate()
        cell.wait(timeout=10)
    figures = {name: percentiles(samples) for name, samples in times.items()}
    (p50, p99), (e50, e99), (w50, w99) = figures["sorter"], figures["echo"], figures["plan"]
    paired = statistics.median(t / e for t, e in zip(times["sorter"], times["echo"]))
    return [
        f"Zenoh query round trip, loopback router, {queries} queries each, interleaved, {len(payload)} B payload:",
        f"  the sorter (N=6 plan, sonrt up sorter):            p50 {p50:.3f} ms  p99 {p99:.3f} ms",
        f"  a bare echo queryable (its own process):           p50 {e50:.3f} ms  p99 {e99:.3f} ms",
        f"  a bare queryable doing the sorter's decode, plan, encode: p50 {w50:.3f} ms  p99 {w99:.3f} ms",
        f"  sorter / echo: p50 {p50 / e50:.2f}, median of the pairs {paired:.2f} (target at most 1.3);"
        f" sorter / the bare one doing its work: p50 {p50 / w50:.2f} (the service's own wrapping)",
    ]


def main() -> int:
    for line in in_process_report() + zenoh_round_trip_report():
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
