"""Benchmarks for ``sitl bench``: medians of repeated blocks, measured in one run (the machines
are shared and noisy, so only medians and ratios from the same run mean much)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from companion.vehicle import VehicleModel
from sitl.plant.plant import Plant


def median_us(fn: Callable[[int], None], steps: int, blocks: int = 15) -> float:
    """Median over ``blocks`` of the mean time per step [us] of ``fn(steps)``."""
    fn(min(steps, 200))  # warm-up
    samples = []
    for _ in range(blocks):
        t0 = time.perf_counter()
        fn(steps)
        samples.append((time.perf_counter() - t0) / steps * 1e6)
    return statistics.median(samples)


def plant_step_us(vehicle: VehicleModel, *, coupling: str | None = None, arm: bool = True,
                  engine: str = "native", steps: int = 1000, blocks: int = 15, compiled: bool | None = False) -> float:
    """One rotor-mode plant step (hover signals, the arm swinging) at dt = 1 ms; ``compiled``: the
    native engine's compiled step (sitl/plant/compiled.py; None: when numba is there)."""
    from sitl.plant.jsbsim_engine import make_plant

    kw = {"compiled": compiled} if engine == "native" else {}
    plant = make_plant(engine, vehicle, ground_z_m=None, coupling=coupling, arm_enabled=arm, **kw)
    state = plant.initial_state(position_m=(0.0, 0.0, 10.0))
    u = list(state.motor_signal)
    holder = [state]

    def run(n: int) -> None:
        s = holder[0]
        step = plant.step_rotor
        for _ in range(n):
            s = step(s, u, 1e-3)
        holder[0] = s

    try:
        return median_us(run, steps, blocks)
    finally:
        if hasattr(plant, "close"):
            plant.close()


def controller_step_us(vehicle: VehicleModel, kind: str, steps: int = 1000, blocks: int = 15) -> float:
    """One controller step on a measurement near the helix (paper gains)."""
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.gains import default_gains_path
    from companion.rotation import euler_to_quat
    from companion.trajectory import Helix

    ctrl = make_controller(default_gains_path(kind), vehicle)
    traj = Helix()
    q = euler_to_quat(0.02, -0.01, 0.005)
    ms = [measure(k * 1e-3, (0.01, -0.02, 0.03), (1.2, 0.1, 0.25), q, (0.1, -0.05, 0.02)) for k in range(steps)]
    refs = [traj(k * 1e-3) for k in range(steps)]

    def run(n: int) -> None:
        step = ctrl.step
        for k in range(n):
            step(ms[k], refs[k], 1e-3)

    return median_us(run, steps, blocks)


def closed_loop_step_us(vehicle: VehicleModel, steps: int = 1000, blocks: int = 7,
                        compiled: bool | None = None) -> float:
    """Plant (paper mode, arm swinging) + FTC + measurement per 1 kHz tick, as the scalar engine
    (``run_one``) flies the experiments: the plant and the FTC as it picks them (their steps on their
    compiled laws when numba is there; ``compiled=False``: both on CPython)."""
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.gains import default_gains_path
    from companion.trajectory import Helix
    from sitl.harness.experiment import compiled_stepper
    from sitl.plant.jsbsim_engine import make_plant

    plant = make_plant("native", vehicle, compiled=compiled, ground_z_m=None, coupling="lumped")
    obj = make_controller(default_gains_path("ftc"), vehicle)
    ctrl = compiled_stepper(obj, compiled, False) or obj  # as run_one steps it
    traj = Helix()
    holder = [plant.initial_state(velocity_m_s=traj(0.0).velocity_m_s)]

    def run(n: int) -> None:
        s = holder[0]
        for _ in range(n):
            t = s.t_s
            m = measure(t, s.position_m, s.velocity_m_s, s.attitude_q, s.body_rates_rad_s)
            out = ctrl.step(m, traj(t), 1e-3)
            ctrl.note_applied(out.u)
            s = plant.step_generalized(s, out.u, 1e-3)
        holder[0] = s

    return median_us(run, steps, blocks)


