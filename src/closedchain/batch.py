"""Batched runs: many scenarios of one structure in one compiled call, in parallel over the cores.

Each run is the same closed loop as :func:`closedchain.sim.simulate` with the computed-torque (or zero-torque)
controller, built from the same kernels in the same order, so its state history is bit for bit that of a
single run; only per-run metrics are kept (no trajectories), so memory stays flat in the number of runs.
Runs are independent, so a batch gives the same numbers as its runs one by one, on any number of threads.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import prange, typed

from ._jit import JIT_DISABLED
from .contact import constraints
from .control.computed_torque import computed_torque, task_command
from .control.factory import build_controller
from .control.neural import TRAINING_ERRORS, net_features, task_rates, training_signal
from .dynamics import forward_dynamics
from .nn import backprop_step, forward
from .integrator import project_state, rk4_hold
from .model import ROLLING
from .scenario.compile import System
from .sim import EVENT_KINDS
from .trajectory import desired_at

CT, ZERO, NN = 0, 1, 2
_KIND = {name: i for i, name in enumerate(EVENT_KINDS)}
_NAN, _LOST, _CONE, _PALM, _SLIP, _DRIFT, _SING = (_KIND[k] for k in EVENT_KINDS)


def _layout(n_task: int, n_arms: int) -> dict[str, slice | int]:
    """Where each metric sits in a run's output row."""
    lay: dict[str, slice | int] = {}
    pos = 0
    for key, size in (("max_e", n_task), ("rms_e", n_task), ("scalars", 8), ("d_min", n_arms), ("d_max", n_arms),
                      ("ev_step", len(EVENT_KINDS) * (n_arms + 1)), ("ev_value", len(EVENT_KINDS) * (n_arms + 1))):
        lay[key] = slice(pos, pos + size)
        pos += size
    lay["size"] = pos
    return lay


def _njit_parallel(fn):
    if JIT_DISABLED:
        return fn
    return numba.njit(parallel=True, cache=True)(fn)


@numba.njit(cache=True)
def _event(out, base_step, base_value, n_arms, kind, arm, step, value):
    idx = kind * (n_arms + 1) + arm
    if out[base_step + idx] < 0:
        out[base_step + idx] = step
        out[base_value + idx] = value
        return True
    return False


@numba.njit(cache=True)
def _kinematic_row(model, offset, sines, minjerk, is_mj, t, zrow, p_d, pd_d, pdd_d, max_e, sq):
    """Accumulate the task error e = p_d - P z of one recorded state into max |e| and sum e^2."""
    desired_at(offset, sines, minjerk, is_mj, t, p_d, pd_d, pdd_d)
    for r in range(model.n_task):
        acc = 0.0
        for c in range(model.nz):
            acc += model.task_P[r, c] * zrow[c]
        e = p_d[r] - acc
        max_e[r] = max(max_e[r], abs(e))
        sq[r] += e * e


@numba.njit(cache=True)
def _residuals(model, z, zd):
    """max |g(z)| and max |A zd| of one state."""
    nc = model.nc
    g = np.empty(nc)
    A = np.empty((nc, model.nz))
    adzd = np.empty(nc)
    constraints(model, z, zd, g, A, adzd)
    res_p = 0.0
    res_v = 0.0
    for r in range(nc):
        vel = 0.0
        for c in range(model.nz):
            vel += A[r, c] * zd[c]
        res_p = max(res_p, abs(g[r]))
        res_v = max(res_v, abs(vel))
    return res_p, res_v


