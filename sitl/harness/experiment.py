"""In-process experiments: a controller flies the plant through a scenario (no MAVLink).

``run_one`` closes the loop at the scenario's dt (1 kHz): measurement from the plant state ->
controller -> (paper fault model) U1..U4 straight into the plant's paper mode with the Eq. (8)
fault, or (rotor fault model) quad-X allocation with priority desaturation -> rotor signals -> the
plant's rotor mode with per-rotor faults, saturation and motor lag. The ESOs are told the input
actually applied (after allocation and saturation; docs/design/control.md 5.2 item 3).

Metrics (docs/design/control.md 4.3): e = p_d - p per axis for samples with t >= the fault onset; RMSE and MAE
(maximum absolute error). Beside them (ours) the heading error psi_d - psi, wrapped, as an RMSE and
a maximum in degrees: an arm works in the body frame, and a controller that lets its heading go to
save collective must show what it costs. A run whose state goes non-finite, whose position error exceeds
``DIVERGED_ERROR_M`` or whose tilt exceeds ``DIVERGED_TILT_DEG`` stops and is reported as
diverged, with the time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.control.allocation import QuadXAllocator
from companion.control.common import measure, wrap_pi
from companion.control.factory import Controller, make_controller
from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import FtcGains, PidGains, default_gains_path, load_gains
from companion.jit import law
from companion.rotation import quat_to_euler
from companion.vehicle import VehicleModel
from sitl.plant.jsbsim_engine import make_plant
from sitl.scenario import Scenario, start_state

DIVERGED_ERROR_M = 5.0
DIVERGED_TILT_DEG = 80.0


@dataclass
class RunResult:
    controller: str
    scenario: str
    fault_model: str
    rmse_m: list[float]
    mae_m: list[float]
    diverged: bool = False
    diverged_at_s: float | None = None
    steps: int = 0
    final_rho_hat: list[float] = field(default_factory=list)
    final_b_hat: list[float] = field(default_factory=list)
    series: dict[str, list[Any]] | None = None
    diverged_reason: str | None = None  # "error", "tilt", "ground" or "non-finite"
    max_error_m: float = 0.0  # largest |p_d - p| over the metrics window
    heading_rmse_deg: float = math.nan  # RMSE of psi_d - psi (wrapped) over the metrics window
    heading_max_deg: float = math.nan  # its largest magnitude

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {"rmse_m": self.rmse_m, "mae_m": self.mae_m, "diverged": self.diverged}
        if self.diverged:
            out["diverged_at_s"] = self.diverged_at_s
        if self.final_rho_hat:
            out["rho_hat_final"] = self.final_rho_hat
            out["b_hat_final"] = self.final_b_hat
        return out


SERIES_KEYS = (
    "t", "x", "y", "z", "x_ref", "y_ref", "z_ref", "ex", "ey", "ez", "roll", "pitch", "yaw",
    "roll_sp", "pitch_sp", "U1", "U2", "U3", "U4", "U1_applied", "U2_applied", "U3_applied", "U4_applied",
    "rho1", "rho2", "rho3", "rho4", "ub1", "ub2", "ub3", "ub4",
    "rho1_hat", "rho2_hat", "rho3_hat", "rho4_hat", "ub1_hat", "ub2_hat", "ub3_hat", "ub4_hat",
    "dist_ax", "dist_ay", "dist_az", "dist_droll", "dist_dpitch", "dist_dyaw",
    "z3_px", "z3_py", "z3_pz", "z3_roll", "z3_pitch", "z3_yaw", "s_px", "s_py", "s_pz",
    "arm_fx", "arm_fy", "arm_fz", "arm_mx", "arm_my", "arm_mz",
)


def run_one(
    controller: Controller,
    vehicle: VehicleModel,
    scenario: Scenario,
    fault_model: str = "paper",
    engine: str = "native",
    coupling: str | None = None,
    record: bool = False,
    limits: Limits | None = None,
    on_step: Callable[[int, Any, Any, list[float] | None], None] | None = None,
    compiled: bool | None = None,
) -> RunResult:
    """Fly ``scenario`` with ``controller``; ``vehicle`` is the plant's (the controller keeps
    its own model, so model-mismatch studies pass different vehicles). ``limits`` say when the run
    is lost (default: 5 m, 80 deg, no floor); ``on_step(k, state, new_state, rotor_signals)`` sees
    every step (rotor signals None in paper mode), e.g. to feed an estimator. ``compiled``: an FTC or
    NTSM steps on its compiled laws (``sitl.fast.controllers.CompiledFtc``, the same bits; the
    object holds the final state afterwards); None: when numba is there and nothing is recorded."""
    veh = scenario.vehicle_for(vehicle)
    faults = scenario.faults(fault_model)
    if coupling is None:
        # paper mode reproduces the paper (docs/design/control.md 1.2 lumped arm, as the independent
        # implementation of docs/design/control.md 4.8 did); the rotor fault model flies the physical
        # plant (coupled multibody arm)
        coupling = "lumped" if fault_model == "paper" else veh.arm.coupling
    if engine == "jsbsim":
        coupling = "lumped"
    plant = make_plant(engine, veh, faults=faults, wind=scenario.wind, ground_z_m=None, coupling=coupling)
    alloc = QuadXAllocator(veh)
    rotors = veh.rotors
    dt = scenario.dt_s
    traj = scenario.trajectory
    state = start_state(plant, veh, scenario, fault_model)
    controller.reset()
    if hasattr(controller, "set_actuator_model"):
        # rotors lag; the paper's generalized inputs act at once
        controller.set_actuator_model(0.0 if fault_model == "paper" else rotors.motor_time_constant_s)
    n = round(scenario.duration_s / dt)
    track = Tracking(scenario.metrics_from_s, limits or Limits())
    series: dict[str, list[Any]] | None = {k: [] for k in SERIES_KEYS} if record else None
    is_ftc = isinstance(controller, BacksteppingNtsmController)
    m_ctrl = getattr(controller, "m", veh.total_mass_kg)
    stepper = compiled_stepper(controller, compiled, record)
    ctrl_obj, controller = controller, stepper or controller
    k = 0
    try:
        for k in range(n):
            t = k * dt
            meas = measure(t, state.position_m, state.velocity_m_s, state.attitude_q, state.body_rates_rad_s)
            ref = traj(t)
            out = controller.step(meas, ref, dt)
            u = out.u
            if not all(math.isfinite(c) for c in u):
                track.stop(t, "non-finite")
                break
            signals: list[float] | None = None
            if fault_model == "paper":
                applied = u
                controller.note_applied(applied)
                new = plant.step_generalized(state, u, dt)
            else:
                T, applied = alloc.allocate(u)
                controller.note_applied(applied)
                signals = [rotors.signal_from_thrust(x) for x in T]
                new = plant.step_rotor(state, signals, dt)
            e = track.add(t, state.position_m, ref.position_m, state.attitude_q, ref.yaw_rad)
            if series is not None:
                _record(series, t, state, new, meas, ref, out, applied, e, controller, is_ftc, plant, m_ctrl)
            if on_step is not None:
                on_step(k, state, new, signals)
            state = new
            if track.check(t + dt, state.position_m, state.attitude_q, e):
                break
    finally:
        if hasattr(plant, "close"):
            plant.close()
        if stepper is not None:
            stepper.write_back()
            controller = ctrl_obj
    adaptive = bool(getattr(controller, "adaptive", False))  # PID and NTSM have no estimates to report
    return RunResult(controller.name, scenario.name, fault_model, track.rmse(), track.mx, track.diverged_at is not None,
                     track.diverged_at, k + 1, list(controller.rho_hat) if adaptive else [],
                     list(controller.b_hat) if adaptive else [], series, track.reason, track.max_norm,
                     *track.heading_deg())


@dataclass(frozen=True)
class Limits:
    """When a run counts as lost: position error [m], tilt [deg], height below the start [m]."""

    error_m: float = DIVERGED_ERROR_M
    tilt_deg: float = DIVERGED_TILT_DEG
    floor_z_m: float = -math.inf  # world z below which the vehicle has touched the ground


LOST_REASONS = ("", "non-finite", "error", "tilt", "ground")  # tracking_lost's codes


class Tracking:
    """Tracking metrics (docs/design/control.md 4.3: RMSE and the maximum absolute error per axis over t >= t_from) and
    the divergence check of a run; shared by every in-process path (the laws below, which the
    compiled runs call too: sitl/fast/torque_run.py)."""

    def __init__(self, t_from: float, limits: Limits) -> None:
        self.t_from = t_from
        self.limits = limits
        self.cos_tilt_min = math.cos(math.radians(limits.tilt_deg))
        self.acc = [0.0] * 8  # tracking_add's accumulator
        self.heading_acc = [0.0, 0.0]  # heading_add's: sum of squares, max |e| [rad]
        self.diverged_at: float | None = None
        self.reason: str | None = None

    @property
    def sq(self) -> list[float]:
        return self.acc[0:3]

    @property
    def mx(self) -> list[float]:
        return self.acc[3:6]

    @property
    def max_norm(self) -> float:
        return self.acc[6]

    @property
    def count(self) -> int:
        return int(self.acc[7])

    def add(self, t: float, p: tuple[float, float, float], rp: tuple[float, float, float],
            q: tuple[float, float, float, float], yaw_ref_rad: float) -> tuple[float, float, float]:
        """One sample at time t (position p [m] and attitude q against the reference's rp and
        heading); returns the error p_d - p [m]."""
        e = (rp[0] - p[0], rp[1] - p[1], rp[2] - p[2])
        tracking_add(t, self.t_from, e[0], e[1], e[2], self.acc)
        heading_add(t, self.t_from, quat_to_euler(q)[2], yaw_ref_rad, self.heading_acc, 0)
        return e

    def check(self, t: float, p: tuple[float, float, float], q: tuple[float, float, float, float],
              e: tuple[float, float, float]) -> bool:
        """True (and the run stops, at time t) when the new state is lost."""
        lim = self.limits
        code = tracking_lost(p[0], p[1], p[2], q[0], q[1], q[2], q[3], e[0], e[1], e[2], lim.error_m,
                             self.cos_tilt_min, lim.floor_z_m)
        return self.stop(t, LOST_REASONS[code]) if code else False

    def stop(self, t: float, reason: str) -> bool:
        self.diverged_at = t
        self.reason = reason
        return True

    def rmse(self) -> list[float]:
        return tracking_rmse(self.acc)

    def heading_deg(self) -> tuple[float, float]:
        """(RMSE, max |e|) of the heading error [deg]; NaN without a sample."""
        return heading_stats(self.heading_acc, 0, self.acc[7])


@law
def tracking_add(t: float, t_from: float, e0: float, e1: float, e2: float, acc: Any) -> None:
    """Accumulate one error sample p_d - p [m] at t if t >= t_from: ``acc`` = sum of squares (3),
    max |e| per axis (3), max |e| norm, count."""
    if t >= t_from - 1e-12:
        acc[0] += e0 * e0
        acc[1] += e1 * e1
        acc[2] += e2 * e2
        if abs(e0) > acc[3]:
            acc[3] = abs(e0)
        if abs(e1) > acc[4]:
            acc[4] = abs(e1)
        if abs(e2) > acc[5]:
            acc[5] = abs(e2)
        acc[6] = max(acc[6], math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
        acc[7] += 1.0


@law
def tracking_lost(px: float, py: float, pz: float, qw: float, qx: float, qy: float, qz: float, e0: float,
                  e1: float, e2: float, error_m: float, cos_tilt_min: float, floor_z_m: float) -> int:
    """Why a state is lost (an index into LOST_REASONS, 0: it is not): non-finite, an error past
    ``error_m`` on an axis, body z tilted past the limit, below the floor."""
    for c in (px, py, pz, qw, qx, qy, qz):
        if not math.isfinite(c):
            return 1
    if max(abs(e0), abs(e1), abs(e2)) > error_m:
        return 2
    if 1.0 - 2.0 * (qx * qx + qy * qy) < cos_tilt_min:  # body z . world z
        return 3
    if pz < floor_z_m:
        return 4
    return 0


@law
def heading_add(t: float, t_from: float, yaw_rad: float, yaw_ref_rad: float, acc: Any, i: int) -> None:
    """Accumulate one heading error e = psi_d - psi [rad], wrapped to (-pi, pi], at t if t >= t_from
    (the samples ``tracking_add`` counts): acc[i] += e^2, acc[i + 1] = max |e|."""
    if t >= t_from - 1e-12:
        e = wrap_pi(yaw_ref_rad - yaw_rad)
        acc[i] += e * e
        if abs(e) > acc[i + 1]:
            acc[i + 1] = abs(e)


def heading_stats(acc: Any, i: int, n: float) -> tuple[float, float]:
    """(RMSE, max |e|) [deg] from ``heading_add``'s slots at ``i`` over ``n`` samples (NaN without)."""
    if not n:
        return math.nan, math.nan
    return math.degrees(math.sqrt(acc[i] / n)), math.degrees(acc[i + 1])


