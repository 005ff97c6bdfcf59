"""`sonrt calibrate [--views K] [--dry-run] [--json]`: calibrate the camera mount of a running cell.

Posts a calibration job to the executive, prints a line per board view and the result (what each
hand-eye solver gave, the one chosen, its consistency), and exits 0 only when the job succeeded.
With `--json` the last line is one JSON object with the result.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import TextIO

import httpx

from schemas.calibration import DEFAULT_VIEWS, MAX_VIEWS
from schemas.executive import JobRecord
from sonrt_tools.client import default_url, job, job_events, start, talk


def result_text(job: JobRecord) -> str:
    lines = [f"job {job.job_id}: {job.state.upper()}" + (f": {job.error}" if job.error else "")]
    c = job.calibration
    if c is not None:
        applied = "in force" if job.calibration_applied else "NOT applied"
        lines += [
            f"  mount ({c.mount_frame})  xyz {[round(v, 5) for v in c.mount.xyz]} m  rpy {[round(v, 5) for v in c.mount.rpy]} rad  ({applied})",
            f"  method {c.method}, {c.views_used} of {c.views_total} views, reprojection {c.reprojection_px:.3f} px",
            f"  board positions from the views agree to {c.consistency_mm:.3f} mm / {c.consistency_deg:.4f} deg RMS",
            "  solvers:",
        ]
        for m in c.methods:
            if m.mount is None:
                lines.append(f"    {m.name:<11} failed: {m.error}")
            else:
                lines.append(
                    f"    {m.name:<11} xyz {[round(v, 5) for v in m.mount.xyz]}  spread {m.consistency_mm:.3f} mm / {m.consistency_deg:.4f} deg"
                )
    lines.append(f"  robot motion {job.robot_motion_s:.1f} s, {job.scans} captures")
    return "\n".join(lines)


def result_json(job: JobRecord) -> str:
    c = job.calibration
    summary = {"job_id": job.job_id, "state": job.state, "error": job.error, "applied": bool(job.calibration_applied)}
    if c is not None:
        summary |= {
            "mount_frame": c.mount_frame,
            "mount": c.mount.model_dump(),
            "method": c.method,
            "views_used": c.views_used,
            "views_total": c.views_total,
            "reprojection_px": c.reprojection_px,
            "consistency_mm": c.consistency_mm,
            "consistency_deg": c.consistency_deg,
        }
    summary["robot_motion_s"] = job.robot_motion_s
    return json.dumps(summary)


def run_calibrate(args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    def work(client: httpx.Client) -> int:
        job_id = start(client, "/calibrate", {"views": args.views, "dry_run": args.dry_run})
        out.write(f"calibration job {job_id} queued\n")
        for event in job_events(client, job_id):
            if event.kind in ("progress", "calibration") or event.to_phase in ("paused", "calibrating"):
                out.write(f"  {event.reason}\n")
                out.flush()
        record = job(client, job_id)
        out.write(result_text(record) + "\n")
        if args.json:
            out.write(result_json(record) + "\n")
        return 0 if record.state == "succeeded" else 1

    return talk("calibrate", args.url, args.timeout, err, work)


def add_calibrate_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibrate", help="calibrate the camera mount against the calibration board (a running cell)"
    )
    p.add_argument(
        "--views",
        type=int,
        default=DEFAULT_VIEWS,
        choices=range(8, MAX_VIEWS + 1),
        metavar=f"8..{MAX_VIEWS}",
        help=f"board views to take (default {DEFAULT_VIEWS})",
    )
    p.add_argument("--dry-run", action="store_true", help="measure and report, keep the calibration in force as it is")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object on the last line")
    p.add_argument(
        "--url", default=default_url(), help="the executive's API (default: SONRT_API_URL or port SONRT_API_PORT)"
    )
    p.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for each HTTP answer")
    p.set_defaults(func=run_calibrate)
    return p


MM_PER_INCH = 25.4


def run_calibration_board(args: argparse.Namespace, out: TextIO = sys.stdout, err: TextIO = sys.stderr) -> int:
    """The cell config's ChArUco board as a PNG to print at 100% (its DPI in the file), and what to measure."""
    from matplotlib.image import imsave

    from sonrt.charuco import board_image
    from sonrt.config import load_cell_config

    try:
        board = load_cell_config().calibration_board
    except (OSError, ValueError) as exc:
        err.write(f"sonrt calibration-board: the cell config: {exc}\n")
        return 2
    if board is None:
        err.write("sonrt calibration-board: the cell config has no calibration_board (docs/calibration.md)\n")
        return 2
    px_per_square = int(round(board.square_length * 1000 / MM_PER_INCH * args.dpi))
    square_mm = px_per_square / args.dpi * MM_PER_INCH
    image = board_image(board, px_per_square)
    try:
        imsave(args.out, image, cmap="gray", vmin=0, vmax=255, dpi=args.dpi, format="png")
    except OSError as exc:
        err.write(f"sonrt calibration-board: cannot write {args.out}: {exc}\n")
        return 1
    height, width = (n / args.dpi * MM_PER_INCH for n in image.shape)
    nx, ny = board.squares
    out.write(
        f"{args.out}: {nx} x {ny} squares of {square_mm:.2f} mm ({board.dictionary}), {width:.0f} x {height:.0f} mm "
        f"at {args.dpi} dpi\n"
        "Print it at 100% (no fit to page) on a flat, rigid plate; measure a square with a caliper and write it "
        "into cell.yaml's calibration_board.square_length (m), the marker likewise (marker_length), and where "
        "the board lies (xyz, rpy in the robot's base frame, where the views aim); then `sonrt calibrate`.\n"
    )
    return 0


def add_calibration_board_command(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "calibration-board", help="the cell config's ChArUco board as a PNG to print, at its size"
    )
    p.add_argument("out", help="the PNG to write")
    p.add_argument(
        "--dpi",
        type=int,
        default=300,
        choices=range(72, 1201),
        metavar="72..1200",
        help="printer resolution (default 300)",
    )
    p.set_defaults(func=run_calibration_board)
    return p