@numba.njit(cache=True)
def _run_one(model, est, offset, sines, minjerk, is_mj, kp, kd, f_d, z0, zd0, h, n_sub, n_ctrl, ctrl_kind,
             project, stop_on_event, residual_tol, singular_tol, W1_0, W2_0, nn_idx, nn_offset, nn_scale, nn_par,
             out, o_max, o_rms, o_sc, o_dmin, o_dmax, o_evs, o_evv):
    nz = model.nz
    nc = model.nc
    nq = model.nq
    n_task = model.n_task
    n_arms = model.n_arms
    n_int = model.n_int
    z = z0.copy()
    zd = zd0.copy()
    rz = np.empty((n_sub, nz))
    rzd = np.empty((n_sub, nz))
    rlam = np.empty((n_sub, nc))
    rres = np.empty((n_sub, 3))
    rfint = np.empty((n_sub, n_int))
    rcon = np.empty((n_sub, n_arms, 3))
    rcond = np.empty((n_sub, n_arms))
    u = np.empty(n_task)
    tau = np.zeros(nq)
    tau_prev = np.zeros(nq)
    # the neural compensator (ctrl_kind NN): weights, inputs, and the pending sample of MODEL.md section 7
    W1 = W1_0.copy()
    W2 = W2_0.copy()
    force_scale, gain, force_input, eta = nn_par[0], nn_par[1], nn_par[2] > 0.5, nn_par[3]
    tau_scale, train, error_mode = nn_par[4], nn_par[5] > 0.5, int(nn_par[6])
    n_h = W1.shape[0]
    X = np.empty(W1.shape[1] - 1)
    pend_X = np.empty(W1.shape[1] - 1)
    pend_u = np.empty(n_task)
    pend_pd = np.empty(n_task)
    pend_z = np.empty(nz)
    has_pending = False
    delta = np.empty(nq)
    eps = np.empty(nq)
    a_h = np.empty(n_h)
    S_h = np.empty(n_h)
    y_out = np.empty(W2.shape[0])
    dt_ctrl = n_sub * h
    lam_m = np.empty(nc)
    zdd_m = np.empty(nz)
    p_d = np.empty(n_task)
    pd_d = np.empty(n_task)
    pdd_d = np.empty(n_task)
    for i in range(out.shape[0]):
        out[i] = 0.0
    for i in range(o_evs, o_evv):
        out[i] = -1.0
    sq = np.zeros(n_task)
    max_e = np.zeros(n_task)
    max_f = 0.0
    min_n = np.inf
    min_margin = np.inf
    max_ratio = 0.0
    max_rp = 0.0
    max_rv = 0.0
    dmin = np.full(n_arms, np.inf)
    dmax = np.full(n_arms, -np.inf)
    held = True
    n_kin = 0
    stopped = False
    last_step = n_ctrl * n_sub
    done = n_sub
    for k in range(n_ctrl):
        t_k = k * n_sub * h
        if ctrl_kind != ZERO:
            task_command(est, offset, sines, minjerk, is_mj, kp, kd, t_k, z, zd, u)
            computed_torque(est, z, zd, u, f_d, tau, lam_m, zdd_m)
        if ctrl_kind == NN:
            net_features(offset, sines, minjerk, is_mj, t_k, nn_idx, nn_offset, nn_scale, f_d, force_scale, gain,
                         force_input, X)
            if train and has_pending:
                if error_mode != 1:
                    lam_prev = forward_dynamics(model, z, zd, tau_prev)[1]  # the force sensor, at t_k^-
                else:
                    lam_prev = np.zeros(nc)
                training_signal(est, f_d, error_mode, dt_ctrl, pend_u, pend_pd, pend_z, z, zd, lam_prev, delta)
                for i in range(nq):
                    eps[i] = delta[i] / tau_scale
                backprop_step(W1, W2, pend_X, eps, eta)
            forward(W1, W2, X, a_h, S_h, y_out)
            for i in range(nq):
                tau[i] = tau[i] + tau_scale * y_out[i]
            pend_X[:] = X
            pend_u[:] = u
            task_rates(est, zd, pend_pd)
            pend_z[:] = z
            has_pending = True
        tau_prev[:] = tau
        done = rk4_hold(model, z, zd, tau, h, n_sub, rz, rzd, rlam, rres, rfint, rcon, rcond)
        if project and done == n_sub:
            project_state(model, z, zd, 10, 1e-14)
        for i in range(done):
            j = k * n_sub + i
            _kinematic_row(model, offset, sines, minjerk, is_mj, j * h, rz[i], p_d, pd_d, pdd_d, max_e, sq)
            n_kin += 1
            max_rp = max(max_rp, rres[i, 0])
            max_rv = max(max_rv, rres[i, 1])
            any_event = False
            if rres[i, 0] > residual_tol:
                any_event |= _event(out, o_evs, o_evv, n_arms, _DRIFT, 0, j, rres[i, 0])
            for m in range(n_int):
                max_f = max(max_f, abs(rfint[i, m] - f_d[m]))
            for a in range(n_arms):
                if rcond[i, a] < singular_tol:
                    any_event |= _event(out, o_evs, o_evv, n_arms, _SING, a + 1, j, rcond[i, a])
                if model.grasp_type[a] != 0:
                    continue
                N = rcon[i, a, 0]
                T = rcon[i, a, 1]
                d = rcon[i, a, 2]
                palm = model.link_len[model.arm_q0[a] + model.arm_nl[a] - 1]
                min_n = min(min_n, N)
                min_margin = min(min_margin, model.mu * N - abs(T))
                max_ratio = max(max_ratio, abs(T) / N)
                dmin[a] = min(dmin[a], d)
                dmax[a] = max(dmax[a], d)
                if not N > 0.0:
                    held = False
                    any_event |= _event(out, o_evs, o_evv, n_arms, _LOST, a + 1, j, N)
                if abs(T) > model.mu * N:
                    held = False
                    any_event |= _event(out, o_evs, o_evv, n_arms, _CONE, a + 1, j, abs(T) - model.mu * N)
                if d < 0.0 or d > palm:
                    held = False
                    any_event |= _event(out, o_evs, o_evv, n_arms, _PALM, a + 1, j, d)
            if any_event and stop_on_event:
                # keep this force row and the kinematic row after it, as the loop does
                last = i + 1 < n_sub
                end_z = rz[i + 1] if last else z
                end_zd = rzd[i + 1] if last else zd
                _kinematic_row(model, offset, sines, minjerk, is_mj, (j + 1) * h, end_z, p_d, pd_d, pdd_d, max_e, sq)
                n_kin += 1
                rp, rv = _residuals(model, end_z, end_zd)
                max_rp = max(max_rp, rp)
                max_rv = max(max_rv, rv)
                last_step = j + 1
                stopped = True
                break
        if stopped:
            break
        if done < n_sub:
            j_bad = k * n_sub + done
            _kinematic_row(model, offset, sines, minjerk, is_mj, j_bad * h, rz[done], p_d, pd_d, pdd_d, max_e, sq)
            n_kin += 1
            rp, rv = _residuals(model, rz[done], rzd[done])
            max_rp = max(max_rp, rp)
            max_rv = max(max_rv, rv)
            _event(out, o_evs, o_evv, n_arms, _NAN, 0, j_bad, np.nan)
            last_step = j_bad
            stopped = True
            break
    if not stopped:
        _kinematic_row(model, offset, sines, minjerk, is_mj, n_ctrl * n_sub * h, z, p_d, pd_d, pdd_d, max_e, sq)
        n_kin += 1
        rp, rv = _residuals(model, z, zd)
        max_rp = max(max_rp, rp)
        max_rv = max(max_rv, rv)
    for r in range(n_task):
        out[o_max + r] = max_e[r]
        out[o_rms + r] = np.sqrt(sq[r] / n_kin)
    out[o_sc + 0] = max_f
    out[o_sc + 1] = min_n
    out[o_sc + 2] = min_margin
    out[o_sc + 3] = max_ratio
    out[o_sc + 4] = max_rp
    out[o_sc + 5] = max_rv
    out[o_sc + 6] = 1.0 if (held and not stopped) else 0.0
    out[o_sc + 7] = last_step * h
    for a in range(n_arms):
        out[o_dmin + a] = dmin[a]
        out[o_dmax + a] = dmax[a]


