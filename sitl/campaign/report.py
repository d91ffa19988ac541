"""``sitl campaign report``: the summary as a table, and figures (matplotlib, the ``plot`` extra).

Figures: RMSE CDFs per axis and controller; survival and RMSE against the fault's magnitude (remaining
effectiveness); the estimator's detection delays; a map of the worst runs over two sampled conditions.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def _mm(v: list[float | None] | None) -> str:
    if not v:
        return "-"
    return "/".join("-" if x is None else f"{x * 1000:.1f}" for x in v)


def _rate(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _survival(c: dict[str, Any]) -> str:
    """'survived/flown rate [95 % interval]': the count first, so that 197/199 never reads as 0.990 (the
    interval to 4 places: 7372/7372 is [0.9995, 1.0000], not [1.000, 1.000])."""
    if c.get("survival_rate") is None:
        return "-"
    text = f"{c['survived']}/{c['flown']} {c['survival_rate']:.4f}"
    ci = c.get("survival_ci95")
    return text if not ci else f"{text} [{ci[0]:.4f}, {ci[1]:.4f}]"


def _heading(c: dict[str, Any]) -> str:
    vals = (c.get("heading_rmse_deg_p50"), c.get("heading_rmse_deg_p90"), c.get("heading_max_deg_p90"))
    return "-" if vals[0] is None else "{:.1f}/{:.1f}, {:.1f}".format(*vals)


def _seed_line(s: dict[str, Any]) -> str:
    """The seed and its use in the spec's register; a figure off a reporting seed says so."""
    use = s.get("seed_use", "unregistered")
    if "seed" not in s:
        return "seed: not recorded"
    if use == "reporting":
        return f"seed {s['seed']}: a reporting seed of the spec (no tuning or gate choice has flown it)"
    return (f"seed {s['seed']}: a {use} seed of the spec, NOT a reporting seed: these figures were seen by "
            "choices (or by no register) and are not the figures to report")


def summary_table(s: dict[str, Any]) -> str:
    w = max([12, *(len(n) for n in s["controllers"])])
    over = f", {s['autopilot']}" if s.get("autopilot") and s.get("path") == "rates" else ""
    if s.get("sensing", "ideal") != "ideal":
        over += f", sensing {Path(str(s['sensing'])).stem}"
    lines = [f"campaign {s['campaign']} ({s['fault_model']} fault model, {s['path']} path{over}, {s['transport']}): "
             f"{s['runs']} runs, {s['feasible_runs']} feasible ({s['infeasible_runs']} that no controller can fly "
             f"are left out), {s['errors']} errors",
             _seed_line(s),
             "RMSE and max |e| (the tables' MAE: maximum absolute error) over the feasible runs survived, x/y/z mm:",
             "survival: runs survived / feasible runs flown, the rate and its 95 % Wilson interval",
             f"{'controller':<{w}} {'survival':<34} {'RMSE p50':<17} {'RMSE p90':<17} {'RMSE p99':<17} "
             f"{'max|e| p90':<17} {'heading RMSE p50/p90, max p90 [deg]'}"]
    for name, c in s["controllers"].items():
        lines.append(f"{name:<{w}} {_survival(c):<34} {_mm(c['rmse_m_p50']):<17} {_mm(c['rmse_m_p90']):<17} "
                     f"{_mm(c['rmse_m_p99']):<17} {_mm(c['mae_m_p90']):<17} {_heading(c)}")
    for key, p in s["paired"].items():
        win = "/".join(_rate(x) for x in p["win_rate"])
        ratio = "/".join(_rate(x) for x in p["median_rmse_ratio"])
        cis = p.get("win_rate_ci95") or []
        ci = " (95 %: " + ", ".join(f"{c[0]:.2f}-{c[1]:.2f}" for c in cis) + ")" if cis and None not in cis else ""
        lines.append(f"paired {key}: win rate x/y/z {win}{ci}, median RMSE ratio {ratio} over {p['both_survived']} "
                     f"runs both survived; won by surviving: {p['won_by_surviving']}")
    sp = s.get("strongest_pid")
    if sp:
        first = next(iter(s["controllers"]))
        parts = []
        for axis, a in zip("xyz", sp["per_axis"], strict=True):
            if a is None:
                parts.append(f"{axis} -")
                continue
            ci = a["win_rate_ci95"]
            ci_s = f" [{ci[0]:.2f}, {ci[1]:.2f}]" if ci and None not in ci else ""
            ratio = _rate(a["median_rmse_ratio"])
            parts.append(f"{axis} {a['baseline']} (win {_rate(a['win_rate'])}{ci_s}, ratio {ratio})")
        lines.append(f"{first} against the strongest PID per axis (lowest RMSE p50): " + "; ".join(parts)
                     + f"; the PID surviving most: {sp['best_survival']}")
    for name, e in (s.get("estimator") or {}).items():
        lines.append(f"estimator ({name}'s flights): {e['faulted_runs']} faulted runs, detected "
                     f"{_rate(e['detection_rate'])}, right rotor {_rate(e['right_rotor_rate'])}, delay p50/p90 "
                     f"{_rate(e['detection_delay_s_p50'])}/{_rate(e['detection_delay_s_p90'])} s, "
                     f"|rho error| p50 {_rate(e['rho_abs_error_p50'])}; false alarms "
                     f"{_rate(e['false_alarm_rate'])} of {e['no_fault_runs']} no-fault runs, "
                     f"{e['early_alarm_runs']} runs alarmed before the onset")
    for name, e in (s.get("state_estimate") or {}).items():
        lines.append(f"state estimate ({name}'s flights, {e['flights']}): RMS error p50/p90 position "
                     f"{e['position_m_p50'] * 1000:.1f}/{e['position_m_p90'] * 1000:.1f} mm, velocity "
                     f"{e['velocity_m_s_p50'] * 1000:.0f}/{e['velocity_m_s_p90'] * 1000:.0f} mm/s, attitude "
                     f"{e['attitude_deg_p50']:.2f}/{e['attitude_deg_p90']:.2f} deg")
    for name, t in (s.get("paper_targets") or {}).items():
        lines.append(f"paper's targets ({name}, {t['runs']} runs all three survived): best on every axis "
                     f"{_rate(t['best_on_every_axis'])}, RMSE reductions met {_rate(t['rmse_reductions_met'])}, "
                     f"MAE reductions met {_rate(t['mae_reductions_met'])}, all {_rate(t['all_met'])}")
    if s.get("runs_per_s"):
        lines.append(f"speed: {s['runs_flown']} runs in {s['wall_s']:.1f} s ({s['executor']}, {s['workers']} workers): "
                     f"{s['runs_per_s']:.2f} runs/s, {s['vehicle_steps_per_s']} vehicle-steps/s")
    return "\n".join(lines)


