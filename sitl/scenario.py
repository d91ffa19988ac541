"""Scenario files (``firmware_params/scenarios/*.toml``): duration, trajectory, initial state, arm
motion, wind and the fault schedule in both fault models, used by ``sitl experiment`` and by
``sitl run --scenario``. Loaded once and validated; errors name the file, the key and the rule.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from companion.config import ConfigError, Table
from companion.control.common import extract_thrust_attitude
from companion.rotation import euler_to_quat
from companion.trajectory import Helix, Hover
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel
from sitl.plant.faults import FaultError, FaultSchedule, Profile, RotorFault, VirtualFault
from sitl.plant.wind import Wind

SCENARIOS_DIR = FIRMWARE_PARAMS / "scenarios"


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    description: str
    duration_s: float
    dt_s: float
    metrics_from_s: float  # the fault onset: metrics use samples with t >= this
    trajectory: Helix | Hover
    initial_position_m: tuple[float, float, float]
    initial_velocity_m_s: tuple[float, float, float] | None  # None: the reference's at t = 0
    arm_enabled: bool | None
    arm_motion: dict[str, object]
    wind: Wind
    virtual_faults: tuple[VirtualFault, ...]
    rotor_faults: tuple[RotorFault, ...]
    paper_reduction_vs_pid_pct: dict[str, dict[str, list[float]]] = field(default_factory=dict)

    def faults(self, fault_model: str) -> FaultSchedule:
        """A fresh schedule for the chosen fault model ('paper': Eq. 8 on U1..U4; 'rotor')."""
        if fault_model == "paper":
            return FaultSchedule(virtual=list(self.virtual_faults))
        if fault_model == "rotor":
            return FaultSchedule(rotor=list(self.rotor_faults))
        raise ValueError(f"fault model must be 'paper' or 'rotor', got {fault_model!r}")

    def vehicle_for(self, vehicle: VehicleModel) -> VehicleModel:
        """The vehicle with this scenario's arm settings applied."""
        arm = vehicle.arm
        if self.arm_enabled is not None:
            arm = dataclasses.replace(arm, enabled=self.arm_enabled)
        if self.arm_motion:
            arm = dataclasses.replace(arm, motion=dataclasses.replace(arm.motion, **self.arm_motion))  # type: ignore[arg-type]
        return dataclasses.replace(vehicle, arm=arm)


def _profile(t: Table) -> Profile:
    try:
        return Profile(
            kind=t.string("kind", "step", choices=("step", "ramp", "intermittent")),
            start_s=t.number("start_s", 0.0, nonnegative=True),
            end_s=t.number("end_s", math.inf) if t.has("end_s") else math.inf,
            ramp_s=t.number("ramp_s", 0.0, nonnegative=True),
            period_s=t.number("period_s", 1.0, positive=True),
            duty=t.number("duty", 0.5, lo=0.0, hi=1.0, lo_open=True),
        )
    except FaultError as exc:
        raise t.error("start_s", str(exc)) from None


_PROFILE_KEYS = ["kind", "start_s", "end_s", "ramp_s", "period_s", "duty"]


