"""Equations of motion of the bead model (numba kernels on plain arrays).

Bodies in absolute ECI coordinates (paper, eq. 2.1): station S and payload P are rigid bodies
(CM position, attitude quaternion, body angular velocity), the n beads are point masses.
Segment j joins body j and j+1 (0 = station attachment point, n+1 = payload attachment
point); it carries ``T = EA_T*eps + D_T*deps (+ F_act for j = 0)``, clipped at zero when
``slack`` is on, with ``eps = (l - l0)/l0``.

Gravity: point-mass Earth; the rigid bodies get the second-order (gravity-gradient)
potential ``-(mu/2R^3)(tr I - 3 e.I.e)``, its torque *and* its (tiny) force, so that the
total energy :func:`mechanical_energy_work` is exactly what the equations conserve. With
``gravity = j2`` every body and bead also feels J2; with an atmosphere, drag acts on the
segments and on both bodies (:func:`deriv`).

State and parameter layouts: :mod:`fmu_tether.layout`.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from orbit.constants import R_EARTH  # the reference sphere of the altitudes [m]

from . import layout as _layout


def _compiled_layout(mod):
    """A module-like copy of :mod:`fmu_tether.layout` (plain data, no compiler) whose offset
    functions are numba-compiled, so the kernels can call them; numba resolves a module's
    attributes when it compiles."""
    import types

    m = types.ModuleType(mod.__name__ + "_njit")
    for k, v in vars(mod).items():
        if k.startswith("__"):
            continue
        if callable(v) and (k.startswith("off_") or k in ("n_bodies", "state_size")):
            v = nb.njit(cache=True)(v)
        setattr(m, k, v)
    return m


#: the layout with compiled offset functions (for the kernels; Python may use either)
L = _compiled_layout(_layout)

# output indices as module constants (numba folds them): O_l_S, O_dl_S, ...
for _name, _i in L.O.items():
    globals()["O_" + _name] = _i

_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
# Constant arguments to other kernels are written int(0), bool(False), ...: a bare literal makes
# numba compile the callee (and its whole call tree) once more for that literal value.


@nb.njit(**_JIT)
def quat_to_mat(q, R):
    """Rotation matrix (body -> N) of the unit quaternion q = (w, x, y, z), written into R."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@nb.njit(**_JIT)
def _rigid_body(y, p, n, iq, iw, ibody, iI, iA, R, att, vatt):
    """Attitude matrix, attachment point position and velocity of one rigid body."""
    quat_to_mat(y[iq:iq + 4], R)
    ix = 3 * ibody
    iv = L.off_v(n) + 3 * ibody
    a0, a1, a2 = p[iA], p[iA + 1], p[iA + 2]
    w0, w1, w2 = y[iw], y[iw + 1], y[iw + 2]
    # omega x a (body), then to N
    c0 = w1 * a2 - w2 * a1
    c1 = w2 * a0 - w0 * a2
    c2 = w0 * a1 - w1 * a0
    for k in range(3):
        att[k] = y[ix + k] + R[k, 0] * a0 + R[k, 1] * a1 + R[k, 2] * a2
        vatt[k] = y[iv + k] + R[k, 0] * c0 + R[k, 1] * c1 + R[k, 2] * c2


@nb.njit(**_JIT)
def _rigid_gravity(y, p, n, ibody, iI, M, R, F, tau):
    """Gravity on a rigid body to 2nd order: force (N frame) into F, torque (body) into tau."""
    mu = p[L.P_MU]
    ix = 3 * ibody
    X0, X1, X2 = y[ix], y[ix + 1], y[ix + 2]
    r2 = X0 * X0 + X1 * X1 + X2 * X2
    r = math.sqrt(r2)
    # position of the CM in body axes
    b0 = R[0, 0] * X0 + R[1, 0] * X1 + R[2, 0] * X2
    b1 = R[0, 1] * X0 + R[1, 1] * X1 + R[2, 1] * X2
    b2 = R[0, 2] * X0 + R[1, 2] * X1 + R[2, 2] * X2
    I0, I1, I2 = p[iI], p[iI + 1], p[iI + 2]
    Ib0, Ib1, Ib2 = I0 * b0, I1 * b1, I2 * b2
    trI = I0 + I1 + I2
    bIb = b0 * Ib0 + b1 * Ib1 + b2 * Ib2
    r5 = r2 * r2 * r
    r7 = r5 * r2
    # second-order force, body axes: (mu/2)(-3 trI b/r^5 - 6 I b/r^5 + 15 (b.I.b) b/r^7)
    g = 0.5 * mu
    f0 = g * (-3.0 * trI * b0 / r5 - 6.0 * Ib0 / r5 + 15.0 * bIb * b0 / r7)
    f1 = g * (-3.0 * trI * b1 / r5 - 6.0 * Ib1 / r5 + 15.0 * bIb * b1 / r7)
    f2 = g * (-3.0 * trI * b2 / r5 - 6.0 * Ib2 / r5 + 15.0 * bIb * b2 / r7)
    k = -mu * M / (r2 * r)
    for j in range(3):
        F[j] += k * y[ix + j] + R[j, 0] * f0 + R[j, 1] * f1 + R[j, 2] * f2
    # gravity-gradient torque 3 mu / r^5 (b x I b)
    s = 3.0 * mu / r5
    tau[0] += s * (b1 * Ib2 - b2 * Ib1)
    tau[1] += s * (b2 * Ib0 - b0 * Ib2)
    tau[2] += s * (b0 * Ib1 - b1 * Ib0)


@nb.njit(**_JIT)
def _rigid_rates(y, p, n, iq, iw, iI, tau, dy):
    """Quaternion kinematics and Euler's equations of one rigid body."""
    qw, qx, qy, qz = y[iq], y[iq + 1], y[iq + 2], y[iq + 3]
    w0, w1, w2 = y[iw], y[iw + 1], y[iw + 2]
    # dq = 0.5 q (x) (0, w)
    dy[iq] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dy[iq + 1] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dy[iq + 2] = 0.5 * (qw * w1 + qz * w0 - qx * w2)
    dy[iq + 3] = 0.5 * (qw * w2 + qx * w1 - qy * w0)
    I0, I1, I2 = p[iI], p[iI + 1], p[iI + 2]
    dy[iw] = (tau[0] - (w1 * I2 * w2 - w2 * I1 * w1)) / I0
    dy[iw + 1] = (tau[1] - (w2 * I0 * w0 - w0 * I2 * w2)) / I1
    dy[iw + 2] = (tau[2] - (w0 * I1 * w1 - w1 * I0 * w0)) / I2


@nb.njit(**_JIT)
def _add_torque(R, a, iA, p, F, tau):
    """Torque (body axes) of force F (N frame) at body point a: a x (R^T F)."""
    a0, a1, a2 = p[iA], p[iA + 1], p[iA + 2]
    fb0 = R[0, 0] * F[0] + R[1, 0] * F[1] + R[2, 0] * F[2]
    fb1 = R[0, 1] * F[0] + R[1, 1] * F[1] + R[2, 1] * F[2]
    fb2 = R[0, 2] * F[0] + R[1, 2] * F[1] + R[2, 2] * F[2]
    tau[0] += a1 * fb2 - a2 * fb1
    tau[1] += a2 * fb0 - a0 * fb2
    tau[2] += a0 * fb1 - a1 * fb0


@nb.njit(**_JIT)
def segment_force(l, ldot, l0, EA, D, F_add, slack):
    """Force carried by a segment of length l [m], rate ldot [m/s]: tension positive [N].
    With ``slack``: ``max(0, EA (l - l0)/l0 + D ldot/l0 + F_add)`` while l > l0, else 0."""
    f = EA * (l - l0) / l0 + D * ldot / l0 + F_add
    if slack > 0.5 and (l <= l0 or f < 0.0):  # a slack segment carries nothing, a taut one only pulls
        f = 0.0
    return f


@nb.njit(**_JIT)
def deployed(y, p, n):
    """(L [m], dL/dt [m/s], l0 = L/(n+1) [m], bead mass rho_T*L/n [kg], station mass [kg]) of
    state y. The station's mass includes the tether still on its spool:
    ``M_S(L) = M_S + rho_T*(L_T - L)`` (M_S is the mass at t = 0, L_T the length at t = 0)."""
    i = L.off_dep(n)
    Ld = y[i]
    return (Ld, y[i + 1], Ld / (n + 1), p[L.P_RHO] * Ld / n,
            p[L.P_MS] + p[L.P_RHO] * (p[L.P_LT] - Ld))


@nb.njit(**_JIT)
def _momentum_flux(y, n, Q0, m_b, mu, dy, gS):
    """Momentum flux of the tether passing from the station through the beads (mass flux
    Q_j = Q0*(1 - j/n) from body j to j+1 [kg/s], Q0 = rho_T*dL/dt, carried at the upwind
    body's velocity): adds it to the bead accelerations in dy, writes the station's share
    (reel-in only) into gS [N], and returns the rate of mechanical energy change by the mass
    transport [W], sum over the bodies of dm/dt (v^2/2 - mu/r) + v.F_flux."""
    iv = L.off_v(n)
    inv_mb = 1.0 / m_b
    dm_b = Q0 / n  # every bead's mass rate
    P_mass = 0.0
    for j in range(1, n + 1):
        b = 3 * j
        v0, v1, v2 = y[iv + b], y[iv + b + 1], y[iv + b + 2]
        if Q0 >= 0.0:
            q = Q0 * (1.0 - (j - 1) / n)  # from body j-1 (the station's CM for j = 1)
            ib = iv + b - 3
        else:
            q = -Q0 * (1.0 - j / n)  # from bead j+1 (none for j = n: q = 0)
            ib = iv + b + 3 if j < n else iv + b
        g0, g1, g2 = q * (y[ib] - v0), q * (y[ib + 1] - v1), q * (y[ib + 2] - v2)
        dy[iv + b] += g0 * inv_mb
        dy[iv + b + 1] += g1 * inv_mb
        dy[iv + b + 2] += g2 * inv_mb
        r = math.sqrt(y[b] * y[b] + y[b + 1] * y[b + 1] + y[b + 2] * y[b + 2])
        P_mass += dm_b * (0.5 * (v0 * v0 + v1 * v1 + v2 * v2) - mu / r) + v0 * g0 + v1 * g1 + v2 * g2
    vS0, vS1, vS2 = y[iv], y[iv + 1], y[iv + 2]
    if Q0 < 0.0:  # the station receives the tether at bead 1's velocity
        q = -Q0
        gS[0], gS[1], gS[2] = q * (y[iv + 3] - vS0), q * (y[iv + 4] - vS1), q * (y[iv + 5] - vS2)
    rS = math.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    P_mass += -Q0 * (0.5 * (vS0 * vS0 + vS1 * vS1 + vS2 * vS2) - mu / rS) + vS0 * gS[0] + vS1 * gS[1] + vS2 * gS[2]
    return P_mass


#: modes of :func:`deriv`
MODE_BILATERAL, MODE_STATE, MODE_FROZEN = 0, 1, 2
#: segment regimes (slack on): slack (l <= l0, carries nothing), pulling (l > l0, T = f > 0),
#: taut but unloading faster than it can pull (l > l0, f <= 0: carries nothing, keeps W_T)
REG_SLACK, REG_PULL, REG_UNLOAD = 0, 1, 2


@nb.njit(**_JIT)
def first_segment(y, n):
    """Index of the first segment still attached: 1 once the tether was cut at the deployer
    (``DSC_CUT``: segment 0, station to bead 1, carries nothing), else 0."""
    return 1 if y[L.off_dsc(n) + L.DSC_CUT] > 0.5 else 0


@nb.njit(**_JIT)
def _j2_accel(x0, x1, x2, r2, r, p):
    """J2 part of the gravitational acceleration at x [m] (|x|^2 = r2, |x| = r) [m/s^2]:
    ``-(3 mu J2 R^2 / 2 r^5) ((1 - 5 z^2/r^2) x + 2 z k)``, z = x.k, k the Earth's axis in N."""
    k0, k1, k2 = p[L.P_KN], p[L.P_KN + 1], p[L.P_KN + 2]
    z = x0 * k0 + x1 * k1 + x2 * k2
    c = -1.5 * p[L.P_MU] * p[L.P_J2R2] / (r2 * r2 * r)
    a = c * (1.0 - 5.0 * z * z / r2)
    b = 2.0 * c * z
    return a * x0 + b * k0, a * x1 + b * k1, a * x2 + b * k2


@nb.njit(**_JIT)
def _j2_potential(x0, x1, x2, p):
    """J2 part of the gravitational potential per unit mass at x [J/kg]:
    ``(mu J2 R^2 / 2 r^3) (3 z^2/r^2 - 1)``."""
    r2 = x0 * x0 + x1 * x1 + x2 * x2
    r = math.sqrt(r2)
    z = x0 * p[L.P_KN] + x1 * p[L.P_KN + 1] + x2 * p[L.P_KN + 2]
    return 0.5 * p[L.P_MU] * p[L.P_J2R2] / (r2 * r) * (3.0 * z * z / r2 - 1.0)


