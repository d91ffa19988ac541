"""How fast and how accurately the companion's per-rotor estimator finds a loss of effectiveness,
and how often it raises a false alarm, in-process: the PX4-like core and the plant at
1 kHz, the PID rates cascade flying the helix at 250 Hz with the arm swinging, the estimator fed
what ACTUATOR_OUTPUT_STATUS and HIGHRES_IMU would carry (specific force from the plant's
velocity change, body rates, the motor signals)."""

from __future__ import annotations

from dataclasses import dataclass

from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.gains import CONTROLLERS_DIR
from companion.control.rates import PID_RATES, RatesCascade
from companion.estimation.factory import DEFAULT_ESTIMATOR, make_estimator
from companion.estimation.rotor_fault import EstimatorConfig, RotorFaultEstimator
from companion.rotation import world_to_body
from companion.trajectory import Helix
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel
from sitl.autopilot.core import AutopilotCore, Setpoint
from sitl.autopilot.params import ParamStore, load_qgc_params
from sitl.plant import FaultSchedule, Plant, Profile, RotorFault


@dataclass
class StudyResult:
    rotor: int  # 0: no fault
    effectiveness: float
    rho_hat: list[float]
    first_alarm: tuple[int, float, float] | None  # (rotor, t, rho_hat)
    detection_delay_s: float | None  # first alarm - onset, if it named the right rotor


def run_trial(vehicle: VehicleModel, rotor: int, effectiveness: float = 0.7, onset_s: float = 3.0,
              duration_s: float = 10.0, cfg: EstimatorConfig | None = None, arm_seed_phase: float = 0.0,
              estimator: str = DEFAULT_ESTIMATOR) -> StudyResult:
    """One trial with the companion's ``estimator`` (``companion.estimation.factory``; ``cfg`` configures
    the "rls" one)."""
    ps = ParamStore()
    load_qgc_params(ps, FIRMWARE_PARAMS / "px4" / "companion_offboard.params")
    core = AutopilotCore(vehicle, ps)
    core.armed = True
    core.nav_state = core.user_mode = "OFFBOARD"
    faults = FaultSchedule([RotorFault(rotor=rotor, effectiveness=effectiveness, profile=Profile(start_s=onset_s))]
                           if rotor else [])
    plant = Plant(vehicle, faults=faults, ground_z_m=None)
    traj = Helix(origin_m=(0.0, 0.0, 2.0), ramp_s=2.0)
    r0 = traj(0.0)
    s = plant.initial_state(position_m=r0.position_m, velocity_m_s=r0.velocity_m_s, t_s=arm_seed_phase)
    cascade = RatesCascade(make_controller(CONTROLLERS_DIR / "paper/pid.toml", vehicle), vehicle, PID_RATES)
    est = RotorFaultEstimator(vehicle, cfg or EstimatorConfig()) if estimator == "rls" or cfg is not None \
        else make_estimator(estimator, vehicle)
    g = vehicle.gravity_m_s2
    t0 = s.t_s
    for k in range(round(duration_s * 1000)):
        t = t0 + k * 1e-3
        if k % 4 == 0:
            m = measure(t - t0, s.position_m, s.velocity_m_s, s.attitude_q, s.body_rates_rad_s)
            out = cascade.step(m, traj(t - t0), 4e-3)
            assert out is not None
            core.offboard_setpoint(Setpoint(t, "rates", out.thrust_norm, rates=out.body_rates_rad_s))
        u = core.step(t, s, 1e-3)
        v0 = s.velocity_m_s
        s = plant.step_rotor(s, u, 1e-3)
        if k % 4 == 3:
            a = [(b - c) / 1e-3 for b, c in zip(s.velocity_m_s, v0, strict=True)]
            fb = world_to_body(s.attitude_q, (a[0], a[1], a[2] + g))
            est.update(t - t0, list(core.motor_signal), fb, s.body_rates_rad_s)
    first = est.alarms[0] if est.alarms else None
    delay = first[1] - onset_s if first and first[0] == rotor and first[1] > onset_s else None
    return StudyResult(rotor, effectiveness, est.rho_hat, first, delay)
