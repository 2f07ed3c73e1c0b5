"""Figures of a finished run: task errors, contact and internal forces, and snapshots of the mechanism.

Each ``plot_*`` function takes a :class:`closedchain.sim.SimResult` and returns a
:class:`matplotlib.figure.Figure` built directly (no pyplot, so no global state and no ``show()``);
:func:`save_figures` writes the three of them as PNG files.

Units on the plots: task errors e = p_d - p in mm (x, y) and mrad (every angle); forces in N, moments in
N m, positions in m. Internal forces are the model's own (docs/model.md §1): for two rolling palms the
paper's squeeze F12 = lam_1 . e12; in general the virtual-linkage members ``int_probe`` (a squeeze F_ij
between grasps i and j [N], or a moment M_k at weld grasp k [N m]). Friction is checked, not enforced,
so the friction margin mu N_i - |T_i| [N] may go negative; such stretches are shaded red.

Arm colours are the same in every figure (arm i is matplotlib's colour ``C{i-1}``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Polygon
from matplotlib.patheffects import Normal, Stroke
from matplotlib.transforms import Bbox

from .drawing import draw_all, figure_job
from .model import INT_F12, INT_LINKAGE, ROLLING, Model
from .sim import SimResult

DPI = 120
"""Resolution of the saved PNG files [dots per inch]."""
_PANEL_HEIGHT = 1.75
"""Height of one time-series panel [in]."""
_FIG_WIDTH = 9.0
"""Width of the time-series figures [in]."""
_DEFAULT_BOX_SIDE = 0.1
"""Side of the drawn box when the weld grasp points do not size it (all at the centre) [m]."""
_SNAPSHOT_ALPHA_MIN = 0.2
"""Opacity of the earliest snapshot; later ones fade in linearly up to 1 [-]."""
_LABEL_FONTSIZE = 7
"""Font size of the snapshot numbers [pt]."""
_LABEL_RINGS = 8
"""Rings of free spots tried around a snapshot's number before it is left where it overlaps [-]."""
DESIRED_PATH_STYLE = {"color": "0.6", "lw": 3.0, "alpha": 0.5, "solid_capstyle": "round"}
"""The desired object path: a pale solid band under the object's own path. Solid, not dashed: a path that
retraces itself (the paper's straight-line motion passes each point four times in 2 s) fills in its own dashes,
so a dashed legend entry would not match what is drawn."""

LENGTH_TASKS = ("x", "y")
_GREEK = {"psi": r"\psi", "phi": r"\varphi"}
_MEMBER_COLORS = ("k", "C4", "C5", "C6", "C8", "C9", "C7")
"""Colours of internal-force members, apart from the arm colours C0, C1, ... of the same figure."""


def arm_color(a: int) -> str:
    return f"C{a % 10}"


def task_label(name: str) -> str:
    """Mathtext symbol of a task coordinate: x, y, psi, phi_1, q_3_1 -> $x$, $y$, $\\psi$, $\\varphi_1$, $q_{3,1}$."""
    head, *idx = name.split("_")
    sym = _GREEK.get(head, head)
    return f"${sym}_{{{','.join(idx)}}}$" if idx else f"${sym}$"


def _task_description(name: str) -> str:
    """Plain words for a task coordinate (x, y, psi, phi_<arm>, q_<arm>_<joint>)."""
    head, *idx = name.split("_")
    if head in LENGTH_TASKS:
        return f"object centre {head}"
    if head == "psi":
        return "object rotation"
    if head == "phi":
        return f"palm angle of arm {idx[0]}"
    return f"posture: joint {idx[1]} of arm {idx[0]}"


def task_scale(name: str) -> tuple[float, str]:
    """Plot scale and unit of a task coordinate's error: mm for lengths, mrad for angles."""
    return (1e3, "mm") if name in LENGTH_TASKS else (1e3, "mrad")


