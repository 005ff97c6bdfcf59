"""The REST API fuzzed as a new user would: schemathesis, every check, against the live OpenAPI document of
a running executive (real processes, `sonrt up sorter executive perception recorder`, with a token). Over a thousand
generated requests, valid and invalid, across every operation: no 5xx, no answer outside the declared
schema, no valid request refused nor invalid one accepted."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from sonrt_tools.harness import started_cell
from tests.figures import FIGURES

pytestmark = pytest.mark.e2e
TOKEN = "fuzzing-operator-token-0123"
MIN_CASES = 1000
SCHEMATHESIS = Path(sys.executable).with_name("schemathesis")


def test_schemathesis_finds_no_5xx_and_no_contract_defect_in_over_a_thousand_cases(tmp_path):
    # perception and the recorder too: without them GET /shelf/frames/{row} and GET /jobs/{id}/recording rightly
    # answer 503, which the fuzzer counts a failure
    with started_cell(
        tmp_path / "cell", ["sorter", "executive", "perception", "recorder"], env={"SONRT_API_TOKEN": TOKEN}
    ) as cell:
        run = subprocess.run(
            [
                str(SCHEMATHESIS),
                "run",
                f"{cell.api}/openapi.json",
                "--header",
                f"Authorization: Bearer {TOKEN}",
                "--checks",
                "all",
                "--max-examples",
                "55",
                "--seed",
                "20261216",
                "--generation-database",
                "none",
                "--no-color",
                "--request-timeout",
                "10",
            ],
            capture_output=True,
            text=True,
            timeout=600,
            cwd=tmp_path,
        )
    summary = run.stdout[run.stdout.find("SUMMARY") :] if "SUMMARY" in run.stdout else run.stdout[-4000:]
    assert run.returncode == 0, summary + run.stderr[-2000:]
    cases = re.search(r"(\d+) generated", run.stdout)
    assert cases is not None and int(cases.group(1)) >= MIN_CASES, summary
    FIGURES["REST fuzzing"] = (
        f"schemathesis, all checks, seed 20261216: {cases.group(1)} cases over every operation, 0 failures"
    )
    print(f"schemathesis: {cases.group(1)} generated cases, 0 failures")
