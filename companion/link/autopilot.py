"""The companion's MAVLink link to the autopilot (pymavlink; a shell module).

Connection strings are pymavlink's (``udpin:0.0.0.0:14540`` default, ``udpout:``, ``tcp:``, a serial
device with ``--baud``). We speak as component 191 (MAV_COMP_ID_ONBOARD_COMPUTER) of the vehicle's
system id, with HEARTBEAT type MAV_TYPE_ONBOARD_CONTROLLER. Telemetry is decoded through
``companion.link.frames`` only; setpoints are SET_ATTITUDE_TARGET with type_mask 128 (body rates +
normalized thrust; never THROTTLE_IGNORE).
"""

from __future__ import annotations

import math
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from companion.link import frames
from companion.link.commands import CommandClient, CommandWork
from companion.link.dialect import register_esc_status
from companion.link.param_client import ParamClient
from companion.link.signing import load_signing_key, signing_timestamp_now

MAV_COMP_ID_ONBOARD_COMPUTER = 191
PX4_MAIN_OFFBOARD = 6


class VehicleState(NamedTuple):
    t_s: float  # autopilot time
    position_m: tuple[float, float, float]  # internal world (z up)
    velocity_m_s: tuple[float, float, float]
    attitude_q: tuple[float, float, float, float]  # body FLU -> world
    body_rates_rad_s: tuple[float, float, float]  # FLU


