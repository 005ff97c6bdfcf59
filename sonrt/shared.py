"""A shared service: one process (or each member of a pool) serving many cells of a fleet, each with that
cell's config; which cells it serves, and its load figures on the bus. A single cell's service is the
one-cell case: without a fleet file it serves exactly its own cell."""

from __future__ import annotations

import resource

import numpy as np

from schemas import endpoints
from schemas.config import CellConfig
from schemas.fleet import FleetConfig, QueueFigures, ServiceStats, StatsQuery
from schemas.keys import pool_stats
from schemas.settings import FleetSettings
from sonrt.config import load_cell_config
from sonrt.fleet import load_fleet


def share(cells: list[str], pool_index: int, pool_size: int) -> list[str]:
    """The cells pool member `pool_index` of `pool_size` serves: every pool_size-th, so that each cell
    has exactly one server (a query for it is answered once; two motion services must never both
    drive one arm)."""
    return [cell for k, cell in enumerate(cells) if k % pool_size == pool_index]


def served_configs(fleet: FleetConfig | None = None, settings: FleetSettings | None = None) -> dict[str, CellConfig]:
    """This shared service's cells, each with its cell config."""
    fleet = fleet or load_fleet()
    settings = settings or FleetSettings()
    mine = share(fleet.ids, settings.pool_index, settings.pool_size)
    return {cell: load_cell_config(fleet.cell(cell).cell_config) for cell in mine}


def queue_figures(waits_s: list[float]) -> QueueFigures:
    ms = np.array(waits_s) * 1e3 if waits_s else np.zeros(1)
    return QueueFigures(
        requests=len(waits_s),
        wait_p50_ms=float(np.percentile(ms, 50)),
        wait_p99_ms=float(np.percentile(ms, 99)),
        wait_max_ms=float(ms.max()),
    )


def serve_stats(node, settings: FleetSettings | None = None) -> None:
    """Serve the shared service's load figures on `pool_stats(name, pool index)`."""
    settings = settings or FleetSettings()

    def stats(_: StatsQuery) -> ServiceStats:
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return ServiceStats(
            service=node.name,
            pool_index=settings.pool_index,
            pool_size=settings.pool_size,
            cells=list(node.cells),
            cpu_s=usage.ru_utime + usage.ru_stime,
            queues={name: queue_figures(waits) for name, waits in node.queueing.snapshot().items()},
        )

    node.serve(endpoints.service_stats, stats, key=pool_stats(node.name, settings.pool_index))
