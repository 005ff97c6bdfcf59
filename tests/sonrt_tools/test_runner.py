"""The runner's table of services (`sonrt run NAME`): every service of a cell, in start order, and the fleet
API; each entry loads that service's own setup."""

from schemas.config import DriversConfig
from sonrt_tools.runner import (
    CELL_SERVICES,
    DRIVERS,
    FLEET_API,
    SERVICES,
    SETUPS,
    available_services,
    runnable,
    with_drivers,
)


def test_the_table_runs_every_service_in_start_order_the_drivers_and_the_fleet_api():
    assert available_services() == list(SERVICES)
    assert runnable() == [*SERVICES, *DRIVERS, FLEET_API]


def test_each_entry_loads_its_own_services_setup():
    for name, load in SETUPS.items():
        setup = load()
        assert callable(setup)
        assert setup.__module__ == f"services.{name}.service"


def test_the_cell_configs_drivers_take_sim_arms_place():
    real = DriversConfig(arm="franka", camera="realsense")
    assert with_drivers(SERVICES, real) == ["franka", "realsense", *SERVICES[1:]]
    assert with_drivers(SERVICES, DriversConfig()) == list(SERVICES)
    assert with_drivers(CELL_SERVICES, real) == ["franka", "realsense", "perception", "executive"]
