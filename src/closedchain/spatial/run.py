"""Spatial chains in the one closed loop.

The closed loop of :mod:`closedchain.loop` is written once; a spatial chain gets its own compiled copy of it per
controller, with the spatial plant's stages (:data:`STAGES`) in place of the planar ones:

* ``contact_forces``: the weld wrenches at (x, nu) under the last torque (the force sensor);
* ``rk4_hold``: RK4 steps of :func:`closedchain.spatial.chain.rk4_step_kept` under the held torque, each step's start
  recorded: x, nu, the weld wrenches, the residuals max |g| and max |A nu|, the internal wrench coordinates
  y = C^T lam (C from :func:`closedchain.spatial.control.internal_basis_of`) and each arm's conditioning;
* ``project``: :func:`closedchain.spatial.chain.project_state`;
* ``sense``: :func:`spatial_sense`, the planar measurement stage with the attitude turned by a small random
  rotation instead of noise added to its quaternion;
* the monitor (:func:`closedchain.monitor.monitor_for`) with the spatial task error (position p_d - p and the
  rotation vector log(R_d R^T), world axes) and the arms' conditioning; the ``nan`` and drift events, the force
  errors (here of y against y_d) and the stop rule are the planar monitor's code.

A run is :func:`simulate_spatial`; its metrics (:func:`spatial_metrics`) use the same definitions of completed,
grasp held (welds: completed; no contact events exist) and events as the planar runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from .._jit import inner_kernel, kernel
from ..control.base import CompiledController
from ..loop import (PROJECTION_RUNTIME, PROJECTION_TOL, LoopWork, Problem, RunSettings, RunState, Sensing, kept_rows,
                    register_step, run_intervals, sense)
from ..monitor import (
    MAX_FORCE_ERROR,
    MAX_FORCE_ERROR_INTERVAL,
    MAX_RES_POS,
    MAX_RES_VEL,
    N_STATE_ROWS,
    SINGULAR_ARM,
    EVENT_CODE,
    Event,
    Records,
    Summary,
    completed,
    events_of,
    grasp_held,
    monitor_for,
    note_event,
)
from .chain import ChainWork, SpatialChain, chain_terms, chain_workspace, kkt_accel, project_state, quaternion_matrix, rk4_step_kept
from .control import TASK_NAMES, SpatialCTSettings, internal_basis_of, rotation_error, spatial_ct_state, step
from .trajectory import SpatialTrajectory, desired_pose


class SpatialPlant(NamedTuple):
    """The plant a spatial run's loop sees as its model: the chain, its sizes, and scratch for the monitor."""

    chain: SpatialChain
    nq: int
    nz: int
    """Size of the configuration x (nq + 7)."""
    nv: int
    """Size of the velocity nu (nq + 6)."""
    nc: int
    n_int: int
    """Internal wrench coordinates, nc - 6."""
    n_arms: int
    n_task: int
    scratch: ChainWork
    """Work arrays of the monitor's final residual."""
    desired: np.ndarray
    """(8, 3) the monitor's desired pose (p, v, a, omega, alpha; R_d in rows 5-7)."""
    R: np.ndarray
    """(3, 3) the monitor's object rotation."""


class SpatialPlantWork(NamedTuple):
    """The plant stages' work arrays (the run's ``work.plant``)."""

    chain: ChainWork
    C: np.ndarray
    """(nc, n_int) internal wrench basis at a recorded state."""
    R: np.ndarray
    """(3, 3) object rotation at a recorded state."""


def spatial_plant(chain: SpatialChain) -> SpatialPlant:
    """A spatial chain as the loop's plant (with fresh scratch: one per run)."""
    return SpatialPlant(chain, chain.nq, chain.nx, chain.nv, chain.nc, chain.nc - 6, chain.n_arms, len(TASK_NAMES),
                        chain_workspace(chain), np.zeros((8, 3)), np.zeros((3, 3)))


# --- the plant's stages ---------------------------------------------------------------------------------------


@inner_kernel
def spatial_forces(model, x, nu, tau, ws, lam):
    """The weld wrenches at (x, nu) under tau, as the first RK4 stage computes them (the force sensor)."""
    kkt_accel(model.chain, x, nu, tau, ws.chain, ws.chain.acc[0], lam)


