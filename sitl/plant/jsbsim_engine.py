"""JSBSim as a second rigid-body engine for the plant, and an independent check of ours.

Rotor thrusts (motor lag, thrust curve, faults), the arm's reaction wrench, wind and the paper
inputs are computed in Python by the native :class:`~sitl.plant.plant.Plant` models; JSBSim only
integrates the rigid body. They reach it as ``<external_reactions>`` (package data
``jsbsim_data/aircraft/aerial_manipulator``): a force at each rotor hub, one yaw moment, and a body
force and moment at the CG.

Facts this relies on (checked against JSBSim 1.3, see tests/test_jsbsim.py):

* run-time property values are not unit-converted: forces in lbf, moments in lbf*ft;
* locations are in the structural frame (x aft, y right, z up), directions in the body frame (FRD);
* a force set before ``run()`` number k acts from step k + 1 on: the engine adds one step of
  actuation delay (1 ms at 1 kHz) compared with the native engine;
* the default planet rotates; we load a non-rotating sphere of radius 1e9 m (flat to micrometres
  over a manoeuvre) with GM giving the vehicle's g, and the standard (GM/r^2) gravity model;
* yaw comes back in [0, 2 pi); JSBSim exposes Euler angles, not its quaternion.

The arm acts on a rigid body of the total mass as docs/design/control.md 1.2's lumped wrench (the multibody
``coupled`` model has no external-wrench form), so this engine supports ``coupling = "lumped"``
only. Ground contact is handled here as in the native engine: while the vehicle rests, JSBSim is
not stepped; at take-off it is re-initialized at the resting state.

Not pure: JSBSim keeps its own state. Passing a state other than the one it returned last makes it
re-initialize at that state, so the ``step(state, input, dt)`` contract still holds.
"""

from __future__ import annotations

import math
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from companion.link.frames import euler_internal_to_ned, euler_ned_to_internal
from companion.rotation import euler_to_quat, quat_to_euler, quat_to_matrix
from companion.vehicle import VehicleModel
from sitl.plant.faults import FaultSchedule
from sitl.plant.plant import Plant, PlantState
from sitl.plant.wind import Wind

N_PER_LBF = 4.4482216152605
NM_PER_LBFFT = 1.3558179483314004
M_PER_FT = 0.3048
KG_PER_SLUG = 14.593902937206364
PLANET_RADIUS_M = 1.0e9
AIRCRAFT = "aerial_manipulator"

# JSBSim integrator codes (simulation/integrator/...): 0 none, 1 rectangular Euler,
# 2 trapezoidal, 3 Adams-Bashforth 2, 4 AB3, 5 AB4. Chosen by measurement (sitl crosscheck,
# 10 s manoeuvre at 1 kHz): AB4 for the translational rate and position and for the attitude
# quaternion, but rectangular Euler for the rotational rate: with AB2-AB4 there the body rates
# drift from the native RK4 by ~1e-3 rad/s within a second (0.37 deg of attitude over 10 s; we
# did not find why inside JSBSim), while Euler stays within 1e-5 rad/s. The first
# AB_WARMUP_STEPS steps after a (re)initialization run Euler everywhere so that the AB history is
# filled with real derivatives.
DEFAULT_INTEGRATORS = {"rate/rotational": 1, "rate/translational": 5,
                       "position/rotational": 5, "position/translational": 5}
AB_WARMUP_STEPS = 4


def _data_dir() -> Path:
    return Path(str(resources.files("sitl.plant") / "jsbsim_data"))


