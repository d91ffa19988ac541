"""A whole torque-path run in one compiled kernel (the fast engine's torque path): the
FTC/NTSM or PID controller, the quad-X allocation, the rotor signals and the plant's rotor step with
faults and wind, tracked as ``sitl.harness.experiment.run_one`` tracks it, with the per-rotor estimator
fed as ``sitl.campaign.run.EstimatorTap`` feeds it, all from the very laws those call
(``companion.jit.law``). ``fast_run_one`` takes what ``run_one`` takes and returns the same
``RunResult``; tests hold the two equal. One kernel call flies one run (its set-up is a few hundred
microseconds against ~15 ms of flight); ``sitl.campaign.execute`` batches runs per pool or Dask task.
The set-up helpers here (``flight_set_up``, ``controller_arrays``, ``tap_arrays``) serve the rates
path's kernel too (rates_run.py).

The rotor faults (``rotor_effects``), the wind and the helix are laws evaluated inside the kernel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from companion import jit
from companion.control.allocation import QuadXAllocator, allocate_quadx, limit_roll_pitch_first, limit_yaw_last
from companion.control.ftc import BacksteppingNtsmController
from companion.control.pid import PidController, pid_attitude, pid_position_stage
from companion.estimation.rotor_box_ls import (
    ALARM_RHO,
    N_E,
    RAISED,
    RHO,
    BoxLsConfig,
    BoxLsRotorEstimator,
    box_ls_constants,
    box_ls_update,
)
from companion.rotation import euler_rates_from_body, quat_to_euler, world_to_body
from companion.trajectory import Helix, helix_reference
from companion.vehicle import VehicleModel, signal_from_thrust
from sitl.fast.controllers import CompiledFtc, ftc_step
from sitl.harness.experiment import (
    LOST_REASONS,
    Limits,
    RunResult,
    heading_add,
    heading_stats,
    tracking_add,
    tracking_lost,
    tracking_rmse,
)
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
    C, EP, EA, NP, NA, AP, AA, J, F1, L, SCH = K
    if applied[0] == applied[0]:  # not NaN
        S[2][0], S[2][1], S[2][2], S[2][3] = applied[0], applied[1], applied[2], applied[3]
    ftc_step(C, EP, EA, NP, NA, AP, AA, J, F1, L, SCH, pos, vel, eta, er, bz, rp, rv, ra, yaw_ref, 0.0, dt, S, Z,
             out)


@jit.law
def pid_kstep(K: Any, S: Any, Z: Any, applied: Any, pos: Any, vel: Any, eta: Any, er: Any, bz: Any, rp: Any, rv: Any,
              ra: Any, yaw_ref: float, dt: float, out: Any) -> None:
    """The PID behind the run kernel's controller interface. ``S`` rows: position integrators,
    attitude integrators, xi|xi_dot, [started, authority envelope]."""
    Kc, kpp, kdp, kip, kpa, kda, kia, int_max, L, SCH = K
    U1, phi_d, theta_d, x1d, x1d_dot, _ = pid_position_stage(Kc, kpp, kdp, kip, SCH, pos, vel, eta[2], bz, rp, rv,
                                                             ra, yaw_ref, 0.0, dt, S[0], S[2][0:2], S[2][2:4], S[3],
                                                             S[3][1:2], -1.0)
    ua = pid_attitude(kpa, kda, kia, int_max, eta, er, x1d, x1d_dot, dt, S[1])
    U1, tx, ty = limit_roll_pitch_first(L, U1, ua[0], ua[1])
    tz = limit_yaw_last(L, U1, tx, ty, ua[2])
    out[0], out[1], out[2], out[3], out[4], out[5] = U1, tx, ty, tz, phi_d, theta_d

@jit.law
def plant_inputs_at(s: Any, t: float, faults: Any, wind_on: bool, wind_f: Any, wind_terms: Any) -> None:
    """The step's inputs into the plant work array at the plant's time t [s]: the rotor faults'
    effects (``rotor_effects`` rows) and the wind's world force, as ``CompiledPlant._load`` puts them."""
    eff, bias, stuck = rotor_effects(t, faults)
    for i in range(4):
        s[FX + i], s[FX + 4 + i], s[FX + 8 + i] = eff[i], bias[i], stuck[i]
    if wind_on:
        wf = wind_force(t, wind_f, wind_terms)
        s[FX + 12], s[FX + 13], s[FX + 14], s[FX + 15] = wf[0], wf[1], wf[2], 1.0


