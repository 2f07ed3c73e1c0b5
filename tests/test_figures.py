"""Figures of a run: what each plot draws, checked against the run's own numbers and geometry."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from closedchain import compile_scenario, load_scenario, run_system
from closedchain.figures import arm_points, plot_contact_forces, plot_snapshots, plot_task_errors, save_figures
from closedchain.kinematics import arm_frames

SHORT = ["simulation.duration=0.1"]


@pytest.fixture(scope="module")
def paper_result():
    return run_system(compile_scenario(load_scenario("paper", SHORT)))


@pytest.fixture(scope="module")
def weld_result():
    return run_system(compile_scenario(load_scenario("weld-two-arm", SHORT)))


def test_task_errors_one_panel_per_coordinate_in_mm_and_mrad(paper_result):
    fig = plot_task_errors(paper_result)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == len(paper_result.task_names) == 5
    for i, ax in enumerate(fig.axes):
        # x, y in mm and psi, phi_1, phi_2 in mrad: both are a factor 1e3 on the SI error
        np.testing.assert_array_equal(ax.lines[0].get_ydata(), paper_result.e[:, i] * 1e3)
    assert "[mm]" in fig.axes[0].get_ylabel() and "[mrad]" in fig.axes[2].get_ylabel()


def test_contact_forces_panels_and_friction_margin(paper_result):
    fig = plot_contact_forces(paper_result)
    assert isinstance(fig, Figure)
    # F12, F12 error, N_i, T_i with the cone, friction margins
    assert len(fig.axes) == 5
    ax_f, ax_err, _, _, ax_margin = fig.axes
    np.testing.assert_array_equal(ax_f.lines[0].get_ydata(), paper_result.rec.f_int[:, 0])
    np.testing.assert_array_equal(ax_err.lines[0].get_ydata(), paper_result.f_d[0] - paper_result.rec.f_int[:, 0])
    assert "F_{12}" in ax_f.lines[0].get_label()
    N, T = paper_result.rec.contact[:, 0, 0], paper_result.rec.contact[:, 0, 1]
    np.testing.assert_array_equal(ax_margin.lines[0].get_ydata(), paper_result.model.mu * N - np.abs(T))


def test_contact_forces_weld_only_shows_internal_forces(weld_result):
    fig = plot_contact_forces(weld_result)
    # squeeze F12 and its error [N], moments M1, M2 and their error [N m]; no rolling-contact panels
    assert len(fig.axes) == 4
    assert "[N m]" in fig.axes[2].get_ylabel()


def test_snapshots_draw_n_discs_of_the_model_radius(paper_result):
    fig = plot_snapshots(paper_result, n=3)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 1
    ax = fig.axes[0]
    discs = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(discs) == 3
    assert all(d.get_radius() == paper_result.model.obj_radius for d in discs)
    assert ax.get_aspect() == 1.0


def _box_sides(patch: Polygon) -> np.ndarray:
    corners = patch.get_xy()[:4]
    return np.hypot(*np.diff(np.vstack([corners, corners[:1]]), axis=0).T)


def test_snapshots_box_object(weld_result):
    fig = plot_snapshots(weld_result, n=4, object_size=(0.3, 0.2))
    boxes = [p for p in fig.axes[0].patches if isinstance(p, Polygon)]
    assert len(boxes) == 4
    # a rotated rectangle keeps its sides; 1e-12 m is rounding in the corner rotation
    np.testing.assert_allclose(_box_sides(boxes[-1]), [0.3, 0.2, 0.3, 0.2], atol=1e-12)
    # default: a square whose sides pass through the outermost weld grasp point
    side = 2.0 * np.max(np.abs(weld_result.model.weld_r))
    default = [p for p in plot_snapshots(weld_result, n=1).axes[0].patches if isinstance(p, Polygon)]
    np.testing.assert_allclose(_box_sides(default[0]), [side] * 4, atol=1e-12)


def test_drawn_arm_matches_kinematics_and_contact(paper_result):
    """The drawing's joint positions agree with the compiled kinematics, and the drawn contact point
    lies on the drawn palm at the recorded arc length d_i (the rolling constraint g = 0)."""
    model = paper_result.model
    rng = np.random.default_rng(3)
    nq = model.nq
    for j in rng.integers(0, paper_result.rec.contact.shape[0], 4):
        z = paper_result.rec.z[j]
        for a in range(model.n_arms):
            theta, P = arm_points(model, z, a)
            nl = int(model.arm_nl[a])
            theta_k, omega_k, P_k = np.empty(nl), np.empty(nl), np.empty((nl + 1, 2))
            arm_frames(model, z, np.zeros(model.nz), a, theta_k, omega_k, P_k)
            np.testing.assert_allclose(P, P_k, atol=1e-14)  # same sums, possibly in another order
            phi = theta[-1]
            u = np.array([np.cos(phi), np.sin(phi)])
            n_i = model.palm_sigma[a] * np.array([-np.sin(phi), np.cos(phi)])
            C = z[nq : nq + 2] - model.obj_radius * n_i
            W = P[-2]
            # |g| stays below ~1e-9 m in these runs (docs/model.md §8 bound); 1e-8 leaves room
            r = C - W
            assert abs(u[0] * r[1] - u[1] * r[0]) < 1e-8
            assert abs(r @ u - paper_result.rec.contact[j, a, 2]) < 1e-8


def test_save_figures_writes_pngs(paper_result, tmp_path):
    out = tmp_path / "figs"
    paths = save_figures(paper_result, out, title="paper")
    assert [p.name for p in paths] == ["errors.png", "forces.png", "snapshots.png"]
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
