"""A synthetic RGB-D view of the shelf for unit tests of the pure perception functions.

The camera looks straight into the shelf (optical z = base +x, image right = base -y, image down =
base -z), so every book spine is a fronto-parallel rectangle at constant depth: images are exact
and cheap, and the expected answers follow from the cell config alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import pytest

from schemas.arm import CameraIntrinsics
from services.perception.geometry import project
from services.perception.segmentation import load_color_dictionary
from sonrt.config import load_cell_config
from sonrt.transforms import transform_points

GREY = (128, 128, 128)
RGB = {"R": (216, 25, 25), "G": (25, 178, 38), "B": (25, 51, 216), "unknown": (200, 200, 60)}  # unknown: yellow


def front_view(camera_x: float, camera_z: float, camera_y: float = 0.0) -> pin.SE3:
    axes = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # columns: camera x, y, z in base
    return pin.SE3(axes, np.array([camera_x, camera_y, camera_z]))


@dataclass
class SyntheticView:
    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    pose: pin.SE3


@pytest.fixture(scope="session")
def cell():
    return load_cell_config()


@pytest.fixture(scope="session")
def colors():
    return load_color_dictionary()


@pytest.fixture(scope="session")
def intrinsics(cell):
    c = cell.camera
    return CameraIntrinsics(width=c.width, height=c.height, fx=c.fx, fy=c.fy, cx=c.cx, cy=c.cy)


@pytest.fixture
def render_front(cell, intrinsics):
    """render_front(books={slot: cls, ...}, row=0, offsets={slot: dy}) -> SyntheticView of that row.
    A key past the last slot is an extra book, placed at extra_at[key] = (slot, dy)."""

    def render(
        books: dict[int, str],
        row: int = 0,
        offsets: dict[int, float] | None = None,
        extra_at: dict[int, tuple[int, float]] | None = None,
    ) -> SyntheticView:
        shelf = cell.shelf
        board = shelf.row_board_z[row]
        pose = front_view(camera_x=0.0, camera_z=board + shelf.inner_height / 2)
        k = intrinsics
        rgb = np.full((k.height, k.width, 3), GREY, np.uint8)
        depth = np.full((k.height, k.width), shelf.front_x + shelf.inner_depth - pose.translation[0], np.float32)
        camera_from_base = pose.inverse()
        for slot, cls in books.items():
            thickness, book_depth, height = cell.books[0].size
            at, dy = (extra_at or {}).get(slot, (slot, (offsets or {}).get(slot, 0.0)))
            x, y, z = cell.shelf.slot_floor(at)
            y += dy
            front_x = x - book_depth / 2
            corners = np.array([[front_x, y + s * thickness / 2, z + h] for s in (-1, 1) for h in (0.0, height)])
            pixels = project(transform_points(camera_from_base, corners), k)
            u0, v0 = np.round(pixels.min(axis=0)).astype(int)
            u1, v1 = np.round(pixels.max(axis=0)).astype(int)
            rgb[v0:v1, u0:u1] = RGB[cls]
            depth[v0:v1, u0:u1] = front_x - pose.translation[0]
        return SyntheticView(rgb=rgb, depth=depth, intrinsics=k, pose=pose)

    return render
