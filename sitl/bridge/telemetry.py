"""The SITL's telemetry toward a companion or a ground station, as PX4 sends it:
the message encoders (internal frames -> NED/FRD through ``companion.link.frames`` only) and the
stream table of each link (PX4's onboard-mode defaults for the offboard-API link, a small set for a
ground station; SET_MESSAGE_INTERVAL changes them). Pure: the sim's state comes in as arguments.

MAVLink facts (docs/design/mavlink.md): HEARTBEAT MAV_TYPE_QUADROTOR / MAV_AUTOPILOT_PX4 with PX4's
custom_mode (1.2); SET_MESSAGE_INTERVAL (1.5); default onboard streams (docs/design/px4_core.md 10).
"""

from __future__ import annotations

import math
import random
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega  # ESC_TELEMETRY_1_TO_4 is ArduPilot's own message

from companion.link import frames
from companion.link.dialect import ESC_STATUS_ID
from companion.rotation import quat_to_euler, world_to_body
from companion.vehicle import VehicleModel
from sitl.autopilot.outputs import esc_rpm, output_values
from sitl.autopilot.params import ParamStore
from sitl.bridge import personality
from sitl.bridge.personality import PX4, Personality
from sitl.mavlink_io import ESC_STATUS, mavlink

STREAMABLE = {"ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
              "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
              "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
              "ODOMETRY": mavlink.MAVLINK_MSG_ID_ODOMETRY, "HIGHRES_IMU": mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
              "RAW_IMU": mavlink.MAVLINK_MSG_ID_RAW_IMU, "SERVO_OUTPUT_RAW": mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
              "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
              "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
              "ACTUATOR_OUTPUT_STATUS": mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
              "ATTITUDE_TARGET": mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, "TIMESYNC": mavlink.MAVLINK_MSG_ID_TIMESYNC,
              "ESC_STATUS": ESC_STATUS_ID, "ESC_TELEMETRY_1_TO_4": ardupilotmega.MAVLINK_MSG_ID_ESC_TELEMETRY_1_TO_4}
ID_TO_NAME = {v: k for k, v in STREAMABLE.items()}