@inner_kernel
def spatial_hold(model, x, nu, tau, h, n_steps, ws, rec_z, rec_zd, rec_lam, rec_res, rec_fint, rec_contact, rec_cond):
    """Advance (x, nu) by ``n_steps`` RK4 steps of size h under the held tau, recording each step's start.

    Returns the steps completed: n_steps, or the index k of the step whose result was not finite (row k recorded,
    (x, nu) left at its start), as the planar ``rk4_hold``. ``rec_contact`` is left as it is (NaN: welds).
    """
    chain = model.chain
    cw = ws.chain
    nq = chain.nq
    for k in range(n_steps):
        for i in range(x.shape[0]):
            rec_z[k, i] = x[i]
        for i in range(nu.shape[0]):
            rec_zd[k, i] = nu[i]
        piv = rk4_step_kept(chain, x, nu, tau, h, cw, True)
        for r in range(chain.nc):
            rec_lam[k, r] = cw.lam0[r]
        rec_res[k, 0] = cw.res0[0]
        rec_res[k, 1] = cw.res0[1]
        for a in range(chain.n_arms):
            rec_cond[k, a] = cw.cond0[a]
        quaternion_matrix(rec_z[k], nq + 3, ws.R)
        internal_basis_of(chain, ws.R, ws.C)
        for m in range(ws.C.shape[1]):
            y = 0.0
            for r in range(chain.nc):
                y += ws.C[r, m] * cw.lam0[r]
            rec_fint[k, m] = y
        finite = piv > 0.0
        for i in range(x.shape[0]):
            if not np.isfinite(x[i]):
                finite = False
        for i in range(nu.shape[0]):
            if not np.isfinite(nu[i]):
                finite = False
        if not finite:
            for i in range(x.shape[0]):
                x[i] = rec_z[k, i]
            for i in range(nu.shape[0]):
                nu[i] = rec_zd[k, i]
            return k
    return n_steps


@inner_kernel
def spatial_project(model, x, nu, ws):
    """Project (x, nu) onto the welds after an interval."""
    project_state(model.chain, x, nu, PROJECTION_RUNTIME[0], PROJECTION_TOL, ws.chain)


@inner_kernel
def spatial_sense(sn, k, x, nu, lam, x_meas, nu_meas, lam_meas):
    """What the controller measures at sample k: the planar stage (:func:`closedchain.loop.sense`: noise added to
    the joints, the object's position, the twist and the weld wrenches, encoder quantisation, the force bias),
    except the attitude: the sample's noise rotation dq (a unit quaternion in the attitude's four columns of
    ``sn.z_noise``, :func:`closedchain.spatial.scenario.attitude_noise`) turns the true one in world axes,
    R_meas = R(dq) R, the product dq (x) quaternion renormalised, so that the measured quaternion stays a unit one."""
    sense(sn, k, x, nu, lam, x_meas, nu_meas, lam_meas)
    if k < sn.z_noise.shape[0]:
        i = x.shape[0] - 4
        dw, dx, dy, dz = sn.z_noise[k, i], sn.z_noise[k, i + 1], sn.z_noise[k, i + 2], sn.z_noise[k, i + 3]
        w, a, b, c = x[i], x[i + 1], x[i + 2], x[i + 3]
        qw = dw * w - dx * a - dy * b - dz * c
        qx = dw * a + dx * w + dy * c - dz * b
        qy = dw * b - dx * c + dy * w + dz * a
        qz = dw * c + dx * b - dy * a + dz * w
        n = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        x_meas[i] = qw / n
        x_meas[i + 1] = qx / n
        x_meas[i + 2] = qy / n
        x_meas[i + 3] = qz / n


# --- the monitor's stages -------------------------------------------------------------------------------------


@inner_kernel
def spatial_sample_state(problem, summ, t, x, desired):
    """Add the state row x at time t to the task-error metrics: e = [p_d - p; log(R_d R^T)] (world axes)."""
    model = problem.model
    nq = model.nq
    d = model.desired
    desired_pose(problem.traj, t, d[0], d[5:8], d[1], d[3], d[2], d[4])
    quaternion_matrix(x, nq + 3, model.R)
    ex, ey, ez = rotation_error(d[5:8], model.R)
    max_e, sq_e = summ.max_e, summ.sq_e
    for r in range(6):
        if r < 3:
            e = d[0, r] - x[nq + r]
        else:
            e = ex if r == 3 else (ey if r == 4 else ez)
        if abs(e) > max_e[r]:
            max_e[r] = abs(e)
        sq_e[r] += e * e
    summ.counts[N_STATE_ROWS] += 1


