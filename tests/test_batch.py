"""Batched runs and sweeps: identical to single runs, reproducible, resumable, the same on Ray."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from closedchain import ScenarioError, compile_scenario, compute_metrics, load_scenario, run_system
from closedchain.batch import run_batch
from closedchain.cli import app
from closedchain.sweep import parse_vary, run_sweep, run_table

runner = CliRunner()


def _systems(masses, *extra):
    return [compile_scenario(load_scenario("paper-half-model", [f"object.mass={m}", "simulation.duration=0.3", *extra]))
            for m in masses]


def test_batch_equals_runs_one_by_one_to_the_last_bit():
    systems = _systems([0.22, 0.3, 0.41, 0.37])
    together = run_batch(systems, threads=2)
    alone = [run_batch([s], threads=1)[0] for s in systems]
    assert together == alone  # every float, every event, bit for bit
    assert len({json.dumps(m) for m in together}) == 4  # and the runs really differ


@pytest.mark.parametrize("extra", [(), ("simulation.on_event='stop'",), ("simulation.project=true",)])
def test_batch_matches_the_ordinary_loop(extra):
    for system, batched in zip(_systems([0.25, 0.45], *extra), run_batch(_systems([0.25, 0.45], *extra)), strict=True):
        single = compute_metrics(run_system(system))
        # the same kernels in the same order: states are identical; only the RMS sums run in another order
        for key in ("max_abs_error", "contact_range"):
            assert batched[key] == single[key]
        for name, value in single["rms_error"].items():
            assert batched["rms_error"][name] == pytest.approx(value, rel=1e-12)
        for key in ("max_abs_internal_force_error", "min_normal_force", "min_friction_margin", "max_tangential_ratio",
                    "max_constraint_residual", "max_velocity_residual", "contact_held", "completed", "t_end"):
            assert batched[key] == single[key], key
        assert [(e["kind"], e["arm"], e["step"]) for e in batched["events"]] == \
               [(e["kind"], e["arm"], e["step"]) for e in single["events"]]


def test_batch_runs_weld_and_three_palm_scenarios():
    for name in ("weld-two-arm", "rolling-three-arm"):
        systems = [compile_scenario(load_scenario(name, ["simulation.duration=0.2", f"controller.kp={kp}"]))
                   for kp in (80.0, 120.0)]
        for system, batched in zip(systems, run_batch(systems), strict=True):
            assert batched["max_abs_error"] == compute_metrics(run_system(system))["max_abs_error"]


def test_batch_runs_the_neural_compensator_like_the_loop():
    systems = [compile_scenario(load_scenario("paper-nn", [f"object.mass={m}", "simulation.duration=0.3",
                                                           f"controller.nn.eta={eta}"]))
               for m, eta in ((0.25, 0.05), (0.33, 0.1))]
    for system, batched in zip(systems, run_batch(systems), strict=True):
        single = compute_metrics(run_system(system))
        assert batched["max_abs_error"] == single["max_abs_error"]  # online learning included, bit for bit
        assert batched["min_friction_margin"] == single["min_friction_margin"]


def test_batch_runs_mixed_controllers_and_durations_and_refuses_mujoco():
    a = compile_scenario(load_scenario("paper", ["simulation.duration=0.1"]))
    b = compile_scenario(load_scenario("paper", ["simulation.duration=0.2"]))
    c = compile_scenario(load_scenario("paper-nn", ["simulation.duration=0.1"]))
    results = run_batch([a, b, c], threads=2)
    assert [r["t_end"] for r in results] == pytest.approx([0.1, 0.2, 0.1])
    for system, batched in zip((a, b, c), results, strict=True):
        single = compute_metrics(run_system(system))
        single.pop("wall_time_s")
        assert batched == single
    mj = compile_scenario(load_scenario("paper", ["simulation.duration=0.1", "simulation.plant='mujoco'"]))
    with pytest.raises(ValueError, match="rigid plant"):
        run_batch([a, mj])


def test_vary_specs():
    assert parse_vary("controller.est_scale=[0.3,0.5,0.7]").values == (0.3, 0.5, 0.7)
    assert parse_vary("object.mass=linspace(0.2, 0.4, 3)").values == pytest.approx((0.2, 0.3, 0.4))
    assert parse_vary("contact.mu=range(0.1, 0.4, 0.1)").values == pytest.approx((0.1, 0.2, 0.3))
    assert parse_vary("object.mass=log-uniform(0.1, 1)").dist == "loguniform"
    for bad in ("object.mass=uniform(0.5, 0.2)", "object.mass=gauss(1,2)", "object.mass", "object.mass=normal(1,-1)"):
        with pytest.raises(ScenarioError):
            parse_vary(bad)
    table = run_table([parse_vary("a=[1,2]"), parse_vary("b=uniform(0,1)")], 3, seed=4)
    assert [r["a"] for r in table] == [1, 1, 1, 2, 2, 2]
    assert table == run_table([parse_vary("a=[1,2]"), parse_vary("b=uniform(0,1)")], 3, seed=4)
    assert all(0 <= r["b"] <= 1 for r in table)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


SWEEP = dict(n=6, seed=3, overrides=["simulation.duration=0.2"], chunk_size=4)
VARY = ["object.mass=uniform(0.2, 0.5)", "controller.est_scale=[0.5, 1.0]"]


@pytest.mark.slow
def test_sweep_table_has_a_row_per_run_and_reproduces(tmp_path):
    varies = [parse_vary(v) for v in VARY]
    summary = run_sweep("paper", varies, tmp_path / "a", **SWEEP)
    rows = _rows(tmp_path / "a" / "runs.csv")
    assert len(rows) == 12 == summary["runs"]
    expected = run_table(varies, 6, 3)
    for row, values in zip(rows, expected, strict=True):
        assert float(row["object.mass"]) == values["object.mass"]
        assert float(row["controller.est_scale"]) == values["controller.est_scale"]
        assert row["status"] == "ok"
    # the half model sags much more than the perfect one
    err = {s: [float(r["max_abs_error_y"]) for r in rows if float(r["controller.est_scale"]) == s] for s in (0.5, 1.0)}
    assert min(err[0.5]) > 5 * max(err[1.0])
    run_sweep("paper", varies, tmp_path / "b", **SWEEP)
    assert (tmp_path / "a" / "runs.csv").read_text() == (tmp_path / "b" / "runs.csv").read_text()
    for name in ("runs.parquet", "summary.json", "histograms.png", "vs_object.mass.png"):
        assert (tmp_path / "a" / name).stat().st_size > 0
    import pyarrow.parquet as pq

    assert pq.read_table(tmp_path / "a" / "runs.parquet").num_rows == 12


def test_interrupted_sweep_resumes_to_the_same_table(tmp_path):
    varies = [parse_vary(v) for v in VARY]
    run_sweep("paper", varies, tmp_path / "whole", **SWEEP)

    class Stop(Exception):
        pass

    def interrupt(done, total, rate):
        if done >= 4:
            raise Stop

    with pytest.raises(Stop):
        run_sweep("paper", varies, tmp_path / "cut", progress=interrupt, **SWEEP)
    partial = _rows(tmp_path / "cut" / "partial.csv")
    assert 0 < len(partial) < 12
    run_sweep("paper", varies, tmp_path / "cut", **SWEEP)
    assert (tmp_path / "cut" / "runs.csv").read_text() == (tmp_path / "whole" / "runs.csv").read_text()
    # a different sweep into the same folder is refused
    with pytest.raises(ScenarioError, match="another sweep"):
        run_sweep("paper", varies, tmp_path / "cut", **{**SWEEP, "seed": 99})


def test_invalid_values_become_invalid_rows(tmp_path):
    summary = run_sweep("paper", [parse_vary("object.mass=[0.3, -1.0]")], tmp_path / "s", n=1,
                        overrides=["simulation.duration=0.1"])
    rows = _rows(tmp_path / "s" / "runs.csv")
    assert [r["status"] for r in rows] == ["ok", "invalid"]
    assert "object.mass" in rows[1]["message"] and summary["invalid_runs"] == 1


@pytest.mark.slow
def test_ray_backend_gives_the_same_table(tmp_path):
    pytest.importorskip("ray")
    varies = [parse_vary(v) for v in VARY]
    run_sweep("paper", varies, tmp_path / "local", **SWEEP)
    run_sweep("paper", varies, tmp_path / "ray", backend="ray", **SWEEP)
    assert (tmp_path / "ray" / "runs.csv").read_text() == (tmp_path / "local" / "runs.csv").read_text()


@pytest.mark.slow
def test_sweep_cli_and_kept_trajectories(tmp_path):
    out = tmp_path / "cli"
    result = runner.invoke(app, ["sweep", "paper", "--vary", "object.mass=[0.25, 0.35]", "--set",
                                 "simulation.duration=0.1", "--out", str(out), "--keep-trajectories", "1", "-q"])
    assert result.exit_code == 0, result.output
    assert "2 runs" in result.stdout
    assert (out / "runs" / "1" / "trajectory.csv").exists()
    names = (out / "runs" / "1" / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert {"t", "x", "y", "F12"} <= set(names)
    bad = runner.invoke(app, ["sweep", "paper", "--vary", "object.mass=gauss(1,2)", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "allowed" in bad.output and not (tmp_path / "bad").exists()
    np.testing.assert_equal(len(_rows(out / "runs.csv")), 2)
