"""Figures of the paper reproduction: several runs overlaid, the learning curve, and an animation.

Pajaziti & Kopacek (1998) show, for their neural (BPN) controller on the half model, the object position
errors in x and y (Figs. 5, 6) and the contact-force errors of robot 1 and robot 2 (Figs. 7, 8), and
claim errors of "about 0.5 % of the magnitude" of the 0.3 m motion and force errors of "only 1.2 % of
the desired" 40 N. The ``plot_*`` functions here draw the same quantities for several runs at once
(``runs``: an ordered mapping label -> :class:`closedchain.sim.SimResult`, e.g. perfect-model computed
torque, half-model computed torque, and trials of the neural compensator), with the paper's claimed
level as a faint band, so that the reproduction can be judged at a glance.

Quantities and units:

* position error e = p_d - p of the object centre [mm];
* contact-force error f_d - F [N], with F the squeeze of :func:`closedchain.metrics.squeeze_forces`:
  robot 1's F12 = lam_1 . e12 (the paper's critical contact force, the one the controller regulates)
  and robot 2's F21 = -lam_2 . e12. The object's own balance m_o (a_O - g) = lam_1 + lam_2 gives
  F21 = F12 - m_o (a_O - g) . e12, so robot 2's error also holds the force that accelerates the object
  along the line of contacts (up to m_o A w^2 = 3.6 N in the paper's motion);
* friction margin mu N_i - |T_i| [N] (< 0: outside the friction cone; checked, not enforced);
* learning curve: per trial the max |e| and the RMS e, lengths in mm and angles in mrad.

As in :mod:`closedchain.figures` the figures are :class:`matplotlib.figure.Figure` objects built without
pyplot, and they reuse its snapshot drawing for the animation. Run k is drawn in ``_RUN_COLORS[k]``,
which leaves out C0 and C1, the arm colours of every mechanism drawing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle
from matplotlib.ticker import FormatStrFormatter, FuncFormatter, MaxNLocator

# the animation draws the mechanism exactly as the snapshots do, and the task labels and units match the
# single-run figures: both come from closedchain.figures
from . import paper
from .drawing import draw_all, figure_job
from .figures import (
    DESIRED_PATH_STYLE,
    DPI,
    FRICTION_ON_PLANT,
    LENGTH_TASKS,
    PLANT_LABELS,
    arm_color,
    arm_points,
    default_box_size,
    draw_arm,
    draw_object,
    plant_label,
    rolling_arms,
    task_label,
    task_scale,
)
from .metrics import squeeze_forces
from .movies import movie_writer, write_movie
from .sim import SimResult

_PAPER_POSITION_MM = 1e3 * paper.POSITION_CLAIM_M  # 1.5 mm
_PAPER_FORCE_N = paper.FORCE_CLAIM_N  # 0.48 N
_PAPER_POSITION_LABEL = (f"paper: about {paper.POSITION_FRACTION * 100:.1f} % of {paper.AMPLITUDE_M:g} m "
                         f"($\\pm${_PAPER_POSITION_MM:.2g} mm)")
_PAPER_FORCE_LABEL = f"paper: about {paper.FORCE_FRACTION * 100:.1f} % of {paper.FORCE_N:g} N ($\\pm${_PAPER_FORCE_N:.2g} N)"

_RUN_COLORS = ("k", "C3", "C2", "C4", "C5", "C6", "C8", "C9", "C7")
"""Colour of run k (cycled); C0 and C1 are left to the arms."""
_COORD_COLORS = ("k", "C3", "C2", "C4", "C5", "C6")
"""Colours of task coordinates that are not palm angles (palm angle phi_i takes arm i's colour)."""
_BAND_STYLE = {"color": "C2", "alpha": 0.13, "lw": 0, "zorder": 0.5}
"""The paper's claimed error level: a faint green band."""
_FIG_WIDTH = 10.0
"""Width of the time-series figures [in] (wider than figures.py's 9 in: the legend sits at the side)."""
_PANEL_HEIGHT = 2.4
"""Height of one time-series panel [in]."""
_ZOOM_HEADROOM = 1.25
"""The zoom panel shows the best run's peak times this [-]."""
_ZOOM_MIN_BANDS = 2.0
"""... but at least this many times the paper's level [-]."""
_ZOOM_RATIO = 3.0
"""A zoom panel is added only when the worst run's peak passes the zoom limit by this factor [-]."""
_ANIMATION_SPAN = 1.0
"""Default length of the animation [s]: one cycle of the paper's motion (1 Hz)."""
_ANIMATION_SIZE = 6.0
"""Side of the animation frame [in]."""
_ANIMATION_DPI = 100
"""Resolution of the animation [dots per inch]: 600 x 600 pixels."""
_ANIMATION_MARGIN = 0.12
"""Free space around the mechanism in the animation [m]."""


def _run_color(k: int) -> str:
    return _RUN_COLORS[k % len(_RUN_COLORS)]


def _check_runs(runs: Mapping[str, SimResult]) -> None:
    if not runs:
        raise ValueError("runs is empty: give at least one label -> SimResult")


def _peak(values: np.ndarray) -> float:
    """max |values| over the finite samples (NaN when there are none)."""
    finite = values[np.isfinite(values)]
    return float(np.max(np.abs(finite))) if finite.size else float("nan")


def _zoom_limit(peaks: Sequence[float], band: float, zoom: bool | float) -> float | None:
    """Half-height of the zoom panel, or None for no zoom panel.

    Automatic (``zoom=True``): the zoom covers the best run's peak with some headroom (at least a few
    times the paper's level) and is drawn only when the worst run's peak is several times larger, i.e.
    when one poor run would flatten the others into the zero line.
    """
    if zoom is False:
        return None
    if zoom is not True:
        if zoom <= 0.0:
            raise ValueError(f"zoom must be True, False or a positive half-height, got {zoom}")
        return float(zoom)
    finite = np.array([p for p in peaks if np.isfinite(p)])
    if not finite.size:
        return None
    half = max(_ZOOM_HEADROOM * finite.min(), _ZOOM_MIN_BANDS * band)
    return half if finite.max() > _ZOOM_RATIO * half else None


def _side_legend(ax: Axes, fontsize: float = 8) -> None:
    """Legend to the right of the axes, so that it never hides a curve."""
    ax.legend(fontsize=fontsize, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              frameon=False)


def _time_span(runs: Mapping[str, SimResult]) -> tuple[float, float]:
    """(0, T) [s]: the time axis of overlaid runs, to the last recorded state of the longest.

    Force series end one plant step earlier (no torque is applied in the final state), so taking their
    last sample would end a 2 s axis at 1.999 s, without its 2 s tick.
    """
    return 0.0, max(float(result.t[-1]) for result in runs.values())


def _plants(runs: Mapping[str, SimResult]) -> str:
    """The plant(s) the runs ran on, for a figure title: "rigid plant", "MuJoCo plant", or both."""
    labels = list(dict.fromkeys(plant_label(r) for r in runs.values()))
    return labels[0] if len(labels) == 1 else " and ".join(label.removesuffix(" plant") for label in labels) + " plants"


def _plant_title(title: str, runs: Mapping[str, SimResult]) -> str:
    """``title`` with the plant(s) appended to its first line."""
    first, *rest = title.split("\n", 1)
    return "\n".join([f"{first} ({_plants(runs)})", *rest])


def _error_figure(series: list[tuple[str, np.ndarray, np.ndarray]], band: float, band_label: str,
                  unit: str, ylabel: str, peak_name: str, title: str, zoom: bool | float,
                  span: tuple[float, float]) -> Figure:
    """Time series of several runs overlaid, the paper's band, and a zoom panel when it helps.

    Args:
        series: (label, t (n,) [s], error (n,) [unit]) per run, in plotting order.
        band: half-width of the paper's claimed level [unit].
        span: the time axis [s] (:func:`_time_span`).
    """
    peaks = [_peak(err) for _, _, err in series]
    half = _zoom_limit(peaks, band, zoom)
    n_panels = 1 if half is None else 2
    fig = Figure(figsize=(_FIG_WIDTH, 1.0 + _PANEL_HEIGHT * n_panels), layout="constrained")
    axs = fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axs:
        for k, ((label, t, err), peak) in enumerate(zip(series, peaks, strict=True)):
            ax.plot(t, err, color=_run_color(k), lw=1.0, label=f"{label}\n{peak_name} = {peak:.3g} {unit}")
        ax.axhspan(-band, band, label=band_label, **_BAND_STYLE)
        ax.axhline(0.0, color="0.4", lw=0.7)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axs[0].set_title("all runs", loc="left", fontsize=9, pad=2)
    if half is not None:
        axs[1].set_ylim(-half, half)
        axs[1].set_title(f"zoom: $\\pm${half:.3g} {unit} (larger errors leave the frame)", loc="left",
                         fontsize=9, pad=2)
    axs[-1].set_xlim(*span)
    axs[-1].set_xlabel("t [s]")
    _side_legend(axs[0])
    fig.suptitle(title, fontsize=12)
    return fig


def plot_position_error(runs: Mapping[str, SimResult], axis: str, *, zoom: bool | float = True) -> Figure:
    """The paper's Fig. 5 (axis "x") or Fig. 6 (axis "y"): object position error over time, runs overlaid.

    Args:
        runs: label -> finished run; uses ``t`` (J+1,) [s] and the column of ``e`` (J+1, n_task) named
            ``axis`` (e = p_d - p of the object centre [m]).
        axis: "x" or "y".
        zoom: True adds a second panel zoomed on the best runs when one run is much worse than the rest;
            False never does; a number forces a zoom panel of that half-height [mm].

    Returns:
        A figure with one or two axes sharing the time axis; errors in mm, one line per run (labelled
        with its max |e| [mm]), and the paper's claimed level, +-0.5 % of 0.3 m = +-1.5 mm, as a band.
    """
    if axis not in LENGTH_TASKS:
        raise ValueError(f"axis must be one of {LENGTH_TASKS}, got {axis!r}")
    _check_runs(runs)
    series = []
    for label, result in runs.items():
        i = result.task_names.index(axis)
        series.append((label, result.t, 1e3 * result.e[:, i]))
    fig_no = 5 if axis == "x" else 6
    title = f"object centre position error $e_{axis} = {axis}_d - {axis}$ (cf. the paper's Fig. {fig_no})"
    return _error_figure(series, _PAPER_POSITION_MM, _PAPER_POSITION_LABEL, "mm", f"$e_{axis}$ [mm]", "max |e|",
                         _plant_title(title, runs), zoom, _time_span(runs))


def _squeeze(result: SimResult, label: str) -> np.ndarray:
    F = squeeze_forces(result)
    if F is None:
        raise ValueError(f"run {label!r} has no squeeze forces F12, F21 (only two rolling palms have them)")
    return F


def plot_force_error(runs: Mapping[str, SimResult], robot: int, *, zoom: bool | float = True) -> Figure:
    """The paper's Fig. 7 (robot 1) or Fig. 8 (robot 2): contact-force error over time, runs overlaid.

    Robot 1's force is the critical contact force F12 = lam_1 . e12 that the controller regulates; robot
    2's is F21 = -lam_2 . e12 = F12 - m_o (a_O - g) . e12, which also carries the force accelerating the
    object along the line of contacts, so its error cannot vanish while the object accelerates.

    Args:
        runs: label -> finished run of two rolling palms; uses ``t`` [s], ``f_d[0]`` (the desired F12 [N])
            and :func:`closedchain.metrics.squeeze_forces` (J, 2) [N].
        robot: 1 or 2.
        zoom: as in :func:`plot_position_error` [N].

    Returns:
        A figure with one or two axes; f_d - F [N] of each run over t[:J] [s] (labelled with its max |.|),
        and the paper's claimed level, +-1.2 % of 40 N = +-0.48 N, as a band. The time axis spans the whole
        run, 0 ... T (the force's last sample is at T - h).
    """
    if robot not in (1, 2):
        raise ValueError(f"robot must be 1 or 2, got {robot!r}")
    _check_runs(runs)
    series = []
    for label, result in runs.items():
        F = _squeeze(result, label)[:, robot - 1]
        series.append((label, result.t[: F.shape[0]], result.f_d[0] - F))
    force = "F_{12}" if robot == 1 else "F_{21}"
    title = f"contact-force error of robot {robot}, $f_d - {force}$ (cf. the paper's Fig. {6 + robot})"
    if robot == 2:
        title += "\n$F_{21} = F_{12} - m_o (a_O - g) \\cdot e_{12}$: includes the force accelerating the object"
    return _error_figure(series, _PAPER_FORCE_N, _PAPER_FORCE_LABEL, "N", f"$f_d - {force}$ [N]",
                         f"max $|f_d - {force}|$", _plant_title(title, runs), zoom, _time_span(runs))


def _coord_color(name: str, k: int) -> str:
    head, *idx = name.split("_")
    if head == "phi" and idx:
        return arm_color(int(idx[0]) - 1)
    return _COORD_COLORS[k % len(_COORD_COLORS)]


def _log_minor_label(value: float, _pos: int) -> str:
    """Label the minor ticks 2 and 5 of each decade of a log axis, in plain numbers."""
    if value <= 0.0:
        return ""
    mantissa = value / 10.0 ** np.floor(np.log10(value))
    return f"{value:g}" if round(mantissa) in (2, 5) else ""


_SPATIAL_LENGTHS = ("x", "y", "z")
"""The task coordinates of a spatial chain in metres (the object's position); its others, rx, ry, rz, are the
rotation vector of the orientation error [rad] (closedchain.spatial.control.TASK_NAMES)."""


def plot_learning_curve(curve: Mapping[str, np.ndarray], *, plant: str = "rigid") -> Figure:
    """Max and RMS tracking errors per trial of a learning controller, planar or spatial.

    Args:
        curve: :meth:`closedchain.learning.TrialsResult.learning_curve`: "trial" (N,) = 1 ... N and, per
            task coordinate <name>, "max_<name>" (N,) = max |e| and "rms_<name>" (N,) = RMS e [m, rad]. A curve
            with a coordinate ``z`` is a spatial chain's (x, y, z, rx, ry, rz).
        plant: the plant the trials ran on (``simulation.plant``), named in the title.

    Returns:
        A figure with two axes on a log scale: the object centre (planar x, y; spatial x, y, z) in mm, with the
        paper's claimed position level dotted for a planar curve (the paper's arms are planar), and the angles in
        mrad (planar psi and the palm angles; spatial the rotation vector of the orientation error). Max |e| solid
        with circles, RMS dashed with squares.
    """
    trial = np.asarray(curve["trial"])
    names = [key[4:] for key in curve if key.startswith("max_")]
    spatial = "z" in names
    lengths = _SPATIAL_LENGTHS if spatial else LENGTH_TASKS
    groups = [[n for n in names if n in lengths], [n for n in names if n not in lengths]]
    groups = [g for g in groups if g]
    fig = Figure(figsize=(8.0, 1.2 + 3.0 * len(groups)), layout="constrained")
    axs = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    k = 0
    for ax, group in zip(axs, groups, strict=True):
        in_metres = group[0] in lengths
        unit = "mm" if in_metres else "mrad"
        for name in group:
            scale = task_scale(name)[0]
            color = _coord_color(name, k)
            k += 1
            sym = f"$r_{name[1]}$" if spatial and not in_metres else task_label(name)
            ax.plot(trial, scale * np.asarray(curve[f"max_{name}"]), color=color, marker="o", ms=5, lw=1.3,
                    label=f"max |e| {sym}")
            ax.plot(trial, scale * np.asarray(curve[f"rms_{name}"]), color=color, marker="s", ms=4, lw=1.0,
                    ls="--", mfc="white", label=f"RMS e {sym}")
        if in_metres:
            if not spatial:
                ax.axhline(_PAPER_POSITION_MM, color="C2", lw=1.2, ls=":", label=_PAPER_POSITION_LABEL)
            ax.set_title("object centre position", loc="left", fontsize=9, pad=2)
        elif spatial:
            ax.set_title(r"object orientation: rotation vector $r = \log(R_d R^T)$", loc="left", fontsize=9, pad=2)
        else:
            ax.set_title(r"angles: object rotation $\psi$, palm angles $\varphi_i$", loc="left", fontsize=9,
                         pad=2)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.yaxis.set_minor_formatter(FuncFormatter(_log_minor_label))
        ax.set_ylabel(f"error [{unit}]")
        ax.grid(True, which="both", alpha=0.3)
        _side_legend(ax)
    axs[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    axs[-1].set_xlabel("trial")
    fig.suptitle(f"learning curve over {len(trial)} trials: max |e| and RMS e per trial "
                 f"({PLANT_LABELS.get(plant, f'{plant} plant')})", fontsize=12)
    return fig


def plot_friction_margins(runs: Mapping[str, SimResult]) -> Figure:
    """Friction margin mu N_i - |T_i| of every rolling contact over time, one panel per contact, runs overlaid.

    Args:
        runs: label -> finished run; uses ``rec.contact`` (J, n_arms, 3) = N_i, T_i [N], d_i [m] and each
            run's ``model.mu``. The contacts are the rolling palms of the first run.

    Returns:
        A figure with one axes per rolling contact; margins [N] over t[:J] [s], the zero line, and the
        region below zero (outside the friction cone: the palm would slip) shaded red.
    """
    _check_runs(runs)
    first = next(iter(runs.values()))
    arms = rolling_arms(first.model)
    if not arms:
        raise ValueError("the runs have no rolling contacts, so no friction margins")
    fig = Figure(figsize=(_FIG_WIDTH, 1.0 + _PANEL_HEIGHT * len(arms)), layout="constrained")
    axs = fig.subplots(len(arms), 1, sharex=True, squeeze=False)[:, 0]
    for ax, a in zip(axs, arms, strict=True):
        for k, (label, result) in enumerate(runs.items()):
            N, T = result.rec.contact[:, a, 0], result.rec.contact[:, a, 1]
            margin = result.model.mu * N - np.abs(T)
            t = result.t[: margin.shape[0]]
            low = np.nanmin(margin) if np.any(np.isfinite(margin)) else np.nan
            ax.plot(t, margin, color=_run_color(k), lw=1.0, label=f"{label}\nmin {low:.3g} N")
        ax.axhline(0.0, color="k", lw=0.9)
        lo, hi = ax.get_ylim()
        hi = max(hi, 0.1)
        lo = min(lo, -0.15 * hi)  # always show some of the region below zero
        ax.axhspan(lo, 0.0, color="red", alpha=0.1, lw=0, zorder=0.5, label="outside the friction cone (slip)")
        ax.set_ylim(lo, hi)
        ax.set_ylabel(rf"$\mu N_{{{a + 1}}} - |T_{{{a + 1}}}|$ [N]")
        ax.set_title(f"contact {a + 1} (palm of arm {a + 1})", loc="left", fontsize=9, pad=2)
        ax.grid(True, alpha=0.3)
        _side_legend(ax)
    axs[-1].set_xlim(*_time_span(runs))
    axs[-1].set_xlabel("t [s]")
    cone = " ".join(dict.fromkeys(FRICTION_ON_PLANT.get(r.plant, "").strip() for r in runs.values()))
    fig.suptitle(_plant_title(rf"friction margins $\mu N_i - |T_i|$, $\mu$ = {first.model.mu:g}" + "\n" + cone, runs),
                 fontsize=12)
    return fig


def plot_object_path(runs: Mapping[str, SimResult], *, zoom: bool | float = True) -> Figure:
    """The object centre's path in the plane for every run, and its deviation from the desired path.

    Args:
        runs: label -> finished run; uses ``p`` and ``p_d`` (J+1, n_task) (columns "x", "y" [m]) and
            ``e`` = p_d - p.
        zoom: as in :func:`plot_position_error`, for the limits of the deviation panel [mm].

    Returns:
        A figure with two axes of equal aspect: left, the paths x-y [m] over the first run's desired path
        (a pale band, :data:`closedchain.figures.DESIRED_PATH_STYLE`) with the start marked; right, the deviation p - p_d = -e in the plane [mm] with a circle of
        the paper's claimed level (1.5 mm).
    """
    _check_runs(runs)
    fig = Figure(figsize=(12.0, 6.2), layout="constrained")
    ax_path, ax_dev = fig.subplots(1, 2)
    first = next(iter(runs.values()))
    ix, iy = first.task_names.index("x"), first.task_names.index("y")
    ax_path.plot(first.p_d[:, ix], first.p_d[:, iy], label="desired path", zorder=1.5, **DESIRED_PATH_STYLE)
    ax_path.plot(first.p_d[0, ix], first.p_d[0, iy], "o", color="0.45", ms=6, ls="none", label="start",
                 zorder=3)
    peaks = []
    for k, (label, result) in enumerate(runs.items()):
        ix, iy = result.task_names.index("x"), result.task_names.index("y")
        color = _run_color(k)
        ax_path.plot(result.p[:, ix], result.p[:, iy], color=color, lw=1.0, label=label)
        dev = -1e3 * result.e[:, [ix, iy]]
        peak = _peak(np.hypot(dev[:, 0], dev[:, 1]))
        peaks.append(peak)
        ax_dev.plot(dev[:, 0], dev[:, 1], color=color, lw=0.9, label=f"{label}\nmax |p - p_d| = {peak:.3g} mm")
    ax_dev.add_patch(Circle((0.0, 0.0), _PAPER_POSITION_MM, fc=(0.17, 0.63, 0.17, 0.13), ec="C2", lw=1.0,
                            label=_PAPER_POSITION_LABEL, zorder=0.5))
    ax_dev.plot(0.0, 0.0, "+", color="k", ms=10, zorder=4)
    half = _zoom_limit(peaks, _PAPER_POSITION_MM, zoom)
    ax_dev.set_aspect("equal", adjustable="datalim")
    if half is not None:
        ax_dev.set_xlim(-half, half)
        ax_dev.set_ylim(-half, half)
        ax_dev.set_aspect("equal", adjustable="box")
        ax_dev.set_title(f"deviation from the desired path, zoom $\\pm${half:.3g} mm\n(larger deviations "
                         "leave the frame)", fontsize=10)
    else:
        ax_dev.set_title("deviation from the desired path", fontsize=10)
    ax_dev.set_xlabel("$x - x_d$ [mm]")
    ax_dev.set_ylabel("$y - y_d$ [mm]")
    ax_dev.grid(True, alpha=0.3)
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.set_title("object centre path", fontsize=10)
    ax_path.grid(True, alpha=0.3)
    ax_path.legend(fontsize=8, loc="upper left", frameon=True)
    handles, labels = ax_dev.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="outside lower center", ncol=len(handles), frameon=False)
    fig.suptitle(_plant_title("object centre in the plane", runs), fontsize=12)
    return fig


def last_finite_time(result: SimResult) -> float:
    """Time of the last recorded state that is finite [s] (the end of what can be drawn)."""
    finite = np.flatnonzero(np.all(np.isfinite(result.rec.z), axis=1))
    if not finite.size:
        raise ValueError("the run has no finite state to animate")
    return float(result.t[finite[-1]])


def _frame_rows(result: SimResult, t_start: float, t_end: float | None, fps: float) -> np.ndarray:
    """Recorded rows nearest to t_start, t_start + 1/fps, ... up to t_end (both ends included)."""
    if fps <= 0.0:
        raise ValueError(f"fps must be positive, got {fps}")
    t_last = last_finite_time(result)
    finite = np.flatnonzero(np.all(np.isfinite(result.rec.z), axis=1))
    end = min(t_start + _ANIMATION_SPAN, t_last) if t_end is None else t_end
    if not 0.0 <= t_start <= end <= t_last + 1e-12:
        raise ValueError(f"need 0 <= t_start <= t_end <= {t_last:g} s (the recorded span), "
                         f"got t_start = {t_start:g} s, t_end = {end:g} s")
    # 1e-9: a span that is a whole number of frame intervals keeps its last frame despite rounding
    n = int(np.floor((end - t_start) * fps + 1e-9)) + 1
    times = t_start + np.arange(n) / fps
    h = result.stride * result.settings.h  # time between recorded rows [s]
    return np.clip(np.rint(times / h).astype(int), 0, finite[-1])


def _animation_limits(result: SimResult, rows: np.ndarray, size: tuple[float, float]) -> tuple:
    """(x_min, x_max, y_min, y_max) [m] enclosing the bases, every link and the object in the frames."""
    model = result.model
    nq = model.nq
    pts = [model.arm_base]
    for j in rows:
        z = result.rec.z[j]
        pts += [arm_points(model, z, a)[1] for a in range(model.n_arms)]
    reach = model.obj_radius if model.obj_radius > 0.0 else 0.5 * float(np.hypot(*size))
    centres = result.rec.z[rows, nq : nq + 2]
    pts += [centres + reach, centres - reach]
    P = np.vstack(pts)
    lo = P.min(axis=0) - _ANIMATION_MARGIN
    hi = P.max(axis=0) + _ANIMATION_MARGIN
    return lo[0], hi[0], lo[1], hi[1]


def _draw_frame(ax: Axes, result: SimResult, j: int, size: tuple[float, float]) -> list[Artist]:
    """Draw the mechanism at row j with figures.py's helpers; returns the artists added."""
    model = result.model
    nq = model.nq
    before = set(ax.get_children())
    z = result.rec.z[j]
    trail = result.rec.z[: j + 1, nq : nq + 2]
    ax.plot(trail[:, 0], trail[:, 1], color="k", lw=1.0, zorder=1.6)
    draw_object(ax, model, z[nq : nq + 3], 1.0, size)
    for a in range(model.n_arms):
        draw_arm(ax, model, z, a, 1.0)
    return [c for c in ax.get_children() if c not in before]


def _animation_figure(result: SimResult, rows: np.ndarray, size: tuple[float, float]) -> tuple[Figure, Axes]:
    """The animation's fixed part: limits, the bases, the desired path and the legend."""
    model = result.model
    fig = Figure(figsize=(_ANIMATION_SIZE, _ANIMATION_SIZE), layout="constrained")
    ax = fig.subplots()
    x0, x1, y0, y1 = _animation_limits(result, rows, size)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal", adjustable="box")  # fixed limits: the view must not move between frames
    ax.grid(True, alpha=0.25)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ix, iy = result.task_names.index("x"), result.task_names.index("y")
    ax.plot(result.p_d[:, ix], result.p_d[:, iy], zorder=1.5, label="desired path", **DESIRED_PATH_STYLE)
    ax.plot(model.arm_base[:, 0], model.arm_base[:, 1], "^", ms=13, mfc="0.35", mec="k", zorder=4, ls="none")
    handles = [Line2D([], [], color=arm_color(a), lw=4.5, label=f"arm {a + 1}") for a in range(model.n_arms)]
    handles += [Line2D([], [], label="desired path", **DESIRED_PATH_STYLE),
                Line2D([], [], color="k", lw=1.0, label="object centre path")]
    fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=len(handles), frameon=False)
    return fig, ax