TAP_ALARM_T, TAP_RHO_AFTER = 11, 15  # metrics slots of the estimator tap
HEADING = 16  # metrics slots of heading_add (sum of squares, max |e| [rad])
N_METRICS = 18


@jit.law
def estimator_start(EP: Any, E: Any, t: float, s: Any, g: float) -> None:
    """``EstimatorTap.start``: the first sample, the plant's lagged motor signals at t = 0."""
    box_ls_update(EP, E, t, (s[13], s[14], s[15], s[16]), (0.0, 0.0, g), (s[10], s[11], s[12]), False)


@jit.law
def estimator_feed(EP: Any, E: Any, tap: Any, t0: float, t1: float, v0: Any, s: Any, sig: Any, metrics: Any) -> None:
    """``EstimatorTap.feed``: what HIGHRES_IMU and ACTUATOR_OUTPUT_STATUS carry after the step from t0
    to t1 (``s``: the new plant state), the alarms' times and the faulted rotor's estimate at t_rho
    into ``metrics``."""
    dt = t1 - t0
    g = tap[1]
    f = ((s[3] - v0[0]) / dt, (s[4] - v0[1]) / dt, (s[5] - v0[2]) / dt + g)
    fb = world_to_body((s[6], s[7], s[8], s[9]), f)
    mask = box_ls_update(EP, E, t1, sig, fb, (s[10], s[11], s[12]), False)
    if mask > 0:
        for i in range(4):
            if mask >> i & 1:
                metrics[TAP_ALARM_T + i] = t1
    rotor = tap[3]
    if rotor >= 0 and metrics[TAP_RHO_AFTER] != metrics[TAP_RHO_AFTER] and t1 >= tap[2] - 1e-9:
        metrics[TAP_RHO_AFTER] = E[RHO + rotor]


@jit.law
def collective_effectiveness(E: Any) -> float:
    """``RotorEstimatorBase.collective_effectiveness``: flagged rotors at their estimate (floored at
    0.5), the others at 1, averaged; NaN before any alarm."""
    total = 0.0
    raised = False
    for i in range(4):
        if E[RAISED + i] != 0.0:
            raised = True
            total += max(0.5, E[RHO + i])
        else:
            total += 1.0
    return total / 4.0 if raised else math.nan


@jit.law
def ftc_take_estimate(S: Any, rho1: float) -> None:
    """The estimator's collective effectiveness as the FTC's (and NTSM's) rho_hat1 after an alarm,
    on both paths, as the companion does (``companion/control_step.py``); the FTC's state layout
    (controllers.py) is the same on both."""
    S[0][0] = rho1


@jit.law
def pid_take_estimate(S: Any, rho1: float) -> None:
    """The PID takes no estimate (the companion's rule: ``use_estimate`` is off for it)."""


