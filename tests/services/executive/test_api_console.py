"""The operator console's side of the REST API, over the scripted cell: the page and its files load without
a token (a browser's navigation sends none), everything else asks for one; the shelf layout; the camera
frame of a row (200 with a JPEG, 404 before any scan and for a row the shelf lacks, 503 without perception)."""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from schemas.perception import Anomaly, Detection, RowFrameReply, ShelfState
from services.executive.api import CONSOLE
from services.executive.zenoh_cell import scan_from_state
from services.perception.overlay import encode_jpeg
from sonrt.config import load_cell_config
from tests.services.executive.test_api import TOKENS, api_client

ROOT = Path(__file__).resolve().parents[3]
CONSOLE_FILES = ("index.html", "console.css", "console.js")


def jpeg_frame(row: int, frame_id: int) -> RowFrameReply:
    image = np.zeros((48, 64, 3), np.uint8)
    image[:, : 32 + row] = (40, 40, 220)
    detection = Detection(cls="R", position_base=(0.6, 0.15, 0.9), pixel=(16.0, 24.0), area=900, confidence=0.9)
    return RowFrameReply(
        row=row,
        seen=True,
        frame_id=frame_id,
        sim_time=1.5,
        width=64,
        height=48,
        image=encode_jpeg(image),
        detections=[detection],
    )


@pytest.mark.parametrize(
    ("path", "media_type"),
    [("/", "text/html"), ("/console/console.js", "javascript"), ("/console/console.css", "text/css")],
)
def test_the_console_and_its_files_load_without_a_token(runner, path, media_type):
    answer = api_client(runner, token=None).get(path)
    assert answer.status_code == 200, answer.text
    assert media_type in answer.headers["content-type"]
    assert answer.content == (CONSOLE / ("index.html" if path == "/" else path.rsplit("/", 1)[1])).read_bytes()


def test_the_page_refers_only_to_files_it_is_served_with(runner):
    page = api_client(runner, token=None).get("/").text
    for name in ("console.css", "console.js"):
        assert f'"/console/{name}"' in page
    assert "http://" not in page and "https://" not in page  # nothing fetched from elsewhere at run time


def test_an_unknown_console_file_is_404(runner):
    assert api_client(runner, token=None).get("/console/nothing.js").status_code == 404


def test_the_console_files_are_package_data(runner):
    """The wheel (and so the Docker image's install) carries them: pyproject's glob matches each file."""
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = package_data["services.executive"]
    for name in CONSOLE_FILES:
        assert any(fnmatch.fnmatch(f"console/{name}", p) for p in patterns), (name, patterns)
    assert not any(
        line.strip().rstrip("/") in ("services", "services/executive/console")
        for line in (ROOT / ".dockerignore").read_text().splitlines()
    )


def test_the_cell_layout_needs_a_token_and_gives_what_the_grid_is_drawn_from(runner):
    assert api_client(runner, token=None).get("/cell").status_code == 401
    layout = api_client(runner, token=TOKENS.viewer).get("/cell").json()
    config = load_cell_config()
    assert (layout["rows"], layout["slots_per_row"]) == (config.shelf.rows, config.shelf.slots_per_row)
    assert set(layout["classes"]) == set(config.classes)
    assert all(len(c) == 7 and c.startswith("#") for c in layout["classes"].values())
    assert layout["classes"]["R"] == "#d91a1a"  # cell.yaml's rgba 0.85, 0.10, 0.10
    assert layout["default_target"] == config.default_target
    assert layout["can_calibrate"] is False  # this runner has no calibration keeper


def test_a_rows_frame_is_404_before_any_scan_has_seen_it(client):
    answer = client.get("/shelf/frames/0")
    assert answer.status_code == 404 and answer.json() == {"error": "no scan has seen row 0 yet"}


def test_a_rows_frame_is_the_jpeg_perception_drew(runner, cell):
    cell.frames = {0: jpeg_frame(0, 41), 1: jpeg_frame(1, 42)}
    for row, client in ((0, api_client(runner)), (1, api_client(runner, token=TOKENS.viewer))):
        answer = client.get(f"/shelf/frames/{row}")
        assert answer.status_code == 200
        assert answer.headers["content-type"] == "image/jpeg"
        assert answer.headers["x-frame-id"] == str(41 + row) and answer.headers["x-sim-time"] == "1.500"
        assert answer.headers["cache-control"] == "no-store"
        assert answer.content == cell.frames[row].image
        decoded = cv2.imdecode(np.frombuffer(answer.content, np.uint8), cv2.IMREAD_COLOR)
        assert decoded.shape == (48, 64, 3)


def test_a_frame_needs_a_token(runner, cell):
    cell.frames = {0: jpeg_frame(0, 1)}
    answer = api_client(runner, token=None).get("/shelf/frames/0")
    assert answer.status_code == 401 and "bearer token" in answer.json()["error"]
    assert api_client(runner, token="not-the-cells").get("/shelf/frames/0").status_code == 401


@pytest.mark.parametrize(
    ("row", "status", "message"),
    [(2, 404, "no row 2: the shelf has rows 0..1"), (10**30, 404, "no row"), (-1, 422, "row"), ("top", 422, "row")],
)
def test_a_row_the_shelf_lacks_is_refused_with_its_reason(client, row, status, message):
    answer = client.get(f"/shelf/frames/{row}")
    assert answer.status_code == status
    assert message in answer.json()["error"]


def test_a_frame_without_perception_is_503_with_a_retry(client, cell):
    cell.frames = {0: jpeg_frame(0, 1)}
    cell.missing.add("perception")
    answer = client.get("/shelf/frames/0")
    assert answer.status_code == 503 and answer.headers["retry-after"] == "2"
    assert "perception" in answer.json()["error"]


def test_the_frame_route_is_in_the_openapi_document_with_its_answers(client):
    operation = client.get("/openapi.json").json()["paths"]["/shelf/frames/{row}"]["get"]
    assert set(operation["responses"]) >= {"200", "401", "404", "422", "503"}
    assert "image/jpeg" in operation["responses"]["200"]["content"]
    assert "/" not in client.get("/openapi.json").json()["paths"]  # the page is no API operation


def test_the_console_reads_the_slot_and_kind_of_every_anomaly_the_executive_reports():
    """The grid marks a slot from GET /shelf's problems: the console's pattern (console.js) must fit
    what the executive writes for each of perception's anomalies it passes on."""
    pattern = re.search(r"const PROBLEM = /(.+)/;", (CONSOLE / "console.js").read_text()).group(1)
    anomalies = [
        Anomaly(kind="two_in_slot", slot=3, classes=["R", "G"], detail="2 books (R, G) in slot 3"),
        Anomaly(kind="between_slots", slot=1, classes=["B"], detail="B is 71 mm from the center of slot 1"),
    ]
    state = ShelfState(slots=[None] * 6, anomalies=anomalies, rows_scanned=[0, 1], ok=False)
    problems = scan_from_state(state, load_cell_config()).problems
    assert len(problems) == 2
    for problem, anomaly in zip(problems, anomalies):
        match = re.match(pattern, problem)
        assert match is not None, problem
        assert (match.group(1), int(match.group(2)), match.group(3)) == (anomaly.kind, anomaly.slot, anomaly.detail)
