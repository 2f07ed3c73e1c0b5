"""The hold-aware (midpoint) form of the spatial object-space computed torque (closedchain.spatial.control.held_torque):
physical facts.

* The step is the law solved at the state predicted half a hold on, whose attitude is the exponential of the mean
  angular velocity of that half (scipy's rotation, independent of the package's quaternion step).
* With a perfect model the plant's KKT solve at the predicted state under the held torque gives the midpoint's
  commanded object acceleration and the desired internal wrenches; a hold of zero length gives the sample law.
* Halving the hold cuts the midpoint form's error about 4 times (second order) and the sample form's 2 times; the
  two forms' torques agree as dt_ctrl -> h; every controller built on the law takes the hold's error out with it.
* Batches run the same loop; the adaptive law and bad values are refused by name.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from closedchain import compile_scenario, load_scenario
from closedchain.batch import run_batch_full
from closedchain.scenario import ScenarioError
from closedchain.spatial import chain as ch
from closedchain.spatial import control as sc
from closedchain.spatial.controllers import spatial_controller
from closedchain.spatial.run import simulate_spatial

MID = "controller.hold='midpoint'"
EXACT = 1e-9
"""The law against the plant's KKT solve on the same model: rounding of two solves (the law's own tests see ~1e-12);
Baumgarte is off, as the law assumes the ideal weld at a state the prediction has moved slightly off the welds."""


def _system(*overrides: str):
    return compile_scenario(load_scenario("spatial-two-arm", list(overrides)))


@lru_cache(maxsize=None)
def _run(*overrides: str):
    """The run of spatial-two-arm with ``overrides`` and its own controller (kept: tests share the law's runs)."""
    system = _system(*overrides)
    return simulate_spatial(system.chain, spatial_controller(system), system.x0, system.nu0, system.settings)


def _metrics(*overrides: str) -> dict:
    return _run(*overrides).metrics()


@pytest.fixture
def as_python(monkeypatch):
    """Kernel-level checks run the kernels as Python: both tiers give the same bits (tests/test_spatial_nn.py,
    test_spatial_loop.py), and compiling Python-entry copies of the law's stages would cost more than the checks."""
    monkeypatch.setenv("CLOSEDCHAIN_EXECUTION", "interpreted")


def _state(system, rng):
    """A state on the welds near the start: joints moved by a few degrees, a random object twist."""
    chain = system.chain
    x = system.x0.copy()
    x[: chain.nq] += rng.uniform(-0.05, 0.05, chain.nq)
    nu = np.r_[rng.normal(scale=0.3, size=chain.nq), rng.normal(scale=0.2, size=3), rng.normal(scale=0.5, size=3)]
    return ch.projected(chain, x, nu)


def _sampled(settings, k, x, nu):
    """(tau, state) of the law's step at sample k, time k dt, without a force reading."""
    m = settings.model
    state = sc.spatial_ct_state(settings)
    tau = np.zeros(m.nq)
    sc.step(settings, state, k, k * settings.dt, x, nu, np.zeros(m.nc), tau)
    return tau, state


@pytest.mark.parametrize("iterations", [1, 2])
def test_the_step_is_the_law_solved_at_its_predicted_mid_interval_states(iterations, as_python):
    system = _system(MID, f"controller.hold_iterations={iterations}")
    st = system.controller
    m, dt, nq = st.model, st.dt, st.model.nq
    x, nu = _state(system, np.random.default_rng(5))
    k, t = 3, 3 * dt
    tau, state = _sampled(st, k, x, nu)

    # by hand, from the law's stages: the whole law at the sample, then at each predicted state
    w = sc.spatial_ct_workspace(m)
    u, tau_ref, lam_ref, qdd = np.zeros(6), np.zeros(nq), np.zeros(m.nc), np.zeros(nq)
    sc.spatial_command(st, t, x, nu, w, u)
    sc.spatial_computed_torque(m, x, nu, u, st.y_d, st.kp_null, st.kd_null, st.q_rest, tau_ref, lam_ref, qdd, w)
    for _ in range(iterations):
        sc.predict_spatial_midpoint(m, x, nu, qdd, u, dt, w)
        # the prediction: q and p on the parabola, the attitude turned by the mean angular velocity of the half hold
        nudot = np.r_[qdd, u]
        moved = x[: nq + 3] + nu[: nq + 3] * dt / 2 + nudot[: nq + 3] * dt**2 / 8
        np.testing.assert_allclose(w.x_m[: nq + 3], moved, rtol=0, atol=1e-15)  # rounding of values ~1
        np.testing.assert_allclose(w.nu_m, nu + nudot * dt / 2, rtol=0, atol=1e-14)
        R = Rotation.from_quat(x[nq + 3 :], scalar_first=True)
        R_m = Rotation.from_rotvec(dt / 2 * (nu[nq + 3 :] + u[3:] * dt / 4)) * R
        np.testing.assert_allclose(Rotation.from_quat(w.x_m[nq + 3 :], scalar_first=True).as_matrix(), R_m.as_matrix(),
                                   rtol=0, atol=1e-15)
        x_m, nu_m = w.x_m.copy(), w.nu_m.copy()
        sc.spatial_command(st, t + dt / 2, x_m, nu_m, w, u)
        sc.spatial_computed_torque(m, x_m, nu_m, u, st.y_d, st.kp_null, st.kd_null, st.q_rest, tau_ref, lam_ref, qdd,
                                   w)
    np.testing.assert_array_equal(tau, tau_ref)  # the same kernels on the same numbers
    np.testing.assert_array_equal(state.lam, lam_ref)
    np.testing.assert_array_equal(state.u, u)


def test_with_a_perfect_model_the_torque_realises_the_midpoint_command_at_the_predicted_state(as_python):
    system = _system(MID)
    st = system.controller
    nq = st.model.nq
    plant = system.chain._replace(baumgarte=0.0)
    rng = np.random.default_rng(17)
    for k in (2, 7):
        x, nu = _state(system, rng)
        tau, state = _sampled(st, k, x, nu)
        x_m, nu_m = state.work.x_m, state.work.nu_m
        nudot, lam = ch.forward_dynamics(plant, x_m, nu_m, tau)
        u = state.u  # the command at (x_m, nu_m) and t_k + dt/2
        np.testing.assert_allclose(nudot[nq:], u, rtol=EXACT, atol=EXACT * np.max(np.abs(u)))
        y = ch.internal_wrench_basis(plant, x_m).T @ lam
        np.testing.assert_allclose(y, st.y_d, rtol=0, atol=EXACT * np.max(np.abs(st.y_d)))
        np.testing.assert_allclose(nudot[:nq], state.qdd, rtol=EXACT, atol=EXACT * np.max(np.abs(state.qdd)))
        # and the midpoint's command is the law's at the predicted state, not the sample's
        u_sample = np.zeros(6)
        sc.spatial_command(st, k * st.dt, x, nu, sc.spatial_ct_workspace(st.model), u_sample)
        assert np.max(np.abs(u - u_sample)) > 1e-3 * np.max(np.abs(u))


def test_a_hold_of_zero_length_gives_the_sample_law(as_python):
    system = _system(MID)
    st = system.controller
    x, nu = _state(system, np.random.default_rng(23))
    tau_mid, _ = _sampled(st._replace(dt=0.0), 4, x, nu)
    tau_sample, _ = _sampled(st._replace(hold=sc.SAMPLE, dt=0.0), 4, x, nu)
    # the prediction moves nothing; only the quaternion's renormalisation can touch the last bit
    np.testing.assert_allclose(tau_mid, tau_sample, rtol=1e-12, atol=1e-12 * np.max(np.abs(tau_sample)))


def test_halving_the_hold_cuts_the_midpoint_forms_error_4_times_and_the_sample_forms_2_times():
    def errors(*sets):
        ms = [_metrics("simulation.duration=0.3", f"simulation.dt_ctrl={dt}", *sets) for dt in (0.01, 0.005)]
        return [np.array([m["max_position_error"], m["max_orientation_error"]]) for m in ms]

    plain, aware = errors(), errors(MID)
    # seen (position, orientation): sample 0.047 mm, 1.89 mrad -> ratios 1.91, 2.06; midpoint 3.9 um, 35 urad ->
    # ratios 5.9, 3.5 (the attitude's second-order error has a part the commutator of omega and domega adds)
    assert np.all((1.6 < plain[0] / plain[1]) & (plain[0] / plain[1] < 2.4))
    assert aware[0][0] / aware[1][0] > 3.5 and aware[0][1] / aware[1][1] > 3.0
    assert np.all(aware[0] < 0.2 * plain[0])


def test_the_two_forms_torques_agree_as_the_hold_shrinks_to_the_plant_step():
    def gap(dt):
        sets = ("simulation.duration=0.2", f"simulation.dt_ctrl={dt}")
        sample, aware = _run(*sets).rec.tau, _run(*sets, MID).rec.tau
        return np.nanmax(np.abs(sample - aware)) / np.nanmax(np.abs(sample))

    # first order in the hold: a tenth of the hold, about a tenth of the gap (seen: 0.58 % at 10 ms, 0.27 % at 5 ms,
    # 0.052 % at dt_ctrl = h = 1 ms, of torques up to 31 N m); at dt_ctrl = h the forms give the same torque to 0.1 %
    small = gap(0.001)
    assert small < 0.2 * gap(0.01) and small < 1e-3


@pytest.mark.parametrize("sets", [("controller.type='spatial_computed_torque_nn'",),
                                  ("controller.type='spatial_computed_torque_rc'",),
                                  ("controller.type='spatial_computed_torque_lewis'",),
                                  ("controller.type='spatial_computed_torque_ilc'",),
                                  ("controller.force_ki=50.0",)], ids=["nn", "rc", "lewis", "ilc", "force-pi"])
def test_every_controller_built_on_the_law_takes_the_holds_error_out_with_it(sets):
    """Perfect model, nets at their initial weights, 0.2 s: the hold's error of the law at the sample (seen 0.047 mm)
    falls in the midpoint form (seen: nn 0.0082, rc 0.0062, lewis 0.0065, ilc 0.0038, force PI 0.0038 mm)."""
    duration = ("simulation.duration=0.2", "simulation.dt_ctrl=0.01")
    plain = _metrics(*duration)
    aware = _metrics(*duration, MID, *sets)
    assert aware["contact_held"] and aware["max_constraint_residual"] < 1e-6
    assert aware["max_position_error"] < 0.3 * plain["max_position_error"]
    assert aware["max_orientation_error"] < 0.3 * plain["max_orientation_error"]


def test_a_batch_of_hold_aware_runs_is_the_single_runs_to_the_last_bit():
    systems = [_system("simulation.duration=0.2", MID, f"object.mass={mass}") for mass in (1.21, 1.77)]
    batched = run_batch_full(systems, threads=2)
    for system, b in zip(systems, batched, strict=True):
        single = simulate_spatial(system.chain, system.controller, system.x0, system.nu0, system.settings)
        np.testing.assert_array_equal(b.z, single.rec.z[-1])
        np.testing.assert_array_equal(b.zd, single.rec.zd[-1])
    assert not np.array_equal(batched[0].z, batched[1].z)


@pytest.mark.parametrize("sets, words", [
    ((MID, "controller.type='spatial_computed_torque_adaptive'"), ("controller.hold", "adaptive", "'sample'")),
    (("controller.hold='middle'",), ("controller.hold", "sample", "midpoint")),
    (("controller.hold_iterations=0",), ("controller.hold_iterations",)),
])
def test_what_the_law_cannot_take_is_refused_by_name(sets, words):
    with pytest.raises(ScenarioError) as err:
        spatial_controller(_system(*sets))
    assert all(w in str(err.value) for w in words), str(err.value)
