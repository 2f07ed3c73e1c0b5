"""Reference compensation (Jung and Hsia) on the spatial object-space computed torque: the net moves what the law is
asked to do, not its torque (docs/spatial.md, "Reference compensation and Lewis's tuning in space"; the planar
:mod:`closedchain.control.reference_compensation` in space).

    u' = u + a_s y_u,   y_d' = y_d + f_s y_y,   y = W2 [S(W1 [X; 1]); 1]

The spatial law (:mod:`closedchain.spatial.control`) is left as it is and solved for the moved object command u'
(6,) = [dv; domega] and the moved internal wrenches y_d' (nc - 6,). The net's inputs X are the spatial compensator's
(:class:`closedchain.spatial.neural.SpatialNetInputs`); it has 6 + (nc - 6) outputs, scaled by
``controller.reference.acc_scale`` a_s [m/s^2, rad/s^2] and ``force_scale`` f_s [N, N m].

What trains it is the spatial compensator's training error (:func:`closedchain.spatial.neural.spatial_training_errors`),
taken in the object's task space instead of being mapped into torques: at sample k, for the interval that just ended,

    e_u = u_{k-1} - (nu_O,k - nu_O,k-1) / dt      (the unmoved command minus the object's achieved mean acceleration),
    e_y = y_d - C(x_k)^T lam(t_k^-)              (force sensor, the previous torque still held),

and one back-propagation step on 0.5 |[e_u / a_s; e_y / f_s]|^2 at the inputs X_{k-1} that moved that interval's
references. A larger move gives a larger achieved acceleration (by about the ratio of true to estimated inertia,
positive definite), so the step moves y the right way without a model of the plant and without the map G^ into
torques that the paper's compensator needs. Once it has learned, the loop achieves the unmoved command, and the error
follows the gains' error dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..control.neural import STATE_WEIGHTS, TRAINING_ERRORS, UPDATES_SO_FAR, NNComputedTorque, net_weights
from ..loop import register_step
from ..nn import Weights, backprop_at, forward
from .control import (
    SpatialCTSettings,
    SpatialCTState,
    held_torque,
    sample_command,
    spatial_ct_state,
)
from .neural import SpatialNetInputs, spatial_net_features, spatial_net_inputs, spatial_nn_meta, spatial_training_errors
from .run import STAGES
from .scenario import SpatialSystem


class SpatialRCSettings(NamedTuple):
    """Settings of the spatial computed torque with reference compensation.

    Attributes:
        ct: the spatial law (its model is the controller's estimated model); inputs: how the net's inputs are built;
        dt: control interval [s]; eta: learning rate [-]; acc_scale: output scale a_s of the command's move
        [m/s^2, rad/s^2]; force_scale: output scale f_s of the internal wrenches' move [N, N m]; train: update the
        weights online; error_mode: TRAINING_ERRORS of the training error; force_sensor: whether the loop reads the
        force sensor (training with the internal-wrench error).
    """

    ct: SpatialCTSettings
    inputs: SpatialNetInputs
    dt: float
    eta: float
    acc_scale: float
    force_scale: float
    train: bool
    error_mode: int
    force_sensor: bool


class SpatialRCState(NamedTuple):
    """What the compensator carries between samples (arrays, updated in place by the step).

    Attributes:
        ct: the law's state (its ``u`` is the moved command the law was solved for).
        W1: (n_hidden, n_in + 1), W2: (6 + nc - 6, n_hidden + 1) current weights.
        X: (n_in,) this sample's inputs; pend_X: the previous sample's.
        a, S: (n_hidden,) hidden pre-activation and output; back: (n_hidden,) work; y: (nc,) net output.
        u_nom: (6,) the unmoved command [m/s^2; rad/s^2] (of the solve whose torque is held: the mid-interval one in
            the hold-aware form); du: (6,) the command's move [m/s^2; rad/s^2]; y_move: (nc - 6,) the moved
            internal wrenches [N, N m].
        pend_u: (6,) the previous sample's unmoved command; pend_vel: (6,) its object twist [m/s; rad/s].
        v: (6,), e_y: (nc - 6,) the last training errors; eps: (nc,) the last output error [-].
        counts: (2,) has a previous sample (0 / 1), back-propagation steps so far.
    """

    ct: SpatialCTState
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    pend_X: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    u_nom: np.ndarray
    du: np.ndarray
    y_move: np.ndarray
    pend_u: np.ndarray
    pend_vel: np.ndarray
    v: np.ndarray
    e_y: np.ndarray
    eps: np.ndarray
    counts: np.ndarray

    weights = STATE_WEIGHTS
    n_updates = UPDATES_SO_FAR


@inner_kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """Trains on the interval that just ended, then solves the spatial law for the moved references (in either form of
    the hold: :func:`closedchain.spatial.control.held_torque`)."""
    ct = settings.ct
    w = state.ct.work
    nq = ct.model.nq
    sample_command(ct, state.ct, k, t, x, nu, lam_sensor)  # y_c: y_d, or corrected by the law's PI loop
    spatial_net_features(settings.inputs, ct.y_d, w, state.X)
    if settings.train and state.counts[0] == 1:
        spatial_training_errors(ct.model, ct.y_d, settings.error_mode, settings.dt, state.pend_u, state.pend_vel, x,
                                nu, lam_sensor, state.v, state.e_y, w)
        for r in range(6):
            state.eps[r] = state.v[r] / settings.acc_scale
        for m in range(state.e_y.shape[0]):
            state.eps[6 + m] = state.e_y[m] / settings.force_scale
        # a, S: the hidden layer at pend_X, left by the last forward (the weights have not changed since)
        backprop_at(state.W1, state.W2, state.pend_X, state.a, state.S, state.eps, settings.eta, state.back)
        state.counts[1] += 1
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for r in range(6):
        state.du[r] = settings.acc_scale * state.y[r]
    for m in range(state.y_move.shape[0]):
        state.y_move[m] = state.ct.y_c[m] + settings.force_scale * state.y[6 + m]
    held_torque(ct, state.ct, t, x, nu, state.y_move, tau, True, state.du, state.u_nom)
    for i in range(state.X.shape[0]):
        state.pend_X[i] = state.X[i]
    for r in range(6):
        state.pend_u[r] = state.u_nom[r]
        state.pend_vel[r] = nu[nq + r]
    state.counts[0] = 1


register_step(SpatialRCSettings, step, STAGES)


@dataclass(frozen=True)
class SpatialRCComputedTorque(NNComputedTorque):
    """The spatial computed torque on the estimated model with its references moved by an online-trained net (the
    planar compensator's controller: weights saved in run folders, carried over trials, frozen)."""

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque_rc"

    @property
    def nq(self) -> int:
        return self.settings.ct.model.nq

    def init(self) -> SpatialRCState:
        model = self.settings.ct.model
        n_h, n_in1 = self.initial.W1.shape
        n_int = model.nc - 6
        return SpatialRCState(spatial_ct_state(self.settings.ct), np.array(self.initial.W1, dtype=float),
                              np.array(self.initial.W2, dtype=float), np.zeros(n_in1 - 1), np.zeros(n_in1 - 1),
                              np.zeros(n_h), np.zeros(n_h), np.zeros(n_h), np.zeros(model.nc), np.zeros(6),
                              np.zeros(6), np.zeros(n_int), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(n_int),
                              np.zeros(model.nc), np.zeros(2, dtype=np.int64))


def build(system: SpatialSystem, *, weights: Weights | None = None) -> SpatialRCComputedTorque:
    """The scenario's spatial reference compensator; ``weights`` overrides its initial weights.

    Raises:
        ScenarioError: for a weights file that cannot be read or does not fit the net.
    """
    ctrl = system.scenario.controller
    cfg = ctrl.nn
    law = system.controller
    inputs = spatial_net_inputs(system)
    n_out = law.model.nc  # 6 command outputs and nc - 6 internal-wrench outputs
    initial = net_weights(cfg, inputs.size(law.model.nc - 6), n_out, weights)
    train = bool(cfg.train)
    settings = SpatialRCSettings(law, inputs, float(system.settings.dt_ctrl), float(cfg.eta),
                                 float(ctrl.reference.acc_scale), float(ctrl.reference.force_scale), train,
                                 TRAINING_ERRORS[cfg.training_error],
                                 bool(train and cfg.training_error != "motion") or law.force_sensor)
    return SpatialRCComputedTorque(settings, initial, spatial_nn_meta(system, inputs, n_out))
