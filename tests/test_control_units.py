"""Unit tests of the control math."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import ConfigError
from companion.control.allocation import QuadXAllocator
from companion.control.common import eso_step, extract_thrust_attitude, fal, measure, sig
from companion.control.factory import make_controller
from companion.control.gains import CONTROLLERS_DIR, load_gains
from companion.rotation import euler_to_quat, quat_to_matrix
from companion.trajectory import Hover
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel

finite = st.floats(min_value=-50.0, max_value=50.0)


@given(finite, st.floats(min_value=0.05, max_value=3.0))
def test_sig_is_odd_and_matches_its_definition(x: float, a: float) -> None:
    assert sig(-x, a) == -sig(x, a)
    assert sig(x, a) == pytest.approx(abs(x) ** a * (1 if x > 0 else -1 if x < 0 else 0))


def test_sig_at_zero_is_zero_for_small_exponents() -> None:
    assert sig(0.0, 0.2) == 0.0
    assert sig(0.0, 1.2) == 0.0


@given(finite)
def test_fal_is_odd(e: float) -> None:
    assert fal(-e, 0.5, 0.3) == pytest.approx(-fal(e, 0.5, 0.3))


@pytest.mark.parametrize("zeta", [0.25, 0.5, 0.9])
def test_fal_is_continuous_at_the_linear_zone_edge(zeta: float) -> None:
    v = 0.3
    for edge in (v, -v):
        inside = fal(edge * (1 - 1e-12), zeta, v)
        outside = fal(edge * (1 + 1e-12), zeta, v)
        assert inside == pytest.approx(outside, rel=1e-9)
        assert outside == pytest.approx(math.copysign(v**zeta, edge))


def test_ntsm_is_nonsingular_at_zero_velocity_error(vehicle: VehicleModel) -> None:
    # e2 = 0 exactly: N = (mu/gamma)|e2|^(mu-1) = 0 and sig^(2-mu)(0) = 0; the control stays finite
    ctrl = make_controller(CONTROLLERS_DIR / "paper/ftc.toml", vehicle)
    m = measure(0.0, (0.1, -0.1, 0.0), (0.0, 0.0, 0.0), euler_to_quat(0.05, -0.02, 0.0), (0.0, 0.0, 0.0))
    out = ctrl.step(m, Hover((0.0, 0.0, 0.0))(0.0), 1e-3)
    assert all(math.isfinite(c) for c in out.u)
    assert ctrl.s_position[0] == pytest.approx(0.1)  # s = e1 + gamma^-1 sig^mu(0) = e1


def _eso_on_double_integrator(disturbance, seconds: float = 3.0, dt: float = 1e-3, scale: float = 1.0):
    """y_ddot = u + d(t) with a known u; the ESO is told u and must find d. ``scale`` moves every
    linear-zone pole of the paper's ESO by that factor (kappa_i * scale^i)."""
    k1, k2, k3, z1e, z2e, v = 50.0 * scale, 500.0 * scale**2, 2000.0 * scale**3, 0.5, 0.25, 0.3
    v1, v2 = v ** (1 - z1e), v ** (1 - z2e)
    y, yd = 0.0, 0.0
    z = [0.0, 0.0, 0.0]
    worst_late = 0.0
    n = round(seconds / dt)
    for k in range(n):
        t = k * dt
        u = math.sin(3.0 * t)
        eso_step(z, z[0] - y, u, dt, k1, k2, k3, z1e, z2e, v, v1, v2)
        d = disturbance(t)
        y, yd = y + dt * yd, yd + dt * (u + d)
        if t > seconds - 1.0:
            worst_late = max(worst_late, abs(z[2] - disturbance(t)))
    return worst_late


def test_eso_recovers_a_constant_disturbance() -> None:
    assert _eso_on_double_integrator(lambda t: 1.5) < 0.01


