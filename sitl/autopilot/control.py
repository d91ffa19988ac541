"""PX4's multicopter inner loops, in the project's internal frames (body FLU, world z up; the
quaternion algebra is frame-agnostic, and the bridge converts MAVLink's FRD/NED in frames.py).

* :class:`RateControl` follows ``src/lib/rate_control/rate_control.cpp`` (docs/design/px4_core.md 2.1-2.2):
  tau = K (P e + I - D w_dot) + FF w_sp, D on the measured angular acceleration, the torque uses the
  integrator before its update, the integrator only unwinds on the saturated side, its gain shrinks
  for large errors (f = max(0, 1 - (e / 400 deg/s)^2)), it is clamped to MC_*_INT_LIM, frozen while
  (maybe) landed and reset while disarmed.
* :func:`attitude_rates` follows ``AttitudeControl.cpp`` (docs/design/px4_core.md 3.1): reduced-attitude law with
  MC_YAW_WEIGHT, w_sp = K e, yaw-rate feed-forward about world z, clamp to MC_*RATE_MAX.
* :class:`Mixer` follows the control allocator (docs/design/px4_core.md 4.2-4.5): effectiveness from the rotor
  geometry, mix = pinv(B) with PX4's normalization, sequential desaturation with MC_AIRMODE = 0,
  clip to [0, 1], then the THR_MDL_FAC inverse in the output driver.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from companion.control.allocation import desaturate  # PX4's desaturation, shared with the torque path
from companion.jit import law
from companion.vehicle import VehicleModel

Quat = tuple[float, float, float, float]


def qmul(a: Sequence[float], b: Sequence[float]) -> Quat:
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qinv(q: Sequence[float]) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


FLT_EPSILON = 1.1920929e-07  # PX4's matrix library works in float


def qcanonical(q: Sequence[float]) -> Quat:
    """PX4's ``matrix::Quaternion::canonical``: the sign that makes the first component larger than
    FLT_EPSILON in magnitude positive (w >= 0 alone flips at random when w is about 0)."""
    for i in range(4):
        if abs(q[i]) > FLT_EPSILON:
            return (q[0], q[1], q[2], q[3]) if q[i] > 0.0 else (-q[0], -q[1], -q[2], -q[3])
    return (q[0], q[1], q[2], q[3])


def body_z(q: Sequence[float]) -> tuple[float, float, float]:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def quat_between(u: Sequence[float], v: Sequence[float]) -> Quat:
    """Shortest rotation taking unit vector u to unit vector v (PX4 Quatf(u, v))."""
    cx = u[1] * v[2] - u[2] * v[1]
    cy = u[2] * v[0] - u[0] * v[2]
    cz = u[0] * v[1] - u[1] * v[0]
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    w = 1.0 + d
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    if n < 1e-12:
        return (0.0, 1.0, 0.0, 0.0)
    return (w / n, cx / n, cy / n, cz / n)


def attitude_rates(q: Sequence[float], q_sp: Sequence[float], gains: Sequence[float], yaw_weight: float,
                   rate_max: Sequence[float], yaw_rate_ff: float = 0.0) -> tuple[float, float, float]:
    """Body-rate setpoint [rad/s] from attitude q and setpoint q_sp (PX4 AttitudeControl::update)."""
    e_z = body_z(q)
    e_zd = body_z(q_sp)
    q_red = quat_between(e_z, e_zd)
    if abs(q_red[1]) > 1.0 - 1e-5 or abs(q_red[2]) > 1.0 - 1e-5:
        q_red = (q_sp[0], q_sp[1], q_sp[2], q_sp[3])
    else:
        q_red = qmul(q_red, q)
    q_mix = qcanonical(qmul(qinv(q_red), q_sp))
    mw = max(-1.0, min(1.0, q_mix[0]))
    mz = max(-1.0, min(1.0, q_mix[3]))
    wy = max(0.0, min(1.0, yaw_weight))
    q_d = qmul(q_red, (math.cos(wy * math.acos(mw)), 0.0, 0.0, math.sin(wy * math.asin(mz))))
    qe = qcanonical(qmul(qinv(q), q_d))
    e = (2.0 * qe[1], 2.0 * qe[2], 2.0 * qe[3])
    k_yaw = gains[2] / wy if wy > 1e-4 else gains[2]
    sp = [gains[0] * e[0], gains[1] * e[1], k_yaw * e[2]]
    if math.isfinite(yaw_rate_ff) and yaw_rate_ff != 0.0:
        # world-z yaw rate in body axes: R^T e3 = third row of R
        w, x, y, z = q[0], q[1], q[2], q[3]
        zb = (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))
        for i in range(3):
            sp[i] += zb[i] * yaw_rate_ff
    return (max(-rate_max[0], min(rate_max[0], sp[0])),
            max(-rate_max[1], min(rate_max[1], sp[1])),
            max(-rate_max[2], min(rate_max[2], sp[2])))


class RateControl:
    """PX4 rate controller (one instance per vehicle, three axes)."""

    I_REDUCTION_RATE = math.radians(400.0)  # the integrator's gain shrinks for errors of this size (rad/s)

    def __init__(self) -> None:
        self.P = [0.15, 0.15, 0.2]
        self.I = [0.2, 0.2, 0.1]
        self.D = [0.003, 0.003, 0.0]
        self.FF = [0.0, 0.0, 0.0]
        self.K = [1.0, 1.0, 1.0]
        self.lim = [0.3, 0.3, 0.3]
        self.integral = [0.0, 0.0, 0.0]
        self.sat_pos = [False, False, False]
        self.sat_neg = [False, False, False]

    def set_gains(self, params: object) -> None:
        get = params.get  # type: ignore[attr-defined]
        for i, ax in enumerate(("ROLL", "PITCH", "YAW")):
            self.P[i] = get(f"MC_{ax}RATE_P")
            self.I[i] = get(f"MC_{ax}RATE_I")
            self.D[i] = get(f"MC_{ax}RATE_D")
            self.FF[i] = get(f"MC_{ax}RATE_FF")
            self.K[i] = get(f"MC_{ax}RATE_K")
        self.lim = [get("MC_RR_INT_LIM"), get("MC_PR_INT_LIM"), get("MC_YR_INT_LIM")]

    def reset(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def set_saturation(self, pos: Sequence[bool], neg: Sequence[bool]) -> None:
        self.sat_pos = list(pos)
        self.sat_neg = list(neg)

    def update(self, rate: Sequence[float], rate_sp: Sequence[float], accel: Sequence[float], dt: float,
               landed: bool) -> tuple[float, float, float]:
        return rate_control(rate, rate_sp, accel, dt, landed, self.P, self.I, self.D, self.FF, self.K, self.lim,
                            self.integral, self.sat_pos, self.sat_neg)


I_REDUCTION_RATE = RateControl.I_REDUCTION_RATE


@law
def rate_control(rate: Sequence[float], rate_sp: Sequence[float], accel: Sequence[float], dt: float, landed: bool,
                 P: Sequence[float], Ki: Sequence[float], D: Sequence[float], FF: Sequence[float],
                 K: Sequence[float], lim: Sequence[float], integral: Any, sat_pos: Sequence[bool],
                 sat_neg: Sequence[bool]) -> tuple[float, float, float]:
    """PX4's rate controller for the three axes (``rate_control.cpp``); ``integral`` is updated in place.

    PX4 scales P, I and D by K once, in MulticopterRateControl::parameters_updated() (rate_k.emult(P/I/D));
    rate_control.cpp then adds the integrator as it stands, which already holds K * I: tau = K P e + int -
    K D w_dot + FF sp (docs/design/px4_core.md 2.1). A NaN setpoint means no error on that axis."""
    t0 = t1 = t2 = 0.0
    for i in range(3):
        sp = rate_sp[i] if math.isfinite(rate_sp[i]) else rate[i]
        e = sp - rate[i]
        k = K[i]
        tau = k * (P[i] * e - D[i] * accel[i]) + integral[i] + FF[i] * sp
        tau = tau if math.isfinite(tau) else 0.0
        if i == 0:
            t0 = tau
        elif i == 1:
            t1 = tau
        else:
            t2 = tau
        if not landed:
            ei = e
            if sat_pos[i]:
                ei = min(ei, 0.0)
            if sat_neg[i]:
                ei = max(ei, 0.0)
            f = max(0.0, 1.0 - (ei / I_REDUCTION_RATE) ** 2)
            v = integral[i] + f * k * Ki[i] * ei * dt
            if math.isfinite(v):
                integral[i] = max(-lim[i], min(lim[i], v))
    return (t0, t1, t2)


class Mixer:
    """Normalized quad-X allocation with PX4's sequential desaturation (airmode 0)."""

    def __init__(self, vehicle: VehicleModel) -> None:
        from companion.control.allocation import px4_normalized_mix

        rs = vehicle.rotors
        n = len(rs.rotors)
        B = np.zeros((4, n))  # effectiveness per unit thrust in FLU (for the saturation flags)
        for i, r in enumerate(rs.rotors):
            B[0, i] = r.position_m[1]
            B[1, i] = -r.position_m[0]
            B[2, i] = r.yaw_sign * rs.yaw_moment_per_thrust_m
            B[3, i] = 1.0
        mix = np.array(px4_normalized_mix(vehicle))
        self.mix = mix.tolist()
        self.n = n
        self._cols = [[self.mix[i][j] for i in range(n)] for j in range(4)]
        self._neg_t = [-c for c in self._cols[3]]
        self._hi = [1.0] * n
        self._hi_yaw = [1.15] * n
        # normalized effectiveness: control (roll, pitch, yaw, thrust) realized by motor outputs u
        self._Bn = np.linalg.pinv(mix).tolist()
        self.thr_fac = rs.thr_mdl_fac
        # physical torque [N*m] of a unit normalized torque command, for logs and the companion
        self.B = B
        self.max_thrust_n = rs.max_thrust_n

    def allocate(self, torque: Sequence[float], thrust: float) -> tuple[list[float], list[bool], list[bool]]:
        """Relative motor thrusts in [0, 1] for normalized torque (FLU) and collective thrust,
        plus the per-axis saturation flags the rate controller's anti-windup needs
        (the sign of control_setpoint - allocated_control, as PX4's control_allocator_status)."""
        out = [0.0] * self.n
        sat_pos = [False, False, False]
        sat_neg = [False, False, False]
        c_r, c_p, c_y, c_t = self._cols
        mix_allocate(torque[0], torque[1], torque[2], thrust, c_r, c_p, c_y, c_t, self._neg_t, self._hi,
                     self._hi_yaw, self._Bn, out, sat_pos, sat_neg)
        return out, sat_pos, sat_neg

    def signal(self, rel_thrust: float) -> float:
        """THR_MDL_FAC inverse (PX4 output driver): motor signal for a relative thrust."""
        return thrust_model_signal(rel_thrust, self.thr_fac)


