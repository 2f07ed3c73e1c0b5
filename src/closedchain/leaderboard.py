"""Controllers side by side: every chosen controller on a scenario and on a fixed suite of variations of it.

``closedchain compare-controllers SCENARIO`` writes ``leaderboard.csv`` (one row per controller and variation:
``controller``, ``variation``, ``trials``, the metrics of the last trial under the column names of a sweep's
``runs.csv``, ``trials_to_1mm`` and ``us_per_control_step``), ``leaderboard.md``, ``leaderboard.png`` and the
last trial's run folder of each row under ``runs/<controller>/<variation>/``.

Planar and spatial scenarios (``kind = "spatial"``) go through the same code: each family has its table of
controllers (:data:`CONTROLLERS`, :data:`SPATIAL_ENTRIES`) and its run, metrics and run-folder functions
(:class:`Family`); the suite of variations and the leaderboard's columns are the same.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from matplotlib.figure import Figure

from .control.registry import LEARNERS, build_controller
from .learning import run_trials
from .metrics import compute_metrics
from .output import csv_cell, staged_folder, write_run
from .scenario import ScenarioError, compile_scenario, load_scenario
from .sim import run_system
from .sweep import flatten_metrics


@dataclass(frozen=True)
class Entry:
    """A controller of the leaderboard: its ``controller.type``, the form of the computed-torque law
    (``controller.hold``), any further settings, and what it is."""

    kind: str
    hold: str | None
    """The law's ``controller.hold``; None: the scenario's own (the spatial entries other than the hold-aware one)."""
    description: str
    extra: tuple[str, ...] = ()

    @property
    def overrides(self) -> tuple[str, ...]:
        """The scenario settings that make it."""
        hold = () if self.hold is None else (f"controller.hold={self.hold!r}",)
        return (f"controller.type={self.kind!r}", *hold, *self.extra)

    @property
    def learns(self) -> bool:
        """Whether it learns over trials (a learner of ``closedchain train``: :data:`closedchain.control.registry.
        LEARNERS`, or for a spatial controller :data:`closedchain.spatial.controllers.SPATIAL_LEARNERS`)."""
        if self.kind.startswith("spatial_"):
            from .spatial.controllers import SPATIAL_LEARNERS

            return self.kind in SPATIAL_LEARNERS.values()
        return self.kind in LEARNERS.values()


CONTROLLERS: dict[str, Entry] = {
    "computed_torque": Entry("computed_torque", "sample", "the paper's computed torque, evaluated at each sample"),
    "hold_aware": Entry("computed_torque", "midpoint",
                        "computed torque evaluated for the middle of each hold (docs/controllers.md)"),
    "nn": Entry("computed_torque_nn", "sample",
                "the paper's computed torque plus its back-propagation compensator, over trials"),
    "hold_aware_nn": Entry("computed_torque_nn", "midpoint",
                           "hold-aware computed torque plus the paper's compensator, over trials"),
    "hold_aware_force_pi": Entry("computed_torque", "midpoint",
                                 "hold-aware computed torque with a PI loop on the measured internal force",
                                 ("controller.force_kp=0.5", "controller.force_ki=50.0")),
    "rc": Entry("computed_torque_rc", "sample",
                "the paper's computed torque with a net moving its references (reference compensation), over trials"),
    "hold_aware_rc": Entry("computed_torque_rc", "midpoint",
                           "hold-aware computed torque with reference compensation, over trials"),
    "lewis": Entry("computed_torque_lewis", "sample",
                   "the paper's computed torque with a net under Lewis's stable tuning laws, over trials"),
    "hold_aware_lewis": Entry("computed_torque_lewis", "midpoint",
                              "hold-aware computed torque with a net under Lewis's stable tuning laws, over trials"),
    "adaptive": Entry("computed_torque_adaptive", "sample",
                      "Slotine-Li adaptive computed torque: the inertial parameters estimated on line, over trials"),
    "ilc": Entry("computed_torque_ilc", "sample",
                 "the paper's computed torque plus iterative learning control over trials"),
    "hold_aware_ilc": Entry("computed_torque_ilc", "midpoint",
                            "hold-aware computed torque plus iterative learning control over trials"),
}
"""The controllers ``compare-controllers`` knows for a planar scenario, by name."""

SPATIAL_ENTRIES: dict[str, Entry] = {
    "computed_torque": Entry("spatial_computed_torque", None, "the spatial object-space computed torque"),
    "hold_aware": Entry("spatial_computed_torque", "midpoint",
                        "the spatial computed torque evaluated for the middle of each hold (docs/spatial.md)"),
    "nn": Entry("spatial_computed_torque_nn", None,
                "the spatial computed torque plus the paper's back-propagation compensator, over trials"),
    "force_pi": Entry("spatial_computed_torque", None,
                      "the spatial computed torque with an integral loop on the measured internal wrenches",
                      ("controller.force_ki=50.0",)),
    "rc": Entry("spatial_computed_torque_rc", None,
                "the spatial computed torque with a net moving its references (reference compensation), over trials"),
    "lewis": Entry("spatial_computed_torque_lewis", None,
                   "the spatial computed torque with a net under Lewis's stable tuning laws, over trials"),
    "ilc": Entry("spatial_computed_torque_ilc", None,
                 "the spatial computed torque plus iterative learning control over trials"),
    "adaptive": Entry("spatial_computed_torque_adaptive", None,
                      "Slotine-Li adaptive computed torque on the spatial chain: the inertial parameters estimated on "
                      "line, over trials"),
}
"""The controllers ``compare-controllers`` knows for a spatial scenario, by name: each a ``controller.type`` of
:data:`closedchain.spatial.controllers.SPATIAL_CONTROLLERS` and any further settings (a force PI loop, say,
``Entry("spatial_computed_torque", None, "...", ("controller.force_kp=0.5", "controller.force_ki=50.0"))``);
whether it learns over trials comes from ``SPATIAL_LEARNERS``."""

EST_SCALES = (0.3, 0.5, 0.7)
"""Model-error variations: every inertial parameter of the controller's model at this fraction [-]."""
MASS_FACTORS = (0.7, 1.3)
"""Plant variations: the object's mass and inertia at this factor, the controller's model left as it was [-]."""
NOISE = ("sensing.joint_noise=1e-4", "sensing.joint_rate_noise=1e-3", "sensing.object_noise=1e-4",
         "sensing.object_angle_noise=1e-4", "sensing.object_rate_noise=1e-3", "sensing.object_angle_rate_noise=1e-3",
         "sensing.force_noise=0.2")
