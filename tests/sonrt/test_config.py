"""The cell config: the packaged default validates, and bad configs are refused with a reason."""

import pytest
import yaml
from pydantic import ValidationError

from sonrt.config import DEFAULT_CELL_CONFIG, cell_id, cell_keys, load_cell_config


def test_default_config_describes_a_two_row_six_slot_shelf():
    cell = load_cell_config()
    assert cell.shelf.num_slots == 6 and len(cell.default_target) == 6
    floors = [cell.shelf.slot_floor(k) for k in range(6)]
    assert floors[0][1] > floors[1][1] > floors[2][1]  # left to right seen from the robot: +y to -y
    assert floors[0][2] > floors[3][2]  # slot 0 is on the top row
    assert abs(floors[0][1] - floors[1][1] - 0.15) < 1e-9  # 15 cm pitch


def _flat_mount(config: dict) -> None:
    """The camera mount as cell.yaml had it before calibration format 2."""
    mount = config["camera"].pop("mount")
    config["camera"].update(mount_xyz=mount["xyz"], mount_rpy=mount["rpy"])


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda c: c["shelf"].update(row_board_z=[0.4]), "row_board_z has 1 entries for 2 rows"),
        (lambda c: c["books"].append({"id": "book_x", "cls": "X"}), "not one of"),
        (lambda c: c.update(default_target=["R"]), "default_target has 1 slots"),
        (
            lambda c: c.update(default_target=["R", "G", "Y", None, None, None]),
            "default_target\\[2\\] = 'Y' is not a known class",
        ),
        (lambda c: c["classes"].update({"*": c["classes"]["R"]}), "'\\*' is not an item class"),
        (lambda c: c["shelf"].update(colour="red"), "Extra inputs are not permitted"),
        (_flat_mount, "camera.mount_xyz and camera.mount_rpy are now camera.mount"),
    ],
)
def test_invalid_configs_are_refused(tmp_path, edit, words):
    data = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text())
    edit(data)
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError, match=words):
        load_cell_config(path)


def test_the_cell_id_comes_from_the_environment(monkeypatch):
    monkeypatch.setenv("SONRT_CELL", "cell7")
    assert cell_id() == "cell7" and cell_keys().arm_state == "sonrt/cell7/arm/state"


def test_view_poses_are_one_per_row_or_none(tmp_path):
    data = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text())
    data["poses"]["views"] = data["poses"]["views"][:1]
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError, match="1 view poses for 2 rows"):
        load_cell_config(path)
    del data["poses"]["views"]  # motion derives them
    path.write_text(yaml.safe_dump(data))
    assert load_cell_config(path).poses.views is None


@pytest.mark.parametrize("robot, home_q6, refused", [("panda", 0.3, False), ("fr3", 0.3, True), ("fr3", 1.571, False)])
def test_a_pose_outside_the_robots_joint_ranges_is_refused_naming_it(tmp_path, robot, home_q6, refused):
    data = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text())
    data["robot"] = robot
    data["poses"]["home"][5] = home_q6  # an FR3's joint 6 starts at 0.5445 rad, a Panda's at -0.0175
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    if refused:
        with pytest.raises(ValueError, match=r"poses.home: joint 6 at 0.3000 rad is outside the FR3's range"):
            load_cell_config(path)
    else:
        assert load_cell_config(path).robot == robot


def test_the_robot_is_panda_or_fr3(tmp_path):
    data = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text()) | {"robot": "ur5"}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError, match="'panda' or 'fr3'"):
        load_cell_config(path)


@pytest.mark.parametrize(
    "robot, drivers, words",
    [
        ("fr3", {"arm": "franka", "camera": "sim_arm"}, "sim_arm is the arm and the camera of one simulated world"),
        ("panda", {"arm": "franka", "camera": "realsense"}, "franka drives an FR3"),
    ],
)
def test_drivers_are_sim_arm_for_both_or_a_driver_for_each_that_fits_the_robot(tmp_path, robot, drivers, words):
    data = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text()) | {"robot": robot, "drivers": drivers}
    path = tmp_path / "cell.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ValidationError, match=words):
        load_cell_config(path)
