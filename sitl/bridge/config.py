"""``sitl run``'s configuration (the command line's options; tests build it directly)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from companion.vehicle import DEFAULT_VEHICLE


@dataclass
class BridgeConfig:
    vehicle: Path = DEFAULT_VEHICLE
    params: list[Path] = field(default_factory=list)
    scenario: Path | None = None
    lockstep: bool = True
    speed: float = 1.0
    frame_hz: float = 250.0
    physics_hz: float = 1000.0
    duration_s: float | None = None
    host: str = "127.0.0.1"
    offboard_port: int = 14580  # we listen here ...
    offboard_remote_port: int = 14540  # ... and send here (the companion's udpin port)
    gcs_port: int = 18570
    gcs_remote_port: int = 14550
    lockstep_timeout_s: float = 0.05
    # lockstep: the frame waits for the answer to the ODOMETRY sent this many frames ago. 0: the
    # setpoint acts on the next frame (no transport delay); 1: one frame later, and the companion
    # computes while the sim runs the next frame (faster, still reproducible)
    lockstep_lag: int = 0
    tlog: Path | None = None
    summary_json: Path | None = None
    signing_key: Path | None = None
    engine: str = "native"
    seed: int = 0
    # "ground": at rest on the ground, disarmed (a vehicle on the pad). "reference": armed, in the air,
    # trimmed on the scenario's reference at t = 0 and held there ("pinned", as on a test stand) for
    # ``hold_s`` of autopilot time, so that a companion can connect and take OFFBOARD; the plant is
    # released at autopilot time hold_s, its time 0 (scenario times are plant times). For campaigns
    # over MAVLink (sitl/campaign/mavlink.py), which must fly what the in-process runs fly.
    start: str = "ground"
    hold_s: float = 0.0
    # the personality toward the peers (sitl/bridge/personality.py): "px4" or "ardupilot"
    autopilot: str = "px4"
    ardupilot_version: str = "4.6"
    px4_version: str = "1.16"
