"""Computed-torque control: the inverse-dynamics identity and the effect of the zero-order hold."""

from __future__ import annotations

import numpy as np
import pytest
from physics_models import consistent_random_state

from closedchain import compute_metrics, run_system
from closedchain.contact import constraints, internal_force_map
from closedchain.control import computed_torque, ct_work
from closedchain.dynamics import forward_dynamics


@pytest.mark.parametrize("name", ["paper", "rolling-three-arm", "weld-two-arm"])
def test_perfect_model_torques_realise_the_command(system_of, name):
    system = system_of(name)
    m = system.model
    plant = m._replace(baumgarte=0.0)  # the controller assumes the ideal constraint
    rng = np.random.default_rng(11)
    for _ in range(5):
        z, zd = consistent_random_state(system, rng)
        u = rng.normal(scale=3.0, size=m.n_task)
        f_d = rng.uniform(10.0, 40.0, size=m.n_int)
        tau, lam_model, zdd_model = np.empty(m.nq), np.empty(m.nc), np.empty(m.nz)
        piv = computed_torque(system.model, z, zd, u, f_d, tau, lam_model, zdd_model, ct_work(m))
        assert piv > 1e-6
        zdd, lam = forward_dynamics(plant, z, zd, tau)
        # feeding the torques back: p_dd = u and f_int = f_d, to round-off of two 10-20 unknown solves
        np.testing.assert_allclose(m.task_P @ zdd, u, rtol=1e-9, atol=1e-9 * np.max(np.abs(u)))
        g, A, ad = np.empty(m.nc), np.empty((m.nc, m.nz)), np.empty(m.nc)
        constraints(m, z, zd, g, A, ad)
        C = np.empty((m.n_int, m.nc))
        internal_force_map(m, z, A, C)
        np.testing.assert_allclose(C @ lam, f_d, rtol=1e-9, atol=1e-9 * np.max(f_d))
        np.testing.assert_allclose(lam, lam_model, rtol=1e-9, atol=1e-8)


def test_hold_sets_the_error_floor(system_of):
    # docs/model.md §5: with a perfect model the 10 ms hold, not the model, limits accuracy
    slow = compute_metrics(run_system(system_of("paper")))
    fast = compute_metrics(run_system(system_of("paper", "simulation.dt_ctrl=0.001")))
    for key in ("x", "y"):
        assert slow["max_abs_error"][key] >= 5.0 * fast["max_abs_error"][key]
    # and the paper's lag error is "a few mm"
    assert 1e-3 < slow["max_abs_error"]["y"] < 1e-2


def test_half_model_is_worse_and_keeps_its_internal_force_close(system_of):
    perfect = compute_metrics(run_system(system_of("paper")))
    half = compute_metrics(run_system(system_of("paper-half-model")))
    assert half["max_abs_error"]["y"] > 10 * perfect["max_abs_error"]["y"]
    # the squeeze is set kinematically (null space of the grasp map), so F12 stays near 40 N either way
    assert perfect["max_abs_internal_force_error"] < 0.2
    assert half["max_abs_internal_force_error"] < 1.0
    # docs/model.md §2: the contact stays near mid-palm, d in [0.23, 0.29] m in every closed-loop run
    for run in (perfect, half):
        for lo, hi in run["contact_range"].values():
            assert 0.23 <= lo and hi <= 0.29


def test_perfect_model_torques_in_the_papers_task_space_formulation(system_of):
    # the same identity checked in the independent formulation (paper eqs. 6-8, recursive Newton-Euler)
    from closedchain.taskspace import task_space_dynamics

    system = system_of("paper")
    m = system.model
    rng = np.random.default_rng(5)
    for _ in range(5):
        z, zd = consistent_random_state(system, rng)
        u = rng.normal(scale=3.0, size=m.n_task)
        tau, lam, zdd = np.empty(m.nq), np.empty(m.nc), np.empty(m.nz)
        computed_torque(m, z, zd, u, np.array([40.0]), tau, lam, zdd, ct_work(m))
        ts = task_space_dynamics(m, z, zd, tau)
        np.testing.assert_allclose(ts.pdd, u, rtol=1e-9, atol=1e-9 * np.max(np.abs(u)))
        C1, C2 = (z[m.nq : m.nq + 2] - m.obj_radius * m.palm_sigma[a]
                  * np.array([-np.sin(z[3 * a : 3 * a + 3].sum()), np.cos(z[3 * a : 3 * a + 3].sum())]) for a in (0, 1))
        e12 = (C2 - C1) / np.linalg.norm(C2 - C1)
        assert ts.lam[0:2] @ e12 == pytest.approx(40.0, rel=1e-9)


