"""Campaign statistics: ``summary.json`` from the records of ``runs.jsonl`` (pure).

Definitions:
* survival rate: over the feasible runs a controller flew without an error, with ``lost`` (the runs
  it did not survive) and ``survival_ci95``, the Wilson score interval at 95 % (scipy's
  ``binomtest``): a 200-run campaign's 0.990 is 197 of 199 and could be anything from 0.964 to 0.997,
  so a target on it is read against the interval, not the rounded rate;
* RMSE / MAE percentiles: over the feasible runs it survived (a cut-short run's window is shorter);
  the heading error's RMSE (p50, p90) and maximum (p90) [deg] over the same runs;
  "MAE" is the maximum absolute error per axis, as in the tables;
* paired (the first controller against each other one): per axis, the win rate is the fraction of the
  feasible runs both survived in which the first has the lower RMSE; ``median_rmse_ratio`` is the
  median of first/other over the same runs; runs only one survived are wins for the survivor, counted
  apart (``won_by_surviving``); ``win_rate_ci95``: each win rate's 95 % Wilson interval;
* estimator (rotor fault model): over feasible runs. A faulted run has one faulted rotor (any kind but
  'none'); it is detected when an alarm comes after the onset, and on the right rotor when the first
  alarm after the onset names the faulted rotor (delay: that alarm's time minus the onset). A false
  alarm is any alarm in a run without a fault. ``rho_abs_error_p50``: the median |rho_hat - truth|
  of the faulted rotor 3 s after onset, over loss-of-effectiveness runs;
* the paper's targets (paper fault model, with controllers named ``pid`` and ``ntsm``):
  for each other controller, over the runs all three survived, the fraction in which its RMSE is
  below both baselines' on every axis (``best_on_every_axis``), in which its RMSE and its MAE
  reductions against the PID, 100 (1 - e / e_PID) %, reach the paper's for the run's case on every
  axis (``rmse_reductions_met``, ``mae_reductions_met``; docs/design/control.md 4.6, the scenario files'
  ``[paper] ftc``, carried in the campaign's identity), and all of these at once (``all_met``).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np


def _pct(values: list[float], q: float) -> float | None:
    return None if not values else round(float(np.percentile(values, q)), 6)


def _axes(rows: list[list[float]], q: float) -> list[float | None]:
    return [_pct([r[i] for r in rows if r[i] is not None], q) for i in range(3)]


def summarize(records: list[dict[str, Any]], ident: dict[str, Any], speed: dict[str, Any]) -> dict[str, Any]:
    """``ident``: what the directory holds (``execute.identity``); ``speed``: wall time and rates."""
    by_run: dict[int, dict[str, dict[str, Any]]] = defaultdict(dict)
    for r in records:
        by_run[r["run"]][r["controller"]] = r
    runs = sorted(by_run)
    feasible = [k for k in runs if any(r.get("feasible") for r in by_run[k].values())]
    names = controller_order(records)
    # the identity's estimator name moves aside: "estimator" holds its statistics (rotor fault model)
    kept = {k: v for k, v in ident.items() if k not in ("estimator", "paper_reductions_pct", "files")}
    out: dict[str, Any] = {**kept,
                           "estimator_name": ident.get("estimator"), "runs": len(runs),
                           "feasible_runs": len(feasible), "infeasible_runs": len(runs) - len(feasible)}
    out["controllers"] = {n: controller_stats([by_run[k][n] for k in feasible if n in by_run[k]]) for n in names}
    out["paired"] = {f"{names[0]}_vs_{b}": paired(by_run, feasible, names[0], b) for b in names[1:]}
    out["strongest_pid"] = strongest_baseline(records, names, out["controllers"], out["paired"])
    if ident["fault_model"] == "rotor":
        out["estimator"] = {n: estimator_stats([by_run[k][n] for k in feasible if n in by_run[k]]) for n in names}
    elif ident.get("paper_reductions_pct") and {"pid", "ntsm"} <= set(names):
        out["paper_targets"] = {n: paper_targets([by_run[k] for k in feasible], n, ident["paper_reductions_pct"])
                                for n in names if n not in ("pid", "ntsm")}
    est = {n: estimate_stats([by_run[k][n] for k in feasible if n in by_run[k]]) for n in names}
    if any(est.values()):
        out["state_estimate"] = {n: e for n, e in est.items() if e}
    out["errors"] = sum(1 for r in records if "error" in r)
    out.update(speed)
    return out


def estimate_stats(recs: list[dict[str, Any]]) -> dict[str, Any]:
    """With a sensing profile: the state estimate's RMS error over each flight, its median and p90
    (position [m], velocity [m/s], attitude [deg]); empty without one."""
    rows = [r["estimate_rms"] for r in recs if r.get("estimate_rms")]
    if not rows:
        return {}
    out: dict[str, Any] = {"flights": len(rows)}
    for key in ("position_m", "velocity_m_s", "attitude_deg"):
        xs = sorted(float(r[key]) for r in rows)
        out[f"{key}_p50"] = round(float(np.percentile(xs, 50)), 6)
        out[f"{key}_p90"] = round(float(np.percentile(xs, 90)), 6)
    return out


def controller_order(records: list[dict[str, Any]]) -> list[str]:
    """The controllers in the order the spec lists them (as they appear in the lowest runs)."""
    seen: list[str] = []
    for r in sorted(records, key=lambda r: r["run"]):
        if r["controller"] not in seen:
            seen.append(r["controller"])
    return seen


def controller_stats(recs: list[dict[str, Any]]) -> dict[str, Any]:
    flown = [r for r in recs if "error" not in r]
    alive = [r for r in flown if r["survived"]]
    rmse = [r["rmse_m"] for r in alive]
    mae = [r["mae_m"] for r in alive]
    heading = [r["heading_rmse_deg"] for r in alive if r.get("heading_rmse_deg") is not None]
    heading_max = [r["heading_max_deg"] for r in alive if r.get("heading_max_deg") is not None]
    return {"flown": len(flown), "errors": len(recs) - len(flown), "survived": len(alive),
            "lost": len(flown) - len(alive),
            "survival_rate": round(len(alive) / len(flown), 4) if flown else None,
            "survival_ci95": wilson_interval(len(alive), len(flown)),
            "rmse_m_p50": _axes(rmse, 50), "rmse_m_p90": _axes(rmse, 90), "rmse_m_p99": _axes(rmse, 99),
            "mae_m_p50": _axes(mae, 50), "mae_m_p90": _axes(mae, 90),
            "heading_rmse_deg_p50": _pct(heading, 50), "heading_rmse_deg_p90": _pct(heading, 90),
            "heading_max_deg_p90": _pct(heading_max, 90)}


def wilson_interval(successes: int, trials: int) -> list[float] | None:
    """The 95 % Wilson score interval [low, high] of a rate of ``successes`` in ``trials`` (None
    without trials)."""
    if trials <= 0:
        return None
    from scipy.stats import binomtest

    ci = binomtest(successes, trials).proportion_ci(confidence_level=0.95, method="wilson")
    return [round(float(ci.low), 4), round(float(ci.high), 4)]


def is_pid(records: list[dict[str, Any]], name: str) -> bool:
    """A PID baseline: its records' ``controller_kind`` (records from before it: the name's prefix)."""
    kinds = {r.get("controller_kind") for r in records if r["controller"] == name}
    return "pid" in kinds or (kinds <= {None} and name.startswith("pid"))


def strongest_baseline(records: list[dict[str, Any]], names: list[str], controllers: dict[str, Any],
                       pairs: dict[str, Any]) -> dict[str, Any] | None:
    """The strongest PID baseline on each figure against the first controller: per axis the PID with
    the lowest median RMSE over its survived runs, with the first controller's paired win rate, its
    interval and the median RMSE ratio against it; and the PID that survives most."""
    pids = [n for n in names[1:] if is_pid(records, n)]
    if not pids:
        return None
    axes: list[dict[str, Any] | None] = []
    for i in range(3):
        rmse = {n: controllers[n]["rmse_m_p50"][i] for n in pids if controllers[n]["rmse_m_p50"][i] is not None}
        if not rmse:
            axes.append(None)
            continue
        best = min(rmse, key=lambda n: rmse[n])
        p = pairs[f"{names[0]}_vs_{best}"]
        axes.append({"baseline": best, "baseline_rmse_m_p50": rmse[best], "win_rate": p["win_rate"][i],
                     "win_rate_ci95": p["win_rate_ci95"][i], "median_rmse_ratio": p["median_rmse_ratio"][i]})
    survival = max(pids, key=lambda n: (controllers[n]["survival_rate"] if controllers[n]["survival_rate"] is not None
                                        else -1.0))
    return {"per_axis": axes, "best_survival": survival}


def paired(by_run: dict[int, dict[str, dict[str, Any]]], feasible: list[int], a: str, b: str) -> dict[str, Any]:
    both = []
    only = {a: 0, b: 0}
    for k in feasible:
        ra, rb = by_run[k].get(a), by_run[k].get(b)
        if ra is None or rb is None or "error" in ra or "error" in rb:
            continue
        if ra["survived"] and rb["survived"]:
            both.append((ra["rmse_m"], rb["rmse_m"]))
        elif ra["survived"] or rb["survived"]:
            only[a if ra["survived"] else b] += 1
    wins = [sum(1 for x, y in both if x[i] < y[i]) for i in range(3)]
    win = [round(w / len(both), 4) if both else None for w in wins]
    ratio = [_pct([x[i] / y[i] for x, y in both if y[i]], 50) for i in range(3)]
    return {"both_survived": len(both), "win_rate": win, "win_rate_ci95": [wilson_interval(w, len(both)) for w in wins],
            "median_rmse_ratio": ratio, "won_by_surviving": only}


def _faulted(r: dict[str, Any]) -> bool:
    c = r["conditions"]
    return c.get("fault.kind", "scenario") not in ("none", "scenario") and r.get("fault_onset_s") is not None


def estimator_stats(recs: list[dict[str, Any]]) -> dict[str, Any]:
    recs = [r for r in recs if "error" not in r]
    faulted = [r for r in recs if _faulted(r)]
    clean = [r for r in recs if r["conditions"].get("fault.kind", "scenario") == "none"]
    detected = right = 0
    delays: list[float] = []
    rho_err: list[float] = []
    for r in faulted:
        onset = r["fault_onset_s"]
        after = [a for a in r["alarms"] if a["t_s"] >= onset]
        detected += bool(after)
        if after and after[0]["rotor"] == r["conditions"].get("fault.rotor", 1):
            right += 1
            delays.append(after[0]["t_s"] - onset)
        c = r["conditions"]
        if c.get("fault.kind") == "loe" and r.get("rho_hat_after_onset") is not None:
            rho_err.append(abs(r["rho_hat_after_onset"] - float(c.get("fault.effectiveness", 0.7))))
    n = len(faulted)
    return {"faulted_runs": n, "detection_rate": round(detected / n, 4) if n else None,
            "right_rotor_rate": round(right / n, 4) if n else None,
            "detection_delay_s_p50": _pct(delays, 50), "detection_delay_s_p90": _pct(delays, 90),
            "no_fault_runs": len(clean),
            "false_alarm_rate": round(sum(1 for r in clean if r["alarms"]) / len(clean), 4) if clean else None,
            "early_alarm_runs": sum(1 for r in faulted if any(a["t_s"] < r["fault_onset_s"] for a in r["alarms"])),
            "rho_abs_error_p50": _pct(rho_err, 50)}


def paper_targets(runs: list[dict[str, dict[str, Any]]], name: str,
                  paper_pct: dict[str, dict[str, list[float]]]) -> dict[str, Any]:
    """The paper_cases target for controller ``name`` (module docstring): ``runs`` holds each
    feasible run's records by controller; ``paper_pct``: the paper's FTC reductions per scenario
    ({"case1": {"rmse": [x, y, z], "mae": [...]}}, from the scenario files' ``[paper]`` tables); runs
    of a scenario without them count for ``best_on_every_axis`` only."""
    best = rmse_ok = mae_ok = every = n = 0
    for d in runs:
        c, pid, ntsm = d.get(name), d.get("pid"), d.get("ntsm")
        if not (c and pid and ntsm and c["survived"] and pid["survived"] and ntsm["survived"]):
            continue
        n += 1
        b = all(c["rmse_m"][i] < min(pid["rmse_m"][i], ntsm["rmse_m"][i]) for i in range(3))
        paper = paper_pct.get(c["conditions"].get("scenario", ""))
        r = m = False
        if paper is not None:
            r = all(100.0 * (1.0 - c["rmse_m"][i] / pid["rmse_m"][i]) >= paper["rmse"][i] for i in range(3))
            m = all(100.0 * (1.0 - c["mae_m"][i] / pid["mae_m"][i]) >= paper["mae"][i] for i in range(3))
        best, rmse_ok, mae_ok, every = best + b, rmse_ok + r, mae_ok + m, every + (b and r and m)
    rate = (lambda k: round(k / n, 6)) if n else (lambda k: None)
    return {"runs": n, "best_on_every_axis": rate(best), "rmse_reductions_met": rate(rmse_ok),
            "mae_reductions_met": rate(mae_ok), "all_met": rate(every)}
