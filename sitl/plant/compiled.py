"""The plant's rotor-mode step compiled with numba, from the plant's own laws.

``CompiledPlant`` is :class:`sitl.plant.plant.Plant` with ``step_rotor`` (and, for paper mode,
``step_generalized``) run by one compiled kernel each:
the motor lag, the thrust curve and rotor faults, the rotor wrench, the prescribed arm's coupled or
lumped terms, the rigid-body derivative and the RK4 step are the very functions the CPython plant
calls (``companion.jit.law``), compiled; this file adds only the driver that strings them together
for one step (what ``Plant.step_rotor`` and ``Plant._advance`` do) and the packing of the state
into arrays. tests/test_compiled_plant.py flies both engines side by side.

What the kernel covers: the planar case (``Plant.planar``: arm in the body x-z plane, no drag) with
the arm prescribed, held or absent, wind, ground contact. Anything else (a torque-driven arm, drag,
a non-planar mount) runs the CPython step of the same object, so a ``CompiledPlant`` always flies.

Pure core (docs/design/architecture.md section 2): a function of state, input and time step; numba's cache
lives under ``companion.jit.numba_cache_dir``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from companion import jit
from sitl.plant.arm import lumped_arm_terms, planar_arm_terms, sine_joints
from sitl.plant.plant import Plant, PlantState
from sitl.plant.rigid_body import derivative_planar, derivative_planar_lumped, rk4_step
from sitl.plant.rotors import add_world_force, lagged_signals, rotor_thrusts, rotor_wrench

# constant parameters (float64 array ``prm``)
M_INV, G, THR_FAC, T_MAX, TAU_MOTOR = 0, 1, 2, 3, 4
TX, TY, TZ = 5, 9, 13  # 4 each: torque per unit thrust of each rotor
ARM = 17  # m1 m2 L1 lc1 lc2 I1 I2 x0 z0 J00 J11 J22 J02 Ji00 Ji11 Ji22 Ji02 total_mass
MOTION = 35  # offset1 offset2 amplitude1 amplitude2 w1 w2 phase1 phase2
ARM_ON, PRESCRIBED, GROUND_Z = 43, 44, 45
N_PRM = 46
# work array ``wk``: the state x(13) motor signal(4) arm joint(4) landed(1), which the kernel
# overwrites with the new state, then the step's inputs effectiveness(4) bias(4) stuck(4) wind
# world force(3) wind on(1)
N_S = 22
FX = 22
N_WK = 38
# out: x(13) motor(4) arm joint(4) landed(1) k1(13) wrench at t(6) thrust at t(4) joints at t(6)
OUT_X, OUT_MOTOR, OUT_ARM, OUT_LANDED, OUT_K1, OUT_W0, OUT_T0, OUT_JS0 = 0, 13, 17, 21, 22, 35, 41, 45
N_OUT = 51


@jit.law
def joints_at(prm: Any, t: float) -> tuple[float, float, float, float, float, float]:
    """Joint state (q1, q2, qd1, qd2, qdd1, qdd2) of the prescribed or held arm at time t [s]."""
    if prm[PRESCRIBED] > 0.5:
        x1 = prm[MOTION + 4] * t + prm[MOTION + 6]
        x2 = prm[MOTION + 5] * t + prm[MOTION + 7]
        return sine_joints(prm[MOTION], prm[MOTION + 1], prm[MOTION + 2], prm[MOTION + 3], prm[MOTION + 4],
                           prm[MOTION + 5], math.sin(x1), math.cos(x1), math.sin(x2), math.cos(x2))
    return (prm[MOTION], prm[MOTION + 1], 0.0, 0.0, 0.0, 0.0)


@jit.law
def coupled_terms(prm: Any, js: Sequence[float]) -> tuple[float, ...]:
    """``Plant._terms`` for the coupled planar arm: the 21 arm terms, then 1/m and g."""
    a = ARM
    a2 = js[0] + js[1]
    T = planar_arm_terms(prm[a], prm[a + 1], prm[a + 2], prm[a + 3], prm[a + 4], prm[a + 5], prm[a + 6],
                         prm[a + 7], prm[a + 8], prm[a + 9], prm[a + 10], prm[a + 11], prm[a + 12],
                         prm[a + 17], js[2], js[3], js[4], js[5], math.sin(js[0]), math.cos(js[0]),
                         math.sin(a2), math.cos(a2))
    return (*T, prm[M_INV], prm[G])


@jit.law
def lumped_terms(prm: Any, js: Sequence[float]) -> tuple[float, ...]:
    """``Plant._terms`` for the lumped planar arm or no arm: 13 terms, then 1/m and g."""
    a = ARM
    if prm[ARM_ON] < 0.5:
        T = (0.0, 0.0, prm[a + 9], prm[a + 10], prm[a + 11], prm[a + 12], 0.0,
             prm[a + 13], prm[a + 14], prm[a + 15], prm[a + 16], 0.0, 0.0)
        return (*T, prm[M_INV], prm[G])
    T = lumped_arm_terms(coupled_terms(prm, js), prm[a + 9], prm[a + 10], prm[a + 11], prm[a + 12],
                         prm[a + 13], prm[a + 14], prm[a + 15], prm[a + 16])
    return (*T, prm[M_INV], prm[G])


@jit.law
def rotor_step(deriv: Callable[..., Any], terms_at: Callable[..., Any], s: Any, prm: Any, c0: float,
               c1: float, c2: float, c3: float, t: float, h: float, out: Any) -> None:
    """``Plant.step_rotor`` + ``Plant._advance`` for one step of h [s] from the state in the work
    array ``s`` at t [s] with motor commands c0..c3: the new state goes into ``out`` and over the
    old one in ``s``, the step's ingredients into ``out``."""
    x = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12])
    u0 = (s[13], s[14], s[15], s[16])
    tau = prm[TAU_MOTOR]
    um, u1 = lagged_signals(c0, c1, c2, c3, u0, math.exp(-0.5 * h / tau), math.exp(-h / tau))
    fx = s[FX:]
    eff = (fx[0], fx[1], fx[2], fx[3])
    bias = (fx[4], fx[5], fx[6], fx[7])
    stuck = (fx[8], fx[9], fx[10], fx[11])
    k, tmax = prm[THR_FAC], prm[T_MAX]
    tx = (prm[TX], prm[TX + 1], prm[TX + 2], prm[TX + 3])
    ty = (prm[TY], prm[TY + 1], prm[TY + 2], prm[TY + 3])
    tz = (prm[TZ], prm[TZ + 1], prm[TZ + 2], prm[TZ + 3])
    T0 = rotor_thrusts(u0[0], u0[1], u0[2], u0[3], eff, bias, stuck, k, tmax)
    Tm = rotor_thrusts(um[0], um[1], um[2], um[3], eff, bias, stuck, k, tmax)
    T1 = rotor_thrusts(u1[0], u1[1], u1[2], u1[3], eff, bias, stuck, k, tmax)
    w0 = rotor_wrench(T0[0], T0[1], T0[2], T0[3], tx, ty, tz)
    w1 = rotor_wrench(Tm[0], Tm[1], Tm[2], Tm[3], tx, ty, tz)
    w2 = rotor_wrench(T1[0], T1[1], T1[2], T1[3], tx, ty, tz)
    advance_planar(deriv, terms_at, s, prm, x, w0, w1, w2, u1, T0, t, h, out)


