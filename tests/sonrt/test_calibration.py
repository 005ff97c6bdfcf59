"""The calibration file: written atomically, read back, a version 1 file (the flat mount) upgraded, and
refused (with the reason) when it is corrupt, for another cell, names a frame the robot lacks or holds
values that are not numbers."""

import json
from pathlib import Path

import pytest

from schemas.calibration import CALIBRATION_VERSION, CameraCalibration
from schemas.common import Pose
from sonrt.calibration import CalibrationRefused, calibration_path, mounted_camera, read_calibration, write_calibration
from sonrt.config import load_cell_config

V1_FILE = Path(__file__).parents[1] / "data" / "calibration_v1.json"  # as the version 1 code wrote one


def calibration(**changes) -> CameraCalibration:
    fields = dict(
        cell="cell1",
        created_at=1.0,
        mount_frame="panda_hand",
        mount=Pose(xyz=(0.07, 0.0, 0.04), rpy=(0.0, 0.0, 1.6)),
        method="park+refined",
        views_used=18,
        views_total=18,
        reprojection_px=0.05,
        consistency_mm=0.06,
        consistency_deg=0.04,
    )
    return CameraCalibration(**(fields | changes))


def test_a_written_calibration_reads_back_the_same(tmp_path):
    path = tmp_path / "sub" / "calibration.json"
    write_calibration(path, calibration())
    assert read_calibration(path, "cell1") == calibration()
    assert not list(path.parent.glob("*.tmp"))


def test_a_version_1_file_loads_with_its_flat_mount_as_the_pose_and_is_written_back_as_version_2(tmp_path):
    old = json.loads(V1_FILE.read_text())
    loaded = read_calibration(V1_FILE, "cell1")
    assert loaded is not None and loaded.version == CALIBRATION_VERSION == 2
    assert loaded.mount == Pose(xyz=old["mount_xyz"], rpy=old["mount_rpy"])
    rest = {name: value for name, value in old.items() if name not in ("version", "mount_xyz", "mount_rpy")}
    assert json.loads(loaded.model_dump_json(include=set(rest))) == rest  # the rest as it was, methods and all
    path = tmp_path / "calibration.json"
    write_calibration(path, loaded)
    written = json.loads(path.read_text())
    assert written["version"] == 2 and "mount_xyz" not in written and read_calibration(path, "cell1") == loaded


def test_no_file_is_no_calibration(tmp_path):
    assert read_calibration(tmp_path / "absent.json", "cell1") is None


@pytest.mark.parametrize(
    "text, reason",
    [
        ("{not json", "not a camera calibration"),
        (json.dumps({"cell": "cell1"}), "not a camera calibration"),
        (calibration(cell="cell7").model_dump_json(), "for cell 'cell7'"),
        (calibration(mount_frame="camera_link").model_dump_json(), "'camera_link' is not a frame"),
        (calibration().model_dump_json().replace("0.07", "NaN"), "not a camera calibration"),
        (calibration().model_dump_json().replace('"version":2', '"version":3'), "not a camera calibration"),
        (json.dumps(json.loads(V1_FILE.read_text()) | {"mount_xyz": None}), "not a camera calibration"),
    ],
)
def test_a_bad_file_is_refused_saying_why(tmp_path, text, reason):
    path = tmp_path / "calibration.json"
    path.write_text(text)
    with pytest.raises(CalibrationRefused, match=reason):
        read_calibration(path, "cell1")


def test_the_mount_in_force_replaces_only_the_mount():
    camera = load_cell_config().camera
    mounted = mounted_camera(camera, calibration())
    assert mounted.mount == calibration().mount and mounted.fx == camera.fx and mounted.width == camera.width
    assert mounted_camera(camera, None) == camera


def test_the_default_path_is_per_cell_under_the_sonrt_home_unless_set(monkeypatch, tmp_path):
    monkeypatch.delenv("SONRT_CALIBRATION", raising=False)
    assert (
        calibration_path("cellA").name == "calibration-cellA.json" and calibration_path("cellA").parent.name == ".sonrt"
    )
    monkeypatch.setenv("SONRT_CALIBRATION", str(tmp_path / "c.json"))
    assert calibration_path("cellA") == tmp_path / "c.json"