#: scratch of :func:`deriv` with an environment, after its first 64 cells, m = n + 2 cells
#: each: per point (station attachment 0, beads 1..n, capsule attachment n+1) position [m],
#: velocity [m/s] (one row per coordinate, for the vectorised segment pass), density
#: [kg/m^3] and the gravity (+ the drag, per unit bead mass) g [m/s^2]; per segment j (0..n)
#: its length l [m], unit vector e, length rate ldot [m/s], half its drag h [N] and the drag's
#: power [W]; per point its table coordinate and the density table's interval it was last in
#: (i + 1, 0: none) with that interval's node density and ln-step (:func:`_env_density`)
W_ENV = 64
#: cells of deriv's scratch below W_ENV: the densities held over a step (1.0) or to be evaluated
#: at the next call (0.0: a step's first evaluation, set by :func:`rk4_step` and
#: :func:`_deriv_state`), and the densities at the station's and capsule's CMs [kg/m^3]
W_HOLD, W_RHO_S, W_RHO_P, W_QSTAMP = 51, 52, 53, 54
(W_PX, W_PY, W_PZ, W_VX, W_VY, W_VZ, W_RHO, W_GX, W_GY, W_GZ,
 W_SL, W_SEX, W_SEY, W_SEZ, W_SLD, W_HX, W_HY, W_HZ, W_PW, W_Q, W_QI, W_QR, W_QD) = range(23)
N_W_ENV = 23

#: Taylor coefficients of exp(x) on a table interval (|x| <= 0.25: relative error < 4e-7)
_E2, _E3, _E4, _E5 = 1.0 / 2.0, 1.0 / 6.0, 1.0 / 24.0, 1.0 / 120.0


@nb.njit(**_JIT)
def _table_coordinate(rr, s2, e2, R_b, h0, idh):
    """Table coordinate q >= 0 (node units) of the point at radius rr [m] with geocentric
    sin^2(lat_c) = s2. Altitude above the WGS84 ellipsoid, ``h = r - b / sqrt(1 - e^2
    cos^2(lat_c))`` (the ellipsoid's radius at the point's geocentric latitude; within ~5 m of
    the geodetic height in low orbit), the square root as its binomial series to x^4, x = e^2
    cos^2(lat_c) <= e^2 (error < 2e-5 m); e2, R_b: the ellipsoid's e^2 and b [m], h0 [m], idh
    [1/m]: the table's first node and inverse spacing."""
    x = e2 * (1.0 - s2)
    Re = R_b * (1.0 + x * (0.5 + x * (0.375 + x * (0.3125 + x * 0.2734375))))
    q = (rr - Re - h0) * idh
    return q if q > 0.0 else 0.0


@nb.njit(**_JIT)
def _table_density(q, p):
    """Air density [kg/m^3] at table coordinate q >= 0 (:func:`_table_coordinate`): ln(rho)
    linear between the nodes (rho_i exp(w d_i), d_i = ln(rho_i+1/rho_i), w the fraction of the
    interval; the exp as its Taylor polynomial to w^5 d^5, |d_i| <= 0.25: relative error < 4e-7),
    above the last node continued with the top layer's slope; times ``density_scale``. The
    table: pairs (rho_i, d_i) from p[P_ATM_TABLE] (:func:`fmu_tether.environment.kernel_table`)."""
    t = L.P_ATM_TABLE
    i = int(q)
    nh = int(p[L.P_ATM_N])
    if i < nh - 1:
        x = (q - i) * p[t + 2 * i + 1]
        return p[L.P_RHO_SCALE] * p[t + 2 * i] * (1.0 + x * (1.0 + x * (_E2 + x * (_E3 + x * (_E4 + x * _E5)))))
    i = nh - 2
    return p[L.P_RHO_SCALE] * p[t + 2 * i] * math.exp((q - i) * p[t + 2 * i + 1])


@nb.njit(**_JIT)
def density(x0, x1, x2, r, p):
    """Air density [kg/m^3] at x [m] (|x| = r) of the tabulated atmosphere
    (:func:`_table_coordinate`, :func:`_table_density`); below the first node constant."""
    z = x0 * p[L.P_KN] + x1 * p[L.P_KN + 1] + x2 * p[L.P_KN + 2]
    q = _table_coordinate(r, z * z / (r * r), p[L.P_E2], p[L.P_RB], p[L.P_ATM_H0], 1.0 / p[L.P_ATM_DH])
    return _table_density(q, p)


@nb.njit(inline="always", **_JIT)
def _env_row(work, k, m):
    """Row k (W_PX ...) of the environment's scratch of :func:`deriv`, m = n + 2 cells."""
    return work[W_ENV + k * m:W_ENV + (k + 1) * m]


@nb.njit(inline="always", **_JIT)
def _env_rows(work, m):
    """The environment's scratch of :func:`deriv` as one 2-d view, rows W_PX ... of m = n + 2
    cells. Loops over many rows vectorise from a smaller n on through it than through a view
    per row (whose independence LLVM checks pair by pair at run time, so below n ~ 35 its
    scalar loop runs); loops over few rows are faster with row views (measured:
    ``bench/bench_kernel.py --profile``)."""
    return work[W_ENV:W_ENV + N_W_ENV * m].reshape((N_W_ENV, m))


@nb.njit(inline="always", **_JIT)
def _segment_geometry(ax, ay, az, avx, avy, avz, bx, by, bz, bvx, bvy, bvz):
    """Length l [m], unit vector e and length rate [m/s] of the segment from A to B [m, m/s]."""
    dx, dyy, dz = bx - ax, by - ay, bz - az
    l = math.sqrt(dx * dx + dyy * dyy + dz * dz)
    inv_l = 1.0 / l
    e0, e1, e2 = dx * inv_l, dyy * inv_l, dz * inv_l
    return l, e0, e1, e2, e0 * (bvx - avx) + e1 * (bvy - avy) + e2 * (bvz - avz)


@nb.njit(inline="always", **_JIT)
def _segment_drag(ax, ay, az, avx, avy, avz, bx, by, bz, bvx, bvy, bvz, e0, e1, e2, l, c, o0, o1, o2):
    """Cross-flow drag on the segment from A to B [m, m/s] (unit vector e, length l [m]):
    ``-1/2 rho Cd_T d_T l |w_n| w_n`` with w_n the component normal to the segment of its
    midpoint's velocity relative to the air (rotating at o = omega_E k [rad/s]); c = -1/4 rho
    Cd_T d_T [kg/m^2]. Returns half of it (each end's share) [N] and the power of both halves
    [W]."""
    x0, x1, x2 = 0.5 * (ax + bx), 0.5 * (ay + by), 0.5 * (az + bz)
    w0 = 0.5 * (avx + bvx) - (o1 * x2 - o2 * x1)
    w1 = 0.5 * (avy + bvy) - (o2 * x0 - o0 * x2)
    w2 = 0.5 * (avz + bvz) - (o0 * x1 - o1 * x0)
    we = w0 * e0 + w1 * e1 + w2 * e2
    n0, n1, n2 = w0 - we * e0, w1 - we * e1, w2 - we * e2
    k = c * l * math.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
    h0, h1, h2 = k * n0, k * n1, k * n2
    return h0, h1, h2, h0 * (avx + bvx) + h1 * (avy + bvy) + h2 * (avz + bvz)


# The environment's passes over the points and segments (deriv): each one a few loops without
# data-dependent branches over rows of the scratch (LLVM vectorises them), and no early exits
# (the row views' reference counts are then pruned; otherwise every view costs two calls).

@nb.njit(**_JIT)
def _env_points(y, n, work, att_S, vatt_S, att_P, vatt_P):
    """The points' (attachments 0 and n+1, beads 1..n) positions [m] and velocities [m/s] into
    work[W_P*], W_V*, one row per coordinate."""
    m = n + 2
    px, py, pz = _env_row(work, W_PX, m), _env_row(work, W_PY, m), _env_row(work, W_PZ, m)
    vx, vy, vz = _env_row(work, W_VX, m), _env_row(work, W_VY, m), _env_row(work, W_VZ, m)
    yv = y[L.off_v(n):]  # (indices provably >= 0: no wrap-around select, the copy vectorises)
    px[0], py[0], pz[0] = att_S[0], att_S[1], att_S[2]
    vx[0], vy[0], vz[0] = vatt_S[0], vatt_S[1], vatt_S[2]
    px[n + 1], py[n + 1], pz[n + 1] = att_P[0], att_P[1], att_P[2]
    vx[n + 1], vy[n + 1], vz[n + 1] = vatt_P[0], vatt_P[1], vatt_P[2]
    for j in range(1, n + 1):
        b = 3 * j
        px[j], py[j], pz[j] = y[b], y[b + 1], y[b + 2]
    for j in range(1, n + 1):
        b = 3 * j
        vx[j], vy[j], vz[j] = yv[b], yv[b + 1], yv[b + 2]


@nb.njit(**_JIT)
def _env_gravity(p, n, work, K):
    """The beads' gravity into work[W_G*] [m/s^2] (positions from :func:`_env_points`): point
    mass + J2 with K = -3/2 mu J2 R^2 (0: none), as in :func:`_j2_accel` with the point mass's
    division shared: one division and one square root per bead."""
    m = n + 2
    px, py, pz = _env_row(work, W_PX, m), _env_row(work, W_PY, m), _env_row(work, W_PZ, m)
    gx, gy, gz = _env_row(work, W_GX, m), _env_row(work, W_GY, m), _env_row(work, W_GZ, m)
    mu = p[L.P_MU]
    k0, k1, k2 = p[L.P_KN], p[L.P_KN + 1], p[L.P_KN + 2]
    for j in range(1, n + 1):
        x0, x1, x2 = px[j], py[j], pz[j]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        rr = math.sqrt(r2)
        t = 1.0 / (r2 * rr)
        ir2 = t * rr
        z = x0 * k0 + x1 * k1 + x2 * k2
        c = K * t * ir2  # J2: -(3 mu J2 R^2 / 2 r^5) ((1 - 5 z^2/r^2) x + 2 z k)
        a = c * (1.0 - 5.0 * z * z * ir2) - mu * t
        bb = 2.0 * c * z
        gx[j] = a * x0 + bb * k0
        gy[j] = a * x1 + bb * k1
        gz[j] = a * x2 + bb * k2


@nb.njit(**_JIT)
def _env_density(p, n, work):
    """Every point's air density into work[W_RHO] [kg/m^3] (positions from
    :func:`_env_points`), as :func:`density` to the last bit. The table's interval each point
    was last in is kept with its node density and ln-step (rows W_QI, W_QR, W_QD), so the
    points still in theirs (all but a few per thousand steps: the nodes are 1 km apart) need
    no look-up into the table, and one loop without data-dependent branches serves them (LLVM
    vectorises it); the others are looked up in a second loop."""
    m = n + 2
    A = _env_rows(work, m)
    k0, k1, k2 = p[L.P_KN], p[L.P_KN + 1], p[L.P_KN + 2]
    e2, R_b, h0, idh = p[L.P_E2], p[L.P_RB], p[L.P_ATM_H0], 1.0 / p[L.P_ATM_DH]
    t = L.P_ATM_TABLE
    nh = int(p[L.P_ATM_N])
    stamp = p[t] + p[t + 2 * (nh - 1)] + nh  # the table the kept intervals belong to
    if work[W_QSTAMP] != stamp:
        for j in range(m):
            A[W_QI, j] = 0.0
        work[W_QSTAMP] = stamp
    for j in range(m):
        x0, x1, x2 = A[W_PX, j], A[W_PY, j], A[W_PZ, j]
        r2 = x0 * x0 + x1 * x1 + x2 * x2
        z = x0 * k0 + x1 * k1 + x2 * k2
        A[W_Q, j] = _table_coordinate(math.sqrt(r2), z * z / r2, e2, R_b, h0, idh)
    sc = p[L.P_RHO_SCALE]
    miss = 0
    for j in range(m):  # as _table_density in the kept interval (the others: redone below)
        q = A[W_Q, j]
        fi = math.floor(q)  # = int(q) (q >= 0), without a conversion to an integer (AVX2 has none)
        x = (q - fi) * A[W_QD, j]
        miss |= fi + 1.0 != A[W_QI, j]
        A[W_RHO, j] = sc * A[W_QR, j] * (1.0 + x * (1.0 + x * (_E2 + x * (_E3 + x * (_E4 + x * _E5)))))
    if miss:
        for j in range(m):
            q = A[W_Q, j]
            i = int(q)
            if i + 1.0 == A[W_QI, j]:
                continue
            if i < nh - 1:
                A[W_QI, j], A[W_QR, j], A[W_QD, j] = i + 1.0, p[t + 2 * i], p[t + 2 * i + 1]
                x = (q - i) * A[W_QD, j]
                A[W_RHO, j] = sc * A[W_QR, j] * (1.0 + x * (1.0 + x * (_E2 + x * (_E3 + x * (_E4 + x * _E5)))))
            else:  # above the table: its top layer continued (exp)
                A[W_QI, j] = 0.0
                A[W_RHO, j] = _table_density(q, p)



@nb.njit(**_JIT)
def _env_geometry(n, work):
    """Every segment's length [m], unit vector and length rate [m/s] (points from
    :func:`_env_points`) into work[W_SL], W_SE*, W_SLD, for :func:`deriv`'s segment loop."""
    m = n + 2
    A = _env_rows(work, m)  # (one view: vectorised from small n on, see _env_rows)
    for j in range(n + 1):
        A[W_SL, j], A[W_SEX, j], A[W_SEY, j], A[W_SEZ, j], A[W_SLD, j] = _segment_geometry(
            A[W_PX, j], A[W_PY, j], A[W_PZ, j], A[W_VX, j], A[W_VY, j], A[W_VZ, j],
            A[W_PX, j + 1], A[W_PY, j + 1], A[W_PZ, j + 1], A[W_VX, j + 1], A[W_VY, j + 1], A[W_VZ, j + 1])


