"""The neural compensator: back-propagation against finite differences, the training signal, learning."""

from __future__ import annotations


import numpy as np
import pytest

from closedchain import compile_scenario, compute_metrics, load_scenario, run_system
from closedchain.contact import internal_forces
from closedchain.control import computed_torque_linear, ct_work
from closedchain.control.registry import build_controller
from closedchain.dynamics import forward_dynamics
from closedchain.integrator import project_state
from closedchain.learning import run_trials
from closedchain.nn import Weights, backprop_step, forward, initial_weights, load_weights, save_weights


def _output(W1, W2, X):
    a, S, y = np.empty(W1.shape[0]), np.empty(W1.shape[0]), np.empty(W2.shape[0])
    forward(W1, W2, X, a, S, y)
    return y


def test_backprop_step_is_gradient_descent_on_the_training_error():
    rng = np.random.default_rng(21)
    n_in, n_h, n_out = 7, 9, 6
    W1 = rng.uniform(-1, 1, size=(n_h, n_in + 1))
    W2 = rng.normal(scale=0.3, size=(n_out, n_h + 1))
    X = rng.uniform(-0.9, 0.9, size=n_in)
    eps = rng.normal(scale=0.2, size=n_out)
    eta = 0.05
    target = _output(W1, W2, X) + eps  # the training error eps is t - y at the current weights

    def loss(w1, w2):
        r = target - _output(w1, w2, X)
        return 0.5 * r @ r

    new1, new2 = W1.copy(), W2.copy()
    backprop_step(new1, new2, X, eps, eta)
    h = 1e-6
    for W, new, which in ((W1, new1, 1), (W2, new2, 2)):
        grad = np.zeros_like(W)
        for idx in np.ndindex(W.shape):
            plus, minus = W.copy(), W.copy()
            plus[idx] += h
            minus[idx] -= h
            args_p = (plus, W2) if which == 1 else (W1, plus)
            args_m = (minus, W2) if which == 1 else (W1, minus)
            grad[idx] = (loss(*args_p) - loss(*args_m)) / (2 * h)
        # central differences of a smooth loss: error ~ h^2 * third derivative plus round-off 1e-16 / h
        np.testing.assert_allclose((new - W) / eta, -grad, rtol=1e-6, atol=1e-9)


def test_initial_weights_follow_model_md():
    w = initial_weights(7, 20, 6, seed=0)
    expected = np.random.default_rng(0).uniform(-1.0, 1.0, size=(20, 8))
    np.testing.assert_array_equal(w.W1, expected)
    assert w.W2.shape == (6, 21) and not np.any(w.W2)


@pytest.mark.parametrize("name", ["paper-half-model", "rolling-three-arm", "weld-two-arm"])
def test_training_signal_realises_the_error_in_the_model(system_of, name):
    # G^ maps [v; e_F] to torques that, in the controller's model at rest and without gravity, produce
    # task acceleration v and internal force e_F (docs/model.md §7: D delta_tau = U^ v)
    system = system_of(name)
    est = system.est_model._replace(gravity=np.zeros(2), baumgarte=0.0, joint_damping=np.zeros(system.model.nq))
    rng = np.random.default_rng(4)
    z = system.z0 + rng.normal(scale=0.02, size=est.nz)
    project_state(est, z, np.zeros(est.nz), 30, 1e-15)
    v = rng.normal(size=est.n_task)
    e_f = rng.normal(size=est.n_int)
    delta = np.empty(est.nq)
    computed_torque_linear(est, z, v, e_f, delta, ct_work(est))
    zdd, lam = forward_dynamics(est, z, np.zeros(est.nz), delta)
    np.testing.assert_allclose(est.task_P @ zdd, v, atol=1e-9)
    f = np.empty(est.n_int)
    internal_forces(est, z, lam, f)
    np.testing.assert_allclose(f, e_f, atol=1e-9)


def test_zero_output_weights_without_learning_is_plain_computed_torque(system_of):
    ct = run_system(system_of("paper-half-model", "simulation.duration=0.5"))
    nn = run_system(system_of("paper-nn", "simulation.duration=0.5", "controller.nn.train=false"))
    np.testing.assert_array_equal(nn.rec.z, ct.rec.z)
    np.testing.assert_array_equal(nn.rec.tau, ct.rec.tau)


def test_updates_per_trial(system_of):
    # docs/model.md §7: updates at samples 1 ... K-1, so 199 in a 2 s trial
    result = run_system(system_of("paper-nn"))
    assert result.ctrl_state.n_updates == 199


def test_nn_learns_the_half_model_error_and_keeps_the_grasp(system_of):
    system = system_of("paper-nn")
    learned = run_trials(system, build_controller(system), 5)
    worst = [max(m["max_abs_error"]["x"], m["max_abs_error"]["y"]) for m in learned.metrics]
    assert worst[0] >= 3.0 * worst[4], worst
    assert all(m["contact_held"] for m in learned.metrics)
    # and every trial is far better than computed torque on the half model alone
    half = compute_metrics(run_system(system_of("paper-half-model")))
    assert worst[0] < 0.5 * max(half["max_abs_error"]["x"], half["max_abs_error"]["y"])


def test_saved_weights_reproduce_runs_bit_for_bit(system_of, tmp_path):
    system = system_of("paper-nn", "simulation.duration=0.5")
    ctrl = build_controller(system)
    learned = run_trials(system, ctrl, 3)
    meta = ctrl.meta
    save_weights(tmp_path / "start3.npz", learned.start_weights[2], meta)
    save_weights(tmp_path / "end3.npz", learned.end_weights[2], meta)
    # the start weights of the last trial, learning on: the last trial again, bit for bit
    again = run_system(system_of("paper-nn", "simulation.duration=0.5", f"controller.nn.weights='{tmp_path / 'start3.npz'}'"))
    np.testing.assert_array_equal(again.rec.z, learned.results[2].rec.z)
    np.testing.assert_array_equal(again.ctrl_state.weights.W2, learned.end_weights[2].W2)
    # the trained weights, learning off: the same as the in-memory trained net run frozen
    frozen = ctrl.starting_from(learned.end_weights[2]).frozen()
    in_memory = run_system(system, controller=frozen)
    loaded = run_system(system_of("paper-nn", "simulation.duration=0.5", "controller.nn.train=false",
                                  f"controller.nn.weights='{tmp_path / 'end3.npz'}'"))
    np.testing.assert_array_equal(loaded.rec.z, in_memory.rec.z)
    w, got_meta = load_weights(tmp_path / "end3.npz")
    assert got_meta == meta and np.array_equal(w.W1, learned.end_weights[2].W1)


def test_weights_of_the_wrong_shape_are_refused(system_of, tmp_path):
    save_weights(tmp_path / "w.npz", Weights(np.zeros((5, 8)), np.zeros((6, 6))), {})
    system = system_of("paper-nn", f"controller.nn.weights='{tmp_path / 'w.npz'}'")
    from closedchain import ScenarioError

    with pytest.raises(ScenarioError, match="controller.nn.weights"):
        build_controller(system)


@pytest.mark.parametrize("name", ["rolling-three-arm", "weld-two-arm"])
def test_nn_runs_on_other_scenarios(name):
    sc = load_scenario(name, ["controller.type='computed_torque_nn'", "controller.est_scale=0.5",
                              "simulation.duration=1.0"])
    system = compile_scenario(sc)
    learned = run_trials(system, build_controller(system), 3)
    worst = [max(m["max_abs_error"].values()) for m in learned.metrics]
    assert all(np.isfinite(worst))
    assert worst[2] < worst[0]  # it learns here too
