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
  over each control interval that ran to its end, max |mean of f_int over the interval's rows - f_d| (what a
  force sensor averaging over the 10 ms hold would see); constraint residuals over all state rows. Non-finite
  values (no MuJoCo contact, welds) are skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._jit import inner_kernel, kernel, specialise
from .contact import constraints
from .model import INT_F12, ROLLING, Model
from .trajectory import desired_at

EVENT_KINDS = ("nan", "contact_lost", "friction_cone", "off_palm", "slip", "constraint_drift", "singular_arm")
NAN, CONTACT_LOST, FRICTION_CONE, OFF_PALM, SLIP, CONSTRAINT_DRIFT, SINGULAR_ARM = range(len(EVENT_KINDS))
GRASP_EVENTS = ("contact_lost", "friction_cone", "off_palm")
"""Events that mean the grasp did not hold."""

# Summary.scalars columns
(MAX_FORCE_ERROR, MIN_NORMAL, MIN_MARGIN, MAX_RATIO, MAX_RES_POS, MAX_RES_VEL, MAX_SQUEEZE_1, MAX_SQUEEZE_2,
 MAX_FORCE_ERROR_INTERVAL) = range(9)
N_SCALARS = 9
# Summary.counts columns: state rows sampled, plant steps covered (-1 while running), ended by a nan (0 / 1)
N_STATE_ROWS, END, ENDED_BY_NAN = range(3)

# numba types a constant passed to a kernel as a literal and compiles one specialisation per value; values read
# from these arrays are plain int64 / bool, so each kernel compiles once
EVENT_CODE = np.arange(len(EVENT_KINDS), dtype=np.int64)


_STATE_FIELDS = ("z", "zd", "res")
"""The Records fields with one row per state (J + 1 rows); the others have one per applied torque (J)."""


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
            zd=np.full((S, model.nv), np.nan),
            lam=np.full((F, model.nc), np.nan),
            res=np.full((S, 2), np.nan),
            f_int=np.full((F, model.n_int), np.nan),
            contact=np.full((F, model.n_arms, 3), np.nan),
            cond=np.full((F, model.n_arms), np.nan),
            tau=np.full((F, model.nq), np.nan),
            slip=np.full((F, model.n_arms), np.nan),
        )

    @classmethod
    def nbytes_of(cls, model: Model, force_rows: int, state_rows: int) -> int:
        """Bytes that :meth:`allocate` would take for these rows (computed without allocating them)."""
        one = cls.allocate(model, 1, 1)
        return sum(arr.nbytes * (state_rows if name in _STATE_FIELDS else force_rows)
                   for name, arr in zip(cls._fields, one))

    def truncated(self, force_rows: int, state_rows: int) -> Records:
        """The first ``force_rows`` force rows and ``state_rows`` state rows."""
        F, S = force_rows, state_rows
        return Records(self.z[:S], self.zd[:S], self.lam[:F], self.res[:S], self.f_int[:F], self.contact[:F],
                       self.cond[:F], self.tau[:F], self.slip[:F])


