"""Running a scenario: the public entry points around the one closed loop.

A compiled controller (:class:`closedchain.control.CompiledController`) on our rigid plant runs in the compiled
loop (:func:`closedchain.loop.closed_loop`), a chunk of control intervals per call so that progress can be shown.
Anything that cannot be compiled (a controller written in Python, the MuJoCo plant) runs in
:func:`python_loop`, the same sequence of stages written in Python, which hands each interval to the same
:func:`closedchain.monitor.observe_interval` and ends with the same :func:`closedchain.monitor.end_run`. Either
way the result holds the same records, summary, events and metrics.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .control.base import CompiledController, Controller, Measurement
from .control.registry import build_controller
from .control.torque_replay import TorqueReplay
from .loop import (Problem, RunSettings, RunState, Sensing, actuate, interval_mean, kept_rows, new_run, run_intervals,
                   sense)
from .metrics import summary_metrics
from .model import Model, task_names
from .monitor import Event, Records, Summary, completed, end_run, events_of, observe_interval
from .plants import Plant, RigidPlant, make_plant
from .scenario import ScenarioError
from .scenario.compile import System
from .trajectory import TaskTrajectory

RECORD_ALL = 1
"""Recording stride that keeps every plant step."""
RECORD_NONE = 0
"""Recording stride that keeps running metrics only."""

_CHUNK_S = 0.25
"""Wall time between progress reports of a compiled run [s] (the chunk of intervals adapts to it)."""


@dataclass
class SimResult:
    """A finished run: its kept records, its summary, and what the loop saw.

    Attributes:
        model: the plant model; settings: run settings; f_d: (n_int,) desired internal forces [N].
        stride: recording stride (row r of the records is plant step r * stride).
        t: (rows,) time of each kept state row [s]; rec: kept records (:class:`closedchain.monitor.Records`).
        p, p_d, e: (rows, n_task) task coordinates, desired, and error p_d - p [m, rad].
        summary: running metrics and first events over every plant step (whatever the stride).
        events: first occurrence of each (kind, arm); completed: the run covered its whole duration.
        wall_time_s: wall-clock time of the loop [s].
        ctrl_state: the controller's state at the end (e.g. the trained weights of a neural compensator).
        plant: the name of the plant that ran (``simulation.plant``: rigid, mujoco).
    """

    model: Model
    settings: RunSettings
    f_d: np.ndarray
    stride: int
    t: np.ndarray
    rec: Records
    p: np.ndarray
    p_d: np.ndarray
    e: np.ndarray
    summary: Summary
    events: list[Event] = field(default_factory=list)
    completed: bool = True
    wall_time_s: float = 0.0
    ctrl_state: Any = None
    plant: str = "rigid"

    @property
    def task_names(self) -> list[str]:
        return task_names(self.model)

    @property
    def t_end(self) -> float:
        """Time the run reached [s]."""
        return self.summary.end * self.settings.h

    @property
    def tau_history(self) -> np.ndarray:
        """(K, nq) torque of each control interval [N m] (see :func:`interval_torques`)."""
        return interval_torques(self.rec.tau, self.stride, self.settings.steps_per_ctrl)

    def metrics(self) -> dict[str, Any]:
        """The run's metrics (see :func:`closedchain.metrics.summary_metrics`)."""
        return summary_metrics(self.model, self.settings, self.f_d, self.summary, wall_time_s=self.wall_time_s)


