"""Compile a validated :class:`Scenario` into a :class:`System`: plant model, the controller's model,
initial state, desired trajectory and run settings. All invariants are checked here, once."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..contact import internal_force_map
from ..integrator import start_pose
from ..loop import RunSettings, Sensing
from ..model import INT_F12, INT_LINKAGE, INT_NONE, ROLLING, WELD, Model, build_task_matrix, task_names, with_inertial_scale
from ..trajectory import TaskTrajectory
from .load import ScenarioError
from .schema import Scenario


@dataclass(frozen=True)
class System:
    """Everything a run needs, built once from a scenario.

    Attributes:
        scenario: the validated scenario it came from.
        model: the plant's model; est_model: the controller's model (same structure, its own parameters).
        z0, zd0: (nz,) initial state; p0: (n_task,) initial task coordinates.
        trajectory: desired task motion; settings: run settings.
        kp, kd: (n_task,) gains [1/s^2], [1/s]; f_d: (n_int,) desired internal forces [N].
        sensing: what the controller measures and how its torque is applied (``[sensing]``).
    """

    scenario: Scenario
    model: Model
    est_model: Model
    z0: np.ndarray
    zd0: np.ndarray
    p0: np.ndarray
    trajectory: TaskTrajectory
    settings: RunSettings
    kp: np.ndarray
    kd: np.ndarray
    f_d: np.ndarray
    sensing: Sensing

    @property
    def task_names(self) -> list[str]:
        return task_names(self.model)


def _rot(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def _u(a: float) -> np.ndarray:
    return np.array([math.cos(a), math.sin(a)])


def _v(a: float) -> np.ndarray:
    return np.array([-math.sin(a), math.cos(a)])


def _direction(degrees: float) -> np.ndarray:
    """Unit vector at ``degrees`` from +x; exact for multiples of 90 deg (gravity straight down is exactly -y)."""
    quarter = degrees / 90.0
    if quarter == round(quarter):
        return np.array([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)][int(round(quarter)) % 4])
    rad = math.radians(degrees)
    return np.array([math.cos(rad), math.sin(rad)])


def _plant_model(sc: Scenario) -> Model:
    arms = sc.arms
    n_arms = len(arms)
    arm_nl = np.array([len(a.links) for a in arms], dtype=np.int64)
    arm_q0 = np.concatenate([[0], np.cumsum(arm_nl)[:-1]]).astype(np.int64)
    links = [lk for a in arms for lk in a.links]
    nq = len(links)
    grasp_type = np.array([ROLLING if a.grasp.type == "rolling_palm" else WELD for a in arms], dtype=np.int64)
    rows = np.where(grasp_type == ROLLING, 2, 3)
    grasp_row0 = np.concatenate([[0], np.cumsum(rows)[:-1]]).astype(np.int64)
    nc = int(rows.sum())
    if nc < 3:
        raise ScenarioError(
            "arms: one rolling palm cannot hold the object (it constrains 2 of the object's 3 degrees of freedom); "
            "use two or more palms, or a weld"
        )
    obj = sc.object
    if obj.inertia is not None:
        inertia = obj.inertia
    elif obj.shape == "disc":
        inertia = 0.5 * obj.mass * obj.radius**2
    else:
        inertia = obj.mass * (obj.size[0] ** 2 + obj.size[1] ** 2) / 12.0
    radius = obj.radius if obj.shape == "disc" else 0.0
    palm_sigma = np.zeros(n_arms)
    palm_c = np.zeros(n_arms)
    weld_r = np.zeros((n_arms, 2))
    weld_beta = np.zeros(n_arms)
    weld_tip = np.zeros((n_arms, 2))
    for i, arm in enumerate(arms):
        gr = arm.grasp
        if gr.type == "rolling_palm":
            palm_sigma[i] = gr.palm_side
            palm_c[i] = gr.d0 - radius * gr.palm_side * (gr.phi0 - obj.psi)
        else:
            weld_r[i] = gr.point
            weld_beta[i] = gr.angle
            weld_tip[i] = gr.tip if gr.tip is not None else (arm.links[-1].length, 0.0)
    g = sc.gravity
    return Model(
        n_arms=n_arms,
        nq=nq,
        nz=nq + 3,
        nc=nc,
        n_task=nq + 3 - nc,
        n_int=nc - 3,
        arm_q0=arm_q0,
        arm_nl=arm_nl,
        arm_base=np.array([a.base for a in arms], dtype=float),
        arm_base_angle=np.array([a.base_angle for a in arms], dtype=float),
        link_len=np.array([lk.length for lk in links]),
        link_mass=np.array([lk.mass for lk in links]),
        link_com=np.array([[lk.length / 2 if lk.com is None else lk.com, lk.com_lateral] for lk in links]),
        link_inertia=np.array([lk.mass * lk.length**2 / 12 if lk.inertia is None else lk.inertia for lk in links]),
        joint_damping=np.array([lk.damping for lk in links]),
        obj_mass=float(obj.mass),
        obj_inertia=float(inertia),
        obj_radius=float(radius),
        gravity=g.magnitude * _direction(g.direction),
        grasp_type=grasp_type,
        grasp_row0=grasp_row0,
        palm_sigma=palm_sigma,
        palm_c=palm_c,
        weld_r=weld_r,
        weld_beta=weld_beta,
        weld_tip=weld_tip,
        mu=float(sc.contact.mu),
        baumgarte=float(sc.simulation.baumgarte),
        task_P=build_task_matrix(arm_nl, grasp_type),
        int_mode=INT_NONE,
        int_probe=np.zeros((0, 2), dtype=np.int64),
    )


def _initial_task(sc: Scenario) -> np.ndarray:
    p0 = [sc.object.x, sc.object.y, sc.object.psi]
    for arm in sc.arms:
        if arm.grasp.type == "rolling_palm":
            p0.append(arm.grasp.phi0)
        p0.extend(arm.posture)
    return np.array(p0, dtype=float)


def _arm_ik(sc: Scenario, model: Model, i: int) -> np.ndarray:
    """Closed-form start pose of arm i: posture joints given, the last three joints from 2-link IK + palm angle."""
    arm = sc.arms[i]
    obj = sc.object
    nl = len(arm.links)
    lengths = [lk.length for lk in arm.links]
    O = np.array([obj.x, obj.y])
    gr = arm.grasp
    if gr.type == "rolling_palm":
        phi = gr.phi0
        wrist = O - model.obj_radius * gr.palm_side * _v(phi) - gr.d0 * _u(phi)
    else:
        phi = obj.psi + gr.angle
        tip = O + _rot(obj.psi) @ np.array(gr.point)
        local = model.weld_tip[i]
        wrist = tip - local[0] * _u(phi) - local[1] * _v(phi)
    q = list(arm.posture)
    ang = arm.base_angle + sum(q)
    pos = np.array(arm.base, dtype=float)
    for k in range(nl - 3):
        pos = pos + lengths[k] * _u(arm.base_angle + sum(q[: k + 1]))
    l1, l2 = lengths[nl - 3], lengths[nl - 2]
    r = wrist - pos
    dist = float(np.hypot(*r))
    cos_b = (dist**2 - l1**2 - l2**2) / (2 * l1 * l2)
    if abs(cos_b) > 1.0:
        raise ScenarioError(
            f"arms[{i}]: the start pose is out of reach: its wrist must be at ({wrist[0]:.4f}, {wrist[1]:.4f}) m, "
            f"{dist:.4f} m from joint {nl - 2}, but links {nl - 2} and {nl - 1} reach only "
            f"{abs(l1 - l2):.4f} ... {l1 + l2:.4f} m; change object.x/object.y, the grasp, the base or the links"
        )
    q_b = arm.elbow * math.acos(cos_b)
    if abs(math.sin(q_b)) < 1e-6:
        raise ScenarioError(
            f"arms[{i}]: the start pose is singular (links {nl - 2} and {nl - 1} are stretched straight or folded); "
            "move the object or the base so that the elbow bends"
        )
    q_a = math.atan2(r[1], r[0]) - ang - math.atan2(l2 * math.sin(q_b), l1 + l2 * math.cos(q_b))
    q_a = math.atan2(math.sin(q_a), math.cos(q_a))
    q_last = phi - (ang + q_a + q_b)  # not wrapped: the joint sum must equal the palm angle exactly
    return np.array([*q, q_a, q_b, q_last])


def _check_desired_path(sc: Scenario, model: Model, traj: TaskTrajectory, settings: RunSettings) -> None:
    """Refuse a desired motion that takes an arm out of reach or too near a singular pose (``trajectory.*``).

    The desired task coordinates fix each arm's wrist (from the object pose, the palm angle and the rolling arc
    length, or the weld's grasp point) and its posture joints; the two links before the wrist must reach it,
    with the elbow bent by at least ``trajectory.reach_margin`` (|sin| of its angle). Checked at every plant step.
    """
    names = task_names(model)
    t = np.arange(settings.n_steps + 1) * settings.h
    p_d = traj.evaluate(t)[0]
    O = p_d[:, :2]
    psi = p_d[:, 2]
    margin = sc.trajectory.reach_margin
    for i, arm in enumerate(sc.arms):
        nl = len(arm.links)
        lengths = [lk.length for lk in arm.links]
        posture = np.column_stack([p_d[:, names.index(f"q_{i + 1}_{j + 1}")] for j in range(nl - 3)]) \
            if nl > 3 else np.zeros((len(t), 0))
        if arm.grasp.type == "rolling_palm":
            phi = p_d[:, names.index(f"phi_{i + 1}")] if f"phi_{i + 1}" in names else np.full(len(t), arm.grasp.phi0)
            rs = model.obj_radius * model.palm_sigma[i]
            d = model.palm_c[i] + rs * (phi - psi)
            u = np.column_stack([np.cos(phi), np.sin(phi)])
            v = np.column_stack([-np.sin(phi), np.cos(phi)])
            wrist = O - rs * v - d[:, None] * u
        else:
            phi = psi + arm.grasp.angle
            c, sn = np.cos(psi), np.sin(psi)
            r = model.weld_r[i]
            tip = O + np.column_stack([c * r[0] - sn * r[1], sn * r[0] + c * r[1]])
            local = model.weld_tip[i]
            wrist = tip - local[0] * np.column_stack([np.cos(phi), np.sin(phi)]) \
                - local[1] * np.column_stack([-np.sin(phi), np.cos(phi)])
        pos = np.tile(np.array(arm.base, dtype=float), (len(t), 1))
        ang = np.full(len(t), arm.base_angle)
        for k in range(nl - 3):
            ang = ang + posture[:, k]
            pos = pos + lengths[k] * np.column_stack([np.cos(ang), np.sin(ang)])
        l1, l2 = lengths[nl - 3], lengths[nl - 2]
        dist = np.hypot(*(wrist - pos).T)
        cos_b = (dist**2 - l1**2 - l2**2) / (2 * l1 * l2)
        sin_b = np.sqrt(np.clip(1.0 - cos_b**2, 0.0, None))
        bad = np.flatnonzero((np.abs(cos_b) > 1.0) | (sin_b < margin))
        if bad.size:
            j = int(bad[0])
            where = (f"the desired motion takes arm {i + 1} (arms[{i}]) out of reach at t = {t[j]:.3f} s: its wrist "
                     f"would be {dist[j]:.3f} m from joint {nl - 2}, and links {nl - 2} and {nl - 1} reach "
                     f"{abs(l1 - l2):.3f} ... {l1 + l2:.3f} m") if abs(cos_b[j]) > 1.0 else (
                     f"the desired motion brings arm {i + 1} (arms[{i}]) near a singular pose at t = {t[j]:.3f} s: "
                     f"|sin| of its elbow angle falls to {sin_b[j]:.3f}, below trajectory.reach_margin = {margin:g}")
            raise ScenarioError(
                f"trajectory: {where}; make the motion smaller (trajectory.amplitude, trajectory.coordinates) or move "
                "the object (object.x, object.y)"
            )


def _choose_internal_members(model: Model, z0: np.ndarray, A: np.ndarray) -> Model:
    n = model.n_arms
    if model.n_int == 0:
        return model._replace(int_mode=INT_NONE, int_probe=np.zeros((0, 2), dtype=np.int64))
    if n == 2 and model.n_int == 1:
        return model._replace(int_mode=INT_F12, int_probe=np.array([[0, 1]], dtype=np.int64))
    candidates = [(i, i + s) for s in range(1, n) for i in range(n - s)]
    candidates += [(k, -1) for k in range(n) if model.grasp_type[k] == WELD]
    chosen: list[tuple[int, int]] = []
    for cand in candidates:
        trial = model._replace(
            int_mode=INT_LINKAGE, n_int=len(chosen) + 1, int_probe=np.array([*chosen, cand], dtype=np.int64)
        )
        C = np.empty((trial.n_int, model.nc))
        try:
            internal_force_map(trial, z0, A, C)
        except Exception:  # a dependent member makes B^T B singular
            continue
        if np.all(np.isfinite(C)) and np.linalg.matrix_rank(C, tol=1e-8 * max(1.0, np.abs(C).max())) == trial.n_int:
            chosen.append(cand)
        if len(chosen) == model.n_int:
            break
    if len(chosen) < model.n_int:
        raise ScenarioError(
            "arms: singular grasp: the grasp points are degenerate (coincident or collinear), so the internal "
            "forces are undefined; move the grasps (grasp.point, grasp.phi0) apart"
        )
    return model._replace(int_mode=INT_LINKAGE, int_probe=np.array(chosen, dtype=np.int64))


def _vector(value, n: int, field: str, unit: str) -> np.ndarray:
    if isinstance(value, list):
        if len(value) != n:
            raise ScenarioError(f"{field}: needs {n} value(s) [{unit}] (one per entry), got {len(value)}")
        return np.array(value, dtype=float)
    return np.full(n, float(value))


def _trajectory(sc: Scenario, names: list[str], p0: np.ndarray) -> TaskTrajectory:
    n = len(names)
    tr = sc.trajectory
    offset = p0.copy()
    terms: list[list[tuple[float, float, float]]] = [[] for _ in range(n)]
    minjerk = np.zeros((n, 3))
    is_mj = np.zeros(n, dtype=bool)
    if tr.type == "shm":
        for k in (0, 1):
            terms[k].append((tr.sign * tr.amplitude, tr.omega, 0.0))
    elif tr.type == "general":
        for key, motion in tr.coordinates.items():
            if key not in names:
                raise ScenarioError(f"trajectory.coordinates.{key}: unknown task coordinate; allowed: {', '.join(names)}")
            k = names.index(key)
            if motion.offset is not None:
                offset[k] = motion.offset
            terms[k] = [(s.amplitude, s.omega, s.phase) for s in motion.sines]
            if motion.minjerk is not None:
                is_mj[k] = True
                minjerk[k] = (motion.minjerk.goal, motion.minjerk.t0, motion.minjerk.duration)
    width = max(1, max(len(t) for t in terms))
    sines = np.zeros((n, width, 3))
    for k, t in enumerate(terms):
        for j, term in enumerate(t):
            sines[k, j] = term
    return TaskTrajectory(offset, sines, minjerk, is_mj)


def _estimated_model(sc: Scenario, model: Model) -> Model:
    ctrl = sc.controller
    est = with_inertial_scale(model, ctrl.est_scale)
    e = ctrl.estimate
    if e is None:
        return est
    updates = {}
    if e.object_mass is not None:
        updates["obj_mass"] = float(e.object_mass)
    if e.object_inertia is not None:
        updates["obj_inertia"] = float(e.object_inertia)
    for field, target in (("link_mass", "link_mass"), ("link_inertia", "link_inertia"), ("joint_damping", "joint_damping")):
        value = getattr(e, field)
        if value is None:
            continue
        shape = [len(a.links) for a in sc.arms]
        if [len(v) for v in value] != shape:
            raise ScenarioError(f"controller.estimate.{field}: needs one list per arm with {shape} entries")
        updates[target] = np.array([x for v in value for x in v], dtype=float)
    return est._replace(**updates)


def _check_grasp_physics(sc: Scenario, model: Model, f_d: np.ndarray) -> None:
    """Refuse settings that a rolling grasp cannot physically have."""
    rolling = [a for a in range(model.n_arms) if model.grasp_type[a] == ROLLING]
    if not rolling:
        return
    if sc.contact.mu <= 0.0:
        raise ScenarioError(
            "contact.mu: must be > 0 with rolling palms (got 0): the rolling model has no slip, which takes friction "
            "at the contacts; without it a palm cannot carry any tangential load"
        )
    for k in range(model.n_int):
        i, j = int(model.int_probe[k, 0]), int(model.int_probe[k, 1])
        squeeze_between_palms = j >= 0 and model.grasp_type[i] == ROLLING and model.grasp_type[j] == ROLLING
        commanded = sc.controller.type != "zero_torque"  # a passive run commands no squeeze at all
        if commanded and squeeze_between_palms and not f_d[k] > 0.0:
            which = "" if model.n_int == 1 else f"[{k}]"
            raise ScenarioError(
                f"controller.f_d{which}: must be > 0 for palms (got {f_d[k]:g} N): a palm can only push, so the "
                f"desired squeeze between palms {i + 1} and {j + 1} must press them onto the object"
            )


def _sensing(sc: Scenario, model: Model, settings: RunSettings) -> Sensing:
    """The loop's :class:`closedchain.loop.Sensing` of ``[sensing]``: noise drawn once, per sample, from its seed."""
    cfg = sc.sensing
    nq = model.nq
    z_std = np.concatenate([np.full(nq, cfg.joint_noise), [cfg.object_noise] * 2, [cfg.object_angle_noise]])
    zd_std = np.concatenate([np.full(nq, cfg.joint_rate_noise), [cfg.object_rate_noise] * 2,
                             [cfg.object_angle_rate_noise]])
    z_step = np.concatenate([np.full(nq, cfg.joint_resolution), np.zeros(3)])
    limit = _vector(cfg.torque_limit, nq, "sensing.torque_limit", "N m") if cfg.torque_limit is not None \
        else np.full(nq, np.inf)
    return Sensing.drawn(cfg, model.nc, settings.n_ctrl, z_std, zd_std, z_step, limit)


