"""Physics facts of the compiled kinematics, constraint and mass-matrix kernels (formulation 1).

* Point Jacobians and their velocity products (kinematics) against central finite differences.
* The constraint Jacobian A = dg/dz and Adot zd (contact) against central finite differences, for the
  paper model (at its start pose and at random states) and for random general models (mixed grasps).
* The mass matrix M (kinematics.mass_and_bias) is symmetric positive definite, and its arm blocks and bias
  equal an independent recursive Newton-Euler computation (closedchain.taskspace.rnea).

Finite differences use the fourth-order central stencil (-f(2h) + 8 f(h) - 8 f(-h) + f(-2h)) / 12h with
h = 1e-4: truncation h^4 |f^(5)| / 30 ~ 3e-18 |f^(5)| and rounding ~1e-16 |f| / h = 1e-12 |f|. The
functions are positions of a few metres (reach below 8 m) along paths with link rates up to ~10 rad/s,
so |f^(5)| <~ 8 * 10^5 and both errors stay below ~1e-11 of the compared quantity's scale (observed:
at most 1e-11). The tolerance, 1e-8 of that scale, leaves a factor of ~1000.
"""

from __future__ import annotations

import numpy as np
import pytest
from physics_models import (
    assert_close,
    constraint_terms,
    paper_initial_state,
    paper_model,
    random_general_model,
    random_state,
)

from closedchain import kinematics
from closedchain.taskspace import arm_mass_bias, rnea

EPS = 1e-4
"""Finite-difference step [rad, m, or s along a velocity]."""
FD_RTOL = 1e-8
"""Finite-difference tolerance relative to the compared quantity's scale (see the module docstring)."""

GENERAL_SEEDS = [11, 12, 13, 14, 15, 16]


def _general_cases():
    cases = []
    for seed in GENERAL_SEEDS:
        rng = np.random.default_rng(seed)
        model = random_general_model(rng)
        z, zd = random_state(rng, model)
        cases.append(pytest.param(model, z, zd, id=f"general-{seed}"))
    return cases


def _paper_cases():
    model = paper_model()
    z0, zd0 = paper_initial_state()
    rng = np.random.default_rng(7)
    z, zd = random_state(rng, model)
    return [pytest.param(model, z0, zd0, id="paper-start"), pytest.param(model, z, zd, id="paper-random")]


ALL_CASES = _paper_cases() + _general_cases()


def _frames(model, z, a):
    nl = int(model.arm_nl[a])
    theta, omega, P = np.empty(nl), np.empty(nl), np.empty((nl + 1, 2))
    kinematics.arm_frames(model, z, np.zeros(model.nz), a, theta, omega, P)
    return theta, P


def _point(model, z, a, k, s, w):
    theta, P = _frames(model, z, a)
    out = np.empty(2)
    kinematics.link_point(model, a, k, s, w, theta, P, out)
    return out


def _point_jacobian(model, z, a, k, s, w):
    theta, P = _frames(model, z, a)
    J = np.empty((2, int(model.arm_nl[a])))
    kinematics.point_jacobian(k, _point(model, z, a, k, s, w), P, J)
    return J


