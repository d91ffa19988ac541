"""ArduPilot's SERVO_OUTPUT_RAW read back to motor commands (companion/link/servo_outputs.py)."""

from __future__ import annotations

import math

import pytest

from companion.link.motor_outputs import MotorOutputReader
from companion.link.servo_outputs import ardupilot_motor_map, thrust_from_throttle
from companion.vehicle import VehicleModel

PARAMS = {"SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34, "SERVO3_FUNCTION": 35, "SERVO4_FUNCTION": 36,
          "SERVO5_FUNCTION": 0, "MOT_PWM_MIN": 1000, "MOT_PWM_MAX": 2000, "RC3_MIN": 1100, "RC3_MAX": 1900,
          "MOT_SPIN_MIN": 0.15, "MOT_SPIN_MAX": 0.95, "MOT_THST_EXPO": 0.65, "MOT_BAT_V_MAX": 0.0}


def ardupilot_pwm(thrust: float, p: dict, lo: float = 1000.0, hi: float = 2000.0) -> float:
    """What ArduCopter outputs for a thrust fraction (thrust_to_actuator, apply_thrust_curve_and_volt_scaling
    with lift_max 1, output_to_pwm), written from AP_Motors_Thrust_Linearization.cpp / AP_MotorsMulticopter.cpp."""
    e = p["MOT_THST_EXPO"]
    throttle = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * thrust)) / (2.0 * e)
    actuator = p["MOT_SPIN_MIN"] + (p["MOT_SPIN_MAX"] - p["MOT_SPIN_MIN"]) * throttle
    return lo + (hi - lo) * actuator


def test_pwm_reads_back_to_the_rotor_thrust_through_the_vehicle_curve(vehicle: VehicleModel) -> None:
    m = ardupilot_motor_map(PARAMS, vehicle.rotors)
    assert not isinstance(m, str)
    fractions = (0.1, 0.35, 0.6, 0.9)
    u = m.signals([ardupilot_pwm(f, PARAMS) for f in fractions])
    assert u is not None
    for f, uk in zip(fractions, u, strict=True):
        assert vehicle.rotors.thrust_from_signal(uk) == pytest.approx(f * vehicle.rotors.max_thrust_n, rel=1e-9)


def test_the_throttle_channel_range_stands_in_without_mot_pwm(vehicle: VehicleModel) -> None:
    p = {**PARAMS, "MOT_PWM_MIN": 0, "MOT_PWM_MAX": 0}  # get_pwm_output_min/max: RC3's range then
    m = ardupilot_motor_map(p, vehicle.rotors)
    assert not isinstance(m, str) and (m.pwm_min, m.pwm_max) == (1100, 1900)
    u = m.signals([ardupilot_pwm(0.5, p, 1100, 1900)] * 4)
    assert u is not None and vehicle.rotors.thrust_from_signal(u[0]) == pytest.approx(0.5 * vehicle.rotors.max_thrust_n)


def test_idle_disarmed_and_implausible_outputs(vehicle: VehicleModel) -> None:
    m = ardupilot_motor_map(PARAMS, vehicle.rotors)
    assert not isinstance(m, str)
    assert m.signals([1000, 0, 1100, 1150]) == [0.0, 0.0, 0.0, 0.0]  # below MOT_SPIN_MIN, no pulses: no thrust
    assert m.signals([1500, 1500, 1500, 2300]) is None  # not a PWM of this range
    assert thrust_from_throttle(1.0, 0.65) == pytest.approx(1.0) and thrust_from_throttle(0.5, 0.0) == 0.5
    assert thrust_from_throttle(-1.0, 0.65) == 0.0  # far below MOT_SPIN_MIN: none (the quadratic would say 0.3)


def test_refusals_name_the_missing_parameter(vehicle: VehicleModel) -> None:
    assert "Motor3" in ardupilot_motor_map({**PARAMS, "SERVO3_FUNCTION": 0}, vehicle.rotors)
    assert "SERVO1 and SERVO5" in ardupilot_motor_map({**PARAMS, "SERVO5_FUNCTION": 33}, vehicle.rotors)
    missing = {k: v for k, v in PARAMS.items() if k != "MOT_THST_EXPO"}
    assert "MOT_THST_EXPO" in ardupilot_motor_map(missing, vehicle.rotors)


def test_the_reader_on_the_ardupilot_profile_reads_its_parameters_and_notes_battery_compensation(
        vehicle: VehicleModel) -> None:
    r = MotorOutputReader(vehicle.rotors)
    names = r.set_profile("ardupilot")
    assert "SERVO1_FUNCTION" in names and "MOT_THST_EXPO" in names and "PWM_MAIN_FUNC1" not in names
    for k, v in {**PARAMS, "MOT_BAT_V_MAX": 16.8}.items():
        assert r.on_param(k, float(v), 9, bytewise=False)
    line = r.decide()
    assert line.startswith("motor outputs: ArduPilot SERVO_OUTPUT_RAW") and "MOT_BAT_V_MAX" in line
    u, note = r.signals([ardupilot_pwm(0.4, PARAMS)] * 4)
    assert note is None and u is not None and len(u) == 4
