"""Rates-mode output: the FTC (or PID) cascade on top of an autopilot's rate loop
(docs/design/control.md 2.6; what PX4 >= 1.14 accepts from a companion: SET_ATTITUDE_TARGET type_mask 128).

Design (ours, after docs/design/control.md 2.6):

* **Position stage**: the controller's own (the FTC's back-stepping NTSM with rho_hat1 / b_hat1 and
  the position ESO, or the PID's), unchanged: U1 [N] and the filtered desired attitude. U1 becomes
  the autopilot's normalized collective thrust through the vehicle model: PX4 inverts THR_MDL_FAC in
  its output driver and adds no hover compensation, so T_norm = U1 / (n_rotors * T_max).
* **Attitude stage, kinematic level**: with e1 = eta - eta_d (yaw wrapped),
  eta_dot_cmd = eta_d_dot - c1 e1 - k1 sig^lambda(e1), then omega_sp = W(eta)^-1 eta_dot_cmd,
  clipped to MC_*RATE_MAX. c1 is bounded by the rate loop's bandwidth (docs/design/control.md 2.6: c1 <= 0.4 w_L on
  roll/pitch); the terminal term k1 sig^lambda gives finite-time convergence near zero error. No
  ESO on eta_dot = W(eta) omega_sp + d: its "disturbance" holds the rate loop's own lag, and
  compensating it diverged in flight at every bandwidth tried (docs/design/control.md 2.6; it was removed).
* **PID in rates mode**: the same stage with k1 = 0 and no ESO (a proportional attitude loop, as
  PX4's own MC_*_P), so that the comparison isolates the fault-tolerant parts.
* **Yaw last, near the collective's top** (ours, ``yaw_yield``): above ``yaw_yield_from`` of the full
  collective the yaw rate setpoint moves to the measured yaw rate, so PX4's yaw rate loop does not
  take the lift through its mixer's yaw step after a rotor fault (both cascades).

Every output is finite and within its limits; a non-finite measurement gives no output (None).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, NamedTuple

from companion.control.common import Measurement, wrap_pi
from companion.control.derive import for_vehicle
from companion.control.factory import Controller
from companion.jit import law
from companion.rotation import body_rates_from_euler
from companion.trajectory import Reference
from companion.vehicle import VehicleModel


@dataclass(frozen=True)
class RatesStageGains:
    c1: tuple[float, float, float] = (6.0, 6.0, 2.8)  # 1/s, as PX4's MC_ROLL_P/MC_PITCH_P/MC_YAW_P
    k1: tuple[float, float, float] = (0.5, 0.5, 0.2)  # terminal attractor gain
    lam: float = 0.7  # 0 < lambda < 1
    rate_max_rad_s: tuple[float, float, float] = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    yaw_yield_from: float = 1.0  # share of the full collective where the yaw setpoint starts to yield (1: never)


# c1 = 16 1/s on roll/pitch for both cascades. Tried c1 = 10 (over MAVLink, 30 % loss on rotor 1):
# both track better, the PID much more (PID 19.4/23.0/89.2 -> 11.9/12.4/39.0 mm, FTC 17.3/15.0/19.6
# -> 14.3/13.2/18.9), but the per-rotor estimator then raised false alarms in 5 of 12 no-fault
# runs of sitl/harness/estimator_study.py (0 of 12 at 16) and named the wrong rotor in 3 of 12
# fault runs. Kept at 16 for the estimator; at 16 the PID's x/y is not at its best (docs/research-log.md).
FTC_RATES = RatesStageGains(c1=(16.0, 16.0, 2.8))
PID_RATES = RatesStageGains(c1=(16.0, 16.0, 2.8), k1=(0.0, 0.0, 0.0))


def rates_stage_for(gains: Any, vehicle: VehicleModel | None = None, loop: Any = None) -> RatesStageGains:
    """The attitude stage a gain file asks for (its ``[rates]`` table), else the shipped one per kind.
    A c1 given as a fraction of the rate loop's crossover needs the vehicle (derive.py)."""
    if gains.needs_vehicle:
        if vehicle is None:
            raise ValueError(f"{gains.source}: its gains follow from the vehicle file; pass the vehicle")
        gains = for_vehicle(gains, vehicle, loop)
    base = PID_RATES if gains.kind == "pid" else FTC_RATES
    r = getattr(gains, "rates", None)
    if r is None:
        return base
    return dataclasses.replace(base, c1=r.c1, k1=(0.0, 0.0, 0.0) if gains.kind == "pid" else r.k1,
                               yaw_yield_from=r.yaw_yield_from)


class RatesSetpoint(NamedTuple):
    thrust_norm: float  # 0..1, PX4 collective thrust
    body_rates_rad_s: tuple[float, float, float]  # FLU
    thrust_n: float  # U1 the position stage asked for
    attitude_sp_rad: tuple[float, float, float]


