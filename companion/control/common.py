"""Shared pieces of the controllers (docs/design/control.md sections 2.1, 2.2, 2.4, 5.2).

* ``sig``  : sig^a(x) = |x|^a sign(x), sign(0) = 0 (docs/design/control.md 2.1; never a negative exponent, 5.2.1)
* ``fal``  : Han's fal(e, zeta, v), continuous at |e| = v (Eq. 31)
* ``extract_thrust_attitude``: U1 = u_p . R b3 and (phi_d, theta_d) from u_p (Eqs. 41-45)
* ``advance_command_filter``: second-order filter giving x1d, x1d_dot, x1d_ddot (docs/design/control.md 2.4)
* ``Measurement``: what a controller reads (position, velocity, Euler angles and rates, R b3)

Hot-path helpers take and return plain floats.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

from companion.jit import law
from companion.rotation import euler_rates_from_body, quat_to_euler


def sig(x: float, a: float) -> float:
    """|x|^a * sign(x), with sign(0) = 0 (a > 0)."""
    return math.copysign(abs(x) ** a, x) if x != 0.0 else 0.0


def fal(e: float, zeta: float, v: float) -> float:
    """Han's fal: |e|^zeta sign(e) outside [-v, v], e / v^(1 - zeta) inside (continuous)."""
    if e > v:
        return e**zeta
    if e < -v:
        return -((-e) ** zeta)
    return e / v ** (1.0 - zeta)


@law
def eso_step(z: list[float], e: float, model: float, dt: float, k1: float, k2: float, k3: float,
             zeta1: float, zeta2: float, v: float, v1: float, v2: float) -> None:
    """One forward-Euler step of the third-order nonlinear ESO (Eqs. 30-31, 37), in place:
    z1' = z2 - k1 e, z2' = z3 - k2 fal(e, zeta1, v) + model, z3' = -k3 fal(e, zeta2, v), with
    e = z1 - y passed in (so that an angle error can be wrapped first). v1 = v^(1 - zeta1),
    v2 = v^(1 - zeta2) are precomputed. ``model`` is the known part of y_ddot."""
    fe1 = e**zeta1 if e > v else (-((-e) ** zeta1) if e < -v else e / v1)
    fe2 = e**zeta2 if e > v else (-((-e) ** zeta2) if e < -v else e / v2)
    z0, zd, zz = z[0], z[1], z[2]
    z[0] = z0 + dt * (zd - k1 * e)
    z[1] = zd + dt * (zz - k2 * fe1 + model)
    z[2] = zz - dt * k3 * fe2


@law
def wrap_pi(a: float) -> float:
    """Angle wrapped into [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Measurement(NamedTuple):
    """Controller input: world (z up) position/velocity, ZYX Euler angles, Euler-angle rates
    x2 = W(eta) omega_b (docs/design/control.md 1.5), body rates, and the body z axis R b3 in the world."""

    t_s: float
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    euler_rates_rad_s: tuple[float, float, float]
    body_rates_rad_s: tuple[float, float, float]
    body_z: tuple[float, float, float]


def measure(t: float, position: Sequence[float], velocity: Sequence[float], attitude_q: Sequence[float],
            body_rates: Sequence[float]) -> Measurement:
    """Build a :class:`Measurement` from a state with a (w, x, y, z) body-to-world quaternion."""
    roll, pitch, yaw = quat_to_euler(attitude_q)
    p, q, r = body_rates[0], body_rates[1], body_rates[2]
    rates = euler_rates_from_body(roll, pitch, p, q, r)
    w, x, y, z = attitude_q[0], attitude_q[1], attitude_q[2], attitude_q[3]
    bz = (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))
    return Measurement(t, (position[0], position[1], position[2]),
                       (velocity[0], velocity[1], velocity[2]), (roll, pitch, yaw), rates,
                       (p, q, r), bz)


class ControlOutput(NamedTuple):
    """U1 [N] and body torques U2..U4 [N*m], with the attitude the position loop asked for."""

    thrust_n: float
    torque_nm: tuple[float, float, float]
    attitude_sp_rad: tuple[float, float, float]

    @property
    def u(self) -> tuple[float, float, float, float]:
        return (self.thrust_n, self.torque_nm[0], self.torque_nm[1], self.torque_nm[2])


@law
def extract_thrust_attitude(
    upx: float, upy: float, upz: float, yaw_d: float, body_z: Sequence[float],
    upz_min: float, tilt_max_rad: float,
) -> tuple[float, float, float]:
    """(U1, phi_d, theta_d) from the desired force u_p (Eqs. 41-45).

    U1 = u_p . R b3 (projection on the current body z axis), phi_d = asin((u_px s - u_py c)/|u_p|),
    theta_d = atan2(u_px c + u_py s, u_pz), with u_pz >= upz_min (docs/design/control.md 5.2 item 6) and |phi_d|,
    |theta_d| <= tilt_max_rad.
    """
    if upz < upz_min:
        upz = upz_min
    U1 = upx * body_z[0] + upy * body_z[1] + upz * body_z[2]
    n = math.sqrt(upx * upx + upy * upy + upz * upz)
    s, c = math.sin(yaw_d), math.cos(yaw_d)
    a = (upx * s - upy * c) / n
    phi = math.asin(1.0 if a > 1.0 else (-1.0 if a < -1.0 else a))
    theta = math.atan2(upx * c + upy * s, upz)
    if phi > tilt_max_rad:
        phi = tilt_max_rad
    elif phi < -tilt_max_rad:
        phi = -tilt_max_rad
    if theta > tilt_max_rad:
        theta = tilt_max_rad
    elif theta < -tilt_max_rad:
        theta = -tilt_max_rad
    return U1, phi, theta


@law
def advance_command_filter(xi: list[float], xi_dot: list[float], raw0: float, raw1: float, wf: float,
                           zeta: float, dt: float) -> None:
    """Advance the two-channel command filter xi_ddot = wf^2 (raw - xi) - 2 zeta wf xi_dot
    (docs/design/control.md 2.4) by dt [s], in place. Forward Euler, in sub-steps of at most 0.5/wf when wf*dt > 1:
    one step at 1 kHz and at 250 Hz with wf = 200 rad/s, several at a slow telemetry rate (at
    100 Hz a single step sits on the stability limit wf*dt = 2 and the filter rings: the rates
    cascade did not fly the helix at --rate 100 before this)."""
    wdt = wf * dt
    n = int(wdt / 0.5) + 1 if wdt > 1.0 else 1
    h = dt / n
    wf2, two_zw = wf * wf, 2.0 * zeta * wf
    for _ in range(n):
        a0 = wf2 * (raw0 - xi[0]) - two_zw * xi_dot[0]
        a1 = wf2 * (raw1 - xi[1]) - two_zw * xi_dot[1]
        xi[0] += h * xi_dot[0]
        xi[1] += h * xi_dot[1]
        xi_dot[0] += h * a0
        xi_dot[1] += h * a1


