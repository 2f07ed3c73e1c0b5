"""The ``closedchain`` command line: thin calls into the public API.

Exit codes: 0 success, 1 a run finished but numerical trouble stopped it early, 2 bad input
(scenario, options, run folder).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import signal
import time
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich import box
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from .compare import (STUDY_SUBSTEPS, STUDY_TIME_CONSTANTS, compare_plants, plant_study, seconds_text,
                      write_comparison, write_study)
from ._jit import announce_compilation
from .control.registry import LEARNERS, NETS, build_controller
from .leaderboard import CONTROLLERS, SPATIAL_ENTRIES, compare_controllers, parse_controllers, write_leaderboard
from .learning import run_trials
from .output import (
    OutputError,
    adding_files,
    check_adding,
    check_output_folder,
    resolved_scenario_toml,
    staged_folder,
    write_file,
    write_run,
    write_trials,
)
from .plants.mjcf import MARKER as MJCF_MARKER
from .plants.mjcf import export_mjcf
from .report_figures import plot_learning_curve
from .report import run_labels, spatial_run_labels
from .reproduce import FIGURES_WEIGHT, SPATIAL_BEYOND, TARGETS, reproduce_paper, reproduce_spatial, stages
from .rundir import load_run, run_folder_system
from .scenario import ScenarioError, builtin_names, compile_scenario, load_scenario, raw_scenario
from .sim import replay as replay_run
from .sim import run_system
from .sweep import parse_vary, run_sweep

# help texts are plain text (they quote forms such as [a, b, ...], which rich markup would swallow)
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="closedchain: simulate and control closed-chain multi-robot systems (several arms holding one "
                       "object).")
console = Console(soft_wrap=True)
if not console.is_terminal:  # piped or captured output: do not squeeze tables to 80 columns
    console = Console(width=120, soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)


def _print_version(value: bool) -> None:
    if value:
        from . import __version__

        print(f"closedchain {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool, typer.Option("--version", callback=_print_version, is_eager=True, help="print the version and exit")
    ] = False,
) -> None:
    announce_compilation()

SetOption = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="KEY=VALUE", help="override one value, e.g. --set controller.est_scale=0.5 (repeatable)"),
]
QuietOption = Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar, only the summary line")]
OverwriteOption = Annotated[
    bool,
    typer.Option("--overwrite", help="replace earlier closedchain results in the output folder (only files closedchain "
                 "wrote there; anything else is kept)"),
]


def _fail(message: str, code: int = 2) -> None:
    # messages quote user input and list forms such as [a, b, ...]: print them as text, not as rich markup
    err_console.print(f"[bold red]error:[/] {escape(message)}", highlight=False)
    raise typer.Exit(code)


@contextlib.contextmanager
def _terminate_as_interrupt():
    """Within the block, SIGTERM (a scheduler's stop, `kill`) interrupts like Ctrl-C, so that clean-up runs."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt
    try:
        previous = signal.signal(signal.SIGTERM, interrupt)
    except ValueError:  # not the main thread: leave signals alone
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


RUN_SHARE = 0.8
"""Share of a run command's progress bar that the simulation fills; writing files and figures fills the rest."""


class _LazyProgress:
    """A progress bar that appears only once a run has taken more than a second."""

    def __init__(self, label: str, quiet: bool):
        self.label = label
        self.quiet = quiet
        self.start = time.perf_counter()
        self.bar: Progress | None = None
        self.task = None

    def __call__(self, fraction: float) -> None:
        if self.quiet:
            return
        if self.bar is None:
            if time.perf_counter() - self.start < 1.0:
                return
            # drawn at each update, not from a refresh thread: the figures are drawn in forked processes, which a
            # running thread would rule out (closedchain.drawing)
            self.bar = Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                                TimeRemainingColumn(), console=err_console, transient=True, auto_refresh=False)
            self.bar.start()
            self.task = self.bar.add_task(self.label, total=1.0)
        self.bar.update(self.task, completed=fraction, refresh=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


PlantOption = Annotated[
    str | None, typer.Option("--plant", help="rigid (our constrained model) or mujoco (the exported MJCF model)")
]


def _plant_overrides(plant: str | None) -> list[str]:
    if plant is None:
        return []
    if plant not in ("rigid", "mujoco"):
        _fail(f"--plant {plant!r}: allowed are rigid and mujoco")
    return [f"simulation.plant='{plant}'"]


NNWeightsOption = Annotated[
    Path | None,
    typer.Option("--nn-weights", help="start the neural compensator from these weights (.npz); planar: implies the NN "
                 "controller; spatial: the scenario's controller.type must have a net"),
]


def _nn_overrides(weights: Path | None, kind: str | None = "computed_torque_nn") -> list[str]:
    """The overrides of ``--nn-weights``: the weights, and ``controller.type`` set to ``kind`` unless it is None."""
    if weights is None:
        return []
    return ([] if kind is None else [f"controller.type={kind!r}"]) + [f"controller.nn.weights={json.dumps(str(weights))}"]


def _check_spatial_net(system) -> None:
    """``--nn-weights`` of a spatial scenario: refused by name where its controller has no net."""
    from .spatial.controllers import SPATIAL_NETS

    kind = system.scenario.controller.type
    if kind not in SPATIAL_NETS:
        _fail(f"--nn-weights starts a net, but controller.type {kind!r} has none; the spatial controllers with a net "
              f"are {', '.join(SPATIAL_NETS)} (e.g. --set controller.type='{next(iter(SPATIAL_NETS))}')")


SPATIAL_COMMANDS = ("run", "train", "sweep", "show", "list", "fields", "compare-plants", "compare-controllers",
                    "export-mjcf", "animate", "replay", "plot", "reproduce spatial")
"""The commands that take spatial scenarios (kind = "spatial") or their run folders so far (``reproduce spatial``
runs the built-in spatial-two-arm)."""


def _refuse_spatial(name: str) -> None:
    _fail(f"scenario {name!r} is spatial (kind = \"spatial\"): so far only {', '.join(SPATIAL_COMMANDS)} take "
          "spatial scenarios; this command takes planar ones")


def _system(scenario: str, overrides: list[str] | None, *, spatial: bool = False):
    if not spatial:  # before the overrides, which may only make sense for a planar scenario
        try:
            raw = raw_scenario(scenario)
        except ScenarioError as exc:
            _fail(str(exc))
        if raw.get("kind") == "spatial":
            _refuse_spatial(str(raw.get("name", scenario)))
    try:
        system = compile_scenario(load_scenario(scenario, overrides or []))
    except ScenarioError as exc:
        _fail(str(exc))
    if _is_spatial(system) and not spatial:
        _refuse_spatial(system.scenario.name)
    return system


def _is_spatial(system) -> bool:
    return getattr(system.scenario, "kind", "planar") == "spatial"


def _run_spatial(system, out: Path, quiet: bool, overwrite: bool) -> None:
    """`closedchain run` of a spatial scenario (a :class:`closedchain.spatial.scenario.SpatialSystem`): the
    compiled loop, then the run folder."""
    from .spatial.controllers import simulate_system, spatial_controller
    from .spatial.output import write_spatial_run

    _check_out(out, overwrite)
    try:
        spatial_controller(system)  # a net's weights that cannot be used are refused before anything runs
    except ScenarioError as exc:
        _fail(str(exc))
    if not quiet:
        err_console.print(f"{system.scenario.name}: simulating {system.settings.duration:g} s", highlight=False)
    result, controller = simulate_system(system)
    try:
        metrics = write_spatial_run(result, system, out, overwrite=overwrite, controller=controller)
    except OutputError as exc:
        _fail(str(exc))
    _finish_run(system.scenario.name, metrics, out, result.completed)


def _controller(system):
    try:
        return build_controller(system)
    except ScenarioError as exc:
        _fail(str(exc))


def _check_out(out: Path, overwrite: bool) -> None:
    """Refuse an output folder before anything runs (see closedchain.output.check_output_folder)."""
    try:
        check_output_folder(out, overwrite=overwrite)
    except OutputError as exc:
        _fail(str(exc))


def _run_and_write(system, out: Path, quiet: bool, label: str, overwrite: bool = False):
    _check_out(out, overwrite)
    controller = _controller(system)
    bar = _LazyProgress(label, quiet)
    try:
        # the files and figures take a while too: the bar reaches 100 % when they are written
        result = run_system(system, controller=controller, progress=lambda f: bar(RUN_SHARE * f))
        metrics = write_run(result, system, out, controller=controller, overwrite=overwrite)
        bar(1.0)
    except OutputError as exc:
        _fail(str(exc))
    finally:
        bar.close()
    return result, metrics


def _nan_event(metrics: dict) -> dict | None:
    return next((ev for ev in metrics["events"] if ev["kind"] == "nan"), None)


NAN_CAUSES = ("gains too high for the control interval, a time step too large for the model, a controller whose "
              "torque is not finite (e.g. a net with non-finite weights), or a motion the arms cannot follow")
"""What usually makes a run's state blow up, for the message of a run that ends in NaN."""


def _summary(name: str, metrics: dict, out: Path) -> str:
    nan = _nan_event(metrics)
    if nan is not None:
        # the errors before a blow-up describe the blow-up, not the controller: no numbers from it
        return (f"{name}: the state became non-finite at t = {nan['t']:.3f} s and the run ended there; likely "
                f"causes: {NAN_CAUSES}; contact held: no -> {out}")
    if "max_orientation_error" in metrics:  # a spatial run (closedchain.spatial.run.spatial_metrics)
        parts = [f"{name}: max |e_p| {metrics['max_position_error'] * 1e3:.3f} mm",
                 f"max |e_R| {metrics['max_orientation_error'] * 1e3:.3f} mrad"]
        if metrics["max_abs_internal_force_error"] is not None:
            parts.append(f"max |y - y_d| {metrics['max_abs_internal_force_error']:.4f} N, N m")
    else:
        err = metrics["max_abs_error"]
        parts = [f"{name}: max |e_x| {err['x'] * 1e3:.3f} mm, max |e_y| {err['y'] * 1e3:.3f} mm"]
        if metrics["max_abs_internal_force_error"] is not None:
            parts.append(f"max |F - f_d| {metrics['max_abs_internal_force_error']:.4f} N")
        if metrics["min_friction_margin"] is not None:
            parts.append(f"min margin {metrics['min_friction_margin']:.3f} N")
    parts.append(f"contact held: {'yes' if metrics['contact_held'] else 'no'}")
    parts.append(f"-> {out}")
    return ", ".join(parts)


def _finish_run(name: str, metrics: dict, out: Path, completed: bool) -> None:
    """After `closedchain run` wrote its folder: the events, the summary line, and exit code 1 for a run that
    ended early (NaN, or its first event with on_event = "stop")."""
    _report_events(metrics)
    console.print(_summary(name, metrics, out), highlight=False)
    if not completed:
        if _nan_event(metrics) is not None:
            _fail(f"the run ended in NaN at t = {metrics['t_end']:.3f} s; see metrics.json", 1)
        first = metrics["events"][0]
        _fail(f"the run stopped at t = {metrics['t_end']:.3f} s at its first event ({first['kind']}), as "
              "simulation.on_event = 'stop' asks; see metrics.json", 1)


def _report_events(metrics: dict) -> None:
    if metrics.get("figures_error"):
        err_console.print(f"[yellow]warning:[/] no figures ({escape(metrics['figures_error'])}); the other files are "
                          "complete", highlight=False)
    for ev in metrics["events"]:
        arm = f" (arm {ev['arm']})" if ev["arm"] else ""
        err_console.print(f"[yellow]event[/] {ev['kind']}{arm} first at t = {ev['t']:.3f} s", highlight=False)


def _metrics_table(title: str, first_column: str, rows: list[tuple[str, dict]]) -> Table:
    """The key metrics of several runs: max |e_x|, |e_y|, |e_psi|, max internal-force error, margin, held."""
    tab = Table(title=title, box=box.SIMPLE_HEAD)
    tab.add_column(first_column, no_wrap=True)
    for col in ("e_x mm", "e_y mm", "e_psi mrad", "F-f_d N", "margin N", "held"):
        tab.add_column(col, justify="right", no_wrap=True)
    for label, m in rows:
        err = m["max_abs_error"]
        force = m["max_abs_internal_force_error"]
        margin = m["min_friction_margin"]
        nan = _nan_event(m)
        if nan is not None:
            tab.add_row(label, f"NaN at t = {nan['t']:.3f} s", "", "", "", "", "no")
            continue
        tab.add_row(
            label, f"{err['x'] * 1e3:.3f}", f"{err['y'] * 1e3:.3f}", f"{err['psi'] * 1e3:.3f}",
            "-" if force is None else f"{force:.4f}", "-" if margin is None else f"{margin:.3f}",
            "yes" if m["contact_held"] else "no",
        )
    return tab


@app.command("list")
def list_scenarios() -> None:
    """List the built-in scenarios."""
    for name in builtin_names("all"):
        data = raw_scenario(name)
        kind = " [dim](spatial)[/]" if data.get("kind") == "spatial" else ""
        if kind:
            from .spatial.scenario import missing_extra
            extra = missing_extra(data)
            hint = escape(f"(needs the {extra} extra: pip install 'closedchain[{extra}]')")
            kind += f" [yellow]{hint}[/]" if extra else ""
        console.print(f"[bold]{name}[/]{kind}  {escape(data.get('description', ''))}", highlight=False)


@app.command()
def fields(prefix: Annotated[str, typer.Argument(help="only keys that start with this, e.g. controller.nn")] = "",
           spatial: Annotated[bool, typer.Option("--spatial", help="the fields of spatial scenarios")] = False) -> None:
    """List every scenario field: key, type, default, allowed values and meaning (with its unit)."""
    from .scenario.fields import field_rows

    rows = field_rows(prefix, "spatial" if spatial else "planar")
    if not rows:
        _fail(f"no scenario field starts with {prefix!r}; `closedchain fields` lists them all")
    tab = Table(box=box.SIMPLE_HEAD)
    for col in ("key", "type", "default", "allowed", "description"):
        tab.add_column(col, overflow="fold")
    for row in rows:
        tab.add_row(*(escape(str(c)) for c in row))
    console.print(tab)


@app.command()
def show(scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")], set_: SetOption = None) -> None:
    """Print the resolved scenario (every default filled in) as TOML."""
    try:
        sc = load_scenario(scenario, set_ or [])
    except ScenarioError as exc:
        _fail(str(exc))
    print(resolved_scenario_toml(sc), end="")


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")],
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="run folder (default results/runs/<name>)")] = None,
    nn_weights: NNWeightsOption = None,
    plant: PlantOption = None,
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Simulate a scenario and write trajectory.csv, metrics.json, scenario.toml and figures."""
    spatial = _raw_kind(scenario) == "spatial"  # a spatial scenario names its net's controller itself
    nets = _nn_overrides(nn_weights, None if spatial else "computed_torque_nn")
    system = _system(scenario, nets + _plant_overrides(plant) + (set_ or []), spatial=True)
    out = out or Path("results") / "runs" / system.scenario.name
    if _is_spatial(system):
        if nn_weights is not None:
            _check_spatial_net(system)
        _run_spatial(system, out, quiet, overwrite)
        return
    result, metrics = _run_and_write(system, out, quiet, system.scenario.name, overwrite)
    _finish_run(system.scenario.name, metrics, out, result.completed)


@app.command()
def replay(
    run_dir: Annotated[Path, typer.Argument(help="a run folder written by `closedchain run`")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder for the replay (default RUN_DIR/replay)")] = None,
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Replay a run from its folder and compare with the recorded trajectory (planar: its torque history open loop;
    spatial: its scenario rerun closed loop, which must give the folder's trajectory bit for bit)."""
    if _raw_kind(str(Path(run_dir) / "scenario.toml")) == "spatial":
        _replay_spatial(run_dir, out, overwrite)
        return
    try:
        run = load_run(run_dir)  # the checked reader: a broken folder is refused before anything runs
        tau = run.torque_history()
    except ScenarioError as exc:
        _fail(str(exc))
    system = run.system
    if tau.shape[0] != system.settings.n_ctrl:
        _fail(f"{run_dir}: the run stopped early; only complete runs can be replayed")
    out = out or Path(run_dir) / "replay"
    _check_out(out, overwrite)
    bar = _LazyProgress("replay", quiet)
    try:
        result = replay_run(system, tau, progress=bar)
    finally:
        bar.close()
    write_run(result, system, out, overwrite=overwrite)
    nz = system.model.nz  # q and the object pose (x, y, psi); the file holds them exactly (17 digits)
    diff = np.nanmax(np.abs(result.rec.z[:, :nz] - run.result.rec.z[:, :nz]))
    console.print(f"replay -> {out}: max |difference| in q and object pose = {diff:.3g}", highlight=False)


