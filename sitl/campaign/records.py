"""A campaign directory's files: ``campaign.json`` (what the directory holds; another campaign is
refused), ``runs.jsonl`` (one record per run and controller, whole lines only) and ``summary.json``
(written atomically).

A directory's identity is what its records depend on: the spec's text, seed, path, transport and
estimator, a digest of the code that flies a run (every source file of ``companion`` and ``sitl``,
the compiled laws among them), and a digest of every input file a run reads (the gain files of the
path, the vehicle, the scenarios, the PX4 parameter file the in-process core starts with). A resume
into a directory with another identity is refused, naming what changed, so a record never outlives
the code or the files that made it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Any

from companion.vehicle import FIRMWARE_PARAMS
from sitl.campaign.options import CampaignError, CampaignOptions, autopilot_for
from sitl.campaign.spec import CampaignSpec

PACKAGES = tuple(Path(__file__).resolve().parents[2] / p for p in ("companion", "sitl"))
IDENTITY_KEYS = ("spec_sha256", "seed", "path", "transport", "estimator", "code_sha256")

# what a run into a directory measured about itself; `report` keeps them from the last run
SPEED_KEYS = ("wall_s", "runs_flown", "runs_per_s", "vehicle_steps_per_s", "workers", "executor", "engine")


def file_sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@functools.cache
def code_sha256() -> str:
    """A digest of every source file of the two packages (names and contents), 16 hex digits."""
    h = hashlib.sha256()
    for pkg in PACKAGES:
        for f in sorted(pkg.rglob("*.py")):
            h.update(str(f.relative_to(pkg.parent)).encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def input_files(spec: CampaignSpec, opts: CampaignOptions) -> dict[str, str]:
    """{file: sha256} of every input a run of this campaign reads."""
    files = [*spec.controllers_for(opts.path), Path(spec.vehicle), *spec.scenarios,
             FIRMWARE_PARAMS / "px4" / "companion_offboard.params",
             FIRMWARE_PARAMS / "ardupilot" / "companion_guided.parm", FIRMWARE_PARAMS / "ardupilot" / "sitl_no_rc.parm"]
    return {str(f): file_sha256(f) for f in files}


def identity(spec: CampaignSpec, opts: CampaignOptions) -> dict[str, Any]:
    ident = {"campaign": spec.name, "spec": spec.source, "spec_sha256": spec.sha256, "seed": opts.seed,
             "path": opts.path, "transport": opts.transport, "fault_model": spec.fault_model,
             "estimator": opts.estimator or spec.estimator, "seed_use": spec.seed_use(opts.seed),
             "autopilot": " ".join(autopilot_for(spec, opts)), "sensing": opts.sensing or spec.sensing,
             "code_sha256": code_sha256(),
             "files": input_files(spec, opts)}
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
        changed = identity_changes(json.loads(marker.read_text()), ident)
        if changed:
            raise CampaignError(f"{out} holds records of another campaign or build ({'; '.join(changed)}); "
                                "use another --out directory")
    else:
        atomic_write(marker, json.dumps(ident, indent=1) + "\n")


def identity_changes(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    """What differs between a directory's identity and the one asked for, in words."""
    out = []
    for k in IDENTITY_KEYS:
        if old.get(k) != new[k]:
            what = "the code (companion/, sitl/)" if k == "code_sha256" else k
            out.append(f"{what}: {old.get(k)!r} here, {new[k]!r} asked")
    old_files = old.get("files", {})
    for f, digest in new["files"].items():
        if f not in old_files:
            out.append(f"{f}: not read by the records here")
        elif old_files[f] != digest:
            out.append(f"{f}: changed since the records here were flown")
    return out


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
