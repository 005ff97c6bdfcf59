"""The recorder on the bus: it only listens (and asks perception for its latest shelf state), so no other
service depends on it or on rerun.

Subscribes to the executive's job events, arm state, camera frames, perception's detections, masks and
calibration board observations, and motion's trajectories (camera poses with the calibration in force); writes `$SONRT_RECORDINGS_DIR/<job_id>.rrd` per job and, with
`SONRT_RERUN_CONNECT=<viewer url>` (e.g. rerun+http://localhost:9876/proxy), streams to a viewer too.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

from schemas.arm import ArmState, CameraFrame, JointTrajectory
from schemas.calibration import BoardObservation
from schemas.executive import JobEvent
from schemas.perception import Detections, SegmentationMasks, ShelfQuery, ShelfState
from schemas.settings import RecorderSettings
from sonrt.recordings import recordings_dir
from services.recorder.recorder import CellRecorder
from sonrt.bus import RequestFailed
from sonrt.calibration import MountFollower
from sonrt.config import load_cell_config

SHELF_QUERY_TIMEOUT_S = 2.0
SCANNING_PHASES = frozenset({"scanning", "verifying_place"})  # the executive's phases that capture frames
EXPIRE_PERIOD_S = 0.5  # how often an ended job's lingering recording is checked for closing


def setup(node) -> Callable[[], None]:
    cell = load_cell_config()
    recorder = CellRecorder(cell, recordings_dir(), RecorderSettings())
    mount = MountFollower(node, cell.camera, recorder.set_camera)  # camera poses with the mount in force
    recorder.set_camera(mount.camera)
    keys = node.keys
    # The perceived shelf is a query, not a stream: ask when a phase that scans has ended (the scan
    # reply, and so perception's update, came before that event), off the recording thread.
    shelf_queries = ThreadPoolExecutor(max_workers=1, thread_name_prefix="recorder:shelf")
    last_shelf: dict[str, ShelfState] = {}  # per job: log a shelf state only when it changed

    def query_shelf(job_id: str) -> None:
        try:
            shelf = node.request(keys.perception_shelf, ShelfQuery(), ShelfState, SHELF_QUERY_TIMEOUT_S)
        except RequestFailed as exc:
            node.log.warning("no shelf state from perception: %s", exc)
            return
        if last_shelf.get(job_id) != shelf:
            last_shelf.clear()
            last_shelf[job_id] = shelf
            node.post(lambda: recorder.on_shelf_state(shelf))  # in order with the frames and events

    def on_event(event: JobEvent) -> None:
        recorder.on_event(event)
        if event.kind == "transition" and event.from_phase in SCANNING_PHASES:
            shelf_queries.submit(query_shelf, event.job_id)

    # Ordered: Zenoh's threads only queue the samples, one thread decodes and records them in arrival
    # order (decoding a 2 MB frame on Zenoh's thread held up its receive path, and samples were lost).
    for key, model, handler in (
        (keys.executive_events, JobEvent, on_event),
        (keys.arm_state, ArmState, recorder.on_arm_state),
        (keys.camera_frames, CameraFrame, recorder.on_camera_frame),
        (keys.perception_detections, Detections, recorder.on_detections),
        (keys.perception_masks, SegmentationMasks, recorder.on_masks),
        (keys.perception_board_observations, BoardObservation, recorder.on_board_observation),
        (keys.motion_trajectories, JointTrajectory, recorder.on_trajectory),
    ):
        node.subscribe(key, model, handler, ordered=True)

    stop = threading.Event()

    def close_lingering_recordings() -> None:
        while not stop.wait(EXPIRE_PERIOD_S):
            recorder.expire()

    threading.Thread(target=close_lingering_recordings, name="recorder:expire", daemon=True).start()
    node.log.info("recording jobs to %s", recorder.directory.resolve())

    def cleanup() -> None:
        stop.set()
        shelf_queries.shutdown(wait=True, cancel_futures=True)
        node.post(recorder.close)  # after what is queued; the node drains its ordered thread as it closes

    return cleanup
