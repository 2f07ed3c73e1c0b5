"""Constrained forward dynamics in full coordinates (docs/model.md §4.1), compiled.

    M(z) zdd + h(z, zd) = S tau + A^T lam,
    A zdd = -Adot zd - 2 w_b A zd - w_b^2 g(z)          (Baumgarte, w_b = model.baumgarte),

i.e. the KKT system [[M, A^T], [A, 0]] [zdd; -lam] = [S tau - h; c]. Its matrix is quasi-definite (M
positive definite, and A of full row rank), so it factors without pivoting as

    [[M, A^T], [A, 0]] = F diag(I, -I) F^T,   F = [[L, 0], [Y^T, L_S]],
    L L^T = M,   Y = L^-1 A^T,   L_S L_S^T = A M^-1 A^T = Y^T Y        (the Schur complement).

M is block diagonal (one dense block per arm, then the object's diagonal (m, m, I)), and grasp i's rows
of A touch only arm i's and the object's columns, so L is a few small Cholesky factors and Y has the
same blocks as A^T: the solve costs a fraction of a dense elimination of the (nz + nc) system. A pivot
<= 0 (a singular arm or grasp) yields NaN accelerations, which the integrator reports. The work arrays
live in a :class:`KKTWorkspace`, allocated once per run, so a KKT evaluation allocates nothing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import kernel
from .model import ROLLING
from .contact import rolling_terms_of_frames, weld_terms_of_frames
from .kinematics import (
    arm_frames,
    arm_mass_and_bias_of_frames,
    back_substitute,
    cholesky_block,
    forward_substitute,
    mass_and_bias,
    object_mass_and_bias,
    potential_energy,
)


class KKTWorkspace(NamedTuple):
    """Work arrays of one KKT evaluation; after :func:`kkt_accel` they hold its terms at (z, zd)."""

    theta: np.ndarray
    """(n_arms, n_max) absolute link angles of each arm [rad] (n_max: the longest arm's links)."""
    omega: np.ndarray
    """(n_arms, n_max) absolute link angular velocities [rad/s]."""
    P: np.ndarray
    """(n_arms, n_max + 1, 2) joint positions, then the tip of the last link [m]."""
    M: np.ndarray
    """(nz, nz) mass matrix [kg, kg m, kg m^2]."""
    hv: np.ndarray
    """(nz,) bias vector h [N m, N]."""
    g: np.ndarray
    """(nc,) constraint residual [m, rad]."""
    A: np.ndarray
    """(nc, nz) constraint Jacobian."""
    adzd: np.ndarray
    """(nc,) Adot zd [m/s^2, rad/s^2]."""
    vel: np.ndarray
    """(nc,) constraint velocity A zd [m/s, rad/s]."""
    F: np.ndarray
    """(nz + nc, nz + nc) the factor F = [[L, 0], [Y^T, L_S]], lower triangle of its nonzero blocks
    (L: M's diagonal blocks; Y^T: A's blocks; L_S: dense). Entries outside those blocks are never written."""
    f: np.ndarray
    """(nz,) generalised force S tau - h [N m, N]."""
    c: np.ndarray
    """(nc,) right-hand side of the stabilised acceleration constraint [m/s^2, rad/s^2]."""
    w: np.ndarray
    """(nz + nc,) scratch: the right-hand side [f; c], overwritten by the solution [zdd; -lam]."""
    zdd: np.ndarray
    """(nz,) scratch accelerations for callers that want only lam [rad/s^2, m/s^2]."""


@kernel(allocates=True)
def kkt_workspace(model):
    """A :class:`KKTWorkspace` for ``model`` (the only allocation of a KKT evaluation)."""
    nz = model.nz
    nc = model.nc
    n_max = 0
    for a in range(model.n_arms):
        n_max = max(n_max, model.arm_nl[a])
    return KKTWorkspace(
        np.zeros((model.n_arms, n_max)), np.zeros((model.n_arms, n_max)), np.zeros((model.n_arms, n_max + 1, 2)),
        np.zeros((nz, nz)), np.zeros(nz), np.zeros(nc), np.zeros((nc, nz)), np.zeros(nc), np.zeros(nc),
        np.zeros((nz + nc, nz + nc)), np.zeros(nz), np.zeros(nc), np.zeros(nz + nc), np.zeros(nz),
    )


@kernel
def factor_inplace(K, perm):
    """K = L U by Gaussian elimination with partial pivoting, in place, for the controller's general
    (non-symmetric) systems: U on and above the diagonal, the multipliers of column ``col`` below it (in the row
    order of step ``col``), and the row swapped into place at step ``col`` in ``perm[col]`` ((n,) int64).

    Returns the smallest absolute pivot met (0 means singular; the factor is then incomplete).
    """
    n = K.shape[0]
    min_pivot = np.inf
    for col in range(n):
        piv = col
        best = abs(K[col, col])
        for row in range(col + 1, n):
            val = abs(K[row, col])
            if val > best:
                best = val
                piv = row
        if best < min_pivot:
            min_pivot = best
        perm[col] = piv
        if best == 0.0:
            return 0.0
        if piv != col:
            for j in range(col, n):
                tmp = K[col, j]
                K[col, j] = K[piv, j]
                K[piv, j] = tmp
        inv = 1.0 / K[col, col]
        for row in range(col + 1, n):
            f = K[row, col] * inv
            K[row, col] = f
            if f != 0.0:
                for j in range(col + 1, n):
                    K[row, j] -= f * K[col, j]
    return min_pivot


@kernel
def solve_factored(K, perm, b):
    """Solve K x = b with the factor of :func:`factor_inplace`; x is in b. The same operations on b, in the same
    order, as the elimination would have done, so factoring once and solving several right-hand sides gives each
    the bits of a fresh :func:`solve_inplace`."""
    n = K.shape[0]
    for col in range(n):
        piv = perm[col]
        if piv != col:
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        for row in range(col + 1, n):
            f = K[row, col]
            if f != 0.0:
                b[row] -= f * b[col]
    for row in range(n - 1, -1, -1):
        acc = b[row]
        for j in range(row + 1, n):
            acc -= K[row, j] * b[j]
        b[row] = acc / K[row, row]


@kernel
def solve_inplace(K, b, perm):
    """Solve K x = b (:func:`factor_inplace`, then :func:`solve_factored`); K holds the factor afterwards, x is in
    b, ``perm`` ((n,) int64) the row swaps. Returns the smallest absolute pivot (0: singular, and b is NaN)."""
    piv = factor_inplace(K, perm)
    if piv == 0.0:
        for i in range(b.shape[0]):
            b[i] = np.nan
        return 0.0
    solve_factored(K, perm, b)
    return piv


@kernel
def model_terms(model, z, zd, ws):
    """M, h, g, A, Adot zd and A zd at (z, zd) into ws (a :class:`KKTWorkspace`), each arm's frames once."""
    ws.M[:, :] = 0.0
    ws.hv[:] = 0.0
    ws.A[:, :] = 0.0
    for a in range(model.n_arms):
        arm_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a])
        arm_mass_and_bias_of_frames(model, zd, a, ws.omega[a], ws.P[a], ws.M, ws.hv)
        if model.grasp_type[a] == ROLLING:
            rolling_terms_of_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a], ws.g, ws.A, ws.adzd)
        else:
            weld_terms_of_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a], ws.g, ws.A, ws.adzd)
    object_mass_and_bias(model, ws.M, ws.hv)
    for r in range(model.nc):
        acc = 0.0
        for j in range(model.nz):
            acc += ws.A[r, j] * zd[j]
        ws.vel[r] = acc