@nb.njit(**_JIT)
def _env_drag_rows(p, n, work, inv_mb, j0, n_seg, F_S, F_P):
    """The cross-flow drag of the attached segments (j0 <= j < n_seg, :func:`_segment_drag`),
    rho the mean of its ends' densities (work[W_RHO]), half on each end: the beads' share added
    to their gravity work[W_G*] (per unit bead mass inv_mb [1/kg]), the attachments' to F_S, F_P
    [N]. Returns the drag's power [W]. Through a view per row; :func:`_env_drag_2d`: the same
    through one 2-d view. Two forms of the same loops, by n: through a view per
    row they vectorise only from n ~ 35 on (LLVM checks the rows' independence pair by pair at
    run time and runs the scalar loop below that length), through one 2-d view from small n on
    but ~15 % slower once both are vectorised (``bench/bench_kernel.py --profile``)."""
    m = n + 2
    px, py, pz = _env_row(work, W_PX, m), _env_row(work, W_PY, m), _env_row(work, W_PZ, m)
    vx, vy, vz = _env_row(work, W_VX, m), _env_row(work, W_VY, m), _env_row(work, W_VZ, m)
    sl = _env_row(work, W_SL, m)
    ex, ey, ez = _env_row(work, W_SEX, m), _env_row(work, W_SEY, m), _env_row(work, W_SEZ, m)
    rho = _env_row(work, W_RHO, m)
    hx, hy, hz = _env_row(work, W_HX, m), _env_row(work, W_HY, m), _env_row(work, W_HZ, m)
    gx, gy, gz = _env_row(work, W_GX, m), _env_row(work, W_GY, m), _env_row(work, W_GZ, m)
    pw = _env_row(work, W_PW, m)
    c0 = -0.125 * p[L.P_CDD_T]  # -1/4 (half on each end) of the mean of the ends' densities
    w = p[L.P_OMEGA_E]
    o0, o1, o2 = w * p[L.P_KN], w * p[L.P_KN + 1], w * p[L.P_KN + 2]
    for j in range(n + 1):
        hx[j], hy[j], hz[j], pw[j] = _segment_drag(
            px[j], py[j], pz[j], vx[j], vy[j], vz[j], px[j + 1], py[j + 1], pz[j + 1], vx[j + 1], vy[j + 1], vz[j + 1],
            ex[j], ey[j], ez[j], sl[j], c0 * (rho[j] + rho[j + 1]), o0, o1, o2)
    for j in range(j0):  # segment 0 after the cut
        hx[j] = hy[j] = hz[j] = pw[j] = 0.0
    for j in range(n_seg, n + 1):  # the capsule's segment after the release
        hx[j] = hy[j] = hz[j] = pw[j] = 0.0
    for j in range(1, n + 1):
        gx[j] += (hx[j - 1] + hx[j]) * inv_mb
        gy[j] += (hy[j - 1] + hy[j]) * inv_mb
        gz[j] += (hz[j - 1] + hz[j]) * inv_mb
    F_S[0] += hx[0]
    F_S[1] += hy[0]
    F_S[2] += hz[0]
    F_P[0] += hx[n]
    F_P[1] += hy[n]
    F_P[2] += hz[n]
    P0, P1, P2, P3 = 0.0, 0.0, 0.0, 0.0  # four partial sums (independent add chains)
    for j in range(0, n - 2, 4):
        P0 += pw[j]
        P1 += pw[j + 1]
        P2 += pw[j + 2]
        P3 += pw[j + 3]
    for j in range(n + 1 - (n + 1) % 4, n + 1):
        P0 += pw[j]
    return (P0 + P1) + (P2 + P3)


@nb.njit(**_JIT)
def _env_drag_2d(p, n, work, inv_mb, j0, n_seg, F_S, F_P):
    """:func:`_env_drag_rows` through one 2-d view of the scratch (:func:`_env_rows`)."""
    m = n + 2
    A = _env_rows(work, m)  # (one view: vectorised from small n on, see _env_rows)
    c0 = -0.125 * p[L.P_CDD_T]  # -1/4 (half on each end) of the mean of the ends' densities
    w = p[L.P_OMEGA_E]
    o0, o1, o2 = w * p[L.P_KN], w * p[L.P_KN + 1], w * p[L.P_KN + 2]
    for j in range(n + 1):
        A[W_HX, j], A[W_HY, j], A[W_HZ, j], A[W_PW, j] = _segment_drag(
            A[W_PX, j], A[W_PY, j], A[W_PZ, j], A[W_VX, j], A[W_VY, j], A[W_VZ, j],
            A[W_PX, j + 1], A[W_PY, j + 1], A[W_PZ, j + 1], A[W_VX, j + 1], A[W_VY, j + 1], A[W_VZ, j + 1],
            A[W_SEX, j], A[W_SEY, j], A[W_SEZ, j], A[W_SL, j], c0 * (A[W_RHO, j] + A[W_RHO, j + 1]), o0, o1, o2)
    for j in range(j0):  # segment 0 after the cut
        A[W_HX, j] = A[W_HY, j] = A[W_HZ, j] = A[W_PW, j] = 0.0
    for j in range(n_seg, n + 1):  # the capsule's segment after the release
        A[W_HX, j] = A[W_HY, j] = A[W_HZ, j] = A[W_PW, j] = 0.0
    for j in range(1, n + 1):
        A[W_GX, j] += (A[W_HX, j - 1] + A[W_HX, j]) * inv_mb
        A[W_GY, j] += (A[W_HY, j - 1] + A[W_HY, j]) * inv_mb
        A[W_GZ, j] += (A[W_HZ, j - 1] + A[W_HZ, j]) * inv_mb
    F_S[0] += A[W_HX, 0]
    F_S[1] += A[W_HY, 0]
    F_S[2] += A[W_HZ, 0]
    F_P[0] += A[W_HX, n]
    F_P[1] += A[W_HY, n]
    F_P[2] += A[W_HZ, n]
    P0, P1, P2, P3 = 0.0, 0.0, 0.0, 0.0  # four partial sums (independent add chains)
    for j in range(0, n - 2, 4):
        P0 += A[W_PW, j]
        P1 += A[W_PW, j + 1]
        P2 += A[W_PW, j + 2]
        P3 += A[W_PW, j + 3]
    for j in range(n + 1 - (n + 1) % 4, n + 1):
        P0 += A[W_PW, j]
    return (P0 + P1) + (P2 + P3)



@nb.njit(**_JIT)
def _air_velocity(x0, x1, x2, v0, v1, v2, p):
    """Velocity [m/s] relative to the co-rotating atmosphere: v - omega_E k x x."""
    w = p[L.P_OMEGA_E]
    k0, k1, k2 = w * p[L.P_KN], w * p[L.P_KN + 1], w * p[L.P_KN + 2]
    return v0 - (k1 * x2 - k2 * x1), v1 - (k2 * x0 - k0 * x2), v2 - (k0 * x1 - k1 * x0)


@nb.njit(**_JIT)
def _body_density(y, ib, p):
    """Air density [kg/m^3] at body ib's CM (:func:`density`)."""
    b = 3 * ib
    x0, x1, x2 = y[b], y[b + 1], y[b + 2]
    return density(x0, x1, x2, math.sqrt(x0 * x0 + x1 * x1 + x2 * x2), p)


@nb.njit(**_JIT)
def _body_drag(y, n, ib, CdA, rho, p, F):
    """Flat-plate drag ``-1/2 rho CdA |v_rel| v_rel`` on body ib's CM (density rho
    [kg/m^3]), added to F [N]; returns its power F.v [W] (<= 0 in a still atmosphere)."""
    iv = L.off_v(n)
    b = 3 * ib
    x0, x1, x2 = y[b], y[b + 1], y[b + 2]
    v0, v1, v2 = y[iv + b], y[iv + b + 1], y[iv + b + 2]
    w0, w1, w2 = _air_velocity(x0, x1, x2, v0, v1, v2, p)
    c = -0.5 * rho * CdA * math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    F[0] += c * w0
    F[1] += c * w1
    F[2] += c * w2
    return c * (w0 * v0 + w1 * v1 + w2 * v2)


