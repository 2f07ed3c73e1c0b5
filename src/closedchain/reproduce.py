"""Reproduce Pajaziti & Kopacek (1998): computed torque with a perfect and a half model, then the half model
plus the online-trained neural compensator over trials, with a Markdown report next to the paper's Figs. 5-8.

Every number in the report is read back from the ``metrics.json`` files in the same folder.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Callable
from pathlib import Path

from .control.factory import build_controller
from .learning import TrialsResult, run_trials
from .output import staged_folder, write_run
from .report import write_report
from .report_figures import save_reproduction_figures
from .scenario import ScenarioError, System, compile_scenario, load_scenario
from .sim import SimResult, run_system



def _systems(duration: float | None, overrides: list[str]) -> dict[str, System]:
    sets = ([f"simulation.duration={duration}"] if duration is not None else []) + list(overrides)
    return {
        "ct-perfect": compile_scenario(load_scenario("paper", sets)),
        "ct-half": compile_scenario(load_scenario("paper-half-model", sets)),
        "nn": compile_scenario(load_scenario("paper-nn", sets)),
    }


def write_learning_curve(trials: TrialsResult, path: Path) -> None:
    """The learning curve as CSV: one row per trial, max and RMS error per task coordinate [m, rad]."""
    curve = trials.learning_curve()
    keys = list(curve)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(keys)
        for row in zip(*(curve[k] for k in keys), strict=True):
            writer.writerow([int(row[0])] + [f"{v:.17g}" for v in row[1:]])


def reproduce_paper(
    out_dir: Path,
    *,
    trials: int = 10,
    duration: float | None = None,
    overrides: list[str] | None = None,
    mujoco_check: bool = True,
    progress: Callable[[str, float], None] | None = None,
) -> Path:
    """Run the reproduction and write its folder (replaced as a whole at the end); returns the report path.

    Args:
        out_dir: the folder to write (default of the CLI: results/paper).
        trials: number of NN trials (>= 1).
        duration: simulated time per run [s] (default the scenario's 2 s).
        overrides: extra ``key=value`` settings applied to all three scenarios.
        mujoco_check: also run the half-model CT and the NN trials with MuJoCo as the plant (real Coulomb
            friction, soft contacts), in ``mujoco/``.
        progress: called with (label, fraction done) while running.
    """
    if trials < 1:
        raise ScenarioError(f"--trials must be at least 1 (got {trials})")
    systems = _systems(duration, overrides or [])
    controller = build_controller(systems["nn"])
    out_dir = Path(out_dir)
    with staged_folder(out_dir, replace=True) as tmp:
        runs: dict[str, SimResult] = {}
        for key in ("ct-perfect", "ct-half"):
            report = (lambda f, key=key: progress(key, f)) if progress else None
            runs[key] = run_system(systems[key], progress=report)
            write_run(runs[key], systems[key], tmp / key, figures=False)
        report = (lambda k, f: progress(f"nn-trial-{k}", f)) if progress else None
        learned = run_trials(systems["nn"], controller, trials, progress=report)
        for k, result in enumerate(learned.results, start=1):
            ctrl = dataclasses.replace(controller, initial=learned.start_weights[k - 1])
            write_run(result, systems["nn"], tmp / f"nn-trial-{k}", figures=False, controller=ctrl)
        write_learning_curve(learned, tmp / "learning_curve.csv")
        labels = {
            "CT, perfect model": runs["ct-perfect"],
            "CT, half model": runs["ct-half"],
            "CT + NN, trial 1": learned.results[0],
        }
        final_label = f"CT + NN, trial {trials}"
        labels[final_label] = learned.results[-1]
        save_reproduction_figures(labels, learned.learning_curve(), final_label, tmp)
        if mujoco_check:
            _mujoco_section(tmp / "mujoco", duration, overrides or [], trials, progress)
        report_path = write_report(tmp, trials=trials)
    return out_dir / report_path.name


def _mujoco_section(folder: Path, duration: float | None, overrides: list[str], trials: int,
                    progress: Callable[[str, float], None] | None) -> None:
    """The half-model CT and the NN trials again, with MuJoCo as the plant."""
    systems = _systems(duration, [*overrides, "simulation.plant='mujoco'"])
    report = (lambda f: progress("mujoco/ct-half", f)) if progress else None
    write_run(run_system(systems["ct-half"], progress=report), systems["ct-half"], folder / "ct-half", figures=False)
    controller = build_controller(systems["nn"])
    report = (lambda k, f: progress(f"mujoco/nn-trial-{k}", f)) if progress else None
    learned = run_trials(systems["nn"], controller, trials, progress=report)
    for k, result in enumerate(learned.results, start=1):
        ctrl = dataclasses.replace(controller, initial=learned.start_weights[k - 1])
        write_run(result, systems["nn"], folder / f"nn-trial-{k}", figures=False, controller=ctrl)
