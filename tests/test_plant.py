"""Plant physics: each test names a behaviour and fails if it breaks."""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.rotation import quat_to_euler, quat_to_matrix
from companion.vehicle import VehicleModel
from sitl.plant import FaultError, FaultSchedule, Plant, Profile, RotorFault, VirtualFault
from sitl.plant.arm import (
    ArmParams,
    arm_terms,
    arm_terms_planar,
    held_base_wrench,
    link_kinematics,
    prescribed_joints,
    spec_arm_wrench,
)
from sitl.plant.rigid_body import derivative_planar, derivative_planar_lumped, general_stage

DT = 1e-3


def hover_signal(plant: Plant) -> float:
    return plant.vehicle.rotors.signal_from_thrust(plant.mass_kg * plant.g / 4.0)


def run(plant: Plant, state, signals, seconds: float, dt: float = DT):
    for _ in range(round(seconds / dt)):
        state = plant.step_rotor(state, signals, dt)
    return state


def test_hover_equilibrium_without_arm(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None)
    s = plant.initial_state(position_m=(1.0, 2.0, 3.0))
    u = hover_signal(plant)
    s = run(plant, s, [u] * 4, 10.0)
    drift = math.dist(s.position_m, (1.0, 2.0, 3.0))
    assert drift < 1e-6
    assert max(abs(c) for c in s.body_rates_rad_s) < 1e-9


def test_hover_with_arm_hanging_still_is_an_equilibrium(vehicle: VehicleModel) -> None:
    # arm held straight down under the CoM: the system CoM is on the thrust line
    plant = Plant(vehicle, ground_z_m=None, arm_motion_enabled=False)
    s = plant.initial_state(position_m=(0.0, 0.0, 5.0))
    s = run(plant, s, [hover_signal(plant)] * 4, 5.0)
    assert math.dist(s.position_m, (0.0, 0.0, 5.0)) < 1e-6


def test_free_fall(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None)
    s = plant.initial_state(position_m=(0.0, 0.0, 100.0), velocity_m_s=(1.0, 0.0, 0.0),
                            motor_signal=(0.0, 0.0, 0.0, 0.0))
    s = run(plant, s, [0.0] * 4, 2.0)
    g = vehicle.gravity_m_s2
    assert s.position_m[2] == pytest.approx(100.0 - 0.5 * g * 4.0, abs=1e-9)
    assert s.velocity_m_s[2] == pytest.approx(-g * 2.0, abs=1e-9)
    assert s.position_m[0] == pytest.approx(2.0, abs=1e-9)


def _angular_momentum_world(plant: Plant, s) -> tuple[float, float, float]:
    R = quat_to_matrix(s.attitude_q)
    J = plant.J
    w = s.body_rates_rad_s
    Jw = [sum(J[i][k] * w[k] for k in range(3)) for i in range(3)]
    return tuple(sum(R[i][k] * Jw[k] for k in range(3)) for i in range(3))


def test_torque_free_rotation_conserves_momentum_and_energy(vehicle: VehicleModel) -> None:
    v = dataclasses.replace(vehicle, inertia_kg_m2=((0.05, 0.0, 0.0), (0.0, 0.07, 0.0), (0.0, 0.0, 0.09)))
    plant = Plant(v, arm_enabled=False, ground_z_m=None)
    s = plant.initial_state(body_rates_rad_s=(1.0, -2.0, 3.0), motor_signal=(0.0,) * 4)
    H0 = _angular_momentum_world(plant, s)
    J = plant.J

    def energy(st) -> float:
        w = st.body_rates_rad_s
        return 0.5 * sum(J[i][i] * w[i] * w[i] for i in range(3))

    E0 = energy(s)
    worst_norm = 0.0
    for _ in range(10_000):
        s = plant.step_generalized(s, (0.0, 0.0, 0.0, 0.0), DT)
        worst_norm = max(worst_norm, abs(math.sqrt(sum(c * c for c in s.attitude_q)) - 1.0))
    H1 = _angular_momentum_world(plant, s)
    assert math.dist(H0, H1) / math.hypot(*H0) < 1e-6
    assert abs(energy(s) - E0) / E0 < 1e-6
    assert worst_norm < 1e-12  # quaternion stays unit