def _replay_spatial(run_dir: Path, out: Path | None, overwrite: bool) -> None:
    """`closedchain replay` of a spatial run folder: its scenario.toml (and the learned files it names) run again
    in the compiled loop, written to ``out`` and compared with the folder entry by entry; exit 1 where they differ."""
    from .spatial.output import load_spatial_run, rerun, reproduction, write_spatial_run

    try:
        run = load_spatial_run(run_dir)  # the checked reader: a broken folder is refused before anything runs
        out = out or Path(run_dir) / "replay"
        _check_out(out, overwrite)
        result, controller = rerun(run)  # a learned file the scenario names that is gone is refused here
        write_spatial_run(result, run.system, out, overwrite=overwrite, controller=controller)
    except (ScenarioError, OutputError) as exc:
        _fail(str(exc))
    check = reproduction(result, run)
    same = "bit for bit the same" if check["identical"] else "NOT the same"
    console.print(f"replay -> {out}: the scenario rerun closed loop; max |difference| in q and object pose = "
                  f"{check['max_state_difference']:.3g}; {same} as {run_dir}", highlight=False)
    if check["identical"]:
        return
    cols = check["columns"]
    what = []
    if cols:
        listed = ", ".join(cols[:6]) + (", ..." if len(cols) > 6 else "")
        what.append(f"trajectory.csv differs in {len(cols)} column{'s' if len(cols) > 1 else ''} ({listed})")
    if not check["metrics_equal"]:
        what.append("metrics.json differs")
    if check["rows"][0] != check["rows"][1]:
        what.append(f"the rerun has {check['rows'][0]} rows, the folder {check['rows'][1]}")
    _fail(f"{run_dir}: the rerun does not reproduce the folder: {'; '.join(what)}", 1)