@jit.law
def run_torque(deriv: Any, terms_at: Any, ctrl_step: Any, take_estimate: Any, K: Any, col: Any, B: Any,
               tmax: float, attitude_first: bool, k_thr: float, H: Any, yaw_ref: float, prm: Any, faults: Any,
               wind_on: bool, wind_f: Any, wind_terms: Any, s: Any, S: Any, Z: Any, n: int, dt: float,
               t_from: float, lim: Any, EP: Any, E: Any, tap: Any, metrics: Any) -> None:
    """``n`` steps of ``run_one`` (rotor fault model) from the plant work array ``s`` (compiled.py's
    layout) and the controller state ``S``/``Z`` (controllers.py). ``faults``: the rotor faults as
    ``sitl.plant.faults.rotor_effects`` rows; ``H``: the helix (r, w, climb, origin 3, t0, ramp); ``lim``:
    (error [m], cos of the tilt limit, floor z [m]). ``EP``/``E``: the per-rotor estimator's constants and
    state (``rotor_box_ls``), fed as ``EstimatorTap.on_step`` feeds it when ``tap`` (on, g, t_rho [s],
    rotor index) is on; then, after each step, ``take_estimate(S, rho1)`` hands the controller the
    estimate for the next (the FTC's rho_hat1 after an alarm; nothing for the PID). ``metrics`` (zeros in):
    ``tracking_add``'s accumulator (8), steps, diverged at [s] (-1: no), the ``tracking_lost`` code,
    ``estimator_tap``'s (alarm times 4, rho after onset), then ``heading_add``'s (2)."""
    po = np.zeros(N_OUT)
    ctrl_out = np.zeros(6)
    applied = (math.nan, 0.0, 0.0, 0.0)
    k = 0
    at, reason = -1.0, 0
    tp = 0.0  # the plant's clock: PlantState.t_s, accumulated as the CPython plant does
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
        T0, T1, T2, T3, a0, a1, a2, a3 = allocate_quadx(u0, u1, u2, u3, col, B, tmax, attitude_first)
        applied = (a0, a1, a2, a3)  # note_applied, at the next step
        plant_inputs_at(s, tp, faults, wind_on, wind_f, wind_terms)
        if tap[0] and k == 0:
            estimator_start(EP, E, tp, s, tap[1])
        sig = (signal_from_thrust(T0, tmax, k_thr), signal_from_thrust(T1, tmax, k_thr),
               signal_from_thrust(T2, tmax, k_thr), signal_from_thrust(T3, tmax, k_thr))
        v_prev = (s[3], s[4], s[5])
        rotor_step(deriv, terms_at, s, prm, sig[0], sig[1], sig[2], sig[3], tp, dt, po)
        t_new = tp + dt
        e0, e1, e2 = rp[0] - p0, rp[1] - p1, rp[2] - p2  # Tracking.add, on the step's start
        tracking_add(t, t_from, e0, e1, e2, metrics)
        heading_add(t, t_from, yaw, yaw_ref, metrics, HEADING)  # yaw: the step's start, as p0
        if tap[0] and k % 4 == 3:
            estimator_feed(EP, E, tap, tp, t_new, v_prev, s, sig, metrics)
        if tap[0]:  # as the campaign's estimate_hook, after each step's estimator feed
            rho1 = collective_effectiveness(E)
            if rho1 == rho1:
                take_estimate(S, rho1)
        tp = t_new
        # Tracking.check on the new state at t + dt
        code = tracking_lost(s[0], s[1], s[2], s[6], s[7], s[8], s[9], e0, e1, e2, lim[0], lim[1], lim[2])
        if code != 0:
            at, reason = t + dt, code
            break
    metrics[8] = k + 1
    metrics[9], metrics[10] = at, reason


def run_ftc_coupled(*args: Any) -> None:
    run_torque(derivative_planar, coupled_terms, ftc_kstep, ftc_take_estimate, *args)


def run_ftc_lumped(*args: Any) -> None:
    run_torque(derivative_planar_lumped, lumped_terms, ftc_kstep, ftc_take_estimate, *args)


def run_pid_coupled(*args: Any) -> None:
    run_torque(derivative_planar, coupled_terms, pid_kstep, pid_take_estimate, *args)


def run_pid_lumped(*args: Any) -> None:
    run_torque(derivative_planar_lumped, lumped_terms, pid_kstep, pid_take_estimate, *args)


_KERNELS: dict[tuple[str, str], Any] = {}
_DRIVERS = {("ftc", "coupled"): run_ftc_coupled, ("ftc", "lumped"): run_ftc_lumped,
            ("pid", "coupled"): run_pid_coupled, ("pid", "lumped"): run_pid_lumped}


def kernel_for(kind: str, coupling: str) -> Any:
    """The run kernel for a controller kind ("ftc": FTC and NTSM, "pid") and an arm coupling."""
    key = (kind, coupling)
    if key not in _KERNELS:
        _KERNELS[key] = jit.kernel(_DRIVERS[key])
    return _KERNELS[key]