def _batch_kernel(models, ests, offsets, sines, minjerks, is_mjs, kps, kds, f_ds, z0s, zd0s, h, n_sub, n_ctrl,
                  ctrl_kind, project, stop_on_event, residual_tol, singular_tol, W1s, W2s, nn_idxs, nn_offsets,
                  nn_scales, nn_pars, out, lay):
    o_max, o_rms, o_sc, o_dmin, o_dmax, o_evs, o_evv = lay
    for p in prange(out.shape[0]):
        r = np.int64(p)  # parfor indices are unsigned; typed lists want a signed index
        _run_one(models[r], ests[r], offsets[r], sines[r], minjerks[r], is_mjs[r], kps[r], kds[r], f_ds[r], z0s[r],
                 zd0s[r], h, n_sub, n_ctrl, ctrl_kind, project, stop_on_event, residual_tol, singular_tol, W1s[r],
                 W2s[r], nn_idxs[r], nn_offsets[r], nn_scales[r], nn_pars[r], out[r],
                 o_max, o_rms, o_sc, o_dmin, o_dmax, o_evs, o_evv)


_batch = _njit_parallel(_batch_kernel)


def _signature(system: System) -> tuple:
    m = system.model
    s = system.settings
    nn = system.scenario.controller.nn
    net = (nn.hidden, tuple(nn.inputs), nn.force_input, nn.train, nn.training_error)
    return (
        net if system.scenario.controller.type == "computed_torque_nn" else None,
        tuple(m.arm_nl), tuple(m.grasp_type), m.int_mode, tuple(map(tuple, m.int_probe)), system.trajectory.sines.shape,
        s.h, s.steps_per_ctrl, s.n_ctrl, s.project, s.on_event, s.residual_tol, s.singular_tol,
        system.scenario.controller.type, system.scenario.simulation.plant,
    )


_CONTROLLERS = {"computed_torque": CT, "zero_torque": ZERO, "computed_torque_nn": NN}


def batchable(system: System) -> bool:
    """Whether the compiled batch loop can run this scenario (our rigid plant; any of the scenario controllers)."""
    return system.scenario.simulation.plant == "rigid" and system.scenario.controller.type in _CONTROLLERS


