"""Where job recordings live. No rerun import: the executive's API serves these files without it."""

from __future__ import annotations

import re
from pathlib import Path

from schemas.settings import CellSettings

SUFFIX = ".rrd"
# Job ids are the executive's 12 hex characters; any plain name of letters, digits, - and _ is accepted,
# nothing that could leave the recordings directory (no separators, no dots).
_JOB_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")


def recordings_dir() -> Path:
    """`$SONRT_RECORDINGS_DIR`, or `recordings/` in the working directory."""
    return CellSettings().recordings_dir


def cell_recordings(cell: str, directory: Path | None = None) -> Path:
    """Where the recorder keeps one cell's recordings: `<recordings dir>/<cell>/` (a recorder shared by a
    fleet keeps each cell's apart, and serves a cell only its own)."""
    return (directory if directory is not None else recordings_dir()) / cell


def in_progress(path: Path) -> Path:
    """Where a recording is written until it is closed: renamed to `path` then, so that a file at `path`
    is always a whole recording (a reader never sees one half written)."""
    return path.with_name(path.name + ".part")


def recording_path(job_id: str, directory: Path | None = None) -> Path:
    """The recording file of a job (it may not exist yet); ValueError for an id that is not a plain name."""
    if not isinstance(job_id, str) or not _JOB_ID.fullmatch(job_id):
        raise ValueError(f"invalid job id {job_id!r}: expected 1-64 letters, digits, '-' or '_'")
    return (directory if directory is not None else recordings_dir()) / f"{job_id}{SUFFIX}"
