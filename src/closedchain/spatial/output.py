"""A spatial run's folder: trajectory.csv, metrics.json, scenario.toml and figures, written like a planar run's
(a temporary folder moved into place at the end, a manifest, never over files closedchain did not write)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..output import fill_run_folder, staged_folder
from .chain import pose_of
from .control import rotation_error
from .run import TASK_NAMES, SpatialResult
from .scenario import SpatialSystem

FIGURES = {"errors": "task_errors.png", "internal": "internal_wrenches.png", "snapshots": "snapshots.png"}
"""Name -> file of each figure of a spatial run folder."""


def trajectory_columns(result: SpatialResult) -> tuple[list[str], np.ndarray]:
    """Column names and the (rows, n_cols) table of a spatial ``trajectory.csv``: t; per arm and joint q, qd, tau;
    the object's position, quaternion (w, x, y, z), velocity and angular velocity (world axes); the task error
    (position and rotation vector); each arm's weld wrench on the object [N m; N]; the internal wrench coordinates.
    Force columns exist for the plant steps where a torque is applied; the final row holds NaN there."""
    chain = result.plant.chain
    rec = result.rec
    n_rows = rec.z.shape[0]
    nq = chain.nq

    def pad(values: np.ndarray) -> np.ndarray:
        out = np.full(n_rows, np.nan)
        out[: len(values)] = values
        return out

    names, cols = ["t"], [result.t]
    joints = [(a + 1, j + 1, int(chain.arms.arm_q0[a]) + j) for a in range(chain.n_arms)
              for j in range(int(chain.arms.arm_nl[a]))]
    for prefix, data, padded in (("q", rec.z, False), ("qd", rec.zd, False), ("tau", rec.tau, True)):
        for arm, joint, idx in joints:
            names.append(f"{prefix}_{arm}_{joint}")
            cols.append(pad(data[:, idx]) if padded else data[:, idx])
    for k, label in enumerate(("x", "y", "z", "qw", "qx", "qy", "qz")):
        names.append(label)
        cols.append(rec.z[:, nq + k])
    for k, label in enumerate(("vx", "vy", "vz", "wx", "wy", "wz")):
        names.append(label)
        cols.append(rec.zd[:, nq + k])
    errors = task_errors(result)
    for k, label in enumerate(TASK_NAMES):
        names.append(f"e_{label}")
        cols.append(errors[:, k])
    for a in range(chain.n_arms):
        for k, label in enumerate(("mx", "my", "mz", "fx", "fy", "fz")):
            names.append(f"lam_{a + 1}_{label}")
            cols.append(pad(rec.lam[:, 6 * a + k]))
    for m in range(rec.f_int.shape[1]):
        names.append(f"y_{m + 1}")
        cols.append(pad(rec.f_int[:, m]))
    return names, np.column_stack(cols)


def task_errors(result: SpatialResult) -> np.ndarray:
    """(rows, 6) the task error of each kept state row: p_d - p [m] and log(R_d R^T) [rad], as the monitor
    measures it."""
    chain = result.plant.chain
    traj = result.traj
    out = np.full((len(result.t), 6), np.nan)
    for i, (t, x) in enumerate(zip(result.t, result.rec.z, strict=True)):
        if not np.all(np.isfinite(x)):
            continue
        p_d, R_d, *_ = traj.evaluate(float(t))
        p, R = pose_of(chain, x)
        out[i, :3] = p_d - p
        out[i, 3:] = rotation_error(np.ascontiguousarray(R_d), np.ascontiguousarray(R))
    return out


def write_spatial_run(result: SpatialResult, system: SpatialSystem, out_dir: Path, *, figures: bool = True,
                      overwrite: bool = False) -> dict[str, Any]:
    """Write a spatial run folder; returns the metrics written (see :func:`closedchain.output.write_run`)."""
    metrics = result.metrics()
    with staged_folder(out_dir, overwrite=overwrite, what=f"run of {system.scenario.name}") as tmp:
        names, table = trajectory_columns(result)
        draw = (lambda folder: _save_figures(result, system, folder, table, names)) if figures else None
        fill_run_folder(tmp, names, table, metrics, system.scenario, draw)
    return metrics


def _save_figures(result: SpatialResult, system: SpatialSystem, folder: Path, table: np.ndarray,
                  names: list[str]) -> None:
    from .figures import plot_internal_wrenches, plot_spatial_errors, plot_spatial_snapshots

    t = result.t
    good = np.all(np.isfinite(result.rec.z), axis=1)
    last = int(np.argmin(good)) if not good.all() else len(t)
    t, x = t[:last], result.rec.z[:last]
    e = table[:last, [names.index(f"e_{n}") for n in TASK_NAMES]]
    desired = np.array([result.traj.evaluate(float(s))[0] for s in t])
    figs = {"errors": plot_spatial_errors(t, e[:, :3], e[:, 3:], title=system.scenario.name),
            "snapshots": plot_spatial_snapshots(system.chain, t, x, object_size=system.object_size,
                                                desired_path=desired, title=system.scenario.name)}
    if result.rec.f_int.shape[1]:
        n = min(last, result.rec.f_int.shape[0])
        figs["internal"] = plot_internal_wrenches(t[:n], result.rec.f_int[:n], result.y_d, title=system.scenario.name)
    for name, fig in figs.items():
        fig.savefig(folder / FIGURES[name], dpi=100)
