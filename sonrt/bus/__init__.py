"""Zenoh plumbing shared by every service: sessions, typed queryables, requests, publishers, liveliness.

Messages are pydantic models from `schemas/`; they travel as JSON, or as msgpack when the class says
`wire_format = "msgpack"` (camera frames with raw bytes). Every payload that comes in is validated
against its model; a bad one gets an error reply that says what is wrong, and the service keeps serving.

One module per concern: `session` (opening one), `codec` (encode, decode), `node` (ServiceNode),
`requests` (request, request_all and their errors), `liveliness` (who is on the bus), `stats`
(queueing). Import the names from `sonrt.bus`.
"""

from sonrt.bus.codec import JSON, MAX_JSON_BYTES, MAX_MSGPACK_BYTES, MSGPACK, Encoded, M, decode, encode
from sonrt.bus.liveliness import EVERY_TOKEN, Liveliness, alive_services, service_of, wait_for_services
from sonrt.bus.node import Publisher, ServiceNode
from sonrt.bus.requests import RequestFailed, ServiceError, request, request_all
from sonrt.bus.session import CLIENT_OPEN_TIMEOUT_S, RELATIVE_PATHS, open_session, session_config
from sonrt.bus.stats import QueueStats

__all__ = [
    "CLIENT_OPEN_TIMEOUT_S",
    "EVERY_TOKEN",
    "Encoded",
    "JSON",
    "MAX_JSON_BYTES",
    "MAX_MSGPACK_BYTES",
    "MSGPACK",
    "RELATIVE_PATHS",
    "Liveliness",
    "M",
    "Publisher",
    "QueueStats",
    "RequestFailed",
    "ServiceError",
    "ServiceNode",
    "alive_services",
    "decode",
    "encode",
    "open_session",
    "request",
    "request_all",
    "service_of",
    "session_config",
    "wait_for_services",
]
