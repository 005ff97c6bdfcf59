"""The calibration board's geometry: one board object and one placement for the sim, motion and perception."""

import numpy as np
import pytest

from sonrt import charuco
from sonrt.config import load_cell_config


@pytest.fixture(scope="module")
def board():
    return load_cell_config().calibration_board


def test_the_board_frame_sits_at_the_first_corner_with_the_center_half_a_board_away(board):
    width, height = board.size
    center, origin = charuco.board_center(board), charuco.board_origin(board)
    assert np.allclose(origin.act(np.array([width / 2, height / 2, 0.0])), center.translation)
    assert np.allclose(origin.rotation, center.rotation)


def test_the_plate_stretches_the_printed_image_to_the_squares_true_size(board):
    image = charuco.board_image(board)
    half_x, half_y, half_z = charuco.plate_half_size(board)
    nx, ny = board.squares
    metres_per_pixel = 2 * half_x / image.shape[1]
    assert metres_per_pixel == pytest.approx(2 * half_y / image.shape[0])
    assert nx * charuco.TEXTURE_PX_PER_SQUARE * metres_per_pixel == pytest.approx(nx * board.square_length, rel=1e-9)
    assert half_z == pytest.approx(board.thickness / 2)


def test_the_plate_is_behind_the_printed_face(board):
    face, plate = charuco.board_center(board), charuco.plate_center(board)
    assert np.allclose(face.actInv(plate.translation), [0.0, 0.0, board.thickness / 2])  # +z is into the board


def test_a_board_config_rejects_markers_as_big_as_their_squares(board):
    with pytest.raises(ValueError, match="marker_length"):
        type(board).model_validate(board.model_dump() | {"marker_length": board.square_length})
    with pytest.raises(ValueError, match="DICT"):
        type(board).model_validate(board.model_dump() | {"dictionary": "DICT_9X9_50"})
