"""A spatial chain runs in the one closed loop: the same steps as a loop written out by hand, the planar
monitor's rules for NaN, drift and the stop rule, and tracking with a perfect model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from closedchain.loop import RunSettings
from closedchain.spatial import chain as ch
from closedchain.spatial import control as sc
from closedchain.spatial.run import TASK_NAMES, simulate_spatial
from closedchain.spatial.trajectory import spatial_trajectory

from test_spatial_chain import _cc6_chain
from test_spatial_control import _consistent_velocity, _rot

H, HOLD = 0.001, 10


def _setup(duration: float = 0.3, y_d=(4.0, -3.0, 2.0, 15.0, -6.0, 8.0), **run):
    chain, x0 = _cc6_chain()
    p_s, R_s = ch.pose_of(chain, x0)
    sines = np.array([[[0.03, 2 * np.pi * 0.9, 0.4]], [[0.025, 2 * np.pi * 1.1, -0.7]], [[0.04, 2 * np.pi * 0.7, 1.1]]])
    axis = np.array([0.3, -0.5, 0.8])
    traj = spatial_trajectory(p_s - sines[:, 0, 0] * np.sin(sines[:, 0, 2]), R_s @ _rot(axis, 0.2 * math.sin(0.3)).T,
                              position_sines=sines, axis=axis, angle_sines=np.array([[0.2, 2 * np.pi * 0.8, 0.3]]))
    _, _, v, w, _, _ = traj.evaluate(0.0)
    nu0 = _consistent_velocity(chain, x0, v, w)
    law = sc.spatial_ct_settings(chain, traj, kp_pos=400.0, kd_pos=40.0, kp_rot=400.0, kd_rot=40.0,
                                 y_d=np.array(y_d, dtype=float))
    return chain, law, x0, nu0, RunSettings.make(duration, H, HOLD * H, **run)


def test_the_loop_takes_the_steps_of_a_loop_written_out_by_hand_to_the_last_bit():
    chain, law, x0, nu0, settings = _setup()
    result = simulate_spatial(chain, law, x0, nu0, settings)
    x, nu = x0.copy(), nu0.copy()
    ws, state = ch.chain_workspace(chain), sc.spatial_ct_state(law)
    tau, lam = np.zeros(chain.nq), np.zeros(chain.nc)
    rows = [x.copy()]
    for k in range(settings.n_ctrl):
        sc.step(law, state, k, k * HOLD * H, x, nu, lam, tau)
        for _ in range(HOLD):
            ch.rk4_step(chain, x, nu, tau, H, ws)
            rows.append(x.copy())
    assert result.completed and result.summary.end == settings.n_steps
    assert np.array_equal(result.rec.z, np.array(rows))
    assert np.array_equal(result.rec.zd[-1], nu)
    assert np.array_equal(result.rec.tau[::HOLD][-1], tau)


def test_with_a_perfect_model_the_object_tracks_and_the_welds_and_internal_wrenches_hold():
    chain, law, x0, nu0, settings = _setup(duration=1.0)
    result = simulate_spatial(chain, law, x0, nu0, settings)
    m = result.metrics()
    assert m["completed"] and m["contact_held"] and m["events"] == []
    # the helper law's closed loop at this hold and these gains: 2.7e-4 m, 2.1e-3 rad (first order in the hold)
    assert m["max_position_error"] < 5e-4 and m["max_orientation_error"] < 4e-3
    assert set(m["max_abs_error"]) == set(TASK_NAMES)
    assert m["max_constraint_residual"] < 1e-9
    # the held torque's internal wrench drifts from y_d inside the hold (|y_d| = 19 N)
    assert m["max_abs_internal_force_error"] < 2.0
    assert m["max_abs_internal_force_error_interval"] <= m["max_abs_internal_force_error"]
    y = result.rec.f_int
    C0 = ch.internal_wrench_basis(chain, result.rec.z[0])
    assert np.allclose(y[0], C0.T @ result.rec.lam[0], atol=1e-9)
    assert np.all((result.rec.cond > 0.0) & (result.rec.cond <= 1.0))


def test_a_torque_that_is_not_finite_ends_the_run_with_a_nan_event_and_keeps_what_came_before():
    chain, law, x0, nu0, settings = _setup()
    law = law._replace(y_d=np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1e308]))  # past the settings' check: inf torques
    result = simulate_spatial(chain, law, x0, nu0, settings)
    m = result.metrics()
    assert not m["completed"] and not m["contact_held"]
    assert [e["kind"] for e in m["events"]] == ["nan"] and m["events"][0]["step"] == 0
    assert np.all(np.isfinite(result.rec.z[-1]))


@pytest.mark.parametrize("on_event", ["continue", "stop"])
def test_drift_without_stabilisation_is_an_event_and_the_stop_rule_ends_the_run_after_that_step(on_event):
    chain, law, x0, nu0, settings = _setup(residual_tol=1e-13, on_event=on_event)
    chain = chain._replace(baumgarte=0.0)
    result = simulate_spatial(chain, law, x0, nu0, settings)
    drift = [e for e in result.metrics()["events"] if e["kind"] == "constraint_drift"]
    assert len(drift) == 1 and drift[0]["value"] > 1e-13
    if on_event == "stop":
        assert result.summary.end == drift[0]["step"] + 1 and not result.completed
    else:
        assert result.completed


def test_bad_start_states_and_controllers_are_refused_by_name():
    chain, law, x0, nu0, settings = _setup()
    with pytest.raises(ValueError, match="x0 must be 19 finite numbers"):
        simulate_spatial(chain, law, x0[:-1], nu0, settings)
    with pytest.raises(ValueError, match="nu0"):
        simulate_spatial(chain, law, x0, np.full_like(nu0, np.nan), settings)
    with pytest.raises(ValueError, match="stride"):
        simulate_spatial(chain, law, x0, nu0, settings, stride=-1)


def test_the_interpreted_tier_gives_the_compiled_rows_to_the_last_bit(monkeypatch):
    chain, law, x0, nu0, settings = _setup(duration=0.05)
    runs = {}
    for mode in ("interpreted", "compiled"):
        monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", mode)
        runs[mode] = simulate_spatial(chain, law, x0, nu0, settings)
    a, b = runs["interpreted"], runs["compiled"]
    for field in a.rec._fields:
        assert np.array_equal(getattr(a.rec, field), getattr(b.rec, field), equal_nan=True), field
    m_a, m_b = a.metrics(), b.metrics()
    m_a.pop("wall_time_s"), m_b.pop("wall_time_s")
    assert m_a == m_b