@pytest.mark.parametrize("scale", [1.0, 4.0])
def test_eso_recovers_a_sinusoidal_disturbance_as_its_linear_design_predicts(scale: float) -> None:
    # In the linear zone d -> z3 is a0 / (s^3 + a2 s^2 + a1 s + a0), a2 = k1, a1 = k2 / v^0.5,
    # a0 = k3 / v^0.75: at 0.5 Hz the paper's ESO (poles -9.2, -20.4 +- 11j) lags 33 deg, leaving an
    # error of 0.55 of the amplitude (docs/design/control.md 4.8: "too slow for the arm"); 4x faster, 0.14.
    w = math.pi
    a2, a1, a0 = 50.0 * scale, 500.0 * scale**2 / 0.3**0.5, 2000.0 * scale**3 / 0.3**0.75
    s_ = 1j * w
    H = a0 / (s_**3 + a2 * s_**2 + a1 * s_ + a0)
    theory = abs(1.0 - H)
    err = _eso_on_double_integrator(lambda t: math.sin(w * t), seconds=8.0, scale=scale)
    assert err == pytest.approx(theory, rel=0.1)
    assert (err < 0.2) == (scale > 1.0)


@given(st.floats(5.0, 40.0), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-3.0, 3.0))
def test_thrust_attitude_extraction_inverts_eq43(U1: float, phi: float, theta: float, psi: float) -> None:
    R = quat_to_matrix(euler_to_quat(phi, theta, psi))
    bz = (R[0][2], R[1][2], R[2][2])
    up = [U1 * c for c in bz]
    T, phi_d, theta_d = extract_thrust_attitude(up[0], up[1], up[2], psi, bz, 0.0, math.pi / 2)
    assert phi_d == pytest.approx(phi, abs=1e-9)
    assert theta_d == pytest.approx(theta, abs=1e-9)
    assert pytest.approx(U1, rel=1e-9) == T  # u_p along the current body z: projection = |u_p|


def test_allocation_exact_when_feasible_and_prioritized_when_not(vehicle: VehicleModel) -> None:
    alloc = QuadXAllocator(vehicle)
    U = (19.62, 0.2, -0.1, 0.03)
    T, realized = alloc.allocate(U)
    assert realized == pytest.approx(U, abs=1e-9)
    assert all(0.0 <= x <= 10.0 for x in T)
    T, realized = alloc.allocate((30.0, 20.0, 0.0, 0.5))  # impossible roll: thrust is kept
    assert realized[0] == pytest.approx(30.0)
    assert 0.0 < realized[1] < 20.0
    assert all(-1e-12 <= x <= 10.0 + 1e-12 for x in T)


def test_attitude_first_desaturation_keeps_roll_by_cutting_the_collective_as_px4_does(vehicle: VehicleModel) -> None:
    """A full collective (40 N: every rotor at T_max) with a roll demand: collective-first leaves no
    roll torque at all; attitude-first (PX4's mixer order) delivers the roll torque and cuts the
    collective by what it needs; yaw stays last in both (PX4's takes collective for it, up to its 15 %
    margin); a feasible demand is exact in both."""
    import dataclasses

    from companion.vehicle import load_vehicle

    px4 = load_vehicle(FIRMWARE_PARAMS / "vehicles" / "aerial_manipulator_px4mix.toml")
    assert px4.rotors.desaturation == "attitude_first" and vehicle.rotors.desaturation == "collective_first"
    assert dataclasses.replace(px4, name=vehicle.name, rotors=vehicle.rotors, source=vehicle.source) == vehicle
    a, b = QuadXAllocator(vehicle), QuadXAllocator(px4)
    _, ra = a.allocate((40.0, 0.5, 0.0, 0.0))
    Tb, rb = b.allocate((40.0, 0.5, 0.0, 0.0))
    assert ra[1] == pytest.approx(0.0, abs=1e-12) and ra[0] == pytest.approx(40.0)
    assert rb[1] == pytest.approx(0.5, abs=1e-9) and rb[0] < 40.0 and max(Tb) == pytest.approx(10.0)
    _, rb = b.allocate((19.62, 0.2, -0.1, 0.03))
    assert rb == pytest.approx((19.62, 0.2, -0.1, 0.03), abs=1e-9)
    # yaw last in both, but PX4's mixYaw lets it take the 15 % margin off the collective
    _, ra = a.allocate((39.0, 0.0, 0.0, 2.0))
    _, rb = b.allocate((39.0, 0.0, 0.0, 2.0))
    assert ra[0] == pytest.approx(39.0) and 0.0 < ra[3] < 2.0
    assert rb[0] == pytest.approx(39.0 - 4 * 0.15 * 10.0) and ra[3] < rb[3] < 2.0


