"""Run metrics (MODEL.md section 8): taken over the whole run.

Kinematic metrics use all J + 1 samples, force metrics the first J (where a torque is applied). RMS is
the square root of the mean over the same samples.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .model import ROLLING
from .sim import SimResult


def _none_if_empty(values: np.ndarray, fn) -> float | None:
    return float(fn(values)) if values.size else None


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
    }