def test_explicit_estimated_parameters(system_of):
    system = system_of(
        "paper",
        "controller.estimate.object_mass=0.2",
        "controller.estimate.link_mass=[[1.0, 1.0, 0.25], [2.0, 1.5, 0.5]]",
        "controller.estimate.joint_damping=[[0.1, 0.1, 0.1], [0.0, 0.0, 0.0]]",
    )
    est = system.est_model
    assert est.obj_mass == 0.2 and system.model.obj_mass == 0.3
    np.testing.assert_array_equal(est.link_mass, [1.0, 1.0, 0.25, 2.0, 1.5, 0.5])
    np.testing.assert_array_equal(est.joint_damping[:3], 0.1)
    np.testing.assert_array_equal(system.model.joint_damping, 0.0)
    # arm 2's model is exact, arm 1's and the object's are not: tracking is worse than the perfect model
    perfect = compute_metrics(run_system(system_of("paper", "simulation.duration=0.5")))
    wrong = compute_metrics(run_system(system_of(
        "paper", "simulation.duration=0.5", "controller.estimate.object_mass=0.2",
        "controller.estimate.link_mass=[[1.0, 1.0, 0.25], [2.0, 1.5, 0.5]]")))
    assert wrong["max_abs_error"]["y"] > 2 * perfect["max_abs_error"]["y"]


def test_unmodelled_joint_friction_degrades_tracking(system_of):
    # viscous friction of 20 N m s/rad in every plant joint; by default the controller's model knows it
    damped = [f"arms[{a}].links[{k}].damping=20.0" for a in (0, 1) for k in (0, 1, 2)]
    known = compute_metrics(run_system(system_of("weld-two-arm", "simulation.duration=1.0", *damped)))
    unknown = compute_metrics(run_system(system_of(
        "weld-two-arm", "simulation.duration=1.0", *damped,
        "controller.estimate.joint_damping=[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]")))
    for key in ("x", "y", "psi"):
        assert unknown["max_abs_error"][key] > 3 * known["max_abs_error"][key]


def _max_position_error(system_of, *sets):
    return compute_metrics(run_system(system_of("paper", "simulation.duration=1.0", *sets)))["max_position_error"]


def test_hold_aware_law_is_second_order_in_the_hold(system_of):
    """Halving the hold cuts the hold-aware law's error about 4x (second order); the paper's law's about 2x."""
    mid = ("controller.hold='midpoint'",)
    plain = [_max_position_error(system_of, f"simulation.dt_ctrl={dt}") for dt in (0.01, 0.005)]
    aware = [_max_position_error(system_of, f"simulation.dt_ctrl={dt}", *mid) for dt in (0.01, 0.005)]
    assert 1.6 < plain[0] / plain[1] < 2.4
    assert aware[0] / aware[1] > 3.5
    # with a perfect model at the paper's 10 ms hold: the 0.2 mm (seen: 0.068 mm), the plain law 4.5 mm
    assert aware[0] < 0.2e-3 and plain[0] > 10 * aware[0]


def test_hold_aware_law_tends_to_the_papers_as_the_hold_shrinks(system_of):
    """The two forms differ by the hold's first-order effect: their torques agree as dt_ctrl -> h."""
    def gap(dt):
        sets = ("simulation.duration=0.3", f"simulation.dt_ctrl={dt}")
        a = run_system(system_of("paper", *sets)).tau_history
        b = run_system(system_of("paper", *sets, "controller.hold='midpoint'")).tau_history
        return np.max(np.abs(a - b)) / np.max(np.abs(a))

    assert gap(0.001) < 0.2 * gap(0.01)


def test_hold_aware_iterations_refine_the_midpoint_prediction(system_of):
    errors = [_max_position_error(system_of, "controller.hold='midpoint'", f"controller.hold_iterations={n}")
              for n in (1, 2)]
    assert errors[1] < 0.5 * errors[0]


def _ilc_trials(system_of, name, n, *sets):
    from closedchain import build_controller, run_trials

    system = system_of(name, "controller.type='computed_torque_ilc'", "controller.hold='midpoint'", *sets)
    return run_trials(system, build_controller(system), n)


