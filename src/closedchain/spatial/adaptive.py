"""Adaptive computed torque (Slotine and Li) on the spatial closed chain: the inertial parameters estimated on line.

The planar :mod:`closedchain.control.adaptive` in space (docs/spatial.md, "Adaptive computed torque in space").
The chain's mass matrix and bias are linear in theta = [link_mass (nq), link_inertia (nq), obj_mass, obj_inertia]
with the centres of mass fixed, where link_inertia[i] scales link i's whole 3 x 3 inertia about its centre of mass
and obj_inertia the object's. The controller adapts the scales phi_p = theta_p / theta_p,est (1 at the start: its
model) and applies, at each sample, in the object's twist xi = [v; omega] (the chain's velocity order, world axes):

    e = [p_d - p; log(R_d R^T)],  xi_r = xi_d + Lambda e,  xid_r = xid_d + Lambda (xi_d - xi),  s = xi - xi_r
    nu_r = T xi_r,   nud_r = [qdd_r; xid_r],   J_a qdd_r,a = [wd_r; vd_r + wd_r x r_a + w_r x (w x r_a)] - Jdot(qd) qd_r,a
    Y_p = M_p nud_r + C_p(nu) nu_r + g_p                                   (nv,), one column per parameter
    F = Y phi + D qd - M^ T K s,   M^ = sum_p phi_p M_p
    lam = Gmap^+ [F_omega; F_v] + C y_d,   tau = F_q + J^T lam                (the plain law's wrench split)
    phi <- max(phi - dt gamma (T^T Y)^T s / (1 + |T^T Y|^2 / Y_0^2), min_fraction)

T (nv, 6) maps an object twist to the chain's velocities along the welds (each arm's joint rates carry its grasp
frame with the object frame O_a it is welded to: J_a qd_a = [omega; v + omega x r_a]; the object rows are the
identity), so the reduced dynamics are Mx = T^T M T and the reduced regressor T^T Y (the weld wrenches drop out
of T^T (M nud + h) = T^T S tau). nud_r is the rate of T(x) xi_r along the motion, so with phi fixed at a perfect
model the law gives Mx (sd + K s) + Cx s = 0, Cx = T^T (M Tdot + C T).

Redundant arms (more than 6 joints; docs/spatial.md, "Adaptive computed torque for redundant arms"): T's arm
rows come from the plain law's generalised inverse J^+ = J^T (J J^T)^-1, and the chain's velocities along the
welds also hold each arm's self-motion, which the plain law's posture task drives. The reference gets it as
reference joint rates z = Lambda_n (q_rest - q) projected by P = 1 - J^+ J, so the law runs on the tangent map
B = [T, P] (nv, 6 + nq; P's object rows 0) and the extended reference [xi_r; z]:

    nu_r,a = J^+ b_r + P z = z + J^T mu,   qdd_r,a = J^+ (bd_r - Jdot(qd) qd_r) + P (zd + Jdot^T mu),   zd = -Lambda_n qd
    s = [xi - xi_r; P (qd - z)],   nu - nu_r = B s on the welds,   F = Y phi + D qd - M^ B K s,   phi step with B

(b_r, bd_r: the grasp twists of xi_r and their rate, as above); (Lambda_n, K_n) are gain_pair(kp_null,
kd_null), so with s = 0 the self-motion follows the plain law's posture gains. nu_r and nud_r are geometric (the
plain projector, not an inertia-weighted one), so Y stays linear in phi. With square arms only, B = T.

M_p, h_p are a "unit model"'s: the controller's arms with every mass, inertia and joint friction 0 but parameter
p, through the chain's own kernels (:func:`closedchain.spatial.dynamics.mass_matrix` and
:func:`~closedchain.spatial.dynamics.bias`); the object's are blockdiag(m 1, I_W) and [-m g; omega x I_W omega].
C_p(nu) w of an arm is the polarisation [h_p(qd + w) - h_p(qd - w)] / 4 (exact: the joint rates are true
coordinate rates, so C is the Christoffel form, symmetric and bilinear), and g_p = h_p(0). The object's
angular velocity is not a coordinate rate: for it C(omega) w = omega x I_W w, the form for which Mdot - 2 C is
skew (Mdot = [omega]x I_W - I_W [omega]x); the polarised form, which is symmetric, is not. Jdot(qd) w of a grasp
frame: the polarised Jdot qd (:func:`~closedchain.spatial.dynamics.grasp_bias_acceleration` at qd +- w) plus
[1/2 (J_ang qd) x (J_ang w); 0], its antisymmetric part (the angular rows of the geometric Jacobian are not a
gradient; the linear rows, of the grasp point's position, are).

Lambda and K are the roots of s^2 + kd s + kp of each task coordinate (the law's gains; :func:`gain_pair`). The
step is normalised (the denominator) as the planar one is (docs/controllers.md). References: Slotine and Li,
Int. J. Robotics Research 6(3), 1987; IEEE Trans. Automatic Control 33(11), 1988; the reduced coordinates along
the constraints after McClamroch and Wang, IEEE Trans. Automatic Control 33(5), 1988.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..control.adaptive import AdaptiveComputedTorque, gain_pair, load_estimates, normalised_step
from ..loop import register_step
from ..scenario.load import ScenarioError
from .arm import SpatialArms
from .chain import SpatialChain, quaternion_matrix
from .control import (
    SQUARE_ARM_JOINTS,
    SpatialCTSettings,
    SpatialCTWork,
    grasp_map_of,
    internal_basis_of,
    joint_accelerations,
    nearest_accelerations,
    object_arm,
    object_command,
    spatial_ct_workspace,
    weld_wrenches,
)
from .dynamics import (
    bias,
    forward_kinematics,
    grasp_bias_acceleration,
    grasp_jacobian,
    mass_matrix,
    world_inertia,
)
from .run import STAGES
from .scenario import SpatialSystem


def parameter_names(model: SpatialChain) -> list[str]:
    """Names of the adapted parameters, in order: ``link_mass[i]``, ``link_inertia[i]`` (i indexes q), ``obj_mass``,
    ``obj_inertia`` (the planar names, :func:`closedchain.control.adaptive.parameter_names`)."""
    nq = model.nq
    return [f"link_mass[{i}]" for i in range(nq)] + [f"link_inertia[{i}]" for i in range(nq)] + ["obj_mass",
                                                                                                "obj_inertia"]


def inertial_parameters(model: SpatialChain) -> np.ndarray:
    """theta (2 nq + 2,): link masses [kg], the traces of the link inertias about their centres of mass [kg m^2],
    the object's mass [kg] and the trace of its inertia [kg m^2] (the scale phi_p multiplies the whole tensor)."""
    arms = model.arms
    return np.concatenate([arms.link_mass, np.trace(arms.link_inertia, axis1=1, axis2=2),
                           [model.obj_mass, np.trace(model.obj_inertia)]])


