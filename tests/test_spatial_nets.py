"""The nets that move the spatial law's references: reference compensation (Jung and Hsia,
closedchain.spatial.reference_compensation) and Lewis's stable tuning (closedchain.spatial.lewis).

With a perfect model each correction stays near zero and the law's tracking stays as it was; with the half model
each does better than the law alone; Lewis's weights stay bounded over many trials; the plant's response to a move
of the references, which reference compensation's training relies on, is positive definite (finite differences on
the plant), and Lewis's filtered error is the one of its definition (an independent rotation vector); trial folders
rerun their trial to the last bit; both work from the command line, and bad settings are refused by name.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.batch import run_batch_full
from closedchain.cli import app
from closedchain.learning import run_trials
from closedchain.nn import load_weights
from closedchain.spatial.chain import chain_workspace, forward_dynamics, internal_wrench_basis, pose_of, rk4_steps
from closedchain.spatial.control import torque_for_command
from closedchain.spatial.controllers import spatial_controller
from closedchain.spatial.lewis import SpatialLewisComputedTorque
from closedchain.spatial.reference_compensation import SpatialRCComputedTorque
from closedchain.spatial.run import simulate_spatial
from test_spatial_nn import tiers_agree

pytestmark = pytest.mark.xdist_group("spatial-nets")  # their loops compile once, on one worker (Makefile)

runner = CliRunner()
SCENARIO = "spatial-two-arm"
RC = "controller.type='spatial_computed_torque_rc'"
LEWIS = "controller.type='spatial_computed_torque_lewis'"
HALF = "controller.est_scale=0.5"
KINDS = pytest.mark.parametrize("kind", [RC, LEWIS], ids=["rc", "lewis"])


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _run(system):
    controller = spatial_controller(system)
    return controller, simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings)


def _moves(controller, state):
    """The net's moves at the last sample: of the command (6,) [m/s^2; rad/s^2] and, for reference compensation,
    of the internal wrenches (nc - 6,) [N, N m]."""
    acc = controller.settings.acc_scale * state.y[:6]
    force = state.y_move - controller.settings.ct.y_d if isinstance(controller, SpatialRCComputedTorque) else None
    return acc, force


# --- closed loop ---------------------------------------------------------------------------------------------------


@KINDS
def test_with_a_perfect_model_the_correction_stays_near_zero_and_does_not_degrade_the_law(system_of, kind):
    """With the model right the nets have only the zero-order hold's residue to learn: the torques change by a few
    per cent of their peak, the object's translation (weight and inertia right) is hardly moved, every move is a
    small fraction of what the half model calls for, and the tracking is no worse than the law's."""
    _, plain = _run(system_of(SCENARIO))
    net, got = _run(system_of(SCENARIO, kind))
    _, half = _run(system_of(SCENARIO, HALF, kind))
    assert isinstance(net, (SpatialRCComputedTorque, SpatialLewisComputedTorque))
    state = got.ctrl_state
    assert state.n_updates >= plain.settings.n_ctrl - 1  # it learned at every sample (but the first, for rc)
    tau_max = np.nanmax(np.abs(plain.rec.tau))
    # measured: at most 0.68 N m (rc) and 0.43 N m (lewis) of 41.8 N m
    assert np.nanmax(np.abs(got.rec.tau - plain.rec.tau)) < 0.05 * tau_max
    acc, force = _moves(net, state)
    acc_half, _ = _moves(net, half.ctrl_state)
    # measured at the end: translation below 0.035 m/s^2 (the half model: up to 10.7, about g along z, the half
    # of the weight the model misses); the largest move about 1 rad/s^2 about x, where the held torque's gravity
    # term goes stale over the hold, a tenth of the half model's largest
    assert np.max(np.abs(acc[:3])) < 0.05, acc
    assert np.max(np.abs(acc)) < 0.2 * np.max(np.abs(acc_half)), (acc, acc_half)
    if force is not None:  # measured 0.57 N against y_d up to 20 N
        assert np.max(np.abs(force)) < 0.05 * np.max(np.abs(net.settings.ct.y_d)), force
    a, b = plain.metrics(), got.metrics()
    # the law leaves 0.278 mm and 5.12 mrad, from the hold; the nets take part of that out (measured: rc 0.079 mm
    # and 0.84 mrad, lewis 0.109 mm and 1.75 mrad) and keep the internal wrench error within 25 % (1.24 and 1.14
    # against 1.13)
    assert b["max_position_error"] <= a["max_position_error"]
    assert b["max_orientation_error"] <= a["max_orientation_error"]
    assert b["max_abs_internal_force_error"] < 1.25 * a["max_abs_internal_force_error"]
    assert b["contact_held"] and b["max_constraint_residual"] < 1e-6


