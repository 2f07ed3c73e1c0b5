"""Parameter sweeps and Monte Carlo studies: many runs of one scenario with some values varied.

``--vary KEY=SPEC`` with SPEC one of

* a list ``[0.3, 0.5, 0.7]``, ``linspace(a, b, k)`` or ``range(a, b, step)`` (values on a grid), or
* a distribution ``uniform(a, b)``, ``normal(mean, std)``, ``loguniform(a, b)`` (sampled per run).

Grid keys form a Cartesian product; with distributions, each grid point gets ``n`` runs whose sampled
values come from ``numpy.random.default_rng(seed)`` in run order, key order. Runs are executed in chunks: the
local backend runs a chunk as one compiled batch over all cores (``closedchain.batch``), the Ray backend
sends chunks to Ray tasks. Finished chunks are appended to ``partial.csv``, so an interrupted sweep resumes
where it stopped; the final table is sorted by run number and does not depend on the backend or the chunking.
Spatial scenarios (``kind = "spatial"``) sweep the same way: their runs go through the same batch, and their rows
hold the spatial metrics (task errors x ... rz, the orientation error) under the same flattening.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import re
import shutil
import time
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .batch import batch_key, batchable, run_batch
from .metrics import compute_metrics
from .scenario import ScenarioError, apply_overrides, compile_scenario, raw_scenario, validate
from .sim import RECORD_NONE, run_system

_CALL = re.compile(r"^\s*([A-Za-z_-]+)\s*\((.*)\)\s*$")
DISTRIBUTIONS = ("uniform", "normal", "loguniform")
MAX_RUNS = 10_000_000
"""The most runs one sweep may have (its table of values lives in memory) [-]."""


@dataclass(frozen=True)
class Vary:
    """One varied key: grid ``values``, or a distribution ``dist`` with parameters ``args``."""

    key: str
    values: tuple[Any, ...] = ()
    dist: str | None = None
    args: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        return {"key": self.key, "values": list(self.values), "dist": self.dist, "args": list(self.args)}


def parse_vary(text: str) -> Vary:
    """Parse ``KEY=SPEC`` (see the module docstring); raise ScenarioError with what is allowed."""
    if "=" not in text:
        raise ScenarioError(f"--vary {text!r}: expected KEY=SPEC, e.g. object.mass=uniform(0.2,0.5)")
    key, _, spec = text.partition("=")
    key, spec = key.strip(), spec.strip()
    if not key:
        raise ScenarioError(f"--vary {text!r}: the key before '=' is missing, e.g. object.mass=uniform(0.2,0.5)")
    allowed = "a list [a, b, ...], linspace(a, b, k), range(a, b, step), uniform(a, b), normal(mean, std) or loguniform(a, b)"
    if spec.startswith("["):
        try:
            values = tomllib.loads(f"v = {spec}")["v"]
        except tomllib.TOMLDecodeError:
            raise ScenarioError(f"--vary {key}: {spec!r} is not a list; allowed: {allowed}") from None
        if not values:
            raise ScenarioError(f"--vary {key}: the list is empty")
        return Vary(key, tuple(values))
    m = _CALL.match(spec)
    if not m:
        raise ScenarioError(f"--vary {key}: cannot read {spec!r}; allowed: {allowed}")
    name = m.group(1).lower().replace("-", "").replace("_", "")
    try:
        args = tuple(float(a) for a in m.group(2).split(",") if a.strip())
    except ValueError:
        raise ScenarioError(f"--vary {key}: the arguments of {spec!r} must be numbers") from None
    if not all(math.isfinite(a) for a in args):
        raise ScenarioError(f"--vary {key}: the arguments of {spec!r} must be finite numbers")
    if name == "linspace" and len(args) == 3 and 1 <= args[2] <= MAX_RUNS and args[2] == int(args[2]):
        return Vary(key, tuple(float(v) for v in np.linspace(args[0], args[1], int(args[2]))))
    if name == "linspace" and len(args) == 3:
        raise ScenarioError(f"--vary {key}: linspace(a, b, k) needs a whole number k from 1 to {MAX_RUNS:,} "
                            f"(got {args[2]:g})")
    if name == "range" and len(args) == 3 and args[2] != 0:
        # like Python's range (stop excluded), robust to the rounding of float steps
        count = max(0, math.ceil((args[1] - args[0]) / args[2] - 1e-9))
        if count > MAX_RUNS:
            raise ScenarioError(f"--vary {key}: {spec} holds {count:.3g} values; at most {MAX_RUNS:,} are allowed")
        values = tuple(args[0] + i * args[2] for i in range(count))
        if not values:
            raise ScenarioError(f"--vary {key}: {spec} holds no values")
        return Vary(key, values)
    if name in DISTRIBUTIONS and len(args) == 2:
        lo, hi = args
        if name == "uniform" and not lo < hi:
            raise ScenarioError(f"--vary {key}: uniform(a, b) needs a < b")
        if name == "normal" and not hi > 0:
            raise ScenarioError(f"--vary {key}: normal(mean, std) needs std > 0")
        if name == "loguniform" and not 0 < lo < hi:
            raise ScenarioError(f"--vary {key}: loguniform(a, b) needs 0 < a < b")
        return Vary(key, dist=name, args=args)
    raise ScenarioError(f"--vary {key}: cannot read {spec!r}; allowed: {allowed}")


def run_table(varies: list[Vary], n: int, seed: int) -> list[dict[str, Any]]:
    """The values of every run, in run order."""
    grid_keys = [v for v in varies if v.dist is None]
    dist_keys = [v for v in varies if v.dist is not None]
    grid = list(itertools.product(*(v.values for v in grid_keys))) or [()]
    rng = np.random.default_rng(seed)
    rows = []
    for point in grid:
        for _ in range(n if dist_keys else 1):
            row = {v.key: value for v, value in zip(grid_keys, point, strict=True)}
            for v in dist_keys:
                a, b = v.args
                if v.dist == "uniform":
                    row[v.key] = float(rng.uniform(a, b))
                elif v.dist == "normal":
                    row[v.key] = float(rng.normal(a, b))
                else:
                    row[v.key] = float(math.exp(rng.uniform(math.log(a), math.log(b))))
            rows.append(row)
    return rows


def _overrides(values: dict[str, Any]) -> list[str]:
    return [f"{key}={json.dumps(value)}" for key, value in values.items()]


def flatten_metrics(metrics: dict) -> dict[str, Any]:
    """One table row from a metrics dict, planar (:func:`closedchain.metrics.summary_metrics`) or spatial
    (:func:`closedchain.spatial.run.spatial_metrics`): nested keys joined with '_' (``max_abs_error_x``,
    ``rms_error_rz``, ``contact_range_1_min``); events as count, first kind and time. A key only one kind of run
    has (the friction margins of rolling palms, the orientation error of a spatial run) is a column of that
    kind's rows only."""
    row: dict[str, Any] = {}
    for key in ("max_abs_error", "rms_error"):
        for name, value in metrics[key].items():
            row[f"{key}_{name}"] = value
    for key in ("max_position_error", "max_orientation_error", "max_abs_internal_force_error", "min_normal_force",
                "min_friction_margin", "max_tangential_ratio", "max_constraint_residual", "max_velocity_residual",
                "contact_held", "completed", "t_end"):
        if key in metrics:
            row[key] = metrics[key]
    for arm, (lo, hi) in metrics.get("contact_range", {}).items():
        row[f"contact_range_{arm}_min"] = lo
        row[f"contact_range_{arm}_max"] = hi
    events = metrics["events"]
    row["ended_in_nan"] = any(ev["kind"] == "nan" for ev in events)
    row["n_events"] = len(events)
    row["first_event"] = events[0]["kind"] if events else ""
    row["first_event_t"] = events[0]["t"] if events else None
    return row


