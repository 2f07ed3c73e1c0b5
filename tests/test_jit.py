"""The cold start is visible: a line on stderr before numba first compiles a closedchain kernel."""

from __future__ import annotations

import os
import subprocess
import sys

from types import SimpleNamespace

import numpy as np
import pytest

from closedchain import _jit


def _event(module: str):
    return SimpleNamespace(data={"dispatcher": SimpleNamespace(py_func=SimpleNamespace(__module__=module))})


def test_the_announcement_is_made_once_and_only_for_our_kernels():
    import io

    ours = _jit._Announcer(io.StringIO())
    ours.on_start(_event("numpy"))
    assert ours.stream.getvalue() == ""
    ours.on_start(_event("closedchain.loop"))
    ours.on_start(_event("closedchain.monitor"))
    text = ours.stream.getvalue()
    assert text.count("compiling") == 1 and "once" in text and f"{_jit.COLD_COMPILE_S} s" in text


def test_a_real_compilation_is_announced_on_stderr_before_it_runs(tmp_path):
    # a fresh process with an empty cache compiles one small kernel; the line must come first
    code = ("from closedchain import _jit; _jit.announce_compilation(); import sys; "
            "print('before', file=sys.stderr, flush=True); "
            "import numpy as np; from closedchain.trajectory import desired_at; "
            "z = np.zeros(1); desired_at(z, np.zeros((1, 1, 3)), np.zeros((1, 3)), np.zeros(1, bool), 0.0, z, z.copy(), "
            "z.copy()); print('after', file=sys.stderr)")
    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path))
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    lines = done.stderr.splitlines()
    assert lines[0] == "before" and "compiling the simulation kernels" in lines[1] and lines[-1] == "after"


def test_every_module_with_compiled_code_and_every_module_it_reads_constants_from_keys_the_cache():
    import importlib
    import pkgutil
    from pathlib import Path

    import closedchain
    from numba.core.dispatcher import Dispatcher

    hashed = {Path(p).resolve() for p in _jit.compiled_sources()}
    for info in pkgutil.walk_packages(closedchain.__path__, "closedchain."):
        module = importlib.import_module(info.name)
        dispatchers = [v for v in vars(module).values() if isinstance(v, Dispatcher) and v.py_func.__module__ == info.name]
        if not dispatchers:
            continue
        assert Path(module.__file__).resolve() in hashed, info.name
        # the globals a kernel reads (constants, callees) come from modules that key the cache too
        for d in dispatchers:
            for name in d.py_func.__code__.co_names:
                value = d.py_func.__globals__.get(name)
                owner = getattr(value, "__module__", None) if callable(value) else None
                if isinstance(value, Dispatcher):
                    owner = value.py_func.__module__
                if owner and owner.startswith("closedchain."):
                    assert Path(importlib.import_module(owner).__file__).resolve() in hashed, (info.name, name, owner)


def test_the_figures_and_the_command_line_do_not_key_the_cache():
    names = {p.name for p in _jit.compiled_sources()}
    assert not names & {"cli.py", "figures.py", "report.py", "sweep.py", "output.py"}


def _loop_allocations(system, controller):
    """(allocations, frees) numba's runtime counts over one whole compiled loop of ``system`` [-]."""
    from numba.core.runtime import _nrt_python, rtsys

    from closedchain.loop import new_run, run_intervals
    from closedchain.sim import make_problem

    problem = make_problem(system.model, system.settings, system.trajectory, system.f_d, 1)
    run = new_run(problem, system.z0, system.zd0)
    state = controller.init()
    _nrt_python.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        run_intervals(problem, controller.settings, state, run, 0, system.settings.n_ctrl)
        after = rtsys.get_allocation_stats()
    finally:
        _nrt_python.memsys_disable_stats()
    return after.alloc - before.alloc, after.free - before.free


def test_the_compiled_loop_leaks_no_array_of_the_kernels_it_calls(system_of):
    """The loop counts no references (_jit.loop_kernel): an array a kernel it calls made and returned to it
    would never be freed. Kernels may allocate inside, if they free it again."""
    import pytest

    from closedchain import build_controller, builtin_names
    from closedchain.control import TorqueReplay

    if _jit.JIT_DISABLED:
        pytest.skip("the JIT is disabled")
    for name in builtin_names():
        system = system_of(name, "simulation.duration=0.05")
        controllers = [build_controller(system)]
        if name == "paper":
            controllers.append(TorqueReplay.of(np.zeros((system.settings.n_ctrl, system.model.nq))))
        for controller in controllers:
            _assert_no_leak(name, system, controller)


def _assert_no_leak(name, system, controller):
    _loop_allocations(system, controller)  # compiled or loaded first
    alloc, free = _loop_allocations(system, controller)
    assert alloc == free, (name, type(controller).__name__, alloc, free)


def _types_not_in_the_builtins():
    from closedchain import builtin_names, load_scenario
    from closedchain.control.registry import CONTROLLERS

    covered = {load_scenario(name).controller.type for name in builtin_names()}
    return sorted(set(CONTROLLERS) - covered)


@pytest.mark.xdist_group("learning-controllers")  # their loops compile once, on one worker (Makefile: loadgroup)
@pytest.mark.parametrize("kind", _types_not_in_the_builtins())
def test_every_other_controllers_loop_leaks_nothing(system_of, kind):
    """The same for each controller type no built-in scenario uses, on the paper's problem."""
    from closedchain import build_controller

    if _jit.JIT_DISABLED:
        pytest.skip("the JIT is disabled")
    system = system_of("paper-half-model", "simulation.duration=0.05", f"controller.type={kind!r}")
    _assert_no_leak(kind, system, build_controller(system))
