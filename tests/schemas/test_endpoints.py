"""The endpoint table (schemas/endpoints.py): every entry well formed, the keys and rights derived from it,
docs/endpoints.md current, and the typed helpers checked by mypy."""

from pathlib import Path

import pytest
from mypy import api as mypy_api

from schemas import endpoints
from schemas.access import RIGHTS, keys_of
from schemas.endpoints import ENDPOINTS, QUERIES, TOPICS, endpoints_table
from schemas.errors import ERROR_KINDS
from schemas.interface import Role
from schemas.keys import Keys

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "endpoints.md"


def test_the_endpoint_table_in_the_docs_is_current():
    text = DOC.read_text()
    start = text.index("-->\n", text.index("<!-- endpoints:")) + 4
    end = text.index("<!-- /endpoints -->")
    assert text[start:end].strip() == endpoints_table(), "run `sonrt endpoints` and paste it into docs/endpoints.md"


def test_every_key_is_named_by_its_role_and_is_unique():
    keys = [endpoint.template for endpoint in ENDPOINTS.values()]
    assert len(set(keys)) == len(keys)
    for query in QUERIES.values():
        if not query.scope:
            assert query.key("c1").startswith(f"sonrt/c1/{query.server}/"), query.name
    for topic in TOPICS.values():
        assert topic.key("c1").startswith(f"sonrt/c1/{topic.publisher}/"), topic.name
    assert Keys("c1").arm_execute == "sonrt/c1/arm/execute"
    assert Keys("c1").camera_capture == "sonrt/c1/camera/capture"
    assert Keys("c1").sim_truth == "sonrt/c1/sim/truth"
    assert Keys("c1").alive("camera") == "sonrt/c1/camera/alive"


def test_an_unknown_endpoint_name_is_an_error_not_a_key():
    with pytest.raises(AttributeError, match="no endpoint 'arm_exec'"):
        _ = Keys("c1").arm_exec


def test_every_error_kind_of_the_table_is_in_the_error_table():
    for query in QUERIES.values():
        assert set(query.error_kinds) <= set(ERROR_KINDS), query.name


def test_the_names_in_the_table_are_its_attributes():
    for name, endpoint in ENDPOINTS.items():
        assert getattr(endpoints, name) is endpoint and endpoint.name == name


def test_rights_follow_the_table():
    """Only motion moves the arm; no robot role touches the simulator; the roles' rights cover the table."""
    keys = Keys("c1")
    moving = [role for role, rights in RIGHTS.items() if "arm_execute" in rights.asks]
    assert moving == [Role.MOTION]
    assert RIGHTS[Role.ARM].serves == ("arm_execute", "arm_stop", "arm_model", "gripper_move", "gripper_grasp")
    assert "camera_frames" in RIGHTS[Role.CAMERA].publishes and "camera_capture" in RIGHTS[Role.PERCEPTION].asks
    for role, rights in RIGHTS.items():
        touched = {*rights.asks, *rights.subscribes}
        assert not touched & {"sim_reset", "sim_truth", "sim_disturb", "sim_fault"}, role
    assert keys_of(keys, ("arm_state", "sorter_plan")) == ["sonrt/c1/arm/state", "sonrt/c1/sorter/plan"]
    served = {name for rights in RIGHTS.values() for name in (*rights.serves, *rights.publishes)}
    assert served == {name for name, q in QUERIES.items() if not q.scope} | set(TOPICS)


def _mypy(tmp_path: Path, body: str) -> tuple[str, int]:
    snippet = tmp_path / "snippet.py"
    snippet.write_text(
        "from schemas import endpoints\n"
        "from schemas.arm import GripperMove, JointTrajectory, TrajectorySample\n"
        "from sonrt.bus import ServiceNode\n\n"
        "def use(node: ServiceNode) -> None:\n" + "".join(f"    {line}\n" for line in body.splitlines())
    )
    stdout, _stderr, status = mypy_api.run(
        [str(snippet), "--no-incremental", "--follow-imports=silent", "--config-file", str(ROOT / "pyproject.toml")]
    )
    return stdout, status


def test_mypy_refuses_a_request_of_the_wrong_model(tmp_path):
    """The endpoint fixes the request's model (invariant), so mypy finds no model that fits both: it says
    it cannot infer the request type of `ask`, on the line of the call."""
    stdout, status = _mypy(tmp_path, "node.ask(endpoints.arm_execute, GripperMove(width=0.04))")
    assert status == 1 and 'snippet.py:6: error: Cannot infer value of type parameter "Req" of "ask"' in stdout, stdout
    stdout, status = _mypy(tmp_path, "node.ask(endpoints.gripper_move, GripperMove(width=0.04))")
    assert status == 0, stdout


def test_mypy_knows_the_reply_model_and_accepts_the_right_request(tmp_path):
    stdout, status = _mypy(
        tmp_path,
        "reply = node.ask(endpoints.gripper_move, GripperMove(width=0.04))\n"
        "width: float = reply.width\n"
        "node.serve(endpoints.arm_execute, lambda trajectory: None)\n",
    )
    assert status == 0, stdout
    stdout, status = _mypy(tmp_path, "holding: str = node.ask(endpoints.gripper_move, GripperMove(width=0.04)).holding")
    assert status == 1 and "bool" in stdout, stdout
