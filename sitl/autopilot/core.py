"""The PX4-like autopilot core: commander (modes, arming, offboard signal and failsafe,
auto-disarm), the autopilot's own hold/land position control, and the inner loops of
``control.py``. Pure: every input carries a sim time, ``step(t, state, dt)`` returns the motor
signals; no sockets, no clocks. The bridge decodes MAVLink into the calls below and encodes the
state it reads back (``heartbeat_mode``, ``statustext`` outbox, ``events``).

Sources (see docs/design/px4_core.md): custom_mode layout ``px4_custom_mode.h`` (7.5); mode requirements and
arming in a mode ``mode_requirements.cpp`` (7.1); offboard signal ``offboardCheck.cpp`` (7.2);
offboard loss ``failsafe.cpp`` with COM_OBL_RC_ACT and no Hold delay (7.3): PX4 v1.15/v1.16's
``checkModeFallback`` falls through to RTL when the chosen fallback needs manual control and there is
none (``modeCanRun`` then counts ``mode_req_manual_control``), and ``ModeChecks`` refuses a switch to
such a mode ("No manual control input"); RTL climbs to RTL_RETURN_ALT above home first, returns,
then lands (``rtl.cpp``, ``rtl_direct.cpp``); auto-disarm
``Commander.cpp handleAutoDisarm`` (6.3); rate-setpoint publication only in OFFBOARD and
THROTTLE_IGNORE not counting as proof of life (5, docs/design/mavlink.md 1.1).

The core never learns about plant faults (as on a real vehicle).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from companion.jit import law
from companion.rotation import euler_to_quat, quat_to_euler
from companion.vehicle import VehicleModel
from sitl.autopilot.control import (
    GYRO_STATE,
    LandDetector,
    Mixer,
    RateControl,
    attitude_rates,
    gyro_filter_step,
    gyro_path_params,
    rate_loop_due,
    yaw_torque_lowpass,
)
from sitl.autopilot.params import ParamStore

# PX4 main modes and AUTO sub modes
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = 1, 2, 3, 4, 5, 6, 7
SUB_READY, SUB_TAKEOFF, SUB_LOITER, SUB_MISSION, SUB_RTL, SUB_LAND = 1, 2, 3, 4, 5, 6

# nav states we implement -> (main mode, sub mode) as HEARTBEAT shows them
NAV_MODES: dict[str, tuple[int, int]] = {
    "OFFBOARD": (MAIN_OFFBOARD, 0),
    "POSCTL": (MAIN_POSCTL, 0),
    "ALTCTL": (MAIN_ALTCTL, 0),
    "STAB": (MAIN_STABILIZED, 0),
    "AUTO_LOITER": (MAIN_AUTO, SUB_LOITER),
    "AUTO_RTL": (MAIN_AUTO, SUB_RTL),
    "AUTO_LAND": (MAIN_AUTO, SUB_LAND),
    "TERMINATION": (MAIN_MANUAL, 0),  # PX4 reports termination as MANUAL
}
NO_ARMING_IN = ("AUTO_LAND", "AUTO_RTL", "TERMINATION")
# COM_OBL_RC_ACT -> action
OBL_ACTIONS = {0: "POSCTL", 1: "ALTCTL", 2: "STAB", 3: "AUTO_RTL", 4: "AUTO_LAND", 5: "AUTO_LOITER",
               6: "TERMINATION", 7: "DISARM"}
# the modes that need manual control (mode_requirements.cpp: mode_req_manual_control), and how PX4's
# events name them
MANUAL_MODES = {"POSCTL": "Position control", "ALTCTL": "Altitude control", "STAB": "Stabilized"}
RC_IN_MODE_DISABLED = 4  # COM_RC_IN_MODE: stick input disabled

MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 2, 4, 6


@law
def auto_disarm_due(landed: bool, taken_off: bool, landed_since: float, t: float, armed_t: float,
                    disarm_land_s: float, disarm_prflt_s: float) -> tuple[bool, float, bool]:
    """Commander's auto-disarm of an armed vehicle (docs/design/px4_core.md 6.3, ``Commander.cpp handleAutoDisarm``):
    (taken off, landed since [s] or NaN, disarm now) from the land detector's verdict at t [s]."""
    if not landed:
        return True, math.nan, False
    if taken_off:
        if landed_since != landed_since:
            landed_since = t
        return True, landed_since, disarm_land_s > 0 and t - landed_since >= disarm_land_s
    return False, landed_since, disarm_prflt_s > 0 and t - armed_t >= disarm_prflt_s


