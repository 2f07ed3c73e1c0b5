"""No actuation: zero joint torques (passive runs, energy checks)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..loop import register_step
from ..scenario.compile import System
from .base import CompiledController


class ZeroSettings(NamedTuple):
    """Attributes: nq: number of joints; force_sensor: False."""

    nq: int
    force_sensor: bool = False


class ZeroState(NamedTuple):
    """Nothing to remember (one unused entry, since a compiled tuple needs a field)."""

    unused: np.ndarray


@inner_kernel
def step(settings, state, k, t, z, zd, lam_sensor, tau):
    for i in range(settings.nq):
        tau[i] = 0.0


register_step(ZeroSettings, step)


class ZeroTorque(CompiledController):
    """No actuation."""

    step_kernel = staticmethod(step)
    name = "zero_torque"

    @classmethod
    def of(cls, nq: int) -> ZeroTorque:
        return cls(ZeroSettings(int(nq)))

    @property
    def nq(self) -> int:
        return self.settings.nq

    def init(self) -> ZeroState:
        return ZeroState(np.zeros(1))


def build(system: System) -> ZeroTorque:
    return ZeroTorque.of(system.model.nq)
