"""One campaign run: every controller flies the same sampled conditions, in process.

* ``torque`` path: ``sitl.harness.experiment.run_one`` (the controller's U1..U4 straight into the
  plant with the paper fault model, through the quad-X allocation to the rotors with the rotor model);
  as the companion does, once the estimator has raised an alarm its collective effectiveness becomes
  the FTC's rho_hat1 (``estimate_hook``; before issue #10's 23rd session only the rates path did).
* ``rates`` path: what a stock PX4 flies. The companion's rates cascade (``companion/control/rates.py``)
  at the telemetry rate (250 Hz) gives thrust + body rates to the PX4-like core (rate controller,
  mixer) at 1 kHz, as the companion service does over MAVLink: rate limits from MC_*RATE_MAX, and once
  the estimator has raised an alarm its collective effectiveness becomes the FTC's rho_hat1.

On both paths the per-rotor estimator (``companion/estimation/rotor_fault.py``) runs at 250 Hz on what
the companion reads (HIGHRES_IMU: specific force from the last 1 ms velocity change and the body rates;
ACTUATOR_OUTPUT_STATUS: the motor commands), as ``sitl/bridge.py`` computes them. A run is lost when
the position error passes 0.5 m, the tilt 60 deg, or the vehicle falls ``ground_clearance_m`` below
its start (issue #9); metrics stop there.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import Any

from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import Gains, load_gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.control_step import take_collective_estimate
from companion.estimation.rotor_fault import RotorEstimatorBase, make_estimator
from companion.link.motor_outputs import rpm_from_signal, signals_from_rpm
from companion.rotation import world_to_body
from companion.vehicle import FIRMWARE_PARAMS, RotorSet, VehicleModel, load_vehicle
from sitl.campaign.conditions import (
    FEASIBLE_THRUST_TO_WEIGHT,
    HOVER_THRUST_TO_WEIGHT,
    fault_onset_s,
    least_thrust_to_weight,
    scaled_vehicle,
    scenario_for,
    thrust_to_weight,
)
from sitl.harness.experiment import Limits, RunResult, Tracking, run_one
from sitl.scenario import Scenario, load_scenario, start_state

SURVIVAL_ERROR_M = 0.5
SURVIVAL_TILT_DEG = 60.0
TELEMETRY_HZ = 250.0
RHO_AFTER_ONSET_S = 3.0


@dataclass(frozen=True)
class RunTask:
    """Everything a worker needs for one run (picklable: files by path, conditions as a dict)."""

    run: int
    conditions: dict[str, Any]
    scenario: str
    vehicle: str
    controllers: tuple[str, ...]
    fault_model: str
    path: str
    duration_s: float | None  # None: the scenario's
    ground_clearance_m: float
    controller_vehicle: str
    seed: int
    estimator: str = "box_ls_track"  # companion/estimation: ESTIMATORS
    engine: str = "scalar"  # "fast": the compiled kernels of sitl.fast (issue #12)


@functools.lru_cache(maxsize=32)
def cached_scenario(path: str) -> Scenario:
    return load_scenario(path)


@functools.lru_cache(maxsize=8)
def cached_vehicle(path: str) -> VehicleModel:
    return load_vehicle(path)


@functools.lru_cache(maxsize=32)
def cached_gains(path: str) -> Gains:
    return load_gains(path)


@dataclass(frozen=True)
class Prepared:
    """A task's conditions made concrete: what the plant flies and what the controller believes."""

    plant_vehicle: VehicleModel
    ctrl_vehicle: VehicleModel
    scenario: Scenario
    thrust_to_weight: float
    least_thrust_to_weight: float  # the least zero-torque collective over the weight (conditions.py)

    def record_head(self, task: RunTask, controller: str) -> dict[str, Any]:
        """The part of a record that does not depend on the flight."""
        return {"run": task.run, "controller": controller, "path": task.path, "conditions": task.conditions,
                "feasible": (self.thrust_to_weight >= FEASIBLE_THRUST_TO_WEIGHT
                             and self.least_thrust_to_weight <= HOVER_THRUST_TO_WEIGHT),
                "thrust_to_weight": round(self.thrust_to_weight, 4),
                "least_thrust_to_weight": (round(self.least_thrust_to_weight, 4)
                                           if math.isfinite(self.least_thrust_to_weight) else None),
                "fault_onset_s": fault_onset_s(self.scenario, task.fault_model)}


