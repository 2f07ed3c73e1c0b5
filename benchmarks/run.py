"""closedchain benchmarks: plant step rate, the paper run, batch throughput, and MuJoCo side by side.

Run with `make bench`. Writes benchmarks/results.json and prints a table. Nothing here is asserted: the
numbers describe this machine (see "machine" in the JSON).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import numba
import numpy as np

from closedchain import compile_scenario, load_scenario
from closedchain.batch import run_batch
from closedchain.integrator import rk4_hold, rk4_steps
from closedchain.mjcf import export_mjcf
from closedchain.plant import Records

HERE = Path(__file__).parent
PASSIVE_WELD = ["controller.type='zero_torque'", "trajectory.type='hold'", "simulation.duration=1.0"]


def _best(fn, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def plant_step_rate(name: str, n: int = 20000) -> dict:
    """Bare RK4 steps (4 KKT solves each) and steps with the per-step records, single core."""
    system = compile_scenario(load_scenario(name))
    m = system.model
    tau = np.zeros(m.nq)
    z, zd = system.z0.copy(), system.zd0.copy()
    rk4_steps(m, z, zd, tau, 1e-3, 10)  # compile / load

    def bare():
        z[:], zd[:] = system.z0, system.zd0
        rk4_steps(m, z, zd, tau, 1e-3, n)

    rec = Records.allocate(m, n)

    def recorded():
        z[:], zd[:] = system.z0, system.zd0
        rk4_hold(m, z, zd, tau, 1e-3, n, rec.z[:n], rec.zd[:n], rec.lam, rec.res[:n], rec.f_int, rec.contact, rec.cond)

    recorded()
    return {"scenario": name, "bare_steps_per_s": n / _best(bare), "recorded_steps_per_s": n / _best(recorded)}


_FIRST_RUN = """
import time, json
t0 = time.perf_counter()
from closedchain import compile_scenario, load_scenario, run_system
t1 = time.perf_counter()
system = compile_scenario(load_scenario("paper-nn"))
run_system(system)
t2 = time.perf_counter()
run_system(system)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_run_s": t2 - t1, "second_run_s": t3 - t2}))
"""


def _fresh_process(code: str, cache_dir: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def paper_run() -> dict:
    """The paper run (2 s, CT + NN): compile time apart from run time."""
    with tempfile.TemporaryDirectory() as cache:
        cold = _fresh_process(_FIRST_RUN, cache)
        warm = _fresh_process(_FIRST_RUN, cache)
    return {
        "run_s": cold["second_run_s"],
        "compile_s": cold["first_run_s"] - cold["second_run_s"],
        "first_run_with_warm_cache_s": warm["first_run_s"],
        "import_s": warm["import_s"],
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
        for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
            numba.set_num_threads(threads)
            wall = _best(lambda: run_batch(systems), repeats=1 if size >= 1000 else 3)
            row[f"steps_per_s_{threads}_threads"] = size * steps_per_run / wall
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        threads = numba.config.NUMBA_NUM_THREADS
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
        worst = 0.0
        from closedchain.sim import _final_residual

        for _ in range(10):
            rk4_steps(s.model, z, zd, np.zeros(nq), h, n // 10)
            worst = max(worst, _final_residual(s.model, z, zd)[0])
        return z[nq : nq + 2].copy(), worst
    model = mujoco.MjModel.from_xml_string(export_mjcf(s))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = s.z0, s.zd0
    worst = 0.0
    for _ in range(n):
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.max(np.abs(data.efc_pos[: data.nefc]))) if data.nefc else 0.0)
    return data.qpos[nq : nq + 2].copy(), worst


def mujoco_side_by_side(n: int = 5000) -> dict:
    """MuJoCo's RK4 mj_step against our RK4 step on the exported weld-two-arm model, in one run."""
    system = compile_scenario(load_scenario("weld-two-arm", PASSIVE_WELD))
    m = system.model
    model = mujoco.MjModel.from_xml_string(export_mjcf(system))
    data = mujoco.MjData(model)
    tau = np.zeros(m.nq)
    z, zd = system.z0.copy(), system.zd0.copy()
    rk4_steps(m, z, zd, tau, 1e-3, 10)

    def ours():
        z[:], zd[:] = system.z0, system.zd0
        rk4_steps(m, z, zd, tau, 1e-3, n)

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


def reproduce_wall() -> dict:
    """`closedchain reproduce paper --no-mujoco` (3 runs + 10 NN trials, files and figures) in a fresh process."""
    exe = Path(sys.executable).parent / "closedchain"
    out = {}
    with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as folder:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty_numba_cache_s", "warm_numba_cache_s"):
            t0 = time.perf_counter()
            subprocess.run([str(exe), "reproduce", "paper", "--no-mujoco", "--out", f"{folder}/paper", "-q"], env=env,
                           check=True, capture_output=True)
            out[label] = time.perf_counter() - t0
    return out


def main() -> None:
    results = {
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__,
                    "numba": numba.__version__, "processor": platform.processor() or platform.machine()},
        "plant_step": [plant_step_rate("paper"), plant_step_rate("weld-two-arm")],
        "paper_run": paper_run(),
        "batch": batch_throughput(),
        "mujoco": mujoco_side_by_side(),
        "reproduce": reproduce_wall(),
    }
    (HERE / "results.json").write_text(json.dumps(results, indent=2) + "\n")
    print(table(results))


def table(r: dict) -> str:
    lines = ["benchmark                                             value"]
    for p in r["plant_step"]:
        lines.append(f"plant RK4 step, {p['scenario']:<14} bare           {p['bare_steps_per_s']:>12,.0f} steps/s")
        lines.append(f"plant RK4 step, {p['scenario']:<14} with records   {p['recorded_steps_per_s']:>12,.0f} steps/s")
    pr = r["paper_run"]
    lines.append(f"paper run 2 s CT+NN: run {pr['run_s']:.3f} s, compile {pr['compile_s']:.1f} s, "
                 f"first run with warm cache {pr['first_run_with_warm_cache_s']:.2f} s")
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
    rp = r["reproduce"]
    lines.append(f"reproduce paper --no-mujoco: {rp['empty_numba_cache_s']:.1f} s with an empty numba cache, "
                 f"{rp['warm_numba_cache_s']:.1f} s with a warm one")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
