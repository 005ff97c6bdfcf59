"""The settings: one default each, read from the environment, refused when malformed, and the table in
docs/settings.md is the one the classes give."""

from pathlib import Path

import pytest
from pydantic import ValidationError

from schemas.settings import (
    BusSettings,
    ExecutiveSettings,
    Policy,
    RealsenseSettings,
    SimSettings,
    settings_table,
    unknown_variables,
)

SETTINGS_DOC = Path(__file__).resolve().parents[2] / "docs" / "settings.md"


def test_the_settings_table_in_the_docs_is_current():
    text = SETTINGS_DOC.read_text()
    start = text.index("-->\n", text.index("<!-- settings:")) + 4
    end = text.index("<!-- /settings -->")
    assert text[start:end].strip() == settings_table(), "run `sonrt settings` and paste its table into docs/settings.md"


def test_settings_come_from_the_environment_over_the_defaults(monkeypatch):
    monkeypatch.setenv("SONRT_ZENOH_CONNECT", "tcp/10.0.0.2:7447, tcp/10.0.0.3:7447")
    monkeypatch.setenv("SONRT_SIM_RGB_NOISE", "3.5")
    monkeypatch.setenv("SONRT_ON_DRIFT", "fail")
    assert BusSettings().zenoh_connect == ["tcp/10.0.0.2:7447", "tcp/10.0.0.3:7447"]
    assert SimSettings().rgb_noise == 3.5 and SimSettings().depth_noise == 0.0024
    assert ExecutiveSettings().policy == Policy(on_drift="fail")


@pytest.mark.parametrize(
    "name, value",
    [("SONRT_SIM_RGB_NOISE", "loud"), ("SONRT_ON_DRIFT", "shrug"), ("SONRT_API_PORT", "70000"), ("SONRT_CELL", "a/b")],
)
def test_a_malformed_setting_is_refused_with_its_name(monkeypatch, name, value):
    monkeypatch.setenv(name, value)
    with pytest.raises(ValidationError):
        (SimSettings if "SIM" in name else BusSettings if name == "SONRT_CELL" else ExecutiveSettings)()


def test_a_misspelt_variable_is_found():
    assert unknown_variables({"SONRT_SIM_RGBNOISE": "2", "SONRT_CELL": "c", "HOME": "/root"}) == ["SONRT_SIM_RGBNOISE"]


def test_the_ideal_camera_is_the_defaults_without_noise():
    ideal = SimSettings.ideal()
    assert (ideal.depth_noise, ideal.rgb_noise, ideal.depth_hole_fraction, ideal.lighting_variation) == (0, 0, 0, 0)
    assert ideal.timestep == SimSettings().timestep


def test_a_camera_exposed_longer_than_its_frame_period_is_refused(monkeypatch):
    monkeypatch.setenv("SONRT_SIM_CAMERA_EXPOSURE_S", "0.05")  # the simulator's 30 fps stream: 33 ms frames
    with pytest.raises(ValidationError, match="does not fit a frame period"):
        SimSettings()
    with pytest.raises(ValidationError, match="does not fit a frame period"):
        RealsenseSettings(fps=90, exposure_s=0.02)
    assert RealsenseSettings(fps=30, exposure_s=0.02).exposure_s == 0.02
