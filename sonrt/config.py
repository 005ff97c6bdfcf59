"""The cell config file, and the cell's identity on the bus, from the process settings (`schemas.settings`)."""

from __future__ import annotations

import functools
from importlib import resources
from pathlib import Path

import yaml

from schemas.config import CellConfig
from schemas.keys import Keys
from schemas.settings import BusSettings, CellSettings
from sonrt.robot_model import ROBOT_LIMITS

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
    cell = CellConfig.model_validate(yaml.safe_load(text))
    check_poses_fit_robot(cell)
    return cell


def check_poses_fit_robot(cell: CellConfig) -> None:
    """Raise ValueError, naming the pose and the joint, where a configured pose is outside the joint
    ranges of the cell's robot (an FR3's joint 6 starts at 0.5445 rad, a Panda's at -0.0175)."""
    limits = ROBOT_LIMITS[cell.robot]
    poses = {"poses.home": cell.poses.home} | {f"poses.views[{k}]": q for k, q in enumerate(cell.poses.views or [])}
    for name, q in poses.items():
        for joint, (value, low, high) in enumerate(zip(q, limits.q_min, limits.q_max), start=1):
            if not low <= value <= high:
                raise ValueError(
                    f"{name}: joint {joint} at {value:.4f} rad is outside the {limits.name}'s range "
                    f"[{low:.4f}, {high:.4f}] (robot: {cell.robot})"
                )
