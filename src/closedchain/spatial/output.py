"""A spatial run's folder: trajectory.csv, metrics.json, scenario.toml and figures, written like a planar run's
(a temporary folder moved into place at the end, a manifest, never over files closedchain did not write)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..output import fill_run_folder, staged_folder, write_trials
from .chain import SpatialChain, pose_of
from .control import rotation_error
from .run import TASK_NAMES, SpatialResult
from .scenario import SpatialSystem

FIGURES = {"errors": "task_errors.png", "internal": "internal_wrenches.png", "snapshots": "snapshots.png"}
"""Name -> file of each figure of a spatial run folder."""


def column_names(chain: SpatialChain) -> list[str]:
    """The columns of a spatial ``trajectory.csv`` of ``chain``, in order (:func:`trajectory_columns` writes them,
    :func:`load_spatial_run` checks a folder's against them)."""
    joints = [(a + 1, j + 1) for a in range(chain.n_arms) for j in range(int(chain.arms.arm_nl[a]))]
    names = ["t"]
    for prefix in ("q", "qd", "tau"):
        names += [f"{prefix}_{arm}_{joint}" for arm, joint in joints]
    names += ["x", "y", "z", "qw", "qx", "qy", "qz", "vx", "vy", "vz", "wx", "wy", "wz"]
    names += [f"{label}_d" for label in TASK_NAMES[:3]] + [f"e_{label}" for label in TASK_NAMES]
    names += [f"lam_{a + 1}_{label}" for a in range(chain.n_arms) for label in ("mx", "my", "mz", "fx", "fy", "fz")]
    names += [f"y_{m + 1}" for m in range(chain.nc - 6)]
    return names + ["res_pos", "res_vel"]


def trajectory_columns(result: SpatialResult) -> tuple[list[str], np.ndarray]:
    """Column names (:func:`column_names`) and the (rows, n_cols) table of a spatial ``trajectory.csv``: t; per arm
    and joint q, qd, tau; the object's position, quaternion (w, x, y, z), velocity and angular velocity (world axes);
    the desired position and the task error (position and rotation vector); each arm's weld wrench on the object
    [N m; N]; the internal wrench coordinates; the residuals max |g| and max |A nu|.
    Force columns exist for the plant steps where a torque is applied; the final row holds NaN there."""
    chain = result.plant.chain
    rec = result.rec
    n_rows = rec.z.shape[0]
    nq = chain.nq

    def pad(values: np.ndarray) -> np.ndarray:
        out = np.full(n_rows, np.nan)
        out[: len(values)] = values
        return out

    cols = [result.t]
    joints = [int(chain.arms.arm_q0[a]) + j for a in range(chain.n_arms) for j in range(int(chain.arms.arm_nl[a]))]
    for data, padded in ((rec.z, False), (rec.zd, False), (rec.tau, True)):
        cols += [pad(data[:, idx]) if padded else data[:, idx] for idx in joints]
    cols += [rec.z[:, nq + k] for k in range(7)] + [rec.zd[:, nq + k] for k in range(6)]
    p_d, errors = desired_and_errors(result)
    cols += [p_d[:, k] for k in range(3)] + [errors[:, k] for k in range(len(TASK_NAMES))]
    cols += [pad(rec.lam[:, r]) for r in range(chain.nc)]
    cols += [pad(rec.f_int[:, m]) for m in range(rec.f_int.shape[1])]
    cols += [rec.res[:, 0], rec.res[:, 1]]
    return column_names(chain), np.column_stack(cols)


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
                      overwrite: bool = False, controller: Any = None) -> dict[str, Any]:
    """Write a spatial run folder; returns the metrics written (see :func:`closedchain.output.write_run`).

    For a learning ``controller`` (one with ``save_learned``: the neural compensator) what it started from and
    learned is saved as in a planar run folder (``nn_weights_initial.npz``, which the folder's scenario.toml names,
    and ``nn_weights.npz``), so that the folder reruns its run exactly."""
    metrics = result.metrics()
    with staged_folder(out_dir, overwrite=overwrite, what=f"run of {system.scenario.name}") as tmp:
        scenario = system.scenario
        if controller is not None and hasattr(controller, "save_learned") and result.ctrl_state is not None:
            scenario = controller.save_learned(tmp, result.ctrl_state, scenario)
        names, table = trajectory_columns(result)
        draw = (lambda folder: _save_figures(result, system, folder, table, names)) if figures else None
        fill_run_folder(tmp, names, table, metrics, scenario, draw)
    return metrics


