"""Export a planar scenario to MuJoCo's MJCF, so that MuJoCo can serve as an independent plant.

The arms are hinge chains about z in the x-y plane, with the scenario's lengths, masses, centres of mass and
inertias; gravity is the scenario's (along -y for the paper). Joint names are ``arm<i>_joint<j>`` (from 1),
then ``object_x``, ``object_y``, ``object_rot``; their qpos equal our z = [q, x, y, psi] one to one (same zero
angles and signs), so states map directly.

* Weld grasps become weld equality constraints with a stiff ``solref``/``solimp`` (scenario ``[mujoco]``).
* Rolling palms become real contacts: a box on the last link whose face lies on the link's centre line (the
  palm surface of our model), against a sphere of the disc's radius centred in the motion plane (a sphere
  meets the box face in one point, on the plane), with the scenario's friction coefficient, condim 3,
  elliptic cones and noslip iterations, so that slipping and losing contact can really happen.
* Only palm-object pairs collide; the other link geoms are for drawing.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from typing import TYPE_CHECKING

from ..model import ROLLING

if TYPE_CHECKING:  # a type only: the spatial exporter shares MARKER without importing the scenario compiler
    from ..scenario.compile import System

DEPTH = 0.05
"""Half extent of the planar geoms along z [m] (drawing only; the sphere contact lies in the plane)."""
CONTACT_OVERLAP = 1e-9
"""The disc's contact sphere is this much larger than the disc [m], so that the exactly touching start pose
counts as a contact (MuJoCo detects contacts at negative distance only)."""


MARKER = "exported by closedchain"
"""The stamp in every exported file: ``export-mjcf --overwrite`` replaces only a file that holds it."""


def _f(*values: float) -> str:
    return " ".join(repr(float(v)) for v in values)


def joint_names(system: System) -> list[str]:
    """MuJoCo joint names in qpos order: every arm's joints, then the object's three."""
    m = system.model
    names = [f"arm{a + 1}_joint{j + 1}" for a in range(m.n_arms) for j in range(int(m.arm_nl[a]))]
    return names + ["object_x", "object_y", "object_rot"]


def palm_geom_name(arm: int) -> str:
    """Name of arm ``arm``'s (0-based) palm geom."""
    return f"arm{arm + 1}_palm"


def link_body_name(arm: int, link: int) -> str:
    return f"arm{arm + 1}_link{link + 1}"