@law
def thrust_model_signal(rel_thrust: float, k: float) -> float:
    """THR_MDL_FAC inverse (PX4 output driver): the motor signal u whose thrust k u^2 + (1 - k) u is
    ``rel_thrust`` (clipped to [0, 1])."""
    y = min(max(rel_thrust, 0.0), 1.0)
    if k <= 1e-9:
        return y
    b = 1.0 - k
    return -b / (2.0 * k) + math.sqrt(b * b / (4.0 * k * k) + y / k)


@law
def mix_allocate(tr: float, tp: float, ty: float, thrust: float, c_r: Sequence[float], c_p: Sequence[float],
                 c_y: Sequence[float], c_t: Sequence[float], neg_t: Sequence[float], hi: Sequence[float],
                 hi_yaw: Sequence[float], Bn: Any, out: Any, sat_pos: Any, sat_neg: Any) -> None:
    """PX4's multirotor allocation with sequential desaturation (airmode 0, ``ActuatorEffectivenessMultirotor``
    mixAirmodeDisabled): roll/pitch/thrust, thrust reduce-only, roll, pitch, then yaw with 15 % headroom
    at the top and thrust reduce-only again; clipped to [0, 1] into ``out``; the saturation flags from
    the torque the clipped outputs realize (Bn: the normalized effectiveness rows)."""
    n = len(out)
    for i in range(n):
        out[i] = c_r[i] * tr + c_p[i] * tp + c_t[i] * thrust
    if min(out) < 0.0 or max(out) > 1.0:
        desaturate(out, neg_t, hi, True)  # only lower thrust
        desaturate(out, c_r, hi, False)
        desaturate(out, c_p, hi, False)
    for i in range(n):
        out[i] += c_y[i] * ty
    if min(out) < 0.0 or max(out) > 1.0:
        desaturate(out, c_y, hi_yaw, False)
        desaturate(out, neg_t, hi, True)
    for i in range(n):
        x = out[i]
        out[i] = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    # ControlAllocator::publish_control_allocator_status: no axis is saturated while the unallocated
    # torque's squared norm is under 1e-6; past it, the sign of each axis' part beyond FLT_EPSILON
    u0 = u1 = u2 = 0.0
    for r in range(3):
        want = tr if r == 0 else (tp if r == 1 else ty)
        row = Bn[r]
        un = want - (row[0] * out[0] + row[1] * out[1] + row[2] * out[2] + row[3] * out[3])
        if r == 0:
            u0 = un
        elif r == 1:
            u1 = un
        else:
            u2 = un
    achieved = u0 * u0 + u1 * u1 + u2 * u2 < 1e-6
    for r in range(3):
        un = u0 if r == 0 else (u1 if r == 1 else u2)
        sat_pos[r] = not achieved and un > FLT_EPSILON
        sat_neg[r] = not achieved and un < -FLT_EPSILON


