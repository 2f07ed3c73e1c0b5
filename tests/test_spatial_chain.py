"""The spatial closed chain (closedchain.spatial.chain): physical facts against independent computations.

* Pinocchio (test-time only; skipped where ``pin`` is not installed): two cc6 arms and a free-flyer object in
  one Pinocchio model, welded by CONTACT_6D constraints, solved by ``pinocchio.constraintDynamics``.
* Finite differences of the constraint function g along motions at constant velocity give A nu and Adot nu.
* A passive run (RK4 with our kernels) conserves energy and keeps the chain closed.
* The planar model: the spatial model of the planar ``weld-two-arm`` scenario moves like it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from physics_models import first_derivative, relative_error, rotation_z, second_derivative
from test_spatial_arm import random_arm

import closedchain
from closedchain import integrator
from closedchain import dynamics as planar_dynamics
from closedchain.spatial import ArmSpec, JointSpec, LinkSpec, build_arms, frames_at, load_urdf, robots
from closedchain.spatial import chain as ch

CC6 = robots.path("cc6")
EPS1 = 1e-4
"""Step of the first-derivative stencil [s along a velocity]."""
EPS2 = 1e-3
"""Step of the second-derivative stencil [s along a velocity]."""
FD_RTOL = 1e-7
"""Finite differences against analytic rates: the stencils' truncation (~eps^4) and rounding (~1e-16/eps^2)."""


def _d1(fn):
    return first_derivative(fn, EPS1)


def _d2(fn):
    return second_derivative(fn, EPS2)


# --- two cc6 arms facing each other across 0.8 m, holding a box ---------------------------------------------------

_QA = np.array([-0.35, 0.6, 1.2, -0.3, 0.2, 0.1])
_QB = np.array([-0.35, 0.55, 1.25, 0.2, -0.3, 0.4])
"""Joint angles at which the welds are defined: the grasp points are 0.44 m apart [rad]."""
OBJECT_INERTIA = np.array([[0.012, 0.001, -0.002], [0.001, 0.031, 0.0015], [-0.002, 0.0015, 0.036]])
"""A box-like inertia with products of inertia (no symmetry) [kg m^2]."""


def _cc6_pair(damping: bool = True) -> list[ArmSpec]:
    left = replace(load_urdf(CC6, "base_link", "tool0"), name="left", base_position=[-0.4, 0.0, 0.0])
    right = replace(load_urdf(CC6, "base_link", "tool0"), name="right", base_position=[0.4, 0.0, 0.0],
                    base_rotation=rotation_z(math.pi))
    if not damping:
        left, right = ([replace(arm, joints=[replace(j, damping=0.0) for j in arm.joints]) for arm in (left, right)])
    return [left, right]


def _cc6_chain(damping: bool = True, gravity=(0.0, 0.0, -9.81)):
    """The chain and a consistent configuration: the object is placed so that both welds hold at _QA, _QB."""
    arms = build_arms(_cc6_pair(damping), gravity)
    f = frames_at(arms, np.r_[_QA, _QB])
    p_WO = 0.5 * (f.p_WG[0] + f.p_WG[1]) + np.array([0.01, -0.02, 0.03])
    R_WO = rotation_z(0.3) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(2)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.5, inertia=OBJECT_INERTIA), grasps, gravity)
    return chain, np.r_[_QA, _QB, p_WO, ch.quaternion_of(R_WO)]


def _consistent_states(rng, chain, x0, count):
    """Random (x, nu) on the constraint manifold near x0: joints moved by up to 0.15 rad, then projected."""
    out = []
    for _ in range(count):
        x = x0.copy()
        x[: chain.nq] += rng.uniform(-0.15, 0.15, chain.nq)
        out.append(ch.projected(chain, x, rng.uniform(-1.0, 1.0, chain.nv)))
    return out


# --- Pinocchio ----------------------------------------------------------------------------------------------------


