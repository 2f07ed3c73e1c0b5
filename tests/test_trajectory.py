"""Desired trajectories: derivatives consistent with positions; the paper's motion."""

from __future__ import annotations

import numpy as np
import pytest


def _check_derivatives(traj, t):
    eps = 1e-5
    p, pd, pdd = traj.evaluate(t)
    pp, pdp, _ = traj.evaluate(t + eps)
    pm, pdm, _ = traj.evaluate(t - eps)
    # central differences: error ~ eps^2 times the third derivative (<= 1e3 here) plus round-off / eps
    np.testing.assert_allclose((pp - pm) / (2 * eps), pd, atol=1e-6)
    np.testing.assert_allclose((pdp - pdm) / (2 * eps), pdd, atol=1e-5)


def test_paper_motion_matches_model_md(system_of):
    system = system_of("paper")
    traj = system.trajectory
    t = np.linspace(0.0, 2.0, 401)
    p, pd, pdd = traj.evaluate(t)
    A, w = 0.3, 2 * np.pi
    np.testing.assert_allclose(p[:, 0], 0.0 - A * np.sin(w * t), atol=1e-15)
    np.testing.assert_allclose(p[:, 1], 1.7033 - A * np.sin(w * t), atol=1e-15)
    np.testing.assert_array_equal(p[:, 2:], np.tile(system.p0[2:], (len(t), 1)))
    # extremes (-0.3, 1.4033) and (0.3, 2.0033), peak acceleration A w^2 = 11.84 m/s^2
    assert p[:, 0].min() == pytest.approx(-0.3) and p[:, 1].max() == pytest.approx(2.0033)
    assert np.abs(pdd[:, 0]).max() == pytest.approx(11.84, abs=0.01)
    _check_derivatives(traj, 0.37)


def test_general_trajectory_sines_and_minjerk(system_of):
    system = system_of("weld-two-arm")
    traj = system.trajectory
    for t in (0.13, 0.5, 0.91, 1.7):
        _check_derivatives(traj, t)
    p0, pd0, _ = traj.evaluate(0.0)
    p1, pd1, pdd1 = traj.evaluate(1.5)
    assert p0[1] == pytest.approx(1.5) and p1[1] == pytest.approx(1.6)  # the minimum-jerk rise in y
    assert pd0[1] == 0.0 and pd1[1] == 0.0 and pdd1[1] == 0.0
    assert pd0[0] == pytest.approx(0.1 * np.pi)  # x: 0.1 sin(pi t)
