"""Tables, JSON, CSV and figures of a paper comparison (``sitl experiment paper``)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from sitl.harness.experiment import RunResult, reductions
from sitl.scenario import Scenario

AXES = ("x", "y", "z")


def comparison_json(case: int | None, scenario: Scenario, fault_model: str,
                    results: dict[str, RunResult], baseline: str = "pid") -> dict[str, Any]:
    out: dict[str, Any] = {
        "case": case,
        "scenario": scenario.name,
        "duration_s": scenario.duration_s,
        "fault_onset_s": scenario.metrics_from_s,
        "fault_model": fault_model,
        "dt_s": scenario.dt_s,
        "controllers": {n: dict(r.summary(), gains=r.controller) for n, r in results.items()},
        "reduction_vs_pid_pct": reductions(results) if "pid" in results else {},
        "paper_reduction_vs_pid_pct": scenario.paper_reduction_vs_pid_pct,
    }
    if baseline != "pid":
        out["baseline"] = baseline
        out["reduction_vs_baseline_pct"] = reductions(results, baseline)
    return _finite(out)


def _finite(x: Any) -> Any:
    """JSON has no NaN: a metric that does not exist (diverged run) is null."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    return x


def _mm(v: list[float]) -> str:
    return "/".join("  -  " if not math.isfinite(a) else f"{a * 1000:5.1f}" for a in v)


def _pct(v: list[float] | None) -> str:
    if not v:
        return "        -        "
    return "/".join("  -  " if (a is None or not math.isfinite(a)) else f"{a:5.1f}" for a in v)


def comparison_table(case: int | None, scenario: Scenario, fault_model: str,
                     results: dict[str, RunResult], baseline: str = "pid") -> str:
    red = reductions(results, baseline) if baseline in results else {}
    vs = "PID" if baseline == "pid" else baseline
    paper = scenario.paper_reduction_vs_pid_pct
    title = f"Case {case}" if case is not None else scenario.name
    lines = [
        f"{title}: {scenario.description} ({scenario.duration_s:g} s, metrics from "
        f"t = {scenario.metrics_from_s:g} s, fault model '{fault_model}')",
        f"{'controller':<11} {'RMSE x/y/z [mm]':<19} {'MAE=max|e| [mm]':<19} "
        f"{'RMSE red. vs ' + vs + ' [%]':<21} {'MAE red. [%]':<19} {'paper RMSE red. [%]':<19}",
    ]
    for name, r in results.items():
        kind = "ftc" if name.startswith("ftc") else name
        rr = red.get(name, {})
        note = f"  DIVERGED at t = {r.diverged_at_s:.3f} s" if r.diverged else ""
        lines.append(
            f"{name:<11} {_mm(r.rmse_m):<19} {_mm(r.mae_m):<19} {_pct(rr.get('rmse')):<21} "
            f"{_pct(rr.get('mae')):<19} {_pct(paper.get(kind, {}).get('rmse')):<19}{note}"
        )
    for name, r in results.items():
        if r.final_rho_hat:
            lines.append(f"{name} final estimates: rho_hat = [{', '.join(f'{x:.3f}' for x in r.final_rho_hat)}], "
                         f"u_b_hat = [{', '.join(f'{x:.3f}' for x in r.final_b_hat)}]")
    return "\n".join(lines)


def write_csv(results: dict[str, RunResult], directory: Path, prefix: str) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, r in results.items():
        if not r.series:
            continue
        p = directory / f"{prefix}_{name}.csv"
        keys = list(r.series)
        with p.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(keys)
            for row in zip(*(r.series[k] for k in keys), strict=True):
                w.writerow([f"{v:.9g}" for v in row])
        paths.append(p)
    return paths


def pyplot() -> Any:
    """matplotlib's pyplot on the file backend, or a clear error naming the extra to install."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise RuntimeError("figures need matplotlib: pip install -e '.[plot]'") from None
    return plt


def write_plots(results: dict[str, RunResult], directory: Path, prefix: str, title: str) -> list[Path]:
    """Figures like the paper's Figures 5-7: tracking, errors, fault estimates."""
    plt = pyplot()
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    fig = plt.figure(figsize=(11, 4.5))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    first = next(iter(results.values())).series
    assert first is not None
    ax3.plot(first["x_ref"], first["y_ref"], first["z_ref"], "k--", label="reference")
    for name, r in results.items():
        s = r.series
        assert s is not None
        ax3.plot(s["x"], s["y"], s["z"], label=name)
    ax3.set_xlabel("x [m]")
    ax3.set_ylabel("y [m]")
    ax3.set_zlabel("z [m]")
    ax3.legend(fontsize=8)
    ax3.set_title(f"{title}: tracking")
    for i, c in enumerate(AXES):
        a = fig.add_subplot(3, 2, 2 * i + 2)
        for name, r in results.items():
            s = r.series
            assert s is not None
            a.plot(s["t"], [1000 * e for e in s[f"e{c}"]], label=name, lw=0.8)
        a.set_ylabel(f"e_{c} [mm]")
        a.grid(alpha=0.3)
        if i == 0:
            a.legend(fontsize=7, ncol=3)
    a.set_xlabel("t [s]")
    fig.tight_layout()
    p = directory / f"{prefix}_tracking.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    ftc = {n: r for n, r in results.items() if n.startswith("ftc") and r.series}
    if ftc:
        fig, axes = plt.subplots(2, 4, figsize=(13, 5), sharex=True)
        for name, r in ftc.items():
            s = r.series
            assert s is not None
            for i in range(4):
                axes[0][i].plot(s["t"], s[f"rho{i + 1}_hat"], label=f"{name} estimate")
                axes[1][i].plot(s["t"], s[f"ub{i + 1}_hat"], label=f"{name} estimate")
        s = next(iter(ftc.values())).series
        assert s is not None
        for i in range(4):
            axes[0][i].plot(s["t"], s[f"rho{i + 1}"], "k--", label="true")
            axes[1][i].plot(s["t"], s[f"ub{i + 1}"], "k--", label="true")
            axes[0][i].set_title(f"rho_{i + 1}")
            axes[1][i].set_title(f"u_b{i + 1}")
            axes[1][i].set_xlabel("t [s]")
        axes[0][0].legend(fontsize=7)
        fig.suptitle(f"{title}: fault estimates (projection keeps rho_hat in [rho_min, 1])")
        fig.tight_layout()
        p = directory / f"{prefix}_faults.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths
