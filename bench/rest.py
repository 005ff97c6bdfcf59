"""REST transport benchmark: what a request costs through `ApiServer` (uvicorn in a thread, as the executive
and the fleet API run it), with the clients the project uses, with and without TCP_NODELAY on the server.

Prints p50 and p99 per request for a GET and a JSON POST: httpx on one kept-alive connection (the CLI, the
tests), http.client kept alive, and urllib (a new connection per request), and the ratio without/with
NODELAY measured in the same run. The app is a plain FastAPI app: this measures the transport, not a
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


def measure(nodelay: bool, count: int) -> dict[str, tuple[float, float]]:
    server = ApiServer(app(), port=0)
    if not nodelay:  # as it was before: accepted connections then inherit Nagle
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
    with_nodelay, without = measure(True, args.requests), measure(False, args.requests)
    print(f"{args.requests} requests each; ms per request, p50 / p99")
    print(f"{'client':34} {'NODELAY (now)':>16} {'without (before)':>18} {'ratio p50':>10}")
    for name, (p50, p99) in with_nodelay.items():
        old50, old99 = without[name]
        print(f"{name:34} {p50:7.2f} / {p99:6.2f} {old50:8.2f} / {old99:6.2f} {old50 / p50:9.1f}x")


if __name__ == "__main__":
    main()
