"""The FTC's and NTSM's laws (docs/design/control.md sections 2, 2.6.1, 3.2) as plain functions of floats,
tuples and indexable state: ``BacksteppingNtsmController`` (ftc.py) calls them with its
lists, a compiled engine hands the same functions to numba (``companion.jit``) with arrays.

The constants come in tuples built once by the controller:
``C`` = (m, g, tilt_max, wf, wf^2, 2 zeta wf, zeta, actuator tau, yaw_from_measurement, use_eso,
adaptive, thrust_axis, variant A); ``EP``/``EA`` = the position/attitude ESO (k1(3), k2(3), k3(3),
zeta1, zeta2, v, v^(1-zeta1), v^(1-zeta2)); ``NP``/``NA`` = per axis (mu, gamma, lambda, b1, b2,
mu / gamma, gamma / mu, mu - 1, 2 - mu); ``AP``/``AA`` = adaptation (delta, sigma, leakage, dead zone,
rho_min, bias_max); ``J`` and ``F1`` (the f1(x2) coefficients of Eq. 4).

State (in place): rho(4) and b(4) hats (U1..U4), rho_p(3) / b_p(3) (Variant A), ``zp``/``za`` the
ESOs (3 x [z1, z2, z3]), ``z1``/``z2``/``dT`` the thrust-axis ESO (position, velocity, the scalar
thrust error), ``sp``/``sa`` the sliding variables, ``applied``/``produced`` the inputs, ``xi``/``xid``
the command filter, ``started`` (one flag: the ESOs start from the first measurement).
"""

from __future__ import annotations

import math
from typing import Any

from companion.control.common import advance_command_filter, eso_step, extract_thrust_attitude, wrap_pi
from companion.jit import law

V3 = tuple[float, float, float]


