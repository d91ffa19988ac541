"""Missions (``firmware_params/missions/*.toml``) and the reference they give over time.

A mission plan is fixed when the take-off starts (position p0 on the ground, autopilot time t0):
take-off (quintic rise, zero velocity and acceleration at both ends) -> hover -> helix (entered
smoothly) -> hover -> end (land or hand back). ``MissionPlan.reference(t)`` is pure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from companion.config import Table
from companion.trajectory import Helix, Reference
from companion.vehicle import FIRMWARE_PARAMS

MISSIONS_DIR = FIRMWARE_PARAMS / "missions"


@dataclass(frozen=True)
class Mission:
    name: str
    source: str
    takeoff_altitude_m: float
    takeoff_s: float
    hover_before_s: float
    hover_after_s: float
    end: str  # "land" or "handback"
    radius_m: float
    omega_rad_s: float
    climb_m_s: float
    helix_s: float
    ramp_s: float


def load_mission(path: str | Path) -> Mission:
    root = Table.load(path)
    root.unknown_keys(["mission", "helix"])
    mt = root.table("mission")
    mt.unknown_keys(["name", "takeoff_altitude_m", "takeoff_s", "hover_before_s", "hover_after_s", "end"])
    ht = root.table("helix")
    ht.unknown_keys(["radius_m", "omega_rad_s", "climb_m_s", "duration_s", "ramp_s"])
    helix_s = ht.number("duration_s", positive=True)
    ramp = ht.number("ramp_s", 0.0, nonnegative=True)
    if ramp >= helix_s:
        raise ht.error("ramp_s", f"a ramp shorter than the helix ({helix_s} s)", ramp)
    return Mission(
        mt.string("name", Path(path).stem), str(path),
        mt.number("takeoff_altitude_m", positive=True, hi=100.0), mt.number("takeoff_s", positive=True),
        mt.number("hover_before_s", 0.0, nonnegative=True), mt.number("hover_after_s", 0.0, nonnegative=True),
        mt.string("end", "land", choices=("land", "handback")),
        ht.number("radius_m", nonnegative=True, hi=50.0), ht.number("omega_rad_s"), ht.number("climb_m_s"),
        helix_s, ramp,
    )


class MissionPlan:
    def __init__(self, mission: Mission, p0: tuple[float, float, float], t0: float, yaw: float = 0.0) -> None:
        self.m = mission
        self.p0 = p0
        self.t0 = t0
        self.yaw = yaw
        self.start = (p0[0], p0[1], p0[2] + mission.takeoff_altitude_m)
        self.t_hover1 = t0 + mission.takeoff_s
        self.t_helix = self.t_hover1 + mission.hover_before_s
        self.t_helix_end = self.t_helix + mission.helix_s
        self.t_end = self.t_helix_end + mission.hover_after_s
        self.helix = Helix(mission.radius_m, mission.omega_rad_s, mission.climb_m_s, self.start, yaw, self.t_helix,
                           mission.ramp_s)
        self.final = self.helix(self.t_helix_end).position_m

    def phase(self, t: float) -> str:
        if t < self.t_hover1:
            return "takeoff"
        if t < self.t_helix:
            return "hover"
        if t < self.t_helix_end:
            return "helix"
        if t < self.t_end:
            return "hover_end"
        return "done"

    def reference(self, t: float) -> Reference:
        ph = self.phase(t)
        if ph == "takeoff":
            x = (t - self.t0) / self.m.takeoff_s
            x = min(max(x, 0.0), 1.0)
            h = self.m.takeoff_altitude_m
            T = self.m.takeoff_s
            s = 10 * x**3 - 15 * x**4 + 6 * x**5
            sd = (30 * x**2 - 60 * x**3 + 30 * x**4) / T
            sdd = (60 * x - 180 * x**2 + 120 * x**3) / (T * T)
            return Reference((self.p0[0], self.p0[1], self.p0[2] + h * s), (0.0, 0.0, h * sd), (0.0, 0.0, h * sdd),
                             self.yaw)
        if ph == "hover":
            return Reference(self.start, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)
        if ph == "helix":
            return self.helix(t)
        return Reference(self.final, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)
