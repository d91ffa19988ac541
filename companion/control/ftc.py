"""The proposed fault-tolerant controller and the NTSM baseline (CONTROL_SPEC sections 2, 3.2).

Back-stepping cascade, per control tick (spec 2.5, forward Euler at the tick dt):

1. position ESO (Eq. 37) with the previous tick's *applied* thrust and the current R b3;
2. position NTSM: e3 = p - p_d, e4 = v - v_d, s_p = e3 + gamma^-1 sig^mu(e4) (Eq. 36),
   v_p = p_d_ddot + g b3 - gamma mu^-1 sig^(2-mu)(e4) - b1 s_p - b2 sig^lambda(s_p) - z3p,
   u_p = (m v_p - b1_hat R b3) / rho1_hat (Variant B, Eq. 40) or the 3-vector Variant A,
   then the adaptive step (Eqs. 38-39) with projection;
3. U1 = u_p . R b3, (phi_d, theta_d) from u_p (Eqs. 41-45), then the command filter (spec 2.4);
4. attitude ESO (Eqs. 30-31) with the previous applied torques; attitude NTSM (Eqs. 20, 32)
   u_a = (J v_a - u_ba_hat) / rho_a_hat; adaptive step (Eqs. 28-29) with projection.

With ``adaptive`` and ``eso`` off (``ntsm.toml``) this is the NTSM baseline: rho_hat = 1,
u_b_hat = 0, z3 = 0. Errors are e = actual - desired (spec 5.2 item 10).

Our additions (all off in the paper gain sets): leakage -k_l (rho_hat - 1) and -k_l u_b_hat, a
dead zone that freezes adaptation while |s_i| is small (spec 5.3), and ``[attitude] inertia =
"composite"``: J is the body's with the arm hanging instead of the body's alone (Eq. 4), for arms
that carry much of the vehicle's inertia.

Every estimate is readable after each step: ``rho_hat``, ``b_hat`` (U1..U4), ``eso_position`` and
``eso_attitude`` (z1, z2, z3 per axis), ``s_position``, ``s_attitude``.
"""

from __future__ import annotations

import math

from companion.control.common import (
    ControlOutput,
    Measurement,
    advance_command_filter,
    eso_step,
    extract_thrust_attitude,
    wrap_pi,
)
from companion.control.gains import FtcGains
from companion.trajectory import Reference
from companion.vehicle import VehicleModel


