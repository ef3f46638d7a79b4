"""Nonlinear MPC (``stack.nmpc``): equal to open-loop iLQR with a generous
budget, torque bounds hard, memory through pack/unpack, the plan's feedback
between solves, and (Drake) the MPC block running it on the plant."""

import numpy as np
import pytest

from armstack.models.errors import ParameterError, ShapeError, UnknownNameError
from armstack.stack.constraints import ConstraintSet, HalfSpace, Sphere, SphereClearance, VelocityBounds
from armstack.stack.costs import ConstraintPenalty, ControlCost, CostSum, StateCost
from armstack.stack.ilqr import solve
from armstack.stack.nmpc import NonlinearMPC
from armstack.stack.problem import Problem

DT, N = 0.02, 15


@pytest.fixture(scope="module")
def ur5(ur5_regulation):
    """The UR5 of the shared regulation problem (tests/conftest.py)."""
    return ur5_regulation["arm"]


def _task(arm):
    q0 = arm.reference_q.copy()
    q_goal = q0 + np.array([1.2, 0, 0, 0, 0, 0])
    sphere = Sphere(arm.frame_position(q0 + np.array([0.6, 0, 0, 0, 0, 0])), 0.08)
    constraints = [VelocityBounds(), HalfSpace((0, 0, -1), -0.05), SphereClearance([sphere])]
    return q0, q_goal, constraints


def _weights(arm):
    Q = np.diag(np.r_[100.0 * np.ones(arm.nq), np.ones(arm.nv)])
    return Q, 0.01 * np.eye(arm.nu), 10 * Q


def test_generous_budget_equals_open_loop_ilqr(ur5):
    q0, q_goal, constraints = _task(ur5)
    dyn = ur5.discretize(DT)
    Q, R, P = _weights(ur5)
    x_goal, u_goal = ur5.equilibrium(q_goal)
    x0 = np.r_[q0, np.zeros(ur5.nv)]
    options = {"th_stop": 1e-12}
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R, P=P, x_goal=x_goal, u_goal=u_goal, constraints=constraints,
                        iterations=500, repair_iterations=0, violation_cap=None, ilqr_options=options)
    # (no outer augmented-Lagrangian steps and no line-search filter: the plain penalty problem)
    u, info, _ = nmpc.update(nmpc.initial_memory(), x0)
    # The same problem built independently from the diagonal cost terms.
    cs = ConstraintSet(ur5, constraints)
    running = CostSum([StateCost(12, x_goal, 1.0, np.diag(Q)), ControlCost(6, u_goal, 1.0, np.diag(R)),
                       ConstraintPenalty(cs)], scale=1.0)
    terminal = CostSum([StateCost(12, x_goal, 1.0, np.diag(P)), ConstraintPenalty(cs)])
    us_init = np.tile(np.clip(u_goal, dyn.u_lower, dyn.u_upper), (N, 1))
    problem = Problem(dyn, x0, N, running, terminal, dyn.u_lower, dyn.u_upper, us_init, arm=ur5)
    plan = solve(problem, maxiter=500, unconstrained_first=False, **options)
    assert plan.converged and info.converged, (plan.reason, info.status)
    assert info.objective == pytest.approx(plan.cost, rel=1e-9)
    assert np.allclose(u, plan.us[0], atol=1e-6 * np.max(np.abs(plan.us[0]))), (u, plan.us[0])


def test_torque_bounds_hold_on_every_step(ur5):
    q0, q_goal, constraints = _task(ur5)
    weak = ur5.with_torque_limits(0.3 * ur5.torque_limits)
    dyn = weak.discretize(DT)
    Q, R, _ = _weights(weak)
    x_goal, u_goal = weak.equilibrium(q_goal)
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R, x_goal=x_goal, u_goal=u_goal, constraints=constraints)
    x, memory, active = np.r_[q0, np.zeros(6)], nmpc.initial_memory(), 0
    for _ in range(40):
        u, info, memory = nmpc.update(memory, x)
        assert np.all(u <= dyn.u_upper + 1e-12) and np.all(u >= dyn.u_lower - 1e-12), u
        assert np.all(memory.us <= dyn.u_upper + 1e-12) and np.all(memory.us >= dyn.u_lower - 1e-12)
        active += info.bound_active
        x = dyn.step(x, u)
    assert active > 0, "the test needs the bounds to be active at some step"


