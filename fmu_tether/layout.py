"""State, parameter and output layouts: defined once, used by the kernel, the FMU and the tools.

State vector ``y`` (all SI, absolute coordinates in the ECI frame N):

====================  =========================================================
slice                 content
====================  =========================================================
``X``  [0, 3nb)       positions of the nb = n + 2 point masses, body-major:
                      body 0 = station S (CM), 1..n = beads, n+1 = payload P (CM) [m]
``V``  [3nb, 6nb)     their velocities [m/s]
``q_S`` (4)           station attitude, unit quaternion (w, x, y, z), body -> N
``w_S`` (3)           station body angular velocity [rad/s]
``q_P`` (4)           payload attitude quaternion, body -> N
``w_P`` (3)           payload body angular velocity [rad/s]
``DEP`` (2)           deployed unstretched tether length L [m] and its rate dL/dt [m/s]
``INT`` (6)           integrals: J_E [J s], J_L [J s], W_act [J], W_diss [J],
                      W_reel [J] (work of the tether on the spool: elastic energy given up by pay-out),
                      E_paid [J] (mechanical energy change by the paid-out tether's mass transport)
``DSC`` (3)           discrete states (zero derivative, changed only at events): released (0/1),
                      t_release [s] (-1 before the release), snapped (0/1: a segment's
                      slack/taut switch has been located; the automatic step then also
                      bounds RK4's numerical damping, see ``dynamics.auto_max_step``)
====================  =========================================================

All offsets are plain integer functions of n so numba kernels and Python share them.
"""
from __future__ import annotations

import numba as nb

# ---------------------------------------------------------------- state layout
N_INT = 6
INT_J_E, INT_J_L, INT_W_ACT, INT_W_DISS, INT_W_REEL, INT_E_PAID = 0, 1, 2, 3, 4, 5
N_DEP = 2
DEP_L, DEP_LDOT = 0, 1
N_DSC = 3
DSC_RELEASED, DSC_T_RELEASE, DSC_SNAPPED = 0, 1, 2


@nb.njit(cache=True, inline="always")
def n_bodies(n):
    """Number of point masses: station, n beads, payload."""
    return n + 2


@nb.njit(cache=True, inline="always")
def off_x(n):
    return 0


@nb.njit(cache=True, inline="always")
def off_v(n):
    return 3 * (n + 2)


@nb.njit(cache=True, inline="always")
def off_q_s(n):
    return 6 * (n + 2)


@nb.njit(cache=True, inline="always")
def off_w_s(n):
    return 6 * (n + 2) + 4


@nb.njit(cache=True, inline="always")
def off_q_p(n):
    return 6 * (n + 2) + 7


@nb.njit(cache=True, inline="always")
def off_w_p(n):
    return 6 * (n + 2) + 11


@nb.njit(cache=True, inline="always")
def off_dep(n):
    """Offset of the deployment block: y[off_dep] = L [m], y[off_dep + 1] = dL/dt [m/s]."""
    return 6 * (n + 2) + 14


@nb.njit(cache=True, inline="always")
def off_int(n):
    return 6 * (n + 2) + 14 + N_DEP


@nb.njit(cache=True, inline="always")
def off_dsc(n):
    """Offset of the discrete block (released flag, release time)."""
    return 6 * (n + 2) + 14 + N_DEP + N_INT


@nb.njit(cache=True, inline="always")
def state_size(n):
    return 6 * (n + 2) + 14 + N_DEP + N_INT + N_DSC


