"""The PX4-like core's inner loop compiled with numba, from the core's own laws:
``rate_control`` (PX4's rate controller), ``mix_allocate`` (the allocator's sequential
desaturation) and ``thrust_model_signal`` (the THR_MDL_FAC inverse), the functions
``control.RateControl`` and ``control.Mixer`` call, strung into one kernel per rate-loop run.
``CompiledInnerLoop`` is what ``AutopilotCore`` uses when numba is installed (``AM_NO_JIT`` unset);
tests/test_compiled_plant.py flies both side by side. Pure: state in, state out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from companion import jit
from sitl.autopilot.control import (
    GYRO_STATE,
    Mixer,
    RateControl,
    mix_allocate,
    rate_control,
    thrust_model_signal,
    yaw_torque_lowpass,
)


@jit.law
def inner_loop(w0: float, w1: float, w2: float, s0: float, s1: float, s2: float, a0: float, a1: float, a2: float,
               dt: float, landed: bool, use_rates: bool, q0: float, q1: float, q2: float, thrust: float, k_thr: float,
               gains: Any, mix: Any, state: Any, sat: Any, out: Any, G: Any, yaw_tc: float) -> None:
    """One rate-loop run: the rate controller and v1.16's yaw torque low-pass (``G[17]``, time constant
    ``yaw_tc``; or the direct torques q0..q2 when not ``use_rates``), the allocation and the motor
    signals. ``gains`` rows P, I, D, FF, K, integrator limit; ``mix`` rows
    c_r, c_p, c_y, c_t, -c_t, hi, hi_yaw, Bn (4 rows: roll, pitch, yaw, thrust); ``state``: the integrator (3); ``sat``:
    saturation flags (positive 3, negative 3), in and out; ``out``: torques (3), relative thrusts (n),
    signals (n)."""
    n = mix.shape[1]
    if use_rates:
        r = rate_control((w0, w1, w2), (s0, s1, s2), (a0, a1, a2), dt, landed, gains[0], gains[1], gains[2],
                         gains[3], gains[4], gains[5], state, sat[0:3], sat[3:6])
        tau = (r[0], r[1], yaw_torque_lowpass(G, r[2], dt, yaw_tc))
    else:
        tau = (q0, q1, q2)
        for i in range(3):
            state[i] = 0.0
    rel = out[3:3 + n]
    mix_allocate(tau[0], tau[1], tau[2], thrust, mix[0], mix[1], mix[2], mix[3], mix[4], mix[5], mix[6], mix[7:11],
                 rel, sat[0:3], sat[3:6])
    for i in range(3):
        out[i] = tau[i]
    for i in range(n):
        out[3 + n + i] = thrust_model_signal(rel[i], k_thr)


_KERNEL: list[Any] = []


def kernel() -> Any:
    if jit.disabled():
        jit.require()
    if not _KERNEL:
        _KERNEL.append(jit.kernel(inner_loop))
    return _KERNEL[0]


class CompiledInnerLoop:
    """The rate controller + mixer + output curve of one core, run by the compiled kernel. The
    ``RateControl`` and ``Mixer`` objects keep their parameters (set from PX4 parameters as before)."""

    def __init__(self, rate: RateControl, mixer: Mixer) -> None:
        self.rate, self.mixer = rate, mixer
        self.kernel = kernel()
        n = mixer.n
        self.mix = np.zeros((11, n))
        self.gains = np.zeros((6, 3))
        self.integral = np.zeros(3)
        self.sat = np.zeros(6, dtype=np.bool_)
        self.out = np.zeros(3 + 2 * n)
        self.refresh()
        self._warm_up()

    def refresh(self) -> None:
        """After a parameter change: the gains and the mix again (cheap; not per step)."""
        r, m = self.rate, self.mixer
        self.gains[:] = (r.P, r.I, r.D, r.FF, r.K, r.lim)
        c_r, c_p, c_y, c_t = m._cols
        self.mix[:] = (c_r, c_p, c_y, c_t, m._neg_t, m._hi, m._hi_yaw, *m._Bn)

    def _warm_up(self) -> None:
        self.kernel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1e-3, True, True, 0.0, 0.0, 0.0, 0.5,
                    self.mixer.thr_fac, self.gains, self.mix, np.zeros(3), np.zeros(6, dtype=np.bool_),
                    np.zeros_like(self.out), np.zeros(GYRO_STATE), 0.0)

    def step(self, w: Sequence[float], rates_sp: Sequence[float], accel: Sequence[float], dt: float, landed: bool,
             torque_direct: Sequence[float] | None, thrust: float, G: Any,
             yaw_tc: float) -> tuple[tuple[float, float, float], list[float], list[float]]:
        """(torques, relative thrusts, motor signals), with the rate controller's integrator and the
        saturation flags carried in ``self.rate`` as the CPython path keeps them."""
        r = self.rate
        integ, sat = self.integral, self.sat
        integ[0], integ[1], integ[2] = r.integral
        sat[0], sat[1], sat[2] = r.sat_pos
        sat[3], sat[4], sat[5] = r.sat_neg
        q = torque_direct if torque_direct is not None else (0.0, 0.0, 0.0)
        self.kernel(w[0], w[1], w[2], rates_sp[0], rates_sp[1], rates_sp[2], accel[0], accel[1], accel[2], dt, landed,
                    torque_direct is None, q[0], q[1], q[2], thrust, self.mixer.thr_fac, self.gains, self.mix, integ,
                    sat, self.out, G, yaw_tc)
        r.integral = integ.tolist()
        flags = sat.tolist()
        r.sat_pos, r.sat_neg = flags[:3], flags[3:]
        o = self.out.tolist()
        n = self.mixer.n
        return (o[0], o[1], o[2]), o[3:3 + n], o[3 + n:]