@app.command()
def table(
    scenarios: Annotated[list[str], typer.Argument(help="built-in names or .toml files")],
    set_: SetOption = None,
    out: Annotated[Path, typer.Option("--out", "-o", help="parent folder; each run goes to OUT/<name>")] = Path(
        "results/table"),
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Run several scenarios and print a table of their key metrics."""
    systems = [_system(name, set_) for name in scenarios]
    for system in systems:
        _check_out(out / system.scenario.name, overwrite)
    rows = []
    for system in systems:
        name = system.scenario.name
        rows.append((name, _run_and_write(system, out / name, quiet, name, overwrite)[1]))
    console.print(_metrics_table("maximum errors and smallest friction margin over each run", "scenario", rows))
    console.print(f"run folders under {out}/", highlight=False)


def _raw_kind(scenario: str) -> str:
    """The ``kind`` of a scenario before it is validated ("planar" where it names none, or cannot be read: the
    planar path then says why)."""
    try:
        return str(raw_scenario(scenario).get("kind", "planar"))
    except ScenarioError:
        return "planar"


def _train_trials(system, controller, trials: int, out: Path | None, overwrite: bool, quiet: bool, write,
                  extra=None):
    """The trials of `closedchain train` and their folder: ``write(learned, system, folder, ...)`` writes the trial
    folders, the learned file of the last trial goes beside them, and ``extra(learned, system, folder)`` adds what
    else it draws (the learning-curve figure); returns (the trials, the folder)."""
    out = out or Path("results") / f"{system.scenario.name}-train"
    _check_out(out, overwrite)
    bar = _LazyProgress("training", quiet)
    try:
        learned = run_trials(system, controller, trials, progress=lambda k, f: bar((k - 1 + f) / trials))
    finally:
        bar.close()
    try:
        with staged_folder(out, overwrite=overwrite, what=f"training of {system.scenario.name}") as tmp:
            write(learned, system, tmp, prefix="trial-", figures="last")
            # what the last trial ended with, beside the trial folders (the same file as in trial-<N>/)
            shutil.copyfile(tmp / f"trial-{trials}" / controller.learned_file, tmp / controller.learned_file)
            if extra is not None:
                extra(learned, system, tmp)
    except OutputError as exc:
        _fail(str(exc))
    return learned, out


def _learning_curve_figure(learned, system, folder: Path) -> None:
    """``learning_curve.png`` of `closedchain train` (planar or spatial trials) into ``folder``."""
    # a spatial scenario names no plant: its trials run on our chain in the compiled loop, the rigid plant
    plant = getattr(system.scenario.simulation, "plant", "rigid")
    plot_learning_curve(learned.learning_curve(), plant=plant).savefig(folder / "learning_curve.png", dpi=120)


def _train_spatial(scenario: str, trials: int, set_: list[str] | None, out: Path | None, nn_weights: Path | None,
                   learner: str, overwrite: bool, quiet: bool) -> None:
    """`closedchain train` of a spatial scenario: a spatial learning controller over trials, one spatial run
    folder per trial (with what it started and ended with) and learning_curve.csv."""
    from .spatial.controllers import SPATIAL_LEARNERS, SPATIAL_NETS, spatial_controller
    from .spatial.output import write_spatial_trials

    if learner not in SPATIAL_LEARNERS:
        _fail(f"--learner {learner!r}: for a spatial scenario allowed are {', '.join(SPATIAL_LEARNERS)}")
    kind = SPATIAL_LEARNERS[learner]
    if nn_weights is not None and kind not in SPATIAL_NETS:
        _fail(f"--nn-weights starts a net: it needs a --learner with one "
              f"({', '.join(k for k, v in SPATIAL_LEARNERS.items() if v in SPATIAL_NETS)})")
    system = _system(scenario, [f"controller.type='{kind}'"] + _nn_overrides(nn_weights, kind) + (set_ or []),
                     spatial=True)
    if system.scenario.controller.type != kind:
        _fail(f"controller.type = {system.scenario.controller.type!r}: --learner {learner} trains {kind!r}")
    try:
        controller = spatial_controller(system)
    except ScenarioError as exc:
        _fail(str(exc))
    learned, out = _train_trials(system, controller, trials, out, overwrite, quiet, write_spatial_trials,
                                 _learning_curve_figure)
    rows = [(str(k), m) for k, m in enumerate(learned.metrics, start=1)]
    console.print(_spatial_table(f"learning curve of {system.scenario.name} (maxima over each trial)", "trial", rows))
    console.print(f"trained {controller.learned_what} -> {out / controller.learned_file}", highlight=False)


def _spatial_table(title: str, first_column: str, rows: list[tuple[str, dict]]) -> Table:
    """Spatial runs' metrics, one row each: position and orientation error, internal wrench error, grasp held."""
    tab = Table(title=title, box=box.SIMPLE_HEAD)
    for col in (first_column, "e_p mm", "e_R mrad", "y-y_d N, N m", "held"):
        tab.add_column(col, justify="right", no_wrap=True)
    for label, m in rows:
        force = m["max_abs_internal_force_error"]
        tab.add_row(label, f"{m['max_position_error'] * 1e3:.3f}", f"{m['max_orientation_error'] * 1e3:.3f}",
                    "-" if force is None else f"{force:.4f}", "yes" if m["contact_held"] else "no")
    return tab


@app.command()
def train(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")],
    trials: Annotated[int, typer.Option("--trials", "-n", min=1, help="number of trials")] = 10,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder (default results/<name>-train)")] = None,
    nn_weights: NNWeightsOption = None,
    learner: Annotated[str, typer.Option(
        "--learner", help="nn (the paper's neural compensator), rc (reference compensation), lewis (Lewis's stable "
        "tuning), adaptive (Slotine-Li adaptive computed torque) or ilc (iterative learning control)")] = "nn",
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Train a learning controller over repeated trials of a scenario (what it learned kept between trials)."""
    if _raw_kind(scenario) == "spatial":
        _train_spatial(scenario, trials, set_, out, nn_weights, learner, overwrite, quiet)
        return
    if learner not in LEARNERS:
        _fail(f"--learner {learner!r}: allowed are {', '.join(LEARNERS)}")
    kind = LEARNERS[learner]
    if nn_weights is not None and kind not in NETS:
        _fail(f"--nn-weights starts a net: it needs a --learner with one ({', '.join(k for k, v in LEARNERS.items() if v in NETS)})")
    system = _system(scenario, [f"controller.type='{kind}'"] + _nn_overrides(nn_weights, kind) + (set_ or []))
    controller = _controller(system)
    learned, out = _train_trials(system, controller, trials, out, overwrite, quiet, write_trials,
                                 _learning_curve_figure)
    rows = [(str(k), m) for k, m in enumerate(learned.metrics, start=1)]
    console.print(_metrics_table(f"learning curve of {system.scenario.name} (maxima over each trial)", "trial", rows))
    console.print(f"trained {controller.learned_what} -> {out / controller.learned_file}", highlight=False)


@app.command()
def reproduce(
    target: Annotated[str, typer.Argument(help="what to reproduce: paper (the planar paper) or spatial (its general "
                                          "case: two 6-joint arms in space, spatial-two-arm)")],
    trials: Annotated[int, typer.Option("--trials", "-n", min=1, help="NN trials")] = 10,
    duration: Annotated[float | None, typer.Option("--duration", help="simulated time per run [s]")] = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="output folder (default results/<target>)")] = None,
    plant: PlantOption = None,
    mujoco_check: Annotated[
        bool, typer.Option("--mujoco/--no-mujoco", help="also run every run (both CT runs and the NN trials) on MuJoCo")
    ] = True,
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Reproduce the paper: CT perfect and half model, then half model + NN over trials, with report.md (target
    paper; spatial: the same on two 6-joint arms in space, plus iterative learning control beyond the paper)."""
    if target not in TARGETS:
        _fail(f"unknown target {target!r}: allowed are {', '.join(TARGETS)}")
    spatial = target == "spatial"
    if spatial and plant is not None:
        _fail("--plant: the spatial reproduction runs on our chain and, with --mujoco (the default), again on MuJoCo; "
              "--plant is for the target paper")
    out = Path("results") / target if out is None else out
    overrides = _plant_overrides(plant)
    bar = _LazyProgress("reproduction", quiet)
    labels = stages(trials, mujoco_check, target=target)
    total = len(labels) - 1 + FIGURES_WEIGHT  # the figures and the animation weigh like a few runs

    def report_progress(label: str, fraction: float) -> None:
        i = labels.index(label)
        bar((i + fraction * (FIGURES_WEIGHT if label == "figures" else 1.0)) / total)

    try:
        report = (reproduce_spatial if spatial else reproduce_paper)(
            out, trials=trials, duration=duration, overrides=overrides, mujoco_check=mujoco_check,
            overwrite=overwrite, progress=report_progress,
        )
    except ScenarioError as exc:
        _fail(str(exc))
    finally:
        bar.close()
    if spatial:
        rows = [(label, json.loads((out / key / "metrics.json").read_text()))
                for key, label in spatial_run_labels(trials, SPATIAL_BEYOND)]
        console.print(_spatial_table("reproduction of the paper's general case in space: maxima over each run", "run",
                                     rows))
    else:
        rows = [(label, json.loads((out / key / "metrics.json").read_text())) for key, label in run_labels(trials)]
        console.print(_metrics_table("reproduction of Pajaziti & Kopacek (1998): maxima over each run", "run", rows))
    console.print(f"report -> {report}", highlight=False)


@app.command("export-mjcf")
def export_mjcf_command(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")],
    set_: SetOption = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="file to write (default: standard output)")] = None,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="replace an earlier export at --output")] = False,
) -> None:
    """Write the scenario as a MuJoCo MJCF model (planar: joints arm<i>_joint<j>, then object_x, object_y,
    object_rot; spatial: arm<i>_joint<j>, then the object's free joint, welds arm<i>_weld)."""
    system = _system(scenario, set_, spatial=True)
    if _is_spatial(system):
        from .compare import spatial_mjcf

        xml = spatial_mjcf(system)
    else:
        xml = export_mjcf(system)
    if output is None:
        print(xml, end="")
        return
    try:
        write_file(output, xml, overwrite=overwrite, marker=MJCF_MARKER)
    except OutputError as exc:
        _fail(str(exc))
    console.print(f"MJCF -> {output}", highlight=False)


