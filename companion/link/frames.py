"""The one place that converts between MAVLink/PX4/JSBSim frames (NED world, FRD body) and the
project's internal frames (world x north, y west, z up; body FLU; docs/design/architecture.md section 3).

Both conversions are the same proper rotation T = diag(1, -1, -1) (a half turn about x), so:
vectors map as (x, y, z) -> (x, -y, -z) in either direction; a body-to-world rotation R maps as
T R T; a quaternion (w, x, y, z) maps as (w, x, -y, -z); ZYX Euler angles as
(roll, pitch, yaw) -> (roll, -pitch, -yaw). Every function is its own inverse.
"""

from __future__ import annotations

from collections.abc import Sequence


def ned_to_internal(v: Sequence[float]) -> tuple[float, float, float]:
    """A world vector NED -> internal (z up, y west). Also body FRD -> FLU."""
    return (v[0], -v[1], -v[2])


internal_to_ned = ned_to_internal
frd_to_flu = ned_to_internal
flu_to_frd = ned_to_internal


def quat_ned_to_internal(q: Sequence[float]) -> tuple[float, float, float, float]:
    """Attitude quaternion (w, x, y, z), FRD-body-to-NED -> FLU-body-to-internal-world."""
    return (q[0], q[1], -q[2], -q[3])


quat_internal_to_ned = quat_ned_to_internal


def euler_ned_to_internal(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    """ZYX Euler angles of FRD-in-NED -> of FLU-in-internal-world (and back)."""
    return (roll, -pitch, -yaw)


euler_internal_to_ned = euler_ned_to_internal
