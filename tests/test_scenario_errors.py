"""Bad scenario values are refused with a message that names the field and says what is allowed."""

from __future__ import annotations

import numpy as np
import pytest

from closedchain import ScenarioError, compile_scenario, load_scenario
from closedchain.output import resolved_scenario_toml


def _numeric_leaves(data, prefix=""):
    """An override that puts ``true`` in place of each number of a resolved scenario (a list of numbers is set
    whole, since a default list need not be in the scenario file to index into)."""
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _numeric_leaves(value, f"{prefix}.{key}" if prefix else key)
    elif isinstance(data, list) and data and all(isinstance(v, int | float) for v in data):
        for i in range(len(data)):
            items = ["true" if k == i else repr(v) for k, v in enumerate(data)]
            yield f"{prefix}=[{', '.join(items)}]"
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from _numeric_leaves(value, f"{prefix}[{i}]")
    elif isinstance(data, int | float) and not isinstance(data, bool):
        yield f"{prefix}=true"


@pytest.mark.parametrize("name", ["paper-nn", "weld-two-arm"])
def test_a_boolean_is_never_taken_for_a_number(name):
    import tomllib

    data = tomllib.loads(resolved_scenario_toml(load_scenario(name)))
    keys = list(_numeric_leaves(data))
    assert len(keys) > 40  # every leaf of a full scenario: links, object, gains, settings, net, MuJoCo
    for key in keys:
        with pytest.raises(ScenarioError) as info:
            load_scenario(name, [key])
        text = str(info.value)
        assert "not true" in text and "float" not in text.split(":", 1)[1].split("\n")[0], (key, text)


def test_unknown_fields_get_a_suggestion_and_the_allowed_names():
    with pytest.raises(ScenarioError, match=r"simulation\.duraton: unknown field; did you mean 'duration'\?"):
        load_scenario("paper", ["simulation.duraton=1.0"])
    with pytest.raises(ScenarioError, match=r"allowed here: .*length.*mass"):
        load_scenario("paper", ["arms[0].links[1].lenght=1.0"])


def test_a_union_field_says_what_it_accepts_without_pydantic_internals():
    with pytest.raises(ScenarioError) as info:
        load_scenario("paper", ["controller.f_d='x'"])
    text = str(info.value)
    assert "controller.f_d:" in text and ".float" not in text and ".list" not in text
    assert "number" in text and "list" in text


@pytest.mark.parametrize(("override", "field"), [("controller.f_d=-5.0", "controller.f_d"),
                                                  ("controller.f_d=0.0", "controller.f_d"),
                                                  ("contact.mu=0.0", "contact.mu")])
def test_physically_meaningless_grasp_settings_are_refused_with_the_reason(override, field):
    with pytest.raises(ScenarioError, match=rf"^{field}: must be > 0") as info:
        compile_scenario(load_scenario("paper", [override]))
    assert "palm" in str(info.value)


def test_welds_take_any_sign_of_internal_force_and_no_friction():
    system = compile_scenario(load_scenario("weld-two-arm", ["contact.mu=0.0", "controller.f_d=-3.0"]))
    assert system.f_d.min() == -3.0


@pytest.mark.parametrize(("override", "what"), [("trajectory.amplitude=3.0", "out of reach"),
                                                ("trajectory.reach_margin=0.99", "near a singular pose")])
def test_a_desired_motion_the_arms_cannot_follow_is_refused_when_compiled(override, what):
    with pytest.raises(ScenarioError, match=rf"^trajectory: the desired motion .*{what} at t = ") as info:
        compile_scenario(load_scenario("paper", [override]))
    assert "arms[0]" in str(info.value) or "arms[1]" in str(info.value)


def test_a_run_that_ends_in_nan_says_so_and_prints_no_error_numbers(tmp_path):
    from typer.testing import CliRunner

    from closedchain.cli import app

    result = CliRunner().invoke(app, ["run", "paper", "--set", "controller.kd=5000.0", "--set", "simulation.duration=0.5",
                                      "--out", str(tmp_path / "r"), "-q"])
    assert result.exit_code == 1
    assert "non-finite at t = " in result.output and "ended in NaN" in result.output
    assert "on_event" not in result.output and "max |e_x|" not in result.output


