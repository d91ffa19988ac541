"""``companion run``: the loop on the companion computer (a shell: sockets, wall clock, files).

telemetry (ODOMETRY, requested at the control rate) -> controller (rates cascade) -> setpoint
(SET_ATTITUDE_TARGET type_mask 128). The control step runs on each ODOMETRY, so in a lockstep
SITL every frame gets exactly one answer; time inside the controller is the autopilot's.

Profiles: PX4 (OFFBOARD via DO_SET_MODE main mode 6; thrust normalized by the vehicle model, no
hover compensation) and ArduPilot Copter (GUIDED_NOGPS = 20; refuses to fly unless GUID_OPTIONS
bit 3 makes the thrust field a thrust; all three rates sent; ArduPilot's angle boost pre-divided
out of the thrust; LAND = 9 at the end). The ArduPilot profile is tested against a scripted peer
only (no ArduPilot SITL on this machine).

Offboard state machine (MAVLINK_REFERENCE 10.3):
  wait_telemetry -> prestream (>= 1 s of setpoints at zero thrust) -> offboard (DO_SET_MODE,
  confirmed by HEARTBEAT custom_mode, retried) -> arm (only with --arm; refused otherwise) ->
  takeoff -> hover -> helix -> hover_end -> land (AUTO.LAND) or hand back (Hold) -> done.
A mode change by anyone else is a hand-back: commanding stops at once, the controller's
integrators and estimates are reset, the event is logged. Watchdog: telemetry older than
``stale_s`` (wall time, default 100 ms) stops the setpoint stream (so the autopilot's
offboard-loss failsafe fires); a stale setpoint is never resent. Resuming goes through the state
machine: when fresh telemetry comes back within ``resume_s`` the service prestreams again (a
position hold at the point where telemetry came back, never zero thrust to an armed vehicle: PX4
returns to OFFBOARD by itself once setpoints flow, if OFFBOARD is still the user's mode), confirms
OFFBOARD (requesting it if needed), holds there for the mission's final hover and then lands or
hands back; the mission itself is not resumed. A vehicle found disarmed is not re-armed. Started
against an armed, airborne vehicle (a pilot took off), the service prestreams the same hold and
then flies the mission from where the vehicle is (no take-off segment, no --arm needed).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import resource
import statistics
import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.control.common import measure
from companion.control.derive import RateLoop, for_vehicle, rate_loop_crossover_rad_s, warnings_for
from companion.control.factory import make_controller
from companion.control.gains import load_gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.estimation.rotor_fault import make_estimator
from companion.link.autopilot import PX4_MAIN_OFFBOARD, AutopilotLink, decode_odometry
from companion.link.commands import CommandWork
from companion.link.dialect import ESC_STATUS_ID
from companion.link.motor_outputs import MotorOutputReader, motor_output_param_names
from companion.link.streams import LinkDelay, SampleStream, bounded_dt
from companion.mission import Mission, MissionPlan
from companion.trajectory import Reference
from companion.vehicle import VehicleModel

ODOMETRY_ID = 331
ARDUPILOT_GUIDED_NOGPS = 20
HIGHRES_IMU_ID = 105
ACTUATOR_OUTPUT_STATUS_ID = 375
MAV_SEVERITY_WARNING = 4
MAV_LANDED_STATES_AIRBORNE = (2, 3, 4)  # IN_AIR, TAKEOFF, LANDING
RATE_AXES = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
MAX_STEP_S = 0.05  # the longest control step integrated at once [s] (a 250 Hz loop that lost 12 samples)
SHUTDOWN_WAIT_S = 5.0  # wall: how long a stop request waits for the autopilot to show the landing mode
TORQUE_MIN_RATE_HZ = 250.0  # the torque output's control loop needs at least this rate
# PX4 onboard-mode default streams the loop does not read (pose and rates come from ODOMETRY)
UNUSED_STREAMS = (("ATTITUDE", 30), ("ATTITUDE_QUATERNION", 31), ("LOCAL_POSITION_NED", 32))


class HoldPlan:
    """Hold a point [m, internal frame] from t0 for duration_s, then done: the plan after a
    watchdog resume (the interrupted mission is not resumed)."""

    def __init__(self, point: tuple[float, float, float], t0: float, duration_s: float, yaw: float = 0.0) -> None:
        self.point, self.t_end, self.yaw = point, t0 + duration_s, yaw

    def phase(self, t: float) -> str:
        return "hover_end" if t < self.t_end else "done"

    def reference(self, t: float) -> Reference:
        return Reference(self.point, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)


@dataclass
class ServiceConfig:
    connect: str = "udpin:0.0.0.0:14540"
    sysid: int = 1
    control_hz: float = 250.0
    arm: bool = False
    stale_s: float = 0.1
    profile: str = "auto"  # "auto" (from the autopilot's HEARTBEAT), "px4" or "ardupilot"
    resume_s: float = 10.0  # after a watchdog stop, wait this long (wall) for telemetry; 0: exit at once
    prestream_s: float = 1.0
    timeout_s: float = 120.0  # wall-time bound on the whole run
    summary_json: Path | None = None
    signing_key: Path | None = None
    tlog: Path | None = None
    output: str = "rates"  # "rates" (SET_ATTITUDE_TARGET) or "torque" (SET_ACTUATOR_CONTROL_TARGET)
    baud: int = 921600
    # the per-rotor estimator: "box_ls_track" (CONTROL_SPEC 2.7 with the common mode tracked, the default
    # since issue #10's campaigns), "box_ls" (2.7 as written) or "rls" (companion/estimation)
    estimator: str = "box_ls_track"
    # how ACTUATOR_OUTPUT_STATUS is read: "auto" (from PWM_MAIN_FUNCn/MINn/MAXn/TIMn), "pwm", "dshot" or
    # "normalized" (0..1, the SITL with SIM_ACT_NORM = 1); companion/link/motor_outputs.py
    motor_outputs: str = "auto"


@dataclass
class ServiceResult:
    exit_code: int
    summary: dict[str, Any] = field(default_factory=dict)


class CompanionService:
    def __init__(self, cfg: ServiceConfig, vehicle: VehicleModel, gains_path: Path, mission: Mission) -> None:
        self.cfg = cfg
        self.vehicle = vehicle
        # the gain file as written, and its airframe-dependent gains derived for this vehicle (derive.py)
        self.gains_file = load_gains(gains_path)
        gains = for_vehicle(self.gains_file, vehicle)
        self.gain_warnings = warnings_for(self.gains_file, vehicle, path=cfg.output)
        self.rate_params: dict[str, float] = {}  # the autopilot's MC_*RATE_P / _K, for the rates stage's c1
        ctrl = make_controller(gains, vehicle)
        self.controller_name = gains.name
        self.cascade = RatesCascade(ctrl, vehicle, rates_stage_for(gains, vehicle))
        self.estimator = make_estimator(cfg.estimator, vehicle)
        self.outputs = MotorOutputReader(vehicle.rotors, cfg.motor_outputs)
        self.torque_ctrl = make_controller(gains, vehicle) if cfg.output == "torque" else None
        if self.torque_ctrl is not None and hasattr(self.torque_ctrl, "set_actuator_model"):
            self.torque_ctrl.set_actuator_model(vehicle.rotors.motor_time_constant_s)
        from companion.control.allocation import normalized_torque_scale_nm

        self.torque_scale = normalized_torque_scale_nm(vehicle)
        self.max_total_thrust_n = len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n
        # the per-rotor estimate scales the FTC's collective thrust (PID: the baseline, without it)
        self.use_estimate = gains.kind != "pid"
        self.motor_signals: list[float] | None = None
        self.motor_signals_us: int | None = None  # ACTUATOR_OUTPUT_STATUS time_usec
        self._pending_imu: Any = None  # a HIGHRES_IMU waiting for the motor outputs of its instant
        self.next_rho_pub = 0.0
        self.first_setpoint_unix_s: float | None = None
        self.guid_options_ok = False
        self._ts_sent = -1
        self.timesync_rtt_ms: list[float] = []
        self.timesync_offset_s: float | None = None
        self.mission = mission
        self.plan: MissionPlan | HoldPlan | None = None
        self.phase = "wait_telemetry"
        self.events: list[dict[str, Any]] = []
        self.latency_ms: list[float] = []
        self.telemetry = 0
        self.sq = [0.0, 0.0, 0.0]
        self.mx = [0.0, 0.0, 0.0]
        self.n_track = 0
        self.mode_main: int | None = None
        # collective thrust [0..1] that holds the vehicle's weight (PX4: no hover compensation)
        self.hover_norm = vehicle.total_mass_kg * vehicle.gravity_m_s2 / (
            len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n)
        self.armed = False
        self.t_last: float | None = None
        self.landed_state: int | None = None  # EXTENDED_SYS_STATE (MAV_LANDED_STATE)
        self.hold_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.watchdog_stops = 0
        self._restarted_at_helix = False
        self.stream_counts = {"ODOMETRY": 0, "HIGHRES_IMU": 0, "ACTUATOR_OUTPUT_STATUS": 0}
        self._watchdog_armed = False  # once the autopilot confirmed (or never answered) the ODOMETRY rate
        self.sample_streams = {n: SampleStream(n) for n in ("ODOMETRY", "HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS",
                                                             "ESC_STATUS")}
        self.link_delay = LinkDelay()
        self._stop_code: int | None = None  # set by a command's answer that ends the run
        self._requested_at = 0.0  # autopilot time of the last arm / hand-back request
        # stream requests not yet answered, and (autopilot time, stream counts) once all are: the rates
        # are measured from then (a lost request is resent first)
        self._intervals_pending = 0
        self._stop_reason: str | None = None  # SIGTERM / SIGINT asked the run to end
        self._stop_deadline: float | None = None
        self._end_override: str | None = None  # "land" after a stop request
        self._streams_settled: tuple[float, dict[str, int]] | None = None
        self.stream_rates_hz: dict[str, float] = {}

    def log(self, t: float | None, text: str) -> None:
        self.events.append({"t_s": None if t is None else round(t, 4), "event": text})
        print(f"companion: [{'' if t is None else f'{t:8.3f} s'}] {text}", file=sys.stderr, flush=True)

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
        if cfg.output == "torque":  # (on the rates path the rule is checked on the autopilot's own loop)
            for text in self.gain_warnings:
                self.log(None, text)
        wall0 = time.monotonic()
        code = 1
        try:
            code = self._loop(link, wall0)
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

    def request_stop(self, reason: str) -> None:
        """SIGTERM or Ctrl-C (the shell's signal handler calls this): in flight, the autopilot is asked
        to land (what a systemd stop of a companion should do) and the run ends once it shows the mode,
        or after SHUTDOWN_WAIT_S; otherwise the run ends at once. The summary is written either way."""
        self._stop_reason = reason

    def _on_stop(self, link: AutopilotLink, now: float) -> int | None:
        """None to keep running (handing over), else the exit code."""
        if self._stop_deadline is None:
            self._stop_deadline = now + SHUTDOWN_WAIT_S
            if self.phase in ("mission", "arming", "liftoff") and self.armed:
                self._end_override = "land"
                if self.plan is None:  # before the mission: hold where the prestream was, while landing
                    self.plan = HoldPlan(self.hold_point, self.t_last or 0.0, 3600.0)
                self.log(self.t_last, f"{self._stop_reason}: asking the autopilot to land, then exiting")
                self.log(self.t_last, self._hand_back(link))
                self.phase = "landing"
                self._requested_at = self.t_last or 0.0
                return None
            if self.phase == "landing":
                self.log(self.t_last, f"{self._stop_reason}: already handing over; waiting for it")
                return None
            self.log(self.t_last, f"{self._stop_reason}: nothing in flight to hand over ({self.phase}): exiting")
            return 0
        if now > self._stop_deadline:
            self.log(self.t_last, f"{self._stop_reason}: the autopilot did not show the new mode within "
                                  f"{SHUTDOWN_WAIT_S:g} s: exiting")
            return 1
        return None

    def _loop(self, link: AutopilotLink, wall0: float) -> int:
        cfg = self.cfg
        next_hb = 0.0
        last_tel_wall = None
        requested_streams = False
        lost_since = 0.0
        # what the flight phases keep between samples (_on_odometry and the steps)
        self._mode_sent_t = -1e9
        self._prestream_from = 0.0
        self._liftoff: tuple[float, tuple[float, float, float]] = (0.0, (0.0, 0.0, 0.0))
        self._armed_at_loss = False
        self._streams_checked = False
        while True:
            now = time.monotonic()
            if now - wall0 > cfg.timeout_s:
                self.log(self.t_last, f"timeout after {cfg.timeout_s:g} s: stopping")
                return 1
            link.commands.poll(now)  # resends what was not acknowledged in time (commands.py)
            link.params.poll(now)  # and the parameter reads not answered (param_client.py)
            if self._stop_code is not None:
                return self._stop_code
            if self._stop_reason is not None:
                code = self._on_stop(link, now)
                if code is not None:
                    return code
            if now >= next_hb:
                link.heartbeat()
                self._ts_sent = time.monotonic_ns()
                link.conn.mav.timesync_send(0, self._ts_sent)  # TIMESYNC request: round trip, offset
                next_hb = now + 1.0
            if (self._watchdog_armed and last_tel_wall is not None and now - last_tel_wall > cfg.stale_s
                    and self.phase not in ("done", "lost")):
                self.log(self.t_last, f"watchdog: telemetry older than {cfg.stale_s * 1000:.0f} ms: setpoints stopped")
                self.watchdog_stops += 1
                if cfg.resume_s <= 0.0:
                    return 3
                # nothing is sent until fresh telemetry; integrators and observers start again then
                self.phase = "lost"
                lost_since = now
                self._armed_at_loss = self.armed
                # the mode seen before the loss says nothing about the mode after it: the autopilot's
                # failsafe changes it while we hear nothing, and the first HEARTBEAT back may come after
                # the first ODOMETRY (then it looked like a mode change by someone else: a hand-back)
                self.mode_main = None
                self._reset_control()
                self.estimator.restart()
                continue
            if self.phase == "lost" and now - lost_since > cfg.resume_s:
                self.log(self.t_last, f"telemetry did not come back within {cfg.resume_s:g} s: stopping")
                return 3
            m = link.recv(0.02)
            if m is None:
                continue
            typ = m.get_type()
            if typ in self.stream_counts:
                self.stream_counts[typ] += 1
            if not requested_streams and m.get_srcComponent() == 1:
                self._request_streams(link)
                requested_streams = True
            if typ != "ODOMETRY":
                code = self._on_message(link, typ, m, now)
                if code is not None:
                    return code
                continue
            t_recv = time.monotonic()
            st = decode_odometry(m)
            if st is None:
                continue  # malformed telemetry never produces a setpoint
            if not self._take("ODOMETRY", m.time_usec):
                continue  # not newer than the last: not a new measurement (counted)
            last_tel_wall = t_recv
            code = self._on_odometry(link, st, t_recv)
            if code is not None:
                return code

    def _on_odometry(self, link: AutopilotLink, st: Any, t_recv: float) -> int | None:
        """One control step on a new ODOMETRY sample, in the flight phase the run is in: the exit code
        when the run ends here, else None. Commands go out before the setpoint of the same sample: in a
        lockstep SITL the setpoint releases the frame, and a command sent after it would land a frame
        later, or not."""
        self.telemetry += 1
        t = st.t_s
        self.link_delay.note(t, t_recv, self.timesync_offset_s)
        # from the sample times, bounded: a gap (lost samples) is not integrated over as one step
        dt = bounded_dt(t, self.t_last, 1.0 / self.cfg.control_hz, MAX_STEP_S)
        self.t_last = t
        if self.phase in ("wait_telemetry", "lost"):
            self.log(t, "telemetry back: resuming through the state machine (hold here)" if self.phase == "lost"
                     else "telemetry up: streaming setpoints")
            self.phase = "prestream"
            self._prestream_from = t
            self.hold_point = st.position_m
            self._mode_sent_t = -1e9
        if self.phase == "prestream":
            return self._prestream_step(link, t, st, dt, t_recv)
        if self.phase == "arming":
            return self._arming_step(link, t, st)
        if self.phase == "liftoff":
            return self._liftoff_step(link, t, st)
        return self._mission_step(link, t, st, dt, t_recv)

    def _prestream_step(self, link: AutopilotLink, t: float, st: Any, dt: float, t_recv: float) -> int | None:
        """Setpoints before OFFBOARD; the stream check, then OFFBOARD asked for and confirmed, then arm
        or take over an airborne vehicle."""
        cfg = self.cfg
        if self._resumed and self._armed_at_loss and not self.armed:
            self.log(t, "the vehicle was disarmed during the link loss: not re-arming, done")
            return 3
        if self._streams_settled is not None and self._streams_settled[0] < 0.0:
            # the last stream request was just answered: the rates count from here
            self._streams_settled = (t, dict(self.stream_counts))
        settled = self._streams_settled
        # at least the prestream, and half of it for the rates after the last stream request was
        # answered (right away on a clean link, so the prestream stays its length)
        ready = (t - self._prestream_from >= cfg.prestream_s and settled is not None
                 and t - settled[0] >= 0.5 * cfg.prestream_s)
        if ready and not self._streams_checked:
            assert settled is not None
            self._streams_checked = True
            if not self._check_streams(t - settled[0], settled[1]):
                return 1
            self._decide_motor_outputs(link)
            if cfg.output == "rates":
                self._rates_from_autopilot()
        if ready and self.mode_main == PX4_MAIN_OFFBOARD:
            return self._offboard_confirmed(link, t, st, dt, t_recv)
        if ready and t - self._mode_sent_t > 0.5:
            if link.profile == "ardupilot":
                if self.guid_options_ok:
                    link.set_mode_apm(ARDUPILOT_GUIDED_NOGPS)
                    self._mode_sent_t = t
            else:
                link.set_mode_offboard()
                self._mode_sent_t = t
        self._prestream_out(link, t, st, dt)
        self._sent(t_recv)
        return None

    def _offboard_confirmed(self, link: AutopilotLink, t: float, st: Any, dt: float, t_recv: float) -> int | None:
        """OFFBOARD shows in the HEARTBEAT: hold (after a link loss), fly the mission from here (a vehicle
        already flying), or arm (only with --arm)."""
        self.log(t, "OFFBOARD confirmed")
        if self._airborne():
            if self._resumed:
                # after a link loss: hold where telemetry came back, then end as the mission ends (the
                # mission is not resumed)
                self.plan = HoldPlan(self.hold_point, t, max(self.mission.hover_after_s, 2.0))
                self.log(t, f"airborne: holding at the resume point for {self.plan.t_end - t:.1f} s")
            else:
                # a vehicle already flying (a pilot took off): the mission starts here
                self.plan = MissionPlan(self.mission, st.position_m, t, airborne=True)
                self.log(t, f"airborne at take-over: mission from here; helix from t = "
                            f"{self.plan.t_helix:.3f} s to {self.plan.t_helix_end:.3f} s")
            self.phase = "mission"
        elif not self.armed:
            if not self.cfg.arm:
                self.log(t, "not arming: the vehicle is disarmed and --arm was not given")
                return 2
            link.arm()
            self._requested_at = t
            self.log(t, "arm requested")
            self.phase = "arming"
        else:
            self.phase = "arming"
        self._prestream_out(link, t, st, dt)
        self._sent(t_recv)
        return None

    def _arming_step(self, link: AutopilotLink, t: float, st: Any) -> int | None:
        link.send_rates(t, (0.0, 0.0, 0.0), 0.0)
        if self.armed:
            self.phase = "liftoff"
            self._liftoff = (t, st.position_m)
            self.log(t, "armed: lift-off")
        elif t - self._requested_at > 1.0:
            # accepted (or lost) but the HEARTBEAT does not show it: ask again (the command client drops
            # a repeat while the first is still in flight)
            link.arm()
            self._requested_at = t
        return None

    def _liftoff_step(self, link: AutopilotLink, t: float, st: Any) -> int | None:
        """Open-loop thrust ramp, level, until airborne: the controller must not integrate (ESO,
        adaptation) against the ground's reaction."""
        t0, p0 = self._liftoff
        thrust = min(self.hover_norm * 1.15, self.hover_norm * (0.6 + 0.6 * (t - t0)))
        link.send_rates(t, (0.0, 0.0, 0.0), thrust)
        if st.position_m[2] - p0[2] > 0.1:
            self.plan = MissionPlan(self.mission, (p0[0], p0[1], st.position_m[2]), t)
            self._reset_control()
            # the estimator too: on the ground its residuals held the ground's reaction (without this,
            # box_ls_track flagged rotors 1 and 2, at 0.49 and 0.54, 0.14-0.36 s after take-off in the
            # lockstep helix flight)
            self.estimator.reset()
            self.phase = "mission"
            self.log(t, f"airborne: take-off; helix from t = {self.plan.t_helix:.3f} s to "
                        f"{self.plan.t_helix_end:.3f} s")
        elif t - t0 > 5.0:
            self.log(t, "no lift-off within 5 s: stopping")
            return 1
        return None

    def _mission_step(self, link: AutopilotLink, t: float, st: Any, dt: float, t_recv: float) -> int | None:
        """The mission, then the hand-over: while landing, keep holding the final point until the
        autopilot shows the new mode (offboard setpoints do nothing outside OFFBOARD; stopping first
        would stall a lockstep SITL on every frame until its wait bound)."""
        handed = not self.armed or (self.mode_main is not None and self.mode_main != PX4_MAIN_OFFBOARD)
        if self.phase == "landing" and handed:  # checked on each telemetry sample
            self.phase = "done"
            self.log(t, "handed to the autopilot: done")
            return 0
        if self.phase == "landing" and t - self._requested_at > 1.0:
            self._hand_back(link)  # the HEARTBEAT does not show the new mode yet: ask again
            self._requested_at = t
        if self.phase not in ("mission", "landing"):
            return None
        plan = self.plan
        assert plan is not None
        ph = plan.phase(t)
        if ph == "done" and self.phase == "mission":
            self.log(t, self._hand_back(link))
            self.phase = "landing"
            self._requested_at = t
        if ph == "helix" and self.mission.helix_start_s is not None and not self._restarted_at_helix:
            # a vehicle held until the helix's fixed start (the SITL's --start reference): what the
            # observers and integrators saw while it could not move must not carry over
            self._restarted_at_helix = True
            self._reset_control()
            self.estimator.reset()
            self.log(t, "helix start: controller and estimator restart")
        ref = plan.reference(t)
        meas = measure(t, st.position_m, st.velocity_m_s, st.attitude_q, st.body_rates_rad_s)
        if not self._control_out(link, t, meas, ref, dt):
            return None
        self._sent(t_recv)
        if ph == "helix":
            for i in range(3):
                e = ref.position_m[i] - st.position_m[i]
                self.sq[i] += e * e
                self.mx[i] = max(self.mx[i], abs(e))
            self.n_track += 1
        return None

    def _control_out(self, link: AutopilotLink, t: float, meas: Any, ref: Reference, dt: float) -> bool:
        """One setpoint on the output path flown; False when none could be computed."""
        if self.use_estimate and self.estimator.alarms:
            # once the estimator has confirmed a fault, its collective effectiveness is the FTC's
            # thrust-channel rho_hat1 (on both output paths; on the torque path it took rotor 4's z from
            # 61.9 to 46.2 mm, rotor 3's from 31.8 to 35.8, README): the control law and its ESO's model
            # both use it, so the ESO only carries the rest. Before that the ESO alone carries the
            # fault: right after an onset the estimate is still settling, and feeding it in then cost
            # 2-3x on z (dividing the thrust by it on top of the ESO compensated twice). Only rotors
            # with an alarm contribute their estimate; the others count as healthy (their estimates
            # scatter 0.85-1 and biased the mean low).
            ctl = self.cascade.ctrl if self.torque_ctrl is None else self.torque_ctrl
            ctl.rho_hat[0] = self.estimator.collective_effectiveness()
        if self.torque_ctrl is not None:
            return self._send_torque(link, t, meas, ref, dt)
        out = self.cascade.step(meas, ref, dt)
        if out is None:
            return False
        thrust = out.thrust_norm
        if link.profile == "ardupilot":
            # ArduPilot boosts the throttle by 1 / (cos(roll) cos(pitch)) (angle boost)
            thrust *= max(0.0, meas.body_z[2])
        link.send_rates(t, out.body_rates_rad_s, thrust)
        return True

    def _request_streams(self, link: AutopilotLink) -> None:
        """The three streams the loop needs at the control rate, and off the onboard defaults it does
        not read: at 250 Hz a 921600-baud serial link has no room left for them, and in lockstep they
        are frame time (PX4 answers every request in order). Each answer is its own (commands.py)."""
        hz = self.cfg.control_hz
        for name, mid, rate in (("ODOMETRY", ODOMETRY_ID, hz), ("HIGHRES_IMU", HIGHRES_IMU_ID, hz),
                                ("ACTUATOR_OUTPUT_STATUS", ACTUATOR_OUTPUT_STATUS_ID, hz),
                                *((("ESC_STATUS", ESC_STATUS_ID, hz),) if self.vehicle.rotors.max_rpm is not None
                                  else ()),
                                *((n, i, 0.0) for n, i in UNUSED_STREAMS)):
            link.request_interval(mid, rate, on_done=self._interval_answer(name, rate))
            self._intervals_pending += 1

    def _on_message(self, link: AutopilotLink, typ: str, m: Any, now: float) -> int | None:
        """Everything but ODOMETRY: the exit code when a message ends the run, else None."""
        if typ == "COMMAND_ACK":
            # matched by command id (a lost ACK no longer shifts every later one onto the wrong request)
            link.commands.on_ack(m.command, m.result, time.monotonic(), getattr(m, "progress", None))
        elif typ == "HEARTBEAT" and m.get_srcComponent() == 1:
            return self._on_heartbeat(link, m, now)
        elif typ == "STATUSTEXT":
            self.log(self.t_last, f"autopilot: {m.text}")
        elif typ == "PARAM_VALUE":
            link.params.on_value(m.param_id, m.param_value, m.param_type)
            return self._on_param_value(link, m)
        elif typ == "TIMESYNC":
            self._on_timesync(link, m)
        elif typ == "EXTENDED_SYS_STATE":
            self.landed_state = m.landed_state
        elif typ == "ESC_STATUS":
            if self._take(typ, m.time_usec):
                self.outputs.on_esc_status(m.index, m.time_usec, m.rpm)
        elif typ in ("ACTUATOR_OUTPUT_STATUS", "HIGHRES_IMU") and self._take(typ, m.time_usec):
            self._estimator_sample(link, typ, m)  # (reordered or duplicated samples never reach it)
        return None

    def _on_heartbeat(self, link: AutopilotLink, m: Any, now: float) -> int | None:
        """The autopilot's HEARTBEAT: its profile (once), then mode and arming state each time."""
        if link.profile is None:
            code = self._detect_profile(link, m, now)
            if code is not None:
                return code
        # the offboard mode, in the profile's terms: PX4 main mode 6, ArduPilot GUIDED_NOGPS 20
        main = ((m.custom_mode >> 16) & 0xFF if link.profile == "px4"
                else (PX4_MAIN_OFFBOARD if m.custom_mode == ARDUPILOT_GUIDED_NOGPS else -1))
        was_offboard = self.mode_main == PX4_MAIN_OFFBOARD
        self.mode_main = main
        if not was_offboard and main == PX4_MAIN_OFFBOARD and self.phase == "prestream":
            # our setpoints act from now on: until now the integrators and the ESOs saw a
            # vehicle flown by someone else (a hold after a link loss, a pilot's take-off)
            self._reset_control()
        self.armed = bool(m.base_mode & 128)
        # (while "lost" the mode change is the autopilot's failsafe answering our silence)
        if was_offboard and main != PX4_MAIN_OFFBOARD and self.phase not in ("landing", "done", "lost"):
            self.log(self.t_last, f"mode changed to {main} by someone else: handing back, controller reset")
            self.cascade.reset()
            self.phase = "handed_back"
            return 4
        return None

    def _detect_profile(self, link: AutopilotLink, m: Any, now: float) -> int | None:
        """PX4 or ArduPilot from the first HEARTBEAT (``--profile`` overrides), and the parameters read
        at start: with retries until the PARAM_VALUE of each name (param_client.py); a name the
        autopilot lacks is given up after 3 retries (PX4 does not answer those)."""
        cfg = self.cfg
        detected = link.detect_profile(m)
        if cfg.profile != "auto":
            link.profile = cfg.profile  # --profile: the user's word over the HEARTBEAT's
            if detected != cfg.profile:
                self.log(None, f"--profile {cfg.profile}: the autopilot's HEARTBEAT says type "
                               f"{m.autopilot} ({detected or 'neither PX4 nor ArduPilot'})")
        else:
            link.profile = detected
        if link.profile is None:
            self.log(None, f"autopilot type {m.autopilot} is neither PX4 nor ArduPilot: stopping "
                           "(--profile px4 or --profile ardupilot to choose one)")
            return 1
        self.log(None, f"{'PX4' if link.profile == 'px4' else 'ArduPilot'} autopilot "
                       + ("detected" if cfg.profile == "auto" else "(--profile)"))
        if link.profile == "ardupilot":
            link.params.read("GUID_OPTIONS", now)
            return None
        for pid in ("MAV_FWDEXTSP", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX",
                    *(f"{n}_{g}" for n in RATE_AXES for g in ("P", "K")), *motor_output_param_names()):
            link.params.read(pid, now)
        return None

    def _on_param_value(self, link: AutopilotLink, m: Any) -> int | None:
        """The parameters the run depends on: refusals (exit 2), rate limits, rate gains, outputs."""
        name, value = m.param_id, m.param_value
        if name == "MAV_FWDEXTSP":
            if struct.unpack("<i", struct.pack("<f", value))[0] == 0 and value == 0.0:
                self.log(self.t_last, "PX4: MAV_FWDEXTSP = 0, so PX4 ignores SET_ATTITUDE_TARGET: refusing to fly. "
                                      "Set MAV_FWDEXTSP = 1 (firmware_params/px4/companion_offboard.params)")
                return 2
        elif name == "GUID_OPTIONS":
            if not int(value) & 8:
                self.log(self.t_last, "ArduPilot: GUID_OPTIONS bit 3 (8) is not set, so the thrust of "
                                      "SET_ATTITUDE_TARGET would be read as a climb rate: refusing to fly. "
                                      "Set GUID_OPTIONS = 8 (firmware_params/ardupilot/companion_guided.parm)")
                return 2
            self.guid_options_ok = True
        elif name in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"):
            # the rate setpoints stay inside the autopilot's own limits
            if math.isfinite(value) and value > 0:
                axis = ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX").index(name)
                g = self.cascade.gains
                rm = list(g.rate_max_rad_s)
                rm[axis] = math.radians(value)
                self.cascade.gains = dataclasses.replace(g, rate_max_rad_s=(rm[0], rm[1], rm[2]))
        elif name[:-2] in RATE_AXES and name[-2:] in ("_P", "_K"):
            if math.isfinite(value) and value > 0:
                self.rate_params[name] = float(value)
        else:
            self.outputs.on_param(name, value, m.param_type, bytewise=link.profile == "px4")
        return None

    def _on_timesync(self, link: AutopilotLink, m: Any) -> None:
        """TIMESYNC: our request's answer gives the round trip and the clock offset; theirs is answered."""
        if m.tc1 != 0 and m.ts1 == self._ts_sent:
            now = time.monotonic_ns()
            self.timesync_rtt_ms.append((now - m.ts1) / 1e6)
            self.timesync_offset_s = m.tc1 * 1e-9 - (m.ts1 + now) / 2e9
        elif m.tc1 == 0:  # the autopilot asks: answer with our clock
            link.conn.mav.timesync_send(time.monotonic_ns(), m.ts1)

    def _send_torque(self, link: AutopilotLink, t: float, meas: Any, ref: Any, dt: float) -> bool:
        """The full paper scheme: U1 [N] and body torques [N*m], normalized through PX4's mix."""
        ctrl = self.torque_ctrl
        assert ctrl is not None
        vals = (*meas.position_m, *meas.velocity_m_s, *meas.euler_rad, *meas.euler_rates_rad_s)
        if not all(math.isfinite(v) for v in vals):
            return False
        out = ctrl.step(meas, ref, dt)
        if not all(math.isfinite(x) for x in out.u):
            return False
        sc = self.torque_scale
        # no per-rotor re-mix from the estimate: tried (the wanted rotor thrusts divided by each
        # flagged rotor's estimate), it fed back into the estimator's own inputs and crashed the
        # rotor-4 flight (issue #5 note); the collective estimate goes into rho_hat1 instead (above)
        tn = tuple(max(-1.0, min(1.0, out.torque_nm[i] / sc[i])) for i in range(3))
        thrust = max(0.0, min(1.0, out.thrust_n / self.max_total_thrust_n))
        ctrl.note_applied((thrust * self.max_total_thrust_n, tn[0] * sc[0], tn[1] * sc[1], tn[2] * sc[2]))
        link.send_torque(t, (tn[0], tn[1], tn[2]), thrust)
        return True

    def _reset_control(self) -> None:
        """Integrators, observers and adaptive estimates start again (someone else flew until now)."""
        self.cascade.reset()
        if self.torque_ctrl is not None:
            self.torque_ctrl.reset()
            if hasattr(self.torque_ctrl, "set_actuator_model"):
                self.torque_ctrl.set_actuator_model(self.vehicle.rotors.motor_time_constant_s)

    def _rates_from_autopilot(self) -> None:
        """The rates stage's roll/pitch c1 from the autopilot's own rate-loop gains, when the gain file
        gives c1 as a fraction of the loop's crossover (derive.py); for an absolute c1 the rule
        c1 <= 0.4 w_L is checked against them and a violation said. Once, before OFFBOARD."""
        names = [f"{n}_{g}" for n in RATE_AXES for g in ("P", "K")]
        if not all(n in self.rate_params for n in names):
            for text in warnings_for(self.gains_file, self.vehicle):
                self.log(self.t_last, text + " (the autopilot's rate gains were not read: the shipped ones)")
            return
        v = [self.rate_params[n] for n in names]
        loop = RateLoop((v[0], v[2], v[4]), (v[1], v[3], v[5]), "the autopilot's MC_*RATE_P/K")
        w_l = rate_loop_crossover_rad_s(self.vehicle, loop)
        r = self.gains_file.rates
        if r is not None and r.c1_fraction is not None:
            stage = rates_stage_for(self.gains_file, self.vehicle, loop)
            self.cascade.gains = dataclasses.replace(self.cascade.gains, c1=stage.c1)
            self.log(self.t_last, f"rates stage: c1 = {stage.c1[0]:.3g}/{stage.c1[1]:.3g} 1/s = {r.c1_fraction:g} x "
                                  f"w_L ({w_l[0]:.3g}/{w_l[1]:.3g} rad/s from {loop.source})")
            return
        for text in warnings_for(self.gains_file, self.vehicle, loop):
            self.log(self.t_last, text)

    def _take(self, name: str, time_usec: int) -> bool:
        """Whether a sample is newer than the last of its stream (streams.py). A clock that went back
        by more than a second is an autopilot that restarted: the stream starts again."""
        s = self.sample_streams[name]
        if s.last_us is not None and s.last_us - time_usec > 1_000_000:
            self.log(self.t_last, f"{name}: the autopilot's clock went back {(s.last_us - time_usec) / 1e6:.1f} s "
                                  "(a restart): taking its samples from here")
            s.reset()
            if name == "ODOMETRY":
                self.t_last = None
        return s.accept(time_usec)

    def _hand_back(self, link: AutopilotLink) -> str:
        """Ask for the mission's end mode (resent by the command client until its ACK, and again
        by the landing phase until the HEARTBEAT shows it); returns what to log."""
        end = self._end_override or self.mission.end
        if link.profile == "ardupilot":
            link.set_mode_apm(9 if end == "land" else 5)  # LAND / LOITER
            return "mission done: handing over (ArduPilot LAND/LOITER)"
        if end == "land":
            link.set_mode_px4(4, 6)
            return "mission done: landing (AUTO.LAND)"
        link.set_mode_px4(4, 3)
        return "mission done: handing back (Hold)"

    def _interval_answer(self, name: str, hz: float) -> Callable[[CommandWork], None]:
        """What the SET_MESSAGE_INTERVAL of one stream's answer (or its last timeout) means."""
        def done(work: CommandWork) -> None:
            self._intervals_pending -= 1
            if self._intervals_pending == 0:
                self._streams_settled = (-1.0, {})  # the prestream measures the rates from the next sample
            what = f"at {hz:g} Hz" if hz > 0 else "off"
            if work.result is None:
                self.log(self.t_last, f"no answer to SET_MESSAGE_INTERVAL for {name} {what} after {work.attempts} "
                                      "transmissions: the stream check decides")
                if name == "ODOMETRY":
                    self._watchdog_armed = True  # the watchdog guards the stream that does come
                return
            if work.result != 0:
                if name == "ODOMETRY":
                    self.log(self.t_last, f"autopilot refused ODOMETRY at {hz:g} Hz (result {work.result})")
                    self._stop_code = 1
                    return
                self.log(self.t_last, f"autopilot refused {name} {what} (result {work.result}): carrying on")
            elif name == "ODOMETRY":
                self._watchdog_armed = True
        return done

    def _decide_motor_outputs(self, link: AutopilotLink) -> None:
        """Fix how the motor outputs are read, once, from the parameters that arrived by the end of
        the prestream (PX4 does not answer a read of a parameter it lacks)."""
        if link.profile == "ardupilot" and self.cfg.motor_outputs == "auto":
            self.outputs.refused = "ArduPilot sends SERVO_OUTPUT_RAW, not ACTUATOR_OUTPUT_STATUS (issue #13)"
            self.log(self.t_last, f"rotor-fault estimator off: {self.outputs.refused}")
            return
        self.log(self.t_last, self.outputs.decide())

    def _check_streams(self, window_s: float, counts_from: dict[str, int]) -> bool:
        """Do the requested streams arrive? Rates over the prestream window (autopilot time). The
        control loop needs ODOMETRY at half the requested rate at least (a slow serial link cannot
        carry 250 Hz: say so and stop); the rotor-fault estimator runs on whatever comes."""
        want = self.cfg.control_hz
        for name, n in self.stream_counts.items():
            self.stream_rates_hz[name] = round((n - counts_from.get(name, 0)) / window_s, 1)
        for name in ("HIGHRES_IMU", "ACTUATOR_OUTPUT_STATUS"):
            r = self.stream_rates_hz[name]
            if r < 0.5 * want:
                self.log(self.t_last, f"{name} arrives at {r:g} Hz of the {want:g} Hz requested: the rotor-fault "
                                      "estimator " + ("is off" if r == 0 else "runs slower"))
        odo = self.stream_rates_hz["ODOMETRY"]
        if odo < 0.5 * want:
            self.log(self.t_last, f"ODOMETRY arrives at {odo:g} Hz of the {want:g} Hz requested: stopping "
                                  "(lower --rate, or give the link more bandwidth)")
            return False
        return True

    @property
    def _resumed(self) -> bool:
        """Back from a watchdog stop (the only way into prestream after one)."""
        return self.watchdog_stops > 0

    def _airborne(self) -> bool:
        """Armed and in the air, by EXTENDED_SYS_STATE. Without that stream: in the air only if we
        were flying it before a link loss (otherwise an armed vehicle counts as on the ground, and
        the normal lift-off follows)."""
        if not self.armed:
            return False
        if self.landed_state is None:
            return self._resumed
        return self.landed_state in MAV_LANDED_STATES_AIRBORNE

    def _prestream_out(self, link: AutopilotLink, t: float, st: Any, dt: float) -> None:
        """Prestream setpoints: zero thrust to a disarmed vehicle; to an armed one (which returns to
        OFFBOARD as soon as setpoints flow, if that is its user mode) the controller holding the
        point where telemetry came back."""
        if not self._airborne():
            link.send_rates(t, (0.0, 0.0, 0.0), 0.0)
            return
        meas = measure(t, st.position_m, st.velocity_m_s, st.attitude_q, st.body_rates_rad_s)
        ref = Reference(self.hold_point, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
        if self.torque_ctrl is not None:
            self._send_torque(link, t, meas, ref, dt)
            return
        out = self.cascade.step(meas, ref, dt)
        if out is not None:
            link.send_rates(t, out.body_rates_rad_s, out.thrust_norm)

    def _sent(self, t_recv: float) -> None:
        """Latency bookkeeping: telemetry received -> setpoint sent (wall clock)."""
        self.latency_ms.append((time.monotonic() - t_recv) * 1000.0)
        if self.first_setpoint_unix_s is None:
            self.first_setpoint_unix_s = time.time()

    def _estimator_sample(self, link: AutopilotLink, typ: str, m: Any) -> None:
        """Pair each IMU sample with the motor outputs of the same instant, whichever arrives first: an
        IMU sample waits for the ACTUATOR_OUTPUT_STATUS stamped at or after it (or for the next IMU
        sample, then it takes the latest outputs). Taking the outputs received before the IMU sample,
        as before, paired this frame's IMU with the last frame's commands on the bundled SITL (it sends
        ACTUATOR_OUTPUT_STATUS after HIGHRES_IMU)."""
        if typ == "ACTUATOR_OUTPUT_STATUS":
            u, note = self.outputs.signals(m.actuator)
            if note is not None:
                self.log(self.t_last, note)
            if u is None:
                return
            self.motor_signals = u
            self.motor_signals_us = m.time_usec
            if self._pending_imu is not None and m.time_usec >= self._pending_imu.time_usec:
                self._estimate(link, self._pending_imu)
                self._pending_imu = None
            return
        if self._pending_imu is not None:
            self._estimate(link, self._pending_imu)
            self._pending_imu = None
        if self.motor_signals_us is not None and self.motor_signals_us >= m.time_usec:
            self._estimate(link, m)
        else:
            self._pending_imu = m

    def _estimate(self, link: AutopilotLink, m: Any) -> None:
        """The per-rotor effectiveness estimator on HIGHRES_IMU + ACTUATOR_OUTPUT_STATUS; RHO1..RHO4
        at 10 Hz, a STATUSTEXT naming the rotor when its estimate stays low."""
        from companion.link import frames

        if self.motor_signals is None:
            return
        t = m.time_usec * 1e-6
        f = frames.frd_to_flu((m.xacc, m.yacc, m.zacc))
        w = frames.frd_to_flu((m.xgyro, m.ygyro, m.zgyro))
        speeds = self.outputs.measured(m.time_usec)  # ESC rpm of this instant: the rotors as they are
        signals = self.motor_signals if speeds is None else speeds
        for rotor, ta, rho in self.estimator.update(t, signals, f, w, measured=speeds is not None):
            text = f"rotor {rotor} effectiveness {rho:.2f}: fault suspected"
            link.statustext(MAV_SEVERITY_WARNING, text)
            self.log(ta, text)
        if t >= self.next_rho_pub:
            for i, rho in enumerate(self.estimator.rho_hat):
                link.named_value(t, f"RHO{i + 1}", rho)
            self.next_rho_pub = t + 0.1

    def summary(self, link: AutopilotLink) -> dict[str, Any]:
        lat = sorted(self.latency_ms)
        n = self.n_track
        return {
            "controller": self.controller_name,
            "output": self.cfg.output,
            "profile": link.profile,
            "mission": self.mission.name,
            "phase": self.phase,
            "rmse_m": [math.sqrt(s / n) if n else None for s in self.sq],
            "mae_m": self.mx if n else [None, None, None],
            "tracking_samples": n,
            "setpoints_sent": link.sent,
            "telemetry_received": self.telemetry,
            "rho_hat": [round(x, 4) for x in self.estimator.rho_hat],
            "rho_hat_thrust_channel": self.cascade.rho_hat[0],
            "alarms": [{"rotor": r, "t_s": round(t, 3), "rho_hat": round(v, 3)} for r, t, v in self.estimator.alarms],
            "latency_ms": {"median": statistics.median(lat) if lat else None,
                           "p99": lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None},
            "helix_start_s": getattr(self.plan, "t_helix", None),
            "watchdog_stops": self.watchdog_stops,
            "stream_rates_hz": self.stream_rates_hz,
            "motor_outputs": self.outputs.summary(),
            "commands": link.commands.summary(),
            "params": link.params.summary(),
            "samples": {n: {"taken": v.taken, "stale": v.stale, "duplicate": v.duplicate}
                        for n, v in self.sample_streams.items() if v.taken or v.stale or v.duplicate},
            "odometry_delay": self.link_delay.summary(),
            "first_setpoint_unix_s": self.first_setpoint_unix_s,
            "timesync": {"rtt_ms_median": statistics.median(self.timesync_rtt_ms) if self.timesync_rtt_ms else None,
                         "autopilot_minus_companion_s": self.timesync_offset_s},
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
            "events": self.events,
        }
