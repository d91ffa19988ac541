"""``sitl campaign tune``: a grid search over a gain file's keys, scored on a campaign (
item 3: every controller gets the same search on the same no-fault campaign, and the search is a
command, not a hand edit).

Each grid point is a gain file written into ``DIR/candidates`` (the base file's values with the
point's keys set; named ``<base>_<8 hex of the point>`` so a resumed or changed grid never mixes
points), validated as the companion would load it (and derived for the spec's vehicle). All valid
candidates fly the campaign together as its controllers, so every candidate meets the same sampled
conditions (paired) and the campaign's resume, executors and records are reused as they are
(``DIR/campaign``). Ranking: survival over the feasible runs first, then the median over runs of the
RMSE norm sqrt(x^2 + y^2 + z^2) [m] (a candidate that survives less never wins on accuracy).
``DIR/tune.json`` holds every point with its score; ``DIR/best.toml`` is the winner's file. When the
base file's own values are one of the grid's points, that candidate is the search's incumbent
(``DIR/incumbent.toml``, ``"incumbent"`` in tune.json): the point the winner must beat under the
shipping rule (``sitl campaign gate``), flown with the same ``--set`` settings as every candidate.

``--set KEY=VALUE`` fixes a setting in every candidate without searching it (a key the base file may
not state yet, e.g. ``limits.output_saturation=roll_pitch_first``); the fixed settings are part of
each candidate's name, so a search with and one without them never share candidates.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import re
import statistics
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.config import ConfigError
from companion.control.derive import for_vehicle
from companion.control.gains import load_gains
from companion.vehicle import load_vehicle
from sitl.campaign.execute import CampaignOptions, read_records, run_campaign
from sitl.campaign.spec import CampaignSpec


class TuneError(ValueError):
    """A grid that cannot be searched (a key the gain file lacks, a value that is not a number)."""


def _number_or_list(v: str) -> float | list[float]:
    """A grid or --set value: a number, or a list written ``[a;b;c]`` (ValueError otherwise)."""
    return [float(x) for x in v.strip("[]").split(";")] if v.startswith("[") else float(v)


def parse_grid(items: Sequence[str]) -> dict[str, list[Any]]:
    """``KEY=v1,v2,...`` items (dotted gain-file keys) -> {key: values}. A list value is written
    ``[a;b;c]`` (semicolons inside the brackets)."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, vals = item.partition("=")
        if not sep or not key or not vals:
            raise TuneError(f"--grid {item!r}: expected KEY=v1,v2,... (e.g. rates.c1_fraction=0.2,0.3)")
        out: list[Any] = []
        for v in vals.split(","):
            try:
                out.append(_number_or_list(v))
            except ValueError:
                raise TuneError(f"--grid {key}: {v!r} is not a number (or [a;b;c])") from None
        grid[key] = out
    return grid


