"""Physics facts of the spatial arms (closedchain.spatial): data, URDF loader, kinematics and dynamics.

Independent engines:
* Pinocchio (test-time only; skipped where ``pin`` is not installed) and MuJoCo read the same URDF files as our
  loader; M, h, the grasp frame, its Jacobian and Jdot qd must agree at random states, for cc6 and for random
  arms with prismatic and continuous joints, random placements, axes, masses, centres of mass and inertias, and
  fixed links (mid-chain and in branches) that our loader merges, Pinocchio merges by its own code and MuJoCo
  (``fusestatic="false"``) keeps as separate welded bodies.
* The planar closedchain model: a spatial arm that moves in a plane gives the planar M and h.
Independent facts: the Jacobian and Jdot qd against finite differences of the forward kinematics; h against
Lagrange's equations with M and the potential energy differentiated numerically; the power balance
d(KE)/dt = qd^T (tau - g - D qd) (that is, qd^T (Mdot - 2C) qd = 0); M qdd + h = rnea(q, qd, qdd) (composite
rigid bodies against Newton-Euler); an analytic merge of two half boxes across a fixed joint.

Tolerances. The engine comparisons are exact double-precision computations of sums of some tens of O(1) terms;
they agree to ~1e-15 relative (observed at most 1.1e-14, for Jdot qd), and the bound 1e-10 of the norm is the one asked of
the layer. Finite differences use the fourth-order stencils (first derivative: (-f(2e) + 8 f(e) - 8 f(-e) +
f(-2e)) / 12e, e = 1e-4, error ~1e-12 of the scale; second derivative: (-f(2e) + 16 f(e) - 30 f(0) +
16 f(-e) - f(-2e)) / 12e^2, e = 1e-3, rounding ~1e-10 of the scale); they are compared to 1e-7 of the scale.
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path

import mujoco
import numpy as np
import pytest
from physics_models import (
    arm_states,
    assert_arm_equals_pinocchio,
    first_derivative,
    random_general_model,
    random_state,
    relative_error,
    rotation_z,
    second_derivative,
)

from closedchain import kinematics, spatial
from closedchain.spatial import (
    ArmSpec,
    JointSpec,
    LinkSpec,
    UrdfError,
    build_arms,
    grasp_terms,
    inverse_dynamics,
    load_urdf,
    mass_and_bias,
    robots,
    rpy_matrix,
)

ENGINE_RTOL = 1e-10
"""Agreement with Pinocchio, MuJoCo and the planar model, relative to the compared quantity's norm (see above)."""
FD_RTOL = 1e-7
"""Finite differences against analytic derivatives, relative to the compared quantity's scale (see above)."""
EPS1 = 1e-4
"""Step of the first-derivative stencil [rad, m, or s along a velocity]."""
EPS2 = 1e-3
"""Step of the second-derivative stencil [s along a velocity]."""


def _d1(fn):
    return first_derivative(fn, EPS1)


def _d2(fn):
    return second_derivative(fn, EPS2)


CC6 = robots.path("cc6")
GRAVITY = np.array([0.9, -1.3, -9.6])
"""A tilted gravity vector for the random arms [m/s^2] (no symmetry)."""


# --- helpers ------------------------------------------------------------------------------------------------------


def _vee_skew(A):
    """The vector w of the skew-symmetric part of A, [w]x = (A - A^T) / 2."""
    S = 0.5 * (A - A.T)
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _random_rotation(rng) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def _random_inertia(rng, mass) -> np.ndarray:
    """A valid rotational inertia: a solid box of random sides 3-30 cm, turned arbitrarily [kg m^2]."""
    a, b, c = rng.uniform(0.03, 0.3, 3)
    Q = _random_rotation(rng)
    return Q @ np.diag(mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])) @ Q.T


def _random_unit(rng) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_arm(rng, name="random", n=None, kinds=None) -> ArmSpec:
    """4-7 joints, about a third prismatic, everything random: placements, axes, masses 0.3-3 kg, centres of mass
    within 15 cm, box inertias of 3-30 cm turned arbitrarily, damping, base and grasp frames.

    At least one prismatic joint follows a revolute one, so that its Coriolis term 2 omega x z qd is not zero.
    """
    if kinds is None:
        n = int(rng.integers(4, 8)) if n is None else n
        kinds = ["prismatic" if rng.uniform() < 0.33 else "revolute" for _ in range(n)]
        j = int(rng.integers(1, n))
        kinds[j - 1 : j + 1] = ["revolute", "prismatic"]
    n = len(kinds)
    joints, links = [], []
    for k in range(n):
        joints.append(JointSpec(name=f"j{k}", type=kinds[k], axis=_random_unit(rng), rotation=_random_rotation(rng),
                                position=rng.uniform(-0.3, 0.3, 3), lower=-2.5, upper=2.5,
                                damping=rng.uniform(0.05, 0.5)))
        mass = rng.uniform(0.3, 3.0)
        links.append(LinkSpec(name=f"l{k}", mass=mass, com=rng.uniform(-0.15, 0.15, 3),
                              inertia=_random_inertia(rng, mass)))
    return ArmSpec(name=name, joints=joints, links=links, base_rotation=_random_rotation(rng),
                   base_position=rng.uniform(-1, 1, 3), grasp_rotation=_random_rotation(rng),
                   grasp_position=rng.uniform(-0.2, 0.2, 3))


