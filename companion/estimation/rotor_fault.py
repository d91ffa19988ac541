"""ESO-based per-rotor effectiveness estimator, from telemetry alone.

Inputs per sample: the rotor commands (ACTUATOR_OUTPUT_STATUS, normalized signals), the specific
force and the body rates (HIGHRES_IMU), all in FLU. Model (vehicle file): rotor thrust
T_i = rho_i * T_max * curve(u_i), with u_i the command passed through the known first-order motor
lag; the rotor-to-wrench map B (collective thrust and the three body moments of each rotor).

1. Rotational ESO (linear, second order per axis) on w_dot = J^-1 (tau_nom - w x J w) + e:
   its extended state estimates e, the angular acceleration the nominal rotor torques do not
   explain (no differentiation of the gyro).
2. Thrust residual: the specific force along body z minus the nominal sum of thrusts over m,
   low-passed at the ESO bandwidth.
3. Residual wrench r = [m * a_res, J * e] = B diag(T_nom) (rho - 1) + d, with d the arm's
   reaction, drag, wind. A recursive least squares with forgetting (window ``window_s``) over
   these 4 equations per sample estimates rho - 1; each rho_hat is projected onto [0, 1].
   For a quad-X, B diag(T_nom) is invertible while every rotor thrusts, so each sample is
   informative; the arm's reaction (1-3 Hz, zero mean) averages out over the window, a fault
   (a step) does not.
4. Alarm: rho_hat_i below ``threshold`` *and the lowest of the four* for ``hold_s`` raises an
   alarm for rotor i (once). Right after an onset the closed loop's reaction briefly spreads the
   loss over other rotors; asking for the minimum isolates the faulty one.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from companion.vehicle import VehicleModel


@dataclass
class EstimatorConfig:
    eso_bandwidth_rad_s: float = 30.0
    window_s: float = 3.0  # RLS forgetting: lambda = exp(-dt / window_s)
    threshold: float = 0.8
    hold_s: float = 1.0
    min_thrust_n: float = 0.5  # below this a rotor carries no information
    warmup_s: float = 3.0  # no alarms while the ESO and the RLS settle
    prior_var: float = 0.05  # initial covariance of rho - 1: a healthy prior
    # the yaw-moment equation alone separates the CW pair from the CCW pair; weighted up (its
    # signal, k_M * T, is small), it removed the false alarms seen with weight 1
    yaw_weight: float = 3.0


class RotorEstimatorBase(ABC):
    """What every per-rotor estimator gives the companion: ``rho_hat`` (4 rotors, 0..1), ``alarms``
    (rotor 1..4, t, rho_hat), ``update``/``reset``/``restart``, and the two rules below."""

    alarms: list[tuple[int, float, float]]

    def _model(self, v: VehicleModel) -> None:
        """What both estimators take from the vehicle file: mass, the rotor-to-wrench rows, the motor
        lag, and the inertia. The arm's joints are not in the telemetry: the composite inertia with the
        arm hanging (27 % above the body's in roll/pitch; the body's alone reads as a lost rotor)."""
        self.m = v.total_mass_kg
        self.J = v.composite_inertia_diag_kg_m2()
        self.rows = v.allocation_rows()
        self.tau_m = v.rotors.motor_time_constant_s

    @staticmethod
    def valid_sample(s: list[float], f: tuple[float, float, float], w: tuple[float, float, float]) -> bool:
        """Four motor signals and finite numbers throughout: anything else is dropped, changing nothing."""
        return len(s) == 4 and all(math.isfinite(x) for x in (*s, *f, *w))

    @property
    @abstractmethod
    def rho_hat(self) -> list[float]: ...

    @abstractmethod
    def update(self, t: float, motor_signals: list[float], specific_force_flu: tuple[float, float, float],
               body_rates_flu: tuple[float, float, float], measured: bool = False) -> list[tuple[int, float, float]]:
        """One sample; returns the alarms raised by it (rotor number 1..4, t, rho_hat). ``measured``:
        the signals are the rotors' state after the motor lag (from ESC rpm), not commands."""

    @abstractmethod
    def reset(self) -> None: ...

    @abstractmethod
    def restart(self) -> None: ...

    def flagged_effectiveness(self) -> list[float]:
        """Per rotor: the estimate once an alarm has named that rotor (floored at 0.5), else 1. Right
        after an onset the estimate is still settling, and the unflagged rotors' estimates scatter
        0.85-1: using those biased the thrust compensation (measured)."""
        flagged = {a[0] for a in self.alarms}
        return [max(0.5, r) if (i + 1) in flagged else 1.0 for i, r in enumerate(self.rho_hat)]

    def collective_effectiveness(self) -> float:
        """What the companion gives the FTC as its thrust-channel rho_hat1 after an alarm."""
        return sum(self.flagged_effectiveness()) / 4.0



