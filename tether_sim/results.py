"""Results of the :mod:`tether_sim` calls as data: pandas DataFrames, xarray arrays, plain dicts
and matplotlib Figures, read from the same recordings and made by the same library functions
as the ``tether`` commands (``tether analyse``, ``tether entry``, ``tether montecarlo``,
``tether optimise``)."""
from __future__ import annotations

import math
import shutil
import tempfile
import weakref
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from tether_sim.errors import DivergedError, UsageError

if TYPE_CHECKING:  # pragma: no cover - for the type hints only
    import pandas
    import xarray
    from matplotlib.figure import Figure

#: series keys of the reader that are not plant outputs
_TIME_KEYS = ("t", "t_ns", "log_time_ns")


def _units() -> tuple[dict, dict]:
    from fmu_tether.layout import SCALAR_OUTPUTS

    return ({n: u for n, u, _ in SCALAR_OUTPUTS}, {n: d for n, _, d in SCALAR_OUTPUTS})


def outputs_frame(outputs: dict) -> "pandas.DataFrame":
    """The plant outputs of a recording (``/tether/plant/outputs`` as read by
    :func:`msgs_conv.reader.read_recording`) as a DataFrame indexed by time ``t`` [s]: one column
    per scalar FMU output (float64, the recorded values unchanged); ``attrs["units"]`` and
    ``attrs["descriptions"]`` give each column's unit and meaning (the FMU's)."""
    import pandas as pd

    t = np.asarray(outputs["t"], float)
    cols = {k: np.asarray(v) for k, v in outputs.items() if k not in _TIME_KEYS}
    df = pd.DataFrame(cols, index=pd.Index(t, name="t"), copy=False)
    units, desc = _units()
    df.attrs["units"] = {"t": "s", **{k: units.get(k, "") for k in df.columns}}
    df.attrs["descriptions"] = {"t": "simulation time", **{k: desc.get(k, "") for k in df.columns}}
    return df


def beads_array(beads: dict | None) -> "xarray.DataArray | None":
    """The recorded bead positions (``/tether/beads``) as an xarray DataArray of dims
    (``t``, ``bead``, ``axis``): ``t`` [s], ``bead`` 1..n (1 next to the station), ``axis``
    ``r`` (depth below the station, down +), ``u`` (along-track, ahead +), ``w`` (orbit normal)
    [m] in the station's orbital frame. None when the recording has no beads."""
    if beads is None:
        return None
    import xarray as xr

    r, u, w = (np.asarray(beads[k], float) for k in ("r", "u", "w"))
    data = np.stack([r, u, w], axis=-1)
    return xr.DataArray(data, dims=("t", "bead", "axis"), name="beads",
                        coords={"t": np.asarray(beads["t"], float), "bead": np.arange(1, r.shape[1] + 1),
                                "axis": ["r", "u", "w"]},
                        attrs={"units": "m", "frame": "station orbital frame (r down, u ahead, w orbit normal)"})


