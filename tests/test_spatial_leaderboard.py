"""compare-controllers for spatial scenarios: the spatial controllers on the fixed suite of variations, one
leaderboard whose numbers are those of the kept run folders."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.leaderboard import EST_SCALES, MASS_FACTORS, POSITION_GOAL_M, SPATIAL_ENTRIES, variations
from closedchain.spatial.controllers import SPATIAL_CONTROLLERS, SPATIAL_LEARNERS

runner = CliRunner()
NAME = "spatial-two-arm"
SHORT = "simulation.duration=0.2"
SUITE = ["nominal", *[f"est-{s:g}" for s in EST_SCALES], *[f"mass-x{f:g}" for f in MASS_FACTORS], "noise", "delay"]


def test_every_entry_is_a_spatial_controller_and_learns_as_its_registry_says():
    for name, entry in SPATIAL_ENTRIES.items():
        assert entry.kind in SPATIAL_CONTROLLERS, name
        assert entry.learns == (entry.kind in SPATIAL_LEARNERS.values()), name
        load_scenario(NAME, list(entry.overrides))  # settings a spatial scenario has
    assert SPATIAL_ENTRIES["nn"].learns and not SPATIAL_ENTRIES["computed_torque"].learns
    assert load_scenario(NAME, list(SPATIAL_ENTRIES["hold_aware"].overrides)).controller.hold == "midpoint"


def test_the_suite_varies_the_spatial_model_and_plant():
    suite = variations(NAME, [SHORT])
    assert list(suite) == SUITE and suite["nominal"] == []
    nominal = compile_scenario(load_scenario(NAME, [SHORT]))
    m0, I0 = nominal.chain.obj_mass, nominal.chain.obj_inertia
    for s in EST_SCALES:  # every inertial parameter of the model at s of the plant's
        model = compile_scenario(load_scenario(NAME, [SHORT, *suite[f"est-{s:g}"]])).controller.model
        assert model.obj_mass == pytest.approx(s * m0, rel=1e-15)
        np.testing.assert_allclose(model.arms.link_mass, s * nominal.chain.arms.link_mass, rtol=1e-15)
    for f in MASS_FACTORS:  # the plant's object mass and inertia change, the model keeps the nominal one
        system = compile_scenario(load_scenario(NAME, [SHORT, *suite[f"mass-x{f:g}"]]))
        assert system.chain.obj_mass == pytest.approx(f * m0, rel=1e-15)
        np.testing.assert_allclose(system.chain.obj_inertia, f * I0, rtol=1e-14)
        assert system.controller.model.obj_mass == pytest.approx(m0, rel=1e-15)
        np.testing.assert_allclose(system.controller.model.obj_inertia, I0, rtol=1e-14)
        np.testing.assert_array_equal(system.controller.model.arms.link_mass, nominal.chain.arms.link_mass)
    noise = compile_scenario(load_scenario(NAME, [SHORT, *suite["noise"]])).sensing
    assert noise.z_noise.shape[0] > 0 and noise.zd_noise.shape[0] > 0 and noise.lam_noise.shape[0] > 0
    assert compile_scenario(load_scenario(NAME, [SHORT, *suite["delay"]])).sensing.delay


def test_the_model_keeps_its_object_under_a_half_model_too():
    # est_scale 0.5: the mass variation's model object is half the nominal plant's, whatever the plant's becomes
    suite = variations(NAME, [SHORT, "controller.est_scale=0.5"])
    system = compile_scenario(load_scenario(NAME, [SHORT, "controller.est_scale=0.5", *suite["mass-x1.3"]]))
    assert system.controller.model.obj_mass == pytest.approx(0.5 * 1.5, rel=1e-15)
    assert system.chain.obj_mass == pytest.approx(1.3 * 1.5, rel=1e-15)


@pytest.fixture(scope="module")
def board(tmp_path_factory):
    out = tmp_path_factory.mktemp("spatial-lb") / "lb"
    done = runner.invoke(app, ["compare-controllers", NAME, "--controllers", "computed_torque,nn", "--trials", "2",
                               "--set", SHORT, "--out", str(out), "-q"], catch_exceptions=False)
    assert done.exit_code == 0, done.output
    with open(out / "leaderboard.csv", encoding="utf-8") as f:
        return out, list(csv.DictReader(f))


def test_cli_writes_the_leaderboard_and_each_rows_run(board):
    out, table = board
    assert list(table[0])[:3] == ["controller", "variation", "trials"]
    # the metrics under the names of a spatial sweep's runs.csv, then the leaderboard's own two
    assert {"max_abs_error_x", "max_abs_error_rz", "rms_error_z", "max_position_error", "max_orientation_error",
            "max_abs_internal_force_error", "max_constraint_residual", "contact_held", "completed",
            "trials_to_1mm", "us_per_control_step"} <= set(table[0])
    assert "min_friction_margin" not in table[0]  # a planar column: welds have no friction cone
    assert [(r["controller"], r["variation"]) for r in table] == [(c, v) for c in ("computed_torque", "nn")
                                                                  for v in SUITE]
    for row in table:
        assert row["trials"] == ("2" if SPATIAL_ENTRIES[row["controller"]].learns else "1")
        folder = out / "runs" / row["controller"] / row["variation"]
        metrics = json.loads((folder / "metrics.json").read_text())
        for key in ("max_position_error", "max_orientation_error", "max_abs_internal_force_error",
                    "max_constraint_residual", "t_end"):
            assert float(row[key]) == metrics[key], key
        for coord in ("x", "y", "z", "rx", "ry", "rz"):
            assert float(row[f"max_abs_error_{coord}"]) == metrics["max_abs_error"][coord]
            assert float(row[f"rms_error_{coord}"]) == metrics["rms_error"][coord]
        assert row["contact_held"] == str(metrics["contact_held"]) and row["completed"] == str(metrics["completed"])
        assert float(row["us_per_control_step"]) > 0.0
        if row["trials"] == "1":  # one trial: trials_to_1mm is 1 exactly when it is within 1 mm
            assert row["trials_to_1mm"] == ("1" if metrics["max_position_error"] <= POSITION_GOAL_M else "")
        assert (folder / "trajectory.csv").is_file() and (folder / "scenario.toml").is_file()
    # the net's kept run folder holds the weights its last trial started from and ended with
    assert (out / "runs" / "nn" / "nominal" / "nn_weights_initial.npz").is_file()
    md = (out / "leaderboard.md").read_text()
    assert all(f"## {v}" in md for v in SUITE) and "max orientation error [mrad]" in md
    assert (out / "leaderboard.png").stat().st_size > 0
    described = json.loads((out / "controllers.json").read_text())
    assert described["nn"]["learns"] and "controller.type='spatial_computed_torque_nn'" in described["nn"]["overrides"]


def test_model_error_hurts_and_the_net_learns_it_back(board):
    _, table = board
    err = {(r["controller"], r["variation"]): float(r["max_position_error"]) for r in table}
    for name in ("computed_torque", "nn"):
        errors = [err[(name, f"est-{s:g}")] for s in EST_SCALES]
        assert errors[0] > errors[1] > errors[2] > err[(name, "nominal")]
        assert err[(name, "delay")] > err[(name, "nominal")]  # torques a sample late track worse
    # over two trials the compensator takes back part of the half model's error
    assert err[("nn", "est-0.5")] < err[("computed_torque", "est-0.5")]
    assert all(r["contact_held"] == "True" for r in table)


@pytest.mark.parametrize("args, words", [
    (["--controllers", "hold_aware_nn"], ["'hold_aware_nn'", "computed_torque", "nn", "spatial"]),
    (["--controllers", ""], ["empty list"]),
    (["--trials", "0"], ["--trials"]),
    (["--set", "sensing.object_angle_noise=-1.0"], ["sensing.object_angle_noise"]),
    (["--set", "sensing.attitude_noise=0.1"], ["attitude_noise"]),
    (["--set", "controller.estimate.object_inertia=[1.0, 1.0, 5.0]"], ["controller.estimate"]),
])
def test_bad_input_is_refused_by_name_with_no_files(tmp_path, args, words):
    out = tmp_path / "x"
    done = runner.invoke(app, ["compare-controllers", NAME, *args, "--set", SHORT, "--out", str(out)])
    assert done.exit_code == 2, done.output
    for word in words:
        assert word in done.output, (word, done.output)
    assert not out.exists()