class Summary(NamedTuple):
    """Running metrics and first events of a run (see the module docstring for the definitions).

    Attributes:
        max_e, sq_e: (n_task,) max |e| and sum of e^2 over the state rows [m, rad; m^2, rad^2].
        scalars: (N_SCALARS,) the columns MAX_FORCE_ERROR ... MAX_FORCE_ERROR_INTERVAL [N, m, m/s, -].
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
def note_event(ev_step, ev_value, kind, arm, step, value):
    """Keep the first occurrence of (kind, arm); True if this is it."""
    if ev_step[kind, arm] >= 0:
        return False
    ev_step[kind, arm] = step
    ev_value[kind, arm] = value
    return True


@inner_kernel
def _squeeze(arm_base_angle, arm_q0, arm_nl, palm_sigma, radius, grasp_row0, nq, z, lam):
    """For two palms: F12 = lam_1 . e12 and F21 = -lam_2 . e12 at state z and forces lam, e12 from contact 1 to
    contact 2 [N].

    F12 is the paper's critical force; F21 is the same squeeze seen at contact 2. They differ by the part of the
    force that accelerates the object along e12.
    """
    ex = 0.0
    ey = 0.0
    for a in range(2):
        phi = arm_base_angle[a]
        for j in range(arm_nl[a]):
            phi += z[arm_q0[a] + j]
        rs = radius * palm_sigma[a]
        sign = 1.0 if a == 1 else -1.0  # e12 points from contact 1 to contact 2
        ex += sign * (z[nq] + rs * math.sin(phi))
        ey += sign * (z[nq + 1] - rs * math.cos(phi))
    norm = np.sqrt(ex * ex + ey * ey)
    ex /= norm
    ey /= norm
    r0 = grasp_row0[0]
    r1 = grasp_row0[1]
    return lam[r0] * ex + lam[r0 + 1] * ey, -(lam[r1] * ex + lam[r1 + 1] * ey)


@kernel
def squeeze_rows(model, z, lam, out):
    """(F12, F21) of every row (see :func:`_squeeze`): z (n, nz), lam (n, nc), out (n, 2) [N]."""
    for i in range(lam.shape[0]):
        out[i, 0], out[i, 1] = _squeeze(model.arm_base_angle, model.arm_q0, model.arm_nl, model.palm_sigma,
                                        model.obj_radius, model.grasp_row0, model.nq, z[i], lam[i])


@inner_kernel
def _state_sample(task_P, offset, sines, minjerk, is_minjerk, max_e, sq_e, counts, t, z, p_d, pd_d, pdd_d):
    """Add one state row (time t) to the task-error metrics."""
    desired_at(offset, sines, minjerk, is_minjerk, t, p_d, pd_d, pdd_d)
    for r in range(task_P.shape[0]):
        p = 0.0
        for c in range(task_P.shape[1]):
            p += task_P[r, c] * z[c]
        e = p_d[r] - p
        if abs(e) > max_e[r]:
            max_e[r] = abs(e)
        sq_e[r] += e * e
    counts[N_STATE_ROWS] += 1


@inner_kernel
def _residual_sample(scalars, res_pos, res_vel):
    if res_pos > scalars[MAX_RES_POS]:
        scalars[MAX_RES_POS] = res_pos
    if res_vel > scalars[MAX_RES_VEL]:
        scalars[MAX_RES_VEL] = res_vel


@inner_kernel
def sample_state(problem, summ, t, z, desired):
    """Add the state row z at time t to the task-error metrics (``desired``: (3, n_task) work space)."""
    model = problem.model
    tr = problem.traj
    _state_sample(model.task_P, tr.offset, tr.sines, tr.minjerk, tr.is_minjerk, summ.max_e, summ.sq_e, summ.counts,
                  t, z, desired[0], desired[1], desired[2])


@kernel(allocates=True)
def final_residual(problem, z, zd):
    """(max |g|, max |A zd|) at the finite state (z, zd) [m, m/s]."""
    model = problem.model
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
    return res_pos, res_vel


@kernel(allocates=True)
def end_run(problem, summ, records, end, z, zd):
    """End the run after ``end`` plant steps with final state (z, zd): sample it, keep it, and mark the end."""
    sample_state(problem, summ, end * problem.settings.h, z, np.empty((3, summ.max_e.shape[0])))
    res_pos = np.nan
    res_vel = np.nan
    finite = True
    for c in range(z.shape[0]):
        if not np.isfinite(z[c]):
            finite = False
    for c in range(zd.shape[0]):
        if not np.isfinite(zd[c]):
            finite = False
    if finite:
        res_pos, res_vel = final_residual(problem, z, zd)
        _residual_sample(summ.scalars, res_pos, res_vel)
    stride = problem.stride
    if stride > 0 and end % stride == 0:
        r = end // stride
        for c in range(z.shape[0]):
            records.z[r, c] = z[c]
        for c in range(zd.shape[0]):
            records.zd[r, c] = zd[c]
        records.res[r, 0] = res_pos
        records.res[r, 1] = res_vel
    summ.counts[END] = end
    return end


@inner_kernel
def _copy_row(dst, r, src, i):
    """dst[r, :] = src[i, :] for 2-D arrays (explicit: slice assignment costs much more to compile)."""
    for c in range(src.shape[1]):
        dst[r, c] = src[i, c]


@inner_kernel
def _store_force_row(records, r, sc, i, tau):
    """Copy force row i of the interval's records into row r of the run's records."""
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
    for c in range(zd.shape[0]):
        zd[c] = sc.zd[i, c]


@inner_kernel
def watch_row(problem, summ, sc, i, j):
    """The plant's own metrics and events of force row i (plant step j) of an interval: for two palms each
    palm's squeeze error; each arm's conditioning; each rolling palm's N, T, d and slip. True if an event is new."""
    model = problem.model
    st = problem.settings
    f_d = problem.f_d
    nq = model.nq
    mu = model.mu
    grasp_type, link_len, arm_q0, arm_nl = model.grasp_type, model.link_len, model.arm_q0, model.arm_nl
    base_angle, palm_sigma, radius, grasp_row0 = model.arm_base_angle, model.palm_sigma, model.obj_radius, model.grasp_row0
    scalars, ev_step, ev_value = summ.scalars, summ.ev_step, summ.ev_value
    d_min, d_max, slip_sum, loss_run, loss_best = summ.d_min, summ.d_max, summ.slip_sum, summ.loss_run, summ.loss_best
    rz, rlam, rcon, rcond, rslip = sc.z, sc.lam, sc.contact, sc.cond, sc.slip
    new = False
    if model.int_mode == INT_F12:
        f12, f21 = _squeeze(base_angle, arm_q0, arm_nl, palm_sigma, radius, grasp_row0, nq, rz[i], rlam[i])
        err1 = abs(f12 - f_d[0])
        err2 = abs(f21 - f_d[0])
        if err1 > scalars[MAX_SQUEEZE_1]:
            scalars[MAX_SQUEEZE_1] = err1
        if err2 > scalars[MAX_SQUEEZE_2]:
            scalars[MAX_SQUEEZE_2] = err2
    for a in range(model.n_arms):
        cond = rcond[i, a]
        if cond < st.singular_tol:
            new = note_event(ev_step, ev_value, EVENT_CODE[SINGULAR_ARM], a + 1, j, cond) or new
        if grasp_type[a] != ROLLING:
            continue
        N = rcon[i, a, 0]
        T = rcon[i, a, 1]
        d = rcon[i, a, 2]
        slip = rslip[i, a]
        margin = mu * N - abs(T)
        if N < scalars[MIN_NORMAL]:
            scalars[MIN_NORMAL] = N
        if margin < scalars[MIN_MARGIN]:
            scalars[MIN_MARGIN] = margin
        ratio = abs(T) / N if N != 0.0 else np.inf
        if ratio > scalars[MAX_RATIO]:
            scalars[MAX_RATIO] = ratio
        if d < d_min[a]:
            d_min[a] = d
        if d > d_max[a]:
            d_max[a] = d
        if np.isfinite(slip):
            slip_sum[a] += abs(slip)
        if N > 0.0:
            loss_run[a] = 0
        else:
            loss_run[a] += 1
            if loss_run[a] > loss_best[a]:
                loss_best[a] = loss_run[a]
            new = note_event(ev_step, ev_value, EVENT_CODE[CONTACT_LOST], a + 1, j, N) or new
        if abs(T) > mu * N:
            new = note_event(ev_step, ev_value, EVENT_CODE[FRICTION_CONE], a + 1, j, abs(T) - mu * N) or new
        palm = link_len[arm_q0[a] + arm_nl[a] - 1]
        if d < 0.0 or d > palm:
            new = note_event(ev_step, ev_value, EVENT_CODE[OFF_PALM], a + 1, j, d) or new
        if abs(slip) > st.slip_tol:
            new = note_event(ev_step, ev_value, EVENT_CODE[SLIP], a + 1, j, slip) or new
    return new


