"""What the SITL is toward its peers: PX4 (``sitl run``, the default) or ArduCopter (``sitl run
--autopilot ardupilot``). A personality is data and a few small functions on the same
bridge: which core flies (``sitl/autopilot/core.py`` or ``arducopter.py``), its parameters and how
they travel, its HEARTBEAT, its streams and what it answers to a request for one it does not have,
which sample a lockstep frame waits to see answered.

ArduPilot facts (ArduPilot 4.6 source): HEARTBEAT with MAV_AUTOPILOT_ARDUPILOTMEGA and the Copter
mode number in custom_mode, base_mode CUSTOM_MODE_ENABLED | STABILIZE | GUIDED (guided modes) |
SAFETY_ARMED (``GCS_MAVLINK_Copter::base_mode``); a SET_MESSAGE_INTERVAL for a message without an
``ap_message`` is MAV_RESULT_DENIED ("No ap_message for mavlink id", ``GCS_Common.cpp``
``handle_command_set_message_interval``), and intervals faster than 0.8 x SCHED_LOOP_RATE are capped
there (4.6); no ODOMETRY, ACTUATOR_OUTPUT_STATUS or ESC_STATUS streams, ESC_TELEMETRY_1_TO_4 instead
(rpm where the ESCs report it: here with ``max_rpm`` in the vehicle file, ``AP_ESC_Telem``); HIGHRES_IMU only from 4.6
(``--ardupilot-version 4.5`` leaves it out); PARAM_VALUE carries the value cast to float, not
byte-wise; arming is forced with param2 = 2989 (``AP_Arming::MAGIC_FORCE_ARM_VALUE``).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from companion.vehicle import VehicleModel
from sitl.autopilot import ardupilot_params
from sitl.autopilot.arducopter import ArduCopterCore
from sitl.autopilot.core import AutopilotCore
from sitl.autopilot.params import (
    DEFAULT_PX4_VERSION,
    PX4_VERSIONS,
    ParamStore,
    load_qgc_params,
    px4_definitions,
    vehicle_params,
)
from sitl.mavlink_io import mavlink

PX4_ONBOARD = {"ATTITUDE": 100.0, "HIGHRES_IMU": 50.0, "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0,
               "ODOMETRY": 30.0, "TIMESYNC": 10.0, "ATTITUDE_TARGET": 10.0, "EXTENDED_SYS_STATE": 5.0,
               "SYS_STATUS": 5.0, "ESC_STATUS": 10.0}
PX4_GCS = {"ATTITUDE": 20.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 10.0, "SYS_STATUS": 1.0,
           "EXTENDED_SYS_STATE": 1.0, "ATTITUDE_TARGET": 5.0}
PX4_STREAMS = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU", "SYS_STATUS",
               "EXTENDED_SYS_STATE", "ACTUATOR_OUTPUT_STATUS", "ATTITUDE_TARGET", "TIMESYNC", "ESC_STATUS")
# ArduPilot: SRn_* stream groups at their defaults for a telemetry port (a few Hz); the companion asks
# for what it needs with SET_MESSAGE_INTERVAL
AP_ONBOARD = {"ATTITUDE": 4.0, "SYS_STATUS": 2.0, "EXTENDED_SYS_STATE": 2.0}
AP_GCS = {"ATTITUDE": 4.0, "LOCAL_POSITION_NED": 4.0, "SYS_STATUS": 2.0, "EXTENDED_SYS_STATE": 2.0}
AP_STREAMS_46 = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU", "RAW_IMU",
                 "SERVO_OUTPUT_RAW", "SYS_STATUS", "EXTENDED_SYS_STATE", "ATTITUDE_TARGET", "ESC_TELEMETRY_1_TO_4")
# "4.5.1": the 4.5 line before PR #26407 (4.5.2: GUIDED_NOGPS levels at the current yaw, not north)
ARDUPILOT_VERSIONS = {"4.6": (4, 6, 0), "4.5": (4, 5, 7), "4.5.1": (4, 5, 1)}


@dataclass(frozen=True)
class Personality:
    name: str  # "px4" or "ardupilot"
    autopilot_type: int  # HEARTBEAT.autopilot
    onboard_rates: dict[str, float]
    gcs_rates: dict[str, float]
    streams: tuple[str, ...]  # what it can stream; a request for anything else is refused
    refuse_result: int  # the COMMAND_ACK result of that refusal
    sync_stream: str  # the sample whose answer a lockstep frame waits for
    sysid_param: str
    force_arm_magic: int
    bytewise_params: bool
    accepts_torque: bool  # SET_ACTUATOR_CONTROL_TARGET (the bundled SITL's torque input)
    version: tuple[int, int, int]
    make_core: Callable[[VehicleModel, ParamStore], Any]
    make_params: Callable[[VehicleModel, list[Path]], ParamStore]

    def interval_cap_hz(self, params: ParamStore, physics_hz: float) -> float:
        if self.name == "ardupilot":
            return min(physics_hz, 0.8 * params.get("SCHED_LOOP_RATE"))
        return physics_hz


def _px4_param_maker(version: str) -> Callable[[VehicleModel, list[Path]], ParamStore]:
    defs = px4_definitions(version)

    def make(vehicle: VehicleModel, files: list[Path]) -> ParamStore:
        store = ParamStore(defs)
        vehicle_params(store, vehicle)
        for f in files:
            load_qgc_params(store, f)
        return store

    return make


def _ap_params(vehicle: VehicleModel, files: list[Path]) -> ParamStore:
    store = ardupilot_params.ardupilot_store()
    ardupilot_params.vehicle_params(store, vehicle)
    for f in files:
        if Path(f).suffix == ".params":  # a QGC file (TAB separated) still loads
            load_qgc_params(store, f)
        else:
            ardupilot_params.load_parm(store, f)
    return store


def px4(version: str = DEFAULT_PX4_VERSION) -> Personality:
    """PX4 ``version`` ("1.16" or "1.15": v1.15 has no MC_YAW_TQ_CUTOFF, so no yaw torque low-pass)."""
    if version not in PX4_VERSIONS:
        raise ValueError(f"PX4 version must be one of {sorted(PX4_VERSIONS)}, got {version!r}")
    return Personality("px4", mavlink.MAV_AUTOPILOT_PX4, PX4_ONBOARD, PX4_GCS, PX4_STREAMS, 3, "ODOMETRY",
                       "MAV_SYS_ID", 21196, True, True, PX4_VERSIONS[version], AutopilotCore, _px4_param_maker(version))


PX4 = px4()


def ardupilot(version: str = "4.6") -> Personality:
    """ArduCopter ``version`` ("4.6"; "4.5": no HIGHRES_IMU before 4.6; "4.5.1": also levels at north on
    GUID_TIMEOUT, before PR #26407)."""
    if version not in ARDUPILOT_VERSIONS:
        raise ValueError(f"ArduPilot version must be one of {sorted(ARDUPILOT_VERSIONS)}, got {version!r}")
    streams = AP_STREAMS_46 if version == "4.6" else tuple(s for s in AP_STREAMS_46 if s != "HIGHRES_IMU")
    release = ARDUPILOT_VERSIONS[version]
    return Personality("ardupilot", mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, AP_ONBOARD, AP_GCS, streams,
                       mavlink.MAV_RESULT_DENIED, "ATTITUDE_QUATERNION", "SYSID_THISMAV", 2989, False, False,
                       release, functools.partial(ArduCopterCore, version=release), _ap_params)


def personality_for(autopilot: str, ardupilot_version: str = "4.6",
                    px4_version: str = DEFAULT_PX4_VERSION) -> Personality:
    if autopilot == "px4":
        return px4(px4_version)
    if autopilot == "ardupilot":
        return ardupilot(ardupilot_version)
    raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")


def heartbeat(p: Personality, core: Any) -> Any:
    """The personality's HEARTBEAT for the core's state."""
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if core.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    status = mavlink.MAV_STATE_ACTIVE if core.armed else mavlink.MAV_STATE_STANDBY
    if p.name == "ardupilot":
        number = core.heartbeat_mode()
        if core.nav_state in ("GUIDED_NOGPS",):
            base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, p.autopilot_type, base, number,
                                                 status, 3)
    main, sub = core.heartbeat_mode()
    if main in (4, 6):  # auto and offboard modes carry the auto/guided flags
        base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if core.armed and core.nav_state != core.user_mode:
        status = mavlink.MAV_STATE_CRITICAL  # in a failsafe
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, p.autopilot_type, base,
                                             (main << 16) | (sub << 24), status, 3)


def autopilot_version(p: Personality) -> Any:
    """AUTOPILOT_VERSION: the version, official release, uid "SITL" (what `params push` looks for)."""
    caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
    major, minor, patch = p.version
    version = (major << 24) | (minor << 16) | (patch << 8) | 255
    return mavlink.MAVLink_autopilot_version_message(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                     0, 0, 0x5349544C)