@KINDS
def test_with_half_the_model_each_does_better_than_the_law_alone(system_of, kind):
    _, plain = _run(system_of(SCENARIO, HALF))
    system = system_of(SCENARIO, HALF, kind)
    trials = run_trials(system, spatial_controller(system), 3)
    a = plain.metrics()
    pos = [m["max_position_error"] for m in trials.metrics]
    rot = [m["max_orientation_error"] for m in trials.metrics]
    # measured (docs/spatial.md): the law alone 28.4 mm and 35.5 mrad; rc 5.40, 2.02, 0.94 mm and 6.31, 1.88,
    # 2.84 mrad; lewis 12.2, 8.15, 7.42 mm and 16.6, 18.0, 17.4 mrad (its orientation error does not fall further)
    assert all(p < 0.5 * a["max_position_error"] for p in pos), (pos, a["max_position_error"])
    assert all(r < 0.6 * a["max_orientation_error"] for r in rot), (rot, a["max_orientation_error"])
    assert pos[2] < 0.75 * pos[0], pos
    assert all(m["contact_held"] for m in trials.metrics)
    for k in range(2):  # each trial starts from what the one before ended with
        assert np.array_equal(trials.start_weights[k + 1].W2, trials.end_weights[k].W2)


def test_lewis_weights_stay_bounded_over_fifty_trials(system_of):
    """The e-modification keeps the weights bounded whatever the error: over 50 short trials on the half model the
    largest weight of the last ten is no larger than that of trials 11-20 (plus 10 %), every run stays finite and
    holds the grasp, and the error does not grow back."""
    system = system_of(SCENARIO, HALF, LEWIS, "simulation.duration=0.2")
    trials = run_trials(system, spatial_controller(system), 50)
    peaks = np.array([max(np.abs(r.ctrl_state.W1).max(), np.abs(r.ctrl_state.W2).max()) for r in trials.results])
    assert np.all(np.isfinite(peaks))
    assert peaks[40:].max() <= 1.1 * peaks[10:20].max(), peaks
    worst = np.array([m["max_position_error"] for m in trials.metrics])
    assert np.all(np.isfinite(worst)) and all(m["contact_held"] for m in trials.metrics)
    assert worst[40:].max() <= 1.1 * worst[10:20].max() and worst[-1] < worst[0], worst


# --- what the training steps rely on ---------------------------------------------------------------------------------


def _one_interval(system, du, dy, u0):
    """[achieved mean object acceleration over one control interval (6,); internal wrenches C^T lam at its end,
    the torque still held (6,)] when the law on the controller's model is solved for u0 + du and y_d + dy at the
    start state and its torque held on the plant."""
    law, chain = system.controller, system.chain
    x, nu = system.x0.copy(), system.nu0.copy()
    tau, _, _ = torque_for_command(law.model, x, nu, u0 + du, law.y_d + dy)
    st = system.settings
    n = int(round(st.dt_ctrl / st.h))
    rk4_steps(chain, x, nu, tau, st.h, n, chain_workspace(chain))
    _, lam = forward_dynamics(chain, x, nu, tau)
    nq = chain.nq
    return np.r_[(nu[nq:] - system.nu0[nq:]) / st.dt_ctrl, internal_wrench_basis(chain, x).T @ lam]


def _response(system):
    """(12, 12) the derivative of :func:`_one_interval` in the move [du; dy] by central differences, at a general
    command."""
    u0 = np.array([0.3, -0.2, 0.5, 0.4, -0.3, 0.2])  # [m/s^2; rad/s^2]
    s = 1e-3
    A = np.zeros((12, 12))
    for j in range(12):
        d = np.zeros(12)
        d[j] = s
        A[:, j] = (_one_interval(system, d[:6], d[6:], u0) - _one_interval(system, -d[:6], -d[6:], u0)) / (2 * s)
    return A


