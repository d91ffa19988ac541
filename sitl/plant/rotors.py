"""The rotors' laws: motor lag, thrust curve and faults, the rotors' wrench on the body, and a world
force brought into the body frame. Pure functions of numbers (``@law``), called by the plant
(``sitl/plant/plant.py``) and compiled unchanged into the fast engine (``sitl/plant/compiled.py``)."""

from __future__ import annotations

from collections.abc import Sequence

from companion.jit import law
from companion.rotation import quat_to_matrix

V3 = tuple[float, float, float]
V4 = tuple[float, float, float, float]


@law
def rotor_thrusts(u0: float, u1: float, u2: float, u3: float, eff: Sequence[float], bias: Sequence[float],
                  stuck: Sequence[float], k: float, tmax: float) -> V4:
    """Thrust [N] of each rotor for lagged motor signals u: PX4's THR_MDL_FAC curve
    T = T_max (k u^2 + (1 - k) u), then the rotor faults (effectiveness, bias [N], stuck thrust [N]
    where >= 0), clipped to [0, T_max]."""
    b = 1.0 - k
    T0 = stuck[0] if stuck[0] >= 0.0 else eff[0] * tmax * (k * u0 * u0 + b * u0) + bias[0]
    T1 = stuck[1] if stuck[1] >= 0.0 else eff[1] * tmax * (k * u1 * u1 + b * u1) + bias[1]
    T2 = stuck[2] if stuck[2] >= 0.0 else eff[2] * tmax * (k * u2 * u2 + b * u2) + bias[2]
    T3 = stuck[3] if stuck[3] >= 0.0 else eff[3] * tmax * (k * u3 * u3 + b * u3) + bias[3]
    return (
        0.0 if T0 < 0.0 else (tmax if tmax < T0 else T0),
        0.0 if T1 < 0.0 else (tmax if tmax < T1 else T1),
        0.0 if T2 < 0.0 else (tmax if tmax < T2 else T2),
        0.0 if T3 < 0.0 else (tmax if tmax < T3 else T3),
    )


@law
def rotor_wrench(T0: float, T1: float, T2: float, T3: float, tx: Sequence[float], ty: Sequence[float],
                 tz: Sequence[float]) -> tuple[float, float, float, float, float, float]:
    """Body force (0, 0, sum T) [N] and torque [N*m] of four rotor thrusts; tx, ty, tz: torque per
    unit thrust of each rotor (r x e_z and the yaw reaction)."""
    return (
        0.0,
        0.0,
        T0 + T1 + T2 + T3,
        tx[0] * T0 + tx[1] * T1 + tx[2] * T2 + tx[3] * T3,
        ty[0] * T0 + ty[1] * T1 + ty[2] * T2 + ty[3] * T3,
        tz[0] * T0 + tz[1] * T1 + tz[2] * T2 + tz[3] * T3,
    )


@law
def lagged_signals(c0: float, c1: float, c2: float, c3: float, u0: Sequence[float], eh: float,
                   ef: float) -> tuple[V4, V4]:
    """The motor signals at the step's middle and end: the commands saturated to [0, 1] (a NaN
    command stops that motor: `not 0 <= u` is true for NaN), then the first-order motor lag
    integrated exactly from u0, u = c + (u0 - c) exp(-s / tau), with eh, ef = exp(-h / 2 tau),
    exp(-h / tau)."""
    c0 = c0 if 0.0 <= c0 <= 1.0 else (1.0 if c0 > 1.0 else 0.0)
    c1 = c1 if 0.0 <= c1 <= 1.0 else (1.0 if c1 > 1.0 else 0.0)
    c2 = c2 if 0.0 <= c2 <= 1.0 else (1.0 if c2 > 1.0 else 0.0)
    c3 = c3 if 0.0 <= c3 <= 1.0 else (1.0 if c3 > 1.0 else 0.0)
    um = (c0 + (u0[0] - c0) * eh, c1 + (u0[1] - c1) * eh, c2 + (u0[2] - c2) * eh,
          c3 + (u0[3] - c3) * eh)
    u1 = (c0 + (u0[0] - c0) * ef, c1 + (u0[1] - c1) * ef, c2 + (u0[2] - c2) * ef,
          c3 + (u0[3] - c3) * ef)
    return um, u1


@law
def add_world_force(
    f: Sequence[float], fw: Sequence[float], q: Sequence[float]
) -> tuple[float, float, float, float, float, float]:
    R = quat_to_matrix(q)
    fb0 = R[0][0] * fw[0] + R[1][0] * fw[1] + R[2][0] * fw[2]
    fb1 = R[0][1] * fw[0] + R[1][1] * fw[1] + R[2][1] * fw[2]
    fb2 = R[0][2] * fw[0] + R[1][2] * fw[1] + R[2][2] * fw[2]
    return (f[0] + fb0, f[1] + fb1, f[2] + fb2, f[3], f[4], f[5])
