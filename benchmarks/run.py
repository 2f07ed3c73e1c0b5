"""closedchain benchmarks: cold start as users meet it, where the compile time goes, the closed loop against
MuJoCo, plant step rates, batch throughput, a sweep of spatial runs.

Run with `make bench`. Writes benchmarks/results.json and prints a table. Nothing here is asserted: the
numbers describe this machine (see "machine" in the JSON). Cold numbers run the installed `closedchain` command
in a fresh process with an empty numba cache (a fresh XDG_CACHE_HOME), as a new user meets it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import mujoco
import numba
import numpy as np

from closedchain import compile_scenario, load_scenario
from closedchain.scenario import ScenarioError
from closedchain._jit import planned_steps
from closedchain.batch import default_threads, run_batch
from closedchain.integrator import rk4_hold, rk4_steps, rk4_workspace
from closedchain.loop import interval_records
from closedchain.monitor import MAX_RES_POS, end_run
from closedchain.plants.mjcf import export_mjcf
from closedchain.sim import make_problem
from closedchain.spatial import chain as spatial_chain
from closedchain.spatial import dynamics as spatial_dynamics
from closedchain.spatial.mjcf import chain_mjcf, nu_to_qvel, qvel_to_nu

HERE = Path(__file__).parent
SAME_STEP = ["mujoco.substeps=1", "mujoco.weld_solref=[0.002, 1.0]"]
"""MuJoCo stepped at our plant step h (the default is 10 substeps), with a weld time constant RK4 can follow at
1 ms: the speed and accuracy comparisons step both engines over the same steps."""
PASSIVE_WELD = ["controller.type='zero_torque'", "trajectory.type='hold'", "simulation.duration=1.0", *SAME_STEP]


def _best(fn, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _best_of_each(fns: dict, repeats: int) -> dict:
    """The best time [s] of each callable over ``repeats`` rounds, the callables taking turns in every round (on a
    shared machine, load that comes and goes then weighs on all of them alike)."""
    best = dict.fromkeys(fns, np.inf)
    for _ in range(repeats):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            best[key] = min(best[key], time.perf_counter() - t0)
    return best


def plant_step_rate(name: str, n: int = 20000) -> dict:
    """Bare RK4 steps (4 KKT solves each) and steps with the per-step records, single core."""
    system = compile_scenario(load_scenario(name))
    m = system.model
    tau = np.zeros(m.nq)
    z, zd = system.z0.copy(), system.zd0.copy()
    ws = rk4_workspace(m)
    rk4_steps(m, z, zd, tau, 1e-3, 10, ws)  # compile / load

    def bare():
        z[:], zd[:] = system.z0, system.zd0
        rk4_steps(m, z, zd, tau, 1e-3, n, ws)

    rec = interval_records(m, n)

    def recorded():
        z[:], zd[:] = system.z0, system.zd0
        rk4_hold(m, z, zd, tau, 1e-3, n, ws, rec.z, rec.zd, rec.lam, rec.res, rec.f_int, rec.contact, rec.cond)

    recorded()
    return {"scenario": name, "bare_steps_per_s": n / _best(bare), "recorded_steps_per_s": n / _best(recorded)}


_COMPILE_PROFILE = """
import json, time, collections
from numba.core import event

class Listener(event.Listener):
    def __init__(self):
        self.stack, self.self_s = [], collections.defaultdict(float)
    def on_start(self, ev):
        f = ev.data["dispatcher"].py_func
        self.stack.append([f.__module__ + "." + f.__qualname__.replace(".<locals>", ""), time.perf_counter(), 0.0])
    def on_end(self, ev):
        name, t0, child = self.stack.pop()
        dt = time.perf_counter() - t0
        self.self_s[name] += dt - child
        if self.stack:
            self.stack[-1][2] += dt

lis = Listener()
event.register("numba:compile", lis)
t0 = time.perf_counter()
from closedchain import compile_scenario, load_scenario, run_system
from closedchain._jit import planned_steps
from closedchain.batch import default_threads, run_batch
t1 = time.perf_counter()
system = compile_scenario(load_scenario("paper"))
t2 = time.perf_counter()
run_system(system)
t3 = time.perf_counter()
run_batch([system])
t4 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "compile_scenario_s": t2 - t1, "first_run_s": t3 - t2,
                  "first_batch_s": t4 - t3, "kernels_self_s": dict(lis.self_s)}))