def test_ilc_error_falls_from_trial_to_trial_on_the_paper_motion(system_of):
    """The half model's repeating error is learned away: RMS errors fall at every trial (seen: x from 70 mm to
    0.13 mm, y from 144 mm to 0.04 mm in 10 trials), and the grasp holds once the table has learned."""
    learned = _ilc_trials(system_of, "paper-half-model", 10)
    for axis in ("x", "y"):
        rms = [m["rms_error"][axis] for m in learned.metrics]
        assert all(b < a for a, b in zip(rms, rms[1:])), rms
        assert rms[-1] < 3e-3 * rms[0]
    assert all(m["contact_held"] for m in learned.metrics[4:])
    assert learned.metrics[-1]["max_position_error"] < 1e-3


def test_ilc_meets_the_half_model_targets_and_an_averaging_force_sensor_centres_each_hold(system_of):
    """At the 10 ms hold, in 10 trials: position within 0.3 mm and F12 within 0.1 N of 40 N at every plant step
    (seen: 0.250 / 0.112 mm, 0.092 N). The force still drifts over each hold under the held torque; a sensor
    averaged over the hold lets the table centre the drift instead of zeroing its end (seen: the largest
    interval-mean error 0.051 -> 0.005 N, the largest error 0.092 -> 0.046 N)."""
    sample = _ilc_trials(system_of, "paper-half-model", 10).metrics[-1]
    mean = _ilc_trials(system_of, "paper-half-model", 10, "sensing.force_average=true").metrics[-1]
    assert sample["contact_held"] and mean["contact_held"]
    assert max(sample["max_abs_error"]["x"], sample["max_abs_error"]["y"]) < 0.3e-3
    assert sample["max_abs_internal_force_error"] < 0.1
    key = "max_abs_internal_force_error_interval"
    assert mean[key] < 0.3 * sample[key]
    assert mean["max_abs_internal_force_error"] < 0.7 * sample["max_abs_internal_force_error"]


def test_ilc_with_a_perfect_model_learns_almost_nothing_and_costs_nothing(system_of):
    sets = ("simulation.duration=1.0",)
    learned = _ilc_trials(system_of, "paper", 3, *sets)
    plain = compute_metrics(run_system(system_of("paper", "controller.hold='midpoint'", *sets)))
    table = learned.results[-1].ctrl_state.ff
    tau = learned.results[-1].tau_history
    assert np.max(np.abs(table)) < 0.01 * np.max(np.abs(tau))
    assert learned.metrics[-1]["max_position_error"] < 1.05 * plain["max_position_error"]


def test_ilc_run_folder_reloads_the_table_it_started_from(system_of, tmp_path):
    from closedchain import load_run
    from closedchain.output import write_run

    learned = _ilc_trials(system_of, "paper-half-model", 2, "simulation.duration=0.3")
    system = system_of("paper-half-model", "controller.type='computed_torque_ilc'", "controller.hold='midpoint'",
                       "simulation.duration=0.3")
    write_run(learned.results[1], system, tmp_path / "t2", figures=False, controller=learned.controllers[1])
    assert {"ilc_feedforward_initial.npz", "ilc_feedforward.npz"} <= {p.name for p in (tmp_path / "t2").iterdir()}
    # the folder's scenario.toml starts from the saved table: running it again repeats trial 2 exactly
    again = load_run(tmp_path / "t2").system
    from closedchain import build_controller

    rerun = run_system(again, controller=build_controller(again))
    np.testing.assert_array_equal(rerun.rec.z, learned.results[1].rec.z)


def test_internal_force_pi_loop_corrects_the_models_force_error_and_regulates_what_it_measures(system_of):
    sets = ("controller.est_scale=0.7", "simulation.duration=1.0")
    open_loop = compute_metrics(run_system(system_of("paper", *sets)))
    pi = ("controller.force_kp=0.5", "controller.force_ki=50")
    closed = compute_metrics(run_system(system_of("paper", *sets, *pi)))
    key = "max_abs_internal_force_error_interval"
    assert closed[key] < open_loop[key] / 3  # seen: 0.26 N -> 0.062 N over 2 s
    # the motion is the law's business, not the force loop's
    assert closed["max_position_error"] == pytest.approx(open_loop["max_position_error"], rel=1e-3)
    # a biased sensor: the loop holds the measured force, so the true one is off by the bias's share of F12
    biased = compute_metrics(run_system(system_of("paper", *sets, *pi, "sensing.force_bias=1.0")))
    assert biased[key] > 0.5 and biased[key] > 5 * closed[key]


