"""Adaptive computed torque on the spatial chain (closedchain.spatial.adaptive).

The regressor's columns come from unit models of the chain's own kernels, so with the true scales they give back
the plant's mass matrix and bias; its Christoffel term makes Mdot - 2 C skew (the property Slotine and Li's
Lyapunov function needs), checked against finite differences of M. The reference acceleration is the rate of the
reference velocity T(x) xi_r along the motion (finite differences). With a perfect model the law is the plain
law where s = 0, and elsewhere V = 1/2 s^T Mx s falls as -s^T Mx K s (finite differences of Mx). With the paper's
half model the estimates approach the truth over a run and the error is far below the plain law's. Run folders
keep the estimates, trial folders rerun their trials to the last bit, and bad settings are refused by name.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_spatial_arm import random_arm
from test_spatial_chain import random_chain
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.cli import app
from closedchain.control.base import Measurement
from closedchain.learning import run_trials
from closedchain.spatial import adaptive as ad
from closedchain.spatial.chain import chain_terms_at, forward_dynamics, integrate_pose, projected
from closedchain.spatial.control import spatial_ct_state
from closedchain.spatial.control import step as ct_step
from closedchain.spatial.controllers import spatial_controller
from closedchain.spatial.run import simulate_spatial
from closedchain.spatial.urdf import robot_data_distribution

runner = CliRunner()
ADAPTIVE = "controller.type='spatial_computed_torque_adaptive'"
HALF = "controller.est_scale=0.5"


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _system(*overrides: str):
    return compile_scenario(load_scenario("spatial-two-arm", list(overrides)))


def _random_model(plant, rng):
    """The plant with every link mass, link inertia, the object's mass and inertia scaled by its own random factor
    in [0.3, 1.7], and phi_true = theta_plant / theta_model (the scales that make the model the plant)."""
    arms = plant.arms
    nq = plant.nq
    f = rng.uniform(0.3, 1.7, 2 * nq + 2)
    model = plant._replace(arms=arms._replace(link_mass=arms.link_mass * f[:nq],
                                              link_inertia=arms.link_inertia * f[nq:2 * nq, None, None]),
                           obj_mass=plant.obj_mass * f[-2], obj_inertia=plant.obj_inertia * f[-1])
    return model, 1.0 / f


def _random_state(plant, x0, rng):
    """A general state near x0 (the regressor does not need the welds closed): joints moved, the object turned,
    a random twist."""
    x = x0.copy()
    x[: plant.nq] += rng.uniform(-0.3, 0.3, plant.nq)
    quat = rng.normal(size=4)
    x[plant.nq + 3:] = quat / np.linalg.norm(quat)
    return x, rng.uniform(-1.0, 1.0, plant.nv)


def _state_on_welds(plant, x0, rng):
    """A configuration on the welds near x0 (joints moved, then projected), at rest."""
    x = x0.copy()
    x[: plant.nq] += rng.uniform(-0.1, 0.1, plant.nq)
    return projected(plant, x, np.zeros(plant.nv))[0]


def _moved(plant, x, nu, dt):
    out = np.empty_like(x)
    integrate_pose(plant, x, nu, dt, out)
    return out


# --- the regressor ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_regressor_with_the_true_scales_is_the_plants_mass_matrix_and_bias(seed):
    system = _system()
    plant = system.chain
    rng = np.random.default_rng(seed)
    model, phi_true = _random_model(plant, rng)
    x, nu = _random_state(plant, system.x0, rng)
    acc = rng.uniform(-3.0, 3.0, plant.nv)
    Y, Mhat = ad.regressor_at(model, phi_true, x, nu, nu, acc)
    ws = chain_terms_at(plant, x, nu)
    M, h = ws.M.copy(), ws.h.copy()
    damping = np.r_[plant.arms.joint_damping * nu[: plant.nq], np.zeros(6)]  # known, not adapted
    # rounding of sums of 26 columns of O(10) entries (observed: at most 4e-16 relative)
    assert np.max(np.abs(Mhat - M)) < 1e-10 * np.max(np.abs(M))
    expected = M @ acc + h - damping  # at nu_r = nu the Christoffel term is the whole velocity term
    assert np.max(np.abs(Y @ phi_true - expected)) < 1e-10 * np.max(np.abs(expected))
    assert Y.shape == (plant.nv, 2 * plant.nq + 2)


@pytest.mark.parametrize("seed", [4, 5])
def test_the_christoffel_term_makes_mdot_minus_2c_skew(seed):
    """w^T Mdot w = 2 w^T C(nu) w for any w: Mdot by central differences along nu (the object's turn exact)."""
    system = _system()
    plant = system.chain
    rng = np.random.default_rng(seed)
    model, phi_true = _random_model(plant, rng)
    x, nu = _random_state(plant, system.x0, rng)
    zero = np.zeros(plant.nv)
    g_part = ad.regressor_at(model, phi_true, x, nu, zero, zero)[0] @ phi_true
    eps = 1e-6
    Mdot = (chain_terms_at(plant, _moved(plant, x, nu, eps), nu).M.copy()
            - chain_terms_at(plant, _moved(plant, x, nu, -eps), nu).M.copy()) / (2 * eps)
    for _ in range(3):
        w = rng.uniform(-1.0, 1.0, plant.nv)
        Cw = ad.regressor_at(model, phi_true, x, nu, w, zero)[0] @ phi_true - g_part
        lhs, rhs = w @ Mdot @ w, 2.0 * w @ Cw
        # central differences: error O(eps^2) plus rounding 1e-16 / eps (observed at most 3e-11 relative)
        assert abs(lhs - rhs) < 1e-6 * (abs(lhs) + np.linalg.norm(Mdot) * (w @ w))
    # the object's rotation alone: the polarised (symmetric) form would break it
    w = np.r_[np.zeros(plant.nq + 3), rng.uniform(-1.0, 1.0, 3)]
    Cw = ad.regressor_at(model, phi_true, x, nu, w, zero)[0] @ phi_true - g_part
    assert abs(w @ Mdot @ w - 2.0 * w @ Cw) < 1e-6 * np.linalg.norm(Mdot) * (w @ w)


@pytest.mark.parametrize("seed", [6, 7])
def test_the_reference_acceleration_is_the_rate_of_the_reference_velocity_along_the_welds(seed):
    system = _system(HALF)
    plant, model = system.chain, system.controller.model
    rng = np.random.default_rng(seed)
    x = _state_on_welds(plant, system.x0, rng)
    B, _, _ = ad.reference_rates_at(model, x, np.zeros(plant.nv), np.zeros(6), np.zeros(6))
    nu = B @ rng.uniform(-1.0, 1.0, 6)  # a motion along the welds
    xi_r, xid_r = rng.uniform(-1.0, 1.0, 6), rng.uniform(-2.0, 2.0, 6)
    T, nu_r, nud_r = ad.reference_rates_at(model, x, nu, xi_r, xid_r)
    ws = chain_terms_at(plant, x, nu)
    assert T.shape == (plant.nv, 6)  # square arms: the tangent map is the twist map alone
    assert np.max(np.abs(ws.A @ T)) < 1e-12  # T moves along the welds (observed 2e-15)
    assert np.array_equal(T[plant.nq:], np.eye(6)) and np.allclose(nu_r, T @ xi_r, rtol=0, atol=1e-14)
    eps = 1e-6
    T_plus = ad.reference_rates_at(model, _moved(plant, x, nu, eps), nu, xi_r, xid_r)[0]
    T_minus = ad.reference_rates_at(model, _moved(plant, x, nu, -eps), nu, xi_r, xid_r)[0]
    fd = (T_plus @ (xi_r + eps * xid_r) - T_minus @ (xi_r - eps * xid_r)) / (2 * eps)
    # central differences, O(eps^2) and 1e-16 / eps (observed at most 2.2e-10 of |nud_r| ~ 23)
    assert np.max(np.abs(fd - nud_r)) < 1e-6 * np.max(np.abs(nud_r))


# --- the law with a perfect model -----------------------------------------------------------------------------------


def _step(controller, state, t, x, nu):
    tau, state, _ = controller.step(state, Measurement(0, t, x, nu, np.zeros(len(state.lam))))
    return tau


@pytest.mark.parametrize("seed", [8, 9])
def test_with_a_perfect_model_the_law_is_the_plain_law_where_s_is_zero(seed):
    system = _system(ADAPTIVE, "controller.adaptive.train=false")
    plant = system.chain
    controller = spatial_controller(system)
    rng = np.random.default_rng(seed)
    x = _state_on_welds(plant, system.x0, rng)
    t = float(rng.uniform(0.0, 2.0))
    state = controller.init()
    _step(controller, state, t, x, np.zeros(plant.nv))  # xi_r depends on (t, x) only
    nu = state.work.B @ state.work.xi_r
    tau = _step(controller, state, t, x, nu)
    assert np.max(np.abs(state.work.s)) < 1e-12
    law_state = spatial_ct_state(system.controller)
    tau_law = np.zeros(plant.nq)
    ct_step(system.controller, law_state, 0, t, x, nu, np.zeros(plant.nc), tau_law)
    # two computations of M nudot + h (unit models summed, against one Newton-Euler pass): rounding (observed 2e-15)
    assert np.max(np.abs(tau - tau_law)) < 1e-10 * np.max(np.abs(tau_law))
    assert np.max(np.abs(state.lam - law_state.lam)) < 1e-10 * np.max(np.abs(law_state.lam))


@pytest.mark.parametrize("seed", [10, 11])
def test_with_a_perfect_model_the_lyapunov_function_falls_as_minus_s_mx_k_s(seed):
    """V = 1/2 s^T Mx s, Mx = T^T M T: on the plant, Vdot = s^T Mx sd + 1/2 s^T Mxdot s = -s^T Mx K s, where
    sd = xid - xid_r; Mxdot by central differences along the motion."""
    system = _system(ADAPTIVE, "controller.adaptive.train=false")
    plant = system.chain
    controller = spatial_controller(system)
    rng = np.random.default_rng(seed)
    x = _state_on_welds(plant, system.x0, rng)
    state = controller.init()
    t = float(rng.uniform(0.0, 2.0))
    _step(controller, state, t, x, np.zeros(plant.nv))
    nu = state.work.B @ rng.uniform(-0.5, 0.5, 6)
    tau = _step(controller, state, t, x, nu)
    w = state.work
    s, xid_r, k_gain = w.s.copy(), w.xid_r.copy(), controller.settings.k_gain
    nudot, _ = forward_dynamics(plant, x, nu, tau)
    sd = nudot[plant.nq:] - xid_r

    def mx(at):
        T = ad.reference_rates_at(plant, at, nu, np.zeros(6), np.zeros(6))[0]
        return T.T @ chain_terms_at(plant, at, nu).M @ T

    eps = 1e-6
    Mx = mx(x)
    Mx_dot = (mx(_moved(plant, x, nu, eps)) - mx(_moved(plant, x, nu, -eps))) / (2 * eps)
    v_dot = s @ Mx @ sd + 0.5 * s @ Mx_dot @ s
    target = -s @ Mx @ (k_gain * s)
    # central differences (observed at most 7e-11 relative)
    assert abs(v_dot - target) < 1e-6 * abs(target)


# --- closed loop ------------------------------------------------------------------------------------------------------


def _run(system):
    controller = spatial_controller(system)
    return controller, simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings)