@inner_kernel
def spatial_watch_row(problem, summ, sc, i, j):
    """Each arm's conditioning against singular_tol (welds have no contact events)."""
    new = False
    for a in range(problem.model.n_arms):
        cond = sc.cond[i, a]
        if cond < problem.settings.singular_tol:
            new = note_event(summ.ev_step, summ.ev_value, EVENT_CODE[SINGULAR_ARM], a + 1, j, cond) or new
    return new


@kernel
def spatial_final_residual(problem, x, nu):
    """(max |g|, max |A nu|) at the finite state (x, nu)."""
    model = problem.model
    ws = model.scratch
    chain_terms(model.chain, x, nu, ws)
    res_pos = 0.0
    res_vel = 0.0
    for r in range(model.nc):
        res_pos = max(res_pos, abs(ws.g[r]))
        res_vel = max(res_vel, abs(ws.vel[r]))
    return res_pos, res_vel


MONITOR = monitor_for("spatial", sample_state=spatial_sample_state, watch_row=spatial_watch_row,
                      final_residual=spatial_final_residual)
STAGES = {"contact_forces": spatial_forces, "sense": spatial_sense, "rk4_hold": spatial_hold, "project": spatial_project,
          "observe_interval": MONITOR["observe_interval"], "end_run": MONITOR["end_run"]}
"""The spatial plant's stages of the closed loop (see :data:`closedchain.loop.PLANT_STAGES`)."""

register_step(SpatialCTSettings, step, STAGES)


# --- running --------------------------------------------------------------------------------------------------


def exact_sensing(plant: SpatialPlant) -> Sensing:
    """Exact measurement and actuation (a scenario's ``[sensing]`` left at its defaults:
    :func:`closedchain.spatial.scenario.compile_spatial` builds it otherwise)."""
    return Sensing(np.zeros((0, plant.nz)), np.zeros((0, plant.nv)), np.zeros(plant.nz), np.zeros((0, plant.nc)),
                   np.zeros(plant.nc), False, np.full(plant.nq, np.inf))


def new_spatial_run(problem: Problem, x0: np.ndarray, nu0: np.ndarray) -> RunState:
    """A fresh run state at (x0, nu0), records sized for the problem's stride."""
    p = problem.model
    F, S = kept_rows(problem.settings.n_steps, problem.stride)
    n_sub = problem.settings.steps_per_ctrl
    work = LoopWork(SpatialPlantWork(chain_workspace(p.chain), np.zeros((p.nc, p.n_int)), np.zeros((3, 3))),
                    np.zeros(p.nc), np.zeros(p.nq), np.zeros((3, p.n_task)), np.zeros(p.nz), np.zeros(p.nv),
                    np.zeros(p.nc), np.zeros(p.nq), np.zeros(p.nq))
    return RunState(np.array(x0, dtype=float), np.array(nu0, dtype=float), np.zeros(p.nq), Summary.allocate(p),
                    Records.allocate(p, F, S), Records.allocate(p, n_sub, n_sub), work)


@dataclass
class SpatialResult:
    """A finished spatial run: kept records (``rec.z`` holds x rows, ``rec.zd`` nu rows, ``rec.f_int`` the
    internal wrench coordinates y), its summary and what the loop saw."""

    plant: SpatialPlant
    settings: RunSettings
    traj: SpatialTrajectory
    """The desired motion the task errors are measured against."""
    y_d: np.ndarray
    stride: int
    t: np.ndarray
    rec: Records
    summary: Summary
    events: list[Event] = field(default_factory=list)
    completed: bool = True
    wall_time_s: float = 0.0
    ctrl_state: Any = None

    def metrics(self) -> dict[str, Any]:
        return spatial_metrics(self.plant, self.settings, self.y_d, self.summary, wall_time_s=self.wall_time_s)


