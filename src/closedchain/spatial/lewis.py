"""Lewis, Yesildirek and Liu's stably tuned net (1996) on the spatial object-space computed torque (docs/spatial.md,
"Reference compensation and Lewis's tuning in space"; the planar :mod:`closedchain.control.lewis` in space).

    r = [v_d - v; omega_d - omega] + Lambda [p_d - p; log(R_d R^T)],   u' = u + a_s W2 [S(W1 [X; 1]); 1]

The spatial law's command u = acc_d + Kd (vel_d - vel) + Kp e is acc_d + Kd r with Lambda = Kp / Kd per coordinate
(position and orientation, world axes): the law's feedback is Lewis's K_v r with the filtered error r (6,). The net
(the spatial compensator's inputs, :class:`closedchain.spatial.neural.SpatialNetInputs`) adds an object acceleration
(output scale ``controller.lewis.acc_scale``) that the law turns into torques; the internal wrenches are the law's
own. Its weights follow Lewis's tuning laws with the e-modification, integrated over each control interval dt at
the sample's inputs X and filtered error r, with the planar kernel :func:`closedchain.control.lewis.tuning_step`:

    W2 += dt F [ r (S_b - S'(a) * a)_b^T - kappa |r| W2 ]
    W1 += dt G [ (S'(a) * (W2_h^T r)) [X; 1]^T - kappa |r| W1 ]

The first terms are the gradients of r . y (back-propagation of r), W2's second term Lewis's correction for the
hidden layer's first-order expansion, and the kappa terms bound the weights whatever the error. With r = 0 nothing
changes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..control.hold_aware import MIDPOINT
from ..control.lewis import tuning_step
from ..control.neural import STATE_WEIGHTS, UPDATES_SO_FAR, NNComputedTorque, net_weights
from ..loop import register_step
from ..nn import Weights, forward
from ..scenario.load import ScenarioError
from .control import (
    SpatialCTSettings,
    SpatialCTState,
    held_torque,
    sample_command,
    spatial_ct_state,
)
from .neural import SpatialNetInputs, spatial_net_features, spatial_net_inputs, spatial_nn_meta
from .run import STAGES
from .scenario import SpatialSystem


class SpatialLewisSettings(NamedTuple):
    """Settings of the spatial computed torque with the stably tuned net.

    Attributes:
        ct: the spatial law; inputs: how the net's inputs are built; dt: control interval [s];
        acc_scale: output scale [m/s^2, rad/s^2]; lam: (6,) Lambda = Kp / Kd for [position; orientation] [1/s];
        F, G: tuning gains of the output and hidden weights [s/m]; kappa: e-modification gain [-];
        train: update the weights; force_sensor: whether the loop reads the force sensor (only for the law's internal-wrench PI loop).
    """

    ct: SpatialCTSettings
    inputs: SpatialNetInputs
    dt: float
    acc_scale: float
    lam: np.ndarray
    F: float
    G: float
    kappa: float
    train: bool
    force_sensor: bool


class SpatialLewisState(NamedTuple):
    """Weights and work arrays.

    Attributes:
        ct: the law's state (its ``u`` is the moved command the law was solved for); W1, W2: (6, n_hidden + 1)
        weights; X: (n_in,) inputs; a, S, back: (n_hidden,); y: (6,) output; r: (6,) filtered error [m/s; rad/s];
        du: (6,) the command's move [m/s^2; rad/s^2]; u_nom: (6,) the unmoved command [m/s^2; rad/s^2];
        counts: (2,) unused, updates so far.
    """

    ct: SpatialCTState
    W1: np.ndarray
    W2: np.ndarray
    X: np.ndarray
    a: np.ndarray
    S: np.ndarray
    back: np.ndarray
    y: np.ndarray
    r: np.ndarray
    du: np.ndarray
    u_nom: np.ndarray
    counts: np.ndarray

    weights = STATE_WEIGHTS
    n_updates = UPDATES_SO_FAR


@inner_kernel
def spatial_filtered_error(lam, nu, nq, w, r):
    """r (6,) <- [v_d - v; omega_d - omega] + lam * [p_d - p; e_R] [m/s; rad/s], from the desired twist and the pose
    error that :func:`closedchain.spatial.control.spatial_command` left in ``w`` (w.desired rows 1-2, w.error) and
    the measured twist nu[nq:nq + 6]."""
    d = w.desired
    for i in range(3):
        r[i] = (d[1, i] - nu[nq + i]) + lam[i] * w.error[i]
        r[3 + i] = (d[2, i] - nu[nq + 3 + i]) + lam[3 + i] * w.error[3 + i]


@inner_kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """The net's move at the sample's inputs, the spatial law for the moved command (in either form of the hold:
    :func:`closedchain.spatial.control.held_torque`), then the tuning."""
    ct = settings.ct
    w = state.ct.work
    sample_command(ct, state.ct, k, t, x, nu, lam_sensor)  # y_c: y_d, or corrected by the law's PI loop
    spatial_net_features(settings.inputs, ct.y_d, w, state.X)
    forward(state.W1, state.W2, state.X, state.a, state.S, state.y)
    for i in range(6):
        state.du[i] = settings.acc_scale * state.y[i]
    held_torque(ct, state.ct, t, x, nu, state.ct.y_c, tau, True, state.du, state.u_nom)
    if settings.train:
        # r of the state the law was solved for, against the desired motion there (the pose error and desired twist
        # that its last command left in w; in the hold-aware form at the predicted mid-interval state)
        if ct.hold == MIDPOINT:
            spatial_filtered_error(settings.lam, w.nu_m, ct.model.nq, w, state.r)
        else:
            spatial_filtered_error(settings.lam, nu, ct.model.nq, w, state.r)
        tuning_step(state.W1, state.W2, state.X, state.a, state.S, state.r, settings.F * settings.dt,
                    settings.G * settings.dt, settings.kappa, state.back)
        state.counts[1] += 1


register_step(SpatialLewisSettings, step, STAGES)


@dataclass(frozen=True)
class SpatialLewisComputedTorque(NNComputedTorque):
    """The spatial computed torque on the estimated model plus a net with Lewis's stable tuning laws (the planar
    compensator's controller: weights saved in run folders, carried over trials, frozen)."""

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque_lewis"

    @property
    def nq(self) -> int:
        return self.settings.ct.model.nq

    def init(self) -> SpatialLewisState:
        n_h, n_in1 = self.initial.W1.shape
        return SpatialLewisState(spatial_ct_state(self.settings.ct), np.array(self.initial.W1, dtype=float),
                                 np.array(self.initial.W2, dtype=float), np.zeros(n_in1 - 1), np.zeros(n_h),
                                 np.zeros(n_h), np.zeros(n_h), np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6),
                                 np.zeros(2, dtype=np.int64))


