"""Our plant against MuJoCo on the same scenario: open-loop replay of one torque history on both, and
closed-loop runs on both, with a table of differences over time and an overlay figure.

Planar scenarios run on :class:`closedchain.plants.MujocoPlant`; spatial ones (``kind = "spatial"``) on
:class:`closedchain.spatial.mujoco_plant.SpatialMujocoPlant`, through the same Python-level loop with the spatial
monitor (:func:`closedchain.spatial.run.simulate_spatial`). For a spatial chain the comparison also says how close
the closed-loop runs should be: :func:`agreement_bound`, from the welds' softness.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from .plants.mjcf import export_mjcf
from .model import ROLLING
from .output import csv_cell, staged_folder, write_run
from .scenario import System, compile_scenario, load_scenario
from .metrics import compute_metrics
from .sim import SimResult, interval_torques, replay, run_system

if TYPE_CHECKING:  # the spatial modules are imported where a spatial comparison needs them (the CLI starts faster)
    from .spatial.chain import SpatialChain
    from .spatial.control import SpatialCTSettings
    from .spatial.mujoco_plant import SpatialMujocoPlant
    from .spatial.run import SpatialResult
    from .spatial.scenario import SpatialSystem


SPATIAL_SUBSTEPS = 10
"""MuJoCo steps per plant step of a spatial comparison (0.1 ms for a 1 ms plant step): the planar default of
``mujoco.substeps``, with the welds' time constant of :data:`closedchain.spatial.mjcf.DEFAULT_SOLREF` (0.2 ms)."""


@dataclass
class PlantComparison:
    """Runs of one scenario on both plants.

    Attributes:
        rigid: closed loop on our plant; mujoco_replay: the rigid run's torques replayed open loop on MuJoCo;
        mujoco: closed loop on MuJoCo (same controller, same control rate).
        bound: for a spatial chain, how close the closed-loop runs should be (:func:`agreement_bound`); None for a
            planar scenario.
    """

    rigid: SimResult | SpatialResult
    mujoco_replay: SimResult | SpatialResult
    mujoco: SimResult | SpatialResult
    bound: dict | None = None


def _is_spatial(run) -> bool:
    from .spatial.run import SpatialResult

    return isinstance(run, SpatialResult)


def spatial_mujoco_plant(system: SpatialSystem, chain: SpatialChain | None = None, *,
                         substeps: int = SPATIAL_SUBSTEPS, solref: tuple[float, float] | None = None) -> SpatialMujocoPlant:
    """A spatial scenario's chain (or ``chain``, e.g. a deliberately wrong one) in MuJoCo at its start pose, with
    ``substeps`` MuJoCo steps per plant step (default :data:`SPATIAL_SUBSTEPS`) and the welds' ``solref`` (time
    constant [s], damping ratio; default :data:`closedchain.spatial.mjcf.DEFAULT_SOLREF`)."""
    from .spatial.mujoco_plant import SpatialMujocoPlant  # MuJoCo is only loaded by comparisons that use it

    softness = {} if solref is None else {"solref": tuple(float(v) for v in solref)}
    return SpatialMujocoPlant(system.chain if chain is None else chain, system.x0,
                              timestep=system.settings.h / substeps, **softness)


def run_spatial(system: SpatialSystem, plant: SpatialMujocoPlant | None = None, torques=None) -> SpatialResult:
    """A spatial scenario's run on our chain (``plant`` None, compiled loop) or on ``plant``, closed loop or with
    ``torques`` replayed (see :func:`closedchain.spatial.run.simulate_spatial`)."""
    from .spatial.controllers import simulate_system

    return simulate_system(system, plant=plant, torques=torques)[0]