class Recorded:
    """What every recorded run offers (a :class:`Run` and a :class:`Report`): its recording read
    once, on first use, by :func:`analysis.report.load_run` (the reader of ``tether analyse``)."""

    recording: Path | None

    def __init__(self, recording, label: str | None = None, data=None):
        self.recording = Path(recording) if recording is not None else None
        self._label = label
        self._data = data
        self._summary = None

    # ---- the recording
    def _need(self):
        if self.recording is None:
            raise UsageError("this run was not recorded (record=False): no time series, mission or figures; "
                             "run it again with record=None (a temporary recording) or record='REC.mcap'",
                             command="simulate")
        return self.recording

    @property
    def data(self):
        """The recording as :class:`analysis.report.RunData` (arrays), read on first use."""
        if self._data is None:
            from analysis.report import AnalysisError, load_run

            try:
                self._data = load_run(self._need(), self._label)
            except AnalysisError as e:
                raise UsageError(str(e), command="analyse") from e
        return self._data

    @property
    def summary(self) -> dict:
        """Every metric of ``tether analyse`` for this recording (the dict its ``--json`` prints
        per recording, before JSON: ``inf``/``nan`` kept): criteria, frequencies, extremes,
        deployment, mission."""
        if self._summary is None:
            from analysis.report import summarise

            self._summary = summarise(self.data)
        return self._summary

    @property
    def outputs(self) -> "pandas.DataFrame":
        """The plant outputs over time: a DataFrame indexed by ``t`` [s], one column per scalar
        FMU output, units in ``.attrs["units"]`` (see :func:`outputs_frame`)."""
        return outputs_frame(self.data.outputs)

    @property
    def beads(self) -> "xarray.DataArray | None":
        """Bead positions, dims (t, bead, axis = r, u, w) [m] (see :func:`beads_array`); sampled
        every ``beads_every`` steps."""
        return beads_array(self.data.beads)

    @property
    def mission(self) -> dict | None:
        """The mission section of ``tether analyse`` (:func:`analysis.report.mission`):
        ``released``, ``t_release`` [s], ``release_by``, ``L_dep_start``/``L_dep_end`` [m], the
        capsule's osculating orbit ``before``/``after`` the release and at the ``end``
        (``perigee_alt_P``, ``apogee_alt_P`` [m above the 6371 km sphere], ``ecc_P``) and its
        ``state_at_release`` (``x_P`` .. ``vz_P`` in N); None for a recording without the mission
        outputs."""
        from analysis.report import mission

        return mission(self.data)

    def plot(self, outdir=None) -> "dict[str, Figure] | list[Path]":
        """The figures of ``tether analyse --plots`` (:func:`analysis.plots.run_figures`): a dict
        suffix -> matplotlib Figure (``swing`` or ``stationkeeping``, ``energy``, and
        ``deployment`` after a pay-out); with ``outdir`` the same PNGs as the command
        (``<stem>_<suffix>.png``, :func:`analysis.plots.plot_run`) and their paths."""
        from analysis import plots
        from msgs_conv.outputs import OutputError, check_output_dir

        if outdir is None:
            return dict(plots.run_figures(self.data))
        try:
            check_output_dir(outdir, "--plots folder")
        except OutputError as e:
            raise UsageError(str(e), command="analyse") from e
        return plots.plot_run(self.data, outdir)

    def overlay(self, other: "Recorded | str | Path", path=None, labels: tuple[str, str] | None = None,
                window: float = 200.0) -> "Figure":
        """The initial-vs-optimised overlay of ``tether analyse A B --plots`` (Fig. 5 style:
        depth r_P around the cut-off and W_T) of this run and ``other``; a PNG at ``path`` if given."""
        from analysis import plots

        b = other if isinstance(other, Recorded) else Recorded(other)
        labels = labels or (self.data.label, b.data.label)
        return plots.plot_overlay(self.data, b.data, path, labels=labels, window=window)

    def save(self, path, overwrite: bool = False) -> Path:
        """Copy the recording to ``path`` (refused if it exists, unless ``overwrite``)."""
        from msgs_conv.outputs import OutputError, check_output_file

        src = self._need()
        try:
            check_output_file(path, overwrite, "recording")
        except OutputError as e:
            raise UsageError(str(e), command="simulate") from e
        shutil.copyfile(src, path)
        return Path(path)


