"""The executive's side of the camera calibration: the one writer of the calibration file, and the one
that announces a new mount on `Keys.calibration_changes` (perception, motion and the recorder follow it).

No Zenoh here: `publish` is given. Reading and checking the file is `sonrt.calibration`'s, shared with
the services that follow it.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

from schemas.calibration import CalibrationChanged, CalibrationStatus, CameraCalibration
from schemas.common import Pose
from schemas.config import CameraConfig
from sonrt.calibration import (
    CalibrationRefused,
    calibration_path,
    check_calibration,
    mounted_camera,
    read_calibration,
    write_calibration,
)

log = logging.getLogger("sonrt.executive")


class CalibrationKeeper:
    def __init__(
        self,
        cell_id: str,
        camera: CameraConfig,
        publish: Callable[[CalibrationChanged], None],
        path: Path | None = None,
    ):
        self.cell_id = cell_id
        self.path = path or calibration_path(cell_id)
        self._nominal = camera
        self._publish = publish
        self._lock = threading.Lock()
        self._problem: str | None = None
        try:
            self._calibration = read_calibration(self.path, cell_id)
        except CalibrationRefused as exc:
            log.error("calibration refused, cell.yaml's camera mount is in force: %s", exc)
            self._calibration, self._problem = None, str(exc)

    def camera(self) -> CameraConfig:
        with self._lock:
            return mounted_camera(self._nominal, self._calibration)

    def mount(self) -> Pose:
        return self.camera().mount

    def status(self) -> CalibrationStatus:
        with self._lock:
            calibration, problem = self._calibration, self._problem
        camera = mounted_camera(self._nominal, calibration)
        return CalibrationStatus(
            source="cell_config" if calibration is None else "calibration",
            mount_frame=camera.mount_frame,
            mount=camera.mount,
            calibration=calibration,
            path=str(self.path),
            problem=problem,
        )

    def in_force(self, reason: str = "the mount in force") -> CalibrationChanged:
        """The mount in force, as an announcement (None: cell.yaml's)."""
        with self._lock:
            return CalibrationChanged(calibration=self._calibration, reason=reason)

    def announce(self, reason: str) -> None:
        """Announce the mount in force (on start: services that came up before the executive learn it)."""
        self._publish(self.in_force(reason))

    def apply(self, calibration: CameraCalibration, reason: str) -> None:
        """Store it (atomically) and announce it; from then on it is the mount in force."""
        check_calibration(calibration, self.cell_id)
        write_calibration(self.path, calibration)
        with self._lock:
            self._calibration, self._problem = calibration, None
        log.info("calibration in force (%s), written to %s", calibration.method, self.path)
        self._publish(CalibrationChanged(calibration=calibration, reason=reason))

    def remove(self, reason: str) -> CalibrationStatus:
        """Back to cell.yaml's mount: the file is kept beside as `<name>.removed`, and the change announced."""
        if self.path.exists():
            self.path.replace(self.path.with_name(self.path.name + ".removed"))
        with self._lock:
            self._calibration, self._problem = None, None
        log.info("calibration removed: cell.yaml's camera mount is in force (%s)", reason)
        self._publish(CalibrationChanged(calibration=None, reason=reason))
        return self.status()