def _pinocchio_chain(pin, chain):
    """One Pinocchio model: the two arms (names prefixed), then a free-flyer object at its centre of mass."""
    text = CC6.read_text()
    model = pin.Model()
    for prefix, a in (("L_", 0), ("R_", 1)):
        arm = pin.buildModelFromXML(text.replace('name="', f'name="{prefix}').replace('link="', f'link="{prefix}'))
        placement = pin.SE3(chain.arms.arm_base_R[a], chain.arms.arm_base_p[a])
        model = pin.appendModel(model, arm, 0, placement)
    obj = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "object")
    model.appendBodyToJoint(obj, pin.Inertia(chain.obj_mass, np.zeros(3), chain.obj_inertia), pin.SE3.Identity())
    model.gravity = pin.Motion(chain.arms.gravity.copy(), np.zeros(3))
    constraints = []
    for a, prefix in enumerate(("L_", "R_")):
        frame = model.frames[model.getFrameId(prefix + "tool0")]
        constraints.append(pin.RigidConstraintModel(
            pin.ContactType.CONTACT_6D, model, frame.parentJoint, frame.placement, obj,
            pin.SE3(chain.grasp_R[a], chain.grasp_p[a]), pin.ReferenceFrame.LOCAL))
    return model, constraints


def test_closed_chain_accelerations_and_wrenches_equal_pinocchio():
    pin = pytest.importorskip("pinocchio")
    chain, x0 = _cc6_chain()
    model, cmodels = _pinocchio_chain(pin, chain)
    data = model.createData()
    cdatas = [c.createData() for c in cmodels]
    pin.initConstraintDynamics(model, data, cmodels, cdatas)
    prox = pin.ProximalSettings(1e-14, 1e-12, 20)
    nq = chain.nq
    rng = np.random.default_rng(7)
    for x, nu in _consistent_states(rng, chain, x0, 5):
        tau = rng.uniform(-8.0, 8.0, nq)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        p, R = ch.pose_of(chain, x)
        quat = x[nq + 3 :]
        q_pin = np.r_[x[:nq], p, quat[1:], quat[0]]  # Pinocchio's free flyer: (x, y, z, qx, qy, qz, qw)
        v_l, w_l = R.T @ nu[nq : nq + 3], R.T @ nu[nq + 3 :]  # its velocity is in the body frame
        v_pin = np.r_[nu[:nq], v_l, w_l]
        # Pinocchio has no joint friction: ours is D qd on the torque side
        ddq = pin.constraintDynamics(model, data, q_pin, v_pin, np.r_[tau - chain.arms.joint_damping * nu[:nq], np.zeros(6)],
                                     cmodels, cdatas, prox)
        # body-frame derivative of the body-frame velocity: a_l = R^T a_W - w_l x v_l, wdot_l = R^T wdot_W
        expected = np.r_[nudot[:nq], R.T @ nudot[nq : nq + 3] - np.cross(w_l, v_l), R.T @ nudot[nq + 3 :]]
        # 1e-8: Pinocchio's proximal solve at mu = 1e-12 (observed <= 5e-14)
        assert relative_error(ddq, expected) < 1e-8
        frames = frames_at(chain.arms, x[:nq])
        for a in range(2):
            # Pinocchio's force: on the arm's frame (joint 1), in that frame's axes, linear first; ours is the
            # wrench on the object at the same point (the frames coincide), world axes, angular first
            F = cdatas[a].contact_force if hasattr(cdatas[a], "contact_force") else data.contact_forces[a]
            Rg = frames.R_WG[a]
            ours = -np.r_[Rg.T @ lam[6 * a + 3 : 6 * a + 6], Rg.T @ lam[6 * a : 6 * a + 3]]
            assert relative_error(np.r_[F.linear, F.angular], ours) < 1e-8


def _three_arm_chain():
    """Three cc6 arms around a box (every weld meets the others only in the object's columns), at a state that
    closes the chain."""
    arms = []
    for k, angle in enumerate((0.0, 2.1, 4.2)):
        base = rotation_z(angle + math.pi)
        arms.append(replace(load_urdf(CC6, "base_link", "tool0"), name=f"arm{k}", base_rotation=base,
                            base_position=0.45 * np.array([math.cos(angle), math.sin(angle), 0.0])))
    arms = build_arms(arms, (0.3, -0.2, -9.8))
    q = np.r_[_QA, _QB, _QA[::-1] * 0.7 + 0.2]
    f = frames_at(arms, q)
    p_WO = f.p_WG.mean(axis=0) + np.array([0.02, -0.01, 0.01])
    R_WO = rotation_z(-0.4) @ f.R_WG[2]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(3)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=2.0, inertia=OBJECT_INERTIA), grasps, (0.3, -0.2, -9.8))
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


