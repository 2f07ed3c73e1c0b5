"""The two tiers give one answer: a loop run as Python equals the compiled loop to the last bit, a call that
Python's arithmetic refuses is undone and run compiled, and the policy picks Python only for small work that
is not compiled yet."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from closedchain import _jit, builtin_names, compile_scenario, load_scenario
from closedchain.loop import LOOPS
from closedchain.sim import run_system


def _run(name: str, mode: str, monkeypatch):
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", mode)
    system = compile_scenario(load_scenario(name, ["simulation.duration=0.2"]))
    return run_system(system)


@pytest.mark.parametrize("name", builtin_names())
def test_a_loop_run_as_python_equals_the_compiled_loop_to_the_last_bit(name, monkeypatch):
    python, compiled = _run(name, "interpreted", monkeypatch), _run(name, "compiled", monkeypatch)
    for field in python.rec._fields:
        a, b = getattr(python.rec, field), getattr(compiled.rec, field)
        if isinstance(a, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), (name, field)
    m_python, m_compiled = python.metrics(), compiled.metrics()
    m_python.pop("wall_time_s"), m_compiled.pop("wall_time_s")
    assert m_python == m_compiled
    assert python.summary.end == compiled.summary.end and python.completed == compiled.completed


@_jit.kernel
def _refused_by_python(x, out):
    """Changes its input, then takes a square root that Python refuses and numba answers with NaN."""
    x[0] += 1.0
    out[0] = math.sqrt(x[1])


def test_a_call_python_refuses_is_undone_and_run_compiled():
    x, out = np.array([2.0, -1.0]), np.zeros(1)
    _jit.run_interpreted(_refused_by_python, x, out)
    assert x[0] == 3.0  # changed once, by the compiled run, not twice
    assert math.isnan(out[0])


def test_the_policy_runs_python_only_for_small_work_not_yet_compiled(monkeypatch):
    loop = next(iter(LOOPS.values()))
    monkeypatch.setattr(_jit, "is_compiled", lambda d: False)
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", "auto")
    assert _jit.loop_runs_interpreted(loop, 2000)
    assert not _jit.loop_runs_interpreted(loop, _jit.INTERPRET_MAX_STEPS + 1)
    with _jit.planned_steps(10 * _jit.INTERPRET_MAX_STEPS):  # trials or a batch: the plan counts
        assert not _jit.loop_runs_interpreted(loop, 2000)
    monkeypatch.setattr(_jit, "interpreted_seconds", lambda d: _jit.LOOP_RENT_S)  # the rent has reached the price
    assert not _jit.loop_runs_interpreted(loop, 2000)
    monkeypatch.setattr(_jit, "interpreted_seconds", lambda d: 0.0)
    monkeypatch.setattr(_jit, "is_compiled", lambda d: True)
    assert not _jit.loop_runs_interpreted(loop, 2000)
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", "interpreted")
    assert _jit.loop_runs_interpreted(loop, 10**9)
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", "compiled")
    monkeypatch.setattr(_jit, "is_compiled", lambda d: False)
    assert not _jit.loop_runs_interpreted(loop, 10)
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", "fast")
    with pytest.raises(ValueError, match="CLOSEDCHAIN_EXECUTION: allowed are auto, compiled, interpreted"):
        _jit.loop_runs_interpreted(loop, 10)


def test_a_first_short_run_on_a_fresh_install_compiles_nothing_and_says_so(tmp_path):
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"), CLOSEDCHAIN_EXECUTION="auto")
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([str(Path(sys.executable).with_name("closedchain")), "run", "paper", "--set", "simulation.duration=0.5",
                           "--out", str(tmp_path / "run"), "-q"], env=env, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "running the simulation loop as plain Python" in done.stderr
    assert "compiling the simulation kernels" not in done.stderr
    assert (tmp_path / "run" / "metrics.json").is_file()
    cached = list((tmp_path / "cache").rglob("*.nbi"))
    assert not cached, cached
    rent = list((tmp_path / "cache").rglob("interpreted-seconds.json"))
    assert len(rent) == 1 and 0.0 < next(iter(json.loads(rent[0].read_text()).values())) < _jit.LOOP_RENT_S


def test_the_rent_of_interpreted_runs_adds_up_over_processes(tmp_path, monkeypatch):
    monkeypatch.setattr(_jit.numba.config, "CACHE_DIR", str(tmp_path))
    loop = next(iter(LOOPS.values()))
    assert _jit.interpreted_seconds(loop) == 0.0
    _jit._charge(loop, 2.5)
    _jit._charge(loop, 1.0)
    assert _jit.interpreted_seconds(loop) == 3.5
    (tmp_path / "interpreted-seconds.json").write_text("not json")  # a damaged file counts as nothing spent
    assert _jit.interpreted_seconds(loop) == 0.0
