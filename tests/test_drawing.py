"""Several figures at once (closedchain.drawing): every job runs once, results come back by name in order, a
failing job's error reaches the caller, and a figure job writes its file."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from matplotlib.figure import Figure

from closedchain.drawing import draw_all, figure_job, workers_for


@pytest.fixture(autouse=True)
def _workers_allowed(monkeypatch):
    monkeypatch.delenv("CLOSEDCHAIN_DRAW_WORKERS", raising=False)  # the suite's conftest draws here otherwise


def test_every_job_runs_once_and_its_result_comes_back_by_name_in_order():
    values = np.arange(7.0)  # a job sees the caller's data as it was at the call
    out = draw_all({f"job{i}": (lambda i=i: (float(values[i]) ** 2, os.getpid())) for i in range(7)})
    assert list(out) == [f"job{i}" for i in range(7)]
    assert [v for v, _ in out.values()] == [float(i) ** 2 for i in range(7)]
    pids = {pid for _, pid in out.values()}
    if workers_for(7) > 1:
        assert os.getpid() not in pids  # drawn in the workers, not here
    else:
        assert pids == {os.getpid()}


def test_a_failing_job_raises_in_the_caller():
    with pytest.raises(ZeroDivisionError):
        draw_all({"fine": lambda: 1, "broken": lambda: 1 / 0, "also fine": lambda: 2})


def test_a_figure_job_writes_its_png(tmp_path):
    def make():
        fig = Figure(figsize=(3, 2))
        fig.subplots().plot([0, 1], [1, 0])
        return fig

    out = draw_all({"a": figure_job(make, tmp_path / "a.png", 50), "b": figure_job(make, tmp_path / "b.png", 50)})
    assert out == {"a": tmp_path / "a.png", "b": tmp_path / "b.png"}
    for path in out.values():
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_jobs_run_here_while_another_thread_runs():
    # a fork would copy the other thread's locks as they are, held or not
    release = threading.Event()
    other = threading.Thread(target=release.wait)
    other.start()
    try:
        assert workers_for(4) == 1
        out = draw_all({f"job{i}": os.getpid for i in range(4)})
    finally:
        release.set()
        other.join()
    assert set(out.values()) == {os.getpid()}


def test_the_workers_variable_caps_them_and_a_bad_value_is_refused(monkeypatch):
    monkeypatch.setenv("CLOSEDCHAIN_DRAW_WORKERS", "1")
    assert workers_for(5) == 1
    monkeypatch.setenv("CLOSEDCHAIN_DRAW_WORKERS", "two")
    with pytest.raises(ValueError, match="CLOSEDCHAIN_DRAW_WORKERS"):
        workers_for(2)