def unit_arms(arms: SpatialArms) -> SpatialArms:
    """The arms with every mass, inertia and joint friction 0 (geometry and gravity kept): the unit models' arms,
    whose link_mass (nq,) and link_inertia (nq, 3, 3) the step fills in one link at a time."""
    return arms._replace(link_mass=np.zeros(arms.nq), link_inertia=np.zeros((arms.nq, 3, 3)),
                         joint_damping=np.zeros(arms.nq))


def self_motion_size(model: SpatialChain) -> int:
    """n_s: the self-motion coordinates of the law, nq where an arm has more than 6 joints, else 0 (square arms
    only: the law is the twist map's alone)."""
    return int(model.nq) if np.any(model.arms.arm_nl != SQUARE_ARM_JOINTS) else 0


def redundant_joints(model: SpatialChain) -> np.ndarray:
    """(nq,) bool: the joints of the arms with more than 6 joints."""
    arms = model.arms
    return np.repeat(arms.arm_nl != SQUARE_ARM_JOINTS, arms.arm_nl)


class SpatialAdaptiveSettings(NamedTuple):
    """Settings of adaptive computed torque on the spatial chain.

    Attributes:
        ct: the spatial law's settings (the estimated model, the desired motion, kp, kd (6,), the posture task
            kp_null, kd_null, q_rest (nq,), y_d).
        lam_gain: (6 + n_s,) Lambda [1/s]; k_gain: (6 + n_s,) K [1/s] (:func:`closedchain.control.adaptive.gain_pair`
            of kp, kd, then of kp_null, kd_null on the joints of redundant arms and 0 on the others;
            n_s = :func:`self_motion_size`).
        dt: control interval [s]; gain: adaptation gain gamma [1/J]; y_scale: Y_0 of the step's normalisation
            [N, N m]; min_fraction: the smallest phi_p allowed [-]; train: adapt (false: phi stays as it starts).
        force_sensor: whether the loop reads the force sensor (it does not: the law is model-based).
    """

    ct: SpatialCTSettings
    lam_gain: np.ndarray
    k_gain: np.ndarray
    dt: float
    gain: float
    y_scale: float
    min_fraction: float
    train: bool
    force_sensor: bool = False


