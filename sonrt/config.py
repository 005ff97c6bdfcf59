"""The cell config file, and the cell's identity on the bus, from the process settings (`schemas.settings`)."""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import yaml

from schemas.config import CellConfig
from schemas.keys import Keys
from schemas.settings import BusSettings, CellSettings

DEFAULT_CELL_CONFIG = resources.files("sonrt") / "data" / "cell.yaml"


def cell_id() -> str:
    return BusSettings().cell


def cell_keys(cell: str | None = None) -> Keys:
    """The key expressions of `cell`, else of this process's cell (SONRT_CELL)."""
    return Keys(cell or cell_id())


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """The cell config from `path`, else SONRT_CELL_CONFIG, else the packaged default."""
    path = path or CellSettings().cell_config
    text = Path(path).read_text() if path else DEFAULT_CELL_CONFIG.read_text()
    return _parse(text)


@functools.lru_cache(maxsize=8)
def _parse(text: str) -> CellConfig:
    return CellConfig.model_validate(yaml.safe_load(text))
