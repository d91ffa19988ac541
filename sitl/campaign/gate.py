"""``sitl campaign gate``: the shipping rule of a tuned gain file, as a command.

A search's winner (the candidate) replaces the point it was searched from (the incumbent) only if it
loses no survival that a campaign can see, on campaigns other than the one it was chosen on. The
rule is a paired non-inferiority test, fixed before the figures it decides were seen:

- both files fly the same sampled conditions of each gate campaign (``--runs`` runs, ``--seed``);
- over the runs feasible for both, ``b`` is the number the candidate alone lost and ``c`` the number
  the incumbent alone lost; the paired survival difference (candidate - incumbent) is
  ``(c - b) / n``;
- its 95 % interval is Tango's score interval for a difference of paired proportions (T. Tango,
  "Equivalence test and confidence interval for the difference in proportions for the
  paired-sample design", Statistics in Medicine 17 (1998) 891-908; recommended among eleven methods
  by R. G. Newcombe, Statistics in Medicine 17 (1998) 2635-2650): every difference whose score
  statistic, with the nuisance cell at its restricted maximum-likelihood value, stays within
  +-1.96. It is unconditional: the concordant runs count, so (0, 0, n) gives a non-degenerate
  interval (+-3.84 / (n + 3.84)) and (9, 0, 2000) one that reaches below -0.005;
- the candidate passes a campaign when the interval's lower end is at or above ``-margin``
  (default 0.005: half of the 1 % loss that the 0.99 survival target allows), and ships when it
  passes every gate campaign. McNemar's exact two-sided p (``binomtest(b, d)``) is reported beside it.

The rule is stated in docs/guide/tuning.md and was fixed there before it was flown. An earlier
interval conditioned on the discordant runs (the Wilson interval of ``b / d`` mapped through
``(d / n) (1 - 2 p)``): it passed (9, 0, 2000) although McNemar's p is 0.004, and gave [0, 0]
without a discordant run.
"""

from __future__ import annotations

import dataclasses
import json
import math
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


Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def tango_score(b_t: int, c_t: int, n: int, delta: float) -> float:
    """Tango's score statistic for the paired difference ``delta = (b_t - c_t) / n`` hypothesised,
    ``b_t`` the runs only the first file survived, ``c_t`` those only the second survived (Tango 1998,
    Eq. 3, with the restricted maximum-likelihood estimate of the second discordant cell)."""
    a_coef = 2.0 * n
    b_coef = -b_t - c_t + (2.0 * n - b_t + c_t) * delta
    c_coef = -c_t * delta * (1.0 - delta)
    q21 = (math.sqrt(max(b_coef * b_coef - 4.0 * a_coef * c_coef, 0.0)) - b_coef) / (2.0 * a_coef)
    var = n * (2.0 * q21 + delta * (1.0 - delta))
    num = b_t - c_t - n * delta
    if var <= 0.0:
        return 0.0 if num == 0.0 else math.copysign(math.inf, num)
    return num / math.sqrt(var)


def tango_interval(b_t: int, c_t: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The score interval: the differences whose |score| <= z (the score falls as delta grows)."""
    from scipy.optimize import brentq

    point = (b_t - c_t) / n
    eps = 1e-12
    lo = -1.0 + eps if tango_score(b_t, c_t, n, -1.0 + eps) <= z else brentq(
        lambda d: tango_score(b_t, c_t, n, d) - z, -1.0 + eps, point, xtol=1e-12)
    hi = 1.0 - eps if tango_score(b_t, c_t, n, 1.0 - eps) >= -z else brentq(
        lambda d: tango_score(b_t, c_t, n, d) + z, point, 1.0 - eps, xtol=1e-12)
    return lo, hi


def survival_difference(b: int, c: int, n: int) -> dict[str, Any]:
    """Paired survival difference candidate - incumbent over ``n`` runs, where ``b`` runs were lost by
    the candidate alone and ``c`` by the incumbent alone: the difference, Tango's 95 % score interval
    and McNemar's exact two-sided p."""
    if n <= 0 or b < 0 or c < 0 or b + c > n:
        raise GateError(f"no paired difference from b={b}, c={c} of n={n} runs")
    d = b + c
    # the candidate survived alone in c runs and the incumbent alone in b
    low, high = tango_interval(c, b, n)
    if d == 0:
        p = 1.0
    else:
        from scipy.stats import binomtest

        p = float(binomtest(b, d, 0.5).pvalue)
    return {"difference": round((c - b) / n, 5), "ci95": [round(low, 5), round(high, 5)],
            "mcnemar_p": round(p, 4)}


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
    for spec in specs:
        try:
            spec.refuse_reporting_seed(opts.seed, "sitl campaign gate")
        except ValueError as exc:
            raise GateError(str(exc)) from None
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