class SpatialAdaptiveWork(NamedTuple):
    """The law's work arrays and unit arms, allocated with the state (the compiled step allocates nothing).

    n_s = :func:`self_motion_size`: 0 for square arms, where every (6 + n_s) below is 6.

    Attributes:
        ct: the spatial law's :class:`closedchain.spatial.control.SpatialCTWork` (frames, J, Jdot qd, the arm
            solves, the grasp map, the internal basis; after a step the terms at the last state).
        unit: the unit models' arms (:func:`unit_arms`).
        u: (6,) the plain law's command (scratch); xi_r, xid_r: (6 + n_s,) the reference twist [m/s; rad/s] and
            the posture's reference joint rates z [rad/s], and their rates; s: (6 + n_s,) [xi - xi_r; P (qd - z)];
            ks: (6 + n_s,) K s.
        B: (nv, 6 + n_s) the tangent map [T, P]: the twist map T and the arms' self-motion projector P (zero
            object rows); nu_r, nud_r: (nv,) the reference velocities B xi_r and their rates; a_fb: (nv,) B K s.
        col: (nq,) a solve's joint rates; vel: (nq,) the joint rates a bias is taken at; zero_q: (nq,) zeros, the
            posture gains of the twist map's solves; unit_q: (nq,) a unit joint rate per arm; jt_mu: (nq,)
            Jdot^T mu of the reference's solve [rad/s^2].
        jd_plus, jd_minus: (nc,) Jdot qd at qd +- v; jd_r: (nc,) Jdot(qd) qd_r [rad/s^2, m/s^2].
        Mp: (nq, nq), hp: (nq,) one unit model's arm mass matrix and bias; I_W: (3, 3) the model object's inertia in
            world axes [kg m^2].
        Y: (nv, n_p) the regressor [N, N m per unit phi]; Mhat: (nv, nv) sum_p phi_p M_p; Yx: (6 + n_s, n_p) B^T Y;
        F: (nv,) the generalised force the law asks for [N m, N].
    """

    ct: SpatialCTWork
    unit: SpatialArms
    u: np.ndarray
    xi_r: np.ndarray
    xid_r: np.ndarray
    s: np.ndarray
    ks: np.ndarray
    B: np.ndarray
    nu_r: np.ndarray
    nud_r: np.ndarray
    a_fb: np.ndarray
    col: np.ndarray
    vel: np.ndarray
    zero_q: np.ndarray
    unit_q: np.ndarray
    jt_mu: np.ndarray
    jd_plus: np.ndarray
    jd_minus: np.ndarray
    jd_r: np.ndarray
    Mp: np.ndarray
    hp: np.ndarray
    I_W: np.ndarray
    Y: np.ndarray
    Mhat: np.ndarray
    Yx: np.ndarray
    F: np.ndarray


def adaptive_work(est: SpatialChain) -> SpatialAdaptiveWork:
    """Work arrays and unit arms of the law on the estimated model ``est``."""
    nq, nv, nc = est.nq, est.nv, est.nc
    n_p = 2 * nq + 2
    n_b = 6 + self_motion_size(est)
    z = np.zeros
    return SpatialAdaptiveWork(spatial_ct_workspace(est), unit_arms(est.arms), z(6), z(n_b), z(n_b), z(n_b), z(n_b),
                               z((nv, n_b)), z(nv), z(nv), z(nv), z(nq), z(nq), z(nq), z(nq), z(nq), z(nc), z(nc),
                               z(nc), z((nq, nq)), z(nq), z((3, 3)), z((nv, n_p)), z((nv, nv)), z((n_b, n_p)), z(nv))


class SpatialAdaptiveState(NamedTuple):
    """The estimates and what the law keeps between samples.

    Attributes:
        phi: (n_p,) current scales phi_p = theta_p / theta_p,est [-];
        history: (K + 1, n_p) phi at every sample: row k is what sample k used, row K what the run ended with;
            NaN for samples a run did not reach.
        lam: (nc,) the weld wrenches the law asked of its model [N m; N]; work: :class:`SpatialAdaptiveWork`.
    """

    phi: np.ndarray
    history: np.ndarray
    lam: np.ndarray
    work: SpatialAdaptiveWork

    @property
    def estimates(self) -> np.ndarray:
        """The current phi (a copy)."""
        return self.phi.copy()


# --- stages (compiled) ----------------------------------------------------------------------------------------------


@kernel
def kinematics(est, x, w):
    """The model arms' frames, grasp Jacobian (w.ct.J) and the object's rotation (w.ct.R_WO) at x."""
    nq = est.nq
    quaternion_matrix(x, nq + 3, w.ct.R_WO)
    forward_kinematics(est.arms, x[:nq], w.ct.frames)
    grasp_jacobian(est.arms, w.ct.frames, w.ct.J)