def spatial_metrics(plant: SpatialPlant, settings: RunSettings, y_d: np.ndarray, summary: Summary, *,
                    wall_time_s: float | None = None) -> dict[str, Any]:
    """A spatial run's metrics as a JSON-ready dict: the planar keys where they mean the same (errors per task
    coordinate, the internal force errors, residuals, completed, contact held, events), and the largest position
    [m] and orientation [rad] errors."""
    sc = summary.scalars
    n_rows = max(int(summary.counts[N_STATE_ROWS]), 1)
    done = completed(summary, settings.n_steps)
    events = [ev.as_dict() for ev in events_of(summary, settings.h)]
    max_e = {n: float(v) for n, v in zip(TASK_NAMES, summary.max_e, strict=True)}
    out: dict[str, Any] = {
        "max_abs_error": max_e,
        "rms_error": {n: float(np.sqrt(v / n_rows)) for n, v in zip(TASK_NAMES, summary.sq_e, strict=True)},
        "max_position_error": float(max(max_e[n] for n in TASK_NAMES[:3])),
        "max_orientation_error": float(max(max_e[n] for n in TASK_NAMES[3:])),
        "max_abs_internal_force_error": float(sc[MAX_FORCE_ERROR]) if plant.n_int else None,
        "max_abs_internal_force_error_interval": float(sc[MAX_FORCE_ERROR_INTERVAL]) if plant.n_int else None,
        "max_constraint_residual": float(sc[MAX_RES_POS]),
        "max_velocity_residual": float(sc[MAX_RES_VEL]),
        "contact_held": grasp_held(done, events),
        "completed": done,
        "t_end": float(summary.end * settings.h),
        "events": events,
    }
    if wall_time_s is not None:
        out["wall_time_s"] = float(wall_time_s)
    return out


class SpatialCT(CompiledController):
    """The spatial computed torque as a compiled controller (for the Python-level loop,
    :func:`closedchain.sim.python_loop`, and the batch): its compiled :func:`closedchain.spatial.control.step`."""

    step_kernel = staticmethod(step)
    name = "spatial_computed_torque"

    @property
    def nq(self) -> int:
        return self.settings.model.nq

    def init(self):
        return spatial_ct_state(self.settings)


def compiled_spatial(controller) -> CompiledController:
    """The compiled controller of a spatial run: :class:`SpatialCT` of the law's settings, or the controller itself
    (one built on the law, such as the neural compensator of :func:`closedchain.spatial.neural.build`)."""
    return SpatialCT(controller) if isinstance(controller, SpatialCTSettings) else controller


def _law_of(controller) -> SpatialCTSettings:
    """The spatial law's settings of ``controller`` (the settings themselves, or a controller whose settings are, or
    hold them as ``ct``)."""
    for law in (controller, getattr(controller, "settings", None), getattr(getattr(controller, "settings", None),
                                                                         "ct", None)):
        if isinstance(law, SpatialCTSettings):
            return law
    raise ValueError(f"simulate_spatial: controller must be SpatialCTSettings or a controller on the spatial law, "
                     f"got {type(controller).__name__}")


class SpatialRunStart(NamedTuple):
    """What the loop needs to start one spatial run: the problem, the fresh run state and the law's settings (see
    :func:`start_spatial_run`)."""

    problem: Problem
    run: RunState
    law: SpatialCTSettings


def start_spatial_run(chain: SpatialChain, controller, x0, nu0, settings: RunSettings, *,
                      stride: int = 1, sensing: Sensing | None = None) -> SpatialRunStart:
    """Check a spatial run's inputs and build its problem and run state; the one set-up of :func:`simulate_spatial`
    and of the batch (:func:`closedchain.batch.run_batch_full`, stride 0).

    Args:
        controller: the law's settings, or a compiled controller built on the law (see :func:`simulate_spatial`).
        sensing: measurement and actuation (a compiled scenario's ``sensing``); None: exact.

    Raises:
        ValueError: for a start state of the wrong size or not finite, a controller for other arms, or a negative
            stride.
    """
    law = _law_of(controller)
    if law.model.nq != chain.nq or law.model.n_arms != chain.n_arms:
        raise ValueError(f"simulate_spatial: the controller's model has {law.model.n_arms} arms and "
                         f"{law.model.nq} joints, the plant {chain.n_arms} and {chain.nq}")
    x0 = np.ascontiguousarray(x0, dtype=float)
    nu0 = np.ascontiguousarray(nu0, dtype=float)
    for name, v, n in (("x0", x0, chain.nx), ("nu0", nu0, chain.nv)):
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"simulate_spatial: {name} must be {n} finite numbers, got shape {v.shape}")
    if stride < 0:
        raise ValueError(f"simulate_spatial: stride must be >= 0 (got {stride})")
    model = spatial_plant(chain)
    y_d = np.ascontiguousarray(law.y_d, dtype=float)
    if sensing is None:
        sensing = exact_sensing(model)
    elif (sensing.z_step.shape != (chain.nx,) or sensing.tau_limit.shape != (chain.nq,)
          or sensing.z_noise.shape[1:] != (chain.nx,) or sensing.zd_noise.shape[1:] != (chain.nv,)
          or sensing.lam_noise.shape[1:] != (chain.nc,) or sensing.lam_bias.shape != (chain.nc,)):
        raise ValueError(f"simulate_spatial: sensing is not for this chain (nx {chain.nx}, nv {chain.nv}, nc "
                         f"{chain.nc}, nq {chain.nq})")
    problem = Problem(model, settings, law.traj, y_d, int(stride), sensing)
    return SpatialRunStart(problem, new_spatial_run(problem, x0, nu0), law)