def write_spatial_trials(trials, system: SpatialSystem, folder: Path, *, prefix: str = "trial-",
                         figures: str = "none") -> None:
    """Write each trial of a :class:`closedchain.learning.TrialsResult` of a spatial scenario as a spatial run
    folder ``<prefix><k>/`` in ``folder`` (with its start and end weights), and ``learning_curve.csv`` (the planar
    :func:`closedchain.output.write_trials` for spatial runs).

    Args:
        figures: which trials get the run figures: "none", "last" or "all".
    """
    write_trials(trials, system, folder, prefix=prefix, figures=figures, writer=write_spatial_run)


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


# --- reading a spatial run folder back ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SpatialRunFolder:
    """A spatial run read back from its folder (the spatial sibling of :class:`closedchain.rundir.RunFolder`: the
    folder's columns differ from a planar run's, so it holds the table's arrays rather than a rebuilt result).

    Attributes:
        folder: the run folder; system: the compiled scenario of ``scenario.toml``; metrics: ``metrics.json``.
        t: (rows,) time of each row [s]; x: (rows, nx) configurations [rad, m; quaternion w x y z];
        nu: (rows, nv) velocities; lam: (rows - 1, nc) weld wrenches on the object [N m; N] (the plant steps where
        a torque was applied); desired: (rows, 3) desired object position [m].
    """

    folder: Path
    system: SpatialSystem
    metrics: dict[str, Any]
    t: np.ndarray
    x: np.ndarray
    nu: np.ndarray
    lam: np.ndarray
    desired: np.ndarray

    @property
    def name(self) -> str:
        return self.system.scenario.name

    @property
    def object_size(self) -> tuple[float, float, float]:
        return self.system.object_size


def load_spatial_run(folder: str | Path) -> SpatialRunFolder:
    """Read a spatial run folder back, checked as :func:`closedchain.rundir.load_run` checks a planar one (every
    file there and readable, the columns those of the scenario's chain, one row per recorded plant step over the
    span metrics.json says the run covered, finite torques wherever one was applied).

    Raises:
        closedchain.rundir.RunFolderError: naming the file and what was expected (also for a planar run folder).
    """
    from ..rundir import RunFolderError, check_trajectory, read_metrics, read_trajectory, run_folder_system

    folder = Path(folder)
    system = run_folder_system(folder)
    if not isinstance(system, SpatialSystem):
        raise RunFolderError(f"{folder}: a planar run (scenario.toml has no kind = \"spatial\"); read it with "
                             "closedchain.rundir.load_run")
    metrics = read_metrics(folder)
    names, data = read_trajectory(folder / "trajectory.csv")
    end = check_trajectory(system, names, data, metrics, folder, expected=set(column_names(system.chain)))
    stride = max(int(system.scenario.simulation.record_every), 1)
    col = {n: i for i, n in enumerate(names)}
    chain = system.chain
    joints = [f"_{a + 1}_{j + 1}" for a in range(chain.n_arms) for j in range(int(chain.arms.arm_nl[a]))]
    x = data[:, [col["q" + j] for j in joints] + [col[n] for n in ("x", "y", "z", "qw", "qx", "qy", "qz")]]
    nu = data[:, [col["qd" + j] for j in joints] + [col[n] for n in ("vx", "vy", "vz", "wx", "wy", "wz")]]
    lam_cols = [col[f"lam_{a + 1}_{k}"] for a in range(chain.n_arms) for k in ("mx", "my", "mz", "fx", "fy", "fz")]
    lam = data[: -(-end // stride)][:, lam_cols]
    desired = data[:, [col[f"{n}_d"] for n in TASK_NAMES[:3]]]
    return SpatialRunFolder(folder, system, metrics, data[:, 0].copy(), np.ascontiguousarray(x),
                            np.ascontiguousarray(nu), np.ascontiguousarray(lam), np.ascontiguousarray(desired))


def save_run_animation(run: SpatialRunFolder, path: Path, *, fps: float = 25, progress=None) -> Path:
    """A spatial run folder's animation (GIF, or MP4 where ffmpeg is found): the arms, the box, the internal weld
    wrenches and the desired path, in real time up to the last finite row (:func:`.figures.save_spatial_animation`)."""
    from .figures import save_spatial_animation

    lam = run.lam if run.lam.shape[0] in (run.t.shape[0], run.t.shape[0] - 1) else None
    return save_spatial_animation(run.system.chain, run.t, run.x, path, object_size=run.object_size, fps=fps,
                                  lam_rows=lam, desired_path=run.desired, title=run.name, progress=progress)