def interval_torques(tau_rows: np.ndarray, stride: int, steps_per_ctrl: int) -> np.ndarray:
    """(K, nq) torque of each control interval [N m], from the torque rows a run kept.

    The torque is held over each interval, so the row of its first plant step holds it: the rows must be
    kept every ``stride`` plant steps with ``stride`` dividing ``steps_per_ctrl``.

    Raises:
        ValueError: for a run that kept metrics only (stride 0) or rows that miss some interval's start.
    """
    if stride <= 0 or steps_per_ctrl % stride:
        divisors = ", ".join(str(d) for d in range(1, steps_per_ctrl + 1) if steps_per_ctrl % d == 0)
        kept = "no rows" if stride <= 0 else f"one row per {stride} plant steps (record_every = {stride})"
        raise ValueError(f"the run kept {kept}, which misses the start of some control intervals of "
                         f"{steps_per_ctrl} plant steps; a torque history needs record_every to divide them "
                         f"({divisors})")
    return tau_rows[:: steps_per_ctrl // stride]


def _result(problem: Problem, run: RunState, wall: float, ctrl_state: Any, plant: str) -> SimResult:
    end = run.summary.end
    stride = problem.stride
    rec = run.records
    if stride > 0:
        F, S = kept_rows(end, stride)
        rec = rec.truncated(F, S)
        t = np.arange(S) * stride * problem.settings.h
    else:
        t = np.zeros(0)
    p = rec.z @ problem.model.task_P.T
    p_d = problem.traj.evaluate(t)[0] if t.size else np.zeros((0, problem.model.n_task))
    return SimResult(
        model=problem.model, settings=problem.settings, f_d=problem.f_d, stride=stride, t=t, rec=rec, p=p, p_d=p_d,
        e=p_d - p, summary=run.summary, events=events_of(run.summary, problem.settings.h),
        completed=completed(run.summary, problem.settings.n_steps), wall_time_s=wall, ctrl_state=ctrl_state,
        plant=plant,
    )


def make_problem(model: Model, settings: RunSettings, trajectory: TaskTrajectory, f_d: np.ndarray | None,
                 stride: int, sensing: Sensing | None = None) -> Problem:
    """The loop's problem; f_d as a C-contiguous float64 array (zeros if None), like the model's arrays, so that
    every run shares one compiled loop; ``sensing`` default exact measurement and actuation."""
    if stride < 0:
        raise ValueError(f"the recording stride must be >= 0 (got {stride})")
    f = np.zeros(model.n_int) if f_d is None else np.ascontiguousarray(f_d, dtype=float)
    return Problem(model, settings, trajectory, f, int(stride), Sensing.off(model) if sensing is None else sensing)


def simulate(
    model: Model,
    controller: Controller,
    z0: np.ndarray,
    zd0: np.ndarray,
    settings: RunSettings,
    trajectory: TaskTrajectory,
    *,
    f_d: np.ndarray | None = None,
    plant: Plant | None = None,
    stride: int = RECORD_ALL,
    sensing: Sensing | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Run the closed loop from (z0, zd0) for settings.duration.

    Args:
        model: the plant model (the controller carries its own).
        controller: a compiled controller, or any object with ``init`` and ``step`` (see
            :mod:`closedchain.control.base`).
        z0, zd0: (nz,) initial state.
        settings: steps, tolerances and what an event does.
        trajectory: desired task motion (for the task errors).
        f_d: (n_int,) desired internal forces, for the force errors [N].
        plant: the plant to drive; default our rigid plant of ``model``.
        stride: what to keep: every ``stride``-th plant step (1: all, 0: running metrics only).
        sensing: what the controller measures and how its torque is applied (default: exactly).
        progress: called with the fraction done, a few times a second.
    """
    problem = make_problem(model, settings, trajectory, f_d, stride, sensing)
    check_record_size(model, settings, stride)
    run = new_run(problem, z0, zd0)
    state = controller.init()
    start = time.perf_counter()
    if isinstance(controller, CompiledController) and (plant is None or isinstance(plant, RigidPlant)):
        _compiled_loop(problem, controller, state, run, progress)
    else:
        python_loop(problem, controller, state, run, plant if plant is not None else RigidPlant(model), progress)
    wall = time.perf_counter() - start
    if progress is not None:
        progress(1.0)
    return _result(problem, run, wall, state, plant.name if plant is not None else RigidPlant.name)


def memory_limit() -> int:
    """Bytes a run's records may take: half of this machine's physical memory (4 GiB where it is unknown)."""
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (AttributeError, ValueError, OSError):
        return 4 * 2**30


def check_record_size(model: Model, settings: RunSettings, stride: int) -> None:
    """Refuse, before anything is allocated, a run whose kept records would not fit in memory."""
    if stride <= 0:
        return
    need = Records.nbytes_of(model, *kept_rows(settings.n_steps, stride))
    limit = memory_limit()
    if need <= limit:
        return
    coarser = stride * -(-need // limit)
    raise ScenarioError(
        f"simulation.record_every = {stride}: the run would keep {kept_rows(settings.n_steps, stride)[1]:,} rows of "
        f"records, {need / 2**30:.1f} GiB, more than half of this machine's memory ({2 * limit / 2**30:.1f} GiB); "
        f"keep fewer rows with simulation.record_every = {coarser} or more, or shorten simulation.duration"
    )


def _compiled_loop(problem: Problem, controller: CompiledController, state: Any, run: RunState,
                   progress: Callable[[float], None] | None) -> None:
    K = problem.settings.n_ctrl
    if progress is None:
        run_intervals(problem, controller.settings, state, run, 0, K)
        return
    k = 0
    chunk = 1
    while k < K and run.summary.end < 0:
        t0 = time.perf_counter()
        stop = min(K, k + chunk)
        run_intervals(problem, controller.settings, state, run, k, stop)
        k = stop
        progress(k / K)
        elapsed = time.perf_counter() - t0
        chunk = max(1, min(K, int(chunk * min(4.0, _CHUNK_S / max(elapsed, 1e-6)))))


def python_loop(problem: Problem, controller: Controller, state: Any, run: RunState, plant: Plant,
                 progress: Callable[[float], None] | None, *, stages: dict | None = None) -> None:
    """The stages of :func:`closedchain.loop.closed_loop` in Python, for what cannot run compiled.

    ``stages`` holds another plant family's measurement and monitor stages (``sense``, ``observe_interval`` and
    ``end_run``, as in :data:`closedchain.loop.PLANT_STAGES`; the spatial chain's are
    :data:`closedchain.spatial.run.STAGES`); the default is the planar ones. The plant's own stages are the methods of ``plant``.
    """
    measure = (stages or {}).get("sense", sense)
    observe = (stages or {}).get("observe_interval", observe_interval)
    finish = (stages or {}).get("end_run", end_run)
    model = problem.model
    st = problem.settings
    n_sub = st.steps_per_ctrl
    sc = run.interval
    z, zd = run.z, run.zd
    w = run.work
    K = st.n_ctrl
    for k in range(K + 1 if getattr(controller, "learns_last_interval", False) else K):
        if controller.uses_force_sensor and k > 0:
            lam_sensor = plant.contact_forces(z, zd, run.tau)
            if problem.sensing.force_mean:
                interval_mean(sc.lam, lam_sensor)
        else:
            lam_sensor = np.zeros(model.nc)
        measure(problem.sensing, k, z, zd, lam_sensor, w.z_meas, w.zd_meas, w.lam_meas)
        cmd, state, _info = controller.step(state, Measurement(k, (k * n_sub) * st.h, w.z_meas.copy(),
                                                               w.zd_meas.copy(), w.lam_meas.copy()))
        if k == K:
            break  # the sample after the last interval (see closedchain.loop.register_step): no torque is held
        w.tau_cmd[:] = np.asarray(cmd, dtype=float)
        tau = np.empty(model.nq)
        actuate(problem.sensing, k, w.tau_cmd, w.tau_prev, tau)
        done = plant.advance(z, zd, tau, st.h, n_sub, sc)
        if st.project and done == n_sub:
            plant.project(z, zd)
        run.tau[:] = tau
        if observe(problem, run.summary, run.records, k, done, tau, sc, z, zd, run.work.desired) >= 0:
            return
        if progress is not None:
            progress((k + 1) / st.n_ctrl)
    finish(problem, run.summary, run.records, st.n_steps, z, zd)


def run_system(system: System, *, controller: Controller | None = None, plant: Plant | None = None,
               stride: int | None = None, sensing: Sensing | None = None,
               progress: Callable[[float], None] | None = None) -> SimResult:
    """Run a compiled scenario with its own controller and plant (or the ones given).

    ``stride`` (what the records keep) defaults to the scenario's ``simulation.record_every``, ``sensing`` to
    the scenario's ``[sensing]``.
    """
    return simulate(
        system.model,
        controller or build_controller(system),
        system.z0,
        system.zd0,
        system.settings,
        system.trajectory,
        f_d=system.f_d,
        plant=plant if plant is not None else make_plant(system),
        stride=system.scenario.simulation.record_every if stride is None else stride,
        sensing=system.sensing if sensing is None else sensing,
        progress=progress,
    )


def replay(system: System, tau_history: np.ndarray, **kwargs) -> SimResult:
    """Open-loop run of the scenario's plant from its initial state under a torque history (K, nq) [N m].

    The history is applied as it is: a recorded run's torques already went through its delay and limits, so
    the scenario's sensing and actuation are left out."""
    tau_history = np.asarray(tau_history, dtype=float)
    expected = (system.settings.n_ctrl, system.model.nq)
    if tau_history.shape != expected:
        raise ValueError(f"torque history has shape {tau_history.shape}, the scenario needs {expected} (K, nq)")
    return run_system(system, controller=TorqueReplay.of(tau_history), sensing=Sensing.off(system.model), **kwargs)
