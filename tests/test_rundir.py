"""Run folders read back: load_run rebuilds the run exactly, and every broken folder is refused with a message that
names the file and what was expected (exit code 2 from replay, plot and animate, no traceback, nothing written)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from closedchain import RunFolderError, builtin_names, load_run, run_system
from closedchain.cli import app
from closedchain.nn import Weights, load_weights, save_weights
from closedchain.output import MANIFEST, read_manifest, trajectory_columns
from closedchain.rundir import read_trajectory, torque_history, trajectory_names

runner = CliRunner()
SHORT = ["--set", "simulation.duration=0.1"]
ROWS = 101  # 0.1 s at h = 1 ms: t = 0, 1, ..., 100 ms


def _run(folder: Path, *args: str) -> Path:
    result = runner.invoke(app, ["run", *args, "--out", str(folder), "-q"])
    assert result.exit_code in (0, 1), result.output
    return folder


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """One real short run of the paper scenario."""
    return _run(tmp_path_factory.mktemp("runs") / "paper", "paper", *SHORT)


@pytest.fixture(scope="module")
def nn_dir(tmp_path_factory) -> Path:
    return _run(tmp_path_factory.mktemp("runs") / "paper-nn", "paper-nn", *SHORT)


@pytest.fixture
def copy_of(run_dir, tmp_path):
    def make(source: Path = run_dir) -> Path:
        return Path(shutil.copytree(source, tmp_path / source.name))

    return make


def _lines(folder: Path) -> list[str]:
    return (folder / "trajectory.csv").read_text().split("\n")


def _write_lines(folder: Path, lines: list[str]) -> None:
    (folder / "trajectory.csv").write_text("\n".join(lines))


def _set_cell(folder: Path, line: int, column: str, value: str) -> None:
    lines = _lines(folder)
    names = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[names.index(column)] = value
    lines[line - 1] = ",".join(cells)
    _write_lines(folder, lines)


def _edit_scenario(folder: Path, old: str, new: str) -> None:
    path = folder / "scenario.toml"
    text = path.read_text()
    assert text.count(old) == 1
    path.write_text(text.replace(old, new))


# (what is broken, how, fragments the message must hold). Lines count from 1; the header is line 1.
BROKEN = {
    "header only": (lambda d: _write_lines(d, _lines(d)[:1] + [""]),
                    ["trajectory.csv", "holds the header but no rows"]),
    "empty file": (lambda d: (d / "trajectory.csv").write_text(""), ["trajectory.csv", "the file is empty"]),
    "rows missing": (lambda d: _write_lines(d, _lines(d)[:51] + [""]),
                     ["trajectory.csv", "has 50 rows (t = 0 ... 0.049 s)", "t = 0 ... 0.1 s", "takes 101 rows",
                      "cut short"]),
    "torn last line": (lambda d: (d / "trajectory.csv").write_text((d / "trajectory.csv").read_text()[:-25]),
                       ["trajectory.csv", f"line {ROWS + 1} (the last) ends without a line break", "torn last line"]),
    "short line": (lambda d: _write_lines(d, _lines(d)[:4] + ["0.003,1,2"] + _lines(d)[5:]),
                   ["trajectory.csv", "line 5 has 3 values, the header names 52 columns"]),
    "not a number": (lambda d: _set_cell(d, 7, "tau_1_2", "abc"),
                     ["trajectory.csv", "line 7, column tau_1_2: 'abc' is not a number"]),
    "nan torque": (lambda d: _set_cell(d, 10, "tau_2_1", "nan"),
                   ["trajectory.csv", "line 10, column tau_2_1: the torque is nan", "expected a finite torque"]),
    "infinite torque": (lambda d: _set_cell(d, 42, "tau_1_3", "-inf"),
                        ["line 42, column tau_1_3: the torque is -inf"]),
    "time column edited": (lambda d: _set_cell(d, 30, "t", "0.5"), ["line 30, column t: 0.5 s; expected 0.028"]),
    "duration does not match": (lambda d: _edit_scenario(d, "duration = 0.1\n", "duration = 0.2\n"),
                                ["scenario.toml", "metrics.json", "completed at t_end = 0.1 s",
                                 "simulation.duration = 0.2 s"]),
    "time step does not match": (lambda d: _edit_scenario(d, "h = 0.001\n", "h = 0.002\n"),
                                 ["trajectory.csv", "column t steps by 0.001 s", "simulation.h = 0.002 s"]),
    "another model's scenario": (lambda d: shutil.copy(d.parent / "weld" / "scenario.toml", d / "scenario.toml"),
                                 ["trajectory.csv", "lacks the columns", "lam_1_m", "has columns", "phi_1_d",
                                  "does scenario.toml belong to this trajectory.csv?"]),
    "no trajectory.csv": (lambda d: (d / "trajectory.csv").unlink(),
                          ["trajectory.csv", "missing", "expected a run folder"]),
    "no metrics.json": (lambda d: (d / "metrics.json").unlink(), ["metrics.json", "missing"]),
    "broken metrics.json": (lambda d: (d / "metrics.json").write_text('{"t_end": 0.1'),
                            ["metrics.json", "not valid JSON"]),
    "no scenario.toml": (lambda d: (d / "scenario.toml").unlink(), ["scenario.toml", "missing"]),
}


@pytest.fixture
def broken(copy_of, run_dir, tmp_path):
    def make(case: str) -> Path:
        folder = copy_of()
        if case == "another model's scenario":
            _run(tmp_path / "weld", "weld-two-arm", *SHORT)
        BROKEN[case][0](folder)
        return folder

    return make


def _listing(folder: Path) -> dict[str, int]:
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")} if folder.is_dir() else {}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_a_broken_run_folder_is_refused_by_load_run_naming_the_file(broken, case):
    folder = broken(case)
    with pytest.raises(RunFolderError) as info:
        load_run(folder)
    for fragment in BROKEN[case][1]:
        assert fragment in str(info.value), (case, str(info.value))


@pytest.mark.parametrize("command", [["replay"], ["plot"], ["animate"], ["animate", "--format", "gif"]])
@pytest.mark.parametrize("case", sorted(BROKEN))
def test_a_broken_run_folder_exits_2_from_the_command_line_and_writes_nothing(broken, case, command):
    folder = broken(case)
    before = _listing(folder)
    result = runner.invoke(app, [*command, str(folder), "-q"] if command[0] != "plot" else [*command, str(folder)])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output  # a message, not a crash
    for fragment in BROKEN[case][1]:
        assert fragment in result.output, (case, result.output)
    assert _listing(folder) == before  # no replay folder, no figure, no animation, no temporary folder


def test_a_missing_folder_is_named():
    result = runner.invoke(app, ["plot", "no/such/run"])
    assert result.exit_code == 2 and "no/such/run: no such folder" in result.output
    with pytest.raises(RunFolderError, match="no such folder"):
        load_run("no/such/run")


def test_load_run_rebuilds_the_run_bit_for_bit(run_dir, system_of):
    """17 significant digits in the file make every record the run's own; metrics() is metrics.json's."""
    run = load_run(run_dir)
    fresh = run_system(system_of("paper", "simulation.duration=0.1"))
    for field in fresh.rec._fields:
        if field == "cond":  # not in the file
            assert np.all(np.isnan(run.result.rec.cond))
            continue
        np.testing.assert_array_equal(getattr(run.result.rec, field), getattr(fresh.rec, field), err_msg=field)
    for name in ("t", "p", "p_d", "e"):
        np.testing.assert_array_equal(getattr(run.result, name), getattr(fresh, name), err_msg=name)
    assert run.result.completed and run.result.t_end == pytest.approx(0.1) and run.result.events == fresh.events
    saved = json.loads((run_dir / "metrics.json").read_text())
    assert run.metrics == saved
    rebuilt = run.result.metrics()
    for key, value in saved.items():
        # the RMS errors come back through sqrt(rms^2 n / n): equal to rounding [relative 1e-15]
        if key == "rms_error":
            assert rebuilt[key] == pytest.approx(value, rel=1e-15)
        else:
            assert rebuilt[key] == value, key
    np.testing.assert_array_equal(run.torque_history(), fresh.tau_history)
    np.testing.assert_array_equal(torque_history(run_dir), fresh.tau_history)
    assert run.weights_initial is None and run.name == "paper"


def test_load_run_reads_the_nets_weights(nn_dir):
    run = load_run(nn_dir)
    for got, file in ((run.weights_initial, "nn_weights_initial.npz"), (run.weights_final, "nn_weights.npz")):
        saved, _ = load_weights(nn_dir / file)
        np.testing.assert_array_equal(got.W1, saved.W1)
        np.testing.assert_array_equal(got.W2, saved.W2)
    assert not np.array_equal(run.weights_initial.W2, run.weights_final.W2)  # the net learned during the run


@pytest.mark.parametrize("file", ["nn_weights.npz", "nn_weights_initial.npz"])
def test_a_missing_weights_file_is_named(nn_dir, copy_of, file):
    folder = copy_of(nn_dir)
    (folder / file).unlink()
    with pytest.raises(RunFolderError, match=file):
        load_run(folder)
    result = runner.invoke(app, ["plot", str(folder)])
    assert result.exit_code == 2 and file in result.output and "Traceback" not in result.output


@pytest.mark.parametrize("name", builtin_names())
def test_the_reader_knows_every_column_the_writer_writes(system_of, name):
    result = run_system(system_of(name, "simulation.duration=0.01"))
    names, _ = trajectory_columns(result)
    assert set(names) == trajectory_names(result.model) and len(set(names)) == len(names)


def test_the_weld_run_comes_back_too(tmp_path, system_of):
    folder = _run(tmp_path / "weld", "weld-two-arm", *SHORT)
    run = load_run(folder)
    fresh = run_system(system_of("weld-two-arm", "simulation.duration=0.1"))
    for field in ("z", "lam", "f_int", "tau", "res"):
        np.testing.assert_array_equal(getattr(run.result.rec, field), getattr(fresh.rec, field), err_msg=field)
    size = run.system.scenario.object.size
    assert run.object_size == (tuple(size) if size else None)


def test_read_trajectory_is_the_checked_reader(copy_of):
    folder = copy_of()
    names, data = read_trajectory(folder / "trajectory.csv")
    assert names[0] == "t" and data.shape == (ROWS, len(names))
    _set_cell(folder, 3, "x", "1,5")  # a decimal comma: one value too many on line 3
    with pytest.raises(RunFolderError, match="line 3 has 53 values"):
        read_trajectory(folder / "trajectory.csv")


def _ended_at_first_step(folder: Path) -> Path:
    """The folder as a run that ended in NaN at its first step leaves it: the start state, no applied torque."""
    lines = _lines(folder)
    names = lines[0].split(",")
    first = ["nan" if n.startswith(("tau_", "F12", "lam_", "N_", "T_", "margin_", "d_", "slip_")) else v
             for n, v in zip(names, lines[1].split(","), strict=True)]
    _write_lines(folder, [lines[0], ",".join(first), ""])
    metrics = json.loads((folder / "metrics.json").read_text())
    metrics.update(t_end=0.0, completed=False, contact_held=False,
                   events=[{"kind": "nan", "arm": 0, "t": 0.0, "step": 0, "value": float("nan")}])
    (folder / "metrics.json").write_text(json.dumps(metrics))
    return folder


def test_a_run_that_ended_at_its_first_step_loads_and_cannot_be_plotted(copy_of):
    folder = _ended_at_first_step(copy_of())
    run = load_run(folder)
    assert run.result.t.shape == (1,) and not run.result.completed and run.torque_history().shape == (0, 6)
    assert run.result.t_end == 0.0 and [ev.kind for ev in run.result.events] == ["nan"]
    before = _listing(folder)
    result = runner.invoke(app, ["plot", str(folder)])
    assert result.exit_code == 2 and "ended at its first step (t = 0 s)" in result.output
    assert _listing(folder) == before
    replay = runner.invoke(app, ["replay", str(folder), "-q"])
    assert replay.exit_code == 2 and "stopped early" in replay.output


def test_a_diverged_nets_weights_are_read_as_they_are(nn_dir, copy_of):
    folder = copy_of(nn_dir)
    weights, meta = load_weights(folder / "nn_weights.npz")
    save_weights(folder / "nn_weights.npz", Weights(np.full_like(weights.W1, np.nan), weights.W2), meta)
    assert np.all(np.isnan(load_run(folder).weights_final.W1))  # a record, not a net to start


# ------------------------------------------------------------------------------------------------------------
# plot and animate on a good folder


def test_plot_redraws_the_figures_in_the_run_folder_and_keeps_what_closedchain_did_not_write(copy_of):
    folder = copy_of()
    (folder / "NOTES.txt").write_text("mine")
    for name in ("errors.png", "forces.png", "snapshots.png"):
        (folder / name).unlink()
    result = runner.invoke(app, ["plot", str(folder)])
    assert result.exit_code == 0, result.output
    for name in ("errors.png", "forces.png", "snapshots.png"):
        assert Image.open(folder / name).format == "PNG"
    assert (folder / "NOTES.txt").read_text() == "mine"
    assert not [p for p in folder.iterdir() if p.name.startswith(".closedchain-")]  # no temporary folder left


def test_plot_never_replaces_a_figure_closedchain_did_not_write(copy_of):
    folder = copy_of()
    manifest = read_manifest(folder)
    manifest["entries"].remove("snapshots.png")  # as if the user had put their own snapshots.png there
    (folder / MANIFEST).write_text(json.dumps(manifest))
    (folder / "snapshots.png").write_text("mine")
    before = _listing(folder)
    result = runner.invoke(app, ["plot", str(folder)])
    assert result.exit_code == 2 and "snapshots.png: exists and closedchain did not write it" in result.output
    assert _listing(folder) == before and (folder / "snapshots.png").read_text() == "mine"


def test_plot_into_another_folder(run_dir, tmp_path):
    out = tmp_path / "figures"
    assert runner.invoke(app, ["plot", str(run_dir), "--out", str(out)]).exit_code == 0
    assert sorted(read_manifest(out)["entries"]) == ["errors.png", "forces.png", "snapshots.png"]
    again = runner.invoke(app, ["plot", str(run_dir), "--out", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.output
    assert runner.invoke(app, ["plot", str(run_dir), "--out", str(out), "--overwrite"]).exit_code == 0


def test_animate_writes_a_gif_into_the_run_folder_and_lists_it(copy_of):
    folder = copy_of()
    result = runner.invoke(app, ["animate", str(folder), "-q"])
    assert result.exit_code == 0, result.output
    gif = Image.open(folder / "animation.gif")
    # the whole run at 25 frames per second: t = 0, 0.04, 0.08 s
    assert gif.format == "GIF" and gif.n_frames == 3 and gif.size == (600, 600)
    assert "animation.gif" in read_manifest(folder)["entries"]
    assert runner.invoke(app, ["animate", str(folder), "-q"]).exit_code == 0  # closedchain's own file: replaced


def test_animate_refuses_a_file_it_did_not_write_and_bad_formats(run_dir, tmp_path, monkeypatch):
    mine = tmp_path / "mine.gif"
    mine.write_text("mine")
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(mine), "-q"])
    assert result.exit_code == 2 and "closedchain did not write it" in result.output and mine.read_text() == "mine"
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(tmp_path / "a.mp4"), "--format", "gif"])
    assert result.exit_code == 2 and "does not match" in result.output
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(tmp_path / "a.avi")])
    assert result.exit_code == 2 and "must end in .gif or .mp4" in result.output
    result = runner.invoke(app, ["animate", str(run_dir), "--format", "webm"])
    assert result.exit_code == 2 and "allowed are gif and mp4" in result.output
    from matplotlib.animation import writers

    monkeypatch.setattr(writers, "is_available", lambda name: False)
    before = _listing(run_dir)
    result = runner.invoke(app, ["animate", str(run_dir), "--format", "mp4"])
    assert result.exit_code == 2 and "needs ffmpeg" in result.output and "--format gif" in result.output
    assert _listing(run_dir) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine.gif"]


def test_animate_writes_an_mp4_where_ffmpeg_is_installed(run_dir, tmp_path):
    from matplotlib.animation import writers

    if not writers.is_available("ffmpeg"):
        pytest.skip("ffmpeg is not installed")
    out = tmp_path / "run.mp4"
    result = runner.invoke(app, ["animate", str(run_dir), "--out", str(out), "-q"])
    assert result.exit_code == 0, result.output
    assert out.stat().st_size > 0


def test_a_coarser_record_comes_back_and_replays_where_it_holds_each_intervals_start(tmp_path, system_of):
    """record_every = 5 keeps the first plant step of every 10 ms interval (10 steps), so the torque history is
    whole and the replay exact; record_every = 3 does not, and replay says which values would."""
    folder = _run(tmp_path / "r5", "paper", *SHORT, "--set", "simulation.record_every=5")
    run = load_run(folder)
    fresh = run_system(system_of("paper", "simulation.duration=0.1", "simulation.record_every=5"))
    assert run.result.t.shape == (21,)  # t = 0, 5, ..., 100 ms
    np.testing.assert_array_equal(run.result.rec.z, fresh.rec.z)
    np.testing.assert_array_equal(run.torque_history(), fresh.tau_history)
    result = runner.invoke(app, ["replay", str(folder), "-q"])
    assert result.exit_code == 0 and "max |difference| in q and object pose = 0" in result.output, result.output

    folder = _run(tmp_path / "r3", "paper", *SHORT, "--set", "simulation.record_every=3")
    before = _listing(folder)
    result = runner.invoke(app, ["replay", str(folder), "-q"])
    assert result.exit_code == 2 and "record_every = 3" in result.output and "(1, 2, 5, 10)" in result.output
    assert _listing(folder) == before
    assert runner.invoke(app, ["plot", str(folder)]).exit_code == 0  # the figures need no torque history
