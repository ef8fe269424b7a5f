"""An animation of a recorded run: the tether in the orbital plane and out of it, frame by frame.

Library side of ``tether animate`` (pure: reads a recording with :mod:`msgs_conv.reader`,
draws with matplotlib). One frame per ``/tether/beads`` message (``every``-th, within
``[t_start, t_end]``):

* left, the orbital plane: transverse u (along-track, ahead to the right) against depth r
  (nadir down, the station at the top); right, out of plane: w (along the orbit normal) against
  the same depth. Both in km, equal scales, fixed limits over the whole animation;
* the tether as a line through the station (origin), the beads and the capsule; the capsule's
  symmetry axis as a short line (its attitude, from ``beta_P``, ``gamma_P``: the axis is
  ``(cos g sin b, -sin g, -cos g cos b)`` in (u, w, r), pointing up the tether at rest);
* a read-out of the time and the tether's length (``L_dep`` when the plant reports it, else the
  station-capsule distance ``d_SP``);
* after a release (output ``released`` > 0.5, if the recording has it) the capsule's path since
  the release, dashed.

The capsule values at a frame are taken from ``/tether/plant/outputs`` at the beads' sample time
(linear interpolation between recorded samples, exact when the sample is recorded).
Output: ``.mp4`` (H.264 through the ffmpeg binary of the ``imageio-ffmpeg`` wheel), ``.gif``
(Pillow), or a single still ``.png`` (:func:`save_still`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

OUTPUTS_TOPIC = "/tether/plant/outputs"
BEADS_TOPIC = "/tether/beads"
CAPSULE_OUTPUTS = ("r_P", "u_P", "w_P", "beta_P", "gamma_P", "d_SP")
FORMATS = (".mp4", ".gif")
#: bounds of a frame and of a video (matplotlib's Agg canvas fails beyond 2^16 px a side; a frame
#: of MAX_PIXELS RGBA pixels is 160 MB)
MAX_DPI = 1000
MAX_FPS = 240.0
MAX_SIDE_PX = 8192
MAX_PIXELS = 40_000_000


def picture_problem(dpi: int, fps: float, size: tuple[float, float]) -> str | None:
    """Why frames of ``size`` (W, H) [in] at ``dpi`` and ``fps`` cannot make a video, in the
    words of ``tether animate``'s options, or None (checked before the recording is read)."""
    if not (10 <= dpi <= MAX_DPI):
        return f"--dpi must be in [10, {MAX_DPI}] (got {dpi})"
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        return f"--fps must be a number in (0, {MAX_FPS:g}] (got {fps:g})"
    w, h = size[0] * dpi, size[1] * dpi
    if max(w, h) > MAX_SIDE_PX or w * h > MAX_PIXELS:
        return (f"--size {size[0]:g}x{size[1]:g} at --dpi {dpi} is {w:.0f}x{h:.0f} px; at most "
                f"{MAX_SIDE_PX} px a side and {MAX_PIXELS / 1e6:g} Mpx a frame")
    if w < 64 or h < 64:
        return f"--size {size[0]:g}x{size[1]:g} at --dpi {dpi} is {w:.0f}x{h:.0f} px; at least 64 px a side"
    return None
#: at most this many frames (30 min of video at 20 fps); more bead samples are thinned (``every``
#: raised) with a warning
MAX_FRAMES = 36_000


class AnimationError(ValueError):
    """Input the animation cannot use; the message is one line for the user."""


@dataclass
class AnimationData:
    """The frames of an animation: times ``t`` [s] (F,), bead coordinates ``r``, ``u``, ``w`` [m]
    (F, n), the capsule's ``r_P``, ``u_P``, ``w_P`` [m], ``beta_P``, ``gamma_P`` [rad] and the
    length read-out ``length`` [m] (F,), ``released`` (F,) bool; ``path_t``, ``path_u``,
    ``path_r``, ``path_w``: the capsule's recorded path (all samples) for the post-release trace."""

    path: str
    t: np.ndarray
    r: np.ndarray
    u: np.ndarray
    w: np.ndarray
    capsule: dict
    length: np.ndarray
    length_label: str
    released: np.ndarray
    t_release: float
    path_t: np.ndarray
    path_u: np.ndarray
    path_r: np.ndarray
    path_w: np.ndarray
    scenario: str = ""
    warnings: list = None  # one-line remarks on the frames (duplicates dropped, thinned, ...)

    @property
    def n_frames(self) -> int:
        return len(self.t)


