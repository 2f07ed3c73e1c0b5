"""The scenario schema: every field with its unit, default and allowed range.

A scenario file is TOML; unknown keys and out-of-range values are errors that name the field. Lists
count from 0 in field paths (``arms[1].links[0].mass``); outputs name arms and links from 1.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator


def _not_a_boolean(value):
    # pydantic would read true as 1 and false as 0: a number field must be given a number
    if isinstance(value, bool):
        raise ValueError(f"must be a number, not {str(value).lower()}")
    return value


NoBool = BeforeValidator(_not_a_boolean)


def _quantity(*, gt=None, ge=None, lt=None, le=None):
    return Annotated[float, NoBool, Field(gt=gt, ge=ge, lt=lt, le=le, allow_inf_nan=False)]


# Physical ranges. They are wide (a crane to a micro-manipulator), but they keep every value in the range
# where float64 kinematics and dynamics mean something: 1e30 m or 1e308 kg is a typing error, not a robot.
MAX_LENGTH = 1e3
"""Largest length or position [m]."""
MAX_ANGLE = 1e3
"""Largest angle [rad] (about 160 turns)."""
Length = _quantity(gt=0.0, le=MAX_LENGTH)
NonNegLength = _quantity(ge=0.0, le=MAX_LENGTH)
Position = _quantity(ge=-MAX_LENGTH, le=MAX_LENGTH)
Angle = _quantity(ge=-MAX_ANGLE, le=MAX_ANGLE)
Mass = _quantity(gt=0.0, le=1e6)
Inertia = _quantity(gt=0.0, le=1e9)
Damping = _quantity(ge=0.0, le=1e6)
Gain = _quantity(ge=0.0, le=1e8)
Force = _quantity(ge=-1e6, le=1e6)
TorqueLimit = _quantity(gt=0.0, le=1e6)
Rate = _quantity(ge=0.0, le=1e6)
Velocity = _quantity(ge=-1e3, le=1e3)
Duration = _quantity(gt=0.0, le=1e5)
Scale = _quantity(gt=0.0, le=1e6)
Fraction = _quantity(gt=0.0, lt=1.0)
Count = Annotated[int, NoBool]
HoldForm = Literal["sample", "midpoint"]
"""``controller.hold`` of either family: the form of the computed-torque law (closedchain.control.hold_aware)."""
Sign = Annotated[Literal[-1, 1], NoBool]
MAX_PLANT_STEPS = 10**9
"""Most plant steps one run may take (duration / h): about two hours of compute at 150,000 steps/s."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class Link(_Strict):
    """One rigid link of a planar serial arm, with the revolute joint that drives it."""

    length: Length = Field(description="link length [m]")
    mass: Mass = Field(description="link mass [kg]")
    com: Position | None = Field(None, description="centre of mass along the link from its joint [m]; default length/2")
    com_lateral: Position = Field(0.0, description="centre of mass offset to the link's left [m]")
    inertia: Inertia | None = Field(
        None, description="rotational inertia about the centre of mass [kg m^2]; default mass*length^2/12 (uniform rod)"
    )
    damping: Damping = Field(0.0, description="viscous friction of the joint in the plant [N m s/rad]")


class RollingGrasp(_Strict):
    """The last link is a flat palm rolling without slip on the disc object (docs/model.md §3)."""

    type: Literal["rolling_palm"] = Field("rolling_palm", description="the grasp: rolling_palm (a flat palm rolling "
                                         "without slip on a disc) or weld (the last link fixed to the object)")
    palm_side: Sign = Field(
        description="palm side sigma: +1 the left-hand side of the last link (seen from its joint), -1 the right-hand side [-]"
    )
    phi0: Angle = Field(description="initial absolute palm angle (direction of the last link) [rad]")
    d0: NonNegLength = Field(description="initial contact point, distance from the last joint along the palm [m]")


class WeldGrasp(_Strict):
    """The last link is rigidly attached to the object (three constraints)."""

    type: Literal["weld"] = Field("weld", description="the grasp: rolling_palm (a flat palm rolling without slip on "
                                  "a disc) or weld (the last link fixed to the object)")
    point: tuple[Position, Position] = Field(description="grasp point in the object frame [m]")
    angle: Angle = Field(description="last link's absolute angle minus the object angle psi [rad]")
    tip: tuple[Position, Position] | None = Field(
        None, description="grasp point in the last link's frame (along, lateral) [m]; default (length, 0), the link tip"
    )


