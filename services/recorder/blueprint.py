"""The viewer layout saved with every recording: 3D scene | camera with overlays over depth | log over plots."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings

from services.recorder import rerun_log as paths


def cell_blueprint() -> rrb.Blueprint:
    scene = rrb.Spatial3DView(
        name="Cell",
        origin=paths.WORLD,
        # the depth image would also be drawn as a point cloud in 3D; the 2D depth view shows it
        contents=["+ $origin/**", f"- {paths.DEPTH}"],
    )
    camera = rrb.Spatial2DView(
        name="Camera",
        origin=paths.IMAGE,
        contents=["+ $origin/**", f"- {paths.DEPTH}"],
    )
    depth = rrb.Spatial2DView(name="Depth", origin=paths.IMAGE, contents=[f"+ {paths.DEPTH}"])
    job_log = rrb.TextLogView(name="Job", origin=paths.JOB_LOG)
    plots = rrb.Vertical(
        rrb.TimeSeriesView(name="Joint positions [rad]", origin=paths.JOINT_PLOT),
        rrb.TimeSeriesView(name="Gripper width [m]", origin=paths.GRIPPER_PLOT),
        rrb.TimeSeriesView(name="Moves", origin=paths.MOVES_PLOT),
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            scene,
            rrb.Vertical(camera, depth),
            rrb.Vertical(job_log, plots, row_shares=[1, 2]),
            column_shares=[2, 2, 1.5],
        ),
        collapse_panels=False,
    )


@contextmanager
def default_blueprint(application_id: str) -> Iterator[rerun_bindings.PyMemorySinkStorage]:
    """The cell's blueprint as `set_sinks` takes it, from a blueprint stream that is released afterwards.

    `RecordingStream.set_sinks(default_blueprint=...)` builds the same, but its blueprint stream refers to
    itself through its memory sink and is never dropped: two threads and their buffers for every
    recording. Disconnecting the stream once its storage is taken breaks that cycle."""
    stream = rr.RecordingStream._from_native(
        rerun_bindings.new_blueprint(
            application_id=application_id, make_default=False, make_thread_default=False, default_enabled=True
        )
    )
    try:
        stream.set_time("blueprint", sequence=0)
        cell_blueprint()._log_to_stream(stream)
        yield stream.memory_recording().storage
    finally:
        stream.disconnect()
