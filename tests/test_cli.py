"""The command line end to end: files, their columns and keys, replay, bad input."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain.cli import app
from closedchain.rundir import read_trajectory

runner = CliRunner()

METRIC_KEYS = {
    "max_abs_error", "rms_error", "max_abs_internal_force_error", "min_normal_force", "min_friction_margin",
    "max_tangential_ratio", "contact_range", "max_constraint_residual", "contact_held", "events", "wall_time_s",
}


def test_list_shows_every_builtin():
    result = runner.invoke(app, ["list"])
    assert result.exit_code == 0
    for name in ("paper", "paper-half-model", "paper-nn", "paper-passive", "weld-two-arm", "rolling-three-arm"):
        assert name in result.stdout


def test_show_prints_the_resolved_scenario():
    result = runner.invoke(app, ["show", "paper-half-model", "--set", "object.mass=0.25"])
    assert result.exit_code == 0
    data = tomllib.loads(result.stdout)
    assert data["controller"]["est_scale"] == 0.5 and data["object"]["mass"] == 0.25
    assert data["simulation"]["h"] == 0.001  # defaults are filled in


def test_run_writes_the_documented_files(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", "paper", "--set", "simulation.duration=0.1", "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    for name in ("trajectory.csv", "metrics.json", "scenario.toml", "errors.png", "forces.png", "snapshots.png"):
        assert (out / name).stat().st_size > 0
    names, data = read_trajectory(out / "trajectory.csv")
    expected = ["t", "q_1_1", "qd_2_3", "tau_1_2", "x", "y", "psi", "xd", "yd", "psid", "x_d", "phi_2_d",
                "e_x", "e_phi_1", "F12", "lam_1_x", "lam_2_y", "N_1", "T_2", "margin_1", "d_2", "res_pos", "res_vel"]
    assert set(expected) <= set(names)
    assert data.shape == (101, len(names))  # J + 1 rows at 1 ms over 0.1 s
    # desired minus actual, as documented
    np.testing.assert_array_equal(data[:, names.index("e_y")], data[:, names.index("y_d")] - data[:, names.index("y")])
    # the normal force is the world-frame force projected on the palm normal
    phi = data[:-1, names.index("q_2_1")] + data[:-1, names.index("q_2_2")] + data[:-1, names.index("q_2_3")]
    normal = data[:-1, names.index("lam_2_x")] * -np.sin(phi) + data[:-1, names.index("lam_2_y")] * np.cos(phi)
    np.testing.assert_allclose(normal, data[:-1, names.index("N_2")], rtol=1e-12)
    metrics = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    assert set(metrics["max_abs_error"]) == {"x", "y", "psi", "phi_1", "phi_2"}
    saved = tomllib.loads((out / "scenario.toml").read_text())
    assert saved["simulation"]["duration"] == 0.1


@pytest.mark.slow
def test_replay_of_a_run_folder_is_exact(tmp_path):
    out = tmp_path / "run"
    assert runner.invoke(app, ["run", "paper-half-model", "--set", "simulation.duration=0.2", "-o", str(out), "-q"]).exit_code == 0
    result = runner.invoke(app, ["replay", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert "difference| in q and object pose = 0" in result.stdout
    _, a = read_trajectory(out / "trajectory.csv")
    _, b = read_trajectory(out / "replay" / "trajectory.csv")
    np.testing.assert_array_equal(a, b)  # full float64 precision in the files makes the replay exact


@pytest.mark.slow
def test_table_runs_several(tmp_path):
    result = runner.invoke(app, ["table", "paper", "weld-two-arm", "--set", "simulation.duration=0.1",
                                 "--out", str(tmp_path), "-q"])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "paper" / "metrics.json").exists() and (tmp_path / "weld-two-arm" / "metrics.json").exists()


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--set", "object.mas=0.3"], "unknown field"),
        (["--set", "object.mass=-0.3"], "object.mass"),
        (["--set", "object.y=5.0"], "out of reach"),
        (["--set", "arms[1].grasp.phi0=1.610066234964769", "--set", "arms[1].grasp.palm_side=-1"], "singular grasp"),
        (["--set", "simulation.h"], "expected key=value"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, args, fragment):
    out = tmp_path / "never"
    result = runner.invoke(app, ["run", "paper", *args, "--out", str(out)])
    assert result.exit_code == 2
    assert fragment in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_bad_scenario_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('extends = "paper"\n[controller]\nest_scale = 0.5\ngains = 3\n')
    result = runner.invoke(app, ["run", str(path), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "controller.gains: unknown field" in result.output
    assert not (tmp_path / "out").exists()


def test_stopped_run_exits_1(tmp_path):
    out = tmp_path / "run"
    result = runner.invoke(app, ["run", "paper-half-model", "--set", "simulation.on_event='stop'", "-o", str(out), "-q"])
    assert result.exit_code == 1
    assert "friction_cone" in result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] is False and metrics["contact_held"] is False


@pytest.mark.slow
def test_reproduce_paper_writes_every_file(tmp_path):
    out = tmp_path / "paper"
    result = runner.invoke(app, ["reproduce", "paper", "--trials", "2", "--duration", "0.5", "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    for run in ("ct-perfect", "ct-half", "nn-trial-1", "nn-trial-2"):
        for name in ("metrics.json", "trajectory.csv", "scenario.toml"):
            assert (out / run / name).stat().st_size > 0
    for name in ("nn_weights.npz", "nn_weights_initial.npz"):
        assert (out / "nn-trial-2" / name).stat().st_size > 0
    for name in ("report.md", "learning_curve.csv", "fig5_x_error.png", "fig6_y_error.png",
                 "fig7_force_error_robot1.png", "fig8_force_error_robot2.png", "learning_curve.png",
                 "friction_margins.png", "object_path.png", "animation.gif"):
        assert (out / name).stat().st_size > 0, name
    report = (out / "report.md").read_text()
    # the report's numbers come from the metrics files beside it
    half = json.loads((out / "ct-half" / "metrics.json").read_text())
    assert f"| CT, half model | {half['max_abs_error']['x'] * 1e3:.3f} |" in report
    assert "0.5 %" in report and "1.2 %" in report
    assert [ln.split(",")[0] for ln in (out / "learning_curve.csv").read_text().splitlines()] == ["trial", "1", "2"]


@pytest.mark.slow
def test_train_then_reuse_weights(tmp_path):
    out = tmp_path / "train"
    result = runner.invoke(app, ["train", "paper-half-model", "--trials", "2", "--set", "simulation.duration=0.3",
                                 "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    weights = out / "nn_weights.npz"
    assert weights.exists() and (out / "trial-2" / "nn_weights.npz").exists()
    run_dir = tmp_path / "frozen"
    result = runner.invoke(app, ["run", "paper-half-model", "--nn-weights", str(weights), "--set",
                                 "controller.nn.train=false", "--set", "simulation.duration=0.3", "-o", str(run_dir), "-q"])
    assert result.exit_code == 0, result.output
    saved = tomllib.loads((run_dir / "scenario.toml").read_text())
    assert saved["controller"]["type"] == "computed_torque_nn" and saved["controller"]["nn"]["train"] is False


def test_train_ilc_then_start_a_run_from_its_table(tmp_path):
    """The learned table continues where training stopped: a run started from it (learning off) repeats the
    last trial's error level, far below a run from zeros."""
    import json

    out = tmp_path / "ilc"
    sets = ["--set", "simulation.duration=0.5", "--set", "controller.hold='midpoint'"]
    result = runner.invoke(app, ["train", "paper-half-model", "--learner", "ilc", "--trials", "6", *sets,
                                 "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    table = out / "ilc_feedforward.npz"
    assert table.exists() and (out / "trial-6" / "ilc_feedforward_initial.npz").exists()
    assert "feed-forward table ->" in result.output and "nn_weights" not in result.output
    runs = {}
    for name, extra in (("cold", []), ("warm", ["--set", f"controller.ilc.feedforward={json.dumps(str(table))}"])):
        result = runner.invoke(app, ["run", "paper-half-model", *sets, "--set", "controller.type='computed_torque_ilc'",
                                     "--set", "controller.ilc.train=false", *extra, "-o", str(tmp_path / name), "-q"])
        assert result.exit_code == 0, result.output
        runs[name] = json.loads((tmp_path / name / "metrics.json").read_text())["max_position_error"]
    trained = json.loads((out / "trial-6" / "metrics.json").read_text())["max_position_error"]
    assert runs["warm"] < 0.1 * runs["cold"] and runs["warm"] < 3 * trained


@pytest.mark.xdist_group("learning-controllers")  # their loops compile once, on one worker (Makefile: loadgroup)
@pytest.mark.parametrize("learner, kind, file, field", [
    ("rc", "computed_torque_rc", "nn_weights.npz", "nn.weights"),
    ("lewis", "computed_torque_lewis", "nn_weights.npz", "nn.weights"),
    ("adaptive", "computed_torque_adaptive", "adaptive_estimates.npz", "adaptive.initial"),
])
def test_train_every_learner_and_start_a_run_from_what_it_learned(tmp_path, learner, kind, file, field):
    """Each learning controller trains from the CLI; what the last trial ended with lies beside the trial
    folders (the same file as the last trial's), and a run starts from it."""
    import json

    out = tmp_path / learner
    sets = ["--set", "simulation.duration=0.3"]
    result = runner.invoke(app, ["train", "paper-half-model", "--learner", learner, "--trials", "2", *sets,
                                 "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert (out / file).read_bytes() == (out / "trial-2" / file).read_bytes()
    assert f"-> {out / file}" in result.output.replace("\n", "")
    result = runner.invoke(app, ["run", "paper-half-model", *sets, "--set", f"controller.type={kind!r}",
                                 "--set", f"controller.{field}={json.dumps(str(out / file))}",
                                 "-o", str(tmp_path / "again"), "-q"])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "again" / "metrics.json").read_text())["contact_held"]


def test_train_refuses_an_unknown_learner(tmp_path):
    result = runner.invoke(app, ["train", "paper", "--learner", "pid", "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "nn, rc, lewis, adaptive, ilc" in result.output and not (tmp_path / "x").exists()


def test_missing_weights_file_exits_2(tmp_path):
    out = tmp_path / "never"
    result = runner.invoke(app, ["run", "paper-half-model", "--nn-weights", str(tmp_path / "none.npz"), "-o", str(out)])
    assert result.exit_code == 2
    assert "controller.nn.weights" in result.output and "does not exist" in result.output
    assert not out.exists()


@pytest.mark.slow
def test_reproduce_progress_reaches_the_end_only_when_everything_is_written(tmp_path):
    from closedchain.reproduce import reproduce_paper, stages

    calls = []

    def progress(label, fraction):
        calls.append((label, fraction, (tmp_path / "p" / "report.md").exists()))

    reproduce_paper(tmp_path / "p", trials=1, duration=0.2, mujoco_check=False, progress=progress)
    labels = stages(1, False)
    order = [labels.index(label) for label, _, _ in calls]
    assert order == sorted(order) and set(order) == set(range(len(labels)))  # every stage, in order
    assert calls[-1][:2] == ("figures", 1.0) and calls[-1][2]  # the end comes once the report is written
    assert not any(written for _, _, written in calls[:-1])


def test_help_texts_are_plain_and_show_the_forms_they_quote():
    sweep_help = runner.invoke(app, ["sweep", "--help"]).output
    assert "[a, b, ...]" in sweep_help and "<list[str]>" not in sweep_help and "KEY=SPEC" in sweep_help
    top = runner.invoke(app, ["--help"]).output
    assert "``" not in top and "<bool>" not in top
