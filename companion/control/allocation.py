"""Quad-X allocation of (U1, tau_x, tau_y, tau_z) to rotor thrusts, with priority desaturation.

Rotor thrusts T = B^-1 U from the vehicle's geometry (B: thrust, r x thrust and the yaw reaction
per rotor, FLU). Saturation to [0, T_max] keeps priorities (docs/design/control.md 1.11 / 5.2 item 8):
collective thrust first, then roll/pitch, then yaw: each lower-priority part is scaled down by the
largest factor in [0, 1] that keeps every rotor inside its limits given the parts above it.
Pure function of floats; the realized U = B T is returned too, for the ESOs ("applied" input).

``desaturation = "attitude_first"`` (the vehicle file's ``[rotors] desaturation``) desaturates as
PX4's mixer does instead (``src/modules/control_allocator/ControlAllocation/
ControlAllocationSequentialDesaturation.cpp``, airmode 0, docs/design/px4_core.md 4.4, the
laws below that the SITL's PX4-like core calls too): roll/pitch kept by cutting the collective (it is
only ever reduced), then roll and pitch reduced if still saturated; then ``mixYaw``: yaw added,
desaturated along yaw against a top raised by 15 % of the range, and the collective cut (reduce
only) to fit what that left above the top. A position loop that saturates the collective then keeps
its attitude authority, and a yaw demand at the top takes lift. (Until this was modelled the yaw
was scaled into what was left, as the default order does: kinder than PX4 to every torque-path
controller that asks for more yaw than the rotors have left.)

``limit_roll_pitch_first`` is the controllers' side (gain files' ``[limits] output_saturation =
"roll_pitch_first"``): a torque-path controller that knows its rotors keeps its own command inside
what they can do before any mixer sees it. The collective is cut (never raised) until the roll/pitch
part fits, and if it cannot fit at any collective, roll and pitch are scaled down *as one vector*.
PX4's sequential desaturation reduces roll before pitch: asked for more pitch than the rotors have, it
drops roll to zero (measured on the heavy-arm ``vehicles`` runs: roll 40 deg off with a 39 N m roll
demand and 0 applied). Scaling the vector keeps the torque's direction, so the larger error keeps
the larger share. Yaw is left to the mixer (it already comes last there).

``output_saturation = "roll_pitch_first_yaw_last"`` adds ``limit_yaw_last``: the yaw torque clipped
to what the rotors have left around that collective and roll/pitch, so that PX4's ``mixYaw`` never
has to cut the collective for it. Without it, on the heavy-arm ``vehicles`` campaign a PX4-order
mixer takes the lift the yaw demand asks for (docs/research-log.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from companion.control.gains import OUTPUT_SATURATIONS
from companion.jit import law
from companion.vehicle import VehicleModel


class QuadXAllocator:
    def __init__(self, vehicle: VehicleModel) -> None:
        rs = vehicle.rotors
        self.t_max = rs.max_thrust_n
        self.attitude_first = rs.desaturation == "attitude_first"
        self.rotors = rs.rotors
        # B rows: U1, tau_x, tau_y, tau_z ; columns: rotors
        B = vehicle.allocation_rows()
        self.B = B
        Binv = _inv4(B)
        # columns of B^-1: the rotor-thrust direction of each generalized input
        self.col = [[Binv[i][j] for i in range(4)] for j in range(4)]

    def allocate(
        self, U: tuple[float, float, float, float] | list[float]
    ) -> tuple[list[float], tuple[float, float, float, float]]:
        """Rotor thrusts [N] for U, and the U they realize."""
        T0, T1, T2, T3, r0, r1, r2, r3 = allocate_quadx(U[0], U[1], U[2], U[3], self.col, self.B, self.t_max,
                                                        self.attitude_first)
        return [T0, T1, T2, T3], (r0, r1, r2, r3)


@law
def allocate_quadx(U0: float, U1_: float, U2: float, U3: float, col: Any, B: Any, tmax: float,
                   attitude_first: bool = False) -> tuple[float, float, float, float, float, float, float, float]:
    """Rotor thrusts [N] T for U = (U1 [N], tau [N*m]) with priority desaturation (collective, then
    roll/pitch, then yaw, each scaled down to fit [0, T_max]; ``attitude_first``: PX4's order, see the
    module docstring), and the U = B T they realize. ``col``: the columns of B^-1."""
    c0, c1, c2, c3 = col[0], col[1], col[2], col[3]
    U1 = min(max(U0, 0.0), 4.0 * tmax)
    if attitude_first:
        t0, t1, t2, t3 = attitude_first_thrusts(U1, U1_, U2, c0, c1, c2, tmax)
        T0, T1, T2, T3 = px4_mix_yaw(t0, t1, t2, t3, U3, c0, c3, tmax)
    else:
        b0, b1, b2, b3 = c0[0] * U1, c0[1] * U1, c0[2] * U1, c0[3] * U1
        p0, p1, p2, p3 = (c1[0] * U1_ + c2[0] * U2, c1[1] * U1_ + c2[1] * U2, c1[2] * U1_ + c2[2] * U2,
                          c1[3] * U1_ + c2[3] * U2)
        k = scale_into_limits((b0, b1, b2, b3), (p0, p1, p2, p3), tmax)
        t0, t1, t2, t3 = b0 + k * p0, b1 + k * p1, b2 + k * p2, b3 + k * p3
        y0, y1, y2, y3 = c3[0] * U3, c3[1] * U3, c3[2] * U3, c3[3] * U3
        k = scale_into_limits((t0, t1, t2, t3), (y0, y1, y2, y3), tmax)
        T0 = min(max(t0 + k * y0, 0.0), tmax)
        T1 = min(max(t1 + k * y1, 0.0), tmax)
        T2 = min(max(t2 + k * y2, 0.0), tmax)
        T3 = min(max(t3 + k * y3, 0.0), tmax)
    r = [0.0, 0.0, 0.0, 0.0]
    for i in range(4):
        r[i] = 0.0 + B[i][0] * T0 + B[i][1] * T1 + B[i][2] * T2 + B[i][3] * T3
    return T0, T1, T2, T3, r[0], r[1], r[2], r[3]


YAW_MARGIN = 0.15  # PX4's MINIMUM_YAW_MARGIN: yaw may reach this share of the range above the top


@law
def px4_mix_yaw(t0: float, t1: float, t2: float, t3: float, U3: float, c0: Any, c3: Any,
                tmax: float) -> tuple[float, float, float, float]:
    """PX4's ``mixYaw`` on the thrusts ``attitude_first_thrusts`` left [N]: the yaw part added,
    desaturated along yaw against a top raised by YAW_MARGIN of the range, then the collective cut
    (reduce only) to fit; the thrusts [N], clipped to [0, T_max]."""
    inv = 1.0 / tmax
    u = [(t0 + c3[0] * U3) * inv, (t1 + c3[1] * U3) * inv, (t2 + c3[2] * U3) * inv, (t3 + c3[3] * U3) * inv]
    if min(u) < 0.0 or max(u) > 1.0:
        top = 1.0 + YAW_MARGIN
        desaturate(u, (c3[0], c3[1], c3[2], c3[3]), (top, top, top, top), False)
        desaturate(u, (-c0[0], -c0[1], -c0[2], -c0[3]), (1.0, 1.0, 1.0, 1.0), True)
    return (min(max(u[0], 0.0), 1.0) * tmax, min(max(u[1], 0.0), 1.0) * tmax, min(max(u[2], 0.0), 1.0) * tmax,
            min(max(u[3], 0.0), 1.0) * tmax)


@law
def attitude_first_thrusts(U1: float, tau_x: float, tau_y: float, c0: Any, c1: Any, c2: Any,
                           tmax: float) -> tuple[float, float, float, float]:
    """The collective and roll/pitch part as PX4's mixer desaturates it (airmode 0): in units of
    T_max, the collective reduced (never raised) until roll/pitch fit, then roll and pitch reduced;
    clipped to [0, T_max] [N], ready for the yaw part."""
    inv = 1.0 / tmax
    u = [(c0[i] * U1 + c1[i] * tau_x + c2[i] * tau_y) * inv for i in range(4)]
    hi = (1.0, 1.0, 1.0, 1.0)
    if min(u) < 0.0 or max(u) > 1.0:
        desaturate(u, (-c0[0], -c0[1], -c0[2], -c0[3]), hi, True)
        desaturate(u, (c1[0], c1[1], c1[2], c1[3]), hi, False)
        desaturate(u, (c2[0], c2[1], c2[2], c2[3]), hi, False)
    return (min(max(u[0], 0.0), 1.0) * tmax, min(max(u[1], 0.0), 1.0) * tmax, min(max(u[2], 0.0), 1.0) * tmax,
            min(max(u[3], 0.0), 1.0) * tmax)


@law
def desaturation_gain(d: Sequence[float], u: Sequence[float], lo: float, hi: Sequence[float]) -> float:
    """PX4's ``computeDesaturationGain``: how much of direction d brings u back into [lo, hi]."""
    k_min = k_max = 0.0
    for i in range(len(u)):
        if abs(d[i]) < 0.2:
            continue
        if u[i] < lo:
            k = (lo - u[i]) / d[i]
            k_min, k_max = min(k_min, k), max(k_max, k)
        if u[i] > hi[i]:
            k = (hi[i] - u[i]) / d[i]
            k_min, k_max = min(k_min, k), max(k_max, k)
    return k_min + k_max


