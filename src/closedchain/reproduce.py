"""Reproduce Pajaziti & Kopacek (1998): computed torque with a perfect and a half model, then the half model
plus the online-trained neural compensator over trials, with a Markdown report next to the paper's Figs. 5-8
(:func:`reproduce_paper`); and the paper's general case, two 6-joint arms in space holding one box, by the same
runs on ``spatial-two-arm`` (:func:`reproduce_spatial`).

Every number in a report is read back from the ``metrics.json`` files in the same folder.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

from ._jit import planned_steps
from .control.registry import build_controller
from .drawing import draw_all, figure_job
from .leaderboard import CONTROLLERS
from .learning import run_trials
from .output import staged_folder, write_learning_curve, write_run, write_trials
from .report import (BEYOND, BEYOND_RUNS, SPATIAL_FIGURE_RUNS, SPATIAL_LEARNING_CURVES, spatial_beyond_key,
                     write_report, write_spatial_report)
from .report_figures import beyond_figure_jobs, plot_learning_curve, reproduction_figure_jobs
from .scenario import ScenarioError, System, compile_scenario, load_scenario
from .sim import SimResult, run_system

FIGURES_WEIGHT = 4.0
"""How many runs' worth of time the figures and the animation take (for the progress bar) [-]."""


TARGETS = ("paper", "spatial")
"""What ``closedchain reproduce`` reproduces: the planar paper, and its general case in space."""

SPATIAL_SCENARIO = "spatial-two-arm"
"""The scenario of the spatial reproduction."""
SPATIAL_HALF = "controller.est_scale=0.5"
"""The paper's half model, on a spatial scenario."""
SPATIAL_BEYOND = "ilc"
"""The spatial learner (``closedchain train --learner``) of the spatial reproduction's ``beyond/``: picked by
measurement (docs/spatial.md, "closedchain reproduce spatial"): on the half model of ``spatial-two-arm`` over 10
trials of 2 s its last trial had the smallest position error of the spatial learners (ILC 0.078 mm, adaptive computed
torque 0.280, reference compensation 0.78, the paper's net 1.01, Lewis's tuning 5.65)."""


def stages(trials: int, mujoco_check: bool, *, target: str = "paper") -> list[str]:
    """The labels ``reproduce_paper`` (or, for ``target`` "spatial", ``reproduce_spatial``) reports progress under,
    in order; "figures" comes last."""
    out = ["ct-perfect", "ct-half"] + [f"nn-trial-{k}" for k in range(1, trials + 1)]
    if target == "spatial":
        key = spatial_beyond_key(SPATIAL_BEYOND)
        out += [f"{BEYOND}/{key}-trial-{k}" for k in range(1, trials + 1)]
    else:
        perfect_key, ilc_key = BEYOND_RUNS
        out += [f"{BEYOND}/{perfect_key}"] + [f"{BEYOND}/{ilc_key}-trial-{k}" for k in range(1, trials + 1)]
    if mujoco_check:
        out += ["mujoco/ct-perfect", "mujoco/ct-half"] + [f"mujoco/nn-trial-{k}" for k in range(1, trials + 1)]
    return out + ["figures"]


class _Runner(NamedTuple):
    """How the reproduction runs and writes the runs of one kind of scenario (planar or spatial)."""

    run: Callable[[Any, Callable[[float], None] | None], Any]
    """(compiled scenario, progress) -> the run with its own controller."""
    controller: Callable[[Any], Any]
    """compiled scenario -> its (learning) controller."""
    write: Callable[..., dict]
    """The run folder writer, ``write(result, system, folder, figures=, controller=)``."""
    plant_fn: Callable[[Any], Any] | None = None
    """compiled scenario -> a fresh plant for each run and trial (None: the scenario's own)."""


_PLANAR = _Runner(lambda system, report: run_system(system, progress=report), build_controller, write_run)


def _sets(duration: float | None, overrides: list[str]) -> list[str]:
    """The overrides of every run: ``--duration`` (where given), then ``overrides``."""
    return ([f"simulation.duration={duration}"] if duration is not None else []) + list(overrides)


def _systems(duration: float | None, overrides: list[str]) -> dict[str, System]:
    sets = _sets(duration, overrides)
    return {
        "ct-perfect": compile_scenario(load_scenario("paper", sets)),
        "ct-half": compile_scenario(load_scenario("paper-half-model", sets)),
        "nn": compile_scenario(load_scenario("paper-nn", sets)),
    }


def _run_set(systems: dict, keys: tuple[str, ...], trials: int, folder: Path, prefix: str,
             progress: Callable[[str, float], None] | None, runner: _Runner = _PLANAR) -> tuple[dict, Any]:
    """The computed-torque runs ``keys`` and the NN trials, each written to its folder under ``folder``."""
    runs: dict = {}
    for key in keys:
        report = (lambda f, key=key: progress(prefix + key, f)) if progress else None
        runs[key] = runner.run(systems[key], report)
        runner.write(runs[key], systems[key], folder / key, figures=False)
    report = (lambda k, f: progress(f"{prefix}nn-trial-{k}", f)) if progress else None
    learned = _trials(systems["nn"], trials, report, runner)
    write_trials(learned, systems["nn"], folder, prefix="nn-trial-", writer=runner.write)
    return runs, learned