@pytest.mark.parametrize("make", [_cc6_chain, _three_arm_chain], ids=["two-arms", "three-arms"])
def test_the_block_kkt_solve_equals_a_dense_solve(make):
    """kkt_factor and kkt_solve skip the zero blocks of M and A; numpy's LU of the whole KKT matrix does not."""
    chain, x0 = make()
    rng = np.random.default_rng(12)
    for _ in range(3):
        x = x0.copy()
        x[: chain.nq] += rng.uniform(-0.1, 0.1, chain.nq)  # off the manifold too: g and A nu enter c
        x[chain.nq + 3 :] /= np.linalg.norm(x[chain.nq + 3 :])
        nu = rng.uniform(-1.0, 1.0, chain.nv)
        tau = rng.uniform(-5.0, 5.0, chain.nq)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        ws = ch.chain_terms_at(chain, x, nu)
        wb = chain.baumgarte
        K = np.block([[ws.M, -ws.A.T], [ws.A, np.zeros((chain.nc, chain.nc))]])
        rhs = np.r_[np.r_[tau, np.zeros(6)] - ws.h, -ws.adnu - 2 * wb * ws.vel - wb * wb * ws.g]
        dense = np.linalg.solve(K, rhs)
        # two factorisations of a system with condition ~400: rounding apart (observed 7e-14)
        assert relative_error(nudot, dense[: chain.nv]) < 1e-10
        assert relative_error(lam, dense[chain.nv :]) < 1e-10


def random_chain(rng, arms):
    """Random arms welded to a random box: grasps placed so that the welds hold at random joint angles q."""
    arms = build_arms(arms, rng.uniform(-1.0, 1.0, 3) + np.array([0.0, 0.0, -9.8]))
    q = rng.uniform(-1.5, 1.5, arms.nq)
    f = frames_at(arms, q)
    p_WO = f.p_WG.mean(axis=0) + rng.uniform(-0.05, 0.05, 3)
    R_WO = rotation_z(rng.uniform(-3.0, 3.0)) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO))
              for a in range(arms.n_arms)]
    box = np.diag(rng.uniform(0.01, 0.03, 3))
    box[0, 1] = box[1, 0] = 0.002
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=rng.uniform(0.5, 3.0), inertia=box), grasps, arms.gravity)
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


def _panda_arms(n_arms):
    from closedchain.spatial.urdf import robot_data_distribution, robot_data_path

    if robot_data_distribution() is None:
        pytest.skip("example-robot-data is not installed (pip install 'closedchain[robots]')")
    spec = load_urdf(robot_data_path("panda"), "panda_link0", "panda_hand")
    return [replace(spec, name=f"panda{a}", base_position=[0.9 * math.cos(2 * math.pi * a / n_arms),
                                                           0.9 * math.sin(2 * math.pi * a / n_arms), 0.0],
                    base_rotation=rotation_z(2 * math.pi * a / n_arms + math.pi)) for a in range(n_arms)]


CHAINS = {
    "1-arm-6dof": lambda rng: [random_arm(rng, "a", kinds=["revolute"] * 3 + ["prismatic"] + ["revolute"] * 2)],
    "2-arms-6dof": lambda rng: [random_arm(rng, f"a{a}", n=6) for a in range(2)],
    "2-arms-7dof": lambda rng: [random_arm(rng, f"a{a}", n=7) for a in range(2)],
    "3-arms-6-and-7dof": lambda rng: [random_arm(rng, f"a{a}", n=6 + a % 2) for a in range(3)],
    "4-arms-7dof": lambda rng: [random_arm(rng, f"a{a}", n=7) for a in range(4)],
    "2-pandas": lambda rng: _panda_arms(2),
    "3-pandas": lambda rng: _panda_arms(3),
}