def build(system: SpatialSystem, *, weights: Weights | None = None) -> SpatialLewisComputedTorque:
    """The scenario's spatial stably tuned net; ``weights`` overrides its initial weights.

    Raises:
        ScenarioError: for a velocity gain that is zero (Lambda = Kp / Kd needs Kd > 0), or a weights file that
            cannot be read or does not fit the net.
    """
    ctrl = system.scenario.controller
    law = system.controller
    zero = [name for name, value in (("kd_pos", ctrl.kd_pos), ("kd_rot", ctrl.kd_rot)) if not value > 0.0]
    if zero:
        raise ScenarioError(f"controller.{zero[0]}: spatial_computed_torque_lewis needs every velocity gain > 0 (its "
                            f"filtered error uses Lambda = kp / kd); got {getattr(ctrl, zero[0])}")
    cfg = ctrl.lewis
    inputs = spatial_net_inputs(system)
    n_out = 6
    initial = net_weights(ctrl.nn, inputs.size(law.model.nc - 6), n_out, weights)
    lam = np.ascontiguousarray(law.kp / law.kd, dtype=float)
    settings = SpatialLewisSettings(law, inputs, float(system.settings.dt_ctrl), float(cfg.acc_scale), lam,
                                    float(cfg.F), float(cfg.G), float(cfg.kappa), bool(ctrl.nn.train), law.force_sensor)
    return SpatialLewisComputedTorque(settings, initial, spatial_nn_meta(system, inputs, n_out))
