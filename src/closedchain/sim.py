"""The simulation loop: one loop for the CLI, the tests, the benchmarks and the reports.

The controller runs at every sample t_k = k dt_ctrl; its torque is held (zero-order hold) over the next
dt_ctrl / h RK4 plant steps. Time is always step_index * h. Every plant step is recorded. Trouble is
detected on the host after each interval and reported as events with the time it first happened.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .contact import constraints
from .control.base import Controller, Measurement
from .control.factory import build_controller
from .model import ROLLING, Model, task_names
from .plant import Plant, Records, RigidPlant, make_plant
from .scenario.compile import SimSettings, System
from .trajectory import TaskTrajectory

EVENT_KINDS = ("nan", "contact_lost", "friction_cone", "off_palm", "slip", "constraint_drift", "singular_arm")


@dataclass(frozen=True)
class Event:
    """Something that went wrong, first seen at plant step ``step`` (t = step h). ``arm`` counts from 1 (0: none)."""

    kind: str
    arm: int
    step: int
    t: float
    value: float

    def as_dict(self) -> dict:
        return {"kind": self.kind, "arm": self.arm, "t": self.t, "step": self.step, "value": self.value}


@dataclass
class SimResult:
    """A finished run: records at every plant step plus what the loop saw.

    Attributes:
        model: the plant model; settings: run settings; f_d: (n_int,) desired internal forces [N].
        t: (J+1,) time [s]; rec: per-step records (see :class:`closedchain.plant.Records`).
        p, p_d, e: (J+1, n_task) task coordinates, desired, and error p_d - p [m, rad].
        events: first occurrence of each (kind, arm); completed: False if the run stopped early.
        wall_time_s: wall-clock time of the loop [s].
        ctrl_state: the controller's state at the end (e.g. the trained weights of a neural compensator).
    """

    model: Model
    settings: SimSettings
    f_d: np.ndarray
    t: np.ndarray
    rec: Records
    p: np.ndarray
    p_d: np.ndarray
    e: np.ndarray
    events: list[Event] = field(default_factory=list)
    completed: bool = True
    wall_time_s: float = 0.0
    ctrl_state: Any = None

    @property
    def task_names(self) -> list[str]:
        return task_names(self.model)

    @property
    def tau_history(self) -> np.ndarray:
        """(K, nq) torque of each control interval [N m]."""
        return self.rec.tau[:: self.settings.steps_per_ctrl]


def detect_events(model: Model, settings: SimSettings, rec: Records, j0: int, j1: int) -> list[Event]:
    """Events in force rows j0 ... j1-1 (each kind and arm at its first row there)."""
    out: list[Event] = []
    h = settings.h

    def first(kind: str, arm: int, mask: np.ndarray, values: np.ndarray) -> None:
        idx = np.flatnonzero(mask)
        if idx.size:
            j = j0 + int(idx[0])
            out.append(Event(kind, arm, j, j * h, float(values[idx[0]])))

    z = rec.z[j0:j1]
    zd = rec.zd[j0:j1]
    lam = rec.lam[j0:j1]
    bad = ~(np.all(np.isfinite(z), axis=1) & np.all(np.isfinite(zd), axis=1) & np.all(np.isfinite(lam), axis=1))
    first("nan", 0, bad, np.zeros(len(bad)))
    res = rec.res[j0:j1, 0]
    first("constraint_drift", 0, res > settings.residual_tol, res)
    for a in range(model.n_arms):
        cond = rec.cond[j0:j1, a]
        first("singular_arm", a + 1, cond < settings.singular_tol, cond)
        if model.grasp_type[a] != ROLLING:
            continue
        N, T, d = (rec.contact[j0:j1, a, c] for c in range(3))
        first("contact_lost", a + 1, N <= 0.0, N)
        first("friction_cone", a + 1, np.abs(T) > model.mu * N, np.abs(T) - model.mu * N)
        palm = model.link_len[model.arm_q0[a] + model.arm_nl[a] - 1]
        first("off_palm", a + 1, (d < 0.0) | (d > palm), d)
        slip = rec.slip[j0:j1, a]
        first("slip", a + 1, np.abs(slip) > settings.slip_tol, slip)
    return sorted(out, key=lambda ev: (ev.step, ev.kind, ev.arm))


def _final_residual(model: Model, z: np.ndarray, zd: np.ndarray) -> tuple[float, float]:
    g = np.empty(model.nc)
    A = np.empty((model.nc, model.nz))
    ad = np.empty(model.nc)
    constraints(model, z, zd, g, A, ad)
    return float(np.max(np.abs(g))), float(np.max(np.abs(A @ zd)))


def simulate(
    model: Model,
    controller: Controller,
    z0: np.ndarray,
    zd0: np.ndarray,
    settings: SimSettings,
    trajectory: TaskTrajectory,
    *,
    f_d: np.ndarray | None = None,
    plant: Plant | None = None,
    progress: Callable[[float], None] | None = None,
) -> SimResult:
    """Run the closed loop from (z0, zd0) for settings.duration.

    Args:
        model: the plant model (the controller carries its own).
        controller: any object with ``init`` and ``step`` (see :mod:`closedchain.control.base`).
        z0, zd0: (nz,) initial state.
        settings: steps, tolerances and what an event does.
        trajectory: desired task motion, recorded beside the run.
        f_d: (n_int,) desired internal forces, recorded for the metrics [N].
        plant: the plant to drive; default the rigid KKT plant of ``model``.
        progress: called with the fraction done after every control interval.
    """
    if plant is None:
        plant = RigidPlant(model)
    n_sub = settings.steps_per_ctrl
    K = settings.n_ctrl
    J = K * n_sub
    h = settings.h
    rec = Records.allocate(model, J)
    z = np.array(z0, dtype=float)
    zd = np.array(zd0, dtype=float)
    state = controller.init()
    tau_prev = np.zeros(model.nq)
    events: list[Event] = []
    seen: set[tuple[str, int]] = set()
    stop_at: int | None = None
    start = time.perf_counter()
    for k in range(K):
        j0 = k * n_sub
        lam_prev = plant.contact_forces(z, zd, tau_prev) if controller.uses_force_sensor and k > 0 else np.zeros(model.nc)
        meas = Measurement(k, j0 * h, z.copy(), zd.copy(), lam_prev)
        tau, state, _info = controller.step(state, meas)
        tau = np.ascontiguousarray(tau, dtype=float)
        done = plant.advance(z, zd, tau, h, n_sub, rec, j0)
        if done < n_sub:
            # the step starting at row j0 + done produced a non-finite state: keep the rows before it
            events.extend(ev for ev in detect_events(model, settings, rec, j0, j0 + done) if (ev.kind, ev.arm) not in seen)
            j_bad = j0 + done
            events.append(Event("nan", 0, j_bad, j_bad * h, float("nan")))
            stop_at = j_bad
            break
        if settings.project:
            plant.project(z, zd)
        rec.z[j0 + n_sub] = z
        rec.zd[j0 + n_sub] = zd
        new = [ev for ev in detect_events(model, settings, rec, j0, j0 + n_sub) if (ev.kind, ev.arm) not in seen]
        for ev in new:
            seen.add((ev.kind, ev.arm))
            events.append(ev)
        if new and settings.on_event == "stop":
            stop_at = min(ev.step for ev in new) + 1
            break
        tau_prev = tau
        if progress is not None:
            progress((k + 1) / K)
    wall = time.perf_counter() - start
    completed = stop_at is None
    if not completed:
        rec = rec.truncated(stop_at)
    zf, zdf = rec.z[-1], rec.zd[-1]
    if np.all(np.isfinite(zf)) and np.all(np.isfinite(zdf)):
        rec.res[-1, :2] = _final_residual(model, zf, zdf)
        rec.res[-1, 2] = np.nan
    n_rows = rec.z.shape[0]
    t = np.arange(n_rows) * h
    p = rec.z @ model.task_P.T
    p_d = trajectory.evaluate(t)[0]
    return SimResult(
        model=model,
        settings=settings,
        f_d=np.zeros(model.n_int) if f_d is None else np.asarray(f_d, float),
        t=t,
        rec=rec,
        p=p,
        p_d=p_d,
        e=p_d - p,
        events=sorted(events, key=lambda ev: (ev.step, ev.kind, ev.arm)),
        completed=completed,
        wall_time_s=wall,
        ctrl_state=state,
    )


def run_system(system: System, *, controller: Controller | None = None, plant: Plant | None = None,
               progress: Callable[[float], None] | None = None) -> SimResult:
    """Run a compiled scenario with its own controller and plant (or the ones given)."""
    return simulate(
        system.model,
        controller or build_controller(system),
        system.z0,
        system.zd0,
        system.settings,
        system.trajectory,
        f_d=system.f_d,
        plant=plant if plant is not None else make_plant(system),
        progress=progress,
    )


def replay(system: System, tau_history: np.ndarray, **kwargs) -> SimResult:
    """Open-loop run of the scenario's plant from its initial state under a torque history (K, nq) [N m]."""
    from .control import TorqueReplay

    tau_history = np.asarray(tau_history, dtype=float)
    expected = (system.settings.n_ctrl, system.model.nq)
    if tau_history.shape != expected:
        raise ValueError(f"torque history has shape {tau_history.shape}, the scenario needs {expected} (K, nq)")
    return run_system(system, controller=TorqueReplay(tau_history), **kwargs)
