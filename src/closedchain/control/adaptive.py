"""Adaptive computed torque (Slotine and Li) in object space: the inertial parameters estimated on line.

The mass matrix and bias of the arms and the object are linear in the inertial parameters
theta = [link_mass (nq), link_inertia (nq), obj_mass, obj_inertia]; the controller adapts their scales
phi_p = theta_p / theta_p,est (1 at the start: the controller's model) and applies, at each sample,

    e = x_d - x,   xd_r = xd_d + Lambda e,   xdd_r = xdd_d + Lambda ed,   s = xd - xd_r   (x = P z)
    zd_r = J xd_r,   [A; P] zdd_r = [-Adot(zd) zd_r; xdd_r]          (J = [A; P]^-1 [0; I])
    Y_p = M_p zdd_r + C_p(zd) zd_r + g_p                              (nz,), one column per parameter
    F = Y phi + D zd - M^ J K s,   M^ = sum_p phi_p M_p
    [[S, A^T], [0, C^T]] [tau; lam] = [F; f_c]                        (as computed torque's second solve)
    phi <- max(phi - dt gamma (J^T Y)^T s / (1 + |J^T Y|^2 / Y_0^2), min_fraction)

M_p, h_p are the mass matrix and bias of a "unit model": the estimated model with every inertial parameter
0 but theta_p = theta_p,est (and no joint friction; D, the estimated model's joint friction, is known and not
adapted). The Christoffel term is exact by polarisation, since C_p(zd) w is symmetric and bilinear in (zd, w):
C_p(zd) w = [h_p(z, zd + w) - h_p(z, zd - w)] / 4, and g_p = h_p(z, 0); so is Adot(zd) zd_r, from Adot(v) v of
:func:`closedchain.dynamics.constraint_terms` (holonomic grasps: Adot(v) w is the Hessian of g on (v, w)).

Lambda and K are the roots of s^2 + kd s + kp (the scenario's gains): with phi fixed at a perfect model the law
gives Mx (sd + K s) + Cx s = 0 in the task space, the error dynamics of computed torque but for the Coriolis
term Cx s that makes the Lyapunov function 1/2 s^T Mx s + 1/2 |phi - phi_true|^2 / gamma fall (Slotine and Li,
Int. J. Robotics Research 6(3), 1987; IEEE Trans. Automatic Control 33(11), 1988), written in the reduced
coordinates along the constraints (McClamroch and Wang, IEEE Trans. Automatic Control 33(5), 1988). The step is
normalised (the denominator) so that a large regressor cannot make it jump; see docs/controllers.md.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..dynamics import constraint_terms, factor_inplace, solve_factored
from ..kinematics import arm_frames, link_mass_and_bias_of_frames, object_mass_and_bias
from ..loop import register_step
from ..model import Model
from ..scenario.compile import System
from ..scenario.load import ScenarioError
from ..trajectory import desired_at
from .base import CompiledController
from .computed_torque import CTSettings, CTWork, ct_settings, ct_work, torque_for_force
from .force_feedback import force_command

ESTIMATES_INITIAL = "adaptive_estimates_initial.npz"
"""In a run folder: the estimates the run started from (its scenario.toml names the file)."""
ESTIMATES_FINAL = "adaptive_estimates.npz"
"""In a run folder: the estimates at every sample of the run (the last row is what the next trial starts from)."""


def parameter_names(model: Model) -> list[str]:
    """Names of the adapted parameters, in order: ``link_mass[i]``, ``link_inertia[i]`` (i indexes q), ``obj_mass``,
    ``obj_inertia``."""
    return ([f"link_mass[{i}]" for i in range(model.nq)] + [f"link_inertia[{i}]" for i in range(model.nq)]
            + ["obj_mass", "obj_inertia"])


def inertial_parameters(model: Model) -> np.ndarray:
    """theta (2 nq + 2,): link masses [kg], link inertias [kg m^2], object mass [kg] and object inertia [kg m^2]."""
    return np.concatenate([model.link_mass, model.link_inertia, [model.obj_mass, model.obj_inertia]])


def unit_model(model: Model, p: int | None) -> Model:
    """The model with every inertial parameter and the joint friction 0, except parameter p (an index into
    :func:`parameter_names`; None: none) at its value."""
    theta = inertial_parameters(model)
    only = np.where(np.arange(theta.size) == p, theta, 0.0) if p is not None else np.zeros(theta.size)
    nq = model.nq
    return model._replace(link_mass=only[:nq].copy(), link_inertia=only[nq:2 * nq].copy(), obj_mass=float(only[-2]),
                          obj_inertia=float(only[-1]), joint_damping=np.zeros(nq))


def gain_pair(kp: np.ndarray, kd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(Lambda, K) [1/s]: the roots of s^2 + kd s + kp per task coordinate, Lambda the smaller.

    Lambda + K = kd and Lambda K = kp, so the law's error dynamics with a perfect model are computed torque's.
    Complex roots (kd^2 < 4 kp) have no such pair: both are kd / 2 (critical damping at the same kd).
    """
    kp = np.asarray(kp, dtype=float)
    kd = np.asarray(kd, dtype=float)
    disc = kd * kd - 4.0 * kp
    root = np.sqrt(np.where(disc > 0.0, disc, 0.0))
    return 0.5 * (kd - root), 0.5 * (kd + root)


