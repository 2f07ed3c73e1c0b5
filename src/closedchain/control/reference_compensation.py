"""Computed torque with neural reference compensation (Jung and Hsia): the net moves the references, not the torque.

    u' = u + a_s y_u,   f_c' = f_c + f_s y_f,   y = W2 [S(W1 [X; 1]); 1]

The computed-torque law (:mod:`closedchain.control.computed_torque`, either hold form) is left as it is and
solved for the moved task command u' and internal-force command f_c'. The net's inputs X are the neural
compensator's (desired motion and force, :class:`closedchain.control.neural.NetInputs`); it has n_task +
n_int outputs, scaled by ``controller.reference.acc_scale`` [m/s^2, rad/s^2] and ``force_scale`` [N].

What trains it is the task-space error that Jung and Hsia's training signal measures: at sample k, for the
interval that just ended,

    e_u = u_{k-1} - (pd_k - pd_{k-1}) / dt     (the unmoved command minus the achieved mean task acceleration),
    e_F = f_d - f_int(t_k^-)                    (force sensor, previous torque still applied),

with u the command before the move. When the net has learned, the loop achieves the unmoved command, so the
tracking error obeys the nominal error dynamics of the gains. The achieved acceleration grows with u' through
the plant's response to the estimated model's torque (by a factor of about true / estimated inertia, positive),
so one back-propagation step on 0.5 |e|^2 with output error eps = [e_u / a_s; e_F / f_s] moves y the right way
without the plant's model. Unlike the paper's compensator it needs no map of the error into torques.

See docs/controllers.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..contact import internal_forces
from ..loop import register_step
from ..nn import backprop_at, forward
from ..scenario.compile import System
from .computed_torque import CTSettings, CTState, ct_law, ct_settings, ct_state
from .neural import NNComputedTorque, NetInputs, initial_net, net_features, net_inputs, nn_meta, task_rates


class RCSettings(NamedTuple):
    """Settings of computed torque with reference compensation.

    Attributes:
        ct: the computed-torque part; inputs: the net's inputs; dt: control interval [s]; eta: learning rate [-];
        acc_scale: output scale of the task command [m/s^2, rad/s^2]; force_scale: of the internal force [N];
        train: update the weights online; force_sensor: whether the step reads the force sensor (training with
        internal forces, or the computed-torque part's force loop).
    """

    ct: CTSettings
    inputs: NetInputs
    dt: float
    eta: float
    acc_scale: float
    force_scale: float
    train: bool
    force_sensor: bool


class RCState(NamedTuple):
    """What the compensator carries between samples (arrays, updated in place).

    Attributes:
        ct: the computed-torque part's state; W1, W2: weights; X, pend_X: (n_in,) this and the previous
        sample's inputs; a, S, back: (n_hidden,); y, eps: (n_task + n_int,) output and output error; du: (n_task,),
        df: (n_int,) the moves; u_nom, pend_u: (n_task,) the unmoved command now and at the previous sample;
        pend_pd: (n_task,) the previous task rate; counts: (2,) has a previous sample, updates so far.
    """

    ct: CTState
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    pend_X: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    eps: np.ndarray
    du: np.ndarray
    df: np.ndarray
    u_nom: np.ndarray
    pend_u: np.ndarray
    pend_pd: np.ndarray
    counts: np.ndarray


@inner_kernel
def reference_error(model, f_d, dt, pend_u, pend_pd, z, zd, lam_sensor, acc_scale, force_scale, pd, f_meas, eps):
    """eps = [e_u / acc_scale; e_F / force_scale] (module docstring) for the interval that just ended.
    pd (n_task,) and f_meas (n_int,) are work arrays."""
    n = model.n_task
    task_rates(model, zd, pd)
    for r in range(n):
        eps[r] = (pend_u[r] - (pd[r] - pend_pd[r]) / dt) / acc_scale
    if model.n_int > 0:
        internal_forces(model, z, lam_sensor, f_meas)
        for m in range(model.n_int):
            eps[n + m] = (f_d[m] - f_meas[m]) / force_scale


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """Trains on the interval that just ended, then solves the computed-torque law for the moved references."""
    ct = settings.ct
    est = ct.est
    n = est.n_task
    w = state.ct.work
    net_features(ct, settings.inputs, t, state.X, w.desired)
    if settings.train and state.counts[0] == 1:
        reference_error(est, ct.f_d, settings.dt, state.pend_u, state.pend_pd, z, zd, lam_sensor, settings.acc_scale,
                        settings.force_scale, w.pd, w.f_meas, state.eps)
        # a, S: the hidden layer at pend_X, left by the last forward (the weights have not changed since)
        backprop_at(state.W1, state.W2, state.pend_X, state.a, state.S, state.eps, settings.eta, state.back)
        state.counts[1] += 1
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for r in range(n):
        state.du[r] = settings.acc_scale * state.y[r]
    for m in range(est.n_int):
        state.df[m] = settings.force_scale * state.y[n + m]
    ct_law(ct, state.ct, k, t, z, zd, lam_sensor, tau, True, state.du, state.df, state.u_nom)
    for i in range(state.X.shape[0]):
        state.pend_X[i] = state.X[i]
    for r in range(n):
        state.pend_u[r] = state.u_nom[r]
    task_rates(est, zd, state.pend_pd)
    state.counts[0] = 1


register_step(RCSettings, step)


@dataclass(frozen=True)
class RCComputedTorque(NNComputedTorque):
    """Computed torque on the estimated model with its references moved by an online-trained net."""

    step_kernel = staticmethod(step)
    name = "computed_torque_rc"

    def init(self) -> RCState:
        est = self.settings.ct.est
        n_h, n_in1 = self.initial.W1.shape
        n_out = est.n_task + est.n_int
        return RCState(ct_state(est), np.array(self.initial.W1, dtype=float), np.array(self.initial.W2, dtype=float),
                       np.zeros(n_in1 - 1), np.zeros(n_in1 - 1), np.zeros(n_h), np.zeros(n_h), np.zeros(n_h),
                       np.zeros(n_out),
                       np.zeros(n_out), np.zeros(est.n_task), np.zeros(est.n_int), np.zeros(est.n_task),
                       np.zeros(est.n_task), np.zeros(est.n_task), np.zeros(2, dtype=np.int64))


def build(system: System, *, weights=None) -> RCComputedTorque:
    """The scenario's reference compensator; ``weights`` overrides its initial weights."""
    ctrl = system.scenario.controller
    inputs = net_inputs(system)
    n_out = system.model.n_task + system.model.n_int
    ct = ct_settings(system)
    train = bool(ctrl.nn.train)
    settings = RCSettings(ct, inputs, float(system.settings.dt_ctrl), float(ctrl.nn.eta),
                          float(ctrl.reference.acc_scale), float(ctrl.reference.force_scale), train,
                          bool(ct.force_sensor or train))
    return RCComputedTorque(settings, initial_net(system, inputs, n_out, weights), nn_meta(system, inputs, n_out))
