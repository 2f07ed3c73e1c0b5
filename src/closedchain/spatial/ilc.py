"""Iterative learning control (ILC) on the spatial object-space computed torque: a feed-forward torque per sample,
learned over trials (docs/spatial.md, "Iterative learning control and internal-wrench feedback"; the planar
:mod:`closedchain.control.ilc` in space).

    tau_k = tau_CT(estimated model, sample k) + tau_ff[k]

At sample k+1 the controller measures how far interval k fell short with the spatial compensator's feedback-error
signal (:func:`closedchain.spatial.neural.spatial_training_signal`),

    v = u_k - (nu_O,k+1 - nu_O,k) / dt,   e_y = y_d - C(x_k+1)^T lam(t_k+1^-),   delta_tau = G^(x_k) [v; e_y],

and adds ``controller.ilc.gain`` delta_tau to tau_ff[k], which the next trial applies at sample k. The last interval
is learned at the sample after it, which the loop adds for this controller (``learns_last_interval``). The table is
the planar ILC's (its file, its checks, its run-folder files): zero in the first trial, or the file
``controller.ilc.feedforward`` names.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..control.ilc import ILCComputedTorque, initial_table
from ..control.neural import TRAINING_ERRORS, UPDATES_SO_FAR
from ..loop import register_step
from .chain import SpatialChain
from .control import SpatialCTSettings, SpatialCTState, SpatialLinearWork, spatial_ct_state, spatial_linear_work
from .control import step as ct_step
from .control import without_gravity
from .neural import remember_spatial_sample, spatial_training_signal
from .run import STAGES
from .scenario import SpatialSystem

TRAINING_FEEDBACK = TRAINING_ERRORS["feedback"]
"""The update learns from both the motion error v and the internal-wrench error e_y."""


class SpatialILCSettings(NamedTuple):
    """Settings of the spatial computed torque plus ILC.

    Attributes:
        ct: the spatial law (its model is the controller's estimated model); lin_model: that model without gravity
        (the linear part's); dt: control interval [s]; gain: learning gain [-]; train: update the table;
        force_sensor: whether the loop reads the force sensor (the update's e_y, or the law's PI loop).
    """

    ct: SpatialCTSettings
    lin_model: SpatialChain
    dt: float
    gain: float
    train: bool
    force_sensor: bool


class SpatialILCState(NamedTuple):
    """The table and what the update needs from the previous sample (arrays, updated in place by the step).

    Attributes:
        ct: the law's state; lin: the linear part's work arrays.
        ff: (K, nq) feed-forward torque per sample [N m or N].
        pend_u (6,) [m/s^2; rad/s^2], pend_vel (6,) [m/s; rad/s], pend_x (nx,): command, object twist and
            configuration of the previous sample.
        v: (6,), e_y: (nc - 6,) the last update's errors; delta: (nq,) the last update before the gain [N m].
        counts: (2,) has a previous sample (0 / 1), updates so far.
    """

    ct: SpatialCTState
    lin: SpatialLinearWork
    ff: np.ndarray
    pend_u: np.ndarray
    pend_vel: np.ndarray
    pend_x: np.ndarray
    v: np.ndarray
    e_y: np.ndarray
    delta: np.ndarray
    counts: np.ndarray

    @property
    def feedforward(self) -> np.ndarray:
        """The table as it ended (a copy)."""
        return self.ff.copy()

    n_updates = UPDATES_SO_FAR


@inner_kernel
def step(settings, state, k, t, x, nu, lam_sensor, tau):
    """The spatial law plus tau_ff[k]; first adds the update for the interval that just ended to tau_ff[k-1]."""
    ct = settings.ct
    ct_step(ct, state.ct, k, t, x, nu, lam_sensor, tau)
    K = state.ff.shape[0]
    if settings.train and state.counts[0] == 1 and 0 < k <= K:
        spatial_training_signal(ct.model, settings.lin_model, ct.y_d, TRAINING_FEEDBACK, settings.dt, state.pend_u,
                                state.pend_vel, state.pend_x, x, nu, lam_sensor, state.lin, state.v, state.e_y,
                                state.delta, state.ct.work)
        for i in range(tau.shape[0]):
            state.ff[k - 1, i] += settings.gain * state.delta[i]
        state.counts[1] += 1
    if k < K:
        for i in range(tau.shape[0]):
            tau[i] += state.ff[k, i]
    remember_spatial_sample(ct.model, state.ct.u, x, nu, state.pend_u, state.pend_vel, state.pend_x, state.counts)


register_step(SpatialILCSettings, step, STAGES, learns_last_interval=True)


@dataclass(frozen=True)
class SpatialILCComputedTorque(ILCComputedTorque):
    """The spatial computed torque on the estimated model plus a feed-forward torque per sample, learned over
    trials: the planar ILC controller (its table carried over trials, saved in run folders) with the spatial step.

    Attributes:
        settings: :class:`SpatialILCSettings`; initial: (K, nq) the table a run starts from; meta: a description of
            the table, saved beside it.
    """

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque_ilc"

    @property
    def nq(self) -> int:
        return self.settings.ct.model.nq

    def init(self) -> SpatialILCState:
        model = self.settings.ct.model
        return SpatialILCState(spatial_ct_state(self.settings.ct), spatial_linear_work(model),
                               np.array(self.initial, dtype=float), np.zeros(6), np.zeros(6), np.zeros(model.nx),
                               np.zeros(6), np.zeros(model.nc - 6), np.zeros(model.nq), np.zeros(2, dtype=np.int64))


def build(system: SpatialSystem) -> SpatialILCComputedTorque:
    """The scenario's spatial ILC controller.

    Raises:
        ScenarioError: naming ``controller.ilc.feedforward``, for a table file that cannot be read or whose shape is
            not (n_ctrl, nq).
    """
    cfg = system.scenario.controller.ilc
    law = system.controller
    shape = (system.settings.n_ctrl, law.model.nq)
    initial = initial_table(cfg, shape)
    train = bool(cfg.train)
    settings = SpatialILCSettings(law, without_gravity(law.model), float(system.settings.dt_ctrl), float(cfg.gain),
                                  train, train or law.force_sensor)
    meta = {"controller": SpatialILCComputedTorque.name, "n_ctrl": shape[0], "nq": shape[1],
            "scenario": system.scenario.name}
    return SpatialILCComputedTorque(settings, initial, meta)
