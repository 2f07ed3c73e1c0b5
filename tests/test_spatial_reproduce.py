"""`closedchain reproduce spatial`: the paper's general case (two 6-joint arms in space, spatial-two-arm) run the way
the planar reproduction runs the paper, with a report whose every number is a run's metrics.json.

Short runs (0.2 s, 2 trials) through the command line and the API: the folder layout, the report's tables parsed
back against the metrics files, the physics they show (the half model tracks worse than the perfect one, both
learners take part of that back, the welds hold), the MuJoCo runs, the progress stages, and the refusals (an
existing folder, an unknown target, bad --trials, --duration and --plant) with nothing left behind.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from closedchain.cli import app
from closedchain.output import MANIFEST, read_manifest
from closedchain.report import SPATIAL_COLUMNS, spatial_beyond_key, spatial_run_labels
from closedchain.reproduce import SPATIAL_BEYOND, reproduce_spatial, stages

runner = CliRunner()
TRIALS = 2
SHORT = ["--duration", "0.2", "--trials", str(TRIALS)]
BEYOND_KEY = f"beyond/{spatial_beyond_key(SPATIAL_BEYOND)}"


def _table_rows(report: str, labels: list[str]) -> dict[str, list[str]]:
    """The cells of the report's table rows whose first cell is one of ``labels`` (the first table holding it)."""
    rows: dict[str, list[str]] = {}
    for line in report.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("| ") and cells[0] in labels and cells[0] not in rows:
            rows[cells[0]] = cells[1:]
    return rows


