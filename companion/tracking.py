"""What ``companion run`` measures of its own flight: the tracking error over the mission's tracking
part (the summary's ``rmse_m`` / ``mae_m``) and the loop's latency (telemetry in -> setpoint out, wall).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field


@dataclass
class TrackingStats:
    """TrackingStats error over the mission's tracking part, and the loop's latency."""

    sq: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    mx: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    n: int = 0
    latency_ms: list[float] = field(default_factory=list)
    first_setpoint_unix_s: float | None = None

    def add(self, ref_m: tuple[float, float, float], pos_m: tuple[float, float, float]) -> None:
        for i in range(3):
            e = ref_m[i] - pos_m[i]
            self.sq[i] += e * e
            self.mx[i] = max(self.mx[i], abs(e))
        self.n += 1

    def sent(self, t_recv_wall_s: float) -> None:
        """Telemetry received -> setpoint sent (wall clock)."""
        self.latency_ms.append((time.monotonic() - t_recv_wall_s) * 1000.0)
        if self.first_setpoint_unix_s is None:
            self.first_setpoint_unix_s = time.time()
