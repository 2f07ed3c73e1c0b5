"""The spatial chain exported to MuJoCo (closedchain.spatial.mjcf, closedchain.spatial.mujoco_plant): physical facts.

MuJoCo is an independent engine: it builds its own mass matrix, bias forces, weld Jacobians and their Jdot v from
the exported bodies, and integrates with its own RK4. Its welds are soft: at one instant its weld rows reach
J qacc = a_ref - R f (R = (1 - d)/d A_ii, d = 0.9999, f the weld forces), where ours reach A nudot = c exactly. The
tests therefore check

* the exported model itself: total mass, M, h and every grasp frame equal ours;
* the state maps: qpos = x bit for bit, qvel [omega in object axes] against MuJoCo's own body and site velocities;
* one ``mj_forward`` at consistent random states: MuJoCo's weld rows are ours up to an invertible row map W
  (J_mj = W A), its reference acceleration is ours (a_ref = W c: MuJoCo's Jdot v is our Adot nu), and its nudot and
  weld wrenches are exactly our KKT solution with its soft right-hand side W^-1 (a_ref - R f);
* against :func:`kkt_accel` itself: the part of nudot along the constraint manifold agrees exactly (softness acts
  only across it), and the rest is bounded by MuJoCo's softness R f;
* a passive 0.5 s run: the state stays within a bound set by the weld compliance (it shrinks as the time
  constant squared), and the weld wrenches agree along it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from physics_models import relative_error, rotation_z
from test_spatial_arm import random_arm

from closedchain.spatial import build_arms, frames_at, grasp_terms, load_urdf, robots
from closedchain.spatial import chain as ch
from closedchain.spatial import mjcf
from closedchain.spatial.mujoco_plant import SpatialMujocoPlant

CC6 = robots.path("cc6")
GRAVITY = np.array([0.4, -0.3, -9.79])
"""Tilted, so that no axis is special [m/s^2]."""
OBJECT_INERTIA = np.array([[0.021, 0.0012, -0.0018], [0.0012, 0.017, 0.0009], [-0.0018, 0.0009, 0.026]])
"""A box-like inertia with products of inertia [kg m^2]."""
ENGINE_RTOL = 1e-10
"""Exact double-precision computations of the same quantities by two engines (observed <= 1e-14)."""


def _rotation_x(t):
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)], [0.0, math.sin(t), math.cos(t)]])


def _cc6_chain():
    """Two cc6 arms 0.9 m apart (the left one's base tilted), a 1.3 kg box welded between their tools, and a
    configuration that closes the chain."""
    left = replace(load_urdf(CC6, "base_link", "tool0"), name="left", base_position=[-0.45, 0.05, 0.02],
                   base_rotation=_rotation_x(0.08))
    right = replace(load_urdf(CC6, "base_link", "tool0"), name="right", base_position=[0.45, -0.03, 0.0],
                    base_rotation=rotation_z(math.pi - 0.1))
    arms = build_arms([left, right], GRAVITY)
    q = np.r_[-0.3, 0.55, 1.25, -0.25, 0.3, 0.15, -0.4, 0.62, 1.15, 0.3, -0.2, 0.45]
    f = frames_at(arms, q)
    p_WO = 0.5 * (f.p_WG[0] + f.p_WG[1]) + np.array([-0.01, 0.02, 0.025])
    R_WO = rotation_z(-0.2) @ f.R_WG[0]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(2)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.3, inertia=OBJECT_INERTIA), grasps, GRAVITY)
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


def _random_arm_chain():
    """One random arm (prismatic and revolute joints, turned frames) holding an object: for the exporter's checks."""
    rng = np.random.default_rng(41)
    arms = build_arms([random_arm(rng)], GRAVITY)
    q = rng.uniform(-1.0, 1.0, arms.nq)
    f = frames_at(arms, q)
    R_WO = rotation_z(0.7) @ _rotation_x(0.4)
    p_WO = f.p_WG[0] + np.array([0.05, -0.12, 0.08])
    grasp = ch.GraspSpec(rotation=R_WO.T @ f.R_WG[0], position=R_WO.T @ (f.p_WG[0] - p_WO))
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=0.8, inertia=OBJECT_INERTIA), [grasp], GRAVITY)
    return chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)]