def _assert_cells_are_metrics(cells: list[str], m: dict) -> None:
    """Each cell of a row of SPATIAL_COLUMNS equals its metrics.json value, to the digits the report prints."""
    assert len(cells) == len(SPATIAL_COLUMNS)
    r = m["rms_error"]
    in_mm = [m["max_position_error"], m["max_orientation_error"], r["x"], r["y"], r["z"]]
    for cell, value in zip(cells[:5], in_mm, strict=True):
        assert float(cell) == pytest.approx(value * 1e3, abs=5.01e-4)  # printed with three decimals
    four_digits = [m["max_abs_internal_force_error"], m["max_abs_internal_force_error_interval"],
                   m["max_constraint_residual"], m["max_velocity_residual"]]
    for cell, value in zip(cells[5:9], four_digits, strict=True):
        assert float(cell) == pytest.approx(value, rel=5.01e-4)  # four significant digits
    assert cells[9:] == ["yes" if m["completed"] else "no", "yes" if m["contact_held"] else "no"]


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("spatial") / "spatial"
    result = runner.invoke(app, ["reproduce", "spatial", *SHORT, "--no-mujoco", "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    return out


def test_the_folder_holds_every_run_its_learned_files_and_the_figures(reproduction):
    out = reproduction
    runs = [key for key, _ in spatial_run_labels(TRIALS, SPATIAL_BEYOND)]
    for key in runs:
        for name in ("metrics.json", "trajectory.csv", "scenario.toml"):
            assert (out / key / name).stat().st_size > 0, f"{key}/{name}"
    for name in ("nn_weights_initial.npz", "nn_weights.npz"):
        assert (out / f"nn-trial-{TRIALS}" / name).is_file()
    for name in ("ilc_feedforward_initial.npz", "ilc_feedforward.npz"):
        assert (out / BEYOND_KEY / name).is_file()
    for name in ("report.md", "learning_curve.csv", "learning_curve.png", "beyond_learning_curve.png",
                 f"{BEYOND_KEY}-learning_curve.csv"):
        assert (out / name).stat().st_size > 0, name
    for key in ("ct-perfect", "ct-half", f"nn-trial-{TRIALS}", BEYOND_KEY):
        for name in ("task_errors.png", "internal_wrenches.png", "snapshots.png"):
            assert (out / "figures" / key / name).stat().st_size > 0, f"figures/{key}/{name}"
    assert not (out / "mujoco").exists()  # --no-mujoco
    manifest = read_manifest(out)
    assert manifest["what"] == "spatial reproduction"
    assert set(manifest["entries"]) == {p.name for p in out.iterdir()} - {MANIFEST}
    # the runs are the spatial scenario's, with the models and controllers the report names
    saved = {key: (out / key / "scenario.toml").read_text() for key in runs}
    assert all('kind = "spatial"' in text and 'name = "spatial-two-arm"' in text for text in saved.values())
    assert "est_scale = 0.5" in saved["ct-half"] and "est_scale = 1.0" in saved["ct-perfect"]
    assert 'type = "spatial_computed_torque_nn"' in saved["nn-trial-1"]
    assert 'type = "spatial_computed_torque_ilc"' in saved[BEYOND_KEY]


def test_every_number_of_the_report_is_its_runs_metrics(reproduction):
    out = reproduction
    report = (out / "report.md").read_text()
    labels = dict(spatial_run_labels(TRIALS, SPATIAL_BEYOND))
    rows = _table_rows(report, list(labels.values()))
    assert set(rows) == set(labels.values())
    metrics = {key: json.loads((out / key / "metrics.json").read_text()) for key in labels}
    for key, label in labels.items():
        _assert_cells_are_metrics(rows[label], metrics[key])
    # the learner's learning curve is its CSV, and its last row the last trial's maxima
    with open(out / f"{BEYOND_KEY}-learning_curve.csv") as fh:
        curve = list(csv.DictReader(fh))
    assert [row["trial"] for row in curve] == ["1", "2"]
    last = {f"max_{n}": float(v) for n, v in metrics[BEYOND_KEY]["max_abs_error"].items()}
    assert {k: float(v) for k, v in curve[-1].items() if k.startswith("max_")} == last
    table = _table_rows(report, ["1", "2"])
    assert [float(c) for c in table["2"]] == pytest.approx([v * 1e3 for v in last.values()], abs=5.01e-4)
    # the comparison with the planar paper's claims is stated as relative numbers
    assert "0.5 %" in report and "1.2 %" in report and "not as the paper's result" in report
    assert "10 ms" in report and "spatial-two-arm" in report


def test_the_runs_show_the_papers_story_in_space(reproduction):
    """The half model tracks far worse than the perfect one; the net and ILC each take back part of that by their
    last trial; the welds hold in every run (their residual at the Newton correction's tolerance)."""
    m = {key: json.loads((reproduction / key / "metrics.json").read_text())
         for key, _ in spatial_run_labels(TRIALS, SPATIAL_BEYOND)}
    half = m["ct-half"]["max_position_error"]
    assert half > 10 * m["ct-perfect"]["max_position_error"]
    for key in (f"nn-trial-{TRIALS}", BEYOND_KEY):
        assert m[key]["max_position_error"] < 0.5 * half, key
    for key, run in m.items():
        assert run["completed"] and run["contact_held"], key
        assert run["max_constraint_residual"] < 1e-8, key  # weld_correction: max |g| <= 1e-10 after each step


def test_an_existing_folder_is_refused_without_overwrite_and_left_as_it_was(reproduction):
    before = (reproduction / "report.md").stat().st_mtime_ns
    result = runner.invoke(app, ["reproduce", "spatial", *SHORT, "--no-mujoco", "--out", str(reproduction), "-q"])
    assert result.exit_code == 2 and "--overwrite" in result.output
    assert (reproduction / "report.md").stat().st_mtime_ns == before
    assert not list(reproduction.parent.glob(f".{reproduction.name}-*"))  # no staging folder left behind


@pytest.mark.parametrize("args, message", [
    (["reproduce", "planar"], "allowed are paper, spatial"),
    (["reproduce", "spatial", "--trials", "0"], "--trials"),
    (["reproduce", "spatial", "--duration", "-1"], "simulation.duration"),
    (["reproduce", "spatial", "--duration", "0.205"], "simulation.duration"),
    (["reproduce", "spatial", "--plant", "mujoco"], "--plant"),
])
def test_bad_input_is_refused_by_name_with_no_files(tmp_path, args, message):
    out = tmp_path / "never"
    result = runner.invoke(app, [*args, "--out", str(out)])
    assert result.exit_code == 2
    assert message in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_an_error_while_writing_leaves_nothing_behind(tmp_path, monkeypatch):
    import closedchain.reproduce as reproduce

    def broken(*args, **kwargs):
        raise RuntimeError("the figures could not be drawn")

    monkeypatch.setattr(reproduce, "draw_all", broken)  # after every run folder is written
    with pytest.raises(RuntimeError, match="could not be drawn"):
        reproduce_spatial(tmp_path / "spatial", trials=1, duration=0.1, mujoco_check=False)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_with_mujoco_the_runs_are_repeated_on_it_and_progress_ends_with_the_report(tmp_path):
    from closedchain.compare import spatial_mujoco_plant
    from closedchain.spatial.controllers import simulate_system
    from closedchain.spatial.output import load_spatial_run, reproduction

    out = tmp_path / "spatial"
    calls = []

    def progress(label, fraction):
        calls.append((label, fraction, (out / "report.md").exists()))

    reproduce_spatial(out, trials=2, duration=0.1, progress=progress)
    labels = stages(2, True, target="spatial")
    order = [labels.index(label) for label, _, _ in calls]
    assert order == sorted(order) and set(order) == set(range(len(labels)))  # every stage, in order
    assert calls[-1][:2] == ("figures", 1.0) and calls[-1][2]  # the end comes once the report is written
    assert not any(written for _, _, written in calls[:-1])
    report = (out / "report.md").read_text()
    labels = {key: f"{label} (MuJoCo)" for key, label in
              [("ct-perfect", "CT, perfect model"), ("ct-half", "CT, half model"), ("nn-trial-1", "CT + NN, trial 1"),
               ("nn-trial-2", "CT + NN, trial 2")]}
    rows = _table_rows(report, list(labels.values()))
    for key, label in labels.items():
        m = json.loads((out / "mujoco" / key / "metrics.json").read_text())
        _assert_cells_are_metrics(rows[label], m)
        assert m["contact_held"]
        assert m["max_constraint_residual"] < 1e-6  # MuJoCo's soft welds give by nanometres (docs/spatial.md)
    assert (out / "figures" / "mujoco" / "nn-trial-2" / "task_errors.png").is_file()
    # each MuJoCo trial had a fresh plant: the second trial's folder reruns alone on a new one to the last bit
    run = load_spatial_run(out / "mujoco" / "nn-trial-2")
    again, _ = simulate_system(run.system, plant=spatial_mujoco_plant(run.system))
    assert reproduction(again, run)["identical"]