"""The ``noise`` variation: Gaussian noise on every measured coordinate and on the force sensor."""
POSITION_GOAL_M = 1e-3
"""``trials_to_1mm``: the first trial whose max position error is at most this [m]."""
COLUMNS_FIRST = ("controller", "variation", "trials")


def _is_spatial(sc) -> bool:
    return getattr(sc, "kind", "planar") == "spatial"


def _object_inertia(sc):
    """The plant object's inertia as its scenario gives it: a number [kg m^2] for a planar scenario, the three
    principal moments along the box axes for a spatial one (the solid box's where the scenario gives none)."""
    if not _is_spatial(sc):
        return sc.object.inertia
    if sc.object.inertia is not None:
        return list(sc.object.inertia)
    from .spatial.scenario import _box_inertia

    return [float(v) for v in np.diag(_box_inertia(sc.object.mass, sc.object.size))]


def _times(value, f: float):
    return [v * f for v in value] if isinstance(value, list) else value * f


def variations(scenario: str, overrides: list[str]) -> dict[str, list[str]]:
    """The fixed suite: ``nominal`` (the scenario as given), ``est-<s>``, ``mass-x<f>`` (see the constants),
    ``noise`` (:data:`NOISE`) and ``delay`` (each torque applied one control interval late); for planar and
    spatial scenarios alike (their ``controller.estimate`` sets the model's object apart)."""
    sc = load_scenario(scenario, overrides)
    out: dict[str, list[str]] = {"nominal": []}
    for s in EST_SCALES:
        out[f"est-{s:g}"] = [f"controller.est_scale={s!r}", "controller.estimate={}"]
    est = sc.controller.estimate
    inertia_plant = _object_inertia(sc)
    mass = est.object_mass if est and est.object_mass is not None else sc.object.mass * sc.controller.est_scale
    inertia = (list(est.object_inertia) if _is_spatial(sc) else est.object_inertia) \
        if est and est.object_inertia is not None else _times(inertia_plant, sc.controller.est_scale)
    for f in MASS_FACTORS:
        out[f"mass-x{f:g}"] = [f"object.mass={sc.object.mass * f!r}",
                               f"object.inertia={_times(inertia_plant, f)!r}",
                               f"controller.estimate.object_mass={mass!r}",
                               f"controller.estimate.object_inertia={inertia!r}"]
    out["noise"] = list(NOISE)
    out["delay"] = ["sensing.delay=true"]
    return out