@app.command("compare-controllers")
def compare_controllers_command(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file (planar or spatial)")],
    controllers: Annotated[str | None, typer.Option(
        "--controllers", help=f"comma-separated, of: {', '.join(CONTROLLERS)}; for a spatial scenario of: "
        f"{', '.join(SPATIAL_ENTRIES)} (default: all)")] = None,
    trials: Annotated[int, typer.Option("--trials", help="trials of each learning controller")] = 10,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder (default results/<name>-controllers)")] = None,
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
) -> None:
    """Every chosen controller on the scenario and its fixed variations: leaderboard.csv, .md and .png."""
    system = _system(scenario, set_, spatial=True)  # validate before running anything
    try:
        names = parse_controllers(controllers, spatial=_is_spatial(system))
    except ScenarioError as exc:
        _fail(str(exc))
    out = out or Path("results") / f"{system.scenario.name}-controllers"
    _check_out(out, overwrite)
    bar = _LazyProgress("controllers", quiet)
    try:
        rows = compare_controllers(scenario, names, trials=trials, overrides=set_ or [],
                                   progress=lambda done, total: bar(RUN_SHARE * done / total))
        records = write_leaderboard(rows, system.scenario.name, out, overwrite=overwrite)
    except ScenarioError as exc:
        _fail(str(exc))
    finally:
        bar.close()
    if not quiet:
        tab = Table(title=f"controllers on {system.scenario.name}: max position error of the last trial [mm]")
        suite = list(dict.fromkeys(r["variation"] for r in records))
        tab.add_column("controller")
        for variation in suite:
            tab.add_column(variation, justify="right")
        for name in names:
            cells = []
            for variation in suite:
                r = next(r for r in records if r["controller"] == name and r["variation"] == variation)
                held = "" if r["contact_held"] else " (lost)"
                cells.append(f"{r['max_position_error'] * 1e3:.3f}{held}")
            tab.add_row(name, *cells)
        console.print(tab)
    console.print(f"leaderboard -> {out}", highlight=False)


