"""Loading the cell config and the process settings (environment variables)."""

from __future__ import annotations

import functools
import os
from importlib import resources
from pathlib import Path

import yaml

from schemas.config import CellConfig
from schemas.keys import Keys

DEFAULT_CELL_CONFIG = resources.files("sonrt") / "data" / "cell.yaml"


def cell_id() -> str:
    return os.environ.get("SONRT_CELL", "cell1")


def cell_keys(cell: str | None = None) -> Keys:
    """The key expressions of `cell`, else of this process's cell (SONRT_CELL)."""
    return Keys(cell or cell_id())


def zenoh_connect() -> list[str]:
    """Endpoints a service connects to; comma-separated in SONRT_ZENOH_CONNECT."""
    raw = os.environ.get("SONRT_ZENOH_CONNECT", "tcp/127.0.0.1:7447")
    return [e.strip() for e in raw.split(",") if e.strip()]


def load_cell_config(path: str | Path | None = None) -> CellConfig:
    """The cell config from `path`, else SONRT_CELL_CONFIG, else the packaged default."""
    path = path or os.environ.get("SONRT_CELL_CONFIG")
    text = Path(path).read_text() if path else DEFAULT_CELL_CONFIG.read_text()
    return _parse(text)


@functools.lru_cache(maxsize=8)
def _parse(text: str) -> CellConfig:
    return CellConfig.model_validate(yaml.safe_load(text))