def _write_model(vehicle: VehicleModel, mass_kg: float, root: Path) -> None:
    """Copy the shipped aircraft into ``root`` with this vehicle's mass, inertia and hubs."""
    src = _data_dir()
    tree = ET.parse(src / "aircraft" / AIRCRAFT / f"{AIRCRAFT}.xml")
    mb = tree.getroot().find("mass_balance")
    assert mb is not None
    J = vehicle.inertia_kg_m2
    # JSBSim's products of inertia are defined with a minus sign (Ixy = -sum m x y); our matrix
    # holds the tensor entries, so the body-frame (FRD) products are: ixy = -J_frd[0][1], ...
    # with J_frd = T J T (T = diag(1, -1, -1)): J_frd[0][1] = -J[0][1], [0][2] = -J[0][2], [1][2] = J[1][2].
    # JSBSim's own KG*M2 -> SLUG*FT2 factor is 9e-5 off (ixx 0.0368748 instead of 0.0368781 for
    # 0.05 kg*m^2, measured with JSBSim 1.3.3), which alone gave a 0.4 deg drift in the
    # cross-check: write the inertia in SLUG*FT2 with the exact factor.
    to_slugft2 = 1.0 / (KG_PER_SLUG * M_PER_FT * M_PER_FT)
    values = {"ixx": J[0][0], "iyy": J[1][1], "izz": J[2][2], "ixy": J[0][1], "ixz": J[0][2],
              "iyz": -J[1][2]}
    for tag, val in values.items():
        el = mb.find(tag)
        assert el is not None
        el.text = repr(float(val) * to_slugft2)
        el.set("unit", "SLUG*FT2")
    wt = mb.find("emptywt")
    assert wt is not None
    wt.text = repr(float(mass_kg))
    er = tree.getroot().find("external_reactions")
    assert er is not None
    for rotor in vehicle.rotors.rotors:
        force = er.find(f"force[@name='rotor{rotor.number}']")
        assert force is not None
        loc = force.find("location")
        assert loc is not None
        x, y, z = rotor.position_m  # FLU -> structural: x aft, y right, z up
        for axis, val in (("x", -x), ("y", -y), ("z", z)):
            el = loc.find(axis)
            assert el is not None
            el.text = repr(float(val))
    out = root / "aircraft" / AIRCRAFT
    out.mkdir(parents=True, exist_ok=True)
    tree.write(out / f"{AIRCRAFT}.xml")
    planet = ET.parse(src / "planet_flat.xml")
    gm = planet.getroot().find("GM")
    assert gm is not None
    gm.text = repr(vehicle.gravity_m_s2 * PLANET_RADIUS_M**2)
    planet.write(root / "planet_flat.xml")