@dataclass
class RotorFaultEstimator(RotorEstimatorBase):
    vehicle: VehicleModel
    cfg: EstimatorConfig = field(default_factory=EstimatorConfig)

    def __post_init__(self) -> None:
        v = self.vehicle
        self._model(v)
        # gyroscopic terms with the body's own inertia (docs/design/control.md 2.7 uses the composite one)
        self.Jf = (v.inertia_kg_m2[1][1] - v.inertia_kg_m2[2][2], v.inertia_kg_m2[2][2] - v.inertia_kg_m2[0][0],
                   v.inertia_kg_m2[0][0] - v.inertia_kg_m2[1][1])
        self.reset()

    def reset(self) -> None:
        self.u_lag = [0.0, 0.0, 0.0, 0.0]
        self.z = [[0.0, 0.0] for _ in range(3)]
        self.a_res = 0.0
        self.theta = [0.0, 0.0, 0.0, 0.0]  # rho - 1
        self.P = [[self.cfg.prior_var if i == j else 0.0 for j in range(4)] for i in range(4)]
        self.t_last: float | None = None
        self.t_first: float | None = None
        self.below_since: list[float | None] = [None, None, None, None]
        self.alarms: list[tuple[int, float, float]] = []  # (rotor, t, rho_hat)
        self._started = False

    def restart(self) -> None:
        """A gap in the telemetry: the observers start again at the next sample; the estimates, their
        covariance and the alarms are kept (a rotor does not heal because the link dropped)."""
        self.t_last = None
        self.below_since = [None, None, None, None]

    @property
    def rho_hat(self) -> list[float]:
        return [min(1.0, max(0.0, 1.0 + x)) for x in self.theta]

    def update(self, t: float, motor_signals: list[float], specific_force_flu: tuple[float, float, float],
               body_rates_flu: tuple[float, float, float], measured: bool = False) -> list[tuple[int, float, float]]:
        if not self.valid_sample(motor_signals, specific_force_flu, body_rates_flu):
            return []
        if self.t_last is None:
            self.t_last = t
            self.t_first = t
            self.u_lag = [min(max(u, 0.0), 1.0) for u in motor_signals]
            self.z = [[body_rates_flu[i], 0.0] for i in range(3)]
            return []
        dt = t - self.t_last
        if not dt > 0.0:
            return []
        self.t_last = t
        rs = self.vehicle.rotors
        a = 1.0 if measured else 1.0 - math.exp(-dt / self.tau_m)
        T = []
        for i in range(4):
            self.u_lag[i] += a * (min(max(motor_signals[i], 0.0), 1.0) - self.u_lag[i])
            T.append(rs.thrust_from_signal(self.u_lag[i]))
        rows = self.rows
        tau_nom = [sum(rows[r][i] * T[i] for i in range(4)) for r in (1, 2, 3)]
        w = body_rates_flu
        gyro = (self.Jf[0] * w[1] * w[2], self.Jf[1] * w[2] * w[0], self.Jf[2] * w[0] * w[1])
        wo = self.cfg.eso_bandwidth_rad_s
        e_ang = [0.0, 0.0, 0.0]
        for i in range(3):
            z = self.z[i]
            known = (tau_nom[i] + gyro[i]) / self.J[i]
            err = z[0] - w[i]
            z0, z1 = z[0], z[1]
            z[0] = z0 + dt * (z1 + known - 2.0 * wo * err)
            z[1] = z1 - dt * wo * wo * err
            e_ang[i] = z[1]
        lp = 1.0 - math.exp(-dt * wo)
        self.a_res += lp * (specific_force_flu[2] - sum(T) / self.m - self.a_res)
        y = [self.m * self.a_res, self.J[0] * e_ang[0], self.J[1] * e_ang[1], self.J[2] * e_ang[2]]
        if min(T) < self.cfg.min_thrust_n:
            return []  # on the ground or a motor idle: no information (and no alarm)
        lam = math.exp(-dt / self.cfg.window_s)
        weights = (1.0, 1.0, 1.0, self.cfg.yaw_weight)
        for r in range(4):  # one scalar RLS update per equation
            wr = weights[r]
            phi = [wr * rows[r][i] * T[i] for i in range(4)]
            self._rls(phi, wr * y[r], lam ** 0.25)
        return self._alarms(t)

    def _rls(self, phi: list[float], y: float, lam: float) -> None:
        """One scalar RLS update with forgetting lam (written out: it runs 4x per IMU sample)."""
        P, th = self.P, self.theta
        p0, p1, p2, p3 = phi
        P0, P1, P2, P3 = P
        q0 = P0[0] * p0 + P0[1] * p1 + P0[2] * p2 + P0[3] * p3
        q1 = P1[0] * p0 + P1[1] * p1 + P1[2] * p2 + P1[3] * p3
        q2 = P2[0] * p0 + P2[1] * p1 + P2[2] * p2 + P2[3] * p3
        q3 = P3[0] * p0 + P3[1] * p1 + P3[2] * p2 + P3[3] * p3
        denom = lam + p0 * q0 + p1 * q1 + p2 * q2 + p3 * q3
        if denom <= 1e-12:
            return
        inv = 1.0 / denom
        err = y - (p0 * th[0] + p1 * th[1] + p2 * th[2] + p3 * th[3])
        q = (q0, q1, q2, q3)
        ilam = 1.0 / lam
        for i in range(4):
            ki = q[i] * inv
            v = th[i] + ki * err
            th[i] = 0.0 if v > 0.0 else (-1.0 if v < -1.0 else v)  # projection: rho_hat in [0, 1]
            Pi = P[i]
            Pi[0] = (Pi[0] - ki * q0) * ilam
            Pi[1] = (Pi[1] - ki * q1) * ilam
            Pi[2] = (Pi[2] - ki * q2) * ilam
            Pi[3] = (Pi[3] - ki * q3) * ilam
        # keep P bounded when excitation drops (covariance wind-up)
        tr = P0[0] + P1[1] + P2[2] + P3[3]
        if tr > 100.0:
            sc = 100.0 / tr
            for Pi in P:
                Pi[0] *= sc
                Pi[1] *= sc
                Pi[2] *= sc
                Pi[3] *= sc

    def _alarms(self, t: float) -> list[tuple[int, float, float]]:
        new: list[tuple[int, float, float]] = []
        if self.t_first is None or t - self.t_first < self.cfg.warmup_s:
            return new
        rho = self.rho_hat
        raised = {a[0] for a in self.alarms}
        lowest = min(rho)
        for i in range(4):
            if rho[i] < self.cfg.threshold and rho[i] == lowest:
                since = self.below_since[i]
                if since is None:
                    self.below_since[i] = t
                elif t - since >= self.cfg.hold_s and (i + 1) not in raised:
                    alarm = (i + 1, t, rho[i])
                    self.alarms.append(alarm)
                    new.append(alarm)
            else:
                self.below_since[i] = None
        return new
