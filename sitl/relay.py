"""``sitl relay``: a UDP relay that impairs a MAVLink link on purpose, for testing
a companion's link handling against ``sitl run`` or a real autopilot. A shell: sockets and clocks.

    sitl relay --listen PORT --forward HOST:PORT [--loss P] [--jitter-ms J] [--dup P]
               [--drop-first-command] [--seed S] [--duration S]

The side that sends to ``--listen`` first is the client (say the autopilot, or ``sitl run`` with
``--offboard-remote-port PORT``); datagrams from it go to ``--forward`` (the companion's udpin
port), and the forward side's answers go back to the client's address. Each datagram, both ways:
dropped with probability ``loss``, else delayed by a uniform 0..``jitter_ms`` (so reordered when
the jitter exceeds the packet spacing) and duplicated with probability ``dup``. With
``--drop-first-command`` the first transmission of each COMMAND_LONG (MAVLink id 76: a
command id and its parameters), PARAM_SET and PARAM_REQUEST_READ is dropped, the link impairment
that showed the companion's unanswered commands (COMMAND_LONG's confirmation byte is skipped, so a
resend passes). The decisions come from
one seeded generator: the same seed and traffic give the same impairment. It stops after
``duration`` seconds (wall) and prints what it did.
"""

from __future__ import annotations

import dataclasses
import heapq
import random
import select
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

COMMAND_LONG_ID = 76
PARAM_SET_ID, PARAM_REQUEST_READ_ID = 23, 20
RESENT_IDS = (COMMAND_LONG_ID, PARAM_SET_ID, PARAM_REQUEST_READ_ID)


@dataclass
class RelayConfig:
    listen_port: int
    forward: tuple[str, int]
    host: str = "127.0.0.1"
    loss: float = 0.0
    jitter_ms: float = 0.0
    dup: float = 0.0
    drop_first_command: bool = False
    seed: int = 0
    duration_s: float = 60.0

    def check(self) -> None:
        for name in ("loss", "dup"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"--{name} {v:g} is outside [0, 1]")
        if not self.jitter_ms >= 0.0:
            raise ValueError(f"--jitter-ms {self.jitter_ms:g} must be >= 0")
        if not self.duration_s > 0.0:
            raise ValueError(f"--duration {self.duration_s:g} must be > 0")


def mavlink_msg_id(data: bytes) -> int | None:
    """The message id of a MAVLink 1 (0xFE) or 2 (0xFD) frame, None for anything else."""
    if len(data) >= 10 and data[0] == 0xFD:
        return data[7] | data[8] << 8 | data[9] << 16
    if len(data) >= 6 and data[0] == 0xFE:
        return data[5]
    return None


def command_key(data: bytes) -> bytes | None:
    """The identity of a request the sender resends until answered, without what changes between
    transmissions (sequence number, signature, COMMAND_LONG's confirmation byte): a COMMAND_LONG, a
    PARAM_SET or a PARAM_REQUEST_READ (message id and payload); None for anything else."""
    mid = mavlink_msg_id(data)
    if mid not in RESENT_IDS:
        return None
    start = 10 if data[0] == 0xFD else 6
    length = data[1]
    payload = data[start:start + length]
    if mid == COMMAND_LONG_ID:
        # wire order: 7 float params (28 bytes), command uint16, target system, target component,
        # confirmation (the last byte; MAVLink 2 may trim trailing zero bytes, so pad first)
        payload = (payload + bytes(33 - len(payload)))[:32]
    return bytes([mid]) + payload


@dataclass
class Impairment:
    """The per-datagram decisions, from one seeded generator."""

    cfg: RelayConfig
    rng: random.Random = field(init=False)
    seen_commands: set[bytes] = field(default_factory=set)
    counts: dict[str, int] = field(default_factory=lambda: {"in": 0, "dropped": 0, "commands_dropped": 0,
                                                            "params_dropped": 0, "duplicated": 0, "out": 0})

    def __post_init__(self) -> None:
        self.rng = random.Random(self.cfg.seed)

    def delays_s(self, data: bytes) -> list[float]:
        """When to send each copy of ``data`` from now [s]; [] drops it."""
        self.counts["in"] += 1
        if self.cfg.drop_first_command:
            key = command_key(data)
            if key is not None and key not in self.seen_commands:
                self.seen_commands.add(key)
                self.counts["commands_dropped" if key[0] == COMMAND_LONG_ID else "params_dropped"] += 1
                return []
        if self.rng.random() < self.cfg.loss:
            self.counts["dropped"] += 1
            return []
        copies = 2 if self.rng.random() < self.cfg.dup else 1
        self.counts["duplicated"] += copies - 1
        return [self.rng.uniform(0.0, self.cfg.jitter_ms) / 1000.0 for _ in range(copies)]


def run_relay(cfg: RelayConfig, stop: Callable[[], bool] | None = None) -> dict[str, Any]:
    """Relay until ``duration_s`` (wall) or ``stop()``; returns the counts per direction."""
    cfg.check()
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind((cfg.host, cfg.listen_port))
    upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    upstream.bind((cfg.host, 0))
    imp = {"to_forward": Impairment(cfg), "to_client": Impairment(dataclasses.replace(cfg, seed=cfg.seed + 1))}
    client: tuple[str, int] | None = None
    queue: list[tuple[float, int, str, bytes]] = []  # (due, order, direction, datagram)
    order = 0
    t_end = time.monotonic() + cfg.duration_s
    try:
        while True:
            now = time.monotonic()
            if now >= t_end or (stop is not None and stop()):
                break
            while queue and queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(queue)
                if direction == "to_forward":
                    upstream.sendto(data, cfg.forward)
                elif client is not None:
                    listen.sendto(data, client)
                imp[direction].counts["out"] += 1
            wait = min(t_end - now, (queue[0][0] - now) if queue else 0.05)
            ready, _, _ = select.select([listen, upstream], [], [], max(0.0, wait))
            for sock in ready:
                data, addr = sock.recvfrom(65535)
                if sock is listen:
                    client = addr
                    direction = "to_forward"
                else:
                    direction = "to_client"
                for d in imp[direction].delays_s(data):
                    order += 1
                    heapq.heappush(queue, (time.monotonic() + d, order, direction, data))
    finally:
        listen.close()
        upstream.close()
    return {k: v.counts for k, v in imp.items()}
