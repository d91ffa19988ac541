"""A whole rates-path run in one compiled kernel: what ``sitl.campaign.run.fly_rates`` flies,
the companion's rates cascade (``companion/control/rates.py``) at the telemetry rate over the PX4-like
core in OFFBOARD (``sitl/autopilot/core.py``: the gyro filters, auto-disarm, the land detector, the
rate controller, the mixer and the output curve) and the plant at 1 kHz, with the per-rotor estimator
fed as ``EstimatorTap.feed`` feeds it and its alarm handing the FTC its collective rho_hat1. Every
equation is a law the CPython classes call (``companion.jit.law``); this file strings them together.

What the kernel leaves to the scalar engine, by answering "fall back" (``FALLBACK``) so that
``fast_fly_rates`` reruns the flight on CPython: an auto-disarm (the vehicle landed), the one
commander branch with a mode change. An offboard loss cannot happen here (a setpoint every frame,
COM_OF_LOSS_T checked longer than a frame before the kernel runs).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from companion import jit
from companion.control.ftc_laws import ftc_position_stage
from companion.control.pid import pid_position_stage
from companion.control.rates import N_ATT, RatesStageGains, rates_attitude_command, thrust_norm_for, yaw_yield
from companion.rotation import euler_rates_from_body, quat_to_euler
from companion.trajectory import helix_reference
from companion.vehicle import VehicleModel
from sitl.autopilot.compiled import inner_loop
from sitl.autopilot.control import GYRO_STATE, gyro_filter_step, land_detector_update, rate_loop_due
from sitl.autopilot.core import AutopilotCore, auto_disarm_due
from sitl.fast.torque_run import (
    HEADING,
    collective_effectiveness,
    controller_arrays,
    estimator_feed,
    estimator_start,
    flight_set_up,
    ftc_take_estimate,
    kernel_result,
    limits_tuple,
    pid_take_estimate,
    plant_inputs_at,
    tap_arrays,
    tap_results,
)
from sitl.harness.experiment import Limits, RunResult, heading_add, tracking_add, tracking_lost
from sitl.plant.compiled import N_OUT, coupled_terms, lumped_terms, rotor_step
from sitl.plant.rigid_body import derivative_planar, derivative_planar_lumped
from sitl.scenario import Scenario

FALLBACK = 99  # metrics[10]: the kernel met what only the scalar engine flies


@jit.law
def ftc_position_kstep(K: Any, S: Any, Z: Any, pos: Any, vel: Any, eta: Any, er: Any, bz: Any, rp: Any, rv: Any,
                       ra: Any, yaw_ref: float, dt: float, rate_load: float) -> tuple[float, float, float, Any, Any]:
    """``BacksteppingNtsmController.position_stage`` on controllers.py's state layout."""
    C, EP, NP, AP, SCH = K[0], K[1], K[3], K[5], K[10]  # controllers.CompiledFtc.consts: the position stage's
    U1, phi_d, theta_d, x1d, x1d_dot, _ = ftc_position_stage(
        C, EP, NP, AP, SCH, pos, vel, eta, er, bz, rp, rv, ra, yaw_ref, 0.0, eta[2], dt, S[0], S[1], S[4][0:3],
        S[5][0:3], Z[0:3], Z[3:6], S[8][0:3], S[9][0:3], S[10][0:1], S[6][0:3], S[2], S[3], S[7][0:2], S[7][2:4],
        S[10][1:2], S[10][2:3], rate_load)
    return U1, phi_d, theta_d, x1d, x1d_dot


@jit.law
def ftc_note_thrust(S: Any, thrust_n: float) -> None:
    """``RatesCascade.note_thrust`` for the FTC: the applied input (thrust, 0, 0, 0)."""
    S[2][0], S[2][1], S[2][2], S[2][3] = thrust_n, 0.0, 0.0, 0.0


@jit.law
def pid_position_kstep(K: Any, S: Any, Z: Any, pos: Any, vel: Any, eta: Any, er: Any, bz: Any, rp: Any, rv: Any,
                       ra: Any, yaw_ref: float, dt: float, rate_load: float) -> tuple[float, float, float, Any, Any]:
    """``PidController.position_stage`` on torque_run.py's PID state layout."""
    Kc, kpp, kdp, kip, SCH = K[0], K[1], K[2], K[3], K[9]
    U1, phi_d, theta_d, x1d, x1d_dot, _ = pid_position_stage(Kc, kpp, kdp, kip, SCH, pos, vel, eta[2], bz, rp, rv,
                                                             ra, yaw_ref, 0.0, dt, S[0], S[2][0:2], S[2][2:4], S[3],
                                                             S[3][1:2], rate_load)
    return U1, phi_d, theta_d, x1d, x1d_dot


