"""Typed parameter store with PX4's names, types (INT32 / REAL32), defaults and ranges.

Defaults follow PX4 (docs/design/px4_core.md sections 2-7, docs/design/mavlink.md section 5.4, with the PX4 file
each comes from). The SITL's own settings are parameters too (``SIM_*``), so any ground station
can change them: per-motor faults, torque input enable, arm motion, wind.

A set with an unknown name, a wrong type or an out-of-range value is refused and the value stays
unchanged (the MAVLink parameter protocol then echoes the unchanged value). ``load_qgc_params``
reads QGroundControl ``.params`` files (TAB separated: vehicle id, component id, name, value,
MAV_PARAM_TYPE), exactly what a real PX4 takes from QGC.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

INT32 = 6  # MAV_PARAM_TYPE_INT32
REAL32 = 9  # MAV_PARAM_TYPE_REAL32
INTEGER_TYPES = (1, 2, 3, 4, 5, 6, 7, 8)  # MAV_PARAM_TYPE_UINT8 .. INT64 (ArduPilot has INT8/16/32)


@dataclass(frozen=True)
class ParamDef:
    name: str
    type: int
    default: float
    lo: float
    hi: float
    doc: str


def _f32(x: float) -> float:
    """Round to IEEE single precision, as the value travels on the wire."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


