"""The spatial object-space computed torque (closedchain.spatial.control) and its trajectory: physical facts.

* The desired motion's velocities and accelerations are the finite-difference rates of its positions and rotations.
* The rotation-vector error is the logarithm of R_d R^T (exp of it gives R_d back), near 0 and near pi too.
* With a perfect model, the plant's KKT forward dynamics under the law's torque give the commanded object
  acceleration and the desired internal wrenches (two cc6 arms; two 7-joint arms, whose posture task must change
  neither, must keep the grasps' motion and must pull the joints towards the rest posture in the null space).
* With every inertial parameter of the model halved the object misses the command.
* Closed loops (torque held 10 ms, RK4 at 1 ms) track a trajectory that turns and translates the object, with an
  error that is first order in the hold, keep the welds closed and hold the internal wrenches; with 7-joint arms
  the posture task settles the self-motion while the object stays put.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from physics_models import first_derivative, relative_error, second_derivative
from scipy.spatial.transform import Rotation
from test_spatial_chain import _QA, _QB, OBJECT_INERTIA, _cc6_chain, _cc6_pair, _consistent_states

from closedchain import _jit
from closedchain.spatial import JointSpec, LinkSpec, build_arms, frames_at, grasp_terms
from closedchain.spatial import chain as ch
from closedchain.spatial import control as sc
from closedchain.spatial.trajectory import spatial_trajectory

EXACT = 1e-9
"""The law against the plant's KKT solve, both on one model: rounding (observed ~1e-12), and the Baumgarte term
the plant adds at projected states (|g| ~ 1e-13, times w_b^2 = 400)."""
FD_RTOL = 1e-7
"""Finite differences against closed-form rates: the fourth-order stencils' truncation and rounding."""


def _rot(axis, angle):
    """Rot(axis, angle) (3, 3) by scipy, independent of the package's Rodrigues formula."""
    axis = np.asarray(axis, dtype=float)
    return Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()


def _vee_skew(M):
    """vee of the skew part of a (3, 3) matrix."""
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


# --- the desired motion -------------------------------------------------------------------------------------------

_SINES = dict(position_sines=[[[0.03, 5.0, 0.4], [0.01, 11.0, -0.2]], [[0.025, 7.0, -0.7], [0.0, 1.0, 0.0]],
                              [[0.04, 4.4, 1.1], [-0.02, 3.0, 0.5]]],
              axis=[0.3, -0.5, 0.8], angle_sines=[[0.2, 5.0, 0.3], [-0.1, 8.0, 1.2]])
_MINJERK = dict(position_goal=[0.1, -0.2, 0.65], position_window=(0.2, 1.1), axis=[-0.6, 0.2, 0.5],
                angle_goal=0.9, angle_window=(0.4, 1.5))


@pytest.mark.parametrize("form", [_SINES, _MINJERK], ids=["sines", "minimum-jerk"])
def test_the_desired_rates_are_the_derivatives_of_the_desired_pose(form):
    R0 = _rot([0.2, 0.9, -0.4], 0.7)
    traj = spatial_trajectory([0.05, -0.1, 0.5], R0, **form)
    for t in (0.45, 0.7, 0.93, 1.05):  # inside both minimum-jerk windows
        p, R, v, w, a, al = traj.evaluate(t)
        assert np.max(np.abs(R.T @ R - np.eye(3))) < 1e-15
        assert relative_error(first_derivative(lambda s: traj.evaluate(t + s)[0], 1e-4), v) < FD_RTOL
        assert relative_error(second_derivative(lambda s: traj.evaluate(t + s)[0], 1e-3), a) < FD_RTOL
        Rdot = first_derivative(lambda s: traj.evaluate(t + s)[1], 1e-4)
        assert relative_error(_vee_skew(Rdot @ R.T), w) < FD_RTOL
        # d/dt (Rdot R^T) = Rddot R^T + Rdot Rdot^T, the last symmetric: alpha is vee of the skew part of Rddot R^T
        Rddot = second_derivative(lambda s: traj.evaluate(t + s)[1], 1e-3)
        assert relative_error(_vee_skew(Rddot @ R.T), al) < FD_RTOL
        # the axis is fixed in R0: omega and alpha lie along R0 k
        k = R0 @ traj.axis
        assert np.linalg.norm(np.cross(w, k)) < 1e-14 and np.linalg.norm(np.cross(al, k)) < 1e-14


