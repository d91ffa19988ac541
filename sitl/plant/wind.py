"""Wind disturbance: a constant force plus an optional seeded gust (pure function of time).

The gust is a sum of sinusoids whose amplitudes follow a first-order (Dryden-like) spectrum up to
``bandwidth_hz``, with frequencies and phases drawn once from a seeded RNG. A sum of sines keeps the
model a deterministic function of t (so the plant stays pure and runs are reproducible) while
giving a broadband signal with the requested standard deviation per axis.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field
from typing import Any

from companion.jit import law

N_COMPONENTS = 16


@dataclass(frozen=True)
class Wind:
    force_n: tuple[float, float, float] = (0.0, 0.0, 0.0)  # world frame, constant part
    gust_std_n: tuple[float, float, float] = (0.0, 0.0, 0.0)  # standard deviation per axis
    gust_bandwidth_hz: float = 1.0
    seed: int = 0
    _terms: tuple[tuple[tuple[float, float, float], ...], ...] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name, vec in (("force_n", self.force_n), ("gust_std_n", self.gust_std_n)):
            if len(vec) != 3 or not all(math.isfinite(x) for x in vec):
                raise ValueError(f"wind {name} must be 3 finite numbers, got {vec!r}")
        if any(s < 0.0 for s in self.gust_std_n):
            raise ValueError(f"wind gust_std_n must be >= 0, got {self.gust_std_n!r}")
        if not self.gust_bandwidth_hz > 0.0:
            raise ValueError(f"wind gust_bandwidth_hz must be > 0, got {self.gust_bandwidth_hz}")
        rng = random.Random(self.seed)
        terms = []
        for axis in range(3):
            std = self.gust_std_n[axis]
            comps = []
            if std > 0.0:
                freqs = [rng.uniform(0.02, 3.0 * self.gust_bandwidth_hz) for _ in range(N_COMPONENTS)]
                # first-order spectrum: power ~ 1 / (1 + (f/fc)^2)
                weights = [1.0 / (1.0 + (f / self.gust_bandwidth_hz) ** 2) for f in freqs]
                norm = math.sqrt(sum(weights) / 2.0)  # variance of sum a_k sin = sum a_k^2 / 2
                for f, w in zip(freqs, weights, strict=True):
                    comps.append((std * math.sqrt(w) / norm, 2.0 * math.pi * f, rng.uniform(0, 2 * math.pi)))
            terms.append(tuple(comps))
        object.__setattr__(self, "_terms", tuple(terms))

    @property
    def active(self) -> bool:
        return any(self.force_n) or any(self.gust_std_n)

    def force(self, t: float) -> tuple[float, float, float]:
        """World-frame wind force [N] at time t [s]."""
        return wind_force(t, self.force_n, self._terms)


@law
def wind_force(t: float, force_n: Any, terms: Any) -> tuple[float, float, float]:
    """The constant force plus each axis's sum of sines a sin(w t + phase); ``terms[axis]`` holds its
    (a, w, phase) rows (a compiled engine pads the rows with a = 0, which adds nothing)."""
    f0, f1, f2 = force_n[0], force_n[1], force_n[2]
    for axis in range(3):
        s = 0.0
        comps = terms[axis]
        for j in range(len(comps)):
            s += comps[j][0] * math.sin(comps[j][1] * t + comps[j][2])
        if axis == 0:
            f0 += s
        elif axis == 1:
            f1 += s
        else:
            f2 += s
    return (f0, f1, f2)