def export_mjcf(system: System) -> str:
    """The MJCF XML of a compiled scenario (as a string)."""
    sc = system.scenario
    m = system.model
    cfg = sc.mujoco
    mu = sc.contact.mu
    root = ET.Element("mujoco", model=sc.name)
    root.append(ET.Comment(f" {MARKER} from scenario {sc.name!r} "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    option = ET.SubElement(
        root,
        "option",
        timestep=repr(sc.simulation.h / cfg.substeps),
        integrator="RK4",
        gravity=_f(m.gravity[0], m.gravity[1], 0.0),
        cone=cfg.cone,
        jacobian="dense",
        noslip_iterations=str(cfg.noslip_iterations),
        impratio=repr(cfg.impratio),
        tolerance="1e-12",
        iterations="200",
    )
    # solref time constants below 2 h are what makes the welds stiff enough; MuJoCo would clamp them
    ET.SubElement(option, "flag", refsafe="disable")
    world = ET.SubElement(root, "worldbody")
    for a in range(m.n_arms):
        q0, nl = int(m.arm_q0[a]), int(m.arm_nl[a])
        parent = world
        for k in range(nl):
            i = q0 + k
            attrs = {"name": link_body_name(a, k)}
            if k == 0:
                attrs["pos"] = _f(m.arm_base[a, 0], m.arm_base[a, 1], 0.0)
                attrs["quat"] = _f(math.cos(m.arm_base_angle[a] / 2), 0.0, 0.0, math.sin(m.arm_base_angle[a] / 2))
            else:
                attrs["pos"] = _f(m.link_len[i - 1], 0.0, 0.0)
            body = ET.SubElement(parent, "body", **attrs)
            ET.SubElement(
                body, "joint", name=f"arm{a + 1}_joint{k + 1}", type="hinge", axis="0 0 1",
                damping=repr(float(m.joint_damping[i])), armature="0", frictionloss="0",
            )
            inertia = float(m.link_inertia[i])
            # only rotation about z is free, so the x and y inertias never act; equal values keep MuJoCo's
            # triangle inequality satisfied
            ET.SubElement(body, "inertial", pos=_f(m.link_com[i, 0], m.link_com[i, 1], 0.0), mass=repr(float(m.link_mass[i])),
                          diaginertia=_f(inertia, inertia, inertia))
            ET.SubElement(body, "geom", type="capsule", fromto=_f(0, 0, 0, m.link_len[i], 0, 0), size="0.015",
                          contype="0", conaffinity="0", mass="0", rgba="0.3 0.5 0.8 1")
            if k == nl - 1 and m.grasp_type[a] == ROLLING:
                half_t = cfg.palm_thickness / 2
                sigma = float(m.palm_sigma[a])
                # the palm face (towards the object, normal sigma v(phi)) lies on the link's centre line
                ET.SubElement(
                    body, "geom", name=palm_geom_name(a), type="box",
                    pos=_f(m.link_len[i] / 2, -sigma * half_t, 0.0), size=_f(m.link_len[i] / 2, half_t, DEPTH),
                    contype="1", conaffinity="0", condim="3", friction=_f(mu, 0.0, 0.0), mass="0",

                    solref=_f(*cfg.contact_solref), solimp=_f(*cfg.contact_solimp), rgba="0.2 0.2 0.2 1",
                )
            parent = body
    obj = ET.SubElement(world, "body", name="object", pos="0 0 0")
    ET.SubElement(obj, "joint", name="object_x", type="slide", axis="1 0 0", damping="0")
    ET.SubElement(obj, "joint", name="object_y", type="slide", axis="0 1 0", damping="0")
    ET.SubElement(obj, "joint", name="object_rot", type="hinge", axis="0 0 1", damping="0")
    I_o = float(m.obj_inertia)
    ET.SubElement(obj, "inertial", pos="0 0 0", mass=repr(float(m.obj_mass)), diaginertia=_f(I_o, I_o, I_o))
    if sc.object.shape == "disc":
        ET.SubElement(obj, "geom", name="object_disc", type="sphere", size=repr(float(m.obj_radius) + CONTACT_OVERLAP), contype="0",
                      conaffinity="1", condim="3", friction=_f(mu, 0.0, 0.0), mass="0",
                      solref=_f(*cfg.contact_solref), solimp=_f(*cfg.contact_solimp), rgba="0.8 0.6 0.2 1")
    else:
        w, h = sc.object.size
        ET.SubElement(obj, "geom", name="object_box", type="box", size=_f(w / 2, h / 2, DEPTH), contype="0",
                      conaffinity="0", mass="0", rgba="0.8 0.6 0.2 1")
    welds = [a for a in range(m.n_arms) if m.grasp_type[a] != ROLLING]
    if welds:
        eq = ET.SubElement(root, "equality")
        for a in welds:
            nl = int(m.arm_nl[a])
            beta = float(m.weld_beta[a])
            # the object frame seen from the last link: rotated by -beta, its origin at tip - Rot(-beta) r
            c, s = math.cos(-beta), math.sin(-beta)
            r = m.weld_r[a]
            pos = (m.weld_tip[a, 0] - (c * r[0] - s * r[1]), m.weld_tip[a, 1] - (s * r[0] + c * r[1]), 0.0)
            ET.SubElement(
                eq, "weld", name=f"arm{a + 1}_weld", body1=link_body_name(a, nl - 1), body2="object",
                relpose=_f(*pos, math.cos(-beta / 2), 0.0, 0.0, math.sin(-beta / 2)),
                solref=_f(*cfg.weld_solref), solimp=_f(*cfg.weld_solimp),
            )
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"
