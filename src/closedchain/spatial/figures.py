"""3-D figures of spatial closed-chain runs: the mechanism, snapshots, tracking errors, internal wrenches, animation.

The spatial counterpart of :mod:`closedchain.figures` and of :func:`closedchain.report_figures.save_animation`. The
functions take plain arrays (times, configuration rows, multiplier rows) rather than a run record, so they do not
depend on how a spatial run is stored:

* ``t`` (n,) [s], strictly increasing;
* ``x_rows`` (n, nx): configurations x = [q; p_WO; quaternion (w, x, y, z) of R_WO] (docs/spatial.md) [rad or m,
  m, -]; rows that are not finite (a run that diverged) end what can be drawn;
* ``lam_rows`` (n, nc) or (n - 1, nc): the weld wrenches lam_a = [n_a; f_a] on the object [N m, N], six per arm;
  n - 1 rows when forces are recorded only where a torque is applied, as the planar runs record them.

Drawing (:func:`draw_spatial`): each arm is a polyline through its base p_WB, its link frame origins p_WL (the
joint origins; for a prismatic joint, after its slide) and its grasp point p_WG, in the arm's colour
(:func:`closedchain.figures.arm_color`); joints are white dots, bases grey triangles, grasp points black diamonds;
the object is a box of sides (a, b, c) along its axes, centred at p_WO (translucent faces and dark edges); each grasp
frame R_WG is a small triad (x red, y green, z navy). The internal wrench of arm a is the part of lam in the span of
the internal wrench basis C (:func:`closedchain.spatial.chain.internal_wrench_basis`, an orthonormal basis of the
grasp map's null space), lam_int = C C^T lam; its force part f_int,a (3,) [N] is drawn as a purple arrow from
p_WG of length ``wrench_scale`` |f_int,a| [m]. A wrench with no internal part (lam = Gmap^+ w, only what moves the
object) draws arrows of zero length.

Units on the plots: positions in m, position errors in mm, orientation errors in mrad, internal wrench coordinates
in N and N m (the basis mixes them at 1 m, docs/spatial.md "Internal wrenches"). Figures are
:class:`matplotlib.figure.Figure` objects built without pyplot; nothing here calls ``show()``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from mpl_toolkits.mplot3d.art3d import Line3D, Poly3DCollection
from mpl_toolkits.mplot3d.axes3d import Axes3D

from ..figures import DESIRED_PATH_STYLE, arm_color
from ..movies import movie_writer, write_movie
from .chain import SpatialChain, internal_wrench_basis, pose_of
from .dynamics import frames_at

WRENCH_SCALE = 0.005
"""Default length of an internal-force arrow per newton [m/N]: 40 N draws 0.2 m."""
TRIAD_LENGTH = 0.06
"""Default length of each axis of a grasp-frame triad [m]."""
_TRIAD_COLORS = ("C3", "C2", "navy")
"""Colours of a triad's x, y and z axes (not C0 and C1, the arm colours)."""
_WRENCH_COLOR = "C4"
"""Colour of the internal-force arrows (purple: not an arm colour, not a triad colour)."""
_COORD_COLORS = ("k", "C3", "C2")
"""Colours of the x, y, z components in the error figure (not C0 and C1, the arm colours)."""
_HEAD_FRACTION = 0.25
"""Length of an arrow's head [fraction of the arrow]."""
_HEAD_ANGLE = np.deg2rad(25.0)
"""Half-angle between an arrow's head barbs and its shaft [rad]."""
_SNAPSHOT_ALPHA_MIN = 0.2
"""Opacity of the earliest snapshot; later ones fade in linearly up to 1 [-] (as in closedchain.figures)."""
_BOX_FACE_ALPHA = 0.25
"""Opacity of the object's faces at full snapshot opacity [-]."""
_LIMIT_MARGIN = 0.06
"""Free space around everything drawn, on each side of each axis [m]."""
_VIEW = (22.0, -58.0)
"""Camera (elevation, azimuth) [deg]."""
_PANEL_HEIGHT = 2.2
"""Height of one time-series panel [in]."""
_FIG_WIDTH = 9.0
"""Width of the time-series figures [in] (as in closedchain.figures)."""
_SNAPSHOT_SIZE = 7.5
"""Side of the snapshot figure [in]."""
_ANIMATION_SIZE = 6.0
"""Side of the animation frame [in]."""
_ANIMATION_DPI = 100
"""Resolution of the animation [dots per inch]: 600 x 600 pixels."""

