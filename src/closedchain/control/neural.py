"""Computed torque plus an online-trained neural compensator (docs/model.md §7, paper Fig. 2).

    tau = tau_CT(estimated model) + tau_NN,   tau_NN = tau_s W2 [S(W1 [X; 1]); 1]

Feedback-error learning: at sample k the controller measures how far the last interval fell short of the
ideal closed loop,

    v_k = u_{k-1} - (pd_k - pd_{k-1}) / dt      (commanded minus achieved mean task acceleration),
    e_F = f_d - f_int(t_k^-)                     (force sensor, previous torque still applied),

maps it to torque space with the linear part of the estimated computed-torque law at the previous sample,
delta_tau = G^_{k-1} [v_k; e_F], and trains the net at the inputs X_{k-1} that produced tau_NN,k-1. The net
is then evaluated at X_k. Only measured quantities enter: joint and object states and the force sensor.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..contact import internal_forces
from ..loop import register_step
from ..nn import Weights, backprop_at, forward, initial_weights, load_weights, save_weights
from ..scenario.compile import System
from ..scenario.load import ScenarioError
from ..trajectory import desired_at
from .base import CompiledController
from .computed_torque import CTSettings, CTState, ct_settings, ct_state, linear_at_last_sample
from .computed_torque import step as ct_step


WEIGHTS_INITIAL = "nn_weights_initial.npz"
"""In a run folder: the weights the run started from (its scenario.toml names them)."""
WEIGHTS_FINAL = "nn_weights.npz"
"""In a run folder: the weights the run ended with."""


class NetInputs(NamedTuple):
    """How desired motion and force become the net's inputs X (n_in,).

    X = gain * [(p_d[idx] - offset) / s_pos, pd_d[idx] / s_vel, pdd_d[idx] / s_acc, f_d / s_force]
    (the force part only with ``force_input``).

    Attributes:
        idx: (n_sel,) task coordinate indices; offset: (n_sel,) their offsets [m, rad].
        scale: (3,) s_pos, s_vel, s_acc; force_scale: s_force [N]; gain: [-]; force_input: bool.
    """

    idx: np.ndarray
    offset: np.ndarray
    scale: np.ndarray
    force_scale: float
    gain: float
    force_input: bool

    def size(self, n_int: int) -> int:
        return 3 * len(self.idx) + (n_int if self.force_input else 0)


@inner_kernel
def net_features(ct, inp, t, X, desired):
    """The net's inputs X at time t (see :class:`NetInputs`) for the computed-torque settings ``ct`` (desired
    motion and force) and the inputs ``inp``; X: (n_in,) output; desired: (3, n_task) work."""
    tr = ct.traj
    p_d = desired[0]
    pd_d = desired[1]
    pdd_d = desired[2]
    desired_at(tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, t, p_d, pd_d, pdd_d)
    idx = inp.idx
    n_sel = idx.shape[0]
    for i in range(n_sel):
        X[i] = inp.gain * ((p_d[idx[i]] - inp.offset[i]) / inp.scale[0])
        X[n_sel + i] = inp.gain * (pd_d[idx[i]] / inp.scale[1])
        X[2 * n_sel + i] = inp.gain * (pdd_d[idx[i]] / inp.scale[2])
    if inp.force_input:
        for m in range(ct.f_d.shape[0]):
            X[3 * n_sel + m] = inp.gain * (ct.f_d[m] / inp.force_scale)


@inner_kernel
def task_rates(model, zd, out):
    """Task velocity P zd (n_task,) [m/s, rad/s]."""
    for r in range(model.n_task):
        acc = 0.0
        for j in range(model.nz):
            acc += model.task_P[r, j] * zd[j]
        out[r] = acc


@inner_kernel
def remember_sample(model, u, zd, pend_u, pend_pd, counts):
    """Keep what the next sample's training signal needs of this one: the command u and the task rate P zd (into
    pend_u, pend_pd; the law keeps its factors at this sample's state); counts[0] = 1 says that there is a
    previous sample."""
    for i in range(u.shape[0]):
        pend_u[i] = u[i]
    task_rates(model, zd, pend_pd)
    counts[0] = 1


TRAINING_ERRORS = {"feedback": 0, "motion": 1, "force": 2}


@inner_kernel
def training_signal(model, f_d, error_mode, dt, pend_u, pend_pd, z, zd, lam_prev, delta, w):
    """delta_tau = G^(z_{k-1}) [v_k; e_F] (docs/model.md §7); delta: (nq,) output [N m].

    v_k = u_{k-1} - (P zd_k - P zd_{k-1}) / dt and e_F = f_d - C(z_k)^T lam(t_k^-); error_mode 1 drops e_F,
    2 drops v. ``w``: the :class:`closedchain.control.computed_torque.CTWork` of ``model``, holding the factors
    the law kept at z_{k-1} (:func:`closedchain.control.computed_torque.linear_at_last_sample`): call this
    before the law of sample k.
    """
    n = model.n_task
    pd = w.pd
    task_rates(model, zd, pd)
    v = w.v
    for r in range(n):
        v[r] = 0.0 if error_mode == 2 else pend_u[r] - (pd[r] - pend_pd[r]) / dt
    e_f = w.e_f
    for m in range(model.n_int):
        e_f[m] = 0.0
    if model.n_int > 0 and error_mode != 1:
        f_meas = w.f_meas
        internal_forces(model, z, lam_prev, f_meas)
        for m in range(model.n_int):
            e_f[m] = f_d[m] - f_meas[m]
    linear_at_last_sample(model, v, e_f, delta, w)


class NNSettings(NamedTuple):
    """Settings of computed torque plus the neural compensator.

    Attributes:
        ct: the computed-torque part (its model is the controller's estimated model).
        inputs: how the net's inputs are built; dt: control interval [s]; eta: learning rate [-];
        tau_scale: output scale tau_s [N m]; train: update the weights online;
        error_mode: TRAINING_ERRORS of the training error ("feedback", "motion" or "force");
        force_sensor: whether the step reads the force sensor: for the training (train and error_mode != motion)
            or for the computed-torque part's internal-force loop.
    """

    ct: CTSettings
    inputs: NetInputs
    dt: float
    eta: float
    tau_scale: float
    train: bool
    error_mode: int
    force_sensor: bool


STATE_WEIGHTS = property(lambda state: Weights(state.W1.copy(), state.W2.copy()),
                         doc="The current weights (copies) of a net controller's state (its W1, W2).")
"""``weights`` of every net controller's state, planar and spatial."""

UPDATES_SO_FAR = property(lambda state: int(state.counts[1]),
                          doc="The updates so far of a learning controller's state (its ``counts[1]``).")
"""``n_updates`` of every learning controller's state that counts its updates in ``counts[1]``."""


class NNState(NamedTuple):
    """What the compensator carries between samples (arrays, updated in place by the step).

    Attributes:
        ct: the computed-torque part's work arrays.
        W1: (n_hidden, n_in + 1), W2: (nq, n_hidden + 1) current weights.
        X: (n_in,) this sample's inputs; pend_X, pend_u (n_task,), pend_pd (n_task,): inputs, command and task
            rate of the previous sample (what the next update trains on).
        a, S: (n_hidden,) hidden pre-activation and output; back: (n_hidden,) work; y: (nq,) net output;
        delta: (nq,) training signal.
        counts: (2,) has a previous sample (0 / 1), back-propagation steps so far.
    """

    ct: CTState
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    pend_X: np.ndarray
    pend_u: np.ndarray
    pend_pd: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    delta: np.ndarray
    counts: np.ndarray

    weights = STATE_WEIGHTS
    n_updates = UPDATES_SO_FAR


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """Computed torque plus tau_NN; trains first on the interval that just ended (feedback-error learning)."""
    ct = settings.ct
    if settings.train and state.counts[0] == 1:
        training_signal(ct.est, ct.f_d, settings.error_mode, settings.dt, state.pend_u, state.pend_pd, z, zd,
                        lam_sensor, state.delta, state.ct.work)
        for i in range(state.delta.shape[0]):
            state.delta[i] = state.delta[i] / settings.tau_scale
        # a, S: the hidden layer at pend_X, left by the last forward (the weights have not changed since)
        backprop_at(state.W1, state.W2, state.pend_X, state.a, state.S, state.delta, settings.eta, state.back)
        state.counts[1] += 1
    ct_step(ct, state.ct, k, t, z, zd, lam_sensor, tau)
    net_features(ct, settings.inputs, t, state.X, state.ct.work.desired)
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for i in range(tau.shape[0]):
        tau[i] = tau[i] + settings.tau_scale * state.y[i]
    for i in range(state.X.shape[0]):
        state.pend_X[i] = state.X[i]
    remember_sample(ct.est, state.ct.u, zd, state.pend_u, state.pend_pd, state.counts)


register_step(NNSettings, step)


@dataclass(frozen=True)
class NNComputedTorque(CompiledController):
    """Computed torque on the estimated model plus the neural compensator.

    Attributes:
        settings: :class:`NNSettings`; initial: the weights a run starts from; meta: a description of the net,
            saved beside its weights.
    """

    step_kernel = staticmethod(step)
    name = "computed_torque_nn"
    learned_file = WEIGHTS_FINAL
    learned_what = "weights"
    initial: Weights = None
    meta: dict = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.settings.ct.est.nq

    @property
    def train(self) -> bool:
        return bool(self.settings.train)

    def init(self) -> NNState:
        est = self.settings.ct.est
        n_h, n_in1 = self.initial.W1.shape
        return NNState(ct_state(est), np.array(self.initial.W1, dtype=float), np.array(self.initial.W2, dtype=float),
                       np.zeros(n_in1 - 1), np.zeros(n_in1 - 1), np.zeros(est.n_task), np.zeros(est.n_task),
                       np.zeros(n_h), np.zeros(n_h), np.zeros(n_h), np.zeros(est.nq),
                       np.zeros(est.nq), np.zeros(2, dtype=np.int64))

    @staticmethod
    def learned(state) -> Weights:
        """What a run learned: the weights it ended with (copies; any state with W1 and W2)."""
        return Weights(state.W1.copy(), state.W2.copy())

    def save_learned(self, folder, state: NNState, scenario):
        """Write the start and end weights into a run folder; returns the scenario that starts from the first."""
        save_weights(folder / WEIGHTS_INITIAL, self.initial, self.meta)
        save_weights(folder / WEIGHTS_FINAL, self.learned(state), self.meta)
        ctrl = scenario.controller
        nn = ctrl.nn.model_copy(update={"weights": WEIGHTS_INITIAL})
        return scenario.model_copy(update={"controller": ctrl.model_copy(update={"nn": nn})})

    def starting_from(self, weights: Weights):
        """The same controller, starting from other weights."""
        return type(self)(self.settings, Weights(np.array(weights.W1, float), np.array(weights.W2, float)), self.meta)

    def frozen(self):
        """The same controller with learning off (the weights stay as they start)."""
        ct = self.settings.ct
        return type(self)(self.settings._replace(train=False, force_sensor=ct.force_sensor), self.initial, self.meta)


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
    return NetInputs(idx, system.trajectory.offset[idx].copy(), np.ascontiguousarray(scale, dtype=float), force_scale,
                     float(cfg.input_gain), bool(cfg.force_input and system.model.n_int > 0))


def nn_meta(system: System, inputs: NetInputs, n_out: int) -> dict:
    """A description of the net saved beside its weights, checked when they are loaded."""
    cfg = system.scenario.controller.nn
    return {
        "controller": system.scenario.controller.type,
        "n_in": inputs.size(system.model.n_int),
        "n_hidden": cfg.hidden,
        "n_out": n_out,
        "tau_scale": cfg.tau_scale,
        "inputs": list(cfg.inputs),
        "force_input": inputs.force_input,
        "scenario": system.scenario.name,
    }


def initial_net(system: System, inputs: NetInputs, n_out: int, weights: Weights | None = None) -> Weights:
    """The weights a net of ``n_out`` outputs starts from: ``weights``, else the file ``controller.nn.weights``
    names, else drawn (:func:`closedchain.nn.initial_weights`); checked against the net's shapes."""
    return net_weights(system.scenario.controller.nn, inputs.size(system.model.n_int), n_out, weights)


def net_weights(cfg, n_in: int, n_out: int, weights: Weights | None = None) -> Weights:
    """:func:`initial_net` for the net settings ``cfg`` (a scenario's ``controller.nn``) of a net with n_in inputs
    and n_out outputs; also the spatial compensator's."""
    shapes = ((cfg.hidden, n_in + 1), (n_out, cfg.hidden + 1))
    if weights is None and cfg.weights:
        try:
            weights, _ = load_weights(cfg.weights)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
    if weights is None:
        return initial_weights(n_in, cfg.hidden, n_out, seed=cfg.seed, init_range=cfg.init_range)
    if (weights.W1.shape, weights.W2.shape) != shapes:
        raise ScenarioError(
            f"controller.nn.weights: the weights have shapes {weights.W1.shape} and {weights.W2.shape}; this "
            f"scenario's net needs {shapes[0]} and {shapes[1]} ({n_in} inputs, {cfg.hidden} hidden, "
            f"{n_out} outputs)"
        )
    return Weights(np.array(weights.W1, float), np.array(weights.W2, float))


def build(system: System, *, weights: Weights | None = None) -> NNComputedTorque:
    """The scenario's neural compensator; ``weights`` overrides its initial weights."""
    cfg = system.scenario.controller.nn
    inputs = net_inputs(system)
    initial = initial_net(system, inputs, system.model.nq, weights)
    error_mode = TRAINING_ERRORS[cfg.training_error]
    ct = ct_settings(system)._replace(keep_factors=bool(cfg.train))  # the training's linear part reuses them
    # the sensor is read for the training's force error, and by the computed-torque part's own force loop
    settings = NNSettings(ct, inputs, float(system.settings.dt_ctrl), float(cfg.eta),
                          float(cfg.tau_scale), bool(cfg.train), error_mode,
                          bool(ct.force_sensor or (cfg.train and cfg.training_error != "motion")))
    return NNComputedTorque(settings, initial, nn_meta(system, inputs, system.model.nq))
