"""ArduCopter's attitude controller (``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp``), in the
project's internal frames (world z up, body FLU: the thrust vector is +z; ArduPilot's FRD/NED algebra
is the same up to that sign, which the symmetric limits do not see). Pure: state in the object,
inputs and dt per call.

What GUIDED_NOGPS asks of it (``ModeGuided::angle_control_run``):

* body rates -> ``input_rate_bf_roll_pitch_yaw_rads``: the attitude target is rotated by the target
  rate over dt (``update_attitude_target``), the target rate slews toward the demand by at most
  ATC_ACCEL_*_MAX dt (``input_shaping_ang_vel``, no rate time constant in guided), so a zero-rate
  demand *holds* the integrated attitude ("fully stabilised");
* a quaternion -> ``input_quaternion``: the target rate comes from ``input_shaping_angle`` (the
  ATC_INPUT_TC sqrt shaping of the error to the demanded attitude, acceleration-limited);
* then ``attitude_controller_run_quat``: the error split into thrust-vector and heading rotations
  (``thrust_heading_rotation_angles``, the heading error limited to what saturates the yaw rate loop,
  at most 45 deg, the target dragged along), each axis through ``sqrt_controller`` with ATC_ANG_*_P and
  half the acceleration limit (clamped to 40..720 deg/s/s roll/pitch, 10..120 yaw), ATC_RATE_*_MAX, the
  target rate fed forward in body axes, scaled down between 30 and 60 deg of thrust error and yaw left
  to the gyro above 60.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.control.common import wrap_pi
from sitl.autopilot.ardupilot_control import inv_sqrt_controller, sqrt_controller
from sitl.autopilot.control import qinv, qmul

Quat = tuple[float, float, float, float]
V3 = tuple[float, float, float]

THRUST_ERROR_ANGLE_RAD = math.radians(30.0)  # AC_ATTITUDE_THRUST_ERROR_ANGLE
YAW_MAX_ERROR_ANGLE_RAD = math.radians(45.0)  # AC_ATTITUDE_YAW_MAX_ERROR_ANGLE
ACCEL_RP_CONTROLLER_RAD_S2 = (math.radians(40.0), math.radians(720.0))  # AC_ATTITUDE_ACCEL_RP_CONTROLLER_MIN/MAX
ACCEL_Y_CONTROLLER_RAD_S2 = (math.radians(10.0), math.radians(120.0))  # AC_ATTITUDE_ACCEL_Y_CONTROLLER_MIN/MAX


def from_axis_angle(v: Sequence[float]) -> Quat:
    """``Quaternion::from_axis_angle(Vector3f)``: the rotation by |v| about v."""
    th = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if th < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * th) / th
    return (math.cos(0.5 * th), v[0] * s, v[1] * s, v[2] * s)


def to_axis_angle(q: Sequence[float]) -> V3:
    """``Quaternion::to_axis_angle``: the rotation vector (angle in [-pi, pi] about the axis)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (0.0, 0.0, 0.0)
    th = 2.0 * math.atan2(n, w)
    if th > math.pi:
        th -= 2.0 * math.pi
    elif th < -math.pi:
        th += 2.0 * math.pi
    return (x / n * th, y / n * th, z / n * th)


def rotate(q: Sequence[float], v: Sequence[float]) -> V3:
    """q * v * q^-1 (``Quaternion * Vector3f``)."""
    r = qmul(qmul(q, (0.0, v[0], v[1], v[2])), qinv(q))
    return (r[1], r[2], r[3])


def normalised(q: Sequence[float]) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n) if n > 0.0 else (1.0, 0.0, 0.0, 0.0)


