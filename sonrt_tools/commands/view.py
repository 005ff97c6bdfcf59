"""`sonrt view <job_id>`: open a job's recording in the rerun viewer, or say what it holds.

The recordings are written by rerun-sdk 0.41.0; the viewer of the same minor version (0.41.x, the
`rerun` command the SDK's wheel installs) opens them. `--summary` needs no viewer: it reads the file
with the SDK's own RRD reader and prints each entity's row count on the sim-time timeline.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from sonrt.config import cell_id
from sonrt.recordings import cell_recordings, recording_path

VIEWER_HINT = (
    "install rerun-sdk==0.41.0 (it provides the `rerun` viewer command), or copy the file to a machine that has it"
)


def viewer_command(path: Path) -> list[str] | None:
    """The command that opens `path` in a local viewer, or None when no viewer is installed."""
    viewer = shutil.which("rerun")
    return [viewer, str(path)] if viewer else None


def summarize(path: Path) -> list[str]:
    """One line per entity with data on the sim-time timeline (rows), then the static ones."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rows: dict[str, int] = {}
    static: set[str] = set()
    for chunk in reader.stream():
        entity = chunk.entity_path
        if chunk.is_static:
            static.add(entity)
        elif "sim_time" in chunk.timeline_names:
            rows[entity] = rows.get(entity, 0) + chunk.num_rows
    (store,) = reader.recordings()
    lines = [f"recording {store.recording_id}: {len(reader.blueprints())} blueprint(s)"]
    lines += [f"{entity:<40} {count:>6} rows" for entity, count in sorted(rows.items())]
    lines += [f"{entity:<40} static" for entity in sorted(static - set(rows)) if not entity.startswith("/__")]
    return lines


def _cmd_view(args: argparse.Namespace) -> int:
    try:
        path = recording_path(args.job_id, Path(args.dir) if args.dir else cell_recordings(cell_id()))
    except ValueError as exc:
        print(f"sonrt view: {exc}", file=sys.stderr)
        return 2
    if not path.is_file():
        print(f"sonrt view: no recording of job {args.job_id} at {path}", file=sys.stderr)
        return 1
    if args.summary:
        for line in summarize(path):
            print(line)
        return 0
    command = viewer_command(path)
    if command is None:
        print(f"sonrt view: no rerun viewer on PATH; {VIEWER_HINT}. The recording is {path}", file=sys.stderr)
        return 1
    return subprocess.call(command)


def add_view_command(subparsers) -> None:
    p = subparsers.add_parser("view", help="open a job's rerun recording in the viewer (or --summary)")
    p.add_argument("job_id")
    p.add_argument(
        "--dir",
        help=f"the folder of the cell's recordings (default: $SONRT_RECORDINGS_DIR/$SONRT_CELL, here {cell_recordings(cell_id())})",
    )
    p.add_argument("--summary", action="store_true", help="print the recording's entities and row counts instead")
    p.set_defaults(func=_cmd_view)