class Arm(_Strict):
    """A planar serial arm of revolute joints ending in one grasp."""

    base: tuple[Position, Position] = Field(description="base position [m]")
    base_angle: Angle = Field(0.0, description="direction from which the first joint angle is measured [rad]")
    elbow: Sign = Field(
        description="elbow branch for the start pose: sign of the middle one of the last three joint angles (q_2 of a 3-link arm) [-]"
    )
    posture: list[Angle] = Field(
        default_factory=list,
        description="initial angles of the leading joints that the grasp leaves free (arms with more joints than needed) [rad]",
    )
    links: list[Link] = Field(min_length=3, max_length=32, description="links from base to palm (3 to 32)")
    grasp: RollingGrasp | WeldGrasp = Field(discriminator="type", description="how the last link holds the object")


class ObjectSpec(_Strict):
    """The rigid object held by the arms."""

    shape: Literal["disc", "box"] = Field("disc", description="disc (needed for rolling palms) or box")
    mass: Mass = Field(description="object mass [kg]")
    inertia: Inertia | None = Field(
        None, description="rotational inertia about the centre [kg m^2]; default from the shape (uniform)"
    )
    radius: Length | None = Field(None, description="disc radius [m]")
    size: tuple[Length, Length] | None = Field(None, description="box width and height [m]")
    x: Position = Field(0.0, description="initial centre x [m]")
    y: Position = Field(0.0, description="initial centre y [m]")
    psi: Angle = Field(0.0, description="initial rotation, counter-clockwise [rad]")

    @model_validator(mode="after")
    def _shape_fields(self):
        if self.shape == "disc" and self.radius is None:
            raise ValueError("a disc needs `radius` [m] > 0")
        if self.shape == "box" and self.size is None:
            raise ValueError("a box needs `size` = [width, height] [m], both > 0")
        return self


class Gravity(_Strict):
    magnitude: _quantity(ge=0.0, le=1e3) = Field(9.81, description="gravitational acceleration [m/s^2]; 0 switches gravity off")
    direction: _quantity(ge=-360.0, le=360.0) = Field(-90.0, description="direction of gravity from the +x axis [deg]; -90 points down (-y)")


class Contact(_Strict):
    mu: _quantity(ge=0.0, le=10.0) = Field(0.1, description="Coulomb friction coefficient at rolling palms (checked, not enforced) [-]")


class Simulation(_Strict):
    duration: Duration = Field(2.0, description="simulated time [s]; a whole number of control intervals")
    h: _quantity(ge=1e-7, le=1.0) = Field(1e-3, description="RK4 plant step [s]")
    dt_ctrl: _quantity(ge=1e-7, le=10.0) = Field(1e-2, description="control interval, zero-order hold [s]; a whole number of plant steps")
    baumgarte: Rate = Field(20.0, description="Baumgarte rate omega_b [1/s]; 0 switches stabilisation off")
    project: bool = Field(False, description="project the state onto the constraint manifold after each control interval")
    start: Literal["trajectory", "rest", "velocity"] = Field(
        "trajectory",
        description="initial task velocity: that of the desired trajectory, zero, or `initial_task_velocity`",
    )
    initial_task_velocity: list[Velocity] = Field(
        default_factory=list, description="initial task velocity p_dot(0) for start = 'velocity' [m/s, rad/s]"
    )
    plant: Literal["rigid", "mujoco"] = Field(
        "rigid", description="what is simulated: our constrained rigid-body model, or MuJoCo on the exported model"
    )
    on_event: Literal["continue", "stop"] = Field(
        "continue", description="what a detected event (lost contact, NaN, drift, ...) does to the run"
    )
    residual_tol: _quantity(gt=0.0, le=1.0) = Field(1e-6, description="constraint residual max |g| that counts as drift [m]")
    singular_tol: Fraction = Field(
        1e-3, description="arm conditioning (Hadamard ratio of the wrist Jacobian) below which an arm counts as singular [-]"
    )
    record_every: Count = Field(
        1, ge=1, le=10**6, description="keep every n-th plant step in a run's records and trajectory.csv (1: every "
        "step; the metrics and events see every step whatever it is) [-]",
    )

    @model_validator(mode="after")
    def _grid(self):
        ratio = self.dt_ctrl / self.h
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(f"dt_ctrl / h must be a whole number (got {ratio:.6g})")
        k = self.duration / self.dt_ctrl
        if abs(k - round(k)) > 1e-9 * max(k, 1.0):
            raise ValueError(f"duration / dt_ctrl must be a whole number (got {k:.6g})")
        steps = round(self.duration / self.h)
        if steps > MAX_PLANT_STEPS:
            raise ValueError(f"duration / h = {steps:.3g} plant steps is more than one run may take ({MAX_PLANT_STEPS:.0e}): "
                             "shorten the run or take a longer step h")
        return self


