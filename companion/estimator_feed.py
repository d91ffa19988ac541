"""The per-rotor fault estimator's inputs over MAVLink (docs/design/control.md 2.7): each
HIGHRES_IMU sample paired with the motor outputs of the same instant (PX4's ACTUATOR_OUTPUT_STATUS or
ArduPilot's SERVO_OUTPUT_RAW, read through companion/link/motor_outputs.py, or ESC_STATUS rpm where
the vehicle has ``max_rpm``), and
its outputs published: NAMED_VALUE_FLOAT RHO1..RHO4 at 10 Hz, a STATUSTEXT naming a suspected rotor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from companion.link import frames
from companion.link.motor_outputs import MotorOutputReader

MAV_SEVERITY_WARNING = 4
RHO_PUBLISH_S = 0.1


class EstimatorFeed:
    """Pairs IMU samples with motor outputs and runs the estimator on each pair."""

    def __init__(self, estimator: Any, outputs: MotorOutputReader, log: Callable[[float | None, str], None]) -> None:
        self.estimator, self.outputs, self.log = estimator, outputs, log
        self.motor_signals: list[float] | None = None
        self.motor_signals_us: int | None = None  # ACTUATOR_OUTPUT_STATUS time_usec
        self._pending_imu: Any = None  # a HIGHRES_IMU waiting for the motor outputs of its instant
        self._next_rho_pub = 0.0

    def on_outputs(self, link: Any, raw: Any, time_usec: int) -> None:
        """The raw outputs of ACTUATOR_OUTPUT_STATUS (PX4) or SERVO_OUTPUT_RAW (ArduPilot), newer than
        the last: the motor signals of their instant."""
        u, note = self.outputs.signals(raw)
        if note is not None:
            self.log(None, note)
        if u is None:
            return
        self.motor_signals = u
        self.motor_signals_us = time_usec
        if self._pending_imu is not None and time_usec >= self._pending_imu.time_usec:
            self._estimate(link, self._pending_imu)
            self._pending_imu = None

    def on_imu(self, link: Any, m: Any) -> None:
        """A HIGHRES_IMU (newer than the last): it waits for the outputs stamped at or after it (or for
        the next IMU sample, then it takes the latest outputs). Taking the outputs received before the
        IMU sample paired this frame's IMU with the last frame's commands on the bundled SITL (it sends
        ACTUATOR_OUTPUT_STATUS after HIGHRES_IMU)."""
        if self._pending_imu is not None:
            self._estimate(link, self._pending_imu)
            self._pending_imu = None
        if self.motor_signals_us is not None and self.motor_signals_us >= m.time_usec:
            self._estimate(link, m)
        else:
            self._pending_imu = m

    def _estimate(self, link: Any, m: Any) -> None:
        if self.motor_signals is None:
            return
        t = m.time_usec * 1e-6
        f = frames.frd_to_flu((m.xacc, m.yacc, m.zacc))
        w = frames.frd_to_flu((m.xgyro, m.ygyro, m.zgyro))
        speeds = self.outputs.measured(m.time_usec)  # ESC rpm of this instant: the rotors as they are
        signals = self.motor_signals if speeds is None else speeds
        for rotor, ta, rho in self.estimator.update(t, signals, f, w, measured=speeds is not None):
            text = f"rotor {rotor} effectiveness {rho:.2f}: fault suspected"
            link.statustext(MAV_SEVERITY_WARNING, text)
            self.log(ta, text)
        if t >= self._next_rho_pub:
            for i, rho in enumerate(self.estimator.rho_hat):
                link.named_value(t, f"RHO{i + 1}", rho)
            self._next_rho_pub = t + RHO_PUBLISH_S
