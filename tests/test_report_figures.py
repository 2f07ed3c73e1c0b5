"""Reproduction figures: every curve is the run's own number in the stated unit, and the animation is a GIF."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure
from matplotlib.patches import Circle
from PIL import Image

from closedchain import compile_scenario, load_scenario, run_system
from closedchain.control.registry import build_controller
from closedchain.learning import run_trials
from closedchain.metrics import squeeze_forces
from closedchain.report_figures import (
    REPRODUCTION_FILES,
    plot_force_error,
    plot_friction_margins,
    plot_learning_curve,
    plot_object_path,
    plot_position_error,
    save_animation,
    save_reproduction_figures,
)

SHORT = ["simulation.duration=0.2"]
N_TRIALS = 3


@pytest.fixture(scope="module")
def trials():
    nn_sys = compile_scenario(load_scenario("paper-nn", SHORT))
    return run_trials(nn_sys, build_controller(nn_sys), N_TRIALS)


@pytest.fixture(scope="module")
def runs(trials):
    return {
        "CT, perfect model": run_system(compile_scenario(load_scenario("paper", SHORT))),
        "CT, half model": run_system(compile_scenario(load_scenario("paper-half-model", SHORT))),
        "CT + NN, trial 1": trials.results[0],
        f"CT + NN, trial {N_TRIALS}": trials.results[-1],
    }


def _run_lines(ax, runs):
    """The line of each run in ax, found by its legend label (which starts with the run's label)."""
    out = {}
    for label in runs:
        found = [ln for ln in ax.lines if ln.get_label().startswith(label)]
        assert len(found) == 1, f"expected one line for {label!r}, found {len(found)}"
        out[label] = found[0]
    return out


def _band_half_width(ax) -> float:
    """Half-width of the paper's band (the only axhspan patch labelled 'paper')."""
    bands = [p for p in ax.patches if p.get_label().startswith("paper")]
    assert len(bands) == 1
    y0, y1 = bands[0].get_y(), bands[0].get_y() + bands[0].get_height()
    assert y0 == pytest.approx(-y1)
    return y1


@pytest.mark.parametrize("axis", ["x", "y"])
def test_position_error_lines_are_the_errors_in_mm(runs, axis):
    fig = plot_position_error(runs, axis)
    assert isinstance(fig, Figure)
    assert len(fig.axes) in (1, 2)  # a zoom panel only when one run is far worse than the rest
    for ax in fig.axes:
        assert "[mm]" in ax.get_ylabel()
        # 0.5 % of the paper's 0.3 m amplitude = 1.5 mm
        assert _band_half_width(ax) == pytest.approx(1.5)
        for label, line in _run_lines(ax, runs).items():
            r = runs[label]
            i = r.task_names.index(axis)
            np.testing.assert_array_equal(line.get_xdata(), r.t)
            np.testing.assert_array_equal(line.get_ydata(), 1e3 * r.e[:, i])
            assert f"{np.max(np.abs(1e3 * r.e[:, i])):.3g} mm" in line.get_label()


def test_position_error_zoom_panel(runs):
    assert len(plot_position_error(runs, "x", zoom=False).axes) == 1
    fig = plot_position_error(runs, "x", zoom=2.0)
    assert len(fig.axes) == 2
    assert fig.axes[1].get_ylim() == pytest.approx((-2.0, 2.0))
    with pytest.raises(ValueError, match="axis"):
        plot_position_error(runs, "psi")


@pytest.mark.parametrize("robot", [1, 2])
def test_force_error_lines_are_desired_minus_squeeze(runs, robot):
    fig = plot_force_error(runs, robot)
    assert len(fig.axes) in (1, 2)
    for ax in fig.axes:
        assert "[N]" in ax.get_ylabel()
        # 1.2 % of the paper's 40 N = 0.48 N
        assert _band_half_width(ax) == pytest.approx(0.48)
        for label, line in _run_lines(ax, runs).items():
            r = runs[label]
            F = squeeze_forces(r)[:, robot - 1]
            np.testing.assert_array_equal(line.get_xdata(), r.t[: F.shape[0]])
            np.testing.assert_array_equal(line.get_ydata(), r.f_d[0] - F)
    with pytest.raises(ValueError, match="robot"):
        plot_force_error(runs, 3)


def test_robot1_force_is_the_controlled_internal_force(runs):
    # F12 of squeeze_forces is the model's own internal force f_int (two palms): robot 1's error is the
    # internal-force error of the single-run figures
    fig = plot_force_error(runs, 1, zoom=False)
    for label, line in _run_lines(fig.axes[0], runs).items():
        r = runs[label]
        np.testing.assert_allclose(line.get_ydata(), r.f_d[0] - r.rec.f_int[:, 0], rtol=0, atol=1e-9)


def test_robot2_force_error_holds_the_object_inertia(runs):
    # object balance m_o (a_O - g) = lam_1 + lam_2, so F12 - F21 = m_o (a_O - g) . e12 (the title's claim).
    # Central differences of the recorded velocities stand in for a_O, except across the torque jumps at
    # the control instants (rows j = k n_sub); 2e-3 N covers their O(h^2) error at 0.3 kg and h = 1 ms.
    r = runs["CT, perfect model"]
    m = r.model
    F = squeeze_forces(r)
    h = r.settings.h
    rows = np.array([j for j in range(1, F.shape[0] - 1) if j % r.settings.steps_per_ctrl != 0])
    v = r.rec.zd[:, m.nq : m.nq + 2]
    a = (v[rows + 1] - v[rows - 1]) / (2.0 * h)
    lam = r.rec.lam[rows]
    r1 = int(m.grasp_row0[1])
    total = lam[:, 0:2] + lam[:, r1 : r1 + 2]
    g = np.array([0.0, -9.81])  # the paper scenario's gravity
    np.testing.assert_allclose(total, m.obj_mass * (a - g), rtol=0, atol=2e-3)
    # so the gap F12 - F21 follows the object's acceleration, ten times the controlled F12's error
    gap = F[rows, 0] - F[rows, 1]
    assert np.max(np.abs(gap)) > 10.0 * np.max(np.abs(F[rows, 0] - r.f_d[0]))


def test_learning_curve_max_and_rms_per_trial(trials):
    curve = trials.learning_curve()
    fig = plot_learning_curve(curve)
    assert len(fig.axes) == 2
    ax_len, ax_ang = fig.axes
    assert "[mm]" in ax_len.get_ylabel() and "[mrad]" in ax_ang.get_ylabel()
    for ax, names in ((ax_len, ["x", "y"]), (ax_ang, ["psi", "phi_1", "phi_2"])):
        assert ax.get_yscale() == "log"
        for name in names:
            for kind, word in (("max", "max |e|"), ("rms", "RMS e")):
                lines = [ln for ln in ax.lines if ln.get_label().startswith(word) and
                         ln.get_label().endswith(f"{_symbol(name)}")]
                assert len(lines) == 1
                np.testing.assert_array_equal(lines[0].get_xdata(), np.arange(1, N_TRIALS + 1))
                # m -> mm and rad -> mrad are both a factor 1e3
                np.testing.assert_array_equal(lines[0].get_ydata(), 1e3 * curve[f"{kind}_{name}"])
                assert lines[0].get_marker() not in ("", "None", None)


def _symbol(name: str) -> str:
    return {"x": "$x$", "y": "$y$", "psi": r"$\psi$", "phi_1": r"$\varphi_{1}$", "phi_2": r"$\varphi_{2}$"}[name]


def test_friction_margins_one_panel_per_contact(runs):
    fig = plot_friction_margins(runs)
    assert len(fig.axes) == 2
    for a, ax in enumerate(fig.axes):
        for label, line in _run_lines(ax, runs).items():
            r = runs[label]
            N, T = r.rec.contact[:, a, 0], r.rec.contact[:, a, 1]
            np.testing.assert_array_equal(line.get_ydata(), r.model.mu * N - np.abs(T))
        assert any(np.all(np.asarray(ln.get_ydata()) == 0.0) for ln in ax.lines)  # the zero line
        shade = [p for p in ax.patches if "friction cone" in p.get_label()]
        assert len(shade) == 1
        assert shade[0].get_y() + shade[0].get_height() == pytest.approx(0.0)
        assert shade[0].get_y() <= ax.get_ylim()[0]


def test_object_path_and_deviation(runs):
    fig = plot_object_path(runs)
    ax_path, ax_dev = fig.axes[:2]
    for label, line in _run_lines(ax_path, runs).items():
        r = runs[label]
        np.testing.assert_array_equal(line.get_xdata(), r.p[:, 0])
        np.testing.assert_array_equal(line.get_ydata(), r.p[:, 1])
    desired = [ln for ln in ax_path.lines if ln.get_label() == "desired path"]
    # solid, as its legend entry: the straight-line path retraces itself and would fill in dashes
    assert len(desired) == 1 and desired[0].get_linestyle() == "-"
    np.testing.assert_array_equal(desired[0].get_ydata(), runs["CT, perfect model"].p_d[:, 1])
    for label, line in _run_lines(ax_dev, runs).items():
        r = runs[label]
        # deviation p - p_d = -e, in mm
        np.testing.assert_array_equal(line.get_xdata(), -1e3 * r.e[:, 0])
        np.testing.assert_array_equal(line.get_ydata(), -1e3 * r.e[:, 1])
    assert ax_path.get_aspect() == 1.0 and ax_dev.get_aspect() == 1.0
    circles = [p for p in ax_dev.patches if isinstance(p, Circle)]
    assert len(circles) == 1 and circles[0].get_radius() == pytest.approx(1.5)


def test_animation_is_a_gif_with_one_frame_per_interval(runs, tmp_path):
    r = runs["CT + NN, trial 1"]
    path = save_animation(r, tmp_path / "a.gif", t_end=0.1, fps=20)
    assert path.exists() and path.stat().st_size < 3_000_000
    with Image.open(path) as im:
        assert im.format == "GIF"
        # t = 0, 0.05, 0.1 s
        assert im.n_frames == 3
        assert im.size == (600, 600)
    with pytest.raises(ValueError, match="t_end"):
        save_animation(r, tmp_path / "b.gif", t_end=5.0)


@pytest.mark.slow
def test_save_reproduction_figures_writes_every_file(runs, trials, tmp_path):
    label = f"CT + NN, trial {N_TRIALS}"
    paths = save_reproduction_figures(runs, trials.learning_curve(), label, tmp_path / "repro")
    assert set(paths) == set(REPRODUCTION_FILES)
    for name, path in paths.items():
        assert path.name == REPRODUCTION_FILES[name] and path.exists()
        with Image.open(path) as im:
            assert im.format == ("GIF" if name == "animation" else "PNG")
    with Image.open(paths["animation"]) as im:
        # default: the run's whole 0.2 s (shorter than one 1 s cycle) at 25 frames per second
        assert im.n_frames == 6
    with pytest.raises(KeyError, match="final_nn_label"):
        save_reproduction_figures(runs, trials.learning_curve(), "no such run", tmp_path / "x")


DURATION = 0.2  # SHORT's simulation.duration [s]


@pytest.mark.parametrize("plot", [lambda runs: plot_force_error(runs, 1), lambda runs: plot_force_error(runs, 2),
                                  lambda runs: plot_position_error(runs, "y"), plot_friction_margins],
                         ids=["fig7", "fig8", "fig6", "friction_margins"])
def test_time_axes_span_the_whole_run_and_tick_its_end(runs, plot):
    """Forces end one plant step before the run (no torque in the final state): the axis still ends at T,
    with a tick there (a 2 s run's axis stopped at 1.999 s, without its 2 s tick)."""
    fig = plot(runs)
    for ax in fig.axes:
        assert ax.get_xlim() == pytest.approx((0.0, DURATION))
        ticks = ax.get_xticks()
        assert np.any(np.isclose(ticks, DURATION, rtol=0, atol=1e-12)) and ticks.max() <= DURATION + 1e-12


def test_animation_draws_the_desired_path_as_its_legend_shows_it(runs):
    from closedchain.report_figures import _animation_figure, _frame_rows

    r = runs["CT + NN, trial 1"]
    fig, ax = _animation_figure(r, _frame_rows(r, 0.0, None, 25), (0.1, 0.1))
    drawn = [ln for ln in ax.lines if ln.get_label() == "desired path"]
    legend = fig.legends[0]
    handle = next(h for h, t in zip(legend.legend_handles, legend.get_texts(), strict=True)
                  if t.get_text() == "desired path")
    assert len(drawn) == 1
    np.testing.assert_array_equal(drawn[0].get_ydata(), r.p_d[:, 1])
    for prop in ("linestyle", "color", "linewidth", "alpha"):
        assert getattr(drawn[0], f"get_{prop}")() == getattr(handle, f"get_{prop}")(), prop
    assert handle.get_linestyle() == "-"  # a path drawn back and forth cannot show dashes


def test_animation_refuses_other_formats(runs, tmp_path):
    with pytest.raises(ValueError, match=".gif or an .mp4"):
        save_animation(runs["CT, perfect model"], tmp_path / "a.avi", t_end=0.1)
    assert not (tmp_path / "a.avi").exists()


def test_fig7_caption_explains_the_sawtooth_of_the_hold(runs, tmp_path, system_of):
    from closedchain.output import write_run
    from closedchain.report import write_report

    folder = tmp_path / "paper"
    write_run(runs["CT, perfect model"], system_of("paper", *SHORT), folder / "ct-perfect", figures=False)
    (folder / "fig7_force_error_robot1.png").write_bytes(b"")  # the report lists the figures it finds
    text = write_report(folder, trials=0).read_text()
    caption = next(line for line in text.splitlines() if line.startswith("*Fig. 7"))
    # the paper scenario's control interval dt_ctrl = 10 ms, read from the run's scenario.toml
    assert "sawtooth of period 10 ms" in caption and "zero-order hold" in caption
    assert "grows within each hold and is corrected at each sample" in caption


def _mujoco_metrics(held: bool, margin: float, interval: float, completed: bool = True) -> dict:
    errors = {"x": 1.2e-3, "y": 2.5e-3, "psi": 3e-3, "phi_1": 4e-3, "phi_2": 5e-3}
    return {"max_abs_error": errors, "rms_error": {k: v / 2 for k, v in errors.items()}, "min_normal_force": 12.5,
            "max_abs_squeeze_error": {"1": 29.5, "2": 40.0}, "events": [],
            "max_abs_internal_force_error_interval": interval, "min_friction_margin": margin,
            "slip_distance": {"1": 2e-4, "2": 3e-4}, "longest_contact_loss": {"1": 0.0, "2": 0.004},
            "contact_held": held, "completed": completed, "t_end": 2.0 if completed else 1.25}


def test_the_mujoco_section_says_what_each_runs_metrics_say(tmp_path):
    """Every number and yes/no of a row is read from that run's metrics.json, and a margin of zero to rounding
    is explained as sliding on the cone's edge."""
    import json

    from closedchain.report import METRIC_COLUMNS, _mujoco_lines

    runs = {"ct-half": _mujoco_metrics(True, -7.8e-14, 0.42), "nn-trial-1": _mujoco_metrics(False, -3.25, 5.7, False)}
    for key, metrics in runs.items():
        (tmp_path / "mujoco" / key).mkdir(parents=True)
        (tmp_path / "mujoco" / key / "metrics.json").write_text(json.dumps(metrics))
    lines = _mujoco_lines(tmp_path, trials=1)
    header = next(line for line in lines if line.startswith("| run (MuJoCo)"))
    columns = [c.strip() for c in header.strip("|").split("|")]
    rows = {cells[0]: dict(zip(columns, cells, strict=True)) for cells in
            ([c.strip() for c in line.strip("|").split("|")] for line in lines
             if line.startswith("| CT"))}
    half, nn = rows["CT, half model"], rows["CT + NN, trial 1"]
    assert half["contact held"] == "yes" and nn["contact held"] == "no"
    assert half["max abs(F12 - 40), interval means [N]"] == "0.42" and nn["max abs(F12 - 40), interval means [N]"] == "5.7"
    assert half["max abs(F12 - 40) robot 1 [N]"] == "29.5" and half["slip palm 2 [mm]"] == "0.3"
    assert nn["min friction margin [N]"] == "-3.25" and nn["longest contact loss [ms]"] == "4"
    assert half["RMS e_y [mm]"] == "1.250" and half["max abs e_phi2 [mrad]"] == "5.000" and half["min N [N]"] == "12.5"
    # the same metric columns as the table of our plant's runs, and the columns only MuJoCo has
    assert columns[1:-4] == list(METRIC_COLUMNS)
    text = "\n".join(lines)
    assert "CT, half model: the smallest friction margin, -7.8e-14 N, is zero to rounding" in text
    assert "edge of the friction cone" in text and "CT + NN, trial 1: the smallest" not in text
    assert "CT + NN, trial 1: the run stopped at t = 1.250 s" in text
    assert "does not hold in: CT + NN, trial 1." in text and "It holds in: CT, half model." in text


def test_every_reproduction_figure_names_its_plant(runs):
    mujoco = run_system(compile_scenario(load_scenario("paper", [*SHORT, "simulation.plant='mujoco'"])))
    for plot in (lambda r: plot_position_error(r, "x"), lambda r: plot_force_error(r, 1),
                 plot_friction_margins, plot_object_path):
        assert "(rigid plant)" in plot(runs).get_suptitle()
        assert "(MuJoCo plant)" in plot({"MuJoCo": mujoco}).get_suptitle()
        assert "(rigid and MuJoCo plants)" in plot({**runs, "MuJoCo": mujoco}).get_suptitle()
    # what the friction cone means differs: checked on ours, enforced by MuJoCo's contacts
    assert "checked, not enforced" in plot_friction_margins(runs).get_suptitle()
    assert "enforced by MuJoCo" in plot_friction_margins({"MuJoCo": mujoco}).get_suptitle()


def test_the_friction_section_compares_each_palm_from_both_plants_metrics(tmp_path):
    """The report's friction table is read from the rigid and MuJoCo metrics.json of each run."""
    import json

    from closedchain.report import _mujoco_lines

    def event(kind, arm, t):
        return {"kind": kind, "arm": arm, "t": t, "step": round(t * 1e3), "value": 0.0}

    rigid = _mujoco_metrics(False, -0.88, 0.4)
    rigid["events"] = [event("friction_cone", 2, 0.239), event("friction_cone", 1, 0.280)]
    mj = _mujoco_metrics(False, 0.0, 46.8, False)
    mj["events"] = [event("slip", 2, 0.242), event("contact_lost", 2, 0.251), event("slip", 1, 0.284)]
    mj["slip_distance"] = {"1": 0.0121, "2": 0.01458}
    for folder, metrics in ((tmp_path / "ct-half", rigid), (tmp_path / "mujoco" / "ct-half", mj)):
        folder.mkdir(parents=True)
        (folder / "metrics.json").write_text(json.dumps(metrics))
    lines = _mujoco_lines(tmp_path, trials=0)
    start = lines.index("### Friction: our plant's prediction against MuJoCo")
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines[start:] if line.startswith("| CT")]
    assert rows == [["CT, half model", "1", "0.280", "0.284", "12.1", "-", "yes"],
                    ["CT, half model", "2", "0.239", "0.242", "14.58", "0.251", "yes"]]
    assert "same verdict for 2 of 2 palms" in lines[-1] and "starts 3 to 4 ms after" in lines[-1]


