import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.perception.geometry import back_project, project, robust_depth
from sonrt.camera import CameraPose
from sonrt.robot_model import Q_MAX, Q_MIN, load_arm_model
from sonrt.transforms import transform_points


@pytest.fixture(scope="module")
def arm():
    return load_arm_model()


@settings(max_examples=200, deadline=None)
@given(
    u=st.floats(0, 639),
    v=st.floats(0, 479),
    z=st.floats(0.1, 3.0),
)
def test_back_projection_and_projection_are_inverse(intrinsics, u, v, z):
    point = back_project(u, v, z, intrinsics)
    assert point[2] == pytest.approx(z)
    assert project(point, intrinsics) == pytest.approx([u, v], abs=1e-9)


def test_back_projection_of_the_principal_point_is_on_the_optical_axis(intrinsics):
    assert back_project(intrinsics.cx, intrinsics.cy, 0.7, intrinsics) == pytest.approx([0, 0, 0.7])
    # one focal length to the right at depth z is z to the right
    assert back_project(intrinsics.cx + intrinsics.fx, intrinsics.cy, 0.5, intrinsics) == pytest.approx([0.5, 0, 0.5])


def test_back_projection_is_vectorized(intrinsics):
    us, vs, zs = np.array([10.0, 320.0]), np.array([20.0, 240.0]), np.array([0.5, 1.0])
    points = back_project(us, vs, zs, intrinsics)
    assert points.shape == (2, 3)
    assert points[1] == pytest.approx([0, 0, 1.0])


def test_robust_depth_ignores_holes_and_out_of_range_values():
    values = np.full(100, 0.5, np.float32)
    values[:30] = 0.0  # holes
    values[30:35] = 9.0  # beyond the sensor range
    values[35:40] = 0.45  # a few pixels of the edge in front
    depth, valid_share = robust_depth(values, 0.1, 3.0)
    assert depth == pytest.approx(0.5)
    assert valid_share == pytest.approx(0.65)


def test_robust_depth_of_only_holes_is_none():
    assert robust_depth(np.zeros(50, np.float32), 0.1, 3.0) == (None, 0.0)


def test_round_trip_base_point_to_pixel_and_back_at_random_joint_states(arm, cell, intrinsics):
    """A point seen by a synthetic pinhole at its true depth back-projects onto itself in the base frame."""
    rng = np.random.default_rng(7)
    camera_pose = CameraPose(cell.camera, arm)
    for _ in range(50):
        q = rng.uniform(Q_MIN, Q_MAX)
        base_from_camera = camera_pose.base_from_camera(q)
        point_cam = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.15, 0.15), rng.uniform(0.3, 1.5)])
        point_base = transform_points(base_from_camera, point_cam)
        pixel = project(transform_points(base_from_camera.inverse(), point_base), intrinsics)
        depth = transform_points(base_from_camera.inverse(), point_base)[2]
        recovered = transform_points(base_from_camera, back_project(*pixel, depth, intrinsics))
        assert recovered == pytest.approx(point_base, abs=1e-9)