def test_with_a_perfect_model_adaptation_neither_drifts_nor_degrades_the_law():
    _, plain = _run(_system())
    _, run = _run(_system(ADAPTIVE))
    a, b = plain.metrics(), run.metrics()
    history = run.ctrl_state.history
    assert np.all(np.isfinite(history)) and np.array_equal(history[0], np.ones(history.shape[1]))
    # measured: the scales stay within 0.030 of 1; position 0.278 -> 0.232 mm, orientation 5.12 -> 4.11 mrad
    assert np.max(np.abs(history - 1.0)) < 0.05
    assert b["max_position_error"] < 1.1 * a["max_position_error"]
    assert b["max_orientation_error"] < 1.1 * a["max_orientation_error"]
    assert b["contact_held"] and b["max_constraint_residual"] < 1e-6


def test_with_half_the_model_the_estimates_approach_the_truth_and_the_error_falls():
    _, plain = _run(_system(HALF))
    controller, run = _run(_system(HALF, ADAPTIVE))
    history = run.ctrl_state.history
    error = np.linalg.norm(history - 2.0, axis=1)  # the truth: phi = 2 for every parameter
    masses = [i for i, n in enumerate(controller.names) if "mass" in n]
    mass_error = np.linalg.norm(history[:, masses] - 2.0, axis=1)
    a, b = plain.metrics(), run.metrics()
    # measured: |phi - 2| 5.10 -> 3.93, of the 13 masses 3.61 -> 1.61 (the inertias are hardly excited: they stay
    # within 0.04 of 1); position 28.4 -> 11.3 mm, orientation 35.5 -> 16.6 mrad
    assert error[-1] < 0.85 * error[0] and mass_error[-1] < 0.6 * mass_error[0]
    assert b["max_position_error"] < 0.5 * a["max_position_error"]
    assert b["max_orientation_error"] < 0.6 * a["max_orientation_error"]
    assert b["contact_held"]
    assert list(controller.names[:2]) == ["link_mass[0]", "link_mass[1]"] and len(controller.names) == 26