def thrust_vector_rotation_angles(q_target: Quat, q_body: Quat) -> tuple[Quat, V3, float]:
    """(thrust-vector correction in body axes, error (x, y, heading z) [rad], thrust error angle [rad])."""
    up = (0.0, 0.0, 1.0)
    t_vec = rotate(q_target, up)
    b_vec = rotate(q_body, up)
    cross = (b_vec[1] * t_vec[2] - b_vec[2] * t_vec[1], b_vec[2] * t_vec[0] - b_vec[0] * t_vec[2],
             b_vec[0] * t_vec[1] - b_vec[1] * t_vec[0])
    angle = math.acos(max(-1.0, min(1.0, b_vec[0] * t_vec[0] + b_vec[1] * t_vec[1] + b_vec[2] * t_vec[2])))
    n = math.sqrt(cross[0] ** 2 + cross[1] ** 2 + cross[2] ** 2)
    axis = up if n < 1e-12 or angle == 0.0 else (cross[0] / n, cross[1] / n, cross[2] / n)
    axis_b = rotate(qinv(q_body), axis)
    corr = from_axis_angle((axis_b[0] * angle, axis_b[1] * angle, axis_b[2] * angle))
    rp = to_axis_angle(corr)
    heading = qmul(qmul(qinv(corr), qinv(q_body)), q_target)
    return corr, (rp[0], rp[1], to_axis_angle(heading)[2]), angle


