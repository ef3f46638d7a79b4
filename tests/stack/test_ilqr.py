"""iLQR: LQ equivalence with finite-horizon LQR, cost derivatives, monotone
cost, bounds, the shipped problem specs against Crocoddyl's reference costs,
and failure reporting."""

import copy
import dataclasses
import json

import numpy as np
import pytest
from finite_differences import central_jacobian

from armstack import models
from armstack.models import SpecError, UnknownNameError
from armstack.stack.costs import ControlCost, ControlGravityCost, CostSum, FrameTranslationCost, StateCost
from armstack.stack import solve_ilqr
from armstack.stack.ilqr import box_qp
from armstack.stack.lqr import finite_horizon
from armstack.problems import SPEC_DIR
from armstack.stack.problem import Problem, load_problem

# The problem specs armstack ships (problems/), and Crocoddyl 3.2.1
# SolverBoxFDDP's costs on them at the specs' solver settings (problems/README.md).
PROBLEMS = SPEC_DIR
REFERENCE = {"ur5_reach": 0.245723, "pendulum_swingup": 0.497263, "panda_reach": 0.193877,
             "kinova_reach": 2.861825, "talos_arm_reach": 8.34079e-05}
# goal_error bound per spec (m, or the state norm for the swing-up)
GOAL = {"ur5_reach": 1e-3, "pendulum_swingup": 1e-2, "panda_reach": 1e-3, "kinova_reach": 2e-2,
        "talos_arm_reach": 1e-3}


def lq_problem(rng, N=15, bounds=None):
    nx, nu, dt = 4, 2, 0.1
    A = np.eye(nx) + 0.1 * rng.standard_normal((nx, nx))
    B = 0.1 * rng.standard_normal((nx, nu))
    lo, hi = (None, None) if bounds is None else (-bounds * np.ones(nu), bounds * np.ones(nu))
    dyn = models.LinearDynamics(A, B, dt, lo, hi)
    q, r, qf = np.array([1.0, 2.0, 0.5, 1.0]), np.array([0.3, 0.7]), np.array([5.0, 5.0, 1.0, 1.0])
    running = CostSum([StateCost(nx, np.zeros(nx), 1.0, q), ControlCost(nu, None, 1.0, r)], scale=dt)
    terminal = CostSum([StateCost(nx, np.zeros(nx), 1.0, qf)])
    x0 = rng.standard_normal(nx)
    problem = Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, np.zeros((N, nu)),
                      settings={"maxiter": 50, "th_stop": 1e-12, "reg_init": 1e-9})
    return problem, A, B, np.diag(q) * dt, np.diag(r) * dt, np.diag(qf)


def test_lq_problem_solved_in_one_iteration_equals_finite_horizon_lqr(rng):
    problem, A, B, Q, R, Qf = lq_problem(rng)
    result = solve_ilqr(problem, reg_init=1e-12, reg_min=1e-12)
    first = result.history[0]
    assert first["step"] == 1.0
    # The second iteration finds nothing left to gain: the first was the LQ optimum.
    assert result.converged and result.iterations == 2, result.reason
    assert result.history[1]["stop"] < 1e-12
    Ks, _ = finite_horizon(A, B, Q, R, Qf, N=problem.N)
    np.testing.assert_allclose(result.Ks, Ks, rtol=1e-6, atol=1e-9)
    x, us = problem.x0.copy(), []
    for k in range(problem.N):
        us.append(-Ks[k] @ x)
        x = A @ x + B @ us[-1]
    np.testing.assert_allclose(result.us, us, rtol=1e-6, atol=1e-9)


