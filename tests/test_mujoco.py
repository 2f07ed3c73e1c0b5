"""MuJoCo as an independent engine: the exported model, plant against plant, real slip."""

from __future__ import annotations

import csv
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, compute_metrics, load_scenario, replay, run_system
from closedchain.cli import app
from closedchain.compare import STUDY_COLUMNS, STUDY_SUBSTEPS, STUDY_TIME_CONSTANTS, friction_prediction, plant_study
from closedchain.contact import grasp_points
from closedchain.kinematics import mass_and_bias
from closedchain.plants.mjcf import export_mjcf, joint_names

runner = CliRunner()

WELD_PASSIVE = (
    "gravity.magnitude=0.0",
    "controller.type='zero_torque'",
    "trajectory.type='hold'",
    "simulation.duration=1.0",
    "simulation.start='velocity'",
    "simulation.initial_task_velocity=[0.1, -0.05, 0.2]",
)


def _mj(system):
    model = mujoco.MjModel.from_xml_string(export_mjcf(system))
    return model, mujoco.MjData(model)


@pytest.mark.parametrize("name", ["paper", "weld-two-arm", "rolling-three-arm"])
def test_exported_joints_map_one_to_one(system_of, name):
    system = system_of(name)
    model, data = _mj(system)
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt)]
    assert names == joint_names(system)
    assert names[:2] == ["arm1_joint1", "arm1_joint2"] and names[-3:] == ["object_x", "object_y", "object_rot"]
    data.qpos[:] = system.z0
    mujoco.mj_kinematics(model, data)
    nq = system.model.nq
    np.testing.assert_allclose(data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object"), :2],
                               system.z0[nq : nq + 2], atol=1e-15)
    # every weld grasp point and every palm contact point coincide in both models at the start pose
    pts = np.empty((system.model.n_arms, 2))
    grasp_points(system.model, system.z0, pts)
    for a in range(system.model.n_arms):
        nl = int(system.model.arm_nl[a])
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"arm{a + 1}_link{nl}")
        R = data.xmat[body].reshape(3, 3)
        local = R.T @ (np.array([*pts[a], 0.0]) - data.xpos[body])
        if system.model.grasp_type[a] == 0:
            assert abs(local[1]) < 1e-12  # the contact lies on the palm face (the link's centre line)
        else:
            np.testing.assert_allclose(local[:2], system.model.weld_tip[a], atol=1e-12)


def test_mass_matrix_and_bias_match_at_random_configurations():
    rng = np.random.default_rng(8)
    for name in ("paper", "weld-two-arm", "rolling-three-arm"):
        system = compile_scenario(load_scenario(name, ["arms[0].links[1].damping=0.7", "arms[0].links[1].com_lateral=0.05"]))
        model, data = _mj(system)
        m = system.model
        for _ in range(5):
            z = rng.uniform(-np.pi, np.pi, size=m.nz)
            zd = rng.normal(size=m.nz)
            data.qpos[:] = z
            data.qvel[:] = zd
            mujoco.mj_forward(model, data)
            M_mj = np.zeros((m.nz, m.nz))
            mujoco.mj_fullM(model, data, M_mj)
            M = np.empty((m.nz, m.nz))
            hv = np.empty(m.nz)
            mass_and_bias(m, z, zd, M, hv)
            # two exact computations of the same rigid-body terms: round-off of O(10) sums
            np.testing.assert_allclose(M_mj, M, rtol=0, atol=1e-12)
            # MuJoCo keeps joint damping out of qfrc_bias (it is a passive force, with the opposite sign)
            np.testing.assert_allclose(data.qfrc_bias - data.qfrc_passive, hv, rtol=0, atol=1e-12)


def test_weld_passive_motion_agrees(system_of):
    ours = run_system(system_of("weld-two-arm", *WELD_PASSIVE))
    theirs = run_system(system_of("weld-two-arm", *WELD_PASSIVE, "simulation.plant='mujoco'"))
    nq = ours.model.nq
    # with solref 0.2 ms and solimp 0.9999 the welds give ~1e-10 m here
    assert np.max(np.abs(theirs.rec.z[:, nq : nq + 2] - ours.rec.z[:, nq : nq + 2])) < 1e-5
    assert np.nanmax(theirs.rec.res[:, 0]) < 1e-6  # grasp error of the soft welds