def controller_arrays(controller: Any, motor_time_constant_s: float | None) -> tuple[str, Any, Any, Any, bool]:
    """A controller object, reset, as the kernels take it: (kind, constants K, state S, state Z,
    adaptive); ``motor_time_constant_s``: the FTC's actuator model (None: the controller's own)."""
    controller.reset()
    if isinstance(controller, BacksteppingNtsmController):
        if motor_time_constant_s is not None:
            controller.set_actuator_model(motor_time_constant_s)
        cf = CompiledFtc(controller)
        return "ftc", cf.consts, cf.S, cf.Z, controller.adaptive
    if isinstance(controller, PidController):
        gn = controller.gains
        K = (controller._K, *(tuple(float(x) for x in v) for v in (gn.kp_position, gn.kd_position, gn.ki_position,
                                                                 gn.kp_attitude, gn.kd_attitude, gn.ki_attitude,
                                                                 controller.int_attitude_max)),
             tuple(float(x) for x in controller._L), tuple(float(x) for x in controller._sch))
        return "pid", K, np.zeros((4, 4)), np.zeros((1, 1)), False
    raise ValueError(f"the fast engine flies the FTC, NTSM and PID, not {type(controller).__name__}")


def plant_arrays(plant: CompiledPlant, state: Any, scenario: Scenario) -> tuple[Any, Any, Any]:
    """The plant's work array at ``state``, the rotor faults' rows and the wind's terms."""
    s = np.zeros(N_WK)
    s[:N_S] = (*state.position_m, *state.velocity_m_s, *state.attitude_q, *state.body_rates_rad_s,
               *state.motor_signal, *state.arm_joint, 1.0 if state.landed else 0.0)
    rows = np.array(scenario.faults("rotor").rotor_rows(), dtype=float).reshape(-1, 11)
    wind = scenario.wind
    wterms = np.zeros((3, max(1, max(len(c) for c in wind._terms)), 3))
    for axis, comps in enumerate(wind._terms):
        for j, c in enumerate(comps):
            wterms[axis, j] = c
    return s, rows, wterms


def tap_arrays(tap: Any, vehicle: VehicleModel) -> tuple[Any, Any, tuple[bool, float, float, int]]:
    """An ``EstimatorTap`` (or None: an idle estimator of the same types, so one kernel serves both) as
    the kernels take it: constants, state, (on, g, t_rho, rotor index)."""
    if tap is None:
        return box_ls_constants(vehicle, BoxLsConfig()), np.zeros(N_E), (False, 0.0, 0.0, -1)
    est = tap.estimator
    if not isinstance(est, BoxLsRotorEstimator):
        raise ValueError(f"the fast engine carries the box_ls estimators, not {type(est).__name__}")
    if tap.esc is not None:
        raise ValueError("the fast engine feeds the estimator motor commands, not ESC rpm (a vehicle with max_rpm)")
    E = np.array(est.E, dtype=float)
    t_rho = math.inf if tap.t_rho is None else tap.t_rho
    return est.P, E, (True, tap.g, t_rho, -1 if tap.rotor is None else tap.rotor - 1)


def tap_results(tap: Any, E: Any, metrics: Any) -> None:
    """The kernel's estimator state back into the tap: what ``EstimatorTap`` would hold after the run."""
    if tap is None:
        return
    est = tap.estimator
    est.E[:] = [float(x) for x in E]
    alarms = [(i + 1, float(metrics[TAP_ALARM_T + i]), float(E[ALARM_RHO + i])) for i in range(4) if E[RAISED + i]]
    est.alarms = sorted(alarms, key=lambda a: (a[1], a[0]))
    rho = metrics[TAP_RHO_AFTER]
    tap.rho_after_onset = None if rho != rho else round(float(rho), 4)


@dataclass(frozen=True)
class FlightSetUp:
    """What both run kernels take from a scenario: the vehicle flown, the compiled plant, its work
    array, the faults' rows, the wind's terms, the helix tuple, the arm coupling, zeroed metrics."""

    veh: VehicleModel
    plant: CompiledPlant
    s: Any
    rows: Any
    wind_terms: Any
    H: tuple[float, ...]
    coupling: str
    metrics: Any

    @property
    def wind_args(self) -> tuple[bool, tuple[float, ...], Any]:
        """The kernels' wind arguments: on, the mean world force [N], the gust terms."""
        wind = self.plant.wind
        return wind.active, tuple(wind.force_n), self.wind_terms