def save_animation(result: SimResult, path: str | Path, *, t_start: float = 0.0, t_end: float | None = None,
                   fps: float = 25, title: str | None = None, object_size: tuple[float, float] | None = None,
                   progress: Callable[[float], None] | None = None) -> Path:
    """Write a GIF (or an MP4) of the arms and the object moving, drawn as in
    :func:`closedchain.figures.plot_snapshots`.

    Frames are the recorded samples nearest to t_start + k / fps [s], k = 0, 1, ... up to t_end, so the
    animation plays in real time at ``fps`` frames per second. Each frame shows the time and the plant in its
    title, the desired object path as a pale band (as in its legend) and the object centre's path so far.

    Args:
        result: a finished run; uses ``rec.z`` (J+1, nz) [rad, m], ``p_d`` (J+1, n_task) and ``t`` [s].
        path: the file to write, ``.gif`` (Pillow) or ``.mp4`` (ffmpeg, where installed); its folder must
            exist.
        t_start: first frame [s].
        t_end: last frame [s]; default one cycle of the paper's motion after t_start (1 s), or the end of
            the run if sooner.
        fps: frames per second of simulated time, and of playback [1/s].
        title: optional prefix of the frame title (e.g. the run's label).
        object_size: (width, height) of a box object [m]; default as in the snapshots. Ignored for a disc.
        progress: called with the fraction of frames written.

    Returns:
        The path written. It has floor((t_end - t_start) fps) + 1 frames of 600 x 600 pixels.

    Raises:
        ValueError: for times outside the recorded span, another suffix, or an MP4 without ffmpeg.
    """
    out = Path(path)
    writer = movie_writer(out)
    rows = _frame_rows(result, t_start, t_end, fps)
    size = object_size if object_size is not None else default_box_size(result.model)
    fig, ax = _animation_figure(result, rows, size)
    fig.set_dpi(_ANIMATION_DPI)
    canvas = FigureCanvasAgg(fig)

    def frames():
        artists: list[Artist] = []
        for k, j in enumerate(rows):
            for artist in artists:
                artist.remove()
            artists = _draw_frame(ax, result, int(j), size)
            stamp = f"t = {result.t[j]:.2f} s ({plant_label(result)})"
            ax.set_title(f"{title}: {stamp}" if title else stamp, fontsize=11)
            canvas.draw()
            yield np.asarray(canvas.buffer_rgba())
            if progress is not None:
                progress((k + 1) / len(rows))
            if k == 0:
                # the limits are fixed, so the first frame's layout holds for all; solving it again per frame
                # took most of the animation's time
                fig.set_layout_engine("none")

    write_movie(out, writer, frames(), fps, canvas.get_width_height())
    return out