class AdaptiveSettings(NamedTuple):
    """Settings of adaptive computed torque.

    Attributes:
        ct: the computed-torque settings (estimated model, desired motion, kp, kd, f_d, dt, force loop).
        lam_gain: (n_task,) Lambda, the sliding surface's rate [1/s]; k_gain: (n_task,) K, the rate s decays at
            [1/s] (:func:`gain_pair` of kp, kd).
        gain: adaptation gain gamma [1/J]; y_scale: Y_0 of the step's normalisation [N, N m];
        min_fraction: the smallest phi_p allowed [-]; train: adapt (false: phi stays as it starts).
        force_sensor: whether the law reads the force sensor (only with internal-force feedback).
    """

    ct: CTSettings
    lam_gain: np.ndarray
    k_gain: np.ndarray
    gain: float
    y_scale: float
    min_fraction: float
    train: bool
    force_sensor: bool


class AdaptiveWork(NamedTuple):
    """The law's work arrays and unit models, allocated with the state (a compiled step allocates nothing).

    Attributes:
        ct: :class:`closedchain.control.computed_torque.CTWork` (A, K1, the second solve, the desired motion).
        unit: the unit model of the link parameters: its link_mass and link_inertia (nq,) are work arrays, zero
            but for the one parameter being evaluated; unit_obj_mass, unit_obj_inertia: the object's two.
        theta, omega (n_max,), P (n_max + 1, 2): one arm's frames (link angles [rad], their rates [rad/s], joint
            positions [m]; :func:`closedchain.kinematics.arm_frames`); vel: (nz,) the velocity a bias is taken at.
        Mp (nz, nz), hp (nz,): one unit model's mass matrix and bias; Y: (nz, n_p) the regressor;
        Mhat: (nz, nz) sum_p phi_p M_p; J: (nz, n_task) the task velocity map; Yx: (n_task, n_p) J^T Y.
        e, xd_r, xdd_r, s, ks: (n_task,) error [m, rad], reference rate and acceleration, s [m/s, rad/s], K s.
        zd_r, zdd_r, a_fb: (nz,) reference rate and acceleration, feedback acceleration J K s.
        ad_plus, ad_minus: (nc,) Adot(v) v at v = zd +- zd_r.
    """

    ct: CTWork
    unit: Model
    unit_obj_mass: Model
    unit_obj_inertia: Model
    theta: np.ndarray
    omega: np.ndarray
    P: np.ndarray
    vel: np.ndarray
    Mp: np.ndarray
    hp: np.ndarray
    Y: np.ndarray
    Mhat: np.ndarray
    J: np.ndarray
    Yx: np.ndarray
    e: np.ndarray
    xd_r: np.ndarray
    xdd_r: np.ndarray
    s: np.ndarray
    ks: np.ndarray
    zd_r: np.ndarray
    zdd_r: np.ndarray
    a_fb: np.ndarray
    ad_plus: np.ndarray
    ad_minus: np.ndarray


def adaptive_work(est: Model) -> AdaptiveWork:
    """Work arrays and unit models of the law on the estimated model ``est``."""
    nz, nc, nq, n = est.nz, est.nc, est.nq, est.n_task
    n_p = 2 * nq + 2
    n_max = int(np.max(est.arm_nl))
    unit = unit_model(est, None)  # every parameter 0; the step fills in one at a time
    return AdaptiveWork(ct_work(est), unit, unit_model(est, n_p - 2), unit_model(est, n_p - 1), np.zeros(n_max),
                        np.zeros(n_max), np.zeros((n_max + 1, 2)), np.zeros(nz), np.zeros((nz, nz)), np.zeros(nz),
                        np.zeros((nz, n_p)), np.zeros((nz, nz)), np.zeros((nz, n)), np.zeros((n, n_p)), np.zeros(n),
                        np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(nz), np.zeros(nz), np.zeros(nz),
                        np.zeros(nc), np.zeros(nc))


