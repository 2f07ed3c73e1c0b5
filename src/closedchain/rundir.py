"""Reading a run folder back: the one checked reader of ``trajectory.csv``, and the run as the figures take it.

A run folder (written by :func:`closedchain.output.write_run`) holds ``trajectory.csv``, ``metrics.json``,
``scenario.toml`` and, for a neural compensator, ``nn_weights_initial.npz`` and ``nn_weights.npz``.
:func:`load_run` reads them all, checks that they belong together, and returns the compiled
:class:`closedchain.scenario.System` with a :class:`closedchain.sim.SimResult` rebuilt from the files, which
:mod:`closedchain.figures` and :mod:`closedchain.report_figures` draw as they draw a fresh run.

The checks, each failing with a :class:`RunFolderError` (a ScenarioError: the command line exits with code 2)
that names the file, the line or column where it helps, and what was expected:

* every file is there and readable; ``trajectory.csv`` has a header, complete lines (a torn last line has
  no line break), the same number of values on every line, and numbers only;
* its columns are those of the scenario's model (``closedchain.output.trajectory_columns`` writes them);
* row r is plant step r s (s = ``simulation.record_every``) at t = r s h, and the rows cover the span the run
  covered: t = 0 ... t_end, where ``metrics.json`` says where the run ended (t_end = ``simulation.duration``
  for a completed run);
* torques are finite on every row where one is applied (all but the last; a run that ended in NaN is
  checked up to the row where the NaN appeared).

Numbers are written with 17 significant digits, so the rebuilt records equal the run's own bit for bit.
"""

from __future__ import annotations

import io
import json
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .control.neural import WEIGHTS_FINAL, WEIGHTS_INITIAL
from .control.registry import NETS
from .model import INT_F12, ROLLING, Model, task_names
from .monitor import (
    END,
    ENDED_BY_NAN,
    EVENT_KINDS,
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
    Event,
    Records,
    Summary,
)
from .nn import Weights
from .scenario import Scenario, ScenarioError, System, compile_scenario, load_scenario
from .sim import SimResult, interval_torques

TRAJECTORY = "trajectory.csv"
METRICS = "metrics.json"
SCENARIO = "scenario.toml"

_T_TOL = 1e-9
"""Relative tolerance on the t column against r s h [-]: the writer computes the same product, so only a file
edited by hand (or one that belongs to another time step) differs."""


class RunFolderError(ScenarioError):
    """A run folder, or a file in it, that cannot be read back as the run it claims to be."""


def _what(path: Path) -> str:
    return f"{path.name} in {path.parent}" if path.parent != Path() else path.name


def _expected_run() -> str:
    return "a run folder written by `closedchain run` (trajectory.csv, metrics.json, scenario.toml)"


def _need_file(path: Path) -> None:
    if not path.is_file():
        raise RunFolderError(f"{_what(path)}: missing; expected {_expected_run()}")


def read_trajectory(path: Path) -> tuple[list[str], np.ndarray]:
    """Read ``trajectory.csv``: the column names and the (rows, n_cols) float64 table.

    Checks the file on its own (not against a scenario): a header of distinct names starting with ``t``, at
    least one row, every line complete (ending in a line break) with one value per column, every value a
    number (``nan`` and ``inf`` included).

    Raises:
        RunFolderError: naming the file, and the line (counted from 1, the header is line 1) and column.
    """
    path = Path(path)
    _need_file(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise RunFolderError(f"{_what(path)}: cannot be read as text ({exc})") from None
    expected = "a header line (t, q_1_1, ...) and one line of numbers per recorded plant step"
    if not text.strip():
        raise RunFolderError(f"{_what(path)}: the file is empty; expected {expected}")
    lines = text.split("\n")
    torn = lines[-1] != ""
    if not torn:
        lines.pop()
    names = lines[0].strip().split(",")
    if names[0] != "t" or len(set(names)) != len(names) or "" in names:
        raise RunFolderError(f"{_what(path)}: line 1 is not a trajectory header ({lines[0][:60]!r}); expected "
                             "distinct column names, the first one t")
    body = lines[1:]
    if not body:
        raise RunFolderError(f"{_what(path)}: holds the header but no rows; expected one row per recorded plant step "
                             "(the file was cut short, or the run wrote nothing)")
    n = len(names)
    if torn:
        raise RunFolderError(f"{_what(path)}: line {len(lines)} (the last) ends without a line break: the file was "
                             "cut short while it was written (a torn last line); expected complete lines of "
                             f"{n} values")
    for i, line in enumerate(body):
        count = line.count(",") + 1
        if count != n:
            what = "is empty" if not line.strip() else f"has {count} values"
            raise RunFolderError(f"{_what(path)}: line {i + 2} {what}, the header names {n} columns")
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2, dtype=float)
    except ValueError as exc:
        raise _not_a_number(path, names, body) or RunFolderError(f"{_what(path)}: not a table of numbers ({exc})") \
            from None
    return names, data