def parse_controllers(text: str | None, *, spatial: bool = False) -> list[str]:
    """``--controllers a,b,...`` -> names (default: all), each checked against :data:`CONTROLLERS` (a spatial
    scenario's: :data:`SPATIAL_ENTRIES`)."""
    table = SPATIAL_ENTRIES if spatial else CONTROLLERS
    if text is None:
        return list(table)
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in table]
    if unknown or not names:
        raise ScenarioError(f"--controllers {text!r}: unknown {', '.join(map(repr, unknown)) or 'empty list'}; "
                            f"allowed{' for a spatial scenario' if spatial else ''} are {', '.join(table)}")
    return list(dict.fromkeys(names))


class Family(NamedTuple):
    """What differs between planar and spatial rows of a leaderboard: the controllers by name, how a compiled
    scenario's controller is built and run (its own controller, the scenario's recording), a run's metrics, how a
    run folder is written, and the leaderboard's Markdown columns and reference line."""

    entries: dict[str, Entry]
    build: Callable[[Any], Any]
    run: Callable[[Any], Any]
    metrics: Callable[[Any], dict]
    write: Callable[..., dict]
    columns: tuple
    reference: tuple[float, str]


def _planar_write(result, system, folder: Path, controller) -> dict:
    return write_run(result, system, folder, figures=False, controller=controller)


def _spatial_write(result, system, folder: Path, controller) -> dict:
    from .spatial.output import write_spatial_run

    return write_spatial_run(result, system, folder, figures=False, controller=controller)


def _spatial_build(system):
    from .spatial.controllers import spatial_controller

    return spatial_controller(system)


def _spatial_run(system):
    from .spatial.controllers import simulate_system

    return simulate_system(system)[0]


def _mm_of(key: str) -> Callable[[dict], str]:
    return lambda r: _mm(r[key])


PLANAR_COLUMNS = (
    ("controller", "---", lambda r: r["controller"]), ("trials", "---:", lambda r: str(r["trials"])),
    ("max abs e_x [mm]", "---:", _mm_of("max_abs_error_x")), ("max abs e_y [mm]", "---:", _mm_of("max_abs_error_y")),
    ("RMS e_x [mm]", "---:", _mm_of("rms_error_x")), ("RMS e_y [mm]", "---:", _mm_of("rms_error_y")),
    ("max abs e_psi [mrad]", "---:", _mm_of("max_abs_error_psi")),
    ("max abs(F - f_d) [N]", "---:", lambda r: _n(r["max_abs_internal_force_error"], ".4f")),
    ("min friction margin [N]", "---:", lambda r: _n(r["min_friction_margin"])),
    ("contact held", "---", lambda r: "yes" if r["contact_held"] else "no"),
    ("trials to 1 mm", "---:", lambda r: str(r["trials_to_1mm"] or "-")),
    ("us per control step", "---:", lambda r: _n(r["us_per_control_step"], ".1f")),
)
"""The planar leaderboard.md's columns: (header, Markdown alignment, cell of a record)."""

