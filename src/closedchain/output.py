"""Result files: the interface users script against.

A run folder holds ``trajectory.csv`` (one row per plant step, full float64 precision), ``metrics.json``,
``scenario.toml`` (the resolved scenario: a run can be reproduced from its folder alone) and PNG figures.
Files are written to a temporary folder first and moved into place at the end, so a failure never leaves
half-written results.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .model import INT_F12, ROLLING
from .nn import save_weights
from .scenario import Scenario, System, validate
from .sim import SimResult


def trajectory_columns(result: SimResult) -> tuple[list[str], np.ndarray]:
    """Column names and the (J+1, n_cols) table of ``trajectory.csv``.

    Force columns exist for the J plant steps where a torque is applied; the final row holds NaN there.
    """
    m = result.model
    rec = result.rec
    n_rows = rec.z.shape[0]
    names: list[str] = ["t"]
    cols: list[np.ndarray] = [result.t]

    def pad(values: np.ndarray) -> np.ndarray:
        out = np.full(n_rows, np.nan)
        out[: len(values)] = values
        return out

    joint = [(a + 1, j + 1, int(m.arm_q0[a]) + j) for a in range(m.n_arms) for j in range(int(m.arm_nl[a]))]
    for prefix, data, padded in (("q", rec.z, False), ("qd", rec.zd, False), ("tau", rec.tau, True)):
        for arm, link, idx in joint:
            names.append(f"{prefix}_{arm}_{link}")
            cols.append(pad(data[:, idx]) if padded else data[:, idx])
    nq = m.nq
    for k, label in enumerate(("x", "y", "psi")):
        names.append(label)
        cols.append(rec.z[:, nq + k])
    for k, label in enumerate(("xd", "yd", "psid")):
        names.append(label)
        cols.append(rec.zd[:, nq + k])
    task = result.task_names
    for i, n in enumerate(task):
        names.append(f"{n}_d")
        cols.append(result.p_d[:, i])
    for i, n in enumerate(task):
        names.append(f"e_{n}")
        cols.append(result.e[:, i])
    if m.int_mode == INT_F12:
        names.append("F12")
        cols.append(pad(rec.f_int[:, 0]))
    else:
        for k in range(m.n_int):
            names.append(f"F_int_{k + 1}")
            cols.append(pad(rec.f_int[:, k]))
    for a in range(m.n_arms):
        r0 = int(m.grasp_row0[a])
        parts = ("x", "y") if m.grasp_type[a] == ROLLING else ("x", "y", "m")
        for c, label in enumerate(parts):
            names.append(f"lam_{a + 1}_{label}")
            cols.append(pad(rec.lam[:, r0 + c]))
    for a in range(m.n_arms):
        if m.grasp_type[a] != ROLLING:
            continue
        N, T, d = rec.contact[:, a, 0], rec.contact[:, a, 1], rec.contact[:, a, 2]
        for label, values in (("N", N), ("T", T), ("margin", m.mu * N - np.abs(T)), ("d", d), ("slip", rec.slip[:, a])):
            names.append(f"{label}_{a + 1}")
            cols.append(pad(values))
    names += ["res_pos", "res_vel"]
    cols += [rec.res[:, 0], rec.res[:, 1]]
    return names, np.column_stack(cols)


def resolved_scenario_toml(scenario: Scenario) -> str:
    """The scenario with every default filled in, as TOML."""
    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))


def read_trajectory(path: Path) -> tuple[list[str], np.ndarray]:
    """Read a ``trajectory.csv`` back: column names and the float64 table."""
    with open(path) as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return header, data


def load_run_scenario(folder: Path) -> Scenario:
    """The resolved scenario saved in a run folder."""
    import tomllib

    path = Path(folder) / "scenario.toml"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: not a closedchain run folder")
    return validate(tomllib.loads(path.read_text()), str(path))


def torque_history(folder: Path, system: System) -> np.ndarray:
    """The torque of each control interval, read from a run folder's trajectory.csv (K, nq) [N m]."""
    names, data = read_trajectory(Path(folder) / "trajectory.csv")
    m = system.model
    cols = [names.index(f"tau_{a + 1}_{j + 1}") for a in range(m.n_arms) for j in range(int(m.arm_nl[a]))]
    n_sub = system.settings.steps_per_ctrl
    return data[:-1:n_sub][:, cols]


@contextmanager
def staged_folder(out_dir: Path, *, replace: bool = False) -> Iterator[Path]:
    """Yield a temporary folder beside ``out_dir``; on success its entries replace those of ``out_dir``.

    Entries of ``out_dir`` with other names are kept, unless ``replace`` (then the old folder goes as a
    whole). On an exception nothing of the new content appears and the old folder is untouched.
    """
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; results are ordinary folders
    try:
        yield tmp
        if replace and out_dir.exists():
            shutil.rmtree(out_dir)
        if not out_dir.exists():
            tmp.rename(out_dir)
            return
        for path in sorted(tmp.iterdir()):
            target = out_dir / path.name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            path.replace(target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_run(result: SimResult, system: System, out_dir: Path, *, figures: bool = True,
              extra: dict[str, Any] | None = None, controller: Any = None) -> dict[str, Any]:
    """Write a run folder; returns the metrics written.

    Everything goes into a temporary folder beside ``out_dir`` and is moved into place at the end. For a
    neural compensator (``controller`` with ``initial`` weights and a final state holding weights) the net is
    saved too: ``nn_weights_initial.npz`` (what the run started from: reloading it with the same settings
    repeats the run exactly) and ``nn_weights.npz`` (what it ended with).
    """
    from .figures import save_figures
    from .metrics import compute_metrics

    metrics = compute_metrics(result)
    if extra:
        metrics.update(extra)
    with staged_folder(out_dir) as tmp:
        names, table = trajectory_columns(result)
        np.savetxt(tmp / "trajectory.csv", table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
        (tmp / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        (tmp / "scenario.toml").write_text(resolved_scenario_toml(system.scenario))
        final = getattr(result.ctrl_state, "weights", None)
        if controller is not None and final is not None and getattr(controller, "initial", None) is not None:
            save_weights(tmp / "nn_weights_initial.npz", controller.initial, controller.meta)
            save_weights(tmp / "nn_weights.npz", final, controller.meta)
        if figures:
            size = system.scenario.object.size
            save_figures(result, tmp, object_size=tuple(size) if size else None)
    return metrics


def write_learning_curve(trials, path: Path) -> None:
    """The learning curve of a :class:`closedchain.learning.TrialsResult` as CSV: one row per trial, max and RMS
    error per task coordinate [m, rad]."""
    curve = trials.learning_curve()
    keys = list(curve)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(keys)
        for row in zip(*(curve[k] for k in keys), strict=True):
            writer.writerow([int(row[0])] + [f"{v:.17g}" for v in row[1:]])


def write_trials(trials, system: System, folder: Path, *, prefix: str = "trial-", figures: str = "none") -> None:
    """Write each trial of a :class:`closedchain.learning.TrialsResult` as a run folder ``<prefix><k>/`` in
    ``folder`` (with its start and end weights), and ``learning_curve.csv``.

    Args:
        figures: which trials get the run figures: "none", "last" or "all".
    """
    n = len(trials.results)
    for k, (result, ctrl) in enumerate(zip(trials.results, trials.controllers, strict=True), start=1):
        draw = figures == "all" or (figures == "last" and k == n)
        write_run(result, system, Path(folder) / f"{prefix}{k}", figures=draw, controller=ctrl)
    write_learning_curve(trials, Path(folder) / "learning_curve.csv")
