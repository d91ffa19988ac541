"""The MAVLink command protocol, client side: COMMAND_LONG resent until its
COMMAND_ACK, matched by command id. Pure: a ``send`` callable and the caller's clock, no socket.

Follows MAVSDK's ``MavlinkCommandSender`` (``src/mavsdk/core/mavlink_command_sender.cpp``):
* one command of each id in flight at a time; others of the same id wait behind it, in order;
  an identical command (same id and parameters) submitted while one is queued or in flight is
  dropped (MAVSDK drops a repeat without a callback);
* a timeout of 0.5 s (MAVSDK's default ``timeout_s``) and 3 retries (``DEFAULT_RETRIES``);
* MAV_RESULT_IN_PROGRESS keeps the command in flight with the deadline pushed out to
  retries x timeout (MAVSDK's ``receive_command_ack``);
* any other result ends it. After the last retry it ends as a timeout (result None).
The ``confirmation`` field counts the transmissions (0 first, then 1, 2, ...), as the MAVLink
command protocol asks (MAVSDK leaves it at 0).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

MAV_RESULT_IN_PROGRESS = 5
DEFAULT_TIMEOUT_S = 0.5  # MAVSDK: system_impl timeout_s default
DEFAULT_RETRIES = 3  # MAVSDK: MavlinkCommandSender::DEFAULT_RETRIES

SendFn = Callable[[int, int, tuple[float, ...]], None]  # (command, confirmation, 7 params)


@dataclass
class CommandWork:
    command: int
    params: tuple[float, ...]
    on_done: Callable[[CommandWork], None] | None = None
    confirmation: int = 0
    retries_left: int = DEFAULT_RETRIES
    deadline: float = 0.0
    sent: bool = False
    result: int | None = None  # MAV_RESULT, None while pending or after a timeout
    done: bool = False
    progress: int | None = None
    attempts: int = 0


class CommandClient:
    def __init__(self, send: SendFn, timeout_s: float = DEFAULT_TIMEOUT_S, retries: int = DEFAULT_RETRIES) -> None:
        self.send, self.timeout_s, self.retries = send, timeout_s, retries
        self.queues: dict[int, deque[CommandWork]] = {}
        self.transmissions = 0
        self.resends = 0
        self.timeouts = 0
        self.unmatched_acks = 0

    def submit(self, command: int, params: Sequence[float], now: float,
               on_done: Callable[[CommandWork], None] | None = None) -> CommandWork | None:
        """Queue a command (7 params, padded with 0); sent at once if none of its id is in flight.
        Returns None when the same command is already queued or in flight."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        q = self.queues.setdefault(command, deque())
        if any(w.params == p for w in q):
            return None
        work = CommandWork(command, p, on_done, retries_left=self.retries)
        q.append(work)
        if len(q) == 1:
            self._transmit(work, now)
        return work

    def _transmit(self, work: CommandWork, now: float) -> None:
        if work.sent:
            work.confirmation = min(255, work.confirmation + 1)
            self.resends += 1
        work.sent = True
        work.attempts += 1
        self.transmissions += 1
        work.deadline = now + self.timeout_s
        self.send(work.command, work.confirmation, work.params)

    def on_ack(self, command: int, result: int, now: float, progress: int | None = None) -> CommandWork | None:
        """A COMMAND_ACK: ends (or, IN_PROGRESS, extends) the in-flight command of that id."""
        q = self.queues.get(command)
        if not q or not q[0].sent:
            self.unmatched_acks += 1
            return None
        work = q[0]
        if result == MAV_RESULT_IN_PROGRESS:
            work.progress = progress
            work.deadline = now + max(1, work.retries_left) * self.timeout_s
            return work
        work.result = result
        self._finish(work, now)
        return work

    def poll(self, now: float) -> None:
        """Resend what timed out, give up after the last retry (result None)."""
        for q in list(self.queues.values()):
            if not q:
                continue
            work = q[0]
            if not work.sent or now < work.deadline:
                continue
            if work.retries_left > 0:
                work.retries_left -= 1
                self._transmit(work, now)
            else:
                self.timeouts += 1
                self._finish(work, now)

    def _finish(self, work: CommandWork, now: float) -> None:
        q = self.queues[work.command]
        q.popleft()
        work.done = True
        if q:
            self._transmit(q[0], now)
        if work.on_done is not None:
            work.on_done(work)

    @property
    def in_flight(self) -> int:
        return sum(1 for q in self.queues.values() if q)

    def summary(self) -> dict[str, int]:
        return {"transmissions": self.transmissions, "resends": self.resends, "timeouts": self.timeouts,
                "unmatched_acks": self.unmatched_acks, "in_flight": self.in_flight}