@law
def ftc_position_stage(C: Any, EP: Any, NP: Any, AP: Any, SCH: Any, pos: Any, vel: Any, eta: Any, x2: Any,
                       bz: Any, rp: Any, rv: Any, ra: Any, yaw_ref: float, yaw_rate_ref: float, yaw_meas: float,
                       dt: float, rho: Any, bh: Any, rho_p: Any, b_p: Any, zp: Any, za: Any, z1: Any, z2: Any, dT: Any,
                       sp: Any, applied: Any, produced: Any, xi: Any, xid: Any, started: Any, env: Any,
                       rate_load: float) -> tuple[float, float, float, V3, V3, V3]:
    """Steps 1-3 of docs/design/control.md 2.5: position ESO, NTSM and adaptation -> U1 [N], (phi_d, theta_d) and the
    filtered desired attitude (x1d, x1d_dot, x1d_ddot). ``SCH``/``env``/``rate_load``: the authority
    schedule's constants, envelope state and (rates path; < 0 on the torque path) load
    (``authority_scale``)."""
    m, g, tilt_max, wf, wf2, two_zw, zeta_f, tau_act, yaw_meas_on, use_eso, adaptive, thrust_axis, varA = C
    first = started[0] == 0.0
    if first:
        for i in range(3):
            zp[i][0], zp[i][1], zp[i][2] = pos[i], vel[i], 0.0
            za[i][0], za[i][1], za[i][2] = eta[i], x2[i], 0.0
            z1[i], z2[i] = pos[i], vel[i]
        started[0] = 1.0
    app = applied
    if tau_act > 0.0:
        a = 1.0 - math.exp(-dt / tau_act)
        for i in range(4):
            produced[i] += a * (applied[i] - produced[i])
        app = produced
    # 1. position ESO (previous applied thrust, current R b3)
    if use_eso and thrust_axis:
        thrust_axis_eso(EP, m, g, pos, bz, rho[0] * app[0], dt, z1, z2, dT)
    elif use_eso:
        k1, k2, k3, z1e, z2e, v, v1, v2 = EP
        U1a = app[0]
        for i in range(3):
            z = zp[i]
            if varA:
                model = (rho_p[i] * U1a * bz[i] + b_p[i]) / m
            else:
                model = (rho[0] * U1a + bh[0]) * bz[i] / m
            if i == 2:
                model -= g
            eso_step(z, z[0] - pos[i], model, dt, k1[i], k2[i], k3[i], z1e, z2e, v, v1, v2)
    # 2. position NTSM -> u_p, its feedback scaled by the authority schedule (1 when off)
    r = authority_scale(SCH, za, dt, env, rate_load)
    up0, up1, up2 = 0.0, 0.0, 0.0
    N0, N1, N2 = 0.0, 0.0, 0.0
    eso_on = use_eso and not thrust_axis
    for i in range(3):
        s, Ni, r1, r2, r3 = ntsm_surface(NP[i], pos[i] - rp[i], vel[i] - rv[i])
        sp[i] = s
        vp = ra[i] - r * (r1 + r2 + r3)
        if i == 2:
            vp += g
        if eso_on:
            vp -= zp[i][2] if i == 2 else r * zp[i][2]
        if i == 0:
            up0, N0 = m * vp, Ni
        elif i == 1:
            up1, N1 = m * vp, Ni
        else:
            up2, N2 = m * vp, Ni
    if thrust_axis:
        # the thrust error acts along b3: cancel it there; rho_hat1 (the estimator's collective
        # effectiveness, set by the companion after an alarm) scales what the rotors deliver
        d = dT[0] if use_eso else 0.0
        up0, up1, up2 = (up0 - d * bz[0]) / rho[0], (up1 - d * bz[1]) / rho[0], (up2 - d * bz[2]) / rho[0]
    elif adaptive:
        if varA:
            up0, up1, up2 = (up0 - b_p[0]) / rho_p[0], (up1 - b_p[1]) / rho_p[1], (up2 - b_p[2]) / rho_p[2]
        else:
            up0, up1, up2 = (up0 - bh[0] * bz[0]) / rho[0], (up1 - bh[0] * bz[1]) / rho[0], \
                (up2 - bh[0] * bz[2]) / rho[0]
        adapt_position(AP, m, varA, (up0, up1, up2), sp, (N0, N1, N2), bz, dt, rho, bh, rho_p, b_p)
    # 3. thrust and desired attitude, command filter
    yaw_x = yaw_meas if yaw_meas_on else yaw_ref
    U1, phi_d, theta_d = extract_thrust_attitude(up0, up1, up2, yaw_x, bz, 0.1 * m * g, tilt_max)
    if first:
        xi[0], xi[1] = phi_d, theta_d
    x1d = (xi[0], xi[1], yaw_ref)
    x1d_dot = (xid[0], xid[1], yaw_rate_ref)
    acc0 = wf2 * (phi_d - xi[0]) - two_zw * xid[0]
    acc1 = wf2 * (theta_d - xi[1]) - two_zw * xid[1]
    x1d_ddot = (acc0, acc1, 0.0)
    advance_command_filter(xi, xid, phi_d, theta_d, wf, zeta_f, dt)
    return U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot


@law
def authority_scale(SCH: Any, za: Any, dt: float, env: Any, rate_load: float) -> float:
    """The authority schedule's factor in (0, 1] on the position stage (ours; gains.AuthoritySchedule):
    max(min_scale, 1 - E)^k with E the decaying peak (envelope_time_s) of the load, the share of the
    vehicle's roll/pitch authority that is already taken:
    - torque path (``rate_load`` < 0): |z3| of the roll and pitch attitude ESO [rad/s^2] over A, the
      roll/pitch authority at hover [rad/s^2];
    - rates path (``rate_load`` >= 0, from the rates stage): the share of the roll/pitch rate demand
      that MC_*RATE_MAX clips away, max(0, 1 - 1/q) with q the demand over the limit.
    A heavy arm whose moment takes most of the torque leaves little to tilt with: the position stage
    then asks for less (slower, smaller tilts) instead of tilts the rotors cannot brake. ``env`` (E)
    is updated in place. SCH = (k, envelope time [s], min_scale, A); k = 0: 1, E untouched."""
    k, tau, rmin, authority = SCH[0], SCH[1], SCH[2], SCH[3]
    if k == 0.0:
        return 1.0
    if rate_load >= 0.0:
        load = rate_load
    else:
        load = max(abs(za[0][2]), abs(za[1][2])) / authority
    decayed = env[0] * math.exp(-dt / tau)
    env[0] = load if load > decayed else decayed
    x = 1.0 - env[0]
    return (x if x > rmin else rmin) ** k


