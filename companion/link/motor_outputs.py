"""Motor outputs in the units PX4 reports them, mapped back to the 0..1 motor command the estimator
models. Pure: parameters and messages in, numbers or a reason out.

PX4's ACTUATOR_OUTPUT_STATUS carries the output driver's values, not 0..1
(``src/modules/mavlink/streams/ACTUATOR_OUTPUT_STATUS.hpp`` copies ``actuator_outputs.output[]``):

* the mixer module maps a motor command u in [0, 1] (after the THR_MDL_FAC curve,
  ``src/lib/mixer_module/functions/FunctionMotors.hpp``: ``values[i] * 2 - 1``) linearly onto
  ``[<prefix>_MINn, <prefix>_MAXn]``, rounded to a whole number, and sends ``<prefix>_DISn`` while
  disarmed (``src/lib/mixer_module/mixer_module.cpp``: ``output_limit_calc_single``, the OFF state);
  ``<prefix>_REV`` is a bitmask of reversed outputs (the command is negated before the map);
* on PWM outputs those numbers are microseconds (defaults 1000 / 2000, disarmed 1000 on hardware,
  ``src/drivers/pwm_out/module.yaml``; 900 in the SITL's ``pwm_out_sim``, ``module_sim.yaml``);
* on DShot outputs they are DShot throttle values: disarmed 0, max 1999, min
  ``constrain(DSHOT_MIN * 1999, 1, 1999)`` (``src/drivers/dshot/DShot.cpp``: the constructor and
  ``apply_min_values``). Which outputs are DShot is set per timer group by ``PWM_MAIN_TIMn``
  (-5/-4/-3: DShot150/300/600, ``src/drivers/pwm_out/module.yaml``); which channel sits on which timer
  is the board's, so a mix of DShot and PWM timers cannot be told apart from the parameters.

The output channel of motor k is the one whose ``PWM_MAIN_FUNCn`` is 100 + k (PX4's OutputFunction
Motor1 = 101). Motors on other outputs (``PWM_AUX_*`` behind an IO board, UAVCAN) are not in the
``actuator_outputs`` instance ACTUATOR_OUTPUT_STATUS carries, or not knowably: refused with a reason.

ESC_STATUS (291) carries each ESC's measured rpm (``src/modules/mavlink/streams/ESC_STATUS.hpp``);
with the vehicle file's ``max_rpm`` it gives the rotor's state after the motor lag, which the
estimator then takes as measured instead of modelling the lag.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from companion.link.servo_outputs import (
    PLAUSIBLE_MARGIN,
    ArduPilotMotorMap,
    ardupilot_motor_map,
    ardupilot_output_param_names,
)
from companion.vehicle import RotorSet

PREFIX = "PWM_MAIN"
MAX_CHANNELS = 8  # PWM_MAIN_FUNC1..8: the FMU outputs of common boards
TIMER_GROUPS = 4  # PWM_MAIN_TIM0..3
MOTOR1_FUNCTION = 101  # PX4 OutputFunction::Motor1
DSHOT_TIMER_CONFIGS = (-5, -4, -3)  # DShot150, DShot300, DShot600 (pwm_out/module.yaml)
DSHOT_MIN_THROTTLE, DSHOT_MAX_THROTTLE, DSHOT_DISARM_VALUE = 1, 1999, 0  # DShot.h
MODES = ("auto", "pwm", "dshot", "normalized")


def motor_output_param_names() -> list[str]:
    """The parameters :func:`motor_output_map` needs, to request from the autopilot at start."""
    names = [f"{PREFIX}_{kind}{n}" for n in range(1, MAX_CHANNELS + 1) for kind in ("FUNC", "MIN", "MAX", "DIS")]
    names += [f"{PREFIX}_TIM{g}" for g in range(TIMER_GROUPS)]
    return [*names, f"{PREFIX}_REV", "DSHOT_MIN", "THR_MDL_FAC"]


def param_number(wire_value: float, param_type: int, bytewise: bool) -> float:
    """A PARAM_VALUE's number. PX4 sends INT32 parameters byte-wise in the float field
    (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot sends them cast to float."""
    if param_type == 6 and bytewise:  # MAV_PARAM_TYPE_INT32
        return float(struct.unpack("<i", struct.pack("<f", wire_value))[0])
    return float(wire_value)


@dataclass(frozen=True, slots=True)
class MotorOutputMap:
    """How to read motor k's command out of ACTUATOR_OUTPUT_STATUS.actuator[]."""

    protocol: str  # "pwm", "dshot" or "normalized"
    channels: tuple[int, ...]  # 0-based output index of motor 1..N
    lo: tuple[float, ...]  # raw value at command 0
    hi: tuple[float, ...]  # raw value at command 1
    disarmed: tuple[float, ...]  # raw value sent while disarmed (motor stopped)
    reversed_: tuple[bool, ...]

    def describe(self) -> str:
        if self.protocol == "normalized":
            return "normalized 0..1 outputs (--motor-outputs normalized)"
        ch = ", ".join(f"motor {k + 1} on output {c + 1} [{self.lo[k]:g}, {self.hi[k]:g}]"
                       for k, c in enumerate(self.channels))
        return f"{self.protocol.upper()} outputs: {ch}"

    def signals(self, actuator: Sequence[float]) -> list[float] | None:
        """Motor commands in [0, 1] from the raw outputs; None when a value cannot be a command of
        this protocol (non-finite, or outside the band by more than 5 %): the caller stops using it."""
        out = []
        for k, c in enumerate(self.channels):
            if c >= len(actuator):
                return None
            v = float(actuator[c])
            if not math.isfinite(v):
                return None
            if v == self.disarmed[k]:
                out.append(0.0)
                continue
            span = self.hi[k] - self.lo[k]
            u = (v - self.lo[k]) / span
            if not -PLAUSIBLE_MARGIN <= u <= 1.0 + PLAUSIBLE_MARGIN:
                return None
            if self.reversed_[k]:
                u = 1.0 - u
            out.append(min(1.0, max(0.0, u)))
        return out


def normalized_map(n_motors: int = 4) -> MotorOutputMap:
    """Outputs already in 0..1 (the SITL with SIM_ACT_NORM = 1, the project's old behaviour)."""
    return MotorOutputMap("normalized", tuple(range(n_motors)), (0.0,) * n_motors, (1.0,) * n_motors,
                          (-1.0,) * n_motors, (False,) * n_motors)


def motor_output_map(params: Mapping[str, float], mode: str = "auto", n_motors: int = 4) -> MotorOutputMap | str:
    """The map from the autopilot's parameters (names as :func:`motor_output_param_names`), or the
    reason it cannot be told. ``mode`` "pwm"/"dshot" overrides the protocol the timers say."""
    if mode not in MODES:
        return f"unknown motor output mode {mode!r} (one of {', '.join(MODES)})"
    if mode == "normalized":
        return normalized_map(n_motors)
    channels = []
    for k in range(n_motors):
        found = [n for n in range(1, MAX_CHANNELS + 1) if params.get(f"{PREFIX}_FUNC{n}") == MOTOR1_FUNCTION + k]
        if len(found) != 1:
            seen = "no" if not found else f"{len(found)}"
            return (f"motor {k + 1}: {seen} output with {PREFIX}_FUNCn = {MOTOR1_FUNCTION + k} among the parameters "
                    f"read ({PREFIX}_FUNC1..{MAX_CHANNELS}); motors on PWM_AUX, UAVCAN or a PX4 without output "
                    "functions (< 1.13) are not supported")
        channels.append(found[0] - 1)
    protocol = mode if mode != "auto" else _timer_protocol(params)
    if protocol not in ("pwm", "dshot"):
        return protocol
    rev = int(params.get(f"{PREFIX}_REV", 0.0))
    reversed_ = tuple(bool(rev >> c & 1) for c in channels)
    if protocol == "dshot":
        dmin = params.get("DSHOT_MIN")
        if dmin is None:
            return "DShot outputs, but DSHOT_MIN was not read"
        lo = float(min(max(int(dmin * DSHOT_MAX_THROTTLE), DSHOT_MIN_THROTTLE), DSHOT_MAX_THROTTLE))
        n = len(channels)
        return MotorOutputMap("dshot", tuple(channels), (lo,) * n, (float(DSHOT_MAX_THROTTLE),) * n,
                              (float(DSHOT_DISARM_VALUE),) * n, reversed_)
    lo_hi_dis = []
    for c in channels:
        vals = [params.get(f"{PREFIX}_{kind}{c + 1}") for kind in ("MIN", "MAX", "DIS")]
        if any(v is None for v in vals):
            return f"output {c + 1}: {PREFIX}_MIN/MAX/DIS{c + 1} not all read"
        lo, hi, dis = (float(v) for v in vals if v is not None)
        if lo > hi:  # the mixer module swaps them (updateParams)
            lo, hi = hi, lo
        if hi - lo < 1.0:
            return f"output {c + 1}: {PREFIX}_MIN{c + 1} = {lo:g} and MAX = {hi:g} leave no range"
        lo_hi_dis.append((lo, hi, dis))
    return MotorOutputMap("pwm", tuple(channels), tuple(x[0] for x in lo_hi_dis), tuple(x[1] for x in lo_hi_dis),
                          tuple(x[2] for x in lo_hi_dis), reversed_)


def _timer_protocol(params: Mapping[str, float]) -> str:
    """"pwm" or "dshot" from PWM_MAIN_TIMn, or the reason it is ambiguous. No timer parameters
    (the PX4 SITL, an IO board's MAIN outputs) means PWM."""
    configs = [int(params[f"{PREFIX}_TIM{g}"]) for g in range(TIMER_GROUPS) if f"{PREFIX}_TIM{g}" in params]
    dshot = [c in DSHOT_TIMER_CONFIGS for c in configs]
    if dshot and all(dshot):
        return "dshot"
    if any(dshot):
        return (f"{PREFIX}_TIMn mixes DShot and PWM timer groups ({configs}); which output sits on which timer "
                "is the board's: pass --motor-outputs pwm or dshot")
    return "pwm"


def signals_from_rpm(rpm: Sequence[float], rotors: RotorSet, max_rpm: float) -> list[float] | None:
    """Motor commands whose healthy thrust matches the measured rotor speeds: thrust ~ speed^2, so
    T = T_max (rpm / max_rpm)^2, inverted through the THR_MDL_FAC curve. None for a non-finite or
    negative rpm (a reversed or missing ESC report)."""
    out = []
    for r in rpm:
        if not (math.isfinite(r) and r >= 0.0):
            return None
        n = min(1.0, r / max_rpm)
        out.append(rotors.signal_from_thrust(rotors.max_thrust_n * n * n))
    return out


def rpm_from_signal(u: float, rotors: RotorSet, max_rpm: float) -> float:
    """The rotor speed [rpm] of a healthy rotor at the (lagged) command u: the inverse of
    :func:`signals_from_rpm` (the SITL's ESC telemetry)."""
    return max_rpm * math.sqrt(max(0.0, rotors.thrust_from_signal(u)) / rotors.max_thrust_n)


class MotorOutputReader:
    """The companion's side: collects the output parameters as PARAM_VALUEs arrive, decides the map
    once (:meth:`decide`), then turns each ACTUATOR_OUTPUT_STATUS into motor commands and each
    ESC_STATUS into measured rotor states. A value the map cannot explain switches the estimator's
    input off for good (counted and said once), never a guess."""

    ESC_MAX_AGE_US = 20_000  # an ESC report older than this (autopilot time) is not "the rotor now"

    def __init__(self, rotors: RotorSet, mode: str = "auto") -> None:
        self.rotors, self.mode = rotors, mode
        self.profile = "px4"
        self.wanted = set(motor_output_param_names())
        self.params: dict[str, float] = {}
        self.map: MotorOutputMap | ArduPilotMotorMap | None = None
        self.refused: str | None = None  # why there is no map
        self.implausible = 0
        self.samples = 0
        self.last_signals: list[float] | None = None
        self.esc_rpm: list[float] | None = None
        self.esc_us: int | None = None
        self.esc_reports = 0

    def on_param(self, name: str, wire_value: float, param_type: int, bytewise: bool) -> bool:
        """Keep a PARAM_VALUE this reader asked for; False if it is not one of them."""
        if name not in self.wanted:
            return False
        self.params[name] = param_number(wire_value, param_type, bytewise)
        return True

    def set_profile(self, profile: str) -> list[str]:
        """The autopilot's profile ("px4" or "ardupilot"); returns the parameter names to read."""
        self.profile = profile
        names = ardupilot_output_param_names() if profile == "ardupilot" else motor_output_param_names()
        self.wanted = set(names)
        return names

    def decide(self) -> str:
        """Fix the map from what has arrived; returns the line to log."""
        if self.profile == "ardupilot" and self.mode != "normalized":
            return self._decide_ardupilot()
        got = motor_output_map(self.params, self.mode)
        if isinstance(got, str):
            self.refused = got
            return f"rotor-fault estimator off: cannot tell the motor commands from ACTUATOR_OUTPUT_STATUS ({got})"
        self.map = got
        fac = self.params.get("THR_MDL_FAC")
        note = ""
        if fac is not None and abs(fac - self.rotors.thr_mdl_fac) > 1e-3:
            note = (f"; the autopilot's THR_MDL_FAC = {fac:g} differs from the vehicle file's "
                    f"{self.rotors.thr_mdl_fac:g}: the estimator models the file's curve")
        return f"motor outputs: {got.describe()}{note}"

    def _decide_ardupilot(self) -> str:
        got = ardupilot_motor_map(self.params, self.rotors)
        if isinstance(got, str):
            self.refused = got
            return f"rotor-fault estimator off: cannot tell the motor commands from SERVO_OUTPUT_RAW ({got})"
        self.map = got
        note = ""
        if self.params.get("MOT_BAT_V_MAX", 0.0) > 0.0:
            note = ("; MOT_BAT_V_MAX is set: ArduPilot's battery voltage compensation is not modelled, so the "
                    "thrust read from the PWM is off by the voltage ratio")
        return f"motor outputs: {got.describe()}{note}"

    def signals(self, actuator: Sequence[float]) -> tuple[list[float] | None, str | None]:
        """The commands of one ACTUATOR_OUTPUT_STATUS, and a line to log when this sample turned the
        estimator's input off."""
        if self.map is None:
            return None, None
        u = self.map.signals(actuator)
        if u is None:
            self.implausible += 1
            vals = ", ".join(f"{actuator[c]:g}" for c in self.map.channels if c < len(actuator))
            self.refused = f"raw outputs [{vals}] are not {self.map.protocol.upper()} commands"
            self.map = None
            return None, f"rotor-fault estimator off: {self.refused} (--motor-outputs to set the protocol)"
        self.samples += 1
        self.last_signals = u
        return u, None

    def on_esc_status(self, index: int, time_usec: int, rpm: Sequence[float]) -> None:
        if index != 0 or self.rotors.max_rpm is None:
            return  # motors 1-4 only; without max_rpm the speeds cannot be read as commands
        self.esc_rpm, self.esc_us = list(rpm[:4]), time_usec
        self.esc_reports += 1

    def measured(self, time_usec: int) -> list[float] | None:
        """The rotors' lagged commands from the latest ESC report, if it is of this instant."""
        if self.esc_rpm is None or self.esc_us is None or self.rotors.max_rpm is None:
            return None
        if abs(time_usec - self.esc_us) > self.ESC_MAX_AGE_US:
            return None
        return signals_from_rpm(self.esc_rpm, self.rotors, self.rotors.max_rpm)

    def summary(self) -> dict[str, object]:
        return {"map": None if self.map is None else self.map.describe(), "refused": self.refused,
                "samples": self.samples, "implausible": self.implausible, "esc_reports": self.esc_reports,
                "last_signals": None if self.last_signals is None else [round(x, 4) for x in self.last_signals]}
