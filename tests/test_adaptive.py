"""Adaptive computed torque (Slotine-Li in object space): an exact regressor, computed torque's run with a perfect
model, estimates that approach the truth on the half model, and run folders that repeat themselves."""

from __future__ import annotations

import numpy as np
import pytest
from physics_models import consistent_random_state

from closedchain import ScenarioError, build_controller, compute_metrics, load_scenario, run_system, run_trials
from closedchain.contact import constraints
from closedchain.control.adaptive import (
    ESTIMATES_FINAL,
    ESTIMATES_INITIAL,
    adaptive_work,
    adot_times,
    gain_pair,
    inertial_parameters,
    parameter_names,
    regressor,
    unit_model,
)
from closedchain.kinematics import mass_and_bias, potential_energy

pytestmark = pytest.mark.xdist_group("learning-controllers")  # their loops compile once, on one worker (Makefile)

ADAPTIVE = "controller.type='computed_torque_adaptive'"
EPS = 1e-6
"""Central-difference step [rad, m]: truncation ~EPS^2 and round-off ~1e-16 / EPS, both below 1e-9 here."""


def _mass_and_bias(model, z, zd):
    M, h = np.empty((model.nz, model.nz)), np.empty(model.nz)
    mass_and_bias(model, z, zd, M, h)
    return M, h


def _christoffel(model, z, v, w):
    """c(v, w)_i = 1/2 sum_jk (dM_ij/dz_k + dM_ik/dz_j - dM_jk/dz_i) v_j w_k, from central differences of M."""
    nz = model.nz
    dM = np.empty((nz, nz, nz))
    for k in range(nz):
        step = np.zeros(nz)
        step[k] = EPS
        dM[k] = (_mass_and_bias(model, z + step, v)[0] - _mass_and_bias(model, z - step, v)[0]) / (2 * EPS)
    return 0.5 * (np.einsum("kij,j,k->i", dM, v, w) + np.einsum("jik,j,k->i", dM, v, w)
                  - np.einsum("ijk,j,k->i", dM, v, w))


def _gravity_load(model, z):
    """dV/dz of the potential energy, by central differences [N m, N]."""
    out = np.empty(model.nz)
    for k in range(model.nz):
        step = np.zeros(model.nz)
        step[k] = EPS
        out[k] = (potential_energy(model, z + step) - potential_energy(model, z - step)) / (2 * EPS)
    return out


@pytest.mark.parametrize("name", ["paper", "weld-two-arm"])
def test_the_regressor_is_exact_and_its_polarised_terms_are_the_christoffel_and_adot_forms(system_of, name):
    system = system_of(name, "controller.est_scale=0.5")
    est = system.est_model
    m = system.model
    rng = np.random.default_rng(7)
    z, zd = consistent_random_state(system, rng)
    n_p = len(parameter_names(est))
    assert n_p == 2 * est.nq + 2 and np.allclose(inertial_parameters(est), 0.5 * inertial_parameters(m))
    # linear in the parameters: the unit models add up to the estimated model (joint friction apart)
    M_est, h_est = _mass_and_bias(est, z, zd)
    units = [_mass_and_bias(unit_model(est, p), z, zd) for p in range(n_p)]
    np.testing.assert_allclose(sum(u[0] for u in units), M_est, rtol=0, atol=1e-13 * np.abs(M_est).max())
    friction = np.concatenate([est.joint_damping * zd[: est.nq], np.zeros(3)])
    np.testing.assert_allclose(sum(u[1] for u in units) + friction, h_est, rtol=0, atol=1e-12 * np.abs(h_est).max())
    # the compiled regressor, column by column, against an independent computation: M_p from mass_and_bias, the
    # Christoffel form of M_p's derivatives, the gravity load from the potential energy's gradient
    zd_r = rng.normal(scale=0.5, size=est.nz)
    zdd_r = rng.normal(scale=3.0, size=est.nz)
    phi = rng.uniform(0.5, 2.5, size=n_p)
    w = adaptive_work(est)
    regressor(est, phi, z, zd, zd_r, zdd_r, w)
    Mhat = np.zeros_like(M_est)
    for p in range(n_p):
        unit = unit_model(est, p)
        Mp = units[p][0]
        expected = Mp @ zdd_r + _christoffel(unit, z, zd, zd_r) + _gravity_load(unit, z)
        scale = max(np.abs(expected).max(), 1e-3)
        np.testing.assert_allclose(w.Y[:, p], expected, rtol=0, atol=1e-7 * scale, err_msg=parameter_names(est)[p])
        Mhat += phi[p] * Mp
    np.testing.assert_allclose(w.Mhat, Mhat, rtol=0, atol=1e-13 * np.abs(Mhat).max())
    # the grasps are holonomic: A is the Jacobian of g, and Adot(zd) u (polarised) is A's rate along zd applied to u
    g, A, ad = np.empty(m.nc), np.empty((m.nc, m.nz)), np.empty(m.nc)
    constraints(m, z, zd, g, A, ad)
    A_fd = np.empty_like(A)
    Adot_fd = np.zeros_like(A)
    for k in range(m.nz):
        step = np.zeros(m.nz)
        step[k] = EPS
        gp, gm, Ap, Am = np.empty(m.nc), np.empty(m.nc), np.empty_like(A), np.empty_like(A)
        constraints(m, z + step, zd, gp, Ap, ad)
        constraints(m, z - step, zd, gm, Am, ad)
        A_fd[:, k] = (gp - gm) / (2 * EPS)
        Adot_fd += zd[k] * (Ap - Am) / (2 * EPS)
    np.testing.assert_allclose(A, A_fd, rtol=0, atol=1e-8)
    u = rng.normal(scale=0.5, size=m.nz)
    out = np.empty(m.nc)
    adot_times(m, z, zd, u, out, adaptive_work(m))
    np.testing.assert_allclose(out, Adot_fd @ u, rtol=0, atol=1e-8)
    constraints(m, z, zd, g, A, ad)
    np.testing.assert_allclose(ad, Adot_fd @ zd, rtol=0, atol=1e-8)  # Adot(v) v of the constraints is the same form


