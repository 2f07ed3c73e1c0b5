"""Iterative learning control on the spatial law (closedchain.spatial.ilc) and the internal-wrench PI loop of the
spatial law's step (controller.force_kp, force_ki).

ILC repeats one motion from one start and learns a feed-forward torque per sample from the spatial compensator's
feedback-error signal: with the paper's half model the error falls from trial to trial; with a perfect model there
is almost nothing to learn. The PI loop corrects the internal wrenches the law asks for from the force sensor, in
every controller built on the law.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.compare import spatial_mujoco_plant
from closedchain.control.ilc import FEEDFORWARD_FINAL, FEEDFORWARD_INITIAL, load_feedforward
from closedchain.learning import run_trials
from closedchain.spatial.controllers import SPATIAL_LEARNERS, simulate_system, spatial_controller
from closedchain.spatial.ilc import SpatialILCComputedTorque
from closedchain.spatial.output import desired_and_errors
from closedchain.spatial.run import simulate_spatial

runner = CliRunner()
ILC = "controller.type='spatial_computed_torque_ilc'"
NN = "controller.type='spatial_computed_torque_nn'"
HALF = "controller.est_scale=0.5"
PI = ("controller.force_kp=0", "controller.force_ki=50")
"""The internal-wrench PI loop's gains in these tests: the integral alone (with the net a proportional part hurts)."""


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _system(*overrides: str):
    return compile_scenario(load_scenario("spatial-two-arm", list(overrides)))


def _run(system):
    controller = spatial_controller(system)
    return controller, simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings)


def _position_errors(result) -> np.ndarray:
    """(rows,) |p_d - p| largest axis of each kept state row [m]."""
    _, e = desired_and_errors(result)
    return np.max(np.abs(e[:, :3]), axis=1)


# --- ILC over trials -------------------------------------------------------------------------------------------------


def test_with_half_the_model_the_error_falls_monotonically_over_five_trials():
    _, plain = _run(_system(HALF))
    system = _system(HALF, ILC)
    trials = run_trials(system, spatial_controller(system), 5)
    pos = [m["max_position_error"] for m in trials.metrics]
    rot = [m["max_orientation_error"] for m in trials.metrics]
    # measured (mm): the law alone 28.41; trials 28.41, 5.92, 1.63, 0.607, 0.255; orientation (mrad) 35.5, 12.6,
    # 4.95, 1.59, 0.921
    assert pos[0] == plain.metrics()["max_position_error"]  # the first table is zero: the law's run
    assert all(b < 0.6 * a for a, b in zip(pos, pos[1:])), pos  # each trial takes out more than 40 % of the rest
    assert all(b < a for a, b in zip(rot, rot[1:])), rot
    assert pos[4] < 0.02 * pos[0]
    assert all(m["contact_held"] and m["max_constraint_residual"] < 1e-6 for m in trials.metrics)
    for k in range(4):  # each trial starts from the table the one before ended with
        assert np.array_equal(trials.start_weights[k + 1], trials.end_weights[k])


def test_with_a_perfect_model_the_table_stays_near_zero_and_does_not_degrade_the_law():
    _, plain = _run(_system())
    system = _system(ILC)
    trials = run_trials(system, spatial_controller(system), 3)
    tau_max = np.nanmax(np.abs(plain.rec.tau))
    # measured: the table's largest entry 0.51, 0.60, 0.61 N m against torques up to 42 N m (1.5 %)
    assert np.max(np.abs(trials.end_weights[-1])) < 0.03 * tau_max
    a = plain.metrics()
    for b in trials.metrics[1:]:
        # measured: position 0.278 -> 0.092, 0.081 mm, orientation 5.12 -> 0.39, 0.26 mrad (the table takes out the
        # hold's repeating error); the internal wrench 1.13 -> 1.02, 1.22 (N, N m; within 25 %)
        assert b["max_position_error"] <= a["max_position_error"]
        assert b["max_orientation_error"] <= a["max_orientation_error"]
        assert b["max_abs_internal_force_error"] < 1.25 * a["max_abs_internal_force_error"]
        assert b["contact_held"]


def test_the_last_interval_is_learned_at_the_sample_after_it():
    system = _system(HALF, ILC)
    trials = run_trials(system, spatial_controller(system), 2)
    first, second = trials.results
    n_ctrl = system.settings.n_ctrl
    assert first.ctrl_state.n_updates == n_ctrl  # one update per interval, the last one's at k = K
    assert np.all(trials.end_weights[0][-1] != 0.0)
    # the error over the last interval (its 11 state rows) falls with the rest (measured: 25.1 -> 5.0 mm)
    last = slice(-(system.settings.steps_per_ctrl + 1), None)
    assert np.max(_position_errors(second)[last]) < 0.5 * np.max(_position_errors(first)[last])