def rotor_closed_loop_step_us(vehicle: VehicleModel, steps: int = 1000, blocks: int = 7,
                              compiled: bool | None = None) -> float:
    """What ``run_one`` does per 1 kHz tick on the rotor fault model: measurement, helix, the FTC
    (ftc_torque_real_rotors), the quad-X allocation, the rotor signals and the plant's rotor step with the coupled
    arm (the FTC's and the plant's steps compiled when numba is there, as ``run_one`` picks them;
    ``compiled=False``: CPython): the scalar engine's counterpart of RotorPy's SE3 control +
    multirotor step."""
    from companion.control.allocation import QuadXAllocator
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.ftc import BacksteppingNtsmController
    from companion.control.gains import load_gains
    from companion.trajectory import Helix
    from companion.vehicle import FIRMWARE_PARAMS
    from sitl.harness.experiment import compiled_stepper
    from sitl.plant.jsbsim_engine import make_plant

    plant = make_plant("native", vehicle, compiled=compiled, ground_z_m=None)
    obj = make_controller(load_gains(FIRMWARE_PARAMS / "controllers" / "torque/ftc_real_rotors.toml"), vehicle)
    if isinstance(obj, BacksteppingNtsmController):
        obj.set_actuator_model(vehicle.rotors.motor_time_constant_s)
    ctrl = compiled_stepper(obj, compiled, False) or obj  # as run_one steps it
    alloc, rs = QuadXAllocator(vehicle), vehicle.rotors
    traj = Helix()
    holder = [plant.initial_state(velocity_m_s=traj(0.0).velocity_m_s)]

    def run(n: int) -> None:
        s = holder[0]
        for _ in range(n):
            t = s.t_s
            m = measure(t, s.position_m, s.velocity_m_s, s.attitude_q, s.body_rates_rad_s)
            out = ctrl.step(m, traj(t), 1e-3)
            T, applied = alloc.allocate(out.u)
            ctrl.note_applied(applied)
            s = plant.step_rotor(s, [rs.signal_from_thrust(x) for x in T], 1e-3)
        holder[0] = s

    return median_us(run, steps, blocks)


def rotorpy_step_us(steps: int = 500, blocks: int = 7) -> float | None:
    """RotorPy 3.0's own loop at 1 kHz, as its ``simulate`` runs it: ``SE3Control.update`` +
    ``Multirotor.step`` (Crazyflie parameters, a circle); None when rotorpy is not installed (it is
    the optional ``compare`` extra, not a dependency)."""
    try:
        import numpy as np
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:
        return None
    veh, ctrl = Multirotor(quad_params), SE3Control(quad_params)
    traj = ThreeDCircularTraj(radius=np.array([1.0, 1.0, 0.0]))
    holder: list[Any] = [{"x": np.array([1.0, 0.0, 0.0]), "v": np.zeros(3), "q": np.array([0.0, 0.0, 0.0, 1.0]),
                          "w": np.zeros(3), "wind": np.zeros(3), "rotor_speeds": np.full(4, 1788.53)}, 0.0]

    def run(n: int) -> None:
        state, t = holder
        for _ in range(n):
            state = veh.step(state, ctrl.update(t, state, traj.update(t)), 1e-3)
            t += 1e-3
        holder[0], holder[1] = state, t

    return median_us(run, steps, blocks)


def rotorpy_comparison(vehicle: VehicleModel, fast_step_us: float | None) -> dict[str, object]:
    """Side by side in one process: RotorPy's step against the scalar engine's rotor-mode loop and
    the fast engine's campaign vehicle-step (when given)."""
    rp = rotorpy_step_us()
    if rp is None:
        return {"rotorpy": "not installed: pip install 'aerial-manipulator-ftc[compare]' (rotorpy 3.0)"}
    ours = rotor_closed_loop_step_us(vehicle)
    cpy = rotor_closed_loop_step_us(vehicle, compiled=False)
    out: dict[str, object] = {"rotorpy_step_us": round(rp, 1), "rotor_closed_loop_step_us": round(ours, 2),
                              "rotor_closed_loop_step_us_cpython": round(cpy, 2),
                              "rotorpy_over_scalar": round(rp / ours, 1), "rotorpy_over_cpython": round(rp / cpy, 1)}
    if fast_step_us:
        out["rotorpy_over_fast"] = round(rp / fast_step_us)
    return out


def plant_benchmarks(vehicle: VehicleModel) -> dict[str, float]:
    """CPython plant steps, and the compiled one when numba is installed (``plant_step_compiled_us``)."""
    from companion import jit

    out = {
        "plant_step_us": plant_step_us(vehicle),
        "plant_step_lumped_us": plant_step_us(vehicle, coupling="lumped"),
        "plant_step_no_arm_us": plant_step_us(vehicle, arm=False),
        "plant_step_jsbsim_us": plant_step_us(vehicle, engine="jsbsim", blocks=5),
    }
    if jit.available():
        out["plant_step_compiled_us"] = plant_step_us(vehicle, compiled=True)
    return {k: round(v, 2) for k, v in out.items()}