def test_a_vehicle_file_with_an_unknown_desaturation_names_the_key(tmp_path: Path) -> None:
    from companion.vehicle import load_vehicle

    p = tmp_path / "v.toml"
    p.write_text((FIRMWARE_PARAMS / "vehicles" / "aerial_manipulator_px4mix.toml").read_text()
                 .replace('desaturation = "attitude_first"', 'desaturation = "airmode"'))
    with pytest.raises(ConfigError, match=r"rotors.desaturation.*collective_first"):
        load_vehicle(p)


def _px4mix() -> VehicleModel:
    from companion.vehicle import load_vehicle

    return load_vehicle(FIRMWARE_PARAMS / "vehicles" / "aerial_manipulator_px4mix.toml")


def test_roll_pitch_first_limit_keeps_the_torque_direction_where_px4s_order_drops_roll() -> None:
    """A demand from vehicles run 14 (heavy arm, 30 % loss): roll 3.15, pitch 7.25 N m at 37.3 N, more
    roll/pitch than the rotors have at any collective. PX4's order (roll reduced before pitch)
    delivers no roll at all; the limit scales roll and pitch as one vector, and the PX4-order
    mixer then realizes the limited command exactly."""
    from companion.control.allocation import limit_roll_pitch_first, output_limit_constants

    px4 = _px4mix()
    alloc = QuadXAllocator(px4)
    _, px4_realized = alloc.allocate((37.3, 3.15, 7.25, 0.0))
    assert abs(px4_realized[1]) < 0.05 and px4_realized[2] > 4.0  # roll dropped, pitch at its most
    L = output_limit_constants(px4, "roll_pitch_first")
    U1, tx, ty = limit_roll_pitch_first(L, 37.3, 3.15, 7.25)
    assert tx / ty == pytest.approx(3.15 / 7.25, rel=1e-12) and 0.0 < ty < 7.25
    assert U1 < 37.3
    T, realized = alloc.allocate((U1, tx, ty, 0.0))
    assert realized == pytest.approx((U1, tx, ty, 0.0), abs=1e-9)
    assert min(T) == pytest.approx(0.0, abs=1e-9) and max(T) == pytest.approx(10.0, abs=1e-9)
    # a demand that fits is left alone; one that fits after a collective cut keeps its torque
    assert limit_roll_pitch_first(L, 19.62, 0.2, -0.1) == (19.62, 0.2, -0.1)
    U1, tx, ty = limit_roll_pitch_first(L, 38.0, 1.0, 0.5)
    assert (tx, ty) == (1.0, 0.5) and U1 < 38.0
    off = output_limit_constants(px4, "mixer")
    assert limit_roll_pitch_first(off, 37.3, 3.15, 7.25) == (37.3, 3.15, 7.25)


@given(st.floats(min_value=-10.0, max_value=60.0), st.floats(min_value=-15.0, max_value=15.0),
       st.floats(min_value=-15.0, max_value=15.0))
def test_roll_pitch_first_limit_fits_the_rotors_never_raises_the_collective_and_only_scales(
        U0: float, tau_x: float, tau_y: float) -> None:
    from companion.control.allocation import limit_roll_pitch_first, output_limit_constants

    px4 = _px4mix()
    U1, tx, ty = limit_roll_pitch_first(output_limit_constants(px4, "roll_pitch_first"), U0, tau_x, tau_y)
    cap = min(max(U0, 0.0), 40.0)
    assert cap + 1e-12 >= U1  # never raised
    k = [a / b for a, b in ((tx, tau_x), (ty, tau_y)) if abs(b) > 1e-9]
    assert all(-1e-12 <= x <= 1.0 + 1e-12 for x in k) and (len(k) < 2 or k[0] == pytest.approx(k[1], abs=1e-9))
    col = QuadXAllocator(px4).col
    T = [col[0][i] * U1 + col[1][i] * tx + col[2][i] * ty for i in range(4)]
    assert all(-1e-9 <= x <= 10.0 + 1e-9 for x in T)


