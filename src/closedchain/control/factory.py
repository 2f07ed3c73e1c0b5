"""Build the controller a scenario names, on the scenario's estimated model."""

from __future__ import annotations

import numpy as np

from ..nn import Weights, initial_weights, load_weights
from ..scenario.compile import System
from ..scenario.load import ScenarioError
from .base import Controller
from .computed_torque import ComputedTorque, ZeroTorque
from .neural import NetInputs, NNComputedTorque


def _input_scales(system: System, idx: np.ndarray) -> np.ndarray:
    traj_cfg = system.scenario.trajectory
    if traj_cfg.type == "shm":
        A, w = abs(traj_cfg.amplitude), traj_cfg.omega
        scales = np.array([A, A * w, A * w * w])
    else:
        t = np.arange(system.settings.n_steps + 1) * system.settings.h
        p, pd, pdd = system.trajectory.evaluate(t)
        offset = system.trajectory.offset[idx]
        scales = np.array([np.max(np.abs(p[:, idx] - offset)), np.max(np.abs(pd[:, idx])), np.max(np.abs(pdd[:, idx]))])
    return np.where(scales > 0.0, scales, 1.0)


def net_inputs(system: System) -> NetInputs:
    """The input construction of the scenario's neural compensator."""
    cfg = system.scenario.controller.nn
    names = system.task_names
    unknown = [n for n in cfg.inputs if n not in names]
    if unknown:
        raise ScenarioError(f"controller.nn.inputs: unknown task coordinate(s) {unknown}; allowed: {', '.join(names)}")
    idx = np.array([names.index(n) for n in cfg.inputs], dtype=np.int64)
    scale = np.array(cfg.input_scale, dtype=float) if cfg.input_scale is not None else _input_scales(system, idx)
    if cfg.force_scale is not None:
        force_scale = float(cfg.force_scale)
    else:
        force_scale = float(np.max(np.abs(system.f_d))) if system.f_d.size and np.any(system.f_d) else 1.0
    return NetInputs(idx, system.trajectory.offset[idx].copy(), scale, force_scale, cfg.input_gain,
                     cfg.force_input and system.model.n_int > 0)


def nn_meta(system: System, inputs: NetInputs) -> dict:
    """A description of the net saved beside its weights, checked when they are loaded."""
    cfg = system.scenario.controller.nn
    return {
        "n_in": inputs.size(system.model.n_int),
        "n_hidden": cfg.hidden,
        "n_out": system.model.nq,
        "tau_scale": cfg.tau_scale,
        "inputs": list(cfg.inputs),
        "force_input": inputs.force_input,
        "scenario": system.scenario.name,
    }


def _initial(system: System, inputs: NetInputs, weights: Weights | None) -> Weights:
    cfg = system.scenario.controller.nn
    n_in = inputs.size(system.model.n_int)
    shapes = ((cfg.hidden, n_in + 1), (system.model.nq, cfg.hidden + 1))
    if weights is None and cfg.weights:
        weights, _ = load_weights(cfg.weights)
    if weights is None:
        return initial_weights(n_in, cfg.hidden, system.model.nq, seed=cfg.seed, init_range=cfg.init_range)
    if (weights.W1.shape, weights.W2.shape) != shapes:
        raise ScenarioError(
            f"controller.nn.weights: the weights have shapes {weights.W1.shape} and {weights.W2.shape}; this "
            f"scenario's net needs {shapes[0]} and {shapes[1]} ({n_in} inputs, {cfg.hidden} hidden, "
            f"{system.model.nq} outputs)"
        )
    return Weights(np.array(weights.W1, float), np.array(weights.W2, float))


def build_controller(system: System, *, weights: Weights | None = None) -> Controller:
    """The controller ``system.scenario.controller.type`` names; ``weights`` overrides the net's initial weights."""
    kind = system.scenario.controller.type
    if kind == "zero_torque":
        return ZeroTorque(system.model.nq)
    ct = ComputedTorque(system.est_model, system.trajectory, system.kp, system.kd, system.f_d)
    if kind == "computed_torque":
        return ct
    cfg = system.scenario.controller.nn
    inputs = net_inputs(system)
    try:
        initial = _initial(system, inputs, weights)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return NNComputedTorque(
        ct=ct,
        inputs=inputs,
        initial=initial,
        dt_ctrl=system.settings.dt_ctrl,
        eta=cfg.eta,
        tau_scale=cfg.tau_scale,
        train=cfg.train,
        training_error=cfg.training_error,
        meta=nn_meta(system, inputs),
    )
