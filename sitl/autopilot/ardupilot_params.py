"""ArduCopter's parameters for the SITL's ArduPilot personality: names, types, defaults
and ranges as ArduCopter 4.6 has them for what the personality does, plus the SITL's own ``SIM_*``
settings (the same as the PX4 personality's). A ``.parm`` file loads as MAVProxy and Mission
Planner write it (``NAME VALUE`` or ``NAME,VALUE``, ``#`` comments).

Sources (ArduPilot, ArduCopter 4.6): the attitude and rate controllers'
``libraries/AC_AttitudeControl/AC_AttitudeControl.cpp`` / ``AC_AttitudeControl_Multi.h``
(ATC_*: rate PIDs 0.135/0.135/0.0036 with 20 Hz target and D filters, yaw 0.18/0.018 with a 2.5 Hz
error filter, angle P 4.5, ATC_ACCEL_R/P_MAX 110000 and Y 27000 cdeg/s/s, ATC_RATE_*_MAX 0 = no
cap); ``libraries/AP_Motors/AP_MotorsMulticopter.cpp`` (MOT_SPIN_ARM 0.10, MOT_SPIN_MIN 0.15,
MOT_SPIN_MAX 0.95, MOT_THST_EXPO 0.65, MOT_THST_HOVER 0.35, MOT_YAW_HEADROOM 200, MOT_SPOOL_TIME
0.5 s); ``ArduCopter/Parameters.cpp`` (GUID_OPTIONS 0, GUID_TIMEOUT 3 s, DISARM_DELAY 10 s,
LAND_SPEED 50 cm/s, FS_THR_ENABLE 1); ``libraries/SRV_Channel`` (SERVO1..4_FUNCTION 33..36 on a
quad); ``libraries/AP_Scheduler`` (SCHED_LOOP_RATE 400 Hz); ``AC_AttitudeControl.cpp`` /
``AC_AttitudeControl_Multi.cpp`` (ATC_INPUT_TC 0.15 s, ATC_RATE_FF_ENAB 1, ATC_THR_MIX_MIN 0.1 / MAX 0.5 /
MAN 0.1); ``AP_InertialSensor`` (INS_GYRO_FILTER 20 Hz); ``AC_PosControl.cpp`` (PSC_POSZ_P 1,
PSC_VELZ_P 5, PSC_ACCZ_P 0.5 / I 1 / IMAX 800 / FLTE 20 Hz); ``AC_WPNav.cpp`` (WPNAV_SPEED_UP 250,
WPNAV_SPEED_DN 150 cm/s).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from sitl.autopilot.params import DEFINITIONS as PX4_DEFINITIONS
from sitl.autopilot.params import INT32, REAL32, ParamDef, ParamError, ParamStore

INT8, INT16 = 2, 4  # MAV_PARAM_TYPE_INT8 / INT16 (ArduPilot's AP_Int8 / AP_Int16)

_DEFS: list[tuple[str, int, float, float, float, str]] = [
    ("SYSID_THISMAV", INT16, 1, 1, 255, "MAVLink system id"),
    ("SCHED_LOOP_RATE", INT16, 400, 50, 2000, "main loop rate [Hz]; streams are capped at 0.8 x this"),
    ("FRAME_CLASS", INT8, 1, 0, 15, "frame class (1 quad)"),
    ("FRAME_TYPE", INT8, 1, 0, 18, "frame type (1 X)"),
    *((f"ATC_RAT_{ax}_{k}", REAL32, v, 0.0, hi, f"rate {ax} {k}")
      for ax, vals in (("RLL", (0.135, 0.135, 0.0036, 0.5, 20.0, 0.0, 20.0)),
                       ("PIT", (0.135, 0.135, 0.0036, 0.5, 20.0, 0.0, 20.0)),
                       ("YAW", (0.18, 0.018, 0.0, 0.5, 20.0, 2.5, 20.0)))
      for k, v, hi in zip(("P", "I", "D", "IMAX", "FLTT", "FLTE", "FLTD"), vals,
                          (1.0, 2.0, 0.05, 1.0, 100.0, 100.0, 100.0), strict=True)),
    *((f"ATC_RAT_{ax}_FF", REAL32, 0.0, 0.0, 0.5, f"rate {ax} feed-forward") for ax in ("RLL", "PIT", "YAW")),
    ("ATC_ANG_RLL_P", REAL32, 4.5, 3.0, 12.0, "roll angle P [1/s]"),
    ("ATC_ANG_PIT_P", REAL32, 4.5, 3.0, 12.0, "pitch angle P [1/s]"),
    ("ATC_ANG_YAW_P", REAL32, 4.5, 3.0, 12.0, "yaw angle P [1/s]"),
    ("ATC_ACCEL_R_MAX", REAL32, 110000.0, 0.0, 180000.0, "roll acceleration max [cdeg/s/s] (0: none)"),
    ("ATC_ACCEL_P_MAX", REAL32, 110000.0, 0.0, 180000.0, "pitch acceleration max [cdeg/s/s] (0: none)"),
    ("ATC_ACCEL_Y_MAX", REAL32, 27000.0, 0.0, 72000.0, "yaw acceleration max [cdeg/s/s] (0: none)"),
    ("ATC_RATE_R_MAX", REAL32, 0.0, 0.0, 1080.0, "roll rate cap [deg/s] (0: none)"),
    ("ATC_RATE_P_MAX", REAL32, 0.0, 0.0, 1080.0, "pitch rate cap [deg/s] (0: none)"),
    ("ATC_RATE_Y_MAX", REAL32, 0.0, 0.0, 1080.0, "yaw rate cap [deg/s] (0: none)"),
    ("ATC_ANGLE_BOOST", INT8, 1, 0, 1, "angle boost of the throttle"),
    ("ATC_INPUT_TC", REAL32, 0.15, 0.0, 1.0, "attitude input time constant [s] (sqrt shaping of angle inputs)"),
    ("ATC_RATE_FF_ENAB", INT8, 1, 0, 1, "body-rate feed-forward (1: the attitude target moves with the shaped rate)"),
    ("ATC_THR_MIX_MIN", REAL32, 0.1, 0.1, 0.25, "throttle vs attitude priority, landed or descending"),
    ("ATC_THR_MIX_MAX", REAL32, 0.5, 0.5, 0.9, "throttle vs attitude priority in flight (higher: attitude)"),
    ("ATC_THR_MIX_MAN", REAL32, 0.1, 0.1, 0.9, "throttle vs attitude priority with a manual throttle"),
    ("INS_GYRO_FILTER", REAL32, 20.0, 0.0, 256.0, "gyro low-pass (2nd order) cutoff [Hz] (0 disables)"),
    ("PSC_POSZ_P", REAL32, 1.0, 1.0, 3.0, "vertical position P [1/s]"),
    ("PSC_VELZ_P", REAL32, 5.0, 1.0, 8.0, "vertical velocity P [1/s]"),
    ("PSC_ACCZ_P", REAL32, 0.5, 0.2, 1.5, "vertical acceleration P [throttle per 1000 cm/s/s]"),
    ("PSC_ACCZ_I", REAL32, 1.0, 0.0, 3.0, "vertical acceleration I"),
    ("PSC_ACCZ_IMAX", REAL32, 800.0, 0.0, 1000.0, "vertical acceleration I limit [thousandths of throttle]"),
    ("PSC_ACCZ_FLTE", REAL32, 20.0, 1.0, 100.0, "vertical acceleration error filter [Hz]"),
    ("WPNAV_SPEED_UP", REAL32, 250.0, 10.0, 1000.0, "climb speed in auto and guided modes [cm/s]"),
    ("WPNAV_SPEED_DN", REAL32, 150.0, 10.0, 500.0, "descent speed in auto and guided modes [cm/s]"),
    ("MOT_SPIN_ARM", REAL32, 0.10, 0.0, 0.2, "actuator while armed at zero throttle"),
    ("MOT_SPIN_MIN", REAL32, 0.15, 0.0, 0.3, "actuator at zero thrust in flight"),
    ("MOT_SPIN_MAX", REAL32, 0.95, 0.9, 1.0, "actuator at full thrust"),
    ("MOT_THST_EXPO", REAL32, 0.65, -1.0, 1.0, "thrust curve exponent (set from the vehicle file at start)"),
    ("MOT_THST_HOVER", REAL32, 0.35, 0.125, 0.6875, "hover thrust (set from the vehicle file at start)"),
    ("MOT_PWM_MIN", INT16, 1000, 0, 2000, "PWM at actuator 0 [us] (0: RC3_MIN)"),
    ("MOT_PWM_MAX", INT16, 2000, 0, 2000, "PWM at actuator 1 [us] (0: RC3_MAX)"),
    ("MOT_YAW_HEADROOM", INT16, 200, 0, 500, "yaw headroom [thousandths]"),
    ("MOT_SPOOL_TIME", REAL32, 0.5, 0.05, 2.0, "spool-up time [s]"),
    ("MOT_BAT_V_MAX", REAL32, 0.0, 6.0 * 0.0, 53.0, "battery compensation (0: off; the SITL has none)"),
    ("RC3_MIN", INT16, 1100, 800, 2200, "throttle channel min [us]"),
    ("RC3_MAX", INT16, 1900, 800, 2200, "throttle channel max [us]"),
    *((f"SERVO{n}_FUNCTION", INT16, 32 + n if n <= 4 else 0, -1, 188,
       f"output {n} function (33..36 Motor1..4)") for n in range(1, 17)),
    ("GUID_OPTIONS", INT32, 0, 0, 255, "guided options (bit 3, 8: SET_ATTITUDE_TARGET thrust is thrust)"),
    ("GUID_TIMEOUT", REAL32, 3.0, 0.1, 5.0, "guided attitude/rate setpoint timeout [s]"),
    ("ARMING_CHECK", INT32, 1, 0, 0x7FFFFFFF, "pre-arm checks (0: none)"),
    ("FS_THR_ENABLE", INT8, 1, 0, 7, "throttle (RC) failsafe; with no RC, pre-arm fails unless 0"),
    ("FS_GCS_ENABLE", INT8, 0, 0, 7, "ground-station heartbeat failsafe (0 off, 1 RTL, 5 Land, 7 Brake/Land)"),
    ("FS_GCS_TIMEOUT", REAL32, 5.0, 2.0, 120.0, "ground-station heartbeat timeout [s]"),
    ("SYSID_MYGCS", INT16, 255, 1, 255, "the system id whose HEARTBEAT the GCS failsafe watches"),
    ("DISARM_DELAY", INT8, 10, 0, 127, "auto-disarm after landing [s] (0: off)"),
    ("LAND_SPEED", INT16, 50, 30, 200, "final descent speed [cm/s]"),
    ("PILOT_SPEED_UP", INT16, 250, 50, 500, "climb speed in position modes [cm/s]"),
    ("SERIAL2_PROTOCOL", INT8, 2, -1, 50, "TELEM2 protocol (2: MAVLink 2)"),
    ("SERIAL2_BAUD", INT32, 57, 1, 12500000, "TELEM2 baud (thousands, 921: 921600)"),
    ("EK3_SRC1_POSXY", INT8, 3, 0, 6, "EKF position source (3 GPS, 6 ExternalNav)"),
    ("EK3_SRC1_VELXY", INT8, 3, 0, 6, "EKF velocity source"),
    ("EK3_SRC1_POSZ", INT8, 1, 0, 6, "EKF height source (1 baro)"),
    ("VISO_TYPE", INT8, 0, 0, 3, "visual odometry / external navigation (1 MAVLink)"),
]

DEFINITIONS: dict[str, ParamDef] = {d[0]: ParamDef(*d) for d in _DEFS}
# the SITL's own settings, shared with the PX4 personality (sitl/bridge/faults.py reads them)
DEFINITIONS.update({n: d for n, d in PX4_DEFINITIONS.items() if n.startswith("SIM_")})


def ardupilot_store() -> ParamStore:
    return ParamStore(DEFINITIONS)


def vehicle_params(store: ParamStore, vehicle: Any) -> None:
    """What the vehicle file fixes before any .parm loads: MOT_THST_EXPO is the plant's thrust curve
    (the ESC's r -> thrust, the same curve as PX4's THR_MDL_FAC) and MOT_THST_HOVER its hover thrust."""
    rs = vehicle.rotors
    store.set("MOT_THST_EXPO", rs.thr_mdl_fac)
    hover = vehicle.total_mass_kg * vehicle.gravity_m_s2 / (len(rs.rotors) * rs.max_thrust_n)
    store.set("MOT_THST_HOVER", min(0.6875, max(0.125, hover)))


_PARM_LINE = re.compile(r"^\s*([A-Za-z0-9_]{1,16})\s*[,\s]\s*([-+0-9.eE]+)\s*$")


def load_parm(store: ParamStore, path: str | Path) -> list[str]:
    """Apply a ``.parm`` file (MAVProxy ``NAME VALUE``, Mission Planner ``NAME,VALUE``; ``#`` starts a
    comment). Raises ParamError naming the file, the line and what was expected."""
    done = []
    for no, raw in enumerate(Path(path).read_text().splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        m = _PARM_LINE.match(line)
        if m is None:
            raise ParamError(f"{path}:{no}: expected 'NAME VALUE' or 'NAME,VALUE', got {raw.strip()!r}")
        name, text = m.group(1), m.group(2)
        try:
            value = float(text)
        except ValueError:
            raise ParamError(f"{path}:{no}: {name}: {text!r} is not a number") from None
        if name not in store.defs:
            raise ParamError(f"{path}:{no}: {name}: unknown parameter")
        try:
            store.set(name, value)
        except ParamError as exc:
            raise ParamError(f"{path}:{no}: {exc}") from None
        done.append(name)
    return done


__all__ = ["DEFINITIONS", "INT8", "INT16", "INT32", "REAL32", "ardupilot_store", "load_parm", "vehicle_params"]
