"""Messages shared by every service."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

Token = str | None  # a slot's content: an item class such as "R", or None for empty


class Message(BaseModel):
    """Base of every wire message: unknown fields are an error, not silently dropped."""

    model_config = ConfigDict(extra="forbid")


class ErrorReply(Message):
    """Sent as a Zenoh error reply when a request cannot be served."""

    error: str = Field(description="what went wrong, for a person")
    kind: str = Field("invalid_request", description="invalid_request | unreachable | collision | internal | ...")
