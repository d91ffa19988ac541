"""The companion's flight state machine (docs/design/mavlink.md 10.3), pure.

Events in: a telemetry sample (autopilot time, position), a HEARTBEAT (offboard or not, armed or
not), the landed state, the stream check's verdict, a link loss, a wall-clock tick, a stop request.
Actions out: which setpoint to stream, which command to send, what to reset, what to log, the exit
code. No sockets and no clocks: wall time comes in as an argument, autopilot time with each sample,
so every transition is unit-tested without a link (tests/test_flight.py).

    wait_telemetry --first sample--> prestream
    prestream   setpoints for prestream_s, then the stream check (CheckStreams, answered in the same
                sample; a failed check: exit 1);
                then OFFBOARD requested every 0.5 s until the HEARTBEAT shows it; then
                  airborne               -> mission (from here; after a link loss a hold instead)
                  disarmed, without --arm -> exit 2;  disarmed, with --arm -> Arm, arming
                  armed on the ground    -> arming
                back from a loss, disarmed during it -> exit 3 (never re-armed)
    arming      zero-thrust setpoints; armed -> liftoff; Arm again every 1 s until the HEARTBEAT shows it
    liftoff     open-loop thrust ramp; 0.1 m up -> mission (controller and estimator reset); 5 s: exit 1
    mission     the plan's reference; the plan ends -> HandBack, landing
    landing     the final point held; HEARTBEAT disarmed or not offboard -> done, exit 0;
                HandBack again every 1 s until then
    (any)       OFFBOARD left while flying, not by us -> handed_back, exit 4 (controller and estimator reset)
    (any)       link lost -> lost (resume_s = 0: exit 3); lost longer than resume_s (wall) -> exit 3;
                a sample while lost -> prestream (a hold where telemetry came back)
    (any)       stop request: flying and armed -> HandBack to LAND, landing, exit 1 if not shown within
                SHUTDOWN_WAIT_S (wall); landing -> wait for it; otherwise exit 0
"""

from __future__ import annotations

from dataclasses import dataclass

from companion.mission import Mission, MissionPlan
from companion.trajectory import Reference

SHUTDOWN_WAIT_S = 5.0  # wall: how long a stop request waits for the autopilot to show the landing mode
MODE_RETRY_S = 0.5  # autopilot time between OFFBOARD requests while the HEARTBEAT does not show it
CONFIRM_RETRY_S = 1.0  # autopilot time between arm / hand-back requests until the HEARTBEAT shows them
LIFTOFF_HEIGHT_M = 0.1  # climb that counts as airborne after the open-loop ramp
LIFTOFF_TIMEOUT_S = 5.0
MAV_LANDED_STATES_AIRBORNE = (2, 3, 4)  # IN_AIR, TAKEOFF, LANDING

WAIT_TELEMETRY, PRESTREAM, ARMING, LIFTOFF = "wait_telemetry", "prestream", "arming", "liftoff"
# armed, without EXTENDED_SYS_STATE this long after the first HEARTBEAT [s, autopilot time]: it is not
# streamed, and the rule of FlightMachine.airborne decides (PX4 streams it at 5 Hz, ArduPilot 2 Hz)
LANDED_STATE_WAIT_S = 1.0
MISSION, LANDING, DONE, LOST, HANDED_BACK = "mission", "landing", "done", "lost", "handed_back"
FLYING = (MISSION, ARMING, LIFTOFF)  # the phases a stop request lands from


class HoldPlan:
    """Hold a point [m, internal frame] from t0 for duration_s, then done: the plan after a
    watchdog resume (the interrupted mission is not resumed) or a stop before the mission."""

    def __init__(self, point: tuple[float, float, float], t0: float, duration_s: float, yaw: float = 0.0) -> None:
        self.point, self.t_end, self.yaw = point, t0 + duration_s, yaw

    def phase(self, t: float) -> str:
        return "hover_end" if t < self.t_end else "done"

    def reference(self, t: float) -> Reference:
        return Reference(self.point, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)


