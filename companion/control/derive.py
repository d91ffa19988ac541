"""Gains from the vehicle file: the airframe-dependent gains of a gain file that
states only what does not depend on the airframe (gains.py's module docstring), derived for one
vehicle at load time, and the stability rules checked on the derived values. Pure.

* PID loop (docs/design/control.md 3.1's structure): u = M (kp' e + kd' e_dot + ki' int e) with M the total
  mass (position) or the composite inertia with the arm hanging (attitude, per axis):
  kp = M w^2, kd = 2 zeta w M, ki = M ki_per_s3. Rule: the loop with its integrator,
  s^3 + 2 zeta w s^2 + w^2 s + ki_per_s3, is Hurwitz (Routh: 2 zeta w^3 > ki_per_s3).
* Adaptation bounds: bias_max = fraction * m g (position, N) or fraction * the smaller of the
  roll and pitch torques at full rotor thrust through PX4's mix (attitude, N*m).
* The rates stage's roll/pitch c1 = c1_fraction * w_L, with w_L the crossover of the autopilot's
  rate loop on this airframe (docs/design/control.md 2.6): w_L = b K P / sqrt(1 + (tau_m w_L)^2), b the angular
  acceleration per unit normalized torque (torque scale / composite inertia), K and P the
  autopilot's MC_*RATE_K and MC_*RATE_P, tau_m the motor time constant. Rule (2.6): c1 <= 0.4 w_L,
  an error for a derived c1 (the loader caps c1_fraction at 0.4) and a warning for an absolute one.
* Warnings, not errors (the paper's absolute gains must keep loading): an attitude PID faster than
  the motors (w tau_m > 1: docs/design/control.md 5.2 item 8, it diverges on real rotors).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from pathlib import Path

from companion.config import ConfigError
from companion.control.allocation import normalized_torque_scale_nm
from companion.control.gains import V3, FtcGains, Gains, LoopShape, PidGains, RatesStage
from companion.param_files import read_param_file
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel

RATE_RULE = 0.4  # c1 <= 0.4 w_L (docs/design/control.md 2.6)
SHIPPED_PX4_PARAMS = FIRMWARE_PARAMS / "px4" / "companion_offboard.params"


@dataclass(frozen=True)
class RateLoop:
    """The autopilot's rate-loop gains per axis (MC_ROLLRATE_P/K, MC_PITCHRATE_P/K, MC_YAWRATE_P/K)."""

    p: V3
    k: V3
    source: str  # where the values come from (a parameter file, the autopilot)


def rate_loop_from_params(path: str | Path = SHIPPED_PX4_PARAMS) -> RateLoop:
    """The rate-loop gains a PX4 parameter file sets (PX4's defaults for the ones it leaves)."""
    vals = {e.name: e.value for e in read_param_file(path)}
    default = {"MC_ROLLRATE_P": 0.15, "MC_PITCHRATE_P": 0.15, "MC_YAWRATE_P": 0.2}  # mc_rate_control_params
    names = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
    p = tuple(vals.get(f"{n}_P", default[f"{n}_P"]) for n in names)
    k = tuple(vals.get(f"{n}_K", 1.0) for n in names)
    return RateLoop((p[0], p[1], p[2]), (k[0], k[1], k[2]), str(path))


@functools.cache
def shipped_rate_loop() -> RateLoop:
    """What firmware_params/px4/companion_offboard.params sets: the loop derivations assume unless the
    autopilot says otherwise (the companion re-derives from the autopilot's own values)."""
    return rate_loop_from_params(SHIPPED_PX4_PARAMS)


def rate_loop_crossover_rad_s(vehicle: VehicleModel, loop: RateLoop) -> V3:
    """w_L per axis: the positive root of tau^2 w^4 + w^2 - (b K P)^2 = 0."""
    scale = normalized_torque_scale_nm(vehicle)
    J = vehicle.composite_inertia_diag_kg_m2()
    tau = vehicle.rotors.motor_time_constant_s
    out = []
    for i in range(3):
        a = abs(scale[i]) / J[i] * loop.k[i] * loop.p[i]
        if tau <= 0.0:
            out.append(a)
            continue
        w2 = (-1.0 + math.sqrt(1.0 + 4.0 * tau * tau * a * a)) / (2.0 * tau * tau)
        out.append(math.sqrt(w2))
    return (out[0], out[1], out[2])


def _pid_gains(shape: LoopShape, scale: V3, path: str, table: str) -> tuple[V3, V3, V3]:
    kp, kd, ki = [], [], []
    for i in range(3):
        w, z, k = shape.omega_n_rad_s[i], shape.zeta[i], shape.ki_per_s3[i]
        if not 2.0 * z * w**3 > k:
            raise ConfigError(path, f"{table}.ki_per_s3", "a Hurwitz loop with its integrator: "
                              f"2 zeta w^3 > ki_per_s3 (axis {i}: {2.0 * z * w**3:.4g} <= {k:.4g})", k)
        kp.append(scale[i] * w * w)
        kd.append(2.0 * z * w * scale[i])
        ki.append(scale[i] * k)
    return (kp[0], kp[1], kp[2]), (kd[0], kd[1], kd[2]), (ki[0], ki[1], ki[2])


def _rates(r: RatesStage | None, w_l: V3) -> RatesStage | None:
    if r is None or r.c1_fraction is None:
        return r
    return dataclasses.replace(r, c1=(r.c1_fraction * w_l[0], r.c1_fraction * w_l[1], r.c1[2]))


