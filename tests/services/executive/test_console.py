"""The operator console in a real browser (headless Chromium, driven by Selenium) against a real running cell
(`sonrt up`: every service, real physics, real Zenoh; the cell the end-to-end tests share, tests/cell.py,
reset before this module): the page loads without console errors and asks for
the token; a sort with a target chosen in the editor runs live on the page and ends as the API and the
simulator's truth say; an infeasible target is refused with the sorter's reason beside the button; a second
job is cancelled from the page; a job's recording downloads. Screenshots of the sort are saved in the
test's tmp dir (their paths are printed)."""

from __future__ import annotations

import shutil
import statistics
import time
from pathlib import Path

import pytest
from selenium import webdriver
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import Select, WebDriverWait

from schemas.sim import LayoutReply, SimReset, SimTruth, SimTruthRequest
from sonrt.bus import open_session, request
from sonrt_tools.client import recording

pytestmark = pytest.mark.e2e

CELL = "e2econsole"
SORT_LAYOUT = ["B", "G", None, None, None, "R"]
SORT_TARGET = [None, "G", "B", "R", "*", None]  # two moves: B 0 -> 2, R 5 -> 3
INFEASIBLE = ["R", "R", "B", None, None, None]  # one red book cannot fill two slots
CANCEL_LAYOUT = ["G", "B", None, "R", None, None]  # three moves to the default target
JOB_TIMEOUT_S = 120.0
UI_TIMEOUT_S = 15.0
CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"


class Console:
    """The page, and the cell behind it (REST as its operator, the simulator's keys for truth)."""

    def __init__(self, driver: webdriver.Chrome, started, session, api, shots: Path, downloads: Path):
        self.driver, self.started, self.session, self.api, self.shots, self.downloads = (
            driver,
            started,
            session,
            api,
            shots,
            downloads,
        )
        self.console_errors: list[dict] = []
        self.sorted_job: str | None = None  # the job the page ran to its end (its recording downloads)

    def find(self, css: str):
        return self.driver.find_element(By.CSS_SELECTOR, css)

    def text(self, css: str) -> str:
        """The element's shown text, read in one step (the page replaces elements as it redraws)."""
        return self.driver.execute_script(
            "const e = document.querySelector(arguments[0]); return e ? e.innerText : ''", css
        ).strip()

    def wait(self, condition, timeout_s: float = UI_TIMEOUT_S, what: str = ""):
        return WebDriverWait(self.driver, timeout_s, poll_frequency=0.05).until(lambda _d: condition(), message=what)

    def perceived(self) -> list:
        tokens = [
            box.get_attribute("data-token")
            for box in self.driver.find_elements(By.CSS_SELECTOR, "#perceived-grid .slot")
        ]
        return [None if t == "empty" else t for t in tokens]

    def choose_target(self, target: list) -> None:
        for k, token in enumerate(target):
            Select(self.find(f'#target-grid select[data-slot="{k}"]')).select_by_value("" if token is None else token)

    def sim_reset(self, layout: list) -> list:
        return request(
            self.session, self.started.keys.sim_reset, SimReset(layout=layout), LayoutReply, timeout_s=30
        ).layout

    def truth(self) -> list:
        return request(self.session, self.started.keys.sim_truth, SimTruthRequest(), SimTruth, timeout_s=30).layout

    def shot(self, name: str) -> Path:
        path = self.shots / f"{name}.png"
        self.driver.save_screenshot(str(path))
        print(f"screenshot: {path}")
        return path

    def collect_log(self) -> list[dict]:
        """The browser's console since the last call (reading it empties it)."""
        entries = self.driver.get_log("browser")
        self.console_errors += [e for e in entries if e["level"] == "SEVERE"]
        return entries


def unexpected(errors: list[dict]) -> list[str]:
    """Console errors other than Chromium's line for each answer the console expects and shows in words:
    a frame of a row no scan has seen yet (404) and a refused sort (422)."""
    expected = (("/shelf/frames/", "status of 404"), ("/sort", "status of 422"))
    return [
        e["message"]
        for e in errors
        if not (
            e.get("source") == "network"
            and any(path in e["message"] and status in e["message"] for path, status in expected)
        )
    ]


@pytest.fixture(scope="module")
def console(tmp_path_factory, whole_cell):
    whole_cell.reset_cell()
    started = whole_cell.started
    workdir = tmp_path_factory.mktemp(CELL)
    shots, downloads = workdir / "screenshots", workdir / "downloads"
    shots.mkdir()
    downloads.mkdir()
    options = webdriver.ChromeOptions()
    for argument in (
        "--headless=new",
        "--no-sandbox",
        "--disable-dev-shm-usage",
        "--disable-gpu",
        "--window-size=1400,1050",
    ):
        options.add_argument(argument)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    options.add_experimental_option(
        "prefs", {"download.default_directory": str(downloads), "download.prompt_for_download": False}
    )
    session = open_session(connect=[started.endpoint], config_file=started.zenoh_config)
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    try:
        with started.api_client() as api:
            yield Console(driver, started, session, api, shots, downloads)
    finally:
        driver.quit()
        session.close()


