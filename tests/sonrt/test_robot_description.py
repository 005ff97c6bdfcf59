"""The check of an arm's served model against its cell config's robot (sonrt/robot_description.py), with
franky-sim's FR3 URDF (what libfranka's getRobotModel gives from it) and the packaged Panda's."""

from __future__ import annotations

import pytest
from franky_sim.urdf import FR3_URDF

from sonrt.robot_description import model_mismatch, simulated_model
from sonrt.robot_model import panda_files


def test_an_fr3s_own_model_is_an_fr3_and_not_a_panda():
    assert model_mismatch(FR3_URDF, "fr3") is None
    assert "joint 4 turns from -3.0770 to -0.1169 rad, the Panda's" in str(model_mismatch(FR3_URDF, "panda"))


def test_the_pandas_model_is_a_panda_and_not_an_fr3():
    panda = panda_files().urdf.read_text()
    assert model_mismatch(panda, "panda") is None
    assert "joint 2" in str(model_mismatch(panda, "fr3"))  # the FR3 turns further


@pytest.mark.parametrize("robot", ["panda", "fr3"])
def test_the_simulators_model_is_the_robot_it_simulates(robot):
    assert model_mismatch(simulated_model(robot), robot) is None


def test_a_model_of_other_kinematics_is_refused():
    longer = FR3_URDF.replace('xyz="0 0 0.107"', 'xyz="0 0 0.117"')  # the flange 1 cm further out
    assert longer != FR3_URDF
    assert "other kinematics" in str(model_mismatch(longer, "fr3"))


@pytest.mark.parametrize("urdf", ["", "not xml", '<robot name="empty"/>', FR3_URDF.replace("joint7", "joint9")])
def test_what_is_not_a_franka_arms_urdf_is_refused_with_the_reason(urdf):
    assert "not a 7-joint Franka arm's URDF" in str(model_mismatch(urdf, "fr3"))