class AttitudeControl:
    """The attitude target and its rate, and the controller that turns them into body-rate targets."""

    def __init__(self) -> None:
        self.q_target: Quat = (1.0, 0.0, 0.0, 0.0)
        self.ang_vel_target: V3 = (0.0, 0.0, 0.0)  # body frame of the target [rad/s]
        self.thrust_error_rad = 0.0
        self.angle_p: V3 = (4.5, 4.5, 4.5)
        self.accel_max: V3 = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))
        self.rate_max: V3 = (0.0, 0.0, 0.0)  # ATC_RATE_*_MAX [rad/s], 0: none
        self.input_tc = 0.15
        self.rate_ff = True
        self.yaw_rate_kp = 0.18

    def set_params(self, get: object) -> None:
        g = get  # the parameter store's get
        self.angle_p = (g("ATC_ANG_RLL_P"), g("ATC_ANG_PIT_P"), g("ATC_ANG_YAW_P"))  # type: ignore[operator]
        self.accel_max = tuple(math.radians(g(n) / 100.0)  # type: ignore[operator,assignment]
                               for n in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX", "ATC_ACCEL_Y_MAX"))
        self.rate_max = tuple(math.radians(g(n))  # type: ignore[operator,assignment]
                              for n in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"))
        self.input_tc = g("ATC_INPUT_TC")  # type: ignore[operator]
        self.rate_ff = bool(g("ATC_RATE_FF_ENAB"))  # type: ignore[operator]
        self.yaw_rate_kp = g("ATC_RAT_YAW_P")  # type: ignore[operator]

    def reset(self, q_body: Sequence[float]) -> None:
        """``reset_target_and_rate``: the target at the vehicle's attitude, zero rates."""
        self.q_target = normalised(q_body)
        self.ang_vel_target = (0.0, 0.0, 0.0)

    def update_attitude_target(self, dt: float) -> None:
        w = self.ang_vel_target
        self.q_target = normalised(qmul(self.q_target, from_axis_angle((w[0] * dt, w[1] * dt, w[2] * dt))))

    def input_rate_bf(self, rates: Sequence[float], dt: float) -> None:
        """``input_rate_bf_roll_pitch_yaw_rads`` (body FLU rad/s)."""
        self.update_attitude_target(dt)
        if self.rate_ff:
            w, a = self.ang_vel_target, self.accel_max
            self.ang_vel_target = (_slew(w[0], rates[0], a[0], dt), _slew(w[1], rates[1], a[1], dt),
                                   _slew(w[2], rates[2], a[2], dt))
        else:
            self.q_target = normalised(qmul(self.q_target, from_axis_angle((rates[0] * dt, rates[1] * dt,
                                                                            rates[2] * dt))))
            self.ang_vel_target = (0.0, 0.0, 0.0)

    def input_quaternion(self, q_desired: Sequence[float], dt: float) -> None:
        """``input_quaternion`` with a zero body-rate demand (what GUIDED_NOGPS's attitude input sends)."""
        self.update_attitude_target(dt)
        if self.rate_ff:
            err = to_axis_angle(qmul(qinv(self.q_target), q_desired))
            w, a, m = self.ang_vel_target, self.accel_max, self.rate_max
            self.ang_vel_target = tuple(  # type: ignore[assignment]
                input_shaping_angle(wrap_pi(err[i]), self.input_tc, a[i], w[i], 0.0, m[i], dt) for i in range(3))
        else:
            self.q_target = normalised(q_desired)
            self.ang_vel_target = (0.0, 0.0, 0.0)

    def run_quat(self, q_body: Sequence[float], gyro: Sequence[float], dt: float) -> V3:
        """``attitude_controller_run_quat``: the body-rate targets [rad/s, FLU] for the rate PIDs."""
        qb = normalised(q_body)
        corr, err, self.thrust_error_rad = thrust_vector_rotation_angles(self.q_target, qb)
        err = self._limit_heading_error(qb, corr, err)
        p, a = self.angle_p, self.accel_max
        lim = (_clamp(a[0] / 2.0, *ACCEL_RP_CONTROLLER_RAD_S2), _clamp(a[1] / 2.0, *ACCEL_RP_CONTROLLER_RAD_S2),
               _clamp(a[2] / 2.0, *ACCEL_Y_CONTROLLER_RAD_S2))
        w = [sqrt_controller(err[i], p[i], lim[i], dt) if a[i] > 0.0 else p[i] * err[i] for i in range(3)]
        w = list(ang_vel_limit(w, self.rate_max))
        ff = rotate(qmul(qinv(qb), self.q_target), self.ang_vel_target)
        te, lim30 = self.thrust_error_rad, THRUST_ERROR_ANGLE_RAD
        if te > 2.0 * lim30:
            w[2] = gyro[2]
        elif te > lim30:
            k = 1.0 - (te - lim30) / lim30
            w[0] += ff[0] * k
            w[1] += ff[1] * k
            w[2] = gyro[2] * (1.0 - k) + (w[2] + ff[2]) * k
        else:
            w = [w[0] + ff[0], w[1] + ff[1], w[2] + ff[2]]
        return (w[0], w[1], w[2])

    def _limit_heading_error(self, qb: Quat, corr: Quat, err: V3) -> V3:
        """``thrust_heading_rotation_angles``: the heading error at most what saturates the yaw rate
        loop at zero yaw rate (and 45 deg); beyond it the target is dragged to that error."""
        yaw_p, kp = self.angle_p[2], self.yaw_rate_kp
        if kp == 0.0 or yaw_p == 0.0:
            return err
        accel = _clamp(self.accel_max[2] / 2.0, *ACCEL_Y_CONTROLLER_RAD_S2)
        err_max = min(inv_sqrt_controller(1.0 / kp, yaw_p, accel), YAW_MAX_ERROR_ANGLE_RAD)
        if abs(err[2]) <= err_max:
            return err
        ez = _clamp(wrap_pi(err[2]), -err_max, err_max)
        self.q_target = normalised(qmul(qmul(qb, corr), from_axis_angle((0.0, 0.0, ez))))
        return (err[0], err[1], ez)


def input_shaping_angle(error: float, input_tc: float, accel_max: float, target_rate: float, desired_rate: float,
                        rate_max: float, dt: float) -> float:
    """``input_shaping_angle``: the rate that brings ``error`` to zero under ATC_INPUT_TC's sqrt
    shaping, capped at ``rate_max`` (0: none), acceleration-limited from ``target_rate``."""
    desired = desired_rate + sqrt_controller(error, 1.0 / max(input_tc, 0.01), accel_max, dt)
    if rate_max > 0.0:
        desired = _clamp(desired, -rate_max, rate_max)
    return _slew(target_rate, desired, accel_max, dt)


def ang_vel_limit(w: Sequence[float], rate_max: Sequence[float]) -> V3:
    """``ang_vel_limit``: roll and pitch limited together as an ellipse, yaw alone (0: no limit)."""
    x, y, z = w[0], w[1], w[2]
    rm, pm, ym = rate_max[0], rate_max[1], rate_max[2]
    if rm == 0.0 or pm == 0.0:
        x = _clamp(x, -rm, rm) if rm != 0.0 else x
        y = _clamp(y, -pm, pm) if pm != 0.0 else y
    else:
        n = math.hypot(x / rm, y / pm)
        if n > 1.0:
            x, y = x / n, y / n
    if ym != 0.0:
        z = _clamp(z, -ym, ym)
    return (x, y, z)


def _slew(current: float, demand: float, accel_max: float, dt: float) -> float:
    """``input_shaping_ang_vel`` without a rate time constant: at most accel_max dt a step (0: none)."""
    if accel_max > 0.0:
        d = accel_max * dt
        return _clamp(demand, current - d, current + d)
    return demand


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)
