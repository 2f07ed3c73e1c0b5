"""The nets that move the computed-torque references: reference compensation (Jung and Hsia) and Lewis's stable
tuning. Learning on the half model, doing nothing where nothing is wrong, bounded weights, and the gradients
their laws use against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from closedchain import build_controller, compute_metrics, run_system, run_trials
from closedchain.control.lewis import tuning_step
from closedchain.nn import forward

pytestmark = pytest.mark.xdist_group("learning-controllers")  # their loops compile once, on one worker (Makefile)

MID = ("controller.hold='midpoint'",)
RC = ("controller.type='computed_torque_rc'", *MID)
LEWIS = ("controller.type='computed_torque_lewis'", *MID)


def _trials(system_of, name, n, *sets):
    system = system_of(name, *sets)
    return run_trials(system, build_controller(system), n)


def _worst(m):
    return max(m["max_abs_error"]["x"], m["max_abs_error"]["y"])


def test_reference_compensation_learns_the_half_models_error_over_trials(system_of):
    """The half model's hold-aware computed torque alone loses the grasp with errors of about 0.1-0.2 m; the
    reference compensator brings it to a few millimetres in five trials (seen: worst axis 21.4 mm in trial 1,
    6.5 mm in trial 5) and keeps the grasp in every trial, with the internal force within 0.1 N."""
    plain = compute_metrics(run_system(system_of("paper-half-model", *MID)))
    learned = _trials(system_of, "paper-half-model", 5, *RC)
    worst = [_worst(m) for m in learned.metrics]
    assert worst[-1] < 0.5 * worst[0] and worst[0] < 0.5 * _worst(plain), (worst, _worst(plain))
    assert all(m["contact_held"] for m in learned.metrics)
    assert learned.metrics[-1]["max_abs_internal_force_error"] < 0.15


@pytest.mark.parametrize("sets", [RC, LEWIS], ids=["reference", "lewis"])
def test_with_a_perfect_model_the_net_moves_almost_nothing_and_costs_nothing(system_of, sets):
    """Where the model is right the learning signal is only the hold's small residue: the moves stay tiny next to
    the command and the tracking stays that of hold-aware computed torque."""
    run = ("simulation.duration=1.0",)
    plain = compute_metrics(run_system(system_of("paper", *MID, *run)))
    system = system_of("paper", *sets, *run)
    result = run_system(system, controller=build_controller(system))
    state = result.ctrl_state
    n = system.model.n_task
    out = np.abs(state.W2).sum(axis=1)[:n] * system.scenario.controller.lewis.acc_scale  # bound on |move|
    assert np.max(out) < 0.2  # [m/s^2], against commands of about 4 m/s^2
    got = compute_metrics(result)
    assert got["max_position_error"] < 1.2 * plain["max_position_error"] + 2e-5
    assert got["contact_held"]


@pytest.mark.parametrize("noise", [(), ("sensing.joint_noise=1e-4", "sensing.object_noise=1e-4",
                                        "sensing.joint_rate_noise=1e-3", "sensing.object_rate_noise=1e-3")],
                         ids=["clean", "noisy"])
def test_lewis_weights_stay_bounded_over_fifty_trials(system_of, noise):
    """The e-modification term keeps the weights bounded whatever the error: over 50 trials on the half model
    (1 s each) the largest weight of the last ten trials is no larger than that of trials 11-20 (plus 10 %),
    every run stays finite, and the tracking error does not grow back (seen: about 25 mm in trial 1, 16 mm
    from trial 6 on, clean; weights settle near 1.3 and 3.5)."""
    learned = _trials(system_of, "paper-half-model", 50, *LEWIS, "simulation.duration=1.0", *noise)
    peaks = np.array([max(np.abs(r.ctrl_state.W1).max(), np.abs(r.ctrl_state.W2).max()) for r in learned.results])
    assert np.all(np.isfinite(peaks))
    assert peaks[40:].max() <= 1.1 * peaks[10:20].max(), peaks
    worst = np.array([_worst(m) for m in learned.metrics])
    assert np.all(np.isfinite(worst))
    assert worst[40:].max() <= 1.1 * worst[10:20].max() and worst[-1] < worst[0], worst


def test_lewis_tuning_laws_are_the_gradients_of_r_dot_y_plus_the_taylor_term():
    """W1's law is dt G times the gradient of r . y with respect to W1; W2's is dt F times the gradient with
    respect to W2 less r (S'(a) * a)_b^T, with S'(a) the derivative of the hidden activation (all against
    central differences); kappa = 0 here."""
    rng = np.random.default_rng(5)
    n_in, n_h, n_out = 5, 7, 3
    W1 = rng.uniform(-1, 1, size=(n_h, n_in + 1))
    W2 = rng.normal(scale=0.5, size=(n_out, n_h + 1))
    X = rng.uniform(-0.9, 0.9, size=n_in)
    r = rng.normal(size=n_out)

    def r_dot_y(w1, w2):
        a, S, y = np.empty(n_h), np.empty(n_h), np.empty(n_out)
        forward(w1, w2, X, a, S, y)
        return r @ y

    a, S, y = np.empty(n_h), np.empty(n_h), np.empty(n_out)
    forward(W1, W2, X, a, S, y)
    a0 = a.copy()
    new1, new2 = W1.copy(), W2.copy()
    F_dt, G_dt = 0.3, 0.7
    tuning_step(new1, new2, X, a, S, r, F_dt, G_dt, 0.0, np.empty(n_h))
    h = 1e-6

    def fd(W, which):
        grad = np.zeros_like(W)
        for idx in np.ndindex(W.shape):
            plus, minus = W.copy(), W.copy()
            plus[idx] += h
            minus[idx] -= h
            pair = ((plus, W2), (minus, W2)) if which == 1 else ((W1, plus), (W1, minus))
            grad[idx] = (r_dot_y(*pair[0]) - r_dot_y(*pair[1])) / (2 * h)
        return grad

    def activation(v):
        return 0.9 * (2.0 / (1.0 + np.exp(-v)) - 1.0)

    slope = (activation(a0 + h) - activation(a0 - h)) / (2 * h)
    taylor = np.outer(r, np.append(slope * a0, 0.0))
    np.testing.assert_allclose((new1 - W1) / G_dt, fd(W1, 1), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose((new2 - W2) / F_dt, fd(W2, 2) - taylor, rtol=1e-6, atol=1e-9)


def test_lewis_needs_positive_velocity_gains(system_of):
    from closedchain.scenario import ScenarioError

    system = system_of("paper-half-model", *LEWIS, "controller.kd=0.0")
    with pytest.raises(ScenarioError, match="controller.kd"):
        build_controller(system)


@pytest.mark.parametrize("sets", [RC, LEWIS], ids=["reference", "lewis"])
def test_net_controller_run_folders_rerun_exactly(system_of, tmp_path, sets):
    from closedchain import load_run
    from closedchain.output import write_run

    learned = _trials(system_of, "paper-half-model", 2, *sets, "simulation.duration=0.3")
    system = system_of("paper-half-model", *sets, "simulation.duration=0.3")
    write_run(learned.results[1], system, tmp_path / "t2", figures=False, controller=learned.controllers[1])
    run = load_run(tmp_path / "t2")
    np.testing.assert_array_equal(run.weights_final.W2, learned.results[1].ctrl_state.W2)
    rerun = run_system(run.system, controller=build_controller(run.system))
    np.testing.assert_array_equal(rerun.rec.z, learned.results[1].rec.z)
