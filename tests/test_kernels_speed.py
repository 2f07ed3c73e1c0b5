"""The allocation-free plant kernels against independent computations.

The KKT solve by blocks (Schur complement) against a dense LAPACK solve of [[M, -A^T], [A, 0]]; the fused
model terms against mass_and_bias + constraints; the internal forces against the normal equations solved
by LAPACK; the recorded RK4 loop against the bare one and against a plain NumPy RK4; the projection against
its closed form. Inputs are random general models (mixed grasps, 3-5 links per arm) and the built-ins.
"""

from __future__ import annotations

import numpy as np
import pytest
from physics_models import assert_close, constraint_terms, random_general_model, random_state

from closedchain.contact import force_workspace, internal_force_map, internal_forces, prepare_force_map
from closedchain.dynamics import (
    constraint_terms as kinematic_terms,
    contact_forces,
    factor_inplace,
    forward_dynamics,
    kkt_workspace,
    model_terms,
    solve_factored,
    solve_inplace,
)
from closedchain.integrator import project_state, rk4_hold, rk4_steps, rk4_workspace
from closedchain.kinematics import cholesky_inplace, cholesky_solve, mass_and_bias
from closedchain.model import INT_LINKAGE
from closedchain.scenario import builtin_names

SEEDS = range(6)


def _dense_kkt(model, z, zd, tau):
    """zdd, lam from np.linalg.solve of the full KKT system (the formulation before the block solve)."""
    nz, nc, wb = model.nz, model.nc, model.baumgarte
    M, hv = np.empty((nz, nz)), np.empty(nz)
    mass_and_bias(model, z, zd, M, hv)
    g, A, adzd = constraint_terms(model, z, zd)
    K = np.block([[M, -A.T], [A, np.zeros((nc, nc))]])
    rhs = np.concatenate([-hv + np.concatenate([tau, np.zeros(3)]), -adzd - 2 * wb * (A @ zd) - wb**2 * g])
    x = np.linalg.solve(K, rhs)
    return x[:nz], x[nz:], K


def _records(model, n):
    return (np.empty((n, model.nz)), np.empty((n, model.nz)), np.empty((n, model.nc)), np.empty((n, 2)),
            np.empty((n, model.n_int)), np.empty((n, model.n_arms, 3)), np.empty((n, model.n_arms)))


@pytest.mark.parametrize("seed", SEEDS)
def test_block_kkt_solve_matches_dense_lapack(seed):
    rng = np.random.default_rng(seed)
    model = random_general_model(rng)
    z, zd = random_state(rng, model)
    tau = rng.normal(scale=3.0, size=model.nq)
    zdd, lam = forward_dynamics(model, z, zd, tau)
    zdd_ref, lam_ref, K = _dense_kkt(model, z, zd, tau)
    # both are backward stable: they agree to round-off times the KKT condition number
    rtol = 1e-14 * np.linalg.cond(K)
    assert_close(zdd, zdd_ref, rtol)
    assert_close(lam, lam_ref, rtol)


@pytest.mark.parametrize("seed", SEEDS)
def test_model_terms_match_mass_and_bias_and_constraints(seed):
    rng = np.random.default_rng(100 + seed)
    model = random_general_model(rng)
    z, zd = random_state(rng, model)
    ws = kkt_workspace(model)
    model_terms(model, z, zd, ws)
    M, hv = np.empty((model.nz, model.nz)), np.empty(model.nz)
    mass_and_bias(model, z, zd, M, hv)
    g, A, adzd = constraint_terms(model, z, zd)
    # the same arithmetic on the same frames: equal to the last bit
    np.testing.assert_array_equal(ws.M, M)
    np.testing.assert_array_equal(ws.hv, hv)
    np.testing.assert_array_equal(ws.g, g)
    np.testing.assert_array_equal(ws.A, A)
    np.testing.assert_array_equal(ws.adzd, adzd)
    assert_close(ws.vel, A @ zd, 1e-15)  # a dot product: summation order only


@pytest.mark.parametrize("seed", SEEDS)
def test_kinematic_terms_are_those_of_the_model_terms(seed):
    rng = np.random.default_rng(150 + seed)
    model = random_general_model(rng)
    z, zd = random_state(rng, model)
    full, kin = kkt_workspace(model), kkt_workspace(model)
    model_terms(model, z, zd, full)
    kinematic_terms(model, z, zd, kin)
    for name in ("g", "A", "adzd"):
        np.testing.assert_array_equal(getattr(kin, name), getattr(full, name))


