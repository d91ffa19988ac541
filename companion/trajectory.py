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

    def __call__(self, t: float) -> Reference:
        tau = t - self.t0_s
        r, w = self.radius_m, self.omega_rad_s
        s, c = math.sin(w * tau), math.cos(w * tau)
        o = self.origin_m
        return Reference(
            (o[0] + r * s, o[1] + r * c - r, o[2] + self.climb_m_s * tau),
            (r * w * c, -r * w * s, self.climb_m_s),
            (-r * w * w * s, -r * w * w * c, 0.0),
            self.yaw_rad,
        )


@dataclass(frozen=True)
class Hover:
    position_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    yaw_rad: float = 0.0

    def __call__(self, t: float) -> Reference:
        return Reference(self.position_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw_rad)
