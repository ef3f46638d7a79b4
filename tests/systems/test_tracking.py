"""The trajectory-tracking block: output without a simulator, hand-over to
the stabiliser, and an iLQR plan tracked on the Drake plant."""

from dataclasses import replace

import numpy as np
import pytest

from armstack import models
from armstack.stack import solve_ilqr
from armstack.stack.lqr import Stabiliser, TrackingPolicy, tvlqr
from armstack.stack.problem import reach_problem
from armstack.systems.controllers import TrackingController
from armstack.systems.diagram import build_closed_loop, simulate
from armstack.systems.scenario import PlantScenario

pytestmark = pytest.mark.drake


def update(block, context, t):
    context.SetTime(t)
    context.SetDiscreteState(block.EvalUniquePeriodicDiscreteUpdate(context))
    return block.get_output_port(0).Eval(context)


def test_block_applies_the_policy_of_the_current_knot(rng):
    N, nx, nu = 5, 4, 2
    xs, us, Ks = rng.standard_normal((N + 1, nx)), rng.standard_normal((N, nu)), rng.standard_normal((N, nu, nx))
    policy = TrackingPolicy(xs, us, Ks, 0.1, -10 * np.ones(nu), 10 * np.ones(nu))
    block = TrackingController(policy)
    context = block.CreateDefaultContext()
    x = rng.standard_normal(nx)
    block.get_input_port(0).FixValue(context, x)
    for t, k in [(0.0, 0), (0.25, 2), (0.4, 4), (3.0, 4)]:
        np.testing.assert_allclose(update(block, context, t), np.clip(us[k] - Ks[k] @ (x - xs[k]), -10, 10))


def test_block_hands_over_to_the_stabiliser_and_stays(arms):
    arm = arms["double_pendulum"]
    catch = Stabiliser(arm.discretize(0.01), *arm.equilibrium([0.0, 0.0]))
    N = 10
    policy = TrackingPolicy(np.zeros((N + 1, 4)), np.full((N, 2), 0.5), np.zeros((N, 2, 4)), 0.01, -2 * np.ones(2), 2 * np.ones(2))
    block = TrackingController(policy, catch=catch, catch_level=1.0)
    context = block.CreateDefaultContext()
    near = np.array([0.01, 0.0, 0.0, 0.0])
    block.get_input_port(0).FixValue(context, near)
    np.testing.assert_allclose(update(block, context, 0.05), [0.5, 0.5])  # before catch_after: tracking
    assert not block.switched(context)
    np.testing.assert_allclose(update(block, context, 0.1), catch.control(near))
    assert block.switched(context)
    far = np.array([2.0, 0.0, 0.0, 0.0])  # outside the basin, but once switched it stays
    block.get_input_port(0).FixValue(context, far)
    np.testing.assert_allclose(update(block, context, 0.11), catch.control(far))


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_ilqr_reach_tracked_on_the_plant(arms, name):
    arm = arms[name]
    target = arm.frame_position(arm.reference_q) + [-0.1, 0.1, 0.1]
    problem = reach_problem(arm.discretize(0.01), target, N=60)
    plan = solve_ilqr(problem)
    assert plan.converged, plan.reason
    Q = np.diag(np.r_[1e3 * np.ones(arm.nq), 10.0 * np.ones(arm.nv)])
    policy = tvlqr(problem.dynamics, plan.xs, plan.us, Q * 0.01, 1e-4 * np.eye(arm.nu), 10 * Q)
    trace = simulate(build_closed_loop(arm, TrackingController(policy)), x0=problem.x0, duration=0.9)
    err = np.linalg.norm(arm.frame_position(trace.x[-1, : arm.nq]) - target)
    assert err < 5e-3, f"{name}: end effector {err * 1e3:.1f} mm from the target"
    assert np.all(np.abs(trace.u_cmd) <= arm.torque_limits + 1e-9)


def test_open_loop_drifts_and_feedback_arrives_with_model_mismatch(arms):
    """The same plan, open loop and with TVLQR feedback, on a plant whose
    second link is 10 % heavier than the controller's model (short swing)."""
    arm = models.load_arm("double_pendulum", torque_limits=[1.5, 1.5])
    heavy = models.with_scaled_link(arm, "link2", 1.1)
    from armstack.stack.problem import swingup_problem

    # Plan within 80 % of the limits: the feedback needs authority left.  N = 150: at N = 120 the
    # problem sits between two local minima (cost 0.0066 and 0.83, the second at the bounds throughout),
    # and rounding in the derivatives (1e-14, Pinocchio's or the compiled ones) picks one.
    dyn = arm.discretize(0.01)
    problem = replace(swingup_problem(dyn, N=150, x0=[0.8, 0.0, 0.0, 0.0]), u_lower=0.8 * dyn.u_lower,
                      u_upper=0.8 * dyn.u_upper)
    plan = solve_ilqr(problem, maxiter=200)
    assert plan.converged, plan.reason
    assert np.all(np.abs(plan.us) <= 1.2 + 1e-12)
    policy = tvlqr(dyn, plan.xs, plan.us, np.diag([100, 100, 10, 10.0]) * 0.01, 1e-3 * np.eye(2), 1e3 * np.eye(4))
    open_loop = TrackingPolicy(plan.xs, plan.us, np.zeros_like(policy.Ks), 0.01, policy.u_lower, policy.u_upper)
    finals = {}
    for label, pol in {"open": open_loop, "feedback": policy}.items():
        trace = simulate(build_closed_loop(arm, TrackingController(pol), scenario=PlantScenario(plant_arm=heavy)),
                         x0=problem.x0, duration=1.5)
        finals[label] = np.max(np.abs(trace.x[-1, :2]))
    assert finals["open"] > 0.2, f"open loop should drift: {finals}"
    assert finals["feedback"] < 0.02, f"feedback should arrive: {finals}"