@pytest.mark.parametrize("name", CHAINS)
def test_the_schur_complement_solve_equals_a_dense_solve_of_random_chains(name):
    """kkt_accel's solve (per-arm Cholesky factors, the object's block in closed form, the Schur complement
    A M^-1 A^T from them) against numpy's LU of the whole (nv + nc)^2 KKT matrix, at random states off the welds."""
    rng = np.random.default_rng(sum(map(ord, name)))
    chain, x0 = random_chain(rng, CHAINS[name](rng))
    for _ in range(3):
        x = x0.copy()
        x[: chain.nq] += rng.uniform(-0.2, 0.2, chain.nq)  # off the manifold: g and A nu enter c
        x[chain.nq + 3 :] /= np.linalg.norm(x[chain.nq + 3 :])
        nu = rng.uniform(-2.0, 2.0, chain.nv)
        tau = rng.uniform(-5.0, 5.0, chain.nq)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        ws = ch.chain_terms_at(chain, x, nu)
        wb = chain.baumgarte
        K = np.block([[ws.M, -ws.A.T], [ws.A, np.zeros((chain.nc, chain.nc))]])
        rhs = np.r_[np.r_[tau, np.zeros(6)] - ws.h, -ws.adnu - 2 * wb * ws.vel - wb * wb * ws.g]
        dense = np.linalg.solve(K, rhs)
        # both are backward stable: they differ by about cond(K) eps; K's condition here is 1e2 to 1e3
        # (observed differences below 1e-13)
        assert np.linalg.cond(K) < 1e4
        assert relative_error(nudot, dense[: chain.nv]) < 1e-12
        assert relative_error(lam, dense[chain.nv :]) < 1e-12


def test_rk4_steps_is_rk4_step_repeated():
    chain, x0 = _cc6_chain()
    (x, nu), = _consistent_states(np.random.default_rng(13), chain, x0, 1)
    tau = np.random.default_rng(14).uniform(-3.0, 3.0, chain.nq)
    ws = ch.chain_workspace(chain)
    x1, nu1 = x.copy(), nu.copy()
    for _ in range(7):
        ch.rk4_step(chain, x1, nu1, tau, 1e-3, ws)
    x7, nu7 = x.copy(), nu.copy()
    assert ch.rk4_steps(chain, x7, nu7, tau, 1e-3, 7, ws) > 0.0
    assert np.array_equal(x7, x1) and np.array_equal(nu7, nu1)


# --- finite differences -------------------------------------------------------------------------------------------


def _moved(chain, x, nu, t):
    out = np.empty(chain.nx)
    ch.integrate_pose(chain, x, nu, t, out)  # q + t qd, p + t v, exp(t omega) R: nudot = 0 along it
    return out


def test_constraint_jacobian_and_bias_match_finite_differences():
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(11)
    for x, nu_c in _consistent_states(rng, chain, x0, 3):
        nu = rng.uniform(-1.0, 1.0, chain.nv)  # any velocity: dg/dt = A nu at g = 0
        ws = ch.chain_terms_at(chain, x, nu)
        assert np.max(np.abs(ws.g)) < 1e-12
        rate = _d1(lambda t: ch.chain_terms_at(chain, _moved(chain, x, nu, t), nu).g)
        assert relative_error(rate, ws.A @ nu) < FD_RTOL
        # along a consistent motion (g = 0, A nu = 0, nudot = 0): d2g/dt2 = Adot nu, every row
        ws = ch.chain_terms_at(chain, x, nu_c)
        assert np.max(np.abs(ws.vel)) < 1e-12
        second = _d2(lambda t: ch.chain_terms_at(chain, _moved(chain, x, nu_c, t), nu_c).g)
        assert relative_error(second, ws.adnu) < FD_RTOL
        # Adot nu is the rate of the relative twist A nu at nudot = 0, at any velocity
        twist_rate = _d1(lambda t: ch.chain_terms_at(chain, _moved(chain, x, nu, t), nu).vel)
        assert relative_error(twist_rate, ch.chain_terms_at(chain, x, nu).adnu) < FD_RTOL
    # the position rows are exact away from the manifold too
    x = x0.copy()
    x[: chain.nq] += rng.uniform(-0.3, 0.3, chain.nq)
    nu = rng.uniform(-1.0, 1.0, chain.nv)
    ws = ch.chain_terms_at(chain, x, nu)
    pos = np.r_[3:6, 9:12]
    assert relative_error(_d1(lambda t: ch.chain_terms_at(chain, _moved(chain, x, nu, t), nu).g)[pos], (ws.A @ nu)[pos]) < FD_RTOL
    assert relative_error(_d2(lambda t: ch.chain_terms_at(chain, _moved(chain, x, nu, t), nu).g)[pos], ws.adnu[pos]) < FD_RTOL


