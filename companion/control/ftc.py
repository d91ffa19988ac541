"""The proposed fault-tolerant controller and the NTSM baseline (docs/design/control.md sections 2, 3.2).

Back-stepping cascade, per control tick (docs/design/control.md 2.5, forward Euler at the tick dt):

1. position ESO (Eq. 37) with the previous tick's *applied* thrust and the current R b3;
2. position NTSM: e3 = p - p_d, e4 = v - v_d, s_p = e3 + gamma^-1 sig^mu(e4) (Eq. 36),
   v_p = p_d_ddot + g b3 - gamma mu^-1 sig^(2-mu)(e4) - b1 s_p - b2 sig^lambda(s_p) - z3p,
   u_p = (m v_p - b1_hat R b3) / rho1_hat (Variant B, Eq. 40) or the 3-vector Variant A,
   then the adaptive step (Eqs. 38-39) with projection;
3. U1 = u_p . R b3, (phi_d, theta_d) from u_p (Eqs. 41-45), then the command filter (docs/design/control.md 2.4);
4. attitude ESO (Eqs. 30-31) with the previous applied torques; attitude NTSM (Eqs. 20, 32)
   u_a = (J v_a - u_ba_hat) / rho_a_hat; adaptive step (Eqs. 28-29) with projection.

With ``adaptive`` and ``eso`` off (``paper/ntsm.toml``) this is the NTSM baseline: rho_hat = 1,
u_b_hat = 0, z3 = 0. Errors are e = actual - desired (docs/design/control.md 5.2 item 10).

Step 5, ours (``[limits] output_saturation = "roll_pitch_first"``, torque path): (U1, tau_x, tau_y)
kept inside the rotors' limits before the mixer, roll/pitch as one vector; ``"roll_pitch_first_yaw_last"``
clips tau_z into what is left too, so that PX4's mixer never cuts lift for yaw (allocation.py).

Our additions (all off in the paper gain sets): ``[position.authority_schedule]`` (the position
stage softened while the arm's moment takes the roll/pitch authority; ftc_laws.authority_scale),
leakage -k_l (rho_hat - 1) and -k_l u_b_hat, a dead zone that freezes adaptation while |s_i| is
small (docs/design/control.md 5.3), and ``[attitude] inertia =
"composite"``: J is the body's with the arm hanging instead of the body's alone (Eq. 4), for arms
that carry much of the vehicle's inertia.

Every estimate is readable after each step: ``rho_hat``, ``b_hat`` (U1..U4), ``eso_position`` and
``eso_attitude`` (z1, z2, z3 per axis), ``s_position``, ``s_attitude``.
"""

from __future__ import annotations

import math

from companion.control.allocation import (
    hover_torque_authority_nm,
    limit_roll_pitch_first,
    limit_yaw_last,
    output_limit_constants,
)
from companion.control.common import ControlOutput, Measurement
from companion.control.ftc_laws import ftc_attitude_stage, ftc_position_stage, thrust_axis_eso
from companion.control.gains import FtcGains
from companion.trajectory import Reference
from companion.vehicle import VehicleModel