class RatesCascade:
    def __init__(self, controller: Controller, vehicle: VehicleModel, gains: RatesStageGains) -> None:
        self.ctrl = controller
        self.name = controller.name
        self.gains = gains
        self.max_total_thrust_n = len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n
        self.reset()

    def reset(self) -> None:
        self.ctrl.reset()
        # the attitude stage's state: the share of the last rate demand the limits clipped
        self.att = [0.0] * N_ATT

    @property
    def rho_hat(self) -> list[float]:
        return self.ctrl.rho_hat

    @property
    def b_hat(self) -> list[float]:
        return self.ctrl.b_hat

    def note_thrust(self, thrust_n: float) -> None:
        """The thrust the autopilot was asked for (the position ESO's applied input)."""
        self.ctrl.note_applied((thrust_n, 0.0, 0.0, 0.0))

    def step(self, meas: Measurement, ref: Reference, dt: float) -> RatesSetpoint | None:
        vals = (*meas.position_m, *meas.velocity_m_s, *meas.euler_rad, *meas.euler_rates_rad_s)
        if not all(math.isfinite(v) for v in vals) or not dt > 0.0:
            return None
        # the last command's clipped share of the rate demand: the FTC's authority schedule load
        U1, phi_d, theta_d, x1d, x1d_dot, _ = self.ctrl.position_stage(meas, ref, dt, self.att[0])
        g = self.gains
        omega = rates_attitude_command(g.c1, g.k1, g.lam, g.rate_max_rad_s, meas.euler_rad, x1d, x1d_dot, self.att)
        thrust_norm = thrust_norm_for(U1, self.max_total_thrust_n)
        omega = yaw_yield(omega, U1 / self.max_total_thrust_n, meas.body_rates_rad_s[2], g.rate_max_rad_s[2],
                          g.yaw_yield_from)
        self.note_thrust(thrust_norm * self.max_total_thrust_n)
        return RatesSetpoint(thrust_norm, omega, U1, (phi_d, theta_d, ref.yaw_rad))


N_ATT = 1  # rates_attitude_command's state: the rate load


@law
def thrust_norm_for(U1: float, max_total_thrust_n: float) -> float:
    """PX4's normalized collective thrust for U1 [N] (PX4 inverts THR_MDL_FAC in its output driver)."""
    return min(1.0, max(0.0, U1 / max_total_thrust_n))


@law
def yaw_yield(omega: Any, collective: float, w_meas_z: float, rate_max_z: float, yield_from: float) -> Any:
    """The body-rate setpoint with its yaw rate [rad/s] moved toward the measured yaw rate ``w_meas_z``
    as the collective demand (U1 over the full thrust, ``collective``) rises from ``yield_from`` to 1:
    wholly the measured rate at and above the top, unchanged below ``yield_from`` (1: never).

    Why: PX4's mixer lets yaw reach 15 % above the top and then cuts the collective to fit
    (``mixYaw``, docs/design/px4_core.md 4.4), and PX4's yaw rate loop turns every yaw rate error into yaw torque.
    After a rotor fault the rotors' yaw moments no longer cancel, so holding the yaw rate takes
    collective just when a weak rotor and a heavy arm leave none: z falls behind. The torque path's
    output limit gives yaw what is left (``limit_yaw_last``); on the rates path the companion can
    only ask PX4's yaw rate loop for less, by asking for the yaw rate the vehicle already has. The
    heading then drifts while the collective is at its top and is taken back below it."""
    if yield_from >= 1.0 or collective <= yield_from:
        return omega
    s = (collective - yield_from) / (1.0 - yield_from)
    s = 1.0 if s > 1.0 else s
    wz = omega[2] + s * (w_meas_z - omega[2])
    wz = -rate_max_z if wz < -rate_max_z else (rate_max_z if wz > rate_max_z else wz)
    return (omega[0], omega[1], wz)


@law
def rates_attitude_command(c1: Any, k1: Any, lam: float, rate_max: Any, eta: Any, x1d: Any, x1d_dot: Any,
                           A: Any) -> tuple[float, float, float]:
    """The module docstring's kinematic attitude stage: the body-rate setpoint [rad/s] for the
    desired attitude x1d [rad] and its rate; A[0] (``N_ATT``), set in place: the share of the
    roll/pitch rate demand the rate limits clipped (the FTC's authority schedule load)."""
    cmd0 = axis_rate_command(0, c1[0], k1[0], lam, eta[0], x1d[0], x1d_dot[0])
    cmd1 = axis_rate_command(1, c1[1], k1[1], lam, eta[1], x1d[1], x1d_dot[1])
    cmd2 = axis_rate_command(2, c1[2], k1[2], lam, eta[2], x1d[2], x1d_dot[2])
    w = body_rates_from_euler(eta[0], eta[1], cmd0, cmd1, cmd2)
    rm = rate_max
    omega = (max(-rm[0], min(rm[0], w[0])), max(-rm[1], min(rm[1], w[1])), max(-rm[2], min(rm[2], w[2])))
    # the rate load: the share of the roll/pitch rate demand the limits clip away, max(0, 1 - 1/q)
    q = max(abs(w[0]) / rm[0], abs(w[1]) / rm[1])
    A[0] = 1.0 - 1.0 / q if q > 1.0 else 0.0
    return omega


@law
def axis_rate_command(i: int, c1: float, k1: float, lam: float, eta: float, x1d: float, x1d_dot: float) -> float:
    """One axis of ``rates_attitude_command`` (i = 2: yaw, errors wrapped): the Euler-rate command."""
    e1 = eta - x1d
    if i == 2:
        e1 = wrap_pi(e1)
    c = x1d_dot - c1 * e1
    if k1 > 0.0 and e1 != 0.0:
        c -= k1 * math.copysign(abs(e1) ** lam, e1)
    return c
