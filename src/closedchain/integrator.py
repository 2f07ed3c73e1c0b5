"""Fixed-step RK4 over one zero-order-hold interval, with per-step recording (compiled).

The state is (z, zd); the torque is constant over the interval. Row k of every record is taken at the
start of plant step k, with the torque of that step: the contact forces are those of RK4's first stage
(docs/model.md §8).

Every work array of a run lives in an :class:`RK4Workspace` from :func:`rk4_workspace`, allocated once per
run: a plant step allocates nothing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ._jit import as_python, inner_kernel, kernel
from .contact import ForceWorkspace, constraints, contact_quantities, grasp_points, f12_force, force_workspace, linkage_forces, prepare_force_map
from .dynamics import KKTWorkspace, kkt_assemble, kkt_factor, kkt_solve, kkt_workspace, model_terms
from .kinematics import arm_conditioning, arm_conditioning_of_frames
from .model import INT_F12, INT_LINKAGE


class RK4Workspace(NamedTuple):
    """Work arrays of the plant: the KKT evaluation, the RK4 stages and the per-step records."""

    kkt: KKTWorkspace
    """Work arrays of one KKT evaluation; after a recorded step's first stage, its terms at (z, zd)."""
    forces: ForceWorkspace
    """Work arrays of the internal-force map."""
    acc: np.ndarray
    """(4, nz) accelerations of the four RK4 stages [rad/s^2, m/s^2]."""
    zt: np.ndarray
    """(nz,) stage coordinates [rad, m]."""
    zdt: np.ndarray
    """(nz,) stage velocities [rad/s, m/s]."""
    lam: np.ndarray
    """(nc,) stage contact forces [N, N m]."""
    f_int: np.ndarray
    """(n_int,) internal forces of the step being recorded [N]."""
    contact: np.ndarray
    """(n_arms, 3) contact quantities of the step being recorded (see contact_quantities)."""


def rk4_workspace(model):
    """An :class:`RK4Workspace` for ``model``: allocate once per run, pass to every rk4_hold / rk4_steps call.

    Plain Python, called with the run: the workspace makers run as the Python they are written in (only
    ``np.zeros``), so a run's start compiles nothing for them.
    """
    nz = model.nz
    return RK4Workspace(
        as_python(kkt_workspace)(model), as_python(force_workspace)(model), np.zeros((4, nz)), np.zeros(nz),
        np.zeros(nz), np.zeros(model.nc), np.zeros(model.n_int), np.zeros((model.n_arms, 3)),
    )


# Speed notes for the kernels called once per step or stage. A kernel that counts references increments and
# decrements that of every array argument (the model alone holds ~20 arrays, the workspace ~30) on entry to
# and exit from a call (~5 ns each) unless numba's pruning proves them unneeded, which it cannot across calls
# LLVM did not inline. These kernels allocate nothing, so they count no references at all (_jit.kernel); that
# halved the paper's control interval. They read ws.x directly, and the step loops call kkt_accel's stages
# themselves. A literal argument (f(x, 0)) compiles a second specialisation.


@kernel
def _stage_state(z, zd, h, s, ws):
    """The state (ws.zt, ws.zdt) at which RK4 stage s (0-3) evaluates the accelerations ws.acc[s]."""
    for i in range(z.shape[0]):
        if s == 0:
            ws.zt[i] = z[i]
            ws.zdt[i] = zd[i]
        elif s == 1:
            ws.zt[i] = z[i] + 0.5 * h * zd[i]
            ws.zdt[i] = zd[i] + 0.5 * h * ws.acc[0, i]
        elif s == 2:
            ws.zt[i] = z[i] + 0.5 * h * (zd[i] + 0.5 * h * ws.acc[0, i])
            ws.zdt[i] = zd[i] + 0.5 * h * ws.acc[1, i]
        else:
            ws.zt[i] = z[i] + h * (zd[i] + 0.5 * h * ws.acc[1, i])
            ws.zdt[i] = zd[i] + h * ws.acc[2, i]


@kernel
def _rk4_update(z, zd, h, ws):
    """(z, zd) <- the RK4 combination of the four stages, in place.

    Returns False (and leaves (z, zd) unchanged) if the new state is not finite.
    """
    finite = True
    for i in range(z.shape[0]):
        zn = z[i] + h * zd[i] + h * h / 6.0 * (ws.acc[0, i] + ws.acc[1, i] + ws.acc[2, i])
        zdn = zd[i] + h / 6.0 * (ws.acc[0, i] + 2.0 * ws.acc[1, i] + 2.0 * ws.acc[2, i] + ws.acc[3, i])
        finite = finite and np.isfinite(zn) and np.isfinite(zdn)
        ws.zt[i] = zn
        ws.zdt[i] = zdn
    for i in range(z.shape[0] if finite else 0):
        z[i] = ws.zt[i]
        zd[i] = ws.zdt[i]
    return finite


