"""Desired task trajectories (MODEL.md section 6 and a general form).

Each task coordinate follows either ``offset + sum_k a_k sin(w_k t + phase_k)`` or a minimum-jerk move
``start + (goal - start) s(tau)``, s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5, tau = clip((t - t0)/T, 0, 1).
The paper's straight-line simple harmonic motion x_d = x0 + sign A sin(w t) (and the same in y) is the
first form with one sine term in x and y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TaskTrajectory:
    """Desired motion of every task coordinate.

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
        tt = np.atleast_1d(np.asarray(t, dtype=float))[:, None, None]
        amp, omega, phase = self.sines[None, :, :, 0], self.sines[None, :, :, 1], self.sines[None, :, :, 2]
        arg = omega * tt + phase
        p = self.offset[None, :] + np.sum(amp * np.sin(arg), axis=2)
        pd = np.sum(amp * omega * np.cos(arg), axis=2)
        pdd = -np.sum(amp * omega**2 * np.sin(arg), axis=2)
        if np.any(self.is_minjerk):
            goal, t0, dur = self.minjerk[:, 0], self.minjerk[:, 1], self.minjerk[:, 2]
            safe = np.where(dur > 0, dur, 1.0)
            tau = np.clip((tt[:, :, 0] - t0) / safe, 0.0, 1.0)
            inside = (tau > 0.0) & (tau < 1.0)
            delta = goal - self.offset
            s = tau**3 * (10 - 15 * tau + 6 * tau**2)
            ds = np.where(inside, 30 * tau**2 * (1 - tau) ** 2, 0.0) / safe
            dds = np.where(inside, 60 * tau * (1 - tau) * (1 - 2 * tau), 0.0) / safe**2
            m = self.is_minjerk[None, :]
            p = np.where(m, self.offset + delta * s, p)
            pd = np.where(m, delta * ds, pd)
            pdd = np.where(m, delta * dds, pdd)
        if np.ndim(t) == 0:
            return p[0], pd[0], pdd[0]
        return p, pd, pdd


def hold(p0: np.ndarray) -> TaskTrajectory:
    """Every coordinate constant at p0."""
    n = len(p0)
    return TaskTrajectory(np.array(p0, float), np.zeros((n, 1, 3)), np.zeros((n, 3)), np.zeros(n, bool))
