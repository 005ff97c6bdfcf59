"""Messages shared by every service."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Token = str | None  # a slot's content: an item class such as "R", or None for empty
EMPTY_TEXT = "_"  # an empty slot in the text form of a shelf, e.g. "G,B,_,R,_,_"


def parse_shelf(text: str) -> list[Token]:
    """`G,B,_,R,_,_` -> ['G', 'B', None, 'R', None, None]; `_` is empty, `*` stays '*' (don't care).

    Only splits and maps `_`; whether a token is a valid class (and '*' only in a target) is the
    messages' to say."""
    tokens = [t.strip() for t in text.split(",")]
    if any(t == "" for t in tokens):
        raise ValueError(f"empty slot token in {text!r}: write {EMPTY_TEXT} for an empty slot")
    return [None if t == EMPTY_TEXT else t for t in tokens]


def shelf_text(slots: Sequence[Token] | None) -> str:
    """The text form of a shelf ('?' when it is not known)."""
    return "?" if slots is None else ",".join(EMPTY_TEXT if s is None else s for s in slots)


class Message(BaseModel):
    """Base of every wire message: unknown fields are an error, not silently dropped, and so is a NaN or an
    infinity in any number (JSON's NaN and Infinity tokens, msgpack's floats): no message of the cell
    carries one, and one from outside must not reach a trajectory, a plan or a log of the job."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


Vec3 = tuple[float, float, float]  # a point or vector in the robot base frame [m], unless said otherwise
Finite = Annotated[float, Field(allow_inf_nan=False)]
FiniteVec3 = tuple[Finite, Finite, Finite]  # one that comes in from outside: NaN and infinity refused


class Pose(Message):
    """A rigid placement: position [m] and roll-pitch-yaw [rad] (URDF's R = Rz(yaw) Ry(pitch) Rx(roll))."""

    xyz: FiniteVec3
    rpy: FiniteVec3


class ErrorReply(Message):
    """Sent as a Zenoh error reply when a request cannot be served."""

    error: str = Field(description="what went wrong, for a person")
    kind: str = Field("invalid_request", description="invalid_request | unreachable | collision | internal | ...")


class StopRequest(Message):
    """Stop what is in flight now (served by sim_arm's `arm_stop` and motion's `motion_stop`)."""

    reason: str = Field("stop requested", max_length=200, description="why, for the logs and the stopped step's error")


class StopReply(Message):
    stopping: bool = Field(description="something was in flight and is being stopped")