def test_box_qp_matches_brute_force(rng):
    for _ in range(20):
        M = rng.standard_normal((3, 3))
        H = M @ M.T + 0.1 * np.eye(3)
        g = 3 * rng.standard_normal(3)
        lo, hi = -rng.uniform(0.1, 1, 3), rng.uniform(0.1, 1, 3)
        x, free, ok = box_qp(H, g, lo, hi, np.zeros(3))
        assert ok and np.all(x >= lo) and np.all(x <= hi)
        grid = np.stack(np.meshgrid(*[np.linspace(l, h, 41) for l, h in zip(lo, hi)]), -1).reshape(-1, 3)
        f = 0.5 * np.einsum("ki,ij,kj->k", grid, H, grid) + grid @ g
        assert 0.5 * x @ H @ x + g @ x <= f.min() + 1e-9 * max(1, abs(f.min()))


def test_box_qp_takes_its_newton_step_when_the_gradient_is_tiny(rng):
    """Running costs scaled by dt = 1 ms (talos_arm_reach) make Quu and Qu
    tiny: the gradient at the warm start is below th_grad = 1e-5 although the
    minimiser is far from it.  The QP takes its Newton step before testing
    the gradient (as Crocoddyl's BoxQP), so it does not return the warm start."""
    n = 4
    M = rng.standard_normal((n, n))
    H = 1e-6 * (M @ M.T + np.eye(n))
    x_star = rng.uniform(-3, 3, n)
    g = -H @ x_star
    assert np.max(np.abs(g)) < 1e-5 and np.max(np.abs(x_star)) > 1.0
    x, free, ok = box_qp(H, g, -10 * np.ones(n), 10 * np.ones(n), np.zeros(n))
    assert ok and free.all()
    np.testing.assert_allclose(x, x_star, rtol=1e-9, atol=1e-12)
    # An active bound: with a diagonal H one projected Newton step is exact.
    h = 1e-6 * rng.uniform(0.5, 2.0, n)
    lo, hi = -np.ones(n), np.ones(n)
    x_star = np.array([3.0, -0.5, 0.2, -2.0])
    x, free, ok = box_qp(np.diag(h), -h * x_star, lo, hi, np.zeros(n))
    assert ok
    np.testing.assert_allclose(x, np.clip(x_star, lo, hi), rtol=1e-12, atol=1e-15)


def riccati_first_pass(problem, reg):
    """A plain numpy DDP backward pass (no bounds) at the initial guess:
    (k [N, nu], K [N, nu, nx] in du = k + K dx, d1 + d2 / 2)."""
    N, nx, nu = problem.N, problem.nx, problem.nu
    us = problem.us_init
    xs = problem.dynamics.rollout(problem.x0, us)
    fxs, fus = problem.dynamics.derivatives_along(xs, us)
    dr = problem.running.derivatives(xs[:N], us, nx, nu)
    dT = problem.terminal.derivatives(xs[N:], None, nx, nu)
    Vx, Vxx = dT.lx[0], dT.lxx[0] + reg * np.eye(nx)
    ks, Ks, d1, d2 = np.zeros((N, nu)), np.zeros((N, nu, nx)), 0.0, 0.0
    for k in range(N - 1, -1, -1):
        fx, fu = fxs[k], fus[k]
        Qx, Qu = dr.lx[k] + fx.T @ Vx, dr.lu[k] + fu.T @ Vx
        Qxx = dr.lxx[k] + fx.T @ Vxx @ fx
        Quu = dr.luu[k] + fu.T @ Vxx @ fu + reg * np.eye(nu)
        Qux = dr.lux[k] + fu.T @ Vxx @ fx
        ks[k], Ks[k] = -np.linalg.solve(Quu, Qu), -np.linalg.solve(Quu, Qux)
        Vx = Qx + Ks[k].T @ Qu
        Vxx = Qxx + Qux.T @ Ks[k]
        Vxx = 0.5 * (Vxx + Vxx.T) + reg * np.eye(nx)
        d1 -= Qu @ ks[k]
        d2 -= ks[k] @ Quu @ ks[k]
    return ks, Ks, d1 + 0.5 * d2