def test_in_px4s_order_a_yaw_demand_at_the_top_takes_collective_up_to_the_yaw_margin() -> None:
    """PX4's mixYaw (docs/design/px4_core.md 4.4): yaw desaturated against a top raised by 15 % of the range, then
    the collective cut to fit. At 38 N of 40 (every rotor at 0.95) with 2 N m of yaw, far more than
    is left, the yaw takes the two raised rotors to 1.15 and the cut brings all four down 0.15: the
    whole margin, 4 x 1.5 N, so 32 N are realized. The default order scales the yaw into what is
    left instead and keeps the 38 N, with less yaw."""
    from companion.vehicle import load_vehicle

    px4, plain = QuadXAllocator(_px4mix()), QuadXAllocator(load_vehicle())
    T, realized = px4.allocate((38.0, 0.0, 0.0, 2.0))
    _, plain_realized = plain.allocate((38.0, 0.0, 0.0, 2.0))
    assert plain_realized[0] == pytest.approx(38.0, abs=1e-9)
    assert realized[0] == pytest.approx(38.0 - 4 * 0.15 * 10.0, abs=1e-9)
    assert realized[3] > plain_realized[3] > 0.0
    assert all(0.0 <= x <= 10.0 for x in T)


@given(st.floats(min_value=0.0, max_value=40.0), st.floats(min_value=-8.0, max_value=8.0),
       st.floats(min_value=-8.0, max_value=8.0), st.floats(min_value=-3.0, max_value=3.0))
def test_yaw_last_limit_fits_the_rotors_so_px4s_mixer_keeps_the_collective(
        U0: float, tau_x: float, tau_y: float, tau_z: float) -> None:
    """``roll_pitch_first_yaw_last``: after the roll/pitch limit the yaw is clipped into what the
    rotors have left (never more than asked, never the other sign), and PX4's mixer then realizes
    the whole command, the collective included: no yaw margin is spent, no lift is cut."""
    from companion.control.allocation import limit_roll_pitch_first, limit_yaw_last, output_limit_constants

    px4 = _px4mix()
    L = output_limit_constants(px4, "roll_pitch_first_yaw_last")
    U1, tx, ty = limit_roll_pitch_first(L, U0, tau_x, tau_y)
    tz = limit_yaw_last(L, U1, tx, ty, tau_z)
    assert abs(tz) <= abs(tau_z) + 1e-12 and tz * tau_z >= 0.0
    _, realized = QuadXAllocator(px4).allocate((U1, tx, ty, tz))
    assert realized == pytest.approx((U1, tx, ty, tz), abs=1e-6)
    assert limit_yaw_last(output_limit_constants(px4, "roll_pitch_first"), U1, tx, ty, tau_z) == tau_z


def test_a_gain_file_with_an_unknown_output_saturation_names_the_key(tmp_path: Path) -> None:
    p = tmp_path / "g.toml"
    p.write_text((CONTROLLERS_DIR / "torque/ftc_composite_inertia.toml").read_text()
                 .replace('output_saturation = "roll_pitch_first_yaw_last"', 'output_saturation = "clip"'))
    with pytest.raises(ConfigError, match=r"limits.output_saturation.*roll_pitch_first"):
        load_gains(p)


def test_hover_torque_authority_is_the_quad_x_lever_times_the_smaller_rotor_margin(vehicle: VehicleModel) -> None:
    """2.0 kg at 9.81 m/s^2 on four 10 N rotors 0.212 m off each axis: every rotor at 4.905 N, so
    each can move 4.905 N either way; roll = pitch = 4 x 0.212132 x 4.905 N m."""
    from companion.control.allocation import hover_torque_authority_nm

    tx, ty = hover_torque_authority_nm(vehicle)
    assert tx == pytest.approx(4 * 0.212132 * 4.905, rel=1e-6) and ty == pytest.approx(tx, rel=1e-9)