class SineTerm(_Strict):
    amplitude: Position = Field(description="amplitude [m or rad]")
    omega: _quantity(ge=0.0, le=1e4) = Field(description="angular frequency [rad/s]")
    phase: Angle = Field(0.0, description="phase [rad]")


class MinJerk(_Strict):
    goal: Position = Field(description="final value [m or rad]")
    t0: _quantity(ge=0.0, le=1e5) = Field(0.0, description="start time of the move [s]")
    duration: Duration = Field(description="duration of the move [s]")


class CoordinateMotion(_Strict):
    """Desired motion of one task coordinate: offset + sum of sines, or a minimum-jerk move from the start value."""

    offset: Position | None = Field(None, description="constant part [m or rad]; default the initial value")
    sines: list[SineTerm] = Field(default_factory=list, description="sine terms added to the offset")
    minjerk: MinJerk | None = Field(None, description="minimum-jerk point-to-point move (instead of sines)")

    @model_validator(mode="after")
    def _one_kind(self):
        if self.minjerk is not None and self.sines:
            raise ValueError("give either `sines` or `minjerk`, not both")
        return self


class Trajectory(_Strict):
    """Desired task trajectory.

    ``shm``: the paper's straight-line simple harmonic motion, x_d = x0 + sign A sin(w t) and the same in y
    (docs/model.md §6); every other task coordinate holds its initial value. ``general``: per task
    coordinate (names as in the outputs: x, y, psi, phi_<arm>, q_<arm>_<joint>) a `CoordinateMotion`;
    unnamed coordinates hold their initial value.
    """

    type: Literal["shm", "general", "hold"] = Field("shm", description="shm, general or hold (every coordinate constant)")
    amplitude: Position = Field(0.3, description="shm amplitude A [m]")
    omega: _quantity(ge=0.0, le=1e4) = Field(2 * math.pi, description="shm angular frequency [rad/s]")
    sign: Sign = Field(-1, description="shm sign: -1 starts down-left (the paper's form)")
    coordinates: dict[str, CoordinateMotion] = Field(default_factory=dict, description="general: motion per coordinate")
    reach_margin: Annotated[float, NoBool, Field(ge=0.0, lt=1.0, allow_inf_nan=False)] = Field(
        0.05, description="smallest |sin| of each arm's elbow angle allowed along the desired path, checked when the "
        "scenario is compiled (0: only reach is checked) [-]",
    )


class EstimatedModel(_Strict):
    """A full second set of inertial parameters for the controller (overrides est_scale where given)."""

    object_mass: Mass | None = Field(None, description="estimated object mass [kg]")
    object_inertia: Inertia | None = Field(None, description="estimated object inertia [kg m^2]")
    link_mass: list[list[Mass]] | None = Field(None, description="estimated link masses per arm [kg]")
    link_inertia: list[list[Inertia]] | None = Field(None, description="estimated link inertias per arm [kg m^2]")
    joint_damping: list[list[Damping]] | None = Field(None, description="estimated joint friction per arm [N m s/rad]")


class ILC(_Strict):
    """Iterative learning control over trials: a feed-forward torque per sample (docs/controllers.md)."""

    gain: _quantity(gt=0.0, le=2.0) = Field(
        0.8, description="learning gain on the feedback-error update of each sample's torque, in (0, 2] [-]")
    train: bool = Field(True, description="update the table over the run (false: apply a fixed, e.g. loaded, table)")
    feedforward: str | None = Field(None, description="file of the initial table (.npz written by closedchain; default zeros)")


