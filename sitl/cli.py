"""``sitl``: the simulated vehicle's command line (experiments, cross-check, benchmarks).

Shell code: argument parsing, files and printing only; the physics lives in ``sitl.plant``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.config import ConfigError
from companion.vehicle import DEFAULT_VEHICLE, load_vehicle
from sitl.campaign.cli import add_campaign_parser


def _vehicle_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--vehicle", type=Path, default=DEFAULT_VEHICLE,
                   help="vehicle model TOML (default: %(default)s)")


def _engine_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", choices=("scalar", "fast", "auto"), default="auto",
                   help="fast: the compiled kernels of sitl/fast (needs numba, the fast extra; the same records); "
                        "scalar: CPython; auto (default): fast where it flies (in process, rotor faults, a box_ls "
                        "estimator, numba installed), else scalar")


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
    from sitl.harness.bench import (
        campaign_benchmarks,
        control_benchmarks,
        lockstep_benchmarks,
        plant_benchmarks,
        rotorpy_comparison,
    )

    vehicle = load_vehicle(args.vehicle)
    out: dict[str, object] = dict(plant_benchmarks(vehicle))
    out.update(control_benchmarks(vehicle))
    camp = campaign_benchmarks(vehicle_path=args.vehicle)
    out.update(camp)
    out.update(rotorpy_comparison(vehicle, camp.get("campaign_vehicle_step_us_torque_fast")))
    out.update(lockstep_benchmarks(vehicle_path=args.vehicle))
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v}")
    return 0


def cmd_experiment(args: argparse.Namespace) -> int:
    from sitl.harness.experiment import compare, paper_gain_set
    from sitl.harness.report import comparison_json, comparison_table, write_csv, write_plots
    from sitl.scenario import load_scenario, paper_case_path

    vehicle = load_vehicle(args.vehicle)
    scenario = load_scenario(args.scenario if args.scenario else paper_case_path(args.case))
    case = None if args.scenario else args.case
    gains = paper_gain_set(args.gains, args.ftc_gains, args.compare_paper_ftc)
    for extra in args.add or []:
        from companion.control.gains import load_gains

        g = load_gains(extra)
        if g.name in gains:
            raise SystemExit(f"--add {extra}: a controller named {g.name!r} is already in the comparison")
        gains[g.name] = g
    if args.baseline not in gains:
        raise SystemExit(f"--baseline {args.baseline}: not a controller of this comparison ({', '.join(gains)})")
    record = bool(args.csv or args.plot)
    results = compare(vehicle, scenario, gains, args.fault_model, args.engine, record=record)
    prefix = scenario.name + ("" if args.fault_model == "paper" else f"_{args.fault_model}")
    if args.json:
        print(json.dumps(comparison_json(case, scenario, args.fault_model, results, args.baseline)))
    else:
        print(comparison_table(case, scenario, args.fault_model, results, args.baseline))
    if args.csv:
        for p in write_csv(results, args.csv, prefix):
            print(f"wrote {p}", file=sys.stderr)
    if args.plot:
        for p in write_plots(results, args.plot, prefix, f"Case {case}" if case is not None else scenario.name):
            print(f"wrote {p}", file=sys.stderr)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """The main job: the SITL flying the companion over MAVLink with a rotor fault (demo.py)."""
    from sitl.harness.demo import run_demo

    if not 0.0 <= args.effectiveness <= 1.0:
        print(f"sitl demo: --effectiveness {args.effectiveness:g} is outside [0, 1]", file=sys.stderr)
        return 2
    return run_demo(args.speed if args.realtime else None, args.motor, args.effectiveness, vehicle=args.vehicle,
                    autopilot=args.autopilot)


def cmd_run(args: argparse.Namespace) -> int:
    import signal

    from sitl.bridge import Bridge, BridgeConfig

    cfg = BridgeConfig(
        vehicle=args.vehicle, params=list(args.params or []), scenario=args.scenario, lockstep=not args.realtime,
        speed=args.speed, frame_hz=args.frame_hz, duration_s=args.duration, host=args.host,
        offboard_port=args.offboard_port, offboard_remote_port=args.offboard_remote_port, gcs_port=args.gcs_port,
        gcs_remote_port=args.gcs_remote_port, lockstep_timeout_s=args.lockstep_timeout,
        lockstep_lag=args.lockstep_lag, tlog=args.tlog,
        summary_json=args.summary_json, signing_key=args.signing_key, engine=args.engine,
        start=args.start, hold_s=args.hold, autopilot=args.autopilot, ardupilot_version=args.ardupilot_version,
        px4_version=args.px4_version,
    )
    try:
        bridge = Bridge(cfg)
    except OSError as exc:
        print(f"sitl run: cannot open the MAVLink ports: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"sitl run: {exc}", file=sys.stderr)
        return 2

    def stop(signum: int, frame: object) -> None:
        bridge.stop_requested = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    print(f"sitl run: {'lockstep' if cfg.lockstep else 'realtime'}; offboard link {cfg.host}:{cfg.offboard_port} -> "
          f"{cfg.offboard_remote_port}, ground station {cfg.host}:{cfg.gcs_port} -> {cfg.gcs_remote_port}",
          file=sys.stderr, flush=True)
    summary = bridge.run()
    print(f"sitl run: {summary['sim_time_s']:.3f} s simulated in {summary['wall_time_s']:.3f} s, "
          f"{summary['malformed_dropped']} malformed packets dropped", file=sys.stderr)
    return 0


def cmd_linktable(args: argparse.Namespace) -> int:
    """The link table: the mission through sitl relay, clean and impaired (linktable.py)."""
    from sitl.harness.linktable import run_linktable

    if args.seeds < 1:
        print(f"sitl linktable: --seeds {args.seeds} must be >= 1", file=sys.stderr)
        return 2
    return run_linktable(args.seeds, args.out, args.only)


def cmd_relay(args: argparse.Namespace) -> int:
    """A UDP relay that drops, delays and duplicates datagrams (sitl/relay.py)."""
    import json

    from sitl.relay import RelayConfig, run_relay

    host, sep, port = args.forward.rpartition(":")
    if not sep or not port.isdigit():
        print(f"sitl relay: --forward {args.forward!r}: expected HOST:PORT", file=sys.stderr)
        return 2
    cfg = RelayConfig(args.listen, (host or "127.0.0.1", int(port)), host=args.host, loss=args.loss,
                      jitter_ms=args.jitter_ms, dup=args.dup, drop_first_command=args.drop_first_command,
                      seed=args.seed, duration_s=args.duration)
    try:
        counts = run_relay(cfg)
    except (ValueError, OSError) as exc:
        print(f"sitl relay: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(counts))
    return 0


def cmd_inject(args: argparse.Namespace) -> int:
    from sitl.inject import run_inject

    return run_inject(args)


def _add_crosscheck(sub: Any) -> None:
    p = sub.add_parser("crosscheck", help="fly one rotor-force history through our plant and JSBSim")
    _vehicle_arg(p)
    p.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--dt", type=float, default=1e-3, help="time step [s] (default 0.001)")
    p.add_argument("--no-arm", action="store_true", help="without the arm's reaction wrench")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_crosscheck)


def _add_experiment(sub: Any) -> None:
    p = sub.add_parser("experiment", help="in-process experiments (no MAVLink)")
    esub = p.add_subparsers(dest="experiment", required=True)
    p = esub.add_parser("paper", help="PID vs NTSM vs FTC on the paper's helix with faults: RMSE and MAE "
                        "(the maximum absolute error) per axis")
    p.add_argument("--case", type=int, choices=(0, 1, 2, 3), default=1,
                   help="0 no fault, 1 loss of effectiveness, 2 bias, 3 staggered (default 1)")
    _vehicle_arg(p)
    p.add_argument("--gains", type=Path, default=None, help="directory with pid/ntsm/paper/ftc.toml")
    p.add_argument("--ftc-gains", type=Path, default=None, help="gain file for the FTC (e.g. paper/ftc_tuned.toml)")
    p.add_argument("--baseline", default="pid", metavar="NAME",
                   help="the row the reductions are computed against (default pid; e.g. pid_torque_slow_motors "
                        "with --add)")
    p.add_argument("--add", type=Path, action="append", metavar="GAINS",
                   help="an extra controller (any gain file, e.g. torque/pid_slow_motors.toml), named by its "
                        "[controller] name; repeatable")
    p.add_argument("--compare-paper-ftc", action="store_true",
                   help="with --ftc-gains: run the paper-gain FTC too, as a fourth controller")
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (instead of --case)")
    p.add_argument("--fault-model", choices=("paper", "rotor"), default="paper",
                   help="paper: Eq. 8 on U1..U4, no saturation; rotor: per-rotor faults, saturation, motor lag")
    p.add_argument("--engine", choices=("native", "jsbsim"), default="native", help="rigid-body engine")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--csv", type=Path, default=None, metavar="DIR", help="write time series")
    p.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write figures (needs the plot extra)")
    p.set_defaults(func=cmd_experiment)


def _add_run(sub: Any) -> None:
    p = sub.add_parser("run", help="the simulated vehicle: a PX4-like autopilot over MAVLink")
    _vehicle_arg(p)
    clock = p.add_mutually_exclusive_group()
    clock.add_argument("--lockstep", action="store_true", default=True,
                       help="advance sim time as the companion answers (default)")
    clock.add_argument("--realtime", action="store_true", help="run on the wall clock")
    p.add_argument("--speed", type=float, default=1.0, help="with --realtime: K x real time")
    p.add_argument("--duration", type=float, default=None, help="stop after this much sim time [s]")
    p.add_argument("--params", type=Path, action="append",
                   help="parameter file to load (repeatable): QGC .params for PX4; .parm (MAVProxy/Mission "
                        "Planner) or .params for --autopilot ardupilot")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="what the SITL is toward its peers: PX4 (default) or ArduCopter")
    p.add_argument("--ardupilot-version", choices=("4.6", "4.5", "4.5.1"), default="4.6",
                   help="with --autopilot ardupilot: the ArduCopter release it behaves as (4.5: no HIGHRES_IMU; "
                        "4.5.1: also levels at north on GUID_TIMEOUT)")
    p.add_argument("--px4-version", choices=("1.16", "1.15"), default="1.16",
                   help="the PX4 release it behaves as (1.15: no MC_YAW_TQ_CUTOFF yaw torque low-pass)")
    p.add_argument("--scenario", type=Path, default=None, help="scenario TOML (faults, arm motion, wind)")
    p.add_argument("--tlog", type=Path, default=None, help="record every packet both ways")
    p.add_argument("--summary-json", type=Path, default=None, help="write what happened, at exit")
    p.add_argument("--signing-key", type=Path, default=None, help="32-byte MAVLink 2 signing key file")
    p.add_argument("--engine", choices=("native", "jsbsim"), default="native")
    p.add_argument("--start", choices=("ground", "reference"), default="ground",
                   help="ground: disarmed on the pad; reference (needs --scenario): armed, in the air on the "
                        "scenario's reference at t = 0, held there for --hold seconds (a test stand), then released")
    p.add_argument("--hold", type=float, default=3.0,
                   help="with --start reference: autopilot seconds the vehicle is held before the release "
                        "(plant time 0, when the scenario's faults and arm motion start) (default 3)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--offboard-port", type=int, default=14580, help="local port of the offboard-API link")
    p.add_argument("--offboard-remote-port", type=int, default=14540, help="the companion's port")
    p.add_argument("--gcs-port", type=int, default=18570, help="local port of the ground-station link")
    p.add_argument("--gcs-remote-port", type=int, default=14550, help="the ground station's port")
    p.add_argument("--frame-hz", type=float, default=250.0, help="telemetry frame rate (sim time)")
    p.add_argument("--lockstep-timeout", type=float, default=0.05, help="wall-time bound of a lockstep wait [s]")
    p.add_argument("--lockstep-lag", type=int, choices=(0, 1), default=0,
                   help="frames between an ODOMETRY and the frame its answer acts on, beyond the next one: 0 "
                        "(no transport delay) or 1 (the companion computes while the sim runs; faster)")
    p.set_defaults(func=cmd_run)


def _add_relay(sub: Any) -> None:
    p = sub.add_parser("relay", help="a UDP relay that drops, delays and duplicates datagrams (link tests)")
    p.add_argument("--listen", type=int, required=True, help="the port the client (autopilot or SITL) sends to")
    p.add_argument("--forward", required=True, metavar="HOST:PORT", help="where its datagrams go (the companion)")
    p.add_argument("--host", default="127.0.0.1", help="the address to bind (default 127.0.0.1)")
    p.add_argument("--loss", type=float, default=0.0, help="drop probability per datagram, both ways")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="uniform 0..J ms delay per datagram (reorders)")
    p.add_argument("--dup", type=float, default=0.0, help="duplicate probability per datagram")
    p.add_argument("--drop-first-command", action="store_true",
                   help="drop the first transmission of each COMMAND_LONG, PARAM_SET and PARAM_REQUEST_READ "
                        "(tests the retries)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--duration", type=float, default=60.0, help="stop after this many seconds (wall)")
    p.set_defaults(func=cmd_relay)


def _add_linktable(sub: Any) -> None:
    p = sub.add_parser("linktable", help="the mission through sitl relay, clean and impaired, against the "
                                         "targets (realtime flights, about 25 s each)")
    p.add_argument("--seeds", type=int, default=4, help="seeds of the random-loss rows")
    p.add_argument("--out", type=Path, default=None, help="directory for the flights' files and linktable.json")
    p.add_argument("--only", default=None, help="fly the clean row and the rows whose name contains this text")
    p.set_defaults(func=cmd_linktable)


def _add_inject(sub: Any) -> None:
    p = sub.add_parser("inject", help="inject a motor fault into a running vehicle")
    p.add_argument("--connect", default="udpin:127.0.0.1:14550", help="pymavlink connection (the GCS link)")
    p.add_argument("--motor", type=int, required=True, help="motor 1..4 (0 with --clear: all)")
    p.add_argument("--effectiveness", type=float, default=None, help="0..1 (1 healthy)")
    p.add_argument("--bias", type=float, default=None, help="thrust bias [N]")
    p.add_argument("--at", type=float, default=None, help="sim time [s] at which the fault starts")
    p.add_argument("--off", action="store_true", help="motor off")
    p.add_argument("--clear", action="store_true", help="remove the fault")
    p.add_argument("--standard", action="store_true", help="send only MAV_CMD_INJECT_FAILURE (works on PX4)")
    p.add_argument("--type", choices=("slow", "stuck", "intermittent"), default="slow",
                   help="with --standard and no --off/--clear")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for each confirmation")
    p.set_defaults(func=cmd_inject)


def _add_demo(sub: Any) -> None:
    p = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    _vehicle_arg(p)
    p.add_argument("--realtime", action="store_true", help="fly on the wall clock (sitl run --realtime), not lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="with --realtime: wall-clock speed-up")
    p.add_argument("--motor", type=int, choices=(1, 2, 3, 4), default=1, help="the faulted rotor (PX4 numbering)")
    p.add_argument("--effectiveness", type=float, default=0.7, help="what the faulted rotor keeps (0..1)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="the SITL's personality (ardupilot: ArduCopter in GUIDED_NOGPS, the rates path only)")
    p.set_defaults(func=cmd_demo)


def _add_bench(sub: Any) -> None:
    p = sub.add_parser("bench", help="benchmarks (medians of repeated blocks)")
    _vehicle_arg(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sitl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    _add_crosscheck(sub)
    _add_experiment(sub)
    _add_run(sub)
    _add_relay(sub)
    _add_linktable(sub)
    _add_inject(sub)
    add_campaign_parser(sub, _engine_arg)
    _add_demo(sub)
    _add_bench(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except ConfigError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