@law
def desaturate(u: Any, d: Sequence[float], hi: Sequence[float], increase_only: bool) -> None:
    """PX4's ``desaturateActuators`` along d, in place: the full gain, then half of what is left."""
    g = desaturation_gain(d, u, 0.0, hi)
    if increase_only and g < 0.0:
        return
    for i in range(len(u)):
        u[i] += g * d[i]
    g = desaturation_gain(d, u, 0.0, hi)
    for i in range(len(u)):
        u[i] += 0.5 * g * d[i]


@law
def scale_into_limits(base: Any, extra: Any, tmax: float) -> float:
    """Largest k in [0, 1] with 0 <= base + k*extra <= tmax for every rotor."""
    k = 1.0
    for i in range(4):
        b, d = base[i], extra[i]
        if d > 0.0 and b + d > tmax:
            k = min(k, max(0.0, (tmax - b) / d))
        elif d < 0.0 and b + d < 0.0:
            k = min(k, max(0.0, -b / d))
    return k


def _inv4(M: list[list[float]]) -> list[list[float]]:
    """Gauss-Jordan inverse of a 4x4 matrix (once, at set-up)."""
    n = 4
    A = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(M)]
    for c in range(n):
        p = max(range(c, n), key=lambda r: abs(A[r][c]))
        if abs(A[p][c]) < 1e-12:
            raise ValueError("rotor geometry gives a singular allocation matrix")
        A[c], A[p] = A[p], A[c]
        pv = A[c][c]
        A[c] = [x / pv for x in A[c]]
        for r in range(n):
            if r != c:
                f = A[r][c]
                A[r] = [a - f * b for a, b in zip(A[r], A[c], strict=True)]
    return [row[n:] for row in A]


