"""Tuning plans (firmware_params/tuning/*.toml, sitl/campaign/plan.py): the shipped plans load, a bad
plan names the file, the step and the key, and a small plan runs its searches and gate in order."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from sitl.campaign.plan import GateStep, PlanError, TuneStep, load_plan
from sitl.cli import main as sitl_main

REPO = Path(__file__).resolve().parents[1]
PLANS = REPO / "firmware_params" / "tuning"


@pytest.fixture(autouse=True)
def _at_repo_top(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO)  # plan paths are relative to the repository's top, as `make tune` runs them


def test_shipped_plans_load_with_the_command_lines_floats_and_every_gate_follows_its_search() -> None:
    for name in ("rates", "torque"):
        plan = load_plan(PLANS / f"{name}.toml")
        searches = [s for s in plan.steps if isinstance(s, TuneStep)]
        gates = [s for s in plan.steps if isinstance(s, GateStep)]
        assert searches and gates
        for g in gates:
            assert plan.step_names().index(g.candidate) < plan.step_names().index(g.name)
            assert g.runs == 2000 and g.seed == 41
        for s in searches:  # numbers as `--grid KEY=5` gives them, so plan and command share candidates
            assert all(isinstance(v, float) or all(isinstance(x, float) for x in v)
                       for values in s.grid.values() for v in values)
    rates = load_plan(PLANS / "rates.toml")
    yaw = next(s for s in rates.steps if s.name == "rates_ftc_yaw")
    assert isinstance(yaw, TuneStep) and yaw.from_step == "rates_ftc" and yaw.fixed["rates.yaw_yield_from"] == 0.9


@pytest.mark.parametrize(("text", "message"), [
    ("[[step]]\nname = 'a'\nspec = 'firmware_params/campaigns/nofault.toml'\ngrid = {x = [1]}\n",
     "step 'a': give exactly one of gains"),
    ("[[step]]\nname = 'a'\nspec = 'nope.toml'\ngains = 'firmware_params/controllers/paper/pid.toml'\n"
     "grid = {x = [1]}\n", "step 'a'.spec: nope.toml does not exist"),
    ("[[step]]\nname = 'a'\nspec = 'firmware_params/campaigns/nofault.toml'\nfrom = 'b'\ngrid = {x = [1]}\n",
     "step 'a'.from: 'b' is not an earlier step"),
    ("[[step]]\nname = 'g'\nkind = 'gate'\nspecs = ['firmware_params/campaigns/nofault.toml']\ncandidate = 'a'\n"
     "runs = 10\nseed = 1\npath = 'rates'\n", "step 'g'.candidate: 'a' is not an earlier search step"),
    ("[[step]]\nname = 'a'\nkind = 'search'\n", "step 'a'.kind: expected one of tune, gate"),
    ("[[step]]\nname = 'a'\nspec = 'firmware_params/campaigns/nofault.toml'\n"
     "gains = 'firmware_params/controllers/paper/pid.toml'\ngrid = {x = [1]}\nrnus = 3\n", "unknown keys ['rnus']"),
    ("[defaults]\nworkers = 2\n", "[defaults]: unknown keys ['workers']"),
])
def test_a_bad_plan_is_refused_naming_the_file_the_step_and_the_key(tmp_path: Path, text: str,
                                                                    message: str) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(PlanError) as err:
        load_plan(bad)
    assert str(bad) in str(err.value) and message in str(err.value)


def test_a_small_plan_searches_then_searches_from_the_best_then_gates_the_winner(tmp_path: Path) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text("""
[defaults]
runs = 3
path = "rates"
[sets.quiet_heading]
"rates.yaw_yield_from" = 0.9
[[step]]
name = "first"
spec = "firmware_params/campaigns/nofault.toml"
gains = "firmware_params/controllers/rates/pid_paper_c1_8.toml"
grid = { "rates.c1_fraction" = [0.28, 0.34] }
[[step]]
name = "second"
spec = "firmware_params/campaigns/nofault.toml"
from = "first"
use = ["quiet_heading"]
grid = { "rates.c1_yaw" = [0.5, 2.8] }
[[step]]
name = "gate"
kind = "gate"
specs = ["firmware_params/campaigns/nofault.toml"]
candidate = "second"
runs = 3
seed = 5
path = "rates"
""")
    out = tmp_path / "out"
    workers = str(min(2, os.cpu_count() or 1))
    assert sitl_main(["campaign", "tune", "--plan", str(plan), "--out", str(out), "--quiet",
                      "--workers", workers]) == 0
    first = json.loads((out / "first" / "tune.json").read_text())
    second = json.loads((out / "second" / "tune.json").read_text())
    assert len(first["points"]) == 2 and first["runs"] == 3
    assert second["base"] == str(out / "first" / "best.toml")
    assert second["set"] == {"rates.yaw_yield_from": 0.9}
    assert (out / "gate" / "gate.json").exists()
    # the same plan again flies nothing new and ends the same way (every step resumes)
    assert sitl_main(["campaign", "tune", "--plan", str(plan), "--out", str(out), "--quiet",
                      "--workers", workers, "--only", "second"]) == 0
    assert json.loads((out / "second" / "tune.json").read_text())["best"] == second["best"]


def test_tune_without_a_plan_needs_a_spec_gains_and_a_grid(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert sitl_main(["campaign", "tune", "--out", str(tmp_path)]) == 2
    assert "--plan FILE" in capsys.readouterr().err