def test_a_minimum_jerk_move_rests_at_both_ends_and_reaches_its_goal():
    R0 = _rot([0.2, 0.9, -0.4], 0.7)
    traj = spatial_trajectory([0.05, -0.1, 0.5], R0, **_MINJERK)
    for t in (0.0, 0.2, 1.5, 2.0):  # before, at the start of the first window, at the end of the last, after
        _, _, v, w, a, al = traj.evaluate(t)
        assert max(np.abs(v).max(), np.abs(w).max(), np.abs(a).max(), np.abs(al).max()) == 0.0
    p, R, *_ = traj.evaluate(0.0)
    assert np.array_equal(p, traj.p0) and np.max(np.abs(R - R0)) < 1e-15
    p, R, *_ = traj.evaluate(1.5)
    assert np.max(np.abs(p - traj.p1)) < 1e-15
    assert np.max(np.abs(R - R0 @ _rot(_MINJERK["axis"], 0.9))) < 1e-14


@pytest.mark.parametrize(("change", "words"), [
    (dict(position_sines=[[[1.0, 2.0]]] * 3), ["position_sines", "shape"]),
    (dict(position_sines=[[[1.0, 2.0, 0.0]]] * 3, position_goal=[0, 0, 1]), ["position_sines", "position_goal"]),
    (dict(position_goal=[0, 0, 1], position_window=(1.0, 1.0)), ["position_window", "t1 > t0"]),
    (dict(axis=[0, 0, 0]), ["axis", "zero"]),
    (dict(angle_goal=math.nan), ["angle_goal", "finite"]),
    (dict(angle_sines=[[0.1, math.inf, 0.0]]), ["angle_sines", "finite"]),
])
def test_spatial_trajectory_refuses_invalid_data_and_names_it(change, words):
    with pytest.raises(ValueError) as err:
        spatial_trajectory([0.0, 0.0, 0.0], **change)
    for word in words:
        assert word in str(err.value)


def test_the_orientation_error_is_the_rotation_vector_from_r_to_r_d():
    rng = np.random.default_rng(31)
    for angle in (1e-9, 1e-4, 0.3, 1.7, 2.6, 3.0, math.pi - 1e-6):
        for _ in range(5):
            axis = rng.normal(size=3)
            e = angle * axis / np.linalg.norm(axis)
            R = Rotation.random(random_state=rng).as_matrix()
            got = np.array(sc.rotation_error(Rotation.from_rotvec(e).as_matrix() @ R, R))
            # rounding of R_d R^T and of scipy's exponential (observed <= 1.1e-15, near pi too: the axis comes
            # from the symmetric part there)
            assert np.linalg.norm(got - e) < 1e-13


# --- the law at one instant ---------------------------------------------------------------------------------------


def _random_law_inputs(rng, chain):
    """A commanded object acceleration [dv; domega] and internal wrenches (no zeros, no symmetry)."""
    return rng.uniform(-3.0, 3.0, 6), rng.uniform(-8.0, 8.0, chain.nc - 6)


def _internal(chain, x, lam):
    return ch.internal_wrench_basis(chain, x).T @ lam


def test_the_kernel_s_internal_basis_is_internal_wrench_basis():
    chain, x0 = _cc6_chain()
    for x, _ in _consistent_states(np.random.default_rng(2), chain, x0, 3):
        _, R = ch.pose_of(chain, x)
        C = np.empty((chain.nc, chain.nc - 6))
        sc.internal_basis_of(chain, R, C)
        # modified Gram-Schmidt and Householder QR round differently (observed ~3e-16)
        assert np.max(np.abs(C - ch.internal_wrench_basis(chain, x))) < 1e-13


