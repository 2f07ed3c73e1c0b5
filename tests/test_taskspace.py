"""Formulation 2 (the paper's task-space equations, docs/model.md 4.2) against formulation 1 (KKT, docs/model.md 4.1).

* The closed-form parametrisation z = Z(p) lies on the constraint manifold, reproduces the model's start
  pose, and its velocity map T satisfies A T = 0 to machine precision and T = dZ/dp.
* Recursive Newton-Euler obeys the power balance d/dt (kinetic + potential energy) = qd . (tau - b qd).
* The task-space matrices are the projections of the full-coordinate ones: U = T^T M T, D = T^T S,
  b = T^T (M Tdot pd + h).
* At random consistent states (z = Z(p), zd = T pd, Baumgarte off) the KKT solve and the task-space
  equations give the same task accelerations and contact forces, and the task-space forces satisfy the
  point-contact moment identity and the object's own Newton-Euler equations.

Models: the paper's (docs/model.md §2) and random two-palm models with every symmetry broken
(tests/physics_models.py). Random p lie within 0.05 m / 0.05 rad of the paper start pose.
"""

from __future__ import annotations

import numpy as np
import pytest
from physics_models import (
    assert_close,
    constraint_terms,
    PAPER_ELBOW,
    PAPER_P0,
    PAPER_Q0,
    paper_initial_state,
    paper_model,
    random_general_model,
    random_palm_pair_model,
)

from closedchain import dynamics, kinematics
from closedchain.taskspace import (
    arm_mass_bias,
    closed_form_z,
    rnea,
    task_space_dynamics,
    task_velocity_map,
)

AGREE_RTOL = 1e-9
"""Formulation 1 vs 2: both are direct solves of well-conditioned systems (condition numbers ~1e3), so
they agree to ~1e-13; 1e-9 relative is the project's stated bound (docs/model.md 4.2)."""


def _models():
    cases = [pytest.param(paper_model(), id="paper")]
    for seed in (21, 22, 23):
        cases.append(pytest.param(random_palm_pair_model(np.random.default_rng(seed)), id=f"palms-{seed}"))
    return cases


MODELS = _models()


def _random_task_state(rng):
    """p near the paper start pose, a random task velocity [m/s, rad/s] and random torques [N m]."""
    p = PAPER_P0 + rng.uniform(-0.05, 0.05, 5)
    pd = rng.uniform(-1.5, 1.5, 5)
    tau = rng.uniform(-20.0, 20.0, 6)
    return p, pd, tau


def test_paper_start_pose_matches_model_md():
    z, zd = paper_initial_state()
    # docs/model.md prints q0 to 8 decimals: rounding error at most 5e-9 rad
    assert np.max(np.abs(z[0:6] - PAPER_Q0)) <= 5e-9
    assert np.array_equal(z[6:9], [0.0, 1.7033, 0.0])
    model = paper_model()
    assert_close(model.task_P @ z, PAPER_P0, 1e-15)
    # at rest start: zero velocity
    assert np.all(paper_initial_state(start_on_traj=False)[1] == 0.0)


@pytest.mark.parametrize("model", MODELS)
def test_closed_form_lies_on_constraint_manifold(model):
    rng = np.random.default_rng(31)
    offset = np.concatenate([np.zeros(3), model.arm_base_angle])
    for _ in range(5):
        p, _, _ = _random_task_state(rng)
        z = closed_form_z(model, p, PAPER_ELBOW)
        g, _, _ = constraint_terms(model, z, np.zeros(9))
        # a few roundings of O(1 m) quantities through acos/atan2: ~1e-15 m
        assert np.max(np.abs(g)) < 1e-13
        assert_close(model.task_P @ z + offset, p, 1e-14)
        assert np.all(np.sign(z[[1, 4]]) == PAPER_ELBOW)


@pytest.mark.parametrize("model", MODELS)
def test_velocity_map_is_the_null_space_of_the_constraints(model):
    rng = np.random.default_rng(32)
    for _ in range(5):
        p, _, _ = _random_task_state(rng)
        z = closed_form_z(model, p, PAPER_ELBOW)
        T = task_velocity_map(model, p, PAPER_ELBOW)
        _, A, _ = constraint_terms(model, z, np.zeros(9))
        # machine precision: a few ulps of the products |A| |T| = O(1)
        assert np.max(np.abs(A @ T)) < 1e-14 * np.max(np.abs(A)) * np.max(np.abs(T)) * 9
        assert_close(model.task_P @ T, np.eye(5), 1e-14)
        # T = dZ/dp by central differences (step 1e-6: truncation ~1e-12, rounding ~1e-10)
        eps = 1e-6
        fd = np.column_stack(
            [
                (closed_form_z(model, p + eps * e, PAPER_ELBOW) - closed_form_z(model, p - eps * e, PAPER_ELBOW))
                / (2 * eps)
                for e in np.eye(5)
            ]
        )
        assert_close(T, fd, 1e-8)


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_rnea_power_balance(seed):
    """d/dt (1/2 qd^T A(q) qd + V(q)) = qd . (rnea(q, qd, qdd) - damping qd) along q(t) = q + t qd + t^2/2 qdd.

    V is the kernel's gravitational potential (kinematics.potential_energy), only arm a moving.
    Fourth-order central difference with step 1e-4 s: rounding ~1e-16 |E| / h ~ 1e-9 W for energies of a
    few hundred J, truncation below that (observed: at most 3e-10 W against powers of 5-250 W).
    """
    rng = np.random.default_rng(seed)
    model = random_general_model(rng)
    z = np.concatenate([rng.uniform(-np.pi, np.pi, model.nq), rng.uniform(-1.0, 1.0, 3)])
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        idx = slice(q0, q0 + nl)
        q, qd, qdd = z[idx], rng.uniform(-2.0, 2.0, nl), rng.uniform(-3.0, 3.0, nl)

        def energy(t, q=q, qd=qd, qdd=qdd, idx=idx, a=a):
            zt = z.copy()
            zt[idx] = q + t * qd + 0.5 * t**2 * qdd
            vt = qd + t * qdd
            mass, _ = arm_mass_bias(model, a, zt[idx], vt)
            return 0.5 * vt @ mass @ vt + kinematics.potential_energy(model, zt)

        eps = 1e-4
        rate = (-energy(2 * eps) + 8 * energy(eps) - 8 * energy(-eps) + energy(-2 * eps)) / (12 * eps)
        power = qd @ (rnea(model, a, q, qd, qdd) - model.joint_damping[idx] * qd)
        assert abs(rate - power) <= 1e-8 * max(1.0, abs(power))