class Run(Recorded):
    """One closed-loop run: ``tether simulate`` (:func:`tether_sim.simulate`) or ``tether run``
    (:func:`tether_sim.run_live`).

    ``config``: the :class:`cosim.config.RunConfig` that ran (re-run it with
    ``tether_sim.simulate(run.config)``); ``result``: the loop's
    :class:`cosim.loop.SimResult` (simulate) or :class:`cosim.live.LiveResult` (run_live);
    ``recording``: the MCAP file (a temporary one, removed with this object, when ``record`` was
    None; None for ``record=False``). Time series, mission and figures come from the recording
    (:class:`Recorded`)."""

    def __init__(self, config, result, recording, *, source: str, temporary: str | None = None):
        super().__init__(recording, label=(Path(recording).stem if recording is not None else config.scenario))
        self.config = config
        self.result = result
        self.source = source  # "simulate" | "run"
        if temporary is not None:  # the temporary recording lives as long as this object
            self._cleanup = weakref.finalize(self, shutil.rmtree, temporary, True)

    # ---- outcome
    @property
    def status(self) -> str:
        """``ok``, ``diverged`` or ``error`` (the loop's status; a live run: from its exit code)."""
        st = getattr(self.result, "status", None)
        if st is not None:
            return st
        return {0: "ok", 3: "diverged"}.get(self.result.rc, "error")

    @property
    def diverged(self) -> bool:
        """True when the run ended before t_end (divergence, an FMU or transport error)."""
        d = getattr(self.result, "diverged", None)
        return bool(d) if d is not None else self.result.rc != 0

    @property
    def message(self) -> str:
        return self.result.message

    def check(self) -> "Run":
        """This run, or :class:`DivergedError` (exit code 3 of the command) if it diverged."""
        if self.diverged:
            at = getattr(self.result, "diverged_at", None)
            raise DivergedError(self.message, diverged_at=at, command=self.source,
                                line=(f"tether simulate: the run diverged at t = {at:g} s" if at is not None
                                      else f"tether {self.source}: {self.message}"))
        return self

    @property
    def criteria(self) -> dict[str, float]:
        """The paper's criteria [J s] at the end of the run, computed inside the FMU: ``J_E``
        (kinetic energy relative to the rigid rotation + W_T) and ``J_L`` (longitudinal: the
        optimiser's default), ``+inf`` when the run diverged (``J_E_partial``/``J_L_partial``:
        the values at the last good state); ``F_min``/``F_max`` [N] the commanded winch force's
        extremes. A live run reads them from its recording's last sample."""
        r = self.result
        if hasattr(r, "J_E"):
            return {"J_E": r.J_E, "J_L": r.J_L, "J_E_partial": r.J_E_partial, "J_L_partial": r.J_L_partial,
                    "F_min": r.F_min, "F_max": r.F_max}
        o = self.data.outputs
        J_E, J_L = float(np.asarray(o["J_E"])[-1]), float(np.asarray(o["J_L"])[-1])
        div = self.diverged
        return {"J_E": math.inf if div else J_E, "J_L": math.inf if div else J_L, "J_E_partial": J_E,
                "J_L_partial": J_L}

    @property
    def gains(self) -> dict[str, float]:
        """The controller's gains: absolute ``k1`` [N/m], ``k2`` [N s/m], ``k3``, ``k4``, ``ks``
        and the paper's normalised ``k1n`` = k1/c1, ``k2n`` = k2/d1."""
        k1n, k2n = self.config.normalised_gains()
        return {**{k: float(v) for k, v in self.config.gains.items()}, "k1n": k1n, "k2n": k2n}

    def entry(self, **options) -> "Entry":
        """The capsule's entry and landing after this run's release: :func:`tether_sim.entry`."""
        from tether_sim.api import entry

        return entry(self, **options)

    def __str__(self) -> str:
        """The summary ``tether simulate`` prints (a live run: the last line of ``tether run``)."""
        if hasattr(self.result, "J_E"):
            from cosim.loop import format_summary

            return format_summary(self.config, self.result)
        return self.result.summary_line(self.config.step)

    def __repr__(self) -> str:
        c = self.criteria
        return (f"<Run {self.config.scenario} ({self.source}): {self.status}, t_end {self.config.horizon():g} s, "
                f"J_E = {c['J_E']:.6g} J s, J_L = {c['J_L']:.6g} J s, recording "
                f"{self.recording if self.recording is not None else '-'}>")


class Report(Recorded):
    """``tether analyse REC.mcap`` as data (:func:`tether_sim.analyse`): :attr:`summary` (every
    metric), :attr:`criteria`, :attr:`frequencies`, :attr:`mission`, :attr:`outputs`,
    :attr:`beads`, :meth:`plot`; ``str(report)`` is the command's table."""

    def __init__(self, recording, data):
        super().__init__(recording, label=data.label, data=data)

    @property
    def warnings(self) -> list[str]:
        """What ``tether analyse`` prints as warnings (a truncated recording, ...)."""
        return list(self.data.warnings)

    @property
    def criteria(self) -> dict[str, float]:
        """``J_E``, ``J_L`` [J s] (the FMU's, last sample), their trapezoid checks over the record
        (``J_E_window_trapezoid``, ``J_L_window_trapezoid``) and relative differences, and the W_T
        decay (``W_T``: peak, final [J], rate [1/s])."""
        s = self.summary
        keys = ("J_E", "J_L", "J_E_window_fmu", "J_E_window_trapezoid", "J_E_rel_diff", "J_L_window_fmu",
                "J_L_window_trapezoid", "J_L_rel_diff", "W_T")
        return {k: s[k] for k in keys}

    @property
    def frequencies(self) -> dict:
        """Dominant modal frequencies normalised by the orbital rate (None where not measurable)."""
        return self.summary["frequencies"]

    def __str__(self) -> str:
        from analysis.report import format_summary

        return format_summary([self.summary])

    def __repr__(self) -> str:
        s = self.summary
        return f"<Report {s['file']} ({s['scenario']}): t_end {s['t_end']:g} s, J_L = {s['J_L']:.6g} J s>"


