"""Spatial serial arms as data: the per-arm specifications people write, and the flat record kernels read.

An arm is a chain of n joints, each moving one link. Joint k's frame J_k sits at a fixed placement in the frame
of the link before it (the arm's base frame B for the first joint); the joint moves its link about (revolute) or
along (prismatic) a unit axis fixed in J_k, and the link's frame L_k is J_k after that motion:

    X_W,L_k = X_W,L_{k-1} X_L_{k-1},J_k X_motion(axis_k, q_k),   X_W,L_0 := X_W,B,

with X_motion a rotation by q_k about the axis or a translation q_k axis. The arm's grasp frame G is a fixed
placement in the last link's frame. A placement X_A,B = (R_AB, p_AB) maps B-coordinates to A-coordinates,
v_A = R_AB v_B + p_AB. Each link carries a mass, a centre of mass and an inertia about that centre, both in the
link's frame. docs/spatial.md gives the conventions in full.

:class:`ArmSpec` (with :class:`JointSpec` and :class:`LinkSpec`) is the human-facing form, built in Python or
by :func:`closedchain.spatial.urdf.load_urdf`; :func:`build_arms` validates any number of them once and packs
them into one :class:`SpatialArms`, flat float64 and int64 arrays with the arms' joints one after the other
(arm a owns joints ``arm_q0[a] ... arm_q0[a] + arm_nl[a] - 1``), which the kernels of
:mod:`closedchain.spatial.dynamics` take.

Legend of frame letters in names: W world, B arm base, P a joint's parent link, J joint, L link, G grasp.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import NamedTuple

import numpy as np

REVOLUTE = 0
PRISMATIC = 1
JOINT_TYPES = {"revolute": REVOLUTE, "prismatic": PRISMATIC}

UNIT_TOL = 1e-9
"""How far from 1 a unit axis's norm, and from the identity R^T R, may be [-] (a value written with ~10 digits)."""
INERTIA_REL_TOL = 1e-12
"""Symmetry and triangle-inequality slack relative to the inertia's trace [-] (rounding of a sum of products)."""

DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
"""Gravitational acceleration used when none is given [m/s^2]: along -z of the world."""


def identity3() -> np.ndarray:
    """A fresh 3 x 3 identity (the default rotation of a spec's placement)."""
    return np.eye(3)


def zero3() -> np.ndarray:
    """A fresh zero 3-vector (the default position of a spec's placement)."""
    return np.zeros(3)


@dataclass(frozen=True)
class JointSpec:
    """One joint of an arm and the placement of its frame in the frame of the link before it."""

    name: str
    """Joint name (used in error messages)."""
    type: str
    """``"revolute"`` or ``"prismatic"``."""
    axis: Sequence[float]
    """(3,) unit axis in the joint frame [-]."""
    rotation: Sequence[Sequence[float]] = field(default_factory=identity3)
    """(3, 3) R_PJ: rotation of the joint frame in its parent link's frame (the base frame for the first joint)."""
    position: Sequence[float] = field(default_factory=zero3)
    """(3,) p_PJ: origin of the joint frame in its parent link's frame [m]."""
    lower: float = -math.inf
    """Lower joint limit [rad or m] (kept for controllers; the dynamics do not enforce it)."""
    upper: float = math.inf
    """Upper joint limit [rad or m]."""
    damping: float = 0.0
    """Viscous joint friction: the torque (force) -damping * qd [N m s/rad or N s/m]."""


@dataclass(frozen=True)
class LinkSpec:
    """The rigid body a joint moves, in that joint's link frame."""

    name: str
    """Link name (used in error messages)."""
    mass: float
    """Mass [kg], positive."""
    com: Sequence[float]
    """(3,) centre of mass in the link frame [m]."""
    inertia: Sequence[Sequence[float]]
    """(3, 3) rotational inertia about the centre of mass, in link-frame axes [kg m^2]: symmetric positive
    definite, each principal moment at most the sum of the other two."""