@nb.njit(**_JIT)
def deriv(t, y, p, u, n, dy, work, reg_in, reg_out, rec, env):
    """Time derivative dy of state y at time t [s] under the inputs u (layout ``INPUT_NAMES``:
    ``F_act`` [N], ``v_reel`` [m/s]), n >= 1 beads, with the segments' regimes chosen by the
    mode (:func:`deriv_mode`). ``work``: scratch, len >= 64 (with an environment
    ``W_ENV + N_W_ENV (n + 2)``, :func:`make_buffers`). The one derivative of the model:
    the plain steps, the stabilised steps and the slack-event steps all call it.

    Tension law (slack on): segment j carries ``T_j = max(0, f_j)`` while ``l_j > l0`` and
    nothing while ``l_j <= l0``, ``f_j = c (l_j - l0) + d ldot_rel (+ F_act for j = 0, winch)``.
    So T jumps from 0 to ``d*ldot`` when a slack segment is stretched through l0 (it does not
    pull before it is taut) and has a kink where f_j crosses 0. Three smooth regimes
    (REG_SLACK, REG_PULL, REG_UNLOAD) and their event functions (:func:`segment_regimes`).

    Modes, by the arguments' types (numba compiles one variant each, without the other modes'
    branches): ``reg_in`` and ``reg_out`` None: MODE_BILATERAL (slack off: springs also push;
    with every segment pulling it is also the frozen law); ``reg_out`` an array: MODE_STATE
    (regimes from the state, written to ``reg_out`` if it has room); ``reg_in`` an array:
    MODE_FROZEN (regimes read from ``reg_in``, the force law continued smoothly across psi = 0).
    Returns 1.0 if every uncut segment pulls (its force law's f and c (l - l0) > 0), else 0.0.
    If ``rec`` has room (3), the smallest raw ``c (l - l0)`` and ``f`` over the uncut segments
    and the largest relative velocity 1-norm of their ends go into rec[0:3] (for
    :func:`_taut_step_certain`).

    Variable length (Kim & Vadali 1995 style): the deployed length L is a state; n beads,
    segment unstretched length l0 = L/(n+1), bead mass rho_T*L/n. Paid-out tether leaves the
    spool with the station's velocity and passes from cell to cell (station -> bead 1 -> ...
    -> bead n; reversed when reeling in): mass flux Q_j = rho_T*dL/dt*(1 - j/n) from body j to
    j+1, carried at the upwind body's velocity, so bead j feels ``Q_{j-1}(v_{j-1} - v_j)``
    (pay-out) or ``|Q_j|(v_{j+1} - v_j)`` (reel-in), the station ``|Q_0|(v_1 - v_S)`` when
    reeling in (nothing when paying out: the tether leaves with its velocity). Total linear
    momentum changes only by gravity (and drag). Segment force ``EA*eps + D*deps`` with
    ``eps = l/l0 - 1``, ``deps = (dl/dt - l*dl0/dt/l0)/l0``.

    Environment (``env``: None, the default, compiles the vacuum point-mass Earth without a
    trace of the rest; else the parameter vector, with ``gravity`` and ``atmosphere``): passes
    over the points and segments before the segment loop, each a few loops without
    data-dependent branches over rows of the scratch (LLVM vectorises them): the points by
    coordinate (:func:`_env_points`), the beads' gravity with J2 (:func:`_env_gravity`; J2 on
    the CMs: :func:`_j2_accel`), the segments' length, unit vector and length rate
    (:func:`_env_geometry`, read by the segment loop), the density at every point
    (:func:`_env_density`) and the co-rotating atmosphere's drag on every uncut segment
    (:func:`_env_drag_rows`, half on each end; the density the mean of its ends'); drag on
    the station and capsule CMs (:func:`_body_drag`); its power integrates into W_aero. The
    densities (points and CMs) are evaluated at a step's first evaluation and held over its
    stages: ``work[W_HOLD]`` 0.0 (set by :func:`rk4_step` and :func:`_deriv_state` before a
    step's k1) asks for them, the call that evaluates them sets it to 1.0 (docs/model.md).
    """
    nb_ = n + 2
    iv = L.off_v(n)
    iqs, iws, iqp, iwp, ii = L.off_q_s(n), L.off_w_s(n), L.off_q_p(n), L.off_w_p(n), L.off_int(n)
    idep, idsc = L.off_dep(n), L.off_dsc(n)
    mu = p[L.P_MU]
    F_act = u[L.U_F_ACT]
    EA, D = p[L.P_EA], p[L.P_D]
    Ld, Ldot, l0, m_b, M_S = deployed(y, p, n)
    brake = p[L.P_DEPLOYER] > 0.5
    released = y[idsc + L.DSC_RELEASED] > 0.5
    j0 = first_segment(y, n)
    j2 = False
    atm = False
    if env is not None:
        j2 = env[L.P_GRAV] > 0.5
        atm = env[L.P_ATM] > 0.5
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
    G_S, G_P = work[42:45], work[45:48]  # gravity (and drag) forces on the rigid bodies
    for k in range(30, 48):
        work[k] = 0.0
    _rigid_body(y, p, n, iqs, iws, int(0), L.P_IS, L.P_AS, R_S, att_S, vatt_S)
    _rigid_body(y, p, n, iqp, iwp, n + 1, L.P_IP, L.P_AP, R_P, att_P, vatt_P)

    all_pull = True  # every (uncut) segment pulling
    # velocities -> position rates
    for k in range(3 * nb_):
        dy[k] = y[iv + k]

    # tether segments and beads in one pass (n >= 1). Segment j runs from point A (station
    # attachment for j = 0, else bead j) to point B (bead j+1, or the payload attachment for
    # j = n) and pulls A towards B with F_j = f_j e_j; bead j feels F_j - F_{j-1} + gravity
    # + the momentum flux of the tether passing through it (+ drag).
    c_seg = EA / l0
    d_seg = D / l0
    inv_mb = 1.0 / m_b
    rho = p[L.P_RHO]
    P_act = 0.0
    P_rest = 0.0  # non-conservative, non-actuator power of the segment forces
    P_l0 = 0.0  # rate of elastic energy removed by the growth of l0 (work at the exit)
    P_aero = 0.0  # power of the drag forces
    stretch = 0.0
    T_exit = 0.0
    ax, ay, az = att_S[0], att_S[1], att_S[2]
    avx, avy, avz = vatt_S[0], vatt_S[1], vatt_S[2]
    pfx, pfy, pfz = 0.0, 0.0, 0.0
    n_seg = n if released else n + 1
    m = n + 2  # offsets of the environment's per-point scratch (W_ENV ...)
    gx, gy, gz = W_ENV + W_GX * m, W_ENV + W_GY * m, W_ENV + W_GZ * m
    isl, iex, iey, iez, isld = W_ENV + W_SL * m, W_ENV + W_SEX * m, W_ENV + W_SEY * m, W_ENV + W_SEZ * m, W_ENV + W_SLD * m
    if env is not None:  # the points' gravity, the segments' geometry and drag: vectorised passes
        _env_points(y, n, work, att_S, vatt_S, att_P, vatt_P)
        _env_gravity(p, n, work, -1.5 * mu * p[L.P_J2R2] if j2 else 0.0)
        _env_geometry(n, work)
        if atm:
            if work[W_HOLD] < 0.5:  # a step's first evaluation: the densities of this state,
                _env_density(p, n, work)  # held over the step's stages (docs/model.md)
                work[W_RHO_S] = _body_density(y, int(0), p)
                work[W_RHO_P] = _body_density(y, n + 1, p)
                work[W_HOLD] = 1.0
            if n >= 36:  # the two forms of the drag pass, by n (_env_drag_rows)
                P_aero = _env_drag_rows(p, n, work, inv_mb, j0, n_seg, F_S, F_P)
            else:
                P_aero = _env_drag_2d(p, n, work, inv_mb, j0, n_seg, F_S, F_P)
    do_rec = rec.shape[0] >= 3
    min_fel, min_f, max_vr = 1.0e300, 1.0e300, 0.0
    F_par = 0.0 if brake else F_act  # winch force in parallel with segment 0 (not the brake's)
    for j in range(n + 1):
        if j == n:
            bx, by, bz = att_P[0], att_P[1], att_P[2]
            bvx, bvy, bvz = vatt_P[0], vatt_P[1], vatt_P[2]
        else:
            b = 3 * (j + 1)
            bx, by, bz = y[b], y[b + 1], y[b + 2]
            bvx, bvy, bvz = y[iv + b], y[iv + b + 1], y[iv + b + 2]
        if env is None:
            dx, dyy, dz = bx - ax, by - ay, bz - az
            l = math.sqrt(dx * dx + dyy * dyy + dz * dz)
            inv_l = 1.0 / l
            ex, ey, ez = dx * inv_l, dyy * inv_l, dz * inv_l
            ldot = ex * (bvx - avx) + ey * (bvy - avy) + ez * (bvz - avz)
        else:  # from _env_geometry
            l, ex, ey, ez, ldot = work[isl + j], work[iex + j], work[iey + j], work[iez + j], work[isld + j]
        f_el = c_seg * (l - l0)
        f = f_el + d_seg * (ldot - l * l0rate)
        if j == 0:
            f += F_par
        attached = j0 <= j < n_seg
        if do_rec and attached:
            if f_el < min_fel:
                min_fel = f_el
            if f < min_f:
                min_f = f
            vr = abs(bvx - avx) + abs(bvy - avy) + abs(bvz - avz)
            if vr > max_vr:
                max_vr = vr
        r = REG_PULL
        if reg_in is not None:
            r = int(reg_in[j])
        elif reg_out is not None:
            r = REG_SLACK if f_el <= 0.0 else (REG_PULL if f > 0.0 else REG_UNLOAD)
            if r != REG_PULL and attached:
                all_pull = False
            if j < reg_out.shape[0]:
                reg_out[j] = r
        if r == REG_SLACK:
            f = 0.0
            f_el = 0.0
        elif r == REG_UNLOAD:
            f = 0.0
        if not attached:  # the capsule's segment after the release, segment 0 after the cut
            f = 0.0
            f_el = 0.0
        else:
            stretch += l - l0
        if j == 0:
            T_exit = f
        # power bookkeeping: total = elastic (conservative) + actuator + rest
        p_tot = -f * ldot
        p_act = 0.0
        if j == 0 and r == REG_PULL and attached:  # a slack, unloading or cut segment carries no F_act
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
            a0, a1, a2 = fx - pfx, fy - pfy, fz - pfz
            if env is None:  # point-mass gravity
                x0, x1, x2 = y[b], y[b + 1], y[b + 2]
                r2 = x0 * x0 + x1 * x1 + x2 * x2
                rr = math.sqrt(r2)
                k = -mu / (r2 * rr)
                g0, g1, g2 = k * x0, k * x1, k * x2
            else:  # point mass (+ J2, + drag): work[W_G*], from _env_gravity and the drag pass
                g0, g1, g2 = work[gx + j], work[gy + j], work[gz + j]
            dy[iv + b] = a0 * inv_mb + g0
            dy[iv + b + 1] = a1 * inv_mb + g1
            dy[iv + b + 2] = a2 * inv_mb + g2
        pfx, pfy, pfz = fx, fy, fz
        ax, ay, az = bx, by, bz
        avx, avy, avz = bvx, bvy, bvz
    if do_rec:
        rec[0], rec[1], rec[2] = min_fel, min_f, max_vr
    F_P[0] -= pfx
    F_P[1] -= pfy
    F_P[2] -= pfz
    gS = work[48:51]  # momentum flux into the station (reel-in)
    gS[0] = gS[1] = gS[2] = 0.0
    P_mass = 0.0  # rate of mechanical energy change by mass transport (mixing, redistribution)
    if moving:
        P_mass = _momentum_flux(y, n, rho * Ldot, m_b, mu, dy, gS)
        if j2:  # the J2 potential energy the transported mass carries
            dm_b = rho * Ldot / n
            for j in range(1, n + 1):
                P_mass += dm_b * _j2_potential(y[3 * j], y[3 * j + 1], y[3 * j + 2], p)
            P_mass -= rho * Ldot * _j2_potential(y[0], y[1], y[2], p)

    # rigid bodies
    M_P = p[L.P_MP]
    _rigid_gravity(y, p, n, int(0), L.P_IS, M_S, R_S, G_S, tau_S)
    _rigid_gravity(y, p, n, n + 1, L.P_IP, M_P, R_P, G_P, tau_P)
    if j2:
        for (ib, m, G) in ((0, M_S, G_S), (n + 1, M_P, G_P)):
            x0, x1, x2 = y[3 * ib], y[3 * ib + 1], y[3 * ib + 2]
            r2 = x0 * x0 + x1 * x1 + x2 * x2
            q0, q1, q2 = _j2_accel(x0, x1, x2, r2, math.sqrt(r2), p)
            G[0] += m * q0
            G[1] += m * q1
            G[2] += m * q2
    if atm:
        if p[L.P_CDA_S] > 0.0:
            P_aero += _body_drag(y, n, int(0), p[L.P_CDA_S], work[W_RHO_S], p, G_S)
        if p[L.P_CDA_P] > 0.0:
            P_aero += _body_drag(y, n, n + 1, p[L.P_CDA_P], work[W_RHO_P], p, G_P)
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
    if brake and j0 == 0:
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
    W_T = 0.5 * (EA / (l0 * (n_seg - j0))) * stretch * stretch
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
    dy[ii + L.INT_W_AERO] = -P_aero
    return 1.0 if all_pull else 0.0


@nb.njit(inline="always", **_JIT)
def deriv_mode(t, y, p, u, n, dy, work, mode, reg, rec, env):
    """:func:`deriv` in mode MODE_BILATERAL, MODE_FROZEN (regimes from ``reg``) or MODE_STATE
    (regimes written to ``reg``); ``rec`` as there. Inlined where it is called (numba IR), so
    each call site calls the variants directly (the stage loops choose the mode once:
    :func:`_rk4_stages`)."""
    if mode == MODE_BILATERAL:
        return deriv(t, y, p, u, n, dy, work, None, None, rec, env)
    if mode == MODE_FROZEN:
        return deriv(t, y, p, u, n, dy, work, reg, None, rec, env)
    return deriv(t, y, p, u, n, dy, work, None, reg, rec, env)


@nb.njit(**_JIT)
def _normalise_quaternions(y, n):
    for iq in (L.off_q_s(n), L.off_q_p(n)):
        s = math.sqrt(y[iq] ** 2 + y[iq + 1] ** 2 + y[iq + 2] ** 2 + y[iq + 3] ** 2)
        for k in range(4):
            y[iq + k] /= s


@nb.njit(**_JIT)
def segment_regimes(y, p, u, n, work, reg_in, reg_out, psi_out):
    """The segments' regimes of state y (REG_SLACK, REG_PULL, REG_UNLOAD, as in
    :func:`deriv`) into ``reg_out``; if ``psi_out`` has room, the event functions psi_j of
    the regimes ``reg_in`` (>= 0 while segment j is in regime reg_in[j]; strain units) into it.
    Returns 1.0 if an uncut segment's regime differs from ``reg_in``, else 0.0. The geometry of
    :func:`deriv` without the forces: the cheap check after a step."""
    iv = L.off_v(n)
    EA, D = p[L.P_EA], p[L.P_D]
    Ld, Ldot, l0, m_b, M_S = deployed(y, p, n)
    brake = p[L.P_DEPLOYER] > 0.5
    released = y[L.off_dsc(n) + L.DSC_RELEASED] > 0.5
    n_seg = n if released else n + 1
    j0 = first_segment(y, n)
    l0rate = Ldot / (n + 1) / l0
    R_S = work[0:9].reshape(3, 3)
    R_P = work[9:18].reshape(3, 3)
    att_S, vatt_S = work[18:21], work[21:24]
    att_P, vatt_P = work[24:27], work[27:30]
    _rigid_body(y, p, n, L.off_q_s(n), L.off_w_s(n), int(0), L.P_IS, L.P_AS, R_S, att_S, vatt_S)
    _rigid_body(y, p, n, L.off_q_p(n), L.off_w_p(n), n + 1, L.P_IP, L.P_AP, R_P, att_P, vatt_P)
    c_seg, d_seg, inv_EA = EA / l0, D / l0, 1.0 / EA
    F_par = 0.0 if brake else u[L.U_F_ACT]
    want_psi = psi_out.shape[0] > n
    changed = False
    ax, ay, az = att_S[0], att_S[1], att_S[2]
    avx, avy, avz = vatt_S[0], vatt_S[1], vatt_S[2]
    if j0 == 1:
        ax, ay, az = y[3], y[4], y[5]
        avx, avy, avz = y[iv + 3], y[iv + 4], y[iv + 5]
    for j in range(j0, n_seg):
        if j == n:
            bx, by, bz = att_P[0], att_P[1], att_P[2]
            bvx, bvy, bvz = vatt_P[0], vatt_P[1], vatt_P[2]
        else:
            b = 3 * (j + 1)
            bx, by, bz = y[b], y[b + 1], y[b + 2]
            bvx, bvy, bvz = y[iv + b], y[iv + b + 1], y[iv + b + 2]
        dx, dyy, dz = bx - ax, by - ay, bz - az
        l = math.sqrt(dx * dx + dyy * dyy + dz * dz)
        ldot = (dx * (bvx - avx) + dyy * (bvy - avy) + dz * (bvz - avz)) / l
        f_el = c_seg * (l - l0)
        f = f_el + d_seg * (ldot - l * l0rate)
        if j == 0:
            f += F_par
        r = REG_SLACK if f_el <= 0.0 else (REG_PULL if f > 0.0 else REG_UNLOAD)
        reg_out[j] = r
        rp = int(reg_in[j])
        if r != rp:
            changed = True
        if want_psi:
            g = f_el * inv_EA
            if rp == REG_SLACK:
                psi_out[j] = -g
            elif rp == REG_PULL:
                psi_out[j] = min(g, f * inv_EA)
            else:
                psi_out[j] = min(g, -f * inv_EA)
        ax, ay, az = bx, by, bz
        avx, avy, avz = bvx, bvy, bvz
    return 1.0 if changed else 0.0


