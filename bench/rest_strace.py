"""Where httpx's 44 ms per request came from, shown with strace's timestamps, before and after TCP_NODELAY.

    .venv/bin/python bench/rest_strace.py [--requests 3]     (needs strace)

bench/rest.py's app behind `ApiServer` runs in a process of its own: as it was (uvicorn's h11 protocol,
accepted connections with Nagle's algorithm), with TCP_NODELAY, and as it is (httptools, TCP_NODELAY). An httpx client on one kept-alive connection
runs under `strace -tt -T`; for each request this prints the client's system calls from its send to the
body's receipt, with the time each took. Before: the headers arrive, then the client's poll waits ~40 ms
for the body (uvicorn writes them apart; Nagle holds the body until the client ACKs the headers, and the
client delays its ACK by up to 40 ms). With NODELAY the body follows at once; with httptools it comes in the
same segment as the headers.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SERVER = f"""
import socket, sys, threading
sys.path[:0] = [{str(ROOT / "bench")!r}, {str(ROOT)!r}]
from rest import app
from sonrt.api_server import ApiServer
server = ApiServer(app(), port=0, http=sys.argv[2], loop=sys.argv[3])
server._socket.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, int(sys.argv[1]))
server.start()
print(server.port, flush=True)
threading.Event().wait()
"""
CLIENT = """
import sys, time, httpx
client = httpx.Client(base_url=f"http://127.0.0.1:{sys.argv[1]}")
client.get("/health")  # the connection opens
for _ in range(int(sys.argv[2])):
    start = time.perf_counter()
    client.get("/health")
    print(f"GET /health: {(time.perf_counter() - start) * 1e3:.1f} ms", file=sys.stderr)
"""
CALL = re.compile(r"^\d+ (\S+) (sendto|recvfrom|poll)\((.*)<([\d.]+)>$")


def traced(nodelay: int, http: str, loop: str, requests: int) -> tuple[list[str], list[str]]:
    """(the client's request times, its calls per request) with the server's TCP_NODELAY at `nodelay`."""
    server = subprocess.Popen(
        [sys.executable, "-c", SERVER, str(nodelay), http, loop], stdout=subprocess.PIPE, text=True
    )
    try:
        assert server.stdout is not None
        port = server.stdout.readline().strip()
        with tempfile.NamedTemporaryFile(suffix=".strace") as trace:
            argv = ["strace", "-f", "-tt", "-T", "-e", "trace=sendto,recvfrom,poll", "-o", trace.name]
            ran = subprocess.run(
                [*argv, sys.executable, "-c", CLIENT, port, str(requests)], capture_output=True, text=True
            )
            lines = Path(trace.name).read_text().splitlines()
    finally:
        server.kill()
        server.wait()
    calls, keep = [], False
    sends = 0
    for line in lines:
        found = CALL.match(line)
        if found is None:
            continue
        clock, name, args, took = found.groups()
        if name == "sendto" and "GET /health" in args:
            sends += 1
            keep = sends > 1  # the first request opened the connection
        if keep and not (name == "poll" and "POLLOUT" in args):
            call, _, returned = args.rpartition(") = ")
            calls.append(f"{clock} {name}({call[:44]}...) = {returned.strip()[:40]} <{float(took) * 1e3:.3f} ms>")
        if name == "recvfrom" and '"{\\"ok' in args:
            keep = False
    return ran.stderr.strip().splitlines(), calls


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=3)
    args = parser.parse_args()
    runs = (
        ("before: uvicorn's h11 on asyncio, Nagle on the accepted socket", 0, "h11", "asyncio"),
        ("the first fix: h11 on asyncio, TCP_NODELAY", 1, "h11", "asyncio"),
        (
            "now: httptools on uvloop (one send per response), TCP_NODELAY (sonrt/api_server.py)",
            1,
            "httptools",
            "uvloop",
        ),
    )
    for label, nodelay, http, loop in runs:
        times, calls = traced(nodelay, http, loop, args.requests)
        print(f"== {label}: {', '.join(t.split(': ')[1] for t in times)}")
        for call in calls:
            print("  " + call)


if __name__ == "__main__":
    main()
