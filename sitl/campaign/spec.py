"""Campaign spec files (``firmware_params/campaigns/*.toml``): schema, validation, seeded sampling.

A spec names a base (scenario, vehicle, controllers, fault model, duration) and, under
``[sample.*]``, the conditions each run draws: every key is a distribution (a fixed value,
``{uniform = [lo, hi]}``, ``{normal = [mean, sd], clip = [lo, hi]}`` or
``{choice = [...], weights = [...]}``). A bad spec raises :class:`~companion.config.ConfigError`
naming the file, the dotted key and what was expected.

Sampling (docs/design/architecture.md section 7): each key of each run draws from its own stream, seeded by
(campaign seed, run index, key), so a run's conditions depend on nothing else: not on the executor,
the worker count, the order runs complete in, nor on which other keys the spec samples.
"""

from __future__ import annotations

import hashlib
import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from companion.config import ConfigError, Table
from companion.estimation.factory import ESTIMATORS
from companion.vehicle import VehicleModel, load_vehicle

FAULT_KINDS = ("none", "loe", "bias", "stuck", "off", "intermittent", "scenario")
PATHS = ("torque", "rates")


@dataclass(frozen=True)
class KeyRule:
    """What a sampled key may hold: numbers in [lo, hi] (open ends optional), integers, or strings."""

    kind: str = "number"  # "number", "integer" or "string"
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    choices: tuple[str, ...] = ()
    what: str = ""


def _num(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, what: str = "") -> KeyRule:
    return KeyRule("number", lo, hi, lo_open, (), what)


# table -> key -> rule. Keys left out keep the base value (scenario, vehicle file).
SCHEMA: dict[str, dict[str, KeyRule]] = {
    "fault": {
        "kind": KeyRule("string", choices=FAULT_KINDS, what="a fault kind"),
        "rotor": KeyRule("integer", 1, 4, what="a rotor number 1..4 (PX4 numbering)"),
        "effectiveness": _num(0.0, 1.0, what="remaining effectiveness in [0, 1] (loe, intermittent)"),
        "bias_n": _num(what="a thrust bias [N] (bias)"),
        "stuck_thrust_n": _num(0.0, what="a thrust >= 0 N (stuck)"),
        "onset_s": _num(0.0, what="an onset time >= 0 s"),
        "period_s": _num(0.0, lo_open=True, what="an on/off period > 0 s (intermittent)"),
        "duty": _num(0.0, 1.0, lo_open=True, what="an on fraction in (0, 1] (intermittent)"),
    },
    "arm": {
        "amplitude_rad": _num(0.0, math.pi, what="a joint amplitude in [0, pi] rad"),
        "frequency_hz": _num(0.0, 10.0, what="a joint frequency in [0, 10] Hz"),
        "phase_rad": _num(what="a joint phase [rad]"),
        "offset_rad": _num(-math.pi, math.pi, what="a joint offset in [-pi, pi] rad"),
    },
    "wind": {
        "mean_m_s": _num(0.0, 30.0, what="a mean horizontal wind speed in [0, 30] m/s"),
        "gust_m_s": _num(0.0, 30.0, what="a gust speed (standard deviation) in [0, 30] m/s"),
        "direction_rad": _num(what="the direction the wind blows towards [rad, from +x]"),
        "drag_n_per_m2_s2": _num(0.0, what="a drag coefficient >= 0 N/(m/s)^2: force = c v^2"),
    },
    "vehicle": {
        "body_mass_scale": _num(0.0, lo_open=True, what="a scale > 0"),
        "inertia_scale": _num(0.0, lo_open=True, what="a scale > 0"),
        "link_mass_scale": _num(0.0, lo_open=True, what="a scale > 0"),
        "link_length_scale": _num(0.0, lo_open=True, what="a scale > 0"),
        "max_thrust_scale": _num(0.0, lo_open=True, what="a scale > 0"),
        "motor_time_constant_s": _num(0.0, 0.5, lo_open=True, what="a motor time constant in (0, 0.5] s"),
    },
}
# direction uniform over the circle, and a drag coefficient for a ~2 kg quadrotor with its arm
# (0.5 rho Cd A with Cd A ~ 0.16 m^2: 0.1 N/(m/s)^2, 0.9 N at 3 m/s), unless the spec says otherwise
DEFAULTS: dict[str, Any] = {"wind.direction_rad": {"uniform": [0.0, 2.0 * math.pi]},
                            "wind.drag_n_per_m2_s2": 0.1}


