"""``sitl run``: the simulated vehicle toward a companion, a ground station or MAVSDK, like PX4 SITL.

The shell around the pure cores: sockets (``mavlink_io.UdpLink``), clocks, files. Each frame (default
250 Hz of sim time) it reads every pending datagram on both links, runs the autopilot core and
the plant at the physics rate (1 kHz), sends the telemetry that is due, and then either waits for
the companion's answer to the frame's ODOMETRY (``lockstep``: deterministic and faster than real
time; the companion's messages are queued and taken in, in order, at one point per frame: up to
and including the setpoint stamped with the time of the ODOMETRY sent ``lockstep_lag`` frames
ago, so neither a backlog of older answers nor a message that comes early changes when anything
acts; the wait is bounded in wall time, and after ``LOCKSTEP_GIVE_UP_FRAMES`` frames without an
answer the bridge stops waiting, so an offboard-loss failsafe still fires quickly) or sleeps to
the wall clock
(``realtime``, optionally ``speed`` x). In lockstep, sim time starts with the companion's first
packet (before it, heartbeat and state go out at 10 Hz of wall time): a run is then reproducible
whatever the start-up order.

MAVLink facts (MAVLINK_REFERENCE.md): HEARTBEAT MAV_TYPE_QUADROTOR / MAV_AUTOPILOT_PX4 with PX4's
custom_mode (1.2); COMMAND_ACK for every COMMAND_LONG, UNSUPPORTED for what we do not do;
SET_ATTITUDE_TARGET type_mask 128 (rates) and 7 (attitude), THROTTLE_IGNORE is not proof of life
(1.1, 1.4); the parameter protocol with byte-wise INT32 (5.3); MAV_CMD_INJECT_FAILURE gated by
SYS_FAILURE_EN (3.2); SET_MESSAGE_INTERVAL (1.5); default onboard streams (PX4_CORE.md 10).
All frame conversions go through ``companion.link.frames``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import random
import select
import statistics
import struct
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.link import frames
from companion.link.dialect import ESC_STATUS_ID
from companion.link.signing import load_signing_key
from companion.rotation import quat_to_euler, world_to_body
from companion.vehicle import DEFAULT_VEHICLE, VehicleModel, load_vehicle
from sitl.autopilot.core import AutopilotCore, Setpoint, decode_custom_mode
from sitl.autopilot.outputs import esc_rpm, output_values
from sitl.autopilot.params import INT32, ParamError, ParamStore, load_qgc_params, vehicle_params
from sitl.mavlink_io import ESC_STATUS, TlogWriter, UdpLink, mavlink
from sitl.plant.faults import Profile, RotorFault
from sitl.plant.jsbsim_engine import make_plant
from sitl.plant.wind import Wind
from sitl.scenario import start_state

START_GROUND_CLEARANCE_M = 1.0  # --start reference: the ground this far below the start
LOCKSTEP_GIVE_UP_FRAMES = 25
FORCE_ARM_MAGIC = 21196

MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4

# default stream rates [Hz]: PX4 onboard mode for the offboard-API link, a small set for a GCS
ONBOARD_RATES = {"ATTITUDE": 100.0, "HIGHRES_IMU": 50.0, "ATTITUDE_QUATERNION": 50.0, "LOCAL_POSITION_NED": 30.0,
                 "ODOMETRY": 30.0, "TIMESYNC": 10.0, "ATTITUDE_TARGET": 10.0, "EXTENDED_SYS_STATE": 5.0,
                 "SYS_STATUS": 5.0, "ESC_STATUS": 10.0}
GCS_RATES = {"ATTITUDE": 20.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 10.0, "SYS_STATUS": 1.0,
             "EXTENDED_SYS_STATE": 1.0, "ATTITUDE_TARGET": 5.0}
STREAMABLE = {"ATTITUDE": mavlink.MAVLINK_MSG_ID_ATTITUDE,
              "ATTITUDE_QUATERNION": mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
              "LOCAL_POSITION_NED": mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
              "ODOMETRY": mavlink.MAVLINK_MSG_ID_ODOMETRY, "HIGHRES_IMU": mavlink.MAVLINK_MSG_ID_HIGHRES_IMU,
              "SYS_STATUS": mavlink.MAVLINK_MSG_ID_SYS_STATUS,
              "EXTENDED_SYS_STATE": mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
              "ACTUATOR_OUTPUT_STATUS": mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
              "ATTITUDE_TARGET": mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET, "TIMESYNC": mavlink.MAVLINK_MSG_ID_TIMESYNC,
              "ESC_STATUS": ESC_STATUS_ID}
ID_TO_NAME = {v: k for k, v in STREAMABLE.items()}


@dataclass
class BridgeConfig:
    vehicle: Path = DEFAULT_VEHICLE
    params: list[Path] = field(default_factory=list)
    scenario: Path | None = None
    lockstep: bool = True
    speed: float = 1.0
    frame_hz: float = 250.0
    physics_hz: float = 1000.0
    duration_s: float | None = None
    host: str = "127.0.0.1"
    offboard_port: int = 14580  # we listen here ...
    offboard_remote_port: int = 14540  # ... and send here (the companion's udpin port)
    gcs_port: int = 18570
    gcs_remote_port: int = 14550
    lockstep_timeout_s: float = 0.05
    # lockstep: the frame waits for the answer to the ODOMETRY sent this many frames ago. 0: the
    # setpoint acts on the next frame (no transport delay); 1: one frame later, and the companion
    # computes while the sim runs the next frame (faster, still reproducible)
    lockstep_lag: int = 0
    tlog: Path | None = None
    summary_json: Path | None = None
    signing_key: Path | None = None
    engine: str = "native"
    seed: int = 0
    # "ground": at rest on the ground, disarmed (a vehicle on the pad). "reference": armed, in the air,
    # trimmed on the scenario's reference at t = 0 and held there ("pinned", as on a test stand) for
    # ``hold_s`` of autopilot time, so that a companion can connect and take OFFBOARD; the plant is
    # released at autopilot time hold_s, its time 0 (scenario times are plant times). For campaigns
    # over MAVLink (sitl/campaign/mavlink.py), which must fly what the in-process runs fly.
    start: str = "ground"
    hold_s: float = 0.0


class Bridge:
    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self.vehicle: VehicleModel = load_vehicle(cfg.vehicle)
        self.params = ParamStore()
        v = self.vehicle
        vehicle_params(self.params, v)
        for p in cfg.params:
            load_qgc_params(self.params, p)
        self.params.drain_changes()
        self.scenario = None
        faults = None
        wind = None
        if cfg.scenario is not None:
            from sitl.scenario import load_scenario

            self.scenario = load_scenario(cfg.scenario)
            self.vehicle = self.scenario.vehicle_for(self.vehicle)
            faults = self.scenario.faults("rotor")
            wind = self.scenario.wind
        self.sysid = int(self.params.get("MAV_SYS_ID"))
        self.compid = int(self.params.get("MAV_COMP_ID"))
        self.dt = 1.0 / cfg.physics_hz
        self.t_release = 0.0  # autopilot time at which plant time 0 starts
        ground_z = 0.0
        if cfg.start == "reference":
            if self.scenario is None:
                raise ValueError("--start reference needs --scenario (the reference to start on)")
            ground_z = self.scenario.initial_position_m[2] - START_GROUND_CLEARANCE_M
            self.t_release = cfg.hold_s
        elif cfg.start != "ground":
            raise ValueError(f"start must be 'ground' or 'reference', got {cfg.start!r}")
        self._plant_kwargs: dict[str, Any] = dict(faults=faults, wind=wind, ground_z_m=ground_z)
        self.plant = make_plant(cfg.engine, self.vehicle, **self._plant_kwargs)
        self.core = AutopilotCore(self.vehicle, self.params)
        if self.scenario is not None and cfg.start == "reference":
            self.state = start_state(self.plant, self.vehicle, self.scenario, "rotor")
            self._start_in_air()
        else:
            self.state = self.plant.initial_state(motor_signal=(0.0,) * 4)
        self.t = 0.0
        self.pinned_steps = 0
        self.nav_at_release: str | None = None  # with --start reference: who flies at the release
        self.steps_per_frame = max(1, round(cfg.physics_hz / cfg.frame_hz))
        self.tlog = TlogWriter(cfg.tlog) if cfg.tlog else None
        key = load_signing_key(cfg.signing_key) if cfg.signing_key else None
        h = cfg.host
        self.offboard = UdpLink("offboard", (h, cfg.offboard_port), (h, cfg.offboard_remote_port), self.sysid,
                                self.compid, key, self.tlog)
        self.gcs = UdpLink("gcs", (h, cfg.gcs_port), (h, cfg.gcs_remote_port), self.sysid, self.compid, key,
                           self.tlog)
        self.links = (self.offboard, self.gcs)
        self.streams: dict[str, dict[str, float]] = {"offboard": dict(ONBOARD_RATES), "gcs": dict(GCS_RATES)}
        self.next_due: dict[tuple[str, str], float] = {}
        self.param_queue: dict[str, list[int]] = {"offboard": [], "gcs": []}
        self.setpoints = 0
        self.lockstep_timeouts = 0
        self.foreign_clock_setpoints = 0  # lockstep answers stamped on another clock than ours
        self.lockstep_wait_s: list[float] = []  # wall time a frame waited for its answer
        self.frames = 0
        self.lockstep_timeout_at_s: list[float] = []
        self.frames_without_setpoint = LOCKSTEP_GIVE_UP_FRAMES
        self.lockstep_await_us: int | None = None  # the ODOMETRY stamp whose answer a frame waits for
        self.lockstep_answered = True
        self._answered_us: int | None = None
        self.odometry_stamps: deque[int] = deque(maxlen=8)  # stamps of the ODOMETRY sent to the companion
        self.offboard_queue: deque[Any] = deque()
        self.invalid_setpoints = 0
        self.ignored_other_system = 0
        self.torque_refused = 0
        self.faults_applied: list[dict[str, Any]] = []
        self._accel_world = (0.0, 0.0, 0.0)
        self._rng = random.Random(cfg.seed)
        self._boot_wall = time.time()
        self.stop_requested = False
        self.hb_next = 0.0

    def _start_in_air(self) -> None:
        self.core.start_airborne(0.0, self.state, self.dt)

    # -- lifecycle -------------------------------------------------------------------------------

    def close(self) -> None:
        for link in self.links:
            link.close()
        if self.tlog is not None:
            self.tlog.close()
        if hasattr(self.plant, "close"):
            self.plant.close()

    def run(self) -> dict[str, Any]:
        wall0 = time.monotonic()
        try:
            while not self.stop_requested and (self.cfg.duration_s is None or self.t < self.cfg.duration_s - 1e-9):
                if self.cfg.lockstep and self.offboard.packets_in == 0:
                    # lockstep: sim time starts with the companion's first packet, so a run does not
                    # depend on when the companion was started. Until then, heartbeat and state at
                    # 10 Hz (wall) so that it can find us; the sim stays at t = 0.
                    self._announce()
                    self._select(0.1)
                    wall0 = time.monotonic()  # the run's clock starts with the companion
                    continue
                got = self.setpoints
                self.frame()
                if self.cfg.lockstep:
                    self._lockstep_sync(got)
                else:
                    target = wall0 + self.t / self.cfg.speed
                    while (rest := target - time.monotonic()) > 0:
                        self._select(rest)
        finally:
            summary = self.summary(time.monotonic() - wall0)
            if self.cfg.summary_json:
                Path(self.cfg.summary_json).write_text(json.dumps(summary, indent=2))
            self.close()
        return summary

    def _announce(self) -> None:
        for link in self.links:
            link.send(self._heartbeat())
            for name, hz in self.streams[link.name].items():
                if hz > 0 and self._publishes(name):
                    link.send(self.build(name))
        self._send_params()

    def _publishes(self, name: str) -> bool:
        """PX4 sends nothing on a stream whose topic nobody publishes (``get_size()`` 0): here ESC_STATUS
        without ESC telemetry (no ``max_rpm`` in the vehicle file)."""
        return name != "ESC_STATUS" or self.vehicle.rotors.max_rpm is not None

    def _select(self, timeout: float) -> None:
        r, _, _ = select.select([lk.sock for lk in self.links], [], [], max(0.0, timeout))
        if r:
            self.poll()

    def _lockstep_sync(self, setpoints_before: int) -> None:
        """End of a lockstep frame: take in the companion's messages, in order, up to and including
        its answer to the ODOMETRY sent ``lockstep_lag`` frames ago (0: this frame's), waiting for it
        (bounded); later messages stay queued for the next frame. So what reaches the autopilot
        core, and when, depends only on the message streams, never on process timing."""
        stamps = self.odometry_stamps
        lag = self.cfg.lockstep_lag
        if len(stamps) <= lag:
            self._consume(None)  # no sample that old yet (start-up)
            return
        self.lockstep_await_us = stamps[-1 - lag]
        if self.lockstep_await_us == self._answered_us:
            return  # answered already (a frame without ODOMETRY)
        self.lockstep_answered = False
        self._consume(self.lockstep_await_us)
        if self.setpoints > setpoints_before:  # the companion is streaming (maybe still catching up)
            self.frames_without_setpoint = 0
        if not self.lockstep_answered and self.frames_without_setpoint < LOCKSTEP_GIVE_UP_FRAMES:
            w0 = time.monotonic()
            deadline = w0 + self.cfg.lockstep_timeout_s
            while not self.lockstep_answered and (rest := deadline - time.monotonic()) > 0:
                self._select(rest)
                self._consume(self.lockstep_await_us)
            if self.lockstep_answered and len(self.lockstep_wait_s) < 100_000:
                self.lockstep_wait_s.append(time.monotonic() - w0)
            if not self.lockstep_answered:
                self.lockstep_timeouts += 1  # this frame ran on without its answer: not reproducible
                if len(self.lockstep_timeout_at_s) < 20:
                    self.lockstep_timeout_at_s.append(round(self.t, 4))
        if self.lockstep_answered:
            self.frames_without_setpoint = 0
            self._answered_us = self.lockstep_await_us
        else:
            self.frames_without_setpoint += 1
            self._consume(None)  # running free: take whatever came

    def _consume(self, until_us: int | None) -> None:
        """Handle queued offboard-link messages in arrival order; with ``until_us``, stop right after
        the setpoint that answers that sample."""
        q = self.offboard_queue
        while q:
            self.handle(self.offboard, q.popleft())
            if until_us is not None and self.lockstep_answered:
                return

    def poll(self) -> None:
        for link in self.links:
            link.poll(self._handler(link))

    def _handler(self, link: UdpLink) -> Callable[[Any], None]:
        if link is self.offboard and self.cfg.lockstep:
            return self.offboard_queue.append  # taken in at the frame's sync point (_lockstep_sync)
        return lambda m: self.handle(link, m)

    # -- one frame --------------------------------------------------------------------------------

    def frame(self) -> None:
        self.frames += 1
        self.poll()
        for _ in range(self.steps_per_frame):
            u = self.core.step(self.t, self.state, self.dt)
            if self.t < self.t_release - 1e-9:  # pinned on the reference until the release
                # the stand holds the motors at their trim too: the outputs reported are the plant's
                self.core.motor_signal = list(self.state.motor_signal)
                self.pinned_steps += 1
                self.t = self.pinned_steps * self.dt
                if self.t >= self.t_release - 1e-9:
                    self.nav_at_release = self.core.nav_state
                    self.core.rate.reset()  # the rate integrator wound up while the plant could not move
                continue
            v0 = self.state.velocity_m_s
            self.state = self.plant.step_rotor(self.state, u, self.dt)
            v1 = self.state.velocity_m_s
            self._accel_world = tuple((b - a) / self.dt for a, b in zip(v0, v1, strict=True))
            self.t = self.t_release + self.state.t_s
        for sev, text in self.core.outbox:
            self._statustext(sev, text)
        self.core.outbox.clear()
        self._send_due()
        self._send_params()

    def _send_due(self) -> None:
        t = self.t
        if t >= self.hb_next:
            for link in self.links:
                link.send(self._heartbeat())
            self.hb_next = t + 1.0
        for link in self.links:
            # ODOMETRY first: the companion answers it at once, and packs the rest of the frame's
            # telemetry while the answer is on its way (in lockstep it is the critical path)
            streams = self.streams[link.name]
            order = (("ODOMETRY", streams["ODOMETRY"]),) if "ODOMETRY" in streams else ()
            for name, hz in (*order, *((n, h) for n, h in streams.items() if n != "ODOMETRY")):
                if hz <= 0 or not self._publishes(name):
                    continue
                key = (link.name, name)
                due = self.next_due.get(key, 0.0)
                if t + 1e-9 >= due:
                    link.send(self.build(name))
                    if name == "ODOMETRY" and link is self.offboard:
                        self.odometry_stamps.append(self._t_us())
                    self.next_due[key] = max(due + 1.0 / hz, t - 0.5 / hz)

    # -- telemetry builders (internal frames -> NED/FRD through frames.py) -----------------------

    def _t_ms(self) -> int:
        return int(self.t * 1000) & 0xFFFFFFFF

    def _t_us(self) -> int:
        return int(self.t * 1e6)

    def _heartbeat(self) -> Any:
        main, sub = self.core.heartbeat_mode()
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if main in (4, 6):  # auto and offboard modes carry the auto/guided flags
            base |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.core.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        status = mavlink.MAV_STATE_ACTIVE if self.core.armed else mavlink.MAV_STATE_STANDBY
        if self.core.armed and self.core.nav_state != self.core.user_mode:
            status = mavlink.MAV_STATE_CRITICAL  # in a failsafe
        return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, base,
                                                 (main << 16) | (sub << 24), status, 3)

    def build(self, name: str) -> Any:
        s = self.state
        q = frames.quat_internal_to_ned(s.attitude_q)
        rates = frames.flu_to_frd(s.body_rates_rad_s)
        pos = frames.internal_to_ned(s.position_m)
        vel = frames.internal_to_ned(s.velocity_m_s)
        if name == "ATTITUDE":
            roll, pitch, yaw = frames.euler_internal_to_ned(*quat_to_euler(s.attitude_q))
            return mavlink.MAVLink_attitude_message(self._t_ms(), roll, pitch, yaw, *rates)
        if name == "ATTITUDE_QUATERNION":
            return mavlink.MAVLink_attitude_quaternion_message(self._t_ms(), *q, *rates)
        if name == "LOCAL_POSITION_NED":
            return mavlink.MAVLink_local_position_ned_message(self._t_ms(), *pos, *vel)
        if name == "ODOMETRY":
            # pose in MAV_FRAME_LOCAL_NED, twist in the body (MAV_FRAME_BODY_FRD) as PX4 sends it
            vb = frames.flu_to_frd(world_to_body(s.attitude_q, s.velocity_m_s))
            nan21 = [math.nan] * 21
            return mavlink.MAVLink_odometry_message(self._t_us(), mavlink.MAV_FRAME_LOCAL_NED,
                                                    mavlink.MAV_FRAME_BODY_FRD, *pos, q, *vb, *rates, nan21, nan21,
                                                    0, mavlink.MAV_ESTIMATOR_TYPE_NAIVE, 100)
        if name == "HIGHRES_IMU":
            g = self.vehicle.gravity_m_s2
            a = self._accel_world
            f_world = (a[0], a[1], a[2] + g)  # specific force (what an accelerometer reads)
            acc = list(frames.flu_to_frd(world_to_body(s.attitude_q, f_world)))
            gyr = list(rates)
            if self.params.get("SIM_IMU_NOISE"):
                for i, sd in enumerate((0.05, 0.05, 0.05)):
                    acc[i] += self._rng.gauss(0.0, sd)
                for i in range(3):
                    gyr[i] += self._rng.gauss(0.0, 0.005)
            return mavlink.MAVLink_highres_imu_message(self._t_us(), *acc, *gyr, 0.0, 0.0, 0.0, 1013.25, 0.0,
                                                       -pos[2], 20.0, 0b111111)
        if name == "SYS_STATUS":
            sensors = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                       | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            drops = sum(lk.malformed for lk in self.links)
            return mavlink.MAVLink_sys_status_message(sensors, sensors, sensors, 100, 16800, -1, -1, 0,
                                                      min(drops, 65535), 0, 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            landed = mavlink.MAV_LANDED_STATE_ON_GROUND if self.core.land.landed else mavlink.MAV_LANDED_STATE_IN_AIR
            return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)
        if name == "ACTUATOR_OUTPUT_STATUS":
            act = output_values(self.core.motor_signal, self.core.armed, self.params)
            return mavlink.MAVLink_actuator_output_status_message(self._t_us(), len(act), act + [0.0] * (32 - len(act)))
        if name == "ESC_STATUS":
            rpm = esc_rpm(self.state.motor_signal, self.vehicle.rotors, self.core.armed)
            return ESC_STATUS(0, self._t_us(), rpm, [16.8] * 4, [0.0] * 4)
        if name == "ATTITUDE_TARGET":
            sp_rates = frames.flu_to_frd(self.core.rates_sp)
            return mavlink.MAVLink_attitude_target_message(self._t_ms(), 0, frames.quat_internal_to_ned(self.core.q_sp),
                                                           *sp_rates, self.core.thrust_sp)
        if name == "TIMESYNC":
            return mavlink.MAVLink_timesync_message(0, int(self.t * 1e9))
        raise KeyError(name)

    def _statustext(self, severity: int, text: str) -> None:
        msg = mavlink.MAVLink_statustext_message(severity, text[:50].encode())
        for link in self.links:
            link.send(msg)

    def _autopilot_version(self) -> Any:
        caps = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255  # reports 1.15.0, official
        return mavlink.MAVLink_autopilot_version_message(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                         0, 0, 0x5349544C)

    # -- incoming -------------------------------------------------------------------------------

    def handle(self, link: UdpLink, m: Any) -> None:
        mid = m.get_msgId()
        if mid == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            self._on_attitude_target(m)
        elif mid == mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET:
            self._on_actuator_control(m)
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
            self._on_command(link, m)
        elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
            if self._for_us(m):
                link.send(mavlink.MAVLink_command_ack_message(m.command, MAV_RESULT_UNSUPPORTED))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
            if self._for_us(m):
                self.param_queue[link.name] = list(range(len(self.params)))
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
            if self._for_us(m):
                self._on_param_read(link, m)
        elif mid == mavlink.MAVLINK_MSG_ID_PARAM_SET:
            if self._for_us(m):
                self._on_param_set(link, m)
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC and m.tc1 == 0:  # a request: answer with sim time
            # tc1 = 0 would make the reply look like a request: at boot (t = 0) say 1 ns
            link.send(mavlink.MAVLink_timesync_message(max(1, int(self.t * 1e9)), m.ts1))

    def _for_us(self, m: Any) -> bool:
        ok = m.target_system in (0, self.sysid) and getattr(m, "target_component", 0) in (0, self.compid)
        if not ok:
            self.ignored_other_system += 1
        return ok

    def _on_attitude_target(self, m: Any) -> None:
        if not self._for_us(m):
            return
        mask = m.type_mask
        if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            return  # no thrust: neither a setpoint nor proof of life (PX4 PR #27627)
        thrust = m.thrust
        if not math.isfinite(thrust):
            self.invalid_setpoints += 1
            return
        thrust = min(max(thrust, 0.0), 1.0)
        use_att = not (mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        use_rates = not (mask & 1) and not (mask & 2)
        yaw_ignored = bool(mask & 4)
        if use_rates and not use_att:
            r = [m.body_roll_rate, m.body_pitch_rate, math.nan if yaw_ignored else m.body_yaw_rate]
            if not all(math.isfinite(x) for x in r[:2]) or (not yaw_ignored and not math.isfinite(r[2])):
                self.invalid_setpoints += 1
                return
            rates = frames.frd_to_flu(r)
            sp = Setpoint(self.t, "rates", thrust, rates=rates)
        elif use_att:
            q = list(m.q)
            n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else 0.0
            if not 0.5 < n < 1.5:
                self.invalid_setpoints += 1
                return
            qi = frames.quat_ned_to_internal([c / n for c in q])
            yr = -m.body_yaw_rate if (not yaw_ignored and math.isfinite(m.body_yaw_rate)) else math.nan
            sp = Setpoint(self.t, "attitude", thrust, q=qi, yaw_rate=yr)
        else:
            return
        self.core.offboard_setpoint(sp)
        self.setpoints += 1
        self._note_answer(m.time_boot_ms * 1000)

    def _on_actuator_control(self, m: Any) -> None:
        if not self._for_us(m) or m.group_mlx != 0:
            return
        if not self.params.get("SIM_TORQUE_EN"):
            self.torque_refused += 1
            if self.torque_refused == 1:
                self._statustext(4, "SET_ACTUATOR_CONTROL_TARGET refused: SIM_TORQUE_EN = 0")
            return
        c = list(m.controls[:4])
        if not all(math.isfinite(x) for x in c):
            self.invalid_setpoints += 1
            return
        torque = frames.frd_to_flu([min(max(x, -1.0), 1.0) for x in c[:3]])
        self.core.offboard_setpoint(Setpoint(self.t, "torque", min(max(c[3], 0.0), 1.0), torque=torque))
        self.setpoints += 1
        self._note_answer(m.time_usec)

    def _note_answer(self, stamp_us: int) -> None:
        """Lockstep: does this setpoint answer the awaited ODOMETRY (``lockstep_await_us``)? Its stamp is that
        sample's time (ms in SET_ATTITUDE_TARGET, so up to 1 ms below the sample's us). An answer to an
        older sample (a backlog after a stall or at start-up) does not release the frame: releasing on
        any setpoint let the companion's answers trail the sim by a start-up-dependent number of
        frames, and runs were not reproducible. A stamp on some other clock counts: ahead of ours,
        more than 1 s behind it, or 0 (a client that stamps with its own uptime, or not at all, then
        gets release-on-any-setpoint, not reproducible, instead of a bounded wait on every frame)."""
        aw = self.lockstep_await_us
        if aw is None:
            return
        if stamp_us > aw - max(1000, 500_000 // round(self.cfg.frame_hz)):
            self.lockstep_answered = True
        elif stamp_us == 0 or stamp_us < aw - 1_000_000:  # unstamped, or on another clock
            self.foreign_clock_setpoints += 1
            self.lockstep_answered = True

    def _on_command(self, link: UdpLink, m: Any) -> None:
        if not self._for_us(m):
            return
        cmd = m.command
        result = MAV_RESULT_UNSUPPORTED
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[0]) or not (int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                result = MAV_RESULT_DENIED
            else:
                main = int(p[1]) if math.isfinite(p[1]) else 0
                sub = int(p[2]) if math.isfinite(p[2]) else 0
                ok, _ = self.core.set_mode(self.t, main, sub)
                result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                result = MAV_RESULT_DENIED
            else:
                ok, _ = self.core.arm(self.t, p[0] == 1.0, p[1] == FORCE_ARM_MAGIC)
                result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_NAV_LAND:
            ok, _ = self.core.set_mode(self.t, 4, 6)
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        elif cmd == mavlink.MAV_CMD_INJECT_FAILURE:
            result = self._inject_failure(p)
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, p)
        elif cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(link, p[0])
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self._autopilot_version())
            result = MAV_RESULT_ACCEPTED
        link.send(mavlink.MAVLink_command_ack_message(cmd, result))

    def _set_interval(self, link: UdpLink, p: list[float]) -> int:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return MAV_RESULT_DENIED
        mid = int(p[0])
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return MAV_RESULT_ACCEPTED  # constant rate stream, never adjusted (as PX4)
        name = ID_TO_NAME.get(mid)
        if name is None:
            return MAV_RESULT_UNSUPPORTED
        defaults = ONBOARD_RATES if link.name == "offboard" else GCS_RATES
        us = p[1]
        if us < 0:
            self.streams[link.name][name] = 0.0
        elif us == 0:
            self.streams[link.name][name] = defaults.get(name, 0.0)
        else:
            self.streams[link.name][name] = min(1e6 / us, self.cfg.physics_hz)
        self.next_due.pop((link.name, name), None)
        return MAV_RESULT_ACCEPTED

    def _request_message(self, link: UdpLink, p1: float) -> int:
        if not math.isfinite(p1):
            return MAV_RESULT_DENIED
        mid = int(p1)
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.send(self._autopilot_version())
            return MAV_RESULT_ACCEPTED
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            link.send(self._heartbeat())
            return MAV_RESULT_ACCEPTED
        name = ID_TO_NAME.get(mid)
        if name is None:
            return MAV_RESULT_UNSUPPORTED
        if not self._publishes(name):
            return MAV_RESULT_FAILED  # PX4's MAV_CMD_REQUEST_MESSAGE when the stream has nothing to send
        link.send(self.build(name))
        return MAV_RESULT_ACCEPTED

    def _inject_failure(self, p: list[float]) -> int:
        """MAV_CMD_INJECT_FAILURE as PX4: only with SYS_FAILURE_EN = 1. Motors (unit 101): OK clears,
        OFF stops, STUCK holds the current thrust, SLOW halves the effectiveness, INTERMITTENT
        switches off 50 % of each second; other types are unsupported for motors."""
        if not self.params.get("SYS_FAILURE_EN"):
            self._statustext(4, "Failure injection denied: SYS_FAILURE_EN = 0")
            return MAV_RESULT_DENIED
        if not (math.isfinite(p[0]) and math.isfinite(p[1])) or int(p[0]) != mavlink.FAILURE_UNIT_SYSTEM_MOTOR:
            return MAV_RESULT_UNSUPPORTED
        ftype = int(p[1])
        inst = int(p[2]) if math.isfinite(p[2]) else 0
        if not 0 <= inst <= 4:
            return MAV_RESULT_DENIED
        motors = [inst] if inst > 0 else [1, 2, 3, 4]
        tp = self.state.t_s  # faults act in plant time
        thrusts = self.plant.rotor_thrusts(self.state.motor_signal, tp) if hasattr(self.plant, "rotor_thrusts") \
            else self.plant.model.rotor_thrusts(self.state.motor_signal, tp)
        for mot in motors:
            now = Profile(start_s=tp)
            if ftype == mavlink.FAILURE_TYPE_OK:
                self.plant.faults.clear(mot)
            elif ftype == mavlink.FAILURE_TYPE_OFF:
                self.plant.faults.replace_rotor(RotorFault(rotor=mot, off=True, profile=now))
            elif ftype == mavlink.FAILURE_TYPE_STUCK:
                self.plant.faults.replace_rotor(RotorFault(rotor=mot, stuck_thrust_n=thrusts[mot - 1], profile=now))
            elif ftype == mavlink.FAILURE_TYPE_SLOW:
                self.plant.faults.replace_rotor(RotorFault(rotor=mot, effectiveness=0.5, profile=now))
            elif ftype == mavlink.FAILURE_TYPE_INTERMITTENT:
                prof = Profile("intermittent", start_s=tp, period_s=1.0, duty=0.5)
                self.plant.faults.replace_rotor(RotorFault(rotor=mot, off=True, profile=prof))
            else:
                return MAV_RESULT_UNSUPPORTED
            self.faults_applied.append({"t_s": round(self.t, 4), "source": "MAV_CMD_INJECT_FAILURE", "motor": mot,
                                        "type": ftype})
        self._statustext(4, f"Failure injected: motor {inst or 'all'} type {ftype}")
        return MAV_RESULT_ACCEPTED

    # -- parameters ---------------------------------------------------------------------------

    def _param_value(self, name: str) -> Any:
        v = self.params.get(name)
        ptype = self.params.type_of(name)
        wire = struct.unpack("<f", struct.pack("<i", int(v)))[0] if ptype == INT32 else v  # byte-wise INT32
        return mavlink.MAVLink_param_value_message(name.encode(), wire, ptype, len(self.params),
                                                   self.params.index(name))

    def _send_params(self) -> None:
        for link in self.links:
            q = self.param_queue[link.name]
            for _ in range(min(len(q), 25)):  # paced: a few per frame
                link.send(self._param_value(self.params.names[q.pop(0)]))

    def _on_param_read(self, link: UdpLink, m: Any) -> None:
        name = _param_name(m.param_id)
        if m.param_index >= 0:
            if m.param_index < len(self.params):
                link.send(self._param_value(self.params.names[m.param_index]))
            return
        if name in self.params.defs:
            link.send(self._param_value(name))
        else:
            self._statustext(4, f"Unknown parameter {name}")

    def _on_param_set(self, link: UdpLink, m: Any) -> None:
        name = _param_name(m.param_id)
        if name not in self.params.defs:
            self._statustext(4, f"Param set refused: unknown parameter {name}")
            return  # no value to echo for a name we do not have
        value = float(m.param_value)
        if self.params.type_of(name) == INT32:
            value = float(_decode_int32(m.param_value))
        try:
            self.params.set(name, value)
            self._apply_sim_param(name)
        except ParamError as exc:
            self._statustext(4, f"Param set refused: {exc}"[:50])
        msg = self._param_value(name)
        for lk in self.links:  # echoed to every link, also when refused (unchanged value)
            lk.send(msg)

    def _apply_sim_param(self, name: str) -> None:
        p = self.params
        if name.startswith("SIM_MOT") or name == "SIM_FAULT_T":
            for mot in (1, 2, 3, 4):
                eff, bias = p.get(f"SIM_MOT{mot}_EFF"), p.get(f"SIM_MOT{mot}_BIAS")
                self.plant.faults.clear(mot)
                if eff < 1.0 or bias != 0.0:
                    # SIM_FAULT_T is autopilot time (what telemetry shows); the plant's clock starts at the release
                    start = max(self.state.t_s, p.get("SIM_FAULT_T") - self.t_release)
                    self.plant.faults.add(RotorFault(rotor=mot, effectiveness=eff, bias_n=bias,
                                                     profile=Profile(start_s=start)))
            self.faults_applied.append({"t_s": round(self.t, 4), "source": "param", "param": name,
                                        "value": p.get(name)})
        elif name.startswith("SIM_WIND"):
            f = frames.ned_to_internal((p.get("SIM_WIND_N"), p.get("SIM_WIND_E"), p.get("SIM_WIND_D")))
            self.plant.wind = Wind(force_n=f)
            if hasattr(self.plant, "model"):
                self.plant.model.wind = self.plant.wind
        elif name == "SIM_ARM_EN":
            faults = self.plant.faults
            kwargs = dict(self._plant_kwargs, faults=faults, wind=self.plant.wind,
                          arm_motion_enabled=bool(p.get("SIM_ARM_EN")))
            if hasattr(self.plant, "close"):
                self.plant.close()
            self.plant = make_plant(self.cfg.engine, self.vehicle, **kwargs)

    # -- report ----------------------------------------------------------------------------------

    def summary(self, wall_s: float) -> dict[str, Any]:
        ev = self.core.events
        return {
            "sim_time_s": round(self.t, 6),
            "start": self.cfg.start,
            "release_t_s": self.t_release,
            "nav_state_at_release": self.nav_at_release,
            "wall_time_s": round(wall_s, 3),
            "realtime_factor": round(self.t / wall_s, 2) if wall_s > 0 else None,
            "clock": "lockstep" if self.cfg.lockstep else f"realtime x{self.cfg.speed:g}",
            "links": {lk.name: lk.stats() for lk in self.links},
            "malformed_dropped": sum(lk.malformed for lk in self.links),
            "rejected_signing": sum(lk.rejected_signing for lk in self.links),
            "setpoints": self.setpoints,
            "lockstep_timeouts": self.lockstep_timeouts,
            "lockstep_timeout_at_s": self.lockstep_timeout_at_s,
            "foreign_clock_setpoints": self.foreign_clock_setpoints,
            # where the lockstep time goes: frames that had to wait, and how long (the companion's
            # share of a frame); the rest of wall_time_s / frames is the SITL's own work
            "frames": self.frames,
            "lockstep_waits": len(self.lockstep_wait_s),
            "lockstep_wait_us_median": (round(statistics.median(self.lockstep_wait_s) * 1e6, 1)
                                        if self.lockstep_wait_s else None),
            "last_setpoint_s": self.core.offboard_t if math.isfinite(self.core.offboard_t) else None,
            "invalid_setpoints": self.invalid_setpoints,
            "ignored_other_system": self.ignored_other_system,
            "mode_changes": [dataclasses.asdict(e) for e in ev if e.kind == "mode"],
            "failsafes": [dataclasses.asdict(e) for e in ev if e.kind.startswith("failsafe")],
            "arming": [dataclasses.asdict(e) for e in ev if e.kind in ("arm", "disarm", "denied")],
            "faults_applied": self.faults_applied,
            "final": {"position_m": list(self.state.position_m), "armed": self.core.armed,
                      "nav_state": self.core.nav_state},
        }


def _param_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode(errors="replace")
    return str(raw).split("\x00", 1)[0]


def _decode_int32(wire: float) -> int:
    """INT32 in PARAM_SET: PX4 clients send it byte-wise (the int's bytes in the float); some send
    the plain float value. A whole-number float that is not a denormal is taken as the value."""
    if math.isfinite(wire) and wire == int(wire) and (wire == 0.0 or abs(wire) >= 1e-30):
        return int(wire)
    return struct.unpack("<i", struct.pack("<f", wire))[0]


def decode_mode(custom_mode: int) -> tuple[int, int]:
    return decode_custom_mode(custom_mode)


__all__ = ["Bridge", "BridgeConfig", "Callable"]
