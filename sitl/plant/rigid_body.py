"""6-DOF rigid body of the aerial manipulator: state derivative and one RK4 step (hot path).

State (13 floats): position p and velocity v in the world frame (z up), attitude quaternion
(w, x, y, z) body-to-world (no Euler singularity), body rates w (FLU). docs/design/control.md Eq. (2)
with the arm's effect from ``arm.arm_terms`` (exact coupled Newton-Euler or docs/design/control.md 1.2 lumped).

Written with plain floats and tuples: small numpy arrays cost ~10x more per step at this size
(measured in ``sitl bench``). Forces that depend only on time (rotor thrusts after the motor
lag, the prescribed arm) are evaluated by the caller once per distinct stage time and passed in.

Derivative with the arm terms A (see ``arm.arm_terms``), body-frame non-gravitational force F
and applied torque tau:
    Q      = w x (w x S) + 2 w x S_dot + S_ddot
    rhs    = tau - w x (Jp w + h_rel) - M w - c0 + S x (Q - F) / m + Sg x g_b
    w_dot  = A^-1 rhs
    a_body = (F - Q - w_dot x S) / m,   p_ddot = R a_body + g_world
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from companion.jit import law

Deriv = tuple[float, ...]  # 13 floats: p_dot, v_dot, q_dot, w_dot


def derivative(
    x: Sequence[float],
    Fx: float,
    Fy: float,
    Fz: float,
    tx: float,
    ty: float,
    tz: float,
    A: Sequence[float],
    m_inv: float,
    g: float,
    drag: tuple[float, float, float, float, float, float] | None,
    ang_drag: tuple[float, float, float] | None,
) -> Deriv:
    """Time derivative of the 13-float state x under body force F (N, without gravity) and
    body torque tau (N*m). ``drag`` = (linear xyz, quadratic xyz) body-axis coefficients."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
    # rotation body -> world
    yy = qy * qy
    zz = qz * qz
    xx = qx * qx
    xy = qx * qy
    xz = qx * qz
    yz = qy * qz
    wqx = qw * qx
    wqy = qw * qy
    wqz = qw * qz
    R00 = 1.0 - 2.0 * (yy + zz)
    R01 = 2.0 * (xy - wqz)
    R02 = 2.0 * (xz + wqy)
    R10 = 2.0 * (xy + wqz)
    R11 = 1.0 - 2.0 * (xx + zz)
    R12 = 2.0 * (yz - wqx)
    R20 = 2.0 * (xz - wqy)
    R21 = 2.0 * (yz + wqx)
    R22 = 1.0 - 2.0 * (xx + yy)
    if drag is not None:
        bvx = R00 * vx + R10 * vy + R20 * vz
        bvy = R01 * vx + R11 * vy + R21 * vz
        bvz = R02 * vx + R12 * vy + R22 * vz
        Fx -= (drag[0] + drag[3] * abs(bvx)) * bvx
        Fy -= (drag[1] + drag[4] * abs(bvy)) * bvy
        Fz -= (drag[2] + drag[5] * abs(bvz)) * bvz
    if ang_drag is not None:
        tx -= ang_drag[0] * wx
        ty -= ang_drag[1] * wy
        tz -= ang_drag[2] * wz
    (Sx, Sy, Sz, Sdx, Sdy, Sdz, Q0x, Q0y, Q0z,
     Jxx, Jyy, Jzz, Jxy, Jxz, Jyz, hx, hy, hz,
     M00, M01, M02, M10, M11, M12, M20, M21, M22,
     c0x, c0y, c0z,
     Ixx, Iyy, Izz, Ixy, Ixz, Iyz,
     Sgx, Sgy, Sgz) = A  # fmt: skip
    # Q = w x (w x S) + 2 w x S_dot + S_ddot
    wSx = wy * Sz - wz * Sy
    wSy = wz * Sx - wx * Sz
    wSz = wx * Sy - wy * Sx
    Qx = wy * wSz - wz * wSy + 2.0 * (wy * Sdz - wz * Sdy) + Q0x
    Qy = wz * wSx - wx * wSz + 2.0 * (wz * Sdx - wx * Sdz) + Q0y
    Qz = wx * wSy - wy * wSx + 2.0 * (wx * Sdy - wy * Sdx) + Q0z
    # angular momentum about the base CoM, and the gyroscopic term
    Hx = Jxx * wx + Jxy * wy + Jxz * wz + hx
    Hy = Jxy * wx + Jyy * wy + Jyz * wz + hy
    Hz = Jxz * wx + Jyz * wy + Jzz * wz + hz
    dx = (Qx - Fx) * m_inv
    dy = (Qy - Fy) * m_inv
    dz = (Qz - Fz) * m_inv
    gbx = -g * R20
    gby = -g * R21
    gbz = -g * R22
    rx = (tx - (wy * Hz - wz * Hy) - (M00 * wx + M01 * wy + M02 * wz) - c0x
          + (Sy * dz - Sz * dy) + (Sgy * gbz - Sgz * gby))
    ry = (ty - (wz * Hx - wx * Hz) - (M10 * wx + M11 * wy + M12 * wz) - c0y
          + (Sz * dx - Sx * dz) + (Sgz * gbx - Sgx * gbz))
    rz = (tz - (wx * Hy - wy * Hx) - (M20 * wx + M21 * wy + M22 * wz) - c0z
          + (Sx * dy - Sy * dx) + (Sgx * gby - Sgy * gbx))
    alx = Ixx * rx + Ixy * ry + Ixz * rz
    aly = Ixy * rx + Iyy * ry + Iyz * rz
    alz = Ixz * rx + Iyz * ry + Izz * rz
    abx = (Fx - Qx - (aly * Sz - alz * Sy)) * m_inv
    aby = (Fy - Qy - (alz * Sx - alx * Sz)) * m_inv
    abz = (Fz - Qz - (alx * Sy - aly * Sx)) * m_inv
    return (
        vx,
        vy,
        vz,
        R00 * abx + R01 * aby + R02 * abz,
        R10 * abx + R11 * aby + R12 * abz,
        R20 * abx + R21 * aby + R22 * abz - g,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        alx,
        aly,
        alz,
    )