@dataclass(frozen=True)
class Distribution:
    """One sampled key. ``draw(rng)`` returns a float, an int or a string."""

    key: str
    kind: str  # "fixed", "uniform", "normal", "choice"
    args: tuple[Any, ...]
    weights: tuple[float, ...] = ()
    clip: tuple[float, float] | None = None

    def draw(self, rng: np.random.Generator) -> Any:
        if self.kind == "fixed":
            return self.args[0]
        if self.kind == "uniform":
            return float(rng.uniform(self.args[0], self.args[1]))
        if self.kind == "normal":
            x = float(rng.normal(self.args[0], self.args[1]))
            if self.clip is not None:
                x = min(self.clip[1], max(self.clip[0], x))
            return x
        i = int(rng.choice(len(self.args), p=np.asarray(self.weights) / sum(self.weights)))
        return self.args[i]

    def support(self) -> list[Any]:
        """The values it can take (numbers: [lo, hi]; choice: every value)."""
        if self.kind == "fixed":
            return [self.args[0]]
        if self.kind == "uniform":
            return [self.args[0], self.args[1]]
        if self.kind == "normal":
            assert self.clip is not None
            return [self.clip[0], self.clip[1]]
        return list(self.args)


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    source: str
    sha256: str
    description: str
    runs: int
    seed: int
    fault_model: str
    path: str
    duration_s: float | None  # None: each scenario's own
    scenarios: tuple[Path, ...]  # one, or a choice sampled as key "scenario"
    scenario_weights: tuple[float, ...]
    vehicle: Path
    controllers: tuple[Path, ...]
    controllers_rates: tuple[Path, ...]
    controller_vehicle: str  # "sampled" (the controller knows the sampled vehicle) or "base"
    ground_clearance_m: float
    survival_error_m: float  # a run is lost once its position error passes this [m]
    estimator: str  # the companion's per-rotor estimator the runs carry (companion/estimation: ESTIMATORS)
    distributions: dict[str, Distribution] = field(default_factory=dict)
    # the autopilot core the rates path flies: "px4" (OFFBOARD) or "ardupilot" (GUIDED_NOGPS), and its
    # release (sitl run --px4-version / --ardupilot-version)
    autopilot: str = "px4"
    autopilot_version: str = "1.16"
    sensing: str = "ideal"  # a sensing profile's name or file (firmware_params/sensing)
    # the seed register: {"tuning": (...), "gate": (...), "reporting": (...)}; empty when undeclared
    seeds: dict[str, tuple[int, ...]] = field(default_factory=dict)

    def seed_use(self, seed: int) -> str:
        """What the register says a seed is for: "tuning", "gate", "reporting" or "unregistered"."""
        for use in SEED_USES:
            if seed in self.seeds.get(use, ()):
                return use
        return "unregistered"

    def default_seed(self, use: str) -> int:
        """The seed a command of this use flies when none is given: the register's first of that use
        (the spec's ``seed`` when the register has none)."""
        if not self.seeds:
            return self.seed
        chosen = self.seeds.get(use, ())
        if not chosen:
            raise ConfigError(self.source, f"campaign.seeds.{use}",
                              f"a {use} seed for a {use} run (or give --seed; not a reporting seed "
                              f"{list(self.seeds['reporting'])})", [])
        return chosen[0]

    def refuse_reporting_seed(self, seed: int, command: str) -> None:
        """``tune`` and ``gate`` must not see the seeds the reported figures fly (ConfigError)."""
        if self.seed_use(seed) == "reporting":
            raise ConfigError(self.source, "campaign.seeds.reporting",
                              f"{command} to fly a tuning or gate seed, not reporting seed {seed} (tuning: "
                              f"{list(self.seeds.get('tuning', ()))}, gate: {list(self.seeds.get('gate', ()))})",
                              seed)

    def controllers_for(self, path: str) -> tuple[Path, ...]:
        return self.controllers_rates if path == "rates" else self.controllers

    def sample(self, run: int) -> dict[str, Any]:
        """The conditions of run ``run``: every key from its own (seed, run, key) stream."""
        out: dict[str, Any] = {}
        if len(self.scenarios) > 1:
            d = Distribution("scenario", "choice", tuple(p.stem for p in self.scenarios), self.scenario_weights)
            out["scenario"] = d.draw(_rng(self.seed, run, "scenario"))
        for key in sorted(self.distributions):
            out[key] = self.distributions[key].draw(_rng(self.seed, run, key))
        return out

    def scenario_path(self, conditions: dict[str, Any]) -> Path:
        if len(self.scenarios) == 1:
            return self.scenarios[0]
        return next(p for p in self.scenarios if p.stem == conditions["scenario"])