@kernel
def constraint_terms(model, z, zd, ws):
    """g, A and Adot zd at (z, zd) into ws (a :class:`KKTWorkspace`): the kinematic part of :func:`model_terms`,
    without M, h and A zd."""
    ws.A[:, :] = 0.0
    for a in range(model.n_arms):
        arm_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a])
        if model.grasp_type[a] == ROLLING:
            rolling_terms_of_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a], ws.g, ws.A, ws.adzd)
        else:
            weld_terms_of_frames(model, z, zd, a, ws.theta[a], ws.omega[a], ws.P[a], ws.g, ws.A, ws.adzd)


@kernel
def _block(model, k):
    """Block k of M: (first coordinate, size, first row of A touching it, number of such rows).

    Blocks 0 ... n_arms-1 are the arms (touched by their own grasp's rows); block n_arms is the object
    (touched by every row).
    """
    if k < model.n_arms:
        return model.arm_q0[k], model.arm_nl[k], model.grasp_row0[k], 2 if model.grasp_type[k] == ROLLING else 3
    return model.nq, 3, 0, model.nc


@kernel
def kkt_factor(model, ws):
    """The factor ws.F of the KKT matrix from ws.M and ws.A (see the module docstring); no allocation.

    Block by block: copy M's block (or, last, form S = Y^T Y), Cholesky-factor it in place and, for a block
    of M, forward-substitute the rows of A that touch it into Y^T. Returns the smallest pivot met; a pivot
    <= 0 (M or S not positive definite) leaves NaN on its diagonal, so every solve with F gives NaN.
    """
    nz = model.nz
    min_pivot = np.inf
    for k in range(model.n_arms + 2):
        if k <= model.n_arms:
            o, n, r0, nr = _block(model, k)
            for i in range(o, o + n):
                for j in range(o, i + 1):
                    ws.F[i, j] = ws.M[i, j]
        else:
            # S = Y^T Y: the object block couples every pair of rows, an arm block only its grasp's rows
            o, n, r0, nr = nz, model.nc, 0, 0
            nq = model.nq
            for r in range(model.nc):
                for s in range(r + 1):
                    acc = 0.0
                    for i in range(nq, nz):
                        acc += ws.F[nz + r, i] * ws.F[nz + s, i]
                    ws.F[nz + r, nz + s] = acc
            for a in range(model.n_arms):
                qa, na, ra, nra = _block(model, a)
                for r in range(ra, ra + nra):
                    for s in range(ra, r + 1):
                        acc = 0.0
                        for i in range(qa, qa + na):
                            acc += ws.F[nz + r, i] * ws.F[nz + s, i]
                        ws.F[nz + r, nz + s] += acc
        min_pivot = min(min_pivot, cholesky_block(ws.F, o, n))  # the block, in place
        # rows of Y^T: F[nz + r, o:o+n] = L_k^-1 A[r, o:o+n]
        for r in range(r0, r0 + nr):
            for i in range(o, o + n):
                t = ws.A[r, i]
                for m in range(o, i):
                    t -= ws.F[i, m] * ws.F[nz + r, m]
                ws.F[nz + r, i] = t / ws.F[i, i]
    return min_pivot


