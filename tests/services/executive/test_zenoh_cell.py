"""The Zenoh cell on a real router: the real sorter service, liveliness, and a dependency lost mid-request."""

from __future__ import annotations

import threading
import time

import pytest

from schemas import endpoints
from schemas.perception import Anomaly, PerceivedBook, ScanRequest, ShelfState
from services.executive.cell import DependencyLost
from services.executive.zenoh_cell import ZenohCell, scan_from_state
from sonrt.bus import ServiceNode, open_session
from sonrt.config import load_cell_config

CELL = "exectest"
WAIT_S = 10.0


def test_outside_shelf_anomalies_become_books_off_the_shelf():
    state = ShelfState(
        slots=["R", None, None, None, None, None],
        anomalies=[
            Anomaly(kind="outside_shelf", slot=2, classes=["B"], detail="below the shelf"),
            Anomaly(kind="two_in_slot", slot=4, classes=["G", "G"], detail="two books"),
            Anomaly(kind="unknown_occupied", slot=5, detail="slot 5 holds something no color class matches"),
        ],
        rows_scanned=[0, 1],
        ok=False,
        books=[PerceivedBook(slot=0, cls="R", center=(0.5, 0.15, 0.5), size=(0.035, 0.12, 0.2))],
    )
    config = load_cell_config()
    scan = scan_from_state(state, config)
    assert scan.off_shelf == ("B",)
    assert scan.problems == ("two_in_slot at slot 4: two books",)
    # an object of no known color: in its slot for the planner, an obstacle where a book would stand
    assert scan.slots == ("R", None, None, None, None, "?")
    assert scan.centroids == {0: (0.5, 0.15, 0.5), 5: config.book_center(5)}
    assert scan.sizes == {0: (0.035, 0.12, 0.2), 5: config.book_size()}


@pytest.fixture
def bus(router_endpoint):
    nodes: list[ServiceNode] = []

    def node(name: str) -> ServiceNode:
        nodes.append(ServiceNode(name, session=open_session(connect=[router_endpoint]), cell=CELL))
        return nodes[-1]

    yield node
    for n in reversed(nodes):
        n.close()


@pytest.fixture
def cell(bus):
    cell = ZenohCell(bus("executive"))
    yield cell
    cell.close()


def wait_until_gone(cell: ZenohCell, name: str) -> None:
    with cell._changed:  # the cell's own condition: notified on every liveliness change
        assert cell._changed.wait_for(lambda: name in cell.missing_services(), WAIT_S)


def test_plans_with_the_real_sorter_and_notices_it_leaving(bus, cell):
    from services.sorter.service import setup

    sorter = bus("sorter")
    setup(sorter)
    sorter.declare_alive()
    assert cell.wait_for_services({"sorter"}, WAIT_S) == set()
    assert cell.missing_services() == {"arm", "camera", "perception", "motion"}

    plan = cell.plan(["G", "B", None, "R", None, None], ["R", "G", "B", None, None, None])
    assert plan.feasible and [(m.item, m.src, m.dst) for m in plan.moves] == [("B", 1, 2), ("G", 0, 1), ("R", 3, 0)]
    infeasible = cell.plan(["R", "G", "B", None, None, None], ["R", "R", "B", None, None, None])
    assert not infeasible.feasible and infeasible.reason

    sorter.close()
    wait_until_gone(cell, "sorter")
    with pytest.raises(DependencyLost, match="sorter lost"):
        cell.plan(["G", "B", None, "R", None, None], ["R", "G", "B", None, None, None])


def _slow_perception(bus, release: threading.Event):
    """Perception whose scan answers only on `release`, with its token, and the camera's token (a scan
    needs the camera)."""
    perception = bus("perception")

    def slow_scan(request: ScanRequest) -> ShelfState:
        release.wait(WAIT_S)
        return ShelfState(slots=[None] * 6, rows_scanned=request.rows, ok=False)

    perception.serve(endpoints.perception_scan, slow_scan)
    liveliness = perception.session.liveliness()
    return liveliness.declare_token(perception.keys.alive("perception")), liveliness.declare_token(
        perception.keys.alive("camera")
    )


