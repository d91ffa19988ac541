"""A campaign run over MAVLink (``--transport mavlink``): ``sitl run --lockstep`` + ``companion run``
per controller, on free 127.0.0.1 ports, to confirm the in-process rates path.

The run's sampled vehicle, scenario and a helix mission are written as files (``files.py``). The SITL
starts the vehicle armed and in the air on the scenario's reference (``--start reference``), held for
``HOLD_S`` of autopilot time while the companion connects, requests its streams and takes OFFBOARD as
it would take over from a pilot; the release is the scenario's t = 0, when the companion's mission
starts its helix and restarts its controller and estimator. The record's metrics come from the
telemetry the companion received (ODOMETRY in its tlog), evaluated as in process (same window, same
survival rules) on the 250 Hz samples; alarms and estimates from the companion's summary and its
RHO1..RHO4 messages. Every wait is bounded; both processes are always stopped.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from companion.link.ports import free_udp_ports
from companion.vehicle import FIRMWARE_PARAMS
from sitl.campaign.conditions import fault_onset_s
from sitl.campaign.files import helix_mission_toml, scenario_toml, vehicle_toml
from sitl.campaign.flight import RHO_AFTER_ONSET_S
from sitl.campaign.run import (
    SURVIVAL_TILT_DEG,
    RunTask,
    cached_gains,
    faulted_rotor,
    heading_fields,
    prepare,
)
from sitl.harness.experiment import Limits, Tracking
from sitl.processes import stop_all
from sitl.scenario import Scenario

HOLD_S = 3.0  # autopilot seconds on the test stand: prestream (1 s), OFFBOARD, margin
FLIGHT_TIMEOUT_S = 120.0


def fly_task_mavlink(task: RunTask) -> list[dict[str, Any]]:
    pr = prepare(task)  # run_campaign has refused other paths (execute.check_options)
    plant_vehicle, ctrl_vehicle, scen = pr.plant_vehicle, pr.ctrl_vehicle, pr.scenario
    duration = scen.duration_s
    out = []
    with tempfile.TemporaryDirectory(prefix=f"am_campaign_{task.run}_") as tmp:
        work = Path(tmp)
        (work / "vehicle.toml").write_text(vehicle_toml(plant_vehicle))
        (work / "controller_vehicle.toml").write_text(vehicle_toml(ctrl_vehicle))
        (work / "scenario.toml").write_text(scenario_toml(scen))
        (work / "mission.toml").write_text(helix_mission_toml(scen, HOLD_S))
        for gains_path in task.controllers:
            g = cached_gains(gains_path)
            rec = {**pr.record_head(task, g.name, g.kind), "transport": "mavlink"}
            t0 = time.perf_counter()
            try:
                companion, tlog = fly_pair(work, gains_path, duration, task.estimator)
                rec.update(evaluate(scen, companion, tlog, task, ctrl_vehicle.gravity_m_s2))
            except Exception as exc:  # recorded; the campaign goes on
                rec["error"] = f"{type(exc).__name__}: {exc}"
            rec["wall_s"] = round(time.perf_counter() - t0, 4)
            out.append(rec)
    return out


def fly_pair(work: Path, gains: str, duration_s: float, estimator: str) -> tuple[dict[str, Any], Path]:
    """One lockstep flight; returns the companion's summary and its tlog."""
    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    py = sys.executable
    name = Path(gains).stem
    tlog = work / f"{name}.tlog"
    summary = work / f"{name}_companion.json"
    sitl = subprocess.Popen(
        [py, "-m", "sitl.cli", "run", "--lockstep", "--lockstep-timeout", "0.5",
         "--vehicle", str(work / "vehicle.toml"),
         "--scenario", str(work / "scenario.toml"), "--start", "reference", "--hold", str(HOLD_S),
         "--duration", str(HOLD_S + duration_s + 2.0),
         "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"),
         "--offboard-port", str(ob), "--offboard-remote-port", str(ob_remote), "--gcs-port", str(gcs),
         "--gcs-remote-port", str(gcs_remote), "--summary-json", str(work / f"{name}_sitl.json")],
        stdout=subprocess.DEVNULL, stderr=(work / f"{name}_sitl.log").open("w"))
    comp = None
    try:
        comp = subprocess.Popen(
            [py, "-m", "companion.cli", "run", "--gains", gains, "--vehicle", str(work / "controller_vehicle.toml"),
             "--mission", str(work / "mission.toml"), "--connect", f"udpin:127.0.0.1:{ob_remote}",
             "--stale-ms", "1000", "--resume-s", "0", "--timeout", str(FLIGHT_TIMEOUT_S),
             "--summary-json", str(summary), "--tlog", str(tlog), "--estimator", estimator],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + FLIGHT_TIMEOUT_S + 30.0
        while comp.poll() is None:
            if sitl.poll() is not None:  # the SITL ended: the companion's watchdog ends it within a second
                try:
                    comp.wait(timeout=5.0)
                except subprocess.TimeoutExpired:
                    log = (work / f"{name}_sitl.log").read_text()[-2000:]
                    raise RuntimeError(f"sitl run exited ({sitl.returncode}), the companion did not: {log}") from None
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f"the flight did not end within {FLIGHT_TIMEOUT_S + 30.0:g} s")
            time.sleep(0.05)
    finally:
        stop_all((comp, sitl))
    if not summary.exists():
        raise RuntimeError(f"companion run wrote no summary (exit {comp.returncode if comp else None})")
    res = json.loads(summary.read_text())
    res["exit_code"] = comp.returncode if comp else None
    return res, tlog