def compile_scenario(sc: Scenario):
    """Build the :class:`System` for a validated scenario (a spatial one: its
    :class:`closedchain.spatial.scenario.SpatialSystem`); raise :class:`ScenarioError` on a bad set-up."""
    if getattr(sc, "kind", "planar") == "spatial":
        from ..spatial.scenario import compile_spatial

        try:
            return compile_spatial(sc)
        except ValueError as exc:  # a URDF that cannot be used, q0 of the wrong length, ...
            raise ScenarioError(f"scenario {sc.name!r}: {exc}") from None
    model = _plant_model(sc)
    names = task_names(model)
    p0 = _initial_task(sc)
    z0 = np.concatenate([_arm_ik(sc, model, i) for i in range(len(sc.arms))] + [[sc.object.x, sc.object.y, sc.object.psi]])
    A = np.empty((model.nc, model.nz))
    g_pts = np.empty((model.n_arms, 2))
    conditioning = np.empty(model.n_arms)
    res = start_pose(model, z0, 20, 1e-14, A, g_pts, conditioning)
    if res > 1e-10:
        raise ScenarioError(f"the start pose does not close the chain (residual {res:.3g} m)")
    model = _choose_internal_members(model, z0, A)
    if model.int_mode == INT_F12 and np.hypot(*(g_pts[1] - g_pts[0])) < 1e-9:
        raise ScenarioError("arms: singular grasp: the two contact points coincide, so the squeeze direction e12 is undefined")
    AP = np.vstack([A, model.task_P])
    if np.linalg.cond(AP) > 1e10:
        raise ScenarioError(
            "arms: singular grasp at the start pose: the constraints and task coordinates do not fix the motion "
            "(an arm is stretched or two grasps are redundant)"
        )
    for a in range(model.n_arms):
        if conditioning[a] < sc.simulation.singular_tol:
            raise ScenarioError(
                f"arms[{a}]: singular at the start pose (conditioning {conditioning[a]:.2e} < simulation.singular_tol)"
            )
    traj = _trajectory(sc, names, p0)
    ctrl = sc.controller
    kp = _vector(ctrl.kp, model.n_task, "controller.kp", "1/s^2")
    kd = _vector(ctrl.kd, model.n_task, "controller.kd", "1/s")
    f_d = _vector(ctrl.f_d, model.n_int, "controller.f_d", "N") if model.n_int else np.zeros(0)
    _check_grasp_physics(sc, model, f_d)
    sim = sc.simulation
    if sim.start == "trajectory":
        pd0 = traj.evaluate(0.0)[1]
    elif sim.start == "rest":
        pd0 = np.zeros(model.n_task)
    else:
        if len(sim.initial_task_velocity) != model.n_task:
            raise ScenarioError(
                f"simulation.initial_task_velocity: needs {model.n_task} values ({', '.join(names)}), "
                f"got {len(sim.initial_task_velocity)}"
            )
        pd0 = np.array(sim.initial_task_velocity, dtype=float)
    zd0 = np.linalg.solve(AP, np.concatenate([np.zeros(model.nc), pd0]))
    est = _estimated_model(sc, model)
    settings = RunSettings.make(sim.duration, sim.h, sim.dt_ctrl, project=sim.project, on_event=sim.on_event,
                                residual_tol=sim.residual_tol, singular_tol=sim.singular_tol, slip_tol=sc.mujoco.slip_tol)
    _check_desired_path(sc, model, traj, settings)
    return System(sc, model, est, z0, zd0, p0, traj, settings, kp, kd, f_d, _sensing(sc, model, settings))
