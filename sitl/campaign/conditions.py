"""From a run's sampled conditions to what it flies: the vehicle (scales on the vehicle file), the
scenario (arm motion, wind, fault schedule) and whether the fault leaves the vehicle flyable at all.

Pure functions of (base files, conditions). The wind model: a speed v [m/s] becomes a world-frame
force c v^2 [N] (``wind.drag_n_per_m2_s2`` = c), horizontal, towards ``wind.direction_rad``; a gust of
standard deviation g [m/s] about the mean becomes a force of standard deviation c (2 v g + g^2) on
each horizontal axis (the plant's seeded sum-of-sines gust, ``sitl/plant/wind.py``).

Feasibility: can the faulted vehicle still produce 1.2 m g of collective thrust with
zero body torque, and can it still hold its weight, i.e. make no more than m g with zero
torque? Linear programmes over the rotor thrusts (``max_on_torque_free_line``): the largest and the
least applied collective subject to zero applied roll, pitch and yaw moment, with each rotor between
what its fault leaves of [0, T_max]; evaluated at every instant the fault schedule changes. The
second rule removes the stuck rotor: on a quad-X zero torque makes all four thrusts equal, so a rotor
stuck at x N leaves the single collective 4x, which cannot both lift 1.2 m g and hold m g (measured on
10,000 rates-path runs: every one of the 275 stuck runs the first rule let through was lost by
every controller).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.vehicle import Link, VehicleModel
from sitl.plant.faults import FaultSchedule, Profile, RotorFault
from sitl.plant.wind import Wind
from sitl.scenario import Scenario

FEASIBLE_THRUST_TO_WEIGHT = 1.2


def scaled_vehicle(base: VehicleModel, c: dict[str, Any]) -> VehicleModel:
    """The vehicle file with the sampled ``vehicle.*`` scales applied (links scale as slender rods)."""
    def s(key: str) -> float:
        return float(c.get(f"vehicle.{key}", 1.0))

    J = tuple(tuple(x * s("inertia_scale") for x in row) for row in base.inertia_kg_m2)
    lm, ll = s("link_mass_scale"), s("link_length_scale")
    links = tuple(Link(k.mass_kg * lm, k.length_m * ll, k.com_m * ll, k.inertia_kg_m2 * lm * ll * ll)
                  for k in base.arm.links)
    rotors = dataclasses.replace(
        base.rotors, max_thrust_n=base.rotors.max_thrust_n * s("max_thrust_scale"),
        motor_time_constant_s=float(c.get("vehicle.motor_time_constant_s", base.rotors.motor_time_constant_s)))
    arm = dataclasses.replace(base.arm, links=links)  # type: ignore[arg-type]
    return dataclasses.replace(base, body_mass_kg=base.body_mass_kg * s("body_mass_scale"),
                               inertia_kg_m2=J, rotors=rotors, arm=arm)  # type: ignore[arg-type]


def wind_for(c: dict[str, Any], seed: int) -> Wind | None:
    """The sampled wind as the plant's force model, or None when the spec samples no wind."""
    if "wind.mean_m_s" not in c and "wind.gust_m_s" not in c:
        return None
    cd = float(c.get("wind.drag_n_per_m2_s2", 0.1))
    v = float(c.get("wind.mean_m_s", 0.0))
    g = float(c.get("wind.gust_m_s", 0.0))
    psi = float(c.get("wind.direction_rad", 0.0))
    f = cd * v * v
    sd = cd * (2.0 * v * g + g * g)
    return Wind((f * math.cos(psi), f * math.sin(psi), 0.0), (sd, sd, 0.0), 1.0, seed)