# ---- actions -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Setpoint:
    """Stream one setpoint: the controller on ``ref``, or (ref None) level rates with
    ``thrust_norm`` [0..1] open loop. ``tracking``: the sample counts in the tracking error."""

    ref: Reference | None
    thrust_norm: float = 0.0
    tracking: bool = False


@dataclass(frozen=True)
class RequestOffboard:
    pass


@dataclass(frozen=True)
class Arm:
    pass


@dataclass(frozen=True)
class HandBack:
    end: str  # "land" or "handback" (Hold / LOITER)


@dataclass(frozen=True)
class ResetControl:
    """Integrators, observers and adaptive estimates start again."""


@dataclass(frozen=True)
class ResetEstimator:
    restart: bool = False  # True: after a link loss (warm-up again), False: the estimates reset


@dataclass(frozen=True)
class CheckStreams:
    """Measure the streams' rates now; the answer goes back through ``on_streams_checked`` in the
    same sample (it returns the rest of the sample's actions: a stream check costs no sample)."""


@dataclass(frozen=True)
class Log:
    t_s: float | None
    text: str


@dataclass(frozen=True)
class Exit:
    code: int


Action = Setpoint | RequestOffboard | Arm | HandBack | ResetControl | ResetEstimator | CheckStreams | Log | Exit


