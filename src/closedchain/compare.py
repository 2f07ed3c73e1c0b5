"""Our plant against MuJoCo on the same scenario: open-loop replay of one torque history on both, and
closed-loop runs on both, with a table of differences over time and an overlay figure."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .plants.mjcf import export_mjcf
from .model import ROLLING
from .output import csv_cell, staged_folder, write_run
from .scenario import System, compile_scenario, load_scenario
from .metrics import compute_metrics
from .sim import SimResult, replay, run_system


@dataclass
class PlantComparison:
    """Runs of one scenario on both plants.

    Attributes:
        rigid: closed loop on our plant; mujoco_replay: the rigid run's torques replayed open loop on MuJoCo;
        mujoco: closed loop on MuJoCo (same controller, same control rate).
    """

    rigid: SimResult
    mujoco_replay: SimResult
    mujoco: SimResult


def compare_plants(scenario: str, overrides: list[str] | None = None) -> tuple[PlantComparison, dict[str, System]]:
    """Run the comparison; returns the runs and the two compiled systems (keys "rigid", "mujoco")."""
    sets = list(overrides or [])
    systems = {
        "rigid": compile_scenario(load_scenario(scenario, [*sets, "simulation.plant='rigid'"])),
        "mujoco": compile_scenario(load_scenario(scenario, [*sets, "simulation.plant='mujoco'"])),
    }
    rigid = run_system(systems["rigid"])
    opened = replay(systems["mujoco"], rigid.tau_history)
    closed = run_system(systems["mujoco"])
    return PlantComparison(rigid, opened, closed), systems


def _pose_difference(a: SimResult, b: SimResult) -> np.ndarray:
    n = min(a.rec.z.shape[0], b.rec.z.shape[0])
    nq = a.model.nq
    diff = b.rec.z[:n, nq : nq + 3] - a.rec.z[:n, nq : nq + 3]
    return np.column_stack([np.hypot(diff[:, 0], diff[:, 1]), np.abs(diff[:, 2])])


def _force_difference(a: SimResult, b: SimResult) -> np.ndarray:
    n = min(a.rec.lam.shape[0], b.rec.lam.shape[0])
    return np.max(np.abs(b.rec.lam[:n] - a.rec.lam[:n]), axis=1)


def summarize(cmp: PlantComparison, times: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0, 2.0)) -> dict:
    """Differences of MuJoCo against our plant: object position [m] and angle [rad] at given times, largest
    contact-force difference [N], slip and contact loss seen in MuJoCo, and our plant's friction check against
    MuJoCo's slip (:func:`friction_prediction`)."""
    m = cmp.rigid.model
    h = cmp.rigid.settings.h
    out: dict = {"times": [], "open_loop": {}, "closed_loop": {}}
    for key, other in (("open_loop", cmp.mujoco_replay), ("closed_loop", cmp.mujoco)):
        pose = _pose_difference(cmp.rigid, other)
        force = _force_difference(cmp.rigid, other)
        rows = []
        for t in times:
            j = int(round(t / h))
            if j < pose.shape[0]:
                rows.append({"t": t, "position": float(pose[j, 0]), "angle": float(pose[j, 1])})
        rolling = [a for a in range(m.n_arms) if m.grasp_type[a] == ROLLING]
        slip = other.rec.slip[:, rolling] if rolling else np.zeros((0, 0))
        events = [ev.as_dict() for ev in other.events]
        out[key] = {
            "pose_difference": rows,
            "max_position_difference": float(pose[:, 0].max()),
            "max_force_difference": float(force.max()) if force.size else 0.0,
            "max_slip_speed": float(np.nanmax(np.abs(slip))) if slip.size and np.any(np.isfinite(slip)) else 0.0,
            "slip": [ev for ev in events if ev["kind"] == "slip"],
            "contact_lost": [ev for ev in events if ev["kind"] == "contact_lost"],
            "friction_cone": [ev for ev in events if ev["kind"] == "friction_cone"],
        }
    out["times"] = [t for t in times if int(round(t / h)) < cmp.rigid.rec.z.shape[0]]
    out["rigid_events"] = [ev.as_dict() for ev in cmp.rigid.events]
    rigid = compute_metrics(cmp.rigid)
    out["friction_prediction"] = {"open_loop": friction_prediction(rigid, compute_metrics(cmp.mujoco_replay)),
                                  "closed_loop": friction_prediction(rigid, compute_metrics(cmp.mujoco))}
    return out


