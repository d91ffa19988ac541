"""Build a controller from its gain file (``[controller] type`` picks the class), with the
airframe-dependent gains derived for the vehicle (derive.py)."""

from __future__ import annotations

from pathlib import Path

from companion.control.derive import RateLoop, for_vehicle
from companion.control.ftc import BacksteppingNtsmController
from companion.control.gains import FtcGains, PidGains, load_gains
from companion.control.pid import PidController
from companion.vehicle import VehicleModel

Controller = BacksteppingNtsmController | PidController


def make_controller(gains: FtcGains | PidGains | str | Path, vehicle: VehicleModel,
                    loop: RateLoop | None = None) -> Controller:
    g = for_vehicle(load_gains(gains) if isinstance(gains, str | Path) else gains, vehicle, loop)
    if isinstance(g, PidGains):
        return PidController(g, vehicle)
    return BacksteppingNtsmController(g, vehicle)
