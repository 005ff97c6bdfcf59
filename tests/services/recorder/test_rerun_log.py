"""The logging functions on real messages (a rendered scan), read back with rerun's own RRD reader."""

from __future__ import annotations

import numpy as np
import pytest
import rerun as rr

from schemas.perception import ShelfState
from services.recorder import rerun_log as paths
from services.recorder.rerun_log import (
    describe_event,
    log_arm_states,
    log_camera_frame,
    log_detections,
    log_executed_path,
    log_job_event,
    log_masks,
    log_planned_trajectory,
    log_robot_poses,
    log_scene,
    log_shelf_state,
)
from services.recorder.robot_meshes import RobotMeshes
from sonrt.camera import CameraPose
from tests.services.recorder.conftest import job_events, read_recording


@pytest.fixture(scope="module")
def robot():
    return RobotMeshes()


@pytest.fixture
def write(tmp_path):
    """write(fn) -> Recording: run fn(rec) on a fresh file recording, finish the file, read it back."""

    def run(fn):
        path = tmp_path / "test.rrd"
        rec = rr.RecordingStream("sonrt-test", recording_id="test")
        rec.save(path)
        fn(rec)
        rec.flush()
        rec.disconnect()
        return read_recording(path)

    return run


def test_the_scene_holds_every_robot_geometry_and_the_shelf(write, cell, robot):
    recording = write(lambda rec: log_scene(rec, cell, robot))
    for link in robot.links:
        entity = recording.entities[f"{paths.ROBOT}/{link.name}"]
        assert entity.static
        assert ("Asset3D:blob" if link.mesh else "Boxes3D:half_sizes") in entity.components
    assert sum(link.mesh is not None for link in robot.links) == 9  # link0..link7 and the hand
    slots = recording.entities[paths.SHELF_SLOTS]
    assert slots.columns["Boxes3D:labels"][0] == [f"slot {k}" for k in range(cell.shelf.num_slots)]
    structure = recording.entities[paths.SHELF_STRUCTURE]
    assert len(structure.columns["Boxes3D:centers"][0]) == len(cell.shelf.boxes())


def test_camera_frames_carry_image_depth_pinhole_and_the_fk_pose(write, cell, scanned):
    camera_pose = CameraPose(cell.camera)

    def log(rec):
        for frame in scanned.frames:
            log_camera_frame(rec, frame, camera_pose.base_from_camera(frame.q))

    recording = write(log)
    n = len(scanned.frames)
    assert n == 2
    for entity in (paths.RGB, paths.DEPTH, paths.IMAGE, paths.CAMERA):
        assert recording.rows(entity) == n, entity
    pinhole = recording.entities[paths.IMAGE].columns["Pinhole:resolution"][0]
    assert pinhole == [[cell.camera.width, cell.camera.height]]
    translations = recording.entities[paths.CAMERA].columns["Transform3D:translation"]
    for frame, logged in zip(scanned.frames, translations):
        expected = camera_pose.base_from_camera(frame.q).translation
        np.testing.assert_allclose(logged[0], expected, atol=1e-6)
    assert translations[0] != translations[1]  # two view poses, two camera positions


def test_detections_are_points_on_the_image_and_in_the_base_frame(write, cell, scanned):
    def log(rec):
        for detections in scanned.detections:
            log_detections(rec, detections, cell)

    recording = write(log)
    points_3d = recording.entities[paths.DETECTIONS_3D].columns["Points3D:positions"]
    labels = recording.entities[paths.DETECTIONS_2D].columns["Points2D:labels"]
    for detections, logged, names in zip(scanned.detections, points_3d, labels):
        np.testing.assert_allclose(logged, [d.position_base for d in detections.detections], atol=1e-6)
        assert [n.split()[0] for n in names] == [d.cls for d in detections.detections]
    seen = {d.cls for ds in scanned.detections for d in ds.detections}
    assert seen == {"B", "G", "R"}  # the layout's three books


def test_masks_become_a_segmentation_layer_with_a_box_per_segment(write, cell, scanned):
    def log(rec):
        for masks in scanned.masks:
            log_masks(rec, masks, cell)

    recording = write(log)
    assert recording.rows(paths.SEGMENTATION) == len(scanned.masks)
    boxes = recording.entities[paths.SEGMENT_BOXES].columns
    for detections, labels, centers, half_sizes in zip(
        scanned.detections, boxes["Boxes2D:labels"], boxes["Boxes2D:centers"], boxes["Boxes2D:half_sizes"]
    ):
        for d in detections.detections:  # every detection's centroid lies in a box of its class
            inside = [
                cls
                for cls, (cx, cy), (hw, hh) in zip(labels, centers, half_sizes)
                if abs(d.pixel[0] - cx) <= hw and abs(d.pixel[1] - cy) <= hh
            ]
            assert inside == [d.cls]


def test_arm_states_are_plotted_one_row_each_and_the_robot_posed_at_given_instants(write, robot, scanned):
    states = scanned.states[:50]
    posed = states[::10]

    def log(rec):
        log_arm_states(rec, states)
        log_robot_poses(rec, [s.sim_time for s in posed], [robot.link_poses(s.q, s.gripper_width) for s in posed])

    recording = write(log)
    assert recording.rows(paths.JOINT_PLOT) == recording.rows(paths.GRIPPER_PLOT) == 50
    assert recording.entities[paths.JOINT_PLOT].columns["Scalars:scalars"][-1] == pytest.approx(states[-1].q)
    assert recording.entities[paths.GRIPPER_PLOT].columns["Scalars:scalars"][0] == [states[0].gripper_width]
    hand = recording.entities[f"{paths.ROBOT}/panda_hand_0"].columns["Transform3D:translation"]
    expected = [dict(robot.link_poses(s.q, s.gripper_width))["panda_hand_0"].translation for s in posed]
    np.testing.assert_allclose([t[0] for t in hand], expected, atol=1e-6)
    for link in robot.links:
        assert recording.rows(f"{paths.ROBOT}/{link.name}") == 5