def test_with_a_perfect_model_the_object_follows_the_command_and_the_internal_wrenches_are_y_d():
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(41)
    nq = chain.nq
    for x, nu in _consistent_states(rng, chain, x0, 5):
        u, y_d = _random_law_inputs(rng, chain)
        tau, lam_model, qdd = sc.torque_for_command(chain, x, nu, u, y_d)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        assert relative_error(nudot[nq:], u) < EXACT
        assert relative_error(_internal(chain, x, lam), y_d) < EXACT
        # and the whole KKT solution is the law's: joint accelerations, weld wrenches
        assert relative_error(nudot[:nq], qdd) < EXACT and relative_error(lam, lam_model) < EXACT


def _chain_of(arms, q):
    """The box welded to the arms' grasp frames at q (centre near their mean, turned), and that configuration."""
    arms = build_arms(arms)
    f = frames_at(arms, q)
    p_WO = np.mean(f.p_WG, axis=0) + np.array([0.01, -0.02, 0.03])
    R_WO = _rot([0.1, 0.2, 1.0], 0.3) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO))
              for a in range(arms.n_arms)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.5, inertia=OBJECT_INERTIA), grasps)
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


@pytest.mark.parametrize("n_arms", [1, 3])
def test_one_arm_or_three_arms_follow_the_command_too(n_arms):
    left, right = _cc6_pair()
    third = replace(right, name="third", base_position=[0.0, 0.7, 0.0], base_rotation=_rot([0, 0, 1], -0.5 * math.pi))
    arms = [left, right, third][:n_arms]
    q = np.r_[_QA, _QB, np.array([-0.3, 0.5, 1.3, -0.1, 0.3, -0.2])][: 6 * n_arms]
    chain, x0 = _chain_of(arms, q)
    rng = np.random.default_rng(59 + n_arms)
    for x, nu in _consistent_states(rng, chain, x0, 3):
        u, y_d = _random_law_inputs(rng, chain)
        assert y_d.shape == (6 * n_arms - 6,)
        tau, _, _ = sc.torque_for_command(chain, x, nu, u, y_d)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        assert relative_error(nudot[chain.nq :], u) < EXACT
        if n_arms > 1:
            assert relative_error(_internal(chain, x, lam), y_d) < EXACT
            _, R = ch.pose_of(chain, x)
            C = np.empty((chain.nc, chain.nc - 6))
            sc.internal_basis_of(chain, R, C)
            assert np.max(np.abs(C - ch.internal_wrench_basis(chain, x))) < 1e-13


def test_the_command_is_the_pd_law_on_the_trajectory_and_the_plant_follows_it():
    """The step at random states and times: its command against the PD law written here (scipy's rotation
    vector), then the plant's acceleration against that command."""
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(43)
    nq = chain.nq
    p0, R0 = ch.pose_of(chain, x0)
    traj = spatial_trajectory(p0, R0, **_SINES)
    kp = np.array([400.0, 350.0, 300.0, 250.0, 200.0, 150.0])
    kd = np.array([40.0, 37.0, 35.0, 32.0, 28.0, 25.0])
    y_d = rng.uniform(-8.0, 8.0, 6)
    settings = sc.spatial_ct_settings(chain, traj, kp_pos=kp[:3], kd_pos=kd[:3], kp_rot=kp[3:], kd_rot=kd[3:],
                                      y_d=y_d)
    state = sc.spatial_ct_state(settings)
    tau = np.empty(nq)
    for x, nu in _consistent_states(rng, chain, x0, 4):
        t = float(rng.uniform(0.0, 2.0))
        sc.step(settings, state, 3, t, x, nu, np.zeros(chain.nc), tau)
        p_d, R_d, v_d, w_d, a_d, al_d = traj.evaluate(t)
        p, R = ch.pose_of(chain, x)
        e_R = Rotation.from_matrix(R_d @ R.T).as_rotvec()
        expected = np.r_[a_d, al_d] + kd * (np.r_[v_d, w_d] - nu[nq:]) + kp * np.r_[p_d - p, e_R]
        assert relative_error(state.u, expected) < 1e-12  # the same sums in another order
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        assert relative_error(nudot[nq:], state.u) < EXACT
        assert relative_error(_internal(chain, x, lam), y_d) < EXACT
        assert np.array_equal(tau, sc.spatial_ct(chain, traj, x, nu, t, kp_pos=kp[:3], kd_pos=kd[:3],
                                                 kp_rot=kp[3:], kd_rot=kd[3:], y_d=y_d))


