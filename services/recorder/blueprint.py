"""The viewer layout saved with every recording: 3D scene | camera with overlays over depth | log over plots."""

from __future__ import annotations

import rerun.blueprint as rrb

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
