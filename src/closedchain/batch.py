"""Batched runs: many scenarios through the one compiled closed loop, in parallel over the cores.

A batch is the single-run kernel (the controller's compiled loop, :func:`closedchain.loop.run_intervals`) called
once per run from a pool of threads: the kernel releases the GIL, so the runs go in parallel on every core. It
keeps running metrics only (recording stride 0), so memory stays flat in the number of runs. Runs are
independent, so each is bit for bit the same as the run alone, on any number of threads. (A ``prange`` kernel
around the same loop measured the same speed but took 16 s more to compile on its first use; see
docs/performance.md.) Runs of one batch share our rigid plant; their controllers, sizes, parameters and run
settings may all differ.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple

import numba
import numpy as np

from ._jit import planned_steps
from .control.base import CompiledController
from .control.registry import CONTROLLERS, build_controller
from .loop import new_run, run_intervals
from .metrics import summary_metrics
from .scenario.compile import System
from .sim import RECORD_NONE, make_problem


class BatchRun(NamedTuple):
    """One run of a batch: its metrics, final state (z, zd (nz,)) and the controller's final state."""

    metrics: dict[str, Any]
    z: np.ndarray
    zd: np.ndarray
    ctrl_state: Any


def batchable(system: System) -> bool:
    """Whether the batch can run this scenario: our rigid plant (every registered controller is compiled)."""
    return system.scenario.simulation.plant == "rigid" and system.scenario.controller.type in CONTROLLERS


def batch_key(system: System) -> tuple:
    """Scenarios with equal keys can share one batch (today: all on our rigid plant)."""
    return (system.scenario.simulation.plant,)


def default_threads() -> int:
    """Threads of a batch: numba's thread count (NUMBA_NUM_THREADS, by default every core)."""
    return max(1, int(numba.config.NUMBA_NUM_THREADS or os.cpu_count() or 1))


def run_batch_full(systems: list[System], *, threads: int | None = None) -> list[BatchRun]:
    """Run many scenarios through the compiled loop on ``threads`` threads (default :func:`default_threads`);
    each :class:`BatchRun` is what the run gives alone."""
    if not systems:
        return []
    for s in systems:
        if s.scenario.simulation.plant != "rigid":
            raise ValueError(
                f"scenario {s.scenario.name!r}: the batch loop runs our rigid plant (got {s.scenario.simulation.plant!r})"
            )
    controllers = [build_controller(s) for s in systems]
    for s, c in zip(systems, controllers, strict=True):
        if not isinstance(c, CompiledController):
            raise ValueError(f"scenario {s.scenario.name!r}: controller {s.scenario.controller.type!r} is not compiled; "
                             "run it with run_system")
    problems = [make_problem(s.model, s.settings, s.trajectory, s.f_d, RECORD_NONE, s.sensing) for s in systems]
    runs = [new_run(p, s.z0, s.zd0) for p, s in zip(problems, systems, strict=True)]
    states = [c.init() for c in controllers]

    def one(i: int) -> None:
        run_intervals(problems[i], controllers[i].settings, states[i], runs[i], 0, problems[i].settings.n_ctrl)

    n_threads = min(len(systems), threads or default_threads())
    with planned_steps(sum(p.settings.n_steps for p in problems)):
        if n_threads == 1:
            for i in range(len(systems)):
                one(i)
        else:
            one(0)  # compiles (or loads) the loop once, before the threads start
            with ThreadPoolExecutor(max_workers=n_threads) as pool:
                list(pool.map(one, range(1, len(systems))))
    return [
        BatchRun(summary_metrics(p.model, p.settings, p.f_d, r.summary), r.z, r.zd, st)
        for p, r, st in zip(problems, runs, states, strict=True)
    ]


def run_batch(systems: list[System], *, threads: int | None = None) -> list[dict]:
    """The metrics of many runs, in parallel (see :func:`run_batch_full`).

    Each dict has the keys of :func:`closedchain.metrics.compute_metrics` except the wall time.
    """
    return [r.metrics for r in run_batch_full(systems, threads=threads)]
