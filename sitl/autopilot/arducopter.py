"""The ArduCopter-like core of the SITL's ArduPilot personality: flight modes, arming
checks, GUIDED_NOGPS setpoints with GUID_OPTIONS and GUID_TIMEOUT, LAND/LOITER/ALT_HOLD for the
hand-back, auto-disarm, around the inner loops of ``ardupilot_control.py``. Pure: every input carries a
sim time, ``step(t, state, dt)`` returns the plant's motor signals. The same interface as the PX4-like
``AutopilotCore`` toward the bridge (armed, nav_state, arm, set_mode, offboard_setpoint, step, events).

Sources (ArduPilot, ArduCopter 4.6): mode numbers ``ArduCopter/mode.h`` (``Mode::Number``); which
modes arm ``Mode::allows_arming`` (LAND and RTL do not; GUIDED and GUIDED_NOGPS from a GCS only);
``ArduCopter/mode_guided.cpp`` ``angle_control_run``: body rates go to the attitude controller's
``input_rate_bf_roll_pitch_yaw`` (integrated into the attitude target it holds:
``ardupilot_attitude.py``), a quaternion to ``input_quaternion``; with GUID_OPTIONS bit 3 the thrust
goes to ``set_throttle_out(thrust, true, ...)`` (angle boost on), without it the field is a climb rate
(0.5 = hold, up to WPNAV_SPEED_UP above, WPNAV_SPEED_DN below: ``handle_message_set_attitude_target``);
after GUID_TIMEOUT without a setpoint the attitude target becomes level at the yaw the vehicle has (4.5.2
on, PR #26407; north before) with zero rates and a zero climb rate on the vertical controller, no mode
change and no horizontal hold; ``Copter::update_throttle_mix``: ATC_THR_MIX_MAX in flight,
ATC_THR_MIX_MIN landed, ATC_THR_MIX_MAN with a manual throttle; ``mode_land.cpp`` disarms once
landed; ``AP_Arming`` pre-arm: with ARMING_CHECK on and no RC, FS_THR_ENABLE != 0 fails ("RC not found"); ``motors.cpp``
``auto_disarm_check`` after DISARM_DELAY on the ground. Angle boost ``get_throttle_boosted``:
1 / cos(tilt) clamped at 0.1, faded out between 84 and 90 deg (10 cos(tilt)).

The loop runs at SCHED_LOOP_RATE (400 Hz: every 2 or 3 ms of a 1 kHz physics step, 400 Hz on average)
on the gyro through INS_GYRO_FILTER's 2nd-order low-pass at the sample rate. The vertical controller is
``AC_PosControl``'s cascade (PSC_POSZ_P, PSC_VELZ_P, the PSC_ACCZ PID around the hover throttle).

Simplified, and said so (docs/design/conformance.md): no jerk-limited kinematic shaping of the
vertical and horizontal targets; LOITER's horizontal loop is a P-P cascade; LOITER/LAND use
ground-truth position (the SITL's EKF is perfect); the spool state machine and the land detector are
reduced (``ardupilot_control.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.rotation import euler_to_quat, quat_to_euler
from companion.vehicle import VehicleModel
from sitl.autopilot.ardupilot_attitude import AttitudeControl
from sitl.autopilot.ardupilot_control import AcPid, LandDetector, MotorsMatrix, slew_throttle_mix, throttle_avg_max
from sitl.autopilot.control import GYRO_STATE, butterworth_lowpass, gyro_filter_step
from sitl.autopilot.core import MAV_SEVERITY_CRITICAL, MAV_SEVERITY_INFO, MAV_SEVERITY_WARNING, Event, Setpoint
from sitl.autopilot.params import ParamStore

COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "CIRCLE": 7,
    "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17,
    "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20, "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23,
    "ZIGZAG": 24, "SYSTEMID": 25, "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28,
}
MODE_NAMES = {v: k for k, v in COPTER_MODES.items()}
IMPLEMENTED = ("STABILIZE", "ALT_HOLD", "LOITER", "LAND", "GUIDED_NOGPS")
NO_ARMING_IN = ("LAND", "RTL", "SMART_RTL", "AUTO_RTL")
GUID_OPTION_SET_ATTITUDE_TARGET_THRUST = 8


@dataclass
class _Target:
    """What a mode asks of the attitude controller this step (internal frames)."""

    rates: tuple[float, float, float] | None = None  # body FLU rad/s (rate input)
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)  # attitude target (when no rates)
    throttle: float = 0.0
    boost: bool = True


class _RatePids:
    """The three AC_PIDs with their parameters (the bridge resets them while the plant is pinned)."""

    def __init__(self) -> None:
        self.axes = (AcPid(), AcPid(), AcPid())

    def set_gains(self, get: Any) -> None:
        for pid, ax in zip(self.axes, ("RLL", "PIT", "YAW"), strict=True):
            pid.set_gains(*(get(f"ATC_RAT_{ax}_{k}") for k in ("P", "I", "D", "FF", "IMAX", "FLTT", "FLTE", "FLTD")))

    def reset(self) -> None:
        for pid in self.axes:
            pid.reset()


@dataclass
class ArduCopterCore:
    vehicle: VehicleModel
    params: ParamStore
    armed: bool = False
    user_mode: str = "STABILIZE"
    nav_state: str = "STABILIZE"
    events: list[Event] = field(default_factory=list)
    outbox: list[tuple[int, str]] = field(default_factory=list)

    # the ArduCopter release: (4, 5, 1) and earlier level at north on GUID_TIMEOUT (PR #26407 came in 4.5.2)
    version: tuple[int, int, int] = (4, 6, 0)

    def __post_init__(self) -> None:
        self.rate = _RatePids()
        self.motors = MotorsMatrix(self.vehicle)
        self.land = LandDetector()
        self.att = AttitudeControl()
        self.accel_z_pid = AcPid()
        self.gyro = [0.0] * GYRO_STATE  # INS_GYRO_FILTER's state (control.gyro_filter_step)
        self._gyro_p: list[float] = []
        self._gyro_dt = 0.0
        self.apply_params()
        self.offboard_t = -math.inf  # last GUIDED setpoint
        self.setpoint: Setpoint | None = None
        self.t = 0.0
        self._state: Any = None
        self.rates_sp = (0.0, 0.0, 0.0)
        self.q_sp = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self.motor_signal = [0.0] * self.motors.n
        self.hold_pos = (0.0, 0.0, 0.0)
        self.landed_since: float | None = None
        self._timed_out = False
        self.level_yaw_rad = 0.0  # the yaw GUIDED_NOGPS levels at after a timeout [rad]
        self.gcs_last_t: float | None = None  # the last HEARTBEAT from SYSID_MYGCS (None: never seen)
        self._dt = 1e-3
        self._last_v: tuple[float, float, float] | None = None  # the velocity a step ago (acceleration)
        self._loop_vz: float | None = None  # the climb rate at the last loop run (AC_PosControl's accel)
        self.pos_z_target: float | None = None  # AC_PosControl's altitude target [m] (None: capture)
        self.throttle_mix = 0.1  # _throttle_rpy_mix
        self.throttle_in = 0.0
        self._next_loop_t = 0.0
        self._last_loop_t: float | None = None
        self.failsafe_gcs = False

    def apply_params(self) -> None:
        p = self.params
        self.rate.set_gains(p.get)
        self.motors.set_params(p.get)
        self.hover = p.get("MOT_THST_HOVER")
        self.att.set_params(p.get)
        self.accel_z_pid.set_gains(p.get("PSC_ACCZ_P"), p.get("PSC_ACCZ_I"), 0.0, 0.0, p.get("PSC_ACCZ_IMAX"), 0.0,
                                   p.get("PSC_ACCZ_FLTE"), 0.0)
        self.loop_period_s = 1.0 / p.get("SCHED_LOOP_RATE")
        self._gyro_p = []

    # -- messages ---------------------------------------------------------------------------

    def _say(self, severity: int, text: str) -> None:
        self.outbox.append((severity, text))

    def _event(self, kind: str, text: str) -> None:
        self.events.append(Event(self.t, kind, text))

    def _deny(self, text: str) -> tuple[bool, str]:
        self._event("denied", text)
        self._say(MAV_SEVERITY_CRITICAL, text)
        return False, text

    def gcs_seen(self, t: float) -> None:
        """A HEARTBEAT from SYSID_MYGCS at sim time t (``GCS_MAVLINK::handle_heartbeat``)."""
        self.gcs_last_t = t
        if self.failsafe_gcs:  # failsafe_gcs_off_event: cleared, the mode stays as the failsafe left it
            self.failsafe_gcs = False
            self._event("failsafe_clear", "GCS heartbeat regained")

    def _gcs_failsafe(self, t: float) -> None:
        """``Copter::failsafe_gcs_check`` (events.cpp): FS_GCS_TIMEOUT without SYSID_MYGCS's HEARTBEAT,
        once one has been seen; FS_GCS_ENABLE 5 and 7 land, 1/3/4/6 return (RTL is not built here:
        LAND, as ArduPilot's RTL-or-land falls back without a position)."""
        action = int(self.params.get("FS_GCS_ENABLE"))
        if action == 0 or self.gcs_last_t is None or self.failsafe_gcs or not self.armed:
            return
        if t - self.gcs_last_t <= self.params.get("FS_GCS_TIMEOUT"):
            return
        self.failsafe_gcs = True
        self._say(MAV_SEVERITY_CRITICAL, "Failsafe: GCS, Land")
        self._event("failsafe", f"GCS heartbeat lost (FS_GCS_ENABLE {action}): LAND")
        if self.nav_state != "LAND":
            self._event("mode", f"{self.nav_state} -> LAND (GCS failsafe)")
            self.nav_state = self.user_mode = "LAND"
            self._vertical_reset()
            if self._state is not None:
                self.hold_pos = self._state.position_m

    def heartbeat_mode(self) -> int:
        return COPTER_MODES[self.nav_state]

    def offboard_setpoint(self, sp: Setpoint) -> None:
        """A SET_ATTITUDE_TARGET: acts in GUIDED_NOGPS only (``GCS_MAVLINK_Copter``: guided modes)."""
        if self.nav_state == "GUIDED_NOGPS":
            self.offboard_t = sp.t
            self.setpoint = sp
            self._timed_out = False

    def reject_setpoint(self, t: float) -> None:
        """An ill-defined SET_ATTITUDE_TARGET (``handle_message_set_attitude_target`` calls
        ``mode_guided.init``): in GUIDED_NOGPS the setpoint is dropped and the vehicle levels and holds
        its altitude, as after GUID_TIMEOUT, until a valid one arrives."""
        if self.nav_state == "GUIDED_NOGPS" and self.setpoint is not None:
            self._event("denied", "SET_ATTITUDE_TARGET ill-defined: guided re-initialised")
            self.setpoint = None
            self._timed_out = False

    def set_mode(self, t: float, number: int) -> tuple[bool, str]:
        """MAV_CMD_DO_SET_MODE with custom_mode = the Copter mode number."""
        self.t = t
        name = MODE_NAMES.get(number)
        if name is None or name not in IMPLEMENTED:
            return self._deny(f"Flight mode change failed: mode {number} not available")
        if name != self.nav_state:
            self._event("mode", f"{self.nav_state} -> {name} (user request)")
            self.nav_state = self.user_mode = name
            self._vertical_reset()
            if self._state is not None:
                self.hold_pos = self._state.position_m
            if name == "GUIDED_NOGPS":
                self.offboard_t = t  # the timeout counts from the mode change (mode_guided.cpp init)
                self.setpoint = None
        return True, name

    def arm(self, t: float, arm: bool, force: bool) -> tuple[bool, str]:
        """MAV_CMD_COMPONENT_ARM_DISARM (2989 in param2 forces, as ArduPilot's magic)."""
        self.t = t
        if not arm:
            if not self.armed:
                return True, "already disarmed"
            if not force and not self.land.landed:
                return self._deny("Disarm refused: not landed")
            self._disarm("external command")
            return True, "disarmed"
        if self.armed:
            return True, "already armed"
        if not force:
            if self.nav_state in NO_ARMING_IN:
                return self._deny("Arm: Mode not armable")
            if self.params.get("ARMING_CHECK") != 0 and self.params.get("FS_THR_ENABLE") != 0:
                return self._deny("PreArm: RC not found")  # no RC on this vehicle (set FS_THR_ENABLE 0)
        self.armed = True
        self.rate.reset()
        self.landed_since = None
        self._event("arm", "armed" + (" (forced)" if force else ""))
        self._say(MAV_SEVERITY_INFO, "Arming motors")
        return True, "armed"

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.rate.reset()
        self._event("disarm", why)
        self._say(MAV_SEVERITY_INFO, "Disarming motors")

    def start_airborne(self, t: float, state: Any, dt: float) -> None:
        """``sitl run --start reference``: armed in the air, holding (LOITER), motors at the trim."""
        self.step(t, state, dt)
        self.arm(t, True, force=True)
        self.land.landed = self.land.maybe_landed = False
        self.nav_state = self.user_mode = "LOITER"
        self.hold_pos = state.position_m
        self.motors.spool = 1.0
        self.motor_signal = list(state.motor_signal)

    # -- the loop -------------------------------------------------------------------------------

    def release_from_stand(self) -> None:
        """The test stand lets go (``sitl run --start reference``): the rate integrators and the
        attitude target restart from the vehicle as it is, the main loop's phase from the release."""
        self.rate.reset()
        if self._state is not None:
            self.att.reset(self._state.attitude_q)
        self._next_loop_t = self.t
        self._last_loop_t = None

    def _vertical_reset(self) -> None:
        """A mode change: AC_PosControl re-initialises at the vehicle's altitude."""
        self.pos_z_target = None
        self.accel_z_pid.reset()

    def _ins_gyro(self, w: Any, dt: float) -> tuple[float, float, float]:
        """The gyro through INS_GYRO_FILTER (``LowPassFilter2pVector3f`` at the sample rate)."""
        if dt != self._gyro_dt or not self._gyro_p:
            b = butterworth_lowpass(1.0 / dt, self.params.get("INS_GYRO_FILTER"))
            self._gyro_p, self._gyro_dt = [*b, 1.0, 1.0, 0.0], dt
        G = self.gyro
        gyro_filter_step(G, self._gyro_p, w, dt)
        return (G[6], G[7], G[8])

    def _loop_due(self, t: float) -> float:
        """The time since the last main-loop run when the scheduler runs it at ``t`` (SCHED_LOOP_RATE
        on the physics clock: every 2 or 3 ms of 1 ms steps for 400 Hz), else 0."""
        if t + 1e-9 < self._next_loop_t:
            return 0.0
        last = self._last_loop_t
        self._last_loop_t = t
        self._next_loop_t = max(self._next_loop_t + self.loop_period_s, t + 0.5 * self.loop_period_s)
        return self.loop_period_s if last is None else t - last

    def step(self, t: float, state: Any, dt: float) -> list[float]:
        """One physics step at sim time t with the (true) vehicle state; returns the plant's motor
        signals (held between main-loop runs)."""
        self.t, self._state = t, state
        if self.params.changed:
            self.params.drain_changes()
            self.apply_params()
        gyro = self._ins_gyro(state.body_rates_rad_s, dt)
        self._gcs_failsafe(t)
        self._land_and_disarm(t, state, dt)
        if not self.armed:
            self.rate.reset()
            self.att.reset(state.attitude_q)
            self.thrust_sp = 0.0
            self.motor_signal = self.motors.output(False, 0.0, 0.0, 0.0, 0.0, dt)
            return self.motor_signal
        dt_loop = self._loop_due(t)
        if dt_loop <= 0.0:
            return self.motor_signal
        self._dt = dt_loop
        self._run_loop(t, state, gyro, dt_loop)
        return self.motor_signal

    def _run_loop(self, t: float, state: Any, gyro: tuple[float, float, float], dt: float) -> None:
        """One main loop: the mode's targets, the attitude controller, the rate PIDs, the mixer."""
        tgt = self._mode_target(t, state)
        if self.land.landed:  # make_safe_ground_handling: the targets follow the vehicle on the ground
            self.att.reset(state.attitude_q)
        elif tgt.rates is not None:
            self.att.input_rate_bf(tgt.rates, dt)
        else:
            self.att.input_quaternion(tgt.q, dt)
        sp = self.att.run_quat(state.attitude_q, gyro, dt)
        self.rates_sp = sp
        self.q_sp = self.att.q_target
        m = self.motors
        # FLU -> FRD: roll as is, pitch and yaw change sign
        roll = self.rate.axes[0].update(sp[0], gyro[0], dt, m.limit_rp)
        pitch = self.rate.axes[1].update(-sp[1], -gyro[1], dt, m.limit_rp)
        yaw = self.rate.axes[2].update(-sp[2], -gyro[2], dt, m.limit_yaw)
        throttle = tgt.throttle
        if tgt.boost and self.params.get("ATC_ANGLE_BOOST"):
            throttle = _boosted(throttle, state.attitude_q)
        self.thrust_sp = throttle
        self._update_throttle_mix(dt, tgt.throttle)
        avg_max = throttle_avg_max(max(tgt.throttle, throttle), self.throttle_mix, self.hover)
        self.motor_signal = m.output(True, roll, pitch, yaw, throttle, dt, avg_max)

    def _update_throttle_mix(self, dt: float, throttle_in: float) -> None:
        """``Copter::update_throttle_mix`` and the slew of ``update_throttle_rpy_mix``: attitude over
        throttle in flight (ATC_THR_MIX_MAX; the vertical controller taken as healthy), throttle first
        on the ground (MIN), ATC_THR_MIX_MAN where the throttle is manual (STABILIZE)."""
        p = self.params
        if self.land.landed:
            desired = p.get("ATC_THR_MIX_MIN")
        elif self.nav_state == "STABILIZE":
            desired = p.get("ATC_THR_MIX_MAN")
        elif self.nav_state == "LAND":
            desired = p.get("ATC_THR_MIX_MIN")  # landing with a descent demanded: throttle first
        else:
            desired = p.get("ATC_THR_MIX_MAX")
        self.throttle_mix = slew_throttle_mix(self.throttle_mix, desired, dt, throttle_in, self.motors.throttle_out,
                                              self.hover)

    def _mode_target(self, t: float, s: Any) -> _Target:
        mode = self.nav_state
        if mode == "GUIDED_NOGPS":
            return self._guided(t, s)
        if mode == "STABILIZE":  # no pilot: level, zero throttle (the motors idle)
            return _Target(q=(1.0, 0.0, 0.0, 0.0), throttle=0.0)
        if mode == "LAND":
            return self._position_hold(s, climb_m_s=-self.params.get("LAND_SPEED") / 100.0, horizontal=True)
        return self._position_hold(s, climb_m_s=None, horizontal=mode == "LOITER")

    def _guided(self, t: float, s: Any) -> _Target:
        """``ModeGuided::angle_control_run`` for GUIDED_NOGPS."""
        sp = self.setpoint
        if t - self.offboard_t > self.params.get("GUID_TIMEOUT") or sp is None:
            if not self._timed_out and sp is not None:
                self._say(MAV_SEVERITY_WARNING, "Guided: setpoint timeout, levelling")
                self._event("failsafe", "GUID_TIMEOUT: level, zero climb rate")
            if not self._timed_out:
                # 4.5.2 on (PR #26407): level at the yaw it has; before it, attitude_quat.initialise() (north)
                self.level_yaw_rad = quat_to_euler(s.attitude_q)[2] if self.version >= (4, 5, 2) else 0.0
            self._timed_out = sp is not None
            return self._position_hold(s, climb_m_s=0.0, horizontal=False, hold_yaw_rad=self.level_yaw_rad)
        use_thrust = int(self.params.get("GUID_OPTIONS")) & GUID_OPTION_SET_ATTITUDE_TARGET_THRUST
        if not use_thrust:  # the field is a climb rate: 0.5 holds, up to WPNAV_SPEED_UP / _DN either side
            thr = min(1.0, max(0.0, sp.thrust))
            if thr >= 0.5:
                climb = (thr - 0.5) * 2.0 * self.params.get("WPNAV_SPEED_UP") / 100.0
            else:
                climb = (thr - 0.5) * 2.0 * self.params.get("WPNAV_SPEED_DN") / 100.0
            throttle = self._position_hold(s, climb_m_s=climb, horizontal=False).throttle
        else:
            throttle = sp.thrust
        if sp.kind == "rates":
            r = sp.rates
            return _Target(rates=(r[0], r[1], 0.0 if math.isnan(r[2]) else r[2]), throttle=throttle)
        return _Target(q=sp.q, throttle=throttle)

    def _position_hold(self, s: Any, climb_m_s: float | None, horizontal: bool,
                       hold_yaw_rad: float | None = None) -> _Target:
        """AC_PosControl's vertical cascade (the altitude target held, or moved by ``climb_m_s``) and,
        with ``horizontal``, a P-P horizontal hold on ground truth; the throttle carries angle boost."""
        g = self.vehicle.gravity_m_s2
        pos, vel = s.position_m, s.velocity_m_s
        throttle = self._vertical(pos[2], vel[2], climb_m_s)
        ax = ay = 0.0
        if horizontal:
            ax = 1.0 * (max(-2.0, min(2.0, 1.0 * (self.hold_pos[0] - pos[0]))) - vel[0])
            ay = 1.0 * (max(-2.0, min(2.0, 1.0 * (self.hold_pos[1] - pos[1]))) - vel[1])
        tilt = math.radians(30.0)
        nxy = math.hypot(ax, ay)
        if nxy > g * math.tan(tilt):
            ax, ay = ax * g * math.tan(tilt) / nxy, ay * g * math.tan(tilt) / nxy
        yaw = quat_to_euler(s.attitude_q)[2] if hold_yaw_rad is None else hold_yaw_rad
        n = math.sqrt(ax * ax + ay * ay + g * g)
        cy, sy = math.cos(yaw), math.sin(yaw)
        phi = math.asin(max(-1.0, min(1.0, (ax * sy - ay * cy) / n)))
        theta = math.atan2(ax * cy + ay * sy, g)
        landed_idle = self.land.landed and (climb_m_s is not None and climb_m_s <= 0.0)
        return _Target(q=euler_to_quat(phi, theta, yaw), throttle=0.0 if landed_idle else throttle, boost=True)

    def _vertical(self, z: float, vz: float, climb_m_s: float | None) -> float:
        """``AC_PosControl::update_z_controller`` in SI units where ArduPilot works in cm: the altitude
        target (moved by the climb rate), PSC_POSZ_P to a climb rate (plus the demanded one), PSC_VELZ_P
        to an acceleration, the PSC_ACCZ PID on the measured acceleration in cm/s/s, x 0.001, around
        MOT_THST_HOVER. Without kinematic (jerk-limited) shaping of the target."""
        p, dt = self.params, self._dt
        if self.pos_z_target is None:
            self.pos_z_target = z
        climb = 0.0 if climb_m_s is None else climb_m_s
        self.pos_z_target += climb * dt
        vel_target = climb + p.get("PSC_POSZ_P") * (self.pos_z_target - z)
        vel_target = max(-p.get("WPNAV_SPEED_DN") / 100.0, min(p.get("WPNAV_SPEED_UP") / 100.0, vel_target))
        accel_target = p.get("PSC_VELZ_P") * (vel_target - vz)
        accel_meas = 0.0 if self._loop_vz is None or dt <= 0.0 else (vz - self._loop_vz) / dt
        self._loop_vz = vz
        m = self.motors
        limited = m.throttle_lower or m.throttle_upper
        out = self.accel_z_pid.update(100.0 * accel_target, 100.0 * accel_meas, dt, limited)
        return min(1.0, max(0.0, out * 0.001 + self.hover))

    def _land_and_disarm(self, t: float, s: Any, dt: float) -> None:
        m = self.motors
        a = self._last_v if self._last_v is not None else s.velocity_m_s
        acc = math.sqrt(sum(((s.velocity_m_s[i] - a[i]) / dt) ** 2 for i in range(3))) if dt > 0 else 0.0
        self._last_v = s.velocity_m_s
        was = self.land.landed
        # the motors at their low limit: the mixer's throttle_lower, or the throttle under a quarter of
        # hover (AC_PosControl's output floor, where the descent demand pins it on the ground)
        low = m.throttle_lower or m.throttle_out <= 0.25 * self.hover
        self.land.update(self.armed, low, self.thrust_sp, self.hover,
                         s.velocity_m_s[2], acc, dt)
        if not self.armed:
            return
        if self.land.landed and not was:
            self._event("landed", "land complete")
            if self.nav_state == "LAND":
                self._disarm("landed (LAND)")
                return
        if self.land.landed:
            self.landed_since = t if self.landed_since is None else self.landed_since
            delay = self.params.get("DISARM_DELAY")
            if delay > 0 and t - self.landed_since >= delay and self.thrust_sp <= 0.0:
                self._disarm("auto-disarm after landing")
        else:
            self.landed_since = None


def _boosted(throttle: float, q: tuple[float, float, float, float]) -> float:
    """``get_throttle_boosted``: throttle / cos(tilt) (clamped at 0.1), faded out near 90 deg."""
    x, y = q[1], q[2]
    cos_tilt = 1.0 - 2.0 * (x * x + y * y)  # body z . world z
    inverted = min(1.0, max(0.0, 10.0 * cos_tilt))
    return throttle * inverted / min(1.0, max(0.1, cos_tilt))
