"""Drawing several figures at once: each job draws one figure (or movie) and writes its file.

Matplotlib draws in one thread at a time, and most of a figure's cost is its text (tick labels, their layout),
so the jobs of a command (a run folder's three figures, the reproduction's eleven and its animation) are spread
over worker processes, one per core. The workers are forked, so a job is any function of no arguments: it sees
the finished runs of the process that forked it, and nothing but its return value (a path) travels back. Where
forking is not available, one core is, or the process runs other threads or Ray (forking those is not safe), the
jobs run one after another in this process.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TypeVar

from matplotlib.figure import Figure

T = TypeVar("T")

WORKERS_VARIABLE = "CLOSEDCHAIN_DRAW_WORKERS"
"""The environment variable that caps the drawing workers (1: every job here; the test suite sets it)."""

_JOBS: list[Callable[[], object]] = []
"""The jobs of the current :func:`draw_all`, read by the forked workers by index."""


def _run(i: int) -> object:
    return _JOBS[i]()


def _own_stdio() -> None:
    """In a forked worker: standard output and error as new file objects on the same descriptors, so that a lock
    another thread of the parent held at the fork (a progress bar writing) cannot block a warning here."""
    sys.stdout = os.fdopen(os.dup(1), "w", buffering=1)
    sys.stderr = os.fdopen(os.dup(2), "w", buffering=1)


def workers_for(n_jobs: int) -> int:
    """How many worker processes :func:`draw_all` uses for n_jobs jobs (1: none, the jobs run here).

    None while this process runs other threads, and none once it has started Ray: a forked child inherits every
    lock as it was at the fork, and one that another thread held then is never released in the child (seen twice
    in a test runner's worker: after its own messaging thread, and after Ray's native threads, a drawing worker
    waited for ever).
    """
    limit = os.environ.get(WORKERS_VARIABLE, "").strip()
    if limit:
        if not limit.isdigit() or int(limit) < 1:
            raise ValueError(f"{WORKERS_VARIABLE}={limit!r}: allowed is a whole number >= 1 (1: draw here)")
        n_jobs = min(n_jobs, int(limit))
    if ("fork" not in multiprocessing.get_all_start_methods() or threading.active_count() > 1
            or "ray" in sys.modules):
        return 1
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(cores, n_jobs))


def draw_all(jobs: Mapping[str, Callable[[], T]]) -> dict[str, T]:
    """Run every job (name -> function of no arguments), on one worker process per core; the results by name, in
    the jobs' order. Jobs are handed out in that order, so put the longest first. A job's exception is raised
    here, after the others have finished."""
    names = list(jobs)
    n = workers_for(len(names))
    if n <= 1:
        return {name: jobs[name]() for name in names}
    global _JOBS
    _JOBS = [jobs[name] for name in names]
    try:
        with multiprocessing.get_context("fork").Pool(n, initializer=_own_stdio) as pool:
            results = pool.map(_run, range(len(names)), chunksize=1)
    finally:
        _JOBS = []
    return dict(zip(names, results, strict=True))


def figure_job(make: Callable[[], Figure], path: Path, dpi: float) -> Callable[[], Path]:
    """A job: draw the figure that ``make`` returns and write it to path at dpi; returns the path."""
    def job() -> Path:
        make().savefig(path, dpi=dpi)
        return path

    return job
