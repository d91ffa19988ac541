"""Attitude helpers in the project's internal frames (world z-up, body FLU).

Quaternions are (w, x, y, z), body-to-world. Euler angles are ZYX (roll phi, pitch theta,
yaw psi) with R = Rz(psi) Ry(theta) Rx(phi) (docs/design/control.md section 0). Conversions between
NED/FRD and these frames live only in ``companion/link/frames.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.jit import law

Quat = tuple[float, float, float, float]


@law
def quat_to_matrix(q: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


@law
def world_to_body(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """R^T v: a world-frame vector (z up) in the body frame (FLU), for the body-to-world quaternion q.
    Written out: it runs for every telemetry sample (the SITL's ODOMETRY and HIGHRES_IMU, and the
    campaigns' estimator input, which must be the same numbers)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z)) * v[0] + 2 * (x * y + w * z) * v[1] + 2 * (x * z - w * y) * v[2],
            2 * (x * y - w * z) * v[0] + (1 - 2 * (x * x + z * z)) * v[1] + 2 * (y * z + w * x) * v[2],
            2 * (x * z + w * y) * v[0] + 2 * (y * z - w * x) * v[1] + (1 - 2 * (x * x + y * y)) * v[2])


@law
def quat_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a unit quaternion, ZYX convention."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(1.0 if s > 1.0 else (-1.0 if s < -1.0 else s))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@law
def euler_rates_from_body(
    roll: float, pitch: float, p: float, q: float, r: float
) -> tuple[float, float, float]:
    """eta_dot = W(eta) omega_b (docs/design/control.md section 0)."""
    sphi, cphi = math.sin(roll), math.cos(roll)
    cth = math.cos(pitch)
    tth = math.tan(pitch)
    return (
        p + sphi * tth * q + cphi * tth * r,
        cphi * q - sphi * r,
        (sphi * q + cphi * r) / cth,
    )


@law
def body_rates_from_euler(
    roll: float, pitch: float, droll: float, dpitch: float, dyaw: float
) -> tuple[float, float, float]:
    """omega_b = W(eta)^-1 eta_dot."""
    sphi, cphi = math.sin(roll), math.cos(roll)
    sth, cth = math.sin(pitch), math.cos(pitch)
    return (
        droll - sth * dyaw,
        cphi * dpitch + sphi * cth * dyaw,
        -sphi * dpitch + cphi * cth * dyaw,
    )