def _rpy_of(R) -> tuple[float, float, float]:
    """Roll, pitch, yaw with R = Rz(yaw) Ry(pitch) Rx(roll) (away from pitch = +-pi/2)."""
    assert abs(R[2, 0]) < 0.9999
    return math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]), math.atan2(R[1, 0], R[0, 0])


def _f(x) -> str:
    """A number as URDF text that reads back exactly (17 significant digits)."""
    return repr(float(x))


def _origin(R, p) -> str:
    return '<origin xyz="{} {} {}" rpy="{} {} {}"/>'.format(*(_f(v) for v in (*p, *_rpy_of(R))))


def _inertial(rng, mass, com, inertia) -> str:
    """An <inertial> whose frame is turned by a random rotation Q (so the loader must turn the inertia back)."""
    Q = _random_rotation(rng)
    I = Q.T @ np.asarray(inertia) @ Q
    return (f"<inertial>{_origin(Q, com)}<mass value=\"{_f(mass)}\"/><inertia ixx=\"{_f(I[0, 0])}\" ixy=\"{_f(I[0, 1])}\" "
            f"ixz=\"{_f(I[0, 2])}\" iyy=\"{_f(I[1, 1])}\" iyz=\"{_f(I[1, 2])}\" izz=\"{_f(I[2, 2])}\"/></inertial>")


def _random_inertial(rng, mass) -> str:
    return _inertial(rng, mass, rng.uniform(-0.1, 0.1, 3), _random_inertia(rng, mass))


def _inverse(R, p):
    return R.T, -R.T @ p


def arm_urdf(spec: ArmSpec, rng, *, extras: bool, mujoco_compiler: bool = True) -> str:
    """The arm as URDF: link 'ground' (the world), a fixed joint to the base, the chain, a fixed joint to 'tip'.

    Revolute joints alternate between ``revolute`` and ``continuous``. With ``extras``, mid-chain fixed links with
    mass (the next joint's origin moved to keep the kinematics) and fixed branches with mass, a massless frame
    and a branch of a branch hang on the links: the dynamics change, and each engine must merge them its own way.
    """
    out = ['<?xml version="1.0" encoding="UTF-8"?>', f'<robot name="{spec.name}">']
    if mujoco_compiler:
        out.append('<mujoco><compiler discardvisual="true" fusestatic="false"/></mujoco>')
    out.append('<link name="ground"/><link name="base"/>')
    out.append(f'<joint name="mount" type="fixed"><parent link="ground"/><child link="base"/>'
               f'{_origin(np.asarray(spec.base_rotation), np.asarray(spec.base_position))}</joint>')
    parent = "base"
    n = len(spec.joints)
    for k, (joint, link) in enumerate(zip(spec.joints, spec.links, strict=True)):
        R, p = np.asarray(joint.rotation), np.asarray(joint.position)
        if extras and k > 0 and rng.uniform() < 0.6:  # a massive link fixed between the previous link and joint k
            Rm, pm = _random_rotation(rng), rng.uniform(-0.1, 0.1, 3)
            mass = rng.uniform(0.1, 1.0)
            out.append(f'<joint name="mid{k}" type="fixed"><parent link="{parent}"/><child link="mid{k}_link"/>'
                       f'{_origin(Rm, pm)}</joint>')
            out.append(f'<link name="mid{k}_link">{_random_inertial(rng, mass)}</link>')
            Ri, pi = _inverse(Rm, pm)
            R, p = Ri @ R, Ri @ p + pi
            parent = f"mid{k}_link"
        kind = joint.type if joint.type == "prismatic" else ("continuous" if k % 2 else "revolute")
        limit = '<limit lower="-2.5" upper="2.5" effort="10" velocity="3"/>' if kind != "continuous" else ""
        out.append(f'<joint name="{joint.name}" type="{kind}"><parent link="{parent}"/><child link="{link.name}"/>'
                   f'{_origin(R, p)}<axis xyz="{" ".join(_f(v) for v in joint.axis)}"/>{limit}'
                   f'<dynamics damping="{_f(joint.damping)}"/></joint>')
        out.append(f'<link name="{link.name}">{_inertial(rng, link.mass, link.com, link.inertia)}</link>')
        if extras and rng.uniform() < 0.5:  # a fixed branch with mass, a branch of it, and a massless frame
            mass = rng.uniform(0.1, 1.0)
            out.append(f'<joint name="br{k}" type="fixed"><parent link="{link.name}"/><child link="br{k}_link"/>'
                       f'{_origin(_random_rotation(rng), rng.uniform(-0.2, 0.2, 3))}</joint>')
            out.append(f'<link name="br{k}_link">{_random_inertial(rng, mass)}</link>')
            out.append(f'<joint name="brbr{k}" type="fixed"><parent link="br{k}_link"/><child link="brbr{k}_link"/>'
                       f'{_origin(_random_rotation(rng), rng.uniform(-0.2, 0.2, 3))}</joint>')
            out.append(f'<link name="brbr{k}_link">{_random_inertial(rng, 0.2)}</link>')
            out.append(f'<joint name="frame{k}" type="fixed"><parent link="{link.name}"/><child link="frame{k}"/>'
                       f'{_origin(_random_rotation(rng), rng.uniform(-0.2, 0.2, 3))}</joint><link name="frame{k}"/>')
        parent = link.name
    out.append(f'<joint name="grasp" type="fixed"><parent link="{parent}"/><child link="tip"/>'
               f'{_origin(np.asarray(spec.grasp_rotation), np.asarray(spec.grasp_position))}</joint><link name="tip"/>')
    out.append("</robot>")
    assert n == len(spec.links)
    return "\n".join(out)


