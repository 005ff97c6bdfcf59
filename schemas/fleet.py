"""A fleet: many cells on one Zenoh network. The fleet file (which cells, each with its cell config),
the executive's interface on the bus (what the fleet API asks each cell), recordings served over the
bus, and the fleet API's own bodies.

Per cell run the arm, perception and the executive; the sorter, motion planning and the recorder are
shared: one process (or a pool of them, each serving its share of the cells) serves every cell of the
fleet file, each with that cell's config.
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar, Literal

from pydantic import Field, model_validator

from schemas.common import Message
from schemas.executive import Health, JobEvent, JobRecord, ShelfView, SortRequest

CELL_ID_PATTERN = r"^[A-Za-z0-9_-]{1,64}$"  # one key chunk: no '/', no wildcard, no '@'
MAX_CELLS = 1000


class FleetCell(Message):
    """One cell of the fleet."""

    id: str = Field(pattern=CELL_ID_PATTERN, description="the cell id: its keys are sonrt/<id>/...")
    cell_config: Path | None = Field(
        None, description="its cell config (shelf, books, camera, poses); default: the packaged cell.yaml"
    )
    api_port: int | None = Field(
        None, ge=1, le=65535, description="its executive's REST port; default: SONRT_API_PORT + its index in the file"
    )


class FleetConfig(Message):
    """The fleet file (`SONRT_FLEET_CONFIG`, YAML): the cells one router network carries."""

    cells: list[FleetCell] = Field(min_length=1, max_length=MAX_CELLS)

    @model_validator(mode="after")
    def _unique(self) -> FleetConfig:
        ids = [cell.id for cell in self.cells]
        repeated = sorted({i for i in ids if ids.count(i) > 1})
        if repeated:
            raise ValueError(f"cell ids must be unique: {', '.join(repeated)} given more than once")
        return self

    @property
    def ids(self) -> list[str]:
        return [cell.id for cell in self.cells]

    def cell(self, cell_id: str) -> FleetCell:
        for cell in self.cells:
            if cell.id == cell_id:
                return cell
        raise KeyError(cell_id)


# The executive on the bus (sonrt/<cell>/executive/...): what the fleet API asks each cell.


class StatusQuery(Message):
    """Ask an executive for its cell's status."""


ExecutiveState = Literal["idle", "busy", "needs_help"]


class CellStatus(Message):
    """One cell as its executive sees it: what it does now, its latest job, its last perceived shelf."""

    cell: str
    at: float = Field(description="unix time the executive answered (a status older than one already had is stale)")
    state: ExecutiveState
    active_job: JobRecord | None = Field(None, description="the job running or waiting for help, if any")
    latest_job: JobRecord | None = Field(None, description="the newest job, whatever its state")
    shelf: ShelfView
    health: Health


class JobsQuery(Message):
    limit: int = Field(100, ge=1, le=1000, description="at most this many, newest first")


class JobRef(Message):
    """Names one job of the cell (to cancel it)."""

    job_id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")


# Recordings over the bus: the recorder serves each job's .rrd in chunks (no folder shared across hosts).

MAX_CHUNK_BYTES = 4 * 1024 * 1024


class RecordingRequest(Message):
    job_id: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_-]{0,63}$")
    offset: int = Field(0, ge=0, description="the first byte wanted")
    max_bytes: int = Field(1024 * 1024, ge=1, le=MAX_CHUNK_BYTES)


class RecordingChunk(Message):
    """Bytes `offset`.. of a closed recording; `total_bytes` its whole size. Errors: `not_found`, and
    `in_progress` while the recorder still writes it."""

    wire_format: ClassVar[str] = "msgpack"

    job_id: str
    offset: int = Field(ge=0)
    total_bytes: int = Field(ge=0)
    data: bytes


# A shared service's load, on sonrt/@pool/<role>/<pool index>/stats (for bench/fleet.py and operators).


class StatsQuery(Message):
    """Ask a shared service for its load figures."""


class QueueFigures(Message):
    requests: int = Field(ge=0)
    wait_p50_ms: float = Field(ge=0, description="time a request waited for its worker, median")
    wait_p99_ms: float = Field(ge=0)
    wait_max_ms: float = Field(ge=0)


class ServiceStats(Message):
    service: str
    pool_index: int = Field(ge=0)
    pool_size: int = Field(ge=1)
    cells: list[str]
    cpu_s: float = Field(ge=0, description="CPU time of the process so far (user + system)")
    queues: dict[str, QueueFigures] = Field(description="per request key (sorter/plan, motion/execute, ...)")


# The fleet API's own bodies.

CellState = Literal["ready", "busy", "needs_help", "lost"]


class CellView(Message):
    """`GET /cells`: one cell as the fleet sees it."""

    cell: str
    state: CellState = Field(
        description="lost: one of its own services (arm, perception, executive) has no liveliness token"
    )
    alive: dict[str, bool] = Field(
        description="each service the cell needs, per its liveliness token (shared ones included)"
    )
    job: JobRecord | None = Field(
        None, description="the current job; for a lost cell, its last known running job shown as paused"
    )
    latest_job: JobRecord | None = None
    shelf: ShelfView | None = Field(None, description="the last shelf the cell perceived")
    seen_at: float | None = Field(None, description="unix time of the cell's latest status")
    lost_at: float | None = Field(None, description="unix time the fleet saw the cell lost")


class CellList(Message):
    cells: list[CellView]


class FleetSortRequest(Message):
    """`POST /sort`: several cells at once, each with its target (null: that cell's default)."""

    targets: dict[str, SortRequest | None] = Field(
        min_length=1, max_length=MAX_CELLS, description="cell id -> its sort request"
    )


class CellJobAccepted(Message):
    cell: str
    job_id: str | None = None
    state: str | None = None
    error: str | None = Field(None, description="why this cell did not take the job")
    status: int = Field(description="the HTTP status of this cell's answer, as POST /cells/{cell}/sort gives it")


class FleetSortReply(Message):
    accepted: list[CellJobAccepted]


class CellJob(Message):
    cell: str
    job: JobRecord


class FleetJobList(Message):
    jobs: list[CellJob]
    unanswered: list[str] = Field(default_factory=list, description="cells whose executive did not answer")


class FleetEvent(Message):
    """One event of one cell, on the fleet API's SSE stream."""

    cell: str
    event: JobEvent
