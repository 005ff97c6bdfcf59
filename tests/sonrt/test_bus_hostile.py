"""Every service's inputs on the bus fuzzed on a real cell (the one the end-to-end tests share) while it
sorts: random bytes, wrong types, missing and extra fields, NaN and infinities, huge and deeply nested
arrays, 10 MB messages, msgpack junk and joint values outside the Panda's limits, to every queryable and
every subscriber of every service. Each query gets an error reply naming the problem (never `internal`;
an in-schema trajectory outside the joint limits gets the arm's own refusal, docs/arm-contract.md), the
sort in progress ends right, every service is alive and serves valid requests afterwards, its memory
stays bounded, and no trajectory on its way to the arm holds a value outside the limits."""

from __future__ import annotations

import contextlib
import json
import random
import threading
from concurrent.futures import ThreadPoolExecutor

import msgpack
import numpy as np
import psutil
import pytest
import zenoh

from schemas.access import RIGHTS
from schemas.arm import (
    ArmModelQuery,
    ArmState,
    CameraFrame,
    CameraInfoQuery,
    CaptureRequest,
    ExecuteReply,
    GripperGrasp,
    GripperMove,
    JointTrajectory,
)
from schemas.calibration import (
    BoardObservation,
    BoardRequest,
    CalibrationChanged,
    CalibrationQuery,
    CalibrationSolveRequest,
    CalibrationViewsRequest,
)
from schemas.common import ErrorReply, StopRequest
from schemas.endpoints import QUERIES, TOPICS
from schemas.executive import JobEvent, SortRequest
from schemas.fleet import JobRef, JobsQuery, RecordingRequest, StatusQuery
from schemas.keys import Keys
from schemas.motion import MotionPlanReply, MotionRequest
from schemas.perception import Detections, RowFrameRequest, ScanRequest, SegmentationMasks, ShelfQuery, ShelfState
from schemas.sim import LayoutReply, SimDisturb, SimFault, SimReset, SimTruth, SimTruthRequest
from schemas.sorter import PlanReply, PlanRequest
from sonrt.bus import decode, request
from sonrt.robot_model import Q_MAX, Q_MIN
from sonrt_tools.client import job_events
from tests.figures import FIGURES

pytestmark = pytest.mark.e2e
HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
OUTSIDE = [4.0, 2.5, -4.0, 1.0, 4.0, -1.0, 4.0]  # every joint past its limit
HARD_CASE = ["G", "B", None, "R", None, None]
TARGET = ["R", "G", "B", None, None, None]
REPLY_TIMEOUT_S = 120.0  # a query can wait behind the job's own (motion runs one primitive at a time)
RSS_GROWTH_MB = (
    80.0  # a second round over the first (13-40 MB seen); sim_arm keeping its nine 10 MB payloads would exceed it
)
JSON_ENCODING = "application/json"

