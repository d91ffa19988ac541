"""The main job (``make demo``): the SITL flying the companion over MAVLink, with a rotor fault.

For each controller (FTC, then PID): ``sitl run --lockstep`` and ``companion run --arm`` as two
processes on free 127.0.0.1 ports; when the companion announces its helix (it logs the start time
once airborne), ``sitl inject`` schedules a loss of effectiveness on one rotor for 1 s into the
helix, over the ground-station link, as a user would. Every wait is bounded and every process is
stopped. Prints the comparison (RMSE and MAE over the helix, from telemetry), then the paper
reproduction's Case 1 table (in-process).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from companion.link.ports import free_udp_ports
from companion.vehicle import FIRMWARE_PARAMS


def _personality_args(autopilot: str) -> list[str]:
    if autopilot == "ardupilot":
        ap = FIRMWARE_PARAMS / "ardupilot"
        return ["--autopilot", "ardupilot", "--params", str(ap / "companion_guided.parm"),
                "--params", str(ap / "sitl_no_rc.parm")]
    return ["--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params")]


def fly(controller: str, motor: int = 1, effectiveness: float = 0.7, fault_after_helix_s: float = 1.0,
        workdir: Path | None = None, timeout_s: float = 90.0, output: str = "rates",
        gains: Path | None = None, lockstep_lag: int = 0, realtime_speed: float | None = None,
        estimator: str | None = None, vehicle: Path | None = None, autopilot: str = "px4") -> dict[str, Any]:
    """One MAVLink flight; returns the companion's summary plus what the SITL applied. ``autopilot``:
    the SITL's personality ("ardupilot": ArduCopter with companion_guided.parm and sitl_no_rc.parm).
    ``output="torque"`` enables the SITL's torque input (SIM_TORQUE_EN) and flies `--output torque`;
    ``realtime_speed`` flies on the wall clock (``sitl run --realtime --speed``) instead of lockstep."""
    work = workdir or Path(tempfile.mkdtemp(prefix="am_demo_"))
    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    py = sys.executable
    sitl = subprocess.Popen(
        # a 0.5 s wall bound per lockstep wait: on a loaded 2-core machine a 50 ms bound is sometimes
        # exceeded, a frame then runs on the previous setpoint and runs stop being reproducible
        [py, "-m", "sitl.cli", "run", "--duration", "60",
         *(["--lockstep", "--lockstep-timeout", "0.5", "--lockstep-lag", str(lockstep_lag)] if realtime_speed is None
           else ["--realtime", "--speed", str(realtime_speed)]),
         *_personality_args(autopilot),
         *(["--vehicle", str(vehicle)] if vehicle is not None else []),
         "--offboard-port", str(ob), "--offboard-remote-port", str(ob_remote), "--gcs-port", str(gcs),
         "--gcs-remote-port", str(gcs_remote), "--summary-json", str(work / f"sitl_{controller}.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    comp = None
    injected: dict[str, Any] = {}
    from sitl.inject import connect_ground_station, set_sim_param

    # the ground-station connection is opened before the flight, so that scheduling the fault is
    # one PARAM_SET away when the helix is announced (spawning `sitl inject` then raced the
    # lockstep sim on a loaded machine and moved the onset from run to run)
    gcs_conn = None
    try:
        gcs_conn = connect_ground_station(f"udpin:127.0.0.1:{gcs_remote}", 10.0)
        if output == "torque":
            _enable_torque_input(gcs_conn, 5.0)
        comp = subprocess.Popen(
            # --stale-ms 1000: the watchdog's 100 ms default is for a real link; a lockstep SITL on a
            # shared 2-core machine can pause longer while another process (the injection) starts
            [py, "-m", "companion.cli", "run", "--controller", controller, "--connect", f"udpin:127.0.0.1:{ob_remote}",
             "--arm", "--stale-ms", "1000", "--timeout", str(timeout_s), "--output", output,
             "--summary-json", str(work / f"companion_{controller}.json"),
             *(["--gains", str(gains)] if gains is not None else []),
             *(["--estimator", estimator] if estimator is not None else []),
             *(["--vehicle", str(vehicle)] if vehicle is not None else [])],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        assert comp.stderr is not None
        for line in comp.stderr:
            m = re.search(r"helix from t = ([0-9.]+) s", line)
            if m and not injected:
                at = float(m.group(1)) + fault_after_helix_s
                confirmed = True
                try:  # what `sitl inject --motor M --effectiveness E --at T` sends, confirmed by echo
                    set_sim_param(gcs_conn, "SIM_FAULT_T", at, 5.0)
                    set_sim_param(gcs_conn, f"SIM_MOT{motor}_EFF", effectiveness, 5.0)
                except Exception:
                    confirmed = False
                injected = {"t_s": at, "motor": motor, "effectiveness": effectiveness, "confirmed": confirmed}
        comp.wait(timeout=timeout_s)
    finally:
        if gcs_conn is not None:
            gcs_conn.close()
        if comp is not None and comp.poll() is None:
            comp.kill()
            comp.wait(timeout=10)
        if sitl.poll() is None:
            sitl.terminate()
        sitl.wait(timeout=10)
    out = json.loads((work / f"companion_{controller}.json").read_text())
    out["fault"] = injected
    sitl_summary = work / f"sitl_{controller}.json"
    if sitl_summary.exists():  # the frames that ran on without their answer (the companion's exit: 1)
        out["sitl_lockstep_timeouts"] = json.loads(sitl_summary.read_text()).get("lockstep_timeouts")
    return out


def _enable_torque_input(conn: Any, timeout_s: float) -> None:
    """SIM_TORQUE_EN = 1 (an INT32 parameter, sent byte-wise as PX4 does), confirmed by its echo."""
    from companion.params import set_param

    kept = set_param(conn, "SIM_TORQUE_EN", 1, 6, True, timeout_s)
    if kept is None:
        raise RuntimeError(f"no PARAM_VALUE echo for SIM_TORQUE_EN within {timeout_s:g} s")
    if kept != 1:
        raise RuntimeError("the SITL refused SIM_TORQUE_EN = 1")


def _mm(v: list[float | None]) -> str:
    return "/".join("  -  " if x is None else f"{x * 1000:5.1f}" for x in v)


def flight_result(r: dict[str, Any]) -> str:
    """'ok' only for a flight that ended cleanly and stayed inside the campaigns' survival bound (0.5 m
    of tracking error on every axis, sitl/campaign/run.py): a 2.4 m error is no result to compare."""
    from sitl.campaign.run import SURVIVAL_ERROR_M

    if r["exit_code"] != 0:
        return f"exit {r['exit_code']}"
    if not r["fault"].get("confirmed"):
        return "fault not confirmed"
    worst = max((x for x in r["mae_m"] if x is not None), default=None)
    if worst is None:
        return "no tracking samples"
    if worst > SURVIVAL_ERROR_M:
        return f"did not track (max |e| {worst:.2f} m > {SURVIVAL_ERROR_M:g} m)"
    return "ok"


def _print_table(results: dict[str, dict[str, Any]]) -> None:
    w = max(16, *(len(r["controller"]) for r in results.values()))
    print(f"{'controller':<{w}} {'RMSE x/y/z [mm]':<19} {'max|e| x/y/z [mm]':<19} {'rho_hat rotors 1-4':<24} "
          f"{'alarm':<18} {'latency med/p99 [ms]':<21} result")
    for r in results.values():
        lat = r["latency_ms"]
        lat_s = "-" if lat["median"] is None else f"{lat['median']:.2f}/{lat['p99']:.2f}"
        ok = flight_result(r)
        rho = "/".join(f"{x:.2f}" for x in r["rho_hat"])
        al = r["alarms"][0] if r["alarms"] else None
        fault_t = r["fault"].get("t_s")
        al_s = "none" if al is None else f"rotor {al['rotor']} +{al['t_s'] - fault_t:.2f} s" if fault_t else "-"
        print(f"{r['controller']:<{w}} {_mm(r['rmse_m']):<19} {_mm(r['mae_m']):<19} {rho:<24} {al_s:<18} "
              f"{lat_s:<21} {ok} ({r['wall_s']:.1f} s wall)")
    f = results["ftc"]
    for key in [k for k in results if k != "ftc"]:
        p = results[key]
        why = flight_result(p) if flight_result(f) == "ok" else "the FTC: " + flight_result(f)
        if why != "ok":
            print(f"no RMSE reduction vs {p['controller']} ({why})")
            continue
        if all(x is not None for x in f["rmse_m"] + p["rmse_m"]):
            red = [100.0 * (1.0 - a / b) for a, b in zip(f["rmse_m"], p["rmse_m"], strict=True)]
            print(f"FTC RMSE reduction vs {p['controller']} [%]: " + "/".join(f"{x:.1f}" for x in red))
    print()


def run_demo(realtime_speed: float | None = None, motor: int = 1, effectiveness: float = 0.7,
             vehicle: Path | None = None, autopilot: str = "px4") -> int:
    """``vehicle``: the vehicle file both processes fly (the SITL's plant and the companion's model);
    ``autopilot``: the SITL's personality ("ardupilot": the rates path only, ArduPilot has no torque
    input)."""
    clock = "--lockstep" if realtime_speed is None else f"--realtime --speed {realtime_speed:g}"
    who = "" if autopilot == "px4" else f" --autopilot {autopilot}"
    print(f"make demo: sitl run {clock}{who} flying companion run over MAVLink (127.0.0.1), the paper's helix")
    print(f"with the arm swinging; {100 * (1 - effectiveness):.0f} % loss of effectiveness on rotor {motor} "
          "from 1 s into the helix.")
    print("Rates path: FTC rates/ftc_tuned.toml (thrust-axis ESO, the companion's default); PID paper/pid.toml (the")
    print("paper's gains, c1 = 16) and rates/pid_tuned.toml (the same search as the FTC's, `make tune-rates`):\n")
    for output in ("rates", "torque") if autopilot == "px4" else ("rates",):
        if output == "torque":
            print("The same flight on the torque path (--output torque: U1 and body torques through PX4's mix,")
            print("SET_ACTUATOR_CONTROL_TARGET; the bundled SITL only, PX4 >= 1.14 dropped it). "
                  "FTC: torque/ftc_tuned.toml;")
            print("PID: the paper's gains (faster than the 30 ms motors: it does not fly the helix) and")
            print("torque/pid_slow_motors.toml (attitude gains re-tuned for the motors):")
        results = {}
        runs: list[tuple[str, str, Path | None]] = [("ftc", "ftc", None), ("pid", "pid", None)]
        if output == "rates":  # the PID as the FTC's search tuned it, beside the paper's gains
            runs.append(("pid_rates_tuned", "pid", FIRMWARE_PARAMS / "controllers" / "rates/pid_tuned.toml"))
        if output == "torque":
            runs.append(("pid_torque_slow_motors", "pid",
                         FIRMWARE_PARAMS / "controllers" / "torque/pid_slow_motors.toml"))
        for key, ctrl, gains in runs:
            t0 = time.monotonic()
            res = fly(ctrl, motor=motor, effectiveness=effectiveness, output=output, gains=gains,
                      realtime_speed=realtime_speed, vehicle=vehicle, autopilot=autopilot)
            res["wall_s"] = time.monotonic() - t0
            results[key] = res
        _print_table(results)
    print("max|e|: the largest absolute tracking error per axis (the tables' MAE).")
    truth = "/".join(f"{effectiveness:.2f}" if i == motor else "1" for i in range(1, 5))
    print(f"rho_hat: the companion's per-rotor effectiveness estimate from telemetry alone (truth {truth});")
    print("alarm: the first rotor it flagged (box_ls_track: the lowest estimate, below 0.85, its CUSUM of the "
          "loss past 0.05 s) and how long after the onset.\n")
    print("In-process reproduction of the paper (no MAVLink), Case 1:")
    print(paper_case_table(1))
    return 0


def paper_case_table(case: int) -> str:
    """``sitl experiment paper --case N --ftc-gains paper/ftc_tuned.toml --compare-paper-ftc``'s table."""
    from companion.vehicle import load_vehicle
    from sitl.harness.experiment import compare, paper_gain_set
    from sitl.harness.report import comparison_table
    from sitl.scenario import load_scenario, paper_case_path

    scenario = load_scenario(paper_case_path(case))
    gains = paper_gain_set(None, FIRMWARE_PARAMS / "controllers" / "paper" / "ftc_tuned.toml", compare_paper_ftc=True)
    return comparison_table(case, scenario, "paper", compare(load_vehicle(), scenario, gains), "pid")
