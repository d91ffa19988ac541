"""``sitl``: the simulated vehicle's command line (experiments, cross-check, benchmarks).

Shell code: argument parsing, files and printing only; the physics lives in ``sitl.plant``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from companion.config import ConfigError
from companion.vehicle import DEFAULT_VEHICLE, load_vehicle


def _vehicle_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE,
                   help="vehicle model TOML (default: %(default)s)")


def cmd_crosscheck(args: argparse.Namespace) -> int:
    from sitl.harness.crosscheck import run_crosscheck

    vehicle = load_vehicle(args.vehicle)
    res = run_crosscheck(vehicle, duration_s=args.duration, dt_s=args.dt, arm=not args.no_arm)
    if args.json:
        print(json.dumps(res.as_dict()))
    else:
        print(f"native RK4 vs JSBSim, {res.duration_s:g} s at {1 / res.dt_s:g} Hz, "
              f"arm {'swinging' if res.arm else 'off'} (max tilt {res.max_tilt_deg:.1f} deg, "
              f"{res.distance_flown_m:.1f} m flown)")
        print(f"  max position divergence: {res.max_position_error_m * 1000:.3f} mm")
        print(f"  max attitude divergence: {res.max_attitude_error_deg:.5f} deg")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from sitl.harness.bench import plant_benchmarks

    vehicle = load_vehicle(args.vehicle)
    out: dict[str, object] = dict(plant_benchmarks(vehicle))
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("crosscheck", help="fly one rotor-force history through our plant and JSBSim")
    _vehicle_arg(p)
    p.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 0.001)")
    p.add_argument("--no-arm", action="store_true", help="without the arm's reaction wrench")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_crosscheck)

    p = sub.add_parser("bench", help="benchmarks (medians of repeated blocks)")
    _vehicle_arg(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
