"""Load a serial arm from a URDF file (standard library only: ``xml.etree.ElementTree``).

The arm is the chain of joints from a given base link down to a given grasp link (the tip). What is read:

* Joints on the chain: ``revolute``, ``continuous`` (a revolute joint without limits) and ``prismatic`` become the
  arm's joints; ``fixed`` joints are merged away. ``floating`` and ``planar`` joints, ``<mimic>`` joints and any
  other type are refused.
* ``<origin xyz="x y z" rpy="roll pitch yaw">`` places a joint's frame in its parent link's frame (and an
  ``<inertial>`` frame in its link's). The rotation is URDF's fixed-axis roll-pitch-yaw,
  R = Rz(yaw) Ry(pitch) Rx(roll): roll about x, then pitch about the fixed y, then yaw about the fixed z.
* ``<axis xyz>`` (default 1 0 0; normalised, zero refused), ``<limit lower upper>`` (a missing bound reads as
  none), ``<dynamics damping>`` (viscous friction; a non-zero Coulomb ``friction`` is refused: not modelled).
* ``<inertial>``: ``<origin>``, ``<mass value>``, ``<inertia ixx ixy ixz iyy iyz izz>`` about the centre of mass
  in the inertial frame's axes. Every link that a movable joint moves must have one, with a positive mass and a
  symmetric positive-definite inertia satisfying the triangle inequalities.
* Fixed joints: a link fixed to a moving link (on the chain, past the tip, or in a branch hanging off a moving
  link) is merged into it: masses add, the centre of mass is the mass-weighted mean and the inertias add by the
  parallel-axis theorem, I = sum_i [R_i I_i R_i^T + m_i (|d_i|^2 1 - d_i d_i^T)], d_i the offset of link i's
  centre of mass from the merged one; such a link may omit ``<inertial>`` (a massless frame such as ``tool0``).
  Placements across fixed joints compose into the next joint's placement and into the grasp frame. A movable
  joint branching off a moving link is refused (its motion would be lost); everything hanging off the base side
  (the base link and what is fixed to it) is left out, since it does not move.
* Beyond the tip: movable joints below the tip link (a gripper's fingers, ``<mimic>`` or not) are locked at their
  zero position, which must lie within their limits, and what they carry is merged into the last arm link like
  a fixed link. The arm holds its object welded to the grasp frame, so a gripper's own motion is not simulated.

Visuals, collisions (and the meshes they name, ``package://`` or not), transmissions and any other elements are
ignored. Every refusal is a :class:`UrdfError` whose message names the file, the element (``link 'wrist_3'``,
``joint 'elbow'``) and what is allowed.

Robots of the ``example-robot-data`` package (an optional extra, ``pip install 'closedchain[robots]'``) are found by
:func:`robot_data_path`, from the files the installed package lists in its metadata; nothing is downloaded.
"""

from __future__ import annotations

import importlib.metadata
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .arm import ArmSpec, JointSpec, LinkSpec, check_inertia

MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
"""URDF joint types that become arm joints, and the arm joint type each becomes."""
ALLOWED_ON_CHAIN = "revolute, continuous, prismatic or fixed"


class UrdfError(ValueError):
    """A URDF file that cannot be read as a supported serial arm; the message names the file and the element."""


ROBOT_DATA = "example-robot-data"
"""The distribution whose robot descriptions an arm's ``urdf = "example-robot-data:NAME"`` names."""
ROBOT_DATA_EXTRA = "robots"
"""closedchain's optional extra that installs it."""
ROBOT_DATA_FOLDER = "share/example-robot-data/robots/"
"""Where the package keeps its descriptions, under its install prefix."""
ROBOT_DATA_FILES = {
    "panda": "panda_description/urdf/panda.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
}
"""Short names of example-robot-data robots and their files in its robots folder. The Panda's arm runs from
``panda_link0`` to ``panda_hand`` (its fingers, below the hand, are locked); the UR5's from ``base_link`` to
``tool0``."""


class RobotDataMissing(ValueError):
    """An arm names a robot of example-robot-data, which is not installed."""


def robot_data_distribution() -> importlib.metadata.Distribution | None:
    """The installed example-robot-data distribution, or None where it is not installed."""
    try:
        return importlib.metadata.distribution(ROBOT_DATA)
    except importlib.metadata.PackageNotFoundError:
        return None


