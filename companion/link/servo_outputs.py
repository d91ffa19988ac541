"""ArduPilot's motor outputs as it reports them, mapped back to the motor command the estimator models
. Pure: parameters and messages in, numbers or a reason out.

ArduPilot has no ACTUATOR_OUTPUT_STATUS; SERVO_OUTPUT_RAW carries each servo output's PWM [us]. For a
motor, ArduCopter computes (``libraries/AP_Motors/AP_MotorsMulticopter.cpp`` and
``AP_Motors_Thrust_Linearization.cpp``):

    actuator = MOT_SPIN_MIN + (MOT_SPIN_MAX - MOT_SPIN_MIN) * throttle(thrust)     (thrust_to_actuator)
    throttle = ((e - 1) + sqrt((1 - e)^2 + 4 e lift_max thrust)) / (2 e),  e = MOT_THST_EXPO
    pwm      = pwm_min + (pwm_max - pwm_min) * actuator                            (output_to_pwm)

with pwm_min/max = MOT_PWM_MIN/MAX when both are set and MAX > MIN, else the throttle channel's
RC3_MIN/MAX (``get_pwm_output_min/max``); disarmed (SHUT_DOWN) it sends pwm_min, or 0 with
MOT_SAFE_DISARM. This inverts it (``remove_thrust_curve_and_volt_scaling``: thrust = ((2 e t - (e - 1))^2
- (1 - e)^2) / (4 e lift_max)) to the rotor's thrust fraction, then to the vehicle file's motor command
through its own thrust curve, so the estimator sees what it sees on PX4. lift_max is 1 without battery
voltage compensation (MOT_BAT_V_MAX = 0, the default); with it the thrust fraction is off by the
voltage ratio, which is said at start. The output of motor k is the one whose ``SERVOn_FUNCTION`` is
32 + k (SRV_Channel k_motor1 = 33). ArduCopter's quad X numbers its motors as PX4 does.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from companion.vehicle import RotorSet

MAX_SERVOS = 16
MOTOR1_FUNCTION = 33  # SRV_Channel::k_motor1
PLAUSIBLE_MARGIN = 0.05  # a value this far outside the expected band: the protocol was misread (both readers)
CURVE_PARAMS = ("MOT_PWM_MIN", "MOT_PWM_MAX", "RC3_MIN", "RC3_MAX", "MOT_SPIN_MIN", "MOT_SPIN_MAX",
                "MOT_THST_EXPO", "MOT_BAT_V_MAX")


def ardupilot_output_param_names() -> list[str]:
    """The parameters :func:`ardupilot_motor_map` needs, to read from the autopilot at start."""
    return [*(f"SERVO{n}_FUNCTION" for n in range(1, MAX_SERVOS + 1)), *CURVE_PARAMS]


def thrust_from_throttle(throttle: float, expo: float, lift_max: float = 1.0) -> float:
    """ArduPilot's ``remove_thrust_curve_and_volt_scaling`` (battery scale 1), clamped to [0, 1]. The
    throttle is clamped first: below MOT_SPIN_MIN (idle at MOT_SPIN_ARM) there is no thrust, and the
    quadratic would give some for a throttle far below 0."""
    throttle = max(0.0, min(1.0, throttle))
    e = max(-1.0, min(1.0, expo))
    if e == 0.0:
        thrust = throttle / lift_max
    else:
        x = throttle * 2.0 * e - (e - 1.0)
        thrust = (x * x - (1.0 - e) * (1.0 - e)) / (4.0 * e * lift_max)
    return max(0.0, min(1.0, thrust))


@dataclass(frozen=True, slots=True)
class ArduPilotMotorMap:
    protocol = "pwm"
    channels: tuple[int, ...]  # 0-based servo output of motor 1..N
    pwm_min: float
    pwm_max: float
    spin_min: float
    spin_max: float
    expo: float
    rotors: RotorSet

    def describe(self) -> str:
        ch = ", ".join(f"motor {k + 1} on SERVO{c + 1}" for k, c in enumerate(self.channels))
        return (f"ArduPilot SERVO_OUTPUT_RAW: {ch}, PWM [{self.pwm_min:g}, {self.pwm_max:g}], spin "
                f"[{self.spin_min:g}, {self.spin_max:g}], MOT_THST_EXPO {self.expo:g}")

    def signals(self, servo_raw: Sequence[float]) -> list[float] | None:
        """Motor commands (the vehicle file's 0..1) from the raw PWM; None when a value cannot be
        one of this map's outputs (outside the PWM band by more than 5 %)."""
        out = []
        span = self.pwm_max - self.pwm_min
        for c in self.channels:
            if c >= len(servo_raw):
                return None
            pwm = float(servo_raw[c])
            if pwm == 0.0:  # disarmed with MOT_SAFE_DISARM: no pulses
                out.append(0.0)
                continue
            a = (pwm - self.pwm_min) / span
            if not math.isfinite(a) or not -PLAUSIBLE_MARGIN <= a <= 1.0 + PLAUSIBLE_MARGIN:
                return None
            throttle = (a - self.spin_min) / (self.spin_max - self.spin_min)
            thrust_frac = thrust_from_throttle(throttle, self.expo)
            out.append(self.rotors.signal_from_thrust(thrust_frac * self.rotors.max_thrust_n))
        return out


def ardupilot_motor_map(params: Mapping[str, float], rotors: RotorSet, n_motors: int = 4) -> ArduPilotMotorMap | str:
    """The map from ArduPilot's parameters (names as :func:`ardupilot_output_param_names`), or the
    reason it cannot be told."""
    channels = []
    for k in range(n_motors):
        found = [n for n in range(1, MAX_SERVOS + 1) if params.get(f"SERVO{n}_FUNCTION") == MOTOR1_FUNCTION + k]
        if not found:
            return f"no SERVOn_FUNCTION = {MOTOR1_FUNCTION + k} (Motor{k + 1}) among the parameters read"
        if len(found) > 1:
            return f"Motor{k + 1} is on SERVO{found[0]} and SERVO{found[1]}"
        channels.append(found[0] - 1)
    missing = [n for n in CURVE_PARAMS if n not in params and n != "MOT_BAT_V_MAX"]
    if missing:
        return f"not read: {', '.join(missing)}"
    lo, hi = params["MOT_PWM_MIN"], params["MOT_PWM_MAX"]
    if not (lo > 0 and hi > 0 and hi > lo):  # get_pwm_output_min/max: else the throttle channel's range
        lo, hi = params["RC3_MIN"], params["RC3_MAX"]
    spin_min, spin_max = params["MOT_SPIN_MIN"], params["MOT_SPIN_MAX"]
    if not (hi > lo and 0.0 <= spin_min < spin_max <= 1.0):
        return f"PWM range [{lo:g}, {hi:g}] or spin range [{spin_min:g}, {spin_max:g}] is not usable"
    return ArduPilotMotorMap(tuple(channels), lo, hi, spin_min, spin_max, params["MOT_THST_EXPO"], rotors)