GYRO_STATE = 18  # gyro_filter_step's state: see its docstring


def butterworth_lowpass(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of PX4's ``math::LowPassFilter2p::set_cutoff_frequency``
    (src/lib/mathlib/math/filter/LowPassFilter2p.hpp): a 2nd-order Butterworth by the bilinear transform
    with pre-warping; a cutoff <= 0 or at or above half the sample rate disables it (passes the input)."""
    if not (sample_hz > 0.0 and cutoff_hz > 0.0 and cutoff_hz < sample_hz / 2.0):
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    fc = max(cutoff_hz, sample_hz * 0.001)
    ohm = math.tan(math.pi / (sample_hz / fc))
    c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c)


def alpha_lowpass(sample_hz: float, cutoff_hz: float) -> float:
    """The per-sample gain of PX4's ``AlphaFilter::setCutoffFreq`` (alpha = dt / (tau + dt), tau =
    1 / (2 pi f_c)); 1 (no filtering) where PX4's ResetFilters calls ``setAlpha(1)``."""
    if not (sample_hz > 0.0 and cutoff_hz > 0.0 and cutoff_hz < sample_hz / 2.0):
        return 1.0
    dt = 1.0 / sample_hz
    return dt / (1.0 / (2.0 * math.pi * cutoff_hz) + dt)


