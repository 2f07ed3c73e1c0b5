"""The closed loop, compiled: written once, used by single runs, replays, learning trials and batches.

    for k in 0 ... K-1:                        t_k = k dt_ctrl = (k n_sub) h
        lam_s = force sensor (plant forces at t_k with the previous torque, or their mean over the interval
                that just ended), if the controller reads it
        tau   = controller step(k, t_k, z, zd, lam_s)
        (z, zd) = n_sub RK4 plant steps under the held tau, each recorded   (zero-order hold)
        project onto the constraint manifold, if asked
        watch the interval: events, running metrics, rows to keep, stop rule (closedchain.monitor)
    (a controller registered with ``learns_last_interval`` is called once more at k = K, its torque unused,
    so that it learns from the last interval too)

A controller plugs in as its compiled ``step`` kernel, registered for the class of its settings
(:func:`register_step`). The loop is written once (:func:`_closed_loop`); each controller gets a compiled copy
with its step (:data:`LOOPS`), entered through :func:`run_intervals`. A batch (:mod:`closedchain.batch`) calls
the same compiled loop for many runs on all cores: it releases the GIL, so threads run it in parallel. What a
run keeps is its recording stride (``Problem.stride``): 1 every plant step (run folders), n every n-th,
0 running metrics only (batches and sweeps). The Python-level loop of :mod:`closedchain.sim` (MuJoCo, Python
controllers) calls the same :func:`closedchain.monitor.observe_interval` and :func:`closedchain.monitor.end_run`.
"""

from __future__ import annotations

import types
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from ._jit import call_loop, inner_kernel, loop_kernel
from .dynamics import contact_forces
from .integrator import RK4Workspace, project_state, rk4_hold, rk4_workspace
from .model import ROLLING, Model
from .monitor import END, Records, Summary, end_run, observe_interval
from .trajectory import TaskTrajectory

PROJECTION_ITERATIONS = 10
"""Gauss-Newton iterations of the projection after each control interval [-]."""
PROJECTION_TOL = 1e-14
"""Constraint residual at which the projection stops [m]."""
PROJECTION_RUNTIME = np.array([PROJECTION_ITERATIONS])
LEARNS_LAST_INTERVAL = False
"""In each controller's copy of the loop: whether its step gets the sample after the last interval
(:func:`register_step`)."""
"""PROJECTION_ITERATIONS as kernels read it: a plain int64 (a literal constant would compile apart per value)."""


class RunSettings(NamedTuple):
    """Run settings of the loop (from the scenario's ``[simulation]``).

    Attributes:
        duration: simulated time [s]; h: plant step [s]; dt_ctrl: control interval [s].
        steps_per_ctrl: plant steps per control interval; n_ctrl: control intervals.
        project: project onto the constraint manifold after every control interval.
        stop_on_event: end the run at the first event (``on_event = "stop"``).
        residual_tol: constraint residual counted as drift [m]; singular_tol: arm conditioning limit [-];
        slip_tol: tangential palm velocity counted as slip [m/s].
    """

    duration: float
    h: float
    dt_ctrl: float
    steps_per_ctrl: int
    n_ctrl: int
    project: bool = False
    stop_on_event: bool = False
    residual_tol: float = 1e-6
    singular_tol: float = 1e-3
    slip_tol: float = 1e-3

    @classmethod
    def make(cls, duration: float, h: float, dt_ctrl: float, *, project: bool = False, on_event: str = "continue",
             residual_tol: float = 1e-6, singular_tol: float = 1e-3, slip_tol: float = 1e-3) -> RunSettings:
        if on_event not in ("continue", "stop"):
            raise ValueError(f"on_event: allowed are 'continue' and 'stop' (got {on_event!r})")
        return cls(float(duration), float(h), float(dt_ctrl), int(round(dt_ctrl / h)),
                   int(round(duration / dt_ctrl)), bool(project), on_event == "stop", float(residual_tol),
                   float(singular_tol), float(slip_tol))

    @property
    def n_steps(self) -> int:
        """Plant steps of the whole run, J."""
        return self.n_ctrl * self.steps_per_ctrl

    @property
    def on_event(self) -> str:
        return "stop" if self.stop_on_event else "continue"


