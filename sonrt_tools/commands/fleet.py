"""`sonrt fleet status`: every cell of the fleet in a live table (the fleet API's `GET /cells`, once a
second; `--once` prints it once). Exits 1 when the fleet API cannot be reached, or with `--once` when a
cell is lost."""

from __future__ import annotations

import argparse
import sys
import time

import httpx
from rich.console import Console
from rich.live import Live
from rich.table import Table  # rich: a requirement of sonrt (requirements.txt)

from schemas.common import shelf_text
from schemas.fleet import CellList, CellView
from schemas.settings import FleetSettings
from sonrt_tools.client import ApiRefused, api_client, error_of

STATE_STYLE = {"ready": "green", "busy": "cyan", "needs_help": "yellow", "lost": "bold red"}


def default_fleet_url() -> str:
    return f"http://127.0.0.1:{FleetSettings().api_port}"


def row(view: CellView, now: float) -> list[str]:
    """One cell as the table shows it: cell, state, services down, job, progress, shelf, newest result."""
    down = [name for name, up in view.alive.items() if not up]
    lost_for = f" {now - view.lost_at:.0f} s" if view.lost_at is not None else ""
    job = view.job
    progress = f"{job.moves_done}/{job.moves_planned} {job.phase}" if job is not None else ""
    latest = view.latest_job
    result = (
        f"{latest.job_id} {latest.state}" if latest is not None and (job is None or latest.job_id != job.job_id) else ""
    )
    return [
        view.cell,
        view.state + lost_for,
        ", ".join(down),
        job.job_id if job is not None else "",
        progress,
        shelf_text(view.shelf.slots) if view.shelf is not None else "?",
        result,
    ]


def table(cells: CellList, now: float) -> Table:
    out = Table(
        title=f"sonrt fleet: {len(cells.cells)} cell(s), {sum(c.state == 'lost' for c in cells.cells)} lost",
        expand=False,
    )
    for heading in ("cell", "state", "down", "job", "progress", "shelf", "newest job"):
        out.add_column(heading)
    for view in cells.cells:
        values = row(view, now)
        values[1] = f"[{STATE_STYLE.get(view.state, '')}]{values[1]}[/]"
        out.add_row(*values)
    return out


def fetch(client: httpx.Client) -> CellList:
    answer = client.get("/cells")
    if answer.status_code != 200:
        raise ApiRefused(answer.status_code, error_of(answer))
    return CellList.model_validate(answer.json())


def run_status(args: argparse.Namespace, out=None) -> int:
    console = Console(file=out or sys.stdout)
    try:
        with api_client(args.url, args.timeout) as client:
            if args.once:
                cells = fetch(client)
                console.print(table(cells, time.time()))
                return 1 if any(c.state == "lost" for c in cells.cells) else 0
            with Live(table(fetch(client), time.time()), console=console, refresh_per_second=4) as live:
                while True:
                    time.sleep(args.interval)  # the refresh period of a live view, not a wait for a condition
                    live.update(table(fetch(client), time.time()))
    except ApiRefused as exc:
        print(f"sonrt fleet status: {exc}", file=sys.stderr)
        return 1
    except httpx.HTTPError as exc:
        print(f"sonrt fleet status: cannot talk to the fleet API at {args.url}: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0


def add_fleet_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("fleet", help="the fleet of cells on one bus (docs/fleet.md)")
    sub = p.add_subparsers(dest="fleet_command", required=True)
    q = sub.add_parser(
        "status", help="every cell: state, services down, job, progress, shelf (a live table; Ctrl-C ends it)"
    )
    q.add_argument(
        "--url", default=default_fleet_url(), help="the fleet API (default: this host at SONRT_FLEET_API_PORT)"
    )
    q.add_argument("--once", action="store_true", help="print the table once and exit (1 if a cell is lost)")
    q.add_argument("--interval", type=float, default=1.0, help="seconds between refreshes of the live table")
    q.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each HTTP answer")
    q.set_defaults(func=run_status)
    return p
