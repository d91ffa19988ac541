"""``companion``: the companion-computer command line (a shell)."""

from __future__ import annotations

import argparse
import json
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from companion.config import ConfigError
from companion.control.gains import DEFAULT_GAINS, default_gains_file
from companion.estimation.factory import ESTIMATORS
from companion.mission import MISSIONS_DIR, load_mission
from companion.vehicle import DEFAULT_VEHICLE, load_vehicle


def cmd_run(args: argparse.Namespace) -> int:
    from companion.service import CompanionService, ServiceConfig

    vehicle = load_vehicle(args.vehicle)
    mission = load_mission(args.mission)
    gains = args.gains or default_gains_file(args.output, args.controller)
    cfg = ServiceConfig(connect=args.connect, sysid=args.sysid, control_hz=args.rate, arm=args.arm,
                        stale_s=args.stale_ms / 1000.0, resume_s=args.resume_s, timeout_s=args.timeout,
                        profile=args.profile,
                        summary_json=args.summary_json,
                        signing_key=args.signing_key, tlog=args.tlog, output=args.output, baud=args.baud,
                        estimator=args.estimator, motor_outputs=args.motor_outputs)
    svc = CompanionService(cfg, vehicle, gains, mission)

    def stop(signum: int, frame: object) -> None:
        # the first SIGTERM / Ctrl-C asks the run to hand over and end; a second one is not polite
        svc.request_stop(signal.Signals(signum).name)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    res = svc.run()
    if args.json:
        print(json.dumps(res.summary))
    return res.exit_code


def cmd_bench(args: argparse.Namespace) -> int:
    from companion.bench import run_bench

    out = run_bench(load_vehicle(args.vehicle), args.vehicle)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:28s} {v}")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    from companion.params import ParamFileError, diff, push

    try:
        if args.action == "push":
            ok, bad = push(args.file, args.connect, baud=args.baud,
                           allow_failure_injection=args.allow_failure_injection)
            print(f"{len(ok)} parameters confirmed")
            for line in bad:
                print(f"mismatch: {line}", file=sys.stderr)
            return 0 if not bad else 3
        lines = diff(args.file, args.connect, baud=args.baud)
        for line in lines:
            print(line)
        if not lines:
            print("no differences")
        return 0 if not lines else 3
    except ParamFileError as exc:
        print(f"companion params: {exc}", file=sys.stderr)
        return 2


def cmd_check(args: argparse.Namespace) -> int:
    v = load_vehicle(args.vehicle)
    print(f"{v.name}: {v.total_mass_kg:.3f} kg, inertia {v.inertia_diag_kg_m2}, "
          f"hover thrust {v.hover_thrust_per_rotor_n:.2f} N per rotor")
    return 0


