"""Sensing and actuation of spatial scenarios (``[sensing]``): noise on the joints, the object's pose and twist and
the weld wrenches, encoder quantisation, a force-sensor bias, a one-sample delay and torque limits.

The attitude's noise is a small random rotation: the measured attitude is exp([r]x) R with r a rotation vector of the
configured spread per world axis, so the measured quaternion stays a unit one.
"""

from __future__ import annotations

import numpy as np
import pytest

from closedchain import compile_scenario, load_scenario
from closedchain.spatial.chain import pose_of
from closedchain.spatial.control import rotation_error, spatial_ct_state, step
from closedchain.spatial.controllers import simulate_system
from closedchain.spatial.run import spatial_sense

SHORT = "simulation.duration=0.3"


def _system(*overrides: str, name: str = "spatial-two-arm"):
    return compile_scenario(load_scenario(name, list(overrides)))


def test_off_by_default_and_exact():
    s = _system(SHORT).sensing
    assert s.z_noise.shape[0] == 0 and s.zd_noise.shape[0] == 0 and s.lam_noise.shape[0] == 0
    assert not s.delay and np.all(np.isinf(s.tau_limit)) and not np.any(s.z_step) and not np.any(s.lam_bias)


NOISE = {"joint_noise": 2e-3, "joint_rate_noise": 0.05, "object_noise": 1e-3, "object_angle_noise": 5e-3,
         "object_rate_noise": 0.01, "object_angle_rate_noise": 0.02, "force_noise": 0.5}
BIAS = 0.25


def test_measured_minus_true_has_the_configured_spread_and_the_quaternion_stays_unit():
    sets = ["simulation.duration=2.0", *(f"sensing.{k}={v!r}" for k, v in NOISE.items()), f"sensing.force_bias={BIAS}"]
    system = _system(*sets)
    sn, chain = system.sensing, system.chain
    nq = chain.nq
    rng = np.random.default_rng(7)
    # a general true state: the start configuration, random rates and wrenches (nothing zero, nothing symmetric)
    x, nu, lam = system.x0.copy(), rng.normal(size=chain.nv), rng.normal(scale=30.0, size=chain.nc)
    _, R = pose_of(chain, x)
    rows = sn.z_noise.shape[0]
    assert rows == system.settings.n_ctrl + 1  # a row for each sample and one for the sample after the last interval
    dq, dp, dr, dqd, dv, dw, dlam, norm = [], [], [], [], [], [], [], []
    x_m, nu_m, lam_m = np.empty(chain.nx), np.empty(chain.nv), np.empty(chain.nc)
    for k in range(rows):
        spatial_sense(sn, k, x, nu, lam, x_m, nu_m, lam_m)
        _, R_m = pose_of(chain, x_m)
        dq.append(x_m[:nq] - x[:nq])
        dp.append(x_m[nq : nq + 3] - x[nq : nq + 3])
        dr.append(rotation_error(np.ascontiguousarray(R_m), np.ascontiguousarray(R)))
        norm.append(np.linalg.norm(x_m[nq + 3 :]))
        dqd.append(nu_m[:nq] - nu[:nq])
        dv.append(nu_m[nq : nq + 3] - nu[nq : nq + 3])
        dw.append(nu_m[nq + 3 :] - nu[nq + 3 :])
        dlam.append(lam_m - lam - BIAS)
    # 201 samples x 3 to 24 coordinates: the sample spread is within 10 % of the true one (over 3 of its standard
    # errors, 1/sqrt(2 n) <= 2.9 %)
    for what, values, std in (("joints", dq, NOISE["joint_noise"]), ("position", dp, NOISE["object_noise"]),
                              ("attitude", dr, NOISE["object_angle_noise"]), ("joint rates", dqd,
                              NOISE["joint_rate_noise"]), ("velocity", dv, NOISE["object_rate_noise"]),
                              ("angular velocity", dw, NOISE["object_angle_rate_noise"]),
                              ("weld wrenches", dlam, NOISE["force_noise"])):
        values = np.asarray(values)
        assert abs(np.std(values) / std - 1.0) < 0.1, what
        assert abs(np.mean(values)) < 4.0 * std / np.sqrt(values.size), what  # zero mean: the bias alone is offset
        for axis in range(values.shape[1]):  # each axis has the spread (not one axis taking all of it)
            assert abs(np.std(values[:, axis]) / std - 1.0) < 0.3, (what, axis)
    np.testing.assert_allclose(norm, 1.0, rtol=0, atol=4e-16)  # a unit quaternion to rounding
    # the attitude noise is independent of the position noise drawn in the same rows
    assert abs(np.corrcoef(np.asarray(dp).ravel(), np.asarray(dr).ravel())[0, 1]) < 0.15
    # the seed draws the noise: the same seed the same noise, another seed other noise
    again, other = _system(*sets).sensing, _system(*sets, "sensing.seed=1").sensing
    np.testing.assert_array_equal(again.z_noise, sn.z_noise)
    assert not np.array_equal(other.z_noise, sn.z_noise)


def test_encoders_quantise_joint_angles_only():
    system = _system(SHORT, "sensing.joint_resolution=0.01")
    chain = system.chain
    nq = chain.nq
    x = system.x0 + np.r_[np.linspace(0.0123, 0.0567, nq), np.zeros(7)]
    x_m, nu_m, lam_m = np.empty(chain.nx), np.empty(chain.nv), np.empty(chain.nc)
    nu, lam = np.linspace(-1.0, 1.3, chain.nv), np.linspace(-5.0, 7.0, chain.nc)
    spatial_sense(system.sensing, 3, x, nu, lam, x_m, nu_m, lam_m)
    np.testing.assert_allclose(x_m[:nq], np.round(x[:nq] / 0.01) * 0.01, rtol=0, atol=1e-15)
    assert np.max(np.abs(x_m[:nq] - x[:nq])) > 1e-3  # the steps really moved the readings
    np.testing.assert_array_equal(x_m[nq:], x[nq:])
    np.testing.assert_array_equal(nu_m, nu)
    np.testing.assert_array_equal(lam_m, lam)


