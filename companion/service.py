"""``companion run``: the shell on the companion computer that ties the parts (sockets, wall clock,
files live here and only here).

telemetry (ODOMETRY, requested at the control rate) -> the flight state machine (companion/flight.py:
events in, actions out) -> the control step (companion/control_step.py) -> setpoint
(SET_ATTITUDE_TARGET type_mask 128, or SET_ACTUATOR_CONTROL_TARGET on the torque path). The control
step runs on each ODOMETRY, so in a lockstep SITL every frame gets exactly one answer; time inside
the controller is the autopilot's. The other parts: the command and parameter clients with their
retries (companion/link/commands.py, param_client.py), the stream manager (requests, rates,
staleness: companion/link/stream_manager.py), what is read from the autopilot at start
(companion/autopilot_setup.py) and the estimator's inputs (companion/estimator_feed.py).

Profiles: PX4 (OFFBOARD via DO_SET_MODE main mode 6; thrust normalized by the vehicle model, no
hover compensation) and ArduPilot Copter (GUIDED_NOGPS = 20; refuses to fly unless GUID_OPTIONS
bit 3 makes the thrust field a thrust; all three rates sent; ArduPilot's angle boost pre-divided
out of the thrust; LAND = 9 at the end). The ArduPilot profile is tested against a scripted peer
only (no ArduPilot SITL on this machine).

Watchdog: telemetry older than ``stale_s`` (wall time, default 100 ms) stops the setpoint stream (so
the autopilot's offboard-loss failsafe fires); a stale setpoint is never resent. What happens next
(resume, hold, hand back) is the state machine's.
"""

from __future__ import annotations

import json
import math
import os
import resource
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from companion import flight as fl
from companion.autopilot_setup import AutopilotSetup
from companion.control.advice import warnings_for
from companion.control.derive import for_vehicle
from companion.control.gains import load_gains
from companion.control.rates import RatesCascade
from companion.control_step import ControlStep
from companion.estimation.factory import make_estimator
from companion.estimator_feed import EstimatorFeed
from companion.link.autopilot import PX4_MAIN_OFFBOARD, AutopilotLink, decode_odometry, decode_raw_imu
from companion.link.frames import quat_ned_to_internal
from companion.link.motor_outputs import MotorOutputReader
from companion.link.pose import PoseAssembler
from companion.link.stream_manager import StreamManager
from companion.link.streams import LinkDelay, TimeSync, bounded_dt
from companion.mission import Mission
from companion.run_config import ServiceConfig, ServiceResult
from companion.tracking import TrackingStats
from companion.vehicle import VehicleModel

ARDUPILOT_GUIDED_NOGPS = 20
MAX_STEP_S = 0.05  # the longest control step integrated at once [s] (a 250 Hz loop that lost 12 samples)
TORQUE_MIN_RATE_HZ = 250.0  # the torque output's control loop needs at least this rate
ESTIMATOR_INPUTS = ("ESC_STATUS", "ACTUATOR_OUTPUT_STATUS", "SERVO_OUTPUT_RAW", "HIGHRES_IMU", "RAW_IMU")
HOUSEKEEPING_S = 0.005  # wall: how often the loop's clock-driven checks run (watchdog, resends, bounds)