def _impulse_l1(kp: float, kd: float) -> float:
    """∫|h| dt [s^2] of the impulse response h of e'' + kd e' + kp e = a: the largest |e| per unit of a bounded
    acceleration |a(t)| <= 1 from rest (1/kp when critically or over-damped, where h >= 0; more when underdamped)."""
    if kp <= 0.0 or kd <= 0.0:
        return float("inf")  # no restoring force, or no damping: the error need not stay bounded
    disc = kd * kd - 4.0 * kp
    slowest = 0.5 * (kd - np.sqrt(disc)) if disc > 0.0 else 0.5 * kd  # decay rate of the slowest mode [1/s]
    t = np.linspace(0.0, 40.0 / slowest, 400001)  # e^-40 of h is left out
    if abs(disc) < 1e-12 * kd * kd:
        h = t * np.exp(-0.5 * kd * t)
    elif disc > 0.0:
        r1, r2 = 0.5 * (-kd + np.sqrt(disc)), 0.5 * (-kd - np.sqrt(disc))
        h = (np.exp(r1 * t) - np.exp(r2 * t)) / (r1 - r2)
    else:
        w = 0.5 * np.sqrt(-disc)
        h = np.exp(-0.5 * kd * t) * np.sin(w * t) / w
    return float(np.sum(np.abs(h[1:]) + np.abs(h[:-1])) * 0.5 * (t[1] - t[0]))


def agreement_bound(controller: SpatialCTSettings, weld_miss) -> dict:
    """How far the closed-loop object poses of MuJoCo and of our chain may differ because MuJoCo's welds are soft.

    ``weld_miss`` is the largest object acceleration that the welds' softness took away from the rigid weld's along
    the MuJoCo run (:attr:`closedchain.spatial.mujoco_plant.SpatialMujocoPlant.weld_miss`: translational
    [m/s^2], rotational [rad/s^2]). On a plant equal to the controller's model the computed torque makes the
    object's error follow e'' + K_d e' + K_p e = 0; a miss a(t) drives it, so |Δe| <= ∫|h| sup |a| with h the impulse
    response of that second-order law (1/K_p for the critically damped default gains). This treats the whole miss
    as a disturbance; MuJoCo's weld springs take most of it back (the miss is the weld's stretch times its stiffness),
    so the bound is conservative, but it is the size any error of the plant's physics beyond that softness must
    exceed: 10 % of the object's mass makes K_p^-1 of about g / 10 (:func:`summarize` compares the two).

    Returns:
        {"position" [m], "orientation" [rad]: the bounds; "weld_miss": the two sup |a|; "impulse_l1": the
        two ∫|h| [s^2]}.
    """
    kp, kd = np.asarray(controller.kp), np.asarray(controller.kd)
    l1 = [max(_impulse_l1(float(kp[i]), float(kd[i])) for i in part) for part in (range(3), range(3, 6))]
    miss = [float(v) for v in weld_miss]
    return {"position": l1[0] * miss[0], "orientation": l1[1] * miss[1], "weld_miss": miss, "impulse_l1": l1}


def compare_plants(scenario: str, overrides: list[str] | None = None) -> tuple[PlantComparison, dict[str, System]]:
    """Run the comparison; returns the runs and the two compiled systems (keys "rigid", "mujoco"; for a spatial
    scenario both the same :class:`closedchain.spatial.scenario.SpatialSystem`)."""
    sets = list(overrides or [])
    loaded = load_scenario(scenario, sets)
    if getattr(loaded, "kind", "planar") == "spatial":
        system = compile_scenario(loaded)
        rigid = run_spatial(system)
        opened = run_spatial(system, spatial_mujoco_plant(system), torques=_spatial_torques(rigid, system))
        plant = spatial_mujoco_plant(system)
        closed = run_spatial(system, plant)
        return (PlantComparison(rigid, opened, closed, agreement_bound(system.controller, plant.weld_miss)),
                {"rigid": system, "mujoco": system})
    systems = {
        "rigid": compile_scenario(load_scenario(scenario, [*sets, "simulation.plant='rigid'"])),
        "mujoco": compile_scenario(load_scenario(scenario, [*sets, "simulation.plant='mujoco'"])),
    }
    rigid = run_system(systems["rigid"])
    opened = replay(systems["mujoco"], rigid.tau_history)
    closed = run_system(systems["mujoco"])
    return PlantComparison(rigid, opened, closed), systems


def _spatial_torques(run: SpatialResult, system: SpatialSystem) -> np.ndarray:
    """(n_ctrl, nq) the torque of each control interval of a spatial run that kept every plant step's row."""
    return interval_torques(run.rec.tau, run.stride, system.settings.steps_per_ctrl)