def test_gains_are_the_roots_of_the_pd_polynomial():
    lam, k = gain_pair(np.array([100.0, 21.0, 100.0]), np.array([20.0, 10.0, 5.0]))
    np.testing.assert_allclose(lam, [10.0, 3.0, 2.5])
    np.testing.assert_allclose(k, [10.0, 7.0, 2.5])  # complex roots: both kd / 2


def test_with_a_perfect_model_and_no_adaptation_it_runs_as_computed_torque(system_of):
    """At the first sample the errors are 0 and the law is computed torque's to the last bit; after it, the two
    differ by the Coriolis term Cx s of Slotine-Li's error dynamics only (seen over 1 s: max position error
    4.32 mm against 4.51 mm, torques within 0.13 % of the largest)."""
    sets = ("simulation.duration=1.0",)
    adaptive = run_system(system_of("paper", ADAPTIVE, "controller.adaptive.train=false", *sets))
    plain = run_system(system_of("paper", *sets))
    np.testing.assert_allclose(adaptive.rec.tau[0], plain.rec.tau[0], rtol=1e-12, atol=1e-12)
    tau_max = np.abs(plain.rec.tau).max()
    assert np.abs(adaptive.rec.tau - plain.rec.tau).max() < 5e-3 * tau_max
    ma, mc = compute_metrics(adaptive), compute_metrics(plain)
    assert ma["max_position_error"] == pytest.approx(mc["max_position_error"], rel=0.1)
    assert np.all(adaptive.ctrl_state.history == 1.0)


def _parameter_error(system, phi):
    truth = inertial_parameters(system.model) / inertial_parameters(system.est_model)
    return np.linalg.norm(np.atleast_2d(phi) - truth, axis=-1)


def test_on_the_half_model_the_estimates_approach_the_truth_and_the_tracking_beats_computed_torque(system_of):
    """paper-half-model, 1 s trials, the default gains (seen: computed torque 209 mm and the grasp lost; adaptive
    21.4, 6.3, 4.4 mm over three trials, the grasp held; |phi - phi_true| from 3.74 to 2.32, 2.12, 2.05: the
    parameters the motion does not excite, such as the object's inertia, stay where they start)."""
    sets = ("simulation.duration=1.0",)
    system = system_of("paper-half-model", ADAPTIVE, *sets)
    learned = run_trials(system, build_controller(system), 3)
    plain = compute_metrics(run_system(system_of("paper-half-model", *sets)))
    errors = [m["max_position_error"] for m in learned.metrics]
    assert errors[0] < 0.2 * plain["max_position_error"] and errors[-1] < 0.05 * plain["max_position_error"]
    assert all(b < a for a, b in zip(errors, errors[1:])), errors
    assert all(m["contact_held"] for m in learned.metrics)
    start = _parameter_error(system, learned.results[0].ctrl_state.history[0])
    ends = [_parameter_error(system, r.ctrl_state.phi) for r in learned.results]
    assert ends[0] < 0.7 * start and all(b < a for a, b in zip(ends, ends[1:])), (start, ends)
    # each trial starts from where the last one ended
    np.testing.assert_array_equal(learned.results[1].ctrl_state.history[0], learned.results[0].ctrl_state.phi)


