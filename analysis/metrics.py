"""Criteria, energy decay, modal frequencies and extremes from sampled time series.

Pure numpy/scipy on plain arrays (no recording, no ROS): the same functions serve recorded
MCAP series (:mod:`analysis.report`), the offline closed loop and the tests.

Units: time ``t`` [s], energies [J], criteria [J s], angles [rad], forces [N]. Frequencies are
returned as angular rates [rad/s] and *normalised by the orbital rate* ``omega_orb`` (the paper's
``omega_0 = omega / omega_orb``), which is how the paper quotes them (libration 1.758,
first longitudinal 55.7).

Frequency estimator (:func:`dominant_frequency`): remove mean and linear trend, apply a Hann
window, zero-pad (x8 by default), take the largest *local maximum* of the magnitude spectrum
inside the requested band that is not a window side lobe of a stronger peak nearby, refine it
by parabolic interpolation of the log magnitude, then by a weighted least-squares fit of a
(possibly decaying) sinusoid plus a linear trend, with the frequency free within one FFT
resolution bin (variable projection: the linear coefficients are solved exactly for every trial
frequency). The fit resolves frequencies well below one bin: five libration cycles in three
orbits give the libration rate to about 0.1 %.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = [
    "trapezoid", "window_integral", "J_E", "J_L", "integral_between", "relative_difference",
    "W_T_decay", "DecayFit", "dominant_frequency", "spectral_peaks", "FrequencyEstimate",
    "string_motion", "attitude_excursions", "tension_extremes", "slack_time", "deployment_metrics",
]


# ------------------------------------------------------------------ criteria
def _window(t: np.ndarray, t0: float | None, t1: float | None) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    lo = -np.inf if t0 is None else t0
    hi = np.inf if t1 is None else t1
    if lo > hi:
        raise ValueError(f"empty window: t0 = {t0} > t1 = {t1}")
    return (t >= lo - 1e-12) & (t <= hi + 1e-12)


def trapezoid(t, y) -> float:
    """Trapezoidal integral of samples y(t) [unit of y times s]."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.shape != y.shape:
        raise ValueError(f"t and y differ in length: {t.shape} vs {y.shape}")
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def window_integral(t, y, t0: float | None = None, t1: float | None = None) -> float:
    """Trapezoidal integral of y over the samples with t0 <= t <= t1 (None = open end)."""
    m = _window(t, t0, t1)
    return trapezoid(np.asarray(t, float)[m], np.asarray(y, float)[m])


def J_E(t, E_kin_rel, W_T, t0: float | None = None, t1: float | None = None) -> float:
    """The paper's energy criterion over a window: int (E_kin_rel + W_T) dt [J s].

    ``E_kin_rel`` = 0.5*M_P*|v_P - Omega x R_P|^2 [J], ``W_T`` = 0.5*(EA_T/L_T)*dl_P^2 [J],
    both as recorded on /tether/plant/outputs."""
    return window_integral(t, np.asarray(E_kin_rel, float) + np.asarray(W_T, float), t0, t1)


def J_L(t, d_SP, W_T, M_P: float, t0: float | None = None, t1: float | None = None) -> float:
    """Longitudinal criterion over a window: int (0.5*M_P*(dd/dt)^2 + W_T) dt [J s], with
    d = d_SP the station-payload distance [m] differentiated numerically (second-order
    central differences), M_P the payload mass [kg]. Sampling must resolve the longitudinal
    vibration; the FMU's exact integral is the reference (see :func:`integral_between`)."""
    t = np.asarray(t, float)
    d = np.asarray(d_SP, float)
    dd = np.gradient(d, t, edge_order=2) if t.size >= 3 else np.zeros_like(d)
    return window_integral(t, 0.5 * M_P * dd ** 2 + np.asarray(W_T, float), t0, t1)


def integral_between(t, J_cum, t0: float | None = None, t1: float | None = None) -> float:
    """Window value of a cumulative integral output (the FMU's ``J_E`` / ``J_L`` [J s]):
    J(t1) - J(t0), linearly interpolated between samples."""
    t = np.asarray(t, float)
    J = np.asarray(J_cum, float)
    a = J[0] if t0 is None else float(np.interp(t0, t, J))
    b = J[-1] if t1 is None else float(np.interp(t1, t, J))
    return float(b - a)