@nb.njit(**_JIT)
def rk4_step(t, y, p, u, n, dt, buf, env):
    """One classical RK4 step of length dt [s] from time t, in place, the segments' regimes
    taken from the state at every stage (no event location; :func:`rk4_advance` uses
    :func:`rk4_step_events` with slack on). Returns False if the state became non-finite."""
    N = y.shape[0]
    y0 = buf[ROW_Y0]
    for i in range(N):
        y0[i] = y[i]
    e = buf[ROW_REC][0:0]
    mode = MODE_STATE if p[L.P_SLACK] > 0.5 else MODE_BILATERAL
    buf[5][W_HOLD] = 0.0  # the step's densities: of y0 (deriv)
    deriv_mode(t, y0, p, u, n, buf[0], buf[5], mode, e, e, env)
    return _stages(t, y0, y, p, u, n, dt, buf, buf[0], mode, int(0), env)


@nb.njit(**_JIT)
def _rk4_stages(t, y0, y, p, u, n, dt, buf, k1, mode, env):
    """y = y0 advanced by one RK4 step of dt [s], k1 (of y0) given; the regimes of
    MODE_FROZEN from buf[ROW_REG]; MODE_BILATERAL records the segment forces of the last
    stage (state buf[4]) in buf[ROW_REC]. False if y became non-finite. The mode chosen once
    here (:func:`_rk4_stages_of`, compiled per mode by the arguments' types: its stages call
    that mode's derivative directly, as fast as 951796d's; through :func:`deriv_mode` at every
    stage an RK4 step cost 5-13 % more)."""
    reg = buf[ROW_REG]
    e = reg[0:0]
    if mode == MODE_BILATERAL:
        return _rk4_stages_of(t, y0, y, p, u, n, dt, buf, k1, None, None, buf[ROW_REC], env)
    if mode == MODE_FROZEN:
        return _rk4_stages_of(t, y0, y, p, u, n, dt, buf, k1, reg, None, e, env)
    return _rk4_stages_of(t, y0, y, p, u, n, dt, buf, k1, None, e, e, env)


@nb.njit(**_JIT)
def _rk4_stages_of(t, y0, y, p, u, n, dt, buf, k1, reg_in, reg_out, rec, env):
    """:func:`_rk4_stages` in the mode of ``reg_in``, ``reg_out`` (:func:`deriv`); ``rec``
    for the last stage."""
    N = y.shape[0]
    k2, k3, k4, yt = buf[1], buf[2], buf[3], buf[4]
    work = buf[5]
    e = buf[ROW_REG][0:0]
    for i in range(N):
        yt[i] = y0[i] + 0.5 * dt * k1[i]
    deriv(t + 0.5 * dt, yt, p, u, n, k2, work, reg_in, reg_out, e, env)
    for i in range(N):
        yt[i] = y0[i] + 0.5 * dt * k2[i]
    deriv(t + 0.5 * dt, yt, p, u, n, k3, work, reg_in, reg_out, e, env)
    for i in range(N):
        yt[i] = y0[i] + dt * k3[i]
    deriv(t + dt, yt, p, u, n, k4, work, reg_in, reg_out, rec, env)
    ok = True
    for i in range(N):
        y[i] = y0[i] + dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        if not math.isfinite(y[i]):
            ok = False
    return ok


#: damping of the Chebyshev method (Sommeijer, Shampine & Verwer 1998: eps = 2/13)
RKC_EPS = 2.0 / 13.0


@nb.njit(**_JIT)
def rkc_beta(s):
    """Real stability boundary of the s-stage damped RKC2 method: (1 + w0)/w1."""
    w0 = 1.0 + RKC_EPS / (s * s)
    Tm2, Tm1 = 1.0, w0
    dTm2, dTm1 = 0.0, 1.0
    ddTm2, ddTm1 = 0.0, 0.0
    for _j in range(2, s + 1):
        T = 2.0 * w0 * Tm1 - Tm2
        dT = 2.0 * Tm1 + 2.0 * w0 * dTm1 - dTm2
        ddT = 4.0 * dTm1 + 2.0 * w0 * ddTm1 - ddTm2
        Tm2, Tm1, dTm2, dTm1, ddTm2, ddTm1 = Tm1, T, dTm1, dT, ddTm1, ddT
    return (1.0 + w0) * ddTm1 / dTm1


@nb.njit(**_JIT)
def _rkc_stages(t, y0, y, p, u, n, dt, buf, k1, mode, s, env):
    """y = y0 advanced by one step of dt [s] of the s-stage (s >= 2) damped second-order
    Runge-Kutta-Chebyshev method (RKC2, Sommeijer, Shampine & Verwer 1998, eps = 2/13), k1 =
    f(y0) given: stable on the negative real axis up to :func:`rkc_beta` (~0.65 s^2) with s
    derivative evaluations, for the overdamped bead chain of a short tether. Regimes as in
    :func:`_rk4_stages` (the mode chosen once, as there). False if y became non-finite."""
    reg = buf[ROW_REG]
    e = reg[0:0]
    if mode == MODE_BILATERAL:
        return _rkc_stages_of(t, y0, y, p, u, n, dt, buf, k1, None, None, s, env)
    if mode == MODE_FROZEN:
        return _rkc_stages_of(t, y0, y, p, u, n, dt, buf, k1, reg, None, s, env)
    return _rkc_stages_of(t, y0, y, p, u, n, dt, buf, k1, None, e, s, env)


@nb.njit(**_JIT)
def _rkc_stages_of(t, y0, y, p, u, n, dt, buf, k1, reg_in, reg_out, s, env):
    """:func:`_rkc_stages` in the mode of ``reg_in``, ``reg_out`` (:func:`deriv`)."""
    N = y.shape[0]
    work = buf[5]
    e = buf[ROW_REG][0:0]
    w0 = 1.0 + RKC_EPS / (s * s)
    # w1 = T_s'(w0)/T_s''(w0)
    Tm2, Tm1, dTm2, dTm1, ddTm2, ddTm1 = 1.0, w0, 0.0, 1.0, 0.0, 0.0
    for _j in range(2, s + 1):
        T = 2.0 * w0 * Tm1 - Tm2
        dT = 2.0 * Tm1 + 2.0 * w0 * dTm1 - dTm2
        ddT = 4.0 * dTm1 + 2.0 * w0 * ddTm1 - ddTm2
        Tm2, Tm1, dTm2, dTm1, ddTm2, ddTm1 = Tm1, T, dTm1, dT, ddTm1, ddT
    w1 = dTm1 / ddTm1
    # b_j = T_j''/T_j'^2 (j >= 2), b_0 = b_1 = b_2; a_j = 1 - b_j T_j
    T2, dT2, ddT2 = 2.0 * w0 * w0 - 1.0, 4.0 * w0, 4.0
    b2 = ddT2 / (dT2 * dT2)
    bm2, bm1 = b2, b2  # b_{j-2}, b_{j-1}
    am1 = 1.0 - b2 * w0  # a_1
    Ya, Yb, Yc, F = buf[1], buf[2], buf[4], buf[3]
    for i in range(N):
        Ya[i] = y0[i]
        Yb[i] = y0[i] + b2 * w1 * dt * k1[i]
    Tm2, Tm1, dTm2, dTm1, ddTm2, ddTm1 = 1.0, w0, 0.0, 1.0, 0.0, 0.0
    for j in range(2, s + 1):
        T = 2.0 * w0 * Tm1 - Tm2
        dT = 2.0 * Tm1 + 2.0 * w0 * dTm1 - dTm2
        ddT = 4.0 * dTm1 + 2.0 * w0 * ddTm1 - ddTm2
        bj = ddT / (dT * dT) if j > 2 else b2
        mu = 2.0 * bj * w0 / bm1
        nu = -bj / bm2
        mut = 2.0 * bj * w1 / bm1
        gat = -am1 * mut
        deriv(t, Yb, p, u, n, F, work, reg_in, reg_out, e, env)
        for i in range(N):  # increments form: a state with zero rate stays exactly constant
            y0i = y0[i]
            Yc[i] = y0i + (mu * (Yb[i] - y0i) + nu * (Ya[i] - y0i) + mut * dt * F[i] + gat * dt * k1[i])
        Ya, Yb, Yc = Yb, Yc, Ya
        bm2, bm1 = bm1, bj
        am1 = 1.0 - bj * T
        Tm2, Tm1, dTm2, dTm1, ddTm2, ddTm1 = Tm1, T, dTm1, dT, ddTm1, ddT
    ok = True
    for i in range(N):
        y[i] = Yb[i]
        if not math.isfinite(y[i]):
            ok = False
    return ok


@nb.njit(**_JIT)
def _stages(t, y0, y, p, u, n, dt, buf, k1, mode, s, env):
    """One step of the method chosen for this call: RK4 (s < 2), or RKC2 with s stages."""
    if s >= 2:
        return _rkc_stages(t, y0, y, p, u, n, dt, buf, k1, mode, s, env)
    return _rk4_stages(t, y0, y, p, u, n, dt, buf, k1, mode, env)


#: rows of the scratch buffer (:func:`make_buffers`): 0-3 RK4 stages, 4 stage state, 5 work,
#: then the event location's: regimes frozen in the step, the step's start state, regimes and
#: psi at a trial end state, k1 of the next step, counters (0: events located, 1: Illinois
#: iterations, 2: switches past EV_MAX_EVENTS not located, 3: largest |Psi| an event ended at,
#: 5: exact end checks; 8: the all-pulling flag of the k1 kept), the taut step's smallest
#: segment forces and largest relative velocity (:func:`_taut_step_certain`)
ROW_REG, ROW_Y0, ROW_REGC, ROW_PSIC, ROW_K1N, ROW_STATS, ROW_REC = 6, 7, 8, 9, 10, 11, 12
N_BUF_ROWS = 13
#: event location: psi tolerance (strain: 2e-11 of l0, 2e-8 m on a 1 km segment: l is a difference
#: of ECI positions ~7e6 m, so psi carries ~1e-12 of rounding), bracket
#: width relative to the step, iterations per event, events per step
EV_PSI_TOL, EV_T_TOL, EV_MAX_IT, EV_MAX_EVENTS = 2e-11, 1e-12, 60, 64


@nb.njit(**_JIT)
def _post_step(y, p, n, brake, L_max):
    """After an accepted step: the brake spool's stick and stop, unit quaternions."""
    if brake:
        idep = L.off_dep(n)
        if y[idep + 1] < 0.0:  # stick: the brake holds, the spool never turns backwards
            y[idep + 1] = 0.0
        if y[idep] >= L_max:  # the spool is empty: it stops
            y[idep] = L_max
            y[idep + 1] = 0.0
    _normalise_quaternions(y, n)


@nb.njit(**_JIT)
def _psi_min(psi, j0, n_seg):
    m = 1.0e300
    for j in range(j0, n_seg):
        if psi[j] < m:
            m = psi[j]
    return m


@nb.njit(**_JIT)
def _regimes_changed(reg, regc, j0, n_seg):
    for j in range(j0, n_seg):
        if reg[j] != regc[j]:
            return True
    return False


@nb.njit(**_JIT)
def _taut_step_certain(y, yt, rec, p, u, n, n_seg):
    """True if no segment can have left REG_PULL at the end state y of a fast-path step (fixed
    length only): a bound of the change of every segment's ``c (l - l0)`` and ``f`` from the
    last stage state yt to y (triangle inequality: |d(x_B - x_A)| <= 2 sqrt(3) max|dx| plus the
    attachments' rotation, |d ldot| <= |d e| |v_rel| + |d v_rel| with |d e| <= 2 |d(x_B - x_A)|/l)
    against their smallest values at yt (``rec``, :func:`deriv`). False: run the exact
    check (:func:`segment_regimes`)."""
    idep = L.off_dep(n)
    if y[idep + 1] != 0.0 or yt[idep + 1] != 0.0 or y[idep] != yt[idep]:
        return False
    iv = L.off_v(n)
    dx, dv = 0.0, 0.0
    for i in range(iv):
        a = abs(y[i] - yt[i])
        if a > dx:
            dx = a
    for i in range(iv, 2 * iv):
        a = abs(y[i] - yt[i])
        if a > dv:
            dv = a
    rot_x, rot_v = 0.0, 0.0
    for iq, iw, ia in ((L.off_q_s(n), L.off_w_s(n), L.P_AS), (L.off_q_p(n), L.off_w_p(n), L.P_AP)):
        a1 = abs(p[ia]) + abs(p[ia + 1]) + abs(p[ia + 2])
        if a1 > 0.0:
            dq = abs(y[iq] - yt[iq]) + abs(y[iq + 1] - yt[iq + 1]) + abs(y[iq + 2] - yt[iq + 2]) + abs(y[iq + 3] - yt[iq + 3])
            dw = abs(y[iw] - yt[iw]) + abs(y[iw + 1] - yt[iw + 1]) + abs(y[iw + 2] - yt[iw + 2])
            w1 = abs(y[iw]) + abs(y[iw + 1]) + abs(y[iw + 2])
            rot_x += 8.0 * dq * a1
            rot_v += 8.0 * dq * w1 * a1 + 2.0 * dw * a1
    S3x2 = 3.4641016151377544
    DX = S3x2 * dx + rot_x
    DV = S3x2 * dv + rot_v
    l0 = y[idep] / (n + 1)
    c_seg, d_seg = p[L.P_EA] / l0, p[L.P_D] / l0
    if DX > 0.5 * l0 or rec[0] - c_seg * DX <= 0.0:
        return False
    dldot = 4.0 / l0 * DX * rec[2] + DV
    return rec[1] - c_seg * DX - d_seg * dldot > 0.0