@inner_kernel
def observe_interval(problem, summ, records, k, done, tau, sc, z_after, zd_after, desired):
    """Watch control interval k: its ``done`` completed plant steps are rows 0 ... done-1 of ``sc``.

    ``done`` < steps_per_ctrl means the next state after row ``done`` was not finite (row ``done`` holds the
    start of that step). (z_after, zd_after) is the state after the interval. Keeps the rows the recording
    stride asks for, updates the summary (the definitions of the module docstring), and applies the stop rule;
    a run that ends inside the interval leaves (z_after, zd_after) at its final state. ``desired`` (3, n_task)
    is work space for the desired motion of each sample.

    What depends on the plant is three stages, looked up as globals: :func:`sample_state` (the task error of a
    state row), :func:`watch_row` (the plant's own metrics and events of a force row) and :func:`final_residual`
    (the constraint residual of the final state). Another plant family (spatial chains) gets its own copy of this
    function, :func:`end_run` and :func:`_end_by_nan` with its own stages (:func:`monitor_for`); the rows kept,
    the ``nan`` and drift events, the force errors and the stop rule are this code for every plant.

    Returns:
        the number of plant steps the run covered if it ends in this interval, else -1.
    """
    st = problem.settings
    f_d = problem.f_d
    stride = problem.stride
    n_sub = st.steps_per_ctrl
    h = st.h
    n_int = f_d.shape[0]
    scalars, ev_step, ev_value = summ.scalars, summ.ev_step, summ.ev_value
    rz, rzd, rlam, rres, rfint = sc.z, sc.zd, sc.lam, sc.res, sc.f_int
    j0 = k * n_sub
    for i in range(done):
        j = j0 + i
        if stride > 0 and j % stride == 0:
            _store_force_row(records, j // stride, sc, i, tau)
        # a non-finite row ends the run there
        finite = True
        for c in range(rz.shape[1]):
            if not np.isfinite(rz[i, c]):
                finite = False
        for c in range(rzd.shape[1]):
            if not np.isfinite(rzd[i, c]):
                finite = False
        for c in range(rlam.shape[1]):
            if not np.isfinite(rlam[i, c]):
                finite = False
        if not finite:
            note_event(ev_step, ev_value, EVENT_CODE[NAN], EVENT_CODE[0], j, np.nan)
            _rewind(z_after, zd_after, sc, i)
            return _end_by_nan(problem, summ, records, j, z_after, zd_after)
        sample_state(problem, summ, j * h, rz[i], desired)
        new = False
        res_pos = rres[i, 0]
        _residual_sample(scalars, res_pos, rres[i, 1])
        if res_pos > st.residual_tol:
            new = note_event(ev_step, ev_value, EVENT_CODE[CONSTRAINT_DRIFT], EVENT_CODE[0], j, res_pos) or new
        for m in range(n_int):
            err = abs(rfint[i, m] - f_d[m])
            if err > scalars[MAX_FORCE_ERROR]:
                scalars[MAX_FORCE_ERROR] = err
        new = watch_row(problem, summ, sc, i, j) or new
        if new and st.stop_on_event:
            if i + 1 < n_sub:
                _rewind(z_after, zd_after, sc, i + 1)
            return end_run(problem, summ, records, j + 1, z_after, zd_after)
    if done < n_sub:
        j_bad = j0 + done
        note_event(ev_step, ev_value, EVENT_CODE[NAN], EVENT_CODE[0], j_bad, np.nan)
        _rewind(z_after, zd_after, sc, done)
        return _end_by_nan(problem, summ, records, j_bad, z_after, zd_after)
    for m in range(n_int):  # the interval ran to its end: its mean internal force
        total = 0.0
        count = 0
        for i in range(n_sub):
            if np.isfinite(rfint[i, m]):
                total += rfint[i, m]
                count += 1
        if count > 0:
            err = abs(total / count - f_d[m])
            if err > scalars[MAX_FORCE_ERROR_INTERVAL]:
                scalars[MAX_FORCE_ERROR_INTERVAL] = err
    return -1


MONITOR_STAGES = ("sample_state", "watch_row", "final_residual")
"""The plant-dependent stages of :func:`observe_interval` and :func:`end_run`."""


def monitor_for(family: str, **stages) -> dict:
    """Copies of :func:`observe_interval`, :func:`end_run` and :func:`_end_by_nan` that call ``stages`` (kernels
    named as in :data:`MONITOR_STAGES`) instead of the planar ones, keyed by name (for a loop's stages)."""
    unknown = set(stages) - set(MONITOR_STAGES)
    if unknown:
        raise TypeError(f"monitor_for: unknown stages {sorted(unknown)}; allowed are {', '.join(MONITOR_STAGES)}")
    return specialise({"observe_interval": observe_interval, "end_run": end_run, "_end_by_nan": _end_by_nan},
                      stages, family)