def control_benchmarks(vehicle: VehicleModel) -> dict[str, object]:
    ctrl = {k: round(controller_step_us(vehicle, k), 2) for k in ("pid", "ntsm", "ftc")}
    loop = closed_loop_step_us(vehicle)
    out: dict[str, object] = {"controller_step_us": ctrl, "closed_loop_step_us": round(loop, 2),
                              "realtime_factor": round(1000.0 / loop, 1)}
    from companion import jit

    if jit.available():  # the same loop with the CPython plant step, as on a machine without numba
        out["closed_loop_step_us_cpython"] = round(closed_loop_step_us(vehicle, compiled=False), 2)
    return out


__all__ = ["Plant", "median_us", "plant_benchmarks", "plant_step_us"]


def lockstep_benchmarks(sim_seconds: float = 6.0, setpoint_hz: float = 250.0,
                        vehicle_path: Path | None = None) -> dict[str, float]:
    """``sitl run --lockstep`` as its own process, with a minimal scripted responder (this process)
    answering every frame at 250 Hz over real UDP on 127.0.0.1, 1 kHz physics, the vehicle taking
    off and hovering with the arm swinging. Real-time factor from the bridge's summary, and the
    bridge's own cost per control period: wall time per frame minus the physics and autopilot
    steps it ran (measured in-process, in the air, on the rates path). ``vehicle_path``: the vehicle
    flown (both the SITL process and the in-process steps; default the shipped one)."""
    import json
    import select
    import subprocess
    import sys
    import tempfile
    import time as _time

    from companion.link.ports import free_udp_ports
    from companion.vehicle import load_vehicle
    from sitl.autopilot.core import AutopilotCore, Setpoint
    from sitl.autopilot.params import ParamStore
    from sitl.mavlink_io import UdpLink, mavlink

    ports = free_udp_ports(4)
    client = UdpLink("bench", ("127.0.0.1", ports[1]), ("127.0.0.1", ports[0]), 1, 191)
    tmp = Path(tempfile.mkdtemp(prefix="am_bench_"))
    summary_path = tmp / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--lockstep", "--duration", str(sim_seconds),
         *(["--vehicle", str(vehicle_path)] if vehicle_path is not None else []),
         "--frame-hz", str(setpoint_hz), "--offboard-port", str(ports[0]), "--offboard-remote-port", str(ports[1]),
         "--gcs-port", str(ports[2]), "--gcs-remote-port", str(ports[3]), "--summary-json", str(summary_path)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sent = {"interval": False, "mode": False, "arm": False}

    def answer(m: object) -> None:
        # fly: stream, OFFBOARD at 0.3 s, arm at 0.4 s, climb, then hover (arm swinging, in the air)
        if m.get_type() == "HEARTBEAT" and not sent["interval"]:  # type: ignore[attr-defined]
            client.mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1e6 / setpoint_hz, 0, 0, 0, 0, 0)
            sent["interval"] = True
        if m.get_type() != "ATTITUDE_QUATERNION":  # type: ignore[attr-defined]
            return
        t = m.time_boot_ms / 1000.0  # type: ignore[attr-defined]
        if t > 0.3 and not sent["mode"]:
            client.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 29, 6, 0, 0, 0, 0, 0)
            sent["mode"] = True
        if t > 0.4 and not sent["arm"]:
            client.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            sent["arm"] = True
        thrust = 0.0 if t < 0.4 else (0.6 if t < 1.5 else 0.49)
        client.mav.set_attitude_target_send(m.time_boot_ms, 1, 1, 128, [1, 0, 0, 0],  # type: ignore[attr-defined]
                                            0.0, 0.0, 0.0, thrust)

    deadline = _time.monotonic() + 60.0 + 2.0 * sim_seconds
    try:
        while proc.poll() is None and _time.monotonic() < deadline:
            select.select([client.sock], [], [], 0.05)
            client.poll(answer)
    finally:
        if proc.poll() is None:
            proc.terminate()
        proc.wait(timeout=10)
        client.close()
    out = json.loads(summary_path.read_text())
    final_z = float(out["final"]["position_m"][2])
    v = load_vehicle(vehicle_path) if vehicle_path is not None else load_vehicle()
    core = AutopilotCore(v, ParamStore())
    core.armed = True
    core.nav_state = core.user_mode = "OFFBOARD"
    from sitl.plant.jsbsim_engine import make_plant

    plant = make_plant("native", v, ground_z_m=None)  # what `sitl run` flies (compiled with numba)
    st = [plant.initial_state(position_m=(0.0, 0.0, 5.0))]

    def steps(n: int) -> None:
        s = st[0]
        for _ in range(n):
            t = s.t_s
            core.offboard_setpoint(Setpoint(t, "rates", 0.49, rates=(0.0, 0.0, 0.0)))
            u = core.step(t, s, 1e-3)
            s = plant.step_rotor(s, u, 1e-3)
        st[0] = s

    phys_us = median_us(steps, 1000, 5)
    frames = out["sim_time_s"] * setpoint_hz
    wall_per_frame_us = float(out["wall_time_s"]) / frames * 1e6
    per_frame_physics = phys_us * 1000.0 / setpoint_hz
    return {"lockstep_realtime_factor": round(float(out["realtime_factor"]), 1),
            "lockstep_frame_us": round(wall_per_frame_us, 1),
            "bridge_overhead_us": round(wall_per_frame_us - per_frame_physics, 1),
            "physics_and_autopilot_step_us": round(phys_us, 2), "lockstep_bench_final_altitude_m": round(final_z, 2)}


