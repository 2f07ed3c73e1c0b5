"""The paper's neural compensator on the spatial object-space computed torque (docs/spatial.md, "The spatial
compensator"; the planar docs/model.md §7 in space).

    tau = tau_CT(estimated model) + tau_NN,   tau_NN = tau_s W2 [S(W1 [X; 1]); 1]

Feedback-error learning, as in :mod:`closedchain.control.neural`: at sample k the controller measures how far the
interval that just ended fell short of the ideal closed loop,

    v_k = u_{k-1} - (nu_O,k - nu_O,k-1) / dt     (commanded minus achieved mean object acceleration [dv; domega]),
    e_y = y_d - C(x_k)^T lam(t_k^-)             (the force sensor's weld wrenches on the chain's internal basis),

maps it to joint torques with the linear part of the law at the previous sample, delta_tau = G^(x_{k-1}) [v_k; e_y]
(:func:`closedchain.spatial.control.spatial_computed_torque_linear`), and trains the net
(:func:`closedchain.nn.backprop_at`) at the inputs X_{k-1} that produced tau_NN,k-1. The net is then evaluated at
X_k. Only measured quantities enter: the joint and object states and the force sensor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..control.neural import STATE_WEIGHTS, TRAINING_ERRORS, UPDATES_SO_FAR, NNComputedTorque, net_weights
from ..loop import register_step
from ..nn import Weights, backprop_at, forward
from .chain import SpatialChain
from .control import (
    TASK_NAMES,
    SpatialCTSettings,
    SpatialCTState,
    SpatialLinearWork,
    held_torque,
    internal_wrench_coordinates,
    rotation_error,
    sample_command,
    spatial_computed_torque_linear,
    spatial_ct_state,
    spatial_linear_work,
    without_gravity,
)
from .run import STAGES
from .scenario import SpatialSystem


class SpatialNetInputs(NamedTuple):
    """How the desired motion and internal wrenches become the net's inputs X (n_in,).

    For the selected coordinates c (``idx``): X = gain * [offset_c / scale[0, i], rate_c / scale[1, i],
    acc_c / scale[2, i]], where for x, y, z the offset is p_d - p_ref [m], the rate v_d [m/s], the acceleration a_d
    [m/s^2], and for rx, ry, rz the offset is log(R_d R_ref^T) [rad], the rate omega_d [rad/s], the acceleration
    alpha_d [rad/s^2] (world axes); then, with ``force_input``, gain * y_d / force_scale.

    Attributes:
        idx: (n_sel,) task coordinate indices into TASK_NAMES; p_ref: (3,) [m] and R_ref: (3, 3) the desired pose at
        t = 0; scale: (3, n_sel) per coordinate the offset, rate and acceleration scales; force_scale [N, N m];
        gain [-]; force_input: bool.
    """

    idx: np.ndarray
    p_ref: np.ndarray
    R_ref: np.ndarray
    scale: np.ndarray
    force_scale: float
    gain: float
    force_input: bool

    def size(self, n_int: int) -> int:
        return 3 * len(self.idx) + (n_int if self.force_input else 0)


@inner_kernel
def spatial_net_features(inp, y_d, w, X):
    """X (n_in,) <- the net's inputs from the desired pose the law's command has just left in ``w`` (its
    :class:`closedchain.spatial.control.SpatialCTWork`: rows p_d, v_d, omega_d, a_d, alpha_d of w.desired, and
    w.R_d) and the desired internal wrenches y_d."""
    d = w.desired
    ex, ey, ez = rotation_error(w.R_d, inp.R_ref)
    n_sel = inp.idx.shape[0]
    for i in range(n_sel):
        c = inp.idx[i]
        if c < 3:
            off = d[0, c] - inp.p_ref[c]
            rate = d[1, c]
            acc = d[3, c]
        else:
            r = c - 3
            off = ex if r == 0 else (ey if r == 1 else ez)
            rate = d[2, r]
            acc = d[4, r]
        X[i] = inp.gain * (off / inp.scale[0, i])
        X[n_sel + i] = inp.gain * (rate / inp.scale[1, i])
        X[2 * n_sel + i] = inp.gain * (acc / inp.scale[2, i])
    if inp.force_input:
        for m in range(y_d.shape[0]):
            X[3 * n_sel + m] = inp.gain * (y_d[m] / inp.force_scale)


@inner_kernel
def spatial_training_errors(model, y_d, error_mode, dt, pend_u, pend_vel, x, nu, lam_prev, v, e_y, w):
    """v (6,) [m/s^2; rad/s^2] and e_y (nc - 6,) [N, N m] <- the errors of the interval that just ended (the module
    docstring): v_k = u_{k-1} - (nu_O,k - nu_O,k-1) / dt, the command minus the object's achieved mean acceleration,
    and e_y = y_d - C(x_k)^T lam(t_k^-) from the force sensor; error_mode 1 drops e_y, 2 drops v
    (:data:`closedchain.control.neural.TRAINING_ERRORS`). ``w``: the law's work arrays (R_WO and C are scratch here).
    """
    nq = model.nq
    for r in range(6):
        v[r] = 0.0 if error_mode == 2 else pend_u[r] - (nu[nq + r] - pend_vel[r]) / dt
    n_int = e_y.shape[0]
    for m in range(n_int):
        e_y[m] = 0.0
    if n_int > 0 and error_mode != 1:
        internal_wrench_coordinates(model, x, lam_prev, w, e_y)
        for m in range(n_int):
            e_y[m] = y_d[m] - e_y[m]


@inner_kernel
def spatial_training_signal(model, lin_model, y_d, error_mode, dt, pend_u, pend_vel, pend_x, x, nu, lam_prev, lw,
                            v, e_y, delta, w):
    """delta (nq,) <- G^(x_{k-1}) [v_k; e_y] [N m] (the module docstring); v (6,) and e_y (nc - 6,) are outputs too
    (:func:`spatial_training_errors`). ``w``: the law's work arrays (scratch here)."""
    spatial_training_errors(model, y_d, error_mode, dt, pend_u, pend_vel, x, nu, lam_prev, v, e_y, w)
    spatial_computed_torque_linear(lin_model, pend_x, v, e_y, lw, delta, w)


