"""schemas/errors.py is the one table of error kinds: every kind raised anywhere in the cell is in it, and
every refusal of the executive's runner declares one; a kind it lacks is answered 502, by name in the log."""

import inspect
import logging
import re
from pathlib import Path

from schemas.errors import ERROR_KINDS, UNKNOWN_KIND_STATUS, http_status
from services.executive import runner

ROOT = Path(__file__).resolve().parents[2]

# an error reply's kind as the first argument of the exceptions that carry one, and of the node's reply
RAISED = re.compile(r'(?:ServiceError|RequestFailed|PlanningError)\(\s*"([a-z_]+)"')
REPLIED = re.compile(r'_reply_error\(\s*\w+,\s*"([a-z_]+)"')
# a kind chosen into a variable first (motion's `kind = "arm_stopped" if ... else ...`), in a module that
# raises `ServiceError(kind, ...)`
CHOSEN = re.compile(r'^\s*kind = (.*"[a-z_]+".*)$', re.MULTILINE)
LITERAL = re.compile(r'"([a-z_]+)"')


def _kinds_in_the_source() -> dict[str, str]:
    """Each kind raised in services/ or sonrt/: where (the first place found)."""
    found: dict[str, str] = {}
    for top in ("services", "sonrt"):
        for path in sorted((ROOT / top).rglob("*.py")):
            text = path.read_text()
            kinds = RAISED.findall(text) + REPLIED.findall(text)
            if "ServiceError(kind," in text:
                kinds += [k for chosen in CHOSEN.findall(text) for k in LITERAL.findall(chosen)]
            for kind in kinds:
                found.setdefault(kind, path.relative_to(ROOT).as_posix())
    return found


def _refusals() -> list[type[Exception]]:
    return [
        cls
        for _, cls in inspect.getmembers(runner, inspect.isclass)
        if issubclass(cls, Exception) and cls.__module__ == runner.__name__ and cls is not runner.Refusal
    ]


def test_the_source_is_searched():
    kinds = _kinds_in_the_source()
    # one of each way a kind is written, so that a regex that stops matching fails here, not silently
    assert {"invalid_request", "unknown_cell", "timeout", "collision", "arm_stopped", "in_progress"} <= set(kinds)


def test_every_kind_raised_anywhere_is_in_the_table():
    missing = {kind: where for kind, where in _kinds_in_the_source().items() if kind not in ERROR_KINDS}
    assert not missing, f"add these to schemas/errors.py ERROR_KINDS: {missing}"


def test_every_refusal_of_the_runner_declares_a_kind_of_the_table():
    refusals = _refusals()
    assert {c.__name__ for c in refusals} >= {
        "InvalidTarget",
        "Busy",
        "NotResumable",
        "Unavailable",
        "NotFound",
        "AlreadyFinished",
    }
    for cls in refusals:
        assert issubclass(cls, runner.Refusal), f"{cls.__name__} is not a runner.Refusal"
        assert cls.kind in ERROR_KINDS, f"{cls.__name__}.kind {cls.kind!r} is not in schemas/errors.py"


def test_the_statuses_the_apis_answered_before_the_table_are_kept():
    assert {k: http_status(k) for k in ("invalid_target", "invalid_request", "busy", "already_finished")} == {
        "invalid_target": 422,
        "invalid_request": 422,
        "busy": 409,
        "already_finished": 409,
    }
    assert http_status("not_found") == 404 and http_status("not_resumable") == 409
    # what the fleet answered by default (503) for the kinds an executive can send besides its refusals
    assert {http_status(k) for k in ("unavailable", "timeout", "internal", "unknown_cell", "bad_reply", "error")} == {
        503
    }


def test_every_entry_has_a_status_and_a_meaning():
    for kind, entry in ERROR_KINDS.items():
        assert re.fullmatch(r"[a-z_]+", kind)
        assert 400 <= entry.status < 600 and entry.meaning.strip(), kind


def test_a_kind_the_table_lacks_is_502_and_logged_by_name(caplog):
    with caplog.at_level(logging.WARNING, logger="sonrt.errors"):
        assert http_status("from_a_newer_peer") == UNKNOWN_KIND_STATUS == 502
    assert "'from_a_newer_peer'" in caplog.text