def test_quaternion_rate_is_the_derivative_of_integrate_pose():
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(5)
    nu = rng.uniform(-2.0, 2.0, chain.nv)
    xdot = np.empty(chain.nx)
    ch.configuration_rate(chain, x0, nu, xdot)
    assert relative_error(_d1(lambda t: _moved(chain, x0, nu, t)), xdot) < FD_RTOL
    _, R0 = ch.pose_of(chain, x0)
    _, R1 = ch.pose_of(chain, _moved(chain, x0, nu, 0.7))
    w = 0.7 * nu[chain.nq + 3 :]
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    th = np.linalg.norm(w)
    expm = np.eye(3) + math.sin(th) / th * K + (1 - math.cos(th)) / th**2 * K @ K
    assert relative_error(R1, expm @ R0) < 1e-14  # world omega turns on the left


# --- a passive run ------------------------------------------------------------------------------------------------


def _passive_run(chain, x, nu, *, project: bool, h=1e-3, duration=5.0):
    """RK4 at h under zero torque for duration [s]; returns (x, nu, largest |E - E0|, largest kinetic energy,
    largest position residual after a step [m])."""
    ws = ch.chain_workspace(chain)
    tau = np.zeros(chain.nq)
    e0 = ch.energy(chain, x, nu)
    drift = kinetic = residual = 0.0
    for k in range(int(round(duration / h))):
        ch.rk4_step(chain, x, nu, tau, h, ws)
        if project:
            ch.project_state(chain, x, nu, 3, 1e-13, ws)
        residual = max(residual, float(np.max(np.abs(ws.g[3:6]))), float(np.max(np.abs(ws.g[9:12]))))
        if k % 50 == 49:
            drift = max(drift, abs(ch.energy(chain, x, nu) - e0))
            kinetic = max(kinetic, 0.5 * nu @ ch.chain_terms_at(chain, x, nu).M @ nu)
    return x, nu, drift, kinetic, residual


def test_a_passive_run_without_gravity_conserves_energy():
    chain, x0 = _cc6_chain(damping=False, gravity=(0.0, 0.0, 0.0))
    (x, nu), = _consistent_states(np.random.default_rng(3), chain, x0, 1)
    x, nu, drift, kinetic, _ = _passive_run(chain, x, nu, project=False)
    # RK4 at 1 ms with Baumgarte only: observed |dE| ~2e-10 of the kinetic energy, |g| ~3e-9 m
    assert drift < 1e-8 * kinetic
    assert np.max(np.abs(ch.chain_terms_at(chain, x, nu).g)) < 1e-7


def test_a_passive_fall_under_gravity_stays_closed_with_projection():
    chain, x0 = _cc6_chain(damping=False)
    (x, nu), = _consistent_states(np.random.default_rng(3), chain, x0, 1)
    x, nu, drift, kinetic, residual = _passive_run(chain, x, nu, project=True)
    assert residual < 1e-9  # [m], the projection after every step
    # the arms fall and whip (joint rates up to ~45 rad/s): RK4's error at 1 ms is then visible, observed
    # |dE| ~5e-6 of the largest kinetic energy (it falls ~8x with h = 0.5 ms)
    assert drift < 3e-4 * kinetic


