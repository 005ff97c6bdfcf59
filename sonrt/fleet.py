"""The fleet file: which cells there are, each with its cell config (a shared service's share of them,
and its load figures: sonrt.shared).

Without a fleet file (`SONRT_FLEET_CONFIG`), the fleet is this process's one cell (SONRT_CELL, with
SONRT_CELL_CONFIG): a shared service then serves exactly what the single-cell service served.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from schemas.fleet import FleetCell, FleetConfig
from schemas.settings import CellSettings, FleetSettings
from sonrt.config import cell_id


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
