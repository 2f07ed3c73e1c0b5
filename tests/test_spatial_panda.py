"""Real arms from the example-robot-data package (the optional extra ``robots``): the Franka Panda and the UR5.

Independent engine: Pinocchio (a test extra) reads the same URDF files of the installed package. For the Panda it
keeps the two finger joints, which Pinocchio's ``buildReducedModel`` locks at zero by its own merge; our loader
locks them (they hang below the tip link ``panda_hand``) and merges their links into the last arm link. M, h, the
inverse dynamics, the grasp frame, its Jacobian and Jdot qd must agree at random states under a tilted gravity.
Facts of the file: the Panda's last arm link weighs what link 7, the hand and the two fingers weigh together.
End to end: ``closedchain run spatial-panda`` holds its grasp with small tracking errors, and where the package is
missing (simulated: ``importlib.metadata`` does not find it) an arm naming it is refused by field, exit code 2, no
files, and ``closedchain list`` marks the scenario as needing the extra.

Tolerances: the engine comparison is an exact double-precision computation of sums of some tens of O(1) terms
(see tests/test_spatial_arm.py), bound 1e-10 relative to the compared quantity's norm, the bound asked of the layer.
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import math
from pathlib import Path

import numpy as np
import pytest
from physics_models import arm_states, assert_arm_equals_pinocchio
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.scenario import ScenarioError, builtin_names
from closedchain.spatial import UrdfError, build_arms, load_urdf
from closedchain.spatial.scenario import missing_extra, urdf_path
from closedchain.spatial.urdf import ROBOT_DATA, ROBOT_DATA_FILES, robot_data_distribution, robot_data_path

ENGINE_RTOL = 1e-10
"""Agreement with Pinocchio, relative to the compared quantity's norm (see above)."""
GRAVITY = np.array([0.9, -1.3, -9.6])
"""A tilted gravity vector [m/s^2] (no symmetry)."""
PANDA = ("panda", "panda_link0", "panda_hand")
UR5 = ("ur5", "base_link", "tool0")
FINGERS = ("panda_finger_joint1", "panda_finger_joint2")

installed = pytest.mark.skipif(robot_data_distribution() is None,
                               reason=f"{ROBOT_DATA} is not installed (pip install 'closedchain[robots]')")
runner = CliRunner()


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture
def without_robot_data(monkeypatch):
    """importlib.metadata finds no example-robot-data, as where the extra is not installed."""
    real = importlib.metadata.distribution

    def distribution(name):
        if name == ROBOT_DATA:
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "distribution", distribution)


# --- the files ------------------------------------------------------------------------------------------------------


@installed
@pytest.mark.parametrize("name", sorted(ROBOT_DATA_FILES))
def test_short_names_resolve_to_the_installed_packages_files(name):
    path = robot_data_path(name)
    dist = robot_data_distribution()
    assert path.is_file() and path.suffix == ".urdf"
    assert path.as_posix().endswith(ROBOT_DATA_FILES[name])
    # a file the distribution itself lists, not a guess at a site-packages layout
    assert any(path == dist.locate_file(f) for f in dist.files)
    assert urdf_path(f"{ROBOT_DATA}:{name}") == path
    # a file of the robots folder by its path there
    assert robot_data_path(ROBOT_DATA_FILES[name]) == path


@installed
def test_an_unknown_robot_is_refused_with_the_names():
    with pytest.raises(ValueError) as info:
        robot_data_path("franka")
    assert "franka" in str(info.value) and "'panda'" in str(info.value) and "'ur5'" in str(info.value)


# --- Pinocchio ------------------------------------------------------------------------------------------------------


@installed
@pytest.mark.parametrize(("name", "base", "tip"), [PANDA, UR5], ids=["panda", "ur5"])
def test_mass_matrix_bias_and_grasp_terms_equal_pinocchio(name, base, tip):
    pin = pytest.importorskip("pinocchio")
    path = robot_data_path(name)
    arms = build_arms([load_urdf(path, base, tip)], GRAVITY)
    model = pin.buildModelFromUrdf(str(path))
    if name == "panda":
        assert model.nv == 9  # Pinocchio keeps the fingers: lock them at zero, merged its own way
        locked = [model.getJointId(j) for j in FINGERS]
        model = pin.buildReducedModel(model, locked, pin.neutral(model))
    assert arms.nq == (7 if name == "panda" else 6)
    assert_arm_equals_pinocchio(pin, model, arms, GRAVITY, tip, arm_states(np.random.default_rng(51), arms, 6),
                                ENGINE_RTOL, name)


# --- the loader on the real files -----------------------------------------------------------------------------------


