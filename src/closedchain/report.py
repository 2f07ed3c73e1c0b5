"""The reproduction reports (``report.md``): what was run, a table of every run's metrics next to the
paper's claims, and the figures; for the planar paper (:func:`write_report`) and for its general case in space
(:func:`write_spatial_report`). Every number is read from the metrics.json files in the same folder."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from . import paper
from .compare import friction_prediction, seconds_text

FIGURES = [  # {hold}: the control interval of the runs, e.g. 10 ms
    ("fig5_x_error.png", "Fig. 5: object position error in x"),
    ("fig6_y_error.png", "Fig. 6: object position error in y"),
    ("fig7_force_error_robot1.png", "Fig. 7: contact-force error of robot 1 (F12). The sawtooth of period {hold} is "
     "the control's zero-order hold: the torque is held over each {hold} control interval, so the error grows within "
     "each hold and is corrected at each sample"),
    ("fig8_force_error_robot2.png", "Fig. 8: contact-force error of robot 2 (F21)"),
    ("learning_curve.png", "learning curve of the neural compensator"),
    ("friction_margins.png", "friction margins of both contacts"),
    ("object_path.png", "object path"),
]


def _g(value: float) -> str:
    """Four significant digits, without a negative zero."""
    text = f"{value:.4g}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def _mm(value: float) -> str:
    return f"{value * 1e3:.3f}"


def run_labels(trials: int) -> list[tuple[str, str]]:
    """(folder, label) of every run of the reproduction, in the report's order."""
    runs = [("ct-perfect", "CT, perfect model"), ("ct-half", "CT, half model")]
    return runs + [(f"nn-trial-{k}", f"CT + NN, trial {k}") for k in range(1, trials + 1)]


def _runs(folder: Path, trials: int) -> list[tuple[str, str]]:
    """The runs of :func:`run_labels` whose metrics.json is in ``folder``."""
    return [(key, label) for key, label in run_labels(trials) if (folder / key / "metrics.json").is_file()]


def _read(folder: Path, key: str) -> dict | None:
    """The metrics.json of run folder ``folder/key`` (None where it has none)."""
    path = folder / key / "metrics.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _toml(folder: Path, key: str) -> dict | None:
    """The scenario.toml of run folder ``folder/key`` (None where it has none)."""
    path = folder / key / "scenario.toml"
    return tomllib.loads(path.read_text()) if path.is_file() else None


def _scenario_line(folder: Path, key: str) -> str:
    sc = _toml(folder, key)
    ctrl = sc["controller"]
    sim = sc["simulation"]
    text = (
        f"`{key}/scenario.toml`: scenario `{sc['name']}`, controller `{ctrl['type']}`, est_scale {ctrl['est_scale']}, "
        f"Kp {ctrl['kp']}, Kd {ctrl['kd']}, f_d {ctrl['f_d']} N, {sim['duration']} s at h = {sim['h']} s, "
        f"control every {sim['dt_ctrl']} s (zero-order hold), mu = {sc['contact']['mu']}"
    )
    if ctrl["type"] == "computed_torque_nn":
        nn = ctrl["nn"]
        text += (
            f"; net {len(nn['inputs']) * 3 + int(nn['force_input'])} inputs + bias, {nn['hidden']} hidden, "
            f"eta {nn['eta']}, tau_s {nn['tau_scale']} N m, seed {nn['seed']}, training error `{nn['training_error']}`"
        )
    return text


