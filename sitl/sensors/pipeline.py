"""The sensors and the state estimator of one in-process run, stepped with the plant: what a companion
would read (the estimate) and what the autopilot's rate loop would read (the IMU's gyro), instead of
the plant's own state (docs/design/sensing.md). The in-process rates path uses it
(``sitl.campaign.flight.fly_rates``); the fast engine, the torque path and the MAVLink transport do not
yet."""

from __future__ import annotations

import math
from typing import Any

from companion.rotation import quat_to_euler, world_to_body
from companion.vehicle import VehicleModel
from sitl.sensors.aiding import AidingSensor
from sitl.sensors.estimator import StateEstimator, attitude_error_deg
from sitl.sensors.imu import DeltaIntegrator, ImuModel, ImuSpec
from sitl.sensors.noise import stream
from sitl.sensors.profiles import SensingProfile

BLADE_PASS_AT_HOVER_HZ = 150.0  # [J] a 2-blade propeller near 4500 rpm at hover, without max_rpm in the vehicle file


class SensingPipeline:
    """One run's IMU, aiding sensors and estimator; ``run_seed`` seeds every sensor's stream, so every
    controller flown on the run sees the same noise."""

    def __init__(self, profile: SensingProfile, vehicle: VehicleModel, run_seed: int, state0: Any, dt: float) -> None:
        self.profile = profile
        self.g = vehicle.gravity_m_s2
        spec = profile.imu or ImuSpec()
        self.imu = ImuModel(spec, stream(run_seed, "imu"), len(vehicle.rotors.rotors))
        self.integ = DeltaIntegrator(spec.integration_hz, dt)
        self.sensors = {k: AidingSensor(s, stream(run_seed, k)) for k, s in profile.aiding.items()}
        self.est = StateEstimator(spec, profile.aiding, self.g, state0.position_m, state0.velocity_m_s,
                                  state0.attitude_q)
        rs = vehicle.rotors
        self.hover_signal = rs.signal_from_thrust(vehicle.total_mass_kg * self.g / len(rs.rotors))
        self.gyro = state0.body_rates_rad_s
        self._sq = [0.0, 0.0, 0.0]  # sums of squared errors: position, velocity, attitude
        self._n = 0

    def step(self, prev: Any, new: Any, dt: float) -> tuple[float, float, float]:
        """One physics step from ``prev`` to ``new``; returns the IMU's gyro [rad/s, body FLU] at ``new``."""
        v0, v1 = prev.velocity_m_s, new.velocity_m_s
        f_world = ((v1[0] - v0[0]) / dt, (v1[1] - v0[1]) / dt, (v1[2] - v0[2]) / dt + self.g)
        ratio = [max(0.0, s) / self.hover_signal for s in new.motor_signal]
        blade_pass = [BLADE_PASS_AT_HOVER_HZ * r for r in ratio]
        acc, gyr = self.imu.sample(new.t_s, world_to_body(new.attitude_q, f_world), new.body_rates_rad_s, ratio,
                                   blade_pass, dt)
        self.gyro = gyr
        b = self.integ.add(new.t_s, acc, gyr)
        if b is not None:
            self.est.predict(b[0], self.integ.steps * dt, b[1], b[2])
            self._note_error(new)
        for kind, s in self.sensors.items():
            for ts, val in s.step(new.t_s, _truth(kind, new)):
                self.est.fuse(kind, ts, val)
        return gyr

    def measured(self) -> tuple[Any, Any, Any, Any]:
        """(position, velocity, attitude quaternion, body rates): what the companion reads."""
        e = self.est
        return e.position, e.velocity, e.q, e.rates

    def _note_error(self, s: Any) -> None:
        e = self.est
        self._sq[0] += sum((e.position[i] - s.position_m[i]) ** 2 for i in range(3))
        self._sq[1] += sum((e.velocity[i] - s.velocity_m_s[i]) ** 2 for i in range(3))
        self._sq[2] += attitude_error_deg(e.q, s.attitude_q) ** 2
        self._n += 1

    def error_rms(self) -> dict[str, float]:
        """The estimate's RMS error over the run: position [m] and velocity [m/s] (3-D norms), attitude [deg]."""
        n = max(1, self._n)
        sq = self._sq
        return {"position_m": round(math.sqrt(sq[0] / n), 6), "velocity_m_s": round(math.sqrt(sq[1] / n), 6),
                "attitude_deg": round(math.sqrt(sq[2] / n), 4)}


def _truth(kind: str, s: Any) -> Any:
    """What an aiding sensor of ``kind`` measures of the plant state ``s``."""
    if kind == "position":
        return s.position_m
    if kind == "velocity":
        return s.velocity_m_s
    if kind == "heading":
        return (quat_to_euler(s.attitude_q)[2],)
    return (s.position_m[2],)  # baro