@kernel
def kkt_solve(model, ws, f, c, x, lam):
    """Solve [[M, -A^T], [A, 0]] [x; lam] = [f; c] with the factor of :func:`kkt_factor`; no allocation.

    Args:
        ws: a factored :class:`KKTWorkspace` (its w is overwritten).
        f: (nz,) generalised forces [N m, N]; c: (nc,) constraint right-hand side.
        x: (nz,) output; lam: (nc,) output.
    """
    nz = model.nz
    nc = model.nc
    for i in range(nz):
        ws.w[i] = f[i]
    for r in range(nc):
        ws.w[nz + r] = c[r]
    # F v = [f; c], block by block: v = [L^-1 f; L_S^-1 (c - Y^T L^-1 f)]
    for k in range(model.n_arms + 1):
        o, n, r0, nr = _block(model, k)
        forward_substitute(ws.F, o, n, ws.w)
        for r in range(r0, r0 + nr):
            acc = 0.0
            for i in range(o, o + n):
                acc += ws.F[nz + r, i] * ws.w[i]
            ws.w[nz + r] -= acc
    forward_substitute(ws.F, nz, nc, ws.w)
    # diag(I, -I) F^T [x; -lam] = v; the S block first, then the blocks of M
    for r in range(nc):
        ws.w[nz + r] = -ws.w[nz + r]
    back_substitute(ws.F, nz, nc, ws.w)
    for k in range(model.n_arms + 1):
        o, n, r0, nr = _block(model, k)
        for r in range(r0, r0 + nr):
            for i in range(o, o + n):
                ws.w[i] -= ws.F[nz + r, i] * ws.w[nz + r]
        back_substitute(ws.F, o, n, ws.w)
    for i in range(nz):
        x[i] = ws.w[i]
    for r in range(nc):
        lam[r] = -ws.w[nz + r]