@app.command("compare-plants")
def compare_plants_command(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")],
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder (default results/<name>-plants)")] = None,
    overwrite: OverwriteOption = False,
    quiet: QuietOption = False,
    study: Annotated[bool, typer.Option(
        "--study", help="instead: MuJoCo in closed loop over contact time constant x MuJoCo timestep (spatial: the "
        "welds' time constant), against our plant (study.csv, study.png; default folder results/<name>-plant-study)")] = False,
) -> None:
    """Our plant against MuJoCo: the same torques open loop, and closed loop on both (planar and spatial
    scenarios; --study: over the contact and weld time constant x MuJoCo timestep, spatial: the welds')."""
    system = _system(scenario, set_, spatial=True)  # validate before running anything
    spatial = _is_spatial(system)
    out = out or Path("results") / f"{system.scenario.name}-plant{'-study' if study else 's'}"
    _check_out(out, overwrite)
    if study:
        _plant_study(system, scenario, set_ or [], out, overwrite=overwrite, quiet=quiet)
        return
    if not quiet:
        err_console.print(f"{system.scenario.name}: {system.settings.duration:g} s on our plant, then twice on MuJoCo",
                          highlight=False)
    try:
        cmp, systems = compare_plants(scenario, set_ or [])
        summary = write_comparison(cmp, systems, out, overwrite=overwrite)
    except ScenarioError as exc:
        _fail(str(exc))
    for key, title in (("open_loop", "same torque history on both plants (open loop)"),
                       ("closed_loop", "each plant in closed loop with the same controller")):
        part = summary[key]
        tab = Table(title=title)
        tab.add_column("t s", justify="right")
        # spatial: the welds hold the plants to micrometres, so the table is in µm and µrad
        scale, units = (1e6, ("|dp| µm", "angle µrad")) if spatial else (1e3, ("|dx, dy| mm", "|dpsi| mrad"))
        tab.add_column(units[0], justify="right")
        tab.add_column(units[1], justify="right")
        for row in part["pose_difference"]:
            tab.add_row(f"{row['t']:.2f}", f"{row['position'] * scale:.4f}", f"{row['angle'] * scale:.4f}")
        console.print(tab)
        if spatial:
            console.print(f"  max weld force difference {part['max_force_difference']:.4f} N, moment "
                          f"{part['max_moment_difference']:.4f} N m; largest |dp| {part['max_position_difference']:.3g} m, "
                          f"angle {part['max_angle_difference']:.3g} rad", highlight=False)
            continue
        slip = part["slip"][0]["t"] if part["slip"] else None
        lost = part["contact_lost"][0]["t"] if part["contact_lost"] else None
        console.print(
            f"  max contact-force difference {part['max_force_difference']:.4f} N; MuJoCo max slip speed "
            f"{part['max_slip_speed'] * 1e3:.3f} mm/s; slip first at "
            f"{'-' if slip is None else f'{slip:.3f} s'}; contact lost first at {'-' if lost is None else f'{lost:.3f} s'}",
            highlight=False,
        )
    if spatial:
        _print_agreement(summary["agreement"])
    else:
        _print_friction_prediction(summary["friction_prediction"])
    console.print(f"comparison -> {out}", highlight=False)


