"""REST and SSE latency of a running cell as its users reach it.

    .venv/bin/python bench/api_latency.py [--requests 200] [--events 100]

A fleet of one cell (`sonrt up --fleet`, real processes through the harness). Jobs are sorted until the
cell's `/jobs/{id}/events` and the fleet API's `/events`, read at once, have each carried `--events` job
events; each event's latency is from its `time` (the executive's clock, when it made the event) to its
receipt here (the same host clock). Then, with the cell idle, the executive's `GET /health` and
`GET /jobs/{id}` are timed `--requests` times each by:

- httpx, one kept-alive connection (the project's CLI and tests), and a new connection per request;
- curl, its own `time_total` (a new connection per process; the process start is not counted);
- a browser: headless Chromium (Selenium) on the console page, `fetch()` timed with `performance.now()`.

Prints p50 / p99 in ms per client and route, and the events' p50 / p99 / max per stream.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import httpx  # noqa: E402
import numpy as np  # noqa: E402
from httpx_sse import connect_sse  # noqa: E402

from schemas.executive import JobEvent  # noqa: E402
from schemas.fleet import FleetCell, FleetEvent  # noqa: E402
from schemas.sim import LayoutReply, SimReset  # noqa: E402
from sonrt.bus import request  # noqa: E402
from sonrt_tools.client import api_client  # noqa: E402
from sonrt_tools.harness import StartedFleet, started_fleet  # noqa: E402

CELL = "cell1"
TARGET = ["R", "G", "B", None, None, None]
JOB_TIMEOUT_S = 600.0
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
FETCH_TIMES_JS = """
const [path, token, count, done] = arguments;
const times = [];
for (let k = 0; k <= count; k++) {
  const start = performance.now();
  const answer = await fetch(path, {headers: {Authorization: `Bearer ${token}`}});
  await answer.text();
  if (!answer.ok) { done({error: `${answer.status}`}); return; }
  if (k > 0) times.push(performance.now() - start);  // the first opens the connection
}
done({times});
"""


def spread(values_ms: list[float]) -> str:
    if not values_ms:
        return "none"
    return f"{np.percentile(values_ms, 50):6.2f} / {np.percentile(values_ms, 99):6.2f}"


def take_latencies(source, event_of, into: list[float], made_after: float = 0.0) -> None:
    """Each job event's latency on an SSE stream, in ms, appended to `into` (those made after `made_after`)."""
    for sse in source.iter_sse():
        received = time.time()
        if sse.data:  # keep-alive pings carry none
            made = event_of(sse.data).time
            if made >= made_after:
                into.append((received - made) * 1e3)


class FleetStream(threading.Thread):
    """The fleet API's `/events`, read on a thread for the whole run: each job event's latency, in ms."""

    def __init__(self, client: httpx.Client):
        super().__init__(daemon=True)
        self.client = client
        self.latencies_ms: list[float] = []
        self.opened = threading.Event()

    def run(self) -> None:
        try:
            with connect_sse(self.client, "GET", "/events", timeout=httpx.Timeout(10.0, read=None)) as source:
                source.response.raise_for_status()
                self.opened.set()
                take_latencies(source, lambda data: FleetEvent.model_validate_json(data).event, self.latencies_ms)
        except httpx.TransportError:  # the fleet stops at the run's end and cuts the stream
            pass


def sort_until(
    fleet: StartedFleet, cell_api: httpx.Client, fleet_stream: FleetStream, events: int
) -> tuple[int, list[float]]:
    """Sort seeded layouts, each job's own stream read as it runs, until it and the fleet's stream have each
    carried `events` events; the number of jobs, and the job streams' latencies. A job's stream opens just
    after its POST, so it may replay the job's first events: only those made after it opened are counted."""
    session = fleet.session()
    own: list[float] = []
    jobs = 0
    try:
        while min(len(own), len(fleet_stream.latencies_ms)) < events:
            request(session, f"sonrt/{CELL}/sim/reset", SimReset(seed=jobs), LayoutReply, timeout_s=30)
            answer = cell_api.post("/sort", json={"target": TARGET})
            answer.raise_for_status()
            path = f"/jobs/{answer.json()['job_id']}/events"
            with connect_sse(cell_api, "GET", path, timeout=httpx.Timeout(10.0, read=JOB_TIMEOUT_S)) as source:
                take_latencies(source, JobEvent.model_validate_json, own, made_after=time.time())
            jobs += 1
    finally:
        session.close()
    return jobs, own