# What each queryable takes, with a valid example where its fields are worth spoiling one by one.
QUERYABLES = {
    "sorter_plan": (PlanRequest, {"current": HARD_CASE, "target": TARGET}),
    "arm_execute": (JointTrajectory, {"samples": [{"t": 0.0, "q": HOME}, {"t": 1.0, "q": HOME}]}),
    "arm_stop": (StopRequest, {"reason": "fuzz"}),
    "arm_model": (ArmModelQuery, None),
    "gripper_move": (GripperMove, {"width": 0.04, "speed": 0.1}),
    "gripper_grasp": (GripperGrasp, {"width": 0.03}),
    "camera_capture": (CaptureRequest, {"depth": True}),
    "camera_info": (CameraInfoQuery, None),
    "sim_reset": (SimReset, {"seed": 1}),
    "sim_truth": (SimTruthRequest, None),
    "sim_disturb": (SimDisturb, {"action": "move", "src": 0, "dst": 2}),
    "sim_fault": (SimFault, {"camera_mount_offset_xyz": [0.01, 0.0, 0.0]}),
    "perception_scan": (ScanRequest, {"rows": [0]}),
    "perception_shelf": (ShelfQuery, None),
    "perception_board": (BoardRequest, None),
    "perception_calibration_solve": (CalibrationSolveRequest, None),
    "motion_plan": (MotionRequest, {"primitive": "joints", "q_goal": HOME}),
    "motion_execute": (MotionRequest, {"primitive": "joints", "q_goal": HOME}),
    "motion_stop": (StopRequest, {"reason": "fuzz"}),
    "motion_calibration_views": (CalibrationViewsRequest, {"count": 8}),
    "perception_frame": (RowFrameRequest, {"row": 0}),
    "executive_status": (StatusQuery, None),
    "executive_sort": (SortRequest, {"target": TARGET}),
    "executive_jobs": (JobsQuery, {"limit": 10}),
    "executive_cancel": (JobRef, {"job_id": "nosuchjob"}),
    "calibration_in_force": (CalibrationQuery, None),
    "recorder_recording": (RecordingRequest, {"job_id": "nosuchjob", "offset": 0, "max_bytes": 100}),
}
SUBSCRIPTIONS = {
    "arm_state": (ArmState, {"q": HOME, "dq": [0.0] * 7, "gripper_width": 0.08, "sim_time": 1.0}),
    "calibration_changes": (CalibrationChanged, None),
    "executive_events": (JobEvent, None),
    "camera_frames": (CameraFrame, None),
    "perception_detections": (Detections, None),
    "perception_masks": (SegmentationMasks, None),
    "perception_board_observations": (BoardObservation, None),
    "motion_trajectories": (JointTrajectory, {"samples": [{"t": 0.0, "q": HOME}, {"t": 1.0, "q": HOME}]}),
}


def test_every_served_and_subscribed_key_is_fuzzed():
    assert {k for r in RIGHTS.values() for k in r.serves} == set(QUERYABLES)
    assert {k for r in RIGHTS.values() for k in r.subscribes} == set(SUBSCRIPTIONS)
    assert all(model is QUERIES[name].request for name, (model, _) in QUERYABLES.items())
    assert all(model is TOPICS[name].message for name, (model, _) in SUBSCRIPTIONS.items())


def _spoiled(example: dict) -> list[tuple[str, bytes]]:
    """The example with each number in turn NaN, infinite or huge, with an extra field, and each field
    in turn missing or of the wrong type."""
    out: list[tuple[str, bytes]] = [("extra field", json.dumps({**example, "unexpected": 1}).encode())]

    def leaves(value, path=()):
        if isinstance(value, dict):
            for k, v in value.items():
                yield from leaves(v, (*path, k))
        elif isinstance(value, list):
            for i, v in enumerate(value[:2]):
                yield from leaves(v, (*path, i))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            yield path

    def replaced(path, new):
        copy = json.loads(json.dumps(example))
        target = copy
        for step in path[:-1]:
            target = target[step]
        target[path[-1]] = new
        return json.dumps(copy).encode()  # allow_nan: the NaN and Infinity tokens a hostile sender writes

    for path in leaves(example):
        for label, new in (
            ("NaN", float("nan")),
            ("Infinity", float("inf")),
            ("-Infinity", float("-inf")),
            ("1e308", 1e308),
        ):
            out.append((f"{'.'.join(map(str, path))} = {label}", replaced(path, new)))
    for field in example:
        out.append((f"{field} missing", json.dumps({k: v for k, v in example.items() if k != field}).encode()))
        out.append((f"{field} a string", json.dumps({**example, field: "not this"}).encode()))
    return out


