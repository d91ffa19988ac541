"""The seed register of a campaign spec (``seeds = {tuning, gate, reporting}``): the shipped specs
declare it, searches and gates refuse a reporting seed, the report says when its figures are not
flown on one, and a malformed register names the file and the key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from companion.config import ConfigError
from companion.vehicle import FIRMWARE_PARAMS
from sitl.campaign.execute import CampaignOptions, run_campaign
from sitl.campaign.gate import GateError, gate
from sitl.campaign.plan import GateStep, TuneStep, load_plan
from sitl.campaign.report import summary_table
from sitl.campaign.spec import load_spec
from sitl.campaign.tune import TuneError, parse_grid, tune

FP = FIRMWARE_PARAMS
REPO = FP.parent
SPECS = ("rotor_faults", "nofault", "vehicles", "paper_cases", "rotor_loss")


def test_every_shipped_spec_declares_reporting_seeds_no_plan_step_flies() -> None:
    plans = [load_plan(REPO / "firmware_params" / "tuning" / f"{n}.toml") for n in ("rates", "torque")]
    for name in SPECS:
        spec = load_spec(FP / "campaigns" / f"{name}.toml")
        assert spec.seeds["reporting"] and spec.seed == spec.seeds["reporting"][0]
        assert not set(spec.seeds["reporting"]) & (set(spec.seeds["tuning"]) | set(spec.seeds["gate"]))
        for plan in plans:
            for step in plan.steps:
                specs = [step.spec] if isinstance(step, TuneStep) else list(step.specs) if isinstance(
                    step, GateStep) else []
                if any(Path(s).stem == name for s in specs):
                    seed = step.seed if step.seed is not None else spec.default_seed("tuning")
                    assert spec.seed_use(seed) in ("tuning", "gate"), (plan.source, step.name, seed)


def test_tune_and_gate_refuse_a_reporting_seed_naming_the_spec_and_the_key(tmp_path: Path) -> None:
    spec = load_spec(FP / "campaigns" / "nofault.toml")
    gains = FP / "controllers" / "rates" / "pid_paper_c1_8.toml"
    with pytest.raises(TuneError, match=re.escape("campaign.seeds.reporting")):
        tune(spec, gains, parse_grid(["rates.c1_fraction=0.28"]), tmp_path / "t",
             CampaignOptions(runs=2, seed=1003, path="rates", quiet=True))
    other = tmp_path / "other.toml"
    other.write_text(gains.read_text().replace('name = "pid_rates_paper_c1_8"', 'name = "other"'))
    with pytest.raises(GateError, match="not reporting seed 1003"):
        gate([spec], other, gains, tmp_path / "g", CampaignOptions(runs=2, seed=1003, path="rates", quiet=True))
    assert not (tmp_path / "t").exists() and not (tmp_path / "g").exists()
    vehicles = load_spec(FP / "campaigns" / "vehicles.toml")
    with pytest.raises(ConfigError, match=re.escape("campaign.seeds.gate")):
        vehicles.default_seed("gate")  # none declared: a gate must be given its seed


def test_the_report_says_whether_its_seed_is_a_reporting_one(tmp_path: Path) -> None:
    spec = load_spec(FP / "campaigns" / "nofault.toml")
    tuned = run_campaign(spec, tmp_path / "t", CampaignOptions(1, 3, "rates", quiet=True,
                                                              controllers=("ftc_rates_tuned",)))
    assert tuned["seed_use"] == "tuning"
    assert "seed 3: a tuning seed of the spec, NOT a reporting seed" in summary_table(tuned)
    reported = run_campaign(spec, tmp_path / "r", CampaignOptions(1, 1003, "rates", quiet=True,
                                                                 controllers=("ftc_rates_tuned",)))
    assert reported["seed_use"] == "reporting"
    assert "seed 1003: a reporting seed of the spec" in summary_table(reported)


@pytest.mark.parametrize(("seeds", "key", "words"), [
    ("seeds = {tuning = [1], gate = [1], reporting = [9]}", "campaign.seeds.gate", "one use only"),
    ("seeds = {tuning = [1], reporting = []}", "campaign.seeds.reporting", "at least one reporting seed"),
    ("seeds = {tuning = [1], reporting = [2], held_out = [3]}", "campaign.seeds.held_out", "unknown key"),
    ("seeds = {reporting = [-2]}", "campaign.seeds.reporting", "integers >= 0"),
    ("seed = 4\nseeds = {reporting = [2]}", "campaign.seed", "no seed beside"),
])
def test_a_malformed_register_names_the_file_and_the_key(tmp_path: Path, seeds: str, key: str, words: str) -> None:
    text = (FP / "campaigns" / "nofault.toml").read_text()
    text = re.sub(r"^seeds = .*$", seeds, text, flags=re.M)
    text = text.replace('scenario = "../', f'scenario = "{FP}/').replace('vehicle = "../', f'vehicle = "{FP}/')
    text = text.replace('"../controllers/', f'"{FP}/controllers/')
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(ConfigError) as err:
        load_spec(bad)
    assert str(bad) in str(err.value) and key in str(err.value) and words in str(err.value)
