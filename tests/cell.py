"""The cells the end-to-end tests share: started once (`sonrt up` through the one harness), reset between
the tests through the real bus and REST API, and stopped after the last test that needs them.

Two kinds are shared (tests/conftest.py has their fixtures):
- WHOLE: every service with the default settings. The tests of test_e2e, test_console, test_recorder_e2e,
  test_bus_hostile and the perception, motion and sorter service tests run on it.
- ARM_ONLY: sim_arm alone, for the arm contract and sim_arm's service tests: a cell without motion, whose
  tests play the arm's commander themselves (the watchdog test declares and drops motion's token).

A cell whose tests need something no other test may see (a service killed or run apart, a config, a paced
simulator, a corrupt file at start, a fleet) starts its own.

What a reset clears, and checks it cleared (`SharedCell.reset`):
- the executive: no job active (one left running or waiting for help is cancelled and followed to its
  end), cell.yaml's camera mount in force (a calibration a test applied is removed);
- the simulator: no fault in force (every `SimFault` field at its neutral value), the arm home, the gripper
  open and the books in the layout asked for;
- every service of the cell alive on the router, and GET /health ok with no active job.

What it leaves, and no test may assume otherwise: the executive's job history (GET /jobs lists earlier
tests' jobs), its last scan (GET /shelf), perception's last frame of each row, the recorder's recordings.
"""

from __future__ import annotations

import contextlib
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import yaml

from schemas.executive import TERMINAL_STATES, JobRecord
from schemas.sim import FaultReply, LayoutReply, SimFault, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import ServiceNode, request, wait_for_services
from sonrt.config import DEFAULT_CELL_CONFIG, load_cell_config
from sonrt_tools.client import job, job_events
from sonrt_tools.harness import StartedCell, started_cell
from sonrt_tools.runner import filled_roles

TARGET = ["R", "G", "B", None, None, None]
HARD_CASE = ["G", "B", None, "R", None, None]  # the paper's hard case: three moves to TARGET
SHELF = load_cell_config().shelf
WHOLE = "e2ecell"  # the cell id of the shared whole cell
ARM_ONLY = "armcell"  # the cell id of the shared sim_arm
HOME_LAYOUT = HARD_CASE  # what a reset puts on the shelf unless asked otherwise
JOB_TIMEOUT_S = 600.0
# every fault at the value that is no fault (services/sim_arm/truth.py's _Faults defaults)
NO_FAULTS = SimFault(
    slip_next_grasp=False,
    slip_when="transfer",
    camera_mount_offset_xyz=(0.0, 0.0, 0.0),
    camera_mount_offset_rpy=(0.0, 0.0, 0.0),
    camera_principal_offset_px=(0.0, 0.0),
    camera_focal_scale=1.0,
    depth_noise=0.0,
    lose_frames=0,
    noise_burst_frames=0,
    noise_burst_depth=0.05,
)


class Cell:
    """A running cell as the end-to-end tests drive it: REST for the job, sim keys for truth and faults."""

    def __init__(self, api: httpx.Client, node: ServiceNode):
        self.api, self.node, self.keys = api, node, node.keys

    def sim(self, key: str, message, reply):
        return request(self.node.session, key, message, reply, timeout_s=30.0)

    def reset(self, **kwargs) -> list:
        return self.sim(self.keys.sim_reset, SimReset(**kwargs), LayoutReply).layout

    def truth(self) -> list:
        return self.sim(self.keys.sim_truth, SimTruthRequest(), SimTruth).layout

    def start(self, target=TARGET) -> str:
        answer = self.api.post("/sort", json={"target": target})
        assert answer.status_code == 202, answer.text
        return answer.json()["job_id"]

    def follow(self, job_id: str, on_event=None) -> JobRecord:
        """Read the job's SSE stream to its end, or to its asking for a person (no test here plays one: the
        job would wait half an hour, its keep-alives resetting every read timeout), calling `on_event` for
        each event; return the record."""
        for event in job_events(self.api, job_id, read_timeout_s=JOB_TIMEOUT_S):
            if on_event is not None:
                on_event(event)
            if event.kind == "transition" and event.to_phase == "needs_help":
                break
        return job(self.api, job_id)

    def sort(self, target=TARGET, on_event=None) -> JobRecord:
        return self.follow(self.start(target), on_event)


