"""Campaigns: spec validation, seeded sampling, feasibility, the run records, statistics,
resume after an interruption, executor equality, the rates path over MAVLink against in process."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from companion import jit
from companion.config import ConfigError
from companion.vehicle import FIRMWARE_PARAMS, load_vehicle
from sitl.campaign.conditions import (
    feasible,
    hold_thrust_to_weight,
    least_thrust_to_weight,
    scaled_vehicle,
    scenario_for,
    thrust_to_weight,
)
from sitl.campaign.execute import CampaignError, CampaignOptions, read_records, run_campaign
from sitl.campaign.files import scenario_toml, vehicle_toml
from sitl.campaign.run import RunTask, prepare, run_task
from sitl.campaign.spec import load_spec
from sitl.campaign.stats import summarize
from sitl.cli import main as sitl_main
from sitl.plant.faults import FaultSchedule, Profile, RotorFault
from sitl.scenario import load_scenario

FP = FIRMWARE_PARAMS
TIMING_KEYS = {"wall_s"}


def write_spec(tmp: Path, body: str = "", campaign: str = "", name: str = "spec.toml",
               controllers: str = '["torque/ftc_real_rotors.toml", "torque/pid_slow_motors.toml"]') -> Path:
    ctrl = ", ".join(f'"{FP / "controllers" / c.strip().strip(chr(34))}"' for c in controllers.strip("[]").split(","))
    text = f"""[campaign]
name = "test"
runs = 4
seed = 7
fault_model = "rotor"
duration_s = 2.0
scenario = "{FP / 'scenarios' / 'nofault.toml'}"
vehicle = "{FP / 'vehicles' / 'aerial_manipulator.toml'}"
controllers = [{ctrl}]
controllers_rates = ["{FP / 'controllers' / 'rates/ftc_thrust_axis_eso.toml'}",
                     "{FP / 'controllers' / 'rates/pid_paper_c1_8.toml'}"]
{campaign}
{body}
"""
    p = tmp / name
    p.write_text(text)
    return p


FAULTS = """
[sample.fault]
kind = {choice = ["none", "loe"], weights = [1, 3]}
rotor = {choice = [1, 2, 3, 4]}
effectiveness = {uniform = [0.6, 0.8]}
onset_s = {uniform = [0.5, 1.0]}
[sample.arm]
phase_rad = {uniform = [0.0, 6.2832]}
"""


@pytest.mark.parametrize(("body", "key", "words"), [
    ("[sample.fault]\nkindd = 'loe'", "sample.fault.kindd", "unknown key"),
    ("[sample.fault]\nkind = {choice = []}", "sample.fault.kind.choice", "non-empty"),
    ("[sample.fault]\nonset_s = {uniform = [2.0, 1.0]}", "sample.fault.onset_s.uniform", "lo <= hi"),
    ("[sample.fault]\neffectiveness = {normal = [0.7, 0.1]}", "sample.fault.effectiveness.clip", "clip"),
    ("[sample.fault]\neffectiveness = 1.5", "sample.fault.effectiveness", "[0, 1]"),
    ("[sample.fault]\nkind = {choice = ['loe', 'melted']}", "sample.fault.kind.choice[1]", "'intermittent'"),
    ("[sample.fault]\nonset_s = {uniform = [1.0, 2.5]}", "sample.fault.onset_s", "before the end"),
    ("[sample.vehicle]\nmax_thrust_scale = {uniform = [0.3, 0.45]}", "sample.vehicle.max_thrust_scale", "hover"),
    ("[sample.wind]\nmean_m_s = {uniform = [0.0, 1.0], weights = [1]}", "sample.wind.mean_m_s", "one of"),
    ("[sample.fault]\nkind = {choice = ['loe'], weights = [0]}", "sample.fault.kind.weights", "positive sum"),
])
def test_bad_spec_names_file_key_and_rule(tmp_path: Path, body: str, key: str, words: str) -> None:
    p = write_spec(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        load_spec(p)
    assert exc.value.path == str(p.resolve())
    assert exc.value.key == key
    assert words in str(exc.value)


def test_paper_fault_model_refuses_per_rotor_kinds(tmp_path: Path) -> None:
    p = write_spec(tmp_path, "[sample.fault]\nkind = 'loe'")
    p.write_text(p.read_text().replace('fault_model = "rotor"', 'fault_model = "paper"'))
    with pytest.raises(ConfigError, match="per-rotor kinds need fault_model = 'rotor'"):
        load_spec(p)


def test_shipped_campaigns_load() -> None:
    names = {load_spec(p).name for p in sorted((FP / "campaigns").glob("*.toml"))}
    assert names == {"paper_cases", "rotor_faults", "nofault", "vehicles", "rotor_loss"}
    assert load_spec(FP / "campaigns" / "nofault.toml").runs >= 300


def test_sampling_depends_on_seed_run_and_key_only(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    again = load_spec(write_spec(tmp_path, FAULTS, name="again.toml"))
    assert [spec.sample(k) for k in range(5)] == [again.sample(k) for k in range(5)]
    assert spec.sample(0) != spec.sample(1)
    # a key added to the spec leaves every other key's draws as they were (one stream per key)
    more = load_spec(write_spec(tmp_path, FAULTS + "amplitude_rad = {uniform = [0.1, 0.9]}\n", name="more.toml"))
    for k in range(5):
        a, b = spec.sample(k), more.sample(k)
        assert {key: a[key] for key in a} == {key: b[key] for key in a}
        assert 0.1 <= b["arm.amplitude_rad"] <= 0.9
    kinds = [spec.sample(k)["fault.kind"] for k in range(400)]
    assert 0.68 < kinds.count("loe") / 400 < 0.82  # weights 1:3 -> 0.75


def test_feasibility_holds_the_weight_with_zero_roll_and_pitch_moment_yaw_free(vehicle) -> None:  # type: ignore[no-untyped-def]
    """Hand cases on the default vehicle (10 N rotors, 2.0 kg: m g = 19.62 N). Zero roll and pitch
    moment on a quad-X make the diagonal pairs equal (T1 = T2, T3 = T4), the yaw moment is free."""
    def hold(*faults: RotorFault, v: Any = vehicle) -> tuple[float, float]:
        return hold_thrust_to_weight(v, FaultSchedule(list(faults)), 5.0, "rotor")

    def ok(*faults: RotorFault, v: Any = vehicle) -> bool:
        return feasible(v, FaultSchedule(list(faults)), 5.0, "rotor")

    at1 = Profile(start_s=1.0)
    assert hold() == pytest.approx((0.0, 40.0 / 19.62), abs=1e-9) and ok()
    # a loss leaves 2 (1 + e) T_max: 31.6 N at e = 0.58, which the zero-torque rule refused (23.2 N)
    assert hold(RotorFault(3, effectiveness=0.58, profile=at1))[1] == pytest.approx(31.6 / 19.62)
    assert ok(RotorFault(3, effectiveness=0.58, profile=at1))
    # a rotor off: its pair partner idles and the other pair carries 20 N, spinning in yaw
    assert hold(RotorFault(2, off=True, profile=at1)) == pytest.approx((0.0, 20.0 / 19.62), abs=1e-9)
    assert ok(RotorFault(2, off=True, profile=at1))
    # ... which a heavier body (2.36 kg, 23.2 N) cannot
    heavy = scaled_vehicle(vehicle, {"vehicle.body_mass_scale": 1.2})
    assert not ok(RotorFault(2, off=True, profile=at1), v=heavy)
    # a rotor stuck at 6 N: its partner matches it (12 N) and the other pair makes up the rest
    assert hold(RotorFault(1, stuck_thrust_n=6.0, profile=at1)) == pytest.approx((12.0 / 19.62, 32.0 / 19.62))
    assert ok(RotorFault(1, stuck_thrust_n=6.0, profile=at1))
    # stuck at 9.9 N: the pair alone gives 19.8 N > m g, the vehicle cannot stop climbing
    assert hold(RotorFault(4, stuck_thrust_n=9.9, profile=at1))[0] == pytest.approx(19.8 / 19.62)
    assert not ok(RotorFault(4, stuck_thrust_n=9.9, profile=at1))
    # two rotors off, one of each pair: nothing holds the weight
    assert not ok(RotorFault(1, off=True, profile=at1), RotorFault(3, off=True, profile=at1))
    assert ok(RotorFault(1, bias_n=-4.5, profile=at1))  # 10 - 4.5 = 5.5 N at most: 31 N
    # the zero-torque margins stay in the records beside the rule: 4 x 6 N for the stuck rotor
    stuck = FaultSchedule([RotorFault(1, stuck_thrust_n=6.0, profile=at1)])
    assert thrust_to_weight(vehicle, stuck, 5.0, "rotor") == pytest.approx(24.0 / 19.62)
    assert least_thrust_to_weight(vehicle, stuck, 5.0, "rotor") == pytest.approx(24.0 / 19.62)
    assert thrust_to_weight(vehicle, FaultSchedule(), 5.0, "rotor") == pytest.approx(40.0 / 19.62)


def test_the_collective_range_on_the_moment_free_plane_equals_highs_on_random_bounds(vehicle) -> None:  # type: ignore[no-untyped-def]
    """The vertex enumeration of ``collective_range_on_plane`` against scipy's linprog (HiGHS) on 200
    random rotor bounds of the default vehicle's allocation rows, empty polygons included."""
    from scipy.optimize import linprog

    from companion.control.allocation import QuadXAllocator
    from sitl.campaign.conditions import collective_range_on_plane

    B = np.asarray(QuadXAllocator(vehicle).B, dtype=float)
    rng = np.random.default_rng(11)
    empty = 0
    for _ in range(200):
        lo = rng.uniform(0.0, 6.0, 4)
        bounds = [(float(a), float(a + w)) for a, w in zip(lo, rng.uniform(0.0, 6.0, 4), strict=True)]
        got = collective_range_on_plane(B[0], B[1:3], np.zeros(2), bounds)
        ref = [linprog(sg * B[0], A_eq=B[1:3], b_eq=np.zeros(2), bounds=bounds, method="highs") for sg in (1, -1)]
        if ref[0].status != 0:
            empty += 1
            assert got == (math.inf, -math.inf)
            continue
        assert got == pytest.approx((ref[0].fun, -ref[1].fun), abs=1e-7)
    assert 0 < empty < 200