def rate_loop_period_steps(gyro_ratemax_hz: float, dt: float) -> int:
    """Gyro samples per rate-loop run: PX4's ``VehicleAngularVelocity::UpdateSampleRate`` takes
    roundf(configured interval / sample interval) samples per publication (IMU_GYRO_RATEMAX 400 Hz on
    a 1 kHz gyro: 3, so the loop runs at 333 Hz, as PX4 would on that gyro)."""
    if gyro_ratemax_hz <= 0.0 or dt <= 0.0:
        return 1
    return max(1, math.floor(1.0 / (gyro_ratemax_hz * dt) + 0.5))


def gyro_path_params(params: Any, dt: float) -> list[float]:
    """``gyro_filter_step``'s parameters for a gyro sampled every ``dt`` [s]: the Butterworth's five
    coefficients (IMU_GYRO_CUTOFF), the D-term filter's alpha (IMU_DGYRO_CUTOFF), the samples per
    rate-loop run (IMU_GYRO_RATEMAX) and the yaw torque low-pass time constant [s] (MC_YAW_TQ_CUTOFF,
    v1.16; 0: none, as in v1.15, which has no such parameter)."""
    fs = 1.0 / dt
    b = butterworth_lowpass(fs, params.get("IMU_GYRO_CUTOFF"))
    alpha = alpha_lowpass(fs, params.get("IMU_DGYRO_CUTOFF"))
    n = rate_loop_period_steps(params.get("IMU_GYRO_RATEMAX"), dt)
    fc_yaw = params.get("MC_YAW_TQ_CUTOFF") if "MC_YAW_TQ_CUTOFF" in params else 0.0
    yaw_tc = 1.0 / (2.0 * math.pi * fc_yaw) if fc_yaw > 0.0 else 0.0
    return [b[0], b[1], b[2], b[3], b[4], alpha, float(n), yaw_tc]


