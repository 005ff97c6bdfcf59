"""Asking on the bus: one request and its first reply, or one request to each of several keys at once;
and the errors of both sides (a handler's ServiceError becomes the asker's RequestFailed)."""

from __future__ import annotations

import logging
import time
from typing import Any

import pydantic
import zenoh

from schemas.common import ErrorReply
from sonrt.bus.codec import M, decode, encode

log = logging.getLogger("sonrt.bus")


class ServiceError(Exception):
    """Raised by a handler to answer with an error reply of the given kind."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind
        self.message = message


# Zenoh's own error reply to a query whose queryable did not answer within the timeout (it comes as a
# reply, not as the end of the replies)
ZENOH_TIMEOUT = "Timeout"


class RequestFailed(Exception):
    """A request got an error reply, no reply in time, or a reply that does not fit its schema."""

    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
        self.message = message


def request(
    session: zenoh.Session, key: str, message: pydantic.BaseModel | None, reply_model: type[M], timeout_s: float = 5.0
) -> M:
    """One query, the first reply, validated against `reply_model`; raises RequestFailed otherwise."""
    kwargs: dict[str, Any] = {"timeout": timeout_s}
    if message is not None:
        kwargs["payload"], kwargs["encoding"] = encode(message)
    started = time.monotonic()
    for reply in session.get(key, **kwargs):
        if reply.ok is not None:
            sample = reply.ok
            try:
                return decode(sample.payload.to_bytes(), str(sample.encoding), reply_model)
            except ValueError as exc:
                raise RequestFailed("bad_reply", str(exc)) from exc
        try:
            error = decode(reply.err.payload.to_bytes(), str(reply.err.encoding), ErrorReply)
        except ValueError:
            text = reply.err.payload.to_bytes().decode(errors="replace")
            if text == ZENOH_TIMEOUT:  # a queryable too slow: a timeout, which callers retry, not an "error"
                raise RequestFailed("timeout", f"no reply on {key} within {timeout_s} s") from None
            raise RequestFailed("error", text) from None
        raise RequestFailed(error.kind, error.error)
    waited = time.monotonic() - started
    if waited < 0.9 * timeout_s:  # the router ended the query: no queryable, or it went mid-request
        raise RequestFailed(
            "timeout", f"no reply on {key}: the query ended after {waited:.1f} s with no queryable answering"
        )
    raise RequestFailed("timeout", f"no reply on {key} within {timeout_s} s")


def request_all(
    session: zenoh.Session, keys: dict[str, str], message: pydantic.BaseModel, reply_model: type[M], timeout_s: float
) -> dict[str, M]:
    """One query to each of `keys` (name -> key), all sent before any answer is awaited; each name's
    first valid reply. A name with no reply, an error reply or one that does not fit is left out."""
    payload, encoding = encode(message)
    pending = [
        (name, session.get(key, payload=payload, encoding=encoding, timeout=timeout_s)) for name, key in keys.items()
    ]
    answers: dict[str, M] = {}
    for name, replies in pending:
        for reply in replies:
            if reply.ok is None or name in answers:
                continue
            try:
                answers[name] = decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding), reply_model)
            except ValueError as exc:
                log.warning("%s: a reply that does not fit %s: %s", keys[name], reply_model.__name__, exc)
    return answers