def test_over_trials_each_starts_from_the_last_ones_estimates():
    system = _system(HALF, ADAPTIVE)
    trials = run_trials(system, spatial_controller(system), 3)
    ends = trials.end_weights
    errors = [np.linalg.norm(e - 2.0) for e in ends]
    for k in range(2):
        assert np.array_equal(trials.controllers[k + 1].initial, ends[k])
    # measured: |phi - 2| 3.928, 3.919, 3.911 (from 5.10); position 11.3, 0.400, 0.276 mm (the perfect model's
    # plain law: 0.278 mm)
    assert errors[2] < errors[1] < errors[0] < np.linalg.norm(np.ones(26))
    pos = [m["max_position_error"] for m in trials.metrics]
    assert pos[2] < 0.05 * pos[0] and all(m["contact_held"] for m in trials.metrics)


def test_the_interpreted_tier_gives_the_compiled_run_to_the_last_bit(monkeypatch):
    system = _system(HALF, ADAPTIVE, "simulation.duration=0.05")
    runs = {}
    for mode in ("interpreted", "compiled"):
        monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", mode)
        runs[mode] = _run(system)[1]
    a, b = runs["interpreted"], runs["compiled"]
    for field in a.rec._fields:
        assert np.array_equal(getattr(a.rec, field), getattr(b.rec, field), equal_nan=True), field
    assert np.array_equal(a.ctrl_state.history, b.ctrl_state.history)
    assert not np.array_equal(a.ctrl_state.history[-1], a.ctrl_state.history[0])  # it did adapt


