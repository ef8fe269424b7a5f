"""The kernel before slack-event location (commit 9593863): the baseline of bench/bench_fmu.py.

A verbatim copy of ``deriv``, ``rk4_step`` and ``rk4_advance`` as they were before the
segments' regime switches (slack <-> taut) were located inside the RK4 sub-steps, with the
old tension law (``max(0, c(l - l0) + d*ldot_rel)``: a slack segment being stretched fast
pulls). Only for same-run benchmark ratios; the plant uses :mod:`fmu_tether.dynamics`.
"""
from __future__ import annotations

import math

import numba as nb

from .dynamics import L  # the layout with compiled offsets
from .dynamics import (_JIT, _add_torque, _momentum_flux, _normalise_quaternions, _rigid_body,
                       _rigid_gravity, _rigid_rates, deployed, winch_rate)


@nb.njit(**_JIT)
def deriv_legacy(t, y, p, u, n, dy, work):
    """Time derivative dy of state y at time t [s] under the inputs u (layout ``INPUT_NAMES``:
    ``F_act`` [N], ``v_reel`` [m/s]), n >= 1 beads. A pure function of (t, y, p, u): an
    integrator with event location can call it as it likes. ``work``: scratch, len >= 64.

    Variable length (Kim & Vadali 1995 style): the deployed length L is a state; n beads,
    segment unstretched length l0 = L/(n+1), bead mass rho_T*L/n. Paid-out tether leaves the
    spool with the station's velocity and passes from cell to cell (station -> bead 1 -> ...
    -> bead n; reversed when reeling in): mass flux Q_j = rho_T*dL/dt*(1 - j/n) from body j to
    j+1, carried at the upwind body's velocity, so bead j feels ``Q_{j-1}(v_{j-1} - v_j)``
    (pay-out) or ``|Q_j|(v_{j+1} - v_j)`` (reel-in), the station ``|Q_0|(v_1 - v_S)`` when
    reeling in (nothing when paying out: the tether leaves with its velocity). Total linear
    momentum changes only by gravity. Segment force ``EA*eps + D*deps`` with
    ``eps = l/l0 - 1``, ``deps = (dl/dt - l*dl0/dt/l0)/l0``.
    """
    nb_ = n + 2
    iv = L.off_v(n)
    iqs, iws, iqp, iwp, ii = L.off_q_s(n), L.off_w_s(n), L.off_q_p(n), L.off_w_p(n), L.off_int(n)
    idep, idsc = L.off_dep(n), L.off_dsc(n)
    mu = p[L.P_MU]
    F_act = u[L.U_F_ACT]
    EA, D, slack = p[L.P_EA], p[L.P_D], p[L.P_SLACK]
    Ld, Ldot, l0, m_b, M_S = deployed(y, p, n)
    brake = p[L.P_DEPLOYER] > 0.5
    released = y[idsc + L.DSC_RELEASED] > 0.5
    l0dot = Ldot / (n + 1)
    moving = Ldot != 0.0  # pay-out / reel-in terms (skipped at fixed length: the paper's case)
    inv_l0 = 1.0 / l0
    l0rate = l0dot * inv_l0
    R_S = work[0:9].reshape(3, 3)
    R_P = work[9:18].reshape(3, 3)
    att_S, vatt_S = work[18:21], work[21:24]
    att_P, vatt_P = work[24:27], work[27:30]
    F_S, F_P = work[30:33], work[33:36]  # tether force at the attachment points (N frame)
    tau_S, tau_P = work[36:39], work[39:42]
    G_S, G_P = work[42:45], work[45:48]  # gravity forces on the rigid bodies
    for k in range(30, 48):
        work[k] = 0.0
    _rigid_body(y, p, n, iqs, iws, 0, L.P_IS, L.P_AS, R_S, att_S, vatt_S)
    _rigid_body(y, p, n, iqp, iwp, n + 1, L.P_IP, L.P_AP, R_P, att_P, vatt_P)

    # velocities -> position rates
    for k in range(3 * nb_):
        dy[k] = y[iv + k]

    # tether segments and beads in one pass (n >= 1). Segment j runs from point A (station
    # attachment for j = 0, else bead j) to point B (bead j+1, or the payload attachment for
    # j = n) and pulls A towards B with F_j = f_j e_j; bead j feels F_j - F_{j-1} + gravity
    # + the momentum flux of the tether passing through it.
    c_seg = EA / l0
    d_seg = D / l0
    inv_mb = 1.0 / m_b
    rho = p[L.P_RHO]
    P_act = 0.0
    P_rest = 0.0  # non-conservative, non-actuator power of the segment forces
    P_l0 = 0.0  # rate of elastic energy removed by the growth of l0 (work at the exit)
    stretch = 0.0
    T_exit = 0.0
    ax, ay, az = att_S[0], att_S[1], att_S[2]
    avx, avy, avz = vatt_S[0], vatt_S[1], vatt_S[2]
    pfx, pfy, pfz = 0.0, 0.0, 0.0
    n_seg = n if released else n + 1
    F_par = 0.0 if brake else F_act  # winch force in parallel with segment 0 (not the brake's)
    for j in range(n + 1):
        if j == n:
            bx, by, bz = att_P[0], att_P[1], att_P[2]
            bvx, bvy, bvz = vatt_P[0], vatt_P[1], vatt_P[2]
        else:
            b = 3 * (j + 1)
            bx, by, bz = y[b], y[b + 1], y[b + 2]
            bvx, bvy, bvz = y[iv + b], y[iv + b + 1], y[iv + b + 2]
        dx, dyy, dz = bx - ax, by - ay, bz - az
        l = math.sqrt(dx * dx + dyy * dyy + dz * dz)
        inv_l = 1.0 / l
        ex, ey, ez = dx * inv_l, dyy * inv_l, dz * inv_l
        ldot = ex * (bvx - avx) + ey * (bvy - avy) + ez * (bvz - avz)
        f_el = c_seg * (l - l0)
        f = f_el + d_seg * (ldot - l * l0rate)
        if j == 0:
            f += F_par
        if slack > 0.5:
            if f < 0.0:
                f = 0.0
            if f_el < 0.0:
                f_el = 0.0
        if released and j == n:  # the capsule's segment is cut
            f = 0.0
            f_el = 0.0
        else:
            stretch += l - l0
        if j == 0:
            T_exit = f
        # power bookkeeping: total = elastic (conservative) + actuator + rest
        p_tot = -f * ldot
        p_act = 0.0
        if j == 0 and (slack <= 0.5 or f > 0.0):  # a slack segment carries no F_act
            p_act = -F_par * ldot
        P_act += p_act
        P_rest += p_tot + f_el * ldot - p_act
        if moving:
            P_l0 += f_el * (1.0 + 0.5 * (l - l0) * inv_l0) * l0dot
        fx, fy, fz = f * ex, f * ey, f * ez
        if j == 0:
            F_S[0] += fx
            F_S[1] += fy
            F_S[2] += fz
        else:
            b = 3 * j  # bead j: this segment pulls it forward, the previous one back
            x0, x1, x2 = y[b], y[b + 1], y[b + 2]
            r2 = x0 * x0 + x1 * x1 + x2 * x2
            k = -mu / (r2 * math.sqrt(r2))
            dy[iv + b] = (fx - pfx) * inv_mb + k * x0
            dy[iv + b + 1] = (fy - pfy) * inv_mb + k * x1
            dy[iv + b + 2] = (fz - pfz) * inv_mb + k * x2
        pfx, pfy, pfz = fx, fy, fz
        ax, ay, az = bx, by, bz
        avx, avy, avz = bvx, bvy, bvz
    F_P[0] -= pfx
    F_P[1] -= pfy
    F_P[2] -= pfz
    gS = work[48:51]  # momentum flux into the station (reel-in)
    gS[0] = gS[1] = gS[2] = 0.0
    P_mass = 0.0  # rate of mechanical energy change by mass transport (mixing, redistribution)
    if moving:
        P_mass = _momentum_flux(y, n, rho * Ldot, m_b, mu, dy, gS)

    # rigid bodies
    M_P = p[L.P_MP]
    _rigid_gravity(y, p, n, 0, L.P_IS, M_S, R_S, G_S, tau_S)
    _rigid_gravity(y, p, n, n + 1, L.P_IP, M_P, R_P, G_P, tau_P)
    _add_torque(R_S, att_S, L.P_AS, p, F_S, tau_S)
    _add_torque(R_P, att_P, L.P_AP, p, F_P, tau_P)
    bS, bP = iv, iv + 3 * (n + 1)
    for k in range(3):
        dy[bS + k] = (F_S[k] + G_S[k] + gS[k]) / M_S
        dy[bP + k] = (F_P[k] + G_P[k]) / M_P
    _rigid_rates(y, p, n, iqs, iws, L.P_IS, tau_S, dy)
    _rigid_rates(y, p, n, iqp, iwp, L.P_IP, tau_P, dy)

    # deployment: winch (dL/dt held at the commanded rate, see rk4_advance) or brake spool
    dy[idep] = Ldot
    dy[idep + 1] = 0.0
    if brake:
        # spool of effective mass m_spool: m_spool d2L/dt2 = T_exit - F_brake while slipping;
        # it sticks (rate 0) while T_exit <= F_brake and never turns backwards
        F_b = F_act if F_act > 0.0 else 0.0
        a = (T_exit - F_b) / p[L.P_MSPOOL]
        if Ldot <= 0.0 and a < 0.0:
            a = 0.0
        if Ld >= p[L.P_LMAX] and a > 0.0:
            a = 0.0
        dy[idep + 1] = a
    for k in range(L.N_DSC):
        dy[idsc + k] = 0.0

    # integrals: criteria and energy bookkeeping
    Om = p[L.P_OMEGA]
    ixP = 3 * (n + 1)
    XP0, XP1 = y[ixP], y[ixP + 1]
    VP0, VP1, VP2 = y[iv + ixP], y[iv + ixP + 1], y[iv + ixP + 2]
    # v_P - Omega e_Z x X_P
    rv0 = VP0 + Om * XP1
    rv1 = VP1 - Om * XP0
    E_kin_rel = 0.5 * M_P * (rv0 * rv0 + rv1 * rv1 + VP2 * VP2)
    W_T = 0.5 * (EA / (l0 * n_seg)) * stretch * stretch
    dd0, dd1, dd2 = y[ixP] - y[0], y[ixP + 1] - y[1], y[ixP + 2] - y[2]
    dv0, dv1, dv2 = VP0 - y[iv], VP1 - y[iv + 1], VP2 - y[iv + 2]
    d = math.sqrt(dd0 * dd0 + dd1 * dd1 + dd2 * dd2)
    ddot = (dd0 * dv0 + dd1 * dv1 + dd2 * dv2) / d
    dy[ii + L.INT_J_E] = E_kin_rel + W_T
    dy[ii + L.INT_J_L] = 0.5 * M_P * ddot * ddot + W_T
    dy[ii + L.INT_W_ACT] = P_act
    dy[ii + L.INT_W_DISS] = -P_rest
    dy[ii + L.INT_W_REEL] = P_l0
    dy[ii + L.INT_E_PAID] = P_mass