def test_the_beyond_section_reads_each_run_and_compares_it_with_the_papers_claim(tmp_path):
    import json

    from closedchain.report import _beyond_lines

    perfect, ilc = _mujoco_metrics(True, 1.9, 0.005), _mujoco_metrics(False, -0.2, 0.7)
    perfect["max_abs_error"].update(x=6e-5, y=3e-5)
    ilc["max_abs_error"].update(x=3.6e-4, y=2.8e-4)
    for m in (perfect, ilc):
        m["max_position_error"] = max(m["max_abs_error"]["x"], m["max_abs_error"]["y"])
    for key, metrics in (("hold-aware-perfect", perfect), ("hold-aware-ilc", ilc)):
        (tmp_path / "beyond" / key).mkdir(parents=True)
        (tmp_path / "beyond" / key / "metrics.json").write_text(json.dumps(metrics))
    lines = _beyond_lines(tmp_path, 10, None)
    rows = {cells[0]: cells for cells in ([c.strip() for c in line.strip("|").split("|")] for line in lines
                                          if line.startswith("| hold-aware"))}
    assert rows["hold-aware CT, perfect model"][1:3] == ["0.060", "0.030"]
    assert rows["hold-aware CT + ILC, half model, trial 10"][-1] == "no"
    text = "\n".join(lines)
    # the paper's 1.5 mm against max(|e_x|, |e_y|) of each run
    assert "perfect model: 0.060 mm, 25.0 times below the paper's 1.5 mm" in text
    assert "trial 10: 0.360 mm, 4.2 times below" in text and "grasp not held" in text