def load_scenario(path: str | Path) -> Scenario:
    root = Table.load(path)
    root.unknown_keys(["scenario", "trajectory", "initial", "arm", "wind", "faults", "paper"])
    st = root.table("scenario")
    st.unknown_keys(["name", "description", "duration_s", "dt_s", "metrics_from_s"])
    duration = st.number("duration_s", positive=True)
    dt = st.number("dt_s", 1e-3, positive=True, hi=0.02)
    metrics_from = st.number("metrics_from_s", 0.0, nonnegative=True)
    if metrics_from >= duration:
        raise st.error("metrics_from_s", f"a time before the end of the run ({duration} s)", metrics_from)
    tt = root.table("trajectory")
    kind = tt.string("type", choices=("helix", "hover"))
    traj: Helix | Hover
    if kind == "helix":
        tt.unknown_keys(["type", "radius_m", "omega_rad_s", "climb_m_s", "origin_m", "yaw_rad", "t0_s"])
        o = tt.vector("origin_m", 3, [0.0, 0.0, 0.0])
        traj = Helix(tt.number("radius_m", 0.4, nonnegative=True), tt.number("omega_rad_s", math.pi),
                     tt.number("climb_m_s", 0.25), (o[0], o[1], o[2]), tt.number("yaw_rad", 0.0),
                     tt.number("t0_s", 0.0))
    else:
        tt.unknown_keys(["type", "position_m", "yaw_rad"])
        p = tt.vector("position_m", 3)
        traj = Hover((p[0], p[1], p[2]), tt.number("yaw_rad", 0.0))
    it = root.table("initial", optional=True)
    it.unknown_keys(["position_m", "velocity_m_s"])
    ref0 = traj(0.0)
    p0 = it.vector("position_m", 3, list(ref0.position_m))
    if it.has("velocity_m_s") and it.data["velocity_m_s"] != "reference":
        v = it.vector("velocity_m_s", 3)
        v0: tuple[float, float, float] | None = (v[0], v[1], v[2])
    else:
        v0 = None
    at = root.table("arm", optional=True)
    at.unknown_keys(["enabled", "mode", "amplitude_rad", "frequency_hz", "phase_rad", "offset_rad"])
    arm_enabled = at.boolean("enabled") if at.has("enabled") else None
    motion: dict[str, object] = {}
    if at.has("mode"):
        motion["mode"] = at.string("mode", choices=("prescribed", "torque", "hold"))
    for key in ("amplitude_rad", "frequency_hz", "phase_rad", "offset_rad"):
        if at.has(key):
            vv = at.vector(key, 2, broadcast=True)
            motion[key] = (vv[0], vv[1])
    wt = root.table("wind", optional=True)
    wt.unknown_keys(["force_n", "gust_std_n", "gust_bandwidth_hz", "seed"])
    wf = wt.vector("force_n", 3, [0.0, 0.0, 0.0])
    wg = wt.vector("gust_std_n", 3, [0.0, 0.0, 0.0], nonnegative=True)
    wind = Wind((wf[0], wf[1], wf[2]), (wg[0], wg[1], wg[2]), wt.number("gust_bandwidth_hz", 1.0, positive=True),
                wt.integer("seed", 0))
    ft = root.table("faults", optional=True)
    ft.unknown_keys(["virtual", "rotor"])
    virtual = []
    if ft.has("virtual"):
        for vt in ft.tables("virtual"):
            vt.unknown_keys(["rho", "bias", *_PROFILE_KEYS])
            rho = vt.vector("rho", 4, [1.0] * 4, lo=0.0, hi=1.0)
            bias = vt.vector("bias", 4, [0.0] * 4)
            virtual.append(VirtualFault((rho[0], rho[1], rho[2], rho[3]), (bias[0], bias[1], bias[2], bias[3]),
                                        _profile(vt)))
    rotor = []
    if ft.has("rotor"):
        for rt in ft.tables("rotor"):
            rt.unknown_keys(["rotor", "effectiveness", "bias_n", "stuck_thrust_n", "off", *_PROFILE_KEYS])
            try:
                rotor.append(RotorFault(
                    rotor=rt.integer("rotor", lo=1, hi=4),
                    effectiveness=rt.number("effectiveness", 1.0, lo=0.0, hi=1.0),
                    bias_n=rt.number("bias_n", 0.0),
                    stuck_thrust_n=rt.number("stuck_thrust_n", nonnegative=True) if rt.has("stuck_thrust_n") else None,
                    off=rt.boolean("off", False),
                    profile=_profile(rt),
                ))
            except FaultError as exc:
                raise rt.error("rotor", str(exc)) from None
    paper: dict[str, dict[str, list[float]]] = {}
    pt = root.table("paper", optional=True)
    for ctrl, sub in pt.data.items():
        if not isinstance(sub, dict):
            raise pt.error(ctrl, "a table {rmse = [x, y, z], mae = [x, y, z]}", sub)
        ct = pt.table(ctrl)
        ct.unknown_keys(["rmse", "mae"])
        paper[ctrl] = {k: list(ct.vector(k, 3)) for k in ("rmse", "mae") if ct.has(k)}
    return Scenario(
        st.string("name", Path(path).stem), str(path), st.string("description", ""), duration, dt,
        metrics_from, traj, (p0[0], p0[1], p0[2]), v0, arm_enabled, motion, wind, tuple(virtual),
        tuple(rotor), paper,
    )


def start_state(plant: Any, veh: VehicleModel, scenario: Scenario, fault_model: str) -> Any:
    """The run's initial plant state on the scenario's reference at t = 0."""
    ref0 = scenario.trajectory(0.0)
    v0 = scenario.initial_velocity_m_s or ref0.velocity_m_s
    if fault_model == "paper":
        # docs/design/control.md 4.2: level, at rest in rotation (the reproduction's initial condition)
        return plant.initial_state(position_m=scenario.initial_position_m, velocity_m_s=v0)
    # rotors cannot deliver the instant 80 N*m the level start asks for (the helix needs
    # 0.38 rad of roll at t = 0): start trimmed, attitude and rotor thrust on the reference
    q0, thrust0 = trim(ref0.acceleration_m_s2, ref0.yaw_rad, veh.total_mass_kg, veh.gravity_m_s2)
    u0 = veh.rotors.signal_from_thrust(thrust0 / 4.0)
    return plant.initial_state(position_m=scenario.initial_position_m, velocity_m_s=v0,
                               attitude_q=q0, motor_signal=(u0, u0, u0, u0))


def trim(acc: tuple[float, float, float], yaw: float, m: float, g: float
         ) -> tuple[tuple[float, float, float, float], float]:
    """Attitude and collective thrust that produce the acceleration ``acc`` (Eqs. 41-45)."""
    up = (m * acc[0], m * acc[1], m * (acc[2] + g))
    n = math.sqrt(sum(c * c for c in up))
    _, phi, theta = extract_thrust_attitude(up[0], up[1], up[2], yaw, (0.0, 0.0, 1.0), 0.0, math.pi / 2)
    return euler_to_quat(phi, theta, yaw), n


def paper_case_path(case: int) -> Path:
    names = {0: "nofault", 1: "case1", 2: "case2", 3: "case3"}
    if case not in names:
        raise ConfigError(SCENARIOS_DIR, "case", "0 (no fault), 1, 2 or 3", case)
    return SCENARIOS_DIR / f"{names[case]}.toml"
