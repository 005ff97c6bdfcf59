"""The cell's Zenoh key expressions, derived from the endpoint table (schemas/endpoints.py):
`Keys(cell).<endpoint name>` is that endpoint's key in the cell, `sonrt/<cell>/<role>/<name>`.

Services serve, ask, publish and subscribe through the table's endpoints (sonrt.bus.ServiceNode); a key
string is for what works on raw keys (tests, tools, liveliness), and it comes from here alone.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas.endpoints import QUERIES, TOPICS, alive, fleet_api_alive, service_stats
from schemas.interface import ANY_CELL, Query, Topic

__all__ = ["ANY_CELL", "FLEET_API_TOKEN", "Keys", "pool_stats"]

FLEET_API_TOKEN = fleet_api_alive.template  # the fleet API's liveliness token (no cell: '@fleet' matches none)


def pool_stats(role: str, pool_index: int | str) -> str:
    """A shared role's load figures, per pool member (StatsQuery -> ServiceStats); `pool_index` may be '*'."""
    return service_stats.key("", role=role, pool_index=str(pool_index))


@dataclass(frozen=True)
class Keys:
    cell: str = "cell1"

    def of(self, endpoint: Query | Topic) -> str:
        return endpoint.key(self.cell)

    def __getattr__(self, name: str) -> str:
        """`keys.arm_execute`: the key of the table's endpoint of that name, in this cell."""
        endpoint = QUERIES.get(name) or TOPICS.get(name)
        if endpoint is None:
            raise AttributeError(f"no endpoint {name!r} in schemas/endpoints.py")
        return endpoint.key(self.cell)

    def alive(self, role: str) -> str:
        """The liveliness token the process filling `role` declares."""
        return alive.key(self.cell, role)

    @property
    def alive_any(self) -> str:
        return alive.key(self.cell, "*")

    @staticmethod
    def cell_of(key: str) -> str:
        """The cell id in a key of the cell, `sonrt/<cell>/...`."""
        return key.split("/", 2)[1]