def test_a_passive_fall_stays_on_the_welds_with_the_default_step():
    """The defaults (Baumgarte 20/s and a Newton correction after every RK4 step, no projection) keep max |g| under
    1e-9 m over a 5 s fall under gravity, where the arms whip at up to ~45 rad/s; without the correction the same
    fall drifts past that (observed 9.5e-9 m over 20 s in benchmarks/run.py)."""
    chain, x0 = _cc6_chain(damping=False)
    assert chain.weld_correction
    (x, nu), = _consistent_states(np.random.default_rng(3), chain, x0, 1)
    worst = {}
    for correct in (True, False):
        c = chain._replace(weld_correction=correct)
        xs, nus = x.copy(), nu.copy()
        ws, terms = ch.chain_workspace(c), ch.chain_workspace(c)
        tau = np.zeros(c.nq)
        res = 0.0
        for _ in range(5000):
            ch.rk4_step(c, xs, nus, tau, 1e-3, ws)
            ch.chain_terms(c, xs, nus, terms)
            res = max(res, float(np.max(np.abs(terms.g))))
        worst[correct] = res
    assert worst[True] < 1e-9  # [m or rad]
    assert worst[False] > 10 * worst[True]


# --- the planar model ---------------------------------------------------------------------------------------------


def _spatial_of_planar(model):
    """The planar weld scenario in 3-D: arms in the xy plane (z joint axes), a thin box, gravity in the plane.

    Two arms welded in 3-D with only z axes would be hyperstatic out of the plane (the object's z, roll and pitch
    meet six constraint rows: A loses rank 3). The second arm therefore gets a passive wrist after its last planar
    joint: a turn about x, a turn about y and a slide along z, all at the link's origin and at 0, its last link's
    mass shared equally by the four bodies with the centre of mass in the plane. The system is symmetric about the
    plane, so those joints keep zero acceleration and the planar motion is unchanged.
    """
    arms = []
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        joints, links = [], []
        for k in range(nl):
            x = 0.0 if k == 0 else float(model.link_len[q0 + k - 1])
            joints.append(JointSpec(name=f"j{k}", type="revolute", axis=[0, 0, 1], position=[x, 0, 0],
                                    damping=model.joint_damping[q0 + k]))
            m, izz, com = model.link_mass[q0 + k], model.link_inertia[q0 + k], [*model.link_com[q0 + k], 0.0]
            share = 4 if (a == 1 and k == nl - 1) else 1
            links.append(LinkSpec(name=f"l{k}", mass=m / share, com=com,
                                  inertia=np.diag([0.7 * izz, 0.6 * izz, izz]) / share))
        if a == 1:
            for name, kind, axis in (("wx", "revolute", [1, 0, 0]), ("wy", "revolute", [0, 1, 0]),
                                     ("sz", "prismatic", [0, 0, 1])):
                joints.append(JointSpec(name=name, type=kind, axis=axis))
                links.append(replace(links[-1], name="l" + name))
        arms.append(ArmSpec(name=f"arm{a}", joints=joints, links=links, base_rotation=rotation_z(model.arm_base_angle[a]),
                            base_position=[*model.arm_base[a], 0.0],
                            grasp_position=[*model.weld_tip[a], 0.0]))
    m = model.obj_mass
    izz = model.obj_inertia
    grasps = [ch.GraspSpec(rotation=rotation_z(model.weld_beta[a]), position=[*model.weld_r[a], 0.0])
              for a in range(model.n_arms)]
    # a thin plate in the xy plane: I_zz = I_xx + I_yy (the triangle inequality's limit), split 1 : 4 as 0.4 x 0.2
    return ch.build_chain(arms, ch.ObjectSpec(mass=m, inertia=np.diag([0.2 * izz, 0.8 * izz, izz])), grasps,
                          [*model.gravity, 0.0], baumgarte=model.baumgarte)


def _spatial_state(model, z, zd):
    nq = model.nq
    x = np.r_[z[:nq], 0.0, 0.0, 0.0, z[nq], z[nq + 1], 0.0, ch.quaternion_of(rotation_z(z[nq + 2]))]
    nu = np.r_[zd[:nq], 0.0, 0.0, 0.0, zd[nq], zd[nq + 1], 0.0, 0.0, 0.0, zd[nq + 2]]
    return x, nu


