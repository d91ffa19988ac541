"""Fly the paper's helix against the bundled SITL, as you would against a PX4: start `sitl run`, start
`companion run` pointed at it, read the companion's summary.

    .venv/bin/python examples/fly_helix.py [--controller pid] [--arm-off]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from companion.link.ports import free_udp_ports
from companion.vehicle import FIRMWARE_PARAMS


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", choices=("ftc", "pid"), default="ftc")
    ap.add_argument("--quick", action="store_true", help="(accepted for run_all.py; the flight is already short)")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="fly_helix_"))
    # four free UDP ports on 127.0.0.1: the SITL's offboard and ground-station links and their peers
    sitl_port, companion_port, gcs_port, gcs_peer = free_udp_ports(4)
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--lockstep", "--duration", "60",
         "--params", str(FIRMWARE_PARAMS / "px4" / "companion_offboard.params"),
         "--offboard-port", str(sitl_port), "--offboard-remote-port", str(companion_port),
         "--gcs-port", str(gcs_port), "--gcs-remote-port", str(gcs_peer), "--lockstep-timeout", "0.5"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        # the same command flies a real vehicle: --connect udpin:0.0.0.0:14540 (or a serial port)
        done = subprocess.run(
            [sys.executable, "-m", "companion.cli", "run", "--controller", args.controller, "--arm",
             "--connect", f"udpin:127.0.0.1:{companion_port}", "--stale-ms", "1000", "--timeout", "90",
             "--summary-json", str(work / "summary.json")],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    if done.returncode != 0:
        print(done.stderr[-2000:], file=sys.stderr)
        return done.returncode
    s = json.loads((work / "summary.json").read_text())
    rmse = "/".join(f"{x * 1000:.1f}" for x in s["rmse_m"])
    print(f"{s['controller']}: helix flown, RMSE x/y/z {rmse} mm, setpoint latency median "
          f"{s['latency_ms']['median']:.2f} ms; summary in {work / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