def _not_a_number(path: Path, names: list[str], body: list[str]) -> RunFolderError | None:
    """The first value that is not a number, as an error naming its line and column (None if none is found)."""
    for i, line in enumerate(body):
        for name, cell in zip(names, line.split(","), strict=True):
            try:
                float(cell)
            except ValueError:
                return RunFolderError(f"{_what(path)}: line {i + 2}, column {name}: {cell.strip()[:40]!r} is not a "
                                      "number; expected a number (nan and inf are allowed)")
    return None


def load_run_scenario(folder: Path) -> Scenario:
    """The resolved scenario saved in a run folder (file paths in it relative to the folder)."""
    path = Path(folder) / SCENARIO
    _need_file(path)
    try:
        return load_scenario(str(path))
    except ScenarioError as exc:
        message = str(exc)
        raise RunFolderError(message if str(path) in message else f"{_what(path)}: {message}") from None


def read_metrics(folder: Path) -> dict[str, Any]:
    """``metrics.json`` of a run folder, with the keys a reader needs (``completed``, ``t_end``, ``events``)."""
    path = Path(folder) / METRICS
    _need_file(path)
    try:
        metrics = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RunFolderError(f"{_what(path)}: not valid JSON ({exc}); expected the metrics `closedchain run` "
                             "wrote") from None
    if not isinstance(metrics, dict):
        raise RunFolderError(f"{_what(path)}: expected a JSON object of metrics")
    missing = [k for k in ("completed", "t_end", "events", "max_abs_error", "rms_error") if k not in metrics]
    if missing:
        raise RunFolderError(f"{_what(path)}: lacks {', '.join(missing)}; expected the metrics `closedchain run` "
                             "wrote")
    t_end = metrics["t_end"]
    if not isinstance(t_end, int | float) or isinstance(t_end, bool) or not math.isfinite(t_end) or t_end < 0:
        raise RunFolderError(f"{_what(path)}: t_end = {t_end!r}; expected the time the run reached [s], >= 0")
    return metrics


# ------------------------------------------------------------------------------------------------------------
# the columns of trajectory.csv, and where each goes in the records


def _record_columns(model: Model) -> list[tuple[str, str | None, Any]]:
    """(column, Records field, index) of every recorded column (field None: derived, not read back); the
    reader's side of :func:`closedchain.output.trajectory_columns` (tests check that the two agree for every
    built-in scenario)."""
    cols: list[tuple[str, str | None, Any]] = []
    joints = [(a, j) for a in range(model.n_arms) for j in range(int(model.arm_nl[a]))]
    for prefix, field in (("q", "z"), ("qd", "zd"), ("tau", "tau")):
        cols += [(f"{prefix}_{a + 1}_{j + 1}", field, int(model.arm_q0[a]) + j) for a, j in joints]
    nq = model.nq
    cols += [(label, "z", nq + k) for k, label in enumerate(("x", "y", "psi"))]
    cols += [(label, "zd", nq + k) for k, label in enumerate(("xd", "yd", "psid"))]
    if model.int_mode == INT_F12:
        cols.append(("F12", "f_int", 0))
    else:
        cols += [(f"F_int_{k + 1}", "f_int", k) for k in range(model.n_int)]
    for a in range(model.n_arms):
        parts = ("x", "y") if model.grasp_type[a] == ROLLING else ("x", "y", "m")
        cols += [(f"lam_{a + 1}_{label}", "lam", int(model.grasp_row0[a]) + c) for c, label in enumerate(parts)]
    for a in range(model.n_arms):
        if model.grasp_type[a] == ROLLING:
            cols += [(f"N_{a + 1}", "contact", (a, 0)), (f"T_{a + 1}", "contact", (a, 1)),
                     (f"margin_{a + 1}", None, None), (f"d_{a + 1}", "contact", (a, 2)), (f"slip_{a + 1}", "slip", a)]
    cols += [("res_pos", "res", 0), ("res_vel", "res", 1)]
    return cols


