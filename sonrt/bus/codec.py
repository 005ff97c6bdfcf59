"""Messages on the wire: pydantic models as JSON, or as msgpack when the class says
`wire_format = "msgpack"` (camera frames with raw bytes); every payload that comes in is size-checked,
parsed and validated against its model, and a bad one raises ValueError with a readable reason."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import msgpack
import pydantic
import zenoh

M = TypeVar("M", bound=pydantic.BaseModel)

JSON = zenoh.Encoding.APPLICATION_JSON
MSGPACK = zenoh.Encoding("application/msgpack")
# The most a message may weigh before it is parsed at all (a hostile 100 MB payload is refused unread):
# JSON messages are requests, states and plans (tens of kB); the msgpack ones carry images.
MAX_JSON_BYTES = 4 * 1024 * 1024
MAX_MSGPACK_BYTES = 64 * 1024 * 1024


def encode(message: pydantic.BaseModel) -> tuple[bytes, zenoh.Encoding]:
    if getattr(message, "wire_format", "json") == "msgpack":
        return msgpack.packb(message.model_dump(mode="python"), use_bin_type=True), MSGPACK
    return message.model_dump_json().encode(), JSON


@dataclass(frozen=True)
class Encoded(Generic[M]):
    """A message encoded once, for a publication and a reply of the same bytes (a camera frame is 2 MB:
    1.3 ms to encode)."""

    payload: bytes
    encoding: zenoh.Encoding

    @classmethod
    def of(cls, message: M) -> Encoded[M]:
        return cls(*encode(message))


def encoded(message: pydantic.BaseModel | Encoded) -> tuple[bytes, zenoh.Encoding]:
    """The bytes of `message`, encoded now or already."""
    return (message.payload, message.encoding) if isinstance(message, Encoded) else encode(message)


def decode(payload: bytes, encoding: str, model: type[M]) -> M:
    """Parse and validate; raises ValueError with a readable reason."""
    limit = MAX_MSGPACK_BYTES if getattr(model, "wire_format", "json") == "msgpack" else MAX_JSON_BYTES
    if len(payload) > limit:
        raise ValueError(
            f"payload of {len(payload) / 1e6:.1f} MB, over the {limit / 1e6:.1f} MB a {model.__name__} may have"
        )
    try:
        if encoding.startswith("application/msgpack"):
            data: Any = msgpack.unpackb(payload, raw=False)
        else:
            data = json.loads(payload) if payload else {}
    except RecursionError:  # nesting deeper than the interpreter's stack: no message of the cell is
        raise ValueError(f"payload is not valid {encoding or 'JSON'}: nested too deeply") from None
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise ValueError(f"payload is not valid {encoding or 'JSON'}: {exc}") from exc
    try:
        return model.model_validate(data)
    except pydantic.ValidationError as exc:
        raise ValueError(_describe(exc, model)) from exc


def _describe(exc: pydantic.ValidationError, model: type) -> str:
    problems = "; ".join(
        f"{'.'.join(str(p) for p in err['loc']) or '<root>'}: {err['msg']}" for err in exc.errors(include_url=False)
    )
    return f"invalid {model.__name__}: {problems}"
