"""``sitl``: the simulated vehicle's command line (experiments, cross-check, benchmarks).

Shell code: argument parsing, files and printing only; the physics lives in ``sitl.plant``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from companion.config import ConfigError
from companion.estimation.factory import ESTIMATORS
from companion.vehicle import DEFAULT_VEHICLE, load_vehicle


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


def cmd_campaign_run(args: argparse.Namespace) -> int:
    from sitl.campaign.execute import CampaignError, CampaignOptions, run_campaign
    from sitl.campaign.report import summary_table
    from sitl.campaign.spec import load_spec

    spec = load_spec(args.spec)
    path = args.path or spec.path
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    opts = CampaignOptions(runs=args.runs or spec.runs, seed=spec.seed if args.seed is None else args.seed,
                           path=path, transport=args.transport, workers=workers, dask=args.dask, quiet=args.quiet,
                           estimator=args.estimator, engine=args.engine,
                           controllers=tuple(args.controllers.split(",")) if args.controllers else None)
    try:
        summary = run_campaign(spec, args.out, opts)
    except CampaignError as exc:
        print(f"sitl campaign: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"sitl campaign: interrupted; {args.out / 'runs.jsonl'} holds every run finished so far: "
              "the same command resumes", file=sys.stderr)
        return 130
    if not args.quiet:
        print(summary_table(summary))
    print(f"results: {args.out / 'runs.jsonl'}, {args.out / 'summary.json'}", file=sys.stderr)
    return 0


def _resumable(command: str, errors: tuple[type[Exception], ...], work: Callable[[], Any]) -> tuple[int, Any]:
    """Run a campaign command's work: (0, its result), or (2, None) on one of ``errors`` and (130,
    None) on an interrupt, each said on stderr (the campaign directories resume)."""
    try:
        return 0, work()
    except errors as exc:
        print(f"sitl campaign {command}: {exc}", file=sys.stderr)
        return 2, None
    except KeyboardInterrupt:
        print(f"sitl campaign {command}: interrupted; the same command resumes", file=sys.stderr)
        return 130, None


def cmd_campaign_tune(args: argparse.Namespace) -> int:
    from sitl.campaign.execute import CampaignError
    from sitl.campaign.plan import PlanError
    from sitl.campaign.tune import TuneError, parse_grid, parse_set, tune_table

    if args.plan is not None:
        return _campaign_plan(args)
    if args.spec is None or args.gains is None or not args.grid:
        print("sitl campaign tune: give a campaign spec, --gains and --grid (or --plan FILE)", file=sys.stderr)
        return 2
    rc, result = _resumable("tune", (TuneError, CampaignError, PlanError),
                            lambda: _tune_once(args.spec, args.gains, parse_grid(args.grid), parse_set(args.set or []),
                                               args.out, args.runs, args.seed, args.path, args))
    if rc:
        return rc
    print(tune_table(result))
    print(f"results: {args.out / 'tune.json'}, best: {args.out / 'best.toml'}", file=sys.stderr)
    return 0


def _options(args: argparse.Namespace, runs: int | None, seed: int | None, path: str | None, spec: Any) -> Any:
    from sitl.campaign.execute import CampaignOptions

    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    return CampaignOptions(runs=runs or spec.runs, seed=spec.seed if seed is None else seed,
                           path=path or spec.path, workers=workers, quiet=args.quiet, engine=args.engine)


def _tune_once(spec_path: Path, gains: Path, grid: dict[str, list[Any]], fixed: dict[str, Any], out: Path,
               runs: int | None, seed: int | None, path: str | None, args: argparse.Namespace) -> Any:
    from sitl.campaign.spec import load_spec
    from sitl.campaign.tune import tune

    spec = load_spec(spec_path)
    return tune(spec, gains, grid, out, _options(args, runs, seed, path, spec), fixed)


def _campaign_plan(args: argparse.Namespace) -> int:
    """``sitl campaign tune --plan FILE``: every step of a tuning plan (sitl/campaign/plan.py), in order."""
    from sitl.campaign.execute import CampaignError
    from sitl.campaign.gate import DEFAULT_MARGIN, GateError, gate, gate_table
    from sitl.campaign.plan import GateStep, PlanError, TuneStep, load_plan, run_plan
    from sitl.campaign.spec import load_spec
    from sitl.campaign.tune import TuneError, tune_table

    def run_tune(step: TuneStep, gains: Path, out: Path) -> None:
        print(f"plan step {step.name}: search {gains} on {step.spec}", file=sys.stderr, flush=True)
        result = _tune_once(step.spec, gains, step.grid, step.fixed, out, step.runs, step.seed, step.path, args)
        print(tune_table(result))

    def run_gate(step: GateStep, candidate: Path, incumbent: Path, out: Path) -> None:
        print(f"plan step {step.name}: gate {candidate} against {incumbent}", file=sys.stderr, flush=True)
        specs = [load_spec(s) for s in step.specs]
        opts = _options(args, step.runs, step.seed, step.path, specs[0])
        margin = DEFAULT_MARGIN if step.margin is None else step.margin
        print(gate_table(gate(specs, candidate, incumbent, out, opts, margin)))

    rc, done = _resumable("tune", (TuneError, CampaignError, PlanError, GateError),
                          lambda: run_plan(load_plan(args.plan), args.out, run_tune, run_gate, args.only))
    if rc:
        return rc
    print(f"plan {args.plan}: {len(done)} steps into {args.out} ({', '.join(done) or 'none matched --only'})",
          file=sys.stderr)
    return 0


def cmd_campaign_gate(args: argparse.Namespace) -> int:
    from sitl.campaign.execute import CampaignError, CampaignOptions
    from sitl.campaign.gate import DEFAULT_MARGIN, GateError, gate, gate_table
    from sitl.campaign.spec import load_spec

    specs = [load_spec(s) for s in args.specs]
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    opts = CampaignOptions(runs=args.runs, seed=args.seed, path=args.path, workers=workers, quiet=args.quiet,
                           engine=args.engine)
    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    rc, result = _resumable("gate", (GateError, CampaignError),
                            lambda: gate(specs, args.candidate, args.incumbent, args.out, opts, margin))
    if rc:
        return rc
    print(gate_table(result))
    print(f"results: {args.out / 'gate.json'}, shipped file: {args.out / 'ship.toml'}", file=sys.stderr)
    return 0


def cmd_campaign_report(args: argparse.Namespace) -> int:
    from sitl.campaign.execute import SPEED_KEYS, read_records, write_summary
    from sitl.campaign.report import summary_table, write_plots
    from sitl.campaign.stats import summarize

    marker = args.dir / "campaign.json"
    if not marker.exists():
        print(f"sitl campaign report: {args.dir} is not a campaign directory (no campaign.json)", file=sys.stderr)
        return 2
    ident = json.loads(marker.read_text())
    records = read_records(args.dir / "runs.jsonl")
    old = json.loads((args.dir / "summary.json").read_text()) if (args.dir / "summary.json").exists() else {}
    speed = {k: old[k] for k in SPEED_KEYS if k in old}  # the speed of the last `run` into this directory
    summary = summarize(records, ident, speed)
    write_summary(args.dir, summary)
    if args.json:
        print(json.dumps(summary))
    else:
        print(summary_table(summary))
    if args.plot:
        for p in write_plots(records, args.dir / "figures"):
            print(f"wrote {p}", file=sys.stderr)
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
    p.add_argument("--ardupilot-version", choices=("4.6", "4.5"), default="4.6",
                   help="with --autopilot ardupilot: the ArduCopter version it reports (4.5: no HIGHRES_IMU)")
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

    p = sub.add_parser("linktable", help="the mission through sitl relay, clean and impaired, against the "
                                         "targets (realtime flights, about 25 s each)")
    p.add_argument("--seeds", type=int, default=4, help="seeds of the random-loss rows")
    p.add_argument("--out", type=Path, default=None, help="directory for the flights' files and linktable.json")
    p.add_argument("--only", default=None, help="fly the clean row and the rows whose name contains this text")
    p.set_defaults(func=cmd_linktable)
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

    p = sub.add_parser("campaign", help="Monte Carlo fault campaigns (firmware_params/campaigns/*.toml)")
    csub = p.add_subparsers(dest="campaign", required=True)
    p = csub.add_parser("run", help="fly every controller over the spec's sampled conditions, into DIR")
    p.add_argument("spec", type=Path, help="campaign spec TOML")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="results directory (runs.jsonl, summary.json); an existing one resumes")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    ex.add_argument("--dask", default=None, metavar="ADDRESS",
                    help="a Dask scheduler address, or 'local' for a LocalCluster (needs the campaign extra)")
    p.add_argument("--runs", type=int, default=None, help="sampled conditions (default: the spec's)")
    p.add_argument("--seed", type=int, default=None, help="campaign seed (default: the spec's)")
    p.add_argument("--path", choices=("torque", "rates"), default=None, help="default: the spec's")
    p.add_argument("--transport", choices=("inprocess", "mavlink"), default="inprocess",
                   help="mavlink: each run through sitl run --lockstep + companion run (slow; for a subset)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                   help="the per-rotor estimator the runs carry (default: the spec's, else box_ls_track)")
    _engine_arg(p)
    p.add_argument("--controllers", default=None, metavar="NAME,...",
                   help="fly only these of the spec's controllers (their gain files' names); the others can "
                        "be added later into the same directory")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(func=cmd_campaign_run)
    p = csub.add_parser("tune", help="grid-search a gain file's keys on a campaign (same search for every controller), "
                                     "or carry out a tuning plan (--plan)")
    p.add_argument("spec", type=Path, nargs="?", default=None,
                   help="campaign spec TOML (e.g. firmware_params/campaigns/nofault.toml); not with --plan")
    p.add_argument("--plan", type=Path, default=None, metavar="FILE",
                   help="a tuning plan (firmware_params/tuning/*.toml): its searches and gates in order, "
                        "each into OUT/<step>")
    p.add_argument("--only", default=None, metavar="TEXT", help="with --plan: only the steps whose name contains TEXT")
    p.add_argument("--gains", type=Path, default=None, help="the gain file to tune")
    p.add_argument("--grid", action="append", metavar="KEY=v1,v2,...",
                   help="a dotted key of the gain file and its values (repeat for a product grid); lists as [a;b;c]")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="a setting fixed in every candidate, not searched (the key may be new; repeatable)")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="candidates, campaign, tune.json, best.toml")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    p.add_argument("--runs", type=int, default=None, help="sampled conditions (default: the spec's)")
    p.add_argument("--seed", type=int, default=None, help="campaign seed (default: the spec's)")
    p.add_argument("--path", choices=("torque", "rates"), default=None, help="default: the spec's")
    _engine_arg(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign_tune)
    p = csub.add_parser("gate", help="the shipping rule: does a tuned file lose survival against the one it was "
                                     "searched from? (paired, 95 %% interval, a margin)")
    p.add_argument("specs", type=Path, nargs="+", help="gate campaign specs (e.g. rotor_faults.toml nofault.toml)")
    p.add_argument("--candidate", type=Path, required=True, help="the search's winner")
    p.add_argument("--incumbent", type=Path, required=True, help="the point it was searched from")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="one campaign per spec, gate.json, ship.toml")
    p.add_argument("--runs", type=int, default=2000, help="sampled conditions per campaign (default 2000)")
    p.add_argument("--seed", type=int, default=41, help="campaign seed (default 41, not a shipped figure's)")
    p.add_argument("--path", choices=("torque", "rates"), required=True)
    p.add_argument("--margin", type=float, default=None,
                   help="survival the candidate may lose at the 95 %% interval's lower end (default 0.005: "
                        "half the loss a 0.99 target allows)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    _engine_arg(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign_gate)
    p = csub.add_parser("report", help="the table (and figures) of a campaign directory")
    p.add_argument("dir", type=Path)
    p.add_argument("--plot", action="store_true", help="write figures into DIR/figures (needs the plot extra)")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.set_defaults(func=cmd_campaign_report)

    p = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    _vehicle_arg(p)
    p.add_argument("--realtime", action="store_true", help="fly on the wall clock (sitl run --realtime), not lockstep")
    p.add_argument("--speed", type=float, default=1.0, help="with --realtime: wall-clock speed-up")
    p.add_argument("--motor", type=int, choices=(1, 2, 3, 4), default=1, help="the faulted rotor (PX4 numbering)")
    p.add_argument("--effectiveness", type=float, default=0.7, help="what the faulted rotor keeps (0..1)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4",
                   help="the SITL's personality (ardupilot: ArduCopter in GUIDED_NOGPS, the rates path only)")
    p.set_defaults(func=cmd_demo)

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
    except RuntimeError as exc:
        print(f"sitl: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