@nb.njit(**_JIT)
def rk4_step_legacy(t, y, p, u, n, dt, buf):
    """One classical RK4 step of length dt [s] from time t, in place. Returns False if the
    state became non-finite."""
    N = y.shape[0]
    k1, k2, k3, k4, yt = buf[0], buf[1], buf[2], buf[3], buf[4]
    work = buf[5]
    deriv_legacy(t, y, p, u, n, k1, work)
    for i in range(N):
        yt[i] = y[i] + 0.5 * dt * k1[i]
    deriv_legacy(t + 0.5 * dt, yt, p, u, n, k2, work)
    for i in range(N):
        yt[i] = y[i] + 0.5 * dt * k2[i]
    deriv_legacy(t + 0.5 * dt, yt, p, u, n, k3, work)
    for i in range(N):
        yt[i] = y[i] + dt * k3[i]
    deriv_legacy(t + dt, yt, p, u, n, k4, work)
    ok = True
    for i in range(N):
        y[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not math.isfinite(y[i]):
            ok = False
    return ok


@nb.njit(**_JIT)
def rk4_advance_legacy(y, p, u, n, h, nsub, buf, t0=0.0):
    """Advance y in place by nsub RK4 steps of h/nsub from time t0 [s] with the inputs u held.

    Winch (deployer 0): dL/dt is set to the commanded rate at the start (:func:`winch_rate`);
    when L reaches L_max (or L_min) inside a sub-step the sub-step is split at that instant
    (exact: dL/dt is constant) and the spool stops there: the tether's material stops leaving
    and the beads' motion loads it (the snap load comes from the tension law, not a clip).
    Brake (deployer 1): the spool rate is a state; it sticks at 0 (never reels in) and stops
    at L_max (located to first order in the sub-step).

    ``buf``: scratch of shape (6, len(y)) plus work, see :func:`make_buffers`. Returns 0 on
    success, 1 if the state became non-finite (y is then undefined: keep a copy to roll back).
    """
    idep = L.off_dep(n)
    brake = p[L.P_DEPLOYER] > 0.5
    L_max, L_min = p[L.P_LMAX], p[L.P_LMIN]
    if not brake:
        y[idep + 1] = winch_rate(y, p, u, n)
    dt = h / nsub
    t = t0
    for _ in range(nsub):
        Ldot = y[idep + 1]
        rem = dt
        if not brake and Ldot != 0.0:
            lim = L_max if Ldot > 0.0 else L_min
            t_hit = (lim - y[idep]) / Ldot
            if t_hit < dt:
                if t_hit > 0.0:
                    if not rk4_step_legacy(t, y, p, u, n, t_hit, buf):
                        return 1
                    _normalise_quaternions(y, n)
                    t += t_hit
                    rem = dt - t_hit
                y[idep] = lim
                y[idep + 1] = 0.0
        if not rk4_step_legacy(t, y, p, u, n, rem, buf):
            return 1
        t += rem
        if brake:
            if y[idep + 1] < 0.0:  # stick: the brake holds, the spool never turns backwards
                y[idep + 1] = 0.0
            if y[idep] >= L_max:  # the spool is empty: it stops
                y[idep] = L_max
                y[idep + 1] = 0.0
        _normalise_quaternions(y, n)
    return 0
