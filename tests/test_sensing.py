"""Sensing and actuation as scenario options: noise, quantisation, sensor bias, a one-sample delay, torque limits."""

from __future__ import annotations

import numpy as np

from closedchain import compute_metrics, replay, run_system
from closedchain.loop import sense

SHORT = "simulation.duration=0.5"


def test_off_by_default_and_exact(system_of):
    s = system_of("paper", SHORT).sensing
    assert s.z_noise.shape[0] == 0 and s.lam_noise.shape[0] == 0 and not s.delay and np.all(np.isinf(s.tau_limit))


def test_measurement_noise_has_the_asked_spread_and_repeats_with_its_seed(system_of):
    sets = (SHORT, "sensing.joint_noise=2e-3", "sensing.object_rate_noise=0.01", "sensing.force_noise=0.5",
            "sensing.force_bias=0.25")
    sn = system_of("paper", *sets).sensing
    m = system_of("paper", SHORT).model
    nq = m.nq
    assert abs(np.std(sn.z_noise[:, :nq]) / 2e-3 - 1) < 0.1 and np.all(sn.z_noise[:, nq:] == 0)
    assert abs(np.std(sn.zd_noise[:, nq : nq + 2]) / 0.01 - 1) < 0.15
    z, zd, lam = np.ones(m.nz), np.zeros(m.nz), np.full(m.nc, 40.0)
    z_m, zd_m, lam_m = np.empty(m.nz), np.empty(m.nz), np.empty(m.nc)
    sense(sn, 3, z, zd, lam, z_m, zd_m, lam_m)
    np.testing.assert_array_equal(z_m, z + sn.z_noise[3])
    np.testing.assert_array_equal(lam_m, lam + sn.lam_noise[3] + 0.25)
    again = system_of("paper", *sets).sensing
    other = system_of("paper", *sets, "sensing.seed=1").sensing
    np.testing.assert_array_equal(again.z_noise, sn.z_noise)
    assert not np.array_equal(other.z_noise, sn.z_noise)


def test_encoders_quantise_joint_angles_only(system_of):
    sn = system_of("paper", SHORT, "sensing.joint_resolution=0.01").sensing
    m = system_of("paper", SHORT).model
    z = np.linspace(0.1234, 0.5678, m.nz)
    z_m, zd_m, lam_m = np.empty(m.nz), np.empty(m.nz), np.empty(m.nc)
    sense(sn, 0, z, np.zeros(m.nz), np.zeros(m.nc), z_m, zd_m, lam_m)
    np.testing.assert_allclose(z_m[: m.nq], np.round(z[: m.nq] / 0.01) * 0.01, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(z_m[m.nq :], z[m.nq :])


def test_a_delay_costs_tracking_and_the_records_hold_the_applied_torques(system_of):
    exact = run_system(system_of("paper", SHORT))
    late = run_system(system_of("paper", SHORT, "sensing.delay=true"))
    assert compute_metrics(late)["max_position_error"] > 2 * compute_metrics(exact)["max_position_error"]
    # the recorded torques are the applied ones: replayed open loop, they give the delayed run again
    again = replay(system_of("paper", SHORT, "sensing.delay=true"), late.tau_history)
    np.testing.assert_array_equal(again.rec.z, late.rec.z)


def test_torque_limits_clip_every_applied_torque(system_of):
    free = run_system(system_of("paper", SHORT))
    peak = np.max(np.abs(free.rec.tau), axis=0)
    limited = run_system(system_of("paper", SHORT, f"sensing.torque_limit={(0.9 * peak).tolist()!r}"))
    assert np.all(np.abs(limited.rec.tau) <= 0.9 * peak + 1e-12)
    assert np.any(np.isclose(np.abs(limited.rec.tau), 0.9 * peak, rtol=0, atol=1e-12))
    # a limit above what the run needs changes nothing
    loose = run_system(system_of("paper", SHORT, f"sensing.torque_limit={(2 * peak).tolist()!r}"))
    np.testing.assert_array_equal(loose.rec.z, free.rec.z)


def test_noise_and_delay_run_on_mujoco_too(system_of):
    sets = ("simulation.duration=0.1", "sensing.joint_noise=1e-4", "sensing.delay=true", "simulation.plant='mujoco'")
    result = run_system(system_of("paper", *sets))
    assert result.completed and compute_metrics(result)["contact_held"]


class _Watching:
    """A compiled controller seen through the Python protocol, keeping every force-sensor reading it gets."""

    def __init__(self, inner):
        self.inner, self.uses_force_sensor, self.seen = inner, inner.uses_force_sensor, []

    def init(self):
        return self.inner.init()

    def step(self, state, meas):
        self.seen.append(meas.lam_prev.copy())
        return self.inner.step(state, meas)


def test_an_averaging_force_sensor_reports_the_trapezoidal_mean_of_the_interval(system_of):
    from closedchain import build_controller
    from closedchain.plants.factory import make_plant

    system = system_of("paper", SHORT, "controller.force_kp=0.5", "controller.force_ki=50",
                       "sensing.force_average=true")
    watching = _Watching(build_controller(system))
    result = run_system(system, controller=watching)
    plant, n = make_plant(system), system.settings.steps_per_ctrl
    for k in (1, 17, system.settings.n_ctrl - 1):
        rows = result.rec.lam[(k - 1) * n : k * n]  # at the start of each plant step of interval k - 1
        end = plant.contact_forces(result.rec.z[k * n], result.rec.zd[k * n], result.rec.tau[k * n - 1])
        mean = (0.5 * (rows[0] + end) + rows[1:].sum(axis=0)) / n
        np.testing.assert_allclose(watching.seen[k], mean, rtol=1e-13, atol=1e-12)
        # the forces move over the hold, so the mean is not the reading at the sample
        assert np.max(np.abs(mean - end)) > 1e-4
