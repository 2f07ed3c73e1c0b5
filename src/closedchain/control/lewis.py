"""Computed torque with a net tuned on line by the stable laws of Lewis, Yesildirek and Liu (1996).

    r = (pd_d - pd) + Lambda (p_d - p),   u' = u + a_s W2 [S(W1 [X; 1]); 1],   Lambda = Kp / Kd

The paper's computed-torque command u = pdd_d + Kd (pd_d - pd) + Kp (p_d - p) is pdd_d + Kd r: the law's
feedback is Lewis's K_v r with the filtered tracking error r. The net adds a task acceleration (output scale
``controller.lewis.acc_scale``) that the computed-torque law, either hold form, turns into torques; the
internal force is the computed-torque law's (add ``controller.force_kp / force_ki`` for a loop on it). Its
weights follow Lewis's tuning laws with the e-modification term, integrated over each control interval dt,
at the sample's inputs X and filtered error r:

    W2 += dt F [ r (S_b - S'(a) * a)_b^T - kappa |r| W2 ]
    W1 += dt G [ (S'(a) * (W2_h^T r)) [X; 1]^T - kappa |r| W1 ]

with S_b = [S; 1], (S'(a) * a)_b = [S'(a) * a; 0] and W2_h the columns of W2 without the bias (taken before
the update). The first terms are gradient-like (back-propagation of r); the second term of W2's law is Lewis's
correction for the hidden layer's Taylor expansion, and the kappa terms keep the weights bounded whatever the
error (no persistent excitation needed). With no error (r = 0) nothing changes.

See docs/controllers.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..loop import register_step
from ..nn import Weights, forward
from ..scenario.compile import System
from ..scenario.load import ScenarioError
from .computed_torque import CTSettings, CTState, ct_law, ct_settings, ct_state
from .hold_aware import MIDPOINT
from .neural import NNComputedTorque, NetInputs, initial_net, net_features, net_inputs, nn_meta


class LewisSettings(NamedTuple):
    """Settings of computed torque with the stably tuned net.

    Attributes:
        ct: the computed-torque part; inputs: the net's inputs; dt: control interval [s];
        acc_scale: output scale [m/s^2, rad/s^2]; lam: (n_task,) Lambda = Kp / Kd [1/s];
        F, G: tuning gains of the output and hidden weights [s/m]; kappa: e-modification gain [-];
        train: update the weights; force_sensor: only for the computed-torque part's force loop.
    """

    ct: CTSettings
    inputs: NetInputs
    dt: float
    acc_scale: float
    lam: np.ndarray
    F: float
    G: float
    kappa: float
    train: bool
    force_sensor: bool


class LewisState(NamedTuple):
    """Weights and work arrays.

    Attributes:
        ct: the computed-torque part's state; W1, W2: weights; X: (n_in,) inputs; a, S, back: (n_hidden,);
        y: (n_task,) output; r: (n_task,) filtered error; du: (n_task,) the move of the task command;
        df: (n_int,) zeros (the net leaves the internal force alone); u_nom: (n_task,) the unmoved command;
        counts: (2,) unused, updates so far.
    """

    ct: CTState
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    r: np.ndarray
    du: np.ndarray
    df: np.ndarray
    u_nom: np.ndarray
    counts: np.ndarray


@inner_kernel
def filtered_error(model, lam, z, zd, desired, r):
    """r = (pd_d - P zd) + lam (p_d - P z) (n_task,), with desired[0] = p_d and desired[1] = pd_d."""
    for i in range(model.n_task):
        p = 0.0
        pd = 0.0
        for j in range(model.nz):
            p += model.task_P[i, j] * z[j]
            pd += model.task_P[i, j] * zd[j]
        r[i] = (desired[1, i] - pd) + lam[i] * (desired[0, i] - p)


@inner_kernel
def tuning_step(W1, W2, X, a, S, r, F_dt, G_dt, kappa, back):
    """One interval of the tuning laws (module docstring) at inputs X, hidden a and S, filtered error r."""
    n_h, n_in1 = W1.shape
    n_in = n_in1 - 1
    norm = 0.0
    for o in range(r.shape[0]):
        norm += r[o] * r[o]
    norm = np.sqrt(norm)
    for i in range(n_h):
        acc = 0.0
        for o in range(W2.shape[0]):
            acc += W2[o, i] * r[o]
        ell = 1.0 / (1.0 + math.exp(-a[i]))
        back[i] = 1.8 * ell * (1.0 - ell)
        a[i] = back[i] * a[i]  # S'(a) * a, for the output law
        back[i] = back[i] * acc
    for o in range(W2.shape[0]):
        for i in range(n_h):
            W2[o, i] += F_dt * ((S[i] - a[i]) * r[o] - kappa * norm * W2[o, i])
        W2[o, n_h] += F_dt * (r[o] - kappa * norm * W2[o, n_h])
    for i in range(n_h):
        for j in range(n_in):
            W1[i, j] += G_dt * (back[i] * X[j] - kappa * norm * W1[i, j])
        W1[i, n_in] += G_dt * (back[i] - kappa * norm * W1[i, n_in])


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """The net's move at the sample's inputs, the computed-torque law for the moved command, then the tuning."""
    ct = settings.ct
    w = state.ct.work
    net_features(ct, settings.inputs, t, state.X, w.desired)
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for i in range(state.du.shape[0]):
        state.du[i] = settings.acc_scale * state.y[i]
    ct_law(ct, state.ct, k, t, z, zd, lam_sensor, tau, True, state.du, state.df, state.u_nom)
    if settings.train:
        # the error of the state the law was solved for, against the desired motion there (w.desired is at t_m)
        if ct.hold == MIDPOINT:
            filtered_error(ct.est, settings.lam, w.z_m, w.zd_m, w.desired, state.r)
        else:
            filtered_error(ct.est, settings.lam, z, zd, w.desired, state.r)
        tuning_step(state.W1, state.W2, state.X, state.a, state.S, state.r, settings.F * settings.dt,
                    settings.G * settings.dt, settings.kappa, state.back)
        state.counts[1] += 1


register_step(LewisSettings, step)


@dataclass(frozen=True)
class LewisComputedTorque(NNComputedTorque):
    """Computed torque on the estimated model plus a net with Lewis's stable tuning laws."""

    step_kernel = staticmethod(step)
    name = "computed_torque_lewis"

    def init(self) -> LewisState:
        est = self.settings.ct.est
        n_h, n_in1 = self.initial.W1.shape
        n = est.n_task
        return LewisState(ct_state(est), np.array(self.initial.W1, dtype=float),
                          np.array(self.initial.W2, dtype=float), np.zeros(n_in1 - 1), np.zeros(n_h), np.zeros(n_h),
                          np.zeros(n_h), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(est.n_int), np.zeros(n),
                          np.zeros(2, dtype=np.int64))


def build(system: System, *, weights: Weights | None = None) -> LewisComputedTorque:
    """The scenario's stably tuned net; ``weights`` overrides its initial weights."""
    ctrl = system.scenario.controller
    cfg = ctrl.lewis
    inputs = net_inputs(system)
    n_out = system.model.n_task
    ct = ct_settings(system)
    if np.any(system.kd <= 0.0):
        raise ScenarioError(f"controller.kd: computed_torque_lewis needs every velocity gain > 0 (its filtered error "
                            f"uses Lambda = kp / kd); got {system.kd.tolist()}")
    lam = np.ascontiguousarray(system.kp / system.kd, dtype=float)
    settings = LewisSettings(ct, inputs, float(system.settings.dt_ctrl), float(cfg.acc_scale), lam, float(cfg.F),
                             float(cfg.G), float(cfg.kappa), bool(ctrl.nn.train), ct.force_sensor)
    return LewisComputedTorque(settings, initial_net(system, inputs, n_out, weights), nn_meta(system, inputs, n_out))