def _cc6_with_mujoco_compiler(tmp_path: Path) -> Path:
    text = CC6.read_text().replace('<robot name="cc6">', '<robot name="cc6">\n<mujoco><compiler '
                                   'discardvisual="true" fusestatic="false"/></mujoco>')
    path = tmp_path / "cc6_mujoco.urdf"
    path.write_text(text)
    return path


def _cases(tmp_path):
    """(name, URDF path, our arms from it, gravity): cc6 and random arms with and without extra fixed links."""
    cases = [("cc6", CC6, build_arms([load_urdf(CC6, "base_link", "tool0")]), np.array([0.0, 0.0, -9.81]))]
    for seed, extras in ((21, False), (22, True), (23, True), (24, True)):
        rng = np.random.default_rng(seed)
        path = tmp_path / f"random{seed}.urdf"
        path.write_text(arm_urdf(random_arm(rng), rng, extras=extras))
        cases.append((f"random{seed}", path, build_arms([load_urdf(path, "ground", "tip")], GRAVITY), GRAVITY))
    return cases


# --- Pinocchio ----------------------------------------------------------------------------------------------------


def test_mass_matrix_bias_and_grasp_terms_equal_pinocchio(tmp_path):
    pin = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(31)
    for name, path, arms, gravity in _cases(tmp_path):
        model = pin.buildModelFromUrdf(str(path))
        assert_arm_equals_pinocchio(pin, model, arms, gravity, "tool0" if name == "cc6" else "tip",
                                    arm_states(rng, arms), ENGINE_RTOL, name)


# --- MuJoCo -------------------------------------------------------------------------------------------------------


def test_mass_matrix_bias_and_grasp_frame_equal_mujoco(tmp_path):
    rng = np.random.default_rng(32)
    cases = _cases(tmp_path)
    cases[0] = ("cc6", _cc6_with_mujoco_compiler(tmp_path), cases[0][2], cases[0][3])
    for name, path, arms, gravity in cases:
        model = mujoco.MjModel.from_xml_path(str(path))
        model.opt.gravity[:] = gravity
        data = mujoco.MjData(model)
        assert model.nv == arms.nq == model.nq, name
        tip = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "tool0" if name == "cc6" else "tip")
        for q, qd, _ in arm_states(rng, arms):
            data.qpos[:] = q
            data.qvel[:] = qd
            mujoco.mj_forward(model, data)
            M_mj = np.zeros((arms.nq, arms.nq))
            mujoco.mj_fullM(model, data, M_mj)
            M, h = mass_and_bias(arms, q, qd)
            assert relative_error(M, M_mj) < ENGINE_RTOL, name
            # MuJoCo keeps joint damping out of qfrc_bias: it is the passive force -D qd
            assert relative_error(h, data.qfrc_bias - data.qfrc_passive) < ENGINE_RTOL, name
            assert relative_error(data.qfrc_passive, -arms.joint_damping * qd) < ENGINE_RTOL, name
            frames, _, _ = grasp_terms(arms, q, qd)
            assert relative_error(frames.p_WG[0], data.xpos[tip]) < ENGINE_RTOL, name
            assert relative_error(frames.R_WG[0], data.xmat[tip].reshape(3, 3)) < ENGINE_RTOL, name


# --- the data built directly equals the data read from URDF -------------------------------------------------------


def test_an_arm_built_in_python_equals_its_urdf(tmp_path):
    """Placements survive the rpy round trip, inertials their turned frames, the base the fixed mount joint."""
    rng = np.random.default_rng(33)
    spec = random_arm(rng)
    path = tmp_path / "plain.urdf"
    path.write_text(arm_urdf(spec, rng, extras=False))
    direct = build_arms([spec], GRAVITY)
    loaded = build_arms([load_urdf(path, "ground", "tip")], GRAVITY)
    as_dicts = build_arms([asdict(spec)], GRAVITY)
    for q, qd, qdd in arm_states(rng, direct, 3):
        M, h = mass_and_bias(direct, q, qd)
        M_u, h_u = mass_and_bias(loaded, q, qd)
        # rpy written with 17 digits and read back: round-off of a few 1e-16
        assert relative_error(M_u, M) < 1e-13 and relative_error(h_u, h) < 1e-13
        M_d, h_d = mass_and_bias(as_dicts, q, qd)
        assert np.array_equal(M_d, M) and np.array_equal(h_d, h)
        f, J, jd = grasp_terms(direct, q, qd)
        f_u, J_u, jd_u = grasp_terms(loaded, q, qd)
        assert relative_error(f_u.p_WG, f.p_WG) < 1e-13 and relative_error(J_u, J) < 1e-13 and relative_error(jd_u, jd) < 1e-13