@jit.law
def pid_note_thrust(S: Any, thrust_n: float) -> None:
    """The PID has no model-based estimator to feed."""


@jit.law
def core_offboard_step(CS: Any, G: Any, GP: Any, L: Any, LP: Any, integ: Any, sat: Any, gains: Any, mix: Any,
                       k_thr: float, s: Any, t: float, dt: float, sp_thrust: float, sp_rates: Any,
                       inner_out: Any) -> bool:
    """``AutopilotCore.step`` armed in OFFBOARD with a fresh rates setpoint: the gyro path (``G``,
    ``GP``: control.gyro_filter_step), the commander's auto-disarm (False: it would disarm, see
    FALLBACK), the land detector on the last thrust setpoint, then, when the gyro publishes, the rate
    loop and mixer into ``inner_out`` (held otherwise). ``CS``: unused (6), thrust_sp, taken off,
    landed since (NaN: no), armed at, COM_DISARM_LAND, COM_DISARM_PRFLT."""
    gyro_filter_step(G, GP, (s[10], s[11], s[12]), dt)
    w = (G[6], G[7], G[8])
    taken_off, since, due = auto_disarm_due(L[0] != 0.0, CS[7] != 0.0, CS[8], t, CS[9], CS[10], CS[11])
    CS[7], CS[8] = 1.0 if taken_off else 0.0, since
    if due:
        return False
    land_detector_update(L, LP, True, s[5], math.hypot(s[3], s[4]), math.hypot(w[0], w[1]), CS[6], False, dt)
    if not rate_loop_due(G, GP):
        return True
    CS[6] = sp_thrust
    landed = L[1] != 0.0 or L[0] != 0.0
    inner_loop(w[0], w[1], w[2], sp_rates[0], sp_rates[1], sp_rates[2], G[12], G[13], G[14], GP[6] * dt, landed,
               True, 0.0, 0.0, 0.0, sp_thrust, k_thr, gains, mix, integ, sat, inner_out, G, GP[7])
    return True


@jit.law
def cascade_frame(pos_step: Any, note_thrust: Any, take_estimate: Any, K: Any, S: Any, Z: Any, A: Any, st: Any,
                  use_est: bool, E: Any, s: Any, t: float, frame_dt: float, H: Any, yaw_ref: float) -> Any:
    """``RatesCascade.step`` at t [s] on the plant state ``s`` (after the estimator's collective
    effectiveness became rho_hat1, as fly_rates hands it): (ok, thrust_norm, body rates 3). ``st``:
    the stage's c1 (3), k1 (3), lambda, rate limits (3), total thrust [N], yaw_yield_from."""
    if use_est:
        rho1 = collective_effectiveness(E)
        if rho1 == rho1:
            take_estimate(S, rho1)
    q = (s[6], s[7], s[8], s[9])
    roll, pitch, yaw = quat_to_euler(q)
    er = euler_rates_from_body(roll, pitch, s[10], s[11], s[12])
    for x in (s[0], s[1], s[2], s[3], s[4], s[5], roll, pitch, yaw, er[0], er[1], er[2]):
        if not math.isfinite(x):
            return False, 0.0, (0.0, 0.0, 0.0)
    w_, x_, y_, z_ = q
    bz = (2.0 * (x_ * z_ + w_ * y_), 2.0 * (y_ * z_ - w_ * x_), 1.0 - 2.0 * (x_ * x_ + y_ * y_))
    rp, rv, ra = helix_reference(t, H[0], H[1], H[2], H[3], H[4], H[5], H[6], H[7])
    eta = (roll, pitch, yaw)
    U1, _, _, x1d, x1d_dot = pos_step(K, S, Z, (s[0], s[1], s[2]), (s[3], s[4], s[5]), eta, er, bz, rp, rv, ra,
                                      yaw_ref, frame_dt, A[0])
    omega = rates_attitude_command((st[0], st[1], st[2]), (st[3], st[4], st[5]), st[6], (st[7], st[8], st[9]),
                                   eta, x1d, x1d_dot, A)
    tn = thrust_norm_for(U1, st[10])
    omega = yaw_yield(omega, U1 / st[10], s[12], st[9], st[11])
    note_thrust(S, tn * st[10])
    return True, tn, omega