def _rng(seed: int, run: int, key: str) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([seed, run, zlib.crc32(key.encode())])))


def _distribution(t: Table, name: str, rule: KeyRule) -> Distribution:
    """Parse and check one key's distribution against its rule."""
    raw = t.data[name]
    key = t.key(name)
    if isinstance(raw, dict):
        forms = [f for f in ("uniform", "normal", "choice") if f in raw]
        allowed = {"uniform": set(), "normal": {"clip"}, "choice": {"weights"}}
        if len(forms) != 1 or set(raw) - {forms[0]} - allowed[forms[0]]:
            raise t.error(name, "one of {uniform = [lo, hi]}, {normal = [mean, sd], clip = [lo, hi]}, "
                                "{choice = [...], weights = [...]}", raw)
        form = forms[0]
        sub = Table(raw, t.path, key + ".")
        if form == "choice":
            values = raw["choice"]
            if not isinstance(values, list) or not values:
                raise sub.error("choice", "a non-empty list of values", values)
            for i, v in enumerate(values):
                _check_value(sub, f"choice[{i}]", v, rule)
            weights = sub.vector("weights", len(values), [1.0] * len(values), nonnegative=True)
            if not sum(weights) > 0.0:
                raise sub.error("weights", "weights with a positive sum", list(weights))
            return Distribution(key, "choice", tuple(values), weights)
        if rule.kind != "number":
            raise t.error(name, f"a {rule.kind} or a {{choice = [...]}} ({rule.what})", raw)
        if form == "uniform":
            lo, hi = sub.vector("uniform", 2)
            if lo > hi:
                raise sub.error("uniform", "[lo, hi] with lo <= hi", [lo, hi])
            for v, end in ((lo, "lo"), (hi, "hi")):
                _check_value(sub, f"uniform ({end})", v, rule)
            return Distribution(key, "uniform", (lo, hi))
        mean, sd = sub.vector("normal", 2)
        if sd < 0.0:
            raise sub.error("normal", "[mean, sd] with sd >= 0", [mean, sd])
        bounded = math.isfinite(rule.lo) or math.isfinite(rule.hi)
        if "clip" not in raw and bounded:
            raise sub.error("clip", f"a clip = [lo, hi] inside the key's range ({rule.what})")
        clip = sub.vector("clip", 2, [-math.inf, math.inf]) if "clip" in raw else (-1e300, 1e300)
        if clip[0] > clip[1]:
            raise sub.error("clip", "[lo, hi] with lo <= hi", list(clip))
        if "clip" in raw:
            for v, end in ((clip[0], "lo"), (clip[1], "hi")):
                _check_value(sub, f"clip ({end})", v, rule)
        return Distribution(key, "normal", (mean, sd), clip=(clip[0], clip[1]))
    _check_value(t, name, raw, rule)
    return Distribution(key, "fixed", (float(raw) if rule.kind == "number" else raw,))


def _check_value(t: Table, name: str, v: Any, rule: KeyRule) -> None:
    if rule.kind == "string":
        if not isinstance(v, str) or v not in rule.choices:
            raise t.error(name, "one of " + ", ".join(repr(c) for c in rule.choices), v)
        return
    if rule.kind == "integer":
        if isinstance(v, bool) or not isinstance(v, int) or not (rule.lo <= v <= rule.hi):
            raise t.error(name, rule.what, v)
        return
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise t.error(name, f"a number: {rule.what}", v)
    if v < rule.lo or v > rule.hi or (rule.lo_open and v == rule.lo):
        raise t.error(name, rule.what, v)


def _paths(t: Table, name: str, base: Path, default: Sequence[str] | None = None) -> tuple[Path, ...]:
    raw = t.data.get(name, default)
    if raw is None:
        raise t.error(name, "a list of files (the key is missing)")
    items = [raw] if isinstance(raw, str) else raw
    if not isinstance(items, list) or not items or not all(isinstance(s, str) for s in items):
        raise t.error(name, "a file name or a non-empty list of file names", raw)
    out = []
    for s in items:
        p = (base / s).resolve()
        if not p.exists():
            raise t.error(name, f"existing files (relative to {base})", s)
        out.append(p)
    return tuple(out)


