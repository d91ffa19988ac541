"""PID baseline (docs/design/control.md 3.1): the paper's gains as force/torque per unit error.

Position: u_p = m (p_d_ddot + g b3) + Kp e_p + Kd (v_d - v) + Ki int(e_p) [N], e_p = p_d - p;
then U1 and (phi_d, theta_d) by Eqs. 41-45 and the command filter of docs/design/control.md 2.4.
Attitude: u_a = Kp e_eta + Kd (x1d_dot - x2) + Ki int(e_eta) [N*m], e_eta = x1d - x1.
(Classical error sign: desired - actual; docs/design/control.md 5.2 item 10.)

``[limits] output_saturation = "roll_pitch_first"`` keeps the torque path's command inside the
rotors' limits before the mixer, as the FTC's can, and ``"roll_pitch_first_yaw_last"`` the yaw too
(allocation.py).

Anti-windup, as PX4 does where its loops saturate:
- position: an axis's integrator stops while the force it helps demand is clipped and the error
  pushes further into the clip: vertically at the thrust floor (0.1 m g) or at the rotors' total
  thrust, as PX4's PositionControl::_velocityControl freezes the vertical integrator at its thrust
  limits; horizontally at the tilt limit (PX4 uses tracking anti-windup there; conditional
  integration is the same idea without a back-calculation gain to tune);
- attitude (the torque path): the integral term is clamped to INT_LIM_FRACTION of each axis's torque
  authority, as PX4 clamps its rate integrator to MC_*R_INT_LIM (default 0.3 of the normalized
  torque; rate_control.cpp).
"""

from __future__ import annotations

import math
from typing import Any

from companion.control.allocation import (
    limit_roll_pitch_first,
    limit_yaw_last,
    normalized_torque_scale_nm,
    output_limit_constants,
)
from companion.control.common import (
    ControlOutput,
    Measurement,
    advance_command_filter,
    extract_thrust_attitude,
    wrap_pi,
)
from companion.control.ftc_laws import authority_scale
from companion.control.gains import PidGains
from companion.jit import law
from companion.trajectory import Reference
from companion.vehicle import VehicleModel

INT_LIM_FRACTION = 0.3  # PX4's MC_RR_INT_LIM / MC_PR_INT_LIM / MC_YR_INT_LIM default
NO_ESO = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # authority_scale's ESO slot: the PID has none


class PidController:
    def __init__(self, gains: PidGains, vehicle: VehicleModel) -> None:
        if gains.needs_vehicle:
            raise ValueError(f"{gains.source}: gains not yet derived for a vehicle (make_controller does it)")
        self.gains = gains
        self.name = gains.name
        self.m = vehicle.total_mass_kg
        self.g = vehicle.gravity_m_s2
        self.tilt_max = math.radians(gains.tilt_max_deg)
        self.yaw_from_measurement = gains.extraction_yaw == "measured"
        self.max_total_thrust_n = len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n
        self._tan_tilt_max = math.tan(self.tilt_max)
        # the attitude integrator's bound [rad*s] per axis: INT_LIM_FRACTION of the torque authority
        scale = normalized_torque_scale_nm(vehicle)
        self.int_attitude_max = [INT_LIM_FRACTION * abs(scale[i]) / gains.ki_attitude[i]
                                 if gains.ki_attitude[i] > 0 else math.inf for i in range(3)]
        self._wf2 = gains.filter_omega_rad_s**2
        self._2zw = 2.0 * gains.filter_zeta * gains.filter_omega_rad_s
        self._K = self._constants()
        # [limits] output_saturation: the command kept inside the rotors' limits (allocation.py)
        self._L = output_limit_constants(vehicle, gains.output_saturation)
        # [position.authority_schedule] (k, envelope time [s], min scale, unused): the rates path's load
        sch = gains.authority_schedule
        self._sch = (sch.exponent, sch.envelope_time_s, sch.min_scale, 1.0)
        self.reset()

    def reset(self) -> None:
        self.int_position = [0.0, 0.0, 0.0]
        self.int_attitude = [0.0, 0.0, 0.0]
        self._xi = [0.0, 0.0]
        self._xi_dot = [0.0, 0.0]
        self._filter_started = [0.0]  # 1 once the command filter started from the first measurement
        self._env = [0.0]  # the authority schedule's envelope (rates path)
        # estimates a logger may ask every controller for: PID has none
        self.rho_hat = [1.0, 1.0, 1.0, 1.0]
        self.b_hat = [0.0, 0.0, 0.0, 0.0]

    def note_applied(self, u: tuple[float, float, float, float] | list[float]) -> None:
        """PID has no model-based estimator to feed."""

    def _constants(self) -> tuple[float, ...]:
        """The laws' constant tuple: (m, g, tilt_max, tan(tilt_max), max total thrust, wf, wf^2,
        2 zeta wf, zeta, yaw_from_measurement)."""
        gn = self.gains
        return (self.m, self.g, self.tilt_max, self._tan_tilt_max, self.max_total_thrust_n, gn.filter_omega_rad_s,
                self._wf2, self._2zw, gn.filter_zeta, 1.0 if self.yaw_from_measurement else 0.0)

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        U1, phi_d, theta_d, x1d, x1d_dot, _ = self.position_stage(meas, ref, dt)
        gn = self.gains
        ua = pid_attitude(gn.kp_attitude, gn.kd_attitude, gn.ki_attitude, self.int_attitude_max, meas.euler_rad,
                          meas.euler_rates_rad_s, x1d, x1d_dot, dt, self.int_attitude)
        U1, tx, ty = limit_roll_pitch_first(self._L, U1, ua[0], ua[1])
        tz = limit_yaw_last(self._L, U1, tx, ty, ua[2])
        return ControlOutput(U1, (tx, ty, tz), (phi_d, theta_d, ref.yaw_rad))

    def position_stage(
        self, meas: Measurement, ref: Reference, dt: float, rate_load: float = -1.0
    ) -> tuple[float, float, float, tuple[float, float, float], tuple[float, float, float],
               tuple[float, float, float]]:
        """Position PID -> U1 [N] and the filtered desired attitude (x1d, x1d_dot, x1d_ddot).
        ``rate_load``: the rates cascade's load for the authority schedule (< 0, the torque path:
        the PID has no disturbance estimate, the schedule stays at 1)."""
        gn = self.gains
        return pid_position_stage(self._K, gn.kp_position, gn.kd_position, gn.ki_position, self._sch,
                                  meas.position_m, meas.velocity_m_s, meas.euler_rad[2], meas.body_z, ref.position_m,
                                  ref.velocity_m_s, ref.acceleration_m_s2, ref.yaw_rad, ref.yaw_rate_rad_s, dt,
                                  self.int_position, self._xi, self._xi_dot, self._filter_started, self._env,
                                  rate_load)