def plot_comparison(cmp: PlantComparison) -> Figure:
    """Object position, contact forces and slip on both plants, overlaid."""
    m = cmp.rigid.model
    nq = m.nq
    runs = (("ours (rigid, KKT)", cmp.rigid, "k", "-"), ("MuJoCo, same torques", cmp.mujoco_replay, "tab:red", "--"),
            ("MuJoCo, closed loop", cmp.mujoco, "tab:blue", "-"))
    rolling = [a for a in range(m.n_arms) if m.grasp_type[a] == ROLLING]
    n_rows = 3 + (1 if rolling else 0)
    fig = Figure(figsize=(10, 2.6 * n_rows), layout="constrained")
    axes = fig.subplots(n_rows, 1, sharex=True)
    for label, r, color, style in runs:
        axes[0].plot(r.t, r.rec.z[:, nq], color=color, ls=style, label=label)
        axes[1].plot(r.t, r.rec.z[:, nq + 1], color=color, ls=style, label=label)
        n = r.rec.lam.shape[0]
        axes[2].plot(r.t[:n], np.linalg.norm(r.rec.lam[:, :2], axis=1), color=color, ls=style, label=label)
        if rolling:
            axes[3].plot(r.t[:n], r.rec.slip[:, rolling[0]] * 1e3, color=color, ls=style, label=label)
    axes[0].set_ylabel("x [m]")
    axes[1].set_ylabel("y [m]")
    axes[2].set_ylabel("|force of arm 1| [N]")
    if rolling:
        axes[3].set_ylabel(f"slip at arm {rolling[0] + 1} [mm/s]")
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle("our plant against MuJoCo")
    return fig


def write_comparison(cmp: PlantComparison, systems: dict[str, System], out_dir: Path, *,
                     overwrite: bool = False) -> dict:
    """Run folders for the three runs, ``comparison.json`` and ``comparison.png`` (an earlier comparison in
    ``out_dir`` is replaced only with ``overwrite``)."""
    summary = summarize(cmp)
    with staged_folder(Path(out_dir), overwrite=overwrite, what="plant comparison") as tmp:
        write_run(cmp.rigid, systems["rigid"], tmp / "rigid", figures=False)
        write_run(cmp.mujoco_replay, systems["mujoco"], tmp / "mujoco-replay", figures=False)
        write_run(cmp.mujoco, systems["mujoco"], tmp / "mujoco", figures=False)
        (tmp / "comparison.json").write_text(json.dumps(summary, indent=2) + "\n")
        (tmp / "model.xml").write_text(export_mjcf(systems["mujoco"]))
        plot_comparison(cmp).savefig(tmp / "comparison.png", dpi=120)
    return summary


STUDY_TIME_CONSTANTS = (2e-3, 1e-3, 5e-4, 2e-4, 1e-4)
"""Contact and weld time constants of the sensitivity study [s]."""
STUDY_SUBSTEPS = (1, 2, 5, 10, 20)
"""MuJoCo steps per plant step of the sensitivity study."""
STUDY_COLUMNS = ("time_constant_s", "mujoco_timestep_s", "substeps", "completed", "contact_held",
                 "max_position_difference", "max_abs_internal_force_error", "max_abs_internal_force_error_interval",
                 "min_normal_force", "max_slip_distance", "wall_time_s")


def _position_difference(a: SimResult, b: SimResult) -> float:
    """Largest object position difference [m] over the rows both runs reached (inf if b reached none)."""
    pose = _pose_difference(a, b)
    finite = np.isfinite(pose[:, 0])
    return float(pose[finite, 0].max()) if finite.any() else float("inf")


def plant_study(scenario: str, overrides: list[str] | None = None, *,
                time_constants: tuple[float, ...] = STUDY_TIME_CONSTANTS,
                substeps: tuple[int, ...] = STUDY_SUBSTEPS, progress=None) -> list[dict]:
    """MuJoCo against our plant in closed loop, over contact time constant x MuJoCo timestep.

    Each row sets ``mujoco.contact_solref`` and ``mujoco.weld_solref`` to (time constant, 1) and
    ``mujoco.substeps``, keeps every other setting, and holds the MuJoCo run's metrics (the definitions of
    ``metrics.json``) beside its largest object position difference to the rigid plant. A setting that
    diverges (RK4 is stable for a damping rate times timestep up to about 2.8) ends early: ``completed`` false.
    ``progress(done, total)`` is called after each run.
    """
    sets = list(overrides or [])
    rigid_system = compile_scenario(load_scenario(scenario, [*sets, "simulation.plant='rigid'"]))
    rigid = run_system(rigid_system)
    h = rigid_system.settings.h
    rows = []
    grid = [(tau, n) for tau in time_constants for n in substeps]
    for i, (tau, n) in enumerate(grid):
        system = compile_scenario(load_scenario(scenario, [
            *sets, "simulation.plant='mujoco'", f"mujoco.contact_solref=[{tau!r}, 1.0]",
            f"mujoco.weld_solref=[{tau!r}, 1.0]", f"mujoco.substeps={n}"]))
        run = run_system(system)
        m = compute_metrics(run)
        slip = [v for v in m["slip_distance"].values() if v is not None] if m.get("slip_distance") else []
        rows.append({
            "time_constant_s": tau, "mujoco_timestep_s": h / n, "substeps": n,
            "completed": m["completed"], "contact_held": m["contact_held"],
            "max_position_difference": _position_difference(rigid, run),
            "max_abs_internal_force_error": m["max_abs_internal_force_error"],
            "max_abs_internal_force_error_interval": m["max_abs_internal_force_error_interval"],
            "min_normal_force": m["min_normal_force"],
            "max_slip_distance": max(slip) if slip else None,
            "wall_time_s": run.wall_time_s,
        })
        if progress is not None:
            progress(i + 1, len(grid))
    return rows