def px4_normalized_mix(vehicle: VehicleModel) -> list[list[float]]:
    """PX4's normalized mixing matrix for this rotor geometry (docs/design/px4_core.md 4.2-4.3, from
    ``ControlAllocationPseudoInverse.cpp``): mix = pinv(B) with B the FLU effectiveness per unit
    thrust, roll/pitch columns scaled by max(roll_scale, pitch_scale) with
    scale = sqrt(|column|^2 / (n / 2)), the yaw column by its largest entry, the thrust column by
    its mean magnitude; entries below 1e-3 set to 0. Rows: motors; columns: roll, pitch, yaw, thrust.
    One source of truth: the SITL's mixer and the companion's torque output both use it."""
    import numpy as np

    rs = vehicle.rotors
    n = len(rs.rotors)
    B = np.zeros((4, n))
    for i, r in enumerate(rs.rotors):
        B[0, i] = r.position_m[1]
        B[1, i] = -r.position_m[0]
        B[2, i] = r.yaw_sign * rs.yaw_moment_per_thrust_m
        B[3, i] = 1.0
    mix = np.linalg.pinv(B)
    s_rp = max(np.sqrt(np.sum(mix[:, 0] ** 2) / (n / 2.0)), np.sqrt(np.sum(mix[:, 1] ** 2) / (n / 2.0)))
    mix[:, 0] /= s_rp
    mix[:, 1] /= s_rp
    mix[:, 2] /= float(np.max(mix[:, 2]))
    mix[:, 3] /= float(np.mean(np.abs(mix[:, 3])))
    mix[np.abs(mix) < 1e-3] = 0.0
    return [[float(x) for x in row] for row in mix]


def normalized_torque_scale_nm(vehicle: VehicleModel) -> tuple[float, float, float]:
    """Body torque [N*m] (FLU) of a unit normalized roll, pitch, yaw command through PX4's mix at
    full rotor thrust: what SET_ACTUATOR_CONTROL_TARGET controls[0..2] = 1 means physically."""
    mix = px4_normalized_mix(vehicle)
    rs = vehicle.rotors
    out = []
    for axis in range(3):
        tau = 0.0
        for i, r in enumerate(rs.rotors):
            lever = (r.position_m[1], -r.position_m[0], r.yaw_sign * rs.yaw_moment_per_thrust_m)[axis]
            tau += lever * mix[i][axis] * rs.max_thrust_n
        out.append(tau)
    return (out[0], out[1], out[2])


