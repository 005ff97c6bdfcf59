"""The Zenoh plumbing on a real router: validation, error replies, msgpack frames, liveliness."""

from __future__ import annotations

import threading
import time
from typing import ClassVar

import pytest
import zenoh

from schemas.common import ErrorReply, Message
from schemas.interface import Query, Role, Topic
from sonrt.bus import (
    Encoded,
    Liveliness,
    RequestFailed,
    ServiceError,
    ServiceNode,
    alive_services,
    encode,
    open_session,
    request,
    wait_for_services,
)


class Echo(Message):
    text: str
    times: int = 1


class EchoReply(Message):
    text: str


class Blob(Message):
    wire_format: ClassVar[str] = "msgpack"
    data: bytes
    label: str


# Endpoints of the tests' own, under the roles' keys of the cell "test"
ECHO = Query("echo", "echo", Role.SORTER, (), Echo, EchoReply, 5.0, "test: the text, `times` times")
BLOB = Query("blob", "blob", Role.SORTER, (), Blob, Blob, 5.0, "test: the bytes reversed (msgpack)")
STATE = Topic("state", "test_state", Role.ARM, (), EchoReply, "test: high rate, drops when congested")
FRAMES = Topic("frames", "test_frames", Role.ARM, (), EchoReply, "test: lossless", lossless=True)


def _echo(req: Echo) -> EchoReply:
    if req.text == "refuse":
        raise ServiceError("refused", "this text is refused")
    if req.text == "crash":
        raise RuntimeError("handler bug")
    return EchoReply(text=req.text * req.times)


@pytest.fixture
def echo_node(router_endpoint):
    node = ServiceNode("sorter", session=open_session(connect=[router_endpoint]), cell="test")
    node.serve(ECHO, _echo)
    node.serve(BLOB, lambda b: Blob(data=b.data[::-1], label=b.label))
    node.declare_alive()
    client = open_session(connect=[router_endpoint])
    assert wait_for_services(client, node.keys, {"sorter"}, timeout_s=10) == set()
    try:
        yield client
    finally:
        client.close()
        node.close()


def _raw_get(session: zenoh.Session, key: str, payload: bytes) -> tuple[bool, bytes]:
    for reply in session.get(key, payload=payload, encoding=zenoh.Encoding.APPLICATION_JSON, timeout=5):
        return (reply.ok is not None), (reply.ok or reply.err).payload.to_bytes()
    raise AssertionError("no reply")


def test_valid_request_is_answered(echo_node):
    assert request(echo_node, ECHO.key("test"), Echo(text="ab", times=2), EchoReply).text == "abab"


@pytest.mark.parametrize(
    "payload, words",
    [
        (b"{not json", "not valid"),
        (b'{"times": 2}', "text: Field required"),
        (b'{"text": "a", "times": "many"}', "times"),
        (b'{"text": "a", "colour": "red"}', "colour: Extra inputs are not permitted"),
        (b"[1, 2]", "invalid Echo"),
    ],
)
def test_malformed_payload_gets_an_error_reply_and_service_keeps_serving(echo_node, payload, words):
    ok, body = _raw_get(echo_node, ECHO.key("test"), payload)
    assert not ok
    error = ErrorReply.model_validate_json(body)
    assert error.kind == "invalid_request"
    assert words in error.error
    assert request(echo_node, ECHO.key("test"), Echo(text="still"), EchoReply).text == "still"


def test_handler_errors_become_error_replies(echo_node):
    with pytest.raises(RequestFailed) as refused:
        request(echo_node, ECHO.key("test"), Echo(text="refuse"), EchoReply)
    assert (refused.value.kind, refused.value.message) == ("refused", "this text is refused")
    with pytest.raises(RequestFailed) as crashed:
        request(echo_node, ECHO.key("test"), Echo(text="crash"), EchoReply)
    assert crashed.value.kind == "internal" and "handler bug" in crashed.value.message
    assert request(echo_node, ECHO.key("test"), Echo(text="ok"), EchoReply).text == "ok"