def _commands(system, result) -> np.ndarray:
    """(n_ctrl, nq) the law's torque at each sample, computed by hand from the true state the run recorded there."""
    law, n = system.controller, system.settings.steps_per_ctrl
    state = spatial_ct_state(law)
    out = np.zeros((system.settings.n_ctrl, system.chain.nq))
    for k in range(system.settings.n_ctrl):
        step(law, state, k, (k * n) * system.settings.h, result.rec.z[k * n], result.rec.zd[k * n],
             np.zeros(system.chain.nc), out[k])
    return out


def test_a_delay_applies_each_torque_one_sample_late():
    n = _system(SHORT).settings.steps_per_ctrl
    runs = {}
    for delay in (False, True):
        system = _system(SHORT, f"sensing.delay={str(delay).lower()}")
        result, _ = simulate_system(system, stride=1)
        applied = result.rec.tau[::n]  # the torque held over each interval
        commands = _commands(system, result)
        # hand-shifted: at interval k the command of sample k - 1 (at k = 0 the first command); the same kernel on
        # the same numbers, so only the compiler's choices could separate them
        expected = np.vstack([commands[:1], commands[:-1]]) if delay else commands
        np.testing.assert_allclose(applied, expected, rtol=1e-13, atol=1e-12)
        assert np.max(np.abs(np.diff(commands, axis=0))) > 1e-2  # the commands change from sample to sample
        runs[delay] = result.metrics()
    assert runs[True]["contact_held"]
    assert runs[True]["max_position_error"] > 1.5 * runs[False]["max_position_error"]  # late torques track worse


def test_torque_limits_clip_every_applied_torque():
    free, _ = simulate_system(_system(SHORT))
    peak = np.max(np.abs(free.rec.tau), axis=0)
    limited, _ = simulate_system(_system(SHORT, f"sensing.torque_limit={(0.9 * peak).tolist()!r}"))
    assert np.all(np.abs(limited.rec.tau) <= 0.9 * peak + 1e-12)
    assert np.any(np.isclose(np.abs(limited.rec.tau), 0.9 * peak, rtol=0, atol=1e-12))
    # a limit above what the run needs changes nothing
    loose, _ = simulate_system(_system(SHORT, f"sensing.torque_limit={(2 * peak).tolist()!r}"))
    np.testing.assert_array_equal(loose.rec.z, free.rec.z)


def test_a_wrong_number_of_torque_limits_is_refused_by_name():
    from closedchain.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="sensing.torque_limit: needs 12"):
        _system(SHORT, "sensing.torque_limit=[1.0, 2.0]")


SENSING = ("sensing.joint_noise=1e-4", "sensing.joint_resolution=1e-5", "sensing.object_noise=1e-4",
           "sensing.object_angle_noise=1e-4", "sensing.object_rate_noise=1e-3", "sensing.object_angle_rate_noise=1e-3",
           "sensing.force_noise=0.2", "sensing.force_bias=0.1", "sensing.delay=true")


@pytest.mark.parametrize("controller", ["spatial_computed_torque", "spatial_computed_torque_nn"])
def test_every_spatial_controller_runs_with_sensing_and_a_run_reruns_bit_for_bit(controller):
    kind = f"controller.type='{controller}'"
    exact, _ = simulate_system(_system(SHORT, kind))
    noisy, _ = simulate_system(_system(SHORT, kind, *SENSING))
    again, _ = simulate_system(_system(SHORT, kind, *SENSING))
    np.testing.assert_array_equal(again.rec.z, noisy.rec.z)
    np.testing.assert_array_equal(again.rec.tau, noisy.rec.tau)
    m = noisy.metrics()
    assert noisy.completed and m["contact_held"]
    assert not np.array_equal(noisy.rec.tau, exact.rec.tau)
    # the true state stays a state: unit quaternions in every kept row (only the measurement is noisy)
    q = noisy.rec.z[:, noisy.plant.nq + 3 :]
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=0, atol=1e-12)


def test_the_python_level_loop_measures_through_the_spatial_stage_on_mujoco():
    pytest.importorskip("mujoco")
    from closedchain.compare import spatial_mujoco_plant

    sets = ("simulation.duration=0.1", "sensing.object_angle_noise=1e-3", "sensing.joint_noise=1e-4",
            "sensing.delay=true")
    exact_system, system = _system(sets[0]), _system(*sets)
    exact, _ = simulate_system(exact_system, plant=spatial_mujoco_plant(exact_system))
    noisy, _ = simulate_system(system, plant=spatial_mujoco_plant(system))
    assert noisy.completed and noisy.metrics()["contact_held"]
    # the noise reached the controller: its torques differ from the exact run's from the first sample on
    assert np.max(np.abs(noisy.rec.tau[0] - exact.rec.tau[0])) > 1e-3
    # a 1 mrad attitude noise through K_p = 400 1/s^2 moves the command by a bounded amount: the run stays near the
    # exact one (a quaternion not kept unit would turn the measured attitude by far more)
    assert noisy.metrics()["max_orientation_error"] < 10 * max(exact.metrics()["max_orientation_error"], 1e-3)
