"""One flight of a campaign run, the pieces the scalar and the fast engine share: the estimator feed
(``EstimatorTap``: what the companion reads, at 250 Hz) and the rates path in process (``fly_rates``:
the companion's rates cascade over the PX4-like core and the plant, no sockets), with the parameters
``sitl run`` starts with (``px4_params``). ``sitl.campaign.run`` picks the engine; the fast engine
(``sitl.fast.rates_run``) falls back to ``fly_rates`` for a flight its kernel does not cover."""

from __future__ import annotations

import dataclasses
from typing import Any

from companion.control.autopilot_target import rates_cancelling_target_hold
from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.gains import Gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.control_step import take_collective_estimate
from companion.estimation.rotor_fault import RotorEstimatorBase
from companion.link.motor_outputs import rpm_from_signal, signals_from_rpm
from companion.rotation import world_to_body
from companion.vehicle import FIRMWARE_PARAMS, RotorSet, VehicleModel
from sitl.harness.experiment import Limits, RunResult, Tracking
from sitl.scenario import Scenario, start_state

TELEMETRY_HZ = 250.0
RHO_AFTER_ONSET_S = 3.0


class EstimatorTap:
    """Feeds the per-rotor estimator what the companion would read, every 4th 1 ms step (250 Hz), and
    notes the faulted rotor's estimate ``RHO_AFTER_ONSET_S`` after the onset. With ``esc`` (the
    companion's rotors, when both vehicle files give ``max_rpm``) it gets the rotors' lagged state
    through ESC_STATUS's whole rpm, as the companion does over MAVLink."""

    def __init__(self, estimator: RotorEstimatorBase, gravity_m_s2: float, onset_s: float | None,
                 rotor: int | None, esc: RotorSet | None = None) -> None:
        self.estimator = estimator
        self.esc = esc
        self.g = gravity_m_s2
        self.t_rho = None if onset_s is None or rotor is None else onset_s + RHO_AFTER_ONSET_S
        self.rotor = rotor
        self.rho_after_onset: float | None = None

    def on_step(self, k: int, state: Any, new: Any, signals: list[float] | None) -> None:
        if signals is None:
            return
        if k == 0:
            self.start(state)
        if k % 4 == 3:
            self.feed(state, new, signals)

    def start(self, state: Any) -> None:
        """The first sample at t = 0: it sets the estimator's clock and motor model (the MAVLink
        transport's companion gets it in the frame of the release, with the trim outputs)."""
        self.estimator.update(state.t_s, list(state.motor_signal), (0.0, 0.0, self.g), state.body_rates_rad_s)

    def feed(self, state: Any, new: Any, signals: list[float]) -> None:
        dt = new.t_s - state.t_s
        v0, v1 = state.velocity_m_s, new.velocity_m_s
        f = ((v1[0] - v0[0]) / dt, (v1[1] - v0[1]) / dt, (v1[2] - v0[2]) / dt + self.g)
        fb = world_to_body(new.attitude_q, f)  # as the bridge's HIGHRES_IMU
        t = new.t_s
        rs = self.esc
        if rs is not None and rs.max_rpm is not None:
            rpm = [round(rpm_from_signal(u, rs, rs.max_rpm)) for u in new.motor_signal]
            speeds = signals_from_rpm(rpm, rs, rs.max_rpm)
            assert speeds is not None
            self.estimator.update(t, speeds, fb, new.body_rates_rad_s, measured=True)
        else:
            self.estimator.update(t, list(signals), fb, new.body_rates_rad_s)
        if self.t_rho is not None and self.rho_after_onset is None and t >= self.t_rho - 1e-9:
            assert self.rotor is not None
            self.rho_after_onset = round(self.estimator.rho_hat[self.rotor - 1], 4)