def write_report(folder: Path, *, trials: int) -> Path:
    """Write ``folder/report.md`` from the run folders and figures already in ``folder``."""
    folder = Path(folder)
    runs = _runs(folder, trials)
    metrics = {key: _read(folder, key) for key, _ in runs}
    lines = ["# Reproduction of Pajaziti & Kopacek (IFAC 1998)", ""]
    lines += [
        "Two planar 3-R arms hold a disc between their flat palms (docs/model.md). The object follows a straight-line",
        "simple harmonic motion of 0.3 m amplitude at 1 Hz while the squeeze F12 is held at 40 N. Three controllers",
        "are compared: computed torque (CT) with a perfect model; CT with every inertial parameter at half its",
        f"true value; and the same half-model CT with the online back-propagation compensator, over {trials} trials",
        "from the same start with the weights kept between trials.",
        "",
        "## What was run",
        "",
    ]
    shown = {"ct-perfect", "ct-half", "nn-trial-1"}
    lines += [f"* {_scenario_line(folder, key)}" for key, _ in runs if key in shown]
    if trials > 1:
        lines.append(f"* `nn-trial-2` ... `nn-trial-{trials}`: the same as `nn-trial-1`, each starting from the weights the previous trial ended with (`nn_weights_initial.npz` in each folder).")
    lines += ["", "## Results", ""]
    lines += [_header("run", ["contact held"]), "|---|" + "---:|" * len(METRIC_COLUMNS) + "---|"]
    for key, label in runs:
        m = metrics[key]
        lines.append(_row(label, _metric_cells(m) + [_yes(m["contact_held"])]))
    claim_pos = paper.POSITION_CLAIM_M
    claim_force = paper.FORCE_CLAIM_N
    lines += [
        "",
        f"The paper's claims: position errors about {paper.POSITION_FRACTION * 100:.1f} % of the {paper.AMPLITUDE_M} m "
        f"amplitude ({claim_pos * 1e3:.1f} mm) and contact-force errors about {paper.FORCE_FRACTION * 100:.1f} % of "
        f"{paper.FORCE_N:.0f} N "
        f"({claim_force:.2f} N), with both arms keeping their contacts.",
        "",
        "## Where this reproduction stands",
        "",
    ]
    nn_keys = [k for k, _ in runs if k.startswith("nn-trial-")]
    scenario = _toml(folder, nn_keys[-1]) if nn_keys else None
    lines += _assessment(runs, metrics, claim_pos, claim_force, scenario)
    lines += _beyond_lines(folder, trials, metrics.get(f"nn-trial-{trials}"))
    lines += _mujoco_lines(folder, trials)
    lines += ["", "## Figures", ""]
    first = _toml(folder, runs[0][0]) if runs else None
    hold = f"{first['simulation']['dt_ctrl'] * 1e3:g} ms" if first else "one control interval"
    for name, caption in FIGURES:
        caption = caption.format(hold=hold)
        if (folder / name).is_file():
            lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    for name, caption in BEYOND_FIGURES:
        if (folder / name).is_file():
            lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    if (folder / "animation.gif").is_file():
        lines += ["![the arms and the object over one cycle, final NN trial](animation.gif)", ""]
    lines += [
        "Data: every run folder holds `trajectory.csv` (every 1 ms step), `metrics.json` and the resolved",
        "`scenario.toml`; `learning_curve.csv` lists the max and RMS errors of each trial.",
        "",
    ]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


METRIC_COLUMNS = ("max abs e_x [mm]", "max abs e_y [mm]", "max abs e_psi [mrad]", "max abs e_phi1 [mrad]",
                  "max abs e_phi2 [mrad]", "RMS e_x [mm]", "RMS e_y [mm]", "max abs(F12 - 40) robot 1 [N]",
                  "max abs(F21 - 40) robot 2 [N]", "max abs(F12 - 40), interval means [N]", "min N [N]",
                  "min friction margin [N]")
"""The metric columns of every run table, on either plant (cells: :func:`_metric_cells`)."""


def _num(value: float | None, scale: float = 1.0) -> str:
    return "-" if value is None else _g(value * scale)


def _metric_cells(m: dict) -> list[str]:
    """A run's :data:`METRIC_COLUMNS`, read from its metrics.json."""
    e, r = m["max_abs_error"], m["rms_error"]
    sq = m.get("max_abs_squeeze_error") or {}
    return [_mm(e["x"]), _mm(e["y"]), _mm(e["psi"]), _mm(e["phi_1"]), _mm(e["phi_2"]), _mm(r["x"]), _mm(r["y"]),
            _num(sq.get("1")), _num(sq.get("2")), _num(m.get("max_abs_internal_force_error_interval")),
            _num(m["min_normal_force"]), _num(m["min_friction_margin"])]


def _header(first: str, extra: list[str], columns: tuple[str, ...] = METRIC_COLUMNS) -> str:
    return "| " + " | ".join([first, *columns, *extra]) + " |"


def _row(label: str, cells: list[str]) -> str:
    return "| " + " | ".join([label, *cells]) + " |"


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


CONE_EDGE_N = 1e-9
"""A friction margin mu N - |T| within this of 0 is the cone's edge [N]: the rounding of mu N - |T| at forces of
tens of newtons is about 1e-14 N."""


BEYOND = "beyond"
"""The folder of the runs that go beyond the paper under its 10 ms hold (docs/controllers.md)."""
BEYOND_RUNS = {"hold-aware-perfect": "hold-aware CT, perfect model",
               "hold-aware-ilc": "hold-aware CT + ILC, half model"}
"""Under ``beyond/``, folder -> label: hold-aware computed torque with a perfect model, and on the half model
plus ILC (the last of the trials)."""

BEYOND_FIGURES = [
    ("beyond_fig5_x_error.png", "Fig. 5 beyond the paper: object position error in x"),
    ("beyond_fig6_y_error.png", "Fig. 6 beyond the paper: object position error in y"),
    ("beyond_fig7_force_error_robot1.png", "Fig. 7 beyond the paper: contact-force error of robot 1 (F12)"),
    ("beyond_fig8_force_error_robot2.png", "Fig. 8 beyond the paper: contact-force error of robot 2 (F21)"),
]