def test_a_model_with_half_the_inertial_parameters_misses_the_command():
    chain, x0 = _cc6_chain()
    arms = chain.arms
    half = chain._replace(arms=arms._replace(link_mass=0.5 * arms.link_mass, link_inertia=0.5 * arms.link_inertia),
                          obj_mass=0.5 * chain.obj_mass, obj_inertia=0.5 * chain.obj_inertia)
    rng = np.random.default_rng(47)
    nq = chain.nq
    for x, nu in _consistent_states(rng, chain, x0, 3):
        u, y_d = _random_law_inputs(rng, chain)
        tau, _, _ = sc.torque_for_command(half, x, nu, u, y_d)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        # half the torque for motion and gravity: the object is far off (observed 120-140 % of |u|)
        assert relative_error(nudot[nq:], u) > 0.3


# --- redundant arms -----------------------------------------------------------------------------------------------


def _seven_joint(arm):
    """cc6 with a forearm roll: a revolute joint about the forearm's axis halfway along it (a 0.6 kg link).
    At roll 0 the grasp frame is where cc6's is."""
    joints, links = list(arm.joints), list(arm.links)
    wrist = joints.index(next(j for j in joints if j.name == "wrist_1"))
    half = np.array([0.0, 0.0, 0.15])
    joints[wrist] = replace(joints[wrist], position=np.asarray(joints[wrist].position) - half)
    joints.insert(wrist, JointSpec(name="forearm_roll", type="revolute", axis=[0, 0, 1], position=half, damping=0.3))
    links.insert(wrist, LinkSpec(name="forearm_roll_link", mass=0.6, com=[0.0, 0.01, 0.06],
                                 inertia=np.diag([1.2e-3, 1.1e-3, 0.4e-3])))
    return replace(arm, joints=joints, links=links)


def _seven_chain():
    """Two 7-joint arms holding the box of _cc6_chain, and a consistent configuration (roll 0, cc6's angles)."""
    arms = build_arms([_seven_joint(arm) for arm in _cc6_pair()])
    q = np.r_[_QA[:3], 0.0, _QA[3:], _QB[:3], 0.0, _QB[3:]]
    f = frames_at(arms, q)
    p_WO = 0.5 * (f.p_WG[0] + f.p_WG[1]) + np.array([0.01, -0.02, 0.03])
    R_WO = _rot([0, 0, 1], 0.3) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(2)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.5, inertia=OBJECT_INERTIA), grasps)
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


def _null_projector(chain, q):
    """blockdiag over the arms of 1 - J_a^+ J_a (numpy's pseudo-inverse)."""
    _, J, _ = grasp_terms(chain.arms, q, np.zeros(chain.nq))
    N = np.zeros((chain.nq, chain.nq))
    for a in range(chain.n_arms):
        cols = slice(int(chain.arms.arm_q0[a]), int(chain.arms.arm_q0[a] + chain.arms.arm_nl[a]))
        Ja = J[6 * a : 6 * a + 6, cols]
        N[cols, cols] = np.eye(Ja.shape[1]) - np.linalg.pinv(Ja) @ Ja
    return N