def _net_arrays(system: System) -> tuple:
    """Initial weights, input construction and settings of a run's neural compensator (dummies without one)."""
    if system.scenario.controller.type != "computed_torque_nn":
        return (np.zeros((1, 1)), np.zeros((1, 2)), np.zeros(0, dtype=np.int64), np.zeros(0), np.ones(3), np.zeros(7))
    ctrl = build_controller(system)
    inp = ctrl.inputs
    par = np.array([inp.force_scale, inp.gain, float(inp.force_input), ctrl.eta, ctrl.tau_scale, float(ctrl.train),
                    float(TRAINING_ERRORS[ctrl.training_error])])
    return (ctrl.initial.W1, ctrl.initial.W2, inp.idx, inp.offset, inp.scale, par)


def run_batch(systems: list[System]) -> list[dict]:
    """Run many scenarios of one structure in one compiled, parallel call; returns their metrics.

    The scenarios must share arms, joints, grasps, internal-force members, trajectory form, time steps,
    settings, controller type and net layout; their parameters (masses, inertias, friction, gains, model
    error, trajectory values, start pose, NN settings and weights) may all differ. Each dict has the keys of
    :func:`closedchain.metrics.compute_metrics` that do not need the trajectory.
    """
    if not systems:
        return []
    for s in systems:
        if not batchable(s):
            raise ValueError(
                f"scenario {s.scenario.name!r}: the batch loop runs our rigid plant (got {s.scenario.simulation.plant!r})"
            )
    sig = _signature(systems[0])
    for i, s in enumerate(systems):
        if _signature(s) != sig:
            raise ValueError(f"run {i} has another structure or other run settings than run 0; batches must share them")
    first = systems[0]
    m = first.model
    st = first.settings
    lay = _layout(m.n_task, m.n_arms)
    out = np.zeros((len(systems), lay["size"]))
    L = typed.List if not JIT_DISABLED else list
    _batch(
        L([s.model for s in systems]), L([s.est_model for s in systems]),
        L([s.trajectory.offset for s in systems]), L([s.trajectory.sines for s in systems]),
        L([s.trajectory.minjerk for s in systems]), L([s.trajectory.is_minjerk for s in systems]),
        L([s.kp for s in systems]), L([s.kd for s in systems]), L([s.f_d if s.f_d.size else np.zeros(0) for s in systems]),
        L([s.z0 for s in systems]), L([s.zd0 for s in systems]),
        st.h, st.steps_per_ctrl, st.n_ctrl, _CONTROLLERS[first.scenario.controller.type],
        st.project, st.on_event == "stop", st.residual_tol, st.singular_tol,
        *(L(list(column)) for column in zip(*(_net_arrays(s) for s in systems), strict=True)), out,
        tuple(lay[k].start for k in ("max_e", "rms_e", "scalars", "d_min", "d_max", "ev_step", "ev_value")),
    )
    return [_metrics(first, row, lay) for row in out]


def _metrics(system: System, row: np.ndarray, lay: dict) -> dict:
    m = system.model
    names = system.task_names
    rolling = [a for a in range(m.n_arms) if m.grasp_type[a] == ROLLING]
    sc = row[lay["scalars"]]
    n_ev = m.n_arms + 1
    steps = row[lay["ev_step"]]
    values = row[lay["ev_value"]]
    events = []
    for kind, name in enumerate(EVENT_KINDS):
        for arm in range(n_ev):
            step = steps[kind * n_ev + arm]
            if step >= 0:
                events.append({"kind": name, "arm": arm, "t": float(step) * system.settings.h, "step": int(step),
                               "value": float(values[kind * n_ev + arm])})
    events.sort(key=lambda ev: (ev["step"], ev["kind"], ev["arm"]))
    completed = sc[7] >= system.settings.duration - 0.5 * system.settings.h and not any(e["kind"] == "nan" for e in events)
    return {
        "max_abs_error": {n: float(v) for n, v in zip(names, row[lay["max_e"]], strict=True)},
        "rms_error": {n: float(v) for n, v in zip(names, row[lay["rms_e"]], strict=True)},
        "max_abs_internal_force_error": float(sc[0]) if m.n_int else None,
        "min_normal_force": float(sc[1]) if rolling else None,
        "min_friction_margin": float(sc[2]) if rolling else None,
        "max_tangential_ratio": float(sc[3]) if rolling else None,
        "contact_range": {str(a + 1): [float(row[lay["d_min"]][a]), float(row[lay["d_max"]][a])] for a in rolling},
        "max_constraint_residual": float(sc[4]),
        "max_velocity_residual": float(sc[5]),
        "contact_held": bool(sc[6] > 0.5),
        "completed": bool(completed),
        "t_end": float(sc[7]),
        "events": events,
    }
