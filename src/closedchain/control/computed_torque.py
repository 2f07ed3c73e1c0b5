"""Computed-torque position + internal-force control in object space (docs/model.md §5, paper eq. 11-13).

    u = pdd_d + Kd (pd_d - pd) + Kp (p_d - p)

1. zdd from [A; P] zdd = [-Adot zd; u]  (the ideal constraint, no Baumgarte term);
2. tau and the model's contact forces from [[S, A^T], [0, C^T]] [tau; lam] = [M^ zdd + h^; f_d],

with M^, h^ the controller's (estimated) model and f_int = C^T lam the internal forces. Step 2 is square:
nz + n_int = nq + nc. Multiplying it by the task velocity map gives the paper's D tau = U^ u + b^.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..contact import ForceWorkspace, force_workspace, internal_force_map_into
from ..dynamics import (
    KKTWorkspace,
    constraint_terms,
    kkt_workspace,
    model_terms,
    solve_factored,
    solve_inplace,
)
from ..loop import register_step
from ..model import Model
from ..scenario.compile import System
from ..trajectory import TaskTrajectory, desired_at
from .base import CompiledController
from .force_feedback import force_command
from .hold_aware import HOLD_FORMS, MIDPOINT, move_command, predict_midpoint


@inner_kernel
def task_accelerations(model, A, adzd, u, with_bias, zdd, K1, perm1):
    """The law's first solve, [A; P] zdd = [-Adot zd; u] (without Adot zd when ``with_bias`` is False): zdd (nz,)
    output; K1 (nz, nz) is left holding the factor, perm1 (nz,) its row swaps. Returns the smallest pivot."""
    nz = model.nz
    nc = model.nc
    for r in range(nc):
        for j in range(nz):
            K1[r, j] = A[r, j]
        zdd[r] = -adzd[r] if with_bias else 0.0
    for r in range(model.n_task):
        for j in range(nz):
            K1[nc + r, j] = model.task_P[r, j]
        zdd[nc + r] = u[r]
    return solve_inplace(K1, zdd, perm1)


@inner_kernel
def _generalised_force(model, M, hv, zdd, with_bias, rhs):
    """rhs[:nz] = M zdd + h (without h when ``with_bias`` is False)."""
    nz = model.nz
    for i in range(nz):
        acc = hv[i] if with_bias else 0.0
        for j in range(nz):
            acc += M[i, j] * zdd[j]
        rhs[i] = acc


@inner_kernel
def _ct_solve(model, z, zd, u, f_d, with_bias, tau, lam, zdd, w):
    """The two solves of the computed-torque law; without bias terms (Adot zd, h) when ``with_bias`` is False.

    ``w``: the :class:`CTWork` of ``model``.
    """
    model_terms(model, z, zd, w.terms)  # A, Adot zd, M and h, each arm's frames once (into w.A, w.adzd, w.M, w.hv)
    piv1 = task_accelerations(model, w.A, w.adzd, u, with_bias, zdd, w.K1, w.perm1)
    _generalised_force(model, w.M, w.hv, zdd, with_bias, w.rhs)
    piv2 = torque_for_force(model, z, w.A, f_d, tau, lam, w)
    return min(piv1, piv2)


@inner_kernel
def _sample_solve(model, z, zd, u, f_d, keep, tau, lam, zdd, w):
    """The law at the sample state (z, zd), its factors kept for the next sample's linear part
    (:func:`linear_at_last_sample`): the first solve's in w.S1, M in w.SM, and the second solve's in w.S2.
    Without ``keep`` (hold-aware law, nothing learning from it) only the first solve is made: its accelerations
    are all the prediction of the mid-interval state needs, and tau, lam are left as they were."""
    if not keep:
        constraint_terms(model, z, zd, w.terms)
        return task_accelerations(model, w.A, w.adzd, u, True, zdd, w.S1, w.sp1)
    model_terms(model, z, zd, w.terms)
    piv1 = task_accelerations(model, w.A, w.adzd, u, True, zdd, w.S1, w.sp1)
    _generalised_force(model, w.M, w.hv, zdd, True, w.rhs)
    for i in range(model.nz):
        for j in range(model.nz):
            w.SM[i, j] = w.M[i, j]
    piv2 = _force_solve(model, z, w.A, f_d, tau, lam, w, w.S2, w.sp2)
    return min(piv1, piv2)


@inner_kernel
def torque_for_force(model, z, A, f_d, tau, lam, w):
    """tau and the contact forces that give the generalised force F with the internal forces f_d:
    [[S, A^T], [0, C^T]] [tau; lam] = [F; f_d] (square: nz + n_int = nq + nc).

    Args:
        A: (nc, nz) constraint Jacobian at z; f_d: (n_int,) internal forces [N].
        tau: (nq,) output [N m]; lam: (nc,) output contact forces [N, N m].
        w: the :class:`CTWork` of ``model``; F (nz,) [N m, N] is read from ``w.rhs[:nz]``.

    Returns:
        the smallest pivot of the solve (0 = singular).
    """
    return _force_solve(model, z, A, f_d, tau, lam, w, w.K2, w.perm2)


@inner_kernel
def _force_solve(model, z, A, f_d, tau, lam, w, K2, perm2):
    """:func:`torque_for_force` with the matrix K2 (nq + nc, nq + nc), left holding its factor (row swaps in
    perm2)."""
    nz = model.nz
    nc = model.nc
    nq = model.nq
    Cmap = w.Cmap
    internal_force_map_into(model, z, A, w.fw, Cmap)
    n2 = nq + nc
    for i in range(n2):
        for j in range(n2):
            K2[i, j] = 0.0
    rhs = w.rhs
    for i in range(nz):
        if i < nq:
            K2[i, i] = 1.0
        for r in range(nc):
            K2[i, nq + r] = A[r, i]
    for m in range(model.n_int):
        for r in range(nc):
            K2[nz + m, nq + r] = Cmap[m, r]
        rhs[nz + m] = f_d[m]
    piv = solve_inplace(K2, rhs, perm2)
    for i in range(nq):
        tau[i] = rhs[i]
    for r in range(nc):
        lam[r] = rhs[nq + r]
    return piv


@inner_kernel
def linear_at_last_sample(model, v, e_f, tau, w):
    """:func:`computed_torque_linear` at the state of the last sample whose law kept its factors
    (:func:`_sample_solve` with ``keep``), from those factors: two substitutions instead of two eliminations,
    with the bits of a fresh evaluation there. tau: (nq,) output [N m]."""
    nz = model.nz
    nc = model.nc
    zdd = w.zdd_lin
    for r in range(nc):
        zdd[r] = 0.0
    for r in range(model.n_task):
        zdd[nc + r] = v[r]
    solve_factored(w.S1, w.sp1, zdd)
    rhs = w.rhs
    _generalised_force(model, w.SM, w.hv, zdd, False, rhs)
    for m in range(model.n_int):
        rhs[nz + m] = e_f[m]
    solve_factored(w.S2, w.sp2, rhs)
    for i in range(model.nq):
        tau[i] = rhs[i]


@inner_kernel
def task_command(model, offset, sines, minjerk, is_minjerk, kp, kd, t, z, zd, u, desired):
    """u = pdd_d + Kd (pd_d - P zd) + Kp (p_d - P z) at time t (paper eq. 12); u: (n_task,) output.

    ``desired``: (3, n_task) work space for p_d, pd_d, pdd_d.
    """
    n = model.n_task
    p_d = desired[0]
    pd_d = desired[1]
    pdd_d = desired[2]
    desired_at(offset, sines, minjerk, is_minjerk, t, p_d, pd_d, pdd_d)
    for r in range(n):
        p = 0.0
        pd = 0.0
        for j in range(model.nz):
            p += model.task_P[r, j] * z[j]
            pd += model.task_P[r, j] * zd[j]
        u[r] = pdd_d[r] + kd[r] * (pd_d[r] - pd) + kp[r] * (p_d[r] - p)


@inner_kernel
def computed_torque(model, z, zd, u, f_d, tau, lam, zdd, w):
    """The computed-torque law of the model ``model`` at state (z, zd).

    Args:
        model: the controller's model.
        z, zd: (nz,) measured state.
        u: (n_task,) commanded task acceleration [m/s^2, rad/s^2].
        f_d: (n_int,) desired internal forces [N].
        tau: (nq,) output torques [N m]; lam: (nc,) output model contact forces [N, N m];
        zdd: (nz,) output model accelerations.
        w: work arrays (:func:`ct_work` of ``model``).

    Returns:
        the smaller of the two solves' smallest pivots (0 = singular).
    """
    return _ct_solve(model, z, zd, u, f_d, True, tau, lam, zdd, w)


@inner_kernel
def computed_torque_linear(model, z, v, e_f, tau, w):
    """The linear part G^ of the computed-torque law at z: tau = G^ [v; e_f] (docs/model.md §7).

    Solves [A; P] zdd = [0; v], then [[S, A^T], [0, C^T]] [tau; lam] = [M^ zdd; e_f]: the law without
    Adot zd and h^. It depends on z only. D tau = U^ v holds exactly.

    Args:
        v: (n_task,) task acceleration error [m/s^2, rad/s^2]; e_f: (n_int,) internal-force error [N].
        tau: (nq,) output [N m]; w: work arrays (:func:`ct_work` of ``model``).
    """
    return _ct_solve(model, z, w.zero, v, e_f, False, tau, w.lam_lin, w.zdd_lin, w)


class CTSettings(NamedTuple):
    """Settings of the computed-torque controller.

    Attributes:
        est: the controller's (estimated) model; traj: desired task motion.
        kp, kd: (n_task,) gains [1/s^2], [1/s]; f_d: (n_int,) desired internal forces [N].
        dt: the control interval the torque is held over [s]; hold: the form of the law
            (:data:`closedchain.control.hold_aware.HOLD_FORMS`: at the sample, or for the hold's midpoint);
            hold_iterations: how often the midpoint form predicts the mid-interval state and solves again.
        force_kp [-], force_ki [1/s]: gains of the internal-force PI loop (closedchain.control.force_feedback).
        force_sensor: whether the law reads the force sensor (only with internal-force feedback).
        keep_factors: the hold-aware form keeps the factors of the law at the sample state too, for a learner's
            linear part at the next sample (:func:`linear_at_last_sample`); the sample form always keeps them.
    """

    est: Model
    traj: TaskTrajectory
    kp: np.ndarray
    kd: np.ndarray
    f_d: np.ndarray
    dt: float
    hold: int
    hold_iterations: int
    force_kp: float = 0.0
    force_ki: float = 0.0
    force_sensor: bool = False
    keep_factors: bool = False


class CTWork(NamedTuple):
    """Work arrays of the law for one model, allocated once with the controller's state (a compiled step
    allocates nothing: see :func:`closedchain._jit.loop_kernel`).

    Attributes:
        g, adzd: (nc,); A: (nc, nz); K1, M: (nz, nz); hv: (nz,); Cmap: (n_int, nc); K2: (nq + nc, nq + nc);
        rhs: (nq + nc,): the two solves'. desired: (3, n_task) p_d, pd_d, pdd_d. zero: (nz,) zeros (the
        linear part's velocity); lam_lin: (nc,), zdd_lin: (nz,) the linear part's discarded outputs.
        v, pd: (n_task,); e_f, f_meas: (n_int,): the training signal's (closedchain.control.neural).
        z_m, zd_m: (nz,) the predicted mid-interval state of the hold-aware form.
        fw: the internal-force map's work arrays (:func:`closedchain.contact.force_workspace`).
        terms: the model's terms at the law's state (:func:`closedchain.dynamics.model_terms`); g, A, adzd, M and
            hv are its arrays.
        perm1: (nz,), perm2: (nq + nc,) int64: the row swaps of K1's and K2's factors.
        S1: (nz, nz), sp1: (nz,), S2: (nq + nc, nq + nc), sp2: (nq + nc,), SM: (nz, nz): the first and second
            solves' factors and M of the law at the last sample state whose factors were kept
            (:func:`linear_at_last_sample`).
    """

    g: np.ndarray
    A: np.ndarray
    adzd: np.ndarray
    K1: np.ndarray
    M: np.ndarray
    hv: np.ndarray
    Cmap: np.ndarray
    K2: np.ndarray
    rhs: np.ndarray
    desired: np.ndarray
    zero: np.ndarray
    lam_lin: np.ndarray
    zdd_lin: np.ndarray
    v: np.ndarray
    pd: np.ndarray
    e_f: np.ndarray
    f_meas: np.ndarray
    z_m: np.ndarray
    zd_m: np.ndarray
    fw: ForceWorkspace
    terms: KKTWorkspace
    perm1: np.ndarray
    perm2: np.ndarray
    S1: np.ndarray
    sp1: np.ndarray
    S2: np.ndarray
    sp2: np.ndarray
    SM: np.ndarray


def ct_work(model: Model) -> CTWork:
    """Work arrays of the computed-torque law of ``model``."""
    nz, nc, nq, n_int, n = model.nz, model.nc, model.nq, model.n_int, model.n_task
    terms = kkt_workspace(model)
    return CTWork(terms.g, terms.A, terms.adzd, np.zeros((nz, nz)), terms.M, terms.hv, np.zeros((n_int, nc)),
                  np.zeros((nq + nc, nq + nc)), np.zeros(nq + nc), np.zeros((3, n)), np.zeros(nz), np.zeros(nc),
                  np.zeros(nz), np.zeros(n), np.zeros(n), np.zeros(n_int), np.zeros(n_int), np.zeros(nz), np.zeros(nz),
                  force_workspace(model), terms, np.zeros(nz, dtype=np.int64), np.zeros(nq + nc, dtype=np.int64),
                  np.zeros((nz, nz)), np.zeros(nz, dtype=np.int64), np.zeros((nq + nc, nq + nc)),
                  np.zeros(nq + nc, dtype=np.int64), np.zeros((nz, nz)))


class CTState(NamedTuple):
    """What the law last commanded, and its work arrays.

    Attributes:
        u: (n_task,) commanded task acceleration [m/s^2, rad/s^2]; lam: (nc,) the model's contact forces [N, N m];
        zdd: (nz,) the model's accelerations; work: :class:`CTWork`; f_c: (n_int,) the internal force the law
        was asked for [N]; f_integral: (n_int,) the force loop's integral [N s]; f_meas: (n_int,) its reading [N].
    """

    u: np.ndarray
    lam: np.ndarray
    zdd: np.ndarray
    work: CTWork
    f_c: np.ndarray
    f_integral: np.ndarray
    f_meas: np.ndarray


def ct_state(est: Model) -> CTState:
    n = est.n_int
    return CTState(np.zeros(est.n_task), np.zeros(est.nc), np.zeros(est.nz), ct_work(est), np.zeros(n), np.zeros(n),
                   np.zeros(n))


@inner_kernel
def ct_law(settings, state, k, t, z, zd, lam_sensor, tau, corrected, du, df, u_nom):
    """The law of :func:`step`; with ``corrected`` its references are moved before the solve whose torque is
    held: the task command by du (n_task,) and the internal force by df (n_int,), and u_nom (n_task,) gets the
    command before the move (reference compensation). The hold-aware form predicts the mid-interval state from
    the unmoved command's accelerations (what the move is meant to achieve), so only its last solve is moved.
    Without ``corrected`` du, df and u_nom are not touched."""
    tr = settings.traj
    w = state.work
    midpoint = settings.hold == MIDPOINT
    force_command(settings.est, z, lam_sensor, settings.f_d, settings.force_kp, settings.force_ki, settings.dt, k,
                  state.f_integral, state.f_meas, state.f_c)
    if corrected:
        for m in range(df.shape[0]):
            state.f_c[m] += df[m]
    task_command(settings.est, tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, settings.kp, settings.kd, t, z, zd,
                 state.u, w.desired)
    if corrected and not midpoint:
        move_command(state.u, du, u_nom)
    _sample_solve(settings.est, z, zd, state.u, state.f_c, settings.keep_factors or not midpoint, tau, state.lam,
                  state.zdd, w)
    if midpoint:
        t_m = t + 0.5 * settings.dt
        last = settings.hold_iterations - 1
        for it in range(settings.hold_iterations):
            predict_midpoint(z, zd, state.zdd, settings.dt, w.z_m, w.zd_m)
            task_command(settings.est, tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, settings.kp, settings.kd, t_m,
                         w.z_m, w.zd_m, state.u, w.desired)
            if it < last:  # only its accelerations are needed, for the next prediction
                constraint_terms(settings.est, w.z_m, w.zd_m, w.terms)
                task_accelerations(settings.est, w.A, w.adzd, state.u, True, state.zdd, w.K1, w.perm1)
                continue
            if corrected:
                move_command(state.u, du, u_nom)
            computed_torque(settings.est, w.z_m, w.zd_m, state.u, state.f_c, tau, state.lam, state.zdd, w)


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """tau = the computed-torque law on the estimated model at (z, zd), for u of paper eq. 12 at t; or, in the
    hold-aware form, the same law for the middle of the hold (closedchain.control.hold_aware)."""
    ct_law(settings, state, k, t, z, zd, lam_sensor, tau, False, state.u, state.f_c, state.u)


register_step(CTSettings, step)


class ComputedTorque(CompiledController):
    """Computed-torque position and internal-force control on the estimated model (docs/model.md §5)."""

    step_kernel = staticmethod(step)
    name = "computed_torque"

    @property
    def nq(self) -> int:
        return self.settings.est.nq

    def init(self) -> CTState:
        return ct_state(self.settings.est)


def ct_settings(system: System) -> CTSettings:
    ctrl = system.scenario.controller
    return CTSettings(system.est_model, system.trajectory, system.kp, system.kd, system.f_d,
                      float(system.settings.dt_ctrl), HOLD_FORMS[ctrl.hold], int(ctrl.hold_iterations),
                      float(ctrl.force_kp), float(ctrl.force_ki),
                      bool(ctrl.force_kp > 0 or ctrl.force_ki > 0))


def build(system: System) -> ComputedTorque:
    return ComputedTorque(ct_settings(system))
