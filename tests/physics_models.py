"""Hand-built :class:`~closedchain.model.Model` instances for the physics tests (no scenario files).

* :func:`paper_model`: the paper system exactly as docs/model.md §2 fixes it (two 3-R palms on a disc).
* :func:`random_palm_pair_model`: the same structure (2 arms x 3 links, rolling palms, so the task-space
  formulation applies) with every symmetry and zero broken: perturbed geometry and masses, lateral centre
  of mass offsets, base angles, joint damping, tilted gravity.
* :func:`random_general_model`: 2-3 arms of 3-5 links with mixed rolling and weld grasps, for Jacobian and
  mass-matrix tests (its states need not satisfy the constraints).

Every field is filled with the same Python/numpy types as the scenario compiler would (ints, float64 and
int64 C-contiguous arrays), so all models share one set of numba specialisations.
"""

from __future__ import annotations

import math

import numpy as np

from closedchain.model import (
    GRASP_ROWS,
    INT_F12,
    INT_LINKAGE,
    ROLLING,
    WELD,
    Model,
    build_task_matrix,
    with_inertial_scale,
)
from closedchain.taskspace import closed_form_z, task_velocity_map

PAPER_ALPHA = np.deg2rad(2.25)
"""Palm tilt alpha [rad] (docs/model.md §2)."""
PAPER_PHI0 = np.array([np.pi / 2 + PAPER_ALPHA, np.pi / 2 - PAPER_ALPHA])
"""(2,) initial palm angles [rad]."""
PAPER_P0 = np.array([0.0, 1.7033, 0.0, PAPER_PHI0[0], PAPER_PHI0[1]])
"""(5,) initial task coordinates [x, y, psi, phi_1, phi_2] [m, rad]."""
PAPER_ELBOW = (-1.0, 1.0)
"""Signs of q_12 and q_22 (elbows outward)."""
PAPER_Q0 = np.array([2.13770304, -1.48914534, 0.96150853, 1.00388961, 1.48914534, -0.96150853])
"""(6,) initial joint angles as printed in docs/model.md §2 (8 decimals) [rad]."""
PAPER_PD0 = np.array([-0.6 * np.pi, -0.6 * np.pi, 0.0, 0.0, 0.0])
"""(5,) initial task velocity on the trajectory [m/s, rad/s]: p_d'(0) = sgn A omega (1, 1, 0, 0, 0), sgn = -1,
A = 0.3 m, omega = 2 pi rad/s (docs/model.md §6)."""


def _model(
    *,
    arm_nl,
    arm_base,
    arm_base_angle,
    link_len,
    link_mass,
    link_com,
    link_inertia,
    joint_damping,
    obj_mass,
    obj_inertia,
    obj_radius,
    gravity,
    grasp_type,
    palm_sigma,
    palm_c,
    weld_r,
    weld_beta,
    weld_tip,
    mu,
    baumgarte,
    int_mode,
    int_probe,
) -> Model:
    """Assemble a Model, deriving the sizes, index arrays and task matrix from the per-arm data."""
    arm_nl = np.asarray(arm_nl, dtype=np.int64)
    grasp_type = np.asarray(grasp_type, dtype=np.int64)
    n_arms = len(arm_nl)
    nq = int(arm_nl.sum())
    rows = np.array([GRASP_ROWS[int(gt)] for gt in grasp_type], dtype=np.int64)
    nc = int(rows.sum())
    nz = nq + 3

    def f64(x, shape):
        return np.ascontiguousarray(np.asarray(x, dtype=np.float64).reshape(shape))

    return Model(
        n_arms=n_arms,
        nq=nq,
        nz=nz,
        nc=nc,
        n_task=nz - nc,
        n_int=nc - 3,
        arm_q0=np.concatenate([[0], np.cumsum(arm_nl)[:-1]]).astype(np.int64),
        arm_nl=arm_nl,
        arm_base=f64(arm_base, (n_arms, 2)),
        arm_base_angle=f64(arm_base_angle, (n_arms,)),
        link_len=f64(link_len, (nq,)),
        link_mass=f64(link_mass, (nq,)),
        link_com=f64(link_com, (nq, 2)),
        link_inertia=f64(link_inertia, (nq,)),
        joint_damping=f64(joint_damping, (nq,)),
        obj_mass=float(obj_mass),
        obj_inertia=float(obj_inertia),
        obj_radius=float(obj_radius),
        gravity=f64(gravity, (2,)),
        grasp_type=grasp_type,
        grasp_row0=np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64),
        palm_sigma=f64(palm_sigma, (n_arms,)),
        palm_c=f64(palm_c, (n_arms,)),
        weld_r=f64(weld_r, (n_arms, 2)),
        weld_beta=f64(weld_beta, (n_arms,)),
        weld_tip=f64(weld_tip, (n_arms, 2)),
        mu=float(mu),
        baumgarte=float(baumgarte),
        task_P=np.ascontiguousarray(build_task_matrix(arm_nl, grasp_type), dtype=np.float64),
        int_mode=int(int_mode),
        int_probe=np.ascontiguousarray(np.asarray(int_probe, dtype=np.int64).reshape(nc - 3, 2)),
    )