def _internal_members(model: Model) -> list[tuple[str, str]]:
    """(mathtext label, unit) of each internal-force component, in the order of ``f_int``."""
    if model.int_mode == INT_F12:
        return [("$F_{12}$", "N")]
    if model.int_mode != INT_LINKAGE:
        return []
    out = []
    for i, j in model.int_probe[: model.n_int]:
        if j >= 0:
            out.append((f"$F_{{{i + 1}{j + 1}}}$", "N"))
        else:
            out.append((f"$M_{{{i + 1}}}$", "N m"))
    return out


def _force_time(result: SimResult) -> np.ndarray:
    """(J,) times of the force rows [s] (forces exist only where a torque is applied)."""
    return result.t[: result.rec.f_int.shape[0]]


def rolling_arms(model: Model) -> list[int]:
    return [a for a in range(model.n_arms) if model.grasp_type[a] == ROLLING]


FRICTION_ON_PLANT = {"rigid": " (checked, not enforced)",
                     "mujoco": " (enforced by MuJoCo's contacts: at the cone's edge a palm slides)"}
"""What the friction cone means on each plant, for the forces figure."""
PLANT_LABELS = {"rigid": "rigid plant", "mujoco": "MuJoCo plant"}
"""How a figure names the plant a run ran on (``SimResult.plant``)."""


def plant_label(result: SimResult) -> str:
    return PLANT_LABELS.get(result.plant, f"{result.plant} plant")


def _suptitle(fig: Figure, what: str, title: str | None, result: SimResult) -> None:
    text = f"{title}: {what}" if title else what
    first, *rest = text.split("\n", 1)
    fig.suptitle("\n".join([f"{first} ({plant_label(result)})", *rest]), fontsize=12)


def check_time_series(result: SimResult) -> None:
    """Raise ValueError, saying why, for a run with nothing to draw over time (it ended at its first step)."""
    if result.t.shape[0] < 2:
        t0 = float(result.t[0]) if result.t.size else 0.0
        raise ValueError(f"the run ended at its first step (t = {t0:g} s), so it has no time series to draw "
                         "(see the events in metrics.json)")


def _finish_time_axes(axs: Sequence[Axes], t: np.ndarray) -> None:
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])  # t has two rows or more (check_time_series), so the span is not empty
    axs[-1].set_xlabel("t [s]")


def _side_legend(ax: Axes) -> None:
    """Legend to the right of the axes, so that it never hides a curve."""
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)


def plot_task_errors(result: SimResult, *, title: str | None = None) -> Figure:
    """Tracking error of every task coordinate over time, one panel each.

    Args:
        result: a finished run; uses ``t`` (J+1,) [s] and ``e`` (J+1, n_task) = p_d - p [m, rad].
        title: optional prefix of the figure title (e.g. the scenario name).

    Returns:
        A figure with ``n_task`` stacked axes sharing the time axis; lengths in mm, angles in mrad. Each
        panel notes the run's max |e| and RMS e in the same unit.

    Raises:
        ValueError: for a run that ended at its first step (a single sample has no time axis).
    """
    check_time_series(result)
    names = result.task_names
    t = result.t
    fig = Figure(figsize=(_FIG_WIDTH, 0.9 + _PANEL_HEIGHT * len(names)), layout="constrained")
    axs = fig.subplots(len(names), 1, sharex=True, squeeze=False)[:, 0]
    for i, (ax, name) in enumerate(zip(axs, names, strict=True)):
        scale, unit = task_scale(name)
        e = result.e[:, i] * scale
        ax.plot(t, e, color="C0", lw=1.2)
        ax.axhline(0.0, color="0.4", lw=0.7)
        ax.set_ylabel(f"$e$ {task_label(name)} [{unit}]")
        finite = e[np.isfinite(e)]
        if finite.size:
            stats = f"max |e| = {np.max(np.abs(finite)):.3g} {unit},  RMS = {np.sqrt(np.mean(finite**2)):.3g} {unit}"
            ax.set_title(stats, loc="right", fontsize=8, pad=2)
        ax.set_title(_task_description(name), loc="left", fontsize=9, pad=2)
    _finish_time_axes(axs, t)
    _suptitle(fig, "task-space tracking error $e = p_d - p$", title, result)
    return fig