# --- redundant arms (spatial-panda; random arms of 6, 8 and 7 joints) -------------------------------------------------

installed = pytest.mark.skipif(robot_data_distribution() is None,
                               reason="spatial-panda needs example-robot-data (the robots extra)")


def _panda(*overrides: str):
    return compile_scenario(load_scenario("spatial-panda", list(overrides)))


def _redundant_case(name, rng):
    """(model, x on the welds): the Pandas' half model, or random arms of 6, 8 and 7 joints (prismatic joints
    among them) welded to a random box (a square arm, one with a two-dimensional self-motion, one with one)."""
    if name == "spatial-panda":
        if robot_data_distribution() is None:
            pytest.skip("spatial-panda needs example-robot-data (the robots extra)")
        system = _panda(HALF)
        return system.controller.model, _state_on_welds(system.chain, system.x0, rng)
    return random_chain(rng, [random_arm(rng, f"a{a}", n=n) for a, n in enumerate((6, 8, 7))])


@pytest.mark.parametrize("name", ["spatial-panda", "arms-6-8-7"])
def test_the_redundant_reference_moves_along_the_welds_and_nud_r_is_its_rate(name):
    """B = [T, P]: T the twist map through the plain law's J^+, P = 1 - J^+ J each arm's self-motion projector;
    nud_r against central differences of B(x) xi_r(t) along a motion on the welds (xi_r's tail: z)."""
    rng = np.random.default_rng(sum(map(ord, name)))
    model, x = _redundant_case(name, rng)
    nq, nb = model.nq, 6 + model.nq
    assert ad.self_motion_size(model) == nq
    B = ad.reference_rates_at(model, x, np.zeros(model.nv), np.zeros(nb), np.zeros(nb))[0]
    nu = B @ rng.uniform(-1.0, 1.0, nb)  # a motion along the welds, self-motions included
    xi_r, xid_r = rng.uniform(-1.0, 1.0, nb), rng.uniform(-2.0, 2.0, nb)
    B, nu_r, nud_r = ad.reference_rates_at(model, x, nu, xi_r, xid_r)
    P = B[:nq, 6:]
    # rounding of 6 x 6 Cholesky solves of O(1) numbers (observed at most 6e-14)
    assert np.max(np.abs(chain_terms_at(model, x, nu).A @ B)) < 1e-12
    assert np.max(np.abs(P - P.T)) < 1e-12 and np.max(np.abs(P @ P - P)) < 1e-12
    assert abs(np.trace(P) - np.sum(model.arms.arm_nl - 6)) < 1e-12  # its rank: each arm's joints beyond 6
    assert np.max(np.abs(P @ B[:nq, :6])) < 1e-12  # T's joint rates are the minimum-norm ones (J^+)
    arm_of = np.repeat(np.arange(model.n_arms), model.arms.arm_nl)
    assert np.all(P[arm_of[:, None] != arm_of[None, :]] == 0.0) and np.all(B[nq:, 6:] == 0.0)
    assert np.max(np.abs(nu_r - B @ xi_r)) < 1e-13
    eps = 1e-6
    B_plus = ad.reference_rates_at(model, _moved(model, x, nu, eps), nu, xi_r, xid_r)[0]
    B_minus = ad.reference_rates_at(model, _moved(model, x, nu, -eps), nu, xi_r, xid_r)[0]
    fd = (B_plus @ (xi_r + eps * xid_r) - B_minus @ (xi_r - eps * xid_r)) / (2 * eps)
    # central differences, O(eps^2) and 1e-16 / eps (observed 5e-10 of |nud_r| for the Pandas, 3.5e-9 for the
    # random arms)
    assert np.max(np.abs(fd - nud_r)) < 1e-6 * np.max(np.abs(nud_r))


