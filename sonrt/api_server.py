"""uvicorn in a background thread, stoppable: the executive, the fleet API and the tests run their REST APIs this way."""

from __future__ import annotations

import socket
import threading

import uvicorn


class ApiServer:
    """Binds its socket before the thread starts, so the port accepts connections as soon as `start` returns.
    `http`, `loop`: uvicorn's protocol and event loop (bench/rest.py times h11 on asyncio's, as before, beside them)."""

    def __init__(self, app, host: str = "127.0.0.1", port: int = 8080, http: str = "httptools", loop: str = "uvloop"):
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # Accepted connections inherit it. Without it a kept-alive connection's response waited about
        # 40 ms: uvicorn writes the headers and the body apart, and Nagle held the body until the client's
        # delayed ACK of the headers (44 ms per request with httpx or http.client here, 2 ms with it).
        self._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._socket.bind((host, port))
        self._socket.listen(64)
        self.host, self.port = self._socket.getsockname()[:2]
        # httptools writes a response's headers and body in one send, and parses in C; h11 (uvicorn's pure
        # Python fallback) took 2.2 ms a request with httpx here, httptools and uvloop 1.3 ms (bench/rest.py).
        # Named, not "auto": a missing one is an error, not a silent fallback.
        config = uvicorn.Config(
            app, http=http, loop=loop, log_level="warning", lifespan="off", timeout_graceful_shutdown=2
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [self._socket]}, name="api", daemon=True
        )

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self) -> ApiServer:
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self._server.should_exit = True
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        self._socket.close()