def simulate_spatial(chain: SpatialChain, controller, x0, nu0, settings: RunSettings, *,
                     stride: int = 1, plant=None, torques=None, sensing: Sensing | None = None) -> SpatialResult:
    """Run the spatial chain ``chain`` (the plant) under the spatial computed torque ``controller`` (its own model
    and desired motion) from (x0, nu0) through the compiled closed loop; or, with ``plant``, drive that plant (e.g.
    :class:`closedchain.spatial.mujoco_plant.SpatialMujocoPlant`) through the same stages in the Python-level loop
    of :mod:`closedchain.sim`, with this module's monitor.

    Args:
        chain: the plant (with ``plant``: the chain the records' residuals and internal wrenches are taken on).
        controller: the law's settings (:func:`closedchain.spatial.control.spatial_ct_settings`), or a compiled
            controller built on the law (``settings.ct``: the neural compensator of
            :func:`closedchain.spatial.neural.build`); the law's ``y_d`` is the desired internal wrench the force
            errors are measured against, its ``traj`` the desired motion.
        x0, nu0: (nx,), (nv,) start state (on the welds: see :func:`closedchain.spatial.chain.projected`).
        settings: duration, steps, projection, events (:meth:`closedchain.loop.RunSettings.make`).
        stride: keep every ``stride``-th plant step (0: running metrics only).
        plant: None for our chain in the compiled loop, or an object with the Python-level loop's plant interface
            (:class:`closedchain.plants.base.Plant`: ``advance``, ``contact_forces``, ``project``).
        torques: (n_ctrl, nq) a torque history [N m, N] to replay open loop instead of the law (needs ``plant``);
            the law's desired motion and y_d still measure the errors.
        sensing: measurement noise, quantisation, force-sensor bias, delay and torque limits (a compiled spatial
            scenario's ``sensing``, :func:`closedchain.spatial.scenario.compile_spatial`); None: exact. A replayed
            torque history is applied as it is (its run's delay and limits already shaped it): no sensing then.

    Raises:
        ValueError: for a start state of the wrong size or not finite, a controller for other arms, a negative
            stride, or a torque history of the wrong shape or without a plant.
    """
    if torques is not None:
        torques = np.ascontiguousarray(torques, dtype=float)
        if plant is None or torques.shape != (settings.n_ctrl, chain.nq):
            raise ValueError(f"simulate_spatial: torques must come with a plant and have shape ({settings.n_ctrl}, "
                             f"{chain.nq}) (n_ctrl, nq), got {torques.shape}{'' if plant is not None else ' and no plant'}")
    problem, run, law = start_spatial_run(chain, controller, x0, nu0, settings, stride=stride,
                                          sensing=None if torques is not None else sensing)
    start = time.perf_counter()
    compiled = compiled_spatial(controller)
    if plant is None:
        state = compiled.init()
        run_intervals(problem, compiled.settings, state, run, 0, settings.n_ctrl)
    else:
        from ..control.torque_replay import TorqueReplay
        from ..sim import python_loop  # the Python-level loop imports the planar plants: only runs that use it

        replay = compiled if torques is None else TorqueReplay.of(torques)
        state = replay.init()
        python_loop(problem, replay, state, run, plant, None, stages=STAGES)
    wall = time.perf_counter() - start
    end = run.summary.end
    rec = run.records
    if stride > 0:
        F, S = kept_rows(end, stride)
        rec = rec.truncated(F, S)
        t = np.arange(S) * stride * settings.h
    else:
        t = np.zeros(0)
    return SpatialResult(problem.model, settings, law.traj, problem.f_d, int(stride), t, rec, run.summary,
                         events_of(run.summary, settings.h), completed(run.summary, settings.n_steps), wall, state)
