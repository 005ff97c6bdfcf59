"""`sonrt router` as a process: clients reach each other through it, SIGTERM (what `docker stop` sends)
ends it cleanly, and a config file it cannot use ends it with the reason."""

from __future__ import annotations

import signal
import subprocess
import threading

from sonrt.bus import open_session
from tests.conftest import SONRT, free_tcp_endpoint


def test_two_clients_talk_through_it_and_sigterm_stops_it(launched):
    endpoint = free_tcp_endpoint()
    router = launched(["router", "--listen", endpoint])
    router.expect(rf"sonrt router: listening on {endpoint}", timeout_s=30)
    sender, receiver = open_session(connect=[endpoint]), open_session(connect=[endpoint])
    try:
        got = threading.Event()
        subscriber = receiver.declare_subscriber("sonrt/test/router", lambda sample: got.set())
        publisher = sender.declare_publisher("sonrt/test/router")
        for _ in range(50):  # the subscription reaches the sender through the router: publish until it has
            publisher.put(b"hello")
            if got.wait(0.1):
                break
        assert got.is_set()
        subscriber.undeclare()
    finally:
        sender.close()
        receiver.close()
    router.process.send_signal(signal.SIGTERM)
    assert router.process.wait(timeout=15) == 0


def test_a_config_file_it_cannot_read_ends_it_with_the_reason(tmp_path):
    broken = tmp_path / "zenoh.json5"
    broken.write_text("{ mode: ")
    result = subprocess.run(
        SONRT + ["router", "--listen", free_tcp_endpoint(), "--config", str(broken)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 1
    assert result.stderr.startswith("sonrt router: cannot open a zenoh router session")


def test_every_router_listens_where_a_session_connects_unless_told_otherwise(monkeypatch):
    """`sonrt router`, `sonrt up` and `sonrt demo` default to the endpoint a session connects to: one
    default, on this host only (an open bus is not for other hosts)."""
    from schemas.settings import BusSettings
    from sonrt_tools.cli import build_parser
    from sonrt_tools.commands import router

    monkeypatch.delenv("SONRT_ZENOH_CONNECT", raising=False)
    connects = BusSettings().zenoh_connect
    listened: list[list[str]] = []

    def refuse(mode, listen, config_file):  # a busy port, without binding one
        listened.append(listen)
        raise ConnectionError("port in use")

    monkeypatch.setattr(router, "open_session", refuse)
    monkeypatch.setattr(signal, "signal", lambda signum, handler: None)  # keep pytest's own handlers
    assert router.run_router(build_parser().parse_args(["router"])) == 1
    assert listened == [connects] and connects[0].startswith("tcp/127.0.0.1:")
    assert [build_parser().parse_args([command]).listen for command in ("up", "demo")] == connects * 2
