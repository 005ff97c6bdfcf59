"""REST transport benchmark: what a request costs through `ApiServer` (uvicorn in a thread, as the executive
and the fleet API run it), with the clients the project uses: as it was (uvicorn's h11 protocol, Nagle on
the accepted sockets), with the first fix (TCP_NODELAY), and as it is (httptools and uvloop, NODELAY).

Prints p50 and p99 per request for a GET and a JSON POST: httpx on one kept-alive connection (the CLI, the
tests), http.client kept alive, and urllib (a new connection per request), and each setting's ratio to
now's, measured in the same run. The app is a plain FastAPI app: this measures the transport, not a
route's work (a route behind a Zenoh query adds its round trip, about 0.6 ms here).

Run: .venv/bin/python bench/rest.py [--requests 200]   (from the repository root)
"""

from __future__ import annotations

import argparse
import http.client
import json
import socket
import statistics
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx  # noqa: E402
from fastapi import FastAPI  # noqa: E402

from sonrt.api_server import ApiServer  # noqa: E402


def app() -> FastAPI:
    api = FastAPI()

    @api.get("/health")
    def health() -> dict:
        return {"ok": True}

    @api.post("/sort")
    def sort(body: dict) -> dict:
        return body

    return api


def timed(call: Callable[[], object], count: int) -> tuple[float, float]:
    """(p50, p99) of `count` calls, in milliseconds, after one warm-up call."""
    call()
    samples = []
    for _ in range(count):
        start = time.perf_counter()
        call()
        samples.append(time.perf_counter() - start)
    samples.sort()
    return statistics.median(samples) * 1e3, samples[min(len(samples) - 1, int(0.99 * len(samples)))] * 1e3


def clients(url: str, host: str, port: int) -> dict[str, Callable[[], object]]:
    kept = httpx.Client(base_url=url)
    connection = http.client.HTTPConnection(host, port, timeout=10)
    body = {"target": ["R", "G", "B", None, None, None]}

    def http_client_get() -> bytes:
        connection.request("GET", "/health")
        return connection.getresponse().read()

    def urllib_post() -> bytes:
        request = urllib.request.Request(f"{url}/sort", json.dumps(body).encode(), {"content-type": "application/json"})
        with urllib.request.urlopen(request, timeout=10) as answer:
            return answer.read()

    return {
        "httpx kept alive, GET": lambda: kept.get("/health"),
        "httpx kept alive, POST json": lambda: kept.post("/sort", json=body),
        "http.client kept alive, GET": http_client_get,
        "urllib new connection, POST json": urllib_post,
    }


SETTINGS = {  # (uvicorn's protocol, its event loop, TCP_NODELAY): as it was, the first fix, and as it is
    "h11+asyncio, Nagle": ("h11", "asyncio", False),
    "h11+asyncio, NODELAY": ("h11", "asyncio", True),
    "httptools+uvloop (now)": ("httptools", "uvloop", True),
}


def measure(http: str, loop: str, nodelay: bool, count: int) -> dict[str, tuple[float, float]]:
    server = ApiServer(app(), port=0, http=http, loop=loop)
    if not nodelay:  # accepted connections then inherit Nagle
        server._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 0)
    server.start()
    try:
        return {name: timed(call, count) for name, call in clients(server.url, server.host, server.port).items()}
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=200, help="requests per client and setting")
    args = parser.parse_args()
    found = {label: measure(*setting, args.requests) for label, setting in SETTINGS.items()}
    now = found["httptools+uvloop (now)"]
    print(f"{args.requests} requests each; ms per request, p50 / p99; the ratios: each p50 over now's")
    print(f"{'client':34} " + " ".join(f"{label:>26}" for label in SETTINGS))
    for name, (p50, _) in now.items():
        cells = [
            f"{found[label][name][0]:7.2f} / {found[label][name][1]:6.2f} ({found[label][name][0] / p50:4.1f}x)"
            for label in SETTINGS
        ]
        print(f"{name:34} " + " ".join(f"{cell:>26}" for cell in cells))


if __name__ == "__main__":
    main()
