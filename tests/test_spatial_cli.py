"""Spatial scenarios from the command line: `closedchain run spatial-two-arm` writes a run folder whose metrics
are the loop's; a bad URDF or a wrong field is refused by name with exit code 2 and no files; commands that take
only planar scenarios say so."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import builtin_names, compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.scenario import ScenarioError
from closedchain.spatial import robots
from closedchain.spatial.chain import pose_of
from closedchain.spatial.run import simulate_spatial

runner = CliRunner()
SHORT = "simulation.duration=0.2"


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_spatial_two_arm_is_a_built_in_that_starts_on_its_path_with_closed_welds():
    assert "spatial-two-arm" in builtin_names("spatial") and "spatial-two-arm" not in builtin_names()
    system = compile_scenario(load_scenario("spatial-two-arm"))
    p, R = pose_of(system.chain, system.x0)
    p_d, R_d, v_d, w_d, _, _ = system.controller.traj.evaluate(0.0)
    assert np.allclose(p, p_d, atol=1e-12) and np.allclose(R, R_d, atol=1e-12)
    nq = system.chain.nq
    assert np.allclose(system.nu0[nq : nq + 3], v_d, atol=1e-9) and np.allclose(system.nu0[nq + 3 :], w_d, atol=1e-9)
    # the controller's model is the plant's unless est_scale says otherwise
    half = compile_scenario(load_scenario("spatial-two-arm", ["controller.est_scale=0.5"]))
    assert half.controller.model.obj_mass == 0.5 * half.chain.obj_mass
    assert np.array_equal(half.controller.model.arms.link_mass, 0.5 * half.chain.arms.link_mass)


def test_run_writes_a_folder_whose_metrics_are_the_loops(tmp_path):
    out = tmp_path / "run"
    done = _invoke("run", "spatial-two-arm", "--set", SHORT, "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "max |e_p|" in done.output and "contact held: yes" in done.output
    metrics = json.loads((out / "metrics.json").read_text())
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    again = simulate_spatial(system.chain, system.controller, system.x0, system.nu0, system.settings).metrics()
    metrics.pop("wall_time_s"), again.pop("wall_time_s")
    assert metrics == json.loads(json.dumps(again))
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == system.settings.n_steps + 1
    e = np.array([[float(r[f"e_{n}"]) for n in ("x", "y", "z")] for r in rows])
    assert math.isclose(float(np.max(np.abs(e))), metrics["max_position_error"], rel_tol=1e-12)
    for name in ("task_errors.png", "internal_wrenches.png", "snapshots.png", "scenario.toml"):
        assert (out / name).is_file(), name
    # the folder reruns: its scenario.toml is the resolved scenario
    again_out = tmp_path / "rerun"
    assert _invoke("run", str(out / "scenario.toml"), "--out", str(again_out), "-q").exit_code == 0
    rerun = json.loads((again_out / "metrics.json").read_text())
    assert rerun["max_abs_error"] == json.loads((out / "metrics.json").read_text())["max_abs_error"]


def _scenario_with_urdf(tmp_path: Path, urdf_text: str) -> Path:
    (tmp_path / "arm.urdf").write_text(urdf_text)
    base = (robots.path("cc6").read_text())
    (tmp_path / "good.urdf").write_text(base)
    text = (Path(__file__).parent.parent / "src/closedchain/scenarios/spatial-two-arm.toml").read_text()
    text = text.replace('urdf = "cc6"', 'urdf = "good.urdf"', 1).replace('urdf = "cc6"', 'urdf = "arm.urdf"', 1)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def _cc6_with(old: str, new: str) -> str:
    text = robots.path("cc6").read_text()
    assert old in text, old
    return text.replace(old, new, 1)


@pytest.mark.parametrize("change, words", [
    (('<inertia ixx="0.046225" ixy="0" ixz="0" iyy="0.046225" iyz="0" izz="0.00605"/>', ""), "inertia"),
    (('<joint name="elbow" type="revolute">', '<joint name="elbow" type="planar">'), "planar"),
    (('<link name="tool0"', '<link name="tool1"'), "tool0"),
    (('ixx="0.046225"', 'ixx="-0.046225"'), "inertia"),
])
def test_a_bad_urdf_is_refused_naming_the_element_with_exit_2_and_no_files(tmp_path, change, words):
    scenario = _scenario_with_urdf(tmp_path, _cc6_with(*change))
    out = tmp_path / "out"
    done = _invoke("run", str(scenario), "--out", str(out))
    assert done.exit_code == 2, done.output
    assert "arm.urdf" in done.output and words in done.output
    assert not out.exists()


@pytest.mark.parametrize("override, words", [
    ("arms[0].q0=[0.1, 0.2]", "q0"),
    ("object.mass=true", "object.mass"),
    ("controller.y_d=[1.0]", "y_d"),
    ("arms[0].speed=1.0", "speed"),
    ("simulation.duration=0.215", "whole number"),
    ("object.size=[0.4, 1e308, 0.1]", "object.size"),
])
def test_bad_fields_are_refused_by_name(tmp_path, override, words):
    done = _invoke("run", "spatial-two-arm", "--set", override, "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and words in done.output, done.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", [
    # export-mjcf, compare-plants (and its --study), compare-controllers and the rest take spatial scenarios
    ["table", "spatial-two-arm"],
])
def test_commands_for_planar_scenarios_refuse_a_spatial_one_by_name(tmp_path, command):
    done = _invoke(*command, "--out" if command[0] != "export-mjcf" else "--output", str(tmp_path / "x"))
    assert done.exit_code == 2 and "is spatial" in done.output, done.output
    assert not (tmp_path / "x").exists()


def test_list_names_the_spatial_built_ins():
    done = _invoke("list")
    assert "spatial-two-arm" in done.output and "(spatial)" in done.output and "paper" in done.output


def test_load_scenario_refuses_an_unknown_kind():
    with pytest.raises(ScenarioError, match="kind"):
        from closedchain.scenario import validate

        validate({"kind": "spacial", "name": "x"})