REPRODUCTION_FILES = {
    "fig5_x_error": "fig5_x_error.png",
    "fig6_y_error": "fig6_y_error.png",
    "fig7_force_error_robot1": "fig7_force_error_robot1.png",
    "fig8_force_error_robot2": "fig8_force_error_robot2.png",
    "learning_curve": "learning_curve.png",
    "friction_margins": "friction_margins.png",
    "object_path": "object_path.png",
    "animation": "animation.gif",
}
"""Name -> file name of everything :func:`save_reproduction_figures` writes."""

BEYOND_FILES = {name: f"beyond_{REPRODUCTION_FILES[name]}" for name in
                ("fig5_x_error", "fig6_y_error", "fig7_force_error_robot1", "fig8_force_error_robot2")}
"""Name -> file name of the paper's Figs. 5-8 redrawn for the controllers beyond it (:func:`save_beyond_figures`)."""


def _papers_figures(runs: Mapping[str, SimResult]) -> dict[str, Callable[[], Figure]]:
    """The paper's Figs. 5-8 for the runs (label -> run, in legend order), by their names in REPRODUCTION_FILES,
    each as the function that draws it."""
    return {
        "fig5_x_error": lambda: plot_position_error(runs, "x"),
        "fig6_y_error": lambda: plot_position_error(runs, "y"),
        "fig7_force_error_robot1": lambda: plot_force_error(runs, 1),
        "fig8_force_error_robot2": lambda: plot_force_error(runs, 2),
    }


