"""Every number in a scenario has a physical range: huge values are refused with the field's name, and a run
whose records would not fit in memory is refused before anything is allocated."""

from __future__ import annotations

import re

import pytest

from closedchain import compile_scenario, load_scenario, run_system
from closedchain import sim
from closedchain.scenario import ScenarioError
from closedchain.scenario.load import builtin_names


def _numeric_leaves(value, key=""):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _numeric_leaves(v, f"{key}.{k}" if key else k)
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            yield from _numeric_leaves(v, f"{key}[{i}]")
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        yield key, value


LEAVES = sorted({(name, key) for name in builtin_names()
                 for key, _ in _numeric_leaves(load_scenario(name).model_dump(exclude_none=True))})


@pytest.mark.parametrize("huge", ["1e30", "1e308", "-1e308"])
def test_a_huge_number_anywhere_is_refused_naming_the_field(huge):
    accepted = []
    for name, key in LEAVES:
        try:
            compile_scenario(load_scenario(name, [f"{key}={huge}"]))
        except ScenarioError as exc:
            field = key.split("[")[0] if key.endswith("]") else key  # a tuple item is named by its field
            assert field in str(exc), (name, key, str(exc))
            assert "Traceback" not in str(exc)
        else:
            accepted.append((name, key))
    assert not accepted, f"accepted {huge} at: {accepted}"


def test_the_ranges_leave_every_built_in_scenario_valid():
    for name in builtin_names():
        compile_scenario(load_scenario(name))


def test_a_run_longer_than_a_billion_plant_steps_is_refused():
    with pytest.raises(ScenarioError, match=r"simulation.*plant steps"):
        load_scenario("paper", ["simulation.duration=2000.0", "simulation.h=1e-6", "simulation.dt_ctrl=1e-5"])


def test_records_that_would_not_fit_in_memory_are_refused_before_allocating_and_a_coarser_record_runs(monkeypatch):
    system = compile_scenario(load_scenario("paper", ["simulation.duration=0.5"]))
    # 501 state rows of a two-arm paper model take some 200 kB: pretend the machine has 100 kB to spare
    monkeypatch.setattr(sim, "memory_limit", lambda: 100_000)
    with pytest.raises(ScenarioError, match=r"simulation.record_every = 1:.*simulation.record_every = (\d+)") as info:
        run_system(system)
    coarser = int(re.search(r"or shorten|record_every = (\d+) or more", str(info.value)).group(1))
    system = compile_scenario(load_scenario("paper", ["simulation.duration=0.5", f"simulation.record_every={coarser}"]))
    result = run_system(system)
    assert result.rec.z.shape[0] == 500 // coarser + 1
    assert result.t[1] == pytest.approx(coarser * system.settings.h)


def test_the_metrics_see_every_plant_step_whatever_the_record_keeps():
    base = ["simulation.duration=0.3"]
    every = run_system(compile_scenario(load_scenario("paper-half-model", base))).metrics()
    tenth = run_system(compile_scenario(load_scenario("paper-half-model", base + ["simulation.record_every=10"])))
    kept = {k: v for k, v in tenth.metrics().items() if k != "wall_time_s"}
    assert kept == {k: v for k, v in every.items() if k != "wall_time_s"}
    assert tenth.rec.z.shape[0] == 31