def _consistent_states(rng, chain, x0, count, speed=1.0):
    """Random (x, nu) on the constraint manifold near x0: joints moved by up to 0.15 rad, then projected."""
    out = []
    for _ in range(count):
        x = x0.copy()
        x[: chain.nq] += rng.uniform(-0.15, 0.15, chain.nq)
        out.append(ch.projected(chain, x, rng.uniform(-speed, speed, chain.nv)))
    return out


def _velocity_map(chain, x) -> np.ndarray:
    """T (nv, nv) with nu = T qvel (and nudot = T qacc): R_WO on the object's angular rows."""
    T = np.eye(chain.nv)
    T[chain.nq + 3 :, chain.nq + 3 :] = ch.pose_of(chain, x)[1]
    return T


# --- the exported model -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make", [_cc6_chain, _random_arm_chain], ids=["cc6-pair", "random-arm"])
def test_exported_model_has_the_chains_mass_dynamics_and_frames(make):
    chain, x0 = make()
    x0, _ = ch.projected(chain, x0, np.zeros(chain.nv))
    model = mujoco.MjModel.from_xml_string(mjcf.chain_mjcf(chain, x0))
    data = mujoco.MjData(model)
    arms = chain.arms
    assert model.nq == chain.nx and model.nv == chain.nv and model.neq == chain.n_arms
    assert mujoco.mj_getTotalmass(model) == pytest.approx(chain.obj_mass + arms.link_mass.sum(), rel=1e-14)
    assert [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(model.njnt)] == mjcf.joint_names(chain)
    mujoco.mj_resetDataKeyframe(model, data, 0)  # the keyframe x0
    assert np.array_equal(data.qpos, x0)
    rng = np.random.default_rng(51)
    for x, nu in _consistent_states(rng, chain, x0, 4):
        data.qpos[:] = mjcf.x_to_qpos(chain, x)
        data.qvel[:] = mjcf.nu_to_qvel(chain, x, nu)
        mujoco.mj_forward(model, data)
        ws = ch.chain_terms_at(chain, x, nu)
        T = _velocity_map(chain, x)
        M_mj = np.zeros((chain.nv, chain.nv))
        mujoco.mj_fullM(model, data, M_mj)
        # the same kinetic energy in both velocity layouts: M_mj = T^T M T, and forces map by T^T
        assert relative_error(M_mj, T.T @ ws.M @ T) < ENGINE_RTOL
        # our h holds the joint damping D qd; MuJoCo keeps it apart, as the passive force -D qd
        assert relative_error(data.qfrc_bias - data.qfrc_passive, T.T @ ws.h) < ENGINE_RTOL
        frames = frames_at(arms, x[: chain.nq])
        p_WO, R_WO = ch.pose_of(chain, x)
        for a in range(chain.n_arms):
            grasp = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"arm{a + 1}_grasp")
            held = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"object_grasp{a + 1}")
            assert relative_error(data.site_xpos[grasp], frames.p_WG[a]) < ENGINE_RTOL
            assert relative_error(data.site_xmat[grasp].reshape(3, 3), frames.R_WG[a]) < ENGINE_RTOL
            assert relative_error(data.site_xpos[held], p_WO + R_WO @ chain.grasp_p[a]) < ENGINE_RTOL
            assert relative_error(data.site_xmat[held].reshape(3, 3), R_WO @ chain.grasp_R[a]) < ENGINE_RTOL
        # the welds are at rest where ours hold: MuJoCo's residuals are rounding (ours are <= 1e-13 here)
        assert np.max(np.abs(data.efc_pos[: data.nefc])) < 1e-12