def test_the_interpreted_tier_gives_the_compiled_run_to_the_last_bit(monkeypatch):
    system = _system(HALF, ILC, *PI, "simulation.duration=0.05")
    start = spatial_controller(system).starting_from(np.random.default_rng(3).normal(size=(5, 12)))
    runs = {}
    for mode in ("interpreted", "compiled"):
        monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", mode)
        runs[mode] = simulate_spatial(system.chain, start, system.x0, system.nu0, system.settings)
    a, b = runs["interpreted"], runs["compiled"]
    for field in a.rec._fields:
        assert np.array_equal(getattr(a.rec, field), getattr(b.rec, field), equal_nan=True), field
    assert np.array_equal(a.ctrl_state.ff, b.ctrl_state.ff)
    assert np.array_equal(a.ctrl_state.ct.y_integral, b.ctrl_state.ct.y_integral)


# --- the internal-wrench PI loop ---------------------------------------------------------------------------------------


def _law_state(state):
    """The spatial law's part of a controller's state (the law's own state, or the ``ct`` of one built on it)."""
    return getattr(state, "ct", state)


@pytest.mark.parametrize("kind", ["spatial_computed_torque", "spatial_computed_torque_nn", "spatial_computed_torque_ilc"])
def test_the_internal_wrench_pi_loop_reduces_the_internal_wrench_error_of_every_controller(kind):
    runs = {}
    for gains in ((), PI):
        system = _system(HALF, f"controller.type='{kind}'", *gains)
        controller, runs[gains] = _run(system)
        law = getattr(controller, "settings", controller)
        assert law.force_sensor == (bool(gains) or kind != "spatial_computed_torque")  # the learners read it anyway
    off, on = runs[()].metrics(), runs[PI].metrics()
    # measured (N, N m): the law alone 3.49 -> 1.49 (that peak is at t = 0, before the loop has a reading); ILC's
    # first trial is the law's run (its table is zero); with the net 3.25 -> 1.87
    assert on["max_abs_internal_force_error"] < 0.65 * off["max_abs_internal_force_error"]
    assert on["contact_held"]
    y_d = _system().controller.y_d
    assert np.any(_law_state(runs[PI].ctrl_state).y_c != y_d)  # the law was asked for corrected wrenches
    assert np.array_equal(_law_state(runs[()].ctrl_state).y_c, y_d)  # and without the loop for y_d itself


@pytest.mark.parametrize("frozen", [(NN, "controller.nn.train=false"), (ILC, "controller.ilc.train=false")],
                         ids=["net", "ilc"])
def test_a_learner_that_does_not_learn_still_reads_the_sensor_for_the_pi_loop(frozen):
    """Whether the learner reads the force sensor for itself must not decide whether its law gets a reading: a PI
    loop reading zeros would command y_d + Ki y_d t."""
    _, open_loop = _run(_system(HALF))
    controller, run = _run(_system(HALF, *frozen, *PI))
    assert controller.settings.force_sensor and not run.ctrl_state.counts[1]  # nothing learned, the sensor read
    # measured: 1.49 (N, N m), as the law with the loop (the net's first weights give no torque, the table is zero)
    # against the law's open-loop 3.49
    assert run.metrics()["max_abs_internal_force_error"] < 0.65 * open_loop.metrics()["max_abs_internal_force_error"]


# --- on MuJoCo ----------------------------------------------------------------------------------------------------------


def _mujoco_trials(system, n: int):
    """n trials of the scenario's controller, each on a fresh MuJoCo plant of the chain (its soft welds, its own RK4)."""
    return run_trials(system, spatial_controller(system), n, plant_fn=lambda: spatial_mujoco_plant(system))


def test_on_mujoco_ilc_learns_and_the_pi_loop_corrects_the_internal_wrenches():
    """The learning and the force loop do not rely on our plant: with MuJoCo as the plant (its own dynamics, soft
    welds) ILC's error still falls trial by trial and the PI loop still takes out most of the
    internal-wrench error, each from what the controller measures on that plant."""
    duration = "simulation.duration=0.5"
    trials = _mujoco_trials(_system(HALF, ILC, duration), 3)
    pos = [m["max_position_error"] for m in trials.metrics]
    # measured (mm): 25.9, 5.37, 1.63, on our chain the same to the micrometre: the plants agree to the welds' softness
    assert all(b < 0.4 * a for a, b in zip(pos, pos[1:])), pos
    assert all(m["contact_held"] for m in trials.metrics)
    off, on = (simulate_system(system, plant=spatial_mujoco_plant(system))[0].metrics()
               for system in (_system(HALF, "simulation.duration=1.0", *gains) for gains in ((), PI)))
    # measured (N, N m): 3.37 -> 1.48 on MuJoCo (the law's open-loop peak comes after 0.5 s)
    assert on["max_abs_internal_force_error"] < 0.65 * off["max_abs_internal_force_error"]
    assert on["contact_held"] and off["contact_held"]


