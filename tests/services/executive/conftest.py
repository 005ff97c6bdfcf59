"""The executive's API tests' cell, runner and client (test_api.py and test_api_console.py share them)."""

from __future__ import annotations

import pytest

from tests.services.executive.fake_cell import FakeCell
from tests.services.executive.test_api import HARD_CASE, api_client, job_runner


@pytest.fixture
def cell():
    return FakeCell(list(HARD_CASE))


@pytest.fixture
def runner(cell, tmp_path):
    with job_runner(cell, tmp_path) as runner:
        yield runner


@pytest.fixture
def client(runner):
    return api_client(runner)