@jit.law
def generalized_step(deriv: Callable[..., Any], terms_at: Callable[..., Any], s: Any, prm: Any, U0: float,
                     U1: float, U2: float, U3: float, t: float, h: float, out: Any) -> None:
    """``Plant.step_generalized`` + ``Plant._advance``: U1 [N] and U2..U4 [N*m] (the virtual-input
    fault already applied) held over the step; the motors keep their state."""
    x = (s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12])
    w = (0.0, 0.0, U0, U1, U2, U3)
    advance_planar(deriv, terms_at, s, prm, x, w, w, w, (s[13], s[14], s[15], s[16]), (0.0, 0.0, 0.0, 0.0), t, h,
                   out)


@jit.law
def advance_planar(deriv: Callable[..., Any], terms_at: Callable[..., Any], s: Any, prm: Any, x: Any, w0: Any,
                   w1: Any, w2: Any, u1: Any, T0: Any, t: float, h: float, out: Any) -> None:
    """``Plant._advance`` for the planar plant: the body wrenches at t, t + h/2 and t + h (wind added
    here), the motor state to carry on ``u1`` and the thrusts at t ``T0`` [N] -> the RK4 step with
    ground contact, into ``out`` and ``s``."""
    fx = s[FX:]
    if fx[15] > 0.5:  # world-frame wind force held over the step, rotated into the body at t
        q = (x[6], x[7], x[8], x[9])
        wind = (fx[12], fx[13], fx[14])
        w0 = add_world_force(w0, wind, q)
        w1 = add_world_force(w1, wind, q)
        w2 = add_world_force(w2, wind, q)
    js0 = joints_at(prm, t)
    js2 = joints_at(prm, t + h)
    P0 = w0 + terms_at(prm, js0)
    k1 = deriv(x, P0)
    for i in range(13):
        out[OUT_K1 + i] = k1[i]
    for i in range(6):
        out[OUT_W0 + i] = w0[i]  # with the wind, as in P0
        out[OUT_JS0 + i] = js0[i]
    for i in range(4):
        out[OUT_T0 + i] = T0[i]
        out[OUT_MOTOR + i] = u1[i]
        out[OUT_ARM + i] = js2[i]
    gz = prm[GROUND_Z]
    if not math.isnan(gz) and (s[21] > 0.5 or x[2] <= gz) and k1[5] <= 0.0:
        # resting on the ground: it cancels the net force; nothing moves
        for i in range(13):
            out[i] = 0.0 if (3 <= i <= 5 or i >= 10) else x[i]
        out[2] = gz
        out[OUT_LANDED] = 1.0
        for i in range(N_S):
            s[i] = out[i]
        return
    P1 = w1 + terms_at(prm, joints_at(prm, t + 0.5 * h))
    P2 = w2 + terms_at(prm, js2)
    xn = rk4_step(deriv, x, h, P0, P1, P2, k1)
    landed = 0.0
    if not math.isnan(gz) and xn[2] < gz:
        xn[2] = gz
        if xn[5] < 0.0:  # inelastic touchdown
            for i in (3, 4, 5, 10, 11, 12):
                xn[i] = 0.0
            landed = 1.0
    for i in range(13):
        out[i] = xn[i]
    out[OUT_LANDED] = landed
    for i in range(N_S):
        s[i] = out[i]