"""


def _fresh_env(cache_home: str) -> dict:
    env = dict(os.environ, XDG_CACHE_HOME=cache_home)
    env.pop("NUMBA_CACHE_DIR", None)  # the package keys its own cache folder on its sources
    return env


def compile_profile() -> dict:
    """Where the cold compile time goes: numba's compile time per kernel (self time, callees apart) for
    compile_scenario("paper"), its first run and its first batch, in a fresh process with an empty cache."""
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _COMPILE_PROFILE], env=_fresh_env(cache), capture_output=True,
                             text=True, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    kernels = sorted(data.pop("kernels_self_s").items(), key=lambda kv: -kv[1])
    data["compile_total_s"] = sum(v for _, v in kernels)
    data["kernels_self_s"] = {k: round(v, 3) for k, v in kernels}
    return data


def _cli(args: list[str], env: dict, cwd: str) -> float:
    exe = Path(sys.executable).parent / "closedchain"
    t0 = time.perf_counter()
    subprocess.run([str(exe), *args], env=env, cwd=cwd, check=True, capture_output=True)
    return time.perf_counter() - t0


def cold_start() -> dict:
    """The README's commands as a new user meets them: fresh process, empty numba cache, then warm."""
    out = {}
    sweep = ["sweep", "paper-half-model", "--vary", "object.mass=uniform(0.2,0.5)", "--n", "100", "--out", "sweep",
             "-q"]
    reproduce = ["reproduce", "paper", "--no-mujoco", "--out", "paper", "-q"]
    with tempfile.TemporaryDirectory() as folder:
        for key, args in (("run_paper", ["run", "paper", "--out", "run", "-q"]), ("first_sweep_100_runs", sweep),
                          ("reproduce_paper_no_mujoco", reproduce)):
            with tempfile.TemporaryDirectory() as cache:
                env = _fresh_env(cache)
                out[f"{key}_cold_s"] = _cli(args, env, folder)
                shutil.rmtree(Path(folder) / args[args.index("--out") + 1], ignore_errors=True)
                out[f"{key}_warm_s"] = _cli(args, env, folder)
    return out


def cold_make_test() -> dict:
    """The whole test suite with an empty numba cache, as `make test` runs it after installing (`-n auto`)."""
    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-n", "auto", "-p", "no:cacheprovider"],
                              env=_fresh_env(cache),
                              cwd=HERE.parent, capture_output=True, text=True)
        wall = time.perf_counter() - t0
    return {"pytest_cold_s": wall, "passed": done.returncode == 0,
            "summary": done.stdout.strip().splitlines()[-1] if done.stdout.strip() else ""}


def loop_against_mujoco(duration: float = 20.0) -> dict:
    """The whole closed loop as `closedchain run weld-two-arm` runs it (controller, per-step records, events) over
    20 s, against MuJoCo's bare RK4 mj_step(nstep) on the exported model over the same steps, in one process;
    and the cost of one paper control interval (10 RK4 steps, records, computed torque and the monitor), compiled
    (a 2 s paper run is short enough for the interpreted tier)."""
    with _compiled():
        return _loop_against_mujoco(duration)


def _loop_against_mujoco(duration: float) -> dict:
    from closedchain import run_system

    system = compile_scenario(load_scenario("weld-two-arm", [f"simulation.duration={duration}", *SAME_STEP]))
    run_system(system)  # compile / load
    ours = min(run_system(system).wall_time_s for _ in range(3))
    n = system.settings.n_steps
    model = mujoco.MjModel.from_xml_string(export_mjcf(system))
    data = mujoco.MjData(model)

    def theirs():
        data.qpos[:], data.qvel[:] = system.z0, system.zd0
        mujoco.mj_step(model, data, nstep=n)

    mj = _best(theirs, repeats=3)
    paper = compile_scenario(load_scenario("paper"))
    run_system(paper)
    interval = min(run_system(paper).wall_time_s for _ in range(5)) / paper.settings.n_ctrl
    nn = compile_scenario(load_scenario("paper-nn"))
    run_system(nn)
    nn_interval = min(run_system(nn).wall_time_s for _ in range(5)) / nn.settings.n_ctrl
    return {
        "weld_two_arm_steps": n,
        "our_loop_steps_per_s": n / ours,
        "mujoco_bare_rk4_steps_per_s": n / mj,
        "ratio_our_loop_over_mujoco_bare": (n / ours) / (n / mj),
        "paper_ct_interval_us": interval * 1e6,
        "paper_nn_interval_us": nn_interval * 1e6,
    }


def batch_throughput(sizes=(1, 100, 1000, 10000), duration: float = 0.1) -> dict:
    """Aggregate plant steps per second of batches of half-model paper runs with scattered object masses."""
    base = compile_scenario(load_scenario("paper-half-model", [f"simulation.duration={duration}"]))
    rng = np.random.default_rng(0)
    steps_per_run = base.settings.n_steps
    out = {"duration_s": duration, "steps_per_run": steps_per_run, "cores": os.cpu_count(), "by_size": {}}
    run_batch([base])  # compile / load
    for size in sizes:
        masses = rng.uniform(0.25, 0.35, size=size)
        systems = [dataclasses.replace(base, model=base.model._replace(obj_mass=float(mo))) for mo in masses]
        row = {}
        for threads in sorted({1, default_threads()}):
            wall = _best(lambda threads=threads: run_batch(systems, threads=threads), repeats=1 if size >= 1000 else 3)
            row[f"steps_per_s_{threads}_threads"] = size * steps_per_run / wall
        threads = default_threads()
        row["speedup"] = row[f"steps_per_s_{threads}_threads"] / row["steps_per_s_1_threads"]
        out["by_size"][str(size)] = row
    return out


