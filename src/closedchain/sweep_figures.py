"""Figures of a sweep: histograms of the outcome, and the outcome against each varied key.

Axes of a varied key carry its unit from the scenario schema (the field's description ends in it, e.g.
``object.mass [kg]``); when more than one numeric key is varied, the points of ``vs_<key>.png`` are coloured by
another varied key, and the grasp's outcome is the marker (kept: dot, lost: cross).
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from .scenario.fields import field_rows

_DPI = 120
_UNIT = re.compile(r"\[([-A-Za-z0-9 /^*.]{1,15})\]")
"""A unit in a field description, e.g. [kg], [N m s/rad], [-] (not a range such as [-a, a])."""
_CMAP = "viridis"
OUTCOMES = (
    ("max position error [mm]", lambda r: 1e3 * r["max_position_error"]),
    ("max internal-force error [N]", lambda r: r.get("max_abs_internal_force_error")),
    ("min friction margin [N]", lambda r: r.get("min_friction_margin")),
)
"""The outcomes drawn for planar runs: (axis label, value of a row)."""
SPATIAL_OUTCOMES = (
    ("max position error [mm]", lambda r: 1e3 * r["max_position_error"]),
    ("max orientation error [mrad]", lambda r: 1e3 * r["max_orientation_error"]),
    ("max internal-wrench error [N, N m]", lambda r: r.get("max_abs_internal_force_error")),
)
"""The outcomes drawn for spatial runs (welds: no friction margin; the orientation error instead)."""


def _outcomes(records: list[dict]):
    """The outcomes to draw for these rows: the spatial ones when the runs are spatial (their rows have the
    orientation error)."""
    spatial = any("max_orientation_error" in r for r in records if r["status"] == "ok")
    return SPATIAL_OUTCOMES if spatial else OUTCOMES


def _values(records: list[dict], fn) -> np.ndarray:
    return np.array([np.nan if fn(r) is None else fn(r) for r in records], dtype=float)


def _shown(records: list[dict]) -> tuple[list[dict], int]:
    """The valid runs that did not end in NaN (drawn), and how many did (left out, their numbers describe the
    blow-up)."""
    ok = [r for r in records if r["status"] == "ok"]
    steady = [r for r in ok if not r.get("ended_in_nan")]
    return steady, len(ok) - len(steady)


def _bins(values: np.ndarray) -> np.ndarray:
    """Histogram bin edges for finite values; one bin, a millionth of their size wide, where their spread is
    below the values' own resolution."""
    count = min(30, max(5, values.size // 5))
    try:
        return np.histogram_bin_edges(values, bins=count)
    except ValueError:  # e.g. identical values of 1e16: numpy's unit-wide default bin cannot be represented
        centre = float(np.mean(values))
        half = max(abs(centre) * 1e-6, 1e-12)
        return np.array([centre - half, centre + half])


def plot_histograms(records: list[dict]) -> Figure:
    """Histogram of each outcome over the valid runs that did not end in NaN; runs that lost the grasp in red."""
    ok, n_diverged = _shown(records)
    outcomes = _outcomes(records)
    fig = Figure(figsize=(12, 3.6), layout="constrained")
    axes = fig.subplots(1, len(outcomes))
    held = np.array([bool(r["contact_held"]) for r in ok], dtype=bool)
    for ax, (label, fn) in zip(axes, outcomes, strict=True):
        vals = _values(ok, fn)
        finite = np.isfinite(vals)
        if not finite.any():
            ax.text(0.5, 0.5, "not defined for this scenario", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlabel(label)
            continue
        bins = _bins(vals[finite])
        ax.hist(vals[finite & held], bins=bins, color="tab:blue", alpha=0.8, label="grasp kept")
        ax.hist(vals[finite & ~held], bins=bins, color="tab:red", alpha=0.7, label="grasp lost")
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=8)
    title = f"{len(ok)} runs: grasp kept in {held.sum()} ({held.mean() * 100 if len(ok) else 0:.1f} %)"
    if n_diverged:
        title += f"; {n_diverged} more ended in NaN (not shown)"
    fig.suptitle(title)
    return fig


@functools.cache
def _units() -> dict[str, str]:
    """Scenario field key (list items as [i]) -> the unit its description gives (planar fields, then the spatial
    fields that planar scenarios do not have)."""
    out = {}
    for kind in ("planar", "spatial"):
        for row in field_rows(kind=kind):
            found = _UNIT.search(row.description)
            if found:
                out.setdefault(row.key, found.group(1))
    return out


def key_label(key: str) -> str:
    """A varied key with its unit, e.g. ``object.mass [kg]``; the bare key where the schema gives no unit."""
    unit = _units().get(re.sub(r"\[\d+\]", "[i]", key))
    return f"{key} [{unit}]" if unit else key


def plot_against(records: list[dict], key: str, *, color_by: str | None = None) -> Figure:
    """Each outcome against the varied key ``key``; runs that ended in NaN left out.

    Without ``color_by`` the grasp kept is blue, lost red. With it (another varied key) each point is coloured
    by that key's value (a colour bar gives the scale) and the grasp kept is a dot, lost a cross.
    """
    ok, n_diverged = _shown(records)
    x = np.array([float(r[key]) for r in ok], dtype=float)
    held = np.array([bool(r["contact_held"]) for r in ok], dtype=bool)
    outcomes = _outcomes(records)
    fig = Figure(figsize=(13 if color_by else 12, 3.6), layout="constrained")
    axes = fig.subplots(1, len(outcomes), sharex=True)
    c = None if color_by is None else np.array([float(r[color_by]) for r in ok], dtype=float)
    shade = {} if c is None or not c.size else {"cmap": _CMAP, "vmin": float(np.min(c)), "vmax": float(np.max(c))}
    for ax, (label, fn) in zip(axes, outcomes, strict=True):
        y = _values(ok, fn)
        if c is None:
            ax.scatter(x[held], y[held], s=10, color="tab:blue", label="grasp kept")
            ax.scatter(x[~held], y[~held], s=10, color="tab:red", label="grasp lost")
        else:
            ax.scatter(x[held], y[held], s=12, c=c[held], marker="o", **shade)
            ax.scatter(x[~held], y[~held], s=22, c=c[~held], marker="x", linewidths=1.0, **shade)
        ax.set_xlabel(key_label(key))
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if c is None:
        if axes[0].get_legend_handles_labels()[0]:
            axes[0].legend(fontsize=8)
    else:
        if shade:
            scale = ScalarMappable(Normalize(shade["vmin"], shade["vmax"]), cmap=_CMAP)
            fig.colorbar(scale, ax=list(axes), label=key_label(color_by), pad=0.01)
        marks = [Line2D([], [], color="0.3", marker="o", ls="none", ms=4, label="grasp kept"),
                 Line2D([], [], color="0.3", marker="x", ls="none", ms=5, label="grasp lost")]
        axes[0].legend(handles=marks, fontsize=8)
    title = f"outcome against {key}" + (f", coloured by {color_by}" if color_by else "")
    fig.suptitle(title + (f" ({n_diverged} runs that ended in NaN not shown)" if n_diverged else ""))
    return fig


def save_sweep_figures(records: list[dict], keys: list[str], out_dir: Path) -> list[Path]:
    """histograms.png and vs_<key>.png for every numeric varied key, coloured by the next other numeric key (if
    more than one is varied)."""
    out_dir = Path(out_dir)
    paths = [out_dir / "histograms.png"]
    plot_histograms(records).savefig(paths[0], dpi=_DPI)
    ok = [r for r in records if r["status"] == "ok"]
    numeric = [key for key in keys
               if ok and all(isinstance(r[key], int | float) and not isinstance(r[key], bool) for r in ok)]
    for i, key in enumerate(numeric):
        others = numeric[i + 1:] + numeric[:i]
        path = out_dir / f"vs_{key}.png"
        plot_against(records, key, color_by=others[0] if others else None).savefig(path, dpi=_DPI)
        paths.append(path)
    return paths