def test_rolling_open_loop_replay_agrees_within_contact_softness(system_of):
    sets = ("simulation.duration=0.2", "contact.mu=1.0")
    ours = run_system(system_of("paper", *sets))
    theirs = replay(system_of("paper", *sets, "simulation.plant='mujoco'"), ours.tau_history)
    nq = ours.model.nq
    diff = np.max(np.abs(theirs.rec.z[:, nq : nq + 2] - ours.rec.z[:, nq : nq + 2]))
    # MuJoCo's contacts creep along the palms at (Jdot qdot)_t / b (docs/mujoco.md); with solref 0.2 ms that
    # moves the object by a few 1e-5 m over 0.2 s. Bound: 1e-3 m.
    assert diff < 1e-3
    assert np.nanmax(theirs.rec.contact[:, :, 0]) > 30.0  # the palms really squeeze the disc


def test_too_little_friction_slips_in_mujoco_and_is_flagged_in_ours(system_of):
    sets = ("simulation.duration=0.5", "contact.mu=0.01")
    ours = compute_metrics(run_system(system_of("paper", *sets)))
    assert "friction_cone" in {ev["kind"] for ev in ours["events"]}
    theirs = run_system(system_of("paper", *sets, "simulation.plant='mujoco'"))
    m = compute_metrics(theirs)
    # with mu = 0.01 friction carries at most 0.8 N of the 2.9 N weight: the disc slides down the palms
    assert max(m["slip_distance"].values()) > 0.01
    assert m["max_abs_error"]["y"] > 0.02


def test_export_mjcf_cli(tmp_path):
    result = runner.invoke(app, ["export-mjcf", "paper"])
    assert result.exit_code == 0
    root = ET.fromstring(result.stdout)
    assert root.find("option").get("integrator") == "RK4"
    out = tmp_path / "paper.xml"
    assert runner.invoke(app, ["export-mjcf", "weld-two-arm", "-o", str(out)]).exit_code == 0
    model = mujoco.MjModel.from_xml_path(str(out))
    assert model.neq == 2 and model.nq == 9


