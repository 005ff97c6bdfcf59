"""The recorder on the bus: it only listens (and asks perception for its latest shelf state), so no other
service depends on it or on rerun.

Subscribes to the executive's job events, arm state, camera frames, perception's detections, masks and
calibration board observations, and motion's trajectories (camera poses with the calibration in force); writes `$SONRT_RECORDINGS_DIR/<cell>/<job_id>.rrd` per job and, with
`SONRT_RERUN_CONNECT=<viewer url>` (e.g. rerun+http://localhost:9876/proxy), streams to a viewer too.

It serves each closed recording on `Keys.recorder_recording` in chunks, so the executive's REST API (on
another host, perhaps) hands it out without a shared folder. Shared across a fleet: one recorder (or each
member of a pool) records every cell of its share of the fleet file, each with its own cell config.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from schemas import endpoints
from schemas.config import CellConfig
from schemas.executive import JobEvent
from schemas.fleet import RecordingChunk, RecordingRequest
from schemas.keys import Keys
from schemas.perception import ShelfQuery, ShelfState
from schemas.settings import RecorderSettings
from services.recorder.recorder import CellRecorder
from sonrt.bus import RequestFailed, ServiceError
from sonrt.calibration import MountFollower
from sonrt.fleet import in_a_fleet, load_fleet
from sonrt.recordings import cell_recordings, in_progress, recording_path
from sonrt.robot_description import ArmModelCheck, ArmModelRefused
from sonrt.shared import serve_stats, served_configs

SCANNING_PHASES = frozenset({"scanning", "verifying_place"})  # the executive's phases that capture frames
EXPIRE_PERIOD_S = 0.5  # how often an ended job's lingering recording is checked for closing


def read_chunk(directory, request: RecordingRequest) -> RecordingChunk:
    """Bytes of a closed recording in `directory`; `not_found` or `in_progress` otherwise."""
    path = recording_path(request.job_id, directory)
    if not path.is_file():
        if in_progress(path).is_file():
            raise ServiceError(
                "in_progress",
                f"job {request.job_id}'s recording is still being written (it closes a linger time after the job's last event)",
            )
        raise ServiceError("not_found", f"no recording of job {request.job_id}")
    with open(path, "rb") as file:
        total = file.seek(0, 2)
        file.seek(min(request.offset, total))
        data = file.read(request.max_bytes)
    return RecordingChunk(job_id=request.job_id, offset=min(request.offset, total), total_bytes=total, data=data)


def record_cell(
    node, keys: Keys, cell: CellConfig, settings: RecorderSettings
) -> tuple[CellRecorder, ThreadPoolExecutor]:
    """Subscribe one cell's messages into its own CellRecorder; and the thread that asks its shelf."""
    recorder = CellRecorder(cell, cell_recordings(keys.cell), settings)
    mount = MountFollower(
        node, cell.camera, recorder.set_camera, keys=keys, from_file=not in_a_fleet()
    )  # camera poses with the mount in force
    recorder.set_camera(mount.camera)
    # The perceived shelf is a query, not a stream: ask when a phase that scans has ended (the scan
    # reply, and so perception's update, came before that event), off the recording thread.
    shelf_queries = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"recorder:shelf:{keys.cell}")
    last_shelf: dict[str, ShelfState] = {}  # per job: log a shelf state only when it changed

    def query_shelf(job_id: str) -> None:
        try:
            shelf = node.ask(endpoints.perception_shelf, ShelfQuery(), cell=keys.cell)
        except RequestFailed as exc:
            node.log.warning("%s: no shelf state from perception: %s", keys.cell, exc)
            return
        if last_shelf.get(job_id) != shelf:
            last_shelf.clear()
            last_shelf[job_id] = shelf
            node.post(lambda: recorder.on_shelf_state(shelf))  # in order with the frames and events

    model_check = ArmModelCheck(node, keys.cell, cell.robot)

    def check_arm_model() -> None:
        problem: str | None = None
        try:
            model_check.verify()
        except ArmModelRefused as exc:
            if exc.unavailable:  # asked again with the next job
                node.log.warning("%s", exc)
                return
            problem = str(exc)
        node.post(lambda: recorder.on_arm_model(problem))

    def on_event(event: JobEvent) -> None:
        if recorder.active_job != event.job_id:  # a job begins: is the arm still the config's robot?
            shelf_queries.submit(check_arm_model)
        recorder.on_event(event)
        if event.kind == "transition" and event.from_phase in SCANNING_PHASES:
            shelf_queries.submit(query_shelf, event.job_id)

    # Ordered: Zenoh's threads only queue the samples, one thread decodes and records them in arrival
    # order (decoding a 2 MB frame on Zenoh's thread held up its receive path, and samples were lost).
    node.subscribe(endpoints.executive_events, on_event, ordered=True, keys=keys)
    node.subscribe(endpoints.arm_state, recorder.on_arm_state, ordered=True, keys=keys)
    node.subscribe(endpoints.camera_frames, recorder.on_camera_frame, ordered=True, keys=keys)
    node.subscribe(endpoints.perception_detections, recorder.on_detections, ordered=True, keys=keys)
    node.subscribe(endpoints.perception_masks, recorder.on_masks, ordered=True, keys=keys)
    node.subscribe(endpoints.perception_board_observations, recorder.on_board_observation, ordered=True, keys=keys)
    node.subscribe(endpoints.motion_trajectories, recorder.on_trajectory, ordered=True, keys=keys)
    return recorder, shelf_queries


def setup(node) -> Callable[[], None]:
    fleet, settings = load_fleet(cell=node.keys.cell), RecorderSettings()
    cells = {cell: record_cell(node, Keys(cell), config, settings) for cell, config in served_configs(fleet).items()}
    recorders = {cell: recorder for cell, (recorder, _) in cells.items()}
    node.serve_shared(
        endpoints.recorder_recording,
        {
            cell: (lambda request, directory=recorder.directory: read_chunk(directory, request))
            for cell, recorder in recorders.items()
        },
        fleet.ids,
    )
    node.cells = tuple(recorders)
    serve_stats(node)
    stop = threading.Event()

    def close_lingering_recordings() -> None:
        while not stop.wait(EXPIRE_PERIOD_S):
            for recorder in recorders.values():
                recorder.expire()

    threading.Thread(target=close_lingering_recordings, name="recorder:expire", daemon=True).start()
    for cell, recorder in recorders.items():
        node.log.info("recording cell %s's jobs to %s", cell, recorder.directory.resolve())

    def cleanup() -> None:
        stop.set()
        for recorder, shelf_queries in cells.values():
            shelf_queries.shutdown(wait=True, cancel_futures=True)
            node.post(recorder.close)  # after what is queued; the node drains its ordered thread as it closes

    return cleanup
