"""Run a small rotor-fault campaign on the rates path, print its table, and plot it.

    .venv/bin/python examples/campaign_and_plot.py [--runs 100] [--out out/example_campaign]

The same as `sitl campaign run firmware_params/campaigns/rotor_faults.toml --path rates --runs 100`
followed by `sitl campaign report DIR --plot`; the directory resumes if interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from companion.vehicle import FIRMWARE_PARAMS
from sitl.campaign.execute import CampaignOptions, read_records, run_campaign
from sitl.campaign.report import summary_table, write_plots
from sitl.campaign.spec import load_spec


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--out", type=Path, default=Path("out/example_campaign"))
    ap.add_argument("--quick", action="store_true", help="10 runs of two controllers")
    args = ap.parse_args()
    spec = load_spec(FIRMWARE_PARAMS / "campaigns" / "rotor_faults.toml")
    runs = 10 if args.quick else args.runs
    controllers = ("ftc_rates_tuned", "pid_rates_tuned") if args.quick else None
    opts = CampaignOptions(runs=runs, seed=spec.seed, path="rates", workers=min(2, os.cpu_count() or 1),
                           quiet=True, controllers=controllers)
    summary = run_campaign(spec, args.out, opts)
    print(summary_table(summary))
    try:
        figures = write_plots(read_records(args.out / "runs.jsonl"), args.out / "figures")
    except ImportError:
        print("(figures need the plot extra: pip install '.[plot]')")
        return 0
    for f in figures:
        print(f"wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
