"""`sonrt calibration-board OUT.png`: the cell config's ChArUco board to print at its size."""

import argparse
import io

import cv2
import numpy as np
from PIL import Image

from sonrt.charuco import charuco_board
from sonrt.config import load_cell_config
from sonrt_tools.commands.calibrate import run_calibration_board


def test_the_board_is_written_at_the_printers_dpi_and_every_corner_is_found_in_it(tmp_path):
    out = tmp_path / "board.png"
    said = io.StringIO()
    assert run_calibration_board(argparse.Namespace(out=str(out), dpi=200), out=said) == 0
    board = load_cell_config().calibration_board
    assert "7 x 5 squares of 35.05 mm" in said.getvalue() and "square_length" in said.getvalue()
    with Image.open(out) as printed:
        assert np.allclose(printed.info["dpi"], (200, 200), atol=0.01)
        gray = np.asarray(printed.convert("L"))
    px_per_square = 276  # 35 mm at 200 dpi
    margin = round(board.margin / board.square_length * px_per_square)
    assert gray.shape == (5 * px_per_square + 2 * margin, 7 * px_per_square + 2 * margin)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(charuco_board(board)).detectBoard(gray)
    assert ids is not None and len(ids) == (7 - 1) * (5 - 1)  # every inner corner of the chessboard


def test_a_cell_without_a_board_is_told_so(tmp_path, monkeypatch):
    config = tmp_path / "cell.yaml"
    text = load_cell_config().model_copy(update={"calibration_board": None}).model_dump_json()
    config.write_text(text)  # JSON is YAML
    monkeypatch.setenv("SONRT_CELL_CONFIG", str(config))
    err = io.StringIO()
    assert run_calibration_board(argparse.Namespace(out=str(tmp_path / "b.png"), dpi=300), err=err) == 2
    assert "no calibration_board" in err.getvalue()