def test_memory_round_trips_through_pack_and_unpack(ur5):
    q0, q_goal, constraints = _task(ur5)
    dyn = ur5.discretize(DT)
    Q, R, _ = _weights(ur5)
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R, x_goal=ur5.equilibrium(q_goal)[0], u_goal=ur5.equilibrium(q_goal)[1],
                        constraints=constraints, substeps=3, penalty_growth=10.0)
    memory, x = nmpc.initial_memory(), np.r_[q0, np.zeros(6)]
    for _ in range(4):
        u, _, memory = nmpc.update(memory, x)
        x = dyn.step(x, u)
    v = nmpc.pack_memory(memory)
    assert v.shape == (nmpc.memory_size,)
    back = nmpc.unpack_memory(v)
    for field in ("us", "xs", "Ks", "multipliers", "reg", "lambdas"):
        assert np.array_equal(getattr(back, field), getattr(memory, field)), field
    assert (back.solved, back.since) == (memory.solved, memory.since) == (True, 0)
    # the next step from the unpacked memory is the same step
    u1, _, m1 = nmpc.update(memory, x)
    u2, _, m2 = nmpc.update(back, x)
    assert np.array_equal(u1, u2) and np.array_equal(nmpc.pack_memory(m1), nmpc.pack_memory(m2))
    with pytest.raises(ShapeError, match=rf"memory: expected \({nmpc.memory_size},\)"):
        nmpc.unpack_memory(v[:-1])


@pytest.mark.parametrize("q_weight, r_weight", [(1e3, 1e-3), (100.0, 0.01)])
def test_one_iteration_regulation_keeps_velocity_bounds_and_converges(ur5, q_weight, r_weight):
    # UR5 at dt = 0.01, N = 20, from 0.5 rad off the goal on every joint, with
    # velocity bounds at 0.3 of the URDF's (about 0.95 rad/s), one iteration
    # per solve; the weights of scripts/bench_mpc.py's constraint runs, then
    # lighter ones.  Starting from the goal's torque let the arm fall (its plan
    # broke the bounds by up to 4 rad/s), and repeating the plan's last control
    # at every shift kept accelerating it: with the first weights the arm
    # reached 7.8 rad/s and ended 0.92 rad from the goal after 2 s, with the
    # second it broke the bounds by 3.6 rad/s.  With the squared hinges alone:
    # worst violation 0.010 and 0.006 rad/s; with the augmented Lagrangian, its
    # line-search filter and repairs: 0.00097 and 0.00098 rad/s, 0 and 12 of the
    # 300 solves taking more than one iteration.
    dyn = ur5.discretize(0.01)
    x_goal, u_goal = ur5.equilibrium(ur5.reference_q)
    Q = np.diag(np.r_[q_weight * np.ones(6), np.ones(6)])
    cs = ConstraintSet(ur5, [VelocityBounds(fraction=0.3)])
    nmpc = NonlinearMPC(dyn, N=20, Q=Q, R=r_weight * np.eye(6), x_goal=x_goal, u_goal=u_goal, constraints=cs)
    x = x_goal + np.r_[0.5 * np.ones(6), np.zeros(6)]
    worst, errors, repaired = -np.inf, [], 0
    for _ in range(300):
        u, info = nmpc.control(x)
        assert info.status == "solved" and 1 <= info.iterations <= 1 + nmpc.repair_iterations
        x = dyn.step(x, u)
        worst = max(worst, float(cs.evaluate(x).max()))
        repaired += info.iterations > 1
        errors.append(np.max(np.abs(x[:6] - x_goal[:6])))
    assert worst < 1e-3 and repaired < 30, (worst, repaired)  # one iteration per solve at most solves
    assert np.max(errors[250:]) < 1e-3, np.max(errors[250:])
    assert errors[-1] < 1e-4, errors[-1]


def test_feedback_between_solves(ur5):
    q0, q_goal, _ = _task(ur5)
    dyn = ur5.discretize(DT)
    Q, R, _ = _weights(ur5)
    x_goal, u_goal = ur5.equilibrium(q_goal)
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R, x_goal=x_goal, u_goal=u_goal, substeps=4)
    x = np.r_[q0, np.zeros(6)]
    u0, info0, memory = nmpc.update(nmpc.initial_memory(), x)
    assert info0.status == "solved" and info0.iterations == 1
    x1 = x + np.r_[np.zeros(6), 0.01 * np.ones(6)]
    u1, info1, memory1 = nmpc.update(memory, x1)
    assert info1.status == "feedback" and info1.iterations == 0 and memory1.since == 1
    x_ref = 0.75 * memory.xs[0] + 0.25 * memory.xs[1]
    expected = np.clip(memory.us[0] - memory.Ks[0] @ (x1 - x_ref), dyn.u_lower, dyn.u_upper)
    assert np.allclose(u1, expected)
    statuses = []
    for _ in range(3):
        _, info, memory1 = nmpc.update(memory1, x1)
        statuses.append(info.status)
    assert statuses == ["feedback", "feedback", "solved"]