@inner_kernel
def _grasp_twists(est, R, xi, b):
    """b (nc,) <- per arm [omega; v + omega x r_a], the twist of the object frame O_a when the object moves with
    xi = [v; omega] (r_a = R p_O,Oa)."""
    for a in range(est.n_arms):
        o = 6 * a
        r0, r1, r2 = object_arm(est, R, a)
        w0, w1, w2 = xi[3], xi[4], xi[5]
        b[o], b[o + 1], b[o + 2] = w0, w1, w2
        b[o + 3] = xi[0] + w1 * r2 - w2 * r1
        b[o + 4] = xi[1] + w2 * r0 - w0 * r2
        b[o + 5] = xi[2] + w0 * r1 - w1 * r0


@inner_kernel
def _jacobian_rate_times(est, qd, v, w, out):
    """out (nc,) <- Jdot(qd) v: the rate of the grasp Jacobian along the joint rates qd (nq,) applied to v (nq,)
    [rad/s^2, m/s^2]; needs :func:`kinematics`.

    The polarised Jdot qd, [Jdot qd at qd + v - Jdot qd at qd - v] / 4 (the part symmetric in qd and v), plus the
    angular rows' antisymmetric part 1/2 (J_ang qd) x (J_ang v): the linear rows are the Hessian of the grasp
    point's position, but the angular rows of a geometric Jacobian are not a gradient.
    """
    nq = est.nq
    ct = w.ct
    for i in range(nq):
        w.vel[i] = qd[i] + v[i]
    grasp_bias_acceleration(est.arms, ct.frames, w.vel, ct.dyn, w.jd_plus)
    for i in range(nq):
        w.vel[i] = qd[i] - v[i]
    grasp_bias_acceleration(est.arms, ct.frames, w.vel, ct.dyn, w.jd_minus)
    J = ct.J
    for a in range(est.n_arms):
        o = 6 * a
        for r in range(6):
            out[o + r] = 0.25 * (w.jd_plus[o + r] - w.jd_minus[o + r])
        u0 = u1 = u2 = 0.0  # J_ang qd, J_ang v
        v0 = v1 = v2 = 0.0
        for j in range(nq):
            u0 += J[o, j] * qd[j]
            u1 += J[o + 1, j] * qd[j]
            u2 += J[o + 2, j] * qd[j]
            v0 += J[o, j] * v[j]
            v1 += J[o + 1, j] * v[j]
            v2 += J[o + 2, j] * v[j]
        out[o] += 0.5 * (u1 * v2 - u2 * v1)
        out[o + 1] += 0.5 * (u2 * v0 - u0 * v2)
        out[o + 2] += 0.5 * (u0 * v1 - u1 * v0)


@inner_kernel
def _unit_rates(est, l, v):
    """v (nq,) <- 1 on each arm's joint l (counted from the arm's first joint, for arms with more than l), 0
    elsewhere: one column of every arm's joint space at once (the arms' blocks are independent)."""
    for j in range(est.nq):
        v[j] = 0.0
    for a in range(est.n_arms):
        if l < est.arms.arm_nl[a]:
            v[est.arms.arm_q0[a] + l] = 1.0


@inner_kernel
def _projector(est, w):
    """P = 1 - J^+ J of each arm into w.B[:nq, 6:] (redundant arms; square arms' blocks and the object rows stay 0):
    column j is the solve nearest e_j with a zero right-hand side, joint l of every arm in one solve. Returns the
    smallest pivot of the arms' solves."""
    ct = w.ct
    arms = est.arms
    piv = np.inf
    for i in range(est.nc):
        ct.b[i] = 0.0
    for l in range(_most_joints(est)):
        _unit_rates(est, l, ct.qdd0)
        piv = min(piv, nearest_accelerations(est, ct, w.col))
        for a in range(est.n_arms):
            q0 = arms.arm_q0[a]
            n = arms.arm_nl[a]
            if l < n:
                for i in range(q0, q0 + n):
                    w.B[i, 6 + q0 + l] = w.col[i]
    return piv