def _beyond_lines(folder: Path, trials: int, paper_nn: dict | None) -> list[str]:
    """The section on the controllers that beat the paper under its 10 ms hold, from ``beyond/*/metrics.json``."""
    perfect_key, ilc_key = BEYOND_RUNS
    runs = [(perfect_key, BEYOND_RUNS[perfect_key]), (ilc_key, f"{BEYOND_RUNS[ilc_key]}, trial {trials}")]
    found = [(k, label) for k, label in runs if (folder / BEYOND / k / "metrics.json").is_file()]
    if not found:
        return []
    out = [
        "",
        "## Beyond the paper, under the same 10 ms hold",
        "",
        "The paper's law is exact only at each sample; over the 10 ms its torque is held, the motion moves on. The",
        "hold-aware form of computed torque solves the same law for the middle of each hold (docs/controllers.md),",
        "and iterative learning control (ILC) learns the half model's repeating error over the same trials the",
        f"network gets, as a feed-forward torque per sample (`beyond/`: the perfect-model run and the last of {trials}",
        "ILC trials).",
        "",
        _header("run", ["contact held"]),
        "|---|" + "---:|" * len(METRIC_COLUMNS) + "---|",
    ]
    if paper_nn is not None:
        out.append(_row(f"the paper's CT + NN, trial {trials} (above)",
                        _metric_cells(paper_nn) + [_yes(paper_nn["contact_held"])]))
    beyond = {key: _read(folder / BEYOND, key) for key, _ in found}
    for key, label in found:
        m = beyond[key]
        out.append(_row(label, _metric_cells(m) + [_yes(m["contact_held"])]))
    claim = paper.POSITION_CLAIM_M
    out.append("")
    for key, label in found:
        m = beyond[key]
        ratio = claim / _pos(m)
        verdict = f"{ratio:.1f} times below" if ratio > 1 else f"{1 / ratio:.1f} times above"
        out.append(f"* {label}: {_mm(_pos(m))} mm, {verdict} the paper's {claim * 1e3:.1f} mm; contact force within "
                   f"{_g(m['max_abs_squeeze_error']['1'])} N of {paper.FORCE_N:.0f} N (paper: about "
                   f"{paper.FORCE_CLAIM_N:.2f} N); grasp {'held' if m['contact_held'] else 'not held'}.")
    return out


def _mujoco_lines(folder: Path, trials: int) -> list[str]:
    runs = _runs(folder / "mujoco", trials)
    if not runs:
        return []
    extra = ["slip palm 1 [mm]", "slip palm 2 [mm]", "longest contact loss [ms]", "contact held"]
    out = [
        "",
        "## The same controllers on MuJoCo",
        "",
        "The same runs again with MuJoCo as the plant (`mujoco/`): the scenario exported to MJCF, palms as boxes",
        "in real contact with the disc, Coulomb friction mu = 0.1, soft contacts with the settings of",
        "`docs/mujoco.md` (chosen so that the perfect-model run agrees on both plants). Our plant only *checks*",
        "the friction cone; here the palms can really slip or lose contact. Every cell is read from the run's",
        "`mujoco/<run>/metrics.json`, by the same definitions as on our plant: *contact held* is its",
        "`contact_held` (the run completed and no contact was lost, left the friction cone or ran off a palm).",
        "",
        _header("run (MuJoCo)", extra),
        "|---|" + "---:|" * (len(METRIC_COLUMNS) + len(extra) - 1) + "---|",
    ]
    verdicts = []
    notes: list[str] = []
    for key, label in runs:
        m = _read(folder / "mujoco", key)
        slip = m["slip_distance"]
        loss = max(m["longest_contact_loss"].values())
        verdicts.append((label, m["contact_held"]))
        if not m["completed"]:
            notes.append(f"{label}: the run stopped at t = {m['t_end']:.3f} s, where MuJoCo's state diverged "
                         "(the disc had left the palms).")
        margin = m["min_friction_margin"]
        if margin is not None and abs(margin) <= CONE_EDGE_N:
            notes.append(f"{label}: the smallest friction margin, {_g(margin)} N, is zero to rounding: a palm slid "
                         "with its tangential force on the edge of the friction cone (|T| = mu N). MuJoCo's "
                         "Coulomb friction caps |T| at mu N while a palm slides, so there the margin stays at 0 "
                         "instead of going below it; the slip columns say how far the palms slid.")
        out.append(_row(label, _metric_cells(m) + [_num(slip["1"], 1e3), _num(slip["2"], 1e3),
                                                   f"{loss * 1e3:.0f}", _yes(m["contact_held"])]))
    held_runs = [label for label, held in verdicts if held]
    lost_runs = [label for label, held in verdicts if not held]
    out.append("")
    out += [f"* {note}" for note in notes] + ([""] if notes else [])
    if lost_runs:
        out.append(f"With mu = 0.1 the grasp does not hold in: {', '.join(lost_runs)}.")
    if held_runs:
        out.append(f"It holds in: {', '.join(held_runs)}.")
    out += _friction_lines(folder, runs)
    return out