def test_rpy_is_fixed_axis_roll_pitch_yaw():
    def rx(t):
        return np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])

    def ry(t):
        return np.array([[math.cos(t), 0, math.sin(t)], [0, 1, 0], [-math.sin(t), 0, math.cos(t)]])

    def rz(t):
        return np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])

    r, p, y = 0.3, -0.7, 1.9
    np.testing.assert_allclose(rpy_matrix((r, p, y)), rz(y) @ ry(p) @ rx(r), rtol=0, atol=1e-15)
    # yaw alone turns x towards y (counter-clockwise about z)
    np.testing.assert_allclose(rpy_matrix((0, 0, math.pi / 2)) @ [1, 0, 0], [0, 1, 0], atol=1e-16)


# --- finite differences and energy ----------------------------------------------------------------------------------


def _fd_arms():
    rng = np.random.default_rng(34)
    cc6 = build_arms([load_urdf(CC6, "base_link", "tool0")])
    kinds = ["prismatic", "revolute", "prismatic", "revolute", "revolute", "prismatic"]
    return [("cc6", cc6), ("random", build_arms([random_arm(rng, kinds=kinds)], GRAVITY))]


@pytest.mark.parametrize(("name", "arms"), _fd_arms())
def test_grasp_jacobian_and_jdot_qd_match_finite_differences(name, arms):
    rng = np.random.default_rng(35)
    q, qd = rng.uniform(-2.5, 2.5, arms.nq), rng.uniform(-2.0, 2.0, arms.nq)
    frames, J, jdqd = grasp_terms(arms, q, qd)
    R = frames.R_WG[0]

    def pose(x):
        f = spatial.frames_at(arms, x)
        return f.R_WG[0].copy(), f.p_WG[0].copy()

    fd = np.empty((6, arms.nq))
    for i in range(arms.nq):
        e = np.eye(arms.nq)[i]
        fd[:3, i] = _vee_skew(_d1(lambda t, e=e: pose(q + t * e)[0]) @ R.T)  # omega: [w]x = dR/dq R^T
        fd[3:, i] = _d1(lambda t, e=e: pose(q + t * e)[1])
    assert np.max(np.abs(J - fd)) < FD_RTOL * max(1.0, np.max(np.abs(J)))
    # along q + t qd (qdd = 0): the point's second derivative, and the skew part of R'' R^T = [alpha]x + [w]x^2 ...
    # whose skew part is [alpha]x since [w]x^2 is symmetric
    acc = np.concatenate([_vee_skew(_d2(lambda t: pose(q + t * qd)[0]) @ R.T), _d2(lambda t: pose(q + t * qd)[1])])
    assert np.max(np.abs(jdqd - acc)) < FD_RTOL * max(1.0, np.max(np.abs(qd))) ** 2


def _potential(arms, q):
    f = spatial.frames_at(arms, q)
    com = f.p_WL + np.einsum("kij,kj->ki", f.R_WL, arms.link_com)
    return -float(np.sum(arms.link_mass * (com @ arms.gravity)))


@pytest.mark.parametrize(("name", "arms"), _fd_arms())
def test_bias_obeys_lagranges_equations(name, arms):
    """h = Mdot qd - 1/2 d/dq (qd^T M qd) + dV/dq + D qd, with M and V differentiated numerically."""
    rng = np.random.default_rng(36)
    q, qd = rng.uniform(-2.5, 2.5, arms.nq), rng.uniform(-2.0, 2.0, arms.nq)
    _, h = mass_and_bias(arms, q, qd)
    Mdot = _d1(lambda t: mass_and_bias(arms, q + t * qd, qd)[0])
    grad_ke = np.array([_d1(lambda t, e=e: qd @ mass_and_bias(arms, q + t * e, qd)[0] @ qd) / 2 for e in np.eye(arms.nq)])
    grad_v = np.array([_d1(lambda t, e=e: _potential(arms, q + t * e)) for e in np.eye(arms.nq)])
    expected = Mdot @ qd - grad_ke + grad_v + arms.joint_damping * qd
    assert np.max(np.abs(h - expected)) < FD_RTOL * max(1.0, np.max(np.abs(h)))
    # gravity alone: h(q, 0) = dV/dq
    assert np.max(np.abs(mass_and_bias(arms, q, 0 * qd)[1] - grad_v)) < FD_RTOL * max(1.0, np.max(np.abs(grad_v)))


@pytest.mark.parametrize(("name", "arms"), _fd_arms())
def test_kinetic_energy_changes_by_the_power_of_the_non_conservative_forces(name, arms):
    """Along the motion qdd = M^-1 (tau - h): d/dt (qd^T M qd / 2) = qd^T (tau - g - D qd), with Mdot by finite
    differences; equivalently qd^T (Mdot - 2 C) qd = 0."""
    rng = np.random.default_rng(37)
    for _ in range(3):
        q, qd, tau = rng.uniform(-2.5, 2.5, arms.nq), rng.uniform(-2.0, 2.0, arms.nq), rng.uniform(-5, 5, arms.nq)
        M, h = mass_and_bias(arms, q, qd)
        g = mass_and_bias(arms, q, np.zeros(arms.nq))[1]
        qdd = np.linalg.solve(M, tau - h)
        Mdot = _d1(lambda t: mass_and_bias(arms, q + t * qd, qd)[0])
        power = qd @ M @ qdd + 0.5 * qd @ Mdot @ qd
        expected = qd @ (tau - g - arms.joint_damping * qd)
        assert abs(power - expected) < FD_RTOL * max(1.0, abs(qd @ tau), abs(qd @ g))


