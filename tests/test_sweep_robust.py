"""Runs that diverge are data: a sweep still finishes with its table, summary and figures."""

from __future__ import annotations

import csv
import json

import numpy as np

from closedchain.sweep import parse_vary, run_sweep
from closedchain.sweep_figures import save_sweep_figures


def test_a_sweep_whose_runs_end_in_nan_still_writes_everything(tmp_path):
    # kd = 5000 1/s is far too high for the 10 ms hold: the state blows up; kd = 20 1/s is the paper's gain
    summary = run_sweep("paper", [parse_vary("controller.kd=[5000.0, 20.0]")], tmp_path / "s", n=1,
                        overrides=["simulation.duration=0.5"])
    out = tmp_path / "s"
    for name in ("runs.csv", "runs.parquet", "summary.json", "histograms.png", "vs_controller.kd.png"):
        assert (out / name).stat().st_size > 0, name
    assert not (out / "partial.csv").exists()
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert [r["ended_in_nan"] for r in rows] == ["True", "False"]
    assert summary["diverged_runs"] == 1 and "figures_error" not in summary
    # the percentiles describe the run that did not diverge, not the blow-up
    steady = float(rows[1]["max_position_error"])
    assert summary["max_position_error_percentiles"]["max"] == steady < 0.01
    assert json.loads((out / "summary.json").read_text()) == summary


def test_figures_draw_identical_huge_values_and_missing_metrics(tmp_path):
    base = {"status": "ok", "contact_held": False, "ended_in_nan": False, "k": 1.0,
            "max_abs_internal_force_error": None, "min_friction_margin": float("nan")}
    records = [base | {"run": i, "max_position_error": 2.0e13} for i in range(3)]
    paths = save_sweep_figures(records, ["k"], tmp_path)
    assert [p.name for p in paths] == ["histograms.png", "vs_k.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert np.isnan(records[0]["min_friction_margin"])


import pytest  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from closedchain.cli import app  # noqa: E402


@pytest.mark.parametrize(("args", "says"), [
    (["--vary", "=uniform(0.2,0.5)"], "key before '=' is missing"),
    (["--vary", "object.mass=normal(0.3,inf)"], "finite numbers"),
    (["--vary", "object.mass=linspace(0.2,0.5,1e9)"], "whole number k from 1 to"),
    (["--vary", "object.mass=range(0,1e12,1)"], "at most"),
    (["--vary", "object.mass=uniform(0.2,0.5)", "--n", "1000000000"], "at most"),
    (["--vary", "object.mass=uniform(0.2,0.5)", "--seed", "-1"], "--seed must be 0 or more"),
    (["--vary", "object.mass=gauss(1,2)"], "a list [a, b, ...]"),
])
def test_bad_sweep_specs_and_options_are_refused_at_once_with_what_is_allowed(tmp_path, args, says):
    out = tmp_path / "s"
    result = CliRunner().invoke(app, ["sweep", "paper", *args, "--out", str(out)])
    assert result.exit_code == 2 and says in result.output, result.output
    assert not out.exists()


RESUME = dict(n=6, seed=3, overrides=["simulation.duration=0.2"], chunk_size=4)
RESUME_VARY = ["object.mass=uniform(0.2, 0.5)", "controller.est_scale=[0.5, 1.0]"]


def _partial_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line and not line.startswith("run,")]


@pytest.mark.parametrize("damage", ["empty", "no header", "torn last line", "garbage line", "not utf-8"])
def test_a_partial_file_left_by_a_kill_resumes_to_the_same_table(tmp_path, damage):
    from closedchain.sweep import parse_vary, run_sweep

    varies = [parse_vary(v) for v in RESUME_VARY]
    run_sweep("paper", varies, tmp_path / "whole", **RESUME)

    class Stop(Exception):
        pass

    def interrupt(done, total, rate):
        if done >= 8:
            raise Stop

    cut = tmp_path / "cut"
    with pytest.raises(Stop):
        run_sweep("paper", varies, cut, progress=interrupt, **RESUME)
    partial = cut / "partial.csv"
    lines = _partial_lines(partial.read_text())
    assert len(lines) == 8
    if damage == "empty":  # killed before the header reached the disk
        partial.write_text("")
    elif damage == "no header":  # the header was lost, rows of a later start were appended
        partial.write_text("\n".join(lines) + "\n")
    elif damage == "torn last line":  # SIGKILL in the middle of a write
        text = partial.read_text()
        partial.write_text(text[: len(text) - len(lines[-1]) // 2 - 1])
    elif damage == "garbage line":
        partial.write_text(partial.read_text() + "this is, not a row\n\x00\x00,{\n")
    else:
        partial.write_bytes(partial.read_bytes() + b"\xff\xfe\x00 7,{\"a\n")
    run_sweep("paper", varies, cut, **RESUME)
    assert (cut / "runs.csv").read_text() == (tmp_path / "whole" / "runs.csv").read_text()


def test_a_sweep_stopped_by_sigterm_twice_says_how_to_resume_and_resumes(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from pathlib import Path

    exe = [str(Path(sys.executable).parent / "closedchain")]
    args = ["sweep", "paper", "--vary", "object.mass=uniform(0.2,0.5)", "--n", "40", "--chunk", "8",
            "--set", "simulation.duration=0.5", "--seed", "2", "-q"]
    out = tmp_path / "cut"
    for wait in (0.2, 2.0):  # during start-up, then (most likely) while chunks run
        proc = subprocess.Popen([*exe, *args, "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=dict(os.environ))
        time.sleep(wait)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0:
            break  # it had finished already
        assert "Traceback" not in err, err
        if "interrupted" in err:
            assert proc.returncode == 130 and "resume" in err
    done = subprocess.run([*exe, *args, "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    whole = subprocess.run([*exe, *args, "--out", str(tmp_path / "whole")], capture_output=True, text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr
    assert (out / "runs.csv").read_text() == (tmp_path / "whole" / "runs.csv").read_text()
