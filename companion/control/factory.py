"""Build a controller from its gain file (``[controller] type`` picks the class)."""

from __future__ import annotations

from pathlib import Path

from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import FtcGains, PidGains, load_gains
from companion.control.pid import PidController
from companion.vehicle import VehicleModel

Controller = BacksteppingNtsmController | PidController


def make_controller(gains: FtcGains | PidGains | str | Path, vehicle: VehicleModel) -> Controller:
    g = load_gains(gains) if isinstance(gains, str | Path) else gains
    if isinstance(g, PidGains):
        return PidController(g, vehicle)
    return BacksteppingNtsmController(g, vehicle)
