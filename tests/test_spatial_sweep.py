"""Spatial scenarios in batches and sweeps: a batch run is the single run (simulate_spatial) to the last bit, a sweep
runs end to end from the command line with its files, and an interrupted sweep resumes to the same table."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import compile_scenario, load_scenario
from closedchain.batch import batch_key, batchable, run_batch, run_batch_full
from closedchain.cli import app
from closedchain.scenario import builtin_names
from closedchain.spatial.run import simulate_spatial
from closedchain.sweep import parse_vary, run_sweep, run_table

runner = CliRunner()

DRIFT = ("simulation.baumgarte=0.0", "simulation.residual_tol=1e-13")
"""Baumgarte off and a drift tolerance far below what RK4 keeps: a constraint_drift event early in every run."""
SENSING = ("sensing.joint_noise=1e-4", "sensing.joint_resolution=1e-5", "sensing.object_noise=1e-4",
           "sensing.object_angle_noise=1e-4", "sensing.object_rate_noise=1e-3", "sensing.force_noise=0.2",
           "sensing.force_bias=0.1", "sensing.delay=true")
"""Every sensing option on: the noise is drawn with the scenario, so a batch run must see the same noise."""
CASES = [(), DRIFT + ("simulation.on_event='continue'",), DRIFT + ("simulation.on_event='stop'",),
         ("simulation.project=true",), SENSING]


def _systems(name: str, *extra: str):
    """Three runs of ``name`` with scattered object masses and model scales (no two alike, none symmetric)."""
    return [compile_scenario(load_scenario(name, ["simulation.duration=0.3", f"object.mass={m}",
                                                  f"controller.est_scale={s}", *extra]))
            for m, s in ((1.13, 0.61), (1.71, 0.87), (1.42, 1.0))]


def _events(metrics: dict) -> list[tuple]:
    return [(e["kind"], e["arm"], e["step"]) for e in metrics["events"]]


@pytest.mark.parametrize("name", builtin_names(kind="spatial"))
@pytest.mark.parametrize("extra", CASES, ids=["plain", "drift-continue", "drift-stop", "project", "sensing"])
def test_a_batch_run_is_the_single_run_to_the_last_bit(name, extra):
    systems = _systems(name, *extra)
    assert all(batchable(s) for s in systems) and len({batch_key(s) for s in systems}) == 1
    batched = run_batch_full(systems, threads=2)
    for system, b in zip(systems, batched, strict=True):
        single = simulate_spatial(system.chain, system.controller, system.x0, system.nu0, system.settings,
                                  stride=system.scenario.simulation.record_every, sensing=system.sensing)
        m = single.metrics()
        # the same kernels in the same order on the same numbers: the final state (the last kept row) is identical,
        # whether the run keeps every step (the single run) or metrics only (the batch)
        np.testing.assert_array_equal(b.z, single.rec.z[-1])
        np.testing.assert_array_equal(b.zd, single.rec.zd[-1])
        for key in ("completed", "contact_held", "t_end"):
            assert b.metrics[key] == m[key], key
        assert _events(b.metrics) == _events(m)
        for key in ("max_abs_error", "max_position_error", "max_orientation_error", "max_abs_internal_force_error",
                    "max_abs_internal_force_error_interval", "max_constraint_residual", "max_velocity_residual"):
            assert b.metrics[key] == m[key], key  # maxima of the same rows: exact
        for coord, value in m["rms_error"].items():
            # the same sums over the same rows; 1e-12 leaves room for a different order of summation only
            assert b.metrics["rms_error"][coord] == pytest.approx(value, rel=1e-12, abs=0.0)
        np.testing.assert_array_equal(b.ctrl_state.u, single.ctrl_state.u)  # the last torque the law gave
    if extra == DRIFT + ("simulation.on_event='stop'",):
        for b in batched:  # the stop rule really ended every run early, one step after the drift
            drift = [e for e in b.metrics["events"] if e["kind"] == "constraint_drift"]
            assert drift and not b.metrics["completed"]
            assert b.metrics["t_end"] == pytest.approx((drift[0]["step"] + 1) * 1e-3, abs=1e-12)
    if extra == SENSING:  # the noise and the delay are there, so the batch and the single run both saw them
        assert all(s.sensing.z_noise.shape[0] == s.settings.n_ctrl + 1 and s.sensing.delay for s in systems)
    if "simulation.on_event='continue'" in extra:
        assert all(b.metrics["completed"] and b.metrics["events"] for b in batched)
    # the runs really differ, and the half-scaled model tracks worse than the perfect one
    assert len({json.dumps(b.metrics) for b in batched}) == 3
    if extra == ():
        assert batched[0].metrics["max_position_error"] > 5 * batched[2].metrics["max_position_error"]


def test_a_batch_takes_planar_and_spatial_runs_together():
    spatial = _systems("spatial-two-arm")[:2]
    planar = [compile_scenario(load_scenario("paper-half-model", ["simulation.duration=0.2", f"object.mass={m}"]))
              for m in (0.27, 0.34)]
    mixed = [spatial[0], planar[0], spatial[1], planar[1]]
    together = run_batch(mixed, threads=2)
    alone = [run_batch([s], threads=1)[0] for s in mixed]
    assert together == alone  # every float, every event
    assert "max_orientation_error" in together[0] and "min_friction_margin" in together[1]


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


SHORT = "simulation.duration=0.2"
VARY_CLI = ["--vary", "object.mass=uniform(1,2)", "--vary", "controller.est_scale=[0.5, 1.0]"]


def test_a_spatial_sweep_runs_end_to_end_from_the_command_line(tmp_path):
    out = tmp_path / "sweep"
    done = runner.invoke(app, ["sweep", "spatial-two-arm", *VARY_CLI, "--n", "3", "--seed", "5", "--set", SHORT,
                               "--out", str(out), "--keep-trajectories", "4", "--chunk", "4", "-q"])
    assert done.exit_code == 0, done.output
    assert "6 runs (0 invalid)" in done.stdout and "grasp kept in 100.0 %" in done.stdout
    rows = _rows(out / "runs.csv")
    expected = run_table([parse_vary("object.mass=uniform(1,2)"), parse_vary("controller.est_scale=[0.5, 1.0]")], 3, 5)
    assert [int(r["run"]) for r in rows] == list(range(6))
    for row, values in zip(rows, expected, strict=True):
        assert float(row["object.mass"]) == values["object.mass"]
        assert float(row["controller.est_scale"]) == values["controller.est_scale"]
        assert row["status"] == "ok" and row["completed"] == "True" and row["n_events"] == "0"
    columns = set(rows[0])
    assert {f"max_abs_error_{c}" for c in ("x", "y", "z", "rx", "ry", "rz")} <= columns
    assert {"rms_error_rz", "max_orientation_error", "max_abs_internal_force_error", "t_end"} <= columns
    assert not {"min_friction_margin", "min_normal_force"} & columns  # welds: no friction columns
    # the half model (est_scale 0.5) tracks much worse than the perfect one, in position and in orientation
    for key in ("max_position_error", "max_orientation_error"):
        err = {s: [float(r[key]) for r in rows if float(r["controller.est_scale"]) == s] for s in (0.5, 1.0)}
        assert min(err[0.5]) > 5 * max(err[1.0]), key
    # the kept run is the single run of the same values: its metrics.json holds the sweep row's numbers
    kept = json.loads((out / "runs" / "4" / "metrics.json").read_text())
    for key in ("max_position_error", "max_orientation_error", "max_constraint_residual"):
        assert float(rows[4][key]) == kept[key]
    header = (out / "runs" / "4" / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert {"t", "q_1_1", "qw", "e_rz", "y_4"} <= set(header)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 6 and summary["grasp_kept_rate"] == 1.0 and "figures_error" not in summary
    assert summary["max_orientation_error_percentiles"]["max"] == max(float(r["max_orientation_error"]) for r in rows)
    for name in ("runs.parquet", "histograms.png", "vs_object.mass.png", "vs_controller.est_scale.png", "sweep.json"):
        assert (out / name).stat().st_size > 0, name
    import pyarrow.parquet as pq

    assert pq.read_table(out / "runs.parquet").num_rows == 6


@pytest.mark.parametrize("key, words", [
    ("object.masss=uniform(1,2)", ["--vary object.masss", "unknown field"]),
    # planar fields that a spatial scenario lacks
    ("contact.mu=uniform(0.2,0.5)", ["--vary contact.mu", "contact: unknown field"]),
    ("simulation.plant=['rigid', 'mujoco']", ["--vary simulation.plant", "unknown field"]),
    ("arms[5].q0=[0.1]", ["--vary arms[5].q0"]),
])
def test_bad_vary_fields_of_a_spatial_sweep_are_refused_by_name(tmp_path, key, words):
    done = runner.invoke(app, ["sweep", "spatial-two-arm", "--vary", key, "--n", "2", "--out", str(tmp_path / "s")])
    assert done.exit_code == 2, done.output
    for w in words:
        assert w in done.output, done.output
    assert not (tmp_path / "s").exists()


SWEEP = dict(n=4, seed=2, overrides=[SHORT], chunk_size=3)
VARY = ["object.mass=uniform(1, 2)", "controller.est_scale=uniform(0.5, 1)"]


def test_an_interrupted_spatial_sweep_resumes_to_the_same_table(tmp_path):
    varies = [parse_vary(v) for v in VARY]
    run_sweep("spatial-two-arm", varies, tmp_path / "whole", **SWEEP)

    class Stop(Exception):
        pass

    def interrupt(done, total, rate):
        if done >= 3:
            raise Stop

    with pytest.raises(Stop):
        run_sweep("spatial-two-arm", varies, tmp_path / "cut", progress=interrupt, **SWEEP)
    assert len(_rows(tmp_path / "cut" / "partial.csv")) == 3  # one chunk on disk, one left to run
    assert not (tmp_path / "cut" / "runs.csv").exists()
    run_sweep("spatial-two-arm", varies, tmp_path / "cut", **SWEEP)
    assert (tmp_path / "cut" / "runs.csv").read_text() == (tmp_path / "whole" / "runs.csv").read_text()


def test_values_that_make_a_spatial_scenario_invalid_become_invalid_rows(tmp_path):
    summary = run_sweep("spatial-two-arm", [parse_vary("object.mass=[1.5, -1.0]")], tmp_path / "s", n=1,
                        overrides=[SHORT])
    rows = _rows(tmp_path / "s" / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "invalid"]
    assert "object.mass" in rows[1]["message"] and summary["invalid_runs"] == 1 and summary["valid_runs"] == 1


@pytest.mark.slow
def test_the_ray_backend_gives_the_same_spatial_table(tmp_path):
    pytest.importorskip("ray")
    varies = [parse_vary(v) for v in VARY]
    run_sweep("spatial-two-arm", varies, tmp_path / "local", **SWEEP)
    run_sweep("spatial-two-arm", varies, tmp_path / "ray", backend="ray", **SWEEP)
    assert (tmp_path / "ray" / "runs.csv").read_text() == (tmp_path / "local" / "runs.csv").read_text()