class Entry:
    """``tether entry`` as data (:func:`tether_sim.entry`): :attr:`report` (the
    :class:`analysis.entry.EntryReport`), :attr:`landing`, :attr:`interface`,
    :attr:`trajectory` (DataFrame), :meth:`to_dict` (the command's ``--json``), :meth:`plot`;
    ``str(entry)`` is the command's text."""

    def __init__(self, result, stem: str = "entry"):
        self.result = result
        self.report = result.report
        self._stem = stem

    @property
    def landed(self) -> bool:
        return bool(self.report.landed)

    @property
    def landing(self) -> dict | None:
        """``t`` [s after the release], ``utc``, ``lat``/``lon`` [deg, WGS84], ``speed_rel`` [m/s]."""
        return None if self.report.landing is None else dict(vars(self.report.landing))

    @property
    def interface(self) -> dict | None:
        """The entry interface crossing (120 km geodetic): ``t``, ``utc``, ``alt``, ``lat``, ``lon``,
        ``speed_rel``, ``speed_inertial`` [m/s], ``fpa_rel``, ``fpa_inertial`` [deg]."""
        return None if self.report.entry is None else dict(vars(self.report.entry))

    @property
    def orbit(self) -> dict:
        """The osculating orbit at the release (perigee/apogee above the 6371 km sphere [m], ...)."""
        return dict(self.report.orbit)

    @property
    def trajectory(self) -> "pandas.DataFrame":
        """The flight: index ``t`` [s since the state], columns ``h`` [m geodetic], ``lat``,
        ``lon`` [deg], ``x``, ``y``, ``z`` [m], ``vx``, ``vy``, ``vz`` [m/s] (integration frame)."""
        import pandas as pd

        tr = self.result.trajectory
        r, v = np.asarray(tr.r, float), np.asarray(tr.v, float)
        df = pd.DataFrame({"h": tr.h, "lat": tr.lat, "lon": tr.lon, "x": r[:, 0], "y": r[:, 1], "z": r[:, 2],
                           "vx": v[:, 0], "vy": v[:, 1], "vz": v[:, 2]}, index=pd.Index(np.asarray(tr.t), name="t"))
        df.attrs["units"] = {"t": "s", "h": "m", "lat": "deg", "lon": "deg", "x": "m", "y": "m", "z": "m",
                             "vx": "m/s", "vy": "m/s", "vz": "m/s"}
        return df

    def to_dict(self) -> dict:
        """The report as plain JSON-able values (what ``tether entry --json`` prints, without ``figures``)."""
        return self.report.to_dict()

    def plot(self, outdir=None) -> "dict[str, Figure] | list[Path]":
        """``ground_track`` and ``altitude`` figures (:func:`analysis.entry.entry_figures`); with
        ``outdir`` the command's PNGs (``tether entry --plots``) and their paths."""
        from analysis import entry as E
        from msgs_conv.outputs import OutputError, check_output_dir

        if outdir is None:
            return dict(E.entry_figures(self.result))
        try:
            check_output_dir(outdir, "--plots folder")
        except OutputError as e:
            raise UsageError(str(e), command="entry") from e
        return E.plot_entry(self.result, outdir, self._stem)

    def __str__(self) -> str:
        from analysis.entry import format_report

        return format_report(self.report)

    def __repr__(self) -> str:
        g = self.report.landing
        where = f"lands at {g.lat:.3f} deg, {g.lon:.3f} deg" if g is not None else "no landing"
        return f"<Entry: {where}; lifetime {self.report.lifetime_days} d>"