SPATIAL_COLUMNS = (
    ("controller", "---", lambda r: r["controller"]), ("trials", "---:", lambda r: str(r["trials"])),
    ("max position error [mm]", "---:", _mm_of("max_position_error")),
    ("max orientation error [mrad]", "---:", _mm_of("max_orientation_error")),
    ("RMS e_x [mm]", "---:", _mm_of("rms_error_x")), ("RMS e_y [mm]", "---:", _mm_of("rms_error_y")),
    ("RMS e_z [mm]", "---:", _mm_of("rms_error_z")),
    ("max abs(y - y_d) [N, N m]", "---:", lambda r: _n(r["max_abs_internal_force_error"], ".4f")),
    ("grasp held", "---", lambda r: "yes" if r["contact_held"] else "no"),
    ("trials to 1 mm", "---:", lambda r: str(r["trials_to_1mm"] or "-")),
    ("us per control step", "---:", lambda r: _n(r["us_per_control_step"], ".1f")),
)
"""The spatial leaderboard.md's columns (position errors world x, y, z; orientation as the rotation vector)."""


def family(spatial: bool) -> Family:
    """The planar or the spatial :class:`Family`."""
    if spatial:
        return Family(SPATIAL_ENTRIES, _spatial_build, _spatial_run, lambda r: r.metrics(), _spatial_write,
                      SPATIAL_COLUMNS, (POSITION_GOAL_M * 1e3, "1 mm (trials_to_1mm)"))
    return Family(CONTROLLERS, build_controller, run_system, compute_metrics, _planar_write, PLANAR_COLUMNS,
                  (1.5, "the paper's 1.5 mm"))


@dataclass
class Row:
    """One controller on one variation: its last trial, the metrics of every trial, its compiled scenario, the
    loop's wall time per control interval [us] and, for a learning controller, the last trial's controller
    (its run folder keeps what that trial started from)."""

    controller: str
    variation: str
    result: Any
    """The last trial's run: a :class:`closedchain.sim.SimResult`, or a spatial
    :class:`closedchain.spatial.run.SpatialResult`."""
    system: Any
    trial_metrics: list[dict]
    us_per_control_step: float
    last_controller: Any = None

    def record(self) -> dict[str, Any]:
        """The leaderboard.csv row."""
        last = self.trial_metrics[-1]
        reached = [k + 1 for k, m in enumerate(self.trial_metrics) if m["max_position_error"] <= POSITION_GOAL_M]
        row = {"controller": self.controller, "variation": self.variation, "trials": len(self.trial_metrics)}
        row.update(flatten_metrics(last))
        row["max_abs_internal_force_error_interval"] = last["max_abs_internal_force_error_interval"]
        row["trials_to_1mm"] = reached[0] if reached else None
        row["us_per_control_step"] = self.us_per_control_step
        return row


