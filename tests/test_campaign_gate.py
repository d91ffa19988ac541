"""``sitl campaign gate``, the shipping rule of a tuned gain file: the paired survival difference,
Tango's 95 % score interval, the verdict against the margin, and the command on a small campaign."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from sitl.campaign.execute import CampaignOptions
from sitl.campaign.gate import (
    Z95,
    GateError,
    decide,
    gate,
    paired_losses,
    survival_difference,
    tango_interval,
    tango_score,
)
from sitl.campaign.spec import load_spec
from sitl.cli import main

FP = Path(__file__).resolve().parents[1] / "firmware_params"


def test_tango_interval_without_discordant_runs_is_the_closed_form_and_not_degenerate() -> None:
    """(0, 0, n): the score statistic is -sqrt(n d / (1 - d)) for d > 0, so the interval is
    +-z^2 / (n + z^2): +-0.00192 on 2,000 runs, +-0.0126 on 300. Never [0, 0]."""
    z2 = Z95 ** 2
    for n in (300, 2000):
        r = survival_difference(0, 0, n)
        assert r["difference"] == 0.0 and r["mcnemar_p"] == 1.0
        assert r["ci95"] == pytest.approx([-z2 / (n + z2), z2 / (n + z2)], abs=1e-5)


def test_nine_runs_lost_by_the_candidate_alone_in_2000_are_refused_at_the_margin() -> None:
    """(9, 0, 2000): difference -0.0045, McNemar p 0.0039; Tango's interval [-0.0085, -0.0024] reaches
    below -0.005, so the gate refuses (the conditional interval it replaced passed it). (10, 0, 2000)
    and (51, 0, 1451) are refused too; an equal 5 against 5 is +-0.0036 and passes."""
    nine = survival_difference(9, 0, 2000)
    assert nine["difference"] == -0.0045 and nine["mcnemar_p"] == pytest.approx(0.0039, abs=1e-4)
    assert nine["ci95"] == pytest.approx([-0.00853, -0.00237], abs=2e-5)
    counts = {"runs": 2000, "candidate_lost": 9, "incumbent_lost": 0, "candidate_alone_lost": 9,
              "incumbent_alone_lost": 0}
    assert not decide(counts, margin=0.005)["passes"]
    assert not decide({**counts, "candidate_lost": 10, "candidate_alone_lost": 10}, margin=0.005)["passes"]
    even = survival_difference(5, 5, 2000)
    assert even["ci95"] == pytest.approx([-0.00364, 0.00364], abs=2e-5)
    assert decide({**counts, "candidate_lost": 5, "incumbent_lost": 5, "candidate_alone_lost": 5,
                   "incumbent_alone_lost": 5}, margin=0.005)["passes"]
    assert survival_difference(0, 9, 2000)["ci95"] == pytest.approx([0.00237, 0.00853], abs=2e-5)  # mirror
    with pytest.raises(GateError, match="no paired difference"):
        survival_difference(3, 2, 4)


def test_tango_score_uses_the_restricted_maximum_likelihood_of_the_nuisance_cell() -> None:
    """At a hypothesised difference the closed-form q21 equals the numerical maximum of the paired
    multinomial likelihood under that difference, and the score is 0 at the observed difference."""
    from scipy.optimize import minimize_scalar

    b_t, c_t, n = 7, 19, 400  # first file survived alone in 7 runs, the second in 19
    for delta in (-0.05, -0.02, 0.01):
        def nll(q: float, delta: float = delta) -> float:
            return -(b_t * math.log(q + delta) + c_t * math.log(q) + (n - b_t - c_t) * math.log(1 - 2 * q - delta))
        res = minimize_scalar(nll, bounds=(max(0.0, -delta) + 1e-9, (1 - delta) / 2 - 1e-9), method="bounded",
                              options={"xatol": 1e-12})
        var = n * (2 * res.x + delta * (1 - delta))
        assert tango_score(b_t, c_t, n, delta) == pytest.approx((b_t - c_t - n * delta) / math.sqrt(var), rel=1e-5)
    assert tango_score(b_t, c_t, n, (b_t - c_t) / n) == pytest.approx(0.0, abs=1e-12)
    lo, hi = tango_interval(b_t, c_t, n)
    assert tango_score(b_t, c_t, n, lo) == pytest.approx(Z95, abs=1e-6)
    assert tango_score(b_t, c_t, n, hi) == pytest.approx(-Z95, abs=1e-6)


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


def test_a_flown_gate_refuses_a_degraded_file_and_keeps_the_incumbent(tmp_path: Path) -> None:
    """The paper-gain PID on the torque path (attitude gains faster than the 30 ms motors: it does not
    track the helix) as the candidate against the tuned torque PID, 12 nofault runs at seed 5: the
    candidate alone loses 8 (measured; asserted >= 6: then the interval ends below -0.13), and the
    incumbent ships. An equal
    copy over the same 12 runs is refused too: 12 runs cannot show a loss below 0.005."""
    incumbent = FP / "controllers" / "torque/pid_tuned.toml"
    degraded = tmp_path / "pid_paper_on_torque.toml"
    degraded.write_text((FP / "controllers" / "paper/pid.toml").read_text()
                        .replace('name = "pid"', 'name = "pid_paper_on_torque"'))
    spec = load_spec(FP / "campaigns" / "nofault.toml")
    res = gate([spec], degraded, incumbent, tmp_path / "g", CampaignOptions(runs=12, seed=5, path="torque"))
    v = res["campaigns"]["nofault"]
    assert v["runs"] == 12 and v["candidate_alone_lost"] >= 6 and v["incumbent_alone_lost"] == 0
    assert v["ci95"][1] < -0.13 and not v["passes"] and res["ships"] == "incumbent"
    assert (tmp_path / "g" / "ship.toml").read_text() == incumbent.read_text()
    copy = tmp_path / "pid_copy.toml"
    copy.write_text(incumbent.read_text().replace('name = "pid_torque_tuned"', 'name = "pid_copy"'))
    same = gate([spec], copy, incumbent, tmp_path / "h", CampaignOptions(runs=12, seed=5, path="torque"))
    assert same["campaigns"]["nofault"]["difference"] == 0.0 and same["ships"] == "incumbent"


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