@jit.law
def run_rates(deriv: Any, terms_at: Any, pos_step: Any, note_thrust: Any, take_estimate: Any, K: Any, S: Any, Z: Any,
              st: Any, use_est: bool, CS: Any, GP: Any, LP: Any, gains: Any, mix: Any, k_thr: float, H: Any,
              yaw_ref: float, prm: Any, faults: Any, wind_on: bool, wind_f: Any, wind_terms: Any, s: Any, n: int,
              dt: float, per_frame: int, t_from: float, lim: Any, EP: Any, E: Any, tap: Any, metrics: Any) -> None:
    """``fly_rates`` for ``n`` steps of ``dt`` (a cascade frame every ``per_frame``); ``metrics`` as
    torque_run.run_torque's, FALLBACK in the lost-code slot when the scalar engine must fly it."""
    po = np.zeros(N_OUT)
    inner_out = np.zeros(11)
    integ = np.zeros(3)
    sat = np.zeros(6, dtype=np.bool_)
    G = np.zeros(GYRO_STATE)
    L = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    A = np.zeros(N_ATT)
    frame_dt = per_frame * dt
    at, reason = -1.0, 0
    tp, t_prev = 0.0, 0.0
    v_prev = (s[3], s[4], s[5])
    sig = (s[13], s[14], s[15], s[16])
    if tap[0]:
        estimator_start(EP, E, tp, s, tap[1])
    k = 0
    while k < n and reason == 0:
        t = k * dt
        ok, sp_thrust, sp_rates = cascade_frame(pos_step, note_thrust, take_estimate, K, S, Z, A, st, use_est, E, s,
                                                t, frame_dt, H, yaw_ref)
        if not ok:
            at, reason = t, 1
            break
        for _ in range(per_frame):
            tk = k * dt
            if not core_offboard_step(CS, G, GP, L, LP, integ, sat, gains, mix, k_thr, s, tk, dt, sp_thrust, sp_rates,
                                      inner_out):
                at, reason = tk, FALLBACK
                break
            sig = (inner_out[7], inner_out[8], inner_out[9], inner_out[10])
            p0, p1, p2 = s[0], s[1], s[2]
            yaw0 = quat_to_euler((s[6], s[7], s[8], s[9]))[2]
            v_prev = (s[3], s[4], s[5])
            plant_inputs_at(s, tp, faults, wind_on, wind_f, wind_terms)
            rotor_step(deriv, terms_at, s, prm, sig[0], sig[1], sig[2], sig[3], tp, dt, po)
            t_prev, tp = tp, tp + dt
            rp, _, _ = helix_reference(tk, H[0], H[1], H[2], H[3], H[4], H[5], H[6], H[7])
            e0, e1, e2 = rp[0] - p0, rp[1] - p1, rp[2] - p2
            tracking_add(tk, t_from, e0, e1, e2, metrics)
            heading_add(tk, t_from, yaw0, yaw_ref, metrics, HEADING)
            k += 1
            code = tracking_lost(s[0], s[1], s[2], s[6], s[7], s[8], s[9], e0, e1, e2, lim[0], lim[1], lim[2])
            if code != 0:
                at, reason = tk + dt, code
                break
            if k >= n:
                break
        if reason == 0 and tap[0]:
            estimator_feed(EP, E, tap, t_prev, tp, v_prev, s, sig, metrics)
    metrics[8] = k
    metrics[9], metrics[10] = at, reason


_KERNELS: dict[tuple[str, str], Any] = {}


def run_rates_ftc_coupled(*args: Any) -> None:
    run_rates(derivative_planar, coupled_terms, ftc_position_kstep, ftc_note_thrust, ftc_take_estimate, *args)


def run_rates_ftc_lumped(*args: Any) -> None:
    run_rates(derivative_planar_lumped, lumped_terms, ftc_position_kstep, ftc_note_thrust, ftc_take_estimate, *args)


def run_rates_pid_coupled(*args: Any) -> None:
    run_rates(derivative_planar, coupled_terms, pid_position_kstep, pid_note_thrust, pid_take_estimate, *args)


def run_rates_pid_lumped(*args: Any) -> None:
    run_rates(derivative_planar_lumped, lumped_terms, pid_position_kstep, pid_note_thrust, pid_take_estimate, *args)