def test_the_fingers_follow_the_gripper_width(robot):
    q = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
    poses = {name: pose for name, pose in robot.link_poses(q, 0.06)}
    gap = np.linalg.norm(poses["panda_leftfinger_0"].translation - poses["panda_rightfinger_0"].translation)
    closed = {name: pose for name, pose in robot.link_poses(q, 0.0)}
    closed_gap = np.linalg.norm(closed["panda_leftfinger_0"].translation - closed["panda_rightfinger_0"].translation)
    assert gap - closed_gap == pytest.approx(0.06, abs=1e-9)


def test_planned_and_executed_hand_paths_are_line_strips(write, robot, scanned):
    trajectory = scanned.trajectories[0]
    planned = [robot.tool_position(s.q) for s in trajectory.samples]
    executed = [robot.tool_position(s.q) for s in scanned.states[::5]]

    def log(rec):
        log_planned_trajectory(rec, trajectory, planned, 0.0)
        log_executed_path(rec, executed, 1.0)

    recording = write(log)
    (strip,) = recording.entities[paths.PLANNED_PATH].columns["LineStrips3D:strips"][0]
    assert len(strip) == len(trajectory.samples)
    np.testing.assert_allclose(strip[-1], planned[-1], atol=1e-6)
    (done,) = recording.entities[paths.EXECUTED_PATH].columns["LineStrips3D:strips"][0]
    assert len(done) == len(executed)


def test_perceived_shelf_is_a_box_per_occupied_slot(write, cell, scanned):
    shelf = scanned.shelf
    assert shelf.ok and shelf.slots == ["G", "B", None, "R", None, None]

    def log(rec):
        log_shelf_state(rec, shelf, cell, 2.0)
        log_shelf_state(rec, ShelfState(slots=[None] * 6, rows_scanned=[], ok=False), cell, 3.0)

    recording = write(log)
    perceived = recording.entities[paths.SHELF_PERCEIVED]
    assert perceived.columns["Boxes3D:labels"][0] == ["G", "B", "R"]
    assert perceived.rows == 2 and perceived.columns["Boxes3D:centers"][1] == []
    text = recording.entities[paths.JOB_LOG].columns["TextLog:text"]
    assert text[0] == ["perceived shelf: G B _ R _ _ (rows scanned: 0, 1)"]


def test_job_events_are_log_lines_and_move_counts(write):
    events = job_events("abc", ["queued", "scanning", "planning", "failed"])
    recording = write(lambda rec: [log_job_event(rec, e, float(i)) for i, e in enumerate(events)])
    log = recording.entities[paths.JOB_LOG]
    assert log.columns["TextLog:text"] == [[describe_event(e)] for e in events]
    assert log.columns["TextLog:level"][-1] == ["ERROR"]
    assert describe_event(events[0]) == "queued -> scanning [running]: queued done"
    assert recording.rows(paths.MOVES_PLOT) == 3


def test_a_board_view_logs_its_corners_the_cameras_axes_and_where_it_puts_the_board(write, cell):
    from schemas.calibration import BoardObservation
    from schemas.common import Pose
    from services.recorder.rerun_log import log_board_observation
    from sonrt.transforms import pose

    seen = BoardObservation(
        frame_id=7,
        sim_time=2.5,
        q=[0.0] * 7,
        corner_ids=[0, 1, 6],
        corners_px=[(100.0, 120.0), (140.0, 121.0), (101.0, 160.0)],
        markers=3,
        camera_from_board=Pose(xyz=(0.0, 0.0, 0.4), rpy=(0.0, 0.0, 0.0)),
        reprojection_px=0.05,
    )
    unseen = seen.model_copy(
        update={
            "frame_id": 8,
            "corner_ids": [],
            "corners_px": [],
            "camera_from_board": None,
            "reprojection_px": None,
            "problem": "no corner",
        }
    )
    camera = pose((0.3, 0.4, 0.45), (np.pi, 0.0, 0.0))
    recording = write(
        lambda rec: (log_board_observation(rec, seen, camera), log_board_observation(rec, unseen, camera))
    )
    assert recording.entities[paths.BOARD_CORNERS].columns["Points2D:labels"][0] == ["0", "1", "6"]
    assert recording.rows(paths.BOARD_CORNERS) == 2
    assert recording.rows(paths.CALIBRATION_BOARD) == 1  # only the view that fixed the board's pose
    board = recording.entities[paths.CALIBRATION_BOARD].columns["Transform3D:translation"][0]
    assert np.allclose(board, camera.act(np.array([0.0, 0.0, 0.4])), atol=1e-6)
    assert (
        recording.entities[f"{paths.CALIBRATION_VIEWS}/7"].static
        and recording.entities[f"{paths.CALIBRATION_VIEWS}/8"].static
    )
    texts = [t[0] for t in recording.entities[paths.JOB_LOG].columns["TextLog:text"]]
    assert "board view (frame 7): 3 corners, 0.05 px" in texts and "board view (frame 8): 0 corners: no corner" in texts


def test_the_scene_holds_the_calibration_board(write, cell, robot):
    recording = write(lambda rec: log_scene(rec, cell, robot))
    board = recording.entities[paths.CALIBRATION]
    assert board.static and board.columns["Boxes3D:labels"][0] == ["calibration board"]
