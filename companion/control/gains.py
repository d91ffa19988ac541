"""Controller gain sets: ``firmware_params/controllers/*.toml``.

Loaded into frozen dataclasses and validated against docs/design/control.md 5.1: 1 < mu < 2,
0 < lambda < 1, positive gains, 0 < zeta1, zeta2 < 1, v > 0, rho_min in (0, 1), and an ESO whose
linear-zone error polynomial s^3 + k1 s^2 + (k2 / v^(1-z1)) s + k3 / v^(1-z2) is Hurwitz. A
violation raises :class:`~companion.config.ConfigError` naming the file, the key and the rule.

A gain file states either absolute gains (the paper's files: kp [N/m], bias_max [N], c1 [1/s]) or
what does not depend on the airframe, from which ``companion/control/derive.py`` computes the
absolute ones for a vehicle: a PID loop as ``omega_n_rad_s``, ``zeta`` and
``ki_per_s3`` (kp = m w^2, kd = 2 zeta w m, ki = m ki_per_s3; J per axis for attitude), an
adaptation bound as ``bias_max_fraction`` (of the hover weight m g, or of the roll/pitch torque at
full thrust), the rates stage's roll/pitch c1 as ``c1_fraction`` of the autopilot's rate-loop
crossover. Such gains carry ``needs_vehicle`` until derived; no controller takes them before.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from companion.config import ConfigError, Table
from companion.vehicle import FIRMWARE_PARAMS

CONTROLLERS_DIR = FIRMWARE_PARAMS / "controllers"
# the paper's gain sets (pid, ntsm, ftc): what `sitl experiment paper` flies by default
PAPER_GAINS_DIR = CONTROLLERS_DIR / "paper"
# What `companion run --controller ftc|pid` flies on each output path when no --gains is given: the one
# place the defaults live (firmware_params/controllers/README.md says why each). rates: the tuned
# thrust-axis FTC; torque: the tuned composite-inertia FTC with the thrust-axis ESO; pid: the paper's.
DEFAULT_GAINS: dict[str, dict[str, Path]] = {
    "rates": {"ftc": CONTROLLERS_DIR / "rates" / "ftc_tuned.toml", "pid": PAPER_GAINS_DIR / "pid.toml"},
    "torque": {"ftc": CONTROLLERS_DIR / "torque" / "ftc_tuned.toml", "pid": PAPER_GAINS_DIR / "pid.toml"},
}


def default_gains_file(output: str, controller: str) -> Path:
    """The gain file ``companion run`` flies for ``controller`` ("ftc" or "pid") on ``output``
    ("rates" or "torque") when none is given."""
    try:
        return DEFAULT_GAINS[output][controller]
    except KeyError:
        raise ValueError(f"no default gain file for controller {controller!r} on the {output!r} path "
                         f"(paths: {', '.join(DEFAULT_GAINS)}; controllers: ftc, pid)") from None

V3 = tuple[float, float, float]


@dataclass(frozen=True)
class RatesStage:
    """The rates cascade's kinematic attitude stage (companion/control/rates.py): eta_dot_cmd =
    eta_d_dot - c1 e1 - k1 sig^lambda(e1); c1 [1/s] per roll/pitch/yaw, bounded by the rate loop.
    ``c1_fraction``: roll/pitch c1 = c1_fraction * w_L (the rate loop's crossover, derive.py); c1[2]
    (yaw) stays absolute. ``yaw_yield_from``: the share of the full collective above which the yaw
    rate setpoint yields to the measured yaw rate (rates.yaw_yield; 1: never)."""

    c1: V3
    k1: V3
    c1_fraction: float | None = None
    yaw_yield_from: float = 1.0


@dataclass(frozen=True)
class LoopShape:
    """A PID loop by its closed-loop shape, per axis: natural frequency [rad/s], damping, and the
    integral gain per unit mass or inertia [1/s^3]."""

    omega_n_rad_s: V3
    zeta: V3
    ki_per_s3: V3


@dataclass(frozen=True)
class NtsmAxisGains:
    """Sliding surface s = e + gamma^-1 sig^mu(e_dot) and reaching law b1 s + b2 sig^lambda(s)."""

    gamma: V3
    mu: V3
    lam: V3
    b1: V3
    b2: V3


@dataclass(frozen=True)
class AdaptationGains:
    """Eqs. 28-29 / 38-39 with projection; leakage and dead zone are our optional additions."""

    delta: float
    sigma: float
    rho_min: float
    bias_max: float  # N for the thrust channel, N*m for torques
    leakage: float = 0.0  # -k_l (rho_hat - 1) and -k_l b_hat [1/s]
    dead_zone: float = 0.0  # adaptation frozen while |s_i| < dead_zone
    variant: str = "B"  # position only: "A" (3-vector rho_p) or "B" (scalar rho1, docs/design/control.md 1.10)
    bias_max_fraction: float | None = None  # bias_max from the vehicle (derive.py); bias_max 0 until then


@dataclass(frozen=True)
class EsoGains:
    kappa1: V3
    kappa2: V3
    kappa3: V3
    zeta1: float
    zeta2: float
    v: float
    # position only: "world" (Eqs. 33-40: one ESO per world axis) or "thrust_axis" (docs/design/control.md
    # 2.6.1: one scalar thrust error along the measured body z axis; kappa*[0] are its gains)
    form: str = "world"


@dataclass(frozen=True)
class AuthoritySchedule:
    """``[position.authority_schedule]`` (ours): the position stage's feedback (and the FTC's
    horizontal ESO compensation) scaled by max(min_scale, 1 - E)^exponent, E the decaying peak of the
    load: on the torque path the FTC's attitude ESO roll/pitch disturbance over the vehicle's hover
    authority, on the rates path the share of the rate demand MC_*RATE_MAX clips (the FTC and the
    PID; ftc_laws.authority_scale). exponent 0: off (the paper's)."""

    exponent: float = 0.0
    envelope_time_s: float = 1.0  # the peak's decay time constant [s]
    min_scale: float = 0.2


@dataclass(frozen=True)
class FtcGains:
    """The proposed FTC; with ``adaptive`` and ``eso`` off it is the NTSM baseline (docs/design/control.md 3.2)."""

    name: str
    source: str
    position: NtsmAxisGains
    attitude: NtsmAxisGains
    position_adaptation: AdaptationGains
    attitude_adaptation: AdaptationGains
    position_eso: EsoGains
    attitude_eso: EsoGains
    adaptive: bool
    eso: bool
    filter_omega_rad_s: float
    filter_zeta: float
    tilt_max_deg: float
    kind: str = "ftc"
    rates: RatesStage | None = None  # [rates]: the rates cascade's attitude stage (None: the default)
    # yaw used to turn the force vector into roll/pitch (Eqs. 44-45): "reference" (psi_d, the
    # spec) or "measured" (psi: the tilt then points the thrust right while yaw lags, as PX4's
    # tilt-prioritized attitude control does)
    extraction_yaw: str = "reference"
    derived_for: str | None = None  # the vehicle the airframe-dependent gains were derived for
    # the inertia the attitude law divides by and multiplies with: "body" (Eq. 4's J, the UAV alone:
    # the paper's) or "composite" (the body with the arm hanging, J_c of docs/design/control.md 2.7)
    attitude_inertia: str = "body"
    # the torque path's command before the mixer: "mixer" (sent as computed, the mixer desaturates)
    # or "roll_pitch_first" (kept inside the rotors' limits by the controller: allocation.py)
    output_saturation: str = "mixer"
    authority_schedule: AuthoritySchedule = AuthoritySchedule()

    @property
    def needs_vehicle(self) -> bool:
        relative = (self.position_adaptation.bias_max_fraction is not None
                    or self.attitude_adaptation.bias_max_fraction is not None
                    or (self.rates is not None and self.rates.c1_fraction is not None))
        return relative and self.derived_for is None


@dataclass(frozen=True)
class PidGains:
    name: str
    source: str
    kp_position: V3  # N/m
    kd_position: V3  # N/(m/s)
    ki_position: V3  # N/(m*s)
    kp_attitude: V3  # N*m/rad
    kd_attitude: V3
    ki_attitude: V3
    filter_omega_rad_s: float
    filter_zeta: float
    tilt_max_deg: float
    kind: str = "pid"
    extraction_yaw: str = "reference"
    rates: RatesStage | None = None
    position_shape: LoopShape | None = None  # kp/kd/ki_position from the vehicle (0 until derived)
    attitude_shape: LoopShape | None = None
    derived_for: str | None = None
    output_saturation: str = "mixer"  # as FtcGains.output_saturation
    # as FtcGains'; the PID has no attitude ESO, so only the rates path's load drives it
    authority_schedule: AuthoritySchedule = AuthoritySchedule()

    @property
    def needs_vehicle(self) -> bool:
        relative = (self.position_shape is not None or self.attitude_shape is not None
                    or (self.rates is not None and self.rates.c1_fraction is not None))
        return relative and self.derived_for is None


Gains = FtcGains | PidGains
# [limits] output_saturation, torque path (companion/control/allocation.py): the mixer alone, the
# command kept inside the rotors with roll/pitch first, and with the yaw clipped to what is left
OUTPUT_SATURATIONS = ("mixer", "roll_pitch_first", "roll_pitch_first_yaw_last")


def _v3(t: Table, name: str, default: object = None, **rules: object) -> V3:
    args = {} if default is None else {"default": default}
    v = t.vector(name, 3, broadcast=True, **args, **rules)  # type: ignore[arg-type]
    return (v[0], v[1], v[2])


def _ntsm(t: Table) -> NtsmAxisGains:
    gamma = _v3(t, "gamma", positive=True)
    mu = _v3(t, "mu", lo=1.0, hi=2.0, lo_open=True, hi_open=True)
    lam = _v3(t, "lambda", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    b1 = _v3(t, "b1", positive=True)
    b2 = _v3(t, "b2", positive=True)
    return NtsmAxisGains(gamma, mu, lam, b1, b2)


def _adaptation(t: Table, position: bool) -> AdaptationGains:
    allowed = ["delta", "sigma", "rho_min", "bias_max", "bias_max_fraction", "leakage", "dead_zone"]
    if position:
        allowed.append("variant")
    t.unknown_keys(allowed)
    fraction = None
    if t.has("bias_max_fraction"):
        if t.has("bias_max"):
            raise t.error("bias_max_fraction", "either bias_max [absolute] or bias_max_fraction, not both")
        fraction = t.number("bias_max_fraction", lo=0.0, hi=1.0, lo_open=True)
    return AdaptationGains(
        bias_max_fraction=fraction,
        delta=t.number("delta", positive=True),
        sigma=t.number("sigma", positive=True),
        rho_min=t.number("rho_min", 0.3, lo=0.0, hi=1.0, lo_open=True, hi_open=True),
        bias_max=0.0 if fraction is not None else t.number("bias_max", positive=True),
        leakage=t.number("leakage", 0.0, nonnegative=True),
        dead_zone=t.number("dead_zone", 0.0, nonnegative=True),
        variant=t.string("variant", "B", choices=("A", "B")) if position else "B",
    )


def _authority_schedule(pt: Table) -> AuthoritySchedule:
    t = pt.table("authority_schedule", optional=True)
    t.unknown_keys(["exponent", "envelope_time_s", "min_scale"])
    return AuthoritySchedule(t.number("exponent", 0.0, nonnegative=True),
                             t.number("envelope_time_s", 1.0, positive=True),
                             t.number("min_scale", 0.2, lo=0.0, hi=1.0, lo_open=True))


def _eso(t: Table, position: bool = False) -> EsoGains:
    t.unknown_keys(["kappa1", "kappa2", "kappa3", "zeta1", "zeta2", "v", *(["form"] if position else [])])
    k1 = _v3(t, "kappa1", positive=True)
    k2 = _v3(t, "kappa2", positive=True)
    k3 = _v3(t, "kappa3", positive=True)
    z1 = t.number("zeta1", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    z2 = t.number("zeta2", lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    v = t.number("v", positive=True)
    for i in range(3):
        a2 = k1[i]
        a1 = k2[i] / v ** (1.0 - z1)
        a0 = k3[i] / v ** (1.0 - z2)
        if not a2 * a1 > a0:  # Routh for s^3 + a2 s^2 + a1 s + a0 (all a > 0 already)
            raise t.error(
                "kappa3",
                "a Hurwitz linear-zone ESO: kappa1*kappa2/v^(1-zeta1) > kappa3/v^(1-zeta2) "
                f"(axis {i}: {a2 * a1:.4g} <= {a0:.4g})",
                k3,
            )
    form = t.string("form", "world", choices=("world", "thrust_axis")) if position else "world"
    return EsoGains(k1, k2, k3, z1, z2, v, form)


def _rates(root: Table) -> RatesStage | None:
    if not root.has("rates"):
        return None
    rt = root.table("rates")
    rt.unknown_keys(["c1", "k1", "c1_fraction", "c1_yaw", "yaw_yield_from"])
    k1 = _v3(rt, "k1", 0.0, nonnegative=True)
    # above this share of the full collective the yaw rate setpoint yields to the measured yaw rate
    # (rates.yaw_yield): 1 never; below 0.5 it would give up the heading in ordinary flight
    yy = rt.number("yaw_yield_from", 1.0, lo=0.5, hi=1.0)
    if rt.has("c1_fraction"):
        if rt.has("c1"):
            raise rt.error("c1_fraction", "either c1 [1/s] or c1_fraction (of the rate loop's crossover), not both")
        # the rule of docs/design/control.md 2.6: c1 <= 0.4 w_L on roll/pitch
        f = rt.number("c1_fraction", lo=0.0, hi=0.4, lo_open=True)
        return RatesStage((0.0, 0.0, rt.number("c1_yaw", 2.8, positive=True, hi=40.0)), k1, f, yy)
    rt.unknown_keys(["c1", "k1", "yaw_yield_from"])
    return RatesStage(_v3(rt, "c1", positive=True, hi=40.0), k1, None, yy)


def _pid_loop(t: Table, extra: tuple[str, ...] = ()) -> tuple[V3, V3, V3, LoopShape | None]:
    """kp/kd/ki as written (force or torque per unit error), or the loop's shape (derive.py);
    ``extra``: further keys the table may hold (read elsewhere)."""
    if t.has("omega_n_rad_s") or t.has("zeta") or t.has("ki_per_s3"):
        t.unknown_keys(["omega_n_rad_s", "zeta", "ki_per_s3", *extra])
        shape = LoopShape(_v3(t, "omega_n_rad_s", positive=True), _v3(t, "zeta", positive=True),
                          _v3(t, "ki_per_s3", 0.0, nonnegative=True))
        return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), shape
    t.unknown_keys(["kp", "kd", "ki", *extra])
    return _v3(t, "kp", positive=True), _v3(t, "kd", positive=True), _v3(t, "ki", nonnegative=True), None


def _common(root: Table) -> tuple[float, float, float, str, str]:
    cf = root.table("command_filter", optional=True)
    cf.unknown_keys(["omega_rad_s", "zeta"])
    lim = root.table("limits", optional=True)
    lim.unknown_keys(["tilt_max_deg", "extraction_yaw", "output_saturation"])
    return (
        cf.number("omega_rad_s", 50.0, positive=True),
        cf.number("zeta", 1.0, positive=True),
        lim.number("tilt_max_deg", 35.0, lo=1.0, hi=89.0),
        lim.string("extraction_yaw", "reference", choices=("reference", "measured")),
        lim.string("output_saturation", "mixer", choices=OUTPUT_SATURATIONS),
    )


def load_gains(path: str | Path) -> Gains:
    """Load and validate a gain file (``[controller] type`` = pid, ntsm or ftc)."""
    root = Table.load(path)
    ct = root.table("controller")
    ct.unknown_keys(["type", "name", "description"])
    kind = ct.string("type", choices=("pid", "ntsm", "ftc"))
    name = ct.string("name", Path(path).stem)
    wf, zf, tilt, ext_yaw, out_sat = _common(root)
    if kind == "pid":
        root.unknown_keys(["controller", "command_filter", "limits", "position", "attitude", "rates"])
        pt = root.table("position")
        pkp, pkd, pki, pshape = _pid_loop(pt, ("authority_schedule",))
        akp, akd, aki, ashape = _pid_loop(root.table("attitude"))
        return PidGains(name, str(path), pkp, pkd, pki, akp, akd, aki, wf, zf, tilt, extraction_yaw=ext_yaw,
                        rates=_rates(root), position_shape=pshape, attitude_shape=ashape,
                        output_saturation=out_sat, authority_schedule=_authority_schedule(pt))
    root.unknown_keys(["controller", "command_filter", "limits", "position", "attitude", "rates"])
    pt, at = root.table("position"), root.table("attitude")
    sections = ["gamma", "mu", "lambda", "b1", "b2"]
    if kind == "ftc":
        sections += ["adaptation", "eso"]
    pt.unknown_keys([*sections, *(["authority_schedule"] if kind == "ftc" else [])])
    at.unknown_keys([*sections, "inertia"])
    inertia = at.string("inertia", "body", choices=("body", "composite"))
    if kind == "ftc":
        pa, aa = _adaptation(pt.table("adaptation"), True), _adaptation(at.table("adaptation"), False)
        pe, ae = _eso(pt.table("eso"), position=True), _eso(at.table("eso"))
    else:  # NTSM baseline: no adaptation, no ESO (these values are never used)
        pa = aa = AdaptationGains(1.0, 1.0, 0.3, 1.0)
        pe = ae = EsoGains((1.0,) * 3, (1.0,) * 3, (0.1,) * 3, 0.5, 0.25, 1.0)
    return FtcGains(name, str(path), _ntsm(pt), _ntsm(at), pa, aa, pe, ae, kind == "ftc",
                    kind == "ftc", wf, zf, tilt, kind, rates=_rates(root), extraction_yaw=ext_yaw,
                    attitude_inertia=inertia, output_saturation=out_sat,
                    authority_schedule=_authority_schedule(pt) if kind == "ftc" else AuthoritySchedule())


def default_gains_path(kind: str, gains_dir: Path = PAPER_GAINS_DIR) -> Path:
    p = gains_dir / f"{kind}.toml"
    if not p.exists():
        raise ConfigError(p, "<file>", f"a gain file for controller '{kind}'", "not found")
    return p