class AdaptiveState(NamedTuple):
    """The estimates and what the law keeps between samples.

    Attributes:
        phi: (n_p,) current parameter scales phi_p = theta_p / theta_p,est [-];
        history: (K + 1, n_p) phi at every sample: row k is what sample k used, row K what the run ended with;
            NaN for samples a run did not reach.
        f_c, f_integral, f_meas: (n_int,) the internal-force command [N], the force loop's integral [N s] and its
            reading [N]; lam: (nc,) the model's contact forces [N, N m]; work: :class:`AdaptiveWork`.
    """

    phi: np.ndarray
    history: np.ndarray
    f_c: np.ndarray
    f_integral: np.ndarray
    f_meas: np.ndarray
    lam: np.ndarray
    work: AdaptiveWork

    @property
    def estimates(self) -> np.ndarray:
        """The current phi (a copy)."""
        return self.phi.copy()


@inner_kernel
def task_velocity_map(model, A, w):
    """J (nz, n_task) = [A; P]^-1 [0; I] into w.J, one factor and a substitution per column: zd = J xd on the
    constraint manifold. Leaves the factor of [A; P] in w.ct.K1 (row swaps in w.ct.perm1)."""
    nz = model.nz
    nc = model.nc
    K1 = w.ct.K1
    col = w.vel
    for r in range(nc):
        for j in range(nz):
            K1[r, j] = A[r, j]
    for r in range(model.n_task):
        for j in range(nz):
            K1[nc + r, j] = model.task_P[r, j]
    piv = factor_inplace(K1, w.ct.perm1)
    for c in range(model.n_task):
        for i in range(nz):
            col[i] = 0.0 if piv > 0.0 else np.nan
        col[nc + c] = 1.0
        if piv > 0.0:
            solve_factored(K1, w.ct.perm1, col)
        for i in range(nz):
            w.J[i, c] = col[i]


@inner_kernel
def adot_times(model, z, v, u, out, w):
    """Adot(z, v) u (nc,) by polarisation: [Adot(v + u)(v + u) - Adot(v - u)(v - u)] / 4 (exact: symmetric bilinear).

    Leaves A at z in w.ct.A; ``out`` (nc,) may be w.ct.adzd (written last), not another of w's arrays.
    """
    vel = w.vel
    for i in range(model.nz):
        vel[i] = v[i] + u[i]
    constraint_terms(model, z, vel, w.ct.terms)
    for r in range(model.nc):
        w.ad_plus[r] = w.ct.adzd[r]
    for i in range(model.nz):
        vel[i] = v[i] - u[i]
    constraint_terms(model, z, vel, w.ct.terms)
    for r in range(model.nc):
        w.ad_minus[r] = w.ct.adzd[r]
    for r in range(model.nc):
        out[r] = 0.25 * (w.ad_plus[r] - w.ad_minus[r])


@inner_kernel
def reference(model, traj, lam_gain, t, z, zd, w):
    """Errors, s, the reference motion (xd_r, xdd_r; zd_r, zdd_r) and J at sample time t, into w."""
    n = model.n_task
    nz = model.nz
    nc = model.nc
    p_d = w.ct.desired[0]
    pd_d = w.ct.desired[1]
    pdd_d = w.ct.desired[2]
    desired_at(traj.offset, traj.sines, traj.minjerk, traj.is_minjerk, t, p_d, pd_d, pdd_d)
    for r in range(n):
        x = 0.0
        xd = 0.0
        for j in range(nz):
            x += model.task_P[r, j] * z[j]
            xd += model.task_P[r, j] * zd[j]
        w.e[r] = p_d[r] - x
        w.xd_r[r] = pd_d[r] + lam_gain[r] * w.e[r]
        w.xdd_r[r] = pdd_d[r] + lam_gain[r] * (pd_d[r] - xd)
        w.s[r] = xd - w.xd_r[r]
    A = w.ct.A
    constraint_terms(model, z, zd, w.ct.terms)
    task_velocity_map(model, A, w)
    for i in range(nz):
        acc = 0.0
        for c in range(n):
            acc += w.J[i, c] * w.xd_r[c]
        w.zd_r[i] = acc
    adot_times(model, z, zd, w.zd_r, w.ct.adzd, w)
    for r in range(nc):
        w.zdd_r[r] = -w.ct.adzd[r]
    for r in range(n):
        w.zdd_r[nc + r] = w.xdd_r[r]
    solve_factored(w.ct.K1, w.ct.perm1, w.zdd_r)  # [A; P] at z, factored by task_velocity_map


