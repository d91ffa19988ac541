"""A tuning plan: the searches and gates behind the shipped tuned gain files, as one TOML file that
``sitl campaign tune --plan FILE --out DIR`` carries out step by step.

A plan is a list of ``[[step]]`` tables, each one search (``kind = "tune"``, what ``sitl campaign tune``
does from the command line) or one shipping gate (``kind = "gate"``, ``sitl campaign gate``). A step
writes into ``DIR/<name>``; a later step starts from an earlier one's result by naming it
(``from = "STEP"``: that step's ``best.toml``; a gate's ``candidate = "STEP"`` takes that search's
``best.toml`` and ``incumbent.toml``). ``[defaults]`` holds the keys every step shares and ``[sets]``
named groups of fixed settings a step lists in ``use``. Every step resumes, so running a plan again
into the same directory flies only what is missing.

Numbers are written as TOML numbers and handed to the search as floats, exactly as the command
line's ``--grid KEY=5`` and ``--set KEY=2`` are, so a plan and the equivalent commands share
candidates (their names hash the values).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

STEP_KINDS = ("tune", "gate")
PATHS = ("torque", "rates")
_TUNE_KEYS = {"name", "kind", "spec", "gains", "from", "grid", "set", "use", "runs", "seed", "path", "note"}
_GATE_KEYS = {"name", "kind", "specs", "candidate", "runs", "seed", "path", "margin", "note"}
_DEFAULT_KEYS = {"runs", "seed", "path", "margin"}


class PlanError(ValueError):
    """A plan file that cannot be carried out; the message names the file, the step and the key."""


@dataclasses.dataclass(frozen=True)
class TuneStep:
    """One grid search: ``gains`` (a file) or ``from_step`` (an earlier step's best.toml)."""

    name: str
    spec: Path
    gains: Path | None
    from_step: str | None
    grid: dict[str, list[Any]]
    fixed: dict[str, Any]
    runs: int | None
    seed: int | None
    path: str | None


@dataclasses.dataclass(frozen=True)
class GateStep:
    """The shipping rule applied to a search step's winner against its incumbent."""

    name: str
    specs: tuple[Path, ...]
    candidate: str
    runs: int
    seed: int
    path: str
    margin: float | None


Step = TuneStep | GateStep


@dataclasses.dataclass(frozen=True)
class Plan:
    source: Path
    description: str
    steps: tuple[Step, ...]

    def step_names(self) -> list[str]:
        return [s.name for s in self.steps]


def _number(v: Any) -> Any:
    """A TOML value as the command line would give it: numbers (and lists of numbers) as floats."""
    if isinstance(v, bool):
        return v
    if isinstance(v, int | float):
        return float(v)
    if isinstance(v, list):
        return [_number(x) for x in v]
    return v


def _file(source: Path, where: str, value: Any) -> Path:
    if not isinstance(value, str) or not value:
        raise PlanError(f"{source}: {where}: expected a file path as a string, got {value!r}")
    p = Path(value)
    if not p.exists():
        raise PlanError(f"{source}: {where}: {value} does not exist (paths are relative to the directory "
                        "the command runs in, the repository's top)")
    return p


def _int(source: Path, where: str, value: Any, required: bool = False) -> int | None:
    if value is None and not required:
        return None
    if not isinstance(value, int) or isinstance(value, bool) or value < 1:
        raise PlanError(f"{source}: {where}: expected a positive integer, got {value!r}")
    return value


def _path(source: Path, where: str, value: Any, required: bool = False) -> str | None:
    if value is None and not required:
        return None
    if value not in PATHS:
        raise PlanError(f"{source}: {where}: expected one of {', '.join(PATHS)}, got {value!r}")
    return str(value)


def _tune_step(source: Path, where: str, t: dict[str, Any], sets: dict[str, dict[str, Any]],
               earlier: set[str]) -> TuneStep:
    if ("gains" in t) == ("from" in t):
        raise PlanError(f"{source}: {where}: give exactly one of gains (a file) and from (an earlier step)")
    if "from" in t and t["from"] not in earlier:
        raise PlanError(
            f"{source}: {where}.from: {t['from']!r} is not an earlier step ({', '.join(earlier) or 'none'})"
        )
    grid = t.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise PlanError(f"{source}: {where}.grid: expected a table of KEY = [values], got {grid!r}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise PlanError(f"{source}: {where}.grid.{key}: expected a non-empty list of values, got {values!r}")
    fixed: dict[str, Any] = {}
    for group in t.get("use", []):
        if group not in sets:
            raise PlanError(f"{source}: {where}.use: no [sets.{group}] in the plan ({', '.join(sets) or 'none'})")
        fixed.update(sets[group])
    set_table = t.get("set", {})
    if not isinstance(set_table, dict):
        raise PlanError(f"{source}: {where}.set: expected a table of KEY = VALUE, got {set_table!r}")
    fixed.update(set_table)
    return TuneStep(
        name=t["name"],
        spec=_file(source, f"{where}.spec", t.get("spec")),
        gains=_file(source, f"{where}.gains", t["gains"]) if "gains" in t else None,
        from_step=t.get("from"),
        grid={k: _number(v) for k, v in grid.items()},
        fixed={k: _number(v) for k, v in fixed.items()},
        runs=_int(source, f"{where}.runs", t.get("runs")),
        seed=_int(source, f"{where}.seed", t.get("seed")),
        path=_path(source, f"{where}.path", t.get("path")),
    )


def _gate_step(source: Path, where: str, t: dict[str, Any], searches: set[str]) -> GateStep:
    specs = t.get("specs")
    if not isinstance(specs, list) or not specs:
        raise PlanError(f"{source}: {where}.specs: expected a list of campaign spec files, got {specs!r}")
    if t.get("candidate") not in searches:
        raise PlanError(
            f"{source}: {where}.candidate: {t.get('candidate')!r} is not an earlier search step "
            f"({', '.join(sorted(searches)) or 'none'})"
        )
    margin = t.get("margin")
    if margin is not None and (not isinstance(margin, int | float) or isinstance(margin, bool) or margin < 0):
        raise PlanError(f"{source}: {where}.margin: expected a number >= 0, got {margin!r}")
    runs = _int(source, f"{where}.runs", t.get("runs"), required=True)
    seed = _int(source, f"{where}.seed", t.get("seed"), required=True)
    path = _path(source, f"{where}.path", t.get("path"), required=True)
    assert runs is not None and seed is not None and path is not None
    return GateStep(
        name=t["name"],
        specs=tuple(_file(source, f"{where}.specs", s) for s in specs),
        candidate=t["candidate"],
        runs=runs,
        seed=seed,
        path=path,
        margin=None if margin is None else float(margin),
    )


def load_plan(source: Path) -> Plan:
    """Read and check a plan file; every error names the file, the step and the key."""
    try:
        doc = tomllib.loads(source.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PlanError(f"{source}: cannot read the plan: {exc}") from None
    defaults = doc.get("defaults", {})
    unknown = set(defaults) - _DEFAULT_KEYS
    if unknown:
        raise PlanError(f"{source}: [defaults]: unknown keys {sorted(unknown)} (allowed: {sorted(_DEFAULT_KEYS)})")
    sets = doc.get("sets", {})
    if not isinstance(sets, dict) or not all(isinstance(v, dict) for v in sets.values()):
        raise PlanError(f"{source}: [sets]: expected tables of KEY = VALUE")
    raw = doc.get("step")
    if not isinstance(raw, list) or not raw:
        raise PlanError(f"{source}: no [[step]] tables")
    steps: list[Step] = []
    names: set[str] = set()
    searches: set[str] = set()
    for i, given in enumerate(raw):
        where = f"step {i + 1}"
        name = given.get("name")
        if not isinstance(name, str) or not name or "/" in name or name in names:
            raise PlanError(f"{source}: {where}.name: expected a new directory name, got {name!r}")
        where = f"step {name!r}"
        kind = given.get("kind", "tune")
        allowed = _TUNE_KEYS if kind == "tune" else _GATE_KEYS if kind == "gate" else None
        if allowed is None:
            raise PlanError(f"{source}: {where}.kind: expected one of {', '.join(STEP_KINDS)}, got {kind!r}")
        t = {**{k: v for k, v in defaults.items() if k in allowed}, **given}
        unknown = set(t) - allowed
        if unknown:
            raise PlanError(
                f"{source}: {where}: unknown keys {sorted(unknown)} for a {kind} step (allowed: {sorted(allowed)})"
            )
        if kind == "tune":
            steps.append(_tune_step(source, where, t, sets, names))
            searches.add(name)
        else:
            steps.append(_gate_step(source, where, t, searches))
        names.add(name)
    return Plan(source=source, description=str(doc.get("plan", {}).get("description", "")), steps=tuple(steps))


def run_plan(
    plan: Plan,
    out: Path,
    run_tune: Callable[[TuneStep, Path, Path], Any],
    run_gate: Callable[[GateStep, Path, Path, Path], Any],
    only: str | None = None,
) -> list[str]:
    """Carry out the plan's steps in order (``only``: the steps whose name contains it; the steps
    they start from must have run). ``run_tune(step, gains, dir)`` and ``run_gate(step, candidate,
    incumbent, dir)`` do the flying; returns the names of the steps run."""
    done = []
    for step in plan.steps:
        if only is not None and only not in step.name:
            continue
        target = out / step.name
        if isinstance(step, TuneStep):
            gains = step.gains if step.gains is not None else out / str(step.from_step) / "best.toml"
            if not gains.exists():
                raise PlanError(
                    f"{plan.source}: step {step.name!r} starts from {gains}, which does not exist yet "
                    f"(run step {step.from_step!r} first)"
                )
            run_tune(step, gains, target)
        else:
            cand = out / step.candidate / "best.toml"
            inc = out / step.candidate / "incumbent.toml"
            for f in (cand, inc):
                if not f.exists():
                    raise PlanError(
                        f"{plan.source}: gate {step.name!r} needs {f} (run step {step.candidate!r} "
                        "first; a search writes incumbent.toml only when its grid holds the base "
                        "file's own point)"
                    )
            run_gate(step, cand, inc, target)
        done.append(step.name)
    return done