def rotor_fault_for(c: dict[str, Any], hover_thrust_n: float) -> RotorFault | None:
    """The sampled single-rotor fault (None for kind 'none' or 'scenario')."""
    kind = c.get("fault.kind", "scenario")
    if kind in ("none", "scenario"):
        return None
    rotor = int(c.get("fault.rotor", 1))
    onset = float(c.get("fault.onset_s", 1.0))
    if kind == "loe":
        return RotorFault(rotor, effectiveness=float(c.get("fault.effectiveness", 0.7)), profile=Profile(start_s=onset))
    if kind == "bias":
        return RotorFault(rotor, bias_n=float(c.get("fault.bias_n", -1.0)), profile=Profile(start_s=onset))
    if kind == "stuck":
        return RotorFault(rotor, stuck_thrust_n=float(c.get("fault.stuck_thrust_n", hover_thrust_n)),
                          profile=Profile(start_s=onset))
    if kind == "off":
        return RotorFault(rotor, off=True, profile=Profile(start_s=onset))
    return RotorFault(rotor, effectiveness=float(c.get("fault.effectiveness", 0.7)),
                      profile=Profile("intermittent", onset, period_s=float(c.get("fault.period_s", 1.0)),
                                      duty=float(c.get("fault.duty", 0.5))))


def scenario_for(base: Scenario, c: dict[str, Any], duration_s: float, fault_model: str, seed: int,
                 hover_thrust_n: float) -> Scenario:
    """The base scenario with the sampled arm motion, wind and fault, flown for ``duration_s``."""
    motion = dict(base.arm_motion)
    for key in ("amplitude_rad", "frequency_hz", "phase_rad", "offset_rad"):
        if f"arm.{key}" in c:
            x = float(c[f"arm.{key}"])
            motion[key] = (x, x)
    wind = wind_for(c, seed) or base.wind
    kind = c.get("fault.kind", "scenario")
    virtual, rotor = base.virtual_faults, base.rotor_faults
    if kind != "scenario":
        virtual = ()
        f = rotor_fault_for(c, hover_thrust_n) if fault_model == "rotor" else None
        rotor = (f,) if f is not None else ()
    return dataclasses.replace(base, duration_s=duration_s, arm_motion=motion, wind=wind,
                               virtual_faults=virtual, rotor_faults=rotor)


def fault_onset_s(scenario: Scenario, fault_model: str) -> float | None:
    """When the first fault acts (None without a fault)."""
    faults = scenario.virtual_faults if fault_model == "paper" else scenario.rotor_faults
    return min((f.profile.start_s for f in faults), default=None)


HOVER_THRUST_TO_WEIGHT = 1.0  # the least zero-torque collective must not exceed the weight


def feasible(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float, fault_model: str) -> bool:
    """Can the faulted vehicle give 1.2 m g of collective thrust, and hold m g, with zero torque, at
    every fault change?"""
    return (thrust_to_weight(vehicle, schedule, duration_s, fault_model) >= FEASIBLE_THRUST_TO_WEIGHT
            and least_thrust_to_weight(vehicle, schedule, duration_s, fault_model) <= HOVER_THRUST_TO_WEIGHT)


def _fault_times(schedule: FaultSchedule, duration_s: float) -> list[float]:
    """The instants the fault schedule changes (and the run's ends) [s]."""
    times = {0.0, max(0.0, duration_s - 1e-9)}
    profiles = [f.profile for f in schedule.rotor] + [f.profile for f in schedule.virtual]
    for pr in profiles:
        times.add(pr.start_s + (pr.ramp_s if pr.kind == "ramp" else 0.0) + 1e-9)
    return sorted(times)


def thrust_to_weight(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float, fault_model: str) -> float:
    """The least, over the run, of the largest zero-torque collective thrust over the weight. On a quad-X
    zero roll, pitch and yaw moment make all four thrusts equal, so one rotor at effectiveness e leaves
    4 e T_max: with 10 N rotors and 2 kg, e >= 0.59 for 1.2 m g."""
    weight = vehicle.total_mass_kg * vehicle.gravity_m_s2
    return min(_max_collective(vehicle, schedule, t, fault_model) for t in _fault_times(schedule, duration_s)) / weight


