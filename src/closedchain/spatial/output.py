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
    the object's position, quaternion (w, x, y, z), velocity and angular velocity (world axes); the desired position
    and the task error (position and rotation vector); each arm's weld wrench on the object [N m; N]; the internal
    wrench coordinates; the residuals max |g| and max |A nu|.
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
    p_d, errors = desired_and_errors(result)
    for k, label in enumerate(TASK_NAMES[:3]):
        names.append(f"{label}_d")
        cols.append(p_d[:, k])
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
    names += ["res_pos", "res_vel"]
    cols += [rec.res[:, 0], rec.res[:, 1]]
    return names, np.column_stack(cols)


def desired_and_errors(result: SpatialResult) -> tuple[np.ndarray, np.ndarray]:
    """((rows, 3) the desired position p_d [m], (rows, 6) the task error p_d - p [m] and log(R_d R^T) [rad]) of each
    kept state row, as the monitor measures it (NaN from a row that is not finite)."""
    chain = result.plant.chain
    n = len(result.t)
    p_d, errors = np.full((n, 3), np.nan), np.full((n, 6), np.nan)
    for i, (t, x) in enumerate(zip(result.t, result.rec.z, strict=True)):
        p_d[i], R_d, *_ = result.traj.evaluate(float(t))
        if not np.all(np.isfinite(x)):
            continue
        p, R = pose_of(chain, x)
        errors[i, :3] = p_d[i] - p
        errors[i, 3:] = rotation_error(np.ascontiguousarray(R_d), np.ascontiguousarray(R))
    return p_d, errors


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
    desired = table[:last, [names.index(f"{n}_d") for n in TASK_NAMES[:3]]]
    figs = {"errors": plot_spatial_errors(t, e[:, :3], e[:, 3:], title=system.scenario.name),
            "snapshots": plot_spatial_snapshots(system.chain, t, x, object_size=system.object_size,
                                                desired_path=desired, title=system.scenario.name)}
    if result.rec.f_int.shape[1]:
        n = min(last, result.rec.f_int.shape[0])
        figs["internal"] = plot_internal_wrenches(t[:n], result.rec.f_int[:n], result.y_d, title=system.scenario.name)
    for name, fig in figs.items():
        fig.savefig(folder / FIGURES[name], dpi=100)