def _print_agreement(agreement: dict) -> None:
    """Where the spatial closed-loop runs should agree (compare.agreement_bound) and how far apart they are."""
    verdict = "within" if agreement["within"] else "[red]NOT within[/]"
    console.print(
        f"closed loop: |dp| {agreement['max_position_difference']:.3g} m, angle {agreement['max_angle_difference']:.3g} "
        f"rad; the welds' softness allows {agreement['position']:.3g} m and {agreement['orientation']:.3g} rad "
        f"(largest miss {agreement['weld_miss'][0]:.3g} m/s^2, {agreement['weld_miss'][1]:.3g} rad/s^2, times "
        f"{agreement['impulse_l1'][0]:.3g} s^2 of the PD law): {verdict}")


def _print_friction_prediction(prediction: dict) -> None:
    """Our plant's friction-cone events against where MuJoCo's palms slide (compare.friction_prediction)."""
    if not prediction["closed_loop"]:
        return
    tab = Table(title="friction: where our plant leaves the cone, against where MuJoCo's palm slides")
    for col in ("MuJoCo run", "palm", "ours: leaves cone s", "MuJoCo: slides s", "MuJoCo: slip mm",
                "MuJoCo: contact lost s", "agree"):
        tab.add_column(col, justify="right")
    for key, label in (("open_loop", "same torques"), ("closed_loop", "closed loop")):
        for row in prediction[key]:
            tab.add_row(label, str(row["palm"]), seconds_text(row["rigid_leaves_cone_t"]), seconds_text(row["mujoco_slips_t"]),
                        f"{row['mujoco_slip_distance'] * 1e3:.3f}", seconds_text(row["mujoco_contact_lost_t"]),
                        "yes" if row["agree"] else "no")
    console.print(tab)