@law
def ntsm_surface(N: Any, e: float, ed: float) -> tuple[float, float, float, float, float]:
    """One axis of the non-singular terminal sliding mode (Eqs. 20, 32, 36): with N = (mu, gamma,
    lambda, b1, b2, mu / gamma, gamma / mu, mu - 1, 2 - mu), the surface s = e + sig^mu(ed) / gamma,
    the adaptive laws' factor mu / gamma |ed|^(mu - 1), and the three terms the stage subtracts from its
    feed-forward, in this order: gamma / mu sig^(2 - mu)(ed), b1 s, b2 sig^lambda(s)."""
    mu, gi, lam, b1, b2, mu_g, g_mu, mu_1, mu_2 = N
    ae = abs(ed)
    sig_mu = math.copysign(ae**mu, ed) if ed != 0.0 else 0.0
    s = e + sig_mu / gi
    sig_2mu = math.copysign(ae**mu_2, ed) if ed != 0.0 else 0.0
    sig_lam = math.copysign(abs(s) ** lam, s) if s != 0.0 else 0.0
    return s, mu_g * ae**mu_1, g_mu * sig_2mu, b1 * s, b2 * sig_lam


@law
def thrust_axis_eso(EP: Any, m: float, g: float, pos: Any, bz: Any, thrust_n: float, dt: float, z1: Any, z2: Any,
                    dT: Any) -> None:
    """docs/design/control.md 2.6.1: z1' = z2 - k1 e, z2' = (U1a + dT) b3 / m - g e_z - k2 fal(e),
    dT' = -m k3 fal(e . b3), with e = z1 - p; one scalar extended state, no world-frame one."""
    k1, k2, k3, z1e, z2e, v, v1, v2 = EP
    K1, K2, K3 = k1[0], k2[0], k3[0]
    e0, e1, e2 = z1[0] - pos[0], z1[1] - pos[1], z1[2] - pos[2]
    eT = e0 * bz[0] + e1 * bz[1] + e2 * bz[2]
    f = (thrust_n + dT[0]) / m
    for i in range(3):
        ei = e0 if i == 0 else (e1 if i == 1 else e2)
        fe = ei**z1e if ei > v else (-((-ei) ** z1e) if ei < -v else ei / v1)
        acc = f * bz[i] - (g if i == 2 else 0.0)
        z1[i] += dt * (z2[i] - K1 * ei)
        z2[i] += dt * (acc - K2 * fe)
    feT = eT**z2e if eT > v else (-((-eT) ** z2e) if eT < -v else eT / v2)
    dT[0] -= dt * m * K3 * feT