def _friction_lines(folder: Path, runs: list[tuple[str, str]]) -> list[str]:
    """Our plant's friction-cone events as a prediction of where MuJoCo's palms slide
    (:func:`closedchain.compare.friction_prediction`), for every run that exists on both plants."""
    pairs = [(key, label) for key, label in runs if (folder / key / "metrics.json").is_file()]
    if not pairs:
        return []
    out = [
        "",
        "### Friction: our plant's prediction against MuJoCo",
        "",
        "Our plant keeps the palms rolling and flags where the tangential force would leave the friction cone",
        "(`friction_cone` in its metrics.json); MuJoCo lets them slide (`slip`: palm speed above",
        "`mujoco.slip_tol`). Same verdict: our plant leaves the cone at a palm exactly when MuJoCo's palm slides.",
        "",
        "| run | palm | our plant leaves the cone at [s] | MuJoCo's palm slides from [s] | MuJoCo slip [mm] "
        "| MuJoCo contact lost at [s] | same verdict |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    lags, agree, total = [], 0, 0
    for key, label in pairs:
        rigid = _read(folder, key)
        mj = _read(folder / "mujoco", key)
        for row in friction_prediction(rigid, mj):
            total += 1
            agree += row["agree"]
            cone, slides, lost = row["rigid_leaves_cone_t"], row["mujoco_slips_t"], row["mujoco_contact_lost_t"]
            if cone is not None and slides is not None:
                lags.append(slides - cone)
            out.append(_row(label, [str(row["palm"]), seconds_text(cone), seconds_text(slides),
                                    _num(row["mujoco_slip_distance"], 1e3), seconds_text(lost), _yes(row["agree"])]))
    out += ["", f"The two plants give the same verdict for {agree} of {total} palms."]
    if lags:
        out[-1] += (f" Where both slide, MuJoCo's palm starts {min(lags) * 1e3:.0f} to {max(lags) * 1e3:.0f} ms after "
                    "our plant leaves the cone.")
    return out


def _pos(m: dict) -> float:
    return m["max_position_error"]


def _assessment(runs: list[tuple[str, str]], metrics: dict, claim_pos: float, claim_force: float,
                scenario: dict | None) -> list[str]:
    keys = [k for k, _ in runs]
    out = []
    perfect, half = metrics.get("ct-perfect"), metrics.get("ct-half")
    nn_keys = [k for k in keys if k.startswith("nn-trial-")]
    if perfect:
        out.append(
            f"* **Perfect model.** The largest position error is {_mm(_pos(perfect))} mm "
            f"({_pos(perfect) / paper.AMPLITUDE_M * 100:.2f} % of the amplitude): with the 10 ms zero-order hold even the exact "
            "model lags the fast trajectory, so the hold, not the model, sets this floor (docs/model.md §9)."
        )
    if half:
        held = "keep" if half["contact_held"] else "do not keep"
        out.append(
            f"* **Half model.** The error grows to {_mm(_pos(half))} mm; the palms {held} their contacts inside the "
            f"friction cone (smallest margin {half['min_friction_margin']:.3f} N)."
        )
    if nn_keys:
        first, last = metrics[nn_keys[0]], metrics[nn_keys[-1]]
        all_held = all(metrics[k]["contact_held"] for k in nn_keys)
        line = (
            f"* **Neural compensator.** Trial 1 reaches {_mm(_pos(first))} mm, the last trial {_mm(_pos(last))} mm "
            f"({_pos(last) / paper.AMPLITUDE_M * 100:.2f} % of the amplitude)"
        )
        if half:
            line += f", {_pos(half) / _pos(last):.1f} times smaller than the half-model CT"
        if perfect:
            rel = _pos(last) / _pos(perfect)
            line += f" and {rel:.2f} times the perfect-model CT's error"
        line += ". " + ("Every NN trial keeps both contacts inside the friction cone." if all_held else
                        "Not every NN trial keeps both contacts inside the friction cone (see the table).")
        out.append(line)
        reached = _pos(last) <= claim_pos
        out.append(
            f"* **Against the paper.** The paper's {claim_pos * 1e3:.1f} mm is "
            + ("reached" if reached else "not reached")
            + f" by the last trial ({_mm(_pos(last))} mm). "
            + (
                "The paper does not say how it sampled or integrated; with a 10 ms hold on this trajectory a "
                "floor of a few mm is expected for any controller that ignores the hold."
                if not reached else ""
            )
        )
        f1 = last.get("max_abs_squeeze_error", {}).get("1")
        f2 = last.get("max_abs_squeeze_error", {}).get("2")
        if f1 is not None and scenario is not None:
            mass = scenario["object"]["mass"]
            accel = abs(scenario["trajectory"]["amplitude"]) * scenario["trajectory"]["omega"] ** 2
            f_d = scenario["controller"]["f_d"]
            out.append(
                f"* **Contact forces.** Robot 1's critical force stays within {f1:.3f} N of {f_d:g} N in the last "
                f"trial (paper: about {claim_force:.2f} N). Robot 2's squeeze F21 = -lam_2 . e12 differs from F12 by "
                f"the force that accelerates the {mass:g} kg object along e12 (up to {mass:g} kg x {accel:.1f} m/s^2 = "
                f"{mass * accel:.1f} N), so its error ({f2:.3f} N) cannot be small for any controller: F12, the "
                "critical force of the model, is what is controlled."
            )
    return out


# --- the paper's general case in space (closedchain reproduce spatial) -----------------------------------------------

SPATIAL_FIGURE_RUNS = "figures"
"""The folder of the spatial reproduction's run figures, one folder per drawn run (its key, e.g. ``ct-half``)."""
SPATIAL_LEARNING_CURVES = {"nn": "learning_curve.png", "beyond": "beyond_learning_curve.png"}
"""The spatial reproduction's learning-curve figures: the paper's net and the learner beyond it."""

SPATIAL_COLUMNS = ("max position error [mm]", "max orientation error [mrad]", "RMS e_x [mm]", "RMS e_y [mm]",
                   "RMS e_z [mm]", "max abs(y - y_d) [N, N m]", "max abs(y - y_d), interval means [N, N m]",
                   "max weld residual abs(g) [m, rad]", "max abs(A nu) [m/s, rad/s]", "completed", "grasp held")
"""The columns of every spatial run table (cells: :func:`_spatial_cells`)."""


def spatial_beyond_key(learner: str) -> str:
    """The folder under ``beyond/`` of a spatial learner's last trial on the half model, e.g. ``ilc-half``."""
    return f"{learner}-half"


def spatial_run_labels(trials: int, learner: str) -> list[tuple[str, str]]:
    """(folder, label) of every run of the spatial reproduction on our chain, in the report's order (the folders
    of the MuJoCo runs are the first ``2 + trials`` under ``mujoco/``)."""
    return run_labels(trials) + [(f"{BEYOND}/{spatial_beyond_key(learner)}", f"CT + {learner.upper()}, trial {trials}")]


def _spatial_cells(m: dict) -> list[str]:
    """A spatial run's :data:`SPATIAL_COLUMNS`, read from its metrics.json."""
    r = m["rms_error"]
    return [_mm(m["max_position_error"]), _mm(m["max_orientation_error"]), _mm(r["x"]), _mm(r["y"]), _mm(r["z"]),
            _num(m["max_abs_internal_force_error"]), _num(m["max_abs_internal_force_error_interval"]),
            _num(m["max_constraint_residual"]), _num(m["max_velocity_residual"]), _yes(m["completed"]),
            _yes(m["contact_held"])]


def _spatial_table(first: str, rows: list[tuple[str, dict]]) -> list[str]:
    return [_header(first, [], SPATIAL_COLUMNS), "|---|" + "---:|" * (len(SPATIAL_COLUMNS) - 2) + "---|---|",
            *(_row(label, _spatial_cells(m)) for label, m in rows)]


def _sines(terms: list[dict], unit: str) -> str:
    return " + ".join(f"{t['amplitude']:g} {unit} sin({t['omega']:.4g} t + {t['phase']:.4g})" for t in terms) or "0"


def _amplitude(terms: list[dict]) -> float:
    """The largest value a sum of sine terms can reach [m or rad]: the sum of their amplitudes."""
    return sum(abs(t["amplitude"]) for t in terms)


def _spatial_setup(sc: dict, trials: int, learner: str, learner_sc: dict | None, nn_sc: dict | None) -> list[str]:
    """The "What was run" lines, from the perfect-model run's scenario.toml (and the learners')."""
    ctrl, sim, obj, tr = sc["controller"], sc["simulation"], sc["object"], sc["trajectory"]
    arms = sc["arms"]
    out = [f"* Scenario `{sc['name']}` ({sc['description']}); gravity {sc['gravity']} m/s^2."]
    for a, arm in enumerate(arms, start=1):
        out.append(f"* Arm {a}: `{arm.get('urdf', 'joints')}`, {len(arm['q0'])} joints, base at "
                   f"{arm['base_position']} m, base roll-pitch-yaw {[round(v, 4) for v in arm['base_rpy']]} rad, "
                   f"start q0 {arm['q0']}.")
    out.append(f"* Object: a box of {obj['mass']:g} kg, edges {obj['size']} m, welded to both arms' last links "
               f"(6 constraint rows each: {6 * len(arms)} in all, 6 of them for the object's motion, "
               f"{6 * len(arms) - 6} internal wrench coordinates y = C^T lam).")
    if tr.get("move") is None and tr.get("turn") is None:
        out.append(f"* Trajectory, relative to the start pose: x = {_sines(tr['x'], 'm')}, y = {_sines(tr['y'], 'm')}, "
                   f"z = {_sines(tr['z'], 'm')}; a turn about the world axis {tr['axis']} by "
                   f"{_sines(tr['angle'], 'rad')}.")
    out.append(f"* Control: object-space computed torque, Kp {ctrl['kp_pos']:g} 1/s^2 and Kd {ctrl['kd_pos']:g} 1/s "
               f"(position), {ctrl['kp_rot']:g} and {ctrl['kd_rot']:g} (orientation); desired internal wrenches "
               f"y_d = {ctrl['y_d']} [N, N m] (the 4th the squeeze along the grasp line); every {sim['dt_ctrl']:g} s "
               f"({sim['dt_ctrl'] * 1e3:g} ms, the torque held over each interval); plant RK4 at h = {sim['h']:g} s "
               f"for {sim['duration']:g} s.")
    out.append("* Runs: `ct-perfect` (est_scale 1), `ct-half` (every inertial parameter of the model at half its "
               f"true value, est_scale 0.5), `nn-trial-1` ... `nn-trial-{trials}` (the half model plus the paper's "
               f"online-trained net, weights kept from trial to trial), `{BEYOND}/{spatial_beyond_key(learner)}` "
               f"(the last of {trials} trials of the half model plus {learner.upper()}).")
    if nn_sc is not None:
        nn = nn_sc["controller"]["nn"]
        out.append(f"* The net (`nn-trial-1/scenario.toml`): {nn['hidden']} hidden units, eta {nn['eta']:g}, tau_s "
                   f"{nn['tau_scale']:g} N m, seed {nn['seed']}, inputs {nn['inputs']} and the force error "
                   f"{'on' if nn['force_input'] else 'off'}, training error `{nn['training_error']}`.")
    if learner_sc is not None and learner == "ilc":
        out.append(f"* ILC (`{BEYOND}/{spatial_beyond_key(learner)}/scenario.toml`): a feed-forward torque per "
                   f"control sample, learned over the trials with gain {learner_sc['controller']['ilc']['gain']:g} "
                   "(docs/spatial.md).")
    return out


def write_spatial_report(folder: Path, *, trials: int, learner: str) -> Path:
    """Write ``folder/report.md`` of the spatial reproduction from the run folders and figures in ``folder``."""
    folder = Path(folder)
    runs = [(key, label, m) for key, label in spatial_run_labels(trials, learner)
            if (m := _read(folder, key)) is not None]
    metrics = {key: m for key, _, m in runs}
    sc = _toml(folder, "ct-perfect") or _toml(folder, runs[0][0])
    beyond_key = f"{BEYOND}/{spatial_beyond_key(learner)}"
    lines = [
        "# The paper's general case in space: two 6-joint arms holding one box", "",
        "Pajaziti & Kopacek (1998) state their controller for arms in space: each arm holds the object with six",
        "constraints, two 6-joint arms give 12 torques for the object's 6 coordinates, and the 6 surplus inputs set",
        "the internal forces. Their simulation, and `closedchain reproduce paper`, specialise it to two planar arms.",
        "This report runs the general case (`closedchain reproduce spatial`) with the paper's three controllers and",
        "one learner beyond them. Every number here is read from the `metrics.json` of the run it names, the",
        "definitions those runs wrote (docs/spatial.md): the position error is the largest |p_d - p| component, the",
        "orientation error the largest component of log(R_d R^T), the internal-wrench error the largest",
        "|y - y_d| over the six coordinates; a weld cannot slip, so *grasp held* is *completed* (the run reached its",
        "end with finite states and no event).", "",
        "## What was run", "",
    ]
    if sc is not None:
        lines += _spatial_setup(sc, trials, learner, _toml(folder, beyond_key), _toml(folder, "nn-trial-1"))
    lines += ["", "## Results on our plant", ""]
    lines += _spatial_table("run", [(label, m) for _, label, m in runs])
    lines += _spatial_learning_lines(folder, trials, learner, metrics)
    lines += _spatial_beyond_lines(metrics, trials, learner)
    lines += _spatial_claims(metrics, sc, trials, learner)
    lines += _spatial_mujoco_lines(folder, trials, metrics)
    lines += ["", "## Figures", ""]
    for name, caption in ((SPATIAL_LEARNING_CURVES["nn"], "learning curve of the paper's net (half model)"),
                          (SPATIAL_LEARNING_CURVES["beyond"], f"learning curve of {learner.upper()} (half model)")):
        if (folder / name).is_file():
            lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    labels = dict(spatial_run_labels(trials, learner))
    labels[f"mujoco/nn-trial-{trials}"] = f"CT + NN, trial {trials}, MuJoCo"
    for key, label in labels.items():
        for file, what in (("task_errors.png", "position and orientation errors"),
                           ("internal_wrenches.png", "internal wrenches y against y_d"),
                           ("snapshots.png", "the arms and the box at five instants")):
            path = f"{SPATIAL_FIGURE_RUNS}/{key}/{file}"
            if (folder / path).is_file():
                lines += [f"![{label}: {what}]({path})", "", f"*{label}: {what}*", ""]
    lines += [
        "Data: every run folder holds `trajectory.csv` (every plant step), `metrics.json` and the resolved",
        "`scenario.toml` (with what a learner started from: `closedchain run <folder>/scenario.toml` reruns it);",
        "`learning_curve.csv` and `beyond/*-learning_curve.csv` list each trial's max and RMS errors.", "",
    ]
    path = folder / "report.md"
    path.write_text("\n".join(lines))
    return path


def _spatial_learning_lines(folder: Path, trials: int, learner: str, metrics: dict) -> list[str]:
    """The learning curves: the net's trials are rows of the table above; the learner's, from its CSV."""
    key = spatial_beyond_key(learner)
    csv_path = folder / BEYOND / f"{key}-learning_curve.csv"
    out = ["", "## Learning over trials", ""]
    first, last = metrics.get("nn-trial-1"), metrics.get(f"nn-trial-{trials}")
    if first and last:
        out.append(f"The paper's net: {_mm(first['max_position_error'])} mm in trial 1, "
                   f"{_mm(last['max_position_error'])} mm in trial {trials} (the `nn-trial-<k>` rows above).")
    if csv_path.is_file():
        rows = [line.split(",") for line in csv_path.read_text().splitlines()]
        head, body = rows[0], rows[1:]
        names = [n for n in head if n.startswith("max_")]
        out += ["", f"{learner.upper()} on the half model, per trial (`{BEYOND}/{key}-learning_curve.csv`, the maxima "
                "each trial's metrics hold; lengths in mm, angles in mrad):", "",
                "| trial | " + " | ".join(f"max abs e_{n[4:]}" for n in names) + " |",
                "|---:|" + "---:|" * len(names)]
        for row in body:
            cells = dict(zip(head, row, strict=True))
            out.append(_row(cells["trial"], [_mm(float(cells[n])) for n in names]))
    return out


def _spatial_beyond_lines(metrics: dict, trials: int, learner: str) -> list[str]:
    """The learner beyond the paper against the paper's net, both after ``trials`` trials on the half model."""
    key = f"{BEYOND}/{spatial_beyond_key(learner)}"
    mine, net, half = metrics.get(key), metrics.get(f"nn-trial-{trials}"), metrics.get("ct-half")
    if mine is None:
        return []
    out = ["", f"## Beyond the paper: {learner.upper()} on the half model", "",
           f"`{key}/` is the last of {trials} trials of {learner.upper()} on the half model, run as `closedchain train "
           f"--learner {learner}` runs them: the spatial learner whose last trial came closest to the desired motion",
           "when the learners were measured against each other (docs/spatial.md, \"closedchain reproduce spatial\").",
           "",
           f"* {learner.upper()}, trial {trials}: {_mm(mine['max_position_error'])} mm and "
           f"{_mm(mine['max_orientation_error'])} mrad, internal wrenches within "
           f"{_num(mine['max_abs_internal_force_error'])} N, N m of y_d; "
           f"grasp {'held' if mine['contact_held'] else 'not held'}."]
    if net is not None and mine["max_position_error"] > 0:
        ratio = net["max_position_error"] / mine["max_position_error"]
        out.append(f"* The paper's net, trial {trials}: {_mm(net['max_position_error'])} mm, "
                   + (f"{ratio:.1f} times {learner.upper()}'s." if ratio >= 1 else
                      f"{learner.upper()}'s is {1 / ratio:.1f} times this."))
    if half is not None and mine["max_position_error"] > 0:
        out.append(f"* The half model alone: {_mm(half['max_position_error'])} mm, "
                   f"{half['max_position_error'] / mine['max_position_error']:.1f} times {learner.upper()}'s last "
                   "trial.")
    return out


def _spatial_claims(metrics: dict, sc: dict | None, trials: int, learner: str) -> list[str]:
    """The comparison with the planar paper's claims as relative numbers, said as a comparison."""
    if sc is None:
        return []
    tr, ctrl = sc["trajectory"], sc["controller"]
    out = ["", "## Against the planar paper's claims, as relative numbers", "",
           f"The paper claims, for its planar case, position errors of about {paper.POSITION_FRACTION * 100:.1f} % of "
           f"the motion's amplitude and contact-force errors of about {paper.FORCE_FRACTION * 100:.1f} % of the "
           "desired force. It makes no claim for the spatial case; the numbers below apply its fractions to this "
           "motion as a comparison, not as the paper's result."]
    amplitude = max((_amplitude(tr[axis]), axis) for axis in ("x", "y", "z")) if tr.get("move") is None else None
    turn = _amplitude(tr["angle"]) if tr.get("turn") is None else 0.0
    squeeze = max(abs(v) for v in ctrl["y_d"]) if ctrl.get("y_d") else 0.0
    if amplitude is not None and amplitude[0] > 0:
        a, axis = amplitude
        out.append("")
        out.append(f"* Position: the largest amplitude of the centre's motion is {a:g} m (along {axis}); "
                   f"{paper.POSITION_FRACTION * 100:.1f} % of it is {_mm(paper.POSITION_FRACTION * a)} mm."
                   + (f" For the turn of {turn:g} rad the same fraction is {_mm(paper.POSITION_FRACTION * turn)} mrad."
                      if turn > 0 else ""))
    if squeeze > 0:
        out.append(f"* Force: the desired squeeze is {squeeze:g} N; {paper.FORCE_FRACTION * 100:.1f} % of it is "
                   f"{_g(paper.FORCE_FRACTION * squeeze)} N. The internal-wrench error is the largest over all six "
                   "coordinates, the moments and shears whose desired value is 0 among them.")
    out += ["", "| run | position error / amplitude [%] | orientation error / turn [%] | "
            "internal-wrench error / squeeze [%] | grasp held |", "|---|---:|---:|---:|---|"]
    labels = dict(spatial_run_labels(trials, learner))
    for key in ("ct-perfect", "ct-half", f"nn-trial-{trials}", f"{BEYOND}/{spatial_beyond_key(learner)}"):
        label, m = labels[key], metrics.get(key)
        if m is None:
            continue
        pos = f"{m['max_position_error'] / amplitude[0] * 100:.2f}" if amplitude and amplitude[0] > 0 else "-"
        rot = f"{m['max_orientation_error'] / turn * 100:.2f}" if turn > 0 else "-"
        force = m["max_abs_internal_force_error"]
        rel = f"{force / squeeze * 100:.2f}" if squeeze > 0 and force is not None else "-"
        out.append(_row(label, [pos, rot, rel, _yes(m["contact_held"])]))
    if amplitude and amplitude[0] > 0 and squeeze > 0:
        out.append("")
        for key, label in [(f"nn-trial-{trials}", "The paper's net"),
                           (f"{BEYOND}/{spatial_beyond_key(learner)}", learner.upper())]:
            m = metrics.get(key)
            if m is None or m["max_abs_internal_force_error"] is None:
                continue
            pos_ok = m["max_position_error"] <= paper.POSITION_FRACTION * amplitude[0]
            force_ok = m["max_abs_internal_force_error"] <= paper.FORCE_FRACTION * squeeze
            out.append(f"* {label}, trial {trials}: the position error is {'within' if pos_ok else 'above'} "
                       f"{paper.POSITION_FRACTION * 100:.1f} % of the amplitude, the internal-wrench error "
                       f"{'within' if force_ok else 'above'} {paper.FORCE_FRACTION * 100:.1f} % of the squeeze.")
    return out


def _spatial_mujoco_lines(folder: Path, trials: int, metrics: dict) -> list[str]:
    """The same computed-torque runs and net trials with MuJoCo as the plant (``mujoco/``)."""
    rows = [(f"{label} (MuJoCo)", m) for key, label in run_labels(trials)
            if (m := _read(folder / "mujoco", key)) is not None]
    if not rows:
        return []
    out = ["", "## The same runs on MuJoCo", "",
           "Both computed-torque runs and the net's trials again, with MuJoCo as the plant (`mujoco/`): the chain",
           "exported to MJCF, the grasps as MuJoCo's soft welds (docs/spatial.md, \"MuJoCo\"), a fresh MuJoCo model",
           "for each run and trial, the same controllers at the same control rate. The weld residual is ours, |g|",
           "at MuJoCo's states: how far its soft welds give.", ""]
    out += _spatial_table("run", rows)
    return out
