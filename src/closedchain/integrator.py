"""Fixed-step RK4 over one zero-order-hold interval, with per-step recording (compiled).

The state is (z, zd); the torque is constant over the interval. Row k of every record is taken at the
start of plant step k, with the torque of that step: the contact forces are those of RK4's first stage
(MODEL.md section 8).
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel
from .contact import contact_quantities, internal_force_map
from .dynamics import kkt_accel
from .contact import constraints
from .kinematics import arm_conditioning, mass_and_bias


@kernel
def rk4_hold(model, z, zd, tau, h, n_steps, rec_z, rec_zd, rec_lam, rec_res, rec_fint, rec_contact, rec_cond):
    """Advance (z, zd) in place by ``n_steps`` RK4 steps of size h under the constant torque tau.

    Args:
        model: the compiled model.
        z, zd: (nz,) state, updated in place.
        tau: (nq,) joint torques held over the interval [N m].
        h: plant step [s].
        n_steps: number of steps.
        rec_z, rec_zd: (n_steps, nz) outputs, state at the start of each step.
        rec_lam: (n_steps, nc) outputs, contact forces on the object [N, N m].
        rec_res: (n_steps, 3) outputs: max |g| [m or rad], max |A zd| [m/s], smallest KKT pivot [-].
        rec_fint: (n_steps, n_int) outputs, internal forces C^T lam [N].
        rec_contact: (n_steps, n_arms, 3) outputs: N_i [N], T_i [N], d_i [m] (NaN for welds).
        rec_cond: (n_steps, n_arms) outputs, arm conditioning (Hadamard ratio) [-].

    Returns:
        the number of steps completed: n_steps, or the index k of the step whose result was not finite
        (row k is recorded, and (z, zd) is left at the start of step k).
    """
    nz = model.nz
    nc = model.nc
    ws = _rk4_workspace(model)
    M, hv, g, A, adzd, K, rhs = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6]
    lam = np.empty(nc)
    a1 = np.empty(nz)
    Cmap = np.empty((model.n_int, nc))
    cq = np.empty((model.n_arms, 3))
    for k in range(n_steps):
        for i in range(nz):
            rec_z[k, i] = z[i]
            rec_zd[k, i] = zd[i]
        piv = kkt_accel(model, z, zd, tau, M, hv, g, A, adzd, K, rhs, a1, lam)
        res_pos = 0.0
        res_vel = 0.0
        for r in range(nc):
            vel = 0.0
            for j in range(nz):
                vel += A[r, j] * zd[j]
            res_pos = max(res_pos, abs(g[r]))
            res_vel = max(res_vel, abs(vel))
            rec_lam[k, r] = lam[r]
        rec_res[k, 0] = res_pos
        rec_res[k, 1] = res_vel
        rec_res[k, 2] = piv
        internal_force_map(model, z, A, Cmap)
        for m in range(model.n_int):
            acc = 0.0
            for r in range(nc):
                acc += Cmap[m, r] * lam[r]
            rec_fint[k, m] = acc
        contact_quantities(model, z, lam, cq)
        for a in range(model.n_arms):
            for c in range(3):
                rec_contact[k, a, c] = cq[a, c]
            rec_cond[k, a] = arm_conditioning(model, z, a)
        if not _rk4_finish(model, z, zd, tau, h, a1, ws):
            return k
    return n_steps


@kernel
def _rk4_workspace(model):
    """Work arrays of one RK4 step: M, h, g, A, Adot zd, the KKT matrix and right-hand side, stage accelerations,
    the stage state, and a spare force vector."""
    nz = model.nz
    nc = model.nc
    return (np.empty((nz, nz)), np.empty(nz), np.empty(nc), np.empty((nc, nz)), np.empty(nc),
            np.empty((nz + nc, nz + nc)), np.empty(nz + nc), np.empty(nz), np.empty(nz), np.empty(nz),
            np.empty(nz), np.empty(nz), np.empty(nc))


@kernel
def _rk4_finish(model, z, zd, tau, h, a1, ws):
    """RK4 stages 2-4 and the update of (z, zd) in place, given the first stage's acceleration a1.

    Returns False (and leaves (z, zd) unchanged) if the new state is not finite.
    """
    M, hv, g, A, adzd, K, rhs = ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6]
    a2, a3, a4, zt, zdt, scratch = ws[7], ws[8], ws[9], ws[10], ws[11], ws[12]
    nz = model.nz
    for i in range(nz):
        zt[i] = z[i] + 0.5 * h * zd[i]
        zdt[i] = zd[i] + 0.5 * h * a1[i]
    kkt_accel(model, zt, zdt, tau, M, hv, g, A, adzd, K, rhs, a2, scratch)
    for i in range(nz):
        zt[i] = z[i] + 0.5 * h * (zd[i] + 0.5 * h * a1[i])
        zdt[i] = zd[i] + 0.5 * h * a2[i]
    kkt_accel(model, zt, zdt, tau, M, hv, g, A, adzd, K, rhs, a3, scratch)
    for i in range(nz):
        zt[i] = z[i] + h * (zd[i] + 0.5 * h * a2[i])
        zdt[i] = zd[i] + h * a3[i]
    kkt_accel(model, zt, zdt, tau, M, hv, g, A, adzd, K, rhs, a4, scratch)
    finite = True
    for i in range(nz):
        zn = z[i] + h * zd[i] + h * h / 6.0 * (a1[i] + a2[i] + a3[i])
        zdn = zd[i] + h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i])
        if not (np.isfinite(zn) and np.isfinite(zdn)):
            finite = False
        zt[i] = zn
        zdt[i] = zdn
    if not finite:
        return False
    for i in range(nz):
        z[i] = zt[i]
        zd[i] = zdt[i]
    return True


@kernel
def rk4_steps(model, z, zd, tau, h, n_steps):
    """Advance (z, zd) in place by n_steps RK4 steps under tau, recording nothing (the bare plant step).

    Returns the number of steps completed (fewer if a state became non-finite).
    """
    ws = _rk4_workspace(model)
    lam = np.empty(model.nc)
    a1 = np.empty(model.nz)
    for k in range(n_steps):
        kkt_accel(model, z, zd, tau, ws[0], ws[1], ws[2], ws[3], ws[4], ws[5], ws[6], a1, lam)
        if not _rk4_finish(model, z, zd, tau, h, a1, ws):
            return k
    return n_steps


@kernel
def project_state(model, z, zd, iterations, tol):
    """M-weighted Gauss-Newton projection of (z, zd) onto g(z) = 0, then of zd onto A zd = 0 (in place).

    Each position iteration takes dz = -M^-1 A^T (A M^-1 A^T)^-1 g, the smallest correction in the kinetic
    metric. Returns the final max |g| [m].
    """
    nz = model.nz
    nc = model.nc
    M = np.empty((nz, nz))
    hv = np.empty(nz)
    g = np.empty(nc)
    A = np.empty((nc, nz))
    adzd = np.empty(nc)
    zero = np.zeros(nz)
    res = 0.0
    for _ in range(iterations + 1):
        constraints(model, z, zero, g, A, adzd)
        res = 0.0
        for r in range(nc):
            res = max(res, abs(g[r]))
        if res <= tol:
            break
        mass_and_bias(model, z, zero, M, hv)
        _metric_correction(M, A, g, z)
    constraints(model, z, zero, g, A, adzd)
    mass_and_bias(model, z, zero, M, hv)
    vel = A @ zd
    _metric_correction(M, A, vel, zd)
    return res


@kernel
def _metric_correction(M, A, r, x):
    """x -= M^-1 A^T (A M^-1 A^T)^-1 r."""
    MinvAt = np.linalg.solve(M, np.ascontiguousarray(A.T))
    S = A @ MinvAt
    y = np.linalg.solve(S, r)
    x -= MinvAt @ y
