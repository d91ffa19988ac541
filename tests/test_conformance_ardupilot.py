"""The ArduCopter-like core against ArduPilot's own tests (docs/design/conformance.md): each test
names the upstream file it takes its numbers from.

- ``libraries/AP_Math/tests/test_sqrt_controller.cpp``: sqrt_controller and inv_sqrt_controller;
- ``libraries/AP_Motors/examples/expo_inverse_test``: the thrust curve's round trip (the example
  prints the largest error; here it is asserted).
"""

from __future__ import annotations

import itertools
import math

import pytest

from sitl.autopilot.ardupilot_control import (
    actuator_to_thrust,
    inv_sqrt_controller,
    sqrt_controller,
    thrust_to_actuator,
)


@pytest.mark.parametrize(("error", "p", "limit", "dt", "expected"), [
    (5.0, 0.1, 1.0, 0.2, 0.5),
    (-5.0, 0.1, 1.0, 0.2, -0.5),
    (5.0, 0.2, 1.0, 0.2, 1.0),
    (0.0, 0.1, 1.0, 0.2, 0.0),
    (0.0, 0.0, 0.0, 0.0, 0.0),
])
def test_sqrt_controller_matches_ardupilots_test_cases(error: float, p: float, limit: float, dt: float,
                                                        expected: float) -> None:
    """test_sqrt_controller.cpp: sqrt_controller(error, p, second_order_limit, dt)."""
    assert sqrt_controller(error, p, limit, dt) == pytest.approx(expected, abs=1e-6)


@pytest.mark.parametrize(("error", "p", "limit"), [(5.0, 0.1, 1.0), (-5.0, 0.1, 1.0), (5.0, 0.2, 1.0),
                                                   (80.0, 0.5, 2.0), (-300.0, 0.5, 2.0), (40.0, 0.0, 3.0),
                                                   (0.7, 3.0, 0.0)])
def test_inv_sqrt_controller_gives_the_error_back(error: float, p: float, limit: float) -> None:
    """test_sqrt_controller.cpp: inv_sqrt_controller(sqrt_controller(e, p, limit, 0), p, limit) = e,
    in the linear region and beyond it (the square-root branch), for p = 0 and for no limit."""
    out = sqrt_controller(error, p, limit, 0.0)
    assert inv_sqrt_controller(out, p, limit) == pytest.approx(error, rel=1e-9, abs=1e-9)


def test_sqrt_controller_is_linear_near_zero_and_a_square_root_beyond_limit_over_p_squared() -> None:
    p, limit = 0.5, 2.0  # linear up to 8
    assert sqrt_controller(8.0, p, limit, 0.0) == pytest.approx(4.0)
    assert sqrt_controller(80.0, p, limit, 0.0) == pytest.approx((2 * 2.0 * (80.0 - 4.0)) ** 0.5)
    assert sqrt_controller(1.0, p, limit, 0.1) == pytest.approx(0.5)  # |e| / dt = 10 does not bind
    assert sqrt_controller(1.0, 50.0, 0.0, 0.01) == pytest.approx(50.0)  # 1 / 0.01 = 100 does not bind
    assert sqrt_controller(1.0, 500.0, 0.0, 0.01) == pytest.approx(100.0)  # it binds


def test_thrust_curve_round_trip_over_every_expo_and_thrust() -> None:
    """expo_inverse_test: MOT_THST_EXPO -1..1 and thrust 0..1 in steps of 0.01 (MOT_SPIN_MIN 0.15,
    MOT_SPIN_MAX 0.95, ArduCopter's defaults): actuator_to_thrust(thrust_to_actuator(t)) = t; the
    largest error measured is 8e-15, asserted at 1e-9."""
    worst = 0.0
    for ie in range(-100, 101):
        e = ie / 100.0
        for it in range(101):
            t = it / 100.0
            a = thrust_to_actuator(t, e, 0.15, 0.95)
            assert 0.15 - 1e-12 <= a <= 0.95 + 1e-12
            worst = max(worst, abs(actuator_to_thrust(a, e, 0.15, 0.95) - t))
    assert worst < 1e-9


# -- GUIDED_NOGPS's attitude path and the mixer's THR_MIX (ArduCopter's code, no upstream vectors) ----------


