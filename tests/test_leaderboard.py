"""compare-controllers: every controller on a scenario and its variations, one leaderboard."""

from __future__ import annotations

import csv
import json

import pytest
from typer.testing import CliRunner

from closedchain.cli import app
from closedchain.leaderboard import CONTROLLERS, EST_SCALES, MASS_FACTORS, compare_controllers, variations

runner = CliRunner()
SHORT = ["simulation.duration=0.5"]


@pytest.fixture(scope="module")
def rows():
    return {(r.controller, r.variation): r.record()
            for r in compare_controllers("paper", ["computed_torque", "hold_aware"], trials=1, overrides=SHORT)}


def test_the_suite_varies_the_model_and_the_plant():
    suite = variations("paper", SHORT)
    assert list(suite) == ["nominal", *[f"est-{s:g}" for s in EST_SCALES], *[f"mass-x{f:g}" for f in MASS_FACTORS],
                           "noise", "delay"]
    assert suite["nominal"] == []
    # a heavier object in the plant, the controller's model keeping the nominal one (est_scale 1 here)
    assert "object.mass=0.39" in suite["mass-x1.3"][0] and "controller.estimate.object_mass=0.3" in suite["mass-x1.3"][2]


def test_hold_aware_beats_the_papers_law_with_a_perfect_model_and_model_error_hurts_both(rows):
    assert rows[("hold_aware", "nominal")]["max_position_error"] < 0.2 * rows[("computed_torque", "nominal")]["max_position_error"]
    for name in ("computed_torque", "hold_aware"):
        errors = [rows[(name, f"est-{s:g}")]["max_position_error"] for s in EST_SCALES]
        assert errors[0] > errors[1] > errors[2] > rows[(name, "nominal")]["max_position_error"]
        # an unmodelled 30 % of object mass costs less than the half-value model
        assert rows[(name, "mass-x1.3")]["max_position_error"] < rows[(name, "est-0.5")]["max_position_error"]
        # a one-sample delay costs more than the sensing noise
        assert rows[(name, "delay")]["max_position_error"] > rows[(name, "noise")]["max_position_error"]


def test_cli_writes_the_leaderboard_and_each_rows_run(tmp_path):
    out = tmp_path / "lb"
    result = runner.invoke(app, ["compare-controllers", "paper", "--controllers", "hold_aware,nn", "--trials", "2",
                                 "--set", "simulation.duration=0.2", "-o", str(out), "-q"])
    assert result.exit_code == 0, result.output
    with open(out / "leaderboard.csv", encoding="utf-8") as f:
        table = list(csv.DictReader(f))
    assert list(table[0])[:3] == ["controller", "variation", "trials"]
    assert {"max_abs_error_x", "max_abs_internal_force_error", "min_friction_margin", "contact_held",
            "us_per_control_step", "trials_to_1mm"} <= set(table[0])
    assert len(table) == 2 * (3 + len(EST_SCALES) + len(MASS_FACTORS))
    for row in table:
        assert row["trials"] == ("2" if CONTROLLERS[row["controller"]].learns else "1")
        metrics = json.loads((out / "runs" / row["controller"] / row["variation"] / "metrics.json").read_text())
        assert float(row["max_abs_error_x"]) == metrics["max_abs_error"]["x"]
        assert row["contact_held"] == str(metrics["contact_held"])
    assert (out / "leaderboard.png").stat().st_size > 0 and "## nominal" in (out / "leaderboard.md").read_text()


def test_unknown_controller_is_refused(tmp_path):
    result = runner.invoke(app, ["compare-controllers", "paper", "--controllers", "pid", "-o", str(tmp_path / "x")])
    assert result.exit_code == 2 and "'pid'" in result.output and "hold_aware" in result.output
    assert not (tmp_path / "x").exists()