def hostile_payloads(rng: random.Random, example: dict | None) -> list[tuple[str, bytes, str]]:
    generic = [
        ("random bytes", rng.randbytes(1024)),
        ("not UTF-8", b"\xc3\x28\xff\xfe"),
        ("a number", b"5"),
        ("a string", b'"text"'),
        ("a list", b"[1, 2, 3]"),
        ("null", b"null"),
        ("true", b"true"),
        ("unexpected field only", b'{"unexpected": 1}'),
        ("a million-element array", ("[" + "0," * 999_999 + "0]").encode()),
        ("nested 100000 deep", b"[" * 100_000 + b"]" * 100_000),
        ("10 MB", b'{"x": "' + b"a" * 10_000_000 + b'"}'),
        ("NaN alone", b"NaN"),
    ]
    payloads = [(label, data, JSON_ENCODING) for label, data in generic]
    payloads += [
        ("msgpack junk", rng.randbytes(512), "application/msgpack"),
        ("msgpack wrong type", msgpack.packb([1, 2, 3]), "application/msgpack"),
        ("msgpack NaN", msgpack.packb({"q": [float("nan")] * 7}), "application/msgpack"),
        ("msgpack nested", b"\x91" * 100_000 + b"\xc0", "application/msgpack"),
    ]
    if example is not None:
        payloads += [(label, data, JSON_ENCODING) for label, data in _spoiled(example)]
    return payloads


def _invalid(model, data: bytes, encoding: str) -> bool:
    try:
        decode(data, encoding, model)
    except ValueError:
        return True
    return False


def _outside_the_limits(name: str, example: dict | None) -> list[tuple[str, bytes, str]]:
    """Schema-valid requests with every joint past its limit: the service must refuse them itself."""
    if name == "arm_execute":
        body = {"samples": [{"t": 0.0, "q": OUTSIDE}, {"t": 1.0, "q": OUTSIDE}]}
    elif name in ("motion_plan", "motion_execute"):
        body = {"primitive": "joints", "q_goal": OUTSIDE}
    else:
        return []
    return [("joints outside the limits", json.dumps(body).encode(), JSON_ENCODING)]


def _rss_mb(pid: int) -> float:
    return psutil.Process(pid).memory_info().rss / 2**20


@pytest.fixture(scope="module")
def cell(whole_cell):
    """The whole cell the end-to-end tests share (tests/cell.py), reset; the harness's StartedCell of it."""
    whole_cell.reset_cell()
    return whole_cell.started


def _error_kind(reply: zenoh.Reply | None, key: str, keys: Keys) -> str | None:
    """The kind of an error reply; "no reply" for none; for the arm's execute, its documented refusal
    (docs/arm-contract.md: `ok: false` with the reason, the arm unmoved); None for any other answer."""
    if reply is None:
        return "no reply"
    if reply.err is not None:
        return decode(reply.err.payload.to_bytes(), str(reply.err.encoding), ErrorReply).kind
    if key == keys.arm_execute:
        answer = decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding), ExecuteReply)
        if not answer.ok and answer.error and "outside its limits" in answer.error:
            return "arm refused (ok: false)"
    return None


def fuzz_round(session: zenoh.Session, keys: Keys, rng: random.Random) -> tuple[list[tuple[str, str, str | None]], int]:
    """Every hostile payload to every queryable (concurrently, a thread per key) and every subscribed key;
    (key, payload, error kind) per query, and how many samples were published."""
    answers: list[tuple[str, str, str | None]] = []
    lock = threading.Lock()

    def ask(key: str, label: str, data: bytes, encoding: str) -> None:
        replies = list(session.get(key, payload=data, encoding=zenoh.Encoding(encoding), timeout=REPLY_TIMEOUT_S))
        with lock:
            answers.append((key, label, _error_kind(replies[0] if replies else None, key, keys)))

    published = 0
    with ThreadPoolExecutor(max_workers=len(QUERYABLES)) as pool:
        for name, (model, example) in QUERYABLES.items():
            payloads = [
                p for p in hostile_payloads(rng, example) if _invalid(model, p[1], p[2])
            ]  # a valid one is a real request
            for label, data, encoding in payloads + _outside_the_limits(name, example):
                pool.submit(ask, getattr(keys, name), label, data, encoding)
        for name, (model, example) in SUBSCRIPTIONS.items():
            for _label, data, encoding in hostile_payloads(rng, example):
                if _invalid(model, data, encoding):
                    session.put(getattr(keys, name), data, encoding=zenoh.Encoding(encoding))
                    published += 1
    return answers, published


