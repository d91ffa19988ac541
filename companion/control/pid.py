"""PID baseline (CONTROL_SPEC 3.1): the paper's gains as force/torque per unit error.

Position: u_p = m (p_d_ddot + g b3) + Kp e_p + Kd (v_d - v) + Ki int(e_p) [N], e_p = p_d - p;
then U1 and (phi_d, theta_d) by Eqs. 41-45 and the command filter of spec 2.4.
Attitude: u_a = Kp e_eta + Kd (x1d_dot - x2) + Ki int(e_eta) [N*m], e_eta = x1d - x1.
(Classical error sign: desired - actual; spec 5.2 item 10.)

Anti-windup, as PX4 does where its loops saturate (issue #11):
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

from companion.control.allocation import normalized_torque_scale_nm
from companion.control.common import (
    ControlOutput,
    Measurement,
    advance_command_filter,
    extract_thrust_attitude,
    wrap_pi,
)
from companion.control.gains import PidGains
from companion.trajectory import Reference
from companion.vehicle import VehicleModel

INT_LIM_FRACTION = 0.3  # PX4's MC_RR_INT_LIM / MC_PR_INT_LIM / MC_YR_INT_LIM default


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
        self.reset()

    def reset(self) -> None:
        self.int_position = [0.0, 0.0, 0.0]
        self.int_attitude = [0.0, 0.0, 0.0]
        self._xi = [0.0, 0.0]
        self._xi_dot = [0.0, 0.0]
        self._filter_started = False
        # estimates a logger may ask every controller for: PID has none
        self.rho_hat = [1.0, 1.0, 1.0, 1.0]
        self.b_hat = [0.0, 0.0, 0.0, 0.0]

    def note_applied(self, u: tuple[float, float, float, float] | list[float]) -> None:
        """PID has no model-based estimator to feed."""

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        U1, phi_d, theta_d, x1d, x1d_dot, _ = self.position_stage(meas, ref, dt)
        gn = self.gains
        eta, x2 = meas.euler_rad, meas.euler_rates_rad_s
        ia = self.int_attitude
        ua = [0.0, 0.0, 0.0]
        for i in range(3):
            e = x1d[i] - eta[i]
            if i == 2:
                e = wrap_pi(e)
            ua[i] = gn.kp_attitude[i] * e + gn.kd_attitude[i] * (x1d_dot[i] - x2[i]) \
                + gn.ki_attitude[i] * ia[i]
            lim, v = self.int_attitude_max[i], ia[i] + dt * e
            ia[i] = lim if v > lim else (-lim if v < -lim else v)
        return ControlOutput(U1, (ua[0], ua[1], ua[2]), (phi_d, theta_d, ref.yaw_rad))

    def position_stage(
        self, meas: Measurement, ref: Reference, dt: float
    ) -> tuple[float, float, float, tuple[float, float, float], tuple[float, float, float],
               tuple[float, float, float]]:
        """Position PID -> U1 [N] and the filtered desired attitude (x1d, x1d_dot, x1d_ddot)."""
        gn = self.gains
        m, g = self.m, self.g
        pos, vel = meas.position_m, meas.velocity_m_s
        rp, rv, ra = ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2
        ip = self.int_position
        up = [0.0, 0.0, 0.0]
        err = [0.0, 0.0, 0.0]
        for i in range(3):
            e = err[i] = rp[i] - pos[i]
            up[i] = m * ra[i] + gn.kp_position[i] * e + gn.kd_position[i] * (rv[i] - vel[i]) \
                + gn.ki_position[i] * ip[i]
        up[2] += m * g
        yaw_x = meas.euler_rad[2] if self.yaw_from_measurement else ref.yaw_rad
        upz_min = 0.1 * m * g
        U1, phi_d, theta_d = extract_thrust_attitude(up[0], up[1], up[2], yaw_x, meas.body_z, upz_min,
                                                     self.tilt_max)
        self._integrate_position(up, err, U1, upz_min, dt)
        xi, xid = self._xi, self._xi_dot
        if not self._filter_started:
            xi[0], xi[1] = phi_d, theta_d
            self._filter_started = True
        x1d = (xi[0], xi[1], ref.yaw_rad)
        x1d_dot = (xid[0], xid[1], ref.yaw_rate_rad_s)
        acc0 = self._wf2 * (phi_d - xi[0]) - self._2zw * xid[0]
        acc1 = self._wf2 * (theta_d - xi[1]) - self._2zw * xid[1]
        advance_command_filter(xi, xid, phi_d, theta_d, self.gains.filter_omega_rad_s, self.gains.filter_zeta, dt)
        return U1, phi_d, theta_d, x1d, x1d_dot, (acc0, acc1, 0.0)

    def _integrate_position(self, up: list[float], err: list[float], thrust_n: float, upz_min: float,
                            dt: float) -> None:
        """The position integrators, each frozen while its force is clipped and its error pushes
        further into the clip (the module docstring)."""
        ip = self.int_position
        low, high = up[2] < upz_min, thrust_n > self.max_total_thrust_n
        if not ((low and err[2] < 0.0) or (high and err[2] > 0.0)):
            ip[2] += dt * err[2]
        lim = (up[2] if up[2] > upz_min else upz_min) * self._tan_tilt_max
        tilted = up[0] * up[0] + up[1] * up[1] > lim * lim
        if not (tilted and err[0] * up[0] > 0.0):
            ip[0] += dt * err[0]
        if not (tilted and err[1] * up[1] > 0.0):
            ip[1] += dt * err[1]