def _system_momenta(plant: Plant, s):
    """Linear and angular momentum (about the world origin) of base + links."""
    ap = plant.arm
    js = prescribed_joints(ap.motion, s.t_s)
    k1, k2 = link_kinematics(ap, js)
    R = quat_to_matrix(s.attitude_q)
    p, v, w = s.position_m, s.velocity_m_s, s.body_rates_rad_s

    def rot(a):
        return tuple(sum(R[i][k] * a[k] for k in range(3)) for i in range(3))

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    mb = plant.vehicle.body_mass_kg
    P = [mb * v[i] for i in range(3)]
    H = list(cross(p, [mb * c for c in v]))
    Jw = [sum(plant.J[i][k] * w[k] for k in range(3)) for i in range(3)]
    H = [H[i] + rot(Jw)[i] for i in range(3)]
    y0 = ap.r0[1]
    for k, m, Ic in ((k1, ap.m1, ap.I1), (k2, ap.m2, ap.I2)):
        r = (k[0], y0, k[1])
        rdot = (k[2], 0.0, k[3])
        wr = cross(w, r)
        vel = [v[i] + rot([wr[j] + rdot[j] for j in range(3)])[i] for i in range(3)]
        pos = [p[i] + rot(r)[i] for i in range(3)]
        P = [P[i] + m * vel[i] for i in range(3)]
        orb = cross(pos, [m * c for c in vel])
        d = (math.sin(k[6]), 0.0, -math.cos(k[6]))
        wl = (w[0], w[1] - k[7], w[2])  # link spin: body rate plus -a_dot about y
        dd = sum(d[j] * wl[j] for j in range(3))
        spin = [Ic * (wl[j] - d[j] * dd) for j in range(3)]
        H = [H[i] + orb[i] + rot(spin)[i] for i in range(3)]
    return P, H


def test_coupled_arm_conserves_system_momentum_in_zero_gravity(vehicle: VehicleModel) -> None:
    # No external force or moment: whatever the arm does, the multibody system's linear and
    # angular momentum must stay constant. This checks every base-motion term of the coupling.
    v = dataclasses.replace(vehicle, gravity_m_s2=0.0)
    plant = Plant(v, ground_z_m=None, coupling="coupled")
    s = plant.initial_state(velocity_m_s=(0.3, -0.2, 0.1), body_rates_rad_s=(0.5, -0.4, 0.8),
                            motor_signal=(0.0,) * 4)
    P0, H0 = _system_momenta(plant, s)
    for _ in range(3000):
        s = plant.step_rotor(s, (0.0,) * 4, DT)
    P1, H1 = _system_momenta(plant, s)
    assert math.dist(P0, P1) < 1e-9
    assert math.dist(H0, H1) < 1e-9
    # and the arm really moved the base (the test is not vacuous)
    assert max(abs(c) for c in s.body_rates_rad_s) > 0.1


def test_lookahead_matches_scalar_arm_terms(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, ground_z_m=None)
    for t in (0.0, 0.123, 0.7771, 3.5):
        js = prescribed_joints(plant.arm.motion, t)
        plant._lookahead(t, DT)
        k = plant._ahead[t]
        scalar = plant._terms(js)
        vec = plant._ahead_terms[k]
        assert max(abs(a - b) for a, b in zip(scalar, vec, strict=True)) < 1e-12


@pytest.mark.parametrize("coupling", ["coupled", "lumped"])
def test_planar_derivative_equals_general(vehicle: VehicleModel, coupling: str) -> None:
    plant = Plant(vehicle, ground_z_m=None, coupling=coupling)
    ap = plant.arm
    general = general_stage(plant.m_inv, plant.g, None, None)
    planar = derivative_planar if coupling == "coupled" else derivative_planar_lumped
    q = (0.9, 0.1, -0.2, 0.37)
    n = math.sqrt(sum(c * c for c in q))
    x = (1.0, 2.0, 3.0, 0.4, -0.5, 0.6, *(c / n for c in q), 0.7, -1.1, 0.9)
    forcing = (0.1, -0.2, 19.0, 0.05, -0.03, 0.02)
    for t in (0.05, 0.31, 0.6):
        js = prescribed_joints(ap.motion, t)
        gen = arm_terms(ap, js, plant.mass_kg, plant.J, plant.J_inv, coupling)
        pla = arm_terms_planar(ap, js, plant.mass_kg, plant.J, plant.J_inv, coupling)
        d_gen = general(x, (*forcing, *gen))
        d_pla = planar(x, (*forcing, *pla, plant.m_inv, plant.g))
        assert max(abs(a - b) for a, b in zip(d_gen, d_pla, strict=True)) < 1e-12


