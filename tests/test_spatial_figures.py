"""3-D figures of spatial runs (closedchain.spatial.figures): what each artist shows, read back from matplotlib.

The chain is two cc6 arms facing each other across 0.8 m and welded to a box (as in tests/test_spatial_chain.py);
histories are a few projected states interpolated joint by joint and projected again, so they are consistent
without running the dynamics.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import replace

import numpy as np
import pytest
from matplotlib import rc_context
from matplotlib.animation import writers
from matplotlib.figure import Figure
from PIL import Image

from closedchain.spatial import build_arms, frames_at, load_urdf, robots
from closedchain.spatial import chain as ch
from closedchain.spatial.figures import (
    draw_spatial,
    frame_rows,
    plot_internal_wrenches,
    plot_spatial_errors,
    plot_spatial_snapshots,
    save_spatial_animation,
    update_spatial,
)

_QA = np.array([-0.35, 0.6, 1.2, -0.3, 0.2, 0.1])
_QB = np.array([-0.35, 0.55, 1.25, 0.2, -0.3, 0.4])
"""Joint angles at which the welds are defined [rad] (those of tests/test_spatial_chain.py)."""
SIZE = (0.52, 0.09, 0.07)
"""Sides of the drawn box [m]: no two equal, so a swapped axis shows."""
TIGHT = 1e-12
"""Drawn vertices against the kinematics: the same float64 numbers, moved by at most a few additions [m]."""


def _rotation(axis_angle) -> np.ndarray:
    """Rodrigues' formula, written here so that the box test does not lean on the package's quaternion code."""
    v = np.asarray(axis_angle, dtype=float)
    angle = np.linalg.norm(v)
    k = v / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


@pytest.fixture(scope="module")
def cc6_chain():
    left = replace(load_urdf(robots.path("cc6"), "base_link", "tool0"), name="left", base_position=[-0.4, 0.0, 0.0])
    right = replace(load_urdf(robots.path("cc6"), "base_link", "tool0"), name="right", base_position=[0.4, 0.1, 0.05],
                    base_rotation=_rotation([0.0, 0.0, math.pi]))
    arms = build_arms([left, right])
    f = frames_at(arms, np.r_[_QA, _QB])
    p_WO = 0.5 * (f.p_WG[0] + f.p_WG[1]) + np.array([0.01, -0.02, 0.03])
    R_WO = _rotation([0.0, 0.0, 0.3]) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(2)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.5, inertia=np.diag([0.012, 0.031, 0.036])), grasps)
    return chain, np.r_[_QA, _QB, p_WO, ch.quaternion_of(R_WO)]


@pytest.fixture(scope="module")
def history(cc6_chain):
    """(t (n,), x_rows (n, nx)): 1.0 s at 100 Hz, joints moving smoothly, every row projected onto the chain."""
    chain, x0 = cc6_chain
    t = np.linspace(0.0, 1.0, 101)
    rng = np.random.default_rng(5)
    swing = rng.uniform(-0.12, 0.12, chain.nq)
    rows = []
    x = x0
    for tk in t:
        guess = x.copy()
        guess[: chain.nq] = x0[: chain.nq] + swing * math.sin(math.pi * tk)
        x, _ = ch.projected(chain, guess, np.zeros(chain.nv))
        rows.append(x)
    return t, np.array(rows)


def _axes3d():
    fig = Figure()
    return fig, fig.add_subplot(projection="3d")


def _vertices(line) -> np.ndarray:
    return np.column_stack(line.get_data_3d())


# --- the drawing --------------------------------------------------------------------------------------------------


def test_arm_polylines_pass_through_the_forward_kinematics(cc6_chain):
    chain, x0 = cc6_chain
    rng = np.random.default_rng(11)
    x = x0.copy()
    x[: chain.nq] = rng.uniform(-2.5, 2.5, chain.nq)  # any q: the drawing need not close the chain
    _, ax = _axes3d()
    artists = draw_spatial(ax, chain, x, object_size=SIZE)
    frames = frames_at(chain.arms, x[: chain.nq])
    arms = chain.arms
    for a in range(chain.n_arms):
        q0, nl = arms.arm_q0[a], arms.arm_nl[a]
        expected = np.vstack([arms.arm_base_p[a], frames.p_WL[q0 : q0 + nl], frames.p_WG[a]])
        np.testing.assert_allclose(_vertices(artists.arms[a]), expected, rtol=0, atol=TIGHT)
        np.testing.assert_allclose(_vertices(artists.joints[a]), frames.p_WL[q0 : q0 + nl], rtol=0, atol=TIGHT)
        for i in range(3):
            # triad axis i of the grasp frame: from p_WG along column i of R_WG
            P = _vertices(artists.triads[3 * a + i])
            np.testing.assert_allclose(P[0], frames.p_WG[a], rtol=0, atol=TIGHT)
            np.testing.assert_allclose((P[1] - P[0]) / artists.triad_length, frames.R_WG[a][:, i], rtol=0,
                                       atol=TIGHT)
    np.testing.assert_allclose(_vertices(artists.grasps), frames.p_WG, rtol=0, atol=TIGHT)
    np.testing.assert_array_equal(_vertices(artists.bases), arms.arm_base_p)
    # the axes' automatic limits take in what was drawn
    for a in range(chain.n_arms):
        for k, lim in enumerate((ax.get_xlim(), ax.get_ylim(), ax.get_zlim())):
            P = _vertices(artists.arms[a])[:, k]
            assert lim[0] <= P.min() and P.max() <= lim[1]


def test_object_box_corners_are_its_pose_times_the_half_sides(cc6_chain):
    chain, x0 = cc6_chain
    rng = np.random.default_rng(3)
    R = _rotation(rng.normal(size=3))
    p = rng.uniform(-0.5, 0.5, 3)
    x = np.r_[x0[: chain.nq], p, ch.quaternion_of(R)]
    _, ax = _axes3d()
    artists = draw_spatial(ax, chain, x, object_size=SIZE)
    a, b, c = SIZE
    expected = np.array([p + R @ np.array([sx * a, sy * b, sz * c]) / 2.0
                         for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    edges = _vertices(artists.box_edges)
    drawn = edges[np.all(np.isfinite(edges), axis=1)]
    # every drawn vertex is a corner, and every corner is drawn
    distance = np.linalg.norm(drawn[:, None, :] - expected[None, :, :], axis=2)
    assert np.all(distance.min(axis=1) < TIGHT) and np.all(distance.min(axis=0) < TIGHT)
    # the polyline draws the 12 edges: each segment between consecutive finite vertices has a side's length
    segments = [(edges[i], edges[i + 1]) for i in range(len(edges) - 1)
                if np.all(np.isfinite(edges[i])) and np.all(np.isfinite(edges[i + 1]))]
    lengths = sorted(float(np.linalg.norm(u - v)) for u, v in segments)
    np.testing.assert_allclose(lengths, sorted([a] * 4 + [b] * 4 + [c] * 4), rtol=0, atol=TIGHT)


def test_internal_wrench_arrows_show_only_the_internal_part(cc6_chain, history):
    chain, _ = cc6_chain
    t, x_rows = history
    x = x_rows[37]
    rng = np.random.default_rng(17)
    G = ch.grasp_map(chain, x)
    C = ch.internal_wrench_basis(chain, x)
    w = rng.uniform(-20.0, 20.0, 6)  # a net wrench on the object [N m, N]
    moving = np.linalg.pinv(G) @ w  # the least-norm wrenches that make it: no internal part
    frames = frames_at(chain.arms, x[: chain.nq])
    _, ax = _axes3d()
    scale = 0.01
    artists = draw_spatial(ax, chain, x, object_size=SIZE, wrench=moving, wrench_scale=scale)
    assert len(artists.wrenches) == chain.n_arms
    for a, line in enumerate(artists.wrenches):
        P = _vertices(line)
        np.testing.assert_allclose(P[0], frames.p_WG[a], rtol=0, atol=TIGHT)
        # pinv and the projection round off at ~1e-15 of |lam| (~30 N), times 0.01 m/N
        assert np.linalg.norm(P[1] - P[0]) < 1e-12
    y = rng.uniform(-30.0, 30.0, C.shape[1])
    update_spatial(artists, chain, x, wrench=moving + C @ y)
    internal = (C @ y).reshape(chain.n_arms, 6)[:, 3:]  # C^T C = 1: the internal part of moving + C y is C y
    for a, line in enumerate(artists.wrenches):
        P = _vertices(line)
        assert np.linalg.norm(internal[a]) > 1.0
        np.testing.assert_allclose(P[1] - P[0], scale * internal[a], rtol=0, atol=TIGHT)
        # the two head barbs end behind the tip, closer to it than the shaft is long
        for barb in (P[2], P[4]):
            assert 0.0 < np.dot(P[1] - barb, P[1] - P[0]) and np.linalg.norm(P[1] - barb) < np.linalg.norm(P[1] - P[0])
    # an equal and opposite squeeze along the line between the grasps is internal, and drawn as such
    e = frames.p_WG[1] - frames.p_WG[0]
    squeeze = np.r_[0, 0, 0, 10.0 * e, 0, 0, 0, -10.0 * e]
    update_spatial(artists, chain, x, wrench=moving + squeeze)
    for a, sign in enumerate((1.0, -1.0)):
        P = _vertices(artists.wrenches[a])
        np.testing.assert_allclose(P[1] - P[0], sign * scale * 10.0 * e, rtol=0, atol=1e-12)


def test_update_moves_the_drawing_to_another_state(cc6_chain, history):
    chain, _ = cc6_chain
    t, x_rows = history
    _, ax = _axes3d()
    artists = draw_spatial(ax, chain, x_rows[0], object_size=SIZE)
    update_spatial(artists, chain, x_rows[80])
    frames = frames_at(chain.arms, x_rows[80, : chain.nq])
    np.testing.assert_allclose(_vertices(artists.grasps), frames.p_WG, rtol=0, atol=TIGHT)
    # the chain is closed: the grasp points are the object's grasp frames
    p, R = ch.pose_of(chain, x_rows[80])
    np.testing.assert_allclose(frames.p_WG, p + chain.grasp_p @ R.T, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("call", "words"), [
    (lambda c, x: dict(x=x[:-1]), ["x", "shape"]),
    (lambda c, x: dict(object_size=(0.1, 0.2)), ["object_size"]),
    (lambda c, x: dict(object_size=(0.1, -0.2, 0.3)), ["object_size"]),
    (lambda c, x: dict(wrench=np.zeros(c.nc - 1)), ["wrench", "shape"]),
    (lambda c, x: dict(wrench_scale=0.0), ["wrench_scale"]),
])
def test_draw_spatial_refuses_bad_inputs_and_names_them(cc6_chain, call, words):
    chain, x0 = cc6_chain
    args = dict(x=x0, object_size=SIZE)
    args.update(call(chain, x0))
    _, ax = _axes3d()
    with pytest.raises(ValueError) as err:
        draw_spatial(ax, chain, args.pop("x"), **args)
    for word in words:
        assert word in str(err.value)


# --- figures ------------------------------------------------------------------------------------------------------


def test_snapshots_draw_the_mechanism_at_the_rows_nearest_the_times(cc6_chain, history):
    chain, _ = cc6_chain
    t, x_rows = history
    desired = x_rows[:, chain.nq : chain.nq + 3] + np.array([0.0, 0.0, 0.01])
    fig = plot_spatial_snapshots(chain, t, x_rows, times=[0.0, 0.333, 0.9], object_size=SIZE, desired_path=desired)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    # 0.333 s lies nearest the row at 0.33 s; each snapshot's grasp points are drawn at its row's kinematics
    grasps = [ln for ln in ax.lines if ln.get_marker() == "D"]
    assert len(grasps) == 3
    for line, row in zip(grasps, (0, 33, 90), strict=True):
        np.testing.assert_allclose(_vertices(line), frames_at(chain.arms, x_rows[row, : chain.nq]).p_WG, rtol=0,
                                   atol=TIGHT)
    alphas = [line.get_alpha() for line in grasps]
    assert alphas[0] < alphas[1] < alphas[2] == 1.0  # older snapshots paler
    # the object's path and the desired path are drawn whole
    paths = [_vertices(ln) for ln in ax.lines if len(ln.get_data_3d()[0]) == len(t)]
    assert any(np.array_equal(P, x_rows[:, chain.nq : chain.nq + 3]) for P in paths)
    assert any(np.array_equal(P, desired) for P in paths)
    # equal scale: the box aspect is the ratio of the limits' spans
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    np.testing.assert_allclose(ax.get_box_aspect() / np.max(ax.get_box_aspect()), spans / spans.max(), rtol=1e-12)
    # default: n rows at round(k last / n)
    fig = plot_spatial_snapshots(chain, t, x_rows, n=4, object_size=SIZE)
    grasps = [ln for ln in fig.axes[0].lines if ln.get_marker() == "D"]
    np.testing.assert_allclose(_vertices(grasps[3]), frames_at(chain.arms, x_rows[75, : chain.nq]).p_WG, rtol=0,
                               atol=TIGHT)


@pytest.mark.parametrize(("change", "words"), [
    (dict(times=[0.5, 1.2]), ["times", "span"]),
    (dict(times=[-0.1]), ["times", "span"]),
    (dict(n=0), ["n must"]),
    (dict(desired_path=np.zeros((5, 2))), ["desired_path", "(k, 3)"]),
    (dict(object_size=(1.0, 1.0)), ["object_size"]),
])
def test_snapshots_refuse_bad_inputs_and_name_them(cc6_chain, history, change, words):
    chain, _ = cc6_chain
    t, x_rows = history
    args = dict(object_size=SIZE)
    args.update(change)
    with pytest.raises(ValueError) as err:
        plot_spatial_snapshots(chain, t, x_rows, **args)
    for word in words:
        assert word in str(err.value)
    with pytest.raises(ValueError, match="x_rows"):
        plot_spatial_snapshots(chain, t, x_rows[:, :-1], object_size=SIZE)
    with pytest.raises(ValueError, match="t must"):
        plot_spatial_snapshots(chain, t[::-1], x_rows, object_size=SIZE)


def test_error_panels_are_in_mm_and_mrad():
    rng = np.random.default_rng(2)
    t = np.linspace(0.0, 0.5, 51)
    e_p, e_o = rng.normal(scale=1e-3, size=(51, 3)), rng.normal(scale=2e-3, size=(51, 3))
    fig = plot_spatial_errors(t, e_p, e_o, title="run")
    ax_p, ax_o = fig.axes
    for ax, e in ((ax_p, e_p), (ax_o, e_o)):
        assert len(ax.lines) == 4  # x, y, z and the zero line
        for i in range(3):
            np.testing.assert_array_equal(ax.lines[i].get_xdata(), t)
            np.testing.assert_array_equal(ax.lines[i].get_ydata(), 1e3 * e[:, i])
    assert "[mm]" in ax_p.get_ylabel() and "[mrad]" in ax_o.get_ylabel()
    peak = 1e3 * np.linalg.norm(e_p, axis=1).max()
    assert f"max |e| = {peak:.3g} mm" in ax_p.get_title(loc="right")
    assert ax_p.get_xlim() == (0.0, 0.5)
    for bad, word in (((t, e_p[:, :2], e_o), "position_error"), ((t, e_p, e_o[:-1]), "orientation_error"),
                      ((t[:1], e_p[:1], e_o[:1]), "t must")):
        with pytest.raises(ValueError, match=word):
            plot_spatial_errors(*bad)


def test_internal_wrench_panels_show_values_desired_and_errors():
    rng = np.random.default_rng(4)
    t = np.linspace(0.0, 0.4, 41)
    y = rng.normal(size=(41, 6)) + np.arange(6)
    y_d = np.arange(6.0)
    fig = plot_internal_wrenches(t, y, y_d)
    ax_v, ax_e = fig.axes
    for k in range(6):
        np.testing.assert_array_equal(ax_v.lines[2 * k].get_ydata(), y[:, k])
        np.testing.assert_array_equal(ax_v.lines[2 * k + 1].get_ydata(), np.full(41, y_d[k]))
        np.testing.assert_array_equal(ax_e.lines[k].get_ydata(), y_d[k] - y[:, k])
        assert f"max |.| = {np.max(np.abs(y_d[k] - y[:, k])):.3g}" in ax_e.lines[k].get_label()
    # a desired value that changes over time
    y_dt = y + 0.5
    fig = plot_internal_wrenches(t, y, y_dt)
    np.testing.assert_allclose(fig.axes[1].lines[2].get_ydata(), 0.5, rtol=0, atol=1e-15)
    for bad, word in (((t, y[:, 0], y_d), "y must"), ((t, y, y_d[:5]), "y_d"), ((t, y[:-1], y_d), "y must")):
        with pytest.raises(ValueError, match=word):
            plot_internal_wrenches(*bad)


# --- animation ----------------------------------------------------------------------------------------------------


def test_frame_rows_follow_the_planar_rule():
    t = np.linspace(0.0, 1.0, 101)
    # t = 0, 0.04, ..., 1.0 at 25 frames per second: 26 frames, each exactly on a row
    np.testing.assert_array_equal(frame_rows(t, 100, 0.0, None, 25), np.arange(0, 101, 4))
    # 0.1 ... 0.5 s at 12 fps: 0.1 + k/12 to the nearest 0.01 s
    rows = frame_rows(t, 100, 0.1, 0.5, 12)
    assert len(rows) == 5
    np.testing.assert_array_equal(rows, np.rint(100 * (0.1 + np.arange(5) / 12)).astype(int))
    # an uneven time grid: the nearest row, not the nearest index
    uneven = np.array([0.0, 0.01, 0.3, 0.52, 1.0])
    np.testing.assert_array_equal(frame_rows(uneven, 4, 0.0, 1.0, 4), [0, 2, 3, 3, 4])
    with pytest.raises(ValueError, match="t_end"):
        frame_rows(t, 60, 0.0, 0.8, 25)  # past the last drawable row
    with pytest.raises(ValueError, match="fps"):
        frame_rows(t, 100, 0.0, None, 0.0)


def test_animation_is_a_gif_of_the_stated_frames_and_size(cc6_chain, history, tmp_path):
    chain, _ = cc6_chain
    t, x_rows = history
    rng = np.random.default_rng(9)
    lam_rows = rng.uniform(-20.0, 20.0, (len(t) - 1, chain.nc))
    seen = []
    path = save_spatial_animation(chain, t, x_rows, tmp_path / "a.gif", fps=20, t_start=0.1, t_end=0.3,
                                  object_size=SIZE, lam_rows=lam_rows, title="test", progress=seen.append)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 5  # t = 0.1, 0.15, 0.2, 0.25, 0.3 s
        assert im.size == (600, 600)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("RGB"), dtype=float))
    assert seen == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0])
    # the mechanism moves between frames, and the frames are not blank
    assert np.abs(frames[0] - frames[-1]).max() > 0.0
    assert all(f.std() > 1.0 for f in frames)
    # the default span: the whole history, 0 ... 1 s at 5 frames per second, the last row with no forces
    path = save_spatial_animation(chain, t, x_rows, tmp_path / "b.gif", fps=5, object_size=SIZE, lam_rows=lam_rows)
    with Image.open(path) as im:
        assert im.n_frames == 6


def test_animation_stops_before_a_row_that_is_not_finite(cc6_chain, history, tmp_path):
    chain, _ = cc6_chain
    t, x_rows = history
    broken = x_rows.copy()
    broken[51:] = np.nan
    with pytest.raises(ValueError, match="t_end"):
        save_spatial_animation(chain, t, broken, tmp_path / "a.gif", t_end=0.6, object_size=SIZE)
    path = save_spatial_animation(chain, t, broken, tmp_path / "b.gif", fps=10, object_size=SIZE)
    with Image.open(path) as im:
        assert im.n_frames == 6  # 0 ... 0.5 s


@pytest.mark.parametrize(("name", "change", "words"), [
    ("a.avi", {}, [".gif or an .mp4", "a.avi"]),
    ("a.gif", dict(t_start=-0.5), ["t_start"]),
    ("a.gif", dict(t_end=1.5), ["t_end"]),
    ("a.gif", dict(t_start=0.6, t_end=0.4), ["t_start", "t_end"]),
    ("a.gif", dict(fps=-1.0), ["fps"]),
    ("a.gif", dict(lam_rows=np.zeros((3, 12))), ["lam_rows", "shape"]),
    ("a.gif", dict(object_size=(0.1, 0.1, 0.0)), ["object_size"]),
    ("a.gif", dict(desired_path=np.zeros(3)), ["desired_path"]),
])
def test_animation_refuses_bad_inputs_and_names_them(cc6_chain, history, tmp_path, name, change, words):
    chain, _ = cc6_chain
    t, x_rows = history
    args = dict(object_size=SIZE, fps=5)
    args.update(change)
    with pytest.raises(ValueError) as err:
        save_spatial_animation(chain, t, x_rows, tmp_path / name, **args)
    for word in words:
        assert word in str(err.value)
    assert not (tmp_path / name).exists()


def test_an_mp4_without_ffmpeg_is_refused_naming_the_file(cc6_chain, history, tmp_path):
    chain, _ = cc6_chain
    t, x_rows = history
    with rc_context({"animation.ffmpeg_path": str(tmp_path / "no-such-ffmpeg")}):
        with pytest.raises(ValueError, match="a.mp4.*needs ffmpeg"):
            save_spatial_animation(chain, t, x_rows, tmp_path / "a.mp4", fps=5, object_size=SIZE)


_FAKE_FFMPEG = """\
import json, sys
data = sys.stdin.buffer.read()
with open(sys.argv[-1], "w") as f:
    json.dump({"args": sys.argv[1:], "bytes": len(data), "white": data[:4].hex()}, f)