@law
def gyro_filter_step(G: Any, GP: Any, w: Any, dt: float) -> None:
    """One raw gyro sample through PX4's ``VehicleAngularVelocity`` (FilterAngularVelocity,
    FilterAngularAcceleration): the 2nd-order Butterworth low-pass (direct form II, as
    ``LowPassFilter2p::apply``), then the derivative of the filtered rate through the first-order
    ``AlphaFilter`` of IMU_DGYRO_CUTOFF (the parameter text says Butterworth; the code, v1.14 on, is an
    AlphaFilter). ``G``: delay elements 1 (0:3) and 2 (3:6), filtered rate (6:9), previous filtered rate
    (9:12), filtered angular acceleration (12:15), initialised (15), rate-loop phase (16), yaw torque
    low-pass output (17). The first sample resets the filters to it (``ResetFilters``)."""
    b0, b1, b2, a1, a2, alpha = GP[0], GP[1], GP[2], GP[3], GP[4], GP[5]
    if G[15] == 0.0:
        for i in range(3):
            d = w[i] / (1.0 + a1 + a2)
            G[i], G[3 + i], G[6 + i], G[9 + i], G[12 + i] = d, d, w[i], w[i], 0.0
        G[15] = 1.0
        return
    for i in range(3):
        d0 = w[i] - G[i] * a1 - G[3 + i] * a2
        if not math.isfinite(d0):
            d0 = w[i]
        y = d0 * b0 + G[i] * b1 + G[3 + i] * b2
        G[3 + i], G[i] = G[i], d0
        raw = (y - G[9 + i]) / dt if dt > 0.0 else 0.0
        G[9 + i], G[6 + i] = y, y
        G[12 + i] += alpha * (raw - G[12 + i])


@law
def rate_loop_due(G: Any, GP: Any) -> bool:
    """True on the gyro samples that publish (every GP[6]-th, from the first): the rate loop runs then."""
    k = G[16]
    due = k == 0.0
    k += 1.0
    G[16] = 0.0 if k >= GP[6] else k
    return due


@law
def yaw_torque_lowpass(G: Any, yaw_torque: float, dt: float, tc: float) -> float:
    """v1.16's ``_output_lpf_yaw.update(torque_setpoint(2), dt)`` in ``MulticopterRateControl::Run``
    (MC_YAW_TQ_CUTOFF, an AlphaFilter with alpha = dt / (tc + dt)); ``tc`` 0 passes it (v1.15)."""
    if tc <= 0.0:
        G[17] = yaw_torque
        return yaw_torque
    G[17] += dt / (tc + dt) * (yaw_torque - G[17])
    return G[17]


