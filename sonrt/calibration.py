"""The camera mount in force: `cell.yaml`'s, or the stored calibration's, followed live on the bus.

The calibration file is `$SONRT_CALIBRATION`, else `~/.sonrt/calibration-<cell>.json`. Only the
executive writes it (after a calibration job) and then announces it on `Keys.calibration_changes`;
perception, motion and the recorder read it at start (and ask the executive for the mount in force on
`Keys.calibration_in_force`: a service on another host has no copy of the file) and apply every
announcement without a restart.
A file that is corrupt, for another cell, names a frame the robot does not have or holds values that
are not finite is refused with a log line saying why, and cell.yaml's mount is used instead.
"""

from __future__ import annotations

import json
import logging
import os
import threading
from collections.abc import Callable
from pathlib import Path

import pydantic

from schemas import endpoints
from schemas.calibration import CalibrationChanged, CalibrationQuery, CameraCalibration
from schemas.config import CameraConfig
from schemas.keys import Keys
from schemas.settings import SONRT_HOME, CellSettings
from sonrt.bus import RequestFailed
from sonrt.config import cell_id
from sonrt.robot_model import robot_frames

log = logging.getLogger("sonrt.calibration")


def calibration_path(cell: str | None = None) -> Path:
    """SONRT_CALIBRATION, else the cell's file in the sonrt home."""
    return CellSettings().calibration or SONRT_HOME / f"calibration-{cell or cell_id()}.json"


class CalibrationRefused(ValueError):
    """A calibration that must not be put in force; the message says why."""


def check_calibration(calibration: CameraCalibration, cell: str) -> None:
    if calibration.cell != cell:
        raise CalibrationRefused(f"it is for cell {calibration.cell!r}, this is cell {cell!r}")
    if calibration.mount_frame not in robot_frames():
        raise CalibrationRefused(f"its mount frame {calibration.mount_frame!r} is not a frame of the robot model")


def read_calibration(path: Path, cell: str) -> CameraCalibration | None:
    """The calibration stored at `path`, None if there is none; CalibrationRefused if it cannot be used."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise CalibrationRefused(f"cannot read {path}: {exc}") from exc
    try:
        calibration = CameraCalibration.model_validate(json.loads(text))
    except (ValueError, pydantic.ValidationError) as exc:  # JSONDecodeError is a ValueError
        raise CalibrationRefused(f"{path} is not a camera calibration: {str(exc).splitlines()[0]}") from exc
    check_calibration(calibration, cell)
    return calibration


def write_calibration(path: Path, calibration: CameraCalibration) -> None:
    """Atomically: a reader sees the old file or the new one, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(calibration.model_dump_json(indent=2) + "\n")
    os.replace(temporary, path)


def mounted_camera(camera: CameraConfig, calibration: CameraCalibration | None) -> CameraConfig:
    """The camera config with the calibration's mount in place of cell.yaml's."""
    if calibration is None:
        return camera
    return camera.model_copy(update={"mount_frame": calibration.mount_frame, "mount": calibration.mount})


class MountFollower:
    """The camera config in force for one service: loaded at start, replaced on every announcement.

    `on_change(camera)` is called with each new camera config (from Zenoh's thread); `camera` is the
    current one."""

    def __init__(
        self,
        node,
        camera: CameraConfig,
        on_change: Callable[[CameraConfig], None] | None = None,
        path: Path | None = None,
        keys: Keys | None = None,
        from_file: bool = True,
    ):
        """`keys`: the cell followed (a shared service follows several), else the node's own. `from_file`:
        start from the calibration file (a shared service of a fleet has none of its cells': it starts
        from cell.yaml's mount and takes the executive's answer)."""
        keys = keys or node.keys
        self._nominal = camera
        self._on_change = on_change
        self._lock = threading.Lock()
        self.path = path or calibration_path(keys.cell)
        self._cell = keys.cell
        self._log = node.log
        self._announced = False  # an announcement since start supersedes what the executive answered before it
        try:
            self.calibration = read_calibration(self.path, self._cell) if from_file else None
        except CalibrationRefused as exc:
            self._log.error("calibration refused, using cell.yaml's camera mount: %s", exc)
            self.calibration = None
        if self.calibration is not None:
            self._log.info(
                "camera mount from %s (%s, %d views)", self.path, self.calibration.method, self.calibration.views_used
            )
        self.camera = mounted_camera(camera, self.calibration)
        node.subscribe(endpoints.calibration_changes, self._on_announcement, keys=keys)
        # The executive keeps the file; a service on another host has no copy of it (or an old one): ask
        # the executive for the mount in force, off the start-up path (it may not be up yet, and it
        # announces its mount when it starts).
        threading.Thread(
            target=self._ask, args=(node, keys), name=f"{node.name}:mount:{keys.cell}", daemon=True
        ).start()

    def _ask(self, node, keys: Keys) -> None:
        try:
            change = node.ask(endpoints.calibration_in_force, CalibrationQuery(), cell=keys.cell)
        except RequestFailed as exc:
            self._log.info(
                "%s: no answer from the executive on the mount in force (%s): it announces it when it starts",
                keys.cell,
                exc.kind,
            )
            return
        except Exception as exc:  # the node closed meanwhile
            self._log.debug("mount query ended: %s", exc)
            return
        self._on_announcement(change, asked=True)

    def _on_announcement(self, change: CalibrationChanged, asked: bool = False) -> None:
        with self._lock:
            if asked and self._announced:
                return
            self._announced = self._announced or not asked
            if asked and change.calibration == self.calibration:
                return  # the file said the same
        if change.calibration is not None:
            try:
                check_calibration(change.calibration, self._cell)
            except CalibrationRefused as exc:
                self._log.error("announced calibration refused, keeping the mount in force: %s", exc)
                return
        with self._lock:
            self.calibration = change.calibration
            self.camera = mounted_camera(self._nominal, change.calibration)
            camera = self.camera
        where = "cell.yaml's" if change.calibration is None else f"calibrated ({change.calibration.method})"
        self._log.info(
            "camera mount now %s: xyz %s rpy %s (%s)", where, camera.mount.xyz, camera.mount.rpy, change.reason
        )
        if self._on_change is not None:
            self._on_change(camera)