def _object_after(system, h: float, engine: str) -> tuple[np.ndarray, float]:
    """Object position after 1 s of the passive (zero-torque, gravity on) weld scenario, and the max weld error."""
    sc = load_scenario("weld-two-arm", [*PASSIVE_WELD, f"simulation.h={h}", f"simulation.dt_ctrl={h * 10}"])
    s = compile_scenario(sc)
    n = int(round(1.0 / h))
    nq = s.model.nq
    if engine == "ours":
        z, zd = s.z0.copy(), s.zd0.copy()
        ws = rk4_workspace(s.model)
        worst = 0.0
        for _ in range(10):
            rk4_steps(s.model, z, zd, np.zeros(nq), h, n // 10, ws)
            worst = max(worst, _residual(s, z, zd))
        return z[nq : nq + 2].copy(), worst
    model = mujoco.MjModel.from_xml_string(export_mjcf(s))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = s.z0, s.zd0
    worst = 0.0
    for _ in range(n):
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.max(np.abs(data.efc_pos[: data.nefc]))) if data.nefc else 0.0)
    return data.qpos[nq : nq + 2].copy(), worst


def _residual(system, z, zd) -> float:
    """max |g| of one state: the final-state residual that the loop's end_run records [m]."""
    problem = make_problem(system.model, system.settings, system.trajectory, system.f_d, 0)
    from closedchain.loop import new_run

    run = new_run(problem, z, zd)
    end_run(problem, run.summary, run.records, 0, z.copy(), zd.copy())
    return float(run.summary.scalars[MAX_RES_POS])


def mujoco_side_by_side(n: int = 5000) -> dict:
    """MuJoCo's RK4 mj_step against our RK4 step on the exported weld-two-arm model, in one run."""
    system = compile_scenario(load_scenario("weld-two-arm", PASSIVE_WELD))
    m = system.model
    model = mujoco.MjModel.from_xml_string(export_mjcf(system))
    data = mujoco.MjData(model)
    tau = np.zeros(m.nq)
    z, zd = system.z0.copy(), system.zd0.copy()
    ws = rk4_workspace(m)
    rk4_steps(m, z, zd, tau, 1e-3, 10, ws)

    def ours():
        z[:], zd[:] = system.z0, system.zd0
        rk4_steps(m, z, zd, tau, 1e-3, n, ws)

    def theirs():
        data.qpos[:], data.qvel[:] = system.z0, system.zd0
        mujoco.mj_step(model, data, nstep=n)  # the loop in C, like ours

    ours_rate = n / _best(ours)
    mujoco_rate = n / _best(theirs)
    ref_ours, _ = _object_after(system, 1e-4, "ours")
    ref_mj, _ = _object_after(system, 1e-4, "mujoco")
    pos_ours, res_ours = _object_after(system, 1e-3, "ours")
    pos_mj, res_mj = _object_after(system, 1e-3, "mujoco")
    return {
        "model": "weld-two-arm, zero torque, gravity on, RK4 at h = 1 ms",
        "ours_steps_per_s": ours_rate,
        "mujoco_steps_per_s": mujoco_rate,
        "speed_ratio_ours_over_mujoco": ours_rate / mujoco_rate,
        "object_error_after_1s_vs_own_fine_reference_m": {
            "ours": float(np.linalg.norm(pos_ours - ref_ours)), "mujoco": float(np.linalg.norm(pos_mj - ref_mj))},
        "object_error_after_1s_vs_our_fine_reference_m": {
            "ours": float(np.linalg.norm(pos_ours - ref_ours)), "mujoco": float(np.linalg.norm(pos_mj - ref_ours))},
        "max_constraint_residual_m": {"ours": res_ours, "mujoco": res_mj},
        "mujoco_version": mujoco.__version__,
    }


def plants_agree(duration: float = 2.0) -> dict:
    """The perfect-model paper run on both plants, the whole 2 s, against the targets of docs/mujoco.md
    (the same checks as tests/test_mujoco.py on 0.5 s)."""
    from closedchain import compute_metrics, run_system

    rigid = run_system(compile_scenario(load_scenario("paper", [f"simulation.duration={duration}"])))
    mj = run_system(compile_scenario(load_scenario("paper", [f"simulation.duration={duration}",
                                                             "simulation.plant='mujoco'"])))
    a, b = compute_metrics(rigid), compute_metrics(mj)
    f12 = mj.rec.f_int[:, 0].reshape(-1, mj.settings.steps_per_ctrl).mean(axis=1) - mj.f_d[0]
    out = {
        "duration_s": duration,
        "max_abs_error_difference_m": {k: abs(b["max_abs_error"][k] - a["max_abs_error"][k]) for k in ("x", "y")},
        "max_pointwise_error_difference_m": float(np.max(np.abs(mj.e[:, :2] - rigid.e[:, :2]))),
        "max_abs_internal_force_error_N": {"rigid": a["max_abs_internal_force_error"],
                                           "mujoco": b["max_abs_internal_force_error"]},
        "max_abs_internal_force_error_interval_N": {"rigid": a["max_abs_internal_force_error_interval"],
                                                    "mujoco": b["max_abs_internal_force_error_interval"]},
        "rms_interval_force_error_mujoco_N": float(np.sqrt(np.mean(f12 ** 2))),
        "min_normal_force_N": {"rigid": a["min_normal_force"], "mujoco": b["min_normal_force"]},
        "slip_distance_mujoco_m": b["slip_distance"],
        "contact_held": {"rigid": a["contact_held"], "mujoco": b["contact_held"]},
        "mujoco_wall_time_s": mj.wall_time_s,
    }
    out["targets_met"] = bool(
        max(out["max_abs_error_difference_m"].values()) <= 0.5e-3
        and out["max_abs_internal_force_error_interval_N"]["mujoco"] <= 1.0
        and out["rms_interval_force_error_mujoco_N"] <= 0.5 and b["min_normal_force"] > 0.0
        and max(b["slip_distance"].values()) <= 1e-3 and b["contact_held"])
    return out


