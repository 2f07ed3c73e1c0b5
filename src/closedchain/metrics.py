"""Run metrics (docs/model.md §8) as JSON-ready dicts, read from a run's :class:`closedchain.monitor.Summary`.

The summary is filled by the loop at every plant step (whatever the recording stride), with the definitions of
:mod:`closedchain.monitor`: kinematic metrics over all state rows, force metrics over the force rows (where a
torque is applied); RMS is the square root of the mean over the same rows. A single run, a batch row, a sweep
row and the report all read these same numbers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .model import INT_F12, ROLLING, Model, task_names
from .monitor import (
    MAX_FORCE_ERROR,
    MAX_FORCE_ERROR_INTERVAL,
    MAX_RATIO,
    MAX_RES_POS,
    MAX_RES_VEL,
    MAX_SQUEEZE_1,
    MAX_SQUEEZE_2,
    MIN_MARGIN,
    MIN_NORMAL,
    N_STATE_ROWS,
    Summary,
    completed,
    events_of,
    grasp_held,
    squeeze_rows,
)

if TYPE_CHECKING:
    from .loop import RunSettings
    from .sim import SimResult


def summary_metrics(model: Model, settings: RunSettings, f_d: np.ndarray, summary: Summary, *,
                    wall_time_s: float | None = None) -> dict[str, Any]:
    """The metrics of a run as a JSON-ready dict (keys documented in the README)."""
    names = task_names(model)
    rolling = [a for a in range(model.n_arms) if model.grasp_type[a] == ROLLING]
    sc = summary.scalars
    n_rows = max(int(summary.counts[N_STATE_ROWS]), 1)
    h = settings.h
    done = completed(summary, settings.n_steps)
    events = [ev.as_dict() for ev in events_of(summary, h)]
    max_e = {n: float(v) for n, v in zip(names, summary.max_e, strict=True)}
    out: dict[str, Any] = {
        "max_abs_error": max_e,
        "rms_error": {n: float(np.sqrt(v / n_rows)) for n, v in zip(names, summary.sq_e, strict=True)},
        "max_position_error": max_position_error(max_e),
        "max_abs_internal_force_error": float(sc[MAX_FORCE_ERROR]) if model.n_int else None,
        "max_abs_internal_force_error_interval": float(sc[MAX_FORCE_ERROR_INTERVAL]) if model.n_int else None,
        "min_normal_force": float(sc[MIN_NORMAL]) if rolling else None,
        "min_friction_margin": float(sc[MIN_MARGIN]) if rolling else None,
        "max_tangential_ratio": float(sc[MAX_RATIO]) if rolling else None,
        "contact_range": {str(a + 1): [float(summary.d_min[a]), float(summary.d_max[a])] for a in rolling},
        "max_constraint_residual": float(sc[MAX_RES_POS]),
        "max_velocity_residual": float(sc[MAX_RES_VEL]),
        "contact_held": grasp_held(done, events),
        "completed": done,
        "t_end": float(summary.end * h),
        "events": events,
        "slip_distance": {str(a + 1): float(summary.slip_sum[a] * h) for a in rolling},
        "longest_contact_loss": {str(a + 1): float(summary.loss_best[a] * h) for a in rolling},
    }
    if model.int_mode == INT_F12:
        out["max_abs_squeeze_error"] = {"1": float(sc[MAX_SQUEEZE_1]), "2": float(sc[MAX_SQUEEZE_2])}
    if wall_time_s is not None:
        out["wall_time_s"] = float(wall_time_s)
    return out


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """The metrics of a finished run."""
    return result.metrics()


def max_position_error(max_abs_error: dict[str, float]) -> float:
    """The object's largest position error: max over x and y of max |e| [m] (the paper's "position error")."""
    return float(max(max_abs_error["x"], max_abs_error["y"]))


def squeeze_forces(result: SimResult) -> np.ndarray | None:
    """For two palms (the paper's case): each palm's squeeze along the line of contacts, (rows, 2) [N].

    Column 0 is the paper's critical force F12 = lam_1 . e12; column 1 is F21 = -lam_2 . e12, the same squeeze
    seen at contact 2 (:func:`closedchain.monitor.squeeze_rows`). None for other grasp sets.
    """
    m = result.model
    if m.int_mode != INT_F12:
        return None
    n = result.rec.lam.shape[0]
    out = np.empty((n, 2))
    squeeze_rows(m, np.ascontiguousarray(result.rec.z[:n]), np.ascontiguousarray(result.rec.lam), out)
    return out