def test_bad_settings_raise(ur5):
    dyn = ur5.discretize(DT)
    Q, R, _ = _weights(ur5)
    with pytest.raises(ParameterError, match="iterations"):
        NonlinearMPC(dyn, N=N, Q=Q, R=R, iterations=0)
    with pytest.raises(ParameterError, match="penalty_growth"):
        NonlinearMPC(dyn, N=N, Q=Q, R=R, penalty_growth=0.5)
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R)
    with pytest.raises(ShapeError, match="reference"):
        nmpc.update(nmpc.initial_memory(), np.zeros(12), np.zeros((N, 12)))


def test_ilqr_options_are_checked_at_construction(ur5):
    """The budget is iterations (maxiter=0 used to override it and report "solved" after 0
    iterations); an unknown key is refused when the controller is built, listing the valid ones."""
    dyn = ur5.discretize(DT)
    Q, R, _ = _weights(ur5)
    with pytest.raises(ParameterError, match=r"'maxiter' = 0 cannot be set here.*iterations"):
        NonlinearMPC(dyn, N=N, Q=Q, R=R, ilqr_options={"maxiter": 0})
    with pytest.raises(ParameterError, match="workspace"):
        NonlinearMPC(dyn, N=N, Q=Q, R=R, ilqr_options={"workspace": None})
    with pytest.raises(UnknownNameError, match=r"unknown key 'th_stopp'; expected one of .*'th_stop'"):
        NonlinearMPC(dyn, N=N, Q=Q, R=R, ilqr_options={"th_stopp": 1e-9})
    nmpc = NonlinearMPC(dyn, N=N, Q=Q, R=R, iterations=2, ilqr_options={"th_stop": 1e-9, "reg_init": 1e-6})
    _, info, _ = nmpc.update(nmpc.initial_memory(), np.r_[ur5.reference_q + 0.05, np.zeros(ur5.nv)])
    assert info.status == "solved" and 1 <= info.iterations <= 2, (info.status, info.iterations)


# ------------------------------------------------------------------ on the Drake plant
@pytest.fixture(scope="module")
def nmpc_loop(ur5):
    pytest.importorskip("pydrake")
    from armstack.systems.controllers import MPCController
    from armstack.systems.diagram import build_closed_loop

    q0, q_goal, constraints = _task(ur5)
    dyn = ur5.discretize(DT)
    Q, R, _ = _weights(ur5)
    x_goal, u_goal = ur5.equilibrium(q_goal)
    nmpc = NonlinearMPC(dyn, N=25, Q=Q, R=R, x_goal=x_goal, u_goal=u_goal, constraints=constraints, substeps=2)
    block = MPCController(nmpc, period=DT / 2, name="nmpc")
    return build_closed_loop(ur5, block), nmpc, q0, q_goal


@pytest.mark.drake
def test_mpc_block_runs_nmpc_to_the_goal_around_the_obstacle(nmpc_loop):
    from armstack.systems.diagram import simulate

    loop, nmpc, q0, q_goal = nmpc_loop
    trace = simulate(loop, x0=np.r_[q0, np.zeros(6)], duration=2.0)
    assert np.max(np.abs(trace.x[-1, :6] - q_goal)) < 1e-2, trace.x[-1, :6] - q_goal
    assert np.max(np.abs(trace.u_cmd) / trace.torque_limits) <= 1.0 + 1e-9
    cs = nmpc.constraints
    # the joint-space straight line passes through the sphere; the plan keeps
    # the margin to within a few millimetres on the plant
    straight = np.array([np.r_[q0 + s * (q_goal - q0), np.zeros(6)] for s in np.linspace(0, 1, 41)])
    assert cs.clearance(straight).min() < 0
    assert cs.clearance(trace.x).min() > 0.05 - 0.01
    diag = trace.diagnostics["nmpc"]
    assert diag[:, 0].sum() >= 0.4 * len(diag)  # solved on every other sample
    assert not diag[:, 3].any()  # no fallback


@pytest.mark.drake
def test_same_block_twice_gives_identical_runs(nmpc_loop):
    from armstack.systems.diagram import simulate

    loop, _, q0, _ = nmpc_loop
    x0 = np.r_[q0, np.zeros(6)]
    a = simulate(loop, x0=x0, duration=0.3)
    b = simulate(loop, x0=x0, duration=0.3)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u_cmd, b.u_cmd)
    # a fresh Context of the block starts without a plan
    assert not loop.controller.memory(loop.controller.CreateDefaultContext()).solved