def prepare(task: RunTask) -> Prepared:
    base = cached_vehicle(task.vehicle)
    plant_vehicle = scaled_vehicle(base, task.conditions)
    ctrl_vehicle = plant_vehicle if task.controller_vehicle == "sampled" else base
    base_scen = cached_scenario(task.scenario)
    duration = base_scen.duration_s if task.duration_s is None else task.duration_s
    scen = scenario_for(base_scen, task.conditions, duration, task.fault_model,
                        task.seed * 1_000_003 + task.run, plant_vehicle.hover_thrust_per_rotor_n)
    faults = scen.faults(task.fault_model)
    margin = thrust_to_weight(plant_vehicle, faults, duration, task.fault_model)
    least = least_thrust_to_weight(plant_vehicle, faults, duration, task.fault_model)
    return Prepared(plant_vehicle, ctrl_vehicle, scen, margin, least)


def run_task(task: RunTask) -> list[dict[str, Any]]:
    """Fly every controller on the task's conditions; one record per controller. An exception in
    one controller's flight is recorded as ``"error"`` and the others still fly."""
    pr = prepare(task)
    plant_vehicle, ctrl_vehicle, scen = pr.plant_vehicle, pr.ctrl_vehicle, pr.scenario
    out = []
    for gains_path in task.controllers:
        g = cached_gains(gains_path)
        rec = pr.record_head(task, g.name)
        t0 = time.perf_counter()
        try:
            rec.update(fly(g, plant_vehicle, ctrl_vehicle, scen, task))
        except Exception as exc:  # recorded, and the campaign goes on (issue #9)
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["wall_s"] = round(time.perf_counter() - t0, 4)
        out.append(rec)
    return out


def fly(g: Gains, plant_vehicle: VehicleModel, ctrl_vehicle: VehicleModel, scen: Scenario,
        task: RunTask) -> dict[str, Any]:
    """One controller's flight; the record's measured part."""
    z0 = scen.initial_position_m[2]
    limits = Limits(SURVIVAL_ERROR_M, SURVIVAL_TILT_DEG, z0 - task.ground_clearance_m)
    onset = fault_onset_s(scen, task.fault_model)
    esc = ctrl_vehicle.rotors if plant_vehicle.rotors.max_rpm and ctrl_vehicle.rotors.max_rpm else None
    est = EstimatorTap(make_estimator(task.estimator, ctrl_vehicle), ctrl_vehicle.gravity_m_s2, onset,
                       faulted_rotor(task.conditions, scen), esc) if task.fault_model == "rotor" else None
    if task.path == "rates":
        if task.fault_model != "rotor":
            raise ValueError("the rates path needs the rotor fault model (PX4's mixer drives rotors)")
        if task.engine == "fast":
            from sitl.fast.rates_run import fast_fly_rates

            res = fast_fly_rates(g, plant_vehicle, ctrl_vehicle, scen, limits, est)
        else:
            res = fly_rates(g, plant_vehicle, ctrl_vehicle, scen, limits, est)
    else:
        ctrl = make_controller(g, ctrl_vehicle)
        if task.engine == "fast":
            if task.fault_model != "rotor":
                raise ValueError("the fast engine flies the rotor fault model (the paper's model: --engine scalar)")
            from sitl.fast.torque_run import fast_run_one

            res = fast_run_one(ctrl, plant_vehicle, scen, limits, tap=est)
        else:
            # the controller in CPython: the scalar engine is the fast engine's reference
            res = run_one(ctrl, plant_vehicle, scen, task.fault_model, limits=limits,
                          on_step=estimate_hook(est, ctrl), compiled=False)
    return record(res, est)


def faulted_rotor(c: dict[str, Any], scen: Scenario) -> int | None:
    if c.get("fault.kind", "scenario") in ("none",) or not scen.rotor_faults:
        return None
    return scen.rotor_faults[0].rotor if len({f.rotor for f in scen.rotor_faults}) == 1 else None