def load(path, t_start: float | None = None, t_end: float | None = None,
         every: int = 1) -> AnimationData:
    """Read the frames of ``path`` (raises :class:`AnimationError` with a one-line reason)."""
    from msgs_conv.reader import RecordingError, read_recording

    if every < 1:
        raise AnimationError(f"--every must be >= 1 (got {every})")
    p = Path(path)
    try:
        rec = read_recording(p, topics=(OUTPUTS_TOPIC, BEADS_TOPIC), stream=True)
    except RecordingError as e:
        if "has no topic" not in str(e):
            raise AnimationError(str(e).splitlines()[0]) from None
        rec = None
    if rec is None:  # say which one is missing, as below
        try:
            rec = read_recording(p, topics=[t for t in (OUTPUTS_TOPIC, BEADS_TOPIC)
                                            if t in read_recording(p, topics=()).topics], stream=True)
        except RecordingError as e:
            raise AnimationError(str(e).splitlines()[0]) from None
    for topic in (OUTPUTS_TOPIC, BEADS_TOPIC):
        if topic not in rec.topics or rec.topics[topic].count == 0:
            what = "bead positions" if topic == BEADS_TOPIC else "plant outputs"
            raise AnimationError(f"{p}: recording has no {what} ({topic}); record with beads "
                                 "(tether simulate/run --beads-every K)" if topic == BEADS_TOPIC
                                 else f"{p}: recording has no {what} ({topic})")
    try:
        beads = rec.series(BEADS_TOPIC)
        out = rec.series(OUTPUTS_TOPIC)
    except RecordingError as e:
        raise AnimationError(str(e).splitlines()[0]) from None
    missing = [k for k in CAPSULE_OUTPUTS if k not in out]
    if missing:
        raise AnimationError(f"{p}: {OUTPUTS_TOPIC} lacks the outputs {', '.join(missing)}")
    tb = np.asarray(beads["t"], float)
    to = np.asarray(out["t"], float)
    lo = -math.inf if t_start is None else float(t_start)
    hi = math.inf if t_end is None else float(t_end)
    if math.isnan(lo) or math.isnan(hi):
        raise AnimationError("--t-start/--t-end must be numbers")
    if hi < lo:
        raise AnimationError(f"--t-end {hi:g} s is before --t-start {lo:g} s")
    warnings = list(rec.warnings)
    # one frame per bead sample of the run: strictly later than the previous one (repeated or
    # out-of-order samples are not new frames) and within the span of the plant outputs
    keep = np.isfinite(tb) & (tb >= to.min() - 1e-9) & (tb <= to.max() + 1e-9) if len(to) else tb < -math.inf
    run_max = np.maximum.accumulate(np.where(keep, tb, -math.inf))
    later = np.concatenate(([True], tb[1:] > run_max[:-1])) if len(tb) else keep
    keep &= later
    if int(keep.sum()) < len(tb):
        warnings.append(f"{p}: {len(tb) - int(keep.sum())} of {len(tb)} bead samples are repeated, out of "
                        "order or outside the plant outputs' time span: not drawn")
    sel = np.flatnonzero(keep & (tb >= lo - 1e-9) & (tb <= hi + 1e-9))[::every]
    if len(sel) == 0:
        raise AnimationError(f"{p}: no bead sample in [{lo:g}, {hi:g}] s (beads span "
                             f"{tb.min():g} .. {tb.max():g} s)" if len(tb) else f"{p}: no bead sample")
    if len(sel) > MAX_FRAMES:
        k = -(-len(sel) // MAX_FRAMES)
        warnings.append(f"{p}: {len(sel)} frames is more than {MAX_FRAMES}; drawing every {k}th "
                        f"(as --every {k * every})")
        sel = sel[::k]
    t = tb[sel]

    def at(key):
        return np.interp(t, to, np.asarray(out[key], float))

    cap = {k: at(k) for k in CAPSULE_OUTPUTS}
    if "L_dep" in out:
        length, label = at("L_dep"), "deployed length"
    else:
        length, label = cap["d_SP"], "station-capsule distance"
    if "released" in out:
        rel_all = np.asarray(out["released"], float) > 0.5
        released = np.interp(t, to, rel_all.astype(float)) > 0.5
        t_rel = float(to[np.argmax(rel_all)]) if rel_all.any() else math.nan
        if "t_release" in out and rel_all.any():
            t_rel = float(np.asarray(out["t_release"])[np.argmax(rel_all)])
    else:
        released, t_rel = np.zeros(len(t), bool), math.nan
    return AnimationData(
        path=str(p), t=t, r=np.asarray(beads["r"])[sel], u=np.asarray(beads["u"])[sel],
        w=np.asarray(beads["w"])[sel], capsule=cap, length=length, length_label=label,
        released=released, t_release=t_rel, path_t=to, path_u=np.asarray(out["u_P"], float),
        path_r=np.asarray(out["r_P"], float), path_w=np.asarray(out["w_P"], float),
        scenario=str(rec.metadata.get("scenario", "")), warnings=warnings)


def capsule_axis(beta, gamma):
    """The capsule's symmetry axis in (u, w, r) from pitch beta and roll gamma [rad]."""
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    return cg * sb, -sg, -cg * cb


def _even(px: float) -> int:
    return int(round(px / 2.0)) * 2


class _Scene:
    """The figure and its artists; :meth:`draw` moves them to frame i."""

    def __init__(self, data: AnimationData, size=(10.0, 5.0), dpi: int = 100):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        self.d = d = data
        # even pixel sizes (H.264 with yuv420p needs them)
        w_px, h_px = _even(size[0] * dpi), _even(size[1] * dpi)
        self.fig = fig = Figure(figsize=(w_px / dpi, h_px / dpi), dpi=dpi)
        FigureCanvasAgg(fig)
        self.ax_u, self.ax_w = fig.subplots(1, 2, sharey=True)
        km = 1e-3
        # fixed limits over the animation: beads, capsule and (after release) its path
        r_all = [d.r.ravel(), d.capsule["r_P"], [0.0]]
        u_all = [d.u.ravel(), d.capsule["u_P"], [0.0]]
        w_all = [d.w.ravel(), d.capsule["w_P"], [0.0]]
        if d.released.any():
            m = (d.path_t >= d.t_release) & (d.path_t <= d.t[-1])
            r_all.append(d.path_r[m]), u_all.append(d.path_u[m]), w_all.append(d.path_w[m])
        r_all, u_all, w_all = (np.concatenate([np.ravel(a) for a in x]) * km
                               for x in (r_all, u_all, w_all))
        span = max(np.ptp(r_all), np.ptp(u_all), np.ptp(w_all), 1e-3)
        pad = 0.08 * span
        r_lo, r_hi = r_all.min() - pad, r_all.max() + pad
        self.axis_len = 0.05 * span / km  # m
        for ax, h_all, name in ((self.ax_u, u_all, "u: along-track (ahead) [km]"),
                                (self.ax_w, w_all, "w: out of plane (orbit normal) [km]")):
            c = 0.5 * (h_all.min() + h_all.max())
            half = 0.5 * max(np.ptp(h_all) + 2 * pad, r_hi - r_lo)
            ax.set_xlim(c - half, c + half)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlabel(name)
            ax.grid(True, alpha=0.3)
        self.ax_u.set_ylim(r_hi, r_lo)  # nadir down
        self.ax_u.set_ylabel("r: depth below the station (nadir down) [km]")
        self.ax_u.set_title("orbital plane")
        self.ax_w.set_title("out of plane")
        self.lines = {}
        for key, ax in (("u", self.ax_u), ("w", self.ax_w)):
            ax.plot([0.0], [0.0], "s", color="0.3", ms=9, label="station")
            tether, = ax.plot([], [], "-", color="tab:orange", lw=1.5, label="tether")
            beads, = ax.plot([], [], ".", color="tab:orange", ms=4)
            cap, = ax.plot([], [], "o", color="tab:blue", ms=7, label="capsule")
            axis, = ax.plot([], [], "-", color="tab:red", lw=2.5, label="capsule axis")
            trace, = ax.plot([], [], "--", color="tab:blue", lw=1.0,
                             label="path after release" if d.released.any() else None)
            self.lines[key] = (tether, beads, cap, axis, trace)
        self.ax_u.legend(loc="lower left", fontsize="small")
        title = f"{d.scenario}: " if d.scenario else ""
        self.text = fig.text(0.5, 0.97, "", ha="center", va="top", family="monospace",
                             fontsize="medium")
        self.title = title
        fig.subplots_adjust(left=0.08, right=0.98, bottom=0.11, top=0.86, wspace=0.08)

    def draw(self, i: int) -> None:
        d, km = self.d, 1e-3
        c = d.capsule
        rP, uP, wP = c["r_P"][i], c["u_P"][i], c["w_P"][i]
        au, aw, ar = capsule_axis(c["beta_P"][i], c["gamma_P"][i])
        L = self.axis_len
        rel = bool(d.released[i])
        r_line = np.concatenate(([0.0], d.r[i], [] if rel else [rP])) * km
        for key, h_b, h_P, a_h in (("u", d.u[i], uP, au), ("w", d.w[i], wP, aw)):
            tether, beads, cap, axis, trace = self.lines[key]
            h_line = np.concatenate(([0.0], h_b, [] if rel else [h_P])) * km
            tether.set_data(h_line, r_line)
            beads.set_data(h_b * km, d.r[i] * km)
            cap.set_data([h_P * km], [rP * km])
            axis.set_data([h_P * km, (h_P + L * a_h) * km], [rP * km, (rP + L * ar) * km])
            if rel:
                m = (d.path_t >= d.t_release) & (d.path_t <= d.t[i] + 1e-9)
                path_h = d.path_u if key == "u" else d.path_w
                trace.set_data(path_h[m] * km, d.path_r[m] * km)
            else:
                trace.set_data([], [])
        s = (f"{self.title}t = {d.t[i]:8.1f} s   {d.length_label} {d.length[i] * km:8.3f} km")
        if rel:
            s += f"   released at t = {d.t_release:.1f} s"
        self.text.set_text(s)


def _writer(out: Path, fps: float, dpi: int):
    from matplotlib import animation, rcParams

    ext = out.suffix.lower()
    if ext == ".gif":
        return animation.PillowWriter(fps=fps)
    if ext == ".mp4":
        try:
            import imageio_ffmpeg
        except ImportError:
            raise AnimationError("mp4 output needs the imageio-ffmpeg package "
                                 "(pip install imageio-ffmpeg), or write a .gif") from None
        rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        return animation.FFMpegWriter(fps=fps, codec="libx264",
                                      extra_args=["-pix_fmt", "yuv420p", "-preset", "veryfast"])
    raise AnimationError(f"{out}: unsupported output format {ext or '(none)'!r}; "
                         f"use one of {', '.join(FORMATS)} (or --still T for a .png)")


def check_output_format(out, still: bool = False) -> None:
    """AnimationError unless ``out`` has an extension we write (.mp4/.gif; .png for a still)."""
    out = Path(out)
    ext = out.suffix.lower()
    if still:
        if ext != ".png":
            raise AnimationError(f"{out}: a still is written as .png")
    elif ext not in FORMATS:
        raise AnimationError(f"{out}: unsupported output format {ext or '(none)'!r}; "
                             f"use one of {', '.join(FORMATS)} (or --still T for a .png)")


def _check_frame(fps: float, dpi: int, size) -> None:
    if not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise AnimationError(f"--fps must be a number in (0, {MAX_FPS:g}] (got {fps:g})")
    if not (10 <= dpi <= MAX_DPI):
        raise AnimationError(f"--dpi must be in [10, {MAX_DPI}] (got {dpi})")
    w, h = size[0] * dpi, size[1] * dpi
    if not (64 <= min(w, h) and max(w, h) <= MAX_SIDE_PX and w * h <= MAX_PIXELS):
        raise AnimationError(f"a frame of {w:.0f}x{h:.0f} px is outside 64 .. {MAX_SIDE_PX} px a side, "
                             f"{MAX_PIXELS / 1e6:g} Mpx")


def animate(data: AnimationData, out, fps: float = 20.0, dpi: int = 100,
            size=(10.0, 5.0), progress: bool = False, overwrite: bool = True) -> dict:
    """Write the animation of ``data`` to ``out`` (.mp4 or .gif); returns a summary dict
    (frames, size in pixels, seconds of video, bytes). The video is written beside ``out``
    and moved there complete (:func:`msgs_conv.files.staged_output`: never through a link,
    never over a folder or device; an existing file only with ``overwrite``)."""
    from msgs_conv.files import UnsafeOutputError, staged_output

    out = Path(out)
    _check_frame(fps, dpi, size)
    check_output_format(out)
    writer = _writer(out, fps, dpi)
    if not out.parent.exists():
        raise AnimationError(f"{out}: no such directory {out.parent}")
    scene = _Scene(data, size, dpi)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=data.n_frames, unit="frame", desc=f"animate {out.name}")
    try:
        with staged_output(out, overwrite, suffix=out.suffix.lower()) as tmp:
            with writer.saving(scene.fig, tmp, dpi):
                for i in range(data.n_frames):
                    scene.draw(i)
                    writer.grab_frame()
                    if bar is not None:
                        bar.update(1)
    except UnsafeOutputError as e:
        raise AnimationError(str(e)) from None
    except OSError as e:
        raise AnimationError(f"{out}: cannot write ({e.strerror or e})") from None
    finally:
        if bar is not None:
            bar.close()
    w, h = scene.fig.canvas.get_width_height()
    return {"output": str(out), "frames": data.n_frames, "width": w, "height": h,
            "duration_s": data.n_frames / fps, "bytes": out.stat().st_size}