def parse_set(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` items -> {key: value}: a number, a list ``[a;b;c]``, else the text as a string."""
    fixed: dict[str, Any] = {}
    for item in items:
        key, sep, v = item.partition("=")
        if not sep or not key or not v:
            raise TuneError(f"--set {item!r}: expected KEY=VALUE (e.g. limits.output_saturation=roll_pitch_first)")
        try:
            fixed[key] = _number_or_list(v)
        except ValueError:
            fixed[key] = v
    return fixed


_ELEMENT = re.compile(r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*)\[(?P<index>[0-2])\]$")


def _set(doc: dict[str, Any], key: str, value: Any, source: Path, create: bool = False) -> None:
    """Set a dotted key; ``create`` (``--set``): tables and key may be new, else both must exist.
    ``KEY[i]`` (i in 0..2) sets one axis of a per-axis gain: a scalar there becomes [v, v, v] first
    (the gain files' per-axis keys take either), so the yaw axis can be searched alone."""
    *tables, leaf = key.split(".")
    t = doc
    for name in tables:
        if create and name not in t:
            t[name] = {}
        if not isinstance(t.get(name), dict):
            raise TuneError(f"{source}: no table [{'.'.join(tables)}] for --grid {key}")
        t = t[name]
    element = _ELEMENT.match(leaf)
    if element is not None:
        name, index = element["name"], int(element["index"])
        current = t.get(name)
        if isinstance(current, int | float) and not isinstance(current, bool):
            current = [float(current)] * 3
        if not (isinstance(current, list) and len(current) == 3 and isinstance(value, int | float)):
            raise TuneError(f"{source}: {key} needs {'.'.join([*tables, name])} to be a number or a 3-vector "
                            f"and a number to put there (got {t.get(name)!r} and {value!r})")
        current = list(current)
        current[index] = value
        t[name] = current
        return
    if leaf not in t and not create:
        raise TuneError(f"{source}: no key {key} to vary (the grid varies what the file states)")
    t[leaf] = value


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TuneError(f"cannot write {v!r} as TOML")


def toml_text(doc: dict[str, Any], header: str) -> str:
    """A gain file as TOML (tables of scalars, strings and lists; nested tables as [a.b])."""
    lines = [f"# {line}" for line in header.splitlines()]

    def table(prefix: str, t: dict[str, Any]) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict)}
        if prefix:
            lines.extend(["", f"[{prefix}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)

    table("", doc)
    return "\n".join(lines) + "\n"


def write_candidates(base: Path, grid: dict[str, list[Any]], out: Path, vehicle: Path,
                     fixed: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """One gain file per grid point (with the ``fixed`` settings); returns the points with their
    file, or the reason refused."""
    fixed = fixed or {}
    doc0 = tomllib.loads(base.read_text())
    base_name = doc0.get("controller", {}).get("name", base.stem)
    out.mkdir(parents=True, exist_ok=True)
    v = load_vehicle(vehicle)
    points = []
    for combo in itertools.product(*grid.values()):
        values = dict(zip(grid, combo, strict=True))
        named = {**values, "set": fixed} if fixed else values
        digest = hashlib.sha256(json.dumps(named, sort_keys=True).encode()).hexdigest()[:8]
        name = f"{base_name}_{digest}"
        doc = copy.deepcopy(doc0)
        for k, val in fixed.items():
            _set(doc, k, val, base, create=True)
        for k, val in values.items():
            _set(doc, k, val, base)
        doc["controller"]["name"] = name
        path = out / f"{name}.toml"
        path.write_text(toml_text(doc, f"generated by `sitl campaign tune` from {base}\n{json.dumps(named)}"))
        point: dict[str, Any] = {"name": name, "values": values, "file": str(path)}
        try:
            for_vehicle(load_gains(path), v)
        except ConfigError as exc:
            point["refused"] = str(exc)
        points.append(point)
    return points


def _get(doc: dict[str, Any], key: str) -> Any:
    """A dotted key's value in a gain file (``KEY[i]``: one axis; a scalar there is every axis's)."""
    *tables, leaf = key.split(".")
    t: Any = doc
    for name in tables:
        t = t.get(name, {}) if isinstance(t, dict) else {}
    element = _ELEMENT.match(leaf)
    if element is None:
        return t.get(leaf) if isinstance(t, dict) else None
    v = t.get(element["name"]) if isinstance(t, dict) else None
    return v[int(element["index"])] if isinstance(v, list) else v


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return bool(a == b)


def incumbent_point(base: Path, points: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The grid point that repeats the base file's own values of every grid key (None if none does)."""
    doc = tomllib.loads(base.read_text())
    for p in points:
        if all(_same(_get(doc, k), v) for k, v in p["values"].items()):
            return p
    return None


def score(records: list[dict[str, Any]], name: str) -> dict[str, Any]:
    """Survival over feasible runs and the median RMSE norm over the runs survived."""
    recs = [r for r in records if r["controller"] == name and r.get("feasible", True)]
    survived = [r for r in recs if r.get("survived")]
    norms = [math.sqrt(sum(x * x for x in r["rmse_m"])) for r in survived
             if all(x is not None for x in r["rmse_m"])]
    return {"runs": len(recs), "survival": len(survived) / len(recs) if recs else 0.0,
            "rmse_norm_p50_m": statistics.median(norms) if norms else None}


def tune(spec: CampaignSpec, base: Path, grid: dict[str, list[Any]], out: Path,
         opts: CampaignOptions, fixed: dict[str, Any] | None = None) -> dict[str, Any]:
    """Write, fly and rank the grid; returns (and writes) tune.json's content. A reporting seed of the
    spec's register is refused (TuneError): a choice must not see the figures it is reported on."""
    try:
        spec.refuse_reporting_seed(opts.seed, "sitl campaign tune")
    except ValueError as exc:
        raise TuneError(str(exc)) from None
    points = write_candidates(base, grid, out / "candidates", spec.vehicle, fixed)
    valid = tuple(Path(p["file"]) for p in points if "refused" not in p)
    if not valid:
        raise TuneError("every grid point was refused: " + "; ".join(p["refused"] for p in points))
    if opts.path == "rates":
        flown = dataclasses.replace(spec, controllers_rates=valid)
    else:
        flown = dataclasses.replace(spec, controllers=valid)
    run_campaign(flown, out / "campaign", opts)
    records = read_records(out / "campaign" / "runs.jsonl")
    for p in points:
        if "refused" not in p:
            p.update(score(records, p["name"]))

    def rank(p: dict[str, Any]) -> tuple[float, float]:
        r = p.get("rmse_norm_p50_m")
        return (-p.get("survival", -1.0), r if r is not None else math.inf)

    ranked = sorted((p for p in points if "refused" not in p), key=rank)
    best = ranked[0]
    start = incumbent_point(base, ranked)
    result = {"spec": spec.source, "base": str(base), "path": opts.path, "runs": opts.runs, "seed": opts.seed,
              "grid": grid, "set": fixed or {}, "best": best["name"],
              "incumbent": start["name"] if start else None,
              "points": ranked + [p for p in points if "refused" in p]}
    (out / "tune.json").write_text(json.dumps(result, indent=1) + "\n")
    text = Path(best["file"]).read_text()
    (out / "best.toml").write_text(text)
    if start is not None:
        (out / "incumbent.toml").write_text(Path(start["file"]).read_text())
    return result


def tune_table(result: dict[str, Any]) -> str:
    keys = list(result["grid"])
    head = f"{'candidate':24s} " + " ".join(f"{k:>22s}" for k in keys) + "  survival  RMSE-norm p50 [mm]"
    lines = [head]
    for p in result["points"]:
        vals = " ".join(f"{json.dumps(p['values'][k]):>22s}" for k in keys)
        if "refused" in p:
            lines.append(f"{p['name']:24s} {vals}  refused: {p['refused']}")
            continue
        r = p["rmse_norm_p50_m"]
        lines.append(f"{p['name']:24s} {vals}  {p['survival']:8.3f}  {'-' if r is None else f'{r * 1000:.1f}'}")
    lines.append(f"best: {result['best']}" + (f" (incumbent, the base file's point: {result['incumbent']})"
                                              if result.get("incumbent") else ""))
    return "\n".join(lines)
