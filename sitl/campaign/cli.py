"""``sitl campaign run|tune|gate|report``: the campaign commands' arguments and what each does (a shell:
arguments, files and printing; the work is in ``sitl.campaign``)."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion.estimation.factory import ESTIMATORS


def cmd_campaign_run(args: argparse.Namespace) -> int:
    from sitl.campaign.execute import CampaignError, CampaignOptions, run_campaign
    from sitl.campaign.report import summary_table
    from sitl.campaign.spec import load_spec

    spec = load_spec(args.spec)
    path = args.path or spec.path
    if args.gains:  # the given gain files instead of the spec's controllers of the path
        files = tuple(p.resolve() for p in args.gains)
        spec = (dataclasses.replace(spec, controllers_rates=files) if path == "rates"
                else dataclasses.replace(spec, controllers=files))
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    opts = CampaignOptions(runs=args.runs or spec.runs, seed=spec.seed if args.seed is None else args.seed,
                           path=path, transport=args.transport, workers=workers, dask=args.dask, quiet=args.quiet,
                           estimator=args.estimator, engine=args.engine,
                           controllers=tuple(args.controllers.split(",")) if args.controllers else None,
                           autopilot=args.autopilot, autopilot_version=args.autopilot_version,
                           sensing=args.sensing)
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


def _options(args: argparse.Namespace, runs: int | None, seed: int | None, path: str | None, spec: Any,
             use: str = "tuning") -> Any:
    from sitl.campaign.execute import CampaignOptions

    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    return CampaignOptions(runs=runs or spec.runs, seed=spec.default_seed(use) if seed is None else seed,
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
        opts = _options(args, step.runs, step.seed, step.path, specs[0], use="gate")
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
    seed = specs[0].default_seed("gate") if args.seed is None else args.seed
    opts = CampaignOptions(runs=args.runs, seed=seed, path=args.path, workers=workers, quiet=args.quiet,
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
    from sitl.campaign.export import write_csv, write_parquet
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
    if args.csv is not None:
        print(f"wrote {write_csv(records, args.csv)}", file=sys.stderr)
    if args.parquet is not None:
        print(f"wrote {write_parquet(records, args.parquet)}", file=sys.stderr)
    return 0


def _add_run(csub: Any, engine_arg: Callable[[argparse.ArgumentParser], None]) -> None:
    p = csub.add_parser("run", help="fly every controller over the spec's sampled conditions, into DIR")
    p.add_argument("spec", type=Path, help="campaign spec TOML")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="results directory (runs.jsonl, summary.json); an existing one resumes")
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    ex.add_argument("--dask", default=None, metavar="ADDRESS",
                    help="a Dask scheduler address, or 'local' for a LocalCluster (needs the campaign extra)")
    p.add_argument("--runs", type=int, default=None, help="sampled conditions (default: the spec's)")
    p.add_argument("--seed", type=int, default=None, help="campaign seed (default: the spec's first reporting seed)")
    p.add_argument("--path", choices=("torque", "rates"), default=None, help="default: the spec's")
    p.add_argument("--transport", choices=("inprocess", "mavlink"), default="inprocess",
                   help="mavlink: each run through sitl run --lockstep + companion run (slow; for a subset)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None,
                   help="the per-rotor estimator the runs carry (default: the spec's, else box_ls_track)")
    engine_arg(p)
    p.add_argument("--gains", type=Path, action="append", metavar="FILE",
                   help="fly these gain files instead of the spec's controllers of the path (repeatable; the "
                        "first is the one the paired figures compare, e.g. the FTC beside a search's candidates)")
    p.add_argument("--controllers", default=None, metavar="NAME,...",
                   help="fly only these of the spec's controllers (their gain files' names); the others can "
                        "be added later into the same directory")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default=None,
                   help="the rates path's core: PX4 in OFFBOARD or ArduCopter in GUIDED_NOGPS (default: the spec's "
                        "[campaign] autopilot, else px4; ardupilot: in process, scalar engine)")
    p.add_argument("--autopilot-version", default=None, metavar="VERSION",
                   help="its release, as sitl run --px4-version / --ardupilot-version (default: the spec's "
                        "[campaign] autopilot_version, else the newest: 1.16, 4.6)")
    p.add_argument("--sensing", default=None, metavar="NAME|FILE",
                   help="a sensing profile (firmware_params/sensing: ideal, mocap_lab, rtk_outdoor, gps_outdoor, or a "
                        "file): the companion reads the state estimator, the autopilot the IMU's gyro (rates path, in "
                        "process, scalar engine; default: the spec's [campaign] sensing, else ideal)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no table")
    p.set_defaults(func=cmd_campaign_run)


def _add_tune(csub: Any, engine_arg: Callable[[argparse.ArgumentParser], None]) -> None:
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
    p.add_argument("--seed", type=int, default=None,
                   help="campaign seed (default: the spec's first tuning seed; a reporting seed is refused)")
    p.add_argument("--path", choices=("torque", "rates"), default=None, help="default: the spec's")
    engine_arg(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign_tune)


def _add_gate(csub: Any, engine_arg: Callable[[argparse.ArgumentParser], None]) -> None:
    p = csub.add_parser("gate", help="the shipping rule: does a tuned file lose survival against the one it was "
                                     "searched from? (paired, 95 %% interval, a margin)")
    p.add_argument("specs", type=Path, nargs="+", help="gate campaign specs (e.g. rotor_faults.toml nofault.toml)")
    p.add_argument("--candidate", type=Path, required=True, help="the search's winner")
    p.add_argument("--incumbent", type=Path, required=True, help="the point it was searched from")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="one campaign per spec, gate.json, ship.toml")
    p.add_argument("--runs", type=int, default=2000, help="sampled conditions per campaign (default 2000)")
    p.add_argument("--seed", type=int, default=None,
                   help="campaign seed (default: the first spec's first gate seed; a reporting seed is refused)")
    p.add_argument("--path", choices=("torque", "rates"), required=True)
    p.add_argument("--margin", type=float, default=None,
                   help="survival the candidate may lose at the 95 %% interval's lower end (default 0.005: "
                        "half the loss a 0.99 target allows)")
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    engine_arg(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_campaign_gate)


def _add_report(csub: Any) -> None:
    p = csub.add_parser("report", help="the table (and figures) of a campaign directory")
    p.add_argument("dir", type=Path)
    p.add_argument("--plot", action="store_true", help="write figures into DIR/figures (needs the plot extra)")
    p.add_argument("--json", action="store_true", help="print summary.json")
    p.add_argument("--csv", type=Path, default=None, metavar="FILE",
                   help="one row per (run, controller), the sampled conditions as columns")
    p.add_argument("--parquet", type=Path, default=None, metavar="FILE",
                   help="the same table as Parquet (needs the parquet extra: pyarrow)")
    p.set_defaults(func=cmd_campaign_report)


def add_campaign_parser(sub: Any, engine_arg: Callable[[argparse.ArgumentParser], None]) -> None:
    """The ``campaign`` command and its four subcommands, on ``sitl``'s subparsers."""
    p = sub.add_parser("campaign", help="Monte Carlo fault campaigns (firmware_params/campaigns/*.toml)")
    csub = p.add_subparsers(dest="campaign", required=True)
    _add_run(csub, engine_arg)
    _add_tune(csub, engine_arg)
    _add_gate(csub, engine_arg)
    _add_report(csub)