def _guided_nogps(version: str = "4.6", fault: object = None) -> tuple[object, object, object, float]:
    """The ArduCopter-like core at 5 m in GUIDED_NOGPS with the companion's parameter files, over a plant
    without ground and with ``fault`` (a FaultSchedule): (core, plant, state, hover throttle)."""
    from companion.vehicle import FIRMWARE_PARAMS, load_vehicle
    from sitl.bridge.personality import ardupilot
    from sitl.plant.jsbsim_engine import make_plant

    ap = FIRMWARE_PARAMS / "ardupilot"
    veh = load_vehicle()
    p = ardupilot(version)
    params = p.make_params(veh, [ap / "companion_guided.parm", ap / "sitl_no_rc.parm"])
    core = p.make_core(veh, params)
    plant = make_plant("native", veh, faults=fault, ground_z_m=None)
    s = plant.initial_state(position_m=(0.0, 0.0, 5.0))
    core.start_airborne(0.0, s, 1e-3)
    core.set_mode(0.0, 20)
    return core, plant, s, params.get("MOT_THST_HOVER")


def test_zero_rate_targets_hold_the_integrated_attitude_under_a_step_disturbance_torque() -> None:
    """input_rate_bf_roll_pitch_yaw_rads integrates the rate targets into the attitude target and
    attitude_controller_run_quat holds it: a 0.8 N thrust bias on rotor 1 from 1 s (a roll and pitch
    torque step) with the companion sending zero rates. Measured: mean tilt 0.52 deg before, 0.43 deg
    from 3 to 5 s, peak 1.3 deg; a loop on rates alone (the PX4 core in OFFBOARD, the same disturbance)
    is left 4.5 deg off. Asserted: within 0.5 deg of the tilt before, peak under 2.5 deg."""
    from companion.rotation import quat_to_euler
    from sitl.autopilot.core import Setpoint
    from sitl.plant.faults import FaultSchedule, Profile, RotorFault

    fault = FaultSchedule([RotorFault(rotor=1, bias_n=0.8, profile=Profile(start_s=1.0))])
    core, plant, s, hover = _guided_nogps(fault=fault)
    before, after, peak = [], [], 0.0
    for k in range(5000):
        t = k * 1e-3
        core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.0, 0.0, 0.0)))  # type: ignore[attr-defined]
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)  # type: ignore[attr-defined]
        roll, pitch, _ = quat_to_euler(s.attitude_q)  # type: ignore[attr-defined]
        tilt = math.degrees(math.hypot(roll, pitch))
        before += [tilt] if 0.5 <= t < 1.0 else []
        after += [tilt] if t >= 3.0 else []
        peak = max(peak, tilt) if t >= 1.0 else peak
    assert abs(sum(after) / len(after) - sum(before) / len(before)) < 0.5 and peak < 2.5


def test_thr_mix_lets_the_collective_rise_for_roll_authority_at_low_throttle() -> None:
    """get_throttle_avg_max with ATC_THR_MIX_MAX 0.5 (in flight) against MIN 0.1 (landed), hover 0.35,
    throttle 0.05 and a roll demand of 0.4: with 0.1 the mixer may average at most 0.08, so it scales the
    roll to 0.16; with 0.5 the collective rises to 0.2 and the whole 0.4 of roll is given."""
    from companion.vehicle import load_vehicle
    from sitl.autopilot.ardupilot_control import MotorsMatrix, throttle_avg_max

    m = MotorsMatrix(load_vehicle())
    m.spool = 1.0
    realised = {}
    for mix in (0.1, 0.5):
        m.output(True, 0.4, 0.0, 0.0, 0.05, 1e-3, throttle_avg_max(0.05, mix, 0.35))
        t = m.thrust_out
        realised[mix] = (sum(t) / len(t), max(t) - min(t))
    assert realised[0.1] == pytest.approx((0.08, 0.16), abs=1e-9)
    assert realised[0.5] == pytest.approx((0.2, 0.4), abs=1e-9)