def _scenarios(t: Table, base: Path) -> tuple[tuple[Path, ...], tuple[float, ...]]:
    raw = t.data.get("scenario")
    if isinstance(raw, dict):
        if set(raw) - {"choice", "weights"} or not isinstance(raw.get("choice"), list) or not raw["choice"]:
            raise t.error("scenario", "a scenario file or {choice = [files], weights = [...]}", raw)
        sub = Table(raw, t.path, t.key("scenario") + ".")
        paths = _paths(sub, "choice", base)
        if len({p.stem for p in paths}) != len(paths):
            raise sub.error("choice", "scenario files with different names", raw["choice"])
        return paths, sub.vector("weights", len(paths), [1.0] * len(paths), nonnegative=True)
    return _paths(t, "scenario", base), (1.0,)


SEED_USES = ("tuning", "gate", "reporting")


def _seed_register(ct: Table) -> dict[str, tuple[int, ...]]:
    """``[campaign.seeds]``: lists of seeds by use, each seed in one list only."""
    if not ct.has("seeds"):
        return {}
    st = ct.table("seeds")
    st.unknown_keys(list(SEED_USES))
    out: dict[str, tuple[int, ...]] = {}
    seen: dict[int, str] = {}
    for use in SEED_USES:
        raw = st.data.get(use, [])
        if not isinstance(raw, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                                                for x in raw):
            raise st.error(use, "a list of seeds (integers >= 0)", raw)
        for x in raw:
            if x in seen:
                raise st.error(use, f"each seed in one use only (seed {x} is also a {seen[x]} seed)", raw)
            seen[x] = use
        out[use] = tuple(raw)
    if not out["reporting"]:
        raise st.error("reporting", "at least one reporting seed (the figures the docs print)", [])
    return out


def _autopilot(ct: Table) -> dict[str, str]:
    """``[campaign] autopilot`` and ``autopilot_version`` (the release's default: the newest)."""
    from sitl.autopilot.params import PX4_VERSIONS
    from sitl.bridge.personality import ARDUPILOT_VERSIONS

    autopilot = ct.string("autopilot", "px4", choices=("px4", "ardupilot"))
    versions = PX4_VERSIONS if autopilot == "px4" else ARDUPILOT_VERSIONS
    default = "1.16" if autopilot == "px4" else "4.6"
    return {"autopilot": autopilot,
            "autopilot_version": ct.string("autopilot_version", default, choices=tuple(versions))}


def _sensing(ct: Table, base: Path) -> str:
    """``[campaign] sensing``: a shipped profile's name, or a file relative to the spec; checked now."""
    from sitl.sensors.profiles import SENSING_DIR, load_profile

    name = ct.string("sensing", "ideal")
    path = name if (SENSING_DIR / f"{name}.toml").exists() else str((base / name).resolve())
    try:
        load_profile(path)
    except ConfigError as exc:
        raise ct.error("sensing", f"a sensing profile ({exc})", name) from None
    return path if path != name else name