@inner_kernel
def _self_motion_terms(est, nu, xi_r, w):
    """The tail of s, P (qd - z) (w.s[6:]), and Jdot^T mu (w.jt_mu) of the reference joint rates nu_r,q = z + J^T mu
    (w.nu_r; redundant arms): entry j of Jdot^T mu is mu . Jdot e_j = y_j . (nu_r,q - z) with y_j = J^+ Jdot e_j,
    since J^+ = J^T (J J^T)^-1. Returns the smallest pivot of the arms' solves."""
    nq = est.nq
    ct = w.ct
    arms = est.arms
    qd = nu[:nq]
    for i in range(nq):
        acc = 0.0
        for j in range(nq):
            acc += w.B[i, 6 + j] * (qd[j] - xi_r[6 + j])  # P is symmetric
        w.s[6 + i] = acc
    piv = np.inf
    for l in range(_most_joints(est)):
        _unit_rates(est, l, w.unit_q)
        _jacobian_rate_times(est, qd, w.unit_q, w, ct.b)
        for j in range(nq):
            ct.qdd0[j] = 0.0
        piv = min(piv, nearest_accelerations(est, ct, w.col))
        for a in range(est.n_arms):
            q0 = arms.arm_q0[a]
            n = arms.arm_nl[a]
            if l < n:
                acc = 0.0
                for i in range(q0, q0 + n):
                    acc += w.col[i] * (w.nu_r[i] - xi_r[6 + i])
                w.jt_mu[q0 + l] = acc
    return piv


@inner_kernel
def _most_joints(est):
    """The most joints of any arm."""
    n = 0
    for a in range(est.n_arms):
        n = max(n, est.arms.arm_nl[a])
    return n


@kernel
def reference_rates(est, x, nu, xi_r, xid_r, w):
    """B (w.B), nu_r = B xi_r (w.nu_r) and nud_r (w.nud_r), the rate of B(x) xi_r along nu plus B xid_r, for the
    reference xi_r and its rate xid_r (6 + n_s,): the object's reference twist and, for redundant arms, the
    posture's reference joint rates z; the tail of s (w.s[6:], redundant arms); needs :func:`kinematics` at x.

    Per arm the reference joint rates are J^+ b_r + (1 - J^+ J) z (b_r: the grasp twists of xi_r) and their rate
    J^+ (bd_r - Jdot(qd) qd_r) + (1 - J^+ J) (zd + Jdot^T mu) (docs/spatial.md, "Adaptive computed torque for
    redundant arms"), with the plain law's nearest solve (:func:`closedchain.spatial.control.nearest_accelerations`).

    Returns the smallest pivot of the arms' solves (<= 0: an arm at a kinematic singularity, NaN rates).
    """
    nq = est.nq
    nv = est.nv
    ct = w.ct
    R = ct.R_WO
    B = w.B
    qd = nu[:nq]
    redundant = B.shape[1] > 6
    piv = np.inf
    e = w.u  # scratch: a unit twist
    for c in range(6):
        for i in range(6):
            e[i] = 1.0 if i == c else 0.0
        _grasp_twists(est, R, e, ct.b)
        piv = min(piv, joint_accelerations(est, x[:nq], qd, w.zero_q, w.zero_q, w.zero_q, ct, w.col))
        for i in range(nq):
            B[i, c] = w.col[i]
        for i in range(6):
            B[nq + i, c] = e[i]
    if redundant:
        piv = min(piv, _projector(est, w))
    for i in range(nv):
        acc = 0.0
        for c in range(B.shape[1]):
            acc += B[i, c] * xi_r[c]
        w.nu_r[i] = acc
    if redundant:
        piv = min(piv, _self_motion_terms(est, nu, xi_r, w))
    _jacobian_rate_times(est, qd, w.nu_r, w, w.jd_r)
    omega = nu[nq + 3 : nq + 6]
    for a in range(est.n_arms):
        o = 6 * a
        # the rate of O_a's twist at xi_r: [wd_r; vd_r + wd_r x r_a + w_r x (omega x r_a)], less Jdot(qd) qd_r
        r0, r1, r2 = object_arm(est, R, a)
        c0, c1, c2 = omega[1] * r2 - omega[2] * r1, omega[2] * r0 - omega[0] * r2, omega[0] * r1 - omega[1] * r0
        wr0, wr1, wr2 = xi_r[3], xi_r[4], xi_r[5]
        al0, al1, al2 = xid_r[3], xid_r[4], xid_r[5]
        ct.b[o] = al0 - w.jd_r[o]
        ct.b[o + 1] = al1 - w.jd_r[o + 1]
        ct.b[o + 2] = al2 - w.jd_r[o + 2]
        ct.b[o + 3] = xid_r[0] + al1 * r2 - al2 * r1 + wr1 * c2 - wr2 * c1 - w.jd_r[o + 3]
        ct.b[o + 4] = xid_r[1] + al2 * r0 - al0 * r2 + wr2 * c0 - wr0 * c2 - w.jd_r[o + 4]
        ct.b[o + 5] = xid_r[2] + al0 * r1 - al1 * r0 + wr0 * c1 - wr1 * c0 - w.jd_r[o + 5]
    if redundant:
        for j in range(nq):
            ct.qdd0[j] = xid_r[6 + j] + w.jt_mu[j]
        piv = min(piv, nearest_accelerations(est, ct, w.col))
    else:
        piv = min(piv, joint_accelerations(est, x[:nq], qd, w.zero_q, w.zero_q, w.zero_q, ct, w.col))
    for i in range(nq):
        w.nud_r[i] = w.col[i]
    for i in range(6):
        w.nud_r[nq + i] = xid_r[i]
    return piv