def test_first_backward_pass_with_inactive_bounds_is_the_riccati_step():
    """talos_arm_reach with bounds too wide to matter: the first backward pass
    of the box-DDP equals the unconstrained Riccati recursion at every knot
    (its gradients are below the QP's th_grad at many of them)."""
    problem = load_problem(PROBLEMS / "talos_arm_reach.json")
    wide = 1e4 * np.ones(problem.nu)
    problem = dataclasses.replace(problem, u_lower=-wide, u_upper=wide)
    reg = problem.settings["reg_init"]
    ks, Ks, expected = riccati_first_pass(problem, reg)
    assert np.sum(np.max(np.abs(ks), axis=1) > 0.0) == problem.N
    result = solve_ilqr(problem, maxiter=1)
    scale = np.max(np.abs(ks))
    np.testing.assert_allclose(result.ks, ks, rtol=1e-7, atol=1e-9 * scale)
    np.testing.assert_allclose(result.Ks, -Ks, rtol=1e-7, atol=1e-9 * np.max(np.abs(Ks)))
    np.testing.assert_allclose(result.history[0]["expected_decrease"], expected, rtol=1e-9)


@pytest.mark.parametrize("kind", ["state", "control", "control_gravity", "frame_translation"])
def test_cost_derivatives_against_finite_differences(arms, rng, kind):
    arm = arms["panda"]
    nx, nu = arm.nq + arm.nv, arm.nu
    term = {
        "state": lambda: StateCost(nx, rng.standard_normal(nx), 2.0, rng.uniform(0, 1, nx)),
        "control": lambda: ControlCost(nu, rng.standard_normal(nu), 0.5, rng.uniform(0, 1, nu)),
        "control_gravity": lambda: ControlGravityCost(arm, 0.3, rng.uniform(0, 1, nu)),
        "frame_translation": lambda: FrameTranslationCost(arm, "panda_hand_tcp", [0.4, 0.1, 0.5], 7.0),
    }[kind]()
    costs = CostSum([term], scale=0.01)
    x = np.r_[arm.reference_q + 0.3 * rng.standard_normal(arm.nq), rng.standard_normal(arm.nv)]
    u = arm.gravity(x[: arm.nq]) + rng.standard_normal(nu)
    d = costs.derivatives(x[None], u[None], nx, nu)
    value = lambda x_, u_: costs.values(x_[None], u_[None])[0]  # noqa: E731
    np.testing.assert_allclose(d.lx[0], central_jacobian(lambda x_: value(x_, u), x), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(d.lu[0], central_jacobian(lambda u_: value(x, u_), u), rtol=1e-6, atol=1e-9)
    # Gauss-Newton Hessians: 0.01 * weight * R' diag(a) R with R the residual Jacobian.
    r = lambda x_, u_: term.residuals(x_[None], u_[None])[0]  # noqa: E731
    Rx = central_jacobian(lambda x_: r(x_, u), x)
    Ru = central_jacobian(lambda u_: r(x, u_), u)
    W = 0.01 * term.weight * np.diag(term.a)
    np.testing.assert_allclose(d.lxx[0], Rx.T @ W @ Rx, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(d.luu[0], Ru.T @ W @ Ru, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(d.lux[0], Ru.T @ W @ Rx, rtol=1e-5, atol=1e-8)


@pytest.fixture(scope="module")
def solved():
    out = {}
    for name in REFERENCE:
        problem = load_problem(PROBLEMS / f"{name}.json")
        out[name] = (problem, solve_ilqr(problem))
    return out


@pytest.mark.parametrize("name", list(REFERENCE))
def test_shipped_specs_converge_no_higher_than_crocoddyl(solved, name):
    """Every shipped spec: converged, at a cost no more than 0.1 % above
    Crocoddyl BoxFDDP's at the same settings, with the goal reached."""
    problem, result = solved[name]
    assert result.converged, f"{name}: {result.reason}"
    assert result.cost <= REFERENCE[name] * (1 + 1e-3), f"{name}: cost {result.cost} vs Crocoddyl {REFERENCE[name]}"
    assert problem.goal_error(result.xs) < GOAL[name], f"{name}: goal error {problem.goal_error(result.xs)}"
    assert result.iterations == len(result.history) and result.wall_time_s > 0


def test_ur5_reach_matches_crocoddyl_reference_cost(solved):
    problem, result = solved["ur5_reach"]
    assert result.converged, result.reason
    assert abs(result.cost - REFERENCE["ur5_reach"]) / REFERENCE["ur5_reach"] < 1e-3, result.cost
    assert problem.goal_error(result.xs) < 1e-3


def test_pendulum_swingup_converges_at_least_as_low_as_crocoddyl(solved):
    """The swing-up has several local minima; armstack's iLQR converges to one
    whose cost is not above Crocoddyl's reference."""
    problem, result = solved["pendulum_swingup"]
    assert result.converged, result.reason
    assert result.cost <= REFERENCE["pendulum_swingup"] * (1 + 1e-3), result.cost
    assert problem.goal_error(result.xs) < 1e-2
    # It must swing: the limit is below the static holding torque.
    assert np.max(np.abs(problem.arm.gravity([np.pi / 2, 0.0]))) > 0.3


@pytest.mark.parametrize("name", list(REFERENCE))
def test_cost_never_increases_and_controls_stay_in_bounds(solved, name):
    problem, result = solved[name]
    costs = [h["cost"] for h in result.history]
    assert np.all(np.diff(costs) <= 1e-12), f"{name}: accepted iterations raised the cost"
    assert np.all(result.us >= problem.u_lower - 1e-12) and np.all(result.us <= problem.u_upper + 1e-12)
    np.testing.assert_allclose(problem.cost(result.xs, result.us), result.cost)
    # The solver rolls out with its fused knot loop, the same map evaluated in
    # another order: rounding (1e-16 a step) grows along the swing-up.
    np.testing.assert_allclose(problem.dynamics.rollout(problem.x0, result.us), result.xs, rtol=1e-9, atol=1e-9)
    assert result.Ks.shape == (problem.N, problem.nu, problem.nx)


def test_maxiter_reported_not_raised():
    problem = load_problem(PROBLEMS / "ur5_reach.json")
    result = solve_ilqr(problem, maxiter=2)
    assert not result.converged and "maxiter" in result.reason and result.iterations == 2


@pytest.mark.filterwarnings("ignore:overflow encountered", "ignore:invalid value encountered")
def test_non_finite_rollout_reported(rng):
    problem, *_ = lq_problem(rng)
    problem.dynamics.A = problem.dynamics.A * 1e200
    result = solve_ilqr(problem)
    assert not result.converged and "non-finite" in result.reason


# ------------------------------------------------------------- problem specs
def spec(name="ur5_reach"):
    return json.loads((PROBLEMS / f"{name}.json").read_text())


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s.pop("x0"), "missing field 'x0'"),
        (lambda s: s["dynamics"].pop("dt"), "missing field 'dynamics.dt'"),
        (lambda s: s["dynamics"].update(N=0), r"dynamics.N: expected an integer >= 1, got 0"),
        (lambda s: s.update(x0=[0.0] * 5), "x0: expected 12 numbers, got 5"),
        (lambda s: s["control_bounds"].update(lower=[200] * 6), r"lower\[0\] = 200.0 >= upper\[0\] = 150.0"),
        (lambda s: s["cost"]["running"][0].update(type="huber"), "unknown type 'huber'"),
        (lambda s: s["cost"]["running"][0].update(frame="tool9"), "unknown frame 'tool9'"),
        (lambda s: s["robot"].update(name="ur55"), "unknown arm 'ur55'"),
        (lambda s: s["dynamics"].update(integrator="euler"), "integrator: unknown value 'euler'"),
        (lambda s: s["robot"].update(joint_names=["a"]), "joint_names"),
        (lambda s: s["cost"]["running"][1].update(activation_weights=[1.0]), r"activation_weights: expected \(12,\)"),
    ],
)
def test_bad_problem_specs(edit, match):
    s = copy.deepcopy(spec())
    edit(s)
    with pytest.raises(SpecError, match=match):
        load_problem(s)


