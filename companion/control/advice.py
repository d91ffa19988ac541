"""What a gain file does that the rules advise against, for the vehicle and the path flown, in words
(``companion gains show``, the companion's start-up warnings). Pure: gains and vehicle in, text out."""

from __future__ import annotations

import math

from companion.control.derive import RATE_RULE, RateLoop, for_vehicle, rate_loop_crossover_rad_s, shipped_rate_loop
from companion.control.gains import Gains, PidGains
from companion.control.rates import rates_stage_for
from companion.vehicle import VehicleModel


def warnings_for(g: Gains, vehicle: VehicleModel, loop: RateLoop | None = None, path: str = "rates") -> list[str]:
    """What the derived (or absolute) gains do that the rules advise against, in words, for the
    output path flown: "rates" (the rates stage's c1, the shipped default when the file has no
    [rates]) or "torque" (the attitude PID against the motors)."""
    d = for_vehicle(g, vehicle, loop)
    out = []
    if path == "rates":
        w_l = rate_loop_crossover_rad_s(vehicle, loop or shipped_rate_loop())
        c1 = rates_stage_for(d).c1
        for i, axis in ((0, "roll"), (1, "pitch")):
            if c1[i] > RATE_RULE * w_l[i] + 1e-9:
                out.append(f"{g.source}: rates.c1 {axis} = {c1[i]:.3g} 1/s is above 0.4 w_L = "
                           f"{RATE_RULE * w_l[i]:.3g} (w_L = {w_l[i]:.3g} rad/s on {vehicle.name}; CONTROL_SPEC 2.6)")
    elif isinstance(d, PidGains):
        J = vehicle.composite_inertia_diag_kg_m2()
        tau = vehicle.rotors.motor_time_constant_s
        for i, axis in enumerate(("roll", "pitch", "yaw")):
            w = math.sqrt(d.kp_attitude[i] / J[i])
            if w * tau > 1.0:
                out.append(f"{g.source}: attitude {axis} w_n = {w:.3g} rad/s is faster than the motors "
                           f"(w tau_m = {w * tau:.2g} > 1: diverges on real rotors, CONTROL_SPEC 5.2 item 8)")
    return out
