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


def plant_benchmarks(vehicle: VehicleModel) -> dict[str, float]:
    out = {
        "plant_step_us": plant_step_us(vehicle),
        "plant_step_lumped_us": plant_step_us(vehicle, coupling="lumped"),
        "plant_step_no_arm_us": plant_step_us(vehicle, arm=False),
        "plant_step_jsbsim_us": plant_step_us(vehicle, engine="jsbsim", blocks=5),
    }
    return {k: round(v, 2) for k, v in out.items()}


__all__ = ["Plant", "median_us", "plant_benchmarks", "plant_step_us"]
