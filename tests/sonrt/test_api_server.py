"""The REST server the executive and the fleet API run."""

from __future__ import annotations

import http.client
import socket

from fastapi import FastAPI

from sonrt.api_server import ApiServer


def test_a_kept_alive_connection_is_answered_without_nagle():
    """uvicorn writes a response's headers and body apart: with Nagle on, the body waited for the client's
    delayed ACK (about 40 ms a request). Connections inherit TCP_NODELAY from the listening socket."""
    app = FastAPI()
    app.get("/health")(lambda: {"ok": True})
    server = ApiServer(app, port=0).start()
    try:
        assert server._socket.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY) == 1
        connection = http.client.HTTPConnection(server.host, server.port, timeout=10)
        for _ in range(3):  # one connection, kept alive
            connection.request("GET", "/health")
            answer = connection.getresponse()
            assert answer.status == 200 and answer.read() == b'{"ok":true}'
        connection.close()
    finally:
        server.stop()
