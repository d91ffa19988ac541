"""ArduCopter's inner loops for the SITL's ArduPilot personality, in the project's internal
frames (body FLU; ArduPilot's FRD signs are applied where its factors are built). Pure.

* :class:`AcPid` follows ``libraries/AC_PID/AC_PID.cpp`` ``update_all``: first-order filters on the
  target (FLTT), the error (FLTE) and the derivative (FLTD) with alpha = dt / (dt + 1 / (2 pi f)),
  P on the filtered error, D on its derivative, the integrator only grown while the output is not
  limited or when it shrinks (``update_i``), clamped to IMAX; FF on the target.
* :func:`throttle_avg_max` and :func:`slew_throttle_mix` follow ``AC_AttitudeControl_Multi``'s
  ``get_throttle_avg_max`` and ``update_throttle_rpy_mix`` (ATC_THR_MIX_*): the collective the mixer
  may raise to keep attitude authority.
* :class:`MotorsMatrix` follows ``libraries/AP_Motors/AP_MotorsMatrix.cpp``
  ``output_armed_stabilizing`` (roll/pitch first, yaw into the room left with MOT_YAW_HEADROOM,
  rpy scaling, throttle adjust) with factors normalised to +-0.5 (``normalise_rpy_factors``), then
  ``AP_Motors_Thrust_Linearization::thrust_to_actuator`` (MOT_THST_EXPO between MOT_SPIN_MIN and
  MOT_SPIN_MAX, no battery compensation) and ``AP_MotorsMulticopter::output_to_pwm``
  (MOT_PWM_MIN..MAX). Spool-up: the throttle ceiling ramps over MOT_SPOOL_TIME after arming.
* :class:`LandDetector` follows ``ArduCopter/land_detector.cpp``: landed after 1 s with the motors at
  their lower limit, the descent rate below 1 m/s and the filtered acceleration below 1 m/s/s;
  cleared when the throttle passes half the hover throttle.

The plant's motor signal is the ESC's throttle ratio r = (actuator - MOT_SPIN_MIN) / (MOT_SPIN_MAX -
MOT_SPIN_MIN), on which its thrust curve is ArduPilot's model with MOT_THST_EXPO = the vehicle's curve.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from companion.vehicle import VehicleModel


def sqrt_controller(error: float, p: float, second_ord_lim: float, dt: float) -> float:
    """``AP_Math/control.cpp`` ``sqrt_controller``: the correction rate for ``error`` with gain ``p``,
    linear near zero and a square root beyond ``second_ord_lim / p^2`` (``p`` 0: the square root
    alone; a limit <= 0: linear), never overshooting the error within ``dt`` (when dt > 0)."""
    if second_ord_lim <= 0.0:
        rate = error * p
    elif p == 0.0:
        rate = math.copysign(math.sqrt(2.0 * second_ord_lim * abs(error)), error) if error != 0.0 else 0.0
    else:
        linear_dist = second_ord_lim / (p * p)
        if error > linear_dist:
            rate = math.sqrt(max(0.0, 2.0 * second_ord_lim * (error - linear_dist / 2.0)))
        elif error < -linear_dist:
            rate = -math.sqrt(max(0.0, 2.0 * second_ord_lim * (-error - linear_dist / 2.0)))
        else:
            rate = error * p
    if dt > 0.0:
        return max(-abs(error) / dt, min(abs(error) / dt, rate))
    return rate


def inv_sqrt_controller(output: float, p: float, d_max: float) -> float:
    """``AP_Math/control.cpp`` ``inv_sqrt_controller``: the error ``sqrt_controller`` turns into
    ``output`` (the stopping distance of a rate under the same gain and limit)."""
    if d_max > 0.0 and p == 0.0:
        return output * output / (2.0 * d_max)
    if d_max <= 0.0:
        return output / p if p != 0.0 else 0.0
    if abs(output) < d_max / p:
        return output / p
    stopping = (d_max / (p * p)) * 0.5 + output * output / (2.0 * d_max)
    return stopping if output > 0.0 else -stopping


def thrust_to_actuator(thrust: float, expo: float, spin_min: float, spin_max: float) -> float:
    """``AP_Motors_Thrust_Linearization::thrust_to_actuator`` (no battery scaling, lift_max 1): the
    actuator in [0, 1] whose thrust is ``thrust`` under MOT_THST_EXPO, between the spin limits."""
    t = min(1.0, max(0.0, thrust))
    e = min(1.0, max(-1.0, expo))
    if e == 0.0:
        ratio = t
    else:
        ratio = ((e - 1.0) + math.sqrt(max(0.0, (1.0 - e) ** 2 + 4.0 * e * t))) / (2.0 * e)
    return spin_min + (spin_max - spin_min) * min(1.0, max(0.0, ratio))


def actuator_to_thrust(actuator: float, expo: float, spin_min: float, spin_max: float) -> float:
    """``actuator_to_thrust``: ``remove_thrust_curve_and_volt_scaling`` of the throttle ratio, the
    inverse of :func:`thrust_to_actuator`."""
    ratio = min(1.0, max(0.0, (actuator - spin_min) / (spin_max - spin_min)))
    e = min(1.0, max(-1.0, expo))
    if e == 0.0:
        return ratio
    x = ratio * 2.0 * e - (e - 1.0)
    return min(1.0, max(0.0, (x * x - (1.0 - e) ** 2) / (4.0 * e)))


def lowpass_alpha(dt: float, cutoff_hz: float) -> float:
    """``calc_lowpass_alpha_dt``: 1 (no filter) for a cutoff <= 0."""
    if cutoff_hz <= 0.0 or dt <= 0.0:
        return 1.0
    return dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))


class AcPid:
    """One axis of ArduPilot's rate PID (AC_PID)."""

    def __init__(self) -> None:
        self.kp = self.ki = self.kd = self.ff = 0.0
        self.imax = 0.5
        self.flt_t = self.flt_e = self.flt_d = 0.0
        self.reset()

    def set_gains(self, p: float, i: float, d: float, ff: float, imax: float, fltt: float, flte: float,
                  fltd: float) -> None:
        self.kp, self.ki, self.kd, self.ff, self.imax = p, i, d, ff, imax
        self.flt_t, self.flt_e, self.flt_d = fltt, flte, fltd

    def reset(self) -> None:
        self.target = self.error = self.derivative = self.integrator = 0.0
        self.reset_filter = True

    def update(self, target: float, measurement: float, dt: float, limit: bool) -> float:
        """The axis's output (roll/pitch/yaw in the motors' -1..1 units), FF included."""
        if not (math.isfinite(target) and math.isfinite(measurement)):
            return 0.0
        if self.reset_filter:
            self.reset_filter = False
            self.target = target
            self.error = target - measurement
            self.derivative = 0.0
        else:
            last = self.error
            self.target += lowpass_alpha(dt, self.flt_t) * (target - self.target)
            self.error += lowpass_alpha(dt, self.flt_e) * ((self.target - measurement) - self.error)
            if dt > 0.0:
                self.derivative += lowpass_alpha(dt, self.flt_d) * ((self.error - last) / dt - self.derivative)
        if self.ki != 0.0 and dt > 0.0:
            i, e = self.integrator, self.error
            if not limit or (i > 0.0 and e < 0.0) or (i < 0.0 and e > 0.0):
                self.integrator = min(self.imax, max(-self.imax, i + e * self.ki * dt))
        else:
            self.integrator = 0.0
        return self.error * self.kp + self.integrator + self.derivative * self.kd + self.target * self.ff


