"""The blueprint saved with a recording, read back from the file: every view, its kind and its origin."""

from __future__ import annotations

import rerun as rr
from rerun.chunk import RrdReader

from services.recorder import rerun_log as paths
from services.recorder.blueprint import cell_blueprint


def saved_views(path) -> set[tuple[str, str, str]]:
    reader = RrdReader(path)
    (blueprint,) = reader.blueprints()
    views = set()
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            (kind,), (name,), (origin,) = (
                batch.column(f"ViewBlueprint:{field}").to_pylist()[0]
                for field in ("class_identifier", "display_name", "space_origin")
            )
            views.add((kind, name, origin))
    return views


def test_the_recording_carries_the_layout_of_3d_camera_depth_log_and_plots(tmp_path):
    path = tmp_path / "job.rrd"
    rec = rr.RecordingStream("sonrt-test", recording_id="job")
    rec.save(path, default_blueprint=cell_blueprint())
    rec.log(paths.JOB_LOG, rr.TextLog("started"))
    rec.disconnect()
    assert saved_views(path) == {
        ("3D", "Cell", paths.WORLD),
        ("2D", "Camera", paths.IMAGE),
        ("2D", "Depth", paths.IMAGE),
        ("TextLog", "Job", paths.JOB_LOG),
        ("TimeSeries", "Joint positions [rad]", paths.JOINT_PLOT),
        ("TimeSeries", "Gripper width [m]", paths.GRIPPER_PLOT),
        ("TimeSeries", "Moves", paths.MOVES_PLOT),
    }