@pytest.mark.slow
def test_run_and_compare_on_mujoco_cli(tmp_path):
    out = tmp_path / "mj"
    result = runner.invoke(app, ["run", "paper-nn", "--plant", "mujoco", "--set", "simulation.duration=0.2", "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    names = (out / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert "slip_1" in names and "N_2" in names
    # the run, read back from its folder, knows its plant, and its figures say which it was
    from closedchain import load_run
    from closedchain.figures import plot_contact_forces

    run = load_run(out)
    assert run.result.plant == "mujoco"
    metrics = run.metrics  # the interval-averaged internal-force error is there on this plant too
    assert 0.0 <= metrics["max_abs_internal_force_error_interval"] <= metrics["max_abs_internal_force_error"]
    fig = plot_contact_forces(run.result)
    titles = [ax.get_title(loc="left") for ax in fig.axes]
    assert "(MuJoCo plant)" in fig.get_suptitle()
    assert not any("checked, not enforced" in t for t in titles) and any("enforced by MuJoCo" in t for t in titles)
    cmp_dir = tmp_path / "cmp"
    result = runner.invoke(app, ["compare-plants", "paper", "--set", "simulation.duration=0.2", "-o", str(cmp_dir), "-q"])
    assert result.exit_code == 0, result.output
    for name in ("comparison.json", "comparison.png", "model.xml", "rigid/metrics.json", "mujoco/metrics.json",
                 "mujoco-replay/metrics.json"):
        assert (cmp_dir / name).exists(), name
    assert "open loop" in result.stdout and "closed loop" in result.stdout


def test_unknown_plant_is_refused(tmp_path):
    result = runner.invoke(app, ["run", "paper", "--plant", "bullet", "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "rigid and mujoco" in result.output


@pytest.mark.parametrize("name", ["paper", "paper-nn", "paper-passive", "weld-two-arm", "rolling-three-arm"])
def test_every_builtin_runs_on_mujoco(system_of, name):
    result = run_system(system_of(name, "simulation.duration=0.1", "simulation.plant='mujoco'"))
    assert result.completed and np.all(np.isfinite(result.rec.z))
    if name != "paper-passive":
        # the same controllers hold the object on MuJoCo's soft contacts and welds within a few cm in 0.1 s
        assert max(compute_metrics(result)["max_abs_error"].values()) < 0.05


def test_perfect_model_paper_agrees_on_both_plants(system_of):
    """The issue's targets on 0.5 s of the perfect-model paper run: the two plants agree where both models hold."""
    sets = ("simulation.duration=0.5",)
    ours = run_system(system_of("paper", *sets))
    theirs = run_system(system_of("paper", *sets, "simulation.plant='mujoco'"))
    a, b = compute_metrics(ours), compute_metrics(theirs)
    for axis in ("x", "y"):
        assert abs(b["max_abs_error"][axis] - a["max_abs_error"][axis]) < 0.5e-3
    assert np.max(np.abs(theirs.e[:, :2] - ours.e[:, :2])) < 0.5e-3
    # F12 averaged over each 10 ms control interval: within 1 N of f_d, RMS <= 0.5 N
    assert b["max_abs_internal_force_error_interval"] < 1.0
    f12 = theirs.rec.f_int[:, 0].reshape(-1, theirs.settings.steps_per_ctrl).mean(axis=1)
    assert np.sqrt(np.mean((f12 - 40.0) ** 2)) < 0.5
    # no palm ever opens: the normal force is positive at every plant step, and the grasp is held
    assert np.min(theirs.rec.contact[:, :, 0]) > 0.0 and b["contact_held"]
    # slip: <= 1 mm per palm over 2 s, so <= 0.25 mm over 0.5 s (seen: 0.12 mm)
    assert max(b["slip_distance"].values()) < 0.25e-3
    # preloaded contacts (MujocoPlant._preload): even the instantaneous F12 stays near the rigid plant's
    assert b["max_abs_internal_force_error"] < 5 * a["max_abs_internal_force_error"]


def test_plant_study_slip_scales_with_the_time_constant_and_short_ones_need_substeps():
    rows = plant_study("paper", ["simulation.duration=0.2"], time_constants=(2e-3, 2e-4), substeps=(1, 10))
    by = {(r["time_constant_s"], r["substeps"]): r for r in rows}
    # MuJoCo's palms creep at (Jdot qdot)_t / b with b ~ 1 / tau: ten times the time constant, ~ten times the slip
    assert by[(2e-3, 10)]["max_slip_distance"] > 5 * by[(2e-4, 10)]["max_slip_distance"]
    assert by[(2e-3, 10)]["max_position_difference"] > 5 * by[(2e-4, 10)]["max_position_difference"]
    # RK4 at 1 ms cannot follow a 0.2 ms contact (b dt ~ 10): it diverges or drops the disc; at 0.1 ms it holds
    assert not (by[(2e-4, 1)]["completed"] and by[(2e-4, 1)]["contact_held"])
    assert by[(2e-4, 10)]["completed"] and by[(2e-4, 10)]["contact_held"]


def test_plant_study_cli(tmp_path):
    out = tmp_path / "study"
    result = runner.invoke(app, ["compare-plants", "paper", "--study", "--set", "simulation.duration=0.02",
                                 "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    with open(out / "study.csv", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == STUDY_COLUMNS
    assert len(rows) == len(STUDY_TIME_CONSTANTS) * len(STUDY_SUBSTEPS)
    assert all(float(r["mujoco_timestep_s"]) * int(r["substeps"]) == pytest.approx(1e-3) for r in rows)
    assert (out / "study.png").stat().st_size > 0


def test_our_friction_check_predicts_where_mujocos_palms_slide(system_of):
    """paper-half-model leaves the friction cone on our plant (palm 2 first, at about 0.24 s): MuJoCo's Coulomb
    palms start to slide there, within a few milliseconds, and not before."""
    sets = ("simulation.duration=0.4",)
    rigid = compute_metrics(run_system(system_of("paper-half-model", *sets)))
    mj = compute_metrics(run_system(system_of("paper-half-model", *sets, "simulation.plant='mujoco'")))
    rows = friction_prediction(rigid, mj)
    assert [row["palm"] for row in rows] == [1, 2] and all(row["agree"] for row in rows)
    for row in rows:
        assert 0.0 <= row["mujoco_slips_t"] - row["rigid_leaves_cone_t"] < 0.01
    # the perfect model stays inside the cone on ours, and MuJoCo's palms only creep (no slip event)
    rigid = compute_metrics(run_system(system_of("paper", *sets)))
    mj = compute_metrics(run_system(system_of("paper", *sets, "simulation.plant='mujoco'")))
    assert all(row["agree"] and row["mujoco_slips_t"] is None for row in friction_prediction(rigid, mj))
