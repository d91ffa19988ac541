"""A small state estimator in the role of EKF2 (docs/design/sensing.md section 3, item 4): from the
200 Hz IMU bins and the aiding sensors of a profile, the position, velocity, attitude and bias-corrected
body rates a companion reads, with the variances of the position and velocity.

* Attitude: the gyro integrated with its bias removed; the tilt corrected toward the direction in which
  the measured specific force, rotated to the world, plus the acceleration the aiding sensors say it
  missed (their velocity corrections per unit time, taken with the specific force at the fix's own
  sample time, low-passed) would point: a tilt error shows as a horizontal acceleration error of g
  times the angle;
  the heading corrected by the heading sensor at the attitude the vehicle had when it was measured;
  the gyro bias estimated from the same corrections (a complementary filter with a bias state).
* Position and velocity: per world axis a two-state Kalman filter predicting with the accelerometer
  rotated by the estimated attitude (process noise from the IMU's white noise and vibration), fusing
  each delayed measurement at its own sample time and propagating the result back to the present
  through the stored inputs (what EKF2's delayed horizon and output predictor give at the output).

Not EKF2: no joint covariance between attitude and velocity, no magnetometer field model, no
innovation gating; the tilt's accuracy misses what EKF2 reaches (docs/design/sensing.md gives the
figures). Pure: state in the object, inputs per call, no clock.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from companion.control.common import wrap_pi
from companion.rotation import quat_to_euler
from sitl.autopilot.ardupilot_attitude import from_axis_angle, normalised, rotate
from sitl.autopilot.control import qinv, qmul
from sitl.sensors.aiding import AidingSpec
from sitl.sensors.imu import ImuSpec

V3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
HISTORY_S = 0.5  # the longest delay the filter can fuse at its sample time [s]
RESIDUAL_TAU_S = 1.0  # the low-pass of the aiding's acceleration residual [s] (0.2 s: 0.74 deg of attitude noise)


class StateEstimator:
    def __init__(self, imu: ImuSpec, aiding: dict[str, AidingSpec], gravity_m_s2: float, p0: V3, v0: V3, q0: Quat,
                 tilt_gain: float = 1.0, heading_gain: float = 3.0, bias_gain: float = 0.3) -> None:
        self.g = gravity_m_s2
        self.aiding = aiding
        self.q: Quat = normalised(q0)
        self.bias: list[float] = [0.0, 0.0, 0.0]
        self.rates: V3 = (0.0, 0.0, 0.0)
        self.x = [[p0[i], v0[i]] for i in range(3)]  # per axis [position, velocity]
        self.P = [[[1e-4, 0.0], [0.0, 1e-4]] for _ in range(3)]
        self.a_world: V3 = (0.0, 0.0, 0.0)
        self.tilt_error = [0.0, 0.0, 0.0]  # world-frame tilt error the aiding shows, low-passed [rad]
        # white + vibration of the 200 Hz bins, as the acceleration noise of the prediction
        bin_dt = 1.0 / imu.integration_hz
        self.q_acc = [(imu.accel_density ** 2 / bin_dt + imu.vibration_accel_rms[i] ** 2) for i in range(3)]
        self.k_tilt, self.k_head, self.k_bias = tilt_gain, heading_gain, bias_gain
        self.t = 0.0
        self.history: deque[tuple[float, Quat, list[list[float]], list[list[list[float]]], V3]] = deque()

    # ---- the IMU ---------------------------------------------------------------------------------

    def predict(self, t: float, dt: float, accel_body: V3, gyro_body: V3) -> None:
        """One IMU bin ending at ``t`` (mean specific force [m/s^2] and rate [rad/s], body FLU)."""
        w = (gyro_body[0] - self.bias[0], gyro_body[1] - self.bias[1], gyro_body[2] - self.bias[2])
        self.rates = w
        self.q = normalised(qmul(self.q, from_axis_angle((w[0] * dt, w[1] * dt, w[2] * dt))))
        f_world = rotate(self.q, accel_body)
        a = (f_world[0], f_world[1], f_world[2] - self.g)
        # the tilt error the aiding last showed, about a horizontal world axis
        self._correct_world(self.tilt_error, self.k_tilt, dt)
        self.a_world = a
        for i in range(3):
            _kf_predict(self.x[i], self.P[i], a[i], dt, self.q_acc[i])
        self.t = t
        self.history.append((t, self.q, [list(r) for r in self.x], [[list(r) for r in m] for m in self.P], a))
        while self.history and self.history[0][0] < t - HISTORY_S:
            self.history.popleft()

    def _correct_world(self, e_world: Sequence[float], gain: float, dt: float) -> None:
        k = gain * dt
        self.q = normalised(qmul(from_axis_angle((e_world[0] * k, e_world[1] * k, e_world[2] * k)), self.q))
        eb = rotate(qinv(self.q), e_world)
        for i in range(3):
            self.bias[i] -= self.k_bias * gain * eb[i] * dt

    # ---- aiding ------------------------------------------------------------------------------------

    def fuse(self, kind: str, t_sample: float, value: Sequence[float]) -> None:
        """One aiding measurement (``kind``: "position", "velocity", "baro", "heading") sampled at
        ``t_sample``, fused at that time and brought to the present."""
        spec = self.aiding[kind]
        if kind == "heading":
            q_then = self._attitude_at(t_sample)
            err = wrap_pi(value[0] - quat_to_euler(q_then)[2])
            self._correct_world((0.0, 0.0, err), self.k_head, 1.0 / spec.rate_hz)
            return
        f_then, dv = self._fuse_delayed(kind, t_sample, value, spec)
        # the velocity correction per unit time is the acceleration the rotated accelerometer missed at
        # the sample time: the tilt error then, from the specific force then (not now: on the helix the
        # force has turned by the time a 110 ms-old fix arrives)
        r = [d * spec.rate_hz for d in dv]
        ref = (f_then[0] + r[0], f_then[1] + r[1], f_then[2] + r[2])
        nf, nr = math.sqrt(sum(x * x for x in f_then)), math.sqrt(sum(x * x for x in ref))
        if nf < 1e-6 or nr < 1e-6:
            return
        u = [x / nf for x in f_then]
        c = [x / nr for x in ref]
        e = (u[1] * c[2] - u[2] * c[1], u[2] * c[0] - u[0] * c[2], 0.0)  # the horizontal part of u x ref
        a = min(1.0, (1.0 / spec.rate_hz) / RESIDUAL_TAU_S)
        for i in range(3):
            self.tilt_error[i] += a * (e[i] - self.tilt_error[i])

    def _fuse_delayed(self, kind: str, t_sample: float, value: Sequence[float], spec: AidingSpec
                      ) -> tuple[V3, V3]:
        """Fuse at the sample time and re-propagate; (the specific force then [world], the velocity
        correction then)."""
        idx = self._history_index(t_sample)
        if idx is None:
            v0 = self.velocity
            _fuse_state(kind, self.x, self.P, value, spec)
            a = self.a_world
            return (a[0], a[1], a[2] + self.g), (self.x[0][1] - v0[0], self.x[1][1] - v0[1], self.x[2][1] - v0[2])
        t_i, q_i, x_then, P_then, a_then = self.history[idx]
        x = [list(r) for r in x_then]  # a working copy: the stored states stay each their own time's
        P = [[list(r) for r in m] for m in P_then]
        v0 = (x[0][1], x[1][1], x[2][1])
        _fuse_state(kind, x, P, value, spec)
        dv = (x[0][1] - v0[0], x[1][1] - v0[1], x[2][1] - v0[2])
        self.history[idx] = (t_i, q_i, [list(r) for r in x], [[list(r) for r in m] for m in P], a_then)
        for j in range(idx + 1, len(self.history)):  # forward through the stored inputs
            t_prev = self.history[j - 1][0]
            tj, qj, _, _, aj = self.history[j]
            for i in range(3):
                _kf_predict(x[i], P[i], aj[i], tj - t_prev, self.q_acc[i])
            self.history[j] = (tj, qj, [list(r) for r in x], [[list(r) for r in m] for m in P], aj)
        self.x, self.P = [list(r) for r in x], [[list(r) for r in m] for m in P]
        return (a_then[0], a_then[1], a_then[2] + self.g), dv

    def _history_index(self, t_sample: float) -> int | None:
        h = self.history
        if not h or t_sample < h[0][0] - 1e-9 or t_sample >= h[-1][0] - 1e-9:
            return None
        best = min(range(len(h)), key=lambda j: abs(h[j][0] - t_sample))
        return best

    def _attitude_at(self, t_sample: float) -> Quat:
        idx = self._history_index(t_sample)
        return self.q if idx is None else self.history[idx][1]

    # ---- what the telemetry carries ----------------------------------------------------------------

    @property
    def position(self) -> V3:
        return (self.x[0][0], self.x[1][0], self.x[2][0])

    @property
    def velocity(self) -> V3:
        return (self.x[0][1], self.x[1][1], self.x[2][1])

    @property
    def variances(self) -> tuple[V3, V3]:
        """(position, velocity) variances, ODOMETRY's covariance diagonal."""
        P = self.P
        return (P[0][0][0], P[1][0][0], P[2][0][0]), (P[0][1][1], P[1][1][1], P[2][1][1])