@inner_kernel
def remember_spatial_sample(model, u, x, nu, pend_u, pend_vel, pend_x, counts):
    """Keep what the next sample's training signal needs from this one: the command u (6,), the object's twist
    nu_O (6,) and the configuration x (nx,); counts[0] = 1 (a previous sample exists)."""
    nq = model.nq
    for r in range(6):
        pend_u[r] = u[r]
        pend_vel[r] = nu[nq + r]
    for i in range(x.shape[0]):
        pend_x[i] = x[i]
    counts[0] = 1


class SpatialNNSettings(NamedTuple):
    """Settings of the spatial computed torque plus the neural compensator.

    Attributes:
        ct: the spatial law (its model is the controller's estimated model); lin_model: that model without gravity
        (its linear part's); inputs: how the net's inputs are built; dt: control interval [s]; eta: learning rate
        [-]; tau_scale: output scale tau_s [N m]; train: update the weights online; error_mode: TRAINING_ERRORS of
        the training error; force_sensor: whether the loop reads the force sensor (training with the force error,
        or the law's internal-wrench PI loop).
    """

    ct: SpatialCTSettings
    lin_model: SpatialChain
    inputs: SpatialNetInputs
    dt: float
    eta: float
    tau_scale: float
    train: bool
    error_mode: int
    force_sensor: bool


class SpatialNNState(NamedTuple):
    """What the spatial compensator carries between samples (arrays, updated in place by the step).

    Attributes:
        ct: the law's state; lin: the linear part's work arrays.
        W1: (n_hidden, n_in + 1), W2: (nq, n_hidden + 1) current weights.
        X: (n_in,) this sample's inputs; pend_X, pend_u (6,) [m/s^2; rad/s^2], pend_vel (6,) [m/s; rad/s],
            pend_x (nx,): inputs, command, object twist and configuration of the previous sample.
        a, S: (n_hidden,) hidden pre-activation and output; back: (n_hidden,) work; y: (nq,) net output;
        v: (6,), e_y: (nc - 6,) the last training errors; delta: (nq,) the last training signal.
        counts: (2,) has a previous sample (0 / 1), back-propagation steps so far.
    """

    ct: SpatialCTState
    lin: SpatialLinearWork
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    pend_X: np.ndarray
    pend_u: np.ndarray
    pend_vel: np.ndarray
    pend_x: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    v: np.ndarray
    e_y: np.ndarray
    delta: np.ndarray
    counts: np.ndarray

    weights = STATE_WEIGHTS
    n_updates = UPDATES_SO_FAR


@inner_kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """The spatial law plus tau_NN; trains first on the interval that just ended (feedback-error learning). The
    net's inputs are those of the sample time in either form of the law (the desired pose its command has left in
    the work arrays before the hold-aware form moves on to the middle of the hold)."""
    ct = settings.ct
    sample_command(ct, state.ct, k, t, x, nu, lam_sensor)
    spatial_net_features(settings.inputs, ct.y_d, state.ct.work, state.X)
    held_torque(ct, state.ct, t, x, nu, state.ct.y_c, tau, False, state.ct.u, state.ct.u)
    if settings.train and state.counts[0] == 1:
        spatial_training_signal(ct.model, settings.lin_model, ct.y_d, settings.error_mode, settings.dt, state.pend_u,
                                state.pend_vel, state.pend_x, x, nu, lam_sensor, state.lin, state.v, state.e_y,
                                state.delta, state.ct.work)
        for i in range(state.delta.shape[0]):
            state.delta[i] = state.delta[i] / settings.tau_scale
        # a, S: the hidden layer at pend_X, left by the last forward (the weights have not changed since)
        backprop_at(state.W1, state.W2, state.pend_X, state.a, state.S, state.delta, settings.eta, state.back)
        state.counts[1] += 1
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for i in range(tau.shape[0]):
        tau[i] = tau[i] + settings.tau_scale * state.y[i]
    for i in range(state.X.shape[0]):
        state.pend_X[i] = state.X[i]
    remember_spatial_sample(ct.model, state.ct.u, x, nu, state.pend_u, state.pend_vel, state.pend_x, state.counts)