def _panda_law(seed):
    """(system, controller, state, x, t, rng): the adaptive law on the Pandas with a perfect model, not adapting,
    stepped once at rest at a random configuration on the welds x and time t (which sets xi_r and z)."""
    system = _panda(ADAPTIVE, "controller.adaptive.train=false")
    controller = spatial_controller(system)
    rng = np.random.default_rng(seed)
    x = _state_on_welds(system.chain, system.x0, rng)
    t = float(rng.uniform(0.0, 2.0))
    state = controller.init()
    _step(controller, state, t, x, np.zeros(system.chain.nv))
    return system, controller, state, x, t, rng


@installed
def test_redundant_arms_with_a_perfect_model_where_s_is_zero_differ_from_the_plain_law_by_the_projectors_turn():
    """At s = 0 both laws give the object the same acceleration and so the same weld wrenches; the joints differ
    by P Jdot^T mu (the self-motion reference's rate, which the plain posture task leaves out), so the torques
    by M P Jdot^T mu."""
    system, controller, state, x, t, _ = _panda_law(13)
    plant = system.chain
    nq = plant.nq
    nu = state.work.B @ state.work.xi_r  # xi_r and z depend on (t, x) only: s = 0
    tau = _step(controller, state, t, x, nu)
    w = state.work
    assert np.max(np.abs(w.s)) < 1e-12 and np.max(np.abs(nu - w.nu_r)) < 1e-12
    assert np.array_equal(controller.settings.k_gain[6:], np.full(nq, 5.0))  # gain_pair(25, 10): 5 and 5 /s
    law_state = spatial_ct_state(system.controller)
    tau_law = np.zeros(nq)
    ct_step(system.controller, law_state, 0, t, x, nu, np.zeros(plant.nc), tau_law)
    turn = w.B[:nq, 6:] @ w.jt_mu
    M = chain_terms_at(plant, x, nu).M[:nq, :nq]
    # two computations of M nudot + h (unit models summed, against one Newton-Euler pass): rounding (observed 2e-15)
    assert np.max(np.abs(state.lam - law_state.lam)) < 1e-10 * np.max(np.abs(law_state.lam))
    assert np.max(np.abs(w.nud_r[:nq] - law_state.qdd - turn)) < 1e-10 * np.max(np.abs(law_state.qdd))
    assert np.max(np.abs(tau - tau_law - M @ turn)) < 1e-10 * np.max(np.abs(tau_law))
    assert np.max(np.abs(turn)) > 1e-3 * np.max(np.abs(law_state.qdd))  # the term is there (observed 11 %)