def _plot_internal(axs_val: Axes, axs_err: Axes, t: np.ndarray, f: np.ndarray, f_d: np.ndarray,
                   members: list[tuple[str, str]], idx: list[int], unit: str, heading: str) -> None:
    for n, k in enumerate(idx):
        label, _ = members[k]
        color = _MEMBER_COLORS[n % len(_MEMBER_COLORS)]
        axs_val.plot(t, f[:, k], color=color, lw=0.9, label=label)
        axs_val.axhline(f_d[k], color=color, lw=1.0, ls="--", label=f"desired {f_d[k]:.3g} {unit}")
        err = f_d[k] - f[:, k]
        peak = np.nanmax(np.abs(err)) if np.any(np.isfinite(err)) else np.nan
        axs_err.plot(t, err, color=color, lw=0.9, label=f"$f_d$ $-$ {label}\nmax |.| = {peak:.3g} {unit}")
    axs_err.axhline(0.0, color="0.4", lw=0.7)
    kind = "internal force" if unit == "N" else "internal moment"
    axs_val.set_ylabel(f"{kind.split()[1]} [{unit}]")
    axs_err.set_ylabel(f"error [{unit}]")
    axs_val.set_title(heading, loc="left", fontsize=9, pad=2)
    axs_err.set_title(f"{kind} error, desired $-$ actual", loc="left", fontsize=9, pad=2)
    for ax in (axs_val, axs_err):
        _side_legend(ax)


def plot_contact_forces(result: SimResult, *, title: str | None = None) -> Figure:
    """Internal forces against their desired values, and the rolling contacts' normal and friction forces.

    Panels, top to bottom (a group is left out when the model has none of it):

    * internal forces [N] (squeeze members; F12 for two palms) with f_d dashed, then their error f_d - f [N];
    * internal moments [N m] at weld grasps with their desired values, then their error [N m];
    * normal forces N_i [N] of the rolling palms (N_i > 0: the palm pushes);
    * tangential forces T_i [N] with the friction cone +-mu N_i dashed and shaded;
    * friction margins mu N_i - |T_i| [N] with the zero line; stretches outside the cone shaded red.

    Args:
        result: a finished run; uses ``rec.f_int`` (J, n_int) [N, N m], ``f_d`` (n_int,) and
            ``rec.contact`` (J, n_arms, 3) = N_i [N], T_i [N], d_i [m].
        title: optional prefix of the figure title.

    Returns:
        The figure. A model with neither internal forces nor rolling palms gets one axes with a note.

    Raises:
        ValueError: for a run that ended at its first step (no applied force to draw).
    """
    check_time_series(result)
    model = result.model
    t = _force_time(result)
    members = _internal_members(model)
    squeeze = [k for k, (_, u) in enumerate(members) if u == "N"]
    moments = [k for k, (_, u) in enumerate(members) if u != "N"]
    rolling = rolling_arms(model)
    n_panels = 2 * bool(squeeze) + 2 * bool(moments) + 3 * bool(rolling)
    fig = Figure(figsize=(_FIG_WIDTH, 0.9 + _PANEL_HEIGHT * max(n_panels, 1)), layout="constrained")
    _suptitle(fig, "internal and contact forces", title, result)
    if n_panels == 0:
        ax = fig.subplots()
        ax.text(0.5, 0.5, "no internal forces and no rolling contacts in this model", ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
        return fig
    axs = list(fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0])
    f = result.rec.f_int
    if squeeze:
        if model.int_mode == INT_F12:
            heading = r"internal force: the paper's critical force $F_{12} = \lambda_1 \cdot e_{12}$ (> 0: squeezing)"
        else:
            heading = "internal squeeze forces $F_{ij}$ between grasps i and j (> 0: squeezing)"
        _plot_internal(axs.pop(0), axs.pop(0), t, f, result.f_d, members, squeeze, "N", heading)
    if moments:
        _plot_internal(axs.pop(0), axs.pop(0), t, f, result.f_d, members, moments, "N m",
                       "internal moments $M_k$ at weld grasps k")
    if rolling:
        ax_n, ax_t, ax_m = axs
        mu = model.mu
        for a in rolling:
            c = arm_color(a)
            N = result.rec.contact[:, a, 0]
            T = result.rec.contact[:, a, 1]
            cone = mu * N
            margin = cone - np.abs(T)
            ax_n.plot(t, N, color=c, lw=0.9, label=f"$N_{{{a + 1}}}$")
            ax_t.fill_between(t, -cone, cone, color=c, alpha=0.08, lw=0)
            ax_t.plot(t, cone, color=c, lw=0.9, ls="--", label=rf"$\pm\mu N_{{{a + 1}}}$")
            ax_t.plot(t, -cone, color=c, lw=0.9, ls="--")
            ax_t.plot(t, T, color=c, lw=0.9, label=f"$T_{{{a + 1}}}$")
            low = np.nanmin(margin) if np.any(np.isfinite(margin)) else np.nan
            label = rf"$\mu N_{{{a + 1}}} - |T_{{{a + 1}}}|$" f"\nmin {low:.3g} N"
            ax_m.plot(t, margin, color=c, lw=0.9, label=label)
            ax_m.fill_between(t, margin, 0.0, where=margin < 0.0, color="red", alpha=0.35, lw=0)
            if np.nanmin(N) <= 0.0:
                ax_n.axhline(0.0, color="red", lw=0.8)
        ax_m.axhline(0.0, color="k", lw=0.9)
        ax_n.set_ylabel("$N_i$ [N]")
        ax_t.set_ylabel("$T_i$ [N]")
        ax_m.set_ylabel("margin [N]")
        ax_n.set_title("normal forces of the rolling palms (> 0: pushing)", loc="left", fontsize=9, pad=2)
        cone = FRICTION_ON_PLANT.get(result.plant, "")
        cone_title = rf"tangential forces and friction cone $|T_i| \leq \mu N_i$, $\mu$ = {mu:g}{cone}"
        ax_t.set_title(cone_title, loc="left", fontsize=9, pad=2)
        ax_m.set_title(r"friction margins $\mu N_i - |T_i|$ (< 0: outside the cone, shaded)", loc="left", fontsize=9,
                       pad=2)
        for ax in (ax_n, ax_t, ax_m):
            _side_legend(ax)
    _finish_time_axes(fig.axes, result.t)
    return fig


