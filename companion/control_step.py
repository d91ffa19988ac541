"""The control step of ``companion run``: one setpoint from one measurement, on
the output path flown, and sent. The rates path (docs/design/control.md 2.6: position FTC + rates stage,
SET_ATTITUDE_TARGET type_mask 128) or the torque path (the full paper scheme, 2.1-2.5: U1 and body
torques, normalized through PX4's mix, SET_ACTUATOR_CONTROL_TARGET). The per-rotor estimate enters
as the FTC's thrust-channel rho_hat1 once the estimator has confirmed a fault.
"""

from __future__ import annotations

import math
from typing import Any

from companion.control.allocation import normalized_torque_scale_nm
from companion.control.autopilot_target import rates_cancelling_target_hold
from companion.control.common import measure
from companion.control.factory import make_controller
from companion.control.gains import Gains
from companion.control.rates import RatesCascade, rates_stage_for
from companion.trajectory import Reference
from companion.vehicle import VehicleModel

TARGET_MAX_AGE_S = 0.05  # an ATTITUDE_TARGET older than this (autopilot time) is not steered on


def take_collective_estimate(ctrl: Any, estimator: Any) -> None:
    """Once ``estimator`` has raised an alarm, its collective effectiveness is the FTC's (or NTSM's)
    thrust-channel rho_hat1: the rule of ``ControlStep.closed_loop``, which the in-process campaigns
    (``sitl/campaign/run.py``) and the fast kernels (``sitl/fast/torque_run.py``) follow too."""
    if estimator.alarms:
        ctrl.rho_hat[0] = estimator.collective_effectiveness()


class ControlStep:
    """The controllers of one run and how their output goes out."""

    def __init__(self, gains: Gains, vehicle: VehicleModel, output: str, estimator: Any) -> None:
        self.vehicle, self.estimator = vehicle, estimator
        self.cascade = RatesCascade(make_controller(gains, vehicle), vehicle, rates_stage_for(gains, vehicle))
        self.torque_ctrl = make_controller(gains, vehicle) if output == "torque" else None
        self._actuator_model()
        self.torque_scale = normalized_torque_scale_nm(vehicle)
        self.max_total_thrust_n = len(vehicle.rotors.rotors) * vehicle.rotors.max_thrust_n
        # the per-rotor estimate scales the FTC's collective thrust (PID: the baseline, without it)
        self.use_estimate = gains.kind != "pid"
        # ArduPilot: its attitude target (ATTITUDE_TARGET: autopilot time [s], quaternion) and ATC_ANG_*_P
        self.autopilot_target: tuple[float, tuple[float, float, float, float]] | None = None
        self.autopilot_angle_p: tuple[float, float, float] = (4.5, 4.5, 4.5)

    def note_autopilot_target(self, t_s: float, q: tuple[float, float, float, float]) -> None:
        """The autopilot's attitude target at autopilot time ``t_s`` (internal frames)."""
        self.autopilot_target = (t_s, q)

    def ardupilot_rates(self, t_s: float, rates: tuple[float, float, float], q_measured: tuple[float, ...]
                        ) -> tuple[float, float, float]:
        """The rates to send ArduCopter so that its target hold cancels (``autopilot_target.py``); as they
        are without a target from the last 50 ms of autopilot time."""
        tgt = self.autopilot_target
        if tgt is None or abs(t_s - tgt[0]) > TARGET_MAX_AGE_S:
            return rates
        return rates_cancelling_target_hold(rates, q_measured, tgt[1], self.autopilot_angle_p)

    def _actuator_model(self) -> None:
        if self.torque_ctrl is not None and hasattr(self.torque_ctrl, "set_actuator_model"):
            self.torque_ctrl.set_actuator_model(self.vehicle.rotors.motor_time_constant_s)

    def reset(self) -> None:
        """Integrators, observers and adaptive estimates start again (someone else flew until now)."""
        self.cascade.reset()
        if self.torque_ctrl is not None:
            self.torque_ctrl.reset()
            self._actuator_model()

    def closed_loop(self, link: Any, t: float, st: Any, ref: Reference, dt: float) -> bool:
        """One setpoint from the controller on ``ref``; False when none could be computed (then
        nothing is sent: a NaN never reaches the autopilot)."""
        meas = measure(t, st.position_m, st.velocity_m_s, st.attitude_q, st.body_rates_rad_s)
        if self.use_estimate and self.estimator.alarms:
            # once the estimator has confirmed a fault, its collective effectiveness is the FTC's
            # thrust-channel rho_hat1 (on both output paths; on the torque path it took rotor 4's z from
            # 61.9 to 46.2 mm, rotor 3's from 31.8 to 35.8, docs/research-log.md): the control law and its ESO's model
            # both use it, so the ESO only carries the rest. Before that the ESO alone carries the
            # fault: right after an onset the estimate is still settling, and feeding it in then cost
            # 2-3x on z (dividing the thrust by it on top of the ESO compensated twice). Only rotors
            # with an alarm contribute their estimate; the others count as healthy (their estimates
            # scatter 0.85-1 and biased the mean low).
            take_collective_estimate(self.cascade.ctrl if self.torque_ctrl is None else self.torque_ctrl,
                                     self.estimator)
        if self.torque_ctrl is not None:
            return self._send_torque(link, t, meas, ref, dt)
        out = self.cascade.step(meas, ref, dt)
        if out is None:
            return False
        thrust, rates = out.thrust_norm, out.body_rates_rad_s
        if link.profile == "ardupilot":
            # ArduPilot boosts the throttle by 1 / (cos(roll) cos(pitch)) (angle boost), and holds the
            # integral of the rates sent
            thrust *= max(0.0, meas.body_z[2])
            rates = self.ardupilot_rates(st.t_s, rates, st.attitude_q)
        link.send_rates(t, rates, thrust)
        return True

    def _send_torque(self, link: Any, t: float, meas: Any, ref: Reference, dt: float) -> bool:
        """The full paper scheme: U1 [N] and body torques [N*m], normalized through PX4's mix."""
        ctrl = self.torque_ctrl
        assert ctrl is not None
        vals = (*meas.position_m, *meas.velocity_m_s, *meas.euler_rad, *meas.euler_rates_rad_s)
        if not all(math.isfinite(v) for v in vals):
            return False
        out = ctrl.step(meas, ref, dt)
        if not all(math.isfinite(x) for x in out.u):
            return False
        sc = self.torque_scale
        # no per-rotor re-mix from the estimate: tried (the wanted rotor thrusts divided by each
        # flagged rotor's estimate), it fed back into the estimator's own inputs and crashed the
        # rotor-4 flight; the collective estimate goes into rho_hat1 instead (above)
        tn = tuple(max(-1.0, min(1.0, out.torque_nm[i] / sc[i])) for i in range(3))
        thrust = max(0.0, min(1.0, out.thrust_n / self.max_total_thrust_n))
        ctrl.note_applied((thrust * self.max_total_thrust_n, tn[0] * sc[0], tn[1] * sc[1], tn[2] * sc[2]))
        link.send_torque(t, (tn[0], tn[1], tn[2]), thrust)
        return True
