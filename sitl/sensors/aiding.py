"""Aiding sensors (motion capture, GNSS, barometer, magnetometer heading): the truth sampled at the
sensor's own rate, plus white noise and a Gauss-Markov error, delivered after the sensor's delay
through a FIFO (docs/design/sensing.md section 3, item 3). Pure apart from the random stream passed in."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl.sensors.noise import gauss_markov_phi, gauss_markov_step


@dataclass(frozen=True)
class AidingSpec:
    """One aiding measurement's budget (a sensing profile's ``[position]``, ``[velocity]``, ...)."""

    rate_hz: float
    white_sigma: tuple[float, ...]  # per component
    gm_sigma: tuple[float, ...] = ()  # Gauss-Markov error, stationary standard deviation (empty: none)
    gm_tau_s: float = 0.0
    delay_s: float = 0.0  # from the sample's time to its arrival at the estimator


class AidingSensor:
    """One aiding sensor of one run: ``step(t, truth)`` each physics step returns the measurements
    that arrive at ``t``, as (sample time, value)."""

    def __init__(self, spec: AidingSpec, rng: np.random.Generator) -> None:
        self.spec, self.rng = spec, rng
        n = len(spec.white_sigma)
        self.gm = [float(x) for x in rng.normal(0.0, 1.0, n) * np.array(spec.gm_sigma or (0.0,) * n)]
        self._next_t = 0.0
        self._last_t: float | None = None
        self._fifo: deque[tuple[float, tuple[float, ...]]] = deque()

    def step(self, t: float, truth: Sequence[float]) -> list[tuple[float, tuple[float, ...]]]:
        s = self.spec
        if t + 1e-9 >= self._next_t:
            dt = 1.0 / s.rate_hz if self._last_t is None else t - self._last_t
            self._last_t = t
            self._next_t = max(self._next_t + 1.0 / s.rate_hz, t + 0.5 / s.rate_hz)
            phi = gauss_markov_phi(dt, s.gm_tau_s)
            w = self.rng.standard_normal(len(s.white_sigma))
            g = self.rng.standard_normal(len(s.white_sigma))
            value = []
            for i, sd in enumerate(s.white_sigma):
                if s.gm_sigma:
                    self.gm[i] = gauss_markov_step(self.gm[i], phi, s.gm_sigma[i], float(g[i]))
                value.append(truth[i] + sd * float(w[i]) + (self.gm[i] if s.gm_sigma else 0.0))
            self._fifo.append((t, tuple(value)))
        out = []
        while self._fifo and self._fifo[0][0] + s.delay_s <= t + 1e-9:
            out.append(self._fifo.popleft())
        return out
