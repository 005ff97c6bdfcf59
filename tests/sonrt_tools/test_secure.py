"""The bus's credentials and access control: the files `sonrt secure init` writes, and a real router
enforcing them on a whole cell started as `sonrt up --secure` (no stand-ins: the services' own sessions
with their own credentials)."""

from __future__ import annotations

import json
import stat
import threading

import numpy as np
import pytest
import zenoh

from schemas.arm import ArmState, ExecuteReply, JointTrajectory
from schemas.keys import Keys
from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import RequestFailed, open_session, request
from sonrt_tools.client import job_events
from sonrt_tools.harness import started_cell
from sonrt_tools.runner import DRIVERS, ROLES_OF, SERVICES
from sonrt_tools.secure import (
    DICTIONARY,
    FLEET_USER,
    OPERATOR,
    ROUTER_CONFIG,
    access_control,
    client_config,
    init,
    missing_cells,
)
from tests.conftest import free_tcp_endpoint

CELL = "securetest"
TARGET = ["R", "G", "B", None, None, None]


def test_init_writes_owner_only_files_a_user_each_and_keeps_what_exists(tmp_path):
    written = init(tmp_path / "secure", CELL)
    assert {p.name for p in written} == {
        DICTIONARY,
        ROUTER_CONFIG,
        "ca.pem",
        "router.pem",
        "router.key",
        *(f"{u}.json5" for u in (*SERVICES, *DRIVERS, FLEET_USER, OPERATOR)),
    }
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in written)
    users = dict(line.split(":", 1) for line in (tmp_path / "secure" / DICTIONARY).read_text().splitlines())
    assert set(users) == {*SERVICES, *DRIVERS, FLEET_USER, OPERATOR} and len(set(users.values())) == len(users)
    motion = json.loads(client_config(tmp_path / "secure", "motion").read_text())
    assert motion["transport"]["auth"]["usrpwd"] == {"user": "motion", "password": users["motion"]}
    with pytest.raises(FileExistsError, match="--force"):
        init(tmp_path / "secure", CELL)
    init(tmp_path / "secure", CELL, force=True)
    assert dict(line.split(":", 1) for line in (tmp_path / "secure" / DICTIONARY).read_text().splitlines()) != users


def _allowed(acl: dict, user: str, flow: str, message: str, key: str) -> bool:
    """Whether `acl` lets `user` do `message` on `key` in `flow` (a rule's key expression includes it, by
    Zenoh's own matching: a shared service's rules name every cell)."""
    ids = {r for p in acl["policies"] if user in p["subjects"] for r in p["rules"]}
    return any(
        rule["id"] in ids
        and flow in rule["flows"]
        and message in rule["messages"]
        and any(zenoh.KeyExpr(k).includes(zenoh.KeyExpr(key)) for k in rule["key_exprs"])
        for rule in acl["rules"]
    )


def test_the_acl_denies_by_default_and_gives_each_service_only_its_rights():
    keys = Keys(CELL)
    acl = access_control(keys)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    ask = lambda user, key: _allowed(acl, user, "ingress", "query", key)  # noqa: E731
    assert [user for user in SERVICES if ask(user, keys.arm_execute)] == ["motion"]  # only motion moves the arm
    assert [user for user in SERVICES if ask(user, keys.motion_execute)] == ["executive"]
    for sim_key in (keys.sim_truth, keys.sim_reset, keys.sim_fault, keys.sim_disturb):
        assert not any(ask(user, sim_key) for user in SERVICES) and ask(OPERATOR, sim_key)
    assert not _allowed(acl, "perception", "ingress", "put", keys.arm_state)  # nobody speaks for the arm
    assert _allowed(acl, "sim_arm", "ingress", "put", keys.arm_state)
    roles = {role for filled in ROLES_OF.values() for role in filled}
    for name in SERVICES:  # each process speaks for its own roles only (sim_arm: the arm, the camera, the sim)
        own = set(ROLES_OF[name])
        assert all(_allowed(acl, name, "ingress", "liveliness_token", keys.alive(role)) for role in own), name
        assert not any(_allowed(acl, name, "ingress", "liveliness_token", keys.alive(r)) for r in roles - own), name
    assert _allowed(acl, "sim_arm", "ingress", "put", keys.camera_frames)
    # a real camera (the RealSense driver): the camera's keys, and the arm's state to stamp frames with
    assert _allowed(acl, "realsense", "ingress", "declare_queryable", keys.camera_capture)
    assert _allowed(acl, "realsense", "ingress", "declare_subscriber", keys.arm_state)
    assert not _allowed(acl, "realsense", "ingress", "put", keys.arm_state)
    assert _allowed(acl, "sim_arm", "ingress", "declare_queryable", keys.camera_info)
    assert _allowed(acl, "perception", "ingress", "query", keys.camera_capture)
    # a shared service serves every cell; a cell's own services only their cell
    other = Keys("othercell")
    assert _allowed(acl, "sorter", "ingress", "declare_queryable", Keys("*").sorter_plan)
    assert _allowed(acl, "motion", "ingress", "query", other.arm_execute)
    assert not _allowed(acl, "executive", "ingress", "query", other.motion_execute)
    assert not _allowed(acl, "sim_arm", "ingress", "put", other.arm_state)
    assert not _allowed(
        acl, FLEET_USER, "ingress", "query", keys.motion_execute
    )  # the fleet API drives the executives only
    assert _allowed(acl, FLEET_USER, "ingress", "query", other.executive_sort)


