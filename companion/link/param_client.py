"""The MAVLink parameter protocol, client side: PARAM_REQUEST_READ and PARAM_SET
resent until the PARAM_VALUE of that name arrives. Pure: ``send`` callables and the caller's clock.

As MAVSDK's ``MavlinkParameterClient`` (``src/mavsdk/core/mavlink_parameter_client.cpp``): a request
is matched by the parameter's name, resent after a timeout, given up after 3 retries (an autopilot
does not answer a read of a name it does not have, so a give-up is the usual answer to an unknown
parameter). A set is done when the echo comes, with the value the autopilot kept (which may not be
the one asked for: out of range, or read-only). Several names can be in flight at once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

DEFAULT_TIMEOUT_S = 0.5
DEFAULT_RETRIES = 3

ReadFn = Callable[[str], None]
SetFn = Callable[[str, float, int], None]  # name, wire value, MAV_PARAM_TYPE


@dataclass
class ParamWork:
    name: str
    set_wire: float | None = None  # None: a read
    set_type: int = 9
    on_done: Callable[[ParamWork], None] | None = None
    retries_left: int = DEFAULT_RETRIES
    deadline: float = 0.0
    attempts: int = 0
    value: float | None = None  # the PARAM_VALUE's wire value; None after a give-up
    param_type: int | None = None
    done: bool = False


class ParamClient:
    def __init__(self, read: ReadFn, set_: SetFn, timeout_s: float = DEFAULT_TIMEOUT_S,
                 retries: int = DEFAULT_RETRIES) -> None:
        self._read, self._set = read, set_
        self.timeout_s, self.retries = timeout_s, retries
        self.pending: dict[str, ParamWork] = {}
        self.transmissions = 0
        self.resends = 0
        self.given_up: list[str] = []

    def read(self, name: str, now: float, on_done: Callable[[ParamWork], None] | None = None) -> ParamWork:
        return self._start(ParamWork(name, on_done=on_done, retries_left=self.retries), now)

    def set(self, name: str, wire_value: float, param_type: int, now: float,
            on_done: Callable[[ParamWork], None] | None = None) -> ParamWork:
        return self._start(ParamWork(name, wire_value, param_type, on_done, self.retries), now)

    def _start(self, work: ParamWork, now: float) -> ParamWork:
        old = self.pending.get(work.name)
        if old is not None and old.set_wire == work.set_wire:
            return old  # the same request in flight: it answers both
        self.pending[work.name] = work
        self._transmit(work, now)
        return work

    def _transmit(self, work: ParamWork, now: float) -> None:
        if work.attempts:
            self.resends += 1
        work.attempts += 1
        self.transmissions += 1
        work.deadline = now + self.timeout_s
        if work.set_wire is None:
            self._read(work.name)
        else:
            self._set(work.name, work.set_wire, work.set_type)

    def on_value(self, name: str, wire_value: float, param_type: int) -> ParamWork | None:
        """A PARAM_VALUE: ends the request for that name, if one is in flight."""
        work = self.pending.pop(name, None)
        if work is None:
            return None
        work.value, work.param_type, work.done = wire_value, param_type, True
        if work.on_done is not None:
            work.on_done(work)
        return work

    def poll(self, now: float) -> None:
        for work in list(self.pending.values()):
            if now < work.deadline:
                continue
            if work.retries_left > 0:
                work.retries_left -= 1
                self._transmit(work, now)
                continue
            del self.pending[work.name]
            work.done = True
            self.given_up.append(work.name)
            if work.on_done is not None:
                work.on_done(work)

    @property
    def idle(self) -> bool:
        return not self.pending

    def summary(self) -> dict[str, object]:
        return {"transmissions": self.transmissions, "resends": self.resends, "unanswered": list(self.given_up),
                "in_flight": len(self.pending)}