# ---------------------------------------------------------- parameter vector p
# The kernel's parameter vector: derived, SI quantities (not the FMU's user parameters).
PARAM_NAMES = (
    "mu",        # gravitational parameter [m^3/s^2]
    "M_S",       # station mass at t = 0 (the spool's tether included) [kg]
    "M_P",       # payload mass [kg]
    "rho_T",     # tether line density [kg/m] (bead mass rho_T*L/n follows the deployed length L)
    "EA_T",      # axial stiffness [N]
    "D_T",       # strain-rate damping [N s]
    "L_max",     # tether on the spool: pay-out stops at L = L_max [m]
    "L_T",       # unstretched tether length at t = 0 [m]
    "slack",     # 1.0: segments cannot push, 0.0: bilateral springs
    "I_S1", "I_S2", "I_S3",  # station principal inertia [kg m^2]
    "I_P1", "I_P2", "I_P3",  # payload principal inertia [kg m^2]
    "a_S1", "a_S2", "a_S3",  # station attachment point, body axes [m]
    "a_P1", "a_P2", "a_P3",  # payload attachment point, body axes [m]
    "Omega",     # reference orbital rate of the equilibrium [rad/s] (about +Z)
    "L_min",     # shortest length the winch reels in to [m]
    "deployer",  # 0.0: winch (dL/dt = v_reel), 1.0: friction-brake spool
    "m_spool",   # brake spool: effective mass of the spool's rotation at the exit radius, J/r^2 [kg]
)
P = {name: i for i, name in enumerate(PARAM_NAMES)}
N_PARAM = len(PARAM_NAMES)
P_MU, P_MS, P_MP, P_RHO, P_EA, P_D, P_LMAX, P_LT, P_SLACK = range(9)
P_IS, P_IP, P_AS, P_AP = 9, 12, 15, 18
P_OMEGA, P_LMIN, P_DEPLOYER, P_MSPOOL = 21, 22, 23, 24
assert P["Omega"] == P_OMEGA and P["I_S1"] == P_IS and P["a_P1"] == P_AP and P["m_spool"] == P_MSPOOL

#: the kernel's input vector u (held over a communication step)
INPUT_NAMES = ("F_act", "v_reel")
U_F_ACT, U_V_REEL = 0, 1
N_INPUT = len(INPUT_NAMES)
DEPLOYER_CODES = {"winch": 0.0, "brake": 1.0}