@inner_kernel
def _clear(Mp, hp, o, n):
    """Zero rows and columns o ... o + n - 1 of Mp and those entries of hp."""
    for i in range(o, o + n):
        hp[i] = 0.0
        for j in range(o, o + n):
            Mp[i, j] = 0.0


@inner_kernel
def _add_column(Y, p, coef, hp, Mp, zdd_r, with_mass, phi_p, Mhat, o, n):
    """Y[:, p] += coef hp (+ Mp zdd_r, and Mhat += phi_p Mp, when ``with_mass``), for hp and Mp nonzero only in
    rows and columns o ... o + n - 1 (the other rows of Y and Mhat would get exact zeros)."""
    for i in range(o, o + n):
        acc = coef * hp[i]
        if with_mass:
            for j in range(o, o + n):
                acc += Mp[i, j] * zdd_r[j]
                Mhat[i, j] += phi_p * Mp[i, j]
        Y[i, p] += acc


@inner_kernel
def regressor(est, phi, z, zd, zd_r, zdd_r, w):
    """Y (nz, n_p) with Y_p = M_p zdd_r + C_p(zd) zd_r + g_p, and M^ = sum_p phi_p M_p, into w.Y and w.Mhat.

    Three passes over the parameters: h_p at zd + zd_r (weight 1/4), at zd - zd_r (weight -1/4), and at 0 (weight
    1, with M_p): the polarised Christoffel term plus gravity. A link's mass and inertia parameters touch only
    its arm's block, and only through that link (:func:`closedchain.kinematics.link_mass_and_bias_of_frames`); a
    link inertia has no velocity or gravity terms, so it enters the last pass only. The object's parameters have
    no velocity terms either.
    """
    nz = est.nz
    nq = est.nq
    Y = w.Y
    Mhat = w.Mhat
    Mp = w.Mp
    hp = w.hp
    vel = w.vel
    unit = w.unit
    for i in range(nz):
        for p in range(Y.shape[1]):
            Y[i, p] = 0.0
        for j in range(nz):
            Mhat[i, j] = 0.0
            Mp[i, j] = 0.0
        hp[i] = 0.0
    for stage in range(3):
        coef = 0.25 if stage == 0 else (-0.25 if stage == 1 else 1.0)
        for i in range(nz):
            if stage == 0:
                vel[i] = zd[i] + zd_r[i]
            elif stage == 1:
                vel[i] = zd[i] - zd_r[i]
            else:
                vel[i] = 0.0
        for a in range(est.n_arms):
            arm_frames(unit, z, vel, a, w.theta, w.omega, w.P)
            q0 = est.arm_q0[a]
            nl = est.arm_nl[a]
            for j in range(nl):
                i = q0 + j
                for kind in range(2):
                    if kind == 1 and stage < 2:
                        continue
                    p = i + kind * nq
                    _clear(Mp, hp, q0, nl)
                    if kind == 0:
                        link_mass_and_bias_of_frames(unit, a, j, est.link_mass[i], 0.0, w.omega, w.P, Mp, hp)
                    else:
                        link_mass_and_bias_of_frames(unit, a, j, 0.0, est.link_inertia[i], w.omega, w.P, Mp, hp)
                    _add_column(Y, p, coef, hp, Mp, zdd_r, stage == 2, phi[p], Mhat, q0, nl)
    _clear(Mp, hp, 0, nz)
    object_mass_and_bias(w.unit_obj_mass, Mp, hp)
    _add_column(Y, 2 * nq, 1.0, hp, Mp, zdd_r, True, phi[2 * nq], Mhat, 0, nz)
    _clear(Mp, hp, 0, nz)
    object_mass_and_bias(w.unit_obj_inertia, Mp, hp)
    _add_column(Y, 2 * nq + 1, 1.0, hp, Mp, zdd_r, True, phi[2 * nq + 1], Mhat, 0, nz)


