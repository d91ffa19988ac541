"""The lockstep clock of ``sitl run``: which companion answer each frame waits
for, how long, and when to stop waiting. Sim time advances only as the companion answers, so a run
is deterministic whatever the process timing.

At the end of a frame the companion's queued messages are taken in, in order, up to and including
its setpoint stamped with the time of the ODOMETRY sent ``lag`` frames ago (0: this frame's), waiting
for it (bounded in wall time); later messages stay queued for the next frame. After
``GIVE_UP_FRAMES`` frames without an answer the bridge stops waiting (runs free), so an
offboard-loss failsafe still fires quickly. Wall time is measured through the ``wait`` callable and
``time.monotonic`` here only for the statistics.
"""

from __future__ import annotations

import statistics
import time
from collections import deque
from collections.abc import Callable
from typing import Any

GIVE_UP_FRAMES = 25
MAX_KEPT_WAITS = 100_000


class LockstepClock:
    def __init__(self, lag: int, timeout_s: float, frame_hz: float) -> None:
        self.lag, self.timeout_s, self.frame_hz = lag, timeout_s, frame_hz
        self.stamps: deque[int] = deque(maxlen=8)  # stamps [us] of the ODOMETRY sent to the companion
        self.await_us: int | None = None  # the ODOMETRY stamp whose answer a frame waits for
        self.answered = True
        self._answered_us: int | None = None
        self.frames_without_setpoint = GIVE_UP_FRAMES
        self.timeouts = 0
        self.timeout_at_s: list[float] = []
        self.wait_s: list[float] = []  # wall time a frame waited for its answer
        self.foreign_clock_setpoints = 0  # answers stamped on another clock than ours
        # (sim time [s], wall time [s]) of the first and the last answered frame: the pace while the
        # companion answers, without the start-up or the wait for a companion that has gone
        self._first_answer: tuple[float, float] | None = None
        self._last_answer: tuple[float, float] | None = None

    def sent_odometry(self, stamp_us: int) -> None:
        self.stamps.append(stamp_us)

    def note_answer(self, stamp_us: int) -> None:
        """Does this setpoint answer the awaited ODOMETRY? Its stamp is that sample's time (ms in
        SET_ATTITUDE_TARGET, so up to 1 ms below the sample's us). An answer to an older sample (a
        backlog after a stall or at start-up) does not release the frame: releasing on any setpoint
        let the companion's answers trail the sim by a start-up-dependent number of frames, and runs
        were not reproducible. A stamp on some other clock counts: ahead of ours, more than 1 s behind
        it, or 0 (a client that stamps with its own uptime, or not at all, then gets
        release-on-any-setpoint, not reproducible, instead of a bounded wait on every frame)."""
        aw = self.await_us
        if aw is None:
            return
        if stamp_us > aw - max(1000, 500_000 // round(self.frame_hz)):
            self.answered = True
        elif stamp_us == 0 or stamp_us < aw - 1_000_000:  # unstamped, or on another clock
            self.foreign_clock_setpoints += 1
            self.answered = True

    def sync(self, t: float, streaming: Callable[[], bool], consume: Callable[[int | None], None],
             wait: Callable[[float], None]) -> None:
        """End of a frame at sim time t: ``consume(until_us)`` takes queued messages in (up to the
        answer to until_us, or all of them with None), ``streaming()`` says whether setpoints came in
        this frame, ``wait(s)`` blocks on the sockets for at most s seconds."""
        if len(self.stamps) <= self.lag:
            consume(None)  # no sample that old yet (start-up)
            return
        self.await_us = self.stamps[-1 - self.lag]
        if self.await_us == self._answered_us:
            return  # answered already (a frame without ODOMETRY)
        self.answered = False
        consume(self.await_us)
        if streaming():  # the companion is streaming (maybe still catching up)
            self.frames_without_setpoint = 0
        if not self.answered and self.frames_without_setpoint < GIVE_UP_FRAMES:
            self._wait(t, consume, wait)
        if self.answered:
            self.frames_without_setpoint = 0
            self._answered_us = self.await_us
            self._last_answer = (t, time.monotonic())
            if self._first_answer is None:
                self._first_answer = self._last_answer
        else:
            self.frames_without_setpoint += 1
            consume(None)  # running free: take whatever came

    def _wait(self, t: float, consume: Callable[[int | None], None], wait: Callable[[float], None]) -> None:
        w0 = time.monotonic()
        deadline = w0 + self.timeout_s
        while not self.answered and (rest := deadline - time.monotonic()) > 0:
            wait(rest)
            consume(self.await_us)
        if self.answered and len(self.wait_s) < MAX_KEPT_WAITS:
            self.wait_s.append(time.monotonic() - w0)
        if not self.answered:
            self.timeouts += 1  # this frame ran on without its answer: not reproducible
            if len(self.timeout_at_s) < 20:
                self.timeout_at_s.append(round(t, 4))

    def answered_realtime_factor(self) -> float | None:
        """Sim time over wall time from the first to the last answered frame."""
        if self._first_answer is None or self._last_answer is None:
            return None
        wall = self._last_answer[1] - self._first_answer[1]
        return round((self._last_answer[0] - self._first_answer[0]) / wall, 2) if wall > 0 else None

    def summary(self) -> dict[str, Any]:
        return {
            "lockstep_answered_realtime_factor": self.answered_realtime_factor(),
            "lockstep_timeouts": self.timeouts,
            "lockstep_timeout_at_s": self.timeout_at_s,
            "foreign_clock_setpoints": self.foreign_clock_setpoints,
            # where the lockstep time goes: frames that had to wait, and how long (the companion's
            # share of a frame); the rest of wall_time_s / frames is the SITL's own work
            "lockstep_waits": len(self.wait_s),
            "lockstep_wait_us_median": round(statistics.median(self.wait_s) * 1e6, 1) if self.wait_s else None,
        }