# corners of the unit box in the object's axes, (+-1/2, +-1/2, +-1/2): the bottom face (z < 0) counter-clockwise
# seen from above, then the top face in the same order
_BOX_SIGNS = 0.5 * np.array([[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1],
                             [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]], dtype=float)
_BOX_FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7))
# the 12 edges as one polyline: a cube has no path through each edge once, so -1 (a NaN vertex) lifts the pen
_BOX_EDGE_PATH = (0, 1, 2, 3, 0, 4, 5, 6, 7, 4, -1, 1, 5, -1, 2, 6, -1, 3, 7)


class SpatialArtists(NamedTuple):
    """What :func:`draw_spatial` added to a 3-D axes, and the sizes it drew with (for :func:`update_spatial`)."""

    arms: list[Line3D]
    """(n_arms,) polyline of each arm: base, link frame origins, grasp point."""
    joints: list[Line3D]
    """(n_arms,) markers of each arm's joint origins."""
    grasps: Line3D
    """Markers of the grasp points p_WG."""
    bases: Line3D
    """Markers of the bases p_WB (they never move)."""
    box_faces: Poly3DCollection
    """The object's six faces."""
    box_edges: Line3D
    """The object's twelve edges, one polyline with NaN breaks."""
    triads: list[Line3D]
    """(3 n_arms,) axes x, y, z of each grasp frame, arm by arm."""
    wrenches: list[Line3D]
    """(n_arms,) internal-force arrow of each arm (shaft, then the two head barbs), or [] without a wrench."""
    object_size: tuple[float, float, float]
    """(a, b, c) sides of the box along the object's x, y, z axes [m]."""
    wrench_scale: float
    """Arrow length per newton [m/N]."""
    triad_length: float
    """Length of each triad axis [m]."""

    def moving(self) -> list:
        """Every artist that changes with the configuration (all but the bases), in drawing order."""
        return [self.box_faces, self.box_edges, *self.arms, *self.joints, self.grasps, *self.triads,
                *self.wrenches]

    def all(self) -> list:
        """Every artist added."""
        return [self.bases, *self.moving()]


# --- checks -------------------------------------------------------------------------------------------------------


def _size3(object_size) -> tuple[float, float, float]:
    size = np.asarray(object_size, dtype=float)
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0.0):
        raise ValueError(f"object_size must be 3 positive sides (a, b, c) [m], got {object_size!r}")
    return float(size[0]), float(size[1]), float(size[2])


def _positive(name: str, value: float) -> float:
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return float(value)


def _vector(name: str, value, n: int, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},) ({what}), got {v.shape}")
    return v