@inner_kernel
def rk4_hold(model, z, zd, tau, h, n_steps, ws, rec_z, rec_zd, rec_lam, rec_res, rec_fint, rec_contact, rec_cond):
    """Advance (z, zd) in place by ``n_steps`` RK4 steps of size h under the constant torque tau.

    Args:
        model: the compiled model.
        z, zd: (nz,) state, updated in place.
        tau: (nq,) joint torques held over the interval [N m].
        h: plant step [s].
        n_steps: number of steps.
        ws: the run's :class:`RK4Workspace` (from :func:`rk4_workspace`).
        rec_z, rec_zd: (n_steps, nz) outputs, state at the start of each step.
        rec_lam: (n_steps, nc) outputs, contact forces on the object [N, N m].
        rec_res: (n_steps, 2) outputs: max |g| [m or rad], max |A zd| [m/s or rad/s].
        rec_fint: (n_steps, n_int) outputs, internal forces C^T lam [N].
        rec_contact: (n_steps, n_arms, 3) outputs: N_i [N], T_i [N], d_i [m] (NaN for welds).
        rec_cond: (n_steps, n_arms) outputs, arm conditioning (Hadamard ratio) [-].

    Returns:
        the number of steps completed: n_steps, or the index k of the step whose result was not finite
        (row k is recorded, and (z, zd) is left at the start of step k).
    """
    kw = ws.kkt
    for k in range(n_steps):
        for i in range(model.nz):
            rec_z[k, i] = z[i]
            rec_zd[k, i] = zd[i]
        for s in range(4):
            _stage_state(z, zd, h, s, ws)
            model_terms(model, ws.zt, ws.zdt, kw)  # = kkt_accel (see above)
            kkt_assemble(model, tau, kw)
            kkt_factor(model, kw)
            kkt_solve(model, kw, kw.f, kw.c, ws.acc[s], ws.lam)
            if s == 0:  # the records reuse the first stage's terms at (z, zd): g, A zd, A, the arms' frames
                if model.int_mode == INT_F12:  # = internal_forces_of, its branches called directly
                    ws.f_int[0] = f12_force(model, z, ws.lam)
                elif model.int_mode == INT_LINKAGE:
                    prepare_force_map(model, z, kw.A, ws.forces)  # see prepare_force_map
                    linkage_forces(model, ws.lam, ws.forces, ws.f_int)
                contact_quantities(model, z, ws.lam, ws.contact)
                _record_step(model, k, ws, rec_lam, rec_res, rec_fint, rec_contact, rec_cond)
        if not _rk4_update(z, zd, h, ws):
            return k
    return n_steps


@inner_kernel
def _record_step(model, k, ws, rec_lam, rec_res, rec_fint, rec_contact, rec_cond):
    """Row k of the records from RK4's first stage: its terms are in ws.kkt, its forces in ws.lam, ws.f_int
    and ws.contact."""
    res_pos = 0.0
    res_vel = 0.0
    for r in range(model.nc):
        res_pos = max(res_pos, abs(ws.kkt.g[r]))
        res_vel = max(res_vel, abs(ws.kkt.vel[r]))
        rec_lam[k, r] = ws.lam[r]
    rec_res[k, 0] = res_pos
    rec_res[k, 1] = res_vel
    for m in range(model.n_int):
        rec_fint[k, m] = ws.f_int[m]
    for a in range(model.n_arms):
        for c in range(3):
            rec_contact[k, a, c] = ws.contact[a, c]
        rec_cond[k, a] = arm_conditioning_of_frames(model, a, ws.kkt.P[a])


@kernel
def rk4_steps(model, z, zd, tau, h, n_steps, ws):
    """Advance (z, zd) in place by n_steps RK4 steps under tau, recording nothing (the bare plant step).

    Args:
        ws: the run's :class:`RK4Workspace`.

    Returns the number of steps completed (fewer if a state became non-finite).
    """
    kw = ws.kkt
    for k in range(n_steps):
        for s in range(4):
            _stage_state(z, zd, h, s, ws)
            model_terms(model, ws.zt, ws.zdt, kw)  # = kkt_accel (see above)
            kkt_assemble(model, tau, kw)
            kkt_factor(model, kw)
            kkt_solve(model, kw, kw.f, kw.c, ws.acc[s], ws.lam)
        if not _rk4_update(z, zd, h, ws):
            return k
    return n_steps


@kernel(allocates=True)
def project_state(model, z, zd, iterations, tol):
    """M-weighted Gauss-Newton projection of (z, zd) onto g(z) = 0, then of zd onto A zd = 0 (in place).

    Each position iteration takes dz = -M^-1 A^T (A M^-1 A^T)^-1 g, the smallest correction in the kinetic
    metric, with the KKT solver's factors ([[M, -A^T], [A, 0]] [dz; mu] = [0; g]). Returns the max |g| [m]
    met before the last correction.
    """
    ws = kkt_workspace(model)
    zero = np.zeros(model.nz)
    dx = np.empty(model.nz)
    mu = np.empty(model.nc)
    res = 0.0
    current = False  # whether ws holds the terms at the current z
    for _ in range(iterations + 1):
        model_terms(model, z, zd, ws)  # g, A and M do not depend on zd; vel = A zd is used below
        current = True
        res = 0.0
        for r in range(model.nc):
            res = max(res, abs(ws.g[r]))
        if res <= tol:
            break
        kkt_factor(model, ws)
        kkt_solve(model, ws, zero, ws.g, dx, mu)
        for i in range(model.nz):
            z[i] -= dx[i]
        current = False
    if not current:
        model_terms(model, z, zd, ws)
    kkt_factor(model, ws)
    kkt_solve(model, ws, zero, ws.vel, dx, mu)
    for i in range(model.nz):
        zd[i] -= dx[i]
    return res


@kernel(allocates=True)
def start_pose(model, z, iterations, tol, A, g_pts, cond):
    """Close the chain at a start pose and measure it there, in one compiled call.

    Projects z (at rest) onto g(z) = 0 in place (:func:`project_state`), then fills, at the projected pose, the
    constraint Jacobian A (nc, nz), the grasp points g_pts (n_arms, 2) [m] and each arm's conditioning
    cond (n_arms,) [-]. Returns the residual max |g| met before the last correction [m].
    """
    zd = np.zeros(model.nz)
    res = project_state(model, z, zd, iterations, tol)
    g = np.empty(model.nc)
    ad = np.empty(model.nc)
    constraints(model, z, zd, g, A, ad)
    grasp_points(model, z, g_pts)
    for a in range(model.n_arms):
        cond[a] = arm_conditioning(model, z, a)
    return res