class ReferenceCompensation(_Strict):
    """Output scales of the reference-compensation net (type computed_torque_rc; the net itself is ``nn``)."""

    acc_scale: Scale = Field(1.0, description="scale of the net's task outputs: the move of the task command "
                             "[m/s^2, rad/s^2]")
    force_scale: Scale = Field(1.0, description="scale of the net's internal-force outputs: the move of the force "
                               "command [N]")


class Lewis(_Strict):
    """Lewis, Yesildirek and Liu's stable tuning of the net (type computed_torque_lewis; the net itself is ``nn``)."""

    acc_scale: Scale = Field(1.0, description="scale of the net's outputs: the move of the task command [m/s^2, rad/s^2]")
    F: _quantity(ge=0.0, le=1e6) = Field(
        300.0, description="tuning gain of the output weights, per unit filtered error and second [s/m]")
    G: _quantity(ge=0.0, le=1e6) = Field(
        2.0, description="tuning gain of the hidden weights, per unit filtered error and second [s/m]")
    kappa: _quantity(ge=0.0, le=1e6) = Field(
        0.1, description="e-modification gain: weights decay at F kappa |r| (keeps them bounded) [-]")


class Adaptive(_Strict):
    """Adaptive computed torque: the inertial parameters' scales estimated on line (Slotine-Li; docs/controllers.md)."""

    gain: _quantity(gt=0.0, le=1e4) = Field(
        30.0, description="adaptation gain gamma of the scales phi_p = theta_p / theta_p,est on the normalised "
        "gradient (J^T Y)^T s / (1 + |J^T Y|^2 / y_scale^2) [1/J]")
    y_scale: _quantity(gt=0.0, le=1e6) = Field(
        10.0, description="force scale Y_0 of the step's normalisation: regressors much larger than it slow the "
        "step down [N, N m]")
    train: bool = Field(True, description="adapt the estimates over the run (false: keep them as they start)")
    min_fraction: _quantity(gt=0.0, le=1.0) = Field(
        0.1, description="smallest scale phi_p an estimate may take, in (0, 1]: masses and inertias stay positive [-]")
    initial: str | None = Field(
        None, description="file of the initial estimates (an adaptive_estimates .npz written by closedchain: its last "
        "row; default the controller's model, phi = 1)")


class NeuralNet(_Strict):
    """The online back-propagation compensator added to the computed torque (docs/model.md §7, paper Fig. 2).

    Inputs: for every coordinate in ``inputs`` its desired offset, velocity and acceleration, each scaled to
    [-1, 1] and multiplied by ``input_gain``; then, with ``force_input``, every desired internal force over
    ``force_scale``. One hidden layer of bipolar sigmoids limited to +-0.9; linear outputs, one per joint torque.
    """

    hidden: Count = Field(20, ge=1, le=10000, description="hidden units n_H [-]")
    eta: Fraction = Field(0.05, description="learning rate eta, in (0, 1) [-]")
    tau_scale: Scale = Field(10.0, description="output scale tau_s: tau_NN = tau_s W2 [S; 1] [N m]")
    seed: Count = Field(0, ge=0, le=2**63 - 1, description="seed of numpy.random.default_rng for the hidden weights [-]")
    init_range: _quantity(ge=0.0, le=1e3) = Field(1.0, description="hidden weights drawn uniformly from [-init_range, init_range] [-]")
    inputs: list[str] = Field(
        default_factory=lambda: ["x", "y"],
        description="task coordinates whose desired offset, velocity and acceleration feed the net",
    )
    input_scale: tuple[Scale, Scale, Scale] | None = Field(
        None,
        description="scales of offset, velocity and acceleration inputs [m, m/s, m/s^2]; default (A, A w, A w^2) "
        "of an shm trajectory, else the largest value along the trajectory",
    )
    input_gain: _quantity(gt=0.0, le=1.0) = Field(0.9, description="inputs are scaled into [-input_gain, input_gain] [-]")
    force_input: bool = Field(True, description="feed the desired internal force(s) to the net")
    force_scale: Scale | None = Field(
        None, description="scale of the internal-force inputs [N]; default the largest |f_d| (40 N in the paper)"
    )
    train: bool = Field(True, description="update the weights online (false: a fixed, e.g. loaded, net)")
    training_error: Literal["feedback", "motion", "force"] = Field(
        "feedback",
        description="what trains the net: feedback = the motion error v and the force error e_F (docs/model.md), "
        "motion = v only, force = e_F only",
    )
    weights: str | None = Field(None, description="file of initial weights (.npz written by closedchain)")