def _times(t, min_rows: int) -> np.ndarray:
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < min_rows:
        raise ValueError(f"t must be a 1-D array of at least {min_rows} times [s], got shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ValueError("t must be finite and strictly increasing [s]")
    return t


def _rows(name: str, rows, n: int, width: int, what: str) -> np.ndarray:
    a = np.asarray(rows, dtype=float)
    if a.ndim != 2 or a.shape != (n, width):
        raise ValueError(f"{name} must have shape ({n}, {width}) ({what}), got {a.shape}")
    return a


def _history(chain: SpatialChain, t, x_rows) -> tuple[np.ndarray, np.ndarray, int]:
    """(t, x_rows, last): the checked arrays and the last row before the first one that is not finite."""
    t = _times(t, 1)
    x_rows = _rows("x_rows", x_rows, t.shape[0], chain.nx, "one configuration [q, p, quat] per time")
    bad = np.flatnonzero(~np.all(np.isfinite(x_rows), axis=1))
    last = t.shape[0] - 1 if not bad.size else int(bad[0]) - 1
    if last < 0:
        raise ValueError("x_rows: the first configuration is not finite, so there is nothing to draw")
    return t, x_rows, last


def _path(name: str, path) -> np.ndarray:
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 1:
        raise ValueError(f"{name} must have shape (k, 3), positions [m], got {p.shape}")
    return p


def _nearest_rows(t: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Index of the time in t (sorted) nearest to each of ``times`` (the earlier one on a tie)."""
    right = np.clip(np.searchsorted(t, times), 1, max(t.shape[0] - 1, 1))
    if t.shape[0] == 1:
        return np.zeros(times.shape, dtype=int)
    left = right - 1
    return np.where(times - t[left] <= t[right] - times, left, right)


# --- geometry -----------------------------------------------------------------------------------------------------


def box_corners(p: np.ndarray, R: np.ndarray, object_size: Sequence[float]) -> np.ndarray:
    """(8, 3) corners p + R (+-a/2, +-b/2, +-c/2) of a box at pose (p (3,) [m], R (3, 3)) [m]."""
    return p + (_BOX_SIGNS * np.asarray(object_size, dtype=float)) @ R.T


def internal_part(chain: SpatialChain, x, lam) -> np.ndarray:
    """lam_int (nc,) = C C^T lam: the part of the weld wrenches lam (nc,) [N m, N] that is internal at x."""
    C = internal_wrench_basis(chain, x)
    return C @ (C.T @ np.asarray(lam, dtype=float))


def _arrow(start: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(5, 3) vertices of an arrow: start, tip, one head barb, the tip again, the other barb [m]."""
    tip = start + vector
    length = float(np.linalg.norm(vector))
    if length == 0.0:
        return np.vstack([start, tip, tip, tip, tip])
    u = vector / length
    # the barbs lie in the plane of the shaft and the world axis least aligned with it
    side = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
    side /= np.linalg.norm(side)
    back = _HEAD_FRACTION * length * np.cos(_HEAD_ANGLE) * u
    out = _HEAD_FRACTION * length * np.sin(_HEAD_ANGLE) * side
    return np.vstack([start, tip, tip - back + out, tip, tip - back - out])


def _arm_vertices(chain: SpatialChain, frames, a: int) -> np.ndarray:
    """(n_links + 2, 3) vertices of arm a's polyline: base, link frame origins, grasp point [m]."""
    arms = chain.arms
    q0, nl = int(arms.arm_q0[a]), int(arms.arm_nl[a])
    return np.vstack([arms.arm_base_p[a], frames.p_WL[q0 : q0 + nl], frames.p_WG[a]])


def _set_line(line: Line3D, P: np.ndarray) -> None:
    line.set_data_3d(P[:, 0], P[:, 1], P[:, 2])


def _check_wrench(chain: SpatialChain, wrench) -> np.ndarray:
    return _vector("wrench", wrench, chain.nc, "lam: 6 weld wrench components [n; f] per arm [N m, N]")


def update_spatial(artists: SpatialArtists, chain: SpatialChain, x, *, wrench=None) -> None:
    """Move the artists of :func:`draw_spatial` to configuration x (nx,) and internal wrenches of lam (nc,).

    A ``wrench`` of None hides the arrows (they keep their last vertices); the arrows exist only if
    :func:`draw_spatial` was given a wrench.
    """
    x = _vector("x", x, chain.nx, "[q, p, quat]")
    nq = chain.nq
    frames = frames_at(chain.arms, x[:nq])
    for a, line in enumerate(artists.arms):
        _set_line(line, _arm_vertices(chain, frames, a))
    for a, line in enumerate(artists.joints):
        q0, nl = int(chain.arms.arm_q0[a]), int(chain.arms.arm_nl[a])
        _set_line(line, frames.p_WL[q0 : q0 + nl])
    _set_line(artists.grasps, frames.p_WG)
    p, R = pose_of(chain, x)
    corners = box_corners(p, R, artists.object_size)
    artists.box_faces.set_verts([corners[list(face)] for face in _BOX_FACES])
    path = np.array([corners[i] if i >= 0 else np.full(3, np.nan) for i in _BOX_EDGE_PATH])
    _set_line(artists.box_edges, path)
    for a in range(chain.n_arms):
        for i in range(3):
            axis = frames.R_WG[a][:, i] * artists.triad_length
            _set_line(artists.triads[3 * a + i], np.vstack([frames.p_WG[a], frames.p_WG[a] + axis]))
    if artists.wrenches:
        visible = wrench is not None
        if visible:
            lam_int = internal_part(chain, x, _check_wrench(chain, wrench))
            for a, line in enumerate(artists.wrenches):
                force = lam_int[6 * a + 3 : 6 * a + 6]
                _set_line(line, _arrow(frames.p_WG[a], artists.wrench_scale * force))
        for line in artists.wrenches:
            line.set_visible(visible)


def draw_spatial(ax: Axes3D, chain: SpatialChain, x, *, object_size: Sequence[float], wrench=None,
                 wrench_scale: float = WRENCH_SCALE, triad_length: float = TRIAD_LENGTH,
                 alpha: float = 1.0) -> SpatialArtists:
    """Draw the arms, the object, the grasp frames and (optionally) the internal forces at configuration x.

    Args:
        ax: a 3-D axes (``projection="3d"``); its data limits grow to take in what is drawn, as ``ax.plot``'s
            do (set the limits afterwards for a fixed view).
        chain: the chain.
        x: (nx,) configuration [q; p_WO; quaternion (w, x, y, z)] [rad or m, m, -].
        object_size: (a, b, c) sides of the object's box along its x, y, z axes [m].
        wrench: optional (nc,) weld wrenches lam on the object [N m, N]; its internal part's forces are drawn as
            arrows at the grasp points.
        wrench_scale: arrow length per newton [m/N].
        triad_length: length of each grasp-frame axis [m].
        alpha: opacity of everything drawn [-] (older snapshots are paler).

    Returns:
        The artists added (:class:`SpatialArtists`); :func:`update_spatial` moves them to another state.

    Raises:
        ValueError: for an x or a wrench of the wrong shape, or sizes that are not positive; the message names the
            argument.
    """
    size = _size3(object_size)
    _vector("x", x, chain.nx, "[q, p, quat]")
    if wrench is not None:
        _check_wrench(chain, wrench)
    wrench_scale = _positive("wrench_scale", wrench_scale)
    triad_length = _positive("triad_length", triad_length)
    ink = (0.1, 0.1, 0.1, alpha)
    n = chain.n_arms
    empty = ([], [], [])
    had_data = ax.has_data()
    faces = Poly3DCollection([np.zeros((4, 3))] * 6, facecolor=(0.75, 0.75, 0.78, _BOX_FACE_ALPHA * alpha),
                             edgecolor="none")
    ax.add_collection3d(faces, autolim=False)
    edges = ax.plot(*empty, color=(0.2, 0.2, 0.2, alpha), lw=1.2)[0]
    arms = [ax.plot(*empty, color=arm_color(a), lw=4.0, alpha=alpha, solid_capstyle="round",
                    solid_joinstyle="round")[0] for a in range(n)]
    joints = [ax.plot(*empty, "o", ms=5.0, mfc="white", mec=ink, mew=1.1, alpha=alpha)[0] for a in range(n)]
    grasps = ax.plot(*empty, "D", ms=4.5, color="k", alpha=alpha, ls="none")[0]
    base = chain.arms.arm_base_p
    bases = ax.plot(base[:, 0], base[:, 1], base[:, 2], "^", ms=11, mfc="0.35", mec="k", alpha=alpha,
                    ls="none")[0]
    triads = [ax.plot(*empty, color=_TRIAD_COLORS[i], lw=1.6, alpha=alpha)[0] for a in range(n) for i in range(3)]
    wrenches = []
    if wrench is not None:
        wrenches = [ax.plot(*empty, color=_WRENCH_COLOR, lw=1.8, alpha=alpha, solid_joinstyle="miter")[0]
                    for a in range(n)]
    artists = SpatialArtists(arms, joints, grasps, bases, faces, edges, triads, wrenches, size, wrench_scale,
                             triad_length)
    update_spatial(artists, chain, x, wrench=wrench)
    # the artists were made empty and filled by update_spatial, which matplotlib's autoscaling does not see
    drawn = np.vstack([np.column_stack(line.get_data_3d()) for line in artists.all() if isinstance(line, Line3D)])
    ax.auto_scale_xyz(drawn[:, 0], drawn[:, 1], drawn[:, 2], had_data)
    return artists


def _scene_points(chain: SpatialChain, x_rows: np.ndarray, size, lam_rows=None, wrench_scale=WRENCH_SCALE,
                  extra: Sequence[np.ndarray] = ()) -> np.ndarray:
    """(k, 3) every point drawn over the rows: bases, link origins, grasp points, box corners, arrow tips [m]."""
    nq = chain.nq
    pts = [chain.arms.arm_base_p, *extra]
    for j, x in enumerate(x_rows):
        frames = frames_at(chain.arms, x[:nq])
        p, R = pose_of(chain, x)
        pts += [frames.p_WL, frames.p_WG, box_corners(p, R, size)]
        if lam_rows is not None and j < lam_rows.shape[0]:
            lam_int = internal_part(chain, x, lam_rows[j])
            forces = lam_int.reshape(chain.n_arms, 6)[:, 3:]
            pts.append(frames.p_WG + wrench_scale * forces)
    return np.vstack(pts)


def _fix_view(ax: Axes3D, points: np.ndarray) -> None:
    """Limits enclosing the points with a margin, and a box aspect equal to the ranges (1 m is 1 m on every axis)."""
    lo = np.nanmin(points, axis=0) - _LIMIT_MARGIN
    hi = np.nanmax(points, axis=0) + _LIMIT_MARGIN
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(tuple(hi - lo))
    ax.view_init(*_VIEW)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _legend_handles(n_arms: int, *, desired: bool, wrench: bool) -> list[Line2D]:
    handles = [Line2D([], [], color=arm_color(a), lw=4.0, label=f"arm {a + 1}") for a in range(n_arms)]
    handles += [Line2D([], [], color="k", marker="D", ms=4.5, ls="none", label="grasp point"),
                Line2D([], [], color="k", lw=1.0, label="object centre path")]
    if desired:
        handles.append(Line2D([], [], label="desired path", **DESIRED_PATH_STYLE))
    handles += [Line2D([], [], color=c, lw=1.6, label=f"grasp frame {axis}")
                for c, axis in zip(_TRIAD_COLORS, "xyz", strict=True)]
    if wrench:
        handles.append(Line2D([], [], color=_WRENCH_COLOR, lw=1.8, label="internal force"))
    return handles


# --- figures ------------------------------------------------------------------------------------------------------


def plot_spatial_snapshots(chain: SpatialChain, t, x_rows, *, object_size: Sequence[float],
                           times: Sequence[float] | None = None, n: int = 5, desired_path=None,
                           title: str | None = None) -> Figure:
    """The mechanism at a few instants in 3-D, earlier ones paler, over the object centre's path.

    The instants are ``times`` (each at the nearest row) or, by default, the rows round(k last / n), k = 0 ... n-1,
    the planar :func:`closedchain.figures.plot_snapshots` rule (it leaves out the end, which a periodic motion
    would show on top of the start). Each snapshot is numbered at its object's centre.

    Args:
        chain: the chain.
        t: (n_rows,) times [s].
        x_rows: (n_rows, nx) configurations.
        object_size: (a, b, c) sides of the object's box [m].
        times: explicit snapshot times [s], within t's span.
        n: number of snapshots when ``times`` is not given.
        desired_path: optional (k, 3) desired object centre positions [m], drawn as a pale band.
        title: optional prefix of the figure title.

    Returns:
        A figure with one 3-D axes, equal scale on x, y and z [m].

    Raises:
        ValueError: for arrays of the wrong shape, times outside the recorded span, or n < 1; the message names
            the argument.
    """
    size = _size3(object_size)
    t, x_rows, last = _history(chain, t, x_rows)
    if times is not None:
        times = np.atleast_1d(np.asarray(times, dtype=float))
        if times.ndim != 1 or times.size < 1 or not np.all((t[0] <= times) & (times <= t[last])):
            raise ValueError(f"times must lie in the recorded span {t[0]:g} ... {t[last]:g} s, got {times.tolist()}")
        rows = _nearest_rows(t[: last + 1], times)
    else:
        if n < 1:
            raise ValueError(f"n must be at least 1 snapshot, got {n}")
        rows = np.array([int(round(k * last / n)) for k in range(n)])
    path = x_rows[: last + 1, chain.nq : chain.nq + 3]
    extra = [path]
    if desired_path is not None:
        extra.append(_path("desired_path", desired_path))

    fig = Figure(figsize=(_SNAPSHOT_SIZE, _SNAPSHOT_SIZE), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    if desired_path is not None:
        d = extra[-1]
        ax.plot(d[:, 0], d[:, 1], d[:, 2], **DESIRED_PATH_STYLE)
    ax.plot(path[:, 0], path[:, 1], path[:, 2], color="k", lw=1.0)
    for k, j in enumerate(rows):
        fade = 1.0 if len(rows) == 1 else k / (len(rows) - 1)
        alpha = min(1.0, _SNAPSHOT_ALPHA_MIN + (1.0 - _SNAPSHOT_ALPHA_MIN) * fade)  # rounding may pass 1
        draw_spatial(ax, chain, x_rows[j], object_size=size, alpha=alpha)
        centre = x_rows[j, chain.nq : chain.nq + 3]
        ax.text(*centre, f" {k + 1}", fontsize=8, color=(0.1, 0.1, 0.1, alpha))
    _fix_view(ax, _scene_points(chain, x_rows[rows], size, extra=extra))
    fig.legend(handles=_legend_handles(chain.n_arms, desired=desired_path is not None, wrench=False), fontsize=8,
               loc="outside lower center", ncol=4, frameon=False)
    stamps = ", ".join(f"{k + 1}: {t[j]:.2f} s" for k, j in enumerate(rows))
    what = f"snapshots (earlier ones paler)\n{stamps}"
    fig.suptitle(f"{title}: {what}" if title else what, fontsize=12)
    return fig


def _finish_time_axes(axs: Sequence[Axes], t: np.ndarray) -> None:
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, frameon=False)
    axs[-1].set_xlabel("t [s]")


def _stats(values: np.ndarray, unit: str) -> str:
    """Max and RMS of the row norms of (n, 3) values, over the finite rows."""
    norms = np.linalg.norm(values[np.all(np.isfinite(values), axis=1)], axis=1)
    if not norms.size:
        return ""
    return f"max |e| = {norms.max():.3g} {unit},  RMS |e| = {np.sqrt(np.mean(norms**2)):.3g} {unit}"


def plot_spatial_errors(t, position_error, orientation_error, *, title: str | None = None) -> Figure:
    """The object's position and orientation tracking errors over time, one panel each.

    Args:
        t: (n,) times [s], n >= 2.
        position_error: (n, 3) position error of the object centre, world axes [m]; plotted in mm.
        orientation_error: (n, 3) orientation error as a rotation vector, world axes [rad]; plotted in mrad.
        title: optional prefix of the figure title.

    Returns:
        A figure with two axes sharing the time axis, components x, y, z in each; each notes max |e| and the RMS
        of |e| (the norm of the 3-vector) in its unit.

    Raises:
        ValueError: for arrays of the wrong shape, naming the argument.
    """
    t = _times(t, 2)
    n = t.shape[0]
    panels = [("position_error", "position of the object centre", "mm"),
              ("orientation_error", "orientation of the object (rotation vector)", "mrad")]
    data = [_rows(name, e, n, 3, f"one 3-vector per time [{'m' if unit == 'mm' else 'rad'}]")
            for (name, _, unit), e in zip(panels, (position_error, orientation_error), strict=True)]
    fig = Figure(figsize=(_FIG_WIDTH, 0.9 + 2 * _PANEL_HEIGHT), layout="constrained")
    axs = fig.subplots(2, 1, sharex=True)
    symbol = {"mm": "p", "mrad": r"\theta"}
    for ax, (_, heading, unit), e in zip(axs, panels, data, strict=True):
        scaled = 1e3 * e
        for i, axis in enumerate("xyz"):
            ax.plot(t, scaled[:, i], color=_COORD_COLORS[i], lw=1.1, label=f"${axis}$")
        ax.axhline(0.0, color="0.4", lw=0.7)
        ax.set_ylabel(f"$e_{{{symbol[unit]}}}$ [{unit}]")
        ax.set_title(heading, loc="left", fontsize=9, pad=2)
        ax.set_title(_stats(scaled, unit), loc="right", fontsize=8, pad=2)
    _finish_time_axes(axs, t)
    what = "object tracking error $e$ = desired $-$ actual"
    fig.suptitle(f"{title}: {what}" if title else what, fontsize=12)
    return fig


def plot_internal_wrenches(t, y, y_d, *, title: str | None = None) -> Figure:
    """Internal wrench coordinates y = C^T lam over time against their desired values, and their errors.

    Args:
        t: (n,) times [s], n >= 2.
        y: (n, m) internal wrench coordinates (m = 6 n_arms - 6) [N, N m].
        y_d: (m,) constant or (n, m) desired values [N, N m].
        title: optional prefix of the figure title.

    Returns:
        A figure with two axes sharing the time axis: y_k solid with y_d,k dashed in the same colour, then the
        errors y_d - y, each labelled with its max |.|.

    Raises:
        ValueError: for arrays of the wrong shape, naming the argument.
    """
    t = _times(t, 2)
    n = t.shape[0]
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[0] != n or y.shape[1] < 1:
        raise ValueError(f"y must have shape ({n}, m), one row of internal wrench coordinates per time, "
                         f"got {y.shape}")
    m = y.shape[1]
    y_d = np.asarray(y_d, dtype=float)
    if y_d.shape == (m,):
        y_d = np.broadcast_to(y_d, (n, m))
    elif y_d.shape != (n, m):
        raise ValueError(f"y_d must have shape ({m},) or ({n}, {m}), got {y_d.shape}")
    fig = Figure(figsize=(_FIG_WIDTH, 0.9 + 2 * _PANEL_HEIGHT), layout="constrained")
    ax_val, ax_err = fig.subplots(2, 1, sharex=True)
    for k in range(m):
        color = f"C{k % 10}"
        ax_val.plot(t, y[:, k], color=color, lw=1.0, label=f"$y_{{{k + 1}}}$")
        ax_val.plot(t, y_d[:, k], color=color, lw=1.0, ls="--")
        err = y_d[:, k] - y[:, k]
        finite = err[np.isfinite(err)]
        peak = f"{np.max(np.abs(finite)):.3g}" if finite.size else "nan"
        ax_err.plot(t, err, color=color, lw=1.0, label=f"$y_{{d,{k + 1}}} - y_{{{k + 1}}}$, max |.| = {peak}")
    ax_err.axhline(0.0, color="0.4", lw=0.7)
    ax_val.plot([], [], color="0.4", lw=1.0, ls="--", label="desired (dashed)")
    ax_val.set_ylabel("$y = C^T \\lambda$ [N, N m]")
    ax_err.set_ylabel("error [N, N m]")
    ax_val.set_title("internal wrench coordinates (the basis C mixes N and N m at 1 m)", loc="left", fontsize=9,
                     pad=2)
    ax_err.set_title("error, desired $-$ actual", loc="left", fontsize=9, pad=2)
    _finish_time_axes([ax_val, ax_err], t)
    what = "internal wrenches"
    fig.suptitle(f"{title}: {what}" if title else what, fontsize=12)
    return fig


# --- animation ----------------------------------------------------------------------------------------------------


def frame_rows(t, last: int, t_start: float, t_end: float | None, fps: float) -> np.ndarray:
    """Rows of t nearest to t_start, t_start + 1/fps, ... up to t_end (both ends included), as the planar
    :func:`closedchain.report_figures.save_animation` takes them; rows after ``last`` are not drawable.

    Args:
        t: (n,) times [s], strictly increasing.
        last: the last drawable row.
        t_start: first frame [s].
        t_end: last frame [s]; None for t[last].
        fps: frames per second [1/s].

    Returns:
        (floor((t_end - t_start) fps) + 1,) row indices.
    """
    fps = _positive("fps", fps)
    t = np.asarray(t, dtype=float)
    t_last = float(t[last])
    end = t_last if t_end is None else float(t_end)
    if not t[0] <= t_start <= end <= t_last + 1e-12:
        raise ValueError(f"need {t[0]:g} <= t_start <= t_end <= {t_last:g} s (the recorded span), "
                         f"got t_start = {t_start:g} s, t_end = {end:g} s")
    # 1e-9: a span that is a whole number of frame intervals keeps its last frame despite rounding
    count = int(np.floor((end - t_start) * fps + 1e-9)) + 1
    return _nearest_rows(t[: last + 1], t_start + np.arange(count) / fps)


def _animation_frames(chain: SpatialChain, t: np.ndarray, x_rows: np.ndarray, rows: np.ndarray, size, lam_rows,
                      desired_path, wrench_scale: float, title: str | None,
                      progress: Callable[[float], None] | None) -> tuple[tuple[int, int], Iterator[np.ndarray]]:
    """((width, height) [pixels], the frames): each (height, width, 4) RGBA, valid until the next is made.

    The fixed parts (axes, panes, ticks, bases, desired path, legend) are drawn once, with the layout solved once;
    each frame restores that picture and draws only the moving artists onto it (blitting), so a frame costs the
    moving artists alone.
    """

    def lam_at(j: int):
        return None if lam_rows is None or j >= lam_rows.shape[0] else lam_rows[j]

    fig = Figure(figsize=(_ANIMATION_SIZE, _ANIMATION_SIZE), dpi=_ANIMATION_DPI, layout="constrained")
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    extra = [] if desired_path is None else [desired_path]
    _fix_view(ax, _scene_points(chain, x_rows[rows], size, lam_rows, wrench_scale, extra))
    if desired_path is not None:
        ax.plot(desired_path[:, 0], desired_path[:, 1], desired_path[:, 2], **DESIRED_PATH_STYLE)
    # the arrows exist when there are forces at all; a frame without a row of them hides them
    first_lam = None if lam_rows is None else lam_rows[min(int(rows[0]), lam_rows.shape[0] - 1)]
    artists = draw_spatial(ax, chain, x_rows[rows[0]], object_size=size, wrench=first_lam, wrench_scale=wrench_scale)
    trail = ax.plot([], [], [], color="k", lw=1.0)[0]
    fig.legend(handles=_legend_handles(chain.n_arms, desired=desired_path is not None, wrench=lam_rows is not None),
               fontsize=8, loc="outside lower center", ncol=4, frameon=False)
    stamp = ax.set_title(" ", fontsize=11)  # a line of text, so that the layout leaves room for the time
    moving = [*artists.moving(), trail, stamp]
    for artist in moving:
        artist.set_animated(True)  # left out of the fixed picture
    canvas.draw()
    fig.set_layout_engine("none")  # the limits are fixed, so the first draw's layout holds for every frame
    background = canvas.copy_from_bbox(fig.bbox)
    renderer = canvas.get_renderer()

    def frames() -> Iterator[np.ndarray]:
        for k, j in enumerate(rows):
            j = int(j)
            update_spatial(artists, chain, x_rows[j], wrench=lam_at(j))
            centre = x_rows[: j + 1, chain.nq : chain.nq + 3]
            trail.set_data_3d(centre[:, 0], centre[:, 1], centre[:, 2])
            label = f"t = {t[j]:.2f} s"
            stamp.set_text(f"{title}: {label}" if title else label)
            canvas.restore_region(background)
            artists.box_faces.do_3d_projection()  # Axes3D.draw projects its collections; a blitted one needs it too
            for artist in moving:
                if artist.get_visible():
                    artist.draw(renderer)
            yield np.asarray(canvas.buffer_rgba())
            if progress is not None:
                progress((k + 1) / len(rows))

    return canvas.get_width_height(), frames()


def save_spatial_animation(chain: SpatialChain, t, x_rows, path: str | Path, *, object_size: Sequence[float],
                           fps: float = 25, t_start: float = 0.0, t_end: float | None = None, lam_rows=None,
                           desired_path=None, wrench_scale: float = WRENCH_SCALE, title: str | None = None,
                           progress: Callable[[float], None] | None = None) -> Path:
    """Write a GIF (or an MP4) of the arms and the object moving in 3-D, drawn as :func:`draw_spatial` draws them.

    Frames are the rows nearest to t_start + k / fps [s], k = 0, 1, ... up to t_end (:func:`frame_rows`), so the
    animation plays in real time. Each frame shows the time in its title, the object centre's path so far, the
    desired path (if given) and, with ``lam_rows``, the internal forces. The axis limits enclose every frame and
    keep 1 m the same length on x, y and z. The fixed parts are drawn once and each frame draws only what moves
    (blitting); a GIF is encoded by Pillow with the first frame's palette for all (:func:`closedchain.movies.write_gif`), an MP4 by
    ffmpeg with matplotlib's FFMpegWriter's arguments (H.264, yuv420p).

    Args:
        chain: the chain.
        t: (n,) times [s], strictly increasing.
        x_rows: (n, nx) configurations; drawing stops before the first row that is not finite.
        path: ``.gif`` (Pillow) or ``.mp4`` (ffmpeg, where matplotlib finds it); its folder must exist.
        object_size: (a, b, c) sides of the object's box [m].
        fps: frames per second of simulated time, and of playback [1/s].
        t_start: first frame [s].
        t_end: last frame [s]; default the last drawable time.
        lam_rows: optional (n, nc) or (n - 1, nc) weld wrenches [N m, N]; a frame past their last row has no
            arrows.
        desired_path: optional (k, 3) desired object centre positions [m].
        wrench_scale: arrow length per newton [m/N].
        title: optional prefix of the frame title.
        progress: called with the fraction of frames written.

    Returns:
        The path written: floor((t_end - t_start) fps) + 1 frames of 600 x 600 pixels.

    Raises:
        ValueError: for arrays of the wrong shape, times outside the recorded span, another suffix, or an MP4
            without ffmpeg; the message names the argument.
    """
    out = Path(path)
    writer = movie_writer(out)
    size = _size3(object_size)
    t, x_rows, last = _history(chain, t, x_rows)
    rows = frame_rows(t, last, t_start, t_end, fps)
    if lam_rows is not None:
        lam_rows = np.asarray(lam_rows, dtype=float)
        if lam_rows.ndim != 2 or lam_rows.shape[1] != chain.nc or lam_rows.shape[0] not in (t.shape[0],
                                                                                            t.shape[0] - 1):
            raise ValueError(f"lam_rows must have shape ({t.shape[0]}, {chain.nc}) or ({t.shape[0] - 1}, "
                             f"{chain.nc}), got {lam_rows.shape}")
        if lam_rows.shape[0] == 0:
            lam_rows = None  # a one-row history whose forces end before it: nothing to draw
    if desired_path is not None:
        desired_path = _path("desired_path", desired_path)
    wrench_scale = _positive("wrench_scale", wrench_scale)
    pixels, frames = _animation_frames(chain, t, x_rows, rows, size, lam_rows, desired_path, wrench_scale, title,
                                       progress)
    write_movie(out, writer, frames, fps, pixels)
    return out