def throttle_avg_max(throttle_in: float, mix: float, hover: float) -> float:
    """``AC_AttitudeControl_Multi::get_throttle_avg_max``: max(thr, thr (1 - mix) + hover mix)."""
    t = min(1.0, max(0.0, throttle_in))
    return max(t, t * max(0.0, 1.0 - mix) + hover * mix)


def slew_throttle_mix(mix: float, desired: float, dt: float, throttle_in: float, throttle_out: float,
                      hover: float) -> float:
    """``AC_AttitudeControl_Multi::update_throttle_rpy_mix``: up at 2/s, down at 0.5/s and at once to
    the mix the mixer used, kept in [0.1, 5]."""
    if mix < desired:
        mix += min(2.0 * dt, desired - mix)
    elif mix > desired:
        mix -= min(0.5 * dt, mix - desired)
        out = max(throttle_out, throttle_in)
        if out < hover:
            used = (out - throttle_in) / (hover - throttle_in) if hover > throttle_in else 0.0
        else:
            used = out / hover if hover > 0.0 else 0.0
        mix = min(mix, max(used, desired))
    return min(5.0, max(0.1, mix))


class MotorsMatrix:
    """Quad mixer, thrust linearization and PWM outputs of ArduCopter."""

    def __init__(self, vehicle: VehicleModel) -> None:
        rs = vehicle.rotors
        # factors from the geometry: positive roll (FRD, right side down) lowers the right (FLU y < 0)
        # motors, positive pitch (nose up) raises the front ones, positive yaw (FRD, nose right)
        # raises the motors whose reaction torque turns the nose right (FLU yaw torque < 0)
        r = [math.hypot(m.position_m[0], m.position_m[1]) for m in rs.rotors]
        roll = [m.position_m[1] / ri for m, ri in zip(rs.rotors, r, strict=True)]
        pitch = [m.position_m[0] / ri for m, ri in zip(rs.rotors, r, strict=True)]
        yaw = [-float(m.yaw_sign) for m in rs.rotors]
        self.roll_f, self.pitch_f, self.yaw_f = (_normalised(f) for f in (roll, pitch, yaw))
        self.n = len(rs.rotors)
        self.spin_arm, self.spin_min, self.spin_max, self.expo = 0.10, 0.15, 0.95, 0.65
        self.pwm_min, self.pwm_max, self.yaw_headroom, self.spool_time = 1000.0, 2000.0, 200.0, 0.5
        self.limit_rp = self.limit_yaw = self.throttle_lower = self.throttle_upper = False
        self.spool = 0.0  # 0 at arming .. 1 when the throttle is unlimited
        self.actuator = [0.0] * self.n
        self.thrust_out = [0.0] * self.n
        self.throttle_out = 0.0

    def set_params(self, g: Callable[[str], float]) -> None:
        """From the parameter store's ``get``."""
        self.spin_arm, self.spin_min, self.spin_max = g("MOT_SPIN_ARM"), g("MOT_SPIN_MIN"), g("MOT_SPIN_MAX")
        self.expo = g("MOT_THST_EXPO")
        pmin, pmax = g("MOT_PWM_MIN"), g("MOT_PWM_MAX")
        self.pwm_min = pmin if pmin > 0 else g("RC3_MIN")
        self.pwm_max = pmax if pmax > 0 else g("RC3_MAX")
        self.yaw_headroom, self.spool_time = g("MOT_YAW_HEADROOM"), g("MOT_SPOOL_TIME")

    def output(self, armed: bool, roll: float, pitch: float, yaw: float, throttle: float, dt: float,
               throttle_avg_max: float = 0.0) -> list[float]:
        """The plant's motor signals (throttle ratios 0..1) for roll/pitch/yaw (FRD, -1..1) and the
        throttle (thrust 0..1); ``throttle_avg_max`` the collective the mixer may rise to for attitude
        authority (``set_throttle_avg_max``, ATC_THR_MIX). ``self.actuator`` holds the actuator values
        (for SERVO_OUTPUT_RAW)."""
        if not armed:
            self.spool = 0.0
            self.actuator = [0.0] * self.n
            self.thrust_out = [0.0] * self.n
            self.throttle_out = 0.0
            return [0.0] * self.n
        self.spool = min(1.0, self.spool + dt / max(self.spool_time, 1e-3))
        thrust = self._stabilize(roll, pitch, yaw, throttle, self.spool, throttle_avg_max)
        self.thrust_out = thrust
        self.actuator = [self._to_actuator(t) for t in thrust] if self.spool >= 1.0 or throttle > 0.0 \
            else [self.spin_arm] * self.n
        span = self.spin_max - self.spin_min
        return [min(1.0, max(0.0, (a - self.spin_min) / span)) for a in self.actuator]

    def _stabilize(self, roll: float, pitch: float, yaw: float, throttle: float, thr_max: float,
                   throttle_avg_max: float) -> list[float]:
        """``output_armed_stabilizing`` (no thrust boost: a quad cannot use it)."""
        self.throttle_lower = self.throttle_upper = self.limit_rp = self.limit_yaw = False
        if throttle <= 0.0:
            throttle, self.throttle_lower = 0.0, True
        if throttle >= thr_max:
            throttle, self.throttle_upper = thr_max, True
        # throttle_avg_max = constrain(_throttle_avg_max, throttle_thrust, _throttle_thrust_max)
        avg_max = min(max(throttle_avg_max, throttle), thr_max)
        best = min(0.5, avg_max)
        n, rf, pf, yf = self.n, self.roll_f, self.pitch_f, self.yaw_f
        rp = [roll * rf[i] + pitch * pf[i] for i in range(n)]
        yaw_allowed = 1.0
        for i in range(n):
            if yf[i] != 0.0:
                room = 1.0 - (best + rp[i]) if yaw * yf[i] > 0.0 else best + rp[i]
                yaw_allowed = min(yaw_allowed, max(room, 0.0) / abs(yf[i]))
        yaw_allowed = max(yaw_allowed, self.yaw_headroom * 0.001)
        if abs(yaw) > yaw_allowed:
            yaw, self.limit_yaw = min(yaw_allowed, max(-yaw_allowed, yaw)), True
        out = [rp[i] + yaw * yf[i] for i in range(n)]
        lo, hi = min([*out, 1.0]), max([*out, -1.0])
        scale = 1.0
        if hi - lo > 1.0:
            scale = 1.0 / (hi - lo)
        if avg_max + lo < 0.0:
            scale = min(scale, -avg_max / lo)
        hi, lo = hi * scale, lo * scale
        best = -lo
        adj = throttle - best
        if scale < 1.0:
            self.limit_rp = self.limit_yaw = True
            if adj > 0.0:
                self.throttle_upper = True
            adj = 0.0
        elif adj < 0.0:
            adj = 0.0
        elif adj > 1.0 - (best + hi):
            adj, self.throttle_upper = 1.0 - (best + hi), True
        base = best + adj
        self.throttle_out = base
        return [base + scale * out[i] for i in range(n)]

    def _to_actuator(self, thrust: float) -> float:
        """``thrust_to_actuator``: MOT_THST_EXPO's inverse between MOT_SPIN_MIN and MOT_SPIN_MAX."""
        return thrust_to_actuator(thrust, self.expo, self.spin_min, self.spin_max)

    def pwm(self, armed: bool) -> list[int]:
        """SERVO_OUTPUT_RAW: ``output_to_pwm`` (MOT_PWM_MIN while disarmed)."""
        if not armed:
            return [int(self.pwm_min)] * self.n
        span = self.pwm_max - self.pwm_min
        return [round(self.pwm_min + span * a) for a in self.actuator]


