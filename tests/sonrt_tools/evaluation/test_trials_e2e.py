"""Each fault kind of `sonrt eval` once, end to end, on a real cell (`sonrt up`, real processes, real
MuJoCo contact physics): the fault strikes mid-job, the cell recovers (pausing for a killed service,
re-planning, asking for a person who then helps, resuming an interrupted job) and the shelf ends right
by simulator truth. Seeded: the same moments and choices every run."""

from __future__ import annotations

import functools

import pytest

from sonrt_tools.evaluation.campaign import TrialSpec
from sonrt_tools.evaluation.cli_eval import _kill_service
from sonrt_tools.evaluation.trials import connected, run_trial
from sonrt_tools.harness import started_cell

pytestmark = pytest.mark.e2e

TARGET = ["R", "G", "B", None, None, None]
LAYOUT_SEED = 1  # a layout that needs three moves
# fault seeds whose moment comes in the first move; for kill, the one that kills the executive
FAULT_SEEDS = {"take": 11, "knock": 11, "anytime": 11, "drop": 0, "kill": 14, "frames": 11, "noise": 11, "add": 11}


@pytest.fixture(scope="module")
def chaos_cell(tmp_path_factory):
    with (
        started_cell(
            tmp_path_factory.mktemp("chaos"), ["sim_arm", "perception", "sorter", "motion", "executive"]
        ) as started,
        connected(
            started.api,
            started.endpoint,
            started.cell,
            None,
            kill=functools.partial(_kill_service, started),
            token=started.token,
        ) as cell,
    ):
        yield cell


@pytest.mark.parametrize("fault", list(FAULT_SEEDS))
def test_each_fault_kind_strikes_mid_job_and_the_shelf_ends_right(chaos_cell, fault):
    spec = TrialSpec(index=0, layout_seed=LAYOUT_SEED, fault=fault, fault_seed=FAULT_SEEDS[fault])
    record = run_trial(chaos_cell, spec, TARGET, person_delay_s=(0.0, 0.0))
    assert record.error is None, record.error
    assert record.fault_applied, record.fault_detail
    assert record.outcome == "success", (record.reason, record.fault_detail, record.timeline)
    if fault in ("take", "knock", "add"):  # only a person can put a book back, stand it up, take it away
        assert record.helped == 1 and record.job_state == "succeeded", record.help_reasons
        expected = {"take": "not on the shelf", "knock": "lies on its side", "add": "take it away"}[fault]
        assert expected in record.help_reasons[0], record.help_reasons
    if fault == "kill":
        assert "SIGKILLed executive" in record.fault_detail
        assert record.helped == 1 and record.help_reasons[0].startswith("interrupted")  # resumed by its operator
    assert record.recovery_s is not None and record.recovery_s > 0
