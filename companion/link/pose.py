"""The vehicle's pose from what ArduPilot sends, pure: ArduPilot never streams
ODOMETRY (message 331 is not in its table of streamable messages, libraries/GCS_MAVLink/GCS_Common.cpp,
so a SET_MESSAGE_INTERVAL for it is denied); its pose is LOCAL_POSITION_NED (position and velocity
in NED from the EKF origin) plus ATTITUDE_QUATERNION (FRD -> NED, body rates FRD), each stamped
with ``time_boot_ms`` and scheduled as separate streams.

The two are matched by time: a sample of one stream pairs with the latest unpaired sample of the
other when their stamps are at most ``window_ms`` apart; the pair's time is the later stamp, and
the position is carried to it with its own velocity (so an attitude 4 ms newer than the position
does not see a position 4 ms old). Each sample is used once. Conversions go through
``companion.link.frames`` only; a non-finite field or a degenerate quaternion drops the sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from companion.link import frames
from companion.link.autopilot import VehicleState


@dataclass
class _Sample:
    t_ms: int
    values: tuple[float, ...]
    used: bool = False


class PoseAssembler:
    def __init__(self, window_ms: int = 8) -> None:
        self.window_ms = window_ms
        self._pos: _Sample | None = None  # x, y, z, vx, vy, vz (NED)
        self._att: _Sample | None = None  # q (w, x, y, z: FRD -> NED), rollspeed, pitchspeed, yawspeed
        self.invalid = 0  # samples dropped: non-finite or a degenerate quaternion
        self.unpaired = 0  # samples replaced before their partner came within the window

    def on_local_position(self, time_boot_ms: int, xyz_ned: tuple[float, float, float],
                          v_ned: tuple[float, float, float]) -> VehicleState | None:
        vals = (*xyz_ned, *v_ned)
        if not all(math.isfinite(v) for v in vals):
            self.invalid += 1
            return None
        self._replace("_pos", _Sample(time_boot_ms, vals))
        return self._pair()

    def on_attitude_quaternion(self, time_boot_ms: int, q_frd_ned: tuple[float, float, float, float],
                               rates_frd: tuple[float, float, float]) -> VehicleState | None:
        vals = (*q_frd_ned, *rates_frd)
        n = math.sqrt(sum(c * c for c in q_frd_ned)) if all(math.isfinite(v) for v in vals) else 0.0
        if not 0.5 < n < 1.5:
            self.invalid += 1
            return None
        self._replace("_att", _Sample(time_boot_ms, (*(c / n for c in q_frd_ned), *rates_frd)))
        return self._pair()

    def _replace(self, slot: str, sample: _Sample) -> None:
        old = getattr(self, slot)
        if old is not None and not old.used:
            self.unpaired += 1
        setattr(self, slot, sample)

    def _pair(self) -> VehicleState | None:
        p, a = self._pos, self._att
        if p is None or a is None or p.used or a.used or abs(p.t_ms - a.t_ms) > self.window_ms:
            return None
        p.used = a.used = True
        t_ms = max(p.t_ms, a.t_ms)
        dt = (t_ms - p.t_ms) * 1e-3
        x, y, z, vx, vy, vz = p.values
        pos = frames.ned_to_internal((x + vx * dt, y + vy * dt, z + vz * dt))
        vel = frames.ned_to_internal((vx, vy, vz))
        q = frames.quat_ned_to_internal(a.values[:4])
        rates = frames.frd_to_flu(a.values[4:7])
        return VehicleState(t_ms * 1e-3, pos, vel, q, rates)
