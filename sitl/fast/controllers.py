"""The FTC / NTSM controller step compiled from its laws (``companion/control/ftc_laws.py``, the
functions ``BacksteppingNtsmController`` calls), state in numpy arrays. ``CompiledFtc``
mirrors a controller object: the same constants, the same state, the same outputs to the bit
(tests/test_compiled_plant.py); the campaign engine will call ``ftc_step`` inside its run kernels.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba.core.errors import TypingError  # this module runs only where numba is (companion.jit)

from companion import jit
from companion.control.allocation import limit_roll_pitch_first, limit_yaw_last
from companion.control.common import ControlOutput, Measurement
from companion.control.ftc import BacksteppingNtsmController
from companion.control.ftc_laws import ftc_attitude_stage, ftc_position_stage
from companion.trajectory import Reference


@jit.law
def ftc_step(C: Any, EP: Any, EA: Any, NP: Any, NA: Any, AP: Any, AA: Any, J: Any, F1: Any, L: Any, SCH: Any,
             pos: Any, vel: Any, eta: Any, x2: Any, bz: Any, rp: Any, rv: Any, ra: Any, yaw_ref: float,
             yaw_rate_ref: float, dt: float, S: Any, Z: Any, out: Any) -> None:
    """One controller step. ``S`` rows (4 wide): 0 rho, 1 b, 2 applied, 3 produced, 4 rho_p, 5 b_p,
    6 s_position, 7 xi|xi_dot, 8 z1, 9 z2 (thrust-axis ESO), 10 [dT, started, authority envelope],
    11 s_attitude; ``Z``:
    the position ESO (3 x [z1 z2 z3]) then the attitude ESO. ``out``: U1, U2..U4, phi_d, theta_d."""
    rho, bh, applied, produced = S[0], S[1], S[2], S[3]
    U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot = ftc_position_stage(
        C, EP, NP, AP, SCH, pos, vel, eta, x2, bz, rp, rv, ra, yaw_ref, yaw_rate_ref, eta[2], dt, rho, bh,
        S[4][0:3], S[5][0:3], Z[0:3], Z[3:6], S[8][0:3], S[9][0:3], S[10][0:1], S[6][0:3], applied, produced,
        S[7][0:2], S[7][2:4], S[10][1:2], S[10][2:3], -1.0)
    ua = ftc_attitude_stage(C, EA, NA, AA, J, F1, eta, x2, x1d, x1d_dot, x1d_ddot, dt, rho, bh, Z[3:6],
                            S[11][0:3], applied, produced)
    U1, tx, ty = limit_roll_pitch_first(L, U1, ua[0], ua[1])
    tz = limit_yaw_last(L, U1, tx, ty, ua[2])
    applied[0], applied[1], applied[2], applied[3] = U1, tx, ty, tz
    out[0], out[1], out[2], out[3], out[4], out[5] = U1, tx, ty, tz, phi_d, theta_d


@jit.law
def ftc_consts(a: Any) -> Any:
    """The constants tuple (C, EP, EA, NP, NA, AP, AA, J, F1) from ``flat_consts``'s array: one array
    crosses into the kernel in 0.2 us where the nested tuples took 1.6 us (measured)."""
    C = (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8] != 0.0, a[9] != 0.0, a[10] != 0.0, a[11] != 0.0,
         a[12] != 0.0)
    EP = ((a[13], a[14], a[15]), (a[16], a[17], a[18]), (a[19], a[20], a[21]), a[22], a[23], a[24], a[25], a[26])
    EA = ((a[27], a[28], a[29]), (a[30], a[31], a[32]), (a[33], a[34], a[35]), a[36], a[37], a[38], a[39], a[40])
    NP = ((a[41], a[42], a[43], a[44], a[45], a[46], a[47], a[48], a[49]),
          (a[50], a[51], a[52], a[53], a[54], a[55], a[56], a[57], a[58]),
          (a[59], a[60], a[61], a[62], a[63], a[64], a[65], a[66], a[67]))
    NA = ((a[68], a[69], a[70], a[71], a[72], a[73], a[74], a[75], a[76]),
          (a[77], a[78], a[79], a[80], a[81], a[82], a[83], a[84], a[85]),
          (a[86], a[87], a[88], a[89], a[90], a[91], a[92], a[93], a[94]))
    AP = (a[95], a[96], a[97], a[98], a[99], a[100])
    AA = (a[101], a[102], a[103], a[104], a[105], a[106])
    J = (a[107], a[108], a[109])
    F1 = (a[110], a[111], a[112])
    L = (a[113], a[114], a[115], a[116], a[117], a[118], a[119], a[120], a[121], a[122], a[123], a[124], a[125],
         a[126], a[127], a[128], a[129], a[130])
    SCH = (a[131], a[132], a[133], a[134])
    return C, EP, EA, NP, NA, AP, AA, J, F1, L, SCH


N_FLAT = 135


def flat_consts(consts: tuple[Any, ...]) -> np.ndarray:
    """``ftc_consts``'s array from the constants tuple (the flags as 1.0 / 0.0)."""
    out: list[float] = []

    def add(x: Any) -> None:
        if isinstance(x, tuple | list):
            for y in x:
                add(y)
        else:
            out.append(float(x))

    add(consts)
    if len(out) != N_FLAT:
        raise ValueError(f"the FTC's constants have {len(out)} numbers, ftc_consts reads {N_FLAT}")
    return np.array(out)