def test_in_guided_flight_the_throttle_mix_slews_up_to_thr_mix_max() -> None:
    """Copter::update_throttle_mix in an autopilot-throttle mode, flying: the mix goes to ATC_THR_MIX_MAX
    at 2/s (update_throttle_rpy_mix), from its 0.1 floor: 0.5 after 0.2 s."""
    from sitl.autopilot.core import Setpoint

    core, plant, s, hover = _guided_nogps()
    core.throttle_mix = 0.1  # type: ignore[attr-defined]
    for k in range(300):
        t = k * 1e-3
        core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.0, 0.0, 0.0)))  # type: ignore[attr-defined]
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)  # type: ignore[attr-defined]
    assert core.throttle_mix == pytest.approx(0.5)  # type: ignore[attr-defined]


@pytest.mark.parametrize("version, at_north", [("4.6", False), ("4.5.1", True)])
def test_before_4_5_2_guid_timeout_levels_at_north(version: str, at_north: bool) -> None:
    """PR #26407 (4.5.2): angle_control_run's timeout levels at the current yaw; 4.5.1 and earlier
    initialise the attitude quaternion (north). Yawed at 0.5 rad/s for 1 s, then silent."""
    from sitl.autopilot.core import Setpoint

    core, plant, s, hover = _guided_nogps(version)
    for k in range(2000):
        t = k * 1e-3
        if t < 1.0:
            core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.0, 0.0, 0.5)))  # type: ignore[attr-defined]
        s = plant.step_rotor(s, core.step(t, s, 1e-3), 1e-3)  # type: ignore[attr-defined]
    assert (core.level_yaw_rad == 0.0) is at_north  # type: ignore[attr-defined]


def test_the_main_loop_runs_at_sched_loop_rate_on_the_physics_clock() -> None:
    """SCHED_LOOP_RATE 400 Hz on 1 ms steps: the loop runs at t = 0, 3, 5, 8, 10 ... ms (2 or 3 ms apart,
    400 runs a second), and the motor signals hold between runs."""
    from sitl.autopilot.core import Setpoint

    core, _plant, s, hover = _guided_nogps()
    runs, last = [], None
    for k in range(1000):
        t = k * 1e-3
        core.offboard_setpoint(Setpoint(t, "rates", hover, rates=(0.1 * math.sin(40 * t), 0.0, 0.0)))  # type: ignore[attr-defined]
        u = list(core.step(t, s, 1e-3))  # type: ignore[attr-defined]
        if u != last:
            runs.append(k)
        last = u
    assert 395 <= len(runs) <= 401
    assert {b - a for a, b in itertools.pairwise(runs)} <= {2, 3}


def test_the_companions_rates_cancel_arducopters_hold_of_their_integral() -> None:
    """control/autopilot_target.py against ardupilot_attitude.py: the target 2 deg of roll and 4 deg of
    yaw off the vehicle, the cascade asking for (0.2, 0, 0) rad/s. Sent as they are, ArduCopter's rate
    loop gets about 0.2 + 4.5 x 0.035 = 0.36 rad/s of roll and 0.31 of yaw; with the correction it gets
    the 0.2 asked for, to the 0.02 rad/s (measured 0.020 on pitch) that ArduPilot's split into
    thrust-vector and heading errors and its rotated feed-forward leave at this size (it grows with the
    error, which decays at ATC_ANG_*_P in flight)."""
    from companion.control.autopilot_target import rates_cancelling_target_hold, rotation_vector
    from companion.rotation import euler_to_quat
    from sitl.autopilot.ardupilot_attitude import AttitudeControl

    q_body = euler_to_quat(0.05, -0.1, 0.3)
    q_target = euler_to_quat(0.05 + math.radians(2.0), -0.1, 0.3 + math.radians(4.0))
    asked = (0.2, 0.0, 0.0)
    seen = {}
    for cancel in (False, True):
        att = AttitudeControl()
        att.accel_max = (0.0, 0.0, 0.0)  # companion_guided.parm's linear law (ATC_ACCEL_*_MAX 0)
        att.q_target = q_target
        sent = rates_cancelling_target_hold(asked, q_body, att.q_target, att.angle_p) if cancel else asked
        att.input_rate_bf(sent, 2.5e-3)
        seen[cancel] = att.run_quat(q_body, (0.0, 0.0, 0.0), 2.5e-3)
    assert seen[False][0] > 0.33 and abs(seen[False][2]) > 0.28
    assert seen[True] == pytest.approx(asked, abs=0.025)
    e0 = rotation_vector(q_target, q_body)
    assert math.hypot(*e0) == pytest.approx(math.radians(math.hypot(2.0, 4.0)), rel=0.05)