def _normalised(f: Sequence[float]) -> list[float]:
    """``normalise_rpy_factors``: the largest magnitude becomes 0.5."""
    m = max(abs(x) for x in f)
    return [0.5 * x / m if m > 0 else 0.0 for x in f]


class LandDetector:
    """ArduCopter's land detector (``land_detector.cpp``), reduced to what the SITL needs."""

    TRIGGER_S = 1.0
    VEL_Z_MAX = 1.0  # m/s
    ACCEL_MAX = 1.0  # m/s/s, on the 1 Hz filtered acceleration

    def __init__(self) -> None:
        self.landed = True
        self.maybe_landed = True
        self._count_s = 0.0
        self._accel_f = 0.0

    def update(self, armed: bool, motor_at_lower_limit: bool, throttle: float, hover: float, vz: float,
               accel_norm: float, dt: float) -> None:
        self._accel_f += lowpass_alpha(dt, 1.0) * (accel_norm - self._accel_f)
        if not armed:
            self.landed = self.maybe_landed = True
            self._count_s = 0.0
            return
        if self.landed:
            if throttle > hover / 2.0:  # get_non_takeoff_throttle
                self.landed = self.maybe_landed = False
            return
        ok = motor_at_lower_limit and abs(vz) < self.VEL_Z_MAX and self._accel_f < self.ACCEL_MAX
        self.maybe_landed = ok
        self._count_s = self._count_s + dt if ok else 0.0
        if self._count_s >= self.TRIGGER_S:
            self.landed = True
