"""The paper's experiments, reproduced in-process: the numbers the issue demands."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from companion.control.gains import CONTROLLERS_DIR
from companion.vehicle import VehicleModel
from sitl.harness.experiment import compare, load_controller_set, reductions
from sitl.scenario import load_scenario, paper_case_path


@pytest.fixture(scope="module")
def paper_results(vehicle: VehicleModel):
    gains = load_controller_set(None, None)
    return {case: compare(vehicle, load_scenario(paper_case_path(case)), gains) for case in range(4)}


@pytest.fixture(scope="module")
def tuned_results(vehicle: VehicleModel):
    gains = load_controller_set(None, CONTROLLERS_DIR / "paper/ftc_tuned.toml")
    return {case: compare(vehicle, load_scenario(paper_case_path(case)), gains, record=(case == 0))
            for case in range(4)}


def test_no_fault_tracking_below_2cm(paper_results) -> None:
    for name, r in paper_results[0].items():
        assert not r.diverged
        assert max(r.rmse_m) < 0.02, name


@pytest.mark.parametrize("case", [1, 2, 3])
def test_ftc_beats_pid_and_ntsm_on_every_axis(paper_results, case: int) -> None:
    res = paper_results[case]
    for i in range(3):
        assert res["ftc"].rmse_m[i] < res["pid"].rmse_m[i]
        assert res["ftc"].rmse_m[i] < res["ntsm"].rmse_m[i]


@pytest.mark.parametrize("case, xy_min", [(1, 40.0), (2, 20.0), (3, 40.0)])
def test_ftc_rmse_reduction_thresholds(paper_results, case: int, xy_min: float) -> None:
    red = reductions(paper_results[case])["ftc"]["rmse"]
    assert red[2] >= 75.0
    assert red[0] >= xy_min and red[1] >= xy_min


def test_matches_the_independent_implementation_within_a_few_mm(paper_results) -> None:
    # docs/design/control.md 4.8, RMSE in mm (x/y/z): implementations of the same spec must agree
    ref = {1: {"pid": (24.3, 20.1, 72.4), "ntsm": (35.1, 29.6, 116.0), "ftc": (10.0, 6.3, 7.6)},
           2: {"pid": (14.5, 10.9, 30.6), "ntsm": (20.2, 15.6, 45.8), "ftc": (10.3, 6.1, 6.4)},
           3: {"pid": (27.1, 24.3, 84.3), "ntsm": (39.7, 36.2, 142.1), "ftc": (9.2, 5.2, 6.3)}}
    for case, rows in ref.items():
        for name, mm in rows.items():
            got = paper_results[case][name].rmse_m
            for i in range(3):
                assert abs(got[i] * 1000 - mm[i]) < 1.0, (case, name, i)


def test_ntsm_is_worse_than_pid_with_the_paper_gains(paper_results) -> None:
    # the paper reports NTSM slightly better; with the spec's units it is 40-70 % worse (4.8)
    for case in (1, 2, 3):
        red = reductions(paper_results[case])["ntsm"]["rmse"]
        assert all(r < -20.0 for r in red)


def test_fault_estimates_stay_inside_projection_bounds(paper_results) -> None:
    for case in (1, 3):
        r = paper_results[case]["ftc"]
        assert all(0.3 - 1e-12 <= x <= 1.0 for x in r.final_rho_hat)
        assert abs(r.final_b_hat[0]) <= 10.0 and all(abs(b) <= 1.0 for b in r.final_b_hat[1:])
    # the thrust-channel estimate finds the loss in Case 1 (truth 0.75), drifting below it
    assert paper_results[1]["ftc"].final_rho_hat[0] < 0.8


PAPER = {1: (61.51, 55.45, 91.75), 2: (42.76, 50.88, 91.41), 3: (53.13, 43.62, 78.78)}


@pytest.mark.parametrize("case", [1, 2, 3])
def test_tuned_ftc_reaches_the_papers_own_reductions(tuned_results, case: int) -> None:
    red = reductions(tuned_results[case])["ftc"]["rmse"]
    for i in range(3):
        assert red[i] >= PAPER[case][i]


def test_tuned_ftc_no_worse_than_pid_without_faults_and_rho_stays_near_1(tuned_results) -> None:
    res = tuned_results[0]
    for i in range(3):
        assert res["ftc"].rmse_m[i] <= res["pid"].rmse_m[i]
    s = res["ftc"].series
    worst = max(max(abs(1.0 - x) for x in s[f"rho{i}_hat"]) for i in range(1, 5))
    assert worst < 0.05


def test_a_diverging_run_is_reported_with_its_time(vehicle: VehicleModel) -> None:
    # the paper's torque-unit PID under real rotor limits and motor lag diverges (docs/design/control.md 5.2.8)
    res = compare(vehicle, load_scenario(paper_case_path(1)), {"pid": load_controller_set(None, None)["pid"]},
                  fault_model="rotor")["pid"]
    assert res.diverged and 0.0 < res.diverged_at_s < 5.0


def test_experiment_cli_json_contract() -> None:
    out = subprocess.run([sys.executable, "-m", "sitl.cli", "experiment", "paper", "--case", "2", "--json"],
                         capture_output=True, text=True, timeout=120, check=True)
    data = json.loads(out.stdout)
    assert data["case"] == 2 and data["duration_s"] == 5.0 and data["fault_onset_s"] == 1.0
    assert data["fault_model"] == "paper"
    assert set(data["controllers"]) == {"pid", "ntsm", "ftc"}
    for c in data["controllers"].values():
        assert len(c["rmse_m"]) == 3 and len(c["mae_m"]) == 3
    assert len(data["reduction_vs_pid_pct"]["ftc"]["rmse"]) == 3
    assert data["paper_reduction_vs_pid_pct"]["ftc"]["rmse"] == [42.76, 50.88, 91.41]


def test_experiment_cli_writes_csv(tmp_path) -> None:
    subprocess.run([sys.executable, "-m", "sitl.cli", "experiment", "paper", "--case", "0", "--csv",
                    str(tmp_path)], capture_output=True, text=True, timeout=120, check=True)
    lines = (tmp_path / "nofault_ftc.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert {"t", "ex", "rho1_hat", "dist_az", "z3_pz", "arm_fx"} <= set(header)
    assert len(lines) == 5001


@pytest.mark.parametrize("case", [0, 1, 2, 3])
def test_ftc_rotor_gains_fly_real_rotors_and_beat_both_baselines(vehicle: VehicleModel, case: int) -> None:
    """torque/ftc_real_rotors.toml on the rotor fault model (10 N rotors, 30 ms lag, coupled arm) against NTSM
    (paper gains) and torque/pid_slow_motors.toml (PID with attitude gains re-tuned for the motors; the
    paper-gain PID diverges there, as docs/design/control.md 1.11 predicts). Measured RMSE x/y/z mm, FTC |
    NTSM | pid_torque_slow_motors: Case 0 7.6/3.1/9.5 | 14.4/10.6/7.4 | 8.3/7.4/6.8; Case 1 19.8/12.8/16.1 |
    25.9/32.6/124.6 | 22.1/21.3/77.3; Case 2 9.4/5.7/10.5 | 21.8/19.1/49.5 | 13.0/12.3/32.4;
    Case 3 (rotor mapping in case3.toml) 15.5/10.2/12.4 | 23.5/33.1/110.7 | 17.8/21.1/65.7."""
    from companion.control.gains import load_gains

    gains = load_controller_set(None, CONTROLLERS_DIR / "torque/ftc_real_rotors.toml")
    gains["pid"] = load_gains(CONTROLLERS_DIR / "torque/pid_slow_motors.toml")
    res = compare(vehicle, load_scenario(paper_case_path(case)), gains, fault_model="rotor")
    assert not any(r.diverged for r in res.values()), {k: r.diverged_at_s for k, r in res.items()}
    ftc, ntsm, pid = res["ftc"].rmse_m, res["ntsm"].rmse_m, res["pid"].rmse_m
    assert max(ftc) < 0.025, ftc
    if case == 0:  # no fault: better on x/y, not on z (9.5 mm against 6.8 / 7.4)
        assert ftc[0] < min(ntsm[0], pid[0]) and ftc[1] < min(ntsm[1], pid[1])
        assert ftc[2] < 0.012
    else:  # every fault case: better than both baselines on every axis, z by 3-5x
        assert all(f < min(n, p) for f, n, p in zip(ftc, ntsm, pid, strict=True)), (ftc, ntsm, pid)
        assert ftc[2] < 0.4 * min(ntsm[2], pid[2])


def test_reductions_against_another_baseline_when_the_paper_pid_diverges(vehicle: VehicleModel) -> None:
    """`sitl experiment paper --baseline pid_torque_slow_motors`: on real rotors the paper-gain PID diverges, so
    its reductions are null; against the re-tuned PID row they exist (and the FTC's are positive)."""
    from companion.control.gains import load_gains
    from sitl.harness.report import comparison_json

    gains = load_controller_set(None, CONTROLLERS_DIR / "torque/ftc_real_rotors.toml")
    gains["pid_torque_slow_motors"] = load_gains(CONTROLLERS_DIR / "torque/pid_slow_motors.toml")
    sc = load_scenario(paper_case_path(1))
    res = compare(vehicle, sc, gains, fault_model="rotor")
    j = comparison_json(1, sc, "rotor", res, baseline="pid_torque_slow_motors")
    assert res["pid"].diverged and j["reduction_vs_pid_pct"]["ftc"]["rmse"] == [None, None, None]
    assert j["baseline"] == "pid_torque_slow_motors"
    assert all(x > 5.0 for x in j["reduction_vs_baseline_pct"]["ftc"]["rmse"])  # measured 10/40/79 %
    assert "pid_torque_slow_motors" not in j["reduction_vs_baseline_pct"]