@inner_kernel
def adaptive_force(est, phi, k_gain, zd, w):
    """F = Y phi + D zd - M^ J K s (nz,) into w.ct.rhs[:nz] (what :func:`torque_for_force` reads)."""
    nz = est.nz
    n = est.n_task
    for r in range(n):
        w.ks[r] = k_gain[r] * w.s[r]
    for i in range(nz):
        acc = 0.0
        for c in range(n):
            acc += w.J[i, c] * w.ks[c]
        w.a_fb[i] = acc
    F = w.ct.rhs
    for i in range(nz):
        acc = est.joint_damping[i] * zd[i] if i < est.nq else 0.0
        for p in range(phi.shape[0]):
            acc += w.Y[i, p] * phi[p]
        for j in range(nz):
            acc -= w.Mhat[i, j] * w.a_fb[j]
        F[i] = acc


@inner_kernel
def adapt(est, gain, y_scale, min_fraction, dt, phi, w):
    """phi <- max(phi - dt gamma (J^T Y)^T s / (1 + |J^T Y|^2 / Y_0^2), min_fraction): the normalised gradient step."""
    normalised_step(w.J, w.Y, w.s, w.Yx, gain, y_scale, min_fraction, dt, phi)


@inner_kernel
def normalised_step(J, Y, s, Yx, gain, y_scale, min_fraction, dt, phi):
    """phi (n_p,) <- max(phi - dt gamma Yx^T s / (1 + |Yx|^2 / Y_0^2), min_fraction), Yx = J^T Y (n, n_p) written:
    the update of the estimates for a task-space map J (rows, n) of the regressor Y (rows, n_p) and the sliding
    variable s (n,). The planar law's map is [A; P]^-1 [0; I]; the spatial law's the object-twist map T."""
    n_p = phi.shape[0]
    total = 0.0
    for r in range(J.shape[1]):
        for p in range(n_p):
            acc = 0.0
            for i in range(J.shape[0]):
                acc += J[i, r] * Y[i, p]
            Yx[r, p] = acc
            total += acc * acc
    step = dt * gain / (1.0 + total / (y_scale * y_scale))
    for p in range(n_p):
        grad = 0.0
        for r in range(J.shape[1]):
            grad += Yx[r, p] * s[r]
        phi[p] = max(phi[p] - step * grad, min_fraction)


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """The adaptive law at sample k with the current estimates, then the estimates' update from this sample."""
    ct = settings.ct
    est = ct.est
    w = state.work
    force_command(est, z, lam_sensor, ct.f_d, ct.force_kp, ct.force_ki, ct.dt, k, state.f_integral, state.f_meas,
                  state.f_c)
    reference(est, ct.traj, settings.lam_gain, t, z, zd, w)
    regressor(est, state.phi, z, zd, w.zd_r, w.zdd_r, w)
    adaptive_force(est, state.phi, settings.k_gain, zd, w)
    torque_for_force(est, z, w.ct.A, state.f_c, tau, state.lam, w.ct)
    if settings.train:
        adapt(est, settings.gain, settings.y_scale, settings.min_fraction, ct.dt, state.phi, w)
    if k + 1 < state.history.shape[0]:
        for p in range(state.phi.shape[0]):
            state.history[k + 1, p] = state.phi[p]


register_step(AdaptiveSettings, step)


def save_estimates(path: Path, dt: float, history: np.ndarray, names: list[str], theta_est: np.ndarray,
                   meta: dict) -> None:
    """Write estimates to an .npz: ``t`` (rows,) [s], ``phi`` (rows, n_p) [-], ``theta`` = theta_est phi (rows, n_p)
    [kg, kg m^2], ``theta_est`` (n_p,), ``names`` (n_p,) and ``meta`` (JSON)."""
    history = np.atleast_2d(np.asarray(history, dtype=float))
    with open(path, "wb") as fh:
        np.savez(fh, t=np.arange(history.shape[0]) * dt, phi=history, theta=history * theta_est,
                 theta_est=np.asarray(theta_est, dtype=float), names=np.array(names),
                 meta=np.array(json.dumps(meta, sort_keys=True)))