def heading_fields(rmse_deg: float, max_deg: float) -> dict[str, float | None]:
    """A record's heading error figures [deg] (None without a sample)."""
    return {"heading_rmse_deg": round(rmse_deg, 3) if math.isfinite(rmse_deg) else None,
            "heading_max_deg": round(max_deg, 3) if math.isfinite(max_deg) else None}


def estimate_hook(est: EstimatorTap | None, ctrl: Any) -> Any:
    """``run_one``'s ``on_step`` on the torque path: feed the estimator, and after an alarm hand its
    collective effectiveness to the FTC (and NTSM) as rho_hat1 before the next step, as the companion
    does on both paths (``companion/control_step.py``) and ``fly_rates`` does here; the PID takes none.
    The fast engine's kernel does the same (``torque_run.ftc_take_estimate``). ``ctrl`` must step
    as the object (``run_one(..., compiled=False)``): a compiled stepper keeps its own estimates."""
    if est is None:
        return None
    if not isinstance(ctrl, BacksteppingNtsmController):
        return est.on_step

    def hook(k: int, state: Any, new_state: Any, signals: list[float] | None) -> None:
        est.on_step(k, state, new_state, signals)
        take_collective_estimate(ctrl, est.estimator)

    return hook


def record(res: RunResult, est: EstimatorTap | None) -> dict[str, Any]:
    def r(v: list[float]) -> list[float | None]:
        return [None if not math.isfinite(x) else round(x, 6) for x in v]

    out: dict[str, Any] = {
        "survived": not res.diverged, "t_diverged_s": res.diverged_at_s, "diverged_reason": res.diverged_reason,
        "rmse_m": r(res.rmse_m), "mae_m": r(res.mae_m), "max_error_m": round(res.max_error_m, 6),
        "steps": res.steps, "controller_rho_hat_final": r(res.final_rho_hat) if res.final_rho_hat else None,
        **heading_fields(res.heading_rmse_deg, res.heading_max_deg),
    }
    if est is None:
        out.update(alarms=[], rho_hat_final=None, rho_hat_after_onset=None)
    else:
        e = est.estimator
        out.update(alarms=[{"rotor": a, "t_s": round(t, 4), "rho_hat": round(v, 4)} for a, t, v in e.alarms],
                   rho_hat_final=[round(x, 4) for x in e.rho_hat], rho_hat_after_onset=est.rho_after_onset)
    return out


class EstimatorTap:
    """Feeds the per-rotor estimator what the companion would read, every 4th 1 ms step (250 Hz), and
    notes the faulted rotor's estimate ``RHO_AFTER_ONSET_S`` after the onset. With ``esc`` (the
    companion's rotors, when both vehicle files give ``max_rpm``) it gets the rotors' lagged state
    through ESC_STATUS's whole rpm, as the companion does over MAVLink."""

    def __init__(self, estimator: RotorEstimatorBase, gravity_m_s2: float, onset_s: float | None,
                 rotor: int | None, esc: RotorSet | None = None) -> None:
        self.estimator = estimator
        self.esc = esc
        self.g = gravity_m_s2
        self.t_rho = None if onset_s is None or rotor is None else onset_s + RHO_AFTER_ONSET_S
        self.rotor = rotor
        self.rho_after_onset: float | None = None

    def on_step(self, k: int, state: Any, new: Any, signals: list[float] | None) -> None:
        if signals is None:
            return
        if k == 0:
            self.start(state)
        if k % 4 == 3:
            self.feed(state, new, signals)

    def start(self, state: Any) -> None:
        """The first sample at t = 0: it sets the estimator's clock and motor model (the MAVLink
        transport's companion gets it in the frame of the release, with the trim outputs)."""
        self.estimator.update(state.t_s, list(state.motor_signal), (0.0, 0.0, self.g), state.body_rates_rad_s)

    def feed(self, state: Any, new: Any, signals: list[float]) -> None:
        dt = new.t_s - state.t_s
        v0, v1 = state.velocity_m_s, new.velocity_m_s
        f = ((v1[0] - v0[0]) / dt, (v1[1] - v0[1]) / dt, (v1[2] - v0[2]) / dt + self.g)
        fb = world_to_body(new.attitude_q, f)  # as the bridge's HIGHRES_IMU
        t = new.t_s
        rs = self.esc
        if rs is not None and rs.max_rpm is not None:
            rpm = [round(rpm_from_signal(u, rs, rs.max_rpm)) for u in new.motor_signal]
            speeds = signals_from_rpm(rpm, rs, rs.max_rpm)
            assert speeds is not None
            self.estimator.update(t, speeds, fb, new.body_rates_rad_s, measured=True)
        else:
            self.estimator.update(t, list(signals), fb, new.body_rates_rad_s)
        if self.t_rho is not None and self.rho_after_onset is None and t >= self.t_rho - 1e-9:
            assert self.rotor is not None
            self.rho_after_onset = round(self.estimator.rho_hat[self.rotor - 1], 4)


