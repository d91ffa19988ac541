"""Per-rotor effectiveness by box-constrained least squares on filtered residuals, with a CUSUM
decision (docs/design/control.md 2.7, "Per-rotor fault estimation on the rates path"), from telemetry alone.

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

The steps are laws (``companion.jit.law``) on one flat state array (layout below) and a constants
tuple: ``BoxLsRotorEstimator`` calls them on a Python list, the campaigns' compiled engine
(``sitl.fast``) on a numpy array inside its run kernels, so both fly the same equations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from companion.estimation.rotor_fault import RotorEstimatorBase
from companion.jit import law
from companion.vehicle import VehicleModel, thrust_from_signal

# the state array: motor states u(4), rotational ESO z (3 axes x [z1 z2]), G on the thrusts (4 x 2
# stages), G on m f_z (2), L on the residuals (4 x 2) and on the filtered thrusts (4 x 2), the QP's x
# (4), rho (4), the CUSUMs (4), calibration sum and count, common mode c, sample count n, rate EWMA,
# t_last and t_first (NaN: none yet), the raised flags (4) and the estimate at each alarm (4), then
# the scratch rows r, Tf, r_L, Tf_L (4 each)
U, ZE, GT, GF, LR, LT, X, RHO, CS = 0, 4, 10, 18, 20, 28, 36, 40, 44
CAL_SUM, CAL_N, CM, NS, RATE_MS, T_LAST, T_FIRST, RAISED, ALARM_RHO = 48, 49, 50, 51, 52, 53, 54, 55, 59
R, TF, RL, TL = 63, 67, 71, 75
N_E = 79
# what restart() keeps: the QP's x, rho, the CUSUMs (contiguous), c and the calibration count,
# t_first, the alarms
KEPT = (*range(X, CS + 4), CAL_N, CM, T_FIRST, *range(RAISED, ALARM_RHO + 4))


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
    # rotor is healthy (see box_ls_common_mode); no window, so alarms from filter_warmup_s on
    common_mode: str = "window"
    common_mode_time_s: float = 2.0  # healthy_rotor: time constant of the common-mode scale [s]
    filter_warmup_s: float = 1.0  # healthy_rotor: the warm-up (L settles in about 1 s)
    # no alarm while the roll/pitch rates' RMS over about 1 s exceeds this [rad/s] (0: no gate): the
    # arm's reaction then dominates the residual and the rotor model no longer explains it.
    # Measured on the campaigns (rates path): alarms of LoE <= 0.7 faults at <= 1.83 rad/s, the
    # no-fault alarms of runs losing control to a violent arm at 3.3 rad/s
    envelope_rate_rms_rad_s: float = 0.0


def box_ls_constants(vehicle: VehicleModel, cfg: BoxLsConfig) -> tuple[Any, ...]:
    """The constants tuple the laws take: (m, Jc, gyroscopic terms, rows A, H = A'WA, A'W, motor lag,
    T_max, THR_MDL_FAC, the configuration's numbers)."""
    m = vehicle.total_mass_kg
    J = tuple(vehicle.composite_inertia_diag_kg_m2())
    A = vehicle.allocation_rows()
    W = cfg.weights
    Jg = (J[1] - J[2], J[2] - J[0], J[0] - J[1])  # gyroscopic terms with Jc too (docs/design/control.md 2.7)
    H = tuple(tuple(sum(W[r] * A[r][i] * A[r][j] for r in range(4)) for j in range(4)) for i in range(4))
    AtW = tuple(tuple(W[r] * A[r][i] for r in range(4)) for i in range(4))
    rs = vehicle.rotors
    window = cfg.common_mode == "window"
    c = (cfg.eso_bandwidth_rad_s, cfg.arm_filter_rad_s, cfg.calibration_s[0], cfg.calibration_s[1],
         float(cfg.decimation), cfg.sweeps, cfg.cusum_drift, cfg.cusum_threshold_s, cfg.alarm_below,
         cfg.warmup_s if window else cfg.filter_warmup_s, cfg.min_thrust_n, window, cfg.common_mode_time_s,
         cfg.envelope_rate_rms_rad_s)
    return (m, J, Jg, tuple(tuple(r) for r in A), H, AtW, vehicle.rotors.motor_time_constant_s,
            rs.max_thrust_n, rs.thr_mdl_fac, c)


def box_ls_reset(E: Any) -> None:
    """A fresh estimator's state."""
    for i in range(N_E):
        E[i] = 0.0
    for i in range(4):
        E[RHO + i] = 1.0
    E[T_LAST] = math.nan
    E[T_FIRST] = math.nan


@law
def box_ls_start(P: Any, E: Any, t: float, s: Any, w: Any) -> None:
    """The first sample: the clock, the motor states and the filters at the commanded thrusts."""
    E[T_LAST] = t
    tot = 0.0
    for i in range(4):
        u = min(max(s[i], 0.0), 1.0)
        E[U + i] = u
        T = thrust_from_signal(u, P[7], P[8])
        E[GT + 2 * i], E[GT + 2 * i + 1] = T, T
        E[LT + 2 * i], E[LT + 2 * i + 1] = T, T
        tot += T
    E[GF], E[GF + 1] = tot, tot
    for k in range(3):
        E[ZE + 2 * k], E[ZE + 2 * k + 1] = w[k], 0.0


@law
def box_ls_residuals(P: Any, E: Any, dt: float, s: Any, fz: float, w: Any, measured: bool) -> None:
    """r = [G[m f_z] - sum Tf, Jc z2] into E[R:], the thrusts through G into E[TF:] (steps 1-3);
    measured rotor states (ESC rpm) skip the motor-lag model of step 1."""
    m, J, Jg, A = P[0], P[1], P[2], P[3]
    a_m = 1.0 if measured else 1.0 - math.exp(-dt / P[6])
    wo = P[9][0]
    a_g = 1.0 - math.exp(-wo * dt)
    T0, T1, T2, T3 = 0.0, 0.0, 0.0, 0.0
    for i in range(4):
        u = E[U + i] + a_m * (min(max(s[i], 0.0), 1.0) - E[U + i])
        E[U + i] = u
        T = thrust_from_signal(u, P[7], P[8])
        if i == 0:
            T0 = T
        elif i == 1:
            T1 = T
        elif i == 2:
            T2 = T
        else:
            T3 = T
        g0 = E[GT + 2 * i] + a_g * (T - E[GT + 2 * i])
        g1 = E[GT + 2 * i + 1] + a_g * (g0 - E[GT + 2 * i + 1])
        E[GT + 2 * i], E[GT + 2 * i + 1] = g0, g1
        E[TF + i] = g1
    gyro = (Jg[0] * w[1] * w[2], Jg[1] * w[2] * w[0], Jg[2] * w[0] * w[1])
    for k in range(3):
        Ak = A[k + 1]
        tau = Ak[0] * T0 + Ak[1] * T1 + Ak[2] * T2 + Ak[3] * T3
        z0, z1 = E[ZE + 2 * k], E[ZE + 2 * k + 1]
        err = z0 - w[k]
        E[ZE + 2 * k] = z0 + dt * (z1 + (tau + gyro[k]) / J[k] - 2.0 * wo * err)
        z1n = z1 - dt * wo * wo * err
        E[ZE + 2 * k + 1] = z1n
        E[R + k + 1] = J[k] * z1n
    f0 = E[GF] + a_g * (m * fz - E[GF])
    f1 = E[GF + 1] + a_g * (f0 - E[GF + 1])
    E[GF], E[GF + 1] = f0, f1
    E[R] = f1 - (E[TF] + E[TF + 1] + E[TF + 2] + E[TF + 3])


@law
def box_ls_arm_filter(P: Any, E: Any, dt: float) -> None:
    """L(s) on the residuals and the regressor alike (step 4): E[R:], E[TF:] into E[RL:], E[TL:]."""
    a = 1.0 - math.exp(-P[9][1] * dt)
    for i in range(4):
        p0 = E[LR + 2 * i] + a * (E[R + i] - E[LR + 2 * i])
        p1 = E[LR + 2 * i + 1] + a * (p0 - E[LR + 2 * i + 1])
        E[LR + 2 * i], E[LR + 2 * i + 1] = p0, p1
        E[RL + i] = p1
        q0 = E[LT + 2 * i] + a * (E[TF + i] - E[LT + 2 * i])
        q1 = E[LT + 2 * i + 1] + a * (q0 - E[LT + 2 * i + 1])
        E[LT + 2 * i], E[LT + 2 * i + 1] = q0, q1
        E[TL + i] = q1


@law
def box_ls_solve(P: Any, E: Any) -> None:
    """Box-constrained weighted LS by projected Gauss-Seidel, warm-started (step 6); rho from x."""
    H, AtW = P[4], P[5]
    r0, r1, r2, r3 = E[RL], E[RL + 1], E[RL + 2], E[RL + 3]
    g = (AtW[0][0] * r0 + AtW[0][1] * r1 + AtW[0][2] * r2 + AtW[0][3] * r3,
         AtW[1][0] * r0 + AtW[1][1] * r1 + AtW[1][2] * r2 + AtW[1][3] * r3,
         AtW[2][0] * r0 + AtW[2][1] * r1 + AtW[2][2] * r2 + AtW[2][3] * r3,
         AtW[3][0] * r0 + AtW[3][1] * r1 + AtW[3][2] * r2 + AtW[3][3] * r3)
    for _ in range(P[9][5]):
        for i in range(4):
            Hi = H[i]
            v = E[X + i] + (g[i] - (Hi[0] * E[X] + Hi[1] * E[X + 1] + Hi[2] * E[X + 2] + Hi[3] * E[X + 3])) / Hi[i]
            lo = -E[TL + i]
            E[X + i] = 0.0 if v > 0.0 else (lo if v < lo else v)
    for i in range(4):
        E[RHO + i] = 1.0 + E[X + i] / E[TL + i]


@law
def box_ls_common_mode(P: Any, E: Any, r_thrust: float, sum_t: float, step_s: float) -> None:
    """The common-mode scale c, on the assumption that at least one rotor is healthy: when every
    rotor reads a shortfall, the healthiest one's (x_max < 0) is common mode (each rotor is short
    by about sum_t / 4 * c); when none does but the thrust row still has a surplus the box cannot
    take (x_i <= 0), the surplus is. A one-rotor fault leaves x_max at 0 and does not move c."""
    x0, x1, x2, x3 = E[X], E[X + 1], E[X + 2], E[X + 3]
    x_max = max(x0, x1, x2, x3)
    surplus = r_thrust - (x0 + x1 + x2 + x3)
    if x_max < 0.0:
        kappa = 4.0 * x_max / sum_t
    elif surplus > 0.0:
        kappa = surplus / sum_t
    else:
        return
    E[CM] += kappa * min(1.0, step_s / P[9][12])


@law
def box_ls_decide(P: Any, E: Any, since: float, step_s: float) -> int:
    """One-sided CUSUM per rotor, the lowest rotor only counting up (step 7). Returns the new alarms
    as a bit mask (bit i: rotor i + 1), each noted in E (raised flag, the estimate then)."""
    c = P[9]
    low = 0
    for i in range(1, 4):
        if E[RHO + i] < E[RHO + low]:
            low = i
    nu = c[6]
    env = c[13]
    in_envelope = env <= 0.0 or E[RATE_MS] <= env * env
    mask = 0
    for i in range(4):
        rho = E[RHO + i]
        inc = (1.0 - rho - nu) if i == low else -nu
        cusum = max(0.0, E[CS + i] + step_s * inc)
        E[CS + i] = cusum
        if in_envelope and since >= c[9] and cusum > c[7] and rho < c[8] and E[RAISED + i] == 0.0:
            E[RAISED + i] = 1.0
            E[ALARM_RHO + i] = rho
            mask |= 1 << i
    return mask


@law
def box_ls_update(P: Any, E: Any, t: float, s: Any, f: Any, w: Any, measured: bool) -> int:
    """One telemetry sample (steps 1-7): the new alarms' bit mask, -1 for a sample that changed
    nothing (non-finite, the first one, or not newer than the last)."""
    for i in range(4):
        if not math.isfinite(s[i]):
            return -1
    for i in range(3):
        if not (math.isfinite(f[i]) and math.isfinite(w[i])):
            return -1
    if E[T_LAST] != E[T_LAST]:  # NaN: the first sample
        box_ls_start(P, E, t, s, w)
        return -1
    dt = t - E[T_LAST]
    if not dt > 0.0:
        return -1
    c = P[9]
    E[T_LAST] = t
    E[RATE_MS] += min(1.0, dt) * (w[0] * w[0] + w[1] * w[1] - E[RATE_MS])
    box_ls_residuals(P, E, dt, s, f[2], w, measured)
    box_ls_arm_filter(P, E, dt)
    informative = min(E[TL], E[TL + 1], E[TL + 2], E[TL + 3]) >= c[10]
    if E[T_FIRST] != E[T_FIRST]:
        if not informative:
            return 0  # on the ground or idling: the residual holds the ground's reaction
        E[T_FIRST] = t
    since = t - E[T_FIRST]
    st = E[TL] + E[TL + 1] + E[TL + 2] + E[TL + 3]
    window = c[11]
    if window and c[2] <= since < c[3] and st > 0.0:
        E[CAL_SUM] += E[RL] / st
        E[CAL_N] += 1.0
    elif window and since >= c[3] and E[CAL_N] > 0.0:
        E[CM] = E[CAL_SUM] / E[CAL_N]
    E[RL] -= E[CM] * st
    E[NS] += 1.0
    if E[NS] % c[4] != 0.0 or not informative:
        return 0
    box_ls_solve(P, E)
    step = dt * c[4]
    if not window:
        box_ls_common_mode(P, E, E[RL], st, step)
    return box_ls_decide(P, E, since, step)


@dataclass
class BoxLsRotorEstimator(RotorEstimatorBase):
    vehicle: VehicleModel
    cfg: BoxLsConfig = field(default_factory=BoxLsConfig)

    def __post_init__(self) -> None:
        self._model(self.vehicle)
        self.P = box_ls_constants(self.vehicle, self.cfg)
        self.E: list[float] = [0.0] * N_E
        self._alarms: list[tuple[int, float, float]] = []
        self.reset()

    def reset(self) -> None:
        box_ls_reset(self.E)
        self._alarms = []

    def restart(self) -> None:
        """A telemetry gap: the observers and filters start again; estimates, CUSUMs and alarms stay."""
        keep = [(i, self.E[i]) for i in KEPT]
        box_ls_reset(self.E)
        for i, v in keep:
            self.E[i] = v

    @property
    def alarms(self) -> list[tuple[int, float, float]]:
        return self._alarms

    @alarms.setter
    def alarms(self, value: list[tuple[int, float, float]]) -> None:
        self._alarms = list(value)
        raised = {a[0] for a in value}
        for i in range(4):
            self.E[RAISED + i] = 1.0 if (i + 1) in raised else 0.0

    @property
    def rho_hat(self) -> list[float]:
        return self.E[RHO:RHO + 4]

    @property
    def rho(self) -> list[float]:
        return self.E[RHO:RHO + 4]

    @rho.setter
    def rho(self, value: list[float]) -> None:
        self.E[RHO:RHO + 4] = [float(x) for x in value]

    @property
    def t_last(self) -> float | None:
        t = self.E[T_LAST]
        return None if t != t else t

    @property
    def common_mode(self) -> float:
        """c: the common-mode thrust scale removed from the thrust residual (step 5)."""
        return self.E[CM]

    def update(self, t: float, motor_signals: list[float], specific_force_flu: tuple[float, float, float],
               body_rates_flu: tuple[float, float, float], measured: bool = False) -> list[tuple[int, float, float]]:
        if len(motor_signals) != 4:
            return []
        mask = box_ls_update(self.P, self.E, t, motor_signals, specific_force_flu, body_rates_flu, measured)
        if mask <= 0:
            return []
        new = [(i + 1, t, self.E[ALARM_RHO + i]) for i in range(4) if mask >> i & 1]
        self._alarms.extend(new)
        return new