def for_vehicle(g: Gains, vehicle: VehicleModel, loop: RateLoop | None = None) -> Gains:
    """The gains with every airframe-dependent value derived for ``vehicle`` (absolute gains come
    back unchanged). Raises ConfigError naming the gain file, the key and the rule."""
    if not g.needs_vehicle:
        return g
    w_l = rate_loop_crossover_rad_s(vehicle, loop or shipped_rate_loop())
    rates = _rates(g.rates, w_l)
    if isinstance(g, PidGains):
        m = vehicle.total_mass_kg
        J = vehicle.composite_inertia_diag_kg_m2()
        kp_p, kd_p, ki_p = g.kp_position, g.kd_position, g.ki_position
        if g.position_shape is not None:
            kp_p, kd_p, ki_p = _pid_gains(g.position_shape, (m, m, m), g.source, "position")
        kp_a, kd_a, ki_a = g.kp_attitude, g.kd_attitude, g.ki_attitude
        if g.attitude_shape is not None:
            kp_a, kd_a, ki_a = _pid_gains(g.attitude_shape, J, g.source, "attitude")
        return dataclasses.replace(g, kp_position=kp_p, kd_position=kd_p, ki_position=ki_p, kp_attitude=kp_a,
                                   kd_attitude=kd_a, ki_attitude=ki_a, rates=rates, derived_for=vehicle.name)
    assert isinstance(g, FtcGains)
    pa, aa = g.position_adaptation, g.attitude_adaptation
    if pa.bias_max_fraction is not None:
        pa = dataclasses.replace(pa, bias_max=pa.bias_max_fraction * vehicle.total_mass_kg * vehicle.gravity_m_s2)
    if aa.bias_max_fraction is not None:
        sc = normalized_torque_scale_nm(vehicle)
        aa = dataclasses.replace(aa, bias_max=aa.bias_max_fraction * min(abs(sc[0]), abs(sc[1])))
    return dataclasses.replace(g, position_adaptation=pa, attitude_adaptation=aa, rates=rates,
                               derived_for=vehicle.name)


def derived_rows(g: Gains, vehicle: VehicleModel, loop: RateLoop | None = None) -> list[tuple[str, str, str]]:
    """(key, value with unit, where it comes from) for ``companion gains show``."""
    loop = loop or shipped_rate_loop()
    d = for_vehicle(g, vehicle, loop)
    w_l = rate_loop_crossover_rad_s(vehicle, loop)
    J = vehicle.composite_inertia_diag_kg_m2()
    rows = [("vehicle.total_mass_kg", f"{vehicle.total_mass_kg:.4g} kg", "vehicle file"),
            ("vehicle.composite_inertia", f"[{J[0]:.4g}, {J[1]:.4g}, {J[2]:.4g}] kg m^2", "body + arm hanging"),
            ("rate_loop.w_L", f"[{w_l[0]:.4g}, {w_l[1]:.4g}, {w_l[2]:.4g}] rad/s",
             f"P = {list(loop.p)}, K = {list(loop.k)} ({loop.source})")]

    def v3(x: V3) -> str:
        return "[" + ", ".join(f"{a:.4g}" for a in x) + "]"

    if isinstance(d, PidGains):
        assert isinstance(g, PidGains)
        units = {"position": ("N/m", "N s/m", "N/(m s)"), "attitude": ("N m/rad", "N m s/rad", "N m/(rad s)")}
        for part, shape in (("position", g.position_shape), ("attitude", g.attitude_shape)):
            M = "m" if part == "position" else "J"
            hows = (f"{M} w^2", f"2 zeta w {M}", f"{M} ki_per_s3") if shape is not None else ("absolute",) * 3
            for k, unit, how in zip(("kp", "kd", "ki"), units[part], hows, strict=True):
                rows.append((f"{part}.{k}", f"{v3(getattr(d, f'{k}_{part}'))} {unit}", how))
    else:
        assert isinstance(g, FtcGains)
        Ja = J if g.attitude_inertia == "composite" else vehicle.inertia_diag_kg_m2
        rows.append(("attitude.inertia", f"[{Ja[0]:.4g}, {Ja[1]:.4g}, {Ja[2]:.4g}] kg m^2",
                     f"{g.attitude_inertia} (the attitude law's J)"))
        for part in ("position", "attitude"):
            src = getattr(g, f"{part}_adaptation")
            val = getattr(d, f"{part}_adaptation").bias_max
            how = "absolute (as written)" if src.bias_max_fraction is None else (
                f"{src.bias_max_fraction:g} x " + ("m g" if part == "position" else "min(roll, pitch) torque at T_max"))
            rows.append((f"{part}.adaptation.bias_max", f"{val:.4g} " + ("N" if part == "position" else "N m"), how))
    if d.rates is not None:
        src_r = g.rates
        how = "absolute (as written)" if src_r is None or src_r.c1_fraction is None else \
            f"{src_r.c1_fraction:g} x w_L (roll, pitch); yaw as written"
        rows.append(("rates.c1", v3(d.rates.c1) + " 1/s", how))
        if d.rates.yaw_yield_from < 1.0:
            rows.append(("rates.yaw_yield_from", f"{d.rates.yaw_yield_from:g} of the full collective",
                         "as written (the yaw rate setpoint yields to the measured one above it)"))
    return rows
