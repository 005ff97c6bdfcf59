"""The camera conformance suite (tests/contract/camera) against the RealSense driver playing back a
recording of the simulated camera: its tests, run here on this package's `camera_node` (conftest.py)."""

from tests.contract.camera.test_camera_contract import *  # noqa: F403  (the suite's tests and fixtures)
