"""The paper's task-space ("object-space") formulation of two 3-R palms rolling on a disc (docs/model.md §4.2).

This is formulation 2, an independent second computation of the dynamics that
:mod:`closedchain.dynamics` solves in full coordinates (formulation 1, KKT). It is written in plain numpy
and shares no code with :mod:`closedchain.kinematics`, :mod:`closedchain.contact` or
:mod:`closedchain.dynamics`: only the flat :class:`~closedchain.model.Model` record is common. It is a
checking path, not the hot path.

Task coordinates p = [x, y, psi, phi_1, phi_2] (object pose, absolute palm angles). End-effector
coordinates of arm i: e_i = [W_ix, W_iy, phi_i] (wrist position, palm angle).

    arm side         e_i' = J_i q_i',           e_i'' = J_i q_i'' + Jdot_i q_i'
    task side        e_i' = Gamma_i p',         e_i'' = Gamma_i p'' + gamma_i           (paper eq. 3)
    arm dynamics     A_i q_i'' + b_i = tau_i - J_i^T F_i                                 (paper eq. 1)
    end effector     H_i e_i'' + h_i + F_i = J_i^-T tau_i,
                     H_i = J_i^-T A_i J_i^-1,  h_i = J_i^-T b_i - H_i Jdot_i q_i'        (paper eq. 5)
    task space       U p'' + b = D tau,
                     U = E^T M_o E + sum_i Gamma_i^T H_i Gamma_i,
                     b = E^T (-m_o g, 0) + sum_i Gamma_i^T (H_i gamma_i + h_i),
                     D = [Gamma_1^T J_1^-T, Gamma_2^T J_2^-T]                            (paper eqs. 6, 7)
    contact forces   F_i = J_i^-T tau_i - H_i (Gamma_i p'' + gamma_i) - h_i              (paper eq. 8)

F_i is the wrench arm i applies to the object, referred to the wrist W_i and conjugate to e_i; for a point
contact it equals [lam_i; d_i v(phi_i) . lam_i], with lam_i the contact force on the object. The arm
mass matrix A_i and bias b_i come from a planar recursive Newton-Euler routine (:func:`rnea`).

Conventions as in docs/model.md §1: u(t) = (cos t, sin t), v(t) = (-sin t, cos t), planar cross product
a x b = a_x b_y - a_y b_x, contact arc length d_i = c_i + R sigma_i (phi_i - psi). Angles are absolute
here: phi_i = arm_base_angle_i + q_i1 + q_i2 + q_i3 (the task matrix ``model.task_P`` drops the constant
base angle; velocities and accelerations are the same).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .model import ROLLING, Model

_ACOS_SLACK = 1e-12
"""How far |cos q_2| may exceed 1 from rounding before the wrist counts as out of reach [-]."""


class TaskSpaceDynamics(NamedTuple):
    """Result of :func:`task_space_dynamics` (paper eqs. 6-8)."""

    pdd: np.ndarray
    """(5,) task accelerations [x'', y'', psi'', phi_1'', phi_2''] [m/s^2, rad/s^2]."""
    lam: np.ndarray
    """(4,) contact forces on the object [F_1[0:2], F_2[0:2]] in world axes [N]."""
    F: np.ndarray
    """(2, 3) end-effector wrenches the arms apply to the object, referred to W_i: (force [N], moment [N m])."""
    U: np.ndarray
    """(5, 5) task-space mass matrix [kg, kg m, kg m^2]."""
    b: np.ndarray
    """(5,) task-space bias: Coriolis, centrifugal, gravity, joint friction [N, N m]."""
    D: np.ndarray
    """(5, 6) torque map, U p'' + b = D tau [-, 1/m]."""


def _u(t: float) -> np.ndarray:
    return np.array([np.cos(t), np.sin(t)])


def _v(t: float) -> np.ndarray:
    return np.array([-np.sin(t), np.cos(t)])


def _perp(r: np.ndarray) -> np.ndarray:
    """r rotated by +90 degrees: omega x r = omega perp(r) for a scalar angular velocity omega."""
    return np.array([-r[1], r[0]])


def _cross(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _arm_slice(model: Model, a: int) -> slice:
    q0 = int(model.arm_q0[a])
    return slice(q0, q0 + int(model.arm_nl[a]))


def rnea(
    model: Model, a: int, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, *, gravity: bool = True
) -> np.ndarray:
    """Joint torques of arm ``a`` by planar recursive Newton-Euler (free tip, no external force).

    Forward pass: absolute angular velocities omega_k and accelerations alpha_k of the links, and the
    linear accelerations of the joints and centres of mass; gravity enters as an upward acceleration
    -g of the base. Backward pass: the force f_k and moment n_k (about joint k) that link k-1 applies to
    link k,

        f_k = m_k a_ck + f_(k+1),
        n_k = I_k alpha_k + r_ck x m_k a_ck + (l_k u_k) x f_(k+1) + n_(k+1),

    with r_ck the centre of mass relative to joint k, and tau_k = n_k + damping_k qd_k.

    Args:
        model: the compiled model (link lengths, masses, COM offsets, inertias, base angle, gravity,
            joint damping of arm ``a`` are used).
        a: arm index (from 0).
        q: (n_links,) relative joint angles of arm ``a`` [rad].
        qd: (n_links,) joint velocities [rad/s].
        qdd: (n_links,) joint accelerations [rad/s^2].
        gravity: include the gravity load ``model.gravity``.

    Returns:
        (n_links,) joint torques [N m].
    """
    idx = _arm_slice(model, a)
    length = model.link_len[idx]
    mass = model.link_mass[idx]
    com = model.link_com[idx]
    inertia = model.link_inertia[idx]
    n = len(length)
    theta = model.arm_base_angle[a] + np.cumsum(q)
    omega = np.cumsum(qd)
    alpha = np.cumsum(qdd)

    acc_joint = -np.asarray(model.gravity, dtype=float) if gravity else np.zeros(2)
    r_com = np.empty((n, 2))
    acc_com = np.empty((n, 2))
    for k in range(n):
        u = _u(theta[k])
        r_com[k] = com[k, 0] * u + com[k, 1] * _perp(u)
        acc_com[k] = acc_joint + alpha[k] * _perp(r_com[k]) - omega[k] ** 2 * r_com[k]
        link = length[k] * u
        acc_joint = acc_joint + alpha[k] * _perp(link) - omega[k] ** 2 * link

    tau = np.empty(n)
    f_next = np.zeros(2)
    n_next = 0.0
    for k in range(n - 1, -1, -1):
        link = length[k] * _u(theta[k])
        inertial = mass[k] * acc_com[k]
        f_k = inertial + f_next
        n_k = inertia[k] * alpha[k] + _cross(r_com[k], inertial) + _cross(link, f_next) + n_next
        tau[k] = n_k
        f_next = f_k
        n_next = n_k
    return tau + model.joint_damping[idx] * qd


def arm_mass_bias(model: Model, a: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint-space mass matrix and bias of arm ``a`` from :func:`rnea` (A_i q'' + b_i = tau_i, paper eq. 1).

    Args:
        model: the compiled model.
        a: arm index (from 0).
        q: (n_links,) joint angles [rad].
        qd: (n_links,) joint velocities [rad/s].

    Returns:
        A_i (n_links, n_links) [kg m^2], column j the torques for a unit acceleration of joint j at rest
        without gravity; b_i (n_links,) [N m], the torques at zero acceleration (Coriolis, centrifugal,
        gravity, joint friction).
    """
    n = len(q)
    zeros = np.zeros(n)
    eye = np.eye(n)
    mass = np.column_stack([rnea(model, a, q, zeros, eye[j], gravity=False) for j in range(n)])
    bias = rnea(model, a, q, qd, zeros, gravity=True)
    return mass, bias