def test_the_posture_task_of_redundant_arms_changes_neither_the_object_nor_the_internal_wrenches():
    chain, x0 = _seven_chain()
    nq = chain.nq
    rng = np.random.default_rng(53)
    q_rest = x0[:nq] + rng.uniform(-0.5, 0.5, nq)
    kp_null, kd_null = rng.uniform(10.0, 30.0, nq), rng.uniform(3.0, 8.0, nq)
    for x, nu in _consistent_states(rng, chain, x0, 4):
        u, y_d = _random_law_inputs(rng, chain)
        tau0, _, qdd0 = sc.torque_for_command(chain, x, nu, u, y_d)
        tau, _, qdd = sc.torque_for_command(chain, x, nu, u, y_d, kp_null=kp_null, kd_null=kd_null, q_rest=q_rest)
        for torque in (tau0, tau):
            nudot, lam = ch.forward_dynamics(chain, x, nu, torque)
            assert relative_error(nudot[nq:], u) < EXACT
            assert relative_error(_internal(chain, x, lam), y_d) < EXACT
        # the posture changes the joint accelerations by the projection of its own, and only in the null space
        q, qd = x[:nq], nu[:nq]
        posture = kp_null * (q_rest - q) - kd_null * qd
        N = _null_projector(chain, q)
        # numpy's SVD pseudo-inverse against the Cholesky solve of J J^T (observed 4e-15)
        assert relative_error(qdd - qdd0, N @ posture) < 1e-10
        assert np.linalg.norm(N @ posture) > 0.3 * np.linalg.norm(posture)  # not a vacuous check (observed 0.7-0.8)
        # at rest it pulls the joints towards q_rest: (q_rest - q) . Kp N (q_rest - q) > 0 for every Kp > 0 diagonal
        x_rest, nu_rest = ch.projected(chain, x, np.zeros(chain.nv))
        _, _, a0 = sc.torque_for_command(chain, x_rest, nu_rest, u, y_d)
        _, _, a1 = sc.torque_for_command(chain, x_rest, nu_rest, u, y_d, kp_null=kp_null, kd_null=kd_null,
                                         q_rest=q_rest)
        e = q_rest - x_rest[:nq]
        for a in range(2):
            cols = slice(7 * a, 7 * a + 7)
            assert e[cols] @ (a1 - a0)[cols] > 0.0


def test_the_law_refuses_an_arm_with_fewer_than_six_joints():
    arms = [replace(arm, joints=arm.joints[:5], links=arm.links[:5]) for arm in _cc6_pair()]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.0, inertia=np.eye(3) * 0.01), [ch.GraspSpec()] * 2)
    with pytest.raises(ValueError, match="arm 0 has 5 joints"):
        sc.spatial_ct_settings(chain, spatial_trajectory([0, 0, 0]), kp_pos=1, kd_pos=1, kp_rot=1, kd_rot=1)


# --- closed loops -------------------------------------------------------------------------------------------------

H = 1e-3
"""Plant step (RK4) [s]."""
DURATION = 1.5
"""Closed-loop runs [s]."""
KP, KD = 400.0, 40.0
"""Object gains: critically damped at 20 rad/s [1/s^2, 1/s], well inside the 10 ms hold (w dt = 0.2)."""


def _consistent_velocity(chain, x, v, w):
    """nu with the object's twist (v, omega) and the joint rates that carry every grasp with it (J_a square)."""
    nq = chain.nq
    _, J, _ = grasp_terms(chain.arms, x[:nq], np.zeros(nq))
    _, R = ch.pose_of(chain, x)
    qd = np.zeros(nq)
    for a in range(chain.n_arms):
        cols = slice(int(chain.arms.arm_q0[a]), int(chain.arms.arm_q0[a] + chain.arms.arm_nl[a]))
        r = R @ chain.grasp_p[a]
        qd[cols] = np.linalg.solve(J[6 * a : 6 * a + 6, cols], np.r_[w, v + np.cross(w, r)])
    return np.r_[qd, v, w]