class BacksteppingNtsmController:
    def __init__(self, gains: FtcGains, vehicle: VehicleModel) -> None:
        if gains.needs_vehicle:
            raise ValueError(f"{gains.source}: gains not yet derived for a vehicle (make_controller does it)")
        self.gains = gains
        self.name = gains.name
        self.m = vehicle.total_mass_kg
        self.g = vehicle.gravity_m_s2
        self.J = (vehicle.composite_inertia_diag_kg_m2() if gains.attitude_inertia == "composite"
                  else vehicle.inertia_diag_kg_m2)
        Ixx, Iyy, Izz = self.J
        # f1(x2) coefficients of spec Eq. (4)
        self._f1c = ((Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz)
        self.adaptive = gains.adaptive
        self.use_eso = gains.eso
        self.variant = gains.position_adaptation.variant
        self.tilt_max = math.radians(gains.tilt_max_deg)
        self.yaw_from_measurement = gains.extraction_yaw == "measured"
        self._wf = gains.filter_omega_rad_s
        self._wf2 = gains.filter_omega_rad_s**2
        self._2zw = 2.0 * gains.filter_zeta * gains.filter_omega_rad_s
        pe, ae = gains.position_eso, gains.attitude_eso
        self._eso_p = (pe.kappa1, pe.kappa2, pe.kappa3, pe.zeta1, pe.zeta2, pe.v,
                       pe.v ** (1.0 - pe.zeta1), pe.v ** (1.0 - pe.zeta2))
        self.thrust_axis = pe.form == "thrust_axis"
        self._eso_a = (ae.kappa1, ae.kappa2, ae.kappa3, ae.zeta1, ae.zeta2, ae.v,
                       ae.v ** (1.0 - ae.zeta1), ae.v ** (1.0 - ae.zeta2))
        # per axis (mu, gamma, lambda, b1, b2, mu / gamma, gamma / mu, mu - 1, 2 - mu): the NTSM laws'
        # constants looked up once (the same values and operations as reading the gain tables each step)
        self._ntsm_p = _ntsm_axes(gains.position)
        self._ntsm_a = _ntsm_axes(gains.attitude)
        self._ad_p = _adaptation(gains.position_adaptation)
        self._ad_a = _adaptation(gains.attitude_adaptation)
        # [limits] output_saturation: the command kept inside the rotors' limits (allocation.py)
        self._L = output_limit_constants(vehicle, gains.output_saturation)
        # [position.authority_schedule]: (k, envelope time [s], min scale, roll/pitch authority [rad/s^2])
        sch = gains.authority_schedule
        tx, ty = hover_torque_authority_nm(vehicle)
        self._sch = (sch.exponent, sch.envelope_time_s, sch.min_scale, min(tx / self.J[0], ty / self.J[1]))
        self._build_constants()
        self.reset()

    def _build_constants(self) -> None:
        """The laws' constant tuple C (ftc_laws.py), again when the actuator model changes."""
        g = self.gains
        self._C = (self.m, self.g, self.tilt_max, self._wf, self._wf2, self._2zw, g.filter_zeta,
                   self.actuator_time_constant_s, self.yaw_from_measurement, self.use_eso, self.adaptive,
                   self.thrust_axis, self.variant == "A")

    def reset(self) -> None:
        """Back to the initial estimates: rho_hat = 1, b_hat = 0, ESOs re-seeded at the next step."""
        self.rho_hat = [1.0, 1.0, 1.0, 1.0]  # U1 (Variant B), U2, U3, U4
        self.b_hat = [0.0, 0.0, 0.0, 0.0]
        self.rho_p = [1.0, 1.0, 1.0]  # Variant A: per world axis
        self.b_p = [0.0, 0.0, 0.0]
        self.eso_position = [[0.0, 0.0, 0.0] for _ in range(3)]  # [axis] -> [z1, z2, z3]
        self.ta_z1 = [0.0, 0.0, 0.0]  # thrust-axis ESO (docs/design/control.md 2.6.1): position, velocity estimates
        self.ta_z2 = [0.0, 0.0, 0.0]
        self._dT = [0.0]  # thrust error along b3 [N], negative after a loss (dT_hat)
        self.eso_attitude = [[0.0, 0.0, 0.0] for _ in range(3)]
        self.s_position = [0.0, 0.0, 0.0]
        self.s_attitude = [0.0, 0.0, 0.0]
        self.applied = [self.m * self.g, 0.0, 0.0, 0.0]
        self.produced = [self.m * self.g, 0.0, 0.0, 0.0]  # applied, through the actuator lag model
        self._xi = [0.0, 0.0]
        self._xi_dot = [0.0, 0.0]
        self._started = [0.0]  # 1: started (the ESOs and the command filter start from the first measurement)
        self._env = [0.0]  # the authority schedule's load envelope (a share of the authority, 0..)

    def note_applied(self, u: tuple[float, float, float, float] | list[float]) -> None:
        """The input actually applied after saturation/allocation (fed to the ESOs, docs/design/control.md 5.2.3)."""
        self.applied = [u[0], u[1], u[2], u[3]]

    actuator_time_constant_s = 0.0

    def set_actuator_model(self, time_constant_s: float) -> None:
        """First-order actuator (motor) lag the ESOs and adaptive laws should assume between the
        applied input and the force it produces. 0 (default, the paper's setting): instant."""
        if not (time_constant_s >= 0.0 and math.isfinite(time_constant_s)):
            raise ValueError(f"actuator time constant must be >= 0 s, got {time_constant_s}")
        self.actuator_time_constant_s = time_constant_s
        self._build_constants()

    # ------------------------------------------------------------------------------------------

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot = self.position_stage(meas, ref, dt)
        ua = self.attitude_stage(meas, x1d, x1d_dot, x1d_ddot, dt)
        U1, ua[0], ua[1] = limit_roll_pitch_first(self._L, U1, ua[0], ua[1])
        ua[2] = limit_yaw_last(self._L, U1, ua[0], ua[1], ua[2])
        out = ControlOutput(U1, (ua[0], ua[1], ua[2]), (phi_d, theta_d, ref.yaw_rad))
        self.applied = [U1, ua[0], ua[1], ua[2]]  # until the shell says otherwise (note_applied)
        return out

    def position_stage(
        self, meas: Measurement, ref: Reference, dt: float, rate_load: float = -1.0
    ) -> tuple[float, float, float, tuple[float, float, float], tuple[float, float, float],
               tuple[float, float, float]]:
        """Steps 1-3 of docs/design/control.md 2.5: position ESO, NTSM and adaptation -> U1 [N] and the filtered
        desired attitude (x1d, x1d_dot, x1d_ddot). Also the position stage of the rates cascade,
        which gives ``rate_load`` (the authority schedule's load; < 0: the attitude ESO's).
        The laws: ftc_laws.ftc_position_stage."""
        return ftc_position_stage(
            self._C, self._eso_p, self._ntsm_p, self._ad_p, self._sch, meas.position_m, meas.velocity_m_s,
            meas.euler_rad, meas.euler_rates_rad_s, meas.body_z, ref.position_m, ref.velocity_m_s,
            ref.acceleration_m_s2, ref.yaw_rad, ref.yaw_rate_rad_s, meas.euler_rad[2], dt, self.rho_hat,
            self.b_hat, self.rho_p, self.b_p, self.eso_position, self.eso_attitude, self.ta_z1, self.ta_z2,
            self._dT, self.s_position, self.applied, self.produced, self._xi, self._xi_dot, self._started,
            self._env, rate_load)

    def attitude_stage(self, meas: Measurement, x1d: tuple[float, float, float],
                       x1d_dot: tuple[float, float, float], x1d_ddot: tuple[float, float, float],
                       dt: float) -> list[float]:
        """Step 4 of docs/design/control.md 2.5: attitude ESO, NTSM (Eq. 32) and adaptation -> body torques [N*m].
        The laws: ftc_laws.ftc_attitude_stage."""
        ua = ftc_attitude_stage(self._C, self._eso_a, self._ntsm_a, self._ad_a, self.J, self._f1c, meas.euler_rad,
                                meas.euler_rates_rad_s, x1d, x1d_dot, x1d_ddot, dt, self.rho_hat, self.b_hat,
                                self.eso_attitude, self.s_attitude, self.applied, self.produced)
        return [ua[0], ua[1], ua[2]]

    def _thrust_axis_eso(self, pos: tuple[float, float, float], bz: tuple[float, float, float],
                         thrust_n: float, dt: float) -> None:
        """One step of the thrust-axis ESO (docs/design/control.md 2.6.1; the law: ftc_laws.thrust_axis_eso)."""
        thrust_axis_eso(self._eso_p, self.m, self.g, pos, bz, thrust_n, dt, self.ta_z1, self.ta_z2, self._dT)

    @property
    def dT_hat(self) -> float:
        """The thrust-axis ESO's thrust error along b3 [N] (negative after a loss)."""
        return self._dT[0]

    @dT_hat.setter
    def dT_hat(self, value: float) -> None:
        self._dT[0] = value


def _ntsm_axes(g: object) -> tuple[tuple[float, ...], ...]:
    """(mu, gamma, lambda, b1, b2, mu / gamma, gamma / mu, mu - 1, 2 - mu) per axis of an NTSM stage."""
    out = []
    for i in range(3):
        mu, gi = g.mu[i], g.gamma[i]  # type: ignore[attr-defined]
        out.append((mu, gi, g.lam[i], g.b1[i], g.b2[i], mu / gi, gi / mu, mu - 1.0, 2.0 - mu))  # type: ignore[attr-defined]
    return tuple(out)


def _adaptation(a: object) -> tuple[float, float, float, float, float, float]:
    """(delta, sigma, leakage, dead zone, rho_min, bias_max) of an adaptation table."""
    return (a.delta, a.sigma, a.leakage, a.dead_zone, a.rho_min, a.bias_max)  # type: ignore[attr-defined]
