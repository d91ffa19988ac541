"""Benchmarks for ``sitl bench``: medians of repeated blocks, measured in one run (the machines
are shared and noisy, so only medians and ratios from the same run mean much)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

from companion.vehicle import VehicleModel
from sitl.plant.plant import Plant


def median_us(fn: Callable[[int], None], steps: int, blocks: int = 15) -> float:
    """Median over ``blocks`` of the mean time per step [us] of ``fn(steps)``."""
    fn(min(steps, 200))  # warm-up
    samples = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        fn(steps)
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(samples)


def plant_step_us(vehicle: VehicleModel, *, coupling: str | None = None, arm: bool = True,
                  engine: str = "native", steps: int = 1000, blocks: int = 15) -> float:
    """One rotor-mode plant step (hover signals, the arm swinging) at dt = 1 ms."""
    from sitl.plant.jsbsim_engine import make_plant

    plant = make_plant(engine, vehicle, ground_z_m=None, coupling=coupling, arm_enabled=arm)
    state = plant.initial_state(position_m=(0.0, 0.0, 10.0))
    u = list(state.motor_signal)
    holder = [state]

    def run(n: int) -> None:
        s = holder[0]
        step = plant.step_rotor
        for _ in range(n):
            s = step(s, u, 1e-3)
        holder[0] = s

    try:
        return median_us(run, steps, blocks)
    finally:
        if hasattr(plant, "close"):
            plant.close()


def controller_step_us(vehicle: VehicleModel, kind: str, steps: int = 1000, blocks: int = 15) -> float:
    """One controller step on a measurement near the helix (paper gains)."""
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.gains import default_gains_path
    from companion.rotation import euler_to_quat
    from companion.trajectory import Helix

    ctrl = make_controller(default_gains_path(kind), vehicle)
    traj = Helix()
    q = euler_to_quat(0.02, -0.01, 0.005)
    ms = [measure(k * 1e-3, (0.01, -0.02, 0.03), (1.2, 0.1, 0.25), q, (0.1, -0.05, 0.02)) for k in range(steps)]
    refs = [traj(k * 1e-3) for k in range(steps)]

    def run(n: int) -> None:
        step = ctrl.step
        for k in range(n):
            step(ms[k], refs[k], 1e-3)

    return median_us(run, steps, blocks)


def closed_loop_step_us(vehicle: VehicleModel, steps: int = 1000, blocks: int = 7) -> float:
    """Plant (paper mode, arm swinging) + FTC + measurement per 1 kHz tick, as in the experiments."""
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.gains import default_gains_path
    from companion.trajectory import Helix

    plant = Plant(vehicle, ground_z_m=None, coupling="lumped")
    ctrl = make_controller(default_gains_path("ftc"), vehicle)
    traj = Helix()
    holder = [plant.initial_state(velocity_m_s=traj(0.0).velocity_m_s)]

    def run(n: int) -> None:
        s = holder[0]
        for _ in range(n):
            t = s.t_s
            m = measure(t, s.position_m, s.velocity_m_s, s.attitude_q, s.body_rates_rad_s)
            out = ctrl.step(m, traj(t), 1e-3)
            ctrl.note_applied(out.u)
            s = plant.step_generalized(s, out.u, 1e-3)
        holder[0] = s

    return median_us(run, steps, blocks)


def plant_benchmarks(vehicle: VehicleModel) -> dict[str, float]:
    out = {
        "plant_step_us": plant_step_us(vehicle),
        "plant_step_lumped_us": plant_step_us(vehicle, coupling="lumped"),
        "plant_step_no_arm_us": plant_step_us(vehicle, arm=False),
        "plant_step_jsbsim_us": plant_step_us(vehicle, engine="jsbsim", blocks=5),
    }
    return {k: round(v, 2) for k, v in out.items()}


def control_benchmarks(vehicle: VehicleModel) -> dict[str, object]:
    ctrl = {k: round(controller_step_us(vehicle, k), 2) for k in ("pid", "ntsm", "ftc")}
    loop = closed_loop_step_us(vehicle)
    return {"controller_step_us": ctrl, "closed_loop_step_us": round(loop, 2),
            "realtime_factor": round(1000.0 / loop, 1)}


__all__ = ["Plant", "median_us", "plant_benchmarks", "plant_step_us"]