def trajectory_names(model: Model) -> set[str]:
    """Every column a trajectory.csv of this model holds."""
    tasks = task_names(model)
    return ({"t"} | {c for c, _, _ in _record_columns(model)} | {f"{n}_d" for n in tasks}
            | {f"e_{n}" for n in tasks})


def _listing(names: list[str], limit: int = 5) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def _stride(system: System) -> int:
    """Plant steps between recorded rows (``simulation.record_every``)."""
    return int(system.scenario.simulation.record_every)


def _end_step(system: System, metrics: dict[str, Any], folder: Path) -> int:
    """Plant steps the run covered, from metrics.json, checked against the scenario's duration and time step."""
    st = system.settings
    t_end = float(metrics["t_end"])
    end = int(round(t_end / st.h))
    scen, met = _what(folder / SCENARIO), _what(folder / METRICS)
    if abs(end * st.h - t_end) > _T_TOL * max(t_end, st.h) or end > st.n_steps:
        raise RunFolderError(f"{scen} does not match {met}: the run reached t_end = {t_end:g} s, which is not a "
                             f"plant step of simulation.h = {st.h:g} s within simulation.duration = {st.duration:g} s")
    if metrics["completed"] and end != st.n_steps:
        raise RunFolderError(f"{scen} does not match {met}: the run completed at t_end = {t_end:g} s, but "
                             f"simulation.duration = {st.duration:g} s")
    return end


def _nan_step(metrics: dict[str, Any]) -> int | None:
    steps = [ev.get("step") for ev in metrics["events"] if isinstance(ev, dict) and ev.get("kind") == "nan"]
    return int(steps[0]) if steps and isinstance(steps[0], int) else None