@dataclass(frozen=True)
class ArmSpec:
    """A serial arm: joints and links in chain order, its base in the world and its grasp frame."""

    name: str
    """Arm name (used in error messages)."""
    joints: Sequence[JointSpec]
    """The n joints, base to tip."""
    links: Sequence[LinkSpec]
    """The n links; link k is moved by joint k."""
    base_rotation: Sequence[Sequence[float]] = field(default_factory=identity3)
    """(3, 3) R_WB: the base frame's rotation in the world."""
    base_position: Sequence[float] = field(default_factory=zero3)
    """(3,) p_WB: the base frame's origin in the world [m]."""
    grasp_rotation: Sequence[Sequence[float]] = field(default_factory=identity3)
    """(3, 3) R_LG: the grasp frame's rotation in the last link's frame."""
    grasp_position: Sequence[float] = field(default_factory=zero3)
    """(3,) p_LG: the grasp frame's origin in the last link's frame [m]."""


class SpatialArms(NamedTuple):
    """Flat record of any number of spatial serial arms. Every array is float64 or int64; treat it as read-only.

    Joints and links share one index: joint k moves link k, and arm a owns indices
    ``arm_q0[a] ... arm_q0[a] + arm_nl[a] - 1`` in chain order, which are also its entries of q.
    """

    n_arms: int
    """Number of arms."""
    nq: int
    """Total number of joints (= links) of all arms."""
    arm_q0: np.ndarray
    """(n_arms,) index of each arm's first joint."""
    arm_nl: np.ndarray
    """(n_arms,) number of joints (= links) of each arm."""
    arm_base_R: np.ndarray
    """(n_arms, 3, 3) R_WB: rotation of each arm's base frame in the world [-]."""
    arm_base_p: np.ndarray
    """(n_arms, 3) p_WB: origin of each arm's base frame in the world [m]."""
    arm_grasp_R: np.ndarray
    """(n_arms, 3, 3) R_LG: rotation of the grasp frame in the arm's last link frame [-]."""
    arm_grasp_p: np.ndarray
    """(n_arms, 3) p_LG: origin of the grasp frame in the arm's last link frame [m]."""
    joint_type: np.ndarray
    """(nq,) REVOLUTE or PRISMATIC."""
    joint_axis: np.ndarray
    """(nq, 3) unit joint axis in the joint frame [-]."""
    joint_R: np.ndarray
    """(nq, 3, 3) R_PJ: rotation of the joint frame in its parent link's frame (the base for a first joint) [-]."""
    joint_p: np.ndarray
    """(nq, 3) p_PJ: origin of the joint frame in its parent link's frame [m]."""
    joint_lower: np.ndarray
    """(nq,) lower joint limits [rad or m] (-inf: none)."""
    joint_upper: np.ndarray
    """(nq,) upper joint limits [rad or m] (+inf: none)."""
    joint_damping: np.ndarray
    """(nq,) viscous joint friction [N m s/rad or N s/m]."""
    link_mass: np.ndarray
    """(nq,) link masses [kg]."""
    link_com: np.ndarray
    """(nq, 3) centre of mass in the link frame [m]."""
    link_inertia: np.ndarray
    """(nq, 3, 3) rotational inertia about the centre of mass, in link-frame axes [kg m^2]."""
    gravity: np.ndarray
    """(3,) gravitational acceleration in the world [m/s^2]."""


# --- validation -------------------------------------------------------------------------------------------------


def checked_array(value, shape: tuple[int, ...], where: str, what: str) -> np.ndarray:
    """``value`` as a float64 array of ``shape`` with finite entries; a ValueError naming ``where`` and ``what``
    otherwise."""
    try:
        out = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {what} must be numbers of shape {shape}: {exc}") from None
    if out.shape != shape:
        raise ValueError(f"{where}: {what} must have shape {shape}, got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{where}: {what} must be finite, got {out.tolist()}")
    return out


def check_rotation(value, where: str, what: str) -> np.ndarray:
    """``value`` as a (3, 3) rotation matrix, or a ValueError naming ``where`` and ``what``."""
    R = checked_array(value, (3, 3), where, what)
    if np.max(np.abs(R.T @ R - np.eye(3))) > UNIT_TOL or np.linalg.det(R) <= 0.0:
        raise ValueError(f"{where}: {what} must be a rotation matrix (R^T R = 1 within {UNIT_TOL:g}, det R = +1)")
    return R