def robot_data_path(name: str) -> Path:
    """The URDF file of an example-robot-data robot: a short name of :data:`ROBOT_DATA_FILES` (``"panda"``,
    ``"ur5"``) or a file of the package's robots folder (``"ur_description/urdf/ur10_robot.urdf"``).

    The file is found among the files the installed distribution lists (``importlib.metadata``), so no
    site-packages layout is assumed and nothing is downloaded.

    Raises:
        RobotDataMissing: the package is not installed (the message says which extra installs it).
        ValueError: the package has no such robot (the message lists the short names).
    """
    dist = robot_data_distribution()
    if dist is None:
        raise RobotDataMissing(
            f"{ROBOT_DATA}:{name} is a robot of the {ROBOT_DATA} package, which is not installed; install "
            f"closedchain's optional extra {ROBOT_DATA_EXTRA!r}: pip install 'closedchain[{ROBOT_DATA_EXTRA}]' (or "
            f"pip install {ROBOT_DATA})")
    file = ROBOT_DATA_FOLDER + ROBOT_DATA_FILES.get(name, name)
    entries = (dist.files or []) if file.endswith(".urdf") else []
    for entry in entries:
        if entry.as_posix().endswith(file):
            return Path(dist.locate_file(entry))
    raise ValueError(f"{ROBOT_DATA}:{name}: {ROBOT_DATA} {dist.version} has no such robot; give one of "
                     f"{sorted(ROBOT_DATA_FILES)} or a .urdf file of its robots folder, e.g. "
                     f"{ROBOT_DATA_FILES['ur5']!r}")


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's roll-pitch-yaw rotation R = Rz(yaw) Ry(pitch) Rx(roll) (fixed axes x, then y, then z) [-]."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


class _Placement:
    """A rigid placement X_AB = (R, p): v_A = R v_B + p."""

    def __init__(self, R=None, p=None):
        self.R = np.eye(3) if R is None else R
        self.p = np.zeros(3) if p is None else p

    def __mul__(self, other: _Placement) -> _Placement:
        return _Placement(self.R @ other.R, self.p + self.R @ other.p)


class _Reader:
    def __init__(self, path: Path):
        self.path = path
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise UrdfError(f"{path}: cannot be read: {exc}") from None
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise UrdfError(f"{path}: not UTF-8 text (invalid byte at offset {exc.start}); a URDF file must be UTF-8") \
                from None
        try:
            root = ET.fromstring(data)
        except ET.ParseError as exc:
            raise UrdfError(f"{path}: not valid XML: {exc}") from None
        if root.tag != "robot":
            raise UrdfError(f"{path}: the root element is <{root.tag}>; a URDF file has <robot>")
        self.robot_name = root.get("name") or path.stem
        self.links: dict[str, ET.Element] = {}
        for el in root.findall("link"):
            name = el.get("name")
            if not name:
                raise UrdfError(f"{path}: a <link> has no name")
            if name in self.links:
                raise UrdfError(f"{path}: link {name!r} is defined twice; link names must be unique")
            self.links[name] = el
        self.joints: dict[str, ET.Element] = {}
        self.parent_joint: dict[str, str] = {}
        self.child_joints: dict[str, list[str]] = {name: [] for name in self.links}
        for el in root.findall("joint"):
            name = el.get("name")
            if not name:
                raise UrdfError(f"{path}: a <joint> has no name")
            if name in self.joints:
                raise UrdfError(f"{path}: joint {name!r} is defined twice; joint names must be unique")
            self.joints[name] = el
            parent, child = self._link_of(el, "parent"), self._link_of(el, "child")
            if child in self.parent_joint:
                raise UrdfError(f"{path}: joint {name!r}: link {child!r} is already the child of joint "
                                f"{self.parent_joint[child]!r}; a link has at most one parent joint")
            self.parent_joint[child] = name
            self.child_joints[parent].append(name)

    def fail(self, element: str, message: str) -> UrdfError:
        return UrdfError(f"{self.path}: {element}: {message}")

    def _link_of(self, joint: ET.Element, role: str) -> str:
        where = f"joint {joint.get('name')!r}"
        el = joint.find(role)
        if el is None or not el.get("link"):
            raise self.fail(where, f"needs <{role} link='...'/>")
        name = el.get("link")
        if name not in self.links:
            raise self.fail(where, f"{role} link {name!r} does not exist")
        return name

    def require_link(self, name: str, role: str) -> None:
        if name not in self.links:
            raise self.fail(f"link {name!r}", f"does not exist (asked for as the {role} link); links: "
                            f"{sorted(self.links)}")

    def numbers(self, el: ET.Element | None, attr: str, n: int, default, where: str) -> np.ndarray:
        text = None if el is None else el.get(attr)
        if text is None:
            return np.array(default, dtype=np.float64)
        try:
            values = np.array([float(v) for v in text.split()], dtype=np.float64)
        except ValueError:
            raise self.fail(where, f"<{el.tag} {attr}='{text}'> must be {n} number(s)") from None
        if values.shape != (n,) or not np.all(np.isfinite(values)):
            raise self.fail(where, f"<{el.tag} {attr}='{text}'> must be {n} finite number(s)")
        return values

    def origin(self, el: ET.Element, where: str) -> _Placement:
        origin = el.find("origin")
        xyz = self.numbers(origin, "xyz", 3, [0.0, 0.0, 0.0], where)
        rpy = self.numbers(origin, "rpy", 3, [0.0, 0.0, 0.0], where)
        return _Placement(rpy_matrix(rpy), xyz)

    def inertial(self, link: str, *, required: bool):
        """(mass, com, inertia about the com in link axes) of a link, or None for a massless frame."""
        where = f"link {link!r}"
        el = self.links[link].find("inertial")
        if el is None:
            if required:
                raise self.fail(where, "has no <inertial>; every link that a revolute, continuous or prismatic "
                                "joint moves needs <inertial> with <mass> and <inertia>")
            return None
        mass_el, inertia_el = el.find("mass"), el.find("inertia")
        if mass_el is None or inertia_el is None:
            raise self.fail(where, "<inertial> needs both <mass value='...'/> and <inertia ixx= ... izz=/>")
        mass = float(self.numbers(mass_el, "value", 1, [math.nan], where)[0])
        keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        missing = [k for k in keys if inertia_el.get(k) is None]
        if missing:
            raise self.fail(where, f"<inertia> lacks {missing}; it needs all of {list(keys)}")
        ixx, ixy, ixz, iyy, iyz, izz = (float(self.numbers(inertia_el, k, 1, [0.0], where)[0]) for k in keys)
        frame = self.origin(el, where)
        I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        try:
            mass, com, I = check_inertia(mass, frame.p, I, where, allow_zero=not required)
        except ValueError as exc:
            raise UrdfError(f"{self.path}: {exc}; a rigid body's <inertial> needs a positive <mass> and an "
                            "<inertia> that is symmetric positive definite with each principal moment at most the "
                            "sum of the other two") from None
        if mass == 0.0:
            return None
        return mass, com, frame.R @ I @ frame.R.T

    def joint_type(self, name: str) -> str:
        return self.joints[name].get("type", "")

    def child(self, name: str) -> str:
        return self._link_of(self.joints[name], "child")

    def parent(self, name: str) -> str:
        return self._link_of(self.joints[name], "parent")


