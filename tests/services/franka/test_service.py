"""The driver's start: it drives the cell's robot only where that robot is an FR3."""

import pytest

from services.franka import service


def test_a_cell_whose_robot_is_a_panda_is_refused_at_start_naming_the_libfranka_it_needs(monkeypatch):
    monkeypatch.delenv("SONRT_CELL_CONFIG", raising=False)  # the packaged cell.yaml: robot: panda
    with pytest.raises(ValueError, match=r"robot: panda.*FR3 only.*libfranka below 0.10"):
        service.setup(node=None)  # refused before the node is touched


def test_a_robot_that_gives_no_model_is_a_connection_error_in_libfrankas_words():
    """franky-control reads the model in a process of its own; with no robot there, its error is the reason."""
    from services.franka.description import ModelUnread, read_robot_model

    with pytest.raises(
        ModelUnread, match=r"cannot read the robot's model at 127\.0\.0\.251: .*Connection to FCI refused"
    ):
        read_robot_model("127.0.0.251")  # nothing listens on this loopback address
