"""Fixtures shared by the whole suite: a free loopback endpoint and a real embedded Zenoh router."""

from __future__ import annotations

import os
import socket

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


def free_tcp_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


@pytest.fixture
def router_endpoint():
    """A real router session (as `sonrt up` runs it) on a free port; yields its endpoint."""
    from sonrt.bus import open_session

    endpoint = free_tcp_endpoint()
    router = open_session("router", listen=[endpoint])
    try:
        yield endpoint
    finally:
        router.close()