def _closed_loop(settings, x, nu, hold: int, sample_fn=None):
    """Run the law every ``hold`` plant steps, its torque held, for DURATION; returns the largest position error
    [m], orientation error [rad], weld residual |g| [-, m] and internal-wrench error |C^T lam - y_d| over the
    plant steps [N, N m]; sample_fn(x, nu) is called at every sample."""
    chain = settings.model
    ws, terms = ch.chain_workspace(chain), ch.chain_workspace(chain)
    state = sc.spatial_ct_state(settings)
    tau, nudot, lam = np.zeros(chain.nq), np.zeros(chain.nv), np.zeros(chain.nc)
    pos = rot = residual = internal = 0.0
    for k in range(int(round(DURATION / (hold * H)))):
        t = k * hold * H
        p_d, R_d, *_ = settings.traj.evaluate(t)
        p, R = ch.pose_of(chain, x)
        pos = max(pos, float(np.linalg.norm(p_d - p)))
        rot = max(rot, float(np.linalg.norm(Rotation.from_matrix(R_d @ R.T).as_rotvec())))
        if sample_fn is not None:
            sample_fn(x, nu)
        sc.step(settings, state, k, t, x, nu, lam, tau)
        for _ in range(hold):
            ch.kkt_accel(chain, x, nu, tau, terms, nudot, lam)
            residual = max(residual, float(np.max(np.abs(terms.g))))
            internal = max(internal, float(np.max(np.abs(_internal(chain, x, lam) - settings.y_d))))
            ch.rk4_step(chain, x, nu, tau, H, ws)
    return pos, rot, residual, internal


def test_the_closed_loop_tracks_a_turning_and_translating_object_and_holds_the_internal_wrenches():
    chain, x0 = _cc6_chain()
    p_s, R_s = ch.pose_of(chain, x0)
    # the trajectory starts at the chain's pose: p_d(0) = p_s, R_d(0) = R_s, moving
    sines = np.array([[[0.03, 2 * np.pi * 0.9, 0.4]], [[0.025, 2 * np.pi * 1.1, -0.7]], [[0.04, 2 * np.pi * 0.7, 1.1]]])
    angle = np.array([[0.2, 2 * np.pi * 0.8, 0.3]])
    axis = np.array([0.3, -0.5, 0.8])
    traj = spatial_trajectory(p_s - sines[:, 0, 0] * np.sin(sines[:, 0, 2]),
                              R_s @ _rot(axis, 0.2 * math.sin(0.3)).T, position_sines=sines, axis=axis,
                              angle_sines=angle)
    _, _, v, w, _, _ = traj.evaluate(0.0)
    nu0 = _consistent_velocity(chain, x0, v, w)
    y_d = np.array([4.0, -3.0, 2.0, 15.0, -6.0, 8.0])
    settings = sc.spatial_ct_settings(chain, traj, kp_pos=KP, kd_pos=KD, kp_rot=KP, kd_rot=KD, y_d=y_d)
    pos10, rot10, residual, internal10 = _closed_loop(settings, x0.copy(), nu0.copy(), 10)
    pos5, rot5, _, internal5 = _closed_loop(settings, x0.copy(), nu0.copy(), 5)
    # Holding the torque for dt makes the acceleration lag what the state needs by ~dt/2 times its rate of change
    # (the arms' joint rates reach 5 rad/s): a disturbance that the PD loop turns into an error ~ (dt/2) rate / kp,
    # first order in dt (observed at 10, 5, 2, 1 ms: 2.7e-4, 1.4e-4, 5.5e-5, 2.7e-5 m and 2.1e-3, 1.0e-3, 4.0e-4,
    # 2.0e-4 rad; about 1/kp over kp = 100 ... 900). Against amplitudes of 4 cm and 0.2 rad:
    assert pos10 < 5e-4 and rot10 < 4e-3
    assert 0.4 < pos5 / pos10 < 0.6 and 0.4 < rot5 / rot10 < 0.6  # first order in the hold
    # the same lag in the weld wrenches: observed 1.1 and 0.48 [N, N m] against |y_d| = 19; exact at the samples
    assert internal10 < 2.0 and 0.35 < internal5 / internal10 < 0.65
    assert residual < 1e-9  # Baumgarte only, no projection (observed 1.9e-11)


