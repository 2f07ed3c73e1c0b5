"""Batched runs: many scenarios through the one compiled closed loop, in parallel over the cores.

A batch is the single-run kernel (the controller's compiled loop, :func:`closedchain.loop.run_intervals`) called
once per run from a pool of threads: the kernel releases the GIL, so the runs go in parallel on every core. It
keeps running metrics only (recording stride 0), so memory stays flat in the number of runs. Runs are
independent, so each is bit for bit the same as the run alone, on any number of threads. (A ``prange`` kernel
around the same loop measured the same speed but took 16 s more to compile on its first use; see
docs/performance.md.) Runs of one batch share our rigid plant; their controllers, sizes, parameters and run
settings may all differ. Spatial scenarios (:class:`closedchain.spatial.scenario.SpatialSystem`) go through the
same loop (its compiled copy for the spatial computed torque, :mod:`closedchain.spatial.run`), set up as
:func:`closedchain.spatial.run.simulate_spatial` sets up a run; planar and spatial runs may share a batch.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, NamedTuple

import numba
import numpy as np

from ._jit import planned_steps
from .control.base import CompiledController
from .control.registry import CONTROLLERS, build_controller
from .loop import Problem, RunState, new_run, run_intervals
from .metrics import summary_metrics
from .monitor import Summary
from .scenario.compile import System
from .sim import RECORD_NONE, make_problem

if TYPE_CHECKING:
    from .spatial.scenario import SpatialSystem


class BatchRun(NamedTuple):
    """One run of a batch: its metrics, final state (z, zd (nz,); a spatial run's x (nx,), nu (nv,)) and the
    controller's final state."""

    metrics: dict[str, Any]
    z: np.ndarray
    zd: np.ndarray
    ctrl_state: Any


def _is_spatial(system) -> bool:
    return getattr(system.scenario, "kind", "planar") == "spatial"


def batchable(system: System | SpatialSystem) -> bool:
    """Whether the batch can run this scenario: our rigid plant (every registered controller is compiled), or a
    spatial scenario (its plant and controller are compiled)."""
    if _is_spatial(system):
        return True
    return system.scenario.simulation.plant == "rigid" and system.scenario.controller.type in CONTROLLERS


def batch_key(system: System | SpatialSystem) -> tuple:
    """Scenarios with equal keys can share one batch (today: all on our rigid plant, and all spatial ones)."""
    return ("spatial",) if _is_spatial(system) else (system.scenario.simulation.plant,)


def default_threads() -> int:
    """Threads of a batch: numba's thread count (NUMBA_NUM_THREADS, by default every core)."""
    return max(1, int(numba.config.NUMBA_NUM_THREADS or os.cpu_count() or 1))


class _Job(NamedTuple):
    """One run of a batch, ready for the loop: its problem, the controller's settings and state, the run state,
    and how its metrics are taken from the summary."""

    problem: Problem
    ctrl_settings: Any
    ctrl_state: Any
    run: RunState
    metrics_fn: Callable[[Problem, Summary], dict[str, Any]]


def _planar_job(s: System) -> _Job:
    controller = build_controller(s)
    if not isinstance(controller, CompiledController):
        raise ValueError(f"scenario {s.scenario.name!r}: controller {s.scenario.controller.type!r} is not compiled; "
                         "run it with run_system")
    problem = make_problem(s.model, s.settings, s.trajectory, s.f_d, RECORD_NONE, s.sensing)
    return _Job(problem, controller.settings, controller.init(), new_run(problem, s.z0, s.zd0),
                lambda p, summary: summary_metrics(p.model, p.settings, p.f_d, summary))


def _spatial_job(system: SpatialSystem) -> _Job:
    from .spatial.controllers import spatial_controller
    from .spatial.run import compiled_spatial, spatial_metrics, start_spatial_run

    controller = compiled_spatial(spatial_controller(system))  # the scenario's: the law, or the compensator on it
    problem, run, _ = start_spatial_run(system.chain, controller, system.x0, system.nu0, system.settings,
                                        stride=RECORD_NONE, sensing=system.sensing)
    return _Job(problem, controller.settings, controller.init(), run,
                lambda p, summary: spatial_metrics(p.model, p.settings, p.f_d, summary))


def run_batch_full(systems: list[System | SpatialSystem], *, threads: int | None = None) -> list[BatchRun]:
    """Run many scenarios (planar, spatial or both) through the compiled loop on ``threads`` threads (default
    :func:`default_threads`); each :class:`BatchRun` is what the run gives alone."""
    if not systems:
        return []
    for s in systems:
        if not _is_spatial(s) and s.scenario.simulation.plant != "rigid":
            raise ValueError(
                f"scenario {s.scenario.name!r}: the batch loop runs our rigid plant (got {s.scenario.simulation.plant!r})"
            )
    jobs = [_spatial_job(s) if _is_spatial(s) else _planar_job(s) for s in systems]

    def one(i: int) -> None:
        j = jobs[i]
        run_intervals(j.problem, j.ctrl_settings, j.ctrl_state, j.run, 0, j.problem.settings.n_ctrl)

    n_threads = min(len(systems), threads or default_threads())
    with planned_steps(sum(j.problem.settings.n_steps for j in jobs)):
        if n_threads == 1:
            for i in range(len(systems)):
                one(i)
        else:
            # each controller has its own compiled copy of the loop: the first run of each compiles (or loads) it,
            # before the threads start
            first: dict[type, int] = {}
            for i, j in enumerate(jobs):
                first.setdefault(type(j.ctrl_settings), i)
            for i in first.values():
                one(i)
            started = set(first.values())
            with ThreadPoolExecutor(max_workers=n_threads) as pool:
                list(pool.map(one, [i for i in range(len(systems)) if i not in started]))
    return [BatchRun(j.metrics_fn(j.problem, j.run.summary), j.run.z, j.run.zd, j.ctrl_state) for j in jobs]


def run_batch(systems: list[System | SpatialSystem], *, threads: int | None = None) -> list[dict]:
    """The metrics of many runs, in parallel (see :func:`run_batch_full`).

    Each dict has the keys of :func:`closedchain.metrics.compute_metrics` (a spatial run's: of
    :func:`closedchain.spatial.run.spatial_metrics`) except the wall time.
    """
    return [r.metrics for r in run_batch_full(systems, threads=threads)]