def test_state_maps_round_trip_and_give_mujocos_own_velocities():
    chain, x0 = _cc6_chain()
    model = mujoco.MjModel.from_xml_string(mjcf.chain_mjcf(chain, ch.projected(chain, x0, np.zeros(chain.nv))[0]))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(52)
    obj = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    for x, nu in _consistent_states(rng, chain, x0, 4):
        qpos = mjcf.x_to_qpos(chain, x)
        qvel = mjcf.nu_to_qvel(chain, x, nu)
        assert np.array_equal(mjcf.qpos_to_x(chain, qpos), x)  # the same numbers
        # back and forth through R_WO and R_WO^T: rounding of a rotation, a few ulp
        assert np.max(np.abs(mjcf.qvel_to_nu(chain, x, qvel) - nu)) <= 4 * np.finfo(float).eps * np.abs(nu).max()
        data.qpos[:] = qpos
        data.qvel[:] = qvel
        mujoco.mj_forward(model, data)
        # MuJoCo's own velocities (world axes, at each frame's origin, [angular; linear]) are ours: the object's
        # [omega; v], and each grasp frame's J qd
        twist = np.zeros(6)
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, obj, twist, 0)
        assert relative_error(twist, np.r_[nu[chain.nq + 3 :], nu[chain.nq : chain.nq + 3]]) < ENGINE_RTOL
        _, J, _ = grasp_terms(chain.arms, x[: chain.nq], nu[: chain.nq])
        for a in range(chain.n_arms):
            site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"arm{a + 1}_grasp")
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, site, twist, 0)
            assert relative_error(twist, J[6 * a : 6 * a + 6] @ nu[: chain.nq]) < ENGINE_RTOL


def test_the_exporter_refuses_a_configuration_that_does_not_close_the_chain():
    chain, x0 = _cc6_chain()
    x = x0.copy()
    x[0] += 0.01
    with pytest.raises(ValueError, match="x0 does not close the chain"):
        mjcf.chain_mjcf(chain, x)
    with pytest.raises(ValueError, match="x0 must have shape"):
        mjcf.chain_mjcf(chain, x0[:-1])


# --- one instant --------------------------------------------------------------------------------------------------


def _instant(plant, chain, x, nu, tau):
    """MuJoCo's nudot and lam at (x, nu, tau), with what its weld rows hold: W, a_ref and R f."""
    plant.reset(x, nu)
    nudot = plant.accelerations(tau)
    lam = plant.weld_wrenches()
    d = plant.data
    n = d.nefc
    J = d.efc_J[: n * chain.nv].reshape(n, chain.nv) @ np.linalg.inv(_velocity_map(chain, x))  # acting on nu
    return nudot, lam, J, d.efc_aref[:n].copy(), d.efc_R[:n] * d.efc_force[:n]


def _jdot_v(plant) -> np.ndarray:
    """MuJoCo's Jdot v of its weld rows, from a_ref = -B vel - K I pos - Jdot v (efc_KBIP holds K, B, I)."""
    d = plant.data
    n = d.nefc
    K, B, imp = np.asarray(d.efc_KBIP).reshape(-1, 4)[:n, :3].T
    return -d.efc_aref[:n] - B * d.efc_vel[:n] - K * imp * d.efc_pos[:n]


def _kkt(chain, x, nu, tau, c):
    """Our KKT solution (nudot, lam) at (x, nu, tau) for the acceleration constraint A nudot = c."""
    ws = ch.chain_terms_at(chain, x, nu)
    f = -ws.h.copy()
    f[: chain.nq] += tau
    ch.kkt_factor(chain, ws)
    nudot, lam = np.zeros(chain.nv), np.zeros(chain.nc)
    ch.kkt_solve(chain, ws, f, np.ascontiguousarray(c), nudot, lam)
    return nudot, lam


def test_one_forward_is_our_kkt_solve_with_mujocos_soft_weld():
    chain, x0 = _cc6_chain()
    plant = SpatialMujocoPlant(chain, ch.projected(chain, x0, np.zeros(chain.nv))[0])
    rng = np.random.default_rng(53)
    for x, nu in _consistent_states(rng, chain, x0, 5):
        tau = rng.uniform(-6.0, 6.0, chain.nq)
        nudot_mj, lam_mj, J, aref, Rf = _instant(plant, chain, x, nu, tau)
        ws = ch.chain_terms_at(chain, x, nu)
        # MuJoCo's weld rows are ours, reordered (position first), signed (arm minus object) and, for rotation,
        # turned into the object's axes and halved (quaternion rates): J = W A, W invertible
        W = J @ np.linalg.pinv(ws.A)
        assert np.max(np.abs(J - W @ ws.A)) < 1e-13  # observed 2e-15
        # its curvature term is ours: Jdot v = W Adot nu (on the manifold, where A nu = 0)
        assert np.max(np.abs(_jdot_v(plant) - W @ ws.adnu)) < 1e-12 * np.max(np.abs(ws.adnu))  # observed 3e-14
        # its answer is the KKT solution for the constraint it solves, A nudot = W^-1 (a_ref - R f)
        nudot, lam = _kkt(chain, x, nu, tau, np.linalg.solve(W, aref - Rf))
        assert relative_error(nudot_mj, nudot) < 1e-9  # observed 9e-13
        assert relative_error(lam_mj, lam) < 1e-9  # observed 2e-11
        # lam (read from the object's side of each weld) is all a weld does: on the arm's joints MuJoCo's weld
        # force is -J_a^T lam_a, the opposite wrench at the same point
        d = plant.data
        _, J_arms, _ = grasp_terms(chain.arms, x[: chain.nq], nu[: chain.nq])
        for a in range(chain.n_arms):
            rows = d.efc_id[: d.nefc] == a
            on_joints = (J[rows].T @ d.efc_force[: d.nefc][rows])[: chain.nq]
            expected = -J_arms[6 * a : 6 * a + 6].T @ lam_mj[6 * a : 6 * a + 6]
            assert relative_error(on_joints, expected) < 1e-9  # observed 8e-16


