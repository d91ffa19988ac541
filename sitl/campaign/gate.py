"""``sitl campaign gate``: the shipping rule of a tuned gain file, as a command.

A search's winner (the candidate) replaces the point it was searched from (the incumbent) only if it
loses no survival that a campaign can see, on campaigns other than the one it was chosen on. The
rule is a paired non-inferiority test, fixed before the figures it decides were seen:

- both files fly the same sampled conditions of each gate campaign (``--runs`` runs, ``--seed``);
- over the runs feasible for both, ``b`` is the number the candidate alone lost and ``c`` the number
  the incumbent alone lost; the paired survival difference (candidate - incumbent) is
  ``(c - b) / n``;
- its 95 % interval is conditional on the ``d = b + c`` discordant runs: the Wilson interval of
  ``b / d`` mapped through ``(d / n) (1 - 2 p)``. With ``d = 0`` the difference is exactly 0;
- the candidate passes a campaign when the interval's lower end is at or above ``-margin``
  (default 0.005: half of the 1 % loss that the 0.99 survival target allows), and ships when it
  passes every gate campaign. McNemar's exact two-sided p (``binomtest(b, d)``) is reported beside it.

The earlier rule ("no survival loss at seed 41", one 300-run sample) decided on differences of one
run. On 2,000 runs an equal candidate with 5 runs lost by each alone has the interval +-0.0026, so the
rule passes an equal file and refuses one that loses half a percent more.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.control.gains import load_gains
from sitl.campaign.execute import CampaignOptions, read_records, run_campaign
from sitl.campaign.spec import CampaignSpec

DEFAULT_MARGIN = 0.005  # survival [fraction of runs] the candidate may lose at the interval's lower end


class GateError(ValueError):
    """A gate that cannot be decided (the same controller name twice, no feasible run)."""


def survival_difference(b: int, c: int, n: int) -> dict[str, Any]:
    """Paired survival difference candidate - incumbent over ``n`` runs, where ``b`` runs were lost by
    the candidate alone and ``c`` by the incumbent alone: the difference, its conditional 95 %
    interval and McNemar's exact two-sided p."""
    if n <= 0 or b < 0 or c < 0 or b + c > n:
        raise GateError(f"no paired difference from b={b}, c={c} of n={n} runs")
    d = b + c
    diff = (c - b) / n
    if d == 0:
        return {"difference": 0.0, "ci95": [0.0, 0.0], "mcnemar_p": 1.0}
    from scipy.stats import binomtest

    test = binomtest(b, d, 0.5)
    ci = test.proportion_ci(confidence_level=0.95, method="wilson")
    low = (d / n) * (1.0 - 2.0 * float(ci.high))
    high = (d / n) * (1.0 - 2.0 * float(ci.low))
    return {"difference": round(diff, 5), "ci95": [round(low, 5), round(high, 5)],
            "mcnemar_p": round(float(test.pvalue), 4)}


def paired_losses(records: list[dict[str, Any]], candidate: str, incumbent: str) -> dict[str, Any]:
    """Counts over the runs both flew and that are feasible: n, b (candidate alone lost), c (incumbent
    alone lost), and each one's losses."""
    by_run: dict[int, dict[str, dict[str, Any]]] = {}
    for r in records:
        by_run.setdefault(r["run"], {})[r["controller"]] = r
    n = b = c = lost_cand = lost_inc = 0
    for runs in by_run.values():
        rc, ri = runs.get(candidate), runs.get(incumbent)
        if rc is None or ri is None or "error" in rc or "error" in ri:
            continue
        if not (rc.get("feasible", True) and ri.get("feasible", True)):
            continue
        n += 1
        sc, si = bool(rc.get("survived")), bool(ri.get("survived"))
        lost_cand += not sc
        lost_inc += not si
        b += si and not sc
        c += sc and not si
    return {"runs": n, "candidate_lost": lost_cand, "incumbent_lost": lost_inc,
            "candidate_alone_lost": b, "incumbent_alone_lost": c}


def decide(counts: dict[str, Any], margin: float) -> dict[str, Any]:
    """One campaign's verdict from ``paired_losses``' counts."""
    if counts["runs"] == 0:
        raise GateError("no run feasible for both files")
    diff = survival_difference(counts["candidate_alone_lost"], counts["incumbent_alone_lost"], counts["runs"])
    return {**counts, **diff, "passes": diff["ci95"][0] >= -margin}


def gate(specs: Sequence[CampaignSpec], candidate: Path, incumbent: Path, out: Path,
         opts: CampaignOptions, margin: float = DEFAULT_MARGIN) -> dict[str, Any]:
    """Fly both files over every spec (``out/<spec stem>``), decide, and write ``gate.json`` and
    ``ship.toml`` (the candidate's file if it passes every campaign, else the incumbent's)."""
    names = (load_gains(candidate).name, load_gains(incumbent).name)
    if names[0] == names[1]:
        if candidate.read_bytes() != incumbent.read_bytes():
            raise GateError(f"{candidate} and {incumbent} both name their controller {names[0]!r}: "
                            "the records could not tell them apart")
        return _write(out, candidate, {"candidate": str(candidate), "incumbent": str(incumbent), "path": opts.path,
                                       "runs": 0, "seed": opts.seed, "margin": margin, "campaigns": {},
                                       "ships": "candidate", "note": "the search's winner is its starting point"})
    campaigns = {}
    for spec in specs:
        files = (candidate, incumbent)
        flown = (dataclasses.replace(spec, controllers_rates=files) if opts.path == "rates"
                 else dataclasses.replace(spec, controllers=files))
        stem = Path(spec.source).stem
        run_campaign(flown, out / stem, opts)
        records = read_records(out / stem / "runs.jsonl")
        campaigns[stem] = decide(paired_losses(records, *names), margin)
    ships = all(v["passes"] for v in campaigns.values())
    result = {"candidate": str(candidate), "incumbent": str(incumbent), "path": opts.path, "runs": opts.runs,
              "seed": opts.seed, "margin": margin, "campaigns": campaigns,
              "ships": "candidate" if ships else "incumbent"}
    return _write(out, candidate if ships else incumbent, result)


def _write(out: Path, shipped: Path, result: dict[str, Any]) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    (out / "gate.json").write_text(json.dumps(result, indent=1) + "\n")
    shutil.copyfile(shipped, out / "ship.toml")
    return result


def gate_table(result: dict[str, Any]) -> str:
    lines = [f"candidate {result['candidate']}", f"incumbent {result['incumbent']}",
             f"{'campaign':14s} {'runs':>5s} {'lost c/i':>9s} {'alone c/i':>9s}  difference [95 %]        "
             f"McNemar p  (margin {result['margin']})"]
    for stem, v in result["campaigns"].items():
        lo, hi = v["ci95"]
        lines.append(f"{stem:14s} {v['runs']:5d} {v['candidate_lost']:>4d}/{v['incumbent_lost']:<4d} "
                     f"{v['candidate_alone_lost']:>4d}/{v['incumbent_alone_lost']:<4d}  "
                     f"{v['difference']:+.4f} [{lo:+.4f}, {hi:+.4f}]  {v['mcnemar_p']:.3f}  "
                     f"{'passes' if v['passes'] else 'FAILS'}")
    lines.append(f"ships: the {result['ships']}" + (f" ({result['note']})" if "note" in result else ""))
    return "\n".join(lines)