@pytest.mark.parametrize("seed", SEEDS)
def test_a_kept_factor_solves_each_right_hand_side_as_a_fresh_elimination(seed):
    rng = np.random.default_rng(170 + seed)
    n = int(rng.integers(3, 12))
    K = rng.normal(size=(n, n))
    K[rng.integers(n), :] *= 1e-3  # a small row: the pivoting matters
    factor = K.copy()
    perm = np.zeros(n, dtype=np.int64)
    piv = factor_inplace(factor, perm)
    for _ in range(3):
        b = rng.normal(size=n)
        fresh, fresh_b, fresh_perm = K.copy(), b.copy(), np.zeros(n, dtype=np.int64)
        assert solve_inplace(fresh, fresh_b, fresh_perm) == piv
        kept_b = b.copy()
        solve_factored(factor, perm, kept_b)
        np.testing.assert_array_equal(kept_b, fresh_b)
        assert_close(kept_b, np.linalg.solve(K, b), 1e-14 * np.linalg.cond(K))


def test_a_singular_system_gives_a_zero_pivot_and_nan():
    K = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]])
    K[:, 2] = K[:, 0] + K[:, 1]  # rank 2
    K[1] = 2.0 * K[0]
    b = np.ones(3)
    assert solve_inplace(K, b, np.zeros(3, dtype=np.int64)) == 0.0
    assert np.all(np.isnan(b))


@pytest.mark.parametrize("seed", SEEDS)
def test_internal_forces_solve_the_normal_equations(seed):
    rng = np.random.default_rng(200 + seed)
    model = random_general_model(rng)
    assert model.int_mode == INT_LINKAGE
    z, _ = random_state(rng, model)
    lam = rng.normal(scale=10.0, size=model.nc)
    _, A, _ = constraint_terms(model, z, np.zeros(model.nz))
    fw = force_workspace(model)
    prepare_force_map(model, z, A, fw)
    B = fw.B.copy()
    # the basis: every member is balanced (B lies in the grasp map's null space, G B = 0)
    assert_close(A[:, model.nq:].T @ B, np.zeros((3, model.n_int)), 1e-13)
    C = np.empty((model.n_int, model.nc))
    internal_force_map(model, z, A, C)
    np.testing.assert_allclose(C, np.linalg.solve(B.T @ B, B.T), rtol=1e-11, atol=1e-12 * np.max(np.abs(C)))
    f = np.empty(model.n_int)
    internal_forces(model, z, lam, f)
    assert_close(f, C @ lam, 1e-11 * np.linalg.cond(B.T @ B))


@pytest.mark.parametrize("seed", SEEDS)
def test_cholesky_matches_lapack_and_flags_indefinite(seed):
    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(1, 9))
    X = rng.normal(size=(n, n))
    K = X @ X.T + 0.1 * np.eye(n)
    b = rng.normal(size=n)
    L = K.copy()
    piv = cholesky_inplace(L, n)
    x = b.copy()
    cholesky_solve(L, n, x)
    # well-conditioned SPD matrices: agreement to a few ulps of the condition number
    np.testing.assert_allclose(x, np.linalg.solve(K, b), rtol=1e-12 * np.linalg.cond(K), atol=0)
    assert piv > 0
    K[n - 1, n - 1] -= 10.0 * np.max(np.abs(K))  # indefinite: the factor carries NaN, so does the solve
    L = K.copy()
    assert cholesky_inplace(L, n) <= 0.0
    x = b.copy()
    cholesky_solve(L, n, x)
    assert np.all(np.isnan(x))


