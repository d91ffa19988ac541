"""``companion bench``: the companion's own benchmarks (a shell: it starts ``sitl run`` as a process).

* ``controller_step_us``: one rates-cascade step (FTC position stage + attitude stage), median;
* ``estimator_update_us_box_ls`` / ``_rls``: one per-rotor estimator update (a 250 Hz IMU sample);
* ``latency_ms``: telemetry received -> setpoint sent, against ``sitl run --realtime``;
* ``lockstep_realtime_factor``: the full mission against ``sitl run --lockstep`` at 250 Hz (each
  setpoint acts on the next frame: the processes take turns), sim time over wall time while the
  companion answers (``lockstep_run_realtime_factor``: over the SITL's whole run, which also holds
  its wait for the companion that has exited), and ``lockstep_lag1_realtime_factor`` with
  ``--lockstep-lag 1`` (one frame later: they overlap);
* ``peak_rss_mib``: the running ``companion run``'s peak resident memory (its own getrusage);
* ``startup_s``: process start -> first setpoint sent, against an autopilot already running.
Medians and one run each: the machines are shared and noisy.
"""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.gains import default_gains_file, load_gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.link.ports import free_udp_ports
from companion.rotation import euler_to_quat
from companion.trajectory import Helix
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel


def controller_step_us(vehicle: VehicleModel, steps: int = 1000, blocks: int = 15) -> float:
    gains = load_gains(default_gains_file("rates", "ftc"))  # the companion's default FTC
    casc = RatesCascade(make_controller(gains, vehicle), vehicle, rates_stage_for(gains, vehicle))
    traj = Helix()
    q = euler_to_quat(0.02, -0.01, 0.005)
    ms = [measure(k * 4e-3, (0.01, -0.02, 0.03), (1.2, 0.1, 0.25), q, (0.1, -0.05, 0.02)) for k in range(steps)]
    refs = [traj(k * 4e-3) for k in range(steps)]
    samples = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for k in range(steps):
            casc.step(ms[k], refs[k], 4e-3)
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(samples)


def _flight(clock: str, work: Path, companion_timeout: float, extra: tuple[str, ...] = (),
            vehicle_path: Path | None = None) -> tuple[dict[str, Any], dict[str, Any], float]:
    veh = ("--vehicle", str(vehicle_path)) if vehicle_path is not None else ()
    ob, ob_remote, gcs, gcs_remote = free_udp_ports(4)
    py = sys.executable
    tag = clock + "".join(extra)
    sitl = subprocess.Popen(
        [py, "-m", "sitl.cli", "run", clock, *extra, *veh, "--duration", "60", "--lockstep-timeout", "0.5",
         "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"), "--offboard-port", str(ob),
         "--offboard-remote-port", str(ob_remote), "--gcs-port", str(gcs), "--gcs-remote-port", str(gcs_remote),
         "--summary-json", str(work / f"sitl{tag}.json")],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.5)  # "against a ready autopilot"
        t_start = time.time()
        subprocess.run([py, "-m", "companion.cli", "run", *veh, "--connect", f"udpin:127.0.0.1:{ob_remote}", "--arm",
                        "--timeout", str(companion_timeout), "--summary-json", str(work / f"comp{tag}.json")],
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=companion_timeout + 30)
    finally:
        if sitl.poll() is None:
            sitl.terminate()
        sitl.wait(timeout=10)
    comp = json.loads((work / f"comp{tag}.json").read_text())
    sim = json.loads((work / f"sitl{tag}.json").read_text())
    return comp, sim, t_start


def estimator_update_us(vehicle: VehicleModel, kind: str, samples: int = 2500, blocks: int = 7) -> float:
    """One per-rotor estimator update (a 250 Hz IMU sample), median over blocks of a hover with the
    motors and rates moving (every 5th sample of box_ls also runs its QP and CUSUM)."""
    import math

    from companion.estimation.factory import make_estimator

    hover = vehicle.rotors.signal_from_thrust(vehicle.hover_thrust_per_rotor_n)
    g = vehicle.gravity_m_s2
    data = [([hover + 0.05 * math.sin(0.03 * k + i) for i in range(4)], (0.1 * math.sin(0.02 * k), 0.0, g),
             (0.2 * math.sin(0.05 * k), 0.1 * math.cos(0.04 * k), 0.0)) for k in range(samples)]
    out = []
    for b in range(blocks):
        est = make_estimator(kind, vehicle)
        t0 = time.perf_counter()
        for k, (s, f, w) in enumerate(data):
            est.update((b * samples + k) * 4e-3, s, f, w)
        out.append((time.perf_counter() - t0) / samples * 1e6)
    return statistics.median(out)


def run_bench(vehicle: VehicleModel, vehicle_path: Path | None = None) -> dict[str, Any]:
    """The figures of the module docstring; the flights fly ``vehicle_path`` (default: the shipped one)."""
    work = Path(tempfile.mkdtemp(prefix="am_cbench_"))
    out: dict[str, Any] = {"controller_step_us": round(controller_step_us(vehicle), 2)}
    for kind in ("box_ls_track", "box_ls", "rls"):
        out[f"estimator_update_us_{kind}"] = round(estimator_update_us(vehicle, kind), 2)
    comp, _, t_start = _flight("--realtime", work, companion_timeout=8.0, vehicle_path=vehicle_path)
    out["latency_ms"] = {k: round(v, 3) if v is not None else None for k, v in comp["latency_ms"].items()}
    first = comp.get("first_setpoint_unix_s")
    out["startup_s"] = round(first - t_start, 3) if first else None
    out["peak_rss_mib"] = comp["peak_rss_mib"]
    comp, sim, _ = _flight("--lockstep", work, companion_timeout=60.0, vehicle_path=vehicle_path)
    # while the companion answers (the SITL's first to last answered frame): the whole run's factor
    # also holds the wait for a companion that has exited, up to the 0.5 s lockstep bound
    out["lockstep_realtime_factor"] = sim.get("lockstep_answered_realtime_factor")
    out["lockstep_run_realtime_factor"] = sim.get("realtime_factor")
    out["lockstep_mission_done"] = comp["exit_code"] == 0
    # --lockstep-lag 1: the answer acts one frame later and the two processes overlap
    comp, sim, _ = _flight("--lockstep", work, companion_timeout=60.0, extra=("--lockstep-lag", "1"),
                           vehicle_path=vehicle_path)
    out["lockstep_lag1_realtime_factor"] = sim.get("lockstep_answered_realtime_factor")
    out["lockstep_lag1_mission_done"] = comp["exit_code"] == 0
    return out