def fly_rates(g: Gains, plant_vehicle: VehicleModel, ctrl_vehicle: VehicleModel, scen: Scenario,
              limits: Limits, est: EstimatorTap | None) -> RunResult:
    """The rates cascade at 250 Hz over the PX4-like core and the plant at 1 kHz (no sockets)."""
    from sitl.autopilot.core import AutopilotCore, Setpoint
    from sitl.plant.jsbsim_engine import make_plant

    veh = scen.vehicle_for(plant_vehicle)
    plant = make_plant("native", veh, faults=scen.faults("rotor"), wind=scen.wind, ground_z_m=None,
                       coupling=veh.arm.coupling)
    core = AutopilotCore(veh, px4_params(veh))
    core.armed = True
    core.nav_state = core.user_mode = "OFFBOARD"
    stage = rates_stage_for(g, ctrl_vehicle)
    rm = core.rate_max
    stage = dataclasses.replace(stage, rate_max_rad_s=(rm[0], rm[1], rm[2]))  # as the service reads MC_*RATE_MAX
    cascade = RatesCascade(make_controller(g, ctrl_vehicle), ctrl_vehicle, stage)
    use_estimate = g.kind != "pid" and est is not None
    state = start_state(plant, veh, scen, "rotor")
    core.motor_signal = list(state.motor_signal)
    dt = scen.dt_s
    per_frame = max(1, round(1.0 / (TELEMETRY_HZ * dt)))
    frame_dt = per_frame * dt
    track = Tracking(scen.metrics_from_s, limits)
    traj = scen.trajectory
    n = round(scen.duration_s / dt)
    if est is not None:
        est.start(state)
    k = 0
    while k < n and track.diverged_at is None:
        t = k * dt
        meas = measure(t, state.position_m, state.velocity_m_s, state.attitude_q, state.body_rates_rad_s)
        if use_estimate and est is not None:
            take_collective_estimate(cascade.ctrl, est.estimator)
        out = cascade.step(meas, traj(t), frame_dt)
        if out is None:
            track.stop(t, "non-finite")
            break
        core.offboard_setpoint(Setpoint(t, "rates", out.thrust_norm, rates=out.body_rates_rad_s))
        prev = state
        for _ in range(per_frame):
            tk = k * dt
            u = core.step(tk, state, dt)
            prev, state = state, plant.step_rotor(state, u, dt)
            ref = traj(tk)
            e = track.add(tk, prev.position_m, ref.position_m, prev.attitude_q, ref.yaw_rad)
            k += 1
            if track.check(tk + dt, state.position_m, state.attitude_q, e) or k >= n:
                break
        if est is not None and track.diverged_at is None:
            est.feed(prev, state, core.motor_signal)
    adaptive = bool(getattr(cascade.ctrl, "adaptive", False))
    return RunResult(g.name, scen.name, "rotor", track.rmse(), track.mx, track.diverged_at is not None,
                     track.diverged_at, k, list(cascade.rho_hat) if adaptive else [],
                     list(cascade.b_hat) if adaptive else [], None, track.reason, track.max_norm,
                     *track.heading_deg())


def px4_params(vehicle: VehicleModel) -> Any:
    """The parameters ``sitl run`` starts with (vehicle-derived THR_MDL_FAC and MPC_THR_HOVER, then the
    companion's .params file), so the in-process core is the one the MAVLink transport flies."""
    from sitl.autopilot.params import ParamStore, load_qgc_params, vehicle_params

    ps = ParamStore()
    vehicle_params(ps, vehicle)
    load_qgc_params(ps, FIRMWARE_PARAMS / "px4" / "companion_offboard.params")
    ps.drain_changes()
    return ps
