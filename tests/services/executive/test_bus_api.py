"""The executive's bus API replies to the runner's refusals with the kind each declares (schemas/errors.py)
and the message its REST API answers with."""

import pytest

from schemas.errors import http_status
from services.executive.bus_api import _refusing
from services.executive.runner import AlreadyFinished, Busy, InvalidTarget, NotFound, Unavailable
from sonrt.bus import ServiceError


def _raise(exc: Exception):
    def call():
        raise exc

    return call


@pytest.mark.parametrize(
    ("refusal", "kind", "status", "message"),
    [
        (NotFound("j1"), "not_found", 404, "no job 'j1'"),
        (Busy("j2"), "busy", 409, "job j2 is still active; cancel it or wait until it ends"),
        (InvalidTarget("target has 3 slots, the shelf has 6"), "invalid_target", 422, "target has 3 slots"),
        (Unavailable("sorter lost"), "unavailable", 503, "sorter lost"),
    ],
)
def test_a_refusal_is_an_error_reply_of_its_kind(refusal, kind, status, message):
    with pytest.raises(ServiceError) as replied:
        _refusing(_raise(refusal))
    assert replied.value.kind == kind and http_status(replied.value.kind) == status
    assert replied.value.message.startswith(message)


def test_already_finished_and_what_is_not_a_refusal():
    assert AlreadyFinished.kind == "already_finished" and http_status(AlreadyFinished.kind) == 409
    with pytest.raises(ZeroDivisionError):  # not the runner's refusal: not turned into a reply here
        _refusing(lambda: 1 / 0)
    assert _refusing(lambda: "answer") == "answer"
