"""The cell's ChArUco calibration board: one OpenCV board object and one placement, for the simulator
(which prints it as a texture), motion (which aims views at it and avoids its plate) and perception
(which detects it)."""

from __future__ import annotations

import functools

import cv2
import numpy as np
import pinocchio as pin

from schemas.config import CalibrationBoardConfig
from sonrt.transforms import pose

TEXTURE_PX_PER_SQUARE = 100  # printing resolution of the simulator's texture


@functools.lru_cache(maxsize=4)
def charuco_board(config: CalibrationBoardConfig) -> cv2.aruco.CharucoBoard:
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, config.dictionary))
    return cv2.aruco.CharucoBoard(config.squares, config.square_length, config.marker_length, dictionary)


def board_center(config: CalibrationBoardConfig) -> pin.SE3:
    """The board frame's axes at the center of its face, in the base frame (nominal: from the config)."""
    return pose(config.xyz, config.rpy)


def board_origin(config: CalibrationBoardConfig) -> pin.SE3:
    """The board frame itself (OpenCV's: origin at the chessboard's first corner), in the base frame."""
    width, height = config.size
    return board_center(config) * pin.SE3(np.eye(3), np.array([-width / 2, -height / 2, 0.0]))


def _margin_px(config: CalibrationBoardConfig, px_per_square: int) -> int:
    return int(round(config.margin / config.square_length * px_per_square))


def board_image(config: CalibrationBoardConfig, px_per_square: int = TEXTURE_PX_PER_SQUARE) -> np.ndarray:
    """The printed board (uint8 gray, rows along the board's y), its white margin included."""
    board = charuco_board(config)
    margin = _margin_px(config, px_per_square)
    nx, ny = config.squares
    size = (nx * px_per_square + 2 * margin, ny * px_per_square + 2 * margin)
    return board.generateImage(size, marginSize=margin, borderBits=1)


def plate_half_size(
    config: CalibrationBoardConfig, px_per_square: int = TEXTURE_PX_PER_SQUARE
) -> tuple[float, float, float]:
    """Half extents of the plate the board is printed on, along the board's x, y and z. The margin is
    the printed one (whole pixels of `board_image`): the image stretched over the plate then prints the
    squares at their exact size (a margin rounded otherwise scaled them by 0.1%, and PnP put the board
    0.5 mm too far)."""
    width, height = config.size
    margin = _margin_px(config, px_per_square) / px_per_square * config.square_length
    return (width / 2 + margin, height / 2 + margin, config.thickness / 2)


def plate_center(config: CalibrationBoardConfig) -> pin.SE3:
    """The plate's center, behind the printed face (board +z is into the board), with the board's axes."""
    return board_center(config) * pin.SE3(np.eye(3), np.array([0.0, 0.0, config.thickness / 2]))
