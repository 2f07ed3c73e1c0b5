"""Reusing a trained net (README, docs/nn-compensator.md): what the README suggests after `closedchain train`
helps, and a net frozen after a short training is not yet a fixed model of the missing dynamics."""

from __future__ import annotations

import shlex
from pathlib import Path

from closedchain import compute_metrics, run_system
from closedchain.control.registry import build_controller
from closedchain.learning import run_trials

README = Path(__file__).resolve().parents[1] / "README.md"
NN = "controller.type='computed_torque_nn'"
"""The override `closedchain train` and `--nn-weights` add to a scenario."""


def _option(words: list[str], name: str) -> list[str]:
    return [words[i + 1] for i, w in enumerate(words) if w == name]


def _readme_training_and_reuse():
    """The README's `closedchain train` line and the `closedchain run ... --nn-weights` line that reuses its net.

    Returns (scenario, trials, out) of the training and (scenario, weights, --set values) of the reuse.
    """
    lines = README.read_text().replace("\\\n", " ").splitlines()
    commands = [shlex.split(line, comments=True) for line in lines if ".venv/bin/closedchain " in line]
    train = next(w for w in commands if w[1] == "train")
    reuse = next(w for w in commands if w[1] == "run" and "--nn-weights" in w)
    return ((train[2], int(_option(train, "--trials")[0]), _option(train, "--out")[0]),
            (reuse[2], _option(reuse, "--nn-weights")[0], _option(reuse, "--set")))


def test_the_readme_reuse_of_a_trained_net_tracks_better_and_keeps_the_grasp(system_of):
    (train_scenario, trials, out), (scenario, weights, sets) = _readme_training_and_reuse()
    assert weights == f"{out}/nn_weights.npz"  # the reuse loads what the training wrote
    training = system_of(train_scenario, NN)
    learned = run_trials(training, build_controller(training), trials)
    system = system_of(scenario, NN, *sets)
    reused = compute_metrics(run_system(system, controller=build_controller(system, weights=learned.end_weights[-1])))
    plain = compute_metrics(run_system(system_of(scenario)))
    scratch = learned.metrics[0]  # trial 1: the same net learning from its initial weights
    # the palms stay on the disc inside the friction cone (a net frozen after 5 trials leaves it at t = 0.4 s)
    assert reused["contact_held"] and reused["min_friction_margin"] > 0.0
    # and the trained net pays: measured 5.5 mm against 45 mm from scratch and 211 mm without a net
    assert reused["max_position_error"] < 0.5 * scratch["max_position_error"]
    assert reused["max_position_error"] < 0.1 * plain["max_position_error"]
    assert reused["max_abs_internal_force_error"] < plain["max_abs_internal_force_error"]


def test_a_frozen_net_approaches_the_learning_one_as_its_training_error_vanishes(system_of):
    # learning on, each update moves the next sample's output by about a third of the feedback error: the net
    # is partly a feedback term. Frozen, that part is gone, and what is left is the map the weights hold, which
    # approaches the needed torque only as the training error vanishes over many trials.
    system = system_of("paper-nn")
    ctrl = build_controller(system)
    learned = run_trials(system, ctrl, 21)

    def frozen_after(k):
        return compute_metrics(run_system(system, controller=ctrl.starting_from(learned.end_weights[k - 1]).frozen()))

    def gap(k):  # frozen after k trials against trial k + 1, which starts from the same weights, learning on
        return frozen_after(k)["max_position_error"] - learned.metrics[k]["max_position_error"]

    plain = compute_metrics(run_system(system_of("paper-half-model")))
    # measured: frozen after 5 trials 19.0 mm against 5.5 mm learning on, after 20 trials 8.4 against 3.2
    assert gap(5) > 0.0 and gap(20) < 0.5 * gap(5)
    long = frozen_after(20)
    assert long["contact_held"] and long["max_position_error"] < 0.1 * plain["max_position_error"]