def paper_model(est_scale: float = 1.0) -> Model:
    """The paper system of docs/model.md §2; ``est_scale`` multiplies every inertial parameter (0.5: estimate).

    Uniform rods l = (1, 1, 0.5) m, m = (2, 1.5, 0.5) kg; bases at (-0.4, 0) and (0.4, 0); disc R = 0.15 m,
    m_o = 0.3 kg, I_o = m_o R^2 / 2; palm sides sigma = (-1, +1); contacts at mid-palm (d0 = 0.25 m) at the
    start pose; mu = 0.1; Baumgarte rate 20 1/s; gravity (0, -9.81) m/s^2; internal force F12.
    """
    length = np.array([1.0, 1.0, 0.5] * 2)
    mass = np.array([2.0, 1.5, 0.5] * 2)
    radius = 0.15
    sigma = np.array([-1.0, 1.0])
    d0 = 0.25
    psi0 = 0.0
    obj_mass = 0.3
    true = _model(
        arm_nl=[3, 3],
        arm_base=[[-0.4, 0.0], [0.4, 0.0]],
        arm_base_angle=[0.0, 0.0],
        link_len=length,
        link_mass=mass,
        link_com=np.column_stack([length / 2, np.zeros(6)]),
        link_inertia=mass * length**2 / 12,
        joint_damping=np.zeros(6),
        obj_mass=obj_mass,
        obj_inertia=obj_mass * radius**2 / 2,
        obj_radius=radius,
        gravity=[0.0, -9.81],
        grasp_type=[ROLLING, ROLLING],
        palm_sigma=sigma,
        palm_c=d0 - radius * sigma * (PAPER_PHI0 - psi0),
        weld_r=np.zeros((2, 2)),
        weld_beta=np.zeros(2),
        weld_tip=np.zeros((2, 2)),
        mu=0.1,
        baumgarte=20.0,
        int_mode=INT_F12,
        int_probe=[[0, 1]],
    )
    return true if est_scale == 1.0 else with_inertial_scale(true, est_scale)