@inner_kernel
def _reference(settings, t, x, nu, w):
    """The pose error, xi_r, xid_r and s[:6] at time t [s] (into w), from the law's desired motion; for redundant
    arms the posture's reference joint rates z = Lambda_n (q_rest - q) and zd = -Lambda_n qd (w.xi_r[6:],
    w.xid_r[6:])."""
    ct = settings.ct
    nq = ct.model.nq
    object_command(ct.traj, ct.kp, ct.kd, t, x[nq : nq + 3], w.ct.R_WO, nu[nq : nq + 3], nu[nq + 3 : nq + 6],
                   w.ct, w.u)
    d = w.ct.desired  # rows p_d, v_d, omega_d, a_d, alpha_d
    e = w.ct.error
    lam = settings.lam_gain
    for i in range(3):
        w.xi_r[i] = d[1, i] + lam[i] * e[i]
        w.xi_r[3 + i] = d[2, i] + lam[3 + i] * e[3 + i]
        w.xid_r[i] = d[3, i] + lam[i] * (d[1, i] - nu[nq + i])
        w.xid_r[3 + i] = d[4, i] + lam[3 + i] * (d[2, i] - nu[nq + 3 + i])
    for i in range(6):
        w.s[i] = nu[nq + i] - w.xi_r[i]
    for j in range(w.xi_r.shape[0] - 6):
        w.xi_r[6 + j] = lam[6 + j] * (ct.q_rest[j] - x[j])
        w.xid_r[6 + j] = -lam[6 + j] * nu[j]


@inner_kernel
def _add_arm_column(Y, p, coef, hp, Mp, nud_r, with_mass, phi_p, Mhat):
    """Y[:nq, p] += coef hp (+ Mp nud_r[:nq], and Mhat[:nq, :nq] += phi_p Mp, when ``with_mass``)."""
    nq = hp.shape[0]
    for i in range(nq):
        acc = coef * hp[i]
        if with_mass:
            for j in range(nq):
                acc += Mp[i, j] * nud_r[j]
                Mhat[i, j] += phi_p * Mp[i, j]
        Y[i, p] += acc