register_step(SpatialNNSettings, step, STAGES)


@dataclass(frozen=True)
class SpatialNNComputedTorque(NNComputedTorque):
    """The spatial computed torque on the estimated model plus the neural compensator: the planar compensator's
    controller (weights saved in run folders, carried over trials, frozen) with the spatial step.

    Attributes:
        settings: :class:`SpatialNNSettings`; initial: the weights a run starts from; meta: a description of the
            net, saved beside its weights.
    """

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque_nn"

    @property
    def nq(self) -> int:
        return self.settings.ct.model.nq

    def init(self) -> SpatialNNState:
        model = self.settings.ct.model
        n_h, n_in1 = self.initial.W1.shape
        return SpatialNNState(spatial_ct_state(self.settings.ct), spatial_linear_work(model),
                              np.array(self.initial.W1, dtype=float), np.array(self.initial.W2, dtype=float),
                              np.zeros(n_in1 - 1), np.zeros(n_in1 - 1), np.zeros(6), np.zeros(6), np.zeros(model.nx),
                              np.zeros(n_h), np.zeros(n_h), np.zeros(n_h), np.zeros(model.nq), np.zeros(6),
                              np.zeros(model.nc - 6), np.zeros(model.nq), np.zeros(2, dtype=np.int64))


# --- building it from a scenario -----------------------------------------------------------------------------------


def _input_scales(system: SpatialSystem, idx: np.ndarray, p_ref: np.ndarray, R_ref: np.ndarray) -> np.ndarray:
    """(3, n_sel): per selected coordinate the largest |offset|, |rate| and |acceleration| along the desired motion
    at the control samples (1 where it stays at zero)."""
    st = system.settings
    rows = []
    for k in range(st.n_ctrl + 1):
        p, R, v, w, a, al = system.controller.traj.evaluate(k * st.dt_ctrl)
        off = np.r_[p - p_ref, rotation_error(np.ascontiguousarray(R), R_ref)]
        rows.append((off, np.r_[v, w], np.r_[a, al]))
    peaks = np.array([[np.max(np.abs([r[j][c] for r in rows])) for c in idx] for j in range(3)])
    return np.ascontiguousarray(np.where(peaks > 0.0, peaks, 1.0))


def spatial_net_inputs(system: SpatialSystem) -> SpatialNetInputs:
    """The input construction of the scenario's spatial compensator (``controller.nn``)."""
    cfg = system.scenario.controller.nn
    idx = np.array([TASK_NAMES.index(n) for n in cfg.inputs], dtype=np.int64)
    p_ref, R_ref, *_ = system.controller.traj.evaluate(0.0)
    p_ref, R_ref = np.ascontiguousarray(p_ref, dtype=float), np.ascontiguousarray(R_ref, dtype=float)
    if cfg.input_scale is not None:
        scale = np.ascontiguousarray(np.repeat(np.array(cfg.input_scale, dtype=float)[:, None], len(idx), axis=1))
    else:
        scale = _input_scales(system, idx, p_ref, R_ref)
    y_d = system.controller.y_d
    if cfg.force_scale is not None:
        force_scale = float(cfg.force_scale)
    else:
        force_scale = float(np.max(np.abs(y_d))) if y_d.size and np.any(y_d) else 1.0
    return SpatialNetInputs(idx, p_ref, R_ref, scale, force_scale, float(cfg.input_gain),
                            bool(cfg.force_input and y_d.size > 0))


def spatial_nn_meta(system: SpatialSystem, inputs: SpatialNetInputs, n_out: int) -> dict:
    """A description of a net of ``n_out`` outputs on the spatial law, saved beside its weights."""
    cfg = system.scenario.controller.nn
    model = system.controller.model
    return {"controller": system.scenario.controller.type, "n_in": inputs.size(model.nc - 6), "n_hidden": cfg.hidden,
            "n_out": n_out, "tau_scale": cfg.tau_scale, "inputs": list(cfg.inputs),
            "force_input": inputs.force_input, "scenario": system.scenario.name}


def build(system: SpatialSystem, *, weights: Weights | None = None) -> SpatialNNComputedTorque:
    """The scenario's spatial compensator; ``weights`` overrides its initial weights.

    Raises:
        ScenarioError: for a weights file that cannot be read or does not fit the net.
    """
    cfg = system.scenario.controller.nn
    law = system.controller
    inputs = spatial_net_inputs(system)
    initial = net_weights(cfg, inputs.size(law.model.nc - 6), law.model.nq, weights)
    mode = TRAINING_ERRORS[cfg.training_error]
    settings = SpatialNNSettings(law, without_gravity(law.model), inputs, float(system.settings.dt_ctrl),
                                 float(cfg.eta), float(cfg.tau_scale), bool(cfg.train), mode,
                                 bool(cfg.train and cfg.training_error != "motion") or law.force_sensor)
    return SpatialNNComputedTorque(settings, initial, spatial_nn_meta(system, inputs, law.model.nq))