def controllers_against_the_paper(trials: int = 10) -> dict:
    """The targets of beating the paper under its 10 ms hold: the hold-aware law with a perfect model, and every
    learning controller on the half model after ``trials`` trials (compare-controllers, nominal variation)."""
    from closedchain import compute_metrics, run_system
    from closedchain.leaderboard import CONTROLLERS, compare_controllers

    perfect = compute_metrics(run_system(compile_scenario(load_scenario("paper-hold-aware"))))
    learners = [name for name, entry in CONTROLLERS.items() if entry.learns]
    rows = [r for r in compare_controllers("paper-half-model", learners, trials=trials)
            if r.variation in ("nominal", "noise", "delay")]
    keys = ("max_abs_error_x", "max_abs_error_y", "max_abs_internal_force_error", "min_friction_margin",
            "contact_held", "trials_to_1mm", "us_per_control_step")
    out = {"perfect_model_hold_aware_max_position_error_m": perfect["max_position_error"],
           "half_model_after_trials": trials, "half_model": {}, "half_model_noise": {}, "half_model_delay": {}}
    for row in rows:
        rec = row.record()
        part = "half_model" if row.variation == "nominal" else f"half_model_{row.variation}"
        out[part][row.controller] = {k: rec[k] for k in keys}
    best = min(out["half_model"].items(), key=lambda kv: max(kv[1]["max_abs_error_x"], kv[1]["max_abs_error_y"]))
    out["best"] = best[0]
    noisy, late = out["half_model_noise"][best[0]], out["half_model_delay"][best[0]]
    out["targets"] = {
        "perfect_model_hold_aware_le_0.2mm": perfect["max_position_error"] <= 0.2e-3,
        "half_model_le_0.3mm": max(best[1]["max_abs_error_x"], best[1]["max_abs_error_y"]) <= 0.3e-3,
        "half_model_force_le_0.1N": best[1]["max_abs_internal_force_error"] <= 0.1,
        "half_model_grasp_held": bool(best[1]["contact_held"]),
        "best_with_noise_held_and_le_1.5mm": bool(noisy["contact_held"])
        and max(noisy["max_abs_error_x"], noisy["max_abs_error_y"]) <= 1.5e-3,
        "best_with_delay_held_and_le_1.5mm": bool(late["contact_held"])
        and max(late["max_abs_error_x"], late["max_abs_error_y"]) <= 1.5e-3,
    }
    return out


def _steps(settings, state, z, zd, lam, tau, n, K, dt):
    """n calls of the controller step ``step`` (a global of each copy, see :func:`_harness`), sample k mod K."""
    for i in range(n):
        k = i % K
        step(settings, state, k, k * dt, z, zd, lam, tau)  # noqa: F821


def _harness(step):
    """A compiled copy of :func:`_steps` for one controller's compiled step."""
    return numba.njit(types.FunctionType(_steps.__code__, {**globals(), "step": step}, "steps"))


def controller_steps(n: int = 20000) -> dict:
    """Each controller's compiled step alone [us per call], on paper-half-model with the hold-aware law (the
    costlier form), at the start state with the force sensor's reading of the start: the target is <= 10 us."""
    from closedchain.control.registry import CONTROLLERS, build_controller
    from closedchain.dynamics import forward_dynamics

    out = {}
    for kind in CONTROLLERS:
        if kind == "zero_torque":
            continue
        for hold in ("sample", "midpoint"):
            system = compile_scenario(load_scenario("paper-half-model", [f"controller.type={kind!r}",
                                                                         f"controller.hold={hold!r}"]))
            try:
                ctrl = build_controller(system)
            except ScenarioError:  # a form the controller does not have (adaptive: the sample form only)
                continue
            z, zd = system.z0.copy(), system.zd0.copy()
            lam = forward_dynamics(system.model, z, zd, np.zeros(system.model.nq))[1]
            tau = np.zeros(system.model.nq)
            K, dt = system.settings.n_ctrl, system.settings.dt_ctrl
            run = _harness(ctrl.step_kernel)
            run(ctrl.settings, ctrl.init(), z, zd, lam, tau, 10, K, dt)  # compile
            state = ctrl.init()
            seconds = _best(lambda: run(ctrl.settings, state, z, zd, lam, tau, n, K, dt), repeats=3)
            out[f"{kind}/{hold}"] = seconds / n * 1e6
    return {"us_per_step": out, "target_us": 10.0,
            "met": {key: us <= 10.0 for key, us in out.items()}}