def _check_locked(urdf: _Reader, joint: str, tip_link: str) -> None:
    """A movable joint below the tip, locked at its zero position: that position must be within its limits."""
    limit = urdf.joints[joint].find("limit")
    if urdf.joint_type(joint) == "continuous" or limit is None:
        return
    where = f"joint {joint!r}"
    lower = float(urdf.numbers(limit, "lower", 1, [-math.inf], where)[0])
    upper = float(urdf.numbers(limit, "upper", 1, [math.inf], where)[0])
    if not lower <= 0.0 <= upper:
        raise urdf.fail(where, f"lies below the tip link {tip_link!r}, so it is locked at its zero position, but "
                        f"<limit lower='{lower}' upper='{upper}'> excludes zero; a locked joint must allow its zero "
                        "position")


def _merge(parts) -> tuple[float, np.ndarray, np.ndarray]:
    """One body from (mass, com, inertia about the com), all in one frame, by the parallel-axis theorem."""
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = np.zeros((3, 3))
    for m, c, I in parts:
        d = c - com
        inertia += I + m * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    return mass, com, 0.5 * (inertia + inertia.T)


def load_urdf(path, base_link: str, tip_link: str, *, name: str | None = None) -> ArmSpec:
    """The serial arm from ``base_link`` to ``tip_link`` of a URDF file, as an :class:`ArmSpec`.

    The base frame is ``base_link``'s frame (the spec's base placement in the world is the identity: change it with
    ``dataclasses.replace``); the grasp frame is ``tip_link``'s frame. Joint and link names are the URDF's (each
    arm link takes the name of the link its joint moves). The module docstring lists what is read and refused.

    Args:
        path: the URDF file.
        base_link: the link fixed to the world where the arm starts.
        tip_link: the link whose frame is the grasp frame.
        name: the arm's name (default: the robot's name).

    Raises:
        UrdfError: naming the file and the element, for any of the refusals in the module docstring, a link that
            does not exist, a tip not below the base, a file that is not UTF-8 or not valid XML.
    """
    urdf = _Reader(Path(path))
    urdf.require_link(base_link, "base")
    urdf.require_link(tip_link, "tip")

    chain: list[str] = []  # joints from the base down to the tip
    link = tip_link
    while link != base_link:
        joint = urdf.parent_joint.get(link)
        if joint is None:
            raise urdf.fail(f"link {tip_link!r}", f"is not below link {base_link!r}: the chain up from it ends at "
                            f"root link {link!r}, so the arm from {base_link!r} does not reach the grasp link")
        if joint in chain:
            raise urdf.fail(f"joint {joint!r}", "closes a loop of joints; a URDF's links must form a tree")
        chain.append(joint)
        link = urdf.parent(joint)
    chain.reverse()

    for joint in chain:
        kind = urdf.joint_type(joint)
        where = f"joint {joint!r}"
        if kind not in MOVABLE and kind != "fixed":
            raise urdf.fail(where, f"is of type {kind!r}; joints on the chain from {base_link!r} to {tip_link!r} "
                            f"must be {ALLOWED_ON_CHAIN}")
        if urdf.joints[joint].find("mimic") is not None:
            raise urdf.fail(where, "has <mimic>: mimic joints are not supported; every joint on the chain must "
                            f"be an independent {ALLOWED_ON_CHAIN} joint")
    if not any(urdf.joint_type(j) in MOVABLE for j in chain):
        raise urdf.fail(f"link {tip_link!r}", f"no revolute, continuous or prismatic joint lies between link "
                        f"{base_link!r} and it; an arm needs at least one")

    joints: list[JointSpec] = []
    bodies: list[list] = []  # per arm link: its parts (mass, com, inertia about the com), in that link's frame

    def carry(link: str, X_body_link: _Placement, skip: str | None, required: bool, beyond: bool = False) -> None:
        """Merge ``link`` and all that is fixed below it (but the chain joint ``skip``) into the last body; below the
        tip (``beyond``) movable joints are locked at zero and merged too."""
        part = urdf.inertial(link, required=required)
        if part is not None:
            m, c, I = part
            R = X_body_link.R
            bodies[-1].append((m, X_body_link.p + R @ c, R @ I @ R.T))
        beyond = beyond or link == tip_link
        for joint in urdf.child_joints[link]:
            if joint == skip:
                continue
            kind = urdf.joint_type(joint)
            if beyond and kind in MOVABLE:
                _check_locked(urdf, joint, tip_link)
            elif kind != "fixed":
                raise urdf.fail(f"joint {joint!r}", f"({kind}) branches off the arm at moving link {link!r}; only "
                                f"fixed joints may branch off the chain from {base_link!r} to {tip_link!r} (their "
                                "links are merged into it); movable joints below the tip link, such as a gripper's "
                                f"fingers, are locked at zero instead (with tip link {link!r}, this one would be)")
            carry(urdf.child(joint), X_body_link * urdf.origin(urdf.joints[joint], f"joint {joint!r}"), None, False,
                  beyond)

    X = _Placement()  # the current chain link's frame in the last body's frame (the base frame at first)
    for i, joint in enumerate(chain):
        el = urdf.joints[joint]
        where = f"joint {joint!r}"
        child = urdf.child(joint)
        nxt = chain[i + 1] if i + 1 < len(chain) else None
        X_joint = X * urdf.origin(el, where)
        kind = urdf.joint_type(joint)
        if kind == "fixed":
            X = X_joint
            if bodies:  # on the base side nothing moves, so nothing is merged
                carry(child, X, nxt, False)
            continue
        axis = urdf.numbers(el.find("axis"), "xyz", 3, [1.0, 0.0, 0.0], where)
        norm = float(np.linalg.norm(axis))
        if norm == 0.0:
            raise urdf.fail(where, "<axis xyz> is zero; a joint axis must be a non-zero vector")
        lower, upper = -math.inf, math.inf
        limit = el.find("limit")
        if kind != "continuous" and limit is not None:
            lower = float(urdf.numbers(limit, "lower", 1, [-math.inf], where)[0])
            upper = float(urdf.numbers(limit, "upper", 1, [math.inf], where)[0])
            if lower > upper:
                raise urdf.fail(where, f"<limit lower='{lower}' upper='{upper}'>: lower must not exceed upper")
        dynamics = el.find("dynamics")
        damping = float(urdf.numbers(dynamics, "damping", 1, [0.0], where)[0])
        if damping < 0.0:
            raise urdf.fail(where, f"<dynamics damping='{damping}'> must be >= 0 (viscous friction)")
        if float(urdf.numbers(dynamics, "friction", 1, [0.0], where)[0]) != 0.0:
            raise urdf.fail(where, "<dynamics friction> (Coulomb friction) is not modelled; only viscous "
                            "<dynamics damping> is: remove friction or set it to 0")
        joints.append(JointSpec(name=joint, type=MOVABLE[kind], axis=axis / norm, rotation=X_joint.R,
                                position=X_joint.p, lower=lower, upper=upper, damping=damping))
        bodies.append([])
        X = _Placement()
        carry(child, X, nxt, True)

    links = []
    for joint, parts in zip(joints, bodies, strict=True):
        mass, com, inertia = _merge(parts)
        links.append(LinkSpec(name=urdf.child(joint.name), mass=mass, com=com, inertia=inertia))
    return ArmSpec(name=name or urdf.robot_name, joints=tuple(joints), links=tuple(links), grasp_rotation=X.R,
                   grasp_position=X.p)