def step_coupled(s: Any, prm: Any, c0: float, c1: float, c2: float, c3: float, t: float, h: float,
                 out: Any) -> None:
    rotor_step(derivative_planar, coupled_terms, s, prm, c0, c1, c2, c3, t, h, out)


def step_lumped(s: Any, prm: Any, c0: float, c1: float, c2: float, c3: float, t: float, h: float,
                out: Any) -> None:
    rotor_step(derivative_planar_lumped, lumped_terms, s, prm, c0, c1, c2, c3, t, h, out)


def generalized_coupled(s: Any, prm: Any, U0: float, U1: float, U2: float, U3: float, t: float, h: float,
                        out: Any) -> None:
    generalized_step(derivative_planar, coupled_terms, s, prm, U0, U1, U2, U3, t, h, out)


def generalized_lumped(s: Any, prm: Any, U0: float, U1: float, U2: float, U3: float, t: float, h: float,
                       out: Any) -> None:
    generalized_step(derivative_planar_lumped, lumped_terms, s, prm, U0, U1, U2, U3, t, h, out)


_KERNELS: dict[str, Any] = {}


def kernels() -> dict[str, Any]:
    """The compiled step kernels (compiled, or loaded from numba's cache, on first use)."""
    if jit.disabled():
        jit.require()  # raises, naming the variable
    if not _KERNELS:
        _KERNELS["coupled"] = jit.kernel(step_coupled)
        _KERNELS["lumped"] = jit.kernel(step_lumped)
        _KERNELS["generalized_coupled"] = jit.kernel(generalized_coupled)
        _KERNELS["generalized_lumped"] = jit.kernel(generalized_lumped)
    return _KERNELS