def encode_custom_mode(main: int, sub: int) -> int:
    return (main << 16) | (sub << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def nav_state_for(main: int, sub: int) -> str | None:
    for name, (m, s) in NAV_MODES.items():
        if name == "TERMINATION":
            continue
        if m == main and (s == sub or (m != MAIN_AUTO and sub == 0)):
            return name
    if main == MAIN_AUTO and sub == SUB_LOITER:
        return "AUTO_LOITER"
    return None


@dataclass
class Setpoint:
    """An offboard setpoint, internal frames: kind 'rates' (FLU rad/s), 'attitude' (quaternion
    body FLU -> world z-up) or 'torque' (normalized FLU torques); thrust normalized 0..1."""

    t: float
    kind: str
    thrust: float
    rates: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    torque: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rate: float = math.nan


@dataclass
class Event:
    t: float
    kind: str  # "mode", "arm", "disarm", "failsafe", "failsafe_clear", "denied"
    text: str


@dataclass
class AutopilotCore:
    vehicle: VehicleModel
    params: ParamStore
    armed: bool = False
    user_mode: str = "AUTO_LOITER"
    nav_state: str = "AUTO_LOITER"
    events: list[Event] = field(default_factory=list)
    outbox: list[tuple[int, str]] = field(default_factory=list)  # STATUSTEXT (severity, text)
    # the rate loop + mixer compiled (sitl/autopilot/compiled.py, the same laws): None = when numba is
    # installed and AM_NO_JIT is unset
    compiled: bool | None = None

    def __post_init__(self) -> None:
        self.rate = RateControl()
        self.mixer = Mixer(self.vehicle)
        self.land = LandDetector()
        self._inner: Any = None
        self.apply_params()
        from companion import jit

        if self.compiled or (self.compiled is None and jit.available()):
            from sitl.autopilot.compiled import CompiledInnerLoop

            self._inner = CompiledInnerLoop(self.rate, self.mixer)
        self.offboard_t = -math.inf  # last proof of life
        self.manual_t = -math.inf  # last MANUAL_CONTROL (sticks); the SITL itself has none
        self.rtl_phase = "climb"
        self.rtl_alt = 0.0  # the altitude RTL returns at [m, world z]
        self.setpoint: Setpoint | None = None
        self.armed_t = 0.0
        self.taken_off = False
        self.landed_since: float | None = None
        self.hold_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.home: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.hold_idle = True
        self.hold_yaw = 0.0
        self.rates_sp = (0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        self.q_sp = (1.0, 0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.motor_rel = [0.0, 0.0, 0.0, 0.0]
        self.motor_signal = [0.0, 0.0, 0.0, 0.0]
        # the gyro path's state (control.gyro_filter_step): a list, which CPython indexes 3x faster than
        # an array; the compiled inner loop gets its yaw low-pass slot through _inner_g
        self.gyro = [0.0] * GYRO_STATE
        self._inner_g = np.zeros(GYRO_STATE)
        self._gyro_p: list[float] = []
        self._gyro_dt = 0.0
        self._sp_seen: Setpoint | None = None
        self._state: Any = None
        self.t = 0.0

    # -- parameters ---------------------------------------------------------------------------

    def apply_params(self) -> None:
        self.rate.set_gains(self.params)
        self.land.set_params(self.params)
        p0 = self.params
        self.of_loss_t = p0.get("COM_OF_LOSS_T")
        self.obl_action = OBL_ACTIONS.get(int(p0.get("COM_OBL_RC_ACT")), "POSCTL")
        self.rc_in_mode = int(p0.get("COM_RC_IN_MODE"))
        self.rc_loss_t = p0.get("COM_RC_LOSS_T")
        self.rtl_return_alt = p0.get("RTL_RETURN_ALT")
        self.disarm_land = p0.get("COM_DISARM_LAND")
        self.disarm_prflt = p0.get("COM_DISARM_PRFLT")
        self.yaw_weight = p0.get("MC_YAW_WEIGHT")
        self.mixer.thr_fac = self.params.get("THR_MDL_FAC")
        p = self.params
        self.att_gains = (p.get("MC_ROLL_P"), p.get("MC_PITCH_P"), p.get("MC_YAW_P"))
        self.rate_max = tuple(math.radians(p.get(n)) for n in ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX",
                                                                "MC_YAWRATE_MAX"))
        if self._inner is not None:
            self._inner.refresh()

    # -- messages from the link (already in internal frames) ----------------------------------

    def _say(self, severity: int, text: str) -> None:
        self.outbox.append((severity, text))

    def _event(self, kind: str, text: str) -> None:
        self.events.append(Event(self.t, kind, text))

    def offboard_setpoint(self, sp: Setpoint) -> None:
        """Proof of life for every setpoint that carries thrust (PX4 PR #27627); the setpoint itself
        acts only while in OFFBOARD (``vehicle_rates_setpoint`` is published only there)."""
        self.offboard_t = sp.t
        self.setpoint = sp

    def offboard_signal(self, t: float) -> bool:
        return t - self.offboard_t < self.of_loss_t

    def manual_control(self, t: float) -> None:
        """A MANUAL_CONTROL message (a joystick over MAVLink) arrived at ``t``."""
        self.manual_t = t

    def manual_control_ok(self, t: float) -> bool:
        """Manual control present: stick input enabled and a MANUAL_CONTROL within COM_RC_LOSS_T."""
        return self.rc_in_mode != RC_IN_MODE_DISABLED and t - self.manual_t <= self.rc_loss_t

    def offboard_loss_mode(self, t: float) -> str:
        """The mode an offboard loss falls back to: COM_OBL_RC_ACT, unless that mode needs manual
        control and there is none, when PX4 v1.15/v1.16 falls through to RTL."""
        action = self.obl_action
        if action in MANUAL_MODES and not self.manual_control_ok(t):
            return "AUTO_RTL"
        return action

    def arm(self, t: float, arm: bool, force: bool) -> tuple[bool, str]:
        """MAV_CMD_COMPONENT_ARM_DISARM. Returns (accepted, reason)."""
        self.t = t
        if arm:
            if self.armed:
                return True, "already armed"
            if not force:
                if self.nav_state in NO_ARMING_IN:
                    return self._deny("Arming denied: not possible in this flight mode")
                if self.nav_state == "OFFBOARD" and not self.offboard_signal(t):
                    return self._deny("Arming denied: no offboard signal")
                if self._state is not None and not self.land.landed:
                    return self._deny("Arming denied: vehicle not landed")
            self.armed = True
            self.armed_t = t
            if self._state is not None:
                self.home = self._state.position_m
            self.taken_off = False
            self.landed_since = None
            self.rate.reset()
            self._capture_hold()
            self._event("arm", "armed" + (" (forced)" if force else ""))
            self._say(MAV_SEVERITY_INFO, "Armed by external command")
            return True, "armed"
        if not self.armed:
            return True, "already disarmed"
        if not force and not self.land.landed:
            return self._deny("Disarming denied: not landed")
        self._disarm("external command" + (" (forced)" if force else ""))
        return True, "disarmed"

    def start_airborne(self, t: float, state: Any, dt: float) -> None:
        """A sim-only start (``sitl run --start reference``): armed and flying, as after a pilot's
        take-off, holding where the vehicle is, the land detector saying 'in air', the motor outputs
        at the vehicle's trim."""
        self.step(t, state, dt)  # the core sees the state before it arms
        self.arm(t, True, force=True)
        land = self.land
        land.landed = land.maybe_landed = land.ground_contact = False
        self.taken_off = True
        self._capture_hold()
        self.motor_signal = list(state.motor_signal)

    def _deny(self, text: str) -> tuple[bool, str]:
        self._say(MAV_SEVERITY_CRITICAL, text)
        self._event("denied", text)
        return False, text

    def _disarm(self, why: str) -> None:
        self.armed = False
        self.rate.reset()
        self._event("disarm", f"disarmed: {why}")
        self._say(MAV_SEVERITY_INFO, f"Disarmed by {why}")

    def set_mode(self, t: float, main: int, sub: int) -> tuple[bool, str]:
        """MAV_CMD_DO_SET_MODE with PX4 custom main/sub mode."""
        self.t = t
        nav = nav_state_for(main, sub)
        if nav is None:
            return self._deny(f"Mode change denied: mode {main}.{sub} not supported")
        if nav == "OFFBOARD" and not self.offboard_signal(t):
            return self._deny("Switching to Offboard is currently not available: no offboard signal")
        if nav in MANUAL_MODES and not self.manual_control_ok(t):
            return self._deny(f"Switching to mode '{MANUAL_MODES[nav]}' is currently not possible: "
                              "No manual control input")
        if nav != self.user_mode:
            self.user_mode = nav
            self._enter(nav, "user request")
        return True, nav

    def _enter(self, nav: str, why: str) -> None:
        if nav == self.nav_state:
            return
        old = self.nav_state
        self.nav_state = nav
        if nav in ("POSCTL", "ALTCTL", "AUTO_LOITER", "AUTO_LAND", "AUTO_RTL", "STAB"):
            self._capture_hold()
        if nav == "AUTO_RTL":
            self.rtl_phase = "climb"
            z = self._state.position_m[2] if self._state is not None else self.home[2]
            self.rtl_alt = max(z, self.home[2] + self.rtl_return_alt)
        self._event("mode", f"{old} -> {nav} ({why})")

    def _capture_hold(self) -> None:
        # PX4 loiter.cpp: activated while landed -> idle setpoint, not a hover on the ground
        self.hold_idle = self.land.landed
        s = self._state
        if s is not None:
            self.hold_pos = s.position_m
            self.hold_yaw = quat_to_euler(s.attitude_q)[2]

    def heartbeat_mode(self) -> tuple[int, int]:
        return NAV_MODES[self.nav_state]

    # -- the loop ------------------------------------------------------------------------------

    def _commander(self, t: float) -> None:
        # offboard loss is a mode fallback, no Hold delay; re-evaluated each cycle (docs/design/px4_core.md 7.3)
        if self.armed and self.user_mode == "OFFBOARD":
            if not self.offboard_signal(t):
                action = self.offboard_loss_mode(t)
                if self.nav_state == "OFFBOARD":
                    why = ("No offboard signal, No manual control input" if action != self.obl_action
                           else "No offboard signal")
                    self._event("failsafe", f"offboard signal lost: {action}")
                    self._say(MAV_SEVERITY_WARNING, f"Failsafe activated: switching to {action} ({why})")
                    if action == "DISARM":
                        self._disarm("failsafe")
                        self.nav_state = self.user_mode
                        return
                    self._enter(action, "offboard signal lost")
            elif self.nav_state != "OFFBOARD":
                self._event("failsafe_clear", "offboard signal regained")
                self._enter("OFFBOARD", "offboard signal regained")
        elif self.nav_state != self.user_mode and not self.armed:
            self.nav_state = self.user_mode
        # auto-disarm (docs/design/px4_core.md 6.3)
        if self.armed:
            since = math.nan if self.landed_since is None else self.landed_since
            taken_off, since, due = auto_disarm_due(self.land.landed, self.taken_off, since, t, self.armed_t,
                                                    self.disarm_land, self.disarm_prflt)
            self.taken_off, self.landed_since = taken_off, None if since != since else since
            if due:
                self._disarm("auto-disarm after landing" if taken_off else "auto-disarm: no take-off")

    def release_from_stand(self) -> None:
        """The test stand lets go (``sitl run --start reference``): the rate integrator and the yaw
        torque low-pass, wound up against a plant that could not move, restart from zero, and the rate
        loop's phase from the release, as a flight in process starts."""
        self.rate.reset()
        self.gyro[16] = self.gyro[17] = 0.0

    def gyro_params(self, dt: float) -> list[float]:
        """The gyro path's parameters for a gyro sampled every ``dt`` (cached per dt and parameter set)."""
        if dt != self._gyro_dt or not self._gyro_p:
            self._gyro_p, self._gyro_dt = gyro_path_params(self.params, dt), dt
        return self._gyro_p

    @property
    def rate_loop_steps(self) -> int:
        """Gyro samples (physics steps) per rate-loop run."""
        return int(self._gyro_p[6]) if self._gyro_p else 1

    def step(self, t: float, state: Any, dt: float) -> list[float]:
        """One gyro sample at sim time t with the (true) vehicle state; returns the motor signals.

        The gyro goes through PX4's filters every sample; the controllers and the mixer run when the
        gyro publishes (every ``rate_loop_steps`` samples: IMU_GYRO_RATEMAX), the outputs held between."""
        self.t = t
        self._state = state
        if self.params.changed:
            self.params.drain_changes()
            self.apply_params()
            self._gyro_p = []
        G, GP = self.gyro, self.gyro_params(dt)
        gyro_filter_step(G, GP, state.body_rates_rad_s, dt)
        w = (G[6], G[7], G[8])
        self._commander(t)
        vz = state.velocity_m_s[2]
        vxy = math.hypot(state.velocity_m_s[0], state.velocity_m_s[1])
        self.land.update(self.armed, vz, vxy, math.hypot(w[0], w[1]), self.thrust_sp,
                         self.nav_state not in ("OFFBOARD", "STAB", "TERMINATION"), dt)
        if not self.armed or self.nav_state == "TERMINATION":
            self.rate.reset()
            G[16] = G[17] = 0.0
            self.thrust_sp = 0.0
            self.motor_rel = [0.0, 0.0, 0.0, 0.0]
            self.motor_signal = [0.0, 0.0, 0.0, 0.0]
            return self.motor_signal
        if not rate_loop_due(G, GP):
            return self.motor_signal
        self._control(state, w, (G[12], G[13], G[14]), GP[6] * dt, GP[7])
        return self.motor_signal

    def _control(self, state: Any, w: tuple[float, float, float], accel: tuple[float, float, float], dt: float,
                 yaw_tc: float) -> None:
        """One rate-loop run (``MulticopterRateControl::Run`` and what feeds it), ``dt`` since the last."""
        torque_direct = None
        if self.nav_state == "OFFBOARD" and self.setpoint is not None:
            sp = self.setpoint
            self.thrust_sp = sp.thrust
            if sp.kind == "rates":
                if sp is not self._sp_seen:  # a new setpoint: a NaN axis takes the rate measured now
                    self._sp_seen = sp
                    r = sp.rates
                    self.rates_sp = (float(r[0]) if math.isfinite(r[0]) else w[0],
                                     float(r[1]) if math.isfinite(r[1]) else w[1],
                                     float(r[2]) if math.isfinite(r[2]) else w[2])
            elif sp.kind == "attitude":
                self.q_sp = sp.q
                self.rates_sp = attitude_rates(state.attitude_q, sp.q, self.att_gains,
                                               self.yaw_weight, self.rate_max, sp.yaw_rate)
            else:
                torque_direct = sp.torque
        else:
            self._position_mode(state)
            self.rates_sp = attitude_rates(state.attitude_q, self.q_sp, self.att_gains,
                                           self.yaw_weight, self.rate_max)
        landed = self.land.maybe_landed or self.land.landed
        if self._inner is not None:  # the same laws, compiled
            g = self._inner_g
            g[17] = self.gyro[17]
            self.torque, self.motor_rel, self.motor_signal = self._inner.step(
                w, self.rates_sp, accel, dt, landed, torque_direct, self.thrust_sp, g, yaw_tc)
            self.gyro[17] = float(g[17])
            return
        if torque_direct is None:
            r = self.rate.update(w, self.rates_sp, accel, dt, landed)
            tau: tuple[float, float, float] = (r[0], r[1], yaw_torque_lowpass(self.gyro, r[2], dt, yaw_tc))
        else:
            tau = (torque_direct[0], torque_direct[1], torque_direct[2])
            self.rate.reset()
        self.torque = tau
        rel, sat_pos, sat_neg = self.mixer.allocate(tau, self.thrust_sp)
        self.rate.set_saturation(sat_pos, sat_neg)
        self.motor_rel = rel
        self.motor_signal = [self.mixer.signal(x) for x in rel]

    def _rtl_step(self, pos: Any, vel: Any) -> str:
        """PX4's RTL for a multicopter (``rtl_direct.cpp``): climb where it is to the return altitude
        (RTL_RETURN_ALT above home, or the altitude it had if higher), return at it, then land at
        home. Returns the nav state the position loop flies this step."""
        if self.rtl_phase == "climb":
            self.hold_pos = (self.hold_pos[0], self.hold_pos[1], self.rtl_alt)
            if pos[2] >= self.rtl_alt - 0.5:
                self.rtl_phase = "return"
        if self.rtl_phase == "return":
            self.hold_pos = (self.home[0], self.home[1], self.rtl_alt)
            if math.hypot(pos[0] - self.home[0], pos[1] - self.home[1]) < 0.5 and math.hypot(vel[0], vel[1]) < 0.5:
                self.rtl_phase = "land"
        return "AUTO_LAND" if self.rtl_phase == "land" else "AUTO_RTL"

    def _position_mode(self, state: Any) -> None:
        """The autopilot's own simple modes: POSCTL/Hold/RTL hold position, ALTCTL holds altitude
        level, STAB holds level at hover thrust, LAND descends at MPC_LAND_SPEED then idles.
        Cascade: position P -> velocity P -> acceleration -> tilt and collective thrust scaled by
        MPC_THR_HOVER (no hover-thrust estimator: the SITL sets it from the vehicle at start)."""
        p = self.params
        hover = p.get("MPC_THR_HOVER")
        g = 9.81
        pos, vel = state.position_m, state.velocity_m_s
        nav = self.nav_state
        ax = ay = az = 0.0
        if nav in ("POSCTL", "AUTO_LOITER", "AUTO_RTL", "AUTO_LAND"):
            for i, kp_v in ((0, 1.8), (1, 1.8)):
                v_sp = max(-3.0, min(3.0, 0.95 * (self.hold_pos[i] - pos[i])))
                acc = kp_v * (v_sp - vel[i])
                if i == 0:
                    ax = acc
                else:
                    ay = acc
        if nav == "AUTO_RTL":
            nav = self._rtl_step(pos, vel)
        if nav == "AUTO_LAND":
            vz_sp = -p.get("MPC_LAND_SPEED")
        elif nav in ("POSCTL", "AUTO_LOITER", "AUTO_RTL", "ALTCTL"):
            # RTL's climb runs at up to MPC_Z_VEL_MAX_UP; the other modes hold altitude at 1 m/s
            up = p.get("MPC_Z_VEL_MAX_UP") if nav == "AUTO_RTL" and self.rtl_phase == "climb" else 1.0
            vz_sp = max(-1.0, min(up, 1.0 * (self.hold_pos[2] - pos[2])))
        else:
            vz_sp = None
        if vz_sp is not None:
            az = 4.0 * (vz_sp - vel[2])
        if (self.land.maybe_landed and nav == "AUTO_LAND") or (self.hold_idle and nav in ("AUTO_LOITER", "POSCTL")):
            self.thrust_sp = 0.0
            self.q_sp = euler_to_quat(0.0, 0.0, self.hold_yaw)
            return
        if nav == "STAB":
            self.thrust_sp = hover
            self.q_sp = euler_to_quat(0.0, 0.0, self.hold_yaw)
            return
        fx, fy, fz = ax, ay, az + g
        fz = max(fz, 0.2 * g)
        tilt_max = math.radians(35.0)
        n_xy = math.hypot(fx, fy)
        if n_xy > fz * math.tan(tilt_max):
            s = fz * math.tan(tilt_max) / n_xy
            fx, fy = fx * s, fy * s
        yaw = self.hold_yaw
        cy, sy = math.cos(yaw), math.sin(yaw)
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        phi = math.asin(max(-1.0, min(1.0, (fx * sy - fy * cy) / n)))
        theta = math.atan2(fx * cy + fy * sy, fz)
        self.q_sp = euler_to_quat(phi, theta, yaw)
        self.thrust_sp = max(p.get("MPC_THR_MIN") if not self.land.landed else 0.0,
                             min(1.0, hover * n / g))
