"""Helpers for the FMU tests: runs through the real FMU (fmpy) and frequency estimators."""
from __future__ import annotations

import numpy as np

from fmu_tether import layout as L
from fmu_tether.host import PlantFMU, ensure_fmu

O = L.O


def run_plant(n, scenario, overrides=None, t_end=100.0, h=1.0, F=None, beads=False):
    """Run TetherPlant.fmu (n beads) through :class:`PlantFMU`; F(t) [N] is the input held over
    each step. Returns (orbital_rate, t, scalars (steps+1, N_SCALAR_OUT), beads (steps+1, 3, n) or None)."""
    steps = int(round(t_end / h))
    with PlantFMU(ensure_fmu(n), scenario, overrides) as plant:
        rec = np.empty((steps + 1, L.N_SCALAR_OUT))
        bd = np.empty((steps + 1, 3, n)) if beads else None
        rec[0] = plant.scalars()
        if beads:
            bd[0] = plant.beads()
        for k in range(steps):
            f = 0.0 if F is None else F(k * h)
            assert plant.step(f, h), f"step {k} discarded"
            rec[k + 1] = plant.scalars()
            if beads:
                bd[k + 1] = plant.beads()
        assert plant.time == steps * h
        return plant.orbital_rate, np.arange(steps + 1) * h, rec, bd


def peak_frequency(x, dt, lo=None, hi=None):
    """Frequency [rad/s] of the largest spectral peak of x (sampled every dt s) in [lo, hi]
    rad/s: detrended, Hann window, 16x zero padding, parabolic interpolation of the log peak."""
    x = np.asarray(x, float)
    k = np.arange(len(x))
    x = x - np.polyval(np.polyfit(k, x, 1), k)
    nfft = 16 * len(x)
    X = np.abs(np.fft.rfft(x * np.hanning(len(x)), nfft))
    w = np.fft.rfftfreq(nfft, dt) * 2.0 * np.pi
    mask = np.ones_like(w, bool)
    if lo is not None:
        mask &= w >= lo
    if hi is not None:
        mask &= w <= hi
    i = int(np.argmax(np.where(mask, X, 0.0)))
    a, b, c = np.log(X[i - 1:i + 2] + 1e-300)
    return w[i] + 0.5 * (a - c) / (a - 2.0 * b + c) * (w[1] - w[0])


def sine_fit_frequency(t, x, w0):
    """Frequency [rad/s] of the least-squares fit A sin(w t + ph) + c + s t, started at w0."""
    from scipy.optimize import curve_fit

    def model(t, A, w, ph, c, s):
        return A * np.sin(w * t + ph) + c + s * t

    best = None
    for ph in np.linspace(0.0, 2.0 * np.pi, 8, endpoint=False):
        try:
            p, _ = curve_fit(model, t, x, p0=[1.4 * np.std(x), w0, ph, np.mean(x), 0.0], maxfev=20000)
        except RuntimeError:
            continue
        res = float(np.sum((model(t, *p) - x) ** 2))
        if best is None or res < best[0]:
            best = (res, abs(p[1]))
    assert best is not None, "sine fit did not converge"
    return best[1]