def tracking_rmse(acc: Any) -> list[float]:
    """RMSE per axis [m] from ``tracking_add``'s accumulator (NaN without a sample)."""
    n = acc[7]
    return [math.sqrt(acc[i] / n) if n else math.nan for i in range(3)]


def compiled_stepper(controller: Any, compiled: bool | None, record: bool) -> Any:
    """The FTC's compiled stepper for ``run_one`` (None: the object steps itself): asked for, or by
    default when numba is there and no series is recorded (the recorder reads the object's lists)."""
    from companion import jit

    if not isinstance(controller, BacksteppingNtsmController) or compiled is False:
        return None
    if compiled is None and (record or not jit.available()):
        return None
    if record:
        raise ValueError("a recorded run reads the controller's own state: compiled=False or None")
    from sitl.fast.controllers import CompiledFtc

    return CompiledFtc(controller)


def _record(series: dict[str, list[Any]], t: float, state: Any, new: Any, meas: Any, ref: Any, out: Any,
            applied: Any, e: Any, controller: Any, is_ftc: bool, plant: Any, m: float) -> None:
    info = new.info
    add = series
    add["t"].append(t)
    for i, c in enumerate("xyz"):
        add[c].append(state.position_m[i])
        add[f"{c}_ref"].append(ref.position_m[i])
        add[f"e{c}"].append(e[i])
    for i, c in enumerate(("roll", "pitch", "yaw")):
        add[c].append(meas.euler_rad[i])
    add["roll_sp"].append(out.attitude_sp_rad[0])
    add["pitch_sp"].append(out.attitude_sp_rad[1])
    for i in range(4):
        add[f"U{i + 1}"].append(out.u[i])
        add[f"U{i + 1}_applied"].append(applied[i])
    rho, ub = plant.faults.virtual_effects(t)
    for i in range(4):
        add[f"rho{i + 1}"].append(rho[i])
        add[f"ub{i + 1}"].append(ub[i])
        add[f"rho{i + 1}_hat"].append(controller.rho_hat[i])
        add[f"ub{i + 1}_hat"].append(controller.b_hat[i])
    J = plant.vehicle.inertia_diag_kg_m2
    df, dm = info.disturbance_force_world_n, info.disturbance_moment_body_nm
    for i, c in enumerate(("ax", "ay", "az")):
        add[f"dist_{c}"].append(df[i] / m)
    for i, c in enumerate(("droll", "dpitch", "dyaw")):
        add[f"dist_{c}"].append(dm[i] / J[i])
    for i, c in enumerate(("px", "py", "pz")):
        add[f"z3_{c}"].append(controller.eso_position[i][2] if is_ftc else 0.0)
        add[f"s_{c}"].append(controller.s_position[i] if is_ftc else 0.0)
    for i, c in enumerate(("roll", "pitch", "yaw")):
        add[f"z3_{c}"].append(controller.eso_attitude[i][2] if is_ftc else 0.0)
    af, am = info.arm_force_world_n, info.arm_moment_body_nm
    for i, c in enumerate("xyz"):
        add[f"arm_f{c}"].append(af[i])
        add[f"arm_m{c}"].append(am[i])


