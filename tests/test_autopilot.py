"""The PX4-like autopilot core without sockets."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from companion.vehicle import VehicleModel
from sitl.autopilot.core import AutopilotCore, Setpoint, decode_custom_mode, encode_custom_mode
from sitl.autopilot.params import ParamError, ParamStore, load_qgc_params
from sitl.plant import Plant

DT = 1e-3


def make(vehicle: VehicleModel, **params: float) -> tuple[AutopilotCore, Plant, object]:
    ps = ParamStore()
    ps.set("THR_MDL_FAC", vehicle.rotors.thr_mdl_fac)
    ps.set("MPC_THR_HOVER", vehicle.total_mass_kg * vehicle.gravity_m_s2 / (4 * vehicle.rotors.max_thrust_n))
    for k, v in params.items():
        ps.set(k, v)
    core = AutopilotCore(vehicle, ps)
    plant = Plant(vehicle, arm_motion_enabled=False)
    state = plant.initial_state(motor_signal=(0.0,) * 4)
    return core, plant, state


def fly(core, plant, state, t0, seconds, sp_fn=None, every=4):
    n = round(seconds / DT)
    t = t0
    for k in range(n):
        t = t0 + k * DT
        if sp_fn is not None and k % every == 0:
            core.offboard_setpoint(sp_fn(t))
        u = core.step(t, state, DT)
        state = plant.step_rotor(state, u, DT)
    return state, t + DT


def offboard_armed(vehicle, thrust=0.62, **params):
    core, plant, s = make(vehicle, **params)
    sp = lambda t: Setpoint(t, "rates", thrust, rates=(0.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, 0.0, 0.2, sp)
    assert core.set_mode(t, 6, 0)[0]
    assert core.arm(t, True, False)[0]
    s, t = fly(core, plant, s, t, 1.5, sp)
    return core, plant, s, t


def test_custom_mode_layout() -> None:
    assert encode_custom_mode(6, 0) == 393216
    assert encode_custom_mode(4, 3) == 50593792
    assert encode_custom_mode(4, 6) == 100925440
    assert decode_custom_mode(100925440) == (4, 6)


def test_rate_controller_tracks_a_rate_step(vehicle: VehicleModel) -> None:
    core, plant, s, t = offboard_armed(vehicle)
    hover = core.params.get("MPC_THR_HOVER")
    step = lambda tt: Setpoint(tt, "rates", hover, rates=(1.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, t, 0.3, step)
    p = s.body_rates_rad_s[0]
    assert p == pytest.approx(1.0, abs=0.1)  # PX4 default gains reach the 1 rad/s step in < 0.3 s
    assert abs(s.body_rates_rad_s[1]) < 0.1 and abs(s.body_rates_rad_s[2]) < 0.1


def test_hover_at_the_thrust_the_curve_predicts(vehicle: VehicleModel) -> None:
    core, plant, s, t = offboard_armed(vehicle)
    hover = vehicle.total_mass_kg * vehicle.gravity_m_s2 / (4 * vehicle.rotors.max_thrust_n)  # linear: 0.49
    assert hover == pytest.approx(0.4905)
    sp = lambda tt: Setpoint(tt, "rates", hover, rates=(0.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, t, 0.5, sp)  # motors settle
    vz0 = s.velocity_m_s[2]
    s, t = fly(core, plant, s, t, 1.0, sp)
    assert abs(s.velocity_m_s[2] - vz0) < 0.02  # no vertical acceleration at that thrust


def test_thrust_curve_is_inverted_in_the_output_driver(vehicle: VehicleModel) -> None:
    import dataclasses

    v = dataclasses.replace(vehicle, rotors=dataclasses.replace(vehicle.rotors, thr_mdl_fac=0.5))
    core, _, _ = make(v)
    for rel in (0.1, 0.5, 0.9):
        u = core.mixer.signal(rel)
        assert v.rotors.thrust_from_signal(u) / v.rotors.max_thrust_n == pytest.approx(rel, abs=1e-9)


def test_auto_disarm_without_take_off(vehicle: VehicleModel) -> None:
    core, plant, s = make(vehicle, COM_DISARM_PRFLT=2.0)
    s, t = fly(core, plant, s, 0.0, 0.1)
    assert core.arm(t, True, False)[0]  # Hold, on the ground: allowed
    s, t = fly(core, plant, s, t, 1.9)
    assert core.armed
    s, t = fly(core, plant, s, t, 0.2)
    assert not core.armed
    assert any("no take-off" in e.text for e in core.events)


def test_offboard_setpoints_act_only_in_offboard(vehicle: VehicleModel) -> None:
    core, plant, s = make(vehicle)
    sp = lambda t: Setpoint(t, "rates", 0.9, rates=(2.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, 0.0, 0.2, sp)
    assert core.arm(t, True, False)[0]  # armed in Hold, setpoints streaming
    s, t = fly(core, plant, s, t, 0.5, sp)
    assert s.position_m[2] < 0.05 and abs(s.body_rates_rad_s[0]) < 0.05  # Hold idles on the ground


def test_failsafe_disarm_and_return_of_the_signal(vehicle: VehicleModel) -> None:
    core, plant, s, t = offboard_armed(vehicle, COM_OBL_RC_ACT=5)
    s, t = fly(core, plant, s, t, 1.05)  # no setpoints for > COM_OF_LOSS_T
    assert core.nav_state == "AUTO_LOITER" and core.user_mode == "OFFBOARD"
    sp = lambda tt: Setpoint(tt, "rates", 0.49, rates=(0.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, t, 0.1, sp)
    assert core.nav_state == "OFFBOARD"  # the fallback ends when the signal returns


def test_params_load_from_a_qgc_file(tmp_path: Path) -> None:
    f = tmp_path / "x.params"
    f.write_text("# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n"
                 "1\t1\tCOM_OF_LOSS_T\t0.5\t9\n1\t1\tCOM_OBL_RC_ACT\t4\t6\n")
    ps = ParamStore()
    assert load_qgc_params(ps, f) == ["COM_OF_LOSS_T", "COM_OBL_RC_ACT"]
    assert ps["COM_OF_LOSS_T"] == 0.5 and ps["COM_OBL_RC_ACT"] == 4
    f.write_text("1\t1\tCOM_OF_LOSS_T\t99\t9\n")
    with pytest.raises(ParamError, match=r"x\.params: COM_OF_LOSS_T: 99 is outside"):
        load_qgc_params(ps, f)
    f.write_text("1\t1\tCOM_OBL_RC_ACT\t4\t9\n")
    with pytest.raises(ParamError, match="type 9 but the parameter is type 6"):
        load_qgc_params(ps, f)
    assert ps["COM_OF_LOSS_T"] == 0.5  # a refused value leaves the old one


def test_param_store_rules() -> None:
    ps = ParamStore()
    with pytest.raises(ParamError, match="unknown"):
        ps.set("NOPE", 1)
    with pytest.raises(ParamError, match="whole numbers"):
        ps.set("COM_OBL_RC_ACT", 1.5)
    with pytest.raises(ParamError, match="finite"):
        ps.set("COM_OF_LOSS_T", math.nan)
    assert ps.set("MC_ROLLRATE_P", 0.1) == pytest.approx(0.1, abs=1e-7)  # stored as float32


def test_rate_controller_scales_p_i_d_by_k_once_as_px4() -> None:
    """MC_*RATE_K multiplies P, I and D once (MulticopterRateControl::parameters_updated); the
    integrator already holds K * I, so it is not multiplied again (docs/design/px4_core.md 2.1)."""
    from sitl.autopilot.control import RateControl

    store = ParamStore()
    store.set("MC_ROLLRATE_K", 2.0)
    rc = RateControl()
    rc.set_gains(store)
    e, dt, n = 0.1, 0.001, 1000
    for _ in range(n):
        tau = rc.update((0.0, 0.0, 0.0), (e, 0.0, 0.0), (0.0, 0.0, 0.0), dt, landed=False)
    f = 1.0 - (e / rc.I_REDUCTION_RATE) ** 2  # PX4's integrator reduction at large errors
    integral = 2.0 * rc.I[0] * e * dt * n * f
    assert rc.integral[0] == pytest.approx(integral, rel=1e-9)
    # the last step's torque uses the integrator before its update
    assert tau[0] == pytest.approx(2.0 * rc.P[0] * e + integral * (n - 1) / n, rel=1e-9)


@pytest.mark.parametrize(("action", "expected"), [(0, "AUTO_RTL"), (1, "AUTO_RTL"), (2, "AUTO_RTL"), (3, "AUTO_RTL"),
                                                  (4, "AUTO_LAND"), (5, "AUTO_LOITER")])
def test_offboard_loss_without_manual_control_falls_through_to_rtl_as_px4(vehicle: VehicleModel, action: int,
                                                                         expected: str) -> None:
    """failsafe.cpp checkModeFallback (v1.15/v1.16, modeCanRun counting mode_req_manual_control):
    COM_OBL_RC_ACT 0/1/2 (Position, Altitude, Stabilized) need sticks; with none they fall to RTL,
    and PX4 says why. 3, 4 and 5 are taken as they are."""
    core, plant, s, t = offboard_armed(vehicle, COM_OBL_RC_ACT=action)
    s, t = fly(core, plant, s, t, 1.05)
    assert core.nav_state == expected and core.user_mode == "OFFBOARD"
    said = " ".join(text for _, text in core.outbox)
    if action <= 2:
        assert "No offboard signal, No manual control input" in said


def test_offboard_loss_with_sticks_present_takes_position_mode(vehicle: VehicleModel) -> None:
    """COM_RC_IN_MODE 1 (MAVLink sticks) and MANUAL_CONTROL arriving: Position mode can run."""
    core, plant, s, t = offboard_armed(vehicle, COM_OBL_RC_ACT=0, COM_RC_IN_MODE=1)
    for k in range(21):
        core.manual_control(t + 0.05 * k)
        s, _ = fly(core, plant, s, t + 0.05 * k, 0.05)
    assert core.nav_state == "POSCTL"


def test_a_switch_to_position_mode_without_sticks_is_refused_with_px4s_message(vehicle: VehicleModel) -> None:
    core, plant, s = make(vehicle)
    s, t = fly(core, plant, s, 0.0, 0.1)
    ok, why = core.set_mode(t, 3, 0)
    assert not ok and why == "Switching to mode 'Position control' is currently not possible: No manual control input"
    assert core.nav_state == "AUTO_LOITER"
    assert not core.set_mode(t, 2, 0)[0] and not core.set_mode(t, 7, 0)[0]  # Altitude, Stabilized
    core2, _, _ = make(vehicle, COM_RC_IN_MODE=1)
    core2.manual_control(t)
    assert core2.set_mode(t, 3, 0)[0]


def test_rtl_climbs_to_the_return_altitude_before_it_returns(vehicle: VehicleModel) -> None:
    """rtl_direct.cpp: from 2 m away and about 5 m up, with RTL_RETURN_ALT 10 m, the vehicle first climbs
    to 10 m above home where it is, then flies home at that altitude, then lands there."""
    core, plant, s = make(vehicle, RTL_RETURN_ALT=10.0, COM_OBL_RC_ACT=3)
    sp = lambda t: Setpoint(t, "rates", 0.62, rates=(0.0, 0.0, 0.0))  # noqa: E731
    s, t = fly(core, plant, s, 0.0, 0.2, sp)
    assert core.set_mode(t, 6, 0)[0] and core.arm(t, True, False)[0]
    s, t = fly(core, plant, s, t, 1.0, sp)
    s = s._replace(position_m=(2.0, 0.0, s.position_m[2]))  # displaced from home, as after a flight
    s, t = fly(core, plant, s, t, 1.05)
    assert core.nav_state == "AUTO_RTL" and core.rtl_alt == pytest.approx(10.0)
    track = []
    for _ in range(60):
        s, t = fly(core, plant, s, t, 0.25)
        track.append((s.position_m[0], s.position_m[2], core.rtl_phase))
    climbing = [p for p in track if p[2] == "climb"]
    assert climbing and all(abs(x - 2.0) < 0.3 for x, _, _ in climbing)  # straight up first
    first_return = next(p for p in track if p[2] != "climb")
    assert first_return[1] > 9.4  # it left only near the return altitude
    assert any(p[2] == "land" for p in track) or core.nav_state == "AUTO_LAND"
