"""The ArduCopter-like core of the SITL's ArduPilot personality: flight modes, arming
checks, GUIDED_NOGPS setpoints with GUID_OPTIONS and GUID_TIMEOUT, LAND/LOITER/ALT_HOLD for the
hand-back, auto-disarm, around the inner loops of ``ardupilot_control.py``. Pure: every input carries a
sim time, ``step(t, state, dt)`` returns the plant's motor signals. The same interface as the PX4-like
``AutopilotCore`` toward the bridge (armed, nav_state, arm, set_mode, offboard_setpoint, step, events).

Sources (ArduPilot, ArduCopter 4.6): mode numbers ``ArduCopter/mode.h`` (``Mode::Number``); which
modes arm ``Mode::allows_arming`` (LAND and RTL do not; GUIDED and GUIDED_NOGPS from a GCS only);
``ArduCopter/mode_guided.cpp`` ``angle_control_run``: with GUID_OPTIONS bit 3 the thrust goes to
``set_throttle_out(thrust, true, ...)`` (angle boost on), without it the field is a climb rate
(0.5 = hold); after GUID_TIMEOUT without a setpoint the attitude target becomes level (the identity
quaternion: yaw north too) with zero rates and a zero climb rate on the vertical controller, no mode
change and no horizontal hold; ``mode_land.cpp`` disarms once landed; ``AP_Arming`` pre-arm: with
ARMING_CHECK on and no RC, FS_THR_ENABLE != 0 fails ("RC not found"); ``motors.cpp``
``auto_disarm_check`` after DISARM_DELAY on the ground. Angle boost ``get_throttle_boosted``:
1 / cos(tilt) clamped at 0.1, faded out between 84 and 90 deg (10 cos(tilt)).

Simplified, and said so: the loops run at the physics rate (1 kHz) instead of SCHED_LOOP_RATE; the
angle controller is a P law on the reduced attitude error (PX4's form, ATC_ANG_*_P) rather than
ArduPilot's sqrt controller; LOITER/LAND use ground-truth position (the SITL's EKF is perfect).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.rotation import euler_to_quat, quat_to_euler
from companion.vehicle import VehicleModel
from sitl.autopilot.ardupilot_control import AcPid, LandDetector, MotorsMatrix, shape_rate
from sitl.autopilot.control import attitude_rates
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

    def __post_init__(self) -> None:
        self.rate = _RatePids()
        self.motors = MotorsMatrix(self.vehicle)
        self.land = LandDetector()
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
        self._vz_int = 0.0  # the vertical velocity loop's integral [m/s/s]
        self._dt = 1e-3
        self._last_v: tuple[float, float, float] | None = None  # the velocity a step ago (acceleration)
        self.failsafe_gcs = False

    def apply_params(self) -> None:
        p = self.params
        self.rate.set_gains(p.get)
        self.motors.set_params(p.get)
        self.accel_max = tuple(math.radians(p.get(n) / 100.0) for n in ("ATC_ACCEL_R_MAX", "ATC_ACCEL_P_MAX",
                                                                         "ATC_ACCEL_Y_MAX"))
        self.rate_cap = tuple(math.radians(p.get(n)) for n in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"))
        self.angle_p = (p.get("ATC_ANG_RLL_P"), p.get("ATC_ANG_PIT_P"), p.get("ATC_ANG_YAW_P"))
        self.hover = p.get("MOT_THST_HOVER")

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
            self._vz_int = 0.0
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
            self._vz_int = 0.0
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

    def step(self, t: float, state: Any, dt: float) -> list[float]:
        """One loop at sim time t with the (true) vehicle state; returns the plant's motor signals."""
        self.t, self._state, self._dt = t, state, dt
        if self.params.changed:
            self.params.drain_changes()
            self.apply_params()
        self._gcs_failsafe(t)
        self._land_and_disarm(t, state, dt)
        if not self.armed:
            self.rate.reset()
            self.thrust_sp = 0.0
            self.motor_signal = self.motors.output(False, 0.0, 0.0, 0.0, 0.0, dt)
            return self.motor_signal
        tgt = self._mode_target(t, state)
        w = state.body_rates_rad_s
        if tgt.rates is None:
            tgt.rates = attitude_rates(state.attitude_q, tgt.q, self.angle_p, 1.0, (10.0, 10.0, 10.0))
        sp = tuple(shape_rate(self.rates_sp[i], tgt.rates[i], self.accel_max[i], self.rate_cap[i], dt)
                   for i in range(3))
        self.rates_sp = (sp[0], sp[1], sp[2])
        self.q_sp = tgt.q
        m = self.motors
        # FLU -> FRD: roll as is, pitch and yaw change sign
        limit_rp, limit_y = m.limit_rp, m.limit_yaw
        roll = self.rate.axes[0].update(sp[0], w[0], dt, limit_rp)
        pitch = self.rate.axes[1].update(-sp[1], -w[1], dt, limit_rp)
        yaw = self.rate.axes[2].update(-sp[2], -w[2], dt, limit_y)
        throttle = tgt.throttle
        if tgt.boost and self.params.get("ATC_ANGLE_BOOST"):
            throttle = _boosted(throttle, state.attitude_q)
        self.thrust_sp = throttle
        self.motor_signal = m.output(True, roll, pitch, yaw, throttle, dt)
        return self.motor_signal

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
                # ModeGuided::angle_control_run (4.5.2 on, PR #26407): level at the yaw it has, not north
                self.level_yaw_rad = quat_to_euler(s.attitude_q)[2]
            self._timed_out = sp is not None
            return self._position_hold(s, climb_m_s=0.0, horizontal=False, hold_yaw_rad=self.level_yaw_rad)
        use_thrust = int(self.params.get("GUID_OPTIONS")) & GUID_OPTION_SET_ATTITUDE_TARGET_THRUST
        if not use_thrust:  # the field is a climb rate: 0.5 holds, 0 / 1 = full descent / climb
            climb = (sp.thrust - 0.5) * 2.0 * (self.params.get("PILOT_SPEED_UP") / 100.0)
            tgt = self._position_hold(s, climb_m_s=climb, horizontal=False)
            throttle = tgt.throttle
        else:
            throttle = sp.thrust
        if sp.kind == "rates":
            r = sp.rates
            return _Target(rates=(r[0], r[1], 0.0 if math.isnan(r[2]) else r[2]), throttle=throttle)
        return _Target(q=sp.q, throttle=throttle)

    def _position_hold(self, s: Any, climb_m_s: float | None, horizontal: bool,
                       hold_yaw_rad: float | None = None) -> _Target:
        """Altitude (and position) hold by a P-P cascade on ground truth; ``climb_m_s`` None holds the
        altitude captured at the mode change."""
        g = self.vehicle.gravity_m_s2
        pos, vel = s.position_m, s.velocity_m_s
        ax = ay = 0.0
        if horizontal:
            ax = 1.0 * (max(-2.0, min(2.0, 1.0 * (self.hold_pos[0] - pos[0]))) - vel[0])
            ay = 1.0 * (max(-2.0, min(2.0, 1.0 * (self.hold_pos[1] - pos[1]))) - vel[1])
        vz_sp = climb_m_s if climb_m_s is not None else max(-1.0, min(1.0, self.hold_pos[2] - pos[2]))
        # PI on the climb rate (AC_PosControl's vertical velocity loop has an I term): on the ground the
        # descent demand winds the throttle down, which the land detector needs (motors at their low limit)
        ev = vz_sp - vel[2]
        self._vz_int = min(0.5 * g, max(-g, self._vz_int + 2.0 * ev * self._dt))
        az = 3.0 * ev + self._vz_int
        fz = max(0.2 * g, az + g)
        tilt = math.radians(30.0)
        nxy = math.hypot(ax, ay)
        if nxy > fz * math.tan(tilt):
            ax, ay = ax * fz * math.tan(tilt) / nxy, ay * fz * math.tan(tilt) / nxy
        yaw = quat_to_euler(s.attitude_q)[2] if hold_yaw_rad is None else hold_yaw_rad
        n = math.sqrt(ax * ax + ay * ay + fz * fz)
        cy, sy = math.cos(yaw), math.sin(yaw)
        phi = math.asin(max(-1.0, min(1.0, (ax * sy - ay * cy) / n)))
        theta = math.atan2(ax * cy + ay * sy, fz)
        landed_idle = self.land.landed and (climb_m_s is not None and climb_m_s <= 0.0)
        throttle = 0.0 if landed_idle else min(1.0, self.hover * n / g)
        return _Target(q=euler_to_quat(phi, theta, yaw), throttle=throttle, boost=False)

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
