"""Plant dynamics: conservation, constraint closure, integration order, the KKT solve."""

from __future__ import annotations

import numpy as np
import pytest

from closedchain import run_system
from closedchain.dynamics import forward_dynamics, solve_inplace, total_energy

WELD_PASSIVE = (
    "gravity.magnitude=0.0",
    "controller.type='zero_torque'",
    "trajectory.type='hold'",
    "simulation.duration=5.0",
    "simulation.start='velocity'",
    "simulation.initial_task_velocity=[0.1, -0.05, 0.2]",
)


def _energy(system, result):
    return np.array([total_energy(system.model, z, zd) for z, zd in zip(result.rec.z, result.rec.zd, strict=True)])


@pytest.mark.parametrize(("name", "overrides"), [("paper-passive", ()), ("weld-two-arm", WELD_PASSIVE)])
def test_passive_run_conserves_energy_and_closure(system_of, name, overrides):
    system = system_of(name, *overrides)
    result = run_system(system)
    assert result.t[-1] == pytest.approx(5.0)
    energy = _energy(system, result)
    if name == "paper-passive":
        assert energy[0] == pytest.approx(0.0248, abs=5e-5)  # docs/model.md §8: E0 = 0.0248 J
    # RK4 at 1 ms on a smooth, conservative system: the drift is round-off level (seen: ~1e-14 and ~1e-12)
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-8
    assert np.nanmax(result.rec.res[:, 0]) < 1e-9  # docs/model.md: |g| < 1e-9 m is a loose bound
    assert np.nanmax(result.rec.res[:, 1]) < 1e-8  # |A zd| < 1e-8 m/s


def test_rk4_converges_with_order_four(system_of):
    # passive paper mechanism over 0.2 s; the reference uses a step 8x finer than the finest tested
    def final_state(h):
        system = system_of("paper-passive", "simulation.duration=0.2", "simulation.dt_ctrl=0.004", f"simulation.h={h}")
        return run_system(system).rec.z[-1]

    ref = final_state(0.0005 / 8)
    errors = [np.max(np.abs(final_state(h) - ref)) for h in (0.004, 0.002, 0.001)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # classical RK4 is fourth order; allow for the constant not yet being asymptotic
    assert np.all(orders > 3.6), (errors, orders)


def test_elimination_matches_lapack():
    rng = np.random.default_rng(7)
    for n in (5, 13, 20):
        K = rng.normal(size=(n, n)) + n * np.eye(n) * rng.uniform(0.1, 1.0)
        b = rng.normal(size=n)
        x = b.copy()
        piv = solve_inplace(K.copy(), x, np.zeros(len(x), dtype=np.int64))
        # a well-conditioned random system: agreement to a few ulps of its condition number
        np.testing.assert_allclose(x, np.linalg.solve(K, b), rtol=1e-11, atol=1e-12)
        assert piv > 0


def test_kkt_forces_balance_the_object(system_of):
    # the object's Newton-Euler equations hold with the KKT contact forces, at a moving state
    system = system_of("rolling-three-arm")
    m = system.model
    rng = np.random.default_rng(3)
    tau = rng.normal(scale=5.0, size=m.nq)
    zdd, lam = forward_dynamics(m, system.z0, system.zd0, tau)
    O = system.z0[m.nq : m.nq + 2]
    force = np.zeros(2)
    moment = 0.0
    for a in range(m.n_arms):
        r0 = m.grasp_row0[a]
        phi = np.sum(system.z0[m.arm_q0[a] : m.arm_q0[a] + m.arm_nl[a]])
        C = O - m.obj_radius * m.palm_sigma[a] * np.array([-np.sin(phi), np.cos(phi)])
        f = lam[r0 : r0 + 2]
        force += f
        moment += (C - O)[0] * f[1] - (C - O)[1] * f[0]
    # relative to the size of the forces involved (~30 N): round-off of a 21x21 elimination
    np.testing.assert_allclose(m.obj_mass * zdd[m.nq : m.nq + 2], force + m.obj_mass * m.gravity, atol=1e-10)
    assert m.obj_inertia * zdd[m.nq + 2] == pytest.approx(moment, abs=1e-10)