def _sort(cell, session, keys: Keys, during=lambda: None) -> dict:
    """A sort of HARD_CASE into TARGET over the REST API, `during()` run while it goes on; its record."""
    request(session, keys.sim_reset, SimReset(layout=HARD_CASE), LayoutReply, 30)
    with cell.api_client() as api:
        job_id = api.post("/sort", json={"target": TARGET}).json()["job_id"]
        during()
        list(job_events(api, job_id, read_timeout_s=300))  # until the job ends
        return api.get(f"/jobs/{job_id}").json()


def test_hostile_payloads_on_every_key_while_a_sort_runs(cell):
    keys: Keys = cell.keys
    session = cell.session()
    rng = random.Random(20261216)
    trajectories: list[JointTrajectory] = []

    def on_trajectory(sample: zenoh.Sample) -> None:
        # what motion sent the arm (the fuzz's own puts on this key are invalid and dropped here)
        with contextlib.suppress(ValueError):
            trajectories.append(decode(sample.payload.to_bytes(), str(sample.encoding), JointTrajectory))

    pids = {name: cell.service_pid(name) for name in cell.services}
    watcher = session.declare_subscriber(keys.motion_trajectories, on_trajectory)
    rounds: list[tuple[list, int]] = []
    try:
        # an undisturbed sort first: the memory a service takes for its work (renderer, recordings) is not the fuzz's
        assert _sort(cell, session, keys)["state"] == "succeeded"
        rss = [{name: _rss_mb(pid) for name, pid in pids.items()}]
        record = _sort(cell, session, keys, during=lambda: rounds.append(fuzz_round(session, keys, rng)))
        rss.append({name: _rss_mb(pid) for name, pid in pids.items()})
        rounds.append(fuzz_round(session, keys, rng))  # again, the cell idle: a leak would grow once more
        rss.append({name: _rss_mb(pid) for name, pid in pids.items()})
    finally:
        watcher.undeclare()

    try:
        # every hostile query: an error reply naming the problem, none a crash of the handler
        answers = [a for round_answers, _ in rounds for a in round_answers]
        bad = [(k, label, kind) for k, label, kind in answers if kind in (None, "no reply", "internal")]
        assert bad == [], bad
        assert record["state"] == "succeeded", record["error"]
        assert request(session, keys.sim_truth, SimTruthRequest(), SimTruth).layout == TARGET
        # every service alive, and serving valid requests
        with cell.api_client() as api:
            health = api.get("/health").json()
        assert health["ok"] is True, health
        assert (
            request(session, keys.sorter_plan, PlanRequest(current=HARD_CASE, target=TARGET), PlanReply).num_moves == 3
        )
        assert request(session, keys.motion_plan, MotionRequest(primitive="home"), MotionPlanReply, 60).steps
        assert request(session, keys.perception_shelf, ShelfQuery(), ShelfState, 30).slots == TARGET
        # memory bounded: what the first round took is not taken again by the second
        first = {name: rss[1][name] - rss[0][name] for name in pids}
        second = {name: rss[2][name] - rss[1][name] for name in pids}
        assert max(second.values()) < RSS_GROWTH_MB, (first, second)
        # and the arm was only ever sent trajectories inside its limits
        assert trajectories
        q = np.array([s.q for t in trajectories for s in t.samples])
        assert np.all(q >= Q_MIN - 1e-6) and np.all(q <= Q_MAX + 1e-6)
    finally:
        session.close()
    kinds = sorted({kind for _, _, kind in answers})
    heaviest = max(first, key=first.get)
    FIGURES["bus fuzzing"] = (
        f"2 rounds of {len(rounds[0][0])} hostile queries to {len(QUERYABLES)} queryables (error replies: {', '.join(kinds)}) and "
        f"{rounds[0][1]} hostile samples to {len(SUBSCRIPTIONS)} subscribed keys, the first during a sort that succeeded; RSS growth "
        f"round 1 at most {first[heaviest]:.0f} MB ({heaviest}), round 2 at most {max(second.values()):.0f} MB; "
        f"{len(trajectories)} trajectories to the arm, all in limits"
    )
