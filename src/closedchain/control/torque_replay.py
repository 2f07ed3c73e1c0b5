"""Open-loop replay of a torque history: tau[k] held on [k dt_ctrl, (k+1) dt_ctrl)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..loop import register_step
from .base import CompiledController


class ReplaySettings(NamedTuple):
    """Attributes: tau: (K, nq) torque of each control interval [N m]; force_sensor: False."""

    tau: np.ndarray
    force_sensor: bool = False


class ReplayState(NamedTuple):
    """Nothing to remember (one unused entry, since a compiled tuple needs a field)."""

    unused: np.ndarray


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    for i in range(settings.tau.shape[1]):
        tau[i] = settings.tau[k, i]


register_step(ReplaySettings, step)


class TorqueReplay(CompiledController):
    """Open-loop replay of a torque history (K, nq) [N m]."""

    step_kernel = staticmethod(step)
    name = "torque_replay"

    @classmethod
    def of(cls, tau: np.ndarray) -> TorqueReplay:
        return cls(ReplaySettings(np.ascontiguousarray(tau, dtype=float)))

    @property
    def nq(self) -> int:
        return self.settings.tau.shape[1]

    def init(self) -> ReplayState:
        return ReplayState(np.zeros(1))