@kernel
def regressor(est, phi, x, nu, nu_r, nud_r, w):
    """Y (nv, n_p) with Y_p = M_p nud_r + C_p(nu) nu_r + g_p, and M^ = sum_p phi_p M_p, into w.Y and w.Mhat;
    needs :func:`kinematics` at x.

    Per link parameter four passes of its unit model: M_p, and h_p at qd + qd_r (weight 1/4), qd - qd_r (weight
    -1/4) and 0 (weight 1): the polarised Christoffel term and gravity. The object's mass: [m (vd_r - g); 0]; its
    inertia: [0; I_W wd_r + omega x I_W w_r].
    """
    nq = est.nq
    nv = est.nv
    Y = w.Y
    Mhat = w.Mhat
    Mp = w.Mp
    hp = w.hp
    vel = w.vel
    unit = w.unit
    frames = w.ct.frames
    dyn = w.ct.dyn
    qd = nu[:nq]
    for i in range(nv):
        for p in range(Y.shape[1]):
            Y[i, p] = 0.0
        for j in range(nv):
            Mhat[i, j] = 0.0
    for i in range(nq):
        for kind in range(2):
            if kind == 0:
                unit.link_mass[i] = est.arms.link_mass[i]
            else:
                for r in range(3):
                    for c in range(3):
                        unit.link_inertia[i, r, c] = est.arms.link_inertia[i, r, c]
            p = i + kind * nq
            mass_matrix(unit, frames, dyn, Mp)
            for stage in range(3):
                for j in range(nq):
                    vel[j] = qd[j] + nu_r[j] if stage == 0 else (qd[j] - nu_r[j] if stage == 1 else 0.0)
                bias(unit, frames, vel, dyn, hp)
                coef = 0.25 if stage == 0 else (-0.25 if stage == 1 else 1.0)
                _add_arm_column(Y, p, coef, hp, Mp, nud_r, stage == 2, phi[p], Mhat)
            unit.link_mass[i] = 0.0
            for r in range(3):
                for c in range(3):
                    unit.link_inertia[i, r, c] = 0.0
    # the object: blockdiag(m 1, I_W), h = [-m g; omega x I_W omega], C(omega) w = omega x I_W w
    I_W = w.I_W
    world_inertia(w.ct.R_WO, est.obj_inertia, I_W)
    pm = 2 * nq
    pi = 2 * nq + 1
    g = est.arms.gravity
    o = nq + 3
    for r in range(3):
        Y[nq + r, pm] = est.obj_mass * (nud_r[nq + r] - g[r])
        Mhat[nq + r, nq + r] = phi[pm] * est.obj_mass
    Iw0 = I_W[0, 0] * nu_r[o] + I_W[0, 1] * nu_r[o + 1] + I_W[0, 2] * nu_r[o + 2]
    Iw1 = I_W[1, 0] * nu_r[o] + I_W[1, 1] * nu_r[o + 1] + I_W[1, 2] * nu_r[o + 2]
    Iw2 = I_W[2, 0] * nu_r[o] + I_W[2, 1] * nu_r[o + 1] + I_W[2, 2] * nu_r[o + 2]
    w0, w1, w2 = nu[o], nu[o + 1], nu[o + 2]
    Y[o, pi] = w1 * Iw2 - w2 * Iw1
    Y[o + 1, pi] = w2 * Iw0 - w0 * Iw2
    Y[o + 2, pi] = w0 * Iw1 - w1 * Iw0
    for r in range(3):
        Y[o + r, pi] += I_W[r, 0] * nud_r[o] + I_W[r, 1] * nud_r[o + 1] + I_W[r, 2] * nud_r[o + 2]
        for c in range(3):
            Mhat[o + r, o + c] = phi[pi] * I_W[r, c]


@inner_kernel
def adaptive_torque(est, phi, k_gain, y_d, nu, w, tau, lam):
    """F = Y phi + D qd - M^ B K s (w.F), then lam = Gmap^+ [F_omega; F_v] + C y_d and tau = F_q + J^T lam;
    returns the Cholesky pivot of Gmap Gmap^T."""
    nq = est.nq
    nv = est.nv
    ct = w.ct
    for r in range(w.s.shape[0]):
        w.ks[r] = k_gain[r] * w.s[r]
    for i in range(nv):
        acc = 0.0
        for c in range(w.B.shape[1]):
            acc += w.B[i, c] * w.ks[c]
        w.a_fb[i] = acc
    for i in range(nv):
        acc = est.arms.joint_damping[i] * nu[i] if i < nq else 0.0
        for p in range(phi.shape[0]):
            acc += w.Y[i, p] * phi[p]
        for j in range(nv):
            acc -= w.Mhat[i, j] * w.a_fb[j]
        w.F[i] = acc
    for i in range(3):  # the net wrench on the object, [moment about its centre of mass; force]
        ct.w_o[i] = w.F[nq + 3 + i]
        ct.w_o[3 + i] = w.F[nq + i]
    grasp_map_of(est, ct.R_WO, ct.Gm)
    internal_basis_of(est, ct.R_WO, ct.C)
    piv = weld_wrenches(est, y_d, ct, lam)
    for j in range(nq):  # the arms hold the object with lam and feel -lam
        acc = w.F[j]
        for r in range(est.nc):
            acc += ct.J[r, j] * lam[r]
        tau[j] = acc
    return piv


@inner_kernel
def adapt(est, gain, y_scale, min_fraction, dt, phi, w):
    """phi <- max(phi - dt gamma (T^T Y)^T s / (1 + |T^T Y|^2 / Y_0^2), min_fraction): the planar law's normalised
    step (:func:`closedchain.control.adaptive.normalised_step`) through the twist map T."""
    normalised_step(w.B, w.Y, w.s, w.Yx, gain, y_scale, min_fraction, dt, phi)


@inner_kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """The adaptive law at sample k with the current estimates, then the estimates' update from this sample."""
    ct = settings.ct
    est = ct.model
    w = state.work
    kinematics(est, x, w)
    _reference(settings, t, x, nu, w)
    reference_rates(est, x, nu, w.xi_r, w.xid_r, w)
    regressor(est, state.phi, x, nu, w.nu_r, w.nud_r, w)
    adaptive_torque(est, state.phi, settings.k_gain, ct.y_d, nu, w, tau, state.lam)
    if settings.train:
        adapt(est, settings.gain, settings.y_scale, settings.min_fraction, settings.dt, state.phi, w)
    if k + 1 < state.history.shape[0]:
        for p in range(state.phi.shape[0]):
            state.history[k + 1, p] = state.phi[p]


