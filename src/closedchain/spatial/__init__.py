"""Spatial (3-D) serial arms: their data, a URDF loader and their joint-space dynamics.

* :mod:`.arm`: :class:`ArmSpec` (what people write) and :func:`build_arms`, which validates any number of arms
  into one flat :class:`SpatialArms` record for the compiled kernels.
* :mod:`.urdf`: :func:`load_urdf`, a serial chain from a URDF file (fixed joints merged).
* :mod:`.dynamics`: forward kinematics, the grasp frames' Jacobians and Jdot qd, inverse dynamics and the bias
  by recursive Newton-Euler, the mass matrix by the composite-rigid-body algorithm.
* :mod:`.chain`: arms welded to one free object (:func:`build_chain`, :class:`SpatialChain`), its constraints,
  KKT forward dynamics (:func:`kkt_accel`), projection, RK4 step and internal wrenches.
* :mod:`.trajectory`: a desired object motion in space (:func:`spatial_trajectory`, evaluated by
  :func:`desired_pose`).
* :mod:`.control`: object-space computed torque with internal wrenches and a posture task for redundant arms
  (:func:`spatial_ct_settings`, the compiled ``control.step``, :func:`spatial_ct` from Python).
* :mod:`.mjcf`: :func:`chain_mjcf`, the chain as a MuJoCo model, and the maps between our (x, nu) and MuJoCo's
  (qpos, qvel); :mod:`.mujoco_plant`: :class:`~.mujoco_plant.SpatialMujocoPlant`, MuJoCo stepping that model
  (imported on demand, as it loads MuJoCo).
* :mod:`.robots`: the arm descriptions shipped with the package (``robots.path("cc6")``).
* :mod:`.figures`: 3-D drawings, snapshots, error and internal-wrench plots and an animation of spatial runs
  (imported on its own, ``closedchain.spatial.figures``, so that matplotlib loads only when it is used).

docs/spatial.md gives the layout and the conventions (frames, roll-pitch-yaw, [angular; linear] 6-vectors).
"""

from . import robots
from .arm import (
    PRISMATIC,
    REVOLUTE,
    ArmSpec,
    JointSpec,
    LinkSpec,
    SpatialArms,
    arm_from_dict,
    build_arms,
)
from .dynamics import (
    SpatialFrames,
    SpatialWork,
    arm_terms,
    bias,
    dynamics_workspace,
    forward_kinematics,
    frames_at,
    frames_workspace,
    grasp_bias_acceleration,
    grasp_jacobian,
    grasp_terms,
    inverse_dynamics,
    mass_and_bias,
    mass_matrix,
    rnea,
)
from .chain import (
    ChainWork,
    GraspSpec,
    ObjectSpec,
    SpatialChain,
    build_chain,
    chain_workspace,
    internal_wrench_basis,
    grasp_map,
    kkt_accel,
    project_state,
    rk4_step,
    rk4_steps,
)
from .control import (
    SpatialCTSettings,
    SpatialCTState,
    rotation_error,
    spatial_ct,
    spatial_ct_settings,
    spatial_ct_state,
    torque_for_command,
)
from .trajectory import SpatialTrajectory, desired_pose, spatial_trajectory
from .mjcf import chain_mjcf, nu_to_qvel, qpos_to_x, qvel_to_nu, x_to_qpos
from .urdf import UrdfError, load_urdf, rpy_matrix

__all__ = [
    "PRISMATIC",
    "REVOLUTE",
    "ArmSpec",
    "ChainWork",
    "GraspSpec",
    "ObjectSpec",
    "SpatialChain",
    "build_chain",
    "chain_mjcf",
    "chain_workspace",
    "grasp_map",
    "internal_wrench_basis",
    "kkt_accel",
    "project_state",
    "rk4_step",
    "rk4_steps",
    "JointSpec",
    "LinkSpec",
    "SpatialArms",
    "SpatialCTSettings",
    "SpatialCTState",
    "SpatialFrames",
    "SpatialTrajectory",
    "SpatialWork",
    "UrdfError",
    "arm_from_dict",
    "arm_terms",
    "bias",
    "build_arms",
    "desired_pose",
    "dynamics_workspace",
    "forward_kinematics",
    "frames_at",
    "frames_workspace",
    "grasp_bias_acceleration",
    "grasp_jacobian",
    "grasp_terms",
    "inverse_dynamics",
    "load_urdf",
    "mass_and_bias",
    "mass_matrix",
    "nu_to_qvel",
    "qpos_to_x",
    "qvel_to_nu",
    "robots",
    "rnea",
    "rotation_error",
    "rpy_matrix",
    "spatial_ct",
    "spatial_ct_settings",
    "spatial_ct_state",
    "spatial_trajectory",
    "torque_for_command",
    "x_to_qpos",
]
