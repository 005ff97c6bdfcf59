"""Motion benchmark: IK, ruckig, collision checks, and pick-and-place time in the simulator, direct vs via_home.

Run: .venv/bin/python bench/motion.py [--pairs N]   (N ordered slot pairs in the simulator; default all 30)
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from services.motion.collision import CollisionScene, book_boxes, shelf_boxes
from services.motion.executor import ExecutionError, execute_plan, plan_reply
from services.motion.grasps import BookBox, slot_center
from services.motion.ik import ik_solutions, posture_cost, random_restarts, solve_ik
from services.motion.primitives import Planner
from services.motion.trajectory import Limits, plan_segment
from sonrt.config import load_cell_config
from sonrt.robot_model import Q_MAX, Q_MIN, load_arm_model


def percentiles(values: list[float]) -> str:
    p50, p99 = np.percentile(np.array(values) * 1e3, [50, 99])
    return f"p50 {p50:.3f} ms, p99 {p99:.3f} ms"


def bench_ik(arm, count: int = 1000) -> None:
    rng = np.random.default_rng(0)
    data = arm.model.createData()
    times, solved = [], 0
    for i in range(count):
        pin.framesForwardKinematics(arm.model, data, rng.uniform(Q_MIN, Q_MAX))
        target = data.oMf[arm.tool_frame_id].copy()
        start = time.perf_counter()
        result = solve_ik(arm, target, rng=np.random.default_rng(i))
        times.append(time.perf_counter() - start)
        solved += result.success
    print(f"IK, {count} random reachable poses: success {solved / count:.1%}, {percentiles(times)}")


def searched_solutions(arm, target, preferred, candidates: int) -> list[np.ndarray]:
    """The search the closed form replaced: a descent from the preferred posture, then 39 from random
    ones, ranked by comfort."""
    first = solve_ik(arm, target, preferred, max_restarts=0)
    found = [first.q] if first.success else []
    found += random_restarts(arm, arm.model.createData(), target, arm.tool_frame_id, None, 39, 1e-4, 1e-3)
    return sorted(found, key=lambda q: posture_cost(q, preferred, arm.limits))[:candidates]


def bench_ik_candidates(arm, cell, count: int = 300) -> None:
    """What motion does for each grasp and place pose: its ranked IK candidates (MotionSettings'
    ik_candidates), each collision-checked, by the closed form and by the search it replaced."""
    from schemas.settings import MotionSettings

    candidates = MotionSettings().ik_candidates
    home = np.array(cell.poses.home)
    scene = CollisionScene(arm, shelf_boxes(cell.shelf))
    rng = np.random.default_rng(3)
    data = arm.model.createData()
    times = {"closed form": [], "search": []}
    solved = {"closed form": 0, "search": 0}
    comfort = []
    for _ in range(count):
        pin.framesForwardKinematics(arm.model, data, rng.uniform(Q_MIN, Q_MAX))
        target = data.oMf[arm.tool_frame_id].copy()
        best = {}
        for name, solve in (
            ("closed form", lambda: ik_solutions(arm, target, home)[:candidates]),
            ("search", lambda: searched_solutions(arm, target, home, candidates)),
        ):
            start = time.perf_counter()
            found = solve()
            [scene.in_collision(q) for q in found]
            times[name].append(time.perf_counter() - start)
            solved[name] += bool(found)
            best[name] = posture_cost(found[0], home, arm.limits) if found else None
        if best["closed form"] is not None and best["search"] is not None:
            comfort.append(best["closed form"] / best["search"])
    for name in times:
        print(
            f"IK candidates ({candidates}, collision-checked), {count} random reachable poses, {name}: "
            f"success {solved[name] / count:.1%}, {percentiles(times[name])}"
        )
    ratio = np.median(times["closed form"]) / np.median(times["search"])
    print(
        f"IK candidates: closed form / search, median time {ratio:.3f}; posture cost of the best, "
        f"closed form / search: mean {np.mean(comfort):.3f}, worst {np.max(comfort):.3f}"
    )


def bench_ruckig(count: int = 1000) -> None:
    rng = np.random.default_rng(1)
    limits = Limits.official(1.0)
    times = []
    for _ in range(count):
        a, b = rng.uniform(Q_MIN, Q_MAX), rng.uniform(Q_MIN, Q_MAX)
        start = time.perf_counter()
        plan_segment(a, b, limits)
        times.append(time.perf_counter() - start)
    print(f"ruckig segment (7 joints, with the limit checks): {percentiles(times)}")


def bench_collision(arm, cell, count: int = 1000) -> None:
    book = BookBox.of(cell.books[0])
    books = {f"book{s}": (slot_center(cell.shelf, s, book), book) for s in (1, 4)}
    rng = np.random.default_rng(2)
    for label, scene in (
        ("empty hand", CollisionScene(arm, shelf_boxes(cell.shelf) + book_boxes(books))),
        (
            "holding a book",
            CollisionScene(load_arm_model(book.thickness), shelf_boxes(cell.shelf) + book_boxes(books), book),
        ),
    ):
        configurations = rng.uniform(Q_MIN, Q_MAX, (count, 7))
        times = []
        for q in configurations:
            start = time.perf_counter()
            scene.in_collision(q)
            times.append(time.perf_counter() - start)
        print(
            f"collision check per configuration ({label}, {scene.num_pairs} pairs, FK included): {percentiles(times)}"
        )


def slot_pairs(cell) -> list[tuple[int, int]]:
    slots = range(cell.shelf.num_slots)
    return [(a, b) for a in slots for b in slots if a != b]


def chained_pairs(count: int) -> list[tuple[int, int]]:
    """Every ordered pair of `count` slots once, each move starting where the last one placed the book:
    an Eulerian circuit of the complete directed graph (Hierholzer)."""
    unused = {a: [b for b in range(count) if b != a] for a in range(count)}
    stack, circuit = [0], []
    while stack:
        if unused[stack[-1]]:
            stack.append(unused[stack[-1]].pop())
        else:
            circuit.append(stack.pop())
    circuit.reverse()
    return list(zip(circuit, circuit[1:]))


def pick_and_place(sim, planner, cell, source, target, others, strategy) -> tuple[float, list[float], bool]:
    """Plan and run one move on the simulator: (robot motion time [s], planning times [s], success)."""
    book = BookBox.of(cell.books[0])
    planning = []
    start = time.perf_counter()
    pick = planner.pick(
        np.array(sim.arm_state().q), slot_center(cell.shelf, source, book), book, others, strategy=strategy
    )
    planning.append(time.perf_counter() - start)
    picked = execute_plan(sim, plan_reply("pick", pick))
    start = time.perf_counter()
    place = planner.place(np.array(sim.arm_state().q), target, book, others, strategy=strategy)
    planning.append(time.perf_counter() - start)
    placed = execute_plan(sim, plan_reply("place", place))
    ok = sim.book_slot(cell.books[0].id) == target and not picked.contacts and not placed.contacts
    if not ok:
        print(
            f"  {strategy} {source}->{target}: slot {sim.book_slot(cell.books[0].id)}, contacts {picked.contacts + placed.contacts}"
        )
    return picked.executed_duration_s + placed.executed_duration_s, planning, ok


def report(
    title: str, motion: dict[str, list[float]], planning: dict[str, list[float]], failures: dict[str, int]
) -> None:
    for strategy, values in motion.items():
        print(
            f"{title}, {strategy}: mean robot motion {np.mean(values):.2f} s (sim) per pick-and-place over {len(values)} moves, "
            f"{failures[strategy]} failed; planning p50 {np.median(planning[strategy]):.2f} s per primitive"
        )
    print(
        f"{title}: direct is {1 - np.mean(motion['direct']) / np.mean(motion['via_home']):.1%} faster than via_home per move"
    )


def bench_sim(cell, pairs: int) -> None:
    from services.sim_arm.simulator import Simulator

    sim = Simulator(cell)
    planner = Planner(cell)
    strategies = ("direct", "via_home")

    # Each pair on its own: a reset (arm at home), the book in the source slot, the two others beside.
    motion, planning = {s: [] for s in strategies}, {s: [] for s in strategies}
    failures = {s: 0 for s in strategies}
    for source, target in slot_pairs(cell)[:pairs]:
        layout = [None] * cell.shelf.num_slots
        layout[source] = cell.books[0].cls
        others = {}
        free = [s for s in range(cell.shelf.num_slots) if s not in (source, target)]
        for slot, other in zip(free, cell.books[1:]):
            layout[slot] = other.cls
            others[other.id] = (slot_center(cell.shelf, slot, BookBox.of(other)), BookBox.of(other))
        for strategy in strategies:
            sim.reset(layout=layout)
            try:
                seconds, spent, ok = pick_and_place(sim, planner, cell, source, target, others, strategy)
            except ExecutionError as exc:  # the arm stopped it (a reflex): a failed move, said
                print(f"  {strategy} {source}->{target}: {exc}")
                failures[strategy] += 1
                continue
            motion[strategy].append(seconds)
            planning[strategy] += spent
            failures[strategy] += not ok
    report("single moves from home, two neighbours", motion, planning, failures)
    print_ik_cache(planner)

    # A sorting run: one book moved through every ordered pair in turn, each move starting where the
    # arm ended the last (home for via_home, the last retreat for direct).
    motion, planning = {s: [] for s in strategies}, {s: [] for s in strategies}
    failures = {s: 0 for s in strategies}
    chain = chained_pairs(cell.shelf.num_slots)[:pairs]
    for strategy in strategies:
        layout = [None] * cell.shelf.num_slots
        layout[chain[0][0]] = cell.books[0].cls
        sim.reset(layout=layout)
        for source, target in chain:
            try:
                seconds, spent, ok = pick_and_place(sim, planner, cell, source, target, {}, strategy)
            except ExecutionError as exc:  # the book is not where the chain's next move expects it: the chain ends
                print(f"  {strategy} {source}->{target}: {exc}; the rest of the chain not run")
                failures[strategy] += 1
                break
            motion[strategy].append(seconds)
            planning[strategy] += spent
            failures[strategy] += not ok
    report("chained moves, one book", motion, planning, failures)
    print_ik_cache(planner)
    sim.close()


def print_ik_cache(planner: Planner) -> None:
    """The kept IK candidates' hit rate so far (then counted afresh). The picks here are at their slot's
    exact centre, so a pick is found again as a place is; a perceived centroid is found again only
    when the book is seen where it was (sonrt up's motion logs the hit rate of real jobs at exit)."""
    cache = planner.ik_cache
    print(
        f"  IK candidates asked again (ik_cache.py): {cache.hits} of {cache.hits + cache.misses}, {cache.hit_rate:.0%}"
    )
    cache.hits = cache.misses = 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pairs", type=int, default=30, help="slot pairs run in the simulator (0: skip)")
    args = parser.parse_args()
    arm = load_arm_model()
    cell = load_cell_config()
    bench_ik(arm)
    bench_ik_candidates(arm, cell)
    bench_ruckig()
    bench_collision(arm, cell)
    if args.pairs:
        bench_sim(cell, args.pairs)


if __name__ == "__main__":
    main()