def test_missing_and_malformed_spec_files(tmp_path):
    with pytest.raises(SpecError, match="problem spec not found"):
        load_problem(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(SpecError, match="is not valid JSON"):
        load_problem(tmp_path / "bad.json")
    assert issubclass(SpecError, ValueError) and not issubclass(UnknownNameError, SpecError)


def test_spec_with_locked_joints_and_other_arm():
    """Any file of the format: a Panda reach with its fingers locked."""
    s = spec()
    arm = models.load_arm("panda")
    q0 = arm.reference_q
    s["robot"].update(name="panda", joint_names=list(arm.joint_names),
                      locked_joints=[{"name": "panda_finger_joint1", "value": 0.0},
                                     {"name": "panda_finger_joint2", "value": 0.0}])
    s["x0"] = list(q0) + [0.0] * 7
    s["control_bounds"] = {"lower": list(-arm.torque_limits), "upper": list(arm.torque_limits)}
    target = arm.frame_position(q0) + [0.1, -0.1, 0.05]
    for term in s["cost"]["running"] + s["cost"]["terminal"]:
        if term["type"] == "frame_translation":
            term.update(frame="panda_hand_tcp", target=list(target))
        if term["type"] == "state":
            term["reference"] = [0.0] * 14
            term["activation_weights"] = term["activation_weights"][:6] + [0.1] + term["activation_weights"][6:] + [1.0]
    s["goal"] = {"type": "frame_translation", "frame": "panda_hand_tcp", "target": list(target)}
    s["dynamics"]["N"] = 50
    problem = load_problem(s)
    assert problem.nx == 14 and problem.N == 50
    result = solve_ilqr(problem, maxiter=100)
    assert result.converged, result.reason
    assert problem.goal_error(result.xs) < 5e-3


# ------------------------------------------------------- unconstrained first
def test_unconstrained_phase_ends_where_the_bounds_are_inactive(solved):
    """ur5_reach: the bounds are inactive at the optimum, and the unconstrained
    iterations solve it; the box-DDP from that solution has nothing to add
    (no QP anywhere, expected decrease below th_stop), and the box-DDP from the
    initial guess reaches the same cost."""
    problem, result = solved["ur5_reach"]
    assert {h["phase"] for h in result.history} == {"unconstrained"}
    assert result.converged and "bounds inactive" in result.reason
    assert problem.max_abs_u_over_limit(result.us) == 0.0
    check = solve_ilqr(problem, us_init=result.us, unconstrained_first=False, maxiter=1)
    assert check.history[0]["qp_knots"] == 0 and check.history[0]["stop"] < problem.settings["th_stop"]
    assert check.converged
    boxed = solve_ilqr(problem, unconstrained_first=False)
    assert boxed.converged and {h["phase"] for h in boxed.history} == {"box"}
    np.testing.assert_allclose(result.cost, boxed.cost, rtol=1e-6)


def test_active_bounds_hand_over_to_the_box_phase(solved):
    """pendulum_swingup: the unconstrained steps leave the box at once, and
    the box phase restarts from the initial guess; both phases count."""
    problem, result = solved["pendulum_swingup"]
    phases = [h["phase"] for h in result.history]
    assert phases[0] == "unconstrained" and phases[-1] == "box"
    first_box = phases.index("box")
    assert phases[first_box:] == ["box"] * (len(phases) - first_box)
    J0 = problem.cost(problem.dynamics.rollout(problem.x0, problem.us_init), problem.us_init)
    np.testing.assert_allclose(result.history[first_box]["cost"], J0, rtol=1e-12)
    short = solve_ilqr(problem, maxiter=3)
    assert short.iterations == 3 and len(short.history) == 3 and not short.converged
    assert [h["phase"] for h in short.history] == phases[:3]


def box_lq_optimum(problem, A, B, Q, R, Qf):
    """The bounded LQ problem as one convex QP in us [N*nu] (states eliminated),
    solved exactly by bounded-variable least squares: us [N, nu]."""
    from scipy.optimize import lsq_linear

    N, nx, nu = problem.N, problem.nx, problem.nu
    F, G = np.zeros(((N + 1) * nx, nx)), np.zeros(((N + 1) * nx, N * nu))
    F[:nx] = np.eye(nx)
    for k in range(N):
        F[(k + 1) * nx:(k + 2) * nx] = A @ F[k * nx:(k + 1) * nx]
        G[(k + 1) * nx:(k + 2) * nx] = A @ G[k * nx:(k + 1) * nx]
        G[(k + 1) * nx:(k + 2) * nx, k * nu:(k + 1) * nu] += B
    W = np.kron(np.diag(np.r_[np.ones(N), 0.0]), Q) + np.kron(np.diag(np.r_[np.zeros(N), 1.0]), Qf)
    H = G.T @ W @ G + np.kron(np.eye(N), R)
    g = G.T @ W @ F @ problem.x0
    L = np.linalg.cholesky(H)
    bounds = (np.tile(problem.u_lower, N), np.tile(problem.u_upper, N))
    return lsq_linear(L.T, -np.linalg.solve(L, g), bounds=bounds, method="bvls", tol=1e-15).x.reshape(N, nu)


@pytest.mark.parametrize("bound", [0.05, 1.0])
def test_bounded_lq_problem_reaches_the_box_qp_optimum(rng, bound):
    """A bounded LQ problem is one convex QP: iLQR ends at its exact solution
    (with the unconstrained phase first or not; by the restart where
    Crocoddyl's rules stall short of th_stop = 1e-12)."""
    problem, A, B, Q, R, Qf = lq_problem(rng, bounds=bound)
    us_star = box_lq_optimum(problem, A, B, Q, R, Qf)
    assert np.sum(np.abs(us_star) >= bound - 1e-12) > 5, "the bounds are active"
    J_star = problem.cost(problem.dynamics.rollout(problem.x0, us_star), us_star)
    for first in (True, False):
        result = solve_ilqr(problem, reg_init=1e-12, reg_min=1e-12, maxiter=400, unconstrained_first=first)
        assert result.converged, result.reason
        np.testing.assert_allclose(result.cost, J_star, rtol=1e-9)
        np.testing.assert_allclose(result.us, us_star, atol=1e-6)


def test_restart_under_the_classical_rules_where_crocoddyls_stall():
    """The swing-up of scripts/swingup.py (N = 300, planned at 0.27 N·m):
    Crocoddyl's rules stall short of th_stop (as Crocoddyl's BoxFDDP does
    on it); the restart from the initial guess converges and swings up."""
    from armstack.stack.problem import swingup_problem

    arm = models.load_arm("double_pendulum", torque_limits=[0.27, 0.27])
    problem = swingup_problem(arm.discretize(0.01), N=300)
    result = solve_ilqr(problem, maxiter=500)
    phases = [h["phase"] for h in result.history]
    assert result.converged, result.reason
    assert {"box", "restart"} <= set(phases) and result.iterations == len(phases)
    first = phases.index("restart")
    assert result.history[first - 1]["step"] == 0.0 and result.history[first - 1]["reg"] >= 1e8
    assert problem.goal_error(result.xs) < 1e-3 and result.cost < 1.0
    assert problem.max_abs_u_over_limit(result.us) == 0.0


def test_a_model_with_only_the_protocol_is_solved_alike(rng):
    """A dynamics object with only the ``DiscreteDynamics`` methods (no
    trajectory passes of its own) is rolled out knot by knot, to the same
    solution."""
    problem, *_ = lq_problem(rng, bounds=0.5)
    inner = problem.dynamics

    class Bare:
        nx, nu, dt, u_lower, u_upper = inner.nx, inner.nu, inner.dt, inner.u_lower, inner.u_upper

        def step(self, x, u):
            return inner.step(x, u)

        def derivatives(self, x, u):
            return inner.derivatives(x, u)

        def rollout(self, x0, us):
            return inner.rollout(x0, us)

        def derivatives_along(self, xs, us):
            return inner.derivatives_along(xs, us)

    assert isinstance(Bare(), models.DiscreteDynamics)
    a = solve_ilqr(problem)
    b = solve_ilqr(dataclasses.replace(problem, dynamics=Bare()))
    assert a.iterations == b.iterations and a.converged == b.converged
    np.testing.assert_allclose(b.us, a.us, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", list(REFERENCE))
def test_compiled_cost_sums_equal_the_terms(name):
    """The packed cost sums the solver evaluates in one compiled call equal
    the terms' own values and Gauss-Newton derivatives (running and terminal)."""
    from armstack.stack import ilqr
    from armstack.stack.costs import Derivatives, Knots

    problem = load_problem(PROBLEMS / f"{name}.json")
    ev = ilqr._Evaluator(problem)
    assert ev.packed is not None
    N, nx, nu = problem.N, problem.nx, problem.nu
    us = solve_ilqr(problem, maxiter=3).us  # a trajectory away from the initial guess
    J = ev.rollout(us, ev.trial.xs, np.zeros((N, nu, nx)), problem.u_lower, problem.u_upper, ev.cur)
    running, terminal = Knots.from_trajectory(ev.cur, False), Knots.from_trajectory(ev.cur, True)
    J_terms = problem.running.values_at(running).sum() + problem.terminal.values_at(terminal).sum()
    assert np.isfinite(J)
    np.testing.assert_allclose(J, J_terms, rtol=1e-13)
    np.testing.assert_allclose(J, problem.cost(ev.cur.xs, ev.cur.us), rtol=1e-9)
    ev.linearize(ev.cur)
    for packed, costs, terminal_knot in ((ev.dr, problem.running, False), (ev.dT, problem.terminal, True)):
        d = Derivatives.zeros(1 if terminal_knot else N, nx, nu)
        costs.add_derivatives_at(d, Knots.from_trajectory(ev.cur, terminal_knot))
        for field in ("lx", "lu", "lxx", "luu", "lux"):
            a, b = getattr(packed, field), getattr(d, field)
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12 * max(1.0, np.max(np.abs(b))), err_msg=field)


@pytest.mark.parametrize("name", ["ur5_reach", "talos_arm_reach", "pendulum_swingup"])
def test_structured_backward_pass_equals_the_general_one(name):
    """The backward pass that uses the semi-implicit Euler structure of the
    arm's Jacobians gives the general recursion's gains and decreases (box
    QP included)."""
    from armstack.stack import _ilqr_kernels, ilqr

    problem = load_problem(PROBLEMS / f"{name}.json")
    ev = ilqr._Evaluator(problem)
    assert ev.sie_dt == problem.dt
    N, nx, nu = problem.N, problem.nx, problem.nu
    us = solve_ilqr(problem, maxiter=2).us
    lo, hi = np.array(problem.u_lower), np.array(problem.u_upper)
    ev.rollout(us, ev.trial.xs, np.zeros((N, nu, nx)), lo, hi, ev.cur)
    ev.linearize(ev.cur)
    dr, dT = ev.dr, ev.dT
    out = []
    for sie_dt in (0.0, problem.dt):
        ks, Ks = np.zeros((N, nu)), np.zeros((N, nu, nx))
        res = _ilqr_kernels.backward(ev.cur.fxs, ev.cur.fus, dr.lx, dr.lu, dr.lxx, dr.luu, dr.lux, dT.lx[0],
                                     dT.lxx[0], ev.cur.us, lo, hi, np.zeros((N, nu)), 1e-6, True, True, 100, 1e-5,
                                     0.1, ks, Ks, False, sie_dt, _ilqr_kernels.NO_ROWS)
        out.append((res, ks, Ks))
    (r0, k0, K0), (r1, k1, K1) = out
    assert r0[0] and r1[0] and r0[3] == r1[3]
    # Rounding differs (other sums); the recursion over 200 saturated knots of
    # the swing-up amplifies it to about 1e-8.
    np.testing.assert_allclose(r1[1:3], r0[1:3], rtol=1e-7)
    np.testing.assert_allclose(k1, k0, rtol=1e-6, atol=1e-9 * np.max(np.abs(k0)))
    np.testing.assert_allclose(K1, K0, rtol=1e-6, atol=1e-9 * np.max(np.abs(K0)))


def test_a_reused_workspace_gives_what_a_fresh_solve_gives():
    """``solve_ilqr(..., workspace=)`` reuses scratch only: the solves of a chain of
    problems (new start, new spec) through one workspace equal fresh solves
    exactly, and a workspace of another structure is not used."""
    from armstack.stack.ilqr import make_workspace

    base = load_problem(PROBLEMS / "ur5_reach.json")
    ws = make_workspace(base)
    for i, dq in enumerate((0.0, 0.2, -0.3)):
        x0 = base.x0.copy()
        x0[: base.arm.nq] += dq
        p = dataclasses.replace(base, x0=x0)
        fresh, reused = solve_ilqr(p, maxiter=5), solve_ilqr(p, maxiter=5, workspace=ws)
        np.testing.assert_array_equal(reused.us, fresh.us)
        np.testing.assert_array_equal(reused.xs, fresh.xs)
        np.testing.assert_array_equal(reused.Ks, fresh.Ks)
        assert reused.cost == fresh.cost and reused.iterations == fresh.iterations
    other = load_problem(PROBLEMS / "pendulum_swingup.json")
    assert not ws.retarget(other)
    np.testing.assert_array_equal(solve_ilqr(other, maxiter=3, workspace=ws).us, solve_ilqr(other, maxiter=3).us)


def test_the_compiled_box_checks_equal_numpys(rng):
    """The unconstrained phase's test of its iterate (every control inside the box; the
    largest |u| / reach) and the linearisation's test that a trajectory is still its
    rollout, as compiled calls: numpy's answers, NaN, infinite and zero reaches included."""
    from armstack.models._kernels import same_entries
    from armstack.stack._ilqr_kernels import box_margin

    lo, hi = np.array([-1.0, -2.0, 0.0, -np.inf]), np.array([1.0, 2.0, 0.0, np.inf])
    reach = np.maximum(np.abs(lo), np.abs(hi))
    for case in range(40):
        us = rng.uniform(-1.5, 1.5, (6, 4)) * (case % 2 + 0.5)
        us[:, 2] = 0.0 if case % 3 else 1e-3  # the zero-width box: 0 / 0 where u = 0
        if case % 5 == 0:
            us[rng.integers(6), rng.integers(4)] = np.nan
        with np.errstate(invalid="ignore", divide="ignore"):
            want = (bool(np.all(us >= lo) and np.all(us <= hi)), float(np.max(np.abs(us) / reach)))
        got = box_margin(us, lo, hi, reach)
        assert got[0] is want[0], case
        np.testing.assert_equal(got[1], want[1], err_msg=str(case))
        other = us.copy()
        assert same_entries(us, other) == np.array_equal(us, other)
        other[rng.integers(6), rng.integers(4)] += 1.0
        assert not same_entries(us, other) and not same_entries(us, other[:5])