def test_authority_scale_is_one_when_off_and_follows_the_decaying_peak_of_the_load() -> None:
    """Torque path: the load is the roll/pitch attitude ESO disturbance over the authority A; rates
    path: the rate stage's clipped share, given directly."""
    from companion.control.ftc_laws import authority_scale

    za = [[0.0, 0.0, 30.0], [0.0, 0.0, -50.0], [0.0, 0.0, 900.0]]  # yaw's is not roll/pitch: ignored
    env = [0.0]
    assert authority_scale((0.0, 1.0, 0.2, 100.0), za, 0.001, env, -1.0) == 1.0 and env == [0.0]
    r = authority_scale((2.0, 1.0, 0.2, 100.0), za, 0.001, env, -1.0)
    assert env[0] == 0.5 and r == pytest.approx(0.25)  # (1 - 50/100)^2
    za[0][2] = za[1][2] = 0.0
    r = authority_scale((2.0, 1.0, 0.2, 100.0), za, 1.0, env, -1.0)  # one decay time later: 0.5/e
    assert env[0] == pytest.approx(0.5 / math.e) and r == pytest.approx((1.0 - 0.5 / math.e) ** 2)
    za[0][2] = 500.0  # beyond the authority: the floor
    assert authority_scale((2.0, 1.0, 0.2, 100.0), za, 0.001, env, -1.0) == pytest.approx(0.04)
    env = [0.0]  # the rates path's load replaces the ESO's
    assert authority_scale((2.0, 1.0, 0.2, 100.0), za, 0.001, env, 0.3) == pytest.approx(0.49) and env == [0.3]


def test_the_rate_load_is_the_share_of_the_roll_pitch_rate_demand_the_limits_clip() -> None:
    from companion.control.rates import N_ATT, rates_attitude_command

    A = [0.0] * N_ATT
    lim = (2.0, 2.0, 2.0)
    # c1 = 10 1/s on a 0.1 rad roll error: 1 rad/s asked, inside the limit: no load
    rates_attitude_command((10.0, 10.0, 1.0), (0.0, 0.0, 0.0), 0.7, lim, (0.1, 0.0, 0.0), (0.0, 0.0, 0.0),
                           (0.0, 0.0, 0.0), A)
    assert A[0] == 0.0
    # a 0.5 rad pitch error: 5 rad/s asked against 2: 60 % clipped
    w = rates_attitude_command((10.0, 10.0, 1.0), (0.0, 0.0, 0.0), 0.7, lim, (0.0, 0.5, 0.0), (0.0, 0.0, 0.0),
                               (0.0, 0.0, 0.0), A)
    assert w[1] == pytest.approx(-2.0) and A[0] == pytest.approx(0.6)


