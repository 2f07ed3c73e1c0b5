"""Nothing a user wrote is ever lost: output folders are refused, or replaced only where closedchain wrote them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from closedchain.cli import app
from closedchain.output import MANIFEST, read_manifest

runner = CliRunner()
REPRO = ["reproduce", "paper", "--trials", "1", "--duration", "0.1", "--no-mujoco", "-q"]
RUN = ["run", "paper", "--set", "simulation.duration=0.05", "-q"]


def test_a_folder_closedchain_did_not_write_is_refused_and_left_alone(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "NOTES.txt").write_text("my notes")
    result = runner.invoke(app, [*REPRO, "--out", str(out)])
    assert result.exit_code == 2
    assert "NOTES.txt" in result.output and "did not write" in result.output
    assert [p.name for p in out.iterdir()] == ["NOTES.txt"] and (out / "NOTES.txt").read_text() == "my notes"
    # --overwrite does not change that: closedchain replaces only what it wrote
    result = runner.invoke(app, [*REPRO, "--out", str(out), "--overwrite"])
    assert result.exit_code == 2 and [p.name for p in out.iterdir()] == ["NOTES.txt"]
    assert not list(tmp_path.glob(".mine-*"))  # no staging folder left behind


def test_earlier_results_are_replaced_only_on_request_and_a_users_file_in_them_survives(tmp_path):
    out = tmp_path / "paper"
    assert runner.invoke(app, [*REPRO, "--out", str(out)]).exit_code == 0
    manifest = read_manifest(out)
    assert manifest and "report.md" in manifest["entries"] and "ct-half" in manifest["entries"]
    (out / "NOTES.txt").write_text("what I saw")
    before = (out / "report.md").stat().st_mtime_ns
    again = runner.invoke(app, [*REPRO, "--out", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.output
    assert (out / "report.md").stat().st_mtime_ns == before
    assert runner.invoke(app, [*REPRO, "--out", str(out), "--overwrite"]).exit_code == 0
    assert (out / "NOTES.txt").read_text() == "what I saw"  # not closedchain's: kept
    assert (out / "report.md").stat().st_mtime_ns != before and (out / MANIFEST).is_file()


def test_a_file_that_closedchain_did_not_write_is_never_replaced(tmp_path):
    out = tmp_path / "run"
    assert runner.invoke(app, [*RUN, "--out", str(out)]).exit_code == 0
    manifest = json.loads((out / MANIFEST).read_text())
    manifest["entries"].remove("metrics.json")  # as if the user had put their own metrics.json there
    (out / MANIFEST).write_text(json.dumps(manifest))
    (out / "metrics.json").write_text("{}")
    result = runner.invoke(app, [*RUN, "--out", str(out), "--overwrite"])
    assert result.exit_code == 2 and "metrics.json" in result.output
    assert (out / "metrics.json").read_text() == "{}"


@pytest.mark.parametrize("make", ["file", "below_file"])
def test_an_output_path_that_cannot_be_a_folder_is_refused(tmp_path, make):
    blocker = tmp_path / "x"
    blocker.write_text("not a folder")
    out = blocker if make == "file" else blocker / "deeper"
    result = runner.invoke(app, [*RUN, "--out", str(out)])
    assert result.exit_code == 2 and "file" in result.output
    assert blocker.read_text() == "not a folder"


def test_default_folders_of_different_commands_do_not_collide(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert runner.invoke(app, RUN).exit_code == 0
    assert runner.invoke(app, ["table", "paper", "--set", "simulation.duration=0.05", "-q"]).exit_code == 0
    assert runner.invoke(app, REPRO).exit_code == 0
    folders = {p.as_posix() for p in Path("results").glob("**/") if (p / MANIFEST).is_file()}
    assert {"results/runs/paper", "results/table/paper", "results/paper"} <= folders
    # each command's results are its own: the reproduction did not take over the single run's folder
    assert read_manifest(Path("results/runs/paper"))["what"] == "run of paper"
    assert read_manifest(Path("results/paper"))["what"] == "reproduction of the paper"


def test_a_saved_scenario_reproduces_its_run_from_any_working_directory(tmp_path, monkeypatch):
    project = tmp_path / "project"
    project.mkdir()
    monkeypatch.chdir(project)
    short = ["--set", "simulation.duration=0.2", "-q"]
    assert runner.invoke(app, ["train", "paper-half-model", "--trials", "2", "--out", "results/train", *short]).exit_code == 0
    frozen = ["run", "paper-half-model", "--nn-weights", "results/train/nn_weights.npz", "--set",
              "controller.nn.train=false", "--out", "results/frozen", *short]
    assert runner.invoke(app, frozen).exit_code == 0
    sibling = tmp_path / "sibling"
    sibling.mkdir()
    monkeypatch.chdir(sibling)
    again = runner.invoke(app, ["run", "../project/results/frozen/scenario.toml", "--out", "again", "-q"])
    assert again.exit_code == 0, again.output
    assert (sibling / "again" / "trajectory.csv").read_text() == (project / "results/frozen/trajectory.csv").read_text()
    # every trial's folder repeats that trial, not the first one
    trial = runner.invoke(app, ["run", "../project/results/train/trial-2/scenario.toml", "--out", "trial2", "-q"])
    assert trial.exit_code == 0, trial.output
    assert (sibling / "trial2" / "trajectory.csv").read_text() == \
        (project / "results/train/trial-2/trajectory.csv").read_text()


def test_a_run_that_ends_at_its_first_step_keeps_its_files_and_says_why_it_has_no_figures(tmp_path):
    """A net whose weights are all NaN (the command line refuses such a file; the API takes any Weights) puts
    out a NaN torque at t = 0: the run ends there, and its folder still gets its table and metrics."""
    import numpy as np

    from closedchain import build_controller, compile_scenario, load_scenario, run_system
    from closedchain.nn import Weights
    from closedchain.output import write_run

    system = compile_scenario(load_scenario("paper-nn", ["simulation.duration=0.1"]))
    start = build_controller(system).initial
    ctrl = build_controller(system, weights=Weights(np.full_like(start.W1, np.nan), np.full_like(start.W2, np.nan)))
    result = run_system(system, controller=ctrl)
    assert not result.completed and result.t_end == 0.0 and [ev.kind for ev in result.events] == ["nan"]
    out = tmp_path / "run"
    write_run(result, system, out)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["t_end"] == 0.0 and not metrics["completed"] and "first step" in metrics["figures_error"]
    assert (out / "trajectory.csv").read_text().count("\n") == 2  # the header and the start state
    assert not (out / "errors.png").exists()


@pytest.mark.parametrize("name", ["../escaped", "/tmp/abs", ".hidden", "a/b"])
def test_a_scenario_name_cannot_take_the_default_folder_outside_results(tmp_path, monkeypatch, name):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, [*RUN, "--set", f"name={json.dumps(name)}"])
    assert result.exit_code == 2 and "name" in result.output
    assert not any(tmp_path.iterdir())