def test_motor_lag_reaches_63_percent_at_one_time_constant(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None)
    tau = vehicle.rotors.motor_time_constant_s
    s = plant.initial_state(position_m=(0, 0, 10), motor_signal=(0.0,) * 4)
    s = run(plant, s, [0.8] * 4, tau)
    assert s.motor_signal[0] / 0.8 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-9)
    assert s.motor_signal[0] / 0.8 == pytest.approx(0.632, abs=1e-3)


def test_saturation_and_nan_signals(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None)
    s = plant.initial_state(position_m=(0, 0, 10), motor_signal=(0.0,) * 4)
    s = run(plant, s, [7.0, -3.0, math.nan, math.inf], 1.0)
    s = plant.step_rotor(s, [7.0, -3.0, math.nan, math.inf], DT)
    T = s.info.rotor_thrust_n
    assert T[0] == pytest.approx(vehicle.rotors.max_thrust_n, rel=1e-9)
    assert T[1] == 0.0
    assert T[2] == 0.0  # a NaN never drives a motor
    assert T[3] == pytest.approx(vehicle.rotors.max_thrust_n, rel=1e-9)


def test_thrust_curve_is_px4_thr_mdl_fac(vehicle: VehicleModel) -> None:
    rs = dataclasses.replace(vehicle.rotors, thr_mdl_fac=0.4)
    for u in (0.0, 0.2, 0.5, 0.9, 1.0):
        assert rs.thrust_from_signal(u) == pytest.approx(rs.max_thrust_n * (0.4 * u * u + 0.6 * u))
        assert rs.signal_from_thrust(rs.thrust_from_signal(u)) == pytest.approx(u, abs=1e-12)


def test_half_effectiveness_halves_thrust_and_its_moments(vehicle: VehicleModel) -> None:
    u = 0.5
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None,
                  faults=FaultSchedule([RotorFault(rotor=1, effectiveness=0.5)]))
    s = plant.initial_state(position_m=(0, 0, 10), motor_signal=(u,) * 4)
    s = plant.step_rotor(s, [u] * 4, DT)
    T = s.info.rotor_thrust_n
    T_full = vehicle.rotors.thrust_from_signal(u)
    assert pytest.approx((0.5 * T_full, T_full, T_full, T_full)) == T
    U1, tx, ty, tz = s.info.applied_input
    r1 = vehicle.rotors.rotors[0]
    # rotor 1 (front-right, CCW) lost 0.5*T_full: the moments are that deficit's lever arms
    d = -0.5 * T_full
    assert pytest.approx(4 * T_full + d) == U1
    assert tx == pytest.approx(r1.position_m[1] * d)  # roll: y * dT
    assert ty == pytest.approx(-r1.position_m[0] * d)  # pitch: -x * dT
    assert tz == pytest.approx(r1.yaw_sign * vehicle.rotors.yaw_moment_per_thrust_m * d)
    assert tx > 0 and ty > 0 and tz > 0  # FR weak: rolls right-down? no: left side stronger


def test_rotor_fault_kinds(vehicle: VehicleModel) -> None:
    u = 0.5
    T_full = vehicle.rotors.thrust_from_signal(u)
    faults = FaultSchedule([
        RotorFault(rotor=1, bias_n=-1.5),
        RotorFault(rotor=2, stuck_thrust_n=7.0),
        RotorFault(rotor=3, off=True),
        RotorFault(rotor=4, effectiveness=0.7, bias_n=0.5),
    ])
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None, faults=faults)
    assert plant.rotor_thrusts((u,) * 4, 0.0) == pytest.approx(
        (T_full - 1.5, 7.0, 0.0, 0.7 * T_full + 0.5))