def normalized(x: Any) -> Any:
    """The constants with every int as a float (bools kept): one kernel type for every gain file."""
    if isinstance(x, tuple | list):
        return tuple(normalized(y) for y in x)
    if isinstance(x, bool):
        return x
    return float(x)


@jit.law
def ftc_step_flat(a: Any, pos: Any, vel: Any, eta: Any, x2: Any, bz: Any, rp: Any, rv: Any, ra: Any, yaw_ref: float,
                  yaw_rate_ref: float, dt: float, S: Any, Z: Any, out: Any) -> None:
    """``ftc_step`` with the constants as ``flat_consts``'s array (``CompiledFtc.step``'s kernel)."""
    C, EP, EA, NP, NA, AP, AA, J, F1, L, SCH = ftc_consts(a)
    ftc_step(C, EP, EA, NP, NA, AP, AA, J, F1, L, SCH, pos, vel, eta, x2, bz, rp, rv, ra, yaw_ref, yaw_rate_ref, dt,
             S, Z, out)


_KERNEL: list[Any] = []


def kernel() -> Any:
    if not _KERNEL:
        _KERNEL.append(jit.kernel(ftc_step_flat))
    return _KERNEL[0]


class CompiledFtc:
    """A ``BacksteppingNtsmController``'s step on the compiled kernel (its constants copied at start;
    ``note_applied`` as the controller's)."""

    def __init__(self, ctrl: BacksteppingNtsmController) -> None:
        self.ctrl = ctrl
        self.kernel = kernel()
        c = ctrl
        self.consts = normalized((c._C, c._eso_p, c._eso_a, c._ntsm_p, c._ntsm_a, c._ad_p, c._ad_a, tuple(c.J),
                                  c._f1c, c._L, c._sch))
        self.flat = flat_consts(self.consts)
        self.S = np.zeros((12, 4))
        self.S[0, :] = 1.0
        self.S[2, 0] = self.S[3, 0] = c.m * c.g
        self.S[4, :3] = 1.0
        self.Z = np.zeros((6, 3))
        self.out = np.zeros(6)

    def set_actuator_model(self, time_constant_s: float) -> None:
        self.ctrl.set_actuator_model(time_constant_s)
        self.consts = (normalized(self.ctrl._C), *self.consts[1:])
        self.flat = flat_consts(self.consts)

    def note_applied(self, u: Any) -> None:
        self.S[2, :] = (u[0], u[1], u[2], u[3])

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        args = (meas.position_m, meas.velocity_m_s, meas.euler_rad, meas.euler_rates_rad_s, meas.body_z,
                ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2, ref.yaw_rad, ref.yaw_rate_rad_s, dt)
        try:
            self.kernel(self.flat, *args, self.S, self.Z, self.out)
        except TypingError:  # raised before the kernel runs (ints in a tuple, say): as floats
            self.kernel(self.flat, *normalized(args), self.S, self.Z, self.out)
        o = self.out.tolist()
        return ControlOutput(o[0], (o[1], o[2], o[3]), (o[4], o[5], ref.yaw_rad))

    @property
    def rho_hat(self) -> list[float]:
        return [float(x) for x in self.S[0]]

    @property
    def b_hat(self) -> list[float]:
        return [float(x) for x in self.S[1]]

    @property
    def adaptive(self) -> bool:
        return bool(self.ctrl.adaptive)

    @property
    def name(self) -> str:
        return self.ctrl.name

    def write_back(self) -> None:
        """The kernel's state into the controller object (its lists, as its own steps leave them)."""
        c, S, Z = self.ctrl, self.S.tolist(), self.Z.tolist()
        c.rho_hat, c.b_hat, c.applied, c.produced = S[0], S[1], S[2], S[3]
        c.rho_p, c.b_p, c.s_position, c.s_attitude = S[4][:3], S[5][:3], S[6][:3], S[11][:3]
        c._xi, c._xi_dot, c.ta_z1, c.ta_z2 = S[7][:2], S[7][2:], S[8][:3], S[9][:3]
        c._dT, c._started, c._env = [S[10][0]], [S[10][1]], [S[10][2]]
        c.eso_position, c.eso_attitude = Z[:3], Z[3:]