def check_inertia(mass, com, inertia, where: str, *, allow_zero: bool = False) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, com, inertia) checked as a rigid body's, or a ValueError naming ``where`` and the field.

    A rigid body has a positive mass and an inertia about its centre of mass that is symmetric positive definite
    with principal moments I_1, I_2, I_3 satisfying I_i <= I_j + I_k (the triangle inequalities; equality for a
    flat plate). ``allow_zero`` also accepts a massless body with zero inertia (a frame with no body).
    """
    try:
        m = float(mass)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: mass must be a number [kg], got {mass!r}") from None
    c = checked_array(com, (3,), where, "com")
    I = checked_array(inertia, (3, 3), where, "inertia")
    if not math.isfinite(m) or m < 0.0 or (m == 0.0 and not allow_zero):
        raise ValueError(f"{where}: mass must be positive and finite [kg], got {m!r}")
    scale = max(float(np.trace(np.abs(I))), 1e-300)
    if np.max(np.abs(I - I.T)) > INERTIA_REL_TOL * scale:
        raise ValueError(f"{where}: inertia must be symmetric, got {I.tolist()}")
    I = 0.5 * (I + I.T)
    if m == 0.0:
        if np.any(I != 0.0):
            raise ValueError(f"{where}: a massless body must have zero inertia, got {I.tolist()}")
        return m, c, I
    moments = np.linalg.eigvalsh(I)
    if moments[0] <= 0.0:
        raise ValueError(f"{where}: inertia must be positive definite [kg m^2], principal moments {moments.tolist()}")
    slack = INERTIA_REL_TOL * float(np.sum(moments))
    if moments[2] > moments[0] + moments[1] + slack:
        raise ValueError(
            f"{where}: inertia violates the triangle inequality (each principal moment at most the sum of the other "
            f"two), principal moments {moments.tolist()}")
    return m, c, I


def spec_from_mapping(cls, data, where: str):
    """``data`` as the dataclass ``cls``: an instance as it is, a mapping by its fields (unknown keys refused)."""
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise ValueError(f"{where}: expected a {cls.__name__} or a dict, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; allowed: {sorted(known)}")
    try:
        return cls(**data)
    except TypeError as exc:
        raise ValueError(f"{where}: {exc}") from None


def arm_from_dict(data, index: int = 0) -> ArmSpec:
    """An :class:`ArmSpec` from a dict (joints and links as lists of dicts); unknown keys are errors."""
    where = f"arm {index}"
    if isinstance(data, Mapping) and "name" in data:
        where = f"arm {data['name']!r}"
    arm = spec_from_mapping(ArmSpec, data, where)
    where = f"arm {arm.name!r}"
    joints = tuple(spec_from_mapping(JointSpec, j, f"{where}, joint {i}") for i, j in enumerate(arm.joints))
    links = tuple(spec_from_mapping(LinkSpec, ln, f"{where}, link {i}") for i, ln in enumerate(arm.links))
    return ArmSpec(arm.name, joints, links, arm.base_rotation, arm.base_position, arm.grasp_rotation,
                   arm.grasp_position)


def _check_joint(joint: JointSpec, where: str) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    if joint.type not in JOINT_TYPES:
        raise ValueError(f"{where}: type must be one of {sorted(JOINT_TYPES)}, got {joint.type!r}")
    axis = checked_array(joint.axis, (3,), where, "axis")
    if abs(np.linalg.norm(axis) - 1.0) > UNIT_TOL:
        raise ValueError(f"{where}: axis must be a unit vector (norm 1 within {UNIT_TOL:g}), got norm "
                         f"{np.linalg.norm(axis):.12g}")
    R = check_rotation(joint.rotation, where, "rotation")
    p = checked_array(joint.position, (3,), where, "position")
    try:
        lower, upper, damping = float(joint.lower), float(joint.upper), float(joint.damping)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: lower, upper and damping must be numbers") from None
    if math.isnan(lower) or math.isnan(upper) or lower > upper:
        raise ValueError(f"{where}: limits must satisfy lower <= upper (+-inf for none), got [{lower}, {upper}]")
    if not math.isfinite(damping) or damping < 0.0:
        raise ValueError(f"{where}: damping must be finite and >= 0 [N m s/rad or N s/m], got {damping}")
    return JOINT_TYPES[joint.type], axis, R, p, lower, upper, damping


def build_arms(arms: Sequence[ArmSpec | Mapping], gravity: Sequence[float] = DEFAULT_GRAVITY) -> SpatialArms:
    """Validate arm specifications (or dicts of their fields) and pack them into one :class:`SpatialArms`.

    Args:
        arms: the arms, in the order their joints take in q; each an :class:`ArmSpec` or a dict of its fields
            (joints and links as :class:`JointSpec` / :class:`LinkSpec` or dicts).
        gravity: (3,) gravitational acceleration in the world [m/s^2].

    Raises:
        ValueError: naming the arm, the joint or link and the field, for a non-unit axis, a matrix that is not a
            rotation, a non-positive mass, an inertia that is not symmetric positive definite or breaks the
            triangle inequalities, limits out of order, negative damping, or a value that is not finite.
    """
    specs = [arm_from_dict(arm, i) for i, arm in enumerate(arms)]
    if not specs:
        raise ValueError("build_arms: at least one arm is needed")
    names = [arm.name for arm in specs]
    if len(set(names)) != len(names):
        raise ValueError(f"build_arms: arm names must be unique, got {names}")
    g = checked_array(gravity, (3,), "build_arms", "gravity")

    cols: dict[str, list] = {k: [] for k in (
        "arm_nl", "arm_base_R", "arm_base_p", "arm_grasp_R", "arm_grasp_p", "joint_type", "joint_axis", "joint_R",
        "joint_p", "joint_lower", "joint_upper", "joint_damping", "link_mass", "link_com", "link_inertia")}
    for arm in specs:
        where = f"arm {arm.name!r}"
        if len(arm.joints) == 0 or len(arm.joints) != len(arm.links):
            raise ValueError(f"{where}: needs at least one joint and as many links as joints, got "
                             f"{len(arm.joints)} joints and {len(arm.links)} links")
        cols["arm_nl"].append(len(arm.joints))
        cols["arm_base_R"].append(check_rotation(arm.base_rotation, where, "base_rotation"))
        cols["arm_base_p"].append(checked_array(arm.base_position, (3,), where, "base_position"))
        cols["arm_grasp_R"].append(check_rotation(arm.grasp_rotation, where, "grasp_rotation"))
        cols["arm_grasp_p"].append(checked_array(arm.grasp_position, (3,), where, "grasp_position"))
        for joint, link in zip(arm.joints, arm.links, strict=True):
            kind, axis, R, p, lower, upper, damping = _check_joint(joint, f"{where}, joint {joint.name!r}")
            m, c, I = check_inertia(link.mass, link.com, link.inertia, f"{where}, link {link.name!r}")
            for key, value in (("joint_type", kind), ("joint_axis", axis), ("joint_R", R), ("joint_p", p),
                               ("joint_lower", lower), ("joint_upper", upper), ("joint_damping", damping),
                               ("link_mass", m), ("link_com", c), ("link_inertia", I)):
                cols[key].append(value)

    def f64(values, shape):
        return np.ascontiguousarray(np.array(values, dtype=np.float64).reshape(shape))

    arm_nl = np.array(cols["arm_nl"], dtype=np.int64)
    n_arms, nq = len(specs), int(arm_nl.sum())
    return SpatialArms(
        n_arms=n_arms,
        nq=nq,
        arm_q0=np.concatenate([[0], np.cumsum(arm_nl)[:-1]]).astype(np.int64),
        arm_nl=arm_nl,
        arm_base_R=f64(cols["arm_base_R"], (n_arms, 3, 3)),
        arm_base_p=f64(cols["arm_base_p"], (n_arms, 3)),
        arm_grasp_R=f64(cols["arm_grasp_R"], (n_arms, 3, 3)),
        arm_grasp_p=f64(cols["arm_grasp_p"], (n_arms, 3)),
        joint_type=np.array(cols["joint_type"], dtype=np.int64),
        joint_axis=f64(cols["joint_axis"], (nq, 3)),
        joint_R=f64(cols["joint_R"], (nq, 3, 3)),
        joint_p=f64(cols["joint_p"], (nq, 3)),
        joint_lower=f64(cols["joint_lower"], (nq,)),
        joint_upper=f64(cols["joint_upper"], (nq,)),
        joint_damping=f64(cols["joint_damping"], (nq,)),
        link_mass=f64(cols["link_mass"], (nq,)),
        link_com=f64(cols["link_com"], (nq, 3)),
        link_inertia=f64(cols["link_inertia"], (nq, 3, 3)),
        gravity=g,
    )
