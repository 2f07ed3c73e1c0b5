"""Result files: the interface users script against.

A run folder holds ``trajectory.csv`` (one row per plant step, full float64 precision), ``metrics.json``,
``scenario.toml`` (the resolved scenario: a run can be reproduced from its folder alone) and PNG figures.
Files are written to a temporary folder first and moved into place at the end, so a failure never leaves
half-written results. Every folder closedchain writes holds a manifest (``.closedchain.json``) listing what it
wrote; a folder without one is never written into, and one with it is replaced only on request (``--overwrite``),
and then only the entries it lists.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from .model import INT_F12, ROLLING
from .scenario import Scenario, ScenarioError, System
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


def csv_cell(value: Any) -> Any:
    """A value as a table cell of the CSV files closedchain writes: floats to all 17 digits, None empty."""
    if isinstance(value, float):
        return repr(value)
    return "" if value is None else value


def resolved_scenario_toml(scenario: Scenario) -> str:
    """The scenario with every default filled in, as TOML."""
    return tomli_w.dumps(scenario.model_dump(mode="json", exclude_none=True))


MANIFEST = ".closedchain.json"
"""The file by which closedchain marks a folder it wrote, listing the entries it wrote there."""


class OutputError(ScenarioError):
    """A folder or file that closedchain will not write into (it would lose something closedchain did not write)."""


def read_manifest(folder: Path) -> dict | None:
    """The manifest of a folder closedchain wrote, or None."""
    path = Path(folder) / MANIFEST
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("writer") == "closedchain" else None


def _listing(names: list[str], limit: int = 5) -> str:
    shown = ", ".join(sorted(names)[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def check_output_folder(out_dir: Path, *, overwrite: bool = False, option: str = "--out") -> None:
    """Refuse a folder that writing into could lose something; raise :class:`OutputError` saying what to do.

    A missing or empty folder is fine. A folder closedchain wrote (it holds a manifest) is replaced only with
    ``overwrite``, and then only the entries its manifest lists; anything else in it is kept. Any other
    non-empty folder, or a path that is not a folder, is refused.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is a file, not a folder; choose a folder (nothing was written)")
    for parent in out.parents:
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"{option} {out}: {parent} is a file, so no folder can be made below it")
    if not out.is_dir():
        return
    entries = [p.name for p in out.iterdir()]
    if not entries:
        return
    manifest = read_manifest(out)
    if manifest is None:
        raise OutputError(
            f"{option} {out}: the folder is not empty ({_listing(entries)}) and closedchain did not write it; "
            f"choose another folder (nothing was changed)"
        )
    if not overwrite:
        raise OutputError(
            f"{option} {out}: holds earlier closedchain results ({manifest.get('what', 'results')}, written "
            f"{manifest.get('written', '?')}); add --overwrite to replace them (files that closedchain did not "
            f"write there are kept), or choose another folder"
        )


@contextmanager
def staged_folder(out_dir: Path, *, overwrite: bool = False, what: str = "results") -> Iterator[Path]:
    """Yield a temporary folder beside ``out_dir``; on success its entries are moved into ``out_dir``.

    ``out_dir`` is checked first (:func:`check_output_folder`). With ``overwrite``, the entries of an earlier
    closedchain folder that its manifest lists go; entries it does not list (a user's notes) stay. The new
    content gets a manifest naming what it holds (``what``). On an exception nothing of the new content
    appears and the old folder is untouched.
    """
    out_dir = Path(out_dir)
    check_output_folder(out_dir, overwrite=overwrite)
    try:
        out_dir.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}-", dir=out_dir.parent))
    except OSError as exc:
        raise OutputError(f"--out {out_dir}: cannot write there ({exc.strerror or exc})") from None
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; results are ordinary folders
    try:
        try:
            yield tmp
            names = sorted(p.name for p in tmp.iterdir())
            manifest = {"writer": "closedchain", "version": _version(), "what": what,
                        "written": time.strftime("%Y-%m-%d %H:%M:%S"), "entries": names}
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
            _move_in(tmp, out_dir, overwrite=overwrite)
        except OSError as exc:  # a full disk, a folder made read-only while we ran, ...
            raise OutputError(f"--out {out_dir}: writing the results failed ({exc.strerror or exc}); nothing of "
                              "them was kept and the folder is as it was") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _move_in(tmp: Path, out_dir: Path, *, overwrite: bool) -> None:
    if not out_dir.exists():
        tmp.rename(out_dir)
        return
    check_output_folder(out_dir, overwrite=overwrite)  # again: the folder may have changed while we ran
    old = read_manifest(out_dir)
    ours = set(old.get("entries", [])) | {MANIFEST} if old else set()
    new = [p.name for p in tmp.iterdir()]
    clash = [n for n in new if (out_dir / n).exists() and n not in ours]
    if clash:
        raise OutputError(f"--out {out_dir}: would replace {_listing(clash)}, which closedchain did not write there; "
                          "move it away or choose another folder (nothing was changed)")
    for name in sorted(ours):
        target = out_dir / name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        elif target.exists() or target.is_symlink():
            target.unlink()
    for name in new:
        (tmp / name).replace(out_dir / name)


