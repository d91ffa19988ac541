"""Per-rotor effectiveness by box-constrained least squares on filtered residuals, with a CUSUM
decision (CONTROL_SPEC 2.7, "Per-rotor fault estimation on the rates path"), from telemetry alone.

Same inputs and interface as ``rotor_fault.RotorFaultEstimator`` (motor commands, specific force and
body rates in FLU at the telemetry rate; ``update`` returns the alarms it raised), so the companion and
the campaigns can fly either (``EstimatorKind``). The steps, as the spec names them:

1. Rotor model: first-order motor lag, THR_MDL_FAC curve; saturated samples kept (the ESC clips too).
2. Rotational ESO per axis (wo = 30 rad/s), composite inertia Jc for the division and the gyroscopic
   terms: its extended state is G(s) = wo^2/(s+wo)^2 applied to the angular-acceleration residual.
3. The regressor filtered like the measurement: the rotor thrusts and m f_z through the same G (two
   first-order lags at wo): r = A diag(Tf) (rho - 1) + G[d].
4. Arm rejection: L(s) = wl^2/(s+wl)^2, wl = 5 rad/s, on both r and Tf (a constant rho passes).
5. Common-mode calibration from 1.5 s to 3 s after the first sample with every rotor above 0.5 N
   (warm-up likewise: on the ground the residual holds the ground's reaction): c = mean(r_T / sum T), then
   r_T -= c sum T (removes a T_max, hover-thrust or battery scale error).
6. Every 5th sample: x = argmin (r - A x)' W (r - A x), -T_i <= x_i <= 0 (x_i = (rho_i - 1) T_i, the
   thrust shortfall [N]), W = diag(1, 25, 25, 25); two projected Gauss-Seidel sweeps warm-started.
7. One-sided CUSUM per rotor on l_i = 1 - rho_hat_i, counted up only for the lowest rotor: alarm when
   S_i > h and rho_hat_i < 0.85, after a 3 s warm-up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from companion.estimation.rotor_fault import RotorEstimatorBase
from companion.vehicle import VehicleModel


@dataclass
class BoxLsConfig:
    eso_bandwidth_rad_s: float = 30.0  # wo: the ESO and the matching regressor filter G
    arm_filter_rad_s: float = 5.0  # wl: L(s) on residual and regressor alike
    calibration_s: tuple[float, float] = (1.5, 3.0)  # after the first informative sample; healthy
    decimation: int = 5  # the QP and the CUSUM run every 5th sample (50 Hz at 250 Hz)
    weights: tuple[float, float, float, float] = (1.0, 25.0, 25.0, 25.0)  # 1/N^2, 1/(N m)^2
    sweeps: int = 2
    cusum_drift: float = 0.15  # nu: losses below it do not accumulate
    cusum_threshold_s: float = 0.05  # h
    alarm_below: float = 0.85
    warmup_s: float = 3.0
    min_thrust_n: float = 0.5  # a rotor below this carries no information
    # "window": step 5 as the spec has it (a healthy vehicle assumed 1.5-3 s after the first sample);
    # "healthy_rotor": the common-mode scale tracked all along, on the assumption that at least one
    # rotor is healthy (see _track_common_mode); no window, so alarms from filter_warmup_s on
    common_mode: str = "window"
    common_mode_time_s: float = 2.0  # healthy_rotor: time constant of the common-mode scale [s]
    filter_warmup_s: float = 1.0  # healthy_rotor: the warm-up (L settles in about 1 s)
    # no alarm while the roll/pitch rates' RMS over about 1 s exceeds this [rad/s] (0: no gate): the
    # arm's reaction then dominates the residual and the rotor model no longer explains it.
    # Measured on the campaigns (rates path): alarms of LoE <= 0.7 faults at <= 1.83 rad/s, the
    # no-fault alarms of runs losing control to a violent arm at 3.3 rad/s
    envelope_rate_rms_rad_s: float = 0.0


@dataclass
class BoxLsRotorEstimator(RotorEstimatorBase):
    vehicle: VehicleModel
    cfg: BoxLsConfig = field(default_factory=BoxLsConfig)

    def __post_init__(self) -> None:
        self._model(self.vehicle)
        J, A, W = self.J, self.rows, self.cfg.weights
        self.Jg = (J[1] - J[2], J[2] - J[0], J[0] - J[1])  # gyroscopic terms with Jc too (spec 2.7)
        self.H = [[sum(W[r] * A[r][i] * A[r][j] for r in range(4)) for j in range(4)] for i in range(4)]
        self.AtW = [[W[r] * A[r][i] for r in range(4)] for i in range(4)]
        self.reset()

    def reset(self) -> None:
        self.u = [0.0] * 4
        self.z = [[0.0, 0.0] for _ in range(3)]
        self.g_thrust = [[0.0, 0.0] for _ in range(4)]  # G on each rotor's thrust (two lag stages)
        self.g_force = [0.0, 0.0]  # G on m f_z
        self.l_r = [[0.0, 0.0] for _ in range(4)]  # L on the 4 residuals
        self.l_t = [[0.0, 0.0] for _ in range(4)]  # L on the 4 filtered thrusts
        self.x = [0.0] * 4
        self.rho = [1.0] * 4
        self.S = [0.0] * 4
        self.cal_sum = 0.0
        self.cal_n = 0
        self.c = 0.0
        self.n = 0
        self.rate_ms = 0.0  # EWMA (1 s) of the squared roll/pitch rates [rad^2/s^2]
        self.t_last: float | None = None
        self.t_first: float | None = None
        self.alarms: list[tuple[int, float, float]] = []

    def restart(self) -> None:
        """A telemetry gap: the observers and filters start again; estimates, CUSUMs and alarms stay."""
        keep = (self.x, self.rho, self.S, self.alarms, self.c, self.cal_n, self.t_first)
        self.reset()
        self.x, self.rho, self.S, self.alarms, self.c, self.cal_n, self.t_first = keep

    @property
    def rho_hat(self) -> list[float]:
        return list(self.rho)

    def update(self, t: float, motor_signals: list[float], specific_force_flu: tuple[float, float, float],
               body_rates_flu: tuple[float, float, float], measured: bool = False) -> list[tuple[int, float, float]]:
        if not self.valid_sample(motor_signals, specific_force_flu, body_rates_flu):
            return []
        if self.t_last is None:
            self._start(t, motor_signals, body_rates_flu)
            return []
        dt = t - self.t_last
        if not dt > 0.0:
            return []
        self.t_last = t
        w = body_rates_flu
        self.rate_ms += min(1.0, dt) * (w[0] * w[0] + w[1] * w[1] - self.rate_ms)
        r, tf = self._residuals(dt, motor_signals, specific_force_flu, body_rates_flu, measured)
        rl, tl = self._arm_filter(dt, r, tf)
        informative = min(tl) >= self.cfg.min_thrust_n
        if self.t_first is None:
            if not informative:
                return []  # on the ground or idling: the residual holds the ground's reaction
            self.t_first = t
        since = t - self.t_first
        c0, c1 = self.cfg.calibration_s
        st = tl[0] + tl[1] + tl[2] + tl[3]
        window = self.cfg.common_mode == "window"
        if window and c0 <= since < c1 and st > 0.0:
            self.cal_sum += rl[0] / st
            self.cal_n += 1
        elif window and since >= c1 and self.cal_n:
            self.c = self.cal_sum / self.cal_n
        rl[0] -= self.c * st
        self.n += 1
        if self.n % self.cfg.decimation or not informative:
            return []
        self._solve(rl, tl)
        step = dt * self.cfg.decimation
        if not window:
            self._track_common_mode(rl[0], st, step)
        return self._decide(t, since, step)

    def _track_common_mode(self, r_thrust: float, sum_t: float, step_s: float) -> None:
        """The common-mode scale c, on the assumption that at least one rotor is healthy: when every
        rotor reads a shortfall, the healthiest one's (x_max < 0) is common mode (each rotor is short
        by about sum_t / 4 * c); when none does but the thrust row still has a surplus the box cannot
        take (x_i <= 0), the surplus is. A one-rotor fault leaves x_max at 0 and does not move c."""
        x = self.x
        x_max = max(x)
        surplus = r_thrust - (x[0] + x[1] + x[2] + x[3])
        if x_max < 0.0:
            kappa = 4.0 * x_max / sum_t
        elif surplus > 0.0:
            kappa = surplus / sum_t
        else:
            return
        self.c += kappa * min(1.0, step_s / self.cfg.common_mode_time_s)

    def _start(self, t: float, s: list[float], w: tuple[float, float, float]) -> None:
        self.t_last = t
        rs = self.vehicle.rotors
        self.u = [min(max(x, 0.0), 1.0) for x in s]
        for i in range(4):
            T = rs.thrust_from_signal(self.u[i])
            self.g_thrust[i] = [T, T]
            self.l_t[i] = [T, T]
        self.g_force = [sum(self.l_t[i][0] for i in range(4))] * 2
        self.z = [[w[i], 0.0] for i in range(3)]

    def _residuals(self, dt: float, s: list[float], f: tuple[float, float, float],
                   w: tuple[float, float, float], measured: bool) -> tuple[list[float], list[float]]:
        """r = [G[m f_z] - sum Tf, Jc z2] and the thrusts through G (steps 1-3); measured rotor
        states (ESC rpm) skip the motor-lag model of step 1."""
        rs = self.vehicle.rotors
        a_m = 1.0 if measured else 1.0 - math.exp(-dt / self.tau_m)
        wo = self.cfg.eso_bandwidth_rad_s
        a_g = 1.0 - math.exp(-wo * dt)
        T = [0.0] * 4
        tf = [0.0] * 4
        u = self.u
        for i in range(4):
            u[i] += a_m * (min(max(s[i], 0.0), 1.0) - u[i])
            T[i] = rs.thrust_from_signal(u[i])
            g = self.g_thrust[i]
            g[0] += a_g * (T[i] - g[0])
            g[1] += a_g * (g[0] - g[1])
            tf[i] = g[1]
        A, J, Jg = self.rows, self.J, self.Jg
        gyro = (Jg[0] * w[1] * w[2], Jg[1] * w[2] * w[0], Jg[2] * w[0] * w[1])
        r = [0.0] * 4
        for k in range(3):
            tau = A[k + 1][0] * T[0] + A[k + 1][1] * T[1] + A[k + 1][2] * T[2] + A[k + 1][3] * T[3]
            z = self.z[k]
            err = z[0] - w[k]
            z0, z1 = z[0], z[1]
            z[0] = z0 + dt * (z1 + (tau + gyro[k]) / J[k] - 2.0 * wo * err)
            z[1] = z1 - dt * wo * wo * err
            r[k + 1] = J[k] * z[1]
        gf = self.g_force
        gf[0] += a_g * (self.m * f[2] - gf[0])
        gf[1] += a_g * (gf[0] - gf[1])
        r[0] = gf[1] - (tf[0] + tf[1] + tf[2] + tf[3])
        return r, tf

    def _arm_filter(self, dt: float, r: list[float], tf: list[float]) -> tuple[list[float], list[float]]:
        """L(s) on the residuals and the regressor alike (step 4)."""
        a = 1.0 - math.exp(-self.cfg.arm_filter_rad_s * dt)
        rl = [0.0] * 4
        tl = [0.0] * 4
        for i in range(4):
            p = self.l_r[i]
            p[0] += a * (r[i] - p[0])
            p[1] += a * (p[0] - p[1])
            rl[i] = p[1]
            q = self.l_t[i]
            q[0] += a * (tf[i] - q[0])
            q[1] += a * (q[0] - q[1])
            tl[i] = q[1]
        return rl, tl

    def _solve(self, rl: list[float], tl: list[float]) -> None:
        """Box-constrained weighted LS by projected Gauss-Seidel, warm-started (step 6)."""
        H, AtW, x = self.H, self.AtW, self.x
        g = [AtW[i][0] * rl[0] + AtW[i][1] * rl[1] + AtW[i][2] * rl[2] + AtW[i][3] * rl[3] for i in range(4)]
        for _ in range(self.cfg.sweeps):
            for i in range(4):
                Hi = H[i]
                v = x[i] + (g[i] - (Hi[0] * x[0] + Hi[1] * x[1] + Hi[2] * x[2] + Hi[3] * x[3])) / Hi[i]
                x[i] = 0.0 if v > 0.0 else (-tl[i] if v < -tl[i] else v)
        self.rho = [1.0 + x[i] / tl[i] for i in range(4)]

    def _decide(self, t: float, since: float, step_s: float) -> list[tuple[int, float, float]]:
        """One-sided CUSUM per rotor, the lowest rotor only counting up (step 7)."""
        cfg = self.cfg
        rho = self.rho
        low = min(range(4), key=lambda i: rho[i])
        nu = cfg.cusum_drift
        new: list[tuple[int, float, float]] = []
        raised = {a[0] for a in self.alarms}
        warmup = cfg.warmup_s if cfg.common_mode == "window" else cfg.filter_warmup_s
        env = cfg.envelope_rate_rms_rad_s
        in_envelope = env <= 0.0 or self.rate_ms <= env * env
        for i in range(4):
            inc = (1.0 - rho[i] - nu) if i == low else -nu
            self.S[i] = max(0.0, self.S[i] + step_s * inc)
            if (in_envelope and since >= warmup and self.S[i] > cfg.cusum_threshold_s and rho[i] < cfg.alarm_below
                    and (i + 1) not in raised):
                alarm = (i + 1, t, rho[i])
                self.alarms.append(alarm)
                new.append(alarm)
        return new