@pytest.mark.slow  # 24 one-interval plant runs per model from Python (about 45 s on 2 loaded cores)
def test_the_plants_response_to_a_move_of_the_references_is_positive_definite():
    """Reference compensation trains its outputs on the errors themselves, as if a move of the command and of the
    internal wrenches moved what the plant achieves the same way; that holds where the response (by central
    differences on the plant, over one control interval) has a positive definite symmetric part. With a perfect
    model it is near the identity (what the interval's motion under the held torque adds is largest about x, 0.78
    on the diagonal); the model's torque for a command scales with its inertia and its torque for internal wrenches
    does not, so with the half model the command's columns are half the perfect model's and the wrenches' the
    same."""
    perfect, half = (_response(compile_scenario(load_scenario(SCENARIO, [f"controller.est_scale={e}"])))
                     for e in (1.0, 0.5))
    # measured smallest eigenvalues 0.58 and 0.29
    assert np.linalg.eigvalsh(0.5 * (perfect + perfect.T)).min() > 0.5
    assert np.linalg.eigvalsh(0.5 * (half + half.T)).min() > 0.2
    assert np.all((np.diag(perfect) > 0.75) & (np.diag(perfect) < 1.05)), np.diag(perfect)
    # the two are taken along slightly different motions (the half model's torque is another): measured to 2e-3
    np.testing.assert_allclose(half[:, :6], 0.5 * perfect[:, :6], rtol=0.0, atol=0.01)
    np.testing.assert_allclose(half[:, 6:], perfect[:, 6:], rtol=0.0, atol=0.01)


def test_lewis_filtered_error_is_the_rate_error_plus_lambda_times_the_pose_error(system_of):
    """r at the last sample against its definition, with the rotation vector from scipy (an independent
    logarithm): r = [v_d - v; omega_d - omega] + (kp / kd) [p_d - p; log(R_d R^T)]."""
    system = system_of(SCENARIO, HALF, LEWIS, "simulation.duration=0.3")
    net, run = _run(system)
    st = system.settings
    k = st.n_ctrl - 1
    row = k * int(round(st.dt_ctrl / st.h))  # every plant step is kept: this row is the state at sample k
    x, nu = run.rec.z[row], run.rec.zd[row]
    p_d, R_d, v_d, w_d, _, _ = system.controller.traj.evaluate(k * st.dt_ctrl)
    p, R = pose_of(system.chain, x)
    e = np.r_[p_d - p, Rotation.from_matrix(R_d @ R.T).as_rotvec()]
    nq = system.chain.nq
    ctrl = system.scenario.controller
    lam = np.r_[np.full(3, ctrl.kp_pos / ctrl.kd_pos), np.full(3, ctrl.kp_rot / ctrl.kd_rot)]
    expected = np.r_[v_d, w_d] - nu[nq:] + lam * e
    assert np.max(np.abs(expected)) > 1e-2  # the half model leaves a real error here [m/s, rad/s]
    # two rotation logarithms of ~10 mrad errors agree to ~1e-12; the rest is the same arithmetic
    np.testing.assert_allclose(run.ctrl_state.r, expected, rtol=0.0, atol=1e-10)


@KINDS
def test_the_interpreted_tier_gives_the_compiled_run_to_the_last_bit(monkeypatch, system_of, kind):
    tiers_agree(monkeypatch, system_of(SCENARIO, HALF, kind, "simulation.duration=0.05"))


@KINDS
def test_a_batch_run_is_the_single_run_to_the_last_bit(system_of, kind):
    """What sweeps run: the same compiled loop, keeping metrics only, for two different problems at once."""
    systems = [system_of(SCENARIO, HALF, kind, "simulation.duration=0.3"),
               system_of(SCENARIO, kind, "simulation.duration=0.3", "object.mass=1.3")]
    batched = run_batch_full(systems, threads=2)
    for system, b in zip(systems, batched, strict=True):
        _, single = _run(system)
        np.testing.assert_array_equal(b.z, single.rec.z[-1])
        np.testing.assert_array_equal(b.ctrl_state.W2, single.ctrl_state.W2)
        for key in ("max_position_error", "max_orientation_error", "max_abs_internal_force_error", "contact_held"):
            assert b.metrics[key] == single.metrics()[key], key
    assert batched[0].metrics["max_position_error"] != batched[1].metrics["max_position_error"]


# --- the command line ------------------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("learner, kind, n_out", [("rc", "spatial_computed_torque_rc", 12),
                                                  ("lewis", "spatial_computed_torque_lewis", 6)])