def save_still(data: AnimationData, t: float, out, dpi: int = 100, size=(10.0, 5.0),
               overwrite: bool = True) -> dict:
    """Write the frame nearest to time ``t`` [s] as a PNG (staged like :func:`animate`);
    returns a summary dict."""
    from msgs_conv.files import UnsafeOutputError, staged_output

    out = Path(out)
    check_output_format(out, still=True)
    _check_frame(1.0, dpi, size)
    if not math.isfinite(float(t)):
        raise AnimationError(f"--still must be a finite time, not {t!r}")
    i = int(np.argmin(np.abs(data.t - float(t))))
    scene = _Scene(data, size, dpi)
    scene.draw(i)
    try:
        with staged_output(out, overwrite, suffix=".png") as tmp:
            scene.fig.savefig(tmp, dpi=dpi, format="png")
    except UnsafeOutputError as e:
        raise AnimationError(str(e)) from None
    except OSError as e:
        raise AnimationError(f"{out}: cannot write ({e.strerror or e})") from None
    w, h = scene.fig.canvas.get_width_height()
    return {"output": str(out), "t": float(data.t[i]), "width": w, "height": h,
            "bytes": out.stat().st_size}


__all__ = ["AnimationError", "AnimationData", "load", "animate", "save_still", "capsule_axis"]