class Sensing(NamedTuple):
    """What the controller measures and how its torque reaches the joints (the scenario's ``[sensing]``).

    Noise is drawn once with the run, one row per control sample, so that a run is the same however the loop
    is called (in pieces, in a batch). Off, every array is empty or zero and measurement is the true state.

    Attributes:
        z_noise, zd_noise: (K + 1 or 0, nz) noise added to the measured state at each sample, the last row for
            the sample after the last interval [rad, m; rad/s, m/s];
        z_step: (nz,) quantisation step of each measured coordinate (0: none) [rad, m];
        lam_noise: (K + 1 or 0, nc) noise of the force sensor [N, N m]; lam_bias: (nc,) its bias [N, N m];
        delay: apply each torque one sample late (a computation delay of one control interval);
        tau_limit: (nq,) the largest |torque| each joint can give [N m] (inf: none);
        force_mean: the force sensor reports the mean over the control interval that just ended of readings
            taken at every plant step (trapezoidal rule), instead of one reading at the sample.
    """

    z_noise: np.ndarray
    zd_noise: np.ndarray
    z_step: np.ndarray
    lam_noise: np.ndarray
    lam_bias: np.ndarray
    delay: bool
    tau_limit: np.ndarray
    force_mean: bool = False

    @classmethod
    def drawn(cls, cfg, nc: int, K: int, z_std: np.ndarray, zd_std: np.ndarray, z_step: np.ndarray,
              tau_limit: np.ndarray) -> Sensing:
        """The sensing of a scenario's ``[sensing]`` table ``cfg`` (planar or spatial) for a run of K control
        intervals: Gaussian noise of standard deviation ``z_std`` (nz,) on the configuration and ``zd_std`` (nv,)
        on the velocity, ``cfg.force_noise`` on each of the nc force-sensor components, drawn once from
        ``cfg.seed`` (configuration, velocity, force, each (K, n), then the row of the sample after the last
        interval); quantisation steps ``z_step`` (nz,) [rad, m]; torque limits ``tau_limit`` (nq,) [N m]; the
        force bias, delay and force averaging of ``cfg``."""
        nz, nv = len(z_std), len(zd_std)
        rng = np.random.default_rng(cfg.seed)
        noisy = bool(np.any(z_std) or np.any(zd_std))
        z_noise = rng.standard_normal((K, nz)) * z_std if noisy else np.zeros((0, nz))
        zd_noise = rng.standard_normal((K, nv)) * zd_std if noisy else np.zeros((0, nv))
        lam_noise = rng.standard_normal((K, nc)) * cfg.force_noise if cfg.force_noise > 0 else np.zeros((0, nc))
        # a row for the sample after the last interval (controllers that learn from it), drawn after the others
        # so that the first K rows do not depend on it
        if noisy:
            z_noise = np.vstack([z_noise, rng.standard_normal((1, nz)) * z_std])
            zd_noise = np.vstack([zd_noise, rng.standard_normal((1, nv)) * zd_std])
        if cfg.force_noise > 0:
            lam_noise = np.vstack([lam_noise, rng.standard_normal((1, nc)) * cfg.force_noise])
        return cls(np.ascontiguousarray(z_noise), np.ascontiguousarray(zd_noise), np.asarray(z_step, dtype=float),
                   np.ascontiguousarray(lam_noise), np.full(nc, float(cfg.force_bias)), bool(cfg.delay),
                   np.asarray(tau_limit, dtype=float), bool(cfg.force_average))

    @classmethod
    def off(cls, model: Model) -> Sensing:
        """Exact measurement and actuation."""
        nz, nc = model.nz, model.nc
        return cls(np.zeros((0, nz)), np.zeros((0, nz)), np.zeros(nz), np.zeros((0, nc)), np.zeros(nc), False,
                   np.full(model.nq, np.inf))


