"""Spatial run folders as first-class outputs: `replay` reruns one from its own files bit for bit, `plot` redraws its
figures from it, `run --nn-weights` starts a spatial net from a file, `train` draws learning_curve.png, and
`compare-plants --study` runs the plant study on the welds (docs/spatial.md, "Spatial run folders: replay, plot, ...").

The runs are 0.3 s of spatial-two-arm (two cc6 arms holding a box), most with the paper's half model under the
neural compensator, so that the net learns something and its weights matter.
"""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.compare import SPATIAL_STUDY_COLUMNS, STUDY_SUBSTEPS, STUDY_TIME_CONSTANTS, compare_plants, summarize
from closedchain.nn import load_weights
from closedchain.output import MANIFEST
from closedchain.report_figures import plot_learning_curve
from closedchain.rundir import read_trajectory
from closedchain.spatial.output import FIGURES, load_spatial_run

runner = CliRunner()
NN = "controller.type='spatial_computed_torque_nn'"
HALF = "controller.est_scale=0.5"
SHORT = "simulation.duration=0.3"


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _run(out, *overrides: str):
    sets = [a for o in (SHORT, *overrides) for a in ("--set", o)]
    done = _invoke("run", "spatial-two-arm", *sets, "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    """Two spatial run folders: the law alone ("law") and the half model under the net ("nn")."""
    root = tmp_path_factory.mktemp("spatial-folders")
    return {"law": _run(root / "law"), "nn": _run(root / "nn", HALF, NN)}


def _metrics(folder):
    m = json.loads((folder / "metrics.json").read_text())
    m.pop("wall_time_s")
    return m


# --- replay ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["law", "nn"])
def test_replay_reruns_the_folder_bit_for_bit(folders, tmp_path, kind):
    folder = folders[kind]
    out = tmp_path / "replay"
    done = _invoke("replay", str(folder), "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "bit for bit the same" in done.output and "= 0;" in done.output, done.output
    # every column of every row, to the last bit (the files hold float64 exactly: 17 digits)
    assert (out / "trajectory.csv").read_bytes() == (folder / "trajectory.csv").read_bytes()
    assert _metrics(out) == _metrics(folder)
    if kind == "nn":  # the net started from the folder's start weights and learned the same
        for name in ("nn_weights_initial.npz", "nn_weights.npz"):
            mine, theirs = load_weights(out / name)[0], load_weights(folder / name)[0]
            assert np.array_equal(mine.W1, theirs.W1) and np.array_equal(mine.W2, theirs.W2)
        end, start = load_weights(folder / "nn_weights.npz")[0], load_weights(folder / "nn_weights_initial.npz")[0]
        assert not np.array_equal(end.W2, start.W2)  # it did learn: the start weights are what the replay needs


def test_replay_detects_a_trajectory_changed_in_its_last_bit(folders, tmp_path):
    folder = tmp_path / "tampered"
    shutil.copytree(folders["nn"], folder)
    names, data = read_trajectory(folder / "trajectory.csv")
    column, row = names.index("q_2_3"), 117
    data[row, column] = np.nextafter(data[row, column], np.inf)  # one ulp: the reader's checks cannot see it
    header = ",".join(names)
    np.savetxt(folder / "trajectory.csv", data, delimiter=",", header=header, comments="", fmt="%.17g")
    load_spatial_run(folder)  # still a valid folder
    done = _invoke("replay", str(folder), "-q")
    assert done.exit_code == 1, done.output
    assert "NOT the same" in done.output and "differs in 1 column (q_2_3)" in done.output, done.output
    # the replay's own folder is the clean rerun: it matches the original, not the tampered file
    assert (folder / "replay" / "trajectory.csv").read_bytes() == (folders["nn"] / "trajectory.csv").read_bytes()


# --- plot ------------------------------------------------------------------------------------------------------------


def test_plot_redraws_the_runs_figures_from_the_folder(folders, tmp_path):
    folder = folders["nn"]
    written = sorted(p.name for p in folder.glob("*.png"))
    assert written == sorted(FIGURES.values())  # two arms: the internal wrenches' figure too
    out = tmp_path / "figures"
    done = _invoke("plot", str(folder), "--out", str(out))
    assert done.exit_code == 0, done.output
    assert sorted(p.name for p in out.glob("*.png")) == written
    for name in written:  # the same numbers drawn the same way: the same image, byte for byte
        assert (out / name).read_bytes() == (folder / name).read_bytes(), name
    # in place: the run's own figures are replaced by the same ones
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    for name in written:
        (copy / name).unlink()
    assert _invoke("plot", str(copy)).exit_code == 0
    assert all((copy / name).read_bytes() == (folder / name).read_bytes() for name in written)


# --- run --nn-weights ------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """`closedchain train` of the half model over two trials of 0.3 s."""
    out = tmp_path_factory.mktemp("spatial-train") / "train"
    done = _invoke("train", "spatial-two-arm", "--set", HALF, "--set", SHORT, "--trials", "2", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    return out


def test_nn_weights_start_the_spatial_net_from_the_file(folders, trained, tmp_path):
    weights = folders["nn"] / "nn_weights.npz"  # what the net learned over one run of the half model
    out = tmp_path / "from-file"
    done = _invoke("run", "spatial-two-arm", "--set", SHORT, "--set", HALF, "--set", NN, "--nn-weights", str(weights),
                   "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    start, given = load_weights(out / "nn_weights_initial.npz")[0], load_weights(weights)[0]
    assert np.array_equal(start.W1, given.W1) and np.array_equal(start.W2, given.W2)
    assert not np.array_equal(start.W2, load_weights(folders["nn"] / "nn_weights_initial.npz")[0].W2)
    # training's first trial is that run, and its second starts from what the first learned: the same run as ours
    assert (trained / "trial-1" / "trajectory.csv").read_bytes() == (folders["nn"] / "trajectory.csv").read_bytes()
    assert (trained / "trial-2" / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()
    # the net that starts trained corrects the half model's position error from the start (7.2 mm -> 2.0 mm)
    assert _metrics(out)["max_position_error"] < 0.5 * _metrics(folders["nn"])["max_position_error"]


# --- train: learning_curve.png ---------------------------------------------------------------------------------------


def test_train_draws_the_learning_curve_of_the_spatial_metrics(trained):
    out = trained
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "learning_curve.png" in json.loads((out / MANIFEST).read_text())["entries"]
    with open(out / "learning_curve.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    curve = {key: np.array([float(r[key]) for r in rows]) for key in rows[0]}
    fig = plot_learning_curve(curve)
    lengths, angles = fig.axes[:2]
    # the object position x, y, z in mm; the rotation vector in mrad; max and RMS per coordinate; no paper level
    assert len(lengths.lines) == 6 and len(angles.lines) == 6
    for ax, names in ((lengths, ("x", "y", "z")), (angles, ("rx", "ry", "rz"))):
        for line, (kind, name) in zip(ax.lines, [(k, n) for n in names for k in ("max", "rms")], strict=True):
            np.testing.assert_array_equal(line.get_ydata(), 1e3 * curve[f"{kind}_{name}"])
    # trial folders without figures get them from `plot`: the set the last trial drew
    first = out / "trial-1"
    assert not list(first.glob("*.png"))
    assert _invoke("plot", str(first)).exit_code == 0
    assert sorted(p.name for p in first.glob("*.png")) == sorted(p.name for p in (out / "trial-2").glob("*.png"))


# --- compare-plants --study ------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:invalid value encountered in matmul")  # the diverged settings' last states
def test_the_plant_study_on_the_welds(tmp_path):
    out = tmp_path / "study"
    done = _invoke("compare-plants", "spatial-two-arm", "--study", "--set", SHORT, "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert sorted(p.name for p in out.iterdir() if p.name != MANIFEST) == ["study.csv", "study.png"]
    with open(out / "study.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert tuple(reader.fieldnames) == SPATIAL_STUDY_COLUMNS
        rows = [{k: (v == "True") if v in ("True", "False") else float(v) for k, v in r.items()} for r in reader]
    assert [(r["time_constant_s"], r["substeps"]) for r in rows] == [
        (tau, n) for tau in STUDY_TIME_CONSTANTS for n in STUDY_SUBSTEPS]
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    kp = float(system.controller.kp[0])
    for r in rows:
        ratio = r["mujoco_timestep_s"] / r["time_constant_s"]
        if ratio <= 1.0:  # RK4 follows the weld's critical damping: MuJoCo stays within the weld-softness bound
            assert r["completed"] and r["within_bound"], r
            # the bound is the largest miss times 1/K_p (critically damped default gains; a numerical integral)
            assert r["position_bound"] == pytest.approx(r["weld_miss_translation"] / kp, rel=1e-3)
        if ratio >= 5.0:  # far past RK4's stability limit on the stiff weld: MuJoCo diverges, the run ends early
            assert not r["completed"] and not r["within_bound"], r
    # at the finest step the welds' stretch sets the difference: it grows about as the time constant squared
    finest = {r["time_constant_s"]: r["max_position_difference"] for r in rows if r["substeps"] == max(STUDY_SUBSTEPS)}
    assert finest[5e-4] < finest[1e-3] < finest[2e-3]
    assert finest[2e-3] > 8.0 * finest[5e-4]  # (2 ms / 0.5 ms)^2 = 16; measured about 13
    # the row at compare-plants' own settings (0.2 ms welds, 10 MuJoCo steps per plant step) is its closed loop
    closed = summarize(compare_plants("spatial-two-arm", [SHORT])[0])["closed_loop"]
    default = next(r for r in rows if r["time_constant_s"] == 2e-4 and r["substeps"] == 10)
    assert default["max_position_difference"] == closed["max_position_difference"]
    assert default["max_angle_difference"] == closed["max_angle_difference"]


# --- bad input -------------------------------------------------------------------------------------------------------


def _foreign(folder, name="notes.txt"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text("mine")
    return folder


@pytest.mark.parametrize("case", ["missing column", "missing start weights", "replay out", "plot out", "plain law",
                                  "missing weights", "study field", "study out"])
def test_bad_input_is_refused_by_name_with_exit_2_and_no_files(folders, tmp_path, case):
    folder = tmp_path / "run"
    shutil.copytree(folders["nn"], folder)
    out = tmp_path / "out"
    if case == "missing column":
        names, data = read_trajectory(folder / "trajectory.csv")
        keep = [k for k, n in enumerate(names) if n != "lam_2_fz"]
        np.savetxt(folder / "trajectory.csv", data[:, keep], delimiter=",", header=",".join(names[k] for k in keep),
                   comments="", fmt="%.17g")
        args, words = ["replay", str(folder), "--out", str(out)], "lam_2_fz"
    elif case == "missing start weights":  # the file the folder's scenario.toml names for the net's start
        (folder / "nn_weights_initial.npz").unlink()
        args, words = ["replay", str(folder), "--out", str(out)], "nn_weights_initial.npz"
    elif case == "replay out":
        args, words = ["replay", str(folder), "--out", str(_foreign(out))], "--out"
    elif case == "plot out":
        args, words = ["plot", str(folder), "--out", str(_foreign(out, "task_errors.png"))], "--out"
    elif case == "plain law":
        args = ["run", "spatial-two-arm", "--nn-weights", str(folder / "nn_weights.npz"), "--out", str(out)]
        words = "has none"
    elif case == "missing weights":
        args = ["run", "spatial-two-arm", "--set", NN, "--nn-weights", str(tmp_path / "none.npz"), "--out", str(out)]
        words = "controller.nn.weights"
    elif case == "study field":
        args, words = ["compare-plants", "spatial-two-arm", "--study", "--set", "mujoco.substeps=5", "--out",
                       str(out)], "mujoco"
    else:
        args, words = ["compare-plants", "spatial-two-arm", "--study", "--out", str(_foreign(out))], "--out"
    foreign = sorted(p.name for p in out.rglob("*")) if out.exists() else None
    before = sorted(p.name for p in folder.rglob("*"))
    done = _invoke(*args)
    assert done.exit_code == 2 and words in done.output, done.output
    if foreign is None:
        assert not out.exists()
    else:  # the user's folder is left as it was
        assert sorted(p.name for p in out.rglob("*")) == foreign and (out / foreign[0]).read_text() == "mine"
    assert sorted(p.name for p in folder.rglob("*")) == before  # no replay folder, no figure
