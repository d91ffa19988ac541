"""Faults and environment set over MAVLink (the SITL's side of the fault-injection command line):
MAV_CMD_INJECT_FAILURE as PX4 does it (gated by SYS_FAILURE_EN, docs/design/mavlink.md 3.2) and the
SITL's own SIM_* parameters (rotor effectiveness and bias, wind, the arm's motion). Both act on the
plant's fault list in plant time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from companion.link import frames
from sitl.autopilot.params import ParamStore
from sitl.mavlink_io import mavlink
from sitl.plant.faults import Profile, RotorFault
from sitl.plant.wind import Wind

MAV_RESULT_ACCEPTED, MAV_RESULT_DENIED, MAV_RESULT_UNSUPPORTED = 0, 2, 3


def inject_failure(sim: Any, p: list[float], statustext: Callable[[int, str], None]) -> int:
    """MAV_CMD_INJECT_FAILURE as PX4: only with SYS_FAILURE_EN = 1. Motors (unit 101): OK clears,
    OFF stops, STUCK holds the current thrust, SLOW halves the effectiveness, INTERMITTENT
    switches off 50 % of each second; other types are unsupported for motors. ``sim`` is the
    bridge (its plant, state, params, time and the list of faults applied)."""
    if not sim.params.get("SYS_FAILURE_EN"):
        statustext(4, "Failure injection denied: SYS_FAILURE_EN = 0")
        return MAV_RESULT_DENIED
    if not (math.isfinite(p[0]) and math.isfinite(p[1])) or int(p[0]) != mavlink.FAILURE_UNIT_SYSTEM_MOTOR:
        return MAV_RESULT_UNSUPPORTED
    ftype = int(p[1])
    inst = int(p[2]) if math.isfinite(p[2]) else 0
    if not 0 <= inst <= 4:
        return MAV_RESULT_DENIED
    tp = sim.state.t_s  # faults act in plant time
    plant = sim.plant
    thrusts = plant.rotor_thrusts(sim.state.motor_signal, tp) if hasattr(plant, "rotor_thrusts") \
        else plant.model.rotor_thrusts(sim.state.motor_signal, tp)
    for mot in [inst] if inst > 0 else [1, 2, 3, 4]:
        now = Profile(start_s=tp)
        if ftype == mavlink.FAILURE_TYPE_OK:
            plant.faults.clear(mot)
        elif ftype == mavlink.FAILURE_TYPE_OFF:
            plant.faults.replace_rotor(RotorFault(rotor=mot, off=True, profile=now))
        elif ftype == mavlink.FAILURE_TYPE_STUCK:
            plant.faults.replace_rotor(RotorFault(rotor=mot, stuck_thrust_n=thrusts[mot - 1], profile=now))
        elif ftype == mavlink.FAILURE_TYPE_SLOW:
            plant.faults.replace_rotor(RotorFault(rotor=mot, effectiveness=0.5, profile=now))
        elif ftype == mavlink.FAILURE_TYPE_INTERMITTENT:
            prof = Profile("intermittent", start_s=tp, period_s=1.0, duty=0.5)
            plant.faults.replace_rotor(RotorFault(rotor=mot, off=True, profile=prof))
        else:
            return MAV_RESULT_UNSUPPORTED
        sim.faults_applied.append({"t_s": round(sim.t, 4), "source": "MAV_CMD_INJECT_FAILURE", "motor": mot,
                                   "type": ftype})
    statustext(4, f"Failure injected: motor {inst or 'all'} type {ftype}")
    return MAV_RESULT_ACCEPTED


def apply_sim_param(sim: Any, name: str, remake_plant: Callable[[bool], Any]) -> None:
    """A SIM_* parameter that changed: rotor faults (SIM_MOTn_EFF/BIAS from SIM_FAULT_T, autopilot
    time), wind (SIM_WIND_N/E/D, NED force [N]), the arm's motion (SIM_ARM_EN: the plant is made
    again by ``remake_plant(arm_motion_enabled)``)."""
    p: ParamStore = sim.params
    if name.startswith("SIM_MOT") or name == "SIM_FAULT_T":
        for mot in (1, 2, 3, 4):
            eff, bias = p.get(f"SIM_MOT{mot}_EFF"), p.get(f"SIM_MOT{mot}_BIAS")
            sim.plant.faults.clear(mot)
            if eff < 1.0 or bias != 0.0:
                # SIM_FAULT_T is autopilot time (what telemetry shows); the plant's clock starts at the release
                start = max(sim.state.t_s, p.get("SIM_FAULT_T") - sim.t_release)
                sim.plant.faults.add(RotorFault(rotor=mot, effectiveness=eff, bias_n=bias,
                                                profile=Profile(start_s=start)))
        sim.faults_applied.append({"t_s": round(sim.t, 4), "source": "param", "param": name, "value": p.get(name)})
    elif name.startswith("SIM_WIND"):
        f = frames.ned_to_internal((p.get("SIM_WIND_N"), p.get("SIM_WIND_E"), p.get("SIM_WIND_D")))
        sim.plant.wind = Wind(force_n=f)
        if hasattr(sim.plant, "model"):
            sim.plant.model.wind = sim.plant.wind
    elif name == "SIM_ARM_EN":
        sim.plant = remake_plant(bool(p.get("SIM_ARM_EN")))