def test_the_pids_schedule_scales_its_position_feedback_by_the_rates_load_only(vehicle: VehicleModel) -> None:
    """pid_rates_tuned's schedule (k 2): a rate load of 0.5 scales the horizontal force of a 0.1 m
    error by (1 - 0.5)^2 = 0.25, so the desired tilt by about that; without a load (the torque path's
    -1) the PID is as before."""
    g = load_gains(CONTROLLERS_DIR / "rates/pid_tuned.toml")
    tilts = []
    for load in (-1.0, 0.5):
        ctrl = make_controller(g, vehicle)
        m = measure(0.0, (0.1, 0.0, 0.0), (0.0, 0.0, 0.0), euler_to_quat(0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        tilts.append(ctrl.position_stage(m, Hover((0.0, 0.0, 0.0))(0.0), 4e-3, load)[2])
    assert tilts[0] < -0.01 and tilts[1] / tilts[0] == pytest.approx(0.25, rel=0.02)


def test_authority_schedule_keys_are_checked_and_the_ntsm_has_none(tmp_path: Path) -> None:
    p = tmp_path / "g.toml"
    text = (CONTROLLERS_DIR / "torque/ftc_composite_inertia.toml").read_text()
    p.write_text(text.replace("min_scale = 0.2", "min_scale = 0.0"))
    with pytest.raises(ConfigError, match=r"position.authority_schedule.min_scale"):
        load_gains(p)
    p.write_text(text.replace("envelope_time_s = 1.0", "envelope_s = 1.0"))
    with pytest.raises(ConfigError, match=r"envelope_s"):
        load_gains(p)
    g = load_gains(CONTROLLERS_DIR / "torque/ftc_composite_inertia.toml")
    assert (g.authority_schedule.exponent, g.authority_schedule.envelope_time_s) == (2.0, 1.0)
    p.write_text((CONTROLLERS_DIR / "torque/ntsm_tuned.toml").read_text()
                 + "\n[position.authority_schedule]\nexponent = 2.0\n")
    with pytest.raises(ConfigError, match=r"authority_schedule"):
        load_gains(p)


BASE = (CONTROLLERS_DIR / "paper/ftc.toml").read_text()


@pytest.mark.parametrize(
    "pattern, repl, key, rule",
    [
        (r"^mu = 1.2", "mu = 2.5", "position.mu[0]", "< 2.0"),
        (r"^mu = 1.2", "mu = 1.0", "position.mu[0]", "> 1.0"),
        (r"^lambda = 0.8", "lambda = 1.2", "position.lambda[0]", "< 1.0"),
        (r"^b1 = 20.0", "b1 = -20.0", "position.b1[0]", "positive"),
        (r"^delta = 10.0", "delta = 0.0", "position.adaptation.delta", "positive"),
        (r"^kappa3 = 2000.0", "kappa3 = 90000.0", "position.eso.kappa3", "Hurwitz"),
        (r"^zeta1 = 0.5", "zeta1 = 1.5", "position.eso.zeta1", "< 1.0"),
        (r"^variant = \"B\"", 'variant = "C"', "position.adaptation.variant", "one of"),
        (r"^gamma = 3.0", "gama = 3.0", "position.gama", "a known key"),
    ],
)
def test_gain_validation_names_file_key_and_rule(tmp_path: Path, pattern: str, repl: str, key: str,
                                                 rule: str) -> None:
    text, n = re.subn(pattern, repl, BASE, count=1, flags=re.M)
    assert n == 1
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_gains(p)
    assert err.value.key == key
    assert rule in err.value.expected
    assert str(p) in str(err.value)


def test_every_shipped_gain_file_loads() -> None:
    for p in sorted(CONTROLLERS_DIR.glob("*/*.toml")):
        assert load_gains(p).name


def test_yaw_yield_moves_the_yaw_rate_setpoint_to_the_measured_rate_as_the_collective_tops_out() -> None:
    """rates.yaw_yield: below ``yield_from`` the setpoint is untouched, at the top it is the measured
    yaw rate, linear between; roll and pitch never change; the result stays inside the yaw rate limit;
    1.0 turns it off."""
    from companion.control.rates import yaw_yield

    omega = (0.3, -0.2, 1.0)
    assert yaw_yield(omega, 0.85, -0.5, 3.0, 0.9) == omega
    assert yaw_yield(omega, 1.0, -0.5, 3.0, 0.9) == (0.3, -0.2, -0.5)
    assert yaw_yield(omega, 1.3, -0.5, 3.0, 0.9) == (0.3, -0.2, -0.5)  # demand above the top: measured
    half = yaw_yield(omega, 0.95, -0.5, 3.0, 0.9)
    assert half[:2] == omega[:2] and half[2] == pytest.approx(0.25)
    assert yaw_yield(omega, 1.0, -5.0, 3.0, 0.9)[2] == -3.0
    assert yaw_yield(omega, 1.0, -0.5, 3.0, 1.0) == omega


def test_yaw_yield_from_is_read_checked_and_reaches_the_rates_stage(tmp_path: Path, vehicle: VehicleModel) -> None:
    from companion.control.rates import rates_stage_for

    text = (CONTROLLERS_DIR / "rates/ftc_tuned.toml").read_text()
    assert "yaw_yield_from" in text
    g = load_gains(CONTROLLERS_DIR / "rates/ftc_tuned.toml")
    assert rates_stage_for(g, vehicle).yaw_yield_from == g.rates.yaw_yield_from < 1.0
    p = tmp_path / "g.toml"
    p.write_text(re.sub(r"yaw_yield_from = [0-9.]+", "yaw_yield_from = 0.3", text))
    with pytest.raises(ConfigError, match=r"rates.yaw_yield_from"):
        load_gains(p)
    assert rates_stage_for(load_gains(CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml"), vehicle).yaw_yield_from == 1.0
