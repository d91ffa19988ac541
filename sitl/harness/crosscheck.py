"""``sitl crosscheck``: fly one rotor-force history through the native plant and JSBSim.

The history is scripted (open loop): hover thrust plus cosine differential thrusts that roll,
pitch and yaw the vehicle by tens of degrees, with the arm swinging (docs/design/control.md 1.2 lumped wrench in both
engines, since JSBSim takes the arm as an external wrench). JSBSim applies a force set before step k
from step k + 1 on, so the native plant gets the same history one step late ("matching input
delay"). Reported: the largest position and attitude (angle of the relative rotation) divergence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.rotation import quat_to_matrix
from companion.vehicle import VehicleModel
from sitl.plant.jsbsim_engine import JsbsimPlant
from sitl.plant.plant import Plant


@dataclass(frozen=True)
class CrosscheckResult:
    max_position_error_m: float
    max_attitude_error_deg: float
    duration_s: float
    dt_s: float
    max_tilt_deg: float
    distance_flown_m: float
    arm: bool

    def as_dict(self) -> dict[str, float | bool]:
        return dict(self.__dict__)


def rotor_history(plant: Plant, t: float) -> tuple[float, float, float, float]:
    """Scripted rotor thrusts [N]: hover plus zero-mean-rate roll/pitch/yaw excitation; with the
    arm, minus its pitch moment at a level base (precomputable, so still an open-loop history;
    without it the swinging arm tumbles the vehicle and the comparison turns chaotic)."""
    vehicle = plant.vehicle
    hover = plant.mass_kg * vehicle.gravity_m_s2 / 4.0
    # cosines: the rates they produce have zero mean, so the attitude stays bounded (about
    # +-20 deg). Frequencies stay well below 3 rad/s: the hanging arm makes the body a pendulum
    # with omega_n ~ sqrt(m_arm g |z_arm| / J) ~ 3.1 rad/s, and exciting it there tumbles it.
    roll = 0.008 * math.cos(0.4 * math.pi * t)  # N*m
    pitch = 0.006 * math.cos(0.3 * math.pi * t)
    if plant.arm.enabled:
        level = plant.initial_state(t_s=t)
        pitch -= plant.spec_arm_wrench(level)[1][1]
    yaw = 0.01 * math.cos(0.25 * math.pi * t)
    lift = 1.0 + 0.02 * math.sin(0.5 * math.pi * t)
    out = []
    for r in vehicle.rotors.rotors:
        x, y, _ = r.position_m
        # solve the quad-X allocation for these torques (each rotor's share by its lever arm)
        km = r.yaw_sign * vehicle.rotors.yaw_moment_per_thrust_m
        dT = roll / (4.0 * y) - pitch / (4.0 * x) + yaw / (4.0 * km)
        out.append(hover * lift + dT)
    return (out[0], out[1], out[2], out[3])


def run_crosscheck(vehicle: VehicleModel, duration_s: float = 10.0, dt_s: float = 1e-3,
                   arm: bool = True) -> CrosscheckResult:
    native = Plant(vehicle, ground_z_m=None, coupling="lumped", arm_enabled=arm)
    jsb = JsbsimPlant(vehicle, ground_z_m=None, coupling="lumped", arm_enabled=arm)
    try:
        start = (0.0, 0.0, 10.0)
        sn = native.initial_state(position_m=start)
        sj = jsb.initial_state(position_m=start)
        prev = rotor_history(native, 0.0)
        # the forces present at run_ic() act during JSBSim's first step
        jsb.set_rotor_thrusts(prev)
        F, M = jsb._disturbance_wrench(sj, 0.0, dt_s)
        jsb.set_body_wrench(F, M)
        jsb._reinit(sj, dt_s)
        n = round(duration_s / dt_s)
        worst_p = worst_a = tilt = 0.0
        for k in range(n):
            t = k * dt_s
            T = rotor_history(native, t)
            # JSBSim: the forces set now act from the next step on
            jsb.set_rotor_thrusts(T)
            F, M = jsb._disturbance_wrench(sj, t + dt_s, dt_s)
            jsb.set_body_wrench(F, M)
            jsb.run()
            pos, vel, quat, rates = jsb._read()
            sj = sj._replace(t_s=t + dt_s, position_m=pos, velocity_m_s=vel, attitude_q=quat,
                             body_rates_rad_s=rates)
            # native: the same history one step late
            w = native._wrench(prev)
            sn = native.step_generalized(sn, (w[2], w[3], w[4], w[5]), dt_s)
            prev = T
            worst_p = max(worst_p, math.dist(sn.position_m, sj.position_m))
            worst_a = max(worst_a, _angle_between(sn.attitude_q, sj.attitude_q))
            Rz = quat_to_matrix(sn.attitude_q)[2][2]
            tilt = max(tilt, math.degrees(math.acos(max(-1.0, min(1.0, Rz)))))
        return CrosscheckResult(worst_p, math.degrees(worst_a), duration_s, dt_s, tilt,
                                math.dist(sn.position_m, (0.0, 0.0, 10.0)), arm)
    finally:
        jsb.close()


def _angle_between(q1: tuple[float, ...], q2: tuple[float, ...]) -> float:
    d = abs(sum(a * b for a, b in zip(q1, q2, strict=True)))
    return 2.0 * math.acos(min(1.0, d))