@installed
def test_the_pandas_fingers_are_locked_into_its_last_link():
    spec = load_urdf(robot_data_path("panda"), "panda_link0", "panda_hand")
    assert [j.name for j in spec.joints] == [f"panda_joint{k}" for k in range(1, 8)]
    # link 7 (0.735522 kg), the hand (0.73 kg) and the two fingers (0.015 kg each), as the file gives them
    assert math.isclose(spec.links[-1].mass, 0.735522 + 0.73 + 2 * 0.015, rel_tol=1e-15)
    # the hand frame: 0.107 m along link 7's z (the flange), turned -45 degrees about it
    np.testing.assert_allclose(spec.grasp_position, [0.0, 0.0, 0.107], atol=1e-15)
    c, s = math.cos(-math.pi / 4), math.sin(-math.pi / 4)
    np.testing.assert_allclose(spec.grasp_rotation, [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)


@installed
@pytest.mark.parametrize(("tip", "words"), [
    # the fingers hang off the hand, which is on the chain to the tool centre point: not below the tip
    ("panda_hand_tcp", ["joint 'panda_finger_joint1'", "branches off", "with tip link 'panda_hand', this one would be"]),
    # a chain into a finger: its mimic joint is on the chain
    ("panda_rightfinger", ["joint 'panda_finger_joint2'", "mimic"]),
], ids=["tcp", "mimic-on-chain"])
def test_movable_joints_that_are_not_below_the_tip_are_refused(tip, words):
    path = robot_data_path("panda")
    with pytest.raises(UrdfError) as info:
        load_urdf(path, "panda_link0", tip)
    assert str(path) in str(info.value)
    for word in words:
        assert word in str(info.value), (word, str(info.value))


@installed
def test_a_locked_joint_must_allow_its_zero_position(tmp_path):
    text = robot_data_path("panda").read_text()
    old = '<limit effort="100" lower="0.0" upper="0.04" velocity="0.2"/>'
    assert text.count(old) == 2
    path = tmp_path / "panda.urdf"
    path.write_text(text.replace(old, old.replace('lower="0.0"', 'lower="0.01"'), 1))
    with pytest.raises(UrdfError) as info:
        load_urdf(path, "panda_link0", "panda_hand")
    assert "joint 'panda_finger_joint1'" in str(info.value) and "excludes zero" in str(info.value)


# --- the scenario ---------------------------------------------------------------------------------------------------


@installed
def test_spatial_panda_runs_from_the_command_line_and_holds(tmp_path):
    assert "spatial-panda" in builtin_names("spatial")
    system = compile_scenario(load_scenario("spatial-panda"))
    assert system.chain.nq == 14 and np.all(system.controller.kp_null > 0.0)  # two 7-joint arms, posture task on
    out = tmp_path / "run"
    done = _invoke("run", "spatial-panda", "--set", "simulation.duration=0.5", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "contact held: yes" in done.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"] and metrics["contact_held"] and not metrics["events"]
    # measured over these 0.5 s: 0.065 mm, 0.135 mrad (the whole 2 s: 0.090 mm, 0.30 mrad); bounds a few times
    # that, far below the half model's 25 mm and 21 mrad
    assert metrics["max_position_error"] < 5e-4 and metrics["max_orientation_error"] < 2e-3
    # the squeeze of 10 along the internal basis is kept within a few newtons (measured 0.45 N)
    assert metrics["max_abs_internal_force_error"] < 3.0
    assert metrics["max_constraint_residual"] < 1e-6  # simulation.residual_tol
    # the joints stay inside the Panda's limits, which the plant does not enforce (measured: 0.37 rad inside)
    spec = load_urdf(robot_data_path("panda"), "panda_link0", "panda_hand")
    lower, upper = (np.tile([getattr(j, side) for j in spec.joints], 2) for side in ("lower", "upper"))
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    q = np.array([[float(r[f"q_{a}_{j}"]) for a in (1, 2) for j in range(1, 8)] for r in rows])
    assert np.all(q > lower) and np.all(q < upper)


@installed
def test_a_scenario_file_elsewhere_names_the_robot_not_a_file_beside_it(tmp_path):
    text = (Path(__file__).parent.parent / "src/closedchain/scenarios/spatial-panda.toml").read_text()
    (tmp_path / "mine.toml").write_text(text.replace('name = "spatial-panda"', 'name = "mine"'))
    scenario = load_scenario(str(tmp_path / "mine.toml"))
    assert [arm.urdf for arm in scenario.arms] == ["example-robot-data:panda"] * 2
    assert compile_scenario(scenario).chain.nq == 14


def test_without_the_package_an_arm_naming_it_is_refused_by_field(tmp_path, without_robot_data):
    assert robot_data_distribution() is None
    with pytest.raises(ScenarioError) as info:
        compile_scenario(load_scenario("spatial-panda"))
    message = str(info.value)
    for word in ("arms[0].urdf", "example-robot-data:panda", "not installed", "closedchain[robots]"):
        assert word in message, (word, message)
    out = tmp_path / "run"
    done = _invoke("run", "spatial-panda", "--out", str(out))
    assert done.exit_code == 2 and "arms[0].urdf" in done.output and "robots" in done.output, done.output
    assert not out.exists()


def _panda_entry() -> str:
    """The spatial-panda entry of `closedchain list`, whitespace (and so line wrapping) normalised."""
    done = _invoke("list")
    assert done.exit_code == 0, done.output
    text = " ".join(done.output.split())
    start = text.index("spatial-panda")
    return text[start : text.index("squeezing it", start)]


def test_list_marks_the_scenario_as_needing_the_extra_where_it_is_missing(without_robot_data):
    entry = _panda_entry()
    assert "(spatial)" in entry and "needs the robots extra" in entry and "closedchain[robots]" in entry, entry
    assert missing_extra({"kind": "spatial", "arms": [{"urdf": "cc6"}]}) is None  # a shipped robot needs nothing


@installed
def test_list_does_not_mark_it_where_the_extra_is_installed():
    entry = _panda_entry()
    assert "(spatial)" in entry and "needs" not in entry, entry
