"""One campaign run: every controller flies the same sampled conditions, in process.

* ``torque`` path: ``sitl.harness.experiment.run_one`` (the controller's U1..U4 straight into the
  plant with the paper fault model, through the quad-X allocation to the rotors with the rotor model);
  as the companion does, once the estimator has raised an alarm its collective effectiveness becomes
  the FTC's rho_hat1 (``estimate_hook``; before 2026-12-16 only the rates path did).
* ``rates`` path: what a stock PX4 flies. The companion's rates cascade (``companion/control/rates.py``)
  at the telemetry rate (250 Hz) gives thrust + body rates to the PX4-like core (rate controller,
  mixer) at 1 kHz, as the companion service does over MAVLink: rate limits from MC_*RATE_MAX, and once
  the estimator has raised an alarm its collective effectiveness becomes the FTC's rho_hat1.

On both paths the per-rotor estimator (``companion/estimation/rotor_fault.py``) runs at 250 Hz on what
the companion reads (HIGHRES_IMU: specific force from the last 1 ms velocity change and the body rates;
ACTUATOR_OUTPUT_STATUS: the motor commands), as ``sitl/bridge.py`` computes them. A run is lost when
the position error passes the spec's ``survival_error_m`` (0.5 m unless it says otherwise), the tilt
60 deg, or the vehicle falls ``ground_clearance_m`` below
its start; metrics stop there.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any

from companion.control.factory import make_controller
from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import Gains, load_gains
from companion.control_step import take_collective_estimate
from companion.estimation.factory import make_estimator
from companion.vehicle import VehicleModel, load_vehicle
from sitl.campaign.conditions import (
    fault_onset_s,
    hold_thrust_to_weight,
    least_thrust_to_weight,
    scaled_vehicle,
    scenario_for,
    thrust_to_weight,
)
from sitl.campaign.flight import EstimatorTap, fly_rates
from sitl.harness.experiment import Limits, RunResult, run_one
from sitl.scenario import Scenario, load_scenario

SURVIVAL_ERROR_M = 0.5
SURVIVAL_TILT_DEG = 60.0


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
    engine: str = "scalar"  # "fast": the compiled kernels of sitl.fast
    survival_error_m: float = 0.5  # a run is lost past this position error [m] (the spec's survival_error_m)
    autopilot: str = "px4"  # the rates path's core: "px4" or "ardupilot"
    autopilot_version: str = "1.16"
    sensing: str = "ideal"  # a sensing profile's name or file (sitl/sensors/profiles.py)


@functools.lru_cache(maxsize=8)
def cached_profile(name_or_path: str) -> Any:
    from sitl.sensors.profiles import load_profile

    return load_profile(name_or_path)


def sensing_seed(task: RunTask) -> int:
    """The run's sensor streams' seed: the campaign seed and the run, the same for every controller."""
    return task.seed * 1_000_003 + task.run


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
    hold_range: tuple[float, float]  # the roll/pitch-free collective range over the weight, yaw free

    def record_head(self, task: RunTask, controller: str, kind: str | None = None) -> dict[str, Any]:
        """The part of a record that does not depend on the flight (``kind``: the gain file's
        controller type, "pid", "ntsm" or "ftc")."""
        return {"run": task.run, "controller": controller, "controller_kind": kind, "path": task.path,
                "autopilot": f"{task.autopilot} {task.autopilot_version}", "sensing": task.sensing,
                "conditions": task.conditions,
                "feasible": self.hold_range[0] <= 1.0 + 1e-9 and self.hold_range[1] >= 1.0 - 1e-9,
                "hold_min_thrust_to_weight": _rounded(self.hold_range[0]),
                "hold_max_thrust_to_weight": _rounded(self.hold_range[1]),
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
    hold = hold_thrust_to_weight(plant_vehicle, faults, duration, task.fault_model)
    return Prepared(plant_vehicle, ctrl_vehicle, scen, margin, least, hold)


def _rounded(x: float) -> float | None:
    return round(x, 4) if math.isfinite(x) else None


def run_task(task: RunTask) -> list[dict[str, Any]]:
    """Fly every controller on the task's conditions; one record per controller. An exception in
    one controller's flight is recorded as ``"error"`` and the others still fly."""
    pr = prepare(task)
    plant_vehicle, ctrl_vehicle, scen = pr.plant_vehicle, pr.ctrl_vehicle, pr.scenario
    out = []
    for gains_path in task.controllers:
        g = cached_gains(gains_path)
        rec = pr.record_head(task, g.name, g.kind)
        t0 = time.perf_counter()
        try:
            rec.update(fly(g, plant_vehicle, ctrl_vehicle, scen, task))
        except Exception as exc:  # recorded, and the campaign goes on
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["wall_s"] = round(time.perf_counter() - t0, 4)
        out.append(rec)
    return out


def fly(g: Gains, plant_vehicle: VehicleModel, ctrl_vehicle: VehicleModel, scen: Scenario,
        task: RunTask) -> dict[str, Any]:
    """One controller's flight; the record's measured part."""
    z0 = scen.initial_position_m[2]
    limits = Limits(task.survival_error_m, SURVIVAL_TILT_DEG, z0 - task.ground_clearance_m)
    onset = fault_onset_s(scen, task.fault_model)
    esc = ctrl_vehicle.rotors if plant_vehicle.rotors.max_rpm and ctrl_vehicle.rotors.max_rpm else None
    est = EstimatorTap(make_estimator(task.estimator, ctrl_vehicle), ctrl_vehicle.gravity_m_s2, onset,
                       faulted_rotor(task.conditions, scen), esc) if task.fault_model == "rotor" else None
    if task.path == "rates":
        if task.fault_model != "rotor":
            raise ValueError("the rates path needs the rotor fault model (PX4's mixer drives rotors)")
        if task.engine == "fast":
            from sitl.fast.rates_run import fast_fly_rates

            res = fast_fly_rates(g, plant_vehicle, ctrl_vehicle, scen, limits, est, task.autopilot_version)
        else:
            sensed: dict[str, Any] = {}
            res = fly_rates(g, plant_vehicle, ctrl_vehicle, scen, limits, est, task.autopilot,
                            task.autopilot_version, cached_profile(task.sensing), sensing_seed(task), sensed)
            if sensed:
                return {**record(res, est), "estimate_rms": sensed}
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
