"""The reproduction report (``report.md``): what was run, a table of every run's metrics next to the
paper's claims, and the figures. Every number is read from the metrics.json files in the same folder."""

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


def _scenario_line(folder: Path, key: str) -> str:
    sc = tomllib.loads((folder / key / "scenario.toml").read_text())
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
    metrics = {key: json.loads((folder / key / "metrics.json").read_text()) for key, _ in runs}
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
    scenario = tomllib.loads((folder / nn_keys[-1] / "scenario.toml").read_text()) if nn_keys else None
    lines += _assessment(runs, metrics, claim_pos, claim_force, scenario)
    lines += _beyond_lines(folder, trials, metrics.get(f"nn-trial-{trials}"))
    lines += _mujoco_lines(folder, trials)
    lines += ["", "## Figures", ""]
    first = tomllib.loads((folder / runs[0][0] / "scenario.toml").read_text()) if runs else None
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


def _header(first: str, extra: list[str]) -> str:
    return "| " + " | ".join([first, *METRIC_COLUMNS, *extra]) + " |"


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
    beyond = {key: json.loads((folder / BEYOND / key / "metrics.json").read_text()) for key, _ in found}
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
        m = json.loads((folder / "mujoco" / key / "metrics.json").read_text())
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
        rigid = json.loads((folder / key / "metrics.json").read_text())
        mj = json.loads((folder / "mujoco" / key / "metrics.json").read_text())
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