@law
def derivative_planar(x: Sequence[float], P: Sequence[float]) -> Deriv:
    """``derivative`` for the planar coupled case (see ``arm.arm_terms_planar``); no drag.
    P = (Fx, Fy, Fz, tx, ty, tz, <21 planar arm terms>, 1/m, g). About 2x faster."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
    (Fx, Fy, Fz, tx, ty, tz, Sx, Sz, Sdx, Sdz, Q0x, Q0z, Jxx, Jyy, Jzz, Jxz, hy,
     M00, M02, M11, M20, M22, c0y, Ixx, Iyy, Izz, Ixz, m_inv, g) = P  # fmt: skip
    yy = qy * qy
    zz = qz * qz
    xx = qx * qx
    R00 = 1.0 - 2.0 * (yy + zz)
    R01 = 2.0 * (qx * qy - qw * qz)
    R02 = 2.0 * (qx * qz + qw * qy)
    R10 = 2.0 * (qx * qy + qw * qz)
    R11 = 1.0 - 2.0 * (xx + zz)
    R12 = 2.0 * (qy * qz - qw * qx)
    R20 = 2.0 * (qx * qz - qw * qy)
    R21 = 2.0 * (qy * qz + qw * qx)
    R22 = 1.0 - 2.0 * (xx + yy)
    wSx = wy * Sz
    wSy = wz * Sx - wx * Sz
    wSz = -wy * Sx
    Qx = wy * wSz - wz * wSy + 2.0 * wy * Sdz + Q0x
    Qy = wz * wSx - wx * wSz + 2.0 * (wz * Sdx - wx * Sdz)
    Qz = wx * wSy - wy * wSx - 2.0 * wy * Sdx + Q0z
    Hx = Jxx * wx + Jxz * wz
    Hy = Jyy * wy + hy
    Hz = Jxz * wx + Jzz * wz
    dx = (Qx - Fx) * m_inv
    dy = (Qy - Fy) * m_inv
    dz = (Qz - Fz) * m_inv
    rx = tx - (wy * Hz - wz * Hy) - (M00 * wx + M02 * wz) - Sz * dy
    ry = ty - (wz * Hx - wx * Hz) - M11 * wy - c0y + Sz * dx - Sx * dz
    rz = tz - (wx * Hy - wy * Hx) - (M20 * wx + M22 * wz) + Sx * dy
    alx = Ixx * rx + Ixz * rz
    aly = Iyy * ry
    alz = Ixz * rx + Izz * rz
    abx = (Fx - Qx - aly * Sz) * m_inv
    aby = (Fy - Qy - (alz * Sx - alx * Sz)) * m_inv
    abz = (Fz - Qz + aly * Sx) * m_inv
    return (
        vx,
        vy,
        vz,
        R00 * abx + R01 * aby + R02 * abz,
        R10 * abx + R11 * aby + R12 * abz,
        R20 * abx + R21 * aby + R22 * abz - g,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        alx,
        aly,
        alz,
    )


@law
def derivative_planar_lumped(x: Sequence[float], P: Sequence[float]) -> Deriv:
    """Rigid body of mass m and inertia J plus docs/design/control.md 1.2's lumped arm wrench (planar arm), also
    the no-arm case (all arm terms 0). P = (Fx, Fy, Fz, tx, ty, tz, Sddx, Sddz, Jxx, Jyy, Jzz,
    Jxz, c0y, J^-1 xx, yy, zz, xz, Sx, Sz, 1/m, g):
        a = R (F - S_ddot) / m + g_w,   w_dot = J^-1 (tau - w x J w - c0 + S x g_b)."""
    _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = x
    (Fx, Fy, Fz, tx, ty, tz, Sddx, Sddz, Jxx, Jyy, Jzz, Jxz, c0y,
     Ixx, Iyy, Izz, Ixz, Sx, Sz, m_inv, g) = P  # fmt: skip
    yy = qy * qy
    zz = qz * qz
    xx = qx * qx
    R00 = 1.0 - 2.0 * (yy + zz)
    R01 = 2.0 * (qx * qy - qw * qz)
    R02 = 2.0 * (qx * qz + qw * qy)
    R10 = 2.0 * (qx * qy + qw * qz)
    R11 = 1.0 - 2.0 * (xx + zz)
    R12 = 2.0 * (qy * qz - qw * qx)
    R20 = 2.0 * (qx * qz - qw * qy)
    R21 = 2.0 * (qy * qz + qw * qx)
    R22 = 1.0 - 2.0 * (xx + yy)
    Hx = Jxx * wx + Jxz * wz
    Hy = Jyy * wy
    Hz = Jxz * wx + Jzz * wz
    gbx = -g * R20
    gby = -g * R21
    gbz = -g * R22
    rx = tx - (wy * Hz - wz * Hy) - Sz * gby
    ry = ty - (wz * Hx - wx * Hz) - c0y + Sz * gbx - Sx * gbz
    rz = tz - (wx * Hy - wy * Hx) + Sx * gby
    abx = (Fx - Sddx) * m_inv
    aby = Fy * m_inv
    abz = (Fz - Sddz) * m_inv
    return (
        vx,
        vy,
        vz,
        R00 * abx + R01 * aby + R02 * abz,
        R10 * abx + R11 * aby + R12 * abz,
        R20 * abx + R21 * aby + R22 * abz - g,
        0.5 * (-qx * wx - qy * wy - qz * wz),
        0.5 * (qw * wx + qy * wz - qz * wy),
        0.5 * (qw * wy - qx * wz + qz * wx),
        0.5 * (qw * wz + qx * wy - qy * wx),
        Ixx * rx + Ixz * rz,
        Iyy * ry,
        Ixz * rx + Izz * rz,
    )


def general_stage(
    m_inv: float,
    g: float,
    drag: tuple[float, float, float, float, float, float] | None,
    ang_drag: tuple[float, float, float] | None,
) -> Callable[[Sequence[float], Sequence[float]], Deriv]:
    """Wrap ``derivative`` as f(x, P) with P = (F(3), tau(3), <39 arm terms>)."""

    def f(x: Sequence[float], P: Sequence[float]) -> Deriv:
        return derivative(x, P[0], P[1], P[2], P[3], P[4], P[5], P[6:], m_inv, g, drag, ang_drag)

    return f


@law
def rk4_step(
    f: Callable[[Sequence[float], Sequence[float]], Deriv],
    x: Sequence[float],
    h: float,
    P0: Sequence[float],
    P1: Sequence[float],
    P2: Sequence[float],
    k1: Deriv | None = None,
) -> list[float]:
    """One classical RK4 step of x_dot = f(x, P) with the stage parameters P0, P1, P2 at
    t, t + h/2, t + h. ``k1`` may be passed in when the caller already evaluated f(x, P0).
    The quaternion is renormalized. The stage sums are written out: a 13-element
    comprehension costs twice as much."""
    x0, x1, x2, x3, x4, x5, x6, x7, x8, x9, x10, x11, x12 = x
    if k1 is None:
        k1 = f(x, P0)
    hh = 0.5 * h
    a = k1
    k2 = f(
        (x0 + hh * a[0], x1 + hh * a[1], x2 + hh * a[2], x3 + hh * a[3], x4 + hh * a[4],
         x5 + hh * a[5], x6 + hh * a[6], x7 + hh * a[7], x8 + hh * a[8], x9 + hh * a[9],
         x10 + hh * a[10], x11 + hh * a[11], x12 + hh * a[12]),
        P1)  # fmt: skip
    b = k2
    k3 = f(
        (x0 + hh * b[0], x1 + hh * b[1], x2 + hh * b[2], x3 + hh * b[3], x4 + hh * b[4],
         x5 + hh * b[5], x6 + hh * b[6], x7 + hh * b[7], x8 + hh * b[8], x9 + hh * b[9],
         x10 + hh * b[10], x11 + hh * b[11], x12 + hh * b[12]),
        P1)  # fmt: skip
    c = k3
    d = f(
        (x0 + h * c[0], x1 + h * c[1], x2 + h * c[2], x3 + h * c[3], x4 + h * c[4],
         x5 + h * c[5], x6 + h * c[6], x7 + h * c[7], x8 + h * c[8], x9 + h * c[9],
         x10 + h * c[10], x11 + h * c[11], x12 + h * c[12]),
        P2)  # fmt: skip
    h6 = h / 6.0
    qw = x6 + h6 * (a[6] + 2.0 * (b[6] + c[6]) + d[6])
    qx = x7 + h6 * (a[7] + 2.0 * (b[7] + c[7]) + d[7])
    qy = x8 + h6 * (a[8] + 2.0 * (b[8] + c[8]) + d[8])
    qz = x9 + h6 * (a[9] + 2.0 * (b[9] + c[9]) + d[9])
    n = (qw * qw + qx * qx + qy * qy + qz * qz) ** -0.5
    return [
        x0 + h6 * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
        x1 + h6 * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
        x2 + h6 * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
        x3 + h6 * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
        x4 + h6 * (a[4] + 2.0 * (b[4] + c[4]) + d[4]),
        x5 + h6 * (a[5] + 2.0 * (b[5] + c[5]) + d[5]),
        qw * n,
        qx * n,
        qy * n,
        qz * n,
        x10 + h6 * (a[10] + 2.0 * (b[10] + c[10]) + d[10]),
        x11 + h6 * (a[11] + 2.0 * (b[11] + c[11]) + d[11]),
        x12 + h6 * (a[12] + 2.0 * (b[12] + c[12]) + d[12]),
    ]