class StreamTable:
    """Per link: each stream's rate [Hz] and when it is next due (sim time). The defaults, what can be
    streamed and the fastest rate come from the personality (personality.py)."""

    def __init__(self, physics_hz: float, personality: Personality = PX4, cap_hz: float | None = None) -> None:
        self.physics_hz = physics_hz
        self.personality = personality
        self.cap_hz = physics_hz if cap_hz is None else cap_hz
        self.defaults = {"offboard": personality.onboard_rates, "gcs": personality.gcs_rates}
        self.rates: dict[str, dict[str, float]] = {k: dict(v) for k, v in self.defaults.items()}
        self.next_due: dict[tuple[str, str], float] = {}
        # the companion answers the sync sample at once: it (and its pose partner) go out first, and the
        # rest of the frame's telemetry is packed while the answer is on its way
        self.first = ("ODOMETRY",) if personality.sync_stream == "ODOMETRY" else (
            "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION")

    def streamable(self, name: str) -> bool:
        return name in self.personality.streams

    def set_interval(self, link_name: str, name: str, interval_us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL: < 0 off, 0 the default, else 1e6 / interval (capped)."""
        if interval_us < 0:
            self.rates[link_name][name] = 0.0
        elif interval_us == 0:
            self.rates[link_name][name] = self.defaults[link_name].get(name, 0.0)
        else:
            self.rates[link_name][name] = min(1e6 / interval_us, self.cap_hz)
        self.next_due.pop((link_name, name), None)

    def due(self, link_name: str, t: float, publishes: Any) -> list[str]:
        """The streams due at sim time t, the sync sample first (see ``first``). Each one's next time
        is set here."""
        streams = self.rates[link_name]
        order = tuple((n, streams[n]) for n in self.first if n in streams)
        out = []
        for name, hz in (*order, *((n, h) for n, h in streams.items() if n not in self.first)):
            if hz <= 0 or not publishes(name):
                continue
            key = (link_name, name)
            due = self.next_due.get(key, 0.0)
            if t + 1e-9 >= due:
                out.append(name)
                self.next_due[key] = max(due + 1.0 / hz, t - 0.5 / hz)
        return out


class TelemetryEncoder:
    """MAVLink messages from the sim's state, as PX4 fills them."""

    def __init__(self, vehicle: VehicleModel, params: ParamStore, seed: int, personality: Personality = PX4) -> None:
        self.vehicle, self.params, self.personality = vehicle, params, personality
        self._rng = random.Random(seed)

    def publishes(self, name: str) -> bool:
        """PX4 sends nothing on a stream whose topic nobody publishes (``get_size()`` 0): here ESC_STATUS
        without ESC telemetry (no ``max_rpm`` in the vehicle file)."""
        return name not in ("ESC_STATUS", "ESC_TELEMETRY_1_TO_4") or self.vehicle.rotors.max_rpm is not None

    def heartbeat(self, core: Any) -> Any:
        return personality.heartbeat(self.personality, core)

    def autopilot_version(self) -> Any:
        return personality.autopilot_version(self.personality)

    def build(self, name: str, t: float, s: Any, core: Any, accel_world: tuple[float, float, float],
              malformed: int) -> Any:
        """One stream's message at sim time t [s] from plant state s and the autopilot core."""
        t_ms, t_us = int(t * 1000) & 0xFFFFFFFF, int(t * 1e6)
        q = frames.quat_internal_to_ned(s.attitude_q)
        rates = frames.flu_to_frd(s.body_rates_rad_s)
        pos = frames.internal_to_ned(s.position_m)
        vel = frames.internal_to_ned(s.velocity_m_s)
        if name == "ATTITUDE":
            roll, pitch, yaw = frames.euler_internal_to_ned(*quat_to_euler(s.attitude_q))
            return mavlink.MAVLink_attitude_message(t_ms, roll, pitch, yaw, *rates)
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(t_ms, *q, *rates)
        if name == "LOCAL_POSITION_NED":
            return mavlink.MAVLink_local_position_ned_message(t_ms, *pos, *vel)
        if name == "ODOMETRY":
            # pose in MAV_FRAME_LOCAL_NED, twist in the body (MAV_FRAME_BODY_FRD) as PX4 sends it
            vb = frames.flu_to_frd(world_to_body(s.attitude_q, s.velocity_m_s))
            nan21 = [math.nan] * 21
            return mavlink.MAVLink_odometry_message(t_us, mavlink.MAV_FRAME_LOCAL_NED,
                                                    mavlink.MAV_FRAME_BODY_FRD, *pos, q, *vb, *rates, nan21, nan21,
                                                    0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        if name == "HIGHRES_IMU":
            return self._imu(t_us, s, rates, pos, accel_world)
        if name == "RAW_IMU":  # mG and mrad/s (ArduPilot's send_raw_imu)
            hi = self._imu(t_us, s, rates, pos, accel_world)
            acc = [round(a / 9.80665 * 1000.0) for a in (hi.xacc, hi.yacc, hi.zacc)]
            gyr = [round(w * 1000.0) for w in (hi.xgyro, hi.ygyro, hi.zgyro)]
            return mavlink.MAVLink_raw_imu_message(t_us, *acc, *gyr, 0, 0, 0)
        if name == "SERVO_OUTPUT_RAW":  # ArduPilot: PWM us of SERVO1..8 (motors 1..4 on 1..4)
            pwm = core.motors.pwm(core.armed) + [0] * 8
            return mavlink.MAVLink_servo_output_raw_message(t_us & 0xFFFFFFFF, 0, *pwm[:8])
        if name == "SYS_STATUS":
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                       | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            return mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 100, 16800, -1, -1, 0,
                                                      min(malformed, 65535), 0, 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND if core.land.landed else mavlink.MAV_LANDED_STATE_IN_AIR
            return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "ACTUATOR_OUTPUT_STATUS":
            act = output_values(core.motor_signal, core.armed, self.params)
            return mavlink.MAVLink_actuator_output_status_message(t_us, len(act), act + [0.0] * (32 - len(act)))
        if name == "ESC_STATUS":
            rpm = esc_rpm(s.motor_signal, self.vehicle.rotors, core.armed)
            return ESC_STATUS(0, t_us, rpm, [16.8] * 4, [0.0] * 4)
        if name == "ESC_TELEMETRY_1_TO_4":  # ArduPilot's: rpm (uint16), 16.80 V, no time stamp
            rpm = [min(65535, max(0, r)) for r in esc_rpm(s.motor_signal, self.vehicle.rotors, core.armed)]
            return ardupilotmega.MAVLink_esc_telemetry_1_to_4_message([30] * 4, [1680] * 4, [0] * 4, [0] * 4, rpm,
                                                                      [0] * 4)
        if name == "ATTITUDE_TARGET":
            sp_rates = frames.flu_to_frd(core.rates_sp)
            return mavlink.MAVLink_attitude_target_message(t_ms, 0, frames.quat_internal_to_ned(core.q_sp),
                                                           *sp_rates, core.thrust_sp)
        if name == "TIMESYNC":
            return mavlink.MAVLink_timesync_message(0, int(t * 1e9))
        raise KeyError(name)

    def _imu(self, t_us: int, s: Any, rates: Any, pos: Any, a: tuple[float, float, float]) -> Any:
        g = self.vehicle.gravity_m_s2
        f_world = (a[0], a[1], a[2] + g)  # specific force (what an accelerometer reads)
        acc = list(frames.flu_to_frd(world_to_body(s.attitude_q, f_world)))
        gyr = list(rates)
        if self.params.get("SIM_IMU_NOISE"):
            for i, sd in enumerate((0.05, 0.05, 0.05)):
                acc[i] += self._rng.gauss(0.0, sd)
            for i in range(3):
                gyr[i] += self._rng.gauss(0.0, 0.005)
        return mavlink.MAVLink_highres_imu_message(t_us, *acc, *gyr, 0.0, 0.0, 0.0, 1013.25, 0.0,
                                                   -pos[2], 20.0, 0b111111)
