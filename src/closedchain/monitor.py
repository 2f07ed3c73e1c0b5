"""What the loop watches at every plant step: events, running metrics, and the rule that ends a run.

Every path that runs a scenario (a single run, a replay, a learning trial, a batch under ``prange``, the
Python-level loop that drives MuJoCo or a controller written in Python) hands each control interval's rows to
:func:`observe_interval`, and ends with :func:`finish_run`. So there is one definition of each of these:

* **Rows.** Force row j holds what the plant recorded at the start of plant step j (t = j h) under that step's
  torque: state, contact forces, internal forces, N, T, d, conditioning, slip. State rows are 0 ... end; force
  rows 0 ... end - 1, where ``end`` is the number of plant steps the run covered.
* **Events** (``EVENT_KINDS``), each (kind, arm) kept at its first row: ``nan`` (a non-finite state or force),
  ``contact_lost`` (not N > 0), ``friction_cone`` (|T| > mu N), ``off_palm`` (d outside [0, palm length]),
  ``slip`` (|slip velocity| > slip_tol), ``constraint_drift`` (max |g| > residual_tol), ``singular_arm``
  (conditioning < singular_tol). Arms count from 1; 0 is "no arm".
* **The end of a run.** A ``nan`` ends the run: at the row that holds it, or, when the integrator's next state is
  not finite, at the step that produced it (its start state is the last state row). With ``on_event = "stop"``
  the first new event in force row j ends the run after that step: the state row j + 1 is the last one. A run
  is **completed** when it covered its whole duration (end = J) without a ``nan``; an event in the very last
  step still completes it.
* **The grasp is held** when the run is completed and no ``contact_lost``, ``friction_cone`` or ``off_palm``
  event happened (:data:`GRASP_EVENTS`, :func:`grasp_held`).
* **Running metrics** (:class:`Summary`): max |e| and sum e^2 of the task error e = p_d - P z over the state
  rows; over the force rows max |f_int - f_d|, min N, min (mu N - |T|), max |T| / N, contact range of d, slip
  distance (sum of |slip| h), longest run of rows without contact, and for two palms each palm's squeeze error;
  constraint residuals over all state rows. Non-finite values (no MuJoCo contact, welds) are skipped.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import inner_kernel, kernel
from .contact import constraints
from .model import INT_F12, ROLLING, Model
from .trajectory import desired_at

EVENT_KINDS = ("nan", "contact_lost", "friction_cone", "off_palm", "slip", "constraint_drift", "singular_arm")
NAN, CONTACT_LOST, FRICTION_CONE, OFF_PALM, SLIP, CONSTRAINT_DRIFT, SINGULAR_ARM = range(len(EVENT_KINDS))
GRASP_EVENTS = ("contact_lost", "friction_cone", "off_palm")
"""Events that mean the grasp did not hold."""

# Summary.scalars columns
MAX_FORCE_ERROR, MIN_NORMAL, MIN_MARGIN, MAX_RATIO, MAX_RES_POS, MAX_RES_VEL, MAX_SQUEEZE_1, MAX_SQUEEZE_2 = range(8)
N_SCALARS = 8
# Summary.counts columns: state rows sampled, plant steps covered (-1 while running), ended by a nan (0 / 1)
N_STATE_ROWS, END, ENDED_BY_NAN = range(3)

# what observe_row found
_QUIET, _NEW_EVENT, _NAN_ROW = 0, 1, 2
# numba types a constant passed to a kernel as a literal and compiles one specialisation per value; values read
# from these arrays are plain int64 / bool, so each kernel compiles once
_K = np.arange(len(EVENT_KINDS), dtype=np.int64)


class Records(NamedTuple):
    """Per-plant-step records kept by a run (state row j at t = j h; force row j at the start of step j).

    With a recording stride s, row r holds plant step j = r s; stride 1 keeps every step, stride 0 none.

    Attributes:
        z, zd: (rows+1, nz) state [rad, m; rad/s, m/s].
        lam: (rows, nc) contact forces on the object [N, N m].
        res: (rows+1, 2) max |g| [m], max |A zd| [m/s].
        f_int: (rows, n_int) internal forces [N].
        contact: (rows, n_arms, 3) N_i [N], T_i [N], d_i [m] (NaN for welds).
        cond: (rows, n_arms) arm conditioning [-].
        tau: (rows, nq) applied torques [N m].
        slip: (rows, n_arms) tangential velocity of palm against object at each rolling contact [m/s]
            (0 for the rigid plant, whose rolling is ideal; NaN for welds).
    """

    z: np.ndarray
    zd: np.ndarray
    lam: np.ndarray
    res: np.ndarray
    f_int: np.ndarray
    contact: np.ndarray
    cond: np.ndarray
    tau: np.ndarray
    slip: np.ndarray

    @classmethod
    def allocate(cls, model: Model, force_rows: int, state_rows: int | None = None) -> Records:
        """NaN-filled records with ``force_rows`` force rows and ``state_rows`` (default force_rows + 1) state rows."""
        F = force_rows
        S = F + 1 if state_rows is None else state_rows
        return cls(
            z=np.full((S, model.nz), np.nan),
            zd=np.full((S, model.nz), np.nan),
            lam=np.full((F, model.nc), np.nan),
            res=np.full((S, 2), np.nan),
            f_int=np.full((F, model.n_int), np.nan),
            contact=np.full((F, model.n_arms, 3), np.nan),
            cond=np.full((F, model.n_arms), np.nan),
            tau=np.full((F, model.nq), np.nan),
            slip=np.full((F, model.n_arms), np.nan),
        )

    def truncated(self, force_rows: int) -> Records:
        """The first ``force_rows`` force rows and ``force_rows + 1`` state rows."""
        F = force_rows
        return Records(self.z[: F + 1], self.zd[: F + 1], self.lam[:F], self.res[: F + 1], self.f_int[:F],
                       self.contact[:F], self.cond[:F], self.tau[:F], self.slip[:F])


class Summary(NamedTuple):
    """Running metrics and first events of a run (see the module docstring for the definitions).

    Attributes:
        max_e, sq_e: (n_task,) max |e| and sum of e^2 over the state rows [m, rad; m^2, rad^2].
        scalars: (N_SCALARS,) the columns MAX_FORCE_ERROR ... MAX_SQUEEZE_2 [N, m, m/s, -].
        d_min, d_max: (n_arms,) contact range along each rolling palm [m].
        slip_sum: (n_arms,) sum of |slip| over the force rows [m/s] (times h: the slip distance).
        loss_run, loss_best: (n_arms,) current and longest run of rows without contact [steps].
        ev_step: (n_kinds, n_arms + 1) first plant step of each event (-1: none); ev_value: its value.
        counts: (3,) N_STATE_ROWS, END, ENDED_BY_NAN.
    """

    max_e: np.ndarray
    sq_e: np.ndarray
    scalars: np.ndarray
    d_min: np.ndarray
    d_max: np.ndarray
    slip_sum: np.ndarray
    loss_run: np.ndarray
    loss_best: np.ndarray
    ev_step: np.ndarray
    ev_value: np.ndarray
    counts: np.ndarray

    @classmethod
    def allocate(cls, model: Model) -> Summary:
        scalars = np.zeros(N_SCALARS)
        scalars[[MIN_NORMAL, MIN_MARGIN]] = np.inf
        n = model.n_arms
        return cls(
            max_e=np.zeros(model.n_task), sq_e=np.zeros(model.n_task), scalars=scalars,
            d_min=np.full(n, np.inf), d_max=np.full(n, -np.inf), slip_sum=np.zeros(n),
            loss_run=np.zeros(n, dtype=np.int64), loss_best=np.zeros(n, dtype=np.int64),
            ev_step=np.full((len(EVENT_KINDS), n + 1), -1, dtype=np.int64),
            ev_value=np.full((len(EVENT_KINDS), n + 1), np.nan),
            counts=np.array([0, -1, 0], dtype=np.int64),
        )

    @property
    def end(self) -> int:
        """Plant steps covered (-1 while the run goes on)."""
        return int(self.counts[END])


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


def events_of(summary: Summary, h: float) -> list[Event]:
    """The events a summary holds, ordered by (step, kind, arm)."""
    out = []
    for kind, arm in zip(*np.nonzero(summary.ev_step >= 0), strict=True):
        step = int(summary.ev_step[kind, arm])
        out.append(Event(EVENT_KINDS[kind], int(arm), step, step * h, float(summary.ev_value[kind, arm])))
    return sorted(out, key=lambda ev: (ev.step, ev.kind, ev.arm))


def completed(summary: Summary, n_steps: int) -> bool:
    """Whether the run covered all its n_steps plant steps without a nan."""
    return summary.end == n_steps and not summary.counts[ENDED_BY_NAN]


def grasp_held(is_completed: bool, events: list[Event] | list[dict]) -> bool:
    """The grasp held: the run completed, and no contact was lost, left the friction cone or ran off a palm."""
    kinds = {ev["kind"] if isinstance(ev, dict) else ev.kind for ev in events}
    return bool(is_completed and not kinds.intersection(GRASP_EVENTS))


@inner_kernel
def _event(summ, kind, arm, step, value):
    """Keep the first occurrence of (kind, arm); True if this is it."""
    if summ.ev_step[kind, arm] >= 0:
        return False
    summ.ev_step[kind, arm] = step
    summ.ev_value[kind, arm] = value
    return True


@kernel
def squeeze_row(model, z, lam, out):
    """For two palms: F12 = lam_1 . e12 and F21 = -lam_2 . e12 with e12 from contact 1 to contact 2; out (2,) [N].

    F12 is the paper's critical force; F21 is the same squeeze seen at contact 2. They differ by the part of the
    force that accelerates the object along e12.
    """
    nq = model.nq
    cx = np.empty(2)
    cy = np.empty(2)
    for a in range(2):
        phi = model.arm_base_angle[a]
        for j in range(model.arm_nl[a]):
            phi += z[model.arm_q0[a] + j]
        rs = model.obj_radius * model.palm_sigma[a]
        cx[a] = z[nq] + rs * np.sin(phi)
        cy[a] = z[nq + 1] - rs * np.cos(phi)
    ex = cx[1] - cx[0]
    ey = cy[1] - cy[0]
    norm = np.sqrt(ex * ex + ey * ey)
    ex /= norm
    ey /= norm
    r0 = model.grasp_row0[0]
    r1 = model.grasp_row0[1]
    out[0] = lam[r0] * ex + lam[r0 + 1] * ey
    out[1] = -(lam[r1] * ex + lam[r1 + 1] * ey)


@kernel
def squeeze_rows(model, z, lam, out):
    """:func:`squeeze_row` for every row: z (n, nz), lam (n, nc), out (n, 2) [N]."""
    for i in range(lam.shape[0]):
        squeeze_row(model, z[i], lam[i], out[i])


@inner_kernel
def _state_sample(model, traj, summ, t, z, p_d, pd_d, pdd_d):
    """Add one state row (time t) to the task-error metrics."""
    desired_at(traj.offset, traj.sines, traj.minjerk, traj.is_minjerk, t, p_d, pd_d, pdd_d)
    for r in range(model.n_task):
        p = 0.0
        for c in range(model.nz):
            p += model.task_P[r, c] * z[c]
        e = p_d[r] - p
        if abs(e) > summ.max_e[r]:
            summ.max_e[r] = abs(e)
        summ.sq_e[r] += e * e
    summ.counts[N_STATE_ROWS] += 1


@inner_kernel
def _residual_sample(summ, res_pos, res_vel):
    if res_pos > summ.scalars[MAX_RES_POS]:
        summ.scalars[MAX_RES_POS] = res_pos
    if res_vel > summ.scalars[MAX_RES_VEL]:
        summ.scalars[MAX_RES_VEL] = res_vel


@inner_kernel
def _row_is_finite(sc, i):
    for c in range(sc.z.shape[1]):
        if not (np.isfinite(sc.z[i, c]) and np.isfinite(sc.zd[i, c])):
            return False
    for c in range(sc.lam.shape[1]):
        if not np.isfinite(sc.lam[i, c]):
            return False
    return True


@inner_kernel
def observe_row(problem, summ, j, sc, i, p_d, pd_d, pdd_d, squeeze):
    """Events and running metrics of force row j, held in row i of the interval's records ``sc``.

    Returns _NAN_ROW if the row is not finite (the run ends there), _NEW_EVENT if an event appeared first here.
    """
    model = problem.model
    st = problem.settings
    if not _row_is_finite(sc, i):
        _event(summ, _K[NAN], _K[0], j, np.nan)
        return _NAN_ROW
    _state_sample(model, problem.traj, summ, j * st.h, sc.z[i], p_d, pd_d, pdd_d)
    new = False
    res_pos = sc.res[i, 0]
    _residual_sample(summ, res_pos, sc.res[i, 1])
    if res_pos > st.residual_tol:
        new = _event(summ, _K[CONSTRAINT_DRIFT], _K[0], j, res_pos) or new
    f_d = problem.f_d
    for m in range(model.n_int):
        err = abs(sc.f_int[i, m] - f_d[m])
        if err > summ.scalars[MAX_FORCE_ERROR]:
            summ.scalars[MAX_FORCE_ERROR] = err
    if model.int_mode == INT_F12:
        squeeze_row(model, sc.z[i], sc.lam[i], squeeze)
        for c in range(2):
            err = abs(squeeze[c] - f_d[0])
            if err > summ.scalars[MAX_SQUEEZE_1 + c]:
                summ.scalars[MAX_SQUEEZE_1 + c] = err
    for a in range(model.n_arms):
        cond = sc.cond[i, a]
        if cond < st.singular_tol:
            new = _event(summ, _K[SINGULAR_ARM], a + 1, j, cond) or new
        if model.grasp_type[a] != ROLLING:
            continue
        N = sc.contact[i, a, 0]
        T = sc.contact[i, a, 1]
        d = sc.contact[i, a, 2]
        slip = sc.slip[i, a]
        margin = model.mu * N - abs(T)
        if N < summ.scalars[MIN_NORMAL]:
            summ.scalars[MIN_NORMAL] = N
        if margin < summ.scalars[MIN_MARGIN]:
            summ.scalars[MIN_MARGIN] = margin
        ratio = abs(T) / N if N != 0.0 else np.inf
        if ratio > summ.scalars[MAX_RATIO]:
            summ.scalars[MAX_RATIO] = ratio
        if d < summ.d_min[a]:
            summ.d_min[a] = d
        if d > summ.d_max[a]:
            summ.d_max[a] = d
        if np.isfinite(slip):
            summ.slip_sum[a] += abs(slip)
        if N > 0.0:
            summ.loss_run[a] = 0
        else:
            summ.loss_run[a] += 1
            if summ.loss_run[a] > summ.loss_best[a]:
                summ.loss_best[a] = summ.loss_run[a]
            new = _event(summ, _K[CONTACT_LOST], a + 1, j, N) or new
        if abs(T) > model.mu * N:
            new = _event(summ, _K[FRICTION_CONE], a + 1, j, abs(T) - model.mu * N) or new
        palm = model.link_len[model.arm_q0[a] + model.arm_nl[a] - 1]
        if d < 0.0 or d > palm:
            new = _event(summ, _K[OFF_PALM], a + 1, j, d) or new
        if abs(slip) > st.slip_tol:
            new = _event(summ, _K[SLIP], a + 1, j, slip) or new
    return _NEW_EVENT if new else _QUIET


@inner_kernel
def _copy_row(dst, r, src, i):
    """dst[r, :] = src[i, :] for 2-D arrays (explicit: slice assignment costs much more to compile)."""
    for c in range(src.shape[1]):
        dst[r, c] = src[i, c]


@inner_kernel
def _store_force_row(records, stride, j, sc, i, tau):
    """Copy force row i of the interval's records into row j / stride of the run's records (if kept)."""
    if stride <= 0 or j % stride != 0:
        return
    r = j // stride
    _copy_row(records.z, r, sc.z, i)
    _copy_row(records.zd, r, sc.zd, i)
    _copy_row(records.res, r, sc.res, i)
    _copy_row(records.lam, r, sc.lam, i)
    _copy_row(records.f_int, r, sc.f_int, i)
    _copy_row(records.cond, r, sc.cond, i)
    _copy_row(records.slip, r, sc.slip, i)
    for a in range(sc.contact.shape[1]):
        for c in range(3):
            records.contact[r, a, c] = sc.contact[i, a, c]
    for c in range(tau.shape[0]):
        records.tau[r, c] = tau[c]


@kernel
def end_run(problem, summ, records, end, z, zd):
    """End the run after ``end`` plant steps with final state (z, zd): sample it, keep it, and mark the end."""
    model = problem.model
    n = model.n_task
    p_d = np.empty(n)
    _state_sample(model, problem.traj, summ, end * problem.settings.h, z, p_d, np.empty(n), np.empty(n))
    res_pos = np.nan
    res_vel = np.nan
    finite = True
    for c in range(model.nz):
        if not (np.isfinite(z[c]) and np.isfinite(zd[c])):
            finite = False
    if finite:
        nc = model.nc
        g = np.empty(nc)
        A = np.empty((nc, model.nz))
        adzd = np.empty(nc)
        constraints(model, z, zd, g, A, adzd)
        res_pos = 0.0
        res_vel = 0.0
        for r in range(nc):
            vel = 0.0
            for c in range(model.nz):
                vel += A[r, c] * zd[c]
            res_pos = max(res_pos, abs(g[r]))
            res_vel = max(res_vel, abs(vel))
        _residual_sample(summ, res_pos, res_vel)
    stride = problem.stride
    if stride > 0 and end % stride == 0:
        r = end // stride
        for c in range(model.nz):
            records.z[r, c] = z[c]
            records.zd[r, c] = zd[c]
        records.res[r, 0] = res_pos
        records.res[r, 1] = res_vel
    summ.counts[END] = end
    return end


@inner_kernel
def _end_by_nan(problem, summ, records, end, z, zd):
    """:func:`end_run` for a run that a ``nan`` ends."""
    summ.counts[ENDED_BY_NAN] = 1
    return end_run(problem, summ, records, end, z, zd)


@inner_kernel
def _rewind(z, zd, sc, i):
    """Set the run's state (z, zd) back to row i of the interval, where the run ends."""
    for c in range(z.shape[0]):
        z[c] = sc.z[i, c]
        zd[c] = sc.zd[i, c]