def load_controller_set(gains_dir: Path | None, ftc_gains: Path | None) -> dict[str, FtcGains | PidGains]:
    """The three controllers of a comparison: pid, ntsm, ftc (``ftc_gains`` overrides ftc)."""
    out: dict[str, FtcGains | PidGains] = {}
    for kind in ("pid", "ntsm", "ftc"):
        path = ftc_gains if (kind == "ftc" and ftc_gains is not None) else (
            default_gains_path(kind, gains_dir) if gains_dir else default_gains_path(kind))
        out[kind] = load_gains(path)
    return out


def paper_gain_set(gains_dir: Path | None, ftc_gains: Path | None,
                   compare_paper_ftc: bool = False) -> dict[str, FtcGains | PidGains]:
    """The controllers of ``sitl experiment paper``: pid, ntsm and ftc (``ftc_gains`` in place of the
    paper's ftc); with ``compare_paper_ftc`` the paper-gain ftc flies too and ``ftc_gains`` is
    ``ftc_tuned``."""
    gains = load_controller_set(gains_dir, ftc_gains)
    if ftc_gains is None or not compare_paper_ftc:
        return gains
    paper_ftc = default_gains_path("ftc", gains_dir) if gains_dir else default_gains_path("ftc")
    return {"pid": gains["pid"], "ntsm": gains["ntsm"], "ftc": load_gains(paper_ftc), "ftc_tuned": gains["ftc"]}