class JsbsimPlant:
    """Drop-in for :class:`Plant` (same ``initial_state``/``step_rotor``/``step_generalized``)
    whose rigid body is integrated by JSBSim."""

    engine = "jsbsim"

    def __init__(
        self,
        vehicle: VehicleModel,
        faults: FaultSchedule | None = None,
        wind: Wind | None = None,
        ground_z_m: float | None = 0.0,
        coupling: str | None = None,
        arm_enabled: bool | None = None,
        arm_motion_enabled: bool = True,
        integrators: dict[str, int] | None = None,
    ) -> None:
        import jsbsim

        if coupling == "coupled" and (arm_enabled if arm_enabled is not None else vehicle.arm.enabled):
            raise ValueError(
                "the jsbsim engine applies the arm as an external wrench on a rigid body, so it "
                "supports arm coupling 'lumped' only (use --engine native for 'coupled')"
            )
        self.model = Plant(vehicle, faults, wind, ground_z_m, "lumped", arm_enabled, arm_motion_enabled)
        self.vehicle = vehicle
        self.faults = self.model.faults
        self.wind = self.model.wind
        self.ground_z_m = ground_z_m
        self.coupling = "lumped"
        self.mass_kg = self.model.mass_kg
        self._tmp = Path(tempfile.mkdtemp(prefix="am_jsbsim_"))
        _write_model(vehicle, self.mass_kg, self._tmp)
        jsbsim.FGJSBBase().debug_lvl = 0  # no banner on stdout (it would break --json output)
        fdm = jsbsim.FGFDMExec(str(self._tmp), None)
        fdm.set_debug_level(0)
        if not fdm.load_planet(str(self._tmp / "planet_flat.xml"), False):
            raise RuntimeError("JSBSim refused the flat planet definition")
        if not fdm.load_model(AIRCRAFT):
            raise RuntimeError("JSBSim refused the aerial-manipulator aircraft")
        fdm["simulation/gravity-model"] = 0  # standard GM/r^2 on our sphere
        self.integrators = dict(integrators or DEFAULT_INTEGRATORS)
        self._warmup = 0
        self.fdm = fdm
        self._dt = -1.0
        self._synced: PlantState | None = None  # the state JSBSim currently holds
        self._yaw_sign = [r.yaw_sign * vehicle.rotors.yaw_moment_per_thrust_m for r in vehicle.rotors.rotors]

    def close(self) -> None:
        tmp = getattr(self, "_tmp", None)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    def __del__(self) -> None:
        self.close()

    # -- state conversion ---------------------------------------------------------------------

    def _reinit(self, state: PlantState, dt: float) -> None:
        fdm = self.fdm
        if dt != self._dt:
            fdm.set_dt(dt)
            self._dt = dt
        x, y, z = state.position_m
        R = PLANET_RADIUS_M + z
        fdm["ic/lat-gc-rad"] = x / R
        fdm["ic/long-gc-rad"] = -y / R
        fdm["ic/h-sl-ft"] = z / M_PER_FT
        vx, vy, vz = state.velocity_m_s
        fdm["ic/vn-fps"] = vx / M_PER_FT
        fdm["ic/ve-fps"] = -vy / M_PER_FT
        fdm["ic/vd-fps"] = -vz / M_PER_FT
        roll, pitch, yaw = euler_internal_to_ned(*quat_to_euler(state.attitude_q))
        fdm["ic/phi-rad"] = roll
        fdm["ic/theta-rad"] = pitch
        fdm["ic/psi-true-rad"] = yaw % (2.0 * math.pi)
        p, q, r = state.body_rates_rad_s
        fdm["ic/p-rad_sec"] = p
        fdm["ic/q-rad_sec"] = -q
        fdm["ic/r-rad_sec"] = -r
        fdm["simulation/sim-time-sec"] = 0.0
        for name in self.integrators:
            fdm[f"simulation/integrator/{name}"] = 1  # Euler while the AB history fills
        self._warmup = AB_WARMUP_STEPS
        if not fdm.run_ic():
            raise RuntimeError("JSBSim failed to initialize")

    def run(self) -> None:
        """One JSBSim step (switching to the configured integrators after the warm-up)."""
        fdm = self.fdm
        if self._warmup > 0:
            self._warmup -= 1
            if self._warmup == 0:
                for name, code in self.integrators.items():
                    fdm[f"simulation/integrator/{name}"] = code
        fdm.run()

    def _read(self) -> tuple[tuple[float, float, float], tuple[float, float, float],
                             tuple[float, float, float, float], tuple[float, float, float]]:
        fdm = self.fdm
        h = fdm["position/h-sl-meters"]
        R = PLANET_RADIUS_M + h
        lat = fdm["position/lat-gc-rad"]
        pos = (lat * R, -fdm["position/long-gc-rad"] * R * math.cos(lat), h)
        vel = (fdm["velocities/v-north-fps"] * M_PER_FT, -fdm["velocities/v-east-fps"] * M_PER_FT,
               -fdm["velocities/v-down-fps"] * M_PER_FT)
        e = euler_ned_to_internal(fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["attitude/psi-rad"])
        quat = euler_to_quat(*e)
        rates = (fdm["velocities/p-rad_sec"], -fdm["velocities/q-rad_sec"], -fdm["velocities/r-rad_sec"])
        return pos, vel, quat, rates

    def initial_state(self, *args: Any, **kwargs: Any) -> PlantState:
        state = self.model.initial_state(*args, **kwargs)
        self._synced = None
        return state

    # -- inputs ---------------------------------------------------------------------------------

    def set_rotor_thrusts(self, thrust_n: Sequence[float]) -> None:
        """Hub forces [N] and the rotors' yaw reaction, for the next ``run`` (raw access)."""
        fdm = self.fdm
        for i in range(4):
            fdm[f"fcs/rotor{i + 1}-lbs"] = thrust_n[i] / N_PER_LBF
        yaw_flu = sum(self._yaw_sign[i] * thrust_n[i] for i in range(4))
        fdm["fcs/yaw-lbsft"] = -yaw_flu / NM_PER_LBFFT  # FLU +z is FRD -z

    def set_body_wrench(self, force_flu_n: Sequence[float], moment_flu_nm: Sequence[float]) -> None:
        """Extra body force [N] and moment [N*m] at the CG (FLU), for the next ``run``."""
        fdm = self.fdm
        fdm["fcs/fx-lbs"] = force_flu_n[0] / N_PER_LBF
        fdm["fcs/fy-lbs"] = -force_flu_n[1] / N_PER_LBF
        fdm["fcs/fz-lbs"] = -force_flu_n[2] / N_PER_LBF
        fdm["fcs/mx-lbsft"] = moment_flu_nm[0] / NM_PER_LBFFT
        fdm["fcs/my-lbsft"] = -moment_flu_nm[1] / NM_PER_LBFFT
        fdm["fcs/mz-lbsft"] = -moment_flu_nm[2] / NM_PER_LBFFT

    def _disturbance_wrench(self, state: PlantState, t_next: float,
                            dt: float) -> tuple[list[float], list[float]]:
        """Arm (docs/design/control.md 1.2) plus wind, body frame, for the step that starts at ``t_next`` (JSBSim
        applies it one step late). The force goes to the AB4-integrated translational rate, whose
        samples stand for the step start: it is taken at t_next. The moment goes to the
        Euler-integrated rotational rate: taken at the step's midpoint. The attitude is predicted
        there from the body rates (first order), as the arm's gravity moment depends on it."""
        m = self.model
        F = [0.0, 0.0, 0.0]
        M = [0.0, 0.0, 0.0]
        if m.arm.enabled:
            Fa, _ = m.spec_arm_wrench(self._predict(state, t_next))
            _, Ma = m.spec_arm_wrench(self._predict(state, t_next + 0.5 * dt))
            F = list(Fa)
            M = list(Ma)
        if m.wind.active:
            fw = m.wind.force(state.t_s)
            Rm = quat_to_matrix(state.attitude_q)
            for i in range(3):
                F[i] += Rm[0][i] * fw[0] + Rm[1][i] * fw[1] + Rm[2][i] * fw[2]
        return F, M

    @staticmethod
    def _predict(state: PlantState, t: float) -> PlantState:
        qw, qx, qy, qz = state.attitude_q
        wx, wy, wz = state.body_rates_rad_s
        c = 0.5 * (t - state.t_s)
        q = (qw - c * (qx * wx + qy * wy + qz * wz), qx + c * (qw * wx + qy * wz - qz * wy),
             qy + c * (qw * wy - qx * wz + qz * wx), qz + c * (qw * wz + qx * wy - qy * wx))
        n = math.sqrt(sum(v * v for v in q))
        return state._replace(t_s=t, attitude_q=(q[0] / n, q[1] / n, q[2] / n, q[3] / n))

    # -- steps --------------------------------------------------------------------------------

    def step_rotor(self, state: PlantState, motor_signals: Sequence[float], dt: float,
                   joint_torque_nm: Sequence[float] = (0.0, 0.0)) -> PlantState:
        native = self.model.step_rotor(state, motor_signals, dt, joint_torque_nm)
        info = native.step_raw
        assert info is not None
        # mean thrust over the step from the native motor model (Simpson on the exact lag)
        eff, bias, stuck = self.faults.rotor_effects(state.t_s)
        u0 = state.motor_signal
        u1 = native.motor_signal
        um = [0.5 * (a + b) for a, b in zip(u0, u1, strict=True)]
        T0 = self.model._thrusts(u0, eff, bias, stuck)
        Tm = self.model._thrusts(um, eff, bias, stuck)
        T1 = self.model._thrusts(u1, eff, bias, stuck)
        thrust = [(a + 4.0 * b + c) / 6.0 for a, b, c in zip(T0, Tm, T1, strict=True)]
        F, M = self._disturbance_wrench(state, state.t_s + dt, dt)

        def apply() -> None:
            self.set_rotor_thrusts(thrust)
            self.set_body_wrench(F, M)

        return self._run(state, native, dt, apply)

    def step_generalized(self, state: PlantState, u: Sequence[float], dt: float,
                         joint_torque_nm: Sequence[float] = (0.0, 0.0)) -> PlantState:
        native = self.model.step_generalized(state, u, dt, joint_torque_nm)
        raw = native.step_raw
        assert raw is not None
        U = raw[5]  # applied input after the virtual fault
        F, M = self._disturbance_wrench(state, state.t_s + dt, dt)
        F[2] += U[0]
        M = [M[0] + U[1], M[1] + U[2], M[2] + U[3]]

        def apply() -> None:
            self.set_rotor_thrusts((0.0, 0.0, 0.0, 0.0))
            self.set_body_wrench(F, M)

        return self._run(state, native, dt, apply)

    def _run(self, state: PlantState, native: PlantState, dt: float, apply: Any) -> PlantState:
        """Advance JSBSim by dt; ``native`` (the native engine's step from the same state) gives
        the motors, the arm joints, the step info and the ground decision."""
        gz = self.ground_z_m
        if native.landed and (state.landed or (gz is not None and state.position_m[2] <= gz)):
            self._synced = None  # resting: JSBSim is re-initialized at take-off
            return native
        apply()  # before a re-initialization too: the forces present at run_ic() act first
        if self._synced is not state or dt != self._dt:
            self._reinit(state, dt)
        self.run()
        pos, vel, quat, rates = self._read()
        landed = False
        if gz is not None and pos[2] < gz:
            pos = (pos[0], pos[1], gz)
            if vel[2] < 0.0:
                vel, rates, landed = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True
        new = PlantState(state.t_s + dt, pos, vel, quat, rates, native.motor_signal, native.arm_joint,
                         landed, native.step_raw)
        self._synced = None if landed else new
        return new


def make_plant(engine: str, vehicle: VehicleModel, compiled: bool | None = None, **kwargs: Any) -> Plant | JsbsimPlant:
    """Build a plant with the chosen rigid-body engine (``native`` or ``jsbsim``). The native engine's
    rotor step runs compiled (``sitl/plant/compiled.py``, the same laws) when numba is installed and
    not disabled (``AM_NO_JIT=1``); ``compiled`` forces the choice (True without numba raises)."""
    if engine == "native":
        from companion import jit

        if compiled or (compiled is None and jit.available()):
            from sitl.plant.compiled import CompiledPlant

            return CompiledPlant(vehicle, **kwargs)
        return Plant(vehicle, **kwargs)
    if engine == "jsbsim":
        if kwargs.get("coupling") is None:
            kwargs["coupling"] = "lumped"
        return JsbsimPlant(vehicle, **kwargs)
    raise ValueError(f"unknown engine {engine!r}: choose 'native' or 'jsbsim'")
