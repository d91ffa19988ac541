"""Missions (``firmware_params/missions/*.toml``) and the reference they give over time.

A mission plan is fixed when the take-off starts (position p0 on the ground, autopilot time t0):
take-off (quintic rise, zero velocity and acceleration at both ends) -> hover -> the tracking part
(the paper's helix, entered smoothly, or waypoints joined by quintic segments with holds) ->
hover -> end (land or hand back). ``MissionPlan.reference(t)`` is pure. The tracking part is what
``rmse_m``/``mae_m`` are measured over.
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
    kind: str = "helix"  # "helix" or "waypoints"
    waypoints: tuple[tuple[tuple[float, float, float], float, float], ...] = ()  # (offset, speed, hold)
    # a helix fixed in space and time (campaigns over MAVLink fly a scenario's helix this way): its
    # origin [m, internal frame] and the autopilot time [s] it starts at; the vehicle is expected to be
    # held until then (the SITL's --start reference), so the controller and the estimator restart there
    helix_origin_m: tuple[float, float, float] | None = None
    helix_start_s: float | None = None


def load_mission(path: str | Path) -> Mission:
    root = Table.load(path)
    root.unknown_keys(["mission", "helix", "waypoint"])
    mt = root.table("mission")
    mt.unknown_keys(["name", "type", "takeoff_altitude_m", "takeoff_s", "hover_before_s", "hover_after_s", "end"])
    kind = mt.string("type", "helix", choices=("helix", "waypoints"))
    if kind == "waypoints":
        wps = []
        for wt in root.tables("waypoint"):
            wt.unknown_keys(["position_m", "speed_m_s", "hold_s"])
            pos = wt.vector("position_m", 3, lo=-1000.0, hi=1000.0)
            wps.append(((pos[0], pos[1], pos[2]), wt.number("speed_m_s", 1.0, positive=True, hi=20.0),
                        wt.number("hold_s", 0.0, nonnegative=True)))
        if not wps:
            raise mt.error("type", "at least one [[waypoint]] for a waypoint mission")
        return Mission(
            mt.string("name", Path(path).stem), str(path),
            mt.number("takeoff_altitude_m", positive=True, hi=100.0), mt.number("takeoff_s", positive=True),
            mt.number("hover_before_s", 0.0, nonnegative=True), mt.number("hover_after_s", 0.0, nonnegative=True),
            mt.string("end", "land", choices=("land", "handback")), 0.0, 0.0, 0.0, 0.0, 0.0, "waypoints", tuple(wps),
        )
    ht = root.table("helix")
    ht.unknown_keys(["radius_m", "omega_rad_s", "climb_m_s", "duration_s", "ramp_s", "origin_m", "start_s"])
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
        helix_s, ramp, helix_origin_m=_origin(ht), helix_start_s=ht.number("start_s", nonnegative=True)
        if ht.has("start_s") else None,
    )


def _origin(ht: Table) -> tuple[float, float, float] | None:
    if not ht.has("origin_m"):
        return None
    o = ht.vector("origin_m", 3, lo=-1000.0, hi=1000.0)
    return (o[0], o[1], o[2])


class MissionPlan:
    def __init__(self, mission: Mission, p0: tuple[float, float, float], t0: float, yaw: float = 0.0,
                 airborne: bool = False) -> None:
        """From the take-off point p0 [m, internal frame] at t0 [s]; ``airborne``: taking over a
        vehicle already in the air at p0, the mission starts there (no take-off segment)."""
        self.m = mission
        self.p0 = p0
        self.t0 = t0
        self.yaw = yaw
        self.start = p0 if airborne else (p0[0], p0[1], p0[2] + mission.takeoff_altitude_m)
        self.t_hover1 = t0 if airborne else t0 + mission.takeoff_s
        self.t_helix = self.t_hover1 + mission.hover_before_s
        if mission.helix_origin_m is not None:
            self.start = mission.helix_origin_m
        if mission.helix_start_s is not None:
            self.t_helix = max(self.t_hover1, mission.helix_start_s)
        self.t_helix_end = self.t_helix + mission.helix_s
        self.t_end = self.t_helix_end + mission.hover_after_s
        self.helix = Helix(mission.radius_m, mission.omega_rad_s, mission.climb_m_s, self.start, yaw, self.t_helix,
                           mission.ramp_s)
        self.segments: list[tuple[float, float, tuple[float, float, float], tuple[float, float, float]]] = []
        if mission.kind == "waypoints":
            # (t_start, duration, from, to) per segment; a hold is a segment from p to p
            t = self.t_helix
            here = self.start
            for offset, speed, hold in mission.waypoints:
                to = (self.start[0] + offset[0], self.start[1] + offset[1], self.start[2] + offset[2])
                dist = sum((a - b) ** 2 for a, b in zip(to, here, strict=True)) ** 0.5
                dur = max(1.0, 1.875 * dist / speed)  # quintic: peak speed = 1.875 * mean speed
                self.segments.append((t, dur, here, to))
                t += dur
                if hold > 0.0:
                    self.segments.append((t, hold, to, to))
                    t += hold
                here = to
            self.t_helix_end = t
            self.t_end = t + mission.hover_after_s
            self.final = here
        else:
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
            if self.segments:
                return self._waypoint_reference(t)
            return self.helix(t)
        return Reference(self.final, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)

    def _waypoint_reference(self, t: float) -> Reference:
        for t0, dur, a, b in self.segments:
            if t < t0 + dur:
                x = min(max((t - t0) / dur, 0.0), 1.0)
                s = 10 * x**3 - 15 * x**4 + 6 * x**5
                sd = (30 * x**2 - 60 * x**3 + 30 * x**4) / dur
                sdd = (60 * x - 180 * x**2 + 120 * x**3) / (dur * dur)
                d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
                return Reference((a[0] + d[0] * s, a[1] + d[1] * s, a[2] + d[2] * s),
                                 (d[0] * sd, d[1] * sd, d[2] * sd), (d[0] * sdd, d[1] * sdd, d[2] * sdd), self.yaw)
        return Reference(self.final, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), self.yaw)