def test_msgpack_messages_carry_raw_bytes(echo_node):
    data = bytes(range(256)) * 4096  # 1 MiB: goes through shared memory between processes
    payload, encoding = encode(Blob(data=data, label="frame"))
    assert str(encoding) == "application/msgpack" and len(payload) > len(data)
    reply = request(echo_node, BLOB.key("test"), Blob(data=data, label="frame"), Blob)
    assert reply.data == data[::-1] and reply.label == "frame"


def test_a_message_encoded_once_is_published_and_replied_as_the_same_bytes(router_endpoint):
    blob = Blob(data=bytes(range(256)) * 1024, label="frame")
    once = Encoded.of(blob)
    assert (once.payload, once.encoding) == encode(blob)
    node = ServiceNode("sorter", session=open_session(connect=[router_endpoint]), cell="test")
    published = node.publisher(FRAMES)
    node.serve(BLOB, lambda _request: once)
    client = open_session(connect=[router_endpoint])
    received: list[bytes] = []
    arrived = threading.Event()
    # on the publisher's own session: delivered there as soon as it is declared, not once the router knows
    subscriber = node.session.declare_subscriber(
        FRAMES.key("test"), lambda sample: (received.append(sample.payload.to_bytes()), arrived.set())
    )
    try:
        assert request(client, BLOB.key("test"), Blob(data=b"", label="ask"), Blob) == blob
        published.put(once)
        assert arrived.wait(10) and received == [once.payload]
    finally:
        subscriber.undeclare()
        client.close()
        node.close()


def test_no_queryable_is_a_timeout(router_endpoint):
    session = open_session(connect=[router_endpoint])
    try:
        with pytest.raises(RequestFailed) as info:
            request(session, "sonrt/test/nobody", Echo(text="x"), EchoReply, timeout_s=0.5)
        assert info.value.kind == "timeout"
    finally:
        session.close()


def test_a_queryable_too_slow_is_a_timeout_too(router_endpoint):
    """Zenoh ends such a query with an error reply of its own ("Timeout"): callers that retry a timeout
    (perception's capture) must see the kind "timeout", not "error"."""
    server, client = open_session(connect=[router_endpoint]), open_session(connect=[router_endpoint])
    held: list = []  # the queries it never answers, kept so that none is answered by being dropped
    try:
        queryable = server.declare_queryable("sonrt/test/slow", held.append)
        deadline = time.monotonic() + 10.0
        while not held and time.monotonic() < deadline:  # until the router routes a query to it
            with pytest.raises(RequestFailed) as info:
                request(client, "sonrt/test/slow", Echo(text="x"), EchoReply, timeout_s=0.5)
        assert held, "no query reached the queryable"
        assert info.value.kind == "timeout" and "within 0.5 s" in info.value.message
        queryable.undeclare()
    finally:
        held.clear()
        client.close()
        server.close()


def test_liveliness_follows_the_node(router_endpoint):
    observer = open_session(connect=[router_endpoint])
    node = ServiceNode("motion", session=open_session(connect=[router_endpoint]), cell="test")
    try:
        assert "motion" not in alive_services(observer, node.keys)
        node.declare_alive()
        assert wait_for_services(observer, node.keys, {"motion"}, timeout_s=10) == set()
        assert "motion" in alive_services(observer, node.keys)
        gone = threading.Event()
        observer.liveliness().declare_subscriber(
            node.keys.alive("motion"), lambda s: gone.set() if s.kind == zenoh.SampleKind.DELETE else None
        )
        node.close()
        assert gone.wait(10)
    finally:
        node.close()
        observer.close()


