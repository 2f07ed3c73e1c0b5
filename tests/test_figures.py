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


def _numbers(ax):
    """The snapshot numbers (annotations whose text is a number; their leader lines have none)."""
    return [t for t in ax.texts if t.get_text().isdigit()]


@pytest.mark.parametrize("which", ["paper", "weld"])
@pytest.mark.parametrize("dpi", [100, 120])
def test_snapshot_numbers_never_overlap(request, which, dpi):
    """In 0.1 s the objects barely move, so the numbers at their centres would sit on one another."""
    result = request.getfixturevalue(f"{which}_result")
    fig = plot_snapshots(result, n=5)
    fig.set_dpi(dpi)  # the saved figure's resolution (save_figures uses 120 dpi)
    fig.draw_without_rendering()
    ax = fig.axes[0]
    numbers = _numbers(ax)
    assert [t.get_text() for t in numbers] == ["1", "2", "3", "4", "5"]
    circles = [t.get_bbox_patch().get_window_extent() for t in numbers]
    frame = ax.get_window_extent()
    for i, a in enumerate(circles):
        assert frame.x0 <= a.x0 and a.x1 <= frame.x1 and frame.y0 <= a.y0 and a.y1 <= frame.y1
        for b in circles[i + 1:]:
            assert not a.overlaps(b)
    # nor do the legend below and the axis label, or the title and the axes
    legend = fig.legends[0].get_window_extent()
    assert not legend.overlaps(ax.xaxis.label.get_window_extent())
    title = next(t for t in fig.texts if t.get_text() == fig.get_suptitle())
    assert not title.get_window_extent().overlaps(frame)


def test_snapshots_draw_the_desired_path_as_the_legend_shows_it(paper_result):
    fig = plot_snapshots(paper_result)
    ax = fig.axes[0]
    drawn = [ln for ln in ax.lines if np.array_equal(ln.get_xdata(), paper_result.p_d[:, 0])]
    legend = fig.legends[0]
    handle = next(h for h, t in zip(legend.legend_handles, legend.get_texts(), strict=True)
                  if t.get_text() == "desired path")
    assert len(drawn) == 1
    for prop in ("linestyle", "color", "linewidth", "alpha"):
        assert getattr(drawn[0], f"get_{prop}")() == getattr(handle, f"get_{prop}")(), prop
    # solid: a path that retraces itself (the paper's straight line, back and forth) fills in its own dashes
    assert drawn[0].get_linestyle() == "-"


def test_a_run_that_ended_at_its_first_step_says_so_without_a_matplotlib_warning(paper_result):
    import dataclasses
    import warnings

    r = paper_result
    one = dataclasses.replace(r, t=r.t[:1], rec=r.rec.truncated(0, 1), p=r.p[:1], p_d=r.p_d[:1], e=r.e[:1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "identical low and high xlims" would be one
        for plot in (plot_task_errors, plot_contact_forces):
            with pytest.raises(ValueError, match=r"ended at its first step \(t = 0 s\)"):
                plot(one)
        fig = plot_snapshots(one, n=2)  # the start pose can still be drawn
        fig.draw_without_rendering()


# ------------------------------------------------------------------------------------------------------------
# sweep figures


def _sweep_records():
    rng = np.random.default_rng(7)
    out = []
    for i in range(48):
        mass, scale = rng.uniform(0.2, 0.5), (0.3, 0.5, 0.7)[i % 3]
        out.append({"run": i, "object.mass": mass, "controller.est_scale": scale, "status": "ok",
                    "contact_held": bool(i % 5), "ended_in_nan": False, "max_position_error": 1e-3 * (mass + scale),
                    "max_abs_internal_force_error": mass, "min_friction_margin": scale})
    return out


def test_sweep_axes_carry_the_units_of_the_scenario_schema():
    from closedchain.sweep_figures import key_label, plot_against

    assert key_label("object.mass") == "object.mass [kg]"
    assert key_label("arms[1].links[0].mass") == "arms[1].links[0].mass [kg]"
    assert key_label("controller.kp") == "controller.kp [1/s^2]"
    assert key_label("controller.est_scale") == "controller.est_scale [-]"
    assert key_label("controller.nn.init_range") == "controller.nn.init_range [-]"  # not its range [-a, a]
    assert key_label("k") == "k"  # not a scenario field: no unit to give
    fig = plot_against(_sweep_records(), "object.mass")
    assert [ax.get_xlabel() for ax in fig.axes] == ["object.mass [kg]"] * 3


def test_sweep_points_are_coloured_by_the_other_varied_key(tmp_path):
    from closedchain.sweep_figures import plot_against, save_sweep_figures

    records = _sweep_records()
    fig = plot_against(records, "object.mass", color_by="controller.est_scale")
    *panels, bar = fig.axes
    assert bar.get_ylabel() == "controller.est_scale [-]"
    by_mass = {r["object.mass"]: r for r in records}
    for ax in panels:
        kept, lost = ax.collections
        for points, held in ((kept, True), (lost, False)):
            xs = points.get_offsets()[:, 0]
            assert len(xs) == sum(r["contact_held"] is held for r in records)
            # each point's colour value is its run's est_scale, on one scale for both markers
            np.testing.assert_array_equal(points.get_array(), [by_mass[x]["controller.est_scale"] for x in xs])
            assert points.norm.vmin == 0.3 and points.norm.vmax == 0.7
    paths = save_sweep_figures(records, ["object.mass", "controller.est_scale"], tmp_path)
    assert [p.name for p in paths] == ["histograms.png", "vs_object.mass.png", "vs_controller.est_scale.png"]


def test_the_figures_name_the_plant_and_what_friction_means_on_it(paper_result):
    fig = plot_contact_forces(paper_result)
    assert paper_result.plant == "rigid" and "(rigid plant)" in fig.get_suptitle()
    assert any("(checked, not enforced)" in ax.get_title(loc="left") for ax in fig.axes)
    for plot in (plot_task_errors, plot_snapshots):
        assert "(rigid plant)" in plot(paper_result).get_suptitle().split("\n")[0]