def _trials(system, trials: int, report: Callable[[int, float], None] | None, runner: _Runner):
    """``trials`` trials of the scenario's learning controller, on the runner's plant."""
    plant_fn = (lambda: runner.plant_fn(system)) if runner.plant_fn else None
    return run_trials(system, runner.controller(system), trials, plant_fn=plant_fn, progress=report)


def _last_trial(system, trials: int, folder: Path, key: str, label: str,
                progress: Callable[[str, float], None] | None, runner: _Runner = _PLANAR):
    """A learner's trials, as ``beyond/`` keeps them: the last trial's run folder ``folder/key`` (with what it
    started and ended with) and ``folder/<key>-learning_curve.csv``; returns the trials."""
    report = (lambda k, f: progress(f"{label}-trial-{k}", f)) if progress else None
    learned = _trials(system, trials, report, runner)
    runner.write(learned.results[-1], system, folder / key, figures=False, controller=learned.controllers[-1])
    write_learning_curve(learned, folder / f"{key}-learning_curve.csv")
    return learned


def _beyond(duration: float | None, overrides: list[str], trials: int, folder: Path,
            progress: Callable[[str, float], None] | None) -> dict[str, SimResult]:
    """The hold-aware runs of ``beyond/``: written to their folders, returned by their key."""
    sets = _sets(duration, overrides)
    perfect_key, ilc_key = BEYOND_RUNS
    perfect_sys = compile_scenario(load_scenario("paper-hold-aware", sets))
    report = (lambda f: progress(f"{BEYOND}/{perfect_key}", f)) if progress else None
    perfect = run_system(perfect_sys, progress=report)
    write_run(perfect, perfect_sys, folder / perfect_key, figures=False)
    ilc_sys = compile_scenario(load_scenario("paper-half-model", [*sets, *CONTROLLERS["hold_aware_ilc"].overrides]))
    learned = _last_trial(ilc_sys, trials, folder, ilc_key, f"{BEYOND}/{ilc_key}", progress)
    return {perfect_key: perfect, ilc_key: learned.results[-1]}


def reproduce_paper(
    out_dir: Path,
    *,
    trials: int = 10,
    duration: float | None = None,
    overrides: list[str] | None = None,
    mujoco_check: bool = True,
    overwrite: bool = False,
    progress: Callable[[str, float], None] | None = None,
) -> Path:
    """Run the reproduction and write its folder; returns the report path.

    Args:
        out_dir: the folder to write (default of the CLI: results/paper).
        trials: number of NN trials (>= 1).
        duration: simulated time per run [s] (default the scenario's 2 s).
        overrides: extra ``key=value`` settings applied to all three scenarios.
        mujoco_check: also run every run (both CT runs and the NN trials) with MuJoCo as the plant (real
            Coulomb friction, soft contacts), in ``mujoco/``.
        overwrite: replace an earlier reproduction in ``out_dir`` (only what closedchain wrote there; see
            :func:`closedchain.output.staged_folder`); without it an existing non-empty folder is refused.
        progress: called with (label, fraction done) while running; labels as :func:`stages` lists them.
    """
    if trials < 1:
        raise ScenarioError(f"--trials must be at least 1 (got {trials})")
    systems = _systems(duration, overrides or [])
    out_dir = Path(out_dir)
    # the whole reproduction is one plan: its loops run the trials too, so they are compiled from the first run
    plan = sum(s.settings.n_steps for s in systems.values()) * (trials + 2) * (2 if mujoco_check else 1)
    with planned_steps(plan), staged_folder(out_dir, overwrite=overwrite, what="reproduction of the paper") as tmp:
        runs, learned = _run_set(systems, ("ct-perfect", "ct-half"), trials, tmp, "", progress)
        beyond = _beyond(duration, overrides or [], trials, tmp / BEYOND, progress)
        if mujoco_check:
            mj = _systems(duration, [*(overrides or []), "simulation.plant='mujoco'"])
            _run_set(mj, ("ct-perfect", "ct-half"), trials, tmp / "mujoco", "mujoco/", progress)
        labels = {
            "CT, perfect model": runs["ct-perfect"],
            "CT, half model": runs["ct-half"],
            "CT + NN, trial 1": learned.results[0],
        }
        final_label = f"CT + NN, trial {trials}"
        labels[final_label] = learned.results[-1]
        if progress:
            progress("figures", 0.0)
        perfect_key, ilc_key = BEYOND_RUNS
        beyond_labels = {
            f"the paper's CT + NN, trial {trials}": learned.results[-1],
            BEYOND_RUNS[perfect_key]: beyond[perfect_key],
            f"{BEYOND_RUNS[ilc_key]}, trial {trials}": beyond[ilc_key],
        }
        # one set of jobs, so that the workers share all of them
        jobs = reproduction_figure_jobs(labels, learned.learning_curve(), final_label, tmp)
        jobs.update({f"beyond/{name}": job for name, job in beyond_figure_jobs(beyond_labels, tmp).items()})
        draw_all(jobs)
        report_path = write_report(tmp, trials=trials)
    if progress:
        progress("figures", 1.0)
    return out_dir / report_path.name