@law
def pid_position_stage(K: Any, kp: Any, kd: Any, ki: Any, SCH: Any, pos: Any, vel: Any, yaw_meas: float, bz: Any,
                       rp: Any, rv: Any, ra: Any, yaw_ref: float, yaw_rate_ref: float, dt: float, ip: Any, xi: Any,
                       xid: Any, started: Any, env: Any, rate_load: float
                       ) -> tuple[float, float, float, tuple[float, float, float],
                                  tuple[float, float, float], tuple[float, float, float]]:
    """Position PID with gravity and reference feed-forward -> U1 [N], (phi_d, theta_d), and the
    command-filtered attitude; the integrators are updated in place (``pid_integrate_position``)."""
    m, g, tilt_max, tan_tilt, max_thrust, wf, wf2, two_zw, zeta, yaw_meas_on = K
    e0, e1, e2 = rp[0] - pos[0], rp[1] - pos[1], rp[2] - pos[2]
    # the authority schedule on the feedback (as the FTC's; only the rates path gives a load)
    r = authority_scale(SCH, NO_ESO, dt, env, rate_load) if rate_load >= 0.0 else 1.0
    up0 = m * ra[0] + r * (kp[0] * e0 + kd[0] * (rv[0] - vel[0]) + ki[0] * ip[0])
    up1 = m * ra[1] + r * (kp[1] * e1 + kd[1] * (rv[1] - vel[1]) + ki[1] * ip[1])
    up2 = m * ra[2] + r * (kp[2] * e2 + kd[2] * (rv[2] - vel[2]) + ki[2] * ip[2])
    up2 += m * g
    yaw_x = yaw_meas if yaw_meas_on > 0.5 else yaw_ref
    upz_min = 0.1 * m * g
    U1, phi_d, theta_d = extract_thrust_attitude(up0, up1, up2, yaw_x, bz, upz_min, tilt_max)
    pid_integrate_position(up0, up1, up2, e0, e1, e2, U1, upz_min, max_thrust, tan_tilt, dt, ip)
    if started[0] == 0.0:
        xi[0], xi[1] = phi_d, theta_d
        started[0] = 1.0
    x1d = (xi[0], xi[1], yaw_ref)
    x1d_dot = (xid[0], xid[1], yaw_rate_ref)
    acc0 = wf2 * (phi_d - xi[0]) - two_zw * xid[0]
    acc1 = wf2 * (theta_d - xi[1]) - two_zw * xid[1]
    advance_command_filter(xi, xid, phi_d, theta_d, wf, zeta, dt)
    return U1, phi_d, theta_d, x1d, x1d_dot, (acc0, acc1, 0.0)


@law
def pid_integrate_position(up0: float, up1: float, up2: float, e0: float, e1: float, e2: float, thrust_n: float,
                           upz_min: float, max_thrust: float, tan_tilt: float, dt: float, ip: Any) -> None:
    """The position integrators, each frozen while its force is clipped and its error pushes further
    into the clip (the module docstring)."""
    low, high = up2 < upz_min, thrust_n > max_thrust
    if not ((low and e2 < 0.0) or (high and e2 > 0.0)):
        ip[2] += dt * e2
    lim = (up2 if up2 > upz_min else upz_min) * tan_tilt
    tilted = up0 * up0 + up1 * up1 > lim * lim
    if not (tilted and e0 * up0 > 0.0):
        ip[0] += dt * e0
    if not (tilted and e1 * up1 > 0.0):
        ip[1] += dt * e1


@law
def pid_attitude(kp: Any, kd: Any, ki: Any, int_max: Any, eta: Any, x2: Any, x1d: Any, x1d_dot: Any, dt: float,
                 ia: Any) -> tuple[float, float, float]:
    """Attitude PID -> body torques [N*m]; the integral (clamped to ``int_max``) updated in place."""
    u0 = u1 = u2 = 0.0
    for i in range(3):
        e = x1d[i] - eta[i]
        if i == 2:
            e = wrap_pi(e)
        u = kp[i] * e + kd[i] * (x1d_dot[i] - x2[i]) + ki[i] * ia[i]
        if i == 0:
            u0 = u
        elif i == 1:
            u1 = u
        else:
            u2 = u
        lim, v = int_max[i], ia[i] + dt * e
        ia[i] = lim if v > lim else (-lim if v < -lim else v)
    return (u0, u1, u2)