def check_trajectory(system: System, names: list[str], data: np.ndarray, metrics: dict[str, Any],
                     folder: Path, *, expected: set[str] | None = None) -> int:
    """Check a trajectory table against its scenario and metrics; returns the plant steps the run covered.

    ``expected`` is the set of columns; default those of the planar model (:func:`trajectory_names`); a spatial
    run's reader (:func:`closedchain.spatial.output.load_spatial_run`) gives its chain's.

    Raises:
        RunFolderError: columns that are not the model's, a time column that is not r s h, rows that do not
            cover the run's span, or a non-finite torque where one is applied.
    """
    folder = Path(folder)
    traj, scen = _what(folder / TRAJECTORY), _what(folder / SCENARIO)
    sizes = getattr(system, "model", None) or system.chain  # a planar Model, or a spatial chain
    expected = trajectory_names(system.model) if expected is None else expected
    missing = [c for c in sorted(expected) if c not in names]
    extra = [c for c in names if c not in expected]
    if missing or extra:
        parts = [f"lacks the columns {_listing(missing)}"] if missing else []
        parts += [f"has columns {_listing(extra)} that the model does not"] if extra else []
        raise RunFolderError(f"{traj}: {' and '.join(parts)}; expected the columns of the model in {scen} "
                             f"({sizes.n_arms} arms, {sizes.nq} joints): does {SCENARIO} belong to "
                             f"this {TRAJECTORY}?")
    st = system.settings
    stride = _stride(system)
    step = stride * st.h
    t = data[:, 0]
    if t.size > 1 and abs((t[1] - t[0]) - step) > _T_TOL * step:
        every = f" (recording every {stride} plant steps)" if stride > 1 else ""
        raise RunFolderError(f"{traj}: column t steps by {t[1] - t[0]:.6g} s, but {scen} says simulation.h = "
                             f"{st.h:g} s{every}, a row every {step:g} s; does {SCENARIO} belong to this {TRAJECTORY}?")
    end = _end_step(system, metrics, folder)
    rows = end // stride + 1
    span = f"t = 0 ... {end * st.h:g} s"
    if data.shape[0] != rows:
        have = f"{data.shape[0]} rows (t = {t[0]:g} ... {t[-1]:g} s)"
        why = "the file is cut short" if data.shape[0] < rows else "it holds more than the run"
        raise RunFolderError(f"{traj}: has {have}, but the run covered {span} ({_what(folder / METRICS)}; "
                             f"{scen}: simulation.duration = {st.duration:g} s at h = {st.h:g} s), which takes "
                             f"{rows} rows: {why}")
    want = np.arange(rows) * step
    bad = np.flatnonzero(~(np.abs(t - want) <= _T_TOL * np.maximum(want, step)))
    if bad.size:
        r = int(bad[0])
        raise RunFolderError(f"{traj}: line {r + 2}, column t: {float(t[r])!r} s; expected {want[r]:.17g} s "
                             f"(row {r} at {step:g} s per row, from {scen})")
    applied = -(-end // stride)  # force rows: the plant steps where a torque was applied
    nan_step = _nan_step(metrics)
    if nan_step is not None:
        applied = min(applied, -(-nan_step // stride))
    tau_cols = [i for i, n in enumerate(names) if n.startswith("tau_")]
    block = data[:applied][:, tau_cols]
    bad_rows, bad_cols = np.nonzero(~np.isfinite(block))
    if bad_rows.size:
        r, c = int(bad_rows[0]), int(bad_cols[0])
        raise RunFolderError(f"{traj}: line {r + 2}, column {names[tau_cols[c]]}: the torque is "
                             f"{float(block[r, c])!r}; expected a finite torque [N m] on every row where one is "
                             f"applied (t = 0 ... {(applied - 1) * step:g} s; only the last row holds nan)")
    return end


# ------------------------------------------------------------------------------------------------------------
# the run rebuilt from its files


def _records(model: Model, names: list[str], data: np.ndarray, force_rows: int) -> Records:
    col = {n: i for i, n in enumerate(names)}
    rec = Records.allocate(model, force_rows, data.shape[0])
    for name, field, idx in _record_columns(model):
        if field is None:
            continue  # the friction margin: the records hold N and T, which it is derived from
        target = getattr(rec, field)
        values = data[: target.shape[0], col[name]]
        if isinstance(idx, tuple):
            target[:, idx[0], idx[1]] = values
        else:
            target[:, idx] = values
    return rec


def _summary(system: System, metrics: dict[str, Any], end: int) -> Summary:
    """The run's summary as metrics.json states it (:func:`closedchain.metrics.summary_metrics` read backwards),
    so that the rebuilt result's ``metrics()`` is the file's."""
    model = system.model
    h = system.settings.h
    summary = Summary.allocate(model)
    n_rows = end + 1
    names = task_names(model)
    summary.max_e[:] = [metrics["max_abs_error"][n] for n in names]
    summary.sq_e[:] = [metrics["rms_error"][n] ** 2 * n_rows for n in names]
    sc = summary.scalars
    for index, key in ((MAX_FORCE_ERROR, "max_abs_internal_force_error"),
                       (MAX_FORCE_ERROR_INTERVAL, "max_abs_internal_force_error_interval"), (MIN_NORMAL, "min_normal_force"),
                       (MIN_MARGIN, "min_friction_margin"), (MAX_RATIO, "max_tangential_ratio"),
                       (MAX_RES_POS, "max_constraint_residual"), (MAX_RES_VEL, "max_velocity_residual")):
        if metrics.get(key) is not None:
            sc[index] = metrics[key]
    squeeze = metrics.get("max_abs_squeeze_error") or {}
    for index, key in ((MAX_SQUEEZE_1, "1"), (MAX_SQUEEZE_2, "2")):
        if key in squeeze:
            sc[index] = squeeze[key]
    for key, (lo, hi) in (metrics.get("contact_range") or {}).items():
        summary.d_min[int(key) - 1], summary.d_max[int(key) - 1] = lo, hi
    for key, value in (metrics.get("slip_distance") or {}).items():
        summary.slip_sum[int(key) - 1] = value / h
    for key, value in (metrics.get("longest_contact_loss") or {}).items():
        summary.loss_best[int(key) - 1] = int(round(value / h))
    for ev in _events(metrics):
        summary.ev_step[EVENT_KINDS.index(ev.kind), ev.arm] = ev.step
        summary.ev_value[EVENT_KINDS.index(ev.kind), ev.arm] = ev.value
    summary.counts[N_STATE_ROWS] = n_rows
    summary.counts[END] = end
    summary.counts[ENDED_BY_NAN] = int(any(ev.kind == "nan" for ev in _events(metrics)))
    return summary


def _events(metrics: dict[str, Any]) -> list[Event]:
    try:
        return [Event(str(ev["kind"]), int(ev["arm"]), int(ev["step"]), float(ev["t"]), float(ev["value"]))
                for ev in metrics["events"] if ev["kind"] in EVENT_KINDS]
    except (KeyError, TypeError, ValueError) as exc:
        raise RunFolderError(f"{METRICS}: an event lacks kind, arm, step, t or value ({exc})") from None


def _read_weights(path: Path) -> Weights:
    """The weights in a run folder's .npz, as they are: unlike :func:`closedchain.nn.load_weights`, which starts a
    net and so refuses non-finite weights, a reader keeps those a diverged run ended with."""
    _need_file(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return Weights(np.array(data["W1"], dtype=float), np.array(data["W2"], dtype=float))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise RunFolderError(f"{_what(path)}: not a closedchain weights file ({exc}); expected the net's W1 and W2 "
                             "as `closedchain run` saved them") from None


def _weights(folder: Path, scenario: Scenario) -> tuple[Weights | None, Weights | None]:
    """The net's start and end weights, for a neural compensator (None, None otherwise)."""
    if scenario.controller.type not in NETS:
        return None, None
    start = Path(scenario.controller.nn.weights) if scenario.controller.nn.weights else folder / WEIGHTS_INITIAL
    return _read_weights(start), _read_weights(folder / WEIGHTS_FINAL)


@dataclass(frozen=True)
class RunFolder:
    """A run read back from its folder.

    Attributes:
        folder: the run folder.
        system: the compiled scenario of ``scenario.toml``.
        result: the run rebuilt from ``trajectory.csv`` (records, desired task coordinates and errors as
            written; arm conditioning, which the file does not hold, is NaN) with its summary, events and
            completion from ``metrics.json``.
        metrics: ``metrics.json`` as written.
        weights_initial, weights_final: a neural compensator's start and end weights (None for other
            controllers).
    """

    folder: Path
    system: System
    result: SimResult
    metrics: dict[str, Any]
    weights_initial: Weights | None = None
    weights_final: Weights | None = None

    @property
    def object_size(self) -> tuple[float, float] | None:
        """(width, height) of a box object as the scenario gives it [m], or None (a disc, or the default box)."""
        size = self.system.scenario.object.size
        return tuple(size) if size else None

    @property
    def name(self) -> str:
        return self.system.scenario.name

    def torque_history(self) -> np.ndarray:
        """(K, nq) torque of each control interval the run started [N m] (see :func:`torque_history`)."""
        return _interval_torques(self.system, self.result.rec.tau, self.folder)


def _need_folder(folder: Path) -> None:
    if not folder.is_dir():
        raise RunFolderError(f"{folder}: {'not a folder' if folder.exists() else 'no such folder'}; expected "
                             f"{_expected_run()}")


def run_folder_system(folder: str | Path):
    """The compiled scenario of a run folder's scenario.toml: a planar :class:`System` or a spatial
    :class:`closedchain.spatial.scenario.SpatialSystem`.

    Raises:
        RunFolderError: the folder does not exist or is not a folder, or its scenario.toml is missing or refused.
    """
    folder = Path(folder)
    _need_folder(folder)
    try:
        return compile_scenario(load_run_scenario(folder))
    except RunFolderError:
        raise
    except ScenarioError as exc:
        raise RunFolderError(f"{_what(folder / SCENARIO)}: {exc}") from None


def _read(folder: Path, system: System | None = None) -> tuple[System, dict[str, Any], list[str], np.ndarray, int]:
    """The folder's files, checked: (system, metrics, column names, table, plant steps covered); ``system``, if
    given, stands in for the one compiled from its scenario.toml."""
    folder = Path(folder)
    _need_folder(folder)
    if system is None:
        system = run_folder_system(folder)
        if getattr(system.scenario, "kind", "planar") == "spatial":
            raise RunFolderError(f"{folder}: a spatial run (kind = \"spatial\" in {SCENARIO}); read it with "
                                 "closedchain.spatial.output.load_spatial_run (`closedchain animate` takes it)")
    metrics = read_metrics(folder)
    names, data = read_trajectory(folder / TRAJECTORY)
    end = check_trajectory(system, names, data, metrics, folder)
    return system, metrics, names, data, end


def load_run(folder: str | Path) -> RunFolder:
    """Read a run folder back: the scenario compiled, the run rebuilt from its files, its metrics and weights.

    Example::

        run = load_run("results/half")
        plot_task_errors(run.result, title=run.name)    # the figures take it as they take a fresh run

    Raises:
        RunFolderError: a missing or broken file, or files that do not belong together (see the module
            docstring for what is checked); the message names the file and what was expected.
    """
    folder = Path(folder)
    system, metrics, names, data, end = _read(folder)
    stride = _stride(system)
    force_rows = -(-end // stride)
    rec = _records(system.model, names, data, force_rows)
    tasks = system.task_names
    col = {n: i for i, n in enumerate(names)}
    p_d = data[:, [col[f"{n}_d"] for n in tasks]]
    e = data[:, [col[f"e_{n}"] for n in tasks]]
    try:
        summary = _summary(system, metrics, end)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise RunFolderError(f"{_what(folder / METRICS)}: does not fit the model of {SCENARIO} (at {exc}); "
                             "expected the metrics `closedchain run` wrote for it") from None
    result = SimResult(
        model=system.model, settings=system.settings, f_d=system.f_d, stride=stride, t=data[:, 0].copy(), rec=rec,
        p=rec.z @ system.model.task_P.T, p_d=p_d, e=e, summary=summary, events=_events(metrics),
        completed=bool(metrics["completed"]), wall_time_s=float(metrics.get("wall_time_s", 0.0)),
        plant=system.scenario.simulation.plant,
    )
    start, final = _weights(folder, system.scenario)
    return RunFolder(folder, system, result, metrics, start, final)


def _interval_torques(system: System, tau_rows: np.ndarray, folder: Path) -> np.ndarray:
    """(K, nq) torque of each control interval started, from the recorded torque rows [N m]."""
    try:
        return interval_torques(tau_rows, _stride(system), system.settings.steps_per_ctrl)
    except ValueError as exc:
        raise RunFolderError(f"{_what(folder / TRAJECTORY)}: {exc}: run the scenario again with one of "
                             "those") from None


def torque_history(folder: Path, system: System | None = None) -> np.ndarray:
    """The torque of each control interval the run started, read from its folder, (K, nq) [N m].

    The folder is checked as :func:`load_run` checks it (``system``, if given, is used in place of the one
    compiled from its scenario.toml). Needs the rows of every control interval's first plant step, i.e.
    ``simulation.record_every`` dividing the plant steps per control interval.
    """
    folder = Path(folder)
    system, _, names, data, end = _read(folder, system)
    m = system.model
    cols = [names.index(f"tau_{a + 1}_{j + 1}") for a in range(m.n_arms) for j in range(int(m.arm_nl[a]))]
    return _interval_torques(system, data[: -(-end // _stride(system))][:, cols], folder)
