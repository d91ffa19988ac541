"""The compiled plant (sitl/plant/compiled.py) flies exactly as the CPython plant: same laws, same
float operations, so the same bits; and the CPython path stays whole without numba."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest

from companion import jit
from companion.vehicle import VehicleModel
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