# ------------------------------------------------------------ outputs (scalars)
# (name, unit, description). The order is the order of the kernel's output array
# and of /tether/plant/outputs; bead outputs r[i], u[i], w[i] follow the scalars.
SCALAR_OUTPUTS = (
    ("l_S", "m", "winch sensor: length of tether segment 0 (station attachment to bead 1)"),
    ("dl_S", "m/s", "winch sensor: rate of change of l_S"),
    ("l_S_eq", "m", "length of segment 0 at the quasi-static equilibrium (reference for the winch law)"),
    ("theta_S", "rad", "in-plane inclination of segment 0 from the local vertical (positive ahead, +e_t)"),
    ("dtheta_S", "rad/s", "rate of theta_S in the station orbital frame"),
    ("phi_S", "rad", "out-of-plane inclination of segment 0 (positive along the orbit normal)"),
    ("dphi_S", "rad/s", "rate of phi_S in the station orbital frame"),
    ("T_S", "N", "force carried by segment 0, winch force included (tension positive)"),
    ("r_P", "m", "payload depth below the station, -(x_P - x_S).e_r"),
    ("u_P", "m", "payload in-plane transverse displacement, (x_P - x_S).e_t"),
    ("w_P", "m", "payload out-of-plane displacement, (x_P - x_S).e_n"),
    ("beta_P", "rad", "payload pitch about the orbit normal relative to the orbital frame"),
    ("gamma_P", "rad", "payload roll about the along-track axis relative to the orbital frame"),
    ("E_kin_rel", "J", "0.5*M_P*|v_P - Omega x R_P|^2, payload kinetic energy relative to the rotating reference"),
    ("W_T", "J", "0.5*(EA_T/L_T)*dl_P^2, dl_P = total tether stretch"),
    ("J_E", "J.s", "time integral of E_kin_rel + W_T (the paper's energy criterion)"),
    ("J_L", "J.s", "time integral of 0.5*M_P*(dd/dt)^2 + W_T, d = |x_P - x_S| (longitudinal criterion)"),
    ("E_mech", "J", "total mechanical energy: kinetic + gravitational (incl. rigid-body 2nd order) + elastic"),
    ("W_act", "J", "work done by the winch force on the system since t = 0"),
    ("W_diss", "J", "energy removed by tether damping (and slack clipping) since t = 0"),
    ("dl_P", "m", "total tether stretch: sum of segment lengths minus L_T"),
    ("d_SP", "m", "station-payload distance |x_P - x_S|"),
    ("Omega_orb", "rad/s", "orbital rate of the equilibrium used for normalisation"),
    ("L_dep", "m", "deployed unstretched tether length L"),
    ("dL_dep", "m/s", "pay-out rate dL/dt (> 0 pays out)"),
    ("W_reel", "J", "work done by the tether on the spool since t = 0: the elastic energy given up by the pay-out, sum_j T_el,j (1 + eps_j/2) dl0/dt (= T dL/dt for a uniform tension)"),
    ("E_paid", "J", "mechanical energy change by the paid-out tether's mass transport since t = 0 (station -> beads, at the upwind velocity: includes the inelastic mixing loss)"),
    ("released", "1", "1 after the capsule was released from the tether, else 0"),
    ("t_release", "s", "time of the release; -1 before the release"),
    ("perigee_alt_P", "m", "capsule's osculating two-body perigee altitude above the 6371 km sphere"),
    ("apogee_alt_P", "m", "capsule's osculating two-body apogee altitude above the 6371 km sphere; -1 if the orbit is not closed (e >= 1)"),
    ("ecc_P", "1", "capsule's osculating two-body eccentricity"),
    ("x_P", "m", "capsule CM position in the ECI frame N, X"),
    ("y_P", "m", "capsule CM position in the ECI frame N, Y"),
    ("z_P", "m", "capsule CM position in the ECI frame N, Z (orbit normal)"),
    ("vx_P", "m/s", "capsule CM velocity in N, X"),
    ("vy_P", "m/s", "capsule CM velocity in N, Y"),
    ("vz_P", "m/s", "capsule CM velocity in N, Z"),
    ("x_S", "m", "station CM position in the ECI frame N, X"),
    ("y_S", "m", "station CM position in the ECI frame N, Y"),
    ("z_S", "m", "station CM position in the ECI frame N, Z (orbit normal)"),
    ("vx_S", "m/s", "station CM velocity in N, X"),
    ("vy_S", "m/s", "station CM velocity in N, Y"),
    ("vz_S", "m/s", "station CM velocity in N, Z"),
    ("theta_P", "rad", "in-plane angle of the station-capsule chord from the local vertical, atan2(u_P, r_P) (positive ahead)"),
)
SCALAR_NAMES = tuple(s[0] for s in SCALAR_OUTPUTS)
O = {name: i for i, name in enumerate(SCALAR_NAMES)}
N_SCALAR_OUT = len(SCALAR_OUTPUTS)
BEAD_QUANTITIES = (
    ("r", "m", "depth of bead {i} below the station"),
    ("u", "m", "in-plane transverse displacement of bead {i}"),
    ("w", "m", "out-of-plane displacement of bead {i}"),
)


def n_outputs(n: int) -> int:
    """Length of the kernel's output array for n beads."""
    return N_SCALAR_OUT + 3 * n


def output_names(n: int) -> list[str]:
    """All output names in array order: the scalars, then r[1..n], u[1..n], w[1..n]."""
    names = list(SCALAR_NAMES)
    for q, _, _ in BEAD_QUANTITIES:
        names += [f"{q}[{i}]" for i in range(1, n + 1)]
    return names


def output_index(name: str, n: int) -> int:
    """Index of an output name in the output array."""
    return output_names(n).index(name)
