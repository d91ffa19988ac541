"""The SITL's COMMAND_LONG server, answering as PX4 does (docs/design/mavlink.md 1.5, 3): a COMMAND_ACK
for every command addressed to us, UNSUPPORTED for what we do not do. A repeated command gets the
same answer as the first (arming an armed vehicle, setting the mode it is in, the same interval:
idempotent, as PX4's commander), so a client's resend after a lost ACK is harmless.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from sitl.bridge.faults import inject_failure
from sitl.bridge.telemetry import ID_TO_NAME, StreamTable, TelemetryEncoder
from sitl.mavlink_io import mavlink

FORCE_ARM_MAGIC = 21196  # PX4; ArduPilot's is 2989 (personality.py)
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4


class CommandServer:
    """``sim`` is the bridge: its core (modes, arming), time, plant and parameters."""

    def __init__(self, sim: Any, streams: StreamTable, encoder: TelemetryEncoder,
                 statustext: Callable[[int, str], None]) -> None:
        self.sim, self.streams, self.encoder, self.statustext = sim, streams, encoder, statustext

    def on_command_long(self, link: Any, m: Any) -> None:
        link.send(mavlink.MAVLink_command_ack_message(m.command, self._result(link, m)))

    def _result(self, link: Any, m: Any) -> int:
        cmd, sim = m.command, self.sim
        p = [m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7]
        ardupilot = self.streams.personality.name == "ardupilot"
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not math.isfinite(p[0]) or not (int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
                return MAV_RESULT_DENIED
            main = int(p[1]) if math.isfinite(p[1]) else -1
            sub = int(p[2]) if math.isfinite(p[2]) else 0
            ok = sim.core.set_mode(sim.t, main)[0] if ardupilot else sim.core.set_mode(sim.t, main, sub)[0]
            return MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] not in (0.0, 1.0):
                return MAV_RESULT_DENIED
            ok, _ = sim.core.arm(sim.t, p[0] == 1.0, p[1] == self.streams.personality.force_arm_magic)
            return MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            ok = sim.core.set_mode(sim.t, 9)[0] if ardupilot else sim.core.set_mode(sim.t, 4, 6)[0]
            return MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
        if cmd == mavlink.MAV_CMD_INJECT_FAILURE:
            if ardupilot:  # ArduPilot has no MAV_CMD_INJECT_FAILURE (its SITL uses SIM_* parameters)
                return MAV_RESULT_UNSUPPORTED
            return inject_failure(sim, p, self.statustext)
        if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_interval(link, p)
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(link, p[0])
        if cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            link.send(self.encoder.autopilot_version())
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_UNSUPPORTED

    def _set_interval(self, link: Any, p: list[float]) -> int:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return MAV_RESULT_DENIED
        mid = int(p[0])
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return MAV_RESULT_ACCEPTED  # constant rate stream, never adjusted (as PX4)
        name = ID_TO_NAME.get(mid)
        if name is None or not self.streams.streamable(name):
            return self.streams.personality.refuse_result  # PX4 UNSUPPORTED, ArduPilot DENIED
        self.streams.set_interval(link.name, name, p[1])
        return MAV_RESULT_ACCEPTED

    def _request_message(self, link: Any, p1: float) -> int:
        if not math.isfinite(p1):
            return MAV_RESULT_DENIED
        mid = int(p1)
        if mid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.send(self.encoder.autopilot_version())
            return MAV_RESULT_ACCEPTED
        if mid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            link.send(self.encoder.heartbeat(self.sim.core))
            return MAV_RESULT_ACCEPTED
        name = ID_TO_NAME.get(mid)
        if name is None or not self.streams.streamable(name):
            return self.streams.personality.refuse_result
        if not self.encoder.publishes(name):
            return MAV_RESULT_FAILED  # PX4's MAV_CMD_REQUEST_MESSAGE when the stream has nothing to send
        link.send(self.sim.build(name))
        return MAV_RESULT_ACCEPTED
