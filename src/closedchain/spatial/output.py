"""A spatial run's folder: trajectory.csv, metrics.json, scenario.toml and figures, written like a planar run's
(a temporary folder moved into place at the end, a manifest, never over files closedchain did not write)."""

from __future__ import annotations

import json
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
    e = table[:, [names.index(f"e_{n}") for n in TASK_NAMES]]
    desired = table[:, [names.index(f"{n}_d") for n in TASK_NAMES[:3]]]
    save_spatial_figures(system, result.t, result.rec.z, e, desired, result.rec.f_int, result.y_d, folder)


def figures_job(result: SpatialResult, system: SpatialSystem, folder: Path):
    """A job (see :mod:`closedchain.drawing`) that draws the run's figures (:func:`figure_files`) into ``folder``
    (made if missing), from the errors the run folder's ``trajectory.csv`` holds (:func:`desired_and_errors`);
    returns their paths."""
    def job() -> list[Path]:
        Path(folder).mkdir(parents=True, exist_ok=True)
        desired, e = desired_and_errors(result)
        return save_spatial_figures(system, result.t, result.rec.z, e, desired, result.rec.f_int, result.y_d,
                                    Path(folder))

    return job


def figure_files(system: SpatialSystem) -> list[str]:
    """The figures :func:`save_spatial_figures` draws for a run of ``system``, in :data:`FIGURES`' order (the internal
    wrenches only where the chain has internal wrench coordinates)."""
    return [file for name, file in FIGURES.items() if name != "internal" or system.chain.nc > 6]


def save_spatial_figures(system: SpatialSystem, t: np.ndarray, x: np.ndarray, e: np.ndarray, desired: np.ndarray,
                         y: np.ndarray, y_d: np.ndarray, folder: Path) -> list[Path]:
    """A spatial run's figures (:func:`figure_files`) into ``folder``, up to the last finite state row; the one drawing
    of the run folder writer and of ``closedchain plot``.

    Args:
        t: (rows,) [s]; x: (rows, nx) configurations; e: (rows, 6) task errors [m, rad]; desired: (rows, 3) desired
            object position [m]; y: (rows or rows - 1, nc - 6) internal wrench coordinates [N, N m]; y_d: (nc - 6,)
            their desired values.
    """
    from .figures import plot_internal_wrenches, plot_spatial_errors, plot_spatial_snapshots

    good = np.all(np.isfinite(x), axis=1)
    last = int(np.argmin(good)) if not good.all() else len(t)
    t, x = t[:last], x[:last]
    name = system.scenario.name
    figs = {"errors": plot_spatial_errors(t, e[:last, :3], e[:last, 3:], title=name),
            "snapshots": plot_spatial_snapshots(system.chain, t, x, object_size=system.object_size,
                                                desired_path=desired[:last], title=name)}
    if system.chain.nc > 6:
        n = min(last, y.shape[0])
        figs["internal"] = plot_internal_wrenches(t[:n], y[:n], y_d, title=name)
    paths = []
    for key in FIGURES:
        if key in figs:
            figs[key].savefig(folder / FIGURES[key], dpi=100)
            paths.append(folder / FIGURES[key])
    return paths


# --- reading a spatial run folder back ------------------------------------------------------------------------------


