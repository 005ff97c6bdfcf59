"""The runner's table of services (`sonrt run NAME`): every service of a cell, in start order, and the fleet
API; each entry loads that service's own setup."""

from sonrt_tools.runner import DRIVERS, FLEET_API, SERVICES, SETUPS, available_services, runnable


def test_the_table_runs_every_service_in_start_order_the_drivers_and_the_fleet_api():
    assert available_services() == list(SERVICES)
    assert runnable() == [*SERVICES, *DRIVERS, FLEET_API]


def test_each_entry_loads_its_own_services_setup():
    for name, load in SETUPS.items():
        setup = load()
        assert callable(setup)
        assert setup.__module__ == f"services.{name}.service"