def arm_points(model: Model, z: np.ndarray, a: int) -> tuple[np.ndarray, np.ndarray]:
    """Absolute link angles (n_links,) [rad] and joint positions (n_links + 1, 2) [m] of arm a at z.

    Row 0 is the base, row n_links the tip of the last link (docs/model.md §1: absolute angle =
    base angle + cumulative sum of the relative joint angles).
    """
    q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
    theta = model.arm_base_angle[a] + np.cumsum(z[q0 : q0 + nl])
    lengths = model.link_len[q0 : q0 + nl]
    steps = lengths[:, None] * np.column_stack([np.cos(theta), np.sin(theta)])
    P = np.vstack([model.arm_base[a], model.arm_base[a] + np.cumsum(steps, axis=0)])
    return theta, P


def _rot(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def default_box_size(model: Model) -> tuple[float, float]:
    """A square whose sides pass through the outermost weld grasp point [m]."""
    welds = [a for a in range(model.n_arms) if model.grasp_type[a] != ROLLING]
    half = float(np.max(np.abs(model.weld_r[welds]))) if welds else 0.0
    side = 2.0 * half if half > 0.0 else _DEFAULT_BOX_SIDE
    return side, side


def draw_object(ax: Axes, model: Model, pose: np.ndarray, alpha: float, size: tuple[float, float]) -> float:
    """Draw the disc or box at pose (x, y, psi); returns the object's drawn half-height [m]."""
    O = pose[:2]
    psi = pose[2]
    style = {"fc": (0.75, 0.75, 0.78, 0.55 * alpha), "ec": (0.2, 0.2, 0.2, alpha), "lw": 1.2, "zorder": 2}
    if model.obj_radius > 0.0:
        R = model.obj_radius
        ax.add_patch(Circle(tuple(O), R, **style))
        half = R
    else:
        w, h = size
        corners = np.array([[-w, -h], [w, -h], [w, h], [-w, h]]) / 2.0
        ax.add_patch(Polygon(O + corners @ _rot(psi).T, closed=True, **style))
        half = h / 2.0
    # a body-fixed radius line, straight up at psi = 0, shows the rotation
    tip = O + half * np.array([-np.sin(psi), np.cos(psi)])
    ax.plot([O[0], tip[0]], [O[1], tip[1]], color="k", lw=1.3, alpha=alpha, zorder=2.5, solid_capstyle="round")
    ax.plot(*O, "o", ms=3, color="k", alpha=alpha, zorder=2.5)
    return half


def draw_arm(ax: Axes, model: Model, z: np.ndarray, a: int, alpha: float) -> None:
    color = arm_color(a)
    theta, P = arm_points(model, z, a)
    nl = len(theta)
    ax.plot(P[:-1, 0], P[:-1, 1], color=color, lw=4.5, alpha=alpha, solid_capstyle="round", zorder=3)
    # the palm (last link) in the arm colour with a dark outline
    outline = [Stroke(linewidth=8.0, foreground=(0.1, 0.1, 0.1, alpha)), Normal()]
    ax.plot(P[-2:, 0], P[-2:, 1], color=color, lw=5.0, alpha=alpha, solid_capstyle="butt", zorder=3.2,
            path_effects=outline)
    ax.plot(P[1:nl, 0], P[1:nl, 1], "o", ms=5.5, mfc="white", mec=(0.1, 0.1, 0.1, alpha), mew=1.2, alpha=alpha,
            zorder=3.5)
    nq = model.nq
    O, psi = z[nq : nq + 2], z[nq + 2]
    if model.grasp_type[a] == ROLLING:
        # contact point C_i = O - R n_i, n_i = sigma_i v(phi_i) (docs/model.md §1)
        phi = theta[-1]
        n_i = model.palm_sigma[a] * np.array([-np.sin(phi), np.cos(phi)])
        C = O - model.obj_radius * n_i
    else:
        C = O + _rot(psi) @ model.weld_r[a]
        # the weld grasp point need not be the link tip (weld_tip = (along, lateral) in the link frame)
        k = nl - 1
        G = P[k] + _rot(theta[k]) @ model.weld_tip[a]
        ax.plot([P[-1, 0], G[0]], [P[-1, 1], G[1]], color=color, lw=1.5, alpha=alpha, zorder=3)
    ax.plot(*C, "D", ms=4.5, color="k", alpha=alpha, zorder=4)


def plot_snapshots(result: SimResult, n: int = 5, object_size: tuple[float, float] | None = None, *,
                   times: Sequence[float] | None = None, title: str | None = None) -> Figure:
    """The mechanism at n instants, earlier ones faded, over the path of the object's centre.

    Links are thick lines in the arm's colour, joints white dots, bases triangles, the palm (last link)
    outlined in black, grasp/contact points black diamonds. The object is a disc (with a body-fixed radius
    line, straight up at psi = 0) or a box rotated by psi. The instants are t_k = k T / n, k = 0 ... n-1,
    rounded to recorded samples. The grid leaves out t = T on purpose: ending at T, the paper run (T = 2 s,
    n = 5: t = 0, 0.5, ..., 2 s) would show one pose five times, since its straight-line sine motion of
    period 1 s passes the start point every half period.

    Args:
        result: a finished run; uses ``rec.z`` (J+1, nz) [rad, m], ``p_d`` (J+1, n_task) and ``t`` [s].
        n: number of snapshots (ignored when ``times`` is given).
        object_size: (width, height) of a box object [m]; default a square through the outermost weld
            grasp point. Ignored for a disc.
        times: explicit snapshot times [s] (each taken at the nearest recorded sample).
        title: optional prefix of the figure title.

    Returns:
        A figure with one axes, equal aspect, x and y in m.
    """
    model = result.model
    z_all = result.rec.z
    nq = model.nq
    finite = np.flatnonzero(np.all(np.isfinite(z_all), axis=1))
    last = int(finite[-1]) if finite.size else 0
    if times is not None:
        rows = [int(np.argmin(np.abs(result.t[: last + 1] - ti))) for ti in times]
    else:
        if n < 1:
            raise ValueError(f"n must be at least 1 snapshot, got {n}")
        rows = [int(round(k * last / n)) for k in range(n)]
    size = object_size if object_size is not None else default_box_size(model)

    fig = Figure(figsize=(7.5, 7.0), layout="constrained")
    ax = fig.subplots()
    path = z_all[: last + 1, nq : nq + 2]
    ax.plot(result.p_d[: last + 1, 0], result.p_d[: last + 1, 1], zorder=1.5, **DESIRED_PATH_STYLE)
    ax.plot(path[:, 0], path[:, 1], color="k", lw=1.0, zorder=1.6)
    alphas = []
    for k, j in enumerate(rows):
        fade = 1.0 if len(rows) == 1 else k / (len(rows) - 1)
        alphas.append(min(1.0, _SNAPSHOT_ALPHA_MIN + (1.0 - _SNAPSHOT_ALPHA_MIN) * fade))  # rounding may pass 1
        z = z_all[j]
        draw_object(ax, model, z[nq : nq + 3], alphas[-1], size)
        for a in range(model.n_arms):
            draw_arm(ax, model, z, a, alphas[-1])
    ax.plot(model.arm_base[:, 0], model.arm_base[:, 1], "^", ms=13, mfc="0.35", mec="k", zorder=4, ls="none")

    handles = [Line2D([], [], color=arm_color(a), lw=4.5, label=f"arm {a + 1}") for a in range(model.n_arms)]
    handles += [
        Line2D([], [], color="0.5", lw=5, path_effects=[Stroke(linewidth=8, foreground="k"), Normal()],
               label="palm / last link"),
        Line2D([], [], color="k", marker="D", ms=4.5, ls="none", label="contact / grasp point"),
        Line2D([], [], color="k", lw=1.0, label="object centre path"),
        Line2D([], [], label="desired path", **DESIRED_PATH_STYLE),
    ]
    fig.legend(handles=handles, fontsize=8, loc="outside lower center", ncol=min(len(handles), 4), frameon=False)
    ax.set_aspect("equal", adjustable="datalim")
    ax.margins(0.06)
    ax.grid(True, alpha=0.25)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    stamps = ", ".join(f"{k + 1}: {result.t[j]:.2f} s" for k, j in enumerate(rows))
    _suptitle(fig, f"snapshots (earlier ones faded)\n{stamps}", title, result)
    number_snapshots(ax, z_all[rows, nq : nq + 2], alphas)
    return fig


def _ring(n: int, step: float) -> list[tuple[float, float]]:
    """Spots on the n-th ring of radius n step around the origin, from straight below going round [pt]."""
    if n == 0:
        return [(0.0, 0.0)]
    angles = -0.5 * np.pi + 2.0 * np.pi * np.arange(8 * n) / (8 * n)
    return [(n * step * np.cos(a), n * step * np.sin(a)) for a in angles]


_LABEL_PAD = 0.15
"""Space between a snapshot number and its circle [fraction of the font size]."""


def _number(ax: Axes, text: str, xy: np.ndarray, offset: tuple[float, float], alpha: float):
    """A snapshot number at ``offset`` [pt] from ``xy`` [m]; returns it and its circle's extent [pixels]."""
    ann = ax.annotate(text, tuple(xy), xytext=offset, textcoords="offset points", ha="center", va="center",
                      fontsize=_LABEL_FONTSIZE, zorder=5, annotation_clip=False,
                      bbox={"boxstyle": f"circle,pad={_LABEL_PAD}", "fc": "white", "ec": (0.2, 0.2, 0.2, alpha),
                            "lw": 0.6})
    ann.set_in_layout(False)
    # the circle patch is sized only when drawn; matplotlib's circle box is the text's larger side plus the pad
    # on each side, centred on the text
    text_box = ann.get_window_extent()
    pad = _LABEL_PAD * _LABEL_FONTSIZE * ax.get_figure(root=True).dpi / 72.0  # [pixels]
    side = max(text_box.width, text_box.height) + 2.0 * pad
    x, y = (text_box.x0 + text_box.x1) / 2.0, (text_box.y0 + text_box.y1) / 2.0
    return ann, Bbox.from_bounds(x - side / 2.0, y - side / 2.0, side, side)


def number_snapshots(ax: Axes, centres: np.ndarray, alphas: Sequence[float]) -> list:
    """Number the snapshots 1, 2, ... just below their objects' centres, no number covering another.

    A number whose spot is taken (objects close together, e.g. in a short run) goes to the nearest free spot
    on rings around it inside the axes, with a thin line to its object's centre. Spots are found in display
    space, so the figure's layout is settled first (the equal aspect fixes the limits only when drawn);
    offsets are in points, so the numbers keep apart at whatever resolution the figure is saved.

    Args:
        ax: the snapshot axes, everything else already drawn.
        centres: (n, 2) object centres [m]; alphas: (n,) opacity of each snapshot [-].

    Returns:
        The n annotations, in order.
    """
    fig = ax.get_figure(root=True)
    fig.draw_without_rendering()
    frame = ax.get_window_extent()
    to_pixels = fig.dpi / 72.0
    taken: list[Bbox] = []
    out = []
    for k, (xy, alpha) in enumerate(zip(centres, alphas, strict=True)):
        ann, box = _number(ax, str(k + 1), xy, (0.0, 0.0), alpha)  # its circle, centred on the object
        step = 1.15 * max(box.width, box.height) / to_pixels  # one circle apart, and a little [pt]
        spots = [(dx, dy - step) for n in range(_LABEL_RINGS + 1) for dx, dy in _ring(n, step)]
        free = [o for o in spots if _fits(box.translated(o[0] * to_pixels, o[1] * to_pixels), frame, taken)]
        offset = free[0] if free else spots[0]  # no free spot: keep the number where it belongs, not drop it
        ann.remove()
        ann, box = _number(ax, str(k + 1), xy, offset, alpha)
        if offset != spots[0]:
            line = ax.annotate("", tuple(xy), xytext=offset, textcoords="offset points", zorder=4.9,
                               annotation_clip=False, arrowprops={"arrowstyle": "-", "lw": 0.6, "shrinkA": 0.0,
                                                                  "shrinkB": 0.0, "color": (0.2, 0.2, 0.2, alpha)})
            line.set_in_layout(False)
        taken.append(box)
        out.append(ann)
    return out


def _fits(box: Bbox, frame: Bbox, taken: list[Bbox]) -> bool:
    inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
    return inside and not any(box.overlaps(b) for b in taken)


RUN_FIGURES = ("errors.png", "forces.png", "snapshots.png")
"""The files :func:`save_figures` writes, in its order."""


def save_figures(result: SimResult, out_dir: str | Path, *, object_size: tuple[float, float] | None = None,
                 title: str | None = None) -> list[Path]:
    """Write ``errors.png``, ``forces.png`` and ``snapshots.png`` into out_dir (created if missing).

    Args:
        result: a finished run.
        out_dir: destination folder.
        object_size: (width, height) of a box object [m], passed to :func:`plot_snapshots`.
        title: optional prefix of every figure title (e.g. the scenario name).

    Returns:
        The paths written, in the order above.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    errors, forces, snapshots = RUN_FIGURES
    jobs = {
        errors: figure_job(lambda: plot_task_errors(result, title=title), out / errors, DPI),
        forces: figure_job(lambda: plot_contact_forces(result, title=title), out / forces, DPI),
        snapshots: figure_job(lambda: plot_snapshots(result, object_size=object_size, title=title), out / snapshots,
                              DPI),
    }
    return list(draw_all(jobs).values())
