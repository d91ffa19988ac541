"""Inject a loss of effectiveness on one rotor in flight and read the companion's per-rotor estimator:
which rotor it names, how soon, and what effectiveness it estimates.

    .venv/bin/python examples/inject_rotor_fault.py [--motor 3] [--effectiveness 0.6]

The fault goes in over the ground-station link as `sitl inject --motor M --effectiveness E --at T`
sends it; the estimator sees only what a real autopilot streams (motor outputs, IMU).
"""

from __future__ import annotations

import argparse
import sys

from sitl.harness.demo import fly


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motor", type=int, choices=(1, 2, 3, 4), default=2)
    ap.add_argument("--effectiveness", type=float, default=0.6, help="what the rotor keeps (0..1)")
    ap.add_argument("--quick", action="store_true", help="(accepted for run_all.py; one flight either way)")
    args = ap.parse_args()
    r = fly("ftc", motor=args.motor, effectiveness=args.effectiveness)
    if r["exit_code"] != 0 or not r["fault"].get("confirmed"):
        print(f"flight did not complete (exit {r['exit_code']}, fault {r['fault']})", file=sys.stderr)
        return 1
    onset = r["fault"]["t_s"]
    print(f"fault: rotor {args.motor} keeps {args.effectiveness:.2f} from t = {onset:.2f} s")
    print("rho_hat, rotors 1-4: " + " ".join(f"{x:.2f}" for x in r["rho_hat"]))
    if not r["alarms"]:
        print("no alarm raised")
        return 1
    first = r["alarms"][0]
    print(f"alarm: rotor {first['rotor']} {first['t_s'] - onset:.2f} s after the onset "
          f"(estimate {first['rho_hat']:.2f}); {'right' if first['rotor'] == args.motor else 'WRONG'} rotor")
    return 0 if first["rotor"] == args.motor else 1


if __name__ == "__main__":
    sys.exit(main())