def test_fault_schedules() -> None:
    step = Profile("step", start_s=1.0, end_s=3.0)
    assert (step.level(0.999), step.level(1.0), step.level(2.9), step.level(3.0)) == (0, 1, 1, 0)
    ramp = Profile("ramp", start_s=1.0, ramp_s=2.0)
    assert ramp.level(2.0) == pytest.approx(0.5)
    assert ramp.level(5.0) == 1.0
    inter = Profile("intermittent", start_s=1.0, period_s=1.0, duty=0.25)
    assert [inter.level(t) for t in (1.1, 1.3, 2.2, 2.5)] == [1, 0, 1, 0]
    fs = FaultSchedule([RotorFault(rotor=2, effectiveness=0.5, profile=ramp)])
    eff, _, _ = fs.rotor_effects(2.0)
    assert eff[1] == pytest.approx(0.75)  # half-way along the ramp to 0.5
    # run-time change
    fs.replace_rotor(RotorFault(rotor=2, off=True))
    assert fs.rotor_effects(0.0)[2][1] == 0.0
    fs.clear()
    assert fs.empty


def test_virtual_fault_is_spec_eq8(vehicle: VehicleModel) -> None:
    fault = VirtualFault(rho=(0.75, 0.7, 0.7, 0.8), bias=(-3.0, 0.08, -0.08, 0.02),
                         profile=Profile(start_s=1.0))
    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None, faults=FaultSchedule(virtual=[fault]))
    u = (20.0, 0.1, -0.2, 0.05)
    s = plant.initial_state(position_m=(0, 0, 10), t_s=0.999)
    s = plant.step_generalized(s, u, DT)
    assert s.info.applied_input == pytest.approx(u)  # before the onset
    s = plant.step_generalized(s, u, DT)
    expect = tuple(r * x + b for r, x, b in zip(fault.rho, u, fault.bias, strict=True))
    assert s.info.applied_input == pytest.approx(expect)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(rotor=5), "unknown rotor"),
        (dict(rotor=0), "unknown rotor"),
        (dict(rotor=1, effectiveness=1.2), "effectiveness must be in"),
        (dict(rotor=1, effectiveness=-0.1), "effectiveness must be in"),
        (dict(rotor=1, stuck_thrust_n=-1.0), "stuck thrust"),
    ],
)
def test_invalid_faults_are_clear_errors(kwargs: dict, message: str) -> None:
    with pytest.raises(FaultError, match=message):
        RotorFault(**kwargs)


def test_invalid_profiles_and_virtual_faults() -> None:
    with pytest.raises(FaultError, match="end"):
        Profile(start_s=2.0, end_s=1.0)
    with pytest.raises(FaultError, match="ramp"):
        Profile("ramp", start_s=1.0)
    with pytest.raises(FaultError, match="rho"):
        VirtualFault(rho=(1.0, 1.5, 1.0, 1.0))


def test_static_arm_gives_the_gravity_moment(vehicle: VehicleModel) -> None:
    ap = ArmParams(vehicle.arm)
    g = 9.81
    js = (math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0)  # arm held straight forward
    F, tau = held_base_wrench(ap, js, (0.0, 0.0, -g))
    x0 = ap.r0[0]
    x1 = x0 + ap.lc1
    x2 = x0 + ap.L1 + ap.lc2
    # weight forward of the CoM pitches the nose down (+y in FLU): tau_y = g * sum m x
    assert tau[1] == pytest.approx(g * (ap.m1 * x1 + ap.m2 * x2))
    assert pytest.approx((0.0, 0.0, -g * (ap.m1 + ap.m2))) == F
    assert tau[0] == pytest.approx(0.0) and tau[2] == pytest.approx(0.0)


def test_held_base_reaction_is_minus_link_momentum_rate(vehicle: VehicleModel) -> None:
    ap = ArmParams(vehicle.arm)
    h = 1e-5
    zero_g = (0.0, 0.0, 0.0)

    def momentum(t: float):
        k1, k2 = link_kinematics(ap, prescribed_joints(ap.motion, t))
        lin = (ap.m1 * k1[2] + ap.m2 * k2[2], ap.m1 * k1[3] + ap.m2 * k2[3])
        ang = 0.0  # about the body origin, y component: orbital + spin (-a_dot)
        for k, m, Ic in ((k1, ap.m1, ap.I1), (k2, ap.m2, ap.I2)):
            ang += m * (k[1] * k[2] - k[0] * k[3]) - Ic * k[7]
        return lin, ang

    for t in (0.1, 0.37, 0.8):
        F, tau = held_base_wrench(ap, prescribed_joints(ap.motion, t), zero_g)
        (lx1, lz1), a1 = momentum(t + h)
        (lx0, lz0), a0 = momentum(t - h)
        assert F[0] == pytest.approx(-(lx1 - lx0) / (2 * h), rel=1e-6, abs=1e-9)
        assert F[2] == pytest.approx(-(lz1 - lz0) / (2 * h), rel=1e-6, abs=1e-9)
        assert tau[1] == pytest.approx(-(a1 - a0) / (2 * h), rel=1e-6, abs=1e-9)