def relative_difference(a: float, b: float) -> float:
    """|a - b| / max(|a|, |b|) (0 when both are 0)."""
    s = max(abs(a), abs(b))
    return 0.0 if s == 0 else abs(a - b) / s


# ------------------------------------------------------------- energy decay
@dataclass
class DecayFit:
    """Decay of the tether's vibration energy: the oscillating part of W_T(t).

    W_T = W_slow + W_vib: ``W_slow`` is W_T averaged over one vibration period (the stretch
    the slow swing needs), ``W_vib`` the rest; the envelope of |W_vib| (its maximum in each
    period-long window) is fitted by env ~ A*exp(-rate*t)."""

    rate: float  # 1/s, decay rate of the envelope (negative = growing; nan = not measurable)
    half_life: float  # s, ln 2 / rate (inf unless decaying)
    period: float  # s, period of the W_T oscillation used for the windows
    peak: float  # J, max W_T
    final: float  # J, W_T at the end
    first: float  # J, envelope of the vibration part in the first window
    last: float  # J, ... in the last window
    ratio: float  # last/first (smaller = better damped)
    t_env: np.ndarray  # s, times of the window maxima
    env: np.ndarray  # J, envelope of |W_vib|

    def as_dict(self) -> dict:
        d = asdict(self)
        d.pop("t_env")
        d.pop("env")
        return d