def _check_palm_pair(model: Model) -> None:
    if model.n_arms != 2 or any(int(nl) != 3 for nl in model.arm_nl):
        raise ValueError("the task-space formulation needs exactly 2 arms of 3 links")
    if any(int(gt) != ROLLING for gt in model.grasp_type):
        raise ValueError("the task-space formulation needs rolling-palm grasps on both arms")


def _palm_geometry(model: Model, a: int, p: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Radius times palm side, arc length d_i [m] and wrist position W_i [m] implied by the task pose p."""
    rs = model.obj_radius * model.palm_sigma[a]
    phi = p[3 + a]
    d = model.palm_c[a] + rs * (phi - p[2])
    wrist = p[0:2] - rs * _v(phi) - d * _u(phi)
    return rs, d, wrist


def _two_link_ik(model: Model, a: int, wrist: np.ndarray, elbow: float) -> tuple[float, float]:
    """Relative angles (q_1, q_2) of arm ``a``'s first two links that put its wrist at ``wrist`` [rad]."""
    idx = _arm_slice(model, a)
    l1, l2 = model.link_len[idx][0:2]
    r = wrist - model.arm_base[a]
    cos_q2 = (r @ r - l1**2 - l2**2) / (2.0 * l1 * l2)
    if abs(cos_q2) > 1.0 + _ACOS_SLACK:
        raise ValueError(f"arm {a + 1}: wrist out of reach (cos q_2 = {cos_q2:.6g})")
    q2 = elbow * np.arccos(np.clip(cos_q2, -1.0, 1.0))
    q1 = np.arctan2(r[1], r[0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2)) - model.arm_base_angle[a]
    return float(q1), float(q2)


def closed_form_z(model: Model, p: np.ndarray, elbow: tuple[float, float]) -> np.ndarray:
    """Generalised coordinates z = Z(p) on the constraint manifold (docs/model.md §3.3).

    Singular where an arm's elbow is straight or folded (sin q_i2 = 0); raises where a wrist is out of reach.

    Args:
        model: a two-arm, three-link, rolling-palm model.
        p: (5,) task coordinates [x, y, psi, phi_1, phi_2], palm angles absolute [m, rad].
        elbow: signs of q_12 and q_22 (the paper's branch is (-1, +1)).

    Returns:
        (9,) z = [q_11, q_12, q_13, q_21, q_22, q_23, x, y, psi] [rad, m].
    """
    _check_palm_pair(model)
    p = np.asarray(p, dtype=float)
    z = np.empty(9)
    for a in range(2):
        _, _, wrist = _palm_geometry(model, a, p)
        q1, q2 = _two_link_ik(model, a, wrist, float(elbow[a]))
        z[3 * a : 3 * a + 3] = (q1, q2, p[3 + a] - model.arm_base_angle[a] - q1 - q2)
    z[6:9] = p[0:3]
    return z


def _end_effector_jacobian(model: Model, a: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """J_i (3, 3) of e_i = [W_i; phi_i] and the velocity product Jdot_i q_i' (3,) [m/s^2, rad/s^2]."""
    idx = _arm_slice(model, a)
    l1, l2 = model.link_len[idx][0:2]
    th1 = model.arm_base_angle[a] + q[0]
    th2 = th1 + q[1]
    w1 = qd[0]
    w2 = qd[0] + qd[1]
    J = np.zeros((3, 3))
    J[0:2, 0] = l1 * _v(th1) + l2 * _v(th2)
    J[0:2, 1] = l2 * _v(th2)
    J[2, :] = 1.0
    jdot_qd = np.zeros(3)
    jdot_qd[0:2] = -l1 * _u(th1) * w1**2 - l2 * _u(th2) * w2**2
    return J, jdot_qd


def _task_maps(model: Model, a: int, p: np.ndarray, pd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gamma_i (3, 5) and gamma_i (3,) of e_i' = Gamma_i p', e_i'' = Gamma_i p'' + gamma_i (paper eq. 3)."""
    rs, d, _ = _palm_geometry(model, a, p)
    phi = p[3 + a]
    phid = pd[3 + a]
    psid = pd[2]
    dd = rs * (phid - psid)
    u = _u(phi)
    v = _v(phi)
    gamma_map = np.zeros((3, 5))
    gamma_map[0, 0] = 1.0
    gamma_map[1, 1] = 1.0
    gamma_map[0:2, 2] = rs * u
    gamma_map[0:2, 3 + a] = -d * v
    gamma_map[2, 3 + a] = 1.0
    gamma_vec = np.zeros(3)
    gamma_vec[0:2] = (rs * psid * phid - dd * phid) * v + d * phid**2 * u
    return gamma_map, gamma_vec


def _task_coordinates(model: Model, z: np.ndarray) -> np.ndarray:
    """p = [x, y, psi, phi_1, phi_2] with absolute palm angles [m, rad]."""
    phi = [model.arm_base_angle[a] + np.sum(z[3 * a : 3 * a + 3]) for a in range(2)]
    return np.array([z[6], z[7], z[8], phi[0], phi[1]])


def task_velocity_map(model: Model, p: np.ndarray, elbow: tuple[float, float]) -> np.ndarray:
    """The velocity map T(p) of z = Z(p): z' = T p' (docs/model.md §3.3).

    Object rows I_3; arm rows J_i^-1 Gamma_i. Singular where sin q_i2 = 0.

    Args:
        model: a two-arm, three-link, rolling-palm model.
        p: (5,) task coordinates [m, rad].
        elbow: signs of q_12 and q_22.

    Returns:
        (9, 5) T [-, m].
    """
    z = closed_form_z(model, p, elbow)
    T = np.zeros((9, 5))
    for a in range(2):
        J, _ = _end_effector_jacobian(model, a, z[3 * a : 3 * a + 3], np.zeros(3))
        gamma_map, _ = _task_maps(model, a, np.asarray(p, dtype=float), np.zeros(5))
        T[3 * a : 3 * a + 3] = np.linalg.solve(J, gamma_map)
    T[6:9, 0:3] = np.eye(3)
    return T


def task_space_dynamics(model: Model, z: np.ndarray, zd: np.ndarray, tau: np.ndarray) -> TaskSpaceDynamics:
    """Task accelerations and contact forces by the paper's task-space equations (docs/model.md 4.2, eqs. 6-8).

    The state must satisfy the constraints (g(z) = 0, A z' = 0); the task velocity is p' = P z'.

    Args:
        model: a two-arm, three-link model with rolling palms on both arms.
        z: (9,) coordinates [q_1, q_2, x, y, psi] [rad, m].
        zd: (9,) velocities [rad/s, m/s].
        tau: (6,) joint torques [N m].

    Returns:
        :class:`TaskSpaceDynamics` (p'', lam, F, U, b, D).

    Raises:
        ValueError: for any other model structure.
    """
    _check_palm_pair(model)
    z = np.asarray(z, dtype=float)
    zd = np.asarray(zd, dtype=float)
    tau = np.asarray(tau, dtype=float)
    p = _task_coordinates(model, z)
    pd = np.array([zd[6], zd[7], zd[8], np.sum(zd[0:3]), np.sum(zd[3:6])])

    U = np.zeros((5, 5))
    b = np.zeros(5)
    U[0:3, 0:3] = np.diag([model.obj_mass, model.obj_mass, model.obj_inertia])
    b[0:2] = -model.obj_mass * np.asarray(model.gravity, dtype=float)
    D = np.zeros((5, 6))
    per_arm = []
    for a in range(2):
        q = z[3 * a : 3 * a + 3]
        qd = zd[3 * a : 3 * a + 3]
        mass, bias = arm_mass_bias(model, a, q, qd)
        J, jdot_qd = _end_effector_jacobian(model, a, q, qd)
        gamma_map, gamma_vec = _task_maps(model, a, p, pd)
        # H = J^-T A J^-1 by two solves (A symmetric): X = J^-T A, H = (J^-T X^T)^T
        H = np.linalg.solve(J.T, np.linalg.solve(J.T, mass).T).T
        h = np.linalg.solve(J.T, bias) - H @ jdot_qd
        tau_e = np.linalg.solve(J.T, tau[3 * a : 3 * a + 3])
        U += gamma_map.T @ H @ gamma_map
        b += gamma_map.T @ (H @ gamma_vec + h)
        D[:, 3 * a : 3 * a + 3] = np.linalg.solve(J, gamma_map).T  # Gamma^T J^-T
        per_arm.append((H, h, tau_e, gamma_map, gamma_vec))

    pdd = np.linalg.solve(U, D @ tau - b)
    F = np.empty((2, 3))
    for a, (H, h, tau_e, gamma_map, gamma_vec) in enumerate(per_arm):
        F[a] = tau_e - H @ (gamma_map @ pdd + gamma_vec) - h
    lam = np.concatenate([F[0, 0:2], F[1, 0:2]])
    return TaskSpaceDynamics(pdd=pdd, lam=lam, F=F, U=U, b=b, D=D)
