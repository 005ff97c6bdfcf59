"""Who may do what on which key, by role, derived from the endpoint table (schemas/endpoints.py): a role
publishes the topics it publishes and serves the queries it serves, subscribes to and asks those whose
table entry lists it. `sonrt secure init` turns a process's roles into its user's rights at the router
(default deny), which the router enforces on every message. Every role declares its own liveliness token
and watches the others'. The `operator` (the person, the evaluation, the tests) may do everything in the
cell, the simulator's own keys included (truth, reset, disturb, fault), which no robot service may touch.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.endpoints import QUERIES, TOPICS
from schemas.interface import Role
from schemas.keys import Keys


@dataclass(frozen=True)
class Rights:
    """Endpoint names (schemas/endpoints.py)."""

    publishes: tuple[str, ...] = ()
    subscribes: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()
    asks: tuple[str, ...] = ()

    def __or__(self, other: Rights) -> Rights:
        def union(a: tuple[str, ...], b: tuple[str, ...]) -> tuple[str, ...]:
            return tuple(dict.fromkeys((*a, *b)))

        return Rights(
            union(self.publishes, other.publishes),
            union(self.subscribes, other.subscribes),
            union(self.serves, other.serves),
            union(self.asks, other.asks),
        )


def rights_of(role: Role) -> Rights:
    """A role's rights on a cell's keys (the fleet's own keys, such as a shared role's load figures, are
    granted apart: sonrt_tools.secure)."""
    cell_queries = [q for q in QUERIES.values() if not q.scope]
    return Rights(
        publishes=tuple(t.name for t in TOPICS.values() if t.publisher == role),
        subscribes=tuple(t.name for t in TOPICS.values() if role in t.subscribers),
        serves=tuple(q.name for q in cell_queries if q.server == role),
        asks=tuple(q.name for q in cell_queries if role in q.askers),
    )


RIGHTS: dict[Role, Rights] = {role: rights_of(role) for role in Role if role != Role.OPERATOR}


def keys_of(keys: Keys, names: tuple[str, ...]) -> list[str]:
    return [keys.of(QUERIES.get(name) or TOPICS[name]) for name in names]