def load_estimates(path: Path, names: list[str]) -> np.ndarray:
    """phi (n_p,) from a file written by :func:`save_estimates`: its last row that the run reached."""
    path = Path(path)
    what = "controller.adaptive.initial"
    if not path.is_file():
        raise ScenarioError(f"{what}: file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            rows = np.atleast_2d(np.array(data["phi"], dtype=float))
            saved = [str(n) for n in data["names"]]
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ScenarioError(f"{what}: {path} is not a closedchain adaptive-estimates file ({exc})") from None
    if saved != list(names) or rows.shape[1] != len(names):
        raise ScenarioError(f"{what}: {path} holds estimates of {len(saved)} parameters ({', '.join(saved[:4])}, ...); "
                            f"this scenario adapts {len(names)} ({', '.join(names[:4])}, ...)")
    reached = np.flatnonzero(np.all(np.isfinite(rows), axis=1))
    if reached.size == 0:
        raise ScenarioError(f"{what}: {path}: no row of finite estimates")
    phi = rows[reached[-1]]
    if np.any(phi <= 0.0):
        raise ScenarioError(f"{what}: {path}: the estimates must be > 0 (got {phi.min():g})")
    return phi.copy()


@dataclass(frozen=True)
class AdaptiveComputedTorque(CompiledController):
    """Adaptive computed torque in object space (see the module docstring).

    Attributes:
        settings: :class:`AdaptiveSettings`; initial: (n_p,) the phi a run starts from; n_ctrl: control
            intervals of a run (rows of the history, less one); names: the parameters' names;
            theta_est: (n_p,) the estimated model's parameters [kg, kg m^2]; meta: saved beside the estimates.
    """

    step_kernel = staticmethod(step)
    name = "computed_torque_adaptive"
    learned_file = ESTIMATES_FINAL
    learned_what = "parameter estimates"
    initial: np.ndarray = None
    n_ctrl: int = 0
    names: tuple[str, ...] = ()
    theta_est: np.ndarray = None
    meta: dict = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.settings.ct.est.nq

    @property
    def dt(self) -> float:
        """The control interval [s]: the estimates' time step."""
        return float(self.settings.ct.dt)

    def init(self) -> AdaptiveState:
        est = self.settings.ct.est
        phi = np.array(self.initial, dtype=float)
        history = np.full((self.n_ctrl + 1, phi.size), np.nan)
        history[0] = phi
        n = est.n_int
        return AdaptiveState(phi, history, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(est.nc), adaptive_work(est))

    @staticmethod
    def learned(state: AdaptiveState) -> np.ndarray:
        """What a run learned: the estimates phi (n_p,) it ended with."""
        return state.estimates

    def starting_from(self, phi: np.ndarray) -> AdaptiveComputedTorque:
        """The same controller, starting from other estimates (the next trial)."""
        return replace(self, initial=np.array(phi, dtype=float))

    def save_learned(self, folder: Path, state: AdaptiveState, scenario):
        """Write the start estimates and their history into a run folder; returns the scenario that starts from
        the first."""
        dt = self.dt
        save_estimates(folder / ESTIMATES_INITIAL, dt, self.initial[None, :], list(self.names), self.theta_est,
                       self.meta)
        save_estimates(folder / ESTIMATES_FINAL, dt, state.history, list(self.names), self.theta_est, self.meta)
        ctrl = scenario.controller
        adaptive = ctrl.adaptive.model_copy(update={"initial": ESTIMATES_INITIAL})
        return scenario.model_copy(update={"controller": ctrl.model_copy(update={"adaptive": adaptive})})


def build(system: System) -> AdaptiveComputedTorque:
    ctrl = system.scenario.controller
    cfg = ctrl.adaptive
    if ctrl.hold != "sample":
        raise ScenarioError(f"controller.hold: {ctrl.hold!r} is not available with computed_torque_adaptive, whose law "
                            "is taken at the sample; use 'sample'")
    est = system.est_model
    names = parameter_names(est)
    initial = load_estimates(Path(cfg.initial), names) if cfg.initial else np.ones(len(names))
    lam_gain, k_gain = gain_pair(system.kp, system.kd)
    settings = AdaptiveSettings(ct_settings(system), lam_gain, k_gain, float(cfg.gain), float(cfg.y_scale),
                                float(cfg.min_fraction), bool(cfg.train),
                                bool(ctrl.force_kp > 0 or ctrl.force_ki > 0))
    meta = {"scenario": system.scenario.name, "n_parameters": len(names)}
    return AdaptiveComputedTorque(settings, initial, int(system.settings.n_ctrl), tuple(names),
                                  inertial_parameters(est), meta)
