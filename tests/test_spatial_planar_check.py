"""The spatial model of the paper's arms moving in a plane reproduces the planar model's trajectory to 1e-9.

``spatial-planar-check`` is the planar ``weld-two-arm`` system built as a spatial chain (docs/spatial.md, "The planar
check"): the same links, bases, grasps and box in the world's vertical x-z plane, each arm on a three-joint mount
(rail, pan, tilt) that comes before its planar joints. Two independent computations meet here: the planar model's
KKT dynamics (``closedchain.dynamics``, angles and planar vectors) and the spatial chain's
(``closedchain.spatial.chain``: Newton-Euler and composite-body terms of 6-joint arms, a free body with a
quaternion, 6-row welds). Under the same
joint torques from the same state, with RK4 at the same step, they must give the same motion:

* the planar run's torques (its computed-torque controller, held per control interval) replayed on the spatial
  plant, zero on the mounts, give the planar joint angles, object pose and velocities to 1e-9, and the planar weld
  forces as the in-plane part of the spatial weld wrenches;
* the mounts and the object's out-of-plane pose and twist stay at 0 to 1e-12: the chain is symmetric about the
  plane, so nothing drives them;
* the check can fail: 1 % more mass on one link moves the motion by far more than its tolerance.

The scenario gives its arms inline, as joint-placement tables: the same numbers written as a URDF build the same arms,
the scenario runs and reruns from its folder on the command line, and bad rows are refused by name.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError
from test_spatial_cli import _invoke

from closedchain import builtin_names, compile_scenario, load_scenario
from closedchain.sim import run_system
from closedchain.spatial import build_arms, load_urdf
from closedchain.spatial import chain as ch
from closedchain.spatial.run import simulate_spatial
from closedchain.spatial.scenario import SpatialArm, inline_arm

PLANAR, SPATIAL = "weld-two-arm", "spatial-planar-check"
MOUNT = 3
"""Mount joints (rail, pan, tilt) before each arm's planar joints."""
STATE_TOL = 1e-9
"""Planar against spatial states [rad, m, rad/s, m/s]: both are RK4 at 1 ms of one motion in different coordinates
(angle against quaternion, planar against 6-row welds), so they differ by RK4's O(h^4) error terms and rounding."""
PLANE_TOL = 1e-12
"""Out-of-plane coordinates [m, rad, m/s, rad/s]: the chain is symmetric about the plane, so nothing drives them.
With the plane along world axes every out-of-plane term is an exact zero (observed: exactly 0). The bound leaves room
for rounding, which the passive mounts would amplify: a 1e-12 rad/s tilt rate at the start grows to 1.5e-10 in 1.5 s."""


E = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""The planar frame (x, y, normal) in the world: x along x, y up along z, the normal along -y (the scenario's plane)."""


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _in_world(v2) -> np.ndarray:
    """A planar vector (x, y) in the world."""
    return E @ np.r_[v2, 0.0]


def _planar_cols(chain) -> np.ndarray:
    """Each planar joint's index in the spatial q (the mount's joints come first in each arm)."""
    arms = chain.arms
    return np.concatenate([arms.arm_q0[a] + MOUNT + np.arange(arms.arm_nl[a] - MOUNT) for a in range(arms.n_arms)])


def _mounts(chain) -> np.ndarray:
    """The mount joints' indices in the spatial q."""
    return np.setdiff1d(np.arange(chain.nq), _planar_cols(chain))


class _Map:
    """Planar states, torques and weld forces in the spatial chain's coordinates, and back."""

    def __init__(self, planar, spatial):
        self.model, self.chain = planar.model, spatial.chain
        self.cols = _planar_cols(self.chain)
        self.R0 = E @ _rz(-planar.z0[self.model.nq + 2]) @ E.T @ ch.pose_of(self.chain, spatial.x0)[1]
        """The spatial object's rotation at psi = 0."""

    def state(self, z, zd):
        nq, chain = self.model.nq, self.chain
        x, nu = np.zeros(chain.nx), np.zeros(chain.nv)
        x[self.cols], nu[self.cols] = z[:nq], zd[:nq]
        x[chain.nq : chain.nq + 3] = _in_world(z[nq : nq + 2])
        x[chain.nq + 3 :] = ch.quaternion_of(E @ _rz(z[nq + 2]) @ E.T @ self.R0)
        nu[chain.nq : chain.nq + 3] = _in_world(zd[nq : nq + 2])
        nu[chain.nq + 3 :] = E @ [0.0, 0.0, zd[nq + 2]]
        return x, nu

    def torque(self, tau):
        out = np.zeros(self.chain.nq)
        out[self.cols] = tau
        return out

    def _planar_frame(self, x, nu):
        nq = self.chain.nq
        p, R = ch.pose_of(self.chain, x)
        return E.T @ p, E.T @ nu[nq : nq + 3], E.T @ nu[nq + 3 :], E.T @ R @ self.R0.T @ E

    def planar_part(self, x, nu):
        """(z, zd) of the spatial state: the planar joints, the object's planar x, y and its turn about the normal."""
        p, v, w, turn = self._planar_frame(x, nu)
        z = np.r_[x[self.cols], p[:2], math.atan2(turn[1, 0], turn[0, 0])]
        zd = np.r_[nu[self.cols], v[:2], w[2]]
        return z, zd

    def out_of_plane(self, x, nu):
        """The mounts' q and qd; the object's offset, velocity, in-plane angular velocity and tilt off the plane."""
        p, v, w, turn = self._planar_frame(x, nu)
        mounts = _mounts(self.chain)
        return np.r_[x[mounts], nu[mounts], p[2], v[2], w[:2], turn[2, :2], turn[:2, 2]]

    def wrench(self, lam_planar):
        """Planar weld forces (f_x, f_y, n_z) per arm, on the object at the grasp point, as the spatial weld wrench
        [n; f] at the same point."""
        return np.concatenate([np.r_[E @ [0.0, 0.0, lam_planar[3 * a + 2]], _in_world(lam_planar[3 * a : 3 * a + 2])]
                               for a in range(self.model.n_arms)])


DURATION = "simulation.duration=1.5"
"""The planar run compared [s]: the replay is open loop, and its unstable modes (the arms under gravity, no feedback)
amplify the two integrations' difference about 400 times a second (observed 5e-13 at 1 s, 1.1e-11 at 1.5 s, 2e-10
at 2 s in the joint angles)."""


@pytest.fixture(scope="module")
def planar():
    system = compile_scenario(load_scenario(PLANAR, [DURATION]))
    return system, run_system(system)


def _spatial(*overrides: str):
    return compile_scenario(load_scenario(SPATIAL, list(overrides)))


def _replay(spatial, planar_system, planar_result):
    """The planar run's torques, held per control interval, on the spatial plant from the planar start state.

    Returns the map and, as arrays with a leading step axis: (z, zd) and the out-of-plane coordinates at each step's
    start and at the end, and the weld wrenches at each step's start (as the planar records hold them).
    """
    m = _Map(planar_system, spatial)
    st = planar_system.settings
    x, nu = m.state(planar_system.z0, planar_system.zd0)
    ws = ch.chain_workspace(spatial.chain)
    rows, lam_rows = [], []
    for k in range(st.n_ctrl):
        tau = m.torque(planar_result.rec.tau[k * st.steps_per_ctrl])
        for _ in range(st.steps_per_ctrl):
            rows.append((*m.planar_part(x, nu), m.out_of_plane(x, nu)))
            ch.rk4_step_kept(spatial.chain, x, nu, tau, st.h, ws, True)  # keeps the first stage's wrenches: lam0
            lam_rows.append(ws.lam0.copy())
    rows.append((*m.planar_part(x, nu), m.out_of_plane(x, nu)))
    z, zd, off = (np.array(column) for column in zip(*rows, strict=True))
    return m, z, zd, np.array(lam_rows), off


def test_the_scenario_is_weld_two_arm_built_in_space(planar):
    """Every number the scenario file states agrees with the planar scenario's compiled model."""
    system, _ = planar
    model, spatial = system.model, _spatial()
    arms, cols = spatial.chain.arms, _planar_cols(spatial.chain)
    assert spatial.chain.n_arms == model.n_arms and np.all(arms.arm_nl == model.arm_nl + MOUNT)
    assert np.array_equal(arms.gravity, _in_world(model.gravity))
    assert np.array_equal(arms.link_mass[cols], model.link_mass)
    assert np.array_equal(arms.link_com[cols], [_in_world(c) for c in model.link_com])
    assert np.array_equal(arms.link_inertia[cols, 1, 1], model.link_inertia)  # about the normal, -y
    assert np.array_equal(arms.joint_damping[cols], model.joint_damping)
    for a in range(model.n_arms):
        first, nl = int(model.arm_q0[a]), int(model.arm_nl[a])
        assert np.array_equal(arms.arm_base_p[a], _in_world(model.arm_base[a]))
        assert np.allclose(arms.arm_base_R[a], E @ _rz(model.arm_base_angle[a]) @ E.T, rtol=0, atol=1e-15)
        assert np.array_equal(arms.arm_grasp_p[a], _in_world(model.weld_tip[a]))
        planar_joints = cols[first : first + nl]
        lengths = [0.0, *model.link_len[first : first + nl - 1]]
        assert np.array_equal(arms.joint_p[planar_joints], [_in_world([length, 0.0]) for length in lengths])
        assert np.array_equal(arms.joint_axis[planar_joints], np.tile(E[:, 2], (nl, 1)))
        # the mount sits at the base origin: at rest it leaves the planar arm where the planar model has it
        mount = np.arange(arms.arm_q0[a], arms.arm_q0[a] + MOUNT)
        assert np.array_equal(arms.joint_p[mount], np.zeros((MOUNT, 3))) and not np.any(arms.link_com[mount])
    assert np.array_equal(spatial.x0[cols], system.z0[: model.nq])
    assert not np.any(spatial.x0[_mounts(spatial.chain)])  # the mounts start at rest
    p, R = ch.pose_of(spatial.chain, spatial.x0)
    assert np.allclose(p, _in_world(system.z0[model.nq : model.nq + 2]), rtol=0, atol=1e-15)
    assert spatial.chain.obj_mass == model.obj_mass
    n = E[:, 2]
    assert abs(n @ R @ spatial.chain.obj_inertia @ R.T @ n - model.obj_inertia) < 1e-15 * model.obj_inertia
    # the welds: grasp points in the object and the grasp frames' turn against the object, as the planar welds
    m = _Map(system, spatial)
    for a in range(model.n_arms):
        assert np.allclose(m.R0 @ spatial.chain.grasp_p[a], _in_world(model.weld_r[a]), rtol=0, atol=1e-15)
        assert np.allclose(m.R0 @ spatial.chain.grasp_R[a] @ m.R0.T, E @ _rz(model.weld_beta[a]) @ E.T, rtol=0,
                           atol=1e-15)


def test_replayed_planar_torques_give_the_planar_motion_to_1e_9(planar):
    system, result = planar
    assert result.completed and system.settings.duration >= 1.0  # at least 1 s of the planar computed torque's motion
    m, z, zd, lam, off = _replay(_spatial(), system, result)
    rec = result.rec
    # a real trajectory: the object moves 0.1 m each way and turns 0.2 rad each way, the joints swing by 0.08-0.7 rad
    nq = system.model.nq
    assert np.ptp(rec.z[:, nq]) > 0.15 and np.ptp(rec.z[:, nq + 1]) > 0.05 and np.ptp(rec.z[:, nq + 2]) > 0.3
    assert np.min(np.ptp(rec.z[:, :nq], axis=0)) > 0.05
    assert np.max(np.abs(z - rec.z)) < STATE_TOL
    assert np.max(np.abs(zd - rec.zd)) < STATE_TOL
    assert np.max(np.abs(off)) < PLANE_TOL
    # the weld forces: the spatial wrench's in-plane part is the planar (f_x, f_y, n_z), the rest 0
    expected = np.array([m.wrench(row) for row in rec.lam])
    scale = np.max(np.abs(expected))
    assert scale > 1.0  # newtons: the welds carry the arms' and the box's loads
    assert np.max(np.abs(lam - expected)) < STATE_TOL * scale  # relative, as the states (observed 8e-12)


def test_one_percent_more_mass_on_a_link_is_seen(planar):
    """The comparison can fail: the elbow link of the first arm 1 % heavier in the spatial chain."""
    system, result = planar
    mass = 1.01 * float(system.model.link_mass[1])
    heavier = _spatial(f"arms[0].joints[{MOUNT + 1}].mass={mass!r}")
    assert heavier.chain.arms.link_mass[MOUNT + 1] == mass
    _, z, zd, _, _ = _replay(heavier, system, result)
    assert np.max(np.abs(z - result.rec.z)) > 1e3 * STATE_TOL
    assert np.max(np.abs(zd - result.rec.zd)) > 1e3 * STATE_TOL


def test_the_scenario_runs_under_spatial_computed_torque_in_its_plane():
    spatial = _spatial()
    run = simulate_spatial(spatial.chain, spatial.controller, spatial.x0, spatial.nu0, spatial.settings)
    metrics = run.metrics()
    assert metrics["completed"] and metrics["contact_held"] and metrics["events"] == []
    # computed torque with a perfect model: the error is the torque hold's lag (first order in dt_ctrl)
    assert metrics["max_position_error"] < 2e-3 and metrics["max_orientation_error"] < 2e-2
    assert metrics["max_constraint_residual"] < 1e-9
    mounts, nq = _mounts(spatial.chain), spatial.chain.nq
    assert np.max(np.abs(run.rec.z[:, mounts])) < PLANE_TOL and np.max(np.abs(run.rec.z[:, nq + 1])) < PLANE_TOL
    assert np.max(np.abs(run.rec.tau[:, mounts])) < 1e-9  # N m, N: the law asks nothing of the mounts


# --- inline arms ----------------------------------------------------------------------------------------------

_URDF = """<robot name="r">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.4 0.5"/><axis xyz="0 3 4"/>
    <limit lower="-1.5" upper="2.0" effort="1" velocity="1"/><dynamics damping="0.2"/></joint>
  <link name="l1"><inertial><origin xyz="0.05 0.01 -0.02"/><mass value="1.3"/>
    <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.0015" izz="0.035"/></inertial></link>
  <joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.4 0.0 -0.1" rpy="-0.7 0.2 0.0"/><axis xyz="1 0 0"/>
    <limit lower="-0.2" upper="0.3" effort="1" velocity="1"/></joint>
  <link name="l2"><inertial><origin xyz="0.2 -0.03 0.0"/><mass value="0.7"/>
    <inertia ixx="0.004" ixy="-0.0005" ixz="0.0" iyy="0.011" iyz="0.0002" izz="0.012"/></inertial></link>
  <joint name="j3" type="continuous"><parent link="l2"/><child link="tip"/>
    <origin xyz="0.0 0.25 0.05" rpy="0.0 0.0 -1.1"/><axis xyz="1 -1 0"/><dynamics damping="0.05"/></joint>
  <link name="tip"><inertial><origin xyz="0.0 0.0 0.04"/><mass value="0.4"/>
    <inertia ixx="0.001" ixy="0.0" ixz="0.0001" iyy="0.0012" iyz="0.0" izz="0.0008"/></inertial></link>
  <joint name="flange" type="fixed"><parent link="tip"/><child link="tool0"/>
    <origin xyz="0 0.02 0.1" rpy="0.1 0.2 0.3"/></joint>
  <link name="tool0"/>
</robot>
"""
_ROWS = [
    dict(name="j1", position=(0.1, -0.2, 0.3), rpy=(0.3, -0.4, 0.5), axis=(0.0, 3.0, 4.0), lower=-1.5, upper=2.0,
         damping=0.2, mass=1.3, com=(0.05, 0.01, -0.02), inertia=(0.02, 0.03, 0.035), products=(0.001, -0.002, 0.0015)),
    dict(name="j2", type="prismatic", position=(0.4, 0.0, -0.1), rpy=(-0.7, 0.2, 0.0), axis=(1.0, 0.0, 0.0),
         lower=-0.2, upper=0.3, mass=0.7, com=(0.2, -0.03, 0.0), inertia=(0.004, 0.011, 0.012),
         products=(-0.0005, 0.0, 0.0002)),
    dict(name="j3", position=(0.0, 0.25, 0.05), rpy=(0.0, 0.0, -1.1), axis=(1.0, -1.0, 0.0), damping=0.05, mass=0.4,
         com=(0.0, 0.0, 0.04), inertia=(0.001, 0.0012, 0.0008), products=(0.0, 0.0001, 0.0)),
]


def test_an_inline_table_builds_the_arm_its_urdf_builds(tmp_path):
    """Turned joint frames, a prismatic and a continuous joint, axes to normalise, limits, damping, products of
    inertia and a turned grasp frame: the table and the URDF with the same numbers give the same flat arrays."""
    (tmp_path / "r.urdf").write_text(_URDF)
    from_urdf = build_arms([load_urdf(tmp_path / "r.urdf", "base", "tool0")])
    arm = SpatialArm(joints=_ROWS, grasp_position=(0.0, 0.02, 0.1), grasp_rpy=(0.1, 0.2, 0.3), q0=[0.0] * 3)
    inline = build_arms([inline_arm(arm, "arm1", "arms[0]")])
    for field in from_urdf._fields:
        a, b = getattr(from_urdf, field), getattr(inline, field)
        if isinstance(a, np.ndarray):
            assert a.shape == b.shape and np.allclose(a, b, rtol=0, atol=1e-15), field  # one rounding apart at most
        else:
            assert a == b, field


def test_an_arm_is_a_urdf_or_a_table_not_both_nor_neither():
    with pytest.raises(ValidationError, match="one of them"):
        SpatialArm(q0=[0.0])
    with pytest.raises(ValidationError, match="not both"):
        SpatialArm(urdf="cc6", joints=_ROWS, q0=[0.0] * 3)
    with pytest.raises(ValidationError, match="belong to inline arms"):
        SpatialArm(urdf="cc6", grasp_position=(0.0, 0.0, 0.1), q0=[0.0] * 6)


@pytest.mark.parametrize("overrides, words", [
    (["arms[0].tip_link='tool0'"], ["arms[0]", "belong to URDF arms"]),
    (["arms[0].joints[1].axis=[0, 0, 0]"], ["arms[0].joints[1]", "axis"]),
    (["arms[0].joints[3].inertia=[0.01, 0.01, 0.5]"], ["arms[0].joints[3]", "triangle"]),
    (["arms[0].joints[0].type='ball'"], ["arms[0].joints[0].type", "prismatic"]),
    (["arms[0].joints[3].mass=0"], ["arms[0].joints[3].mass"]),
    (["arms[1].joints[2].lower=1.0", "arms[1].joints[2].upper=0.0"], ["arms[1].joints[2]", "lower"]),
    (["arms[0].q0=[0.1, 0.2]"], ["arms[0].q0", "6 joints"]),
])
def test_bad_rows_of_an_inline_arm_are_refused_by_name_with_exit_2_and_no_files(tmp_path, overrides, words):
    out = tmp_path / "out"
    done = _invoke("run", SPATIAL, *[a for o in overrides for a in ("--set", o)], "--out", str(out))
    assert done.exit_code == 2, done.output
    assert all(w in done.output for w in words), done.output
    assert not out.exists()


@pytest.mark.slow  # two run folders with their figures: about 5 s
def test_the_command_line_lists_runs_and_reruns_the_scenario(tmp_path):
    assert SPATIAL in builtin_names("spatial") and SPATIAL not in builtin_names()
    assert f"{SPATIAL} (spatial)" in _invoke("list").output
    out = tmp_path / "run"
    assert _invoke("run", SPATIAL, "--set", "simulation.duration=0.3", "--out", str(out), "-q").exit_code == 0
    again = tmp_path / "rerun"
    assert _invoke("run", str(out / "scenario.toml"), "--out", str(again), "-q").exit_code == 0
    assert (again / "trajectory.csv").read_text() == (out / "trajectory.csv").read_text()