class CompiledPlant(Plant):
    """:class:`Plant` whose rotor-mode and paper-mode steps run compiled (see the module docstring)."""

    engine = "native"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.compiled = self.planar and (self.arm.motion.mode in ("prescribed", "hold") or not self.arm.enabled)
        self._kernel = None
        self._gen_kernel = None
        self.prm = self._pack_params()
        self._wk = np.zeros(N_WK)
        self._out = np.zeros(N_OUT)
        if self.compiled:
            coupled = self.coupling == "coupled" and self.arm.enabled
            ks = kernels()
            self._kernel = ks["coupled" if coupled else "lumped"]
            self._gen_kernel = ks["generalized_coupled" if coupled else "generalized_lumped"]
            self._warm_up()
        self._last: PlantState | None = None  # the state in self._wk (the last one returned)
        self._fx_key: tuple[Any, ...] | None = None  # the step inputs in self._wk

    def _warm_up(self) -> None:
        """One step on scratch arrays: the kernel is compiled (or loaded from numba's cache) now, at
        start-up, not in the middle of a realtime or lockstep flight."""
        s0 = self.initial_state(position_m=(0.0, 0.0, 10.0))
        wk = np.zeros(N_WK)
        wk[:N_S] = (*s0.position_m, *s0.velocity_m_s, *s0.attitude_q, *s0.body_rates_rad_s, *s0.motor_signal,
                    *s0.arm_joint, 0.0)
        wk[FX:FX + 4] = 1.0
        wk[FX + 8:FX + 12] = -1.0
        u = s0.motor_signal[0]
        assert self._kernel is not None and self._gen_kernel is not None
        self._kernel(wk, self.prm, u, u, u, u, 0.0, 1e-3, np.zeros(N_OUT))
        self._gen_kernel(wk.copy(), self.prm, 10.0, 0.0, 0.0, 0.0, 0.0, 1e-3, np.zeros(N_OUT))

    def _pack_params(self) -> np.ndarray:
        p = np.zeros(N_PRM)
        p[M_INV], p[G], p[THR_FAC], p[T_MAX], p[TAU_MOTOR] = self.m_inv, self.g, self.thr_fac, \
            self.max_thrust_n, self.tau_motor
        p[TX:TX + 4], p[TY:TY + 4], p[TZ:TZ + 4] = self.rotor_tx, self.rotor_ty, self.rotor_tz
        ap, J, Ji = self.arm, self.J, self.J_inv
        p[ARM:ARM + 18] = (ap.m1, ap.m2, ap.L1, ap.lc1, ap.lc2, ap.I1, ap.I2, ap.r0[0], ap.r0[2],
                           J[0][0], J[1][1], J[2][2], J[0][2], Ji[0][0], Ji[1][1], Ji[2][2], Ji[0][2],
                           self.mass_kg)
        mo = ap.motion
        two_pi = 2.0 * math.pi
        p[MOTION:MOTION + 8] = (mo.offset_rad[0], mo.offset_rad[1], mo.amplitude_rad[0], mo.amplitude_rad[1],
                                two_pi * mo.frequency_hz[0], two_pi * mo.frequency_hz[1], mo.phase_rad[0],
                                mo.phase_rad[1])
        p[ARM_ON] = 1.0 if ap.enabled else 0.0
        p[PRESCRIBED] = 1.0 if mo.mode == "prescribed" else 0.0  # reported even with the arm off, as Plant
        p[GROUND_Z] = math.nan if self.ground_z_m is None else self.ground_z_m
        return p

    def step_rotor(self, state: PlantState, motor_signals: Sequence[float], dt: float,
                   joint_torque_nm: Sequence[float] = (0.0, 0.0)) -> PlantState:
        if self._kernel is None:
            return super().step_rotor(state, motor_signals, dt, joint_torque_nm)
        if not dt > 0.0:
            raise ValueError(f"time step must be > 0 s, got {dt}")
        t = state.t_s
        wind_w = self._load(state, self.faults.rotor_effects(t))
        out = self._out
        self._kernel(self._wk, self.prm, motor_signals[0], motor_signals[1], motor_signals[2], motor_signals[3], t,
                     dt, out)
        o = out.tolist()
        T0 = (o[OUT_T0], o[OUT_T0 + 1], o[OUT_T0 + 2], o[OUT_T0 + 3])
        applied = (T0[0] + T0[1] + T0[2] + T0[3], o[OUT_W0 + 3], o[OUT_W0 + 4], o[OUT_W0 + 5])
        return self._new_state(state, dt, o, T0, applied, wind_w)

    def step_generalized(self, state: PlantState, u: Sequence[float], dt: float,
                         joint_torque_nm: Sequence[float] = (0.0, 0.0)) -> PlantState:
        """``Plant.step_generalized`` on the compiled kernel (paper mode: the virtual-input fault of
        spec Eq. (8) applied here, as the CPython step does)."""
        if self._gen_kernel is None:
            return super().step_generalized(state, u, dt, joint_torque_nm)
        for x in u:
            if not math.isfinite(x):
                raise ValueError(f"non-finite generalized input {tuple(u)!r}")
        if not dt > 0.0:
            raise ValueError(f"time step must be > 0 s, got {dt}")
        t = state.t_s
        rho, ub = self.faults.virtual_effects(t)
        U = (rho[0] * u[0] + ub[0], rho[1] * u[1] + ub[1], rho[2] * u[2] + ub[2], rho[3] * u[3] + ub[3])
        wind_w = self._load(state, None)
        out = self._out
        self._gen_kernel(self._wk, self.prm, U[0], U[1], U[2], U[3], t, dt, out)
        return self._new_state(state, dt, out.tolist(), (0.0, 0.0, 0.0, 0.0), U, wind_w)

    def _load(self, state: PlantState, effects: Any) -> tuple[float, float, float]:
        """Put ``state`` (unless the kernel left it there) and the step's inputs (rotor effects, or None
        to keep them; the wind force at the state's time) into the work array; the wind force [N]."""
        wk = self._wk
        if state is not self._last:  # a state the kernel did not leave in the work array
            p, v, q, w = state.position_m, state.velocity_m_s, state.attitude_q, state.body_rates_rad_s
            wk[:N_S] = (p[0], p[1], p[2], v[0], v[1], v[2], q[0], q[1], q[2], q[3], w[0], w[1], w[2],
                        *state.motor_signal, *state.arm_joint, 1.0 if state.landed else 0.0)
        wind_on = self.wind.active
        wind_w = self.wind.force(state.t_s) if wind_on else (0.0, 0.0, 0.0)
        key = (effects, wind_w)
        if key != self._fx_key:
            if effects is not None:
                eff, bias, stuck = effects
                wk[FX:FX + 12] = (*eff, *bias, *stuck)
            wk[FX + 12:] = (*wind_w, 1.0 if wind_on else 0.0)
            self._fx_key = key
        return wind_w

    def _new_state(self, state: PlantState, dt: float, o: list[float], T0: tuple[float, ...],
                   applied: tuple[float, ...], wind_w: tuple[float, float, float]) -> PlantState:
        """The PlantState the kernel's ``out`` describes, with the step's ingredients as Plant keeps them."""
        p, v, q, w = state.position_m, state.velocity_m_s, state.attitude_q, state.body_rates_rad_s
        x = (p[0], p[1], p[2], v[0], v[1], v[2], q[0], q[1], q[2], q[3], w[0], w[1], w[2])
        info = (self, x, o[OUT_K1:OUT_K1 + 13], o[OUT_W0:OUT_W0 + 6], T0, applied,
                tuple(o[OUT_JS0:OUT_JS0 + 6]), wind_w)
        new = PlantState(state.t_s + dt, (o[0], o[1], o[2]), (o[3], o[4], o[5]), (o[6], o[7], o[8], o[9]),
                         (o[10], o[11], o[12]), (o[13], o[14], o[15], o[16]), (o[17], o[18], o[19], o[20]),
                         o[21] > 0.5, info)
        self._last = new
        return new
