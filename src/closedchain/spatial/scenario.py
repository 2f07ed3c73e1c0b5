"""Spatial scenarios: arms in space (URDF or shipped robots) welded to one box, in TOML.

A scenario with ``kind = "spatial"`` is validated by :class:`SpatialScenario` (loaded, extended and overridden like
a planar one: :func:`closedchain.scenario.load_scenario`) and compiled by :func:`compile_spatial`:

* each arm is a serial chain from ``base_link`` to ``tip_link`` of its ``urdf`` (a shipped robot's name, e.g.
  ``"cc6"``, a robot of the optional example-robot-data package, e.g. ``"example-robot-data:panda"``, or a file;
  relative to the scenario file), or an inline joint-placement table ``joints`` (each row a
  joint, its placement in the link before it and the link it moves, with the grasp frame in the last link at
  ``grasp_position`` / ``grasp_rpy``), placed at ``base_position`` / ``base_rpy`` in the world and started at joint
  angles ``q0``;
* the object is a box of ``size`` and ``mass`` (inertia from the box unless given), its centre at the mean of the
  arms' grasp points at q0 plus ``offset``, its axes those of the first arm's grasp frame turned by ``rpy``; each
  arm is welded where its grasp frame is at q0;
* the desired motion starts at that pose: per-axis sine terms or a minimum-jerk move of the centre, and a turn
  about a fixed ``axis`` (sine terms or a minimum-jerk turn);
* the controller is the spatial object-space computed torque on a model whose inertial parameters are
  ``est_scale`` times the plant's (the paper's case: 0.5; ``controller.estimate`` may set the model's object
  apart), with the desired internal wrenches ``y_d``;
* ``[sensing]`` (off by default) adds measurement noise, encoder quantisation, a force-sensor bias, a one-sample
  delay and torque limits, as in a planar scenario; the attitude's noise is a small random rotation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from ..loop import RunSettings, Sensing
from . import robots
from .arm import ArmSpec, JointSpec, LinkSpec, build_arms, check_inertia
from .chain import GraspSpec, ObjectSpec, SpatialChain, build_chain, pose_of, projected, quaternion_of
from .control import TASK_NAMES, SpatialCTSettings, spatial_ct_settings
from .dynamics import frames_at, grasp_terms
from .trajectory import SpatialTrajectory, spatial_trajectory
from .urdf import ROBOT_DATA, ROBOT_DATA_EXTRA, load_urdf, robot_data_distribution, robot_data_path, rpy_matrix

from ..scenario.schema import (ILC, MAX_PLANT_STEPS, Adaptive, Angle, Count, Duration, Force, Gain, HoldForm, Inertia,
                               Length, Lewis, Mass, NeuralNet, Position, ReferenceCompensation, Scale, SensingSettings,
                               _Strict, _quantity)

Vec3 = tuple[Position, Position, Position]
Rpy = tuple[Angle, Angle, Angle]
NonNegative = _quantity(ge=0.0, le=1e6)


Product = _quantity(ge=-1e9, le=1e9)
DEFAULT_BASE_LINK, DEFAULT_TIP_LINK = "base_link", "tool0"
"""The URDF links an arm runs between where the scenario names none (the shipped robots' names)."""


class SpatialJoint(_Strict):
    """One row of an inline joint-placement table: a joint, its frame's placement in the link before it, and the
    link it moves (docs/spatial.md, "Conventions": the link frame is the joint frame after the joint's motion)."""

    name: str | None = Field(None, min_length=1, max_length=100,
                             description="joint name (for messages; its link is named after it); default joint<k>")
    type: Literal["revolute", "prismatic"] = Field("revolute", description="revolute or prismatic")
    axis: Vec3 = Field((0.0, 0.0, 1.0), description="joint axis in the joint frame (normalised) [-]")
    position: Vec3 = Field((0.0, 0.0, 0.0), description="joint frame origin in the frame of the link before it (the "
                           "arm's base frame for the first joint) [m]")
    rpy: Rpy = Field((0.0, 0.0, 0.0), description="joint frame orientation in that frame, roll-pitch-yaw (fixed "
                     "axes) [rad]")
    lower: Angle | None = Field(None, description="lower limit, kept, not enforced [rad or m]; default none")
    upper: Angle | None = Field(None, description="upper limit, kept, not enforced [rad or m]; default none")
    damping: NonNegative = Field(0.0, description="viscous friction [N m s/rad or N s/m]")
    mass: Mass = Field(description="mass of the link the joint moves [kg]")
    com: Vec3 = Field((0.0, 0.0, 0.0), description="that link's centre of mass in its frame [m]")
    inertia: tuple[Inertia, Inertia, Inertia] = Field(
        description="its moments of inertia I_xx, I_yy, I_zz about the centre of mass, link axes [kg m^2]")
    products: tuple[Product, Product, Product] = Field(
        (0.0, 0.0, 0.0), description="its products of inertia I_xy, I_xz, I_yz (URDF's sign) [kg m^2]")

    @model_validator(mode="after")
    def _axis(self):
        if not math.hypot(*self.axis) > 0.0:
            raise ValueError("axis must not be zero")
        if self.lower is not None and self.upper is not None and self.lower > self.upper:
            raise ValueError(f"lower = {self.lower} must not exceed upper = {self.upper}")
        return self


class SpatialArm(_Strict):
    """One arm: a serial chain of a URDF or an inline joint-placement table, placed in the world."""

    urdf: str | None = Field(None, description="a shipped robot (cc6), a robot of the robots extra "
                             "(example-robot-data:panda, example-robot-data:ur5) or a URDF file (relative to the "
                             "scenario file); or give the arm inline as `joints`")
    base_link: str | None = Field(None, description=f"URDF arms: the link fixed to the world; default "
                                  f"{DEFAULT_BASE_LINK}")
    tip_link: str | None = Field(None, description=f"URDF arms: the link whose frame holds the object; default "
                                 f"{DEFAULT_TIP_LINK}")
    joints: list[SpatialJoint] = Field(default_factory=list, max_length=32, description="an inline arm: its "
                                       "joint-placement table, base to tip (instead of urdf)")
    grasp_position: Vec3 | None = Field(None, description="inline arms: the grasp frame's origin in the last link's "
                                        "frame [m]; default that frame's origin")
    grasp_rpy: Rpy | None = Field(None, description="inline arms: the grasp frame's orientation in the last link's "
                                  "frame, roll-pitch-yaw (fixed axes) [rad]; default the link's axes")
    base_position: Vec3 = Field((0.0, 0.0, 0.0), description="base origin in the world [m]")
    base_rpy: Rpy = Field((0.0, 0.0, 0.0), description="base orientation, roll-pitch-yaw (fixed axes) [rad]")
    q0: list[Angle] = Field(description="joint angles at the start, one per joint [rad or m]")

    @model_validator(mode="after")
    def _one_source(self):
        if (self.urdf is not None) == bool(self.joints):
            raise ValueError("give the arm either as `urdf` (a shipped robot or a file) or as an inline `joints` "
                             "table, " + ("not both" if self.urdf is not None else "one of them"))
        if self.urdf is not None and (self.grasp_position is not None or self.grasp_rpy is not None):
            raise ValueError("grasp_position and grasp_rpy belong to inline arms; a URDF arm holds the object at its "
                             "tip_link")
        if self.joints and (self.base_link is not None or self.tip_link is not None):
            raise ValueError("base_link and tip_link belong to URDF arms; an inline arm's base is its base frame and "
                             "its grasp frame is grasp_position / grasp_rpy")
        return self


class SpatialBox(_Strict):
    """The object: a box."""

    mass: Mass = Field(description="object mass [kg]")
    size: tuple[Length, Length, Length] = Field(description="box edges along its axes [m]")
    inertia: tuple[Inertia, Inertia, Inertia] | None = Field(
        None, description="principal inertia about the centre, along the box axes [kg m^2]; default a solid box")
    offset: Vec3 = Field((0.0, 0.0, 0.0), description="centre minus the mean of the grasp points at q0 [m]")
    rpy: Rpy = Field((0.0, 0.0, 0.0), description="box axes relative to the grasp line frame (x from the first "
                     "arm's grasp point to the last's, z as near the world's up as can be) [rad]")


class Sine(_Strict):
    amplitude: Position = Field(description="amplitude [m or rad]")
    omega: NonNegative = Field(description="angular frequency [rad/s]")
    phase: Angle = Field(0.0, description="phase [rad]")


class Move(_Strict):
    goal: Angle = Field(description="final value [m or rad], relative to the start")
    start: NonNegative = Field(0.0, description="start time [s]")
    duration: Duration = Field(description="duration [s]")


class SpatialMotion(_Strict):
    """The desired object motion, relative to its start pose."""

    x: list[Sine] = Field(default_factory=list, description="sine terms of the centre's x [m]")
    y: list[Sine] = Field(default_factory=list, description="sine terms of the centre's y [m]")
    z: list[Sine] = Field(default_factory=list, description="sine terms of the centre's z [m]")
    move: Vec3 | None = Field(None, description="a minimum-jerk move of the centre by this much (instead of sines) [m]")
    move_window: tuple[NonNegative, Duration] = Field((0.0, 1.0), description="start and end of the move [s]")
    axis: Vec3 = Field((0.0, 0.0, 1.0), description="the fixed axis of the turn, world axes")
    angle: list[Sine] = Field(default_factory=list, description="sine terms of the turn [rad]")
    turn: Move | None = Field(None, description="a minimum-jerk turn (instead of sines)")

    @model_validator(mode="after")
    def _one_form(self):
        if self.move is not None and (self.x or self.y or self.z):
            raise ValueError("give the centre's motion as sines (x, y, z) or as a move, not both")
        if self.turn is not None and self.angle:
            raise ValueError("give the turn as sines (angle) or as a turn, not both")
        if not math.hypot(*self.axis) > 0.0:
            raise ValueError("axis must not be zero")
        return self


class SpatialNeuralNet(NeuralNet):
    """The paper's online back-propagation compensator on the spatial law (docs/spatial.md, "The spatial
    compensator"): the planar net's settings, with spatial inputs. For every coordinate in ``inputs`` its desired
    offset from the start pose (position, or the rotation vector log(R_d R_d(0)^T)), its velocity and its
    acceleration, each over its scale times ``input_gain``; with ``force_input`` the desired internal wrenches
    y_d over ``force_scale``. One output per joint torque."""

    inputs: list[str] = Field(
        default_factory=lambda: list(TASK_NAMES),
        description="task coordinates (x, y, z [m]; rx, ry, rz [rad]) whose desired offset, velocity and "
        "acceleration feed the net",
    )
    input_scale: tuple[Scale, Scale, Scale] | None = Field(
        None,
        description="scales of offset, velocity and acceleration inputs, one triple for every coordinate [m or rad; "
        "per s; per s^2]; default per coordinate the largest value along the desired motion (1 for one that stays)",
    )
    force_input: bool = Field(True, description="feed the desired internal wrenches y_d to the net")
    force_scale: Scale | None = Field(
        None, description="scale of the internal-wrench inputs [N, N m]; default the largest |y_d|"
    )
    training_error: Literal["feedback", "motion", "force"] = Field(
        "feedback",
        description="what trains the net: feedback = the object's acceleration error v and the internal-wrench error "
        "e_y (docs/spatial.md), motion = v only, force = e_y only",
    )

    @field_validator("inputs")
    @classmethod
    def _known(cls, value: list[str]) -> list[str]:
        unknown = [n for n in value if n not in TASK_NAMES]
        if unknown:
            raise ValueError(f"unknown task coordinate(s) {unknown}; allowed: {', '.join(TASK_NAMES)}")
        if len(set(value)) != len(value):
            raise ValueError(f"a task coordinate is named twice in {value}")
        return value


class SpatialEstimate(_Strict):
    """The controller model's object, set apart from ``est_scale`` times the plant's (e.g. to keep the model while
    the plant's object changes)."""

    object_mass: Mass | None = Field(None, description="the model's object mass [kg]; default est_scale times the "
                                     "plant's")
    object_inertia: tuple[Inertia, Inertia, Inertia] | None = Field(
        None, description="the model's principal object inertia about the centre, along the box axes [kg m^2]; "
        "default est_scale times the plant's")


class SpatialSensing(SensingSettings):
    """What the spatial controllers measure and how their torques reach the joints; every option off by default
    (docs/spatial.md, "Sensing and compare-controllers"). Noise is Gaussian, drawn once per run from ``seed``, one draw per control sample.
    The attitude's noise is a rotation: the measured attitude is exp([r]x) R, r a random rotation vector (world
    axes) with ``object_angle_noise`` per axis, applied to the quaternion as a product and renormalised, so that
    the measured quaternion stays a unit one."""

    object_noise: _quantity(ge=0.0, le=1.0) = Field(
        0.0, description="standard deviation of the measured object position x, y, z (world axes) [m]")
    object_angle_noise: _quantity(ge=0.0, le=1.0) = Field(
        0.0, description="standard deviation, per world axis, of the small random rotation that turns the measured "
        "object attitude [rad]")
    object_rate_noise: _quantity(ge=0.0, le=100.0) = Field(
        0.0, description="standard deviation of the measured object velocity, per world axis [m/s]")
    object_angle_rate_noise: _quantity(ge=0.0, le=100.0) = Field(
        0.0, description="standard deviation of the measured object angular velocity, per world axis [rad/s]")
    force_noise: _quantity(ge=0.0, le=1e4) = Field(
        0.0, description="standard deviation of each weld-wrench component the force sensors give (moment and "
        "force) [N m, N]")
    force_bias: _quantity(ge=-1e4, le=1e4) = Field(
        0.0, description="bias of each weld-wrench component [N m, N]")


class SpatialControllerSpec(_Strict):
    """The spatial object-space computed torque, alone, with a net (the paper's compensator, reference
    compensation, Lewis's tuning), with iterative learning control, or adaptive."""

    type: Literal["spatial_computed_torque", "spatial_computed_torque_nn", "spatial_computed_torque_rc",
                  "spatial_computed_torque_lewis", "spatial_computed_torque_ilc",
                  "spatial_computed_torque_adaptive"] = Field(
        "spatial_computed_torque", description="spatial_computed_torque (the law), spatial_computed_torque_nn "
        "(the law plus the paper's neural compensator, trained online), spatial_computed_torque_rc (a net moving the "
        "law's references), spatial_computed_torque_lewis (a net with Lewis's stable tuning), "
        "spatial_computed_torque_ilc (the law plus a feed-forward torque per sample, learned over trials) or "
        "spatial_computed_torque_adaptive (Slotine-Li adaptive computed torque: the inertial parameters estimated on "
        "line; arms of 6 joints)")
    hold: HoldForm = Field(
        "sample", description="form of the law in every controller built on it: at the sample, or for the middle of "
        "the interval its torque is held over (hold-aware; docs/spatial.md); spatial_computed_torque_adaptive takes "
        "sample only")
    hold_iterations: Count = Field(
        2, ge=1, le=10, description="hold = midpoint: how often the mid-interval state is predicted and the law solved "
        "again (1: from the sample law's accelerations; each more uses the previous solve's)")
    kp_pos: Gain = Field(400.0, description="position gain [1/s^2]")
    kd_pos: Gain = Field(40.0, description="velocity gain [1/s]")
    kp_rot: Gain = Field(400.0, description="orientation gain [1/s^2]")
    kd_rot: Gain = Field(40.0, description="angular velocity gain [1/s]")
    est_scale: _quantity(gt=0.0, le=1e3) = Field(
        1.0, description="the model's inertial parameters over the plant's (0.5: the paper's half model) [-]")
    y_d: list[Force] | None = Field(None, description="desired internal wrenches, 6 per arm beyond the first [N, N m]")
    kp_null: NonNegative = Field(0.0, description="posture gain of redundant arms [1/s^2]")
    kd_null: NonNegative = Field(0.0, description="posture damping of redundant arms [1/s]")
    nn: SpatialNeuralNet = Field(default_factory=SpatialNeuralNet,
                                 description="the net of types spatial_computed_torque_nn, _rc and _lewis")
    reference: ReferenceCompensation = Field(default_factory=ReferenceCompensation,
                                             description="reference compensation (type spatial_computed_torque_rc)")
    lewis: Lewis = Field(default_factory=Lewis, description="stable on-line tuning (type spatial_computed_torque_lewis)")
    ilc: ILC = Field(default_factory=ILC, description="iterative learning control (type spatial_computed_torque_ilc)")
    adaptive: Adaptive = Field(default_factory=Adaptive,
                               description="adaptive computed torque (type spatial_computed_torque_adaptive)")
    force_kp: _quantity(ge=0.0, le=100.0) = Field(
        0.0, description="proportional gain of the internal-wrench PI loop on the force sensor, in every spatial "
        "controller built on the law (0 with force_ki 0: open loop) [-]")
    force_ki: _quantity(ge=0.0, le=1e4) = Field(0.0, description="integral gain of the internal-wrench PI loop [1/s]")
    estimate: SpatialEstimate = Field(default_factory=SpatialEstimate,
                                      description="the model's object, where not est_scale times the plant's")


class SpatialSimulation(_Strict):
    duration: Duration = Field(2.0, description="simulated time [s]; a whole number of control intervals")
    h: _quantity(ge=1e-7, le=1.0) = Field(1e-3, description="RK4 plant step [s]")
    dt_ctrl: _quantity(ge=1e-7, le=10.0) = Field(
        1e-2, description="control interval, zero-order hold [s]; a whole number of plant steps")
    baumgarte: NonNegative = Field(20.0, description="Baumgarte rate [1/s]; 0 switches stabilisation off")
    weld_correction: bool = Field(True, description="end each RK4 step with Newton steps of the configuration onto "
                                  "the welds (max |g| <= 1e-10), with the step's last KKT factor")
    project: bool = Field(False, description="project onto the welds after each control interval")
    on_event: Literal["continue", "stop"] = Field("continue", description="what an event does to the run")
    residual_tol: _quantity(gt=0.0, le=1.0) = Field(
        1e-6, description="weld residual that counts as drift [m]")
    singular_tol: _quantity(gt=0.0, lt=1.0) = Field(
        1e-6, description="arm conditioning (Hadamard ratio) below which an arm counts as singular [-]")
    record_every: Count = Field(1, ge=0, le=10**9, description="keep every n-th plant step in the records (0: metrics only)")


class SpatialScenario(_Strict):
    """A spatial scenario (``kind = "spatial"``)."""

    kind: Literal["spatial"] = Field(description="spatial: arms in space (planar scenarios leave it out)")
    name: str = Field("custom", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$",
                      description="scenario name: letters, digits and _ . + -")
    description: str = Field("", description="one line about the scenario")
    gravity: tuple[_quantity(ge=-1e3, le=1e3), _quantity(ge=-1e3, le=1e3), _quantity(ge=-1e3, le=1e3)] = Field((0.0, 0.0, -9.81), description="gravitational acceleration in the world [m/s^2]")
    simulation: SpatialSimulation = Field(default_factory=SpatialSimulation)
    arms: list[SpatialArm] = Field(min_length=1, max_length=8, description="the arms (1 to 8)")
    object: SpatialBox
    trajectory: SpatialMotion = Field(default_factory=SpatialMotion)
    controller: SpatialControllerSpec = Field(default_factory=SpatialControllerSpec)
    sensing: SpatialSensing = Field(default_factory=SpatialSensing, description="measurement and actuation")

    @model_validator(mode="after")
    def _sizes(self):
        st = self.simulation
        for what, a, b in (("dt_ctrl", st.dt_ctrl, st.h), ("duration", st.duration, st.dt_ctrl)):
            n = a / b
            if abs(n - round(n)) > 1e-9 * max(1.0, n) or round(n) < 1:
                raise ValueError(f"simulation.{what} = {a} must be a whole number of "
                                 f"{'plant steps h' if what == 'dt_ctrl' else 'control intervals dt_ctrl'}")
        if st.duration / st.h > MAX_PLANT_STEPS:
            raise ValueError(f"simulation.duration / simulation.h = {st.duration / st.h:.3g} plant steps; at most "
                             f"{MAX_PLANT_STEPS:.0e} are allowed")
        n_int = 6 * (len(self.arms) - 1)
        if self.controller.y_d is not None and len(self.controller.y_d) != n_int:
            raise ValueError(f"controller.y_d needs {n_int} values (6 per arm beyond the first), "
                             f"got {len(self.controller.y_d)}")
        return self


@dataclass
class SpatialSystem:
    """A compiled spatial scenario: the plant, the controller's settings, the start state and the run settings."""

    scenario: SpatialScenario
    chain: SpatialChain
    controller: SpatialCTSettings
    x0: np.ndarray
    nu0: np.ndarray
    settings: RunSettings
    sensing: Sensing
    """Measurement and actuation of ``[sensing]`` (:func:`spatial_sensing`)."""

    @property
    def object_size(self) -> tuple[float, float, float]:
        return tuple(self.scenario.object.size)


def grasp_line_frame(p_WG: np.ndarray, gravity: np.ndarray) -> np.ndarray:
    """(3, 3) axes with x from the first grasp point to the last and z as near "up" (against gravity, or world z
    without gravity) as is orthogonal to x; a single arm: the world axes turned so that z is up."""
    up = -gravity / np.linalg.norm(gravity) if np.linalg.norm(gravity) > 0.0 else np.array([0.0, 0.0, 1.0])
    ex = p_WG[-1] - p_WG[0] if len(p_WG) > 1 else np.cross(up, [1.0, 0.0, 0.0] if abs(up[0]) < 0.9 else [0.0, 1.0, 0.0])
    if not np.linalg.norm(ex) > 1e-9:
        raise ValueError("object: the first and the last arm grasp at the same point at q0; move one arm")
    ex = ex / np.linalg.norm(ex)
    ez = up - ex * (up @ ex)
    if not np.linalg.norm(ez) > 1e-6:  # the grasps lie on a vertical line: any horizontal z will do
        ez = np.cross(ex, [1.0, 0.0, 0.0] if abs(ex[0]) < 0.9 else [0.0, 1.0, 0.0])
    ez = ez / np.linalg.norm(ez)
    return np.column_stack([ex, np.cross(ez, ex), ez])


def inline_arm(arm: SpatialArm, name: str, where: str) -> ArmSpec:
    """The :class:`ArmSpec` of an inline arm (its ``joints`` table), base placement left at the identity.

    Raises:
        ValueError: naming ``where``.joints[k] for a link whose inertia is not that of a rigid body (not positive
            definite, or a principal moment above the sum of the other two).
    """
    joints, links = [], []
    for k, row in enumerate(arm.joints):
        joint_name = row.name or f"joint{k + 1}"
        ixx, iyy, izz = row.inertia
        ixy, ixz, iyz = row.products
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        check_inertia(row.mass, row.com, inertia, f"{where}.joints[{k}] (mass, com, inertia, products)")
        joints.append(JointSpec(name=joint_name, type=row.type, axis=np.array(row.axis) / np.linalg.norm(row.axis),
                                rotation=rpy_matrix(row.rpy), position=np.array(row.position, dtype=float),
                                lower=-math.inf if row.lower is None else row.lower,
                                upper=math.inf if row.upper is None else row.upper, damping=row.damping))
        links.append(LinkSpec(name=f"{joint_name} link", mass=row.mass, com=np.array(row.com, dtype=float),
                              inertia=inertia))
    return ArmSpec(name=name, joints=joints, links=links,
                   grasp_rotation=rpy_matrix(arm.grasp_rpy if arm.grasp_rpy is not None else (0.0, 0.0, 0.0)),
                   grasp_position=np.array(arm.grasp_position if arm.grasp_position is not None else (0.0, 0.0, 0.0),
                                           dtype=float))


ROBOT_DATA_PREFIX = f"{ROBOT_DATA}:"
"""An arm's ``urdf`` that starts with this names a robot of the example-robot-data package."""


def urdf_path(value: str) -> Path:
    """The file of an arm's ``urdf``: a shipped robot's name, an installed example-robot-data robot
    (``"example-robot-data:panda"``; :func:`closedchain.spatial.urdf.robot_data_path`), else the path itself."""
    if value.startswith(ROBOT_DATA_PREFIX):
        return robot_data_path(value[len(ROBOT_DATA_PREFIX):])
    return robots.path(value) if value in robots.names() else Path(value)


def _named(value: str) -> bool:
    """Whether an arm's ``urdf`` names a robot (shipped or of example-robot-data) rather than a file."""
    return value in robots.names() or value.startswith(ROBOT_DATA_PREFIX)


def missing_extra(data: dict[str, Any]) -> str | None:
    """The optional extra of closedchain that a raw spatial scenario needs and that is not installed (``"robots"``
    for arms of example-robot-data), or None."""
    arms = data.get("arms") if isinstance(data.get("arms"), list) else []
    named = any(isinstance(a, dict) and str(a.get("urdf", "")).startswith(ROBOT_DATA_PREFIX) for a in arms)
    return ROBOT_DATA_EXTRA if named and robot_data_distribution() is None else None


def resolve_urdf_paths(data: dict[str, Any], folder: Path) -> None:
    """Make the arms' relative URDF files relative to the scenario file's folder (robot names stay); the
    controller's files (``controller.nn.weights``, ``controller.ilc.feedforward``) are resolved with the planar
    scenarios' (:data:`closedchain.scenario.load.FILE_FIELDS`)."""
    for arm in data.get("arms", []) if isinstance(data.get("arms"), list) else []:
        value = arm.get("urdf") if isinstance(arm, dict) else None
        if isinstance(value, str) and not _named(value) and not Path(value).is_absolute():
            arm["urdf"] = str(folder / value)


def _box_inertia(mass: float, size) -> np.ndarray:
    a, b, c = size
    return mass / 12.0 * np.diag([b * b + c * c, a * a + c * c, a * a + b * b])


def _scaled(chain: SpatialChain, s: float) -> SpatialChain:
    """The chain with every mass and inertia (arms and object) times s."""
    arms = chain.arms._replace(link_mass=chain.arms.link_mass * s, link_inertia=chain.arms.link_inertia * s)
    return chain._replace(arms=arms, obj_mass=chain.obj_mass * s, obj_inertia=chain.obj_inertia * s)


def _sines(terms) -> np.ndarray:
    return np.array([[t.amplitude, t.omega, t.phase] for t in terms], dtype=float).reshape(-1, 3)


def compile_spatial(scenario: SpatialScenario) -> SpatialSystem:
    """Build the plant, the controller and the start state of a spatial scenario.

    Raises:
        ValueError: naming the arm and the field: a URDF that cannot be used (the loader's message names the
            element), q0 of the wrong length, arms with fewer than 6 joints, a start pose where an arm is singular.
    """
    specs, q0 = [], []
    for i, arm in enumerate(scenario.arms):
        where = f"arms[{i}]"
        if arm.urdf is not None:
            base_link, tip_link = arm.base_link or DEFAULT_BASE_LINK, arm.tip_link or DEFAULT_TIP_LINK
            try:
                path = urdf_path(arm.urdf)
            except ValueError as exc:  # an example-robot-data robot: not installed, or no such robot
                raise ValueError(f"{where}.urdf: {exc}") from None
            spec = load_urdf(path, base_link, tip_link, name=f"arm{i + 1}")
            what = f"the arm {arm.urdf!r} from {base_link} to {tip_link}"
        else:
            spec = inline_arm(arm, f"arm{i + 1}", where)
            what = "the inline arm"
        n = len(spec.joints)
        if len(arm.q0) != n:
            raise ValueError(f"{where}.q0: {what} has {n} joints, q0 gives {len(arm.q0)} angles")
        specs.append(replace(spec, base_position=list(arm.base_position), base_rotation=rpy_matrix(arm.base_rpy)))
        q0 += list(arm.q0)
    g = np.array(scenario.gravity, dtype=float)
    arms = build_arms(specs, g)
    q0 = np.array(q0, dtype=float)
    f = frames_at(arms, q0)
    box = scenario.object
    p_WO = f.p_WG.mean(axis=0) + np.array(box.offset)
    R_WO = grasp_line_frame(f.p_WG, g) @ rpy_matrix(box.rpy)
    grasps = [GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(arms.n_arms)]
    inertia = np.diag(box.inertia) if box.inertia is not None else _box_inertia(box.mass, box.size)
    st = scenario.simulation
    chain = build_chain(arms, ObjectSpec(mass=box.mass, inertia=inertia), grasps, g, baumgarte=st.baumgarte,
                        weld_correction=st.weld_correction)
    x0 = np.r_[q0, p_WO, quaternion_of(R_WO)]

    tr = scenario.trajectory
    traj = _trajectory(tr, p_WO, R_WO)
    _, _, v, w, _, _ = traj.evaluate(0.0)
    nu0 = start_velocity(chain, x0, v, w)

    ct = scenario.controller
    model = _scaled(chain, ct.est_scale)
    est = ct.estimate
    if est.object_mass is not None or est.object_inertia is not None:
        m = est.object_mass if est.object_mass is not None else model.obj_mass
        inertia_model = np.diag(est.object_inertia) if est.object_inertia is not None else model.obj_inertia
        check_inertia(m, np.zeros(3), inertia_model, "controller.estimate (object_mass, object_inertia)")
        model = model._replace(obj_mass=float(m), obj_inertia=np.ascontiguousarray(inertia_model, dtype=float))
    law = spatial_ct_settings(model, traj, kp_pos=ct.kp_pos, kd_pos=ct.kd_pos,
                              kp_rot=ct.kp_rot, kd_rot=ct.kd_rot, y_d=ct.y_d, kp_null=ct.kp_null, kd_null=ct.kd_null,
                              q_rest=q0, force_kp=ct.force_kp, force_ki=ct.force_ki, dt=st.dt_ctrl, hold=ct.hold,
                              hold_iterations=ct.hold_iterations)
    settings = RunSettings.make(st.duration, st.h, st.dt_ctrl, project=st.project, on_event=st.on_event,
                                residual_tol=st.residual_tol, singular_tol=st.singular_tol)
    return SpatialSystem(scenario, chain, law, x0, nu0, settings, spatial_sensing(scenario.sensing, chain, settings))


def spatial_sensing(cfg: SpatialSensing, chain: SpatialChain, settings: RunSettings) -> Sensing:
    """The loop's :class:`closedchain.loop.Sensing` of a spatial ``[sensing]``, drawn as a planar one
    (:meth:`closedchain.loop.Sensing.drawn`, the same seed and order): per sample, noise on the joints,
    the object's position (3) and an attitude rotation vector (3), then on the joint rates and the object's twist
    (v, omega); the rotation vectors become the unit quaternions :func:`closedchain.spatial.run.spatial_sense`
    turns the measured attitude by (:func:`attitude_noise`).

    Raises:
        ValueError: a list of torque limits that does not give one per joint.
    """
    nq = chain.nq
    limit = cfg.torque_limit
    if isinstance(limit, list) and len(limit) != nq:
        raise ValueError(f"sensing.torque_limit: needs {nq} value(s) [N m] (one per joint), got {len(limit)}")
    limit = np.full(nq, np.inf) if limit is None else np.broadcast_to(np.asarray(limit, dtype=float), (nq,)).copy()
    z_std = np.r_[np.full(nq, cfg.joint_noise), [cfg.object_noise] * 3, [cfg.object_angle_noise] * 3, 0.0]
    zd_std = np.r_[np.full(nq, cfg.joint_rate_noise), [cfg.object_rate_noise] * 3, [cfg.object_angle_rate_noise] * 3]
    z_step = np.r_[np.full(nq, cfg.joint_resolution), np.zeros(7)]
    sensing = Sensing.drawn(cfg, chain.nc, settings.n_ctrl, z_std, zd_std, z_step, limit)
    return sensing._replace(z_noise=attitude_noise(sensing.z_noise, nq + 3))


def attitude_noise(z_noise: np.ndarray, i: int) -> np.ndarray:
    """``z_noise`` (rows, nx) with the rotation vectors drawn in its columns i, i + 1, i + 2 (world axes [rad];
    column i + 3 unused) replaced by their unit quaternions (cos(|r|/2), sin(|r|/2) r/|r|) in columns i ... i + 3,
    as :func:`closedchain.spatial.run.spatial_sense` applies them (the identity (1, 0, 0, 0) for r = 0)."""
    out = np.array(z_noise, dtype=float)
    r = out[:, i : i + 3]
    angle = np.linalg.norm(r, axis=1)
    scale = np.where(angle > 0.0, np.sin(0.5 * angle) / np.where(angle > 0.0, angle, 1.0), 0.5)
    out[:, i + 1 : i + 4] = r * scale[:, None]
    out[:, i] = np.cos(0.5 * angle)
    return np.ascontiguousarray(out)


def _trajectory(tr: SpatialMotion, p_WO: np.ndarray, R_WO: np.ndarray) -> SpatialTrajectory:
    """The desired motion of ``tr`` starting at the pose (p_WO, R_WO): each sine sum's value at t = 0 is taken off."""
    terms = [_sines(tr.x), _sines(tr.y), _sines(tr.z)]
    n = max(len(t) for t in terms)
    kw: dict[str, Any] = {}
    p0 = p_WO.copy()
    if tr.move is not None:
        kw.update(position_goal=p_WO + np.array(tr.move), position_window=tr.move_window)
    elif n:
        sines = np.zeros((3, n, 3))
        for k, t in enumerate(terms):
            sines[k, : len(t)] = t
            p0[k] -= float(np.sum(t[:, 0] * np.sin(t[:, 2]))) if len(t) else 0.0
        kw.update(position_sines=sines)
    theta0 = 0.0
    if tr.turn is not None:
        kw.update(angle_goal=tr.turn.goal, angle_window=(tr.turn.start, tr.turn.start + tr.turn.duration))
    elif tr.angle:
        angle = _sines(tr.angle)
        theta0 = float(np.sum(angle[:, 0] * np.sin(angle[:, 2])))
        kw.update(angle_sines=angle)
    k = R_WO.T @ (np.array(tr.axis) / np.linalg.norm(tr.axis))  # the world axis, in the start pose's axes
    return spatial_trajectory(p0, R_WO @ _axis_angle(k, -theta0), axis=k, **kw)


def start_velocity(chain: SpatialChain, x: np.ndarray, v, w) -> np.ndarray:
    """nu with the object's twist (v, omega) (world axes) and joint rates that carry every grasp with it (least
    squares: the smallest rates for redundant arms), then put on the welds exactly."""
    nq = chain.nq
    _, J, _ = grasp_terms(chain.arms, x[:nq], np.zeros(nq))
    _, R = pose_of(chain, x)
    qd = np.zeros(nq)
    for a in range(chain.n_arms):
        cols = slice(int(chain.arms.arm_q0[a]), int(chain.arms.arm_q0[a] + chain.arms.arm_nl[a]))
        r = R @ chain.grasp_p[a]
        qd[cols] = np.linalg.lstsq(J[6 * a : 6 * a + 6, cols], np.r_[w, v + np.cross(w, r)], rcond=None)[0]
    return projected(chain, x, np.r_[qd, v, w])[1]


def _axis_angle(k, theta: float) -> np.ndarray:
    k = np.asarray(k, dtype=float)
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * K @ K