def plot_study(rows: list[dict], scenario: str) -> Figure:
    """Position difference, interval force error, slip and wall time against the time constant, one line per
    MuJoCo timestep; runs that diverged or lost the grasp are left out (their timestep's line breaks there)."""
    panels = (("max_position_difference", 1e3, "object position difference [mm]"),
              ("max_abs_internal_force_error_interval", 1.0, "max |F - f_d|, interval average [N]"),
              ("max_slip_distance", 1e3, "largest slip per palm [mm]"),
              ("wall_time_s", 1.0, "MuJoCo run wall time [s]"))
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for n in sorted({r["substeps"] for r in rows}):
        mine = sorted((r for r in rows if r["substeps"] == n), key=lambda r: r["time_constant_s"])
        label = f"MuJoCo step {mine[0]['mujoco_timestep_s'] * 1e3:g} ms"
        for ax, (key, scale, _) in zip(axes, panels):
            x = [r["time_constant_s"] * 1e3 for r in mine]
            y = [r[key] * scale if r["completed"] and r["contact_held"] and r[key] is not None else np.nan
                 for r in mine]
            ax.plot(x, y, marker="o", label=label)
    for ax, (_, _, title) in zip(axes, panels):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("contact and weld time constant [ms]")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{scenario}: MuJoCo against our rigid plant, closed loop (missing points: diverged or grasp lost)")
    return fig


def write_study(rows: list[dict], scenario: str, out_dir: Path, *, overwrite: bool = False) -> None:
    """``study.csv`` (one row per setting, :data:`STUDY_COLUMNS`) and ``study.png`` into out_dir."""
    with staged_folder(Path(out_dir), overwrite=overwrite, what="plant study") as tmp:
        with open(tmp / "study.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(STUDY_COLUMNS)
            for r in rows:
                w.writerow([csv_cell(r[c]) for c in STUDY_COLUMNS])
        plot_study(rows, scenario).savefig(tmp / "study.png", dpi=120)


def _first_event(metrics: dict, kind: str, arm: int) -> float | None:
    """Time of the first ``kind`` event at arm ``arm`` (counted from 1, as in metrics.json) of a run, or None."""
    times = [ev["t"] for ev in metrics["events"] if ev["kind"] == kind and ev["arm"] == arm]
    return min(times) if times else None


def friction_prediction(rigid: dict, mujoco: dict) -> list[dict]:
    """Our plant's friction check as a prediction of MuJoCo's slip, palm by palm, from two runs' metrics.

    Our plant keeps every palm rolling and only checks the friction cone: a ``friction_cone`` event is where
    it predicts that a real palm would start to slide. MuJoCo's Coulomb friction lets it slide: its ``slip``
    event (tangential palm speed above ``mujoco.slip_tol``) and slip distance say whether and when it did.

    Args:
        rigid, mujoco: the metrics (as in metrics.json) of the same scenario on the two plants.

    Returns:
        One dict per rolling palm ("palm" its number from 1): "rigid_leaves_cone_t" [s] or None,
        "mujoco_slips_t" [s] or None, "mujoco_contact_lost_t" [s] or None, "mujoco_slip_distance" [m], and
        "agree": whether both plants say the same of that palm (our plant leaves the cone exactly when MuJoCo's
        palm slides).
    """
    rows = []
    for palm, slip in sorted((mujoco.get("slip_distance") or {}).items(), key=lambda kv: int(kv[0])):
        if slip is None:
            continue
        arm = int(palm)
        cone = _first_event(rigid, "friction_cone", arm)
        slides = _first_event(mujoco, "slip", arm)
        rows.append({"palm": int(palm), "rigid_leaves_cone_t": cone, "mujoco_slips_t": slides,
                     "mujoco_contact_lost_t": _first_event(mujoco, "contact_lost", arm),
                     "mujoco_slip_distance": slip, "agree": (cone is None) == (slides is None)})
    return rows


def seconds_text(t: float | None) -> str:
    """A time of :func:`friction_prediction` as text: milliseconds resolved, "-" for none."""
    return "-" if t is None else f"{t:.3f}"
