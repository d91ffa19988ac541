"""The companion's per-rotor effectiveness estimator, in-process with the arm swinging."""

from __future__ import annotations

import pytest

from companion.vehicle import VehicleModel
from sitl.harness.estimator_study import run_trial


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_finds_and_isolates_a_30_percent_loss_on_each_rotor(vehicle: VehicleModel, rotor: int) -> None:
    res = run_trial(vehicle, rotor, 0.7)
    assert res.first_alarm is not None and res.first_alarm[0] == rotor  # the first alarm names it
    # measured: 1.5-4.5 s after onset, final 0.68-0.78 (truth 0.70), others >= 0.84
    assert res.detection_delay_s is not None and res.detection_delay_s < 5.5
    assert abs(res.rho_hat[rotor - 1] - 0.7) < 0.12
    assert min(r for i, r in enumerate(res.rho_hat) if i != rotor - 1) > 0.8


def test_no_false_alarm_without_a_fault(vehicle: VehicleModel) -> None:
    for phase in (0.0, 0.37):  # two arm phases against the helix
        res = run_trial(vehicle, 0, duration_s=12.0, arm_seed_phase=phase)
        assert res.first_alarm is None, res
        assert min(res.rho_hat) > 0.8