@nb.njit(**_JIT)
def _deriv_state(t, y, p, u, n, dy, work, reg, rec, env, hint):
    """dy at y with the regimes of the state (MODE_STATE), written to ``reg``, the segment
    forces recorded in ``rec``; returns 1.0 if every uncut segment pulls. The taut tether's
    law first (MODE_BILATERAL: no regime branches, the common case), MODE_STATE only if a
    segment does not pull. A step's first evaluation: the atmosphere's densities are those of
    y, held until the next one (:func:`deriv`).

    ``hint``: the all-pulling flag of the last such evaluation (``buf[ROW_STATS, 8]``). 0.0:
    MODE_STATE first (a segment that did not pull most likely still does not -- the slack
    segment 0 of a short tether paying out: one evaluation instead of two), the taut law only if
    every segment pulls. The same dy, regimes and answer either way: MODE_STATE's "every segment
    pulls" is the taut law's ``rec[0] > 0 and rec[1] > 0`` (the same f and c (l - l0) of the
    same segments); ``rec`` is then not written, and it is read only after an evaluation that
    found every segment pulling (:func:`_taut_step_certain` after a MODE_BILATERAL step)."""
    work[W_HOLD] = 0.0
    if hint < 0.5 and deriv(t, y, p, u, n, dy, work, None, reg, rec[0:0], env) < 0.5:
        return 0.0
    deriv(t, y, p, u, n, dy, work, None, None, rec, env)
    if rec[0] <= 0.0 or rec[1] <= 0.0:
        return deriv(t, y, p, u, n, dy, work, None, reg, rec[0:0], env)
    for j in range(n + 1):
        reg[j] = REG_PULL
    return 1.0


@nb.njit(**_JIT)
def _step_events_core(t, y, p, u, n, dt, buf, k1_row, want_k1, brake, L_max, s, env):
    """One RK4 step of dt [s] from time t, in place, with the segments' regime switches
    located (slack on). Inside a step every segment keeps the regime of the step's start
    (MODE_FROZEN: the right-hand side is smooth, RK4 keeps its order; with every segment
    pulling that is MODE_BILATERAL, the arithmetic of the taut tether); after the step the
    regimes of the end state are compared with the frozen ones (one comparison per segment).
    On a change the step is redone from its start up to the earliest switch, located on
    Psi(tau) = min_j psi_j(y(tau)) (the frozen regimes' event functions along the re-stepped
    RK4 solution) by the Illinois method to EV_PSI_TOL; the step ends just past it (Psi < 0:
    the switched segment is strictly in its new regime) and the rest of dt continues from
    there with the new regimes. Accepted pieces end with :func:`_post_step`.

    ``k1_row`` >= 0: buf[k1_row] holds k1 of y, its regimes in buf[ROW_REG] and the all-pulling
    flag in buf[ROW_STATS, 8] (from the previous step's end); -1: none. ``want_k1``: leave k1
    of the end state for the next step (its evaluation is the check). ``s``: stages of the
    RKC2 method (>= 2) or RK4 (< 2), see :func:`_stages`. Returns (status, row, rest):
    status 0 on failure (non-finite state), 1 on success; row: the buffer row holding k1 of
    the end state, or -1; rest: the part of dt not done (> 0 if RKC2 met a segment that does
    not pull)."""
    N = y.shape[0]
    work = buf[5]
    reg, y0 = buf[ROW_REG], buf[ROW_Y0]
    regc, psic = buf[ROW_REGC], buf[ROW_PSIC]
    e = reg[0:0]
    n_seg = n if y[L.off_dsc(n) + L.DSC_RELEASED] > 0.5 else n + 1
    j0 = first_segment(y, n)
    stats = buf[ROW_STATS]  # counters: events located, Illinois iterations, events not located
    rem = dt
    events = 0
    while True:
        if k1_row < 0:
            k1_row = 0
            stats[8] = _deriv_state(t, y, p, u, n, buf[0], work, reg, buf[ROW_REC], env, stats[8])
        k1 = buf[k1_row]
        smode = MODE_BILATERAL if stats[8] > 0.5 else MODE_FROZEN
        if smode == MODE_FROZEN and s >= 2:  # RKC only while every segment pulls (docs/model.md)
            return 1, k1_row, rem
        for i in range(N):
            y0[i] = y[i]
        if not _stages(t, y0, y, p, u, n, rem, buf, k1, smode, s, env):
            return 0, -1, 0.0
        _post_step(y, p, n, brake, L_max)
        if want_k1:
            row_n = ROW_K1N if k1_row == 0 else 0
            pull_n = _deriv_state(t + rem, y, p, u, n, buf[row_n], work, regc, buf[ROW_REC], env, stats[8])
            changed = _regimes_changed(reg, regc, j0, n_seg)
        elif smode == MODE_BILATERAL and s < 2 and _taut_step_certain(y, buf[4], buf[ROW_REC], p, u, n, n_seg):
            changed = False
        else:
            stats[5] += 1.0
            changed = segment_regimes(y, p, u, n, work, reg, regc, e) > 0.5
        if changed and events >= EV_MAX_EVENTS:
            changed = False
            stats[2] += 1.0
        fb = 0.0
        if changed:
            # psi of the frozen regimes at the end state
            segment_regimes(y, p, u, n, work, reg, regc, psic)
            fb = _psi_min(psic, j0, n_seg)
            changed = fb < 0.0
        if not changed:
            if want_k1:
                for j in range(n + 1):
                    reg[j] = regc[j]
                stats[8] = pull_n
                return 1, row_n, 0.0
            return 1, -1, 0.0
        events += 1
        stats[0] += 1.0
        # Illinois on Psi over (0, rem): Psi(0) >= 0 (the start's regimes), Psi(rem) = fb < 0
        segment_regimes(y0, p, u, n, work, reg, regc, psic)
        a, fa = 0.0, max(_psi_min(psic, j0, n_seg), 0.0)
        b, fb_true = rem, fb
        side = 0
        at_b = True  # y holds the re-stepped state at tau = b
        for _it in range(EV_MAX_IT):
            c = b - fb * (b - a) / (fb - fa)
            if not (a < c < b):
                c = 0.5 * (a + b)
            if not _stages(t, y0, y, p, u, n, c, buf, k1, smode, s, env):
                return 0, -1, 0.0
            _post_step(y, p, n, brake, L_max)
            segment_regimes(y, p, u, n, work, reg, regc, psic)
            fc = _psi_min(psic, j0, n_seg)
            stats[1] += 1.0
            if fc < 0.0:
                b, fb, fb_true = c, fc, fc
                at_b = True
                if side == -1:
                    fa *= 0.5
                side = -1
            else:
                a, fa = c, fc
                at_b = False
                if side == 1:
                    fb *= 0.5
                side = 1
            if -fb_true <= EV_PSI_TOL or b - a <= EV_T_TOL * dt:
                break
        if -fb_true > stats[3]:
            stats[3] = -fb_true
        if not at_b:
            if not _stages(t, y0, y, p, u, n, b, buf, k1, smode, s, env):
                return 0, -1, 0.0
            _post_step(y, p, n, brake, L_max)
        y[L.off_dsc(n) + L.DSC_SNAPPED] = 1.0
        t += b
        rem -= b
        k1_row = int(-1)
        if rem <= EV_T_TOL * dt:
            if want_k1:
                stats[8] = _deriv_state(t, y, p, u, n, buf[0], work, reg, buf[ROW_REC], env, stats[8])
                return 1, 0, 0.0
            return 1, -1, 0.0


@nb.njit(**_JIT)
def rk4_step_events(t, y, p, u, n, dt, buf, k1_row, want_k1, brake, L_max, s, env):
    """One step of dt [s] with the slack switches located (:func:`_step_events_core`, whose
    docstring has the details). With RKC2 chosen for the call (``s`` >= 2 stages) the
    stabilised step runs only while every segment pulls; from a state where one does not (or
    after a switch inside the step) the rest of dt is done in RK4 pieces at RK4's stability
    limit. Returns (status, row): status 0 on failure (non-finite state), 1 on success; row:
    the buffer row holding k1 of the end state, or -1."""
    st, k1_row, rem = _step_events_core(t, y, p, u, n, dt, buf, k1_row, want_k1, brake, L_max, s, env)
    if st == 0 or rem <= 0.0:
        return st, k1_row
    m = int(math.ceil(rkc_beta(s) / (RKC_SAFETY * 2.0) * rem / dt))
    if m < 1:
        m = 1
    h = rem / m
    t1 = t + (dt - rem)
    for i in range(m):
        st, k1_row, _r = _step_events_core(t1 + i * h, y, p, u, n, h, buf, k1_row,
                                           want_k1 or i < m - 1, brake, L_max, int(0), env)
        if st == 0:
            break
    if st == 0:
        return 0, -1
    return 1, k1_row if want_k1 else -1


@nb.njit(**_JIT)
def winch_rate(y, p, u, n):
    """The winch's pay-out rate [m/s] for the commanded v_reel: v_reel, or 0 when the spool is
    empty (L >= L_max, paying out), the tether is at its shortest (L <= L_min, reeling in) or
    was cut."""
    Ld = y[L.off_dep(n)]
    v = u[L.U_V_REEL]
    if y[L.off_dsc(n) + L.DSC_CUT] > 0.5:
        return 0.0
    if (v > 0.0 and Ld >= p[L.P_LMAX]) or (v < 0.0 and Ld <= p[L.P_LMIN]):
        return 0.0
    return v


@nb.njit(**_JIT)
def _advance(y, p, u, n, h, nsub, buf, t0, s_rkc, locate, env):
    """Advance y in place by nsub RK4 steps of h/nsub from time t0 [s] with the inputs u held.

    Winch (deployer 0): dL/dt is set to the commanded rate at the start (:func:`winch_rate`);
    when L reaches L_max (or L_min) inside a sub-step the sub-step is split at that instant
    (exact: dL/dt is constant) and the spool stops there: the tether's material stops leaving
    and the beads' motion loads it (the snap load comes from the tension law, not a clip).
    Brake (deployer 1): the spool rate is a state; it sticks at 0 (never reels in) and stops
    at L_max (located to first order in the sub-step).

    Slack on: the segments' regime switches (slack / pulling / unloading) are located inside
    the sub-steps (:func:`rk4_step_events`), so RK4 keeps its order through slack episodes.

    ``s_rkc`` >= 2: the sub-steps are stabilised RKC2 steps of that many stages while every
    segment pulls (:func:`rk4_step_events`, slack on). ``locate`` False: no event location (a
    step beyond RK4's stability limit: an unstable run must diverge, not be kept finite by
    the switches that cut its steps into pieces).

    ``env``: None (vacuum, point-mass Earth: compiled without the environment's terms) or the
    parameter vector p (``gravity``, ``atmosphere`` on), see :func:`deriv`.

    ``buf``: scratch of shape (N_BUF_ROWS, len(y)), see :func:`make_buffers`. Returns 0 on
    success, 1 if the state became non-finite (y is then undefined: keep a copy to roll back).
    """
    idep = L.off_dep(n)
    brake = p[L.P_DEPLOYER] > 0.5
    L_max, L_min = p[L.P_LMAX], p[L.P_LMIN]
    events = p[L.P_SLACK] > 0.5 and locate
    if not brake:
        y[idep + 1] = winch_rate(y, p, u, n)
    dt = h / nsub
    t = t0
    k1_row = int(-1)
    for s in range(nsub):
        Ldot = y[idep + 1]
        rem = dt
        if not brake and Ldot != 0.0:
            lim = L_max if Ldot > 0.0 else L_min
            t_hit = (lim - y[idep]) / Ldot
            if t_hit < dt:
                if t_hit > 0.0:
                    if events:
                        st, k1_row = rk4_step_events(t, y, p, u, n, t_hit, buf, k1_row, bool(False), brake, L_max, s_rkc, env)
                        if st == 0:
                            return 1
                    else:
                        if not rk4_step(t, y, p, u, n, t_hit, buf, env):
                            return 1
                        _normalise_quaternions(y, n)
                    t += t_hit
                    rem = dt - t_hit
                y[idep] = lim
                y[idep + 1] = 0.0
                k1_row = int(-1)
        if events:
            st, k1_row = rk4_step_events(t, y, p, u, n, rem, buf, k1_row, s < nsub - 1, brake, L_max, s_rkc, env)
            if st == 0:
                return 1
            t += rem
            continue
        if not rk4_step(t, y, p, u, n, rem, buf, env):
            return 1
        t += rem
        _post_step(y, p, n, brake, L_max)
    return 0


@nb.njit(**_JIT)
def rk4_advance(y, p, u, n, h, nsub, buf, t0=0.0, s_rkc=0, locate=True, env=None):
    """Advance y in place by nsub steps of h/nsub from time t0 [s] with the inputs u held
    (:func:`_advance`, whose docstring has the details; ``env`` None: vacuum, else p)."""
    if env is None:
        return _advance(y, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), None)
    return _advance(y, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), env)


@nb.njit(**_JIT)
def rk4_try(y, y_new, p, u, n, h, nsub, buf, t0=0.0, s_rkc=0, locate=True, env=None):
    """:func:`rk4_advance` on a copy: y_new = y advanced by h; y is left untouched.
    Returns 0 on success, 1 if y_new became non-finite (then discard y_new)."""
    for i in range(y.shape[0]):
        y_new[i] = y[i]
    if env is None:
        return _advance(y_new, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), None)
    return _advance(y_new, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), env)