@pytest.mark.parametrize(("name", "arms"), _fd_arms())
def test_mass_matrix_is_spd_and_newton_euler_equals_composite_bodies(name, arms):
    rng = np.random.default_rng(38)
    for q, qd, qdd in arm_states(rng, arms, 3):
        M, h = mass_and_bias(arms, q, qd)
        assert np.array_equal(M, M.T)  # written symmetric
        assert np.linalg.eigvalsh(M)[0] > 0.0
        # two algorithms, one equation of motion: round-off of O(10) sums
        assert relative_error(M @ qdd + h, inverse_dynamics(arms, q, qd, qdd)) < 1e-13


def test_several_arms_are_independent_blocks():
    rng = np.random.default_rng(39)
    one, two = load_urdf(CC6, "base_link", "tool0"), random_arm(rng, "other")
    one = replace(one, base_position=[0.4, -0.2, 0.1], base_rotation=rpy_matrix((0.1, 0.2, 2.0)))
    both = build_arms([one, two], GRAVITY)
    a1, a2 = build_arms([one], GRAVITY), build_arms([two], GRAVITY)
    q, qd = rng.uniform(-2, 2, both.nq), rng.uniform(-2, 2, both.nq)
    n1 = a1.nq
    M, h = mass_and_bias(both, q, qd)
    M1, h1 = mass_and_bias(a1, q[:n1], qd[:n1])
    M2, h2 = mass_and_bias(a2, q[n1:], qd[n1:])
    assert np.array_equal(M[:n1, :n1], M1) and np.array_equal(M[n1:, n1:], M2) and np.all(M[:n1, n1:] == 0.0)
    assert np.array_equal(h, np.concatenate([h1, h2]))
    f, J, jd = grasp_terms(both, q, qd)
    _, J1, jd1 = grasp_terms(a1, q[:n1], qd[:n1])
    _, J2, jd2 = grasp_terms(a2, q[n1:], qd[n1:])
    assert np.array_equal(J[:6, :n1], J1) and np.array_equal(J[6:, n1:], J2)
    assert np.all(J[:6, n1:] == 0.0) and np.all(J[6:, :n1] == 0.0)
    assert np.array_equal(jd, np.concatenate([jd1, jd2]))


# --- the planar model -----------------------------------------------------------------------------------------------


def _spatial_from_planar(model, rng) -> list[ArmSpec]:
    """Each planar arm as a spatial one: z axes, link k's frame at P_k with x along the link.

    The placements also get random offsets along z and every link random products of inertia about z's
    perpendiculars (I_xz, I_yz) and a centre of mass off the plane: none of them may change the planar motion.
    """
    arms = []
    for a in range(model.n_arms):
        q0, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        joints, links = [], []
        for k in range(nl):
            x = 0.0 if k == 0 else float(model.link_len[q0 + k - 1])
            joints.append(JointSpec(name=f"j{k}", type="revolute", axis=[0.0, 0.0, 1.0],
                                    position=[x, 0.0, rng.uniform(-0.2, 0.2)], damping=model.joint_damping[q0 + k]))
            inertia = _random_inertia(rng, 1.0)
            inertia *= model.link_inertia[q0 + k] / inertia[2, 2]
            links.append(LinkSpec(name=f"l{k}", mass=model.link_mass[q0 + k], inertia=inertia,
                                  com=[*model.link_com[q0 + k], rng.uniform(-0.1, 0.1)]))
        arms.append(ArmSpec(name=f"arm{a}", joints=joints, links=links, base_rotation=rotation_z(model.arm_base_angle[a]),
                            base_position=[*model.arm_base[a], rng.uniform(-0.5, 0.5)]))
    return arms


@pytest.mark.parametrize("seed", [41, 42, 43])
def test_an_arm_moving_in_a_plane_has_the_planar_models_dynamics(seed):
    rng = np.random.default_rng(seed)
    planar = random_general_model(rng)
    arms = build_arms(_spatial_from_planar(planar, rng), gravity=[*planar.gravity, 0.0])
    for _ in range(3):
        z, zd = random_state(rng, planar)
        M_p, h_p = np.empty((planar.nz, planar.nz)), np.empty(planar.nz)
        kinematics.mass_and_bias(planar, z, zd, M_p, h_p)
        nq = planar.nq
        M, h = mass_and_bias(arms, z[:nq], zd[:nq])
        # the planar model's own M and h agree with Newton-Euler to 1e-12 (tests/test_kinematics.py): the same here
        assert relative_error(M, M_p[:nq, :nq]) < 1e-12 and relative_error(h, h_p[:nq]) < 1e-12


# --- the URDF loader: merging fixed links ---------------------------------------------------------------------------

_HALF_BOX = (0.3, 0.08, 0.05)  # a, b, c: the link is a box 2a x b x c [m], 2 kg, made of two halves a x b x c


