"""Telemetry as streams of timed samples. Pure: sample times in, decisions and
counts out.

A sample whose ``time_usec`` is not newer than the last one taken from its stream is dropped and
counted: older ones arrived out of order (a reordering link), equal ones twice (a duplicating link).
The control step's dt comes from the sample times, bounded (a gap in the stream is not integrated
over as one step). The link's delay is the age of each sample when it arrives: the companion's
clock mapped onto the autopilot's by TIMESYNC, minus the sample's time.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass, field


@dataclass
class SampleStream:
    name: str
    last_us: int | None = None
    taken: int = 0
    stale: int = 0  # older than the last taken: reordered
    duplicate: int = 0  # the same time again: duplicated

    def accept(self, time_usec: int) -> bool:
        """Take the sample if it is newer than the last one taken."""
        if self.last_us is not None and time_usec <= self.last_us:
            if time_usec == self.last_us:
                self.duplicate += 1
            else:
                self.stale += 1
            return False
        self.last_us = time_usec
        self.taken += 1
        return True

    def reset(self) -> None:
        """The autopilot restarted (its clock went back by more than a reorder can explain)."""
        self.last_us = None


def bounded_dt(t_s: float, t_last_s: float | None, nominal_s: float, max_s: float) -> float:
    """dt [s] for a control step from the sample times: nominal for the first (and after a clock
    that went back: an autopilot restart), at most ``max_s``."""
    if t_last_s is None or t_s <= t_last_s:
        return nominal_s
    return min(t_s - t_last_s, max_s)


@dataclass
class LinkDelay:
    """Sample ages [ms] on arrival, from the TIMESYNC offset (autopilot clock minus companion clock)."""

    ages_ms: list[float] = field(default_factory=list)
    max_kept: int = 20000

    def note(self, sample_s: float, companion_now_s: float, offset_s: float | None) -> None:
        if offset_s is None:
            return
        if len(self.ages_ms) >= self.max_kept:
            del self.ages_ms[: self.max_kept // 2]
        self.ages_ms.append((companion_now_s + offset_s - sample_s) * 1000.0)

    def summary(self) -> dict[str, float | None]:
        a = sorted(self.ages_ms)
        if not a:
            return {"age_ms_p50": None, "age_ms_p99": None, "jitter_ms": None}
        p50 = statistics.median(a)
        p99 = a[min(len(a) - 1, int(0.99 * len(a)))]
        return {"age_ms_p50": round(p50, 3), "age_ms_p99": round(p99, 3), "jitter_ms": round(p99 - p50, 3)}


@dataclass
class TimeSync:
    """TIMESYNC (docs/design/mavlink.md): our request's answer gives the round trip and the clock offset
    (autopilot minus companion); the autopilot's own requests are answered. Times in ns, given."""

    sent_ns: int = -1
    rtt_ms: list[float] = field(default_factory=list)
    offset_s: float | None = None
    max_kept: int = 1000

    def request(self, now_ns: int) -> int:
        """The ts1 of a new request."""
        self.sent_ns = now_ns
        return now_ns

    def on_message(self, tc1: int, ts1: int, now_ns: int) -> int | None:
        """The ts1 to answer with (the autopilot asked), or None (our answer, or not ours)."""
        if tc1 != 0 and ts1 == self.sent_ns:
            if len(self.rtt_ms) >= self.max_kept:
                del self.rtt_ms[: self.max_kept // 2]
            self.rtt_ms.append((now_ns - ts1) / 1e6)
            self.offset_s = tc1 * 1e-9 - (ts1 + now_ns) / 2e9
            return None
        if tc1 == 0:
            return ts1
        return None

    def summary(self) -> dict[str, float | None]:
        return {"rtt_ms_median": statistics.median(self.rtt_ms) if self.rtt_ms else None,
                "autopilot_minus_companion_s": self.offset_s}