@dataclass(frozen=True)
class SpatialRunFolder:
    """A spatial run read back from its folder (the spatial sibling of :class:`closedchain.rundir.RunFolder`: the
    folder's columns differ from a planar run's, so it holds the table's arrays rather than a rebuilt result).

    Attributes:
        folder: the run folder; system: the compiled scenario of ``scenario.toml``; metrics: ``metrics.json``.
        t: (rows,) time of each row [s]; x: (rows, nx) configurations [rad, m; quaternion w x y z];
        nu: (rows, nv) velocities; lam: (rows - 1, nc) weld wrenches on the object [N m; N] (the plant steps where
        a torque was applied); desired: (rows, 3) desired object position [m]; e: (rows, 6) task errors p_d - p [m]
        and log(R_d R^T) [rad]; y: (rows - 1, nc - 6) internal wrench coordinates C^T lam [N, N m].
    """

    folder: Path
    system: SpatialSystem
    metrics: dict[str, Any]
    t: np.ndarray
    x: np.ndarray
    nu: np.ndarray
    lam: np.ndarray
    desired: np.ndarray
    e: np.ndarray
    y: np.ndarray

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
    e = data[:, [col[f"e_{n}"] for n in TASK_NAMES]]
    y = data[: -(-end // stride)][:, [col[f"y_{m + 1}"] for m in range(chain.nc - 6)]]
    return SpatialRunFolder(folder, system, metrics, data[:, 0].copy(), np.ascontiguousarray(x),
                            np.ascontiguousarray(nu), np.ascontiguousarray(lam), np.ascontiguousarray(desired),
                            np.ascontiguousarray(e), np.ascontiguousarray(y))


def save_run_figures(run: SpatialRunFolder, folder: Path) -> list[Path]:
    """Redraw a spatial run folder's figures (:func:`figure_files`) from its files into ``folder``: the same drawing
    as the writer's, from the same numbers (the files hold them to the last bit)."""
    return save_spatial_figures(run.system, run.t, run.x, run.e, run.desired, run.y, run.system.controller.y_d,
                                Path(folder))


def rerun(run: SpatialRunFolder):
    """Run a spatial run folder's scenario again, from its scenario.toml and the learned files it names (a net's
    start weights, ``nn_weights_initial.npz``), with the recording of the original run; returns (result,
    controller) as :func:`closedchain.spatial.controllers.simulate_system` does."""
    from .controllers import simulate_system

    return simulate_system(run.system)


def reproduction(result: SpatialResult, run: SpatialRunFolder) -> dict[str, Any]:
    """How a rerun's result compares with the folder it reran: its trajectory table (:func:`trajectory_columns`)
    against the folder's ``trajectory.csv`` (written with 17 significant digits, so a float64 reads back exactly)
    and its metrics against ``metrics.json`` (the wall time left out).

    Returns:
        {"identical": every entry of the table equal (NaN where NaN) and the metrics equal; "columns": the columns
        that differ, in order; "rows": (rerun's, folder's) row counts; "max_state_difference": max |difference| in
        q and the object pose (x, y, z, quaternion) over the rows both have [rad, m, -]; "metrics_equal": bool}.
    """
    from ..rundir import read_metrics, read_trajectory

    names, table = trajectory_columns(result)
    file_names, data = read_trajectory(Path(run.folder) / "trajectory.csv")
    col = {name: k for k, name in enumerate(file_names)}  # the reader checked that they are the chain's columns
    n = min(table.shape[0], data.shape[0])
    differ = [name for k, name in enumerate(names) if table.shape[0] != data.shape[0]
              or not np.array_equal(table[:, k], data[:, col[name]], equal_nan=True)]
    nx = result.plant.nz
    state = np.abs(result.rec.z[:n, :nx] - run.x[:n, :nx])
    mine, theirs = json.loads(json.dumps(result.metrics())), dict(read_metrics(Path(run.folder)))
    for m in (mine, theirs):
        m.pop("wall_time_s", None)
        m.pop("figures_error", None)
    return {"identical": not differ and mine == theirs, "columns": differ,
            "rows": (int(table.shape[0]), int(data.shape[0])),
            "max_state_difference": float(np.nanmax(state)) if state.size else float("nan"),
            "metrics_equal": mine == theirs}


def save_run_animation(run: SpatialRunFolder, path: Path, *, fps: float = 25, progress=None) -> Path:
    """A spatial run folder's animation (GIF, or MP4 where ffmpeg is found): the arms, the box, the internal weld
    wrenches and the desired path, in real time up to the last finite row (:func:`.figures.save_spatial_animation`)."""
    from .figures import save_spatial_animation

    lam = run.lam if run.lam.shape[0] in (run.t.shape[0], run.t.shape[0] - 1) else None
    return save_spatial_animation(run.system.chain, run.t, run.x, path, object_size=run.object_size, fps=fps,
                                  lam_rows=lam, desired_path=run.desired, title=run.name, progress=progress)