def beyond_figure_jobs(runs: Mapping[str, SimResult], out_dir: str | Path) -> dict[str, Callable[[], Path]]:
    """The jobs (see :mod:`closedchain.drawing`) that write the paper's Figs. 5-8 for the runs that go beyond
    it (label -> run, in legend order) into out_dir, by the names of BEYOND_FILES."""
    out = Path(out_dir)
    return {name: figure_job(make, out / BEYOND_FILES[name], DPI) for name, make in _papers_figures(runs).items()}


def save_beyond_figures(runs: Mapping[str, SimResult], out_dir: str | Path) -> dict[str, Path]:
    """The paper's Figs. 5-8 for the runs that go beyond it (label -> run, in legend order), into out_dir."""
    return draw_all(beyond_figure_jobs(runs, out_dir))


def reproduction_figure_jobs(runs: Mapping[str, SimResult], curve: Mapping[str, np.ndarray],
                             final_nn_label: str, out_dir: str | Path) -> dict[str, Callable[[], Path]]:
    """The jobs (see :mod:`closedchain.drawing`) of :func:`save_reproduction_figures`, the animation first (the
    longest); out_dir must exist."""
    if final_nn_label not in runs:
        raise KeyError(f"final_nn_label {final_nn_label!r} is not one of the runs {list(runs)}")
    out = Path(out_dir)
    makers = {
        **_papers_figures(runs),
        "learning_curve": lambda: plot_learning_curve(curve),
        "friction_margins": lambda: plot_friction_margins(runs),
        "object_path": lambda: plot_object_path(runs),
    }
    jobs = {"animation": lambda: save_animation(runs[final_nn_label], out / REPRODUCTION_FILES["animation"],
                                                title=final_nn_label)}
    jobs.update({name: figure_job(make, out / REPRODUCTION_FILES[name], DPI) for name, make in makers.items()})
    return jobs


def save_reproduction_figures(runs: Mapping[str, SimResult], curve: Mapping[str, np.ndarray],
                              final_nn_label: str, out_dir: str | Path) -> dict[str, Path]:
    """Write the reproduction's figures and the animation into out_dir (created if missing).

    Args:
        runs: label -> finished run, in the legend order.
        curve: the learning curve of the neural compensator (see :func:`plot_learning_curve`).
        final_nn_label: the label in ``runs`` of the last trained run, which is animated.
        out_dir: destination folder.

    Returns:
        Name -> path of each file, for the names and files of :data:`REPRODUCTION_FILES`.
    """
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    return draw_all(reproduction_figure_jobs(runs, curve, final_nn_label, out_dir))