def evaluate(scen: Scenario, companion: dict[str, Any], tlog: Path, task: RunTask, g: float) -> dict[str, Any]:
    """The record's measured part from the companion's telemetry and summary (plant time = t - HOLD_S)."""
    from pymavlink import mavutil

    from companion.link.autopilot import decode_odometry

    z0 = scen.initial_position_m[2]
    limits = Limits(task.survival_error_m, SURVIVAL_TILT_DEG, z0 - task.ground_clearance_m)
    track = Tracking(scen.metrics_from_s, limits)
    rotor = faulted_rotor(task.conditions, scen)
    onset = fault_onset_s(scen, "rotor")
    t_rho = None if onset is None or rotor is None else HOLD_S + onset + RHO_AFTER_ONSET_S
    rho_after: float | None = None
    samples = 0
    conn = mavutil.mavlink_connection(str(tlog))
    try:
        while (m := conn.recv_match(type=["ODOMETRY", "NAMED_VALUE_FLOAT"])) is not None:
            if m.get_type() == "NAMED_VALUE_FLOAT":
                due = t_rho is not None and m.time_boot_ms * 1e-3 >= t_rho - 1e-6
                if due and rho_after is None and m.name == f"RHO{rotor}":
                    rho_after = round(float(m.value), 4)
                continue
            st = decode_odometry(m)
            if st is None or track.diverged_at is not None:
                continue
            tp = st.t_s - HOLD_S
            if tp < -1e-9 or tp > scen.duration_s - 1e-9:
                continue
            ref = scen.trajectory(tp)
            e = track.add(tp, st.position_m, ref.position_m, st.attitude_q, ref.yaw_rad)
            samples += 1
            track.check(tp, st.position_m, st.attitude_q, e)
    finally:
        conn.close()
    if samples == 0:
        raise RuntimeError(f"no telemetry in the flight window (companion exit {companion.get('exit_code')}: "
                           f"{companion.get('phase')})")
    alarms = [{"rotor": a["rotor"], "t_s": round(a["t_s"] - HOLD_S, 4), "rho_hat": a["rho_hat"]}
              for a in companion["alarms"]]
    return {"survived": track.diverged_at is None, "t_diverged_s": track.diverged_at,
            "diverged_reason": track.reason, "rmse_m": [round(x, 6) for x in track.rmse()],
            "mae_m": [round(x, 6) for x in track.mx], "max_error_m": round(track.max_norm, 6),
            **heading_fields(*track.heading_deg()),
            "steps": round(samples * 1000.0 / 250.0), "controller_rho_hat_final": None, "alarms": alarms,
            "rho_hat_final": companion["rho_hat"], "rho_hat_after_onset": rho_after,
            "companion_exit_code": companion.get("exit_code"), "telemetry_samples": samples}