def test_with_a_fine_hold_the_parameter_error_never_grows_past_its_start(system_of):
    """Slotine-Li's Lyapunov function 1/2 s^T Mx s + |phi - phi_true|^2 / (2 gamma) does not grow, and s = 0 at the
    start: the parameter error stays within its start whatever the motion excites. Shown with a 1 ms hold and the
    plain gradient (no normalisation); at 10 ms the hold's error breaks it for large gains."""
    system = system_of("paper-half-model", ADAPTIVE, "simulation.duration=1.0", "simulation.dt_ctrl=0.001",
                       "controller.adaptive.y_scale=1e6", "controller.adaptive.gain=10")
    history = run_system(system).ctrl_state.history
    errors = _parameter_error(system, history)
    assert errors.max() <= errors[0] * (1 + 1e-9) and errors[-1] < 0.7 * errors[0]


def test_the_run_folder_keeps_the_estimates_and_repeats_the_run(system_of, tmp_path):
    from closedchain import load_run
    from closedchain.output import write_run

    sets = ("simulation.duration=0.3",)
    system = system_of("paper-half-model", ADAPTIVE, *sets)
    learned = run_trials(system, build_controller(system), 2)
    write_run(learned.results[1], system, tmp_path / "t2", figures=False, controller=learned.controllers[1])
    files = {p.name for p in (tmp_path / "t2").iterdir()}
    assert {ESTIMATES_INITIAL, ESTIMATES_FINAL} <= files
    history = learned.results[1].ctrl_state.history
    with np.load(tmp_path / "t2" / ESTIMATES_FINAL) as data:
        assert list(data["names"]) == parameter_names(system.est_model) and "obj_mass" in list(data["names"])
        np.testing.assert_array_equal(data["phi"], history)
        np.testing.assert_array_equal(data["theta"], history * inertial_parameters(system.est_model))
        np.testing.assert_allclose(data["t"], np.arange(system.settings.n_ctrl + 1) * system.settings.dt_ctrl)
    # the folder's scenario.toml starts from trial 2's start: running it again repeats trial 2 exactly
    again = load_run(tmp_path / "t2").system
    assert again.scenario.controller.adaptive.initial.endswith(ESTIMATES_INITIAL)
    rerun = run_system(again, controller=build_controller(again))
    np.testing.assert_array_equal(rerun.rec.z, learned.results[1].rec.z)
    np.testing.assert_array_equal(rerun.ctrl_state.history, history)


@pytest.mark.parametrize(("override", "field"), [
    ("controller.adaptive.gain=-1.0", "controller.adaptive.gain"),
    ("controller.adaptive.gain=0.0", "controller.adaptive.gain"),
    ("controller.adaptive.min_fraction=0.0", "controller.adaptive.min_fraction"),
    ("controller.adaptive.min_fraction=1.5", "controller.adaptive.min_fraction"),
    ("controller.adaptive.gaim=1.0", "controller.adaptive.gaim"),
])
def test_bad_adaptive_settings_are_refused_naming_the_field(override, field):
    with pytest.raises(ScenarioError, match=rf"{field}"):
        load_scenario("paper", [ADAPTIVE, override])


def test_what_the_law_cannot_do_is_refused_when_built(system_of, tmp_path):
    with pytest.raises(ScenarioError, match=r"^controller\.hold: 'midpoint' is not available"):
        build_controller(system_of("paper", ADAPTIVE, "controller.hold='midpoint'"))
    with pytest.raises(ScenarioError, match=r"^controller\.adaptive\.initial: file .* does not exist"):
        build_controller(system_of("paper", ADAPTIVE, f"controller.adaptive.initial='{tmp_path / 'none.npz'}'"))
