"""Every built-in scenario runs a short horizon and passes its own sanity checks; scenario handling."""

from __future__ import annotations

import numpy as np
import pytest

from closedchain import ScenarioError, builtin_names, compile_scenario, compute_metrics, load_scenario, run_system
from closedchain.scenario import apply_overrides, raw_scenario

BUILTINS = ["paper", "paper-half-model", "paper-hold-aware", "paper-nn", "paper-passive", "weld-two-arm",
            "rolling-three-arm"]


def test_builtins_listed():
    assert sorted(BUILTINS) == builtin_names()


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_runs_short_horizon(system_of, name):
    system = system_of(name, "simulation.duration=0.1")
    result = run_system(system)
    m = compute_metrics(result)
    assert result.completed
    assert np.all(np.isfinite(result.rec.z))
    # RK4 at 1 ms with Baumgarte keeps the chain closed far below the 1e-6 m drift tolerance
    assert m["max_constraint_residual"] < 1e-9
    if name == "paper-passive":
        return
    # actuated scenarios start on their trajectory: a perfect model tracks within a few mm in 0.1 s;
    # the half model sags under its halved gravity compensation (about g / Kp = 0.1 m at most)
    bound = 5e-3 if system.scenario.controller.est_scale == 1.0 else 0.1
    assert max(m["max_abs_error"].values()) < bound
    assert m["contact_held"]
    assert m["events"] == []


def test_paper_start_pose_matches_model_md(system_of):
    # docs/model.md §2 lists the closed-form start pose to 8 decimals
    z0 = system_of("paper").z0
    np.testing.assert_allclose(z0[:3], [2.13770304, -1.48914534, 0.96150853], atol=5e-9)
    np.testing.assert_allclose(z0[3:6], [1.00388961, 1.48914534, -0.96150853], atol=5e-9)
    np.testing.assert_allclose(z0[6:], [0.0, 1.7033, 0.0], atol=1e-15)


def test_paper_start_velocity_is_on_trajectory(system_of):
    system = system_of("paper")
    pd0 = system.model.task_P @ system.zd0
    # docs/model.md §6: p_dot(0) = (-A w, -A w, 0, 0, 0) with A w = 0.3 * 2 pi
    np.testing.assert_allclose(pd0, [-0.6 * np.pi, -0.6 * np.pi, 0, 0, 0], atol=1e-12)


def test_half_model_scales_every_inertial_parameter(system_of):
    system = system_of("paper-half-model")
    np.testing.assert_array_equal(system.est_model.link_mass, 0.5 * system.model.link_mass)
    np.testing.assert_array_equal(system.est_model.link_inertia, 0.5 * system.model.link_inertia)
    assert system.est_model.obj_mass == 0.5 * system.model.obj_mass
    np.testing.assert_array_equal(system.est_model.link_len, system.model.link_len)


def test_extends_and_overrides():
    data = raw_scenario("paper-half-model")
    assert data["controller"]["est_scale"] == 0.5 and data["object"]["mass"] == 0.3
    over = apply_overrides(data, ["arms[1].links.0.mass=3.5", "controller.kp=[1,2,3,4,5]", "name=abc"])
    assert over["arms"][1]["links"][0]["mass"] == 3.5
    assert over["controller"]["kp"] == [1, 2, 3, 4, 5] and over["name"] == "abc"
    assert data["arms"][1]["links"][0]["mass"] == 2.0  # the original is untouched


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        (["object.mas=0.3"], "object.mas: unknown field"),
        (["arms[0].links[1].mass=-1.0"], "arms[0].links[1].mass: Input should be greater than 0"),
        (["contact.mu=-0.1"], "contact.mu"),
        (["simulation.dt_ctrl=0.0015"], "whole number"),
        (["arms[0].grasp.d0=0.7"], "arms[0].grasp.d0 = 0.7 m lies off the palm"),
        (["object.y=5.0"], "out of reach"),
        (["controller.kp=[1.0, 2.0]"], "controller.kp: needs 5 value(s)"),
        (["trajectory.type='general'", "trajectory.coordinates.z.offset=1.0"], "unknown task coordinate"),
        (["arms[0].grasp.type='weld'", "arms[0].grasp.point=[0.0, 0.0]", "arms[0].grasp.angle=0.0"], "arms[0].grasp"),
    ],
)
def test_bad_input_names_the_field(overrides, fragment):
    with pytest.raises(ScenarioError) as info:
        compile_scenario(load_scenario("paper", overrides))
    assert fragment in str(info.value)


def test_coincident_weld_grasps_are_a_singular_grasp():
    # both arms welded at the same point with the same orientation: the squeeze direction is undefined
    with pytest.raises(ScenarioError, match="singular grasp"):
        compile_scenario(load_scenario("weld-two-arm", ["arms[1].grasp.point=[-0.2, 0.0]", "arms[1].grasp.angle=0.0"]))


def test_unknown_scenario_lists_builtins():
    with pytest.raises(ScenarioError, match="paper-half-model"):
        load_scenario("no-such-scenario")


def test_four_link_arm_with_posture_coordinate():
    # a redundant 4-link arm: its first joint becomes a task (posture) coordinate held at its start value
    sc = load_scenario(
        "paper",
        [
            "arms[0].links=[{length=0.5, mass=1.0}, {length=1.0, mass=2.0}, {length=1.0, mass=1.5}, {length=0.5, mass=0.5}]",
            "arms[0].posture=[1.2]",
            "arms[0].base=[-0.6, 0.3]",
            "simulation.duration=0.1",
        ],
    )
    system = compile_scenario(sc)
    assert system.task_names == ["x", "y", "psi", "phi_1", "q_1_1", "phi_2"]
    assert system.z0[0] == 1.2
    m = compute_metrics(run_system(system))
    assert m["max_constraint_residual"] < 1e-9 and m["contact_held"]
    assert m["max_abs_error"]["q_1_1"] < 5e-3