@law
def ftc_attitude_stage(C: Any, EA: Any, NA: Any, AA: Any, J: Any, F1: Any, eta: Any, x2: Any, x1d: Any, x1d_dot: Any,
                       x1d_ddot: Any, dt: float, rho: Any, bh: Any, za: Any, sa: Any, applied: Any, produced: Any
                       ) -> V3:
    """Step 4 of docs/design/control.md 2.5: attitude ESO, NTSM (Eq. 32) and adaptation -> body torques [N*m]."""
    tau_act, use_eso, adaptive = C[7], C[9], C[10]
    app = produced if tau_act > 0.0 else applied
    f10 = F1[0] * x2[1] * x2[2]
    f11 = F1[1] * x2[0] * x2[2]
    f12 = F1[2] * x2[0] * x2[1]
    if use_eso:
        k1, k2, k3, z1e, z2e, v, v1, v2 = EA
        for i in range(3):
            z = za[i]
            f1i = f10 if i == 0 else (f11 if i == 1 else f12)
            model = f1i + (rho[i + 1] * app[i + 1] + bh[i + 1]) / J[i]
            e = z[0] - eta[i]
            if i == 2:
                e = wrap_pi(e)
            eso_step(z, e, model, dt, k1[i], k2[i], k3[i], z1e, z2e, v, v1, v2)
    u0, u1, u2 = 0.0, 0.0, 0.0
    N0, N1, N2 = 0.0, 0.0, 0.0
    for i in range(3):
        e1 = eta[i] - x1d[i]
        if i == 2:
            e1 = wrap_pi(e1)
        s, Ni, r1, r2, r3 = ntsm_surface(NA[i], e1, x2[i] - x1d_dot[i])
        sa[i] = s
        f1i = f10 if i == 0 else (f11 if i == 1 else f12)
        va = x1d_ddot[i] - f1i - r1 - r2 - r3
        if use_eso:
            va -= za[i][2]
        u = J[i] * va
        if adaptive:
            u = (u - bh[i + 1]) / rho[i + 1]
        if i == 0:
            u0, N0 = u, Ni
        elif i == 1:
            u1, N1 = u, Ni
        else:
            u2, N2 = u, Ni
    if adaptive:
        adapt_attitude(AA, J, (u0, u1, u2), sa, (N0, N1, N2), dt, rho, bh)
    return (u0, u1, u2)


@law
def adapt_position(AP: Any, m: float, varA: bool, up: Any, sp: Any, Np: Any, bz: Any, dt: float, rho: Any, bh: Any,
                   rho_p: Any, b_p: Any) -> None:
    """Eqs. 38-39 with projection (Variant A per world axis, Variant B on U1), leakage and a dead zone."""
    delta, sigma, leakage, dz, rho_min, bias_max = AP
    if varA:
        for i in range(3):
            if abs(sp[i]) < dz:
                continue
            drho = delta * Np[i] * up[i] * sp[i] / m - leakage * (rho_p[i] - 1.0)
            db = sigma * Np[i] * sp[i] / m - leakage * b_p[i]
            rho_p[i] = min(1.0, max(rho_min, rho_p[i] + dt * drho))
            b_p[i] = min(bias_max, max(-bias_max, b_p[i] + dt * db))
        return
    if dz > 0.0 and math.sqrt(sp[0] ** 2 + sp[1] ** 2 + sp[2] ** 2) < dz:
        return
    U1c = up[0] * bz[0] + up[1] * bz[1] + up[2] * bz[2]
    sNb = sp[0] * Np[0] * bz[0] + sp[1] * Np[1] * bz[1] + sp[2] * Np[2] * bz[2]
    drho = delta * sNb * U1c / m - leakage * (rho[0] - 1.0)
    db = sigma * sNb / m - leakage * bh[0]
    rho[0] = min(1.0, max(rho_min, rho[0] + dt * drho))
    bh[0] = min(bias_max, max(-bias_max, bh[0] + dt * db))


@law
def adapt_attitude(AA: Any, J: Any, ua: Any, sa: Any, Na: Any, dt: float, rho: Any, bh: Any) -> None:
    """Eqs. 28-29 with projection, leakage and a dead zone."""
    delta, sigma, leakage, dz, rho_min, bias_max = AA
    for i in range(3):
        if abs(sa[i]) < dz:
            continue
        k = Na[i] * sa[i] / J[i]
        j = i + 1
        drho = delta * k * ua[i] - leakage * (rho[j] - 1.0)
        db = sigma * k - leakage * bh[j]
        rho[j] = min(1.0, max(rho_min, rho[j] + dt * drho))
        bh[j] = min(bias_max, max(-bias_max, bh[j] + dt * db))
