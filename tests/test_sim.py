"""The simulation loop: replay, compiled against uncompiled, event detection and stopping."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from closedchain import compute_metrics, replay, run_system


def test_replay_is_bit_identical(system_of):
    system = system_of("paper-half-model", "simulation.duration=0.5")
    closed = run_system(system)
    opened = replay(system, closed.tau_history)
    np.testing.assert_array_equal(opened.rec.z, closed.rec.z)
    np.testing.assert_array_equal(opened.rec.zd, closed.rec.zd)
    np.testing.assert_array_equal(opened.rec.lam, closed.rec.lam)


def test_replay_rejects_a_wrong_history(system_of):
    system = system_of("paper", "simulation.duration=0.1")
    with pytest.raises(ValueError, match="shape"):
        replay(system, np.zeros((3, 6)))


_UNCOMPILED = """
import json, sys
from closedchain import compile_scenario, load_scenario, run_system
system = compile_scenario(load_scenario("{name}", ["simulation.duration=0.03"]))
r = run_system(system)
json.dump({{"z": r.rec.z.tolist(), "lam": r.rec.lam.tolist()}}, sys.stdout)
"""


@pytest.mark.parametrize("name", ["paper", "weld-two-arm"])
def test_uncompiled_run_matches_compiled(system_of, name):
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    out = subprocess.run([sys.executable, "-c", _UNCOMPILED.format(name=name)], env=env, capture_output=True,
                         text=True, check=True, timeout=300)
    plain = json.loads(out.stdout)
    compiled = run_system(system_of(name, "simulation.duration=0.03"))
    # the same operations in the same order; LLVM may contract or reorder a few, so allow 1e-12
    np.testing.assert_allclose(np.array(plain["z"]), compiled.rec.z, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.array(plain["lam"]), compiled.rec.lam, rtol=1e-12, atol=1e-10)


def test_friction_cone_event_is_reported_and_can_stop_the_run(system_of):
    going = compute_metrics(run_system(system_of("paper-half-model")))
    kinds = {(ev["kind"], ev["arm"]) for ev in going["events"]}
    assert ("friction_cone", 2) in kinds and not going["contact_held"]
    first = min(ev["t"] for ev in going["events"])
    stopped = run_system(system_of("paper-half-model", "simulation.on_event='stop'"))
    assert not stopped.completed
    # the run ends right after the step where the first event happened
    assert stopped.t[-1] == pytest.approx(first + stopped.settings.h)
    assert stopped.events[0].t == pytest.approx(first)
    assert stopped.rec.lam.shape[0] == stopped.rec.z.shape[0] - 1


def test_passive_palms_without_squeeze_lose_contact(system_of):
    # zero torque, no gravity: nothing presses the palms on the disc, so N_i <= 0 is flagged
    m = compute_metrics(run_system(system_of("paper-passive", "simulation.duration=0.1")))
    assert "contact_lost" in {ev["kind"] for ev in m["events"]}
    assert not m["contact_held"]


def test_non_finite_state_is_detected(system_of):
    system = system_of("paper", "simulation.duration=0.1")
    wild = np.full((system.settings.n_ctrl, system.model.nq), 1e300)
    result = replay(system, wild)
    assert not result.completed
    assert result.events[-1].kind == "nan"
    assert np.all(np.isfinite(result.rec.z))  # the records stop at the last finite state


def test_drift_is_detected_without_baumgarte(system_of):
    # Baumgarte off and a coarse step: the constraint residual grows past a tight tolerance and is flagged
    system = system_of(
        "paper", "simulation.baumgarte=0.0", "simulation.h=0.01", "simulation.residual_tol=1e-9"
    )
    m = compute_metrics(run_system(system))
    assert any(ev["kind"] == "constraint_drift" for ev in m["events"])
    assert m["max_constraint_residual"] > 1e-9


def test_projection_restores_closure(system_of):
    loose = compute_metrics(run_system(system_of("paper", "simulation.baumgarte=0.0", "simulation.h=0.01")))
    projected = compute_metrics(
        run_system(system_of("paper", "simulation.baumgarte=0.0", "simulation.h=0.01", "simulation.project=true"))
    )
    assert projected["max_constraint_residual"] < 0.1 * loose["max_constraint_residual"]


def test_off_palm_and_singular_arm_are_flagged(system_of):
    # contact starting near the palm tip rolls off it under the half model (d grows by about 0.035 m)
    m = compute_metrics(run_system(system_of("paper-half-model", "arms[1].grasp.d0=0.48", "simulation.duration=1.0")))
    assert ("off_palm", 2) in {(ev["kind"], ev["arm"]) for ev in m["events"]}
    # the arms start at conditioning 0.438 and arm 1 drops to about 0.25 along the path: a threshold of
    # 0.4 passes the start-pose check and flags arm 1 on the way
    system = system_of("paper", "simulation.duration=1.0", "simulation.singular_tol=0.4")
    events = {(ev.kind, ev.arm) for ev in run_system(system).events}
    assert ("singular_arm", 1) in events


@pytest.mark.parametrize("name", ["paper", "weld-two-arm", "rolling-three-arm"])
def test_the_interval_force_error_is_that_of_each_intervals_mean(system_of, name):
    """max_abs_internal_force_error_interval: the internal force averaged over each 10 ms control interval
    (its n_sub plant-step rows), against f_d; a mean lies within its samples, so it is at most the instantaneous
    error."""
    result = run_system(system_of(name, "simulation.duration=0.3"))
    m = result.metrics()
    n_sub, K = result.settings.steps_per_ctrl, result.settings.n_ctrl
    means = result.rec.f_int.reshape(K, n_sub, -1).mean(axis=1)
    expected = np.max(np.abs(means - result.f_d))
    assert m["max_abs_internal_force_error_interval"] == pytest.approx(expected, rel=1e-12)
    assert m["max_abs_internal_force_error_interval"] <= m["max_abs_internal_force_error"]