def test_a_service_is_alive_while_any_of_its_processes_holds_its_token(router_endpoint):
    """Two processes of one service (a restarted one before the old one's lease ran out; a pool) declare
    the same token key. The router sends one PUT and, only when the last goes, one DELETE: the tracker's
    set of keys is right, and the first one's going is no "lost"."""
    observer = open_session(connect=[router_endpoint])
    first = ServiceNode("motion", session=open_session(connect=[router_endpoint]), cell="test")
    second = ServiceNode("motion", session=open_session(connect=[router_endpoint]), cell="test")
    tracker = Liveliness.of_cell(observer, first.keys)
    try:
        first.declare_alive()
        # a token only the first holds: once its DELETE is in, the router has dropped all the first's tokens
        sentinel = first.session.liveliness().declare_token(first.keys.alive("sentinel"))  # noqa: F841 (held)
        assert tracker.wait_for({"motion", "sentinel"}, timeout_s=10) == set()
        second.declare_alive()
        assert wait_for_services(observer, second.keys, {"motion"}, timeout_s=10) == set()
        first.close()
        with tracker.changed:
            assert tracker.changed.wait_for(lambda: "sentinel" not in tracker.names, 10)
        assert tracker.names == {"motion"}
        assert "motion" in alive_services(observer, second.keys, timeout_s=2.0)
        second.close()
        with tracker.changed:
            assert tracker.changed.wait_for(lambda: "motion" not in tracker.names, 10)
    finally:
        tracker.close()
        first.close()
        second.close()
        observer.close()


def test_client_session_without_router_fails_clearly():
    from tests.conftest import free_tcp_endpoint

    with pytest.raises(ConnectionError, match="cannot open a zenoh client session"):
        open_session(connect=[free_tcp_endpoint()], timeout_s=1.0)


def test_publishers_drop_by_default_and_block_when_lossless(router_endpoint):
    node = ServiceNode("sim_arm", session=open_session(connect=[router_endpoint]), cell="test")
    received: list[EchoReply] = []
    done = threading.Event()
    node.subscribe(FRAMES, lambda m: (received.append(m), done.set()))
    try:
        state, frames = node.publisher(STATE), node.publisher(FRAMES)
        assert state._publisher.congestion_control == zenoh.CongestionControl.DROP
        assert frames._publisher.congestion_control == zenoh.CongestionControl.BLOCK
        frames.put(EchoReply(text="frame"))
        assert done.wait(10) and received == [EchoReply(text="frame")]
    finally:
        node.close()


def test_ordered_subscriptions_are_handled_in_arrival_order_off_zenohs_threads(router_endpoint):
    """Two keys, one ordered thread: each key's messages are handled in the order they were published
    (Zenoh itself delivers different keys on different threads, so across keys the order is theirs),
    decoded and handled on the node's own thread; an invalid one is dropped and the rest go on."""
    import threading as _threading
    import time as _time

    from schemas.common import StopRequest

    listener = ServiceNode("recorder", session=open_session(connect=[router_endpoint]), cell="test")
    talker = ServiceNode("executive", session=open_session(connect=[router_endpoint]), cell="test")
    seen: list[tuple[str, str]] = []
    arrived = _threading.Condition()

    def handle(message: StopRequest) -> None:
        with arrived:
            seen.append((message.reason, _threading.current_thread().name))
            arrived.notify_all()

    try:
        topics = {key: Topic(key, key, Role.EXECUTIVE, (Role.RECORDER,), StopRequest, "test", True) for key in "ab"}
        for topic in topics.values():
            listener.subscribe(topic, handle, ordered=True)
        publishers = {key: talker.publisher(topic) for key, topic in topics.items()}
        # A subscription reaches the publisher's side asynchronously, with no event to wait for: probe both
        # keys until each has come through once (bounded).
        deadline = _time.monotonic() + 10
        with arrived:
            while {"probe a", "probe b"} - {r for r, _ in seen}:
                assert _time.monotonic() < deadline, "the subscriptions never came through"
                for key in ("a", "b"):
                    publishers[key].put(StopRequest(reason=f"probe {key}"))
                arrived.wait(0.05)
        talker.session.put(talker.keys.of(topics["a"]), b"{not json")
        for i in range(6):
            publishers["ab"[i % 2]].put(StopRequest(reason=str(i)))
        with arrived:
            assert arrived.wait_for(lambda: sum(not r.startswith("probe") for r, _ in seen) == 6, 10)
        handled = [r for r, _ in seen if not r.startswith("probe")]
        assert [r for r in handled if int(r) % 2 == 0] == ["0", "2", "4"] and [r for r in handled if int(r) % 2] == [
            "1",
            "3",
            "5",
        ]
        assert {name for _, name in seen} == {"recorder:ordered"}
    finally:
        talker.close()
        listener.close()