def test_the_page_loads_without_errors_and_asks_for_the_token(console):
    console.driver.get(console.started.api + "/")
    console.wait(lambda: "token" in console.text("#notice"), what="the page asks for a token")
    assert console.driver.title == "sonrt operator console"
    console.find("#token").send_keys(console.started.token)
    console.find("#save-token").click()
    console.wait(lambda: len(console.perceived()) == 6, what="the grid is drawn from GET /cell")
    # the page shows GET /shelf: on the shared cell, the last scan an earlier test made, if one did
    shelf = console.api.get("/shelf").json()
    shown = ["unknown"] * 6 if shelf["slots"] is None else shelf["slots"]
    when = "(no scan yet)" if shelf["perceived_at"] is None else "at "
    console.wait(lambda: console.text("#perceived-at").startswith(when), what=f"the page says {when!r}")
    assert console.perceived() == shown
    # a shelf no scan has seen, as GET /shelf gives it before any scan, drawn by the page's own code
    unseen = {"slots": None, "problems": [], "perceived_at": None, "job_id": None}
    # drawn and read in one script: the page's own refresh (the shelf an earlier test scanned) cannot come between
    drawn = console.driver.execute_script(
        "showShelf(arguments[0]); return [document.querySelector('#perceived-at').innerText,"
        " [...document.querySelectorAll('#perceived-grid .slot')].map(box => box.dataset.token)]",
        unseen,
    )
    assert drawn == ["(no scan yet)", ["unknown"] * 6], drawn
    console.driver.execute_script("refreshShelf()")  # back to the cell's own view
    console.wait(lambda: console.perceived() == shown and console.text("#perceived-at").startswith(when))
    assert console.driver.execute_script("return localStorage.getItem('sonrt.apiToken')") == console.started.token
    assert console.find("#calibrate").is_displayed()  # the cell has a calibration board
    assert [c.text for c in console.driver.find_elements(By.CSS_SELECTOR, "#health .alive")] == [
        "arm",
        "camera",
        "perception",
        "sorter",
        "motion",
    ]
    console.collect_log()
    assert unexpected(console.console_errors) == []


def test_a_sort_with_a_chosen_target_runs_live_and_ends_as_the_api_and_the_simulator_say(console):
    assert console.sim_reset(SORT_LAYOUT) == SORT_LAYOUT
    console.choose_target(SORT_TARGET)
    started = time.monotonic()
    console.find("#sort").click()
    console.wait(lambda: "sort started" in console.text("#action-message"), what="the job is accepted")
    job_id = console.text("#job-id")
    console.sorted_job = job_id
    console.wait(lambda: console.text("#job-state") == "running", what="the job runs")
    console.wait(lambda: console.text("#job-moves") == "0 of 2 done", JOB_TIMEOUT_S, "the plan's two moves appear")
    console.wait(
        lambda: console.text("#job-move").startswith("B: slot 0 to 2"), JOB_TIMEOUT_S, "the first move in progress"
    )
    console.shot("1-first-move")
    console.wait(lambda: console.text("#job-moves") == "1 of 2 done", JOB_TIMEOUT_S, "the first move done, live")
    live_log = len(console.driver.find_elements(By.CSS_SELECTOR, "#event-log li"))
    console.wait(
        lambda: console.perceived()[:3] == [None, "G", "B"], JOB_TIMEOUT_S, "the grid shows the top row rescanned"
    )
    console.shot("2-one-move-done")
    console.wait(lambda: console.text("#job-state") == "succeeded", JOB_TIMEOUT_S, "the job succeeds")
    console.wait(
        lambda: all(
            f.get_attribute("data-frame-id") for f in console.driver.find_elements(By.CSS_SELECTOR, "#frames figure")
        )
    )
    final = console.shot("3-sorted")
    record = console.api.get(f"/jobs/{job_id}").json()
    shelf = console.api.get("/shelf").json()
    truth = console.truth()
    print(
        f"sort through the console: {time.monotonic() - started:.1f} s, {record['moves_done']} moves; final screenshot {final}"
    )
    assert record["state"] == "succeeded" and record["target"] == SORT_TARGET and record["moves_done"] == 2
    assert console.perceived() == shelf["slots"] == record["final_shelf"] == truth == [None, "G", "B", "R", None, None]
    assert 0 < live_log < len(console.driver.find_elements(By.CSS_SELECTOR, "#event-log li")), (
        "the log grew while the job ran"
    )
    assert console.text("#job-moves") == "2 of 2 done" and console.find("#cancel").get_attribute("disabled") == "true"
    console.wait(
        lambda: "succeeded" in console.text(f'#history tr[data-job-id="{job_id}"]'), what="the history shows the result"
    )
    assert "2/2" in console.text(f'#history tr[data-job-id="{job_id}"]')
    for row in (0, 1):  # each row's image is the frame perception last drew, loaded in the page
        figure = console.find(f"#frame-{row}")
        answer = console.api.get(f"/shelf/frames/{row}")
        assert answer.status_code == 200 and figure.get_attribute("data-frame-id") == answer.headers["x-frame-id"]
        assert (
            console.driver.execute_script("return arguments[0].naturalWidth", figure.find_element(By.TAG_NAME, "img"))
            == 640
        )
    console.collect_log()
    assert unexpected(console.console_errors) == []