def _moving_average(x: np.ndarray, m: int) -> np.ndarray:
    """Centred moving average over m samples (fewer at the ends)."""
    if m <= 1:
        return x.copy()
    c = np.cumsum(np.concatenate(([0.0], x)))
    k = np.arange(x.size)
    lo = np.clip(k - m // 2, 0, x.size)  # centred, truncated at the ends
    hi = np.clip(k - m // 2 + m, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def W_T_decay(t, W_T, period: float | None = None) -> DecayFit:
    """Decay of the longitudinal vibration energy in W_T [J] (see :class:`DecayFit`).

    ``period`` [s] of the W_T oscillation: None = the dominant one found in W_T itself."""
    t, W, h = _prepare(t, W_T)
    if period is None:
        try:
            est = dominant_frequency(t, W, 1.0, refine=False)
            period = 2.0 * math.pi / est.omega
        except ValueError:
            period = (t[-1] - t[0]) / 20.0
    if not (period > 0 and math.isfinite(period)):
        raise ValueError(f"period must be > 0 s, not {period}")
    m = max(1, int(round(period / h)))
    vib = W - _moving_average(W, m)
    half = m // 2
    core = slice(half, W.size - half) if W.size > 2 * half + 2 else slice(0, W.size)
    tc, vc = t[core], np.abs(vib[core])
    t_env, env = [], []
    for a in range(0, tc.size - m + 1, m):
        j = a + int(np.argmax(vc[a:a + m]))
        t_env.append(tc[j])
        env.append(vc[j])
    t_env, env = np.array(t_env), np.array(env)
    rate = math.nan
    ok = env > 1e-12 * max(1.0, float(np.max(np.abs(W))))
    if np.count_nonzero(ok) >= 3:
        slope, _ = np.polyfit(t_env[ok], np.log(env[ok]), 1)
        rate = float(-slope)
    hl = (math.log(2.0) / rate) if (math.isfinite(rate) and rate > 0) else math.inf
    first = float(env[0]) if env.size else math.nan
    last = float(env[-1]) if env.size else math.nan
    ratio = last / first if env.size and first > 0 else math.nan
    return DecayFit(rate=rate, half_life=hl, period=float(period), peak=float(W.max()), final=float(W[-1]),
                    first=first, last=last, ratio=ratio, t_env=t_env, env=env)


# -------------------------------------------------------------- frequencies
@dataclass
class FrequencyEstimate:
    """A dominant frequency: normalised ``nu = omega/omega_orb``; ``omega`` [rad/s]."""

    nu: float  # omega / omega_orb (the paper's normalised frequency)
    omega: float  # rad/s
    amplitude: float  # amplitude of the fitted sinusoid (unit of the signal), at mid-window
    decay: float  # 1/s, fitted exponential decay rate of the sinusoid (0 = steady)
    nu_fft: float  # the interpolated FFT peak before the least-squares refinement
    resolution: float  # one FFT bin of the record, normalised (2*pi/T / omega_orb)
    cycles: float  # cycles of this frequency in the record

    def as_dict(self) -> dict:
        return asdict(self)


def _prepare(t, x):
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    if t.ndim != 1 or t.shape != x.shape:
        raise ValueError(f"t and x must be 1-D of equal length, got {t.shape} and {x.shape}")
    good = np.isfinite(t) & np.isfinite(x)
    t, x = t[good], x[good]
    if t.size < 16:
        raise ValueError(f"need at least 16 finite samples for a frequency estimate, got {t.size}")
    dt = np.diff(t)
    h = float(np.median(dt))
    if not (h > 0) or np.max(np.abs(dt - h)) > 1e-6 * max(h, 1.0) + 1e-9 * abs(t[-1]):
        # unevenly sampled (e.g. a truncated or merged recording): resample onto a uniform grid
        h = (t[-1] - t[0]) / (t.size - 1)
        tu = t[0] + h * np.arange(t.size)
        x = np.interp(tu, t, x)
        t = tu
    return t, x, h


def _spectrum(t, x, h, pad):
    N = x.size
    xd = x - np.polyval(np.polyfit(t - t[0], x, 1), t - t[0])
    w = np.hanning(N)
    nfft = 1 << int(math.ceil(math.log2(N * pad)))
    X = np.abs(np.fft.rfft(xd * w, nfft))
    om = 2.0 * math.pi * np.fft.rfftfreq(nfft, h)
    return om, X, nfft / N  # bins per native resolution bin


def _local_peaks(X, bins_per_res):
    """Indices of local maxima that are not window side lobes of a stronger peak.

    Hann side lobes fall from -31.5 dB (2.7 %) at 2.5 bins as 1/d^3; a local maximum is taken
    as a side lobe when it lies below ``0.06*(2.5/d)^2`` of one of the 50 strongest peaks at a
    distance of d native bins (a generous bound: leakage from several peaks adds up)."""
    i = np.flatnonzero((X[1:-1] > X[:-2]) & (X[1:-1] >= X[2:])) + 1
    if i.size == 0:
        return i
    parents = i[np.argsort(X[i])[::-1][:50]]
    d = np.abs(i[:, None] - parents[None, :]) / bins_per_res  # native bins
    with np.errstate(divide="ignore"):
        bound = np.where(d >= 1.0, 0.06 * (2.5 / np.maximum(d, 1.0)) ** 2, 1.0)
    bound = np.minimum(bound, 1.0) * X[parents][None, :]
    bound[d == 0] = 0.0  # a peak is not its own side lobe
    side = np.any(X[i][:, None] < bound, axis=1)
    return i[~side]


def _interp_peak(om, X, j):
    if 0 < j < X.size - 1 and X[j - 1] > 0 and X[j] > 0 and X[j + 1] > 0:
        a, b, c = np.log(X[j - 1]), np.log(X[j]), np.log(X[j + 1])
        den = a - 2 * b + c
        d = 0.5 * (a - c) / den if den != 0 else 0.0
        d = float(np.clip(d, -0.5, 0.5))
        return om[j] + d * (om[1] - om[0])
    return om[j]


def _sine_fit(t, x, om0, dom, decaying=True):
    """Weighted variable-projection fit of x ~ c0 + c1*t + e^(-s*(t-tm))*(a cos + b sin)(om t).
    Returns (om, s, amplitude)."""
    tm = 0.5 * (t[0] + t[-1])
    tc = t - tm
    T = t[-1] - t[0]
    w = np.sqrt(np.hanning(t.size) + 1e-3)
    xs = x * w

    def basis(p):
        om, s = p[0], (p[1] if decaying else 0.0)
        e = np.exp(-s * tc)
        return np.column_stack([np.ones_like(tc), tc / T, e * np.cos(om * tc), e * np.sin(om * tc)])

    def resid(p):
        A = basis(p) * w[:, None]
        c, *_ = np.linalg.lstsq(A, xs, rcond=None)
        return A @ c - xs

    smax = 6.0 / T  # e^{+-3} over the record at most
    p0 = [om0, 0.0] if decaying else [om0]
    lb = [max(om0 - dom, 1e-12)] + ([-smax] if decaying else [])
    ub = [om0 + dom] + ([smax] if decaying else [])
    from scipy.optimize import least_squares  # here, at the first fit: 0.4 s that importing the module skips

    sol = least_squares(resid, p0, bounds=(lb, ub), x_scale=[dom] + ([smax] if decaying else []),
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    A = basis(sol.x) * w[:, None]
    c, *_ = np.linalg.lstsq(A, xs, rcond=None)
    return float(sol.x[0]), (float(sol.x[1]) if decaying else 0.0), float(math.hypot(c[2], c[3]))


def spectral_peaks(t, x, omega_orb: float = 1.0, band: tuple[float, float] | None = None, k: int = 5,
                   pad: int = 8) -> list[tuple[float, float]]:
    """The k strongest genuine spectral peaks (interpolated) as (nu, relative magnitude),
    nu = omega/omega_orb, within ``band`` (normalised; None = everything above the DC lobe)."""
    t, x, h = _prepare(t, x)
    om, X, bpr = _spectrum(t, x, h, pad)
    peaks = _peaks_in_band(om, X, bpr, t, omega_orb, band)
    if peaks.size == 0:
        return []
    order = peaks[np.argsort(X[peaks])[::-1]][:k]
    top = X[order[0]]
    return [(float(_interp_peak(om, X, j) / omega_orb), float(X[j] / top)) for j in order]


def _peaks_in_band(om, X, bpr, t, omega_orb, band):
    peaks = _local_peaks(X, bpr)
    res = 2.0 * math.pi / (t[-1] - t[0])
    lo = 2.0 * res  # Hann main lobe of the (detrended) mean
    hi = np.inf
    if band is not None:
        lo = max(lo, band[0] * omega_orb)
        hi = band[1] * omega_orb
    return peaks[(om[peaks] >= lo) & (om[peaks] <= hi)]


def dominant_frequency(t, x, omega_orb: float = 1.0, band: tuple[float, float] | None = None,
                       pad: int = 8, refine: bool = True) -> FrequencyEstimate:
    """Dominant oscillation frequency of x(t), normalised by ``omega_orb`` [rad/s].

    ``band`` = (lo, hi) in normalised units restricts the search (e.g. (0.5, 5) for the
    libration, (20, 200) for the first longitudinal mode). Raises ValueError when the signal
    has no spectral peak in the band (e.g. a constant)."""
    if not (omega_orb > 0 and math.isfinite(omega_orb)):
        raise ValueError(f"omega_orb must be a positive rate [rad/s], not {omega_orb}")
    t, x, h = _prepare(t, x)
    if np.ptp(x) == 0:
        raise ValueError("constant signal: no oscillation to measure")
    om, X, bpr = _spectrum(t, x, h, pad)
    peaks = _peaks_in_band(om, X, bpr, t, omega_orb, band)
    if peaks.size == 0:
        raise ValueError(f"no spectral peak in the band {band} (normalised by omega_orb)")
    j = int(peaks[np.argmax(X[peaks])])
    om_fft = _interp_peak(om, X, j)
    T = t[-1] - t[0]
    res = 2.0 * math.pi / T
    om_fit, s, amp = om_fft, 0.0, math.nan
    if refine:
        try:
            om_fit, s, amp = _sine_fit(t, x, om_fft, 0.75 * res)
            if not math.isfinite(om_fit):
                om_fit, s = om_fft, 0.0
        except (np.linalg.LinAlgError, ValueError):
            om_fit, s = om_fft, 0.0
    return FrequencyEstimate(nu=om_fit / omega_orb, omega=om_fit, amplitude=amp, decay=s,
                             nu_fft=om_fft / omega_orb, resolution=res / omega_orb,
                             cycles=om_fit * T / (2 * math.pi))


def string_motion(r_beads, u_beads, r_P, u_P, bead: int) -> np.ndarray:
    """Transverse string motion of one bead: its in-plane displacement u_i minus the straight
    chord from the station to the payload at the bead's depth, u_P * r_i / r_P [m].

    ``r_beads``/``u_beads``: arrays (k, n) (samples x beads); ``bead`` is 1-based (paper)."""
    r_beads = np.asarray(r_beads, float)
    u_beads = np.asarray(u_beads, float)
    n = r_beads.shape[1]
    if not 1 <= bead <= n:
        raise ValueError(f"bead must be in 1..{n}, not {bead}")
    ri, ui = r_beads[:, bead - 1], u_beads[:, bead - 1]
    return ui - np.asarray(u_P, float) * ri / np.asarray(r_P, float)


# ---------------------------------------------------------------- extremes
def attitude_excursions(t, beta_P, gamma_P) -> dict:
    """Payload attitude: max |beta_P|, |gamma_P| [rad] and a tumbling flag.

    beta_P = atan2(...) lives in (-pi, pi]: the payload has tumbled when |beta_P| passes
    pi/2 (its axis points away from the station: the capsule is inverted); a wrap through
    +-pi between two samples counts too. ``t_tumble`` [s] is the first such time (nan if none)."""
    t = np.asarray(t, float)
    b = np.asarray(beta_P, float)
    g = np.asarray(gamma_P, float)
    if b.size == 0:
        return {"max_abs_beta_P": math.nan, "max_abs_gamma_P": math.nan, "tumbling": False,
                "t_tumble": math.nan, "inverted_fraction": 0.0}
    over = np.abs(b) > 0.5 * math.pi
    wrap = np.zeros_like(over)
    wrap[1:] = np.abs(np.diff(b)) > math.pi
    hit = over | wrap
    return {
        "max_abs_beta_P": float(np.max(np.abs(b))),
        "max_abs_gamma_P": float(np.max(np.abs(g))),
        "tumbling": bool(hit.any()),
        "t_tumble": float(t[int(np.argmax(hit))]) if hit.any() else math.nan,
        "inverted_fraction": float(np.mean(over)),
    }


def tension_extremes(t, T_S) -> dict:
    """Min/max of the winch-segment force T_S [N] and when they occur [s]."""
    t = np.asarray(t, float)
    T = np.asarray(T_S, float)
    i, j = int(np.argmin(T)), int(np.argmax(T))
    return {"T_S_min": float(T[i]), "t_T_S_min": float(t[i]), "T_S_max": float(T[j]), "t_T_S_max": float(t[j])}


def slack_time(t, T_S, tol: float = 0.0) -> dict:
    """Time the winch segment is slack (T_S <= tol [N]) [s], its fraction of the run and the
    number of slack episodes. Each sample counts for the interval up to the next one."""
    t = np.asarray(t, float)
    T = np.asarray(T_S, float)
    slack = T <= tol
    if t.size < 2:
        return {"slack_time": 0.0, "slack_fraction": 0.0, "slack_episodes": int(slack.sum())}
    dt = np.diff(t)
    st = float(np.sum(dt[slack[:-1]]))
    episodes = int(np.count_nonzero(np.diff(slack.astype(np.int8)) == 1) + (1 if slack[0] else 0))
    return {"slack_time": st, "slack_fraction": st / float(t[-1] - t[0]), "slack_episodes": episodes}


# ------------------------------------------------------------------ the deployment mission
def deployment_metrics(t, L_dep, dL_dep, theta_P, T_S, released=None, tol_L: float = 1e-2) -> dict:
    """Mission metrics of a deployment run (sampled outputs; SI units).

    ``deployment_time`` [s]: from the first pay-out (``dL_dep > 0``) to the stop, the first
    sample from which on ``L_dep`` stays within ``tol_L`` [m] of its final value with
    ``dL_dep = 0`` (NaN if the pay-out never stops); ``L_start``, ``L_final`` [m];
    ``theta_max`` [rad] (and ``t_theta_max``): the largest swing-ahead angle, the in-plane
    station-capsule chord angle from the local vertical (``theta_P``, positive ahead);
    ``t_vertical`` [s]: the first time after the stop the chord swings back through the
    vertical (NaN if not); ``T_max`` [N] (``t_T_max``): peak tension of the winch segment;
    slack episodes of the winch segment (count, total time). Everything up to the release
    (``released`` > 0.5 from then on), if the run has one; ``released_during_payout``: the
    release came before the pay-out stopped (no stop before the release, or the stop is the
    release's: the spool holds from the release on).
    """
    t = np.asarray(t, float)
    L = np.asarray(L_dep, float)
    dL = np.asarray(dL_dep, float)
    th = np.asarray(theta_P, float)
    T = np.asarray(T_S, float)
    if not (t.shape == L.shape == dL.shape == th.shape == T.shape) or t.size < 2:
        raise ValueError("deployment_metrics needs equally long series of at least 2 samples")
    keep = np.ones(t.size, bool)
    t_rel = math.nan
    if released is not None:
        rel = np.asarray(released, float) > 0.5
        if rel.any():
            i_rel = int(np.argmax(rel))
            t_rel = float(t[i_rel])
            keep[i_rel + 1:] = False
    tk, Lk, dLk, thk, Tk = t[keep], L[keep], dL[keep], th[keep], T[keep]
    moving = dLk > 0.0
    t_start = float(tk[int(np.argmax(moving))]) if moving.any() else math.nan
    at_rest = (np.abs(Lk - Lk[-1]) <= tol_L) & (dLk == 0.0)
    # the first sample of the final run of rest
    not_rest = np.flatnonzero(~at_rest)
    i_stop = (not_rest[-1] + 1) if not_rest.size else 0
    t_stop = float(tk[i_stop]) if (i_stop < tk.size and moving.any()) else math.nan
    t_vertical = math.nan
    if math.isfinite(t_stop):
        after = np.flatnonzero((tk[1:] > t_stop) & (thk[:-1] > 0.0) & (thk[1:] <= 0.0))
        if after.size:
            j = after[0]  # linear interpolation of the zero crossing
            t_vertical = float(tk[j] + (tk[j + 1] - tk[j]) * thk[j] / (thk[j] - thk[j + 1]))
    i_th, i_T = int(np.argmax(thk)), int(np.argmax(Tk))
    sl = slack_time(tk, Tk)
    return {
        "L_start": float(Lk[0]), "L_final": float(Lk[-1]),
        "t_payout_start": t_start, "t_stop": t_stop,
        "deployment_time": (t_stop - t_start) if math.isfinite(t_stop) else math.nan,
        "theta_max": float(thk[i_th]), "t_theta_max": float(tk[i_th]),
        "theta_at_stop": float(thk[i_stop]) if math.isfinite(t_stop) else math.nan,
        "t_vertical": t_vertical, "t_release": t_rel,
        # released before the pay-out reached its stop (the stop is then the release's doing)
        "released_during_payout": bool(math.isfinite(t_rel) and (
            not math.isfinite(t_stop) or t_stop >= t_rel - 1.5 * float(np.median(np.diff(t))))),
        "T_max": float(Tk[i_T]), "t_T_max": float(tk[i_T]),
        "slack_episodes": sl["slack_episodes"], "slack_time": sl["slack_time"],
    }


def stage_metrics(tc, stage, err, release, cut, t, L_dep, theta_P, kinds=()) -> dict:
    """The deployment law's stages from the recorded commands (SI units).

    ``tc`` [s], ``stage`` (the law's stage index, ``len(kinds)`` once finished), ``err``
    [m/s] (tracking error ``dL_dep - v_ref``), ``release``, ``cut`` (bool) per command; ``t``,
    ``L_dep`` [m], ``theta_P`` [rad] the plant outputs. ``kinds``: the stage kinds in order.
    Returns ``stages`` (per stage: index, kind, ``t_start``, ``t_end``, ``L_start``,
    ``L_end`` [m], ``theta_end`` [rad] -- the swing angle at the stage's end --, ``err_max``
    [m/s]), ``t_armed`` [s] (the release rule armed: the first command after the last stage),
    ``t_release``, ``t_cut`` [s] (first command carrying them; None if none)."""
    tc = np.asarray(tc, float)
    st = np.asarray(stage, float)
    err = np.asarray(err, float)
    t = np.asarray(t, float)
    L = np.asarray(L_dep, float)
    th = np.asarray(theta_P, float)
    n = len(kinds)

    def at(x, tt):
        return float(np.interp(tt, t, x))

    out = []
    for i in range(n):
        idx = np.flatnonzero(st == i)
        if not idx.size:
            continue
        t0 = float(tc[idx[0]])
        later = np.flatnonzero(st > i)
        t1 = float(tc[later[0]]) if later.size else None
        e = np.abs(err[idx])
        out.append({"index": i, "kind": kinds[i], "t_start": t0, "t_end": t1, "L_start": at(L, t0),
                    "L_end": at(L, t1) if t1 is not None else None,
                    "theta_end": at(th, t1) if t1 is not None else None,
                    "err_max": float(e.max()) if e.size else 0.0})
    armed = np.flatnonzero(st >= n) if n else np.array([], int)
    rel = np.flatnonzero(np.asarray(release, bool))
    cu = np.flatnonzero(np.asarray(cut, bool))
    return {"stages": out, "t_armed": float(tc[armed[0]]) if armed.size else None,
            "t_release": float(tc[rel[0]]) if rel.size else None,
            "t_cut": float(tc[cu[0]]) if cu.size else None}