@installed
def test_redundant_arms_with_a_perfect_model_the_lyapunov_function_falls_as_minus_s_m_b_k_s():
    """V = 1/2 (nu - nu_r)^T M (nu - nu_r) on the Pandas, where nu - nu_r = B s on the welds: on the plant
    Vdot = (nu - nu_r)^T M (nudot - nud_r) + 1/2 (nu - nu_r)^T Mdot (nu - nu_r) = -(B s)^T M B K s (the weld
    wrenches do no work along B; Mdot - 2 C is skew); Mdot by central differences along the motion."""
    system, controller, state, x, t, rng = _panda_law(14)
    plant = system.chain
    nu = state.work.B @ rng.uniform(-0.5, 0.5, state.work.B.shape[1])
    tau = _step(controller, state, t, x, nu)
    w = state.work
    s_nu = nu - w.nu_r
    assert np.max(np.abs(s_nu - w.B @ w.s)) < 1e-12 and np.max(np.abs(w.s[6:])) > 0.01  # a self-motion error
    nudot, _ = forward_dynamics(plant, x, nu, tau)
    eps = 1e-6
    M = chain_terms_at(plant, x, nu).M.copy()
    M_dot = (chain_terms_at(plant, _moved(plant, x, nu, eps), nu).M.copy()
             - chain_terms_at(plant, _moved(plant, x, nu, -eps), nu).M.copy()) / (2 * eps)
    v_dot = s_nu @ M @ (nudot - w.nud_r) + 0.5 * s_nu @ M_dot @ s_nu
    target = -s_nu @ M @ w.a_fb
    # central differences (observed 8e-12 relative)
    assert abs(v_dot - target) < 1e-6 * abs(target)


PANDA_SECOND = "simulation.duration=1.0"


@installed
def test_redundant_arms_with_a_perfect_model_adaptation_neither_drifts_nor_degrades_the_law():
    _, plain = _run(_panda(PANDA_SECOND))
    _, run = _run(_panda(ADAPTIVE, PANDA_SECOND))
    a, b = plain.metrics(), run.metrics()
    history = run.ctrl_state.history
    assert np.all(np.isfinite(history)) and history.shape[1] == 30
    # measured over 1 s: the scales stay within 0.015 of 1; position 0.078 -> 0.059 mm, orientation 0.214 ->
    # 0.207 mrad, |y - y_d| 0.62 -> 0.65 N (over 2 s: 0.090 -> 0.059 mm, 0.302 -> 0.336 mrad)
    assert np.max(np.abs(history - 1.0)) < 0.05
    assert b["max_position_error"] < 1.1 * a["max_position_error"]
    assert b["max_orientation_error"] < 1.1 * a["max_orientation_error"]
    assert b["max_abs_internal_force_error"] < 1.2 * a["max_abs_internal_force_error"]
    assert b["contact_held"] and b["max_constraint_residual"] < 1e-6


@installed
def test_redundant_arms_with_half_the_model_the_errors_and_the_estimates_fall_over_trials():
    _, plain = _run(_panda(HALF, PANDA_SECOND))
    system = _panda(HALF, ADAPTIVE, PANDA_SECOND)
    trials = run_trials(system, spatial_controller(system), 3)
    names = trials.controllers[0].names
    masses = [i for i, n in enumerate(names) if "mass" in n]
    start = np.ones(len(names))
    ends = trials.end_weights
    errors = [np.linalg.norm(e - 2.0) for e in ends]  # the truth: phi = 2 for every parameter
    # measured: |phi - 2| 5.477 -> 4.489, 4.484, 4.479; of the 15 masses 3.87 -> 2.30; position 25.2 mm (the plain
    # law) -> 10.3, 0.196, 0.201 mm; orientation 13.4 -> 4.56, 2.41, 2.11 mrad
    assert errors[2] < errors[1] < errors[0] < np.linalg.norm(start - 2.0)
    assert np.linalg.norm(ends[0][masses] - 2.0) < 0.7 * np.linalg.norm(start[masses] - 2.0)
    pos = [m["max_position_error"] for m in trials.metrics]
    ori = [m["max_orientation_error"] for m in trials.metrics]
    a = plain.metrics()
    assert pos[0] < 0.5 * a["max_position_error"] and ori[0] < 0.5 * a["max_orientation_error"]
    assert pos[2] < 0.05 * pos[0] and ori[2] < ori[1] < ori[0]
    assert all(m["contact_held"] for m in trials.metrics)


