"""The companion's setpoints as PX4 reads them (docs/design/mavlink.md 1.1, 1.4), pure: a
SET_ATTITUDE_TARGET (type_mask 128: body rates + thrust; 7: attitude + thrust; THROTTLE_IGNORE is
neither a setpoint nor proof of life, PX4 PR #27627) or a SET_ACTUATOR_CONTROL_TARGET group 0
(normalized torques + thrust, the bundled SITL's torque input) -> the core's Setpoint, or why not.
"""

from __future__ import annotations

import math
from typing import Any

from companion.link import frames
from sitl.autopilot.core import Setpoint
from sitl.mavlink_io import mavlink

INVALID = "invalid"  # not finite, or a degenerate quaternion: counted
IGNORED = "ignored"  # not a setpoint (THROTTLE_IGNORE, nothing to use)
REJECTED = "rejected"  # ArduCopter: ill-defined, and the vehicle stops (mode_guided.init)
RATE_IGNORE_BITS = 1 | 2 | 4  # ATTITUDE_TARGET_TYPEMASK_BODY_{ROLL,PITCH,YAW}_RATE_IGNORE


def attitude_target(m: Any, t: float) -> Setpoint | str:
    """SET_ATTITUDE_TARGET at sim time t [s] -> a rates or attitude setpoint, INVALID or IGNORED."""
    mask = m.type_mask
    if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        return IGNORED
    thrust = m.thrust
    if not math.isfinite(thrust):
        return INVALID
    thrust = min(max(thrust, 0.0), 1.0)
    use_att = not (mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
    use_rates = not (mask & 1) and not (mask & 2)
    yaw_ignored = bool(mask & 4)
    if use_rates and not use_att:
        r = [m.body_roll_rate, m.body_pitch_rate, math.nan if yaw_ignored else m.body_yaw_rate]
        if not all(math.isfinite(x) for x in r[:2]) or (not yaw_ignored and not math.isfinite(r[2])):
            return INVALID
        return Setpoint(t, "rates", thrust, rates=frames.frd_to_flu(r))
    if use_att:
        q = list(m.q)
        n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else 0.0
        if not 0.5 < n < 1.5:
            return INVALID
        qi = frames.quat_ned_to_internal([c / n for c in q])
        yr = -m.body_yaw_rate if (not yaw_ignored and math.isfinite(m.body_yaw_rate)) else math.nan
        return Setpoint(t, "attitude", thrust, q=qi, yaw_rate=yr)
    return IGNORED


def actuator_control(m: Any, t: float) -> Setpoint | str:
    """SET_ACTUATOR_CONTROL_TARGET group 0 -> a torque setpoint (controls clipped to PX4's ranges)."""
    if m.group_mlx != 0:
        return IGNORED
    c = list(m.controls[:4])
    if not all(math.isfinite(x) for x in c):
        return INVALID
    torque = frames.frd_to_flu([min(max(x, -1.0), 1.0) for x in c[:3]])
    return Setpoint(t, "torque", min(max(c[3], 0.0), 1.0), torque=torque)


def ardupilot_attitude_target(m: Any, t: float) -> Setpoint | str:
    """SET_ATTITUDE_TARGET as ArduCopter reads it (``GCS_MAVLINK_Copter::handle_message_set_attitude_target``):
    THROTTLE_IGNORE, body rates given for some axes but not all, or a quaternion in use whose norm is
    off 1 by more than 1e-3 are ill-defined: REJECTED (ArduCopter re-initialises guided and stops);
    otherwise as PX4 reads it."""
    mask = m.type_mask
    if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        return REJECTED
    if (mask & RATE_IGNORE_BITS) not in (0, RATE_IGNORE_BITS):
        return REJECTED
    if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        q = list(m.q)
        if not all(math.isfinite(c) for c in q) or abs(math.sqrt(sum(c * c for c in q)) - 1.0) > 1e-3:
            return REJECTED
    return attitude_target(m, t)
