"""From a run's sampled conditions to what it flies: the vehicle (scales on the vehicle file), the
scenario (arm motion, wind, fault schedule) and whether the fault leaves the vehicle flyable at all.

Pure functions of (base files, conditions). The wind model: a speed v [m/s] becomes a world-frame
force c v^2 [N] (``wind.drag_n_per_m2_s2`` = c), horizontal, towards ``wind.direction_rad``; a gust of
standard deviation g [m/s] about the mean becomes a force of standard deviation c (2 v g + g^2) on
each horizontal axis (the plant's seeded sum-of-sines gust, ``sitl/plant/wind.py``).

Feasibility: a run is infeasible only where no rotor thrusts within what the fault leaves of
[0, T_max] hold the weight with zero roll and pitch moment, the yaw moment free
(``hold_collective_range``): the least and the largest collective under those two moment rows must
bracket m g at every instant the fault schedule changes. On a quad-X zero roll and pitch moment make
the diagonal pairs equal (T1 = T2, T3 = T4), so one rotor at effectiveness e leaves 2 (1 + e) T_max:
with 10 N rotors and 2 kg even a rotor off (20 N) can hold the weight, spinning in yaw, and a rotor
stuck at x N is flyable while its pair partner can match it and the other pair make up the rest. The
records keep two margins beside it: ``hold_max_thrust_to_weight`` and ``hold_min_thrust_to_weight``
(that range over the weight, its worst instant), and the stricter zero-torque margins of an earlier
rule (``thrust_to_weight``: the largest collective with zero roll, pitch and yaw moment;
``least_thrust_to_weight``: the least), which our controllers, holding their heading, need.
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




def feasible(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float, fault_model: str) -> bool:
    """Can the faulted vehicle hold its weight with zero roll and pitch moment, yaw free, at every
    fault change?"""
    lo, hi = hold_thrust_to_weight(vehicle, schedule, duration_s, fault_model)
    return lo <= 1.0 + 1e-9 and hi >= 1.0 - 1e-9


def hold_thrust_to_weight(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float,
                          fault_model: str) -> tuple[float, float]:
    """(the largest over the run of the least collective, the least over the run of the largest
    collective) with zero roll and pitch moment, yaw free, over the weight: the run is feasible when
    the first is at most 1 and the second at least 1 (``(inf, -inf)`` where no thrusts give zero roll
    and pitch moment)."""
    weight = vehicle.total_mass_kg * vehicle.gravity_m_s2
    ranges = [hold_collective_range(vehicle, schedule, t, fault_model) for t in _fault_times(schedule, duration_s)]
    return max(r[0] for r in ranges) / weight, min(r[1] for r in ranges) / weight


def _rotor_bounds(schedule: FaultSchedule, t: float, tmax: float) -> list[tuple[float, float]]:
    """What each rotor's fault leaves of [0, T_max] at ``t`` [N]: a stuck rotor its one thrust."""
    eff, bias, stuck = schedule.rotor_effects(t)
    bounds = []
    for i in range(4):
        if stuck[i] >= 0.0:
            x = min(stuck[i], tmax)
            bounds.append((x, x))
        else:  # thrust = clip(eff T + bias, 0, T_max) for T in [0, T_max]
            bounds.append((min(max(bias[i], 0.0), tmax), min(max(eff[i] * tmax + bias[i], 0.0), tmax)))
    return bounds


def hold_collective_range(vehicle: VehicleModel, schedule: FaultSchedule, t: float,
                          fault_model: str) -> tuple[float, float]:
    """(least, largest) applied collective [N] with zero applied roll and pitch moment, the yaw moment
    free, each rotor within its fault's bounds at ``t``: two linear programmes over the four thrusts
    (``collective_range_on_plane``). ``(inf, -inf)`` when no thrusts give zero roll and pitch moment."""
    from companion.control.allocation import QuadXAllocator

    B = np.asarray(QuadXAllocator(vehicle).B, dtype=float)
    tmax = vehicle.rotors.max_thrust_n
    if fault_model == "paper":  # applied U_i = rho_i (B T)_i + b_i
        rho, ub = schedule.virtual_effects(t)
        rows = np.array([rho[1] * B[1], rho[2] * B[2]])
        rhs = np.array([-ub[1], -ub[2]])
        collective, offset = rho[0] * B[0], ub[0]
        bounds = [(0.0, tmax)] * 4
    else:
        rows, rhs, collective, offset = B[1:3], np.zeros(2), B[0], 0.0
        bounds = _rotor_bounds(schedule, t, tmax)
    return collective_range_on_plane(collective, rows, rhs, bounds, offset)


def collective_range_on_plane(collective: np.ndarray, rows: np.ndarray, rhs: np.ndarray,
                              bounds: Sequence[tuple[float, float]], offset: float = 0.0) -> tuple[float, float]:
    """min and max of ``collective . T + offset`` over the thrusts T within ``bounds`` with
    ``rows T = rhs`` (two rows, four thrusts). The solutions form a plane T = T_p + N s; the bounds cut
    it to a convex polygon whose vertices lie where two bounds are active, so both extremes are found
    among the at most 28 such points (a degenerate pair of rows goes to scipy's linprog, HiGHS).
    ``(inf, -inf)`` when the polygon is empty."""
    _, sv, vt = np.linalg.svd(rows)
    if sv[-1] <= 1e-9 * sv[0]:
        from scipy.optimize import linprog

        out = []
        for sign in (1.0, -1.0):  # the least, then the largest
            res = linprog(sign * collective, A_eq=rows, b_eq=rhs, bounds=list(bounds), method="highs")
            if res.status != 0:
                return (math.inf, -math.inf)
            out.append(sign * float(res.fun) + offset)
        return out[0], out[1]
    null = vt[2:].T  # 4 x 2
    tp = np.linalg.pinv(rows) @ rhs
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    tol = 1e-9 * max(1.0, float(np.max(np.abs(hi))))
    # each bound as a line in s: null[i] . s = value - tp[i]
    lines = [(null[i], v - tp[i]) for i in range(4) for v in (lo[i], hi[i])]
    best_lo, best_hi = math.inf, -math.inf
    for a in range(len(lines)):
        for b in range(a + 1, len(lines)):
            m = np.array([lines[a][0], lines[b][0]])
            if abs(np.linalg.det(m)) <= 1e-12:
                continue
            t = tp + null @ np.linalg.solve(m, np.array([lines[a][1], lines[b][1]]))
            if np.all(t >= lo - tol) and np.all(t <= hi + tol):
                c = float(collective @ t) + offset
                best_lo, best_hi = min(best_lo, c), max(best_hi, c)
    return best_lo, best_hi


def _fault_times(schedule: FaultSchedule, duration_s: float) -> list[float]:
    """The instants the fault schedule changes (and the run's ends) [s]."""
    times = {0.0, max(0.0, duration_s - 1e-9)}
    profiles = [f.profile for f in schedule.rotor] + [f.profile for f in schedule.virtual]
    for pr in profiles:
        times.add(pr.start_s + (pr.ramp_s if pr.kind == "ramp" else 0.0) + 1e-9)
    return sorted(times)


def thrust_to_weight(vehicle: VehicleModel, schedule: FaultSchedule, duration_s: float, fault_model: str) -> float:
    """(A record's margin, not the feasibility rule.) The least, over the run, of the largest
    zero-torque collective thrust over the weight. On a quad-X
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
    bounds = _rotor_bounds(schedule, t, tmax)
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
