"""Test helpers: a bridge on free loopback ports in a thread, and a pymavlink client."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from companion.link.ports import free_udp_ports
from sitl.bridge import Bridge, BridgeConfig
from sitl.mavlink_io import UdpLink, mavlink


class RunningBridge:
    """Start a Bridge in a thread; always stopped by ``stop()`` (use as a context manager)."""

    def __init__(self, **kw: Any) -> None:
        p = free_udp_ports(4)
        kw.setdefault("duration_s", 120.0)
        self.cfg = BridgeConfig(offboard_port=p[0], offboard_remote_port=p[1], gcs_port=p[2], gcs_remote_port=p[3],
                                **kw)
        self.bridge = Bridge(self.cfg)
        self.summary: dict[str, Any] | None = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        self.summary = self.bridge.run()

    def __enter__(self) -> RunningBridge:
        self.thread.start()
        return self

    def stop(self) -> dict[str, Any]:
        self.bridge.stop_requested = True
        self.thread.join(timeout=10)
        assert not self.thread.is_alive(), "bridge did not stop"
        assert self.summary is not None
        return self.summary

    def __exit__(self, *exc: object) -> None:
        if self.thread.is_alive():
            self.stop()

    def client(self, link: str = "offboard", sysid: int = 1, compid: int = 191, key: bytes | None = None) -> Client:
        c = self.cfg
        if link == "offboard":
            return Client(c.offboard_remote_port, c.offboard_port, sysid, compid, key)
        return Client(c.gcs_remote_port, c.gcs_port, 255, 190, key)


class Client:
    def __init__(self, bind_port: int, bridge_port: int, sysid: int, compid: int, key: bytes | None) -> None:
        self.link = UdpLink("client", ("127.0.0.1", bind_port), ("127.0.0.1", bridge_port), sysid, compid, key)
        self.mav = self.link.mav
        self.inbox: list[Any] = []

    def close(self) -> None:
        self.link.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def pump(self) -> None:
        self.link.poll(self.inbox.append)

    def wait(self, pred: Callable[[Any], bool], timeout: float = 5.0, on_msg: Callable[[Any], None] | None = None,
             ) -> Any:
        """First message (new or queued) for which pred is true; None after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            while self.inbox:
                m = self.inbox.pop(0)
                if on_msg is not None:
                    on_msg(m)
                if pred(m):
                    return m
            if time.monotonic() > deadline:
                return None
            import select

            select.select([self.link.sock], [], [], 0.02)
            self.pump()

    def wait_type(self, name: str, timeout: float = 5.0, **kw: Any) -> Any:
        return self.wait(lambda m: m.get_type() == name, timeout, **kw)

    def command(self, cmd: int, *params: float, timeout: float = 5.0, on_msg: Callable[[Any], None] | None = None,
                ) -> Any:
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(1, 1, cmd, 0, *p)
        return self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout, on_msg)

    def rates(self, t_ms: int, p: float, q: float, r: float, thrust: float, mask: int = 128) -> None:
        self.mav.set_attitude_target_send(t_ms, 1, 1, mask, [1.0, 0.0, 0.0, 0.0], p, q, r, thrust)


__all__ = ["Client", "RunningBridge", "free_udp_ports", "mavlink"]
