"""The companion's per-rotor effectiveness estimator, in-process with the arm swinging, over the
PX4-like core (v1.16: the filtered gyro, the 333 Hz rate loop, the yaw torque low-pass)."""

from __future__ import annotations

import pytest

from companion.vehicle import VehicleModel
from sitl.harness.estimator_study import run_trial


@pytest.mark.parametrize("rotor", [1, 2, 3, 4])
def test_finds_and_isolates_a_30_percent_loss_on_each_rotor(vehicle: VehicleModel, rotor: int) -> None:
    """The default estimator (box_ls_track). Measured: the alarm names the rotor 0.86-0.90 s after the
    onset, its estimate 0.695-0.723 (truth 0.70), the others >= 0.988. Bounds: 1.2 s, 0.04, 0.95."""
    res = run_trial(vehicle, rotor, 0.7)
    assert res.first_alarm is not None and res.first_alarm[0] == rotor  # the first alarm names it
    assert res.detection_delay_s is not None and res.detection_delay_s < 1.2
    assert abs(res.rho_hat[rotor - 1] - 0.7) < 0.04
    assert min(r for i, r in enumerate(res.rho_hat) if i != rotor - 1) > 0.95


def test_no_false_alarm_without_a_fault(vehicle: VehicleModel) -> None:
    """Measured (box_ls_track): no alarm, every estimate >= 0.977 over 12 s, two arm phases. The older
    "rls" estimator raises one here (rotor 4 at 5.1 s, 0.79, phase 0) over this core, which is one
    reason it is not the default (docs/design/estimators.md)."""
    for phase in (0.0, 0.37):  # two arm phases against the helix
        res = run_trial(vehicle, 0, duration_s=12.0, arm_seed_phase=phase)
        assert res.first_alarm is None, res
        assert min(res.rho_hat) > 0.95
