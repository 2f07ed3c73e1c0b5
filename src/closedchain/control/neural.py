"""Computed torque plus an online-trained neural compensator (MODEL.md section 7, paper Fig. 2).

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
from typing import Any, NamedTuple

import numpy as np

from .._jit import kernel
from ..contact import internal_forces
from ..nn import Weights, backprop_step, forward
from ..trajectory import TaskTrajectory, desired_at
from .base import Measurement
from .computed_torque import ComputedTorque, computed_torque_linear


@dataclass(frozen=True)
class NetInputs:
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

    def features(self, trajectory: TaskTrajectory, t: float, f_d: np.ndarray) -> np.ndarray:
        X = np.empty(self.size(len(f_d)))
        tr = trajectory
        net_features(tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, t, self.idx, self.offset, self.scale, f_d,
                     self.force_scale, self.gain, self.force_input, X)
        return X


@kernel
def net_features(offset, sines, minjerk, is_minjerk, t, idx, in_offset, in_scale, f_d, force_scale, gain,
                 force_input, X):
    """The net's inputs X at time t (see :class:`NetInputs`); X: (n_in,) output."""
    n = offset.shape[0]
    p_d = np.empty(n)
    pd_d = np.empty(n)
    pdd_d = np.empty(n)
    desired_at(offset, sines, minjerk, is_minjerk, t, p_d, pd_d, pdd_d)
    n_sel = idx.shape[0]
    for i in range(n_sel):
        X[i] = gain * ((p_d[idx[i]] - in_offset[i]) / in_scale[0])
        X[n_sel + i] = gain * (pd_d[idx[i]] / in_scale[1])
        X[2 * n_sel + i] = gain * (pdd_d[idx[i]] / in_scale[2])
    if force_input:
        for m in range(f_d.shape[0]):
            X[3 * n_sel + m] = gain * (f_d[m] / force_scale)


@kernel
def task_rates(model, zd, out):
    """Task velocity P zd (n_task,) [m/s, rad/s]."""
    for r in range(model.n_task):
        acc = 0.0
        for j in range(model.nz):
            acc += model.task_P[r, j] * zd[j]
        out[r] = acc


TRAINING_ERRORS = {"feedback": 0, "motion": 1, "force": 2}


@kernel
def training_signal(model, f_d, error_mode, dt, pend_u, pend_pd, pend_z, z, zd, lam_prev, delta):
    """delta_tau = G^(z_{k-1}) [v_k; e_F] (MODEL.md section 7); delta: (nq,) output [N m].

    v_k = u_{k-1} - (P zd_k - P zd_{k-1}) / dt and e_F = f_d - C(z_k)^T lam(t_k^-); error_mode 1 drops e_F,
    2 drops v.
    """
    n = model.n_task
    pd = np.empty(n)
    task_rates(model, zd, pd)
    v = np.empty(n)
    for r in range(n):
        v[r] = 0.0 if error_mode == 2 else pend_u[r] - (pd[r] - pend_pd[r]) / dt
    e_f = np.zeros(model.n_int)
    if model.n_int > 0 and error_mode != 1:
        f_meas = np.empty(model.n_int)
        internal_forces(model, z, lam_prev, f_meas)
        for m in range(model.n_int):
            e_f[m] = f_d[m] - f_meas[m]
    computed_torque_linear(model, pend_z, v, e_f, delta)


class _Pending(NamedTuple):
    X: np.ndarray
    u: np.ndarray
    pd: np.ndarray
    z: np.ndarray


class NNState(NamedTuple):
    """What the compensator carries between samples.

    Attributes:
        weights: current net weights; pending: the previous sample (None at the start of a trial);
        n_updates: back-propagation steps taken so far.
    """

    weights: Weights
    pending: _Pending | None
    n_updates: int


@dataclass(frozen=True)
class NNComputedTorque:
    """Computed torque on the estimated model plus the neural compensator.

    Attributes:
        ct: the computed-torque part (its model is the controller's estimated model).
        inputs: input construction; initial: weights at the start of a run.
        dt_ctrl: control interval [s]; eta: learning rate [-]; tau_scale: output scale tau_s [N m].
        train: update the weights online; training_error: "feedback", "motion" or "force".
    """

    ct: ComputedTorque
    inputs: NetInputs
    initial: Weights
    dt_ctrl: float
    eta: float = 0.05
    tau_scale: float = 10.0
    train: bool = True
    training_error: str = "feedback"
    meta: dict = field(default_factory=dict)

    @property
    def uses_force_sensor(self) -> bool:
        return self.train and self.training_error != "motion"

    def init(self) -> NNState:
        return NNState(Weights(self.initial.W1.copy(), self.initial.W2.copy()), None, 0)

    def training_signal(self, pending: _Pending, meas: Measurement) -> np.ndarray:
        """delta_tau (nq,) [N m] for the interval that ended at this measurement (MODEL.md section 7)."""
        m = self.ct.model
        delta = np.empty(m.nq)
        training_signal(m, self.ct.f_d, TRAINING_ERRORS[self.training_error], self.dt_ctrl, pending.u, pending.pd,
                        pending.z, meas.z, meas.zd, meas.lam_prev, delta)
        return delta

    def step(self, state: NNState, meas: Measurement) -> tuple[np.ndarray, NNState, dict[str, Any]]:
        m = self.ct.model
        tau_ct, _, info = self.ct.step(None, meas)
        X = self.inputs.features(self.ct.trajectory, meas.t, self.ct.f_d)
        weights = state.weights
        n_updates = state.n_updates
        if self.train and state.pending is not None:
            delta = self.training_signal(state.pending, meas)
            weights = Weights(weights.W1.copy(), weights.W2.copy())
            backprop_step(weights.W1, weights.W2, state.pending.X, delta / self.tau_scale, self.eta)
            n_updates += 1
            info["delta_tau"] = delta
        a = np.empty(weights.W1.shape[0])
        S = np.empty(weights.W1.shape[0])
        y = np.empty(weights.W2.shape[0])
        forward(weights.W1, weights.W2, X, a, S, y)
        tau_nn = self.tau_scale * y
        info["tau_nn"] = tau_nn
        pd = np.empty(m.n_task)
        task_rates(m, meas.zd, pd)
        pending = _Pending(X, info["u"], pd, meas.z.copy())
        return tau_ct + tau_nn, NNState(weights, pending, n_updates), info