class Problem(NamedTuple):
    """What the loop runs, besides the controller.

    Attributes:
        model: the plant's model; settings: run settings; traj: desired task motion (for the task errors);
        f_d: (n_int,) desired internal forces [N] (for the force errors); stride: recording stride;
        sensing: measurement and actuation (:class:`Sensing`).
    """

    model: Model
    settings: RunSettings
    traj: TaskTrajectory
    f_d: np.ndarray
    stride: int
    sensing: Sensing


class LoopWork(NamedTuple):
    """The loop's work arrays, allocated with the run (the compiled loop allocates nothing: see :func:`loop_kernel
    <closedchain._jit.loop_kernel>`).

    Attributes:
        plant: the rigid plant's :class:`closedchain.integrator.RK4Workspace`; lam_sensor: (nc,) the force
        sensor's reading [N]; tau: (nq,) the torque applied over the interval [N m]; desired: (3, n_task) the
        desired task position, rate and acceleration of the sample being watched; z_meas, zd_meas (nz,),
        lam_meas (nc,): what the controller measures (:func:`sense`); tau_cmd: (nq,) the controller's torque;
        tau_prev: (nq,) the previous sample's, for a computation delay.
    """

    plant: RK4Workspace
    lam_sensor: np.ndarray
    tau: np.ndarray
    desired: np.ndarray
    z_meas: np.ndarray
    zd_meas: np.ndarray
    lam_meas: np.ndarray
    tau_cmd: np.ndarray
    tau_prev: np.ndarray


def new_work(model: Model) -> LoopWork:
    """Work arrays for a run of ``model``."""
    nz, nc, nq = model.nz, model.nc, model.nq
    return LoopWork(rk4_workspace(model), np.zeros(nc), np.zeros(nq), np.zeros((3, model.n_task)), np.zeros(nz),
                    np.zeros(nz), np.zeros(nc), np.zeros(nq), np.zeros(nq))


@inner_kernel
def sense(sn, k, z, zd, lam, z_meas, zd_meas, lam_meas):
    """What the controller measures at sample k: the true state and force-sensor reading with the sample's
    noise added, coordinates quantised to their steps, and the sensor's bias."""
    noisy = k < sn.z_noise.shape[0]
    for i in range(z.shape[0]):
        v = z[i] + sn.z_noise[k, i] if noisy else z[i]
        q = sn.z_step[i]
        z_meas[i] = q * np.floor(v / q + 0.5) if q > 0.0 else v
    for i in range(zd.shape[0]):
        zd_meas[i] = zd[i] + sn.zd_noise[k, i] if noisy else zd[i]
    force_noisy = k < sn.lam_noise.shape[0]
    for r in range(lam.shape[0]):
        lam_meas[r] = (lam[r] + sn.lam_noise[k, r] if force_noisy else lam[r]) + sn.lam_bias[r]


@inner_kernel
def interval_mean(rows, lam):
    """The force sensor's mean over the interval that just ended: ``rows`` (n_sub, nc) are the contact forces at
    the start of each of its plant steps, ``lam`` holds those at its end and receives the mean (trapezoidal)."""
    n = rows.shape[0]
    for r in range(lam.shape[0]):
        s = 0.5 * (rows[0, r] + lam[r])
        for j in range(1, n):
            s += rows[j, r]
        lam[r] = s / n


@inner_kernel
def actuate(sn, k, tau_cmd, tau_prev, tau):
    """The torque applied over interval k: the command, or with a delay the previous sample's (at k = 0 the
    first command, as if the controller had run before the start), each clipped to its joint's limit."""
    for i in range(tau_cmd.shape[0]):
        v = tau_prev[i] if sn.delay and k > 0 else tau_cmd[i]
        tau_prev[i] = tau_cmd[i]
        lim = sn.tau_limit[i]
        tau[i] = min(max(v, -lim), lim)


