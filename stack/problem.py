"""Finite-horizon optimal-control problems on an arm, and the problem-spec loader.

    minimise  J = sum_{k<N} dt l(x_k, u_k) + l_N(x_N)
    subject to x_{k+1} = f(x_k, u_k),  x_0 given,  u_lower <= u_k <= u_upper

with f a ``DiscreteDynamics`` and l, l_N sums of ``stack.costs`` terms.  A
problem is built in code or loaded from a problem-spec JSON in the format of
``problems/README.md`` (``load_problem``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from armstack import models
from armstack.models.errors import ArmstackError, SpecError
from armstack.stack.costs import CostSum, make_cost


@dataclass
class Problem:
    """An optimal-control problem.

    Attributes:
        dynamics: the model x+ = f(x, u).
        x0: [nx] initial state.
        N: horizon (knots).
        running: running cost sum (its ``scale`` is dt).
        terminal: terminal cost sum.
        u_lower, u_upper: [nu] control bounds.
        us_init: [N, nu] initial guess of the controls.
        settings: solver settings (maxiter, th_stop, reg_init).
        goal: how ``goal_error`` is measured (spec "goal" entry).
        arm: the ``models.Arm`` when the model is an arm.
        name: a label.
    """

    dynamics: object
    x0: np.ndarray
    N: int
    running: CostSum
    terminal: CostSum
    u_lower: np.ndarray
    u_upper: np.ndarray
    us_init: np.ndarray
    settings: dict = field(default_factory=dict)
    goal: dict | None = None
    arm: object | None = None
    name: str = "problem"

    @property
    def nx(self) -> int:
        return self.dynamics.nx

    @property
    def nu(self) -> int:
        return self.dynamics.nu

    @property
    def dt(self) -> float:
        return self.dynamics.dt

    def cost(self, xs, us) -> float:
        """J for xs [N+1, nx], us [N, nu]."""
        return float(self.running.values(xs[: self.N], us).sum() + self.terminal.values(xs[self.N :], None).sum())

    def goal_error(self, xs) -> float:
        """Error of the final state x_N = xs[-1] under the spec's goal definition:
        |p_frame(q_N) - target| (m) for a frame translation, |x_N - target|
        for a state goal.

        Returns nan when there is no goal or x_N is not finite (a diverged
        rollout has no goal error); a report writes nan as null.
        """
        xs = np.asarray(xs, dtype=float)
        if not self.goal or xs.ndim != 2 or len(xs) == 0:
            return float("nan")
        xN = xs[-1]
        if not np.all(np.isfinite(xN)):
            return float("nan")
        if self.goal.get("type") == "frame_translation":
            p = self.arm.frame_position(xN[: self.arm.nq], self.goal["frame"])
            return float(np.linalg.norm(p - np.asarray(self.goal["target"], dtype=float)))
        return float(np.linalg.norm(xN - np.asarray(self.goal["target"], dtype=float)))

    def max_abs_u_over_limit(self, us) -> float:
        """max over k, i of how far u exceeds its bounds (0 when within), in
        the units of u; nan when us holds a non-finite entry (NaN would
        otherwise compare as "within")."""
        us = np.asarray(us, dtype=float)
        if us.size == 0:
            return 0.0
        if not np.all(np.isfinite(us)):
            return float("nan")
        over = np.maximum(us - self.u_upper, self.u_lower - us)
        return float(max(0.0, np.max(over)))

    def max_u_over_limit(self, us) -> float:
        """max over k, i of u / u_upper (u > 0) or u / u_lower (u < 0): the
        ratio every task reports as "max |u|/limit" (<= 1 within the bounds;
        bounds of the sign's side at 0 or infinite count as no limit); nan
        when us holds a non-finite entry."""
        us = np.asarray(us, dtype=float)
        if us.size == 0:
            return 0.0
        if not np.all(np.isfinite(us)):
            return float("nan")
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(us >= 0, us / self.u_upper, us / self.u_lower)
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        return float(max(0.0, np.max(ratio)))


def _get(spec: dict, path: str):
    node = spec
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            raise SpecError(f"problem spec: missing field {path!r}")
        node = node[part]
    return node


def _vector(spec, path, n) -> np.ndarray:
    value = _get(spec, path)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise SpecError(f"problem spec: {path}: expected {n} numbers, got {value!r}") from exc
    if arr.shape != (n,):
        raise SpecError(f"problem spec: {path}: expected {n} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise SpecError(f"problem spec: {path}: expected finite numbers, got {arr.tolist()}")
    return arr


def _spec_urdf(value, spec_dir: Path | None) -> Path:
    """The file a spec's ``robot.urdf`` names: an absolute path, or a path
    relative to the spec file's folder, else to example-robot-data's robots folder."""
    if not isinstance(value, str) or not value.strip():
        raise SpecError(f"problem spec: robot.urdf: expected a path to a .urdf file, got {value!r}")
    path = Path(value)
    if path.is_absolute():
        candidates = [path]
    else:
        candidates = ([spec_dir / path] if spec_dir is not None else []) + [models.registry.robots_dir() / path]
    for cand in candidates:
        if cand.is_file():
            return cand
    looked = ", ".join(repr(str(c)) for c in candidates)
    raise SpecError(f"problem spec: robot.urdf {value!r} not found (looked at {looked})")


def _load_spec_arm(robot: dict, spec_dir: Path | None):
    """The arm a spec's ``robot`` entry names, loaded once, with no torque
    limits yet (the spec's control bounds give them)."""
    if not isinstance(robot, dict):
        raise SpecError(f"problem spec: robot: expected an object, got {robot!r}")
    name, urdf = robot.get("name"), robot.get("urdf")
    if name is None and urdf is None:
        raise SpecError("problem spec: missing field 'robot.name'")
    if name is not None and not isinstance(name, str):
        raise SpecError(f"problem spec: robot.name: expected an example-robot-data name, got {name!r}")
    locked = None
    if robot.get("locked_joints") is not None:
        entries = robot["locked_joints"]
        try:
            locked = {str(j["name"]): float(j["value"]) for j in entries}
        except (TypeError, KeyError, ValueError) as exc:
            raise SpecError(f"problem spec: robot.locked_joints: expected a list of {{name, value}}, "
                            f"got {entries!r}") from exc
    urdf_path = None if urdf is None else _spec_urdf(urdf, spec_dir)
    if name is not None and urdf_path is not None and name in models.registry.known_names() \
            and not models.registry.urdf_agrees(name, urdf_path):
        raise SpecError(
            f"problem spec: robot.name {name!r} and robot.urdf {urdf!r} disagree: example-robot-data's "
            f"{name!r} is {models.registry.name_urdf(name)!r} (a copy keeps its file name)"
        )
    # One load, unbounded: the torque limits are derived from control_bounds.
    # The spec format's dynamics are fully actuated (u = tau) with no damping
    # (problems/README.md), whatever transmissions or <dynamics> the URDF has.
    import warnings

    options = dict(locked_joints=locked, torque_limits=np.inf, actuated_joints="all", joint_damping=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", models.DampingWarning)
        if name is not None:
            arm = models.load_arm(name, urdf=urdf_path, **options)
        else:
            arm = models.load_arm(urdf_path, **options)
    names = robot.get("joint_names")
    if names is not None and list(names) != list(arm.joint_names):
        missing = [n for n in arm.joint_names if n not in names]
        extra = [n for n in names if n not in arm.joint_names]
        detail = (f"; missing {missing}" if missing else "") + (f"; not joints of the model {extra}" if extra else "")
        raise SpecError(f"problem spec: robot.joint_names {list(names)} do not match the arm's "
                        f"{list(arm.joint_names)} (q order){detail or '; same joints, other order'}")
    return arm


def load_problem(spec) -> Problem:
    """Build a ``Problem`` from a problem-spec JSON file, its text, or a dict.

    The robot is ``robot.name`` (a curated arm or any fixed-base
    example-robot-data robot, see ``models.load_arm``), loaded from
    ``robot.urdf`` when given: a path relative to the spec file's folder, or
    else to example-robot-data's robots folder, which must be the name's URDF
    or a copy of it (same file name).  ``robot.locked_joints`` (when present)
    replaces the arm's default locks; ``joint_names`` and ``gravity`` are
    checked against the model.  The arm's torque limits
    are ``max(|lower|, |upper|)`` of ``control_bounds``.

    Raises:
        SpecError: missing fields, wrong lengths, unknown or floating-base
            robots, a name and a URDF that disagree, unknown cost types,
            frames, joints or integrators, N or dt out of range; the message
            names the field.
    """
    spec_dir = None
    if isinstance(spec, (str, Path)) and not str(spec).lstrip().startswith("{"):
        path = Path(spec)
        if not path.is_file():
            raise SpecError(f"problem spec not found: {str(path)!r}")
        try:
            spec = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise SpecError(f"problem spec {str(path)!r} is not valid JSON: {exc}") from exc
        spec_dir = path.resolve().parent
    elif isinstance(spec, str):
        spec = json.loads(spec)
    if not isinstance(spec, dict):
        raise SpecError(f"problem spec: expected a JSON object, got {type(spec).__name__}")
    robot = _get(spec, "robot")
    dt = _get(spec, "dynamics.dt")
    N = _get(spec, "dynamics.N")
    if isinstance(N, bool) or not isinstance(N, int) or N < 1:
        raise SpecError(f"problem spec: dynamics.N: expected an integer >= 1, got {N!r}")
    try:
        arm0 = _load_spec_arm(robot, spec_dir)
        lower = _vector(spec, "control_bounds.lower", arm0.nu)
        upper = _vector(spec, "control_bounds.upper", arm0.nu)
        if np.any(lower >= upper):
            i = int(np.argmax(lower >= upper))
            raise SpecError(f"problem spec: control_bounds: lower[{i}] = {lower[i]} >= upper[{i}] = {upper[i]}")
        arm = arm0.with_torque_limits(np.maximum(np.abs(lower), np.abs(upper)), source="problem spec control_bounds")
        gravity = robot.get("gravity")
        if gravity is not None and not np.allclose(gravity, arm.gravity_vector):
            raise SpecError(f"problem spec: robot.gravity {gravity} differs from the model's {arm.gravity_vector.tolist()}")
        dyn = arm.discretize(dt, _get(spec, "dynamics.integrator"))
        nx, nu = dyn.nx, dyn.nu
        x0 = _vector(spec, "x0", nx)
        running = CostSum([make_cost(arm, c, nx, nu) for c in _get(spec, "cost.running")], scale=dyn.dt)
        terminal = CostSum([make_cost(arm, c, nx, nu) for c in _get(spec, "cost.terminal")])
        for term in terminal.terms:
            if term.__class__.__name__ in ("ControlCost", "ControlGravityCost"):
                raise SpecError(f"problem spec: terminal cost {term.name!r} of type control has no control")
    except SpecError:
        raise
    except (ArmstackError, ValueError, KeyError, TypeError) as exc:
        raise SpecError(f"problem spec: {exc}") from exc
    # initial_guess.us is prose: "zeros ..." or "gravity compensation ...".
    guess = str((spec.get("initial_guess") or {}).get("us", "zeros")).strip().lower()
    if guess.startswith("zeros"):
        us_init = np.zeros((N, nu))
    elif guess.startswith("gravity"):
        us_init = np.tile(arm.actuated_part(arm.gravity(x0[: arm.nq])), (N, 1))
    else:
        raise SpecError(f"problem spec: initial_guess.us: expected 'zeros ...' or 'gravity ...', got {guess!r}")
    settings = dict(spec.get("solver_settings") or {})
    return Problem(
        dynamics=dyn,
        x0=x0,
        N=N,
        running=running,
        terminal=terminal,
        u_lower=lower,
        u_upper=upper,
        us_init=np.clip(us_init, lower, upper),
        settings={k: settings[k] for k in ("maxiter", "th_stop", "reg_init") if k in settings},
        goal=spec.get("goal"),
        arm=arm,
        name=spec.get("name", "problem"),
    )


def _arm_of(dynamics, builder: str):
    """The ``models.Arm`` of discretised arm dynamics (``arm.discretize(dt)``)."""
    arm = getattr(dynamics, "arm", None)
    if arm is None or not hasattr(dynamics, "step"):
        raise TypeError(f"{builder}: expected the discretised dynamics of an arm (arm.discretize(dt)), "
                        f"got {dynamics!r}")
    return arm


def swingup_problem(dyn, *, N: int = 200, q_goal=None, x0=None) -> Problem:
    """The double-pendulum swing-up of ``problems/pendulum_swingup.json``:
    from hanging at rest to upright at rest (q = 0), torque bounds = the
    dynamics' (``dataclasses.replace`` the problem's ``u_lower``/``u_upper`` to
    plan within other bounds); running cost 0.1·½|u|² + 0.01·½|x - x_g|²_a,
    terminal 1e4·½|x_N - x_g|²_a with a = [1, 1, 0.1, 0.1] per joint pair.

    Args:
        dyn: the arm's discretised dynamics, ``arm.discretize(dt)`` (its dt is the problem's).
        N: horizon (knots).
        q_goal: [nq] goal posture (default upright, 0).
        x0: [nx] initial state (default hanging at rest).
    """
    from armstack.stack.costs import ControlCost, StateCost

    arm, dt = _arm_of(dyn, "swingup_problem"), dyn.dt
    nx, nu = dyn.nx, dyn.nu
    x_goal = np.zeros(nx) if q_goal is None else np.concatenate((q_goal, np.zeros(arm.nv)))
    x0 = np.concatenate(([np.pi], np.zeros(nx - 1))) if x0 is None else np.asarray(x0, dtype=float)
    a = np.concatenate((np.ones(arm.nq), 0.1 * np.ones(arm.nv)))
    running = CostSum([ControlCost(nu, None, 0.1, name="u_reg"), StateCost(nx, x_goal, 0.01, a, "x_goal")], scale=dt)
    terminal = CostSum([StateCost(nx, x_goal, 1e4, a, "x_goal")])
    return Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, np.zeros((N, nu)),
                   settings={"maxiter": 500, "th_stop": 1e-7, "reg_init": 1e-9},
                   goal={"type": "state", "target": x_goal.tolist()}, arm=arm, name=f"{arm.name}_swingup")


def reach_problem(dyn, target, *, q0=None, N: int = 100, frame: str | None = None) -> Problem:
    """An end-effector reach as ``problems/ur5_reach.json``: move ``frame``
    (default the ee frame) to ``target`` [3] (m), from rest at q0 to rest;
    running 10·½|p - target|² + 0.1·½|x|²_a (a = 0.1 on q, 1 on v) +
    1e-3·½|u - g(q)|², terminal 1e4·½|p - target|² + 10·½|v|²; torque bounds
    the dynamics'.

    Args:
        dyn: the arm's discretised dynamics, ``arm.discretize(dt)``.
        target: [3] goal position of ``frame`` (m).
        q0: [nq] start posture (default the arm's reference posture).
        N: horizon (knots).
        frame: the frame to move (default the arm's ee frame).
    """
    from armstack.stack.costs import ControlGravityCost, FrameTranslationCost, StateCost

    arm, dt = _arm_of(dyn, "reach_problem"), dyn.dt
    nx = dyn.nx
    frame = arm.ee_frame if frame is None else frame
    q0 = arm.reference_q if q0 is None else np.asarray(q0, dtype=float)
    x0 = np.concatenate((q0, np.zeros(arm.nv)))
    x_reg = np.concatenate((q0, np.zeros(arm.nv)))
    a_run = np.concatenate((0.1 * np.ones(arm.nq), np.ones(arm.nv)))
    a_term = np.concatenate((np.zeros(arm.nq), np.ones(arm.nv)))
    running = CostSum([FrameTranslationCost(arm, frame, target, 10.0, name="ee"),
                       StateCost(nx, x_reg, 0.1, a_run, "x_reg"), ControlGravityCost(arm, 1e-3, name="u_reg")],
                      scale=dt)
    terminal = CostSum([FrameTranslationCost(arm, frame, target, 1e4, name="ee"),
                        StateCost(nx, x_reg, 10.0, a_term, "x_reg")])
    us_init = np.tile(arm.actuated_part(arm.gravity(q0)), (N, 1))
    return Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, np.clip(us_init, dyn.u_lower, dyn.u_upper),
                   settings={"maxiter": 200, "th_stop": 1e-7, "reg_init": 1e-9},
                   goal={"type": "frame_translation", "frame": frame, "target": list(np.asarray(target, float))},
                   arm=arm, name=f"{arm.name}_reach")


def state_goal_problem(dyn, x0, x_goal, *, N: int = 100) -> Problem:
    """Joint-space reach of an arm: from x0 to x_goal, torques regularised
    about gravity compensation: running 1e-3·½|u - g(q)|² + 0.01·½|x - x_g|²_a,
    terminal 1e4·½|x_N - x_g|²_a, a = 1 on q, 0.1 on v; torque bounds the
    dynamics'.

    Args:
        dyn: the arm's discretised dynamics, ``arm.discretize(dt)``.
        x0, x_goal: [nx] start and goal states.
        N: horizon (knots).
    """
    from armstack.stack.costs import ControlGravityCost, StateCost

    arm, dt = _arm_of(dyn, "state_goal_problem"), dyn.dt
    nx = dyn.nx
    x0, x_goal = np.asarray(x0, dtype=float), np.asarray(x_goal, dtype=float)
    a = np.concatenate((np.ones(arm.nq), 0.1 * np.ones(arm.nv)))
    running = CostSum([ControlGravityCost(arm, 1e-3, name="u_reg"), StateCost(nx, x_goal, 0.01, a, "x_goal")],
                      scale=dt)
    terminal = CostSum([StateCost(nx, x_goal, 1e4, a, "x_goal")])
    us_init = np.clip(np.tile(arm.actuated_part(arm.gravity(x0[: arm.nq])), (N, 1)), dyn.u_lower, dyn.u_upper)
    return Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, us_init,
                   settings={"maxiter": 200, "th_stop": 1e-7, "reg_init": 1e-9},
                   goal={"type": "state", "target": x_goal.tolist()}, arm=arm, name=f"{arm.name}_state_goal")