class FlightMachine:
    """The phases of one ``companion run``. Each ``on_*`` method takes one event and returns the
    actions it leads to, in the order they must happen (commands before the setpoint of the same
    sample: in a lockstep SITL the setpoint releases the frame)."""

    def __init__(self, mission: Mission, arm_allowed: bool, prestream_s: float, resume_s: float,
                 hover_norm: float) -> None:
        self.mission, self.arm_allowed = mission, arm_allowed
        self.prestream_s, self.resume_s, self.hover_norm = prestream_s, resume_s, hover_norm
        self.phase = WAIT_TELEMETRY
        self.plan: MissionPlan | HoldPlan | None = None
        self.t_last: float | None = None  # autopilot time of the last sample
        self._position: tuple[float, float, float] = (0.0, 0.0, 0.0)  # and its position [m]
        self.armed = False
        self.offboard: bool | None = None  # None: not known (at start, and after a link loss)
        self.landed_state: int | None = None  # EXTENDED_SYS_STATE's MAV_LANDED_STATE, if streamed
        self.hold_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.watchdog_stops = 0
        self.streams_ok = False  # the stream check passed (once per run)
        self._prestream_from = 0.0
        self._mode_sent_t = -1e9
        self._requested_at = 0.0  # autopilot time of the last arm / hand-back request
        self._liftoff: tuple[float, tuple[float, float, float]] = (0.0, (0.0, 0.0, 0.0))
        self._armed_at_loss = False
        self._lost_since = 0.0  # wall
        self._restarted_at_helix = False
        self._stop_reason: str | None = None
        self._stop_deadline: float | None = None  # wall
        self._end_override: str | None = None  # "land" after a stop request
        self._heartbeat_t: float | None = None  # autopilot time of the first HEARTBEAT (None: none yet)
        self._waited_logged = False
        self._prestream_waiting = False

    # ---- queries -------------------------------------------------------------------------------

    @property
    def resumed(self) -> bool:
        """Back from a watchdog stop (the only way into prestream after one)."""
        return self.watchdog_stops > 0

    def airborne(self) -> bool:
        """Armed and in the air, by EXTENDED_SYS_STATE. Without that stream: in the air only if we
        were flying it before a link loss (otherwise an armed vehicle counts as on the ground, and
        the normal lift-off follows)."""
        if not self.armed:
            return False
        if self.landed_state is None:
            return self.resumed
        return self.landed_state in MAV_LANDED_STATES_AIRBORNE

    def end_mode(self) -> str:
        return self._end_override or self.mission.end

    # ---- events --------------------------------------------------------------------------------

    def on_heartbeat(self, offboard: bool, armed: bool, mode_label: str = "") -> list[Action]:
        """The autopilot's mode (offboard: PX4 OFFBOARD, ArduPilot GUIDED_NOGPS; ``mode_label`` names
        it in the log) and arming state."""
        was_offboard = self.offboard is True
        self.offboard, self.armed = offboard, armed
        if self._heartbeat_t is None:
            self._heartbeat_t = self.t_last if self.t_last is not None else 0.0
        if not was_offboard and offboard and self.phase == PRESTREAM:
            # our setpoints act from now on: until now the integrators and the ESOs saw a
            # vehicle flown by someone else (a hold after a link loss, a pilot's take-off)
            return [ResetControl()]
        # (while lost the mode change is the autopilot's failsafe answering our silence)
        if was_offboard and not offboard and self.phase not in (LANDING, DONE, LOST):
            self.phase = HANDED_BACK
            return [Log(self.t_last, f"mode changed to {mode_label or 'another mode'} by someone else: handing back, "
                                     "controller and estimator reset"),
                    ResetControl(), ResetEstimator(), Exit(4)]
        return []

    def on_landed_state(self, landed_state: int) -> None:
        self.landed_state = landed_state

    def on_streams_checked(self, ok: bool | None) -> list[Action]:
        """The answer to CheckStreams, in the same sample: None (not measurable yet: the stream
        requests have not settled), False (exit 1) or True; then the rest of the sample's actions."""
        if ok is False:
            return [Exit(1)]
        if ok is None:
            return [self._hold_setpoint()]
        self.streams_ok = True
        return self._prestream(self.t_last or 0.0, self._position)

    def on_link_lost(self, now_wall_s: float, stale_s: float) -> list[Action]:
        """The watchdog: telemetry older than stale_s. Nothing is sent until fresh telemetry."""
        if self.phase in (DONE, LOST, WAIT_TELEMETRY):
            return []
        self.watchdog_stops += 1
        acts: list[Action] = [Log(self.t_last, f"watchdog: telemetry older than {stale_s * 1000:.0f} ms: "
                                                "setpoints stopped")]
        if self.resume_s <= 0.0:
            return [*acts, Exit(3)]
        self.phase = LOST
        self._lost_since = now_wall_s
        self._armed_at_loss = self.armed
        # the mode seen before the loss says nothing about the mode after it: the autopilot's
        # failsafe changes it while we hear nothing, and the first HEARTBEAT back may come after
        # the first ODOMETRY (then it looked like a mode change by someone else: a hand-back)
        self.offboard = None
        return [*acts, ResetControl(), ResetEstimator(restart=True)]

    def on_tick(self, now_wall_s: float) -> list[Action]:
        """Wall-clock bounds: the stop request's wait, the link loss's resume window."""
        if self._stop_deadline is not None and now_wall_s > self._stop_deadline:
            return [Log(self.t_last, f"{self._stop_reason}: the autopilot did not show the new mode within "
                                     f"{SHUTDOWN_WAIT_S:g} s: exiting"), Exit(1)]
        if self.phase == LOST and now_wall_s - self._lost_since > self.resume_s:
            return [Log(self.t_last, f"telemetry did not come back within {self.resume_s:g} s: stopping"), Exit(3)]
        return []

    def on_stop(self, reason: str, now_wall_s: float) -> list[Action]:
        """SIGTERM or Ctrl-C: in flight, ask the autopilot to land and end once it shows the mode (or
        after SHUTDOWN_WAIT_S); otherwise end at once."""
        if self._stop_deadline is not None:
            return []
        self._stop_reason, self._stop_deadline = reason, now_wall_s + SHUTDOWN_WAIT_S
        if self.phase in FLYING and self.armed:
            self._end_override = "land"
            if self.plan is None:  # before the mission: hold where the prestream was, while landing
                self.plan = HoldPlan(self.hold_point, self.t_last or 0.0, 3600.0)
            self.phase = LANDING
            self._requested_at = self.t_last or 0.0
            return [Log(self.t_last, f"{reason}: asking the autopilot to land, then exiting"), HandBack("land")]
        if self.phase == LANDING:
            return [Log(self.t_last, f"{reason}: already handing over; waiting for it")]
        return [Log(self.t_last, f"{reason}: nothing in flight to hand over ({self.phase}): exiting"), Exit(0)]

    def on_sample(self, t: float, position_m: tuple[float, float, float]) -> list[Action]:
        """One new telemetry sample at autopilot time t [s]: the actions of the phase the run is in."""
        self.t_last, self._position = t, position_m
        acts: list[Action] = []
        if self.phase in (WAIT_TELEMETRY, LOST):
            acts.append(Log(t, "telemetry back: resuming through the state machine (hold here)" if self.phase == LOST
                            else "telemetry up: streaming setpoints"))
            self.phase = PRESTREAM
            self._prestream_from = t
            self.hold_point = position_m
            self._mode_sent_t = -1e9
        if self.phase == PRESTREAM:
            return acts + self._prestream(t, position_m)
        if self.phase == ARMING:
            return acts + self._arming(t, position_m)
        if self.phase == LIFTOFF:
            return acts + self._liftoff_step(t, position_m)
        return acts + self._mission(t)

    # ---- phases --------------------------------------------------------------------------------

    def _hold_setpoint(self) -> Setpoint:
        """Prestream: zero thrust to a vehicle on the ground; to an airborne one (which returns to
        OFFBOARD as soon as setpoints flow, if that is its user mode) a hold where telemetry came back."""
        if not self.airborne():
            return Setpoint(None, 0.0)
        return Setpoint(Reference(self.hold_point, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0))

    def vehicle_state_known(self, t: float) -> bool:
        """Whether the prestream may decide between zero thrust and a hold: a HEARTBEAT has said armed
        or not and, when armed, EXTENDED_SYS_STATE has said whether in the air (or LANDED_STATE_WAIT_S
        passed without it). A vehicle whose user mode is OFFBOARD returns to it as soon as setpoints
        flow (PX4's mode fallback clears with the offboard signal): zero thrust sent to a vehicle in
        the air before its state is known drops it (a companion restarted mid-flight did)."""
        if self._heartbeat_t is None:
            return False
        if not self.armed or self.landed_state is not None or self.resumed:
            return True
        return t - self._heartbeat_t >= LANDED_STATE_WAIT_S

    def _prestream(self, t: float, position_m: tuple[float, float, float]) -> list[Action]:
        if self.resumed and self._armed_at_loss and not self.armed:
            return [Log(t, "the vehicle was disarmed during the link loss: not re-arming, done"), Exit(3)]
        if not self.vehicle_state_known(t):
            self._prestream_waiting = True
            if self._waited_logged:
                return []
            self._waited_logged = True
            return [Log(t, "waiting for the autopilot's HEARTBEAT and landed state before streaming")]
        if self._prestream_waiting:  # the prestream's time counts from its first setpoint
            self._prestream_waiting, self._prestream_from = False, t
        if t - self._prestream_from < self.prestream_s:
            return [self._hold_setpoint()]
        if not self.streams_ok:
            return [CheckStreams()]  # (the answer, on_streams_checked, gives the sample's setpoint)
        if self.offboard:
            return self._offboard_confirmed(t, position_m)
        acts: list[Action] = []
        if t - self._mode_sent_t > MODE_RETRY_S:
            acts.append(RequestOffboard())
            self._mode_sent_t = t
        return [*acts, self._hold_setpoint()]

    def _offboard_confirmed(self, t: float, position_m: tuple[float, float, float]) -> list[Action]:
        acts: list[Action] = [Log(t, "OFFBOARD confirmed")]
        hold = self._hold_setpoint()  # (what this sample streams, decided before the phase changes)
        if self.airborne():
            if self.resumed:
                # after a link loss: hold where telemetry came back, then end as the mission ends (the
                # mission is not resumed)
                self.plan = HoldPlan(self.hold_point, t, max(self.mission.hover_after_s, 2.0))
                acts.append(Log(t, f"airborne: holding at the resume point for {self.plan.t_end - t:.1f} s"))
            else:
                # a vehicle already flying (a pilot took off): the mission starts here
                self.plan = MissionPlan(self.mission, position_m, t, airborne=True)
                acts.append(Log(t, f"airborne at take-over: mission from here; helix from t = "
                                   f"{self.plan.t_helix:.3f} s to {self.plan.t_helix_end:.3f} s"))
            self.phase = MISSION
        elif not self.armed:
            if not self.arm_allowed:
                return [*acts, Log(t, "not arming: the vehicle is disarmed and --arm was not given"), Exit(2)]
            acts += [Arm(), Log(t, "arm requested")]
            self._requested_at = t
            self.phase = ARMING
        else:
            self.phase = ARMING
        return [*acts, hold]

    def _arming(self, t: float, position_m: tuple[float, float, float]) -> list[Action]:
        acts: list[Action] = []
        if self.armed:
            self.phase = LIFTOFF
            self._liftoff = (t, position_m)
            acts.append(Log(t, "armed: lift-off"))
        elif t - self._requested_at > CONFIRM_RETRY_S:
            # accepted (or lost) but the HEARTBEAT does not show it: ask again (the command client
            # drops a repeat while the first is still in flight)
            acts.append(Arm())
            self._requested_at = t
        return [*acts, Setpoint(None, 0.0)]

    def _liftoff_step(self, t: float, position_m: tuple[float, float, float]) -> list[Action]:
        """Open-loop thrust ramp, level, until airborne: the controller must not integrate (ESO,
        adaptation) against the ground's reaction."""
        t0, p0 = self._liftoff
        thrust = min(self.hover_norm * 1.15, self.hover_norm * (0.6 + 0.6 * (t - t0)))
        if position_m[2] - p0[2] > LIFTOFF_HEIGHT_M:
            self.plan = MissionPlan(self.mission, (p0[0], p0[1], position_m[2]), t)
            self.phase = MISSION
            # the estimator too: on the ground its residuals held the ground's reaction (without this,
            # box_ls_track flagged rotors 1 and 2, at 0.49 and 0.54, 0.14-0.36 s after take-off in the
            # lockstep helix flight)
            return [ResetControl(), ResetEstimator(),
                    Log(t, f"airborne: take-off; helix from t = {self.plan.t_helix:.3f} s to "
                           f"{self.plan.t_helix_end:.3f} s"), Setpoint(None, thrust)]
        if t - t0 > LIFTOFF_TIMEOUT_S:
            return [Setpoint(None, thrust), Log(t, f"no lift-off within {LIFTOFF_TIMEOUT_S:g} s: stopping"), Exit(1)]
        return [Setpoint(None, thrust)]

    def _mission(self, t: float) -> list[Action]:
        """The mission, then the hand-over: while landing, keep holding the final point until the
        autopilot shows the new mode (offboard setpoints do nothing outside OFFBOARD; stopping first
        would stall a lockstep SITL on every frame until its wait bound)."""
        handed = not self.armed or self.offboard is False
        if self.phase == LANDING and handed:  # checked on each telemetry sample
            self.phase = DONE
            return [Log(t, "handed to the autopilot: done"), Exit(0)]
        acts: list[Action] = []
        if self.phase == LANDING and t - self._requested_at > CONFIRM_RETRY_S:
            acts.append(HandBack(self.end_mode()))  # the HEARTBEAT does not show the new mode yet: ask again
            self._requested_at = t
        if self.phase not in (MISSION, LANDING):
            return acts
        plan = self.plan
        assert plan is not None
        ph = plan.phase(t)
        if ph == "done" and self.phase == MISSION:
            acts.append(HandBack(self.end_mode()))
            self.phase = LANDING
            self._requested_at = t
        if ph == "helix" and self.mission.helix_start_s is not None and not self._restarted_at_helix:
            # a vehicle held until the helix's fixed start (the SITL's --start reference): what the
            # observers and integrators saw while it could not move must not carry over
            self._restarted_at_helix = True
            acts += [ResetControl(), ResetEstimator(), Log(t, "helix start: controller and estimator restart")]
        return [*acts, Setpoint(plan.reference(t), tracking=ph == "helix")]
