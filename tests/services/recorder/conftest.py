"""Real messages for the recorder tests (a rendered scan of the simulated cell) and a reader that
opens a recording with the rerun SDK's own RRD reader."""

from __future__ import annotations

import os
import re
import time
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("RERUN_ANALYTICS", "0")

from rerun.chunk import RrdReader  # noqa: E402
from rerun_bindings import check_for_rrd_footer  # noqa: E402

from schemas.arm import ArmState, CameraFrame, CaptureRequest, JointTrajectory  # noqa: E402
from schemas.executive import JobEvent  # noqa: E402
from schemas.perception import Detections, SegmentationMasks, ShelfState  # noqa: E402
from schemas.settings import SimSettings
from services.motion.trajectory import Limits, joint_motion  # noqa: E402
from services.perception.pipeline import Perception  # noqa: E402
from services.perception.segmentation import load_color_dictionary  # noqa: E402
from services.perception.slots import ShelfTracker  # noqa: E402
from services.recorder import rerun_log as paths  # noqa: E402
from services.sim_arm.simulator import Simulator  # noqa: E402
from sonrt.config import load_cell_config  # noqa: E402

LAYOUT = ["G", "B", None, "R", None, None]


@dataclass
class ScannedJob:
    """What the bus carries while a job scans both rows: trajectories, arm states, frames, detections, masks."""

    trajectories: list[JointTrajectory] = field(default_factory=list)
    states: list[ArmState] = field(default_factory=list)
    frames: list[CameraFrame] = field(default_factory=list)
    detections: list[Detections] = field(default_factory=list)
    masks: list[SegmentationMasks] = field(default_factory=list)
    shelf: ShelfState | None = None


@pytest.fixture(scope="session")
def cell():
    return load_cell_config()


@pytest.fixture(scope="session")
def scanned(cell) -> ScannedJob:
    """Both view poses reached by real ruckig motions in MuJoCo, a real render at each, perception on it."""
    colors = load_color_dictionary()
    perception = Perception(cell, colors)
    tracker = ShelfTracker(cell)
    sim = Simulator(cell, SimSettings.ideal())
    job = ScannedJob()
    try:
        sim.reset(layout=LAYOUT)
        sim.add_step_listener(lambda: job.states.append(sim.arm_state()), 0.01)
        for row, pose in enumerate(cell.poses.views):
            motion = joint_motion([np.array(sim.arm_state().q), np.array(pose)], Limits.official()).to_message()
            job.trajectories.append(motion)
            assert sim.execute(motion).ok
            frame = sim.capture(CaptureRequest(depth=True))
            result, row_scan = perception.process(frame, [row])
            tracker.update(row_scan, frame.frame_id)
            job.frames.append(frame)
            job.detections.append(
                Detections(frame_id=frame.frame_id, sim_time=frame.sim_time, detections=result.detections)
            )
            job.masks.append(
                SegmentationMasks(
                    frame_id=frame.frame_id,
                    sim_time=frame.sim_time,
                    width=frame.intrinsics.width,
                    height=frame.intrinsics.height,
                    classes=list(colors.classes),
                    labels=result.segmentation.label_image().tobytes(),
                )
            )
        job.shelf = tracker.state()
    finally:
        sim.close()
    return job


def job_events(job_id: str, phases: list[str]) -> list[JobEvent]:
    """A job's transitions through `phases` (the first is where it starts), as the executive publishes them."""
    events = []
    for seq, (a, b) in enumerate(zip(phases, phases[1:])):
        state = b if b in ("succeeded", "failed", "cancelled") else "running"
        events.append(
            JobEvent(
                job_id=job_id,
                seq=seq,
                kind="transition",
                from_phase=a,
                to_phase=b,
                state=state,
                reason=f"{a} done",
                time=1.0e9 + seq,
                moves_done=0,
                moves_planned=0,
            )
        )
    return events


@dataclass
class EntityData:
    static: bool = False
    rows: int = 0  # rows on the sim_time timeline
    components: set[str] = field(default_factory=set)
    columns: dict[str, list] = field(default_factory=lambda: defaultdict(list))


@dataclass
class Recording:
    recording_id: str
    blueprints: int
    entities: dict[str, EntityData]

    def rows(self, entity: str) -> int:
        return self.entities[entity].rows if entity in self.entities else 0


TRANSITION_LINE = re.compile(r"^\w+ -> \w+ \[\w+\]: ")


def transition_lines(recording: Recording) -> list[str]:
    """The job log's state machine transitions, in the order they were recorded. Other lines (shelf states,
    trajectories) come from other keys, which Zenoh may deliver in another order than they were sent."""
    texts = [t[0] for t in recording.entities[paths.JOB_LOG].columns["TextLog:text"]]
    return [t for t in texts if TRANSITION_LINE.match(t)]


def read_recording(path: Path) -> Recording:
    """Everything in an .rrd by entity, through rerun's RrdReader: rows on sim_time, components, values."""
    reader = RrdReader(path)
    (store,) = reader.recordings()
    entities: dict[str, EntityData] = defaultdict(EntityData)
    for chunk in reader.stream():
        entity = entities[chunk.entity_path.removeprefix("/")]
        batch = chunk.to_record_batch()
        components = {name for name in batch.schema.names if ":" in name}
        entity.components |= components
        if chunk.is_static:
            entity.static = True
        elif "sim_time" in chunk.timeline_names:
            entity.rows += chunk.num_rows
        for name in components:
            entity.columns[name].extend(batch.column(name).to_pylist())
    return Recording(store.recording_id, len(reader.blueprints()), dict(entities))


def wait_until(condition, what: str, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"{what} within {timeout_s} s"
        time.sleep(0.05)  # polling a file: there is no event to wait on


def finished_recording(path: Path) -> Recording:
    """The recording once it is complete: the recorder closed it and rerun wrote its footer."""
    wait_until(lambda: path.is_file() and check_for_rrd_footer(path), f"{path} was not finished")
    return read_recording(path)
