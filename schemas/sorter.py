"""The sorter's wire messages, on `sonrt/<cell>/sorter/plan` (a queryable, JSON).

A shelf is a list of N slots. A slot of `current` holds an item class (a string such as "R")
or null (empty). A slot of `target` is an item class, null (must end empty) or "*" (don't care).
One move takes the item in slot `src` to the empty slot `dst`; slots are numbered from 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Literal

from pydantic import Field, model_validator

from schemas.common import Message, Token, Vec3

ANY = "*"  # a target slot whose final content does not matter
MAX_SLOTS = 1000  # the heuristic planner is about quadratic in N; larger shelves are refused
MAX_CLASS_LEN = 64
_RESERVED = {"", ANY, "_"}  # "_" is the CLI's empty slot, so it cannot be a class either

Strategy = Literal["optimal", "paper"]


def class_problem(token: str) -> str | None:
    """Why `token` is not a usable item class, or None if it is."""
    if token in _RESERVED:
        return f"{token!r} is not an item class"
    if len(token) > MAX_CLASS_LEN:
        return f"item class {token[:20]!r}... is longer than {MAX_CLASS_LEN} characters"
    if "," in token or any(ch.isspace() for ch in token):
        return f"item class {token!r} contains a comma or white space"
    return None


class PlanRequest(Message):
    current: list[Token] = Field(
        min_length=1, max_length=MAX_SLOTS, description="what each slot holds now: an item class, or null (empty)"
    )
    target: list[Token] = Field(
        min_length=1,
        max_length=MAX_SLOTS,
        description='what each slot must hold at the end: an item class, null (empty) or "*" (don\'t care)',
    )
    strategy: Strategy = Field(
        "optimal",
        description='"optimal": fewest moves, then least travel; "paper": the paper\'s greedy, for comparison',
    )
    slot_positions: list[Vec3] | None = Field(
        None,
        description="slot centers [x, y, z] in meters, one per slot, for travel; null: the cell config's shelf",
    )

    @model_validator(mode="after")
    def _check(self) -> PlanRequest:
        n = len(self.current)
        if len(self.target) != n:
            raise ValueError(f"current has {n} slots, target {len(self.target)}")
        for name, tokens in (("current", self.current), ("target", self.target)):
            for k, token in enumerate(tokens):
                if token is None or (name == "target" and token == ANY):
                    continue
                problem = class_problem(token)
                if problem:
                    if token == ANY:
                        problem = '"*" (don\'t care) is allowed in target only'
                    raise ValueError(f"{name}[{k}]: {problem}")
        if self.slot_positions is not None:
            if len(self.slot_positions) != n:
                raise ValueError(f"slot_positions has {len(self.slot_positions)} points for {n} slots")
            for k, point in enumerate(self.slot_positions):
                if not all(math.isfinite(c) for c in point):
                    raise ValueError(f"slot_positions[{k}] = {list(point)} is not finite")
        return self


class Move(Message):
    item: str = Field(description="class of the item moved")
    src: int = Field(ge=0, description="slot the item is taken from (occupied before the move)")
    dst: int = Field(ge=0, description="slot it is put into (empty before the move)")


def apply_move(slots: Sequence[Token], move: Move) -> tuple[Token, ...]:
    """The shelf after `move`."""
    out = list(slots)
    out[move.dst], out[move.src] = out[move.src], None
    return tuple(out)


def matches_target(slots: Sequence[Token], target: Sequence[Token]) -> bool:
    """Every slot holds what the target says, "*" matching anything."""
    return len(slots) == len(target) and all(t == ANY or s == t for s, t in zip(slots, target))


class PlanReply(Message):
    feasible: bool = Field(
        description="true: executing `moves` in order reaches the target. false: do not execute them; `reason` "
        "says why (for strategy paper, `moves` may be the paper's sequence that fails, kept for comparison)"
    )
    moves: list[Move] = Field(default_factory=list, description="in execution order")
    num_moves: int = Field(ge=0, description="len(moves)")
    lower_bound: int | None = Field(
        description="the proven fewest moves that reach the target; null when no sequence reaches it"
    )
    travel_m: float = Field(
        ge=0,
        description="sum over moves of the carry src->dst plus the empty transit from the previous dst "
        "(straight lines between slot centers) [m]",
    )
    strategy: Strategy
    reason: str | None = Field(
        None, description="why there is no plan (for paper: why its plan fails); null when feasible"
    )

    @model_validator(mode="after")
    def _check(self) -> PlanReply:
        if self.num_moves != len(self.moves):
            raise ValueError(f"num_moves {self.num_moves} but {len(self.moves)} moves")
        return self