def test_vehicle_and_scenario_files_round_trip(tmp_path: Path, vehicle) -> None:  # type: ignore[no-untyped-def]
    c = {"vehicle.body_mass_scale": 1.2, "vehicle.link_length_scale": 1.3, "vehicle.max_thrust_scale": 1.4,
         "vehicle.motor_time_constant_s": 0.02, "fault.kind": "intermittent", "fault.rotor": 3,
         "fault.effectiveness": 0.6, "fault.onset_s": 1.5, "arm.phase_rad": 2.0, "wind.mean_m_s": 2.0,
         "wind.gust_m_s": 0.5, "wind.direction_rad": 1.0}
    v = scaled_vehicle(vehicle, c)
    (tmp_path / "v.toml").write_text(vehicle_toml(v))
    back = load_vehicle(tmp_path / "v.toml")
    assert back.rotors == v.rotors and back.arm == v.arm and back.inertia_kg_m2 == v.inertia_kg_m2
    assert back.total_mass_kg == pytest.approx(1.8 * 1.2 + 0.2)
    s = scenario_for(load_scenario(FP / "scenarios" / "nofault.toml"), c, 6.0, "rotor", 5, 5.0)
    (tmp_path / "s.toml").write_text(scenario_toml(s))
    sb = load_scenario(tmp_path / "s.toml")
    assert (sb.rotor_faults, sb.arm_motion, sb.duration_s, sb.trajectory) == (s.rotor_faults, s.arm_motion, 6.0,
                                                                              s.trajectory)
    assert sb.wind.force(3.3) == s.wind.force(3.3)
    assert math.hypot(*s.wind.force_n[:2]) == pytest.approx(0.1 * 2.0 ** 2)


def _task(path: str, controllers: tuple[str, ...], duration_s: float = 4.0, **cond: object) -> RunTask:
    return RunTask(0, dict(cond), str(FP / "scenarios" / "nofault.toml"),
                   str(FP / "vehicles" / "aerial_manipulator.toml"),
                   tuple(str(FP / "controllers" / c) for c in controllers), "rotor", path, duration_s, 1.0,
                   "sampled", 1)


def test_torque_path_record_the_paper_gain_pid_is_lost_on_rotors() -> None:
    ftc, pid = run_task(_task("torque", ("torque/ftc_real_rotors.toml", "paper/pid.toml"), **{"fault.kind": "none"}))
    # measured: ftc_torque_real_rotors 7.4/3.0/9.1 mm; the paper-gain PID (faster than the 30 ms motors) tilts past
    # 60 deg at 2.255 s
    assert ftc["survived"] and ftc["feasible"] and max(ftc["rmse_m"]) < 0.0101
    assert not pid["survived"] and pid["diverged_reason"] == "tilt" and pid["t_diverged_s"] == pytest.approx(2.255)
    assert ftc["alarms"] == [] and len(ftc["rho_hat_final"]) == 4 and ftc["steps"] == 4000


def test_rates_path_finds_the_rotor() -> None:
    ftc, = run_task(_task("rates", ("rates/ftc_world_eso.toml",), 7.0, **{"fault.kind": "loe", "fault.rotor": 2,
                                                                "fault.effectiveness": 0.7, "fault.onset_s": 3.5}))
    # measured (box_ls_track, the default): alarm on rotor 2 about 1 s after the onset, rotor 2 at
    # 0.673 three seconds after it (truth 0.7; box_ls: 0.685); RMSE 25.9/26.9/25.6 mm over PX4's
    # filtered gyro and 333 Hz rate loop (18-20 mm on true rates at 1 kHz): bound +15 %
    assert ftc["survived"] and max(ftc["rmse_m"]) < 0.031
    assert ftc["alarms"][0]["rotor"] == 2 and 3.5 < ftc["alarms"][0]["t_s"] < 4.8
    assert ftc["rho_hat_after_onset"] == pytest.approx(0.7, abs=0.035)


