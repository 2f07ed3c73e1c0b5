"""Learning over trials: the same motion repeated from the same start, what the controller learned (a net's
weights, an ILC table, adaptive estimates) kept between trials; planar scenarios and spatial ones (the spatial
neural compensator)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ._jit import planned_steps
from .control.neural import NNComputedTorque
from .metrics import compute_metrics
from .nn import Weights
from .scenario.compile import System
from .sim import SimResult, run_system


@dataclass
class TrialsResult:
    """Runs of a learning controller over trials.

    Attributes:
        results: one SimResult per trial (trial k is results[k - 1]).
        controllers: the controller of each trial (its ``initial`` weights are those the trial started from).
        start_weights: what each trial started from; end_weights: what it ended with (a net's weights, an ILC
            table, adaptive estimates: each controller's ``learned``).
        metrics: compute_metrics of each trial.
    """

    results: list[SimResult]
    controllers: list[NNComputedTorque]
    metrics: list[dict]

    @property
    def start_weights(self) -> list[Weights]:
        return [c.initial for c in self.controllers]

    @property
    def end_weights(self) -> list[Weights]:
        return [c.learned(r.ctrl_state) for c, r in zip(self.controllers, self.results)]

    def learning_curve(self) -> dict[str, np.ndarray]:
        """Per trial (rows) the max and RMS error of every task coordinate: keys ``max_<name>``, ``rms_<name>``."""
        # a spatial result has no task_names: its metrics name the coordinates (closedchain.spatial.run.TASK_NAMES)
        names = getattr(self.results[0], "task_names", None) or list(self.metrics[0]["max_abs_error"])
        curve = {"trial": np.arange(1, len(self.results) + 1)}
        for kind, key in (("max", "max_abs_error"), ("rms", "rms_error")):
            for n in names:
                curve[f"{kind}_{n}"] = np.array([m[key][n] for m in self.metrics])
        return curve


def run_trials(
    system: System,
    controller: NNComputedTorque,
    n_trials: int,
    *,
    plant=None,
    plant_fn: Callable[[], object] | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> TrialsResult:
    """Run ``n_trials`` trials of the scenario, each from its initial state, carrying what was learned over.

    Args:
        system: the compiled scenario (its duration is one trial), planar or spatial (then the trials are
            :class:`closedchain.spatial.run.SpatialResult` and their metrics ``SpatialResult.metrics``).
        controller: a learning controller (``learned(state)`` and ``starting_from(learned)``: the neural
            compensator, ILC, adaptive computed torque); its ``initial`` weights, table or estimates start trial 1.
        n_trials: number of trials (>= 1).
        plant: the plant to drive (default the scenario's; for a spatial scenario our chain in the compiled loop).
        plant_fn: instead of ``plant``, called for a fresh plant before each trial (a MuJoCo plant's time, warm
            start and running maxima then start anew with each trial, as a planar scenario's own plant does).
        progress: called with (trial, fraction of that trial done).
    """
    if n_trials < 1:
        raise ValueError(f"--trials must be at least 1 (got {n_trials})")
    if plant is not None and plant_fn is not None:
        raise ValueError("run_trials: give plant or plant_fn, not both")
    spatial = getattr(system.scenario, "kind", "planar") == "spatial"
    results: list[SimResult] = []
    controllers: list[NNComputedTorque] = []
    ctrl = controller
    with planned_steps(n_trials * system.settings.n_steps):
        for k in range(1, n_trials + 1):
            report = (lambda f, k=k: progress(k, f)) if progress else None
            trial_plant = plant_fn() if plant_fn is not None else plant
            result = _spatial_trial(system, ctrl, trial_plant, report) if spatial else run_system(
                system, controller=ctrl, plant=trial_plant, progress=report)
            controllers.append(ctrl)
            results.append(result)
            ctrl = ctrl.starting_from(ctrl.learned(result.ctrl_state))
    metrics = [r.metrics() for r in results] if spatial else [compute_metrics(r) for r in results]
    return TrialsResult(results, controllers, metrics)


def _spatial_trial(system, controller, plant, progress):
    """One trial of a spatial scenario (a :class:`closedchain.spatial.scenario.SpatialSystem`): its run from the
    start state, recorded as the scenario says (:func:`closedchain.spatial.run.simulate_spatial`)."""
    from .spatial.run import simulate_spatial

    result = simulate_spatial(system.chain, controller, system.x0, system.nu0, system.settings,
                              stride=system.scenario.simulation.record_every, plant=plant, sensing=system.sensing)
    if progress:
        progress(1.0)
    return result
