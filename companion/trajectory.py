"""References with analytic derivatives: the paper's helix (docs/design/control.md 4.1), hover, waypoints.

A reference gives, at time t, the desired position p_d, velocity, acceleration (world, z up) and
yaw psi_d. Pure functions of t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from companion.jit import law


class Reference(NamedTuple):
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    acceleration_m_s2: tuple[float, float, float]
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class Helix:
    """p_d(t) = [r sin(w t), r cos(w t) - r, c t] + origin (docs/design/control.md 4.1: r = 0.4 m, w = pi rad/s,
    c = 0.25 m/s; "elliptical helix", circular in x-y)."""

    radius_m: float = 0.4
    omega_rad_s: float = math.pi
    climb_m_s: float = 0.25
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    t0_s: float = 0.0  # the helix starts at this time
    ramp_s: float = 0.0  # > 0: enter smoothly (speed ramps from 0; for flight, not the paper)

    def __call__(self, t: float) -> Reference:
        o = self.origin_m
        p, v, a = helix_reference(t, self.radius_m, self.omega_rad_s, self.climb_m_s, o[0], o[1], o[2], self.t0_s,
                                  self.ramp_s)
        return Reference(p, v, a, self.yaw_rad)


@law
def helix_warp(t: float, t0: float, T: float) -> tuple[float, float, float]:
    """Helix time tau(t) and its derivatives. With ramp T > 0: tau = T S(t/T) for t < T with
    S(x) = x^3 - x^4/2 (S'(0) = 0, S'(1) = 1, S''(0) = S''(1) = 0), then tau = t - T/2."""
    tau = t - t0
    if T <= 0.0:
        return tau, 1.0, 0.0
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= T:
        return tau - 0.5 * T, 1.0, 0.0
    x = tau / T
    return T * (x**3 - 0.5 * x**4), 3 * x * x - 2 * x**3, (6 * x - 6 * x * x) / T


@law
def helix_reference(t: float, r: float, w: float, climb: float, o0: float, o1: float, o2: float, t0: float,
                    ramp: float) -> tuple[tuple[float, float, float], tuple[float, float, float],
                                      tuple[float, float, float]]:
    """Position, velocity, acceleration of the helix at t (see :class:`Helix`)."""
    tau, sd, sdd = helix_warp(t, t0, ramp)
    s, c = math.sin(w * tau), math.cos(w * tau)
    vx, vy, vz = r * w * c, -r * w * s, climb  # d/dtau
    ax, ay = -r * w * w * s, -r * w * w * c
    return ((o0 + r * s, o1 + r * c - r, o2 + climb * tau), (vx * sd, vy * sd, vz * sd),
            (ax * sd * sd + vx * sdd, ay * sd * sd + vy * sdd, vz * sdd))


@dataclass(frozen=True)
class Hover:
    position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = 0.0

    def __call__(self, t: float) -> Reference:
        return Reference(self.position_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw_rad)
