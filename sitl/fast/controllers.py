"""The FTC / NTSM controller step compiled from its laws (``companion/control/ftc_laws.py``, the
functions ``BacksteppingNtsmController`` calls), state in numpy arrays (issue #12). ``CompiledFtc``
mirrors a controller object: the same constants, the same state, the same outputs to the bit
(tests/test_compiled_plant.py); the campaign engine will call ``ftc_step`` inside its run kernels.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from companion import jit
from companion.control.common import ControlOutput, Measurement
from companion.control.ftc import BacksteppingNtsmController
from companion.control.ftc_laws import ftc_attitude_stage, ftc_position_stage
from companion.trajectory import Reference


@jit.law
def ftc_step(C: Any, EP: Any, EA: Any, NP: Any, NA: Any, AP: Any, AA: Any, J: Any, F1: Any, pos: Any, vel: Any,
             eta: Any, x2: Any, bz: Any, rp: Any, rv: Any, ra: Any, yaw_ref: float, yaw_rate_ref: float, dt: float,
             S: Any, Z: Any, out: Any) -> None:
    """One controller step. ``S`` rows (4 wide): 0 rho, 1 b, 2 applied, 3 produced, 4 rho_p, 5 b_p,
    6 s_position, 7 xi|xi_dot, 8 z1, 9 z2 (thrust-axis ESO), 10 [dT, started], 11 s_attitude; ``Z``:
    the position ESO (3 x [z1 z2 z3]) then the attitude ESO. ``out``: U1, U2..U4, phi_d, theta_d."""
    rho, bh, applied, produced = S[0], S[1], S[2], S[3]
    U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot = ftc_position_stage(
        C, EP, NP, AP, pos, vel, eta, x2, bz, rp, rv, ra, yaw_ref, yaw_rate_ref, eta[2], dt, rho, bh,
        S[4][0:3], S[5][0:3], Z[0:3], Z[3:6], S[8][0:3], S[9][0:3], S[10][0:1], S[6][0:3], applied, produced,
        S[7][0:2], S[7][2:4], S[10][1:2])
    ua = ftc_attitude_stage(C, EA, NA, AA, J, F1, eta, x2, x1d, x1d_dot, x1d_ddot, dt, rho, bh, Z[3:6],
                            S[11][0:3], applied, produced)
    applied[0], applied[1], applied[2], applied[3] = U1, ua[0], ua[1], ua[2]
    out[0], out[1], out[2], out[3], out[4], out[5] = U1, ua[0], ua[1], ua[2], phi_d, theta_d


_KERNEL: list[Any] = []


def kernel() -> Any:
    if not _KERNEL:
        _KERNEL.append(jit.kernel(ftc_step))
    return _KERNEL[0]


class CompiledFtc:
    """A ``BacksteppingNtsmController``'s step on the compiled kernel (its constants copied at start;
    ``note_applied`` as the controller's)."""

    def __init__(self, ctrl: BacksteppingNtsmController) -> None:
        self.ctrl = ctrl
        self.kernel = kernel()
        c = ctrl
        self.consts = (c._C, c._eso_p, c._eso_a, c._ntsm_p, c._ntsm_a, c._ad_p, c._ad_a, tuple(c.J), c._f1c)
        self.S = np.zeros((12, 4))
        self.S[0, :] = 1.0
        self.S[2, 0] = self.S[3, 0] = c.m * c.g
        self.S[4, :3] = 1.0
        self.Z = np.zeros((6, 3))
        self.out = np.zeros(6)

    def set_actuator_model(self, time_constant_s: float) -> None:
        self.ctrl.set_actuator_model(time_constant_s)
        self.consts = (self.ctrl._C, *self.consts[1:])

    def note_applied(self, u: Any) -> None:
        self.S[2, :] = (u[0], u[1], u[2], u[3])

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        self.kernel(*self.consts, meas.position_m, meas.velocity_m_s, meas.euler_rad, meas.euler_rates_rad_s,
                    meas.body_z, ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2, ref.yaw_rad,
                    ref.yaw_rate_rad_s, dt, self.S, self.Z, self.out)
        o = self.out
        return ControlOutput(float(o[0]), (float(o[1]), float(o[2]), float(o[3])),
                             (float(o[4]), float(o[5]), ref.yaw_rad))

    @property
    def rho_hat(self) -> list[float]:
        return [float(x) for x in self.S[0]]