def fly_rates(g: Gains, plant_vehicle: VehicleModel, ctrl_vehicle: VehicleModel, scen: Scenario,
              limits: Limits, est: EstimatorTap | None, autopilot: str = "px4",
              autopilot_version: str | None = None, sensing: Any = None, sensing_seed: int = 0,
              sensing_out: dict[str, Any] | None = None) -> RunResult:
    """The rates cascade at 250 Hz over the PX4-like core in OFFBOARD (or, ``autopilot`` "ardupilot",
    the ArduCopter-like core in GUIDED_NOGPS with ``companion_guided.parm``) and the plant at 1 kHz
    (no sockets); ``autopilot_version`` as ``sitl run --px4-version`` / ``--ardupilot-version``. With a
    ``sensing`` profile (``sitl.sensors.profiles``) that is not ideal, the companion reads the state
    estimator's output and the autopilot the IMU's gyro (``sitl.sensors.pipeline``; its streams seeded
    by ``sensing_seed``), and ``sensing_out`` receives the estimate's RMS errors."""
    from sitl.autopilot.core import Setpoint
    from sitl.plant.jsbsim_engine import make_plant

    veh = scen.vehicle_for(plant_vehicle)
    plant = make_plant("native", veh, faults=scen.faults("rotor"), wind=scen.wind, ground_z_m=None,
                       coupling=veh.arm.coupling)
    core, rm = offboard_core(veh, autopilot, autopilot_version)
    stage = rates_stage_for(g, ctrl_vehicle)
    if autopilot == "ardupilot":  # ATC_RATE_*_MAX caps the companion's own limits (0: none)
        rm = tuple(min(a, b) for a, b in zip(stage.rate_max_rad_s, rm, strict=True))
    stage = dataclasses.replace(stage, rate_max_rad_s=(rm[0], rm[1], rm[2]))  # as the service reads them
    cascade = RatesCascade(make_controller(g, ctrl_vehicle), ctrl_vehicle, stage)
    use_estimate = g.kind != "pid" and est is not None
    state = start_state(plant, veh, scen, "rotor")
    core.motor_signal = list(state.motor_signal)
    angle_p = (0.0, 0.0, 0.0)
    if autopilot == "ardupilot":  # the attitude target where the vehicle is, the timeout from now
        core.att.reset(state.attitude_q)
        core.offboard_t = 0.0
        angle_p = core.att.angle_p  # what the companion reads as ATC_ANG_*_P
    dt = scen.dt_s
    per_frame = max(1, round(1.0 / (TELEMETRY_HZ * dt)))
    frame_dt = per_frame * dt
    track = Tracking(scen.metrics_from_s, limits)
    traj = scen.trajectory
    n = round(scen.duration_s / dt)
    if est is not None:
        est.start(state)
    sensed = None
    if sensing is not None and not sensing.ideal:
        from sitl.sensors.pipeline import SensingPipeline

        sensed = SensingPipeline(sensing, veh, sensing_seed, state, dt)
    k = 0
    while k < n and track.diverged_at is None:
        t = k * dt
        if sensed is None:
            meas = measure(t, state.position_m, state.velocity_m_s, state.attitude_q, state.body_rates_rad_s)
        else:
            meas = measure(t, *sensed.measured())
        if use_estimate and est is not None:
            take_collective_estimate(cascade.ctrl, est.estimator)
        out = cascade.step(meas, traj(t), frame_dt)
        if out is None:
            track.stop(t, "non-finite")
            break
        thrust, rates = out.thrust_norm, out.body_rates_rad_s
        if autopilot == "ardupilot":  # as ControlStep.closed_loop sends them to ArduPilot
            thrust *= max(0.0, meas.body_z[2])
            rates = rates_cancelling_target_hold(rates, state.attitude_q, core.att.q_target, angle_p)
        core.offboard_setpoint(Setpoint(t, "rates", thrust, rates=rates))
        prev = state
        for _ in range(per_frame):
            tk = k * dt
            u = core.step(tk, state if sensed is None else state._replace(body_rates_rad_s=sensed.gyro), dt)
            prev, state = state, plant.step_rotor(state, u, dt)
            if sensed is not None:
                sensed.step(prev, state, dt)
            ref = traj(tk)
            e = track.add(tk, prev.position_m, ref.position_m, prev.attitude_q, ref.yaw_rad)
            k += 1
            if track.check(tk + dt, state.position_m, state.attitude_q, e) or k >= n:
                break
        if est is not None and track.diverged_at is None:
            est.feed(prev, state, core.motor_signal)
    if sensed is not None and sensing_out is not None:
        sensing_out.update(sensed.error_rms())
    adaptive = bool(getattr(cascade.ctrl, "adaptive", False))
    return RunResult(g.name, scen.name, "rotor", track.rmse(), track.mx, track.diverged_at is not None,
                     track.diverged_at, k, list(cascade.rho_hat) if adaptive else [],
                     list(cascade.b_hat) if adaptive else [], None, track.reason, track.max_norm,
                     *track.heading_deg())


def offboard_core(veh: VehicleModel, autopilot: str, version: str | None) -> tuple[Any, tuple[float, ...]]:
    """A core armed in the air in its companion mode (PX4 OFFBOARD, ArduCopter GUIDED_NOGPS) with the
    parameters ``sitl run`` starts with, and the rate limits the companion reads from it [rad/s]."""
    import math

    from sitl.autopilot.core import AutopilotCore
    from sitl.bridge.personality import personality_for

    if autopilot == "px4":
        core = AutopilotCore(veh, px4_params(veh, version or "1.16"))
        core.armed = True
        core.nav_state = core.user_mode = "OFFBOARD"
        return core, core.rate_max
    if autopilot != "ardupilot":
        raise ValueError(f"autopilot must be 'px4' or 'ardupilot', got {autopilot!r}")
    pers = personality_for("ardupilot", version or "4.6")
    files = [FIRMWARE_PARAMS / "ardupilot" / "companion_guided.parm", FIRMWARE_PARAMS / "ardupilot" / "sitl_no_rc.parm"]
    params = pers.make_params(veh, files)
    params.drain_changes()
    core = pers.make_core(veh, params)
    core.armed = True
    core.land.landed = core.land.maybe_landed = False
    core.nav_state = core.user_mode = "GUIDED_NOGPS"
    core.motors.spool = 1.0
    # ATC_RATE_*_MAX 0 is no limit: the companion keeps its own (autopilot_setup.py)
    rm = tuple(math.radians(params.get(n)) if params.get(n) > 0 else math.inf
               for n in ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"))
    return core, rm


def px4_params(vehicle: VehicleModel, version: str = "1.16") -> Any:
    """The parameters ``sitl run`` starts with (vehicle-derived THR_MDL_FAC and MPC_THR_HOVER, then the
    companion's .params file), so the in-process core is the one the MAVLink transport flies."""
    from sitl.autopilot.params import ParamStore, load_qgc_params, px4_definitions, vehicle_params

    ps = ParamStore(px4_definitions(version))
    vehicle_params(ps, vehicle)
    load_qgc_params(ps, FIRMWARE_PARAMS / "px4" / "companion_offboard.params")
    ps.drain_changes()
    return ps