def timed(call, count: int) -> list[float]:
    call()  # warm-up
    times = []
    for _ in range(count):
        start = time.perf_counter()
        call()
        times.append((time.perf_counter() - start) * 1e3)
    return times


def curl_times(url: str, token: str, count: int) -> list[float]:
    argv = ["curl", "-s", "-o", "/dev/null", "-w", "%{time_total}", "-H", f"Authorization: Bearer {token}", url]
    return [float(subprocess.run(argv, capture_output=True, text=True, check=True).stdout) * 1e3 for _ in range(count)]


def browser_times(base: str, token: str, paths: list[str], count: int) -> dict[str, list[float]]:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    for argument in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu"):
        options.add_argument(argument)
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    try:
        driver.set_script_timeout(120)
        driver.get(base + "/")  # the console: fetch() from its own origin, as the page does
        found = {}
        for path in paths:
            answer = driver.execute_async_script(FETCH_TIMES_JS, path, token, count)
            if "error" in answer:
                raise RuntimeError(f"the browser's fetch of {path}: {answer['error']}")
            found[path] = answer["times"]
        return found
    finally:
        driver.quit()


def measure_requests(base: str, token: str, job_id: str, count: int) -> None:
    paths = ["/health", f"/jobs/{job_id}"]
    headers = {"Authorization": f"Bearer {token}"}
    print(f"\n{count} requests each, ms, p50 / p99")
    print(f"{'client':38} {'GET /health':>16} {'GET /jobs/{id}':>16}")
    with httpx.Client(base_url=base, headers=headers) as kept:
        rows = {
            "httpx, one kept-alive connection": [
                timed(lambda p=p: kept.get(p).raise_for_status(), count) for p in paths
            ]
        }
    with httpx.Client(base_url=base, headers={**headers, "Connection": "close"}) as fresh:
        rows["httpx, a new connection per request"] = [
            timed(lambda p=p: fresh.get(p).raise_for_status(), count) for p in paths
        ]
    rows["curl (its time_total)"] = [curl_times(base + p, token, count) for p in paths]
    browser = browser_times(base, token, paths, count)
    rows["Chromium fetch(), kept alive"] = [browser[p] for p in paths]
    for name, (health, record) in rows.items():
        print(f"{name:38} {spread(health):>16} {spread(record):>16}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=200)
    parser.add_argument("--events", type=int, default=100)
    args = parser.parse_args()
    env = {"SONRT_LOG_LEVEL": "WARNING"}
    with (
        tempfile.TemporaryDirectory(prefix="sonrt-api-") as workdir,
        started_fleet(Path(workdir), [FleetCell(id=CELL)], env=env, ready_timeout_s=600) as fleet,
        fleet.api_client(timeout_s=60) as fleet_api,
        api_client(fleet.cell_api(CELL), timeout_s=60, token=fleet.token) as cell_api,
    ):
        token = fleet.token or ""
        fleet_stream = FleetStream(fleet_api)
        fleet_stream.start()
        if not fleet_stream.opened.wait(30):
            raise RuntimeError("the fleet API's /events did not open")
        began = time.monotonic()
        jobs, own = sort_until(fleet, cell_api, fleet_stream, args.events)
        print(f"{jobs} jobs in {time.monotonic() - began:.0f} s; job events, ms from the event's time to its receipt:")
        for name, latencies in (
            ("the cell, /jobs/{id}/events", own),
            ("the fleet API, /events", fleet_stream.latencies_ms),
        ):
            print(f"  {name:30} p50 / p99 {spread(latencies)}, max {max(latencies):6.1f}  ({len(latencies)} events)")
        last = cell_api.get("/jobs", params={"limit": 1}).json()["jobs"][0]["job_id"]
        measure_requests(fleet.cell_api(CELL), token, last, args.requests)
        print(f"\nthe machine's load average (1 min): {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