def test_a_fault_inside_the_calibration_window_is_partly_absorbed_by_box_ls_only() -> None:
    """docs/design/control.md 2.7's stated limit: box_ls learns its common-mode scale 1.5-3 s into the flight, so
    a loss already present then is partly taken for a scale error (measured: 0.797 for truth 0.70,
    alarm at 3.02 s, right after the warm-up); the rotor is still named. box_ls_track, which tracks
    the common mode on a healthy rotor, reads 0.709 and alarms about 1 s after the onset."""
    cond = {"fault.kind": "loe", "fault.rotor": 2, "fault.effectiveness": 0.7, "fault.onset_s": 1.0}
    task = _task("rates", ("rates/ftc_world_eso.toml",), 7.0, **cond)
    window, = run_task(dataclasses.replace(task, estimator="box_ls"))
    track, = run_task(dataclasses.replace(task, estimator="box_ls_track"))
    assert window["alarms"][0]["rotor"] == 2 and track["alarms"][0]["rotor"] == 2
    assert 0.77 < window["rho_hat_after_onset"] < 0.83 and window["alarms"][0]["t_s"] > 2.9
    assert track["rho_hat_after_onset"] == pytest.approx(0.7, abs=0.025) and track["alarms"][0]["t_s"] < 2.3


def _records(records: list[dict]) -> list[dict]:  # type: ignore[type-arg]
    return sorted(({k: v for k, v in r.items() if k not in TIMING_KEYS} for r in records),
                  key=lambda r: (r["run"], r["controller"]))


def test_summary_statistics_on_a_hand_made_runs_jsonl(tmp_path: Path) -> None:
    def rec(run: int, ctrl: str, rmse: list[float], survived: bool = True, kind: str = "loe",
            alarms: tuple[tuple[int, float], ...] = (), feasible: bool = True, rho: float | None = None) -> dict:  # type: ignore[type-arg]
        return {"run": run, "controller": ctrl, "feasible": feasible, "survived": survived, "rmse_m": rmse,
                "mae_m": [2 * x for x in rmse], "fault_onset_s": 1.0 if kind != "none" else None,
                "conditions": {"fault.kind": kind, "fault.rotor": 2, "fault.effectiveness": 0.6},
                "alarms": [{"rotor": a, "t_s": t} for a, t in alarms], "rho_hat_after_onset": rho}

    records = [
        rec(0, "a", [0.01, 0.02, 0.03], alarms=((2, 1.5),), rho=0.62), rec(0, "b", [0.02, 0.01, 0.06]),
        rec(1, "a", [0.01, 0.01, 0.01], alarms=((3, 2.0),)), rec(1, "b", [0.03, 0.03, 0.03]),
        rec(2, "a", [0.05, 0.05, 0.05], survived=False), rec(2, "b", [0.01, 0.01, 0.01]),
        rec(3, "a", [0.01, 0.01, 0.01], kind="none", alarms=((1, 3.0),)), rec(3, "b", [0.02, 0.02, 0.02], kind="none"),
        rec(4, "a", [9.0, 9.0, 9.0], feasible=False), rec(4, "b", [9.0, 9.0, 9.0], feasible=False),
    ]
    f = tmp_path / "runs.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in records) + '{"run": 9, "controller": "a", "feas')  # torn
    assert read_records(f) == records
    s = summarize(read_records(f), {"campaign": "t", "fault_model": "rotor"}, {})
    assert (s["runs"], s["feasible_runs"], s["infeasible_runs"]) == (5, 4, 1)
    assert s["controllers"]["a"]["survival_rate"] == 0.75 and s["controllers"]["b"]["survival_rate"] == 1.0
    # 3 of 4 and 4 of 4: the Wilson 95 % intervals (a textbook case: 3/4 -> 0.3006..0.9544)
    assert (s["controllers"]["a"]["lost"], s["controllers"]["b"]["lost"]) == (1, 0)
    assert s["controllers"]["a"]["survival_ci95"] == [0.3006, 0.9544]
    assert s["controllers"]["b"]["survival_ci95"] == [0.5101, 1.0]
    assert s["controllers"]["a"]["rmse_m_p50"] == [0.01, 0.01, 0.01]
    p = s["paired"]["a_vs_b"]
    assert p["both_survived"] == 3 and p["won_by_surviving"] == {"a": 0, "b": 1}
    assert p["win_rate"] == [1.0, pytest.approx(0.6667), 1.0]
    assert p["win_rate_ci95"] == [[0.4385, 1.0], [0.2077, 0.9385], [0.4385, 1.0]]  # 3/3, 2/3, 3/3
    assert p["median_rmse_ratio"] == [0.5, 0.5, 0.5]
    from sitl.campaign.report import summary_table

    table = summary_table({**s, "path": "torque", "transport": "inprocess"})
    assert "3/4 0.7500 [0.3006, 0.9544]" in table and "4/4 1.0000 [0.5101, 1.0000]" in table
    assert "win rate x/y/z 1.000/0.667/1.000 (95 %: 0.44-1.00, 0.21-0.94, 0.44-1.00)" in table
    e = s["estimator"]["a"]
    assert e["faulted_runs"] == 3
    assert (e["detection_rate"], e["right_rotor_rate"]) == (pytest.approx(0.6667), pytest.approx(0.3333))
    assert e["detection_delay_s_p50"] == 0.5 and e["false_alarm_rate"] == 1.0 and e["no_fault_runs"] == 1
    assert e["rho_abs_error_p50"] == pytest.approx(0.02)


@pytest.mark.parametrize("bounds", [
    [(0.0, 10.0)] * 4,  # healthy: 40 N
    [(0.0, 6.0), (0.0, 10.0), (0.0, 10.0), (0.0, 10.0)],  # a 40 % loss: 24 N
    [(5.0, 5.0), (0.0, 10.0), (0.0, 10.0), (1.0, 10.0)],  # stuck at 5 N
    [(7.0, 7.0), (0.0, 3.0), (0.0, 10.0), (0.0, 10.0)],  # stuck above what another rotor can match: infeasible
])
def test_the_closed_form_max_collective_equals_linprog(bounds: list[tuple[float, float]]) -> None:
    """conditions.max_on_torque_free_line against HiGHS on a quad-X with the arms made unequal (the
    null space is then not (1, 1, 1, 1)), and on a non-zero torque target; measured over the 1475
    programs of the three shipped campaigns: 3e-14 N apart, the same infeasible ones."""
    from scipy.optimize import linprog

    from sitl.campaign.conditions import max_on_torque_free_line

    rows = [[-0.17, 0.19, 0.17, -0.19], [0.17, -0.19, 0.17, -0.19], [0.016, 0.016, -0.016, -0.016]]
    for b in ([0.0, 0.0, 0.0], [0.1, -0.05, 0.01]):
        res = linprog([-1.0] * 4, A_eq=rows, b_eq=b, bounds=bounds, method="highs")
        want = -res.fun if res.status == 0 else -math.inf
        got = max_on_torque_free_line([-1.0] * 4, rows, b, bounds)
        assert got == pytest.approx(want, abs=1e-9) if math.isfinite(want) else got == -math.inf