@kernel
def kkt_assemble(model, tau, ws):
    """The right-hand sides f = S tau - h (nz,) and c = -Adot zd - 2 w_b A zd - w_b^2 g (nc,) from ws's terms."""
    wb = model.baumgarte
    for i in range(model.nz):
        ws.f[i] = -ws.hv[i]
    for i in range(model.nq):
        ws.f[i] += tau[i]
    for r in range(model.nc):
        ws.c[r] = -ws.adzd[r] - 2.0 * wb * ws.vel[r] - wb * wb * ws.g[r]


@kernel
def kkt_accel(model, z, zd, tau, ws, zdd, lam):
    """Accelerations and contact forces at (z, zd) under joint torques tau; no allocation.

    Args:
        model: the compiled model.
        z, zd: (nz,) state.
        tau: (nq,) joint torques [N m].
        ws: a :class:`KKTWorkspace`, left holding the model terms (M, h, g, A, Adot zd, A zd) at (z, zd).
        zdd: (nz,) output accelerations; lam: (nc,) output contact forces on the object [N, N m].

    Returns:
        the smallest Cholesky pivot of the solve; if it is <= 0, zdd and lam are NaN.
    """
    # The integrator calls these four stages itself (see integrator.rk4_hold): keep the two in step.
    model_terms(model, z, zd, ws)
    kkt_assemble(model, tau, ws)
    piv = kkt_factor(model, ws)
    kkt_solve(model, ws, ws.f, ws.c, zdd, lam)
    return piv


@kernel
def contact_forces(model, z, zd, tau, ws, lam_out):
    """The contact forces lam at (z, zd) under tau, as RK4's first stage computes them (the force sensor).

    Args:
        model: the compiled model.
        z, zd: (nz,) state.
        tau: (nq,) joint torques [N m].
        ws: the plant workspace of :func:`closedchain.integrator.rk4_workspace` (its ``kkt`` part is used).
        lam_out: (nc,) output contact forces on the object [N, N m].
    """
    kkt_accel(model, z, zd, tau, ws.kkt, ws.kkt.zdd, lam_out)


@kernel(allocates=True)
def forward_dynamics(model, z, zd, tau):
    """Convenience wrapper of :func:`kkt_accel` that allocates its work arrays.

    Returns:
        (zdd (nz,), lam (nc,)).
    """
    zdd = np.empty(model.nz)
    lam = np.empty(model.nc)
    kkt_accel(model, z, zd, tau, kkt_workspace(model), zdd, lam)
    return zdd, lam


@kernel(allocates=True)
def total_energy(model, z, zd):
    """Kinetic plus gravitational potential energy of the whole system [J]."""
    nz = model.nz
    M = np.empty((nz, nz))
    hv = np.empty(nz)
    mass_and_bias(model, z, zd, M, hv)
    kinetic = 0.0
    for i in range(nz):
        for j in range(nz):
            kinetic += 0.5 * zd[i] * M[i, j] * zd[j]
    return kinetic + potential_energy(model, z)
