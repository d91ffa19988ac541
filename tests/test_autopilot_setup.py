"""What the companion takes from the autopilot's parameters at start (companion/autopilot_setup.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from companion.autopilot_setup import AutopilotSetup
from companion.control.derive import for_vehicle
from companion.control.gains import CONTROLLERS_DIR, load_gains
from companion.control_step import ControlStep
from companion.estimation.factory import make_estimator
from companion.link.motor_outputs import MotorOutputReader
from companion.vehicle import VehicleModel


def _setup(vehicle: VehicleModel) -> tuple[AutopilotSetup, ControlStep, list[str]]:
    g = load_gains(CONTROLLERS_DIR / "rates/ftc_thrust_axis_eso.toml")
    ctl = ControlStep(for_vehicle(g, vehicle), vehicle, "rates", make_estimator("box_ls_track", vehicle))
    logs: list[str] = []
    return AutopilotSetup("auto", g, vehicle, ctl.cascade, MotorOutputReader(vehicle.rotors), "auto",
                          logs.append), ctl, logs


def test_ardupilot_rate_caps_lower_the_rates_stage_limits_and_zero_means_none(vehicle: VehicleModel) -> None:
    setup, ctl, _ = _setup(vehicle)
    link = SimpleNamespace(profile="ardupilot")
    before = ctl.cascade.gains.rate_max_rad_s
    assert setup.on_param_value(link, "ATC_RATE_R_MAX", 90.0, 4) is None
    assert setup.on_param_value(link, "ATC_RATE_P_MAX", 0.0, 4) is None  # disabled: no cap
    assert setup.on_param_value(link, "ATC_RATE_Y_MAX", 10_000.0, 4) is None  # above ours: ours stays
    after = ctl.cascade.gains.rate_max_rad_s
    assert after[0] == pytest.approx(min(before[0], math.radians(90.0)))
    assert after[1] == before[1] and after[2] == before[2]


def test_guid_options_without_bit_3_refuses_and_px4_rate_max_sets_the_limit(vehicle: VehicleModel) -> None:
    setup, ctl, logs = _setup(vehicle)
    assert setup.on_param_value(SimpleNamespace(profile="ardupilot"), "GUID_OPTIONS", 0.0, 9) == 2
    assert "GUID_OPTIONS bit 3" in logs[-1]
    assert setup.on_param_value(SimpleNamespace(profile="ardupilot"), "GUID_OPTIONS", 8.0, 9) is None
    assert setup.guid_options_ok
    setup.on_param_value(SimpleNamespace(profile="px4"), "MC_PITCHRATE_MAX", 120.0, 9)
    assert ctl.cascade.gains.rate_max_rad_s[1] == pytest.approx(math.radians(120.0))