def paper_initial_state(start_on_traj: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Initial (z, zd) of the paper scenario: z = Z(p0) (closed form), zd = T(p0) p_d'(0) or at rest.

    Returns:
        z (9,) [rad, m] and zd (9,) [rad/s, m/s].
    """
    model = paper_model()
    z = closed_form_z(model, PAPER_P0, PAPER_ELBOW)
    pd = PAPER_PD0 if start_on_traj else np.zeros(5)
    return z, task_velocity_map(model, PAPER_P0, PAPER_ELBOW) @ pd


def random_palm_pair_model(rng: np.random.Generator) -> Model:
    """A two-arm, three-link, rolling-palm model like the paper's with every symmetry and zero broken.

    Link lengths, masses, centres of mass (with lateral offsets), inertias and the bases are perturbed by
    up to about 10 %; base angles up to 0.3 rad; joint damping 0.05-0.5 N m s/rad; gravity 9.81 m/s^2 tilted
    up to 0.3 rad from -y. The paper's start pose PAPER_P0 stays reachable with the paper's elbow branch.
    """
    length = np.array([1.0, 1.0, 0.5] * 2) * rng.uniform(0.95, 1.05, 6)
    mass = np.array([2.0, 1.5, 0.5] * 2) * rng.uniform(0.8, 1.2, 6)
    com = np.column_stack([length * rng.uniform(0.35, 0.65, 6), rng.uniform(-0.08, 0.08, 6)])
    radius = 0.15 * rng.uniform(0.9, 1.1)
    obj_mass = 0.3 * rng.uniform(0.8, 1.2)
    sigma = np.array([-1.0, 1.0])
    tilt = rng.uniform(-0.3, 0.3)
    return _model(
        arm_nl=[3, 3],
        arm_base=[[-0.4, 0.0], [0.4, 0.0]] + rng.uniform(-0.04, 0.04, (2, 2)),
        arm_base_angle=rng.uniform(-0.3, 0.3, 2),
        link_len=length,
        link_mass=mass,
        link_com=com,
        link_inertia=mass * length**2 / 12 * rng.uniform(0.7, 1.3, 6),
        joint_damping=rng.uniform(0.05, 0.5, 6),
        obj_mass=obj_mass,
        obj_inertia=obj_mass * radius**2 / 2 * rng.uniform(0.8, 1.2),
        obj_radius=radius,
        gravity=9.81 * np.array([np.sin(tilt), -np.cos(tilt)]),
        grasp_type=[ROLLING, ROLLING],
        palm_sigma=sigma,
        palm_c=rng.uniform(0.2, 0.3, 2) - radius * sigma * PAPER_PHI0,
        weld_r=np.zeros((2, 2)),
        weld_beta=np.zeros(2),
        weld_tip=np.zeros((2, 2)),
        mu=0.1,
        baumgarte=20.0,
        int_mode=INT_F12,
        int_probe=[[0, 1]],
    )


def random_general_model(rng: np.random.Generator) -> Model:
    """2-3 arms of 3-5 links, mixed rolling and weld grasps, no zeros and no symmetry.

    Links: lengths 0.3-1.2 m, masses 0.3-3 kg, centre of mass 20-80 % along and up to +-0.1 m lateral,
    inertias 0.5-1.5 x m l^2 / 12. Bases anywhere in a 2 m square, base angles anywhere; damping
    0.05-0.5 N m s/rad; gravity 9.81 m/s^2 in a random direction. At least one grasp of each kind.
    Internal forces use the virtual linkage: a squeeze member for every pair of grasps (2 n_arms - 3 of
    them, independent for 2 or 3 non-collinear grasp points) and a moment member per weld grasp, which
    gives the n_int = nc - 3 members.
    """
    n_arms = int(rng.integers(2, 4))
    arm_nl = rng.integers(3, 6, n_arms)
    grasp_type = rng.integers(0, 2, n_arms)
    if np.all(grasp_type == grasp_type[0]):
        grasp_type[rng.integers(n_arms)] = 1 - grasp_type[0]
    nq = int(arm_nl.sum())
    length = rng.uniform(0.3, 1.2, nq)
    mass = rng.uniform(0.3, 3.0, nq)
    radius = rng.uniform(0.1, 0.3)
    obj_mass = rng.uniform(0.2, 2.0)
    weld = grasp_type == WELD
    rolling = ~weld
    pairs = [(i, j) for i in range(n_arms) for j in range(i + 1, n_arms)]
    moments = [(k, -1) for k in range(n_arms) if weld[k]]
    gravity_angle = rng.uniform(-np.pi, np.pi)
    return _model(
        arm_nl=arm_nl,
        arm_base=rng.uniform(-1.0, 1.0, (n_arms, 2)),
        arm_base_angle=rng.uniform(-np.pi, np.pi, n_arms),
        link_len=length,
        link_mass=mass,
        link_com=np.column_stack([length * rng.uniform(0.2, 0.8, nq), rng.uniform(-0.1, 0.1, nq)]),
        link_inertia=mass * length**2 / 12 * rng.uniform(0.5, 1.5, nq),
        joint_damping=rng.uniform(0.05, 0.5, nq),
        obj_mass=obj_mass,
        obj_inertia=obj_mass * radius**2 / 2 * rng.uniform(0.5, 1.5),
        obj_radius=radius,
        gravity=9.81 * np.array([np.cos(gravity_angle), np.sin(gravity_angle)]),
        grasp_type=grasp_type,
        palm_sigma=np.where(rng.uniform(size=n_arms) < 0.5, -1.0, 1.0),  # unused by weld arms
        palm_c=rng.uniform(0.1, 0.4, n_arms) * rolling,
        weld_r=rng.uniform(-0.3, 0.3, (n_arms, 2)) * weld[:, None],
        weld_beta=rng.uniform(-np.pi, np.pi, n_arms) * weld,
        weld_tip=np.column_stack([rng.uniform(0.1, 0.5, n_arms), rng.uniform(-0.1, 0.1, n_arms)]) * weld[:, None],
        mu=0.3,
        baumgarte=20.0,
        int_mode=INT_LINKAGE,
        int_probe=pairs + moments,
    )


def random_state(rng: np.random.Generator, model: Model) -> tuple[np.ndarray, np.ndarray]:
    """A random (z, zd): angles in (-pi, pi), object position in (-1, 1) m, velocities in (-2, 2) per second.

    It does not satisfy the constraints; for Jacobian and mass-matrix tests only.
    """
    z = np.concatenate([rng.uniform(-np.pi, np.pi, model.nq), rng.uniform(-1.0, 1.0, 2), rng.uniform(-np.pi, np.pi, 1)])
    return z, rng.uniform(-2.0, 2.0, model.nz)


def constraint_terms(model: Model, z: np.ndarray, zd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """g (nc,), A (nc, nz) and Adot zd (nc,) from :func:`closedchain.contact.constraints`."""
    from closedchain import contact

    g, A, adzd = np.empty(model.nc), np.empty((model.nc, model.nz)), np.empty(model.nc)
    contact.constraints(model, z, zd, g, A, adzd)
    return g, A, adzd


def assert_close(actual, expected, rtol: float, scale: float | None = None) -> None:
    """|actual - expected|_max <= rtol * scale, scale defaulting to max(1, |expected|_max)."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    if scale is None:
        scale = max(1.0, float(np.max(np.abs(expected))))
    err = float(np.max(np.abs(actual - expected)))
    assert err <= rtol * scale, f"max error {err:.3e} > {rtol:.1e} * {scale:.3e}"


def consistent_random_state(system, rng):
    """A state near the start pose of a compiled scenario that satisfies g = 0 and A zd = 0 (projected), with
    general velocities."""
    from closedchain.integrator import project_state

    m = system.model
    z = system.z0 + rng.normal(scale=0.02, size=m.nz)
    zd = rng.normal(scale=0.5, size=m.nz)
    project_state(m, z, zd, 30, 1e-15)
    return z, zd


def relative_error(actual, expected) -> float:
    """|actual - expected| / |expected| (2-norms; expected = 0 counts as 1e-300)."""
    return float(np.linalg.norm(np.asarray(actual) - expected) / max(np.linalg.norm(expected), 1e-300))


def first_derivative(fn, eps):
    """d fn / ds at s = 0 by the fourth-order central stencil of step eps."""
    return (-fn(2 * eps) + 8 * fn(eps) - 8 * fn(-eps) + fn(-2 * eps)) / (12 * eps)


def second_derivative(fn, eps):
    """d^2 fn / ds^2 at s = 0 by the fourth-order central stencil of step eps."""
    return (-fn(2 * eps) + 16 * fn(eps) - 30 * fn(0.0) + 16 * fn(-eps) - fn(-2 * eps)) / (12 * eps**2)


def rotation_z(t):
    """The rotation by t [rad] about z (3, 3)."""
    return np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]])


