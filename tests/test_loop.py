"""One closed loop: a batch row, a single run and the Python-level loop must agree to the last bit.

The batch runs the compiled loop under ``prange`` keeping metrics only; a single run keeps every plant step; the
Python-level loop (used for MuJoCo and controllers written in Python) runs the same stages from Python. Every
built-in scenario, with events ending the run or not and the projection on or off, plus the edge cases: an event
in the very last plant step, and a run that ends in NaN.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from closedchain import builtin_names, compile_scenario, compute_metrics, load_scenario, run_system
from closedchain.batch import run_batch_full
from closedchain.monitor import EVENT_KINDS, GRASP_EVENTS

DURATION = "simulation.duration=0.3"
SENSING = ("sensing.joint_noise=1e-4", "sensing.object_rate_noise=1e-3", "sensing.force_noise=0.3",
           "sensing.force_bias=0.1", "sensing.joint_resolution=1e-4", "sensing.delay=true", "sensing.torque_limit=500")
CASES = [(), ("simulation.on_event='stop'",), ("simulation.project=true",),
         ("simulation.on_event='stop'", "simulation.project=true"), SENSING]

EXACT_KEYS = ("max_abs_error", "max_position_error", "max_abs_internal_force_error", "min_normal_force",
              "min_friction_margin", "max_tangential_ratio", "contact_range", "max_constraint_residual",
              "max_velocity_residual", "contact_held", "completed", "t_end", "events", "slip_distance",
              "longest_contact_loss", "max_abs_squeeze_error")


class PythonController:
    """A compiled controller seen through the Python protocol only: forces the Python-level loop."""

    def __init__(self, inner):
        self.inner = inner
        self.uses_force_sensor = inner.uses_force_sensor
        self.learns_last_interval = inner.learns_last_interval

    def init(self):
        return self.inner.init()

    def step(self, state, meas):
        return self.inner.step(state, meas)


def _agree(batch_run, single):
    metrics = compute_metrics(single)
    np.testing.assert_array_equal(batch_run.z, single.rec.z[-1])  # the state, to the last bit
    np.testing.assert_array_equal(batch_run.zd, single.rec.zd[-1])
    for key in EXACT_KEYS:  # compared as JSON text, so that a NaN value equals itself
        assert json.dumps(batch_run.metrics.get(key)) == json.dumps(metrics.get(key)), key
    for name, value in metrics["rms_error"].items():
        # the same sums in the same order; 1e-12 is the bound, equality is what we get
        assert batch_run.metrics["rms_error"][name] == pytest.approx(value, rel=1e-12, abs=0.0)


@pytest.mark.parametrize("extra", CASES, ids=["continue", "stop", "project", "stop+project", "sensing"])
def test_batch_equals_single_runs_for_every_builtin(extra):
    systems = [compile_scenario(load_scenario(name, [DURATION, *extra])) for name in builtin_names()]
    by_type: dict[str, list] = {}
    for s in systems:
        by_type.setdefault(s.scenario.controller.type, []).append(s)
    for group in by_type.values():
        for system, batched in zip(group, run_batch_full(group), strict=True):
            _agree(batched, run_system(system))


def test_an_event_in_the_last_plant_step_completes_the_run():
    # paper-half-model with control at every plant step leaves the friction cone at some step j; a run that
    # lasts exactly j + 1 steps and stops at events ends there, in its last step: complete, grasp not held
    base = ["simulation.dt_ctrl=0.001", "simulation.duration=0.3"]
    probe = run_system(compile_scenario(load_scenario("paper-half-model", base)))
    first = min(ev.step for ev in probe.events)
    h = probe.settings.h
    system = compile_scenario(load_scenario("paper-half-model", ["simulation.dt_ctrl=0.001",
                                                                 f"simulation.duration={(first + 1) * h!r}",
                                                                 "simulation.on_event='stop'"]))
    single = run_system(system)
    (batched,) = run_batch_full([system])
    _agree(batched, single)
    m = compute_metrics(single)
    assert single.summary.end == system.settings.n_steps == first + 1
    assert m["completed"] and not m["contact_held"]
    assert m["events"][0]["step"] == first and m["events"][0]["kind"] in GRASP_EVENTS


def test_a_run_that_ends_in_nan_agrees_and_says_so():
    # a velocity gain far too high for the 10 ms hold (kd dt = 50 > 2) makes the sampled loop unstable
    system = compile_scenario(load_scenario("paper", ["controller.kd=5000.0", "simulation.duration=1.0"]))
    single = run_system(system)
    (batched,) = run_batch_full([system])
    _agree(batched, single)
    m = compute_metrics(single)
    kinds = [ev["kind"] for ev in m["events"]]
    assert "nan" in kinds and not m["completed"] and not m["contact_held"]
    nan = next(ev for ev in m["events"] if ev["kind"] == "nan")
    assert m["t_end"] == pytest.approx(nan["t"])
    assert np.all(np.isfinite(single.rec.z)) and single.rec.z.shape[0] == single.summary.end + 1


@pytest.mark.parametrize("name", ["paper-nn", "weld-two-arm", "rolling-three-arm"])
@pytest.mark.parametrize("extra", [(), ("simulation.on_event='stop'", "simulation.project=true")])
def test_python_level_loop_equals_the_compiled_loop(name, extra):
    system = compile_scenario(load_scenario(name, ["simulation.duration=0.2", *extra]))
    compiled = run_system(system)
    from closedchain import build_controller

    python = run_system(system, controller=PythonController(build_controller(system)))
    for field in compiled.rec._fields:
        np.testing.assert_array_equal(getattr(python.rec, field), getattr(compiled.rec, field), err_msg=field)
    a, b = compute_metrics(compiled), compute_metrics(python)
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


def test_the_sample_after_the_last_interval_and_the_averaged_force_sensor_agree_between_loops():
    """ILC learns its last interval at the sample after it, here from a force sensor averaged over each interval:
    the compiled loop and the Python-level loop take the same samples and learn the same table."""
    from closedchain import build_controller

    system = compile_scenario(load_scenario("paper-half-model", [
        "simulation.duration=0.2", "controller.type='computed_torque_ilc'", "controller.hold='midpoint'",
        "sensing.force_average=true", "sensing.force_noise=0.3"]))
    ctrl = build_controller(system)
    compiled = run_system(system, controller=ctrl)
    python = run_system(system, controller=PythonController(ctrl))
    for field in compiled.rec._fields:
        np.testing.assert_array_equal(getattr(python.rec, field), getattr(compiled.rec, field), err_msg=field)
    np.testing.assert_array_equal(python.ctrl_state.ff, compiled.ctrl_state.ff)
    assert np.all(compiled.ctrl_state.ff[-1] != 0.0)  # the last interval is learned too
    assert compiled.ctrl_state.counts[1] == system.settings.n_ctrl  # one update per interval


@pytest.mark.parametrize("stride", [0, 1, 7])
def test_recording_stride_keeps_rows_and_never_changes_the_run(stride):
    system = compile_scenario(load_scenario("paper-nn", ["simulation.duration=0.2"]))
    full = run_system(system)
    part = run_system(system, stride=stride)
    a, b = compute_metrics(full), compute_metrics(part)
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b  # the summary sees every plant step whatever is kept
    if stride:
        np.testing.assert_array_equal(part.rec.z, full.rec.z[::stride])
        np.testing.assert_array_equal(part.rec.lam, full.rec.lam[::stride])
        np.testing.assert_array_equal(part.t, full.t[::stride])
    else:
        assert part.rec.z.shape[0] == 0


def test_event_kinds_are_written_once():
    from closedchain import monitor

    assert len(set(EVENT_KINDS)) == len(EVENT_KINDS)
    assert set(GRASP_EVENTS) <= set(EVENT_KINDS)
    assert [getattr(monitor, k.upper()) for k in EVENT_KINDS] == list(range(len(EVENT_KINDS)))
