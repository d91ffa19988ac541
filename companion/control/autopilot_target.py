"""Body rates for an autopilot that holds the integral of the rates it is sent.

ArduCopter's GUIDED_NOGPS does not pass body rates to its rate loop: ``input_rate_bf_roll_pitch_yaw``
integrates them into an attitude target and its attitude controller pulls the vehicle toward it with
ATC_ANG_*_P (``AC_AttitudeControl::attitude_controller_run_quat``). The companion runs its own attitude
loop, so that target only fights it: it keeps a heading the cascade has yielded and, under a rotor
fault, spends on yaw the motor room roll and pitch need (docs/design/conformance.md).

:func:`rates_cancelling_target_hold` adds to the rates sent P e, with e the rotation from the autopilot's
target (its ATTITUDE_TARGET) to the measured attitude in body axes and P the autopilot's ATC_ANG_*_P.
The target then moves at the rates sent plus P e, toward the vehicle; the autopilot's correction,
-P e with its linear law, cancels the added term, so its rate loop sees the rates the cascade wants and
the target's error to the vehicle decays at P. This holds while the attitude law is linear:
ATC_ACCEL_*_MAX 0 (companion_guided.parm), else ``sqrt_controller`` bends it beyond a few degrees.
Pure: a function of its inputs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

V3 = tuple[float, float, float]


def rotation_vector(q_from: Sequence[float], q_to: Sequence[float]) -> V3:
    """The rotation vector [rad] of q_from^-1 * q_to, in q_from's body axes (the short way round)."""
    aw, ax, ay, az = q_from[0], -q_from[1], -q_from[2], -q_from[3]
    bw, bx, by, bz = q_to[0], q_to[1], q_to[2], q_to[3]
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (0.0, 0.0, 0.0)
    k = 2.0 * math.atan2(n, w) / n
    return (x * k, y * k, z * k)


def rates_cancelling_target_hold(rates: Sequence[float], q_measured: Sequence[float], q_target: Sequence[float],
                                 angle_p: Sequence[float], max_correction_rad_s: float = 3.0) -> V3:
    """``rates`` [rad/s, body FLU] plus angle_p * (rotation from the autopilot's target to the measured
    attitude), each axis' addition capped at ``max_correction_rad_s`` (a stale or reset target does not
    turn into a large rate)."""
    e = rotation_vector(q_target, q_measured)
    c = max_correction_rad_s
    return (rates[0] + max(-c, min(c, angle_p[0] * e[0])), rates[1] + max(-c, min(c, angle_p[1] * e[1])),
            rates[2] + max(-c, min(c, angle_p[2] * e[2])))