def least_thrust_to_weight(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float,
                           fault_model: str) -> float:
    """The largest, over the run, of the least zero-torque collective thrust over the weight: above 1 the
    vehicle cannot hold its weight without torque (a rotor stuck above a quarter of it; +inf when no
    collective gives zero torque)."""
    weight = vehicle.total_mass_kg * vehicle.gravity_m_s2
    return max(_max_collective(vehicle, schedule, t, fault_model, least=True)
               for t in _fault_times(schedule, duration_s)) / weight


def _max_collective(vehicle: VehicleModel, schedule: FaultSchedule, t: float, fault_model: str,
                    least: bool = False) -> float:
    from companion.control.allocation import QuadXAllocator

    B = QuadXAllocator(vehicle).B
    tmax = vehicle.rotors.max_thrust_n
    if fault_model == "paper":
        # applied U_i = rho_i (B T)_i + b_i: zero torque rows, collective rho_1 (B T)_1 + b_1
        rho, ub = schedule.virtual_effects(t)
        if min(rho) <= 0.0:
            return math.inf if least else -math.inf
        sign = -1.0 if least else 1.0  # the least collective: the largest of its negative
        best = max_on_torque_free_line([-sign * rho[0]] * 4, [[rho[r] * x for x in B[r]] for r in (1, 2, 3)],
                                       [-ub[r] for r in (1, 2, 3)], [(0.0, tmax)] * 4)
        return (sign * best if math.isfinite(best) else (math.inf if least else -math.inf)) + ub[0]
    eff, bias, stuck = schedule.rotor_effects(t)
    bounds = []
    for i in range(4):
        if stuck[i] >= 0.0:
            x = min(stuck[i], tmax)
            bounds.append((x, x))
        else:  # thrust = clip(eff T + bias, 0, T_max) for T in [0, T_max]
            bounds.append((min(max(bias[i], 0.0), tmax), min(max(eff[i] * tmax + bias[i], 0.0), tmax)))
    if least:  # min sum T = -max (-sum T)
        best = max_on_torque_free_line([1.0] * 4, [B[1], B[2], B[3]], [0.0, 0.0, 0.0], bounds)
        return -best if math.isfinite(best) else math.inf
    return max_on_torque_free_line([-1.0] * 4, [B[1], B[2], B[3]], [0.0, 0.0, 0.0], bounds)


def max_on_torque_free_line(cost: Sequence[float], a_eq: Sequence[Sequence[float]], b_eq: Sequence[float],
                            bounds: Sequence[tuple[float, float]]) -> float:
    """max -cost . T subject to a_eq T = b_eq (three torque rows) and the bounds on the four thrusts
    [N]; -inf when infeasible. With the three rows independent the solutions form a line,
    T = T_p + s n (n spanning the null space), so the linear program is an interval of s, solved
    exactly; a degenerate geometry goes to scipy's linprog (HiGHS). The closed form is what made
    a fast-engine run cheap: three linprog calls cost about as much as 2000 compiled vehicle-steps."""
    A = np.asarray(a_eq, dtype=float)
    b = np.asarray(b_eq, dtype=float)
    _, sv, vt = np.linalg.svd(A)
    if sv[-1] <= 1e-9 * sv[0]:
        from scipy.optimize import linprog

        res = linprog(list(cost), A_eq=A, b_eq=b, bounds=list(bounds), method="highs")
        return -res.fun if res.status == 0 else -math.inf
    n = vt[3]
    tp = np.linalg.pinv(A) @ b
    s_lo, s_hi = -math.inf, math.inf
    tol = 1e-9 * max(1.0, max(abs(x) for bd in bounds for x in bd))
    for i, (lo, hi) in enumerate(bounds):
        if abs(n[i]) <= 1e-12:
            if not lo - tol <= tp[i] <= hi + tol:
                return -math.inf
            continue
        a, c = float((lo - tp[i]) / n[i]), float((hi - tp[i]) / n[i])
        s_lo, s_hi = max(s_lo, min(a, c)), min(s_hi, max(a, c))
    if s_lo > s_hi + tol:
        return -math.inf
    slope = -float(np.dot(cost, n))
    s = float(s_hi if slope > 0.0 else s_lo)
    return -float(np.dot(cost, tp)) + slope * s