def load_spec(path: str | Path) -> CampaignSpec:
    """Load and validate a campaign spec; raises ConfigError naming the file, the key, the rule."""
    p = Path(path).resolve()
    root = Table.load(p)
    root.unknown_keys(["campaign", "sample"])
    ct = root.table("campaign")
    ct.unknown_keys(["name", "description", "runs", "seed", "fault_model", "path", "duration_s", "scenario",
                     "vehicle", "controllers", "controllers_rates", "controller_vehicle", "ground_clearance_m",
                     "survival_error_m", "estimator", "seeds", "autopilot", "autopilot_version", "sensing"])
    base = p.parent
    fault_model = ct.string("fault_model", "rotor", choices=("rotor", "paper"))
    scenarios, weights = _scenarios(ct, base)
    controllers = _paths(ct, "controllers", base)
    st = root.table("sample", optional=True)
    st.unknown_keys(list(SCHEMA))
    dists: dict[str, Distribution] = {}
    for table, rules in SCHEMA.items():
        tt = st.table(table, optional=True)
        tt.unknown_keys(list(rules))
        for name, rule in rules.items():
            full = f"{table}.{name}"
            if tt.has(name):
                dists[full] = _distribution(tt, name, rule)
            elif full in DEFAULTS and table in st.data:
                dists[full] = _distribution(Table({name: DEFAULTS[full]}, p, f"sample.{table}."), name, rule)
    duration = ct.number("duration_s", positive=True, hi=600.0) if ct.has("duration_s") else None
    seeds = _seed_register(ct)
    if seeds and ct.has("seed"):
        raise ct.error("seed", "no seed beside [campaign.seeds] (the register's first reporting seed is the default)",
                       ct.data["seed"])
    spec = CampaignSpec(
        name=ct.string("name", p.stem), source=str(p), sha256=hashlib.sha256(p.read_bytes()).hexdigest(),
        description=ct.string("description", ""), runs=ct.integer("runs", lo=1, hi=10_000_000),
        seed=seeds["reporting"][0] if seeds else ct.integer("seed", 0, lo=0), fault_model=fault_model,
        path=ct.string("path", "torque", choices=PATHS), duration_s=duration,
        scenarios=scenarios, scenario_weights=weights, vehicle=_paths(ct, "vehicle", base)[0],
        controllers=controllers,
        controllers_rates=_paths(ct, "controllers_rates", base) if ct.has("controllers_rates") else controllers,
        controller_vehicle=ct.string("controller_vehicle", "sampled", choices=("sampled", "base")),
        ground_clearance_m=ct.number("ground_clearance_m", 1.0, positive=True),
        survival_error_m=ct.number("survival_error_m", 0.5, positive=True, hi=100.0),
        estimator=ct.string("estimator", "box_ls_track", choices=ESTIMATORS),
        distributions=dists, seeds=seeds, **_autopilot(ct), sensing=_sensing(ct, base),
    )
    _check_spec(spec, root)
    return spec


def _check_spec(spec: CampaignSpec, root: Table) -> None:
    """Rules across keys: fault kinds the fault model can fly, onsets inside the run, a vehicle that
    can hover somewhere in the sampled range, controllers with distinct names."""
    from companion.control.gains import load_gains

    st = root.table("sample", optional=True)
    ft = st.table("fault", optional=True)
    if spec.duration_s is None:
        from sitl.scenario import load_scenario

        end = min(load_scenario(p).duration_s for p in spec.scenarios)
    else:
        end = spec.duration_s
    kinds = spec.distributions["fault.kind"].support() if "fault.kind" in spec.distributions else ["scenario"]
    if spec.fault_model == "paper" and set(kinds) - {"none", "scenario"}:
        raise ft.error("kind", "only 'none' or 'scenario' with fault_model = 'paper' (the scenario's Eq. 8 "
                               "faults); per-rotor kinds need fault_model = 'rotor'", kinds)
    if "fault.onset_s" in spec.distributions and max(spec.distributions["fault.onset_s"].support()) >= end:
        raise ft.error("onset_s", f"onsets before the end of the run ({end} s)",
                       spec.distributions["fault.onset_s"].support())
    for path in ("torque", "rates"):
        names = [load_gains(g).name for g in spec.controllers_for(path)]
        if len(set(names)) != len(names):
            key = "controllers_rates" if path == "rates" else "controllers"
            raise ConfigError(spec.source, f"campaign.{key}", "controllers with distinct [controller] names", names)
    vt = st.table("vehicle", optional=True)
    best = _vehicle_extreme(spec, load_vehicle(spec.vehicle))
    if best is not None:
        weight, thrust = best
        raise vt.error("max_thrust_scale", f"a vehicle that can hover: at the sampled range's most favourable "
                                           f"corner the rotors give {thrust:.2f} N for a weight of {weight:.2f} N")


def _vehicle_extreme(spec: CampaignSpec, v: VehicleModel) -> tuple[float, float] | None:
    """(weight, total thrust) at the lightest vehicle with the strongest rotors, if even it cannot hover."""
    def lo(key: str) -> float:
        d = spec.distributions.get(f"vehicle.{key}")
        return 1.0 if d is None else float(min(d.support()))

    def hi(key: str) -> float:
        d = spec.distributions.get(f"vehicle.{key}")
        return 1.0 if d is None else float(max(d.support()))

    weight = (v.body_mass_kg * lo("body_mass_scale") + v.arm.mass_kg * lo("link_mass_scale")) * v.gravity_m_s2
    thrust = len(v.rotors.rotors) * v.rotors.max_thrust_n * hi("max_thrust_scale")
    return None if thrust > weight else (weight, thrust)
