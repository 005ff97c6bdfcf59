"""What the bus interface is made of: the roles, and the three kinds of endpoint (a queryable, a
publication, a liveliness token) that schemas/endpoints.py declares the cell's with."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import StrEnum
from typing import Generic, TypeVar

from schemas.common import Message


class Role(StrEnum):
    ARM = "arm"
    CAMERA = "camera"
    PERCEPTION = "perception"
    SORTER = "sorter"
    MOTION = "motion"
    EXECUTIVE = "executive"
    RECORDER = "recorder"
    SIM = "sim"  # the simulator's own interface: no robot service may use it
    FLEET_API = "fleet_api"
    OPERATOR = "operator"  # the person, the evaluation, the tests: may do anything in the cell


# Roles filled once per cell, and those one process (or a pool) may fill for every cell of a fleet
# (stateless given a cell's config: sonrt.shared).
CELL_ROLES = (Role.ARM, Role.CAMERA, Role.PERCEPTION, Role.EXECUTIVE)
SHARED_ROLES = (Role.SORTER, Role.MOTION, Role.RECORDER)
SERVICE_ROLES = (*CELL_ROLES, *SHARED_ROLES)  # what a cell runs on a robot (no simulator, no people)

ANY_CELL = "*"  # a key of every cell, for a shared service or the fleet API
# Keys of no cell (a chunk that starts with '@' matches no cell's wildcard): the fleet API's own, and a
# shared service's pool members'.
FLEET_SCOPE = "@fleet"
POOL_SCOPE = "@pool"


class Kind(StrEnum):
    QUERYABLE = "queryable"
    PUBLICATION = "publication"
    LIVELINESS = "liveliness token"


Req = TypeVar("Req", bound=Message)
Rep = TypeVar("Rep", bound=Message)
Msg = TypeVar("Msg", bound=Message)

# Every asker may also see these: a reply that never came, or one that does not fit its model (sonrt.bus).
ASKER_ERRORS = ("timeout", "bad_reply", "error")
SERVER_ERRORS = ("invalid_request", "internal")  # any queryable: a request that does not fit, a handler's bug


@dataclass(frozen=True)
class Query(Generic[Req, Rep]):
    """A queryable: `server` answers a `request` with one `reply` (or an error reply of one of `errors`)."""

    name: str
    path: str  # under sonrt/<cell>/<server>/
    server: Role
    askers: tuple[Role, ...]
    request: type[Req]
    reply: type[Rep]
    timeout_s: float
    doc: str
    errors: tuple[str, ...] = ()
    scope: str = ""  # a pool member's key (POOL_SCOPE) rather than a cell's

    kind = Kind.QUERYABLE

    @property
    def template(self) -> str:
        return _template(self.scope, self.server, self.path)

    def key(self, cell: str, **fields: str) -> str:
        return self.template.format(cell=cell, **fields)

    @property
    def error_kinds(self) -> tuple[str, ...]:
        """Every kind an asker may get: this endpoint's own, any server's, and the asking side's."""
        return (*self.errors, *SERVER_ERRORS, *ASKER_ERRORS)


@dataclass(frozen=True)
class Topic(Generic[Msg]):
    """A publication: `publisher` puts `message`s; `subscribers` take them."""

    name: str
    path: str
    publisher: Role
    subscribers: tuple[Role, ...]
    message: type[Msg]
    doc: str
    lossless: bool = False  # block rather than drop when congested (what a recorder must not lose)

    kind = Kind.PUBLICATION

    @property
    def template(self) -> str:
        return _template("", self.publisher, self.path)

    def key(self, cell: str) -> str:
        return self.template.format(cell=cell)


@dataclass(frozen=True)
class Token:
    """A liveliness token: present while the role's process runs; every role watches every other's."""

    name: str
    template: str
    doc: str

    kind = Kind.LIVELINESS

    def key(self, cell: str, role: str) -> str:
        return self.template.format(cell=cell, role=role)


def _template(scope: str, role: Role, path: str) -> str:
    return f"sonrt/{scope}/{{role}}/{{pool_index}}/{path}" if scope else f"sonrt/{{cell}}/{role}/{path}"


def _roles(roles: tuple[Role, ...]) -> str:
    return ", ".join(roles) if roles else "operator"


def markdown_table(queries: Iterable[Query], topics: Iterable[Topic], tokens: Iterable[Token]) -> str:
    """A table of endpoints in Markdown (docs/endpoints.md's)."""
    lines = [
        "| key | kind | served or published by | asked or taken by | request → reply (or message) | timeout | error kinds | what |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for q in queries:
        models = f"`{q.request.__name__}` → `{q.reply.__name__}`"
        errors = ", ".join(f"`{kind}`" for kind in q.errors) or "-"
        server = "each shared role" if q.scope else q.server
        lines.append(
            f"| `{q.template}` | {q.kind} | {server} | {_roles(q.askers)} | {models} | {q.timeout_s:g} s | {errors} | {q.doc} |"
        )
    for t in topics:
        lossless = " (lossless)" if t.lossless else ""
        lines.append(
            f"| `{t.template}` | {t.kind}{lossless} | {t.publisher} | {_roles(t.subscribers)} | `{t.message.__name__}` | - | - | {t.doc} |"
        )
    for token in tokens:
        lines.append(f"| `{token.template}` | {token.kind} | every role | every role | - | - | - | {token.doc} |")
    lines.append("")
    lines.append(
        "Every asker may also get "
        + ", ".join(f"`{kind}`" for kind in (*SERVER_ERRORS, *ASKER_ERRORS))
        + " (schemas/errors.py). The operator may ask and take every endpoint."
    )
    return "\n".join(lines)
