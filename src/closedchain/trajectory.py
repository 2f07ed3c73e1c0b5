"""Desired task trajectories (docs/model.md §6 and a general form).

Each task coordinate follows either ``offset + sum_k a_k sin(w_k t + phase_k)`` or a minimum-jerk move
``start + (goal - start) s(tau)``, s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = clip((t - t0)/T, 0, 1).
The paper's straight-line simple harmonic motion x_d = x0 + sign A sin(w t) (and the same in y) is the
first form with one sine term in x and y.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ._jit import kernel


class TaskTrajectory(NamedTuple):
    """Desired motion of every task coordinate (a NamedTuple, so compiled kernels take it as it is).

    Attributes:
        offset: (n_task,) constant part, and the start value of minimum-jerk moves [m, rad].
        sines: (n_task, n_terms, 3) sine terms (amplitude [m, rad], omega [rad/s], phase [rad]).
        minjerk: (n_task, 3) minimum-jerk (goal [m, rad], t0 [s], duration [s]); used where ``is_minjerk``.
        is_minjerk: (n_task,) which coordinates move by minimum jerk.
    """

    offset: np.ndarray
    sines: np.ndarray
    minjerk: np.ndarray
    is_minjerk: np.ndarray

    @property
    def n_task(self) -> int:
        return self.offset.shape[0]

    def evaluate(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position, velocity and acceleration at time(s) t [s].

        Returns:
            (p_d, pd_d, pdd_d), each (n_task,) for a scalar t or (len(t), n_task) for an array.
        """
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        n = self.n_task
        p = np.empty((len(tt), n))
        pd = np.empty((len(tt), n))
        pdd = np.empty((len(tt), n))
        for i in range(len(tt)):
            desired_at(self.offset, self.sines, self.minjerk, self.is_minjerk, tt[i], p[i], pd[i], pdd[i])
        if np.ndim(t) == 0:
            return p[0], pd[0], pdd[0]
        return p, pd, pdd


@kernel
def desired_at(offset, sines, minjerk, is_minjerk, t, p, pd, pdd):
    """Desired task position, velocity and acceleration at time t [s] (see :class:`TaskTrajectory`)."""
    for k in range(offset.shape[0]):
        if is_minjerk[k]:
            goal = minjerk[k, 0]
            t0 = minjerk[k, 1]
            dur = minjerk[k, 2]
            tau = min(max((t - t0) / dur, 0.0), 1.0)
            delta = goal - offset[k]
            p[k] = offset[k] + delta * tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
            if 0.0 < tau < 1.0:
                pd[k] = delta * 30.0 * tau * tau * (1.0 - tau) ** 2 / dur
                pdd[k] = delta * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (dur * dur)
            else:
                pd[k] = 0.0
                pdd[k] = 0.0
            continue
        acc_p = offset[k]
        acc_v = 0.0
        acc_a = 0.0
        for j in range(sines.shape[1]):
            amp = sines[k, j, 0]
            w = sines[k, j, 1]
            arg = w * t + sines[k, j, 2]
            acc_p += amp * math.sin(arg)
            acc_v += amp * w * math.cos(arg)
            acc_a -= amp * w * w * math.sin(arg)
        p[k] = acc_p
        pd[k] = acc_v
        pdd[k] = acc_a
