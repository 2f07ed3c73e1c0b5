"""Constrained forward dynamics in full coordinates (MODEL.md section 4.1), compiled.

    M(z) zdd + h(z, zd) = S tau + A^T lam,
    A zdd = -Adot zd - 2 w_b A zd - w_b^2 g(z)          (Baumgarte, w_b = model.baumgarte),

solved as one KKT system [[M, -A^T], [A, 0]] [zdd; lam] = [S tau - h; rhs]. M is positive definite and
its Schur complement -A M^-1 A^T negative definite, so elimination in this order is stable; partial
pivoting is kept anyway for the general matrices the controller solves with the same routine.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel
from .contact import constraints
from .kinematics import mass_and_bias, potential_energy


@kernel
def solve_inplace(K, b):
    """Solve K x = b by Gaussian elimination with partial pivoting; K and b are overwritten, x is in b.

    Returns the smallest absolute pivot met (0 means singular), so callers can flag near-singular systems.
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
        if best == 0.0:
            return 0.0
        if piv != col:
            for j in range(col, n):
                tmp = K[col, j]
                K[col, j] = K[piv, j]
                K[piv, j] = tmp
            tmp = b[col]
            b[col] = b[piv]
            b[piv] = tmp
        inv = 1.0 / K[col, col]
        for row in range(col + 1, n):
            f = K[row, col] * inv
            if f != 0.0:
                for j in range(col + 1, n):
                    K[row, j] -= f * K[col, j]
                b[row] -= f * b[col]
    for row in range(n - 1, -1, -1):
        acc = b[row]
        for j in range(row + 1, n):
            acc -= K[row, j] * b[j]
        b[row] = acc / K[row, row]
    return min_pivot


@kernel
def kkt_accel(model, z, zd, tau, M, hv, g, A, adzd, K, rhs, zdd, lam):
    """Accelerations and contact forces at (z, zd) under joint torques tau; fills the work arrays.

    Args:
        model: the compiled model.
        z, zd: (nz,) state.
        tau: (nq,) joint torques [N m].
        M (nz, nz), hv (nz,), g (nc,), A (nc, nz), adzd (nc,): work arrays, left holding the model terms.
        K (nz+nc, nz+nc), rhs (nz+nc,): work arrays.
        zdd: (nz,) output accelerations; lam: (nc,) output contact forces on the object [N, N m].

    Returns:
        the smallest pivot of the KKT elimination.
    """
    nz = model.nz
    nc = model.nc
    nq = model.nq
    wb = model.baumgarte
    mass_and_bias(model, z, zd, M, hv)
    constraints(model, z, zd, g, A, adzd)
    K[:, :] = 0.0
    for i in range(nz):
        for j in range(nz):
            K[i, j] = M[i, j]
        rhs[i] = -hv[i]
    for i in range(nq):
        rhs[i] += tau[i]
    for r in range(nc):
        vel = 0.0
        for j in range(nz):
            K[nz + r, j] = A[r, j]
            K[j, nz + r] = -A[r, j]
            vel += A[r, j] * zd[j]
        rhs[nz + r] = -adzd[r] - 2.0 * wb * vel - wb * wb * g[r]
    piv = solve_inplace(K, rhs)
    for i in range(nz):
        zdd[i] = rhs[i]
    for r in range(nc):
        lam[r] = rhs[nz + r]
    return piv


@kernel
def forward_dynamics(model, z, zd, tau):
    """Convenience wrapper of :func:`kkt_accel` that allocates its work arrays.

    Returns:
        (zdd (nz,), lam (nc,)).
    """
    nz = model.nz
    nc = model.nc
    zdd = np.empty(nz)
    lam = np.empty(nc)
    kkt_accel(
        model, z, zd, tau,
        np.empty((nz, nz)), np.empty(nz), np.empty(nc), np.empty((nc, nz)), np.empty(nc),
        np.empty((nz + nc, nz + nc)), np.empty(nz + nc), zdd, lam,
    )
    return zdd, lam


@kernel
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