def test_kkt_accel_agrees_with_mujoco_within_its_weld_softness():
    chain, x0 = _cc6_chain()
    plant = SpatialMujocoPlant(chain, ch.projected(chain, x0, np.zeros(chain.nv))[0])
    rng = np.random.default_rng(54)
    worst = 0.0
    for x, nu in _consistent_states(rng, chain, x0, 5):
        tau = rng.uniform(-6.0, 6.0, chain.nq)
        nudot_mj, lam_mj, J, _, Rf = _instant(plant, chain, x, nu, tau)
        nudot, lam = ch.forward_dynamics(chain, x, nu, tau)
        ws = ch.chain_terms_at(chain, x, nu)
        A, M = ws.A, ws.M
        W = J @ np.linalg.pinv(A)
        MinvAT = np.linalg.solve(M, A.T)
        S = A @ MinvAT
        # along the manifold (the M-orthogonal complement of the weld forces' directions M^-1 A^T) the softness
        # does nothing: the tangent projections agree to rounding
        P = np.eye(chain.nv) - MinvAT @ np.linalg.solve(S, A)
        assert np.max(np.abs(P @ (nudot_mj - nudot))) < 1e-10 * np.max(np.abs(nudot))  # observed 4e-13
        # across it MuJoCo misses our constraint acceleration by W^-1 R f, so lam moves by S^-1 W^-1 R f and
        # nudot by M^-1 A^T S^-1 W^-1 R f: bounded by the norms of those maps times |R f| (observed up to 0.14
        # and 0.23 of the bounds)
        to_lam = np.linalg.solve(S, np.linalg.inv(W))
        assert np.linalg.norm(lam_mj - lam) <= np.linalg.norm(to_lam, 2) * np.linalg.norm(Rf) * (1 + 1e-9)
        bound = np.linalg.norm(MinvAT @ to_lam, 2) * np.linalg.norm(Rf)
        assert np.linalg.norm(nudot_mj - nudot) <= bound * (1 + 1e-9)
        worst = max(worst, relative_error(nudot_mj, nudot))
    # with diagexact and d = 0.9999 that softness is at most a few % of nudot here (observed 0.07-2 %); without
    # diagexact MuJoCo estimates the wrist rows' inertia from qpos0 and missed by up to 18 % at such states
    assert worst < 0.05


# --- a passive run ------------------------------------------------------------------------------------------------


RUN_STEPS = 500
"""0.5 s at our 1 ms step."""