def test_train_writes_trial_folders_that_rerun_their_trials_to_the_last_bit(tmp_path, learner, kind, n_out):
    out = tmp_path / "train"
    done = _invoke("train", SCENARIO, "--learner", learner, "--set", HALF, "--set", "simulation.duration=0.3",
                   "--trials", "2", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "learning curve" in done.output
    for k in (1, 2):
        for name in ("trajectory.csv", "metrics.json", "scenario.toml", "nn_weights_initial.npz", "nn_weights.npz"):
            assert (out / f"trial-{k}" / name).is_file(), (k, name)
    end_1, _ = load_weights(out / "trial-1" / "nn_weights.npz")
    start_2, meta = load_weights(out / "trial-2" / "nn_weights_initial.npz")
    assert np.array_equal(end_1.W1, start_2.W1) and np.array_equal(end_1.W2, start_2.W2)
    assert not np.array_equal(end_1.W2, load_weights(out / "trial-1" / "nn_weights_initial.npz")[0].W2)  # it learned
    assert meta["controller"] == kind and meta["n_out"] == n_out
    assert (out / "learning_curve.csv").is_file() and (out / "nn_weights.npz").is_file()
    again = tmp_path / "again"
    rerun = _invoke("run", str(out / "trial-2" / "scenario.toml"), "--out", str(again), "-q")
    assert rerun.exit_code == 0, rerun.output
    assert (again / "trajectory.csv").read_bytes() == (out / "trial-2" / "trajectory.csv").read_bytes()
    m_a, m_b = (json.loads((f / "metrics.json").read_text()) for f in (again, out / "trial-2"))
    m_a.pop("wall_time_s"), m_b.pop("wall_time_s")
    assert m_a == m_b
    for name in ("W1", "W2"):
        assert np.array_equal(getattr(load_weights(again / "nn_weights.npz")[0], name),
                              getattr(load_weights(out / "trial-2" / "nn_weights.npz")[0], name))


@KINDS
def test_run_writes_the_weights_into_the_run_folder(tmp_path, kind):
    out = tmp_path / "run"
    done = _invoke("run", SCENARIO, "--set", kind, "--set", "simulation.duration=0.1", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    start, meta = load_weights(out / "nn_weights_initial.npz")
    end, _ = load_weights(out / "nn_weights.npz")
    assert meta["controller"] == kind.split("=")[1].strip("'") and not np.array_equal(start.W2, end.W2)
    assert "nn_weights_initial.npz" in (out / "scenario.toml").read_text()


@pytest.mark.parametrize("args, words", [
    (["run", SCENARIO, "--set", LEWIS, "--set", "controller.kd_rot=0"], "controller.kd_rot"),
    (["train", SCENARIO, "--learner", "lewis", "--set", "controller.kd_pos=0"], "controller.kd_pos"),
    (["run", SCENARIO, "--set", RC, "--set", "controller.reference.acc_scale=0"], "controller.reference.acc_scale"),
    (["train", SCENARIO, "--learner", "rc", "--set", "controller.reference.force_scale=-1"],
     "controller.reference.force_scale"),
    (["train", SCENARIO, "--learner", "lewis", "--set", "controller.lewis.kappa=-0.1"], "controller.lewis.kappa"),
    (["run", SCENARIO, "--set", LEWIS, "--set", "controller.lewis.bogus=1"], "controller.lewis.bogus"),
    (["train", SCENARIO, "--learner", "lewis", "--set", RC], "--learner lewis trains"),
    (["train", SCENARIO, "--learner", "bogus"], "allowed are nn, adaptive, rc, lewis, ilc"),
])
def test_bad_settings_are_refused_by_name_with_exit_2_and_no_files(tmp_path, args, words):
    done = _invoke(*args, "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and words in done.output, done.output
    assert not (tmp_path / "out").exists()


def test_weights_of_another_net_are_refused_by_name(tmp_path):
    """The reference compensator's net has 12 outputs on spatial-two-arm, Lewis's 6: one's weights do not fit the
    other."""
    first = tmp_path / "first"
    assert _invoke("run", SCENARIO, "--set", RC, "--set", "simulation.duration=0.05", "--out", str(first),
                   "-q").exit_code == 0
    done = _invoke("train", SCENARIO, "--learner", "lewis", "--set",
                   f"controller.nn.weights='{first / 'nn_weights.npz'}'", "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and "controller.nn.weights" in done.output and "6 outputs" in done.output, done.output
    assert not (tmp_path / "out").exists()
