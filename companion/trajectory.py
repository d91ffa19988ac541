"""References with analytic derivatives: the paper's helix (CONTROL_SPEC 4.1), hover, waypoints.

A reference gives, at time t, the desired position p_d, velocity, acceleration (world, z up) and
yaw psi_d. Pure functions of t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


class Reference(NamedTuple):
    position_m: tuple[float, float, float]
    velocity_m_s: tuple[float, float, float]
    acceleration_m_s2: tuple[float, float, float]
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class Helix:
    """p_d(t) = [r sin(w t), r cos(w t) - r, c t] + origin (spec 4.1: r = 0.4 m, w = pi rad/s,
    c = 0.25 m/s; "elliptical helix", circular in x-y)."""

    radius_m: float = 0.4
    omega_rad_s: float = math.pi
    climb_m_s: float = 0.25
    origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    t0_s: float = 0.0  # the helix starts at this time
    ramp_s: float = 0.0  # > 0: enter smoothly (speed ramps from 0; for flight, not the paper)

    def _warp(self, t: float) -> tuple[float, float, float]:
        """Helix time tau(t) and its derivatives. With ramp_s = T: tau = T S(t/T) for t < T with
        S(x) = x^3 - x^4/2 (S'(0) = 0, S'(1) = 1, S''(0) = S''(1) = 0), then tau = t - T/2."""
        tau = t - self.t0_s
        T = self.ramp_s
        if T <= 0.0:
            return tau, 1.0, 0.0
        if tau <= 0.0:
            return 0.0, 0.0, 0.0
        if tau >= T:
            return tau - 0.5 * T, 1.0, 0.0
        x = tau / T
        return T * (x**3 - 0.5 * x**4), 3 * x * x - 2 * x**3, (6 * x - 6 * x * x) / T

    def __call__(self, t: float) -> Reference:
        tau, sd, sdd = self._warp(t)
        r, w = self.radius_m, self.omega_rad_s
        s, c = math.sin(w * tau), math.cos(w * tau)
        o = self.origin_m
        vx, vy, vz = r * w * c, -r * w * s, self.climb_m_s  # d/dtau
        ax, ay = -r * w * w * s, -r * w * w * c
        return Reference(
            (o[0] + r * s, o[1] + r * c - r, o[2] + self.climb_m_s * tau),
            (vx * sd, vy * sd, vz * sd),
            (ax * sd * sd + vx * sdd, ay * sd * sd + vy * sdd, vz * sdd),
            self.yaw_rad,
        )


@dataclass(frozen=True)
class Hover:
    position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = 0.0

    def __call__(self, t: float) -> Reference:
        return Reference(self.position_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw_rad)