def decode_odometry(m: Any) -> VehicleState | None:
    """ODOMETRY (pose in MAV_FRAME_LOCAL_NED, twist in MAV_FRAME_BODY_FRD, as PX4) -> internal frames.
    None if any field is not finite, the quaternion is degenerate, or the autopilot flags the
    estimate as failed (``quality`` = -1, MAVLink's ODOMETRY definition)."""
    if getattr(m, "quality", 0) < 0:
        return None
    vals = [m.x, m.y, m.z, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed, m.yawspeed, *m.q]
    if not all(math.isfinite(v) for v in vals):
        return None
    n = math.sqrt(sum(c * c for c in m.q))
    if not 0.5 < n < 1.5:
        return None
    q = frames.quat_ned_to_internal([c / n for c in m.q])
    pos = frames.ned_to_internal((m.x, m.y, m.z))
    vb = frames.frd_to_flu((m.vx, m.vy, m.vz))
    if m.child_frame_id == mavutil.mavlink.MAV_FRAME_BODY_FRD:
        w, x, y, z = q
        R = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
             (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
             (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
        vel = tuple(R[i][0] * vb[0] + R[i][1] * vb[1] + R[i][2] * vb[2] for i in range(3))
    else:  # twist already in the local frame
        vel = frames.ned_to_internal((m.vx, m.vy, m.vz))
    rates = frames.frd_to_flu((m.rollspeed, m.pitchspeed, m.yawspeed))
    return VehicleState(m.time_usec * 1e-6, pos, (vel[0], vel[1], vel[2]), q, rates)


def decode_flight_sw_version(v: int) -> tuple[int, int, int]:
    """AUTOPILOT_VERSION.flight_sw_version: major << 24 | minor << 16 | patch << 8 | release type (PX4
    and ArduPilot both fill it so)."""
    return ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)


class ImuSample(NamedTuple):
    """An IMU sample as HIGHRES_IMU carries it: FRD, m/s^2 (specific force) and rad/s."""

    time_usec: int
    xacc: float
    yacc: float
    zacc: float
    xgyro: float
    ygyro: float
    zgyro: float


GRAVITY_MSS = 9.80665  # ArduPilot's GRAVITY_MSS (AP_Math/definitions.h)


def decode_raw_imu(m: Any) -> ImuSample:
    """ArduPilot's RAW_IMU (what it has before 4.6, or on boards of 1 MB flash) in HIGHRES_IMU's units:
    it sends the first IMU's accel * 1000 / GRAVITY_MSS (mG) and gyro * 1000 (mrad/s), stamped with
    micros64 (libraries/GCS_MAVLink/GCS_Common.cpp, send_raw_imu)."""
    a, w = GRAVITY_MSS / 1000.0, 1.0 / 1000.0
    return ImuSample(m.time_usec, m.xacc * a, m.yacc * a, m.zacc * a, m.xgyro * w, m.ygyro * w, m.zgyro * w)


register_esc_status(mavutil.mavlink)  # ESC_STATUS, which pymavlink's dialect lacks


class AutopilotLink:
    def __init__(self, url: str, sysid: int = 1, baud: int = 921600, signing_key: Path | None = None,
                 tlog: Path | None = None) -> None:
        self.conn = mavutil.mavlink_connection(url, baud=baud, source_system=sysid,
                                               source_component=MAV_COMP_ID_ONBOARD_COMPUTER, autoreconnect=True)
        self.sysid = sysid
        self.target_component = 1
        self.profile: str | None = None
        self.sent = 0
        # every COMMAND_LONG goes through it: resent until its ACK (commands.py); parameters likewise
        # until their PARAM_VALUE (param_client.py)
        self.commands = CommandClient(self.send_command)
        self.params = ParamClient(
            lambda name: self.conn.mav.param_request_read_send(self.sysid, self.target_component, name.encode(), -1),
            lambda name, wire, ptype: self.conn.mav.param_set_send(self.sysid, self.target_component, name.encode(),
                                                                   wire, ptype))
        self._ts_file: Path | None = None
        if signing_key is not None:
            # MAVLink 2 signing; the timestamp must never go backwards for our stream, so it is
            # persisted beside the key (PX4 keeps it with the key too) and resumed after a restart
            key = load_signing_key(signing_key)
            self._ts_file = Path(str(signing_key) + ".timestamp")
            now = signing_timestamp_now()
            saved = int(self._ts_file.read_text()) if self._ts_file.exists() else 0
            self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned,
                                    initial_timestamp=max(now, saved + 1), link_id=0)
        self._tlog: Any = None
        if tlog is not None:
            # both directions, 8-byte big-endian microseconds + frame (mavlogdump, MAVExplorer).
            # Not mavutil's setup_logfile: its UDP class overrides recv_msg without logging, so
            # received messages never reached the file; post_message sees every link's.
            # unbuffered, one write per record: a kill at any moment leaves whole records on disk
            self._tlog = Path(tlog).open("wb", buffering=0)  # noqa: SIM115 (closed in close())
            write, post = self.conn.write, self.conn.post_message

            def write_and_log(buf: bytes) -> None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + bytes(buf))
                write(buf)

            def post_and_log(msg: Any) -> None:
                if msg.get_type() != "BAD_DATA":
                    self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
                post(msg)

            self.conn.write = write_and_log
            self.conn.post_message = post_and_log

    @staticmethod
    def _allow_unsigned(mav: Any, msg_id: int) -> bool:
        return msg_id == mavutil.mavlink.MAVLINK_MSG_ID_RADIO_STATUS

    def close(self) -> None:
        if self._ts_file is not None and self.conn.mav.signing.timestamp:
            self._ts_file.write_text(str(self.conn.mav.signing.timestamp))
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        self.conn.close()

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                                     0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)

    def recv(self, timeout: float) -> Any:
        m = self.conn.recv_match(blocking=True, timeout=timeout)
        if m is None or m.get_type() == "BAD_DATA":
            return None
        return m

    @staticmethod
    def detect_profile(hb: Any) -> str | None:
        if hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4:
            return "px4"
        if hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return "ardupilot"
        return None

    def send_command(self, command: int, confirmation: int, params: tuple[float, ...]) -> None:
        """One COMMAND_LONG transmission (the command client, commands.py, owns the retries)."""
        self.conn.mav.command_long_send(self.sysid, self.target_component, command, confirmation, *params[:7])

    def _command(self, command: int, *params: float, on_done: Callable[[CommandWork], None] | None = None) -> None:
        self.commands.submit(command, params, time.monotonic(), on_done)

    def request_interval(self, msg_id: int, hz: float, on_done: Callable[[CommandWork], None] | None = None) -> None:
        self._command(mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz if hz > 0 else -1,
                      on_done=on_done)

    def request_message(self, msg_id: int) -> None:
        """MAV_CMD_REQUEST_MESSAGE (e.g. AUTOPILOT_VERSION, 148), resent until its ACK."""
        self._command(mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id)

    def set_mode_offboard(self) -> None:
        self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                      PX4_MAIN_OFFBOARD)

    def set_mode_px4(self, main: int, sub: int) -> None:
        self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def set_mode_apm(self, mode: int) -> None:
        """ArduPilot: DO_SET_MODE with the Copter mode number as custom mode."""
        self._command(mavutil.mavlink.MAV_CMD_DO_SET_MODE, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def arm(self) -> None:
        self._command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def named_value(self, t_s: float, name: str, value: float) -> None:
        self.conn.mav.named_value_float_send(int(t_s * 1000) & 0xFFFFFFFF, name.encode(), value)

    def statustext(self, severity: int, text: str) -> None:
        self.conn.mav.statustext_send(severity, text[:50].encode())

    def send_torque(self, t_s: float, torque_norm_flu: tuple[float, float, float], thrust: float) -> None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: normalized roll/pitch/yaw torque (FRD) and thrust.
        PX4 >= 1.14 removed this input; the bundled SITL takes it while SIM_TORQUE_EN = 1."""
        c = frames.flu_to_frd(torque_norm_flu)
        if not (all(math.isfinite(x) and -1.0 <= x <= 1.0 for x in c) and math.isfinite(thrust)
                and 0.0 <= thrust <= 1.0):
            raise ValueError(f"refusing a non-finite or out-of-range torque setpoint: {c}, thrust {thrust}")
        self.conn.mav.set_actuator_control_target_send(int(t_s * 1e6), 0, self.sysid, self.target_component,
                                                       [c[0], c[1], c[2], thrust, 0.0, 0.0, 0.0, 0.0])
        self.sent += 1

    def send_rates(self, t_s: float, body_rates_flu: tuple[float, float, float], thrust: float) -> None:
        """SET_ATTITUDE_TARGET type_mask 128. Refuses (raises) anything non-finite or out of range:
        the caller must never get here with such a value."""
        r = frames.flu_to_frd(body_rates_flu)
        if not (all(math.isfinite(x) for x in r) and math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            raise ValueError(f"refusing a non-finite or out-of-range setpoint: rates {r}, thrust {thrust}")
        self.conn.mav.set_attitude_target_send(int(t_s * 1000) & 0xFFFFFFFF, self.sysid, self.target_component, 128,
                                               [1.0, 0.0, 0.0, 0.0], r[0], r[1], r[2], thrust)
        self.sent += 1