class RunState(NamedTuple):
    """What a run changes as it goes: the plant state, the last torque, the summary and the kept records.

    Attributes:
        z, zd: (nz,) state; tau: (nq,) torque of the last interval [N m]; summary: running metrics and
        events; records: the kept rows (see :class:`closedchain.monitor.Records`); interval: the rows of the
        current control interval, which the plant fills and the monitor reads (:func:`interval_records`);
        work: the loop's work arrays (:class:`LoopWork`).
    """

    z: np.ndarray
    zd: np.ndarray
    tau: np.ndarray
    summary: Summary
    records: Records
    interval: Records
    work: LoopWork


def kept_rows(n_steps: int, stride: int) -> tuple[int, int]:
    """(force rows, state rows) that a stride keeps of a run of n_steps plant steps."""
    if stride <= 0:
        return 0, 0
    return (n_steps + stride - 1) // stride, n_steps // stride + 1


def new_run(problem: Problem, z0: np.ndarray, zd0: np.ndarray) -> RunState:
    """A fresh run state at (z0, zd0) with records sized for the problem's stride."""
    m = problem.model
    force_rows, state_rows = kept_rows(problem.settings.n_steps, problem.stride)
    return RunState(np.array(z0, dtype=float), np.array(zd0, dtype=float), np.zeros(m.nq), Summary.allocate(m),
                    Records.allocate(m, force_rows, state_rows), interval_records(m, problem.settings.steps_per_ctrl),
                    new_work(m))


def interval_records(model: Model, n_steps: int) -> Records:
    """Records for one control interval; slip is 0 at rolling palms (ideal rolling) and NaN at welds."""
    sc = Records.allocate(model, n_steps, n_steps)
    for a in range(model.n_arms):
        if model.grasp_type[a] == ROLLING:
            sc.slip[:, a] = 0.0
    return sc


def _closed_loop(problem, ctrl_settings, ctrl_state, run, k0, k1):
    """Control intervals k0 ... k1-1 of a run on the rigid plant (and its end, if it ends or k1 = K).

    ``step`` is not a global of this module: every controller gets its own copy of this function whose globals
    hold its step kernel (:func:`register_step`), so that numba compiles the step in as a plain call and caches
    the copy on disk (a step passed as an argument would be a run-time value that numba does not cache).

    Args:
        problem: plant model, run settings, desired motion, f_d, recording stride.
        ctrl_settings: the controller's settings (a NamedTuple with a ``force_sensor`` field).
        ctrl_state: the controller's state, updated in place.
        run: the run state, updated in place.
        k0, k1: the range of control intervals.

    Returns:
        the number of plant steps the run covered once it has ended, else -1.
    """
    model = problem.model
    st = problem.settings
    n_sub = st.steps_per_ctrl
    h = st.h
    if run.summary.counts[END] >= 0:
        return run.summary.counts[END]
    z = run.z
    zd = run.zd
    ws = run.work.plant
    sc = run.interval
    w = run.work
    lam_sensor = w.lam_sensor
    tau = w.tau
    desired = w.desired
    K = st.n_ctrl
    last = k1 + 1 if LEARNS_LAST_INTERVAL and k1 >= K else k1
    for k in range(k0, last):
        if ctrl_settings.force_sensor and k > 0:
            contact_forces(model, z, zd, run.tau, ws, lam_sensor)
            if problem.sensing.force_mean:
                interval_mean(sc.lam, lam_sensor)
        sense(problem.sensing, k, z, zd, lam_sensor, w.z_meas, w.zd_meas, w.lam_meas)
        step(ctrl_settings, ctrl_state, k, (k * n_sub) * h, w.z_meas, w.zd_meas, w.lam_meas,  # noqa: F821
             w.tau_cmd)
        if k == K:
            break  # the sample after the last interval: the controller has learned from it; no torque is held
        actuate(problem.sensing, k, w.tau_cmd, w.tau_prev, tau)
        done = rk4_hold(model, z, zd, tau, h, n_sub, ws, sc.z, sc.zd, sc.lam, sc.res, sc.f_int, sc.contact, sc.cond)
        if st.project and done == n_sub:
            project(model, z, zd, ws)
        for i in range(model.nq):
            run.tau[i] = tau[i]
        end = observe_interval(problem, run.summary, run.records, k, done, tau, sc, z, zd, desired)
        if end >= 0:
            return end
    if k1 >= K:
        return end_run(problem, run.summary, run.records, K * n_sub, z, zd)
    return -1


