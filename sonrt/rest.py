"""What every REST API of the cell shares (the executive's, the fleet's): bearer-token access, the one
error shape `{"error": ...}` for every refusal, and the body size limit.

`guard(app, tokens)` installs them on a FastAPI app and returns the dependencies a route lists:
`reads` (the operator's or the viewer's token) and `changes` (the operator's).
"""

from __future__ import annotations

import logging

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from schemas.executive import ApiError
from sonrt.credentials import ApiTokens, Role

log = logging.getLogger("sonrt.rest")

# The largest body a request needs is a target of MAX_SLOTS tokens (under 3 KB); this leaves room for a
# far larger one to be read and refused with its reason (422), and refuses anything bigger unread (413).
MAX_BODY_BYTES = 64 * 1024
CHALLENGE = 'Bearer realm="sonrt"'

ERRORS = {
    400: {"model": ApiError, "description": "the body is not valid JSON"},
    401: {"model": ApiError, "description": "no bearer token, or not one of the cell's"},
    403: {"model": ApiError, "description": "the viewer token: this needs the operator's"},
    413: {"model": ApiError, "description": f"the body is over {MAX_BODY_BYTES} bytes"},
    404: {"model": ApiError, "description": "no job with this id"},
    409: {"model": ApiError, "description": "another job is active, or the job already ended"},
    422: {"model": ApiError, "description": "wrong length, unknown class, or a target the sorter calls infeasible"},
    503: {"model": ApiError, "description": "the sorter cannot be reached to check the target"},
}


def responses(*statuses: int, **described: str) -> dict:
    """OpenAPI `responses` for these statuses; `described` overrides a description (`s404="no such cell"`)."""
    chosen = {status: dict(ERRORS[status]) for status in statuses}
    for name, description in described.items():
        status = int(name.lstrip("s"))
        chosen.setdefault(status, dict(ERRORS[status]))["description"] = description
    return chosen


def error(
    status: int, message: str, retry_after_s: int | None = None, headers: dict[str, str] | None = None
) -> JSONResponse:
    headers = dict(headers or {})
    if retry_after_s is not None:
        headers["Retry-After"] = str(retry_after_s)
    return JSONResponse(status_code=status, content=ApiError(error=message).model_dump(), headers=headers or None)


class BodyLimit:
    """ASGI middleware: a body over `limit` bytes is answered 413 before any route sees it, whether it
    says its length (Content-Length) or streams it. The body (small, by the limit) is read here and
    handed on whole."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = dict(scope["headers"]).get(b"content-length", b"0")
        if not declared.isdigit() or int(declared) > self.limit:
            return await self._refuse(scope, receive, send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away before its body was in
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.limit:
                return await self._refuse(scope, receive, send)
            if not message.get("more_body", False):
                break
        handed_on = False

        async def replay():
            nonlocal handed_on
            if handed_on:
                return await receive()  # after the body: a disconnect, as the route may wait for one
            handed_on = True
            return {"type": "http.request", "body": b"".join(chunks), "more_body": False}

        await self.app(scope, replay, send)

    async def _refuse(self, scope, receive, send) -> None:
        log.warning("REST: %s %s refused: a body over %d bytes", scope["method"], scope["path"], self.limit)
        response = error(413, f"the body is over {self.limit} bytes")
        await response(scope, receive, send)  # a JSONResponse never calls receive


def describe(exc: RequestValidationError) -> tuple[int, str]:
    problems, status = [], 422
    for err in exc.errors():
        if err.get("type") == "json_invalid":
            status = 400
        where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
        problems.append(f"{where}: {err.get('msg')}")
    return status, "; ".join(problems)


def allowed_methods(app: FastAPI, scope) -> set[str]:
    return {
        m
        for route in app.routes
        if route.matches(scope)[0] != Match.NONE
        for m in (getattr(route, "methods", None) or ())
    }


def guard(app: FastAPI, tokens: ApiTokens, max_body_bytes: int = MAX_BODY_BYTES) -> tuple[list, list]:
    """The body limit, the error handlers and the bearer-token checks on `app`; (reads, changes): the
    dependencies of a route that reads and of one that changes the cell."""
    app.add_middleware(BodyLimit, limit=max_body_bytes)
    bearer = HTTPBearer(auto_error=False, description="the operator token (everything) or the viewer token (reading)")

    def role(request: Request, credentials: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Role:
        granted = tokens.role(credentials.credentials if credentials is not None else None)
        if granted is None:
            why = "no bearer token" if credentials is None else "a bearer token that is not one of the cell's"
            log.warning(
                "REST: %s %s refused (401): %s", request.method, request.url.path, why
            )  # never the token itself
            raise StarletteHTTPException(
                401,
                f"{why}: send Authorization: Bearer <token> (see docs/security.md)",
                {"WWW-Authenticate": CHALLENGE},
            )
        return granted

    def operator(request: Request, granted: Role = Depends(role)) -> None:
        if granted != "operator":
            log.warning("REST: %s %s refused (403): the viewer token", request.method, request.url.path)
            raise StarletteHTTPException(
                403,
                "the viewer token may only read: this needs the operator token",
                {"WWW-Authenticate": f'{CHALLENGE}, error="insufficient_scope"'},
            )

    @app.exception_handler(RequestValidationError)
    def _invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        status, message = describe(exc)
        log.warning("REST: %s %s refused (%d): %s", request.method, request.url.path, status, message)
        return error(status, message)

    @app.exception_handler(StarletteHTTPException)
    def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        # FastAPI's own refusals (a body it cannot parse, an unknown path, a method not allowed) and the
        # credentials' (401, 403, raised above) in the API's one error shape
        message = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            # every method the path has, not only the first route's (GET and DELETE /calibration are two)
            headers["Allow"] = ", ".join(sorted(allowed_methods(app, request.scope)))
        if exc.status_code == 400:
            log.warning("REST: %s %s refused (400): %s", request.method, request.url.path, message)
        return error(exc.status_code, message, headers=headers)

    return [Depends(role)], [Depends(operator)]
