"""The per-rotor fault estimators by name: what ``companion run --estimator`` and the campaigns build.

Kept apart from the estimators themselves so that each estimator module imports only the shared base
(``rotor_fault.RotorEstimatorBase``) and nothing imports back.
"""

from __future__ import annotations

from companion.estimation.rotor_box_ls import BoxLsConfig, BoxLsRotorEstimator
from companion.estimation.rotor_fault import RotorEstimatorBase, RotorFaultEstimator
from companion.vehicle import VehicleModel

ESTIMATORS = ("rls", "box_ls", "box_ls_track")
DEFAULT_ESTIMATOR = "box_ls_track"


def make_estimator(kind: str, vehicle: VehicleModel) -> RotorEstimatorBase:
    """'rls': an ESO with recursive least squares and a level-and-hold alarm (rotor_fault.py);
    'box_ls': docs/design/control.md section 2.7's filtered box-constrained LS with a CUSUM decision
    (rotor_box_ls.py); 'box_ls_track': the same with the common-mode scale tracked on a healthy rotor,
    no calibration window."""
    if kind == "rls":
        return RotorFaultEstimator(vehicle)
    if kind == "box_ls":
        return BoxLsRotorEstimator(vehicle)
    if kind == "box_ls_track":
        return BoxLsRotorEstimator(vehicle, BoxLsConfig(common_mode="healthy_rotor", envelope_rate_rms_rad_s=2.5))
    raise ValueError(f"estimator must be one of {', '.join(ESTIMATORS)}, got {kind!r}")