# --- the command line ------------------------------------------------------------------------------------------------


def test_run_saves_the_estimates_and_train_writes_trial_folders_that_rerun_bit_for_bit(tmp_path):
    run_dir = tmp_path / "run"
    done = _invoke("run", "spatial-two-arm", "--set", HALF, "--set", ADAPTIVE, "--set", "simulation.duration=0.2",
                   "--out", str(run_dir), "-q")
    assert done.exit_code == 0, done.output
    with np.load(run_dir / "adaptive_estimates.npz") as data:
        assert data["phi"].shape == (21, 26) and np.array_equal(data["phi"][0], np.ones(26))
        assert list(data["names"][-2:]) == ["obj_mass", "obj_inertia"]
        assert np.allclose(data["theta"], data["phi"] * data["theta_est"], rtol=0, atol=0)
    assert 'initial = "adaptive_estimates_initial.npz"' in (run_dir / "scenario.toml").read_text()

    out = tmp_path / "train"
    done = _invoke("train", "spatial-two-arm", "--learner", "adaptive", "--set", HALF, "--set",
                   "simulation.duration=0.3", "--trials", "2", "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    assert "learning curve" in done.output and "parameter estimates" in done.output
    for k in (1, 2):
        for name in ("trajectory.csv", "metrics.json", "scenario.toml", "adaptive_estimates_initial.npz",
                     "adaptive_estimates.npz"):
            assert (out / f"trial-{k}" / name).is_file(), (k, name)
    with np.load(out / "trial-1" / "adaptive_estimates.npz") as end_1, \
            np.load(out / "trial-2" / "adaptive_estimates_initial.npz") as start_2:
        assert np.array_equal(end_1["phi"][-1], start_2["phi"][0])
    assert (out / "adaptive_estimates.npz").read_bytes() == (out / "trial-2" / "adaptive_estimates.npz").read_bytes()
    again = tmp_path / "again"
    rerun = _invoke("run", str(out / "trial-2" / "scenario.toml"), "--out", str(again), "-q")
    assert rerun.exit_code == 0, rerun.output
    assert (again / "trajectory.csv").read_bytes() == (out / "trial-2" / "trajectory.csv").read_bytes()
    with np.load(again / "adaptive_estimates.npz") as a, np.load(out / "trial-2" / "adaptive_estimates.npz") as b:
        assert np.array_equal(a["phi"], b["phi"])
    m_a, m_b = (json.loads((f / "metrics.json").read_text()) for f in (again, out / "trial-2"))
    m_a.pop("wall_time_s"), m_b.pop("wall_time_s")
    assert m_a == m_b


@pytest.mark.parametrize("args, words", [
    (["run", "spatial-two-arm", "--set", ADAPTIVE, "--set", "controller.adaptive.gain=0"], "controller.adaptive.gain"),
    (["run", "spatial-two-arm", "--set", ADAPTIVE, "--set", "controller.adaptive.min_fraction=2"],
     "controller.adaptive.min_fraction"),
    (["run", "spatial-two-arm", "--set", ADAPTIVE, "--set", "controller.adaptive.bogus=1"], "bogus"),
    (["run", "spatial-two-arm", "--set", ADAPTIVE, "--set", "controller.adaptive.initial='/nonexistent/e.npz'"],
     "controller.adaptive.initial"),
    (["train", "spatial-two-arm", "--learner", "adaptive", "--set", "controller.type='spatial_computed_torque_nn'"],
     "spatial_computed_torque_adaptive"),
])
def test_bad_settings_are_refused_by_name_with_exit_2_and_no_files(tmp_path, args, words):
    done = _invoke(*args, "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and words in done.output, done.output
    assert not (tmp_path / "out").exists()


def test_estimates_of_another_model_are_refused_by_name(tmp_path):
    bad = tmp_path / "e.npz"
    np.savez(bad, phi=np.ones((1, 3)), names=np.array(["a", "b", "c"]))
    done = _invoke("run", "spatial-two-arm", "--set", ADAPTIVE, "--set", f"controller.adaptive.initial='{bad}'",
                   "--out", str(tmp_path / "out"))
    assert done.exit_code == 2 and "controller.adaptive.initial" in done.output and "26" in done.output, done.output
    assert not (tmp_path / "out").exists()
