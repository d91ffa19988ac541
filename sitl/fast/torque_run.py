"""A whole torque-path run in one compiled kernel (issue #12, first engine): the FTC/NTSM controller,
the quad-X allocation, the rotor signals and the plant's rotor step with faults and wind, tracked as
``sitl.harness.experiment.run_one`` tracks it, from the very laws those call (``companion.jit.law``).
``fast_run_one`` takes what ``run_one`` takes and returns the same ``RunResult``; tests hold the two
equal. Controllers: FTC, NTSM and PID. Not yet: the per-rotor estimator, the rates path, batches of
runs per kernel call.

The rotor faults (``rotor_effects``), the wind and the helix are laws evaluated inside the kernel.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from companion import jit
from companion.control.allocation import QuadXAllocator, allocate_quadx
from companion.control.ftc import BacksteppingNtsmController
from companion.control.pid import PidController, pid_attitude, pid_position_stage
from companion.rotation import euler_rates_from_body, quat_to_euler
from companion.trajectory import Helix, helix_reference
from companion.vehicle import VehicleModel, signal_from_thrust
from sitl.fast.controllers import CompiledFtc, ftc_step
from sitl.harness.experiment import LOST_REASONS, Limits, RunResult, tracking_add, tracking_lost, tracking_rmse
from sitl.plant.compiled import FX, N_OUT, N_S, N_WK, CompiledPlant, coupled_terms, lumped_terms, rotor_step
from sitl.plant.faults import rotor_effects
from sitl.plant.rigid_body import derivative_planar, derivative_planar_lumped
from sitl.plant.wind import wind_force
from sitl.scenario import Scenario, start_state


@jit.law
def ftc_kstep(K: Any, S: Any, Z: Any, applied: Any, pos: Any, vel: Any, eta: Any, er: Any, bz: Any, rp: Any, rv: Any,
              ra: Any, yaw_ref: float, dt: float, out: Any) -> None:
    """The FTC/NTSM behind the run kernel's controller interface (``applied``: the last step's
    realized input, None-like (NaN) on the first step: ``note_applied``)."""
    C, EP, EA, NP, NA, AP, AA, J, F1 = K
    if applied[0] == applied[0]:  # not NaN
        S[2][0], S[2][1], S[2][2], S[2][3] = applied[0], applied[1], applied[2], applied[3]
    ftc_step(C, EP, EA, NP, NA, AP, AA, J, F1, pos, vel, eta, er, bz, rp, rv, ra, yaw_ref, 0.0, dt, S, Z, out)


@jit.law
def pid_kstep(K: Any, S: Any, Z: Any, applied: Any, pos: Any, vel: Any, eta: Any, er: Any, bz: Any, rp: Any, rv: Any,
              ra: Any, yaw_ref: float, dt: float, out: Any) -> None:
    """The PID behind the run kernel's controller interface. ``S`` rows: position integrators,
    attitude integrators, xi|xi_dot, [started]."""
    Kc, kpp, kdp, kip, kpa, kda, kia, int_max = K
    U1, phi_d, theta_d, x1d, x1d_dot, _ = pid_position_stage(Kc, kpp, kdp, kip, pos, vel, eta[2], bz, rp, rv, ra,
                                                             yaw_ref, 0.0, dt, S[0], S[2][0:2], S[2][2:4], S[3])
    ua = pid_attitude(kpa, kda, kia, int_max, eta, er, x1d, x1d_dot, dt, S[1])
    out[0], out[1], out[2], out[3], out[4], out[5] = U1, ua[0], ua[1], ua[2], phi_d, theta_d


@jit.law
def run_torque(deriv: Any, terms_at: Any, ctrl_step: Any, K: Any, col: Any, B: Any, tmax: float, k_thr: float, H: Any,
               yaw_ref: float, prm: Any, faults: Any, wind_on: bool, wind_f: Any, wind_terms: Any, s: Any, S: Any,
               Z: Any, n: int, dt: float, t_from: float, lim: Any, metrics: Any) -> None:
    """``n`` steps of ``run_one`` (rotor fault model) from the plant work array ``s`` (compiled.py's
    layout) and the controller state ``S``/``Z`` (controllers.py). ``faults``: the rotor faults as
    ``sitl.plant.faults.rotor_effects`` rows; ``H``: the helix (r, w, climb, origin 3, t0, ramp); ``lim``:
    (error [m], cos of the tilt limit, floor z [m]). ``metrics`` (zeros in): ``tracking_add``'s
    accumulator (8), steps, diverged at [s] (-1: no), the ``tracking_lost`` code."""
    po = np.zeros(N_OUT)
    ctrl_out = np.zeros(6)
    applied = (math.nan, 0.0, 0.0, 0.0)
    k = 0
    at, reason = -1.0, 0
    for k in range(n):
        t = k * dt
        p0, p1, p2 = s[0], s[1], s[2]
        q = (s[6], s[7], s[8], s[9])
        roll, pitch, yaw = quat_to_euler(q)
        er = euler_rates_from_body(roll, pitch, s[10], s[11], s[12])
        w_, x_, y_, z_ = q
        bz = (2.0 * (x_ * z_ + w_ * y_), 2.0 * (y_ * z_ - w_ * x_), 1.0 - 2.0 * (x_ * x_ + y_ * y_))
        rp, rv, ra = helix_reference(t, H[0], H[1], H[2], H[3], H[4], H[5], H[6], H[7])
        ctrl_step(K, S, Z, applied, (p0, p1, p2), (s[3], s[4], s[5]), (roll, pitch, yaw), er, bz, rp, rv, ra,
                  yaw_ref, dt, ctrl_out)
        u0, u1, u2, u3 = ctrl_out[0], ctrl_out[1], ctrl_out[2], ctrl_out[3]
        if not (math.isfinite(u0) and math.isfinite(u1) and math.isfinite(u2) and math.isfinite(u3)):
            at, reason = t, 1
            break
        T0, T1, T2, T3, a0, a1, a2, a3 = allocate_quadx(u0, u1, u2, u3, col, B, tmax)
        applied = (a0, a1, a2, a3)  # note_applied, at the next step
        eff, bias, stuck = rotor_effects(t, faults)
        for i in range(4):
            s[FX + i], s[FX + 4 + i], s[FX + 8 + i] = eff[i], bias[i], stuck[i]
        if wind_on:
            wf = wind_force(t, wind_f, wind_terms)
            s[FX + 12], s[FX + 13], s[FX + 14], s[FX + 15] = wf[0], wf[1], wf[2], 1.0
        rotor_step(deriv, terms_at, s, prm, signal_from_thrust(T0, tmax, k_thr), signal_from_thrust(T1, tmax, k_thr),
                   signal_from_thrust(T2, tmax, k_thr), signal_from_thrust(T3, tmax, k_thr), t, dt, po)
        e0, e1, e2 = rp[0] - p0, rp[1] - p1, rp[2] - p2  # Tracking.add, on the step's start
        tracking_add(t, t_from, e0, e1, e2, metrics)
        # Tracking.check on the new state at t + dt
        code = tracking_lost(s[0], s[1], s[2], s[6], s[7], s[8], s[9], e0, e1, e2, lim[0], lim[1], lim[2])
        if code != 0:
            at, reason = t + dt, code
            break
    metrics[8] = k + 1
    metrics[9], metrics[10] = at, reason


def run_ftc_coupled(*args: Any) -> None:
    run_torque(derivative_planar, coupled_terms, ftc_kstep, *args)


def run_ftc_lumped(*args: Any) -> None:
    run_torque(derivative_planar_lumped, lumped_terms, ftc_kstep, *args)


def run_pid_coupled(*args: Any) -> None:
    run_torque(derivative_planar, coupled_terms, pid_kstep, *args)


def run_pid_lumped(*args: Any) -> None:
    run_torque(derivative_planar_lumped, lumped_terms, pid_kstep, *args)


_KERNELS: dict[tuple[str, str], Any] = {}
_DRIVERS = {("ftc", "coupled"): run_ftc_coupled, ("ftc", "lumped"): run_ftc_lumped,
            ("pid", "coupled"): run_pid_coupled, ("pid", "lumped"): run_pid_lumped}


def kernel_for(kind: str, coupling: str) -> Any:
    """The run kernel for a controller kind ("ftc": FTC and NTSM, "pid") and an arm coupling."""
    key = (kind, coupling)
    if key not in _KERNELS:
        _KERNELS[key] = jit.kernel(_DRIVERS[key])
    return _KERNELS[key]


def fast_run_one(controller: Any, vehicle: VehicleModel, scenario: Scenario,
                 limits: Limits | None = None) -> RunResult:
    """``run_one(controller, vehicle, scenario, "rotor", limits=limits)`` on the compiled kernel (the FTC,
    NTSM or PID controller objects; their state comes back into them only as the result's estimates)."""
    if not isinstance(controller, BacksteppingNtsmController | PidController):
        raise ValueError(f"the fast engine flies the FTC, NTSM and PID, not {type(controller).__name__}")
    veh = scenario.vehicle_for(vehicle)
    traj = scenario.trajectory
    if not isinstance(traj, Helix):
        raise ValueError(f"the fast engine flies helix references only, got {type(traj).__name__}")
    faults = scenario.faults("rotor")
    plant = CompiledPlant(veh, faults=faults, wind=scenario.wind, ground_z_m=None, coupling=veh.arm.coupling)
    if not plant.compiled:
        raise ValueError("the fast engine needs the planar plant (arm in the body x-z plane, no drag)")
    alloc = QuadXAllocator(veh)
    rs = veh.rotors
    dt = scenario.dt_s
    n = round(scenario.duration_s / dt)
    state = start_state(plant, veh, scenario, "rotor")
    controller.reset()
    if isinstance(controller, BacksteppingNtsmController):
        controller.set_actuator_model(rs.motor_time_constant_s)
        cf = CompiledFtc(controller)
        kind, S, Z = "ftc", cf.S, cf.Z
        K: tuple[Any, ...] = cf.consts
        adaptive = controller.adaptive
    else:
        gn = controller.gains
        kind, S, Z = "pid", np.zeros((4, 4)), np.zeros((1, 1))
        K = (controller._K, *(tuple(float(x) for x in v) for v in (gn.kp_position, gn.kd_position, gn.ki_position,
                                                                 gn.kp_attitude, gn.kd_attitude, gn.ki_attitude,
                                                                 controller.int_attitude_max)))
        adaptive = False
    s = np.zeros(N_WK)
    s[:N_S] = (*state.position_m, *state.velocity_m_s, *state.attitude_q, *state.body_rates_rad_s,
               *state.motor_signal, *state.arm_joint, 1.0 if state.landed else 0.0)
    rows = np.array(faults.rotor_rows(), dtype=float).reshape(-1, 11)
    wind = scenario.wind
    wterms = np.zeros((3, max(1, max(len(c) for c in wind._terms)), 3))
    for axis, comps in enumerate(wind._terms):
        for j, c in enumerate(comps):
            wterms[axis, j] = c
    lim = limits or Limits()
    cos_tilt = math.cos(math.radians(lim.tilt_deg))
    o = traj.origin_m
    H = (traj.radius_m, traj.omega_rad_s, traj.climb_m_s, o[0], o[1], o[2], traj.t0_s, traj.ramp_s)
    coupling = "coupled" if plant.coupling == "coupled" and plant.arm.enabled else "lumped"
    metrics = np.zeros(11)
    kernel_for(kind, coupling)(K, tuple(tuple(r) for r in alloc.col), tuple(tuple(r) for r in alloc.B),
                               rs.max_thrust_n, rs.thr_mdl_fac, H, traj.yaw_rad, plant.prm, rows, wind.active,
                               tuple(wind.force_n), wterms, s, S, Z, n, dt, scenario.metrics_from_s,
                               (lim.error_m, cos_tilt, lim.floor_z_m), metrics)
    rmse = tracking_rmse(metrics)
    diverged = metrics[9] >= 0.0
    return RunResult(controller.name, scenario.name, "rotor", rmse, [float(metrics[i]) for i in (3, 4, 5)], diverged,
                     float(metrics[9]) if diverged else None, int(metrics[8]),
                     [float(x) for x in S[0]] if adaptive else [], [float(x) for x in S[1]] if adaptive else [],
                     None, LOST_REASONS[int(metrics[10])] if diverged else None, float(metrics[6]))