@inner_kernel
def project(model, z, zd, ws):
    """Project the state onto the constraint manifold after an interval (the loop's ``project`` stage)."""
    project_state(model, z, zd, PROJECTION_RUNTIME[0], PROJECTION_TOL)


PLANT_STAGES = ("contact_forces", "sense", "rk4_hold", "project", "observe_interval", "end_run")
"""The stages of the closed loop that belong to the plant: another plant family (spatial chains) registers its
controllers' loops with its own (``register_step(..., stages=...)``). ``sense`` is among them because what a
measurement's noise does depends on the state's coordinates (a spatial state's attitude is a unit quaternion)."""

LOOPS: dict[type, Callable] = {}
"""The compiled closed loop of each controller, keyed by the class of its settings (see :func:`register_step`)."""

LEARNING_LAST_INTERVAL: set[type] = set()
"""Settings classes of the controllers that are called once more after the last interval (k = K)."""


def learns_last_interval(settings_class: type) -> bool:
    """Whether the controller with settings of this class gets the sample after the last interval."""
    return settings_class in LEARNING_LAST_INTERVAL


def register_step(settings_class: type, step: Callable, stages: dict | None = None, *,
                  learns_last_interval: bool = False) -> None:
    """Make ``step`` the controller step for settings of ``settings_class`` (a NamedTuple class).

    Builds that controller's copy of the closed loop: the same code, with ``step`` among its globals, and for a
    plant other than the planar rigid one its ``stages`` (names of :data:`PLANT_STAGES` -> kernels). With
    ``learns_last_interval`` the loop calls the step once more at k = K, after the last interval, with what the
    sensors read then; its torque is not applied (a controller that learns from each interval at the next
    sample, such as ILC, would otherwise never learn from the last one).
    """
    unknown = set(stages or {}) - set(PLANT_STAGES)
    if unknown:
        raise TypeError(f"register_step: unknown stages {sorted(unknown)}; allowed are {', '.join(PLANT_STAGES)}")
    name = f"closed_loop_{settings_class.__name__}"
    if learns_last_interval:
        LEARNING_LAST_INTERVAL.add(settings_class)
    else:
        LEARNING_LAST_INTERVAL.discard(settings_class)
    fn = types.FunctionType(_closed_loop.__code__, {**globals(), "step": step, **(stages or {}),
                                                    "LEARNS_LAST_INTERVAL": learns_last_interval}, name)
    fn.__qualname__ = name  # its own cache file
    fn.__doc__ = _closed_loop.__doc__
    LOOPS[settings_class] = loop_kernel(fn)


def run_intervals(problem: Problem, ctrl_settings, ctrl_state, run: RunState, k0: int, k1: int) -> int:
    """Run control intervals k0 ... k1-1 in the controller's compiled loop (see :func:`_closed_loop`), or its
    Python source where the loop is not compiled yet and the work is small (:mod:`closedchain._jit`'s tiers)."""
    try:
        loop = LOOPS[type(ctrl_settings)]
    except KeyError:
        raise TypeError(f"no controller step is registered for settings of type {type(ctrl_settings).__name__}") from None
    return int(call_loop(loop, problem.settings.n_steps, problem, ctrl_settings, ctrl_state, run, k0, k1))