# name, type, default, min, max, description
_DEFS: list[tuple[str, int, float, float, float, str]] = [
    # rate controller: src/modules/mc_rate_control/mc_rate_control_params.yaml
    ("MC_ROLLRATE_P", REAL32, 0.15, 0.01, 0.5, "roll rate P gain"),
    ("MC_ROLLRATE_I", REAL32, 0.2, 0.0, 10.0, "roll rate I gain"),
    ("MC_ROLLRATE_D", REAL32, 0.003, 0.0, 0.01, "roll rate D gain"),
    ("MC_ROLLRATE_FF", REAL32, 0.0, 0.0, 10.0, "roll rate feed-forward"),
    ("MC_ROLLRATE_K", REAL32, 1.0, 0.01, 5.0, "roll rate controller gain"),
    ("MC_RR_INT_LIM", REAL32, 0.3, 0.0, 1.0, "roll rate integrator limit"),
    ("MC_PITCHRATE_P", REAL32, 0.15, 0.01, 0.6, "pitch rate P gain"),
    ("MC_PITCHRATE_I", REAL32, 0.2, 0.0, 10.0, "pitch rate I gain"),
    ("MC_PITCHRATE_D", REAL32, 0.003, 0.0, 0.01, "pitch rate D gain"),
    ("MC_PITCHRATE_FF", REAL32, 0.0, 0.0, 10.0, "pitch rate feed-forward"),
    ("MC_PITCHRATE_K", REAL32, 1.0, 0.01, 5.0, "pitch rate controller gain"),
    ("MC_PR_INT_LIM", REAL32, 0.3, 0.0, 1.0, "pitch rate integrator limit"),
    ("MC_YAWRATE_P", REAL32, 0.2, 0.0, 0.6, "yaw rate P gain"),
    ("MC_YAWRATE_I", REAL32, 0.1, 0.0, 10.0, "yaw rate I gain"),
    ("MC_YAWRATE_D", REAL32, 0.0, 0.0, 0.01, "yaw rate D gain"),
    ("MC_YAWRATE_FF", REAL32, 0.0, 0.0, 10.0, "yaw rate feed-forward"),
    ("MC_YAWRATE_K", REAL32, 1.0, 0.01, 5.0, "yaw rate controller gain"),
    ("MC_YR_INT_LIM", REAL32, 0.3, 0.0, 1.0, "yaw rate integrator limit"),
    ("MC_YAW_TQ_CUTOFF", REAL32, 2.0, 0.0, 10.0, "yaw torque low-pass cutoff [Hz] (0 disables; from v1.16)"),
    # gyro to the controllers: src/modules/sensors/vehicle_angular_velocity/imu_gyro_parameters.yaml
    ("IMU_GYRO_CUTOFF", REAL32, 40.0, 0.0, 1000.0, "gyro low-pass (2nd-order Butterworth) cutoff [Hz] (0 disables)"),
    ("IMU_DGYRO_CUTOFF", REAL32, 20.0, 0.0, 1000.0, "angular acceleration (D-term) low-pass cutoff [Hz] (0 disables)"),
    ("IMU_GYRO_RATEMAX", INT32, 400, 100, 2000, "gyro publication rate: the rate loop's rate [Hz] (reboot)"),
    # attitude controller: src/modules/mc_att_control/mc_att_control_params.c
    ("MC_ROLL_P", REAL32, 6.5, 0.0, 12.0, "roll P gain"),
    ("MC_PITCH_P", REAL32, 6.5, 0.0, 12.0, "pitch P gain"),
    ("MC_YAW_P", REAL32, 2.8, 0.0, 5.0, "yaw P gain"),
    ("MC_YAW_WEIGHT", REAL32, 0.4, 0.0, 1.0, "yaw weight in the reduced-attitude law"),
    ("MC_ROLLRATE_MAX", REAL32, 220.0, 0.0, 1800.0, "max roll rate [deg/s]"),
    ("MC_PITCHRATE_MAX", REAL32, 220.0, 0.0, 1800.0, "max pitch rate [deg/s]"),
    ("MC_YAWRATE_MAX", REAL32, 200.0, 0.0, 1800.0, "max yaw rate [deg/s]"),
    # commander: src/modules/commander/commander_params.c
    ("COM_OF_LOSS_T", REAL32, 1.0, 0.0, 60.0, "offboard loss timeout [s]"),
    ("COM_OBL_RC_ACT", INT32, 0, 0, 7, "offboard loss action: 0 Position, 1 Altitude, 2 Stabilized, 3 Return, "
     "4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    ("COM_DISARM_PRFLT", REAL32, 10.0, -1.0, 20.0, "auto-disarm without take-off [s] (<= 0 disables)"),
    ("COM_DISARM_LAND", REAL32, 2.0, -1.0, 20.0, "auto-disarm after landing [s] (<= 0 disables)"),
    ("COM_RC_IN_MODE", INT32, 4, 0, 4, "manual control input (4: none; the SITL has no sticks)"),
    ("COM_RC_LOSS_T", REAL32, 0.5, 0.0, 35.0, "manual control loss timeout [s]"),
    # return mode: src/modules/navigator/rtl_params.c
    ("RTL_RETURN_ALT", REAL32, 60.0, 0.0, 150.0, "return altitude above home [m]: RTL climbs to it first"),
    # land detector / position control
    ("MPC_THR_HOVER", REAL32, 0.5, 0.1, 0.8, "hover thrust (land detector and the SITL's own position modes)"),
    ("MPC_THR_MIN", REAL32, 0.12, 0.05, 1.0, "minimum collective thrust in auto modes"),
    ("MPC_LAND_SPEED", REAL32, 0.7, 0.6, 1.2, "landing descent speed [m/s]"),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0, 0.5, 8.0, "maximum climb speed in the autopilot's own modes [m/s]"),
    ("LNDMC_Z_VEL_MAX", REAL32, 0.25, 0.0, 10.0, "land detector max vertical speed [m/s]"),
    ("LNDMC_XY_VEL_MAX", REAL32, 1.5, 0.0, 10.0, "land detector max horizontal speed [m/s]"),
    ("LNDMC_ROT_MAX", REAL32, 20.0, 0.1, 180.0, "land detector max rotation [deg/s]"),
    ("LNDMC_TRIG_TIME", REAL32, 1.0, 0.1, 10.0, "land detector trigger time [s]"),
    # output: src/lib/mixer_module/motor_params.c
    ("THR_MDL_FAC", REAL32, 0.0, 0.0, 1.0, "thrust curve factor (set from the vehicle file at start)"),
    ("MC_AIRMODE", INT32, 0, 0, 2, "airmode (0 disabled: the only mode implemented here)"),
    # system
    ("MAV_SYS_ID", INT32, 1, 1, 250, "MAVLink system id"),
    ("MAV_COMP_ID", INT32, 1, 1, 250, "MAVLink component id"),
    ("MAV_TYPE", INT32, 2, 0, 30, "MAV_TYPE (2 quadrotor)"),
    ("MAV_FWDEXTSP", INT32, 1, 0, 1, "forward external setpoints (SET_ATTITUDE_TARGET needs 1)"),
    ("MAV_SIGN_CFG", INT32, 0, 0, 2, "signing: 0 optional, 1 non-USB, 2 always (needs a key)"),
    ("SYS_FAILURE_EN", INT32, 0, 0, 1, "enable MAV_CMD_INJECT_FAILURE"),
    ("CA_FAILURE_MODE", INT32, 0, 0, 1, "allocator removes failed motors (not implemented: kept 0)"),
    # the SITL's own settings (not PX4 parameters; changeable from any ground station)
    ("SIM_MOT1_EFF", REAL32, 1.0, 0.0, 1.0, "motor 1 effectiveness (1 healthy)"),
    ("SIM_MOT2_EFF", REAL32, 1.0, 0.0, 1.0, "motor 2 effectiveness"),
    ("SIM_MOT3_EFF", REAL32, 1.0, 0.0, 1.0, "motor 3 effectiveness"),
    ("SIM_MOT4_EFF", REAL32, 1.0, 0.0, 1.0, "motor 4 effectiveness"),
    ("SIM_MOT1_BIAS", REAL32, 0.0, -20.0, 20.0, "motor 1 thrust bias [N]"),
    ("SIM_MOT2_BIAS", REAL32, 0.0, -20.0, 20.0, "motor 2 thrust bias [N]"),
    ("SIM_MOT3_BIAS", REAL32, 0.0, -20.0, 20.0, "motor 3 thrust bias [N]"),
    ("SIM_MOT4_BIAS", REAL32, 0.0, -20.0, 20.0, "motor 4 thrust bias [N]"),
    ("SIM_FAULT_T", REAL32, 0.0, 0.0, 1e6, "sim time [s] at which SIM_MOT*_EFF/BIAS take effect"),
    ("SIM_TORQUE_EN", INT32, 0, 0, 1, "accept SET_ACTUATOR_CONTROL_TARGET (torque input) in OFFBOARD"),
    ("SIM_ARM_EN", INT32, 1, 0, 1, "arm joints move (1) or are held (0)"),
    ("SIM_WIND_N", REAL32, 0.0, -50.0, 50.0, "wind force north [N]"),
    ("SIM_WIND_E", REAL32, 0.0, -50.0, 50.0, "wind force east [N]"),
    ("SIM_WIND_D", REAL32, 0.0, -50.0, 50.0, "wind force down [N]"),
    ("SIM_IMU_NOISE", INT32, 0, 0, 1, "seeded noise on HIGHRES_IMU"),
    ("SIM_ACT_NORM", INT32, 0, 0, 1, "ACTUATOR_OUTPUT_STATUS in 0..1 (1, the old behaviour) instead of PWM us"),
    # output channels: src/modules/simulation/pwm_out_sim/module_sim.yaml (PX4 SITL: disarmed 900 us,
    # min 1000, max 2000); functions as the SIH quad-X airframe sets them (Motor1..4 = 101..104 on 1..4)
    *((f"PWM_MAIN_FUNC{n}", INT32, 100 + n if n <= 4 else 0, 0, 2100,
       f"output {n} function (0 disabled, 101..112 Motor1..12)") for n in range(1, 9)),
    *((f"PWM_MAIN_MIN{n}", INT32, 1000, 800, 1400, f"output {n} PWM at zero command [us]") for n in range(1, 9)),
    *((f"PWM_MAIN_MAX{n}", INT32, 2000, 1600, 2200, f"output {n} PWM at full command [us]") for n in range(1, 9)),
    *((f"PWM_MAIN_DIS{n}", INT32, 900, 800, 2200, f"output {n} PWM while disarmed [us]") for n in range(1, 9)),
    ("PWM_MAIN_REV", INT32, 0, 0, 255, "reversed outputs (bitmask, bit n-1 for output n)"),
]