def test_executors_and_worker_counts_agree_bit_for_bit(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    out = {}
    for name, opts in {"one": CampaignOptions(4, 7, "torque", workers=1, quiet=True),
                       "pool": CampaignOptions(4, 7, "torque", workers=2, quiet=True),
                       "dask": CampaignOptions(4, 7, "torque", workers=2, dask="local", quiet=True)}.items():
        run_campaign(spec, tmp_path / name, opts)
        out[name] = _records(read_records(tmp_path / name / "runs.jsonl"))
    assert len(out["one"]) == 8
    assert out["one"] == out["pool"] == out["dask"]


@pytest.mark.skipif(not jit.available(), reason="numba not installed or AM_NO_JIT set")
@pytest.mark.parametrize("path", ["torque", "rates"])
def test_the_fast_engine_writes_the_scalar_engines_records_on_every_executor(tmp_path: Path, path: str) -> None:
    """The agreement test: the shipped rotor_faults campaign (every controller of the path, every
    fault kind, wind, the arm and the estimator) on the scalar engine and on sitl/fast's kernels, in
    process, in a pool and on Dask. Records are rounded to 1e-6 (m) and 1e-4 (estimates): measured
    equal in all 200 records of a 40-run torque campaign and all 80 of a 16-run rates one, so
    equality is asserted (the torque path flies six controllers since ntsm_torque_tuned joined)."""
    spec = load_spec(FP / "campaigns" / "rotor_faults.toml")
    out = {}
    for name, opts in {"scalar": CampaignOptions(4, 1, path, quiet=True, engine="scalar"),
                       "fast": CampaignOptions(4, 1, path, quiet=True, engine="fast"),
                       "fast_pool": CampaignOptions(4, 1, path, workers=2, quiet=True, engine="fast"),
                       "fast_dask": CampaignOptions(4, 1, path, workers=2, dask="local", quiet=True,
                                                    engine="fast")}.items():
        summary = run_campaign(spec, tmp_path / name, opts)
        assert summary["engine"] == name.split("_")[0]
        out[name] = _records(read_records(tmp_path / name / "runs.jsonl"))
    assert len(out["scalar"]) == 4 * len(spec.controllers_for(path)) >= 20
    assert sum(bool(r["alarms"]) for r in out["scalar"]) >= 5
    # every flight that reached the metrics window carries its heading error (kept equal below too)
    assert all(0.0 <= r["heading_rmse_deg"] <= r["heading_max_deg"] < 180.0 for r in out["scalar"] if r["survived"])
    assert out["scalar"] == out["fast"] == out["fast_pool"] == out["fast_dask"]


def test_an_engine_that_cannot_fly_the_campaign_is_refused_with_the_reason(tmp_path: Path,
                                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    with pytest.raises(CampaignError, match="--engine fast: --transport mavlink flies the real processes"):
        run_campaign(spec, tmp_path / "r", CampaignOptions(1, 7, "rates", quiet=True, engine="fast",
                                                           transport="mavlink"))
    with pytest.raises(CampaignError, match="--engine fast: the fast engine carries the box_ls estimators"):
        run_campaign(spec, tmp_path / "e", CampaignOptions(1, 7, "torque", quiet=True, engine="fast", estimator="rls"))
    monkeypatch.setenv(jit.DISABLE_ENV, "1")
    with pytest.raises(CampaignError, match="--engine fast: numba is disabled"):
        run_campaign(spec, tmp_path / "n", CampaignOptions(1, 7, "torque", quiet=True, engine="fast"))
    assert run_campaign(spec, tmp_path / "a", CampaignOptions(1, 7, "torque", quiet=True, engine="auto"))["engine"] \
        == "scalar"
    assert not any((tmp_path / d).exists() for d in "ren")


def test_the_tuned_rates_ftc_survives_rotor_faults_with_the_stuck_rotors_counted(tmp_path: Path) -> None:
    """Survival on a small campaign of the shipped kind at its reporting seed: the first 100 runs of
    rotor_faults on the rates path, ftc_rates_tuned. Every run is feasible under the hold-the-weight
    rule (a rotor stuck at 3.5-6.5 N is matched by its pair partner), the stuck ones included, which the
    zero-torque rule left out. Measured: 100 feasible, 96 survived; asserted: >= 94."""
    spec = load_spec(FP / "campaigns" / "rotor_faults.toml")
    s = run_campaign(spec, tmp_path / "d", CampaignOptions(100, 1001, "rates", quiet=True,
                                                          controllers=("ftc_rates_tuned",)))
    assert s["seed_use"] == "reporting"
    c = s["controllers"]["ftc_rates_tuned"]
    assert s["feasible_runs"] == 100 and c["survived"] >= 94
    recs = read_records(tmp_path / "d" / "runs.jsonl")
    stuck = [r for r in recs if r["conditions"]["fault.kind"] == "stuck"]
    assert stuck and all(r["feasible"] for r in stuck)
    # the zero-torque margins the records keep: such a rotor leaves no zero-torque hover
    assert all(r["least_thrust_to_weight"] > 1.0 for r in stuck if r["thrust_to_weight"] >= 1.2)
    assert all(r["hold_min_thrust_to_weight"] <= 1.0 <= r["hold_max_thrust_to_weight"] for r in stuck)


def _shipped_file(name: str) -> Path:
    """The shipped gain file whose [controller] name is ``name``."""
    found = [p for p in sorted((FP / "controllers").glob("*/*.toml")) if f'name = "{name}"' in p.read_text()]
    assert len(found) == 1, (name, found)
    return found[0]


def _with_variants(tmp_path: Path, gains: Sequence[str], campaign: str, path: str, edits: Sequence[tuple[str, str]],
                   suffix: str) -> Any:
    """The campaign flying each shipped ``gains`` file and a copy of it with the text ``edits``
    (old, new) applied, named ``<gains>_<suffix>``, on ``path``."""
    files: list[Path] = []
    for name in gains:
        text = _shipped_file(name).read_text()
        for old, new in (*edits, (f'name = "{name}"', f'name = "{name}_{suffix}"')):
            assert old in text, (name, old)
            text = text.replace(old, new)
        copy = tmp_path / f"{name}_{suffix}.toml"
        copy.write_text(text)
        files += [_shipped_file(name), copy]
    spec = load_spec(FP / "campaigns" / f"{campaign}.toml")
    return dataclasses.replace(spec, controllers_rates=tuple(files)) if path == "rates" else \
        dataclasses.replace(spec, controllers=tuple(files))


def _with_schedule_off(tmp_path: Path, gains: str, campaign: str, path: str) -> tuple[Any, str]:
    """The campaign flying the shipped ``gains`` file and a copy of it with the authority schedule
    off (exponent 0, named ``<gains>_off``) on ``path``; returns (spec, the copy's name)."""
    return _with_variants(tmp_path, (gains,), campaign, path, (("exponent = 2.0", "exponent = 0.0"),), "off"), \
        f"{gains}_off"


RATES_PAIR = ("ftc_rates_tuned", "pid_rates_tuned")


def _survived(s: dict[str, Any], name: str) -> int:
    return int(s["controllers"][name]["survived"])


def test_on_the_rates_path_the_authority_schedule_keeps_the_pids_vehicles_runs_and_costs_the_ftc_none(
        tmp_path: Path) -> None:
    """The vehicles campaign at its reporting seed (200 runs, all feasible) on the rates path, each
    rates file with its schedule (loaded by the share of the rate demand MC_*RATE_MAX clips) and
    without it. Chosen on the tuning seed 4 (there: ftc_rates_tuned 198 against 198, pid_rates_tuned
    197 against 191). Measured at seed 1004: the FTC 199 against 199, the PID 199 against 191.
    Asserted: the FTC with it >= 198 and not below itself without it; the PID >= 197 against <= 193."""
    spec = _with_variants(tmp_path, RATES_PAIR, "vehicles", "rates", (("exponent = 2.0", "exponent = 0.0"),), "off")
    s = run_campaign(spec, tmp_path / "v", CampaignOptions(200, 1004, "rates", quiet=True))
    assert s["feasible_runs"] == 200
    ftc = _survived(s, "ftc_rates_tuned")
    assert ftc >= 198 and ftc >= _survived(s, "ftc_rates_tuned_off")
    assert _survived(s, "pid_rates_tuned") >= 197 and _survived(s, "pid_rates_tuned_off") <= 193


def test_on_the_rates_path_the_soft_heading_loop_about_the_measured_yaw_keeps_vehicles_the_stiff_one_lost(
        tmp_path: Path) -> None:
    """The shipped vehicles campaign on the rates path: each rates file against a copy with the
    heading loop as it was before its search (c1_yaw 2.8 1/s, roll/pitch extracted about the
    reference yaw). The stiff loop's yaw demand takes collective in PX4's yaw desaturation (up to 15 %
    of the range) when a heavy arm and a weak rotor leave none. Measured over PX4 v1.16's core (the
    filtered gyro, the 333 Hz rate loop, the 2 Hz yaw torque low-pass; with the yaw yield, which both
    copies keep): ftc_rates_tuned 198 against 188, pid_rates_tuned 194 against 187 (on true rates at
    1 kHz: 198 against 195, 197 against 186). Asserted: >= 196 against <= 190, >= 192 against <= 189."""
    edits = (("c1_yaw = 0.5", "c1_yaw = 2.8"), ('extraction_yaw = "measured"', 'extraction_yaw = "reference"'))
    spec = _with_variants(tmp_path, RATES_PAIR, "vehicles", "rates", edits, "stiff")
    s = run_campaign(spec, tmp_path / "v", CampaignOptions(200, 4, "rates", quiet=True))
    assert _survived(s, "ftc_rates_tuned") >= 196 and _survived(s, "ftc_rates_tuned_stiff") <= 190
    assert _survived(s, "pid_rates_tuned") >= 192 and _survived(s, "pid_rates_tuned_stiff") <= 189


def test_the_yaw_yield_keeps_low_thrust_heavy_arm_vehicles_runs_that_px4s_yaw_step_loses(tmp_path: Path) -> None:
    """rates.yaw_yield_from 0.9 against the same files with it off (1.0). The kind of run it matters
    for was found on the tuning seed 100: a thrust-to-weight margin below 1.3 after the fault and links
    over twice the shipped mass, where PX4's mixYaw cuts the collective to hold the heading against the
    fault's yaw moment (there, of 15 such runs in the first 1,000, the FTC keeps 11 with the yield and 5
    without over PX4 v1.16's core; 12 and 6 on true rates at 1 kHz). Asserted on the reporting seed
    1004, the same rule picking its runs: 15 of the first 1,000; measured ftc_rates_tuned 10 with the
    yield against 8 without, pid_rates_tuned 9 against 6 (13/10 and 12/8 on true rates); asserted: each
    keeps at least 2 more with it, and the FTC at least 9."""
    from sitl.campaign.execute import tasks_to_fly

    files = []
    for name in RATES_PAIR:
        text = _shipped_file(name).read_text()
        assert "yaw_yield_from = 0.9" in text
        off = tmp_path / f"{name}_noyield.toml"
        off.write_text(text.replace("yaw_yield_from = 0.9", "yaw_yield_from = 1.0")
                       .replace(f'name = "{name}"', f'name = "{name}_noyield"'))
        files += [str(_shipped_file(name)), str(off)]
    spec = load_spec(FP / "campaigns" / "vehicles.toml")
    assert spec.seed_use(1004) == "reporting" and spec.seed_use(100) == "tuning"
    tasks = [t for t in tasks_to_fly(spec, CampaignOptions(1000, 1004, "rates", controllers=RATES_PAIR), set())
             if t.conditions["vehicle.link_mass_scale"] > 2.0 and prepare(t).thrust_to_weight < 1.3]
    assert len(tasks) >= 10
    kept: dict[str, int] = {}
    for t in tasks:
        for r in run_task(dataclasses.replace(t, controllers=tuple(files))):
            assert r["feasible"] and "error" not in r
            kept[r["controller"]] = kept.get(r["controller"], 0) + bool(r["survived"])
    assert kept["ftc_rates_tuned"] >= 9 and kept["ftc_rates_tuned"] >= kept["ftc_rates_tuned_noyield"] + 2
    assert kept["pid_rates_tuned"] >= kept["pid_rates_tuned_noyield"] + 2


def test_the_torque_ftc_survives_the_feasible_rotor_faults_and_more_vehicles_than_ftc_rotor(
        tmp_path: Path) -> None:
    """Survival on the torque path (the shipped specs fly the PX4-order allocation,
    aerial_manipulator_px4mix.toml): ftc_torque_tuned, the torque default, on the first 100 runs of
    rotor_faults at its reporting seed (measured: 100 feasible, the stuck rotors counted, 99 survived;
    asserted: >= 97), and on the first 60
    of vehicles against ftc_torque_real_rotors (body J, the position stage as before the tuning, no output limit;
    measured 60 and 42 of 60 survived since the PX4-order mixer has PX4's yaw step (30 before); 53 for
    ftc_torque_composite_inertia before its output limit, 59 before its authority schedule; asserted: >= 59
    and <= 44)."""
    s = run_campaign(load_spec(FP / "campaigns" / "rotor_faults.toml"), tmp_path / "rf",
                     CampaignOptions(100, 1001, "torque", quiet=True, controllers=("ftc_torque_tuned",)))
    assert s["feasible_runs"] == 100 and s["controllers"]["ftc_torque_tuned"]["survived"] >= 97
    s = run_campaign(load_spec(FP / "campaigns" / "vehicles.toml"), tmp_path / "v",
                     CampaignOptions(60, 4, "torque", quiet=True,
                                     controllers=("ftc_torque_tuned", "ftc_torque_real_rotors")))
    assert s["feasible_runs"] == 60
    assert s["controllers"]["ftc_torque_tuned"]["survived"] >= 59
    assert s["controllers"]["ftc_torque_real_rotors"]["survived"] <= 44


def test_the_thrust_axis_eso_tracks_the_sampled_vehicles_closer_than_the_world_frame_one(
        tmp_path: Path) -> None:
    """ftc_torque_tuned (the thrust-axis position ESO, docs/design/control.md 2.6.1) against
    ftc_torque_composite_inertia (the world-frame ESO, the same attitude law and output limit) on the
    first 60 vehicles runs (torque path): the world-frame z channel lags the heavy arm's vertical
    reaction and its compensation pushes z further off. Measured: both survive 60 of 60; the
    thrust-axis FTC has the smaller RMSE norm in 58 of 60 paired runs and the smaller z RMSE in 43.
    Asserted: >= 54 and >= 36."""
    s = run_campaign(load_spec(FP / "campaigns" / "vehicles.toml"), tmp_path / "v",
                     CampaignOptions(60, 4, "torque", quiet=True,
                                     controllers=("ftc_torque_tuned", "ftc_torque_composite_inertia")))
    recs = read_records(tmp_path / "v" / "runs.jsonl")
    by = {(r["controller"], r["run"]): r for r in recs}
    pairs = [(by["ftc_torque_tuned", k]["rmse_m"], by["ftc_torque_composite_inertia", k]["rmse_m"]) for k in range(60)
             if by["ftc_torque_tuned", k]["survived"] and by["ftc_torque_composite_inertia", k]["survived"]]
    assert s["feasible_runs"] == 60 and len(pairs) >= 59
    assert sum(1 for a, b in pairs if sum(x * x for x in a) < sum(x * x for x in b)) >= 54
    assert sum(1 for a, b in pairs if a[2] < b[2]) >= 36


def test_the_authority_schedule_keeps_the_heavy_arm_no_fault_flights_the_ftc_lost_without_it(
        tmp_path: Path) -> None:
    """The first 140 nofault runs (torque path): ftc_torque_composite_inertia survives all 140; the same file with the
    schedule off (exponent 0) loses runs 5, 48, 54, 106 and 135, heavy long links (x1.7-2.3, x1.3-1.4)
    swinging about 1 rad at 1.4 Hz (measured; run 48 since the gated yaw point of on 2026-12-17).
    Asserted: >= 139 against <= 137."""
    spec, off = _with_schedule_off(tmp_path, "ftc_torque_composite_inertia", "nofault", "torque")
    s = run_campaign(spec, tmp_path / "nf", CampaignOptions(140, 3, "torque", quiet=True))
    assert s["feasible_runs"] == 140
    assert s["controllers"]["ftc_torque_composite_inertia"]["survived"] >= 139
    assert s["controllers"][off]["survived"] <= 137
    lost = sorted(r["run"] for r in read_records(tmp_path / "nf" / "runs.jsonl")
                  if r["controller"] == off and not r["survived"])
    assert set(lost) <= {5, 48, 54, 106, 135}


def test_a_subset_of_controllers_flies_alone_and_the_rest_joins_the_same_directory(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    with pytest.raises(CampaignError,
                       match=r"--controllers: pid not in .*torque-path controllers .ftc_torque_real_rotors, pid_"):
        run_campaign(spec, tmp_path / "x", CampaignOptions(2, 7, "torque", quiet=True, controllers=("pid",)))
    run_campaign(spec, tmp_path / "d",
                 CampaignOptions(2, 7, "torque", quiet=True, controllers=("pid_torque_slow_motors",)))
    assert {r["controller"] for r in read_records(tmp_path / "d" / "runs.jsonl")} == {"pid_torque_slow_motors"}
    summary = run_campaign(spec, tmp_path / "d", CampaignOptions(2, 7, "torque", quiet=True))
    assert summary["runs_flown"] == 2 and len(read_records(tmp_path / "d" / "runs.jsonl")) == 4
    assert not (tmp_path / "x").exists()


def test_a_flight_that_raises_is_recorded_and_the_campaign_goes_on(tmp_path: Path,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    import sitl.campaign.run as run_mod

    real = run_mod.fly

    def flaky(g, *args):  # type: ignore[no-untyped-def]
        if g.name == "pid_torque_slow_motors":
            raise FloatingPointError("plant blew up")
        return real(g, *args)

    monkeypatch.setattr(run_mod, "fly", flaky)
    spec = load_spec(write_spec(tmp_path, FAULTS))
    summary = run_campaign(spec, tmp_path / "d", CampaignOptions(2, 7, "torque", quiet=True))
    recs = {(r["run"], r["controller"]): r for r in read_records(tmp_path / "d" / "runs.jsonl")}
    assert len(recs) == 4 and summary["errors"] == 2
    assert recs[(0, "pid_torque_slow_motors")]["error"] == "FloatingPointError: plant blew up"
    assert recs[(0, "ftc_torque_real_rotors")]["survived"] and "error" not in recs[(1, "ftc_torque_real_rotors")]
    slow = summary["controllers"]["pid_torque_slow_motors"]
    assert slow["errors"] == 2 and slow["flown"] == 0


def test_paths_and_transports_that_cannot_fly_are_refused_before_anything_flies(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    with pytest.raises(CampaignError, match="--transport mavlink confirms the rates path"):
        run_campaign(spec, tmp_path / "m", CampaignOptions(1, 7, "torque", transport="mavlink", quiet=True))
    p = write_spec(tmp_path, "[sample.fault]\nkind = 'scenario'", name="paper.toml")
    p.write_text(p.read_text().replace('fault_model = "rotor"', 'fault_model = "paper"'))
    with pytest.raises(CampaignError, match="the rates path needs fault_model = 'rotor'"):
        run_campaign(load_spec(p), tmp_path / "p", CampaignOptions(1, 7, "rates", quiet=True))
    assert not (tmp_path / "m").exists() and not (tmp_path / "p").exists()


def test_another_campaign_in_the_same_directory_is_refused(tmp_path: Path) -> None:
    spec = load_spec(write_spec(tmp_path, FAULTS))
    run_campaign(spec, tmp_path / "d", CampaignOptions(1, 7, "torque", quiet=True))
    with pytest.raises(CampaignError, match=r"holds records of another campaign or build \(seed: 7 here, 8 asked"):
        run_campaign(spec, tmp_path / "d", CampaignOptions(1, 8, "torque", quiet=True))


def test_a_resume_after_a_gain_file_changed_is_refused_naming_the_file(tmp_path: Path) -> None:
    """The directory's identity holds a digest of every gain, vehicle and scenario file a run reads
    and of the code: a changed gain file (one gain edited) refuses the resume and names the file;
    the unchanged file resumes (one more run flies, the first is kept)."""
    gains = tmp_path / "pid.toml"
    gains.write_text((FP / "controllers" / "torque/pid_slow_motors.toml").read_text())
    spec_path = write_spec(tmp_path, FAULTS)
    spec_path.write_text(spec_path.read_text().replace(
        str(FP / "controllers" / "torque/pid_slow_motors.toml"), str(gains)))
    spec = load_spec(spec_path)
    run_campaign(spec, tmp_path / "d", CampaignOptions(1, 7, "torque", quiet=True))
    ident = json.loads((tmp_path / "d" / "campaign.json").read_text())
    assert str(gains) in ident["files"] and len(ident["code_sha256"]) == 16
    run_campaign(spec, tmp_path / "d", CampaignOptions(2, 7, "torque", quiet=True))  # same identity: resumes
    assert len(read_records(tmp_path / "d" / "runs.jsonl")) == 4
    gains.write_text(gains.read_text().replace("[position]", "[position]\n# edited", 1))
    with pytest.raises(CampaignError, match=re.escape(f"{gains}: changed since the records here were flown")):
        run_campaign(spec, tmp_path / "d", CampaignOptions(3, 7, "torque", quiet=True))


def test_interrupted_campaign_resumes_to_the_uninterrupted_result(tmp_path: Path) -> None:
    spec_path = write_spec(tmp_path, FAULTS)
    # the scalar engine: a fast-engine run (~20 ms) can end before the signal arrives
    cmd = [sys.executable, "-m", "sitl.cli", "campaign", "run", str(spec_path), "--runs", "6", "--workers", "1",
           "--engine", "scalar", "--quiet"]
    subprocess.run([*cmd, "--out", str(tmp_path / "whole")], check=True, timeout=300, capture_output=True)
    cut = tmp_path / "cut"
    proc = subprocess.Popen([*cmd, "--out", str(cut)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(read_records(cut / "runs.jsonl")) < 4:
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
    partial = read_records(cut / "runs.jsonl")
    assert 4 <= len(partial) < 12
    assert (cut / "runs.jsonl").read_bytes().endswith(b"\n")
    subprocess.run([*cmd, "--out", str(cut)], check=True, timeout=300, capture_output=True)
    whole, resumed = read_records(tmp_path / "whole" / "runs.jsonl"), read_records(cut / "runs.jsonl")
    assert len({(r["run"], r["controller"]) for r in resumed}) == len(resumed) == 12
    assert _records(resumed) == _records(whole)
    a = json.loads((tmp_path / "whole" / "summary.json").read_text())
    b = json.loads((cut / "summary.json").read_text())
    for key in ("controllers", "paired", "estimator", "runs", "feasible_runs"):
        assert a[key] == b[key]


def test_report_prints_the_table_and_json_and_writes_five_figures(tmp_path: Path) -> None:
    p = write_spec(tmp_path, FAULTS)
    p.write_text(p.read_text().replace("duration_s = 2.0", "duration_s = 5.0"))  # alarms need > 4 s
    spec = load_spec(p)
    run_campaign(spec, tmp_path / "d", CampaignOptions(4, 7, "torque", quiet=True))
    env = {**os.environ}
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "campaign", "report", str(tmp_path / "d")],
                         capture_output=True, text=True, timeout=60, env=env, check=True)
    assert "paired ftc_torque_real_rotors_vs_pid_torque_slow_motors: win rate" in res.stdout
    assert "survival" in res.stdout
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "campaign", "report", str(tmp_path / "d"), "--json"],
                         capture_output=True, text=True, timeout=60, env=env, check=True)
    assert json.loads(res.stdout)["runs"] == 4
    res = subprocess.run([sys.executable, "-m", "sitl.cli", "campaign", "report", str(tmp_path / "d"), "--plot"],
                         capture_output=True, text=True, timeout=120, env=env, check=True)
    figs = sorted(p.name for p in (tmp_path / "d" / "figures").glob("*.png"))
    assert figs == ["detection_delay.png", "fault_magnitude.png", "frontier.png", "rmse_cdf.png",
                    "worst_runs.png"], res.stderr
    assert all((tmp_path / "d" / "figures" / f).stat().st_size > 10_000 for f in figs)


def test_rates_path_over_mavlink_agrees_with_in_process_within_1_percent(tmp_path: Path) -> None:
    """The issue asks for 5 %; measured over 5 runs x 2 controllers (30-40 % losses): at most 0.29 %
    on any axis, alarms on the same rotor within 4 ms. Bound: 1 % and 12 ms."""
    body = FAULTS.replace('kind = {choice = ["none", "loe"], weights = [1, 3]}', 'kind = "loe"')
    spec_path = write_spec(tmp_path, body)
    spec_path.write_text(spec_path.read_text().replace("duration_s = 2.0", "duration_s = 5.0"))
    spec = load_spec(spec_path)
    run_campaign(spec, tmp_path / "inproc", CampaignOptions(2, 7, "rates", quiet=True))
    run_campaign(spec, tmp_path / "mav", CampaignOptions(2, 7, "rates", transport="mavlink", quiet=True))
    a = {(r["run"], r["controller"]): r for r in read_records(tmp_path / "inproc" / "runs.jsonl")}
    b = {(r["run"], r["controller"]): r for r in read_records(tmp_path / "mav" / "runs.jsonl")}
    assert set(a) == set(b) and len(a) == 4
    for key, r in a.items():
        m = b[key]
        assert "error" not in m, m.get("error")
        assert r["survived"] and m["survived"] and m["companion_exit_code"] == 0
        for x, y in zip(r["rmse_m"], m["rmse_m"], strict=True):
            assert abs(y - x) <= 0.01 * x, (key, r["rmse_m"], m["rmse_m"])
        assert [al["rotor"] for al in r["alarms"]] == [al["rotor"] for al in m["alarms"]]
        for al, am in zip(r["alarms"], m["alarms"], strict=True):
            assert abs(al["t_s"] - am["t_s"]) <= 0.012


def test_tune_flies_every_grid_point_on_the_same_runs_and_ranks_them(tmp_path: Path) -> None:
    from companion.control.gains import CONTROLLERS_DIR, load_gains
    from sitl.campaign.tune import parse_grid, tune

    spec = load_spec(FP / "campaigns" / "nofault.toml")
    grid = parse_grid(["rates.c1_fraction=0.2,0.35,0.6", "position.omega_n_rad_s=7"])
    res = tune(spec, CONTROLLERS_DIR / "rates/pid_paper_c1_8.toml", grid, tmp_path,
               CampaignOptions(runs=3, seed=5, path="rates"))
    flown = [p for p in res["points"] if "refused" not in p]
    refused = [p for p in res["points"] if "refused" in p]
    # c1_fraction 0.6 breaks docs/design/control.md 2.6's c1 <= 0.4 w_L: refused with the rule, never flown
    assert len(flown) == 2 and len(refused) == 1 and "rates.c1_fraction" in refused[0]["refused"]
    recs = read_records(tmp_path / "campaign" / "runs.jsonl")
    assert sorted({(r["run"], r["controller"]) for r in recs}) == sorted(
        (run, p["name"]) for run in range(3) for p in flown)  # paired: every point on every run
    assert flown[0]["survival"] >= flown[1]["survival"]
    assert flown[0]["rmse_norm_p50_m"] <= flown[1]["rmse_norm_p50_m"] or flown[0]["survival"] > flown[1]["survival"]
    best = load_gains(tmp_path / "best.toml")
    assert best.name == res["best"] == flown[0]["name"]
    # measured on these 3 runs: c1 = 0.35 w_L (10 1/s) tracks better than 0.2 w_L (5.7 1/s)
    assert flown[0]["values"]["rates.c1_fraction"] == 0.35


def test_tune_set_fixes_a_new_key_in_every_candidate_and_names_them_apart(tmp_path: Path) -> None:
    from companion.control.gains import CONTROLLERS_DIR, load_gains
    from sitl.campaign.tune import TuneError, parse_grid, parse_set, write_candidates

    grid = parse_grid(["attitude.b1=100,300"])
    fixed = parse_set(["limits.output_saturation=roll_pitch_first"])
    assert fixed == {"limits.output_saturation": "roll_pitch_first"}
    veh = FP / "vehicles" / "aerial_manipulator_px4mix.toml"
    plain = write_candidates(CONTROLLERS_DIR / "paper/ntsm.toml", grid, tmp_path / "a", veh)
    fixed_pts = write_candidates(CONTROLLERS_DIR / "paper/ntsm.toml", grid, tmp_path / "b", veh, fixed)
    assert all("refused" not in p for p in plain + fixed_pts)
    assert {p["name"] for p in plain}.isdisjoint(p["name"] for p in fixed_pts)
    assert [load_gains(p["file"]).output_saturation for p in plain] == ["mixer", "mixer"]
    assert [load_gains(p["file"]).output_saturation for p in fixed_pts] == ["roll_pitch_first"] * 2
    with pytest.raises(TuneError, match=r"no key attitude\.nope"):
        write_candidates(CONTROLLERS_DIR / "paper/ntsm.toml", parse_grid(["attitude.nope=1"]), tmp_path / "c", veh)


def test_tune_grid_key_with_an_index_varies_one_axis_of_a_per_axis_gain(tmp_path: Path) -> None:
    """``attitude.b1[2]``: the yaw axis alone. A scalar there (paper/ntsm.toml's b1 300) becomes a 3-vector
    with the other axes kept; a key that is not a number or a 3-vector is refused with its name."""
    from companion.control.gains import CONTROLLERS_DIR, load_gains
    from sitl.campaign.tune import TuneError, parse_grid, write_candidates

    veh = FP / "vehicles" / "aerial_manipulator_px4mix.toml"
    pts = write_candidates(CONTROLLERS_DIR / "paper/ntsm.toml", parse_grid(["attitude.b1[2]=30,60"]),
                           tmp_path / "a", veh)
    assert [load_gains(p["file"]).attitude.b1 for p in pts] == [(300.0, 300.0, 30.0), (300.0, 300.0, 60.0)]
    with pytest.raises(TuneError, match=r"controller\.name\[0\] needs controller\.name to be a number or a 3-vector"):
        write_candidates(CONTROLLERS_DIR / "paper/ntsm.toml", parse_grid(["controller.name[0]=1"]), tmp_path / "b", veh)


def test_paper_cases_tuned_ftc_meets_the_papers_targets_and_the_report_prints_them(tmp_path: Path) -> None:
    """The paper_cases target (FTC best on every axis and the paper's RMSE and MAE reductions
    against the PID met, >= 95 % of runs) on the first 12 runs: ftc_tuned measured 12 of 12 (150 runs:
    150 of 150), asserted >= 11; the paper-gain FTC is best on every axis but misses the paper's Case
    1-2 reductions (measured 5 of 12, asserted <= 7). The summary table of a paper-model campaign
    prints (it raised on the estimator's name before)."""
    from sitl.campaign.report import summary_table

    s = run_campaign(load_spec(FP / "campaigns" / "paper_cases.toml"), tmp_path / "p",
                     CampaignOptions(12, 2, "torque", quiet=True))
    t = s["paper_targets"]
    assert set(t) == {"ftc", "ftc_tuned"} and t["ftc_tuned"]["runs"] == 12
    assert t["ftc_tuned"]["all_met"] >= 11 / 12 and t["ftc"]["best_on_every_axis"] == 1.0
    assert t["ftc"]["all_met"] <= 7 / 12
    assert s["estimator_name"] == "box_ls_track" and "estimator" not in s
    assert "paper's targets (ftc_tuned, 12 runs all three survived)" in summary_table(s)


def test_report_writes_one_row_per_run_and_controller_with_the_conditions_as_columns(tmp_path: Path) -> None:
    """``sitl campaign report DIR --csv FILE --parquet FILE``: 3 runs x 2 controllers = 6 rows; the
    conditions, the per-axis RMSE and the first alarm are columns; CSV and Parquet hold the same table."""
    import csv

    import pyarrow.parquet as pq

    spec = load_spec(write_spec(tmp_path, FAULTS))
    run_campaign(spec, tmp_path / "d", CampaignOptions(3, 7, "torque", quiet=True))
    out_csv, out_pq = tmp_path / "t.csv", tmp_path / "t.parquet"
    assert sitl_main(["campaign", "report", str(tmp_path / "d"), "--csv", str(out_csv),
                      "--parquet", str(out_pq)]) == 0
    with out_csv.open() as fh:
        table = list(csv.DictReader(fh))
    assert len(table) == 6 and {r["controller"] for r in table} == {"ftc_torque_real_rotors", "pid_torque_slow_motors"}
    cols = set(table[0])
    assert {"run", "controller", "path", "cond.fault.kind", "cond.fault.rotor", "cond.arm.phase_rad", "survived",
            "feasible", "hold_max_thrust_to_weight", "rmse_m_x", "rmse_m_y", "rmse_m_z", "rho_hat_final_4",
            "alarm_count", "first_alarm_rotor"} <= cols
    recs = {(r["run"], r["controller"]): r for r in read_records(tmp_path / "d" / "runs.jsonl")}
    row = table[0]
    rec = recs[(int(row["run"]), row["controller"])]
    assert float(row["rmse_m_y"]) == pytest.approx(rec["rmse_m"][1])
    assert row["cond.fault.kind"] == rec["conditions"]["fault.kind"]
    pt = pq.read_table(out_pq)
    assert pt.num_rows == 6 and set(pt.column_names) == cols
    assert pt.column("rmse_m_y").to_pylist()[0] == pytest.approx(rec["rmse_m"][1])
