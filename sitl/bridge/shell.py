"""``sitl run``: the simulated vehicle toward a companion, a ground station or MAVSDK, like PX4 SITL.

The shell that ties the bridge's parts (sockets through ``mavlink_io.UdpLink``, clocks, files live
here): telemetry encoding and the stream table (telemetry.py), the command server (command_server.py),
the parameter server (param_server.py), faults set over MAVLink (faults.py), the companion's setpoints
(offboard_input.py) and the lockstep clock (lockstep.py), around the pure cores (sitl/autopilot,
sitl/plant). Each frame (default 250 Hz of sim time) it reads every pending datagram on both links,
runs the autopilot core and the plant at the physics rate (1 kHz), sends the telemetry that is due,
and then either waits for the companion's answer to the frame's ODOMETRY (``lockstep``: deterministic
and faster than real time, lockstep.py) or sleeps to the wall clock (``realtime``, optionally
``speed`` x). In lockstep, sim time starts with the companion's first packet (before it, heartbeat
and state go out at 10 Hz of wall time): a run is then reproducible whatever the start-up order, and
the tlog's timestamps are that start's wall clock plus sim time, so mavlogdump and MAVExplorer show
the flight at its real pace.

MAVLink facts: docs/design/mavlink.md (the parts cite their sections). All frame conversions go
through ``companion.link.frames``.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import select
import time
from collections import deque
from pathlib import Path
from typing import Any

from companion.link.signing import load_signing_key
from companion.vehicle import VehicleModel, load_vehicle
from sitl.autopilot.core import decode_custom_mode
from sitl.bridge import offboard_input
from sitl.bridge.command_server import MAV_RESULT_UNSUPPORTED, CommandServer
from sitl.bridge.config import BridgeConfig
from sitl.bridge.faults import apply_sim_param
from sitl.bridge.lockstep import LockstepClock
from sitl.bridge.param_server import ParamServer
from sitl.bridge.personality import personality_for
from sitl.bridge.telemetry import StreamTable, TelemetryEncoder
from sitl.mavlink_io import TlogWriter, UdpLink, mavlink
from sitl.plant.jsbsim_engine import make_plant
from sitl.scenario import start_state

START_GROUND_CLEARANCE_M = 1.0  # --start reference: the ground this far below the start


class Bridge:
    def __init__(self, cfg: BridgeConfig) -> None:
        self.cfg = cfg
        self.vehicle: VehicleModel = load_vehicle(cfg.vehicle)
        self.personality = personality_for(cfg.autopilot, cfg.ardupilot_version, cfg.px4_version)
        self.params = self.personality.make_params(self.vehicle, list(cfg.params))
        self.params.drain_changes()
        self.scenario = None
        if cfg.scenario is not None:
            from sitl.scenario import load_scenario

            self.scenario = load_scenario(cfg.scenario)
            self.vehicle = self.scenario.vehicle_for(self.vehicle)
        self.sysid = int(self.params.get(self.personality.sysid_param))
        self.compid = int(self.params.get("MAV_COMP_ID")) if "MAV_COMP_ID" in self.params.defs else 1
        self.dt = 1.0 / cfg.physics_hz
        self._make_plant()
        self.core = self.personality.make_core(self.vehicle, self.params)
        if self.scenario is not None and cfg.start == "reference":
            self.state = start_state(self.plant, self.vehicle, self.scenario, "rotor")
            self.core.start_airborne(0.0, self.state, self.dt)
        else:
            self.state = self.plant.initial_state(motor_signal=(0.0,) * 4)
        self.t = 0.0
        self.pinned_steps = 0
        self.nav_at_release: str | None = None  # with --start reference: who flies at the release
        self.steps_per_frame = max(1, round(cfg.physics_hz / cfg.frame_hz))
        self._t0_unix: float | None = None  # lockstep: the wall clock at sim time 0 (the tlog's clock)
        self.tlog = TlogWriter(cfg.tlog, clock=self._tlog_clock) if cfg.tlog else None
        self._open_links()
        self.encoder = TelemetryEncoder(self.vehicle, self.params, cfg.seed, self.personality)
        self.streams = StreamTable(cfg.physics_hz, self.personality,
                                   self.personality.interval_cap_hz(self.params, cfg.physics_hz))
        self.commands = CommandServer(self, self.streams, self.encoder, self._statustext)
        self.param_server = ParamServer(self.params, self.links, self._statustext, self._on_param_change,
                                        bytewise=self.personality.bytewise_params)
        self.lockstep = LockstepClock(cfg.lockstep_lag, cfg.lockstep_timeout_s, cfg.frame_hz)
        self.offboard_queue: deque[Any] = deque()
        self.setpoints = self.frames = 0
        self.invalid_setpoints = self.ignored_other_system = self.torque_refused = 0
        self.faults_applied: list[dict[str, Any]] = []
        self._accel_world = (0.0, 0.0, 0.0)
        self.stop_requested = False
        self.hb_next = 0.0

    def _make_plant(self) -> None:
        """The plant, and where it starts: on the ground, or (--start reference) held on the scenario's
        reference until ``hold_s`` of autopilot time, the plant's time 0."""
        cfg = self.cfg
        faults = self.scenario.faults("rotor") if self.scenario is not None else None
        wind = self.scenario.wind if self.scenario is not None else None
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

    def _open_links(self) -> None:
        cfg, h = self.cfg, self.cfg.host
        key = load_signing_key(cfg.signing_key) if cfg.signing_key else None
        self.offboard = UdpLink("offboard", (h, cfg.offboard_port), (h, cfg.offboard_remote_port), self.sysid,
                                self.compid, key, self.tlog)
        self.gcs = UdpLink("gcs", (h, cfg.gcs_port), (h, cfg.gcs_remote_port), self.sysid, self.compid, key,
                           self.tlog)
        self.links = (self.offboard, self.gcs)

    def _tlog_clock(self) -> float:
        """Unix time [s] for a tlog record: in lockstep the start's wall clock plus sim time."""
        if self._t0_unix is None:
            return time.time()
        return self._t0_unix + self.t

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
                if self.cfg.lockstep and self._t0_unix is None:
                    self._t0_unix = time.time()
                got = self.setpoints
                self.frame()
                if self.cfg.lockstep:
                    streaming = functools.partial(self._setpoints_since, got)
                    self.lockstep.sync(self.t, streaming, self._consume, self._select)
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

    def _setpoints_since(self, count: int) -> bool:
        return self.setpoints > count

    def _announce(self) -> None:
        for link in self.links:
            link.send(self.encoder.heartbeat(self.core))
            for name, hz in self.streams.rates[link.name].items():
                if hz > 0 and self.encoder.publishes(name):
                    link.send(self.build(name))
        self.param_server.send_queued()

    def _select(self, timeout: float) -> None:
        r, _, _ = select.select([lk.sock for lk in self.links], [], [], max(0.0, timeout))
        if r:
            self.poll()

    def _consume(self, until_us: int | None) -> None:
        """Handle queued offboard-link messages in arrival order; with ``until_us``, stop right after
        the setpoint that answers that sample."""
        q = self.offboard_queue
        while q:
            self.handle(self.offboard, q.popleft())
            if until_us is not None and self.lockstep.answered:
                return

    def poll(self) -> None:
        for link in self.links:
            if link is self.offboard and self.cfg.lockstep:
                link.poll(self.offboard_queue.append)  # taken in at the frame's sync point (lockstep.py)
            else:
                link.poll(functools.partial(self.handle, link))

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
                    self.core.release_from_stand()  # what wound up while the plant could not move
                continue
            v0 = self.state.velocity_m_s
            self.state = self.plant.step_rotor(self.state, u, self.dt)
            v1 = self.state.velocity_m_s
            self._accel_world = (
                (v1[0] - v0[0]) / self.dt, (v1[1] - v0[1]) / self.dt, (v1[2] - v0[2]) / self.dt)
            self.t = self.t_release + self.state.t_s
        for sev, text in self.core.outbox:
            self._statustext(sev, text)
        self.core.outbox.clear()
        self._send_due()
        self.param_server.send_queued()

    def _send_due(self) -> None:
        t = self.t
        if t >= self.hb_next:
            for link in self.links:
                link.send(self.encoder.heartbeat(self.core))
            self.hb_next = t + 1.0
        for link in self.links:
            for name in self.streams.due(link.name, t, self.encoder.publishes):
                link.send(self.build(name))
                if name == self.personality.sync_stream and link is self.offboard:
                    self.lockstep.sent_odometry(int(t * 1e6))

    def build(self, name: str) -> Any:
        """One stream's message now (telemetry.py)."""
        return self.encoder.build(name, self.t, self.state, self.core, self._accel_world,
                                  sum(lk.malformed for lk in self.links))

    def _statustext(self, severity: int, text: str) -> None:
        msg = mavlink.MAVLink_statustext_message(severity, text[:50].encode())
        for link in self.links:
            link.send(msg)

    # -- incoming -------------------------------------------------------------------------------

    def handle(self, link: UdpLink, m: Any) -> None:
        mid = m.get_msgId()
        if mid in (mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET, mavlink.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET):
            if self._for_us(m):
                self._on_setpoint(m)
        elif (mid == mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL and self.personality.name == "px4"
              and m.target in (0, self.sysid)):
            self.core.manual_control(self.t)  # sticks over MAVLink: PX4's manual control (COM_RC_IN_MODE 1)
        elif mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT and self.personality.name == "ardupilot":
            if m.get_srcSystem() == int(self.params.get("SYSID_MYGCS")):
                self.core.gcs_seen(self.t)  # what ArduPilot's GCS failsafe watches
        elif mid == mavlink.MAVLINK_MSG_ID_TIMESYNC:
            if m.tc1 == 0:  # a request: answer with sim time
                # tc1 = 0 would make the reply look like a request: at boot (t = 0) say 1 ns
                link.send(mavlink.MAVLink_timesync_message(max(1, int(self.t * 1e9)), m.ts1))
        elif mid in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT,
                     mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
                     mavlink.MAVLINK_MSG_ID_PARAM_SET) and self._for_us(m):
            if mid == mavlink.MAVLINK_MSG_ID_COMMAND_LONG:
                self.commands.on_command_long(link, m)
            elif mid == mavlink.MAVLINK_MSG_ID_COMMAND_INT:
                link.send(mavlink.MAVLink_command_ack_message(m.command, MAV_RESULT_UNSUPPORTED))
            elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST:
                self.param_server.on_request_list(link)
            elif mid == mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ:
                self.param_server.on_read(link, m)
            else:
                self.param_server.on_set(m)

    def _for_us(self, m: Any) -> bool:
        ok = m.target_system in (0, self.sysid) and getattr(m, "target_component", 0) in (0, self.compid)
        if not ok:
            self.ignored_other_system += 1
        return ok

    def _on_setpoint(self, m: Any) -> None:
        """A companion setpoint (offboard_input.py) into the core; its stamp may answer the lockstep."""
        if m.get_msgId() == mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET:
            read = (offboard_input.ardupilot_attitude_target if self.personality.name == "ardupilot"
                    else offboard_input.attitude_target)
            sp, stamp_us = read(m, self.t), m.time_boot_ms * 1000
        else:
            if not self.personality.accepts_torque:
                return  # ArduPilot ignores SET_ACTUATOR_CONTROL_TARGET
            if m.group_mlx == 0 and not self.params.get("SIM_TORQUE_EN"):
                self.torque_refused += 1
                if self.torque_refused == 1:
                    self._statustext(4, "SET_ACTUATOR_CONTROL_TARGET refused: SIM_TORQUE_EN = 0")
                return
            sp, stamp_us = offboard_input.actuator_control(m, self.t), m.time_usec
        if sp == offboard_input.INVALID:
            self.invalid_setpoints += 1
        if sp == offboard_input.REJECTED:
            self.invalid_setpoints += 1
            self.core.reject_setpoint(self.t)
        if isinstance(sp, str):
            return
        self.core.offboard_setpoint(sp)
        self.setpoints += 1
        self.lockstep.note_answer(stamp_us)

    def _on_param_change(self, name: str) -> None:
        apply_sim_param(self, name, self._remade_plant)

    def _remade_plant(self, arm_motion_enabled: bool) -> Any:
        """SIM_ARM_EN: the plant again with the same faults and wind, the arm moving or not."""
        kwargs: dict[str, Any] = dict(self._plant_kwargs, faults=self.plant.faults, wind=self.plant.wind,
                                      arm_motion_enabled=arm_motion_enabled)
        if hasattr(self.plant, "close"):
            self.plant.close()
        return make_plant(self.cfg.engine, self.vehicle, **kwargs)

    # -- report ----------------------------------------------------------------------------------

    def summary(self, wall_s: float) -> dict[str, Any]:
        ev = self.core.events
        return {
            "sim_time_s": round(self.t, 6),
            "autopilot": self.personality.name,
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
            "frames": self.frames,
            **self.lockstep.summary(),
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


def decode_mode(custom_mode: int) -> tuple[int, int]:
    return decode_custom_mode(custom_mode)