DEFINITIONS: dict[str, ParamDef] = {d[0]: ParamDef(*d) for d in _DEFS}

# What each PX4 release the SITL can be differs by in its parameters (the core behaves by which exist):
# MC_YAW_TQ_CUTOFF came with v1.16 (PR #24173, the yaw torque low-pass in MulticopterRateControl).
PX4_VERSIONS: dict[str, tuple[int, int, int]] = {"1.16": (1, 16, 0), "1.15": (1, 15, 4)}
NOT_IN_VERSION: dict[str, tuple[str, ...]] = {"1.15": ("MC_YAW_TQ_CUTOFF",), "1.16": ()}
DEFAULT_PX4_VERSION = "1.16"


def px4_definitions(version: str = DEFAULT_PX4_VERSION) -> dict[str, ParamDef]:
    """The parameter set of PX4 ``version`` ("1.15" or "1.16")."""
    if version not in PX4_VERSIONS:
        raise ValueError(f"PX4 version must be one of {sorted(PX4_VERSIONS)}, got {version!r}")
    return {n: d for n, d in DEFINITIONS.items() if n not in NOT_IN_VERSION[version]}


class ParamError(ValueError):
    pass


class ParamStore:
    """Ordered, typed parameters. Index order is fixed (the protocol needs stable indices)."""

    def __init__(self, defs: dict[str, ParamDef] | None = None) -> None:
        self.defs = dict(defs or DEFINITIONS)
        self.names = list(self.defs)
        self.values: dict[str, float] = {n: self._coerce(d, d.default) for n, d in self.defs.items()}
        self.changed: list[str] = []  # names set since the last drain (the core applies them)

    def __contains__(self, name: object) -> bool:
        return name in self.defs

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get(self, name: str) -> float:
        return self.values[name]

    def index(self, name: str) -> int:
        return self.names.index(name)

    def type_of(self, name: str) -> int:
        return self.defs[name].type

    @staticmethod
    def _coerce(d: ParamDef, value: float) -> float:
        if d.type in INTEGER_TYPES:
            return float(round(value))
        return _f32(value)

    def check(self, name: str, value: float) -> str | None:
        """Why ``value`` cannot be set (None if it can)."""
        d = self.defs.get(name)
        if d is None:
            return f"unknown parameter {name!r}"
        if not math.isfinite(value):
            return f"{name}: value must be finite"
        if d.type in INTEGER_TYPES and value != int(value):
            return f"{name}: an integer parameter takes whole numbers, got {value}"
        if not d.lo <= value <= d.hi:
            return f"{name}: {value:g} is outside [{d.lo:g}, {d.hi:g}]"
        return None

    def set(self, name: str, value: float) -> float:
        """Set and return the stored value; raises :class:`ParamError` (value unchanged)."""
        why = self.check(name, value)
        if why is not None:
            raise ParamError(why)
        self.values[name] = self._coerce(self.defs[name], value)
        self.changed.append(name)
        return self.values[name]

    def drain_changes(self) -> list[str]:
        out, self.changed = self.changed, []
        return out


