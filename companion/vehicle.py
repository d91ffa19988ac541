"""The vehicle model: body, rotors (PX4 quad-X numbering), thrust curve and the 2-link arm.

Loaded once from ``firmware_params/vehicles/*.toml`` into immutable dataclasses. The SITL plant
and the companion's controllers read the same file, so the controller believes in exactly the
vehicle the simulator flies unless a user gives it another file on purpose (model mismatch runs).

Frames (docs/design/architecture.md section 3): body x forward, y left, z up (FLU); world z up.
Parameters: docs/design/control.md section 4.4; rotor layout and spin: docs/design/px4_core.md section 4.1
(``10040_sihsim_quadx``: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW).
Thrust curve: PX4 ``THR_MDL_FAC`` (``src/lib/mixer_module/motor_params.c``):
``rel_thrust = fac * u**2 + (1 - fac) * u`` for the normalized motor signal ``u`` in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from companion.config import ConfigError, Table
from companion.jit import law

REPO_ROOT = Path(__file__).resolve().parent.parent
FIRMWARE_PARAMS = REPO_ROOT / "firmware_params"
DEFAULT_VEHICLE = FIRMWARE_PARAMS / "vehicles" / "aerial_manipulator.toml"

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


@dataclass(frozen=True, slots=True)
class Rotor:
    """One rotor. ``yaw_sign`` is the sign of its reaction yaw torque about body +z (FLU):
    -1 for a CCW propeller (seen from above), +1 for CW."""

    number: int  # PX4 motor number, 1..4
    position_m: Vec3
    spin: str  # "ccw" or "cw", seen from above
    yaw_sign: float


@dataclass(frozen=True, slots=True)
class RotorSet:
    max_thrust_n: float
    yaw_moment_per_thrust_m: float  # K_M: reaction torque [N*m] per thrust [N]
    motor_time_constant_s: float
    thr_mdl_fac: float
    rotors: tuple[Rotor, ...]
    # rotor speed [rpm] at full command, for ESC telemetry (ESC_STATUS); None: the ESCs report none
    max_rpm: float | None = None
    # how the in-process torque path's allocation desaturates (companion/control/allocation.py):
    # "collective_first" (docs/design/control.md 1.11) or "attitude_first" (PX4's mixer order)
    desaturation: str = "collective_first"

    def thrust_from_signal(self, u: float) -> float:
        """Rotor thrust [N] for a normalized motor signal u in [0, 1] (PX4 THR_MDL_FAC curve)."""
        return thrust_from_signal(u, self.max_thrust_n, self.thr_mdl_fac)

    def signal_from_thrust(self, thrust_n: float) -> float:
        """Inverse of :meth:`thrust_from_signal`, clipped to [0, 1]."""
        return signal_from_thrust(thrust_n, self.max_thrust_n, self.thr_mdl_fac)


@dataclass(frozen=True, slots=True)
class Link:
    mass_kg: float
    length_m: float
    com_m: float  # distance of the link's CoM from its proximal joint
    inertia_kg_m2: float  # about its CoM, for axes normal to the link (slender rod)


@dataclass(frozen=True, slots=True)
class JointMotion:
    """Arm joint motion. ``prescribed``: q_i(t) = offset + amplitude*sin(2*pi*f*t + phase)
    (docs/design/control.md 4.1: pi/3*sin(2*pi*t) on both joints). ``torque``: spec Eq. (1) dynamics driven by
    joint torques. ``hold``: joints fixed at ``offset``."""

    mode: str
    amplitude_rad: tuple[float, float]
    frequency_hz: tuple[float, float]
    phase_rad: tuple[float, float]
    offset_rad: tuple[float, float]
    viscous_friction_nms: float = 0.0


@dataclass(frozen=True, slots=True)
class Arm:
    enabled: bool
    mount_point_m: Vec3  # joint 1 in the body frame (FLU), relative to the UAV body CoM
    links: tuple[Link, Link]
    coupling: str  # "coupled" (exact Newton-Euler, base motion kept) or "lumped" (docs/design/control.md 1.2)
    motion: JointMotion

    @property
    def mass_kg(self) -> float:
        return sum(link.mass_kg for link in self.links) if self.enabled else 0.0


@dataclass(frozen=True, slots=True)
class VehicleModel:
    name: str
    source: str
    body_mass_kg: float
    inertia_kg_m2: Mat3  # UAV body about its CoM, body frame
    gravity_m_s2: float
    linear_drag_n_per_m_s: Vec3  # body axes
    quadratic_drag_n_per_m2_s2: Vec3  # body axes
    angular_drag_nm_per_rad_s: Vec3
    rotors: RotorSet
    arm: Arm
    extra: dict[str, float] = field(default_factory=dict, compare=False)

    @property
    def total_mass_kg(self) -> float:
        """Body plus arm: the m of spec Eqs. (2)-(5) (m = m_b + 2*m_l = 2.0 kg)."""
        return self.body_mass_kg + self.arm.mass_kg

    @property
    def inertia_diag_kg_m2(self) -> Vec3:
        J = self.inertia_kg_m2
        return (J[0][0], J[1][1], J[2][2])

    def composite_inertia_diag_kg_m2(self, q1: float = 0.0, q2: float = 0.0) -> Vec3:
        """Body + links about the system CoM at joint angles q1, q2 (links as slender rods), the
        inertia the vehicle shows when the joints are not known (default: arm hanging)."""
        if not self.arm.enabled:
            return self.inertia_diag_kg_m2
        x0, y0, z0 = self.arm.mount_point_m
        l1, l2 = self.arm.links
        a2 = q1 + q2
        pts = [(l1.mass_kg, x0 + l1.com_m * math.sin(q1), z0 - l1.com_m * math.cos(q1), l1.inertia_kg_m2, q1),
               (l2.mass_kg, x0 + l1.length_m * math.sin(q1) + l2.com_m * math.sin(a2),
                z0 - l1.length_m * math.cos(q1) - l2.com_m * math.cos(a2), l2.inertia_kg_m2, a2)]
        J = self.inertia_diag_kg_m2
        Jxx, Jyy, Jzz = J
        Sx = Sz = 0.0
        for m, x, z, Ic, a in pts:
            Jxx += m * (y0 * y0 + z * z) + Ic * math.cos(a) ** 2
            Jyy += m * (x * x + z * z) + Ic
            Jzz += m * (x * x + y0 * y0) + Ic * math.sin(a) ** 2
            Sx += m * x
            Sz += m * z
        M = self.total_mass_kg
        return (Jxx - Sz * Sz / M, Jyy - (Sx * Sx + Sz * Sz) / M, Jzz - Sx * Sx / M)

    def allocation_rows(self) -> list[list[float]]:
        """B: rotor thrusts [N] -> (U1 [N], roll, pitch, yaw moment [N*m]) in FLU; rows U1, tau_x, tau_y,
        tau_z, columns rotors 1..4 (thrust, r x thrust with rotors in the body x-y plane, yaw reaction)."""
        rs = self.rotors
        return [[1.0] * len(rs.rotors), [r.position_m[1] for r in rs.rotors], [-r.position_m[0] for r in rs.rotors],
                [r.yaw_sign * rs.yaw_moment_per_thrust_m for r in rs.rotors]]

    @property
    def hover_thrust_per_rotor_n(self) -> float:
        return self.total_mass_kg * self.gravity_m_s2 / len(self.rotors.rotors)


_SPIN_YAW_SIGN = {"ccw": -1.0, "cw": 1.0}


def _positive_definite(J: Mat3) -> bool:
    """Cholesky test of a symmetric 3x3 matrix."""
    a = J[0][0]
    if a <= 0.0:
        return False
    l10 = J[1][0] / math.sqrt(a)
    d1 = J[1][1] - l10 * l10
    if d1 <= 0.0:
        return False
    l20 = J[2][0] / math.sqrt(a)
    l21 = (J[2][1] - l20 * l10) / math.sqrt(d1)
    d2 = J[2][2] - l20 * l20 - l21 * l21
    return d2 > 0.0


def _inertia(t: Table, name: str) -> Mat3:
    raw = t.data.get(name)
    if raw is None:
        raise t.error(name, "3 diagonal numbers or a 3x3 matrix [kg*m^2] (the key is missing)")
    if isinstance(raw, list) and len(raw) == 3 and all(isinstance(r, list) for r in raw):
        rows = []
        for i in range(3):
            sub = Table({"row": raw[i]}, t.path, t.key(f"{name}[{i}]") + ".")
            rows.append(sub.vector("row", 3))
        J: Mat3 = (rows[0], rows[1], rows[2])  # type: ignore[assignment]
        for i in range(3):
            for j in range(3):
                if abs(J[i][j] - J[j][i]) > 1e-12 * max(1.0, abs(J[i][j])):
                    raise t.error(name, "a symmetric inertia matrix", raw)
    else:
        d = t.vector(name, 3, positive=True)
        J = ((d[0], 0.0, 0.0), (0.0, d[1], 0.0), (0.0, 0.0, d[2]))
    if not _positive_definite(J):
        raise t.error(name, "a positive-definite inertia matrix", raw)
    return J


DESATURATIONS = ("collective_first", "attitude_first")  # RotorSet.desaturation


def _rotors(t: Table) -> RotorSet:
    t.unknown_keys(["max_thrust_n", "yaw_moment_per_thrust_m", "motor_time_constant_s",
                    "thr_mdl_fac", "max_rpm", "desaturation", "rotor"])
    max_thrust = t.number("max_thrust_n", positive=True)
    km = t.number("yaw_moment_per_thrust_m", positive=True)
    tau = t.number("motor_time_constant_s", positive=True)
    fac = t.number("thr_mdl_fac", 0.0, lo=0.0, hi=1.0)
    max_rpm = t.number("max_rpm", positive=True) if t.has("max_rpm") else None
    desat = t.string("desaturation", "collective_first", choices=DESATURATIONS)
    rotors = []
    for rt in t.tables("rotor"):
        rt.unknown_keys(["number", "position_m", "spin"])
        number = rt.integer("number", lo=1, hi=8)
        pos = rt.vector("position_m", 3)
        spin = rt.string("spin", choices=("ccw", "cw"))
        rotors.append(Rotor(number, (pos[0], pos[1], pos[2]), spin, _SPIN_YAW_SIGN[spin]))
    if len(rotors) != 4:
        raise t.error("rotor", "exactly 4 [[rotors.rotor]] tables (quad-X)", len(rotors))
    numbers = sorted(r.number for r in rotors)
    if numbers != [1, 2, 3, 4]:
        raise t.error("rotor", "rotor numbers 1, 2, 3, 4 (PX4 motor numbering), each once", numbers)
    rotors.sort(key=lambda r: r.number)
    if sum(r.yaw_sign for r in rotors) != 0.0:
        raise t.error("rotor", "two CCW and two CW rotors (else yaw cannot be controlled)")
    return RotorSet(max_thrust, km, tau, fac, tuple(rotors), max_rpm, desat)


def _arm(t: Table) -> Arm:
    t.unknown_keys(["enabled", "mount_point_m", "coupling", "link", "motion"])
    enabled = t.boolean("enabled", True)
    mount = t.vector("mount_point_m", 3)
    coupling = t.string("coupling", "coupled", choices=("coupled", "lumped"))
    links = []
    for lt in t.tables("link"):
        lt.unknown_keys(["mass_kg", "length_m", "com_m", "inertia_kg_m2"])
        mass = lt.number("mass_kg", positive=True)
        length = lt.number("length_m", positive=True)
        com = lt.number("com_m", nonnegative=True, hi=length)
        default_inertia = mass * length * length / 12.0  # uniform slender rod
        inertia = lt.number("inertia_kg_m2", default_inertia, nonnegative=True)
        links.append(Link(mass, length, com, inertia))
    if len(links) != 2:
        raise t.error("link", "exactly 2 [[arm.link]] tables (2-link arm)", len(links))
    mt = t.table("motion", optional=True)
    mt.unknown_keys(["mode", "amplitude_rad", "frequency_hz", "phase_rad", "offset_rad",
                     "viscous_friction_nms"])
    mode = mt.string("mode", "prescribed", choices=("prescribed", "torque", "hold"))
    amp = mt.vector("amplitude_rad", 2, [math.pi / 3, math.pi / 3], broadcast=True)
    freq = mt.vector("frequency_hz", 2, [1.0, 1.0], nonnegative=True, broadcast=True)
    phase = mt.vector("phase_rad", 2, [0.0, 0.0], broadcast=True)
    offset = mt.vector("offset_rad", 2, [0.0, 0.0], broadcast=True)
    friction = mt.number("viscous_friction_nms", 0.0, nonnegative=True)
    motion = JointMotion(mode, (amp[0], amp[1]), (freq[0], freq[1]), (phase[0], phase[1]),
                         (offset[0], offset[1]), friction)
    return Arm(enabled, (mount[0], mount[1], mount[2]), (links[0], links[1]), coupling, motion)


def load_vehicle(path: str | Path = DEFAULT_VEHICLE) -> VehicleModel:
    """Load and validate a vehicle file. Raises :class:`ConfigError` naming file, key, rule."""
    root = Table.load(path)
    root.unknown_keys(["vehicle", "body", "rotors", "arm"])
    vt = root.table("vehicle")
    vt.unknown_keys(["name", "description"])
    name = vt.string("name")
    bt = root.table("body")
    bt.unknown_keys(["mass_kg", "inertia_kg_m2", "gravity_m_s2", "linear_drag_n_per_m_s",
                     "quadratic_drag_n_per_m2_s2", "angular_drag_nm_per_rad_s"])
    mass = bt.number("mass_kg", positive=True)
    J = _inertia(bt, "inertia_kg_m2")
    g = bt.number("gravity_m_s2", 9.81, positive=True)
    lin = bt.vector("linear_drag_n_per_m_s", 3, [0.0, 0.0, 0.0], nonnegative=True, broadcast=True)
    quad = bt.vector("quadratic_drag_n_per_m2_s2", 3, [0.0, 0.0, 0.0], nonnegative=True,
                     broadcast=True)
    ang = bt.vector("angular_drag_nm_per_rad_s", 3, [0.0, 0.0, 0.0], nonnegative=True,
                    broadcast=True)
    rotors = _rotors(root.table("rotors"))
    arm = _arm(root.table("arm"))
    vm = VehicleModel(name, str(path), mass, J, g, (lin[0], lin[1], lin[2]),
                      (quad[0], quad[1], quad[2]), (ang[0], ang[1], ang[2]), rotors, arm)
    if 4.0 * rotors.max_thrust_n <= vm.total_mass_kg * g:
        raise ConfigError(path, "rotors.max_thrust_n",
                          f"more total thrust than the weight {vm.total_mass_kg * g:.2f} N",
                          rotors.max_thrust_n)
    return vm


@law
def thrust_from_signal(u: float, max_thrust_n: float, k: float) -> float:
    """Rotor thrust [N] at the normalized signal u, clipped to [0, 1]: T_max (k u^2 + (1 - k) u)."""
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return max_thrust_n * (k * u * u + (1.0 - k) * u)


@law
def signal_from_thrust(thrust_n: float, max_thrust_n: float, k: float) -> float:
    """The motor signal u in [0, 1] whose thrust T_max (k u^2 + (1 - k) u) is ``thrust_n`` [N]."""
    y = thrust_n / max_thrust_n
    if y <= 0.0:
        return 0.0
    if y >= 1.0:
        return 1.0
    if k <= 1e-9:
        return y
    b = 1.0 - k
    return (-b + math.sqrt(b * b + 4.0 * k * y)) / (2.0 * k)