def _pose_difference(a, b) -> np.ndarray:
    """(rows both reached, 2): the object position difference [m] (planar |dx, dy|, spatial |dp|) and orientation
    difference [rad] (planar |dpsi|; spatial the angle of R_b R_a^T) of run b against run a."""
    n = min(a.rec.z.shape[0], b.rec.z.shape[0])
    nq = a.plant.nq if _is_spatial(a) else a.model.nq
    diff = b.rec.z[:n, nq : nq + 3] - a.rec.z[:n, nq : nq + 3]
    if not _is_spatial(a):
        return np.column_stack([np.hypot(diff[:, 0], diff[:, 1]), np.abs(diff[:, 2])])
    from .spatial.chain import quaternion_matrix
    from .spatial.control import rotation_error

    angle = np.full(n, np.nan)
    R_a, R_b = np.empty((3, 3)), np.empty((3, 3))
    for j in range(n):
        if np.all(np.isfinite(a.rec.z[j])) and np.all(np.isfinite(b.rec.z[j])):
            quaternion_matrix(a.rec.z[j], nq + 3, R_a)
            quaternion_matrix(b.rec.z[j], nq + 3, R_b)
            angle[j] = np.linalg.norm(rotation_error(R_b, R_a))
    return np.column_stack([np.linalg.norm(diff, axis=1), angle])


def _force_difference(a, b) -> np.ndarray:
    """Largest |Δlam| per force row (rows both reached) [N; spatial: the weld forces' rows only]."""
    n = min(a.rec.lam.shape[0], b.rec.lam.shape[0])
    d = np.abs(b.rec.lam[:n] - a.rec.lam[:n])
    if _is_spatial(a):
        return np.max(d.reshape(n, -1, 6)[:, :, 3:], axis=(1, 2))
    return np.max(d, axis=1)


def _moment_difference(a: SpatialResult, b: SpatialResult) -> np.ndarray:
    """Largest |Δ moment| of the weld wrenches per force row (rows both reached) [N m]."""
    n = min(a.rec.lam.shape[0], b.rec.lam.shape[0])
    return np.max(np.abs(b.rec.lam[:n] - a.rec.lam[:n]).reshape(n, -1, 6)[:, :, :3], axis=(1, 2))


def _nanmax(v: np.ndarray) -> float:
    finite = v[np.isfinite(v)]
    return float(finite.max()) if finite.size else float("nan")


def summarize(cmp: PlantComparison, times: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0, 2.0)) -> dict:
    """Differences of MuJoCo against our plant: object position [m] and angle [rad] at given times, largest
    contact-force difference [N], slip and contact loss seen in MuJoCo, and our plant's friction check against
    MuJoCo's slip (:func:`friction_prediction`); for a spatial chain instead of the contact terms the largest
    weld moment difference [N m], the largest pose differences, each run's metrics, and ``agreement``: the bound of
    :func:`agreement_bound` and whether the closed-loop runs keep within it."""
    if _is_spatial(cmp.rigid):
        return _summarize_spatial(cmp, times)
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


def _summarize_spatial(cmp: PlantComparison, times: tuple[float, ...]) -> dict:
    h = cmp.rigid.settings.h
    out: dict = {"kind": "spatial", "times": [t for t in times if int(round(t / h)) < cmp.rigid.rec.z.shape[0]]}
    for key, other in (("open_loop", cmp.mujoco_replay), ("closed_loop", cmp.mujoco)):
        pose = _pose_difference(cmp.rigid, other)
        force, moment = _force_difference(cmp.rigid, other), _moment_difference(cmp.rigid, other)
        rows = [{"t": t, "position": float(pose[j, 0]), "angle": float(pose[j, 1])}
                for t in times if (j := int(round(t / h))) < pose.shape[0]]
        out[key] = {
            "pose_difference": rows,
            "max_position_difference": _nanmax(pose[:, 0]),
            "max_angle_difference": _nanmax(pose[:, 1]),
            "max_force_difference": _nanmax(force) if force.size else 0.0,
            "max_moment_difference": _nanmax(moment) if moment.size else 0.0,
            "completed": bool(other.completed),
            "events": [ev.as_dict() for ev in other.events],
        }
    out["rigid_events"] = [ev.as_dict() for ev in cmp.rigid.events]
    out["metrics"] = {"rigid": cmp.rigid.metrics(), "mujoco_replay": cmp.mujoco_replay.metrics(),
                      "mujoco": cmp.mujoco.metrics()}
    if cmp.bound is not None:
        closed = out["closed_loop"]
        out["agreement"] = {
            **cmp.bound,
            "max_position_difference": closed["max_position_difference"],
            "max_angle_difference": closed["max_angle_difference"],
            "within": within_bound(cmp.bound, cmp.mujoco.completed, closed["max_position_difference"],
                                   closed["max_angle_difference"]),
        }
    return out