@pytest.mark.parametrize("model", MODELS)
def test_task_space_matrices_are_projections(model):
    """U = T^T M T, D = T^T S and b = T^T (M Tdot pd + h) (docs/model.md §5) with formulation 1's M, h."""
    rng = np.random.default_rng(33)
    S = np.vstack([np.eye(6), np.zeros((3, 6))])
    for _ in range(3):
        p, pd, tau = _random_task_state(rng)
        z = closed_form_z(model, p, PAPER_ELBOW)
        T = task_velocity_map(model, p, PAPER_ELBOW)
        zd = T @ pd
        M, hv = np.empty((9, 9)), np.empty(9)
        kinematics.mass_and_bias(model, z, zd, M, hv)
        _, A, adzd = constraint_terms(model, z, zd)
        # Tdot pd: the acceleration with p'' = 0 on the manifold, [A; P] w = [-Adot zd; 0]
        w = np.linalg.solve(np.vstack([A, model.task_P]), np.concatenate([-adzd, np.zeros(5)]))
        ts = task_space_dynamics(model, z, zd, tau)
        assert_close(ts.U, T.T @ M @ T, AGREE_RTOL)
        assert_close(ts.D, T.T @ S, AGREE_RTOL)
        assert_close(ts.b, T.T @ (M @ w + hv), AGREE_RTOL)
        assert_close(ts.U, ts.U.T, 1e-14)
        assert np.linalg.eigvalsh(ts.U)[0] > 0.0


def _palm_terms(model, z, a):
    """(R sigma, d_i, v(phi_i)) at z, from the model data only."""
    phi = model.arm_base_angle[a] + np.sum(z[3 * a : 3 * a + 3])
    rs = model.obj_radius * model.palm_sigma[a]
    return rs, model.palm_c[a] + rs * (phi - z[8]), np.array([-np.sin(phi), np.cos(phi)])


@pytest.mark.parametrize("model", MODELS)
def test_kkt_agrees_with_task_space(model):
    kkt_model = model._replace(baumgarte=0.0)
    rng = np.random.default_rng(34)
    mo, io = model.obj_mass, model.obj_inertia
    for _ in range(4):
        p, pd, tau = _random_task_state(rng)
        z = closed_form_z(model, p, PAPER_ELBOW)
        zd = task_velocity_map(model, p, PAPER_ELBOW) @ pd
        zdd, lam = dynamics.forward_dynamics(kkt_model, z, zd, tau)
        ts = task_space_dynamics(model, z, zd, tau)

        pdd = model.task_P @ zdd
        # object and palm accelerations differ by orders of magnitude (light palms): compare each on its own scale
        assert_close(ts.pdd[0:3], pdd[0:3], AGREE_RTOL)
        assert_close(ts.pdd[3:5], pdd[3:5], AGREE_RTOL)
        assert_close(ts.lam, lam, AGREE_RTOL)

        lam_i = ts.lam.reshape(2, 2)
        force_scale = max(1.0, float(np.max(np.abs(ts.F))))
        lever = np.empty((2, 2))
        for a in range(2):
            rs, d, v = _palm_terms(model, z, a)
            # point contact: the moment about the wrist is the contact force's, d v(phi) . lam
            assert_close(ts.F[a, 2], d * v @ lam_i[a], AGREE_RTOL, scale=force_scale)
            lever[a] = -rs * v  # C_i - O
        # the object's own Newton-Euler equations, with the task-space forces
        assert_close(mo * ts.pdd[0:2], lam_i.sum(axis=0) + mo * model.gravity, AGREE_RTOL, scale=force_scale)
        moment = sum(lever[a, 0] * lam_i[a, 1] - lever[a, 1] * lam_i[a, 0] for a in range(2))
        assert_close(io * ts.pdd[2], moment, AGREE_RTOL, scale=force_scale * model.obj_radius)


def test_task_space_rejects_other_structures():
    model = random_general_model(np.random.default_rng(51))
    with pytest.raises(ValueError):
        task_space_dynamics(model, np.zeros(model.nz), np.zeros(model.nz), np.zeros(model.nq))
    weld = paper_model()._replace(grasp_type=np.array([0, 1], dtype=np.int64))
    with pytest.raises(ValueError):
        closed_form_z(weld, PAPER_P0, PAPER_ELBOW)
