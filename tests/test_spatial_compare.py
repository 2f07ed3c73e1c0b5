"""compare-plants and animate for spatial scenarios.

`closedchain compare-plants spatial-two-arm` runs the spatial computed torque on our chain and on MuJoCo
(:class:`closedchain.spatial.mujoco_plant.SpatialMujocoPlant`, through the same loop stages) and writes the runs,
the differences and a figure; the two closed-loop object poses must agree within the bound that MuJoCo's weld
softness allows (:func:`closedchain.compare.agreement_bound`), and a MuJoCo plant whose object is 10 % heavier must
break that bound. `closedchain animate` writes a GIF of a spatial run folder with one frame per 1/fps of its span;
bad folders and outputs are refused with exit code 2 and nothing written.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from closedchain.cli import app
from closedchain.compare import (PlantComparison, _impulse_l1, agreement_bound, run_spatial, spatial_mujoco_plant,
                                 summarize)
from closedchain.rundir import RunFolderError, load_run
from closedchain.scenario import compile_scenario, load_scenario
from closedchain.spatial.chain import forward_dynamics
from closedchain.spatial.output import load_spatial_run

runner = CliRunner()
DURATION = 0.3
SHORT = f"simulation.duration={DURATION}"


def _invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


@pytest.fixture(scope="module")
def comparison(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "spatial"
    done = _invoke("compare-plants", "spatial-two-arm", "--set", SHORT, "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    return out, done.output


def test_compare_plants_writes_both_runs_the_differences_and_a_figure(comparison):
    out, output = comparison
    for name in ("comparison.json", "comparison.png", "model.xml"):
        assert (out / name).is_file(), name
    metrics = {key: json.loads((out / key / "metrics.json").read_text()) for key in ("rigid", "mujoco", "mujoco-replay")}
    assert metrics["rigid"].keys() == metrics["mujoco"].keys() == metrics["mujoco-replay"].keys()
    assert all(m["completed"] and m["contact_held"] for m in metrics.values())
    summary = json.loads((out / "comparison.json").read_text())
    closed = summary["closed_loop"]
    assert [row["t"] for row in closed["pose_difference"]] == [0.1, 0.2]
    # the weld forces are the same physics: within 0.2 % of the ~15 N each weld carries (observed 0.017 N over
    # 0.3 s, 0.026 N over the full 2 s)
    assert 0.0 < closed["max_force_difference"] < 0.03
    assert "within" in output and "comparison ->" in output
    xml = (out / "model.xml").read_text()
    assert "exported by closedchain" in xml and "arm2_weld" in xml


def test_closed_loop_poses_agree_within_the_weld_softness_bound(comparison):
    out, _ = comparison
    summary = json.loads((out / "comparison.json").read_text())
    agreement = summary["agreement"]
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    kp = float(system.controller.kp[0])
    # the default gains are critically damped (kd^2 = 4 kp): the PD law's impulse response is >= 0 and its
    # integral is 1/kp, so the bound is the largest acceleration miss over kp
    assert system.controller.kd[0] ** 2 == pytest.approx(4.0 * kp)
    assert agreement["position"] == pytest.approx(agreement["weld_miss"][0] / kp, rel=1e-6)
    assert agreement["within"]
    assert 0.0 < agreement["max_position_difference"] <= agreement["position"]
    assert 0.0 < agreement["max_angle_difference"] <= agreement["orientation"]
    assert agreement["max_position_difference"] == summary["closed_loop"]["max_position_difference"]


def test_a_ten_percent_heavier_object_in_mujoco_breaks_the_bound():
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    chain = system.chain
    heavy = chain._replace(obj_mass=1.1 * chain.obj_mass, obj_inertia=1.1 * chain.obj_inertia)
    rigid = run_spatial(system)
    plant = spatial_mujoco_plant(system, heavy)
    wrong = run_spatial(system, plant)
    bound = agreement_bound(system.controller, plant.weld_miss)
    summary = summarize(PlantComparison(rigid, wrong, wrong, bound))
    assert not summary["agreement"]["within"]
    # 10 % of the object's weight unmodelled is about 0.1 g of acceleration: K_p^-1 0.1 g = 2.5 mm at most;
    # the position difference it leaves must exceed the softness bound (8e-6 m here) many times over
    assert summary["closed_loop"]["max_position_difference"] > 10 * bound["position"]


def test_the_weld_miss_is_mujocos_acceleration_miss_on_the_welds():
    # at a state on the welds the spring and damper terms of MuJoCo's reference vanish, so MuJoCo's nudot differs
    # from our KKT solve by the softness term alone: the object part of M^-1 A^T S^-1 W^-1 R f, computed in the plant
    # from MuJoCo's efc_R and efc_force; here against the two engines' accelerations, a second computation
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    chain = system.chain
    tau = np.random.default_rng(7).uniform(-8.0, 8.0, chain.nq)
    plant = spatial_mujoco_plant(system)
    plant.reset(system.x0, system.nu0)
    miss = np.asarray(plant.accelerations(tau)) - forward_dynamics(chain, system.x0, system.nu0, tau)[0]
    got = plant.object_miss()
    nq = chain.nq
    # 1e-6: the two accelerations agree to about 1e-12 m/s^2 off the miss (docs/spatial.md), the miss is ~1e-3
    assert got[0] == pytest.approx(np.linalg.norm(miss[nq : nq + 3]), rel=1e-6)
    assert got[1] == pytest.approx(np.linalg.norm(miss[nq + 3 :]), rel=1e-6)
    assert got[0] > 0.0 and got[1] > 0.0


def test_the_impulse_response_integral_of_the_pd_law():
    # critically and over-damped: h >= 0, so ∫|h| = ∫h = 1/kp (the final value of the step response)
    assert _impulse_l1(400.0, 40.0) == pytest.approx(1 / 400.0, rel=1e-6)
    assert _impulse_l1(100.0, 50.0) == pytest.approx(1 / 100.0, rel=1e-6)
    # underdamped: h changes sign, so ∫|h| exceeds 1/kp
    assert _impulse_l1(400.0, 4.0) > 1.5 / 400.0


@pytest.fixture(scope="module")
def spatial_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "spatial"
    done = _invoke("run", "spatial-two-arm", "--set", SHORT, "--out", str(out), "-q")
    assert done.exit_code == 0, done.output
    return out


def test_animate_writes_a_gif_with_one_frame_per_frame_interval(spatial_run, tmp_path):
    gif = tmp_path / "movie.gif"
    done = _invoke("animate", str(spatial_run), "--out", str(gif), "-q")
    assert done.exit_code == 0, done.output
    with Image.open(gif) as im:
        # frames at t = 0, 1/25, ... up to the run's 0.3 s: floor(0.3 * 25) + 1
        assert im.n_frames == int(np.floor(DURATION * 25 + 1e-9)) + 1 == 8
        assert im.size == (600, 600)


def test_a_spatial_run_folder_reads_back_as_it_ran(spatial_run):
    run = load_spatial_run(spatial_run)
    system = compile_scenario(load_scenario("spatial-two-arm", [SHORT]))
    again = run_spatial(system)
    # 17 significant digits in trajectory.csv: the rows come back bit for bit
    assert np.array_equal(run.x, again.rec.z) and np.array_equal(run.nu, again.rec.zd)
    assert np.array_equal(run.lam, again.rec.lam)
    assert np.allclose(np.linalg.norm(run.x[:, -4:], axis=1), 1.0, atol=1e-12)  # unit quaternions
    with pytest.raises(RunFolderError, match="load_spatial_run"):
        load_run(spatial_run)


def test_animate_refuses_bad_folders_and_outputs(spatial_run, tmp_path):
    missing = _invoke("animate", str(tmp_path / "nothing"), "--out", str(tmp_path / "a.gif"))
    assert missing.exit_code == 2 and "no such folder" in missing.output
    empty = tmp_path / "empty"
    empty.mkdir()
    not_run = _invoke("animate", str(empty), "--out", str(tmp_path / "b.gif"))
    assert not_run.exit_code == 2 and "scenario.toml" in not_run.output
    broken = tmp_path / "broken"
    broken.mkdir()
    for name in ("scenario.toml", "metrics.json"):
        (broken / name).write_text((spatial_run / name).read_text())
    (broken / "trajectory.csv").write_text("t,q_1_1\n0,0\n")
    columns = _invoke("animate", str(broken), "--out", str(tmp_path / "c.gif"))
    assert columns.exit_code == 2 and "lacks the columns" in columns.output
    mine = tmp_path / "mine.gif"
    mine.write_text("not closedchain's")
    kept = _invoke("animate", str(spatial_run), "--out", str(mine))
    assert kept.exit_code == 2 and mine.read_text() == "not closedchain's"
    bad_suffix = _invoke("animate", str(spatial_run), "--out", str(tmp_path / "d.avi"))
    assert bad_suffix.exit_code == 2 and ".gif or .mp4" in bad_suffix.output
    assert not any((tmp_path / n).exists() for n in ("a.gif", "b.gif", "c.gif", "d.avi"))


def test_compare_plants_refuses_a_bad_field_and_an_existing_folder_it_did_not_write(tmp_path):
    bad = _invoke("compare-plants", "spatial-two-arm", "--set", "simulation.duration=0.215", "--out", str(tmp_path / "x"))
    assert bad.exit_code == 2 and "whole number" in bad.output and not (tmp_path / "x").exists()
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "notes.txt").write_text("mine")
    kept = _invoke("compare-plants", "spatial-two-arm", "--set", SHORT, "--out", str(theirs))
    assert kept.exit_code == 2 and (theirs / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in theirs.iterdir()) == ["notes.txt"]


def test_export_mjcf_writes_the_spatial_model(tmp_path):
    out = tmp_path / "chain.xml"
    done = _invoke("export-mjcf", "spatial-two-arm", "--output", str(out))
    assert done.exit_code == 0, done.output
    import mujoco

    model = mujoco.MjModel.from_xml_string(out.read_text())
    system = compile_scenario(load_scenario("spatial-two-arm"))
    assert model.nq == system.chain.nx and model.neq == system.chain.n_arms
    assert np.array_equal(model.key_qpos[0], system.x0)
