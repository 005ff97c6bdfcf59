"""The campaign's person (pure logic against a scripted cell): when they act, and how they wait for the robot."""

from __future__ import annotations

from schemas.executive import JobEvent, MoveRecord
from sonrt.bus import RequestFailed
from sonrt_tools.evaluation.trials import _Person

LAYOUT = ["R", None, "B", None, "G", None]


class ScriptedSim:
    """Truth and disturb as the sim answers them; `blocked` refusals ("the robot is in the way") first."""

    def __init__(self, blocked: int = 0):
        self.layout = list(LAYOUT)
        self.blocked = blocked
        self.tries: list[tuple[int, int]] = []

    def truth(self) -> list:
        return list(self.layout)

    def disturb(self, src: int, dst: int) -> list:
        self.tries.append((src, dst))
        if self.blocked > 0:
            self.blocked -= 1
            raise RequestFailed("blocked", f"slot {dst} is blocked by the robot (panda_leftfinger)")
        self.layout[dst], self.layout[src] = self.layout[src], None
        return list(self.layout)


def _event(seq: int, to_phase: str, kind: str = "transition", moves_done: int = 1) -> JobEvent:
    move = (
        MoveRecord(index=0, item="B", src=3, dst=2, grasp_attempts=1, robot_motion_s=10.0, wall_s=5.0)
        if kind == "move"
        else None
    )
    return JobEvent(
        job_id="job",
        seq=seq,
        kind=kind,
        from_phase="verifying_place",
        to_phase=to_phase,
        state="running",
        reason="",
        time=0.0,
        moves_done=moves_done,
        moves_planned=2,
        move=move,
    )


def test_the_person_acts_once_right_after_a_move_that_is_not_the_last():
    sim = ScriptedSim()
    person = _Person(sim, seed=1)
    person.on_event(_event(0, "moving_to_pick"))  # before any move: nothing
    assert sim.tries == []
    person.on_event(_event(1, "verifying_place", kind="move"))
    person.on_event(_event(2, "moving_to_pick"))
    assert len(sim.tries) == 1 and person.applied
    src, dst = sim.tries[0]
    assert src != 2 and LAYOUT[dst] is None  # not the book just placed, into an empty slot
    assert person.detail.startswith(f"after move 1 a person moved {LAYOUT[src]} {src}->{dst}:")


def test_a_person_the_robot_is_in_the_way_of_waits_for_the_next_step():
    sim = ScriptedSim(blocked=2)
    person = _Person(sim, seed=1)
    person.on_event(_event(1, "verifying_place", kind="move"))
    assert not person.applied
    person.on_event(_event(2, "verifying_place"))  # the final look may be under way: not then
    person.on_event(_event(3, "moving_to_pick"))
    assert not person.applied
    person.on_event(_event(4, "grasping"))
    assert person.applied and len(set(sim.tries)) == 1 and len(sim.tries) == 3
    assert "after waiting 2 step(s) for the robot's hand to leave" in person.detail


def test_a_person_who_never_got_past_the_robot_says_so():
    sim = ScriptedSim(blocked=99)
    person = _Person(sim, seed=1)
    person.on_event(_event(1, "verifying_place", kind="move"))
    person.finish()
    assert not person.applied and person.detail.startswith("not applied: the robot's hand was in the way")