def test_the_grid_marks_anomalies_a_scan_reported(console):
    """What a scan can report and a clean sort does not show: a shelf view as GET /shelf gives it (a book
    between slots, two in one slot, something of no known colour) drawn by the page's own code."""
    seen = {
        "slots": ["R", None, None, "?", None, "B"],
        "problems": [
            "between_slots at slot 1: G is 71 mm from the center of slot 1",
            "two_in_slot at slot 2: 2 books (G, B) in slot 2",
        ],
        "perceived_at": time.time(),
        "job_id": None,
    }
    console.driver.execute_script("showShelf(arguments[0])", seen)
    marks = {
        int(box.get_attribute("data-slot")): box.get_attribute("data-anomaly")
        for box in console.driver.find_elements(By.CSS_SELECTOR, "#perceived-grid .slot.anomaly")
    }
    assert marks == {1: "between_slots", 2: "two_in_slot", 3: "unknown_colour"}
    assert "71 mm" in console.find('#perceived-grid .slot[data-slot="1"]').get_attribute("title")
    assert [li.text for li in console.driver.find_elements(By.CSS_SELECTOR, "#problems li")] == seen["problems"]
    console.driver.execute_script("refreshShelf()")  # back to the cell's own view
    console.wait(
        lambda: (
            console.perceived() == console.api.get("/shelf").json()["slots"]
            and not console.driver.find_elements(By.CSS_SELECTOR, ".slot.anomaly")
        )
    )


def median_ms(api, path: str, times: int = 20) -> tuple[float, bytes]:
    timings = []
    for _ in range(times):
        begun = time.perf_counter()
        answer = api.get(path)
        timings.append(1e3 * (time.perf_counter() - begun))
        assert answer.status_code == 200, answer.text
    return statistics.median(timings), answer


def test_the_frame_endpoint_answers_about_as_fast_as_any_route(console):
    frame_ms, answer = median_ms(console.api, "/shelf/frames/0")
    health_ms, _ = median_ms(console.api, "/health")
    assert answer.headers["content-type"] == "image/jpeg"
    print(
        f"GET /shelf/frames/0: median {frame_ms:.1f} ms ({len(answer.content) / 1024:.0f} KiB JPEG); GET /health: {health_ms:.1f} ms"
    )
    assert frame_ms < health_ms + 30 and frame_ms < 150


def test_an_infeasible_target_shows_the_sorters_reason_beside_the_button(console):
    jobs = console.api.get("/jobs").json()["jobs"]
    refused = console.api.post("/sort", json={"target": INFEASIBLE})
    assert refused.status_code == 422
    console.choose_target(INFEASIBLE)
    console.find("#sort").click()
    console.wait(
        lambda: console.find("#action-message").get_attribute("data-status") == "422", what="the refusal is shown"
    )
    message = console.text("#action-message")
    assert message.startswith("sort refused: not possible") and refused.json()["error"] in message
    assert console.api.get("/jobs").json()["jobs"] == jobs  # no job was made
    console.collect_log()
    assert unexpected(console.console_errors) == []


def test_a_second_job_is_cancelled_from_the_page(console):
    console.sim_reset(CANCEL_LAYOUT)
    console.find("#reset-target").click()
    console.find("#sort").click()
    console.wait(lambda: "sort started" in console.text("#action-message"))
    job_id = console.text("#job-id")
    console.wait(
        lambda: console.find("#cancel").get_attribute("disabled") is None,
        what="cancel is offered while the job is active",
    )
    console.find("#cancel").click()
    console.wait(lambda: console.text("#job-state") == "cancelled", JOB_TIMEOUT_S, "the job ends cancelled")
    record = console.api.get(f"/jobs/{job_id}").json()
    assert record["state"] == "cancelled" and record["moves_done"] < 3
    assert console.find("#cancel").get_attribute("disabled") == "true"
    console.wait(
        lambda: "cancelled" in console.text(f'#history tr[data-job-id="{job_id}"]'), what="the history shows it"
    )
    console.collect_log()
    assert unexpected(console.console_errors) == []


def test_a_jobs_recording_downloads_with_the_token(console):
    first = console.sorted_job
    assert first is not None, "the sort test ran no job"
    answer = recording(console.api, first, wait_s=20)  # closed 2 s after the job's last event
    assert answer.status_code == 200, answer.text
    console.find(f'#history tr[data-job-id="{first}"] button').click()
    saved = console.downloads / f"{first}.rrd"
    console.wait(
        lambda: saved.is_file() and saved.stat().st_size == len(answer.content), 20, "the download is complete"
    )
    assert saved.read_bytes() == answer.content
    console.collect_log()
    assert unexpected(console.console_errors) == []