def _spatial_systems(duration: float | None, overrides: list[str]) -> dict:
    """The compiled scenarios of the spatial reproduction by run key: the law with the perfect and with the half
    model, the half model with the paper's net ("nn"), and with the learner of ``beyond/`` ("beyond")."""
    from .spatial.controllers import SPATIAL_LEARNERS

    sets = _sets(duration, overrides)
    learner = f"controller.type='{SPATIAL_LEARNERS[SPATIAL_BEYOND]}'"
    variants = {"ct-perfect": [], "ct-half": [SPATIAL_HALF],
                "nn": [SPATIAL_HALF, f"controller.type='{SPATIAL_LEARNERS['nn']}'"], "beyond": [SPATIAL_HALF, learner]}
    return {key: compile_scenario(load_scenario(SPATIAL_SCENARIO, [*more, *sets])) for key, more in variants.items()}


def _spatial_runner(mujoco: bool) -> _Runner:
    """The spatial runs on our chain (the compiled loop) or, with ``mujoco``, on a fresh MuJoCo plant each."""
    from .compare import spatial_mujoco_plant
    from .spatial.controllers import simulate_system, spatial_controller
    from .spatial.output import write_spatial_run

    plant_fn = spatial_mujoco_plant if mujoco else None

    def run(system, report):
        result = simulate_system(system, plant=plant_fn(system) if plant_fn else None)[0]
        if report:
            report(1.0)
        return result

    return _Runner(run, spatial_controller, write_spatial_run, plant_fn)


def reproduce_spatial(
    out_dir: Path,
    *,
    trials: int = 10,
    duration: float | None = None,
    overrides: list[str] | None = None,
    mujoco_check: bool = True,
    overwrite: bool = False,
    progress: Callable[[str, float], None] | None = None,
) -> Path:
    """Run the paper's general case in space (:data:`SPATIAL_SCENARIO`: two 6-joint arms, one box, 12 torques of
    which 6 set the internal wrenches) and write its folder; returns the report path.

    The folder holds ``ct-perfect/`` and ``ct-half/`` (the spatial computed torque with the perfect and the half
    model), ``nn-trial-<k>/`` (the half model plus the paper's net over ``trials`` trials) with
    ``learning_curve.csv``, ``beyond/<learner>-half/`` (the last of ``trials`` trials of :data:`SPATIAL_BEYOND` on the
    half model) with its learning curve, with ``mujoco_check`` ``mujoco/`` (both computed-torque runs and the net's
    trials on MuJoCo), the figures and ``report.md`` (:func:`closedchain.report.write_spatial_report`).

    Args and errors as :func:`reproduce_paper` (``overrides`` go to every run's scenario).
    """
    if trials < 1:
        raise ScenarioError(f"--trials must be at least 1 (got {trials})")
    from .spatial.output import figures_job

    systems = _spatial_systems(duration, overrides or [])
    out_dir = Path(out_dir)
    rigid = _spatial_runner(mujoco=False)
    steps = systems["ct-perfect"].settings.n_steps
    plan = steps * (2 + 2 * trials) * (2 if mujoco_check else 1)  # counted as reproduce_paper counts its plan
    key = spatial_beyond_key(SPATIAL_BEYOND)
    with planned_steps(plan), staged_folder(out_dir, overwrite=overwrite, what="spatial reproduction") as tmp:
        runs, learned = _run_set(systems, ("ct-perfect", "ct-half"), trials, tmp, "", progress, rigid)
        beyond = _last_trial(systems["beyond"], trials, tmp / BEYOND, key, f"{BEYOND}/{key}", progress, rigid)
        kept = {"ct-perfect": (runs["ct-perfect"], systems["ct-perfect"]),
                "ct-half": (runs["ct-half"], systems["ct-half"]),
                f"nn-trial-{trials}": (learned.results[-1], systems["nn"]),
                f"{BEYOND}/{key}": (beyond.results[-1], systems["beyond"])}
        if mujoco_check:
            mj_runs, mj_learned = _run_set(systems, ("ct-perfect", "ct-half"), trials, tmp / "mujoco", "mujoco/",
                                           progress, _spatial_runner(mujoco=True))
            kept[f"mujoco/nn-trial-{trials}"] = (mj_learned.results[-1], systems["nn"])
        if progress:
            progress("figures", 0.0)
        curves = {SPATIAL_LEARNING_CURVES["nn"]: learned, SPATIAL_LEARNING_CURVES["beyond"]: beyond}
        jobs = {f"curve/{name}": figure_job(lambda t=t: plot_learning_curve(t.learning_curve()), tmp / name, 120)
                for name, t in curves.items()}
        jobs.update({run_key: figures_job(result, system, tmp / SPATIAL_FIGURE_RUNS / run_key)
                     for run_key, (result, system) in kept.items()})
        draw_all(jobs)
        report_path = write_spatial_report(tmp, trials=trials, learner=SPATIAL_BEYOND)
    if progress:
        progress("figures", 1.0)
    return out_dir / report_path.name
