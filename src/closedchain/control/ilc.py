"""Computed torque plus iterative learning control (ILC) over trials: a feed-forward torque per sample.

    tau_k = tau_CT(estimated model, sample k) + tau_ff[k]

The paper's trials repeat one motion from one start, so the part of the error that the model error causes
repeats too. ILC learns it sample by sample: at sample k+1 the controller measures how far interval k fell
short, with the feedback-error signal of the neural compensator (docs/model.md §7),

    v = u_k - (pd_{k+1} - pd_k) / dt,   e_F = f_d - f_int(t_{k+1}^-),   delta_tau = G^(z_k) [v; e_F],

and adds ``gain`` delta_tau to tau_ff[k], which the next trial applies at sample k. With the controller's
model off by a factor c (the half model: c = 0.5), each trial removes about a fraction gain c of what is
left once the motion is near the desired one; the default 0.8 was the fastest on the half model, whose first
trials leave the friction cone. Entry k is applied before it is updated in the same trial, so updating in
place is the same as keeping two tables. The last interval is learned at the sample after it, which the loop
adds for this controller (``learns_last_interval``). The table of the first trial is zero, or the file named
by ``controller.ilc.feedforward``. See docs/controllers.md.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel
from ..loop import register_step
from ..scenario.compile import System
from ..scenario.load import ScenarioError
from .base import CompiledController
from .computed_torque import CTSettings, CTState, ct_settings, ct_state
from .computed_torque import step as ct_step
from .neural import TRAINING_ERRORS, remember_sample, training_signal

FEEDFORWARD_INITIAL = "ilc_feedforward_initial.npz"
"""In a run folder: the table the run started from (its scenario.toml names it)."""
FEEDFORWARD_FINAL = "ilc_feedforward.npz"
"""In a run folder: the table the run ended with (what the next trial starts from)."""


class ILCSettings(NamedTuple):
    """Settings of computed torque plus ILC.

    Attributes:
        ct: the computed-torque part; dt: control interval [s]; gain: learning gain [-];
        train: update the table; force_sensor: True (the update reads the force sensor).
    """

    ct: CTSettings
    dt: float
    gain: float
    train: bool
    force_sensor: bool


class ILCState(NamedTuple):
    """The table and what the update needs from the previous sample.

    Attributes:
        ct: the computed-torque part's state; ff: (K, nq) feed-forward torque per sample [N m];
        pend_u (n_task,), pend_pd (n_task,): command and task rate of the previous sample;
        delta: (nq,) the last update [N m]; counts: (2,) has a previous sample (0 / 1), updates so far.
    """

    ct: CTState
    ff: np.ndarray
    pend_u: np.ndarray
    pend_pd: np.ndarray
    delta: np.ndarray
    counts: np.ndarray

    @property
    def feedforward(self) -> np.ndarray:
        """The table as it ended (a copy)."""
        return self.ff.copy()


TRAINING_FEEDBACK = TRAINING_ERRORS["feedback"]


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    """Adds the update for the interval that just ended to tau_ff[k-1]; then computed torque plus tau_ff[k]."""
    ct = settings.ct
    K = state.ff.shape[0]
    if settings.train and state.counts[0] == 1 and 0 < k <= K:
        training_signal(ct.est, ct.f_d, TRAINING_FEEDBACK, settings.dt, state.pend_u, state.pend_pd, z, zd,
                        lam_sensor, state.delta, state.ct.work)
        for i in range(tau.shape[0]):
            state.ff[k - 1, i] += settings.gain * state.delta[i]
        state.counts[1] += 1
    ct_step(ct, state.ct, k, t, z, zd, lam_sensor, tau)
    if k < K:
        for i in range(tau.shape[0]):
            tau[i] += state.ff[k, i]
    remember_sample(ct.est, state.ct.u, zd, state.pend_u, state.pend_pd, state.counts)


register_step(ILCSettings, step, learns_last_interval=True)


def save_feedforward(path: Path, table: np.ndarray, meta: dict) -> None:
    """Write a feed-forward table and what it was learned for to an .npz file."""
    with open(path, "wb") as fh:
        np.savez(fh, ff=table, meta=np.array(json.dumps(meta, sort_keys=True)))


def load_feedforward(path: Path, shape: tuple[int, int]) -> np.ndarray:
    """Read a table written by :func:`save_feedforward`, checked against the scenario's (K, nq)."""
    path = Path(path)
    what = "controller.ilc.feedforward"
    if not path.is_file():
        raise ScenarioError(f"{what}: file {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            table = np.array(data["ff"], dtype=float)
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ScenarioError(f"{what}: {path} is not a closedchain feed-forward file ({exc})") from None
    if table.shape != shape:
        raise ScenarioError(f"{what}: {path} holds a table of shape {table.shape}; this scenario needs {shape} "
                            "(one row per control interval, one column per joint)")
    if not np.all(np.isfinite(table)):
        raise ScenarioError(f"{what}: {path}: {np.count_nonzero(~np.isfinite(table))} entries are not finite")
    return table


@dataclass(frozen=True)
class ILCComputedTorque(CompiledController):
    """Computed torque on the estimated model plus a feed-forward torque per sample, learned over trials.

    Attributes:
        settings: :class:`ILCSettings`; initial: (K, nq) the table a run starts from; meta: a description of
            the table, saved beside it.
    """

    step_kernel = staticmethod(step)
    name = "computed_torque_ilc"
    learned_file = FEEDFORWARD_FINAL
    learned_what = "feed-forward table"
    initial: np.ndarray = None
    meta: dict = field(default_factory=dict)

    @property
    def nq(self) -> int:
        return self.settings.ct.est.nq

    def init(self) -> ILCState:
        est = self.settings.ct.est
        return ILCState(ct_state(est), np.array(self.initial, dtype=float), np.zeros(est.n_task),
                        np.zeros(est.n_task), np.zeros(est.nq), np.zeros(2, dtype=np.int64))

    @staticmethod
    def learned(state: ILCState) -> np.ndarray:
        """What a run learned: the table it ended with."""
        return state.feedforward

    def starting_from(self, table: np.ndarray) -> ILCComputedTorque:
        """The same controller, starting from another table (the next trial)."""
        return type(self)(self.settings, np.array(table, dtype=float), self.meta)

    def save_learned(self, folder: Path, state: ILCState, scenario):
        """Write the start and end tables into a run folder; returns the scenario that starts from the first."""
        save_feedforward(folder / FEEDFORWARD_INITIAL, self.initial, self.meta)
        save_feedforward(folder / FEEDFORWARD_FINAL, state.ff, self.meta)
        data = scenario.model_dump()
        data["controller"]["ilc"]["feedforward"] = FEEDFORWARD_INITIAL
        return type(scenario).model_validate(data)


def initial_table(cfg, shape: tuple[int, int]) -> np.ndarray:
    """The table a run starts from: the file ``controller.ilc.feedforward`` names (``cfg``: the scenario's
    ``controller.ilc``), checked against (K, nq), or zeros."""
    return load_feedforward(Path(cfg.feedforward), shape) if cfg.feedforward else np.zeros(shape)


def build(system: System) -> ILCComputedTorque:
    cfg = system.scenario.controller.ilc
    shape = (system.settings.n_ctrl, system.model.nq)
    initial = initial_table(cfg, shape)
    # the training's linear part reuses the factors the law keeps at each sample
    settings = ILCSettings(ct_settings(system)._replace(keep_factors=bool(cfg.train)), float(system.settings.dt_ctrl),
                           float(cfg.gain), bool(cfg.train), True)
    meta = {"n_ctrl": shape[0], "nq": shape[1], "scenario": system.scenario.name}
    return ILCComputedTorque(settings, initial, meta)