@nb.njit(**_JIT)
def rk4_try_sensors(y, y_new, p, u, n, h, nsub, buf, out, l_S_eq, t0=0.0, s_rkc=0, locate=True, env=None):
    """:func:`rk4_try`, then on success the winch sensors of y_new into ``out`` (level
    OUT_SENSORS of :func:`compute_outputs_work`): one call per communication step."""
    for i in range(y.shape[0]):
        y_new[i] = y[i]
    if env is None:
        st = _advance(y_new, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), None)
    else:
        st = _advance(y_new, p, u, n, h, nsub, buf, float(t0), int(s_rkc), bool(locate), env)
    if st == 0:
        compute_outputs_work(y_new, p, u[L.U_F_ACT], n, l_S_eq, out, OUT_SENSORS, buf[5])
    return st


@nb.njit(**_JIT)
def _highest_rate(p, n, L_dep):
    """:func:`highest_rate` (compiled: the stepping kernel's step choice calls it; the Python
    function is this one)."""
    m = p[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    c = p[L.P_EA] / l0
    d = p[L.P_D] / l0
    k, b = 4.0 * c / m, 4.0 * d / m
    disc = b * b - 4.0 * k
    if disc < 0.0:
        return math.sqrt(k)
    return 0.5 * (b + math.sqrt(disc))


@nb.njit(**_JIT)
def _auto_max_step(p, n, L_dep, snapped):
    """:func:`auto_max_step` (compiled: the stepping kernel's step choice calls it; the Python
    function is this one)."""
    m = p[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    k, b = 4.0 * p[L.P_EA] / l0 / m, 4.0 * p[L.P_D] / l0 / m
    if b * b - 4.0 * k >= 0.0:
        factor = RK4_STEP_FACTOR_REAL
    else:
        factor = RK4_STEP_FACTOR
        if snapped:
            zeta = 0.5 * b / math.sqrt(k)
            z = RK4_ZETA_FRACTION * zeta
            if RK4_ZETA_FLOOR > z:  # max(z, floor)
                z = RK4_ZETA_FLOOR
            f2 = (144.0 * z) ** 0.2
            if f2 < factor:  # min(factor, f2)
                factor = f2
    return factor / _highest_rate(p, n, L_dep)


@nb.njit(**_JIT)
def step_choice(y, p, u, n, h, stabilised, ch):
    """The automatic internal step for a communication step h [s] from state y with the inputs u
    (the choice the model made in Python before, compiled: the same doubles): the shortest
    deployed length over the step L_lo (the winch's commanded rate u[1] over h, clipped to [L_min, L_max]; a
    brake only pays out), then RKC2 (:func:`rkc_choice`) while paying out or at fixed length
    with ``stabilised``, else RK4 at :func:`auto_max_step` (snapped: ``DSC_SNAPPED``). Writes
    ch[2] = RKC2 stages (0: RK4), ch[3] = 1.0 if the slack switches are located, ch[4] = the
    internal step [s]."""
    Ld = y[L.off_dep(n) + L.DEP_L]
    brake = p[L.P_DEPLOYER] > 0.5
    L_min = p[L.P_LMIN]
    v_cmd = u[L.U_V_REEL]
    if brake:
        L_lo = Ld
    else:
        v = v_cmd
        if (v > 0.0 and Ld >= p[L.P_LMAX]) or (v < 0.0 and Ld <= L_min):
            v = 0.0
        L_lo = Ld + v * h
        if not (L_lo < Ld):  # min(Ld, Ld + v h)
            L_lo = Ld
        if L_min > L_lo:  # max(., L_min)
            L_lo = L_min
    snapped = y[L.off_dsc(n) + L.DSC_SNAPPED] > 0.5
    stab = stabilised and (brake or v_cmd >= 0.0)
    s = 0
    ms = 0.0
    if stab:  # rkc_choice
        ms = _auto_max_step(p, n, L_lo, False)
        m = p[L.P_RHO] * L_lo / n
        l0 = L_lo / (n + 1)
        k, b = 4.0 * p[L.P_EA] / l0 / m, 4.0 * p[L.P_D] / l0 / m
        if b * b - 4.0 * k >= 0.0 and not (h <= RKC_MIN_GAIN * ms):
            ms = h / math.ceil(h / RKC_MAX_STEP - 1e-9)
            need = RKC_SAFETY * ms * _highest_rate(p, n, L_lo)
            s = 2
            while rkc_beta(s) < need:
                s += 1
    if s == 0 and (snapped or not stab):
        ms = _auto_max_step(p, n, L_lo, snapped)
    locate = not (ms * _highest_rate(p, n, Ld) > RK4_STABILITY_LIMIT)
    if s >= 2:
        locate = True
    ch[2] = s
    ch[3] = 1.0 if locate else 0.0
    ch[4] = ms


@nb.njit(**_JIT)
def advance_step(y, y_new, p, u, n, h, buf, out, l_S_eq, t0, ch, env):
    """One communication step in one call: y_new = y advanced by h [s] from time t0 [s] with the
    inputs u held (:func:`rk4_try`; y untouched), then, on success and if ``out`` is not empty,
    the mission sensors of y_new into ``out`` (level OUT_MISSION of :func:`compute_outputs_work`).

    ``ch`` (float64, >= 5): ch[0] the step choice: 0 = as given (ch[2] RKC2 stages, ch[3] locate,
    ch[4] internal step [s]: a user ``max_step``), 1 = automatic (:func:`step_choice`), 2 =
    automatic without the stabilised method; ch[1] is set to the number of sub-steps, ch[2..4]
    to the choice used. Returns 0 on success, 1 if y_new became non-finite (discard it)."""
    if ch[0] > 0.5:
        step_choice(y, p, u, n, h, ch[0] < 1.5, ch)
    nsub = int(math.ceil(h / ch[4] - 1e-9))
    if nsub < 1:
        nsub = 1
    ch[1] = nsub
    for i in range(y.shape[0]):
        y_new[i] = y[i]
    s_rkc, locate = int(ch[2]), ch[3] > 0.5
    if env is None:
        st = _advance(y_new, p, u, n, h, nsub, buf, t0, s_rkc, locate, None)
    else:
        st = _advance(y_new, p, u, n, h, nsub, buf, t0, s_rkc, locate, env)
    if st == 0 and out.shape[0] > 0:
        compute_outputs_work(y_new, p, u[L.U_F_ACT], n, l_S_eq, out, OUT_MISSION, buf[5])
    return st


def make_buffers(n: int) -> np.ndarray:
    """Scratch memory for :func:`rk4_advance` (rows 0-4: stages, row 5: work, rows 6-12: event
    location, see ROW_REG ...; each row at least 128 long, so row 5 also serves
    :func:`compute_outputs_work`, and long enough for the environment's scratch of
    :func:`deriv`)."""
    return np.zeros((N_BUF_ROWS, max(L.state_size(n), 128, W_ENV + N_W_ENV * (n + 2))))


@nb.njit(**_JIT)
def mechanical_energy_work(y, p, n, work):
    """Total mechanical energy [J]: kinetic (translation + rotation), gravity incl. the rigid
    bodies' second-order term (and the J2 term of every body and bead with ``gravity = j2``),
    and tether elastic energy (attached segments; taut ones only when slack). ``work``:
    scratch, len >= 64 (no allocation)."""
    nb_ = n + 2
    iv = L.off_v(n)
    mu = p[L.P_MU]
    EA, slack = p[L.P_EA], p[L.P_SLACK]
    _Ld, _Ldot, l0, m_b, M_S = deployed(y, p, n)
    n_seg = n if y[L.off_dsc(n) + L.DSC_RELEASED] > 0.5 else n + 1
    j0 = first_segment(y, n)
    j2 = p[L.P_GRAV] > 0.5
    R_S = work[0:9].reshape(3, 3)
    R_P = work[9:18].reshape(3, 3)
    att_S, vatt_S, att_P, vatt_P = work[18:21], work[21:24], work[24:27], work[27:30]
    _rigid_body(y, p, n, L.off_q_s(n), L.off_w_s(n), int(0), L.P_IS, L.P_AS, R_S, att_S, vatt_S)
    _rigid_body(y, p, n, L.off_q_p(n), L.off_w_p(n), n + 1, L.P_IP, L.P_AP, R_P, att_P, vatt_P)
    E = 0.0
    for i in range(nb_):
        m = m_b
        if i == 0:
            m = M_S
        elif i == n + 1:
            m = p[L.P_MP]
        b = 3 * i
        v2 = y[iv + b] ** 2 + y[iv + b + 1] ** 2 + y[iv + b + 2] ** 2
        r = math.sqrt(y[b] ** 2 + y[b + 1] ** 2 + y[b + 2] ** 2)
        E += 0.5 * m * v2 - mu * m / r
        if j2:
            E += m * _j2_potential(y[b], y[b + 1], y[b + 2], p)
    for (iw, iI, R, ib) in ((L.off_w_s(n), L.P_IS, R_S, 0), (L.off_w_p(n), L.P_IP, R_P, n + 1)):
        E += 0.5 * (p[iI] * y[iw] ** 2 + p[iI + 1] * y[iw + 1] ** 2 + p[iI + 2] * y[iw + 2] ** 2)
        ix = 3 * ib
        X0, X1, X2 = y[ix], y[ix + 1], y[ix + 2]
        r = math.sqrt(X0 * X0 + X1 * X1 + X2 * X2)
        b0 = (R[0, 0] * X0 + R[1, 0] * X1 + R[2, 0] * X2) / r
        b1 = (R[0, 1] * X0 + R[1, 1] * X1 + R[2, 1] * X2) / r
        b2 = (R[0, 2] * X0 + R[1, 2] * X1 + R[2, 2] * X2) / r
        trI = p[iI] + p[iI + 1] + p[iI + 2]
        eIe = p[iI] * b0 * b0 + p[iI + 1] * b1 * b1 + p[iI + 2] * b2 * b2
        E += -mu / (2.0 * r ** 3) * (trI - 3.0 * eIe)
    for j in range(j0, n_seg):
        if j == 0:
            a = att_S
        else:
            a = y[3 * j:3 * j + 3]
        if j == n:
            b = att_P
        else:
            b = y[3 * (j + 1):3 * (j + 1) + 3]
        l = math.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2)
        dl = l - l0
        if slack > 0.5 and dl < 0.0:
            dl = 0.0
        E += 0.5 * EA / l0 * dl * dl
    return E


#: levels of :func:`compute_outputs_work`
OUT_SENSORS, OUT_NO_ENERGY, OUT_ALL = 0, 1, 2
#: level of :func:`compute_outputs_work` for the mission sensors (``host.MISSION_SENSOR_NAMES``):
#: the winch sensors, then r_P, u_P, w_P, L_dep, dL_dep and theta_P only
OUT_MISSION = 3
#: the outputs written at level OUT_SENSORS: l_S .. T_S (indices 0 .. N_SENSOR_OUT-1)
N_SENSOR_OUT = L.O["T_S"] + 1


@nb.njit(**_JIT)
def compute_outputs_work(y, p, F_act, n, l_S_eq, out, level, work):
    """Every FMU output (layout :func:`fmu_tether.layout.output_names`) into ``out``, for lazy
    callers by ``level``: OUT_SENSORS writes only the winch sensors (outputs 0 ..
    N_SENSOR_OUT-1), OUT_NO_ENERGY everything but ``E_mech`` (the costliest output), OUT_ALL
    everything. ``out`` may be longer than the output array. ``work``: scratch (len >= 128,
    no allocation: the FMU calls this on every step)."""
    iv = L.off_v(n)
    ii = L.off_int(n)
    EA, D, slack = p[L.P_EA], p[L.P_D], p[L.P_SLACK]
    Ld, Ldot, l0, m_b, M_S = deployed(y, p, n)
    brake = p[L.P_DEPLOYER] > 0.5
    released = y[L.off_dsc(n) + L.DSC_RELEASED] > 0.5
    n_seg = n if released else n + 1
    j0 = first_segment(y, n)
    for k in range(64):
        work[k] = 0.0
    R_S = work[0:9].reshape(3, 3)
    R_P = work[9:18].reshape(3, 3)
    att_S, vatt_S, att_P, vatt_P = work[18:21], work[21:24], work[24:27], work[27:30]
    _rigid_body(y, p, n, L.off_q_s(n), L.off_w_s(n), int(0), L.P_IS, L.P_AS, R_S, att_S, vatt_S)
    _rigid_body(y, p, n, L.off_q_p(n), L.off_w_p(n), n + 1, L.P_IP, L.P_AP, R_P, att_P, vatt_P)
    # station orbital frame O: e_r, e_t = e_n x e_r, e_n = h/|h|; frame rate h/|R|^2 (about e_n)
    XS = y[0:3]
    VS = y[iv:iv + 3]
    rS = math.sqrt(XS[0] ** 2 + XS[1] ** 2 + XS[2] ** 2)
    er, en, et = work[64:67], work[67:70], work[70:73]
    s, sv = work[73:76], work[76:79]
    for k in range(3):
        er[k] = XS[k] / rS
    h0 = XS[1] * VS[2] - XS[2] * VS[1]
    h1 = XS[2] * VS[0] - XS[0] * VS[2]
    h2 = XS[0] * VS[1] - XS[1] * VS[0]
    hn = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
    en[0], en[1], en[2] = h0 / hn, h1 / hn, h2 / hn
    et[0] = en[1] * er[2] - en[2] * er[1]
    et[1] = en[2] * er[0] - en[0] * er[2]
    et[2] = en[0] * er[1] - en[1] * er[0]
    wO = hn / (rS * rS)  # frame angular rate about e_n

    # segment 0: station attachment -> bead 1 (or payload attachment when n = 0)
    if n >= 1:
        b1 = y[3:6]
        vb1 = y[iv + 3:iv + 6]
    else:
        b1 = att_P
        vb1 = vatt_P
    for k in range(3):
        s[k] = b1[k] - att_S[k]
        sv[k] = vb1[k] - vatt_S[k]
    l = math.sqrt(s[0] ** 2 + s[1] ** 2 + s[2] ** 2)
    ldot = (s[0] * sv[0] + s[1] * sv[1] + s[2] * sv[2]) / l
    # components in O and their rates relative to O: d/dt_O s = ds/dt - wO e_n x s
    sd = -(s[0] * er[0] + s[1] * er[1] + s[2] * er[2])  # down
    st = s[0] * et[0] + s[1] * et[1] + s[2] * et[2]
    sn = s[0] * en[0] + s[1] * en[1] + s[2] * en[2]
    # e_n x s in O components: e_n x e_r = e_t, e_n x e_t = -e_r ; s = -sd e_r + st e_t + sn e_n
    #   -> e_n x s = -sd e_t - st e_r  => down component +st, along-track -sd
    vd = -(sv[0] * er[0] + sv[1] * er[1] + sv[2] * er[2]) - wO * st
    vt = sv[0] * et[0] + sv[1] * et[1] + sv[2] * et[2] + wO * sd
    vn = sv[0] * en[0] + sv[1] * en[1] + sv[2] * en[2]
    theta = math.atan2(st, sd)
    dtheta = (sd * vt - st * vd) / (sd * sd + st * st)
    rho = math.sqrt(sd * sd + st * st)
    drho = (sd * vd + st * vt) / rho
    phi = math.atan2(sn, rho)
    dphi = (rho * vn - sn * drho) / (rho * rho + sn * sn)
    T_S = segment_force(l, ldot - l * Ldot / ((n + 1) * l0), l0, EA, D, 0.0 if brake else F_act, slack)
    if j0 == 1:  # cut at the deployer
        T_S = 0.0

    out[O_l_S] = l
    out[O_dl_S] = ldot
    out[O_l_S_eq] = l_S_eq
    out[O_theta_S] = theta
    out[O_dtheta_S] = dtheta
    out[O_phi_S] = phi
    out[O_dphi_S] = dphi
    out[O_T_S] = T_S
    if level == OUT_SENSORS:
        return
    if level == OUT_MISSION:  # the capsule's r_P, u_P, w_P and theta_P as below, the spool's L, dL/dt
        ixm = 3 * (n + 1)
        dx0, dx1, dx2 = y[ixm] - XS[0], y[ixm + 1] - XS[1], y[ixm + 2] - XS[2]
        out[O_r_P] = -(dx0 * er[0] + dx1 * er[1] + dx2 * er[2])
        out[O_u_P] = dx0 * et[0] + dx1 * et[1] + dx2 * et[2]
        out[O_w_P] = dx0 * en[0] + dx1 * en[1] + dx2 * en[2]
        out[O_L_dep] = Ld
        out[O_dL_dep] = Ldot
        out[O_theta_P] = math.atan2(out[O_u_P], out[O_r_P])
        return

    # relative positions in O
    ns = L.N_SCALAR_OUT
    for i in range(1, n + 2):
        b = 3 * i
        dx0, dx1, dx2 = y[b] - XS[0], y[b + 1] - XS[1], y[b + 2] - XS[2]
        r_ = -(dx0 * er[0] + dx1 * er[1] + dx2 * er[2])
        u_ = dx0 * et[0] + dx1 * et[1] + dx2 * et[2]
        w_ = dx0 * en[0] + dx1 * en[1] + dx2 * en[2]
        if i == n + 1:
            out[O_r_P] = r_
            out[O_u_P] = u_
            out[O_w_P] = w_
        else:
            out[ns + (i - 1)] = r_
            out[ns + n + (i - 1)] = u_
            out[ns + 2 * n + (i - 1)] = w_

    # payload attitude: symmetry axis (body z) in O; pitch about e_n, roll about e_t
    z0, z1, z2 = R_P[0, 2], R_P[1, 2], R_P[2, 2]
    zr = z0 * er[0] + z1 * er[1] + z2 * er[2]
    zt = z0 * et[0] + z1 * et[1] + z2 * et[2]
    zn = z0 * en[0] + z1 * en[1] + z2 * en[2]
    # right-handed rotations: about +e_n tilts the axis ahead (+e_t), about +e_t towards -e_n
    out[O_beta_P] = math.atan2(zt, zr)
    out[O_gamma_P] = math.atan2(-zn, math.sqrt(zr * zr + zt * zt))

    # energies and integrals
    Om = p[L.P_OMEGA]
    M_P = p[L.P_MP]
    ixP = 3 * (n + 1)
    rv0 = y[iv + ixP] + Om * y[ixP + 1]
    rv1 = y[iv + ixP + 1] - Om * y[ixP]
    rv2 = y[iv + ixP + 2]
    out[O_E_kin_rel] = 0.5 * M_P * (rv0 * rv0 + rv1 * rv1 + rv2 * rv2)
    stretch = 0.0
    for j in range(j0, n_seg):
        if j == 0:
            a = att_S
        else:
            a = y[3 * j:3 * j + 3]
        if j == n:
            b = att_P
        else:
            b = y[3 * (j + 1):3 * (j + 1) + 3]
        stretch += math.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (b[2] - a[2]) ** 2) - l0
    out[O_W_T] = 0.5 * (EA / (l0 * (n_seg - j0))) * stretch * stretch
    out[O_dl_P] = stretch
    out[O_J_E] = y[ii + L.INT_J_E]
    out[O_J_L] = y[ii + L.INT_J_L]
    out[O_W_act] = y[ii + L.INT_W_ACT]
    out[O_W_diss] = y[ii + L.INT_W_DISS]
    if level == OUT_ALL:
        out[O_E_mech] = mechanical_energy_work(y, p, n, work[:64])
    dd0, dd1, dd2 = y[ixP] - XS[0], y[ixP + 1] - XS[1], y[ixP + 2] - XS[2]
    out[O_d_SP] = math.sqrt(dd0 ** 2 + dd1 ** 2 + dd2 ** 2)
    out[O_Omega_orb] = Om

    # mission: deployment, release, the capsule's osculating orbit, absolute states
    idsc = L.off_dsc(n)
    out[O_L_dep] = Ld
    out[O_dL_dep] = Ldot
    out[O_W_reel] = y[ii + L.INT_W_REEL]
    out[O_E_paid] = y[ii + L.INT_E_PAID]
    out[O_released] = 1.0 if released else 0.0
    out[O_t_release] = y[idsc + L.DSC_T_RELEASE]
    rp, ra, e = osculating_orbit(y[ixP:ixP + 3], y[iv + ixP:iv + ixP + 3], p[L.P_MU])
    out[O_perigee_alt_P] = rp - R_EARTH
    out[O_apogee_alt_P] = ra - R_EARTH if ra > 0.0 else -1.0
    out[O_ecc_P] = e
    out[O_x_P] = y[ixP]
    out[O_y_P] = y[ixP + 1]
    out[O_z_P] = y[ixP + 2]
    out[O_vx_P] = y[iv + ixP]
    out[O_vy_P] = y[iv + ixP + 1]
    out[O_vz_P] = y[iv + ixP + 2]
    out[O_x_S] = XS[0]
    out[O_y_S] = XS[1]
    out[O_z_S] = XS[2]
    out[O_vx_S] = VS[0]
    out[O_vy_S] = VS[1]
    out[O_vz_S] = VS[2]
    out[O_theta_P] = math.atan2(out[O_u_P], out[O_r_P])
    out[O_W_aero] = y[ii + L.INT_W_AERO]
    out[O_tether_cut] = float(j0)