def test_spec_arm_wrench_peaks(vehicle: VehicleModel) -> None:
    # docs/design/control.md 1.2 / 4.8 cross-check at a level base: 2.36 N (body x), 3.03 N (body z).
    # The spec's 0.217 N*m pitch peak counts the links' spin as +q_ddot about y, which opposes
    # their orbital momentum for this geometry; with the physical sign the peak is 0.265 N*m.
    ap = ArmParams(vehicle.arm)
    peaks = [0.0] * 6
    for k in range(1001):
        F, T = spec_arm_wrench(ap, prescribed_joints(ap.motion, k * 1e-3), (0.0, 0.0, -9.81))
        peaks = [max(p, abs(v)) for p, v in zip(peaks, F + T, strict=True)]
    assert peaks[0] == pytest.approx(2.36, abs=0.01)
    assert peaks[2] == pytest.approx(3.03, abs=0.01)
    assert peaks[4] == pytest.approx(0.265, abs=0.002)
    assert peaks[1] == peaks[3] == peaks[5] == 0.0


def test_ground_contact_rest_no_sinking_no_jitter(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, ground_z_m=0.0, arm_motion_enabled=False)
    s = plant.initial_state(motor_signal=(0.0,) * 4)
    assert s.landed
    below = hover_signal(plant) * 0.95
    s = run(plant, s, [below] * 4, 3.0)
    assert s.position_m == (0.0, 0.0, 0.0)
    assert s.velocity_m_s == (0.0, 0.0, 0.0)
    assert s.landed
    # more thrust than weight: it leaves the ground
    s = run(plant, s, [hover_signal(plant) * 1.2] * 4, 1.0)
    assert s.position_m[2] > 0.1 and not s.landed
    # cut the motors: it falls, touches down inelastically and stays
    s = run(plant, s, [0.0] * 4, 3.0)
    assert s.position_m[2] == 0.0 and s.landed and s.velocity_m_s == (0.0, 0.0, 0.0)


def test_arm_info_matches_spec_wrench_for_lumped_model(vehicle: VehicleModel) -> None:
    plant = Plant(vehicle, ground_z_m=None, coupling="lumped")
    s = plant.initial_state(position_m=(0, 0, 5), t_s=0.3)
    s2 = plant.step_generalized(s, (plant.mass_kg * plant.g, 0.0, 0.0, 0.0), DT)
    F_b, tau_b = plant.spec_arm_wrench(s)
    info = s2.info
    assert info.arm_force_world_n == pytest.approx(F_b, abs=1e-9)  # level: body = world
    assert info.arm_moment_body_nm == pytest.approx(tau_b, abs=1e-9)


def test_wind_force_moves_the_vehicle(vehicle: VehicleModel) -> None:
    from sitl.plant import Wind

    plant = Plant(vehicle, arm_enabled=False, ground_z_m=None, wind=Wind(force_n=(1.0, 0.0, 0.0)))
    s = plant.initial_state(position_m=(0, 0, 5))
    s = run(plant, s, [hover_signal(plant)] * 4, 1.0)
    assert s.position_m[0] == pytest.approx(0.5 * (1.0 / plant.mass_kg), rel=1e-6)
    gust = Wind(gust_std_n=(0.5, 0.5, 0.0), seed=3)
    samples = [gust.force(0.01 * k)[0] for k in range(20000)]
    std = math.sqrt(sum(x * x for x in samples) / len(samples))
    assert 0.3 < std < 0.7
    assert Wind(gust_std_n=(0.5, 0.5, 0.0), seed=3).force(1.234) == gust.force(1.234)


def test_euler_extraction_round_trip() -> None:
    from companion.rotation import euler_to_quat

    for e in ((0.1, -0.2, 0.3), (-1.0, 0.5, 3.0), (0.0, 1.2, -2.0)):
        assert quat_to_euler(euler_to_quat(*e)) == pytest.approx(e, abs=1e-12)