def vehicle_params(store: ParamStore, vehicle: Any) -> None:
    """What the vehicle file fixes before any .params file loads: PX4's thrust curve THR_MDL_FAC and
    the hover thrust MPC_THR_HOVER (clamped to PX4's range 0.1..0.8) of this airframe."""
    rs = vehicle.rotors
    store.set("THR_MDL_FAC", rs.thr_mdl_fac)
    store.set("MPC_THR_HOVER", min(0.8, max(0.1, vehicle.total_mass_kg * vehicle.gravity_m_s2
                                            / (len(rs.rotors) * rs.max_thrust_n))))


def load_qgc_params(store: ParamStore, path: str | Path) -> list[str]:
    """Apply a QGC ``.params`` file (parsed by ``companion.params``, the one parser of the format).
    Returns the names set; raises ParamError naming the file, the parameter and the rule."""
    from companion.param_files import ParamFileError, read_param_file

    try:
        entries = read_param_file(path)
    except ParamFileError as exc:
        raise ParamError(str(exc)) from None
    done = []
    for e in entries:
        where = f"{path}: {e.name}"
        if e.name not in store.defs:
            raise ParamError(f"{where}: unknown parameter")
        if e.ptype is None:
            raise ParamError(f"{where}: a .params line needs its MAV_PARAM_TYPE (5 TAB-separated columns)")
        if e.ptype != store.type_of(e.name):
            raise ParamError(f"{where}: type {e.ptype} but the parameter is type {store.type_of(e.name)}")
        try:
            store.set(e.name, e.value)
        except ParamError as exc:
            raise ParamError(f"{path}: {exc}") from None
        done.append(e.name)
    return done