_RATES_DRIVERS = {("ftc", "coupled"): run_rates_ftc_coupled, ("ftc", "lumped"): run_rates_ftc_lumped,
                  ("pid", "coupled"): run_rates_pid_coupled, ("pid", "lumped"): run_rates_pid_lumped}


def kernel_for(kind: str, coupling: str) -> Any:
    """The rates-path run kernel for a controller kind ("ftc": FTC and NTSM, "pid") and an arm coupling
    (numba caches a kernel per module-level driver, hence one driver each)."""
    key = (kind, coupling)
    if key not in _KERNELS:
        _KERNELS[key] = jit.kernel(_RATES_DRIVERS[key])
    return _KERNELS[key]


def core_arrays(core: AutopilotCore, frame_dt: float, dt: float) -> tuple[Any, Any, Any, Any, Any, float]:
    """A freshly armed OFFBOARD core as the kernel takes it: CS, the gyro path's parameters for a
    ``dt`` gyro, land-detector parameters, rate gains, mix, THR_MDL_FAC; refused when its offboard
    timeout would not outlast a frame."""
    if not core.of_loss_t > frame_dt:
        raise ValueError(f"COM_OF_LOSS_T {core.of_loss_t} s is not longer than a {frame_dt} s frame")
    inner = core._inner
    if inner is None:
        raise ValueError("the fast engine needs the core's compiled inner loop (numba)")
    CS = np.zeros(12)
    CS[6] = core.thrust_sp
    CS[8] = math.nan
    CS[9], CS[10], CS[11] = core.armed_t, core.disarm_land, core.disarm_prflt
    return (CS, np.array(core.gyro_params(dt), dtype=float), np.array(core.land.P, dtype=float), inner.gains,
            inner.mix, core.mixer.thr_fac)


def stage_array(stage: RatesStageGains, vehicle: VehicleModel) -> tuple[float, ...]:
    """The cascade's attitude stage as ``cascade_frame`` takes it."""
    return (*stage.c1, *stage.k1, stage.lam, *stage.rate_max_rad_s,
            len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n, stage.yaw_yield_from)


def fast_fly_rates(g: Any, plant_vehicle: VehicleModel, ctrl_vehicle: VehicleModel, scen: Scenario, limits: Limits,
                   est: Any, px4_version: str = "1.16") -> RunResult:
    """``sitl.campaign.run.fly_rates`` on the compiled kernel (same arguments, same result; ``est``
    holds the estimator's state and alarms afterwards). A flight the kernel leaves (FALLBACK) is
    flown again on the scalar engine from the start."""
    from companion.control.factory import make_controller
    from companion.control.rates import rates_stage_for
    from sitl.campaign.flight import TELEMETRY_HZ, fly_rates, px4_params

    f = flight_set_up(plant_vehicle, scen)
    dt = scen.dt_s
    per_frame = max(1, round(1.0 / (TELEMETRY_HZ * dt)))
    core = AutopilotCore(f.veh, px4_params(f.veh, px4_version))
    CS, GP, LP, gains, mix, k_thr = core_arrays(core, per_frame * dt, dt)
    rm = core.rate_max
    stage = dataclasses.replace(rates_stage_for(g, ctrl_vehicle), rate_max_rad_s=(rm[0], rm[1], rm[2]))
    ctrl = make_controller(g, ctrl_vehicle)
    kind, K, S, Z, adaptive = controller_arrays(ctrl, None)  # no motor model: the cascade's controller has none
    EP, E, tap_c = tap_arrays(est, ctrl_vehicle)
    kernel_for(kind, f.coupling)(K, S, Z, stage_array(stage, ctrl_vehicle), g.kind != "pid" and est is not None, CS,
                                 GP, LP, gains, mix, k_thr, f.H, scen.trajectory.yaw_rad, f.plant.prm, f.rows,
                                 *f.wind_args, f.s, round(scen.duration_s / dt), dt, per_frame,
                                 scen.metrics_from_s, limits_tuple(limits), EP, E, tap_c, f.metrics)
    if int(f.metrics[10]) == FALLBACK:  # the kernel worked on copies: the tap is as it was
        return fly_rates(g, plant_vehicle, ctrl_vehicle, scen, limits, est, "px4", px4_version)
    tap_results(est, E, f.metrics)
    return kernel_result(g.name, scen, f.metrics, S, adaptive)