def write_plots(records: list[dict[str, Any]], directory: Path) -> list[Path]:
    from sitl.campaign.stats import controller_order
    from sitl.harness.report import pyplot

    plt = pyplot()
    directory.mkdir(parents=True, exist_ok=True)
    feas = [r for r in records if r.get("feasible") and "error" not in r]
    names = controller_order(feas)
    paths = [_cdf(plt, feas, names, directory), _magnitude(plt, feas, names, directory),
             _delays(plt, feas, names, directory), _worst(plt, feas, names, directory),
             _frontier(plt, feas, names, directory)]
    return [p for p in paths if p is not None]


def _frontier(plt: Any, feas: list[dict[str, Any]], names: list[str], d: Path) -> Path | None:
    """Survival (with its 95 % Wilson interval) against the median RMSE norm of the runs survived,
    one point per controller: a tuning search's candidates flown beside the FTC draw the baselines'
    accuracy/survival frontier with the FTC on it. The first controller is drawn apart."""
    from sitl.campaign.stats import wilson_interval
    from sitl.campaign.tune import score

    pts = []
    for n in names:
        sc = score(feas, n)  # the search's objective: survival, then the median RMSE norm
        ci = wilson_interval(round(sc["survival"] * sc["runs"]), sc["runs"])
        if ci is None or sc["rmse_norm_p50_m"] is None:
            continue
        pts.append((n, 1000 * sc["rmse_norm_p50_m"], sc["survival"], ci[0], ci[1]))
    if len(pts) < 2:
        return None
    fig, ax = plt.subplots(figsize=(7, 5))
    for i, (n, x, y, lo, hi) in enumerate(pts):
        first = i == 0
        ax.errorbar([x], [y], yerr=[[y - lo], [hi - y]], fmt="o" if first else ".", ms=9 if first else 6,
                    color="C3" if first else "C0", capsize=2, zorder=3 if first else 2)
        if first or len(pts) <= 12:
            ax.annotate(n, (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax.set_xlabel("median RMSE norm of the runs survived [mm]")
    ax.set_ylabel("survival over the feasible runs (95 % interval)")
    ax.set_title(f"accuracy against survival ({pts[0][0]} in red)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = d / "frontier.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _cdf(plt: Any, feas: list[dict[str, Any]], names: list[str], d: Path) -> Path:
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for i, ax in enumerate(axes):
        for n in names:
            v = np.sort([1000 * r["rmse_m"][i] for r in feas if r["controller"] == n and r["survived"]])
            if len(v):
                ax.step(v, np.arange(1, len(v) + 1) / len(v), where="post", label=n)
        ax.set_xscale("log")
        # a log axis spanning less than a decade labels its minor ticks too, and they overlap
        ax.xaxis.set_minor_formatter(plt.NullFormatter())
        ax.set_xlabel(f"RMSE {'xyz'[i]} [mm]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("fraction of runs survived")
    axes[0].legend(fontsize=8)
    fig.suptitle("RMSE CDF per axis (feasible runs survived)")
    fig.tight_layout()
    return _save(plt, fig, d / "rmse_cdf.png")


def _magnitude(plt: Any, feas: list[dict[str, Any]], names: list[str], d: Path) -> Path | None:
    import numpy as np

    rows = [r for r in feas if "fault.effectiveness" in r["conditions"]
            and r["conditions"].get("fault.kind") in ("loe", "intermittent")]
    if not rows:
        return None
    bins = np.linspace(min(r["conditions"]["fault.effectiveness"] for r in rows),
                       max(r["conditions"]["fault.effectiveness"] for r in rows) + 1e-9, 7)
    mid = 0.5 * (bins[1:] + bins[:-1])
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for n in names:
        mine = [r for r in rows if r["controller"] == n]
        idx = np.digitize([r["conditions"]["fault.effectiveness"] for r in mine], bins) - 1
        surv = [np.mean([m["survived"] for m, j in zip(mine, idx, strict=True) if j == k]) if any(idx == k)
                else np.nan for k in range(len(mid))]
        a.plot(mid, surv, "o-", label=n)
        b.scatter([r["conditions"]["fault.effectiveness"] for r in mine if r["survived"]],
                  [1000 * float(np.linalg.norm(r["rmse_m"])) for r in mine if r["survived"]], s=8, label=n)
    a.set_xlabel("remaining effectiveness of the faulted rotor")
    a.set_ylabel("survival rate")
    b.set_xlabel("remaining effectiveness of the faulted rotor")
    b.set_ylabel("|RMSE| [mm]")
    b.set_yscale("log")
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(plt, fig, d / "fault_magnitude.png")


def _delays(plt: Any, feas: list[dict[str, Any]], names: list[str], d: Path) -> Path | None:
    data = {}
    for n in names:
        v = []
        for r in feas:
            if r["controller"] != n or r.get("fault_onset_s") is None or r["conditions"].get("fault.kind") == "none":
                continue
            after = [a for a in r["alarms"] if a["t_s"] >= r["fault_onset_s"]]
            if after and after[0]["rotor"] == r["conditions"].get("fault.rotor"):
                v.append(after[0]["t_s"] - r["fault_onset_s"])
        if v:
            data[n] = v
    if not data:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.hist(list(data.values()), bins=20, label=list(data), alpha=0.8)
    ax.set_xlabel("detection delay (first alarm on the right rotor - onset) [s]")
    ax.set_ylabel("runs")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(plt, fig, d / "detection_delay.png")


def _worst(plt: Any, feas: list[dict[str, Any]], names: list[str], d: Path) -> Path | None:
    """The first controller's runs over the two sampled numbers that go most with losing the run (or,
    without a loss, with its RMSE); lost runs as crosses, the worst survivors numbered."""
    import numpy as np

    mine = [r for r in feas if r["controller"] == names[0]]
    keys = [k for k, v in mine[0]["conditions"].items() if isinstance(v, float)] if mine else []
    keys = [k for k in keys if float(np.ptp([r["conditions"][k] for r in mine])) > 0.0]
    if len(keys) < 2:
        return None
    lost = np.array([0.0 if r["survived"] else 1.0 for r in mine])
    score = lost if lost.any() and not lost.all() else np.array(
        [float(np.linalg.norm(r["rmse_m"])) if r["survived"] else 0.0 for r in mine])

    def relevance(k: str) -> float:
        x = np.array([r["conditions"][k] for r in mine])
        c = np.corrcoef(x, score)[0, 1] if np.std(score) > 0 else 0.0
        return 0.0 if not np.isfinite(c) else abs(float(c))

    spread = sorted(keys, key=relevance, reverse=True)
    kx, ky = spread[0], spread[1]
    fig, ax = plt.subplots(figsize=(7, 5))
    ok = [r for r in mine if r["survived"]]
    sc = ax.scatter([r["conditions"][kx] for r in ok], [r["conditions"][ky] for r in ok],
                    c=[1000 * float(np.linalg.norm(r["rmse_m"])) for r in ok], cmap="viridis", s=14)
    gone = [r for r in mine if not r["survived"]]
    ax.scatter([r["conditions"][kx] for r in gone], [r["conditions"][ky] for r in gone], marker="x", c="r",
               label="lost")
    for r in sorted(ok, key=lambda r: -float(np.linalg.norm(r["rmse_m"])))[:8]:
        ax.annotate(str(r["run"]), (r["conditions"][kx], r["conditions"][ky]), fontsize=7)
    fig.colorbar(sc, label=f"{names[0]} |RMSE| [mm]")
    ax.set_xlabel(kx)
    ax.set_ylabel(ky)
    ax.set_title(f"{names[0]}: lost runs (x) and the worst survivors, numbered")
    if gone:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(plt, fig, d / "worst_runs.png")


def _save(plt: Any, fig: Any, p: Path) -> Path:
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