@nb.njit(**_JIT)
def osculating_orbit(X, V, mu):
    """Two-body osculating orbit of position X [m], velocity V [m/s]: (perigee radius [m],
    apogee radius [m] or -1 if e >= 1, eccentricity). r_p = h^2/(mu (1 + e)) holds for every
    conic; r_a = h^2/(mu (1 - e)) for closed ones."""
    r = math.sqrt(X[0] ** 2 + X[1] ** 2 + X[2] ** 2)
    v2 = V[0] ** 2 + V[1] ** 2 + V[2] ** 2
    h0 = X[1] * V[2] - X[2] * V[1]
    h1 = X[2] * V[0] - X[0] * V[2]
    h2 = X[0] * V[1] - X[1] * V[0]
    hh = h0 * h0 + h1 * h1 + h2 * h2
    eps = 0.5 * v2 - mu / r
    e2 = 1.0 + 2.0 * eps * hh / (mu * mu)
    e = math.sqrt(e2) if e2 > 0.0 else 0.0
    rp = hh / (mu * (1.0 + e))
    ra = hh / (mu * (1.0 - e)) if e < 1.0 else -1.0
    return rp, ra, e


def highest_rate(p: np.ndarray, n: int, L_dep: float | None = None) -> float:
    """Largest eigenvalue magnitude of the bead chain [1/s] at deployed length L_dep [m]
    (default: the initial L_T): stiffness and damping of the shortest wave, a bead between
    two segments moving against its neighbours."""
    L_dep = p[L.P_LT] if L_dep is None else L_dep
    return _highest_rate(np.asarray(p, dtype=np.float64), int(n), float(L_dep))  # lambda^2 + b lambda + k = 0


def overdamped(p: np.ndarray, n: int, L_dep: float) -> bool:
    """True if the shortest wave of the bead chain at deployed length L_dep [m] is overdamped
    (real eigenvalues: the damping rate 4 D/(l0 m) dominates, short tethers)."""
    m = p[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    k, b = 4.0 * p[L.P_EA] / l0 / m, 4.0 * p[L.P_D] / l0 / m
    return b * b - 4.0 * k >= 0.0


#: stabilised steps (RKC2) for overdamped short tethers: used when the RK4 step would be below
#: h / RKC_MIN_GAIN; the RKC step is at most RKC_MAX_STEP [s] (accuracy of the slow motion and
#: the weakly damped transverse waves), its stage count s the smallest with
#: rkc_beta(s) >= RKC_SAFETY * dt * |lambda_max|
RKC_MIN_GAIN, RKC_MAX_STEP, RKC_SAFETY = 4.0, 0.005, 1.25


def rkc_choice(p: np.ndarray, n: int, L_dep: float, h: float) -> tuple[float, int]:
    """(internal step [s], RKC2 stages) for a communication step h [s] at deployed length L_dep
    [m]; stages 0: RK4 at :func:`auto_max_step`."""
    ms = auto_max_step(p, n, L_dep)
    if not overdamped(p, n, L_dep) or h <= RKC_MIN_GAIN * ms:
        return ms, 0
    dt = h / math.ceil(h / RKC_MAX_STEP - 1e-9)
    need = RKC_SAFETY * dt * highest_rate(p, n, L_dep)
    s = 2
    while rkc_beta(s) < need:
        s += 1
    return dt, s


#: RK4's stability boundary on the axes (2.785 real, 2.828 imaginary): beyond it (a user
#: max_step) the slack switches are not located (``locate`` of :func:`rk4_advance`, set by the model)
RK4_STABILITY_LIMIT = 2.8
#: RK4's stability boundary is |lambda h| ~ 2.8 on both axes; keep a margin.
RK4_STEP_FACTOR = 1.0
#: for a real (overdamped) eigenvalue: RK4 is stable up to |lambda h| = 2.785 on the real axis
RK4_STEP_FACTOR_REAL = 2.0
#: after slack snaps: RK4's numerical damping ratio of the shortest wave at most this fraction
#: of the physical one, and at most RK4_ZETA_FLOOR when the tether is (nearly) undamped
RK4_ZETA_FRACTION, RK4_ZETA_FLOOR = 0.01, 2.0e-6


def auto_max_step(p: np.ndarray, n: int, L_dep: float | None = None, snapped: bool = False) -> float:
    """Internal step [s] chosen from the highest model rate at deployed length L_dep [m]
    (default: the initial L_T); used when ``max_step`` is 0. An overdamped shortest wave (short
    tethers: the damping rate 4 D/(l0 m) grows as 1/L^2) has a real eigenvalue, for which RK4
    allows a larger step than for an oscillatory one.

    ``snapped`` (a slack/taut switch has happened: state ``DSC_SNAPPED``): slack snaps pump
    energy into the shortest waves, which a taut tether leaves empty, and RK4 damps an
    oscillation of frequency w by the damping ratio zeta_num = (w h)^5/144 per unit time
    (|R(i w h)| = 1 - (w h)^6/144 + ...). Then w h is also bounded so that zeta_num <=
    max(RK4_ZETA_FRACTION * zeta, RK4_ZETA_FLOOR) (zeta: the physical damping ratio of that
    wave): the presets' damped tethers (zeta ~ 0.8) keep w h = 1, an undamped one (D_T = 0)
    gets w h ~ 0.2."""
    L_dep = p[L.P_LT] if L_dep is None else L_dep
    return _auto_max_step(np.asarray(p, dtype=np.float64), int(n), float(L_dep), bool(snapped))