def _two_joint_urdf(split: bool) -> str:
    """A 2-joint arm whose second link is a 2a x b x c box; ``split`` builds it of two halves across a fixed joint.

    Split: the link frame holds the +x half (centre (a/2, 0, 0)); a fixed joint places a frame at (-a/2, 0, 0)
    turned +90 deg about z, holding the other half (its sides a, b then lie along that frame's y, x), and the
    next joint's origin is written in that frame: (0.1, -0.2, 0.05) turned -90 deg, which is
    (-a/2 + 0.2, 0.1, 0.05) unturned in the link frame.
    """
    a, b, c = _HALF_BOX
    m = 1.0

    def box(mass, x, y, z):
        return (f'<inertia ixx="{mass * (y * y + z * z) / 12!r}" ixy="0" ixz="0" iyy="{mass * (x * x + z * z) / 12!r}" '
                f'iyz="0" izz="{mass * (x * x + y * y) / 12!r}"/>')

    head = ('<?xml version="1.0"?><robot name="box"><link name="base"/>'
            '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.2" '
            'rpy="0.3 0 0"/><axis xyz="0 0 1"/></joint>'
            '<link name="l1"><inertial><origin xyz="0.1 0.02 0"/><mass value="1.5"/>'
            '<inertia ixx="0.01" ixy="0.001" ixz="0" iyy="0.02" iyz="0" izz="0.025"/></inertial></link>'
            '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/>'
            '<axis xyz="0 1 0"/></joint>')
    tail = ('<link name="l3"><inertial><origin xyz="0.05 0 0.02"/><mass value="0.7"/>'
            '<inertia ixx="0.002" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.004"/></inertial></link>'
            '<joint name="tool" type="fixed"><parent link="l3"/><child link="tip"/><origin xyz="0.1 0 0"/></joint>'
            '<link name="tip"/></robot>')
    if split:
        body = (f'<link name="l2"><inertial><origin xyz="{a / 2!r} 0 0"/><mass value="{m!r}"/>{box(m, a, b, c)}'
                f'</inertial></link><joint name="half" type="fixed"><parent link="l2"/><child link="l2_half"/>'
                f'<origin xyz="{-a / 2!r} 0 0" rpy="0 0 {math.pi / 2!r}"/></joint>'
                f'<link name="l2_half"><inertial><mass value="{m!r}"/>{box(m, b, a, c)}</inertial></link>'
                f'<joint name="j3" type="continuous"><parent link="l2_half"/><child link="l3"/>'
                f'<origin xyz="0.1 -0.2 0.05" rpy="0 0 {-math.pi / 2!r}"/><axis xyz="0 0 1"/></joint>')
    else:
        body = (f'<link name="l2"><inertial><origin xyz="0 0 0"/><mass value="{2 * m!r}"/>{box(2 * m, 2 * a, b, c)}'
                f'</inertial></link><joint name="j3" type="continuous"><parent link="l2"/><child link="l3"/>'
                f'<origin xyz="{-a / 2 + 0.2!r} 0.1 0.05"/><axis xyz="0 0 1"/></joint>')
    return head + body + tail


def test_a_fixed_joint_mid_chain_merges_like_the_whole_body(tmp_path):
    split, whole = tmp_path / "split.urdf", tmp_path / "whole.urdf"
    split.write_text(_two_joint_urdf(True))
    whole.write_text(_two_joint_urdf(False))
    a_split = build_arms([load_urdf(split, "base", "tip")], GRAVITY)
    a_whole = build_arms([load_urdf(whole, "base", "tip")], GRAVITY)
    # the merged body is the whole box: 2 kg at the frame origin, 2m/12 diag(b^2 + c^2, 4a^2 + c^2, 4a^2 + b^2)
    np.testing.assert_allclose(a_split.link_mass, a_whole.link_mass, rtol=1e-15)
    np.testing.assert_allclose(a_split.link_com, a_whole.link_com, atol=1e-16)
    np.testing.assert_allclose(a_split.link_inertia, a_whole.link_inertia, rtol=0, atol=1e-16)
    rng = np.random.default_rng(44)
    for q, qd, _ in arm_states(rng, a_whole, 3):
        M_s, h_s = mass_and_bias(a_split, q, qd)
        M_w, h_w = mass_and_bias(a_whole, q, qd)
        # pi/2 turns and back: cos(pi/2) ~ 6e-17 left in the composed placements
        assert relative_error(M_s, M_w) < 1e-13 and relative_error(h_s, h_w) < 1e-13
        assert relative_error(grasp_terms(a_split, q, qd)[0].p_WG, grasp_terms(a_whole, q, qd)[0].p_WG) < 1e-13


def test_what_hangs_off_the_base_is_left_out(tmp_path):
    """A second arm on the base link (a movable branch on the side that does not move) changes nothing."""
    text = _two_joint_urdf(False)
    other = ('<joint name="other_arm" type="revolute"><parent link="base"/><child link="other"/><axis xyz="1 0 0"/>'
             '</joint><link name="other"><inertial><mass value="3"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" '
             'iyz="0" izz="0.1"/></inertial></link></robot>')
    plain, with_other = tmp_path / "plain.urdf", tmp_path / "other.urdf"
    plain.write_text(text)
    with_other.write_text(text.replace("</robot>", other))
    a, b = (build_arms([load_urdf(p, "base", "tip")]) for p in (plain, with_other))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True) if isinstance(x, np.ndarray))