class Controller(_Strict):
    """Computed-torque position + internal-force control in object space (docs/model.md §5)."""

    type: Literal["computed_torque", "computed_torque_nn", "computed_torque_rc", "computed_torque_lewis",
                  "computed_torque_ilc", "computed_torque_adaptive", "zero_torque"] = Field(
        "computed_torque",
        description="computed_torque, computed_torque_nn (with the neural compensator), computed_torque_rc (a net "
        "moving the references), computed_torque_lewis (a net with Lewis's stable tuning), computed_torque_ilc (with "
        "iterative learning over trials), computed_torque_adaptive (Slotine-Li adaptive computed torque, the "
        "inertial parameters estimated on line), or zero_torque (passive runs)",
    )
    hold: HoldForm = Field(
        "sample", description="form of the computed-torque law: at the sample (the paper's), or for the middle of "
        "the interval its torque is held over (hold-aware; docs/controllers.md)")
    hold_iterations: Count = Field(
        2, ge=1, le=10, description="hold = midpoint: how often the mid-interval state is predicted and the law solved "
        "again (1: from the sample law's accelerations; each more uses the previous solve's)")
    force_kp: _quantity(ge=0.0, le=100.0) = Field(
        0.0, description="proportional gain of the internal-force PI loop on the force sensor (0: open loop, the "
        "paper's) [-]")
    force_ki: _quantity(ge=0.0, le=1e4) = Field(0.0, description="integral gain of the internal-force PI loop [1/s]")
    kp: Gain | list[Gain] = Field(100.0, description="position gain per task coordinate [1/s^2]")
    kd: Gain | list[Gain] = Field(20.0, description="velocity gain per task coordinate [1/s]")
    est_scale: _quantity(gt=0.0, le=1e3) = Field(
        1.0,
        description="factor on every inertial parameter of the controller's model (joint friction is the plant's "
        "unless `estimate.joint_damping` says otherwise) [-]",
    )
    estimate: EstimatedModel | None = Field(None, description="explicit estimated parameters (instead of est_scale)")
    f_d: Force | list[Force] = Field(
        40.0, description="desired internal force(s) [N]: F12 for two palms, else one per internal-force member"
    )
    nn: NeuralNet = Field(default_factory=NeuralNet, description="the net of types computed_torque_nn, "
                          "computed_torque_rc and computed_torque_lewis")
    reference: ReferenceCompensation = Field(default_factory=ReferenceCompensation,
                                             description="reference compensation (type computed_torque_rc)")
    lewis: Lewis = Field(default_factory=Lewis, description="stable on-line tuning (type computed_torque_lewis)")
    ilc: ILC = Field(default_factory=ILC, description="iterative learning control (type computed_torque_ilc)")
    adaptive: Adaptive = Field(default_factory=Adaptive,
                               description="adaptive computed torque (type computed_torque_adaptive)")


class SensingSettings(_Strict):
    """What the controllers measure and how their torques reach the joints; every option off by default
    (docs/controllers.md). Noise is Gaussian, drawn once per run from ``seed``, one draw per control sample."""

    joint_resolution: _quantity(ge=0.0, le=1.0) = Field(0.0, description="encoder quantisation step of the joint angles (0: none) [rad]")
    joint_noise: _quantity(ge=0.0, le=1.0) = Field(0.0, description="standard deviation of the measured joint angles [rad]")
    joint_rate_noise: _quantity(ge=0.0, le=100.0) = Field(0.0, description="standard deviation of the measured joint rates [rad/s]")
    object_noise: _quantity(ge=0.0, le=1.0) = Field(0.0, description="standard deviation of the measured object position x, y [m]")
    object_angle_noise: _quantity(ge=0.0, le=1.0) = Field(0.0, description="standard deviation of the measured object angle [rad]")
    object_rate_noise: _quantity(ge=0.0, le=100.0) = Field(0.0, description="standard deviation of the measured object velocity [m/s]")
    object_angle_rate_noise: _quantity(ge=0.0, le=100.0) = Field(0.0, description="standard deviation of the measured object angular rate [rad/s]")
    force_noise: _quantity(ge=0.0, le=1e4) = Field(0.0, description="standard deviation of each force-sensor component [N, N m]")
    force_bias: _quantity(ge=-1e4, le=1e4) = Field(0.0, description="bias of each force-sensor component [N, N m]")
    force_average: bool = Field(False, description="the force sensor reports the mean over the control interval that just ended of readings at every plant step (trapezoidal rule), instead of one reading at the sample")
    delay: bool = Field(False, description="apply each torque one control interval late (a one-sample computation delay)")
    torque_limit: TorqueLimit | list[TorqueLimit] | None = Field(None, description="largest |torque| of each joint, one value or one per joint (none: unlimited) [N m]")
    seed: Count = Field(0, ge=0, le=2**63 - 1, description="seed of numpy.random.default_rng for the noise [-]")


