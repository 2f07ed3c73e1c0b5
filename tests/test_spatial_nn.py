"""The paper's neural compensator on the spatial chain (closedchain.spatial.neural) and trials of spatial scenarios.

The training signal maps the motion and internal-wrench errors to torques with the linear part of the spatial law:
it is the law's derivative in (u, y_d) and equals the closed form M qdd_v + J^T (Gmap^+ w_v + C e_y). With a perfect
model the net has almost nothing to learn and leaves the law's results as they are (or better); with the paper's
half model the error falls over trials. Trial folders rerun their trial to the last bit; `closedchain train` takes
spatial scenarios, and refuses what it cannot do by name.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.learning import run_trials
from closedchain.nn import load_weights
from closedchain.spatial.chain import grasp_map, internal_wrench_basis, pose_of
from closedchain.spatial.control import linear_torque, torque_for_command
from closedchain.spatial.dynamics import grasp_terms, mass_and_bias
from closedchain.spatial.controllers import spatial_controller
from closedchain.spatial.neural import SpatialNNComputedTorque
from closedchain.spatial.run import simulate_spatial
from test_spatial_control import _seven_chain

runner = CliRunner()
NN = "controller.type='spatial_computed_torque_nn'"
HALF = "controller.est_scale=0.5"


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _system(*overrides: str):
    return compile_scenario(load_scenario("spatial-two-arm", list(overrides)))


def _random_state(model, x0, seed: int):
    """A general state near x0: joints moved, a random twist (the law does not need the welds closed)."""
    rng = np.random.default_rng(seed)
    x = x0.copy()
    x[: model.nq] += rng.uniform(-0.1, 0.1, model.nq)
    nu = rng.uniform(-0.8, 0.8, model.nv)
    return x, nu, rng


def _chain(kind: str):
    """(model, x0): the half model of spatial-two-arm (two 6-joint arms), or two redundant 7-joint arms."""
    if kind == "square":
        system = _system(HALF)
        return system.controller.model, system.x0
    return _seven_chain()


# --- the linear part of the law -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["square", "redundant"])
def test_the_linear_part_is_the_laws_derivative_in_the_command_and_the_internal_wrenches(kind):
    model, x0 = _chain(kind)
    x, nu, rng = _random_state(model, x0, 11)
    u, y = rng.normal(size=6), rng.normal(scale=5.0, size=6)
    posture = {"kp_null": 3.0, "kd_null": 1.5, "q_rest": x[: model.nq] + 0.2}  # bias terms: they must drop out
    s = 1e-3
    for j in range(12):
        d = np.zeros(12)
        d[j] = 1.0
        plus, _, _ = torque_for_command(model, x, nu, u + s * d[:6], y + s * d[6:], **posture)
        minus, _, _ = torque_for_command(model, x, nu, u - s * d[:6], y - s * d[6:], **posture)
        column = linear_torque(model, x, d[:6], d[6:])
        # the law is affine in (u, y_d): the central difference is exact but for rounding of ~40 N m torques
        # (1e-16 * 40 / 1e-3 ~ 1e-11)
        assert np.allclose((plus - minus) / (2 * s), column, rtol=0.0, atol=1e-8), j
        assert np.max(np.abs(column)) > 1e-3  # every direction moves some joint
    v, e = rng.normal(size=6), rng.normal(size=6)
    assert np.allclose(linear_torque(model, x, 2.0 * v, -e), 2.0 * linear_torque(model, x, v) -
                       linear_torque(model, x, np.zeros(6), e), rtol=0.0, atol=1e-10)


@pytest.mark.parametrize("kind", ["square", "redundant"])
def test_the_linear_part_is_mass_times_acceleration_plus_the_weld_wrenches_it_needs(kind):
    """A second computation: qdd_v, the smallest joint accelerations with J qdd_v = [dw; dv + dw x r_a] (numpy's
    least squares), the object's wrench [I_W dw; m dv] spread by the grasp map's pseudo-inverse, the internal part
    C e_y; tau = M qdd_v + J^T lam."""
    model, x0 = _chain(kind)
    x, _, rng = _random_state(model, x0, 5)
    v, e = rng.normal(size=6), rng.normal(scale=3.0, size=6)
    nq = model.nq
    q = x[:nq]
    M, _ = mass_and_bias(model.arms, q, np.zeros(nq))
    _, J, _ = grasp_terms(model.arms, q, np.zeros(nq))
    _, R = pose_of(model, x)
    dv, dw = v[:3], v[3:]
    a_G = np.concatenate([np.r_[dw, dv + np.cross(dw, R @ model.grasp_p[a])] for a in range(model.n_arms)])
    qdd = np.linalg.lstsq(J, a_G, rcond=None)[0]
    w = np.r_[R @ model.obj_inertia @ R.T @ dw, model.obj_mass * dv]
    G = grasp_map(model, x)
    lam = G.T @ np.linalg.solve(G @ G.T, w) + internal_wrench_basis(model, x) @ e
    expected = M @ qdd + J.T @ lam
    # LU or Cholesky solves of 6 x 6 systems against numpy's SVD: agreement to ~1e-12 of the ~10 N m torques
    assert np.allclose(linear_torque(model, x, v, e), expected, rtol=0.0, atol=1e-9)


# --- closed loop ---------------------------------------------------------------------------------------------------


def _run(system):
    controller = spatial_controller(system)
    return controller, simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings)


def test_with_a_perfect_model_the_net_stays_near_zero_and_does_not_degrade_the_law():
    _, plain = _run(_system())
    net, learned = _run(_system(NN))
    assert isinstance(net, SpatialNNComputedTorque)
    state = learned.ctrl_state
    assert state.n_updates == plain.settings.n_ctrl - 1  # trained at every sample but the first
    tau_max = np.nanmax(np.abs(plain.rec.tau))
    # measured: the torques differ by at most 0.63 N m of 42 N m (1.5 %), the net's last output is 0.08 N m
    assert np.nanmax(np.abs(learned.rec.tau - plain.rec.tau)) < 0.05 * tau_max
    assert np.max(np.abs(net.settings.tau_scale * state.y)) < 0.01 * tau_max
    a, b = plain.metrics(), learned.metrics()
    # measured: position 0.278 -> 0.116 mm, orientation 5.12 -> 1.62 mrad (the net takes out some of the hold's
    # error), internal wrench 1.13 -> 1.31 (N, N m; within 25 %)
    assert b["max_position_error"] <= a["max_position_error"]
    assert b["max_orientation_error"] <= a["max_orientation_error"]
    assert b["max_abs_internal_force_error"] < 1.25 * a["max_abs_internal_force_error"]
    assert b["contact_held"] and b["max_constraint_residual"] < 1e-6


def test_with_half_the_model_the_error_falls_over_five_trials():
    _, plain = _run(_system(HALF))
    system = _system(HALF, NN)
    trials = run_trials(system, spatial_controller(system), 5)
    pos = [m["max_position_error"] for m in trials.metrics]
    rot = [m["max_orientation_error"] for m in trials.metrics]
    # measured (mm): plain law 28.4; trials 7.12, 2.38, 1.71, 1.79, 1.32; orientation (mrad) 35.5; 12.9 ... 6.0
    assert pos[0] < 0.5 * plain.metrics()["max_position_error"]
    assert pos[4] < 0.5 * pos[0] and rot[4] < 0.75 * rot[0]
    assert all(m["contact_held"] for m in trials.metrics)
    for k in range(4):  # each trial starts from what the one before ended with
        assert np.array_equal(trials.start_weights[k + 1].W1, trials.end_weights[k].W1)
        assert np.array_equal(trials.start_weights[k + 1].W2, trials.end_weights[k].W2)
    curve = trials.learning_curve()
    assert list(curve["trial"]) == [1, 2, 3, 4, 5]
    assert np.array_equal(np.maximum.reduce([curve[f"max_{n}"] for n in "xyz"]), pos)


# --- the command line ------------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_train_writes_trial_folders_that_rerun_their_trials_to_the_last_bit(tmp_path):
    out = tmp_path / "train"
    done = _invoke("train", "spatial-two-arm", "--set", HALF, "--set", "simulation.duration=0.5", "--trials", "3",
                   "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "learning curve" in done.output
    for k in (1, 2, 3):
        for name in ("trajectory.csv", "metrics.json", "scenario.toml", "nn_weights_initial.npz", "nn_weights.npz"):
            assert (out / f"trial-{k}" / name).is_file(), (k, name)
    assert (out / "trial-3" / "task_errors.png").is_file() and not (out / "trial-1" / "task_errors.png").exists()
    end_1, _ = load_weights(out / "trial-1" / "nn_weights.npz")
    start_2, meta = load_weights(out / "trial-2" / "nn_weights_initial.npz")
    assert np.array_equal(end_1.W1, start_2.W1) and np.array_equal(end_1.W2, start_2.W2)
    assert meta["controller"] == "spatial_computed_torque_nn" and meta["n_out"] == 12
    last, _ = load_weights(out / "nn_weights.npz")
    assert np.array_equal(last.W2, load_weights(out / "trial-3" / "nn_weights.npz")[0].W2)
    rows = (out / "learning_curve.csv").read_text().splitlines()
    assert rows[0].startswith("trial,max_x,max_y,max_z,max_rx") and len(rows) == 4
    # a trial folder alone reruns its trial
    again = tmp_path / "again"
    rerun = _invoke("run", str(out / "trial-2" / "scenario.toml"), "--out", str(again), "-q")
    assert rerun.exit_code == 0, rerun.output
    assert (again / "trajectory.csv").read_bytes() == (out / "trial-2" / "trajectory.csv").read_bytes()
    m_a, m_b = (json.loads((f / "metrics.json").read_text()) for f in (again, out / "trial-2"))
    m_a.pop("wall_time_s"), m_b.pop("wall_time_s")
    assert m_a == m_b
    assert np.array_equal(load_weights(again / "nn_weights.npz")[0].W1,
                          load_weights(out / "trial-2" / "nn_weights.npz")[0].W1)


@pytest.mark.parametrize("args, words", [
    (["run", "spatial-two-arm", "--set", NN, "--set", "controller.nn.inputs=['x', 'q']"], "controller.nn.inputs"),
    (["train", "spatial-two-arm", "--learner", "bogus"], "allowed are nn"),
    (["train", "spatial-two-arm", "--set", "controller.type='spatial_computed_torque'"], "spatial_computed_torque_nn"),
    (["train", "spatial-two-arm", "--set", "controller.nn.hidden=0"], "controller.nn.hidden"),
])
def test_bad_input_is_refused_by_name_with_exit_2_and_no_files(tmp_path, args, words):
    done = _invoke(*args, "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and words in done.output, done.output
    assert not (tmp_path / "out").exists()


def test_weights_that_do_not_fit_the_net_are_refused_by_name(tmp_path):
    first = tmp_path / "first"
    assert _invoke("run", "spatial-two-arm", "--set", NN, "--set", "simulation.duration=0.05", "--out", str(first),
                   "-q").exit_code == 0
    done = _invoke("run", "spatial-two-arm", "--set", NN, "--set", "controller.nn.hidden=7", "--set",
                   f"controller.nn.weights='{first / 'nn_weights.npz'}'", "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and "controller.nn.weights" in done.output and "7 hidden" in done.output, done.output
    assert not (tmp_path / "out").exists()


def tiers_agree(monkeypatch, system):
    """A spatial net controller's run, interpreted and compiled: the same records, weights and updates, bit for bit;
    returns the compiled run."""
    runs = {}
    for mode in ("interpreted", "compiled"):
        monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", mode)
        runs[mode] = simulate_spatial(system.chain, spatial_controller(system), system.x0, system.nu0,
                                      system.settings)
    a, b = runs["interpreted"], runs["compiled"]
    for field in a.rec._fields:
        assert np.array_equal(getattr(a.rec, field), getattr(b.rec, field), equal_nan=True), field
    assert np.array_equal(a.ctrl_state.W1, b.ctrl_state.W1) and np.array_equal(a.ctrl_state.W2, b.ctrl_state.W2)
    assert a.ctrl_state.n_updates == b.ctrl_state.n_updates
    return b


def test_the_interpreted_tier_gives_the_compiled_run_to_the_last_bit(monkeypatch):
    system = _system(HALF, NN, "simulation.duration=0.05")
    assert tiers_agree(monkeypatch, system).ctrl_state.n_updates == system.settings.n_ctrl - 1


@pytest.mark.parametrize("error, reads_sensor", [("feedback", True), ("motion", False), ("force", True)])
def test_the_training_error_chooses_what_trains_the_net(error, reads_sensor):
    system = _system(HALF, NN, "simulation.duration=0.1", f"controller.nn.training_error='{error}'")
    net, run = _run(system)
    assert net.settings.force_sensor == reads_sensor
    state = run.ctrl_state
    # the last sample's errors: motion drops e_y, force drops v; the net learned from what is left
    assert np.any(state.v != 0.0) == (error != "force") and np.any(state.e_y != 0.0) == (error != "motion")
    assert np.any(state.W2 != 0.0)