def run_chunk(base: dict, values: list[dict[str, Any]], origin: str) -> list[dict[str, Any]]:
    """Run one chunk of a sweep (a list of value dicts); returns one row per run (without the run number).

    Runs that share a structure go through one compiled batch; others (MuJoCo plant, neural controller) run
    one by one through the ordinary loop. A value that makes the scenario invalid gives a row with status
    "invalid" and the message.
    """
    rows: list[dict[str, Any] | None] = [None] * len(values)
    systems = {}
    for i, vals in enumerate(values):
        try:
            systems[i] = compile_scenario(validate(apply_overrides(base, _overrides(vals)), origin))
        except ScenarioError as exc:
            rows[i] = {"status": "invalid", "message": str(exc).replace("\n", " ")}
    groups: dict[tuple, list[int]] = {}
    for i, system in systems.items():
        key = batch_key(system) if batchable(system) else ("single", i)
        groups.setdefault(key, []).append(i)
    for key, idx in groups.items():
        if key[0] == "single":
            results = [compute_metrics(run_system(systems[i], stride=RECORD_NONE)) for i in idx]
        else:
            results = run_batch([systems[i] for i in idx])
        for i, metrics in zip(idx, results, strict=True):
            rows[i] = {"status": "ok", "message": ""} | flatten_metrics(metrics)
    return rows  # type: ignore[return-value]


