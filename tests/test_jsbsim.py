"""JSBSim as a second rigid-body engine and a cross-check of ours."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from companion.vehicle import VehicleModel
from sitl.harness.crosscheck import run_crosscheck
from sitl.plant.jsbsim_engine import JsbsimPlant, make_plant


def test_crosscheck_with_the_arm_agrees_within_1mm_and_005deg(vehicle: VehicleModel) -> None:
    res = run_crosscheck(vehicle, duration_s=10.0, dt_s=1e-3, arm=True)
    assert res.max_position_error_m < 1e-3
    assert res.max_attitude_error_deg < 0.05
    assert res.distance_flown_m > 1.0 and res.max_tilt_deg > 2.0  # it did manoeuvre


def test_crosscheck_without_the_arm(vehicle: VehicleModel) -> None:
    # a larger manoeuvre (20 deg, 67 m); JSBSim's first-order rotational-rate integration
    # limits the agreement to a few mm over 10 s
    res = run_crosscheck(vehicle, duration_s=10.0, dt_s=1e-3, arm=False)
    assert res.max_position_error_m < 1e-2
    assert res.max_attitude_error_deg < 0.01


def test_jsbsim_engine_hovers_and_rests_on_the_ground(vehicle: VehicleModel) -> None:
    plant = make_plant("jsbsim", vehicle, arm_enabled=False)
    assert isinstance(plant, JsbsimPlant)
    try:
        s = plant.initial_state(motor_signal=(0.0,) * 4)
        for _ in range(500):  # motors off on the ground: nothing moves
            s = plant.step_rotor(s, (0.0,) * 4, 1e-3)
        assert s.position_m == (0.0, 0.0, 0.0) and s.landed
        u = vehicle.rotors.signal_from_thrust(plant.mass_kg * 9.81 / 4 * 1.3)
        for _ in range(1000):  # 30 % more thrust than weight: take-off
            s = plant.step_rotor(s, (u,) * 4, 1e-3)
        assert s.position_m[2] > 0.5 and not s.landed
        z_up = s.position_m[2]
        hover = vehicle.rotors.signal_from_thrust(plant.mass_kg * 9.81 / 4)
        for _ in range(400):  # let the motors settle to hover thrust (tau = 30 ms)
            s = plant.step_rotor(s, (hover,) * 4, 1e-3)
        v0 = s.velocity_m_s[2]
        for _ in range(1000):
            s = plant.step_rotor(s, (hover,) * 4, 1e-3)
        assert abs(s.velocity_m_s[2] - v0) < 1e-3  # hover thrust: no vertical acceleration
        assert s.position_m[2] > z_up
        assert math.hypot(*s.position_m[:2]) < 1e-6
    finally:
        plant.close()


def test_jsbsim_refuses_the_coupled_arm_clearly(vehicle: VehicleModel) -> None:
    with pytest.raises(ValueError, match="lumped"):
        make_plant("jsbsim", vehicle, coupling="coupled")
    with pytest.raises(ValueError, match="unknown engine"):
        make_plant("ode45", vehicle)


def test_crosscheck_cli_prints_one_json_object() -> None:
    out = subprocess.run([sys.executable, "-m", "sitl.cli", "crosscheck", "--json", "--duration", "2"],
                         capture_output=True, text=True, timeout=120, check=True)
    data = json.loads(out.stdout)
    for key in ("max_position_error_m", "max_attitude_error_deg", "duration_s", "dt_s"):
        assert key in data
    assert data["duration_s"] == 2.0 and data["max_position_error_m"] < 1e-3
