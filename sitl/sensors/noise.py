"""The noise laws every sensor model is built from (docs/design/sensing.md section 3, item 1), pure and numba-ready:
white noise from a spectral density, a first-order Gauss-Markov process, quantisation and clipping,
and the per-run, per-sensor seeding that lets paired controllers fly the same noise."""

from __future__ import annotations

import hashlib
import math

import numpy as np

from companion.jit import law


@law
def white_std(density: float, dt: float) -> float:
    """The standard deviation of one sample of white noise of spectral density ``density`` [unit/sqrt(Hz)]
    sampled every ``dt`` [s]: density / sqrt(dt) (the Gazebo IMU plugin's discretisation)."""
    return density / math.sqrt(dt) if dt > 0.0 else 0.0


@law
def gauss_markov_phi(dt: float, tau_s: float) -> float:
    """The per-step factor exp(-dt / tau) of a first-order Gauss-Markov process (tau <= 0: white)."""
    return math.exp(-dt / tau_s) if tau_s > 0.0 else 0.0


@law
def gauss_markov_step(b: float, phi: float, sigma: float, w: float) -> float:
    """b <- phi b + sigma sqrt(1 - phi^2) w, with w a standard normal draw: a process whose stationary
    standard deviation is ``sigma`` whatever the step (docs/design/sensing.md section 3)."""
    return phi * b + sigma * math.sqrt(max(0.0, 1.0 - phi * phi)) * w


@law
def quantise(x: float, lsb: float, full_scale: float) -> float:
    """The value a converter of step ``lsb`` reads, clipped to +-``full_scale`` (0: no step / no clip)."""
    if full_scale > 0.0:
        x = -full_scale if x < -full_scale else (full_scale if x > full_scale else x)
    if lsb > 0.0:
        x = math.floor(x / lsb + 0.5) * lsb
    return x


def stream_seed(run_seed: int, sensor: str) -> int:
    """A 64-bit seed for one sensor's random stream in one run: the same for every controller flown on
    the run (paired noise), different between sensors and runs."""
    h = hashlib.sha256(f"{run_seed}:{sensor}".encode()).digest()
    return int.from_bytes(h[:8], "little")


def stream(run_seed: int, sensor: str) -> np.random.Generator:
    """The sensor's random stream for the run (numpy's PCG64)."""
    return np.random.default_rng(stream_seed(run_seed, sensor))
