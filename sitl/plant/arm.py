"""The 2-link arm under the body: joint motion, kinematics, spec Eq. (1) dynamics and its
coupling into the base.

Geometry (docs/design/control.md 1.1): joint 1 at ``mount_point_m`` (body frame, FLU), both joint axes
parallel to body y, q = 0 hanging straight down, q2 relative to link 1. Link i's CoM is at
``r_ci = r0 + ...`` with the unit direction d = [sin a, 0, -cos a] (a = q1, q1+q2). That direction
is a rotation by -a about +y, so a link's angular velocity relative to the body is -a_dot*e_y
(the spec writes "+q_ddot about body y"; the sign is immaterial for magnitudes but we keep the
physically consistent one).

Two couplings of the arm into the base (``arm.coupling`` in the vehicle file):

* ``coupled`` (default, the physics): the base and the links form one multibody system with the
  joints prescribed. Newton-Euler for every body, with **all** base-motion terms kept (base linear
  and angular acceleration, centripetal w x (w x r), Coriolis 2 w x r_dot, the links' own rotational
  inertia). Eliminating the base acceleration leaves a 3x3 system in the body angular
  acceleration whose matrix is the composite inertia about the system CoM (parallel-axis theorem).
  The per-time parts are computed here (:func:`arm_terms`), the state-dependent parts in the
  rigid-body derivative (``rigid_body.py``).
* ``lumped`` (docs/design/control.md 1.2 verbatim): rigid body of mass m = m_b + sum m_l and the UAV's inertia J, plus
  the reaction wrench F = -sum m_l a_ci, tau = sum r_ci x m_l (g_b - a_ci) - sum I_c w_dot_i
  (base-rotation terms neglected, the link weight counted once through m*g). This is the model the
  paper's reproduction and docs/design/control.md 4.8's reference figures use.

``torque`` mode integrates spec Eq. (1) (M q_ddot + C q_dot + G(q, g_b) + F_v q_dot = tau_j) on
the body treated as non-accelerating for the arm (gravity enters through the current attitude);
the base still feels the arm's full reaction through the chosen coupling.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from companion.jit import law
from companion.vehicle import Arm, JointMotion

TWO_PI = 2.0 * math.pi

JointState = tuple[float, float, float, float, float, float]  # q1, q2, qd1, qd2, qdd1, qdd2
ArmTerms = tuple[float, ...]


class ArmParams:
    """Constants of one arm, unpacked for speed."""

    __slots__ = ("I1", "I2", "L1", "enabled", "lc1", "lc2", "m1", "m2", "mass", "motion", "r0")

    def __init__(self, arm: Arm) -> None:
        l1, l2 = arm.links
        self.enabled = arm.enabled
        self.m1, self.m2 = l1.mass_kg, l2.mass_kg
        self.L1 = l1.length_m
        self.lc1, self.lc2 = l1.com_m, l2.com_m
        self.I1, self.I2 = l1.inertia_kg_m2, l2.inertia_kg_m2
        self.r0 = arm.mount_point_m
        self.mass = arm.mass_kg
        self.motion: JointMotion = arm.motion


def prescribed_joints(motion: JointMotion, t: Any, m: Any = math) -> Any:
    """q, q_dot, q_ddot of the prescribed motion q_i = c_i + A_i sin(2 pi f_i t + phi_i).
    ``t`` may be a numpy array with ``m = numpy`` (vectorized look-ahead in the plant)."""
    if motion.mode == "hold":
        return (motion.offset_rad[0], motion.offset_rad[1], 0.0, 0.0, 0.0, 0.0)
    w1 = TWO_PI * motion.frequency_hz[0]
    w2 = TWO_PI * motion.frequency_hz[1]
    x1 = w1 * t + motion.phase_rad[0]
    x2 = w2 * t + motion.phase_rad[1]
    return sine_joints(motion.offset_rad[0], motion.offset_rad[1], motion.amplitude_rad[0],
                       motion.amplitude_rad[1], w1, w2, m.sin(x1), m.cos(x1), m.sin(x2), m.cos(x2))


@law
def sine_joints(c1: Any, c2: Any, a1: Any, a2: Any, w1: Any, w2: Any, s1: Any, co1: Any, s2: Any,
                co2: Any) -> tuple[Any, Any, Any, Any, Any, Any]:
    """q_i = c_i + a_i sin(x_i) with x_i = w_i t + phi_i, given sin and cos of x_i: (q1, q2, qd1,
    qd2, qdd1, qdd2). Floats or numpy arrays."""
    return (c1 + a1 * s1, c2 + a2 * s2, a1 * w1 * co1, a2 * w2 * co2, -a1 * w1 * w1 * s1,
            -a2 * w2 * w2 * s2)


def link_kinematics(ap: ArmParams, js: Sequence[float]) -> tuple[tuple[float, ...], ...]:
    """Body-frame CoM position, velocity, acceleration of both links (x, z components; y is the
    mount's y) and each link's direction angle a, a_dot, a_ddot.

    Returns ((x1, z1, vx1, vz1, ax1, az1, a1, ad1, add1), (same for link 2)).
    """
    q1, q2, qd1, qd2, qdd1, qdd2 = js[0], js[1], js[2], js[3], js[4], js[5]
    s1, c1 = math.sin(q1), math.cos(q1)
    a12 = q1 + q2
    ad12 = qd1 + qd2
    add12 = qdd1 + qdd2
    s12, c12 = math.sin(a12), math.cos(a12)
    x0, _, z0 = ap.r0
    lc1, lc2, L1 = ap.lc1, ap.lc2, ap.L1
    # d/dt of l*[sin a, 0, -cos a] = l*[cos a * ad, 0, sin a * ad]
    # d2/dt2 = l*[cos a*add - sin a*ad^2, 0, sin a*add + cos a*ad^2]
    qd1s = qd1 * qd1
    ad12s = ad12 * ad12
    link1 = (
        x0 + lc1 * s1,
        z0 - lc1 * c1,
        lc1 * c1 * qd1,
        lc1 * s1 * qd1,
        lc1 * (c1 * qdd1 - s1 * qd1s),
        lc1 * (s1 * qdd1 + c1 * qd1s),
        q1,
        qd1,
        qdd1,
    )
    link2 = (
        x0 + L1 * s1 + lc2 * s12,
        z0 - L1 * c1 - lc2 * c12,
        L1 * c1 * qd1 + lc2 * c12 * ad12,
        L1 * s1 * qd1 + lc2 * s12 * ad12,
        L1 * (c1 * qdd1 - s1 * qd1s) + lc2 * (c12 * add12 - s12 * ad12s),
        L1 * (s1 * qdd1 + c1 * qd1s) + lc2 * (s12 * add12 + c12 * ad12s),
        a12,
        ad12,
        add12,
    )
    return link1, link2


def arm_terms(
    ap: ArmParams,
    js: Sequence[float],
    total_mass_kg: float,
    J_body: Sequence[Sequence[float]],
    J_body_inv: Sequence[Sequence[float]],
    coupling: str,
) -> ArmTerms:
    """Everything of the arm's effect on the base that depends on time (joint state) only.

    Layout (39 floats), used by ``rigid_body.derivative``:
    S(3) S_dot(3) S_ddot(3) | Jp xx,yy,zz,xy,xz,yz | h_rel(3) | M (3x3 row-major) | c0(3) |
    A^-1 xx,yy,zz,xy,xz,yz | Sg(3).
    """
    if not ap.enabled:
        return no_arm_terms(J_body, J_body_inv)
    k1, k2 = link_kinematics(ap, js)
    y0 = ap.r0[1]
    m1, m2 = ap.m1, ap.m2
    # first moments of mass and their rates (body frame)
    Sx = m1 * k1[0] + m2 * k2[0]
    Sy = (m1 + m2) * y0
    Sz = m1 * k1[1] + m2 * k2[1]
    Sdx = m1 * k1[2] + m2 * k2[2]
    Sdz = m1 * k1[3] + m2 * k2[3]
    Sddx = m1 * k1[4] + m2 * k2[4]
    Sddz = m1 * k1[5] + m2 * k2[5]
    # sum m r x r_ddot (r = (x, y0, z), r_ddot = (ax, 0, az))
    rxa_x = m1 * (y0 * k1[5]) + m2 * (y0 * k2[5])
    rxa_y = m1 * (k1[1] * k1[4] - k1[0] * k1[5]) + m2 * (k2[1] * k2[4] - k2[0] * k2[5])
    rxa_z = m1 * (-y0 * k1[4]) + m2 * (-y0 * k2[4])
    # link rotational inertia (slender rods): I_i = Ic (E - d d^T), d = (sin a, 0, -cos a);
    # relative angular velocity -a_dot e_y.
    Ic1, Ic2 = ap.I1, ap.I2
    sa1, ca1 = math.sin(k1[6]), math.cos(k1[6])
    sa2, ca2 = math.sin(k2[6]), math.cos(k2[6])
    h_rel_y = -(Ic1 * k1[7] + Ic2 * k2[7])
    c_h_y = -(Ic1 * k1[8] + Ic2 * k2[8])
    c0x, c0y, c0z = rxa_x, rxa_y + c_h_y, rxa_z
    if coupling == "lumped":
        J = J_body
        Ji = J_body_inv
        return (
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, Sddx, 0.0, Sddz,
            J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2],
            0.0, 0.0, 0.0,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            c0x, c0y, c0z,
            Ji[0][0], Ji[1][1], Ji[2][2], Ji[0][1], Ji[0][2], Ji[1][2],
            Sx, Sy, Sz,
        )  # fmt: skip
    # d = (sin a, 0, -cos a): I_xx = Ic (1 - s^2) = Ic c^2, I_zz = Ic s^2, I_xz = Ic s c
    Isxx = Ic1 * ca1 * ca1 + Ic2 * ca2 * ca2
    Iszz = Ic1 * sa1 * sa1 + Ic2 * sa2 * sa2
    Isxz = Ic1 * sa1 * ca1 + Ic2 * sa2 * ca2
    Isyy = Ic1 + Ic2
    # time derivatives (a_dot): d/dt(c^2) = -2 s c ad, d/dt(s^2) = 2 s c ad, d/dt(s c) = (c^2 - s^2) ad
    dIxx = -2.0 * (Ic1 * sa1 * ca1 * k1[7] + Ic2 * sa2 * ca2 * k2[7])
    dIzz = -dIxx
    dIxz = Ic1 * (ca1 * ca1 - sa1 * sa1) * k1[7] + Ic2 * (ca2 * ca2 - sa2 * sa2) * k2[7]
    # point-mass inertia about the base CoM: sum m (|r|^2 E - r r^T)
    x1, z1, x2, z2 = k1[0], k1[1], k2[0], k2[1]
    yy0 = y0 * y0
    Jpxx = m1 * (yy0 + z1 * z1) + m2 * (yy0 + z2 * z2)
    Jpyy = m1 * (x1 * x1 + z1 * z1) + m2 * (x2 * x2 + z2 * z2)
    Jpzz = m1 * (x1 * x1 + yy0) + m2 * (x2 * x2 + yy0)
    Jpxy = -(m1 * x1 + m2 * x2) * y0
    Jpxz = -(m1 * x1 * z1 + m2 * x2 * z2)
    Jpyz = -(m1 * z1 + m2 * z2) * y0
    Jxx = J_body[0][0] + Jpxx + Isxx
    Jyy = J_body[1][1] + Jpyy + Isyy
    Jzz = J_body[2][2] + Jpzz + Iszz
    Jxy = J_body[0][1] + Jpxy
    Jxz = J_body[0][2] + Jpxz + Isxz
    Jyz = J_body[1][2] + Jpyz
    # sum m r x (w x r_dot) = K w with K = sum m ((r . r_dot) E - r_dot r^T); M = 2 K + dI/dt
    v1x, v1z, v2x, v2z = k1[2], k1[3], k2[2], k2[3]
    rv = m1 * (x1 * v1x + z1 * v1z) + m2 * (x2 * v2x + z2 * v2z)
    Kxx = rv - (m1 * v1x * x1 + m2 * v2x * x2)
    Kxy = -(m1 * v1x + m2 * v2x) * y0
    Kxz = -(m1 * v1x * z1 + m2 * v2x * z2)
    Kyx = 0.0
    Kyy = rv
    Kyz = 0.0
    Kzx = -(m1 * v1z * x1 + m2 * v2z * x2)
    Kzy = -(m1 * v1z + m2 * v2z) * y0
    Kzz = rv - (m1 * v1z * z1 + m2 * v2z * z2)
    M = (
        2.0 * Kxx + dIxx, 2.0 * Kxy, 2.0 * Kxz + dIxz,
        2.0 * Kyx, 2.0 * Kyy, 2.0 * Kyz,
        2.0 * Kzx + dIxz, 2.0 * Kzy, 2.0 * Kzz + dIzz,
    )  # fmt: skip
    # composite inertia about the system CoM: A = Jp - (|S|^2 E - S S^T) / m
    im = 1.0 / total_mass_kg
    SS = Sx * Sx + Sy * Sy + Sz * Sz
    Axx = Jxx - (SS - Sx * Sx) * im
    Ayy = Jyy - (SS - Sy * Sy) * im
    Azz = Jzz - (SS - Sz * Sz) * im
    Axy = Jxy + Sx * Sy * im
    Axz = Jxz + Sx * Sz * im
    Ayz = Jyz + Sy * Sz * im
    inv = sym3_inverse(Axx, Ayy, Azz, Axy, Axz, Ayz)
    return (
        Sx, Sy, Sz, Sdx, 0.0, Sdz, Sddx, 0.0, Sddz,
        Jxx, Jyy, Jzz, Jxy, Jxz, Jyz,
        0.0, h_rel_y, 0.0,
        *M,
        c0x, c0y, c0z,
        *inv,
        0.0, 0.0, 0.0,
    )  # fmt: skip


def sym3_inverse(
    a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, float, float, float, float, float]:
    """Inverse of the symmetric matrix [[a, d, e], [d, b, f], [e, f, c]] as (xx, yy, zz, xy, xz, yz)."""
    A = b * c - f * f
    B = e * f - d * c
    C = d * f - b * e
    det = a * A + d * B + e * C
    if not det > 0.0:
        raise ValueError("composite inertia is not positive definite")
    idet = 1.0 / det
    return (
        A * idet,
        (a * c - e * e) * idet,
        (a * b - d * d) * idet,
        B * idet,
        C * idet,
        (d * e - a * f) * idet,
    )


def no_arm_terms(J_body: Sequence[Sequence[float]], J_body_inv: Sequence[Sequence[float]]) -> ArmTerms:
    J, Ji = J_body, J_body_inv
    return (
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        J[0][0], J[1][1], J[2][2], J[0][1], J[0][2], J[1][2],
        0.0, 0.0, 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        0.0, 0.0, 0.0,
        Ji[0][0], Ji[1][1], Ji[2][2], Ji[0][1], Ji[0][2], Ji[1][2],
        0.0, 0.0, 0.0,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Spec Eq. (1): joint-space dynamics, for the torque-driven arm and for logging joint torques.


def mass_matrix(ap: ArmParams, q2: float) -> tuple[float, float, float]:
    """(M11, M12, M22) of docs/design/control.md 1.1 (Spong, relative angles), general link parameters."""
    c2 = math.cos(q2)
    m2, L1, lc1, lc2 = ap.m2, ap.L1, ap.lc1, ap.lc2
    M11 = ap.m1 * lc1 * lc1 + m2 * (L1 * L1 + lc2 * lc2 + 2.0 * L1 * lc2 * c2) + ap.I1 + ap.I2
    M12 = m2 * (lc2 * lc2 + L1 * lc2 * c2) + ap.I2
    M22 = m2 * lc2 * lc2 + ap.I2
    return M11, M12, M22


def coriolis_times_qdot(ap: ArmParams, q2: float, qd1: float, qd2: float) -> tuple[float, float]:
    """C(q, q_dot) q_dot of docs/design/control.md 1.1: h = -m2 L1 lc2 sin q2."""
    h = -ap.m2 * ap.L1 * ap.lc2 * math.sin(q2)
    return (h * qd2 * qd1 + h * (qd1 + qd2) * qd2, -h * qd1 * qd1)


def gravity_torque(ap: ArmParams, q1: float, q2: float, g_body: Sequence[float]) -> tuple[float, float]:
    """G(q) for gravity g_body (body frame, m/s^2): G = -sum m_i Jv_i^T g_b.
    For a level base (g_b = (0, 0, -g)) this is docs/design/control.md 1.1's G1, G2."""
    gx, gz = g_body[0], g_body[2]
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    p1 = c1 * gx + s1 * gz
    p12 = c12 * gx + s12 * gz
    G2 = -ap.m2 * ap.lc2 * p12
    G1 = -(ap.m1 * ap.lc1 * p1 + ap.m2 * ap.L1 * p1) + G2
    return G1, G2


def joint_acceleration(
    ap: ArmParams, q1: float, q2: float, qd1: float, qd2: float,
    tau1: float, tau2: float, g_body: Sequence[float],
) -> tuple[float, float]:
    """q_ddot = M^-1 (tau - C q_dot - G - F_v q_dot) (spec Eq. 1 with tau_d = 0)."""
    M11, M12, M22 = mass_matrix(ap, q2)
    c1, c2 = coriolis_times_qdot(ap, q2, qd1, qd2)
    G1, G2 = gravity_torque(ap, q1, q2, g_body)
    fv = ap.motion.viscous_friction_nms
    r1 = tau1 - c1 - G1 - fv * qd1
    r2 = tau2 - c2 - G2 - fv * qd2
    det = M11 * M22 - M12 * M12
    return ((M22 * r1 - M12 * r2) / det, (M11 * r2 - M12 * r1) / det)


def joint_torques(ap: ArmParams, js: Sequence[float], g_body: Sequence[float]) -> tuple[float, float]:
    """Inverse dynamics: the joint torques that produce the joint state js (for logging)."""
    q1, q2, qd1, qd2, qdd1, qdd2 = js[0], js[1], js[2], js[3], js[4], js[5]
    M11, M12, M22 = mass_matrix(ap, q2)
    c1, c2 = coriolis_times_qdot(ap, q2, qd1, qd2)
    G1, G2 = gravity_torque(ap, q1, q2, g_body)
    fv = ap.motion.viscous_friction_nms
    return (M11 * qdd1 + M12 * qdd2 + c1 + G1 + fv * qd1, M12 * qdd1 + M22 * qdd2 + c2 + G2 + fv * qd2)


def held_base_wrench(
    ap: ArmParams, js: Sequence[float], g_body: Sequence[float]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Force [N] and moment [N*m] (about the body origin, body frame) that the arm exerts on a
    base held still: F = sum m_i (g_b - a_ci) = g_b * m_arm - (momentum rate of the links),
    tau = sum r_ci x m_i (g_b - a_ci) - sum (d/dt link spin momentum)."""
    k1, k2 = link_kinematics(ap, js)
    y0 = ap.r0[1]
    fx = fy = fz = tx = ty = tz = 0.0
    for k, m, Ic in ((k1, ap.m1, ap.I1), (k2, ap.m2, ap.I2)):
        gx = m * (g_body[0] - k[4])
        gy = m * g_body[1]
        gz = m * (g_body[2] - k[5])
        fx += gx
        fy += gy
        fz += gz
        rx, ry, rz = k[0], y0, k[1]
        tx += ry * gz - rz * gy
        ty += rz * gx - rx * gz + Ic * k[8]  # minus d/dt(-Ic a_dot e_y)
        tz += rx * gy - ry * gx
    return (fx, fy, fz), (tx, ty, tz)


def spec_arm_wrench(
    ap: ArmParams, js: Sequence[float], g_body: Sequence[float]
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """docs/design/control.md 1.2 reaction wrench with the arm mass lumped into m: the held-base wrench minus the
    link weight in the force (the weight is in m*g already)."""
    (fx, fy, fz), tau = held_base_wrench(ap, js, g_body)
    m = ap.mass
    return (fx - m * g_body[0], fy - m * g_body[1], fz - m * g_body[2]), tau


def arm_terms_planar(
    ap: ArmParams,
    js: Sequence[Any],
    total_mass_kg: float,
    J_body: Sequence[Sequence[float]],
    J_body_inv: Sequence[Sequence[float]],
    coupling: str,
    m: Any = math,
) -> tuple[Any, ...]:
    """The same quantities as :func:`arm_terms` for the common planar case (mount on the body's
    x-z plane, y0 = 0, and a body inertia without xy/yz products): S_y, h_x, h_z, c0_x, c0_z and
    the xy/yz parts of Jp, M and A^-1 vanish. Layouts:

    * coupled (``rigid_body.derivative_planar``): Sx Sz Sdx Sdz Sddx Sddz | Jxx Jyy Jzz Jxz | hy |
      M00 M02 M11 M20 M22 | c0y | A^-1 xx yy zz xz
    * lumped, or no arm (``rigid_body.derivative_planar_lumped``): Sddx Sddz | Jxx Jyy Jzz Jxz |
      c0y | J^-1 xx yy zz xz | Sx Sz

    Works element-wise on numpy arrays of joint states with ``m = numpy`` (the plant's look-ahead).
    The composite inertia is positive definite by construction (the vehicle loader checks J and
    the masses). Tested against :func:`arm_terms` (tests/test_plant.py)."""
    J = J_body
    Ji = J_body_inv
    if not ap.enabled:
        return (0.0, 0.0, J[0][0], J[1][1], J[2][2], J[0][2], 0.0,
                Ji[0][0], Ji[1][1], Ji[2][2], Ji[0][2], 0.0, 0.0)
    q1, q2 = js[0], js[1]
    a2 = q1 + q2
    T = planar_arm_terms(ap.m1, ap.m2, ap.L1, ap.lc1, ap.lc2, ap.I1, ap.I2, ap.r0[0], ap.r0[2],
                         J[0][0], J[1][1], J[2][2], J[0][2], total_mass_kg, js[2], js[3], js[4], js[5],
                         m.sin(q1), m.cos(q1), m.sin(a2), m.cos(a2))
    if coupling == "lumped":
        return lumped_arm_terms(T, J[0][0], J[1][1], J[2][2], J[0][2], Ji[0][0], Ji[1][1], Ji[2][2], Ji[0][2])
    return T


@law
def lumped_arm_terms(T: tuple[Any, ...], J00: float, J11: float, J22: float, J02: float, Ji00: float,
                     Ji11: float, Ji22: float, Ji02: float) -> tuple[Any, ...]:
    """The lumped layout of :func:`arm_terms_planar` from the coupled one (``planar_arm_terms``)."""
    return (T[4], T[5], J00, J11, J22, J02, T[16], Ji00, Ji11, Ji22, Ji02, T[0], T[1])


@law
def planar_arm_terms(m1: float, m2: float, L1: float, lc1: float, lc2: float, Ic1: float, Ic2: float,
                     x0: float, z0: float, J00: float, J11: float, J22: float, J02: float,
                     total_mass_kg: float, qd1: Any, qd2: Any, qdd1: Any, qdd2: Any, s1: Any, c1: Any,
                     s2: Any, c2: Any) -> tuple[Any, ...]:
    """The coupled layout of :func:`arm_terms_planar` (21 terms) from the link parameters, the joint
    rates and accelerations and sin/cos of the link angles a1 = q1, a2 = q1 + q2. Floats or numpy
    arrays (one source for the CPython look-ahead and the compiled kernels)."""
    ad2 = qd1 + qd2
    add2 = qdd1 + qdd2
    qd1s = qd1 * qd1
    ad2s = ad2 * ad2
    # link CoM position, velocity, acceleration (body x, z)
    x1 = x0 + lc1 * s1
    z1 = z0 - lc1 * c1
    v1x = lc1 * c1 * qd1
    v1z = lc1 * s1 * qd1
    t1x = c1 * qdd1 - s1 * qd1s
    t1z = s1 * qdd1 + c1 * qd1s
    a1x = lc1 * t1x
    a1z = lc1 * t1z
    x2 = x0 + L1 * s1 + lc2 * s2
    z2 = z0 - L1 * c1 - lc2 * c2
    v2x = L1 * c1 * qd1 + lc2 * c2 * ad2
    v2z = L1 * s1 * qd1 + lc2 * s2 * ad2
    a2x = L1 * t1x + lc2 * (c2 * add2 - s2 * ad2s)
    a2z = L1 * t1z + lc2 * (s2 * add2 + c2 * ad2s)
    mx1, mz1, mx2, mz2 = m1 * x1, m1 * z1, m2 * x2, m2 * z2
    Sx = mx1 + mx2
    Sz = mz1 + mz2
    c0y = mz1 * a1x - mx1 * a1z + mz2 * a2x - mx2 * a2z - (Ic1 * qdd1 + Ic2 * add2)
    Sddx = m1 * a1x + m2 * a2x
    Sddz = m1 * a1z + m2 * a2z
    Ic1s1, Ic2s2 = Ic1 * s1, Ic2 * s2
    Ic1c1, Ic2c2 = Ic1 * c1, Ic2 * c2
    Jpxx = mz1 * z1 + mz2 * z2
    Jpzz = mx1 * x1 + mx2 * x2
    Jxx = J00 + Jpxx + Ic1c1 * c1 + Ic2c2 * c2
    Jyy = J11 + Jpxx + Jpzz + Ic1 + Ic2
    Jzz = J22 + Jpzz + Ic1s1 * s1 + Ic2s2 * s2
    Jxz = J02 - (mx1 * z1 + mx2 * z2) + Ic1s1 * c1 + Ic2s2 * c2
    dIxx = -2.0 * (Ic1s1 * c1 * qd1 + Ic2s2 * c2 * ad2)
    dIxz = (Ic1c1 * c1 - Ic1s1 * s1) * qd1 + (Ic2c2 * c2 - Ic2s2 * s2) * ad2
    kxx = mx1 * v1x + mx2 * v2x
    kzz = mz1 * v1z + mz2 * v2z
    rv = kxx + kzz
    im = 1.0 / total_mass_kg
    Axx = Jxx - Sz * Sz * im
    Azz = Jzz - Sx * Sx * im
    Axz = Jxz + Sx * Sz * im
    Ayy = Jyy - (Sx * Sx + Sz * Sz) * im
    idet = 1.0 / (Axx * Azz - Axz * Axz)
    return (
        Sx, Sz, m1 * v1x + m2 * v2x, m1 * v1z + m2 * v2z, Sddx, Sddz,
        Jxx, Jyy, Jzz, Jxz,
        -(Ic1 * qd1 + Ic2 * ad2),
        2.0 * (rv - kxx) + dIxx,
        dIxz - 2.0 * (mz1 * v1x + mz2 * v2x),
        2.0 * rv,
        dIxz - 2.0 * (mx1 * v1z + mx2 * v2z),
        2.0 * (rv - kzz) - dIxx,
        c0y,
        Azz * idet, 1.0 / Ayy, Axx * idet, -Axz * idet,
    )  # fmt: skip