def _kf_predict(x: list[float], P: list[list[float]], a: float, dt: float, q_acc: float) -> None:
    """x <- F x + B a, P <- F P F' + Q for a double integrator driven by the measured acceleration."""
    x[0] += x[1] * dt + 0.5 * a * dt * dt
    x[1] += a * dt
    p00, p01, p11 = P[0][0], P[0][1], P[1][1]
    p00 = p00 + 2.0 * dt * p01 + dt * dt * p11
    p01 = p01 + dt * p11
    # the bin's acceleration error, independent from bin to bin with variance q_acc [m^2/s^4]:
    # Q = q_acc [[dt^4 / 4, dt^3 / 2], [dt^3 / 2, dt^2]]
    d2 = dt * dt
    P[0][0], P[1][1] = p00 + 0.25 * q_acc * d2 * d2, p11 + q_acc * d2
    P[0][1] = P[1][0] = p01 + 0.5 * q_acc * d2 * dt


def _fuse_state(kind: str, x: list[list[float]], P: list[list[list[float]]], value: Sequence[float],
                spec: AidingSpec) -> None:
    axes = (2,) if kind == "baro" else (0, 1, 2)
    row = 1 if kind == "velocity" else 0
    for k, i in enumerate(axes):
        sd = spec.white_sigma[k] if len(spec.white_sigma) > k else spec.white_sigma[0]
        gm = (spec.gm_sigma[k] if spec.gm_sigma else 0.0)
        r = sd * sd + gm * gm
        s = P[i][row][row] + r
        if s <= 0.0:
            continue
        k0, k1 = P[i][0][row] / s, P[i][1][row] / s
        innov = value[k] - x[i][row]
        x[i][0] += k0 * innov
        x[i][1] += k1 * innov
        p0r, p1r = P[i][0][row], P[i][1][row]
        P[i][0][0] -= k0 * p0r
        P[i][0][1] -= k0 * p1r
        P[i][1][0] -= k1 * p0r
        P[i][1][1] -= k1 * p1r


def attitude_error_deg(q_est: Quat, q_true: Quat) -> float:
    """The angle of the rotation between two attitudes [deg]."""
    d = qmul(qinv(q_true), q_est)
    return math.degrees(2.0 * math.atan2(math.sqrt(d[1] ** 2 + d[2] ** 2 + d[3] ** 2), abs(d[0])))