def test_a_fleets_access_control_covers_each_of_its_cells(tmp_path):
    init(tmp_path / "fleet", "c1", others=["c2"])
    acl = json.loads((tmp_path / "fleet" / ROUTER_CONFIG).read_text())["access_control"]
    assert _allowed(acl, "sim_arm", "ingress", "put", Keys("c2").arm_state) and _allowed(
        acl, "executive", "ingress", "query", Keys("c2").motion_execute
    )
    assert not _allowed(acl, "sim_arm", "ingress", "put", Keys("c3").arm_state)
    assert missing_cells(tmp_path / "fleet", ["c1", "c2", "c3"]) == ["c3"]


def test_over_tls_a_client_checks_the_routers_certificate_against_the_cells_ca(tmp_path):
    cell_set, other_set = tmp_path / "cell", tmp_path / "other"
    init(cell_set, CELL)
    init(other_set, CELL)
    operator = json.loads(client_config(cell_set, OPERATOR).read_text())
    operator["transport"]["link"]["tls"]["root_ca_certificate"] = str(other_set / "ca.pem")  # right password, wrong CA
    fooled = tmp_path / "fooled.json5"
    fooled.write_text(json.dumps(operator))
    endpoint = free_tcp_endpoint().replace("tcp/", "tls/")
    router = open_session("router", listen=[endpoint], config_file=cell_set / ROUTER_CONFIG)
    try:
        open_session(
            connect=[endpoint.replace("127.0.0.1", "localhost")], config_file=client_config(cell_set, OPERATOR)
        ).close()
        with pytest.raises(ConnectionError):
            open_session(connect=[endpoint], config_file=fooled, timeout_s=2.0)
        with pytest.raises(ConnectionError):  # TLS only: a plain TCP client is not spoken to
            open_session(
                connect=[endpoint.replace("tls/", "tcp/")], config_file=client_config(cell_set, OPERATOR), timeout_s=2.0
            )
    finally:
        router.close()


@pytest.fixture(scope="module")
def secure_cell(tmp_path_factory):
    with started_cell(tmp_path_factory.mktemp("secure"), cell=CELL, secure=True) as started:
        yield started


def test_the_launcher_says_the_bus_is_secure(secure_cell):
    assert "secure: each service its own credentials" in secure_cell.status[0]


def test_without_credentials_nothing_connects(secure_cell):
    with pytest.raises(ConnectionError):
        open_session(connect=[secure_cell.endpoint], timeout_s=2.0)


def test_perceptions_credentials_cannot_move_the_arm_or_read_truth(secure_cell):
    keys = secure_cell.keys
    operator = secure_cell.session()
    perception = open_session(
        connect=[secure_cell.endpoint], config_file=client_config(secure_cell.secure_dir, "perception")
    )
    states: list[ArmState] = []
    arrived = threading.Condition()

    def on_state(sample) -> None:
        with arrived:
            states.append(ArmState.model_validate_json(sample.payload.to_bytes()))
            arrived.notify_all()

    subscriber = operator.declare_subscriber(keys.arm_state, on_state)
    try:
        with arrived:
            assert arrived.wait_for(lambda: states, 10.0), "the operator sees the arm's state"
        q0 = np.array(states[-1].q)
        away = JointTrajectory.model_validate(
            {"samples": [{"t": 0.0, "q": q0.tolist()}, {"t": 1.0, "q": (q0 + 0.3).tolist()}]}
        )
        for key, message, reply in (
            (keys.arm_execute, away, ExecuteReply),
            (keys.sim_truth, SimTruthRequest(), SimTruth),
        ):
            with pytest.raises(RequestFailed) as refused:
                request(perception, key, message, reply, timeout_s=5.0)
            assert refused.value.kind == "timeout"  # the router drops the query: no arm ever sees it
        seen = len(states)
        with arrived:
            assert arrived.wait_for(lambda: len(states) >= seen + 20, 10.0)  # the arm runs on, publishing
        assert np.abs(np.array(states[-1].q) - q0).max() < 1e-3  # and it never moved
    finally:
        subscriber.undeclare()
        perception.close()
        operator.close()


def test_the_whole_cell_sorts_under_the_acl(secure_cell):
    operator = secure_cell.session()
    try:
        layout = request(
            operator, secure_cell.keys.sim_reset, SimReset(layout=["G", "B", None, "R", None, None]), LayoutReply, 30
        ).layout
        with secure_cell.api_client() as api:
            answer = api.post("/sort", json={"target": TARGET})
            assert answer.status_code == 202, answer.text
            job_id = answer.json()["job_id"]
            events = list(job_events(api, job_id, read_timeout_s=300))
            job = api.get(f"/jobs/{job_id}").json()
        assert job["state"] == "succeeded", (job["error"], [e.reason for e in events][-5:])
        assert job["initial_shelf"] == layout
        assert request(operator, secure_cell.keys.sim_truth, SimTruthRequest(), SimTruth).layout == TARGET
    finally:
        operator.close()