@kernel
def observe_interval(problem, summ, records, k, done, tau, sc, z_after, zd_after):
    """Watch control interval k: its ``done`` completed plant steps are rows 0 ... done-1 of ``sc``.

    ``done`` < steps_per_ctrl means the next state after row ``done`` was not finite (row ``done`` holds the
    start of that step). (z_after, zd_after) is the state after the interval. Keeps the rows the recording
    stride asks for, updates the summary, and applies the stop rule of the module docstring.

    Returns:
        the number of plant steps the run covered if it ends in this interval, else -1.
    """
    n_sub = problem.settings.steps_per_ctrl
    n = problem.model.n_task
    p_d = np.empty(n)
    pd_d = np.empty(n)
    pdd_d = np.empty(n)
    squeeze = np.empty(2)
    j0 = k * n_sub
    for i in range(done):
        j = j0 + i
        _store_force_row(records, problem.stride, j, sc, i, tau)
        found = observe_row(problem, summ, j, sc, i, p_d, pd_d, pdd_d, squeeze)
        if found == _NAN_ROW:
            _rewind(z_after, zd_after, sc, i)
            return _end_by_nan(problem, summ, records, j, z_after, zd_after)
        if found == _NEW_EVENT and problem.settings.stop_on_event:
            if i + 1 < n_sub:
                _rewind(z_after, zd_after, sc, i + 1)
            return end_run(problem, summ, records, j + 1, z_after, zd_after)
    if done < n_sub:
        j_bad = j0 + done
        _event(summ, _K[NAN], _K[0], j_bad, np.nan)
        _rewind(z_after, zd_after, sc, done)
        return _end_by_nan(problem, summ, records, j_bad, z_after, zd_after)
    return -1
