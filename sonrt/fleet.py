"""The fleet file, and which cells a shared service serves.

Without a fleet file (`SONRT_FLEET_CONFIG`), the fleet is this process's one cell (SONRT_CELL, with
SONRT_CELL_CONFIG): a shared service then serves exactly what the single-cell service served.
"""

from __future__ import annotations

import resource
from pathlib import Path

import numpy as np
import yaml

from schemas import endpoints
from schemas.config import CellConfig
from schemas.fleet import FleetCell, FleetConfig, QueueFigures, ServiceStats, StatsQuery
from schemas.keys import fleet_stats
from schemas.settings import CellSettings, FleetSettings
from sonrt.config import cell_id, load_cell_config


def load_fleet(path: str | Path | None = None, cell: str | None = None) -> FleetConfig:
    """The fleet file at `path`, else SONRT_FLEET_CONFIG, else one cell: `cell` (a service's own), else
    this process's (SONRT_CELL). A cell config given relative to the fleet file is relative to its folder."""
    path = path or FleetSettings().config
    if path is None:
        return FleetConfig(cells=[FleetCell(id=cell or cell_id(), cell_config=CellSettings().cell_config)])
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read the fleet file {path}: {exc}") from exc
    fleet = FleetConfig.model_validate(data)
    for member in fleet.cells:
        if member.cell_config is not None and not member.cell_config.is_absolute():
            member.cell_config = (path.parent / member.cell_config).resolve()
    return fleet


def numbered_fleet(count: int) -> FleetConfig:
    """cell1..cellN, each with this process's cell config (SONRT_CELL_CONFIG, else the packaged one)."""
    return FleetConfig(
        cells=[FleetCell(id=f"cell{k}", cell_config=CellSettings().cell_config) for k in range(1, count + 1)]
    )


def write_fleet(fleet: FleetConfig, path: Path) -> Path:
    path.write_text(yaml.safe_dump(fleet.model_dump(mode="json", exclude_none=True), sort_keys=False))
    return path


def in_a_fleet(settings: FleetSettings | None = None) -> bool:
    """Whether this process serves a fleet file's cells (not just its own one)."""
    return (settings or FleetSettings()).config is not None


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
    """Serve the shared service's load figures on `fleet_stats(name, pool index)`."""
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

    node.serve(endpoints.service_stats, stats, key=fleet_stats(node.name, settings.pool_index))