@pytest.mark.parametrize("extra", [(), ("controller.nn.train=false",), ("controller.nn.training_error='motion'",)])
def test_the_force_loop_reads_the_sensor_inside_every_controller_built_on_computed_torque(system_of, extra):
    """The network's own use of the force sensor must not decide whether its computed-torque part gets one:
    a force loop reading zeros would command about f_d + Ki f_d t (seen: 997 N off with the net frozen)."""
    from closedchain import build_controller

    sets = ("simulation.duration=0.5", "controller.force_kp=0.5", "controller.force_ki=50", *extra)
    system = system_of("paper-nn", *sets)
    assert build_controller(system).settings.force_sensor and build_controller(system).frozen().settings.force_sensor
    assert compute_metrics(run_system(system))["max_abs_internal_force_error"] < 1.0


@pytest.mark.parametrize("iterations", [1, 2, 3])
def test_hold_aware_step_is_the_law_solved_at_its_predicted_states(system_of, iterations):
    """The hold-aware step solves only the accelerations of every pass but the last; that gives the bits of the
    full law solved at the sample and at each predicted mid-interval state (composed here from the law itself)."""
    from closedchain.control import build_controller
    from closedchain.control.computed_torque import task_command
    from closedchain.control.hold_aware import predict_midpoint

    system = system_of("paper-half-model", "controller.hold='midpoint'", f"controller.hold_iterations={iterations}")
    ctrl = build_controller(system)
    st, est, dt = ctrl.settings, ctrl.settings.est, ctrl.settings.dt
    rng = np.random.default_rng(7)
    z, zd = consistent_random_state(system, rng)
    lam = np.zeros(est.nc)
    k, t = 3, 3 * dt
    state = ctrl.init()
    tau = np.zeros(est.nq)
    ctrl.step_kernel(st, state, k, t, z, zd, lam, tau)

    tr, w = st.traj, ct_work(est)
    u, desired = np.zeros(est.n_task), np.zeros((3, est.n_task))
    tau_ref, lam_ref, zdd = np.zeros(est.nq), np.zeros(est.nc), np.zeros(est.nz)
    task_command(est, tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, st.kp, st.kd, t, z, zd, u, desired)
    computed_torque(est, z, zd, u, st.f_d, tau_ref, lam_ref, zdd, w)
    z_m, zd_m = np.zeros(est.nz), np.zeros(est.nz)
    for _ in range(iterations):
        predict_midpoint(z, zd, zdd, dt, z_m, zd_m)
        task_command(est, tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, st.kp, st.kd, t + 0.5 * dt, z_m, zd_m, u,
                     desired)
        computed_torque(est, z_m, zd_m, u, st.f_d, tau_ref, lam_ref, zdd, w)
    np.testing.assert_array_equal(tau, tau_ref)
    np.testing.assert_array_equal(state.lam, lam_ref)


@pytest.mark.parametrize("hold", ["sample", "midpoint"])
def test_the_training_signals_linear_part_is_the_law_at_the_last_sample(system_of, hold):
    """A learner's linear part G^(z_{k-1}) [v; e] comes from the factors the law kept at z_{k-1}: the bits of
    computed_torque_linear solved afresh there."""
    from closedchain.control import build_controller, computed_torque_linear
    from closedchain.control.computed_torque import linear_at_last_sample

    system = system_of("paper-half-model", "controller.type='computed_torque_nn'", f"controller.hold={hold!r}")
    ctrl = build_controller(system)
    est = ctrl.settings.ct.est
    rng = np.random.default_rng(11)
    z, zd = consistent_random_state(system, rng)
    state = ctrl.init()
    ctrl.step_kernel(ctrl.settings, state, 0, 0.0, z, zd, np.zeros(est.nc), np.zeros(est.nq))
    v, e = rng.normal(size=est.n_task), rng.normal(size=est.n_int)
    kept = np.zeros(est.nq)
    linear_at_last_sample(est, v, e, kept, state.ct.work)
    fresh = np.zeros(est.nq)
    computed_torque_linear(est, z, v, e, fresh, ct_work(est))
    np.testing.assert_array_equal(kept, fresh)