def compare(vehicle: VehicleModel, scenario: Scenario, gains: dict[str, FtcGains | PidGains],
            fault_model: str = "paper", engine: str = "native", record: bool = False) -> dict[str, RunResult]:
    return {name: run_one(make_controller(g, vehicle), vehicle, scenario, fault_model, engine, record=record)
            for name, g in gains.items()}


def _reduction(ours: list[float], pid: list[float]) -> list[float]:
    return [round(100.0 * (1.0 - a / b), 2) if b > 0 else math.nan for a, b in zip(ours, pid, strict=True)]


def reductions(results: dict[str, RunResult], baseline: str = "pid") -> dict[str, dict[str, list[float]]]:
    """100 (1 - metric / metric_baseline) per axis for every controller but the baseline (PID,
    or another row such as pid_torque_slow_motors when the paper-gain PID diverges)."""
    pid = results[baseline]
    out = {}
    for name, r in results.items():
        if name == baseline:
            continue
        if r.diverged or pid.diverged:  # metrics of a cut-short run compare nothing
            out[name] = {"rmse": [math.nan] * 3, "mae": [math.nan] * 3}
            continue
        out[name] = {"rmse": _reduction(r.rmse_m, pid.rmse_m), "mae": _reduction(r.mae_m, pid.mae_m)}
    return out
