"""The aerial-manipulator plant: rotors + faults + arm + wind + ground around the rigid body.

Pure core (docs/design/architecture.md section 2): ``step_*(state, input, dt) -> new state``. The plant
object holds immutable parameters, the fault schedule (data a shell may change at run time) and a
memo of the last arm evaluation (keyed by exact time, so it never changes a result).

Two input modes:

* **rotor mode** (``step_rotor``): per-rotor normalized motor signals u in [0, 1] (what PX4's
  ``actuator_outputs`` carries). Saturation to [0, 1], first-order motor lag on the signal
  (integrated exactly: u(t+s) = u_c + (u0 - u_c) exp(-s/tau), like SIH's motor model), the PX4
  ``THR_MDL_FAC`` thrust curve, rotor faults, then thrust and yaw reaction per rotor on the quad-X.
* **paper mode** (``step_generalized``): the generalized inputs U1 [N], U2..U4 [N*m] applied
  directly with the virtual fault of spec Eq. (8), no saturation (docs/design/control.md 1.11).

Ground contact at ``ground_z_m`` (default 0; ``None`` for free flight): a vehicle whose net
vertical acceleration is not upward stays exactly at rest (no sinking, no jitter); it takes off
when thrust exceeds weight; touchdown is inelastic.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from companion.rotation import quat_to_matrix
from companion.vehicle import VehicleModel
from sitl.plant.arm import (
    ArmParams,
    JointState,
    arm_terms,
    arm_terms_planar,
    joint_acceleration,
    prescribed_joints,
    spec_arm_wrench,
)
from sitl.plant.faults import FaultSchedule
from sitl.plant.rigid_body import derivative_planar, derivative_planar_lumped, general_stage, rk4_step
from sitl.plant.rotors import add_world_force, lagged_signals, rotor_thrusts, rotor_wrench
from sitl.plant.wind import Wind

V3 = tuple[float, float, float]
V4 = tuple[float, float, float, float]


class StepInfo:
    """What happened during the step that produced a state (values at the step's start).

    Computed lazily on first access: the plant keeps the ingredients, so a 1 kHz loop that
    does not log pays nothing for it.
    Fields: rotor_thrust_n (each rotor, after lag, curve and faults), applied_input (U1 [N],
    U2..U4 [N*m] acting on the body), arm_force_world_n and arm_moment_body_nm (the arm's F_ext,
    tau_ext of spec Eq. (2), world / body frame), disturbance_force_world_n and
    disturbance_moment_body_nm (all but thrust, m*g and the rotors' torque, against the
    controller's model m, J: what an ESO should estimate), joint_state (q1, q2, qd1, qd2, qdd1,
    qdd2), wind_force_world_n.
    """

    __slots__ = (
        "_raw",
        "applied_input",
        "arm_force_world_n",
        "arm_moment_body_nm",
        "disturbance_force_world_n",
        "disturbance_moment_body_nm",
        "joint_state",
        "rotor_thrust_n",
        "wind_force_world_n",
    )

    rotor_thrust_n: V4
    applied_input: V4
    arm_force_world_n: V3
    arm_moment_body_nm: V3
    disturbance_force_world_n: V3
    disturbance_moment_body_nm: V3
    joint_state: JointState
    wind_force_world_n: V3

    def __init__(self, plant: Plant, x: Sequence[float], k1: Sequence[float], P0: Sequence[float],
                 thrust: V4, applied: V4, js: JointState, wind_w: V3) -> None:
        self._raw = (plant, x, k1, P0)
        self.rotor_thrust_n = thrust
        self.applied_input = applied
        self.joint_state = js
        self.wind_force_world_n = wind_w

    def __getattr__(self, name: str) -> object:
        if name.startswith(("arm_", "disturbance_")):
            plant, x, k1, P0 = self._raw
            plant._fill_info(self, x, k1, P0)
            return object.__getattribute__(self, name)
        raise AttributeError(name)


class PlantState(NamedTuple):
    t_s: float
    position_m: V3  # world, z up
    velocity_m_s: V3
    attitude_q: V4  # (w, x, y, z) body -> world
    body_rates_rad_s: V3  # FLU
    motor_signal: V4  # lagged normalized motor signals (rotor-speed proxy)
    arm_joint: V4  # q1, q2, qd1, qd2 (integrated in torque mode; prescribed otherwise)
    landed: bool
    step_raw: tuple | None = None  # ingredients of ``info`` (kept raw: building it costs time)

    @property
    def info(self) -> StepInfo | None:
        """What happened during the step that produced this state (None for an initial state)."""
        raw = self.step_raw
        return None if raw is None else StepInfo(*raw)


_ZERO3: V3 = (0.0, 0.0, 0.0)
LOOKAHEAD_STEPS = 1024  # prescribed-arm terms are computed this many steps ahead, vectorized


class Plant:
    """Aerial-manipulator plant with the native RK4 engine."""

    engine = "native"

    def __init__(
        self,
        vehicle: VehicleModel,
        faults: FaultSchedule | None = None,
        wind: Wind | None = None,
        ground_z_m: float | None = 0.0,
        coupling: str | None = None,
        arm_enabled: bool | None = None,
        arm_motion_enabled: bool = True,
    ) -> None:
        self.vehicle = vehicle
        self.faults = faults if faults is not None else FaultSchedule()
        self.wind = wind if wind is not None else Wind()
        self.ground_z_m = ground_z_m
        self.coupling = coupling or vehicle.arm.coupling
        if self.coupling not in ("coupled", "lumped"):
            raise ValueError(f"arm coupling must be 'coupled' or 'lumped', got {self.coupling!r}")
        arm = vehicle.arm
        if arm_enabled is not None and arm_enabled != arm.enabled:
            arm = dataclasses.replace(arm, enabled=arm_enabled)
        if not arm_motion_enabled and arm.motion.mode == "prescribed":
            arm = dataclasses.replace(arm, motion=dataclasses.replace(arm.motion, mode="hold"))
        self.arm = ArmParams(arm)
        # The rigid body's mass is always body + arm: with "coupled" the links are separate bodies
        # of the multibody solve; with "lumped" their mass is in m (docs/design/control.md 5.2 item 11: once only).
        self.mass_kg = vehicle.body_mass_kg + self.arm.mass
        self.m_inv = 1.0 / self.mass_kg
        self.g = vehicle.gravity_m_s2
        J = vehicle.inertia_kg_m2
        self.J = J
        self.J_inv = _inv3(J)
        lin, quad = vehicle.linear_drag_n_per_m_s, vehicle.quadratic_drag_n_per_m2_s2
        self.drag = (*lin, *quad) if any(lin) or any(quad) else None
        ang = vehicle.angular_drag_nm_per_rad_s
        self.ang_drag = ang if any(ang) else None
        rs = vehicle.rotors
        self.max_thrust_n = rs.max_thrust_n
        self.thr_fac = rs.thr_mdl_fac
        self.tau_motor = rs.motor_time_constant_s
        # torque per unit rotor thrust: r x (0, 0, T) = (y T, -x T, 0), plus the yaw reaction
        self.rotor_tx = tuple(r.position_m[1] for r in rs.rotors)
        self.rotor_ty = tuple(-r.position_m[0] for r in rs.rotors)
        self.rotor_tz = tuple(r.yaw_sign * rs.yaw_moment_per_thrust_m for r in rs.rotors)
        # Fast path when the arm swings in the body x-z plane through the CoM, the body inertia
        # has no xy/yz products and there is no drag (the usual case): half the cost per stage.
        self.planar = (
            self.arm.r0[1] == 0.0 and J[0][1] == 0.0 and J[1][2] == 0.0
            and self.drag is None and self.ang_drag is None
        )  # fmt: skip
        self._f: Callable[[Sequence[float], Sequence[float]], tuple[float, ...]]
        self._terms_fn: Callable[..., tuple[Any, ...]]
        if self.planar:
            coupled = self.coupling == "coupled" and self.arm.enabled
            self._f = derivative_planar if coupled else derivative_planar_lumped
            self._terms_fn = arm_terms_planar
            self._tail: tuple[float, ...] = (self.m_inv, self.g)
        else:
            self._f = general_stage(self.m_inv, self.g, self.drag, self.ang_drag)
            self._terms_fn = arm_terms
            self._tail = ()
        self._static_arm = self.arm.motion.mode == "hold" or not self.arm.enabled
        self._arm_memo: tuple[float, JointState, tuple[float, ...]] | None = None
        self._static_terms: tuple[float, ...] | None = None
        self._ahead: dict[float, int] = {}
        self._ahead_terms: list[list[float]] = []
        self._ahead_joints: list[list[float]] = []
        self._ahead_h = -1.0
        self._decay_dt = -1.0
        self._decay = (1.0, 1.0)

    # -- set-up ------------------------------------------------------------------------------

    def initial_state(
        self,
        position_m: Sequence[float] = _ZERO3,
        velocity_m_s: Sequence[float] = _ZERO3,
        attitude_q: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        body_rates_rad_s: Sequence[float] = _ZERO3,
        motor_signal: Sequence[float] | None = None,
        t_s: float = 0.0,
        arm_joint: Sequence[float] | None = None,
    ) -> PlantState:
        """A state; motors default to the hover signal, the arm to its prescribed motion at t."""
        if motor_signal is None:
            u = self.vehicle.rotors.signal_from_thrust(self.mass_kg * self.g / 4.0)
            motor_signal = (u, u, u, u)
        if arm_joint is None:
            if self.arm.motion.mode == "torque":
                arm_joint = (0.0, 0.0, 0.0, 0.0)
            else:
                js = prescribed_joints(self.arm.motion, t_s)
                arm_joint = (js[0], js[1], js[2], js[3])
        n = math.sqrt(sum(c * c for c in attitude_q))
        q = tuple(c / n for c in attitude_q)
        on_ground = self.ground_z_m is not None and position_m[2] <= self.ground_z_m
        return PlantState(
            float(t_s),
            _v3(position_m),
            _v3(velocity_m_s),
            (q[0], q[1], q[2], q[3]),
            _v3(body_rates_rad_s),
            (motor_signal[0], motor_signal[1], motor_signal[2], motor_signal[3]),
            (arm_joint[0], arm_joint[1], arm_joint[2], arm_joint[3]),
            on_ground,
        )

    # -- inputs -> body force/torque -----------------------------------------------------------

    def rotor_thrusts(self, signals: Sequence[float], t: float) -> V4:
        """Thrust [N] of each rotor for lagged motor signals, after the rotor faults at t."""
        eff, bias, stuck = self.faults.rotor_effects(t)
        return self._thrusts(signals, eff, bias, stuck)

    def _thrusts(
        self, u: Sequence[float], eff: Sequence[float], bias: Sequence[float], stuck: Sequence[float]
    ) -> V4:
        return rotor_thrusts(u[0], u[1], u[2], u[3], eff, bias, stuck, self.thr_fac, self.max_thrust_n)

    def _wrench(self, T: Sequence[float]) -> tuple[float, float, float, float, float, float]:
        """Body force (0, 0, sum T) and torque of four rotor thrusts [N]."""
        return rotor_wrench(T[0], T[1], T[2], T[3], self.rotor_tx, self.rotor_ty, self.rotor_tz)

    # -- arm -----------------------------------------------------------------------------------

    def _terms(self, js: Sequence[float]) -> tuple[float, ...]:
        return self._terms_fn(self.arm, js, self.mass_kg, self.J, self.J_inv, self.coupling) + self._tail

    def _arm_at(self, t: float) -> tuple[JointState, tuple[float, ...]]:
        memo = self._arm_memo
        if memo is not None and memo[0] == t:
            return memo[1], memo[2]
        js = prescribed_joints(self.arm.motion, t)
        if self._static_arm:
            if self._static_terms is None:
                self._static_terms = self._terms(js)
            terms = self._static_terms
        else:
            terms = self._terms(js)
        self._arm_memo = (t, js, terms)
        return js, terms

    def _lookahead(self, t: float, h: float) -> None:
        """Evaluate the prescribed arm's terms for the next LOOKAHEAD_STEPS steps of size h from
        t in one vectorized pass (the same functions, on numpy arrays). The stage times are made
        with the same float arithmetic as the stepping (t + h, t + 0.5*h), so the look-ups hit
        exactly; a miss (another h, a jump in t) just refills. Values equal the scalar path to
        rounding (tests/test_plant.py)."""
        n = LOOKAHEAD_STEPS
        starts = [t]
        for _ in range(n):
            starts.append(starts[-1] + h)
        times = np.array(starts + [s + 0.5 * h for s in starts])
        js = prescribed_joints(self.arm.motion, times, np)
        terms = arm_terms_planar(self.arm, js, self.mass_kg, self.J, self.J_inv, self.coupling, np)
        tail = tuple(np.full(1, v) for v in self._tail)
        self._ahead_terms = np.column_stack(np.broadcast_arrays(*terms, *tail)).tolist()
        self._ahead_joints = np.column_stack(np.broadcast_arrays(*js)).tolist()
        self._ahead = dict(zip(starts, range(n + 1), strict=True))
        self._ahead_h = h

    def _arm_stages(
        self, state: PlantState, h: float, joint_torque_nm: Sequence[float]
    ) -> tuple[tuple[Sequence[float], ...], tuple[Sequence[float], ...], V4]:
        """Joint states and arm terms at t, t + h/2, t + h, and the joint state to carry on."""
        t = state.t_s
        if self.planar and not self._static_arm and self.arm.motion.mode == "prescribed":
            k = self._ahead.get(t, -1) if self._ahead_h == h else -1
            if k < 0 or k >= LOOKAHEAD_STEPS:
                self._lookahead(t, h)
                k = 0
            m = k + LOOKAHEAD_STEPS + 1
            T, J = self._ahead_terms, self._ahead_joints
            j_end = J[k + 1]
            return (J[k], J[m], j_end), (T[k], T[m], T[k + 1]), (j_end[0], j_end[1], j_end[2], j_end[3])
        if self.arm.motion.mode != "torque" or not self.arm.enabled:
            j0, a0 = self._arm_at(t)
            j1, a1 = self._arm_at(t + 0.5 * h)
            j2, a2 = self._arm_at(t + h)
            return (j0, j1, j2), (a0, a1, a2), (j2[0], j2[1], j2[2], j2[3])
        # torque-driven: spec Eq. (1) with gravity from the attitude at the step start, two RK4
        # half steps to get the joint state at t + h/2 and t + h.
        g_b = _gravity_body(state.attitude_q, self.g)
        tau1, tau2 = joint_torque_nm[0], joint_torque_nm[1]
        ap = self.arm

        def f(s: Sequence[float]) -> tuple[float, float, float, float]:
            a1_, a2_ = joint_acceleration(ap, s[0], s[1], s[2], s[3], tau1, tau2, g_b)
            return (s[2], s[3], a1_, a2_)

        def rk4(s: Sequence[float], dt: float) -> list[float]:
            k1 = f(s)
            k2 = f([si + 0.5 * dt * ki for si, ki in zip(s, k1, strict=True)])
            k3 = f([si + 0.5 * dt * ki for si, ki in zip(s, k2, strict=True)])
            k4 = f([si + dt * ki for si, ki in zip(s, k3, strict=True)])
            return [si + dt / 6.0 * (a + 2 * b + 2 * c + d)
                    for si, a, b, c, d in zip(s, k1, k2, k3, k4, strict=True)]

        s0 = list(state.arm_joint)
        s1 = rk4(s0, 0.5 * h)
        s2 = rk4(s1, 0.5 * h)
        joints = []
        for s in (s0, s1, s2):
            acc = f(s)
            joints.append((s[0], s[1], s[2], s[3], acc[2], acc[3]))
        terms = tuple(self._terms(j) for j in joints)
        return (joints[0], joints[1], joints[2]), terms, (s2[0], s2[1], s2[2], s2[3])

    # -- steps ---------------------------------------------------------------------------------

    def _decays(self, h: float) -> tuple[float, float]:
        if h != self._decay_dt:
            self._decay = (math.exp(-0.5 * h / self.tau_motor), math.exp(-h / self.tau_motor))
            self._decay_dt = h
        return self._decay

    def step_rotor(
        self,
        state: PlantState,
        motor_signals: Sequence[float],
        dt: float,
        joint_torque_nm: Sequence[float] = (0.0, 0.0),
    ) -> PlantState:
        """Advance by dt [s] with per-rotor normalized motor signals (held over the step).
        Signals are saturated to [0, 1]; a non-finite signal stops that motor (0)."""
        eh, ef = self._decays(dt)
        um, u1 = lagged_signals(motor_signals[0], motor_signals[1], motor_signals[2], motor_signals[3],
                                state.motor_signal, eh, ef)
        eff, bias, stuck = self.faults.rotor_effects(state.t_s)
        T0 = self._thrusts(state.motor_signal, eff, bias, stuck)
        wrench, thrusts = self._wrench, self._thrusts
        w0 = wrench(T0)
        w1 = wrench(thrusts(um, eff, bias, stuck))
        w2 = wrench(thrusts(u1, eff, bias, stuck))
        return self._advance(state, dt, w0, w1, w2, u1, T0, (w0[2], w0[3], w0[4], w0[5]),
                             joint_torque_nm)

    def step_generalized(
        self,
        state: PlantState,
        u: Sequence[float],
        dt: float,
        joint_torque_nm: Sequence[float] = (0.0, 0.0),
    ) -> PlantState:
        """Advance by dt [s] with U1 [N] and U2..U4 [N*m] applied directly (paper mode), after
        the virtual-input fault of spec Eq. (8). No saturation. Non-finite inputs raise."""
        for x in u:
            if not math.isfinite(x):
                raise ValueError(f"non-finite generalized input {tuple(u)!r}")
        rho, ub = self.faults.virtual_effects(state.t_s)
        U = (rho[0] * u[0] + ub[0], rho[1] * u[1] + ub[1], rho[2] * u[2] + ub[2],
             rho[3] * u[3] + ub[3])
        w = (0.0, 0.0, U[0], U[1], U[2], U[3])
        return self._advance(state, dt, w, w, w, state.motor_signal, (0.0, 0.0, 0.0, 0.0), U,
                             joint_torque_nm)

    def _advance(
        self,
        state: PlantState,
        h: float,
        w0: tuple[float, ...],
        w1: tuple[float, ...],
        w2: tuple[float, ...],
        motor_next: V4,
        thrust_now: V4,
        applied: V4,
        joint_torque_nm: Sequence[float],
    ) -> PlantState:
        if not h > 0.0:
            raise ValueError(f"time step must be > 0 s, got {h}")
        t = state.t_s
        joints, terms, arm_next = self._arm_stages(state, h, joint_torque_nm)
        q = state.attitude_q
        wind_w = _ZERO3
        if self.wind.active:
            # world-frame wind force, held over the step, rotated into the body at the step start
            wind_w = self.wind.force(t)
            w0 = add_world_force(w0, wind_w, q)
            w1 = add_world_force(w1, wind_w, q)
            w2 = add_world_force(w2, wind_w, q)
        p, v, w = state.position_m, state.velocity_m_s, state.body_rates_rad_s
        x = (p[0], p[1], p[2], v[0], v[1], v[2], q[0], q[1], q[2], q[3], w[0], w[1], w[2])
        f = self._f
        P0 = (*w0, *terms[0])
        k1 = f(x, P0)
        info = (self, x, k1, P0, thrust_now, applied, joints[0], wind_w)
        gz = self.ground_z_m
        if gz is not None and (state.landed or p[2] <= gz) and k1[5] <= 0.0:
            # resting on the ground: it cancels the net force; nothing moves
            return PlantState(t + h, (p[0], p[1], gz), _ZERO3, q, _ZERO3, motor_next, arm_next,
                              True, info)
        xn = rk4_step(f, x, h, P0, (*w1, *terms[1]), (*w2, *terms[2]), k1)
        landed = False
        if gz is not None and xn[2] < gz:
            xn[2] = gz
            if xn[5] < 0.0:  # inelastic touchdown
                xn[3] = xn[4] = xn[5] = 0.0
                xn[10] = xn[11] = xn[12] = 0.0
                landed = True
        return PlantState(
            t + h,
            (xn[0], xn[1], xn[2]),
            (xn[3], xn[4], xn[5]),
            (xn[6], xn[7], xn[8], xn[9]),
            (xn[10], xn[11], xn[12]),
            motor_next,
            arm_next,
            landed,
            info,
        )

    def _fill_info(self, info: StepInfo, x: Sequence[float], k1: Sequence[float],
                   P0: Sequence[float]) -> None:
        """Equivalent external wrench (spec Eq. 2's F_ext, tau_ext) against the controller's
        model m*a = f*R*b3 - m*g*b3 + F_ext, J*w_dot + w x J w = tau + tau_ext."""
        m = self.mass_kg
        R = quat_to_matrix(x[6:10])
        wx, wy, wz = x[10], x[11], x[12]
        Fb = (P0[0], P0[1], P0[2])
        Fw = [R[i][0] * Fb[0] + R[i][1] * Fb[1] + R[i][2] * Fb[2] for i in range(3)]
        wind_w = info.wind_force_world_n
        # P0's force already holds the wind (rotated into the body): take it out again
        thrust_w = [Fw[i] - wind_w[i] for i in range(3)]
        dist_f = (m * k1[3] - thrust_w[0], m * k1[4] - thrust_w[1], m * (k1[5] + self.g) - thrust_w[2])
        J = self.J
        al = (k1[10], k1[11], k1[12])
        Jw = [J[i][0] * wx + J[i][1] * wy + J[i][2] * wz for i in range(3)]
        gyro = (wy * Jw[2] - wz * Jw[1], wz * Jw[0] - wx * Jw[2], wx * Jw[1] - wy * Jw[0])
        dist_m = tuple(
            J[i][0] * al[0] + J[i][1] * al[1] + J[i][2] * al[2] + gyro[i] - P0[3 + i] for i in range(3)
        )
        # the arm's share: remove drag and wind (both known here)
        arm_f = [dist_f[i] - wind_w[i] for i in range(3)]
        arm_m = list(dist_m)
        if self.drag is not None:
            d = self.drag
            vb = [R[0][i] * x[3] + R[1][i] * x[4] + R[2][i] * x[5] for i in range(3)]
            fb = [-(d[i] + d[3 + i] * abs(vb[i])) * vb[i] for i in range(3)]
            for i in range(3):
                arm_f[i] -= R[i][0] * fb[0] + R[i][1] * fb[1] + R[i][2] * fb[2]
        if self.ang_drag is not None:
            for i in range(3):
                arm_m[i] += self.ang_drag[i] * x[10 + i]
        if not self.arm.enabled:
            arm_f, arm_m = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        info.arm_force_world_n = (arm_f[0], arm_f[1], arm_f[2])
        info.arm_moment_body_nm = (arm_m[0], arm_m[1], arm_m[2])
        info.disturbance_force_world_n = dist_f
        info.disturbance_moment_body_nm = (dist_m[0], dist_m[1], dist_m[2])

    def spec_arm_wrench(self, state: PlantState) -> tuple[V3, V3]:
        """docs/design/control.md 1.2's lumped reaction (body frame) at a state, for comparisons."""
        js = prescribed_joints(self.arm.motion, state.t_s)
        return spec_arm_wrench(self.arm, js, _gravity_body(state.attitude_q, self.g))


def _gravity_body(q: Sequence[float], g: float) -> V3:
    """g_b = R^T (0, 0, -g)."""
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    return (-g * 2.0 * (qx * qz - qw * qy), -g * 2.0 * (qy * qz + qw * qx),
            -g * (1.0 - 2.0 * (qx * qx + qy * qy)))


def _v3(a: Sequence[float]) -> V3:
    return (float(a[0]), float(a[1]), float(a[2]))


def _inv3(J: Sequence[Sequence[float]]) -> tuple[tuple[float, float, float], ...]:
    a, b, c = J[0]
    d, e, f = J[1]
    g, h, i = J[2]
    A = e * i - f * h
    B = -(d * i - f * g)
    C = d * h - e * g
    det = a * A + b * B + c * C
    return (
        (A / det, -(b * i - c * h) / det, (b * f - c * e) / det),
        (B / det, (a * i - c * g) / det, -(a * f - c * d) / det),
        (C / det, -(a * h - b * g) / det, (a * e - b * d) / det),
    )