def _two_cc6_chain():
    """Two cc6 arms 0.8 m apart, facing each other, welded to a 1.5 kg box with products of inertia, and a
    configuration that closes the chain (the arrangement of tests/test_spatial_chain.py)."""
    import math
    from dataclasses import replace

    from closedchain.spatial import build_arms, frames_at, load_urdf, robots

    ch = spatial_chain
    c, s = math.cos(math.pi), math.sin(math.pi)
    urdf = robots.path("cc6")
    left = replace(load_urdf(urdf, "base_link", "tool0"), name="left", base_position=[-0.4, 0.0, 0.0])
    right = replace(load_urdf(urdf, "base_link", "tool0"), name="right", base_position=[0.4, 0.0, 0.0],
                    base_rotation=[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    arms = build_arms([left, right])
    q = np.r_[-0.35, 0.6, 1.2, -0.3, 0.2, 0.1, -0.35, 0.55, 1.25, 0.2, -0.3, 0.4]
    f = frames_at(arms, q)
    p_WO = 0.5 * (f.p_WG[0] + f.p_WG[1]) + np.array([0.01, -0.02, 0.03])
    t = 0.3
    R_WO = np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0], [0.0, 0.0, 1.0]]) @ f.R_WG[0]
    inertia = [[0.012, 0.001, -0.002], [0.001, 0.031, 0.0015], [-0.002, 0.0015, 0.036]]
    grasps = [ch.GraspSpec(rotation=R_WO.T @ f.R_WG[a], position=R_WO.T @ (f.p_WG[a] - p_WO)) for a in range(2)]
    chain = ch.build_chain(arms, ch.ObjectSpec(mass=1.5, inertia=inertia), grasps)
    x, nu = ch.projected(chain, np.r_[q, p_WO, ch.quaternion_of(R_WO)], np.zeros(chain.nv))
    return chain, x, nu


@numba.njit
def _spatial_run(chain, x, nu, tau, h, n, project, ws, track):
    """n RK4 steps (projected after each one if ``project``); max |g| over the steps, position and rotation rows,
    when ``track`` (one more evaluation of the terms per step)."""
    res_pos, res_rot = 0.0, 0.0
    for _ in range(n):
        spatial_chain.rk4_step(chain, x, nu, tau, h, ws)
        if project:
            spatial_chain.project_state(chain, x, nu, 5, 1e-12, ws)
        if track:
            spatial_chain.chain_terms(chain, x, nu, ws)
            for r in range(chain.nc):
                if r % 6 < 3:
                    res_rot = max(res_rot, abs(ws.g[r]))
                else:
                    res_pos = max(res_pos, abs(ws.g[r]))
    return res_pos, res_rot


@numba.njit(_nrt=False)  # as the library's kernels: counting references to every array of ws costs ~0.5 us a call
def _spatial_stages(chain, x, nu, tau, n, ws, nudot, lam, stage):
    """n evaluations of one stage of kkt_accel: 0 the arms' kinematics and dynamics (arm_terms), 1 all the terms,
    2 the terms and the factorisation, 3 the whole kkt_accel; 4: the weld correction that ends a step
    (correct_welds)."""
    arms = chain.arms
    for _ in range(n):
        if stage == 0:
            spatial_dynamics.arm_terms(arms, x[: chain.nq], nu[: chain.nq], ws.frames, ws.work, ws.M, ws.h, ws.J,
                                       ws.jdqd)
        elif stage == 1:
            spatial_chain.chain_terms(chain, x, nu, ws)
        elif stage == 2:
            spatial_chain.chain_terms(chain, x, nu, ws)
            spatial_chain.kkt_factor(chain, ws)
        elif stage == 3:
            spatial_chain.kkt_accel(chain, x, nu, tau, ws, nudot, lam)
        else:  # the weld correction that ends a step, at x (the factors of the last kkt_accel in ws), x kept
            for i in range(chain.nx):
                ws.xt[i] = x[i]
            spatial_chain.correct_welds(chain, ws.xt, ws)


def spatial_step_against_mujoco(n: int = 20000, repeats: int = 7) -> dict:
    """:func:`_spatial_step_against_mujoco` with every kernel compiled (:func:`_compiled`): one round's 20,000 steps
    interpreted took minutes."""
    with _compiled():
        return _spatial_step_against_mujoco(n, repeats)


@contextlib.contextmanager
def _compiled():
    """Every kernel and loop compiled: called from Python, one not yet compiled in this process would otherwise run
    its first calls interpreted (the two tiers of closedchain._jit), and a short warm-up run would leave the timed
    runs to compile or to run as Python."""
    previous = os.environ.get("CLOSEDCHAIN_EXECUTION")
    os.environ["CLOSEDCHAIN_EXECUTION"] = "compiled"
    try:
        yield
    finally:
        if previous is None:
            del os.environ["CLOSEDCHAIN_EXECUTION"]
        else:
            os.environ["CLOSEDCHAIN_EXECUTION"] = previous