class LandDetector:
    """PX4's multicopter land detector, reduced to what the SITL needs (docs/design/px4_core.md 6.1). State
    ``L``: landed, maybe landed, ground contact (1.0 / 0.0), then their three hysteresis timers [s];
    the update is the law ``land_detector_update``, which the compiled rates-path kernel calls too."""

    def __init__(self) -> None:
        self.L = [1.0, 1.0, 1.0, 0.0, 0.0, 0.0]
        self.P = (0.5, 0.08, 0.5, 1.5, math.radians(20.0), 1.0 / 3.0)  # PX4 defaults until set_params

    @property
    def landed(self) -> bool:
        return self.L[0] != 0.0

    @landed.setter
    def landed(self, value: bool) -> None:
        self.L[0] = 1.0 if value else 0.0

    @property
    def maybe_landed(self) -> bool:
        return self.L[1] != 0.0

    @maybe_landed.setter
    def maybe_landed(self, value: bool) -> None:
        self.L[1] = 1.0 if value else 0.0

    @property
    def ground_contact(self) -> bool:
        return self.L[2] != 0.0

    @ground_contact.setter
    def ground_contact(self, value: bool) -> None:
        self.L[2] = 1.0 if value else 0.0

    def set_params(self, params: object) -> None:
        get = params.get  # type: ignore[attr-defined]
        self.P = (float(get("MPC_THR_HOVER")), float(get("MPC_THR_MIN")), float(get("LNDMC_Z_VEL_MAX")),
                  float(get("LNDMC_XY_VEL_MAX")), math.radians(get("LNDMC_ROT_MAX")), get("LNDMC_TRIG_TIME") / 3.0)

    def update(self, armed: bool, vz: float, vxy: float, rate_xy: float, thrust: float, climb_ctrl: bool,
               dt: float) -> None:
        land_detector_update(self.L, self.P, armed, vz, vxy, rate_xy, thrust, climb_ctrl, dt)


@law
def land_detector_update(L: Any, P: Any, armed: bool, vz: float, vxy: float, rate_xy: float, thrust: float,
                         climb_ctrl: bool, dt: float) -> None:
    """One update of ``LandDetector.L``; ``P``: MPC_THR_HOVER, MPC_THR_MIN, LNDMC_Z_VEL_MAX,
    LNDMC_XY_VEL_MAX, LNDMC_ROT_MAX [rad/s], a third of LNDMC_TRIG_TIME [s]."""
    if not armed:
        L[0], L[1], L[2], L[3], L[4], L[5] = 1.0, 1.0, 1.0, 0.0, 0.0, 0.0
        return
    hover, tmin, zmax, xymax, rot_max, stage = P
    widen = 2.5 if L[1] != 0.0 else 1.0
    low_thr = thrust <= tmin + (hover - tmin) * 0.3
    gc = low_thr and abs(vz) <= zmax * widen and vxy <= xymax
    if not gc and L[2] == 0.0 and L[1] == 0.0 and L[0] == 0.0:
        L[3], L[4], L[5] = 0.0, 0.0, 0.0  # what the full update would do here
        return  # flying: nothing else to update (the common case)
    ml_thr = thrust <= (tmin + (hover - tmin) * 0.1 if climb_ctrl else 0.08 + 0.01)
    hysteresis(L, gc, 2, 3, stage, dt)
    # MulticopterLandDetector::_get_maybe_landed_state: the ground contact's hysteresis state, not the raw test
    ml = L[2] != 0.0 and ml_thr and rate_xy <= rot_max * widen
    hysteresis(L, ml, 1, 4, stage, dt)
    hysteresis(L, L[1] != 0.0, 0, 5, stage, dt)


@law
def hysteresis(L: Any, want: bool, i_state: int, i_timer: int, delay: float, dt: float) -> None:
    """L[i_state]: false -> true after ``delay`` [s] of wanting it (timer L[i_timer]); true -> false at once."""
    if not want:
        L[i_state], L[i_timer] = 0.0, 0.0
    elif L[i_state] != 0.0:
        L[i_timer] = 0.0
    else:
        timer = L[i_timer] + dt
        if timer >= delay:
            L[i_state], L[i_timer] = 1.0, 0.0
        else:
            L[i_timer] = timer
