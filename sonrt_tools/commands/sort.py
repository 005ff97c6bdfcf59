"""`sonrt sort --target R,G,B,_,_,_`: post a sort job to the executive and follow it live.

Shows a progress bar that follows the job's phase, one line per finished move (from the job's
server-sent events), then the result; exits 0 only when the job succeeded.
"""

from __future__ import annotations

import argparse
import sys
from typing import TextIO

import httpx

from schemas.common import parse_shelf, shelf_text
from schemas.executive import JobEvent, JobRecord
from sonrt_tools.client import default_url, job, job_events, start, talk

BAR_WIDTH = 24


def progress_bar(event: JobEvent, width: int = BAR_WIDTH) -> str:
    total = max(event.moves_planned, 1)
    filled = round(width * min(event.moves_done, total) / total)
    return f"[{'#' * filled}{'.' * (width - filled)}] {event.moves_done}/{event.moves_planned} moves  {event.to_phase}"


def move_line(event: JobEvent) -> str:
    move = event.move
    assert move is not None
    retries = f", {move.grasp_attempts} grasp attempts" if move.grasp_attempts > 1 else ""
    return (
        f"move {move.index + 1}/{event.moves_planned}: {move.item} slot {move.src} -> {move.dst} "
        f"({move.robot_motion_s:.1f} s robot motion, {move.wall_s:.1f} s wall{retries})"
    )


def result_text(job: JobRecord) -> str:
    wall = (job.finished_at - job.started_at) if job.finished_at and job.started_at else None
    lines = [
        f"job {job.job_id}: {job.state.upper()}" + (f": {job.error}" if job.error else ""),
        f"  initial shelf  {shelf_text(job.initial_shelf or [])}",
        f"  target         {shelf_text(job.target)}",
        f"  final shelf    {shelf_text(job.final_shelf or [])}",
        f"  moves          {job.moves_done} done ({', '.join(f'{m.item} {m.src}->{m.dst}' for m in job.moves) or 'none'})",
        f"  re-plans {job.replans}, grasp retries {job.grasp_retries}, place retries {job.place_retries}, captures {job.scans}",
        *(
            [f"  camera mount   {len(job.drift_alarms)} drift alarm(s), {job.recalibrations} recalibration(s)"]
            if job.drift_alarms
            else []
        ),
        f"  time           {job.robot_motion_s:.1f} s robot motion"
        + (f", {wall:.1f} s wall" if wall is not None else ""),
    ]
    return "\n".join(lines)


def follow(client: httpx.Client, job_id: str, out: TextIO) -> None:
    """Print the live progress until the event stream ends (the job ended)."""
    live = out.isatty()
    for event in job_events(client, job_id):
        if event.kind == "move":
            out.write(("\r\033[K" if live else "") + move_line(event) + "\n")
        elif event.kind in ("calibration_drift", "calibration"):
            out.write(("\r\033[K" if live else "") + event.reason + "\n")
        elif live:
            out.write("\r\033[K" + progress_bar(event))
        elif event.to_phase in ("scanning", "planning", "paused", "final_verification"):
            out.write(f"{progress_bar(event)}: {event.reason}\n")  # a log, not a redrawn bar
        out.flush()
    if live:
        out.write("\n")


def run_sort(args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    body = {}
    if args.target is not None:
        try:
            body["target"] = parse_shelf(args.target)
        except ValueError as exc:
            print(f"sonrt sort: {exc}", file=err)
            return 2

    def work(client: httpx.Client) -> int:
        job_id = start(client, "/sort", body)
        out.write(f"job {job_id} queued\n")
        follow(client, job_id, out)
        record = job(client, job_id)
        out.write(result_text(record) + "\n")
        return 0 if record.state == "succeeded" else 1

    return talk("sort", args.url, args.timeout, err, work)


def add_sort_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser("sort", help="sort the shelf: post a job to the executive and follow it live")
    p.add_argument("--target", help="e.g. R,G,B,_,_,_ (_ empty, * don't care); default: the cell config's")
    p.add_argument(
        "--url", default=default_url(), help="the executive's API (default: SONRT_API_URL or port SONRT_API_PORT)"
    )
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each HTTP answer")
    p.set_defaults(func=run_sort)
    return p