def cmd_gains_show(args: argparse.Namespace) -> int:
    """The gains a gain file gives on a vehicle: derived where the file states them airframe-free."""
    from companion.control.advice import warnings_for
    from companion.control.derive import derived_rows, rate_loop_from_params, shipped_rate_loop
    from companion.control.gains import load_gains
    from companion.params import ParamFileError

    g = load_gains(args.gains)
    v = load_vehicle(args.vehicle)
    try:
        loop = rate_loop_from_params(args.px4_params) if args.px4_params else shipped_rate_loop()
    except ParamFileError as exc:
        print(f"companion gains: {exc}", file=sys.stderr)
        return 2
    rows = derived_rows(g, v, loop)
    warn = [f"[{path} path] {w}" for path in ("rates", "torque") for w in warnings_for(g, v, loop, path)]
    if args.json:
        print(json.dumps({"gains": str(args.gains), "vehicle": str(args.vehicle),
                          "rows": [{"key": k, "value": val, "from": how} for k, val, how in rows], "warnings": warn}))
        return 0
    print(f"{g.name} ({g.kind}) on {v.name}:")
    for k, val, how in rows:
        print(f"  {k:30s} {val:40s} {how}")
    for w in warn:
        print(f"warning: {w}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="companion", description="fault-tolerant companion controller")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="fly a mission over MAVLink (PX4 OFFBOARD, body rates + thrust)")
    p.add_argument("--connect", default="udpin:0.0.0.0:14540", help="pymavlink connection string")
    p.add_argument("--sysid", type=int, default=1, help="the vehicle's system id")
    p.add_argument("--baud", type=int, default=921600, help="serial baud rate (serial devices)")
    p.add_argument("--controller", choices=sorted(DEFAULT_GAINS["rates"]), default="ftc")
    p.add_argument("--profile", choices=("auto", "px4", "ardupilot"), default="auto",
                   help="autopilot profile; auto: from its HEARTBEAT")
    p.add_argument("--output", choices=("rates", "torque"), default="rates",
                   help="rates: thrust + body rates (PX4 OFFBOARD); torque: the full paper scheme (bundled SITL only)")
    p.add_argument("--gains", type=Path, default=None, help="gain file (overrides --controller's)")
    p.add_argument("--mission", type=Path, default=MISSIONS_DIR / "helix.toml")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE)
    p.add_argument("--rate", type=float, default=250.0, help="control and telemetry rate [Hz]")
    p.add_argument("--estimator", choices=ESTIMATORS, default="box_ls_track",
                   help="per-rotor fault estimator: box_ls_track (default: docs/design/control.md 2.7's filtered "
                        "box-constrained LS and CUSUM, with the common-mode scale tracked on a healthy rotor and an "
                        "envelope gate), "
                        "box_ls (2.7 as written: calibration window 1.5-3 s) or rls (the ESO + recursive least "
                        "squares)")
    p.add_argument("--motor-outputs", choices=("auto", "pwm", "dshot", "normalized"), default="auto",
                   help="units of ACTUATOR_OUTPUT_STATUS: auto (from PWM_MAIN_FUNCn/MINn/MAXn/TIMn and DSHOT_MIN, read "
                        "at start), pwm or dshot (the protocol forced, ranges still read), normalized (0..1: the "
                        "bundled SITL with SIM_ACT_NORM = 1)")
    p.add_argument("--arm", action="store_true", help="allow the companion to arm the vehicle")
    p.add_argument("--stale-ms", type=float, default=100.0, help="telemetry watchdog [ms]")
    p.add_argument("--resume-s", type=float, default=10.0,
                   help="after a watchdog stop, wait this long for telemetry, then resume through the state "
                        "machine (hold, then land or hand back); 0: exit at once [s]")
    p.add_argument("--timeout", type=float, default=120.0, help="wall-time bound [s]")
    p.add_argument("--summary-json", type=Path, default=None)
    p.add_argument("--signing-key", type=Path, default=None, help="32-byte MAVLink 2 signing key file")
    p.add_argument("--tlog", type=Path, default=None, help="record every packet both ways")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=cmd_run)
    p = sub.add_parser("bench", help="benchmarks (needs the sitl package for the flights)")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_bench)
    p = sub.add_parser("params", help="push a .params/.parm file to the autopilot, or diff it")
    p.add_argument("action", choices=("push", "diff"))
    p.add_argument("file", type=Path)
    p.add_argument("--connect", default="udpin:0.0.0.0:14550", help="pymavlink connection string")
    p.add_argument("--baud", type=int, default=921600, help="serial baud rate (serial devices)")
    p.add_argument("--allow-failure-injection", action="store_true",
                   help="push: set SYS_FAILURE_EN != 0 on an autopilot that is not the bundled SITL too")
    p.set_defaults(func=cmd_params)
    p = sub.add_parser("gains", help="gain files: show the gains derived for a vehicle")
    p.add_argument("action", choices=("show",))
    p.add_argument("--gains", type=Path, required=True, help="gain file")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE)
    p.add_argument("--px4-params", type=Path, default=None,
                   help="PX4 parameter file with the rate-loop gains "
                        "(default: firmware_params/px4/companion_offboard.params)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_gains_show)
    p = sub.add_parser("check-vehicle", help="load and validate a vehicle file")
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE)
    p.set_defaults(func=cmd_check)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"companion: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
