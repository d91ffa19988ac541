"""docs/design/control.md 2.7's per-rotor estimator (box-constrained LS + CUSUM), flown in process on the rates
path (the companion's cascade over the PX4-like core), helix with the arm swinging."""

from __future__ import annotations

import math

import pytest

from companion.estimation.factory import make_estimator
from companion.estimation.rotor_box_ls import BoxLsRotorEstimator
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel
from sitl.campaign.run import RunTask, run_task

FP = FIRMWARE_PARAMS


def _fly(duration_s: float, **cond: object) -> dict:  # type: ignore[type-arg]
    task = RunTask(0, dict(cond), str(FP / "scenarios" / "nofault.toml"),
                   str(FP / "vehicles" / "aerial_manipulator.toml"),
                   (str(FP / "controllers" / "rates/ftc_world_eso.toml"),),
                   "rotor", "rates", duration_s, 1.0, "sampled", 1,
                   estimator="box_ls")
    rec, = run_task(task)
    return rec


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_finds_a_30_percent_loss_on_each_rotor_within_1_2_s(rotor: int) -> None:
    r = _fly(7.0, **{"fault.kind": "loe", "fault.rotor": rotor, "fault.effectiveness": 0.7, "fault.onset_s": 3.5})
    # measured: the first alarm names the rotor 0.86-1.00 s after the onset; 3 s after it the rotor
    # reads 0.685-0.729 (truth 0.70) and no other rotor is below 0.97
    first = r["alarms"][0]
    assert first["rotor"] == rotor and 0.0 < first["t_s"] - 3.5 < 1.2
    assert r["rho_hat_after_onset"] == pytest.approx(0.7, abs=0.04)
    assert min(x for i, x in enumerate(r["rho_hat_final"]) if i != rotor - 1) > 0.95


@pytest.mark.parametrize("phase", [0.0, 1.3, 2.6, 4.0])
def test_no_alarm_and_estimates_near_one_without_a_fault(phase: float) -> None:
    r = _fly(8.0, **{"fault.kind": "none", "arm.phase_rad": phase})
    assert r["alarms"] == []
    assert min(r["rho_hat_final"]) > 0.95  # measured: lowest 0.967


def test_bad_samples_change_nothing_and_restart_keeps_the_estimates(vehicle: VehicleModel) -> None:
    est = make_estimator("box_ls", vehicle)
    assert isinstance(est, BoxLsRotorEstimator)
    hover = vehicle.rotors.signal_from_thrust(vehicle.hover_thrust_per_rotor_n)
    for k in range(200):
        est.update(k * 0.004, [hover] * 4, (0.0, 0.0, vehicle.gravity_m_s2), (0.0, 0.0, 0.0))
    rho_before = est.rho_hat
    assert est.update(0.9, [math.nan, hover, hover, hover], (0.0, 0.0, 9.81), (0.0, 0.0, 0.0)) == []
    assert est.update(0.5, [hover] * 4, (0.0, 0.0, 9.81), (0.0, 0.0, 0.0)) == []  # older than the last sample
    assert est.rho_hat == rho_before == [1.0] * 4 and est.t_last == pytest.approx(0.796)
    est.rho, est.alarms = [1.0, 0.7, 1.0, 1.0], [(2, 0.5, 0.7)]
    est.restart()
    assert est.rho_hat == [1.0, 0.7, 1.0, 1.0] and est.alarms == [(2, 0.5, 0.7)] and est.t_last is None
    assert est.collective_effectiveness() == pytest.approx((1 + 0.7 + 1 + 1) / 4)
    with pytest.raises(ValueError, match="rls, box_ls"):
        make_estimator("kalman", vehicle)


def _fly_ta(estimator: str, controller_vehicle: str = "sampled", duration_s: float = 7.0, **cond: object) -> dict:  # type: ignore[type-arg]
    task = RunTask(0, dict(cond), str(FP / "scenarios" / "nofault.toml"),
                   str(FP / "vehicles" / "aerial_manipulator.toml"),
                   (str(FP / "controllers" / "rates/ftc_thrust_axis_eso.toml"),),
                   "rotor", "rates", duration_s, 1.0, controller_vehicle, 1, estimator=estimator)
    rec, = run_task(task)
    return rec


@pytest.mark.parametrize("rotor", [1, 3])
def test_tracking_the_common_mode_finds_a_fault_inside_the_old_calibration_window(rotor: int) -> None:
    cond = {"fault.kind": "loe", "fault.rotor": rotor, "fault.effectiveness": 0.7, "fault.onset_s": 1.5}
    window, track = _fly_ta("box_ls", **cond), _fly_ta("box_ls_track", **cond)
    # measured (onset 1.5 s, truth 0.70): the window (1.5-3 s) waits for its end and absorbs a quarter
    # of the loss: alarm 1.52 s after onset, 0.80/0.77 3 s after it; tracked: 0.94/0.84 s, 0.72/0.70
    for r in (window, track):
        assert r["alarms"][0]["rotor"] == rotor
    assert window["alarms"][0]["t_s"] - 1.5 > 1.45 and window["rho_hat_after_onset"] > 0.76
    assert track["alarms"][0]["t_s"] - 1.5 < 1.05
    assert track["rho_hat_after_onset"] == pytest.approx(0.7, abs=0.03)


@pytest.mark.parametrize("scale", [0.9, 1.05])
def test_tracking_the_common_mode_absorbs_a_thrust_scale_error(scale: float) -> None:
    # the plant's rotors 10 % weaker or 5 % stronger than the estimator's vehicle file says
    r = _fly_ta("box_ls_track", "base", 8.0, **{"fault.kind": "none", "vehicle.max_thrust_scale": scale})
    assert r["alarms"] == []
    assert min(r["rho_hat_final"]) > 0.96  # measured: lowest 0.978 (x0.9), 1.0 (x1.05)