def test_torque_driven_arm_swings_under_gravity(vehicle: VehicleModel) -> None:
    arm = dataclasses.replace(vehicle.arm, motion=dataclasses.replace(vehicle.arm.motion, mode="torque"))
    v = dataclasses.replace(vehicle, arm=arm)
    plant = Plant(v, ground_z_m=None)
    s = plant.initial_state(position_m=(0, 0, 5), arm_joint=(0.3, 0.0, 0.0, 0.0))
    q_min = q_max = 0.3
    for _ in range(2000):
        s = plant.step_rotor(s, [hover_signal(plant)] * 4, DT)
        q_min = min(q_min, s.arm_joint[0])
        q_max = max(q_max, s.arm_joint[0])
    # a free pendulum released at 0.3 rad swings through the bottom to about -0.3 rad
    assert q_min < -0.2 and q_max <= 0.3 + 1e-3


def _reference_accelerations(plant: Plant, x, F, tau, t):
    """Independent Newton-Euler of base + links as one 6x6 linear solve (numpy)."""
    import numpy as np

    ap = plant.arm
    ks = link_kinematics(ap, prescribed_joints(ap.motion, t))
    R = np.array(quat_to_matrix(x[6:10]))
    w = np.array(x[10:13])
    gb = R.T @ np.array([0.0, 0.0, -plant.g])
    Jb = np.array(plant.J)

    def cr(a):
        return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])

    A = np.zeros((6, 6))
    b = np.zeros(6)
    mb = plant.vehicle.body_mass_kg
    A[:3, :3] = mb * np.eye(3)
    b[:3] = np.array(F) + mb * gb
    A[3:, 3:] = Jb
    b[3:] = np.array(tau) - np.cross(w, Jb @ w)
    ey = np.array([0.0, 1.0, 0.0])
    for k, m, Ic in ((ks[0], ap.m1, ap.I1), (ks[1], ap.m2, ap.I2)):
        r = np.array([k[0], ap.r0[1], k[1]])
        known = np.cross(w, np.cross(w, r)) + 2 * np.cross(w, [k[2], 0, k[3]]) + np.array([k[4], 0, k[5]])
        d = np.array([math.sin(k[6]), 0, -math.cos(k[6])])
        dd = k[7] * np.array([math.cos(k[6]), 0, math.sin(k[6])])
        Il = Ic * (np.eye(3) - np.outer(d, d))
        Id = -Ic * (np.outer(dd, d) + np.outer(d, dd))
        wl = w - k[7] * ey
        A[:3, :3] += m * np.eye(3)
        A[:3, 3:] += -m * cr(r)
        b[:3] += m * gb - m * known
        A[3:, :3] += m * cr(r)
        A[3:, 3:] += -m * cr(r) @ cr(r) + Il
        spin_rate = Id @ wl - k[8] * (Il @ ey) + np.cross(w, Il @ wl)
        b[3:] += np.cross(r, m * gb) - np.cross(r, m * known) - spin_rate
    sol = np.linalg.solve(A, b)
    return R @ sol[:3], sol[3:]  # b holds m*g_b: the result is the full acceleration


@pytest.mark.parametrize("w", [(0.0, 0.5, 0.0), (0.5, 0.0, 0.0), (0.0, 0.0, 0.8), (0.5, -0.4, 0.8)])
def test_coupled_derivative_matches_brute_force_multibody_solve(vehicle: VehicleModel, w) -> None:
    plant = Plant(vehicle, ground_z_m=None)
    q = (0.9, 0.1, -0.2, 0.37)
    n = math.sqrt(sum(c * c for c in q))
    x = (0.0, 0.0, 0.0, 0.1, 0.2, 0.3, *(c / n for c in q), *w)
    F, tau, t = (0.1, -0.2, 19.0), (0.05, -0.03, 0.02), 0.31
    js = prescribed_joints(plant.arm.motion, t)
    for f, terms in (
        (general_stage(plant.m_inv, plant.g, None, None),
         arm_terms(plant.arm, js, plant.mass_kg, plant.J, plant.J_inv, "coupled")),
        (derivative_planar, (*arm_terms_planar(plant.arm, js, plant.mass_kg, plant.J, plant.J_inv,
                                               "coupled"), plant.m_inv, plant.g)),
    ):
        d = f(x, (*F, *tau, *terms))
        a_ref, al_ref = _reference_accelerations(plant, x, F, tau, t)
        assert max(abs(d[3 + i] - a_ref[i]) for i in range(3)) < 1e-10
        assert max(abs(d[10 + i] - al_ref[i]) for i in range(3)) < 1e-10
