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
``INT`` (4)           integrals: J_E [J s], J_L [J s], W_act [J], W_diss [J]
====================  =========================================================

All offsets are plain integer functions of n so numba kernels and Python share them.
"""
from __future__ import annotations

import numba as nb

# ---------------------------------------------------------------- state layout
N_INT = 4
INT_J_E, INT_J_L, INT_W_ACT, INT_W_DISS = 0, 1, 2, 3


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
def off_int(n):
    return 6 * (n + 2) + 14


@nb.njit(cache=True, inline="always")
def state_size(n):
    return 6 * (n + 2) + 14 + N_INT


# ---------------------------------------------------------- parameter vector p
# The kernel's parameter vector: derived, SI quantities (not the FMU's user parameters).
PARAM_NAMES = (
    "mu",        # gravitational parameter [m^3/s^2]
    "M_S",       # station mass [kg]
    "M_P",       # payload mass [kg]
    "m_bead",    # bead mass rho_T*L_T/n [kg]
    "EA_T",      # axial stiffness [N]
    "D_T",       # strain-rate damping [N s]
    "l0",        # unstretched segment length L_T/(n+1) [m]
    "L_T",       # unstretched tether length [m]
    "slack",     # 1.0: segments cannot push, 0.0: bilateral springs
    "I_S1", "I_S2", "I_S3",  # station principal inertia [kg m^2]
    "I_P1", "I_P2", "I_P3",  # payload principal inertia [kg m^2]
    "a_S1", "a_S2", "a_S3",  # station attachment point, body axes [m]
    "a_P1", "a_P2", "a_P3",  # payload attachment point, body axes [m]
    "Omega",     # reference orbital rate of the equilibrium [rad/s] (about +Z)
)
P = {name: i for i, name in enumerate(PARAM_NAMES)}
N_PARAM = len(PARAM_NAMES)
P_MU, P_MS, P_MP, P_MB, P_EA, P_D, P_L0, P_LT, P_SLACK = range(9)
P_IS, P_IP, P_AS, P_AP = 9, 12, 15, 18
P_OMEGA = 21
assert P["Omega"] == P_OMEGA and P["I_S1"] == P_IS and P["a_P1"] == P_AP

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