"""


def test_an_mp4_pipes_every_frame_to_ffmpeg(cc6_chain, history, tmp_path):
    """ffmpeg is not installed here: a stand-in records what it is sent (the encoding itself is ffmpeg's)."""
    chain, _ = cc6_chain
    t, x_rows = history
    script = tmp_path / "ffmpeg"
    script.write_text(f"#!{sys.executable}\n" + _FAKE_FFMPEG)
    script.chmod(0o755)
    with rc_context({"animation.ffmpeg_path": str(script)}):
        path = save_spatial_animation(chain, t, x_rows, tmp_path / "a.mp4", fps=10, t_end=0.4, object_size=SIZE)
    sent = json.loads(path.read_text())
    args = sent["args"]
    # 0, 0.1, ..., 0.4 s: five frames of 600 x 600 RGBA pixels, the top left corner white (the figure's background)
    assert sent["bytes"] == 5 * 600 * 600 * 4 and sent["white"] == "ffffffff"
    assert args[args.index("-s") + 1] == "600x600" and args[args.index("-pix_fmt") + 1] == "rgba"
    assert float(args[args.index("-framerate") + 1]) == 10.0 and args[-1] == str(tmp_path / "a.mp4")
    # a failing ffmpeg is reported with its message
    script.write_text(f"#!{sys.executable}\nimport sys\nsys.stdin.buffer.read()\nsys.exit('codec not found')\n")
    with rc_context({"animation.ffmpeg_path": str(script)}):
        with pytest.raises(RuntimeError, match="ffmpeg failed.*codec not found"):
            save_spatial_animation(chain, t, x_rows, tmp_path / "b.mp4", fps=10, t_end=0.2, object_size=SIZE)


@pytest.mark.skipif(not writers.is_available("ffmpeg"), reason="ffmpeg is not installed")
def test_an_mp4_is_written_where_ffmpeg_is_installed(cc6_chain, history, tmp_path):
    chain, _ = cc6_chain
    t, x_rows = history
    path = save_spatial_animation(chain, t, x_rows, tmp_path / "a.mp4", fps=10, t_end=0.4, object_size=SIZE)
    assert path.read_bytes()[4:8] == b"ftyp"  # an ISO media file