class CompanionService:
    def __init__(self, cfg: ServiceConfig, vehicle: VehicleModel, gains_path: Path, mission: Mission) -> None:
        self.cfg, self.vehicle, self.mission = cfg, vehicle, mission
        # the gain file as written, and its airframe-dependent gains derived for this vehicle (derive.py)
        self.gains_file = load_gains(gains_path)
        gains = for_vehicle(self.gains_file, vehicle)
        self.gain_warnings = warnings_for(self.gains_file, vehicle, path=cfg.output)
        self.controller_name = gains.name
        self.events: list[dict[str, Any]] = []
        self.estimator = make_estimator(cfg.estimator, vehicle)
        self.outputs = MotorOutputReader(vehicle.rotors, cfg.motor_outputs)
        self.control = ControlStep(gains, vehicle, cfg.output, self.estimator)
        self.setup = AutopilotSetup(cfg.profile, self.gains_file, vehicle, self.control.cascade, self.outputs,
                                    cfg.motor_outputs, lambda text: self.log(self.machine.t_last, text))
        self.streams = StreamManager(cfg.control_hz, vehicle.rotors.max_rpm is not None, cfg.prestream_s,
                                     lambda text: self.log(self.machine.t_last, text))
        self.feed = EstimatorFeed(self.estimator, self.outputs, lambda t, text: self.log(
            self.machine.t_last if t is None else t, text))
        # collective thrust [0..1] that holds the vehicle's weight (PX4: no hover compensation)
        hover_norm = vehicle.total_mass_kg * vehicle.gravity_m_s2 / (
            len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n)
        self.machine = fl.FlightMachine(mission, cfg.arm, cfg.prestream_s, cfg.resume_s, hover_norm)
        self.timesync = TimeSync()
        self.pose = PoseAssembler()  # ArduPilot's pose (LOCAL_POSITION_NED + ATTITUDE_QUATERNION)
        self.link_delay = LinkDelay()
        self.tracking = TrackingStats()
        self.telemetry = 0
        self._t_sample: float | None = None  # autopilot time of the last ODOMETRY taken (for dt)
        self._stop_reason: str | None = None  # SIGTERM / SIGINT asked the run to end

    @property
    def phase(self) -> str:
        return self.machine.phase

    @property
    def cascade(self) -> RatesCascade:
        return self.control.cascade

    def log(self, t: float | None, text: str) -> None:
        self.events.append({"t_s": None if t is None else round(t, 4), "event": text})
        print(f"companion: [{'' if t is None else f'{t:8.3f} s'}] {text}", file=sys.stderr, flush=True)

    def request_stop(self, reason: str) -> None:
        """SIGTERM or Ctrl-C (the shell's signal handler calls this): the state machine decides
        (flight.py ``on_stop``); the summary is written either way."""
        self._stop_reason = reason

    def run(self) -> ServiceResult:
        cfg = self.cfg
        if cfg.output == "torque" and cfg.control_hz < TORQUE_MIN_RATE_HZ:
            # the torque path closes the attitude loop here, through 30 ms motors: measured in
            # lockstep on the helix, 250 Hz flies 11/8/16 mm, 200 Hz 98/74/407, 100 Hz falls
            self.log(None, f"--output torque needs --rate {TORQUE_MIN_RATE_HZ:g} Hz or more (got "
                           f"{cfg.control_hz:g}): the companion closes the attitude loop on that path")
            return ServiceResult(2, {"exit_code": 2, "events": self.events})
        link = AutopilotLink(cfg.connect, cfg.sysid, baud=cfg.baud, signing_key=cfg.signing_key, tlog=cfg.tlog)
        if cfg.output == "torque":
            self.log(None, "torque output: SET_ACTUATOR_CONTROL_TARGET group 0. PX4 >= 1.14 removed this input "
                           "(actuator_controls); the bundled SITL takes it with SIM_TORQUE_EN = 1")
            for text in self.gain_warnings:  # (on the rates path the rule is checked on the autopilot's loop)
                self.log(None, text)
        code = 1
        try:
            code = self._loop(link, time.monotonic())
        finally:
            link.close()
        summary = self.summary(link)
        summary["exit_code"] = code
        if cfg.summary_json:
            # atomically: a temporary file beside it, then a rename (a kill leaves the old or the new)
            out = Path(cfg.summary_json)
            tmp = out.with_name(out.name + ".tmp")
            tmp.write_text(json.dumps(summary, indent=2))
            os.replace(tmp, out)
        return ServiceResult(code, summary)

    def _loop(self, link: AutopilotLink, wall0: float) -> int:
        next_hb = next_housekeeping = 0.0
        hb_sample_t = -math.inf  # the autopilot's time at our last HEARTBEAT
        while True:
            now = time.monotonic()
            # the wall-clock work at most every HOUSEKEEPING_S (its bounds are 100 ms and more): on every
            # message it cost the lockstep about a tenth of its pace
            if now >= next_housekeeping:
                next_housekeeping = now + HOUSEKEEPING_S
                if now - wall0 > self.cfg.timeout_s:
                    self.log(self.machine.t_last, f"timeout after {self.cfg.timeout_s:g} s: stopping")
                    return 1
                link.commands.poll(now)  # resends what was not acknowledged in time (commands.py)
                link.params.poll(now)  # and the parameter reads not answered (param_client.py)
                if self.streams.refused is not None:
                    return 1
                code = self._apply(link, self._wall_events(now))
                if code is not None:
                    return code
                # 1 Hz on the wall clock and on the autopilot's: a lockstep SITL running 8x real time
                # would otherwise see one HEARTBEAT every 8 s of its time (ArduPilot's GCS failsafe
                # watches this one: firmware_params/ardupilot/companion_guided.parm)
                t_ap = self.machine.t_last
                if now >= next_hb or (t_ap is not None and t_ap - hb_sample_t >= 1.0):
                    link.heartbeat()
                    link.conn.mav.timesync_send(0, self.timesync.request(time.monotonic_ns()))
                    next_hb = now + 1.0
                    hb_sample_t = t_ap if t_ap is not None else hb_sample_t
            m = link.recv(HOUSEKEEPING_S)
            if m is not None:
                code = self._on_message(link, m, now)
                if code is not None:
                    return code

    def _wall_events(self, now: float) -> list[Any]:
        """The events the wall clock makes: a stop request, the watchdog, the machine's bounds."""
        acts: list[Any] = []
        if self._stop_reason is not None:
            acts += self.machine.on_stop(self._stop_reason, now)
        if self.streams.stale(now, self.cfg.stale_s):
            acts += self.machine.on_link_lost(now, self.cfg.stale_s)
        return acts + self.machine.on_tick(now)

    def _on_message(self, link: AutopilotLink, m: Any, now: float) -> int | None:
        """One message from the link: the exit code when it ends the run, else None."""
        typ = m.get_type()
        self.streams.count(typ)
        if typ == "ODOMETRY":
            return self._on_odometry(link, m)
        if typ in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION") and link.profile == "ardupilot":
            return self._on_ardupilot_pose(link, typ, m)
        if typ == "ATTITUDE_TARGET" and link.profile == "ardupilot":
            # the attitude target ArduPilot holds the rates sent to (control/autopilot_target.py)
            q = quat_ned_to_internal(m.q)
            if all(math.isfinite(x) for x in q) and abs(sum(x * x for x in q) - 1.0) < 1e-2:
                p = self.setup.angle_p
                self.control.autopilot_angle_p = (p[0], p[1], p[2])
                self.control.note_autopilot_target(m.time_boot_ms * 1e-3, q)
            return None
        if typ == "COMMAND_ACK":
            # matched by command id (a lost ACK no longer shifts every later one onto the wrong request)
            link.commands.on_ack(m.command, m.result, time.monotonic(), getattr(m, "progress", None))
        elif typ == "HEARTBEAT" and m.get_srcComponent() == 1:
            return self._on_heartbeat(link, m, now)
        elif typ == "STATUSTEXT":
            self.log(self.machine.t_last, f"autopilot: {m.text}")
        elif typ == "AUTOPILOT_VERSION" and self.setup.version is None:
            self.log(self.machine.t_last, self.setup.on_autopilot_version(link.profile, m.flight_sw_version))
            self.streams.autopilot_version = self.setup.version
        elif typ == "PARAM_VALUE":
            link.params.on_value(m.param_id, m.param_value, m.param_type)
            return self.setup.on_param_value(link, m.param_id, m.param_value, m.param_type)
        elif typ == "TIMESYNC":
            answer = self.timesync.on_message(m.tc1, m.ts1, time.monotonic_ns())
            if answer is not None:  # the autopilot asks: answer with our clock
                link.conn.mav.timesync_send(time.monotonic_ns(), answer)
        elif typ == "EXTENDED_SYS_STATE":
            self.machine.on_landed_state(m.landed_state)
        elif typ == "ESC_TELEMETRY_1_TO_4" and self.machine.t_last is not None:
            # ArduPilot's has no time stamp: it is of the latest pose sample (sent in the same loop)
            self.outputs.on_esc_status(0, int(self.machine.t_last * 1e6), m.rpm)
        elif typ in ESTIMATOR_INPUTS and self.streams.take(typ, m.time_usec):
            # (reordered or duplicated samples never reach the estimator)
            if typ == "ESC_STATUS":
                self.outputs.on_esc_status(m.index, m.time_usec, m.rpm)
            elif typ == "ACTUATOR_OUTPUT_STATUS":
                self.feed.on_outputs(link, m.actuator, m.time_usec)
            elif typ == "SERVO_OUTPUT_RAW":
                if m.port == 0:  # servos 1-16 (port 1 would be 17-32)
                    self.feed.on_outputs(link, [getattr(m, f"servo{i}_raw", 0) for i in range(1, 17)], m.time_usec)
            else:
                self.feed.on_imu(link, decode_raw_imu(m) if typ == "RAW_IMU" else m)
        return None

    def _on_heartbeat(self, link: AutopilotLink, m: Any, now: float) -> int | None:
        """The autopilot's HEARTBEAT: its profile (once), then mode and arming state each time."""
        if link.profile is None:
            code = self.setup.detect_profile(link, m, now)
            if code is not None:
                return code
        if not self.streams.requested and link.profile is not None:
            self.streams.request(link, link.profile)  # the profile's streams (stream_manager.py)
        # the offboard mode, in the profile's terms: PX4 main mode 6, ArduPilot GUIDED_NOGPS 20
        if link.profile == "px4":
            main = (m.custom_mode >> 16) & 0xFF
            offboard, label = main == PX4_MAIN_OFFBOARD, f"PX4 main mode {main}"
        else:
            offboard, label = m.custom_mode == ARDUPILOT_GUIDED_NOGPS, f"ArduPilot mode {m.custom_mode}"
        return self._apply(link, self.machine.on_heartbeat(offboard, bool(m.base_mode & 128), label))

    def _on_odometry(self, link: AutopilotLink, m: Any) -> int | None:
        """A new ODOMETRY sample (PX4's pose)."""
        t_recv = time.monotonic()
        st = decode_odometry(m)
        if st is None:
            return None  # malformed telemetry never produces a setpoint
        if not self.streams.take("ODOMETRY", m.time_usec):
            return None  # not newer than the last: not a new measurement (counted)
        return self._on_pose(link, st, t_recv)

    def _on_ardupilot_pose(self, link: AutopilotLink, typ: str, m: Any) -> int | None:
        """LOCAL_POSITION_NED or ATTITUDE_QUATERNION (ArduPilot's pose, paired by time: pose.py)."""
        t_recv = time.monotonic()
        if not self.streams.take(typ, m.time_boot_ms * 1000):
            return None
        if typ == "LOCAL_POSITION_NED":
            st = self.pose.on_local_position(m.time_boot_ms, (m.x, m.y, m.z), (m.vx, m.vy, m.vz))
        else:
            st = self.pose.on_attitude_quaternion(m.time_boot_ms, (m.q1, m.q2, m.q3, m.q4),
                                                  (m.rollspeed, m.pitchspeed, m.yawspeed))
        return None if st is None else self._on_pose(link, st, t_recv)

    def _on_pose(self, link: AutopilotLink, st: Any, t_recv: float) -> int | None:
        """A new pose sample: the state machine's step, and the setpoint it asks for."""
        self.streams.fresh(t_recv)
        self.streams.on_sample_time(st.t_s)
        self.telemetry += 1
        self.link_delay.note(st.t_s, t_recv, self.timesync.offset_s)
        # from the sample times, bounded: a gap (lost samples) is not integrated over as one step
        dt = bounded_dt(st.t_s, self._t_sample, 1.0 / self.cfg.control_hz, MAX_STEP_S)
        self._t_sample = st.t_s
        return self._apply(link, self.machine.on_sample(st.t_s, st.position_m), (st, dt, t_recv))

    def _apply(self, link: AutopilotLink, actions: list[Any], sample: tuple[Any, float, float] | None = None
               ) -> int | None:
        """Carry out the state machine's actions in order: the exit code of an Exit, else None."""
        for a in actions:
            if isinstance(a, fl.Setpoint):
                assert sample is not None, "a setpoint is only asked for on a sample"
                self._setpoint(link, a, *sample)
            elif isinstance(a, fl.Log):
                self.log(a.t_s, a.text)
            elif isinstance(a, fl.Exit):
                return a.code
            elif isinstance(a, fl.ResetControl):
                self.control.reset()
            elif isinstance(a, fl.ResetEstimator):
                (self.estimator.restart if a.restart else self.estimator.reset)()
            elif isinstance(a, fl.RequestOffboard):
                if link.profile != "ardupilot":
                    link.set_mode_offboard()
                elif self.setup.guid_options_ok:
                    link.set_mode_apm(ARDUPILOT_GUIDED_NOGPS)
            elif isinstance(a, fl.Arm):
                link.arm()
            elif isinstance(a, fl.HandBack):
                self.log(self.machine.t_last, self._hand_back(link, a.end))
            elif isinstance(a, fl.CheckStreams) and sample is not None:
                verdict = self._check_streams(link, sample[0].t_s)
                code = self._apply(link, self.machine.on_streams_checked(verdict), sample)
                if code is not None:
                    return code
        return None

    def _setpoint(self, link: AutopilotLink, sp: fl.Setpoint, st: Any, dt: float, t_recv: float) -> None:
        t = st.t_s
        if sp.ref is None:
            link.send_rates(t, (0.0, 0.0, 0.0), sp.thrust_norm)
        elif not self.control.closed_loop(link, t, st, sp.ref, dt):
            return
        self.tracking.sent(t_recv)
        if sp.tracking and sp.ref is not None:
            self.tracking.add(sp.ref.position_m, st.position_m)

    def _check_streams(self, link: AutopilotLink, t: float) -> bool | None:
        """The stream check, once the stream manager's window is full (None before); then what the
        parameters read so far decide (motor outputs, the rates stage's c1)."""
        if not self.streams.window_ready(t):
            return None
        ok = self.streams.check(t)
        if ok:
            self.setup.before_offboard(link, self.cfg.output)
        return ok

    def _hand_back(self, link: AutopilotLink, end: str) -> str:
        """Ask for the mission's end mode (resent by the command client until its ACK, and again by the
        state machine until the HEARTBEAT shows it); returns what to log."""
        if link.profile == "ardupilot":
            link.set_mode_apm(9 if end == "land" else 5)  # LAND / LOITER
            return "mission done: handing over (ArduPilot LAND/LOITER)"
        if end == "land":
            link.set_mode_px4(4, 6)
            return "mission done: landing (AUTO.LAND)"
        link.set_mode_px4(4, 3)
        return "mission done: handing back (Hold)"

    def summary(self, link: AutopilotLink) -> dict[str, Any]:
        tr = self.tracking
        lat, n = sorted(tr.latency_ms), tr.n
        return {
            "controller": self.controller_name,
            "output": self.cfg.output,
            "profile": link.profile,
            "autopilot_version": None if self.setup.version is None else ".".join(str(x) for x in self.setup.version),
            "mission": self.mission.name,
            "phase": self.machine.phase,
            "rmse_m": [math.sqrt(s / n) if n else None for s in tr.sq],
            "mae_m": tr.mx if n else [None, None, None],
            "tracking_samples": n,
            "setpoints_sent": link.sent,
            "telemetry_received": self.telemetry,
            "rho_hat": [round(x, 4) for x in self.estimator.rho_hat],
            "rho_hat_thrust_channel": self.control.cascade.rho_hat[0],
            "alarms": [{"rotor": r, "t_s": round(t, 3), "rho_hat": round(v, 3)} for r, t, v in self.estimator.alarms],
            "latency_ms": {"median": statistics.median(lat) if lat else None,
                           "p99": lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None},
            "helix_start_s": getattr(self.machine.plan, "t_helix", None),
            "watchdog_stops": self.machine.watchdog_stops,
            "stream_rates_hz": self.streams.rates_hz,
            "motor_outputs": self.outputs.summary(),
            "commands": link.commands.summary(),
            "params": link.params.summary(),
            "samples": self.streams.summary(),
            "odometry_delay": self.link_delay.summary(),
            "pose_pairing": {"invalid": self.pose.invalid, "unpaired": self.pose.unpaired},
            "first_setpoint_unix_s": tr.first_setpoint_unix_s,
            "timesync": self.timesync.summary(),
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "events": self.events,
        }