register_step(SpatialAdaptiveSettings, step, STAGES)


# --- the controller ---------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SpatialAdaptiveComputedTorque(AdaptiveComputedTorque):
    """Adaptive computed torque on the spatial chain (see the module docstring): the planar controller's estimates
    (saved in run folders, carried over trials) with the spatial step.

    Attributes:
        settings: :class:`SpatialAdaptiveSettings`; the rest as :class:`closedchain.control.adaptive.AdaptiveComputedTorque`.
    """

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque_adaptive"

    @property
    def nq(self) -> int:
        return self.settings.ct.model.nq

    @property
    def dt(self) -> float:
        return float(self.settings.dt)

    def init(self) -> SpatialAdaptiveState:
        est = self.settings.ct.model
        phi = np.array(self.initial, dtype=float)
        history = np.full((self.n_ctrl + 1, phi.size), np.nan)
        history[0] = phi
        return SpatialAdaptiveState(phi, history, np.zeros(est.nc), adaptive_work(est))


def build(system: SpatialSystem) -> SpatialAdaptiveComputedTorque:
    """The scenario's adaptive controller (``controller.adaptive``); arms of more than 6 joints follow the plain
    law's posture task (``controller.kp_null``, ``kd_null``, the start pose) through their self-motion.

    Raises:
        ScenarioError: for the internal-wrench PI loop or the hold-aware form, or an estimates file that cannot be
            read or does not fit.
    """
    cfg = system.scenario.controller.adaptive
    law = system.controller
    est = law.model
    if law.force_sensor:
        raise ScenarioError("controller.force_kp, controller.force_ki: spatial_computed_torque_adaptive has no "
                            "internal-wrench PI loop (its weld wrenches come from the adapted model); set both to 0")
    hold = system.scenario.controller.hold
    if hold != "sample":  # its reference twist and estimate update are built on the sample's state
        raise ScenarioError(f"controller.hold: {hold!r} is not available with spatial_computed_torque_adaptive, whose "
                            "law is taken at the sample; use 'sample'")
    names = parameter_names(est)
    initial = load_estimates(Path(cfg.initial), names) if cfg.initial else np.ones(len(names))
    lam_gain, k_gain = gain_pair(law.kp, law.kd)
    if self_motion_size(est):
        on = redundant_joints(est)
        lam_null, k_null = gain_pair(law.kp_null, law.kd_null)
        lam_gain = np.r_[lam_gain, np.where(on, lam_null, 0.0)]
        k_gain = np.r_[k_gain, np.where(on, k_null, 0.0)]
    settings = SpatialAdaptiveSettings(law, np.ascontiguousarray(lam_gain), np.ascontiguousarray(k_gain),
                                       float(system.settings.dt_ctrl), float(cfg.gain), float(cfg.y_scale),
                                       float(cfg.min_fraction), bool(cfg.train))
    meta = {"scenario": system.scenario.name, "n_parameters": len(names)}
    return SpatialAdaptiveComputedTorque(settings, initial, int(system.settings.n_ctrl), tuple(names),
                                         inertial_parameters(est), meta)


# --- Python entry points (tests, scripts) ---------------------------------------------------------------------------


def regressor_at(est: SpatialChain, phi, x, nu, nu_r, nud_r) -> tuple[np.ndarray, np.ndarray]:
    """(Y (nv, n_p), M^ (nv, nv)) of :func:`regressor` at (x, nu) for the reference nu_r, nud_r (allocates)."""
    w = adaptive_work(est)
    f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    kinematics(est, f(x), w)
    regressor(est, f(phi), f(x), f(nu), f(nu_r), f(nud_r), w)
    return w.Y.copy(), w.Mhat.copy()


def reference_rates_at(est: SpatialChain, x, nu, xi_r, xid_r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B (nv, 6 + n_s), nu_r (nv,), nud_r (nv,)) of :func:`reference_rates` for xi_r, xid_r (6 + n_s,)
    (allocates; n_s = :func:`self_motion_size`)."""
    w = adaptive_work(est)
    f = lambda v: np.ascontiguousarray(v, dtype=float)  # noqa: E731
    kinematics(est, f(x), w)
    reference_rates(est, f(x), f(nu), f(xi_r), f(xid_r), w)
    return w.B.copy(), w.nu_r.copy(), w.nud_r.copy()