def _chunks(todo: list[int], size: int) -> Iterator[list[int]]:
    for start in range(0, len(todo), size):
        yield todo[start : start + size]


class SweepError(ScenarioError):
    """A sweep that cannot be started or resumed as asked."""


def _claim_sweep_folder(out_dir: Path) -> None:
    """Make ``out_dir`` a sweep folder, or refuse it: a non-empty folder must be one closedchain wrote."""
    from .output import MANIFEST, OutputError, check_output_folder, read_manifest

    manifest = read_manifest(out_dir)
    if not (out_dir / "sweep.json").is_file() and not (manifest and str(manifest.get("what", "")).startswith("sweep")):
        check_output_folder(out_dir)  # a new or empty folder
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        if read_manifest(out_dir) is None:
            manifest = {"writer": "closedchain", "what": "sweep (running)", "entries": ["sweep.json", "partial.csv"]}
            (out_dir / MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
    except OSError as exc:
        raise OutputError(f"--out {out_dir}: cannot write there ({exc.strerror or exc})") from None


PARTIAL_FIELDS = ["run", "row"]
"""Columns of partial.csv: the run number and its flattened metrics as JSON."""


def _read_partial(path: Path, n_runs: int) -> dict[int, dict[str, Any]]:
    """The finished runs in partial.csv, whatever state an interruption left it in.

    A file cut short by a kill (no header yet, a torn last line, a line of someone else's) loses only the lines
    that cannot be read: those runs are simply run again.
    """
    if not path.is_file():
        return {}
    done: dict[int, dict[str, Any]] = {}
    with open(path, newline="", encoding="utf-8", errors="replace") as fh:
        for fields in csv.reader(fh):
            if fields == PARTIAL_FIELDS or len(fields) != 2:
                continue
            try:
                run, row = int(fields[0]), json.loads(fields[1])
            except ValueError:  # json.JSONDecodeError is a ValueError
                continue
            if 0 <= run < n_runs and isinstance(row, dict):
                done[run] = row
    return done


def _rewrite_partial(path: Path, done: dict[int, dict[str, Any]]) -> None:
    """Write partial.csv anew (header and every readable run) in one step, so that appends start clean."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(PARTIAL_FIELDS)
        for run in sorted(done):
            writer.writerow([run, json.dumps(done[run])])
        fh.flush()
        os.fsync(fh.fileno())
    tmp.replace(path)


def run_sweep(
    scenario: str,
    varies: list[Vary],
    out_dir: Path,
    *,
    n: int = 100,
    seed: int = 0,
    overrides: list[str] | None = None,
    backend: str = "local",
    address: str | None = None,
    chunk_size: int = 64,
    keep_trajectories: list[int] | None = None,
    fresh: bool = False,
    progress: Callable[[int, int, float], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) a sweep and write its folder; returns the summary.

    Args:
        scenario: built-in name or TOML file; overrides: ``key=value`` settings for every run.
        varies: the varied keys; n: runs per grid point when distributions are varied; seed: their seed.
        out_dir: folder for sweep.json, partial.csv, runs.csv, runs.parquet, summary.json and figures.
        backend: "local" (compiled batches over all cores) or "ray" (chunks as Ray tasks; ``address`` of a
            running cluster, default a local Ray instance).
        chunk_size: runs per chunk (the unit of resuming and of Ray tasks).
        keep_trajectories: run numbers whose full run folders are written to ``runs/<run>/``.
        fresh: discard an earlier sweep in ``out_dir`` instead of resuming it.
        progress: called with (runs done, runs in all, runs per second).
    """
    if n < 1:
        raise SweepError(f"--n must be at least 1 (got {n})")
    if seed < 0:
        raise SweepError(f"--seed must be 0 or more (got {seed})")
    if backend not in ("local", "ray"):
        raise SweepError(f"--backend {backend!r}: allowed are local and ray")
    base = apply_overrides(raw_scenario(scenario), list(overrides or []))
    validate(base, scenario)  # the base scenario itself must be valid
    keys = [v.key for v in varies]
    if len(set(keys)) != len(keys):
        raise SweepError("--vary: each key may be varied once")
    grid = math.prod(len(v.values) for v in varies if v.dist is None)
    total = grid * (n if any(v.dist is not None for v in varies) else 1)
    if total > MAX_RUNS:
        raise SweepError(f"the sweep would have {total:,} runs; at most {MAX_RUNS:,} are allowed (fewer --n or grid values)")
    table = run_table(varies, n, seed)
    for i in keep_trajectories or []:  # before anything runs: a bad run number must not leave files behind
        if not 0 <= i < len(table):
            raise SweepError(f"--keep-trajectories: run {i} does not exist (the sweep has runs 0 ... {len(table) - 1})")
    for key in keys:  # a key that names no field fails here, before anything runs
        try:
            validate(apply_overrides(base, _overrides({key: table[0][key]})), scenario)
        except ScenarioError as exc:
            if "unknown field" in str(exc) or "index" in str(exc):
                raise SweepError(f"--vary {key}: {exc}") from None
    definition = {"scenario": scenario, "base": base, "vary": [v.as_dict() for v in varies], "n": n, "seed": seed,
                  "runs": len(table)}
    out_dir = Path(out_dir)
    _claim_sweep_folder(out_dir)
    def_path = out_dir / "sweep.json"
    partial_path = out_dir / "partial.csv"
    if fresh:
        def_path.unlink(missing_ok=True)
        partial_path.unlink(missing_ok=True)
    if def_path.is_file():
        if json.loads(def_path.read_text()) != json.loads(json.dumps(definition)):
            raise SweepError(f"{out_dir} holds another sweep (sweep.json differs); use another --out or --fresh")
    else:
        def_path.write_text(json.dumps(definition, indent=2) + "\n")
        partial_path.unlink(missing_ok=True)
    done = _read_partial(partial_path, len(table))
    _rewrite_partial(partial_path, done)
    todo = [i for i in range(len(table)) if i not in done]
    start = time.perf_counter()
    finished = 0

    def record(ids: list[int], rows: list[dict[str, Any]], fh, writer) -> None:
        nonlocal finished
        for i, row in zip(ids, rows, strict=True):
            done[i] = row
            writer.writerow([i, json.dumps(row)])
        fh.flush()
        os.fsync(fh.fileno())  # a chunk on disk is a chunk that a resumed sweep does not run again
        finished += len(ids)
        if progress:
            elapsed = max(time.perf_counter() - start, 1e-9)
            progress(len(done), len(table), finished / elapsed)

    with open(partial_path, "a", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        chunks = list(_chunks(todo, chunk_size))
        if progress:
            progress(len(done), len(table), 0.0)
        if backend == "local":
            for ids in chunks:
                record(ids, run_chunk(base, [table[i] for i in ids], scenario), fh, writer)
        else:
            _run_ray(base, table, chunks, scenario, address, lambda ids, rows: record(ids, rows, fh, writer))
    return finish_sweep(out_dir, scenario, base, varies, table, done, keep_trajectories or [])


def _run_ray(base, table, chunks, origin, address, on_result) -> None:
    try:
        import ray
    except ImportError:
        raise SweepError("--backend ray needs Ray: pip install 'closedchain[ray]'") from None
    started = False
    if not ray.is_initialized():
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(run_chunk)
        pending = {task.remote(base, [table[i] for i in ids], origin): ids for ids in chunks}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                on_result(pending.pop(ref), ray.get(ref))
    finally:
        if started:
            ray.shutdown()


def finish_sweep(out_dir: Path, scenario: str, base: dict, varies: list[Vary], table: list[dict],
                 done: dict[int, dict], keep: list[int]) -> dict[str, Any]:
    """Write runs.csv, runs.parquet, summary.json, figures and kept run folders from the finished rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .output import csv_cell, staged_folder
    from .sweep_figures import save_sweep_figures

    keys = [v.key for v in varies]
    metric_cols: list[str] = []
    for row in done.values():
        for col in row:
            if col not in metric_cols:
                metric_cols.append(col)
    columns = ["run", *keys, *metric_cols]
    records = [{"run": i, **table[i], **done[i]} for i in sorted(done)]
    with staged_folder(out_dir, overwrite=True, what=f"sweep of {scenario}") as tmp:
        shutil.copy2(out_dir / "sweep.json", tmp / "sweep.json")  # the definition stays with the table
        with open(tmp / "runs.csv", "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=columns, extrasaction="ignore")
            writer.writeheader()
            for rec in records:
                writer.writerow({c: csv_cell(rec.get(c)) for c in columns})
        arrays = {c: [rec.get(c) for rec in records] for c in columns}
        pq.write_table(pa.table(arrays), tmp / "runs.parquet")
        summary = summarize(records, keys)
        try:
            save_sweep_figures(records, keys, tmp)
        except Exception as exc:  # a figure must never cost the table: say so in the summary instead
            summary["figures_error"] = f"{type(exc).__name__}: {exc}"
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False, default=str) + "\n")
        for i in keep:
            if not 0 <= i < len(table):
                raise SweepError(f"--keep-trajectories: run {i} does not exist (0 ... {len(table) - 1})")
            system = compile_scenario(validate(apply_overrides(base, _overrides(table[i])), scenario))
            _write_kept_run(system, tmp / "runs" / str(i))
    return summary


def _write_kept_run(system, folder: Path) -> None:
    """The full run folder of one run of a sweep, written as ``closedchain run`` writes it (its record_every)."""
    if getattr(system.scenario, "kind", "planar") == "spatial":
        from .spatial.controllers import simulate_system
        from .spatial.output import write_spatial_run

        result, controller = simulate_system(system)
        write_spatial_run(result, system, folder, controller=controller)
    else:
        from .output import write_run

        write_run(run_system(system), system, folder)


def diverged(row: dict) -> bool:
    """Whether a sweep row's run ended in a non-finite state (its error metrics then describe the blow-up)."""
    return bool(row.get("ended_in_nan"))


def summarize(records: list[dict], keys: list[str]) -> dict[str, Any]:
    """Success rate of keeping the grasp and percentiles of the errors over the valid runs.

    Runs that ended in NaN are counted (``diverged_runs``) and left out of the percentiles, whose values they
    would swamp; non-finite metric values are counted per metric and left out too.
    """
    ok = [r for r in records if r["status"] == "ok"]
    out: dict[str, Any] = {"runs": len(records), "valid_runs": len(ok), "invalid_runs": len(records) - len(ok),
                           "varied": keys}
    if not ok:
        return out
    out["grasp_kept_rate"] = sum(bool(r["contact_held"]) for r in ok) / len(ok)
    out["completed_rate"] = sum(bool(r["completed"]) for r in ok) / len(ok)
    out["diverged_runs"] = sum(diverged(r) for r in ok)
    steady = [r for r in ok if not diverged(r)]
    out["non_finite_values"] = {}
    for key in ("max_position_error", "max_orientation_error", "max_abs_internal_force_error", "min_friction_margin",
                "max_constraint_residual"):
        vals = np.array([r[key] for r in steady if r.get(key) is not None], dtype=float)
        finite = vals[np.isfinite(vals)]
        if vals.size - finite.size:
            out["non_finite_values"][key] = int(vals.size - finite.size)
        if finite.size:
            out[f"{key}_percentiles"] = _percentiles(finite)
    return out


def _percentiles(values: np.ndarray) -> dict[str, float]:
    return {f"p{q}": float(np.percentile(values, q)) for q in (5, 25, 50, 75, 95)} | {
        "min": float(values.min()), "max": float(values.max())}
