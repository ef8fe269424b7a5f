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
``INT`` (7)           integrals: J_E [J s], J_L [J s], W_act [J], W_diss [J],
                      W_reel [J] (work of the tether on the spool: elastic energy given up by pay-out),
                      E_paid [J] (mechanical energy change by the paid-out tether's mass transport),
                      W_aero [J] (work lost to drag, -integral of the drag forces' power)
``DSC`` (4)           discrete states (zero derivative, changed only at events): released (0/1),
                      t_release [s] (-1 before the release), snapped (0/1: a segment's
                      slack/taut switch has been located; the automatic step then also
                      bounds RK4's numerical damping, see ``dynamics.auto_max_step``),
                      cut (0/1: the tether was cut at the deployer, segment 0 carries nothing)
====================  =========================================================

All offsets are plain integer functions of n; this module is plain data (no compiler): the
numba kernels compile their own copies of the offset functions (``dynamics.L``).
"""
from __future__ import annotations

# ---------------------------------------------------------------- state layout
N_INT = 7
INT_J_E, INT_J_L, INT_W_ACT, INT_W_DISS, INT_W_REEL, INT_E_PAID, INT_W_AERO = 0, 1, 2, 3, 4, 5, 6
N_DEP = 2
DEP_L, DEP_LDOT = 0, 1
N_DSC = 4
DSC_RELEASED, DSC_T_RELEASE, DSC_SNAPPED, DSC_CUT = 0, 1, 2, 3


def n_bodies(n):
    """Number of point masses: station, n beads, payload."""
    return n + 2


def off_x(n):
    return 0


def off_v(n):
    return 3 * (n + 2)


def off_q_s(n):
    return 6 * (n + 2)


def off_w_s(n):
    return 6 * (n + 2) + 4


def off_q_p(n):
    return 6 * (n + 2) + 7


def off_w_p(n):
    return 6 * (n + 2) + 11


def off_dep(n):
    """Offset of the deployment block: y[off_dep] = L [m], y[off_dep + 1] = dL/dt [m/s]."""
    return 6 * (n + 2) + 14


def off_int(n):
    return 6 * (n + 2) + 14 + N_DEP


def off_dsc(n):
    """Offset of the discrete block (released flag, release time)."""
    return 6 * (n + 2) + 14 + N_DEP + N_INT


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
    # low-orbit environment (all 0: point-mass Earth in a vacuum, the default)
    "gravity",   # 0.0: point mass (kepler), 1.0: with J2
    "J2R2",      # J2 * R_eq^2 [m^2] (J2 of the Earth, R_eq its reference radius)
    "k_N1", "k_N2", "k_N3",  # the Earth's rotation axis (unit vector) in frame N
    "atmosphere",  # 0.0: none, 1.0: density table (exponential or msis, tabulated)
    "omega_E",   # Earth rotation rate [rad/s] (the atmosphere co-rotates about k_N)
    "density_scale",  # factor on the density [1]
    "CdD_T",     # tether cross-flow drag: Cd_T * d_T [m]
    "CdA_S",     # station drag area times drag coefficient [m^2]
    "CdA_P",     # capsule drag area times drag coefficient [m^2]
    "R_b",       # ellipsoid polar radius b [m] (geodetic altitude ~ r - b/sqrt(1 - e^2 cos^2 lat_c))
    "e2",        # ellipsoid eccentricity squared [1]
    "atm_h0",    # altitude of the table's first node [m]
    "atm_dh",    # node spacing [m]
    "atm_n",     # number of nodes; (density [kg/m^3], ln-step to the next node) per node follow
)
P = {name: i for i, name in enumerate(PARAM_NAMES)}
P_MU, P_MS, P_MP, P_RHO, P_EA, P_D, P_LMAX, P_LT, P_SLACK = range(9)
P_IS, P_IP, P_AS, P_AP = 9, 12, 15, 18
P_OMEGA, P_LMIN, P_DEPLOYER, P_MSPOOL = 21, 22, 23, 24
P_GRAV, P_J2R2, P_KN, P_ATM, P_OMEGA_E, P_RHO_SCALE, P_CDD_T, P_CDA_S, P_CDA_P = 25, 26, 27, 30, 31, 32, 33, 34, 35
P_RB, P_E2, P_ATM_H0, P_ATM_DH, P_ATM_N = 36, 37, 38, 39, 40
assert P["Omega"] == P_OMEGA and P["I_S1"] == P_IS and P["a_P1"] == P_AP and P["m_spool"] == P_MSPOOL
assert P["gravity"] == P_GRAV and P["k_N1"] == P_KN and P["CdA_P"] == P_CDA_P and P["atm_n"] == P_ATM_N
#: the density table (atm_n pairs: rho_i, ln(rho_i+1/rho_i)) follows the named parameters: p[N_PARAM:]
P_ATM_TABLE = N_PARAM = len(PARAM_NAMES)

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
    ("W_aero", "J", "work lost to drag since t = 0 (tether, station, capsule; -integral of the drag forces' power): E_mech - E_mech(0) = W_act - W_diss - W_reel + E_paid - W_aero"),
    ("tether_cut", "1", "1 after the tether was cut at the deployer (input cut_tether, effective after the release), else 0"),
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