def within_bound(bound: dict, completed: bool, position: float, angle: float) -> bool:
    """Whether a MuJoCo run in closed loop kept within the welds' softness bound (:func:`agreement_bound`): it
    completed and its largest object position [m] and orientation [rad] differences to our chain are at most the
    bound's."""
    return bool(completed and position <= bound["position"] and angle <= bound["orientation"])


def plot_comparison(cmp: PlantComparison) -> Figure:
    """Object position, contact forces and slip on both plants, overlaid (spatial: the differences over time,
    :func:`_plot_spatial_comparison`)."""
    if _is_spatial(cmp.rigid):
        return _plot_spatial_comparison(cmp)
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


def _plot_spatial_comparison(cmp: PlantComparison) -> Figure:
    """Object position and orientation differences to our chain (log scale, with the closed loop's bound), and the
    weld force of arm 1 on each plant."""
    runs = (("MuJoCo, same torques", cmp.mujoco_replay, "tab:red", "--"), ("MuJoCo, closed loop", cmp.mujoco, "tab:blue", "-"))
    fig = Figure(figsize=(10, 7.8), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    tiny = 1e-15  # a difference of exactly 0 has no place on a log axis
    for label, r, color, style in runs:
        pose = _pose_difference(cmp.rigid, r)
        t = cmp.rigid.t[: pose.shape[0]]
        axes[0].semilogy(t, np.maximum(pose[:, 0], tiny), color=color, ls=style, label=label)
        axes[1].semilogy(t, np.maximum(pose[:, 1], tiny), color=color, ls=style, label=label)
    if cmp.bound is not None:
        for ax, key in ((axes[0], "position"), (axes[1], "orientation")):
            ax.axhline(cmp.bound[key], color="tab:blue", lw=0.8, ls=":", label="closed loop: weld-softness bound")
    for label, r, color, style in (("ours (rigid welds, KKT)", cmp.rigid, "k", "-"), *runs):
        n = r.rec.lam.shape[0]
        axes[2].plot(r.t[:n], np.linalg.norm(r.rec.lam[:, 3:6], axis=1), color=color, ls=style, label=label)
    axes[0].set_ylabel("|p - p_ours| [m]")
    axes[1].set_ylabel("angle of R R_ours^T [rad]")
    axes[2].set_ylabel("|weld force of arm 1| [N]")
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize=8)
    axes[2].legend(loc="best", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("MuJoCo against our spatial chain: object pose difference and weld forces")
    return fig


def write_comparison(cmp: PlantComparison, systems: dict[str, System], out_dir: Path, *,
                     overwrite: bool = False) -> dict:
    """Run folders for the three runs, ``comparison.json`` and ``comparison.png`` (an earlier comparison in
    ``out_dir`` is replaced only with ``overwrite``), and the MuJoCo model as ``model.xml``."""
    summary = summarize(cmp)
    spatial = _is_spatial(cmp.rigid)
    if spatial:
        from .spatial.output import write_spatial_run as write

        xml = spatial_mjcf(systems["mujoco"])
    else:
        write = write_run
        xml = export_mjcf(systems["mujoco"])
    with staged_folder(Path(out_dir), overwrite=overwrite, what="plant comparison") as tmp:
        write(cmp.rigid, systems["rigid"], tmp / "rigid", figures=False)
        write(cmp.mujoco_replay, systems["mujoco"], tmp / "mujoco-replay", figures=False)
        write(cmp.mujoco, systems["mujoco"], tmp / "mujoco", figures=False)
        (tmp / "comparison.json").write_text(json.dumps(summary, indent=2) + "\n")
        (tmp / "model.xml").write_text(xml)
        plot_comparison(cmp).savefig(tmp / "comparison.png", dpi=120)
    return summary


def spatial_mjcf(system: SpatialSystem) -> str:
    """The MJCF model a spatial comparison runs (:func:`spatial_mujoco_plant`'s), named after the scenario."""
    from .spatial.mjcf import chain_mjcf

    return chain_mjcf(system.chain, system.x0, timestep=system.settings.h / SPATIAL_SUBSTEPS, name=system.scenario.name)


STUDY_TIME_CONSTANTS = (2e-3, 1e-3, 5e-4, 2e-4, 1e-4)
"""Contact and weld time constants of the sensitivity study [s]."""
STUDY_SUBSTEPS = (1, 2, 5, 10, 20)
"""MuJoCo steps per plant step of the sensitivity study."""
STUDY_COLUMNS = ("time_constant_s", "mujoco_timestep_s", "substeps", "completed", "contact_held",
                 "max_position_difference", "max_abs_internal_force_error", "max_abs_internal_force_error_interval",
                 "min_normal_force", "max_slip_distance", "wall_time_s")
SPATIAL_STUDY_COLUMNS = ("time_constant_s", "mujoco_timestep_s", "substeps", "completed", "contact_held",
                         "max_position_difference", "max_angle_difference", "position_bound", "orientation_bound",
                         "within_bound", "weld_miss_translation", "weld_miss_rotation", "max_force_difference",
                         "max_moment_difference", "max_abs_internal_force_error",
                         "max_abs_internal_force_error_interval", "wall_time_s")
"""The columns of a spatial chain's study: the welds' time constant and MuJoCo's step, the closed-loop pose
differences to our chain [m, rad] against the weld-softness bound (:func:`agreement_bound`) and the largest misses it
comes from [m/s^2, rad/s^2], the weld force [N] and moment [N m] differences, and the MuJoCo run's metrics. The
planar study's contact columns (smallest normal force, slip) have no counterpart on welds."""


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

    A spatial scenario (``kind = "spatial"``, welds only) varies the same grid as the welds' ``solref`` and the
    MuJoCo steps per plant step of its comparison plant (:func:`spatial_mujoco_plant`); its rows are
    :data:`SPATIAL_STUDY_COLUMNS` (:func:`_spatial_study`).
    """
    sets = list(overrides or [])
    loaded = load_scenario(scenario, sets)
    if getattr(loaded, "kind", "planar") == "spatial":
        return _spatial_study(compile_scenario(loaded), time_constants, substeps, progress)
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


def _spatial_study(system: SpatialSystem, time_constants: tuple[float, ...], substeps: tuple[int, ...],
                   progress=None) -> list[dict]:
    """:func:`plant_study` of a spatial scenario: our chain once (the compiled loop), then MuJoCo in closed loop with
    the welds' solref (time constant, 1) and ``n`` MuJoCo steps per plant step for each pair of the grid, each row
    with its own weld-softness bound (a diverged run has completed false and within_bound false)."""
    rigid = run_spatial(system)
    h = system.settings.h
    rows = []
    grid = [(tau, n) for tau in time_constants for n in substeps]
    for i, (tau, n) in enumerate(grid):
        plant = spatial_mujoco_plant(system, substeps=n, solref=(tau, 1.0))
        run = run_spatial(system, plant)
        m = run.metrics()
        pose = _pose_difference(rigid, run)
        position, angle = (_nanmax(pose[:, k]) if pose.size else float("nan") for k in (0, 1))
        bound = agreement_bound(system.controller, plant.weld_miss)
        force, moment = _force_difference(rigid, run), _moment_difference(rigid, run)
        rows.append({
            "time_constant_s": tau, "mujoco_timestep_s": h / n, "substeps": n,
            "completed": m["completed"], "contact_held": m["contact_held"],
            "max_position_difference": position, "max_angle_difference": angle,
            "position_bound": bound["position"], "orientation_bound": bound["orientation"],
            "within_bound": within_bound(bound, m["completed"], position, angle),
            "weld_miss_translation": bound["weld_miss"][0], "weld_miss_rotation": bound["weld_miss"][1],
            "max_force_difference": _nanmax(force) if force.size else float("nan"),
            "max_moment_difference": _nanmax(moment) if moment.size else float("nan"),
            "max_abs_internal_force_error": m["max_abs_internal_force_error"],
            "max_abs_internal_force_error_interval": m["max_abs_internal_force_error_interval"],
            "wall_time_s": run.wall_time_s,
        })
        if progress is not None:
            progress(i + 1, len(grid))
    return rows


def _is_spatial_study(rows: list[dict]) -> bool:
    return bool(rows) and "max_angle_difference" in rows[0]


def plot_study(rows: list[dict], scenario: str) -> Figure:
    """Position difference, interval force error, slip and wall time against the time constant, one line per
    MuJoCo timestep; runs that diverged or lost the grasp are left out (their timestep's line breaks there). A
    spatial study's panels are the position and orientation differences (each timestep's weld-softness bound
    dotted in its colour), the weld force difference and the wall time."""
    spatial = _is_spatial_study(rows)
    if spatial:
        panels = (("max_position_difference", 1e6, "object position difference [µm]"),
                  ("max_angle_difference", 1e6, "orientation difference [µrad]"),
                  ("max_force_difference", 1.0, "largest weld force difference [N]"),
                  ("wall_time_s", 1.0, "MuJoCo run wall time [s]"))
        bounds = {"max_position_difference": "position_bound", "max_angle_difference": "orientation_bound"}
    else:
        panels = (("max_position_difference", 1e3, "object position difference [mm]"),
                  ("max_abs_internal_force_error_interval", 1.0, "max |F - f_d|, interval average [N]"),
                  ("max_slip_distance", 1e3, "largest slip per palm [mm]"),
                  ("wall_time_s", 1.0, "MuJoCo run wall time [s]"))
        bounds = {}
    fig = Figure(figsize=(10, 7), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for n in sorted({r["substeps"] for r in rows}):
        mine = sorted((r for r in rows if r["substeps"] == n), key=lambda r: r["time_constant_s"])
        label = f"MuJoCo step {mine[0]['mujoco_timestep_s'] * 1e3:g} ms"
        for ax, (key, scale, _) in zip(axes, panels):
            x = [r["time_constant_s"] * 1e3 for r in mine]
            y = [r[key] * scale if r["completed"] and r["contact_held"] and r[key] is not None else np.nan
                 for r in mine]
            line, = ax.plot(x, y, marker="o", label=label)
            if key in bounds:
                ax.plot(x, [r[bounds[key]] * scale if r["completed"] else np.nan for r in mine], ls=":",
                        color=line.get_color())
    for ax, (_, _, title) in zip(axes, panels):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("weld time constant [ms]" if spatial else "contact and weld time constant [ms]")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=8)
    if spatial:
        fig.suptitle(f"{scenario}: MuJoCo against our chain, closed loop (dotted: the weld-softness bound; missing "
                     "points: diverged)")
    else:
        fig.suptitle(f"{scenario}: MuJoCo against our rigid plant, closed loop (missing points: diverged or grasp "
                     "lost)")
    return fig


def write_study(rows: list[dict], scenario: str, out_dir: Path, *, overwrite: bool = False) -> None:
    """``study.csv`` (one row per setting, :data:`STUDY_COLUMNS`; a spatial study's :data:`SPATIAL_STUDY_COLUMNS`)
    and ``study.png`` into out_dir."""
    columns = SPATIAL_STUDY_COLUMNS if _is_spatial_study(rows) else STUDY_COLUMNS
    with staged_folder(Path(out_dir), overwrite=overwrite, what="plant study") as tmp:
        with open(tmp / "study.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(columns)
            for r in rows:
                w.writerow([csv_cell(r[c]) for c in columns])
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
