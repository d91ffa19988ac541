"""What ``companion run`` learns from the autopilot before it flies: the profile
(PX4 or ArduPilot) from the first HEARTBEAT, and the parameters read at start (through the parameter
client, with retries: companion/link/param_client.py) with what each means:

- refusals (exit 2): PX4 ``MAV_FWDEXTSP`` = 0 (SET_ATTITUDE_TARGET ignored), ArduPilot
  ``GUID_OPTIONS`` without bit 3 (the thrust field would be a climb rate);
- the rate limits ``MC_*RATE_MAX`` (PX4) and ``ATC_RATE_*_MAX`` (ArduPilot, 0: none), kept by the
  rates stage;
- the rate-loop gains ``MC_*RATE_P/K``: the rates stage's c1 as a fraction of the loop's crossover
  (companion/control/derive.py, docs/design/control.md 2.6);
- the motor output map: PX4's ``PWM_MAIN_*`` / ``DSHOT_MIN`` (companion/link/motor_outputs.py),
  ArduPilot's ``SERVOn_FUNCTION`` / ``MOT_PWM_*`` / ``MOT_SPIN_*`` / ``MOT_THST_EXPO``
  (companion/link/servo_outputs.py).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from collections.abc import Callable
from typing import Any

from companion.control.advice import warnings_for
from companion.control.allocation import ardupilot_torque_scale_nm, normalized_torque_scale_nm
from companion.control.derive import RateLoop, rate_loop_crossover_rad_s
from companion.control.gains import Gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.link.autopilot import decode_flight_sw_version
from companion.link.motor_outputs import MotorOutputReader
from companion.vehicle import VehicleModel

AUTOPILOT_VERSION_ID = 148
RATE_AXES = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
RATE_MAX = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")
# ArduPilot's caps on the angular velocity, deg/s, 0 = no cap (libraries/AC_AttitudeControl/AC_AttitudeControl.cpp)
ATC_RATE_MAX = ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")
# ArduPilot's rate-loop P gains (AC_AttitudeControl_Multi.h), in its motors' units (factors up to 0.5)
ATC_RAT_P = ("ATC_RAT_RLL_P", "ATC_RAT_PIT_P", "ATC_RAT_YAW_P")
# ArduPilot's attitude P gains [1/s]: its target hold the rates sent must cancel (control/autopilot_target.py)
ATC_ANG_P = ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P")


class AutopilotSetup:
    def __init__(self, profile: str, gains_file: Gains, vehicle: VehicleModel, cascade: RatesCascade,
                 outputs: MotorOutputReader, motor_outputs: str, log: Callable[[str], None]) -> None:
        self.profile_choice = profile  # "auto", "px4" or "ardupilot" (--profile)
        self.gains_file, self.vehicle, self.cascade, self.outputs = gains_file, vehicle, cascade, outputs
        self.motor_outputs, self.log = motor_outputs, log
        self.rate_params: dict[str, float] = {}  # the autopilot's MC_*RATE_P / _K, for the rates stage's c1
        self.guid_options_ok = False
        self.version: tuple[int, int, int] | None = None  # AUTOPILOT_VERSION's flight software version
        self.angle_p = [4.5, 4.5, 4.5]  # ArduPilot's ATC_ANG_*_P as read (its defaults until then)

    def detect_profile(self, link: Any, m: Any, now: float) -> int | None:
        """PX4 or ArduPilot from the first HEARTBEAT (``--profile`` overrides), and the parameters read
        at start; a name the autopilot lacks is given up after 3 retries (PX4 does not answer those).
        The exit code when the run cannot go on, else None."""
        detected = link.detect_profile(m)
        if self.profile_choice != "auto":
            link.profile = self.profile_choice  # --profile: the user's word over the HEARTBEAT's
            if detected != self.profile_choice:
                self.log(f"--profile {self.profile_choice}: the autopilot's HEARTBEAT says type "
                         f"{m.autopilot} ({detected or 'neither PX4 nor ArduPilot'})")
        else:
            link.profile = detected
        if link.profile is None:
            self.log(f"autopilot type {m.autopilot} is neither PX4 nor ArduPilot: stopping "
                     "(--profile px4 or --profile ardupilot to choose one)")
            return 1
        self.log(f"{'PX4' if link.profile == 'px4' else 'ArduPilot'} autopilot "
                 + ("detected" if self.profile_choice == "auto" else "(--profile)"))
        outputs = self.outputs.set_profile(link.profile)
        link.request_message(AUTOPILOT_VERSION_ID)
        if link.profile == "ardupilot":
            for pid in ("GUID_OPTIONS", *ATC_RATE_MAX, *ATC_RAT_P, *ATC_ANG_P, *outputs):
                link.params.read(pid, now)
            return None
        for pid in ("MAV_FWDEXTSP", *RATE_MAX, *(f"{n}_{g}" for n in RATE_AXES for g in ("P", "K")), *outputs):
            link.params.read(pid, now)
        return None

    def on_autopilot_version(self, profile: str | None, flight_sw_version: int) -> str:
        """AUTOPILOT_VERSION: the version, kept (the stream manager names it when it falls back), and
        what to log."""
        self.version = decode_flight_sw_version(flight_sw_version)
        name = "PX4" if profile == "px4" else "ArduPilot"
        return f"{name} {'.'.join(str(x) for x in self.version)}"

    def on_param_value(self, link: Any, name: str, value: float, param_type: int) -> int | None:
        """One PARAM_VALUE: exit 2 on a setting the run cannot fly with, else None."""
        if name == "MAV_FWDEXTSP":
            if struct.unpack("<i", struct.pack("<f", value))[0] == 0 and value == 0.0:
                self.log("PX4: MAV_FWDEXTSP = 0, so PX4 ignores SET_ATTITUDE_TARGET: refusing to fly. "
                         "Set MAV_FWDEXTSP = 1 (firmware_params/px4/companion_offboard.params)")
                return 2
        elif name == "GUID_OPTIONS":
            if not int(value) & 8:
                self.log("ArduPilot: GUID_OPTIONS bit 3 (8) is not set, so the thrust of "
                         "SET_ATTITUDE_TARGET would be read as a climb rate: refusing to fly. "
                         "Set GUID_OPTIONS = 8 (firmware_params/ardupilot/companion_guided.parm)")
                return 2
            self.guid_options_ok = True
        elif name in RATE_MAX or name in ATC_RATE_MAX:
            # the rate setpoints stay inside the autopilot's own limits (ArduPilot: 0 means none)
            if math.isfinite(value) and value > 0:
                g = self.cascade.gains
                rm = list(g.rate_max_rad_s)
                axis = RATE_MAX.index(name) if name in RATE_MAX else ATC_RATE_MAX.index(name)
                rm[axis] = min(rm[axis], math.radians(value)) if name in ATC_RATE_MAX else math.radians(value)
                self.cascade.gains = dataclasses.replace(g, rate_max_rad_s=(rm[0], rm[1], rm[2]))
        elif name in ATC_ANG_P:
            if math.isfinite(value) and value > 0:
                self.angle_p[ATC_ANG_P.index(name)] = float(value)
        elif (name[:-2] in RATE_AXES and name[-2:] in ("_P", "_K")) or name in ATC_RAT_P:
            if math.isfinite(value) and value > 0:
                self.rate_params[name] = float(value)
        else:
            self.outputs.on_param(name, value, param_type, bytewise=link.profile == "px4")
        return None

    def before_offboard(self, link: Any, output: str) -> None:
        """Once, when the streams are checked: how the motor outputs are read, and (rates path) the
        rates stage's c1 from the autopilot's own rate loop."""
        self._decide_motor_outputs(link)
        if output == "rates":
            self._rates_from_autopilot()

    def _decide_motor_outputs(self, link: Any) -> None:
        """From the parameters that arrived by the end of the prestream (PX4 does not answer a read of
        a parameter it lacks)."""
        self.log(self.outputs.decide())

    def _rate_loop(self) -> RateLoop | None:
        """The autopilot's rate loop in PX4's normalized-torque terms: MC_*RATE_P/K, or ArduPilot's
        ATC_RAT_*_P with K the ratio of its motors' torque per unit output to PX4's (its factors peak
        at 0.5, PX4's quad-X mix at 0.71: the same P is a softer loop on ArduPilot)."""
        if self.outputs.profile == "ardupilot":
            if not all(n in self.rate_params for n in ATC_RAT_P):
                return None
            ap, px4 = ardupilot_torque_scale_nm(self.vehicle), normalized_torque_scale_nm(self.vehicle)
            k = tuple(ap[i] / abs(px4[i]) for i in range(3))
            p = tuple(self.rate_params[n] for n in ATC_RAT_P)
            return RateLoop((p[0], p[1], p[2]), (k[0], k[1], k[2]), "the autopilot's ATC_RAT_*_P")
        names = [f"{n}_{g}" for n in RATE_AXES for g in ("P", "K")]
        if not all(n in self.rate_params for n in names):
            return None
        v = [self.rate_params[n] for n in names]
        return RateLoop((v[0], v[2], v[4]), (v[1], v[3], v[5]), "the autopilot's MC_*RATE_P/K")

    def _rates_from_autopilot(self) -> None:
        """The rates stage's roll/pitch c1 from the autopilot's rate-loop gains, when the gain file gives
        c1 as a fraction of the loop's crossover (derive.py); for an absolute c1 the rule
        c1 <= 0.4 w_L is checked against them and a violation said."""
        loop = self._rate_loop()
        if loop is None:
            for text in warnings_for(self.gains_file, self.vehicle):
                self.log(text + " (the autopilot's rate gains were not read: the shipped ones)")
            return
        w_l = rate_loop_crossover_rad_s(self.vehicle, loop)
        r = self.gains_file.rates
        if r is not None and r.c1_fraction is not None:
            stage = rates_stage_for(self.gains_file, self.vehicle, loop)
            self.cascade.gains = dataclasses.replace(self.cascade.gains, c1=stage.c1)
            self.log(f"rates stage: c1 = {stage.c1[0]:.3g}/{stage.c1[1]:.3g} 1/s = {r.c1_fraction:g} x "
                     f"w_L ({w_l[0]:.3g}/{w_l[1]:.3g} rad/s from {loop.source})")
            return
        for text in warnings_for(self.gains_file, self.vehicle, loop):
            self.log(text)
