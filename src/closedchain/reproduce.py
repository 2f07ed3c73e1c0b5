"""Reproduce Pajaziti & Kopacek (1998): computed torque with a perfect and a half model, then the half model
plus the online-trained neural compensator over trials, with a Markdown report next to the paper's Figs. 5-8.

Every number in the report is read back from the ``metrics.json`` files in the same folder.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from ._jit import planned_steps
from .control.registry import build_controller
from .drawing import draw_all
from .leaderboard import CONTROLLERS
from .learning import run_trials
from .output import staged_folder, write_learning_curve, write_run, write_trials
from .report import BEYOND, BEYOND_RUNS, write_report
from .report_figures import beyond_figure_jobs, reproduction_figure_jobs
from .scenario import ScenarioError, System, compile_scenario, load_scenario
from .sim import SimResult, run_system

FIGURES_WEIGHT = 4.0
"""How many runs' worth of time the figures and the animation take (for the progress bar) [-]."""


def stages(trials: int, mujoco_check: bool) -> list[str]:
    """The labels ``reproduce_paper`` reports progress under, in order; "figures" comes last."""
    out = ["ct-perfect", "ct-half"] + [f"nn-trial-{k}" for k in range(1, trials + 1)]
    perfect_key, ilc_key = BEYOND_RUNS
    out += [f"{BEYOND}/{perfect_key}"] + [f"{BEYOND}/{ilc_key}-trial-{k}" for k in range(1, trials + 1)]
    if mujoco_check:
        out += ["mujoco/ct-perfect", "mujoco/ct-half"] + [f"mujoco/nn-trial-{k}" for k in range(1, trials + 1)]
    return out + ["figures"]


def _systems(duration: float | None, overrides: list[str]) -> dict[str, System]:
    sets = ([f"simulation.duration={duration}"] if duration is not None else []) + list(overrides)
    return {
        "ct-perfect": compile_scenario(load_scenario("paper", sets)),
        "ct-half": compile_scenario(load_scenario("paper-half-model", sets)),
        "nn": compile_scenario(load_scenario("paper-nn", sets)),
    }


def _run_set(systems: dict[str, System], keys: tuple[str, ...], trials: int, folder: Path, prefix: str,
             progress: Callable[[str, float], None] | None) -> tuple[dict[str, SimResult], object]:
    """The computed-torque runs ``keys`` and the NN trials, each written to its folder under ``folder``."""
    runs: dict[str, SimResult] = {}
    for key in keys:
        report = (lambda f, key=key: progress(prefix + key, f)) if progress else None
        runs[key] = run_system(systems[key], progress=report)
        write_run(runs[key], systems[key], folder / key, figures=False)
    report = (lambda k, f: progress(f"{prefix}nn-trial-{k}", f)) if progress else None
    learned = run_trials(systems["nn"], build_controller(systems["nn"]), trials, progress=report)
    write_trials(learned, systems["nn"], folder, prefix="nn-trial-")
    return runs, learned


def _beyond(duration: float | None, overrides: list[str], trials: int, folder: Path,
            progress: Callable[[str, float], None] | None) -> dict[str, SimResult]:
    """The hold-aware runs of ``beyond/``: written to their folders, returned by their key."""
    sets = ([f"simulation.duration={duration}"] if duration is not None else []) + list(overrides)
    perfect_key, ilc_key = BEYOND_RUNS
    perfect_sys = compile_scenario(load_scenario("paper-hold-aware", sets))
    report = (lambda f: progress(f"{BEYOND}/{perfect_key}", f)) if progress else None
    perfect = run_system(perfect_sys, progress=report)
    write_run(perfect, perfect_sys, folder / perfect_key, figures=False)
    ilc_sys = compile_scenario(load_scenario("paper-half-model", [*sets, *CONTROLLERS["hold_aware_ilc"].overrides]))
    report = (lambda k, f: progress(f"{BEYOND}/{ilc_key}-trial-{k}", f)) if progress else None
    learned = run_trials(ilc_sys, build_controller(ilc_sys), trials, progress=report)
    write_run(learned.results[-1], ilc_sys, folder / ilc_key, figures=False, controller=learned.controllers[-1])
    write_learning_curve(learned, folder / f"{ilc_key}-learning_curve.csv")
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