class SharedCell(Cell):
    """A started cell (the harness's StartedCell, `started`) that tests share, and its reset."""

    def __init__(self, started: StartedCell, api: httpx.Client, node: ServiceNode):
        super().__init__(api, node)
        self.started = started
        self.resets = 0

    def reset_cell(self, layout: list | None = None) -> list:
        """Back to the state every test of this cell starts from (the module's docstring says what that
        is); returns the layout on the shelf. Every part is checked, so a reset that did not take fails
        here, not in the test after it."""
        if "executive" in self.started.services:
            self._executive_idle()
        assert self.sim(self.keys.sim_fault, NO_FAULTS, FaultReply) == FaultReply(**NO_FAULTS.model_dump())
        layout = HOME_LAYOUT if layout is None else layout
        assert self.reset(layout=layout) == layout
        assert self.truth() == layout
        roles = filled_roles(self.started.services)
        missing = wait_for_services(self.node.session, self.keys, roles, timeout_s=120)
        assert missing == set(), f"not alive after the reset: {sorted(missing)}"
        if "executive" in self.started.services:
            health = self.api.get("/health").json()
            assert health["ok"] is True and health["active_job"] is None, health
        self.resets += 1
        return layout

    def _executive_idle(self) -> None:
        active = self.api.get("/health").json()["active_job"]
        if active is not None:  # a job a test left running, or waiting for a person
            answer = self.api.post(f"/jobs/{active}/cancel")
            assert answer.status_code in (202, 409), answer.text  # 409: it ended meanwhile
            assert self.follow(active).state in TERMINAL_STATES
        calibration = self.api.get("/calibration")
        assert calibration.status_code == 200, calibration.text
        if calibration.json()["source"] != "cell_config":
            removed = self.api.delete("/calibration")
            assert removed.status_code == 200, removed.text
            assert removed.json()["source"] == "cell_config", removed.text


def cell_config_with(directory: Path, **changes: object) -> Path:
    """The packaged cell.yaml with top-level `changes` (robot="fr3"), written to `directory`; its path."""
    config = yaml.safe_load(DEFAULT_CELL_CONFIG.read_text()) | changes
    path = directory / "cell.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    load_cell_config(path)  # valid, or the test fails here
    return path


@contextlib.contextmanager
def shared_cell(cell: str, services: list[str]) -> Iterator[SharedCell]:
    """`sonrt up SERVICES` (every service if none are named) as cell `cell`, with a client node on its router."""
    with (
        tempfile.TemporaryDirectory(prefix=f"sonrt-{cell}-") as workdir,
        started_cell(Path(workdir), services, cell=cell) as started,
    ):
        node = ServiceNode("e2e", session=started.session(), cell=cell)
        try:
            with started.api_client() as api:
                yield SharedCell(started, api, node)
        finally:
            node.close()


@contextlib.contextmanager
def cell_over_rest(
    tmp_path_factory, cell: str, services: list[str], dependency_timeout_s: float, make=Cell, env: dict | None = None
):
    """A cell of its own: `sonrt up SERVICES` through the one harness (free ports, throw-away files, ready
    on liveliness), `env` on top; yields `make(api, node, endpoint, env)`-built access to it (REST for the
    job, sim keys for truth)."""
    settings = {"SONRT_DEPENDENCY_TIMEOUT_S": str(dependency_timeout_s), **(env or {})}
    with started_cell(tmp_path_factory.mktemp(cell), services, cell=cell, env=settings) as started:
        node = ServiceNode("e2e", session=started.session(), cell=cell)
        try:
            with started.api_client() as api:
                yield make(api, node, started.endpoint, started.env)
        finally:
            node.close()


class Lazy:
    """A context manager's value, entered on the first `get()` and exited by `close()` (or never)."""

    def __init__(self, make: Callable[[], contextlib.AbstractContextManager]):
        self._make = make
        self._stack: contextlib.ExitStack | None = None
        self._value = None

    def get(self):
        if self._stack is None:
            stack = contextlib.ExitStack()
            self._value = stack.enter_context(self._make())
            self._stack = stack
        return self._value

    def close(self) -> None:
        stack, self._stack, self._value = self._stack, None, None
        if stack is not None:
            stack.close()


SHARED = {
    "whole_cell": Lazy(lambda: shared_cell(WHOLE, [])),
    "arm_cell": Lazy(lambda: shared_cell(ARM_ONLY, ["sim_arm"])),
}