class BacksteppingNtsmController:
    def __init__(self, gains: FtcGains, vehicle: VehicleModel) -> None:
        if gains.needs_vehicle:
            raise ValueError(f"{gains.source}: gains not yet derived for a vehicle (make_controller does it)")
        self.gains = gains
        self.name = gains.name
        self.m = vehicle.total_mass_kg
        self.g = vehicle.gravity_m_s2
        self.J = (vehicle.composite_inertia_diag_kg_m2() if gains.attitude_inertia == "composite"
                  else vehicle.inertia_diag_kg_m2)
        Ixx, Iyy, Izz = self.J
        # f1(x2) coefficients of spec Eq. (4)
        self._f1c = ((Iyy - Izz) / Ixx, (Izz - Ixx) / Iyy, (Ixx - Iyy) / Izz)
        self.adaptive = gains.adaptive
        self.use_eso = gains.eso
        self.variant = gains.position_adaptation.variant
        self.tilt_max = math.radians(gains.tilt_max_deg)
        self.yaw_from_measurement = gains.extraction_yaw == "measured"
        self._wf = gains.filter_omega_rad_s
        self._wf2 = gains.filter_omega_rad_s**2
        self._2zw = 2.0 * gains.filter_zeta * gains.filter_omega_rad_s
        pe, ae = gains.position_eso, gains.attitude_eso
        self._eso_p = (pe.kappa1, pe.kappa2, pe.kappa3, pe.zeta1, pe.zeta2, pe.v,
                       pe.v ** (1.0 - pe.zeta1), pe.v ** (1.0 - pe.zeta2))
        self.thrust_axis = pe.form == "thrust_axis"
        self._eso_a = (ae.kappa1, ae.kappa2, ae.kappa3, ae.zeta1, ae.zeta2, ae.v,
                       ae.v ** (1.0 - ae.zeta1), ae.v ** (1.0 - ae.zeta2))
        # per axis (mu, gamma, lambda, b1, b2, mu / gamma, gamma / mu, mu - 1, 2 - mu): the NTSM laws'
        # constants looked up once (the same values and operations as reading the gain tables each step)
        self._ntsm_p = _ntsm_axes(gains.position)
        self._ntsm_a = _ntsm_axes(gains.attitude)
        self.reset()

    def reset(self) -> None:
        """Back to the initial estimates: rho_hat = 1, b_hat = 0, ESOs re-seeded at the next step."""
        self.rho_hat = [1.0, 1.0, 1.0, 1.0]  # U1 (Variant B), U2, U3, U4
        self.b_hat = [0.0, 0.0, 0.0, 0.0]
        self.rho_p = [1.0, 1.0, 1.0]  # Variant A: per world axis
        self.b_p = [0.0, 0.0, 0.0]
        self.eso_position = [[0.0, 0.0, 0.0] for _ in range(3)]  # [axis] -> [z1, z2, z3]
        self.ta_z1 = [0.0, 0.0, 0.0]  # thrust-axis ESO (spec 2.6.1): position, velocity estimates
        self.ta_z2 = [0.0, 0.0, 0.0]
        self.dT_hat = 0.0  # thrust error along b3 [N], negative after a loss
        self.eso_attitude = [[0.0, 0.0, 0.0] for _ in range(3)]
        self.s_position = [0.0, 0.0, 0.0]
        self.s_attitude = [0.0, 0.0, 0.0]
        self.applied = [self.m * self.g, 0.0, 0.0, 0.0]
        self.produced = [self.m * self.g, 0.0, 0.0, 0.0]  # applied, through the actuator lag model
        self._xi = [0.0, 0.0]
        self._xi_dot = [0.0, 0.0]
        self._started = False  # ESOs and the command filter start from the first measurement

    def note_applied(self, u: tuple[float, float, float, float] | list[float]) -> None:
        """The input actually applied after saturation/allocation (fed to the ESOs, spec 5.2.3)."""
        self.applied = [u[0], u[1], u[2], u[3]]

    actuator_time_constant_s = 0.0

    def set_actuator_model(self, time_constant_s: float) -> None:
        """First-order actuator (motor) lag the ESOs and adaptive laws should assume between the
        applied input and the force it produces. 0 (default, the paper's setting): instant."""
        if not (time_constant_s >= 0.0 and math.isfinite(time_constant_s)):
            raise ValueError(f"actuator time constant must be >= 0 s, got {time_constant_s}")
        self.actuator_time_constant_s = time_constant_s

    # ------------------------------------------------------------------------------------------

    def step(self, meas: Measurement, ref: Reference, dt: float) -> ControlOutput:
        U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot = self.position_stage(meas, ref, dt)
        ua = self.attitude_stage(meas, x1d, x1d_dot, x1d_ddot, dt)
        out = ControlOutput(U1, (ua[0], ua[1], ua[2]), (phi_d, theta_d, ref.yaw_rad))
        self.applied = [U1, ua[0], ua[1], ua[2]]  # until the shell says otherwise (note_applied)
        return out

    def position_stage(
        self, meas: Measurement, ref: Reference, dt: float
    ) -> tuple[float, float, float, tuple[float, float, float], tuple[float, float, float],
               tuple[float, float, float]]:
        """Steps 1-3 of spec 2.5: position ESO, NTSM and adaptation -> U1 [N] and the filtered
        desired attitude (x1d, x1d_dot, x1d_ddot). Also the position stage of the rates cascade."""
        m, g = self.m, self.g
        bz = meas.body_z
        pos, vel = meas.position_m, meas.velocity_m_s
        eta, x2 = meas.euler_rad, meas.euler_rates_rad_s
        first = not self._started
        if first:
            for i in range(3):
                self.eso_position[i] = [pos[i], vel[i], 0.0]
                self.eso_attitude[i] = [eta[i], x2[i], 0.0]
            self.ta_z1, self.ta_z2 = list(pos), list(vel)
            self._started = True
        use_eso, adaptive = self.use_eso, self.adaptive
        rho, bh = self.rho_hat, self.b_hat
        tau_act = self.actuator_time_constant_s
        if tau_act > 0.0:
            a = 1.0 - math.exp(-dt / tau_act)
            prod, app = self.produced, self.applied
            for i in range(4):
                prod[i] += a * (app[i] - prod[i])
            applied = prod
        else:
            applied = self.applied
        self._applied_now = applied
        varA = self.variant == "A"

        # 1. position ESO (previous applied thrust, current R b3)
        if use_eso and self.thrust_axis:
            self._thrust_axis_eso(pos, bz, rho[0] * applied[0], dt)
        elif use_eso:
            k1, k2, k3, z1e, z2e, v, v1, v2 = self._eso_p
            U1a = applied[0]
            for i in range(3):
                z = self.eso_position[i]
                if varA:
                    model = (self.rho_p[i] * U1a * bz[i] + self.b_p[i]) / m
                else:
                    model = (rho[0] * U1a + bh[0]) * bz[i] / m
                if i == 2:
                    model -= g
                eso_step(z, z[0] - pos[i], model, dt, k1[i], k2[i], k3[i], z1e, z2e, v, v1, v2)

        # 2. position NTSM -> u_p
        rp = ref.position_m
        rv = ref.velocity_m_s
        ra = ref.acceleration_m_s2
        up = [0.0, 0.0, 0.0]
        sp = self.s_position
        Np = [0.0, 0.0, 0.0]
        copysign = math.copysign
        eso_on = use_eso and not self.thrust_axis
        zp = self.eso_position
        for i in range(3):
            mu, gi, lam, b1, b2, mu_g, g_mu, mu_1, mu_2 = self._ntsm_p[i]
            e3 = pos[i] - rp[i]
            e4 = vel[i] - rv[i]
            ae4 = abs(e4)
            sig_mu = copysign(ae4**mu, e4) if e4 != 0.0 else 0.0
            s = e3 + sig_mu / gi
            sp[i] = s
            Np[i] = mu_g * ae4**mu_1
            sig_2mu = copysign(ae4**mu_2, e4) if e4 != 0.0 else 0.0
            sig_lam = copysign(abs(s) ** lam, s) if s != 0.0 else 0.0
            vp = ra[i] - g_mu * sig_2mu - b1 * s - b2 * sig_lam
            if i == 2:
                vp += g
            if eso_on:
                vp -= zp[i][2]
            up[i] = m * vp
        if self.thrust_axis:
            # the thrust error acts along b3: cancel it there; rho_hat1 (the estimator's collective
            # effectiveness, set by the companion after an alarm) scales what the rotors deliver
            dT = self.dT_hat if use_eso else 0.0
            for i in range(3):
                up[i] = (up[i] - dT * bz[i]) / rho[0]
        elif adaptive:
            if varA:
                for i in range(3):
                    up[i] = (up[i] - self.b_p[i]) / self.rho_p[i]
            else:
                for i in range(3):
                    up[i] = (up[i] - bh[0] * bz[i]) / rho[0]
            self._adapt_position(up, sp, Np, bz, dt)

        # 3. thrust and desired attitude, command filter
        yaw_x = meas.euler_rad[2] if self.yaw_from_measurement else ref.yaw_rad
        U1, phi_d, theta_d = extract_thrust_attitude(up[0], up[1], up[2], yaw_x, bz, 0.1 * m * g, self.tilt_max)
        xi, xid = self._xi, self._xi_dot
        if first:
            xi[0], xi[1] = phi_d, theta_d
        x1d = (xi[0], xi[1], ref.yaw_rad)
        x1d_dot = (xid[0], xid[1], ref.yaw_rate_rad_s)
        acc0 = self._wf2 * (phi_d - xi[0]) - self._2zw * xid[0]
        acc1 = self._wf2 * (theta_d - xi[1]) - self._2zw * xid[1]
        x1d_ddot = (acc0, acc1, 0.0)
        advance_command_filter(xi, xid, phi_d, theta_d, self._wf, self.gains.filter_zeta, dt)
        return U1, phi_d, theta_d, x1d, x1d_dot, x1d_ddot

    def _thrust_axis_eso(self, pos: tuple[float, float, float], bz: tuple[float, float, float],
                         thrust_n: float, dt: float) -> None:
        """CONTROL_SPEC 2.6.1: z1' = z2 - k1 e, z2' = (U1a + dT) b3 / m - g e_z - k2 fal(e),
        dT' = -m k3 fal(e . b3), with e = z1 - p; one scalar extended state, no world-frame one."""
        k1, k2, k3, z1e, z2e, v, v1, v2 = self._eso_p
        K1, K2, K3 = k1[0], k2[0], k3[0]
        z1, z2, m = self.ta_z1, self.ta_z2, self.m
        e = (z1[0] - pos[0], z1[1] - pos[1], z1[2] - pos[2])
        eT = e[0] * bz[0] + e[1] * bz[1] + e[2] * bz[2]
        f = (thrust_n + self.dT_hat) / m
        for i in range(3):
            ei = e[i]
            fe = ei**z1e if ei > v else (-((-ei) ** z1e) if ei < -v else ei / v1)
            acc = f * bz[i] - (self.g if i == 2 else 0.0)
            z1[i] += dt * (z2[i] - K1 * ei)
            z2[i] += dt * (acc - K2 * fe)
        feT = eT**z2e if eT > v else (-((-eT) ** z2e) if eT < -v else eT / v2)
        self.dT_hat -= dt * m * K3 * feT

    def attitude_stage(self, meas: Measurement, x1d: tuple[float, float, float],
                       x1d_dot: tuple[float, float, float], x1d_ddot: tuple[float, float, float],
                       dt: float) -> list[float]:
        """Step 4 of spec 2.5: attitude ESO, NTSM (Eq. 32) and adaptation -> body torques [N*m]."""
        eta, x2 = meas.euler_rad, meas.euler_rates_rad_s
        rho, bh = self.rho_hat, self.b_hat
        use_eso, adaptive = self.use_eso, self.adaptive
        applied = self._applied_now
        # 4. attitude ESO (previous applied torques), NTSM, adaptation
        J = self.J
        c = self._f1c
        f1 = (c[0] * x2[1] * x2[2], c[1] * x2[0] * x2[2], c[2] * x2[0] * x2[1])
        if use_eso:
            k1, k2, k3, z1e, z2e, v, v1, v2 = self._eso_a
            ap = applied
            for i in range(3):
                z = self.eso_attitude[i]
                model = f1[i] + (rho[i + 1] * ap[i + 1] + bh[i + 1]) / J[i]
                e = z[0] - eta[i]
                if i == 2:
                    e = wrap_pi(e)
                eso_step(z, e, model, dt, k1[i], k2[i], k3[i], z1e, z2e, v, v1, v2)
        ua = [0.0, 0.0, 0.0]
        sa = self.s_attitude
        Na = [0.0, 0.0, 0.0]
        copysign = math.copysign
        za = self.eso_attitude
        for i in range(3):
            mu, gi, lam, b1, b2, mu_g, g_mu, mu_1, mu_2 = self._ntsm_a[i]
            e1 = eta[i] - x1d[i]
            if i == 2:
                e1 = wrap_pi(e1)
            e2 = x2[i] - x1d_dot[i]
            ae2 = abs(e2)
            sig_mu = copysign(ae2**mu, e2) if e2 != 0.0 else 0.0
            s = e1 + sig_mu / gi
            sa[i] = s
            Na[i] = mu_g * ae2**mu_1
            sig_2mu = copysign(ae2**mu_2, e2) if e2 != 0.0 else 0.0
            sig_lam = copysign(abs(s) ** lam, s) if s != 0.0 else 0.0
            va = x1d_ddot[i] - f1[i] - g_mu * sig_2mu - b1 * s - b2 * sig_lam
            if use_eso:
                va -= za[i][2]
            u = J[i] * va
            if adaptive:
                u = (u - bh[i + 1]) / rho[i + 1]
            ua[i] = u
        if adaptive:
            self._adapt_attitude(ua, sa, Na, dt)
        return ua

    # -- adaptive laws with projection ---------------------------------------------------------

    def _adapt_position(self, up: list[float], sp: list[float], Np: list[float],
                        bz: tuple[float, float, float], dt: float) -> None:
        ad = self.gains.position_adaptation
        m = self.m
        dz = ad.dead_zone
        if self.variant == "A":
            for i in range(3):
                if abs(sp[i]) < dz:
                    continue
                drho = ad.delta * Np[i] * up[i] * sp[i] / m - ad.leakage * (self.rho_p[i] - 1.0)
                db = ad.sigma * Np[i] * sp[i] / m - ad.leakage * self.b_p[i]
                self.rho_p[i] = min(1.0, max(ad.rho_min, self.rho_p[i] + dt * drho))
                self.b_p[i] = min(ad.bias_max, max(-ad.bias_max, self.b_p[i] + dt * db))
            return
        if dz > 0.0 and math.sqrt(sp[0] ** 2 + sp[1] ** 2 + sp[2] ** 2) < dz:
            return
        U1c = up[0] * bz[0] + up[1] * bz[1] + up[2] * bz[2]
        sNb = sp[0] * Np[0] * bz[0] + sp[1] * Np[1] * bz[1] + sp[2] * Np[2] * bz[2]
        drho = ad.delta * sNb * U1c / m - ad.leakage * (self.rho_hat[0] - 1.0)
        db = ad.sigma * sNb / m - ad.leakage * self.b_hat[0]
        self.rho_hat[0] = min(1.0, max(ad.rho_min, self.rho_hat[0] + dt * drho))
        self.b_hat[0] = min(ad.bias_max, max(-ad.bias_max, self.b_hat[0] + dt * db))

    def _adapt_attitude(self, ua: list[float], sa: list[float], Na: list[float], dt: float) -> None:
        ad = self.gains.attitude_adaptation
        J = self.J
        for i in range(3):
            if abs(sa[i]) < ad.dead_zone:
                continue
            k = Na[i] * sa[i] / J[i]
            j = i + 1
            drho = ad.delta * k * ua[i] - ad.leakage * (self.rho_hat[j] - 1.0)
            db = ad.sigma * k - ad.leakage * self.b_hat[j]
            self.rho_hat[j] = min(1.0, max(ad.rho_min, self.rho_hat[j] + dt * drho))
            self.b_hat[j] = min(ad.bias_max, max(-ad.bias_max, self.b_hat[j] + dt * db))


def _ntsm_axes(g: object) -> tuple[tuple[float, ...], ...]:
    """(mu, gamma, lambda, b1, b2, mu / gamma, gamma / mu, mu - 1, 2 - mu) per axis of an NTSM stage."""
    out = []
    for i in range(3):
        mu, gi = g.mu[i], g.gamma[i]  # type: ignore[attr-defined]
        out.append((mu, gi, g.lam[i], g.b1[i], g.b2[i], mu / gi, gi / mu, mu - 1.0, 2.0 - mu))  # type: ignore[attr-defined]
    return tuple(out)