# --- spatial arms ---------------------------------------------------------------------------------------------------


def arm_states(rng: np.random.Generator, arms, count: int = 4):
    """``count`` random (q, qd, qdd) of spatial arms [rad or m, /s, /s^2]: q in +-2.5, qd in +-2, qdd in +-3."""
    return [(rng.uniform(-2.5, 2.5, arms.nq), rng.uniform(-2.0, 2.0, arms.nq), rng.uniform(-3.0, 3.0, arms.nq))
            for _ in range(count)]


def pinocchio_q(pin, model, q):
    """Pinocchio's configuration for our joint coordinates (a continuous joint is (cos q, sin q) there)."""
    out = pin.neutral(model)
    for j in range(1, model.njoints):
        i, iq = model.idx_vs[j], model.idx_qs[j]
        if model.nqs[j] == 2:
            out[iq : iq + 2] = math.cos(q[i]), math.sin(q[i])
        else:
            out[iq] = q[i]
    return out


def assert_arm_equals_pinocchio(pin, model, arms, gravity, frame_name: str, states, rtol: float, name: str) -> None:
    """Our M, h, inverse dynamics, grasp frame, its Jacobian and Jdot qd of a one-arm ``arms`` equal those of the
    Pinocchio ``model`` (built from the same URDF; its frame ``frame_name`` is our grasp frame) at ``states``
    ((q, qd, qdd) triples), each relative to the compared quantity's norm within ``rtol``."""
    from closedchain.spatial import grasp_terms, inverse_dynamics, mass_and_bias

    model.gravity = pin.Motion(np.asarray(gravity, dtype=float), np.zeros(3))
    data = model.createData()
    assert model.nv == arms.nq, name
    frame = model.getFrameId(frame_name)
    damping = arms.joint_damping
    for q, qd, qdd in states:
        qp = pinocchio_q(pin, model, q)
        M, h = mass_and_bias(arms, q, qd)
        M_pin = pin.crba(model, data, qp)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T  # Pinocchio fills the upper triangle
        assert relative_error(M, M_pin) < rtol, name
        # Pinocchio's rnea has no joint friction: ours adds D qd
        assert relative_error(h - damping * qd, pin.rnea(model, data, qp, qd, np.zeros(arms.nq))) < rtol, name
        tau_pin = pin.rnea(model, data, qp, qd, qdd)
        assert relative_error(inverse_dynamics(arms, q, qd, qdd) - damping * qd, tau_pin) < rtol, name
        # grasp frame, its Jacobian and its classical acceleration at qdd = 0 (Pinocchio: linear rows first)
        pin.forwardKinematics(model, data, qp, qd, np.zeros(arms.nq))
        pin.updateFramePlacements(model, data)
        frames, J, jdqd = grasp_terms(arms, q, qd)
        assert relative_error(frames.p_WG[0], data.oMf[frame].translation) < rtol, name
        assert relative_error(frames.R_WG[0], data.oMf[frame].rotation) < rtol, name
        J_pin = pin.computeFrameJacobian(model, data, qp, frame, pin.LOCAL_WORLD_ALIGNED)
        assert relative_error(J, np.vstack([J_pin[3:], J_pin[:3]])) < rtol, name
        acc = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        assert relative_error(jdqd, np.concatenate([acc.angular, acc.linear])) < rtol, name
