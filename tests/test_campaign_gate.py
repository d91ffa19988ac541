"""``sitl campaign gate``, the shipping rule of a tuned gain file: the paired survival difference,
its conditional 95 % interval, the verdict against the margin, and the command on a small campaign."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from sitl.campaign.execute import CampaignOptions
from sitl.campaign.gate import GateError, decide, gate, paired_losses, survival_difference
from sitl.campaign.spec import load_spec
from sitl.cli import main

FP = Path(__file__).resolve().parents[1] / "firmware_params"


def test_survival_difference_is_zero_without_discordant_runs_and_symmetric_when_they_balance() -> None:
    assert survival_difference(0, 0, 300) == {"difference": 0.0, "ci95": [0.0, 0.0], "mcnemar_p": 1.0}
    # 5 lost by each alone of 2,000: Wilson of 5/10 is 0.2366-0.7634, so (10/2000)(1 - 2p) = +-0.00263
    even = survival_difference(5, 5, 2000)
    assert even["difference"] == 0.0 and even["mcnemar_p"] == 1.0
    assert even["ci95"] == pytest.approx([-0.00263, 0.00263], abs=2e-5)


def test_survival_difference_of_a_candidate_that_alone_loses_51_of_1451_excludes_zero() -> None:
    """The tuned PID's yaw winner against its incumbent on rotor_faults at seed 41 (measured on
    2026-12-17): Wilson of 51/51 is 0.930-1, so the interval is (51/1451)(1 - 2p) = -0.0351..-0.0302."""
    r = survival_difference(51, 0, 1451)
    assert r["difference"] == pytest.approx(-51 / 1451, abs=1e-5)
    assert r["ci95"] == pytest.approx([-0.03515, -0.03024], abs=2e-5)
    assert r["mcnemar_p"] < 1e-10
    with pytest.raises(GateError, match="no paired difference"):
        survival_difference(3, 2, 4)


def _rec(run: int, ctrl: str, survived: bool, feasible: bool = True, **extra: Any) -> dict[str, Any]:
    return {"run": run, "controller": ctrl, "survived": survived, "feasible": feasible, **extra}


def test_paired_losses_count_only_runs_both_flew_and_both_could_survive() -> None:
    recs = [_rec(0, "c", True), _rec(0, "i", False),                      # incumbent alone lost
            _rec(1, "c", False), _rec(1, "i", True),                      # candidate alone lost
            _rec(2, "c", False), _rec(2, "i", True),                      # candidate alone lost
            _rec(3, "c", False), _rec(3, "i", False),                     # both lost: not discordant
            _rec(4, "c", False, feasible=False), _rec(4, "i", True),      # infeasible: left out
            _rec(5, "c", False, error="boom"), _rec(5, "i", True),        # an errored run: left out
            _rec(6, "c", True)]                                           # flown by one only: left out
    counts = paired_losses(recs, "c", "i")
    assert counts == {"runs": 4, "candidate_lost": 3, "incumbent_lost": 2,
                      "candidate_alone_lost": 2, "incumbent_alone_lost": 1}
    verdict = decide(counts, margin=0.005)
    # 2 of 3 discordant against the candidate over only 4 runs: an interval far below -0.005
    assert verdict["difference"] == -0.25 and not verdict["passes"]
    assert decide({**counts, "runs": 4000}, margin=0.005)["passes"]  # the same 3 runs in 4,000 pass
    with pytest.raises(GateError, match="no run feasible"):
        decide({**counts, "runs": 0}, margin=0.005)


def test_gate_ships_a_candidate_that_flies_like_its_incumbent_and_writes_its_file(tmp_path: Path) -> None:
    incumbent = FP / "controllers" / "torque/pid_tuned.toml"
    text = incumbent.read_text().replace('name = "pid_torque_tuned"', 'name = "pid_rotor_copy"')
    candidate = tmp_path / "pid_rotor_copy.toml"
    candidate.write_text(text)
    spec = load_spec(FP / "campaigns" / "nofault.toml")
    res = gate([spec], candidate, incumbent, tmp_path / "g", CampaignOptions(runs=3, seed=5, path="torque"))
    v = res["campaigns"]["nofault"]
    assert v["runs"] == 3 and v["candidate_alone_lost"] == v["incumbent_alone_lost"] == 0
    assert v["passes"] and res["ships"] == "candidate"
    assert (tmp_path / "g" / "ship.toml").read_text() == text
    assert (tmp_path / "g" / "gate.json").exists()


def test_gate_command_refuses_two_different_files_with_one_controller_name(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = FP / "controllers" / "torque/pid_tuned.toml"
    other = tmp_path / "other.toml"
    other.write_text(f.read_text().replace("[position]", "[position]\n# a changed file", 1))
    rc = main(["campaign", "gate", str(FP / "campaigns" / "nofault.toml"), "--candidate", str(other),
               "--incumbent", str(f), "--path", "torque", "--runs", "2", "--out", str(tmp_path / "g")])
    assert rc == 2
    assert "both name their controller 'pid_torque_tuned'" in capsys.readouterr().err


def test_gate_ships_a_winner_that_is_its_own_starting_point_without_flying(tmp_path: Path) -> None:
    f = FP / "controllers" / "torque/ntsm_tuned.toml"
    rc = main(["campaign", "gate", str(FP / "campaigns" / "nofault.toml"), "--candidate", str(f),
               "--incumbent", str(f), "--path", "torque", "--runs", "2", "--out", str(tmp_path / "g")])
    assert rc == 0
    res = json.loads((tmp_path / "g" / "gate.json").read_text())
    assert res["ships"] == "candidate" and res["campaigns"] == {} and not (tmp_path / "g" / "nofault").exists()
    assert (tmp_path / "g" / "ship.toml").read_bytes() == f.read_bytes()


def test_tune_names_the_grid_point_that_repeats_the_base_file_as_its_incumbent(tmp_path: Path) -> None:
    from companion.control.gains import CONTROLLERS_DIR
    from sitl.campaign.tune import incumbent_point, parse_grid, write_candidates

    base = CONTROLLERS_DIR / "torque/ntsm_tuned.toml"  # attitude b1 100 (a scalar: every axis), yaw gamma 25
    veh = FP / "vehicles" / "aerial_manipulator_px4mix.toml"
    pts = write_candidates(base, parse_grid(["attitude.b1[2]=30,100", "attitude.gamma[2]=4,25"]), tmp_path, veh)
    start = incumbent_point(base, pts)
    assert start is not None and start["values"] == {"attitude.b1[2]": 100.0, "attitude.gamma[2]": 25.0}
    assert incumbent_point(base, [p for p in pts if p is not start]) is None
