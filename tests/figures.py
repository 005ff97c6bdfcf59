"""Figures the tests measure on the way (build and recovery times, fuzzing counts): printed at the end of
the run (tests/conftest.py), so that every run of the suite reports them."""

FIGURES: dict[str, str] = {}