@pytest.mark.parametrize("leaving", ["perception", "camera"])
def test_a_service_lost_during_a_request_ends_the_request_at_once(bus, cell, leaving):
    """The service asked, or the camera it needs for the answer (cut off from the network, say): the
    request ends as soon as the token goes, naming who is gone."""
    release = threading.Event()
    tokens = dict(zip(["perception", "camera"], _slow_perception(bus, release)))
    assert cell.wait_for_services({"perception", "camera"}, WAIT_S) == set()

    outcome: list[object] = []
    scanning = threading.Thread(target=lambda: outcome.append(_try(lambda: cell.scan([0]))))
    scanning.start()
    started = time.monotonic()
    tokens[leaving].undeclare()  # the process "dies" or is cut off: its token goes, the scan never answers
    scanning.join(WAIT_S)
    release.set()
    assert isinstance(outcome[0], DependencyLost) and outcome[0].services == {leaving}
    assert time.monotonic() - started < 5.0  # not the 20 s request timeout


def test_motion_saying_the_arm_did_not_answer_before_its_token_goes_is_the_arm_lost(bus, cell):
    """The arm cut off mid-carry: motion's request to it ends and motion answers arm_unreachable, which can
    reach the executive before the router's news that the arm's token is gone. That is the arm lost (the
    job pauses), not a failed step (the job fails)."""
    from schemas.motion import MotionExecuteReply, MotionRequest
    from sonrt.bus import ServiceError

    motion = bus("motion")
    arm_token = motion.session.liveliness().declare_token(motion.keys.alive("arm"))
    news_late = threading.Timer(0.5, arm_token.undeclare)  # the router's news of the arm, after motion's reply

    def execute(request: MotionRequest) -> MotionExecuteReply:
        news_late.start()
        raise ServiceError("arm_unreachable", "arm: timeout: no reply on arm/execute: the query ended after 1.2 s")

    motion.serve(endpoints.motion_execute, execute)
    motion.declare_alive()
    assert cell.wait_for_services({"motion", "arm"}, WAIT_S) == set()
    outcome = _try(lambda: cell.view(0, []))
    news_late.join(WAIT_S)
    assert isinstance(outcome, DependencyLost) and outcome.services == {"arm"}, outcome


def test_stop_ends_an_interrupted_wait_for_services(cell):
    result: list[set[str]] = []
    cancelled = threading.Event()
    waiting = threading.Thread(target=lambda: result.append(cell.wait_for_services({"motion"}, 30.0, cancelled.is_set)))
    waiting.start()
    started = time.monotonic()
    cancelled.set()  # whether the wait has begun or not, it must end: the predicate is checked first
    cell.stop()
    waiting.join(WAIT_S)
    assert result == [{"motion"}] and time.monotonic() - started < 5.0


def _try(action):
    try:
        return action()
    except Exception as exc:  # the test inspects what was raised
        return exc


def test_the_width_after_a_motion_comes_from_a_state_at_its_end(bus, cell):
    """States published during a motion can arrive after its reply: a late one from the closing must not
    pass for the width after the lift."""
    from schemas.arm import ArmState

    arm = bus("sim_arm")
    states = arm.publisher(endpoints.arm_state)
    closing_q, end_q = [0.0] * 7, [0.1, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]
    widths: list[float] = []
    reader = threading.Thread(target=lambda: widths.append(cell._fresh_arm_state(at_q=end_q).gripper_width))
    reader.start()
    # a stream as after a motion's reply: a backlog from the closing, then states at the motion's end
    for k in range(20):
        states.put(ArmState(q=closing_q, dq=[0.0] * 7, gripper_width=0.061, sim_time=1.0 + 0.01 * k))
    k = 0
    while reader.is_alive() and k < 500:
        states.put(ArmState(q=end_q, dq=[0.0] * 7, gripper_width=0.0345, sim_time=3.5 + 0.01 * k))
        reader.join(0.01)
        k += 1
    assert widths == [0.0345]
