"""The compiled plant (sitl/plant/compiled.py) flies exactly as the CPython plant: same laws, same
float operations, so the same bits; and the CPython path stays whole without numba."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest

from companion import jit
from companion.control.gains import CONTROLLERS_DIR
from companion.vehicle import FIRMWARE_PARAMS, VehicleModel
from sitl.plant.faults import FaultSchedule, Profile, RotorFault
from sitl.plant.jsbsim_engine import make_plant
from sitl.plant.plant import Plant
from sitl.plant.wind import Wind

needs_numba = pytest.mark.skipif(not jit.available(), reason="numba not installed or AM_NO_JIT set")


def _fly(plant: Plant, steps: int, start_z: float) -> list[tuple[float, ...]]:
    """Open loop from start_z at 1.15 x the hover signal with a wobble on every rotor (the faults
    tip it over within a second); every state."""
    s = plant.initial_state(position_m=(0.0, 0.0, start_z))
    hover = s.motor_signal[0]
    out = []
    for k in range(steps):
        u = [hover * 1.15 + 0.02 * math.sin(0.01 * k + i) for i in range(4)]
        s = plant.step_rotor(s, u, 1e-3)
        out.append((*s.position_m, *s.velocity_m_s, *s.attitude_q, *s.body_rates_rad_s, *s.motor_signal,
                    *s.arm_joint, float(s.landed)))
    return out


@needs_numba
@pytest.mark.parametrize("kw", [{}, {"coupling": "lumped"}, {"arm_enabled": False},
                                {"arm_motion_enabled": False}])
def test_compiled_rotor_step_equals_cpython_to_the_bit_with_faults_wind_and_ground(
        vehicle: VehicleModel, kw: dict) -> None:
    from sitl.plant.compiled import CompiledPlant

    def faults() -> FaultSchedule:
        return FaultSchedule(rotor=(RotorFault(1, effectiveness=0.6, profile=Profile(start_s=0.3)),
                                    RotorFault(3, bias_n=-0.8, profile=Profile("intermittent", 0.2, period_s=0.4,
                                                                               duty=0.5))))

    wind = Wind((0.6, -0.3, 0.0), (0.2, 0.2, 0.0), 1.0, 7)
    a = Plant(vehicle, faults=faults(), wind=wind, ground_z_m=0.0, **kw)
    b = CompiledPlant(vehicle, faults=faults(), wind=wind, ground_z_m=0.0, **kw)
    assert b.compiled
    ra, rb = _fly(a, 2000, 0.0), _fly(b, 2000, 0.0)  # rest, take-off, flight, flip, touchdown, rest
    assert ra == rb
    assert ra[0][-1] == 1.0 and max(r[2] for r in ra) > 0.1 and ra[-1][-1] == 1.0
    # what the step reports (lazily, from the kernel's ingredients) agrees too
    sa = a.initial_state(position_m=(0.0, 0.0, 3.0))
    sb = b.initial_state(position_m=(0.0, 0.0, 3.0))
    for _ in range(400):
        sa = a.step_rotor(sa, [0.6, 0.7, 0.6, 0.5], 1e-3)
        sb = b.step_rotor(sb, [0.6, 0.7, 0.6, 0.5], 1e-3)
    ia, ib = sa.info, sb.info
    assert ia is not None and ib is not None
    for name in ("rotor_thrust_n", "applied_input", "arm_force_world_n", "arm_moment_body_nm",
                 "disturbance_force_world_n", "disturbance_moment_body_nm", "wind_force_world_n"):
        assert tuple(getattr(ia, name)) == pytest.approx(tuple(getattr(ib, name)), abs=1e-12), name
    assert tuple(ia.joint_state) == tuple(ib.joint_state)


@needs_numba
@pytest.mark.parametrize("kw", [{}, {"coupling": "lumped"}, {"arm_enabled": False}])
def test_compiled_generalized_step_equals_cpython_to_the_bit_with_the_paper_fault_and_wind(
        vehicle: VehicleModel, kw: dict) -> None:
    """Paper mode (U1..U4 after spec Eq. 8's virtual-input fault) on CompiledPlant.step_generalized:
    the same states and the same step report as Plant's, through a take-off from the ground."""
    from sitl.plant.compiled import CompiledPlant
    from sitl.plant.faults import VirtualFault

    def faults() -> FaultSchedule:
        return FaultSchedule(virtual=(VirtualFault((0.7, 1.0, 0.8, 1.0), profile=Profile(start_s=0.3)),
                                      VirtualFault(bias=(0.0, 0.0, 0.05, 0.0), profile=Profile(start_s=0.5))))

    wind = Wind((0.6, -0.3, 0.0), (0.2, 0.2, 0.0), 1.0, 7)
    a = Plant(vehicle, faults=faults(), wind=wind, ground_z_m=0.0, **kw)
    b = CompiledPlant(vehicle, faults=faults(), wind=wind, ground_z_m=0.0, **kw)
    sa, sb = a.initial_state(), b.initial_state()
    g = vehicle.total_mass_kg * vehicle.gravity_m_s2
    for k in range(1500):
        u = (1.6 * g, 0.02 * math.sin(0.01 * k), 0.01 * math.cos(0.013 * k), 0.002)
        sa, sb = a.step_generalized(sa, u, 1e-3), b.step_generalized(sb, u, 1e-3)
        assert (sa.t_s, sa.position_m, sa.velocity_m_s, sa.attitude_q, sa.body_rates_rad_s, sa.arm_joint,
                sa.landed) == (sb.t_s, sb.position_m, sb.velocity_m_s, sb.attitude_q, sb.body_rates_rad_s,
                               sb.arm_joint, sb.landed)
    assert sa.position_m[2] > 1.0  # it took off
    ia, ib = sa.info, sb.info
    assert ia is not None and ib is not None
    for name in ("applied_input", "arm_force_world_n", "arm_moment_body_nm", "disturbance_force_world_n"):
        assert tuple(getattr(ia, name)) == pytest.approx(tuple(getattr(ib, name)), abs=1e-12), name
    with pytest.raises(ValueError, match="non-finite generalized input"):
        b.step_generalized(sb, (math.nan, 0.0, 0.0, 0.0), 1e-3)


@needs_numba
def test_compiled_plant_takes_a_foreign_state_and_lands_inelastically(vehicle: VehicleModel) -> None:
    """A state it did not make (another plant's) is packed again; a touchdown stops it, as on CPython."""
    from sitl.plant.compiled import CompiledPlant

    a, b = Plant(vehicle), CompiledPlant(vehicle)
    s = a.initial_state(position_m=(0.0, 0.0, 0.05), velocity_m_s=(0.0, 0.0, -1.0))
    sa, sb = s, s
    for _ in range(200):
        sa, sb = a.step_rotor(sa, [0.1] * 4, 1e-3), b.step_rotor(sa, [0.1] * 4, 1e-3)
        assert sb == (*sa[:8], sb.step_raw)  # from the same (foreign) state: the same new state
    assert sa.landed and sa.position_m[2] == 0.0 and sa.velocity_m_s == (0.0, 0.0, 0.0)


@needs_numba
def test_make_plant_picks_compiled_plant_unless_disabled(vehicle: VehicleModel,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from sitl.plant.compiled import CompiledPlant

    assert isinstance(make_plant("native", vehicle), CompiledPlant)
    assert type(make_plant("native", vehicle, compiled=False)) is Plant
    monkeypatch.setenv(jit.DISABLE_ENV, "1")
    assert type(make_plant("native", vehicle)) is Plant
    with pytest.raises(RuntimeError, match="disabled"):
        make_plant("native", vehicle, compiled=True)


@needs_numba
def test_compiled_plant_runs_the_cpython_step_where_the_kernel_does_not_reach(vehicle: VehicleModel) -> None:
    """Drag makes the body non-planar for the kernels: the same object flies the CPython step."""
    import dataclasses

    from sitl.plant.compiled import CompiledPlant

    v = dataclasses.replace(vehicle, linear_drag_n_per_m_s=(0.1, 0.1, 0.2))
    b = CompiledPlant(v, ground_z_m=None)
    assert not b.compiled
    assert _fly(b, 300, 5.0) == _fly(Plant(v, ground_z_m=None), 300, 5.0)


def test_without_numba_the_cpython_plant_flies_and_the_compiled_one_says_how_to_install() -> None:
    """A fresh interpreter where `import numba` fails: make_plant gives the CPython plant, and asking
    for the compiled one names the extra to install."""
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "from companion.vehicle import load_vehicle\n"
        "from sitl.plant.jsbsim_engine import make_plant\n"
        "p = make_plant('native', load_vehicle())\n"
        "print(type(p).__name__)\n"
        "try:\n"
        "    make_plant('native', load_vehicle(), compiled=True)\n"
        "except RuntimeError as e:\n"
        "    print(e)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != jit.DISABLE_ENV}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env,
                         check=True).stdout.splitlines()
    assert out[0] == "Plant"
    assert "needs numba" in out[1] and "[fast]" in out[1]


@needs_numba
def test_kernel_cache_folder_follows_the_laws_source(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    """An edited law must never run from a stale cached kernel: the cache folder is named by a hash
    of every law's source file."""
    monkeypatch.setenv("AM_JIT_CACHE", str(tmp_path))
    d1 = jit.numba_cache_dir()
    assert d1.parent == tmp_path and d1.name == jit.laws_digest()
    law_file = tmp_path / "extra_law.py"
    law_file.write_text("def f(x):\n    return x\n")
    import importlib.util

    spec = importlib.util.spec_from_file_location("extra_law", law_file)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    jit.law(mod.f)
    try:
        assert jit.laws_digest() != d1.name
        law_file.write_text("def f(x):\n    return 2 * x\n")
        d2 = jit.laws_digest()
        law_file.write_text("def f(x):\n    return x\n")
        assert d2 != jit.laws_digest()
    finally:
        jit._LAWS.remove(mod.f)
    jit.numba_cache_dir()  # back to the real laws' folder


@needs_numba
@pytest.mark.parametrize("kind", ["rates", "torque"])
def test_compiled_core_inner_loop_equals_cpython_to_the_bit(vehicle: VehicleModel, kind: str) -> None:
    """sitl/autopilot/compiled.py: the PX4-like core's rate loop, mixer and output curve compiled from
    the same laws: the same signals, torques, integrator and saturation flags on every step, through
    saturation (a hard roll demand at full thrust) and the landed integrator freeze."""
    from sitl.autopilot.core import AutopilotCore, Setpoint
    from sitl.autopilot.params import ParamStore, vehicle_params

    def core(compiled: bool) -> AutopilotCore:
        ps = ParamStore()
        vehicle_params(ps, vehicle)
        c = AutopilotCore(vehicle, ps, compiled=compiled)
        c.armed = True
        c.nav_state = c.user_mode = "OFFBOARD"
        return c

    a, b = core(False), core(True)
    assert a._inner is None and b._inner is not None
    pa, pb = Plant(vehicle), Plant(vehicle)
    sa = pa.initial_state(position_m=(0.0, 0.0, 0.0))
    sb = pb.initial_state(position_m=(0.0, 0.0, 0.0))
    saturated = False
    for k in range(2500):
        t = k * 1e-3
        thrust = 0.0 if k < 200 else (0.95 if k < 1200 else 0.5)
        if kind == "rates":
            sp = Setpoint(t, "rates", thrust, rates=(3.0 * math.sin(0.004 * k), -1.0 if k > 1500 else 0.5, 0.8))
        else:
            sp = Setpoint(t, "torque", thrust, torque=(0.6 * math.sin(0.003 * k), 0.2, -0.3))
        a.offboard_setpoint(sp)
        b.offboard_setpoint(sp)
        ua, ub = a.step(t, sa, 1e-3), b.step(t, sb, 1e-3)
        assert ua == ub and a.torque == b.torque and a.motor_rel == b.motor_rel, k
        assert a.rate.integral == b.rate.integral and a.rate.sat_pos == b.rate.sat_pos, k
        assert a.rate.sat_neg == b.rate.sat_neg, k
        saturated = saturated or any(a.rate.sat_pos) or any(a.rate.sat_neg)
        sa, sb = pa.step_rotor(sa, ua, 1e-3), pb.step_rotor(sb, ub, 1e-3)
    assert saturated  # the allocator's saturation and the integrator's anti-windup were exercised


@needs_numba
@pytest.mark.parametrize("gains", ["paper/ftc.toml", "paper/ntsm.toml", "torque/ftc_real_rotors.toml",
                                   "rates/ftc_thrust_axis_eso.toml"])
def test_compiled_ftc_step_equals_the_controller_to_the_bit(vehicle: VehicleModel, gains: str) -> None:
    """sitl/fast/controllers.py: the FTC/NTSM laws compiled give the controller's outputs and estimates
    to the bit, flying the paper's Case 1 plant in closed loop (adaptation, ESOs, command filter)."""
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.control.gains import CONTROLLERS_DIR
    from sitl.fast.controllers import CompiledFtc
    from sitl.scenario import load_scenario

    sc = load_scenario(FIRMWARE_PARAMS / "scenarios" / "case1.toml")
    a = make_controller(CONTROLLERS_DIR / gains, vehicle)
    a.set_actuator_model(0.03 if "rotor" in gains or "rates" in gains else 0.0)
    b = CompiledFtc(make_controller(CONTROLLERS_DIR / gains, vehicle))
    b.set_actuator_model(a.actuator_time_constant_s)
    plant = Plant(vehicle, faults=sc.faults("paper"), ground_z_m=None, coupling="lumped")
    s = plant.initial_state(position_m=sc.initial_position_m, velocity_m_s=sc.trajectory(0.0).velocity_m_s)
    for k in range(3000):
        t = k * 1e-3
        m = measure(t, s.position_m, s.velocity_m_s, s.attitude_q, s.body_rates_rad_s)
        ref = sc.trajectory(t)
        oa, ob = a.step(m, ref, 1e-3), b.step(m, ref, 1e-3)
        assert oa == ob, (k, oa, ob)
        a.note_applied(oa.u)
        b.note_applied(ob.u)
        s = plant.step_generalized(s, oa.u, 1e-3)
    assert a.rho_hat == b.rho_hat


@needs_numba
@pytest.mark.parametrize("controller", ["torque/ftc_real_rotors", "paper/ntsm", "torque/ftc_composite_inertia",
                                        "torque/ftc_tuned", "torque/pid_slow_motors", "torque/pid_tuned"])
def test_fast_torque_run_agrees_with_run_one_on_a_sampled_fault_with_wind(controller: str) -> None:
    """sitl/fast/torque_run.py: a whole torque-path run in one kernel, the per-rotor estimator riding
    along, against ``run_one`` with ``EstimatorTap`` on the same sampled conditions (30 % loss on rotor 1
    at 1 s, 2 m/s wind with gusts, arm swinging, 5 s), the estimate handed to the FTC after its alarm on
    both (``estimate_hook``): the target is <= 1e-6 m and <= 1e-6 in every estimate; measured ~1e-16
    (not to the bit: one of the transcendental paths rounds differently compiled), asserted at 1e-9."""
    from companion.control.factory import make_controller
    from companion.control.gains import load_gains
    from companion.estimation.factory import make_estimator
    from sitl.campaign.flight import EstimatorTap
    from sitl.campaign.run import RunTask, estimate_hook, prepare
    from sitl.fast.torque_run import fast_run_one
    from sitl.harness.experiment import Limits, run_one

    fp = FIRMWARE_PARAMS
    cond = {"fault.kind": "loe", "fault.rotor": 1, "fault.effectiveness": 0.7, "fault.onset_s": 1.0,
            "wind.mean_m_s": 2.0, "wind.gust_m_s": 0.5}
    task = RunTask(0, cond, str(fp / "scenarios" / "nofault.toml"), str(fp / "vehicles" / "aerial_manipulator.toml"),
                   (), "rotor", "torque", 5.0, 1.0, "sampled", 1)
    pr = prepare(task)
    lim = Limits(0.5, 60.0, pr.scenario.initial_position_m[2] - 1.0)
    g = load_gains(fp / "controllers" / f"{controller}.toml")
    taps = [EstimatorTap(make_estimator("box_ls_track", pr.ctrl_vehicle), 9.81, 1.0, 1) for _ in range(2)]
    ctrl = make_controller(g, pr.ctrl_vehicle)
    a = run_one(ctrl, pr.plant_vehicle, pr.scenario, "rotor", limits=lim, on_step=estimate_hook(taps[0], ctrl),
                compiled=False)
    b = fast_run_one(make_controller(g, pr.ctrl_vehicle), pr.plant_vehicle, pr.scenario, lim, tap=taps[1])
    assert a.steps == b.steps == 5000 and a.diverged == b.diverged
    assert b.rmse_m == pytest.approx(a.rmse_m, abs=1e-9) and b.mae_m == pytest.approx(a.mae_m, abs=1e-9)
    assert b.max_error_m == pytest.approx(a.max_error_m, abs=1e-9)
    assert b.final_rho_hat == pytest.approx(a.final_rho_hat, abs=1e-9)
    assert b.final_b_hat == pytest.approx(a.final_b_hat, abs=1e-9)
    ea, eb = taps[0].estimator, taps[1].estimator
    assert eb.rho_hat == pytest.approx(ea.rho_hat, abs=1e-9) and ea.alarms[0][0] == 1  # measured: rotor 1 named
    assert [(r, t) for r, t, _ in eb.alarms] == [(r, t) for r, t, _ in ea.alarms]
    assert [v for *_, v in eb.alarms] == pytest.approx([v for *_, v in ea.alarms], abs=1e-9)
    assert taps[1].rho_after_onset == taps[0].rho_after_onset
    if a.final_rho_hat and g.kind != "pid":  # the FTC flew its last steps on the estimator's collective
        assert a.final_rho_hat[0] == ea.collective_effectiveness() < 0.95  # 30 % off one rotor: 0.925


def test_the_rates_kernels_core_step_stops_where_the_commander_would_auto_disarm() -> None:
    """sitl/fast/rates_run.py's core step (run here in CPython, the same law): landed 2.5 s after
    take-off with COM_DISARM_LAND 2 s it answers False (the kernel then hands the flight to the
    scalar engine) before touching the rate loop; flying, it fills the motor outputs."""
    import numpy as np

    from sitl.fast.rates_run import core_offboard_step

    gains, mix = np.zeros((6, 3)), np.zeros((11, 4))
    mix[3, :], mix[5, :] = 1.0, 1.0  # thrust column, upper limits
    s = np.zeros(38)
    s[6] = 1.0
    out = np.full(11, -1.0)
    CS = np.array([0.0] * 6 + [0.5, 1.0, 0.5, 0.0, 2.0, 10.0])  # taken off, landed since 0.5 s
    L = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    G, GP = np.zeros(18), np.array([1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 3.0, 0.0])  # filters off, a run every 3rd sample
    args = (np.array([0.5, 0.08, 0.5, 1.5, 0.35, 0.33]), np.zeros(3), np.zeros(6, dtype=bool), gains, mix, 0.0, s)
    assert not core_offboard_step(CS, G, GP, L, *args, 2.5, 1e-3, 0.6, (0.0, 0.0, 0.0), out)
    assert (out == -1.0).all()
    CS[7], CS[8] = 0.0, math.nan
    L[:] = 0.0
    assert core_offboard_step(CS, G, GP, L, *args, 2.5, 1e-3, 0.6, (0.0, 0.0, 0.0), out)
    assert CS[7] == 1.0 and out[7:] == pytest.approx([0.6] * 4)


@needs_numba
def test_a_rates_flight_the_kernel_leaves_is_flown_on_the_scalar_engine(monkeypatch: pytest.MonkeyPatch) -> None:
    import sitl.fast.rates_run as rr
    from companion.control.gains import load_gains
    from companion.estimation.factory import make_estimator
    from sitl.campaign.flight import EstimatorTap, fly_rates
    from sitl.campaign.run import RunTask, prepare
    from sitl.harness.experiment import Limits

    def leaves(*args: object) -> object:
        def kernel(*a: object) -> None:
            a[-1][10] = rr.FALLBACK  # type: ignore[index]
        return kernel

    monkeypatch.setattr(rr, "kernel_for", leaves)
    fp = FIRMWARE_PARAMS
    task = RunTask(0, {"fault.kind": "loe", "fault.rotor": 2, "fault.effectiveness": 0.7, "fault.onset_s": 1.0},
                   str(fp / "scenarios" / "nofault.toml"), str(fp / "vehicles" / "aerial_manipulator.toml"), (),
                   "rotor", "rates", 4.0, 1.0, "sampled", 1)
    pr = prepare(task)
    lim = Limits(0.5, 60.0, pr.scenario.initial_position_m[2] - 1.0)
    g = load_gains(fp / "controllers" / "rates/ftc_thrust_axis_eso.toml")
    taps = [EstimatorTap(make_estimator("box_ls_track", pr.ctrl_vehicle), 9.81, 1.0, 2) for _ in range(2)]
    a = fly_rates(g, pr.plant_vehicle, pr.ctrl_vehicle, pr.scenario, lim, taps[0])
    b = rr.fast_fly_rates(g, pr.plant_vehicle, pr.ctrl_vehicle, pr.scenario, lim, taps[1])
    assert a == b and taps[0].estimator.alarms == taps[1].estimator.alarms != []


@needs_numba
@pytest.mark.parametrize(("gains", "fault_model"), [("paper/ftc.toml", "paper"),
                                                    ("torque/ftc_real_rotors.toml", "rotor"),
                                                    ("paper/ntsm.toml", "rotor")])
def test_run_one_on_the_compiled_controller_flies_the_cpython_flight_to_the_bit(gains: str, fault_model: str,
                                                                               vehicle: VehicleModel) -> None:
    """``run_one(compiled=True)`` steps the FTC on sitl/fast/controllers.py's kernel: the same result,
    and the controller object ends in the same state (``write_back``); a recorded run refuses it."""
    from companion.control.factory import make_controller
    from sitl.harness.experiment import run_one
    from sitl.scenario import load_scenario

    sc = load_scenario(FIRMWARE_PARAMS / "scenarios" / "case1.toml")
    a_ctrl, b_ctrl = (make_controller(CONTROLLERS_DIR / gains, vehicle) for _ in range(2))
    a = run_one(a_ctrl, vehicle, sc, fault_model, compiled=False)
    b = run_one(b_ctrl, vehicle, sc, fault_model, compiled=True)
    assert a == b and a.steps == round(sc.duration_s / sc.dt_s)
    for name in ("rho_hat", "b_hat", "applied", "produced", "s_position", "s_attitude", "eso_position",
                 "eso_attitude", "ta_z1", "ta_z2", "_dT", "_xi", "_xi_dot", "_started"):
        assert getattr(a_ctrl, name) == getattr(b_ctrl, name), name
    with pytest.raises(ValueError, match="a recorded run reads the controller's own state"):
        run_one(b_ctrl, vehicle, sc, fault_model, compiled=True, record=True)


@needs_numba
def test_the_compiled_controller_takes_integer_inputs_as_floats(vehicle: VehicleModel) -> None:
    from companion.control.common import measure
    from companion.control.factory import make_controller
    from companion.trajectory import Helix
    from sitl.fast.controllers import CompiledFtc

    a, b = (make_controller(CONTROLLERS_DIR / "paper/ftc.toml", vehicle) for _ in range(2))
    cb = CompiledFtc(b)
    ref = Helix()(0.0)
    oa = a.step(measure(0.0, (0.5, 0.0, 1.0), (0.0, 0.5, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ref, 1e-3)
    ob = cb.step(measure(0, (0.5, 0, 1), (0, 0.5, 0), (1, 0, 0, 0), (0, 0, 0)), ref, 1e-3)  # ints: typed again
    assert oa == ob


@needs_numba
def test_fast_torque_run_agrees_with_run_one_with_px4s_desaturation_order() -> None:
    """The px4mix vehicle (allocation desaturating roll/pitch first) on both engines: a violent arm
    (1 rad at 1.3 Hz, campaign run 16 of rotor_faults, which the collective-first allocation loses)."""
    from companion.control.factory import make_controller
    from companion.control.gains import load_gains
    from sitl.campaign.run import RunTask, prepare
    from sitl.fast.torque_run import fast_run_one
    from sitl.harness.experiment import Limits, run_one

    fp = FIRMWARE_PARAMS
    cond = {"fault.kind": "none", "arm.amplitude_rad": 1.01, "arm.frequency_hz": 1.3, "arm.phase_rad": 3.16}
    task = RunTask(0, cond, str(fp / "scenarios" / "nofault.toml"),
                   str(fp / "vehicles" / "aerial_manipulator_px4mix.toml"), (), "rotor", "torque", 4.0, 1.0,
                   "sampled", 1)
    pr = prepare(task)
    lim = Limits(0.5, 60.0, pr.scenario.initial_position_m[2] - 1.0)
    g = load_gains(fp / "controllers" / "torque/ftc_composite_inertia.toml")
    a = run_one(make_controller(g, pr.ctrl_vehicle), pr.plant_vehicle, pr.scenario, "rotor", limits=lim,
                compiled=False)
    b = fast_run_one(make_controller(g, pr.ctrl_vehicle), pr.plant_vehicle, pr.scenario, lim)
    assert a.steps == b.steps and a.diverged == b.diverged
    assert b.rmse_m == pytest.approx(a.rmse_m, abs=1e-9) and b.max_error_m == pytest.approx(a.max_error_m, abs=1e-9)
