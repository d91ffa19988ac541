"""The IMU at the physics rate and the integration HIGHRES_IMU carries (docs/design/sensing.md sections 1-3).

Each physics step the accelerometer reads the true specific force and the gyro the true body rates
(body FLU), plus white noise by density, a turn-on bias drawn once per run, a Gauss-Markov bias drift,
and vibration from each rotor at its blade-pass frequency with an amplitude growing as the square of
the rotor's speed over hover; then clipping and quantisation. :class:`DeltaIntegrator` averages the
samples into IMU_INTEG_RATE bins (200 Hz), what PX4's HIGHRES_IMU and its estimator read.
Vibration's shape is a judgement (docs/design/sensing.md section 3, item 2): per axis, per rotor, one
sinusoid of random phase, scaled so that the sum over the rotors has the profile's RMS at hover. Pure
apart from the random stream passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.sensors.noise import gauss_markov_phi, gauss_markov_step, quantise, white_std

V3 = tuple[float, float, float]


@dataclass(frozen=True)
class ImuSpec:
    """One IMU's error budget (a sensing profile's ``[imu]``)."""

    accel_density: float = 0.0  # white noise [m/s^2/sqrt(Hz)]
    gyro_density: float = 0.0  # [rad/s/sqrt(Hz)]
    accel_turn_on_bias: float = 0.0  # standard deviation of the bias drawn at power-up [m/s^2]
    gyro_turn_on_bias: float = 0.0  # [rad/s]
    accel_bias_sigma: float = 0.0  # Gauss-Markov drift, stationary standard deviation [m/s^2]
    accel_bias_tau_s: float = 0.0
    gyro_bias_sigma: float = 0.0  # [rad/s]
    gyro_bias_tau_s: float = 0.0
    accel_lsb: float = 0.0  # quantisation step [m/s^2] (0: none)
    accel_full_scale: float = 0.0  # clipping [m/s^2] (0: none)
    gyro_lsb: float = 0.0  # [rad/s]
    gyro_full_scale: float = 0.0  # [rad/s]
    vibration_accel_rms: V3 = (0.0, 0.0, 0.0)  # at hover, body x/y/z [m/s^2]
    vibration_gyro_rms: V3 = (0.0, 0.0, 0.0)  # [rad/s]
    integration_hz: float = 200.0  # IMU_INTEG_RATE


class ImuModel:
    """One IMU of one run. ``rng``: the sensor's own stream (``noise.stream(run_seed, "imu")``)."""

    def __init__(self, spec: ImuSpec, rng: np.random.Generator, n_rotors: int = 4) -> None:
        self.spec, self.rng, self.n = spec, rng, n_rotors
        s = spec
        self.accel_bias0 = tuple(float(x) for x in rng.normal(0.0, 1.0, 3) * s.accel_turn_on_bias)
        self.gyro_bias0 = tuple(float(x) for x in rng.normal(0.0, 1.0, 3) * s.gyro_turn_on_bias)
        self.accel_drift = [float(x) for x in rng.normal(0.0, 1.0, 3) * s.accel_bias_sigma]  # stationary start
        self.gyro_drift = [float(x) for x in rng.normal(0.0, 1.0, 3) * s.gyro_bias_sigma]
        # vibration: a phase per sensor axis (accel x/y/z, gyro x/y/z) and rotor
        self.phase = rng.uniform(0.0, 2.0 * math.pi, (6, n_rotors))

    def sample(self, t: float, specific_force: V3, body_rates: V3, speed_over_hover: list[float],
               blade_pass_hz: list[float], dt: float) -> tuple[V3, V3]:
        """(accelerometer [m/s^2], gyro [rad/s]) at time ``t`` for the true specific force and rates;
        ``speed_over_hover`` and ``blade_pass_hz`` per rotor (the vibration's amplitude and frequency)."""
        s, rng = self.spec, self.rng
        wa = rng.standard_normal(3) * white_std(s.accel_density, dt)
        wg = rng.standard_normal(3) * white_std(s.gyro_density, dt)
        ga, gg = rng.standard_normal(3), rng.standard_normal(3)
        pa, pg = gauss_markov_phi(dt, s.accel_bias_tau_s), gauss_markov_phi(dt, s.gyro_bias_tau_s)
        acc, gyr = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        for i in range(3):
            self.accel_drift[i] = gauss_markov_step(self.accel_drift[i], pa, s.accel_bias_sigma, float(ga[i]))
            self.gyro_drift[i] = gauss_markov_step(self.gyro_drift[i], pg, s.gyro_bias_sigma, float(gg[i]))
            va = vibration(t, s.vibration_accel_rms[i], self.phase[i], speed_over_hover, blade_pass_hz)
            vg = vibration(t, s.vibration_gyro_rms[i], self.phase[3 + i], speed_over_hover, blade_pass_hz)
            a = specific_force[i] + self.accel_bias0[i] + self.accel_drift[i] + float(wa[i]) + va
            g = body_rates[i] + self.gyro_bias0[i] + self.gyro_drift[i] + float(wg[i]) + vg
            acc[i] = quantise(a, s.accel_lsb, s.accel_full_scale)
            gyr[i] = quantise(g, s.gyro_lsb, s.gyro_full_scale)
        return (acc[0], acc[1], acc[2]), (gyr[0], gyr[1], gyr[2])


def vibration(t: float, rms_at_hover: float, phases: np.ndarray, speed_over_hover: list[float],
              blade_pass_hz: list[float]) -> float:
    """One axis' vibration: sum over the n rotors of rms sqrt(2 / n) (speed / hover speed)^2
    sin(2 pi f_i t + phase_i), whose RMS is ``rms_at_hover`` when every rotor turns at hover speed."""
    n = len(speed_over_hover)
    if rms_at_hover == 0.0 or n == 0:
        return 0.0
    k = rms_at_hover * math.sqrt(2.0 / n)
    return k * sum(speed_over_hover[i] ** 2 * math.sin(2.0 * math.pi * blade_pass_hz[i] * t + phases[i])
                   for i in range(n))


class DeltaIntegrator:
    """IMU_INTEG_RATE bins over physics-rate samples: every ``steps`` samples the mean specific force
    and rate of the bin (delta velocity and delta angle over the interval, as HIGHRES_IMU carries them)
    and the time at the bin's end."""

    def __init__(self, integration_hz: float, dt: float) -> None:
        self.steps = max(1, math.floor(1.0 / (integration_hz * dt) + 0.5)) if integration_hz > 0 else 1
        self._acc = [0.0] * 6
        self._k = 0

    def add(self, t_end: float, accel: V3, gyro: V3) -> tuple[float, V3, V3] | None:
        """One sample (its interval ending at ``t_end``); the finished bin when this one closes it."""
        a = self._acc
        for i in range(3):
            a[i] += accel[i]
            a[3 + i] += gyro[i]
        self._k += 1
        if self._k < self.steps:
            return None
        n = float(self._k)
        out = (t_end, (a[0] / n, a[1] / n, a[2] / n), (a[3] / n, a[4] / n, a[5] / n))
        self._acc = [0.0] * 6
        self._k = 0
        return out