def campaign_benchmarks(runs: int = 3, vehicle_path: Path | None = None) -> dict[str, float]:
    """What a campaign costs per vehicle-step (one worker, in process): median over ``runs`` runs of
    ``sitl.campaign.run.run_task`` flying ftc_torque_real_rotors + pid_torque_slow_motors on the torque path and
    ftc_rates_thrust_axis_eso + pid_rates_paper_c1_8 on the rates path, 4 s of a 30 % loss on rotor 1 with
    the arm swinging, the estimator included, on each engine that flies the path (``_scalar``,
    ``_fast``; the unsuffixed figure is the fastest engine's). ``vehicle_path``: the vehicle flown
    (default the shipped one)."""
    import dataclasses
    import time

    from companion import jit
    from companion.vehicle import FIRMWARE_PARAMS
    from sitl.campaign.execute import FAST_PATHS
    from sitl.campaign.run import RunTask, run_task

    fp = FIRMWARE_PARAMS
    cond = {"fault.kind": "loe", "fault.rotor": 1, "fault.effectiveness": 0.7, "fault.onset_s": 1.0}
    out: dict[str, float] = {}
    for path, ctrls in (("torque", ("torque/ftc_real_rotors", "torque/pid_slow_motors")),
                        ("rates", ("rates/ftc_thrust_axis_eso", "rates/pid_paper_c1_8"))):
        base = RunTask(0, cond, str(fp / "scenarios" / "nofault.toml"),
                       str(vehicle_path or fp / "vehicles" / "aerial_manipulator.toml"),
                       tuple(str(fp / "controllers" / f"{c}.toml") for c in ctrls), "rotor", path, 4.0, 1.0,
                       "sampled", 1)
        engines = ["scalar"] + (["fast"] if path in FAST_PATHS and jit.available() else [])
        for engine in engines:
            task = dataclasses.replace(base, engine=engine)
            run_task(task)  # files loaded and cached, kernels compiled or loaded, as in a worker after its first run
            per_step = []
            for _ in range(runs if engine == "scalar" else 5 * runs):
                t0 = time.perf_counter()
                recs = run_task(task)
                per_step.append((time.perf_counter() - t0) / sum(r["steps"] for r in recs))
            us = statistics.median(per_step) * 1e6
            out[f"campaign_vehicle_step_us_{path}_{engine}"] = round(us, 2)
        best = min(out[f"campaign_vehicle_step_us_{path}_{e}"] for e in engines)
        out[f"campaign_vehicle_step_us_{path}"] = best
        out[f"campaign_vehicle_steps_per_s_{path}"] = round(1e6 / best)
    out["campaign_vehicle_steps_per_s"] = out["campaign_vehicle_steps_per_s_torque"]
    out["campaign_vehicle_step_us"] = out["campaign_vehicle_step_us_torque"]  # the name  gives it
    return out