def _plant_study(system, scenario: str, sets: list[str], out: Path, *, overwrite: bool, quiet: bool) -> None:
    bar = _LazyProgress("plant study", quiet)
    n = len(STUDY_TIME_CONSTANTS) * len(STUDY_SUBSTEPS)
    try:
        rows = plant_study(scenario, sets, progress=lambda done, total: bar(RUN_SHARE * done / total))
        write_study(rows, system.scenario.name, out, overwrite=overwrite)
    except ScenarioError as exc:
        _fail(str(exc))
    finally:
        bar.close()

    def num(v, scale=1.0, fmt=".3f"):
        return "-" if v is None or not np.isfinite(v) else format(v * scale, fmt)

    spatial = _is_spatial(system)

    def middle(r) -> tuple[str, ...]:
        """The columns between "done" and "wall s"; a diverged run's numbers describe the divergence: "-"."""
        if spatial:
            cells = (num(r["max_position_difference"], 1e6), num(r["position_bound"], 1e6),
                     num(r["max_angle_difference"], 1e6), num(r["orientation_bound"], 1e6),
                     "yes" if r["within_bound"] else "no", num(r["max_force_difference"], fmt=".4f"))
        else:
            cells = ("yes" if r["contact_held"] else "no", num(r["max_position_difference"], 1e3),
                     num(r["max_abs_internal_force_error"]), num(r["max_abs_internal_force_error_interval"]),
                     num(r["max_slip_distance"], 1e3))
        return cells if r["completed"] else tuple(c if c in ("yes", "no") else "-" for c in cells)

    tab = Table(title=f"MuJoCo against our plant, closed loop: {n} settings")
    columns = (("|dp| µm", "bound µm", "angle µrad", "bound µrad", "within", "weld dF N") if spatial
               else ("held", "|dp| mm", "|F-f_d| N", "interval N", "slip mm"))
    for col in ("tau ms", "step ms", "done", *columns, "wall s"):
        tab.add_column(col, justify="right")
    for r in rows:
        tab.add_row(f"{r['time_constant_s'] * 1e3:g}", f"{r['mujoco_timestep_s'] * 1e3:g}",
                    "yes" if r["completed"] else "no", *middle(r), num(r["wall_time_s"], fmt=".2f"))
    if not quiet:
        console.print(tab)
    console.print(f"plant study -> {out}", highlight=False)


@app.command()
def sweep(
    scenario: Annotated[str, typer.Argument(help="built-in name or .toml file")],
    vary: Annotated[
        list[str] | None,
        typer.Option("--vary", metavar="KEY=SPEC", help="KEY=SPEC: [a, b, ...], linspace(a,b,k), range(a,b,step), uniform(a,b), "
                     "normal(mean,std), loguniform(a,b) (repeatable)"),
    ] = None,
    n: Annotated[int, typer.Option("--n", help="runs per grid point for sampled keys")] = 100,
    seed: Annotated[int, typer.Option("--seed", help="seed of the sampled values")] = 0,
    set_: SetOption = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder (default results/<name>-sweep)")] = None,
    backend: Annotated[str, typer.Option("--backend", help="local (all cores) or ray")] = "local",
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address (default: a local Ray)")] = None,
    chunk: Annotated[int, typer.Option("--chunk", min=1, help="runs per chunk (unit of resuming and of Ray tasks)")] = 64,
    keep_trajectories: Annotated[
        str | None, typer.Option("--keep-trajectories", help="run numbers whose full run folders are kept, e.g. 0,5,17")
    ] = None,
    fresh: Annotated[bool, typer.Option("--fresh", help="discard an earlier sweep in --out instead of resuming")] = False,
    quiet: QuietOption = False,
) -> None:
    """Run a scenario many times with values varied: one row per run, a summary and figures."""
    try:
        varies = [parse_vary(v) for v in vary or []]
        if not varies:
            _fail("sweep: give at least one --vary KEY=SPEC")
        name = load_scenario(scenario, set_ or []).name  # planar or spatial: both sweep
        keep = [int(x) for x in keep_trajectories.split(",")] if keep_trajectories else []
    except ScenarioError as exc:
        _fail(str(exc))
    except ValueError:
        _fail(f"--keep-trajectories {keep_trajectories!r}: expected run numbers separated by commas")
    out = out or Path("results") / f"{name}-sweep"
    bar = None if quiet else Progress(TextColumn("sweep"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                                       TextColumn("{task.fields[rate]:.1f} runs/s"), TimeRemainingColumn(),
                                       console=err_console, transient=True)
    task = None

    def report(done: int, total: int, rate: float) -> None:
        nonlocal task
        if bar is None:
            return
        if task is None:
            bar.start()
            task = bar.add_task("sweep", total=total, rate=0.0)
        bar.update(task, completed=done, rate=rate)

    try:
        with _terminate_as_interrupt():
            summary = run_sweep(scenario, varies, out, n=n, seed=seed, overrides=set_ or [], backend=backend,
                                address=address, chunk_size=chunk, keep_trajectories=keep, fresh=fresh,
                                progress=report)
    except ScenarioError as exc:
        _fail(str(exc))
    except KeyboardInterrupt:
        if bar is not None:
            bar.stop()
        _fail(f"interrupted; the finished chunks of runs are kept in {out / 'partial.csv'}: run the same command "
              "again to resume", 130)
    finally:
        if bar is not None:
            bar.stop()
    rate = summary.get("grasp_kept_rate")
    pos = summary.get("max_position_error_percentiles")
    parts = [f"{summary['runs']} runs ({summary['invalid_runs']} invalid"]
    if summary.get("diverged_runs"):
        parts[0] += f", {summary['diverged_runs']} ended in NaN"
    parts[0] += ")"
    parts.append(f"grasp kept in {'-' if rate is None else f'{rate * 100:.1f} %'}")
    if pos:
        parts.append(f"max position error median {pos['p50'] * 1e3:.3f} mm, 95th percentile {pos['p95'] * 1e3:.3f} mm")
    else:
        parts.append("no run without NaN to give error percentiles")
    console.print("; ".join(parts) + f" -> {out}", highlight=False)
    if summary.get("figures_error"):
        err_console.print(f"[yellow]warning:[/] the figures could not be drawn ({summary['figures_error']}); "
                          "the table and summary are complete", highlight=False)


RunDirArgument = Annotated[Path, typer.Argument(help="a run folder written by `closedchain run`")]


def _load_run(run_dir: Path):
    """The run folder read back and checked (closedchain.rundir.load_run); exit 2 naming what is wrong."""
    try:
        return load_run(run_dir)
    except ScenarioError as exc:
        _fail(str(exc))


def _load_any_run(run_dir: Path):
    """A planar (closedchain.rundir.load_run) or spatial (closedchain.spatial.output.load_spatial_run) run folder,
    read back and checked; exit 2 naming what is wrong."""
    from .spatial.output import load_spatial_run
    from .spatial.scenario import SpatialSystem

    try:
        system = run_folder_system(run_dir)
        return load_spatial_run(run_dir) if isinstance(system, SpatialSystem) else load_run(run_dir)
    except ScenarioError as exc:
        _fail(str(exc))


def _same_folder(a: Path, b: Path) -> bool:
    return Path(a).resolve() == Path(b).resolve()


@app.command()
def plot(
    run_dir: RunDirArgument,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="folder for the figures (default RUN_DIR, where only the figures closedchain "
                     "wrote are replaced)"),
    ] = None,
    overwrite: OverwriteOption = False,
) -> None:
    """Redraw a run's figures from its folder (planar: errors.png, forces.png, snapshots.png; spatial:
    task_errors.png, internal_wrenches.png, snapshots.png)."""
    from .figures import RUN_FIGURES, save_figures
    from .spatial.output import FIGURES as SPATIAL_FIGURES
    from .spatial.output import SpatialRunFolder, figure_files, save_run_figures

    spatial = _raw_kind(str(Path(run_dir) / "scenario.toml")) == "spatial"
    names = list(SPATIAL_FIGURES.values()) if spatial else list(RUN_FIGURES)
    in_place = out is None or _same_folder(out, run_dir)
    target = Path(run_dir) if in_place else out
    try:  # refuse the destination before reading anything
        if in_place:
            check_adding(target, names)
        else:
            check_output_folder(target, overwrite=overwrite)
    except OutputError as exc:
        _fail(str(exc))
    run = _load_any_run(run_dir) if spatial else _load_run(run_dir)
    if isinstance(run, SpatialRunFolder):
        names = figure_files(run.system)  # the internal wrenches' figure only where the chain has internal wrenches
    staged = (adding_files(target, names) if in_place
              else staged_folder(target, overwrite=overwrite, what=f"figures of the run {run_dir}"))
    try:
        with staged as tmp:
            if isinstance(run, SpatialRunFolder):
                save_run_figures(run, tmp)
            else:
                save_figures(run.result, tmp, object_size=run.object_size)
    except OutputError as exc:
        _fail(str(exc))
    except ValueError as exc:  # e.g. a run that ended at its first step has no time series to draw
        _fail(f"{run_dir}: the figures cannot be drawn: {exc} (nothing was written)")
    console.print(f"figures -> {target}: {', '.join(names)}", highlight=False)


