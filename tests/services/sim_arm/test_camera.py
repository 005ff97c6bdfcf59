"""The wrist camera renders what the geometry says: colors where the books are, depth to the millimeter."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from schemas.arm import CameraFrame, CaptureRequest
from schemas.settings import SimSettings
from schemas.sim import SimFault
from services.sim_arm.simulator import Simulator
from sonrt.config import load_cell_config
from sonrt.robot_model import load_arm_model
from sonrt.transforms import rpy_matrix
from tests.services.sim_arm.scripted import ScriptedArm

LAYOUT = ["R", None, "B", "G", None, None]


@pytest.fixture(scope="module")
def sim() -> Simulator:
    sim = Simulator(settings=SimSettings.ideal())
    yield sim
    sim.close()


def _images(frame: CameraFrame) -> tuple[np.ndarray, np.ndarray]:
    h, w = frame.intrinsics.height, frame.intrinsics.width
    rgb = np.frombuffer(frame.rgb, dtype=np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(frame.depth, dtype=np.float32).reshape(h, w)
    return rgb, depth


def _camera_pose(sim: Simulator, q: list[float]) -> pin.SE3:
    """From the joint state and the nominal hand-eye transform, as perception computes it."""
    arm = load_arm_model()
    data = arm.model.createData()
    pin.framesForwardKinematics(arm.model, data, np.array(q))
    cam = sim.cell.camera
    return data.oMf[arm.hand_frame_id] * pin.SE3(rpy_matrix(cam.mount.rpy), np.array(cam.mount.xyz))


def _project(frame: CameraFrame, camera: pin.SE3, point: np.ndarray) -> tuple[int, int, float]:
    p = camera.actInv(point)
    k = frame.intrinsics
    return int(round(k.fx * p[0] / p[2] + k.cx)), int(round(k.fy * p[1] / p[2] + k.cy)), float(p[2])


def _spine_center(sim: Simulator, slot: int) -> np.ndarray:
    """The middle of the front face of a book standing in `slot`."""
    x, y, z = sim.cell.shelf.slot_floor(slot)
    thickness, depth, height = sim.cell.books[0].size
    return np.array([x - depth / 2, y, z + height / 2])


def _nearest_class(sim: Simulator, color: np.ndarray) -> str:
    """The class whose color has the same dominant channel pattern (shading scales colors, not hues)."""

    def direction(rgb) -> np.ndarray:
        rgb = np.asarray(rgb[:3], dtype=float)
        return rgb / (np.linalg.norm(rgb) + 1e-9)

    return max(sim.cell.classes, key=lambda c: float(direction(color) @ direction(sim.cell.classes[c].rgba)))


def _capture_row(sim: Simulator, row: int) -> CameraFrame:
    sim.reset(layout=LAYOUT)
    ScriptedArm(sim).joint_move(np.array(sim.cell.poses.views[row]))
    return sim.capture(CaptureRequest(depth=True))


@pytest.mark.parametrize("row", [0, 1])
def test_each_book_appears_with_its_color_and_depth_where_the_geometry_says(sim: Simulator, row: int) -> None:
    frame = _capture_row(sim, row)
    rgb, depth = _images(frame)
    camera = _camera_pose(sim, frame.q)
    per_row = sim.cell.shelf.slots_per_row
    for slot in range(row * per_row, (row + 1) * per_row):
        u, v, z = _project(frame, camera, _spine_center(sim, slot))
        assert 0 <= u < frame.intrinsics.width and 0 <= v < frame.intrinsics.height, (slot, u, v)
        patch = rgb[v - 2 : v + 3, u - 2 : u + 3].reshape(-1, 3).astype(float)
        if LAYOUT[slot] is None:
            assert np.all(np.abs(depth[v, u] - z) > 0.05), f"slot {slot} is empty but something is at the book's depth"
            continue
        assert _nearest_class(sim, np.median(patch, axis=0)) == LAYOUT[slot], (slot, np.median(patch, axis=0))
        assert depth[v, u] == pytest.approx(z, abs=0.005), slot


def test_capture_carries_intrinsics_joint_state_and_sim_time(sim: Simulator) -> None:
    frame = _capture_row(sim, 0)
    cam = sim.cell.camera
    assert (frame.intrinsics.width, frame.intrinsics.height, frame.intrinsics.fx, frame.intrinsics.cx) == (
        cam.width,
        cam.height,
        cam.fx,
        cam.cx,
    )
    assert frame.q == pytest.approx(sim.arm_state().q)
    assert frame.sim_time == sim.sim_time
    assert (frame.frame_period_s, frame.exposure_s) == (
        sim.settings.camera_frame_period_s,
        sim.settings.camera_exposure_s,
    )
    before = sim.sim_time
    assert sim.capture(CaptureRequest(depth=False)).depth is None
    # a capture waits for the stream's next frame, the arm holding: that time passes in the simulator
    assert sim.sim_time - before == pytest.approx(sim.settings.camera_frame_period_s, abs=sim.settings.timestep)
    assert sim.arm_state().q == pytest.approx(frame.q, abs=1e-3)  # holding (the servos still settle a little)


def _red_centroid(rgb: np.ndarray) -> np.ndarray:
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    mask = (r > 100) & (r > 2 * g) & (r > 2 * b)
    assert mask.sum() > 200
    return np.argwhere(mask).mean(axis=0)[::-1]  # (u, v)


def test_camera_mount_fault_moves_the_rendered_camera_not_the_nominal_one(sim: Simulator) -> None:
    frame = _capture_row(sim, 0)
    nominal = _red_centroid(_images(frame)[0])
    _u, _v, distance = _project(frame, _camera_pose(sim, frame.q), _spine_center(sim, 0))
    # 2 cm along the hand's y axis, which is the optical x axis (image right): the scene shifts left.
    sim.inject_fault(SimFault(camera_mount_offset_xyz=(0.0, 0.02, 0.0)))
    try:
        shifted = _red_centroid(_images(_capture_row(sim, 0))[0])
    finally:
        sim.inject_fault(SimFault(camera_mount_offset_xyz=(0.0, 0.0, 0.0)))
    assert shifted[0] - nominal[0] == pytest.approx(-sim.cell.camera.fx * 0.02 / distance, rel=0.2)
    assert sim.cell.camera.mount == load_cell_config().camera.mount  # what perception reads


def test_depth_noise_and_holes_are_applied_when_configured() -> None:
    noisy = Simulator(settings=SimSettings.ideal(depth_noise=0.002, depth_hole_fraction=0.05, noise_seed=1))
    clean = Simulator(settings=SimSettings.ideal())
    try:
        frames = []
        for s in (noisy, clean):
            s.reset(layout=LAYOUT)
            ScriptedArm(s).joint_move(np.array(s.cell.poses.views[0]))
            frames.append(_images(s.capture(CaptureRequest()))[1])
        d_noisy, d_clean = frames
        valid = (d_noisy > 0) & (d_clean > 0)
        holes = np.mean((d_noisy == 0) & (d_clean > 0))
        assert 0.02 < holes < 0.10
        error = (d_noisy - d_clean)[valid]
        assert 0.0005 < np.std(error) < 0.005
    finally:
        noisy.close()
        clean.close()


def test_truth_reports_the_real_camera_mount_with_its_fault_and_where_the_board_is(sim: Simulator) -> None:
    cam = sim.cell.camera
    assert sim.truth().camera_mount.xyz == pytest.approx(cam.mount.xyz)
    sim.inject_fault(SimFault(camera_mount_offset_xyz=(0.01, -0.02, 0.005), camera_mount_offset_rpy=(0.0, 0.03, 0.0)))
    try:
        truth = sim.truth()
        model_camera = sim.model.cam_pos[sim.model.camera("wrist_camera").id].copy()
    finally:
        sim.inject_fault(SimFault(camera_mount_offset_xyz=(0.0, 0.0, 0.0), camera_mount_offset_rpy=(0.0, 0.0, 0.0)))
    assert truth.camera_mount.xyz == pytest.approx(np.add(cam.mount.xyz, (0.01, -0.02, 0.005)))
    assert rpy_matrix(truth.camera_mount.rpy) == pytest.approx(rpy_matrix((0.0, 0.03, 0.0)) @ rpy_matrix(cam.mount.rpy))
    assert model_camera == pytest.approx(truth.camera_mount.xyz)  # the rendered camera is the real one
    board = sim.cell.calibration_board
    assert truth.calibration_board.xyz == pytest.approx(
        np.subtract(board.xyz, (board.size[0] / 2, -board.size[1] / 2, 0.0))
    )


def test_an_intrinsics_fault_shifts_and_scales_the_image_as_a_miscalibrated_camera_would(sim: Simulator) -> None:
    frame = _capture_row(sim, 0)
    nominal = _red_centroid(_images(frame)[0])
    sim.inject_fault(SimFault(camera_principal_offset_px=(4.0, -3.0)))
    try:
        shifted = _red_centroid(_images(_capture_row(sim, 0))[0])
        assert sim.faults().camera_principal_offset_px == (4.0, -3.0)
    finally:
        sim.inject_fault(SimFault(camera_principal_offset_px=(0.0, 0.0)))
    assert shifted - nominal == pytest.approx([4.0, -3.0], abs=0.3)
    sim.inject_fault(SimFault(camera_focal_scale=1.05))
    try:
        scaled = _red_centroid(_images(_capture_row(sim, 0))[0])
    finally:
        sim.inject_fault(SimFault(camera_focal_scale=1.0))
    center = np.array([sim.cell.camera.cx, sim.cell.camera.cy])
    assert scaled - center == pytest.approx(1.05 * (nominal - center), abs=1.0)  # the blob's edge pixels
