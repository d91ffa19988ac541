"""``companion run``'s configuration and result (the command line's options; tests build them)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass
class ServiceConfig:
    connect: str = "udpin:0.0.0.0:14540"
    sysid: int = 1
    control_hz: float = 250.0
    arm: bool = False
    stale_s: float = 0.1
    profile: str = "auto"  # "auto" (from the autopilot's HEARTBEAT), "px4" or "ardupilot"
    resume_s: float = 10.0  # after a watchdog stop, wait this long (wall) for telemetry; 0: exit at once
    prestream_s: float = 1.0
    timeout_s: float = 120.0  # wall-time bound on the whole run
    summary_json: Path | None = None
    signing_key: Path | None = None
    tlog: Path | None = None
    output: str = "rates"  # "rates" (SET_ATTITUDE_TARGET) or "torque" (SET_ACTUATOR_CONTROL_TARGET)
    baud: int = 921600
    # the per-rotor estimator: "box_ls_track" (docs/design/control.md 2.7 with the common mode tracked, the default
    # since the campaigns), "box_ls" (2.7 as written) or "rls" (companion/estimation)
    estimator: str = "box_ls_track"
    # how ACTUATOR_OUTPUT_STATUS is read: "auto" (from PWM_MAIN_FUNCn/MINn/MAXn/TIMn), "pwm", "dshot" or
    # "normalized" (0..1, the SITL with SIM_ACT_NORM = 1); companion/link/motor_outputs.py
    motor_outputs: str = "auto"


@dataclass
class ServiceResult:
    exit_code: int
    summary: dict[str, Any] = field(default_factory=dict)