# --- the command line --------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_train_writes_trial_folders_that_rerun_their_trials_to_the_last_bit(tmp_path):
    assert SPATIAL_LEARNERS["ilc"] == "spatial_computed_torque_ilc"
    out = tmp_path / "train"
    done = _invoke("train", "spatial-two-arm", "--learner", "ilc", "--set", HALF, "--set", "simulation.duration=0.5",
                   "--trials", "3", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "learning curve" in done.output
    shape = (50, 12)
    for k in (1, 2, 3):
        for name in ("trajectory.csv", "metrics.json", "scenario.toml", FEEDFORWARD_INITIAL, FEEDFORWARD_FINAL):
            assert (out / f"trial-{k}" / name).is_file(), (k, name)
    end_1 = load_feedforward(out / "trial-1" / FEEDFORWARD_FINAL, shape)
    assert np.array_equal(end_1, load_feedforward(out / "trial-2" / FEEDFORWARD_INITIAL, shape))
    assert np.array_equal(load_feedforward(out / FEEDFORWARD_FINAL, shape),
                          load_feedforward(out / "trial-3" / FEEDFORWARD_FINAL, shape))
    curve = [m["max_position_error"] for m in (json.loads((out / f"trial-{k}" / "metrics.json").read_text())
                                               for k in (1, 2, 3))]
    assert curve[2] < curve[1] < curve[0]
    # a trial folder alone reruns its trial
    again = tmp_path / "again"
    rerun = _invoke("run", str(out / "trial-2" / "scenario.toml"), "--out", str(again), "-q")
    assert rerun.exit_code == 0, rerun.output
    assert (again / "trajectory.csv").read_bytes() == (out / "trial-2" / "trajectory.csv").read_bytes()
    m_a, m_b = (json.loads((f / "metrics.json").read_text()) for f in (again, out / "trial-2"))
    m_a.pop("wall_time_s"), m_b.pop("wall_time_s")
    assert m_a == m_b
    assert np.array_equal(load_feedforward(again / FEEDFORWARD_FINAL, shape),
                          load_feedforward(out / "trial-2" / FEEDFORWARD_FINAL, shape))


@pytest.mark.parametrize("args, words", [
    (["train", "spatial-two-arm", "--learner", "ilc", "--set", "controller.ilc.gain=-0.5"], "controller.ilc.gain"),
    (["run", "spatial-two-arm", "--set", ILC, "--set", "controller.ilc.gain=-0.5"], "controller.ilc.gain"),
    (["run", "spatial-two-arm", "--set", "controller.force_kp=-1"], "controller.force_kp"),
    (["run", "spatial-two-arm", "--set", "controller.force_ki=-1"], "controller.force_ki"),
    (["train", "spatial-two-arm", "--learner", "ilc", "--set", NN], "spatial_computed_torque_ilc"),
])
def test_bad_settings_are_refused_by_name_with_exit_2_and_no_files(tmp_path, args, words):
    done = _invoke(*args, "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and words in done.output, done.output
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["run", "train"])
def test_a_table_of_the_wrong_shape_is_refused_by_name(tmp_path, command):
    first = tmp_path / "first"
    assert _invoke("run", "spatial-two-arm", "--set", ILC, "--set", "simulation.duration=0.05", "--out", str(first),
                   "-q").exit_code == 0
    table = first / FEEDFORWARD_FINAL
    assert load_feedforward(table, (5, 12)).shape == (5, 12)
    args = ["--learner", "ilc"] if command == "train" else ["--set", ILC]
    done = _invoke(command, "spatial-two-arm", *args, "--set", "simulation.duration=0.1", "--set",
                   f"controller.ilc.feedforward='{table}'", "--out", str(tmp_path / "out"))
    assert done.exit_code == 2, done.output
    assert "controller.ilc.feedforward" in done.output and "(5, 12)" in done.output and "(10, 12)" in done.output
    assert not (tmp_path / "out").exists()