def _numpy_rk4(model, z, zd, tau, h, n):
    """Classical RK4 on (z, zd) with accelerations from the dense KKT solve."""
    z, zd = z.copy(), zd.copy()
    for _ in range(n):
        a1 = _dense_kkt(model, z, zd, tau)[0]
        a2 = _dense_kkt(model, z + 0.5 * h * zd, zd + 0.5 * h * a1, tau)[0]
        a3 = _dense_kkt(model, z + 0.5 * h * (zd + 0.5 * h * a1), zd + 0.5 * h * a2, tau)[0]
        a4 = _dense_kkt(model, z + h * (zd + 0.5 * h * a2), zd + h * a3, tau)[0]
        z, zd = (z + h * zd + h * h / 6.0 * (a1 + a2 + a3), zd + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
    return z, zd


@pytest.mark.parametrize("name", builtin_names())
def test_recorded_and_bare_rk4_agree_with_numpy_rk4(system_of, name):
    system = system_of(name)
    model = system.model
    rng = np.random.default_rng(11)
    tau = rng.normal(scale=0.5, size=model.nq)
    h, n = 1e-3, 50
    ws = rk4_workspace(model)
    z1, zd1 = system.z0.copy(), system.zd0.copy()
    rec = _records(model, n)
    assert rk4_hold(model, z1, zd1, tau, h, n, ws, *rec) == n
    z2, zd2 = system.z0.copy(), system.zd0.copy()
    assert rk4_steps(model, z2, zd2, tau, h, n, ws) == n
    # one stage sequence serves both loops: identical to the last bit
    np.testing.assert_array_equal(z1, z2)
    np.testing.assert_array_equal(zd1, zd2)
    z3, zd3 = _numpy_rk4(model, system.z0, system.zd0, tau, h, n)
    # 200 KKT solves, each agreeing to ~1e-13 relative: the states agree to round-off
    assert_close(z1, z3, 1e-11)
    assert_close(zd1, zd3, 1e-10)
    # row 0 is the first stage at the start state: the force sensor reads the same contact forces
    lam = np.empty(model.nc)
    contact_forces(model, system.z0, system.zd0, tau, ws, lam)
    np.testing.assert_array_equal(rec[2][0], lam)
    np.testing.assert_array_equal(rec[0][0], system.z0)
    # the records' residual columns are max |g| and max |A zd| at the start of each step
    g, A, _ = constraint_terms(model, rec[0][n - 1], rec[1][n - 1])
    assert_close(rec[3][n - 1], [np.max(np.abs(g)), np.max(np.abs(A @ rec[1][n - 1]))], 1e-15, scale=1.0)
    f = np.empty(model.n_int)
    internal_forces(model, rec[0][n - 1], rec[2][n - 1], f)
    assert_close(rec[4][n - 1], f, 1e-13)


def test_rk4_stops_at_a_non_finite_state(system_of):
    system = system_of("weld-two-arm")
    model = system.model
    ws = rk4_workspace(model)
    z, zd = system.z0.copy(), system.zd0.copy()
    zd[0] = np.inf
    start = (z.copy(), zd.copy())
    rec = _records(model, 5)
    with np.errstate(invalid="ignore"):  # uncompiled (NUMBA_DISABLE_JIT=1), sin(inf) warns
        assert rk4_hold(model, z, zd, np.zeros(model.nq), 1e-3, 5, ws, *rec) == 0
    np.testing.assert_array_equal(z, start[0])
    np.testing.assert_array_equal(zd, start[1])
    np.testing.assert_array_equal(rec[0][0], start[0])


@pytest.mark.parametrize("name", ["paper", "weld-two-arm", "rolling-three-arm"])
def test_projection_is_the_kinetic_metric_correction(system_of, name):
    system = system_of(name)
    model = system.model
    rng = np.random.default_rng(5)
    dz = rng.normal(scale=1e-4, size=model.nz)
    z0 = system.z0 + dz
    zd0 = system.zd0 + rng.normal(scale=1e-2, size=model.nz)
    z, zd = z0.copy(), zd0.copy()
    project_state(model, z, zd, 20, 1e-14)
    g, A, _ = constraint_terms(model, z, zd)
    assert np.max(np.abs(g)) < 1e-13  # Gauss-Newton to the tolerance, from a 1e-4 perturbation
    assert np.max(np.abs(A @ zd)) < 1e-12
    # the velocity correction is the closed form zd0 - M^-1 A^T (A M^-1 A^T)^-1 A zd0 at the final z
    M, hv = np.empty((model.nz, model.nz)), np.empty(model.nz)
    mass_and_bias(model, z, zd, M, hv)
    MinvAt = np.linalg.solve(M, A.T)
    expected = zd0 - MinvAt @ np.linalg.solve(A @ MinvAt, A @ zd0)
    assert_close(zd, expected, 1e-11)