def test_a_list_replaced_by_extends_is_explained(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text('extends = "paper"\nname = "mine"\n\n[[arms]]\nelbow = -1\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(mine))
    text = str(info.value)
    assert "arms[0].base: Field required" in text
    assert "replaced paper's whole list" in text and '--set "arms[0].' in text
    # and the way it suggests works: one item changed, the rest kept
    sc = load_scenario("paper", ["arms[0].links[1].length=1.1"])
    assert sc.arms[0].links[1].length == 1.1 and sc.arms[1].links[1].length == 1.0


@pytest.mark.parametrize("kind", ["utf16", "random", "deep", "long_name", "chain", "grasp_tag", "weights",
                                  "nan_weights"])
def test_hostile_scenario_inputs_end_in_a_message_not_a_traceback(tmp_path, kind):
    from typer.testing import CliRunner

    from closedchain.cli import app

    args = ["show"]
    if kind == "utf16":
        path = tmp_path / "s.toml"
        path.write_text('name = "x"', encoding="utf-16")
        args += [str(path)]
    elif kind == "random":
        path = tmp_path / "s.toml"
        path.write_bytes(bytes(range(256)) * 4)
        args += [str(path)]
    elif kind == "deep":
        path = tmp_path / "s.toml"
        path.write_text("a = " + "[" * 5000 + "]" * 5000)
        args += [str(path)]
    elif kind == "long_name":
        args += ["x" * 5000 + ".toml"]
    elif kind == "chain":
        for i in range(40):
            (tmp_path / f"s{i}.toml").write_text(f'extends = "s{i + 1}.toml"\n' if i < 39 else 'extends = "paper"\n')
        args += [str(tmp_path / "s0.toml")]
    elif kind == "grasp_tag":
        args += ["paper", "--set", "arms[0].grasp.type=1"]
    elif kind == "nan_weights":  # e.g. the end weights of a run that diverged
        from closedchain.control.registry import build_controller
        from closedchain.nn import Weights, save_weights

        ctrl = build_controller(compile_scenario(load_scenario("paper-nn")))
        path = tmp_path / "w.npz"
        save_weights(path, Weights(np.full_like(ctrl.initial.W1, np.nan), ctrl.initial.W2), ctrl.meta)
        args = ["run", "paper-nn", "--nn-weights", str(path), "--out", str(tmp_path / "out")]
    else:
        path = tmp_path / "w.npz"
        path.write_bytes(b"PK\x03\x04 truncated")
        args = ["run", "paper-nn", "--nn-weights", str(path), "--out", str(tmp_path / "out")]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 2, result.output
    # (the first compilation in a fresh cache prints a line before it)
    assert "\nerror:" in "\n" + result.output
    assert "Traceback" not in result.output
    if kind == "grasp_tag":
        assert "arms[0].grasp.type" in result.output
    if kind == "nan_weights":
        assert "not finite" in result.output
    if kind in ("weights", "nan_weights"):
        assert "controller.nn.weights" in result.output and not (tmp_path / "out").exists()


def test_a_bad_value_inherited_through_extends_names_the_file_it_came_from(tmp_path):
    (tmp_path / "base.toml").write_text('extends = "paper"\nname = "base"\n[object]\nmass = -1.0\n')
    (tmp_path / "child.toml").write_text('extends = "base.toml"\nname = "child"\n[controller]\nkp = 50.0\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "child.toml")
    line = next(x for x in str(info.value).splitlines() if "object.mass" in x)
    assert "base.toml" in line and "extends" in line
    # the child's own values, and a value the child sets over the parent's, are its own: no note
    (tmp_path / "fixed.toml").write_text('extends = "base.toml"\nname = "fixed"\n[object]\nmass = -3.0\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "fixed.toml")
    assert "base.toml" not in str(info.value)
    with pytest.raises(ScenarioError, match=r"object.mass: .*\[from the command line\]"):
        load_scenario("paper", ["object.mass=-2"])
    # a list the child replaced as a whole is the child's, item by item
    (tmp_path / "arms.toml").write_text('extends = "base.toml"\nname = "arms"\n[object]\nmass = 0.3\n'
                                        '[[arms]]\nbase = [0.0, 1e9]\nelbow = 1\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path / "arms.toml")
    assert "arms[0].base" in str(info.value) and "via extends" not in str(info.value)


def test_extends_names_a_file_relative_to_the_file_that_names_it(tmp_path, monkeypatch):
    project = tmp_path / "project"
    (project / "lab").mkdir(parents=True)
    (project / "lab" / "base.toml").write_text('extends = "paper"\nname = "base"\n[object]\nmass = 0.4\n')
    (project / "lab" / "child.toml").write_text('extends = "base.toml"\nname = "child"\n')
    (project / "base.toml").write_text('extends = "paper"\nname = "decoy"\n[object]\nmass = 0.2\n')
    for cwd in (project, tmp_path):  # the decoy next to where the command runs is never taken
        monkeypatch.chdir(cwd)
        sc = load_scenario(str((project / "lab" / "child.toml").relative_to(cwd)))
        assert sc.name == "child" and sc.object.mass == 0.4
    (project / "lab" / "child.toml").write_text('extends = "lab/base.toml"\nname = "child"\n')
    monkeypatch.chdir(project)  # lab/base.toml exists from here, but not next to the file
    with pytest.raises(ScenarioError, match=r"lab/lab/base\.toml' does not exist"):
        load_scenario("lab/child.toml")