# --- the URDF loader: refusals --------------------------------------------------------------------------------------

_SMALL = """<?xml version="1.0" encoding="UTF-8"?>
<robot name="small">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>
  <link name="l1"><inertial><origin xyz="0 0 0.1"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3"/></joint>
  <link name="l2"><inertial><origin xyz="0 0 0.1"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <joint name="j3" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0 0 0.2"/></joint>
  <link name="tip"/>
  <link name="island"/>
</robot>
"""
_J2 = '<joint name="j2" type="revolute">'
_L2_INERTIA = '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>\n  <joint name="j3"'


def _l2_inertia(values: str) -> tuple[str, str]:
    return _L2_INERTIA, f'<inertia {values}/></inertial></link>\n  <joint name="j3"'


REFUSALS = [
    # (id, (old, new) replacements, base, tip, words the message must contain)
    ("mimic", [(_J2, _J2 + '<mimic joint="j1"/>')], "base", "tip", ["joint 'j2'", "mimic"]),
    ("floating", [(_J2, _J2.replace("revolute", "floating"))], "base", "tip",
     ["joint 'j2'", "'floating'", "revolute, continuous, prismatic or fixed"]),
    ("planar", [(_J2, _J2.replace("revolute", "planar"))], "base", "tip", ["joint 'j2'", "'planar'", "prismatic"]),
    ("not-reached", [], "l2", "l1", ["link 'l1'", "not below link 'l2'", "does not reach"]),
    ("island", [], "base", "island", ["link 'island'", "does not reach"]),
    ("no-inertial", [('<link name="l2"><inertial>', '<link name="l2"><unused>'),
                     ('</inertial></link>\n  <joint name="j3"', '</unused></link>\n  <joint name="j3"')],
     "base", "tip", ["link 'l2'", "has no <inertial>"]),
    ("not-positive-definite", [_l2_inertia('ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="-0.005"')],
     "base", "tip", ["link 'l2'", "positive definite", "<inertia>"]),
    ("triangle", [_l2_inertia('ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"')], "base", "tip",
     ["link 'l2'", "triangle inequality"]),
    ("inertia-entry-missing", [_l2_inertia('ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0"')],
     "base", "tip", ["link 'l2'", "izz"]),
    ("massless", [('<mass value="1.0"/>\n    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/>'
                   '</inertial></link>\n  <joint name="j3"', '<mass value="0"/>\n    <inertia ixx="0.01" ixy="0" '
                   'ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>\n  <joint name="j3"')],
     "base", "tip", ["link 'l2'", "mass"]),
    ("unknown-base", [], "nowhere", "tip", ["link 'nowhere'", "does not exist", "'l1'"]),
    ("unknown-tip", [], "base", "wrist_3", ["link 'wrist_3'", "does not exist"]),
    ("movable-branch", [("<link name=\"island\"/>", '<joint name="finger" type="prismatic"><parent link="l2"/>'
                         '<child link="island"/><axis xyz="1 0 0"/></joint><link name="island"/>')],
     "base", "tip", ["joint 'finger'", "branches off", "link 'l2'", "only fixed joints"]),
    ("coulomb-friction", [(_J2, _J2 + '<dynamics damping="0.1" friction="0.5"/>')], "base", "tip",
     ["joint 'j2'", "friction", "damping"]),
    ("zero-axis", [('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>')], "base", "tip", ["joint 'j2'", "axis"]),
    ("bad-number", [('<origin xyz="0 0 0.3"/>', '<origin xyz="0 zero 0.3"/>')], "base", "tip",
     ["joint 'j2'", "xyz", "3 number"]),
    ("limits-reversed", [('<axis xyz="0 1 0"/><limit lower="-3" upper="3"/>', '<axis xyz="0 1 0"/><limit lower="3" '
                          'upper="-3"/>')], "base", "tip", ["joint 'j2'", "lower must not exceed upper"]),
    ("only-fixed", [], "l2", "tip", ["link 'tip'", "no revolute, continuous or prismatic joint"]),
]


@pytest.mark.parametrize(("replacements", "base", "tip", "words"), [pytest.param(*r[1:], id=r[0]) for r in REFUSALS])
def test_the_loader_refuses_and_names_the_element(tmp_path, replacements, base, tip, words):
    text = _SMALL
    for old, new in replacements:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    with pytest.raises(UrdfError) as info:
        load_urdf(path, base, tip)
    message = str(info.value)
    assert str(path) in message
    for word in words:
        assert word in message, (word, message)