def _derivative(fn):
    """d/dt fn(t) at t = 0 by the fourth-order central stencil with step EPS."""
    return (-fn(2 * EPS) + 8 * fn(EPS) - 8 * fn(-EPS) + fn(-2 * EPS)) / (12 * EPS)


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_point_jacobian_matches_finite_differences(model, z, zd):
    rng = np.random.default_rng(3)
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        for k in range(nl):
            s, w = rng.uniform(-0.5, 1.5) * model.link_len[q0 + k], rng.uniform(-0.3, 0.3)
            unit = np.eye(model.nz)[q0 : q0 + nl]
            fd = np.column_stack([_derivative(lambda t, e=e: _point(model, z + t * e, a, k, s, w)) for e in unit])
            assert_close(_point_jacobian(model, z, a, k, s, w), fd, FD_RTOL)


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_point_velocity_product_matches_finite_differences(model, z, zd):
    """Jdot qd is the derivative of J(q + t qd) qd at t = 0 (a material point, so q'' = 0 on that path)."""
    rng = np.random.default_rng(4)
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        qd = zd[q0 : q0 + nl]
        theta, omega, P = np.empty(nl), np.empty(nl), np.empty((nl + 1, 2))
        kinematics.arm_frames(model, z, zd, a, theta, omega, P)
        for k in range(nl):
            s, w = rng.uniform(-0.5, 1.5) * model.link_len[q0 + k], rng.uniform(-0.3, 0.3)
            acc = np.empty(2)
            kinematics.point_bias_acc(model, a, k, _point(model, z, a, k, s, w), theta, omega, P, acc)
            dJ = _derivative(lambda t, s=s, w=w, k=k: _point_jacobian(model, z + t * zd, a, k, s, w))
            # scale: |Jdot qd| ~ reach |qd|^2, so compare relative to that product
            assert_close(acc, dJ @ qd, FD_RTOL, scale=max(1.0, np.max(np.abs(qd))) ** 2 * 8.0)


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_constraint_jacobian_matches_finite_differences(model, z, zd):
    _, A, _ = constraint_terms(model, z, zd)
    fd = np.column_stack([_derivative(lambda t, e=e: constraint_terms(model, z + t * e, zd)[0]) for e in np.eye(model.nz)])
    assert_close(A, fd, FD_RTOL)


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_constraint_velocity_product_matches_finite_differences(model, z, zd):
    """Adot zd = d/dt [A(z + t zd)] zd at t = 0."""
    _, _, adzd = constraint_terms(model, z, zd)
    dA = _derivative(lambda t: constraint_terms(model, z + t * zd, zd)[1])
    assert_close(adzd, dA @ zd, FD_RTOL, scale=max(1.0, np.max(np.abs(zd))) ** 2 * 8.0)


def test_paper_start_satisfies_the_constraints():
    model = paper_model()
    z, zd = paper_initial_state()
    g, A, _ = constraint_terms(model, z, zd)
    # closed-form z: a few roundings of O(1 m) quantities, i.e. a few 1e-16 m
    assert np.max(np.abs(g)) < 1e-14
    assert np.max(np.abs(A @ zd)) < 1e-14


def _mass_and_bias(model, z, zd):
    M, hv = np.empty((model.nz, model.nz)), np.empty(model.nz)
    kinematics.mass_and_bias(model, z, zd, M, hv)
    return M, hv


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_mass_matrix_symmetric_positive_definite(model, z, zd):
    M, _ = _mass_and_bias(model, z, zd)
    # built from symmetric products, so symmetric up to the order of a few additions
    assert_close(M, M.T, 1e-14)
    eig = np.linalg.eigvalsh(M)
    assert eig[0] > 0.0
    # every link has m l^2 / 12 x (0.5 ... 1.5) >= 1e-3 kg m^2 of its own inertia: M is far from singular
    assert eig[0] > 1e-6 * eig[-1]


@pytest.mark.parametrize(("model", "z", "zd"), ALL_CASES)
def test_mass_matrix_and_bias_equal_newton_euler(model, z, zd):
    """Arm blocks of M and h (body Jacobians, docs/model.md 4.1) against recursive Newton-Euler, per arm.

    Both are exact double-precision computations of sums of a few dozen O(10) terms: they agree to
    ~1e-14 relative; 1e-12 leaves room.
    """
    M, hv = _mass_and_bias(model, z, zd)
    nq = model.nq
    rng = np.random.default_rng(5)
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        idx = slice(q0, q0 + nl)
        A_i, b_i = arm_mass_bias(model, a, z[idx], zd[idx])
        assert_close(M[idx, idx], A_i, 1e-12)
        assert_close(hv[idx], b_i, 1e-12)
        qdd = rng.uniform(-3.0, 3.0, nl)
        assert_close(rnea(model, a, z[idx], zd[idx], qdd), M[idx, idx] @ qdd + hv[idx], 1e-12)
        # arms are coupled only through the constraints, never through M
        off = np.ones(model.nz, dtype=bool)
        off[idx] = False
        assert np.all(M[idx][:, off] == 0.0)
    mo, io = model.obj_mass, model.obj_inertia
    assert_close(M[nq:, nq:], np.diag([mo, mo, io]), 1e-15)
    assert_close(hv[nq:], np.concatenate([-mo * model.gravity, [0.0]]), 1e-15)