def flight_set_up(vehicle: VehicleModel, scenario: Scenario) -> FlightSetUp:
    """``FlightSetUp`` for ``vehicle`` flying ``scenario``; a clear error for what the kernels cannot fly."""
    traj = scenario.trajectory
    if not isinstance(traj, Helix):
        raise ValueError(f"the fast engine flies helix references only, got {type(traj).__name__}")
    veh = scenario.vehicle_for(vehicle)
    plant = CompiledPlant(veh, faults=scenario.faults("rotor"), wind=scenario.wind, ground_z_m=None,
                          coupling=veh.arm.coupling)
    if not plant.compiled:
        raise ValueError("the fast engine needs the planar plant (arm in the body x-z plane, no drag)")
    s, rows, wterms = plant_arrays(plant, start_state(plant, veh, scenario, "rotor"), scenario)
    o = traj.origin_m
    H = (traj.radius_m, traj.omega_rad_s, traj.climb_m_s, o[0], o[1], o[2], traj.t0_s, traj.ramp_s)
    coupling = "coupled" if plant.coupling == "coupled" and plant.arm.enabled else "lumped"
    metrics = np.zeros(N_METRICS)
    metrics[TAP_RHO_AFTER] = math.nan
    return FlightSetUp(veh, plant, s, rows, wterms, H, coupling, metrics)


def limits_tuple(lim: Limits) -> tuple[float, float, float]:
    """``tracking_lost``'s limits: (error [m], cos of the tilt limit, floor z [m])."""
    return lim.error_m, math.cos(math.radians(lim.tilt_deg)), lim.floor_z_m


def kernel_result(name: str, scenario: Scenario, metrics: Any, S: Any, adaptive: bool) -> RunResult:
    """The ``RunResult`` a run kernel's metrics and controller state describe."""
    diverged = metrics[9] >= 0.0
    return RunResult(name, scenario.name, "rotor", tracking_rmse(metrics), [float(metrics[i]) for i in (3, 4, 5)],
                     diverged, float(metrics[9]) if diverged else None, int(metrics[8]),
                     [float(x) for x in S[0]] if adaptive else [], [float(x) for x in S[1]] if adaptive else [],
                     None, LOST_REASONS[int(metrics[10])] if diverged else None, float(metrics[6]),
                     *heading_stats(metrics, HEADING, metrics[7]))


def fast_run_one(controller: Any, vehicle: VehicleModel, scenario: Scenario, limits: Limits | None = None,
                 tap: Any = None) -> RunResult:
    """``run_one(controller, vehicle, scenario, "rotor", limits=limits, on_step=tap.on_step)`` on the
    compiled kernel (the FTC, NTSM or PID controller objects, whose state comes back only as the
    result's estimates; ``tap``: a ``sitl.campaign.run.EstimatorTap`` with a box_ls estimator, which
    holds the estimator's state and alarms afterwards as it would on the scalar engine)."""
    f = flight_set_up(vehicle, scenario)
    alloc = QuadXAllocator(f.veh)
    rs = f.veh.rotors
    dt = scenario.dt_s
    kind, K, S, Z, adaptive = controller_arrays(controller, rs.motor_time_constant_s)
    EP, E, tap_c = tap_arrays(tap, f.veh)
    kernel_for(kind, f.coupling)(K, tuple(tuple(r) for r in alloc.col), tuple(tuple(r) for r in alloc.B),
                                 rs.max_thrust_n, alloc.attitude_first, rs.thr_mdl_fac, f.H,
                                 scenario.trajectory.yaw_rad, f.plant.prm, f.rows, *f.wind_args, f.s, S, Z,
                                 round(scenario.duration_s / dt), dt, scenario.metrics_from_s,
                                 limits_tuple(limits or Limits()), EP, E, tap_c, f.metrics)
    tap_results(tap, E, f.metrics)
    return kernel_result(controller.name, scenario, f.metrics, S, adaptive)