def check_adding(folder: Path, names: list[str], *, option: str = "--out") -> None:
    """Refuse adding the files ``names`` to ``folder`` where one would replace a file closedchain did not write.

    A name that is free is fine anywhere; an existing file only where the folder's manifest lists it.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{option} {folder}: is a file, not a folder (nothing was written)")
    manifest = read_manifest(folder) or {}
    ours = set(manifest.get("entries", []))
    for name in names:
        target = folder / name
        if target.is_dir():
            raise OutputError(f"{option} {target}: is a folder; choose a file name (nothing was written)")
        if (target.exists() or target.is_symlink()) and name not in ours:
            listed = f"{folder / MANIFEST} does not list it" if manifest else f"{folder} has no {MANIFEST}"
            raise OutputError(f"{option} {target}: exists and closedchain did not write it ({listed}); move it "
                              "away or choose another name (nothing was changed)")


@contextmanager
def adding_files(folder: Path, names: list[str], *, option: str = "--out") -> Iterator[Path]:
    """Yield a temporary folder; on success the files ``names`` written there are moved into ``folder``.

    For adding figures to a folder closedchain wrote (a run folder): checked first and again at the end
    (:func:`check_adding`), so only files its manifest lists are replaced; the manifest then lists the new
    files too. A folder without a manifest only gets new names, and no manifest. On an exception nothing
    changes.
    """
    folder = Path(folder)
    check_adding(folder, names, option=option)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".closedchain-", dir=folder))
    except OSError as exc:
        raise OutputError(f"{option} {folder}: cannot write there ({exc.strerror or exc})") from None
    try:
        yield tmp
        check_adding(folder, names, option=option)
        manifest = read_manifest(folder)
        if manifest is not None:
            # the manifest first: should a move below fail, it lists a file that is missing, which is harmless
            manifest["entries"] = sorted(set(manifest.get("entries", [])) | set(names))
            (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
            (tmp / MANIFEST).replace(folder / MANIFEST)
        for name in names:
            (tmp / name).replace(folder / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("closedchain")
    except PackageNotFoundError:
        return "unknown"


def write_run(result: SimResult, system: System, out_dir: Path, *, figures: bool = True,
              extra: dict[str, Any] | None = None, controller: Any = None, overwrite: bool = False) -> dict[str, Any]:
    """Write a run folder; returns the metrics written.

    Everything goes into a temporary folder beside ``out_dir`` and is moved into place at the end. For a
    learning controller (one with ``save_learned``) what it learned is saved too: for the neural compensator
    ``nn_weights_initial.npz`` (what the run started from: reloading it with the same settings repeats the run
    exactly) and ``nn_weights.npz`` (what it ended with), for ILC ``ilc_feedforward_initial.npz`` and
    ``ilc_feedforward.npz``, for adaptive computed torque ``adaptive_estimates_initial.npz`` and
    ``adaptive_estimates.npz``; the run's scenario.toml names the initial file. An existing folder is replaced only
    if closedchain wrote it and ``overwrite`` is given (see :func:`staged_folder`).
    """
    from .figures import save_figures
    from .metrics import compute_metrics

    metrics = compute_metrics(result)
    if extra:
        metrics.update(extra)
    with staged_folder(out_dir, overwrite=overwrite, what=f"run of {system.scenario.name}") as tmp:
        scenario = system.scenario
        if controller is not None and hasattr(controller, "save_learned") and result.ctrl_state is not None:
            scenario = controller.save_learned(tmp, result.ctrl_state, scenario)  # the folder holds what it needs
        size = system.scenario.object.size
        fill_run_folder(tmp, *trajectory_columns(result), metrics, scenario,
                        (lambda folder: save_figures(result, folder, object_size=tuple(size) if size else None))
                        if figures else None)
    return metrics


def fill_run_folder(folder: Path, names: list[str], table: np.ndarray, metrics: dict[str, Any], scenario,
                    draw=None) -> None:
    """Write a run's ``trajectory.csv`` (columns ``names``), ``metrics.json``, ``scenario.toml`` and, with ``draw``
    (called with the folder), its figures. A figure that fails (e.g. a run that ended at its first step) leaves
    no PNG and its reason in metrics.json (``figures_error``); the other files are complete."""
    np.savetxt(folder / "trajectory.csv", table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    (folder / "scenario.toml").write_text(resolved_scenario_toml(scenario))
    if draw is None:
        return
    try:
        draw(folder)
    except Exception as exc:
        for png in folder.glob("*.png"):
            png.unlink()
        metrics["figures_error"] = f"{type(exc).__name__}: {exc}"
        (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")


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


def write_trials(trials, system: System, folder: Path, *, prefix: str = "trial-", figures: str = "none",
                 writer=None) -> None:
    """Write each trial of a :class:`closedchain.learning.TrialsResult` as a run folder ``<prefix><k>/`` in
    ``folder`` (with its start and end weights), and ``learning_curve.csv``.

    Args:
        figures: which trials get the run figures: "none", "last" or "all".
        writer: the run folder writer, ``writer(result, system, folder, figures=, controller=)`` (default
            :func:`write_run`; spatial trials: :func:`closedchain.spatial.output.write_spatial_run`).
    """
    writer = write_run if writer is None else writer
    n = len(trials.results)
    for k, (result, ctrl) in enumerate(zip(trials.results, trials.controllers, strict=True), start=1):
        draw = figures == "all" or (figures == "last" and k == n)
        writer(result, system, Path(folder) / f"{prefix}{k}", figures=draw, controller=ctrl)
    write_learning_curve(trials, Path(folder) / "learning_curve.csv")


def write_file(path: Path, text: str, *, overwrite: bool = False, marker: str, option: str = "--output") -> None:
    """Write one text file whole or not at all, never replacing a file that closedchain did not write.

    An existing file is replaced only with ``overwrite`` and only if its first kilobyte holds ``marker`` (the
    stamp closedchain writes into such files). A folder, a FIFO or any other non-regular file is refused.
    Raises :class:`OutputError` with what to do instead.
    """
    path = Path(path)
    for parent in path.parents:
        if parent.exists() and not parent.is_dir():
            raise OutputError(f"{option} {path}: {parent} is a file, so nothing can be written below it")
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder; give a file name, e.g. {path / 'model.xml'}")
    if path.exists() or path.is_symlink():
        if not path.is_file():
            raise OutputError(f"{option} {path}: is not a regular file (a FIFO, a device or a broken link); "
                              "give the name of a file to write")
        with open(path, "rb") as fh:
            ours = marker.encode() in fh.read(1024)
        if not ours:
            raise OutputError(f"{option} {path}: exists and closedchain did not write it; it is left alone, "
                              "choose another name")
        if not overwrite:
            raise OutputError(f"{option} {path}: exists (an earlier export); add --overwrite to replace it")
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
        tmp = Path(name)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        tmp.chmod(0o666 & ~_umask())
        tmp.replace(path)
        tmp = None
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot write there ({exc.strerror or exc}); nothing was written") from None
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