def _us_per_interval(results: list) -> float:
    """The loop's wall time per control interval [us], the fastest of the runs (a first run in a process also
    loads the compiled loop, so it is measured again)."""
    return min(r.wall_time_s / max(1, r.summary.end // r.settings.steps_per_ctrl) for r in results) * 1e6


def compare_controllers(scenario: str, controllers: list[str], *, trials: int = 10,
                        overrides: list[str] | None = None,
                        progress: Callable[[int, int], None] | None = None) -> list[Row]:
    """Run every controller on every variation of a planar or spatial scenario; learning controllers over
    ``trials`` trials (:func:`closedchain.learning.run_trials`)."""
    if trials < 1:
        raise ScenarioError(f"--trials must be at least 1 (got {trials})")
    sets = list(overrides or [])
    suite = variations(scenario, sets)
    fam = family(_is_spatial(load_scenario(scenario, sets)))
    unknown = [c for c in controllers if c not in fam.entries]
    if unknown:
        raise ScenarioError(f"controllers {unknown}: allowed are {', '.join(fam.entries)}")
    rows = []
    jobs = [(c, v) for c in controllers for v in suite]
    for i, (name, variation) in enumerate(jobs):
        entry = fam.entries[name]
        system = compile_scenario(load_scenario(scenario, [*sets, *entry.overrides, *suite[variation]]))
        if entry.learns:
            learned = run_trials(system, fam.build(system), trials)
            timed = learned.results[1:] or run_trials(system, learned.controllers[0], 1).results
            rows.append(Row(name, variation, learned.results[-1], system, learned.metrics, _us_per_interval(timed),
                            learned.controllers[-1]))
        else:
            result = fam.run(system)
            rows.append(Row(name, variation, result, system, [fam.metrics(result)],
                            _us_per_interval([fam.run(system)])))
        if progress is not None:
            progress(i + 1, len(jobs))
    return rows


def _mm(value: float | None) -> str:
    return "-" if value is None or not np.isfinite(value) else f"{value * 1e3:.3f}"


def _n(value: float | None, fmt: str = ".3f") -> str:
    return "-" if value is None or not np.isfinite(value) else format(value, fmt)


def leaderboard_markdown(records: list[dict], scenario: str, *, spatial: bool = False) -> str:
    """leaderboard.md: per variation, the controllers ranked by max position error (the grasp held first)."""
    columns = family(spatial).columns
    lines = [f"# Controllers on `{scenario}`", "",
             "Each row is the last trial of its controller on that variation; every number is from its",
             "`runs/<controller>/<variation>/metrics.json`. Ranked by grasp held, then max position error.", ""]
    for variation in dict.fromkeys(r["variation"] for r in records):
        mine = [r for r in records if r["variation"] == variation]
        mine.sort(key=lambda r: (not r["contact_held"], r["max_position_error"]))
        lines += [f"## {variation}", "", "| " + " | ".join(c[0] for c in columns) + " |",
                  "|" + "|".join(c[1] for c in columns) + "|"]
        for r in mine:
            lines.append("| " + " | ".join(c[2](r) for c in columns) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_leaderboard(records: list[dict], scenario: str, *, spatial: bool = False) -> Figure:
    """Max position error of every controller on every variation (log scale); hatched: grasp not held."""
    names = list(dict.fromkeys(r["controller"] for r in records))
    suite = list(dict.fromkeys(r["variation"] for r in records))
    fig = Figure(figsize=(max(7.0, 1.2 * len(suite) * max(1, len(names)) / 2), 4.5), layout="constrained")
    ax = fig.subplots()
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        for j, variation in enumerate(suite):
            r = next(r for r in records if r["controller"] == name and r["variation"] == variation)
            value = r["max_position_error"] * 1e3
            ax.bar(j + (i - (len(names) - 1) / 2) * width, value if np.isfinite(value) else np.nan, width,
                   color=f"C{i}", hatch=None if r["contact_held"] else "//", edgecolor="k", lw=0.5,
                   label=name if j == 0 else None)
    ax.set_xticks(range(len(suite)), suite)
    ax.set_yscale("log")
    ax.set_ylabel("max position error, last trial [mm]")
    level, label = family(spatial).reference
    ax.axhline(level, color="0.3", ls=":", lw=1, label=label)
    ax.grid(True, axis="y", alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"controllers on {scenario} and its variations (hatched: grasp not held)", fontsize=11)
    return fig


def write_leaderboard(rows: list[Row], scenario: str, out_dir: Path, *, overwrite: bool = False) -> list[dict]:
    """leaderboard.csv / .md / .png and runs/<controller>/<variation>/ into out_dir; returns the records."""
    records = [row.record() for row in rows]
    spatial = _is_spatial(rows[0].system.scenario)
    fam = family(spatial)
    columns = list(COLUMNS_FIRST) + [k for k in records[0] if k not in COLUMNS_FIRST]
    with staged_folder(Path(out_dir), overwrite=overwrite, what="controller comparison") as tmp:
        for row in rows:
            fam.write(row.result, row.system, tmp / "runs" / row.controller / row.variation, row.last_controller)
        with open(tmp / "leaderboard.csv", "w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(columns)
            for r in records:
                w.writerow([csv_cell(r.get(c)) for c in columns])
        (tmp / "leaderboard.md").write_text(leaderboard_markdown(records, scenario, spatial=spatial),
                                            encoding="utf-8")
        (tmp / "controllers.json").write_text(json.dumps(
            {name: {"overrides": list(fam.entries[name].overrides), "learns": fam.entries[name].learns,
                    "description": fam.entries[name].description} for name in dict.fromkeys(r.controller for r in rows)},
            indent=2) + "\n", encoding="utf-8")
        plot_leaderboard(records, scenario, spatial=spatial).savefig(tmp / "leaderboard.png", dpi=120)
    return records