class MujocoSettings(_Strict):
    """How a scenario is exported to MuJoCo (the independent plant; see docs/mujoco.md)."""

    contact_solref: tuple[_quantity(ge=1e-6, le=10.0), _quantity(gt=0.0, le=100.0)] = Field(
        (0.0002, 1.0), description="palm-disc contact solref (time constant [s], damping ratio [-])"
    )
    contact_solimp: tuple[Fraction, Fraction, Length] = Field(
        (0.9, 0.95, 0.001), description="palm-disc contact solimp (d0 [-], d_width [-], width [m])"
    )
    weld_solref: tuple[_quantity(ge=1e-6, le=10.0), _quantity(gt=0.0, le=100.0)] = Field(
        (0.0002, 1.0), description="weld solref (time constant [s], damping ratio [-])"
    )
    weld_solimp: tuple[Fraction, Fraction, Length] = Field(
        (0.9999, 0.9999, 0.001), description="weld solimp (d0 [-], d_width [-], width [m])"
    )
    cone: Literal["elliptic", "pyramidal"] = Field("elliptic", description="MuJoCo friction cone")
    noslip_iterations: Count = Field(0, ge=0, le=1000, description="MuJoCo noslip iterations (a post-pass on friction forces; no effect with elliptic cones)")
    impratio: _quantity(ge=1e-3, le=1e3) = Field(
        1.0, description="ratio of frictional to normal constraint impedance (elliptic cones; > 1 makes friction harder) [-]"
    )
    substeps: Count = Field(10, ge=1, le=1000, description="MuJoCo steps per plant step h (MuJoCo's timestep is h / substeps)")
    palm_thickness: _quantity(gt=0.0, le=1.0) = Field(0.02, description="thickness of the palm box behind the palm surface [m]")
    slip_tol: _quantity(gt=0.0, le=10.0) = Field(1e-3, description="tangential velocity at a palm counted as slip [m/s]")


class Scenario(_Strict):
    """A whole closed-chain scenario."""

    name: str = Field("custom", min_length=1, max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$",
                      description="scenario name: letters, digits and _ . + - (it names the default output folder)")
    description: str = Field("", description="one line about the scenario")
    simulation: Simulation = Field(default_factory=Simulation)
    gravity: Gravity = Field(default_factory=Gravity)
    contact: Contact = Field(default_factory=Contact)
    object: ObjectSpec
    arms: list[Arm] = Field(min_length=1, max_length=16, description="the arms, each holding the object (1 to 16)")
    controller: Controller = Field(default_factory=Controller)
    trajectory: Trajectory = Field(default_factory=Trajectory)
    mujoco: MujocoSettings = Field(default_factory=MujocoSettings, description="export to MuJoCo")
    sensing: SensingSettings = Field(default_factory=SensingSettings, description="measurement and actuation")

    @model_validator(mode="after")
    def _grasps_fit_object(self):
        for i, arm in enumerate(self.arms):
            if arm.grasp.type == "rolling_palm":
                if self.object.shape != "disc":
                    raise ValueError(f"arms[{i}].grasp: a rolling palm needs object.shape = 'disc'")
                if arm.grasp.d0 > arm.links[-1].length:
                    raise ValueError(
                        f"arms[{i}].grasp.d0 = {arm.grasp.d0} m lies off the palm: allowed 0 ... {arm.links[-1].length} m"
                    )
            free = len(arm.links) - 3
            if len(arm.posture) != free:
                raise ValueError(
                    f"arms[{i}].posture needs {free} angle(s) [rad] for its {len(arm.links)} joints "
                    f"(joints beyond the 3 the grasp uses), got {len(arm.posture)}"
                )
        return self