@pytest.fixture(scope="module")
def passive_runs():
    """From one random consistent state, 0.5 s under gravity with zero torque: ours (RK4 at 1 ms and at 0.25 ms) and
    MuJoCo with its default welds (time constant 0.2 ms, steps 0.1 ms), with both halved, and with the steps
    alone halved; states and weld wrenches every 1 ms."""
    chain, x0 = _cc6_chain()
    rng = np.random.default_rng(55)
    x_start, nu_start = _consistent_states(rng, chain, x0, 1, speed=0.5)[0]
    tau = np.zeros(chain.nq)
    out = {}
    for key, h, substeps in (("ours", 1e-3, 1), ("ours_fine", 2.5e-4, 4)):
        x, nu = x_start.copy(), nu_start.copy()
        ws = ch.chain_workspace(chain)
        xs, nus, lams = [], [], []
        for _ in range(RUN_STEPS):
            for _ in range(substeps):
                ch.rk4_step(chain, x, nu, tau, h, ws)
            xs.append(x.copy())
            nus.append(nu.copy())
            lams.append(ch.forward_dynamics(chain, x, nu, tau)[1])
        out[key] = np.array(xs), np.array(nus), np.array(lams)
    for key, timestep, time_constant in (("mujoco", 1e-4, 2e-4), ("mujoco_stiffer", 5e-5, 1e-4),
                                         ("mujoco_finer", 5e-5, 2e-4)):
        plant = SpatialMujocoPlant(chain, x_start, timestep=timestep, solref=(time_constant, 1.0))
        plant.reset(x_start, nu_start)
        xs, nus, lams = [], [], []
        for _ in range(RUN_STEPS):
            plant.step(tau, round(1e-3 / timestep))
            x, nu = plant.state()
            xs.append(x)
            nus.append(nu)
            lams.append(plant.weld_wrenches())
        out[key] = np.array(xs), np.array(nus), np.array(lams)
    return out


def test_a_passive_run_stays_with_ours_within_the_weld_compliance(passive_runs):
    r = passive_runs
    x, nu, _ = r["ours"]
    x_fine, _, _ = r["ours_fine"]
    x_mj, nu_mj, _ = r["mujoco"]
    x_stiff, _, _ = r["mujoco_stiffer"]
    # the chain falls and the arms whip (up to 32 rad/s here); our 1 ms RK4 is within 2e-6 of its 0.25 ms run
    # (observed 4e-7 rad or m)
    assert np.max(np.abs(nu)) > 10.0
    assert np.max(np.abs(x - x_fine)) < 2e-6
    # MuJoCo's welds give way by about R f / k (k = 1/time constant^2) and the motion carries that on: over 0.5 s
    # it stays within 3e-5 rad or m of ours (observed 8e-6) and 3e-3 rad/s or m/s (observed 6e-4)
    assert np.max(np.abs(x_mj - x)) < 3e-5
    assert np.max(np.abs(nu_mj - nu)) < 3e-3
    # and that is the compliance: halving the time constant divides it by about 4 (observed 4.0)
    assert np.max(np.abs(x_stiff - x_fine)) < 0.4 * np.max(np.abs(x_mj - x_fine))


def test_weld_wrenches_agree_along_the_passive_run(passive_runs):
    r = passive_runs
    _, _, lam = r["ours"]
    _, _, lam_mj = r["mujoco"]
    _, _, lam_finer = r["mujoco_finer"]
    scale = np.max(np.abs(lam))
    # MuJoCo's springs take up the constraint acceleration its soft rows miss at one instant, so along a run its
    # weld wrenches follow the rigid ones; what is left is its RK4 error on the stiff weld mode: 5e-3 of the
    # largest wrench (1.5 kN, at a whip) at the default timestep / time constant = 0.5 (observed 2.5e-3) ...
    error = np.max(np.abs(lam_mj - lam))
    assert error < 5e-3 * scale
    # ... falling as (timestep / time constant)^4: 1/16 with half the timestep (observed 1/18)
    assert np.max(np.abs(lam_finer - lam)) < 0.15 * error


def test_the_plant_holds_the_torque_and_refuses_to_diverge():
    chain, x0 = _cc6_chain()
    x0, _ = ch.projected(chain, x0, np.zeros(chain.nv))
    tau = np.random.default_rng(56).uniform(-3.0, 3.0, chain.nq)
    once, steps = SpatialMujocoPlant(chain, x0), SpatialMujocoPlant(chain, x0)
    once.step(tau, 20)
    for _ in range(20):
        steps.step(tau, 1)
    assert all(np.array_equal(a, b) for a, b in zip(once.state(), steps.state()))
    assert np.abs(once.state()[1]).max() > 0.0
    # RK4 cannot follow a 0.2 ms weld at 20 ms steps (2 timestep / time constant = 200 > 2.8)
    coarse = SpatialMujocoPlant(chain, x0, timestep=0.02)
    with pytest.raises(FloatingPointError, match="MuJoCo diverged"):
        coarse.step(tau, 50)
