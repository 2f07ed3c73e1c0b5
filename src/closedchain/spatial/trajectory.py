"""A desired motion of the object in space: position and orientation as functions of time (compiled).

Position, each world axis i either a sum of sines or one minimum-jerk move:

    p_d,i(t) = p0_i + sum_k A_ik sin(w_ik t + phi_ik)        or        p_d(t) = p0 + (p1 - p0) s(tau),

orientation, a turn by theta(t) about a unit axis k fixed in the start orientation R0:

    R_d(t) = R0 Rot(k, theta(t)),   theta(t) = sum_j B_j sin(w_j t + phi_j)   or   theta1 s(tau),

with the minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = clip((t - t0)/(t1 - t0), 0, 1)
(the planar :mod:`closedchain.trajectory`'s). As the axis is fixed, the world angular velocity and acceleration are
exactly omega_d = R0 k theta', alpha_d = R0 k theta''. docs/spatial.md, "Object-space computed torque in space",
states the definition and its conventions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from .._jit import kernel
from .arm import checked_array, check_rotation


class SpatialTrajectory(NamedTuple):
    """Desired object motion (a NamedTuple of arrays and scalars, so compiled kernels take it as it is).

    Build one with :func:`spatial_trajectory`; evaluate it with :func:`desired_pose` or :meth:`evaluate`.
    """

    p0: np.ndarray
    """(3,) position offset, and the start of the minimum-jerk move [m]."""
    p_sines: np.ndarray
    """(3, n_terms, 3) per world axis, sine terms (amplitude [m], angular frequency [rad/s], phase [rad])."""
    p1: np.ndarray
    """(3,) goal of the minimum-jerk move [m] (read when ``p_minjerk``)."""
    p_window: np.ndarray
    """(2,) start and end time t0 < t1 of the minimum-jerk move [s]."""
    p_minjerk: bool
    """Whether the position moves by minimum jerk (else by the sines)."""
    R0: np.ndarray
    """(3, 3) the orientation at theta = 0, R_WO [-]."""
    axis: np.ndarray
    """(3,) unit axis k of the turn, in R0's axes [-]."""
    theta_sines: np.ndarray
    """(n_terms, 3) sine terms of theta (amplitude [rad], angular frequency [rad/s], phase [rad])."""
    theta1: float
    """Goal angle of the minimum-jerk turn from 0 [rad] (read when ``theta_minjerk``)."""
    theta_window: np.ndarray
    """(2,) start and end time t0 < t1 of the minimum-jerk turn [s]."""
    theta_minjerk: bool
    """Whether theta turns by minimum jerk (else by the sines)."""

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(p_d (3,) [m], R_d (3, 3), v_d (3,) [m/s], omega_d (3,) [rad/s], a_d (3,) [m/s^2], alpha_d (3,) [rad/s^2])
        at time t [s], all in world axes (allocates)."""
        p, R, v, w, a, al = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
        desired_pose(self, float(t), p, R, v, w, a, al)
        return p, R, v, w, a, al


def _sines(value, shape_tail: tuple[int, ...], where: str) -> np.ndarray:
    """Sine terms as a float64 array ``shape_tail[:-1] + (n_terms, 3)``; none gives one zero term (a constant)."""
    if value is None:
        return np.zeros((*shape_tail, 1, 3))
    out = np.array(value, dtype=np.float64)
    if out.ndim != len(shape_tail) + 2 or out.shape[:-2] != shape_tail or out.shape[-1] != 3 or out.shape[-2] < 1:
        raise ValueError(f"spatial_trajectory: {where} must have shape {(*shape_tail, 'n_terms', 3)} "
                         f"(amplitude, angular frequency [rad/s], phase [rad]), got {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"spatial_trajectory: {where} must be finite")
    return np.ascontiguousarray(out)


def _window(value, where: str) -> np.ndarray:
    w = checked_array(value, (2,), "spatial_trajectory", where)
    if not w[1] > w[0]:
        raise ValueError(f"spatial_trajectory: {where} must be (t0, t1) with t1 > t0 [s], got {w.tolist()}")
    return w


def spatial_trajectory(p0: Sequence[float], R0=None, *, position_sines=None, position_goal=None,
                       position_window: Sequence[float] = (0.0, 1.0), axis: Sequence[float] = (0.0, 0.0, 1.0),
                       angle_sines=None, angle_goal: float | None = None,
                       angle_window: Sequence[float] = (0.0, 1.0)) -> SpatialTrajectory:
    """Validate and pack a desired object motion (see the module docstring).

    Args:
        p0: (3,) position offset, or the start of a minimum-jerk move [m].
        R0: (3, 3) orientation at theta = 0 (default the identity).
        position_sines: (3, n_terms, 3) per world axis (amplitude [m], angular frequency [rad/s], phase [rad]);
            none: p0 stays (unless ``position_goal``).
        position_goal: (3,) goal of a minimum-jerk move from p0 over ``position_window`` (t0, t1) [m, s];
            excludes ``position_sines``.
        axis: (3,) the axis of the turn in R0's axes, normalised here (must not be zero).
        angle_sines: (n_terms, 3) sine terms of theta [rad, rad/s, rad]; none: theta = 0 (unless ``angle_goal``).
        angle_goal: goal angle of a minimum-jerk turn from 0 over ``angle_window`` [rad, s]; excludes ``angle_sines``.

    Raises:
        ValueError: naming the argument, for wrong shapes, values that are not finite, a window with t1 <= t0,
            a zero axis, a matrix that is not a rotation, or both forms given for one part.
    """
    where = "spatial_trajectory"
    p0 = checked_array(p0, (3,), where, "p0")
    R0 = np.eye(3) if R0 is None else check_rotation(R0, where, "R0")
    if position_sines is not None and position_goal is not None:
        raise ValueError(f"{where}: give position_sines or position_goal, not both")
    if angle_sines is not None and angle_goal is not None:
        raise ValueError(f"{where}: give angle_sines or angle_goal, not both")
    k = checked_array(axis, (3,), where, "axis")
    norm = float(np.linalg.norm(k))
    if norm < 1e-12:
        raise ValueError(f"{where}: axis must not be zero, got {k.tolist()}")
    theta1 = 0.0 if angle_goal is None else float(angle_goal)
    if not np.isfinite(theta1):
        raise ValueError(f"{where}: angle_goal must be finite [rad], got {angle_goal!r}")
    return SpatialTrajectory(
        p0=p0, p_sines=_sines(position_sines, (3,), "position_sines"),
        p1=p0.copy() if position_goal is None else checked_array(position_goal, (3,), where, "position_goal"),
        p_window=_window(position_window, "position_window"), p_minjerk=position_goal is not None,
        R0=np.ascontiguousarray(R0), axis=k / norm, theta_sines=_sines(angle_sines, (), "angle_sines"),
        theta1=theta1, theta_window=_window(angle_window, "angle_window"), theta_minjerk=angle_goal is not None)


@kernel
def minimum_jerk(t, t0, t1):
    """(s, ds/dt [1/s], d2s/dt2 [1/s^2]) of s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = clip((t-t0)/(t1-t0), 0, 1)."""
    T = t1 - t0
    tau = min(max((t - t0) / T, 0.0), 1.0)
    s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    if 0.0 < tau < 1.0:
        sd = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / T
        return s, sd, 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (T * T)
    return s, 0.0, 0.0


@kernel
def sine_sum(terms, t):
    """(f, f', f'') of f(t) = sum_k A_k sin(w_k t + phi_k), terms (n_terms, 3) = (A_k, w_k, phi_k)."""
    f = 0.0
    fd = 0.0
    fdd = 0.0
    for j in range(terms.shape[0]):
        amp = terms[j, 0]
        w = terms[j, 1]
        arg = w * t + terms[j, 2]
        sn = math.sin(arg)
        f += amp * sn
        fd += amp * w * math.cos(arg)
        fdd -= amp * w * w * sn
    return f, fd, fdd


@kernel
def desired_pose(traj, t, p, R, v, omega, a, alpha):
    """The desired object motion at time t [s], world axes; no allocation.

    Args:
        traj: a :class:`SpatialTrajectory`.
        t: time [s].
        p, v, a: (3,) outputs, position [m], velocity [m/s], acceleration [m/s^2] of the centre of mass.
        R: (3, 3) output, R_WO = R0 Rot(axis, theta).
        omega, alpha: (3,) outputs, angular velocity [rad/s] and acceleration [rad/s^2] (R0 axis theta', theta'').
    """
    if traj.p_minjerk:
        s, sd, sdd = minimum_jerk(t, traj.p_window[0], traj.p_window[1])
        for i in range(3):
            d = traj.p1[i] - traj.p0[i]
            p[i] = traj.p0[i] + d * s
            v[i] = d * sd
            a[i] = d * sdd
    else:
        for i in range(3):
            f, fd, fdd = sine_sum(traj.p_sines[i], t)
            p[i] = traj.p0[i] + f
            v[i] = fd
            a[i] = fdd
    if traj.theta_minjerk:
        s, sd, sdd = minimum_jerk(t, traj.theta_window[0], traj.theta_window[1])
        th, thd, thdd = traj.theta1 * s, traj.theta1 * sd, traj.theta1 * sdd
    else:
        th, thd, thdd = sine_sum(traj.theta_sines, t)
    k = traj.axis
    c = math.cos(th)
    sn = math.sin(th)
    cc = 1.0 - c
    # Rot(k, theta) = c 1 + s [k]x + (1 - c) k k^T (Rodrigues), then R = R0 Rot
    r00, r01, r02 = c + cc * k[0] * k[0], cc * k[0] * k[1] - sn * k[2], cc * k[0] * k[2] + sn * k[1]
    r10, r11, r12 = cc * k[1] * k[0] + sn * k[2], c + cc * k[1] * k[1], cc * k[1] * k[2] - sn * k[0]
    r20, r21, r22 = cc * k[2] * k[0] - sn * k[1], cc * k[2] * k[1] + sn * k[0], c + cc * k[2] * k[2]
    R0 = traj.R0
    for i in range(3):
        x0, x1, x2 = R0[i, 0], R0[i, 1], R0[i, 2]
        R[i, 0] = x0 * r00 + x1 * r10 + x2 * r20
        R[i, 1] = x0 * r01 + x1 * r11 + x2 * r21
        R[i, 2] = x0 * r02 + x1 * r12 + x2 * r22
        kw = x0 * k[0] + x1 * k[1] + x2 * k[2]  # (R0 k)_i, the world axis
        omega[i] = kw * thd
        alpha[i] = kw * thdd