def _spatial_step_against_mujoco(n: int, repeats: int) -> dict:
    """Two cc6 arms and a box falling from rest for 20 s under gravity (zero torque): our RK4 step at 1 ms (a
    compiled loop of rk4_step) with the chain's defaults (Baumgarte and the weld correction after every step,
    ``simulation.weld_correction``), with Baumgarte only, and projected after every step, against MuJoCo's RK4
    mj_step(nstep) on the exported model at the same step, in one process, taking turns ``repeats`` times; each
    one's weld residual over the run; and where our step's time goes (per kkt_accel, four of which make a step,
    and the correction)."""
    from closedchain.spatial.scenario import SpatialSimulation

    ch = spatial_chain
    chain, x0, nu0 = _two_cc6_chain()
    defaults = SpatialSimulation()
    chain = chain._replace(baumgarte=defaults.baumgarte, weld_correction=defaults.weld_correction)
    baumgarte_only = chain._replace(weld_correction=False)
    h = 1e-3
    tau = np.zeros(chain.nq)
    ws = ch.chain_workspace(chain)
    x, nu = x0.copy(), nu0.copy()
    _spatial_run(chain, x, nu, tau, h, 2, True, ws, True)  # compile / load
    _spatial_run(baumgarte_only, x, nu, tau, h, 2, True, ws, True)
    ch.rk4_steps(chain, x, nu, tau, h, 2, ws)
    ch.rk4_steps(baumgarte_only, x, nu, tau, h, 2, ws)
    ch.rk4_step(chain, x, nu, tau, h, ws)

    def ours(c, project: bool):
        def run():
            x[:], nu[:] = x0, nu0
            if project:
                _spatial_run(c, x, nu, tau, h, n, True, ws, False)
            else:
                ch.rk4_steps(c, x, nu, tau, h, n, ws)
        return run

    def python_loop():
        x[:], nu[:] = x0, nu0
        for _ in range(n):
            ch.rk4_step(chain, x, nu, tau, h, ws)

    solref, solimp = (2 * h, 1.0), (0.9999, 0.9999, 0.001)  # the shortest weld time constant RK4 follows at h
    model = mujoco.MjModel.from_xml_string(chain_mjcf(chain, x0, timestep=h, solref=solref, solimp=solimp))
    data = mujoco.MjData(model)

    def theirs():
        data.qpos[:], data.qvel[:] = x0, nu_to_qvel(chain, x0, nu0)
        mujoco.mj_step(model, data, nstep=n)

    fns = {"ours": ours(chain, False), "mujoco": theirs, "ours_baumgarte_only": ours(baumgarte_only, False),
           "ours_projected": ours(baumgarte_only, True)}
    rounds = []  # each round runs every engine once, back to back: its ratio sees about the same machine load
    for _ in range(repeats):
        times = {}
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[key] = time.perf_counter() - t0
        rounds.append(times)
    rates = {key: n / min(r[key] for r in rounds) for key in fns}
    ratios = sorted(r["mujoco"] / r["ours"] for r in rounds)
    rates["ours_python_loop"] = n / _best(python_loop, repeats=2)
    residual = {}
    for key, c, project in (("ours", chain, False), ("ours_baumgarte_only", baumgarte_only, False),
                            ("ours_projected", baumgarte_only, True)):
        x[:], nu[:] = x0, nu0
        residual[key] = _spatial_run(c, x, nu, tau, h, n, project, ws, True)
    data.qpos[:], data.qvel[:] = x0, nu_to_qvel(chain, x0, nu0)
    mj_pos, mj_rot = 0.0, 0.0
    for _ in range(n):
        mujoco.mj_step(model, data)
        xm = data.qpos.copy()
        g = ch.chain_terms_at(chain, xm, qvel_to_nu(chain, xm, data.qvel)).g.reshape(-1, 6)
        mj_rot, mj_pos = max(mj_rot, float(np.max(np.abs(g[:, :3])))), max(mj_pos, float(np.max(np.abs(g[:, 3:]))))
    nudot, lam = np.zeros(chain.nv), np.zeros(chain.nc)
    for k in range(5):
        _spatial_stages(chain, x0, nu0, tau, 2, ws, nudot, lam, k)
    stage = _best_of_each({k: lambda k=k: _spatial_stages(chain, x0, nu0, tau, 1000, ws, nudot, lam, k)
                           for k in range(5)}, repeats=30)
    stage = [stage[k] / 1000 for k in range(5)]
    return {
        "model": "two cc6 arms (12 joints) welded to a 1.5 kg box, passive fall from rest under gravity, RK4 at "
                 f"h = {h * 1e3:g} ms, {n} steps",
        "settings": {"baumgarte_per_s": chain.baumgarte, "weld_correction": chain.weld_correction,
                     "from": "closedchain.spatial.scenario.SpatialSimulation defaults"},
        "ours_steps_per_s": rates["ours"],
        "ours_baumgarte_only_steps_per_s": rates["ours_baumgarte_only"],
        "ours_projected_steps_per_s": rates["ours_projected"],
        "ours_python_loop_steps_per_s": rates["ours_python_loop"],
        "mujoco_steps_per_s": rates["mujoco"],
        "ratio_ours_over_mujoco": rates["ours"] / rates["mujoco"],
        "ratio_ours_over_mujoco_per_round": {"min": ratios[0], "median": ratios[len(ratios) // 2],
                                             "max": ratios[-1], "rounds": len(ratios)},
        "ratio_ours_baumgarte_only_over_mujoco": rates["ours_baumgarte_only"] / rates["mujoco"],
        "ratio_ours_projected_over_mujoco": rates["ours_projected"] / rates["mujoco"],
        "max_weld_residual_position_m": {**{k: v[0] for k, v in residual.items()}, "mujoco": mj_pos},
        "max_weld_residual_rotation": {**{k: v[1] for k, v in residual.items()}, "mujoco": mj_rot},
        "mujoco_settings": f"timestep {h} s, weld solref {solref}, solimp {solimp}, diagexact, RK4, contacts off",
        "us_per_kkt_accel": {"arms_kinematics_and_dynamics": stage[0] * 1e6,
                             "object_and_weld_terms": (stage[1] - stage[0]) * 1e6,
                             "kkt_factor": (stage[2] - stage[1]) * 1e6, "kkt_solve": (stage[3] - stage[2]) * 1e6,
                             "total": stage[3] * 1e6},
        "us_per_weld_correction": stage[4] * 1e6,
        "load_average_1min": os.getloadavg()[0],
        "targets": {"ours_ge_2x_mujoco": rates["ours"] >= 2 * rates["mujoco"],
                    "ours_residual_le_1e-9_m": residual["ours"][0] <= 1e-9,
                    "projected_ge_2x_mujoco": rates["ours_projected"] >= 2 * rates["mujoco"],
                    "projected_residual_le_1e-9_m": residual["ours_projected"][0] <= 1e-9},
        "mujoco_version": mujoco.__version__,
    }


def spatial_sweep(runs: int = 1000, duration: float = 2.0, threads: int = 2) -> dict:
    """A sweep of ``runs`` spatial-two-arm runs of ``duration`` s (object.mass uniform(1, 2), controller.est_scale
    uniform(0.5, 1)), after compilation: the batch alone on ``threads`` threads (the compiled loop, running metrics
    only), and the whole sweep as `closedchain sweep` runs it (compiling each run's scenario, the batch on the
    default threads, runs.csv, summary and figures), on the same values."""
    from closedchain.sweep import parse_vary, run_sweep, run_table

    def scenario(values: dict) -> list[str]:
        return base + [f"{key}={json.dumps(value)}" for key, value in values.items()]

    varies = [parse_vary("object.mass=uniform(1, 2)"), parse_vary("controller.est_scale=uniform(0.5, 1)")]
    base = [f"simulation.duration={duration}"]
    table = run_table(varies, runs, seed=0)
    warm = [compile_scenario(load_scenario("spatial-two-arm", scenario(v))) for v in table[:2]]
    with planned_steps(runs * warm[0].settings.n_steps):  # the work is large: compile the loop, not interpret it
        run_batch(warm, threads=threads)  # compile / load the loop
    load = os.getloadavg()[0]  # other work on the machine takes cores from the threads
    t0 = time.perf_counter()
    systems = [compile_scenario(load_scenario("spatial-two-arm", scenario(v))) for v in table]
    t1 = time.perf_counter()
    metrics = run_batch(systems, threads=threads)
    t2 = time.perf_counter()
    steps = runs * systems[0].settings.n_steps
    ran = [0.0]

    def progress(done: int, total: int, rate: float) -> None:
        ran[0] = time.perf_counter()  # when the last chunk of runs is on disk; then the tables and figures

    with tempfile.TemporaryDirectory() as folder:
        t3 = time.perf_counter()
        summary = run_sweep("spatial-two-arm", varies, Path(folder) / "sweep", n=runs, seed=0, overrides=base,
                            progress=progress)
        t4 = time.perf_counter()
    load_after = os.getloadavg()[0]
    return {"runs": runs, "duration_s": duration, "steps_per_run": systems[0].settings.n_steps, "cores": os.cpu_count(),
            "batch_threads": threads, "sweep_threads": default_threads(), "load_average_1min_before": load,
            "compile_scenarios_s": t1 - t0, "batch_s": t2 - t1, "batch_steps_per_s": steps / (t2 - t1),
            "batch_runs_per_s": runs / (t2 - t1), "sweep_s": t4 - t3, "sweep_runs_per_s": runs / (t4 - t3),
            "sweep_running_s": ran[0] - t3, "sweep_tables_and_figures_s": t4 - ran[0],
            "load_average_1min_after": load_after,
            "target_s": 60.0, "target_met": bool(t4 - t3 < 60.0),
            "grasp_kept_rate": summary.get("grasp_kept_rate"),
            "max_position_error_p50_m": summary.get("max_position_error_percentiles", {}).get("p50"),
            "max_position_error_max_m": max(m["max_position_error"] for m in metrics)}


def main() -> None:
    results = {
        "machine": {"date": time.strftime("%Y-%m-%d"), "cpus": os.cpu_count(), "python": platform.python_version(),
                    "numpy": np.__version__,
                    "numba": numba.__version__, "processor": platform.processor() or platform.machine()},
        "cold_start": cold_start(),
        "compile_profile": compile_profile(),
        "loop_against_mujoco": loop_against_mujoco(),
        "plant_step": [plant_step_rate("paper"), plant_step_rate("weld-two-arm")],
        "batch": batch_throughput(),
        "mujoco": mujoco_side_by_side(),
        "plants_agree": plants_agree(),
        "controllers": controllers_against_the_paper(),
        "controller_steps": controller_steps(),
        "spatial_step_against_mujoco": spatial_step_against_mujoco(),
        "spatial_sweep": spatial_sweep(),
    }
    if "--no-tests" not in sys.argv:
        results["cold_make_test"] = cold_make_test()
    (HERE / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(table(results))


def table(r: dict) -> str:
    lines = ["benchmark                                             value"]
    for p in r["plant_step"]:
        lines.append(f"plant RK4 step, {p['scenario']:<14} bare           {p['bare_steps_per_s']:>12,.0f} steps/s")
        lines.append(f"plant RK4 step, {p['scenario']:<14} with records   {p['recorded_steps_per_s']:>12,.0f} steps/s")
    for size, row in r["batch"]["by_size"].items():
        keys = [k for k in row if k.startswith("steps_per_s")]
        rates = ", ".join(f"{k.split('_')[3]} thr {row[k]:,.0f}" for k in keys)
        lines.append(f"batch of {size:>5}: {rates} steps/s, speed-up {row['speedup']:.2f}")
    mj = r["mujoco"]
    lines.append(f"weld-two-arm: ours {mj['ours_steps_per_s']:,.0f} vs MuJoCo {mj['mujoco_steps_per_s']:,.0f} steps/s "
                 f"(ratio {mj['speed_ratio_ours_over_mujoco']:.2f})")
    err = mj["object_error_after_1s_vs_own_fine_reference_m"]
    res = mj["max_constraint_residual_m"]
    lines.append(f"  object error after 1 s: ours {err['ours']:.2e} m, MuJoCo {err['mujoco']:.2e} m; "
                 f"constraint residual: ours {res['ours']:.1e} m, MuJoCo {res['mujoco']:.1e} m")
    pa = r["plants_agree"]
    lines.append(f"paper perfect model, 2 s, MuJoCo against ours: max |e| within "
                 f"{max(pa['max_abs_error_difference_m'].values()) * 1e3:.3f} mm, F12 interval "
                 f"{pa['max_abs_internal_force_error_interval_N']['mujoco']:.3f} N, slip "
                 f"{max(pa['slip_distance_mujoco_m'].values()) * 1e3:.2f} mm, targets met: {pa['targets_met']}")
    co = r["controllers"]
    best = co["half_model"][co["best"]]
    lines.append(f"beyond the paper: hold-aware CT, perfect model {co['perfect_model_hold_aware_max_position_error_m'] * 1e3:.3f} mm; "
                 f"half model, best after {co['half_model_after_trials']} trials: {co['best']} "
                 f"{max(best['max_abs_error_x'], best['max_abs_error_y']) * 1e3:.3f} mm, "
                 f"{best['max_abs_internal_force_error']:.3f} N")
    steps = ", ".join(f"{k} {v:.1f}" for k, v in r["controller_steps"]["us_per_step"].items())
    lines.append(f"controller step alone [us]: {steps}")
    cs = r["cold_start"]
    for key in ("run_paper", "first_sweep_100_runs", "reproduce_paper_no_mujoco"):
        lines.append(f"{key:<28} empty numba cache {cs[key + '_cold_s']:6.1f} s, warm {cs[key + '_warm_s']:5.1f} s")
    cp = r["compile_profile"]
    top = ", ".join(f"{k.split('.')[-1]} {v:.1f}" for k, v in list(cp["kernels_self_s"].items())[:6])
    lines.append(f"compile time {cp['compile_total_s']:.1f} s in all; largest (s): {top}")
    lo = r["loop_against_mujoco"]
    lines.append(f"closed loop weld-two-arm 20 s: {lo['our_loop_steps_per_s']:,.0f} steps/s against MuJoCo bare RK4 "
                 f"{lo['mujoco_bare_rk4_steps_per_s']:,.0f} ({lo['ratio_our_loop_over_mujoco_bare']:.2f} x)")
    lines.append(f"paper control interval: {lo['paper_ct_interval_us']:.1f} us (CT), {lo['paper_nn_interval_us']:.1f} us (CT + NN)")
    if "spatial_step_against_mujoco" in r:
        sp = r["spatial_step_against_mujoco"]
        res = sp["max_weld_residual_position_m"]
        lines.append(f"spatial two cc6 + box, RK4 1 ms: ours {sp['ours_steps_per_s']:,.0f} steps/s (max |g| "
                     f"{res['ours']:.1e} m), projected {sp['ours_projected_steps_per_s']:,.0f} ({res['ours_projected']:.1e} m), "
                     f"MuJoCo {sp['mujoco_steps_per_s']:,.0f} ({res['mujoco']:.1e} m): "
                     f"{sp['ratio_ours_over_mujoco']:.2f} x, projected {sp['ratio_ours_projected_over_mujoco']:.2f} x")
    if "spatial_sweep" in r:
        ss = r["spatial_sweep"]
        lines.append(f"spatial sweep, {ss['runs']} runs of {ss['duration_s']:g} s spatial-two-arm: batch on "
                     f"{ss['batch_threads']} threads {ss['batch_s']:.1f} s ({ss['batch_steps_per_s']:,.0f} steps/s), "
                     f"whole sweep {ss['sweep_s']:.1f} s on {ss['sweep_threads']} (target {ss['target_s']:.0f} s)")
    if "cold_make_test" in r:
        mt = r["cold_make_test"]
        lines.append(f"test suite, empty numba cache: {mt['pytest_cold_s']:.0f} s ({mt['summary']})")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