def test_the_planar_weld_scenario_in_3d_has_the_planar_dynamics():
    system = closedchain.compile_scenario(closedchain.load_scenario("weld-two-arm"))
    model = system.model
    chain = _spatial_of_planar(model)
    nq = model.nq
    rng = np.random.default_rng(17)
    states = [(system.z0.copy(), system.zd0.copy())]
    for _ in range(4):
        z = system.z0 + np.r_[rng.uniform(-0.1, 0.1, model.nz)]
        zd = rng.uniform(-1.0, 1.0, model.nz)
        integrator.project_state(model, z, zd, 50, 1e-14)
        states.append((z, zd))
    for z, zd in states:
        tau = rng.uniform(-20.0, 20.0, nq)
        zdd, lam_p = planar_dynamics.forward_dynamics(model, z, zd, tau)
        x, nu = _spatial_state(model, z, zd)
        assert np.max(np.abs(ch.chain_terms_at(chain, x, nu).g)) < 1e-12
        nudot, lam = ch.forward_dynamics(chain, x, nu, np.r_[tau, 0.0, 0.0, 0.0])
        expected = np.r_[zdd[:nq], 0.0, 0.0, 0.0, zdd[nq], zdd[nq + 1], 0.0, 0.0, 0.0, zdd[nq + 2]]
        assert relative_error(nudot, expected) < 1e-9  # the planar and spatial solves round differently (observed ~1e-14)
        # planar weld rows (f_x, f_y, n_z) on the object at the grasp point; in 3-D [n; f] at the same point
        lam_3d = np.concatenate([[0, 0, lam_p[3 * a + 2], lam_p[3 * a], lam_p[3 * a + 1], 0] for a in range(2)])
        assert relative_error(lam, lam_3d) < 1e-9


# --- internal wrenches --------------------------------------------------------------------------------------------


def test_internal_wrenches_are_the_null_space_of_the_grasp_map():
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(23)
    (x, nu), = _consistent_states(rng, chain, x0, 1)
    G = ch.grasp_map(chain, x)
    C = ch.internal_wrench_basis(chain, x)
    assert C.shape == (12, 6)
    assert np.max(np.abs(G @ C)) < 1e-14 and np.max(np.abs(C.T @ C - np.eye(6))) < 1e-14
    # the grasp map is the object columns of A^T: the net wrench on the object, [moment at the com; force]
    ws = ch.chain_terms_at(chain, x, nu)
    lam = rng.normal(size=12)
    net = ws.A[:, chain.nq :].T @ lam  # [force; moment] in the object's velocity order (v, omega)
    assert relative_error(G @ lam, np.r_[net[3:], net[:3]]) < 1e-14
    # a squeeze between the grasps is internal: equal and opposite forces along the line joining them
    p, R = ch.pose_of(chain, x)
    e = R @ (chain.grasp_p[1] - chain.grasp_p[0])
    squeeze = np.r_[0, 0, 0, e, 0, 0, 0, -e]
    assert np.max(np.abs(G @ squeeze)) < 1e-14
    assert relative_error(C @ (C.T @ squeeze), squeeze) < 1e-13


# --- validation ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("change", "words"), [
    (dict(obj=dict(mass=-1.0, inertia=np.eye(3))), ["object", "mass"]),
    (dict(obj=dict(mass=1.0, inertia=np.diag([1.0, 1.0, 3.0]))), ["object", "triangle"]),
    (dict(obj=dict(mass=1.0, inertia=np.eye(3), colour="red")), ["object", "colour"]),
    (dict(grasps=[dict(rotation=2 * np.eye(3)), dict()]), ["grasp 0", "rotation"]),
    (dict(grasps=[dict(position=[0, np.nan, 0]), dict()]), ["grasp 0", "position", "finite"]),
    (dict(grasps=[dict()]), ["grasps", "one entry per arm"]),
    (dict(baumgarte=-1.0), ["baumgarte"]),
    (dict(gravity=[0, 0]), ["gravity"]),
])
def test_build_chain_refuses_invalid_data_and_names_it(change, words):
    args = dict(arms=_cc6_pair(), obj=dict(mass=1.0, inertia=np.eye(3) * 0.01), grasps=[dict(), dict()],
                gravity=[0, 0, -9.81], baumgarte=10.0)
    args.update(change)
    with pytest.raises(ValueError) as err:
        ch.build_chain(args["arms"], args["obj"], args["grasps"], args["gravity"], baumgarte=args["baumgarte"])
    for word in words:
        assert word in str(err.value)
