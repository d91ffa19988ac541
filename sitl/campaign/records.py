"""A campaign directory's files: ``campaign.json`` (what the directory holds; another campaign is
refused), ``runs.jsonl`` (one record per run and controller, whole lines only) and ``summary.json``
(written atomically)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from sitl.campaign.options import CampaignError, CampaignOptions
from sitl.campaign.spec import CampaignSpec

# what a run into a directory measured about itself; `report` keeps them from the last run
SPEED_KEYS = ("wall_s", "runs_flown", "runs_per_s", "vehicle_steps_per_s", "workers", "executor", "engine")


def identity(spec: CampaignSpec, opts: CampaignOptions) -> dict[str, Any]:
    ident = {"campaign": spec.name, "spec": spec.source, "spec_sha256": spec.sha256, "seed": opts.seed,
             "path": opts.path, "transport": opts.transport, "fault_model": spec.fault_model,
             "estimator": opts.estimator or spec.estimator}
    if spec.fault_model == "paper":  # what the report's "paper's targets" measure against
        ident["paper_reductions_pct"] = paper_reductions_pct(spec)
    return ident


def paper_reductions_pct(spec: CampaignSpec) -> dict[str, dict[str, list[float]]]:
    """The paper's FTC reductions against the PID per scenario of the spec (its files' ``[paper] ftc``)."""
    from sitl.scenario import load_scenario

    out = {}
    for p in spec.scenarios:
        ftc = load_scenario(p).paper_reduction_vs_pid_pct.get("ftc")
        if ftc:
            out[p.stem] = {"rmse": list(ftc["rmse"]), "mae": list(ftc["mae"])}
    return out


def open_dir(out: Path, spec: CampaignSpec, opts: CampaignOptions) -> None:
    """Create DIR, or check that it holds this campaign."""
    out.mkdir(parents=True, exist_ok=True)
    ident = identity(spec, opts)
    marker = out / "campaign.json"
    if marker.exists():
        old = json.loads(marker.read_text())
        diff = [k for k in ("spec_sha256", "seed", "path", "transport", "estimator")
                if old.get(k, "rls") != ident[k]]  # directories from before the key flew rls
        if diff:
            what = ", ".join(f"{k}: {old.get(k)!r} here, {ident[k]!r} asked" for k in diff)
            raise CampaignError(f"{out} holds another campaign ({what}); use another --out directory")
    else:
        atomic_write(marker, json.dumps(ident, indent=1) + "\n")


def read_records(path: Path, repair: bool = False) -> list[dict[str, Any]]:
    """The whole records of ``runs.jsonl``; with ``repair``, a torn last line is cut off the file."""
    if not path.exists():
        return []
    data = path.read_bytes()
    out = []
    good = 0
    for line in data.splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
        good += len(line)
    if repair and good < len(data):
        with path.open("r+b") as fh:
            fh.truncate(good)
    return out


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    atomic_write(out / "summary.json", json.dumps(summary, indent=1) + "\n")


def atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    with tmp.open("w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