def test_the_small_urdf_itself_loads(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(_SMALL)
    spec = load_urdf(path, "base", "tip")
    assert [j.name for j in spec.joints] == ["j1", "j2"] and [ln.name for ln in spec.links] == ["l1", "l2"]
    np.testing.assert_allclose(spec.grasp_position, [0, 0, 0.2])


@pytest.mark.parametrize(("content", "words"), [
    (b"<robot name='x'><link name='a'></robot>", ["not valid XML", "line 1"]),
    (b"<?xml version='1.0' encoding='UTF-8'?><robot name='x'><!-- caf\xe9 --><link name='a'/></robot>",
     ["not UTF-8"]),
    (b"<model name='x'/>", ["<model>", "<robot>"]),
])
def test_the_loader_refuses_files_that_are_not_urdf(tmp_path, content, words):
    path = tmp_path / "bad.urdf"
    path.write_bytes(content)
    with pytest.raises(UrdfError) as info:
        load_urdf(path, "a", "a")
    assert str(path) in str(info.value) and all(w in str(info.value) for w in words), str(info.value)


# --- building arms from Python data: validation ---------------------------------------------------------------------


def _valid_spec() -> ArmSpec:
    return random_arm(np.random.default_rng(45), "left", n=3)


def _with_joint(**changes):
    spec = _valid_spec()
    joints = list(spec.joints)
    joints[1] = replace(joints[1], **changes)
    return replace(spec, joints=joints)


def _with_link(**changes):
    spec = _valid_spec()
    links = list(spec.links)
    links[1] = replace(links[1], **changes)
    return replace(spec, links=links)


BUILD_ERRORS = [
    ("axis-not-unit", lambda: _with_joint(axis=[0.0, 0.0, 2.0]), ["arm 'left'", "joint 'j1'", "axis", "unit"]),
    ("axis-nan", lambda: _with_joint(axis=[0.0, math.nan, 1.0]), ["joint 'j1'", "axis", "finite"]),
    ("not-a-rotation", lambda: _with_joint(rotation=np.diag([1.0, 1.0, -1.0])), ["joint 'j1'", "rotation"]),
    ("joint-type", lambda: _with_joint(type="spherical"), ["joint 'j1'", "type", "prismatic", "revolute"]),
    ("limits", lambda: _with_joint(lower=1.0, upper=-1.0), ["joint 'j1'", "lower <= upper"]),
    ("damping", lambda: _with_joint(damping=-0.1), ["joint 'j1'", "damping"]),
    ("mass", lambda: _with_link(mass=0.0), ["arm 'left'", "link 'l1'", "mass", "positive"]),
    ("asymmetric", lambda: _with_link(inertia=[[0.1, 0.01, 0], [0, 0.1, 0], [0, 0, 0.1]]), ["link 'l1'", "symmetric"]),
    ("indefinite", lambda: _with_link(inertia=np.diag([0.1, 0.1, -0.01])), ["link 'l1'", "positive definite"]),
    ("triangle", lambda: _with_link(inertia=np.diag([0.1, 0.1, 0.3])), ["link 'l1'", "triangle"]),
    ("com-shape", lambda: _with_link(com=[0.1, 0.2]), ["link 'l1'", "com", "shape"]),
    ("base", lambda: replace(_valid_spec(), base_rotation=2 * np.eye(3)), ["arm 'left'", "base_rotation"]),
    ("grasp", lambda: replace(_valid_spec(), grasp_position=[0, 0, math.inf]), ["arm 'left'", "grasp_position"]),
    ("counts", lambda: replace(_valid_spec(), links=_valid_spec().links[:2]), ["arm 'left'", "3 joints and 2 links"]),
    ("dict-key", lambda: {"name": "left", "joints": [], "links": [], "base": 1}, ["arm 'left'", "unknown", "'base'"]),
    ("joint-dict-key", lambda: {"name": "left", "joints": [{"name": "a", "type": "revolute", "axis": [0, 0, 1],
                                                            "offset": 0}], "links": []},
     ["arm 'left', joint 0", "'offset'"]),
]


@pytest.mark.parametrize(("make", "words"), [pytest.param(*e[1:], id=e[0]) for e in BUILD_ERRORS])
def test_build_arms_refuses_invalid_data_and_names_it(make, words):
    with pytest.raises(ValueError) as info:
        build_arms([make()])
    for word in words:
        assert word in str(info.value), (word, str(info.value))


def test_build_arms_refuses_duplicate_names_and_bad_gravity():
    with pytest.raises(ValueError, match="unique"):
        build_arms([_valid_spec(), _valid_spec()])
    with pytest.raises(ValueError, match="gravity"):
        build_arms([_valid_spec()], gravity=[0.0, math.nan, -9.81])


# --- the shipped robot ----------------------------------------------------------------------------------------------


def test_cc6_is_shipped_and_is_what_its_readme_says():
    assert robots.names() == ["cc6"] and CC6.is_file()
    assert "MIT" in (CC6.parent / "README.md").read_text()
    with pytest.raises(ValueError, match="cc6"):
        robots.path("ur5")
    arms = build_arms([load_urdf(CC6, "base_link", "tool0")])
    assert arms.nq == 6 and np.all(arms.joint_type == spatial.REVOLUTE)
    # moving links 0.5-4 kg, the flange (0.25 kg) merged into wrist_3
    np.testing.assert_allclose(arms.link_mass, [3.2, 4.0, 2.2, 1.1, 1.1, 0.75])
    # stretched out horizontally (shoulder lift a quarter turn), the tool is about 0.8 m from the pan axis
    frames = spatial.frames_at(arms, np.array([0.0, math.pi / 2, 0, 0, 0, 0]))
    assert 0.75 < np.hypot(*frames.p_WG[0, :2]) < 0.85


def test_the_package_does_not_import_pinocchio():
    root = Path(spatial.__file__).parents[1]
    for path in root.rglob("*.py"):
        text = path.read_text()
        assert "import pinocchio" not in text and "from pinocchio" not in text, path