def test_the_posture_task_settles_the_self_motion_of_redundant_arms_holding_a_still_object():
    chain, x0 = _seven_chain()
    nq = chain.nq
    # the rest posture: 0.3 rad along each arm's self-motion away from the start, which the arms must reach
    N = _null_projector(chain, x0[:nq])
    rest = x0[:nq].copy()
    for a in range(2):
        cols = slice(7 * a, 7 * a + 7)
        n = np.linalg.eigh(N[cols, cols])[1][:, -1]  # the unit null direction (eigenvalue 1)
        rest[cols] += 0.3 * n
    p_s, R_s = ch.pose_of(chain, x0)
    settings = sc.spatial_ct_settings(chain, spatial_trajectory(p_s, R_s), kp_pos=KP, kd_pos=KD, kp_rot=KP,
                                      kd_rot=KD, y_d=np.array([2.0, -1.0, 3.0, 10.0, 4.0, -5.0]), kp_null=25.0,
                                      kd_null=10.0, q_rest=rest)
    gap = []  # |N (q_rest - q)| per sample: the posture error the null space can remove [rad]
    pos, rot, residual, internal = _closed_loop(
        settings, x0.copy(), np.zeros(chain.nv), 10,
        lambda x, nu: gap.append(float(np.linalg.norm(_null_projector(chain, x[:nq]) @ (rest - x[:nq])))))
    # critically damped at 5 rad/s, a linear second-order gap would keep (1 + 7.5) e^-7.5 = 5e-3 of its start after
    # 1.5 s (observed 0.42 -> 1.3e-3: 3e-3)
    assert gap[0] > 0.4 and gap[-1] < 0.02 * gap[0]
    # the object stays where it is while the arms swing through their null spaces at up to 0.4 rad/s: only the
    # hold's lag moves it (observed 3.6e-5 m, 2.6e-4 rad, |C^T lam - y_d| 0.10, |g| 1e-12)
    assert pos < 1e-4 and rot < 1e-3 and residual < 1e-9 and internal < 0.5


# --- no allocation ------------------------------------------------------------------------------------------------


def test_the_step_compiles_without_reference_counting():
    """A loop kernel counts no references and may not allocate (closedchain._jit.loop_kernel): the step compiles
    into one, and gives there the torque it gives from Python."""
    if _jit.JIT_DISABLED:
        pytest.skip("the JIT is disabled")
    chain, x0 = _cc6_chain()
    p_s, R_s = ch.pose_of(chain, x0)
    settings = sc.spatial_ct_settings(chain, spatial_trajectory(p_s, R_s, **_SINES), kp_pos=KP, kd_pos=KD,
                                      kp_rot=KP, kd_rot=KD, y_d=np.arange(1.0, 7.0))
    expected, got = np.empty(chain.nq), np.empty(chain.nq)
    nu = np.random.default_rng(3).uniform(-0.5, 0.5, chain.nv)
    sc.step(settings, sc.spatial_ct_state(settings), 2, 0.37, x0, nu, np.zeros(chain.nc), expected)
    _steps_in_a_loop(settings, sc.spatial_ct_state(settings), x0, nu, np.zeros(chain.nc), got)
    assert np.array_equal(got, expected)


@_jit.loop_kernel
def _steps_in_a_loop(settings, state, x, nu, lam, tau):
    for _ in range(3):
        sc.step(settings, state, 2, 0.37, x, nu, lam, tau)
