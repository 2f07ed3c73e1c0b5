"""The spatial closed chain: arms welded to one free rigid object, and its KKT forward dynamics (compiled).

State and conventions (docs/spatial.md, "The closed chain"):

* configuration x (nq + 7,) = [q (nq); p_WO (3); quaternion of R_WO (4), (w, x, y, z), unit];
* velocity nu (nq + 6,) = [qd (nq); v_WO (3); omega_WO (3)]: the world-frame velocity of the object's centre
  of mass and the object's angular velocity in **world** axes. The configuration moves as
  pdot = v,  quaternion-dot = 1/2 [0; omega] (x) quaternion  (Hamilton product, world omega on the left);
  :func:`configuration_rate` writes this map, :func:`integrate_pose` the exact step for constant nu;
* the object O has its frame at its centre of mass; arm a's grasp frame G_a is welded to the frame O_a fixed in
  the object at X_O,Oa = (R_O,Oa, p_O,Oa).

Weld a, 6 rows, [angular; linear] like every spatial 6-vector, object minus arm:

    g_a = [1/2 vee(E - E^T);  p_W,Oa - p_WG],     E = R_W,Oa R_WG^T,

so g_a = 0 exactly when the frames coincide (for misalignments below 180 deg). Its rate is the relative twist,
A_a nu = [omega_O - omega_G; v_Oa - v_G], with
    A_a = [-J_a | 0, I; I, -[r_a]x]     (object columns v, omega; r_a = p_W,Oa - p_WO),
which is the exact Jacobian of the position rows and of the orientation rows at E = 1 (elsewhere it differs
from d(vee)/dt by O(|g|), which only the Baumgarte term and the projection see). Adot nu (at nudot = 0):
    [-Jdot qd_ang;  omega x (omega x r_a) - Jdot qd_lin].

Equations of motion (the planar docs/model.md §4.1, in 3-D):

    M nudot + h = S tau + A^T lam,     A nudot = -Adot nu - 2 w_b A nu - w_b^2 g,
    M = blockdiag(M_arms(q), m 1, I_W),  I_W = R_WO I_O R_WO^T,  h = [h_arms; -m g; omega x I_W omega].

lam_a (6,) = [n_a; f_a] is the wrench that arm a applies to the object at the point p_W,Oa, in world axes
(moment about that point, then force); the arm receives its opposite. The KKT system [[M, -A^T], [A, 0]]
[nudot; lam] = [S tau - h; c] is solved by Cholesky factors: L L^T = M (block by block: each arm, the object),
then the Schur complement A M^-1 A^T = Y Y^T with Y = A L^-T (weld a's rows touch only arm a and the object).

Legend of frame letters: W world, O object (its centre of mass), Oa the object's grasp frame of arm a, G an arm's
grasp frame; see :mod:`closedchain.spatial.arm` for the arms' letters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..kinematics import cholesky_block, cholesky_inplace, cholesky_solve
from .arm import (DEFAULT_GRAVITY, SpatialArms, build_arms, check_inertia, check_rotation, checked_array, identity3,
                  spec_from_mapping, zero3)
from .dynamics import (
    SpatialFrames,
    SpatialWork,
    arm_terms,
    dynamics_workspace,
    forward_kinematics,
    frames_workspace,
)

DEFAULT_BAUMGARTE = 20.0
"""Baumgarte rate w_b used when none is given [1/s] (the planar scenarios' default)."""
DEFAULT_WELD_CORRECTION = True
"""Whether RK4 steps end with Newton steps onto the welds when not said otherwise (:func:`correct_welds`)."""
WELD_CORRECTION_TOL = 1e-10
"""max |g| [-, m] below which :func:`correct_welds` stops: ten times under the 1e-9 m the step is held to."""
WELD_CORRECTION_STEPS = 3
"""Most Newton steps :func:`correct_welds` takes after one RK4 step (one or two are needed; observed)."""


# --- data ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ObjectSpec:
    """The free rigid object; its frame O sits at its centre of mass."""

    mass: float
    """Mass [kg], positive."""
    inertia: Sequence[Sequence[float]]
    """(3, 3) rotational inertia about the centre of mass in the object's axes [kg m^2]: symmetric positive
    definite, each principal moment at most the sum of the other two."""
    name: str = "object"
    """Name (used in error messages)."""


@dataclass(frozen=True)
class GraspSpec:
    """A weld: the object frame O_a that arm a's grasp frame G is welded to, placed in the object's frame."""

    rotation: Sequence[Sequence[float]] = field(default_factory=identity3)
    """(3, 3) R_O,Oa [-]."""
    position: Sequence[float] = field(default_factory=zero3)
    """(3,) p_O,Oa from the centre of mass [m]."""


class SpatialChain(NamedTuple):
    """Flat record of arms welded to one free object. Treat it as read-only; gravity is ``arms.gravity``."""

    arms: SpatialArms
    """The arms (their ``gravity`` is the chain's)."""
    n_arms: int
    """Number of arms (= welds)."""
    nq: int
    """Number of joints."""
    nx: int
    """Size of the configuration x, nq + 7."""
    nv: int
    """Size of the velocity nu, nq + 6."""
    nc: int
    """Number of constraint rows, 6 n_arms."""
    obj_mass: float
    """Object mass [kg]."""
    obj_inertia: np.ndarray
    """(3, 3) object inertia about its centre of mass, object axes [kg m^2]."""
    grasp_R: np.ndarray
    """(n_arms, 3, 3) R_O,Oa: rotation of arm a's object grasp frame in the object frame [-]."""
    grasp_p: np.ndarray
    """(n_arms, 3) p_O,Oa: its origin from the centre of mass, object axes [m]."""
    baumgarte: float
    """Baumgarte rate w_b (0 switches the stabilisation off) [1/s]."""
    weld_correction: bool
    """Whether each RK4 step ends with Newton steps of the configuration onto the welds (:func:`correct_welds`)."""


def build_chain(arms, obj, grasps, gravity: Sequence[float] = DEFAULT_GRAVITY, *,
                baumgarte: float = DEFAULT_BAUMGARTE,
                weld_correction: bool = DEFAULT_WELD_CORRECTION) -> SpatialChain:
    """Validate and pack arms, an object and one weld per arm into a :class:`SpatialChain`.

    Args:
        arms: a :class:`SpatialArms`, or arm specifications for :func:`closedchain.spatial.build_arms`.
        obj: an :class:`ObjectSpec` or a dict of its fields.
        grasps: one :class:`GraspSpec` (or dict) per arm, in the arms' order.
        gravity: (3,) gravitational acceleration in the world [m/s^2] (replaces that of a given SpatialArms).
        baumgarte: Baumgarte rate w_b >= 0 [1/s].
        weld_correction: end each RK4 step with Newton steps of x onto the welds (:func:`correct_welds`).

    Raises:
        ValueError: naming the object or grasp and the field: non-positive mass, an inertia that is not symmetric
            positive definite or breaks the triangle inequalities, a grasp rotation that is not a rotation, a
            value that is not finite, a wrong number of grasps, unknown dict keys, or a negative Baumgarte rate.
    """
    g = checked_array(gravity, (3,), "build_chain", "gravity")
    arms = arms._replace(gravity=g) if isinstance(arms, SpatialArms) else build_arms(arms, g)
    spec = spec_from_mapping(ObjectSpec, obj, "object")
    m, _, inertia = check_inertia(spec.mass, np.zeros(3), spec.inertia, f"object {spec.name!r}")
    grasps = list(grasps)
    if len(grasps) != arms.n_arms:
        raise ValueError(f"build_chain: grasps must have one entry per arm ({arms.n_arms}), got {len(grasps)}")
    R, p = [], []
    for a, grasp in enumerate(grasps):
        where = f"grasp {a}"
        grasp = spec_from_mapping(GraspSpec, grasp, where)
        R.append(check_rotation(grasp.rotation, where, "rotation"))
        p.append(checked_array(grasp.position, (3,), where, "position"))
    try:
        wb = float(baumgarte)
    except (TypeError, ValueError):
        raise ValueError(f"build_chain: baumgarte must be a number [1/s], got {baumgarte!r}") from None
    if not np.isfinite(wb) or wb < 0.0:
        raise ValueError(f"build_chain: baumgarte must be finite and >= 0 [1/s], got {wb}")
    n, nq = arms.n_arms, arms.nq
    return SpatialChain(arms=arms, n_arms=n, nq=nq, nx=nq + 7, nv=nq + 6, nc=6 * n, obj_mass=m,
                        obj_inertia=np.ascontiguousarray(inertia), grasp_R=np.ascontiguousarray(np.array(R)),
                        grasp_p=np.ascontiguousarray(np.array(p)), baumgarte=wb,
                        weld_correction=bool(weld_correction))


class ChainWork(NamedTuple):
    """Work arrays of the chain kernels; after :func:`kkt_accel` the terms at (x, nu) (contents otherwise scratch)."""

    frames: SpatialFrames
    """The arms' frames at q."""
    work: SpatialWork
    """The arms' dynamics scratch."""
    R_WO: np.ndarray
    """(3, 3) object rotation [-]."""
    M: np.ndarray
    """(nv, nv) mass matrix; after :func:`kkt_factor` each arm's diagonal block holds (lower triangle) its
    Cholesky factor, the object's block stays M [kg, kg m, kg m^2]."""
    h: np.ndarray
    """(nv,) bias [N m, N]."""
    J: np.ndarray
    """(nc, nq) the arms' grasp Jacobian."""
    jdqd: np.ndarray
    """(nc,) the arms' Jdot qd [rad/s^2, m/s^2]."""
    g: np.ndarray
    """(nc,) constraint residual [-, m]."""
    A: np.ndarray
    """(nc, nv) constraint Jacobian."""
    adnu: np.ndarray
    """(nc,) Adot nu [rad/s^2, m/s^2]."""
    vel: np.ndarray
    """(nc,) A nu, the relative twists [rad/s, m/s]."""
    Y: np.ndarray
    """(nc, nq) J L^-T, weld a's rows in arm a's columns (L L^T = M_a; zero outside them)."""
    S: np.ndarray
    """(nc, nc) A M^-1 A^T, then (lower triangle) its Cholesky factor."""
    f: np.ndarray
    """(nv,) S tau - h, then M^-1 of it."""
    c: np.ndarray
    """(nc,) right-hand side of the acceleration constraint."""
    t: np.ndarray
    """(nv,) scratch."""
    xt: np.ndarray
    """(nx,) RK4 stage configuration."""
    nut: np.ndarray
    """(nv,) RK4 stage velocity."""
    xdot: np.ndarray
    """(4, nx) RK4 stage configuration rates."""
    acc: np.ndarray
    """(4, nv) RK4 stage accelerations."""
    lam: np.ndarray
    """(nc,) stage multipliers [N m, N]."""
    lam0: np.ndarray
    """(nc,) after :func:`rk4_step_kept`: the multipliers at the step's start state (its first stage) [N m, N]."""
    res0: np.ndarray
    """(2,) after :func:`rk4_step_kept`: max |g| and max |A nu| at the step's start state [-, m; rad/s, m/s]."""
    cond0: np.ndarray
    """(n_arms,) after :func:`rk4_step_kept`: each arm's conditioning at the step's start state (:func:`arm_conditioning`)."""
    JJ: np.ndarray
    """(6, 6) scratch of :func:`arm_conditioning`."""
    r: np.ndarray
    """(n_arms, 3) r_a = p_W,Oa - p_WO, each weld's lever arm from the centre of mass [m]."""
    Iinv: np.ndarray
    """(3, 3) after :func:`kkt_factor`: I_W^-1, the object's inverse inertia in world axes [1/(kg m^2)]."""
    U: np.ndarray
    """(n_arms, 3, 3) after :func:`kkt_factor`: I_W^-1 [r_a]x [1/(kg m)]."""
    dinv: np.ndarray
    """(nq,) after :func:`kkt_factor`: 1 / the diagonal of the arms' Cholesky factors."""


def chain_workspace(chain: SpatialChain) -> ChainWork:
    """Allocate the work arrays of every chain kernel (once per run)."""
    nv, nc, nx, nq = chain.nv, chain.nc, chain.nx, chain.nq
    return ChainWork(frames_workspace(chain.arms), dynamics_workspace(chain.arms), np.zeros((3, 3)),
                     np.zeros((nv, nv)), np.zeros(nv), np.zeros((nc, nq)), np.zeros(nc), np.zeros(nc),
                     np.zeros((nc, nv)), np.zeros(nc), np.zeros(nc), np.zeros((nc, nq)), np.zeros((nc, nc)),
                     np.zeros(nv), np.zeros(nc), np.zeros(nv), np.zeros(nx), np.zeros(nv), np.zeros((4, nx)),
                     np.zeros((4, nv)), np.zeros(nc), np.zeros(nc), np.zeros(2), np.zeros(chain.n_arms),
                     np.zeros((6, 6)), np.zeros((chain.n_arms, 3)), np.zeros((3, 3)), np.zeros((chain.n_arms, 3, 3)),
                     np.zeros(nq))


# --- pose ---------------------------------------------------------------------------------------------------------


@kernel
def quaternion_matrix(x, i, R):
    """R (3, 3) <- the rotation of the unit quaternion x[i:i+4] = (w, x, y, z)."""
    w, a, b, c = x[i], x[i + 1], x[i + 2], x[i + 3]
    R[0, 0] = 1.0 - 2.0 * (b * b + c * c)
    R[0, 1] = 2.0 * (a * b - w * c)
    R[0, 2] = 2.0 * (a * c + w * b)
    R[1, 0] = 2.0 * (a * b + w * c)
    R[1, 1] = 1.0 - 2.0 * (a * a + c * c)
    R[1, 2] = 2.0 * (b * c - w * a)
    R[2, 0] = 2.0 * (a * c - w * b)
    R[2, 1] = 2.0 * (b * c + w * a)
    R[2, 2] = 1.0 - 2.0 * (a * a + b * b)


@kernel
def configuration_rate(chain, x, nu, xdot):
    """xdot (nx,) = dx/dt: [qd; v; 1/2 [0; omega] (x) quaternion] (world omega, Hamilton product)."""
    nq = chain.nq
    for i in range(nq + 3):
        xdot[i] = nu[i]
    wx, wy, wz = nu[nq + 3], nu[nq + 4], nu[nq + 5]
    k = nq + 3
    qw, qx, qy, qz = x[k], x[k + 1], x[k + 2], x[k + 3]
    xdot[k] = 0.5 * (-wx * qx - wy * qy - wz * qz)
    xdot[k + 1] = 0.5 * (wx * qw + wy * qz - wz * qy)
    xdot[k + 2] = 0.5 * (wy * qw + wz * qx - wx * qz)
    xdot[k + 3] = 0.5 * (wz * qw + wx * qy - wy * qx)


@kernel
def integrate_pose(chain, x, nu, dt, out):
    """out (nx,) <- x moved for dt [s] at the constant velocity nu: q + dt qd, p + dt v, exp(dt omega) R.

    The rotation step is the exact exponential (quaternion (cos t/2, sin t/2 axis) times x's), so the quaternion
    stays unit; out may be x itself. A negative dt moves back (the projection uses it).
    """
    nq = chain.nq
    for i in range(nq + 3):
        out[i] = x[i] + dt * nu[i]
    wx, wy, wz = dt * nu[nq + 3], dt * nu[nq + 4], dt * nu[nq + 5]
    angle = np.sqrt(wx * wx + wy * wy + wz * wz)
    # sin(angle/2)/angle, by its series where the division would lose digits
    s = math.sin(0.5 * angle) / angle if angle > 1e-8 else 0.5 - angle * angle / 48.0
    dw, dx, dy, dz = math.cos(0.5 * angle), s * wx, s * wy, s * wz
    k = nq + 3
    qw, qx, qy, qz = x[k], x[k + 1], x[k + 2], x[k + 3]
    nw = dw * qw - dx * qx - dy * qy - dz * qz
    nx = dw * qx + dx * qw + dy * qz - dz * qy
    ny = dw * qy + dy * qw + dz * qx - dx * qz
    nz = dw * qz + dz * qw + dx * qy - dy * qx
    norm = np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    out[k], out[k + 1], out[k + 2], out[k + 3] = nw / norm, nx / norm, ny / norm, nz / norm


# --- terms --------------------------------------------------------------------------------------------------------


@inner_kernel
def _lever_arm(chain, R, a):
    """r_a = R p_O,Oa: weld a's object point from the centre of mass, world axes, for the object rotation R [m]."""
    p = chain.grasp_p
    return (R[0, 0] * p[a, 0] + R[0, 1] * p[a, 1] + R[0, 2] * p[a, 2],
            R[1, 0] * p[a, 0] + R[1, 1] * p[a, 1] + R[1, 2] * p[a, 2],
            R[2, 0] * p[a, 0] + R[2, 1] * p[a, 1] + R[2, 2] * p[a, 2])


@inner_kernel
def _weld_residual(chain, x, frames, R, g):
    """g (nc,) at configuration x, from the arms' grasp frames (``frames`` at q) and the object rotation R (3, 3)
    of x's quaternion."""
    nq = chain.nq
    for a in range(chain.n_arms):
        r0 = 6 * a
        r = _lever_arm(chain, R, a)
        # E = R_W,Oa R_WG^T with R_W,Oa = R R_O,Oa; g_rot = vee of E's skew part, so only its off-diagonal
        # entries are needed: E_ij = sum_k (R_W,Oa)_ik (R_WG)_jk
        e01, e02, e10, e12, e20, e21 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        for k in range(3):
            w0 = R[0, 0] * chain.grasp_R[a, 0, k] + R[0, 1] * chain.grasp_R[a, 1, k] + R[0, 2] * chain.grasp_R[a, 2, k]
            w1 = R[1, 0] * chain.grasp_R[a, 0, k] + R[1, 1] * chain.grasp_R[a, 1, k] + R[1, 2] * chain.grasp_R[a, 2, k]
            w2 = R[2, 0] * chain.grasp_R[a, 0, k] + R[2, 1] * chain.grasp_R[a, 1, k] + R[2, 2] * chain.grasp_R[a, 2, k]
            g0, g1, g2 = frames.R_WG[a, 0, k], frames.R_WG[a, 1, k], frames.R_WG[a, 2, k]
            e01 += w0 * g1
            e02 += w0 * g2
            e10 += w1 * g0
            e12 += w1 * g2
            e20 += w2 * g0
            e21 += w2 * g1
        g[r0] = 0.5 * (e21 - e12)
        g[r0 + 1] = 0.5 * (e02 - e20)
        g[r0 + 2] = 0.5 * (e10 - e01)
        for i in range(3):
            g[r0 + 3 + i] = x[nq + i] + r[i] - frames.p_WG[a, i]


@kernel
def chain_terms(chain, x, nu, ws):
    """M, h, g, A, Adot nu and A nu at (x, nu) into ws (a :class:`ChainWork`), the arms' frames once."""
    arms = chain.arms
    nq = chain.nq
    q = x[:nq]
    qd = nu[:nq]
    arm_terms(arms, q, qd, ws.frames, ws.work, ws.M, ws.h, ws.J, ws.jdqd)  # zeroes all of M, writes the arms' block
    R = ws.R_WO
    quaternion_matrix(x, nq + 3, R)
    # object: M = blockdiag(m 1, R I R^T), h = [-m g; omega x I_W omega]
    m = chain.obj_mass
    I = chain.obj_inertia
    o = nq + 3
    T = ws.work.inertia  # (3, 3) scratch, free between the arm kernels: R I
    for i in range(3):
        ws.M[nq + i, nq + i] = m
        ws.h[nq + i] = -m * arms.gravity[i]
        for j in range(3):
            T[i, j] = R[i, 0] * I[0, j] + R[i, 1] * I[1, j] + R[i, 2] * I[2, j]
    for i in range(3):
        for j in range(i + 1):  # I_W is symmetric: the lower triangle, mirrored
            v = T[i, 0] * R[j, 0] + T[i, 1] * R[j, 1] + T[i, 2] * R[j, 2]
            ws.M[o + i, o + j] = v
            ws.M[o + j, o + i] = v
    wx, wy, wz = nu[nq + 3], nu[nq + 4], nu[nq + 5]
    Iw0 = ws.M[o, o] * wx + ws.M[o, o + 1] * wy + ws.M[o, o + 2] * wz
    Iw1 = ws.M[o + 1, o] * wx + ws.M[o + 1, o + 1] * wy + ws.M[o + 1, o + 2] * wz
    Iw2 = ws.M[o + 2, o] * wx + ws.M[o + 2, o + 1] * wy + ws.M[o + 2, o + 2] * wz
    ws.h[o] = wy * Iw2 - wz * Iw1
    ws.h[o + 1] = wz * Iw0 - wx * Iw2
    ws.h[o + 2] = wx * Iw1 - wy * Iw0
    # welds
    _weld_residual(chain, x, ws.frames, R, ws.g)
    for a in range(chain.n_arms):
        r0 = 6 * a
        r = _lever_arm(chain, R, a)
        ws.r[a, 0], ws.r[a, 1], ws.r[a, 2] = r
        for row in range(r0, r0 + 6):
            for j in range(chain.nv):
                ws.A[row, j] = 0.0
            for j in range(arms.arm_q0[a], arms.arm_q0[a] + arms.arm_nl[a]):
                ws.A[row, j] = -ws.J[row, j]
        for i in range(3):
            ws.A[r0 + i, nq + 3 + i] = 1.0
            ws.A[r0 + 3 + i, nq + i] = 1.0
        # v_Oa = v + omega x r = v - [r]x omega
        ws.A[r0 + 3, o + 1] = r[2]
        ws.A[r0 + 3, o + 2] = -r[1]
        ws.A[r0 + 4, o] = -r[2]
        ws.A[r0 + 4, o + 2] = r[0]
        ws.A[r0 + 5, o] = r[1]
        ws.A[r0 + 5, o + 1] = -r[0]
        # Adot nu: the object point's omega x (omega x r), less the grasp frame's Jdot qd
        c0 = wy * r[2] - wz * r[1]
        c1 = wz * r[0] - wx * r[2]
        c2 = wx * r[1] - wy * r[0]
        for i in range(3):
            ws.adnu[r0 + i] = -ws.jdqd[r0 + i]
        ws.adnu[r0 + 3] = wy * c2 - wz * c1 - ws.jdqd[r0 + 3]
        ws.adnu[r0 + 4] = wz * c0 - wx * c2 - ws.jdqd[r0 + 4]
        ws.adnu[r0 + 5] = wx * c1 - wy * c0 - ws.jdqd[r0 + 5]
        # A nu = [omega - omega_G; v + omega x r - v_G], omega_G and v_G = J qd (the arm's columns only)
        for i in range(6):
            acc = 0.0
            for j in range(arms.arm_q0[a], arms.arm_q0[a] + arms.arm_nl[a]):
                acc += ws.J[r0 + i, j] * qd[j]
            ws.vel[r0 + i] = (nu[o + i] if i < 3 else nu[nq + i - 3] + (c0 if i == 3 else (c1 if i == 4 else c2))) - acc


# --- the KKT solve ------------------------------------------------------------------------------------------------
# M = blockdiag(M_1 ... M_n, M_o) and weld a's rows of A are [-J_a in arm a's columns | A_a,o in the object's], so
# the Schur complement S = A M^-1 A^T is a sum of per-arm blocks and the object's:
#     S = blockdiag_a(J_a M_a^-1 J_a^T) + A_o M_o^-1 A_o^T.
# Arm a: M_a = L_a L_a^T (Cholesky), Y_a = J_a L_a^-T, J_a M_a^-1 J_a^T = Y_a Y_a^T. The object: M_o^-1 =
# blockdiag(1/m, I_W^-1), and with A_a,o = [[0, 1], [1, -[r_a]x]] (columns v, omega) the (a, b) block of
# A_o M_o^-1 A_o^T is, in closed form (U_a = I_W^-1 [r_a]x),
#     [[I_W^-1, U_b], [U_a^T, 1/m + U_a^T [r_b]x]].
# The solve: w_a = L_a^-1 f_a and u_o = M_o^-1 f_o; S lam = c + Y w - A_o u_o; then
# nudot_a = L_a^-T (w_a - Y_a^T lam_a) and nudot_o = u_o + M_o^-1 A_o^T lam: one forward and one back substitution
# per arm, no factorisation of the object's block.


@kernel
def kkt_factor(chain, ws):
    """Factor the arms' blocks of ws.M in place (L_a L_a^T = M_a), form Y (ws.Y), I_W^-1 (ws.Iinv), U (ws.U) and the
    Schur complement ws.S = A M^-1 A^T, and factor it (lower triangle, in place).

    Returns the smallest pivot of the factorisations (the arms' and S's, and det I_W); a pivot <= 0 (a singular
    arm, or welds that are not independent) leaves NaN in the factor, so every solve with it gives NaN.
    """
    arms = chain.arms
    nq = chain.nq
    piv = np.inf
    for a in range(chain.n_arms):
        o = arms.arm_q0[a]
        n = arms.arm_nl[a]
        piv = min(piv, cholesky_block(ws.M, o, n))
        for i in range(o, o + n):
            ws.dinv[i] = 1.0 / ws.M[i, i]
        # Y[r, arm] = (L^-1 J[r, arm]^T)^T, column by column: the six rows are independent, so their work overlaps
        for i in range(o, o + n):
            for r in range(6 * a, 6 * a + 6):
                t = ws.J[r, i]
                for k in range(o, i):
                    t -= ws.M[i, k] * ws.Y[r, k]
                ws.Y[r, i] = t * ws.dinv[i]
    # the object's inverse inertia by cofactors (I_W is symmetric positive definite, 3 x 3)
    b = nq + 3
    i00, i01, i02 = ws.M[b, b], ws.M[b, b + 1], ws.M[b, b + 2]
    i11, i12, i22 = ws.M[b + 1, b + 1], ws.M[b + 1, b + 2], ws.M[b + 2, b + 2]
    c00 = i11 * i22 - i12 * i12
    c01 = i02 * i12 - i01 * i22
    c02 = i01 * i12 - i02 * i11
    det = i00 * c00 + i01 * c01 + i02 * c02
    piv = min(piv, det)
    inv_det = 1.0 / det if det > 0.0 else np.nan
    Iv = ws.Iinv
    Iv[0, 0] = c00 * inv_det
    Iv[0, 1] = Iv[1, 0] = c01 * inv_det
    Iv[0, 2] = Iv[2, 0] = c02 * inv_det
    Iv[1, 1] = (i00 * i22 - i02 * i02) * inv_det
    Iv[1, 2] = Iv[2, 1] = (i01 * i02 - i00 * i12) * inv_det
    Iv[2, 2] = (i00 * i11 - i01 * i01) * inv_det
    for a in range(chain.n_arms):  # U_a = I_W^-1 [r_a]x
        r0, r1, r2 = ws.r[a, 0], ws.r[a, 1], ws.r[a, 2]
        for i in range(3):
            ws.U[a, i, 0] = Iv[i, 1] * r2 - Iv[i, 2] * r1
            ws.U[a, i, 1] = Iv[i, 2] * r0 - Iv[i, 0] * r2
            ws.U[a, i, 2] = Iv[i, 0] * r1 - Iv[i, 1] * r0
    # S, lower triangle, block (a, b) for b <= a: the object's closed form, plus Y_a Y_a^T on the diagonal blocks
    inv_m = 1.0 / chain.obj_mass
    S = ws.S
    for a in range(chain.n_arms):
        ra = 6 * a
        for b in range(a + 1):
            rb = 6 * b
            s0, s1, s2 = ws.r[b, 0], ws.r[b, 1], ws.r[b, 2]
            for i in range(3):
                for j in range(3):
                    S[ra + i, rb + j] = Iv[i, j]
                    S[ra + i, rb + 3 + j] = ws.U[b, i, j]
                    S[ra + 3 + i, rb + j] = ws.U[a, j, i]
                # (U_a^T [r_b]x)[i, :], [r_b]x = [[0, -s2, s1], [s2, 0, -s0], [-s1, s0, 0]]
                u0, u1, u2 = ws.U[a, 0, i], ws.U[a, 1, i], ws.U[a, 2, i]
                S[ra + 3 + i, rb + 3] = u1 * s2 - u2 * s1
                S[ra + 3 + i, rb + 4] = u2 * s0 - u0 * s2
                S[ra + 3 + i, rb + 5] = u0 * s1 - u1 * s0
                S[ra + 3 + i, rb + 3 + i] += inv_m
        q0 = arms.arm_q0[a]
        q1 = q0 + arms.arm_nl[a]
        for r in range(ra, ra + 6):
            for s in range(ra, r + 1):
                acc = 0.0
                for i in range(q0, q1):
                    acc += ws.Y[r, i] * ws.Y[s, i]
                S[r, s] += acc
    return min(piv, cholesky_inplace(S, chain.nc))


@inner_kernel
def _object_accel(chain, ws, lam, out):
    """out[nq:nv] += M_o^-1 A_o^T lam: the object's acceleration under the weld wrenches lam, whose net force is
    F = sum_a f_a and moment about the centre of mass T = sum_a n_a + r_a x f_a."""
    nq = chain.nq
    F0, F1, F2, T0, T1, T2 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    for a in range(chain.n_arms):
        n0, n1, n2 = lam[6 * a], lam[6 * a + 1], lam[6 * a + 2]
        f0, f1, f2 = lam[6 * a + 3], lam[6 * a + 4], lam[6 * a + 5]
        r0, r1, r2 = ws.r[a, 0], ws.r[a, 1], ws.r[a, 2]
        F0 += f0
        F1 += f1
        F2 += f2
        T0 += n0 + (r1 * f2 - r2 * f1)
        T1 += n1 + (r2 * f0 - r0 * f2)
        T2 += n2 + (r0 * f1 - r1 * f0)
    inv_m = 1.0 / chain.obj_mass
    Iv = ws.Iinv
    out[nq] += F0 * inv_m
    out[nq + 1] += F1 * inv_m
    out[nq + 2] += F2 * inv_m
    for i in range(3):
        out[nq + 3 + i] += Iv[i, 0] * T0 + Iv[i, 1] * T1 + Iv[i, 2] * T2


@kernel
def kkt_solve(chain, ws, f, c, nudot, lam):
    """Solve [[M, -A^T], [A, 0]] [nudot; lam] = [f; c] with the factors of :func:`kkt_factor`; no allocation.

    f (nv,) and c (nc,) are read; nudot (nv,) and lam (nc,) are written (they may not alias f or c).
    """
    arms = chain.arms
    nq = chain.nq
    for a in range(chain.n_arms):  # w_a = L_a^-1 f_a, in nudot
        o = arms.arm_q0[a]
        for i in range(o, o + arms.arm_nl[a]):
            t = f[i]
            for k in range(o, i):
                t -= ws.M[i, k] * nudot[k]
            nudot[i] = t * ws.dinv[i]
    inv_m = 1.0 / chain.obj_mass  # u_o = M_o^-1 f_o, in nudot
    Iv = ws.Iinv
    fw0, fw1, fw2 = f[nq + 3], f[nq + 4], f[nq + 5]
    for i in range(3):
        nudot[nq + i] = f[nq + i] * inv_m
        nudot[nq + 3 + i] = Iv[i, 0] * fw0 + Iv[i, 1] * fw1 + Iv[i, 2] * fw2
    uv0, uv1, uv2 = nudot[nq], nudot[nq + 1], nudot[nq + 2]
    uw0, uw1, uw2 = nudot[nq + 3], nudot[nq + 4], nudot[nq + 5]
    for a in range(chain.n_arms):  # S lam = c + Y w - A_o u_o, A_o u_o = [u_w; u_v + u_w x r_a]
        r0, r1, r2 = ws.r[a, 0], ws.r[a, 1], ws.r[a, 2]
        q0 = arms.arm_q0[a]
        q1 = q0 + arms.arm_nl[a]
        for i in range(6):
            row = 6 * a + i
            acc = 0.0
            for k in range(q0, q1):
                acc += ws.Y[row, k] * nudot[k]
            if i == 0:
                ao = uw0
            elif i == 1:
                ao = uw1
            elif i == 2:
                ao = uw2
            elif i == 3:
                ao = uv0 + (uw1 * r2 - uw2 * r1)
            elif i == 4:
                ao = uv1 + (uw2 * r0 - uw0 * r2)
            else:
                ao = uv2 + (uw0 * r1 - uw1 * r0)
            lam[row] = c[row] + acc - ao
    cholesky_solve(ws.S, chain.nc, lam)
    _add_weld_accel(chain, ws, lam, nudot)


@inner_kernel
def _add_weld_accel(chain, ws, lam, nudot):
    """nudot <- M^-1 (f + A^T lam), given nudot = [w_a = L_a^-1 f_a for each arm; u_o = M_o^-1 f_o] on entry:
    nudot_a = L_a^-T (w_a - Y_a^T lam_a), nudot_o = u_o + M_o^-1 A_o^T lam."""
    arms = chain.arms
    for a in range(chain.n_arms):
        o = arms.arm_q0[a]
        n = arms.arm_nl[a]
        for i in range(o, o + n):
            acc = 0.0
            for r in range(6 * a, 6 * a + 6):
                acc += ws.Y[r, i] * lam[r]
            nudot[i] -= acc
        for i in range(o + n - 1, o - 1, -1):
            t = nudot[i]
            for k in range(i + 1, o + n):
                t -= ws.M[k, i] * nudot[k]
            nudot[i] = t * ws.dinv[i]
    _object_accel(chain, ws, lam, nudot)


# Inlined into its callers (rk4_step_kept's stage loop, the loop's force sensor): compiled apart and called, it
# measured 6.7 us against 5.3 us for the same four calls written out in the caller (two cc6 arms, a loaded
# 2-core machine); inlined, 5.8 us, and the RK4 step 24 us instead of 29.
@inner_kernel
def kkt_accel(chain, x, nu, tau, ws, nudot, lam):
    """Accelerations and weld wrenches at (x, nu) under joint torques tau; no allocation.

    Args:
        chain: the chain.
        x: (nx,) configuration; nu: (nv,) velocity (see the module docstring).
        tau: (nq,) joint torques [N m] or forces [N].
        ws: a :class:`ChainWork`, left holding the terms at (x, nu) (M and S factored).
        nudot: (nv,) output [rad/s^2, m/s^2]; lam: (nc,) output, arm a's wrench on the object in rows 6a..6a+5,
            [moment about p_W,Oa (N m); force (N)], world axes.

    Returns:
        the smallest Cholesky pivot; if it is <= 0, nudot and lam are NaN.
    """
    chain_terms(chain, x, nu, ws)
    wb = chain.baumgarte
    for i in range(chain.nv):
        ws.f[i] = -ws.h[i]
    for i in range(chain.nq):
        ws.f[i] += tau[i]
    for r in range(chain.nc):
        ws.c[r] = -ws.adnu[r] - 2.0 * wb * ws.vel[r] - wb * wb * ws.g[r]
    piv = kkt_factor(chain, ws)
    kkt_solve(chain, ws, ws.f, ws.c, nudot, lam)
    return piv


@kernel
def project_state(chain, x, nu, iterations, tol, ws):
    """Move (x, nu) onto the constraint manifold in place: Newton on g(x) = 0, then A nu = 0.

    Each position iteration takes the smallest correction in the kinetic metric, d = M^-1 A^T (A M^-1 A^T)^-1 g
    (the KKT solve with f = 0, c = g), and steps x back along it (:func:`integrate_pose` with dt = -1). The
    velocity then loses its M-smallest component that violates A nu = 0. ws.lam and ws.acc[0] are scratch.
    Returns max |g| [-, m] before the last position correction (<= tol when converged).
    """
    d = ws.acc[0]
    for i in range(chain.nv):
        ws.f[i] = 0.0
    res = 0.0
    current = False  # ws holds the terms at the final x (the converged check evaluated them)
    for _ in range(iterations + 1):
        chain_terms(chain, x, nu, ws)
        res = 0.0
        for r in range(chain.nc):
            res = max(res, abs(ws.g[r]))
        if res <= tol:
            current = True
            break
        kkt_factor(chain, ws)
        kkt_solve(chain, ws, ws.f, ws.g, d, ws.lam)
        integrate_pose(chain, x, d, -1.0, x)
    if not current:
        chain_terms(chain, x, nu, ws)
    kkt_factor(chain, ws)
    kkt_solve(chain, ws, ws.f, ws.vel, d, ws.lam)
    for i in range(chain.nv):
        nu[i] -= d[i]
    return res


@inner_kernel
def _residual_at(chain, x, ws):
    """ws.g <- g(x) (the arms' frames at x into ws.frames; ws.work.inertia holds R_WO); returns max |g| [-, m]."""
    nq = chain.nq
    forward_kinematics(chain.arms, x[:nq], ws.frames)
    R = ws.work.inertia  # (3, 3) scratch: the factors do not read it
    quaternion_matrix(x, nq + 3, R)
    _weld_residual(chain, x, ws.frames, R, ws.g)
    res = 0.0
    for r in range(chain.nc):
        res = max(res, abs(ws.g[r]))
    return res


@kernel
def correct_welds(chain, x, ws):
    """Newton steps of the configuration x onto the welds, in place, with the factors already in ws.

    Each step is x <- x (-) d, d = M^-1 A^T (A M^-1 A^T)^-1 g(x) (the M-smallest correction, as in
    :func:`project_state`, applied with :func:`integrate_pose` at dt = -1), where g is taken at x and M, A and the
    factors are those of the last :func:`kkt_accel` in ws. After an RK4 step that is its last stage, at
    x_n + h k_3, which is O(h^2) away from x_{n+1}: one step shrinks g by about that distance times A's rate of
    change (observed 1e-3 to 1e-5), so a step's own residual (up to 1e-7 m when the arms whip at 45 rad/s) needs
    one or two. Steps are taken while max |g| > :data:`WELD_CORRECTION_TOL`, at most
    :data:`WELD_CORRECTION_STEPS`. The velocity is left to the Baumgarte term. Uses ws.frames, ws.g (left at the
    corrected x), ws.lam, ws.acc[0] and ws.work.inertia. Returns max |g| before the correction [-, m].
    """
    first = _residual_at(chain, x, ws)
    res = first
    steps = 0
    while res > WELD_CORRECTION_TOL and steps < WELD_CORRECTION_STEPS:
        for r in range(chain.nc):
            ws.lam[r] = ws.g[r]
        d = ws.acc[0]  # the KKT solve with f = 0, c = g: lam = S^-1 g, d = M^-1 A^T lam
        for i in range(chain.nv):
            d[i] = 0.0
        cholesky_solve(ws.S, chain.nc, ws.lam)
        _add_weld_accel(chain, ws, ws.lam, d)
        integrate_pose(chain, x, d, -1.0, x)
        res = _residual_at(chain, x, ws)
        steps += 1
    return first


@kernel
def arm_conditioning(chain, ws, a):
    """Arm a's conditioning from the grasp Jacobian in ws: det(J J^T) / prod |row of J|^2 of its 6 x n block
    (Hadamard's ratio, in [0, 1]; 0 at a singularity) [-]. Uses ws.JJ."""
    arms = chain.arms
    q0 = arms.arm_q0[a]
    nl = arms.arm_nl[a]
    r0 = 6 * a
    JJ = ws.JJ
    rows = 1.0
    for r in range(6):
        for c in range(6):
            v = 0.0
            for k in range(q0, q0 + nl):
                v += ws.J[r0 + r, k] * ws.J[r0 + c, k]
            JJ[r, c] = v
        rows *= JJ[r, r]
    if not (rows > 0.0 and cholesky_inplace(JJ, 6) > 0.0):
        return 0.0
    det = 1.0
    for c in range(6):
        det *= JJ[c, c] * JJ[c, c]
    return det / rows


@kernel
def _keep_start(chain, ws):
    """Keep what the first RK4 stage found at the step's start state: multipliers, residuals, conditioning."""
    for r in range(chain.nc):
        ws.lam0[r] = ws.lam[r]
    res_pos = 0.0
    res_vel = 0.0
    for r in range(chain.nc):
        res_pos = max(res_pos, abs(ws.g[r]))
        res_vel = max(res_vel, abs(ws.vel[r]))
    ws.res0[0] = res_pos
    ws.res0[1] = res_vel
    for a in range(chain.n_arms):
        ws.cond0[a] = arm_conditioning(chain, ws, a)


@kernel
def rk4_step(chain, x, nu, tau, h, ws):
    """One classical RK4 step of size h [s] of (x, nu) in place under the constant torque tau.

    The configuration's rate is :func:`configuration_rate` (the quaternion as four numbers, renormalised after
    the step). With ``chain.weld_correction`` the step ends with :func:`correct_welds`. Returns the smallest
    Cholesky pivot met (<= 0: the step is NaN).
    """
    return rk4_step_kept(chain, x, nu, tau, h, ws, False)


@kernel
def rk4_step_kept(chain, x, nu, tau, h, ws, keep):
    """:func:`rk4_step`; with ``keep``, what the first stage found at the start state stays in ws (``lam0``,
    ``res0``, ``cond0``: the multipliers, residuals and arm conditioning a run records)."""
    nx = chain.nx
    nv = chain.nv
    piv = np.inf
    for s in range(4):
        c = 0.0 if s == 0 else (0.5 * h if s < 3 else h)
        for i in range(nx):
            ws.xt[i] = x[i] + (c * ws.xdot[s - 1, i] if s > 0 else 0.0)
        for i in range(nv):
            ws.nut[i] = nu[i] + (c * ws.acc[s - 1, i] if s > 0 else 0.0)
        configuration_rate(chain, ws.xt, ws.nut, ws.xdot[s])
        piv = min(piv, kkt_accel(chain, ws.xt, ws.nut, tau, ws, ws.acc[s], ws.lam))
        if keep and s == 0:
            _keep_start(chain, ws)
    for i in range(nx):
        x[i] += h / 6.0 * (ws.xdot[0, i] + 2.0 * ws.xdot[1, i] + 2.0 * ws.xdot[2, i] + ws.xdot[3, i])
    for i in range(nv):
        nu[i] += h / 6.0 * (ws.acc[0, i] + 2.0 * ws.acc[1, i] + 2.0 * ws.acc[2, i] + ws.acc[3, i])
    k = chain.nq + 3
    norm = np.sqrt(x[k] * x[k] + x[k + 1] * x[k + 1] + x[k + 2] * x[k + 2] + x[k + 3] * x[k + 3])
    for i in range(k, k + 4):
        x[i] /= norm
    if chain.weld_correction:
        correct_welds(chain, x, ws)
    return piv


@kernel
def rk4_steps(chain, x, nu, tau, h, n_steps, ws):
    """n_steps calls of :func:`rk4_step` of size h [s] under the constant torque tau, in place, in one compiled loop
    (no Python call per step). Returns the smallest Cholesky pivot met."""
    piv = np.inf
    for _ in range(n_steps):
        piv = min(piv, rk4_step(chain, x, nu, tau, h, ws))
    return piv


# --- allocating conveniences and the internal wrenches (Python) ---------------------------------------------------


def _f64(v) -> np.ndarray:
    return np.ascontiguousarray(v, dtype=np.float64)


def chain_terms_at(chain: SpatialChain, x, nu) -> ChainWork:
    """A fresh :class:`ChainWork` holding M, h, g, A, Adot nu and A nu at (x, nu) (allocates)."""
    ws = chain_workspace(chain)
    chain_terms(chain, _f64(x), _f64(nu), ws)
    return ws


def forward_dynamics(chain: SpatialChain, x, nu, tau) -> tuple[np.ndarray, np.ndarray]:
    """(nudot (nv,), lam (nc,)) at (x, nu) under tau (allocates; see :func:`kkt_accel`)."""
    nudot, lam = np.empty(chain.nv), np.empty(chain.nc)
    kkt_accel(chain, _f64(x), _f64(nu), _f64(tau), chain_workspace(chain), nudot, lam)
    return nudot, lam


def projected(chain: SpatialChain, x, nu, *, iterations: int = 50, tol: float = 1e-13):
    """(x, nu) projected onto the constraint manifold (copies; see :func:`project_state`); raises if not converged."""
    x, nu = _f64(x).copy(), _f64(nu).copy()
    res = project_state(chain, x, nu, iterations, tol, chain_workspace(chain))
    if not res <= tol:
        raise ValueError(f"project_state: the chain did not close (max |g| = {res:.3g} after {iterations} iterations)")
    return x, nu


def energy(chain: SpatialChain, x, nu) -> float:
    """Kinetic plus gravitational potential energy [J] (potential zero at the world origin)."""
    ws = chain_terms_at(chain, x, nu)
    nu = _f64(nu)
    arms = chain.arms
    g = arms.gravity
    potential = -chain.obj_mass * float(g @ _f64(x)[chain.nq : chain.nq + 3])
    for k in range(chain.nq):
        com = ws.frames.p_WL[k] + ws.frames.R_WL[k] @ arms.link_com[k]
        potential -= arms.link_mass[k] * float(g @ com)
    return 0.5 * float(nu @ ws.M @ nu) + potential


def grasp_map(chain: SpatialChain, x) -> np.ndarray:
    """Gmap (6, nc): the net wrench [moment about the centre of mass; force] that the weld wrenches lam put on the
    object, Gmap lam, world axes. Arm a's block is [[1, [r_a]x], [0, 1]], r_a = p_W,Oa - p_WO."""
    x = _f64(x)
    R = np.empty((3, 3))
    quaternion_matrix(x, chain.nq + 3, R)
    G = np.zeros((6, chain.nc))
    for a in range(chain.n_arms):
        r = R @ chain.grasp_p[a]
        G[:, 6 * a : 6 * a + 6] = np.block([[np.eye(3), _skew(r)], [np.zeros((3, 3)), np.eye(3)]])
    return G


def internal_wrench_basis(chain: SpatialChain, x) -> np.ndarray:
    """C (nc, nc - 6): an orthonormal basis of the grasp map's null space; internal wrenches f_int = C^T lam.

    C is Gram-Schmidt (QR with a positive diagonal) of N = [1; -G_n^-1 [G_1 ... G_{n-1}]]: column block a of N
    puts a unit wrench on grasp a and the wrench that cancels it at the centre of mass on the last grasp. The
    basis is unique given that order and varies smoothly with x. Moments and forces share the columns, so the
    "orthonormal" mixes N m with N (1 m is the length that makes them comparable).
    """
    G = grasp_map(chain, x)
    n = chain.nc - 6
    last = G[:, n:]
    N = np.vstack([np.eye(n), -np.linalg.solve(last, G[:, :n])])
    Q, Rq = np.linalg.qr(N)
    return Q * np.sign(np.diag(Rq))


def _skew(r) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def pose_of(chain: SpatialChain, x) -> tuple[np.ndarray, np.ndarray]:
    """(p_WO (3,), R_WO (3, 3)) of configuration x."""
    x = _f64(x)
    R = np.empty((3, 3))
    quaternion_matrix(x, chain.nq + 3, R)
    return x[chain.nq : chain.nq + 3].copy(), R


def quaternion_of(R) -> np.ndarray:
    """The unit quaternion (w, x, y, z), w >= 0, of a rotation matrix R (3, 3) (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    if t > max(R[0, 0], R[1, 1], R[2, 2]):
        w = 0.5 * np.sqrt(1.0 + t)
        q = np.array([w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w)])
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.empty(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    return q if q[0] >= 0 else -q