ANIMATION_FORMATS = ("gif", "mp4")


@app.command()
def animate(
    run_dir: RunDirArgument,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="file to write, ending in .gif or .mp4 (default RUN_DIR/animation.gif or "
                     ".mp4; a file closedchain did not write is never replaced)"),
    ] = None,
    format_: Annotated[
        str | None, typer.Option("--format", help="gif or mp4 (default: from the suffix of --out, else gif); mp4 needs "
                                 "ffmpeg")
    ] = None,
    quiet: QuietOption = False,
) -> None:
    """Animate a run from its folder (planar or spatial): the arms and the object over the whole run, in real time
    (spatial: in 3-D, with the internal weld wrenches)."""
    from matplotlib.animation import writers

    from .report_figures import last_finite_time, save_animation
    from .spatial.output import SpatialRunFolder, save_run_animation

    suffix = out.suffix.lower().lstrip(".") if out is not None else None
    if format_ is not None and format_ not in ANIMATION_FORMATS:
        _fail(f"--format {format_!r}: allowed are gif and mp4")
    if out is not None and suffix not in ANIMATION_FORMATS:
        _fail(f"--out {out}: the file name must end in .gif or .mp4")
    if format_ is not None and suffix is not None and format_ != suffix:
        _fail(f"--format {format_} does not match --out {out}; give one of them, or make them agree")
    fmt = format_ or suffix or "gif"
    if fmt == "mp4" and not writers.is_available("ffmpeg"):
        _fail("--format mp4 needs ffmpeg, which matplotlib does not find on this machine (its ffmpeg writer is not "
              "available); install ffmpeg, or write a GIF with --format gif (nothing was written)")
    out = out if out is not None else Path(run_dir) / f"animation.{fmt}"
    try:  # refuse the destination before reading anything
        check_adding(out.parent, [out.name])
    except OutputError as exc:
        _fail(str(exc))
    run = _load_any_run(run_dir)
    bar = _LazyProgress("animation", quiet)
    try:
        with adding_files(out.parent, [out.name]) as tmp:
            if isinstance(run, SpatialRunFolder):
                save_run_animation(run, tmp / out.name, progress=bar)
            else:
                save_animation(run.result, tmp / out.name, t_end=last_finite_time(run.result), title=run.name,
                               object_size=run.object_size, progress=bar)
    except OutputError as exc:
        _fail(str(exc))
    except ValueError as exc:  # e.g. a run with no finite state
        _fail(f"{run_dir}: the animation cannot be drawn: {exc} (nothing was written)")
    finally:
        bar.close()
    console.print(f"animation -> {out}", highlight=False)


def main() -> None:  # pragma: no cover
    app()