def ardupilot_torque_scale_nm(vehicle: VehicleModel) -> tuple[float, float, float]:
    """Body torque [N*m] (FLU magnitudes) of a unit roll, pitch, yaw output of ArduPilot's rate PIDs
    through AP_MotorsMatrix's factors, normalised so that the largest is 0.5 (``normalise_rpy_factors``):
    roll factor 0.5 y / max|y|, pitch 0.5 x / max|x|, yaw 0.5 (sign of the rotor's reaction torque)."""
    rs = vehicle.rotors
    ys = [r.position_m[1] for r in rs.rotors]
    xs = [r.position_m[0] for r in rs.rotors]
    t = rs.max_thrust_n
    roll = 0.5 * t * sum(y * y for y in ys) / max(abs(y) for y in ys)
    pitch = 0.5 * t * sum(x * x for x in xs) / max(abs(x) for x in xs)
    yaw = 0.5 * t * len(rs.rotors) * rs.yaw_moment_per_thrust_m
    return (roll, pitch, yaw)


def output_limit_constants(vehicle: VehicleModel, mode: str) -> tuple[float, ...]:
    """``limit_roll_pitch_first`` / ``limit_yaw_last``'s constants L for this vehicle: (the mode's
    index in OUTPUT_SATURATIONS, T_max [N], then the collective, roll, pitch and yaw columns of
    B^-1, 4 rotors each)."""
    a = QuadXAllocator(vehicle)
    return (float(OUTPUT_SATURATIONS.index(mode)), a.t_max, *a.col[0], *a.col[1], *a.col[2], *a.col[3])


@law
def limit_yaw_last(L: Any, U1: float, tau_x: float, tau_y: float, tau_z: float) -> float:
    """tau_z [N*m] clipped so that no rotor leaves [0, T_max] around U1 [N] and (tau_x, tau_y) as
    ``limit_roll_pitch_first`` left them (module docstring); never more yaw than asked nor the
    other sign. Unchanged unless L[0] is 2 ("roll_pitch_first_yaw_last")."""
    if L[0] != 2.0:
        return tau_z
    tmax = L[1]
    zlo, zhi = -1e30, 1e30
    for i in range(4):
        base = L[2 + i] * U1 + L[6 + i] * tau_x + L[10 + i] * tau_y
        y = L[14 + i]
        if y > 1e-12:
            zlo, zhi = max(zlo, -base / y), min(zhi, (tmax - base) / y)
        elif y < -1e-12:
            zlo, zhi = max(zlo, (tmax - base) / y), min(zhi, -base / y)
    if zlo > zhi:  # the rest does not fit either (a rotor the collective does not reach): no yaw
        return 0.0
    lo, hi = min(zlo, 0.0), max(zhi, 0.0)
    return hi if tau_z > hi else (lo if tau_z < lo else tau_z)


@law
def limit_roll_pitch_first(L: Any, U0: float, tau_x: float, tau_y: float) -> tuple[float, float, float]:
    """(U1 [N], tau_x, tau_y [N*m]) kept inside the rotors' [0, T_max] (module docstring): the
    collective cut (never raised) until roll/pitch fit, else roll/pitch scaled as one vector at the
    collective that fits the most of it. Unchanged when already inside or when L[0] is 0."""
    if L[0] == 0.0:
        return U0, tau_x, tau_y
    tmax = L[1]
    U1 = min(max(U0, 0.0), 4.0 * tmax)
    hi, lo = 1e30, -1e30  # the collectives at which a rotor reaches T_max, 0
    p0 = L[6] * tau_x + L[10] * tau_y
    p1 = L[7] * tau_x + L[11] * tau_y
    p2 = L[8] * tau_x + L[12] * tau_y
    p3 = L[9] * tau_x + L[13] * tau_y
    for c, p in ((L[2], p0), (L[3], p1), (L[4], p2), (L[5], p3)):
        if c > 1e-9:  # a rotor the collective does not reach is left to the scaling below
            hi = min(hi, (tmax - p) / c)
            lo = max(lo, -p / c)
    if lo <= hi:
        U1 = min(U1, hi)
        if lo <= U1:
            return U1, tau_x, tau_y
    else:
        U1 = min(U1, 0.5 * (lo + hi))
    k = scale_into_limits((L[2] * U1, L[3] * U1, L[4] * U1, L[5] * U1), (p0, p1, p2, p3), tmax)
    return U1, k * tau_x, k * tau_y


def hover_torque_authority_nm(vehicle: VehicleModel) -> tuple[float, float]:
    """The largest roll and pitch torque [N*m] the rotors give with the collective at the vehicle's
    weight (each axis alone, every rotor inside [0, T_max])."""
    a = QuadXAllocator(vehicle)
    w = vehicle.total_mass_kg * vehicle.gravity_m_s2
    base = (a.col[0][0] * w, a.col[0][1] * w, a.col[0][2] * w, a.col[0][3] * w)
    big = 1e3  # N*m: far beyond any rotor set's torque, scaled back into the limits
    out = []
    for axis in (1, 2):
        c = a.col[axis]
        out.append(big * scale_into_limits(base, (c[0] * big, c[1] * big, c[2] * big, c[3] * big), a.t_max))
    return (out[0], out[1])
