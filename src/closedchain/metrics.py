"""Run metrics (MODEL.md section 8): taken over the whole run.

Kinematic metrics use all J + 1 samples, force metrics the first J (where a torque is applied). RMS is
the square root of the mean over the same samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .model import INT_F12, ROLLING
from .sim import SimResult


def squeeze_forces(result: SimResult) -> np.ndarray | None:
    """For two palms (the paper's case): each palm's squeeze along the line of contacts, (J, 2) [N].

    Column 0 is the paper's critical force F12 = lam_1 . e12; column 1 is F21 = -lam_2 . e12, the same
    squeeze seen at contact 2. They differ by the part of the force that accelerates the object along e12.
    None for other grasp sets.
    """
    m = result.model
    if m.int_mode != INT_F12:
        return None
    J = result.rec.lam.shape[0]
    z = result.rec.z[:J]
    O = z[:, m.nq : m.nq + 2]
    pts = []
    for a in range(2):
        q0, nl = int(m.arm_q0[a]), int(m.arm_nl[a])
        phi = m.arm_base_angle[a] + z[:, q0 : q0 + nl].sum(axis=1)
        rs = m.obj_radius * m.palm_sigma[a]
        pts.append(O + rs * np.column_stack([np.sin(phi), -np.cos(phi)]))
    e12 = pts[1] - pts[0]
    e12 /= np.linalg.norm(e12, axis=1, keepdims=True)
    lam = result.rec.lam
    r0, r1 = int(m.grasp_row0[0]), int(m.grasp_row0[1])
    f12 = np.sum(lam[:, r0 : r0 + 2] * e12, axis=1)
    f21 = -np.sum(lam[:, r1 : r1 + 2] * e12, axis=1)
    return np.column_stack([f12, f21])


def _none_if_empty(values: np.ndarray, fn) -> float | None:
    return float(fn(values)) if values.size else None


def _longest_run(mask: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D mask."""
    best = run = 0
    for value in mask:
        run = run + 1 if value else 0
        best = max(best, run)
    return best


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The metrics of a run as a JSON-ready dict (keys documented in the README)."""
    m = result.model
    names = result.task_names
    e = result.e
    rec = result.rec
    rolling = [a for a in range(m.n_arms) if m.grasp_type[a] == ROLLING]
    N = rec.contact[:, rolling, 0]
    T = rec.contact[:, rolling, 1]
    d = rec.contact[:, rolling, 2]
    margin = m.mu * N - np.abs(T)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(T) / N
    f_err = np.abs(rec.f_int - result.f_d[None, :]) if m.n_int else np.zeros((0, 0))
    palm = {a: float(m.link_len[m.arm_q0[a] + m.arm_nl[a] - 1]) for a in rolling}
    held = bool(
        result.completed
        and np.all(N > 0)
        and np.all(np.abs(T) <= m.mu * N)
        and all(np.all((d[:, i] >= 0) & (d[:, i] <= palm[a])) for i, a in enumerate(rolling))
    )
    squeeze = squeeze_forces(result)
    h = result.settings.h
    slip = rec.slip[:, rolling]
    extra: dict[str, Any] = {
        "slip_distance": {str(a + 1): float(np.nansum(np.abs(slip[:, i])) * h) for i, a in enumerate(rolling)},
        "longest_contact_loss": {str(a + 1): _longest_run(~(N[:, i] > 0)) * h for i, a in enumerate(rolling)},
    }
    if squeeze is not None and squeeze.size:
        err = np.abs(squeeze - result.f_d[0])
        extra["max_abs_squeeze_error"] = {"1": float(err[:, 0].max()), "2": float(err[:, 1].max())}
    return {
        "max_abs_error": {n: float(np.max(np.abs(e[:, i]))) for i, n in enumerate(names)},
        "rms_error": {n: float(np.sqrt(np.mean(e[:, i] ** 2))) for i, n in enumerate(names)},
        "max_abs_internal_force_error": _none_if_empty(f_err, np.max),
        "min_normal_force": _none_if_empty(N, np.min),
        "min_friction_margin": _none_if_empty(margin, np.min),
        "max_tangential_ratio": _none_if_empty(ratio, np.max),
        "contact_range": {str(a + 1): [float(d[:, i].min()), float(d[:, i].max())] for i, a in enumerate(rolling)},
        "max_constraint_residual": float(np.nanmax(rec.res[:, 0])),
        "max_velocity_residual": float(np.nanmax(rec.res[:, 1])),
        "contact_held": held,
        "completed": bool(result.completed),
        "t_end": float(result.t[-1]),
        "events": [ev.as_dict() for ev in result.events],
        "wall_time_s": float(result.wall_time_s),
    } | extra
