"""The calibration file: written atomically, read back, and refused (with the reason) when it is corrupt,
for another cell, names a frame the robot lacks or holds values that are not numbers."""

import json

import pytest

from schemas.calibration import CameraCalibration
from sonrt.calibration import CalibrationRefused, calibration_path, mounted_camera, read_calibration, write_calibration
from sonrt.config import load_cell_config


def calibration(**changes) -> CameraCalibration:
    fields = dict(
        cell="cell1",
        created_at=1.0,
        mount_frame="panda_hand",
        mount_xyz=(0.07, 0.0, 0.04),
        mount_rpy=(0.0, 0.0, 1.6),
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
        (calibration().model_dump_json().replace('"version":1', '"version":2'), "not a camera calibration"),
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
    assert mounted.mount_xyz == (0.07, 0.0, 0.04) and mounted.fx == camera.fx and mounted.width == camera.width
    assert mounted_camera(camera, None) == camera


def test_the_default_path_is_per_cell_under_the_sonrt_home_unless_set(monkeypatch, tmp_path):
    monkeypatch.delenv("SONRT_CALIBRATION", raising=False)
    assert (
        calibration_path("cellA").name == "calibration-cellA.json" and calibration_path("cellA").parent.name == ".sonrt"
    )
    monkeypatch.setenv("SONRT_CALIBRATION", str(tmp_path / "c.json"))
    assert calibration_path("cellA") == tmp_path / "c.json"