class MonteCarlo:
    """``tether montecarlo`` as data (:func:`tether_sim.montecarlo`): :attr:`runs` (a DataFrame,
    one row per dispersed mission: the deviations ``d_*`` and the outcome, as ``runs.csv``),
    :attr:`summary`, :attr:`nominal`, :attr:`doc` (``montecarlo.json`` before JSON), :meth:`plot`,
    :attr:`files` (what was written with ``output``); ``str(mc)`` is the command's summary."""

    def __init__(self, doc: dict, files: list[Path] | None = None):
        self.doc = doc
        self.files = list(files or [])

    @property
    def runs(self) -> "pandas.DataFrame":
        import pandas as pd

        keys: list[str] = []
        for r in self.doc["rows"]:
            keys += [k for k in r if k not in keys]
        df = pd.DataFrame([{k: r.get(k) for k in keys} for r in self.doc["rows"]], columns=keys)
        return df.set_index("run")

    @property
    def summary(self) -> dict:
        """Perigee mean/std/range [m], landed count, the landing's down-/cross-range mean,
        covariance [m^2] and 1-sigma ellipse relative to the nominal landing point."""
        return self.doc["summary"]

    @property
    def nominal(self) -> dict:
        return self.doc["nominal"]

    @property
    def sigmas(self) -> dict:
        return self.doc["sigmas"]

    def plot(self, outdir=None) -> "dict[str, Figure] | list[Path]":
        """``perigee_dispersion`` and (when runs landed) ``landing_dispersion``
        (:func:`optimisation.montecarlo.figures`); with ``outdir`` every file of the command."""
        from optimisation import montecarlo as MC

        if outdir is None:
            return dict(MC.figures(self.doc))
        return MC.write_outputs(self.doc, outdir)

    def __str__(self) -> str:
        from optimisation.montecarlo import format_summary

        return format_summary(self.doc)

    def __repr__(self) -> str:
        s = self.summary
        return f"<MonteCarlo {self.doc['scenario']}: {self.doc['runs']} runs, {s['landed']} landed>"


class Optimisation:
    """``tether optimise`` as data (:func:`tether_sim.optimise`): :attr:`result` (the
    :class:`optimisation.optimise.OptimResult`), :attr:`gains`, :attr:`history` (a DataFrame),
    :attr:`config` (the base run with the optimised gains: ``tether_sim.simulate(opt.config)``),
    :attr:`files` (with ``output``: gains.yaml, history.json, the recordings, overlay.png);
    ``str(opt)`` is the command's summary."""

    def __init__(self, problem, result, files: dict | None = None):
        self.problem = problem
        self.result = result
        self.files = dict(files or {})

    @property
    def gains(self) -> dict[str, float]:
        """``k1n`` = k1/c1, ``k2n`` = k2/d1 and absolute ``k1`` [N/m], ``k2`` [N s/m]."""
        r = self.result
        return {"k1n": r.k1n, "k2n": r.k2n, "k1": r.k1, "k2": r.k2}

    @property
    def ratio(self) -> float:
        """criterion(optimum) / criterion(start)."""
        return self.result.ratio

    @property
    def config(self):
        return self.problem.base.with_normalised_gains(self.result.k1n, self.result.k2n)

    @property
    def start_config(self):
        return self.problem.base.with_normalised_gains(*self.problem.start)

    @property
    def history(self) -> "pandas.DataFrame":
        """Every evaluation of the optimiser (one row each: the gains, the criterion, the kind)."""
        import pandas as pd

        return pd.DataFrame(self.result.history)

    def __str__(self) -> str:
        return self.result.summary()

    def __repr__(self) -> str:
        r = self.result
        return (f"<Optimisation {r.criterion}: k1/c1 = {r.k1n:.6g}, k2/d1 = {r.k2n:.6g}, ratio {r.ratio:.6f}, "
                f"{r.iterations} iterations>")


class Aim:
    """``tether optimise SCENARIO --target perigee=ALT`` as data: :attr:`result` (the dict of
    ``aim.json``), :attr:`hit`; ``str(aim)`` is the command's text."""

    def __init__(self, result: dict, files: list[Path] | None = None):
        self.result = result
        self.files = list(files or [])

    @property
    def hit(self) -> bool:
        return bool(self.result["hit"])

    def __str__(self) -> str:
        from optimisation.aim import format_result

        return format_result(self.result)

    def __repr__(self) -> str:
        return f"<Aim hit={self.hit}>"


def temporary_recording(scenario: str) -> tuple[str, str]:
    """(folder, path) of a temporary recording for a run without ``record``."""
    d = tempfile.mkdtemp(prefix="tether_sim_")
    return d, str(Path(d) / f"{scenario}.mcap")


__all__ = ["Run", "Report", "Entry", "MonteCarlo", "Optimisation", "Aim", "Recorded", "outputs_frame",
           "beads_array", "temporary_recording"]
