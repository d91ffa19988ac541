"""A sampled run written as the project's own files (vehicle, scenario, mission TOML), so that
``sitl run`` and ``companion run`` fly it over MAVLink and a user can fly any campaign run again by
hand. Numbers are written with ``repr`` (exact round trip: tests load them back)."""

from __future__ import annotations

import math
from collections.abc import Sequence

from companion.vehicle import VehicleModel
from sitl.plant.faults import RotorFault
from sitl.scenario import Scenario


def _v(x: Sequence[float]) -> str:
    return "[" + ", ".join(repr(float(a)) for a in x) + "]"


def vehicle_toml(v: VehicleModel) -> str:
    rs, arm, m = v.rotors, v.arm, v.arm.motion
    lines = ["[vehicle]", f'name = "{v.name}"', "", "[body]", f"mass_kg = {v.body_mass_kg!r}",
             "inertia_kg_m2 = [" + ", ".join(_v(row) for row in v.inertia_kg_m2) + "]",
             f"gravity_m_s2 = {v.gravity_m_s2!r}", f"linear_drag_n_per_m_s = {_v(v.linear_drag_n_per_m_s)}",
             f"quadratic_drag_n_per_m2_s2 = {_v(v.quadratic_drag_n_per_m2_s2)}",
             f"angular_drag_nm_per_rad_s = {_v(v.angular_drag_nm_per_rad_s)}", "",
             "[rotors]", f"max_thrust_n = {rs.max_thrust_n!r}",
             f"yaw_moment_per_thrust_m = {rs.yaw_moment_per_thrust_m!r}",
             f"motor_time_constant_s = {rs.motor_time_constant_s!r}", f"thr_mdl_fac = {rs.thr_mdl_fac!r}"]
    if rs.max_rpm is not None:
        lines.append(f"max_rpm = {rs.max_rpm!r}")
    if rs.desaturation != "collective_first":
        lines.append(f'desaturation = "{rs.desaturation}"')
    for r in rs.rotors:
        lines += ["[[rotors.rotor]]", f"number = {r.number}", f"position_m = {_v(r.position_m)}", f'spin = "{r.spin}"']
    lines += ["", "[arm]", f"enabled = {str(arm.enabled).lower()}", f"mount_point_m = {_v(arm.mount_point_m)}",
              f'coupling = "{arm.coupling}"']
    for k in arm.links:
        lines += ["[[arm.link]]", f"mass_kg = {k.mass_kg!r}", f"length_m = {k.length_m!r}", f"com_m = {k.com_m!r}",
                  f"inertia_kg_m2 = {k.inertia_kg_m2!r}"]
    lines += ["[arm.motion]", f'mode = "{m.mode}"', f"amplitude_rad = {_v(m.amplitude_rad)}",
              f"frequency_hz = {_v(m.frequency_hz)}", f"phase_rad = {_v(m.phase_rad)}",
              f"offset_rad = {_v(m.offset_rad)}", f"viscous_friction_nms = {m.viscous_friction_nms!r}"]
    return "\n".join(lines) + "\n"


def scenario_toml(s: Scenario) -> str:
    from companion.trajectory import Helix

    tr = s.trajectory
    if not isinstance(tr, Helix):
        raise ValueError(f"scenario {s.name}: only a helix trajectory can be written for a MAVLink run")
    lines = ["[scenario]", f'name = "{s.name}"', f"duration_s = {s.duration_s!r}", f"dt_s = {s.dt_s!r}",
             f"metrics_from_s = {s.metrics_from_s!r}", "", "[trajectory]", 'type = "helix"',
             f"radius_m = {tr.radius_m!r}", f"omega_rad_s = {tr.omega_rad_s!r}", f"climb_m_s = {tr.climb_m_s!r}",
             f"origin_m = {_v(tr.origin_m)}", f"yaw_rad = {tr.yaw_rad!r}", f"t0_s = {tr.t0_s!r}", "",
             "[initial]", f"position_m = {_v(s.initial_position_m)}",
             "velocity_m_s = " + ('"reference"' if s.initial_velocity_m_s is None else _v(s.initial_velocity_m_s)),
             "", "[arm]"]
    if s.arm_enabled is not None:
        lines.append(f"enabled = {str(s.arm_enabled).lower()}")
    for key, val in s.arm_motion.items():
        lines.append(f'{key} = "{val}"' if isinstance(val, str) else f"{key} = {_v(val)}")  # type: ignore[arg-type]
    w = s.wind
    lines += ["", "[wind]", f"force_n = {_v(w.force_n)}", f"gust_std_n = {_v(w.gust_std_n)}",
              f"gust_bandwidth_hz = {w.gust_bandwidth_hz!r}", f"seed = {w.seed}"]
    for f in s.rotor_faults:
        lines += ["", *_rotor_fault(f)]
    return "\n".join(lines) + "\n"


def _rotor_fault(f: RotorFault) -> list[str]:
    p = f.profile
    out = ["[[faults.rotor]]", f"rotor = {f.rotor}", f"effectiveness = {f.effectiveness!r}", f"bias_n = {f.bias_n!r}",
           f"off = {str(f.off).lower()}", f'kind = "{p.kind}"', f"start_s = {p.start_s!r}", f"ramp_s = {p.ramp_s!r}",
           f"period_s = {p.period_s!r}", f"duty = {p.duty!r}"]
    if f.stuck_thrust_n is not None:
        out.append(f"stuck_thrust_n = {f.stuck_thrust_n!r}")
    if math.isfinite(p.end_s):
        out.append(f"end_s = {p.end_s!r}")
    return out


def helix_mission_toml(s: Scenario, start_s: float) -> str:
    """The companion's mission for a scenario's helix: fixed in space, starting at autopilot time
    ``start_s`` (the SITL's release), flown for the scenario's duration, then handed back (Hold)."""
    from companion.trajectory import Helix

    tr = s.trajectory
    if not isinstance(tr, Helix) or tr.t0_s != 0.0 or tr.yaw_rad != 0.0 or tr.ramp_s != 0.0:
        raise ValueError(f"scenario {s.name}: the MAVLink transport flies a helix from t = 0 with zero yaw")
    return "\n".join([
        "[mission]", f'name = "{s.name}"', 'type = "helix"', "takeoff_altitude_m = 1.0", "takeoff_s = 1.0",
        "hover_before_s = 0.0", "hover_after_s = 0.0", 'end = "handback"', "", "[helix]",
        f"radius_m = {tr.radius_m!r}", f"omega_rad_s = {tr.omega_rad_s!r}", f"climb_m_s = {tr.climb_m_s!r}",
        f"duration_s = {s.duration_s!r}", "ramp_s = 0.0", f"origin_m = {_v(tr.origin_m)}", f"start_s = {start_s!r}",
    ]) + "\n"