def unicycle_problem(unicycle, x0, goal, *, N: int = 80) -> Problem:
    """Drive a ``models.Unicycle`` from x0 to the goal pose [x, y, theta]:
    running 0.1·½|u|² + 0.1·½|p - p_g|², terminal 1e3·½|x_N - goal|²
    (heading weighted 0.1), within the speed and turn-rate bounds."""
    from armstack.stack.costs import ControlCost, StateCost

    x0, goal = np.asarray(x0, dtype=float), np.asarray(goal, dtype=float)
    running = CostSum([ControlCost(2, None, 0.1, name="u_reg"),
                       StateCost(3, goal, 0.1, [1.0, 1.0, 0.0], "progress")], scale=unicycle.dt)
    terminal = CostSum([StateCost(3, goal, 1e3, [1.0, 1.0, 0.1], "goal")])
    # A small forward push: at v = 0 the unicycle's linearisation cannot move sideways.
    us_init = np.tile([0.1 * unicycle.v_max, 0.0], (N, 1))
    return Problem(unicycle, x0, N, running, terminal, unicycle.u_lower, unicycle.u_upper, us_init,
                   settings={"maxiter": 200, "th_stop": 1e-8, "reg_init": 1e-9},
                   goal={"type": "state", "target": goal.tolist()}, name="unicycle_drive")
