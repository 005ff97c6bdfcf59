"""Sim-only tooling for benchmarks and tests: the simulator and the services' pure cores in one process,
scored against the simulator's truth. No service imports it; a real cell has no truth."""
